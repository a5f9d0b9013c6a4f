"""hexo_motion."""

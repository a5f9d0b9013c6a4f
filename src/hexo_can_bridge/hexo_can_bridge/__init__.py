"""hexo_can_bridge."""

"""hexo_sim_node."""

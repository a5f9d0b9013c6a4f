"""Benchmarks (`hexo-bench`): the paper's simulations reproduced and the PI^BB update timing.
Pure numpy + matplotlib (Agg); nothing here imports rclpy."""

"""Thin rclpy shells around hexo_motion.core (one file per node)."""

"""Shared, ROS-free pieces of the HEXO stack (nothing here imports rclpy)."""

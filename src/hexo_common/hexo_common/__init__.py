"""Shared pieces of the HEXO stack. ROS-free: envelope, joint_limits, signing, timeconv. The ROS
side of them (rclpy): ros_limits (joint limits as parameters), ros_signing (messages), keygen and
operator_cli (command-line tools)."""

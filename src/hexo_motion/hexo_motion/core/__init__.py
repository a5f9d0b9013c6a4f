"""The pure-numpy motion core: basis functions, ProMP, PI^BB, the DMP/PI^2 baseline, costs and
heel-strike / gait-phase detection. Nothing in this package imports rclpy, so it runs (and is
tested) without ROS, and the nodes are thin shells around it."""

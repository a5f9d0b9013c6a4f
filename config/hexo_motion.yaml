# ROS 2 parameters of the HEXO motion graph (ros2 run ... --ros-args --params-file config/hexo_motion.yaml,
# or the launch file src/hexo_motion/launch/hexo_graph.launch.py). Angles rad, times s.
# This file holds only what every node shares: the motion envelope. Every other parameter has its
# default once, in the node's table in the code; docs/parameters.md lists them all (generated, with
# units and ranges). Override one with -p <name>:=<value> (or -p <node>:<name>:=<value> next to a
# params file that sets it for that node: rcl prefers node-specific entries over wildcards), e.g.
# -p pibb_adapter:cost_mode:=interaction_torque. model_file and state_file are per run: pass -p model_file:=... .
/**:
  ros__parameters:
    use_sim_time: false
    # THE motion envelope of every commanded joint position, by joint name (hexo_common/joint_limits.py).
    # Enforced twice: on the generator's reference and, independently, in the CAN bridge right before a
    # command frame is encoded. Per sample: position in [min, max], |dq| <= velocity_max * dt,
    # |d2q| <= acceleration_max * dt^2. The bridge refuses to start when a limit is wider than the DBC
    # range of its command signal. Measured need (docs/decisions.md, "Motion envelope"): real walkers
    # reach 5.0 rad/s / 136 rad/s^2 at the hip and 8.2 rad/s / 131 rad/s^2 at the knee.
    joint_limits:
      left_hip:   {position_min: -0.5,  position_max: 1.2, velocity_max: 6.0,  acceleration_max: 200.0}
      left_knee:  {position_min: -0.05, position_max: 1.6, velocity_max: 10.0, acceleration_max: 300.0}
      right_hip:  {position_min: -0.5,  position_max: 1.2, velocity_max: 6.0,  acceleration_max: 200.0}
      right_knee: {position_min: -0.05, position_max: 1.6, velocity_max: 10.0, acceleration_max: 300.0}

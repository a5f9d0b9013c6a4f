# ROS 2 parameters of the HEXO motion graph (ros2 run ... --ros-args --params-file config/hexo_motion.yaml,
# or the launch file src/hexo_motion/launch/hexo_graph.launch.py). Angles rad, times s.
# On the command line a node's entries here win over a plain `-p name:=value` (rcl: node-specific
# beats wildcard): override them as `-p <node>:<name>:=value`, e.g. -p pibb_adapter:cost_mode:=interaction_torque.
# model_file and state_file are per run and therefore not set here: pass -p model_file:=... .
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

gait_phase:
  ros__parameters:
    shoe_topic: /hexo/shoe_forces
    phase_topic: /hexo/gait_phase
    events_topic: /hexo/gait_events
    body_weight: 0.0            # N; 0 = calibrate from the observed peak loads
    on_fraction: 0.20           # heel-strike threshold, fraction of body weight
    off_fraction: 0.05          # toe-off threshold (hysteresis)
    refractory: 0.3             # s: a second strike sooner than this is rejected
    min_cycle: 0.4              # s: plausible stride durations
    max_cycle: 3.0
    left_gyro_topic: ""         # sensor_msgs/Imu of the left shank/foot: fallback when force is missing
    right_gyro_topic: ""
    gyro_axis: 1                # 0=x 1=y 2=z: the sagittal angular rate
    stale_timeout: 0.1          # s without shoe data -> phase invalid

promp_generator:
  ros__parameters:
    # model_file: (required, per run) ProMP model from hexo-learn
    rate: 500.0                 # Hz
    blend_phase: 0.1            # fraction of a cycle over which hand-overs are blended
    stale_timeout: 0.1          # s without phase -> hold the last safe reference
    trust_radius: 5.0           # trust region: Mahalanobis distance <= trust_radius * sqrt(weights per leg)
    # joint limits: the /** section's joint_limits (by joint name)

pibb_adapter:
  ros__parameters:
    # model_file: (required, per run) ProMP model from hexo-learn
    # state_file: (per run) persisted adaptation, atomic JSON; unset = not persisted
    resume: true
    cost_mode: tracking         # tracking (paper Eq. 13-14) | interaction_torque (black box)
    num_rollouts: 50            # K
    num_steps: 150              # E
    iterations_per_cycle: 20       # PI^BB iterations per heel strike (paper: 1; see core/online_adapter.py)
    exploration_scale: 4.0         # x the leg block of the learned ProMP covariance
    target_memory: 0.5             # weight of earlier cycles in each update's target (paper: 0)
    seed: 0
    # cost_mode interaction_torque (black box, core/torque_adapter.py):
    torque.update_every: 4         # walked rollouts (cycles) between mean updates
    torque.reuse: 12               # most recent rollouts each update uses
    torque.credit: per_basis       # per_basis (each weight by its joint's local torque) | total (plain PI^BB)

# Mapping from the HEXO bus (config/hexo.dbc) to ROS 2 messages, read by hexo_can_bridge.
# Someone with other hardware edits the DBC and this file, not code: every frame and signal named
# here is looked up in the DBC (IDs, byte layout, scale, offset, unit and valid range come from the
# DBC only) and a misspelt name is refused at start-up with the path of the offending entry.
schema_version: 1

bus:
  bitrate: 1000000        # bit/s of the bus (the DBC's Baudrate attribute must agree)
  max_load: 0.80          # the DBC's cycle times must keep the worst-case-stuffed load below this

# Signal names with a protocol meaning wherever a frame contains them.
sequence_counter_signal: counter   # rolling 8-bit counter, +1 per transmission
checksum_signal: crc               # CRC-8 SAE J1850 over (ID as 2 big-endian bytes + other payload bytes)

# The four active joints, in the order of JointState.name and JointReference.joint_names.
joints:
  - name: left_hip
    encoder: {frame: JOINT_ENC_LH, position: position, velocity: velocity}
    torque: {frame: JOINT_TRQ_LH, effort: torque}
    command: {frame: HLC_CMD_LH, position: ref_position, velocity: ref_velocity, mode: mode}
    status: {enabled: enabled_lh, fault: fault_lh}
  - name: left_knee
    encoder: {frame: JOINT_ENC_LK, position: position, velocity: velocity}
    torque: {frame: JOINT_TRQ_LK, effort: torque}
    command: {frame: HLC_CMD_LK, position: ref_position, velocity: ref_velocity, mode: mode}
    status: {enabled: enabled_lk, fault: fault_lk}
  - name: right_hip
    encoder: {frame: JOINT_ENC_RH, position: position, velocity: velocity}
    torque: {frame: JOINT_TRQ_RH, effort: torque}
    command: {frame: HLC_CMD_RH, position: ref_position, velocity: ref_velocity, mode: mode}
    status: {enabled: enabled_rh, fault: fault_rh}
  - name: right_knee
    encoder: {frame: JOINT_ENC_RK, position: position, velocity: velocity}
    torque: {frame: JOINT_TRQ_RK, effort: torque}
    command: {frame: HLC_CMD_RK, position: ref_position, velocity: ref_velocity, mode: mode}
    status: {enabled: enabled_rk, fault: fault_rk}

joint_state:
  topic: /hexo/joint_states     # sensor_msgs/JointState: position rad, velocity rad/s, effort Nm
  frame_id: ""

imu:
  topic: /hexo/imu              # sensor_msgs/Imu
  frame_id: hexo_imu
  linear_acceleration: {frame: IMU_ACC, x: acc_x, y: acc_y, z: acc_z}
  angular_velocity: {frame: IMU_GYRO, x: gyro_x, y: gyro_y, z: gyro_z}
  orientation: {frame: IMU_QUAT, w: quat_w, x: quat_x, y: quat_y, z: quat_z}

# The three six-axis force/torque sensors at the back (geometry_msgs/WrenchStamped each).
wrenches:
  - name: back_left
    topic: /hexo/wrench/back_left
    frame_id: hexo_fts1
    force: {frame: FTS1_FORCE, x: force_x, y: force_y, z: force_z}
    torque: {frame: FTS1_TORQUE, x: torque_x, y: torque_y, z: torque_z}
  - name: back_center
    topic: /hexo/wrench/back_center
    frame_id: hexo_fts2
    force: {frame: FTS2_FORCE, x: force_x, y: force_y, z: force_z}
    torque: {frame: FTS2_TORQUE, x: torque_x, y: torque_y, z: torque_z}
  - name: back_right
    topic: /hexo/wrench/back_right
    frame_id: hexo_fts3
    force: {frame: FTS3_FORCE, x: force_x, y: force_y, z: force_z}
    torque: {frame: FTS3_TORQUE, x: torque_x, y: torque_y, z: torque_z}

shoes:
  topic: /hexo/shoe_forces      # hexo_msgs/ShoeForces (N)
  frame_id: ""
  left: {frame: SHOE_L, heel: heel_force, forefoot: forefoot_force}
  right: {frame: SHOE_R, heel: heel_force, forefoot: forefoot_force}

status:
  topic: /hexo/status           # hexo_msgs/ExoStatus
  status: {frame: EXO_STATUS, mode: mode, battery_voltage: battery_voltage, temperature: temperature, command_timeouts: command_timeouts}
  heartbeat: {frame: EXO_HEARTBEAT, state: state}
  fault: {frame: EXO_FAULT, code: fault_code, joint: joint}

# What the bridge sends.
reference:
  topic: /hexo/reference        # hexo_msgs/JointReference from the ProMP generator
safe_stop: {frame: HLC_SAFE_STOP, reason: reason}

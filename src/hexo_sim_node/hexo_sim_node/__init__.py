"""hexo_sim_node: a simulated HEXO exoskeleton and virtual wearer speaking the HEXO CAN protocol.

Pure numpy modules (no rclpy):
  gait_shape   normative hip/knee curves (Fourier series fitted to textbook landmarks)
  subjects     SubjectProfile + config/sim_subjects.yaml loader
  gait_clock   the heel-strike timeline of both legs (speed schedule, variability, irregular steps)
  wearer       VirtualWearer: true joint angles/velocities, phases, strides
  shoes        heel/forefoot forces consistent with the timeline
  imu          pelvis IMU (specific force, rates, quaternion) and the back force/torque sensors
  exoskeleton  joint coupling (zero-force / assist), sensors, ARM safety states and faults
  fast_codec   non-strict encoder on top of hexo_can_bridge.protocol.Protocol (same bytes)
  sim_core     SimCore: everything on a fixed tick, frames at their DBC rates, ground truth
The ROS shell is sim_node (console script `sim`).
"""

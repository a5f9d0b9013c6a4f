# Ground truth of the simulated HEXO and its virtual wearer (hexo_sim_node), for tests and
# evaluation only: a real exoskeleton has no such topic. Published on /hexo/sim/ground_truth.
# header.stamp is the simulation instant this sample describes (the same clock as /clock and
# the timestamps of the simulated CAN frames). Per-joint arrays follow joint_names; per-leg
# arrays are [left, right].

std_msgs/Header header

# Name of the simulated subject profile (config/sim_subjects.yaml).
string subject

# "left_hip", "left_knee", "right_hip", "right_knee".
string[] joint_names

# Flexion the wearer produces on their own (rad, > 0 flexion, knee 0 = straight) and its rate
# (rad/s). In zero-force mode this is also the joint angle.
float64[] wearer_position
float64[] wearer_velocity

# Actual joint angle and rate after the exoskeleton's coupling (rad, rad/s); equals the
# wearer's in zero-force mode, pulled toward the reference in assist mode.
float64[] position
float64[] velocity

# True interaction torque at each joint (Nm, > 0 in the flexion direction), noise-free:
# stiffness * (reference - position) + damping * (reference_velocity - velocity); 0 without a
# live reference or with the motors off.
float64[] interaction_torque

# The values the encoder and torque frames carry before the DBC's quantization (rad, rad/s,
# Nm; encoder count quantization, velocity and torque noise, torque-sensor bias included).
float64[] measured_position
float64[] measured_velocity
float64[] measured_torque

# The reference each joint drive is tracking (rad, rad/s); NaN when it has none.
float64[] reference_position
float64[] reference_velocity

# Gait phase of each leg in [0, 1): 0 at that leg's heel strike (true, not estimated), and its
# rate (1/s = 1 / duration of the current stride).
float64[2] phase
float64[2] phase_rate

# True if that foot is on the ground (between its heel strike and toe-off).
bool[2] in_stance

# Index of the current stride of each leg (counts heel strikes since the simulation started).
uint32[2] stride_index

# Time of the last true heel strike and toe-off of each leg at or before header.stamp.
builtin_interfaces/Time[2] last_heel_strike
builtin_interfaces/Time[2] last_toe_off

# Duration of the current stride (s) and its stance fraction (toe-off phase, unitless).
float64[2] stride_duration
float64[2] stance_fraction

# Walking speed now (m/s) and cadence (steps/min) of the current strides.
float64 speed
float64 cadence

# Noise-free shoe forces (N): [left heel, left forefoot, right heel, right forefoot].
float64[4] shoe_force

# Safety mode of the simulated ARM panel (EXO_STATUS.mode value table: 0 INIT, 1 ZERO_FORCE,
# 2 ASSIST, 3 SAFE_STOP, 4 FAULT).
uint8 exo_mode

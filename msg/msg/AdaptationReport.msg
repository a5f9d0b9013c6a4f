# What one PI^BB update did (published by the PI^BB adapter after every update).

std_msgs/Header header

# "left" or "right": the leg whose finished cycle drove this update.
string leg

# Index of the update since the offline model (1 = first update).
uint32 update_index

# Gait-cycle index (of that leg) the update was computed from.
uint32 cycle_index

# Joint names, and the trajectory cost R (paper Eq. 14, rad) of the weights before and after the
# update on the finished cycle, per joint (same order).
string[] joint_names
float64[] cost_before
float64[] cost_after

# Overall R over the leg's joints, before and after (rad).
float64 total_cost_before
float64 total_cost_after

# Number of rollouts K and phase steps E used.
uint32 num_rollouts
uint32 num_steps

# Joint samples the finished cycle had (what the adapter received between its two heel strikes;
# a best-effort transport that lost samples shows here).
uint32 num_samples

# Wall time of the update computation (s).
float64 update_time

# Mahalanobis distance of the new mean weights from the offline-learned distribution.
float64 trust_distance

# True when R has stopped improving (see the adapter's convergence rule).
bool converged

# Cost mode: "tracking" (Eq. 13-14 against the measured trajectory) or "interaction_torque".
string cost_mode

# A gait event of one leg (heel strike or toe-off), accepted or rejected with a reason.

uint8 HEEL_STRIKE=0
uint8 TOE_OFF=1

std_msgs/Header header

# "left" or "right".
string leg

# HEEL_STRIKE or TOE_OFF.
uint8 type

# Time of the event (the sensor sample that triggered it); header.stamp is the publish time.
builtin_interfaces/Time event_time

# False when the detector rejected the candidate (then `reason` says why, e.g. "refractory",
# "cycle too short", "missed strike (cycle 2.1x median)").
bool accepted
string reason

# For accepted heel strikes: whether the cycle it closes (previous accepted strike -> this one) is
# a plausible full cycle usable for learning/adaptation (false e.g. after a missed strike; the
# strike still re-anchors the phase). `reason` says why not.
bool cycle_valid

# For accepted heel strikes: duration of the cycle that just ended (s), and the index of the
# cycle that starts now. 0 when unknown.
float64 cycle_duration
uint32 cycle_index

# "force", "gyro" or "fused".
string source

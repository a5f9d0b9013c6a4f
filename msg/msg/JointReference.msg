# Joint reference from the ProMP generator to the CAN bridge (topic /hexo/reference, reliable QoS).
# The bridge encodes one command frame per joint from the latest valid reference; a reference that
# is invalid (NaN/inf, unknown or missing joint names, length mismatch, outside the DBC's joint
# limits, unknown status) is counted and never sent, and if no valid reference arrives within the
# bridge's watchdog timeout it commands the exoskeleton's safe stop.

# Normal tracking: follow position/velocity.
uint8 OK=0
# Hold: the generator lost confidence (e.g. stale gait phase); the drives hold position.
uint8 HOLD=1
# Limited: the generator clipped the reference to its safety envelope; still tracked.
uint8 LIMITED=2

# stamp = time the reference is valid for (generator clock); frame_id unused.
std_msgs/Header header

# Joint names (e.g. left_hip, left_knee, right_hip, right_knee); every joint of the bridge's mapping
# must appear exactly once; order is free.
string[] joint_names

# Reference flexion angle per joint (rad, > 0 = flexion; knee 0 = straight).
float64[] position

# Reference flexion velocity per joint (rad/s).
float64[] velocity

# Standard deviation of the ProMP distribution at this phase per joint (rad); informative only
# (not sent on the bus). May be empty.
float64[] position_sigma

# OK, HOLD or LIMITED (constants above).
uint8 status

# Authentication (hexo_common/signing.py): receivers reject unsigned, forged and replayed references.
Signature signature

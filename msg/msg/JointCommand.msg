# What the CAN bridge actually put on the bus in one command tick (topic /hexo/command_sent):
# one message per tick in which command frames were sent, after the bridge's own motion envelope.
# A bag that records this topic shows what the drives received.

# stamp = bridge node clock when the frames were sent.
std_msgs/Header header

# Joint names in the bridge mapping's order.
string[] joint_names

# Commanded position (rad) and velocity (rad/s) per joint, as encoded in the command frames
# (after the envelope, before the DBC's quantisation).
float64[] position
float64[] velocity

# DBC mode of the frames (0 TRACK, 1 HOLD, 2 LIMITED).
uint8 mode

# Per joint: true when the bridge's envelope changed the reference this tick (rate or limit).
bool[] envelope_limited

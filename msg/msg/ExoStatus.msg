# Status of the exoskeleton's ARM control panel and of the bridge's command path
# (topic /hexo/status, reliable QoS, published on every status/heartbeat/fault frame).

# Safety mode of the ARM state machine (DBC value table of EXO_STATUS.mode).
uint8 MODE_INIT=0
uint8 MODE_ZERO_FORCE=1
uint8 MODE_ASSIST=2
uint8 MODE_SAFE_STOP=3
uint8 MODE_FAULT=4

# stamp = kernel receive time of the frame that triggered this message.
std_msgs/Header header

# Mode from the latest EXO_STATUS frame and its DBC name (e.g. "ZERO_FORCE"); MODE_INIT with
# mode_name "" until the first status frame arrived.
uint8 mode
string mode_name

# Per joint, in joint_names order: drive enabled / drive reports a fault.
string[] joint_names
bool[] joint_enabled
bool[] joint_fault

# Supply voltage (V) and control-panel temperature (degC) from EXO_STATUS.
float64 battery_voltage
float64 temperature

# Reference timeouts counted by the ARM since power-up (saturates at 255).
uint32 command_timeouts

# Time since the last EXO_HEARTBEAT frame (s); negative when none has been received.
float64 heartbeat_age

# Latest fault from EXO_FAULT: numeric code, DBC name (e.g. "OVERCURRENT", "" = none), joint name
# ("" = system / none) and when it was received (zero time = never).
uint16 fault_code
string fault_name
string fault_joint
builtin_interfaces/Time fault_stamp

# Bridge side: true while the bridge is commanding the safe stop, and why (DBC value-table name of
# HLC_SAFE_STOP.reason, e.g. "REFERENCE_TIMEOUT"; "" when not active).
bool safe_stop_active
string safe_stop_reason

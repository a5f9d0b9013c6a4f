# Continuous gait phase of one leg, published by the gait-phase node at the sensor rate.
# z = 0 at this leg's heel strike, rising monotonically to just below 1 at the next one
# (paper Eq. 3: z_t = alpha t, with alpha = phase_rate re-estimated every cycle).

std_msgs/Header header

# "left" or "right".
string leg

# Phase z in [0, 1) (unitless). Never runs backwards; held below 1 until the next heel strike.
float64 phase

# Applied phase rate alpha = dz/dt (1/s): 1 / cycle_duration, or 0 while the phase is held at
# its maximum because the heel strike comes later than predicted.
float64 phase_rate

# Estimated gait-cycle (stride) duration (s), median of recent valid cycles.
float64 cycle_duration

# Number of accepted heel strikes of this leg since start (the current cycle's index).
uint32 cycle_index

# True while the foot is in contact (between heel strike and toe-off).
bool in_stance

# False until at least one full cycle has been seen, or when the input went stale:
# consumers must not drive motors from an invalid phase.
bool valid

# Which sensor decided the last event: "force" (sensing shoe), "gyro" (fallback) or "fused".
string source

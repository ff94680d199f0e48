# Internal state of the joint controller at one control tick, one entry per joint.
#
# Angles follow the anatomical convention: hip flexion from the downward vertical,
# knee flexion; flexion is positive. Angles in rad, pressures in bar.

# Controller modes (field `mode`).
uint8 MODE_INACTIVE = 0          # lifecycle node not active: no command is sent
uint8 MODE_TRACKING = 1          # normal closed-loop tracking
uint8 MODE_SAFE_STALE_FEEDBACK = 2   # joint feedback older than the timeout: delta_p = 0, reset
uint8 MODE_SAFE_STALE_REFERENCE = 3  # no reference for this sample: delta_p = 0, reset
uint8 MODE_SAFE_BAD_INPUT = 4    # NaN/Inf or malformed feedback or reference: delta_p = 0
uint8 MODE_WAITING = 5           # before the control start time: delta_p = 0

# stamp: the time of the joint sample this state belongs to.
std_msgs/Header header

# Controller law: "psmc", "pid" or "pid_antiwindup".
string controller_type

# One of the MODE_* constants above.
uint8 mode

# Joint names; every array below has this length and order.
string[] name

# Reference position [rad].
float64[] reference

# Measured position [rad].
float64[] position

# Tracking error = reference - position [rad].
float64[] error

# Proxy position [rad] (PSMC: the virtual object the PID drives; PID: equal to position).
float64[] proxy_position

# Sliding variable sigma = error + H * d(error)/dt [rad] (backward difference).
float64[] sliding_variable

# True where the output reached the bound F of that joint.
bool[] saturated

# Output differential pressure [bar] (what the matching ValveCommand carries).
float64[] delta_p

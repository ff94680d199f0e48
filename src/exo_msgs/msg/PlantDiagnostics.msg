# Internal quantities of the simulated (or instrumented) plant at one sample, one entry per joint.
#
# Forces are muscle tensions (positive = pulling). Torques follow the joint
# angle sign: positive flexes the joint.

# stamp: the time of the sample (the same as the matching JointState).
std_msgs/Header header

# Joint names; every array below has this length and order.
string[] name

# Differential pressure applied at this sample [bar] (after clipping, safe state and valve dynamics).
float64[] delta_p_applied

# Absolute pressure in muscle a (flexor) [bar].
float64[] pressure_a

# Absolute pressure in muscle b (extensor) [bar].
float64[] pressure_b

# Tension of muscle a [N].
float64[] force_a

# Tension of muscle b [N].
float64[] force_b

# Torque of the muscle pair at the joint, after the knee transmission [N·m].
float64[] actuator_torque

# Torque of the joint stop (zero inside the limits) [N·m].
float64[] stop_torque

# True while the valves are held in the safe state (delta_p = 0, nominal pressures).
bool safe_state

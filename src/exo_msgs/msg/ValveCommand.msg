# Valve command for the antagonistic pneumatic-muscle pairs, one entry per joint.
#
# Sign convention: a positive delta_p inflates muscle a (the flexor) and deflates
# muscle b (the extensor), so it drives the joint towards flexion (positive angle).
# Pressures are gauge pressures in bar.

# stamp: the time of the joint sample this command was computed from
# (equal to the JointState header stamp it answers), frame_id unused.
std_msgs/Header header

# Joint names, e.g. ["hip", "knee"]; every array below has this length and order.
string[] name

# Differential pressure command per joint [bar]: Pa = P0a + delta_p, Pb = P0b - delta_p.
float64[] delta_p

# Commanded absolute pressure of muscle a (flexor) per joint [bar] = P0a + delta_p.
float64[] pressure_a

# Commanded absolute pressure of muscle b (extensor) per joint [bar] = P0b - delta_p.
float64[] pressure_b

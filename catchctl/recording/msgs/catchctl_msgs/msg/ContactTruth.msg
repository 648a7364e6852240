# GROUND TRUTH (simulation only): what the plant really did at a sensor frame's sampling
# instant, beside what the fingertip measured. Published with the frame (same stamp and
# MCAP sequence). A rig has no such topic. Units: mm, N, s.

std_msgs/Header header

float64 resultant_force   # plant's resultant contact force, sum of traction * cell area, N
float64 contact_area      # plant's contact area: face nodes in contact * cell area, mm^2

# Noise-free per-taxel values in the taxel order of /catchctl/sensor/taxels:
float32[] point_force        # traction integrated over each taxel's cell, N
float32[] point_deformation  # face compression interpolated at each taxel, mm

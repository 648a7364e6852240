# What the controller is asked to achieve at this instant (planner output and the
# admittance-corrected reference). Units: mm, N, s. Unset scalars are NaN.

std_msgs/Header header

float64 target_force      # f_d, N
float64 reference_depth   # end-effector depth the reference corresponds to, mm
float64 reference_area    # contact area of the reference profile, mm^2

# Reference contact points on the contact plane (may be empty), mm, and the desired
# compression at each of them, mm (empty or same length as point_y).
float32[] point_y
float32[] point_z
float32[] point_deformation
# Taxel numbering (the vendor's) of each point, and whether the reference activates it
# (empty, or same length as point_y).
uint32[] point_index
bool[] point_activated
# Noise-free force the reference traction puts on each point's taxel cell, N (empty, or
# same length as point_y): the reference's sub-taxel contact area is computed from it.
float32[] point_force

# The leader's tracking error and scheduling state at one control step (Section 4 of the paper).
# Published by the leader on its relative topic `tracking_error` (/leader/tracking_error).
#
# e = R_z(phi) (q_r - q) in the robot's body frame (eq. 13): e_x forward, e_y to the left.

std_msgs/Header header        # stamp: the control instant (simulated time under use_sim_time)

string controller             # "convex" or "kanayama"

# Tracking error, eq. (13).
float64 e_x                   # m, along the robot's heading
float64 e_y                   # m, to the robot's left
float64 e_s                   # sin(phi_r - phi), dimensionless
float64 e_c                   # cos(phi_r - phi), dimensionless

# Reference at this instant (world frame), with the corrected omega_r (not eq. 7 of the paper).
float64 x_ref                 # m
float64 y_ref                 # m
float64 heading_ref           # rad, unwrapped
float64 v_ref                 # m/s
float64 omega_ref             # rad/s

# Scheduling vector zeta = [omega_r, v_r, e_y, e_x, e_c] (units rad/s, m/s, m, m, 1), as measured,
# before clipping to the synthesis box; zeta_clipped is true when any entry left its bounds.
float64[] zeta
bool zeta_clipped

# Feedback part u_b = [v_b, omega_b] of eq. (20) and the command actually sent (after saturation).
float64 v_b                   # m/s
float64 omega_b               # rad/s
float64 v_cmd                 # m/s
float64 omega_cmd             # rad/s

# Theorem 1 with the minimal repair of the errata (item 5): the paper's G, mu, phi, sigma and the
# omega_r, e_c bounds kept; v_r bounded away from 0; vertex models with B at e_x = e_y = 0
# (the bilinear e_y * omega_b, -e_x * omega_b terms dropped: a small-error model).
# Feasible; Clarabel solves it in well under a second. Its gains ask for far more than a small
# robot can give at start-up (tens of rad/s): see bounded.yaml for an input-bounded design.
# Every key is required; an unknown or misspelt key is an error.
formulation: repaired

# Scheduling vector zeta in order: variable: [lower, upper].
# e_y, e_x stay in zeta (so the gain file keeps the paper's 32 vertices and vertex order) but do
# not enter the small-error vertex models.
scheduling:
  omega_r: [-3.141592653589793, 3.141592653589793]  # reference turn rate [rad/s]
  v_r: [0.1, 0.2]                                    # reference speed [m/s]; > 0 at every vertex
  e_y: [-4.0, 4.0]                                   # lateral error [m]
  e_x: [-6.5, 4.0]                                   # longitudinal error [m]
  e_c: [0.1, 1.0]                                    # cos(heading error) [-]

# Multiplier data of Theorem 1, unchanged from the paper.
G:
  - [-700.0, 0.0]
  - [0.0, -600.0]
  - [0.0, 0.0]
mu: 100.0      # weight of u in the second multiplier
phi: 0.001     # bound on |d rho_i / dt| that Theorem 1 assumes (the certificate needs it to hold)
sigma: 10.0    # weight of de/dt in the second multiplier
margin: 1.0    # strictness margin of every LMI (they are homogeneous: 1 is as good as any)

solver: clarabel   # clarabel | scs

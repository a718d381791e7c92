# The repaired Theorem 1 (repaired.yaml) shaped for performance: a guaranteed cost on the effort
# (the integral of |u_b|^2 = v_b^2 + omega_b^2 from any initial error in the box below is at most
# effort.energy) and the largest decay rate alpha (dV/dt <= -2 alpha V) that fits, by bisection.
# The guaranteed cost adds |u|^2 to Psi_i's quadratic form, so the LMIs are no longer homogeneous:
# the strictness margin is then a real tightening and is kept small. Families along the energy:
#   cmas synth --config repaired-effort.yaml --sweep effort.energy=1000,3000,10000 --out DIR
# What follows is repaired.yaml's account:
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
margin: 0.001  # strictness margin of every LMI (with effort: a real tightening, so small)
effort:                # guaranteed cost: integral of v_b^2 + omega_b^2 <= energy from the box
  energy: 3000.0       # [m^2/s + rad^2/s]
  initial_error:       # half-widths of the box of initial errors
    e_x: 0.05          # [m]
    e_y: 0.05          # [m]
    e_s: 0.05          # [-] sin(heading error)
decay_rate: 0.0        # alpha [1/s] asked (>= 0); with maximize, where the search starts
maximize: decay_rate   # find the largest certified alpha by bisection (drop the line to solve as given)

solver: clarabel   # clarabel | scs

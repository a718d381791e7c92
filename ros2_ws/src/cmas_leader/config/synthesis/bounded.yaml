# Input-bounded design for a small differential-drive robot (TurtleBot3 Burger class).
# A quadratic PDC synthesis on the 8 vertices of the small-error model (omega_r, v_r, e_c; B at
# e_x = e_y = 0): one V = e^T Q^-1 e for all vertices, decay rate alpha (dV/dt <= -2 alpha V),
# an invariant ellipsoid {V <= 1} holding the box of initial errors below, and on it
# |v_b| <= feedback_bounds.v_b, |omega_b| <= feedback_bounds.omega_b at every vertex gain.
# The 8 gains are written in the paper's 32-vertex order, so the same controller uses them.
#
# This is a LOCAL certificate (small-error model, errors inside the ellipsoid). Larger errors are
# handled by the runtime's actuator saturation, with no proof. The bounds hold for u_b, not for
# the applied command v = v_r e_c + v_b, omega = omega_r + omega_b: the runtime saturates at
# robot_limits. A larger initial-error box forces a slower design (errata: ~0.03 1/s for 2 m).
# Every key is required; an unknown or misspelt key is an error.
formulation: bounded

# Scheduling vector zeta in order: variable: [lower, upper] (same box as repaired.yaml).
scheduling:
  omega_r: [-3.141592653589793, 3.141592653589793]  # reference turn rate [rad/s]
  v_r: [0.1, 0.2]                                    # reference speed [m/s]
  e_y: [-4.0, 4.0]                                   # lateral error [m] (not in the model)
  e_x: [-6.5, 4.0]                                   # longitudinal error [m] (not in the model)
  e_c: [0.1, 1.0]                                    # cos(heading error) [-]

feedback_bounds:      # bounds on u_b inside the ellipsoid
  v_b: 0.2            # [m/s]   Burger |v| <= 0.22, less a margin
  omega_b: 2.6        # [rad/s] Burger |omega| <= 2.84, less the feedforward of slow curves
initial_error:        # half-widths of the initial-error box the ellipsoid must hold
  e_x: 0.05           # [m]
  e_y: 0.05           # [m]
  e_s: 0.05           # [-] sin(heading error), about 2.9 degrees
decay_rate: 0.2       # alpha [1/s] (> 0); time constant 1/alpha = 5 s; at most ~0.28 here
robot_limits:         # what the robot can do; the runtime saturates the applied command here
  v: 0.22             # [m/s]
  omega: 2.84         # [rad/s]

solver: clarabel   # clarabel | scs

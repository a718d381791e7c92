# Theorem 1 of López-Estrada et al. (AMCS 2024) exactly as printed, with the data of Section 6.1.
# This formulation is INFEASIBLE (errata 4): `cmas synth --config config/synthesis/paper.yaml
# --out X` exits with code 2, writes nothing and prints a data-only diagnosis.
# Every key is required; an unknown or misspelt key is an error.
formulation: paper

# Scheduling vector zeta in order: variable: [lower, upper] (Section 6.1).
# Vertex i = 0..31 reads as 5 bits, the first variable the most significant; bit 0 = lower bound.
scheduling:
  omega_r: [-3.141592653589793, 3.141592653589793]  # reference turn rate [rad/s]
  v_r: [0.0, 0.2]                                    # reference speed [m/s]; 0 makes (24) infeasible
  e_y: [-4.0, 4.0]                                   # lateral error [m] (enters B: e_y * omega_b)
  e_x: [-6.5, 4.0]                                   # longitudinal error [m] (enters B: -e_x * omega_b)
  e_c: [0.1, 1.0]                                    # cos(heading error) [-]

# The multiplier data of Theorem 1 (Section 6.1): G is 3x2 (rows e_x, e_y, e_s; columns v_b, omega_b).
G:
  - [-700.0, 0.0]
  - [0.0, -600.0]
  - [0.0, 0.0]
mu: 100.0      # weight of u in the second multiplier
phi: 0.001     # bound on |d rho_i / dt| that Theorem 1 assumes
sigma: 10.0    # weight of de/dt in the second multiplier
margin: 1.0    # strictness margin of every LMI (they are homogeneous: 1 is as good as any)

solver: clarabel   # clarabel | scs

#!/usr/bin/env python3
"""How fast the convex law's memberships move along the paper's run: max |d rho_i / dt|.

Theorem 1 (and its repair) assumes |rho_dot_delta| <= phi = 1e-3 (docs/synthesis.md §3). This
measures the rate along the offline 50 Hz simulation of the leader (cmas_tools.analysis.offline,
the ROS runs' reference) in two ways, which must agree to the first digits:

- analytic: d rho_i/dt = sum_j d rho_i/d zeta_j * d zeta_j/dt at every control instant, with
  d zeta/dt from the error dynamics (d e_x/dt = omega e_y - v + v_r e_c, d e_y/dt = -omega e_x +
  v_r e_s, d e_c/dt = -e_s (omega_r - omega)) under the command sent (after saturation); a
  variable outside its box (clipped) contributes nothing;
- finite differences of rho between consecutive control instants (a mean over each 20 ms, so
  by the mean value theorem the rate reaches at least this figure inside the step);
- analytic again at 20 points inside every control period (the error between instants from the
  exact motion of two constant twists, the robot's held command and the reference's), which is
  the sup over the run to the figures printed.

    .venv/bin/python benchmarks/membership_rates.py [--duration S]

A benchmark, not a test: it prints one line per (gain file, limits).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_leader.convex_law import ConvexController
from cmas_leader.gainfile import load_gains
from cmas_leader.trajectories import Circle
from cmas_tools.analysis.offline import simulate_tracking

REPO = Path(__file__).resolve().parents[1]
GAINS = REPO / "ros2_ws/src/cmas_leader/gains"
PAPER_CIRCLE = Circle(center=(0.0, 0.0), radius=2.0, speed=0.2, direction=1, start_phase=0.0)
PAPER_START = (2.0, 2.0, math.pi / 2)
SIGNAL_COLUMNS = {"e_x": 0, "e_y": 1, "e_s": 2, "e_c": 3}


def between_instants(run, fraction: float):
    """(error (n, 4), v_r, omega_r, v, omega) at t_k + fraction / control_rate: the exact relative
    motion of the robot (command held) and the circle's reference (constant twist)."""
    tau = fraction / run.control_rate
    v_r, omega_r = run.reference_velocity[:, 0], run.reference_velocity[:, 1]
    v, omega = run.command[:, 0], run.command[:, 1]
    e = run.error
    theta = np.arctan2(e[:, 2], e[:, 3])

    def chord(speed, rate):  # displacement of a constant twist over tau, in its start frame
        a = rate * tau
        safe = np.where(np.abs(a) < 1e-9, 1.0, a)
        sinc = np.where(np.abs(a) < 1e-9, 1.0 - a**2 / 6, np.sin(safe) / safe)
        versine = np.where(np.abs(a) < 1e-9, a / 2, (1.0 - np.cos(safe)) / safe)
        return speed * tau * sinc, speed * tau * versine

    rx, ry = chord(v_r, omega_r)
    bx, by = chord(v, omega)
    qx = e[:, 0] + np.cos(theta) * rx - np.sin(theta) * ry - bx
    qy = e[:, 1] + np.sin(theta) * rx + np.cos(theta) * ry - by
    c, s = np.cos(omega * tau), np.sin(omega * tau)
    theta_t = theta + (omega_r - omega) * tau
    error = np.column_stack((c * qx + s * qy, -s * qx + c * qy, np.sin(theta_t), np.cos(theta_t)))
    return error, v_r, omega_r, v, omega


def membership_rates(run, space, fraction: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(analytic d rho/dt at t_k + fraction of a period (n, l), finite-difference d rho/dt over
    each period (n - 1, l))."""
    e, v_r, omega_r, v, omega = between_instants(run, fraction)
    e_rates = {
        "e_x": omega * e[:, 1] - v + v_r * e[:, 3],
        "e_y": -omega * e[:, 0] + v_r * e[:, 2],
        "e_s": e[:, 3] * (omega_r - omega),
        "e_c": -e[:, 2] * (omega_r - omega),
    }
    signals = {"omega_r": omega_r, "v_r": v_r, **{k: e[:, c] for k, c in SIGNAL_COLUMNS.items()}}
    zeta = np.column_stack([signals[n] for n in space.names])
    rho, _ = space.memberships(zeta)
    width = space.upper - space.lower
    eta1 = (zeta - space.lower) / width
    inside = (eta1 > 0.0) & (eta1 < 1.0)
    zeta_rate = np.column_stack([e_rates.get(n, np.zeros(len(zeta))) for n in space.names])
    d_eta1 = np.where(inside, zeta_rate / width, 0.0)  # d eta_1/dt; d eta_0/dt = -d eta_1/dt
    eta1 = np.clip(eta1, 0.0, 1.0)
    bits = space.vertex_bits()
    analytic = np.zeros_like(rho)
    for j in range(space.p):
        others = np.ones_like(rho)
        for m in range(space.p):
            if m != j:
                others *= np.where(bits[None, :, m] == 1, eta1[:, m : m + 1], 1.0 - eta1[:, m : m + 1])
        sign = np.where(bits[:, j] == 1, 1.0, -1.0)
        analytic += others * sign[None, :] * d_eta1[:, j : j + 1]
    finite = np.diff(rho, axis=0) / np.diff(run.t)[:, None]
    return analytic, finite


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=2 * math.pi * 2 / 0.2)
    args = parser.parse_args()
    for name in ("repaired.json", "bounded.json"):
        gains = load_gains(GAINS / name)
        for label, limits in (("none", ActuatorLimits()), ("Burger", ActuatorLimits(0.22, 2.84))):
            run = simulate_tracking(ConvexController(gains), PAPER_CIRCLE, PAPER_START, args.duration, limits=limits)
            analytic, finite = membership_rates(run, gains.space)
            inside = np.array([np.abs(membership_rates(run, gains.space, f)[0]).max() for f in np.linspace(0, 1, 21)])
            k = int(np.abs(analytic).max(axis=1).argmax())
            print(
                f"{name:14s} limits {label:6s}: max |rho_dot| at the instants {np.abs(analytic).max():.3f} 1/s "
                f"(t = {run.t[k]:.2f} s), over 20 ms steps {np.abs(finite).max():.3f} 1/s, "
                f"inside the steps {inside.max():.3f} 1/s; after 10 s {np.abs(analytic[run.t >= 10.0]).max():.2e}"
            )


if __name__ == "__main__":
    main()

"""``cmas offline``: the scenario's leader alone, simulated without ROS (numpy, RK4).

The reference the distributed system is measured against: same controller, gains, reference,
control and physics rates, and actuator limits as ``cmas run`` on the same scenario. With
``--team``, the whole team (leader, followers, graph; :mod:`cmas_tools.analysis.team_offline`),
printed as ``cmas run``'s summary prints a run (``--json``: the figures of its ``metrics.json``).

Exit codes (:mod:`cmas_tools.usage`): 0 done; 1 bad input (argument, scenario, gain file).
"""

from __future__ import annotations

import json
import sys

from cmas_common.actuators import ActuatorLimits
from cmas_leader.controllers import UncertifiedGainsError
from cmas_tools.analysis.metrics import tracking_summary
from cmas_tools.analysis.offline import simulate_tracking
from cmas_tools.analysis.team_offline import simulate_team, team_figures, team_model
from cmas_tools.scenario import Scenario, ScenarioError, load_scenario
from cmas_tools.usage import ArgumentParser, UsageError, gain_file, positive_seconds, run_subcommand


def offline_leader_run(
    scenario: Scenario,
    duration: float | None = None,
    controller: str | None = None,
    gains: str | None = None,
    allow_uncertified: bool = False,
    allow_clipping: bool = False,
):
    """The offline ``TrackingRun`` of the scenario's leader (gains checked against its reference
    over the run, as :func:`cmas_leader.controllers.make_controller` does)."""
    scenario.check_unicycles("the offline leader")
    reference = scenario.trajectory()
    duration = duration or scenario.duration
    law, notes = scenario.leader_law(duration, controller, gains, allow_uncertified, allow_clipping)
    for note in notes:
        print(f"offline: warning: {note}", file=sys.stderr)
    limits = ActuatorLimits(scenario.v_max, scenario.omega_max)
    return simulate_tracking(
        law,
        reference,
        scenario.leader.pose,
        duration,
        scenario.control_rate,
        scenario.physics_rate,
        limits,
    )


def offline_summary(run) -> dict:
    return tracking_summary(run.t, run.pose, run.reference, run.command)


def command(argv: list[str]) -> int:
    """``cmas offline`` on ``argv``: its exit code; bad input raises :class:`UsageError`."""
    parser = ArgumentParser(prog="cmas offline", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", required=True, help="scenario YAML")
    parser.add_argument("--duration", type=positive_seconds, help="simulated seconds (default: the scenario's)")
    parser.add_argument("--controller", choices=("convex", "kanayama"))
    parser.add_argument("--gains", type=gain_file, help="gain file or package://... (default: the scenario's)")
    parser.add_argument("--allow-uncertified", action="store_true")
    parser.add_argument(
        "--allow-clipping",
        action="store_true",
        help="run gains whose scheduling box misses the reference's omega_r or v_r (zeta clipped)",
    )
    parser.add_argument(
        "--team",
        action="store_true",
        help="simulate the whole team (leader, followers, graph) and print its figures as cmas run does",
    )
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args(argv)
    if args.team:
        return team_command(args)
    try:
        scenario = load_scenario(args.scenario)
        scenario.check_duration(args.duration)
        gains = str(args.gains) if args.gains else None
        run = offline_leader_run(
            scenario, args.duration, args.controller, gains, args.allow_uncertified, args.allow_clipping
        )
    except UncertifiedGainsError as exc:
        raise UsageError(exc.message("pass --allow-uncertified")) from None
    except (ScenarioError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    summary = offline_summary(run)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"offline: {scenario.name}, {run.controller} controller, {run.t[-1]:.2f} s: "
            f"RMS x {summary['rms_x']:.4f} m, y {summary['rms_y']:.4f} m "
            f"(after {summary['after_transient_from']:.1f} s: {summary['rms_x_after_transient']:.4f} m, "
            f"{summary['rms_y_after_transient']:.4f} m); peak |v| {summary['peak_v']:.3f} m/s, "
            f"|omega| {summary['peak_omega']:.3f} rad/s (paper: 0.0145 m, 0.0261 m)"
        )
    return 0


def team_command(args) -> int:
    """``cmas offline --team``: one run of the scenario's team; the figures of ``metrics.json``."""
    try:
        scenario = load_scenario(args.scenario)
        scenario.check_duration(args.duration)
        gains = str(args.gains) if args.gains else None
        model = team_model(scenario, args.duration, args.controller, gains, args.allow_uncertified, args.allow_clipping)
        for note in model.notes:
            print(f"offline: warning: {note}", file=sys.stderr)
        figures = team_figures(simulate_team(model, 1))
    except UncertifiedGainsError as exc:
        raise UsageError(exc.message("pass --allow-uncertified")) from None
    except (ScenarioError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    leader = figures["leader"]
    print(
        f"offline: {scenario.name}: team of {len(model.robot_ids)} robots, {model.controller.name} controller, "
        f"{figures['duration']:.2f} s (states heard one control step after they are sent)"
    )
    print(
        f"offline: leader RMS error x {leader['rms_x']:.4f} m, y {leader['rms_y']:.4f} m "
        f"(paper: 0.0145 m, 0.0261 m; second half {leader['rms_x_second_half']:.4f} m, "
        f"{leader['rms_y_second_half']:.4f} m)"
    )
    for fid, f in figures["followers"].items():
        print(
            f"offline: {fid}: final speed error {f['final_speed_error']:+.4f} m/s, heading error {f['final_heading_error']:+.4f} rad"
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    """:func:`command` with the exit codes, errors and signals of :mod:`cmas_tools.usage`."""
    return run_subcommand("offline", command, argv)


if __name__ == "__main__":
    sys.exit(main())

"""``cmas sweep``: a grid or random design over scenario fields, on a Dask cluster.

    cmas sweep SPEC.yaml --out DIR [--workers N | --scheduler ADDRESS] [--ros INDICES]

Every point of SPEC (see :mod:`cmas_tools.sweep` for the format) runs on the team offline, no
ROS, as tasks of a Dask cluster: a local one of ``--workers`` processes (default: one per core)
on 127.0.0.1, or the existing cluster at ``--scheduler ADDRESS`` (its workers need cmas installed,
the same version, and the scenario's files). Chosen points also run on the ROS path
(``--ros 0,4,9``: a ``cmas run --speed 0`` each, one after the other, recorded under
DIR/ros/<point id>/).

DIR holds ``sweep.yaml`` (the spec), ``points/<path>/<id>.json`` (each point's figures, written
as it completes), ``results.csv`` (the tidy table: one row per point and path) and ``figures/``.
Run the same command again to resume: the points already in DIR are kept, the rest computed; a DIR
made by another spec is refused.

Exit codes (:mod:`cmas_tools.usage`): 0 every point done; 1 bad input (spec, a point's scenario,
DIR, an option); 2 a point failed (its error is in its row); 130, 143, 129 interrupted (completed
points are kept).
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from dask.distributed import Client, LocalCluster, as_completed
from tqdm import tqdm

from cmas_common.atomic import write_text_atomic
from cmas_tools.analysis.formation_offline import scalar_figures, simulate_formation
from cmas_tools.analysis.formation_scenario import formation_setup
from cmas_tools.analysis.sweep_figures import write_figures
from cmas_tools.analysis.team_offline import figures_from_metrics, simulate_team_batch, team_figures
from cmas_tools.commands.compare import run_one
from cmas_tools.launch import domains
from cmas_tools.sweep import (
    Point,
    SweepError,
    SweepSpec,
    load_sweep,
    point_duration,
    read_results,
    table_rows,
    write_result,
    write_table,
)
from cmas_tools.usage import EXIT_NEGATIVE, EXIT_OK, ArgumentParser, UsageError, positive_seconds, run_subcommand

#: points per Dask task: the team offline runs a task's points as one batch (vectorised across runs)
CHUNK = 16


def parse_args(argv):
    parser = ArgumentParser(prog="cmas sweep", description=__doc__.split("\n\n")[0])
    parser.add_argument("spec", help="sweep spec YAML (see cmas_tools.sweep)")
    parser.add_argument("--out", required=True, help="sweep folder: created, or resumed if it holds this spec")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, help="local Dask worker processes (default: one per core)")
    where.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:8786)")
    parser.add_argument(
        "--scheduler-timeout", type=positive_seconds, default=30.0, help="seconds to reach --scheduler (default 30)"
    )
    parser.add_argument("--ros", default="", help="comma-separated point indices to run on the ROS path too")
    parser.add_argument("--progress", choices=("auto", "on", "off"), default="auto", help="progress bar")
    parser.add_domain_id_argument("of the ROS-path runs")
    args = parser.parse_args(argv)
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise UsageError(f"--workers: expected 1..256, got {args.workers}")
    return args


def ros_indices(given: str, spec: SweepSpec) -> list[int]:
    """``--ros`` as point indices (each must exist)."""
    if not given.strip():
        return []
    indices = []
    for part in given.split(","):
        try:
            index = int(part)
        except ValueError:
            raise UsageError(f"--ros: expected comma-separated point indices, got {part!r}") from None
        if not 0 <= index < len(spec.points):
            raise UsageError(f"--ros: point {index} does not exist (the sweep has points 0..{len(spec.points) - 1})")
        indices.append(index)
    return sorted(set(indices))


def sweep_folder(out: Path, spec: SweepSpec) -> bool:
    """Create ``out`` for ``spec`` or accept it for resuming (True); refuse another sweep's folder
    or a non-empty folder that is no sweep's (``UsageError``)."""
    kept = out / "sweep.yaml"
    if kept.is_file():
        if kept.read_text() != spec.text:
            raise UsageError(f"--out: {out} holds another sweep (its sweep.yaml differs from {spec.path})")
        return True
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UsageError(f"--out: {out} exists and is not an empty folder or a sweep of {spec.path}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(kept, spec.text)
    except OSError as exc:
        raise UsageError(f"--out: cannot write to {out}: {exc.strerror}") from None
    return False


# -- the offline points, on Dask ----------------------------------------------------------------
def evaluate_chunk(spec: SweepSpec, points: Sequence[Point]) -> list[tuple[int, dict[str, Any]]]:
    """The figures of ``points`` of ``spec``, simulated as one batch (a Dask task; the spec is
    sent to every worker once). A point that fails gives ``{"error": ...}``."""
    scenarios = [spec.scenario(p) for p in points]
    durations = [point_duration(spec, p) for p in points]
    if scenarios and scenarios[0].team.formation:  # the formation team offline, one run at a time
        return [(p.index, _formation_point(s, d)) for p, s, d in zip(points, scenarios, durations)]
    try:
        runs = simulate_team_batch(scenarios, durations)
        return [(p.index, flat_figures(team_figures(run))) for p, run in zip(points, runs)]
    except (ValueError, ArithmeticError) as exc:
        if len(points) == 1:
            return [(points[0].index, {"error": f"{type(exc).__name__}: {exc}"})]
    return [item for p in points for item in evaluate_chunk(spec, [p])]  # find the one that failed


def _formation_point(scenario, duration: float) -> dict[str, Any]:
    """A point of a formation scenario: :func:`formation_offline.scalar_figures` of its run."""
    try:
        return {
            f"formation.{k}": v
            for k, v in scalar_figures(simulate_formation(formation_setup(scenario, duration))).items()
        }
    except (ValueError, ArithmeticError) as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}


def flat_figures(figures: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``metrics.json``'s nested figures as table columns: ``leader.rms_x``,
    ``followers.follower_1.final_speed_error``, ``consensus.max_abs_final_speed_error``."""
    flat: dict[str, Any] = {}
    for key, value in figures.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flat_figures(value, f"{name}."))
        elif isinstance(value, (int, float, str, bool)) or value is None:
            flat[name] = value
    return flat


def run_offline(spec: SweepSpec, out: Path, todo: list[Point], args) -> None:
    """Compute ``todo`` on the cluster, keeping each result as it arrives."""
    cluster = None
    try:
        if args.scheduler:
            client = Client(args.scheduler, timeout=f"{args.scheduler_timeout}s")
        else:
            cluster = LocalCluster(
                n_workers=args.workers or os.cpu_count() or 1,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",  # the scheduler and workers listen on this machine only
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            client = Client(cluster)
    except (OSError, RuntimeError, TimeoutError) as exc:
        where = f"--scheduler {args.scheduler}" if args.scheduler else "a local Dask cluster"
        raise UsageError(f"cannot start or reach {where}: {exc}") from None
    try:
        chunks = [todo[i : i + CHUNK] for i in range(0, len(todo), CHUNK)]
        shared = client.scatter(spec, broadcast=True)  # once per worker, not once per task
        futures = [client.submit(evaluate_chunk, shared, chunk, pure=False) for chunk in chunks]
        with tqdm(total=len(todo), unit="point", desc="sweep", disable=not _progress(args), file=sys.stdout) as bar:
            for future in as_completed(futures):
                for index, figures in future.result():
                    write_result(out, spec.points[index], "offline", figures)
                    bar.update(1)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _progress(args) -> bool:
    return args.progress == "on" or (args.progress == "auto" and sys.stdout.isatty())


# -- the ROS points -----------------------------------------------------------------------------
def run_ros(spec: SweepSpec, out: Path, indices: list[int], args) -> None:
    """Run the chosen points through ``cmas run --speed 0``, one after the other."""
    done = read_results(out, [spec.points[i] for i in indices], "ros")
    for index in indices:
        point = spec.points[index]
        if point.id in done:
            continue
        folder = out / "ros" / point.id
        folder.mkdir(parents=True, exist_ok=True)
        scenario_file = folder / "scenario.yaml"
        write_text_atomic(scenario_file, yaml.safe_dump(runnable_data(spec, point), sort_keys=False))
        run_out = folder / f"run-{time.strftime('%Y%m%d-%H%M%S')}"
        command = [sys.executable, "-m", "cmas_tools.cli", "run", "--scenario", str(scenario_file)]
        command += ["--duration", repr(point_duration(spec, point)), "--speed", "0", "--no-viz"]
        command += ["--out", str(run_out), "--domain-id", str(args.domain_id), "--progress", "off"]
        print(f"sweep: point {index} on the ROS path: {run_out}")
        code, message = run_one(f"point {index}", command, timeout=3600.0)
        metrics_file = run_out / "bag" / "metrics.json"
        if code == 0 and metrics_file.is_file():
            figures = flat_figures(figures_from_metrics(json.loads(metrics_file.read_text())))
        else:
            figures = {"error": message or f"cmas run exited with code {code}"}
        write_result(out, point, "ros", figures)


def runnable_data(spec: SweepSpec, point: Point) -> dict[str, Any]:
    """The point's scenario as a file ``cmas run`` can read from anywhere (its leader's files absolute)."""
    scenario = spec.scenario(point)
    data = dict(scenario.raw)
    leader = dict(data["leader"])
    for key, value in (("gains", scenario.leader.gains), ("synthesis", scenario.leader.synthesis)):
        if value is not None:
            leader[key] = str(value)
    data["leader"] = leader
    return data


# -- the command ----------------------------------------------------------------------------------
def command(argv: list[str]) -> int:
    """``cmas sweep`` on ``argv``: its exit code; bad input raises :class:`UsageError`."""
    args = parse_args(argv)
    try:
        spec = load_sweep(args.spec)
    except SweepError as exc:
        raise UsageError(str(exc)) from None
    out = Path(args.out).resolve()
    ros = ros_indices(args.ros, spec)
    lease = domains.lease_for_args(args, "cmas sweep", str(out)) if ros else None
    if lease is not None:  # held for every ROS-path run of the sweep, which use it under this lease
        os.environ[domains.INHERITED] = str(lease.domain_id)
    resumed = sweep_folder(out, spec)
    done = read_results(out, spec.points)
    todo = [p for p in spec.points if p.id not in done]
    print(
        f"sweep: {len(spec.points)} points ({spec.design} over {', '.join(spec.parameters)}); "
        f"{len(done)} kept, {len(todo)} to compute{' (resumed)' if resumed else ''}; output {out}"
    )
    started = time.monotonic()
    if todo:
        run_offline(spec, out, todo, args)
    if ros:
        run_ros(spec, out, ros, args)
    if lease is not None:
        lease.release()
    results = list(read_results(out, spec.points, failed=True).values())
    results += list(read_results(out, [spec.points[i] for i in ros], "ros", failed=True).values())
    rows = table_rows(spec, results)
    table = write_table(out, rows)
    figures = write_figures(spec, rows, out / "figures")
    failed = [r for r in rows if r.get("error")]
    print(
        f"sweep: {len(rows)} rows in {table} and {len(figures)} figures in {out / 'figures'} "
        f"({time.monotonic() - started:.1f} s)"
    )
    for row in failed:
        print(f"sweep: point {row['point']} ({row['path']}) failed: {row['error']}", file=sys.stderr)
    return EXIT_NEGATIVE if failed else EXIT_OK


def main(argv: list[str] | None = None) -> int:
    return run_subcommand("sweep", command, argv)


if __name__ == "__main__":
    sys.exit(main())

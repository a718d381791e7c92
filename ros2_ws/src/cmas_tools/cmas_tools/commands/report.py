"""``cmas report BAG [--out DIR]``: metrics, the paper's figures and a summary, from a bag alone.

BAG is a bag folder (``metadata.yaml`` + ``.mcap``, as ``cmas run`` writes it) or a bare ``.mcap``.
Nothing else is needed: the team, the leader, the reference and every command are in the bag
(``run/params.yaml`` in the bag folder, when present, adds the heading lag the graph predicts).
Writes into DIR (default ``<bag folder>/report``): ``metrics.json``, the PNG figures of
:mod:`cmas_tools.analysis.report` and ``summary.md``, each atomically. The run's status and health
counts (:mod:`cmas_tools.analysis.run_status`) are recomputed from the statistics beside the bag
(``<run folder>/stats``) and the outcome ``cmas run`` recorded in the bag folder's ``metrics.json``;
without them the status is ``unknown``. Printed first, with the counts unless complete.

Exit codes (:mod:`cmas_tools.usage`): 0 written; 1 bad input: a bad argument, a bag that cannot be
used (missing, not MCAP, truncated, lacking the topics a figure needs: one line says which) or an
output folder that cannot be written.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from cmas_common.atomic import write_json_atomic, write_text_atomic
from cmas_tools.analysis.report import summary_markdown, write_figures
from cmas_tools.analysis.run_metrics import read_team, team_metrics
from cmas_tools.analysis.run_status import OUTCOMES, status_lines
from cmas_tools.bag.reader import BagError, open_bag
from cmas_tools.commands.replay import cli_hint
from cmas_tools.usage import ArgumentParser, UsageError, run_subcommand


def parse_args(argv):
    parser = ArgumentParser(prog="cmas report", description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", help="bag folder or .mcap file")
    parser.add_argument("--out", help="output folder (default: <bag folder>/report)")
    parser.add_argument(
        "--allow-truncated",
        action="store_true",
        help="report on the readable part of a truncated bag (a killed recorder) instead of refusing it",
    )
    return parser.parse_args(argv)


def default_out(bag_path: Path) -> Path:
    bag_path = Path(bag_path)
    return (bag_path if bag_path.is_dir() else bag_path.parent) / "report"


def make_report(bag_path: Path, out: Path | None = None, allow_truncated: bool = False) -> tuple[dict, dict]:
    """Write the report of ``bag_path`` into ``out``; return (metrics, {figure name: path})."""

    bag = open_bag(bag_path, allow_truncated=allow_truncated)
    team = read_team(bag)
    stats = bag.folder.parent / "stats" if bag.folder is not None else None
    previous = (bag.folder / "metrics.json") if bag.folder is not None else None
    recorded = {}
    if previous is not None and previous.is_file():
        try:
            recorded = json.loads(previous.read_text())
        except (OSError, ValueError):
            recorded = {}
    outcome = (recorded.get("health") or {}).get("outcome") if isinstance(recorded, dict) else None
    metrics = team_metrics(
        bag, team, stats if stats is not None and stats.is_dir() else None, outcome if outcome in OUTCOMES else None
    )
    metrics["source"] = str(bag.folder or bag.path)
    for key in ("scenario", "runtime"):
        if key in recorded:
            metrics[key] = recorded[key]
    out = Path(out) if out is not None else default_out(bag_path)
    predicted = {
        fid: f["predicted_heading_lag"] for fid, f in metrics["followers"].items() if "predicted_heading_lag" in f
    }
    figures = write_figures(team, out, predicted or None)
    metrics["figures"] = {name: path.name for name, path in figures.items()}
    write_json_atomic(out / "metrics.json", metrics)
    write_text_atomic(out / "summary.md", summary_markdown(metrics, figures, metrics["source"]))
    return metrics, figures


def command(argv: list[str]) -> int:
    """``cmas report`` on ``argv``: its exit code; bad input raises :class:`UsageError`."""
    args = parse_args(argv)

    try:
        metrics, figures = make_report(Path(args.bag), Path(args.out) if args.out else None, args.allow_truncated)
    except BagError as exc:
        raise UsageError(cli_hint(exc)) from None
    except OSError as exc:
        raise UsageError(f"cannot write the report: {exc}") from None
    except ValueError as exc:  # a series too short or malformed for a figure
        raise UsageError(f"{args.bag}: {exc}") from None
    for line in status_lines(metrics["status"], metrics["health"]):
        print(f"report: {line}")
    lead = metrics["leader"]
    out = Path(args.out) if args.out else default_out(Path(args.bag))
    settle = (
        f"never settles below {lead['settle_threshold']:g} m"
        if lead["settling_time"] is None
        else f"settles below {lead['settle_threshold']:g} m at {lead['settling_time']:.2f} s"
    )
    print(
        f"report: leader RMS x {lead['rms_x']:.4f} m, y {lead['rms_y']:.4f} m (second half {lead['rms_x_second_half']:.4f} m, "
        f"{lead['rms_y_second_half']:.4f} m; paper 0.0145 m, 0.0261 m); {settle}"
    )
    cons = metrics.get("consensus") or {}
    if cons:
        print(
            f"report: followers: worst final speed error {cons['max_abs_final_speed_error']:.4f} m/s, "
            f"worst steady heading lag {cons['max_abs_heading_lag']:.4f} rad"
        )
    if metrics.get("truncated"):
        print(f"report: warning: truncated bag: {metrics['truncated']}", file=sys.stderr)
    print(f"report: {len(figures)} figures, metrics.json and summary.md in {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """:func:`command` with the exit codes, errors and signals of :mod:`cmas_tools.usage`."""
    return run_subcommand("report", command, argv)


if __name__ == "__main__":
    sys.exit(main())

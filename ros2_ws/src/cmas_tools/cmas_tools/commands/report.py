"""``cmas report BAG [--out DIR]``: metrics, the paper's figures and a summary, from a bag alone.

BAG is a bag folder (``metadata.yaml`` + ``.mcap``, as ``cmas run`` writes it) or a bare ``.mcap``.
Nothing else is needed: the team, the leader, the reference and every command are in the bag
(``run/params.yaml`` in the bag folder, when present, adds the heading lag the graph predicts).
Writes into DIR (default ``<bag folder>/report``): ``metrics.json``, the PNG figures of
:mod:`cmas_tools.analysis.report` and ``summary.md``, as a whole: they are written into a new
folder beside DIR that then takes its place, so DIR holds one complete report or is as it was. A
DIR that holds anything but a previous report (which is replaced) is refused, as ``cmas run``
refuses a used ``--out``; so is one that cannot be written, before the bag is read. The run's status and health
counts (:mod:`cmas_tools.analysis.run_status`) are recomputed from the statistics beside the bag
(``<run folder>/stats``) and the outcome ``cmas run`` recorded in the bag folder's ``metrics.json``;
without them the status is ``unknown``. Printed first, with the counts unless complete.

Exit codes (:mod:`cmas_tools.usage`): 0 written; 1 bad input: a bad argument, a bag that cannot be
used (missing, not MCAP, truncated, lacking the topics a figure needs: one line says which) or an
output folder that cannot be written.

No middleware is needed: nothing is sent, and this module imports no rclpy. Decoding the recorded
messages loads one (through rclpy), the same CDR through any; an ``RMW_IMPLEMENTATION`` naming a
middleware that is not installed is left out of this process's environment
(:func:`cmas_tools.launch.middleware.forget_missing_middleware`).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from cmas_common.atomic import FOLDER_MODE, OutputError, check_writable_file, write_json_atomic, write_text_atomic
from cmas_tools.analysis.report import FIGURES, summary_markdown, write_figures
from cmas_tools.analysis.run_metrics import read_team, team_metrics
from cmas_tools.analysis.run_status import OUTCOMES, Required, status_lines
from cmas_tools.analysis.team_figures import TEAM_FIGURES, write_team_figures
from cmas_tools.bag.reader import BagError, BagIncompleteError, open_bag
from cmas_tools.launch.middleware import forget_missing_middleware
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


#: What a report folder holds: a folder of only these is a previous report, which a new one replaces.
REPORT_FILES = frozenset({"metrics.json", "summary.md", *(f"{name}.png" for name in FIGURES | TEAM_FIGURES)})


#: Bytes free asked of the output's device before the bag is read (a report takes 0.3-0.5 MB).
REPORT_ROOM = 2 * 1024 * 1024


class ReportOutputError(ValueError):
    """The report's output folder cannot take a report; the message names it and says why."""


def check_out(out: Path, given: bool = True) -> Path:
    """``out`` (absolute), checked before the bag is read: a folder that does not exist yet, is
    empty or holds a previous report, and that can be written; :class:`ReportOutputError` otherwise."""
    out = Path(out).absolute()
    name = "--out" if given else "--out (default <bag folder>/report)"
    if out.exists() and not out.is_dir():
        raise ReportOutputError(f"{name}: {out} exists and is not a folder (choose a new one)")
    if out.is_dir():
        foreign = sorted(p.name for p in out.iterdir() if p.name not in REPORT_FILES and not p.name.startswith("."))
        if foreign:
            shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
            raise ReportOutputError(
                f"{name}: {out} exists and holds files that are not a cmas report ({shown}); choose a new "
                "folder (a previous report is replaced, nothing else is mixed into)"
            )
    try:
        check_writable_file(out / "metrics.json", REPORT_ROOM)
    except OutputError as exc:
        raise ReportOutputError(f"{name}: {exc}") from None
    return out


def runner_record(fault: dict) -> dict:
    """A fault of a run's ``metrics.json`` as ``cmas run`` recorded it, before the bag placed it
    (:func:`cmas_tools.analysis.run_metrics.fault_rejoins` places it again)."""
    record = {k: fault[k] for k in ("node", "how", "restarted_at", "restart_speed") if k in fault}
    record["died_at"] = fault.get("runner_clock_at_death", fault.get("died_at"))
    return record


def make_report(bag_path: Path, out: Path | None = None, allow_truncated: bool = False) -> tuple[dict, dict]:
    """Write the report of ``bag_path`` into ``out`` (default ``<bag folder>/report``) as a whole;
    return (metrics, {figure name: path})."""

    out = check_out(Path(out) if out is not None else default_out(bag_path), given=out is not None)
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
    recorded = recorded if isinstance(recorded, dict) else {}
    health: dict = recorded["health"] if isinstance(recorded.get("health"), dict) else {}
    outcome = health.get("outcome")
    faults = recorded.get("faults") if isinstance(recorded.get("faults"), list) else None
    required = Required(bool(health.get("pace_required")), bool(health.get("safety_required")))
    metrics = team_metrics(  # what cmas run knew beside the bag: its outcome, its faults, what it required
        bag,
        team,
        stats if stats is not None and stats.is_dir() else None,
        outcome if outcome in OUTCOMES else None,
        [runner_record(f) for f in faults] if faults else None,
        required,
    )
    metrics["source"] = str(bag.folder or bag.path)
    for key in ("scenario", "runtime"):
        if key in recorded:
            metrics[key] = recorded[key]
    predicted = {
        fid: f["predicted_heading_lag"] for fid, f in metrics["followers"].items() if "predicted_heading_lag" in f
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        written = write_figures(team, work, predicted or None) | write_team_figures(team, metrics, work)
        metrics["figures"] = {name: path.name for name, path in written.items()}
        write_json_atomic(work / "metrics.json", metrics)
        write_text_atomic(work / "summary.md", summary_markdown(metrics, written, metrics["source"]))
        os.chmod(work, FOLDER_MODE)
        _replace_folder(work, out)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return metrics, {name: out / path.name for name, path in written.items()}


def _replace_folder(new: Path, out: Path) -> None:
    """``new`` takes the place of ``out`` (absent, empty or a previous report) by renames."""
    if not out.exists():
        os.rename(new, out)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
    os.rename(out, old / out.name)
    try:
        os.rename(new, out)
    except BaseException:
        os.rename(old / out.name, out)  # the previous report stays
        raise
    finally:
        shutil.rmtree(old, ignore_errors=True)


def command(argv: list[str]) -> int:
    """``cmas report`` on ``argv``: its exit code; bad input raises :class:`UsageError`."""
    args = parse_args(argv)
    forget_missing_middleware()  # before rclpy loads: it would end this process (rcl's exit 102)
    try:
        metrics, figures = make_report(Path(args.bag), Path(args.out) if args.out else None, args.allow_truncated)
    except BagIncompleteError as exc:
        raise UsageError(exc.message("pass --allow-truncated")) from None
    except BagError as exc:
        raise UsageError(str(exc)) from None
    except ReportOutputError as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:  # e.g. a full disk while writing: nothing of this report stays
        raise UsageError(f"cannot write the report: {exc.strerror or exc}; nothing was written") from None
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

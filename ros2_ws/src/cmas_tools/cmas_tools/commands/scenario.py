"""``cmas scenario generate``: write a scenario for a generated team of N followers.

The graph (chain, star, tree, random-tree, ring-with-leader, k-nearest), the start layout (grid or
circle around the leader's start, at least --spacing metres between any two robots) and the
weights are generated; the reference, leader, rates, limits, noise and safety come from --base
(the shipped paper scenario by default). The file is commented like the shipped scenarios, says
the command that made it, and is checked before it is written: it loads (every follower
reachable from the leader) and keeps the spacing. The graphs and layouts are described in the
module cmas_tools.generate.

Exit codes (:mod:`cmas_tools.usage`): 0 written; 1 bad input (argument, base scenario, --out).
"""

from __future__ import annotations

import argparse
import math
import re
import shlex
import sys
from pathlib import Path

from cmas_common.atomic import write_text_atomic
from cmas_follower.formation import SHAPES
from cmas_tools.generate import GRAPHS, LAYOUTS, GenerateError, TeamSpec, generate
from cmas_tools.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario
from cmas_tools.usage import ArgumentParser, UsageError, run_subcommand

DEFAULT_NEAREST = 2


def weight_range(text: str) -> tuple[float, float]:
    """The argparse type of ``--weight``: ``W`` (every weight W) or ``LO:HI`` (drawn uniformly);
    the bounds are checked with the rest of the team (:meth:`TeamSpec.check`)."""
    parts = text.split(":")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) not in (1, 2) or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected a number W or a range LO:HI, got {text!r}")
    return (values[0], values[-1])


def _parser() -> ArgumentParser:
    parser = ArgumentParser(prog="cmas scenario", description=__doc__.split("\n\n")[0])
    verbs = parser.add_subparsers(dest="verb", metavar="generate", required=True)
    gen = verbs.add_parser(
        "generate",
        help="write a scenario for a generated team",
        description=__doc__.split("\n\n")[1],
    )
    gen.add_argument("--followers", type=int, required=True, metavar="N", help="number of followers (1..1000)")
    gen.add_argument("--graph", choices=GRAPHS, required=True, help="who hears whom (see cmas_tools.generate)")
    gen.add_argument("--seed", type=int, default=0, help="seed of the random tree and of drawn weights (default 0)")
    gen.add_argument("--layout", choices=LAYOUTS, default="grid", help="start positions (default grid)")
    gen.add_argument(
        "--spacing", type=float, default=1.0, metavar="M", help="minimum metres between two robots (default 1)"
    )
    gen.add_argument(
        "--weight",
        type=weight_range,
        default=(1.0, 1.0),
        metavar="W|LO:HI",
        help="every edge and leader weight W, or each drawn uniformly in [LO, HI] (default 1)",
    )
    gen.add_argument(
        "--nearest",
        type=int,
        metavar="K",
        help=f"k-nearest only: how many robots each follower hears (default {DEFAULT_NEAREST})",
    )
    gen.add_argument(
        "--base",
        default=DEFAULT_SCENARIO,
        metavar="SCENARIO",
        help=f"scenario (file or shipped name) giving reference, leader, rates, limits, noise, safety "
        f"(default {DEFAULT_SCENARIO})",
    )
    gen.add_argument(
        "--formation",
        choices=sorted(SHAPES),
        help="protocol formation: each follower's place in this shape, --spacing apart, and its start there",
    )
    gen.add_argument("--min-distance", type=float, metavar="M", help="turn the safety filter on: centres kept M apart")
    gen.add_argument("--name", help="the scenario's name (default: the --out file's stem)")
    gen.add_argument("--out", required=True, metavar="FILE", help="scenario YAML to write")
    gen.add_argument("--force", action="store_true", help="replace an existing --out")
    return parser


def default_name(out: Path) -> str:
    """The scenario's name when --name is not given: the --out file's stem as a plain name (it
    names the run folder ``runs/<name>-<date>``): letters, digits and ``_ . + -``, the rest ``_``."""
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", out.stem).lstrip("._+-")[:100] or "generated"


def _check_out(out: Path, force: bool) -> None:
    if out.is_dir():
        raise UsageError(f"--out: {out} is a folder, expected a file name")
    if out.exists() and not force:
        raise UsageError(f"--out: {out} exists (--force replaces it)")


def generate_command(args: argparse.Namespace, argv: list[str]) -> int:
    if args.nearest is not None and args.graph != "k-nearest":
        raise UsageError(f"--nearest: only for --graph k-nearest, not {args.graph}")
    out = Path(args.out).expanduser()
    spec = TeamSpec(
        followers=args.followers,
        graph=args.graph,
        seed=args.seed,
        layout=args.layout,
        spacing=args.spacing,
        weights=args.weight,
        nearest=DEFAULT_NEAREST if args.nearest is None else args.nearest,
        name=args.name if args.name is not None else default_name(out),
        formation=args.formation,
        min_distance=args.min_distance,
    )
    try:
        spec.check()
    except GenerateError as exc:
        raise UsageError(f"--{exc.field}: {exc.problem}") from None
    try:
        base = load_scenario(args.base)
    except ScenarioError as exc:
        raise UsageError(f"--base: {str(exc).removeprefix('--scenario: ')}") from None
    _check_out(out, args.force)
    target = out.resolve()
    try:
        team = generate(spec, base, "cmas scenario " + shlex.join(argv), target)
    except GenerateError as exc:
        raise UsageError(f"--{exc.field}: {exc.problem}") from None
    except ScenarioError as exc:
        name_error = f"{target}: name: "
        if str(exc).startswith(name_error):
            raise UsageError(f"--name: {str(exc).removeprefix(name_error)}") from None
        if spec.formation and "place:" in str(exc):
            raise UsageError(f"--formation: {spec.formation} at --spacing {spec.spacing:g}: {exc}") from None
        raise UsageError(f"--base: the team made from it does not load: {exc}") from None
    try:
        write_text_atomic(out, team.text)
    except OSError as exc:
        raise UsageError(f"--out: cannot write {out} ({exc.strerror or exc})") from None
    links = sum(len(f.neighbours) + (f.leader_weight > 0) for f in team.scenario.followers)
    print(
        f"scenario: wrote {out}: {spec.followers} follower(s), {spec.graph} graph ({links} links), "
        f"{f'a {spec.formation} formation' if spec.formation else f'{spec.layout} layout'}, "
        f"robots at least {team.min_distance:.6g} m apart"
    )
    return 0


def command(argv: list[str]) -> int:
    """``cmas scenario`` on ``argv``: its exit code; bad input raises :class:`UsageError`."""
    args = _parser().parse_args(argv)
    return generate_command(args, argv)


def main(argv: list[str] | None = None) -> int:
    """:func:`command` with the exit codes, errors and signals of :mod:`cmas_tools.usage`."""
    return run_subcommand("scenario", command, argv)


if __name__ == "__main__":
    sys.exit(main())

"""The ``cmas`` command line: one entry point, one subcommand per job.

Each subcommand lives in its own module with a ``main(argv) -> int``; this dispatcher only
finds it, so ``cmas --help`` costs no heavy import. A subcommand whose module is not in this
checkout is not listed (nothing pretends to exist).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys

from cmas_tools.usage import ArgumentParser, UsageError  # noqa: F401 (the subcommands' parser)

#: subcommand -> (module with ``main(argv) -> int``, one-line summary)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("cmas_tools.commands.synth", "synthesize or verify the leader's convex gains (Theorem 1 LMIs)"),
    "offline": ("cmas_tools.commands.offline", "simulate the leader alone, without ROS (the reference for the ROS runs)"),
    "run": ("cmas_tools.commands.run", "run a scenario as ROS 2 nodes, one process per robot (or one in all), recorded to MCAP"),
    "replay": ("cmas_tools.commands.replay", "republish a recorded bag, or check controllers against it"),
    "report": ("cmas_tools.commands.report", "metrics, figures and a summary from a recorded bag"),
    "compare": ("cmas_tools.commands.compare", "run one scenario with every controller and tabulate them"),
}


def available_subcommands() -> dict[str, tuple[str, str]]:
    """The subcommands whose module exists in this installation."""
    return {name: entry for name, entry in SUBCOMMANDS.items() if importlib.util.find_spec(entry[0]) is not None}


def usage(commands: dict[str, tuple[str, str]]) -> str:
    width = max((len(name) for name in commands), default=0)
    lines = ["usage: cmas <command> [options]   (cmas <command> --help for its options)", "", "commands:"]
    lines += [f"  {name:<{width}}  {summary}" for name, (_, summary) in commands.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = available_subcommands()
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage(commands))
        return 0 if argv else 1
    name, rest = argv[0], argv[1:]
    if name not in commands:
        known = ", ".join(commands) or "none"
        print(f"cmas: unknown command '{name}' (commands: {known})", file=sys.stderr)
        return 1
    module = importlib.import_module(commands[name][0])
    try:
        return int(module.main(rest) or 0)
    except KeyboardInterrupt:
        print("cmas: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

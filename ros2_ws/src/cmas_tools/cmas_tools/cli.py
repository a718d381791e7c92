"""The ``cmas`` command line: one entry point, one subcommand per job.

Each subcommand lives in its own module with a ``main(argv) -> int`` that follows
:mod:`cmas_tools.usage` (exit codes, errors) and :mod:`cmas_tools.signals`; this dispatcher only finds it, so
``cmas --help`` costs no heavy import. A subcommand whose module is not in this checkout is not
listed (nothing pretends to exist).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys

from cmas_tools import signals
from cmas_tools import usage as conventions
from cmas_tools.launch import middleware

#: subcommand -> (module with ``main(argv) -> int``, one-line summary)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("cmas_tools.commands.synth", "synthesize or verify the leader's convex gains (Theorem 1 LMIs)"),
    "certify": (
        "cmas_tools.commands.certify",
        "prove the leader's run covered: reach from the start box into an invariant set (interval arithmetic)",
    ),
    "offline": (
        "cmas_tools.commands.offline",
        "simulate the leader alone, without ROS (the reference for the ROS runs)",
    ),
    "run": (
        "cmas_tools.commands.run",
        "run a scenario as ROS 2 nodes, one process per robot (or one in all), recorded to MCAP",
    ),
    "replay": ("cmas_tools.commands.replay", "republish a recorded bag, or check controllers against it"),
    "report": ("cmas_tools.commands.report", "metrics, figures and a summary from a recorded bag"),
    "compare": ("cmas_tools.commands.compare", "run one scenario with every controller and tabulate them"),
    "bag": ("cmas_tools.commands.bag", "bag reindex BAG: make a killed recorder's bag folder complete again"),
    "scenario": (
        "cmas_tools.commands.scenario",
        "scenario generate: N followers, a graph (chain, star, tree, ...), a layout",
    ),
    "sweep": ("cmas_tools.commands.sweep", "a grid or random design over scenario fields, on Dask (team offline)"),
}


def available_subcommands() -> dict[str, tuple[str, str]]:
    """The subcommands whose module exists in this installation."""
    return {name: entry for name, entry in SUBCOMMANDS.items() if importlib.util.find_spec(entry[0]) is not None}


def usage(commands: dict[str, tuple[str, str]]) -> str:
    """``cmas --help``: the commands, then the conventions of :mod:`cmas_tools.usage`."""
    width = max((len(name) for name in commands), default=0)
    lines = ["usage: cmas <command> [options]   (cmas <command> --help for its options)", "", "commands:"]
    lines += [f"  {name:<{width}}  {summary}" for name, (_, summary) in commands.items()]
    lines += ["", conventions.__doc__.split("\n\n", 1)[1].rstrip()]
    return "\n".join(lines)


#: Environment variables the libraries a subcommand imports read at import time.
IMPORT_ENVIRONMENT = ("MPLBACKEND", "MPLCONFIGDIR", "PYTHONPATH", "RMW_IMPLEMENTATION")


#: The subcommands whose modules load rclpy and start ROS nodes: the middleware the environment
#: names must be installed before they are imported (librcl ends the process otherwise).
ROS_COMMANDS = ("run", "replay", "compare", "sweep")


def cannot_load(module: str, exc: BaseException) -> str:
    """The one line for a subcommand whose module cannot be imported, naming the variables set that
    such an import reads (``MPLBACKEND=nope`` makes matplotlib refuse to load)."""
    import_env = [f"{k}={os.environ[k]}" for k in IMPORT_ENVIRONMENT if os.environ.get(k)]
    looked_at = f" (environment: {', '.join(import_env)})" if import_env else ""
    return f"cannot load {module}: {type(exc).__name__}: {exc}{looked_at}"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = available_subcommands()
    if argv and argv[0] in ("-h", "--help", "help"):
        print(usage(commands))
        return conventions.EXIT_OK
    known = ", ".join(commands) or "none"
    if not argv:
        print(f"cmas: error: no command given (commands: {known}; cmas --help for more)", file=sys.stderr)
        return conventions.EXIT_BAD_INPUT
    name, rest = argv[0], argv[1:]
    if name not in commands:
        print(f"cmas: error: unknown command '{name}' (commands: {known})", file=sys.stderr)
        return conventions.EXIT_BAD_INPUT
    problem = middleware.middleware_problem(os.environ) if name in ROS_COMMANDS else None
    if problem is not None:
        conventions.print_error(name, problem)
        return conventions.EXIT_BAD_INPUT
    if name in ROS_COMMANDS and name != "run":  # a run logs under its own folder (commands.run)
        fallback = middleware.fallback_log_environment(os.environ)
        if fallback:
            print(
                f"cmas {name}: HOME gives ROS no log folder: its logs go to {fallback['ROS_LOG_DIR']}", file=sys.stderr
            )
            os.environ.update(fallback)
    try:
        with signals.interrupts_raise():  # from here on: a signal during the import counts too
            try:
                module = importlib.import_module(commands[name][0])
            except (ImportError, ValueError, OSError) as exc:  # the environment, not the arguments
                conventions.print_error(name, cannot_load(commands[name][0], exc))
                return conventions.EXIT_BAD_INPUT
            return int(module.main(rest) or 0)
    except KeyboardInterrupt as exc:
        print(f"cmas {name}: interrupted by {signals.interrupt_name(exc)}", file=sys.stderr)
        return conventions.interrupt_exit_code(exc)


if __name__ == "__main__":
    sys.exit(main())

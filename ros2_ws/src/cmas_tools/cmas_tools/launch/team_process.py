"""Several of a run's nodes in one process: ``cmas run --layout one-process`` and ``--processes K``.

The recorder, the simulator, the leader and the followers are the very nodes ``cmas run``
otherwise starts one per process, with the same parameters (the run's ``--params-file``, read by
each node under its own name), on one context and one executor, as ROS composition would run
them. They still talk only over ROS topics; what goes is the process boundary between them and
its cost (docs/benchmarks.md). By default the process holds the whole run (the recorder, the
simulator and the agents named); ``--no-recorder`` and ``--no-simulator`` leave those out, for a
process of agents alone (``--processes K``: :func:`cmas_tools.launch.processes.plan_processes`).
The process stops when one of its nodes is done (the simulator completes) or on SIGINT/SIGTERM:
the other nodes stop and flush, then the recorder, if it holds it, drains and closes the bag.

    python -m cmas_tools.launch.team_process [--no-recorder] [--no-simulator] [--leader ID]
        [--followers ID [ID ...]] --ros-args --params-file FILE
"""

from __future__ import annotations

import argparse
import sys

from cmas_common.runner import run_nodes
from cmas_follower.follower_node import FollowerNode
from cmas_leader.leader_node import LeaderNode
from cmas_sim.sim_node import SimulatorNode
from cmas_tools.bag.recorder_node import RecorderNode


def parse_args(argv: list[str]):
    parser = argparse.ArgumentParser(prog="cmas_tools.launch.team_process", description=__doc__.split("\n\n")[0])
    parser.add_argument("--leader", help="the leader's id (its namespace), if this process holds it")
    parser.add_argument("--followers", nargs="+", default=[], help="the followers' ids (their namespaces) it holds")
    parser.add_argument(
        "--recorder", action=argparse.BooleanOptionalAction, default=True, help="hold the recorder (default yes)"
    )
    parser.add_argument(
        "--simulator", action=argparse.BooleanOptionalAction, default=True, help="hold the simulator (default yes)"
    )
    args = parser.parse_args(argv)
    if not (args.recorder or args.simulator or args.leader or args.followers):
        parser.error("no node to run: give --leader, --followers, or keep the recorder or the simulator")
    return args


def node_names(args) -> list[str]:
    """The fully qualified names of the nodes the process holds, in the order it builds them."""
    names = ["/recorder"] if args.recorder else []
    names += ["/simulator"] if args.simulator else []
    names += [f"/{args.leader}/controller"] if args.leader else []
    return names + [f"/{follower}/controller" for follower in args.followers]


def main(argv: list[str] | None = None) -> int:

    argv = sys.argv if argv is None else argv
    own = argv[1 : argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    args = parse_args(own)

    def make_nodes(context):
        def built(name: str, make):
            try:
                return make()
            except (ValueError, OSError) as exc:  # say which node, as its own process would
                raise ValueError(f"{name}: {exc}") from exc

        for name in node_names(args):
            if name == "/recorder":
                yield built(name, lambda: RecorderNode(context=context))
            elif name == "/simulator":
                yield built(name, lambda: SimulatorNode(context=context))
            elif name == f"/{args.leader}/controller":
                yield built(name, lambda: LeaderNode(context=context, namespace=f"/{args.leader}"))
            else:
                namespace = name.removesuffix("/controller")
                yield built(name, lambda ns=namespace: FollowerNode(context=context, namespace=ns))

    return run_nodes(make_nodes, [argv[0], *argv[len(own) + 1 :]], "cmas_tools.launch.team_process")


if __name__ == "__main__":
    sys.exit(main())

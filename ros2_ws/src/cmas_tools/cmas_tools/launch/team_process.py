"""A whole run's nodes in one process: ``cmas run --one-process``.

The recorder, the simulator, the leader and every follower are the very nodes ``cmas run``
otherwise starts one per process, with the same parameters (the run's ``--params-file``, read by
each node under its own name), on one context and one executor, as ROS composition would run
them. They still talk only over ROS topics; what goes is the process boundary between robots
and its cost (docs/benchmarks.md). The process stops when the simulator completes: the other
nodes stop and flush, then the recorder drains and closes the bag.

    python -m cmas_tools.launch.team_process --leader ID --followers ID [ID ...] --ros-args --params-file FILE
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
    parser.add_argument("--leader", required=True, help="the leader's id (its namespace)")
    parser.add_argument("--followers", nargs="+", required=True, help="the followers' ids (their namespaces)")
    return parser.parse_args(argv)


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

        yield built("/recorder", lambda: RecorderNode(context=context))
        yield built("/simulator", lambda: SimulatorNode(context=context))
        yield built(f"/{args.leader}/controller", lambda: LeaderNode(context=context, namespace=f"/{args.leader}"))
        for follower in args.followers:
            yield built(f"/{follower}/controller", lambda f=follower: FollowerNode(context=context, namespace=f"/{f}"))

    return run_nodes(make_nodes, [argv[0], *argv[len(own) + 1 :]], "cmas_tools.launch.team_process")


if __name__ == "__main__":
    sys.exit(main())

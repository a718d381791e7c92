"""``cmas replay BAG``: republish a recorded run, or check the controllers against it.

    cmas replay BAG [--rate R] [--topics T ...] [--loop] [--domain-id N] [--delay S]
                    [--wait-for-subscribers S] [--viz] [--foxglove [--foxglove-port P] [--foxglove-host ADDR]]
    cmas replay BAG --check-controller [--gains FILE] [--tolerance TOL] [--json FILE]

**Republishing** (like ``ros2 bag play``): every message of the bag (or of ``--topics``), ``/clock``
included, is published as recorded (the CDR bytes, untouched) in log-time order, paced by the
recorded log times divided by ``--rate``. Each topic's publisher takes the QoS its recorded
publishers offered (channel metadata ``offered_qos_profiles``): reliability, durability,
liveliness, deadline and lifespan. History and depth are not carried by DDS discovery (recorded
as ``unknown``/0), so the player keeps the last ``--queue-depth`` messages (default 100). Nodes
that should follow the recorded simulated time run with ``use_sim_time``. ``--viz`` also starts
the visualisation node (:mod:`cmas_sim.viz_node`: paths and markers for RViz or Foxglove).
Discovery stays on this machine unless ``ROS_AUTOMATIC_DISCOVERY_RANGE`` says otherwise.
``--foxglove`` also serves what is republished (and the viz node's paths and markers) over the
Foxglove WebSocket protocol (:mod:`cmas_tools.live.foxglove_bridge`, foxglove-sdk), on
127.0.0.1:8765 unless ``--foxglove-host`` / ``--foxglove-port`` say otherwise.

**Checking** (``--check-controller``, no DDS at all): fresh leader and follower controllers are
fed the recorded odometry and time and their commands compared with the recorded ``cmd_vel``,
per robot (max and RMS difference); see :mod:`cmas_tools.analysis.replay_check`. ``--gains OTHER`` checks
the leader with another gain file (a changed controller shows a difference).

Exit codes (:mod:`cmas_tools.usage`): 0 done (check: every command reproduced within the
tolerance); 1 bad input (missing path, not MCAP, truncated bag, missing topics or run
description, bad option), one line on stderr; 2 the check found commands that differ by more
than the tolerance; 130, 143, 129 interrupted by SIGINT, SIGTERM, SIGHUP.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import rclpy
import yaml
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from cmas_common.atomic import OutputError, check_writable_file, write_json_atomic
from cmas_sim.viz_node import viz_parameters_from_topics
from cmas_tools.analysis.replay_check import DEFAULT_TOLERANCE, check_controllers
from cmas_tools.analysis.run_metrics import run_scenario
from cmas_tools.bag.reader import (
    BagError,
    BagIncompleteError,
    channel_qos,
    message_class,
    open_bag,
    read_messages,
    require_topics,
    topic_types,
)
from cmas_tools.launch import domains
from cmas_tools.launch.parameters import viz_parameters
from cmas_tools.launch.processes import Child, stop
from cmas_tools.live.foxglove_bridge import bridge_parameters, spawn_bridge
from cmas_tools.live.options import add_foxglove_arguments, check_foxglove_arguments
from cmas_tools.signals import signals_deferred, spin_once
from cmas_tools.usage import (
    EXIT_NEGATIVE,
    EXIT_OK,
    ArgumentParser,
    UsageError,
    gain_file,
    interrupt_exit_code,
    run_subcommand,
)

EXIT_DIFFERS = EXIT_NEGATIVE
INFINITE_NS = 9223372036854775807
MATCH_SETTLE_S = 0.5  # after --wait-for-subscribers sees every topic matched
MAX_QUEUE_DEPTH = 2**31 - 1  # a DDS history depth is a 32-bit signed integer


def parse_args(argv):
    parser = ArgumentParser(prog="cmas replay", description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", help="bag folder or .mcap file")
    parser.add_argument(
        "--rate", type=float, default=1.0, help="playback rate factor on the recorded timing (default 1)"
    )
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="republish only these topics (default: all)")
    parser.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    parser.add_domain_id_argument("to publish on")
    parser.add_argument("--delay", type=float, default=0.0, help="wall seconds to wait after creating the publishers")
    parser.add_argument(
        "--wait-for-subscribers",
        type=float,
        default=0.0,
        metavar="S",
        help="wait up to S wall seconds until every replayed topic has a subscriber (then 0.5 s more)",
    )
    parser.add_argument("--queue-depth", type=int, default=100, help="keep-last depth of each publisher (default 100)")
    parser.add_argument("--viz", action="store_true", help="also run the visualisation node (paths, markers)")
    add_foxglove_arguments(parser)
    parser.add_argument(
        "--allow-truncated",
        action="store_true",
        help="use the readable part of a truncated bag (a killed recorder) instead of refusing it",
    )
    parser.add_argument(
        "--check-controller",
        action="store_true",
        help="do not publish: recompute every agent's commands from the recorded odometry and compare",
    )
    parser.add_argument(
        "--gains",
        type=gain_file,
        help="with --check-controller: the leader's gain file (or package://...) to check (default: run/gains.json)",
    )
    parser.add_argument(
        "--tolerance",
        type=float,
        default=None,
        help="with --check-controller: largest accepted difference (default 1e-9)",
    )
    parser.add_argument("--json", help="with --check-controller: also write the comparison to this JSON file")
    args = parser.parse_args(argv)
    if not args.rate > 0:
        raise UsageError(f"--rate: expected a positive factor, got {args.rate:g}")
    if not 1 <= args.queue_depth <= MAX_QUEUE_DEPTH:
        raise UsageError(f"--queue-depth: expected 1..{MAX_QUEUE_DEPTH}, got {args.queue_depth}")
    for option, value in (("--delay", args.delay), ("--wait-for-subscribers", args.wait_for_subscribers)):
        if not (value >= 0 and math.isfinite(value)):
            raise UsageError(f"{option}: expected a finite number of seconds >= 0, got {value:g}")
    if args.tolerance is not None and not (args.tolerance >= 0 and math.isfinite(args.tolerance)):
        raise UsageError(f"--tolerance: expected a finite number >= 0, got {args.tolerance:g}")
    if (args.gains or args.tolerance is not None or args.json) and not args.check_controller:
        raise UsageError("--gains, --tolerance and --json go with --check-controller")
    check_foxglove_arguments(args)
    if args.foxglove and args.check_controller:
        raise UsageError("--foxglove serves a republished bag: it does not go with --check-controller")
    if args.json:
        try:  # before the check, not after it
            check_writable_file(args.json)
        except OutputError as exc:
            raise UsageError(f"--json: {exc}") from None
    return args


# -- QoS --------------------------------------------------------------------------------------
def qos_from_recorded(profiles: list[dict], depth: int):
    """The publisher QoS for a topic whose recorded publishers offered ``profiles`` (rosbag2 YAML
    dicts): reliable only if every one was, transient-local only if every one was, the first
    profile's liveliness, deadline and lifespan; keep-last ``depth``."""

    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth)
    if not profiles:
        return qos  # nothing recorded: rclpy's defaults (reliable, volatile)
    reliabilities = {str(p.get("reliability", "reliable")).lower() for p in profiles}
    durabilities = {str(p.get("durability", "volatile")).lower() for p in profiles}
    qos.reliability = ReliabilityPolicy.BEST_EFFORT if "best_effort" in reliabilities else ReliabilityPolicy.RELIABLE
    qos.durability = (
        DurabilityPolicy.TRANSIENT_LOCAL if durabilities == {"transient_local"} else DurabilityPolicy.VOLATILE
    )
    first = profiles[0]
    liveliness = str(first.get("liveliness", "automatic")).lower()
    if liveliness == "manual_by_topic":
        qos.liveliness = LivelinessPolicy.MANUAL_BY_TOPIC
    elif liveliness == "automatic":
        qos.liveliness = LivelinessPolicy.AUTOMATIC

    def duration(value):
        if not isinstance(value, dict):
            return None
        ns = int(value.get("sec", 0)) * 1_000_000_000 + int(value.get("nsec", 0))
        return None if ns <= 0 or ns >= INFINITE_NS else Duration(nanoseconds=ns)

    for name in ("deadline", "lifespan", "liveliness_lease_duration"):
        d = duration(first.get(name))
        if d is not None:
            setattr(qos, name, d)
    return qos


# -- republishing -----------------------------------------------------------------------------
def replay(bag, topics: list[str], args, log=print) -> int:
    # a replay publishes a run's topics: it holds its domain like a run does
    lease = domains.lease_for_args(args, f"cmas replay {bag.path}", str(bag.path))
    try:
        return _replay(bag, topics, args, log)
    finally:
        if lease is not None:
            lease.release()


def _replay(bag, topics: list[str], args, log) -> int:
    types = topic_types(bag)

    context = rclpy.context.Context()
    # rclpy's own SIGINT handler would swallow Ctrl-C (it shuts contexts down, the loop would go on)
    rclpy.init(context=context, domain_id=args.domain_id, signal_handler_options=SignalHandlerOptions.NO)
    node = Node("cmas_replay", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    viz = foxglove = None
    published = 0
    try:
        if args.foxglove:
            foxglove = spawn_replay_foxglove(args)
            log(f"replay: live view on ws://{args.foxglove_host}:{args.foxglove_port} (Foxglove WebSocket)")
        publishers = {
            t: node.create_publisher(
                message_class(types[t]), t, qos_from_recorded(channel_qos(bag, t), args.queue_depth)
            )
            for t in topics
        }
        if args.viz:
            viz = spawn_viz(bag, args.domain_id)
        _wait_before_publishing(executor, publishers, args, log)
        span = (bag.end_ns - bag.start_ns) * 1e-9
        log(
            f"replay: {bag.folder or bag.path}: {sum(bag.topics[t].message_count for t in topics)} messages on "
            f"{len(topics)} topics, {span:.2f} s recorded, rate {args.rate:g}{', looping' if args.loop else ''}, "
            f"ROS_DOMAIN_ID={args.domain_id}"
        )
        wall_start = time.monotonic()
        while True:
            start_wall, start_log = time.monotonic(), None
            for message in read_messages(bag, topics, decode=False):
                if start_log is None:
                    start_log = message.log_time_ns
                due = start_wall + (message.log_time_ns - start_log) * 1e-9 / args.rate
                wait = due - time.monotonic()
                if wait > 0.002:
                    time.sleep(wait)
                publishers[message.topic].publish(bytes(message.message))
                published += 1
            if not args.loop:
                break
        played = time.monotonic() - wall_start
        for p in publishers.values():  # let reliable subscribers have the last messages
            p.wait_for_all_acked(timeout=Duration(seconds=2.0))
        log(f"replay: published {published} messages in {played:.2f} s")
        return EXIT_OK
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM / SIGHUP (cmas_tools.usage.SignalInterrupt)
        log(f"replay: interrupted after {published} messages", file=sys.stderr)
        return interrupt_exit_code(exc)
    finally:
        _stop_helpers(foxglove, viz, log)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _wait_before_publishing(executor, publishers: dict, args, log) -> None:
    """``--wait-for-subscribers`` (then a warning naming the topics nobody subscribed to, and
    :data:`MATCH_SETTLE_S` more), then ``--delay``, spinning ``executor`` meanwhile."""
    if args.wait_for_subscribers > 0:
        deadline = time.monotonic() + args.wait_for_subscribers
        while time.monotonic() < deadline and not all(p.get_subscription_count() for p in publishers.values()):
            spin_once(executor, 0.05)
        lonely = [t for t, p in publishers.items() if not p.get_subscription_count()]
        if lonely:
            log(
                f"replay: warning: no subscriber after {args.wait_for_subscribers:g} s on {', '.join(lonely)}",
                file=sys.stderr,
            )
        # A writer sees its reader before the reader has finished matching the writer; a
        # volatile reader would miss what is published in between.
        settle = time.monotonic() + MATCH_SETTLE_S
        while time.monotonic() < settle:
            spin_once(executor, 0.05)
    if args.delay > 0:
        end = time.monotonic() + args.delay
        while time.monotonic() < end:
            spin_once(executor, min(0.05, max(0.0, end - time.monotonic())))


def _stop_helpers(foxglove: Child | None, viz: Child | None, log) -> None:
    """Stop the live view and the visualisation node (either may be None) and remove their
    temporary files; a visualisation node that failed is a warning with the end of its log."""
    if foxglove is not None:
        with signals_deferred("replay: already stopping the live view"):  # its temporary files go too
            stop([foxglove], grace=10.0)
            foxglove.log.unlink(missing_ok=True)
            foxglove.log.with_suffix(".yaml").unlink(missing_ok=True)
    if viz is not None:
        stop([viz], grace=5.0)
        if viz.process.returncode not in (0, -signal.SIGINT):
            log(
                f"replay: warning: the visualisation node exited with code {viz.process.returncode}:\n{viz.tail()}",
                file=sys.stderr,
            )
        viz.log.unlink(missing_ok=True)
        viz.log.with_suffix(".yaml").unlink(missing_ok=True)


def spawn_viz(bag, domain_id: int):
    """The visualisation node as a child process, configured from the bag's run description."""

    try:
        scenario = run_scenario(bag)  # the run's own graph
    except BagError as exc:
        print(f"replay: the visualisation shows no graph edges: {exc}", file=sys.stderr)
        scenario = None
    values = viz_parameters(scenario) if scenario is not None else viz_parameters_from_topics(list(bag.topics))
    folder = Path(os.environ.get("TMPDIR", "/tmp"))
    params_file = folder / f"cmas-replay-viz-{os.getpid()}.yaml"
    params_file.write_text(yaml.safe_dump({"/cmas_viz": {"ros__parameters": values}}))
    log = folder / f"cmas-replay-viz-{os.getpid()}.log"
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(domain_id),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
    }
    with open(log, "w") as handle:
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "cmas_sim.viz_node",
                "--ros-args",
                "-r",
                "__node:=cmas_viz",
                "--params-file",
                str(params_file),
            ],
            stdout=handle,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
        )
    return Child("viz", process, log)


def spawn_replay_foxglove(args):
    """The live-view bridge for a replay, on the replay's domain (parameters in a temporary file)."""
    folder = Path(os.environ.get("TMPDIR", "/tmp"))
    params_file = folder / f"cmas-replay-foxglove-{os.getpid()}.yaml"
    values = bridge_parameters(args.foxglove_host, args.foxglove_port)
    params_file.write_text(yaml.safe_dump({"/foxglove_bridge": {"ros__parameters": values}}))
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(args.domain_id),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
        "PYTHONUNBUFFERED": "1",
    }
    return spawn_bridge(params_file, folder, env, log_name=f"cmas-replay-foxglove-{os.getpid()}")


# -- checking ---------------------------------------------------------------------------------
def check(bag, args) -> int:
    tolerance = DEFAULT_TOLERANCE if args.tolerance is None else args.tolerance
    report = check_controllers(bag, args.gains, tolerance)
    print(report.render())
    if args.json:
        write_json_atomic(Path(args.json), report.as_dict())
    return EXIT_OK if report.passed else EXIT_DIFFERS


def command(argv: list[str]) -> int:
    """``cmas replay`` on ``argv``: its exit code; bad input raises :class:`UsageError`."""

    args = parse_args(argv)
    try:
        bag = open_bag(args.bag, allow_truncated=args.allow_truncated)
        if bag.truncation is not None:
            print(f"replay: warning: truncated bag: {bag.truncation.describe()}", file=sys.stderr)
        if args.check_controller:
            return check(bag, args)
        topics = list(args.topics) if args.topics else sorted(bag.topics)
        require_topics(bag, topics)
        return replay(bag, topics, args)
    except BagIncompleteError as exc:
        raise UsageError(exc.message("pass --allow-truncated")) from None
    except BagError as exc:
        raise UsageError(str(exc)) from None
    except (OSError, ValueError) as exc:
        raise UsageError(f"{args.bag}: {exc}") from None


def main(argv: list[str] | None = None) -> int:
    """:func:`command` with the exit codes, errors and signals of :mod:`cmas_tools.usage`."""
    return run_subcommand("replay", command, argv)


if __name__ == "__main__":
    sys.exit(main())

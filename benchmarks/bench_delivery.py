"""Benchmark (not a test): what one delivered message costs the process that receives it.

A source process publishes one message type on three topics at 50 Hz each, with cmas's publisher
QoS; a sink process subscribes to them with cmas's subscription QoS and an empty callback,
spinning as every cmas node does (``cmas_common.runner.run_nodes``: events executor, ``spin_once``). The
sink's CPU (all its threads: DDS transport, executor, conversion to Python) per message received
is the cost of one delivery, set against the cost of only converting the same message to Python
(``deserialize_message``), measured in the same sink. This is the unit the mission's CPU is made
of (docs/benchmarks.md, "Distributed runtime").

    .venv/bin/python benchmarks/bench_delivery.py [--seconds 15] [--rounds 3] [--write docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time

from benchdoc import REPO, measured_on, write_section

SECTION = "## Cost of one delivered message"
TYPES = {
    "Odometry": ("nav_msgs.msg", "Odometry"),
    "Twist": ("geometry_msgs.msg", "Twist"),
    "AgentState": ("cmas_msgs.msg", "AgentState"),
}
TOPICS, RATE_HZ = 3, 50.0


def message_type(name: str):
    module, cls = TYPES[name]
    return getattr(__import__(module, fromlist=[cls]), cls)


def source(type_name: str, seconds: float) -> int:
    """Publish ``type_name`` on TOPICS topics at RATE_HZ each, back to back, for ``seconds``."""
    import rclpy

    from cmas_common.qos import PUBLISHED_QOS

    rclpy.init()
    stop = []  # the parent's SIGTERM ends the loop, not the context under a publish
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    node = rclpy.create_node(f"delivery_source_{os.getpid()}")
    msg_type = message_type(type_name)
    publishers = [node.create_publisher(msg_type, f"/delivery/t{i}", PUBLISHED_QOS) for i in range(TOPICS)]
    deadline = time.monotonic() + 30.0
    while any(p.get_subscription_count() < 1 for p in publishers):
        if time.monotonic() > deadline:
            sys.exit("bench: source: the sink never matched")
        time.sleep(0.05)
    next_time, end = time.monotonic(), time.monotonic() + seconds
    while time.monotonic() < end and not stop:
        for p in publishers:
            p.publish(msg_type())
        next_time += 1.0 / RATE_HZ
        time.sleep(max(0.0, next_time - time.monotonic()))
    node.destroy_node()
    rclpy.shutdown()
    return 0


def sink(type_name: str, seconds: float) -> int:
    """Receive for ``seconds`` after a warm-up; print CPU per message and the conversion's cost."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.serialization import deserialize_message, serialize_message

    from cmas_common.qos import DATA_QOS

    rclpy.init()
    node = rclpy.create_node(f"delivery_sink_{os.getpid()}")
    msg_type = message_type(type_name)
    received = [0]
    for i in range(TOPICS):
        node.create_subscription(
            msg_type, f"/delivery/t{i}", lambda _m: received.__setitem__(0, received[0] + 1), DATA_QOS
        )
    executor = EventsExecutor()
    executor.add_node(node)
    warm_up_end = time.monotonic() + 30.0
    while received[0] < TOPICS * RATE_HZ and time.monotonic() < warm_up_end:  # a second of messages first
        executor.spin_once(timeout_sec=0.05)
    cpu0, wall0, count0 = time.process_time(), time.monotonic(), received[0]
    while time.monotonic() - wall0 < seconds:
        executor.spin_once(timeout_sec=0.05)
    cpu, count = time.process_time() - cpu0, received[0] - count0
    data, n = serialize_message(msg_type()), 20000
    t0 = time.process_time()
    for _ in range(n):
        deserialize_message(data, msg_type)
    convert = (time.process_time() - t0) / n
    print(f"{1e6 * cpu / max(count, 1):.1f} {1e6 * convert:.2f} {count}")
    node.destroy_node()
    rclpy.shutdown()
    return 0


def measure(type_name: str, seconds: float, domain_id: int) -> tuple[float, float, int]:
    """One source and one sink run; (CPU per delivered message, conversion alone, messages), µs."""
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id)}
    me = [sys.executable, __file__]
    src = subprocess.Popen(me + ["source", type_name, str(seconds + 6.0)], env=env)
    try:
        out = subprocess.run(
            me + ["sink", type_name, str(seconds)], env=env, capture_output=True, text=True, timeout=seconds + 90
        )
    finally:
        src.terminate()
        src.wait(timeout=30)
    if out.returncode != 0:
        sys.exit(f"bench: the {type_name} sink failed:\n{out.stderr}")
    per_message, convert, count = out.stdout.split()
    return float(per_message), float(convert), int(count)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=15.0, help="measured seconds per run")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--domain-id", type=int, default=93)
    parser.add_argument("--write", help="Markdown file whose section to replace (e.g. docs/benchmarks.md)")
    args = parser.parse_args()
    results = {name: [] for name in TYPES}
    for r in range(args.rounds):
        for name in TYPES:
            results[name].append(measure(name, args.seconds, args.domain_id))
            print(
                f"bench: round {r + 1}/{args.rounds}: {name}: {results[name][-1][0]:.0f} µs per message",
                file=sys.stderr,
            )
    med = statistics.median
    lines = [
        "| message | CPU of the receiving process per delivered message, each round [µs] | median [µs] "
        "| conversion to Python alone [µs] | delivery / conversion |",
        "|---|---|---|---|---|",
    ]
    for name, runs in results.items():
        per = med(r[0] for r in runs)
        conv = med(r[1] for r in runs)
        lines.append(
            f"| {name} | {', '.join(f'{r[0]:.0f}' for r in runs)} | {per:.0f} | {conv:.1f} | {per / conv:.0f}x |"
        )
    section = (
        f"{SECTION}\n\n{measured_on()}. "
        f"{args.rounds} rounds of {args.seconds:g} s per message type. Command:\n\n```\n"
        f".venv/bin/python benchmarks/bench_delivery.py --seconds {args.seconds:g} --rounds {args.rounds}\n```\n\n"
        f"One source process publishes the message on {TOPICS} topics at {RATE_HZ:g} Hz each (cmas's publisher "
        f"QoS); one sink process receives them with cmas's subscription QoS, an empty callback and cmas's spin "
        f"loop (events executor, `spin_once`). CPU: user + system time of the whole sink process (its DDS "
        f"threads included) over the messages it received; conversion: `deserialize_message` of the same "
        f"message in the same process, the part of a delivery that is Python's.\n\n" + "\n".join(lines) + "\n"
    )
    print(section)
    if args.write:
        write_section(SECTION, section, REPO / args.write)
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] in ("source", "sink"):
        role, type_name, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
        sys.exit(source(type_name, seconds) if role == "source" else sink(type_name, seconds))
    sys.exit(main())

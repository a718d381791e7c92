"""Stress: ``cmas run`` interrupted by SIGINT at random moments, where its runner spins with
subscriptions (the rule: every run exits 130, writes ``metrics.json``, prints no traceback and
leaves every external robot's last command zero).

Three kinds of run, one after the other, on one ROS domain, on loopback:

- ``external``: ``cmas run --external-robots`` beside tests/tools/standin_robots.py, whose
  odometry rate is drawn from ``--rates`` (the runner's own link hears every robot's odometry);
  a listener here, with the usual default QoS on every robot's ``cmd_vel``, keeps the last
  command each robot received, as its driver would;
- ``progress``: a lockstep run (``--speed 0``) of the paper scenario with ``--progress on`` (the
  runner hears ``/clock``);
- ``respawn``: a lockstep run of ``paper-faults`` with ``--respawn`` (the runner hears ``/clock``
  and every follower's state; follower_3 is killed at 3 s and restarted).

Each run gets SIGINT a random delay (uniform in ``0..--max-delay`` s) after its "run: started"
line. The last command is looked at for the external robots only: a simulated robot ends with
the simulator, which a run stops first (its agents send no final zero, cmas_common.agent_node).
One line per run, a summary; the exit status is 1 if any run broke the rule. Not part of the
suite::

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python benchmarks/stress_interrupts.py \\
        --runs 60 --domain-id 31 [--seed 1] [--rates 50,100,200,400] [--kinds external,progress,respawn]
        [--out DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CMAS = REPO / "scripts" / "cmas"
STANDIN = REPO / "tests" / "tools" / "standin_robots.py"
SCENARIOS = REPO / "ros2_ws" / "src" / "cmas_tools" / "scenarios"
EXTERNAL_ROBOTS = ["leader", "follower_1", "follower_2"]
KINDS = ("external", "progress", "respawn")
START_TIMEOUT_S = 240.0  # from launch to the "run: started" line, on a loaded machine
END_TIMEOUT_S = 180.0  # from SIGINT to the exit


@dataclass(frozen=True)
class Trial:
    index: int
    kind: str
    rate: float | None  # the stand-ins' odometry rate (Hz), external runs only
    delay: float  # s after "run: started" until SIGINT


@dataclass
class Outcome:
    trial: Trial
    exit_code: int | None
    status: str  # metrics.json's status, or "-" if none
    last: dict[str, tuple[float, float] | None]  # external robot -> (v, omega) of its last command
    note: str = ""

    @property
    def broken(self) -> list[str]:
        """How this run broke the rule (empty: it kept it)."""
        why = []
        if self.exit_code != 130:
            why.append(f"exit {self.exit_code}")
        if self.status == "-":
            why.append("no metrics.json")
        moving = [r for r, c in self.last.items() if c != (0.0, 0.0)]
        if moving:
            why.append("last command not zero: " + ", ".join(f"{r} {self.last[r]}" for r in moving))
        if self.note:
            why.append(self.note)
        return why


def plan(runs: int, kinds: list[str], rates: list[float], max_delay: float, seed: int) -> list[Trial]:
    """``runs`` trials of ``kinds``: with all three, two thirds external (the rates in turn) and a
    sixth each progress and respawn; shuffled, each with its delay."""
    rng = random.Random(seed)
    weights = {"external": 4, "progress": 1, "respawn": 1}
    total = sum(weights[k] for k in kinds)
    counts = {k: runs * weights[k] // total for k in kinds}
    counts[kinds[0]] += runs - sum(counts.values())
    drawn = [k for k in kinds for _ in range(counts[k])]
    rng.shuffle(drawn)
    trials, external = [], 0
    for index, kind in enumerate(drawn):
        rate = None
        if kind == "external":
            rate, external = rates[external % len(rates)], external + 1
        trials.append(Trial(index, kind, rate, round(rng.uniform(0.0, max_delay), 2)))
    return trials


def command(trial: Trial, out: Path, domain_id: int) -> list[str]:
    """The ``cmas run`` of ``trial``, long enough that only the SIGINT ends it."""
    common = ["--domain-id", str(domain_id), "--out", str(out), "--no-viz"]
    if trial.kind == "external":
        scenario = SCENARIOS / "external-robots.yaml"
        return [
            str(CMAS),
            "run",
            "--scenario",
            str(scenario),
            "--external-robots",
            "--duration",
            "60",
            "--progress",
            "off",
            *common,
        ]
    if trial.kind == "progress":
        return [
            str(CMAS),
            "run",
            "--scenario",
            "paper",
            "--speed",
            "0",
            "--duration",
            "120",
            "--progress",
            "on",
            *common,
        ]
    scenario = SCENARIOS / "paper-faults.yaml"
    return [str(CMAS), "run", "--scenario", str(scenario), "--speed", "0", "--duration", "60", "--respawn", "--progress", "off", *common]  # fmt: skip


class Listener:
    """A node hearing every external robot's ``cmd_vel`` with the usual default QoS (reliable,
    keep-last 10), spun in a thread of its own: the last command each robot received."""

    def __init__(self, domain_id: int):
        import rclpy
        from geometry_msgs.msg import Twist
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("stress_cmd_vel_listener", context=self.context)
        self.last: dict[str, tuple[float, float] | None] = {}
        self.lock = threading.Lock()
        for robot in EXTERNAL_ROBOTS:

            def on_cmd(msg: Twist, robot=robot) -> None:
                with self.lock:
                    self.last[robot] = (msg.linear.x, msg.angular.z)

            self.node.create_subscription(Twist, f"/{robot}/cmd_vel", on_cmd, 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        with contextlib.suppress(ExternalShutdownException):  # close() shut the context down
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)

    def reset(self) -> None:
        with self.lock:
            self.last = dict.fromkeys(EXTERNAL_ROBOTS)

    def commands(self) -> dict[str, tuple[float, float] | None]:
        with self.lock:
            return dict(self.last)

    def close(self) -> None:
        import rclpy

        rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=5)
        self.executor.shutdown()
        self.node.destroy_node()


def wait_for_line(log: Path, text: str, proc: subprocess.Popen, timeout: float) -> bool:
    """Whether ``text`` appears in ``log`` before ``proc`` exits or ``timeout`` s pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if text in log.read_text(errors="replace"):
            return True
        time.sleep(0.02)
    return text in log.read_text(errors="replace")


def metrics_status(out: Path) -> str:
    path = out / "bag" / "metrics.json"
    try:
        return str(json.loads(path.read_text()).get("status", "?"))
    except (OSError, ValueError):
        return "-"


def interrupt(proc: subprocess.Popen, log: Path, delay: float) -> tuple[int | None, str]:
    """SIGINT ``delay`` s after the run's "run: started" line; its exit code and a note on what
    went wrong on the way (empty if nothing)."""
    if not wait_for_line(log, "run: started", proc, START_TIMEOUT_S):
        proc.send_signal(signal.SIGINT)
        return wait_exit(proc), "never started"
    time.sleep(delay)
    if proc.poll() is not None:
        return proc.returncode, "ended before the SIGINT"
    proc.send_signal(signal.SIGINT)
    return wait_exit(proc), ""


def wait_exit(proc: subprocess.Popen) -> int | None:
    """The exit code of ``proc`` within :data:`END_TIMEOUT_S`; None if it hung: then SIGABRT, so
    that faulthandler (``PYTHONFAULTHANDLER``) writes every thread's stack to its log, and SIGKILL."""
    try:
        return proc.wait(timeout=END_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        return None


def run_trial(trial: Trial, folder: Path, domain_id: int, env: dict, listener: Listener) -> Outcome:
    """One interrupted run, with the stand-in robots for an external one."""
    out, log = folder / f"run-{trial.index:03d}", folder / f"run-{trial.index:03d}.log"
    standin = None
    if trial.kind == "external":
        listener.reset()
        with open(folder / f"standin-{trial.index:03d}.log", "w") as handle:
            standin = subprocess.Popen(
                [sys.executable, str(STANDIN), *EXTERNAL_ROBOTS, "--rate", str(trial.rate)],
                stdout=handle,
                stderr=subprocess.STDOUT,
                env=env,
            )
    try:
        with open(log, "w") as handle:
            proc = subprocess.Popen(
                command(trial, out, domain_id),
                stdout=handle,
                stderr=subprocess.STDOUT,
                env={**env, "PYTHONFAULTHANDLER": "1"},  # a hung run's stacks (wait_exit)
            )
        exit_code, note = interrupt(proc, log, trial.delay)
        if "Traceback" in log.read_text(errors="replace"):
            note = (note + "; " if note else "") + "a traceback in its output"
        last = {}
        if trial.kind == "external":
            time.sleep(1.0)  # the last zero command reaches the listener
            last = listener.commands()
        return Outcome(trial, exit_code, metrics_status(out), last, note)
    finally:
        if standin is not None:
            standin.send_signal(signal.SIGINT)
            try:
                standin.wait(timeout=10)
            except subprocess.TimeoutExpired:
                standin.kill()
                standin.wait()


def row(outcome: Outcome) -> str:
    t = outcome.trial
    rate = f"{t.rate:g}" if t.rate is not None else "-"
    zero = sum(1 for c in outcome.last.values() if c == (0.0, 0.0))
    zeros = f"{zero}/{len(outcome.last)}" if outcome.last else "-"
    verdict = "ok" if not outcome.broken else "BROKEN: " + "; ".join(outcome.broken)
    return (
        f"{t.index:3d}  {t.kind:8s}  {rate:>5s}  {t.delay:5.2f}  {outcome.exit_code!s:>4s}  "
        f"{outcome.status:11s}  {zeros:>4s}  {verdict}"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=60)
    parser.add_argument("--domain-id", type=int, default=31)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--rates", default="50,100,200,400", help="the stand-ins' odometry rates (Hz), in turn")
    parser.add_argument("--kinds", default=",".join(KINDS), help="the kinds of run, of " + ", ".join(KINDS))
    parser.add_argument("--max-delay", type=float, default=4.0, help="SIGINT within this many s after the start")
    parser.add_argument("--out", type=Path, default=None, help="keep the runs here (default: a temporary folder)")
    args = parser.parse_args(argv)
    env = {**os.environ, "ROS_DOMAIN_ID": str(args.domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    folder = args.out or Path(tempfile.mkdtemp(prefix="stress_interrupts_"))
    folder.mkdir(parents=True, exist_ok=True)
    kinds = [k for k in KINDS if k in args.kinds.split(",")]
    trials = plan(args.runs, kinds, [float(r) for r in args.rates.split(",")], args.max_delay, args.seed)
    started, load_before = time.strftime("%Y-%m-%d %H:%M"), os.getloadavg()
    print(f"stress_interrupts: {len(trials)} runs, domain {args.domain_id}, seed {args.seed}, runs in {folder}")
    print("  #  kind      rate   delay  exit  status       zero  verdict", flush=True)
    listener = Listener(args.domain_id)
    outcomes = []
    try:
        for trial in trials:
            outcomes.append(run_trial(trial, folder, args.domain_id, env, listener))
            print(row(outcomes[-1]), flush=True)
    finally:
        listener.close()
    broken = [o for o in outcomes if o.broken]
    by_kind = {k: sum(1 for o in outcomes if o.trial.kind == k) for k in KINDS}
    print(
        f"summary: {len(outcomes) - len(broken)} of {len(outcomes)} runs kept the rule (exit 130, metrics.json, no "
        f"traceback, every external robot's last command zero); broken {len(broken)}; by kind "
        + ", ".join(f"{k} {n}" for k, n in by_kind.items())
        + f"; started {started}, load average {load_before[0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
    )
    if args.out is None and not broken:
        shutil.rmtree(folder, ignore_errors=True)
    return 1 if broken else 0


if __name__ == "__main__":
    sys.exit(main())

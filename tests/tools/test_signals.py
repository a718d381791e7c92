"""Signals in cmas_tools: the handlers of ``interrupts_raise`` raise wherever the main thread is,
except inside ``rclpy_shield`` (spinning an executor), where a signal is noted and raised when the
outermost shield is left, in plain Python. A signal delivered while rclpy's C++ builds the
Python message a subscription takes is then the usual KeyboardInterrupt once ``spin_once``
returns, not pybind11's ``RuntimeError: Unable to convert call argument '0'``."""

from __future__ import annotations

import signal
import threading
import time

import pytest

from cmas_tools import signals
from cmas_tools.signals import (
    SignalInterrupt,
    interrupts_raise,
    rclpy_shield,
    signals_deferred,
    spin_once,
    spin_until_future_complete,
)
from cmas_tools.usage import EXIT_SIGHUP, EXIT_SIGINT, EXIT_SIGTERM, interrupt_exit_code, run_subcommand

SIGNALS = [(signal.SIGINT, EXIT_SIGINT), (signal.SIGTERM, EXIT_SIGTERM), (signal.SIGHUP, EXIT_SIGHUP)]


@pytest.fixture(autouse=True)
def no_signal_left():
    """Every test starts and ends with no shield open and no signal noted."""
    assert rclpy_shield.depth == 0 and not rclpy_shield.noted
    yield
    assert rclpy_shield.depth == 0 and not rclpy_shield.noted


class FakeExecutor:
    """An executor whose ``spin_once`` runs ``during`` (as rclpy runs a callback) and counts its calls."""

    def __init__(self, during=lambda: None):
        self.during = during
        self.calls = 0

    def spin_once(self, timeout_sec: float) -> None:
        self.calls += 1
        self.during()


class NeverDone:
    def done(self) -> bool:
        return False


# -- the shield, without ROS ------------------------------------------------------------------
@pytest.mark.parametrize("signum, code", SIGNALS)
def test_a_signal_inside_the_shield_is_raised_on_leaving_it(signum, code):
    reached = []
    with interrupts_raise(), pytest.raises(KeyboardInterrupt) as caught:
        with rclpy_shield:
            signal.raise_signal(signum)  # the handler runs here, at once
            reached.append("after the signal")  # the code inside goes on: nothing raised here
    assert reached == ["after the signal"]
    assert isinstance(caught.value, SignalInterrupt) == (signum != signal.SIGINT)
    assert interrupt_exit_code(caught.value) == code


def test_outside_the_shield_a_signal_raises_where_it_arrives():
    reached = []
    with interrupts_raise(), pytest.raises(SignalInterrupt):
        signal.raise_signal(signal.SIGTERM)
        reached.append("after the signal")
    assert not reached


def test_nested_shields_raise_when_the_outermost_is_left():
    left_inner = []
    with interrupts_raise(), pytest.raises(KeyboardInterrupt):
        with rclpy_shield:
            with rclpy_shield:
                signal.raise_signal(signal.SIGINT)
            left_inner.append(True)  # leaving the inner one raised nothing
    assert left_inner == [True]


def test_two_signals_in_one_shield_raise_the_first_once():
    with interrupts_raise():
        with pytest.raises(SignalInterrupt) as caught:
            with rclpy_shield:
                signal.raise_signal(signal.SIGTERM)
                signal.raise_signal(signal.SIGINT)
        assert caught.value.signum == signal.SIGTERM
        with rclpy_shield:  # nothing left over for the next shield
            pass


def test_signals_deferred_wins_over_a_shield():
    """A run stopping its nodes spins inside signals_deferred: a signal there is only noted by it,
    and leaving the shield raises nothing, then or later."""
    with interrupts_raise():
        with signals_deferred("stopping") as arrived:
            with rclpy_shield:
                signal.raise_signal(signal.SIGINT)
            signal.raise_signal(signal.SIGTERM)  # outside a shield too
        assert arrived == [signal.SIGINT, signal.SIGTERM]
        with rclpy_shield:
            pass


def test_a_shield_in_another_thread_does_not_hold_back_the_main_threads_signal():
    inside, leave = threading.Event(), threading.Event()

    def worker() -> None:
        with rclpy_shield:
            inside.set()
            leave.wait(30)

    thread = threading.Thread(target=worker)
    thread.start()
    try:
        inside.wait(30)
        with interrupts_raise(), pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
    finally:
        leave.set()
        thread.join()


def test_a_signal_during_a_callback_comes_after_spin_once_not_inside_the_callback():
    finished = []

    def callback() -> None:  # one of ours, run by the executor inside spin_once
        signal.raise_signal(signal.SIGINT)
        finished.append(True)

    executor = FakeExecutor(callback)
    with interrupts_raise(), pytest.raises(KeyboardInterrupt):
        spin_once(executor, 0.1)
    assert finished == [True] and executor.calls == 1


def test_spin_until_future_complete_raises_a_signal_between_two_steps():
    """Not at the end of the whole wait: the first step that saw it is the last."""
    executor = FakeExecutor(lambda: signal.raise_signal(signal.SIGTERM))
    with interrupts_raise(), pytest.raises(SignalInterrupt):
        spin_until_future_complete(executor, NeverDone(), timeout_sec=3600.0)
    assert executor.calls == 1


def test_spin_until_future_complete_stops_at_its_timeout():
    executor = FakeExecutor(lambda: time.sleep(0.01))
    spin_until_future_complete(executor, NeverDone(), timeout_sec=0.05)
    assert 1 <= executor.calls


@pytest.mark.parametrize("signum, code", SIGNALS)
def test_run_subcommand_gives_the_signals_exit_code_from_inside_a_shield(signum, code, capsys):
    def body(argv) -> int:
        spin_once(FakeExecutor(lambda: signal.raise_signal(signum)), 0.1)
        return 0

    assert run_subcommand("probe", body, []) == code
    assert f"cmas probe: interrupted by {signal.Signals(signum).name}" in capsys.readouterr().err


def test_the_previous_handlers_come_back():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with interrupts_raise():
        assert signal.getsignal(signal.SIGINT) is signals._on_signal
    assert {s: signal.getsignal(s) for s in before} == before


# -- rclpy: a signal while the message a subscription takes is being built ----------------------
@pytest.mark.ros
@pytest.mark.parametrize("executor_kind", ["single", "events"])
def test_a_signal_while_a_taken_message_is_built_is_the_signal(domain_id, monkeypatch, executor_kind):
    """cmas run's own watch of external robots' odometry (RobotLink, supervise_external), spun
    while SIGINT arrives inside the constructor of the Odometry message rclpy's C++ builds for the
    subscription: KeyboardInterrupt once spin_once returns, and the message reached the callback.
    Without the shield the exception is lost in pybind11 as a RuntimeError."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from support import SCENARIOS

    from cmas_tools.launch import external
    from cmas_tools.launch.parameters import odometry_topic
    from cmas_tools.scenario import load_scenario

    scenario = load_scenario(SCENARIOS / "external-robots.yaml")
    robot = scenario.robot_ids[0]
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("signal_probe", context=context)
    executor = EventsExecutor(context=context) if executor_kind == "events" else SingleThreadedExecutor(context=context)
    try:
        link = external.RobotLink(node, scenario)
        odometry = Odometry()  # built before the trap is set: only rclpy builds Odometry from here on
        publisher = node.create_publisher(Odometry, odometry_topic(scenario, robot, True), 10)
        node.create_timer(0.01, lambda: publisher.publish(odometry))
        executor.add_node(node)
        built = []
        plain_init = Odometry.__init__

        def init_with_a_signal(self, **kwargs) -> None:
            if not built:
                signal.raise_signal(signal.SIGINT)  # as if Ctrl-C came now: the handler runs here
            built.append(True)
            plain_init(self, **kwargs)

        monkeypatch.setattr(Odometry, "__init__", init_with_a_signal)
        with interrupts_raise(), pytest.raises(KeyboardInterrupt) as caught:
            external.supervise_external(executor, [], link, time.time() + 60.0, odom_loss=60.0, watch=None)
        monkeypatch.undo()
        assert type(caught.value) is KeyboardInterrupt and interrupt_exit_code(caught.value) == EXIT_SIGINT
        assert built and link.heard[robot].count >= 1, "the message whose construction was interrupted arrived"
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)

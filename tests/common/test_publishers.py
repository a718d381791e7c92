"""The wait for the readers' acknowledgements at a node's end (cmas_common.publishers), with a
clock of the test's own: a reader that died holds each wait until its deadline."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from cmas_common import publishers


class Clock:
    def __init__(self):
        self.now = 0.0

    def monotonic(self) -> float:
        return self.now


def dead_reader(clock: Clock, waits: list[float]):
    """A publisher whose reader died: every wait runs to its timeout and fails."""

    def wait_for_all_acked(timeout):
        seconds = timeout.nanoseconds / 1e9
        waits.append(seconds)
        clock.now += seconds
        return False

    return SimpleNamespace(publisher=SimpleNamespace(wait_for_all_acked=wait_for_all_acked), sealed=False)


@pytest.fixture
def clock(monkeypatch) -> Clock:
    clock = Clock()
    monkeypatch.setattr(publishers, "time", SimpleNamespace(monotonic=clock.monotonic))
    return clock


def test_each_node_alone_waits_out_a_dead_reader_for_its_whole_budget(clock):
    waits: list[float] = []
    nodes = [[dead_reader(clock, waits)], [dead_reader(clock, waits)]]
    assert not any(publishers.wait_for_acknowledgements(node, budget=2.0) for node in nodes)
    assert waits == [2.0, 2.0] and clock.now == 4.0
    assert all(p.sealed for node in nodes for p in node)


def test_the_nodes_of_one_process_wait_out_a_dead_reader_once(clock):
    """finish_nodes' shared deadline: the second node's wait ends when the first one's did."""
    waits: list[float] = []
    nodes = [[dead_reader(clock, waits), dead_reader(clock, waits)], [dead_reader(clock, waits)]]
    with publishers.shared_deadline(2.0):
        assert not any(publishers.wait_for_acknowledgements(node) for node in nodes)
    assert waits == [2.0, 0.0, 0.0] and clock.now == 2.0
    assert publishers._shared_deadline is None  # only within it

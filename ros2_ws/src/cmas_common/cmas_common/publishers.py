"""Publishers that count what they sent, and the wait for their readers' acknowledgements.

A run checks that its bag holds every message each node published: the counts come from here.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterable, Iterator

from rclpy.duration import Duration

from cmas_common.qos import PUBLISHED_QOS

#: How long, in all, a stopping node waits for its readers (the recorder) to acknowledge what it
#: sent: unacknowledged samples die with the process. A reader that died without saying goodbye
#: holds the wait until its deadline, so it is bounded (cmas run's stop grace allows for it).
ACK_WAIT_S = 5.0


class CountingPublisher:
    """A publisher that counts what it sent (the run checks the bag holds every message). Once
    ``sealed`` (its node finishing) it sends nothing more, so the count stays the truth."""

    def __init__(self, node, msg_type, topic: str, qos=PUBLISHED_QOS):
        self.publisher = node.create_publisher(msg_type, topic, qos)
        self.count = 0
        self.sealed = False

    @property
    def topic(self) -> str:
        return self.publisher.topic_name

    def publish(self, msg) -> None:
        if self.sealed:
            return
        self.publisher.publish(msg)
        self.count += 1


def publication_counts(publishers: Iterable[CountingPublisher]) -> dict[str, int]:
    """topic -> messages sent, of each publisher."""
    return {p.topic: p.count for p in publishers}


#: The one deadline of the nodes of a process that finish one after another (:func:`shared_deadline`).
_shared_deadline: float | None = None


@contextlib.contextmanager
def shared_deadline(budget: float = ACK_WAIT_S) -> Iterator[None]:
    """Within it, every :func:`wait_for_acknowledgements` ends by one deadline ``budget`` s from
    now: the nodes of one process finishing in turn wait out a dead reader once, not once each
    (cmas_common.runner.finish_nodes)."""
    global _shared_deadline
    _shared_deadline = time.monotonic() + budget
    try:
        yield
    finally:
        _shared_deadline = None


def wait_for_acknowledgements(publishers: Iterable[CountingPublisher], budget: float = ACK_WAIT_S) -> bool:
    """Seal ``publishers`` (they send nothing more), then wait until every reader acknowledged
    what they sent, at most ``budget`` seconds in all (or until the process's
    :func:`shared_deadline`); return whether they all did. A node calls it when it finishes,
    before writing its counts."""
    publishers = list(publishers)
    for p in publishers:
        p.sealed = True
    deadline = time.monotonic() + budget if _shared_deadline is None else _shared_deadline
    acked = True
    for p in publishers:
        remaining = max(0.0, deadline - time.monotonic())
        acked = p.publisher.wait_for_all_acked(timeout=Duration(seconds=remaining)) and acked
    return acked

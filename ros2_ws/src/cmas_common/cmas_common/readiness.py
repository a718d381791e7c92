"""Whether a node's writers and readers are matched: the gate before a run's clock starts.

The data topics are reliable and *volatile* (see :mod:`cmas_common.qos`): a late joiner such as
``ros2 topic echo`` sees the present, and nothing is lost only if every writer-reader pair of the
run is matched before the first message. Discovery matches each pair on its own schedule, on each
side on its own (the graph showing a node is not enough, nor a reader seeing its writer), so each
node answers ``~/ready`` (std_srvs/Trigger) from its own endpoints: every publisher with at least
its expected readers, every subscription with at least its expected writers. ``cmas run`` asks
every node before it starts the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from std_srvs.srv import Trigger


@dataclass
class MatchGate:
    """The endpoints of one node that must be matched, and how many peers each needs."""

    publishers: list[tuple[Publisher, int]] = field(default_factory=list)
    subscriptions: list[tuple[Subscription, int]] = field(default_factory=list)

    def expect_readers(self, publisher: Publisher, readers: int) -> None:
        if readers > 0:
            self.publishers.append((publisher, readers))

    def expect_writers(self, subscription: Subscription, writers: int = 1) -> None:
        if writers > 0:
            self.subscriptions.append((subscription, writers))

    def unmatched(self) -> list[str]:
        """Each endpoint short of its peers, as "topic (matched/expected readers|writers)"."""
        missing = [
            f"{p.topic_name} ({p.get_subscription_count()}/{n} readers)"
            for p, n in self.publishers
            if p.get_subscription_count() < n
        ]
        missing += [
            f"{s.topic_name} ({s.get_publisher_count()}/{n} writers)"
            for s, n in self.subscriptions
            if s.get_publisher_count() < n
        ]
        return missing

    def serve(self, node: Node) -> None:
        """Answer ``~/ready`` on ``node``: success once nothing is unmatched."""

        def ready(request, response):
            missing = self.unmatched()
            response.success = not missing
            response.message = "matched" if not missing else "not matched yet: " + ", ".join(missing)
            return response

        node.create_service(Trigger, "~/ready", ready)

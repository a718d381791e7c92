"""The team-wide stop: one ``std_msgs/Empty`` on ``/cmas/stop``, from any host of the run's domain,
makes every agent send its robot a zero command and decide nothing more
(:class:`cmas_common.agent_node.AgentNode`); ``cmas run`` hears it too and ends the run
(``stopped``), and the recorder records it.

    ros2 topic pub --once /cmas/stop std_msgs/msg/Empty {}

A topic, not a service (``std_srvs/Trigger``): a stop is one event that every agent of every
host must get at once, which is what a topic is (one publish, every subscriber; no server, so
nothing but the agents themselves must be up for it to work: a robot carrying its own agent is
stopped with no ``cmas run`` anywhere); a service has one server and answers one client, so a
team's stop through it needs a relay that is one more thing to fail. The message carries
nothing (``std_msgs/Empty``, as the e-stop and ``~/reset`` topics of ROS 2 drivers): the stop has
no arguments, and who sent it is DDS's to say.

QoS: reliable, volatile, keep-last 10, what ``ros2 topic pub`` and ``create_publisher(Empty,
"/cmas/stop", 10)`` offer (a reliable reader: a lost stop would be retransmitted; a publisher
offering only best effort is not heard). Volatile: a stop reaches the agents running when it is
sent, not one started afterwards (``cmas run`` ends the run on a stop, so none starts afterwards
in a run).

Sent on: the sender's writer is new, and a volatile message reaches only the readers that have
matched it when it is sent (``ros2 topic pub --once`` waits for one). Discovery matches the run's
readers one by one, so a stop sent at once could reach some agents and not the others, or not
``cmas run``, which then would not end the run (seen: the agents stopped, the lockstep simulator
waited out ``command_wait`` at every step). So every agent, and ``cmas run``, sends the stop on
once, on first hearing it, from a writer of its own that the others' readers have matched since
before the start: one reader reached is the whole team reached. A bag holds the sender's stop and
those (N agents + 1).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: The topic of the team-wide stop (absolute: the whole team's, whatever an agent's namespace).
TEAM_STOP_TOPIC = "/cmas/stop"

#: Its subscribers' and publishers' QoS (the module docstring says why).
TEAM_STOP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

"""The QoS profiles of a run's data topics (odom, cmd_vel, state, tracking_error, /clock), of an
agent's odom and cmd_vel when its robot is outside cmas (Gazebo, a real robot), and of /tf and
/tf_static."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Subscriptions to the data topics of a run (odom, cmd_vel, state, tracking_error, /clock):
#: reliable, volatile, keep-last 10. Reliable because a follower's consensus input and the
#: recorded bag must not lose messages silently; a lost odometry or command is then a detected
#: fault (stale data), not noise. Keep-last 10 holds a few control periods of backlog without
#: unbounded memory. Volatile: an agent never receives old commands or states on joining late.
DATA_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: Publishers of those topics: reliable, volatile, keep-last 1000. A reliable writer only
#: resends what is still in its history: 1000 samples (20 s at 50 Hz) let a reader that falls
#: behind, such as the recorder of a run at full speed, catch up without losing a message, where
#: 10 would be overwritten. Volatile, so a late joiner (``ros2 topic echo`` started mid-run, which
#: takes the publishers' durability) gets the present, never the oldest of 1000 kept samples;
#: nothing is lost because a run's clock starts only once every writer-reader pair of its topics
#: is matched, on both sides (:mod:`cmas_common.readiness`).
PUBLISHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: An agent's subscription to its robot's odometry when the odometry comes from outside cmas (an
#: external simulator such as Gazebo through ros_gz_bridge, or a real robot's driver; ``cmas run
#: --external-robots``): best effort, volatile, keep-last 10. A best-effort reader matches every
#: writer, reliable (ros_gz_bridge, diff_drive_controller, the TurtleBot3 node publish odometry
#: with the default reliable QoS) or best effort (drivers publishing with the sensor-data
#: profile), where a reliable reader would not match a best-effort writer and hear nothing. A lost
#: odometry sample is a skipped decision (the next one is 20 ms later at 50 Hz); a lasting silence
#: is the watchdog's (``odom_timeout``).
ROBOT_ODOM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)

#: An agent's ``cmd_vel`` publisher to a robot outside cmas: reliable, volatile, keep-last 10, the
#: profile of rclpy's and rclcpp's ``create_publisher(Twist, "cmd_vel", 10)`` that Nav2's
#: controller server, teleop_twist_keyboard and ros_gz_bridge use. A reliable writer matches both
#: reliable and best-effort readers. Depth 10, not :data:`PUBLISHED_QOS`'s 1000: a robot's link
#: that drops for a while must not receive seconds of old velocity commands replayed from the
#: writer's history when it comes back.
ROBOT_COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: ``/tf``: tf2's broadcaster's QoS (reliable, volatile, keep-last 100), so RViz, Foxglove and tf2
#: listeners match it.
TF_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: ``/tf_static`` and the robots' ``robot_description``: tf2's static broadcaster's QoS (reliable,
#: transient local, keep-last 1), so a reader that joins late still gets the one message.
TF_STATIC_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

"""The follower node's own parameters (:class:`cmas_follower.follower_node.FollowerNode`; those
of every agent are in :mod:`cmas_common.agent_parameters`), as tables (ROS-free: the scenario
layer takes its defaults from here).

Two sections are optional and have no defaults: the switching graph (``graph_schedule.times``,
``.sources``, ``.weights``: :meth:`cmas_follower.topology.FollowerSchedule.parameters`) and the
impaired network (``network.seed``, and for each source the follower hears the channel
``network.from.<source>.*`` of :meth:`cmas_common.impairments.ChannelSpec.as_dict`:
:func:`channel_parameters`, declared only when ``network.seed`` is given)."""

from __future__ import annotations

import math

from cmas_common.impairments import MAX_SEED
from cmas_common.parameters import ParameterSpec, Table

INF = math.inf
PROBABILITY = (0.0, 1.0)

PARAMETERS: Table = (
    ParameterSpec("leader_id", "leader", "the leader's id (its states are /<leader_id>/state)"),
    ParameterSpec("leader_weight", 0.0, "m_i: the weight of the leader's state (0: not heard)", range=(0.0, INF)),
    ParameterSpec("neighbours", [""], "the ids of the neighbours heard ([''] : none)"),
    ParameterSpec(
        "neighbour_weights", [0.0], "a_ij: one weight per neighbour, in the same order", constraints="each >= 0"
    ),
    ParameterSpec("initial_speed", 0.0, "v_i(0): the speed state at the start", "m/s"),
    ParameterSpec(
        "neighbour_timeout", 0.5, "a source's state older than this stops the robot (positive)", "s", (0.0, INF)
    ),
    ParameterSpec(
        "network_report_period", 1.0, "simulated time between two diagnostics reports (positive)", "s", (0.0, INF)
    ),
    ParameterSpec("diagnostics_readers", 0, "readers of diagnostics awaited by ~/ready", range=(0, 2**31 - 1)),
    ParameterSpec(
        "protocol",
        "paper",
        "paper: Section 5's consensus; formation: drive to the place",
        constraints="paper or formation",
    ),
    ParameterSpec("observer", False, "run the distributed leader observer (always on in the formation protocol)"),
    ParameterSpec("observer_gain", 5.0, "k: the observer's correction rate per unit weight", "1/s", (0.0, INF)),
    ParameterSpec(
        "place",
        [0.0, 0.0],
        "[a_x, a_y]: the follower's place in the leader's frame (formation)",
        "m",
        constraints="two finite numbers",
    ),
    ParameterSpec(
        "formation_gains",
        [1.0, 25.0, 10.0],
        "[k_x, k_y, k_theta] of the tracking law (formation)",
        "1/s, 1/m^2, 1/m",
        constraints="three positive numbers",
    ),
)

#: The switching graph (absent: the graph of leader_weight / neighbours holds throughout).
SCHEDULE: Table = (
    ParameterSpec(
        "graph_schedule.times", None, "the switches' simulated times s_1, s_2, ...", "s", kind="double_array"
    ),
    ParameterSpec("graph_schedule.sources", None, "every source heard in some graph", kind="string_array"),
    ParameterSpec(
        "graph_schedule.weights",
        None,
        "row k - 1 = graph k's weight of each source (0: not heard), rows concatenated",
        kind="double_array",
        constraints="each >= 0, one per switch time and source",
    ),
)

#: The impaired network's seed (absent: states are taken as they arrive).
NETWORK: Table = (
    ParameterSpec(
        "network.seed",
        None,
        "the seed of every edge's delay, loss and duplication",
        range=(0, MAX_SEED),
        kind="integer",
    ),
)


def channel_parameters(source: str) -> Table:
    """The parameters of the inbound channel from ``source``: ``network.from.<source>.*``."""
    at = f"network.from.{source}."
    of = f"the states from {source}"
    return (
        ParameterSpec(
            at + "delay.model", None, f"{of}: the delay's model", kind="string", constraints="none, fixed or uniform"
        ),
        ParameterSpec(at + "delay.value", None, f"{of}: the fixed delay", "s", (0.0, INF), kind="double"),
        ParameterSpec(at + "delay.low", None, f"{of}: the uniform delay's low end", "s", (0.0, INF), kind="double"),
        ParameterSpec(at + "delay.high", None, f"{of}: the uniform delay's high end", "s", (0.0, INF), kind="double"),
        ParameterSpec(
            at + "loss.model",
            None,
            f"{of}: the loss's model",
            kind="string",
            constraints="none, bernoulli or gilbert_elliott",
        ),
        ParameterSpec(at + "loss.p", None, f"{of}: bernoulli: the loss probability", range=PROBABILITY, kind="double"),
        ParameterSpec(
            at + "loss.p_good_to_bad", None, f"{of}: gilbert_elliott: P(good -> bad)", range=PROBABILITY, kind="double"
        ),
        ParameterSpec(
            at + "loss.p_bad_to_good", None, f"{of}: gilbert_elliott: P(bad -> good)", range=PROBABILITY, kind="double"
        ),
        ParameterSpec(
            at + "loss.loss_in_good",
            None,
            f"{of}: gilbert_elliott: loss in the good state",
            range=PROBABILITY,
            kind="double",
        ),
        ParameterSpec(
            at + "loss.loss_in_bad",
            None,
            f"{of}: gilbert_elliott: loss in the bad state",
            range=PROBABILITY,
            kind="double",
        ),
        ParameterSpec(
            at + "duplicate",
            None,
            f"{of}: the probability a delivered state comes twice",
            range=PROBABILITY,
            kind="double",
        ),
        ParameterSpec(at + "silence", None, f"{of}: windows dropped, flat [start, end, ...]", "s", kind="double_array"),
    )

"""Every parameter of every node is described, and rclpy itself refuses a wrong type or range.

The nodes of a run (the simulator, the leader, the followers with an impaired network and with a
switching graph, the viz node, the recorder, the Foxglove bridge) are built in one context from the
parameters ``cmas run`` writes (:func:`cmas_tools.launch.parameters.node_parameters`), and a client
node reads them through rclpy's parameter services (``ListParameters``, ``DescribeParameters``,
``SetParameters``), as ``ros2 param describe`` and ``ros2 param set`` do.
"""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.ros

#: rclpy's own parameters of every node (declared by rclpy without a description: not cmas's).
RCLPY_OWN = {"use_sim_time", "start_type_description_service"}


def call(executor, spin, node, service_type, service: str, request, timeout: float = 10.0):
    """The response of one service call from ``node`` (the executor spun until it comes)."""
    client = node.create_client(service_type, service)
    try:
        assert client.wait_for_service(timeout_sec=timeout), f"{service} not offered"
        future = client.call_async(request)
        assert spin(executor, future.done, timeout=timeout), f"{service} did not answer"
        return future.result()
    finally:
        node.destroy_client(client)


def described(executor, spin, client, node_name: str) -> dict:
    """{name: ParameterDescriptor} of every parameter ``node_name`` lists."""
    from rcl_interfaces.srv import DescribeParameters, ListParameters

    listed = call(executor, spin, client, ListParameters, f"{node_name}/list_parameters", ListParameters.Request())
    names = list(listed.result.names)
    reply = call(
        executor,
        spin,
        client,
        DescribeParameters,
        f"{node_name}/describe_parameters",
        DescribeParameters.Request(names=names),
    )
    assert [d.name for d in reply.descriptors] == names
    return {d.name: d for d in reply.descriptors}


def run_nodes(ros_context, tmp_path):
    """The nodes of a paper-lossy run, a follower of paper-switching (namespace ``/switching_1``),
    the viz node, the recorder and the Foxglove bridge, with their parameter tables by node name."""
    from cmas_follower.follower_node import FollowerNode
    from cmas_leader.leader_node import LeaderNode
    from cmas_sim.sim_node import SimulatorNode
    from cmas_sim.viz_node import VizNode
    from cmas_tools.bag.recorder_node import RecorderNode
    from cmas_tools.launch.parameters import as_parameter_overrides, node_parameters, node_tables
    from cmas_tools.scenario import load_scenario

    lossy, switching = load_scenario("paper-lossy"), load_scenario("paper-switching")
    assert lossy.network is not None and switching.graph_schedule is not None
    params = node_parameters(lossy, tmp_path, lossy.leader.gains, lossy.duration)
    tables = node_tables(lossy)

    def overrides(name, of=params):
        return as_parameter_overrides(of[name]["ros__parameters"])

    nodes = {
        "/simulator": SimulatorNode(context=ros_context, parameter_overrides=overrides("/simulator")),
        "/leader/controller": LeaderNode(
            context=ros_context, namespace="/leader", parameter_overrides=overrides("/leader/controller")
        ),
        "/cmas_viz": VizNode(context=ros_context, parameter_overrides=overrides("/cmas_viz")),
        "/recorder": RecorderNode(context=ros_context, parameter_overrides=overrides("/recorder")),
    }
    for f in lossy.followers:
        name = f"/{f.id}/controller"
        nodes[name] = FollowerNode(context=ros_context, namespace=f"/{f.id}", parameter_overrides=overrides(name))
    scheduled = node_parameters(switching, tmp_path / "switching", None, switching.duration)
    nodes["/switching_1/controller"] = FollowerNode(
        context=ros_context,
        namespace="/switching_1",
        parameter_overrides=overrides("/follower_1/controller", scheduled),
    )
    tables["/switching_1/controller"] = node_tables(switching)["/follower_1/controller"]
    try:
        from cmas_tools.live.foxglove_bridge import PARAMETERS, FoxgloveBridge, bridge_parameters

        bridge = bridge_parameters("127.0.0.1", 0)
        nodes["/foxglove_bridge"] = FoxgloveBridge(
            context=ros_context, parameter_overrides=as_parameter_overrides(bridge)
        )
        tables["/foxglove_bridge"] = PARAMETERS
    except OSError:  # foxglove-sdk not installed: the bridge is not part of this run
        pass
    return nodes, tables


def test_every_parameter_of_every_node_has_a_description(ros_context, executor, spin, tmp_path):
    from rclpy.node import Node

    nodes, tables = run_nodes(ros_context, tmp_path)
    client = Node("describer", context=ros_context)
    for node in [*nodes.values(), client]:
        executor.add_node(node)
    try:
        for name in nodes:
            descriptors = described(executor, spin, client, name)
            ours = {n: d for n, d in descriptors.items() if n not in RCLPY_OWN}
            assert sorted(ours) == sorted(spec.name for spec in tables[name]), f"{name}: declared from its table"
            undescribed = [n for n, d in ours.items() if not d.description.strip()]
            assert not undescribed, f"{name}: no description for {undescribed}"
            assert all(d.read_only for n, d in ours.items() if n != "mission_start"), f"{name}: read once, read-only"
        leader = described(executor, spin, client, "/leader/controller")
        assert leader["control_rate"].description.endswith("[Hz]"), "the unit in the description"
        assert leader["control_rate"].floating_point_range[0].from_value == 0.0
        assert not leader["mission_start"].read_only, "cmas run sets it while the agent runs"
        assert "reference.radius" in leader and "kanayama.ky" in leader
        follower = described(executor, spin, client, "/follower_1/controller")
        assert "network.from.leader.loss.p" in follower, "the channel of each source heard"
        assert "graph_schedule.times" in described(executor, spin, client, "/switching_1/controller")
        if "/foxglove_bridge" in nodes:
            assert described(executor, spin, client, "/foxglove_bridge")["port"].integer_range[0].to_value == 65535
    finally:
        for node in [*nodes.values(), client]:
            executor.remove_node(node)
            node.destroy_node()


def test_a_wrong_type_a_value_out_of_range_and_a_read_only_parameter_are_refused(ros_context, executor, spin):
    from rcl_interfaces.srv import SetParameters
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from cmas_leader.leader_node import LeaderNode

    circle = [Parameter("reference.type", value="circle"), Parameter("controller", value="kanayama")]
    leader = LeaderNode(context=ros_context, namespace="/leader", parameter_overrides=circle)
    client = Node("setter", context=ros_context)
    executor.add_node(leader)
    executor.add_node(client)

    def set_one(name, value, kind=None):
        parameter = Parameter(name, kind, value) if kind is not None else Parameter(name, value=value)
        request = SetParameters.Request(parameters=[parameter.to_parameter_msg()])
        (result,) = call(executor, spin, client, SetParameters, "/leader/controller/set_parameters", request).results
        return result

    try:
        wrong_type = set_one("mission_start", "soon")
        assert not wrong_type.successful and "Wrong parameter type" in wrong_type.reason
        integer = set_one("mission_start", 5)
        assert not integer.successful and "Wrong parameter type" in integer.reason, "an integer for a double"
        out_of_range = set_one("mission_start", 1e12)
        assert not out_of_range.successful and "range" in out_of_range.reason.lower()
        not_a_number = set_one("mission_start", float("nan"))
        assert not not_a_number.successful
        read_only = set_one("control_rate", 100.0)
        assert not read_only.successful and "read-only" in read_only.reason
        assert leader.get_parameter("mission_start").value == 0.0 and leader.control_rate == 50.0, "nothing changed"
        started = set_one("mission_start", 5.0)
        assert started.successful, started.reason
        assert leader.mission_start_ns == 5_000_000_000
    finally:
        for node in (leader, client):
            executor.remove_node(node)
            node.destroy_node()


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("control_rate", 50, "control_rate: expected a double"),
        ("odom_timeout", -0.5, r"odom_timeout: expected a value in \[0, inf\] s"),
        ("agent_index", -1, r"agent_index: expected a value in \[0, 2\.14748e\+09\]"),
        ("neighbours", "follower_1", "neighbours: expected a string array"),
    ],
)
def test_a_params_file_of_the_wrong_type_or_range_is_one_error_naming_the_parameter(ros_context, name, value, message):
    from rclpy.parameter import Parameter

    from cmas_follower.follower_node import FollowerNode

    with pytest.raises(ValueError, match=message):
        FollowerNode(context=ros_context, namespace="/follower_1", parameter_overrides=[Parameter(name, value=value)])


def test_the_scenario_layer_takes_the_nodes_defaults_from_their_tables():
    import yaml

    from cmas_common import agent_parameters
    from cmas_common.parameters import default
    from cmas_common.resources import share_path
    from cmas_follower import follower_parameters
    from cmas_sim import sim_parameters
    from cmas_tools.scenario import scenario_from_dict

    path = share_path("cmas_tools", "scenarios", "paper.yaml")
    data = yaml.safe_load(path.read_text())
    for section in ("rates", "safety", "noise"):
        del data[section]
    paper = scenario_from_dict(data, path)
    assert paper.physics_rate == default(sim_parameters.PARAMETERS, "physics_rate")
    assert paper.control_rate == default(agent_parameters.PARAMETERS, "control_rate")
    assert paper.safety["odom_timeout"] == default(agent_parameters.PARAMETERS, "odom_timeout")
    assert paper.safety["neighbour_timeout"] == default(follower_parameters.PARAMETERS, "neighbour_timeout")
    assert paper.safety["cmd_timeout"] == default(sim_parameters.PARAMETERS, "cmd_timeout")
    assert paper.noise["seed"] == default(sim_parameters.PARAMETERS, "noise_seed")

"""The plumbing every cmas node shares: QoS, message conversions, the node runner and its
contract, the agent-node base, actuator limits, atomic writes, field validation, data lookup."""

# The machines of one cmas run (cmas run --hosts FILE; docs/multihost.md).
# Type the same command on every machine, e.g.
#   cmas run --scenario paper --hosts hosts-example.yaml --host base     (on 192.168.1.10)
#   cmas run --scenario paper --hosts hosts-example.yaml --host leader   (on 192.168.1.11)
#   cmas run --scenario paper --hosts hosts-example.yaml --host team     (on 192.168.1.12)
# (--host may be left out where this machine has one of the addresses below.)

# The ROS domain of the run, the same on every machine (or give --domain-id on each).
domain_id: 42

# ROS_AUTOMATIC_DISCOVERY_RANGE on every machine. LOCALHOST: nothing is multicast; the machines
# find each other only through ROS_STATIC_PEERS (set from the addresses below). SUBNET: also
# multicast discovery on the local subnet (any ROS 2 machine there on this domain joins in).
discovery_range: LOCALHOST

# The host that runs the simulator and the recorder: it waits for every node of every host,
# starts the clock, and keeps the run (the bag, metrics.json, every host's statistics).
main: base

hosts:
  base:
    address: 192.168.1.10    # an IP address or a name every machine resolves
  leader:
    address: 192.168.1.11
    robots: [leader]         # the agents this machine runs (the scenario's robot ids)
  team:
    address: 192.168.1.12
    robots: others           # every robot no other host names

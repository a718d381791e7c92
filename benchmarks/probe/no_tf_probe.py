"""Benchmark probe: the simulator without its per-step ``/tf`` (``CMAS_PROBE=no-tf``).

The price of the team's TF (issue 24: one ``tf2_msgs/TFMessage`` per control step for the whole
team, every robot's odom -> base_footprint and its two wheel joints) as an A/B: the simulator
neither computes, encodes nor publishes it; ``/tf_static`` and everything else are unchanged.
The run's figures are the same (no node reads ``/tf``); its bag lacks ``/tf``.
"""

from __future__ import annotations

from cmas_sim import sim_node

_init = sim_node.SimulatorNode.__init__


def _nothing(*args, **kwargs) -> None:
    return None


def _init_without_tf(self, *args, **kwargs) -> None:
    _init(self, *args, **kwargs)
    self.team_frames.dynamic = _nothing
    self.tf_wire.encode = _nothing
    self.tf_pub.publish = _nothing


sim_node.SimulatorNode.__init__ = _init_without_tf

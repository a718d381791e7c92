"""The leader's named starts of docs/results.md, shared by ``cmas compare --front`` and ``cmas certify``.

``scenario``: the scenario's own start; ``behind``: on the reference, ``BEHIND_S`` seconds behind
its start, heading along it; ``heading-off``: on the reference's start, heading ``HEADING_OFF_RAD``
off; or ``X,Y,PHI``.
"""

from __future__ import annotations

import math

from cmas_tools.usage import UsageError

NAMED_STARTS = ("scenario", "behind", "heading-off")
BEHIND_S = 5.0  # s: the ``behind`` start is on the reference this long before its start
HEADING_OFF_RAD = 0.5


def start_pose(text: str, scenario) -> tuple[float, float, float]:
    """A ``--start`` value as a pose."""
    reference = scenario.trajectory()
    if text == "scenario":
        return tuple(scenario.leader.pose)
    if text == "behind":
        x, y, phi = reference.sample(-BEHIND_S).pose
        return (float(x), float(y), float(phi))
    if text == "heading-off":
        x, y, phi = reference.sample(0.0).pose
        return (float(x), float(y), float(phi) + HEADING_OFF_RAD)
    parts = text.split(",")
    try:
        pose = tuple(float(p) for p in parts)
    except ValueError:
        pose = ()
    if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
        raise UsageError(f"--start: expected scenario, behind, heading-off or X,Y,PHI, got {text!r}")
    return (pose[0], pose[1], pose[2])

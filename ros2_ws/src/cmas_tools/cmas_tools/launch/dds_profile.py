"""The Fast DDS profile of a run's node processes: reliable writers send a heartbeat every
:data:`HEARTBEAT_PERIOD_S` instead of Fast DDS's default 3 s.

Every node finishes by waiting until each reader acknowledged what it published last
(:func:`cmas_common.publishers.wait_for_acknowledgements`), so the bag is complete before the
counts are written. A reader acknowledges in answer to a heartbeat, so with the default period that
wait lasts up to 3 s: measured on a 1 s lockstep paper run, the simulator's took 2.6 s of the 3.3 s
between the mission's end and its process's exit, and 15-60 ms with a 0.2 s period. The heartbeat
adds a few small packets per writer and second, nothing to the data.

A user's own profile (``FASTRTPS_DEFAULT_PROFILES_FILE`` or ``FASTDDS_DEFAULT_PROFILES_FILE``
set) is left alone; so is any other RMW, which ignores the file.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from cmas_common.atomic import write_text_atomic

#: The reliable writers' heartbeat period (Fast DDS's default is 3 s).
HEARTBEAT_PERIOD_S = 0.2

#: The environment variables by which Fast DDS (2.x, 3.x) finds a default XML profile.
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")

PROFILE_NAME = "fastdds.xml"


def profile_xml(heartbeat_period_s: float = HEARTBEAT_PERIOD_S) -> str:
    """The XML of a default data-writer profile with ``heartbeat_period_s``."""
    seconds = int(heartbeat_period_s)
    nanoseconds = round((heartbeat_period_s - seconds) * 1e9)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- Written by cmas run (cmas_tools.launch.dds_profile): every reliable writer of the run's
     nodes sends a heartbeat every {heartbeat_period_s:g} s (Fast DDS's default: 3 s), so a node's
     wait for the readers' acknowledgements at its end is short. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="cmas_run_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>{seconds}</sec>
        <nanosec>{nanoseconds}</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


def user_profile(environ: Mapping[str, str]) -> str | None:
    """The user's own Fast DDS profile file, if the environment names one."""
    return next((environ[name] for name in PROFILE_VARIABLES if environ.get(name)), None)


def profile_environment(folder: Path, environ: Mapping[str, str]) -> dict[str, str]:
    """The variables a run's node processes need for the profile: none if ``environ`` names a
    profile of the user's; else the profile is written to ``folder/fastdds.xml`` (atomically) and
    ``FASTRTPS_DEFAULT_PROFILES_FILE`` names it."""
    if user_profile(environ) is not None:
        return {}
    path = folder / PROFILE_NAME
    write_text_atomic(path, profile_xml())
    return {"FASTRTPS_DEFAULT_PROFILES_FILE": str(path)}

"""How a node process ends (cmas_common.runner), in subprocesses that use only cmas_common and rclpy.

How ``cmas run`` reads these exits is tested in tests/tools/test_faults.py.
"""

from __future__ import annotations

import time

import pytest

pytestmark = pytest.mark.ros


HUNG_TEARDOWN = """
import sys, time
from rclpy.node import Node
from cmas_common import runner

class HangsOnDestroy(runner.Managed, Node):
    def __init__(self, **kwargs):
        super().__init__("hangs_on_destroy", **kwargs)
        self.done = True  # stop at once: only the teardown matters here

    def finish(self):
        print("finished: data flushed", flush=True)

    def destroy_node(self):
        time.sleep(60)  # stands for rclpy spinning forever in destroy_node()

runner.TEARDOWN_S = 1.0
sys.exit(runner.run_node(HangsOnDestroy, [sys.argv[0]]))
"""


@pytest.mark.processes
def test_a_node_whose_teardown_hangs_exits_promptly_with_a_traceback(domain_id, tmp_path):
    """After finish() flushed its data, a hung teardown ends the process soon after TEARDOWN_S, with
    a traceback naming where it hung and a status of its own, instead of holding cmas run until it
    kills the node and fails the run."""
    import subprocess
    import sys

    script = tmp_path / "hung_teardown.py"
    script.write_text(HUNG_TEARDOWN)
    started = time.monotonic()
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=40)
    elapsed = time.monotonic() - started
    from cmas_common.runner import TEARDOWN_TIMED_OUT

    assert "finished: data flushed" in result.stdout
    assert result.returncode == TEARDOWN_TIMED_OUT, result.stderr  # cmas run reads it as a warning
    assert "destroy_node" in result.stderr and "Timeout" in result.stderr
    assert elapsed < 30  # the sleep alone would take 60 s


PARTLY_BUILT = """
import sys
from rclpy.node import Node
from cmas_common import runner

class Records(runner.Managed, Node):  # like the recorder: drain_seconds > 0, so it is finished last
    drain_seconds = 0.1

    def __init__(self, **kwargs):
        super().__init__("records", **kwargs)

    def activity(self):
        return 0

    def finish(self):
        print("first node finished", flush=True)

def make_nodes(context):
    yield Records(context=context)
    raise ValueError("/second: bad parameter")

sys.exit(runner.run_nodes(make_nodes, [sys.argv[0]], "two_nodes"))
"""


@pytest.mark.processes
def test_nodes_built_before_a_configuration_error_still_finish(domain_id, tmp_path):
    """One process, several nodes (cmas run --one-process): a node whose configuration fails stops
    the process with one line (team_process adds the node's name), and the nodes built before it
    (here a recorder-like one) still flush."""
    import subprocess
    import sys

    script = tmp_path / "partly_built.py"
    script.write_text(PARTLY_BUILT)
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert "first node finished" in result.stdout
    assert "two_nodes: error: /second: bad parameter" in result.stderr
    assert "Traceback" not in result.stderr

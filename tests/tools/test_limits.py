"""cmas_tools.launch.limits: a team that the user's process limit cannot hold is refused before
anything is spawned, with the numbers and what to do; one that fits passes."""

from __future__ import annotations

import os
import resource
import shutil
import subprocess
import textwrap

import pytest

from cmas_tools.launch import limits
from cmas_tools.launch.limits import (
    THREADS_PER_NODE_PROCESS,
    ProcessLimitError,
    check_process_limit,
    exempt,
    user_tasks,
)


def test_a_plan_that_fits_passes_and_one_task_more_is_refused():
    # 8 processes of 17 threads: 136 tasks beside 64 running, limit 200 exactly
    check_process_limit(8, limit=200, running=64, is_exempt=False)
    with pytest.raises(ProcessLimitError) as refused:
        check_process_limit(8, limit=199, running=64, is_exempt=False)
    message = str(refused.value)
    assert "needs 8 node processes of about 17 threads each (136 tasks)" in message, message
    assert "with the 64 tasks this user already runs" in message and "process limit of 199" in message, message
    assert "use --layout one-process or --processes K with K < 7" in message, message  # (199 - 64) // 17 = 7


def test_without_room_for_a_grouped_layout_only_one_process_is_advised():
    with pytest.raises(ProcessLimitError, match=r"room for 2: use --layout one-process, or raise the limit$"):
        check_process_limit(40, "per-robot", limit=100, running=60, is_exempt=False)


def test_an_unlimited_or_exempt_user_and_an_empty_plan_always_fit():
    check_process_limit(10**6, limit=resource.RLIM_INFINITY, running=10**6, is_exempt=False)
    check_process_limit(10**6, limit=10, running=10, is_exempt=True)
    check_process_limit(0, limit=1, running=10, is_exempt=False)


def test_threads_count_not_only_processes():
    check_process_limit(5, limit=80, running=0, threads_per_process=1, is_exempt=False)
    with pytest.raises(ProcessLimitError, match=r"\(85 tasks\)"):
        check_process_limit(5, limit=80, running=0, is_exempt=False)  # 5 processes, 5 x 17 = 85 tasks
    check_process_limit(5, limit=85, running=0, is_exempt=False)
    assert THREADS_PER_NODE_PROCESS >= 10, "an rclpy process here has rclpy's and Fast DDS's threads"


def test_the_users_own_tasks_are_counted_from_proc():
    """This process and its threads are among the user's tasks."""
    assert user_tasks() >= len(os.listdir("/proc/self/task")) >= 1
    assert user_tasks(uid=2**31 - 7) == 0, "a uid nobody has runs nothing"


def test_root_and_the_capabilities_the_kernel_lets_past_are_exempt(tmp_path):
    status = tmp_path / "status"
    for caps, expected in (("0000000000000000", False), ("0000000001000000", True), ("0000000000200000", True)):
        status.write_text(f"Name:\tpython\nCapEff:\t{caps}\n")
        assert exempt(status, uid=1000) is expected, caps
    assert exempt(status, uid=0) and not exempt(tmp_path / "none", uid=1000)


@pytest.mark.skipif(os.getuid() != 0, reason="needs root to become another user with a low limit")
def test_the_check_predicts_the_fork_failure_it_prevents():
    """As an unprivileged user under RLIMIT_NPROC, a plan the check refuses is one whose processes
    fail to fork (BlockingIOError), and the check's numbers are the kernel's."""
    python = shutil.which("python3", path="/usr/bin:/bin")  # the venv's may sit in a folder only root reads
    if python is None:
        pytest.skip("no system python3 another user can run")
    script = textwrap.dedent(
        f"""
            import importlib.util, os, resource, subprocess, sys
            spec = importlib.util.spec_from_file_location("limits", {limits.__file__!r})
            limits = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(limits)
            ProcessLimitError, check_process_limit, user_tasks = (
                limits.ProcessLimitError, limits.check_process_limit, limits.user_tasks
            )
            running = user_tasks()
            resource.setrlimit(resource.RLIMIT_NPROC, (running + 3, running + 3))
            try:
                check_process_limit(1, threads_per_process=3)
            except ProcessLimitError as exc:
                print("refused-fit", exc)
            try:
                check_process_limit(4, threads_per_process=1)
                print("passed-too-many")
            except ProcessLimitError:
                print("refused")
            children = []
            try:
                for _ in range(4):
                    children.append(subprocess.Popen(["sleep", "5"]))
                print("forked")
            except BlockingIOError:
                print("fork-failed", len(children))
            for child in children:
                child.kill()
                child.wait()
            """
    )
    uid = 2**31 - 9  # a uid of nobody's: no task of it runs but this one

    def become():
        os.setgid(uid)
        os.setuid(uid)

    try:
        done = subprocess.run([python, "-c", script], capture_output=True, text=True, timeout=60, preexec_fn=become)
    except (PermissionError, subprocess.SubprocessError) as exc:
        pytest.skip(f"cannot become another user here: {exc}")
    if done.returncode != 0 and "Permission denied" in done.stderr:
        pytest.skip(f"the other user cannot read the interpreter: {done.stderr.strip()}")
    lines = done.stdout.split("\n")
    assert done.returncode == 0, done.stderr
    assert "refused-fit" not in done.stdout, done.stdout
    assert "refused" in lines and "passed-too-many" not in lines, done.stdout
    assert "fork-failed 3" in lines, done.stdout  # 3 fit (running + 3 = the limit), the 4th fails, as checked

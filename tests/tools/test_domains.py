"""Domain leases: two runs never hold one ROS domain; a crashed holder frees it."""

from __future__ import annotations

import subprocess
import sys
import time
from types import SimpleNamespace

import pytest

from cmas_tools.launch import domains
from cmas_tools.usage import DOMAIN_FROM_DEFAULT, DOMAIN_FROM_ENVIRONMENT, DOMAIN_FROM_OPTION, UsageError


@pytest.fixture(autouse=True)
def registry(tmp_path, monkeypatch):
    monkeypatch.setenv("CMAS_DOMAIN_REGISTRY", str(tmp_path / "registry"))
    return tmp_path / "registry"


def test_an_explicit_domain_in_use_is_refused_naming_its_holder():
    with domains.acquire(64, explicit=True, what="cmas run paper", output="runs/a") as first:
        assert first.domain_id == 64
        with pytest.raises(domains.DomainInUse, match=r"ROS domain 64 is in use by cmas run paper \(pid \d+.*runs/a"):
            domains.acquire(64, explicit=True, what="cmas run other", output="runs/b")


def test_without_an_explicit_domain_the_next_free_one_is_taken():
    with (
        domains.acquire(64, explicit=False, what="a", output="x") as a,
        domains.acquire(64, explicit=False, what="b", output="y") as b,
        domains.acquire(64, explicit=False, what="c", output="z") as c,
    ):
        assert (a.domain_id, b.domain_id, c.domain_id) == (64, 65, 66)


def test_the_search_wraps_round_and_skips_domain_0():
    held = [domains.acquire(d, explicit=True, what="h", output="o") for d in (100, 101)]
    try:
        lease = domains.acquire(100, explicit=False, what="w", output="o")
        assert lease.domain_id == 1
        lease.release()
    finally:
        for h in held:
            h.release()


def test_a_released_domain_is_free_again():
    lease = domains.acquire(70, explicit=True, what="a", output="x")
    lease.release()
    domains.acquire(70, explicit=True, what="b", output="y").release()


def test_a_holder_that_dies_frees_its_domain(registry):
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import time; from cmas_tools.launch import domains; "
            "l = domains.acquire(71, explicit=True, what='doomed', output='o'); print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
        env={**__import__("os").environ, "CMAS_DOMAIN_REGISTRY": str(registry)},
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(domains.DomainInUse, match="doomed"):
            domains.acquire(71, explicit=True, what="b", output="y")
    finally:
        holder.kill()
        holder.wait()
    deadline = time.monotonic() + 5
    while True:  # the kernel drops the lock with the process
        try:
            domains.acquire(71, explicit=True, what="b", output="y").release()
            break
        except domains.DomainInUse:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def _args(domain_id: int, source: str) -> SimpleNamespace:
    return SimpleNamespace(domain_id=domain_id, domain_id_given=source != DOMAIN_FROM_DEFAULT, domain_id_source=source)


@pytest.mark.parametrize(
    "source, origin",
    [
        (DOMAIN_FROM_OPTION, "--domain-id 60"),
        (DOMAIN_FROM_ENVIRONMENT, "ROS_DOMAIN_ID=60 (exported)"),
        (DOMAIN_FROM_DEFAULT, "the default domain 60"),
        ("/x/hosts.yaml", "domain_id: 60 of /x/hosts.yaml"),
    ],
)
def test_the_origin_of_a_domain_is_named_as_the_user_gave_it(source, origin):
    assert domains.domain_origin(_args(60, source)) == origin


@pytest.mark.parametrize(
    "source, words",
    [
        (DOMAIN_FROM_OPTION, "--domain-id: ROS domain 60 is in use by cmas run a (pid "),
        (DOMAIN_FROM_ENVIRONMENT, "ROS_DOMAIN_ID=60 (exported): ROS domain 60 is in use by cmas run a (pid "),
        ("/x/hosts.yaml", "domain_id: 60 of /x/hosts.yaml: ROS domain 60 is in use by cmas run a (pid "),
    ],
)
def test_a_domain_in_use_is_refused_naming_where_it_came_from(source, words):
    with domains.acquire(60, explicit=True, what="cmas run a", output="runs/a"):
        with pytest.raises(UsageError) as caught:
            domains.lease_for_args(_args(60, source), "cmas run b", "runs/b")
    assert str(caught.value).startswith(words), caught.value
    assert ("unset ROS_DOMAIN_ID" in str(caught.value)) == (source == DOMAIN_FROM_ENVIRONMENT)
    assert ("change domain_id in /x/hosts.yaml" in str(caught.value)) == (source == "/x/hosts.yaml")


def test_the_default_domain_in_use_gives_the_next_free_one():
    with domains.acquire(60, explicit=True, what="cmas run a", output="runs/a"):
        args = _args(60, DOMAIN_FROM_DEFAULT)
        lease = domains.lease_for_args(args, "cmas run b", "runs/b")
        assert lease is not None and args.domain_id == lease.domain_id == 61
        lease.release()

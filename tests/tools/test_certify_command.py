"""``cmas certify``: covered (exit 0), not covered (exit 2), bad input (exit 1), the certificate
beside the gain file and its re-check by ``cmas synth --verify`` (a tampered one fails)."""

from __future__ import annotations

import json
import shutil

import pytest
import yaml
from support import GAINS, SCENARIOS

from cmas_leader.validated.certificate import content_hash
from cmas_tools.commands import certify as certify_cli
from cmas_tools.commands import synth as synth_cli


@pytest.fixture(scope="module")
def certified(tmp_path_factory):
    """A copy of the Burger scenario and the bounded gains, certified once from heading-off."""
    folder = tmp_path_factory.mktemp("certify")
    shutil.copy(GAINS / "bounded.json", folder / "bounded.json")
    data = yaml.safe_load((SCENARIOS / "paper-limited.yaml").read_text())
    data["leader"]["gains"] = "bounded.json"
    (folder / "burger.yaml").write_text(yaml.safe_dump(data))
    code = certify_cli.main(["--scenario", str(folder / "burger.yaml"), "--start", "heading-off"])
    return folder, code


def _copy(certified, tmp_path):
    folder, _ = certified
    for name in ("bounded.json", "bounded.certificate.json", "burger.yaml"):
        shutil.copy(folder / name, tmp_path / name)
    return tmp_path


def test_a_covered_run_exits_0_and_writes_the_certificate_beside_the_gains(certified, capsys):
    folder, code = certified
    assert code == 0
    cert = json.loads((folder / "bounded.certificate.json").read_text())
    gains = json.loads((folder / "bounded.json").read_text())
    assert cert["gains_sha256"] == gains["sha256"]
    (run,) = cert["runs"]
    assert run["name"] == "heading-off" and run["covered"] and run["settling"] <= 60.0
    assert [level["level"] for level in cert["levels"]] == [5.0, 1.0]


def test_synth_verify_rechecks_the_certificate(certified, tmp_path, capsys):
    folder = _copy(certified, tmp_path)
    assert synth_cli.main(["--verify", str(folder / "bounded.json")]) == 0
    out = capsys.readouterr().out
    assert "run certificate verified" in out and "run heading-off" in out


def test_a_tampered_certificate_fails_verification(certified, tmp_path, capsys):
    folder = _copy(certified, tmp_path)
    path = folder / "bounded.certificate.json"
    data = json.loads(path.read_text())
    data["levels"][1]["decay"] = 0.02  # a faster decay than proved
    path.write_text(json.dumps(data))
    assert synth_cli.main(["--verify", str(folder / "bounded.json")]) == 1  # the hash no longer holds
    assert "sha256: hash mismatch" in capsys.readouterr().err
    data["sha256"] = content_hash(data)  # a forger's edit: the hash made to match
    path.write_text(json.dumps(data))
    assert synth_cli.main(["--verify", str(folder / "bounded.json")]) == 2
    assert "run certificate does NOT verify" in capsys.readouterr().out
    data["runs"][0]["settling"] = 1.0  # a claim the reach does not give
    data["levels"][1]["decay"] = 0.0075
    data["sha256"] = content_hash(data)
    path.write_text(json.dumps(data))
    assert synth_cli.main(["--verify", str(folder / "bounded.json")]) == 2


def test_a_start_that_does_not_enter_within_the_horizon_is_not_covered(certified, tmp_path, capsys):
    folder = _copy(certified, tmp_path)
    argv = ["--scenario", str(folder / "burger.yaml"), "--start", "behind", "--box", "0.001,0.001,0.001"]
    assert certify_cli.main([*argv, "--horizon", "5"]) == 2
    out = capsys.readouterr().out
    assert "NOT COVERED" in out and "does not enter S_5 within the horizon" in out
    run = json.loads((folder / "bounded.certificate.json").read_text())["runs"][-1]
    assert run["covered"] is False and run["settling"] is None


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--box", "1,2"], "--box: expected three half-widths"),
        (["--gains", str(GAINS / "repaired.json")], "formulation: expected a bounded design"),
        (["--start", "north"], "--start: expected scenario, behind, heading-off or X,Y,PHI"),
        (["--radius", "0"], "--radius: expected a positive number"),
    ],
)
def test_bad_input_exits_1_naming_the_field(certified, tmp_path, capsys, argv, named):
    folder = _copy(certified, tmp_path)
    assert certify_cli.main(["--scenario", str(folder / "burger.yaml"), *argv]) == 1
    assert named in capsys.readouterr().err


def test_a_reference_without_a_constant_twist_is_refused(certified, tmp_path, capsys):
    folder = _copy(certified, tmp_path)
    data = yaml.safe_load((folder / "burger.yaml").read_text())
    data["reference"] = {"type": "lemniscate"}
    (folder / "burger.yaml").write_text(yaml.safe_dump(data))
    assert certify_cli.main(["--scenario", str(folder / "burger.yaml")]) == 1
    assert "reference: expected a constant twist" in capsys.readouterr().err

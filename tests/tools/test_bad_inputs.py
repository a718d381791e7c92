"""Every bad input is one clear line, never a traceback, and nothing half-written.

``ROWS`` is the table of docs/reliability.md, as data: one row per kind of bad input, with the
subcommand, how the bad input is made, the exit code and the words its one error line must
contain. The first row of each subcommand, and every row with an environment of its own or an
answer other than a refusal, runs the real ``scripts/cmas`` (``support.cmas``); the others run the
dispatcher's ``main`` in this process (:data:`THROUGH_THE_SCRIPT`). A refused command
(exit 1) must print exactly one stderr line, ``cmas <subcommand>: error: ...``, no traceback, and
leave the test's folder exactly as it was (nothing written, nothing half-written). Adding a row is
adding a line. The cases that need more (a full disk, a scenario name that climbs out of
``runs/``, bytes overwritten in an MCAP) have tests of their own below.

No row starts a ROS run: every refusal happens before anything is spawned.
"""

from __future__ import annotations

import copy
import errno
import json
import os
import shutil
import subprocess
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml
from mcap.reader import make_reader
from support import GAINS, REPO_ROOT, SCENARIOS, SYNTHESIS_CONFIGS, VENV, cmas, in_process, one_error_line

from cmas_leader.gainfile import content_hash
from cmas_tools.analysis.report import FIGURES
from cmas_tools.bag.reader import BagError, open_bag, topic_counts
from cmas_tools.bag.writer import BagWriter
from cmas_tools.commands.run import new_output_folder
from cmas_tools.scenario import ScenarioError, load_scenario
from team_bag import write_steps

PAPER = SCENARIOS / "paper.yaml"
REPAIRED = SYNTHESIS_CONFIGS / "repaired.yaml"
REPAIRED_GAINS = GAINS / "repaired.json"
DOCS = REPO_ROOT / "docs" / "reliability.md"
CHUNK_BYTES = 16 * 1024  # the test bag's chunks: small, so that one damaged chunk is not the whole bag


# -- the workbench each row makes its bad input in ----------------------------------------------------
@dataclass
class Bench:
    """A row's folder (``tmp``), the output path a command is given (``out``, never made by the
    bench) and a good bag folder of its own to damage (``bag``, a copy of the module's)."""

    tmp: Path
    good_bag: Path

    @property
    def out(self) -> Path:
        return self.tmp / "out"

    @property
    def bag(self) -> Path:
        copy_ = self.tmp / "bag"
        if not copy_.exists():
            shutil.copytree(self.good_bag, copy_)
        return copy_

    @property
    def mcap(self) -> Path:
        (path,) = self.bag.glob("*.mcap")
        return path

    def file(self, name: str, content: str | bytes) -> Path:
        path = self.tmp / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
        return path


Make = Callable[[Bench], list]


def scenario(edit: Callable[[dict], Any], *extra: Any) -> Make:
    """``--scenario`` a copy of the paper scenario changed by ``edit`` (its package:// paths hold anywhere)."""

    def make(bench: Bench) -> list:
        data = copy.deepcopy(yaml.safe_load(PAPER.read_text()))
        edit(data)
        return ["--scenario", bench.file("scenario.yaml", yaml.safe_dump(data)), *extra]

    return make


def paper_text(old: str, new: str) -> Make:
    """``--scenario`` the paper scenario's own text with ``old`` (found once) replaced by ``new``:
    for what only the text shows (how YAML reads a word, a key given twice)."""

    def make(bench: Bench) -> list:
        text = PAPER.read_text()
        assert text.count(old) == 1, old
        return ["--scenario", bench.file("scenario.yaml", text.replace(old, new))]

    return make


def setter(path: str, value: Any) -> Callable[[dict], None]:
    """An edit that sets the field at ``path`` (``followers.2.neighbours``) to ``value``."""

    def edit(data: dict) -> None:
        *parents, last = [int(p) if p.isdigit() else p for p in path.split(".")]
        target: Any = data
        for key in parents:
            target = target[key]
        target[last] = value

    return edit


def gain_file(
    edit: Callable[[dict], Any] | None, rehash: bool = True, text: Callable[[str], str] | None = None
) -> Callable:
    """A copy of the repaired gain file changed by ``edit`` (its hash made to fit again if ``rehash``:
    the change must be found by its own check, not by the hash), or its text changed by ``text``."""

    def write(bench: Bench) -> Path:
        if text is not None:
            return bench.file("gains.json", text(REPAIRED_GAINS.read_text()))
        data = json.loads(REPAIRED_GAINS.read_text())
        assert edit is not None
        edit(data)
        if rehash:
            data["sha256"] = content_hash(data)
        return bench.file("gains.json", json.dumps(data))

    return write


def config(edit: Callable[[dict], Any]) -> Callable:
    def write(bench: Bench) -> Path:
        data = yaml.safe_load(REPAIRED.read_text())
        edit(data)
        return bench.file("config.yaml", yaml.safe_dump(data))

    return write


def chunk_in_the_middle(mcap: Path) -> tuple[int, int]:
    """(start, length) of the chunk record in the middle of ``mcap``, from its summary."""
    with open(mcap, "rb") as stream:
        indexes = sorted(make_reader(stream).get_summary().chunk_indexes, key=lambda i: i.chunk_start_offset)
    middle = indexes[len(indexes) // 2]
    return middle.chunk_start_offset, middle.chunk_length


def overwrite(mcap: Path, fill: bytes, count: int = 64) -> int:
    """Overwrite ``count`` bytes in the middle of the middle chunk's data with ``fill``; their offset."""
    start, length = chunk_in_the_middle(mcap)
    data = bytearray(mcap.read_bytes())
    at = start + length // 2
    data[at : at + count] = fill * count
    mcap.write_bytes(bytes(data))
    return at


def damaged_bag(fill: bytes) -> Make:
    def make(bench: Bench) -> list:
        overwrite(bench.mcap, fill)
        return [bench.bag]

    return make


def cut_bag(bench: Bench) -> Path:
    data = bench.mcap.read_bytes()
    return bench.file("cut.mcap", data[: len(data) // 2])


def _without_metadata(bench: Bench) -> list:
    (bench.bag / "metadata.yaml").unlink()
    return ["reindex", bench.bag]


def _metadata_not_yaml(bench: Bench) -> list:
    (bench.bag / "metadata.yaml").write_text("x: [")
    return [bench.bag]


def _metadata_empty(bench: Bench) -> list:
    (bench.bag / "metadata.yaml").write_text("")
    return ["reindex", bench.bag]


def _hosts(bench: Bench, team_address: str = "127.0.0.3") -> Path:
    """A hosts file of three hosts on loopback addresses (should a refusal fail, nothing leaves this
    machine), on the test's own domain (``domain_id``'s ROS_DOMAIN_ID)."""
    hosts = {
        "base": {"address": "127.0.0.1"},
        "lead": {"address": "127.0.0.2", "robots": ["leader"]},
        "team": {"address": team_address, "robots": "others"},
    }
    data = {"domain_id": int(os.environ["ROS_DOMAIN_ID"]), "main": "base", "hosts": hosts}
    return bench.file("hosts.yaml", yaml.safe_dump(data, sort_keys=False))


#: A middleware that is not installed, exported.
NOT_INSTALLED = {"RMW_IMPLEMENTATION": "rmw_nonexistent"}


def _two_mcap_files(bench: Bench) -> list:
    (bench.bag / "metadata.yaml").unlink()  # which file is the bag's, then, is not said
    shutil.copy(bench.mcap, bench.bag / "x.mcap")
    return [bench.bag]


def first_gain(value: str) -> Callable[[str], str]:
    """A change of a gain file's text: its first gain F[0][0][0] written as ``value`` (NaN, -Infinity)."""

    def change(text: str) -> str:
        first = json.dumps(json.loads(text)["F"][0][0][0])
        assert text.count(first) == 1
        return text.replace(first, value)

    return change


def _fill(bench: Bench, files: dict[str, str | bytes]) -> Path:
    bench.out.mkdir()
    for name, content in files.items():
        path = bench.out / name
        path.write_bytes(content) if isinstance(content, bytes) else path.write_text(content)
    return bench.out


@dataclass(frozen=True)
class Row:
    id: str
    command: str  # the subcommand
    make: Make  # the rest of the command line, made in the bench
    code: int  # the exit code
    words: tuple[str, ...]  # in the one error line (exit 1), else in the output
    env: dict[str, str] = field(default_factory=dict)  # set for the command (over the test's own)


def row(id_: str, command: str, make: Make, code: int, *words: str, env=None) -> Row:
    return Row(id_, command, make, code, words, env or {})


def args(*argv: Any) -> Make:
    return lambda bench: [a(bench) if callable(a) else a for a in argv]


OUT: Callable[[Bench], Path] = lambda bench: bench.out  # noqa: E731 (a placeholder in args())
BAG: Callable[[Bench], Path] = lambda bench: bench.bag  # noqa: E731

# fmt: off
ROWS: list[Row] = [
    # -- synth: configs, gain files, outputs -----------------------------------------------------------------
    row("synth-config-missing", "synth", args("--config", "nonexistent.yaml", "--out", OUT), 1, "nonexistent.yaml: file: not found"),
    row("synth-config-not-yaml", "synth", lambda b: ["--config", b.file("c.yaml", "G: [1, 2\n"), "--out", b.out], 1, "line 2: not valid YAML"),
    row("synth-config-unknown-key", "synth", lambda b: ["--config", config(lambda d: d.update(sigm=1))(b), "--out", b.out], 1, "sigm: unknown key (did you mean 'sigma'?)"),
    row("synth-config-reversed-bounds", "synth", lambda b: ["--config", config(setter("scheduling.v_r", [0.2, 0.1]))(b), "--out", b.out], 1, "scheduling.v_r: lower bound 0.2 must be < upper bound 0.1"),
    row("synth-config-wrong-shape", "synth", lambda b: ["--config", config(setter("G", [[1, 2]]))(b), "--out", b.out], 1, "G: expected shape (3, 2)"),
    row("synth-config-non-finite", "synth", lambda b: ["--config", config(setter("mu", float("inf")))(b), "--out", b.out], 1, "mu: expected a finite number, got inf"),
    row("synth-config-duplicate-key", "synth", lambda b: ["--config", b.file("c.yaml", REPAIRED.read_text() + "mu: 5.0\n"), "--out", b.out], 1, "c.yaml: mu: key 'mu' appears twice: lines 24 and 30"),
    row("synth-config-unknown-solver", "synth", lambda b: ["--config", config(setter("solver", "cplex"))(b), "--out", b.out], 1, "solver: expected one of clarabel, scs, got 'cplex'"),
    row("synth-out-missing", "synth", args("--config", REPAIRED), 1, "--out GAINS is required with --config"),
    row("synth-out-under-a-file", "synth", lambda b: ["--config", REPAIRED, "--out", b.file("f", "") / "g.json"], 1, "--out: cannot create", "is a file, not a folder"),
    row("synth-out-is-a-folder", "synth", lambda b: ["--config", REPAIRED, "--out", b.tmp], 1, "--out:", "is a folder (give a file name)"),
    row("synth-verify-missing-package", "synth", args("--verify", "package://no_such_pkg/g.json"), 1, "--verify: package 'no_such_pkg' is not installed"),
    row("synth-verify-tampered", "synth", lambda b: ["--verify", gain_file(setter("F.0.0.0", 1.0), rehash=False)(b)], 1, "sha256: hash mismatch"),
    row("synth-verify-wrong-format", "synth", lambda b: ["--verify", gain_file(setter("format", "cmas-gains/2"))(b)], 1, "format: expected one of cmas-gains/1, got 'cmas-gains/2'"),
    row("synth-verify-wrong-shape", "synth", lambda b: ["--verify", gain_file(lambda d: d["F"].pop())(b)], 1, "F: expected shape (32, 2, 3)", "got a list of 31"),
    row("synth-verify-not-a-number", "synth", lambda b: ["--verify", gain_file(setter("F.0.1.2", "1.0"))(b)], 1, "F[0][1][2]: expected a finite number, got '1.0'"),
    row("synth-verify-nan", "synth", lambda b: ["--verify", gain_file(None, text=first_gain("NaN"))(b)], 1, "F[0][0][0]: expected a finite number, got nan"),
    row("synth-verify-infinity", "synth", lambda b: ["--verify", gain_file(None, text=first_gain("-Infinity"))(b)], 1, "F[0][0][0]: expected a finite number, got -inf"),
    row("synth-verify-overflowing-certificate", "synth", lambda b: ["--verify", gain_file(setter("F.0.0.0", 1e308))(b)], 2, "does NOT verify", "cannot be checked"),
    row("synth-verify-not-json", "synth", lambda b: ["--verify", b.file("g.json", REPAIRED_GAINS.read_text()[:500])], 1, "not valid JSON"),
    row("synth-verify-not-text", "synth", lambda b: ["--verify", b.file("g.json", b"\xff\xfe\x00binary")], 1, "file: not UTF-8 text (byte 0 is 0xff)"),
    row("synth-verify-a-folder", "synth", lambda b: ["--verify", b.tmp], 1, "file: cannot be read (Is a directory)"),
    # -- offline: the scenario's leader ----------------------------------------------------------------------
    row("offline-duration-below-one-step", "offline", args("--scenario", PAPER, "--duration", "0.001"), 1, "--duration: expected at least one control period (0.02 s"),
    row("offline-duration-beyond-a-day", "offline", args("--scenario", PAPER, "--duration", "1e9"), 1, "--duration: expected at most 86400 s (one day), got 1e+09"),
    row("offline-gains-nan", "offline", lambda b: ["--scenario", PAPER, "--gains", gain_file(None, text=first_gain("NaN"))(b)], 1, "F[0][0][0]: expected a finite number, got nan"),
    row("offline-gains-overflowing", "offline", lambda b: ["--scenario", PAPER, "--gains", gain_file(setter("F.0.0.0", 1e308))(b)], 1, "the certificate does not verify", "cannot be checked"),
    row("offline-gains-uncertified", "offline", args("--scenario", PAPER, "--gains", "package://cmas_leader/gains/paper-appendix.json"), 1, "marked uncertified", "pass --allow-uncertified"),
    row("offline-scenario-not-text", "offline", lambda b: ["--scenario", b.file("s.yaml", b"\xff\xfebinary")], 1, "file: not UTF-8 text"),
    row("offline-missing-package", "offline", args("--scenario", "package://no_such_pkg/s.yaml"), 1, "package 'no_such_pkg' is not installed", "/nowhere", env={"AMENT_PREFIX_PATH": "/nowhere"}),
    # -- scenario files (refused before anything is spawned) -------------------------------------------------
    row("scenario-neighbours-a-list", "run", scenario(setter("followers.2.neighbours", ["follower_1"])), 1, "followers[2].neighbours: expected a mapping, got list"),
    row("scenario-neighbours-a-number", "run", scenario(setter("followers.2.neighbours", 3)), 1, "followers[2].neighbours: expected a mapping, got int"),
    row("scenario-name-climbs-out", "run", scenario(setter("name", "../../escape")), 1, "name: expected a plain name", "got '../../escape'"),
    row("scenario-name-a-path", "compare", scenario(setter("name", "a/b")), 1, "name: expected a plain name", "got 'a/b'"),
    row("scenario-not-yaml", "run", lambda b: ["--scenario", b.file("s.yaml", "a: [1, 2\n")], 1, "line 2: not valid YAML"),
    row("scenario-empty", "run", lambda b: ["--scenario", b.file("s.yaml", "")], 1, "<top level>: expected a mapping, got NoneType"),
    row("scenario-unknown-name", "run", args("--scenario", "papr"), 1, "'papr' is neither a file nor a shipped scenario", "paper-limited"),
    row("scenario-duration-text", "offline", scenario(setter("duration", "long")), 1, "duration: expected a positive number up to 86400 s, got 'long'"),
    row("scenario-duration-below-one-step", "run", scenario(setter("duration", 0.001)), 1, "duration: expected at least one control period"),
    row("scenario-rates-text", "offline", scenario(setter("rates.control", "fast")), 1, "rates.control: expected a positive number up to 1000 Hz, got 'fast'"),
    row("scenario-rates-not-a-multiple", "run", scenario(setter("rates.physics", 75)), 1, "rates.physics: expected a whole multiple of rates.control (50 Hz), got 75"),
    row("scenario-rates-absurd", "run", scenario(setter("rates.control", 5e6)), 1, "rates.control: expected a positive number up to 1000 Hz, got 5e+06"),
    row("scenario-physics-rate-absurd", "offline", scenario(setter("rates.physics", 1e9)), 1, "rates.physics: expected a positive number up to 10000 Hz, got 1e+09"),
    row("scenario-world-frame-leading-slash", "run", scenario(setter("world_frame", "/world")), 1, "world_frame: expected a tf2 frame id", "got '/world'"),
    row("scenario-world-frame-space", "offline", scenario(setter("world_frame", "my world")), 1, "world_frame: expected a tf2 frame id", "got 'my world'"),
    row("scenario-reference-unknown-type", "offline", scenario(setter("reference", {"type": "square"})), 1, "reference.type: expected one of circle, lemniscate, waypoints, got 'square'"),
    row("scenario-circle-radius", "offline", scenario(setter("reference.radius", -2)), 1, "reference.radius: expected a positive number up to 1e+06 m, got -2"),
    row("scenario-circle-radius-huge", "offline", scenario(setter("reference.radius", 1e308)), 1, "reference.radius: expected a positive number up to 1e+06 m, got 1e+308"),
    row("scenario-reference-speed-huge", "offline", scenario(setter("reference.speed", 1.0e300)), 1, "reference.speed: expected a positive number up to 100 m/s, got 1e+300"),
    row("scenario-circle-radius-tiny", "offline", paper_text("radius: 2.0 ", "radius: 1e-9 "), 1, "reference: expected a path a robot can follow (speed at most 100 m/s, turn rate at most 100 rad/s), got a turn rate of 2e+08 rad/s"),
    row("scenario-circle-direction", "offline", scenario(setter("reference.direction", 2)), 1, "reference.direction: expected +1 (counter-clockwise) or -1 (clockwise), got 2"),
    row("scenario-lemniscate-period", "offline", scenario(setter("reference", {"type": "lemniscate", "period": 0})), 1, "reference.period: expected a positive number up to 86400 s, got 0"),
    row("scenario-waypoints-one-point", "offline", scenario(setter("reference", {"type": "waypoints", "waypoints": [[0, 0]]})), 1, "reference.waypoints: expected a list of at least 2 points"),
    row("scenario-waypoints-coincide", "offline", scenario(setter("reference", {"type": "waypoints", "waypoints": [[0, 0], [0, 0], [1, 1]]})), 1, "reference.waypoints: points 0 and 1 coincide"),
    row("scenario-leader-pose", "run", scenario(setter("leader.pose", [1, 2])), 1, "leader.pose: expected [x, y, heading] (m, m, rad), got [1, 2]"),
    row("scenario-leader-pose-huge", "run", scenario(setter("leader.pose", [1e308, 2.0, 1.5707963267948966])), 1, "leader.pose[0]: expected a number in -1e+06..1e+06 m (x), got 1e+308"),
    row("scenario-follower-speed-huge", "run", scenario(setter("followers.0.speed", 1e300)), 1, "followers[0].speed: expected a number in -100..100 m/s, got 1e+300"),
    row("scenario-leader-weight-huge", "run", scenario(setter("followers.0.leader_weight", 1e300)), 1, "followers[0].leader_weight: expected a number in 0..1000, got 1e+300"),
    row("scenario-leader-controller", "offline", scenario(setter("leader.controller", "pid")), 1, "leader.controller: expected one of convex, kanayama, got 'pid'"),
    row("scenario-kanayama-gain", "offline", scenario(setter("leader.kanayama", {"kx": -1})), 1, "leader.kanayama.kx: expected a positive number up to 1000, got -1"),
    row("scenario-gains-missing-package", "run", scenario(setter("leader.gains", "package://no_such_pkg/g.json")), 1, "leader.gains: package 'no_such_pkg' is not installed"),
    row("scenario-leader-id", "run", scenario(setter("leader.id", "my-leader")), 1, "leader.id: expected a ROS name"),
    row("scenario-robot-id-not-ascii", "run", scenario(setter("followers.4.id", "fölger_5")), 1, "followers[4].id: expected a ROS name of at most 200 characters: an ASCII letter", "got 'fölger_5'"),
    row("scenario-robot-id-japanese", "run", scenario(setter("followers.4.id", "ロボット")), 1, "followers[4].id: expected a ROS name", "got 'ロボット'"),
    row("scenario-robot-id-superscript", "run", scenario(setter("followers.4.id", "f²")), 1, "followers[4].id: expected a ROS name", "got 'f²'"),
    row("scenario-robot-id-double-underscore", "run", scenario(setter("followers.4.id", "f__5")), 1, "followers[4].id: expected a ROS name", "single underscores", "got 'f__5'"),
    row("scenario-robot-id-trailing-underscore", "run", scenario(setter("followers.4.id", "follower_")), 1, "followers[4].id: expected a ROS name", "not ending in _", "got 'follower_'"),
    row("scenario-robot-id-too-long", "run", scenario(setter("followers.4.id", "f" * 301)), 1, "followers[4].id: expected a ROS name of at most 200 characters", "(301 characters)"),
    row("scenario-follower-duplicate", "run", scenario(setter("followers.1.id", "follower_1")), 1, "followers[1].id: duplicate robot id 'follower_1'"),
    row("scenario-follower-hears-itself", "offline", scenario(setter("followers.2.neighbours", {"follower_3": 1})), 1, "followers[2].neighbours: follower_3 cannot hear itself"),
    row("scenario-limits-negative", "run", scenario(setter("limits.v_max", -1)), 1, "limits.v_max: expected a positive number up to 100 m/s, got -1"),
    row("scenario-noise-seed-fraction", "run", scenario(setter("noise.seed", 1.5)), 1, "noise.seed: expected a whole number in 0..9223372036854775807, got 1.5"),
    row("scenario-noise-seed-too-large", "run", scenario(setter("noise.seed", 1e30)), 1, "noise.seed: expected a whole number", "got 1e+30"),
    row("scenario-safety-zero", "run", scenario(setter("safety.odom_timeout", 0)), 1, "safety.odom_timeout: expected a positive number up to 3600 s, got 0"),
    row("scenario-yaml-off-is-a-word", "run", paper_text("  controller: convex ", "  allow_uncertified: OFF\n  controller: convex "), 1, "leader.allow_uncertified: expected true or false, got 'OFF'"),
    row("scenario-duplicate-key", "offline", paper_text("  speed: 0.2 ", "  radius: 3.0\n  speed: 0.2 "), 1, "scenario.yaml: reference.radius: key 'radius' appears twice: lines 26 and 27"),
    row("scenario-safety-unknown-key", "offline", scenario(setter("safety.timeout", 1)), 1, "safety.timeout: unknown key (did you mean 'cmd_timeout'?)"),
    row("scenario-synthesis-bad-config", "run", lambda b: scenario(lambda d: d["leader"].update(gains=str(b.tmp / "none.json"), synthesis=str(config(setter("mu", "big"))(b))))(b), 1, "leader.synthesis:", "mu: expected a finite number, got 'big'"),
    row("scenario-synthesis-cache-unwritable", "run", lambda b: scenario(setter("leader.gains", "/nonexistent/gains.json"))(b), 1, "leader.synthesis: cannot cache the gains", "is a file, not a folder", env={"XDG_CACHE_HOME": "/dev/null"}),
    # -- run: arguments, outputs, environment ----------------------------------------------------------------
    row("run-speed-infinite", "run", args("--speed", "inf"), 1, "--speed: expected a finite number >= 0", "got inf"),
    row("run-speed-nan", "run", args("--speed", "nan"), 1, "--speed: expected a finite number >= 0", "got nan"),
    row("run-duration-infinite", "run", args("--duration", "inf"), 1, "--duration: expected a positive number of seconds, got inf"),
    row("run-gains-tampered", "run", lambda b: ["--gains", gain_file(setter("F.0.0.0", 1.0), rehash=False)(b)], 1, "sha256: hash mismatch"),
    row("run-gains-do-not-fit", "run", scenario(setter("reference.speed", 0.5)), 1, "scheduling variable v_r: the reference needs [0.5, 0.5] m/s, the gains cover [0.1, 0.2]", "--allow-clipping"),
    row("run-gains-uncertified", "run", args("--gains", "package://cmas_leader/gains/paper-appendix.json"), 1, "the gains are marked uncertified (no certificate of stability); pass --allow-uncertified"),
    row("run-out-not-empty", "run", lambda b: ["--out", _fill(b, {"keep.txt": "mine"})], 1, "--out:", "exists and is not an empty folder"),
    row("run-out-under-a-file", "run", lambda b: ["--out", b.file("f", "") / "run"], 1, "--out: cannot write to"),
    row("run-domain-id-text", "run", args(), 1, "ROS_DOMAIN_ID (the --domain-id default): expected 0..101, got abc", env={"ROS_DOMAIN_ID": "abc"}),
    row("run-domain-id-option", "run", args("--domain-id", "102"), 1, "--domain-id: expected 0..101, got 102"),
    row("run-hosts-address-unresolved", "run", lambda b: ["--hosts", _hosts(b, "a" * 70 + ".lan"), "--host", "lead"], 1, "hosts.team.address: " + "a" * 70 + ".lan does not resolve on this machine (a label of the name is empty or longer than 63 characters)"),
    row("run-hosts-localhost-only", "run", lambda b: ["--hosts", _hosts(b), "--host", "lead"], 1, "--hosts: ROS_LOCALHOST_ONLY=1 (exported) keeps every node on this machine", "ignores the other hosts of", "unset it", env={"ROS_LOCALHOST_ONLY": "1"}),
    row("run-hosts-domain-id-contradicts", "run", lambda b: ["--hosts", _hosts(b), "--host", "lead", "--domain-id", "101"], 1, "--domain-id: 101 contradicts domain_id:", "hosts.yaml (every host must use the same domain"),
    row("run-middleware-not-installed", "run", args(), 1, "RMW_IMPLEMENTATION=rmw_nonexistent (exported) is not an installed ROS middleware: installed here: rmw_fastrtps_cpp", env=NOT_INSTALLED),
    # -- replay ----------------------------------------------------------------------------------------------
    row("replay-domain-id-too-large", "replay", args(BAG), 1, "ROS_DOMAIN_ID (the --domain-id default): expected 0..101, got 300", env={"ROS_DOMAIN_ID": "300"}),
    row("replay-tolerance-nan", "replay", args(BAG, "--check-controller", "--tolerance", "nan"), 1, "--tolerance: expected a finite number >= 0, got nan"),
    row("replay-tolerance-negative", "replay", args(BAG, "--check-controller", "--tolerance", "-1"), 1, "--tolerance: expected a finite number >= 0, got -1"),
    row("replay-delay-infinite", "replay", args(BAG, "--delay", "inf"), 1, "--delay: expected a finite number of seconds >= 0, got inf"),
    row("replay-wait-negative", "replay", args(BAG, "--wait-for-subscribers", "-1"), 1, "--wait-for-subscribers: expected a finite number of seconds >= 0, got -1"),
    row("replay-queue-depth-too-large", "replay", args(BAG, "--queue-depth", "100000000000"), 1, "--queue-depth: expected 1..2147483647, got 100000000000"),
    row("replay-json-under-a-file", "replay", lambda b: [b.bag, "--check-controller", "--json", b.file("f", "") / "c.json"], 1, "--json: cannot create", "is a file, not a folder"),
    row("replay-bag-missing", "replay", lambda b: [b.tmp / "none"], 1, "the path does not exist"),
    row("replay-bag-overwritten", "replay", damaged_bag(b"\xff"), 1, "is damaged: the chunk at byte", "fails its CRC check", "--allow-truncated"),
    row("replay-unknown-topic", "replay", args(BAG, "--topics", "/nope"), 1, "lacks topic(s) /nope"),
    row("replay-check-without-run-description", "replay", args(BAG, "--check-controller"), 1, "no run/params.yaml beside the bag"),
    # -- report ----------------------------------------------------------------------------------------------
    row("report-bag-overwritten-ff", "report", damaged_bag(b"\xff"), 1, "is damaged: the chunk at byte", "fails its CRC check"),
    row("report-bag-overwritten-zeros", "report", damaged_bag(b"\x00"), 1, "is damaged: the chunk at byte", "fails its CRC check"),
    row("report-bag-truncated", "report", lambda b: [cut_bag(b)], 1, "is truncated (the recorder did not finish it)", "--allow-truncated"),
    row("report-bag-empty-folder", "report", lambda b: [_fill(b, {})], 1, "has no .mcap file"),
    row("report-bag-not-mcap", "report", lambda b: [b.file("notes.mcap", "not a bag\n")], 1, "is not an MCAP file: it starts with b'not a ba'"),
    row("report-bag-empty-file", "report", lambda b: [b.file("empty.mcap", b"")], 1, "is not an MCAP file", "(empty file)"),
    row("report-metadata-not-yaml", "report", _metadata_not_yaml, 1, "metadata.yaml is not valid YAML"),
    row("report-two-mcap-files", "report", _two_mcap_files, 1, "is split into 2 files"),
    row("report-out-not-empty", "report", lambda b: [b.bag, "--out", _fill(b, {"keep.txt": "mine"})], 1, "--out:", "holds files that are not a cmas report (keep.txt)"),
    row("report-out-a-file", "report", lambda b: [b.bag, "--out", b.file("f", "")], 1, "--out:", "exists and is not a folder"),
    row("report-out-under-a-file", "report", lambda b: [b.bag, "--out", b.file("f", "") / "r"], 1, "--out: cannot create", "is a file, not a folder"),
    row("report-matplotlib-backend", "report", args(BAG, "--out", OUT), 1, "cannot load cmas_tools.commands.report", "'nope' is not a valid value for backend", "MPLBACKEND=nope", env={"MPLBACKEND": "nope"}),
    # -- compare ---------------------------------------------------------------------------------------------
    row("compare-unknown-controller", "compare", args("--controllers", "pid"), 1, "--controllers: unknown pid (known: repaired, bounded, paper-appendix, kanayama)"),
    row("compare-out-not-empty", "compare", lambda b: ["--out", _fill(b, {"keep.txt": "mine"})], 1, "--out:", "exists and is not an empty folder"),
    row("compare-duration-below-one-step", "compare", args("--duration", "0.001"), 1, "--duration: expected at least one control period"),
    # -- bag reindex -----------------------------------------------------------------------------------------
    row("bag-no-action", "bag", args(), 1, "the following arguments are required: ACTION"),
    row("bag-reindex-missing", "bag", lambda b: ["reindex", b.tmp / "none"], 1, "the path does not exist"),
    row("bag-reindex-a-file", "bag", lambda b: ["reindex", b.file("f.mcap", "")], 1, "is a file: give the bag folder"),
    row("bag-reindex-empty-folder", "bag", lambda b: ["reindex", _fill(b, {})], 1, "has no .mcap file"),
    row("bag-reindex-not-mcap", "bag", lambda b: ["reindex", _fill(b, {"bag_0.mcap": "hello\n"})], 1, "is not an MCAP file"),
    row("bag-reindex-overwritten", "bag", lambda b: ["reindex", damaged_bag(b"\x00")(b)[0]], 1, "is damaged", "does not repair changed bytes", "(nothing was changed)"),
    row("bag-reindex-without-metadata", "bag", _without_metadata, 0, "was complete; wrote its metadata.yaml"),
    row("bag-reindex-metadata-empty", "bag", _metadata_empty, 0, "was complete; wrote its metadata.yaml"),
    row("bag-reindex-middleware-not-installed", "bag", _without_metadata, 0, "was complete; wrote its metadata.yaml", env=NOT_INSTALLED),
    row("report-middleware-not-installed", "report", args(BAG, "--out", OUT), 0, "report: leader RMS", env=NOT_INSTALLED),
]
# fmt: on

# The rows whose commands write on purpose (exit 0), so the folder may change.
WRITES = {
    "bag-reindex-without-metadata",
    "bag-reindex-metadata-empty",
    "bag-reindex-middleware-not-installed",
    "report-middleware-not-installed",
}


#: The rows run through the real ``scripts/cmas``: the first of each subcommand, and every row that
#: needs an environment of its own or answers with more than a refusal; the others through the
#: dispatcher's ``main`` in this process (a start-up of a second each saved, the same refusal code).
THROUGH_THE_SCRIPT = frozenset(
    [next(r.id for r in ROWS if r.command == command) for command in dict.fromkeys(r.command for r in ROWS)]
    + [r.id for r in ROWS if r.env or r.code != 1]
)


def _snapshot(folder: Path) -> dict[str, tuple[int, bytes]]:
    """Every file under ``folder``: (size, content) by relative path; folders as (-1, b'')."""
    found: dict[str, tuple[int, bytes]] = {}
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        found[rel] = (-1, b"") if path.is_dir() else (path.stat().st_size, path.read_bytes())
    return found


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory) -> Path:
    """A small team mission written straight to a bag (no ROS run), in chunks of 16 KiB."""
    folder = tmp_path_factory.mktemp("good") / "bag"
    writer = BagWriter(folder, chunk_size=CHUNK_BYTES)
    write_steps(writer, 200)
    writer.close()
    return folder


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.parametrize("case", ROWS, ids=lambda r: r.id)
def test_bad_input(case: Row, good_bag, tmp_path, domain_id, capsys):
    bench = Bench(tmp_path / "bench", good_bag)
    bench.tmp.mkdir()
    argv = case.make(bench)
    if case.command in ("run", "compare") and "--out" not in map(str, argv):
        argv += ["--out", bench.out]  # had it not been refused, it would write here (and be seen)
    before = _snapshot(bench.tmp)
    if case.id in THROUGH_THE_SCRIPT:
        result = cmas(case.command, *argv, env=case.env, timeout=120)
    else:  # the dispatcher's main in this process: the same code once the interpreter runs
        from cmas_tools.cli import main

        result = in_process(capsys, main, case.command, *argv)
    assert "Traceback" not in result.stderr, result.stderr
    if case.code == 1:
        line = one_error_line(result, f"cmas {case.command}")
        for word in case.words:
            assert word in line, f"{word!r} not in {line!r}"
    else:
        assert result.returncode == case.code, result.stdout + result.stderr
        for word in case.words:
            assert word in result.stdout + result.stderr, result.stdout + result.stderr
    if case.id not in WRITES:
        assert _snapshot(bench.tmp) == before, "a refused command writes nothing"


def test_the_table_is_the_docs_table():
    """Every row is in docs/reliability.md, and every bad-input id there is a row here."""
    ids = [r.id for r in ROWS]
    assert len(ids) == len(set(ids)) and len(ids) >= 40
    text = DOCS.read_text()
    documented = {line.split("`")[1] for line in text.splitlines() if line.startswith("| `") and "`" in line[3:]}
    listed = {i for i in documented if not i.startswith("tests/")}
    assert set(ids) <= listed, f"not in {DOCS.name}: {sorted(set(ids) - listed)}"
    assert all(callable(globals().get(name)) for name in SEPARATE_TESTS)
    assert SEPARATE_TESTS <= listed, f"not in {DOCS.name}: {sorted(SEPARATE_TESTS - listed)}"
    separate = listed - set(ids)
    assert separate <= SEPARATE_TESTS, (
        f"in {DOCS.name} but neither a row nor a test here: {sorted(separate - SEPARATE_TESTS)}"
    )


# -- the cases that need more -----------------------------------------------------------------------------
SEPARATE_TESTS = {
    "test_a_full_disk_during_a_run_gives_one_line_and_no_complete_looking_output",
    "test_a_full_disk_before_anything_starts_leaves_nothing",
    "test_a_scenario_name_never_places_output_outside_runs",
    "test_overwritten_mcap_bytes_are_found_and_named",
    "test_report_replaces_a_previous_report_as_a_whole",
    "test_ament_prefix_path_pointing_nowhere_falls_back_to_the_interpreters_prefix",
}


class Tmpfs:
    """A small tmpfs mounted at ``path`` for the test (root only; skips when mounting is refused)."""

    def __init__(self, path: Path, size: str):
        self.path, self.size = path, size

    def __enter__(self) -> Path:
        self.path.mkdir(parents=True, exist_ok=True)
        if shutil.which("mount") is None:
            pytest.skip("no mount command: a full disk cannot be made here")
        done = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={self.size}", "tmpfs", str(self.path)], capture_output=True, text=True
        )
        if done.returncode != 0:
            pytest.skip(f"a small tmpfs cannot be mounted here (root and CAP_SYS_ADMIN needed): {done.stderr.strip()}")
        return self.path

    def __exit__(self, *exc_info) -> None:
        subprocess.run(["umount", "-l", str(self.path)], capture_output=True)


def fill_up(folder: Path) -> None:
    """Write zeros into ``folder`` until its device is full."""
    fd = os.open(folder / "filler", os.O_WRONLY | os.O_CREAT)
    try:
        while True:
            os.write(fd, b"\0" * 4096)
    except OSError as exc:
        assert exc.errno == errno.ENOSPC, exc
    finally:
        os.close(fd)
    assert shutil.disk_usage(folder).free == 0


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.slow
def test_a_full_disk_during_a_run_gives_one_line_and_no_complete_looking_output(tmp_path, domain_id):
    """A run whose disk fills while it records (a tmpfs smaller than the bag) ends with one clear
    line naming the full device, exits 2, and leaves no file that reads as complete: the bag is
    refused as truncated and its run description is whole or absent."""
    with Tmpfs(tmp_path / "small", "400k") as disk:
        out = disk / "run"
        result = cmas("run", "--duration", 10, "--speed", 0, "--no-viz", "--progress", "off", "--out", out, timeout=300)
        assert result.returncode == 2, result.stdout + result.stderr
        assert "Traceback" not in result.stderr, result.stderr
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        errors = [line for line in lines if line.startswith("cmas run: error: ")]
        assert errors == lines[-1:], "one error line, the last: " + result.stderr
        last = lines[-1]
        assert last.startswith("cmas run: error: no space left on the device of "), result.stderr
        assert "the run failed" in last and "cmas bag reindex" in last, last
        with pytest.raises(BagError, match="truncated"):
            open_bag(out / "bag")
        assert not (out / "bag" / "metadata.yaml").exists()
        for kept in (out / "bag" / "run").glob("*"):  # each copy whole, or not there at all
            original = {"params.yaml": out / "params.yaml", "scenario.yaml": PAPER, "gains.json": REPAIRED_GAINS}
            assert kept.read_bytes() == original[kept.name].read_bytes(), kept
        metrics = out / "bag" / "metrics.json"
        assert not metrics.exists() or json.loads(metrics.read_text())["status"] == "failed"
        assert not any(p.name.endswith(".tmp") for p in out.rglob("*")), "no temporary file is left"


@pytest.mark.ros
@pytest.mark.processes
def test_a_full_disk_before_anything_starts_leaves_nothing(tmp_path, good_bag, domain_id):
    """On a device already full: run and report refuse in one line and leave nothing; synth says
    so before it solves."""
    with Tmpfs(tmp_path / "full", "64k") as disk:
        fill_up(disk)
        line = one_error_line(cmas("run", "--out", disk / "run"), "cmas run")
        assert "--out: cannot write to" in line and "No space left on device" in line, line
        line = one_error_line(cmas("report", good_bag, "--out", disk / "report"), "cmas report")
        assert "--out: cannot write" in line and "bytes free" in line, line
        line = one_error_line(cmas("synth", "--config", REPAIRED, "--out", disk / "g.json"), "cmas synth")
        assert "--out: cannot write" in line and "bytes free" in line, line
        assert sorted(p.name for p in disk.iterdir()) == ["filler"], "nothing is left behind"


def test_a_scenario_name_never_places_output_outside_runs(tmp_path, monkeypatch, domain_id):
    """A name with ``../`` or ``/`` is refused (it names runs/<name>-<date>), as is any default
    folder that would not be inside runs/; a name taken from the file's stem is made a plain one."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    data = yaml.safe_load(PAPER.read_text())
    for name in ("../escape", "../../escape", "a/../../b", "/abs", ".hidden", ".."):
        path = tmp_path / "named.yaml"
        path.write_text(yaml.safe_dump({**data, "name": name}))
        line = one_error_line(cmas("run", "--scenario", path), "cmas run")
        assert "name: expected a plain name" in line and repr(name) in line, line
        line = one_error_line(cmas("compare", "--scenario", path), "cmas compare")
        assert "name: expected a plain name" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["named.yaml", "work"], "nothing outside"
    assert list(work.iterdir()) == [], "nothing inside either"

    stem = tmp_path / "..my mission (v2).yaml"
    stem.write_text(yaml.safe_dump({k: v for k, v in data.items() if k != "name"}))
    assert load_scenario(stem).name == "my_mission__v2_"
    with pytest.raises(ScenarioError, match="outside"):
        new_output_folder(None, "../escape-20260101")
    assert new_output_folder(None, "paper-20260101") == work / "runs" / "paper-20260101"


@pytest.mark.ros
@pytest.mark.processes
def test_overwritten_mcap_bytes_are_found_and_named(good_bag, tmp_path):
    """Bytes overwritten in the middle of a chunk (the bag still ends as a finished file, with a
    summary that reads fine): report and replay refuse it naming the chunk, never read it as
    whole; --allow-truncated reports on the intact chunks and says which was skipped; reindex
    leaves it as it is. A damaged summary alone is no loss: the records are read instead."""
    whole = topic_counts(open_bag(good_bag))
    bag = tmp_path / "bag"
    shutil.copytree(good_bag, bag)
    (mcap,) = bag.glob("*.mcap")
    start, length = chunk_in_the_middle(mcap)
    at = overwrite(mcap, b"\x00")
    assert start < at < start + length
    damaged = mcap.read_bytes()

    for command in (["report", bag, "--out", tmp_path / "r"], ["replay", bag, "--check-controller"]):
        line = one_error_line(cmas(*command), f"cmas {command[0]}")
        assert f"is damaged: the chunk at byte {start} (its data fails its CRC check)" in line, line
    assert not (tmp_path / "r").exists()

    result = cmas("report", bag, "--out", tmp_path / "r", "--allow-truncated")
    assert result.returncode == 0, result.stderr
    assert f"skipped as damaged: the chunk at byte {start}" in result.stderr
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert 0 < metrics["recording"]["messages"] < sum(whole.values()), metrics["recording"]

    line = one_error_line(cmas("bag", "reindex", bag), "cmas bag")
    assert "is damaged" in line and "(nothing was changed)" in line
    assert mcap.read_bytes() == damaged and not list(bag.glob("*.orig"))

    summary_only = tmp_path / "summary-only"
    shutil.copytree(good_bag, summary_only)
    (mcap,) = summary_only.glob("*.mcap")
    data = bytearray(mcap.read_bytes())
    data[-200:-190] = b"\xff" * 10  # inside the summary section, before the footer
    mcap.write_bytes(bytes(data))
    opened = open_bag(summary_only)
    assert not opened.indexed and opened.truncation is None and topic_counts(opened) == whole


@pytest.mark.ros
@pytest.mark.processes
def test_report_replaces_a_previous_report_as_a_whole(good_bag, tmp_path):
    out = tmp_path / "report"
    assert cmas("report", good_bag, "--out", out).returncode == 0
    first = _snapshot(out)
    assert set(first) == {"metrics.json", "summary.md", *(f"{n}.png" for n in FIGURES)}
    result = cmas("report", good_bag, "--out", out)
    assert result.returncode == 0, result.stderr
    assert set(_snapshot(out)) == set(first), "the new report took the old one's place, file for file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"], "no work folder is left beside it"
    (out / "notes.txt").write_text("mine")
    line = one_error_line(cmas("report", good_bag, "--out", out), "cmas report")
    assert "notes.txt" in line and (out / "notes.txt").read_text() == "mine"


def test_ament_prefix_path_pointing_nowhere_falls_back_to_the_interpreters_prefix(tmp_path):
    """The shipped data is found without AMENT_PREFIX_PATH's help (the venv's own index), and a
    package that is nowhere is named with every prefix searched."""
    env = {**os.environ, "AMENT_PREFIX_PATH": str(tmp_path / "nowhere")}
    python = [str(VENV / "bin" / "python"), "-m", "cmas_tools.cli"]
    done = subprocess.run(
        [*python, "offline", "--scenario", "paper", "--duration", "0.1"], capture_output=True, text=True, env=env
    )
    assert done.returncode == 0 and done.stdout.startswith("offline: paper"), done.stderr
    done = subprocess.run(
        [*python, "offline", "--scenario", "package://no_such_pkg/s.yaml"], capture_output=True, text=True, env=env
    )
    line = one_error_line(done, "cmas offline")
    assert f"not in the ament index of {tmp_path / 'nowhere'}, {VENV}" in line, line

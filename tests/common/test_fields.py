"""cmas_common.fields: every getter with a good value and each kind of bad one, keys, errors, files."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from cmas_common.fields import FieldError, Fields, field_error, load_yaml, parse_yaml, read_text, read_yaml
from cmas_common.resources import share_path


class DemoError(FieldError):
    """A caller's own error class."""


def fields(data, where="sec", allowed=None, required=()):
    return Fields("f.yaml", where, data, allowed=allowed, required=required, error=DemoError)


def refused(call, message):
    with pytest.raises(DemoError) as caught:
        call()
    assert str(caught.value) == message
    return caught.value


# --- the mapping, its keys, names and errors -----------------------------------------------------


def test_error_names_source_and_field_and_is_the_callers_class():
    error = refused(lambda: fields({"a": "x"}).number("a"), "f.yaml: sec.a: expected a finite number, got 'x'")
    assert isinstance(error, FieldError) and isinstance(error, ValueError)
    assert str(field_error(DemoError, "", "a.b", "bad")) == "a.b: bad"  # no source: starts at the field
    assert str(field_error(DemoError, "f", "", "bad")) == "f: <top level>: bad"


def test_not_a_mapping():
    refused(lambda: fields([1, 2]), "f.yaml: sec: expected a mapping, got list")
    refused(
        lambda: Fields("f.yaml", "", None, error=DemoError), "f.yaml: <top level>: expected a mapping, got NoneType"
    )


def test_unknown_key_with_and_without_a_hint():
    refused(
        lambda: fields({"sigam": 1}, allowed=("sigma", "mu")),
        "f.yaml: sec.sigam: unknown key (did you mean 'sigma'?); allowed: sigma, mu",
    )
    refused(lambda: fields({"zzz": 1}, allowed={"mu", "sigma"}), "f.yaml: sec.zzz: unknown key; allowed: mu, sigma")
    refused(
        lambda: fields({"v_ref": 1}).unknown("v_ref", ("v_r", "e_x"), kind="scheduling variable"),
        "f.yaml: sec.v_ref: unknown scheduling variable (did you mean 'v_r'?); allowed: v_r, e_x",
    )


def test_missing_key():
    refused(lambda: fields({"a": 1}, allowed=("a", "b", "c"), required=("b", "c")), "f.yaml: sec.b: missing")
    refused(lambda: fields({}).number("a"), "f.yaml: sec.a: missing")
    assert fields({}).get("a", 3) == 3 and fields({}).number("a", 2) == 2.0
    f = fields({"a": 1}, allowed=("a", "b"), required=("a",))
    assert "a" in f and "b" not in f and f.get("a") == 1 and f.get("b", None) is None


def test_top_level_names_and_arguments():
    top = Fields("f.yaml", "", {"k": -1}, error=DemoError)
    refused(lambda: top.number("k", positive=True), "f.yaml: k: expected a positive number, got -1")
    refused(lambda: top.fail("", "no"), "f.yaml: <top level>: no")
    args = Fields.arguments(radius=0)
    with pytest.raises(FieldError, match=r"^radius: expected a positive number, got 0$"):
        args.number("radius", positive=True)


# --- numbers ----------------------------------------------------------------------------------------


def test_number_good_values():
    f = fields({"a": 2, "b": 0.5, "c": np.float32(1.5), "d": np.int64(3), "z": 0, "n": None})
    assert f.number("a") == 2.0 and isinstance(f.number("a"), float)
    assert f.number("b", positive=True) == 0.5 and f.number("c") == 1.5 and f.number("d") == 3.0
    assert f.number("z", nonnegative=True) == 0.0
    assert f.number("n", allow_none=True) is None and f.number("absent", None, allow_none=True) is None


@pytest.mark.parametrize(
    "value,kind,message",
    [
        ("1", {}, "expected a finite number, got '1'"),
        (True, {}, "expected a finite number, got True"),
        (None, {}, "expected a finite number, got None"),
        ([1], {}, "expected a finite number, got [1]"),
        (float("nan"), {}, "expected a finite number, got nan"),
        (float("inf"), {"positive": True}, "expected a positive number, got inf"),
        (0, {"positive": True}, "expected a positive number, got 0"),
        (-0.5, {"positive": True}, "expected a positive number, got -0.5"),
        (False, {"positive": True}, "expected a positive number, got False"),
        (-1, {"nonnegative": True}, "expected a number >= 0, got -1"),
        ("x", {"nonnegative": True}, "expected a number >= 0, got 'x'"),
    ],
)
def test_number_bad_values(value, kind, message):
    refused(lambda: fields({"a": value}).number("a", **kind), f"f.yaml: sec.a: {message}")


def test_number_ranges_are_inclusive_and_say_their_unit():
    f = fields({"top": 100, "low": -100, "zero": 0, "over": 100.0000001, "under": -101, "huge": 1e300, "x": "x"})
    assert f.number("top", positive=True, maximum=100) == 100.0
    assert f.number("low", minimum=-100, maximum=100) == -100.0 and f.number("zero", nonnegative=True, maximum=1) == 0
    refused(
        lambda: f.number("over", positive=True, maximum=100, unit="m/s"),
        "f.yaml: sec.over: expected a positive number up to 100 m/s, got 100.0000001",
    )
    refused(
        lambda: f.number("zero", positive=True, maximum=100),
        "f.yaml: sec.zero: expected a positive number up to 100, got 0",
    )
    refused(
        lambda: f.number("under", minimum=-100, maximum=100, unit="rad"),
        "f.yaml: sec.under: expected a number in -100..100 rad, got -101",
    )
    refused(
        lambda: f.number("huge", nonnegative=True, maximum=1000),
        "f.yaml: sec.huge: expected a number in 0..1000, got 1e+300",
    )
    refused(lambda: f.number("low", minimum=0.5, unit="s"), "f.yaml: sec.low: expected a number >= 0.5 s, got -100")
    refused(lambda: f.number("top", maximum=10), "f.yaml: sec.top: expected a number <= 10, got 100")
    refused(lambda: f.number("x", minimum=-1, maximum=1), "f.yaml: sec.x: expected a number in -1..1, got 'x'")


def test_a_limit_bounds_every_number_without_a_range_of_its_own_below_it():
    f = Fields("f.yaml", "", {"a": 1e6, "b": -1e7, "sub": {"c": 1e300}, "l": [{"d": 2e6}]}, limit=1e6, error=DemoError)
    assert f.number("a") == 1e6 and f.number("b", minimum=-1e9, maximum=0) == -1e7  # its own range wins
    refused(lambda: f.number("b"), "f.yaml: b: expected a number in -1e+06..1e+06, got -1e+07")
    refused(
        lambda: f.mapping("sub").number("c", positive=True),
        "f.yaml: sub.c: expected a positive number up to 1e+06, got 1e+300",
    )
    refused(
        lambda: f.mappings("l")[0].number("d", nonnegative=True),
        "f.yaml: l[0].d: expected a number in 0..1e+06, got 2e+06",
    )
    assert Fields("f.yaml", "", {"c": 1e300}).number("c") == 1e300, "no limit: any finite number"


def test_integer_bounds_are_inclusive():
    f = fields({"lo": 0, "hi": 10, "below": -1, "above": 11, "whole": 3.0, "half": 2.5, "b": True})
    assert f.integer("lo", minimum=0, maximum=10) == 0 and f.integer("hi", minimum=0, maximum=10) == 10
    assert f.integer("whole") == 3 and isinstance(f.integer("whole"), int)
    assert f.integer("hi", maximum=10) == 10 and f.integer("lo", minimum=0) == 0
    refused(
        lambda: f.integer("below", minimum=0, maximum=10), "f.yaml: sec.below: expected a whole number in 0..10, got -1"
    )
    refused(
        lambda: f.integer("above", minimum=0, maximum=10), "f.yaml: sec.above: expected a whole number in 0..10, got 11"
    )
    refused(lambda: f.integer("above", maximum=10), "f.yaml: sec.above: expected a whole number <= 10, got 11")
    refused(lambda: f.integer("below", minimum=0), "f.yaml: sec.below: expected a whole number >= 0, got -1")
    refused(lambda: f.integer("half"), "f.yaml: sec.half: expected a whole number, got 2.5")
    refused(lambda: f.integer("b"), "f.yaml: sec.b: expected a whole number, got True")
    top = 2**63 - 1
    assert fields({"s": top}).integer("s", minimum=0, maximum=top) == top


# --- text, strings, boolean ----------------------------------------------------------------------------


def test_text():
    f = fields({"s": "circle", "e": "", "n": 3})
    assert f.text("s") == "circle" and f.text("s", choices=("circle", "lemniscate")) == "circle"
    assert f.text("absent", "world") == "world"
    refused(lambda: f.text("e"), "f.yaml: sec.e: expected a non-empty string, got ''")
    refused(lambda: f.text("n"), "f.yaml: sec.n: expected a non-empty string, got 3")
    refused(
        lambda: f.text("s", choices=("paper", "bounded")), "f.yaml: sec.s: expected one of paper, bounded, got 'circle'"
    )
    refused(lambda: f.text("absent", None, choices=("a", "b")), "f.yaml: sec.absent: expected one of a, b, got None")


def test_strings():
    f = fields({"l": ["a", "b"], "e": [], "m": ["a", 1], "s": "a"})
    assert f.strings("l") == ["a", "b"] and f.strings("e") == []
    refused(lambda: f.strings("e", nonempty=True), "f.yaml: sec.e: expected a non-empty list of strings, got []")
    refused(lambda: f.strings("m"), "f.yaml: sec.m: expected a list of strings, got ['a', 1]")
    refused(lambda: f.strings("s"), "f.yaml: sec.s: expected a list of strings, got 'a'")


def test_boolean():
    f = fields({"t": True, "f": False, "s": "yes", "i": 1})
    assert f.boolean("t") is True and f.boolean("f") is False and f.boolean("absent", False) is False
    refused(lambda: f.boolean("s"), "f.yaml: sec.s: expected true or false, got 'yes'")
    refused(lambda: f.boolean("i"), "f.yaml: sec.i: expected true or false, got 1")


# --- poses, arrays, named numbers -----------------------------------------------------------------------


def test_pose():
    f = fields({"p": [1, 2.5, -0.5], "t": (0, 0, 0), "short": [0, 1], "nan": [0, 0, float("nan")], "b": [0, 0, True]})
    assert f.pose("p") == (1.0, 2.5, -0.5) and f.pose("t") == (0.0, 0.0, 0.0)
    for key, got in (("short", "[0, 1]"), ("nan", "[0, 0, nan]"), ("b", "[0, 0, True]")):
        refused(lambda key=key: f.pose(key), f"f.yaml: sec.{key}: expected [x, y, heading] (m, m, rad), got {got}")


def test_pose_ranges_name_the_coordinate():
    f = fields({"edge": [1e6, -1e6, -7], "far": [0, 1e308, 0], "spun": [0, 0, 8]})
    assert f.pose("edge", reach=1e6, turns=7) == (1e6, -1e6, -7.0)
    assert f.pose("far") == (0.0, 1e308, 0.0), "no range asked: any finite pose"
    refused(
        lambda: f.pose("far", reach=1e6, turns=7),
        "f.yaml: sec.far[1]: expected a number in -1e+06..1e+06 m (y), got 1e+308",
    )
    refused(
        lambda: f.pose("spun", reach=1e6, turns=7),
        "f.yaml: sec.spun[2]: expected a number in -7..7 rad (heading), got 8",
    )


def test_array():
    f = fields({"G": [[1, 2], [3, 4], [5, 6]], "v": (1, 2), "a": np.zeros((2, 3)).tolist()})
    np.testing.assert_array_equal(f.array("G", (3, 2)), [[1, 2], [3, 4], [5, 6]])
    assert f.array("v", (2,)).tolist() == [1.0, 2.0] and f.array("a", (2, 3)).shape == (2, 3)
    refused(
        lambda: f.array("G", (2, 2)),
        "f.yaml: sec.G: expected shape (2, 2) (a list of 2 lists of 2 numbers), got a list of 3",
    )
    refused(
        lambda: f.array("G", (3, 3)), "f.yaml: sec.G[0]: expected shape (3,) (a list of 3 numbers), got a list of 2"
    )
    refused(
        lambda: fields({"G": [[1, "x"]]}).array("G", (1, 2)), "f.yaml: sec.G[0][1]: expected a finite number, got 'x'"
    )
    refused(
        lambda: fields({"G": 5}).array("G", (2,)), "f.yaml: sec.G: expected shape (2,) (a list of 2 numbers), got 5"
    )
    refused(
        lambda: fields({"F": [[[1]]]}).array("F", (1, 1, 2)),
        "f.yaml: sec.F[0][0]: expected shape (2,) (a list of 2 numbers), got a list of 1",
    )


def test_named_numbers():
    f = fields({"b": {"v": 0.1, "omega": 2}, "x": {"v": 0.1}, "y": {"v": 0, "omega": 1}, "z": [1]})
    assert f.named_numbers("b", ("v", "omega"), positive=True).tolist() == [0.1, 2.0]
    refused(lambda: f.named_numbers("x", ("v", "omega")), "f.yaml: sec.x.omega: missing")
    refused(
        lambda: f.named_numbers("y", ("v", "omega"), positive=True),
        "f.yaml: sec.y.v: expected a positive number, got 0",
    )
    refused(lambda: f.named_numbers("z", ("v",)), "f.yaml: sec.z: expected a mapping, got list")


# --- paths -----------------------------------------------------------------------------------------------


def test_path(tmp_path):
    f = fields(
        {
            "rel": "g.json",
            "abs": str(tmp_path / "a.json"),
            "pkg": "package://cmas_leader/gains/repaired.json",
            "null": None,
            "num": 3,
            "badpkg": "package://cmas_leader",
            "empty": "",
        }
    )
    assert f.path("rel", anchor=tmp_path) == tmp_path.resolve() / "g.json"
    assert f.path("rel") == Path.cwd().resolve() / "g.json"
    assert f.path("abs") == (tmp_path / "a.json").resolve()
    assert f.path("pkg") == share_path("cmas_leader", "gains", "repaired.json").resolve()
    assert f.path("null", allow_none=True) is None and f.path("absent", None, allow_none=True) is None
    for key, got in (("num", "3"), ("null", "None"), ("empty", "''")):
        refused(
            lambda key=key: f.path(key),
            f"f.yaml: sec.{key}: expected a file path (or package://<package>/<path>), got {got}",
        )
    refused(
        lambda: f.path("badpkg"), "f.yaml: sec.badpkg: 'package://cmas_leader': expected package://<package>/<path>"
    )


# --- nested mappings and lists of them -------------------------------------------------------------------


def test_mapping_and_mappings():
    f = fields(
        {"rates": {"control": 50}, "limits": None, "robots": [{"id": "a"}, {"id": "b", "x": 1}], "bad": {"a": 1}}
    )
    rates = f.mapping("rates", {}, allowed=("physics", "control"))
    assert rates.where == "sec.rates" and rates.number("control") == 50.0
    assert f.mapping("limits", {}).data == {} and f.mapping("absent", {}).data == {}  # null counts as absent
    refused(lambda: f.mapping("limits"), "f.yaml: sec.limits: expected a mapping, got NoneType")
    refused(lambda: f.mapping("bad", allowed=("b",)), "f.yaml: sec.bad.a: unknown key; allowed: b")
    refused(lambda: f.mappings("robots", allowed=("id",)), "f.yaml: sec.robots[1].x: unknown key; allowed: id")
    robots = f.mappings("robots", allowed=("id", "x"), required=("id",))
    assert [r.text("id") for r in robots] == ["a", "b"] and robots[1].where == "sec.robots[1]"
    refused(lambda: robots[0].fail("id", "taken"), "f.yaml: sec.robots[0].id: taken")
    refused(lambda: f.mappings("rates"), "f.yaml: sec.rates: expected a list, got dict")


# --- files -------------------------------------------------------------------------------------------------


def test_read_text(tmp_path):
    good = tmp_path / "a.yaml"
    good.write_text("x: 1\n")
    assert read_text(good) == "x: 1\n"
    missing = tmp_path / "none.yaml"
    refused(lambda: read_text(missing, DemoError), f"{missing}: file: not found")
    refused(lambda: read_text(tmp_path, DemoError), f"{tmp_path}: file: cannot be read (Is a directory)")


# --- the YAML reading ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text,value",
    [
        ("1e-9", 1e-9),  # YAML 1.1: the string '1e-9'
        ("1E+3", 1000.0),
        ("-2.5e-3", -2.5e-3),
        (".5", 0.5),  # YAML 1.1: 0.5 too, but '-.5' a string
        ("-.5", -0.5),
        ("1.", 1.0),
        ("1.0e+300", 1e300),
        ("0.2", 0.2),
        ("1.5707963267948966", 1.5707963267948966),
        (".inf", math.inf),
        ("-.Inf", -math.inf),
        ("5", 5),
        ("-3", -3),
        ("012", 12),  # YAML 1.1: octal 10
        ("0o17", 15),
        ("0x1F", 31),
        ("1_000", 1000),  # as YAML 1.1: what the user means
        ("true", True),
        ("False", False),
        ("on", "on"),  # YAML 1.1: True
        ("OFF", "OFF"),  # YAML 1.1: False
        ("yes", "yes"),
        ("No", "No"),
        ("y", "y"),
        ("1:30", "1:30"),  # YAML 1.1: 90
        ("~", None),
        ("null", None),
        ("'1e-9'", "1e-9"),
        ("'on'", "on"),
    ],
)
def test_yaml_is_read_with_yaml_1_2_numbers_and_booleans(text, value):
    got = load_yaml(f"k: {text}\n")["k"]
    assert got == value and type(got) is type(value), (text, got)
    if isinstance(value, float):
        assert got.hex() == value.hex()


def test_numbers_both_yaml_versions_read_alike_read_bit_for_bit_alike():
    """Every YAML file shipped (scenarios, synthesis configs, the hosts example) reads as
    yaml.safe_load reads it, to the last bit of every float."""

    def same(a, b):
        if isinstance(a, dict):
            return type(b) is dict and list(a) == list(b) and all(same(a[k], b[k]) for k in a)
        if isinstance(a, list):
            return type(b) is list and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
        if isinstance(a, float):
            return type(b) is float and a.hex() == b.hex()
        return type(a) is type(b) and a == b

    files = [
        *share_path("cmas_tools", "scenarios").glob("*.yaml"),
        *share_path("cmas_leader", "config", "synthesis").glob("*.yaml"),
        *share_path("cmas_tools", "config").glob("*.yaml"),
    ]
    assert len(files) >= 10
    for path in files:
        text = path.read_text()
        assert same(yaml.safe_load(text), load_yaml(text)), path


@pytest.mark.parametrize(
    "text,message",
    [
        ("a: 1\nb: 2\na: 3\n", "f.yaml: a: key 'a' appears twice: lines 1 and 3"),
        (
            "reference:\n  type: circle\n  radius: 2\n  speed: 0.2\n  radius: 3\n",
            "f.yaml: reference.radius: key 'radius' appears twice: lines 3 and 5",
        ),
        ("f:\n  - {id: a}\n  - {id: b, id: c}\n", "f.yaml: f[1].id: key 'id' appears twice: lines 3 and 3"),
        ("x: {1: a, 1: b}\n", "f.yaml: x.1: key 1 appears twice: lines 1 and 1"),
        ("x: {1: a, 01: b}\n", "f.yaml: x.1: key 1 appears twice: lines 1 and 1"),  # the same number
    ],
)
def test_a_key_given_twice_is_refused_naming_both_lines(text, message):
    refused(lambda: parse_yaml(text, "f.yaml", DemoError), message)


def test_a_merge_key_may_be_given_again_and_keys_of_different_mappings_may_repeat():
    text = "base: &b {k: 1, j: 2}\nd:\n  <<: *b\n  k: 3\ne: {k: 4}\n"
    assert parse_yaml(text, "f.yaml") == {"base": {"k": 1, "j": 2}, "d": {"k": 3, "j": 2}, "e": {"k": 4}}
    assert parse_yaml("a: 1\nb: '1'\n", "f.yaml") == {"a": 1, "b": "1"}


def test_read_yaml_and_invalid_yaml(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("radius: 1e-9\nmode: OFF\n")
    assert read_yaml(path) == {"radius": 1e-9, "mode": "OFF"}
    path.write_text("a: [1, 2\n")
    with pytest.raises(FieldError, match=r"c.yaml: line 2: not valid YAML \(expected ',' or '\]'"):
        read_yaml(path)

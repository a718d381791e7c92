"""cmas_common.fields: every getter with a good value and each kind of bad one, keys, errors, files."""

from pathlib import Path

import numpy as np
import pytest

from cmas_common.fields import FieldError, Fields, field_error, read_text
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

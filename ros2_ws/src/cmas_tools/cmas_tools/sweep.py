"""Parameter sweeps over scenario fields: the spec, its points, their results (ROS-free).

A sweep spec is a YAML file::

    scenario: paper            # the base scenario: a shipped name or a path (relative to this file)
    duration: 20               # optional: simulated seconds of every point (default: the scenario's)
    design: grid               # grid (every combination) or random (``samples`` draws, ``seed``)
    parameters:                # scenario fields by their path in the scenario file
      network.default.delay.value: [0.0, 0.1, 0.2]       # a list of values
      noise.position_std: {from: 0.0, to: 0.02, num: 3}  # evenly spaced (grid), a range (random)
      noise.seed: [0, 1, 2]

A field path is dot-separated keys, with ``[i]`` for a list item (``followers[2].leader_weight``);
each point is the base scenario's mapping with those fields set, validated as a scenario file is
(a bad value is a clear error naming the point and the field). ``duration`` may be swept too.

Each point has a stable id (a hash of the base scenario's file, the duration and its values), so a
sweep folder can be resumed: a point whose result file exists is not computed again. Results are one
tidy table, a row per point and path (``offline`` or ``ros``), plus figures.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import io
import itertools
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cmas_common.atomic import write_json_atomic, write_text_atomic
from cmas_common.fields import FieldError, Fields, parse_yaml, read_text
from cmas_tools.scenario import Scenario, ScenarioError, scenario_from_dict, scenario_path

__all__ = [
    "Point",
    "SweepError",
    "SweepSpec",
    "load_sweep",
    "point_scenario",
    "read_results",
    "result_path",
    "write_table",
]


class SweepError(FieldError):
    """A sweep spec (or one of its points) that cannot be run; the message names the file and field."""


_FIELD_PATH = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])*(\.[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])*)*")
_DESIGNS = ("grid", "random")


@dataclass(frozen=True)
class Point:
    """One point of a sweep: its index in the design, its stable id and the values it sets."""

    index: int
    id: str
    values: dict[str, Any]


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: the base scenario's mapping and path, the duration, and the points."""

    path: Path
    scenario_path: Path
    scenario_data: dict[str, Any]
    duration: float | None
    design: str
    parameters: tuple[str, ...]
    points: tuple[Point, ...]
    text: str  # the spec as written: kept in the sweep folder (a folder holds one sweep)

    def scenario(self, point: Point) -> Scenario:
        """The validated scenario of ``point``."""
        return point_scenario(self, point)


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec and every one of its points' scenarios (``SweepError``)."""
    path = Path(path)
    text = read_text(path, SweepError)
    data = parse_yaml(text, str(path), SweepError)
    top = Fields(
        str(path),
        "",
        data,
        allowed={"scenario", "duration", "design", "samples", "seed", "parameters"},
        required={"scenario", "parameters"},
        error=SweepError,
    )
    given = top.text("scenario")
    relative = path.parent / given
    try:
        base = scenario_path(str(relative) if relative.exists() else given)
    except (ScenarioError, ValueError) as exc:
        top.fail("scenario", str(exc).removeprefix("--scenario: "))
    base_text = read_text(base, SweepError)
    base_data = parse_yaml(base_text, str(base), SweepError)
    if not isinstance(base_data, dict):
        top.fail("scenario", f"{base}: expected a scenario mapping")
    duration = top.number("duration", None, positive=True, allow_none=True)
    design = top.text("design", "grid", choices=_DESIGNS)
    params = top.mapping("parameters")
    if not params.data:
        params.fail("", "expected at least one field to sweep")
    for name in params.data:
        if not isinstance(name, str) or not _FIELD_PATH.fullmatch(name):
            params.fail(name, "expected a field path like noise.position_std or followers[2].leader_weight")
    if design == "grid":
        if "samples" in top or "seed" in top:
            top.fail("samples" if "samples" in top else "seed", "only for design: random")
        axes = {name: _grid_values(params, name) for name in params.data}
        combos = [dict(zip(axes, values)) for values in itertools.product(*axes.values())]
    else:
        samples = top.integer("samples", minimum=1, maximum=1_000_000)
        rng = np.random.default_rng(top.integer("seed", 0, minimum=0))
        draws = {name: _random_values(params, name, samples, rng) for name in params.data}
        combos = [{name: draws[name][k] for name in draws} for k in range(samples)]
    fingerprint = hashlib.sha256(base_text.encode()).hexdigest()
    points = tuple(Point(k, _point_id(fingerprint, duration, values), values) for k, values in enumerate(combos))
    spec = SweepSpec(path, base, base_data, duration, design, tuple(params.data), points, text)
    for point in points:  # every point is a valid scenario before anything runs
        spec.scenario(point)
    return spec


def _grid_values(params: Fields, name: str) -> list[Any]:
    value = params.get(name)
    if isinstance(value, list):
        if not value:
            params.fail(name, "expected at least one value")
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        span = params.mapping(name, allowed={"from", "to", "num"}, required={"from", "to", "num"})
        num = span.integer("num", minimum=1, maximum=100_000)
        return [float(v) for v in np.linspace(span.number("from"), span.number("to"), num)]
    params.fail(name, f"expected a list of values or {{from, to, num}}, got {value!r}")


def _random_values(params: Fields, name: str, samples: int, rng: np.random.Generator) -> list[Any]:
    value = params.get(name)
    if isinstance(value, list):  # drawn uniformly from the list
        if not value:
            params.fail(name, "expected at least one value")
        return [_plain(value[i]) for i in rng.integers(0, len(value), samples)]
    span = params.mapping(name, allowed={"from", "to"}, required={"from", "to"})
    low, high = span.number("from"), span.number("to")
    if high < low:
        span.fail("to", f"expected at least from ({low:g}), got {high:g}")
    return [float(v) for v in rng.uniform(low, high, samples)]


def _plain(value: Any) -> Any:
    """A YAML value as JSON can hold it (ids hash its JSON text)."""
    return json.loads(json.dumps(value))


def _point_id(fingerprint: str, duration: float | None, values: Mapping[str, Any]) -> str:
    key = json.dumps({"scenario": fingerprint, "duration": duration, "values": values}, sort_keys=True)
    return hashlib.sha256(key.encode()).hexdigest()[:16]


# -- a point's scenario -----------------------------------------------------------------------
_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)|\[([0-9]+)\]")


def set_field(data: dict[str, Any], path: str, value: Any) -> None:
    """Set the field at ``path`` (``a.b[2].c``) in nested mappings and lists, creating missing
    mappings on the way; a list index must exist (``IndexError``/``TypeError`` otherwise)."""
    steps: list[str | int] = []
    for part in path.split("."):
        for key, index in _STEP.findall(part):
            steps.append(key if key else int(index))
    node: Any = data
    for step, after in zip(steps, steps[1:]):
        if isinstance(step, int):
            node = node[step]
            continue
        if not isinstance(node, dict):
            raise TypeError(f"{step}: inside a {type(node).__name__}, not a mapping")
        if node.get(step) is None:
            node[step] = [] if isinstance(after, int) else {}
        node = node[step]
    last = steps[-1]
    if isinstance(last, int):
        node[last] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise TypeError(f"{last}: inside a {type(node).__name__}, not a mapping")


def point_scenario(spec: SweepSpec, point: Point) -> Scenario:
    """The base scenario with the point's values set, validated (errors name the point)."""
    data = copy.deepcopy(spec.scenario_data)
    where = f"{spec.path}: point {point.index} ({_describe(point.values)})"
    for name, value in point.values.items():
        if name == "duration":
            continue
        try:
            set_field(data, name, value)
        except (IndexError, KeyError, TypeError) as exc:
            raise SweepError(
                f"{spec.path}: parameters.{name}: no such field in {spec.scenario_path.name} ({exc})"
            ) from None
    try:
        scenario = scenario_from_dict(data, spec.scenario_path)
    except ScenarioError as exc:
        raise SweepError(f"{where}: {exc}") from None
    return scenario


def point_duration(spec: SweepSpec, point: Point) -> float:
    """Simulated seconds of ``point``: its swept ``duration``, the spec's, or the scenario's."""
    if "duration" in point.values:
        return float(point.values["duration"])
    return spec.duration or spec.scenario(point).duration


def _describe(values: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in values.items())


# -- the sweep folder ---------------------------------------------------------------------------
def result_path(out: Path, point: Point, path_kind: str = "offline") -> Path:
    """Where the result of ``point`` on ``path_kind`` (offline or ros) is kept."""
    return out / "points" / path_kind / f"{point.id}.json"


def write_result(out: Path, point: Point, path_kind: str, figures: Mapping[str, Any]) -> Path:
    """Keep one point's result (atomically: a killed sweep leaves whole files only)."""
    return write_json_atomic(
        result_path(out, point, path_kind),
        {"index": point.index, "id": point.id, "path": path_kind, "values": point.values, "figures": dict(figures)},
    )


def read_results(
    out: Path, points: Iterable[Point], path_kind: str = "offline", failed: bool = False
) -> dict[str, dict[str, Any]]:
    """The kept results of ``points`` by point id (a file that does not parse is not a result); a
    point that failed counts only with ``failed`` (a resumed sweep tries it again)."""
    found = {}
    for point in points:
        try:
            data = json.loads(result_path(out, point, path_kind).read_text())
        except (OSError, ValueError):
            continue
        if data.get("id") != point.id or data.get("values") != point.values:
            continue
        if failed or "error" not in data.get("figures", {}):
            found[point.id] = data
    return found


def table_rows(spec: SweepSpec, results: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Tidy rows: point, id, path, one column per swept field, one per figure."""
    rows = []
    for result in sorted(results, key=lambda r: (r["index"], r["path"])):
        row: dict[str, Any] = {"point": result["index"], "id": result["id"], "path": result["path"]}
        row.update({name: result["values"].get(name) for name in spec.parameters})
        row.update(result["figures"])
        rows.append(row)
    return rows


def write_table(out: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """``results.csv``: the tidy table (columns in first-seen order; a missing figure is empty)."""
    columns: list[str] = []
    for row in rows:
        columns += [c for c in row if c not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, restval="", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(v) for k, v in row.items()})
    return write_text_atomic(out / "results.csv", buffer.getvalue())


def _cell(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return value

"""A sweep spec (TOML): the task, the fixed settings (``[base]``) and a design over parameter
paths, either a full grid (``[grid]``, one list per path, every combination) or a seeded
random design (``[random]``: ``points``, ``seed`` and one distribution per path).

Every error names the field it is about, and is raised when the spec is read, before any
work is sent anywhere.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stribeck.core.errors import ParameterError
from stribeck.core.sweep.params import PARAMS, TASKS, param

EXAMPLES = Path(__file__).with_name("examples")
MAX_POINTS = 1_000_000
"""a design is held in memory as a list of points: beyond this, split the sweep"""
_DIST_KEYS = {"low", "high", "log", "choices"}
_STANDIN_ONLY = ("scenario", "spread")


def example_names() -> list[str]:
    return sorted(p.stem for p in EXAMPLES.glob("*.toml"))


def example_text(name: str) -> str:
    path = EXAMPLES / f"{name}.toml"
    if not path.is_file():
        raise ParameterError(f"unknown example {name!r}; there are: {', '.join(example_names())}")
    return path.read_text()


@dataclass(frozen=True)
class Point:
    index: int
    """the point's place in the design, 0-based (the ``point`` column)"""
    values: dict
    """swept parameter path -> value"""


@dataclass(frozen=True)
class SweepSpec:
    name: str
    task: str
    base: dict
    """fixed settings, path -> value (validated)"""
    design: str
    """grid or random"""
    axes: dict
    """grid: path -> list of values; random: path -> distribution (dict) or list of choices"""
    seed: int
    """seed of the random design and the default unit seed"""
    n_random: int = 0

    @property
    def paths(self) -> list[str]:
        return list(self.axes)

    @property
    def hash(self) -> str:
        """16 hex digits of SHA-256 over the canonical spec (not its formatting or comments)"""
        doc = {"task": self.task, "base": self.base, "design": self.design, "axes": self.axes, "seed": self.seed}
        doc["points"] = self.n_random
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]

    def __len__(self) -> int:
        if self.design == "random":
            return self.n_random
        return int(np.prod([len(v) for v in self.axes.values()]))

    def points(self) -> list[Point]:
        if self.design == "grid":
            combos = itertools.product(*self.axes.values())
            return [Point(i, dict(zip(self.axes, c, strict=True))) for i, c in enumerate(combos)]
        rng = np.random.default_rng(self.seed)
        draws = {path: _draw(path, dist, rng, self.n_random) for path, dist in self.axes.items()}
        return [Point(i, {p: draws[p][i] for p in self.axes}) for i in range(self.n_random)]

    @property
    def rig(self) -> str:
        """``nominal`` or ``standin``: as [base] says; else the stand-in where a stand-in
        setting is named (or the task records one), the nominal rig otherwise."""
        if "rig" in self.base:
            return self.base["rig"]
        named = [p for p in (*self.axes, *self.base) if p.startswith("effects.") or p in _STANDIN_ONLY]
        return "standin" if named or self.task == "diagnose" else "nominal"

    def setting(self, path: str, values: dict, default=None):
        """The value of ``path`` at a point: swept, else fixed in [base], else ``default``."""
        if path in values:
            return values[path]
        return self.base.get(path, default)


def _draw(path: str, dist, rng: np.random.Generator, n: int) -> list:
    p = PARAMS[path]
    if isinstance(dist, list):
        return [dist[int(k)] for k in rng.integers(len(dist), size=n)]
    if "choices" in dist:
        c = dist["choices"]
        return [c[int(k)] for k in rng.integers(len(c), size=n)]
    lo, hi = dist["low"], dist["high"]
    if p.kind is int:
        return [int(v) for v in rng.integers(int(lo), int(hi) + 1, size=n)]
    if dist.get("log"):
        return [float(v) for v in np.exp(rng.uniform(np.log(lo), np.log(hi), size=n))]
    return [float(v) for v in rng.uniform(lo, hi, size=n)]


def _flatten(table: dict, prefix: str = "") -> dict:
    """TOML dotted keys (``gains.nfl.kv = [...]``) nest tables: back to paths. A table of
    distribution keys (low/high/log/choices) is a value, not a level."""
    out = {}
    for k, v in table.items():
        path = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and not (v and set(v) <= _DIST_KEYS):
            out.update(_flatten(v, path))
        else:
            out[path] = v
    return out


def load_spec(path: str | Path) -> SweepSpec:
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ParameterError(f"cannot read sweep spec {path}: {exc.strerror}") from None
    return parse_spec(text, p.name)


def parse_spec(text: str, source: str = "spec") -> SweepSpec:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"sweep spec {source}: not valid TOML: {exc}") from None
    task, seed = _task_and_seed(doc, source)
    base = _base(doc, source, task)
    if ("grid" in doc) == ("random" in doc):
        raise ParameterError(f"sweep spec {source}: give exactly one design, [grid] or [random]")
    if "grid" in doc:
        design, axes, n_random = "grid", _grid_axes(doc["grid"], source, task), 0
    else:
        design = "random"
        axes, n_random = _random_axes(doc["random"], source, task)
    clash = sorted(set(axes) & set(base))
    if clash:
        raise ParameterError(f"sweep spec {source}: {clash[0]!r} is both fixed in [base] and swept")
    spec = SweepSpec(str(doc.get("name", Path(source).stem)), task, base, design, axes, seed, n_random)
    if len(spec) > MAX_POINTS:
        raise ParameterError(f"sweep spec {source}: {len(spec)} points, more than {MAX_POINTS}")
    _check_consistent(spec, source)
    return spec


def _task_and_seed(doc: dict, source: str) -> tuple[str, int]:
    """The spec's task and seed, once its fields are all known ones."""
    known = {"name", "description", "task", "seed", "base", "grid", "random"}
    extra = sorted(set(doc) - known)
    if extra:
        raise ParameterError(f"sweep spec {source}: unknown field {extra[0]!r}; fields are {', '.join(sorted(known))}")
    task = doc.get("task")
    if task not in TASKS:
        raise ParameterError(f"sweep spec {source}: task must be one of {', '.join(TASKS)}, got {task!r}")
    seed = doc.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError(f"sweep spec {source}: seed must be a whole number >= 0, got {seed!r}")
    return task, seed


def _base(doc: dict, source: str, task: str) -> dict:
    """The [base] table: every point's fixed parameters, each checked."""
    if not isinstance(doc.get("base", {}), dict):
        raise ParameterError(f"sweep spec {source}: base must be a table")
    return {
        path: param(path, f"{source} [base]", task).check(v, f"{source} [base]")
        for path, v in _flatten(doc.get("base", {})).items()
    }


def _grid_axes(table, source: str, task: str) -> dict:
    where = f"{source} [grid]"
    if not isinstance(table, dict):
        raise ParameterError(f"{where}: must be a table of parameter path = [values]")
    axes = _flatten(table)
    if not axes:
        raise ParameterError(f"{where}: the grid is empty (no parameter to sweep)")
    out = {}
    for path, values in axes.items():
        p = param(path, where, task)
        if not isinstance(values, list):
            raise ParameterError(f"{where}: {path} must be a list of values, got {values!r}")
        if not values:
            raise ParameterError(f"{where}: {path} is empty: the grid has no points")
        checked = [p.check(v, where) for v in values]
        if len(set(checked)) != len(checked):
            raise ParameterError(f"{where}: {path} repeats a value: {values}")
        out[path] = checked
    return out


def _random_axes(table, source: str, task: str) -> tuple[dict, int]:
    where = f"{source} [random]"
    if not isinstance(table, dict):
        raise ParameterError(f"{where}: must be a table with points and parameter distributions")
    table = dict(table)
    n = table.pop("points", None)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ParameterError(f"{where}: points must be a whole number >= 1, got {n!r}")
    axes = _flatten(table)
    if not axes:
        raise ParameterError(f"{where}: no parameter to sweep")
    out = {path: _distribution(param(path, where, task), path, dist, where) for path, dist in axes.items()}
    return out, n


def _distribution(p, path: str, dist, where: str):
    """One parameter's distribution of a random design: a list of choices, ``{choices = [..]}``
    or ``{low, high[, log]}``, its values checked by the parameter ``p``."""
    if isinstance(dist, list):
        if not dist:
            raise ParameterError(f"{where}: {path} is an empty list of choices")
        return [p.check(v, where) for v in dist]
    if not isinstance(dist, dict):
        raise ParameterError(f"{where}: {path} must be {{low = .., high = ..}}, {{choices = [..]}} or a list")
    if "choices" in dist:
        if set(dist) != {"choices"} or not isinstance(dist["choices"], list) or not dist["choices"]:
            raise ParameterError(f"{where}: {path}: choices must be a non-empty list, alone")
        return {"choices": [p.check(v, where) for v in dist["choices"]]}
    if not {"low", "high"} <= set(dist):
        raise ParameterError(f"{where}: {path} needs both low and high")
    lo, hi = p.check(dist["low"], where), p.check(dist["high"], where)
    if p.choices or p.kind not in (int, float):
        raise ParameterError(f"{where}: {path} takes choices, not a range")
    if not lo < hi:
        raise ParameterError(f"{where}: {path}: low must be below high, got {lo} and {hi}")
    log = dist.get("log", False)
    if not isinstance(log, bool) or (log and lo <= 0):
        raise ParameterError(f"{where}: {path}: log must be true or false, and needs low > 0")
    return {"low": lo, "high": hi, "log": log}


def _check_consistent(spec: SweepSpec, source: str) -> None:
    """Settings that contradict one another, caught before any point runs."""
    swept = set(spec.axes) | set(spec.base)
    rig = spec.rig
    standin_paths = sorted(p for p in swept if p.startswith("effects.") or p in _STANDIN_ONLY)
    if rig == "nominal" and standin_paths:
        raise ParameterError(f"sweep spec {source}: {standin_paths[0]!r} needs rig = 'standin', [base] has 'nominal'")
    if spec.task == "diagnose" and rig == "nominal":
        raise ParameterError(f"sweep spec {source}: task 'diagnose' records a stand-in: rig must be 'standin'")
    if "rig" in spec.axes:
        raise ParameterError(f"sweep spec {source}: rig is fixed in [base], not swept")
    controllers = spec.axes.get("controller") or [spec.base.get("controller", "nfl")]
    for p in swept:
        if p.startswith("gains."):
            c = p.split(".")[1]
            if c not in controllers:
                raise ParameterError(f"sweep spec {source}: {p!r} sets a {c} gain, but the controller is {controllers}")
        if p.startswith("weights.") and "nfl" not in controllers:
            raise ParameterError(f"sweep spec {source}: {p!r}: only the NFL uses the network")

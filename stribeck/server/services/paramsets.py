"""Named parameter sets: JSON files in one folder, plus the built-in ``paper-sim`` and
``paper-exp``. A set is a ParamsPatch document (complete when saved from the live settings,
partial for the built-ins), so loading one is an ordinary validated params command."""

from __future__ import annotations

import json
import os
import re
import tempfile
from dataclasses import asdict
from pathlib import Path

from stribeck.core.errors import DataError
from stribeck.core.network.model import PAPER_WEIGHTS
from stribeck.core.params import GAIN_SETS
from stribeck.server.commands import ParamsPatch

NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def _builtin(gain_set: str) -> dict:
    g = GAIN_SETS[gain_set]
    return {
        "gains": {name: asdict(g[name]) for name in ("pid", "nfl", "nfl_adaptive", "lugre")},
        "network": {"W1": PAPER_WEIGHTS.W1.tolist(), "W2": PAPER_WEIGHTS.W2.tolist()},
    }


BUILTIN = {"paper-sim": _builtin("sim"), "paper-exp": _builtin("exp")}


class ParamSets:
    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)

    def _path(self, name: str) -> Path:
        if not NAME.match(name):
            raise DataError(f"parameter set name {name!r} must be 1-64 letters, digits, - or _")
        return self.folder / f"{name}.json"

    def list(self) -> list[dict]:
        out = [{"name": n, "builtin": True} for n in BUILTIN]
        if self.folder.is_dir():
            out += [
                {"name": p.stem, "builtin": False} for p in sorted(self.folder.glob("*.json")) if NAME.match(p.stem)
            ]
        return out

    def get(self, name: str) -> dict:
        if name in BUILTIN:
            return BUILTIN[name]
        path = self._path(name)
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError:
            raise KeyError(name) from None
        except (OSError, ValueError) as exc:
            raise DataError(f"parameter set {name} is unreadable: {exc}") from None
        ParamsPatch.model_validate(doc)  # a hand-edited file gets the same checks as a request
        return doc

    def save(self, name: str, doc: dict) -> None:
        if name in BUILTIN:
            raise DataError(f"{name} is built in and cannot be overwritten")
        ParamsPatch.model_validate(doc)
        path = self._path(name)
        self.folder.mkdir(parents=True, exist_ok=True)
        # a name of its own (two saves at once, from the panel and the API, must not share one),
        # then replaced: atomic, a set is never half written
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}-", suffix=".json.tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w") as f:
                f.write(json.dumps(doc, indent=1))
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    def delete(self, name: str) -> None:
        if name in BUILTIN:
            raise DataError(f"{name} is built in and cannot be deleted")
        try:
            self._path(name).unlink()
        except FileNotFoundError:
            raise KeyError(name) from None


def flatten(doc: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in doc.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def diff(current: dict, other: dict) -> list[dict]:
    """Fields of ``other`` whose value differs from ``current``: [{field, current, other}]."""
    a, b = flatten(current), flatten(other)
    return [{"field": k, "current": a.get(k), "other": v} for k, v in sorted(b.items()) if a.get(k) != v]

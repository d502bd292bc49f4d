"""The live settings as Foxglove parameters, each named by its path in ``GET /api/params``
(``/gains/nfl/kv``, ``/network/W1``), and a parameter's new value as the PATCH that sets it.
Matrices travel as flat float64 arrays, row by row; the rig's choice stays with the API and the
panel (a document, not a value)."""

from __future__ import annotations

from typing import Any

EXPOSED = ("controller", "gains", "network", "reference", "speed", "u_ref_A", "limits", "adaptation")
"""the top-level settings that are parameters"""

Value = bool | float | str | list[float]


def flatten(doc: dict) -> dict[str, Value]:
    """Every exposed leaf of the settings ``doc`` by its path; None leaves are left out."""
    out: dict[str, Value] = {}
    for key in EXPOSED:
        if key in doc:
            _leaves(f"/{key}", doc[key], out)
    return out


def _leaves(path: str, v: Any, out: dict[str, Value]) -> None:
    if isinstance(v, dict):
        for k, sub in v.items():
            _leaves(f"{path}/{k}", sub, out)
    elif isinstance(v, list):
        out[path] = [float(x) for x in _flat(v)]
    elif isinstance(v, bool | str):
        out[path] = v
    elif v is not None:
        out[path] = float(v)


def _flat(v: list) -> list:
    return [x for row in v for x in row] if v and isinstance(v[0], list) else list(v)


def patch_for(path: str, value: Any, doc: dict) -> dict:
    """The ``ParamsPatch`` document that sets the parameter ``path`` to ``value``, given the
    settings ``doc`` as they are (a matrix takes its shape from there, a reference is whole).
    KeyError: no such parameter."""
    keys = path.strip("/").split("/")
    if keys[0] not in EXPOSED or path not in flatten(doc):
        raise KeyError(f"no parameter {path}")
    current: Any = doc
    for k in keys:
        current = current[k]
    if isinstance(current, list) and current and isinstance(current[0], list) and isinstance(value, list):
        width = len(current[0])
        value = [value[i : i + width] for i in range(0, len(value), width)]
        if keys[-1] == "mask":
            value = [[_whole(x) for x in row] for row in value]
    if keys[0] == "reference":  # one member of the union: the rest of it as it is, or a new kind's defaults
        return {"reference": {"kind": value} if keys[1] == "kind" else {**doc["reference"], keys[1]: value}}
    patch: Any = value
    for k in reversed(keys):
        patch = {k: patch}
    return patch


def _whole(x: Any) -> Any:
    return int(x) if isinstance(x, float) and x.is_integer() else x

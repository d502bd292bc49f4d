"""Scenarios: named sets of effects with their parameters, one TOML file each in
``stribeck/core/standin/scenarios/`` (``[effects.NAME]`` tables of parameters)."""

from __future__ import annotations

import tomllib
from pathlib import Path

from stribeck.core.errors import ParameterError
from stribeck.core.standin.effects import Effect, make_effect
from stribeck.core.standin.model import Standin, UnitSpread

SCENARIO_DIR = Path(__file__).with_name("scenarios")


def scenario_names() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load_scenario(name: str) -> tuple[Effect, ...]:
    """The effects of scenario ``name`` (a shipped name or a path to a TOML file)."""
    path = Path(name) if name.endswith(".toml") else SCENARIO_DIR / f"{name}.toml"
    if not path.is_file():
        raise ParameterError(f"unknown scenario {name!r}; shipped: {', '.join(scenario_names())}")
    try:
        doc = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParameterError(f"scenario {path.name}: not valid TOML: {exc}") from None
    effects = doc.get("effects", {})
    if not isinstance(effects, dict) or not all(isinstance(v, dict) for v in effects.values()):
        raise ParameterError(f"scenario {path.name}: expected [effects.NAME] tables")
    return tuple(make_effect(k, **v) for k, v in effects.items())


def build_standin(
    scenario: str | None = None,
    effects: tuple[Effect, ...] = (),
    seed: int | None = None,
    spread: bool = True,
    noise: bool = True,
) -> Standin:
    """A stand-in unit: the scenario's effects, then ``effects`` (which replace the scenario's
    effect of the same name), the unit spread drawn from ``seed``."""
    chosen = {e.name: e for e in (load_scenario(scenario) if scenario else ())}
    chosen.update({e.name: e for e in effects})
    return Standin.unit(
        tuple(chosen.values()),
        seed=seed,
        spread=UnitSpread() if spread else None,
        noise=noise,
        name=scenario or "standin",
    )

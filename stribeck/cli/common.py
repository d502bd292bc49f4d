"""What several commands share: the output (``--json`` or text), the weights and the rig chosen
by their options."""

from __future__ import annotations

import json
from pathlib import Path

from stribeck.core.errors import StribeckError


def emit(args, doc: dict, text: str) -> None:
    print(json.dumps(doc) if args.json else text)


def weights(spec: str):
    """``paper`` | ``trained`` (identify and train now) | a JSON file with W1 and W2."""
    from stribeck.core.network.model import PAPER_WEIGHTS, load_weights

    if spec == "paper":
        return PAPER_WEIGHTS
    if spec == "trained":
        from stribeck.core.experiments.identify import identify
        from stribeck.core.experiments.train import train

        return train(identify(), baselines=False).lm.weights
    return load_weights(spec)


def standin(args):
    """The rig chosen by --rig/--scenario/--effect/--seed (None for the nominal rig)."""
    from stribeck.core.standin import parse_effect
    from stribeck.core.standin.scenarios import build_standin

    if args.rig == "nominal":
        if args.scenario or args.effect:
            raise StribeckError("--scenario and --effect need --rig standin")
        return None
    effects = tuple(parse_effect(e) for e in args.effect or ())
    return build_standin(args.scenario, effects, seed=args.seed, spread=not getattr(args, "no_spread", False))


def load_identification(path: str):
    """The training pairs of an ``identify --out`` file (its stiction points appended)."""
    import numpy as np

    from stribeck.core.errors import DataError
    from stribeck.core.network.lm import TrainingData

    try:
        doc = json.loads(Path(path).read_text())
        w = np.concatenate([np.asarray(doc["omega_rps"], float), np.asarray(doc.get("stiction_omega_rps", []), float)])
        i = np.concatenate([np.asarray(doc["current_A"], float), np.asarray(doc.get("stiction_current_A", []), float)])
    except OSError as exc:
        raise DataError(f"cannot read identification file {path}: {exc.strerror}") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise DataError(f"identification file {path} is malformed (need omega_rps and current_A): {exc}") from None
    return TrainingData(w, i)

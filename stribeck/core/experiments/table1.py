"""The paper's Table 1 on the nominal rig: identify -> train -> track, both gain sets."""

from __future__ import annotations

from dataclasses import dataclass

from stribeck.core.experiments.identify import IdentificationResult, identify
from stribeck.core.experiments.track import TrackResult, track
from stribeck.core.experiments.train import Training, train
from stribeck.core.network.model import PAPER_WEIGHTS

PAPER_TABLE1 = {
    "sim": {"pid_rms_rps": 3.17, "nfl_rms_rps": 0.87, "improvement": 0.726},
    "exp": {"pid_rms_rps": 4.06, "nfl_rms_rps": 1.08, "improvement": 0.734},
}
"""the paper's figures (simulation and laboratory experiment)"""

REFERENCE_SIM = {
    "sim": {"pid_rms_rps": 4.87, "nfl_paper_weights_rms_rps": 0.76, "improvement": 0.84},
    "exp": {"pid_rms_rps": 6.24, "nfl_paper_weights_rms_rps": 1.94, "improvement": 0.69},
}
"""the datasheet's reference simulation of the nominal rig (shared/RIG.md)"""


@dataclass(frozen=True)
class Table1:
    identification: IdentificationResult
    training: Training
    runs: dict[str, dict[str, TrackResult]]
    """gain set -> "pid" | "nfl" (trained) | "nfl_paper" -> result"""

    def to_json(self) -> dict:
        out = {}
        for gs, r in self.runs.items():
            pid, nfl, nflp = r["pid"].mean_rms_rps, r["nfl"].mean_rms_rps, r["nfl_paper"].mean_rms_rps
            out[gs] = {
                "pid_rms_rps": pid,
                "nfl_rms_rps": nfl,
                "nfl_paper_weights_rms_rps": nflp,
                "improvement": 1.0 - nfl / pid,
                "improvement_paper_weights": 1.0 - nflp / pid,
            }
        tr = self.training.to_json()
        tr.pop("sse_per_epoch")
        out["training"] = tr
        out["identification"] = {
            "pairs": self.identification.pairs,
            "max_abs_x_m": self.identification.max_abs_x_m,
            "stiction_current_A": self.identification.stiction_current_A.tolist(),
        }
        out["paper"] = PAPER_TABLE1
        out["reference_sim"] = REFERENCE_SIM
        return out


def table1(*, baselines: bool = True, progress: bool = False) -> Table1:
    ident = identify()
    training = train(ident, baselines=baselines, progress=progress)
    runs = {
        gs: {
            "pid": track("pid", gain_set=gs),
            "nfl": track("nfl", gain_set=gs, weights=training.lm.weights),
            "nfl_paper": track("nfl", gain_set=gs, weights=PAPER_WEIGHTS),
        }
        for gs in ("sim", "exp")
    }
    return Table1(ident, training, runs)


def format_table1(doc: dict) -> str:
    """Plain-text Table 1: the paper beside ours."""
    lines = [
        "Table 1 - RMS velocity error per cycle over 20 cycles of 12 sin(2.5t) [rps]",
        f"{'':28}{'paper sim':>11}{'paper exp':>11}{'ref. sim':>10}{'ref. exp':>10}{'ours sim':>10}{'ours exp':>10}",
    ]

    def row(label, paper_key, ref_key, our_key, fmt):
        p = [PAPER_TABLE1[g].get(paper_key) if paper_key else None for g in ("sim", "exp")]
        r = [REFERENCE_SIM[g].get(ref_key) if ref_key else None for g in ("sim", "exp")]
        o = [doc[g][our_key] for g in ("sim", "exp")]

        def f(v, w):
            return f"{'-':>{w}}" if v is None else f"{fmt(v):>{w}}"

        return f"{label:28}{f(p[0], 11)}{f(p[1], 11)}{f(r[0], 10)}{f(r[1], 10)}{f(o[0], 10)}{f(o[1], 10)}"

    num, pct = (lambda v: f"{v:.2f}"), (lambda v: f"{100 * v:.1f} %")
    lines += [
        row("PID", "pid_rms_rps", "pid_rms_rps", "pid_rms_rps", num),
        row("NFL, trained network", "nfl_rms_rps", None, "nfl_rms_rps", num),
        row("NFL, paper weights (3.8)", None, "nfl_paper_weights_rms_rps", "nfl_paper_weights_rms_rps", num),
        row("improvement, trained", "improvement", None, "improvement", pct),
        row("improvement, paper weights", None, "improvement", "improvement_paper_weights", pct),
    ]
    t = doc["training"]
    lines.append("")
    lines.append(
        f"training: LM {t['epochs']} epochs to within 1 % of the final SSE {t['final_sse']:.3e} A^2 "
        f"({t['epochs_run']} run, {t['stop_reason']}); paper: 236 epochs"
    )
    for name, b in t["baselines"].items():
        reached = (
            f"{b['epochs']} epochs"
            if b["reached_target"]
            else f"not reached in {b['epochs_run']} epochs (SSE {b['final_sse']:.3e})"
        )
        lines.append(f"  {name}: {reached}, {b['wall_s']:.2f} s; LM took {t['wall_s']:.3f} s")
    W1, W2 = t["W1"], t["W2"]
    lines.append(
        f"  W1 = [[{W1[0][0]:.4g}, 0], [{W1[1][0]:.4g}, 0], [0, {W1[2][1]:.5g}]]   "
        f"W2 = [{W2[0]:.4g}, {W2[1]:.4g}, {W2[2]:.4g}]"
    )
    i = doc["identification"]
    lines.append(
        f"identification: {i['pairs']} pairs, max |x| {i['max_abs_x_m']:.3f} m, "
        f"breakaway {i['stiction_current_A'][0]:.4f} / {i['stiction_current_A'][1]:.4f} A"
    )
    return "\n".join(lines)

"""Figures as PNG files (matplotlib, headless): the paper's Fig. 5 and Fig. 10."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stribeck.core.experiments.identify import IdentificationResult
from stribeck.core.experiments.track import TrackResult
from stribeck.core.network.model import forward
from stribeck.core.params import NOMINAL_FRICTION, NetworkWeights


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def friction_curve(path: Path, ident: IdentificationResult, trained: NetworkWeights, paper: NetworkWeights) -> Path:
    """Fig. 5: identification points with the trained network's curve over them."""
    plt = _plt()
    w = np.concatenate([-np.geomspace(15, 1e-4, 400), np.geomspace(1e-4, 15, 400)])
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax.plot(ident.omega_rps, ident.current_A, "x", color="k", label="identification pairs")
    ax.plot(ident.stiction_omega_rps, ident.stiction_current_A, "s", mfc="none", color="k", label="stiction points")
    ax.plot(w, forward(trained, w, w), "-", color="C0", label="trained network")
    ax.plot(w, forward(paper, w, w), "--", color="C1", label="paper weights (3.8)")
    ax.plot(w, NOMINAL_FRICTION.force_A(w), ":", color="C2", label="nominal Tustin model")
    ax.set_title("friction curve (Fig. 5)")
    ax.legend(fontsize=8)
    # the Stribeck dip lives below 1 rps: a log axis of |omega|, both directions folded
    wp = np.geomspace(1e-4, 15, 400)
    for sign, mk in ((1, "x"), (-1, "+")):
        sel = np.sign(ident.omega_rps) == sign
        ax2.plot(
            np.abs(ident.omega_rps[sel]),
            np.abs(ident.current_A[sel]),
            mk,
            color="k",
            label="pairs, " + ("+" if sign > 0 else "-") + " direction",
        )
    ax2.plot(np.abs(ident.stiction_omega_rps), np.abs(ident.stiction_current_A), "s", mfc="none", color="k")
    ax2.plot(wp, forward(trained, wp, wp), "-", color="C0")
    ax2.plot(wp, forward(paper, wp, wp), "--", color="C1")
    ax2.plot(wp, NOMINAL_FRICTION.force_A(wp), ":", color="C2")
    ax2.set_xscale("log")
    ax2.set_xlabel("|omega| [rps]")
    ax2.set_ylabel("|friction| [A]")
    ax2.set_title("low speeds: the Stribeck dip")
    ax2.legend(fontsize=8)
    for a in (ax, ax2):
        a.grid(alpha=0.3)
    ax.set_xlabel("omega [rps]")
    ax.set_ylabel("friction [A]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def tracking(path: Path, pid: TrackResult, nfl: TrackResult, title: str, t_max_s: float = 5.0) -> Path:
    """Fig. 10: PID against NFL velocity, with the reference dashed."""
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for ax, (name, r) in zip(axes, (("PID", pid), ("NFL", nfl)), strict=True):
        tr = r.trace.window(0.0, t_max_s)
        ax.plot(tr["t"], tr["omega_ref"], "--", color="k", lw=1, label="omega_ref")
        ax.plot(tr["t"], tr["omega"], color="C0" if name == "PID" else "C3", lw=1.2, label="omega")
        ax.set_ylabel("velocity [rps]")
        ax.set_title(f"{name}: mean cycle RMS {r.mean_rms_rps:.2f} rps")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

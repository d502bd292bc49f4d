"""A recording as the diagnosis reads it: loaded (interchange CSV, MCAP, MF4 or MAT), checked,
brought to 1 kHz by interval means, with the derived signals every step uses.

Everything here is pure apart from :func:`load`, which reads a file.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from stribeck.core.errors import DataError
from stribeck.core.names import PROTOCOLS
from stribeck.core.params import NOMINAL_RIG
from stribeck.core.trace import Trace

REQUIRED = ("t", "u", "omega")
OPTIONAL = ("theta", "x", "i", "omega_ref")
WORK_RATE_HZ = 1000.0
"""the diagnosis works at 1 kHz: recordings at a multiple of it are averaged down"""
MIN_DURATION_S = 5.0
STANDSTILL_RPS = 0.25
"""|omega| below this is standstill [rps]. The rig's Karnopp integration (Euler steps of
0.1 ms, J' = 5e-5 A per rps/s) moves the velocity by up to h*F_S/J' = 0.22 rps in one step, so
near a stop the velocity chatters across zero and a 1 kHz sample below this holds both signs
of friction (the logger's velocity noise, 0.005 rps, is far below it). The sign of friction
is unknown there: those samples are left out of the current metric, and counted."""
STANDSTILL_GUARD = 1
"""... and so are this many samples either side of a standstill sample: their
central-difference acceleration straddles the stop"""
SLOW_RPS = 0.05
STEADY_S = 0.05
"""... except steady slow motion: a sample of SLOW_RPS <= |omega| < STANDSTILL_RPS moves when
the velocity stays at or beyond SLOW_RPS in its direction for STEADY_S [s] either side (the
slow holds of ``gap-probe-slow``; their friction has one sign). Passing through zero, tracking
at 30 rps/s is below STANDSTILL_RPS for 8 ms, so on the other protocols nothing changes."""
METRIC_LOWPASS_HZ = 150.0
"""the current residual is low-passed here (zero-phase) before its mean square is taken [Hz]:
three times the gap probe's top frequency; above it the logger's velocity noise, differentiated
into the acceleration (its power rises as f^2), is most of the residual"""
SEGMENT_S = 1.0
"""fit / held-out parts alternate in segments of this length [s]"""


def load(path: str | Path) -> Trace:
    """An interchange CSV, one of the project's MCAP recordings, or an MF4 or MAT file of the
    interchange signals, by suffix."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    if path.suffix.lower() in (".mf4", ".mat"):
        from stribeck.core.recording.interchange_read import read_mat, read_mf4

        return (read_mf4 if path.suffix.lower() == ".mf4" else read_mat)(path)
    if path.suffix.lower() == ".mcap":
        from stribeck.core.recording.mcap_read import csv_meta, read_recording

        rec = read_recording(path)
        return Trace(dict(rec.trace.signals), csv_meta(rec))
    from stribeck.core.recording.csv_io import read_csv

    try:
        return read_csv(path)
    except DataError as exc:
        head = path.read_text(errors="replace")[:2000]
        if "q_meas_m" in head and "force_N" in head:
            raise DataError(f"{exc}. This is the EMPS benchmark's layout: use --adapter emps") from None
        raise


def moving_mask(omega: np.ndarray, rate_hz: float, guard: int = STANDSTILL_GUARD) -> np.ndarray:
    """Samples of ``omega`` [rps] (at ``rate_hz`` [Hz]) away from standstill: |omega| >=
    STANDSTILL_RPS or in steady slow motion, and not within ``guard`` samples of standstill."""
    still = np.abs(omega) < STANDSTILL_RPS
    if still.any():
        w = 2 * max(1, round(STEADY_S * rate_hz)) + 1
        for sign in (1.0, -1.0):
            beyond = (sign * omega >= SLOW_RPS).astype(float)
            still &= np.convolve(beyond, np.ones(w), mode="same") < w - 0.5
    if guard:
        still = np.convolve(still.astype(float), np.ones(2 * guard + 1), mode="same") > 0
    return ~still


@dataclass
class Recording:
    """A checked recording at :data:`WORK_RATE_HZ` with its derived signals."""

    t: np.ndarray
    u: np.ndarray
    omega: np.ndarray
    theta: np.ndarray | None
    x: np.ndarray | None
    i: np.ndarray | None
    omega_ref: np.ndarray | None
    meta: dict
    rate_hz: float
    source_rate_hz: float
    known: np.ndarray | None = None
    """u-channel regressors of an effect already found (N x q), fitted along with any other"""
    domega: np.ndarray = field(init=False)
    """d omega/dt by central differences [rps/s]"""
    moving: np.ndarray = field(init=False)
    """not at standstill (:func:`moving_mask`): where the metric is taken"""
    fit: np.ndarray = field(init=False)
    """the fitting part (alternate segments); ~fit is held out"""

    def __post_init__(self) -> None:
        self.domega = np.gradient(self.omega, self.t)
        self.moving = moving_mask(self.omega, self.rate_hz)
        seg = np.floor((self.t - self.t[0]) / SEGMENT_S).astype(int)
        self.fit = seg % 2 == 0

    @property
    def n(self) -> int:
        return len(self.t)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def protocol(self) -> str | None:
        p = self.meta.get("protocol") or None
        return p if p in PROTOCOLS else None

    def has(self, name: str) -> bool:
        return getattr(self, name) is not None

    @property
    def position_m(self) -> np.ndarray | None:
        """The carriage position [m]: x, or theta times the travel per rev when x is missing."""
        if self.x is not None:
            return self.x
        return None if self.theta is None else self.theta * TRAVEL_M_PER_REV


def replace_u(rec: Recording, u: np.ndarray, known: np.ndarray | None = None) -> Recording:
    """The same recording with another u (and the regressors of an effect already found)."""
    return replace(rec, u=u, known=known)


def prepare(tr: Trace) -> Recording:
    """Check a recording and bring it to 1 kHz; every problem is one clear DataError."""
    missing = [c for c in REQUIRED if c not in tr.signals]
    if missing:
        raise DataError(f"the recording lacks column(s) {', '.join(missing)} (needs t, u, omega)")
    cols = {c: np.asarray(tr[c], dtype=float) for c in (*REQUIRED, *OPTIONAL) if c in tr.signals}
    n = len(cols["t"])
    if n < 10:
        raise DataError(f"the recording has {n} samples: too short to say anything")
    for c, v in cols.items():
        bad = ~np.isfinite(v)
        if bad.any():
            raise DataError(
                f"column {c} has {int(bad.sum())} non-finite value(s), the first at row {int(np.argmax(bad))}"
            )
    dt = np.diff(cols["t"])
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        what = "repeated" if dt[k] == 0 else "going backwards"
        raise DataError(f"time is {what} at row {k + 1} (t = {cols['t'][k + 1]!r} s): t must increase")
    step = float(np.median(dt))
    rate = 1.0 / step
    if rate < 0.99 * WORK_RATE_HZ:
        raise DataError(f"sample rate {rate:.0f} Hz: the diagnosis needs 1 kHz or more")
    if np.max(dt) > 5 * step:
        k = int(np.argmax(dt))
        raise DataError(f"a gap in time of {dt[k]:.4g} s at row {k + 1}: the recording is not continuous")
    duration = cols["t"][-1] - cols["t"][0] + step  # n samples cover n sample intervals
    if duration < MIN_DURATION_S - 0.5 * step:  # short by more than a sample
        raise DataError(
            f"the recording covers {duration:.4g} s ({n} samples at {rate:.0f} Hz): "
            f"the diagnosis needs at least {MIN_DURATION_S:g} s"
        )
    m = round(rate / WORK_RATE_HZ)
    if m > 1:  # interval means down to 1 kHz
        n_out = n // m
        cols = {c: v[: n_out * m].reshape(n_out, m).mean(axis=1) for c, v in cols.items()}
    work = rate / m
    return Recording(
        t=cols["t"],
        u=cols["u"],
        omega=cols["omega"],
        theta=cols.get("theta"),
        x=cols.get("x"),
        i=cols.get("i"),
        omega_ref=cols.get("omega_ref"),
        meta=dict(tr.meta),
        rate_hz=work,
        source_rate_hz=rate,
    )


def metric_residual(rec: Recording, r: np.ndarray) -> np.ndarray:
    """The current residual ``r`` [A] as the metric sees it: zero at standstill, low-passed at
    METRIC_LOWPASS_HZ (4th-order Butterworth, forwards and backwards)."""
    from scipy import signal

    v = np.where(rec.moving, r, 0.0)
    if len(v) < 30 or rec.rate_hz <= 2.0 * METRIC_LOWPASS_HZ:
        return v
    sos = signal.butter(4, METRIC_LOWPASS_HZ, fs=rec.rate_hz, output="sos")
    return signal.sosfiltfilt(sos, v)


def ms(r: np.ndarray) -> float:
    """Mean square [unit^2]; 0 for an empty selection."""
    return float(np.mean(r * r)) if r.size else 0.0


TRAVEL_M_PER_REV = NOMINAL_RIG.travel_m_per_rev

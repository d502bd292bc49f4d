"""``stribeck record``: run a protocol headless and write what a real rig's logger records.

The loop runs at 10 kHz; the logger keeps the mean of each sample interval (its anti-alias
filter), then adds its channel noise. Columns: t, u, omega, theta, x, i, omega_ref.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from tqdm import tqdm

from core.errors import ParameterError
from core.experiments.protocols import GAP_PROBE, PROTOCOLS, protocol_steps, run_protocol
from core.params import NOMINAL_RIG
from core.recording.csv_io import COLUMNS, write_csv
from core.trace import Trace

LOOP_RATE_HZ = 1.0 / NOMINAL_RIG.dt_s


class IntervalMeans:
    """Streaming interval means: sample k (at the loop rate) falls into output sample
    floor(k * rate / loop_rate); feed blocks in order, read :meth:`result` at the end."""

    def __init__(self, rate_hz: float, names: tuple[str, ...]) -> None:
        if not (0 < rate_hz <= LOOP_RATE_HZ) or not np.isfinite(rate_hz):
            raise ParameterError(f"--rate must be in (0, {LOOP_RATE_HZ:.0f}] Hz, got {rate_hz}")
        self.ratio = rate_hz / LOOP_RATE_HZ
        self.names = names
        self.k = 0
        self.sums: dict[str, list[np.ndarray]] = {n: [] for n in names}
        self.counts: list[np.ndarray] = []

    def add(self, tr: Trace) -> None:
        n = len(tr)
        b = np.floor((self.k + np.arange(n)) * self.ratio + 1e-9).astype(np.int64)
        cnt = np.bincount(b - b[0])
        self.counts.append(_pad_at(cnt, int(b[0])))
        for name in self.names:
            self.sums[name].append(_pad_at(np.bincount(b - b[0], weights=tr[name]), int(b[0])))
        self.k += n

    def result(self) -> dict[str, np.ndarray]:
        cnt = _merge(self.counts)
        keep = cnt > 0
        return {n: _merge(self.sums[n])[keep] / cnt[keep] for n in self.names}


def _pad_at(a: np.ndarray, start: int) -> tuple[int, np.ndarray]:
    return start, a


def _merge(parts: list[tuple[int, np.ndarray]]) -> np.ndarray:
    end = max(s + len(a) for s, a in parts)
    out = np.zeros(end)
    for s, a in parts:
        out[s : s + len(a)] += a
    return out


def record(
    protocol: str,
    standin=None,
    seed: int | None = None,
    rate_hz: float = 1000.0,
    label: bool = False,
    progress: bool = False,
) -> Trace:
    """Run ``protocol`` on ``standin`` (None = the nominal rig) and return the logger's view:
    interval means at ``rate_hz`` plus the logger noise drawn from ``seed``. Metadata:
    ``source`` and ``protocol``; with ``label`` the effects, their parameters and the unit."""
    if protocol not in PROTOCOLS:
        raise ParameterError(f"unknown protocol {protocol!r}; choose one of {', '.join(PROTOCOLS)}")
    means = IntervalMeans(rate_hz, ("t", *COLUMNS[1:]))
    n_total = protocol_steps(protocol)
    blocks: Iterable[Trace] = run_protocol(protocol, standin)
    with tqdm(total=n_total, unit="step", unit_scale=True, disable=not progress, desc=protocol) as bar:
        for tr in blocks:
            means.add(tr)
            bar.update(len(tr))
    cols = means.result()
    rng = np.random.default_rng(None if seed is None else [seed, 1])
    if standin is not None:
        noise = standin.noise
        n = len(cols["t"])
        cols["omega"] = cols["omega"] + rng.normal(0.0, noise.omega_rps, n) if noise.omega_rps else cols["omega"]
        sx = noise.x_m
        vs = standin.effect("velocity_sensing")
        if vs is not None:
            sx = float(np.hypot(sx, vs.pot_noise_m))
        cols["x"] = cols["x"] + rng.normal(0.0, sx, n) if sx else cols["x"]
        cols["i"] = cols["i"] + rng.normal(0.0, noise.i_A, n) if noise.i_A else cols["i"]
    meta: dict = {"source": "stand-in" if standin is not None else "sim", "protocol": protocol}
    if label:
        meta["effects"] = standin.describe()["effects"] if standin is not None else {}
        if standin is not None:
            meta["unit"] = standin.describe()["unit"]
            meta["scenario"] = standin.name
        if seed is not None:
            meta["seed"] = seed
    if protocol == "gap-probe":
        meta_phases = {name: [round(a, 6), round(b, 6)] for name, a, b in GAP_PROBE.phases()}
        if label:
            meta["phases"] = meta_phases
    return Trace(cols, meta)


def write_recording(trace: Trace, path: str | Path) -> Path:
    """Write a recording as the interchange CSV or as MCAP (by suffix), atomically: to a
    temporary name first, renamed once complete, so no reader sees a half-written file."""
    from core.recording.mcap_io import TraceWriter

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".mcap"):
        raise ParameterError(f"--out must end in .csv or .mcap, got {path.name!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    try:
        if suffix == ".csv":
            write_csv(trace, tmp, trace.meta)
        else:
            rate = 1.0 / float(np.median(np.diff(trace["t"]))) if len(trace) > 1 else 1000.0
            w = TraceWriter(tmp, list(COLUMNS[1:]), trace.meta, sample_rate_hz=rate)
            w.write_samples(np.round(trace["t"] * 1e9).astype(np.int64), trace.signals)
            w.finish()
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path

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

from stribeck.core.errors import ParameterError
from stribeck.core.experiments.protocols import PROTOCOLS, protocol_phases, protocol_steps, run_protocol
from stribeck.core.params import NOMINAL_RIG
from stribeck.core.recording.csv_io import COLUMNS, write_csv
from stribeck.core.trace import Trace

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
        self.sums: dict[str, list[tuple[int, np.ndarray]]] = {n: [] for n in names}
        self.counts: list[tuple[int, np.ndarray]] = []

    def add(self, tr: Trace) -> None:
        n = len(tr)
        b = np.floor((self.k + np.arange(n)) * self.ratio + 1e-9).astype(np.int64)
        start = int(b[0])
        self.counts.append((start, np.bincount(b - start)))
        for name in self.names:
            self.sums[name].append((start, np.bincount(b - start, weights=tr[name])))
        self.k += n

    def result(self) -> dict[str, np.ndarray]:
        cnt = _merge(self.counts)
        keep = cnt > 0
        return {n: _merge(self.sums[n])[keep] / cnt[keep] for n in self.names}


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
    if standin is not None:
        vs = standin.effect("velocity_sensing")
        cols = add_logger_noise(cols, standin.noise, seed, 0.0 if vs is None else vs.pot_noise_m)
    meta: dict = {"source": "stand-in" if standin is not None else "sim", "protocol": protocol}
    if label:
        meta["effects"] = standin.describe()["effects"] if standin is not None else {}
        if standin is not None:
            meta["unit"] = standin.describe()["unit"]
            meta["scenario"] = standin.name
        if seed is not None:
            meta["seed"] = seed
    if label and protocol_phases(protocol):
        meta["phases"] = {name: [round(a, 6), round(b, 6)] for name, a, b in protocol_phases(protocol)}
    return Trace(cols, meta)


def add_logger_noise(cols: dict, noise, seed: int | None, pot_noise_m: float = 0.0) -> dict:
    """The logger's channel noise (``noise``: a LoggerNoise) on omega, x and i, drawn from
    ``seed``; ``pot_noise_m`` [m] is the potentiometer's own, added to x's."""
    rng = np.random.default_rng(None if seed is None else [seed, 1])
    out = dict(cols)
    n = len(out["t"])
    sx = float(np.hypot(noise.x_m, pot_noise_m))
    for name, sigma in (("omega", noise.omega_rps), ("x", sx), ("i", noise.i_A)):
        if sigma:
            out[name] = out[name] + rng.normal(0.0, sigma, n)
    return out


def write_recording(trace: Trace, path: str | Path) -> Path:
    """Write a recording as the interchange CSV or as MCAP (by suffix), atomically: to a
    temporary name first, renamed once complete, so no reader sees a half-written file."""
    from stribeck.core.recording.mcap_write import TraceWriter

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

"""Velocity references: omega_d(t) [rps], its derivative [rps/s] and theta_d = integral of
omega_d from t = 0 [rev], all analytic.

Each reference is a frozen dataclass with ``kernel_params()`` -> (kind, float64[4]) read by the
compiled loop (:func:`reference_at`), so the loop evaluates it per step without a numpy
pass; ``sample(t)`` evaluates the same compiled formula over an array of times [s].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from stribeck.core.errors import ParameterError
from stribeck.core.params import TRACK_AMPLITUDE_RPS, TRACK_FREQUENCY_RAD_S

R_SINE, R_CONSTANT, R_STEP, R_TABLE = 1, 2, 3, 4
NO_TABLE = np.zeros((3, 1))
"""the table argument of the compiled loop when the reference is analytic"""


@njit(cache=True)
def reference_at(kind, rp, t):
    """(omega_d [rps], d omega_d/dt [rps/s], theta_d [rev]) at time ``t`` [s]."""
    if kind == 1:
        a, f = rp[0], rp[1]
        s, c = math.sin(f * t), math.cos(f * t)
        return a * s, a * f * c, (a / f) * (1.0 - c)
    if kind == 2:
        return rp[0], 0.0, rp[0] * t
    if t >= rp[1]:
        return rp[0], 0.0, rp[0] * (t - rp[1])
    return 0.0, 0.0, 0.0


SINE_RESYNC_STEPS = 1000


@njit(cache=True)
def sine_from_phasor(rp, s, c):
    """The sine reference from its phasor (s, c) = (sin, cos) of f*t:
    (omega_d [rps], d omega_d/dt [rps/s], theta_d [rev])."""
    a, f = rp[0], rp[1]
    return a * s, a * f * c, (a / f) * (1.0 - c)


@njit(cache=True)
def sine_phasor_exact(rp, k, dt):
    """(sin, cos) of f*t at step ``k`` (t = k*dt [s]), from sin and cos themselves."""
    ph = rp[1] * (k * dt)
    return math.sin(ph), math.cos(ph)


@njit(cache=True)
def table_at(tab, j, dt):
    """Row ``j`` of a tabulated reference (3 x N: omega_d [rps], d omega_d/dt [rps/s], theta_d
    [rev] at steps 0..N-1); before it, rest at 0; after it, the last velocity held."""
    n = tab.shape[1]
    if j < 0:
        return 0.0, 0.0, 0.0
    if j < n:
        return tab[0, j], tab[1, j], tab[2, j]
    return tab[0, n - 1], 0.0, tab[2, n - 1] + tab[0, n - 1] * (j - n + 1) * dt


@njit(cache=True)
def reference_step(rkind, rp, rtab, j, dt, ph_s, ph_c, started, sync, rot_c, rot_s):
    """The reference at step ``j`` of its own clock, as the compiled loops evaluate it.

    Returns (omega_d [rps], d omega_d/dt [rps/s], theta_d [rev], and the advanced sine phasor
    state ph_s, ph_c, started, sync). The sine is evaluated by rotating its phasor one step at
    a time (four multiplies instead of a sin and a cos, which were 40 % of the loop's cost),
    set exactly at the first step and at every multiple of SINE_RESYNC_STEPS so rounding stays
    below 1e-13 and the trajectory does not depend on how a run is cut into blocks.
    """
    if rkind == 1:
        if sync == 0 or started == 0.0:
            ph_s, ph_c = sine_phasor_exact(rp, j, dt)
            started = 1.0
        w, dw, th = sine_from_phasor(rp, ph_s, ph_c)
        ph_s, ph_c = ph_s * rot_c + ph_c * rot_s, ph_c * rot_c - ph_s * rot_s
        sync += 1
        if sync == SINE_RESYNC_STEPS:
            sync = 0
        return w, dw, th, ph_s, ph_c, started, sync
    if rkind == 4:
        if rp[0] > 0.0 and j >= 0:  # a repeating table: one period
            j = j % rtab.shape[1]
        w, dw, th = table_at(rtab, j, dt)
        return w, dw, th, ph_s, ph_c, started, sync
    w, dw, th = reference_at(rkind, rp, j * dt)
    return w, dw, th, ph_s, ph_c, started, sync


@njit(cache=True)
def _sample(kind, rp, t):
    n = t.shape[0]
    w, dw, th = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        w[k], dw[k], th[k] = reference_at(kind, rp, t[k])
    return w, dw, th


def _finite(obj, *names) -> None:
    for n in names:
        v = getattr(obj, n)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise ParameterError(f"reference {n} must be a finite number, got {v!r}")
        if abs(v) > 1e4:
            raise ParameterError(f"reference {n}={v} out of range (|value| <= 1e4)")


class _Reference:
    def kernel_params(self) -> tuple[int, np.ndarray]:
        raise NotImplementedError

    def sample(self, t_s):
        """(omega_d [rps], d omega_d/dt [rps/s], theta_d [rev]) at the times ``t_s`` [s]."""
        kind, rp = self.kernel_params()
        return _sample(kind, rp, np.ascontiguousarray(t_s, dtype=float))


@dataclass(frozen=True)
class Sine(_Reference):
    """omega_d = amplitude * sin(frequency * t)."""

    amplitude_rps: float = TRACK_AMPLITUDE_RPS
    frequency_rad_s: float = TRACK_FREQUENCY_RAD_S

    def __post_init__(self) -> None:
        _finite(self, "amplitude_rps", "frequency_rad_s")
        if self.frequency_rad_s <= 0:
            raise ParameterError("sine frequency_rad_s must be > 0")

    @property
    def period_s(self) -> float:
        return 2.0 * math.pi / self.frequency_rad_s

    def kernel_params(self):
        return R_SINE, np.array([self.amplitude_rps, self.frequency_rad_s, 0.0, 0.0])


PAPER_REFERENCE = Sine()
"""the paper's 12 sin(2.5 t) [rps]"""


@dataclass(frozen=True)
class Constant(_Reference):
    value_rps: float = 0.0

    def __post_init__(self) -> None:
        _finite(self, "value_rps")

    def kernel_params(self):
        return R_CONSTANT, np.array([self.value_rps, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class Step(_Reference):
    """0 before ``at_s``, ``value_rps`` from then on (the derivative's impulse is left out)."""

    value_rps: float = 1.0
    at_s: float = 0.0

    def __post_init__(self) -> None:
        _finite(self, "value_rps", "at_s")

    def kernel_params(self):
        return R_STEP, np.array([self.value_rps, self.at_s, 0.0, 0.0])


@dataclass(frozen=True, eq=False)
class Table(_Reference):
    """A reference given sample by sample at the loop's step (the gap probe): ``table`` is
    3 x N, omega_d [rps], d omega_d/dt [rps/s], theta_d [rev] at steps 0..N-1; after its end
    the last velocity is held. Compared by identity (it is large)."""

    table: np.ndarray
    dt_s: float
    name: str = "table"
    period_s: float | None = None
    """[s]: the table repeats this period (the tracking cycle of the RMS criterion); None: not periodic"""
    repeats: bool = False
    """the table is one period and starts again after its last row (theta_d periodic too, as
    for a sine); False: after its end the last velocity is held"""

    def __post_init__(self) -> None:
        tab = np.ascontiguousarray(self.table, dtype=float)
        if tab.ndim != 2 or tab.shape[0] != 3 or tab.shape[1] < 1 or not np.isfinite(tab).all():
            raise ParameterError("a tabulated reference is a finite 3 x N array")
        object.__setattr__(self, "table", tab)
        if self.period_s is not None and not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ParameterError(f"a table's period_s must be > 0, got {self.period_s!r}")

    @property
    def duration_s(self) -> float:
        return self.table.shape[1] * self.dt_s

    def kernel_params(self):
        rp = np.zeros(4)
        rp[0] = 1.0 if self.repeats else 0.0
        return R_TABLE, rp

    def sample(self, t_s):
        j = np.round(np.asarray(t_s, dtype=float) / self.dt_s).astype(int)
        n = self.table.shape[1]
        j = np.where(j >= 0, j % n, 0) if self.repeats else np.clip(j, 0, n - 1)
        return self.table[0, j], self.table[1, j], self.table[2, j]


def sum_of_sines(terms: tuple[tuple[float, float], ...], duration_s: float, dt_s: float, name: str) -> Table:
    """omega_d = sum of a_i sin(f_i t) over ``terms`` ((a_i [rps], f_i [rad/s]), ...), tabulated at
    ``dt_s`` [s] for ``duration_s`` [s], its derivative and angle analytic. Periodic with the
    period of the lowest frequency when the others are whole multiples of it."""
    t = np.arange(max(1, math.ceil(duration_s / dt_s) + 1)) * dt_s
    tab = np.zeros((3, t.size))
    for a, f in terms:
        tab += np.array([a * np.sin(f * t), a * f * np.cos(f * t), (a / f) * (1.0 - np.cos(f * t))])
    f0 = min(f for _, f in terms)
    periodic = all(abs(f / f0 - round(f / f0)) < 1e-12 for _, f in terms)
    return Table(tab, dt_s, name, 2.0 * math.pi / f0 if periodic else None)


def kernel_table(reference) -> np.ndarray:
    """The table argument of the compiled loops for ``reference``."""
    return reference.table if isinstance(reference, Table) else NO_TABLE


def make_reference(kind: str, **kw):
    """Reference by its name in ``shared/RIG.md``: paper, sine, constant, step."""
    if kind == "paper":
        if kw:
            raise ParameterError("the paper reference takes no settings")
        return PAPER_REFERENCE
    cls = {"sine": Sine, "constant": Constant, "step": Step}.get(kind)
    if cls is None:
        raise ParameterError(f"unknown reference {kind!r}; choose paper, sine, constant or step")
    try:
        return cls(**kw)
    except TypeError as exc:
        raise ParameterError(f"reference {kind}: {exc}") from None

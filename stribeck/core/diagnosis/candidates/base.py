"""The candidates' common ground: what a fitted candidate is, the channel data it is scored
on, and the batched least squares every grid of candidates is solved with.

Every candidate reads the channel where its physics shows first (its ``channel``, one module
each: :mod:`.channel_u`, :mod:`.channel_i`, :mod:`.channel_x`, :mod:`.channel_theta`) and also
gives a corrected prediction of u, so that every candidate is scored on the same gap metric
(``heldout_shrink``). Nonlinear parameters (harmonic number, wavelength, time constants,
bristle stiffness) are scanned on a grid and the linear ones solved for the whole grid at once
by batched least squares in torch (CPU here; ``device`` takes a GPU).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from numba import njit

from stribeck.core.diagnosis import data
from stribeck.core.diagnosis.data import Recording, ms
from stribeck.core.diagnosis.nominal import J_PRIME, NominalFit, friction_columns
from stribeck.core.errors import DataError
from stribeck.core.params import NOMINAL_RIG

J_MOTOR = NOMINAL_RIG.J_rotor_kgm2 * 2 * math.pi / NOMINAL_RIG.k_t_Nm_per_A
CHUNK_BYTES = 16e6
"""the designs scanned at once [bytes]"""
J_CARRIAGE = NOMINAL_RIG.J_carriage_kgm2 * 2 * math.pi / NOMINAL_RIG.k_t_Nm_per_A


@dataclass
class Channel:
    """One channel's data: target ``y`` and the samples where it is scored."""

    name: str
    y: np.ndarray
    sel: np.ndarray


@dataclass
class Fitted:
    """A candidate fitted on the fitting part."""

    name: str
    channel: str
    params: dict
    n_params: int
    channel_before: float
    """held-out MS of the channel without the effect [unit^2]"""
    channel_after: float
    u_hat: np.ndarray
    """the corrected prediction of u [A]"""
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Designs:
    """A grid of B designs (N x q each) made one at a time by ``make(b)``: indexing and slicing
    as an array's, without ever holding the whole B x N x q."""

    count: int
    make: Callable[[int], np.ndarray]

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, b):
        if isinstance(b, slice):
            return np.stack([self.make(i) for i in range(*b.indices(self.count))])
        return self.make(b)


def batched_lstsq(X: np.ndarray, y: np.ndarray, fit: np.ndarray, device: str = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """Least squares for a batch of designs X (B x N x p) against y (N), fitted on the rows
    ``fit``: returns (coefficients B x p, predictions B x N)."""
    _enough_rows(fit, X.shape[2])
    Xt = torch.as_tensor(X, dtype=torch.float64, device=device)
    yt = torch.as_tensor(y, dtype=torch.float64, device=device)
    f = torch.as_tensor(fit, device=device)
    Xf = Xt[:, f, :]
    if not (torch.isfinite(Xf).all() and torch.isfinite(yt[f]).all()):
        # MKL would print its complaint to stdout (into a --json document) and return garbage
        raise DataError("a design or the target holds non-finite values on the fitting samples")
    # column scaling keeps the normal equations well conditioned
    scale = Xf.abs().amax(dim=1, keepdim=True).clamp_min(1e-30)
    A = Xf / scale
    sol = torch.linalg.lstsq(A, yt[f].expand(Xt.shape[0], -1).unsqueeze(-1), driver="gelsd").solution
    coef = sol.squeeze(-1) / scale.squeeze(1)
    pred = torch.einsum("bnp,bp->bn", Xt, coef)
    return coef.cpu().numpy(), pred.cpu().numpy()


def _enough_rows(fit: np.ndarray, columns: int) -> None:
    """A least-squares fit needs more fitting samples than columns."""
    if int(np.count_nonzero(fit)) <= columns:
        raise DataError(f"{int(np.count_nonzero(fit))} fitting samples for {columns} columns: too few to fit")


def heldout_ms(r: np.ndarray, sel: np.ndarray) -> float:
    """Mean square of ``r`` over the samples ``sel`` [unit^2]."""
    return ms(r[sel])


def u_ms(rec: Recording, r: np.ndarray, sel: np.ndarray) -> float:
    """Held-out MS of a current residual as the gap metric takes it (low-passed) [A^2]."""
    return ms(data.metric_residual(rec, r)[sel])


def scan(X: np.ndarray, ch: Channel, rec: Recording, device: str) -> tuple[int, np.ndarray, np.ndarray]:
    """Best grid point by MS on the fitting part: (index, coefficients, prediction). A grid point
    whose design is not finite (a simulation that diverged) is not a candidate."""
    ok = np.flatnonzero(np.isfinite(X).all(axis=(1, 2)))
    if len(ok) == 0:
        raise DataError(f"all {len(X)} designs of the grid hold non-finite values")
    coef, pred = batched_lstsq(X[ok], ch.y, rec.fit & ch.sel, device)
    fit_ms = np.mean((pred[:, rec.fit & ch.sel] - ch.y[rec.fit & ch.sel]) ** 2, axis=1)
    k = int(np.argmin(fit_ms))
    return int(ok[k]), coef[k], pred[k]


def scan_extra(
    B0: np.ndarray, E: np.ndarray | Designs, ch: Channel, rec: Recording, device: str
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """``scan`` over the designs [B0, E[b]] (B0: N x p0 columns shared by all, E: B x N x q),
    solved without building them: the extra columns' coefficients from what the base columns
    leave of y and of each E[b] on the fitting rows (Frisch-Waugh-Lovell), the base's from the
    rest; the same least-squares fits as ``scan`` on the joined designs, in a fraction of the
    memory traffic. Returns (index, coefficients [base, extra], prediction, base-only prediction)."""
    first = E[0]
    _enough_rows(rec.fit & ch.sel, B0.shape[1] + first.shape[1])
    f = torch.as_tensor(rec.fit & ch.sel, device=device)
    A0 = torch.as_tensor(B0, dtype=torch.float64, device=device)
    y = torch.as_tensor(ch.y, dtype=torch.float64, device=device)[f]
    s0 = A0[f].abs().amax(dim=0).clamp_min(1e-30)
    U, S, Vh = torch.linalg.svd(A0[f] / s0, full_matrices=False)
    cut = (S[0] if len(S) else 0.0) * torch.finfo(torch.float64).eps * max(U.shape)  # gelsd's
    keep = S.gt(cut)
    U, S, Vh = U[:, keep], S[keep], Vh[keep]
    ry = y - U @ (U.T @ y)
    step = max(1, int(CHUNK_BYTES // max(first.nbytes, 1)))
    # a chunk of designs at a time: small temporaries come back from the heap, big ones are
    # mapped and faulted in afresh each time
    fits = [_extra_fit(U, torch.as_tensor(E[lo : lo + step], dtype=torch.float64, device=device)[:, f, :], ry)
            for lo in range(0, len(E), step)]  # fmt: skip
    rss, ce = torch.cat([r for r, _ in fits]), torch.cat([c for _, c in fits])
    k = int(torch.argmin(rss))
    Ek = torch.as_tensor(E[k], dtype=torch.float64, device=device)
    base_of = lambda r: (Vh.T @ ((U.T @ r) / S)) / s0  # noqa: E731  the base's coefficients for rows r
    c0 = base_of(y - Ek[f] @ ce[k])
    coef = torch.cat([c0, ce[k]])
    pred = A0 @ c0 + Ek @ ce[k]
    base_pred = A0 @ base_of(y)
    return k, coef.cpu().numpy(), pred.cpu().numpy(), base_pred.cpu().numpy()


def _extra_fit(U: torch.Tensor, Ef: torch.Tensor, ry: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The residual sum of squares of y's rest ``ry`` on each design's rest (Ef: b x n x q, the
    fitting rows) and the extra columns' coefficients, in the designs' own units."""
    se = Ef.abs().amax(dim=1, keepdim=True).clamp_min(1e-30)
    Ef = Ef / se
    rE = Ef - torch.einsum("nr,brq->bnq", U, torch.einsum("nr,bnq->brq", U, Ef))
    G = rE.transpose(1, 2) @ rE
    b = torch.einsum("bnq,n->bq", rE, ry)
    ce = (torch.linalg.pinv(G, hermitian=True) @ b.unsqueeze(-1)).squeeze(-1)
    return ry @ ry - (b * ce).sum(dim=1), ce / se[:, 0]


def u_channel(rec: Recording) -> Channel:
    """The u channel: the current less the datasheet inertia's, on the moving samples [A]."""
    return Channel("u", rec.u - J_PRIME * rec.domega, rec.moving)


def u_hat_on(rec: Recording, nom: NominalFit, i: np.ndarray, device: str = "cpu") -> np.ndarray:
    """u_hat where the current the motor gets is ``i`` [A], not the command (an amplifier between
    them): the inverse dynamics, friction and the known effects' regressors refitted on it,
    predicts i, so u_hat = i_hat + (u - i) and u - u_hat = i - i_hat [A]."""
    y = i - J_PRIME * rec.domega
    _, pred = batched_lstsq(base_design(rec, nom)[None], y, rec.fit & rec.moving, device)
    return rec.u - (y - pred[0])


def base_design(rec: Recording, nom: NominalFit, omega=None) -> np.ndarray:
    """The nominal friction regressors, and those of an effect already found."""
    B = friction_columns(rec.omega if omega is None else omega, nom.omega_s_rps)
    return B if rec.known is None else np.column_stack([B, rec.known])


@njit(cache=True)
def _lowpass_nb(u, a):
    out = np.empty_like(u)
    y = u[0]
    for k in range(u.shape[0]):
        y = y + a * (u[k] - y)
        out[k] = y
    return out


def lowpass(u: np.ndarray, a: float) -> np.ndarray:
    """First-order low-pass of ``u`` with the per-sample gain ``a`` (0-1)."""
    return _lowpass_nb(u, a)


def smooth(v: np.ndarray, n: int) -> np.ndarray:
    """Moving average of ``v`` over ``n`` samples, edges held."""
    k = np.ones(n) / n
    return np.convolve(np.pad(v, (n // 2, n - 1 - n // 2), mode="edge"), k, mode="valid")

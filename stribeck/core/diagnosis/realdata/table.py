"""What the measured data sets share: reading a headed numeric CSV with its checks, and the
named remainder (the sparse set of library terms a drive's residual holds)."""

from __future__ import annotations

import csv
import gzip
import io
import math
from pathlib import Path

import numpy as np

from stribeck.core.diagnosis.remainder import MIN_TERM_SHRINK, scaled, sparse_terms
from stribeck.core.errors import DataError

MIN_ROWS = 1000  # 1 s at 1 kHz: filtfilt, the 50-sample drop and decimation by 10 need far fewer
LAGS_MS = (2, 5, 10, 20)
"""lags of the acceleration and speed in the remainders' libraries [ms]"""


def _lines(path: Path) -> list[str]:
    opener = gzip.open if path.suffix == ".gz" else open
    try:
        with opener(path, "rt") as raw:
            text = raw.read()
    except (OSError, UnicodeDecodeError, EOFError) as exc:
        raise DataError(f"cannot read recording {path}: {exc}") from None
    lines = text.lstrip("\ufeff").splitlines()
    if not lines:
        raise DataError(f"{path}: empty file")
    return lines


def _check_time(path: Path, t_s: np.ndarray, uniform: bool) -> None:
    dt = np.diff(t_s)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        raise DataError(f"{path}: time t_s is not strictly increasing (repeated or backwards at row {bad[0] + 2})")
    med = float(np.median(dt))
    if uniform and np.max(np.abs(dt - med)) > 0.01 * med:
        raise DataError(f"{path}: uneven sampling (dt {dt.min():.3g} .. {dt.max():.3g} s)")


def read_table(path, required: tuple[str, ...], min_rows: int = MIN_ROWS, uniform: bool = True) -> dict:
    """Read a headed numeric CSV (``.gz`` allowed) into ``{column: float array}`` and check it:
    required columns present, enough rows, all values finite, ``t_s`` strictly increasing and
    (``uniform``) evenly sampled within 1 %."""
    path = Path(path)
    lines = _lines(path)
    header = [h.strip() for h in next(csv.reader([lines[0]]))]
    missing = [c for c in required if c not in header]
    if missing:
        raise DataError(f"{path}: missing column(s) {', '.join(missing)} (have {', '.join(header)})")
    body = [ln for ln in lines[1:] if ln.strip()]
    if len(body) < min_rows:
        raise DataError(f"{path}: {len(body)} data rows, need at least {min_rows} (truncated file?)")
    try:
        data = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise DataError(f"{path}: malformed data rows (truncated line?): {exc}") from None
    if data.shape[1] != len(header):
        raise DataError(f"{path}: {data.shape[1]} values per row for {len(header)} columns")
    cols = {h: data[:, j] for j, h in enumerate(header)}
    for c in required:
        bad = np.flatnonzero(~np.isfinite(cols[c]))
        if bad.size:
            raise DataError(f"{path}: column {c} has {bad.size} non-finite value(s), first at data row {bad[0] + 1}")
    if "t_s" in required:
        _check_time(path, cols["t_s"], uniform)
    return cols


def named_remainder(library: list[tuple[str, str, str, np.ndarray]], y: np.ndarray, fit, held, unit: str) -> dict:
    """The remainder of a measured drive's residual ``y`` [``unit``]: the sparse set of the
    named terms ``library`` ((term, variable, unit of the coefficient, column)) chosen on the
    samples ``fit`` and scored on ``held`` (:func:`stribeck.core.diagnosis.remainder.sparse_terms`), each
    with its coefficient and its held-out shrink; ``finds`` says it in a sentence."""
    X = np.column_stack([c for *_, c in library])
    Z, scale = scaled(X, fit)
    sp = sparse_terms(Z[fit], y[fit], Z[held], y[held])
    rms = math.sqrt(float(np.mean(y[held] ** 2)))
    out = {"library_size": len(library), "heldout_rms": rms, "terms": [], "heldout_shrink": 0.0}
    if sp is None or not sp.keep:
        out["finds"] = (
            f"nothing: no term of the library ({len(library)} named terms) closes {MIN_TERM_SHRINK:.0%} of the "
            f"held-out residual ({rms:.3g} {unit} rms)"
        )
        return out
    for j, c in zip(sp.keep, sp.coef, strict=True):
        term, variable, cunit, _ = library[j]
        coef = float(c / scale[j])
        out["terms"].append({"term": term, "variable": variable, "coefficient": coef, "unit": cunit,
                             "text": f"{coef:.4g} {cunit}", "heldout_shrink": float(sp.shrink[j])})  # fmt: skip
    out["heldout_shrink"] = float(1.0 - sp.ms_after / sp.ms_before)
    out["finds"] = "; ".join(
        f"{t['text']} ({t['term']}, held-out shrink {t['heldout_shrink']:.2f})" for t in out["terms"]
    )
    return out

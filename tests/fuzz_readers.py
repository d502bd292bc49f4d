"""Fuzz of the recording readers: the interchange CSV (``read_csv``), the MCAP recording
(``read_recording``, ``info``) and the diagnosis's loader (``stribeck.core.diagnosis.data.load``), on
files mutated from a corpus (``tests/data`` and recordings made here: a CSV, a finished
MCAP, one closed in place after a cut).

Every input must either read or raise the project's own DataError with a message: no other
exception, no hang (hypothesis's deadline), no descriptor left open. ``test_fuzz.py`` runs
FUZZ_EXAMPLES inputs; the longer form is a command:

    python tests/fuzz_readers.py --examples 20000
"""

from __future__ import annotations

import os
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from stribeck.core.errors import DataError  # noqa: E402

FUZZ_EXAMPLES = 2000


def corpus() -> dict[str, bytes]:
    """name (its suffix picks the reader) -> bytes."""
    from stribeck.core.recording.csv_io import write_csv
    from stribeck.core.recording.mcap_recover import close_in_place
    from stribeck.core.recording.mcap_write import TraceWriter
    from stribeck.core.trace import Trace

    out = {"golden.mcap": (ROOT / "tests" / "data" / "golden.mcap").read_bytes()}
    t = np.arange(400) * 1e-3
    tr = Trace({"t": t, "u": np.sin(t), "omega": np.cos(t), "theta": t, "x": 0.1 * t, "omega_ref": np.cos(t)})
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        write_csv(tr, d / "r.csv", {"source": "fuzz", "protocol": "gap-probe"})
        out["r.csv"] = (d / "r.csv").read_bytes()
        w = TraceWriter(d / "r.mcap", ["u", "omega"], {"source": "fuzz"}, chunk_s=0.05, sample_rate_hz=1e3)
        w.write_samples(np.round(t * 1e9).astype(np.int64), {"u": tr["u"], "omega": tr["omega"]})
        w.write_event(0, "trigger", {"file": "r.mcap"})
        w.finish()
        out["r.mcap"] = (d / "r.mcap").read_bytes()
        raw = out["r.mcap"]
        (d / "cut.mcap").write_bytes(raw[: len(raw) * 2 // 3])
        close_in_place(d / "cut.mcap", {"reason": "fuzz"})
        out["cut.mcap"] = (d / "cut.mcap").read_bytes()
    return out


CORPUS = corpus()

_op = st.one_of(
    st.tuples(st.just("cut"), st.floats(0, 1)),
    st.tuples(st.just("flip"), st.floats(0, 1), st.integers(1, 255)),
    st.tuples(st.just("insert"), st.floats(0, 1), st.binary(min_size=1, max_size=16)),
    st.tuples(st.just("delete"), st.floats(0, 1), st.integers(1, 64)),
    st.tuples(st.just("repeat"), st.floats(0, 1), st.integers(1, 256)),
    st.tuples(st.just("text"), st.floats(0, 1), st.sampled_from([b",", b"\n", b"nan", b"#", b"1e999", b"t", b"\xff"])),
)


def mutate(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for op in ops:
        at = min(len(b), int(op[1] * len(b))) if b else 0
        if op[0] == "cut":
            b = b[:at]
        elif op[0] == "flip" and at < len(b):
            b[at] ^= op[2]
        elif op[0] in ("insert", "text"):
            b[at:at] = op[2]
        elif op[0] == "delete":
            del b[at : at + op[2]]
        elif op[0] == "repeat":
            b[at:at] = b[at : at + op[2]]
    return bytes(b)


def readers(path: Path):
    from stribeck.core.diagnosis.data import load
    from stribeck.core.recording.csv_io import read_csv
    from stribeck.core.recording.mcap_read import info, read_recording

    if path.suffix == ".csv":
        return (read_csv, load)
    return (read_recording, info, load)


def check(path: Path) -> None:
    """Each reader reads ``path`` or raises DataError with a message; anything else fails."""
    for read in readers(path):
        try:
            read(path)
        except DataError as exc:
            assert str(exc).strip(), f"{read.__name__}: a DataError without a message"


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def fuzz(examples: int, folder: Path) -> None:
    @settings(
        max_examples=examples,
        deadline=5000,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(name=st.sampled_from(sorted(CORPUS)), ops=st.lists(_op, min_size=1, max_size=4))
    def one(name, ops):
        path = folder / f"in{Path(name).suffix}"
        path.write_bytes(mutate(CORPUS[name], ops))
        check(path)

    before = open_fds()
    with warnings.catch_warnings():
        warnings.simplefilter("error", ResourceWarning)
        one()
    assert open_fds() == before, f"descriptors open before {before}, after {open_fds()}"


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(description="fuzz the recording readers")
    p.add_argument("--examples", type=int, default=20_000)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        fuzz(args.examples, Path(d))
    print(f"{args.examples} inputs: every one read or refused with a DataError; no descriptor left open")

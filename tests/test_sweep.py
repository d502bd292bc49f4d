"""Sweeps on a real engine: a Dask scheduler and two worker processes on loopback, started
with ``dask scheduler`` and ``dask worker`` as a user would, and stopped by the tests."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from stribeck.core.errors import ParameterError
from stribeck.core.sweep.engine import run_sweep
from stribeck.core.sweep.spec import parse_spec
from stribeck.core.sweep.store import read_dataset
from stribeck.core.sweep.tasks import MALLOC_ENV, THREAD_ENV

ROOT = Path(__file__).resolve().parents[1]
DASK = str(Path(sys.executable).with_name("dask"))


def stribeck(*args, check=True, timeout=120):
    p = subprocess.run(
        [sys.executable, "-m", "stribeck.cli", *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout
    )
    if check:
        assert p.returncode == 0, p.stderr
    return p


@contextmanager
def dask_cluster(tmp: Path, workers: int = 2):
    """A scheduler on a free loopback port and ``workers`` single-threaded worker processes
    (no nanny: a killed worker stays dead). Yields (address, worker processes)."""
    f = tmp / "scheduler.json"
    env = {**os.environ, **THREAD_ENV, **MALLOC_ENV, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    procs = []
    try:
        cmd = [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file", str(f), "--no-dashboard"]
        procs.append(subprocess.Popen(cmd, cwd=ROOT, env=env, stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        while not f.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert f.exists(), "the scheduler did not write its file"
        address = json.loads(f.read_text())["address"]
        wcmd = [DASK, "worker", "--scheduler-file", str(f), "--nthreads", "1", "--no-dashboard", "--no-nanny"]
        ws = [
            subprocess.Popen(wcmd, cwd=ROOT, env=env, stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
            for _ in range(workers)
        ]
        procs += ws
        from distributed import Client

        with Client(address, timeout=30) as c:
            c.wait_for_workers(workers, timeout=60)
        yield address, ws
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    with dask_cluster(tmp_path_factory.mktemp("dask")) as (address, _):
        yield address


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """The README's example spec, as ``stribeck sweep --example kv-payload`` prints it."""
    path = tmp_path_factory.mktemp("spec") / "kv-payload.toml"
    path.write_text(stribeck("sweep", "--example", "kv-payload").stdout)
    return path


@pytest.fixture(scope="module")
def sequential(example, tmp_path_factory):
    out = tmp_path_factory.mktemp("seq") / "seq.parquet"
    stribeck("sweep", str(example), "--workers", "0", "--out", str(out), "--json")
    return out


def rows_of(out):
    return read_dataset(out).to_pylist()


def test_cluster_sweep_every_row_once_and_equal_to_sequential_bit_for_bit(cluster, example, sequential, tmp_path):
    out = tmp_path / "r.parquet"
    doc = json.loads(stribeck("sweep", str(example), "--scheduler", cluster, "--out", str(out), "--json").stdout)
    assert doc["workers"] == 2 and doc["written"] == 20 and doc["failed"] == 0 and doc["tasks"] >= 2
    rows = read_dataset(out).to_pylist()
    assert [r["point"] for r in rows] == list(range(20))  # every point, exactly once
    assert len({r["worker"] for r in rows}) == 2  # ran on both workers
    for a, b in zip(rows, rows_of(sequential), strict=True):
        assert a["mean_rms_rps"] == b["mean_rms_rps"] and a["cycle_rms_rps"] == b["cycle_rms_rps"]  # bits, not approx
        assert (
            a["gains.nfl.kv"] == b["gains.nfl.kv"]
            and a["effects.payload.mass_factor"] == b["effects.payload.mass_factor"]
        )
        assert a["spec_hash"] == doc["spec_hash"] and a["seed"] == 0 and "numba" in a["versions"] and a["elapsed_s"] > 0
    assert len({r["mean_rms_rps"] for r in rows}) == 20  # the parameters do reach the rig
    assert not list(out.glob(".*"))  # no temporary part left


@pytest.mark.slow
def test_killed_worker_mid_sweep_still_every_row(tmp_path):
    spec = tmp_path / "long.toml"
    kv = [300.0 + 20 * k for k in range(40)]
    spec.write_text(f'task = "track"\n[base]\nrig = "nominal"\ncycles = 20\n[grid]\n"gains.nfl.kv" = {kv}\n')
    out = tmp_path / "r.parquet"
    with dask_cluster(tmp_path, workers=2) as (address, ws):
        p = subprocess.Popen(
            [sys.executable, "-m", "stribeck.cli", "sweep", str(spec), "--scheduler", address, "--out", str(out),
             "--batch", "1", "--json"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        deadline = time.monotonic() + 60
        while len(list(out.glob("part-*.parquet"))) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        ws[0].kill()  # SIGKILL: the batch it was running is lost with it
        ws[0].wait()
        killed_at, parts_at_kill = time.time(), len(list(out.glob("part-*.parquet")))
        stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 0, stderr
    assert 3 <= parts_at_kill < 40  # killed mid-sweep
    doc = json.loads(stdout)
    rows = rows_of(out)
    assert [r["point"] for r in rows] == list(range(40)) and doc["written"] == 40
    assert all(r["error"] is None for r in rows), [r["error"] for r in rows if r["error"]]
    dead = f"{socket.gethostname()}:{ws[0].pid}"
    assert all(r["finished_unix_s"] < killed_at for r in rows if r["worker"] == dead)
    assert sum(r["finished_unix_s"] > killed_at for r in rows) >= 40 - parts_at_kill - 2  # the survivor did the rest


def test_resume_after_interrupted_run_writes_only_missing_rows(example, sequential, tmp_path, cluster):
    out = tmp_path / "r.parquet"
    cmd = [
        sys.executable,
        "-m",
        "stribeck.cli",
        "sweep",
        str(example),
        "--workers",
        "0",
        "--batch",
        "2",
        "--out",
        str(out),
    ]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while len(list(out.glob("part-*.parquet"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    p.kill()  # interrupted
    p.wait()
    before = {f.name: f.stat().st_mtime_ns for f in out.glob("part-*.parquet")}
    had = {r["point"] for r in read_dataset(out).to_pylist()}
    assert 2 <= len(had) < 20
    (out / ".part-00000099-deadbeef.parquet.tmp").write_bytes(b"PAR1 half a file")  # what a kill mid-write leaves
    again = stribeck("sweep", str(example), "--workers", "0", "--out", str(out), check=False)
    assert again.returncode == 2 and "--resume" in again.stderr
    doc = json.loads(
        stribeck("sweep", str(example), "--scheduler", cluster, "--out", str(out), "--resume", "--json").stdout
    )
    assert doc["already_done"] == len(had) and doc["written"] == 20 - len(had) and doc["stale_parts_removed"] == 1
    assert {f.name: f.stat().st_mtime_ns for f in out.glob("part-*.parquet") if f.name in before} == before
    rows = read_dataset(out).to_pylist()
    assert [r["point"] for r in rows] == list(range(20))
    assert [r["mean_rms_rps"] for r in rows] == [r["mean_rms_rps"] for r in rows_of(sequential)]
    doc = json.loads(stribeck("sweep", str(example), "--workers", "0", "--out", str(out), "--resume", "--json").stdout)
    assert doc["to_run"] == 0 and doc["written"] == 0


def test_failed_point_is_a_row_and_trip_is_a_result(tmp_path):
    spec = parse_spec(
        'task = "track"\n[base]\nrig = "standin"\nspread = false\ncycles = 2\n'
        '[grid]\n"effects.position_friction.amplitude" = [0.2, 1.5]\n"gains.nfl.kp" = [0.0, 1000.0]\n'
        '"gains.nfl.kv" = [0.0, 500.0]\n'
    )
    d = run_sweep(spec, str(tmp_path / "r.parquet"), workers=0, progress=False)
    rows = read_dataset(tmp_path / "r.parquet").to_pylist()
    assert d["written"] == 8 and d["failed"] == 4
    for r in rows:
        if r["effects.position_friction.amplitude"] == 1.5:  # the stand-in refuses it: an error, not a crash
            assert "ParameterError" in r["error"] and "sine amplitude" in r["error"] and r["mean_rms_rps"] is None
        else:
            assert r["error"] is None and r["mean_rms_rps"] > 0
    tripped = {(r["gains.nfl.kp"], r["gains.nfl.kv"]): r["trip"] for r in rows if r["error"] is None}
    assert tripped[(1000.0, 500.0)] is None and tripped[(0.0, 0.0)] == "following_error"
    assert tripped[(1000.0, 0.0)] == "overspeed"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('task = "track"\n[grid]\n"gains.nfl.kw" = [1.0]\n', ["unknown parameter path", "gains.nfl.kw"]),
        ('task = "track"\n[grid]\n"gains.nfl.kv" = [500.0, -5.0]\n', ["gains.nfl.kv=-5.0", "out of range"]),
        ('task = "track"\n[grid]\n"effects.payload.mass_factor" = [50.0]\n', ["mass_factor=50.0", "out of range"]),
        ('task = "track"\n[grid]\n"gains.nfl.kv" = []\n', ["gains.nfl.kv", "empty"]),
        ('task = "track"\n[grid]\n', ["grid is empty"]),
        ('task = "track"\n[random]\npoints = 5\n"gains.nfl.kv" = {low = 9.0, high = 2.0}\n', ["low must be below"]),
        ('task = "dance"\n[grid]\n"gains.nfl.kv" = [1.0]\n', ["task must be one of"]),
        ('task = "track"\n[base]\nrig = "nominal"\n[grid]\n"effects.cogging.per_rev" = [8]\n', ["needs rig"]),
        ('task = "track"\n[grid]\n"gains.pid.kp" = [0.01]\n', ["gains.pid.kp", "controller"]),
        ('task = "diagnose"\n[grid]\n"gains.nfl.kv" = [1.0]\n', ["does not apply to task"]),
    ],
)
def test_bad_spec_names_the_field(text, words):
    with pytest.raises(ParameterError) as e:
        parse_spec(text, "bad.toml")
    assert all(w in str(e.value) for w in words), str(e.value)


@pytest.mark.slow  # 8.9 s: the command line starts four times
def test_bad_spec_and_unreachable_scheduler_one_line_error_from_the_cli(tmp_path, example):
    bad = tmp_path / "bad.toml"
    bad.write_text('task = "track"\n[grid]\n"gains.nfl.kw" = [1.0]\n')
    p = stribeck("sweep", str(bad), "--out", str(tmp_path / "r"), check=False)
    assert p.returncode == 2 and "gains.nfl.kw" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    address = f"tcp://127.0.0.1:{_free_port()}"  # nobody listens there
    t0 = time.monotonic()
    p = stribeck("sweep", str(example), "--scheduler", address, "--out", str(tmp_path / "r"), check=False, timeout=30)
    assert time.monotonic() - t0 < 10 + 5  # 10 s to answer, plus this interpreter's start
    assert p.returncode == 2 and address in p.stderr and "no Dask scheduler" in p.stderr, p.stderr
    assert not (tmp_path / "r").exists()


def test_random_design_is_seeded_and_in_range():
    text = 'task = "track"\nseed = 3\n[random]\npoints = 50\n"gains.nfl.kv" = {low = 100.0, high = 900.0, log = true}\n'
    text += '"unit.seed" = {low = 0, high = 9}\n"controller" = ["nfl"]\n'
    a, b = parse_spec(text).points(), parse_spec(text).points()
    assert [p.values for p in a] == [p.values for p in b]
    kv = [p.values["gains.nfl.kv"] for p in a]
    assert min(kv) >= 100 and max(kv) <= 900 and len(set(kv)) == 50
    assert {p.values["unit.seed"] for p in a} <= set(range(10)) and len({p.values["unit.seed"] for p in a}) > 3
    assert parse_spec(text.replace("seed = 3", "seed = 4")).points()[0].values != a[0].values


def test_sweep_plot_heat_map_and_lines(sequential, tmp_path):
    seq = sequential
    png = tmp_path / "fig.png"
    doc = json.loads(
        stribeck("sweep-plot", str(seq), "--x", "gains.nfl.kv", "--y", "effects.payload.mass_factor",
                 "--value", "mean_rms_rps", "--out", str(png), "--json").stdout
    )  # fmt: skip
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and doc["rows"] == 20
    hm = doc["heatmap"]
    assert hm["x"] == [125.0, 250.0, 500.0, 1000.0, 2000.0] and hm["y"] == [1.0, 2.0, 3.0, 4.0]
    by = {(r["gains.nfl.kv"], r["effects.payload.mass_factor"]): r["mean_rms_rps"] for r in rows_of(seq)}
    assert hm["value"][2][4] == by[(2000.0, 3.0)]
    p = stribeck("sweep-plot", str(seq), "--x", "gains.nfl.kq", "--out", str(png), check=False)
    assert p.returncode == 2 and "gains.nfl.kq" in p.stderr


def test_readme_shows_the_example_spec_as_printed():
    readme = (ROOT / "docs" / "sweeps.md").read_text()
    text = stribeck("sweep", "--example", "kv-payload").stdout
    assert f"```toml\n{text}```" in readme


def test_identify_train_track_point_trains_on_its_unit(tmp_path):
    spec = parse_spec('task = "identify-train-track"\n[base]\nrig = "standin"\ncycles = 2\n[grid]\n"unit.seed" = [4]\n')
    run_sweep(spec, str(tmp_path / "r.parquet"), workers=0, progress=False)
    (row,) = rows_of(tmp_path / "r.parquet")
    assert row["error"] is None and row["trip"] is None and row["seed"] == 4
    assert 0 < row["train_sse_A2"] < 1e-3 and row["train_epochs"] >= 1 and 0 < row["mean_rms_rps"] < 2


@pytest.mark.slow
def test_gap_benchmark_cases_on_the_engine_equal_the_sequential_run(cluster):
    """`stribeck gap-benchmark --scheduler ...` sends each case as a task: a single-effect case of the
    plan gives the same result and the same confusion matrix as in this process (one case: a
    diagnosis takes 10 s on a quiet machine; the README reports a 20-case comparison)."""
    from distributed import Client

    from stribeck.core.diagnosis.benchmark import plan, run_case, summarize
    from stribeck.core.sweep.gap import run_cases
    from stribeck.core.sweep.tasks import pin_threads

    todo = [c for c in plan(11, 1) if c["kind"] == "single" and c["protocol"] == "gap-probe"][:1]
    pin_threads()
    here = [run_case(c) for c in todo]
    with Client(cluster, timeout=30) as client:
        there = run_cases(client, todo, key="test-gap", progress=False)

    def same(r):
        return {k: v for k, v in r.items() if k != "elapsed_s"}

    assert [same(r) for r in there] == [same(r) for r in here]
    a, b = summarize(here), summarize(there)
    assert a["confusion"] == b["confusion"] and a["top1_accuracy"] == b["top1_accuracy"]
    assert a["median_heldout_shrink"] == b["median_heldout_shrink"]

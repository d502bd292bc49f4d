"""``stribeck bench``: the 20-cycle NFL tracking run, timed headless, against two baselines
measured in the same run on the same loop:

* plain Python: the very same loop code with numba's JIT disabled (NUMBA_DISABLE_JIT=1, in
  a subprocess), i.e. what the loop costs without a compiler;
* python-control: ``input_output_response`` of a discrete-time ``nlsys`` whose update
  function is the same closed-loop step, the way a control engineer would script it.

Both baselines are slow, so they run a shorter horizon; figures are per step.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

import numpy as np

from stribeck.core.loop import ClosedLoop, LoopConfig
from stribeck.core.params import GAIN_SETS, NOMINAL_RIG, TRACK_CYCLES
from stribeck.core.reference import PAPER_REFERENCE
from stribeck.core.standin import kernel as K


def _nfl_loop() -> ClosedLoop:
    return ClosedLoop(LoopConfig(controller="nfl", gains=GAIN_SETS["sim"]["nfl"]))


def time_compiled(repeats: int = 5, cycles: int = TRACK_CYCLES) -> dict:
    """ns per step of the whole 20-cycle run in one call and in 10 ms blocks (best of ``repeats``)."""
    n = math.ceil(cycles * PAPER_REFERENCE.period_s / NOMINAL_RIG.dt_s)
    _nfl_loop().run(10)  # compile / load the cache outside the timing
    one, blocks = [], []
    for _ in range(repeats):
        loop = _nfl_loop()
        t0 = time.perf_counter()
        loop.run(n)
        one.append(time.perf_counter() - t0)
    block = 100
    for _ in range(max(1, repeats // 2)):
        loop = _nfl_loop()
        t0 = time.perf_counter()
        for _ in range(n // block):
            loop.run(block)
        blocks.append(time.perf_counter() - t0)
    return {
        "steps": n,
        "ns_per_step": 1e9 * min(one) / n,
        "ns_per_step_median": 1e9 * float(np.median(one)) / n,
        "ns_per_step_10ms_blocks": 1e9 * min(blocks) / (n // block * block),
    }


def time_baselines(n_python: int = 5000, n_control: int = 2000) -> dict:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run(
        [sys.executable, "-m", "stribeck.bench.loop_baselines", str(n_python), str(n_control)],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    doc = json.loads(proc.stdout.strip().splitlines()[-1])
    ref = _nfl_loop().run(n_control)["omega"]
    return {
        "python_steps": n_python,
        "python_ns_per_step": 1e9 * doc["py_s"] / n_python,
        "control_steps": n_control,
        "control_ns_per_step": 1e9 * doc["ct_s"] / n_control,
        "python_max_abs_diff_rps": float(np.max(np.abs(np.array(doc["omega_py"]) - ref))),
        "control_max_abs_diff_rps": float(np.max(np.abs(np.array(doc["omega_ct"]) - ref))),
    }


def bench(quick: bool = False) -> dict:
    c = time_compiled(repeats=2 if quick else 5)
    b = time_baselines(2000 if quick else 5000, 500 if quick else 2000)
    dt = NOMINAL_RIG.dt_s
    out = {
        **c,
        "realtime_factor": dt / (c["ns_per_step"] * 1e-9),
        "target_ns_per_step": 100.0,
        "baselines": b,
        "speedup_vs_python": b["python_ns_per_step"] / c["ns_per_step"],
        "speedup_vs_control": b["control_ns_per_step"] / c["ns_per_step"],
    }
    return out


def format_bench(d: dict) -> str:
    b = d["baselines"]
    return "\n".join(
        [
            f"closed loop (rig + NFL + network), 20 cycles, {d['steps']} steps at 10 kHz:",
            f"  compiled (numba)     {d['ns_per_step']:9.1f} ns/step  (median {d['ns_per_step_median']:.1f}; "
            f"in 10 ms blocks {d['ns_per_step_10ms_blocks']:.1f})  real-time factor {d['realtime_factor']:.0f}x",
            f"  plain Python         {b['python_ns_per_step']:9.1f} ns/step  ({d['speedup_vs_python']:.0f}x slower, "
            f"{b['python_steps']} steps, max |d omega| {b['python_max_abs_diff_rps']:.1e} rps)",
            f"  python-control i/o   {b['control_ns_per_step']:9.1f} ns/step  ({d['speedup_vs_control']:.0f}x slower, "
            f"{b['control_steps']} steps, max |d omega| {b['control_max_abs_diff_rps']:.1e} rps)",
        ]
    )


def bench_standin(standin, repeats: int = 5, cycles: int = TRACK_CYCLES) -> dict:
    """ns per step of the 20-cycle NFL tracking run on ``standin``, against the nominal loop
    timed in the same run (best of ``repeats``; both compiled and warmed up first)."""
    n = math.ceil(cycles * PAPER_REFERENCE.period_s / NOMINAL_RIG.dt_s)

    def loop(sd):
        return ClosedLoop(LoopConfig(controller="nfl", gains=GAIN_SETS["sim"]["nfl"], standin=sd))

    times: dict[str, list[float]] = {"standin": [], "nominal": []}
    for sd in (standin, None):
        loop(sd).run(10)
    for _ in range(repeats):
        for sd, key in ((standin, "standin"), (None, "nominal")):
            lp = loop(sd)
            t0 = time.perf_counter()
            lp.run(n)
            times[key].append(time.perf_counter() - t0)
    ns = 1e9 * min(times["standin"]) / n
    ns_nom = 1e9 * min(times["nominal"]) / n
    return {
        "rig": "standin",
        "scenario": standin.name,
        "effects": [e.name for e in standin.effects],
        "sub_steps": int(standin.kernel()[3][K.E_NSUB]),
        "steps": n,
        "ns_per_step": ns,
        "realtime_factor": NOMINAL_RIG.dt_s / (ns * 1e-9),
        "target_realtime_factor": 200.0,
        "nominal_ns_per_step": ns_nom,
        "cost_vs_nominal": ns / ns_nom,
    }


def format_bench_standin(d: dict) -> str:
    return "\n".join(
        [
            f"stand-in {d['scenario']} ({len(d['effects'])} effects: {', '.join(d['effects']) or 'none'}; "
            f"{d['sub_steps']} mechanical sub-step(s)), NFL tracking, {d['steps']} steps at 10 kHz:",
            f"  stand-in   {d['ns_per_step']:8.1f} ns/step  real-time factor {d['realtime_factor']:.0f}x "
            f"(target >= {d['target_realtime_factor']:.0f}x)",
            f"  nominal    {d['nominal_ns_per_step']:8.1f} ns/step  (same run; stand-in costs "
            f"{d['cost_vs_nominal']:.2f}x the nominal loop)",
        ]
    )

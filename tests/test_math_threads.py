"""One math thread per process, where the server, the sweeps and the benchmark ask for it."""

import json
import os
import subprocess
import sys

CHECK = """
import json
import multiprocessing as mp
import threadpoolctl

def counts(_=None):
    import numpy, torch  # loaded in the child too, where it reads the environment
    return sorted({i["num_threads"] for i in threadpoolctl.threadpool_info()})

if __name__ == "__main__":
    before = counts()
    from stribeck.core.proc import one_math_thread
    one_math_thread()
    with mp.get_context("spawn").Pool(1) as pool:
        child = pool.apply(counts)
    import torch
    print(json.dumps({"before": before, "after": counts(), "torch": torch.get_num_threads(), "child": child}))
"""


def test_one_math_thread_holds_in_the_process_and_in_those_it_starts(tmp_path):
    """Started with the libraries' own counts (one per CPU), the process has one BLAS and one
    OpenMP thread afterwards, torch too, and so has a process it spawns."""
    script = tmp_path / "check.py"
    script.write_text(CHECK)
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    out = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-800:]
    got = json.loads(out.stdout)
    if os.cpu_count() > 1:
        assert max(got["before"]) > 1, got  # so the check could fail: the libraries began with more
    assert got["after"] == [1] and got["torch"] == 1 and got["child"] == [1], got

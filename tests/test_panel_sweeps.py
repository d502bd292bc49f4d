"""The Sweeps tab: a small sweep launched from the page runs on a local Dask cluster whose
workers run at nice 10, its progress and figure show, and its best point's gains load into
the live rig."""

from pathlib import Path

import httpx
from pagekit import T, open_page, until
from serverutil import app_of, running_server

from stribeck.bench.subprocess_server import free_port


def _nice(pid: int) -> set[int]:
    """The nice value of every thread of ``pid`` (field 19 of its stat)."""
    out = set()
    for t in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out.add(int((t / "stat").read_text().rsplit(")", 1)[1].split()[16]))
        except (OSError, ValueError, IndexError):
            continue
    return out


def test_a_sweep_from_the_panel_runs_below_the_loop_and_its_best_gains_load(browser, tmp_path):
    with running_server(tmp_path, panel_port=free_port()) as (base, server):
        jobs = app_of(server).state.panel.sweep_jobs
        page = open_page(browser, f"http://127.0.0.1:{app_of(server).state.panel.port}")
        page.get_by_role("tab", name="Sweeps").click()
        page.get_by_role("button", name="Run sweep").click()
        running = until(lambda: (j := jobs.latest()) and j["state"] in ("running", "done") and j, 180, "workers")
        assert running["example"] == "kv-quick" and running["worker_nice"], running
        seen = {pid: _nice(pid) for pid in running["worker_nice"]}
        assert all(v == {10} for v in seen.values() if v), seen  # every thread, where the worker still runs
        job = until(lambda: (j := jobs.latest())["state"] in ("done", "failed") and j, 180, "the sweep's end")
        assert job["state"] == "done" and job["done"] == job["total"] == 6 and job["failed"] == 0, job
        page.get_by_text("6 points in").wait_for(timeout=T)
        page.locator("img").last.wait_for(timeout=T)
        best = job["best"]
        assert set(best) == {"point", "gains.nfl.kv", "mean_rms_rps"}, best
        before = httpx.get(f"{base}/api/params").json()["gains"]["nfl"]["kv"]
        assert before != best["gains.nfl.kv"]
        page.get_by_role("button", name="Load the best point's gains into the rig").click()
        until(
            lambda: httpx.get(f"{base}/api/params").json()["gains"]["nfl"]["kv"] == best["gains.nfl.kv"],
            30,
            "the best kv in the rig",
        )
        assert Path(job["out"]).is_dir() and Path(job["figure"]).is_file()
        page.close()

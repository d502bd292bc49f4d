"""``stribeck gap-benchmark --scheduler ... | --workers N``: the withheld-effect benchmark's
cases (:func:`stribeck.core.diagnosis.benchmark.plan`) run as Dask tasks, one case each (a diagnosis
takes about 10 s), summarised by the same :func:`stribeck.core.diagnosis.benchmark.summarize` in the
plan's order: the same seed gives the same confusion matrix as the sequential run."""

from __future__ import annotations

from stribeck.core.diagnosis.benchmark import TUNING_SEED, plan, run_case, summarize
from stribeck.core.names import GAP_CASE_KINDS
from stribeck.core.sweep.engine import client_for
from stribeck.core.sweep.tasks import pin_threads


def _case(case: dict) -> dict:
    pin_threads()
    return run_case(case)


def run_cases(client, todo: list[dict], key: str = "gap", progress: bool = True) -> list[dict]:
    """The cases ``todo`` (of :func:`plan`) as one Dask task each; results in the plan's order."""
    from distributed import as_completed
    from tqdm import tqdm

    results: list[dict | None] = [None] * len(todo)
    futures = {client.submit(_case, c, key=f"{key}-{i:05d}", pure=False): i for i, c in enumerate(todo)}
    with tqdm(total=len(todo), desc="gap-benchmark", unit="case", disable=not progress) as bar:
        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
            bar.update(1)
    return results


def gap_benchmark_dask(
    seed: int = 1,
    cases: int = 2,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    probe: str = "gap-probe",
    kinds=GAP_CASE_KINDS,
) -> dict:
    todo = plan(seed, cases, probe=probe, kinds=kinds)
    with client_for(scheduler, workers) as client:
        n_workers = len(client.nthreads())
        results = run_cases(client, todo, key=f"gap-{seed}-{cases}", progress=progress)
    out = summarize(results)
    out["seed"], out["tuning_seed"], out["cases"] = seed, TUNING_SEED, results
    out["engine"] = {"scheduler": scheduler or "LocalCluster", "workers": n_workers}
    return out

"""The Sweeps tab: run an example sweep (``stribeck sweep --example NAME``) on a local Dask
cluster whose workers run below the loop (:mod:`stribeck.server.services.sweeps`), watch its progress, see its
heat map, and load the best point's gains into the live rig."""

from __future__ import annotations

import logging

from stribeck.core.errors import StribeckError
from stribeck.core.sweep.spec import example_names
from stribeck.server.services.sweeps import MAX_WORKERS, SweepJobs
from stribeck.server.state import LoopState
from stribeck.web.context import Ctx
from stribeck.web.inputs import NumberField
from stribeck.web.text import png_figure

log = logging.getLogger("stribeck.panel")


def gains_patch(best: dict) -> dict:
    """The best point's swept gains as a parameter patch (``gains.nfl.kv`` -> {"gains":
    {"nfl": {"kv": v}}}); what is not a gain (a payload, a seed) stays out of the live rig."""
    gains: dict = {}
    for path, v in best.items():
        parts = path.split(".")
        if len(parts) == 3 and parts[0] == "gains":
            gains.setdefault(parts[1], {})[parts[2]] = float(v)
    return {"gains": gains} if gains else {}


class SweepsTab:
    def __init__(self, ctx: Ctx, gui, jobs: SweepJobs) -> None:
        self.ctx, self.jobs = ctx, jobs
        gui.add_markdown(
            "A small sweep of the examples (`stribeck sweep --example NAME` prints each) on a Dask cluster "
            "of this machine, its workers at nice 10 below the loop. Larger ones: `stribeck sweep SPEC.toml`."
        )
        names = tuple(example_names())
        first = "kv-quick" if "kv-quick" in names else names[0]
        self.example = gui.add_dropdown("Example sweep", names, initial_value=first)
        self.workers = NumberField(gui, "Workers", MAX_WORKERS, lo=1, hi=MAX_WORKERS, integer=True)
        gui.add_button("Run sweep").on_click(self._on_run)
        self.bar = gui.add_progress_bar(0.0)
        self.status = gui.add_markdown("sweep: not run")
        self.load = gui.add_button("Load the best point's gains into the rig", disabled=True)
        self.load.on_click(self._on_load)
        self.figs = gui.add_folder("Sweep figure", visible=False)
        self._image = None
        self._shown: tuple | None = None
        self._job: dict | None = None

    def _on_run(self, e) -> None:
        if not self.ctx.allowed(e.client):
            return
        try:
            self._job = self.jobs.submit(self.example.value, int(self.workers.typed()))
        except (StribeckError, ValueError) as exc:
            self.ctx.notify(e.client, "Sweeps", str(exc))

    def _on_load(self, e) -> None:
        job = self.jobs.latest()
        patch = gains_patch((job or {}).get("best") or {})
        if not patch:
            self.ctx.notify(e.client, "Refused", "no best point with swept gains: run a sweep that sweeps gains first")
            return
        if self.ctx.patch(e.client, **patch) is not None:
            text = ", ".join(f"{c} {g} {v:g}" for c, d in patch["gains"].items() for g, v in d.items())
            self.ctx.notify(e.client, "Sweeps", f"loaded {text}", error=False)

    # --- the sync thread --------------------------------------------------------------------
    def sync(self, st: LoopState) -> None:
        job = self.jobs.latest()
        if job is None:
            return
        key = (job["id"], job["state"], job["done"], job["failed"])
        if key == self._shown:
            return
        self._shown = key
        total = max(1, job["total"])
        self.bar.value = 100.0 * job["done"] / total
        self.bar.animated = job["state"] in ("starting", "running")
        what = f"sweep **{job['example']}**"
        if job["state"] == "starting":
            self.status.content = f"{what}: starting {job['workers']} workers"
        elif job["state"] == "running":
            eta = "" if job["eta_s"] is None else f", about {job['eta_s']:.0f} s left"
            self.status.content = (
                f"{what}: {job['done']} of {job['total']} points done, {job['running']} running, "
                f"{job['failed']} failed{eta}"
            )
        elif job["state"] == "failed":
            self.status.content = f"{what} failed: {job['error']}"
        else:
            best = job["best"] or {}
            text = ", ".join(f"{k} {v:g}" for k, v in best.items() if isinstance(v, float | int) and k != "point")
            self.status.content = (
                f"{what}: {job['done']} points in {job['wall_s']:.0f} s, {job['failed']} failed; "
                f"best: {text or 'none'} (dataset `{job['out']}`)"
            )
            self.load.disabled = not gains_patch(best)
            self._show_figure(job["figure"])

    def _show_figure(self, path: str | None) -> None:
        if self._image is not None:
            self._image.remove()
            self._image = None
        self.figs.visible = False
        if path is None:
            return
        try:
            fig = png_figure(path, "heat map and lines")
        except (OSError, ValueError) as exc:
            log.info("sweep figure unavailable: %s", exc)
            return
        with self.figs:
            self._image = self.ctx.server.gui.add_html(fig)
        self.figs.visible = True

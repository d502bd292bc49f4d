"""The Diagnose tab: pick or upload a recording, run the gap diagnosis as a job of the
server's diagnosis service (the same jobs as ``/api/diagnoses``), and see its ranking, the
shares of the gap, the closed-loop check and the report's figures. The sync thread draws the
job's state; "Apply found effects" is the documented PATCH of the rig."""

from __future__ import annotations

import html
import logging
import re

from pydantic import ValidationError

from stribeck.core.errors import DataError, StribeckError
from stribeck.core.experiments.informed import informed_from_diagnosis
from stribeck.core.recording.store import DIAGNOSABLE_NAME, Store
from stribeck.server import commands as cm
from stribeck.server.messages import PlotSeries
from stribeck.server.services.diagnoses import Diagnoses
from stribeck.web.context import Ctx
from stribeck.web.inputs import Html
from stribeck.web.plots import set_data, time_plot
from stribeck.web.tabs.diagnose_view import found_effects, missing_md, ranking_html, summary_html, where_html
from stribeck.web.text import png_figure

log = logging.getLogger("stribeck.panel")
NONE = "(none)"


class DiagnoseTab:
    def __init__(self, ctx: Ctx, gui, jobs: Diagnoses) -> None:
        self.ctx, self.jobs, self.store = ctx, jobs, Store(ctx.recordings)
        gui.add_markdown(
            "Where does the simulation depart from a recording, and which unmodelled effect explains it? "
            "Recordings (.mcap, .csv, .mf4, .mat) from the recordings folder, or an uploaded one."
        )
        self.diag_list = gui.add_dropdown("Diagnose recording", (NONE,), initial_value=NONE)
        gui.add_button("Refresh recordings").on_click(lambda e: ctx.recordings_changed())
        upload = gui.add_upload_button(
            "Upload CSV, MCAP, MF4 or MAT", mime_type=".csv,.mcap,.mf4,.mat,text/csv", hint="at most 50 MB"
        )
        upload.on_upload(self._on_upload)
        gui.add_button("Run diagnosis").on_click(self._on_diagnose)
        self.bar = gui.add_progress_bar(0.0)
        self.status = gui.add_markdown("diagnosis: not run")
        self.summary = Html(gui, "")
        self.apply = gui.add_button("Apply found effects to the simulated rig", disabled=True)
        self.apply.on_click(self._on_apply)
        self.compensate = gui.add_button(
            "Compensate in the controller (nfl_informed) and track",
            disabled=True,
            hint="the NFL with a network re-trained on the recorded rig, J_hat and the feed-forward of what was found",
        )
        self.compensate.on_click(self._on_compensate)
        self.rank = Html(gui, "")
        self.where = Html(gui, "")
        self.missing = gui.add_markdown("")
        self.residual = time_plot(
            gui,
            "current residual (moving samples)",
            ["u - u_nominal [A]", "u - u_with_effects [A]"],
            ["#d62728", "#1f77b4"],
            1.8,
            width=1,
            visible=False,
        )
        self.loop = time_plot(
            gui,
            "closed loop: velocity",
            ["recording [rps]", "sim nominal [rps]", "sim with effects [rps]"],
            ["#333", "#d62728", "#1f77b4"],
            1.8,
            width=1,
            visible=False,
        )
        self.figs = gui.add_folder("Report figures", visible=False, expand_by_default=False)
        self._images: list = []
        self._job: int | None = None
        self._shown: tuple | None = None
        self._doc: dict | None = None
        ctx.on_recordings_changed(self.refresh)

    def refresh(self, select: str | None = None) -> None:
        names = self.store.names(DIAGNOSABLE_NAME, newest_first=True) or [NONE]
        keep = select if select in names else (self.diag_list.value if self.diag_list.value in names else names[0])
        self.diag_list.options = tuple(names)
        self.diag_list.value = keep

    def _on_upload(self, e) -> None:
        """An uploaded recording goes into the recordings folder under a safe name (never
        over an existing file) if it reads as one, and is selected."""
        if not self.ctx.allowed(e.client):
            return
        f = e.target.value
        try:
            name = self.store.save_upload(f.name, f.content)
        except (ValueError, DataError) as exc:
            self.ctx.notify(e.client, "Refused", str(exc))
            return
        self.ctx.recordings_changed(select=name)
        self.ctx.notify(e.client, "Diagnose", f"uploaded as {name}", error=False)

    def _on_diagnose(self, e) -> None:
        if not self.ctx.allowed(e.client):
            return
        running = self.jobs.get(self._job) if self._job is not None else None
        if running is not None and running["state"] in ("queued", "running"):
            self.ctx.notify(e.client, "Diagnose", "a diagnosis is already running; wait for it to finish", False)
            return
        try:
            path = self.store.path(self.diag_list.value, DIAGNOSABLE_NAME)
        except (ValueError, DataError):
            self.ctx.notify(e.client, "Diagnose", "choose a recording first (Refresh recordings)", error=False)
            return
        try:
            self._job = self.jobs.submit(path)["id"]
        except StribeckError as exc:
            self.ctx.notify(e.client, "Diagnose", str(exc))

    def _on_apply(self, e) -> None:
        effects = found_effects(self._doc)
        if not effects:
            self.ctx.notify(e.client, "Refused", "no effect found to apply: run a diagnosis first")
            return
        if self.ctx.patch(e.client, rig={"fidelity": "standin", "effects": effects}) is not None:
            self.ctx.notify(e.client, "Diagnose", "rig: stand-in with " + ", ".join(effects), error=False)

    def _on_compensate(self, e) -> None:
        """One click from "why does the rig disagree" to "the controller knows it": nfl_informed
        from this diagnosis (as POST /api/diagnoses/{id}/compensate), then Track with it."""
        if self._doc is None:
            self.ctx.notify(e.client, "Refused", "no diagnosis to compensate from: run one first")
            return
        if not self.ctx.allowed(e.client):
            return
        try:
            inf = self.ctx.offload(informed_from_diagnosis, self._doc)
            give, track = cm.compensation_commands(inf)
        except (StribeckError, ValidationError) as exc:
            self.ctx.notify(e.client, "Refused", f"no compensation from this diagnosis: {exc}")
            return
        if self.ctx.send(e.client, give) is None:
            return
        if self.ctx.send(e.client, track) is not None:
            fed = ", ".join(inf.effects) or "nothing found to feed forward"
            left = "".join(f"; {n} not compensated: {why}" for n, why in inf.not_compensated().items())
            self.ctx.notify(
                e.client, "Diagnose", f"tracking with nfl_informed (feed-forward: {fed}{left})", error=False
            )

    # --- the sync thread --------------------------------------------------------------------
    def sync(self, st: dict) -> None:
        if self._job is None:
            return
        job = self.jobs.get(self._job)
        if job is None:
            return
        key = (job["id"], job["state"], round(job["progress"], 3), job["step"])
        if key == self._shown:
            return
        self._shown = key
        name = job["recording"]
        self.bar.value = 100.0 * job["progress"]
        self.bar.animated = job["state"] in ("queued", "running")
        if job["state"] in ("queued", "running"):
            self.apply.disabled = self.compensate.disabled = True
            self.status.content = f"diagnosis of **{name}**: {job['step'] or job['state']} ({job['wall_s']:.0f} s)"
        elif job["state"] == "done":
            self._show(job)
        else:
            self.status.content = f"diagnosis of **{name}** {job['state']}: {job['error']}"

    def _show(self, job: dict) -> None:
        doc = self._doc = job["result"]
        self.apply.disabled = not found_effects(doc)
        self.compensate.disabled = False
        self.summary.content = summary_html(doc)
        self.rank.content = ranking_html(doc)
        self.where.content = where_html(doc)
        self.missing.content = missing_md(doc)
        self._plot(self.jobs.series(job["id"]) or PlotSeries())
        self._figures(job)
        top = doc.get("top_effect") or "none (the residual is noise)"
        self.status.content = (
            f"diagnosis of **{job['recording']}**: done in {job['wall_s']:.1f} s from the click "
            f"(the diagnosis itself {doc.get('elapsed_s') or 0.0:.1f} s; the rest starts its process)"
            f" - top effect: {top}"
        )

    def _plot(self, series: PlotSeries) -> None:
        residual, loop = series.residual, series.loop
        self.residual.visible = residual is not None
        if residual is not None:
            set_data(self.residual, residual)
        self.loop.visible = loop is not None
        if loop is not None:
            set_data(self.loop, loop)

    def _figures(self, job: dict) -> None:
        """The report's PNG figures in its order, with its captions, when it was written."""
        for h in self._images:
            h.remove()
        self._images = []
        self.figs.visible = False
        try:
            index = next((n for n in job["report"] if n.endswith(".html")), None)
            text = self.jobs.report_file(job["id"], index).read_text("utf-8") if index else ""
            found = re.findall(r'<img src="([A-Za-z0-9_.-]+\.png)" alt="([^"]*)"', text)
            found = found or [(n, n[:-4]) for n in job["report"] if n.endswith(".png")]
            images = []
            for n, alt in found[:8]:
                path = self.jobs.report_file(job["id"], n)
                if path is not None:
                    images.append(png_figure(path, html.unescape(alt)))
        except Exception as exc:  # not written, or failing: the uPlot figures stand
            log.info("report figures unavailable: %s", exc)
            return
        with self.figs:
            for fig in images:
                self._images.append(self.ctx.server.gui.add_html(fig))
        self.figs.visible = bool(self._images)

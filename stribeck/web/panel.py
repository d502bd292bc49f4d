"""The COCKPIT panel, built with viser, one module per part (as nerfstudio's viewer is): the
header (:mod:`stribeck.web.header`), the safety panel (:mod:`stribeck.web.safety`), the tabs
(:mod:`stribeck.web.tabs`: experiment, gains, network, trace, sets, diagnose, sweeps), the live
plots (:mod:`stribeck.web.liveplots`) and the 3-D rig (:mod:`stribeck.web.scene`). Each builds its
widgets from a shared :class:`stribeck.web.context.Ctx` and, where it shows live values, has a
``sync(state)``.

Threads: viser runs its own event loop thread and calls plain ``def`` callbacks on its
thread pool; callbacks only submit commands (see :mod:`stribeck.web.context`). One sync thread
(:meth:`Panel._sync`) reads the hub's snapshots and blocks and writes every widget that
shows server state; an update it makes fires the widget's callback with no client, which
the callbacks ignore. The GUI is shared by every browser, so a change made in one page
shows in all; with a token set, a browser must enter it before it may change anything.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

import viser

from stribeck.server.exposure import Tls
from stribeck.server.hub import Hub
from stribeck.server.realtime import name_thread
from stribeck.server.services.diagnoses import Diagnoses
from stribeck.server.services.sweeps import SweepJobs
from stribeck.web.browsers import limit_browsers
from stribeck.web.context import Ctx
from stribeck.web.header import Header
from stribeck.web.labels import name_inputs
from stribeck.web.liveplots import LivePlots
from stribeck.web.safety import SafetyPanel
from stribeck.web.scene import RigScene
from stribeck.web.style import install as install_style
from stribeck.web.tabs.diagnose import DiagnoseTab
from stribeck.web.tabs.experiment import ExperimentTab
from stribeck.web.tabs.gains import GainsTab
from stribeck.web.tabs.network import NetworkTab
from stribeck.web.tabs.sets import SetsTab
from stribeck.web.tabs.sweeps import SweepsTab
from stribeck.web.tabs.trace import TraceTab
from stribeck.web.tls import viser_tls

log = logging.getLogger("stribeck.panel")

MAIN_WIDTH_PX = 470
"""the control panel, docked right: the tabs fit one row"""
SYNC_HZ = 30.0
"""the displays follow the loop at this rate [Hz] (the plots at a lower one: stribeck.web.liveplots)"""
PLOT_BLOCKS = 1024
"""the newest blocks one sync reads at most: more than the live plots' window at x1 (1000 blocks
of 5 ms), so a sync thread that fell behind catches up in one step of bounded work"""
SCENE_EVERY = 3
"""the 3-D view moves at SYNC_HZ / SCENE_EVERY: every change re-renders it in every browser"""


class Panel:
    def __init__(
        self,
        submit,
        hub: Hub,
        *,
        host: str,
        port: int,
        token: str | None,
        recordings: Path,
        paramsets: Path,
        diagnoses: Diagnoses,
        rig,
        max_browsers: int = 8,
        animate: bool = True,
        tls: Tls | None = None,
    ) -> None:
        """``submit(command, source)`` is the loop thread's command path; ``rig`` its
        parameters (read only); at most ``max_browsers`` watch (see :mod:`stribeck.web.browsers`)."""
        self.hub = hub
        with viser_tls(tls.server_context() if tls else None):
            self.server = viser.ViserServer(host=host, port=port, label="stribeck", verbose=False)
        limit_browsers(self.server, max_browsers)
        self.server.gui.configure_theme(dark_mode=False, show_logo=False)
        name_inputs(self.server)
        self._stop = threading.Event()
        self.ctx = Ctx(
            self.server,
            submit,
            hub,
            token=token,
            recordings=recordings,
            paramsets=paramsets,
            dt_s=rig.dt_s,
            stop=self._stop,
        )
        self._band_rps = rig.karnopp_band_rps
        self._seq = hub.seq
        self._tick = 0
        self.scene = RigScene(self.server)
        gui = self.server.gui
        gui.main_panel.dock_right()
        gui.main_panel.set_width(MAIN_WIDTH_PX)
        install_style(gui, MAIN_WIDTH_PX)
        self.safety = SafetyPanel(self.ctx, gui)
        self.header = Header(self.ctx, gui)
        tabs = gui.add_tab_group()
        with tabs.add_tab("Experiment"):
            self.experiment = ExperimentTab(self.ctx, gui, animate=animate)
        with tabs.add_tab("Gains"):
            self.gains = GainsTab(self.ctx, gui)
        with tabs.add_tab("Network"):
            self.network = NetworkTab(self.ctx, gui)
        with tabs.add_tab("Trace"):
            self.trace = TraceTab(self.ctx, gui)
        with tabs.add_tab("Sets"):
            self.sets = SetsTab(self.ctx, gui)
        with tabs.add_tab("Diagnose"):
            self.diagnose = DiagnoseTab(self.ctx, gui, diagnoses)
        self.sweep_jobs = SweepJobs(Path(recordings).parent / "sweeps")
        with tabs.add_tab("Sweeps"):
            self.sweeps = SweepsTab(self.ctx, gui, self.sweep_jobs)
        self.plots = LivePlots(gui)
        self.ctx.recordings_changed()
        self._views = (
            self.safety,
            self.header,
            self.experiment,
            self.gains,
            self.network,
            self.trace,
            self.sets,
            self.diagnose,
            self.sweeps,
        )
        self._thread = threading.Thread(target=self._sync, name="stribeck-panel-sync", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return self.server.get_port()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.sweep_jobs.shutdown()
        self.ctx.close()
        self.server.stop()

    # --- sync: hub -> widgets (its own thread) ---------------------------------------------
    def _sync(self) -> None:
        name_thread("stribeck-sync")
        period = 1.0 / SYNC_HZ
        while not self._stop.is_set():
            t0 = time.perf_counter()
            try:
                self._sync_once()
            except Exception:  # a widget update must never kill the sync thread
                log.exception("panel sync")
            self._stop.wait(max(0.0, period - (time.perf_counter() - t0)))

    def _sync_once(self) -> None:
        st = self.hub.state()
        if st is None:
            return
        blocks, _ = self.hub.since(self._seq, newest=PLOT_BLOCKS)
        if blocks:
            self._seq = blocks[-1][0]
        self.header.browsers = len(self.server.get_clients())
        with self.server.atomic():
            for view in self._views:
                view.sync(st)
            self.plots.sync(st, blocks)
            self.scene.show_trip(bool(st.trip))
            sig = st.signals
            self._tick += 1
            if sig and self.experiment.animate.value and self._tick % SCENE_EVERY == 0:
                stuck = abs(sig.get("omega", 0.0)) < self._band_rps
                self.scene.update(sig.get("x", 0.0), sig.get("theta", 0.0), stuck)


def make_panel(lt, hub: Hub, cfg, diagnoses: Diagnoses) -> Panel:
    """The panel for a server of ``cfg`` (a ``stribeck.server.app.ServeConfig``) around the loop
    thread ``lt`` (only its ``submit`` and its rig's parameters are used)."""
    return Panel(
        lt.submit,
        hub,
        host=cfg.host,
        port=cfg.panel_port,
        token=cfg.token,
        recordings=cfg.recordings,
        paramsets=cfg.paramsets,
        diagnoses=diagnoses,
        rig=lt.rig,
        max_browsers=cfg.max_browsers,
        animate=cfg.animate,
        tls=cfg.tls,
    )

"""The Network tab: W1 with its pruning switches, W2, the weights to four significant
digits, and the friction curve of the weights in use with the identification's points
(Fig. 5). Each edit sends its one element, merged on the loop thread."""

from __future__ import annotations

import numpy as np
import viser.uplot as up

from stribeck.core.network.model import make_weights
from stribeck.server import commands as cm
from stribeck.server.state import LoopState
from stribeck.web.context import Ctx
from stribeck.web.inputs import Html
from stribeck.web.liveinput import LiveInput
from stribeck.web.plots import AXES, LIN, PADDING, friction_curve, set_data

NEURONS = ("Stribeck", "viscous", "sign")


def weights_html(net: dict) -> str:
    """The network's weights to 4 significant digits, pruned ones marked."""
    rows = "".join(
        f"<tr><td>{n}</td>"
        + "".join(
            f"<td style='text-align:right'>{net['W1'][i][j]:.4g}{'' if net['mask'][i][j] else ' (pruned)'}</td>"
            for j in range(2)
        )
        + f"<td style='text-align:right'>{net['W2'][i]:.4g}</td></tr>"
        for i, n in enumerate(NEURONS)
    )
    head = "<tr><th></th><th>W1 w_k [1/rps]</th><th>W1 w_k-1 [1/rps]</th><th>W2 [A]</th></tr>"
    return f"<table style='font-size:12px;border-spacing:8px 2px' data-display='weights'>{head}{rows}</table>"


class NetworkTab:
    def __init__(self, ctx: Ctx, gui) -> None:
        self.ctx = ctx
        self.w1: dict[tuple[int, int], tuple] = {}
        with gui.add_folder("W1 [1/rps] and pruning"):
            for i in range(3):
                for j in range(2):
                    on = gui.add_checkbox(f"{NEURONS[i]} <- {'w_k' if j == 0 else 'w_k-1'}", False)
                    on.on_update(lambda e, i=i, j=j, h=on: self._on_mask(e, i, j, h))
                    self.w1[i, j] = (on, self._weight_input(gui, f"W1[{i}][{j}]", "W1", i, j, cm.W1_LIMIT))
        with gui.add_folder("W2 [A]"):
            self.w2 = [self._weight_input(gui, f"W2[{i}] ({NEURONS[i]})", "W2", i, None, cm.W2_LIMIT) for i in range(3)]
        self.weights = Html(gui, "")
        self.curve = gui.add_uplot(
            (np.zeros(0), np.zeros(0), np.zeros(0)),
            (
                up.Series(label="omega [rps]"),
                up.Series(label="F_hat [A]", stroke="#1f77b4", width=2),
                up.Series(label="identification [A]", stroke="#000", width=0, points={"show": True, "size": 5}),
            ),
            title="friction curve F_hat(omega) (Fig. 5)",
            aspect=1.4,
            scales=LIN,
            axes=AXES,
            padding=PADDING,
        )
        self._curve_key = None
        self._mask_shown: dict = {}

    def _weight_input(self, gui, label: str, which: str, row: int, col: int | None, limit: float) -> LiveInput:
        return LiveInput(
            gui,
            label,
            lo=-limit,
            hi=limit,
            step=1e-4,
            submit=lambda client, v: self._send_element(client, which, row, col, v),
        )

    def _on_mask(self, e, i: int, j: int, handle) -> None:
        if e.client is None:  # the sync thread showing the server's mask
            return
        net = self.ctx.current("network")
        if net is None or bool(net["mask"][i][j]) == handle.value:
            return
        item = {"which": "mask", "row": i, "col": j, "value": int(handle.value)}
        self.ctx.patch(e.client, network={"items": [item]})

    def _send_element(self, client, which: str, row: int, col: int | None, v: float) -> str | None:
        """One element, merged on the loop thread (never a whole matrix from a snapshot: two
        quick edits would lose one)."""
        mask = (self.ctx.current("network") or {}).get("mask")
        if which == "W1" and mask is not None and not mask[row][col]:
            switch = f"{NEURONS[row]} <- {'w_k' if col == 0 else 'w_k-1'}"
            return f"W1[{row}][{col}] is pruned (the network zeroes it): switch '{switch}' on first"
        return self.ctx.patch_error(client, network={"items": [{"which": which, "row": row, "col": col, "value": v}]})

    def sync(self, st: LoopState) -> None:
        net = (st.params or {}).get("network")
        if not net:
            return
        for (i, j), (on, val) in self.w1.items():
            if self._mask_shown.get((i, j)) != net["mask"][i][j]:
                self._mask_shown[i, j] = net["mask"][i][j]
                on.value = bool(net["mask"][i][j])
            val.show(net["W1"][i][j])
        for i, val in enumerate(self.w2):
            val.show(net["W2"][i])
        ident = self.ctx.hub.artifact("identification")
        key = (id(ident), str(net))
        if key != self._curve_key:
            self._curve_key = key
            w = make_weights(net["W1"], net["W2"], net["mask"])
            pts = (ident.omega_rps, ident.current_A) if ident is not None else (None, None)
            set_data(self.curve, friction_curve(w, *pts))
            self.weights.content = weights_html(net)

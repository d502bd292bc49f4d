"""The Sets tab: save the live settings under a name, load a set, compare one with the
live settings (the comparison follows the live settings until another is asked for)."""

from __future__ import annotations

from pydantic import ValidationError

from stribeck.core.errors import DataError
from stribeck.server.services.paramsets import diff
from stribeck.server.state import LoopState
from stribeck.web.context import Ctx


class SetsTab:
    def __init__(self, ctx: Ctx, gui) -> None:
        self.ctx = ctx
        names = tuple(s["name"] for s in ctx.sets.list())
        self.set_list = gui.add_dropdown("Parameter set", names, initial_value="paper-sim")
        self.set_name = gui.add_text("Save as", "my-set")
        gui.add_button("Save current").on_click(self._on_save)
        gui.add_button("Load").on_click(lambda e: ctx.load_set(e.client, self.set_list.value))
        gui.add_button("Compare with current").on_click(self._on_compare)
        self.set_diff = gui.add_markdown("")
        self._compared: str | None = None
        self._compared_against: dict | None = None

    def _on_save(self, e) -> None:
        if not self.ctx.allowed(e.client):
            return
        try:
            self.ctx.sets.save(self.set_name.value, self.ctx.state().params)
        except (DataError, ValidationError) as exc:
            self.ctx.notify(e.client, "Sets", str(exc))
            return
        self.set_list.options = tuple(s["name"] for s in self.ctx.sets.list())
        self.set_list.value = self.set_name.value

    def _on_compare(self, e) -> None:
        self._compared = self.set_list.value
        self._show_diff(self.ctx.state().params)

    def _show_diff(self, params: dict) -> None:
        self._compared_against = params
        try:
            d = diff(params, self.ctx.sets.get(self._compared))
        except (KeyError, DataError, ValidationError) as exc:
            self.set_diff.content = f"cannot compare: {exc}"
            return
        rows = "\n".join(f"| {x['field']} | {x['current']} | {x['other']} |" for x in d)
        self.set_diff.content = (
            f"| field | current | {self._compared} |\n|---|---|---|\n{rows}"
            if d
            else f"no difference from {self._compared}"
        )

    def sync(self, st: LoopState) -> None:
        """A shown comparison follows the live settings (after a Load, a typed gain)."""
        params = st.params
        if self._compared is not None and params and params != self._compared_against:
            self._show_diff(params)

"""The panel's page-wide CSS, in one place. viser renders an HTML element's content as
markup, so a ``<style>`` in one applies to the whole page, late joiners included."""

from __future__ import annotations

CSS = """<style>
/* the safety panel docks above the control panel: its cell is as high as its content
   (its scroll area has no height of its own to give), not the half of the column a split
   gets, and the control panel takes the rest */
[data-dock-scroll] > div:has([data-panel='safety']) { flex: 0 0 var(--stribeck-safety-height) !important; }
[data-dock-scroll] > div:has([data-display='trip']) { flex-basis: var(--stribeck-safety-trip-height) !important; }
[data-dock-scroll]:has([data-panel='safety']) > div:not(:has([data-panel='safety'])):not([data-dock-divider]) {
  flex-grow: 1 !important;
}

/* viser's notice of a software renderer covered the panels' headers on every load; the
   Animate 3-D view checkbox says what a machine without a GPU should do */
#webgl-software-rendering { display: none !important; }

/* an input's hint (viser's tooltips 15rem wide) sits left of the control panel, not over
   the rows and tabs above the field */
.mantine-Tooltip-tooltip[style*="width: 15rem"] {
  left: auto !important; right: calc(var(--stribeck-main-width) + 12px) !important;
}
.mantine-Tooltip-tooltip[style*="width: 15rem"] .mantine-Tooltip-arrow { display: none; }

/* a slider's own number box drops a typed "." and clamps on blur: the text field above it
   takes typed values (stribeck.web.inputs) */
.mantine-Flex-root > .mantine-Slider-root ~ * { display: none !important; }

/* a button clicked with the mouse keeps the focus: no ring then, only for the keyboard */
button:focus:not(:focus-visible) { outline: none; box-shadow: none; }

/* a plot's title starts the row of its legend, under the canvas, in the panel's text
   size: a row less per plot, and four live plots fit a 720 px high window */
.uplot { display: flex; flex-wrap: wrap; align-items: baseline; column-gap: 8px; }
.uplot > .u-wrap { order: 1; flex: 0 0 100%; }
.uplot > .u-title { order: 2; font-size: 12px; line-height: 18px; padding: 0 0 0 8px; }
.uplot > .u-legend { order: 3; margin: 0; font-size: 12px; line-height: 1.2; }
.uplot .u-legend .u-series > * { padding: 1px 3px; }
</style>"""

SAFETY_HEIGHT_PX = 120
"""the safety panel's cell: its tab strip, STOP and the 'no trip' line"""
SAFETY_TRIP_HEIGHT_PX = 200
"""the same with a trip: a banner of up to four lines at the control panel's width, and
Acknowledge"""


def install(gui, main_width_px: int) -> None:
    """The CSS for every page of this GUI; ``main_width_px`` the control panel's width."""
    sizes = (
        f"--stribeck-main-width: {main_width_px}px; --stribeck-safety-height: {SAFETY_HEIGHT_PX}px;"
        f" --stribeck-safety-trip-height: {SAFETY_TRIP_HEIGHT_PX}px;"
    )
    gui.add_html(CSS + f"<style>:root {{ {sizes} }}</style>")

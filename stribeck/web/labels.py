"""What the panel adds to viser's page script, once per server: each input's accessible name.

viser labels an input with a ``<label for=uuid>`` whose target only its number box carries,
so a text field, a dropdown or a slider has no accessible name: the script names each input
after the label of its row (a slider without a label of its own after the field above it).
"""

from __future__ import annotations

import viser
from viser import _messages

NAME_INPUTS_JS = """
(() => {
  const name = () => {
    let last = '';
    for (const label of document.querySelectorAll('label[for]')) {
      const own = label.textContent.trim();
      const text = own || (last && last + ' track');
      last = own || last;
      let row = label;
      for (let i = 0; i < 4 && row; i++) {
        row = row.parentElement;
        const input = row && row.querySelector('input:not([type=hidden]), textarea, [role=slider]');
        if (input) {
          if (text && input.getAttribute('aria-label') !== text) input.setAttribute('aria-label', text);
          break;
        }
      }
    }
  };
  let queued = false;
  new MutationObserver(() => {
    if (!queued) { queued = true; setTimeout(() => { queued = false; name(); }, 200); }
  }).observe(document.body, { childList: true, subtree: true });
  name();
})();
"""


def name_inputs(server: viser.ViserServer) -> None:
    """Name the inputs of every page this server serves, late joiners included (viser
    replays the script, as it does for its own plotly loader)."""
    server._websock_server.queue_message(_messages.RunJavascriptMessage(source=NAME_INPUTS_JS))

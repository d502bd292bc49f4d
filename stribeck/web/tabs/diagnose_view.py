"""The Diagnose tab's result view: a diagnosis document (as ``/api/diagnoses/{id}`` gives it)
drawn as the panel's HTML and markdown, and the found effects "Apply" sets on the rig."""

from __future__ import annotations

import html
import math

from stribeck.core.experiments.informed import FEED_FORWARD, not_compensated
from stribeck.web.text import md, num, table_html


def found_effects(doc: dict | None) -> dict[str, dict]:
    """The found effects as one rig patch: each one's catalogue effect from the diagnosis's
    ``found_effects`` (an effect no catalogue effect stands for is left out, and says so there)."""
    return {e["name"]: dict(e["rig_effect"]) for e in (doc or {}).get("found_effects") or [] if e.get("rig_effect")}


def found_html(doc: dict) -> str:
    """The found effects, in the order found: their fitted parameters, what each closes once
    added, and what "Apply" and "Compensate" do with each (the reasons below the table, which
    must fit the control panel's width)."""
    found = doc.get("found_effects") or []
    if not found:
        return ""
    rows = [
        (
            e["name"],
            ", ".join(f"{k}={num(v) if isinstance(v, float) else v}" for k, v in (e.get("params") or {}).items()),
            num(e.get("heldout_shrink"), floor=-10.0),
            "yes" if e.get("rig_effect") else "no",
            "yes" if e["name"] in FEED_FORWARD else "no",
        )
        for e in found
    ]
    why = not_compensated(e["name"] for e in found if e["name"] not in FEED_FORWARD)
    left = [f"{n}: {w}" for n, w in why.items()]
    note = f"<p style='font-size:12px'>Not compensated: {html.escape('; '.join(left))}.</p>" if left else ""
    head = "<p><b>Found effects</b> (shrink: of the held-out gap, once this one is added)</p>"
    return head + table_html(("effect", "fitted", "shrink", "applied", "fed forward"), rows, numeric=(2,)) + note


def summary_html(doc: dict) -> str:
    g, cl = doc["gap"], doc.get("closed_loop")
    rows = [
        ("datasheet model", num(g.get("datasheet"))),
        ("re-identified (before)", num(g.get("before"))),
        ("with the found effect(s) (after)", num(g.get("after"))),
        ("unexplained (after / before)", num(g.get("unexplained"))),
        (
            "closed-loop velocity NRMSE",
            f"{num(cl.get('nrmse_before'))} -> {num(cl.get('nrmse_after'))}"
            if cl
            else "- (no protocol in the recording)",
        ),
    ]
    note = ""
    if (g.get("before") or 0) > (g.get("datasheet") or math.inf):
        note = (
            "<p style='font-size:12px'>The re-identified model does worse than the datasheet on the held-out "
            "samples: it was fitted on the other segments, and what it learnt there does not carry over. "
            "The friction differs between segments (with position, time or direction): an effect the "
            "nominal model lacks, not a wrong datasheet.</p>"
        )
    top = doc.get("top_effect") or "none (the residual is noise)"
    head = f"top effect: {html.escape(top)}" + (
        f" - found: {html.escape(', '.join(doc['found']))}" if doc.get("found") else ""
    )
    if (doc.get("verdict") or {}).get("text"):  # the verdict first
        head = html.escape(doc["verdict"]["text"]) + "<br>" + head
    gap = table_html(("gap: " + g.get("metric", ""), "value"), rows, numeric=(1,))
    return f"<p><b>{head}</b></p>" + found_html(doc) + gap + note


def ranking_html(doc: dict) -> str:
    rows = [
        (
            x["name"],
            x.get("channel") or "-",
            num(x.get("score")),
            num(x.get("heldout_shrink"), floor=-10.0),
            num(x.get("heldout_shrink_held"), floor=-10.0),
            "yes" if x.get("significant") else "no",
        )
        for x in doc.get("effects", [])
    ]
    return (
        "<p><b>Ranking</b> (shrink: share of the held-out gap the effect closes; held: the same against"
        " the refit held within 5 % of the datasheet)</p>"
        + table_html(("effect", "channel", "score", "shrink", "held", "significant"), rows, numeric=(2, 3, 4))
    )


def where_html(doc: dict) -> str:
    rows = [
        (
            x.get("where") or "-",
            x.get("kind") or "-",
            num(x.get("share")),
            "#" * max(0, min(10, round(10 * float(x.get("share") or 0.0)))),
        )
        for x in doc.get("locations", [])
    ]
    if not rows:
        return ""
    return "<p><b>Where the gap lies</b> (share of the re-identified model's residual)</p>" + table_html(
        ("where", "kind", "share", ""), rows, numeric=(2,)
    )


def missing_md(doc: dict) -> str:
    """What this recording cannot say: the effects it does not excite, and those it cannot tell
    from a found one."""
    missing = doc.get("not_excited") or []
    text = "every catalogued effect is excited by this recording"
    if missing:
        text = "**Not revealed by this recording**\n\n" + "\n".join(
            f"- {md(x['name'])}: {md(x['why'])}" for x in missing
        )
    groups = doc.get("inseparable") or []
    if groups:
        text += "\n\n**Not told apart on this recording**\n\n" + "\n".join(f"- {md(g['reason'])}" for g in groups)
    return text

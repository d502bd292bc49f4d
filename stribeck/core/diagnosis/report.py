"""The diagnosis as text (a table on stdout) and as a report folder (PNG figures and an
index.html)."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from stribeck.core.diagnosis.data import METRIC_LOWPASS_HZ
from stribeck.core.diagnosis.result import Series


def _f(v, fmt="{:.3g}"):
    return "-" if v is None else fmt.format(v)


def format_diagnosis(d: dict) -> str:
    if "validation" in d or "reference_figures" in d:  # a real data set through its adapter
        return _format_adapter(d)
    g = d["gap"]
    lines = [*_verdict_lines(d)]
    lines += [
        f"recording: {d['recording']['samples']} samples, {d['recording']['duration_s']:.1f} s at "
        f"{d['recording']['rate_hz']:.0f} Hz, protocol {d['recording']['protocol'] or '-'}",
        f"gap (MS of u - u_hat low-passed at {METRIC_LOWPASS_HZ:g} Hz, held-out, moving samples) [A^2]: "
        f"datasheet {_f(g['datasheet'])}, "
        f"re-identified {_f(g['before'])}, with the effect(s) {_f(g['after'])}; "
        f"unexplained {_f(g['unexplained'], '{:.3f}')}",
        f"top effect: {d['top_effect'] or 'none (the residual is noise)'}"
        + (f"; found: {', '.join(d['found'])}" if d["found"] else ""),
        "",
        f"{'effect':20s} {'channel':8s} {'score':>7s} {'shrink':>7s} {'held':>7s} {'signif.':>8s}  params",
    ]
    for e in d["effects"]:
        ps = ", ".join(f"{k}={_f(v) if isinstance(v, float) else v}" for k, v in e["params"].items())
        held = e.get("heldout_shrink_held")
        lines.append(
            f"{e['name']:20s} {e['channel']:8s} {e['score']:7.3f} {e['heldout_shrink']:7.3f} "
            f"{'-' if held is None else format(held, '7.3f'):>7s} {'yes' if e['significant'] else 'no':>8s}  {ps}"
        )
    lines.append("  (shrink: against the re-identified model; held: against the refit held within 5 % of the sheet)")
    lines += ["", "where the gap lies (share of the re-identified model's residual):"]
    lines += [f"  {x['where']:30s} {x['share']:.3f}" for x in d["locations"]]
    if d["not_excited"]:
        lines += ["", "not revealed by this recording:"]
        lines += [f"  {x['name']}: {x['why']}" for x in d["not_excited"]]
    if d.get("inseparable"):
        lines += ["", "not told apart on this recording:"]
        lines += [f"  {g['reason']}" for g in d["inseparable"]]
    cl = d.get("closed_loop")
    if cl:
        lines += [
            "",
            f"closed loop ({cl['protocol']}): velocity NRMSE {cl['nrmse_before']:.3f} -> {cl['nrmse_after']:.3f}",
        ]
    lines.append(f"elapsed {d['elapsed_s']:.1f} s")
    return "\n".join(lines)


def _verdict_lines(d: dict) -> list[str]:
    """The verdict first ('explained by X (N %)', 'explained in part by X ...; the rest is not in
    the catalogue: ...' or 'not in the catalogue: the remainder is ...'),
    why, and what the refit moved; empty for a document without one."""
    v = d.get("verdict")
    if not v:
        return []
    out = [f"verdict: {v['text']}"]
    out += [f"  because {w}" for w in v.get("why") or []]
    rem = d.get("remainder") or {}
    if v.get("outside_catalogue") and rem.get("terms"):
        out.append(f"  remainder, against {rem.get('against')}: held-out shrink {rem['heldout_shrink']:.2f}")
        out += [f"    {t['term']:28s} {t['text']} (shrink {t['heldout_shrink']:.2f})" for t in rem["terms"]]
    for e in d.get("effects") or []:
        if e.get("note"):
            out.append(f"  {e['name']}: {e['note']}")
    return [*out, ""]


def _format_adapter(d: dict) -> str:
    n = d["nominal"]
    lines = [f"{k}: {v}" for k, v in n.items() if not isinstance(v, dict)]
    if "validation" in d:
        v = d["validation"]
        lines.append(
            f"validation force error: before {v['force_error_before']:.4f}, after {v['force_error_after']:.4f}"
        )
    lines.append(f"top effect: {d.get('top_effect')}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# the report folder: PNG figures (matplotlib's Agg canvas, no display) and a static index.html

BEFORE, AFTER = "tab:red", "tab:blue"
MAX_POINTS = 20_000
"""scatter plots draw at most this many samples (evenly thinned)"""
ZOOM_S = 3.0


def _figure(rows=1, h=4.0):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, h * rows), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, [fig.add_subplot(rows, 1, k + 1) for k in range(rows)]


def _thin(idx: np.ndarray) -> np.ndarray:
    return idx[:: max(1, len(idx) // MAX_POINTS)]


def _residual_scatter(s, ax, x, xlabel):
    sel = _thin(np.flatnonzero(s.moving & ~s.fit))
    for key, c, lab in (("u_nominal", BEFORE, "u - u_nominal"), ("u_after", AFTER, "u - u_after")):
        ax.scatter(x[sel], (s.u - getattr(s, key))[sel], s=2, alpha=0.15, color=c, lw=0, label=lab, rasterized=True)
    ax.set(xlabel=xlabel, ylabel="current residual [A]")
    ax.legend(markerscale=6, loc="upper right")


def _zoom(t: np.ndarray, score: np.ndarray) -> slice:
    """The ZOOM_S window where ``score`` (>= 0) sums largest."""
    dt = float(np.median(np.diff(t)))
    m = min(len(t), max(2, round(ZOOM_S / dt)))
    c = np.concatenate([[0.0], np.cumsum(score)])
    k = int(np.argmax(c[m:] - c[:-m]))
    return slice(k, k + m)


def _fig_velocity(s, ax):
    _residual_scatter(s, ax, s.omega, "velocity omega [rps]")
    ax.set_title("Current residual against velocity (held-out, moving samples)")


def _fig_position(s, ax):
    from stribeck.core.diagnosis.data import TRAVEL_M_PER_REV

    if s.x is not None:
        x, what = s.x, "carriage position x [m]"
    elif s.theta is not None:
        x, what = s.theta * TRAVEL_M_PER_REV, f"position theta * {TRAVEL_M_PER_REV:.6f} m/rev [m]"
    else:
        return False
    _residual_scatter(s, ax, x, what)
    ax.set_title("Current residual against position")


def _fig_phase(s, ax):
    if s.theta is None:
        return False
    _residual_scatter(s, ax, np.mod(s.theta, 1.0), "motor-angle phase theta mod 1 [rev]")
    ax.set_title("Current residual against motor-angle phase")


def _fig_spectrum(s, ax):
    from scipy.signal import welch

    fs = 1.0 / float(np.median(np.diff(s.t)))
    n = min(len(s.t), 8192)
    for key, c, lab in (("u_nominal", BEFORE, "u - u_nominal"), ("u_after", AFTER, "u - u_after")):
        f, p = welch(np.where(s.moving, s.u - getattr(s, key), 0.0), fs=fs, nperseg=n)
        ax.loglog(f[1:], p[1:], color=c, lw=0.8, label=lab)
    ax.set(xlabel="frequency [Hz]", ylabel="PSD [A^2/Hz]", title="Residual spectrum (Welch, standstill zeroed)")
    ax.legend()


def _fig_time(s, axes):
    t, m = s.t, s.moving
    r0, r1 = (np.where(m, s.u - getattr(s, k), np.nan) for k in ("u_nominal", "u_after"))  # standstill blanked
    z = _zoom(t, np.where(m & ~s.fit, r0, 0.0) ** 2)
    for ax, sl, what in ((axes[0], slice(None), "whole run"), (axes[1], z, f"{ZOOM_S:g} s of the largest residual")):
        ax.plot(t[sl], r0[sl], color=BEFORE, lw=0.5, label="u - u_nominal")
        ax.plot(t[sl], r1[sl], color=AFTER, lw=0.5, label="u - u_after")
        held = np.where(~s.fit[sl], 1.0, np.nan)
        ax.fill_between(t[sl], 0, held, transform=ax.get_xaxis_transform(), color="0.9", lw=0, label="held out")
        ax.set(xlabel="time t [s]", ylabel="current residual [A]")
        ax.set_title(f"Residual over time (moving samples), before/after: {what}")
        ax.legend(loc="upper right")


def _fig_closed_loop(s, axes, cl):
    if s.omega_sim_before is None or s.omega_sim_after is None:
        return False
    n = min(len(s.t), len(s.omega_sim_before), len(s.omega_sim_after))
    t, w, wb, wa = s.t[:n], s.omega[:n], s.omega_sim_before[:n], s.omega_sim_after[:n]
    z = _zoom(t, (w - wb) ** 2)
    nr = f" (NRMSE {cl['nrmse_before']:.3f} -> {cl['nrmse_after']:.3f})" if cl and "nrmse_before" in cl else ""
    for ax, sl, what in ((axes[0], slice(None), "whole run"), (axes[1], z, f"{ZOOM_S:g} s of the largest error")):
        ax.plot(t[sl], w[sl], color="0.6", lw=2.5, label="measured omega")
        ax.plot(t[sl], wb[sl], color=BEFORE, lw=0.7, label="simulated, nominal")
        ax.plot(t[sl], wa[sl], color=AFTER, lw=0.7, label="simulated, with the effect(s)")
        ax.set(xlabel="time t [s]", ylabel="velocity [rps]", title=f"Closed-loop velocity, {what}{nr}")
        ax.legend(loc="upper right")


def _fig_gap_map(doc, axes):
    rows = doc.get("location_map") or []
    if not rows:
        return False
    ax = axes[0]
    top = {(e["kind"], e["where"]) for e in doc.get("locations") or []}
    y = np.arange(len(rows))[::-1]
    hi = [(e["kind"], e["where"]) in top for e in rows]
    ax.barh(y + 0.2, [e["share"] for e in rows], 0.4, color=[BEFORE if h else "tab:gray" for h in hi], label="share")
    ax.barh(y - 0.2, [e["fraction"] for e in rows], 0.4, color="tab:olive", alpha=0.6, label="fraction of samples")
    ax.set_yticks(y, [f"{e['kind']}: {e['where']}" for e in rows], fontsize=7)
    for lab, h in zip(ax.get_yticklabels(), hi, strict=True):
        lab.set_fontweight("bold" if h else "normal")
    for k in range(1, len(rows)):  # a line between kinds
        if rows[k]["kind"] != rows[k - 1]["kind"]:
            ax.axhline(y[k] + 0.5, color="0.7", lw=0.5)
    ax.set(xlabel="fraction (0-1)", ylim=(-0.7, len(rows) - 0.3))
    ax.set_title("Gap map: share of the residual vs share of the samples (top locations in red)")
    ax.legend(loc="lower right")


def _fig_adapter_scores(doc, axes):
    eff = doc.get("effects") or []
    if not eff:
        return False
    ax, y = axes[0], np.arange(len(eff))[::-1]
    for off, key, c in ((0.2, "estimation_shrink", "tab:gray"), (-0.2, "heldout_shrink", AFTER)):
        v = [np.nan if e.get(key) is None else e[key] for e in eff]
        ax.barh(y + off, v, 0.4, color=c, label=key)
    ax.set_yticks(y, [e["name"] for e in eff])
    ax.axvline(0, color="0.5", lw=0.5)
    ax.set(xlabel="shrink of the force error's mean square (fraction)", title="Candidate effects on EMPS")
    ax.legend(loc="lower right")


def _save(folder: Path, name: str, draw, rows=1, h=4.0) -> str | None:
    fig, axes = _figure(rows, h)
    if draw(axes[0] if rows == 1 else axes) is False:
        return None
    fig.savefig(folder / f"{name}.png", dpi=90)
    return name


def _v(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}={_v(x)}" for k, x in v.items()) or "-"
    if isinstance(v, (list, tuple)):
        return ", ".join(_v(x) for x in v) or "-"
    return "-" if v is None else str(v)


def _table(rows: list[dict], cols: list[str]) -> str:
    if not rows:
        return "<p>none</p>"
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_v(r.get(c)))}</td>" for c in cols) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _kv(d: dict | None) -> str:
    """A key/value table; nested dicts one level deep as dotted keys."""
    rows = []
    for k, v in (d or {}).items():
        sub = v.items() if isinstance(v, dict) and v else [(None, v)]
        rows += [{"key": k if j is None else f"{k}.{j}", "value": x} for j, x in sub]
    return _table(rows, ["key", "value"])


def _params(e: dict) -> dict:
    return {**e, "params": _v(e.get("params") or {})}


def _sections(doc: dict) -> list[tuple[str, str]]:
    if "validation" in doc or "reference_figures" in doc:  # a real data set through its adapter
        cols = ["name", "score", "heldout_shrink", "estimation_shrink", "significant", "description", "params"]
        ref = doc.get("reference_figures") or {}
        out = [("Data set", _kv({k: doc.get(k) for k in ("dataset", "top_effect", "score", "significance")}))]
        out.append(("Ranking of the candidate effects", _table([_params(e) for e in doc["effects"]], cols)))
        out.append(("Reference model, refitted", _kv(doc.get("nominal"))))
        out.append(("Validation", _kv(doc.get("validation"))))
        return [*out, ("Published reference figures", _kv(ref))]
    cols = ["name", "channel", "score", "heldout_shrink", "heldout_shrink_held", "significant", "params"]
    n = doc.get("nominal") or {}
    nominal = [{"": k, **(n.get(k) or {})} for k in ("datasheet", "refit")]
    v = doc.get("verdict")
    head = []
    if v:
        rem = doc.get("remainder") or {}
        verdict = f"<p><b>{html.escape(v['text'])}</b></p>" + "".join(
            f"<p>because {html.escape(w)}</p>" for w in v.get("why") or []
        )
        if rem.get("terms"):
            verdict += _table(rem["terms"], ["term", "variable", "text", "heldout_shrink"])
        head = [("Verdict", verdict)]
    return [
        *head,
        ("Recording", _kv(doc.get("recording"))),
        ("Gap", _kv({**(doc.get("gap") or {}), "top_effect": doc.get("top_effect"), "found": doc.get("found")})),
        ("Ranking of the candidate effects", _table([_params(e) for e in doc.get("effects") or []], cols)),
        ("Where the gap lies (top locations)", _table(doc.get("locations") or [], ["kind", "where", "share"])),
        ("Not revealed by this recording", _table(doc.get("not_excited") or [], ["name", "why"])),
        ("Not told apart on this recording", _table(_alike_rows(doc), ["found", "alike", "r", "alone_shrink"])),
        ("Nominal model: datasheet and refit", _table(nominal, ["", *(n.get("refit") or {})])),
        ("Closed loop", _kv(doc.get("closed_loop")) if doc.get("closed_loop") else "<p>no protocol: not checked</p>"),
    ]


def _alike_rows(doc: dict) -> list[dict]:
    """A row per candidate the recording cannot tell from a found effect (the JSON's inseparable)."""
    return [
        {"found": g["found"], "alike": m["name"], "r": m["r"], "alone_shrink": m["heldout_shrink"]}
        for g in doc.get("inseparable") or []
        for m in g["alike"]
    ]


CSS = "body{font-family:sans-serif;margin:2em;max-width:1100px}table{border-collapse:collapse;margin:.5em 0}"
CSS += "td,th{border:1px solid #bbb;padding:2px 6px;font-size:13px;text-align:left}img{max-width:100%;display:block}"


def write_report(d: dict, series: Series | None, folder) -> Path:
    """PNG figures and an index.html showing them with the diagnosis' tables; returns the index."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    figs: list[tuple[str | None, str]] = []
    if series is not None:
        s = series
        figs += [
            (_save(folder, "residual_velocity", lambda ax: _fig_velocity(s, ax)), "residual against velocity"),
            (_save(folder, "residual_position", lambda ax: _fig_position(s, ax)), "residual against position"),
            (_save(folder, "residual_phase", lambda ax: _fig_phase(s, ax)), "residual against motor-angle phase"),
            (_save(folder, "residual_spectrum", lambda ax: _fig_spectrum(s, ax)), "residual spectrum"),
        ]
    h = 0.16 * len(d.get("location_map") or []) + 1.5
    figs.append((_save(folder, "gap_map", lambda ax: _fig_gap_map(d, [ax]), h=h), "gap map"))
    if series is not None:
        figs.append((_save(folder, "residual_time", lambda ax: _fig_time(series, ax), rows=2), "residual over time"))
        cl = d.get("closed_loop")
        figs.append((_save(folder, "closed_loop", lambda ax: _fig_closed_loop(series, ax, cl), rows=2), "closed loop"))
    if "validation" in d or "reference_figures" in d:
        figs.append((_save(folder, "effect_scores", lambda ax: _fig_adapter_scores(d, [ax])), "effect scores"))
    parts = [f"<h2>{html.escape(t)}</h2>{body}" for t, body in _sections(d)]
    parts += [f'<h2>{html.escape(alt)}</h2><img src="{n}.png" alt="{html.escape(alt)}">' for n, alt in figs if n]
    title = "stribeck diagnosis" + (f": {d['dataset']}" if d.get("dataset") else "")
    page = (
        f'<!DOCTYPE html>\n<html><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
        f"<style>{CSS}</style></head><body><h1>{html.escape(title)}</h1>\n" + "\n".join(parts) + "\n</body></html>\n"
    )
    index = folder / "index.html"
    index.write_text(page, encoding="utf-8")
    return index

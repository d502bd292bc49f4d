"""Numbers and tables for reading: 3 significant digits, bounds, aligned columns."""

from __future__ import annotations

import html


def table_html(head: tuple[str, ...], rows: list[tuple], numeric: tuple[int, ...] = ()) -> str:
    """A small table with its columns apart and numbers right-aligned."""

    def cell(i, v, tag="td"):
        align = "right" if i in numeric else "left"
        return f"<{tag} style='text-align:{align};padding:1px 6px;vertical-align:top'>{html.escape(str(v))}</{tag}>"

    h = "".join(cell(i, v, "th") for i, v in enumerate(head))
    body = "".join("<tr>" + "".join(cell(i, v) for i, v in enumerate(r)) + "</tr>" for r in rows)
    return f"<table style='font-size:12px;border-collapse:collapse'><tr>{h}</tr>{body}</table>"


def num(v, floor: float | None = None) -> str:
    """A number for reading: 3 significant digits, '< floor' below a bound."""
    if v is None:
        return "-"
    if floor is not None and v < floor:
        return f"< {floor:g}"
    return f"{v:.3g}"


def md(v) -> str:
    """a value for a markdown table cell"""
    return "-" if v is None else str(v).replace("|", "\\|")


def duration(s: float) -> str:
    """[s] as '42 s' or '4 min 30 s'"""
    s = max(0.0, s)
    return f"{s:.0f} s" if s < 90 else f"{s // 60:.0f} min {s % 60:02.0f} s"


PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def png_figure(path, caption: str) -> str:
    """A PNG file as an HTML figure for ``gui.add_html``: the file's own bytes in a data URL,
    drawn at the panel's width, with its caption. viser's ``add_image`` would decode the file to
    pixels and encode them again, in the server's process, for every figure a diagnosis or a
    sweep shows. ValueError for a file that is not a PNG."""
    import base64
    from pathlib import Path

    data = Path(path).read_bytes()
    if not data.startswith(PNG_MAGIC):
        raise ValueError(f"{Path(path).name} is not a PNG file")
    src = base64.b64encode(data).decode("ascii")
    cap = html.escape(caption)
    return (
        f'<figure style="margin:4px 0"><img src="data:image/png;base64,{src}" alt="{cap}" '
        f'style="width:100%;height:auto"><figcaption style="font-size:12px">{cap}</figcaption></figure>'
    )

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


def png_rgb(path):
    """A PNG file as an RGB uint8 array (H x W x 3), as viser's ``add_image`` takes it."""
    import numpy as np
    from matplotlib.image import imread

    img = imread(path)
    if img.dtype != np.uint8:
        img = (np.clip(img, 0.0, 1.0) * 255).astype(np.uint8)
    return img[..., :3] if img.ndim == 3 else np.stack([img] * 3, axis=-1)

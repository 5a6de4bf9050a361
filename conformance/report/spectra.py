"""Radially averaged aliasing spectra, |A|^2 against frequency, as a small SVG plot.

Written out by hand (polylines on a linear-frequency, log-power axis) rather than through
a plotting library: every aliasing scene's page has one, and the library's import and
figure machinery cost a report worker about 0.8 s plus 0.12 s per plot (docs/BENCHMARKS.md);
this writer takes about a millisecond and its bytes depend only on the numbers.
"""

from __future__ import annotations

import math
from xml.sax.saxutils import escape

import numpy as np

#: The plot's size in CSS pixels (the scene page shows it at this size).
WIDTH, HEIGHT = 640, 340
#: The plotting area inside it: left, top, right, bottom.
_AREA = (78.0, 10.0, 628.0, 292.0)
#: Line colors of the renderers, in order (a categorical palette; cycles after ten).
PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
           "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def _label(name: str, ae_db: float) -> str:
    if math.isinf(ae_db) and ae_db < 0:
        return f"{name}: AE = -inf dB (no residual)"
    return f"{name}: AE = {ae_db:.1f} dB"


def _points(f, p) -> tuple[np.ndarray, np.ndarray]:
    """The drawable bins: finite and positive (zero bins have no place on a log axis)."""
    f = np.asarray(f, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    ok = np.isfinite(p) & (p > 0) & np.isfinite(f)
    return f[ok], p[ok]


class _Axes:
    """Data -> SVG coordinates: x linear over [0, x_max], y log10 over [y_lo, y_hi]."""

    def __init__(self, x_max: float, y_lo: float, y_hi: float) -> None:
        self.x_max, self.l_lo, self.l_hi = x_max, math.log10(y_lo), math.log10(y_hi)

    def x(self, f: np.ndarray | float) -> np.ndarray:
        x0, _, x1, _ = _AREA
        return x0 + (x1 - x0) * np.asarray(f, dtype=np.float64) / self.x_max

    def y(self, p: np.ndarray | float) -> np.ndarray:
        _, y0, _, y1 = _AREA
        return y1 - (y1 - y0) * (np.log10(np.asarray(p, dtype=np.float64)) - self.l_lo) / (self.l_hi - self.l_lo)


def _polyline(xs: np.ndarray, ys: np.ndarray, style: str) -> str:
    pts = " ".join(f"{a:.2f},{b:.2f}" for a, b in zip(xs, ys, strict=True))
    return f'<polyline points="{pts}" fill="none" clip-path="url(#area)" {style}/>'


def _frame(ax: _Axes | None, x_max: float) -> list[str]:
    """Grid, ticks, tick labels, the Nyquist line and the axis labels."""
    x0, y0, x1, y1 = _AREA
    out = []
    step = 0.1
    ticks = [round(i * step, 10) for i in range(int(x_max / step + 1e-9) + 1)]
    for t in ticks:
        xt = float(_Axes(x_max, 1.0, 10.0).x(t))
        out.append(f'<line x1="{xt:.2f}" y1="{y0}" x2="{xt:.2f}" y2="{y1}" stroke="#ebebeb"/>')
        out.append(f'<text x="{xt:.2f}" y="{y1 + 14}" text-anchor="middle">{t:g}</text>')
    if ax is not None:
        d_lo, d_hi = math.ceil(ax.l_lo - 1e-9), math.floor(ax.l_hi + 1e-9)
        every = max(1, math.ceil((d_hi - d_lo + 1) / 8))  # at most about 8 labelled decades
        for d in range(d_lo, d_hi + 1):
            if (d - d_lo) % every:
                continue
            yt = float(ax.y(10.0 ** d))
            out.append(f'<line x1="{x0}" y1="{yt:.2f}" x2="{x1}" y2="{yt:.2f}" stroke="#ebebeb"/>')
            out.append(f'<text x="{x0 - 5}" y="{yt + 4:.2f}" text-anchor="end">{10.0 ** d:.0e}</text>')
    xn = float(_Axes(x_max, 1.0, 10.0).x(0.5))
    out.append(f'<line x1="{xn:.2f}" y1="{y0}" x2="{xn:.2f}" y2="{y1}" stroke="#cccccc"/>')
    out.append(f'<rect x="{x0}" y="{y0}" width="{x1 - x0}" height="{y1 - y0}" fill="none" stroke="#000000"/>')
    out.append(f'<text x="{(x0 + x1) / 2:.1f}" y="{HEIGHT - 14}" text-anchor="middle">'
               "radial frequency (cycles / pixel); Nyquist = 0.5</text>")
    out.append(f'<text transform="translate(16 {(y0 + y1) / 2:.1f}) rotate(-90)" text-anchor="middle">'
               "mean |A|^2 per bin</text>")
    return out


def _legend(entries: list[tuple[str, str]], points: list[tuple[np.ndarray, np.ndarray]]) -> list[str]:
    """A box of (line sample, label) rows in the plot's top or bottom right corner,
    whichever covers fewer of the plotted points (``points``: SVG coordinates)."""
    if not entries:
        return []
    x0, y0, x1, y1 = _AREA
    row, width = 13.0, 12 + 26 + 5.2 * max(len(t) for _, t in entries)
    height = row * len(entries) + 6
    left = x1 - 6 - width

    def covered(top: float) -> int:
        return sum(int(np.count_nonzero((xs >= left) & (ys >= top) & (ys <= top + height))) for xs, ys in points)

    top = min((y0 + 6, y1 - 6 - height), key=covered)  # ties: the top corner
    out = [f'<rect x="{left:.1f}" y="{top:.1f}" width="{width:.1f}" height="{height:.1f}" '
           'fill="#ffffff" fill-opacity="0.85" stroke="#cccccc"/>']
    for i, (style, text) in enumerate(entries):
        yy = top + 3 + row * (i + 0.5)
        out.append(f'<line x1="{left + 6:.1f}" y1="{yy:.1f}" x2="{left + 30:.1f}" y2="{yy:.1f}" {style}/>')
        out.append(f'<text x="{left + 36:.1f}" y="{yy + 3.5:.1f}">{escape(text)}</text>')
    return out


def plot_svg(curves: list[tuple[str, np.ndarray, np.ndarray, float]],
             floor: tuple[np.ndarray, np.ndarray, float] | None,
             ref: tuple[np.ndarray, np.ndarray] | None) -> bytes:
    """SVG bytes of ``mean |A_k|^2`` per radial frequency bin for each renderer.

    ``curves``: (renderer, freq, radial_alias, ae_db); ``floor``: the null test of the
    golden (freq, radial_alias, ae_db), dashed; ``ref``: the golden's own spectrum
    ``|R_k|^2`` (freq, radial_ref), dotted, for scale. Zero bins are not drawn on the log
    axis; a renderer with no drawable bin (identical to the golden) is still in the legend.
    """
    lines: list[tuple[np.ndarray, np.ndarray, str, str | None]] = []  # (f, p, style, label)
    if ref is not None:
        lines.append((*_points(*ref), 'stroke="#999999" stroke-width="1.2" stroke-dasharray="1.2 2.4"',
                      "golden spectrum |R|^2"))
    if floor is not None:
        lines.append((*_points(floor[0], floor[1]), 'stroke="#000000" stroke-width="1.4" stroke-dasharray="5 3"',
                      _label("null-test floor (golden vs golden shifted 1/4 px)", floor[2])))
    # renderers that agree draw on top of each other: the first ones wider, all translucent
    widths = np.linspace(3.2, 1.1, max(len(curves), 2))
    for i, (name, f, p, ae_db, *_) in enumerate(curves):
        style = f'stroke="{PALETTE[i % len(PALETTE)]}" stroke-width="{widths[i]:.2f}" stroke-opacity="0.8"'
        lines.append((*_points(f, p), style, _label(str(name), ae_db)))

    drawn = [(f, p) for f, p, _, _ in lines if len(p)]
    x_max = max([0.5] + [float(f.max()) for f, _ in drawn]) * 1.02
    ax = None
    if drawn:
        top = max(float(p.max()) for _, p in drawn)
        lo = min(float(p.min()) for _, p in drawn)
        y_lo, y_hi = max(lo, top * 1e-14) / 3, top * 3  # empty corner bins would stretch the axis
        ax = _Axes(x_max, y_lo, y_hi if y_hi > y_lo else y_lo * 10)

    body = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" '
            f'viewBox="0 0 {WIDTH} {HEIGHT}" font-family="sans-serif" font-size="10">',
            f'<rect width="{WIDTH}" height="{HEIGHT}" fill="#ffffff"/>',
            f'<clipPath id="area"><rect x="{_AREA[0]}" y="{_AREA[1]}" width="{_AREA[2] - _AREA[0]}" '
            f'height="{_AREA[3] - _AREA[1]}"/></clipPath>']
    body += _frame(ax, x_max)
    coords = [(ax.x(f), ax.y(p)) for f, p, _, _ in lines if len(p)] if ax is not None else []
    body += [_polyline(xs, ys, style) for (xs, ys), style in
             zip(coords, [style for _, p, style, _ in lines if len(p)], strict=True)]
    body += _legend([(style, label) for _, _, style, label in lines if label], coords)
    body.append("</svg>\n")
    return ("\n".join(body)).encode("utf-8")

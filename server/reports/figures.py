"""The report's figures, drawn with matplotlib (Agg) and returned as PNG bytes.

Each function takes plain numbers and returns ``bytes`` (a PNG), so it can be embedded inline as a
``data:`` URI: the page then needs no network and no files beside it. Colours follow the paper's
Fig. 5 (fused blue, UWB red, PDR green); the reference is drawn black (the paper's Fig. 6 draws it red,
but here UWB already is).
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")  # no display; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402
from matplotlib.patches import Polygon as PolygonPatch  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from tracker.safety import Fence  # noqa: E402
from tracker.types import Site  # noqa: E402

#: Source -> (colour, label), as in the paper's Fig. 5.
SOURCE_STYLE: dict[str, tuple[str, str]] = {
    "fused": ("tab:blue", "PDR+UWB (fused)"),
    "uwb": ("tab:red", "UWB only"),
    "pdr": ("tab:green", "PDR only"),
    "smoothed": ("tab:purple", "fused, smoothed (offline)"),
}
REFERENCE_COLOUR = "black"
#: Fence fill by kind (as on the live map: danger red, restricted orange, work blue; others green).
FENCE_COLOUR: dict[str, str] = {"danger": "#e11e1e", "restricted": "#f58c00", "work": "#286ee6"}
FENCE_OTHER_COLOUR = "#3ca03c"
FENCE_ALPHA = 0.25
ROBOT_COLOUR = "#2d3246"
ACTIVITY_COLOUR: dict[str, str] = {"still": "#f4a261", "motion": "#2a9d8f", "unknown": "#cccccc"}


@dataclass(frozen=True)
class FigureSettings:
    """How figures are drawn: size in inches and resolution (dots per inch)."""

    dpi: int = 100
    wide: tuple[float, float] = (9.0, 3.6)
    square: tuple[float, float] = (7.5, 6.0)
    panel: tuple[float, float] = (9.0, 6.0)
    point_size: float = 4.0
    max_scatter_points: int = 4000
    #: a track spanning less than this (m) is drawn with markers, or it would be invisible
    min_line_extent_m: float = 0.05


def _png(fig: Figure, fs: FigureSettings) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=fs.dpi)  # constrained layout: one draw, no "tight" re-draw
    plt.close(fig)
    return buf.getvalue()


def _thin(n: int, most: int) -> slice:
    """A slice keeping at most ``most`` of ``n`` points (evenly strided)."""
    return slice(None, None, max(1, int(np.ceil(n / most))))


def trajectory(
    site: Site | None,
    tracks: Mapping[str, NDArray[np.float64]],
    reference: NDArray[np.float64] | None,
    reference_is_path: bool,
    start_xy: tuple[float, float] | None,
    fs: FigureSettings,
    title: str = "",
    fences: Sequence[Fence] = (),
    robot_paths: Mapping[str, NDArray[np.float64]] | None = None,
) -> bytes:
    """The trajectory on the site plan (the paper's Fig. 6), with the fences and robot paths.

    tracks: source -> (N, 2) GF metres.  reference: (M, 2) GF metres or None; drawn as a line if
    ``reference_is_path`` else as marked points.  start_xy: the start point S.  fences: drawn as
    translucent areas coloured by kind, named.  robot_paths: robot id -> (N, 2) GF metres, drawn as
    thin dark dashed lines ending in a square.
    """
    fig, ax = plt.subplots(figsize=fs.square, layout="constrained")
    _draw_fences(ax, fences)
    for i, (rid, xy) in enumerate(sorted((robot_paths or {}).items())):
        if not len(xy):
            continue
        s = _thin(len(xy), fs.max_scatter_points)
        ax.plot(xy[s, 0], xy[s, 1], "--", color=ROBOT_COLOUR, lw=1.0, alpha=0.7,
                label="robot path" if i == 0 else None, zorder=3)  # fmt: skip
        ax.plot(*xy[-1], "s", color=ROBOT_COLOUR, ms=6, zorder=4)
        ax.annotate(rid, tuple(xy[-1]), textcoords="offset points", xytext=(5, -10), fontsize=8)
    if site is not None:
        for r in site.racks:
            ax.add_patch(
                Rectangle(
                    (r.xmin, r.ymin),
                    r.xmax - r.xmin,
                    r.ymax - r.ymin,
                    facecolor="#d9d9d9",
                    edgecolor="#888888",
                )
            )
        if site.racks:
            ax.plot([], [], "s", color="#d9d9d9", markeredgecolor="#888888", label="rack")
        ax.plot(
            [a.x for a in site.anchors],
            [a.y for a in site.anchors],
            "D",
            color="black",
            markerfacecolor="gold",
            markersize=8,
            label="anchor",
            zorder=5,
        )
        for a in site.anchors:
            ax.annotate(a.id, (a.x, a.y), textcoords="offset points", xytext=(6, 6), fontsize=9)
    if reference is not None and len(reference):
        if reference_is_path:
            ax.plot(reference[:, 0], reference[:, 1], "-", color=REFERENCE_COLOUR, lw=1.5, label="reference")
        else:
            ax.plot(
                reference[:, 0], reference[:, 1], "x", color=REFERENCE_COLOUR, ms=8, label="reference points"
            )
    for source in ("uwb", "pdr", "fused"):
        xy = tracks.get(source)
        if xy is None or not len(xy):
            continue
        colour, label = SOURCE_STYLE[source]
        if source == "uwb":
            s = _thin(len(xy), fs.max_scatter_points)
            ax.plot(xy[s, 0], xy[s, 1], ".", color=colour, ms=fs.point_size, alpha=0.5, label=label)
        else:
            extent = float(np.ptp(xy, axis=0).max()) if len(xy) else 0.0
            marker = "o" if extent < fs.min_line_extent_m else None  # a track that never moved: show it
            style = ":" if source == "fused" else "-"
            ax.plot(xy[:, 0], xy[:, 1], style, marker=marker, color=colour, lw=1.6, label=label)
    if start_xy is not None:
        ax.plot(*start_xy, "o", color="black", markerfacecolor="white", ms=9, zorder=6)
        ax.annotate("S", start_xy, textcoords="offset points", xytext=(-14, -14), fontweight="bold")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title)
    return _png(fig, fs)


def _draw_fences(ax: plt.Axes, fences: Sequence[Fence]) -> None:
    kinds_shown: set[str] = set()
    for f in fences:
        colour = FENCE_COLOUR.get(f.kind, FENCE_OTHER_COLOUR)
        label = None if f.kind in kinds_shown else f"{f.kind} fence"
        kinds_shown.add(f.kind)
        if f.center is not None and f.radius_m is not None:
            patch = Circle(f.center, f.radius_m)
            centre = f.center
        else:
            patch = PolygonPatch(np.asarray(f.rings[0], dtype=float), closed=True)
            centre = tuple(np.asarray(f.rings[0], dtype=float).mean(axis=0))
        patch.set(facecolor=colour, alpha=FENCE_ALPHA, edgecolor=colour, lw=1.5, label=label, zorder=1)
        ax.add_patch(patch)
        ax.annotate(f.name or f.id, centre, ha="center", va="center", fontsize=8, color=colour, zorder=2)


def error_vs_time(
    series: Mapping[str, tuple[NDArray[np.float64], NDArray[np.float64]]], fs: FigureSettings
) -> bytes:
    """Error [m] against time [s] per source (the paper's Fig. 5; the smoothed track too where it was
    made). series: source -> (t_s, err_m)."""
    fig, ax = plt.subplots(figsize=fs.wide, layout="constrained")
    for source in ("fused", "uwb", "pdr", "smoothed"):
        if source not in series:
            continue
        t, e = series[source]
        colour, label = SOURCE_STYLE[source]
        ax.plot(t, e, "-", color=colour, lw=1.0, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("error [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    return _png(fig, fs)


def error_cdf(
    errors: Mapping[str, NDArray[np.float64]], fs: FigureSettings, colours: Mapping[str, str] | None = None
) -> bytes:
    """Empirical CDF of the error per named series (source or variant)."""
    fig, ax = plt.subplots(figsize=fs.wide, layout="constrained")
    for i, (name, e) in enumerate(errors.items()):
        e = np.sort(np.asarray(e, dtype=float))
        e = e[np.isfinite(e)]
        if not len(e):
            continue
        colour = (colours or {}).get(name) or SOURCE_STYLE.get(name, (f"C{i}", name))[0]
        label = SOURCE_STYLE.get(name, (colour, name))[1]
        ax.step(e, np.arange(1, len(e) + 1) / len(e), where="post", color=colour, label=label)
    ax.set_xlabel("error [m]")
    ax.set_ylabel("fraction of estimates")
    ax.set_ylim(0, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return _png(fig, fs)


def activity_timeline(
    rows: Sequence[tuple[str, Sequence[tuple[float, float, str]]]], t_end_s: float, fs: FigureSettings
) -> bytes:
    """Bands of standing and moving. rows: (row name, [(t0_s, t1_s, label), ...]) from top to bottom."""
    fig, ax = plt.subplots(figsize=(fs.wide[0], 0.6 + 0.55 * max(1, len(rows))), layout="constrained")
    for i, (_, intervals) in enumerate(rows):
        y = len(rows) - 1 - i
        for t0, t1, label in intervals:
            ax.broken_barh([(t0, t1 - t0)], (y - 0.4, 0.8), facecolors=ACTIVITY_COLOUR.get(label, "#cccccc"))
    ax.set_yticks(range(len(rows)), [name for name, _ in reversed(rows)])
    ax.set_xlim(0, max(t_end_s, 1e-3))
    ax.set_xlabel("time [s]")
    for label in ("still", "motion"):
        ax.bar(0, 0, color=ACTIVITY_COLOUR[label], label=label)
    ax.legend(loc="upper right", fontsize=8, ncols=2)
    return _png(fig, fs)


def learning(
    panels: Sequence[
        tuple[str, str, Sequence[tuple[str, NDArray[np.float64], NDArray[np.float64]]], float | None]
    ],
    fs: FigureSettings,
) -> bytes:
    """Parameters learned over the session, one panel each.

    panels: (title, y label, [(series label, t_s, value), ...], stable_since_s or None).
    """
    n = max(1, len(panels))
    cols = 2 if n > 1 else 1
    nrows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(
        nrows, cols, figsize=(fs.panel[0], 2.4 * nrows), squeeze=False, layout="constrained"
    )
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, (title, ylabel, series, stable) in zip(axes.flat, panels, strict=False):
        for i, (label, t, v) in enumerate(series):
            style = "-" if len(t) > 1 else "o"
            ax.plot(
                t,
                v,
                style,
                drawstyle="steps-post" if len(t) > 1 else "default",
                color=f"C{i}",
                label=label,
                lw=1.2,
            )
        if stable is not None:
            ax.axvline(stable, color="grey", ls="--", lw=1)
            ax.annotate(
                "stable", (stable, 1.0), xycoords=("data", "axes fraction"), fontsize=8, va="top", ha="left"
            )
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(ylabel)
        ax.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
        if len(series) > 1:
            ax.legend(fontsize=7)
    return _png(fig, fs)


def magcal_ellipse(
    raw: NDArray[np.float64],
    corrected: NDArray[np.float64] | None,
    ellipse: NDArray[np.float64] | None,
    circle: NDArray[np.float64] | None,
    fs: FigureSettings,
) -> bytes:
    """Magnetometer calibration (the paper's Fig. 3): raw horizontal readings and the fitted ellipse,
    the corrected readings and the circle they should lie on. All (N, 2) µT; without a fit
    (corrected, ellipse, circle None) the raw readings alone."""
    fig, ax = plt.subplots(figsize=fs.square, layout="constrained")
    s = _thin(len(raw), fs.max_scatter_points)
    dots = {"ms": fs.point_size, "alpha": 0.5}
    ax.plot(raw[s, 0], raw[s, 1], ".", color="tab:orange", label="raw readings", **dots)
    if ellipse is not None and corrected is not None and circle is not None:
        ax.plot(ellipse[:, 0], ellipse[:, 1], "-", color="tab:red", lw=1.5, label="fitted ellipse")
        ax.plot(corrected[s, 0], corrected[s, 1], ".", color="tab:blue", label="corrected", **dots)
        ax.plot(circle[:, 0], circle[:, 1], "-", color="navy", lw=1.5, label="calibrated circle")
    else:
        ax.set_title("no calibration fitted yet", fontsize=10)
    ax.plot(0, 0, "+", color="black")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("h_x [µT]")
    ax.set_ylabel("h_y [µT]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _png(fig, fs)


def intervals_histogram(
    intervals: Mapping[str, NDArray[np.float64]],
    fs: FigureSettings,
    xlabel: str = "interval between samples [s]",
) -> bytes:
    """Histogram (log count) of the time between successive samples per stream."""
    fig, ax = plt.subplots(figsize=fs.wide, layout="constrained")
    for i, (name, dt) in enumerate(intervals.items()):
        dt = np.asarray(dt, dtype=float)
        dt = dt[np.isfinite(dt) & (dt > 0)]
        if not len(dt):
            continue
        bins = np.logspace(np.log10(dt.min()), np.log10(max(dt.max(), dt.min() * 1.01)), 40)
        ax.hist(dt, bins=bins, histtype="step", color=f"C{i}", label=name, lw=1.3)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("count")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _png(fig, fs)


def range_residuals(residuals: Mapping[str, NDArray[np.float64]], fs: FigureSettings) -> bytes:
    """Box plot of range residuals (measured − expected range, m) per anchor: NLOS shows as a positive bias."""
    fig, ax = plt.subplots(figsize=fs.wide, layout="constrained")
    names = list(residuals)
    data = [np.asarray(residuals[n], dtype=float) for n in names]
    ax.boxplot(data, tick_labels=names, showfliers=False)
    ax.axhline(0, color="grey", lw=1)
    ax.set_xlabel("anchor")
    ax.set_ylabel("range residual [m]")
    ax.grid(True, alpha=0.3, axis="y")
    return _png(fig, fs)

"""The figures of one report, drawn from its sections' numbers (inline PNG, base64).

:mod:`server.reports.figures` draws each figure from plain arrays; this module decides which
figures a report shows and feeds them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from server.reports import figures
from server.reports.common import (
    NS,
    _b64,
    _magcal_fit,
)
from server.reports.figures import FigureSettings
from server.reports.model import SOURCES, ReportInput
from server.reports.safety_section import robot_paths
from server.reports.settings import ReportSettings


def _figures(
    data: ReportInput, sections: dict[str, Any], rs: ReportSettings, start: int, end: int
) -> dict[str, str]:
    fs = rs.figures
    v = data.variants[0]
    ref = data.reference
    figs: dict[str, str] = {}
    tracks = {s: v.track(s).xy for s in SOURCES}
    start_xy = None
    for s in ("fused", "uwb", "pdr"):
        if len(v.track(s)):
            start_xy = (float(v.track(s).x[0]), float(v.track(s).y[0]))
            break
    figs["trajectory"] = _b64(
        figures.trajectory(
            data.site,
            tracks,
            None if ref is None else ref.xy,
            ref is not None and ref.kind != "points",
            start_xy,
            fs,
            fences=data.safety.fences if data.safety is not None else (),
            robot_paths=robot_paths(data.safety),
        )
    )
    acc = sections["variants"][0]["accuracy"]
    if acc.get("available") and acc["series"]:
        key = (
            "timed_error_m"
            if ref is not None and ref.kind == "track"
            else ("point_error_m" if ref is not None and ref.kind == "points" else "path_error_m")
        )
        series = {s: (d["t_s"], d[key]) for s, d in acc["series"].items() if key in d}
        figs["error_vs_time"] = _b64(figures.error_vs_time(series, fs))
        figs["error_cdf"] = _b64(figures.error_cdf({s: e for s, (_, e) in series.items()}, fs))
    act = sections["variants"][0]["activity"]
    rows = [("detected", act["intervals"])]
    if act.get("label_intervals"):
        rows.insert(0, ("true", act["label_intervals"]))
    figs["activity"] = _b64(figures.activity_timeline(rows, (end - start) / NS, fs))
    lr = sections["variants"][0]["learning"]
    panels = []
    for key, title, ylabel in (
        ("beta", "β (Eq. 5)", "β"),
        ("step_length", "step length (Eq. 4)", "m"),
        ("samples_per_step", "samples per step l", "samples"),
        ("gyro_bias", "gyroscope bias (Eq. 3)", "rad/s"),
        ("acc_bias", "accelerometer bias", "m/s²"),
    ):
        d = lr[key]
        if d["updates"]:
            panels.append((title, ylabel, [(key, d["t_s"], d["value"])], d["stable_since_s"]))
    if panels:
        figs["learning"] = _b64(figures.learning(panels, fs))
    st = v.magcal_state
    if st is not None and st.get("samples"):
        raw = np.asarray(st["samples"], dtype=float).reshape(-1, 2)
        fit = _magcal_fit(st)
        if fit is None:  # readings collected, no ellipse fitted yet: show the readings alone
            figs["magcal"] = _b64(figures.magcal_ellipse(raw, None, None, None, fs))
        else:
            center, matrix, radius = fit
            corrected = (raw - center) @ matrix.T  # h_cal = C (h_raw − center)
            ang = np.linspace(0, 2 * np.pi, 200)
            circle = radius * np.column_stack([np.cos(ang), np.sin(ang)])
            ellipse = center + circle @ np.linalg.inv(matrix).T  # h_raw = center + C⁻¹ h_cal
            figs["magcal"] = _b64(figures.magcal_ellipse(raw, corrected, ellipse, circle, fs))
    dq = sections["data_quality"]
    intervals = {s: np.diff(t) / NS for s, t in data.quality.imu_times.items() if len(t) > 1}
    if data.quality.uwb_fix_times is not None and len(data.quality.uwb_fix_times) > 1:
        intervals["uwb fixes"] = np.diff(data.quality.uwb_fix_times) / NS
    if intervals:
        figs["intervals"] = _b64(figures.intervals_histogram(intervals, fs))
    res = (dq.get("nlos") or {}).get("residuals")
    if res and res["_values"]:
        figs["residuals"] = _b64(figures.range_residuals(res["_values"], fs))
    if len(data.variants) > 1:
        vt = {f"{w.name}": w.track("fused").xy for w in data.variants}
        figs["variants"] = _b64(_variants_figure(data, vt, fs))
        cdf = {}
        for w, sec in zip(data.variants, sections["variants"], strict=True):
            a = sec["accuracy"]
            if a.get("available") and "fused" in a["series"]:
                d = a["series"]["fused"]
                key = next((k for k in ("timed_error_m", "path_error_m", "point_error_m") if k in d), None)
                if key:
                    cdf[w.name] = d[key]
        if cdf:
            figs["variants_cdf"] = _b64(
                figures.error_cdf(cdf, fs, colours={n: f"C{i}" for i, n in enumerate(cdf)})
            )
    return figs


def _variants_figure(
    data: ReportInput, tracks: Mapping[str, NDArray[np.float64]], fs: FigureSettings
) -> bytes:
    """Fused tracks of every variant on the site plan."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=fs.square, layout="constrained")
    if data.site is not None:
        ax.plot(
            [a.x for a in data.site.anchors],
            [a.y for a in data.site.anchors],
            "D",
            color="black",
            markerfacecolor="gold",
            label="anchor",
        )
    if data.reference is not None and data.reference.kind != "points":
        ax.plot(
            data.reference.xy[:, 0], data.reference.xy[:, 1], "-", color="black", lw=1.5, label="reference"
        )
    for i, (name, xy) in enumerate(tracks.items()):
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], "-", color=f"C{i}", lw=1.2, label=f"fused: {name}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return figures._png(fig, fs)

"""Mesh and camera maths of the live map: marker meshes, heading quaternions, k-sigma ellipses, the
site's extent, the top-view camera and person trails. Pure functions of numbers (no viser, no state).

Global frame (GF): metres, z up, angles rad CCW from +x (../shared/DESIGN.md).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracker.types import Site
from web.views import MapPerson


def cylinder_mesh(radius: float, height: float, segments: int = 20) -> tuple[NDArray, NDArray]:
    """A closed vertical cylinder from z=0 to z=height: (V, 3) vertices, (F, 3) faces."""
    ang = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    bottom = np.column_stack([ring, np.zeros(segments)])
    top = np.column_stack([ring, np.full(segments, height)])
    verts = np.vstack([bottom, top, [[0, 0, 0]], [[0, 0, height]]])
    cb, ct = 2 * segments, 2 * segments + 1
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [[i, j, segments + j], [i, segments + j, segments + i]]  # side
        faces += [[cb, j, i], [ct, segments + i, segments + j]]  # bottom, top
    return verts.astype(np.float32), np.asarray(faces, dtype=np.uint32)


def arrow_mesh(length: float, width: float, thickness: float = 0.05) -> tuple[NDArray, NDArray]:
    """A flat arrow head pointing along +x from the origin (a thin triangular prism)."""
    tri = np.array([[length, 0.0], [0.0, width / 2], [0.0, -width / 2]])
    verts = np.vstack([np.column_stack([tri, np.zeros(3)]), np.column_stack([tri, np.full(3, thickness)])])
    faces = [[0, 2, 1], [3, 4, 5], [0, 3, 4], [0, 4, 1], [1, 4, 5], [1, 5, 2], [2, 5, 3], [2, 3, 0]]
    return verts.astype(np.float32), np.asarray(faces, dtype=np.uint32)


def ring_mesh(width: float, segments: int = 48) -> tuple[NDArray, NDArray]:
    """A flat unit-radius annulus (inner radius 1 − width) in the xy plane, both sides drawn."""
    ang = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    outer = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(segments)])
    inner = outer * np.array([1.0 - width, 1.0 - width, 1.0])
    verts = np.vstack([outer, inner])
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [[i, j, segments + j], [i, segments + j, segments + i]]
    return verts.astype(np.float32), np.asarray(faces, dtype=np.uint32)


def yaw_wxyz(yaw: NDArray[np.float64]) -> NDArray[np.float32]:
    """(N,) yaw angles (rad, CCW about +z) -> (N, 4) quaternions wxyz."""
    half = 0.5 * np.asarray(yaw, dtype=float)
    out = np.zeros((len(half), 4), dtype=np.float32)
    out[:, 0] = np.cos(half)
    out[:, 3] = np.sin(half)
    return out


def ellipse_axes(cov: NDArray[np.float64] | None, sigma: float) -> tuple[float, float, float] | None:
    """The k-sigma ellipse of a position covariance: (semi-major m, semi-minor m, angle rad) or None.

    cov: (2, 2) or (3, 3) (only the [x, y] block is used).  sigma: k.
    The semi-axes are k·√λ of the eigenvalues λ of the 2×2 block; the angle is the major axis's
    direction, CCW from +x. None when the covariance is missing, not finite or not positive.
    """
    if cov is None:
        return None
    c = np.asarray(cov, dtype=float)
    if c.ndim != 2 or c.shape[0] < 2 or c.shape[1] < 2:
        return None
    major, minor, angle, ok = ellipse_axes_batch(c[None, :2, :2], sigma)
    return (float(major[0]), float(minor[0]), float(angle[0])) if ok[0] else None


def ellipse_axes_batch(
    blocks: NDArray[np.float64], sigma: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`ellipse_axes` for (N, 2, 2) position covariances at once: major, minor, angle, valid."""
    b = np.asarray(blocks, dtype=float).reshape(-1, 2, 2)
    ok = np.all(np.isfinite(b), axis=(1, 2))
    b = np.where(ok[:, None, None], b, 0.0)
    b = 0.5 * (b + np.swapaxes(b, 1, 2))
    vals, vecs = np.linalg.eigh(b)  # ascending eigenvalues per matrix
    ok &= vals[:, 1] > 0.0
    major = sigma * np.sqrt(np.clip(vals[:, 1], 0.0, None))
    minor = sigma * np.sqrt(np.clip(vals[:, 0], 0.0, None))
    angle = np.arctan2(vecs[:, 1, 1], vecs[:, 0, 1])
    return major, minor, angle, ok


def site_extent(site: Site, floorplan_rect: tuple[float, float, float, float] | None = None) -> tuple:
    """(xmin, ymin, xmax, ymax) of anchors, racks, zones and the floor plan, GF metres."""
    xmin, ymin, xmax, ymax = site.bounds()
    for z in site.zones:
        pts = zone_polygon(z)
        if pts is not None:
            xmin, ymin = min(xmin, pts[:, 0].min()), min(ymin, pts[:, 1].min())
            xmax, ymax = max(xmax, pts[:, 0].max()), max(ymax, pts[:, 1].max())
    if floorplan_rect is not None:
        fx0, fy0, fx1, fy1 = floorplan_rect
        xmin, ymin, xmax, ymax = min(xmin, fx0), min(ymin, fy0), max(xmax, fx1), max(ymax, fy1)
    return float(xmin), float(ymin), float(xmax), float(ymax)


def top_view_camera(
    extent: tuple[float, float, float, float],
    fov_rad: float,
    aspect: float,
    margin_m: float,
    right_inset: float = 0.0,
) -> tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
    """Camera (position, look_at, up) that frames ``extent`` from straight above, x right, y up.

    fov_rad: the vertical field of view.  aspect: width / height of the canvas.
    right_inset: fraction of the canvas width covered on the right (the GUI panel); the site is
    framed in the part left of it.
    The height h satisfies h·tan(fov/2) ≥ half the extent's height and
    h·tan(fov/2)·aspect·(1 − inset) ≥ half its width (plus the margin).
    """
    xmin, ymin, xmax, ymax = extent
    inset = min(max(right_inset, 0.0), 0.8)
    half_w = 0.5 * (xmax - xmin) + margin_m
    half_h = 0.5 * (ymax - ymin) + margin_m
    t = math.tan(0.5 * fov_rad)
    a = max(aspect, 1e-3)
    height = max(half_h / t, half_w / (t * a * (1.0 - inset)), 1.0)
    # Shift the view right by half the inset so the site sits centred in the uncovered part.
    cx = 0.5 * (xmin + xmax) + inset * height * t * a
    cy = 0.5 * (ymin + ymax)
    # A tiny -y offset keeps the orbit controls' up vector well defined while looking straight down.
    return (cx, cy - 1e-3 * height, height), (cx, cy, 0.0), (0.0, 0.0, 1.0)


def zone_polygon(zone: dict[str, Any]) -> NDArray[np.float64] | None:
    """A zone's outline as (K, 2): from ``polygon``/``points`` [[x, y], ...] or a box xmin..ymax."""
    pts = zone.get("polygon") or zone.get("points")
    try:
        if pts is not None:
            arr = np.asarray(pts, dtype=float)
            if arr.ndim == 2 and arr.shape[1] >= 2 and len(arr) >= 3:
                return arr[:, :2]
            return None
        x0, y0, x1, y1 = (float(zone[k]) for k in ("xmin", "ymin", "xmax", "ymax"))
    except (KeyError, TypeError, ValueError):
        return None
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def trail_points(view: MapPerson, trail_s: float, max_points: int, full_s: float = 60.0) -> NDArray:
    """The part of a person's trail no older than ``trail_s``, decimated to ``max_points``, (K, 2)."""
    tr = np.asarray(view.trail, dtype=float).reshape(-1, 2)
    if len(tr) == 0:
        return tr
    ages = view.trail_age_s
    if ages is None or len(ages) != len(tr):
        ages = np.linspace(full_s, 0.0, len(tr))
    tr = tr[np.asarray(ages) <= trail_s]
    tr = tr[np.all(np.isfinite(tr), axis=1)]
    if len(tr) > max_points:
        idx = np.unique(np.linspace(0, len(tr) - 1, max_points).round().astype(int))
        tr = tr[idx]
    return tr

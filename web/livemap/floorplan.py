"""The floor of the live map: the site's floor-plan image, the grid, racks, zones and anchors.

:func:`load_floorplan` reads the image a site points to; :func:`draw_floor` adds the static scene
under ``/floor`` and returns its nodes, so a new site can replace them. GF metres, z up.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracker.types import Site
from web.livemap.geometry import site_extent, zone_polygon
from web.livemap.settings import ANCHOR_COLOR, RACK_COLOR, ZONE_COLOR, LiveMapSettings

log = logging.getLogger(__name__)


def load_floorplan(
    floorplan: dict[str, Any], base_dir: Path | None = None
) -> tuple[NDArray[np.uint8], tuple[float, float, float, float]]:
    """Read a site's floor-plan image: (H, W, 3|4) uint8 pixels and its GF rectangle.

    floorplan: ``{"image": path, "origin": [x, y], "metres_per_pixel": m}``; ``origin`` is the GF
    position of the image's bottom-left corner (as in ROS map files); a relative path is resolved
    against ``base_dir``. Returns (pixels, (xmin, ymin, xmax, ymax)). Raises ValueError when unusable.
    """
    from PIL import Image

    try:
        path = Path(str(floorplan["image"]))
        mpp = float(floorplan.get("metres_per_pixel", floorplan.get("resolution")))
        ox, oy = (float(v) for v in floorplan.get("origin", (0.0, 0.0))[:2])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"site.floorplan: expected image, origin [x, y], metres_per_pixel ({e})") from e
    if not (mpp > 0 and math.isfinite(mpp)):
        raise ValueError("site.floorplan.metres_per_pixel must be a positive number")
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    try:
        with Image.open(path) as im:
            im = im.convert("RGBA" if im.mode in ("RGBA", "LA", "P") else "RGB")
            pixels = np.asarray(im, dtype=np.uint8)
    except OSError as e:
        raise ValueError(f"site.floorplan.image: cannot read {path} ({e})") from e
    h, w = pixels.shape[:2]
    return pixels, (ox, oy, ox + w * mpp, oy + h * mpp)


@dataclass
class Floor:
    """What :func:`draw_floor` drew: its scene nodes (parents first), the floor plan's GF rectangle
    (None without one) and the extent the top view frames, (xmin, ymin, xmax, ymax) metres."""

    nodes: list[Any]
    floorplan_rect: tuple[float, float, float, float] | None
    extent: tuple[float, float, float, float]


def draw_floor(scene_api: Any, site: Site, settings: LiveMapSettings, floorplan_dir: Path | None) -> Floor:
    """Add ``site``'s floor to a viser scene (``server.scene``) and return the nodes added.

    floorplan_dir: base for a relative floor-plan path. An unreadable floor plan is logged and left out.
    """
    s = settings
    nodes: list[Any] = []
    floorplan_rect: tuple[float, float, float, float] | None = None

    class _Collect:
        """The scene API, remembering every node added (so a new site can replace them)."""

        def __getattr__(self, name: str) -> Any:
            fn = getattr(scene_api, name)

            def add(*a: Any, **k: Any) -> Any:
                h = fn(*a, **k)
                nodes.append(h)
                return h

            return add

    scene = _Collect()
    if site.floorplan:
        try:
            pixels, rect = load_floorplan(site.floorplan, floorplan_dir)
        except ValueError as e:
            log.warning("floor plan not shown: %s", e)
        else:
            floorplan_rect = rect
            x0, y0, x1, y1 = rect
            scene.add_image(
                "/floor/plan",
                # viser maps the first image row to local -y; the plan's first row is its top (+y)
                np.ascontiguousarray(pixels[::-1]),
                render_width=x1 - x0,
                render_height=y1 - y0,
                position=(0.5 * (x0 + x1), 0.5 * (y0 + y1), -0.02),
                cast_shadow=False,
                receive_shadow=False,
            )
    extent = site_extent(site, floorplan_rect)
    if extent[2] - extent[0] <= 0 or extent[3] - extent[1] <= 0:
        e = s.empty_extent_m
        extent = (-e, -e, e, e)
    xmin, ymin, xmax, ymax = extent
    w, h = math.ceil(xmax - xmin + 2 * s.view_margin_m), math.ceil(ymax - ymin + 2 * s.view_margin_m)
    scene.add_grid(
        "/floor/grid",
        width=float(w),
        height=float(h),
        cell_size=1.0,
        section_size=5.0,
        position=(0.5 * (xmin + xmax), 0.5 * (ymin + ymax), 0.0),
        shadow_opacity=0.0,
        plane_opacity=0.0,
    )
    for i, r in enumerate(site.racks):
        scene.add_box(
            f"/floor/racks/{i}",
            color=RACK_COLOR,
            dimensions=(r.xmax - r.xmin, r.ymax - r.ymin, r.height),
            position=(0.5 * (r.xmin + r.xmax), 0.5 * (r.ymin + r.ymax), 0.5 * r.height),
            cast_shadow=False,
        )
    for i, z in enumerate(site.zones):
        poly = zone_polygon(z)
        if poly is None:
            continue
        pts = np.column_stack([poly, np.full(len(poly), 0.03)])
        segs = np.stack([pts, np.roll(pts, -1, axis=0)], axis=1)
        scene.add_line_segments(f"/floor/zones/{i}", segs, ZONE_COLOR, thickness=0.12)
        if z.get("name"):
            c = poly.mean(axis=0)
            scene.add_label(f"/floor/zones/{i}/name", str(z["name"]), position=(c[0], c[1], 0.1))
    a = s.anchor_size_m
    for anc in site.anchors:
        top = max(anc.z, s.anchor_height_m)
        scene.add_box(
            f"/floor/anchors/{anc.id}",
            color=ANCHOR_COLOR,
            dimensions=(a, a, top),
            position=(anc.x, anc.y, 0.5 * top),
            cast_shadow=False,
        )
        scene.add_label(
            f"/floor/anchors/{anc.id}/id",
            f"anchor {anc.id}",
            position=(0.0, 0.0, 0.5 * top + 0.2),
            anchor="bottom-center",
        )
    return Floor(nodes, floorplan_rect, extent)

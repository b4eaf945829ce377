"""The live map's safety layer (issue 11): fences, robots and the rings around persons at risk.

Scene layout (GF metres, z up), under ``/safety``:

- ``/safety/fences/<i>``: each fence as a translucent filled polygon (coloured by kind: danger red,
  restricted orange, work blue, others green), its outline and its name. Redrawn only when the fence
  set changes.
- ``/safety/robots``: one batched disc mesh of each robot's radius (dark, red in an alert), one batched
  heading arrow, one label per robot.
- ``/safety/highlights``: one batched ring around each person inside a danger fence (red) or in a
  proximity alert (magenta).

:class:`SafetyLayer` draws the :class:`web.views.SafetyView` it is given; it does not know the service.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon

from web.livemap.geometry import arrow_mesh, cylinder_mesh, ring_mesh, yaw_wxyz
from web.livemap.settings import (
    ALERT_RING_COLOR,
    DANGER_RING_COLOR,
    FENCE_COLORS,
    RGB,
    ROBOT_ALERT_COLOR,
    ROBOT_COLOR,
    STALE_COLOR,
    ZONE_COLOR,
    LiveMapSettings,
)
from web.views import FenceView, MapPerson, RobotView, SafetyView

#: Heights (m) of the flat safety geometry: above the grid (0), below ellipses (0.04) and trails.
FENCE_Z = 0.01
OUTLINE_Z = 0.035
RING_Z = 0.045


def fence_color(kind: str) -> RGB:
    """The colour a fence of ``kind`` is drawn in."""
    return FENCE_COLORS.get(kind, ZONE_COLOR)


def fence_mesh(rings: Sequence[NDArray[np.float64]], z: float = FENCE_Z) -> tuple[NDArray, NDArray]:
    """A flat triangle mesh of a polygon with holes (outer ring first): (V, 3) float32, (F, 3) uint32.

    Constrained Delaunay triangulation (shapely/GEOS), so concave outlines and holes are filled right.
    Empty arrays for a degenerate polygon.
    """
    poly = Polygon(rings[0], list(rings[1:]))
    if poly.is_empty or poly.area <= 0:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32)
    tris = shapely.get_parts(shapely.constrained_delaunay_triangles(poly))
    coords = np.asarray([np.asarray(t.exterior.coords)[:3] for t in tris], dtype=float).reshape(-1, 3, 2)
    verts = np.column_stack([coords.reshape(-1, 2), np.full(len(coords) * 3, z)]).astype(np.float32)
    faces = np.arange(len(verts), dtype=np.uint32).reshape(-1, 3)
    # every triangle counter-clockwise seen from above (+z), so the lit side faces the camera
    a, b, c = coords[:, 0], coords[:, 1], coords[:, 2]
    cw = ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])) < 0
    faces[cw] = faces[cw][:, ::-1]
    return verts, faces


def _outline(rings: Sequence[NDArray[np.float64]], z: float) -> NDArray[np.float32]:
    segs = []
    for r in rings:
        p = np.column_stack([r, np.full(len(r), z)])
        segs.append(np.stack([p, np.roll(p, -1, axis=0)], axis=1))
    return np.concatenate(segs).astype(np.float32)


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name) or "_"


class SafetyLayer:
    """The ``/safety`` scene nodes of one map (module docstring). scene_api: ``server.scene``."""

    def __init__(self, scene_api: Any, settings: LiveMapSettings) -> None:
        self.api = scene_api
        self.settings = settings
        self.fence_nodes: list[Any] = []
        self.fences_key: object = None
        self.fence_ids: list[str] = []
        self.robot_capacity = 0
        self.ring_capacity = 0
        self.robot_labels: dict[str, Any] = {}
        self.highlighted: dict[str, str] = {}  # person id -> 'danger' | 'alert' (the last frame's)

    # ------------------------------------------------------------------ fences

    def draw_fences(self, fences: Sequence[FenceView]) -> None:
        """Replace the fences drawn before with ``fences``."""
        for node in reversed(self.fence_nodes):
            node.remove()
        self.fence_nodes = []
        s = self.settings
        for i, f in enumerate(fences):
            verts, faces = fence_mesh(f.rings)
            if len(faces) == 0:
                continue
            col = fence_color(f.kind)
            base = f"/safety/fences/{i}"
            self.fence_nodes.append(
                self.api.add_mesh_simple(
                    base, verts, faces, color=col, opacity=s.fence_opacity, side="double",
                    flat_shading=True, cast_shadow=False, receive_shadow=False,
                )
            )  # fmt: skip
            self.fence_nodes.append(
                self.api.add_line_segments(
                    f"{base}/outline", _outline(f.rings, OUTLINE_Z), col, thickness=s.fence_outline_m
                )
            )
            c = f.rings[0].mean(axis=0)
            self.fence_nodes.append(
                self.api.add_label(f"{base}/name", f.name or f.id, position=(c[0], c[1], 0.1))
            )
        self.fence_ids = [f.id for f in fences]

    # ------------------------------------------------------------------ robots

    def _build_robot_nodes(self, n: int) -> None:
        s = self.settings
        ident = np.tile(np.array([1.0, 0, 0, 0], dtype=np.float32), (n, 1))
        zeros3 = np.zeros((n, 3), dtype=np.float32)
        grey = np.tile(np.array(STALE_COLOR, dtype=np.uint8), (n, 1))
        v, f = cylinder_mesh(1.0, s.robot_height_m, segments=32)
        self.robot_discs = self.api.add_batched_meshes_simple(
            "/safety/robots/discs", v, f, ident, zeros3, batched_scales=zeros3, batched_colors=grey,
            lod="off", flat_shading=True, cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        v, f = arrow_mesh(1.0, 0.8)
        self.robot_arrows = self.api.add_batched_meshes_simple(
            "/safety/robots/arrows", v, f, ident, zeros3, batched_scales=zeros3,
            batched_colors=np.tile(np.array((255, 255, 255), dtype=np.uint8), (n, 1)),
            lod="off", side="double", flat_shading=True, cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        self.robot_capacity = n

    def draw_robots(self, robots: Sequence[RobotView]) -> None:
        """Move and colour the robot markers (inside ``server.atomic()``); grows the batch by doubling."""
        s = self.settings
        n = len(robots)
        if n > self.robot_capacity or self.robot_capacity == 0:
            cap = max(self.robot_capacity, 8)
            while cap < n:
                cap *= 2
            self._build_robot_nodes(cap)
        cap = self.robot_capacity
        pos = np.zeros((cap, 3), dtype=np.float32)
        scale = np.zeros((cap, 3), dtype=np.float32)
        colors = np.tile(np.array(STALE_COLOR, dtype=np.uint8), (cap, 1))
        a_pos = np.zeros((cap, 3), dtype=np.float32)
        a_scale = np.zeros((cap, 3), dtype=np.float32)
        heading = np.zeros(cap)
        for i, r in enumerate(robots):
            pos[i] = (r.x, r.y, 0.0)
            scale[i] = (r.radius_m, r.radius_m, 1.0)
            stale = r.data_age_s > s.stale_after_s
            colors[i] = STALE_COLOR if stale else (ROBOT_ALERT_COLOR if r.in_alert else ROBOT_COLOR)
            if math.isfinite(r.heading):
                heading[i] = r.heading
                a_pos[i] = (r.x - 0.5 * r.radius_m * math.cos(r.heading),
                            r.y - 0.5 * r.radius_m * math.sin(r.heading), s.robot_height_m + 0.01)  # fmt: skip
                a_scale[i] = (r.radius_m, r.radius_m, 1.0)
        self.robot_discs.batched_positions = pos
        self.robot_discs.batched_scales = scale
        self.robot_discs.batched_colors = colors
        self.robot_arrows.batched_positions = a_pos
        self.robot_arrows.batched_wxyzs = yaw_wxyz(heading)
        self.robot_arrows.batched_scales = a_scale
        seen = set()
        for r in robots:
            seen.add(r.id)
            p = (r.x, r.y - r.radius_m - 0.2, s.robot_height_m)  # under the robot: persons are labelled above
            lab = self.robot_labels.get(r.id)
            if lab is None:
                self.robot_labels[r.id] = self.api.add_label(
                    f"/safety/robots/labels/{_safe(r.id)}", r.id, position=p, anchor="top-center"
                )
            else:
                lab.position = p
        for rid in [k for k in self.robot_labels if k not in seen]:
            self.robot_labels.pop(rid).remove()

    # ------------------------------------------------------------------ highlights

    def draw_highlights(
        self, shown: Sequence[MapPerson], in_danger: frozenset[str], in_alert: frozenset[str]
    ) -> None:
        """A ring around every shown person inside a danger fence or in a proximity alert (an alert wins
        the colour: it is about a moving robot)."""
        s = self.settings
        marked = [(v, "alert" if v.person_id in in_alert else "danger") for v in shown
                  if v.person_id in in_alert or v.person_id in in_danger]  # fmt: skip
        n = len(marked)
        if n > self.ring_capacity or self.ring_capacity == 0:
            cap = max(self.ring_capacity, 16)
            while cap < n:
                cap *= 2
            v, f = ring_mesh(s.highlight_ring_width)
            ident = np.tile(np.array([1.0, 0, 0, 0], dtype=np.float32), (cap, 1))
            zeros3 = np.zeros((cap, 3), dtype=np.float32)
            self.rings = self.api.add_batched_meshes_simple(
                "/safety/highlights", v, f, ident, zeros3, batched_scales=zeros3,
                batched_colors=np.tile(np.array(DANGER_RING_COLOR, np.uint8), (cap, 1)),
                lod="off", side="double", flat_shading=True, cast_shadow=False, receive_shadow=False,
            )  # fmt: skip
            self.ring_capacity = cap
        cap = self.ring_capacity
        pos = np.zeros((cap, 3), dtype=np.float32)
        scale = np.zeros((cap, 3), dtype=np.float32)
        colors = np.tile(np.array(DANGER_RING_COLOR, np.uint8), (cap, 1))
        for i, (v, why) in enumerate(marked):
            pos[i] = (v.x, v.y, RING_Z)
            scale[i] = (s.highlight_radius_m, s.highlight_radius_m, 1.0)
            colors[i] = ALERT_RING_COLOR if why == "alert" else DANGER_RING_COLOR
        self.rings.batched_positions = pos
        self.rings.batched_scales = scale
        self.rings.batched_colors = colors
        self.highlighted = {v.person_id: why for v, why in marked}

    def draw(self, view: SafetyView | None, shown: Sequence[MapPerson], live: bool) -> None:
        """One frame: fences when they changed; robots and highlights when ``live`` (not in replay)."""
        view = view or SafetyView()
        if view.fences_key is not self.fences_key or (not view.fences and self.fence_nodes):
            self.fences_key = view.fences_key
            self.draw_fences(view.fences)
        self.draw_robots(view.robots if live else ())
        empty: frozenset[str] = frozenset()
        self.draw_highlights(shown, view.in_danger if live else empty, view.in_alert if live else empty)

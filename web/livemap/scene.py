"""The live map's scene: the floor and the persons, as a handle over ``server.scene`` (after viser).

Scene layout (global frame, metres, z up; ../shared/DESIGN.md):

- ``/floor``: optional floor-plan image (under the grid), the grid, racks as boxes, zones as outlines,
  anchors as pillars with their ids (:mod:`web.livemap.floorplan`).
- ``/persons``: one batched mesh each for the bodies, the heading arrows and the 2-sigma ellipses (so
  300 persons cost three scene nodes, not 900), one label per person, one line-segment node for all
  trails.
- ``/layers``: raw UWB fixes, the PDR-only track and rejected (gated) fixes, each switchable.

:class:`MapScene` draws what it is given; it does not know where the persons come from.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracker.types import Site
from web.livemap.floorplan import draw_floor
from web.livemap.geometry import (
    arrow_mesh,
    cylinder_mesh,
    ellipse_axes_batch,
    ring_mesh,
    trail_points,
    yaw_wxyz,
)
from web.livemap.settings import GATED_COLOR, PERSON_PALETTE, RGB, STALE_COLOR, LiveMapSettings
from web.views import MapPerson

LAYERS = ("uwb", "pdr", "gated")


def person_label(view: MapPerson, stale: bool) -> str:
    """The label text: name, activity, speed, seconds since the last data."""
    speed = f"{view.speed:.1f} m/s" if math.isfinite(view.speed) else "– m/s"
    age = view.data_age_s
    age_txt = f"{age:.0f} s" if math.isfinite(age) else "?"
    state = "no data" if stale else view.activity
    return f"{view.name} · {state} · {speed} · {age_txt}"


def _safe(name: str) -> str:
    """A scene-node name part from any id (no slashes)."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name) or "_"


class MapScene:
    """The scene nodes of one map: floor, batched person markers, labels, trails and layers.

    scene_api: ``server.scene`` of a started viser server.  floorplan_dir: base for a relative
    floor-plan path.  Attributes are the viser handles (``bodies``, ``arrows``, ``ellipses``,
    ``trails``, ``uwb_layer``, ``pdr_layer``, ``gated_layer``, ``labels`` by person id,
    ``floor_nodes``) and ``extent``, the GF rectangle the top view frames.
    """

    def __init__(self, scene_api: Any, settings: LiveMapSettings, floorplan_dir: Path | None = None) -> None:
        self.api = scene_api
        self.settings = settings
        self.floorplan_dir = floorplan_dir
        self.floor_nodes: list[Any] = []
        self.floorplan_rect: tuple[float, float, float, float] | None = None
        self.extent: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.capacity = 0
        self.colors: dict[str, int] = {}
        self.labels: dict[str, Any] = {}
        self.label_text: dict[str, str] = {}
        self.label_pos: dict[str, tuple[float, float, float]] = {}
        self.layers = dict.fromkeys(LAYERS, False)

    # ------------------------------------------------------------------ floor

    def draw_site(self, site: Site) -> None:
        """Draw ``site``'s floor, replacing the floor drawn before (persons are kept)."""
        for node in reversed(self.floor_nodes):  # children (labels) before their parents
            node.remove()
        floor = draw_floor(self.api, site, self.settings, self.floorplan_dir)
        self.floor_nodes = floor.nodes
        self.floorplan_rect = floor.floorplan_rect
        self.extent = floor.extent

    def build_person_nodes(self, capacity: int) -> None:
        """(Re)create the batched person nodes for ``capacity`` instances (grown by doubling)."""
        scene = self.api
        s = self.settings
        n = capacity
        zeros3 = np.zeros((n, 3), dtype=np.float32)
        ident = np.tile(np.array([1.0, 0, 0, 0], dtype=np.float32), (n, 1))
        hidden = np.zeros((n, 3), dtype=np.float32)
        grey = np.tile(np.array(STALE_COLOR, dtype=np.uint8), (n, 1))
        v, f = cylinder_mesh(s.body_radius_m, s.body_height_m)
        self.bodies = scene.add_batched_meshes_simple(
            "/persons/bodies", v, f, ident, zeros3, batched_scales=hidden, batched_colors=grey,
            lod="off", flat_shading=True, cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        v, f = arrow_mesh(s.arrow_length_m, 2.2 * s.body_radius_m)
        self.arrows = scene.add_batched_meshes_simple(
            "/persons/arrows", v, f, ident, zeros3, batched_scales=hidden, batched_colors=grey,
            lod="off", side="double", flat_shading=True, cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        v, f = ring_mesh(s.ellipse_ring_width)
        self.ellipses = scene.add_batched_meshes_simple(
            "/persons/ellipses", v, f, ident, zeros3, batched_scales=hidden, batched_colors=grey,
            lod="off", side="double", opacity=0.8, cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        if self.capacity == 0:
            empty = np.zeros((0, 2, 3), dtype=np.float32)
            self.trails = scene.add_line_segments("/persons/trails", empty, (0, 0, 0), thickness=0.08)
            nopts = np.zeros((0, 3), dtype=np.float32)
            fx = s.fix_point_size_m
            self.uwb_layer = scene.add_point_cloud(
                "/layers/uwb", nopts, (0, 0, 0), point_size=fx, precision="float32", visible=False
            )
            self.pdr_layer = scene.add_line_segments(
                "/layers/pdr", empty, (0, 0, 0), thickness=0.1, visible=False
            )
            self.gated_layer = scene.add_point_cloud(
                "/layers/gated",
                nopts,
                GATED_COLOR,
                point_size=1.5 * fx,
                point_shape="diamond",
                precision="float32",
                visible=False,
            )
        self.capacity = n

    # ------------------------------------------------------------------ persons

    def color(self, person_id: str) -> RGB:
        """The colour a person is drawn in (fixed while they stay on the map)."""
        idx = self.colors.get(person_id)
        if idx is None:
            used = set(self.colors.values())
            idx = next((i for i in range(len(PERSON_PALETTE)) if i not in used), len(self.colors))
            self.colors[person_id] = idx
        return PERSON_PALETTE[idx % len(PERSON_PALETTE)]

    def forget_colors_except(self, person_ids: set[str]) -> None:
        """Free the colours of persons no longer on the map (a newcomer may take them)."""
        for gone in [p for p in self.colors if p not in person_ids]:
            del self.colors[gone]

    def draw_persons(self, shown: Sequence[MapPerson]) -> int:
        """Move, colour and label the person markers for ``shown``; returns how many are stale.

        Call inside ``server.atomic()``. The batched nodes grow by doubling when ``shown`` outgrows them.
        """
        s = self.settings
        n = len(shown)
        stale_count = 0
        if n > self.capacity:
            cap = self.capacity
            while cap < n:
                cap *= 2
            self.build_person_nodes(cap)
        cap = self.capacity
        pos = np.zeros((cap, 3), dtype=np.float32)
        colors = np.tile(np.array(STALE_COLOR, dtype=np.uint8), (cap, 1))
        body_scale = np.zeros((cap, 3), dtype=np.float32)
        arrow_scale = np.zeros((cap, 3), dtype=np.float32)
        ell_scale = np.zeros((cap, 3), dtype=np.float32)
        headings = np.zeros(cap)
        ell_pos = np.zeros((cap, 3), dtype=np.float32)
        arrow_pos = np.zeros((cap, 3), dtype=np.float32)
        blocks = np.full((cap, 2, 2), np.nan)
        for i, v in enumerate(shown):
            stale = v.data_age_s > s.stale_after_s
            stale_count += stale
            colors[i] = STALE_COLOR if stale else self.color(v.person_id)
            pos[i] = (v.x, v.y, 0.0)
            body_scale[i] = 1.0
            if math.isfinite(v.heading):
                headings[i] = v.heading
                arrow_scale[i] = 1.0
                arrow_pos[i] = (v.x, v.y, s.body_height_m + 0.01)
            if v.cov is not None:
                c = np.asarray(v.cov, dtype=float)
                if c.ndim == 2 and c.shape[0] >= 2 and c.shape[1] >= 2:
                    blocks[i] = c[:2, :2]
        major, minor, ell_angle, ok = ellipse_axes_batch(blocks, s.ellipse_sigma)
        ell_scale[ok, 0] = np.maximum(major[ok], s.ellipse_min_m)
        ell_scale[ok, 1] = np.maximum(minor[ok], s.ellipse_min_m)
        ell_scale[ok, 2] = 1.0
        ell_pos[ok, :2] = pos[ok, :2]
        ell_pos[ok, 2] = 0.04
        self.bodies.batched_positions = pos
        self.bodies.batched_scales = body_scale
        self.bodies.batched_colors = colors
        self.arrows.batched_positions = arrow_pos
        self.arrows.batched_wxyzs = yaw_wxyz(headings)
        self.arrows.batched_scales = arrow_scale
        self.arrows.batched_colors = colors
        self.ellipses.batched_positions = ell_pos
        self.ellipses.batched_wxyzs = yaw_wxyz(ell_angle)
        self.ellipses.batched_scales = ell_scale
        self.ellipses.batched_colors = colors
        self._update_labels(shown)
        return stale_count

    def _update_labels(self, shown: Sequence[MapPerson]) -> None:
        """Create, move, re-text and remove labels. Moving a label costs a message each, so at most
        ``label_moves_per_frame`` labels move per frame: those that moved furthest since they were
        last sent (with 300 walking persons each label is then sent every other frame)."""
        s = self.settings
        seen = set()
        moves: list[tuple[float, str, tuple[float, float, float]]] = []
        for v in shown:
            seen.add(v.person_id)
            text = person_label(v, v.data_age_s > s.stale_after_s)
            lab = self.labels.get(v.person_id)
            p = (v.x, v.y + s.label_offset_y_m, s.label_height_m)
            if lab is None:
                lab = self.api.add_label(
                    f"/persons/labels/{_safe(v.person_id)}", text, position=p, anchor="bottom-center"
                )
                self.labels[v.person_id] = lab
                self.label_text[v.person_id] = text
                self.label_pos[v.person_id] = p
                continue
            if self.label_text[v.person_id] != text:
                lab.text = text
                self.label_text[v.person_id] = text
            old = self.label_pos[v.person_id]
            d = math.hypot(p[0] - old[0], p[1] - old[1])
            if d > s.label_min_move_m:
                moves.append((d, v.person_id, p))
        if len(moves) > s.label_moves_per_frame:
            moves.sort(reverse=True)
            moves = moves[: s.label_moves_per_frame]
        for _, pid, p in moves:
            self.labels[pid].position = p
            self.label_pos[pid] = p
        for pid in [p for p in self.labels if p not in seen]:
            self.labels.pop(pid).remove()
            self.label_text.pop(pid, None)
            self.label_pos.pop(pid, None)

    def draw_trails_and_layers(self, shown: Sequence[MapPerson], trail_s: float) -> None:
        """Send every trail of the last ``trail_s`` seconds and the layers switched on (inside ``atomic()``)."""
        s = self.settings
        segs, cols = [], []
        for v in shown:
            tr = trail_points(v, trail_s, s.trail_max_points)
            if len(tr) < 2:
                continue
            p3 = np.column_stack([tr, np.full(len(tr), 0.05)])
            segs.append(np.stack([p3[:-1], p3[1:]], axis=1))
            col = STALE_COLOR if v.data_age_s > s.stale_after_s else self.color(v.person_id)
            cols.append(np.broadcast_to(np.array(col, dtype=np.uint8), (len(tr) - 1, 2, 3)))
        self.trails.points = (
            np.concatenate(segs).astype(np.float32) if segs else np.zeros((0, 2, 3), np.float32)
        )
        self.trails.colors = np.concatenate(cols) if cols else np.zeros((0, 2, 3), np.uint8)
        if self.layers["uwb"]:
            pts, pc = self._points_of(shown, "uwb_fixes", lighten=0.45)
            self.uwb_layer.points, self.uwb_layer.colors = pts, pc
        if self.layers["gated"]:
            pts, _ = self._points_of(shown, "gated_fixes", lighten=0.0)
            self.gated_layer.points = pts
            self.gated_layer.colors = np.tile(np.array(GATED_COLOR, np.uint8), (len(pts), 1))
        if self.layers["pdr"]:
            psegs, pcols = [], []
            for v in shown:
                if v.pdr_trail is None or len(v.pdr_trail) < 2:
                    continue
                tr = np.asarray(v.pdr_trail, dtype=float)[-s.trail_max_points :]
                p3 = np.column_stack([tr[:, :2], np.full(len(tr), 0.06)])
                psegs.append(np.stack([p3[:-1], p3[1:]], axis=1))
                dark = (np.array(self.color(v.person_id)) * 0.5).astype(np.uint8)
                pcols.append(np.broadcast_to(dark, (len(tr) - 1, 2, 3)))
            self.pdr_layer.points = (
                np.concatenate(psegs).astype(np.float32) if psegs else np.zeros((0, 2, 3), np.float32)
            )
            self.pdr_layer.colors = np.concatenate(pcols) if pcols else np.zeros((0, 2, 3), np.uint8)

    def _points_of(self, shown: Sequence[MapPerson], attr: str, lighten: float) -> tuple[NDArray, NDArray]:
        pts, cols = [], []
        for v in shown:
            a = getattr(v, attr)
            if a is None or len(a) == 0:
                continue
            a = np.asarray(a, dtype=float).reshape(len(a), -1)[:, :2]
            pts.append(np.column_stack([a, np.full(len(a), 0.08)]))
            c = np.array(self.color(v.person_id), dtype=float)
            c = c + lighten * (255.0 - c)
            cols.append(np.tile(c.astype(np.uint8), (len(a), 1)))
        if not pts:
            return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)
        return np.concatenate(pts).astype(np.float32), np.concatenate(cols)

    def show_layer(self, layer: str, on: bool) -> None:
        """Show or hide a layer ('uwb', 'pdr' or 'gated'); its geometry is sent with the next trails."""
        if layer not in self.layers:
            raise KeyError(layer)
        self.layers[layer] = on
        node = {"uwb": self.uwb_layer, "pdr": self.pdr_layer, "gated": self.gated_layer}[layer]
        node.visible = on

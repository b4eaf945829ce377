"""Fences: omlox Fence bodies checked into :class:`Fence` values, and signed distances to many fences.

A fence's region is a GeoJSON ``Polygon`` in site metres (crs ``local``; holes allowed) or a ``Point``
with a ``radius`` (m). :func:`parse_fence` rejects a bad body with :class:`FenceError`, a
``ValueError`` that names the field (``region.coordinates[0][2]``, ``exit_tolerance``) and the reason.
:class:`FenceGeometry` gives the signed distance of every person to every fence in one numpy pass
(negative inside), which is what the hysteresis works on.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.validation import explain_validity

Ring = tuple[tuple[float, float], ...]

#: The omlox hysteresis fields and their attribute on :class:`Fence` (all optional, >= 0, seconds or m).
HYSTERESIS_FIELDS = {
    "exit_tolerance": "exit_tolerance_m",
    "tolerance_timeout": "tolerance_timeout_s",
    "exit_delay": "exit_delay_s",
}
#: Longest fence id or name accepted (characters): ids end up in URLs, names on the map.
MAX_LABEL_CHARS = 200


class FenceError(ValueError):
    """A fence body that cannot be used: ``field`` is the JSON path, ``reason`` says why."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


@dataclass(frozen=True)
class Fence:
    """One fence (omlox Fence). Coordinates in site metres (GF).

    rings: polygon rings (outer first, then holes), each without the closing point repeated; empty
    for a circle.  center, radius_m: the circle (``Point`` region) or None.
    exit_tolerance_m (m), tolerance_timeout_s (s), exit_delay_s (s): the fence's hysteresis, None for
    the :class:`~tracker.safety.settings.SafetySettings` default.  kind: 'danger', 'restricted',
    'work' or any label.
    """

    id: str
    name: str
    kind: str
    rings: tuple[Ring, ...] = ()
    center: tuple[float, float] | None = None
    radius_m: float | None = None
    exit_tolerance_m: float | None = None
    tolerance_timeout_s: float | None = None
    exit_delay_s: float | None = None
    properties: Mapping[str, Any] = field(default_factory=dict, hash=False)

    @property
    def is_circle(self) -> bool:
        return self.center is not None

    def region(self) -> dict[str, Any]:
        """The GeoJSON region."""
        if self.center is not None:
            return {"type": "Point", "coordinates": [self.center[0], self.center[1]]}
        return {
            "type": "Polygon",
            "coordinates": [[[x, y] for x, y in (*ring, ring[0])] for ring in self.rings],
        }

    def to_omlox(self) -> dict[str, Any]:
        """The omlox Fence object (hysteresis in seconds and metres; unset fields omitted)."""
        d: dict[str, Any] = {
            "id": self.id,
            "name": self.name,
            "crs": "local",
            "region": self.region(),
            "kind": self.kind,
            "properties": dict(self.properties),
        }
        if self.radius_m is not None:
            d["radius"] = self.radius_m
        for key, attr in HYSTERESIS_FIELDS.items():
            v = getattr(self, attr)
            if v is not None:
                d[key] = v
        return d

    def shape(self) -> shapely.Geometry:
        """The shapely geometry (a circle as a 64-gon buffer), for drawing and reports."""
        if self.center is not None:
            assert self.radius_m is not None
            return shapely.Point(self.center).buffer(self.radius_m, quad_segs=16)
        return Polygon(self.rings[0], self.rings[1:])


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise FenceError(where, f"must be a number, got {type(v).__name__}")
    f = float(v)
    if not math.isfinite(f):
        raise FenceError(where, f"must be finite, got {v!r}")
    return f


def _point(v: Any, where: str) -> tuple[float, float]:
    if not isinstance(v, (list, tuple)) or not 2 <= len(v) <= 3:
        raise FenceError(where, "must be a position [x, y] (or [x, y, z]) in metres")
    return (_number(v[0], f"{where}[0]"), _number(v[1], f"{where}[1]"))


def _label(v: Any, where: str) -> str:
    if not isinstance(v, str) or not v.strip():
        raise FenceError(where, "must be a non-empty string")
    if len(v) > MAX_LABEL_CHARS:
        raise FenceError(where, f"must be at most {MAX_LABEL_CHARS} characters")
    return v


def _ring(v: Any, where: str) -> Ring:
    if not isinstance(v, (list, tuple)):
        raise FenceError(where, "must be a list of positions")
    pts = [_point(p, f"{where}[{i}]") for i, p in enumerate(v)]
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts.pop()
    distinct = list(dict.fromkeys(pts))
    if len(distinct) < 3:
        raise FenceError(where, f"a polygon ring needs at least 3 distinct points, got {len(distinct)}")
    return tuple(pts)


def parse_region(
    region: Any, radius: Any = None, where: str = "region"
) -> tuple[tuple[Ring, ...], tuple[float, float] | None, float | None]:
    """Check a GeoJSON region: (rings, None, None) for a Polygon, ((), center, radius) for a Point."""
    if not isinstance(region, Mapping):
        raise FenceError(where, "must be a GeoJSON Polygon or Point object")
    kind = region.get("type")
    coords = region.get("coordinates")
    if kind == "Point":
        center = _point(coords, f"{where}.coordinates")
        r = radius if radius is not None else region.get("radius")
        rwhere = "radius" if radius is not None else f"{where}.radius"
        if r is None:
            raise FenceError("radius", "a Point region needs a radius (m)")
        rm = _number(r, rwhere)
        if rm <= 0:
            raise FenceError(rwhere, f"must be > 0 m, got {rm}")
        return (), center, rm
    if kind != "Polygon":
        raise FenceError(f"{where}.type", f"must be 'Polygon' or 'Point', got {kind!r}")
    if not isinstance(coords, (list, tuple)) or not coords:
        raise FenceError(f"{where}.coordinates", "must be a list of rings (outer ring first)")
    rings = tuple(_ring(r, f"{where}.coordinates[{i}]") for i, r in enumerate(coords))
    poly = Polygon(rings[0], rings[1:])
    if not poly.is_valid:
        why = explain_validity(poly)
        reason = "self-intersecting polygon" if "Self-intersection" in why else "invalid polygon"
        raise FenceError(f"{where}.coordinates", f"{reason} ({why})")
    if poly.area <= 0:
        raise FenceError(f"{where}.coordinates", "polygon has no area")
    return rings, None, None


def parse_fence(fence_id: str, body: Any, default_kind: str = "zone") -> Fence:
    """An omlox Fence body (the HTTP PUT body) checked into a :class:`Fence`.

    Fields: ``name``, ``region`` (Polygon, or Point with ``radius`` m), ``crs`` ('local' only),
    ``kind`` (also read from ``properties.kind``), ``exit_tolerance`` (m), ``tolerance_timeout`` (s),
    ``exit_delay`` (s), ``properties`` (object). Unknown fields are ignored, as omlox clients send more.
    Raises :class:`FenceError` naming the first bad field.
    """
    fid = _label(fence_id, "id")
    if not isinstance(body, Mapping):
        raise FenceError("body", "must be a JSON object")
    crs = body.get("crs", "local")
    if crs != "local":
        raise FenceError("crs", f"only 'local' (site metres) is supported, got {crs!r}")
    props = body.get("properties", {})
    if props is None:
        props = {}
    if not isinstance(props, Mapping):
        raise FenceError("properties", "must be an object")
    name = _label(body["name"], "name") if body.get("name") is not None else fid
    raw_kind = body.get("kind", props.get("kind"))
    kind = _label(raw_kind, "kind") if raw_kind is not None else default_kind
    rings, center, radius = parse_region(body.get("region"), body.get("radius"))
    hyst: dict[str, float] = {}
    for key, attr in HYSTERESIS_FIELDS.items():
        v = body.get(key)
        if v is None:
            continue
        f = _number(v, key)
        if f < 0:
            raise FenceError(key, f"must be >= 0, got {f}")
        hyst[attr] = f
    return Fence(
        id=fid,
        name=name,
        kind=kind,
        rings=rings,
        center=center,
        radius_m=radius,
        properties=dict(props),
        **hyst,
    )


def fences_from_site_zones(zones: Iterable[Mapping[str, Any]], default_kind: str = "zone") -> list[Fence]:
    """The site JSON's ``zones`` (``{"name", "polygon": [[x, y], ...], "kind"?, ...}``) as fences.

    A zone with an omlox ``region`` is read as a fence body. Fence id: ``zone:<name>`` (or
    ``zone:<index>`` without a name). Raises :class:`FenceError` naming ``zones[i].<field>``.
    """
    out: list[Fence] = []
    for i, z in enumerate(zones):
        name = z.get("name") if isinstance(z.get("name"), str) and z.get("name") else None
        fid = z.get("id") if isinstance(z.get("id"), str) and z.get("id") else f"zone:{name or i}"
        body = dict(z)
        if "region" not in body:
            body["region"] = {"type": "Polygon", "coordinates": [body.get("polygon")]}
        try:
            f = parse_fence(fid, body, default_kind)
        except FenceError as e:
            field_ = e.field.replace("region.coordinates[0]", "polygon") if "region" not in z else e.field
            raise FenceError(f"zones[{i}].{field_}", e.reason) from None
        out.append(f)
    return out


class FenceGeometry:
    """Signed distances from many points to many fences at once (m; negative inside).

    Polygon edges of all fences are stacked into one array; a point's distance to a fence is its
    smallest distance to the fence's edges, and its side is the even–odd crossing count of a ray
    toward +x over those edges. Circles: ``|p − c| − r``. Cost per call: O(points × edges).
    """

    def __init__(self, fences: Sequence[Fence]) -> None:
        self.fences = tuple(fences)
        a: list[tuple[float, float]] = []
        b: list[tuple[float, float]] = []
        starts: list[int] = []
        self._poly_cols: list[int] = []
        circ_c: list[tuple[float, float]] = []
        circ_r: list[float] = []
        self._circ_cols: list[int] = []
        for j, f in enumerate(self.fences):
            if f.center is not None:
                circ_c.append(f.center)
                circ_r.append(float(f.radius_m or 0.0))
                self._circ_cols.append(j)
                continue
            starts.append(len(a))
            self._poly_cols.append(j)
            for ring in f.rings:
                a.extend(ring)
                b.extend((*ring[1:], ring[0]))
        self._a = np.array(a, dtype=float).reshape(-1, 2)
        self._d = np.array(b, dtype=float).reshape(-1, 2) - self._a
        self._len2 = np.maximum(np.einsum("ij,ij->i", self._d, self._d), 1e-18)
        self._starts = np.array(starts, dtype=np.intp)
        self._circ_c = np.array(circ_c, dtype=float).reshape(-1, 2)
        self._circ_r = np.array(circ_r, dtype=float)

    def signed_distance(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        """(P, F) signed distance (m) of points (x, y: (P,) m, GF) to each fence; negative inside."""
        x = np.asarray(x, dtype=float)[:, None]
        y = np.asarray(y, dtype=float)[:, None]
        out = np.empty((x.shape[0], len(self.fences)))
        if self._poly_cols:
            ax, ay = self._a[:, 0], self._a[:, 1]
            dx, dy = self._d[:, 0], self._d[:, 1]
            rx, ry = x - ax, y - ay
            t = np.clip((rx * dx + ry * dy) / self._len2, 0.0, 1.0)  # projection onto the edge
            ex, ey = rx - t * dx, ry - t * dy
            dist = np.sqrt(np.minimum.reduceat(ex * ex + ey * ey, self._starts, axis=1))
            by = ay + dy
            straddle = (ay > y) != (by > y)
            with np.errstate(divide="ignore", invalid="ignore"):
                x_cross = ax + (y - ay) * dx / np.where(dy == 0, 1.0, dy)
            crossings = np.add.reduceat((straddle & (x < x_cross)).astype(np.int32), self._starts, axis=1)
            out[:, self._poly_cols] = np.where(crossings % 2 == 1, -dist, dist)
        if self._circ_cols:
            cx, cy = self._circ_c[:, 0], self._circ_c[:, 1]
            out[:, self._circ_cols] = np.hypot(x - cx, y - cy) - self._circ_r
        return out

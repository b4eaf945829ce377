"""The live warehouse map: one viser server showing the floor and every tracked person.

The map reads *snapshots* (``PersonView`` values, copies made by the server's runtime) from a
callable at up to ``update_hz`` and never touches a tracker. Each frame's scene changes are grouped in
``server.atomic()`` so a browser applies them together.

Scene layout (global frame, metres, z up; ../shared/DESIGN.md):

- ``/floor``: optional floor-plan image (under the grid), the grid, racks as boxes, zones as outlines,
  anchors as pillars with their ids.
- ``/persons``: one batched mesh each for the bodies, the heading arrows and the 2-sigma ellipses (so
  300 persons cost three scene nodes, not 900), one label per person, one line-segment node for all
  trails.
- ``/layers``: raw UWB fixes, the PDR-only track and rejected (gated) fixes, each switchable.

The GUI panel holds the persons list (select, centre, follow), the "top view" button, layer toggles,
trail length, and session replay (choose a stored session, play, pause, speed, scrub) read through
callables the server provides.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from tracker.types import Site

log = logging.getLogger(__name__)

RGB = tuple[int, int, int]

#: Person colours: saturated, far from grey (stale persons), from the anchor amber and from each other.
PERSON_PALETTE: tuple[RGB, ...] = (
    (31, 119, 230),  # blue
    (220, 30, 40),  # red
    (30, 170, 50),  # green
    (150, 60, 210),  # purple
    (0, 190, 210),  # cyan
    (235, 70, 180),  # pink
    (120, 90, 30),  # brown
    (0, 90, 90),  # teal
    (150, 190, 0),  # lime
    (20, 20, 140),  # navy
    (200, 0, 110),  # magenta
    (80, 140, 130),  # sea green
)
ANCHOR_COLOR: RGB = (255, 160, 0)
RACK_COLOR: RGB = (135, 140, 160)
ZONE_COLOR: RGB = (60, 160, 60)
STALE_COLOR: RGB = (165, 165, 165)
GATED_COLOR: RGB = (0, 0, 0)
NO_SESSION = "(live)"
NOBODY = "(nobody)"


@dataclass(frozen=True, eq=False)
class PersonView:
    """What the map shows of one person: a copy, safe to read from any thread.

    person_id: stable id (registry).  name: shown in the label and the persons list.
    x, y: metres, GF (fused estimate).  heading: rad, CCW from +x.
    cov: (3, 3) covariance of [x, y, heading] or (2, 2) of [x, y]; None or NaN when unknown.
    activity: 'still' | 'motion' | 'unknown'.  speed: m/s.
    data_age_s: seconds since the newest data from any of the person's sources.
    trail: (K, 2) GF positions of the last seconds, oldest first.
    trail_age_s: (K,) seconds before now of each trail point; None spreads them evenly over 60 s.
    uwb_fixes: (M, 2) recent raw UWB fixes; pdr_trail: (P, 2) the PDR-only track;
    gated_fixes: (G, 2) UWB fixes the filter rejected. Each optional.
    """

    person_id: str
    name: str
    x: float
    y: float
    heading: float = float("nan")
    cov: NDArray[np.float64] | None = None
    activity: str = "unknown"
    speed: float = float("nan")
    data_age_s: float = 0.0
    trail: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    trail_age_s: NDArray[np.float64] | None = None
    uwb_fixes: NDArray[np.float64] | None = None
    pdr_trail: NDArray[np.float64] | None = None
    gated_fixes: NDArray[np.float64] | None = None


@dataclass(frozen=True, eq=False)
class ReplayTrack:
    """One person's stored track in a session, for replay.

    t_ns: (N,) int64 epoch ns, increasing.  xy: (N, 2) GF metres.  heading: (N,) rad.
    activity: N labels or empty.  pdr_t_ns/pdr_xy, uwb_t_ns/uwb_xy: the PDR-only and UWB-only tracks.
    """

    person_id: str
    name: str
    t_ns: NDArray[np.int64]
    xy: NDArray[np.float64]
    heading: NDArray[np.float64]
    activity: tuple[str, ...] = ()
    pdr_t_ns: NDArray[np.int64] | None = None
    pdr_xy: NDArray[np.float64] | None = None
    uwb_t_ns: NDArray[np.int64] | None = None
    uwb_xy: NDArray[np.float64] | None = None


@dataclass(frozen=True, eq=False)
class ReplaySession:
    """A stored session's tracks (what ``load_session`` returns)."""

    session_id: str
    tracks: tuple[ReplayTrack, ...]

    def span_ns(self) -> tuple[int, int]:
        """(first, last) time of any track, epoch ns; (0, 0) when empty."""
        ts = [t for tr in self.tracks for t in (tr.t_ns[:1].tolist() + tr.t_ns[-1:].tolist())]
        return (min(ts), max(ts)) if ts else (0, 0)


@dataclass(frozen=True)
class LiveMapSettings:
    """Every threshold and size of the map, named.

    update_hz: frames per second at most.  trail_hz: how often trails and layers are re-sent.
    stale_after_s: data age after which a person turns grey.  remove_after_s: ... leaves the map.
    trail_s: default trail length (GUI slider up to trail_max_s).  trail_max_points: decimation.
    ellipse_sigma: k of the k-sigma uncertainty ellipse.  ellipse_min_m: smallest drawn semi-axis.
    body_radius_m / body_height_m: the person marker (a pillar).  arrow_length_m: heading arrow.
    label_height_m: label anchor above the floor; label_offset_y_m: and toward +y, so that in the top
    view the label sits above the marker instead of on it.  label_min_move_m: smaller moves are not sent.
    label_moves_per_frame: most labels moved per frame (the furthest-moved first).  view_margin_m: border around the site in top view.
    top_view_fov_rad: vertical field of view of the top view (narrow: nearly orthographic, so racks
    do not lean outwards).
    panel_width_px: canvas width the GUI panel covers (the top view frames the site beside it).
    list_rows: persons shown in the GUI list (the rest are counted).  list_hz: list refresh rate.
    site_check_s: how often ``site_source`` is asked for a new site.  sessions_refresh_s: how often
    the replay panel's session list is re-read.  reframe_window_s: after a browser connects, how long
    the top view follows changes of its canvas size.  empty_extent_m: half-size of
    the floor drawn for a site with no anchors or racks yet.
    """

    update_hz: float = 10.0
    trail_hz: float = 2.0
    stale_after_s: float = 5.0
    remove_after_s: float = 120.0
    trail_s: float = 60.0
    trail_max_s: float = 300.0
    trail_max_points: int = 120
    ellipse_sigma: float = 2.0
    ellipse_min_m: float = 0.05
    ellipse_ring_width: float = 0.08
    body_radius_m: float = 0.4
    body_height_m: float = 1.6
    arrow_length_m: float = 0.9
    label_height_m: float = 1.7
    label_offset_y_m: float = 0.6
    label_min_move_m: float = 0.01
    label_moves_per_frame: int = 150
    anchor_size_m: float = 0.4
    anchor_height_m: float = 1.5
    fix_point_size_m: float = 0.18
    view_margin_m: float = 3.0
    top_view_fov_rad: float = 30.0 * math.pi / 180.0
    aspect_fallback: float = 16.0 / 10.0
    follow_height_m: float = 18.0
    panel_width_px: float = 340.0
    list_rows: int = 25
    list_hz: float = 1.0
    site_check_s: float = 2.0
    sessions_refresh_s: float = 10.0
    reframe_window_s: float = 5.0
    empty_extent_m: float = 10.0
    replay_speeds: tuple[str, ...] = ("0.5x", "1x", "2x", "5x", "10x", "30x")


@dataclass
class FrameStats:
    """What one frame did (for tests and the benchmark)."""

    persons: int = 0
    stale: int = 0
    removed: int = 0
    trails_sent: bool = False
    seconds: float = 0.0


# ------------------------------------------------------------------------------------------- geometry


def _cylinder_mesh(radius: float, height: float, segments: int = 20) -> tuple[NDArray, NDArray]:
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


def _arrow_mesh(length: float, width: float, thickness: float = 0.05) -> tuple[NDArray, NDArray]:
    """A flat arrow head pointing along +x from the origin (a thin triangular prism)."""
    tri = np.array([[length, 0.0], [0.0, width / 2], [0.0, -width / 2]])
    verts = np.vstack([np.column_stack([tri, np.zeros(3)]), np.column_stack([tri, np.full(3, thickness)])])
    faces = [[0, 2, 1], [3, 4, 5], [0, 3, 4], [0, 4, 1], [1, 4, 5], [1, 5, 2], [2, 5, 3], [2, 3, 0]]
    return verts.astype(np.float32), np.asarray(faces, dtype=np.uint32)


def _ring_mesh(width: float, segments: int = 48) -> tuple[NDArray, NDArray]:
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


def _yaw_wxyz(yaw: NDArray[np.float64]) -> NDArray[np.float32]:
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
        pts = _zone_polygon(z)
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


def _zone_polygon(zone: dict[str, Any]) -> NDArray[np.float64] | None:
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


def person_label(view: PersonView, stale: bool) -> str:
    """The label text: name, activity, speed, seconds since the last data."""
    speed = f"{view.speed:.1f} m/s" if math.isfinite(view.speed) else "– m/s"
    age = view.data_age_s
    age_txt = f"{age:.0f} s" if math.isfinite(age) else "?"
    state = "no data" if stale else view.activity
    return f"{view.name} · {state} · {speed} · {age_txt}"


def trail_points(view: PersonView, trail_s: float, max_points: int, full_s: float = 60.0) -> NDArray:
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


def replay_views(
    session: ReplaySession, t_ns: int, trail_s: float, remove_after_s: float
) -> list[PersonView]:
    """Persons of a stored session as the map would have shown them at ``t_ns``.

    Position and heading interpolate linearly between stored poses; the trail is the track of the last
    ``trail_s``; data age is the time since the latest stored pose; a person is shown from the first
    pose until ``remove_after_s`` after the last. Speed is the mean over the last 2 s of track.
    """
    out: list[PersonView] = []
    speed_window_ns = 2_000_000_000
    for tr in session.tracks:
        t = np.asarray(tr.t_ns, dtype=np.int64)
        if len(t) == 0 or t_ns < t[0] or (t_ns - t[-1]) / 1e9 > remove_after_s:
            continue
        k = int(np.searchsorted(t, t_ns, side="right")) - 1
        if k < len(t) - 1:
            f = (t_ns - t[k]) / max(t[k + 1] - t[k], 1)
            xy = tr.xy[k] + f * (tr.xy[k + 1] - tr.xy[k])
            dh = math.atan2(
                math.sin(tr.heading[k + 1] - tr.heading[k]), math.cos(tr.heading[k + 1] - tr.heading[k])
            )
            heading = float(tr.heading[k] + f * dh)
            age = 0.0
        else:
            xy, heading, age = tr.xy[k], float(tr.heading[k]), (t_ns - t[k]) / 1e9
        lo = int(np.searchsorted(t, t_ns - int(trail_s * 1e9), side="left"))
        trail = np.vstack([tr.xy[lo : k + 1], xy[None, :]])
        trail_age = np.append((t_ns - t[lo : k + 1]) / 1e9, 0.0)
        j = int(np.searchsorted(t, t_ns - speed_window_ns, side="left"))
        if k > j:
            seg = np.diff(tr.xy[j : k + 1], axis=0)
            speed = float(np.hypot(seg[:, 0], seg[:, 1]).sum() / ((t[k] - t[j]) / 1e9))
        else:
            speed = 0.0

        def window(tt: NDArray | None, pts: NDArray | None) -> NDArray | None:
            if tt is None or pts is None or len(tt) == 0:
                return None
            a = np.searchsorted(tt, t_ns - int(trail_s * 1e9), side="left")
            b = np.searchsorted(tt, t_ns, side="right")
            return np.asarray(pts[a:b], dtype=float)

        out.append(
            PersonView(
                person_id=tr.person_id,
                name=tr.name,
                x=float(xy[0]),
                y=float(xy[1]),
                heading=heading,
                activity=tr.activity[k] if len(tr.activity) > k else "unknown",
                speed=speed,
                data_age_s=float(age),
                trail=trail,
                trail_age_s=trail_age,
                pdr_trail=window(tr.pdr_t_ns, tr.pdr_xy),
                uwb_fixes=window(tr.uwb_t_ns, tr.uwb_xy),
            )
        )
    return out


# ------------------------------------------------------------------------------------------- the map


class LiveMap:
    """A viser server showing ``site`` and the persons ``source()`` returns, updated at up to 10 Hz.

    site: the floor.  source: returns the current ``PersonView`` list (copies; called from the map's
    thread).  host/port: where the viser server listens.  sessions: returns ``[(session_id, label)]``
    of stored sessions; load_session: returns a ``ReplaySession`` (both optional; without them the
    replay panel is hidden).  site_source: returns the current site; checked every
    ``site_check_s`` and the floor redrawn when it changed.  floorplan_dir: base for a relative
    floor-plan path.
    """

    def __init__(
        self,
        site: Site,
        source: Callable[[], Sequence[PersonView]],
        host: str = "127.0.0.1",
        port: int = 8080,
        update_hz: float | None = None,
        *,
        settings: LiveMapSettings | None = None,
        sessions: Callable[[], Sequence[tuple[str, str]]] | None = None,
        load_session: Callable[[str], ReplaySession] | None = None,
        site_source: Callable[[], Site | None] | None = None,
        floorplan_dir: Path | None = None,
        title: str = "humantrack live map",
    ) -> None:
        s = settings or LiveMapSettings()
        if update_hz is not None:
            s = LiveMapSettings(**{**s.__dict__, "update_hz": float(update_hz)})
        self.settings = s
        self.site = site
        self.source = source
        self.host, self.port = host, port
        self.sessions_source = sessions
        self.load_session = load_session
        self.site_source = site_source
        self._last_site_check = time.monotonic()
        self._floor_nodes: list[Any] = []
        self.floorplan_dir = floorplan_dir
        self.title = title
        self.server: viser.ViserServer | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.RLock()
        self._colors: dict[str, int] = {}
        self._labels: dict[str, Any] = {}
        self._label_text: dict[str, str] = {}
        self._label_pos: dict[str, tuple[float, float, float]] = {}
        self._capacity = 0
        self._last_trail_t = -math.inf
        self._last_list_t = -math.inf
        self._frame_views: list[PersonView] = []
        self._follow: dict[int, str | None] = {}
        self._framed_size: dict[int, tuple[int, int]] = {}
        self._last_sessions_t = time.monotonic()
        self._extent: tuple[float, float, float, float] = site_extent(site)
        self._floorplan_rect: tuple[float, float, float, float] | None = None
        self._trail_s = s.trail_s
        self._layers = {"uwb": False, "pdr": False, "gated": False}
        self._replay: ReplaySession | None = None
        self._replay_t_ns = 0
        self._replay_playing = False
        self._replay_speed = 1.0
        self._last_tick = time.monotonic()
        self.frames = 0
        self.last_stats = FrameStats()
        self.frame_seconds: list[float] = []

    # ------------------------------------------------------------------ lifecycle

    @property
    def url(self) -> str:
        """Where a browser opens the map."""
        return f"http://{self.host}:{self.port}/"

    def start(self) -> LiveMap:
        """Start the viser server, draw the site, build the GUI and start the update thread."""
        if self.server is not None:
            return self
        server = viser.ViserServer(host=self.host, port=self.port, label=self.title, verbose=False)
        self.port = server.get_port()
        self.server = server
        server.scene.set_up_direction("+z")
        # Default lights without the environment map: colours on screen stay close to the palette
        # (the map is read by colour; reflections of the HDRI wash it out).
        server.scene.configure_environment_map(None)
        server.gui.configure_theme(control_width="medium", show_share_button=False)
        self._draw_site()
        self._build_person_nodes(capacity=16)
        self._build_gui()
        pos, look, up = top_view_camera(
            self._extent,
            self.settings.top_view_fov_rad,
            self.settings.aspect_fallback,
            self.settings.view_margin_m,
        )
        server.initial_camera.fov = self.settings.top_view_fov_rad
        self._initial_position = np.asarray(pos, dtype=float)
        server.initial_camera.position = pos
        server.initial_camera.look_at = look
        server.initial_camera.up = up
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="livemap", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the update thread and the viser server (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self) -> LiveMap:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        period = 1.0 / max(self.settings.update_hz, 1e-3)
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self.update_once()
            except Exception:  # a bad snapshot must not kill the map
                log.exception("live map frame failed")
            next_t += period
            delay = next_t - time.monotonic()
            if delay < 0:  # behind: skip frames rather than queue them
                next_t = time.monotonic()
                delay = 0.0
            self._stop.wait(delay)

    # ------------------------------------------------------------------ static scene

    def set_site(self, site: Site) -> None:
        """Show another site (the floor is removed and drawn again; persons are kept)."""
        with self._lock:
            self.site = site
            if self.server is None:
                return
            for node in reversed(self._floor_nodes):  # children (labels) before their parents
                node.remove()
            self._floor_nodes = []
            self._floorplan_rect = None
            self._draw_site()

    def _draw_site(self) -> None:
        assert self.server is not None
        s = self.settings
        site = self.site
        nodes = self._floor_nodes

        class _Collect:
            """The scene API, remembering every node added (so a new site can replace them)."""

            def __getattr__(self, name: str) -> Any:
                fn = getattr(server_scene, name)

                def add(*a: Any, **k: Any) -> Any:
                    h = fn(*a, **k)
                    nodes.append(h)
                    return h

                return add

        server_scene = self.server.scene
        scene = _Collect()
        if site.floorplan:
            try:
                pixels, rect = load_floorplan(site.floorplan, self.floorplan_dir)
            except ValueError as e:
                log.warning("floor plan not shown: %s", e)
            else:
                self._floorplan_rect = rect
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
        self._extent = site_extent(site, self._floorplan_rect)
        if self._extent[2] - self._extent[0] <= 0 or self._extent[3] - self._extent[1] <= 0:
            e = s.empty_extent_m
            self._extent = (-e, -e, e, e)
        xmin, ymin, xmax, ymax = self._extent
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
            poly = _zone_polygon(z)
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

    def _build_person_nodes(self, capacity: int) -> None:
        """(Re)create the batched person nodes for ``capacity`` instances (grown by doubling)."""
        assert self.server is not None
        scene = self.server.scene
        s = self.settings
        n = capacity
        zeros3 = np.zeros((n, 3), dtype=np.float32)
        ident = np.tile(np.array([1.0, 0, 0, 0], dtype=np.float32), (n, 1))
        hidden = np.zeros((n, 3), dtype=np.float32)
        grey = np.tile(np.array(STALE_COLOR, dtype=np.uint8), (n, 1))
        v, f = _cylinder_mesh(s.body_radius_m, s.body_height_m)
        self._bodies = scene.add_batched_meshes_simple(
            "/persons/bodies", v, f, ident, zeros3, batched_scales=hidden, batched_colors=grey,
            lod="off", flat_shading=True, cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        v, f = _arrow_mesh(s.arrow_length_m, 2.2 * s.body_radius_m)
        self._arrows = scene.add_batched_meshes_simple(
            "/persons/arrows", v, f, ident, zeros3, batched_scales=hidden, batched_colors=grey,
            lod="off", side="double", flat_shading=True, cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        v, f = _ring_mesh(s.ellipse_ring_width)
        self._ellipses = scene.add_batched_meshes_simple(
            "/persons/ellipses", v, f, ident, zeros3, batched_scales=hidden, batched_colors=grey,
            lod="off", side="double", opacity=0.8, cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        if self._capacity == 0:
            empty = np.zeros((0, 2, 3), dtype=np.float32)
            self._trails = scene.add_line_segments("/persons/trails", empty, (0, 0, 0), thickness=0.08)
            nopts = np.zeros((0, 3), dtype=np.float32)
            fx = s.fix_point_size_m
            self._uwb_layer = scene.add_point_cloud(
                "/layers/uwb", nopts, (0, 0, 0), point_size=fx, precision="float32", visible=False
            )
            self._pdr_layer = scene.add_line_segments(
                "/layers/pdr", empty, (0, 0, 0), thickness=0.1, visible=False
            )
            self._gated_layer = scene.add_point_cloud(
                "/layers/gated",
                nopts,
                GATED_COLOR,
                point_size=1.5 * fx,
                point_shape="diamond",
                precision="float32",
                visible=False,
            )
        self._capacity = n

    # ------------------------------------------------------------------ GUI

    def _build_gui(self) -> None:
        assert self.server is not None
        gui = self.server.gui
        s = self.settings
        view_btn = gui.add_button("Top view", hint="Frame the whole site from above")
        view_btn.on_click(lambda e: e.client is not None and self.frame_client(e.client))
        with gui.add_folder("Persons"):
            self._person_dd = gui.add_dropdown("Person", (NOBODY,), initial_value=NOBODY)
            centre = gui.add_button("Centre", hint="Move the view over the chosen person")
            follow = gui.add_button("Follow", hint="Keep the chosen person in the middle of the view")
            unfollow = gui.add_button("Stop following")
            self._persons_md = gui.add_markdown("No persons yet.")
        centre.on_click(lambda e: self._centre(e.client, self._selected_person(), follow=False))
        follow.on_click(lambda e: self._centre(e.client, self._selected_person(), follow=True))
        unfollow.on_click(lambda e: e.client is not None and self._follow.pop(e.client.client_id, None))
        with gui.add_folder("Layers"):
            cb_uwb = gui.add_checkbox("Raw UWB fixes", False)
            cb_pdr = gui.add_checkbox("PDR-only track", False)
            cb_gated = gui.add_checkbox("Rejected (gated) fixes", False)
            trail = gui.add_slider("Trail (s)", 0.0, s.trail_max_s, 5.0, s.trail_s)
        for key, cb in (("uwb", cb_uwb), ("pdr", cb_pdr), ("gated", cb_gated)):
            cb.on_update(lambda e, key=key, cb=cb: self.set_layer(key, bool(cb.value)))
        trail.on_update(lambda e: self.set_trail_length(float(trail.value)))
        self._layer_boxes = {"uwb": cb_uwb, "pdr": cb_pdr, "gated": cb_gated}
        self._trail_slider = trail
        if self.sessions_source is not None and self.load_session is not None:
            with gui.add_folder("Session replay", expand_by_default=False):
                self._session_dd = gui.add_dropdown("Session", (NO_SESSION,), initial_value=NO_SESSION)
                refresh = gui.add_button("Refresh list")
                play = gui.add_button("Play")
                pause = gui.add_button("Pause")
                self._speed_dd = gui.add_dropdown("Speed", s.replay_speeds, initial_value="1x")
                self._scrub = gui.add_slider("Time (s)", 0.0, 1.0, 0.1, 0.0, disabled=True)
            refresh.on_click(lambda e: self.refresh_sessions())
            self._session_dd.on_update(lambda e: self.choose_session(str(self._session_dd.value)))
            play.on_click(lambda e: self.replay_play(True))
            pause.on_click(lambda e: self.replay_play(False))
            self._speed_dd.on_update(lambda e: self.set_replay_speed(str(self._speed_dd.value)))
            self._scrub.on_update(
                lambda e: e.client is not None and self.replay_seek(float(self._scrub.value))
            )
            self.refresh_sessions()

    def _selected_person(self) -> str | None:
        v = str(self._person_dd.value)
        for pv in self._frame_views:
            if pv.name == v or pv.person_id == v:
                return pv.person_id
        return None

    # ------------------------------------------------------------------ camera

    def _aspect(self, client: viser.ClientHandle) -> float:
        cam = client.camera
        ok = cam.image_height > 0 and cam.image_width > 0
        return cam.image_width / cam.image_height if ok else self.settings.aspect_fallback

    def frame_client(self, client: viser.ClientHandle) -> None:
        """Point a client's camera straight down over the whole site (the "top view")."""
        self._follow.pop(client.client_id, None)
        s = self.settings
        cam = client.camera
        self._framed_size[client.client_id] = (cam.image_width, cam.image_height)
        inset = s.panel_width_px / cam.image_width if cam.image_width > 2 * s.panel_width_px else 0.0
        fov = s.top_view_fov_rad
        pos, look, up = top_view_camera(self._extent, fov, self._aspect(client), s.view_margin_m, inset)
        with client.atomic():
            client.camera.fov = fov
            client.camera.up_direction = up
            client.camera.position = pos
            client.camera.look_at = look

    def _on_connect(self, client: viser.ClientHandle) -> None:
        """Frame the site for a new browser; while its canvas is still being laid out (the first camera
        messages may carry a provisional size), frame again whenever the reported size changes."""
        connected = time.monotonic()
        self.frame_client(client)

        def on_camera(cam: Any) -> None:
            if time.monotonic() - connected > self.settings.reframe_window_s:
                return
            resized = self._framed_size.get(client.client_id) != (cam.image_width, cam.image_height)
            # the browser may apply the server's initial camera after our framing (it has no inset
            # for the GUI panel): take the view back while the page is still coming up
            at_initial = np.allclose(cam.position, self._initial_position, atol=1e-3)
            if resized or at_initial:
                self.frame_client(client)

        client.camera.on_update(on_camera)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        self._follow.pop(client.client_id, None)
        self._framed_size.pop(client.client_id, None)

    def _centre(self, client: viser.ClientHandle | None, person_id: str | None, follow: bool) -> None:
        if client is None or person_id is None:
            return
        if follow:
            self._follow[client.client_id] = person_id
        for pv in self._frame_views:
            if pv.person_id == person_id:
                self._move_camera_over(client, pv.x, pv.y)
                return

    def _move_camera_over(self, client: viser.ClientHandle, x: float, y: float) -> None:
        cam = client.camera
        look = np.asarray(cam.look_at, dtype=float)
        offset = np.asarray(cam.position, dtype=float) - look
        if np.linalg.norm(offset) < 1e-6:
            offset = np.array([0.0, -1e-3, self.settings.follow_height_m])
        with client.atomic():
            cam.look_at = (x, y, 0.0)
            cam.position = (x + offset[0], y + offset[1], offset[2])

    # ------------------------------------------------------------------ controls (also used by tests)

    def set_layer(self, layer: str, on: bool) -> None:
        """Switch a layer ('uwb', 'pdr' or 'gated') on or off."""
        if layer not in self._layers:
            raise KeyError(layer)
        self._layers[layer] = on
        node = {"uwb": self._uwb_layer, "pdr": self._pdr_layer, "gated": self._gated_layer}[layer]
        node.visible = on
        self._last_trail_t = -math.inf  # send the layer's geometry with the next frame

    def set_trail_length(self, seconds: float) -> None:
        """Show trails of the last ``seconds``."""
        self._trail_s = max(0.0, float(seconds))
        self._last_trail_t = -math.inf

    def refresh_sessions(self) -> list[tuple[str, str]]:
        """Re-read the stored sessions into the replay dropdown."""
        if self.sessions_source is None or self.load_session is None:
            return []
        try:
            items = list(self.sessions_source())
        except Exception:
            log.exception("cannot list sessions")
            items = []
        self._session_items = {f"{label} [{sid}]" if label != sid else sid: sid for sid, label in items}
        options = (NO_SESSION, *self._session_items)
        if tuple(self._session_dd.options) != options:
            current = self._session_dd.value
            self._session_dd.options = options
            if current in options and self._session_dd.value != current:
                self._session_dd.value = current
        return items

    def choose_session(self, choice: str) -> None:
        """Switch to replaying a stored session (by dropdown label or id), or back to live."""
        with self._lock:
            if choice == NO_SESSION or self.load_session is None:
                self._replay = None
                self._replay_playing = False
                self._scrub.disabled = True
                return
            sid = getattr(self, "_session_items", {}).get(choice, choice)
            session = self.load_session(sid)
            t0, t1 = session.span_ns()
            self._replay = session
            self._replay_t_ns = t0
            self._replay_playing = False
            self._scrub.max = max(round((t1 - t0) / 1e9, 1), 0.1)
            self._scrub.value = 0.0
            self._scrub.disabled = False
            self._last_trail_t = -math.inf

    def replay_play(self, playing: bool) -> None:
        """Play or pause the replay."""
        self._replay_playing = bool(playing) and self._replay is not None

    def set_replay_speed(self, speed: str | float) -> None:
        """Replay speed: a factor or a label like '5x'."""
        self._replay_speed = float(str(speed).rstrip("x"))

    def replay_seek(self, seconds: float) -> None:
        """Jump to ``seconds`` after the session's start."""
        with self._lock:
            if self._replay is not None:
                t0, t1 = self._replay.span_ns()
                self._replay_t_ns = int(min(max(t0 + seconds * 1e9, t0), t1))
                self._last_trail_t = -math.inf

    @property
    def replaying(self) -> bool:
        return self._replay is not None

    # ------------------------------------------------------------------ per frame

    def _check_site(self) -> None:
        now = time.monotonic()
        if self.site_source is None or now - self._last_site_check < self.settings.site_check_s:
            return
        self._last_site_check = now
        try:
            site = self.site_source()
        except Exception:
            log.exception("cannot read the site")
            return
        if site is not None and site != self.site:
            self.set_site(site)

    def current_views(self) -> list[PersonView]:
        """What the next frame shows: the live source, or the replayed session at the replay time."""
        self._check_site()
        now = time.monotonic()
        if now - self._last_sessions_t > self.settings.sessions_refresh_s:
            self._last_sessions_t = now
            self.refresh_sessions()
        dt, self._last_tick = now - self._last_tick, now
        with self._lock:
            if self._replay is not None:
                t0, t1 = self._replay.span_ns()
                if self._replay_playing:
                    self._replay_t_ns = min(self._replay_t_ns + int(dt * self._replay_speed * 1e9), t1)
                    if self._replay_t_ns >= t1:
                        self._replay_playing = False
                    self._scrub.value = round((self._replay_t_ns - t0) / 1e9, 1)
                return replay_views(
                    self._replay, self._replay_t_ns, self._trail_s, self.settings.remove_after_s
                )
        return list(self.source())

    def _color(self, person_id: str) -> RGB:
        idx = self._colors.get(person_id)
        if idx is None:
            used = set(self._colors.values())
            idx = next((i for i in range(len(PERSON_PALETTE)) if i not in used), len(self._colors))
            self._colors[person_id] = idx
        return PERSON_PALETTE[idx % len(PERSON_PALETTE)]

    def color_of(self, person_id: str) -> RGB:
        """The colour a person is drawn in (fixed while they stay on the map)."""
        return self._color(person_id)

    def update_once(self, views: Sequence[PersonView] | None = None) -> FrameStats:
        """Draw one frame from ``views`` (default: :meth:`current_views`) in one ``atomic()`` group."""
        t_start = time.perf_counter()
        if self.server is None:
            raise RuntimeError("LiveMap.start() first")
        s = self.settings
        raw = list(self.current_views() if views is None else views)
        shown = [
            v for v in raw
            if math.isfinite(v.x) and math.isfinite(v.y) and not (v.data_age_s > s.remove_after_s)
        ]  # fmt: skip
        stats = FrameStats(persons=len(shown), removed=len(raw) - len(shown))
        ids = {v.person_id for v in shown}
        for gone in [p for p in self._colors if p not in ids]:
            del self._colors[gone]
        n = len(shown)
        now = time.monotonic()
        send_trails = now - self._last_trail_t >= 1.0 / s.trail_hz
        with self.server.atomic():
            if n > self._capacity:
                cap = self._capacity
                while cap < n:
                    cap *= 2
                self._build_person_nodes(cap)
            cap = self._capacity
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
                stats.stale += stale
                colors[i] = STALE_COLOR if stale else self._color(v.person_id)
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
            self._bodies.batched_positions = pos
            self._bodies.batched_scales = body_scale
            self._bodies.batched_colors = colors
            self._arrows.batched_positions = arrow_pos
            self._arrows.batched_wxyzs = _yaw_wxyz(headings)
            self._arrows.batched_scales = arrow_scale
            self._arrows.batched_colors = colors
            self._ellipses.batched_positions = ell_pos
            self._ellipses.batched_wxyzs = _yaw_wxyz(ell_angle)
            self._ellipses.batched_scales = ell_scale
            self._ellipses.batched_colors = colors
            self._update_labels(shown)
            if send_trails:
                self._send_trails_and_layers(shown)
                self._last_trail_t = now
                stats.trails_sent = True
            self._update_follow(shown)
        self._frame_views = shown
        if now - self._last_list_t >= 1.0 / s.list_hz:
            self._update_person_list(shown)
            self._last_list_t = now
        stats.seconds = time.perf_counter() - t_start
        self.frames += 1
        self.last_stats = stats
        return stats

    def _update_labels(self, shown: Sequence[PersonView]) -> None:
        """Create, move, re-text and remove labels. Moving a label costs a message each, so at most
        ``label_moves_per_frame`` labels move per frame: those that moved furthest since they were
        last sent (with 300 walking persons each label is then sent every other frame)."""
        assert self.server is not None
        s = self.settings
        seen = set()
        moves: list[tuple[float, str, tuple[float, float, float]]] = []
        for v in shown:
            seen.add(v.person_id)
            text = person_label(v, v.data_age_s > s.stale_after_s)
            lab = self._labels.get(v.person_id)
            p = (v.x, v.y + s.label_offset_y_m, s.label_height_m)
            if lab is None:
                lab = self.server.scene.add_label(
                    f"/persons/labels/{_safe(v.person_id)}", text, position=p, anchor="bottom-center"
                )
                self._labels[v.person_id] = lab
                self._label_text[v.person_id] = text
                self._label_pos[v.person_id] = p
                continue
            if self._label_text[v.person_id] != text:
                lab.text = text
                self._label_text[v.person_id] = text
            old = self._label_pos[v.person_id]
            d = math.hypot(p[0] - old[0], p[1] - old[1])
            if d > s.label_min_move_m:
                moves.append((d, v.person_id, p))
        if len(moves) > s.label_moves_per_frame:
            moves.sort(reverse=True)
            moves = moves[: s.label_moves_per_frame]
        for _, pid, p in moves:
            self._labels[pid].position = p
            self._label_pos[pid] = p
        for pid in [p for p in self._labels if p not in seen]:
            self._labels.pop(pid).remove()
            self._label_text.pop(pid, None)
            self._label_pos.pop(pid, None)

    def _send_trails_and_layers(self, shown: Sequence[PersonView]) -> None:
        s = self.settings
        segs, cols = [], []
        for v in shown:
            tr = trail_points(v, self._trail_s, s.trail_max_points)
            if len(tr) < 2:
                continue
            p3 = np.column_stack([tr, np.full(len(tr), 0.05)])
            segs.append(np.stack([p3[:-1], p3[1:]], axis=1))
            col = STALE_COLOR if v.data_age_s > s.stale_after_s else self._color(v.person_id)
            cols.append(np.broadcast_to(np.array(col, dtype=np.uint8), (len(tr) - 1, 2, 3)))
        self._trails.points = (
            np.concatenate(segs).astype(np.float32) if segs else np.zeros((0, 2, 3), np.float32)
        )
        self._trails.colors = np.concatenate(cols) if cols else np.zeros((0, 2, 3), np.uint8)
        if self._layers["uwb"]:
            pts, pc = self._points_of(shown, "uwb_fixes", lighten=0.45)
            self._uwb_layer.points, self._uwb_layer.colors = pts, pc
        if self._layers["gated"]:
            pts, _ = self._points_of(shown, "gated_fixes", lighten=0.0)
            self._gated_layer.points = pts
            self._gated_layer.colors = np.tile(np.array(GATED_COLOR, np.uint8), (len(pts), 1))
        if self._layers["pdr"]:
            psegs, pcols = [], []
            for v in shown:
                if v.pdr_trail is None or len(v.pdr_trail) < 2:
                    continue
                tr = np.asarray(v.pdr_trail, dtype=float)[-s.trail_max_points :]
                p3 = np.column_stack([tr[:, :2], np.full(len(tr), 0.06)])
                psegs.append(np.stack([p3[:-1], p3[1:]], axis=1))
                dark = (np.array(self._color(v.person_id)) * 0.5).astype(np.uint8)
                pcols.append(np.broadcast_to(dark, (len(tr) - 1, 2, 3)))
            self._pdr_layer.points = (
                np.concatenate(psegs).astype(np.float32) if psegs else np.zeros((0, 2, 3), np.float32)
            )
            self._pdr_layer.colors = np.concatenate(pcols) if pcols else np.zeros((0, 2, 3), np.uint8)

    def _points_of(self, shown: Sequence[PersonView], attr: str, lighten: float) -> tuple[NDArray, NDArray]:
        pts, cols = [], []
        for v in shown:
            a = getattr(v, attr)
            if a is None or len(a) == 0:
                continue
            a = np.asarray(a, dtype=float).reshape(len(a), -1)[:, :2]
            pts.append(np.column_stack([a, np.full(len(a), 0.08)]))
            c = np.array(self._color(v.person_id), dtype=float)
            c = c + lighten * (255.0 - c)
            cols.append(np.tile(c.astype(np.uint8), (len(a), 1)))
        if not pts:
            return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)
        return np.concatenate(pts).astype(np.float32), np.concatenate(cols)

    def _update_follow(self, shown: Sequence[PersonView]) -> None:
        if not self._follow or self.server is None:
            return
        where = {v.person_id: v for v in shown}
        clients = self.server.get_clients()
        for cid, pid in list(self._follow.items()):
            client, v = clients.get(cid), where.get(pid or "")
            if client is not None and v is not None:
                self._move_camera_over(client, v.x, v.y)

    def _update_person_list(self, shown: Sequence[PersonView]) -> None:
        s = self.settings
        names = tuple(sorted(v.name for v in shown))
        options = (NOBODY, *names)
        if tuple(self._person_dd.options) != options:
            current = self._person_dd.value
            self._person_dd.options = options
            if current in options:
                self._person_dd.value = current
        if not shown:
            self._persons_md.content = "No persons on the map."
            return
        rows = ["| person | activity | m/s | data |", "|---|---|---|---|"]
        for v in sorted(shown, key=lambda v: v.name)[: s.list_rows]:
            stale = v.data_age_s > s.stale_after_s
            sp = f"{v.speed:.1f}" if math.isfinite(v.speed) else "–"
            rows.append(f"| {v.name} | {'no data' if stale else v.activity} | {sp} | {v.data_age_s:.0f} s |")
        if len(shown) > s.list_rows:
            rows.append(f"\n… and {len(shown) - s.list_rows} more")
        self._persons_md.content = "\n".join(rows)


def _safe(name: str) -> str:
    """A scene-node name part from any id (no slashes)."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name) or "_"


def attach(app: Any, settings: Any) -> None:
    """Hook the live map onto a ``server.app.create_app`` app (``humantrack serve`` calls this).

    See :func:`web.adapter.attach`: the map starts after the store and runtime, on
    ``settings.host``:``settings.map_port``, and stops before them.
    """
    from web.adapter import attach as _attach

    _attach(app, settings)

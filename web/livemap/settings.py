"""The live map's settings, apart from its state (after Fusion): every colour, threshold and size.

Colours are RGB 0-255; lengths metres; times seconds; rates Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
#: Fence fill and outline by kind (issue 11): danger red, restricted orange, work blue; other kinds
#: take ZONE_COLOR (a site zone without a kind).
FENCE_COLORS: dict[str, RGB] = {
    "danger": (225, 30, 30),
    "restricted": (245, 140, 0),
    "work": (40, 110, 230),
}
#: Robots: a dark body (apart from the person palette and the amber anchors); red while in an alert.
ROBOT_COLOR: RGB = (45, 50, 70)
ROBOT_ALERT_COLOR: RGB = (235, 0, 0)
#: Rings around highlighted persons: inside a danger fence, in a proximity alert.
DANGER_RING_COLOR: RGB = (235, 0, 0)
ALERT_RING_COLOR: RGB = (255, 0, 200)
NO_SESSION = "(live)"
NOBODY = "(nobody)"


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
    fence_opacity: fill opacity of a fence (the floor and racks show through).  fence_outline_m:
    outline thickness.  robot_height_m: the robot marker (a disc of the robot's radius).
    highlight_radius_m / highlight_ring_width: the ring drawn around a highlighted person (radius,
    and width as a fraction of it).  event_rows: events listed in the panel.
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
    fence_opacity: float = 0.35
    fence_outline_m: float = 0.15
    robot_height_m: float = 0.5
    highlight_radius_m: float = 1.1
    highlight_ring_width: float = 0.25
    event_rows: int = 12


@dataclass
class FrameStats:
    """What one frame did (for tests and the benchmark)."""

    persons: int = 0
    stale: int = 0
    removed: int = 0
    trails_sent: bool = False
    seconds: float = 0.0

"""The live warehouse map: one viser server showing the floor and every tracked person.

Modules, each one job: ``settings`` (colours, thresholds, sizes), ``geometry`` (mesh and camera
maths), ``floorplan`` (the floor: plan image, grid, racks, zones, anchors), ``scene`` (the person
markers, labels, trails, layers: :class:`MapScene`), ``safety`` (fences, robots, rings around
persons at risk: :class:`SafetyLayer`), ``gui`` (the panel, the safety-events list and cameras:
:class:`MapPanel`), ``replay`` (stored sessions: :class:`ReplayPlayer`), ``map`` (the server and
frame loop: :class:`LiveMap`), ``hook`` (:func:`attach` onto the server app). The values drawn
(``MapPerson``, ``ReplaySession``, ``SafetyView``) live in ``web/views.py``, shared with
``web/adapter.py``.
"""

from web.livemap.floorplan import load_floorplan
from web.livemap.geometry import ellipse_axes, ellipse_axes_batch, site_extent, top_view_camera, trail_points
from web.livemap.gui import MapPanel
from web.livemap.hook import attach
from web.livemap.map import LiveMap
from web.livemap.replay import ReplayPlayer, replay_views
from web.livemap.safety import SafetyLayer, fence_mesh
from web.livemap.scene import MapScene, person_label
from web.livemap.settings import (
    ANCHOR_COLOR,
    GATED_COLOR,
    NO_SESSION,
    NOBODY,
    PERSON_PALETTE,
    RACK_COLOR,
    STALE_COLOR,
    ZONE_COLOR,
    FrameStats,
    LiveMapSettings,
)
from web.views import FenceView, MapPerson, ReplaySession, ReplayTrack, RobotView, SafetyView

__all__ = [
    "ANCHOR_COLOR",
    "GATED_COLOR",
    "NOBODY",
    "NO_SESSION",
    "PERSON_PALETTE",
    "RACK_COLOR",
    "STALE_COLOR",
    "ZONE_COLOR",
    "FenceView",
    "FrameStats",
    "LiveMap",
    "LiveMapSettings",
    "MapPanel",
    "MapScene",
    "MapPerson",
    "ReplayPlayer",
    "ReplaySession",
    "ReplayTrack",
    "RobotView",
    "SafetyLayer",
    "SafetyView",
    "attach",
    "ellipse_axes",
    "ellipse_axes_batch",
    "fence_mesh",
    "load_floorplan",
    "person_label",
    "replay_views",
    "site_extent",
    "top_view_camera",
    "trail_points",
]

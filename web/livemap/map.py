"""The live map: a viser server, its frame loop, and the three handles it composes.

:class:`LiveMap` reads *snapshots* (``MapPerson`` values, copies made by the server's runtime) from a
callable at up to ``update_hz`` and never touches a tracker. Each frame's scene changes are grouped in
``server.atomic()`` so a browser applies them together. What it draws is :class:`MapScene`'s job, the
panel and cameras :class:`MapPanel`'s, stored-session replay :class:`ReplayPlayer`'s, fences, robots
and the rings around persons at risk :class:`SafetyLayer`'s (from a ``SafetyView`` source).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import viser

from tracker.types import Site
from web.livemap.gui import MapPanel
from web.livemap.replay import ReplayPlayer
from web.livemap.safety import SafetyLayer
from web.livemap.scene import MapScene
from web.livemap.settings import NO_SESSION, FrameStats, LiveMapSettings
from web.views import MapPerson, ReplaySession, SafetyView

log = logging.getLogger(__name__)


class LiveMap:
    """A viser server showing ``site`` and the persons ``source()`` returns, updated at up to 10 Hz.

    site: the floor.  source: returns the current ``MapPerson`` list (copies; called from the map's
    thread).  host/port: where the viser server listens.  sessions: returns ``[(session_id, label)]``
    of stored sessions; load_session: returns a ``ReplaySession`` (both optional; without them the
    replay panel is hidden).  site_source: returns the current site; checked every
    ``site_check_s`` and the floor redrawn when it changed.  floorplan_dir: base for a relative
    floor-plan path.  safety_source: returns the current ``SafetyView`` (fences, robots, persons to
    highlight, recent events) or None; without it the map has no safety layer.

    Once started: ``server`` (viser), ``scene`` (:class:`MapScene`), ``panel`` (:class:`MapPanel`),
    ``safety`` (:class:`SafetyLayer`) and ``replay`` (:class:`ReplayPlayer`).
    """

    def __init__(
        self,
        site: Site,
        source: Callable[[], Sequence[MapPerson]],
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
        safety_source: Callable[[], SafetyView | None] | None = None,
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
        self.floorplan_dir = floorplan_dir
        self.title = title
        self.server: viser.ViserServer | None = None
        self.scene: MapScene | None = None
        self.panel: MapPanel | None = None
        self.safety_source = safety_source
        self.safety: SafetyLayer | None = None
        self.last_safety: SafetyView | None = None
        self.replay = ReplayPlayer()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.RLock()
        self._last_trail_t = -math.inf
        self._last_list_t = -math.inf
        self._last_sessions_t = time.monotonic()
        self._trail_s = s.trail_s
        self._last_tick = time.monotonic()
        self.frames = 0
        self.last_stats = FrameStats()
        self.frame_seconds: list[float] = []

    # ------------------------------------------------------------------ lifecycle

    @property
    def url(self) -> str:
        """Where a browser opens the map."""
        return f"http://{self.host}:{self.port}/"

    @property
    def replay_enabled(self) -> bool:
        """Whether the server gave the map stored sessions to replay."""
        return self.sessions_source is not None and self.load_session is not None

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
        self.scene = MapScene(server.scene, self.settings, self.floorplan_dir)
        self.scene.draw_site(self.site)
        self.scene.build_person_nodes(capacity=16)
        self.safety = SafetyLayer(server.scene, self.settings)
        self.panel = MapPanel(
            server, self.scene, self.settings, self, replay=self.replay_enabled,
            safety=self.safety_source is not None,
        )  # fmt: skip
        self.refresh_sessions()
        self.panel.set_initial_camera()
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

    # ------------------------------------------------------------------ controls (the panel's, also used by tests)

    def set_site(self, site: Site) -> None:
        """Show another site (the floor is removed and drawn again; persons are kept)."""
        with self._lock:
            self.site = site
            if self.scene is None or self.server is None:
                return
            self.scene.draw_site(site)

    def set_layer(self, layer: str, on: bool) -> None:
        """Switch a layer ('uwb', 'pdr' or 'gated') on or off."""
        assert self.scene is not None, "LiveMap.start() first"
        self.scene.show_layer(layer, on)
        self._last_trail_t = -math.inf  # send the layer's geometry with the next frame

    def set_trail_length(self, seconds: float) -> None:
        """Show trails of the last ``seconds``."""
        self._trail_s = max(0.0, float(seconds))
        self._last_trail_t = -math.inf

    def refresh_sessions(self) -> list[tuple[str, str]]:
        """Re-read the stored sessions into the replay dropdown."""
        if not self.replay_enabled or self.panel is None:
            return []
        assert self.sessions_source is not None
        try:
            items = list(self.sessions_source())
        except Exception:
            log.exception("cannot list sessions")
            items = []
        self.panel.show_sessions(items)
        return items

    def choose_session(self, choice: str) -> None:
        """Switch to replaying a stored session (by dropdown label or id), or back to live."""
        assert self.panel is not None, "LiveMap.start() first"
        with self._lock:
            if choice == NO_SESSION or self.load_session is None:
                self.replay.unload()
                self.panel.scrub.disabled = True
                return
            session = self.load_session(self.panel.session_id_of(choice))
            self.replay.load(session)
            self.panel.scrub.max = self.replay.duration_s()
            self.panel.scrub.value = 0.0
            self.panel.scrub.disabled = False
            self._last_trail_t = -math.inf

    def replay_play(self, playing: bool) -> None:
        """Play or pause the replay."""
        self.replay.play(playing)

    def set_replay_speed(self, speed: str | float) -> None:
        """Replay speed: a factor or a label like '5x'."""
        self.replay.set_speed(speed)

    def replay_seek(self, seconds: float) -> None:
        """Jump to ``seconds`` after the session's start."""
        with self._lock:
            if self.replay.session is not None:
                self.replay.seek(seconds)
                self._last_trail_t = -math.inf

    @property
    def replaying(self) -> bool:
        return self.replay.session is not None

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

    def current_views(self) -> list[MapPerson]:
        """What the next frame shows: the live source, or the replayed session at the replay time."""
        self._check_site()
        now = time.monotonic()
        if now - self._last_sessions_t > self.settings.sessions_refresh_s:
            self._last_sessions_t = now
            self.refresh_sessions()
        dt, self._last_tick = now - self._last_tick, now
        with self._lock:
            if self.replay.session is not None:
                if self.replay.playing:
                    self.replay.advance(dt)
                    assert self.panel is not None
                    self.panel.scrub.value = self.replay.elapsed_s()
                return self.replay.views(self._trail_s, self.settings.remove_after_s)
        return list(self.source())

    def current_safety(self) -> SafetyView | None:
        """The safety source's view now (None without a source, or when it fails)."""
        if self.safety_source is None:
            return None
        try:
            return self.safety_source()
        except Exception:
            log.exception("cannot read the safety view")
            return self.last_safety

    def update_once(
        self, views: Sequence[MapPerson] | None = None, safety: SafetyView | None = None
    ) -> FrameStats:
        """Draw one frame from ``views`` (default: :meth:`current_views`) and ``safety`` (default:
        :meth:`current_safety`) in one ``atomic()`` group."""
        t_start = time.perf_counter()
        if self.server is None or self.scene is None or self.panel is None:
            raise RuntimeError("LiveMap.start() first")
        s = self.settings
        raw = list(self.current_views() if views is None else views)
        kept = [v for v in raw if not (v.data_age_s > s.remove_after_s)]
        shown = [v for v in kept if math.isfinite(v.x) and math.isfinite(v.y)]
        # Persons with data but no position on the site (a phone whose tag is not heard yet):
        # listed under the map's persons, not drawn.
        unplaced = [v for v in kept if not (math.isfinite(v.x) and math.isfinite(v.y))]
        stats = FrameStats(persons=len(shown), removed=len(raw) - len(kept))
        self.scene.forget_colors_except({v.person_id for v in shown})
        sv = self.current_safety() if safety is None else safety
        self.last_safety = sv
        now = time.monotonic()
        send_trails = now - self._last_trail_t >= 1.0 / s.trail_hz
        with self.server.atomic():
            stats.stale = self.scene.draw_persons(shown)
            if send_trails:
                self.scene.draw_trails_and_layers(shown, self._trail_s)
                self._last_trail_t = now
                stats.trails_sent = True
            self.panel.update_follow(shown)
            if self.safety is not None and (sv is not None or self.safety_source is not None):
                self.safety.draw(sv, shown, live=not self.replaying)
        self.panel.frame_views = shown
        if now - self._last_list_t >= 1.0 / s.list_hz:
            self.panel.update_person_list(shown, unplaced)
            if sv is not None:
                self.panel.update_events(sv.events)
            self._last_list_t = now
        stats.seconds = time.perf_counter() - t_start
        self.frames += 1
        self.last_stats = stats
        return stats

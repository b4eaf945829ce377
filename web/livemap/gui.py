"""The live map's GUI panel and each browser's camera, as a handle over ``server.gui`` (after viser).

The panel holds the persons list (select, centre, follow), the "top view" button, layer toggles,
trail length, session replay (choose a stored session, play, pause, speed, scrub) and, with a
safety service, the last safety events (fence entries and exits, proximity alerts). Its buttons
call the map's controls (:class:`web.livemap.map.LiveMap`); the camera moves are the panel's own.
Camera positions are GF metres, z up; angles rad.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
import viser
from numpy.typing import NDArray

from web.livemap.geometry import top_view_camera
from web.livemap.scene import MapScene
from web.livemap.settings import NO_SESSION, NOBODY, LiveMapSettings
from web.views import MapPerson


class Controls(Protocol):
    """What the panel's widgets change (the map implements it)."""

    def set_layer(self, layer: str, on: bool) -> None: ...
    def set_trail_length(self, seconds: float) -> None: ...
    def refresh_sessions(self) -> list[tuple[str, str]]: ...
    def choose_session(self, choice: str) -> None: ...
    def replay_play(self, playing: bool) -> None: ...
    def set_replay_speed(self, speed: str | float) -> None: ...
    def replay_seek(self, seconds: float) -> None: ...


class MapPanel:
    """The GUI of one map and the camera of each connected browser.

    server: the started viser server.  scene: the map's scene (its ``extent`` is what the top view
    frames).  controls: what the widgets call.  replay: build the session-replay folder.  safety:
    build the safety-events folder (``events_md``).
    Handles: ``person_dd``, ``persons_md``, ``layer_boxes``, ``trail_slider`` and, with replay,
    ``session_dd``, ``speed_dd``, ``scrub``. ``follow`` maps client id -> followed person id.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        scene: MapScene,
        settings: LiveMapSettings,
        controls: Controls,
        replay: bool,
        safety: bool = False,
    ) -> None:
        self.server = server
        self.scene = scene
        self.settings = settings
        self.controls = controls
        self.frame_views: list[MapPerson] = []
        self.follow: dict[int, str | None] = {}
        # per browser, what frame_client last did: the canvas size it framed for, the camera position
        self.framed: dict[int, tuple[tuple[int, int], NDArray[np.float64]]] = {}
        self.session_items: dict[str, str] = {}
        self.initial_position = np.zeros(3)
        self.events_md: Any = None
        self._build(replay)
        if safety:
            with self.server.gui.add_folder("Safety events"):
                self.events_md = self.server.gui.add_markdown("No safety events yet.")

    def _build(self, replay: bool) -> None:
        gui = self.server.gui
        s = self.settings
        view_btn = gui.add_button("Top view", hint="Frame the whole site from above")
        view_btn.on_click(lambda e: e.client is not None and self.frame_client(e.client))
        with gui.add_folder("Persons"):
            self.person_dd = gui.add_dropdown("Person", (NOBODY,), initial_value=NOBODY)
            centre = gui.add_button("Centre", hint="Move the view over the chosen person")
            follow = gui.add_button("Follow", hint="Keep the chosen person in the middle of the view")
            unfollow = gui.add_button("Stop following")
            self.persons_md = gui.add_markdown("No persons yet.")
        centre.on_click(lambda e: self.centre(e.client, self.selected_person(), follow=False))
        follow.on_click(lambda e: self.centre(e.client, self.selected_person(), follow=True))
        unfollow.on_click(lambda e: e.client is not None and self.follow.pop(e.client.client_id, None))
        with gui.add_folder("Layers"):
            cb_uwb = gui.add_checkbox("Raw UWB fixes", False)
            cb_pdr = gui.add_checkbox("PDR-only track", False)
            cb_gated = gui.add_checkbox("Rejected (gated) fixes", False)
            trail = gui.add_slider("Trail (s)", 0.0, s.trail_max_s, 5.0, s.trail_s)
        for key, cb in (("uwb", cb_uwb), ("pdr", cb_pdr), ("gated", cb_gated)):
            cb.on_update(lambda e, key=key, cb=cb: self.controls.set_layer(key, bool(cb.value)))
        trail.on_update(lambda e: self.controls.set_trail_length(float(trail.value)))
        self.layer_boxes = {"uwb": cb_uwb, "pdr": cb_pdr, "gated": cb_gated}
        self.trail_slider = trail
        if replay:
            with gui.add_folder("Session replay", expand_by_default=False):
                self.session_dd = gui.add_dropdown("Session", (NO_SESSION,), initial_value=NO_SESSION)
                refresh = gui.add_button("Refresh list")
                play = gui.add_button("Play")
                pause = gui.add_button("Pause")
                self.speed_dd = gui.add_dropdown("Speed", s.replay_speeds, initial_value="1x")
                self.scrub = gui.add_slider("Time (s)", 0.0, 1.0, 0.1, 0.0, disabled=True)
            refresh.on_click(lambda e: self.controls.refresh_sessions())
            self.session_dd.on_update(lambda e: self.controls.choose_session(str(self.session_dd.value)))
            play.on_click(lambda e: self.controls.replay_play(True))
            pause.on_click(lambda e: self.controls.replay_play(False))
            self.speed_dd.on_update(lambda e: self.controls.set_replay_speed(str(self.speed_dd.value)))
            self.scrub.on_update(
                lambda e: e.client is not None and self.controls.replay_seek(float(self.scrub.value))
            )

    def selected_person(self) -> str | None:
        """The person id chosen in the persons dropdown, if they are on the map."""
        v = str(self.person_dd.value)
        for pv in self.frame_views:
            if pv.name == v or pv.person_id == v:
                return pv.person_id
        return None

    # ------------------------------------------------------------------ camera

    def set_initial_camera(self) -> None:
        """Every browser starts in the top view of the whole site; connects and disconnects are watched."""
        s = self.settings
        pos, look, up = top_view_camera(
            self.scene.extent, s.top_view_fov_rad, s.aspect_fallback, s.view_margin_m
        )
        cam = self.server.initial_camera
        cam.fov = s.top_view_fov_rad
        self.initial_position = np.asarray(pos, dtype=float)
        cam.position = pos
        cam.look_at = look
        cam.up = up
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    def _aspect(self, client: viser.ClientHandle) -> float:
        cam = client.camera
        ok = cam.image_height > 0 and cam.image_width > 0
        return cam.image_width / cam.image_height if ok else self.settings.aspect_fallback

    def frame_client(self, client: viser.ClientHandle) -> None:
        """Point a client's camera straight down over the whole site (the "top view")."""
        self.follow.pop(client.client_id, None)
        s = self.settings
        cam = client.camera
        size = (cam.image_width, cam.image_height)
        inset = s.panel_width_px / cam.image_width if cam.image_width > 2 * s.panel_width_px else 0.0
        fov = s.top_view_fov_rad
        pos, look, up = top_view_camera(self.scene.extent, fov, self._aspect(client), s.view_margin_m, inset)
        self.framed[client.client_id] = (size, np.asarray(pos, dtype=float))
        with client.atomic():
            client.camera.fov = fov
            client.camera.up_direction = up
            client.camera.position = pos
            client.camera.look_at = look

    def _on_connect(self, client: viser.ClientHandle) -> None:
        """Frame the site for a new browser; while its canvas is still being laid out (the first camera
        messages may carry a provisional size), frame again whenever the reported size changes: for
        ``reframe_window_s`` after the connect, and after it as long as the camera is still where the
        framing put it (a slow machine lays the page out late; a view the user moved is left alone)."""
        connected = time.monotonic()
        self.frame_client(client)

        def on_camera(cam: Any) -> None:
            framed = self.framed.get(client.client_id)
            untouched = framed is not None and np.allclose(cam.position, framed[1], atol=1e-3)
            # the browser may apply the server's initial camera after our framing (it has no inset
            # for the GUI panel): take the view back while the page is still coming up
            at_initial = np.allclose(cam.position, self.initial_position, atol=1e-3)
            if time.monotonic() - connected > self.settings.reframe_window_s and not (
                untouched or at_initial
            ):
                return
            resized = framed is None or framed[0] != (cam.image_width, cam.image_height)
            if resized or at_initial:
                self.frame_client(client)

        client.camera.on_update(on_camera)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        self.follow.pop(client.client_id, None)
        self.framed.pop(client.client_id, None)

    def centre(self, client: viser.ClientHandle | None, person_id: str | None, follow: bool) -> None:
        """Move ``client``'s view over a person (same height and offset); ``follow`` keeps it there."""
        if client is None or person_id is None:
            return
        if follow:
            self.follow[client.client_id] = person_id
        for pv in self.frame_views:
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

    # ------------------------------------------------------------------ session list

    def show_sessions(self, items: Sequence[tuple[str, str]]) -> None:
        """Put stored sessions ``[(session_id, label)]`` into the replay dropdown (keeping the choice)."""
        self.session_items = {f"{label} [{sid}]" if label != sid else sid: sid for sid, label in items}
        options = (NO_SESSION, *self.session_items)
        if tuple(self.session_dd.options) != options:
            current = self.session_dd.value
            self.session_dd.options = options
            if current in options and self.session_dd.value != current:
                self.session_dd.value = current

    def session_id_of(self, choice: str) -> str:
        """The session id behind a dropdown label (an id passes through)."""
        return self.session_items.get(choice, choice)

    def update_follow(self, shown: Sequence[MapPerson]) -> None:
        """Keep each following browser's camera over its person."""
        if not self.follow:
            return
        where = {v.person_id: v for v in shown}
        clients = self.server.get_clients()
        for cid, pid in list(self.follow.items()):
            client, v = clients.get(cid), where.get(pid or "")
            if client is not None and v is not None:
                self._move_camera_over(client, v.x, v.y)

    def update_events(self, rows: Sequence[str]) -> None:
        """Show the last safety events (newest first, ``event_rows`` of them)."""
        if self.events_md is None:
            return
        rows = list(rows)[: self.settings.event_rows]
        text = "\n".join(f"- {r}" for r in rows) if rows else "No safety events yet."
        if self.events_md.content != text:
            self.events_md.content = text

    def update_person_list(self, shown: Sequence[MapPerson], unplaced: Sequence[MapPerson] = ()) -> None:
        """Refresh the persons dropdown and the table under it (name, activity, speed, data age);
        ``unplaced``: persons with data but no position on the site, listed after them."""
        s = self.settings
        names = tuple(sorted(v.name for v in shown))
        options = (NOBODY, *names)
        if tuple(self.person_dd.options) != options:
            current = self.person_dd.value
            self.person_dd.options = options
            if current in options:
                self.person_dd.value = current
        if not shown and not unplaced:
            self.persons_md.content = "No persons on the map."
            return
        rows = ["| person | activity | m/s | data |", "|---|---|---|---|"]
        listed = [(v, False) for v in sorted(shown, key=lambda v: v.name)]
        listed += [(v, True) for v in sorted(unplaced, key=lambda v: v.name)]
        for v, off_map in listed[: s.list_rows]:
            stale = v.data_age_s > s.stale_after_s
            sp = f"{v.speed:.1f}" if math.isfinite(v.speed) else "–"
            name = f"{v.name} (not on the map: no UWB fix yet)" if off_map else v.name
            rows.append(f"| {name} | {'no data' if stale else v.activity} | {sp} | {v.data_age_s:.0f} s |")
        if len(listed) > s.list_rows:
            rows.append(f"\n… and {len(listed) - s.list_rows} more")
        self.persons_md.content = "\n".join(rows)

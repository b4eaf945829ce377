"""Session replay: persons of a stored session as the map would have shown them at a time, and the
player that moves that time (play, pause, speed, seek). No viser here; the panel shows the player.

Times are epoch ns; speeds a factor of wall time.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from web.views import MapPerson, ReplaySession


def replay_views(session: ReplaySession, t_ns: int, trail_s: float, remove_after_s: float) -> list[MapPerson]:
    """Persons of a stored session as the map would have shown them at ``t_ns``.

    Position and heading interpolate linearly between stored poses; the trail is the track of the last
    ``trail_s``; data age is the time since the latest stored pose; a person is shown from the first
    pose until ``remove_after_s`` after the last. Speed is the mean over the last 2 s of track.
    """
    out: list[MapPerson] = []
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
            MapPerson(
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


class ReplayPlayer:
    """The replay clock over one stored session: which session, the time shown, playing or paused, speed.

    session: the loaded ``ReplaySession`` or None (live).  t_ns: the time shown, epoch ns.
    speed: replay seconds per wall second.
    """

    def __init__(self) -> None:
        self.session: ReplaySession | None = None
        self.t_ns = 0
        self.playing = False
        self.speed = 1.0

    def load(self, session: ReplaySession) -> None:
        """Show ``session`` from its start, paused."""
        t0, _ = session.span_ns()
        self.session = session
        self.t_ns = t0
        self.playing = False

    def unload(self) -> None:
        """Back to live."""
        self.session = None
        self.playing = False

    def play(self, playing: bool) -> None:
        """Play or pause (a player without a session stays paused)."""
        self.playing = bool(playing) and self.session is not None

    def set_speed(self, speed: str | float) -> None:
        """Replay speed: a factor or a label like '5x'."""
        self.speed = float(str(speed).rstrip("x"))

    def seek(self, seconds: float) -> None:
        """Jump to ``seconds`` after the session's start (clamped to the session)."""
        if self.session is not None:
            t0, t1 = self.session.span_ns()
            self.t_ns = int(min(max(t0 + seconds * 1e9, t0), t1))

    def advance(self, dt_s: float) -> None:
        """Let ``dt_s`` wall seconds pass: while playing, move on by ``dt_s · speed``; pause at the end."""
        if self.session is None or not self.playing:
            return
        _, t1 = self.session.span_ns()
        self.t_ns = min(self.t_ns + int(dt_s * self.speed * 1e9), t1)
        if self.t_ns >= t1:
            self.playing = False

    def elapsed_s(self) -> float:
        """Seconds from the session's start to the time shown, to 0.1 s (the panel's time slider)."""
        t0, _ = self.session.span_ns() if self.session is not None else (self.t_ns, 0)
        return round((self.t_ns - t0) / 1e9, 1)

    def duration_s(self) -> float:
        """The session's length in seconds, to 0.1 s, at least 0.1 (the time slider's maximum)."""
        t0, t1 = self.session.span_ns() if self.session is not None else (0, 0)
        return max(round((t1 - t0) / 1e9, 1), 0.1)

    def views(self, trail_s: float, remove_after_s: float) -> list[MapPerson]:
        """The session's persons at the time shown (see :func:`replay_views`)."""
        if self.session is None:
            return []
        return replay_views(self.session, self.t_ns, trail_s, remove_after_s)

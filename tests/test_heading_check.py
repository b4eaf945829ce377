"""The known heading checked against the walk's shape (tracker/heading_path.py, HeadingCheck): a
phone turned end for end in the hand turns the gyro by π while the walker goes on, which the
principal axis of the gait cannot see; the walk's shape against the fixes sets the heading again."""

from __future__ import annotations

import math

import numpy as np

from loggers import sim
from tracker import accuracy
from tracker.feeding import feed_all, feed_windows, offline_order, windows
from tracker.heading_path import HeadingCheck
from tracker.person import PersonTracker
from tracker.settings import TrackerSettings
from tracker.types import ImuChunk

NS = 1_000_000_000


def _rotate(v: np.ndarray, u: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Rows of v (N, 3) rotated about the unit axis u by the angles a (N,) (Rodrigues)."""
    c, s = np.cos(a)[:, None], np.sin(a)[:, None]
    return v * c + np.cross(u, v) * s + u * (v @ u)[:, None] * (1 - c)


def _turned_in_the_hand(items, t_turn: int, angle: float, turn_s: float = 1.0):
    """The phone turned by ``angle`` about its vertical over ``turn_s`` from ``t_turn`` (ns), the
    walker going on: every vector after it seen in the turned phone frame, the gyroscope with the
    turn's own rate added."""
    acc = np.concatenate(
        [it.xyz for it in items if isinstance(it, ImuChunk) and it.sensor == "totalacceleration"]
    )
    up = acc.mean(axis=0) / np.linalg.norm(acc.mean(axis=0))
    out = []
    for it in items:
        if isinstance(it, ImuChunk):
            f = np.clip((it.t_ns - t_turn) / (turn_s * NS), 0.0, 1.0)
            xyz = _rotate(it.xyz, up, -angle * f)
            if it.sensor == "gyroscope":
                turning = (f > 0) & (f < 1)
                xyz = xyz + np.outer(turning * angle / turn_s, up)
            it = ImuChunk(it.sensor, it.t_ns, xyz)
        out.append(it)
    return out


def _walk():
    """The paper's loop, hand-held, 1 Hz fixes; its phone has a hole of its own at 34–37 s (the
    heading is lost and found again by 41 s), so the phone is turned at 52 s."""
    return sim.simulate(sim.SCENARIOS["paper_loop"](0).with_uwb(rate_hz=1.0), 0)


def _error(rec, poses, after_ns: int) -> float:
    p = [x for x in poses if x.source == "fused" and x.t_ns >= after_ns]
    t = np.array([x.t_ns for x in p])
    e = accuracy.error_vs_time(
        t, np.array([[x.x, x.y] for x in p]), rec.truth.t_ns, np.stack([rec.truth.x, rec.truth.y], 1)
    )
    return float(np.nanmean(e))


def test_a_phone_turned_end_for_end_gets_its_heading_back_from_the_walks_shape():
    rec = _walk()
    t0 = int(rec.truth.t_ns[0])
    items = _turned_in_the_hand(list(rec.stream(0.25, fixes=True, ranges=False)), t0 + 52 * NS, math.pi)
    on = feed_all(PersonTracker(TrackerSettings(), rec.site), items)
    off = feed_all(PersonTracker(TrackerSettings(heading_check=False), rec.site), items)
    resets = [e for e in on.events if e.event == "heading_reset"]
    assert len(resets) == 1 and 52 * NS < resets[0].t_ns - t0 < 65 * NS
    assert abs(abs(float(resets[0].value)) - 180.0) < 60.0
    assert not [e for e in off.events if e.event == "heading_reset"]
    after = resets[0].t_ns + 5 * NS
    assert _error(rec, on.poses, after) < 0.7 * _error(rec, off.poses, after)
    # The same walk untouched: nothing to reset, and the track is the one without the check.
    plain = list(rec.stream(0.25, fixes=True, ranges=False))
    a = feed_all(PersonTracker(TrackerSettings(), rec.site), plain)
    b = feed_all(PersonTracker(TrackerSettings(heading_check=False), rec.site), plain)
    assert not [e for e in a.events if e.event == "heading_reset"]
    assert [(p.t_ns, p.x, p.y) for p in a.poses] == [(p.t_ns, p.x, p.y) for p in b.poses]


def test_a_heading_reset_is_the_same_live_in_any_messages_and_offline():
    rec = _walk()
    t0 = int(rec.truth.t_ns[0])
    outs = []
    for chunk_s in (0.25, 1.0):
        items = _turned_in_the_hand(
            list(rec.stream(chunk_s, fixes=True, ranges=False)), t0 + 52 * NS, math.pi
        )
        outs.append(feed_all(PersonTracker(None, rec.site), items))
    imu = _turned_in_the_hand(
        [it for it in rec.stream(1.0, fixes=False) if isinstance(it, ImuChunk)], t0 + 52 * NS, math.pi
    )
    outs.append(feed_windows(PersonTracker(None, rec.site), windows(offline_order(imu, rec.fixes))))
    assert all(sum(e.event == "heading_reset" for e in o.events) == 1 for o in outs)
    tracks = [np.array([(p.t_ns, p.x, p.y, p.heading) for p in o.poses if p.source == "fused"]) for o in outs]
    assert all(np.array_equal(t, tracks[0], equal_nan=True) for t in tracks[1:])


def _pairs(psi: float, n: int = 12, noise: float = 0.3, seed: int = 0):
    """A straight 10 m walk in the gyro's frame (q) and its fixes rotated by ψ, 1 s apart."""
    rng = np.random.default_rng(seed)
    q = np.stack([np.linspace(0.0, 10.0, n), np.zeros(n)], axis=1)
    c, s = math.cos(psi), math.sin(psi)
    z = q @ np.array([[c, s], [-s, c]]) + rng.normal(0.0, noise, q.shape)
    return q, z


def _check(psi: float, heading: float, var: float = 0.01) -> list:
    s = TrackerSettings(heading_check_path_m=100.0, heading_check_window_s=100.0)
    hc = HeadingCheck(s)
    q, z = _pairs(psi)
    out = []
    for i in range(len(q)):
        if i:
            d = q[i] - q[i - 1]
            hc.add_path(float(np.hypot(*d)), math.atan2(d[1], d[0]))
        out.append(hc.add_fix(i * NS, float(z[i, 0]), float(z[i, 1]), 0.3, 0.0, heading, var))
    return out


def test_the_check_speaks_only_when_the_heading_is_far_off_and_the_walk_shows_it():
    assert all(r is None for r in _check(psi=0.4, heading=0.4))  # right: nothing
    assert all(r is None for r in _check(psi=0.4, heading=0.4 + 0.6))  # 34° off: the EKF's business
    assert all(
        r is None for r in _check(psi=0.4, heading=0.4 + 2.0, var=1.0)
    )  # the filter knows it does not know
    got = [r for r in _check(psi=0.4, heading=0.4 + math.pi) if r is not None]
    assert len(got) == 1 and abs(math.remainder(got[0][0] - 0.4, 2 * math.pi)) < 3 * got[0][1]

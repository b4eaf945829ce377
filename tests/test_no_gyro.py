"""A phone without a gyroscope, or with gaps in its gyroscope stream: Θ does not say how the phone
turned there, and the filter must not act as if it had turned by nothing (issue 9: never worse
than the fixes)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from loggers import sim
from server.cli.bench_scenarios import poses_of
from tracker import step_update
from tracker.feeding import imu_pieces
from tracker.person import PersonTracker, run_tracker
from tracker.settings import TrackerSettings
from tracker.types import ImuChunk
from tracker.uwb_history import UwbHistory


@lru_cache(maxsize=1)
def _walk():
    return sim.simulate(sim.SCENARIOS["paper_loop"](0), 0)


def _fused_over_fixes(out, rec) -> float:
    tr, f = rec.truth, rec.fixes
    t, xy, _ = poses_of(out, "fused")
    fused = np.hypot(xy[:, 0] - np.interp(t, tr.t_ns, tr.x), xy[:, 1] - np.interp(t, tr.t_ns, tr.y)).mean()
    ft = np.asarray(f.t_ns)
    fixes = np.hypot(
        np.asarray(f.x) - np.interp(ft, tr.t_ns, tr.x), np.asarray(f.y) - np.interp(ft, tr.t_ns, tr.y)
    )
    return float(fused / fixes.mean())


def test_without_a_gyroscope_the_track_stays_with_the_fixes():
    rec = _walk()
    chunks = [c for c in rec.imu.values() if c.sensor != "gyroscope"]
    # The heading was taken as known and never turning: 2.1 times the fixes' error on this walk.
    assert _fused_over_fixes(run_tracker(chunks, fixes=rec.fixes), rec) < 1.1  # 1.06
    assert _fused_over_fixes(run_tracker(rec.imu.values(), fixes=rec.fixes), rec) < 0.6  # with it


def _with_gyro_gaps(rec) -> list[ImuChunk]:
    """The walk's sensors with the gyroscope silent over 20–23 s and 40.5–41 s."""
    out = []
    for c in rec.imu.values():
        if c.sensor == "gyroscope":
            s = (c.t_ns - c.t_ns[0]) / 1e9
            keep = ~(((s >= 20) & (s < 23)) | ((s >= 40.5) & (s < 41)))
            c = ImuChunk(c.sensor, c.t_ns[keep], c.xyz[keep])
        out.append(c)
    return out


def test_gyroscope_gaps_are_the_same_runs_however_the_samples_are_chunked():
    rec = _walk()
    chunks = _with_gyro_gaps(rec)
    runs = []
    for piece_s in (60.0, 0.3, 1.7):
        tr = PersonTracker()
        for c in imu_pieces(chunks, piece_s):
            tr.feed(c)
            tr.drain()
        tr.finish()
        fe = tr._front
        runs.append((list(fe._nogyro_t0), list(fe._nogyro_t1)))
        assert fe.gyro_missing(fe._nogyro_t0[0], fe._nogyro_t0[0]) and not fe.gyro_missing(
            0, fe._nogyro_t0[0] - 1
        )
    assert runs[0] == runs[1] == runs[2]
    t0 = int(next(iter(rec.imu.values())).t_ns[0])
    starts = [(a - t0) / 1e9 for a in runs[0][0]]
    assert len(starts) == 2 and abs(starts[0] - 20) < 0.2 and abs(starts[1] - 40.5) < 0.2


def test_the_imu_does_not_cover_an_interval_with_a_gyroscope_gap_though_the_accelerometer_does():
    rec = _walk()
    tr = PersonTracker()
    for c in imu_pieces(_with_gyro_gaps(rec), 60.0):
        tr.feed(c)
    tr.finish()
    fe = tr._front
    gap0 = fe._nogyro_t0[0]
    second = int(1e9)
    assert fe.imu_covers(gap0 - 3 * second, gap0 - second)
    assert not fe.imu_covers(gap0 - second, gap0 + second)
    # the same intervals, asked of Θ alone: it has samples all along
    s = tr.s
    assert fe.theta.covers(
        gap0 - second, gap0 + second, int(s.max_interp_gap_s * 1e9), int(s.imu_gap_s * 1e9)
    )


def test_without_a_gyroscope_steps_move_along_the_fixes_course():
    """No Θ, heading unknown: a step moves the fused position along the direction the recent fixes
    show instead of only diffusing it, which trails the walker (paper_line, a straight walk)."""
    rec = sim.simulate(sim.SCENARIOS["paper_line"](0), 0)
    chunks = [c for c in rec.imu.values() if c.sensor != "gyroscope"]
    off = TrackerSettings().replace(no_gyro_course_max_sigma=-1.0)
    steered = _fused_over_fixes(run_tracker(chunks, fixes=rec.fixes), rec)
    diffused = _fused_over_fixes(run_tracker(chunks, fixes=rec.fixes, settings=off), rec)
    assert steered < 0.9 < 1.0 < diffused  # 0.83 against 1.06
    # with the gyroscope it is not used: the tracks are the same to the bit (seed 0's phone gap
    # comes after the heading is known)
    a = run_tracker(rec.imu.values(), fixes=rec.fixes)
    b = run_tracker(rec.imu.values(), fixes=rec.fixes, settings=off)
    assert [(p.x, p.y) for p in a.poses] == [(p.x, p.y) for p in b.poses]


def test_the_fixes_course_is_the_direction_of_their_velocity():
    s = TrackerSettings()
    h = UwbHistory(s)
    rng = np.random.default_rng(3)
    heading = 0.7
    for k in range(40):  # 10 Hz, 1.2 m/s along 0.7 rad, 0.05 m of noise
        t = k * 100_000_000
        d = 0.12 * k
        h.add(t, d * np.cos(heading) + rng.normal(0, 0.05), d * np.sin(heading) + rng.normal(0, 0.05), 0.05)
    t_end = 39 * 100_000_000
    z, sig, tm = h.course(t_end, 4.0, 3, 15)
    assert abs(z - heading) < 3 * sig and sig < 0.1
    z5, sig5, tm5 = h.course(t_end, 4.0, 3, 5)
    assert sig5 > sig  # fewer fixes, a less certain direction
    assert tm == 32 * 100_000_000 and tm5 == 37 * 100_000_000  # the last 15 and 5 fixes' mean time
    assert h.course(t_end, 0.15, 3, 15) is None  # two fixes in the window
    still = UwbHistory(s)
    for k in range(5):
        still.add(k * 100_000_000, 1.0, 2.0, 0.3)
    assert still.course(4 * 100_000_000, 4.0, 3, 15) is None  # no motion, no direction


def test_a_step_along_the_course_spreads_across_it_by_the_course_error():
    x = np.array([1.0, 2.0, 0.3])
    P = np.diag([0.01, 0.01, np.pi**2])
    xn, Pn = step_update.predict_along(x, P, 0.7, 0.1, np.pi / 2, 0.2, 0.05, 0.0)
    assert np.allclose(xn[:2], [1.0, 2.7]) and np.isclose(xn[2], 0.4)
    assert np.isclose(Pn[0, 0] - 0.01, (0.7 * 0.2) ** 2)  # across (east) the course
    assert np.isclose(Pn[1, 1] - 0.01, 0.05**2)  # along it
    assert np.isclose(Pn[0, 1], 0.0) and Pn[2, 2] == P[2, 2]


def test_without_a_gyroscope_the_track_is_the_same_live_in_any_messages_and_offline():
    """The steps steered by the fixes' course: the same poses, to the bit, live in 0.25 s and 1 s
    messages and in the offline windows."""
    from tracker.feeding import feed_all
    from tracker.types import UwbFixes

    rec = sim.simulate(sim.SCENARIOS["paper_line"](0), 0)

    def live(chunk_s: float):
        items = [
            it
            for it in rec.stream(chunk_s, fixes=True)
            if isinstance(it, UwbFixes) or it.sensor != "gyroscope"
        ]
        return feed_all(PersonTracker(None, rec.site), items)

    imu = [c for c in rec.imu.values() if c.sensor != "gyroscope"]
    outs = [live(0.25), live(1.0), run_tracker(imu, fixes=rec.fixes, site=rec.site)]  # offline windows
    tracks = [np.array([(p.t_ns, p.x, p.y) for p in o.poses if p.source == "fused"]) for o in outs]
    assert len(tracks[0]) > 100
    assert all(np.array_equal(t, tracks[0]) for t in tracks[1:])

"""A phone without a gyroscope, or with gaps in its gyroscope stream: Θ does not say how the phone
turned there, and the filter must not act as if it had turned by nothing (issue 9: never worse
than the fixes)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from loggers import sim
from server.cli.bench_scenarios import poses_of
from tracker.feeding import imu_pieces
from tracker.person import PersonTracker, run_tracker
from tracker.types import ImuChunk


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
    assert _fused_over_fixes(run_tracker(chunks, fixes=rec.fixes), rec) < 1.25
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

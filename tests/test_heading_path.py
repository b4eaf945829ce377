"""The initial heading from the walk's shape (tracker/heading_path.py): the Procrustes fit, its
acceptance, and the tracker that has no straight stretch for the UWB course."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from test_person import _run

from loggers import sim
from tracker import accuracy
from tracker.heading_path import PathHeading, fit_rotation
from tracker.person import PersonTracker, run_tracker
from tracker.settings import TrackerSettings
from tracker.types import ImuChunk, UwbFixes


def _arc(n: int, psi: float, k: float, noise: float, seed: int = 0):
    """A walk along a curve in the gyro's frame (q) and the fixes of it (z = c + k R(ψ) q + noise)."""
    rng = np.random.default_rng(seed)
    u = np.linspace(0.0, 1.0, n)
    q = np.stack([8.0 * u, 3.0 * np.sin(3.0 * u)], axis=1)  # 8 m ahead, swerving
    c, s = math.cos(psi), math.sin(psi)
    z = np.array([5.0, -2.0]) + k * q @ np.array([[c, s], [-s, c]]) + rng.normal(0.0, noise, q.shape)
    return [(float(a), float(b), float(x), float(y)) for (a, b), (x, y) in zip(z, q, strict=True)]


@pytest.mark.parametrize("psi", [-2.5, -0.3, 0.0, 1.2, 3.0])
def test_the_fit_recovers_the_rotation_and_the_scale(psi):
    psi_hat, sig, k, extent = fit_rotation(_arc(12, psi, 0.8, 0.0), 0.05)
    assert abs(math.remainder(psi_hat - psi, 2 * math.pi)) < 1e-9 and abs(k - 0.8) < 1e-9
    assert extent > 2.0 and sig < 0.05  # noise-free: the floor only


def test_the_fits_sigma_covers_its_error_on_noisy_fixes():
    """Over many noisy walks, σ_ψ of the fit is the spread of its error (a consistent prior for
    the EKF's heading)."""
    errs, sigs = [], []
    for seed in range(300):
        psi_hat, sig, _, _ = fit_rotation(_arc(8, 0.7, 1.0, 1.0, seed), 0.05)
        errs.append(math.remainder(psi_hat - 0.7, 2 * math.pi))
        sigs.append(sig)
    z = np.array(errs) / np.array(sigs)
    assert 0.7 < float(np.std(z)) < 1.4


def test_two_sparse_fixes_give_the_heading_and_a_sigma_that_covers_its_error():
    """Fixes 5 s apart (a BLE-like source, or a master that loses the tag): the second fix
    already measures the heading (two fit exactly: σ_ψ from the fixes' σ and the chord), and the
    fit's σ is not overconfident, with two fixes or with three (two degrees of freedom left)."""
    s = TrackerSettings()
    ph = PathHeading(s)
    out = []
    for i, (zx, zy, qx, qy) in enumerate(_arc(2, 1.2, 1.0, 0.5)):
        ph.q = (qx, qy)
        out.append(ph.add_fix(i * 5 * 10**9, zx, zy, 0.5))
    assert out[0] is None
    assert out[1] is not None and abs(math.remainder(out[1][0] - 1.2, 2 * math.pi)) < 3 * out[1][1]
    for n in (2, 3):
        z = []
        for seed in range(300):
            psi_hat, sig, _, _ = fit_rotation(_arc(n, 1.2, 1.0, 0.5, seed), 0.5)
            z.append(math.remainder(psi_hat - 1.2, 2 * math.pi) / sig)
        assert float(np.std(z)) < 1.2


def test_two_fixes_close_together_give_no_heading():
    """1 m fixes a second apart: their chord is no longer than their noise, σ_ψ is far above
    ``heading_path_max_sigma``, and the heading waits for more of the walk."""
    ph = PathHeading(TrackerSettings())
    assert ph.add_fix(0, 0.0, 0.0, 1.0) is None
    ph.q = (1.4, 0.0)
    assert ph.add_fix(10**9, 1.3, 0.4, 1.0) is None


def test_a_walker_standing_still_or_a_path_of_another_scale_gives_no_heading():
    s = TrackerSettings()
    still = PathHeading(s)
    rng = np.random.default_rng(1)
    for i in range(20):  # the fixes' noise around one place, no step
        assert still.add_fix(i * 10**9, *rng.normal(0.0, 1.0, 2), 1.0) is None
    far = PathHeading(s)
    out = None
    for i, (zx, zy, qx, qy) in enumerate(_arc(10, 0.4, 3.0, 0.05)):  # fixes 3x the path: not one walk
        far.q = (qx, qy)
        out = far.add_fix(i * 10**9, zx, zy, 0.1)
    assert out is None
    good = PathHeading(s)
    for i, (zx, zy, qx, qy) in enumerate(_arc(10, 0.4, 1.0, 0.05)):
        good.q = (qx, qy)
        out = good.add_fix(i * 10**9, zx, zy, 0.1)
    assert out is not None and abs(out[0] - 0.4) < 0.05


def test_without_a_course_the_walks_shape_gives_the_heading():
    """The UWB course switched off (no chord is long enough): the heading is still initialised,
    from the walk's shape, and the fused track beats the fixes; with neither, it never is."""
    rec = sim.simulate(sim.SCENARIOS["paper_loop"](0), 0)
    no_course = TrackerSettings(uwb_heading_min_chord_m=1e9)
    _, poses, _, events = _run(rec, settings=no_course)
    inits = [e for e in events if e.event == "heading_init"]
    lost = [e for e in events if e.event == "heading_lost"]
    # one initialisation, and one more after each heading lost to the phone's own holes
    assert (
        inits
        and len(inits) == 1 + len(lost)
        and all(a.t_ns < b.t_ns for a, b in zip(inits[:-1], lost, strict=True))
    )
    truth = np.stack([rec.truth.x, rec.truth.y], 1)

    def mean_error(source: str) -> float:
        p = [x for x in poses if x.source == source and x.t_ns > inits[0].t_ns]
        e = accuracy.error_vs_time(
            np.array([x.t_ns for x in p]), np.array([[x.x, x.y] for x in p]), rec.truth.t_ns, truth
        )
        return float(np.nanmean(e))

    assert mean_error("fused") < 0.8 * mean_error("uwb")
    _, _, _, events_off = _run(rec, settings=no_course.replace(heading_path_init=False))
    assert not [e for e in events_off if e.event == "heading_init"]


def test_the_fixes_it_uses_feed_only_while_the_heading_is_unknown():
    rec = sim.simulate(sim.SCENARIOS["paper_line"](0), 0)
    tr = PersonTracker(TrackerSettings(), rec.site)
    for item in rec.stream(0.25, fixes=True, ranges=False):
        tr.feed(item)
        tr.drain()
        if isinstance(item, (ImuChunk, UwbFixes)) and tr.fused.heading_known:
            assert not tr._path_heading.pairs  # cleared once the heading is known


def test_fixes_20_s_apart_keep_the_last_few_for_the_fit_up_to_the_sparse_window():
    """A fix every 25 s (a tag the anchors mostly lose): the 20 s window would hold one fix at a
    time and never measure the heading; the last ``heading_path_init_min_fixes`` are kept, up to
    ``heading_path_sparse_window_s`` old, and the second fix gives the heading. Fixes farther
    apart than that are not fitted together."""
    s = TrackerSettings()
    pairs = _arc(3, 1.2, 1.0, 0.1)

    def feed(settings, spacing_s):
        ph = PathHeading(settings)
        out = []
        for i, (zx, zy, qx, qy) in enumerate(pairs):
            ph.q = (qx, qy)
            out.append(ph.add_fix(int(i * spacing_s * 1e9), zx, zy, 0.1))
        return out

    out = feed(s, 25.0)
    assert out[0] is None and out[1] is not None
    assert abs(math.remainder(out[1][0] - 1.2, 2 * math.pi)) < 3 * out[1][1]
    assert feed(s.replace(heading_path_sparse_window_s=s.heading_path_window_s), 25.0) == [None] * 3
    assert feed(s, 65.0) == [None] * 3  # 65 s apart: too old to fit together


def _first_fix_every(f: UwbFixes, origin_ns: int, every_s: float) -> UwbFixes:
    """The first fix of every ``every_s`` (s) counted from ``origin_ns``: a tag the anchors hear
    only now and then."""
    slot = (f.t_ns - origin_ns) // int(every_s * 10**9)
    k = np.r_[True, np.diff(slot) > 0]
    return UwbFixes(f.t_ns[k], f.x[k], f.y[k], f.z[k], f.quality[k])


def test_a_fix_every_20_s_is_not_gated_and_gives_the_heading():
    """Sparse fixes on a simulated walk, one every 20 s: while the heading is unknown the position's
    variance grows with the PDR's chord (the walker went that far in some direction), so the next
    fix is taken, not gated as 10-20 m off a random walk's few metres, and the second or third
    gives the heading; then the fused track follows the walker between the fixes. With the random walk (Δs²
    per step) and the 20 s window alone the heading was never known (and on the IPIN dev walks
    the fixes were refused as 16-28 m off). The
    phone logs without holes here (a hole in the gyro between two fixes starts the fit again)."""
    scn = sim.SCENARIOS["paper_loop"](0)
    rec = sim.simulate(dataclasses.replace(scn, phone=dataclasses.replace(scn.phone, gap_prob_per_s=0.0)), 0)
    kept_t = _first_fix_every(rec.fixes, 0, 20.0).t_ns

    def sparse(f: UwbFixes) -> UwbFixes:
        k = np.isin(f.t_ns, kept_t)
        return UwbFixes(f.t_ns[k], f.x[k], f.y[k], f.z[k], f.quality[k])

    def run(settings):
        return _run(rec, fixes=sparse, settings=settings)

    _, poses, _, events = run(TrackerSettings())
    assert not [e for e in events if e.event == "uwb_gated"]
    inits = [e for e in events if e.event == "heading_init"]
    assert inits and inits[0].t_ns < rec.truth.t_ns[0] + 80 * 10**9
    p = [x for x in poses if x.source == "fused" and x.t_ns > inits[0].t_ns]
    truth = np.stack([rec.truth.x, rec.truth.y], 1)
    e = accuracy.error_vs_time(
        np.array([x.t_ns for x in p]), np.array([[x.x, x.y] for x in p]), rec.truth.t_ns, truth
    )
    assert float(np.nanmean(e)) < 1.5
    old = TrackerSettings(
        unknown_heading_chord=False, heading_path_sparse_window_s=20.0, heading_path_init_min_fixes=3
    )
    _, _, _, events_old = run(old)
    assert not [e for e in events_old if e.event == "heading_init"]


def test_a_heading_lost_to_an_imu_hole_with_sparse_fixes_is_not_run_away_from_the_fixes():
    """A 2.5 s hole in the phone's data after the heading is known, fixes every 10 s: the heading
    is lost and the position goes on along the last one (most holes are walked straight) while
    its variance grows with the chord walked since the last fix, as with the heading unknown; so
    the next fixes are taken and the track comes back, where Δs² per step had them gated and the
    track ran on tens of metres away."""
    scn = sim.SCENARIOS["paper_line"](0)
    rec = sim.simulate(dataclasses.replace(scn, phone=dataclasses.replace(scn.phone, gap_prob_per_s=0.0)), 0)
    t0 = int(rec.truth.t_ns[0])
    chunks = []
    for c in rec.stream(1.0, fixes=False, ranges=False):
        if isinstance(c, ImuChunk):
            k = ~((c.t_ns >= t0 + 35 * 10**9) & (c.t_ns < t0 + 37_500_000_000))
            chunks.append(ImuChunk(c.sensor, c.t_ns[k], c.xyz[k]))
    fixes = _first_fix_every(rec.fixes, t0, 10.0)
    truth = np.stack([rec.truth.x, rec.truth.y], 1)

    def run(settings):
        out = run_tracker(chunks, fixes=fixes, settings=settings)
        p = [x for x in out.poses if x.source == "fused"]
        e = accuracy.error_vs_time(
            np.array([x.t_ns for x in p]), np.array([[x.x, x.y] for x in p]), rec.truth.t_ns, truth
        )
        return out.events, float(np.nanmean(e))

    events, err = run(TrackerSettings())
    assert [e for e in events if e.event == "heading_lost"]
    assert not [e for e in events if e.event == "uwb_gated"]
    events_old, err_old = run(TrackerSettings(unknown_heading_chord=False))
    assert [e for e in events_old if e.event == "uwb_gated"] and err < 0.5 * err_old

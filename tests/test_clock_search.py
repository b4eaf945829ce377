"""A clock offset of seconds between phone and master is found in the walk (tracker/clock.py)."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import time
from functools import lru_cache

import numpy as np
import pytest

from loggers import sim
from server.batches import PhoneBatch, UwbBatch
from server.cli.bench_scenarios import make_scenario, poses_of
from server.config import Settings
from server.runtime import Runtime
from server.store import Person, Store
from tracker.clock import ClockSearch, OffsetWindow, search_offset
from tracker.feeding import feed_all, feed_offline, imu_pieces, offline_order
from tracker.person import PersonTracker
from tracker.settings import TrackerSettings
from tracker.types import ImuChunk, TrackerOutput, UwbFixes

S = TrackerSettings()
NS = 1_000_000_000


def _walk(seconds: float = 150.0, rate: float = 50.0, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A walk at 1.2 m/s turning by 60-120° either way every 4-9 s (never periodic): times (ns)
    and path (m)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1.0 / rate)
    turns = np.cumsum(rng.uniform(4.0, 9.0, 40))
    angles = np.cumsum(rng.choice([-1, 1], 40) * rng.uniform(np.pi / 3, 2 * np.pi / 3, 40))
    heading = np.concatenate([[0.0], angles])[np.searchsorted(turns, t)]
    v = 1.2 * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    xy = np.vstack([[0.0, 0.0], np.cumsum(v[:-1] / rate, axis=0)])
    return (t * NS).astype(np.int64), xy


def _laps(seconds: float = 150.0, rate: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    """Laps of a 15 s square at 1.2 m/s: a walk that repeats itself."""
    t = np.arange(0.0, seconds, 1.0 / rate)
    heading = np.floor((t % 15.0) / 3.75) * (np.pi / 2)
    v = 1.2 * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    xy = np.vstack([[0.0, 0.0], np.cumsum(v[:-1] / rate, axis=0)])
    return (t * NS).astype(np.int64), xy


def _window(t, xy, offset_s: float, t0_s: float = 60.0, seconds: float = 45.0, sigma: float = 0.3):
    """10 Hz fixes over [t0, t0 + seconds) stamped ``offset_s`` late (they say where the walker
    was that long before their time), and the path as the gyroscope has it: turned by 0.5 rad,
    scaled by 0.9, from another origin."""
    rng = np.random.default_rng(7)
    tf = np.arange(t0_s * NS, (t0_s + seconds) * NS, NS // 10, dtype=np.int64)
    z = np.stack([np.interp(tf - offset_s * NS, t, xy[:, c]) for c in range(2)], axis=1)
    z += rng.normal(0.0, sigma, z.shape) + np.array([12.0, -3.0])
    c, s = np.cos(0.5), np.sin(0.5)
    path = 0.9 * xy @ np.array([[c, s], [-s, c]]) + np.array([4.0, 1.0])
    return tf, z, path


def test_a_window_with_turns_finds_an_offset_of_seconds_whatever_the_paths_heading_and_scale():
    t, xy = _walk()
    for offset in (4.0, -3.0, 12.5):
        tf, z, path = _window(t, xy, offset)
        w = search_offset(tf, z, t, path, S)
        assert w is not None and w.decisive(S), (offset, w)
        assert abs(w.tau_s - offset) < 0.15, (offset, w.tau_s)


def test_the_right_offset_is_not_corrected_and_a_straight_walk_says_nothing():
    t, xy = _walk()
    tf, z, path = _window(t, xy, 0.0)
    w = search_offset(tf, z, t, path, S)
    assert w is not None and w.informative(S) and not w.decisive(S)
    assert abs(w.tau_s) < 0.2
    t = np.arange(0, 150 * NS, NS // 50, dtype=np.int64)
    line = np.stack([1.2 * t / NS, np.zeros(len(t))], axis=1)
    tf, z, path = _window(t, line, 4.0)
    w = search_offset(tf, z, t, path, S)
    assert w is None or not w.informative(S)


def test_a_walk_that_repeats_itself_cannot_say():
    """Laps of one loop fit a shift by the lap's period as well as the offset itself."""
    t, xy = _laps()
    tf, z, path = _window(t, xy, 4.0)
    w = search_offset(tf, z, t, path, S)
    assert w is not None and not w.decisive(S)
    assert w.j_other < 1.5 * w.j_best


def _feed(search: ClockSearch, t, xy, tf, z) -> None:
    """Steps of 0.5 s along the path (as the front end finds them, with the path's own heading)
    and the fixes, in time order, the filter's time following."""
    step = NS // 2
    j = 0
    for k0 in range(0, len(t) - 25, 25):  # 25 samples at 50 Hz: 0.5 s
        k1 = k0 + 25
        d = xy[k1] - xy[k0]
        search.add_step(
            int(t[k1]), int(t[k0]), int(t[k1]), float(np.hypot(*d)), float(np.arctan2(d[1], d[0]))
        )
        while j < len(tf) and tf[j] <= t[k1]:
            search.add_fix(int(tf[j]), float(z[j, 0]), float(z[j, 1]))
            j += 1
        search.tick(int(t[k1]) - step)
        if search.found is not None:
            return


def test_the_running_search_decides_only_when_windows_half_a_window_apart_agree():
    t, xy = _walk(seconds=200.0)
    tf, z, _ = _window(t, xy, 5.0, t0_s=1.0, seconds=190.0)
    search = ClockSearch(S)
    _feed(search, t, xy, tf, z)
    assert search.found is not None and abs(search.found - 5.0) < 0.2
    decisive = [w for w in search.windows if w.decisive(S)]
    assert len(decisive) >= 2
    tf, z, _ = _window(t, xy, 0.0, t0_s=1.0, seconds=190.0)
    search = ClockSearch(S)
    _feed(search, t, xy, tf, z)
    assert search.found is None and search.windows


def test_a_small_offset_must_be_seen_in_windows_that_share_no_fix():
    """A walker's own timing can fake an offset of a second or two in windows that overlap: a
    run of them decides after clock_search_confirm_s for a large offset, after a whole window
    for a small one."""
    hop = S.clock_search_hop_s
    for tau, span in ((5.0, S.clock_search_confirm_s), (1.2, S.clock_search_window_s)):
        decided_after_s = math.ceil(span / hop) * hop  # the first window end that far from the first
        search = ClockSearch(S)
        w = OffsetWindow(tau, 0.1, 1.0, 1.0, 60)
        assert w.decisive(S)
        ends = np.arange(0.0, 61.0, hop)
        for end in ends:
            search._decisive(int(end * NS), w)
            if search.found is not None:
                break
        assert search.found == pytest.approx(tau) and end == decided_after_s, (tau, end)


# -- the tracker -------------------------------------------------------------------------------


@lru_cache(maxsize=4)
def _aisles(offset_s: float, seed: int = 1) -> sim.Recording:
    """The warehouse aisles walk twice (~290 s: an offset is confirmed a window after it is first
    seen, ~130 s in) with the master's clock ``offset_s`` ahead of what the tracker is told."""
    sc = make_scenario("warehouse_aisles", seed, None)
    uwb = dataclasses.replace(sc.uwb, clock_offset_ns=sc.uwb.clock_offset_ns + int(offset_s * NS))
    return sim.simulate(dataclasses.replace(sc, uwb=uwb, plan=sc.plan * 2, reference=()), seed)


def _errors(rec: sim.Recording, out: TrackerOutput, after_ns: int) -> tuple[float, float]:
    """Mean error (m) of the fused track and of the fixes (at their true times) after a time."""
    tr = rec.truth
    t, xy, _ = poses_of(out, "fused")
    m = t > after_ns
    fused = np.hypot(xy[m, 0] - np.interp(t[m], tr.t_ns, tr.x), xy[m, 1] - np.interp(t[m], tr.t_ns, tr.y))
    tp = rec.uwb_to_phone_ns(rec.fixes.t_ns)
    mu = tp > after_ns
    fx, fy = np.asarray(rec.fixes.x)[mu], np.asarray(rec.fixes.y)[mu]
    fixes = np.hypot(fx - np.interp(tp[mu], tr.t_ns, tr.x), fy - np.interp(tp[mu], tr.t_ns, tr.y))
    return float(fused.mean()), float(fixes.mean())


@pytest.mark.parametrize("offset_s", [5.0, -4.0, 1.5])
def test_the_tracker_finds_a_masters_clock_seconds_off_and_then_tracks_near_the_fixes(offset_s):
    rec = _aisles(offset_s)
    prior = rec.clock_offset_ns - int(offset_s * NS)  # what the tracker is told: the right clock
    tr = PersonTracker(None, rec.site, clock_offset_ns=prior)
    out = feed_offline(tr, rec.imu.values(), rec.fixes, clock_offset_ns=prior)
    found = [e for e in out.events if e.event == "clock_found"]
    assert len(found) == 1 and abs(float(found[0].value) - offset_s) < 0.4, found
    # The first fixes ~10 s in, a window of 45 s, the path 20 s past it, confirmed 20 s on (a
    # whole window for 1.5 s).
    assert found[0].t_ns - rec.t_start_ns < 140 * NS
    fused, fixes = _errors(rec, out, found[0].t_ns + 10 * NS)
    # Found to a few tenths of a second (the PDR's own timing): near the fixes, not better.
    assert fused < 1.3 * fixes, (fused, fixes)
    off = PersonTracker(S.replace(clock_search_s=0.0), rec.site, clock_offset_ns=prior)
    unfound, _ = _errors(
        rec, feed_offline(off, rec.imu.values(), rec.fixes, clock_offset_ns=prior), found[0].t_ns + 10 * NS
    )
    assert fused < 0.7 * unfound, (fused, unfound)


def test_the_walks_of_the_bench_find_nothing_at_their_own_clock():
    for name in ("paper_loop", "handheld_loop", "warehouse_aisles"):
        rec = sim.simulate(make_scenario(name, 0, None), 0)
        tr = PersonTracker(None, rec.site, clock_offset_ns=rec.clock_offset_ns)
        out = feed_offline(tr, rec.imu.values(), rec.fixes, clock_offset_ns=rec.clock_offset_ns)
        assert not [e for e in out.events if e.event == "clock_found"], name
        assert tr.clock.search.windows, name


def _live(rec: sim.Recording, chunk_s: float, prior: int) -> TrackerOutput:
    """The recording fed in pieces of ``chunk_s``, each UWB piece after the IMU up to its time
    (as the tracker maps it), drained after every piece, as a live server does."""
    tr = PersonTracker(None, rec.site, clock_offset_ns=prior)
    return feed_all(tr, offline_order(imu_pieces(rec.imu.values(), chunk_s), rec.fixes, None, prior))


@pytest.mark.parametrize("offset_s", [5.0, -4.0])
def test_the_offset_found_does_not_depend_on_how_the_data_is_chunked_and_drained(offset_s):
    """Live pieces of 0.1-1 s or offline windows of 60 s: the same offset found at the same
    time, and the same track up to it. (After it, the UWB data is no longer in line with the
    phone data as the new offset maps it, and what arrives after the filter has passed its time
    is late, as for any source late by more than the reorder window.)"""
    rec = _aisles(offset_s)
    prior = rec.clock_offset_ns - int(offset_s * NS)
    offline = feed_offline(
        PersonTracker(None, rec.site, clock_offset_ns=prior),
        rec.imu.values(),
        rec.fixes,
        clock_offset_ns=prior,
    )
    ref_found = [(e.t_ns, e.value) for e in offline.events if e.event == "clock_found"]
    assert len(ref_found) == 1
    t_ref, xy_ref, _ = poses_of(offline, "fused")
    before = t_ref <= ref_found[0][0]
    for chunk_s in (0.1, 0.25):
        out = _live(rec, chunk_s, prior)
        found = [(e.t_ns, e.value) for e in out.events if e.event == "clock_found"]
        assert len(found) == 1 and found[0][0] == ref_found[0][0]
        assert abs(float(found[0][1]) - float(ref_found[0][1])) < 0.01  # the same to float rounding
        t, xy, _ = poses_of(out, "fused")
        assert np.array_equal(t[: before.sum()], t_ref[before])
        assert float(np.max(np.hypot(*(xy[: before.sum()] - xy_ref[before]).T))) < 0.02


@pytest.mark.parametrize("offset_s", [-4.0, 5.0])
def test_delivered_live_in_real_time_a_master_clock_off_by_seconds_is_found(offset_s):
    """The master's messages arrive when their fixes were taken, its clock seconds off what the
    tracker is told. Ahead by 5 s, its fixes look 5 s ahead of the phone's data: the filter runs
    on UWB alone, as for a phone gone quiet, and the search still has the front end's steps.
    Found either way, and the track after it is better than the fixes, and than without it."""
    rec = _aisles(offset_s)
    prior = rec.clock_offset_ns - int(offset_s * NS)
    errors = []
    for settings in (None, S.replace(clock_search_s=0.0)):
        tr = PersonTracker(settings, rec.site, clock_offset_ns=prior)
        out = feed_all(tr, rec.stream(0.25))
        if settings is None:
            found = [e for e in out.events if e.event == "clock_found"]
            assert len(found) == 1 and abs(float(found[0].value) - offset_s) < 0.4, found
        errors.append(_errors(rec, out, found[0].t_ns + 10 * NS))
    (searched, fixes), (unsearched, _) = errors
    assert searched < fixes < unsearched, errors


def test_the_server_stores_a_session_whose_masters_clock_was_found_seconds_off(tmp_path):
    """Through the runtime and the store, as ``serve`` runs it: a master 5 s ahead, its messages
    received when their fixes were taken. The stored session says what was found, and its track
    after it is near the fixes."""
    rec = _aisles(5.0)
    delay = 50_000_000  # the network's
    order: list[PhoneBatch | UwbBatch] = []
    sensors: dict = {}
    for item in rec.stream(0.25):
        if isinstance(item, ImuChunk):
            sensors[item.sensor] = (item.t_ns, item.xyz)
            continue
        assert isinstance(item, UwbFixes)
        if sensors:
            t1 = max(int(t[-1]) for t, _ in sensors.values())
            order.append(PhoneBatch("ph", "s1", len(order), t1 + delay, sensors))
            sensors = {}
        received = int(rec.uwb_to_phone_ns(item.t_ns[-1:])[0]) + delay  # the server's clock is the phone's
        order.append(UwbBatch("tag", received, "master", f"u{len(order)}", item))
    store = Store(tmp_path / "ht.sqlite").open()
    try:
        store.put_site(rec.site)
        store.put_person(Person("w", device_id="ph", tag_id="tag"))
        rt = Runtime(store, Settings(tracker_workers=0))
        rt.start(rebuild=False)
        rt.ready.wait(10)
        for b in order:
            if isinstance(b, PhoneBatch):
                asyncio.run(store.ingest_phone(b, False))
                rt.submit_phone("w", b)
            else:
                asyncio.run(store.ingest_uwb([b], False))
                rt.submit_uwb("w", b)
            time.sleep(0.001)
        rt.stop()
        store.wait_written()
        out = store.session_output("s1")
    finally:
        store.close()
    found = [e for e in out.events if e.event == "clock_found"]
    assert len(found) == 1 and abs(float(found[0].value) - 5.0) < 0.4, found
    assert not [e for e in out.events if e.event == "clock_offset"]  # no prior: 5 s is not gross
    fused, fixes = _errors(rec, out, found[0].t_ns + 10 * NS)
    assert fused < 1.3 * fixes, (fused, fixes)

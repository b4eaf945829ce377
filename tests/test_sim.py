"""The warehouse simulator: reproducible, physically consistent, and true to its own ground truth."""

from __future__ import annotations

import json
import math
from functools import cache

import numpy as np
import pytest
from scipy.signal import butter, filtfilt, find_peaks

from loggers.sim import (
    GRAVITY,
    MOUNTS,
    SCENARIOS,
    Recording,
    Scenario,
    Stop,
    Turn,
    Walk,
    master_solve,
    paper_line,
    paper_loop,
    simulate,
    warehouse_aisles,
    write_recording,
)
from tracker import formats
from tracker.types import SENSORS, ImuChunk, UwbFixes, UwbRanges


def quiet(sc: Scenario) -> Scenario:
    """The scenario with a perfect phone (no noise, bias drift or gaps), for physics checks."""
    return sc.with_phone(
        acc_noise=0.0, gyro_noise=0.0, gyro_bias_walk=0.0, gap_prob_per_s=0.0, mag_noise_uT=0.0
    )


@cache
def rec_of(name: str, seed: int = 1, mount: str | None = None, quiet_phone: bool = False) -> Recording:
    sc = SCENARIOS[name](seed) if mount is None else SCENARIOS[name](seed, mount=mount)
    return simulate(quiet(sc) if quiet_phone else sc, seed)


def t_rel(rec: Recording, t_ns: np.ndarray) -> np.ndarray:
    return (np.asarray(t_ns) - rec.t_start_ns) / 1e9


def up_axis(rec: Recording) -> np.ndarray:
    """The body's up direction in phone coordinates (the mount's up axis)."""
    return rec.hidden["mount_rotation"].T @ np.array([0.0, 0.0, 1.0])


def vertical_acc(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    acc = rec.imu["totalacceleration"]
    return acc.t_ns, (acc.xyz - rec.hidden["acc_bias"]) @ up_axis(rec) - GRAVITY


# ---------------------------------------------------------------------------------------------
# Reproducibility
# ---------------------------------------------------------------------------------------------


def test_same_seed_gives_a_bit_identical_recording() -> None:
    a = simulate(paper_line(4), 9)
    b = simulate(paper_line(4), 9)
    for name in a.imu:
        assert np.array_equal(a.imu[name].t_ns, b.imu[name].t_ns)
        assert np.array_equal(a.imu[name].xyz, b.imu[name].xyz)
    assert np.array_equal(a.ranges.range_m, b.ranges.range_m) and a.ranges.anchor == b.ranges.anchor
    assert np.array_equal(a.fixes.x, b.fixes.x) and np.array_equal(a.fixes.t_ns, b.fixes.t_ns)
    assert np.array_equal(a.truth.x, b.truth.x) and np.array_equal(
        a.truth.steps.length_m, b.truth.steps.length_m
    )
    assert np.array_equal(a.anchor_ranges.range_m, b.anchor_ranges.range_m)


def test_different_seeds_give_different_recordings_and_people() -> None:
    a = simulate(paper_line(4), 9)
    b = simulate(paper_line(4), 10)
    assert not np.array_equal(a.imu["gyroscope"].xyz[:100], b.imu["gyroscope"].xyz[:100])
    assert not np.array_equal(a.truth.steps.length_m[:10], b.truth.steps.length_m[:10])
    assert paper_line(4).walker.beta != paper_line(5).walker.beta
    assert 0.40 <= paper_line(4).walker.beta <= 0.55


# ---------------------------------------------------------------------------------------------
# Phone physics
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("mount", sorted(MOUNTS))
def test_accelerometer_at_rest_reads_plus_g_along_the_mounts_up_axis(mount: str) -> None:
    rec = rec_of("paper_line", 2, mount)
    acc = rec.imu["totalacceleration"]
    still = t_rel(rec, acc.t_ns) < 14.0  # the scenario starts with 15 s standing still
    mean = acc.xyz[still].mean(axis=0)
    assert abs(np.linalg.norm(mean) - GRAVITY) < 0.3  # biases are up to ~0.2 m/s²
    corrected = mean - rec.hidden["acc_bias"]
    hold = MOUNTS[mount].hold
    # a hand-held phone's attitude wanders while standing: the mean of g over it is a little shorter
    assert abs(np.linalg.norm(corrected) - GRAVITY) < (0.02 if hold is None else 0.1)
    if hold is None:
        up, tol_deg = up_axis(rec), 0.5
    else:  # a hand-held phone is pitched by its grip, and wanders about it
        p = rec.hidden["hand_grips"]["pitch_rad"][0]
        up = rec.hidden["mount_rotation"].T @ np.array([math.sin(p), 0.0, math.cos(p)])
        tol_deg = hold.wander_deg * math.sqrt(2.0) + 0.5
    cos = corrected @ up / np.linalg.norm(corrected)
    assert cos > math.cos(math.radians(tol_deg))
    # and the named mounts point the axis the README says
    if mount == "paper_zup":
        assert up_axis(rec)[2] > 0.99
    if mount == "belt_upright":
        assert up_axis(rec)[1] > 0.99


def test_vertical_acceleration_has_one_peak_per_true_step() -> None:
    rec = rec_of("paper_loop", 1, "belt_upright", quiet_phone=True)
    t, az = vertical_acc(rec)
    b, a = butter(2, 4.0 / 40.0)  # 4 Hz low-pass at 80 Hz
    azf = filtfilt(b, a, az)
    peaks, _ = find_peaks(azf, height=0.5, distance=20)
    n = rec.truth.step_count
    assert n > 100
    assert abs(len(peaks) - n) <= max(1, round(0.01 * n))
    # each step is a peak then a valley, zero at the bounding crossings
    st = rec.truth.steps
    assert np.all(st.a_max > 0) and np.all(st.a_min < 0)
    at_bounds = np.interp(st.t_start_ns[1:], t, azf)
    assert np.median(np.abs(at_bounds)) < 0.15 * np.median(st.peak_to_valley)


def test_true_step_lengths_follow_weinberg_with_the_hidden_beta() -> None:
    rec = rec_of("paper_loop", 3)
    st = rec.truth.steps
    w = rec.scenario.walker
    ratio = st.length_m / (rec.beta * st.peak_to_valley**0.25) - 1.0
    assert np.allclose(ratio, st.mismatch, atol=1e-12)
    assert np.max(np.abs(ratio)) <= 3.0 * w.step_mismatch + 1e-12
    assert 0.6 * w.step_mismatch < np.std(ratio) < 1.4 * w.step_mismatch
    # realistic amplitudes and lengths; cadence follows speed
    assert 2.5 < np.median(st.peak_to_valley) < 8.0
    assert 0.45 < np.median(st.length_m) < 0.85
    assert np.isclose(np.sum(st.length_m), rec.truth.distance_m)
    dur = (st.t_end_ns - st.t_start_ns) / 1e9
    fast, slow = st.length_m / dur > 1.3, st.length_m / dur < 1.05
    assert np.median(dur[fast]) < np.median(dur[slow])


def test_gyroscope_about_the_up_axis_integrates_to_the_true_yaw() -> None:
    rec = rec_of("paper_loop", 1, "paper_zup", quiet_phone=True)
    g = rec.imu["gyroscope"]
    wz = (g.xyz - rec.hidden["gyro_bias"]) @ up_axis(rec)
    t = t_rel(rec, g.t_ns)
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (wz[1:] + wz[:-1]) * np.diff(t))])
    truth_yaw = np.interp(g.t_ns, rec.truth.t_ns, rec.truth.yaw)
    err = yaw - (truth_yaw - truth_yaw[0])
    turned = abs(truth_yaw[-1] - truth_yaw[0])
    assert turned > math.radians(150)
    assert np.max(np.abs(err)) < math.radians(2.0)
    # counter-clockwise positive: the first turn in place of warehouse_aisles is +90° (left)
    wa = rec_of("warehouse_aisles", 1, "belt_upright", quiet_phone=True)
    kind, t0, t1 = next(p for p in wa.hidden["phases"] if p[0] == "turn" and p[2] - p[1] > 0.9)
    gw = wa.imu["gyroscope"]
    tw = t_rel(wa, gw.t_ns)
    sel = (tw >= t0) & (tw <= t1)
    rate = (gw.xyz[sel] - wa.hidden["gyro_bias"]) @ up_axis(wa)
    assert abs(np.trapezoid(rate, tw[sel]) - math.radians(90.0)) < math.radians(3.0)


def test_magnetometer_is_earth_field_through_hard_and_soft_iron_away_from_racks() -> None:
    rec = rec_of("paper_loop", 1, "belt_upright", quiet_phone=True)
    m = rec.imu["magnetometer"].xyz
    a_inv = np.linalg.inv(rec.hidden["soft_iron"])
    h = (m - rec.hidden["hard_iron_uT"]) @ a_inv.T
    norm_e = np.linalg.norm(rec.hidden["earth_field_uT"])
    assert np.max(np.abs(np.linalg.norm(h, axis=1) - norm_e)) < 0.05
    # the raw readings are not on a sphere (the iron is there to be calibrated)
    assert np.ptp(np.linalg.norm(m, axis=1)) > 5.0
    # among steel racks the field strength departs from the Earth's
    wa = rec_of("warehouse_aisles", 1, "belt_upright", quiet_phone=True)
    hw = (wa.imu["magnetometer"].xyz - wa.hidden["hard_iron_uT"]) @ np.linalg.inv(wa.hidden["soft_iron"]).T
    dev = np.abs(np.linalg.norm(hw, axis=1) - np.linalg.norm(wa.hidden["earth_field_uT"]))
    assert np.max(dev) > 3.0


def test_split_gravity_mode_accelerometer_plus_gravity_is_total() -> None:
    sc = paper_line(2, mount="belt_upright")
    tot = simulate(sc, 5)
    spl = simulate(sc.with_phone(gravity_mode="split"), 5)
    assert set(spl.imu) == {"accelerometer", "gravity", "gyroscope", "magnetometer"}
    assert set(tot.imu) == {"totalacceleration", "gyroscope", "magnetometer"}
    acc, grav = spl.imu["accelerometer"], spl.imu["gravity"]
    assert np.array_equal(acc.t_ns, grav.t_ns) and np.array_equal(acc.t_ns, tot.imu["totalacceleration"].t_ns)
    assert np.allclose(acc.xyz + grav.xyz, tot.imu["totalacceleration"].xyz, atol=1e-9)
    assert np.allclose(np.linalg.norm(grav.xyz, axis=1), GRAVITY)
    cos = grav.xyz @ up_axis(spl) / GRAVITY
    assert np.min(cos) > math.cos(math.radians(5.0))  # a fused estimate: close, not exact
    assert np.array_equal(spl.imu["gyroscope"].xyz, tot.imu["gyroscope"].xyz)


def test_sample_times_have_their_own_streams_jitter_and_gaps() -> None:
    rec = simulate(paper_line(1).with_phone(gap_prob_per_s=0.1), 3)
    ta, tg, tm = (rec.imu[s].t_ns for s in ("totalacceleration", "gyroscope", "magnetometer"))
    assert not np.array_equal(ta[:50], tg[:50])
    for t, hz in ((ta, 80.0), (tg, 80.0), (tm, 50.0)):
        dt = np.diff(t) / 1e9
        assert np.all(dt > 0)
        assert abs(np.median(dt) - 1 / hz) < 0.02 / hz
        normal = dt < 1.5 / hz
        assert 0.5e-3 < np.std(dt[normal]) < 4e-3  # 1.5 ms jitter on each sample
    gaps = rec.hidden["gaps_s"]
    assert len(gaps) >= 2
    big = np.diff(ta) / 1e9 > 0.15
    assert big.sum() >= 1
    # every sensor is silent inside a gap
    a, b = gaps[0]
    for t in (ta, tg, tm):
        tt = t_rel(rec, t)
        assert not np.any((tt >= a) & (tt < b))


# ---------------------------------------------------------------------------------------------
# Plan and truth
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_truth_track_follows_the_plan(name: str) -> None:
    rec = rec_of(name)
    tr = rec.truth
    wps = rec.scenario.waypoints()
    pts = np.stack([tr.x, tr.y], axis=1)
    for wx, wy in wps:
        assert np.min(np.hypot(pts[:, 0] - wx, pts[:, 1] - wy)) < 0.03
    end = wps[-1]
    assert math.hypot(tr.x[-1] - end[0], tr.y[-1] - end[1]) < 0.03
    # walked distance ≈ the plan's polyline (corners are rounded)
    poly = sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(wps[:-1], wps[1:], strict=True))
    assert poly - 0.1 < tr.distance_m < poly * 1.06
    # still phases stay put; motion has walking speed
    still = tr.activity == "still"
    assert np.percentile(tr.speed[still], 99) < 0.1
    assert 0.8 < np.median(tr.speed[~still]) < 1.6
    assert tr.activity[0] == "still" and tr.activity[-1] == "still"


def test_paper_line_is_50_m_out_and_back_with_the_papers_stops() -> None:
    rec = rec_of("paper_line")
    tr = rec.truth
    t = t_rel(rec, tr.t_ns)
    assert abs(tr.distance_m - 50.0) < 0.01
    assert np.all(tr.activity[t < 15.0] == "still")
    assert np.max(tr.y) == pytest.approx(25.5, abs=0.03)
    assert np.max(np.abs(tr.x - 15.0)) < 0.1  # along the line from anchor 2 to anchor 5 (sway only)
    # a 10 s stop at the far end, after turning back
    far = (tr.y > 25.4) & (tr.activity == "still")
    assert np.ptp(t[far]) > 11.0
    assert abs(math.remainder(tr.heading[far][-1] - math.radians(-90.0), 2 * math.pi)) < 0.05


def test_turn_in_place_rotates_the_body_without_steps_or_displacement() -> None:
    rec = rec_of("warehouse_aisles")
    tr = rec.truth
    t = t_rel(rec, tr.t_ns)
    turns = [p for p in rec.hidden["phases"] if p[0] == "turn" and p[2] - p[1] > 0.9]
    assert len(turns) >= 4
    for _, t0, t1 in turns:
        sel = (t >= t0) & (t <= t1)
        assert np.all(tr.activity[sel] == "still")
        assert np.hypot(np.ptp(tr.x[sel]), np.ptp(tr.y[sel])) < 0.03
        rate = np.abs(np.diff(np.unwrap(tr.heading[sel]))) * 100.0
        assert 1.0 < np.max(rate) < 3.5  # rad/s: 60–200 °/s
        st = rec.truth.steps
        inside = (st.t_start_ns > tr.t_ns[sel][0]) & (st.t_start_ns < tr.t_ns[sel][-1])
        assert not inside.any()


def test_truth_at_interpolates_the_truth() -> None:
    rec = rec_of("paper_line")
    tr = rec.truth
    x, y, h = rec.truth_at(tr.t_ns[500])
    assert (x, y, h) == pytest.approx((tr.x[500], tr.y[500], tr.heading[500]))
    xs, ys, _ = rec.truth_at(tr.t_ns[500:502] + 5_000_000)
    assert xs[0] == pytest.approx(0.5 * (tr.x[500] + tr.x[501]))


# ---------------------------------------------------------------------------------------------
# UWB
# ---------------------------------------------------------------------------------------------


def test_line_of_sight_ranges_have_the_configured_noise() -> None:
    rec = rec_of("paper_loop")
    rt = rec.range_truth
    res = rec.ranges.range_m - rt.true_range_m
    los = ~rt.shadowed & ~rt.nlos & ~rt.outlier
    assert los.sum() > 1000
    sigma = rec.scenario.uwb.range_sigma
    assert abs(np.std(res[los]) - sigma) < 0.1 * sigma
    assert abs(np.mean(res[los])) < 0.01


def test_shadowed_and_rack_blocked_ranges_are_biased_long() -> None:
    rec = rec_of("warehouse_aisles")
    rt = rec.range_truth
    res = rec.ranges.range_m - rt.true_range_m
    clean = ~rt.outlier
    sh = rt.shadowed & ~rt.nlos & clean
    nl = rt.nlos & ~rt.shadowed & clean
    assert sh.sum() > 200 and nl.sum() > 200
    assert 0.15 < np.mean(res[sh]) < 0.4
    assert 0.5 < np.mean(res[nl]) < 1.2
    lo, hi = rec.scenario.uwb.nlos_bias_m
    assert np.all((rt.bias_m[nl] >= lo - 1e-12) & (rt.bias_m[nl] <= hi + 1e-12))
    # shadowed means the anchor is in front of the walker (the blinker is on the back)
    paper = rec_of("paper_line")
    assert not paper.range_truth.nlos.any()
    assert 0.3 < paper.range_truth.shadowed.mean() < 0.7
    assert paper.range_truth.outlier.sum() >= 1


def test_range_times_are_in_the_uwb_master_clock() -> None:
    rec = rec_of("paper_loop")
    rg = rec.ranges
    t_phone = rec.uwb_to_phone_ns(rg.t_ns)
    assert np.array_equal(t_phone, rg.t_ns - rec.clock_offset_ns)
    tx, ty = rec.tag_truth_at(t_phone)
    anc = rec.site.anchor_xyz()
    az = np.array([anc[a] for a in rg.anchor])
    d = np.sqrt((az[:, 0] - tx) ** 2 + (az[:, 1] - ty) ** 2 + (az[:, 2] - rec.site.tag_height_m) ** 2)
    assert np.max(np.abs(d - rec.range_truth.true_range_m)) < 0.01
    # ignoring the offset would misplace the blinker at walking speed
    tx2, ty2 = rec.tag_truth_at(rg.t_ns)
    assert np.max(np.hypot(tx2 - tx, ty2 - ty)) > 0.5 * abs(rec.clock_offset_ns) / 1e9


def test_master_fixes_are_near_the_blinker_most_of_the_time() -> None:
    rec = rec_of("paper_line")
    fx = rec.fixes
    tx, ty = rec.tag_truth_at(rec.uwb_to_phone_ns(fx.t_ns))
    err = np.hypot(fx.x - tx, fx.y - ty)
    assert len(fx) > 0.9 * rec.duration_s * rec.scenario.uwb.rate_hz
    assert np.median(err) < 0.3
    assert np.mean(err < 0.3) > 0.6
    assert np.all((fx.quality >= 0) & (fx.quality <= 100))


def test_master_solve_is_exact_on_perfect_ranges_and_drops_what_it_cannot_solve() -> None:
    rec = rec_of("paper_line")
    anc = np.array([[a.x, a.y, a.z] for a in rec.site.anchors])
    rng = np.random.default_rng(0)
    xy = rng.uniform([2, 2], [28, 24], (50, 2))
    d = np.sqrt(((xy[:, None, :] - anc[None, :, :2]) ** 2).sum(-1) + (1.0 - anc[None, :, 2]) ** 2)
    d[:10, [2, 4, 5]] = np.nan  # three anchors (1, 2, 4): still solvable
    d[10:15, 2:] = np.nan  # two anchors: not
    d[15:20, 3:] = np.nan  # three anchors on one line (1, 2, 3): a mirror ambiguity
    sol, q, ok = master_solve(d, anc, 1.0)
    assert np.all(ok[:10]) and not np.any(ok[10:20]) and np.all(ok[20:])
    assert np.max(np.abs(sol[ok] - xy[ok])) < 1e-6
    assert np.all(q[20:] == 100)


def test_anchor_ranges_cover_every_pair_with_repeats() -> None:
    rec = rec_of("paper_line")
    ar = rec.anchor_ranges
    n = len(rec.site.anchors)
    assert len(set(zip(ar.a, ar.b, strict=True))) == n * (n - 1) // 2
    anc = rec.site.anchor_xyz()
    true = np.array([np.linalg.norm(anc[a] - anc[b]) for a, b in zip(ar.a, ar.b, strict=True)])
    assert abs(np.std(ar.range_m - true) - rec.scenario.uwb.range_sigma) < 0.03


# ---------------------------------------------------------------------------------------------
# Delivery and files
# ---------------------------------------------------------------------------------------------


def test_imu_chunks_interleave_all_sensors_in_time_order_and_lose_nothing() -> None:
    rec = rec_of("paper_line")
    chunks = list(rec.imu_chunks(0.25))
    for name, full in rec.imu.items():
        mine = [c for c in chunks if c.sensor == name]
        assert np.array_equal(np.concatenate([c.t_ns for c in mine]), full.t_ns)
        assert np.array_equal(np.concatenate([c.xyz for c in mine]), full.xyz)
    starts = np.array([c.t_ns[0] for c in chunks])
    window = (starts - rec.t_start_ns) // 250_000_000
    assert np.all(np.diff(window) >= 0)
    assert all(c.sensor in SENSORS for c in chunks)


class Recorder:
    """Stands in for a PersonTracker: records what it is fed, in order."""

    def __init__(self) -> None:
        self.log: list[tuple[str, int, int]] = []
        self.finished = False

    def feed(self, item: ImuChunk | UwbFixes | UwbRanges) -> None:
        kind = "imu" if isinstance(item, ImuChunk) else "fixes" if isinstance(item, UwbFixes) else "ranges"
        self.log.append((kind, int(item.t_ns[0]), int(item.t_ns[-1])))

    def drain(self):  # noqa: ANN201
        from tracker.types import TrackerOutput

        return TrackerOutput()

    def finish(self) -> None:
        self.finished = True


def test_feed_delivers_imu_and_uwb_live_in_phone_time_order() -> None:
    rec = rec_of("paper_line")
    tr = Recorder()
    rec.feed(tr, fixes=True, ranges=True)
    assert tr.finished
    n_fix = sum(1 for k, *_ in tr.log if k == "fixes")
    assert n_fix > 100
    fixes = [e for e in tr.log if e[0] == "fixes"]
    assert sum(1 for _ in fixes) and fixes[0][1] == rec.fixes.t_ns[0]
    # UWB data comes after the IMU data of its (phone-clock) time, and at most one window later
    imu_idx = np.array([i for i, e in enumerate(tr.log) if e[0] == "imu"])
    imu_t0 = np.array([tr.log[i][1] for i in imu_idx])
    imu_t1 = np.array([tr.log[i][2] for i in imu_idx])
    for i, (kind, _, t1) in enumerate(tr.log):
        if kind != "imu":
            t_phone = t1 - rec.clock_offset_ns
            assert np.all(imu_t0[imu_idx > i] > t_phone)
            assert np.all(imu_t1[imu_idx < i] < t_phone + 250_000_000)


def test_written_files_parse_in_the_design_formats(tmp_path) -> None:  # noqa: ANN001
    sc = paper_line(1).with_phone(gravity_mode="split")
    rec = simulate(sc, 2)
    paths = write_recording(rec, tmp_path)
    lines = paths["phone"].read_text().splitlines()
    ids = []
    for line in lines:
        msg = json.loads(line)
        assert set(msg) == {"messageId", "sessionId", "deviceId", "payload"}
        ids.append(msg["messageId"])
        for r in msg["payload"]:
            assert r["name"] in SENSORS and isinstance(r["time"], int) and set(r["values"]) == {"x", "y", "z"}
    assert ids == list(range(len(lines)))
    assert abs(len(lines) - rec.duration_s / 0.25) < 0.05 * len(lines)
    phone = formats.read_phone(paths["phone"])
    for name, c in rec.imu.items():
        assert np.array_equal(phone.chunks[name].t_ns, c.t_ns)
        assert np.array_equal(phone.chunks[name].xyz, c.xyz)
    header = lambda p: p.read_text().splitlines()[0]  # noqa: E731
    assert header(paths["fixes"]) == "time_ns,tag,x,y,z,quality"
    assert header(paths["ranges"]) == "time_ns,tag,anchor,range_m"
    assert header(paths["anchor_ranges"]) == "a,b,range_m"
    assert header(paths["truth"]) == "time_ns,x,y,heading_rad,activity"
    fx = formats.read_uwb(paths["fixes"]).fixes[rec.tag_id]
    assert np.array_equal(fx.x, rec.fixes.x) and np.array_equal(fx.t_ns, rec.fixes.t_ns)
    rg = formats.read_uwb(paths["ranges"]).ranges[rec.tag_id]
    assert np.array_equal(rg.range_m, rec.ranges.range_m)
    site = formats.read_site(paths["site"])
    assert [a.id for a in site.anchors] == ["1", "2", "3", "4", "5", "6"] and site.anchors[0].x == 0.0
    assert len(formats.read_anchor_ranges(paths["anchor_ranges"])) == len(rec.anchor_ranges.range_m)
    rows = paths["truth"].read_text().splitlines()[1:]
    assert len(rows) == len(rec.truth.t_ns) and rows[0].endswith(",still")
    meta = json.loads(paths["meta"].read_text())
    assert meta["beta"] == rec.beta and meta["step_count"] == rec.truth.step_count


def test_simulate_command_writes_a_recording(tmp_path, capsys) -> None:  # noqa: ANN001
    from server.cli import main

    out = tmp_path / "rec"
    code = main(
        ["simulate", "--scenario", "warehouse_aisles", "--seed", "3", "--mount", "pocket", "-o", str(out)]
    )
    assert code == 0
    assert {p.name for p in out.iterdir()} >= {
        "phone.jsonl",
        "uwb_fixes.csv",
        "uwb_ranges.csv",
        "site.json",
        "truth.csv",
        "anchor_ranges.csv",
    }
    said = capsys.readouterr().out
    assert "warehouse_aisles seed 3 (pocket, total)" in said
    site = formats.read_site(out / "site.json")
    assert len(site.racks) == 8 and len(site.anchors) == 8


def test_custom_plan_with_explicit_turns_runs() -> None:
    site = paper_line().site
    sc = Scenario(
        "square",
        site,
        (Stop(3.0), Walk(10.0, 5.0, 1.0), Walk(10.0, 10.0), Turn(-90.0), Stop(2.0), Walk(5.0, 5.0, 1.5, 0.8)),
        start_xy=(5.0, 5.0),
    )
    rec = simulate(sc, 0)
    assert math.hypot(rec.truth.x[-1] - 5.0, rec.truth.y[-1] - 5.0) < 0.03
    assert rec.truth.step_count > 20
    assert warehouse_aisles(0).site.racks and paper_loop(0).reference

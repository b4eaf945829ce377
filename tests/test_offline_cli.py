"""``humantrack track`` end to end: real files in, the track CSV (and events CSV) out, clear errors.

The walk below is synthetic but physical: a phone upright on the belt (Android axes, y up) records a
still start, a straight walk at 1.8 steps/s along +x, and a still end; a UWB master sees the tag at
10 Hz with 10 cm noise. It is written with tracker.formats' writers, so the command reads exactly
what the simulator and the phone logger write.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from server.cli.track import main
from tracker.formats import (
    STANDARD_GRAVITY,
    read_events,
    read_track,
    write_phone_jsonl,
    write_site,
    write_uwb_fixes_csv,
    write_uwb_ranges_csv,
)
from tracker.types import Anchor, ImuChunk, Site, UwbFixes, UwbRanges

FIX = Path(__file__).parent / "fixtures"
T0 = 1_700_000_000_000_000_000
RATE_HZ = 80.0
STILL_S, WALK_S, END_S = 6.0, 20.0, 4.0
STEP_HZ, STEP_M = 1.8, 0.7
START_XY = (2.0, 5.0)
TRUE_STEPS = round(WALK_S * STEP_HZ)  # 36
SITE = Site(
    anchors=(
        Anchor("A1", 0, 0, 2.5),
        Anchor("A2", 30, 0, 2.5),
        Anchor("A3", 30, 12, 2.5),
        Anchor("A4", 0, 12, 2.5),
    )
)


def _truth_x(t_s: np.ndarray) -> np.ndarray:
    walk = np.clip(t_s - STILL_S, 0.0, WALK_S)
    return START_XY[0] + walk * STEP_HZ * STEP_M


def _walk(seed: int = 11, ios: bool = False) -> tuple[dict[str, ImuChunk], UwbFixes]:
    rng = np.random.default_rng(seed)
    n = int((STILL_S + WALK_S + END_S) * RATE_HZ)
    t_s = np.arange(n) / RATE_HZ + rng.normal(0.0, 0.0005, n)
    t_s.sort()
    walking = (t_s >= STILL_S) & (t_s < STILL_S + WALK_S)
    phase = 2 * np.pi * STEP_HZ * (t_s - STILL_S)
    vertical = np.where(walking, 2.2 * np.sin(phase), 0.0)
    forward = np.where(walking, 0.8 * np.sin(phase + np.pi / 2), 0.0)  # phone z points backwards
    sway = np.where(walking, 0.4 * np.sin(phase / 2), 0.0)
    acc = np.column_stack([sway, STANDARD_GRAVITY + vertical, -forward]) + rng.normal(0, 0.08, (n, 3))
    # pelvis rotation: yaw (about the phone's y, vertical) once per stride, pitch and roll per step
    yaw = np.where(walking, 0.35 * np.cos(phase / 2), 0.0)
    pitch = np.where(walking, 0.3 * np.cos(phase), 0.0)
    roll = np.where(walking, 0.2 * np.sin(phase), 0.0)
    gyro = np.column_stack([pitch, yaw, roll]) + rng.normal(0.0, 0.004, (n, 3)) + [0.002, -0.001, 0.0015]
    t_ns = T0 + np.round(t_s * 1e9).astype(np.int64)
    if ios:  # Sensor Logger on iOS without "Standardise Units & Frames": negated, in g
        acc = -acc / STANDARD_GRAVITY
    chunks = {
        "totalacceleration": ImuChunk("totalacceleration", t_ns, acc),
        "gyroscope": ImuChunk("gyroscope", t_ns + 1_000_000, gyro),
    }
    tf = np.arange(0.05, STILL_S + WALK_S + END_S, 0.1)
    fixes = UwbFixes(
        T0 + np.round(tf * 1e9).astype(np.int64),
        _truth_x(tf) + rng.normal(0, 0.1, len(tf)),
        START_XY[1] + rng.normal(0, 0.1, len(tf)),
        np.full(len(tf), 1.0),
        np.full(len(tf), 80.0),
    )
    return chunks, fixes


@pytest.fixture(scope="module")
def walk_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("walk")
    chunks, fixes = _walk()
    files = {"phone": d / "phone.jsonl", "uwb": d / "uwb.csv", "site": d / "site.json", "d": d}
    write_phone_jsonl(files["phone"], chunks, "belt-phone", "walk-1")
    write_uwb_fixes_csv(files["uwb"], {"tag7": fixes})
    write_site(files["site"], SITE)
    return files


@pytest.fixture(scope="module")
def walk_run(walk_files: dict[str, Path]) -> dict[str, object]:
    d = walk_files["d"]
    out, ev = d / "track.csv", d / "events.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "server.cli", "track", "--phone", str(walk_files["phone"]), "--uwb",
         str(walk_files["uwb"]), "--site", str(walk_files["site"]), "--events", str(ev), "-o", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    return {"proc": proc, "track": read_track(out) if out.exists() else [], "events": ev}


def _by_source(rows):
    return {s: [p for p in rows if p.source == s] for s in ("fused", "pdr", "uwb")}


def _step_rows(fused):
    """The fused rows of detected steps (they have a step length; the rows between steps do not)."""
    return [p for p in fused if np.isfinite(p.step_length)]


def test_walk_with_uwb_gives_one_fused_and_one_pdr_row_per_step_and_one_uwb_row_per_fix(walk_run):
    proc = walk_run["proc"]
    assert proc.returncode == 0, proc.stderr
    rows = _by_source(walk_run["track"])
    n_fixes = len(np.arange(0.05, STILL_S + WALK_S + END_S, 0.1))
    assert len(rows["uwb"]) == n_fixes
    steps = _step_rows(rows["fused"])
    assert abs(len(rows["pdr"]) - TRUE_STEPS) <= 3
    assert [p.t_ns for p in steps] == [p.t_ns for p in rows["pdr"]]
    times = [p.t_ns for p in walk_run["track"]]
    assert times == sorted(times)
    # the summary line says what was written
    assert f"{len(rows['pdr'])} steps" in proc.stdout
    assert f"({len(rows['fused'])} fused, {len(rows['pdr'])} pdr, {n_fixes} uwb)" in proc.stdout


def test_walk_fused_rows_follow_the_fixes_between_steps(walk_run):
    """Between steps the fused pose is in the track too (as in the server's track.csv), at the
    10 Hz fixes' rate: a reader interpolating the track in time finds the standing worker where
    they stand, not sliding towards their next step, and the walker between two steps."""
    fused = _by_source(walk_run["track"])["fused"]
    steps = {p.t_ns for p in _step_rows(fused)}
    between = [p for p in fused if p.t_ns not in steps]
    t_s = np.array([(p.t_ns - T0) / 1e9 for p in between])
    start, end = t_s[t_s < STILL_S], t_s[t_s > STILL_S + WALK_S + 1.0]
    assert len(start) >= 8 * (STILL_S - 2) and len(end) >= 8 * (END_S - 2)
    walking = t_s[(t_s > STILL_S + 2.0) & (t_s < STILL_S + WALK_S - 1.0)]
    assert len(walking) >= 5 * (WALK_S - 3.0)  # walking too, beside the ~2 steps a second
    # a fix draws when no pose has been drawn for 0.05 s (fused_pose_between_steps_s)
    drawn = sorted(fused, key=lambda p: p.t_ns)
    gaps = [(b.t_ns - a.t_ns) / 1e9 for a, b in zip(drawn, drawn[1:], strict=False) if b.t_ns not in steps]
    assert min(gaps) >= 0.05
    for p, t in zip(between, t_s, strict=True):
        if t < STILL_S or t > STILL_S + WALK_S + 1.0:
            assert p.x == pytest.approx(float(_truth_x(np.array([t]))[0]), abs=0.3)
            assert p.y == pytest.approx(START_XY[1], abs=0.3)


def test_walk_fused_track_ends_where_the_walker_stopped(walk_run):
    fused = _by_source(walk_run["track"])["fused"]
    end_x = START_XY[0] + TRUE_STEPS * STEP_M
    assert fused[-1].x == pytest.approx(end_x, abs=1.0)
    assert fused[-1].y == pytest.approx(START_XY[1], abs=1.0)
    steps = _step_rows(fused)
    lengths = np.array([p.step_length for p in steps])
    assert np.all((lengths > 0.2) & (lengths < 1.5))
    assert {p.activity for p in steps} == {"motion"}


def test_events_csv_lists_activity_changes_and_steps(walk_run):
    events = read_events(walk_run["events"])
    kinds = [e.event for e in events]
    steps = [e for e in events if e.event == "step"]
    assert len(steps) == len(_by_source(walk_run["track"])["pdr"])
    assert all(isinstance(e.value, float) and e.value > 0 for e in steps)
    activity = [e.value for e in events if e.event == "activity"]
    assert "motion" in activity and "still" in activity
    assert kinds  # written in time order
    assert [e.t_ns for e in events] == sorted(e.t_ns for e in events)


@pytest.mark.parametrize("source", ["fused", "pdr", "uwb"])
def test_source_option_keeps_one_kind_of_row(walk_files, walk_run, tmp_path, source):
    out = tmp_path / "t.csv"
    rc = main(["--phone", str(walk_files["phone"]), "--uwb", str(walk_files["uwb"]), "--site",
               str(walk_files["site"]), "--source", source, "-o", str(out)])  # fmt: skip
    assert rc == 0
    rows = read_track(out)
    assert {p.source for p in rows} == {source}
    assert len(rows) == len(_by_source(walk_run["track"])[source])


def test_walk_without_uwb_is_pdr_only(walk_files, tmp_path):
    out = tmp_path / "t.csv"
    assert main(["--phone", str(walk_files["phone"]), "-o", str(out)]) == 0
    rows = _by_source(read_track(out))
    assert not rows["uwb"]
    assert abs(len(rows["pdr"]) - TRUE_STEPS) <= 3
    # dead reckoning from the origin: the walked distance is about right
    travelled = np.hypot(rows["pdr"][-1].x - rows["pdr"][0].x, rows["pdr"][-1].y - rows["pdr"][0].y)
    assert travelled == pytest.approx((TRUE_STEPS - 1) * STEP_M, rel=0.5)


def test_ios_unstandardised_recording_is_converted_and_tracks_like_android(tmp_path, capsys):
    results = {}
    for ios in (False, True):
        chunks, _ = _walk(seed=5, ios=ios)
        phone = tmp_path / f"phone_{ios}.jsonl"
        write_phone_jsonl(phone, chunks, "d", "s")
        out = tmp_path / f"t_{ios}.csv"
        assert main(["--phone", str(phone), "--source", "pdr", "-o", str(out)]) == 0
        results[ios] = read_track(out)
    assert "Standardise Units & Frames" in capsys.readouterr().err
    a, b = results[False], results[True]
    assert len(a) == len(b) and abs(len(a) - TRUE_STEPS) <= 3
    np.testing.assert_allclose([p.x for p in b], [p.x for p in a], atol=1e-6)


def test_oxford_excerpt_yields_its_steps_as_pdr_rows(tmp_path):
    out = tmp_path / "t.csv"
    proc = _run(["--phone", str(FIX / "oxford_user1_hand_excerpt.csv"), "--source", "pdr", "-o", str(out)])
    assert proc.returncode == 0, proc.stderr
    rows = read_track(out)
    assert {p.source for p in rows} == {"pdr"}
    assert f"{len(rows)} steps (the file's ground truth: 33)" in proc.stdout


def test_oxford_excerpt_step_count_is_close_to_its_ground_truth(tmp_path):
    out = tmp_path / "t.csv"
    assert main(["--phone", str(FIX / "oxford_user1_hand_excerpt.csv"), "-o", str(out)]) == 0
    rows = _by_source(read_track(out))
    assert not rows["uwb"]
    assert len(rows["pdr"]) == len(rows["fused"])
    assert abs(len(rows["pdr"]) - 33) <= 33 * 0.15  # the excerpt's ground truth is 33 steps


@pytest.mark.parametrize(
    "name", ["sensorlogger_push.jsonl", "sensorlogger_export", "sensorlogger_export.zip", "getsensordata.txt"]
)
def test_every_fixture_format_runs_through_the_command(tmp_path, capsys, name):
    out = tmp_path / "t.csv"
    assert main(["--phone", str(FIX / name), "-o", str(out)]) == 0
    assert out.read_text().splitlines()[0] == "time_ns,x,y,heading_rad,source,activity,step_length_m"
    assert "0 steps" in capsys.readouterr().out  # a fraction of a second of standing still


# ---------------------------------------------------------------- errors: exit 2, path:line, no traceback


def _run(args: list[str], cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "server.cli", "track", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
    )


def test_missing_phone_file_exits_2_without_traceback(tmp_path):
    proc = _run(["--phone", str(tmp_path / "nope.jsonl"), "-o", str(tmp_path / "t.csv")])
    assert proc.returncode == 2
    assert f"{tmp_path / 'nope.jsonl'}: no such file" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "t.csv").exists()


def test_malformed_phone_file_reports_path_and_line(tmp_path, walk_files):
    lines = walk_files["phone"].read_text().splitlines()
    lines[2] = lines[2][: len(lines[2]) // 2]  # a line cut in half, as a crash mid-write leaves it
    bad = tmp_path / "cut.jsonl"
    bad.write_text("\n".join(lines) + "\n")
    proc = _run(["--phone", str(bad), "-o", str(tmp_path / "t.csv")])
    assert proc.returncode == 2
    assert f"{bad}:3: expected a Sensor Logger push message" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_recording_stopped_mid_write_is_read_without_its_cut_last_line(tmp_path, walk_files, capsys):
    """The last message cut short with no newline after it (a logger killed while appending): the
    recording is tracked without it and the command says so; cut short with a newline after it,
    it is a broken line like any other."""
    lines = walk_files["phone"].read_text().splitlines()
    cut = tmp_path / "cut.jsonl"
    cut.write_text("\n".join(lines[:-1]) + "\n" + lines[-1][: len(lines[-1]) // 2])
    assert main(["--phone", str(cut), "-o", str(tmp_path / "t.csv")]) == 0
    assert f"{cut}: the last line ({len(lines)}) is cut short" in capsys.readouterr().err
    cut.write_text("\n".join(lines[:-1]) + "\n" + lines[-1][: len(lines[-1]) // 2] + "\n")
    proc = _run(["--phone", str(cut), "-o", str(tmp_path / "t2.csv")])
    assert (
        proc.returncode == 2 and f"{cut}:{len(lines)}: expected a Sensor Logger push message" in proc.stderr
    )


def test_a_few_broken_lines_of_a_long_logfile_are_skipped_and_said(tmp_path, capsys):
    """A GetSensorData logfile of 400 samples with one line cut short is tracked, and the command
    says which line it skipped; the same with a tenth of its lines cut short is refused there."""
    lines = ["% Date of creation: Mon Sep 05 16:50:35 GMT+02:00 2016"]
    for k in range(400):
        t = 0.01 * k
        lines += [f"ACCE;{t:.3f};{5 + t:.3f};0.1;9.8;0.2;3", f"GYRO;{t:.3f};{5 + t:.3f};0.0;0.0;0.0;3"]
    lines[200] = lines[200][:12]  # line 201, a GYRO line
    log = tmp_path / "log.txt"
    log.write_text("\n".join(lines) + "\n")
    assert main(["--phone", str(log), "-o", str(tmp_path / "t.csv")]) == 0
    err = capsys.readouterr().err
    assert f"{log}: 1 of 400 GYRO lines malformed and skipped, the first at line 201" in err
    for k in range(2, len(lines), 20):
        lines[k] = lines[k][:12]
    log.write_text("\n".join(lines) + "\n")
    proc = _run(["--phone", str(log), "-o", str(tmp_path / "t2.csv")])
    assert proc.returncode == 2 and f"{log}:3: expected 'GYRO;AppTimestamp" in proc.stderr


def test_malformed_uwb_and_site_files_report_path_and_line(tmp_path, walk_files):
    uwb = tmp_path / "uwb.csv"
    uwb.write_text("time_ns,tag,x,y\n1,t,1.0,2.0\n2,t,1.0,two\n")
    proc = _run(["--phone", str(walk_files["phone"]), "--uwb", str(uwb), "-o", str(tmp_path / "t.csv")])
    assert (
        proc.returncode == 2 and f"{uwb}:3: expected y (column 4) to be a number, found 'two'" in proc.stderr
    )
    site = tmp_path / "site.json"
    site.write_text('{"anchors": [\n  {"id": "A1", "x": 0, "y": 0}\n  {"id": "A2", "x": 1, "y": 0}\n]}\n')
    proc = _run(["--phone", str(walk_files["phone"]), "--site", str(site), "-o", str(tmp_path / "t.csv")])
    assert proc.returncode == 2 and f"{site}:3: expected a site as JSON" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_ranges_without_site_say_a_site_is_needed(tmp_path, walk_files, capsys):
    rc = main(
        [
            "--phone",
            str(walk_files["phone"]),
            "--uwb",
            str(FIX / "uwb_ranges.csv"),
            "-o",
            str(tmp_path / "t.csv"),
        ]
    )
    assert rc == 2
    assert "a site is needed for ranges" in capsys.readouterr().err


def test_ranges_with_site_are_tracked(tmp_path, walk_files):
    chunks, fixes = _walk()
    anchors = SITE.anchor_xyz()
    t, a, r = [], [], []
    rng = np.random.default_rng(2)
    for k in range(len(fixes)):
        p = np.array([fixes.x[k], fixes.y[k], 1.0])
        for aid, axyz in anchors.items():
            t.append(int(fixes.t_ns[k]))
            a.append(aid)
            r.append(float(np.linalg.norm(p - axyz) + rng.normal(0, 0.05)))
    ranges_csv = tmp_path / "ranges.csv"
    write_uwb_ranges_csv(ranges_csv, {"tag7": UwbRanges(np.array(t), tuple(a), np.array(r))})
    out = tmp_path / "t.csv"
    rc = main(
        [
            "--phone",
            str(walk_files["phone"]),
            "--uwb",
            str(ranges_csv),
            "--site",
            str(walk_files["site"]),
            "-o",
            str(out),
        ]
    )
    assert rc == 0
    fused = _by_source(read_track(out))["fused"]
    assert fused[-1].x == pytest.approx(START_XY[0] + TRUE_STEPS * STEP_M, abs=1.5)


def test_several_tags_need_the_tag_option(tmp_path, walk_files, capsys):
    _, fixes = _walk()
    uwb = tmp_path / "two.csv"
    write_uwb_fixes_csv(uwb, {"tag7": fixes, "tag9": fixes})
    args = ["--phone", str(walk_files["phone"]), "--uwb", str(uwb), "--site", str(walk_files["site"])]
    assert main([*args, "-o", str(tmp_path / "t.csv")]) == 2
    assert "tag7, tag9: choose one with --tag" in capsys.readouterr().err
    assert main([*args, "--tag", "tag8", "-o", str(tmp_path / "t.csv")]) == 2
    assert "no tag 'tag8'" in capsys.readouterr().err
    assert main([*args, "--tag", "tag9", "--source", "uwb", "-o", str(tmp_path / "t.csv")]) == 0
    assert len(read_track(tmp_path / "t.csv")) == len(fixes)


def test_recording_without_accelerometer_is_refused(tmp_path, capsys):
    chunks, _ = _walk()
    phone = tmp_path / "gyro_only.jsonl"
    write_phone_jsonl(phone, {"gyroscope": chunks["gyroscope"]}, "d", "s")
    assert main(["--phone", str(phone), "-o", str(tmp_path / "t.csv")]) == 2
    assert "expected accelerometer samples" in capsys.readouterr().err


def test_source_smoothed_writes_the_fused_rows_smoothed_and_nearer_the_walk(walk_files, walk_run, tmp_path):
    out = tmp_path / "s.csv"
    rc = main(["--phone", str(walk_files["phone"]), "--uwb", str(walk_files["uwb"]), "--site",
               str(walk_files["site"]), "--source", "smoothed", "-o", str(out)])  # fmt: skip
    assert rc == 0
    rows = read_track(out)
    fused = _by_source(walk_run["track"])["fused"]
    assert {p.source for p in rows} == {"smoothed"}
    assert [p.t_ns for p in rows] == [p.t_ns for p in fused]  # one smoothed row per fused row
    t_s = np.array([(p.t_ns - T0) / 1e9 for p in rows])
    walking = (t_s > STILL_S + 2) & (t_s < STILL_S + WALK_S)
    err_s = np.abs(np.array([p.x for p in rows]) - _truth_x(t_s))[walking]
    err_f = np.abs(np.array([p.x for p in fused]) - _truth_x(t_s))[walking]
    assert err_s.mean() < err_f.mean()
    assert "smoothed" not in {p.source for p in walk_run["track"]}  # never part of "all"

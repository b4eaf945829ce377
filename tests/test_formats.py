"""Readers and writers of every file format (tracker/formats/) against hand-written fixtures.

Fixtures (tests/fixtures/, see its README):
- sensorlogger_push.jsonl: a test push, then messages 1, 3, 2, 2 (out of order, 2 resent); 6 samples
  (k = 0..5, 12.5 ms apart) of accelerometer, gravity, totalacceleration, gyroscope and
  magnetometeruncalibrated; gyroscopeuncalibrated beside gyroscope in message 2; location, battery,
  pedometer readings; message 3 has string times.
- sensorlogger_export/ and .zip: the same sensors, columns time,seconds_elapsed,z,y,x, samples
  k = 0, 1, 2, 4, 3 (one backwards), a Location.csv, a Metadata.csv.
- getsensordata.txt: the app's header (created 2016-09-05 16:50:35 GMT+02:00), ACCE/GYRO/MAGN with
  jittery AppTimestamp and regular SensorTimestamp, PRES/WIFI/GNSS lines, three POSI points.
- oxford_user1_hand_excerpt.csv: the first 2000 lines of an Oxford trace (33 true steps).
"""

from __future__ import annotations

import io
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker.formats import (
    STANDARD_GRAVITY,
    FormatError,
    detect_ios_unstandardised,
    push_messages,
    read_anchor_ranges,
    read_events,
    read_phone,
    read_site,
    read_track,
    read_uwb,
    standardise,
    write_anchor_ranges_csv,
    write_events_csv,
    write_phone_jsonl,
    write_site,
    write_track_csv,
    write_uwb_fixes_csv,
    write_uwb_ranges_csv,
)
from tracker.types import Anchor, ImuChunk, Pose, Rack, Site, TrackerEvent, UwbFixes, UwbRanges

FIX = Path(__file__).parent / "fixtures"
T0 = 1_700_000_000_000_000_000
DT = 12_500_000
GSD_EPOCH_NS = 1_473_087_035 * 1_000_000_000  # 2016-09-05 14:50:35 UTC


# ---------------------------------------------------------------- Sensor Logger push JSON Lines


def test_jsonl_reader_sorts_out_of_order_messages_and_drops_resent_samples():
    rec = read_phone(FIX / "sensorlogger_push.jsonl")
    assert rec.kind == "sensorlogger-jsonl"
    assert set(rec.chunks) == {"accelerometer", "gravity", "totalacceleration", "gyroscope", "magnetometer"}
    for c in rec.chunks.values():
        np.testing.assert_array_equal(c.t_ns, T0 + DT * np.arange(6))
    # per sensor: 2 resent samples, and 2 steps back in file order (5 -> 2 and 3 -> 2)
    assert rec.duplicates == 5 * 2
    assert rec.backwards == 5 * 2
    assert rec.device_id == "fixture-phone"
    assert rec.session_id == "0d3e5c7a-fixture-session"


def test_jsonl_reader_ignores_the_test_push_and_other_sensors():
    rec = read_phone(FIX / "sensorlogger_push.jsonl")
    assert rec.test_messages == 1
    assert rec.ignored == {"location": 2, "battery": 2, "pedometer": 4}
    # the test push's time (1 s before T0) did not become a sample
    assert min(int(c.t_ns[0]) for c in rec.chunks.values()) == T0


def test_jsonl_reader_reads_string_times_and_values_exactly():
    rec = read_phone(FIX / "sensorlogger_push.jsonl")
    g = rec.chunks["gyroscope"]
    # samples 4 and 5 came with string times; values are the fixture's formulas
    np.testing.assert_allclose(g.xyz[:, 0], 0.001 * np.arange(6))
    np.testing.assert_allclose(g.xyz[:, 2], 0.05 + 0.001 * np.arange(6))
    np.testing.assert_allclose(
        rec.chunks["totalacceleration"].xyz[5], [0.12 + 0.05, 9.79 - 0.10, 0.35 + 0.025]
    )


def test_jsonl_reader_prefers_calibrated_and_falls_back_to_uncalibrated():
    rec = read_phone(FIX / "sensorlogger_push.jsonl")
    # gyroscopeuncalibrated (x offset by 0.01) lost to the calibrated gyroscope
    assert rec.chunks["gyroscope"].xyz[2, 0] == pytest.approx(0.002)
    # magnetometer only came uncalibrated
    assert rec.uncalibrated == ("magnetometer",)
    np.testing.assert_allclose(rec.chunks["magnetometer"].xyz[0], [21.5, -4.0, -39.5])


def test_jsonl_reader_keeps_every_raw_message_for_resending_unchanged():
    rec = read_phone(FIX / "sensorlogger_push.jsonl")
    lines = [s for s in (FIX / "sensorlogger_push.jsonl").read_text().splitlines() if s.strip()]
    assert rec.messages is not None and len(rec.messages) == 5
    assert [rec.messages.raw(i) for i in range(5)] == lines
    assert [m["messageId"] for m in rec.messages] == [0, 1, 3, 2, 2]
    assert rec.messages[0]["payload"][0]["name"] == "test"


# ---------------------------------------------------------------- Sensor Logger zipped CSV export


@pytest.mark.parametrize("name", ["sensorlogger_export", "sensorlogger_export.zip"])
def test_export_reader_reads_columns_by_header_name(name):
    rec = read_phone(FIX / name)
    assert rec.kind == "sensorlogger-csv"
    assert set(rec.chunks) == {"accelerometer", "gravity", "totalacceleration", "gyroscope", "magnetometer"}
    g = rec.chunks["gyroscope"]
    np.testing.assert_array_equal(g.t_ns, T0 + DT * np.arange(5))
    # the file's column order is z,y,x: x must come from the last column
    np.testing.assert_allclose(g.xyz[:, 0], 0.001 * np.arange(5))
    np.testing.assert_allclose(g.xyz[:, 2], 0.05 + 0.001 * np.arange(5))
    np.testing.assert_allclose(rec.chunks["gravity"].xyz[0], [0.12, 9.79, 0.35])
    assert rec.backwards == 5  # one sample stepped back in each of the five files
    assert rec.uncalibrated == ()  # GyroscopeUncalibrated.csv lost to Gyroscope.csv
    assert rec.device_id == "fixture-export-phone"
    assert rec.platform == "android"


def test_export_folder_and_zip_give_the_same_samples():
    a = read_phone(FIX / "sensorlogger_export")
    b = read_phone(FIX / "sensorlogger_export.zip")
    for s in a.chunks:
        np.testing.assert_array_equal(a.chunks[s].t_ns, b.chunks[s].t_ns)
        np.testing.assert_array_equal(a.chunks[s].xyz, b.chunks[s].xyz)


def test_export_in_a_subfolder_of_the_zip_is_found(tmp_path):
    z = tmp_path / "nested.zip"
    with zipfile.ZipFile(z, "w") as zf:
        for p in (FIX / "sensorlogger_export").iterdir():
            zf.write(p, f"2023-11-14_22-13-20/{p.name}")
    assert len(read_phone(z).chunks["totalacceleration"]) == 5


def test_one_csv_of_an_export_is_refused_with_advice():
    with pytest.raises(FormatError, match="folder or .zip") as e:
        read_phone(FIX / "sensorlogger_export" / "Gyroscope.csv")
    assert e.value.line == 1


# ---------------------------------------------------------------- GetSensorData / IPIN


def test_getsensordata_times_come_from_the_header_date_and_sensor_clock():
    rec = read_phone(FIX / "getsensordata.txt")
    assert rec.kind == "getsensordata"
    acc = rec.chunks["totalacceleration"]
    # SensorTimestamp steps exactly 10 ms; aligned to AppTimestamp (median offset) it starts at 0.021 s
    np.testing.assert_array_equal(acc.t_ns, GSD_EPOCH_NS + 21_000_000 + 10_000_000 * np.arange(5))
    np.testing.assert_allclose(acc.xyz[0], [0.21312, 9.74521, 0.40112])
    assert len(rec.chunks["gyroscope"]) == 4
    np.testing.assert_allclose(rec.chunks["magnetometer"].xyz[1], [21.51, -4.0, -39.49])
    assert rec.ignored == {"PRES": 1, "WIFI": 1, "GNSS": 1}
    assert rec.device_id == "SM-G930F"
    assert rec.notes == []


def test_getsensordata_posi_lines_become_reference_points():
    refs = read_phone(FIX / "getsensordata.txt").reference_points
    assert [r.counter for r in refs] == [1, 2, 3]
    assert refs[1].t_ns == GSD_EPOCH_NS + 2_512_000_000
    assert (refs[2].lat, refs[2].lon, refs[2].floor, refs[2].building) == (40.3134789, -3.4835954, 1, 0)


def test_getsensordata_without_header_date_starts_at_epoch_zero(tmp_path):
    p = tmp_path / "log.txt"
    p.write_text(
        "ACCE;1.000;50.000;0.1;9.8;0.2;3\nACCE;1.012;50.010;0.1;9.8;0.2;3\nACCE;1.020;50.020;0.1;9.8;0.2;3\n"
    )
    rec = read_phone(p)
    np.testing.assert_array_equal(
        rec.chunks["totalacceleration"].t_ns, [1_000_000_000, 1_010_000_000, 1_020_000_000]
    )
    assert "Date of creation" in rec.notes[0]


# ---------------------------------------------------------------- Indoor Location Competition 2.0 trace

ILC_T0_MS = 1_574_659_531_598


def _ilc_trace(tmp_path, body_lines, name="5dda14a2c5b77e0006b17533.txt"):
    """A trace in the competition's layout (tab-separated, '#' header lines, Unix ms)."""
    head = [
        f"#\tstartTime:{ILC_T0_MS}",
        "#\tSiteID:5a0546857ecc773753327266\tSiteName:test\tFloorId:f\tFloorName:F1",
        "#\tBrand:OPPO\tModel:PBCM10\tAndroidName:8.1.0\tAPILevel:27\t",
    ]
    p = tmp_path / name
    p.write_text("\n".join(head + body_lines) + "\n", encoding="utf-8")
    return p


def _ilc_samples(n=50, types=("TYPE_ACCELEROMETER", "TYPE_GYROSCOPE", "TYPE_MAGNETIC_FIELD")):
    lines = [f"{ILC_T0_MS}\tTYPE_WAYPOINT\t196.41757\t117.84907"]
    for k in range(n):
        t = ILC_T0_MS + 20 * k
        for ty in types:
            vals = {"TYPE_ACCELEROMETER": (-1.7, -0.27, 9.6), "TYPE_GYROSCOPE": (0.01 * k, 0.0, 0.1)}.get(
                ty, (20.1, 16.2, -32.2)
            )
            extra = "\t0.0\t0.0\t0.0" if ty.endswith("_UNCALIBRATED") else ""
            lines.append(f"{t}\t{ty}\t{vals[0]}\t{vals[1]}\t{vals[2]}{extra}\t3")
        if k % 10 == 0:
            lines.append(f"{t}\tTYPE_WIFI\tssid\t0e:74:9c:a7:b2:e4\t-43\t5805\t{t}")
            lines.append(f"{t}\tTYPE_ROTATION_VECTOR\t-0.0085\t0.0513\t0.3625\t3")
    return lines


def test_ilc_trace_is_detected_and_read_in_unix_ms(tmp_path):
    rec = read_phone(_ilc_trace(tmp_path, _ilc_samples()))
    assert rec.kind == "ilc" and rec.platform == "android" and rec.device_id == "OPPO PBCM10"
    acc = rec.chunks["totalacceleration"]  # TYPE_ACCELEROMETER includes gravity
    np.testing.assert_array_equal(acc.t_ns, (ILC_T0_MS + 20 * np.arange(50)) * 1_000_000)
    np.testing.assert_allclose(acc.xyz[0], [-1.7, -0.27, 9.6])
    np.testing.assert_allclose(rec.chunks["gyroscope"].xyz[3], [0.03, 0.0, 0.1])
    assert len(rec.chunks["magnetometer"]) == 50 and rec.uncalibrated == ()
    assert rec.ignored == {"TYPE_WIFI": 5, "TYPE_ROTATION_VECTOR": 5}
    assert rec.notes == ["1 TYPE_WAYPOINT lines (the surveyor's positions on the floor plan, m) not used"]


def test_ilc_uncalibrated_streams_stand_in_for_missing_calibrated_ones(tmp_path):
    types = (
        "TYPE_ACCELEROMETER",
        "TYPE_GYROSCOPE_UNCALIBRATED",
        "TYPE_MAGNETIC_FIELD",
        "TYPE_MAGNETIC_FIELD_UNCALIBRATED",
    )
    rec = read_phone(_ilc_trace(tmp_path, _ilc_samples(types=types)))
    assert set(rec.chunks) == {"totalacceleration", "gyroscope", "magnetometer"}
    assert rec.uncalibrated == ("gyroscope",)  # the calibrated magnetometer is there: it is used


def test_ilc_broken_lines_follow_the_one_percent_rule(tmp_path):
    lines = _ilc_samples(n=400)
    k = next(i for i, line in enumerate(lines) if i > 100 and "\tTYPE_ACCELEROMETER\t" in line)
    lines[k] = lines[k].rsplit("\t", 3)[0]  # cut short: too few values
    rec = read_phone(_ilc_trace(tmp_path, lines))
    assert len(rec.chunks["totalacceleration"]) + len(rec.chunks["gyroscope"]) == 799
    assert any("malformed and skipped" in n for n in rec.notes)
    few = _ilc_samples(n=5)
    few[1] = few[1].replace("-1.7", "abc")  # the first accelerometer line: 1 of 5 is too many
    with pytest.raises(FormatError, match="to be a number") as e:
        read_phone(_ilc_trace(tmp_path, few))
    assert e.value.line == 3 + 2  # three header lines, then the second body line
    with pytest.raises(FormatError, match="TYPE_ACCELEROMETER, TYPE_GYROSCOPE"):
        read_phone(_ilc_trace(tmp_path, [f"{ILC_T0_MS}\tTYPE_WAYPOINT\t1.0\t2.0"]))


def test_ilc_trace_tracks_with_the_track_command(tmp_path):
    """``humantrack track`` takes the trace as it takes any phone recording."""
    from server.cli.track import main as track_main

    out = tmp_path / "track.csv"
    assert track_main(["--phone", str(_ilc_trace(tmp_path, _ilc_samples(n=300))), "-o", str(out)]) == 0
    assert out.read_text().startswith("time_ns,x,y,heading_rad,source,activity,step_length_m")


# ---------------------------------------------------------------- Oxford


def test_oxford_excerpt_gives_accelerometer_and_step_counts():
    rec = read_phone(FIX / "oxford_user1_hand_excerpt.csv")
    assert rec.kind == "oxford"
    assert list(rec.chunks) == ["totalacceleration"]
    assert rec.truth_steps == 33 and rec.app_steps == 31
    assert rec.invalid == 1  # the all-zero start-up sample
    acc = rec.chunks["totalacceleration"]
    assert len(acc) == 1999
    assert acc.t_ns[0] == 1012471532132
    assert 9.0 < np.median(np.linalg.norm(acc.xyz, axis=1)) < 10.6
    assert rec.duration_s == pytest.approx(19.96, abs=0.01)


OXFORD_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "oxford-step-counter"


@pytest.mark.skipif(not OXFORD_DIR.is_dir(), reason="../shared/data/oxford-step-counter is not here")
@pytest.mark.parametrize(
    ("place", "truth", "app"),
    [("armband", 335, 316), ("backpocket", 343, 501), ("bag", 346, 321),
     ("frontpocket", 327, 338), ("hand", 326, 311), ("neckpouch", 346, 344)],
)  # fmt: skip
def test_every_oxford_file_gives_the_step_counts_of_its_readme(place, truth, app):
    (path,) = OXFORD_DIR.glob(f"user1_{place}_*.csv")
    rec = read_phone(path)
    assert (rec.truth_steps, rec.app_steps) == (truth, app)
    assert 190 < rec.duration_s < 210


# ---------------------------------------------------------------- errors in users' files


def _err(tmp_path: Path, name: str, text: str | bytes, reader=read_phone) -> FormatError:
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(FormatError) as e:
        reader(p)
    assert str(e.value).startswith(f"{p}:")
    return e.value


def _good_msg(i: int) -> str:
    r = {"name": "gyroscope", "time": T0 + i, "values": {"x": 0.1, "y": 0.2, "z": 0.3}}
    return json.dumps({"messageId": i, "sessionId": "s", "deviceId": "d", "payload": [r]})


def test_error_message_names_path_line_expectation_and_finding(tmp_path):
    e = _err(tmp_path, "rec.jsonl", f'{_good_msg(0)}\n\n{_good_msg(1)}\n{{"messageId": 2, "payload": [\n')
    assert e.line == 4
    assert str(e) == f"{tmp_path / 'rec.jsonl'}:4: {e.message}"
    assert "expected a Sensor Logger push message" in e.message and "invalid JSON" in e.message


@pytest.mark.parametrize(
    ("bad", "found"),
    [
        ('{"messageId": 3, "sessionId": "s", "deviceId": "d"}', "payload"),
        ('{"messageId": 3, "payload": [{"name": "gyroscope", "time": 5}]}', "values"),
        (
            '{"messageId": 3, "payload": [{"name": "gyroscope", "time": "soon", "values": {"x": 1, "y": 2, "z": 3}}]}',
            "'soon'",
        ),
        (
            '{"messageId": 3, "payload": [{"name": "gyroscope", "time": 7, "values": {"x": "a", "y": 2, "z": 3}}]}',
            "'a'",
        ),
        ("[1, 2, 3]", "[1, 2, 3]"),
    ],
)
def test_malformed_jsonl_message_is_reported_at_its_line(tmp_path, bad, found):
    e = _err(tmp_path, "rec.jsonl", f"{_good_msg(0)}\n{_good_msg(1)}\n{bad}\n{_good_msg(4)}\n")
    assert e.line == 3
    assert found in e.message


def test_malformed_export_csv_is_reported_at_its_line(tmp_path):
    d = tmp_path / "export"
    shutil.copytree(FIX / "sensorlogger_export", d)
    lines = (d / "Gravity.csv").read_text().splitlines()
    lines[3] = lines[3].replace("9.79", "9,79x")
    (d / "Gravity.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError) as e:
        read_phone(d)
    assert e.value.path == str(d / "Gravity.csv") and e.value.line == 4
    assert "'79x'" in e.value.message


def test_export_csv_without_xyz_header_is_refused(tmp_path):
    d = tmp_path / "export"
    d.mkdir()
    (d / "Accelerometer.csv").write_text("time,seconds_elapsed,a,b,c\n1,0,1,2,3\n")
    with pytest.raises(FormatError, match="time, x, y, z") as e:
        read_phone(d)
    assert e.value.line == 1


def test_folder_without_export_files_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(FormatError, match="Accelerometer.csv"):
        read_phone(tmp_path)


def test_malformed_getsensordata_lines_are_reported_at_their_line(tmp_path):
    head = "% Date of creation: Mon Sep 05 16:50:35 GMT+02:00 2016\nACCE;0.1;5.0;0.1;9.8;0.2;3\n"
    e = _err(tmp_path, "a.txt", head + "GYRO;0.2;5.1;0.1;oops;0.2;3\n")
    assert (e.line, "'oops'" in e.message) == (3, True)
    e = _err(tmp_path, "b.txt", head + "MAGN;0.2;5.1;0.1\n")
    assert e.line == 3 and "MAGN;AppTimestamp" in e.message
    e = _err(tmp_path, "c.txt", head + "this is not a logfile line\n")
    assert e.line == 3 and "'%' comment" in e.message


def test_a_few_broken_getsensordata_lines_in_a_long_recording_are_skipped_with_a_note(tmp_path):
    """A recording of 300 gyroscope lines with one cut short and one line without a code (an app
    killed mid-write): read without them, and the note names the first; the rest is all there."""
    lines = ["% Date of creation: Mon Sep 05 16:50:35 GMT+02:00 2016"]
    for k in range(300):
        t = 0.01 * k
        lines.append(f"ACCE;{t:.3f};{5 + t:.3f};0.1;9.8;0.2;3")
        lines.append(f"GYRO;{t + 0.005:.3f};{5.005 + t:.3f};0.01;0.02;0.03;3")
    lines[102] = "GYRO;0.505;5.505;0.0"  # cut short: line 103
    lines.insert(300, "0.2;9.8;0.1;3")  # a line's tail without its code: line 301
    p = tmp_path / "long.txt"
    p.write_text("\n".join(lines) + "\n")
    rec = read_phone(p)
    assert len(rec.chunks["gyroscope"].t_ns) == 299 and len(rec.chunks["totalacceleration"].t_ns) == 300
    assert any("1 of 300 GYRO lines malformed and skipped, the first at line 103" in n for n in rec.notes)
    assert any(
        "1 of 601 lines without a code malformed and skipped, the first at line 301" in n for n in rec.notes
    )
    # A share of broken lines above 1 % is not a few: the file is refused at the first, as before.
    for k in range(1, 100, 20):
        lines[2 * k + 2] = "GYRO;x"  # lines 5, 45, 85, 125, 165
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError) as e:
        read_phone(p)
    assert e.value.line == 5 and "GYRO;AppTimestamp" in e.value.message


def test_malformed_oxford_line_is_reported_at_its_line(tmp_path):
    good = "1000000,0.1,9.8,0.3,0,0,0\n2000000,0.1,9.8,0.3,0,0,0\n"
    e = _err(tmp_path, "ox.csv", good + "3000000,0.1,9.8\n")
    assert e.line == 3 and "truth_steps" in e.message
    e = _err(tmp_path, "ox2.csv", good + "3000000,0.1,nine,0.3,0,0,0\n")
    assert e.line == 3 and "'nine'" in e.message


def test_unknown_or_missing_phone_file_is_refused(tmp_path):
    e = _err(tmp_path, "x.bin", b"\x89PNG\r\n\x1a\n\x00\x00binary")
    assert e.line == 1 and "expected a phone recording" in e.message
    e = _err(tmp_path, "empty.jsonl", "\n\n")
    assert "empty file" in e.message
    with pytest.raises(FormatError, match="no such file"):
        read_phone(tmp_path / "nope.jsonl")


def test_malformed_uwb_files_are_reported_at_their_line(tmp_path):
    e = _err(tmp_path, "u.csv", "time,who,where\n1,2,3\n", read_uwb)
    assert e.line == 1 and "time_ns,tag,anchor,range_m" in e.message
    e = _err(tmp_path, "u2.csv", "time_ns,tag,x,y\n1,A,1.0,2.0\n2,A,1.0\n", read_uwb)
    assert e.line == 3
    e = _err(tmp_path, "u3.csv", "time_ns,tag,anchor,range_m\n1,A,A1,3.2\n2,A,A1,far\n", read_uwb)
    assert e.line == 3 and "'far'" in e.message


def test_malformed_site_is_reported_with_its_line(tmp_path):
    e = _err(tmp_path, "s.json", '{\n  "anchors": [\n    {"id": "A1", "x": 0, "y": 0},\n  ]\n}\n', read_site)
    assert e.line == 4 and "expected a site as JSON" in e.message
    text = '{\n  "anchors": [\n    {"id": "A1", "x": 0, "y": 0},\n    {"id": "A2", "y": 3}\n  ]\n}\n'
    e = _err(tmp_path, "s2.json", text, read_site)
    assert e.line == 4 and "site.anchors[1]" in e.message
    e = _err(tmp_path, "s3.json", '{"racks": []}', read_site)
    assert "site.anchors" in e.message


def test_malformed_anchor_ranges_are_reported_at_their_line(tmp_path):
    e = _err(tmp_path, "r.csv", "a,b,range_m\nA1,A2,20.0\nA1,A2\n", read_anchor_ranges)
    assert e.line == 3
    e = _err(tmp_path, "r2.csv", "A1,A2,20.0\nA1,A3,about 23\n", read_anchor_ranges)
    assert e.line == 2 and "'about 23'" in e.message


# ---------------------------------------------------------------- round trips


def _walk_chunks(seed: int = 7, seconds: float = 3.0) -> dict[str, ImuChunk]:
    rng = np.random.default_rng(seed)
    out = {}
    for k, (name, rate) in enumerate(
        (("totalacceleration", 80.0), ("gyroscope", 80.0), ("magnetometer", 50.0))
    ):
        n = int(seconds * rate)
        t = T0 + k * 1_000_003 + np.cumsum(rng.integers(int(0.9e9 / rate), int(1.1e9 / rate), n))
        out[name] = ImuChunk(name, t, rng.normal(0.0, 3.0, (n, 3)))
    return out


def test_phone_jsonl_round_trip_is_exact(tmp_path):
    chunks = _walk_chunks()
    p = tmp_path / "rec.jsonl"
    n = write_phone_jsonl(p, chunks, "phone-7", "session-7")
    rec = read_phone(p)
    assert rec.kind == "sensorlogger-jsonl" and (rec.device_id, rec.session_id) == ("phone-7", "session-7")
    assert (rec.duplicates, rec.backwards) == (0, 0)
    for s, c in chunks.items():
        np.testing.assert_array_equal(rec.chunks[s].t_ns, c.t_ns)
        np.testing.assert_array_equal(rec.chunks[s].xyz, c.xyz)
    msgs = list(rec.messages)
    assert len(msgs) == n and [m["messageId"] for m in msgs] == list(range(n))
    # one message per 0.25 s of data, readings in time order
    assert n == pytest.approx(3.0 / 0.25, abs=2)
    for m in msgs:
        times = [r["time"] for r in m["payload"]]
        assert times == sorted(times) and times[-1] - times[0] < 250_000_000


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    batch_s=st.floats(0.01, 2.0),
    sizes=st.lists(st.integers(0, 60), min_size=1, max_size=5),
)
def test_any_samples_survive_the_jsonl_round_trip(tmp_path_factory, seed, batch_s, sizes):
    rng = np.random.default_rng(seed)
    chunks = {}
    for name, n in zip(
        ("totalacceleration", "gyroscope", "magnetometer", "gravity", "accelerometer"), sizes, strict=False
    ):
        t = T0 + np.cumsum(rng.integers(1, 40_000_000, n))
        chunks[name] = ImuChunk(name, t, rng.normal(0, 50, (n, 3)))
    p = tmp_path_factory.mktemp("rt") / "r.jsonl"
    n_msgs = write_phone_jsonl(p, chunks, "d", "s", batch_s)
    if not any(sizes):
        assert n_msgs == 0
        return
    rec = read_phone(p)
    for name, c in chunks.items():
        if len(c):
            np.testing.assert_array_equal(rec.chunks[name].t_ns, c.t_ns)
            np.testing.assert_array_equal(rec.chunks[name].xyz, c.xyz)
    assert sum(len(m["payload"]) for m in rec.messages) == sum(sizes)


def test_push_messages_in_memory_equal_the_written_file(tmp_path):
    chunks = _walk_chunks(seed=3)
    p = tmp_path / "rec.jsonl"
    write_phone_jsonl(p, chunks, "d", "s", batch_s=0.5)
    assert [json.loads(s) for s in p.read_text().splitlines()] == list(push_messages(chunks, "d", "s", 0.5))


def test_uwb_fixes_round_trip(tmp_path):
    fixes = {
        "tagA": UwbFixes(T0 + np.arange(4) * 100_000_000, [1.0, 1.1, 1.25, 1.3], [2.0, 2.5, 2.75, 3.0],
                         [1.0, np.nan, 1.1, 1.0], [90, 80, np.nan, 70]),
        "tagB": UwbFixes(T0 + 50_000_000 + np.arange(2) * 100_000_000, [9.0, 9.1], [-3.0, -3.1]),
    }  # fmt: skip
    p = tmp_path / "fixes.csv"
    assert write_uwb_fixes_csv(p, fixes) == 6
    got = read_uwb(p)
    assert got.kind == "fixes" and got.tags == ["tagA", "tagB"]
    for tag, fx in fixes.items():
        for f in ("t_ns", "x", "y", "z", "quality"):
            np.testing.assert_array_equal(getattr(got.fixes[tag], f), getattr(fx, f))
    # rows are merged in time order across tags
    times = [int(s.split(",")[0]) for s in p.read_text().splitlines()[1:]]
    assert times == sorted(times)


def test_uwb_fixes_fixture_with_optional_columns_empty():
    u = read_uwb(FIX / "uwb_fixes.csv")
    a = u.fixes["tagA"]
    np.testing.assert_array_equal(a.t_ns, [T0 + 100_000_000, T0 + 150_000_000, T0 + 200_000_000])
    np.testing.assert_array_equal(a.x, [1.25, 1.3, 1.36])
    assert np.isnan(a.z[1]) and np.isnan(a.quality[1]) and a.quality[2] == 90
    assert np.isnan(u.fixes["tagB"].z[0])


def test_uwb_ranges_round_trip(tmp_path):
    ranges = {
        "t1": UwbRanges(T0 + np.array([0, 0, 100, 100]), ("A1", "A2", "A1", "A3"), [3.0, 18.5, 3.1, 20.25])
    }
    p = tmp_path / "ranges.csv"
    write_uwb_ranges_csv(p, ranges)
    got = read_uwb(p)
    assert got.kind == "ranges" and not got.fixes
    np.testing.assert_array_equal(got.ranges["t1"].t_ns, ranges["t1"].t_ns)
    assert got.ranges["t1"].anchor == ranges["t1"].anchor
    np.testing.assert_array_equal(got.ranges["t1"].range_m, ranges["t1"].range_m)
    assert read_uwb(FIX / "uwb_ranges.csv").ranges["tagA"].anchor[:4] == ("A1", "A2", "A3", "A4")


def test_site_round_trip(tmp_path):
    site = Site(
        anchors=(Anchor("A1", 0.0, 0.0, 2.5), Anchor("A2", 30.0, 0.0, 2.4), Anchor("A3", 30.0, 15.0)),
        racks=(Rack(5.0, 3.0, 25.0, 4.0, 3.0),),
        zones=({"name": "dock", "polygon": [[0, 0], [1, 0], [1, 1]]},),
        tag_height_m=1.1,
        floorplan={"image": "plan.png", "origin": [0, 0], "metres_per_pixel": 0.05},
        name="round trip",
    )
    p = tmp_path / "site.json"
    write_site(p, site)
    assert read_site(p) == site
    assert read_site(FIX / "site.json").anchor("A4").z == 0.0


def test_anchor_ranges_round_trip_with_and_without_header(tmp_path):
    rows = [("A1", "A2", 20.01), ("A1", "A2", 19.98), ("A2", "A3", 12.5)]
    p = tmp_path / "r.csv"
    assert write_anchor_ranges_csv(p, rows) == 3
    assert read_anchor_ranges(p) == rows
    p.write_text("A1,A2,20.01\nA1,A2,19.98\nA2,A3,12.5\n")
    assert read_anchor_ranges(p) == rows
    assert len(read_anchor_ranges(FIX / "anchor_ranges.csv")) == 6


def test_track_csv_round_trip_and_exact_header(tmp_path):
    poses = [
        Pose(T0, 1.5, 2.25, 0.125, "fused", "motion", 0.71),
        Pose(T0, 1.5, 2.5, -3.0, "pdr", "motion", 0.71),
        Pose(T0 + 50, 1.25, 2.0, float("nan"), "uwb", "unknown"),
    ]
    buf = io.StringIO()
    assert write_track_csv(buf, poses) == 3
    lines = buf.getvalue().splitlines()
    assert lines[0] == "time_ns,x,y,heading_rad,source,activity,step_length_m"
    assert lines[1] == f"{T0},1.5,2.25,0.125,fused,motion,0.71"
    assert lines[3] == f"{T0 + 50},1.25,2.0,,uwb,unknown,"
    p = tmp_path / "track.csv"
    write_track_csv(p, poses)
    got = read_track(p)
    for a, b in zip(got, poses, strict=True):
        assert (a.t_ns, a.x, a.y, a.source, a.activity) == (b.t_ns, b.x, b.y, b.source, b.activity)
        np.testing.assert_equal([a.heading, a.step_length], [b.heading, b.step_length])


def test_events_csv_round_trip(tmp_path):
    events = [
        TrackerEvent(T0, "activity", "motion"),
        TrackerEvent(T0 + 1, "step", 0.6843),
        TrackerEvent(T0 + 2, "reinit", "uwb rejected, 12 fixes"),
        TrackerEvent(T0 + 3, "magcal", "stable"),
    ]
    p = tmp_path / "events.csv"
    assert write_events_csv(p, events) == 4
    assert p.read_text().splitlines()[0] == "time_ns,event,value"
    got = read_events(p)
    assert [(e.t_ns, e.event, e.value) for e in got] == [(e.t_ns, e.event, e.value) for e in events]


# ---------------------------------------------------------------- iOS without "Standardise Units & Frames"


def _android_still(seed: int = 1) -> dict[str, ImuChunk]:
    """Phone upright on a belt (y up), Android convention: total and gravity point +y."""
    rng = np.random.default_rng(seed)
    n = 400
    t = T0 + np.arange(n) * DT
    grav = np.tile([0.3, 9.7, 1.2], (n, 1))
    lin = rng.normal(0.0, 0.4, (n, 3))
    return {
        "totalacceleration": ImuChunk("totalacceleration", t, grav + lin),
        "accelerometer": ImuChunk("accelerometer", t, lin),
        "gravity": ImuChunk("gravity", t, grav),
        "gyroscope": ImuChunk("gyroscope", t, rng.normal(0.0, 0.01, (n, 3))),
    }


def test_android_data_is_not_taken_for_ios():
    check = detect_ios_unstandardised(_android_still())
    assert not check and not check.in_g and not check.opposed
    chunks = _android_still()
    assert standardise(chunks)["totalacceleration"] is chunks["totalacceleration"]


def test_ios_raw_acceleration_in_g_and_negated_is_detected_and_standardised():
    android = _android_still()
    ios = {k: ImuChunk(k, c.t_ns, -c.xyz) for k, c in android.items() if k in ("accelerometer", "gravity")}
    ios["totalacceleration"] = ImuChunk("totalacceleration", android["totalacceleration"].t_ns,
                                        -android["totalacceleration"].xyz / STANDARD_GRAVITY)  # fmt: skip
    ios["gyroscope"] = android["gyroscope"]
    check = detect_ios_unstandardised(ios)
    assert check and check.in_g and "totalacceleration magnitude 1.0" in check.reason
    fixed = standardise(ios, check)
    for k in android:
        np.testing.assert_allclose(fixed[k].xyz, android[k].xyz, atol=1e-12)


def test_gravity_against_total_acceleration_is_detected_and_gravity_flipped():
    android = _android_still()
    bad = dict(android)
    bad["gravity"] = ImuChunk("gravity", android["gravity"].t_ns, -android["gravity"].xyz)
    bad["accelerometer"] = ImuChunk(
        "accelerometer", android["accelerometer"].t_ns, -android["accelerometer"].xyz
    )
    check = detect_ios_unstandardised(bad)
    assert check and check.opposed and not check.in_g
    fixed = standardise(bad)
    for k in android:
        np.testing.assert_allclose(fixed[k].xyz, android[k].xyz)


def test_push_jsonl_with_nan_literals_is_read_as_json_reads_it(tmp_path):
    # orjson refuses NaN literals, which Python's json writes; the reader falls back to json there.
    rows = [
        {"name": "gyroscope", "time": 1_700_000_000_000_000_000 + i, "values": {"x": 0.1, "y": 0.2, "z": 0.3}}
        for i in range(3)
    ]
    line = json.dumps({"messageId": 1, "sessionId": "s", "deviceId": "d", "payload": rows})
    line = line.replace("0.2", "NaN", 1)
    p = tmp_path / "phone.jsonl"
    p.write_text(line + "\n", encoding="utf-8")
    rec = read_phone(p)
    xyz = rec.chunks["gyroscope"].xyz
    assert len(xyz) == 3 and np.isnan(xyz[0, 1]) and xyz[1, 1] == 0.2

"""tracker.formats.sensorlogger_push: Sensor Logger's HTTP Push body into numpy columns."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.errors import BadInput
from server.parse import SensorLoggerMessage, validate
from tracker.formats.sensorlogger_push import (
    FRAME_ANDROID,
    FRAME_IOS_SIGN,
    FRAME_IOS_UNITS,
    STANDARD_GRAVITY,
    PushError,
    detect_frame,
    example_body,
    parse_push,
    parse_push_object,
    to_android,
)

NOW = 1_700_000_000_000_000_000
DAY = 86_400 * 10**9


def _reading(name: str, t: int, x: float = 0.1, y: float = 0.2, z: float = 9.8) -> dict:
    return {"name": name, "time": t, "values": {"x": x, "y": y, "z": z}}


def _body(payload: list, **kw) -> dict:
    return {"messageId": 3, "sessionId": "s1", "deviceId": "d1", "payload": payload} | kw


def _both(obj: dict, now: int | None = NOW):
    """Parse through the typed fast path (bytes) and the slow path (decoded object); both must agree."""
    fast = parse_push(json.dumps(obj).encode(), now, DAY)
    slow = parse_push_object(obj, now, DAY)
    assert list(fast.sensors) == list(slow.sensors)  # in SENSORS' order on both
    for s in fast.sensors:
        assert fast.sensors[s][0].tolist() == slow.sensors[s][0].tolist()
        assert fast.sensors[s][1].tolist() == slow.sensors[s][1].tolist()
    assert (fast.dropped, fast.ignored, fast.uncalibrated) == (slow.dropped, slow.ignored, slow.uncalibrated)
    return fast


def test_a_message_becomes_one_time_and_xyz_array_per_sensor_bit_for_bit():
    payload = [_reading("gyroscope", NOW + k, 0.1 * k, -0.2, 1e-3) for k in range(4)]
    payload += [_reading("totalacceleration", NOW + k, 0.5, 0.25, 9.75 + k) for k in range(3)]
    m = _both(_body(payload))
    assert (m.message_id, m.session_id, m.device_id, m.test) == (3, "s1", "d1", False)
    t, xyz = m.sensors["gyroscope"]
    assert t.dtype == np.int64 and t.tolist() == [NOW, NOW + 1, NOW + 2, NOW + 3]
    assert xyz.dtype == np.float64 and xyz.tolist() == [[0.1 * k, -0.2, 1e-3] for k in range(4)]
    assert m.sensors["totalacceleration"][1][:, 2].tolist() == [9.75, 10.75, 11.75]
    assert m.n_samples == 7 and m.dropped == 0 and m.ignored == {}


def test_interleaved_sensors_are_grouped_in_message_order():
    payload = [_reading("gyroscope" if k % 2 else "magnetometer", NOW + k, x=k) for k in range(6)]
    m = _both(_body(payload))
    assert m.sensors["gyroscope"][1][:, 0].tolist() == [1, 3, 5]
    assert m.sensors["magnetometer"][0].tolist() == [NOW, NOW + 2, NOW + 4]
    # a stream back after another's run, whose readings add up to the first run's length
    names = ["gyroscope", "totalacceleration", "totalacceleration", "gyroscope", "magnetometer"]
    m = _both(_body([_reading(nm, NOW + k, x=k) for k, nm in enumerate(names)]))
    assert m.sensors["gyroscope"][1][:, 0].tolist() == [0, 3]
    assert m.sensors["totalacceleration"][1][:, 0].tolist() == [1, 2]


def test_other_sensors_are_ignored_and_counted_by_name_and_names_are_case_blind():
    payload = [_reading("Gyroscope", NOW), {"name": "location", "time": NOW, "values": {"latitude": 1.0}}]
    payload += [{"name": "battery", "time": NOW, "values": {"batteryLevel": 0.5, "lowPowerMode": False}}] * 2
    m = _both(_body(payload))
    assert m.ignored == {"location": 1, "battery": 2} and m.n_ignored == 3
    assert list(m.sensors) == ["gyroscope"]


def test_calibrated_stream_is_preferred_and_uncalibrated_used_when_alone():
    payload = [_reading("gyroscopeuncalibrated", NOW, x=1.0), _reading("gyroscope", NOW, x=2.0)]
    payload += [_reading("magnetometeruncalibrated", NOW, x=3.0)]
    m = _both(_body(payload))
    assert m.sensors["gyroscope"][1][0, 0] == 2.0 and m.sensors["magnetometer"][1][0, 0] == 3.0
    assert m.uncalibrated == ("magnetometer",)


def test_android_uncalibrated_accelerometer_is_total_acceleration_with_gravity():
    m = _both(_body([_reading("accelerometerUncalibrated", NOW, 0.0, 0.0, 9.81)]))
    assert list(m.sensors) == ["totalacceleration"] and m.uncalibrated == ("totalacceleration",)
    assert detect_frame(m.sensors) == FRAME_ANDROID
    assert to_android(m.sensors, FRAME_ANDROID)["totalacceleration"][1].tolist() == [[0.0, 0.0, 9.81]]


def test_non_finite_and_non_numeric_values_are_dropped_and_counted():
    payload = [_reading("gyroscope", NOW + k) for k in range(6)]
    payload[0]["values"]["x"] = None
    payload[1]["values"]["y"] = "abc"
    payload[2]["values"]["z"] = True
    del payload[3]["values"]["x"]
    payload[4]["values"]["x"] = 10**400  # beyond float range
    m = _both(_body(payload))
    assert m.dropped == 5 and m.sensors["gyroscope"][0].tolist() == [NOW + 5]
    nan_body = json.dumps(_body([_reading("gyroscope", NOW, x=math.nan), _reading("gyroscope", NOW + 1)]))
    assert "NaN" in nan_body  # Python's json writes the literal; the typed decoder refuses it
    m2 = parse_push(nan_body.encode(), NOW, DAY)
    assert m2.dropped == 1 and m2.sensors["gyroscope"][0].tolist() == [NOW + 1]


def test_numeric_strings_and_integral_floats_are_times_as_before():
    m = _both(_body([_reading("gyroscope", NOW), dict(_reading("gyroscope", 0), time=f" {NOW + 5} ")]))
    assert m.sensors["gyroscope"][0].tolist() == [NOW, NOW + 5]
    assert _both(_body([_reading("gyroscope", 5)], messageId=7.0), now=None).message_id == 7


def test_test_push_is_recognised_whatever_else_it_holds():
    assert parse_push(b'{"payload": [{"name": "test"}]}').test
    m = parse_push(json.dumps(_body([{"name": "test", "time": 1, "values": {}}])).encode())
    assert m.test and m.session_id == "s1" and m.n_samples == 0


def test_a_reading_a_day_from_the_server_clock_is_refused_naming_it():
    payload = [_reading("gyroscope", NOW + k) for k in range(5)]
    payload[4]["time"] += 2 * DAY
    with pytest.raises(PushError) as e:
        parse_push(json.dumps(_body(payload)).encode(), NOW, DAY)
    assert e.value.kind == "time" and e.value.field == "payload[4].time"
    assert str(e.value) == (
        f"payload[4].time: timestamp {NOW + 4 + 2 * DAY} ns is more than 24 h from the server clock; "
        "check the clock of the device (times are epoch nanoseconds). An older recording can be "
        "sent with its times shifted to now (`humantrack replay FILE --time now`) or stored with "
        "its own times (`humantrack import FILE --db PATH`)"
    )
    assert parse_push(json.dumps(_body(payload)).encode()).n_samples == 5  # no clock: a file


def test_time_going_backwards_within_a_sensor_is_refused_at_the_first_offender():
    payload = [_reading("gyroscope", NOW + 10 * k) for k in range(4)] + [_reading("magnetometer", NOW)]
    payload[2]["time"] = NOW + 5
    payload.append(_reading("magnetometer", NOW - 1))
    for parse in (
        lambda o: parse_push(json.dumps(o).encode(), NOW, DAY),
        lambda o: parse_push_object(o, NOW, DAY),
    ):
        with pytest.raises(PushError) as e:
            parse(_body(payload))
        assert str(e.value) == "payload[2].time: gyroscope time goes backwards within the message"


def test_earlier_time_of_another_sensor_is_not_backwards():
    payload = [
        _reading("gyroscope", NOW + 100),
        _reading("magnetometer", NOW),
        _reading("gyroscope", NOW + 200),
    ]
    assert _both(_body(payload)).n_samples == 3


def test_malformed_json_is_a_json_error():
    with pytest.raises(PushError) as e:
        parse_push(b'{"messageId": 1, "payload": [')
    assert e.value.kind == "json" and str(e.value).startswith("malformed JSON body: ")


BAD_BODIES = [
    [],
    "text",
    {},
    _body([], messageId="seven"),
    _body([], messageId=1.5),
    _body([], messageId=math.inf),
    _body([], messageId=1e30),
    _body([], messageId=-1),
    _body([], messageId=2**63),
    _body([], messageId=None),
    _body([], sessionId=3),
    _body([], sessionId=""),
    _body([], deviceId="x" * 201),
    {"messageId": 1, "sessionId": "s"},
    _body({}),
    _body([3]),
    _body([{}]),
    _body([{"name": 1, "time": 1}]),
    _body([{"name": "gyroscope"}]),
    _body([{"name": "gyroscope", "time": "1e3"}]),
    _body([{"name": "gyroscope", "time": 1, "values": [1, 2, 3]}]),
    _body([_reading("gyroscope", 1), {"name": "gyroscope", "time": 2, "values": None}]),
]


@pytest.mark.parametrize("obj", BAD_BODIES, ids=range(len(BAD_BODIES)))
def test_structure_errors_have_the_pydantic_models_wording_and_field(obj):
    with pytest.raises(BadInput) as ref:
        validate(SensorLoggerMessage, obj)
    with pytest.raises(PushError) as e:
        parse_push(json.dumps(obj).encode())
    assert e.value.kind == "structure"
    assert (str(e.value), e.value.field) == (ref.value.detail, ref.value.field)


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=8,
)
_name = st.sampled_from(["gyroscope", "accelerometer", "gravity", "location", "test", "Magnetometer"])
_time = st.one_of(
    st.integers(-5, 2**64), st.just(NOW), st.floats(), st.text("0123456789 .", max_size=4), _json
)
_reading_st = st.fixed_dictionaries(
    {},
    optional={
        "name": st.one_of(_name, _json),
        "time": _time,
        "values": st.one_of(
            st.fixed_dictionaries({}, optional={c: st.one_of(st.floats(), _json) for c in "xyz"}), _json
        ),
    },
)
_message_st = st.fixed_dictionaries(
    {},
    optional={
        "messageId": st.one_of(st.integers(-2, 2**64), _json),
        "sessionId": st.one_of(st.text(max_size=3), _json),
        "deviceId": st.one_of(st.just("d"), _json),
        "payload": st.one_of(st.lists(_reading_st, max_size=4), _json),
    },
)


@given(obj=_message_st)
@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck), database=None)
def test_any_message_shape_gives_the_models_first_error_or_the_same_columns_on_both_paths(obj):
    body = json.dumps(obj).encode()
    try:
        fast = parse_push(body, NOW, DAY)
    except PushError as e:
        with pytest.raises(PushError) as slow_e:
            parse_push_object(obj, NOW, DAY)
        assert (str(slow_e.value), slow_e.value.kind) == (str(e), e.kind)
        if e.kind == "structure" and not fast_is_test(obj):
            with pytest.raises(BadInput) as ref:
                validate(SensorLoggerMessage, obj)
            assert str(e) == ref.value.detail
        return
    slow = parse_push_object(obj, NOW, DAY)
    assert fast.test == slow.test and fast.sensors.keys() == slow.sensors.keys()
    for s in fast.sensors:
        np.testing.assert_array_equal(fast.sensors[s][0], slow.sensors[s][0])
        np.testing.assert_array_equal(fast.sensors[s][1], slow.sensors[s][1])
    assert (fast.dropped, fast.ignored) == (slow.dropped, slow.ignored)


def fast_is_test(obj) -> bool:
    p = obj.get("payload") if isinstance(obj, dict) else None
    return isinstance(p, list) and bool(p) and isinstance(p[0], dict) and p[0].get("name") == "test"


@given(body=st.binary(max_size=300) | _message_st.map(lambda o: json.dumps(o).encode()[:-1]))
@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck), database=None)
def test_any_byte_string_parses_or_raises_push_error_and_nothing_else(body):
    try:
        parse_push(body, NOW, DAY)
    except PushError as e:
        assert e.kind in ("json", "structure", "time") and str(e)


# ----------------------------------------------------------------------------- frames


def _sensors(**streams) -> dict:
    return {
        s: (np.arange(len(v), dtype=np.int64), np.asarray(v, dtype=np.float64)) for s, v in streams.items()
    }


def test_ios_unstandardised_uncalibrated_in_g_is_negated_and_scaled_the_rest_only_negated():
    # iOS, "Standardise Units & Frames" off, phone face up: uncalibrated accelerometer in g, negated;
    # gravity and accelerometer in m/s², negated (Sensor Logger UNITS.md, CROSSPLATFORM.md).
    m = _both(
        _body(
            [_reading("accelerometeruncalibrated", NOW + k, 0.01, 0.0, -1.0) for k in range(3)]
            + [_reading("gravity", NOW + k, 0.0, 0.0, -STANDARD_GRAVITY) for k in range(3)]
            + [_reading("accelerometer", NOW + k, 0.2, 0.0, 0.0) for k in range(3)]
        )
    )
    frame = detect_frame(m.sensors)
    assert frame == FRAME_IOS_UNITS
    out = to_android(m.sensors, frame)
    np.testing.assert_allclose(
        out["totalacceleration"][1], [[-0.01 * STANDARD_GRAVITY, 0, STANDARD_GRAVITY]] * 3
    )
    np.testing.assert_allclose(out["gravity"][1], [[0, 0, STANDARD_GRAVITY]] * 3)
    np.testing.assert_allclose(out["accelerometer"][1], [[-0.2, 0, 0]] * 3)


def test_android_and_ios_standardised_data_are_left_alone():
    s = _sensors(
        totalacceleration=[[0, 0, 9.8]] * 3, gravity=[[0, 0, 9.81]] * 3, accelerometer=[[0.1, 0, 0]] * 3
    )
    assert detect_frame(s) == FRAME_ANDROID
    out = to_android(s, FRAME_ANDROID)
    assert all(out[k] is s[k] for k in s)


def test_gravity_opposing_total_acceleration_flips_gravity_and_accelerometer():
    s = _sensors(
        totalacceleration=[[0, 0, 9.8]] * 3, gravity=[[0, 0, -9.81]] * 3, accelerometer=[[0.1, 0, 0]] * 3
    )
    assert detect_frame(s) == FRAME_IOS_SIGN
    out = to_android(s, FRAME_IOS_SIGN)
    assert out["gravity"][1][0].tolist() == [0, 0, 9.81] and out["accelerometer"][1][0, 0] == -0.1
    assert out["totalacceleration"] is s["totalacceleration"]


def test_a_message_without_gravity_evidence_says_nothing_about_its_frame():
    assert detect_frame(_sensors(gyroscope=[[0, 0, 1]] * 3)) is None
    assert detect_frame(_sensors(gravity=[[0, 0, -9.81]] * 3, accelerometer=[[0.1, 0, 0]] * 3)) is None


def test_gravity_in_g_alone_marks_ios_unstandardised_and_is_scaled():
    s = _sensors(gravity=[[0, 0, -1.0]] * 3, accelerometer=[[0.1, 0, 0]] * 3)
    assert detect_frame(s) == FRAME_IOS_UNITS
    out = to_android(s, FRAME_IOS_UNITS)
    assert out["gravity"][1][0, 2] == STANDARD_GRAVITY and out["accelerometer"][1][0, 0] == -0.1


def test_example_body_is_a_valid_sixty_reading_message():
    m = parse_push(example_body(60), NOW, DAY)
    assert m.n_samples == 60 and set(m.sensors) == {"totalacceleration", "gyroscope", "magnetometer"}


_run_name = st.sampled_from(
    [
        "gyroscope",
        "totalacceleration",
        "accelerometeruncalibrated",
        "Gyroscope",
        "location",
        "battery",
        "gravity",
    ]
)
_value = st.one_of(st.floats(-50, 50), st.none(), st.just("x"))


@st.composite
def _runs_message(draw):
    """Well-formed messages in runs of one name (as Sensor Logger sends them), with the cases the
    columnar fast path must hand over to the general one: a name in two runs, one stream under two
    names, a missing or null value, a time going back inside a run or at a run's start, a reading a
    day off the server clock (of a known sensor or of an ignored one)."""
    payload = []
    for name in draw(st.lists(_run_name, min_size=1, max_size=4)):
        t = NOW + draw(st.integers(-(10**9), 10**9))
        for _ in range(draw(st.integers(1, 5))):
            t += draw(st.sampled_from([12_500_000] * 6 + [0, -1, 3 * DAY]))
            values = {
                c: draw(_value) if draw(st.integers(0, 9)) == 0 else draw(st.floats(-50, 50)) for c in "xyz"
            }
            if draw(st.integers(0, 19)) == 0:
                values.pop("y")
            payload.append({"name": name, "time": t, "values": values})
    return _body(payload)


@given(obj=_runs_message())
@settings(max_examples=400, deadline=None, suppress_health_check=list(HealthCheck), database=None)
def test_messages_in_runs_give_the_general_paths_columns_or_its_first_error(obj):
    try:
        parse_push(json.dumps(obj).encode(), NOW, DAY)
    except PushError as e:
        with pytest.raises(PushError) as slow_e:
            parse_push_object(obj, NOW, DAY)
        assert (str(slow_e.value), slow_e.value.kind, slow_e.value.field) == (str(e), e.kind, e.field)
        return
    _both(obj)

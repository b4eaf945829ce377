"""The runtime tells each tracker the UWB master's clock minus the phone's."""

from __future__ import annotations

from types import SimpleNamespace

from server.config import Settings
from server.runtime import ClockOffset, Runtime, run_commands
from server.runtime.scheduler import _Person
from tracker.person import PersonTracker


def test_clock_command_sets_the_trackers_offset():
    trackers = {"p": PersonTracker()}
    run_commands(trackers, lambda _: PersonTracker(), [("p", "clock", 73e6)])
    assert trackers["p"].clock_offset_ns == 73e6


def _sent_offsets(master_ahead_ns: int) -> list[tuple[str, float]]:
    phone, master = ClockOffset(50), ClockOffset(50)
    # Phone stamps t, the server receives 20 ms later; the master's clock is ahead of the
    # phone's and its data reaches the server 20 ms after too.
    for k in range(10):
        t = 1_000_000_000 * k
        phone.update(t + 20_000_000, t)
        master.update(t + 20_000_000, t + master_ahead_ns)
    sent: list[tuple[str, float]] = []
    fake = SimpleNamespace(
        _clocks={"phone:a": phone, "uwb:m": master},
        _cmd=lambda p, op, arg: sent.append((op, arg)),
        settings=Settings(),
        _retracking=False,
    )
    p = _Person("p", 0, phone_source="phone:a")
    Runtime._send_clock(fake, p, "uwb:m")  # type: ignore[arg-type]
    Runtime._send_clock(fake, p, "uwb:m")  # type: ignore[arg-type]
    return sent


def test_a_gross_offset_is_master_minus_phone_from_both_clocks_against_the_server_sent_once():
    assert _sent_offsets(3600_000_000_000) == [("clock", 3600e9)]


def test_an_offset_below_a_second_is_not_a_prior_the_tracker_learns_the_lag_from_the_data():
    assert Settings().clock_prior_min_s > 0.073
    assert _sent_offsets(73_000_000) == [("clock", 0.0)]

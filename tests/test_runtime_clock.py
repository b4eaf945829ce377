"""The runtime tells each tracker the UWB master's clock minus the phone's."""

from __future__ import annotations

from types import SimpleNamespace

from server.runtime import ClockOffset, Runtime, run_commands
from server.runtime.scheduler import _Person
from tracker.person import PersonTracker


def test_clock_command_sets_the_trackers_offset():
    trackers = {"p": PersonTracker()}
    run_commands(trackers, lambda _: PersonTracker(), [("p", "clock", 73e6)])
    assert trackers["p"].clock_offset_ns == 73e6


def test_offset_is_master_minus_phone_from_both_clocks_against_the_server():
    phone, master = ClockOffset(50), ClockOffset(50)
    # Phone stamps t, the server receives 20 ms later; the master's clock is 73 ms ahead of the
    # phone's and its data reaches the server 20 ms after too.
    for k in range(10):
        t = 1_000_000_000 * k
        phone.update(t + 20_000_000, t)
        master.update(t + 20_000_000, t + 73_000_000)
    sent = []
    fake = SimpleNamespace(
        _clocks={"phone:a": phone, "uwb:m": master}, _cmd=lambda p, op, arg: sent.append((op, arg))
    )
    p = _Person("p", 0, phone_source="phone:a")
    Runtime._send_clock(fake, p, "uwb:m")  # type: ignore[arg-type]
    assert sent == [("clock", 73e6)]
    Runtime._send_clock(fake, p, "uwb:m")  # type: ignore[arg-type]
    assert len(sent) == 1  # unchanged: not sent again

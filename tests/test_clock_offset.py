"""The clock offset the tracker maps UWB times with (tracker/clock_offset.py): prior, learned, found."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tracker.clock_offset import ClockOffset
from tracker.settings import TrackerSettings


def test_a_new_prior_is_one_event_at_the_first_known_time() -> None:
    c = ClockOffset(TrackerSettings(), 40e6)
    assert c.ns == 40e6 and not c.event_due and c.prior_event(5) is None
    c.set_prior(70e6)
    assert c.ns == 70e6 and c.event_due
    assert c.prior_event(None) is None and c.event_due  # no time yet: it waits
    ev = c.prior_event(123)
    assert ev is not None and (ev.t_ns, ev.event, ev.value) == (123, "clock_offset", 0.07)
    assert c.prior_event(124) is None
    c.set_prior(70e6)  # the same again: no event
    assert not c.event_due


def test_what_the_fixes_teach_stays_within_its_bound_of_the_prior() -> None:
    s = TrackerSettings(clock_learn_rate=0.5)
    c = ClockOffset(s, 2e9)
    # A fix 0.3 m behind a walker going east at 1 m/s: it is 0.3 s late, the offset grows.
    c.learn(np.array([-0.3, 0.0]), 0.0, 1.0)
    assert c.ns == pytest.approx(2e9 + 0.5 * 0.3e9)
    for _ in range(50):  # ... but never past clock_offset_max_s of the prior
        c.learn(np.array([-3.0, 0.0]), 0.0, 1.0)
    assert c.ns == pytest.approx(2e9 + s.clock_offset_max_s * 1e9)
    c.learn(np.array([0.0, -3.0]), math.pi / 2, 1.0)  # heading north: the same along the walk
    assert c.ns == pytest.approx(2e9 + s.clock_offset_max_s * 1e9)


def test_an_offset_found_in_the_walk_adds_to_the_prior_and_a_new_prior_forgets_it() -> None:
    c = ClockOffset(TrackerSettings(), 1e9)
    with pytest.raises(RuntimeError, match="found nothing"):
        c.take_found()
    c.search.found = 3.25  # as the search says it (s)
    assert c.take_found() == 3.25e9
    assert c.search.found is None  # the search starts again under the new offset
    assert c.ns == 1e9 + 3.25e9 and c.found_ns == 3.25e9
    c.set_prior(2e9)  # found against the old prior: gone
    assert c.ns == 2e9 and c.found_ns == 0.0

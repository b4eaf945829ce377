"""UwbIntake: the UWB data of one person queued for the filter, checked against the site, with the
phone-clock times it reaches."""

from __future__ import annotations

from collections import Counter

import numpy as np

from tracker.settings import TrackerSettings
from tracker.types import Anchor, Site, UwbFixes, UwbRanges
from tracker.uwb_intake import UwbIntake

SITE = Site(anchors=(Anchor("A", 0.0, 0.0, 2.0), Anchor("B", 20.0, 0.0, 2.0), Anchor("C", 0.0, 10.0, 2.0)))


def _fixes(t_s: list[float], x: list[float], y: list[float]) -> UwbFixes:
    return UwbFixes(np.array([int(t * 1e9) for t in t_s], dtype=np.int64), np.array(x), np.array(y))


def test_fixes_outside_the_site_non_finite_or_late_are_counted_not_queued() -> None:
    s = TrackerSettings()
    intake, counts = UwbIntake(s, SITE), Counter()
    intake.add_fixes(_fixes([1, 2, 3], [5.0, np.nan, 5.0], [5.0, 5.0, 5.0]), 0.0, counts)
    far = 20.0 + s.site_margin_m + 1.0
    intake.add_fixes(_fixes([4, 2.5], [far, 6.0], [5.0, 5.0]), 0.0, counts)
    assert [q[0] for q in intake.fixes] == [int(1e9), int(3e9)]
    assert +counts == {"uwb_dropped_nonfinite": 1, "uwb_outside_site": 1, "uwb_late": 1}
    assert intake.queued


def test_the_first_and_newest_phone_times_go_through_the_clock_offset_and_move_with_it() -> None:
    intake, counts = UwbIntake(TrackerSettings(), None), Counter()
    intake.add_fixes(_fixes([10, 11], [1.0, 2.0], [1.0, 1.0]), 0.5e9, counts)  # master 0.5 s ahead
    intake.add_ranges(UwbRanges(np.array([int(12e9)]), ("A",), np.array([3.0])), 0.5e9, counts)
    # No site: every anchor is unknown; a range refused says nothing of the time.
    assert +counts == {"ranges_unknown_anchor": 1} and not intake.ranges
    assert (intake.first_t, intake.last_t) == (int(9.5e9), int(10.5e9))
    intake.shift(2e9)  # the walk showed the offset 2 s more
    assert (intake.first_t, intake.last_t) == (int(7.5e9), int(8.5e9))


def test_ranges_to_the_sites_anchors_are_queued_and_a_new_site_checks_what_comes_next() -> None:
    intake, counts = UwbIntake(TrackerSettings(), SITE), Counter()
    t = np.array([int(1e9), int(1e9), int(1e9)])
    intake.add_ranges(UwbRanges(t, ("A", "B", "Z"), np.array([3.0, 4.0, 5.0])), 0.0, counts)
    assert [r[1] for r in intake.ranges] == ["A", "B"] and +counts == {"ranges_unknown_anchor": 1}
    intake.set_site(Site(anchors=(Anchor("Z", 1.0, 1.0),)))
    intake.add_ranges(UwbRanges(t[:2] + int(1e9), ("A", "Z"), np.array([3.0, 5.0])), 0.0, counts)
    assert [r[1] for r in intake.ranges] == ["A", "B", "Z"] and +counts == {"ranges_unknown_anchor": 2}


def test_data_before_the_clock_floor_is_dropped_the_fixes_less_their_lag() -> None:
    intake, counts = UwbIntake(TrackerSettings(), None), Counter()
    intake.add_fixes(_fixes([1.0, 2.0, 3.0], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0]), 0.0, counts)
    intake.add_ranges(
        UwbRanges(np.array([int(1.5e9), int(2.5e9)]), ("A", "A"), np.array([1.0, 1.0])), 0.0, counts
    )
    intake.set_site(SITE)
    intake.add_ranges(
        UwbRanges(np.array([int(1.5e9), int(2.5e9)]), ("A", "A"), np.array([1.0, 1.0])), 0.0, counts
    )
    # A fix at 2 s with a lag of 0.2 s is where the walker was at 1.8 s: before a floor at 2 s.
    assert intake.drop_before(int(2e9), int(0.2e9)) == 3
    assert [q[0] for q in intake.fixes] == [int(3e9)] and [r[0] for r in intake.ranges] == [int(2.5e9)]
    assert intake.drop_before(int(10e9), 0) == 2 and not intake.queued

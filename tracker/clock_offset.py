"""The clock offset the tracker maps UWB times with: UWB master clock minus phone clock (ns).

Three parts, each from its own source:

- the **prior**, given by the caller (the server, from both clocks' receive times against its own;
  ``humantrack track --clock-offset``): a change is an event ('clock_offset', s), so that a
  re-track of the stored session takes the same prior;
- what the fixes **teach** along the walk (``clock_learn_rate``, off by default): the fix is where
  the walker was e seconds earlier, ν ≈ −v e (:func:`tracker.fix_update.clock_offset_step`), kept
  within ±``clock_offset_max_s`` of the prior;
- an offset of seconds **found** in the walk by :class:`tracker.clock.ClockSearch` (event
  'clock_found'), with the master time before which UWB data is dropped once it moved (the
  stretch before had its fixes, at the wrong times).

:class:`ClockOffset` keeps them; ``ns`` is their sum, the offset in use.
:class:`tracker.person.PersonTracker` moves the data and the learners it concerns.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tracker import fix_update
from tracker.clock import ClockSearch
from tracker.settings import TrackerSettings
from tracker.types import TrackerEvent


class ClockOffset:
    """UWB master clock minus phone clock (ns): prior, learned and found (see the module's docstring).

    prior_ns: the prior given (ns). ``ns`` is the offset in use: a UWB datum at master time t_u is
    at phone time t_u − ns.
    """

    def __init__(self, s: TrackerSettings, prior_ns: float = 0.0) -> None:
        self.s = s
        self.prior_ns = float(prior_ns)
        self.learned_ns = self.prior_ns  # the prior plus what the fixes taught (clock_learn_rate)
        self.found_ns = 0.0  # found in the walk, on top
        self.search = ClockSearch(s)
        #: UWB master time (ns) before which data is dropped, once an offset was found.
        self.floor_tu: int | None = None
        self._event_due = False  # a new prior, not in the events yet

    def set_prior(self, value: float) -> None:
        """A new prior (ns). A change forgets what was found against the old one (and the fixes the
        search collected under it) and is due in the events (:meth:`prior_event`)."""
        value = float(value)
        if value != self.prior_ns:
            self._event_due = True
            self.found_ns = 0.0
            self.search.applied()
        self.learned_ns = self.prior_ns = value

    @property
    def ns(self) -> float:
        """The offset in use (ns): what was learned on top of the prior, plus what was found."""
        return self.learned_ns + self.found_ns

    @property
    def event_due(self) -> bool:
        """A new prior waits for a time to put its event at."""
        return self._event_due

    def prior_event(self, t: int | None) -> TrackerEvent | None:
        """The event 'clock_offset' (the prior, s) of a new prior at phone time t (ns), once: None
        when none is due or t is not known yet."""
        if not self._event_due or t is None:
            return None
        self._event_due = False
        return TrackerEvent(t, "clock_offset", self.prior_ns / 1e9)

    def learn(self, res: NDArray[np.float64], heading: float, speed: float) -> None:
        """One fix's innovation res (2,) m while walking along heading (rad) at speed (m/s): the
        learned offset moves by ``clock_learn_rate``·e (:func:`tracker.fix_update.clock_offset_step`)."""
        self.learned_ns = fix_update.clock_offset_step(
            self.learned_ns, res, heading, speed, self.s, self.prior_ns
        )

    def take_found(self) -> float:
        """The offset the search found (s) moves the clock: returns it in ns. The search starts
        again under the new offset."""
        found = self.search.found
        if found is None:
            raise RuntimeError("ClockOffset.take_found: the search found nothing")
        d = found * 1e9
        self.search.applied()
        self.found_ns += d
        return d

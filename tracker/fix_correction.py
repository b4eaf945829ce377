"""Eq. 12 with one UWB fix, and what the fixes teach the filter between fixes, Section IV.

:class:`FixCorrector` keeps the state that the fixes teach and nothing else:

- ``sigma``: the fix noise σ per axis (m), learned from what the PDR cannot explain
  (:func:`tracker.fix_update.learn_fix_noise`; ``uwb_sigma_source`` 'innovation': covariance
  matching instead);
- ``q_scale``: the scale of Eq. 8's process noise that keeps the fixes' NIS χ²(2)
  (:func:`tracker.fix_update.adapt_q_scale`);
- the guard's run of fixes outside their own noise (never worse than the fixes,
  :func:`tracker.fix_update.guard`) and the run of gated fixes (gating must not lock the filter
  out, :func:`tracker.fix_update.lockout_due`).

:meth:`FixCorrector.correct` runs one fix through them in the order the paper's filter needs: the
update (gated), the NIS into the process-noise controller, the guard, then the gate and the
lock-out. It returns what happened (a :class:`Correction`); :class:`tracker.person.PersonTracker`
books the events and counters and draws the pose. The pure functions are in
:mod:`tracker.fix_update`.

Frames: GF (m, m, rad); times: phone clock (ns).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tracker import fix_update
from tracker.settings import TrackerSettings
from tracker.step_update import FilterState
from tracker.types import TrackerEvent

#: What a fix did to the filter (:attr:`Correction.action`).
UPDATED, GATED, LOCKOUT, REWEIGHT, REINIT = "updated", "gated", "lockout", "reweight", "reinit"


@dataclass(frozen=True)
class Correction:
    """One fix through :meth:`FixCorrector.correct`.

    d2: its NIS νᵀS⁻¹ν; accepted: Eq. 12 passed the gate; res: ν = z − h(x) (2,) m;
    action: ``UPDATED`` (Eq. 12 applied), ``GATED`` (refused), ``LOCKOUT`` (refused, and the run of
    refused fixes re-initialised the filter at the last of them), ``REWEIGHT`` or ``REINIT`` (the
    guard handled it: the filter re-weighted toward the fixes or re-initialised at them).
    """

    d2: float
    accepted: bool
    res: NDArray[np.float64]
    action: str


class FixCorrector:
    """The fixes' side of the tracker: Eq. 12 and what it learns (see the module's docstring)."""

    def __init__(self, s: TrackerSettings) -> None:
        self.s = s
        self.sigma = s.uwb_sigma_init  # m per axis: the fix noise, learned
        self.noise = fix_update.FixNoise.new(s)  # the learner's state (its PDR displacement too)
        self.q_scale = 1.0  # the process-noise scale (1: the settings' sensor-level noise)
        self._q_last_t: int | None = None  # phone ns of the last fix the controller saw
        self._guard_run = fix_update.GuardRun()
        #: Fixes refused in a row (phone t ns, ν (2,) m, z (2,) m).
        self._gated_run: list[tuple[int, NDArray[np.float64], tuple[float, float]]] = []
        #: 'fix_noise' (σ m) and 'fix_corr' (τ s) events as what is learned moves; the caller drains.
        self.events: list[TrackerEvent] = []
        self._reported: tuple[float | None, float] = (None, 0.0)  # σ and τ last reported

    def forget_fixes(self) -> None:
        """The fixes were at the wrong times (a clock offset found): the noise learner's pairs and
        the guard's run go; the learned σ and the process-noise scale stay."""
        self.noise = fix_update.FixNoise.new(self.s)
        self._guard_run = fix_update.GuardRun()

    def learn_noise(self, t: int, x: float, y: float, heading_known: bool) -> None:
        """One fix (phone t ns, x, y m GF) into the noise learner
        (:func:`tracker.fix_update.learn_fix_noise`); ``sigma`` moves once it has learned."""
        sigma = fix_update.learn_fix_noise(self.noise, t, x, y, heading_known, self.s)
        if sigma is not None:
            self.sigma = sigma
            self._report(t)

    def _report(self, t: int) -> None:
        """Events of the noise learned: 'fix_noise' (σ, m) when it has moved by
        ``uwb_sigma_report_rel`` of the last reported, 'fix_corr' (τ, s; 0 white) when the errors'
        correlation time has moved by ``uwb_corr_report_s`` or turned white or correlated."""
        s = self.s
        sig, tau = self._reported
        if sig is None or abs(self.sigma - sig) >= s.uwb_sigma_report_rel * sig:
            sig = self.sigma
            self.events.append(TrackerEvent(t, "fix_noise", round(sig, 3)))
        corr = self.noise.corr
        new_tau = corr.tau if corr is not None else 0.0
        if abs(new_tau - tau) >= s.uwb_corr_report_s or (new_tau == 0.0) != (tau == 0.0):
            tau = new_tau
            self.events.append(TrackerEvent(t, "fix_corr", round(tau, 2)))
        self._reported = (sig, tau)

    def correct(
        self, f: FilterState, t: int, z: tuple[float, float], sigma: float, moving: bool
    ) -> Correction:
        """Eq. 12 with one fix on filter ``f`` (mutated), and what it teaches.

        t: phone time (ns); z: the fix (m, GF), moved by the body-frame offset already; sigma: its σ
        per axis (m); moving: the walker moves at t (the process-noise controller learns only then).
        """
        s = self.s
        u, res, H = fix_update.position_update(f.x, f.P, z, sigma, f.heading_known, s)
        self._adapt_q(t, u.d2, f.heading_known, moving)
        action, f.x, f.P = fix_update.guard(self._guard_run, t, f.x, f.P, res, sigma, f.heading_known, s)
        if action != "none":
            if action == REWEIGHT:
                self.q_scale = s.q_scale_max
            return Correction(u.d2, u.accepted, res, action)
        if s.uwb_sigma_source == "innovation":
            self.sigma = fix_update.covariance_matching_sigma(res, H @ f.P @ H.T, sigma, self.sigma, s)
        if not u.accepted:
            self._gated_run.append((t, res, z))
            # After a jump the lock-out waits as long as the guard (it would re-initialise in the
            # burst otherwise).
            wait = self._guard_run.needs_s(s)
            if not fix_update.lockout_due(self._gated_run, s, wait):
                return Correction(u.d2, False, res, GATED)
            last = self._gated_run[-1][2]
            self._guard_run.followed(np.mean([r for _, r, _ in self._gated_run], axis=0))
            f.x, f.P = fix_update.lockout_reinit(last, f.x, f.P, f.heading_known, self.sigma, s)
            self._gated_run.clear()
            return Correction(u.d2, False, res, LOCKOUT)
        self._gated_run.clear()
        self._guard_run.moved(f.x, u.x)  # how far accepted fixes drag the track
        f.x, f.P = u.x, u.P
        return Correction(u.d2, True, res, UPDATED)

    def _adapt_q(self, t: int, d2: float, heading_known: bool, moving: bool) -> None:
        """The PDR's process-noise scale from the fixes' NIS while walking with a known heading
        (:func:`tracker.fix_update.adapt_q_scale`, over the time since the last fix seen with a
        known heading)."""
        if not heading_known or not self.s.q_adapt_rate:
            return
        last, self._q_last_t = self._q_last_t, t
        if last is None or not moving:
            return
        self.q_scale = fix_update.adapt_q_scale(self.q_scale, (t - last) / 1e9, d2, self.s)

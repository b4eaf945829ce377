"""Every threshold of the safety evaluator (fences, proximity), named, with its unit and reason."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SafetySettings:
    """Settings of :class:`tracker.safety.evaluator.SafetyEvaluator`.

    Fence hysteresis follows the omlox hub's Fence fields (``exit_tolerance``, ``tolerance_timeout``,
    ``exit_delay``); the values here are the defaults for a fence that does not set its own. Times
    are seconds (omlox uses milliseconds for the two timeouts; the HTTP API takes seconds, as
    issue 11 specifies).
    """

    # --- fences ----------------------------------------------------------------------------------
    #: A person inside a fence leaves it at once when the position is this far outside it (m).
    #: 0.5 m is about twice the fused track's 1σ error, so edge noise alone rarely reaches it.
    exit_tolerance_m: float = 0.5
    #: ...or after being outside (but within the tolerance) this long without coming back (s).
    #: The fused track's error wanders with a correlation time of about a second; 3 s outlasts the
    #: excursions of a person walking along an edge (tests/test_fences.py counts them).
    tolerance_timeout_s: float = 3.0
    #: An exit that is due waits this long for a position back inside before it is reported (s).
    #: 0: the fused track does not jump (UWB outliers are gated), so a position beyond the tolerance
    #: is a real exit, reported without delay. Set it (e.g. 0.3 s) for fences fed by raw fixes.
    exit_delay_s: float = 0.0
    #: Label of a fence that names no kind.
    default_kind: str = "zone"

    # --- position uncertainty ----------------------------------------------------------------------
    #: A person's position counts as a disc of radius k·σ (σ: m, sqrt of the larger eigenvalue of
    #: the xy covariance): near a danger zone or a robot the person is inside sooner and leaves later.
    #: k = 2 covers ~86 % of a 2-D Gaussian position error.
    uncertainty_k: float = 2.0
    #: The disc never grows beyond this (m): a lost track (σ of metres) must not fill the floor with
    #: alerts; it is reported as a data-quality problem elsewhere.
    uncertainty_cap_m: float = 1.0
    #: σ used when a pose carries no covariance (a raw UWB fix) (m): the simulator's and DWM1001's
    #: typical fix error.
    unknown_sigma_m: float = 0.3
    #: Fence kinds whose boundary uses the uncertainty disc. Other kinds (work areas, docks) use the
    #: position itself, so that dwell times are not biased.
    uncertain_kinds: tuple[str, ...] = ("danger", "restricted")

    # --- proximity (person–robot, optionally person–person) ---------------------------------------
    #: A person and a robot closer than this plus the robot's radius are in a proximity alert (m).
    proximity_m: float = 2.0
    #: Radius of a robot that reports none (m): a small AGV's half-width.
    robot_radius_m: float = 0.5
    #: An alert ends at once when the distance exceeds the threshold by this much (m) ...
    proximity_end_tolerance_m: float = 0.5
    #: ... or after this long above the threshold (s); same reason as ``tolerance_timeout_s``.
    proximity_end_timeout_s: float = 3.0
    #: While an alert lasts, a ``colliding`` event is sent this often (s).
    colliding_interval_s: float = 1.0
    #: A robot with no state for this long is gone: its alerts end (s). Fleet managers send at 1-10 Hz.
    robot_stale_s: float = 5.0
    #: Person–person proximity alerts, off unless set (m between the two positions).
    person_proximity_m: float | None = None

    def __post_init__(self) -> None:
        for name in (
            "exit_tolerance_m",
            "tolerance_timeout_s",
            "exit_delay_s",
            "uncertainty_k",
            "uncertainty_cap_m",
            "unknown_sigma_m",
            "proximity_m",
            "robot_radius_m",
            "proximity_end_tolerance_m",
            "proximity_end_timeout_s",
            "robot_stale_s",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v == v and v >= 0 and v != float("inf")):
                raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")
        if not self.colliding_interval_s > 0:
            raise ValueError(f"colliding_interval_s: must be > 0, got {self.colliding_interval_s!r}")
        p = self.person_proximity_m
        if p is not None and not (p == p and 0 < p < float("inf")):
            raise ValueError(f"person_proximity_m: must be a finite number > 0 or null, got {p!r}")

"""The report's settings: every threshold it uses, named (units in the docstring)."""

from __future__ import annotations

from dataclasses import dataclass, field

from server.reports.figures import FigureSettings


@dataclass(frozen=True)
class ReportSettings:
    """Every threshold the report uses, named.

    stop_speed_mps / stop_min_s: the reference track is "stopped" where its speed stays below
        stop_speed_mps for at least stop_min_s (ISO/IEC 18305 evaluates the error at such stops).
    activity_eval_s: the confusion matrix compares true and detected activity every activity_eval_s.
    uwb_gap_s: an interval between UWB fixes longer than this is a gap.
    imu_gap_factor: an interval between phone samples longer than imu_gap_factor × the median is a gap.
    nlos_bias_m: an anchor whose median range residual exceeds this is suspected non-line-of-sight.
    point_max_dt_s: at a timed reference point (a stop, the end), the estimate nearest in time counts
        only if it lies within this many seconds.
    polyline_budget: estimates × path segments per call of the path-distance metric (bounds memory).
    path_tolerance_m: the reference path is simplified (Douglas–Peucker) to this before path errors
        are computed; every path error is within this of the exact one.
    residual_max_dt_s: a range is compared with the track only if an estimate lies within this time.
    beta_rel_tol, l_rel_tol: β / l count as stable once they stay within this fraction of their final value.
    gyro_bias_abs_tol (rad/s), acc_bias_abs_tol (m/s²): the same for the biases, as absolute bands.
    fix_sigma_rel_tol: the learned UWB fix noise σ, the same as a fraction (it follows the place).
    """

    stop_speed_mps: float = 0.1
    stop_min_s: float = 2.0
    activity_eval_s: float = 0.5
    uwb_gap_s: float = 1.0
    imu_gap_factor: float = 5.0
    point_max_dt_s: float = 1.0
    polyline_budget: int = 4_000_000
    path_tolerance_m: float = 1e-4
    nlos_bias_m: float = 0.3
    residual_max_dt_s: float = 0.5
    beta_rel_tol: float = 0.05
    l_rel_tol: float = 0.10
    gyro_bias_abs_tol: float = 0.002
    acc_bias_abs_tol: float = 0.02
    fix_sigma_rel_tol: float = 0.25
    figures: FigureSettings = field(default_factory=FigureSettings)

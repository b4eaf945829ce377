"""What :func:`loggers.sim.simulate` returns: the :class:`Recording` (phone samples, UWB fixes and
ranges, inter-anchor ranges) and its ground truth (:class:`Truth`, :class:`StepTruth`,
:class:`RangeTruth`).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from loggers.sim.helpers import _wrap
from loggers.sim.params import Scenario
from tracker.feeding import Feedable, feed_all
from tracker.types import (
    ImuChunk,
    Site,
    TrackerOutput,
    UwbFixes,
    UwbRanges,
)
from tracker.units import NS_PER_S

# --------------------------------------------------------------------------------------------
# Recording
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class StepTruth:
    """The true steps, in time order (phone clock).

    t_start_ns, t_end_ns: (N,) the step's upward zero crossings of the smooth vertical acceleration.
    length_m: (N,) true displacement of the body centre along the path.
    peak_to_valley: (N,) D = a_max − a_min of the smooth waveform (m/s²; heel-strike transient
    excluded).  a_max, a_min: (N,) its peak and valley.  mismatch: (N,) the Weinberg mismatch, so
    ``length_m == beta * peak_to_valley**0.25 * (1 + mismatch)``.
    """

    t_start_ns: NDArray[np.int64]
    t_end_ns: NDArray[np.int64]
    length_m: NDArray[np.float64]
    peak_to_valley: NDArray[np.float64]
    a_max: NDArray[np.float64]
    a_min: NDArray[np.float64]
    mismatch: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.t_start_ns)


@dataclass(frozen=True, eq=False)
class Truth:
    """Ground truth of the body centre at ``TRUTH_HZ`` (phone clock).

    t_ns: (N,) int64.  x, y: (N,) m, GF.  heading: (N,) rad in (−π, π], the body's heading (walking
    direction; pelvis sway excluded).  yaw: (N,) unwrapped pelvis yaw, sway included.
    activity: (N,) 'still' | 'motion' ('motion' from the first step's start to the last step's end
    of each bout; turns in place are 'still').  tag_x, tag_y: (N,) the blinker (lever arm behind).
    speed: (N,) m/s.  steps: the true steps.
    """

    t_ns: NDArray[np.int64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    heading: NDArray[np.float64]
    yaw: NDArray[np.float64]
    activity: NDArray[np.str_]
    tag_x: NDArray[np.float64]
    tag_y: NDArray[np.float64]
    speed: NDArray[np.float64]
    steps: StepTruth

    @property
    def step_count(self) -> int:
        return len(self.steps)

    @property
    def distance_m(self) -> float:
        """Walked distance (sum of true step lengths)."""
        return float(np.sum(self.steps.length_m))


@dataclass(frozen=True, eq=False)
class RangeTruth:
    """Per-range truth, aligned with ``Recording.all_ranges``.

    true_range_m: 3D anchor-blinker distance.  bias_m: shadow + NLOS + outlier part of the error.
    shadowed: anchor in the walker's front half-plane.  nlos: segment crosses a rack.
    outlier: a gross error was added.
    """

    true_range_m: NDArray[np.float64]
    bias_m: NDArray[np.float64]
    shadowed: NDArray[np.bool_]
    nlos: NDArray[np.bool_]
    outlier: NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class AnchorRanges:
    """Noisy inter-anchor ranges (repeated), for anchor self-calibration."""

    a: tuple[str, ...]
    b: tuple[str, ...]
    range_m: NDArray[np.float64]

    def rows(self) -> list[tuple[str, str, float]]:
        return [(a, b, float(r)) for a, b, r in zip(self.a, self.b, self.range_m, strict=True)]


@dataclass(frozen=True, eq=False)
class Recording:
    """One simulated session: what the devices delivered, and the truth behind it.

    imu: sensor -> all its samples (names of :data:`tracker.types.SENSORS`; 'total' mode:
    totalacceleration, gyroscope[, magnetometer]; 'split': accelerometer, gravity, gyroscope[,
    magnetometer]).  fixes, ranges: what the UWB master delivers (UWB master clock; empty when
    ``UwbParams.fixes`` / ``ranges`` is off).  all_fixes, all_ranges: always both.
    range_truth: aligned with all_ranges.  anchor_ranges: inter-anchor ranges.
    beta: the hidden Weinberg coefficient.  clock_offset_ns: UWB master clock minus phone clock at
    the start.  hidden: other hidden truths (biases, iron, declination, mount rotation...).
    t_start_ns, t_end_ns: the session (phone clock).
    """

    scenario: Scenario
    seed: int
    site: Site
    imu: dict[str, ImuChunk]
    fixes: UwbFixes
    ranges: UwbRanges
    all_fixes: UwbFixes
    all_ranges: UwbRanges
    range_truth: RangeTruth
    anchor_ranges: AnchorRanges
    truth: Truth
    beta: float
    clock_offset_ns: int
    hidden: dict[str, Any]
    t_start_ns: int
    t_end_ns: int

    def __repr__(self) -> str:
        return (
            f"Recording({self.scenario.name!r}, seed={self.seed}, {self.duration_s:.1f} s, "
            f"{self.truth.step_count} steps, imu={ {k: len(v) for k, v in self.imu.items()} }, "
            f"fixes={len(self.fixes)}, ranges={len(self.ranges)}, beta={self.beta:.3f})"
        )

    @property
    def tag_id(self) -> str:
        return self.scenario.uwb.tag_id

    @property
    def duration_s(self) -> float:
        return (self.t_end_ns - self.t_start_ns) / NS_PER_S

    def uwb_to_phone_ns(self, t_uwb_ns: NDArray[np.int64] | int) -> NDArray[np.int64]:
        """The true phone-clock time of a UWB master timestamp (offset and drift removed)."""
        drift = self.scenario.uwb.clock_drift_ppm * 1e-6
        t = np.asarray(t_uwb_ns, dtype=np.int64) - self.clock_offset_ns - self.t_start_ns
        return self.t_start_ns + np.round(t / (1.0 + drift)).astype(np.int64)

    def imu_chunks(self, chunk_s: float = 0.25) -> Iterator[ImuChunk]:
        """All sensors interleaved in time order, as a live phone delivers them: for each window of
        ``chunk_s`` seconds (phone clock), one chunk per sensor that has samples in it."""
        for _, chunks in self._windows(chunk_s):
            yield from chunks

    def _windows(self, chunk_s: float) -> Iterator[tuple[int, list[ImuChunk]]]:
        w_ns = max(1, int(round(chunk_s * NS_PER_S)))
        n = int((self.t_end_ns - self.t_start_ns) // w_ns) + 2
        edges = self.t_start_ns + w_ns * np.arange(n + 1, dtype=np.int64)
        cuts = {name: np.searchsorted(c.t_ns, edges) for name, c in self.imu.items()}
        for k in range(n):
            out = []
            for name, c in self.imu.items():
                a, b = int(cuts[name][k]), int(cuts[name][k + 1])
                if b > a:
                    out.append(ImuChunk(name, c.t_ns[a:b], c.xyz[a:b]))
            yield int(edges[k + 1]), out

    def stream(
        self, chunk_s: float = 0.25, fixes: bool = True, ranges: bool = False
    ) -> Iterator[ImuChunk | UwbFixes | UwbRanges]:
        """Everything in live delivery order: each window's IMU chunks, then the UWB data whose true
        time falls in that window (the master's latency is under one window)."""
        sources: list[tuple[UwbFixes | UwbRanges, NDArray[np.int64]]] = []
        if fixes:
            sources.append((self.fixes, self.uwb_to_phone_ns(self.fixes.t_ns)))
        if ranges:
            sources.append((self.ranges, self.uwb_to_phone_ns(self.ranges.t_ns)))
        start = [0] * len(sources)
        for edge, chunks in self._windows(chunk_s):
            yield from chunks
            for i, (data, t_phone) in enumerate(sources):
                b = int(np.searchsorted(t_phone, edge))
                if b > start[i]:
                    yield _slice_uwb(data, start[i], b)
                    start[i] = b

    def feed(
        self, tracker: Feedable, chunk_s: float = 0.25, fixes: bool = True, ranges: bool = False
    ) -> TrackerOutput:
        """Feed a ``PersonTracker`` the whole session live (see :meth:`stream`), finish it, and
        return everything it emitted."""
        return feed_all(tracker, self.stream(chunk_s, fixes=fixes, ranges=ranges))

    def truth_at(self, t_ns: NDArray[np.int64] | int) -> tuple[Any, Any, Any]:
        """Body-centre (x, y, heading) at phone-clock times (interpolated; heading in (−π, π])."""
        tr = self.truth
        t = np.asarray(t_ns, dtype=np.int64) - tr.t_ns[0]
        tt = (tr.t_ns - tr.t_ns[0]).astype(float)
        tf = t.astype(float)
        x = np.interp(tf, tt, tr.x)
        y = np.interp(tf, tt, tr.y)
        h = _wrap(np.interp(tf, tt, np.unwrap(tr.heading)))
        if np.ndim(t_ns) == 0:
            return float(x), float(y), float(h)
        return x, y, h

    def tag_truth_at(self, t_ns: NDArray[np.int64] | int) -> tuple[Any, Any]:
        """Blinker (x, y) at phone-clock times (interpolated)."""
        tr = self.truth
        tf = (np.asarray(t_ns, dtype=np.int64) - tr.t_ns[0]).astype(float)
        tt = (tr.t_ns - tr.t_ns[0]).astype(float)
        return np.interp(tf, tt, tr.tag_x), np.interp(tf, tt, tr.tag_y)

    def push_messages(self, batch_s: float = 0.25) -> Iterator[dict[str, Any]]:
        """The phone's samples as Sensor Logger HTTP push messages (see tracker.formats)."""
        from tracker.formats import push_messages

        return push_messages(self.imu, self.device_id, self.session_id, batch_s)

    @property
    def session_id(self) -> str:
        return f"sim-{self.scenario.name}-{self.seed}"

    @property
    def device_id(self) -> str:
        return f"sim-phone-{self.scenario.name}"


def _slice_uwb(data: UwbFixes | UwbRanges, a: int, b: int) -> UwbFixes | UwbRanges:
    if isinstance(data, UwbFixes):
        return UwbFixes(data.t_ns[a:b], data.x[a:b], data.y[a:b], data.z[a:b], data.quality[a:b])
    return UwbRanges(data.t_ns[a:b], data.anchor[a:b], data.range_m[a:b])

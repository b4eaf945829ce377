"""Feeding a tracker: one item of any kind (:data:`FeedItem`), and a whole recording offline.

Every consumer (``humantrack track``, the simulator's live delivery, a stored session's report, the
benchmarks) hands a :class:`tracker.person.PersonTracker` its data through ``feed(item)``.
:func:`offline_order` is the order of a whole recording: every IMU chunk keyed by its last sample,
UWB fixes and ranges cut into :data:`OFFLINE_UWB_PIECE_NS` pieces keyed by their last datum, sorted
by (time, kind). :func:`feed_all` drains after each item, as a live server does after each message;
:func:`feed_windows` (offline: ``humantrack track``, reports, re-tracks) drains once per
:data:`OFFLINE_WINDOW_S` of data, which gives the same track for any window length (feeding only
buffers, and every stage of the tracker carries its state across chunks and drains) at a fraction
of the per-drain cost. The two differ only where the live order itself matters: UWB fixes fed while
the phone's samples for the same time have not arrived (a gap, a late source) are taken as UWB alone.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from tracker.types import ImuChunk, TrackerOutput, UwbFixes, UwbRanges

#: What a tracker is fed: phone samples of one sensor, UWB master fixes, or raw anchor ranges.
FeedItem = ImuChunk | UwbFixes | UwbRanges

#: Offline, UWB data is handed over in pieces of this length (ns), as a live delivery would batch
#: it (a quarter second: the runtime's delivery window), so that offline and live runs agree.
OFFLINE_UWB_PIECE_NS = 250_000_000


#: Offline, the tracker drains once per this much data (s): long enough that the per-drain work
#: is a small part of the whole, short enough to bound what is held in memory in between.
OFFLINE_WINDOW_S = 60.0


class Feedable(Protocol):
    """What :func:`feed_all` needs of a tracker."""

    def feed(self, item: FeedItem) -> Any: ...
    def drain(self) -> TrackerOutput: ...
    def finish(self) -> Any: ...


def time_slices(t: NDArray[np.int64], step_ns: int = OFFLINE_UWB_PIECE_NS) -> list[slice]:
    """Non-empty slices of the sorted times ``t`` (ns) in windows of ``step_ns`` from t[0]."""
    edges = np.arange(int(t[0]), int(t[-1]) + step_ns, step_ns)
    out, lo = [], 0
    for hi in np.searchsorted(t, edges[1:], side="right"):
        if hi > lo:
            out.append(slice(lo, int(hi)))
            lo = int(hi)
    return out


def imu_pieces(
    chunks: Mapping[str, ImuChunk] | Iterable[ImuChunk], window_s: float = OFFLINE_WINDOW_S
) -> list[ImuChunk]:
    """Every sensor's samples (``chunks``: any pieces, or sensor -> all samples) cut into pieces on
    the common grid of ``window_s`` (absolute: the grid of :func:`window_index`), in time order.

    A sensor's pieces are joined first (sorted by time if they were not). On that grid, each
    window's IMU piece is fed with the UWB data of the same window (:func:`windows`), also when
    the input was a sensor's whole stream in one chunk (keyed by its last sample, it would come
    after every fix). Only windows holding data are visited: gaps and a clock far from zero cost
    nothing."""
    parts: dict[str, list[ImuChunk]] = {}
    for c in chunks.values() if isinstance(chunks, Mapping) else chunks:
        if len(c):
            parts.setdefault(c.sensor, []).append(c)
    streams = []
    for sensor, ps in parts.items():
        if len(ps) == 1:
            streams.append(ps[0])
            continue
        t = np.concatenate([p.t_ns for p in ps])
        v = np.concatenate([p.xyz for p in ps])
        if len(t) > 1 and bool(np.any(t[1:] < t[:-1])):
            order = np.argsort(t, kind="stable")
            t, v = t[order], v[order]
        streams.append(ImuChunk(sensor, t, v))
    if not streams:
        return []
    window_ns = max(1, int(window_s * 1e9))
    keys = np.unique(np.concatenate([c.t_ns // window_ns for c in streams]))
    out = []
    for c in streams:
        bounds = np.searchsorted(c.t_ns, np.concatenate([keys, [keys[-1] + 1]]) * window_ns)
        for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
            if b > a:
                out.append(ImuChunk(c.sensor, c.t_ns[a:b], c.xyz[a:b]))
    out.sort(key=lambda c: int(c.t_ns[0]))  # stable: sensors keep their order within a window
    return out


def offline_order(
    chunks: Iterable[ImuChunk],
    fixes: UwbFixes | None = None,
    ranges: UwbRanges | None = None,
    clock_offset_ns: int = 0,
) -> list[FeedItem]:
    """A whole recording as a feed: IMU chunks (phone clock, in time order) and UWB pieces (master
    clock), interleaved by the phone-clock time of their last datum (the master's minus
    ``clock_offset_ns``, UWB master minus phone), IMU first at equal times."""
    off = int(clock_offset_ns)
    items: list[tuple[int, int, FeedItem]] = [(int(c.t_ns[-1]), 0, c) for c in chunks if len(c)]
    if fixes is not None and len(fixes):
        for sl in time_slices(fixes.t_ns):
            f = UwbFixes(fixes.t_ns[sl], fixes.x[sl], fixes.y[sl], fixes.z[sl], fixes.quality[sl])
            items.append((int(f.t_ns[-1]) - off, 1, f))
    if ranges is not None and len(ranges):
        order = np.argsort(ranges.t_ns, kind="stable")
        t = ranges.t_ns[order]
        a = tuple(ranges.anchor[i] for i in order)
        r = ranges.range_m[order]
        for sl in time_slices(t):
            items.append((int(t[sl.stop - 1]) - off, 2, UwbRanges(t[sl], a[sl], r[sl])))
    return [item for _, _, item in sorted(items, key=lambda it: (it[0], it[1]))]


def feed_all(tracker: Feedable, items: Iterable[FeedItem]) -> TrackerOutput:
    """Feed every item, draining after each (as a live server does), then finish; returns
    everything the tracker emitted."""
    out = TrackerOutput()
    for item in items:
        tracker.feed(item)
        out.extend(tracker.drain())
    tracker.finish()
    out.extend(tracker.drain())
    return out


def window_index(t_last_ns: int, uwb: bool, window_ns: int, clock_offset_ns: int = 0) -> int:
    """The offline window an item belongs to: its last datum's phone-clock time (ns; a UWB item's
    master-clock time minus ``clock_offset_ns``) in units of ``window_ns``. Shared by
    :func:`windows` and the server's re-track, so that both cut a recording alike."""
    return (t_last_ns - (int(clock_offset_ns) if uwb else 0)) // window_ns


def windows(
    items: Iterable[FeedItem], window_s: float = OFFLINE_WINDOW_S, clock_offset_ns: int = 0
) -> list[list[FeedItem]]:
    """``items`` in :func:`offline_order` cut into consecutive windows of ``window_s`` of data (by
    the phone-clock time of each item's last datum: UWB times minus ``clock_offset_ns``), for
    :func:`feed_windows`."""
    window_ns = max(1, int(window_s * 1e9))
    out: list[list[FeedItem]] = []
    key = None
    for item in items:
        k = window_index(int(item.t_ns[-1]), not isinstance(item, ImuChunk), window_ns, clock_offset_ns)
        if k != key:
            out.append([])
            key = k
        out[-1].append(item)
    return out


def feed_offline(
    tracker: Feedable,
    chunks: Mapping[str, ImuChunk] | Iterable[ImuChunk],
    fixes: UwbFixes | None = None,
    ranges: UwbRanges | None = None,
    clock_offset_ns: int = 0,
) -> TrackerOutput:
    """A whole recording through ``tracker`` offline: the IMU cut on the window grid
    (:func:`imu_pieces`), UWB interleaved by phone-clock time (:func:`offline_order`;
    clock_offset_ns: UWB master minus phone, the prior the tracker was made with), drained once
    per window (:func:`feed_windows`). Returns everything it emitted."""
    off = int(clock_offset_ns)
    order = offline_order(imu_pieces(chunks), fixes, ranges, off)
    return feed_windows(tracker, windows(order, clock_offset_ns=off))


def feed_windows(tracker: Feedable, groups: Iterable[list[FeedItem]]) -> TrackerOutput:
    """Feed each window's items, draining after each window, then finish; returns everything the
    tracker emitted (see the module docstring: the same for any window length)."""
    out = TrackerOutput()
    for group in groups:
        for item in group:
            tracker.feed(item)
        out.extend(tracker.drain())
    tracker.finish()
    out.extend(tracker.drain())
    return out

"""The ingest batch types: one validated phone message, one tag's part of a UWB message.

:mod:`server.parse` makes them from request bodies, :mod:`server.store` packs them into rows and
back, :mod:`server.runtime` feeds them to the trackers. Times are int64 ns; positions in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from server import codec
from tracker.types import ImuChunk, UwbFixes, UwbRanges


@dataclass
class PhoneBatch:
    """One phone message, validated: per sensor (t_ns (N,) int64, xyz (N, 3) float64), time-ordered."""

    device_id: str
    session_id: str
    message_id: int
    received_ns: int
    sensors: dict[str, tuple[NDArray[np.int64], NDArray[np.float64]]]
    frame: str | None = None
    dropped: int = 0
    #: Times the logger said it had no data: (start ns, seconds, reason), e.g. the page was hidden.
    gaps: list[tuple[int, float, str]] = field(default_factory=list)
    #: the stored form (:meth:`pack`), kept once made: an ingest process makes it, not the store's writer
    blob: bytes | None = field(default=None, repr=False, compare=False)
    _t_range: tuple[int | None, int | None] | None = field(
        default=None, init=False, repr=False, compare=False
    )

    @property
    def n_samples(self) -> int:
        return sum(len(t) for t, _ in self.sensors.values())

    def t_range(self) -> tuple[int | None, int | None]:
        """First and last sample time (ns; None, None without samples), computed once."""
        if self._t_range is None:
            ts = [t for t, _ in self.sensors.values() if len(t)]
            self._t_range = (int(min(t[0] for t in ts)), int(max(t[-1] for t in ts))) if ts else (None, None)
        return self._t_range

    def chunks(self) -> list[ImuChunk]:
        """The batch as tracker input, one chunk per sensor."""
        return [ImuChunk(s, t, xyz) for s, (t, xyz) in self.sensors.items() if len(t)]

    def pack(self) -> bytes:
        """The stored form of the samples and the logger's gaps (made once, then kept in ``blob``)."""
        if self.blob is None:
            arrays: dict[str, Any] = {}
            for s, (t, xyz) in self.sensors.items():
                arrays[f"t:{s}"] = np.asarray(t, dtype=np.int64)
                arrays[f"v:{s}"] = np.asarray(xyz, dtype=np.float64)
            if self.gaps:
                arrays["gap:t"] = np.array([g[0] for g in self.gaps], dtype=np.int64)
                arrays["gap:s"] = np.array([g[1] for g in self.gaps], dtype=np.float64)
                arrays["gap:r"] = [g[2] for g in self.gaps]
            self.blob = codec.pack(arrays)
        return self.blob

    @classmethod
    def unpack(
        cls, device_id: str, session_id: str, message_id: int, received_ns: int, blob: bytes
    ) -> PhoneBatch:
        """A stored batch: its sensors and the logger's gaps."""
        arrays = codec.unpack(blob)
        sensors = {k[2:]: (arrays[k], arrays["v:" + k[2:]]) for k in arrays if k.startswith("t:")}
        gaps = (
            [
                (int(t), float(sec), str(r))
                for t, sec, r in zip(arrays["gap:t"], arrays["gap:s"], arrays["gap:r"], strict=True)
            ]
            if "gap:t" in arrays
            else []
        )
        return cls(device_id, session_id, message_id, received_ns, sensors, gaps=gaps)


@dataclass
class UwbBatch:
    """One tag's part of one UWB master message, validated and time-ordered."""

    tag_id: str
    received_ns: int
    source: str = "master"
    message_id: str | None = None
    fixes: UwbFixes | None = None
    ranges: UwbRanges | None = None
    #: the stored form (:meth:`pack`), kept once made: an ingest process makes it, not the store's writer
    blob: bytes | None = field(default=None, repr=False, compare=False)
    _t_range: tuple[int | None, int | None] | None = field(
        default=None, init=False, repr=False, compare=False
    )

    @property
    def n_fixes(self) -> int:
        return 0 if self.fixes is None else len(self.fixes)

    @property
    def n_ranges(self) -> int:
        return 0 if self.ranges is None else len(self.ranges)

    def t_range(self) -> tuple[int | None, int | None]:
        """First and last time (ns) of the fixes and ranges (each time-ordered; None, None without
        any), computed once."""
        if self._t_range is None:
            ts = [a.t_ns for a in (self.fixes, self.ranges) if a is not None and len(a)]
            self._t_range = (int(min(t[0] for t in ts)), int(max(t[-1] for t in ts))) if ts else (None, None)
        return self._t_range

    def pack(self) -> bytes:
        """The stored form of the fixes and ranges (made once, then kept in ``blob``)."""
        if self.blob is None:
            arrays: dict[str, Any] = {}
            if self.fixes is not None and len(self.fixes):
                f = self.fixes
                arrays.update({"tf": f.t_ns, "fx": f.x, "fy": f.y, "fz": f.z, "fq": f.quality})
            if self.ranges is not None and len(self.ranges):
                r = self.ranges
                arrays.update({"tr": r.t_ns, "ra": list(r.anchor), "rm": r.range_m})
            self.blob = codec.pack(arrays)
        return self.blob

    @classmethod
    def unpack(cls, tag_id: str, received_ns: int, blob: bytes) -> UwbBatch:
        a = codec.unpack(blob)
        fixes = UwbFixes(a["tf"], a["fx"], a["fy"], a["fz"], a["fq"]) if "tf" in a else None
        ranges = UwbRanges(a["tr"], tuple(a["ra"]), a["rm"]) if "tr" in a else None
        return cls(tag_id=tag_id, received_ns=received_ns, fixes=fixes, ranges=ranges)


def merge_uwb(batches: list[UwbBatch]) -> tuple[UwbFixes | None, UwbRanges | None]:
    """Concatenate UWB batches into one time-ordered UwbFixes and one UwbRanges (None when empty)."""
    fx = [b.fixes for b in batches if b.fixes is not None and len(b.fixes)]
    rg = [b.ranges for b in batches if b.ranges is not None and len(b.ranges)]
    fixes = ranges = None
    if fx:
        t = np.concatenate([f.t_ns for f in fx])
        o = np.argsort(t, kind="stable")
        fixes = UwbFixes(
            t[o], *(np.concatenate([getattr(f, k) for f in fx])[o] for k in ("x", "y", "z", "quality"))
        )
    if rg:
        t = np.concatenate([r.t_ns for r in rg])
        o = np.argsort(t, kind="stable")
        anchors = [a for r in rg for a in r.anchor]
        ranges = UwbRanges(t[o], tuple(anchors[i] for i in o), np.concatenate([r.range_m for r in rg])[o])
    return fixes, ranges

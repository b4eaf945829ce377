"""Compact binary form of a bundle of numpy arrays (and short string lists), for SQLite blobs.

Layout: zlib( u32 header length | JSON header | raw little-endian array bytes ... ). Integer time
arrays (keys starting with ``t``) are delta-encoded before compression: phone samples arrive at a
near-constant rate, so their deltas compress to a few bytes per sample. Decoding gives back exactly
the arrays that were packed (bit for bit).
"""

from __future__ import annotations

import json
import struct
import zlib
from typing import Any

import numpy as np

#: zlib level: 1 is ~5x faster than the default and loses little on this kind of data.
ZLIB_LEVEL = 1
_LEN = struct.Struct("<I")


def pack(arrays: dict[str, Any]) -> bytes:
    """Pack ``{name: ndarray | list[str]}``. Arrays keep dtype and shape; lists become JSON."""
    header: list[list[Any]] = []
    parts: list[bytes] = []
    for name, value in arrays.items():
        if isinstance(value, (list, tuple)):
            header.append([name, "json", [str(v) for v in value]])
            continue
        a = np.ascontiguousarray(value)
        delta = bool(name.startswith("t") and a.dtype.kind == "i" and a.ndim == 1 and len(a) > 0)
        if delta:
            a = np.diff(a, prepend=np.zeros(1, dtype=a.dtype))
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        header.append([name, a.dtype.str, list(a.shape), delta])
        parts.append(a.tobytes())
    head = json.dumps(header, separators=(",", ":")).encode()
    return zlib.compress(_LEN.pack(len(head)) + head + b"".join(parts), ZLIB_LEVEL)


def unpack(blob: bytes) -> dict[str, Any]:
    """Inverse of :func:`pack`."""
    raw = zlib.decompress(blob)
    (n,) = _LEN.unpack_from(raw, 0)
    header = json.loads(raw[_LEN.size : _LEN.size + n])
    pos = _LEN.size + n
    out: dict[str, Any] = {}
    for entry in header:
        name, dtype = entry[0], entry[1]
        if dtype == "json":
            out[name] = list(entry[2])
            continue
        shape, delta = tuple(entry[2]), entry[3]
        dt = np.dtype(dtype)
        count = int(np.prod(shape)) if shape else 1
        a = np.frombuffer(raw, dtype=dt, count=count, offset=pos).reshape(shape)
        pos += count * dt.itemsize
        out[name] = np.cumsum(a, dtype=dt) if delta else a.copy()
    return out

"""Compact binary form of a bundle of numpy arrays (and short string lists), for SQLite blobs.

Layout: zlib( u32 header length | JSON header | raw little-endian array bytes ... ). Integer time
arrays (keys starting with ``t``) are delta-encoded before compression: phone samples arrive at a
near-constant rate, so their deltas compress to a few bytes per sample. Decoding gives back exactly
the arrays that were packed (bit for bit).
"""

from __future__ import annotations

import struct
import sys
import zlib
from typing import Any

import numpy as np
import orjson

#: zlib level: 1 is ~5x faster than the default and loses little on this kind of data.
ZLIB_LEVEL = 1
_LEN = struct.Struct("<I")
_LITTLE = sys.byteorder == "little"


def pack(arrays: dict[str, Any]) -> bytes:
    """Pack ``{name: ndarray | list[str]}``. Arrays keep dtype and shape; lists become JSON.

    Written for small bundles (a UWB tag's part of one message holds one or two fixes): no copy
    of an array already contiguous and little-endian, the deltas in place of ``np.diff``'s
    concatenation, the header by orjson (the same JSON as ``json.dumps`` of ASCII names)."""
    header: list[list[Any]] = []
    parts: list[bytes] = []
    for name, value in arrays.items():
        if isinstance(value, (list, tuple)):
            header.append([name, "json", [str(v) for v in value]])
            continue
        a = (
            value
            if isinstance(value, np.ndarray) and value.flags.c_contiguous
            else np.ascontiguousarray(value)
        )
        delta = a.ndim == 1 and len(a) > 1 and a.dtype.kind == "i" and name.startswith("t")
        if delta:
            d = np.empty_like(a)
            d[0] = a[0]
            np.subtract(a[1:], a[:-1], out=d[1:])
            a = d
        if a.dtype.byteorder == ">" or (a.dtype.byteorder == "=" and not _LITTLE):
            a = a.astype(a.dtype.newbyteorder("<"))
        header.append([name, a.dtype.str, list(a.shape), delta])
        parts.append(a.tobytes())
    head = orjson.dumps(header)
    return zlib.compress(_LEN.pack(len(head)) + head + b"".join(parts), ZLIB_LEVEL)


def unpack(blob: bytes) -> dict[str, Any]:
    """Inverse of :func:`pack` (the store reads a UWB tag's fix or two per row: no numpy call
    that costs more than the data)."""
    raw = zlib.decompress(blob)
    (n,) = _LEN.unpack_from(raw, 0)
    header = orjson.loads(raw[_LEN.size : _LEN.size + n])
    pos = _LEN.size + n
    out: dict[str, Any] = {}
    for entry in header:
        name, dtype = entry[0], entry[1]
        if dtype == "json":
            out[name] = list(entry[2])
            continue
        shape, delta = entry[2], entry[3]
        dt = _DTYPES.get(dtype)
        if dt is None:
            dt = _DTYPES.setdefault(dtype, np.dtype(dtype))
        count = 1
        for d in shape:
            count *= d
        a = np.frombuffer(raw, dtype=dt, count=count, offset=pos)
        if len(shape) != 1:
            a = a.reshape(shape)
        pos += count * dt.itemsize
        out[name] = np.cumsum(a, dtype=dt) if delta and count > 1 else a.copy()
    return out


#: Header dtype strings already met (np.dtype of a string costs microseconds).
_DTYPES: dict[str, np.dtype[Any]] = {}

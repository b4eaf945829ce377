"""Small helpers shared by test files and scripts/: a free TCP port, a synthetic walking signal.

No dependency beyond numpy and the standard library, so scripts/ can import it too (they put tests/
on ``sys.path``).
"""

from __future__ import annotations

import socket

import numpy as np


def free_port() -> int:
    """A TCP port nobody listens on right now (127.0.0.1)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def walk_signal(rate=80.0, freq=1.8, seconds=20.0, amp=2.5, seed=0):
    """A walk's vertical acceleration: (N,) int64 ns from 0 and (N,) m/s² about zero, ``freq`` steps/s
    at ``rate`` Hz, amplitude ``amp`` m/s², white noise 0.1 m/s² (``seed``)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * rate)
    t = (np.arange(n) / rate * 1e9).astype(np.int64)
    ph = 2 * np.pi * freq * np.arange(n) / rate
    a = amp * (np.sin(ph) + 0.3 * np.sin(2 * ph + 0.5)) + rng.normal(0, 0.1, n)
    return t, a

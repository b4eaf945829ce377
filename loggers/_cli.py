"""Command-line helpers shared by the loggers' commands (``replay``, ``uwb-bridge``)."""

from __future__ import annotations

import argparse


def parse_speed(s: str) -> float | None:
    """``--speed``: a positive factor (1 = real time, N = N times faster) or 'max' (None: no pacing)."""
    if s == "max":
        return None
    try:
        v = float(s)
    except ValueError:
        v = 0.0
    if not v > 0:
        raise argparse.ArgumentTypeError("--speed must be a positive number or 'max'")
    return v

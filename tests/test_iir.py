"""The front end's IIR filters (tracker/iir.py) are scipy.signal's, without importing it."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import butter, group_delay, lfilter, lfilter_zi

from tracker import iir


@pytest.mark.parametrize("wn", [0.02, 0.06, 0.3, 0.8])
def test_butterworth_coefficients_equal_scipy_butter(wn):
    b, a = butter(2, wn)
    b2, a2 = iir.butter2_lowpass(wn)
    assert np.allclose(b2, b, rtol=1e-12, atol=1e-15)
    assert np.allclose(a2, a, rtol=1e-12, atol=1e-15)


def test_group_delay_and_initial_state_equal_scipy():
    b, a = butter(2, 3.0 / 50.0)
    _, gd = group_delay((b, a), w=[1.5], fs=100.0)
    assert abs(iir.group_delay_at(b, a, 1.5, 100.0) - gd[0]) < 1e-9
    assert np.allclose(iir.biquad_zi(b, a), lfilter_zi(b, a), rtol=1e-12)


def test_biquad_gives_lfilter_output_and_state_in_any_chunking():
    b, a = butter(2, 0.06)
    x = np.random.default_rng(3).normal(size=2000)
    y_ref, z_ref = lfilter(b, a, x, zi=lfilter_zi(b, a) * x[0])
    z = iir.biquad_zi(b, a) * x[0]
    parts = []
    for lo, hi in [(0, 7), (7, 700), (700, 2000)]:
        y, z = iir.biquad(b, a, x[lo:hi], z)
        parts.append(y)
    assert np.allclose(np.concatenate(parts), y_ref, rtol=0, atol=1e-12)
    assert np.allclose(z, z_ref, atol=1e-12)


def test_first_order_low_pass_gives_lfilter_output_per_column():
    alpha = 0.03
    x = np.random.default_rng(4).normal(size=(500, 3))
    zi = (1 - alpha) * x[0][None, :]
    y_ref, z_ref = lfilter([alpha], [1.0, alpha - 1.0], x, axis=0, zi=zi)
    y, z = iir.first_order(alpha, x, zi)
    assert y.shape == x.shape and z.shape == (1, 3)
    assert np.allclose(y, y_ref, rtol=0, atol=1e-12)
    assert np.allclose(z, z_ref, atol=1e-12)


def test_importing_the_tracker_does_not_import_scipy_signal():
    code = "import sys, tracker.person, server.cli.track; print('scipy.signal' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"

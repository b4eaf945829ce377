"""Frames: the vertical and the horizontal plane for any phone mounting."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from tracker.frames import (
    GravityLowPass,
    horizontal_basis,
    mean,
    project_horizontal,
    reference_axis,
    stack_columns,
    total_from_split,
    unit_rows,
    vertical,
)


def _mount(seed: int) -> np.ndarray:
    return Rotation.random(random_state=seed).as_matrix()  # world -> phone


def test_gravity_low_pass_finds_up_for_any_mounting():
    for seed in range(5):
        R = _mount(seed)
        up_phone = R @ np.array([0.0, 0.0, 1.0])
        rng = np.random.default_rng(seed)
        acc = np.tile(9.81 * up_phone, (400, 1)) + rng.normal(0, 0.1, (400, 3))
        lp = GravityLowPass(1.5, 80.0)
        up = unit_rows(lp(acc))
        assert np.degrees(np.arccos(np.clip(up[-1] @ up_phone, -1, 1))) < 1.0


def test_vertical_angular_rate_is_the_yaw_rate_whatever_the_mounting():
    for seed in range(5):
        R = _mount(seed)
        up_phone = R @ np.array([0.0, 0.0, 1.0])
        omega_world = np.array([[0.0, 0.0, 0.7]])  # turning left at 0.7 rad/s
        omega_phone = (R @ omega_world.T).T
        assert abs(vertical(omega_phone, up_phone[None, :])[0] - 0.7) < 1e-12


def test_horizontal_basis_is_right_handed_and_turns_against_the_phone():
    R = _mount(3)
    up = R @ np.array([0.0, 0.0, 1.0])
    axis = reference_axis(up)
    e1, e2 = horizontal_basis(up[None, :], axis)
    assert abs(np.cross(e1[0], e2[0]) @ up - 1.0) < 1e-12
    # A field fixed in the world; the phone turns by +30° about up: its 2-D angle turns by −30°.
    h_world = np.array([20.0, 0.0, -40.0])
    a0 = project_horizontal((R @ h_world)[None, :], up[None, :], axis)[0]
    turn = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    R2 = R @ turn.T  # phone rotated by +30° about the world vertical
    up2 = R2 @ np.array([0.0, 0.0, 1.0])
    a1 = project_horizontal((R2 @ h_world)[None, :], up2[None, :], axis)[0]
    d = np.degrees(np.arctan2(a1[1], a1[0]) - np.arctan2(a0[1], a0[0]))
    assert abs((d + 180) % 360 - 180 + 30) < 1e-6


def test_split_streams_add_up_to_the_total():
    t = np.arange(10, dtype=np.int64) * 12_500_000
    lin = np.random.default_rng(0).normal(0, 1, (10, 3))
    grav = np.tile([0.0, 9.81, 0.0], (10, 1))
    assert np.allclose(total_from_split(t, lin, t, grav), lin + grav)


def test_mean_and_stack_columns_give_numpys_numbers_to_the_bit() -> None:
    rng = np.random.default_rng(11)
    for n in (1, 7, 78, 300):
        x = rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-3, 4, size=3)
        assert mean(x).tobytes() == np.mean(x, axis=0).tobytes()
        assert mean(x[:, 1]) == np.mean(x[:, 1])
        cols = [x[:, 0] * 2.0, x[:, 1], x[:, 2] - 1.0]
        assert stack_columns(*cols).tobytes() == np.stack(cols, axis=1).tobytes()

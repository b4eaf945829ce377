"""Helpers for tests in a real browser: headless Chromium through Playwright, and
reading a live-map screenshot (where a GF point lands on screen, which pixels have which colour).

Chromium is Debian's (/usr/bin/chromium), run headless with software WebGL; Playwright drives it
with ``executable_path`` (its own browser download is not used).
"""

from __future__ import annotations

import contextlib
import math
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking"]
VIEWPORT = {"width": 1280, "height": 800}
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"


def have_chromium() -> bool:
    """True when Chromium and Playwright are both there."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return False
    return Path(CHROMIUM).exists() or shutil.which("chromium") is not None


@contextlib.contextmanager
def browser_page() -> Iterator[Any]:
    """A Playwright page in headless Chromium, viewport :data:`VIEWPORT`."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_page(viewport=VIEWPORT)
            yield page
        finally:
            browser.close()


def dismiss_viser_toasts(page: Any) -> int:
    """Close viser's notifications (the "software WebGL" one covers the top-left of the scene);
    returns how many close buttons were clicked."""
    return int(
        page.evaluate(
            "() => { const b = document.querySelectorAll('.mantine-Notification-closeButton');"
            " b.forEach((e) => e.click()); return b.length; }"
        )
    )


def screenshot(page: Any, name: str) -> NDArray[np.uint8]:
    """Save ``artifacts/<name>.png`` and return its (H, W, 3) pixels."""
    from PIL import Image

    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(path))
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8)


def project(
    p: tuple[float, float, float],
    position: tuple[float, float, float],
    look_at: tuple[float, float, float],
    fov_rad: float,
    width: int,
    height: int,
    up: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> tuple[float, float]:
    """Pixel (u right, v down) where the GF point ``p`` appears for a pinhole camera at ``position``
    looking at ``look_at`` with vertical field of view ``fov_rad`` (three.js conventions)."""
    pos = np.asarray(position, dtype=float)
    fwd = np.asarray(look_at, dtype=float) - pos
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(up, dtype=float))
    right /= np.linalg.norm(right)
    true_up = np.cross(right, fwd)
    d = np.asarray(p, dtype=float) - pos
    depth = float(d @ fwd)
    f = 0.5 * height / math.tan(0.5 * fov_rad)
    return 0.5 * width + f * float(d @ right) / depth, 0.5 * height - f * float(d @ true_up) / depth


def color_mask(img: NDArray[np.uint8], colors: list[tuple[int, int, int]], tol: int) -> NDArray[np.bool_]:
    """Pixels whose every channel is within ``tol`` of one of ``colors``."""
    a = img.astype(np.int16)
    mask = np.zeros(img.shape[:2], dtype=bool)
    for c in colors:
        mask |= np.all(np.abs(a - np.asarray(c, dtype=np.int16)) <= tol, axis=2)
    return mask


def blob_near(mask: NDArray[np.bool_], u: float, v: float, radius: float) -> tuple[int, float, float]:
    """(count, mean u, mean v) of mask pixels within ``radius`` px of (u, v); (0, nan, nan) if none."""
    h, w = mask.shape
    u0, u1 = max(int(u - radius), 0), min(int(u + radius) + 1, w)
    v0, v1 = max(int(v - radius), 0), min(int(v + radius) + 1, h)
    if u0 >= u1 or v0 >= v1:
        return 0, float("nan"), float("nan")
    vv, uu = np.nonzero(mask[v0:v1, u0:u1])
    uu, vv = uu + u0, vv + v0
    keep = (uu - u) ** 2 + (vv - v) ** 2 <= radius**2
    if not keep.any():
        return 0, float("nan"), float("nan")
    return int(keep.sum()), float(uu[keep].mean()), float(vv[keep].mean())

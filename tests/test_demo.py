"""``humantrack demo`` end to end in a real browser: the demo runs as its own process (real uvicorn,
real SQLite file, simulated workers posting through HTTP); headless Chromium opens the live map and
the overview page. Checks: anchors and persons are drawn where the API says they are (pixel colours
at the projected positions), a walking person moves between two screenshots, the page lists the
workers, and Ctrl-C stops everything with every message acknowledged.

Screenshots are kept in ./artifacts/ (the live map one also as docs/img/livemap.png).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from browser import (
    ARTIFACTS,
    VIEWPORT,
    blob_near,
    browser_page,
    color_mask,
    dismiss_viser_toasts,
    have_chromium,
    project,
    screenshot,
)
from helpers import free_port

from loggers.sim import warehouse_site
from web.livemap import ANCHOR_COLOR, PERSON_PALETTE, LiveMapSettings, site_extent, top_view_camera

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium and playwright"),
]
ROOT = Path(__file__).resolve().parents[1]
PERSONS = 3
#: Rendered colours stay this close (per channel) to the palette on lit top faces.
PERSON_TOL = 45
ANCHOR_TOL = 70
#: Search radius (px) around a projected position: rendering and API lag a frame or two behind.
RADIUS_PX = 28


def _wait_line(proc: subprocess.Popen[str], pattern: str, timeout: float, seen: list[str]) -> None:
    end = time.monotonic() + timeout
    assert proc.stdout is not None
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line:
            if proc.poll() is not None:
                raise AssertionError("demo exited early:\n" + "".join(seen))
            continue
        seen.append(line)
        if re.search(pattern, line):
            return
    raise AssertionError(f"no line matching {pattern!r} in {timeout} s:\n" + "".join(seen))


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Any:
    data = tmp_path_factory.mktemp("demo")
    port, map_port = free_port(), free_port()
    cmd = [sys.executable, "-m", "server.cli", "demo", "--persons", str(PERSONS), "--port", str(port),
           "--map-port", str(map_port), "--data", str(data), "--duration", "170"]  # fmt: skip
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    seen: list[str] = []
    try:
        _wait_line(proc, r"Ctrl-C stops it", 120.0, seen)
        read = (data / "read_token").read_text().strip()
        m = re.search(r"live map +: (\S+)", "".join(seen))
        assert m is not None, seen
        info = {"proc": proc, "port": port, "map_port": map_port, "read": read, "data": data, "out": seen,
                "map_url": m.group(1)}  # fmt: skip
        api = httpx.Client(base_url=f"http://127.0.0.1:{port}", params={"token": read}, timeout=10.0)
        info["api"] = api
        # wait until every worker has a tracked position
        end = time.monotonic() + 90.0
        while time.monotonic() < end:
            ps = api.get("/api/v1/persons").json()
            if len(ps) == PERSONS and all(p["pose"] for p in ps):
                break
            time.sleep(0.5)
        else:
            raise AssertionError(f"workers not tracked in time: {ps}")
        yield info
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()


def _camera() -> tuple[Any, Any, float]:
    s = LiveMapSettings()
    w, h = VIEWPORT["width"], VIEWPORT["height"]
    pos, look, _ = top_view_camera(
        site_extent(warehouse_site()), s.top_view_fov_rad, w / h, s.view_margin_m, s.panel_width_px / w
    )
    return pos, look, s.top_view_fov_rad


def _px(x: float, y: float, z: float) -> tuple[float, float]:
    pos, look, fov = _camera()
    return project((x, y, z), pos, look, fov, VIEWPORT["width"], VIEWPORT["height"])


#: A marker is ~40 px across, but its shaded half falls outside the colour tolerance in software
#: WebGL (24 px of the lit half seen at times): 15 px of a person colour, where nothing else on
#: the floor has that colour, is a marker. (The first screenshot is retaken, within its deadline,
#: until every worker is drawn: a CI run caught one marker half-rendered, 11 px.)
MIN_PERSON_PX = 15


def _drawn_between(
    mask: np.ndarray, a: tuple[float, float], b: tuple[float, float]
) -> tuple[int, float, float, tuple[float, float]]:
    """The person-coloured blob best matching a position between ``a`` (API, just before the
    screenshot) and ``b`` (just after): taking a screenshot with software WebGL takes a while.
    The segment is extended back by half its length: the map draws what it was last sent, which on
    a slow machine can be a push behind the API (a worker at 1.5 m/s drawn 0.9 m back was seen).
    Returns (pixels, centroid u, centroid v, the projected point it was found at)."""
    h = LiveMapSettings().body_height_m
    best = (0, float("nan"), float("nan"), _px(a[0], a[1], h))
    for f in np.linspace(-0.5, 1.0, 10):
        uv = _px(a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), h)
        n, cu, cv = blob_near(mask, uv[0], uv[1], RADIUS_PX)
        if n > best[0]:
            best = (n, cu, cv, uv)
    return best


def _positions(api: httpx.Client) -> dict[str, tuple[float, float]]:
    """Where the map draws each worker: the filter's latest position (not the last step's pose)."""
    return {p["name"]: (p["position"]["x"], p["position"]["y"]) for p in api.get("/api/v1/persons").json()}


def _anchors_drawn(img: np.ndarray) -> tuple[int, list[str]]:
    """(anchors checked, ids of those not drawn): amber pillar tops where the site puts them."""
    s = LiveMapSettings()
    amber = color_mask(img, [ANCHOR_COLOR], ANCHOR_TOL)
    checked, missing = 0, []
    for a in warehouse_site().anchors:
        u, v = _px(a.x, a.y, max(a.z, s.anchor_height_m))
        if not (8 < u < VIEWPORT["width"] - s.panel_width_px - 10 and 8 < v < VIEWPORT["height"] - 8):
            continue  # under the GUI panel or cut by the window edge
        checked += 1
        if blob_near(amber, u, v, 14)[0] < 4:
            missing.append(f"{a.id} at ({u:.0f}, {v:.0f})")
    return checked, missing


def test_live_map_draws_anchors_and_persons_and_a_walker_moves(demo: dict[str, Any]) -> None:
    with browser_page() as page:
        assert demo["map_url"] == f"http://127.0.0.1:{demo['port']}/map/?token={demo['read']}"
        page.goto(demo["map_url"])
        # the GUI's persons list is DOM: wait until it names every worker
        page.get_by_text("Ada", exact=True).first.wait_for(timeout=60_000)
        page.get_by_text("Chiara", exact=True).first.wait_for(timeout=30_000)
        dismiss_viser_toasts(page)
        end = time.monotonic() + 40.0  # software WebGL on a busy machine: wait for the framed scene
        while True:
            before1 = _positions(demo["api"])
            img1 = screenshot(page, "livemap_1")
            pos1 = _positions(demo["api"])
            checked, missing = _anchors_drawn(img1)
            people = color_mask(img1, list(PERSON_PALETTE), PERSON_TOL)
            unseen = [n for n in pos1 if _drawn_between(people, before1[n], pos1[n])[0] < MIN_PERSON_PX]
            if (not missing and not unseen) or time.monotonic() > end:
                break
            time.sleep(1.0)
        time.sleep(4.0)
        before2 = _positions(demo["api"])
        img2 = screenshot(page, "livemap_2")
        pos2 = _positions(demo["api"])
        time.sleep(12.0)  # labels stream in slowly with software WebGL; the README picture has them
        dismiss_viser_toasts(page)
        time.sleep(1.0)
        screenshot(page, "livemap")

    (ROOT / "docs" / "img").mkdir(parents=True, exist_ok=True)
    shutil.copyfile(ARTIFACTS / "livemap.png", ROOT / "docs" / "img" / "livemap.png")

    assert checked >= 6 and not missing, f"anchors not drawn: {missing}"
    assert color_mask(img1, [ANCHOR_COLOR], ANCHOR_TOL).sum() < 5000  # and nothing else is amber

    # persons: a blob of a person colour at each worker's projected position, in both screenshots
    people = color_mask(img1, list(PERSON_PALETTE), PERSON_TOL)
    people2 = color_mask(img2, list(PERSON_PALETTE), PERSON_TOL)
    moved = []
    min_px = MIN_PERSON_PX
    for name in pos1:
        n, cu, cv, (u, v) = _drawn_between(people, before1[name], pos1[name])
        assert n >= min_px, f"{name} not drawn near ({u:.0f}, {v:.0f}) in the first screenshot ({n} px)"
        n2, cu2, cv2, (u2, v2) = _drawn_between(people2, before2[name], pos2[name])
        assert n2 >= min_px, f"{name} not drawn near ({u2:.0f}, {v2:.0f}) in the second screenshot ({n2} px)"
        if math.hypot(u2 - u, v2 - v) > 20:  # this worker walked: the drawn marker moved the same way
            drawn = np.array([cu2 - cu, cv2 - cv])
            expected = np.array([u2 - u, v2 - v])
            assert float(drawn @ expected) > 0.5 * float(expected @ expected), (name, drawn, expected)
            moved.append(name)
    assert moved, f"nobody walked between the screenshots: {pos1} {pos2}"


def test_overview_page_lists_the_workers_and_links_the_live_map(demo: dict[str, Any]) -> None:
    with browser_page() as page:
        page.goto(f"http://127.0.0.1:{demo['port']}/?token={demo['read']}")
        rows = page.locator("#persons tr[data-person]")
        assert rows.count() == PERSONS
        names = sorted(rows.nth(i).locator("td").first.inner_text() for i in range(PERSONS))
        assert names == ["Ada", "Bruno", "Chiara"]
        assert page.locator("#sessions tr[data-session]").count() >= PERSONS
        href = page.locator("#live-map").get_attribute("href")
        assert href == f"/map/?token={demo['read']}"
        first = page.locator("#sessions tr[data-session] a", has_text="fused csv").first
        csv = demo["api"].get(first.get_attribute("href")).text
        assert csv.startswith("time_ns,x,y") and len(csv.splitlines()) > 1
        screenshot(page, "index_page")


def test_ctrl_c_stops_the_demo_with_every_message_acknowledged(demo: dict[str, Any]) -> None:
    proc = demo["proc"]
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    text = "".join(demo["out"]) + out
    assert proc.returncode == 0, text
    m = re.search(r"(\d+) messages sent, (\d+) acknowledged, (\d+) failed", text)
    assert m is not None, text
    sent, acked, failed = map(int, m.groups())
    assert sent > 100 and acked == sent and failed == 0

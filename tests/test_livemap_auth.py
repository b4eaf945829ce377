"""The live map behind the read token (issue 12, item 3), as a user reaches it: ``humantrack serve``
in its own process (real uvicorn, real SQLite, the viser map on an internal 127.0.0.1 port), plain
HTTP and WebSocket clients, and headless Chromium. Without the token: 401 or 403 and no scene data;
with the token in the URL that ``serve`` prints, the map draws the site's anchors.
"""

from __future__ import annotations

import asyncio
import json
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import websockets
from browser import browser_page, color_mask, dismiss_viser_toasts, have_chromium, screenshot
from helpers import free_port

from web.livemap import ANCHOR_COLOR

ROOT = Path(__file__).resolve().parents[1]
SITE = json.loads((ROOT / "tests" / "fixtures" / "site.json").read_text())
WRITE, READ = "map-write-tok", "map-read-tok"
#: Rendered anchor colours stay this close (per channel) to the palette (as in test_demo.py).
ANCHOR_TOL = 70


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    folder = tmp_path_factory.mktemp("mapauth")
    port, map_port = free_port(), free_port()
    cmd = [sys.executable, "-m", "server.cli", "serve", "--db", str(folder / "h.db"), "--port", str(port),
           "--map-port", str(map_port), "--token", WRITE, "--read-token", READ]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    try:
        assert proc.stdout is not None
        end = time.monotonic() + 60.0
        while time.monotonic() < end:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                raise AssertionError("serve exited:\n" + "".join(lines))
            lines.append(line)
            m = re.search(r"live map on (\S+)", line)
            if m:
                break
        else:
            raise AssertionError("no live map URL printed:\n" + "".join(lines))
        base = f"http://127.0.0.1:{port}"
        r = httpx.put(base + "/api/v1/site", json=SITE, headers={"Authorization": f"Bearer {WRITE}"})
        assert r.status_code in (200, 201), r.text
        yield {"base": base, "url": m.group(1), "map_port": map_port, "port": port}
    finally:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()


def test_serve_prints_a_map_url_that_carries_the_read_token(served: dict[str, Any]) -> None:
    assert served["url"] == f"{served['base']}/map/?token={READ}"


def test_map_page_without_the_token_is_refused_and_holds_no_viser_client(served: dict[str, Any]) -> None:
    for url in (served["base"] + "/map/", served["base"] + "/map/?token=wrong"):
        r = httpx.get(url)
        assert r.status_code == 401, (url, r.status_code)
        assert "viser" not in r.text.lower() and r.json()["detail"].startswith("the live map needs")


def _ws_status(url: str, headers: dict[str, str]) -> int | str:
    """The HTTP status a WebSocket upgrade gets (101: accepted, then the first message's size)."""

    async def go() -> int | str:
        try:
            async with websockets.connect(url, subprotocols=["viser-v1"], additional_headers=headers):  # type: ignore[list-item]
                return 101
        except websockets.InvalidStatus as e:
            return e.response.status_code

    return asyncio.run(go())


def test_map_websocket_without_the_token_is_refused(served: dict[str, Any]) -> None:
    ws = served["base"].replace("http://", "ws://") + "/map"
    assert _ws_status(ws, {}) == 403
    assert _ws_status(ws, {"Cookie": "humantrack_map_token=wrong"}) == 403
    assert _ws_status(ws, {"Cookie": f"humantrack_map_token={READ}"}) == 101


def test_viser_itself_listens_on_the_loopback_address_only(served: dict[str, Any]) -> None:
    import socket

    with socket.socket() as s:  # the internal port is taken on 127.0.0.1 ...
        with pytest.raises(OSError):
            s.bind(("127.0.0.1", served["map_port"]))
    addrs = {a[4][0] for a in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)} - {"127.0.0.1"}
    for addr in addrs:  # ... and answers on no other address of this machine
        with socket.socket() as s:
            s.settimeout(1.0)
            assert s.connect_ex((addr, served["map_port"])) != 0, addr


@pytest.mark.browser
@pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium and playwright")
def test_chromium_gets_401_without_the_token_and_the_drawn_map_with_it(served: dict[str, Any]) -> None:
    with browser_page() as page:
        r = page.goto(served["base"] + "/map/")
        assert r is not None and r.status == 401
        assert page.locator("canvas").count() == 0
        r = page.goto(served["url"])
        assert r is not None and r.status == 200
        page.get_by_text("humantrack live map").first.wait_for(timeout=60_000)
        page.get_by_text("No persons on the map.").first.wait_for(timeout=30_000)
        dismiss_viser_toasts(page)
        end = time.monotonic() + 40.0  # software WebGL on a busy machine: wait for the scene
        while True:
            amber = int(color_mask(screenshot(page, "livemap_auth"), [ANCHOR_COLOR], ANCHOR_TOL).sum())
            if amber > 20 or time.monotonic() > end:
                break
            time.sleep(1.0)
        assert amber > 20, f"no anchors drawn ({amber} amber px)"
        # the token travelled to the WebSocket as an HttpOnly cookie scoped to the map
        cookie = next(c for c in page.context.cookies() if c["name"] == "humantrack_map_token")
        assert cookie["value"] == READ and cookie["httpOnly"] and cookie["path"] == "/map"

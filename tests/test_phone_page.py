"""The browser phone logger (/phone) in headless Chromium against the real server.

The page is driven by synthetic DeviceMotion events dispatched in the page at 80 Hz (a phone
upright on the belt: 2 s standing, then walking at 1.8 steps/s); it must post Sensor Logger
batches that the server accepts and tracks (steps counted), and say that there is no magnetometer.
"""

from __future__ import annotations

import json
import shutil
import time

import httpx
import pytest
from served import READ, TOKEN, Server

pytestmark = pytest.mark.browser
CHROMIUM = "/usr/bin/chromium"

#: Runs in the page: 80 Hz DeviceMotion events, still for still_s, then walking for walk_s.
MOTION = """
([stillS, walkS, stepHz]) => new Promise((resolve) => {
  const t0 = performance.now(); let n = 0;
  const timer = setInterval(() => {
    const t = (performance.now() - t0) / 1000;
    if (t > stillS + walkS) { clearInterval(timer); resolve(n); return; }
    const w = t > stillS ? 1 : 0, ph = 2 * Math.PI * stepHz * (t - stillS);
    const up = w * 2.5 * Math.sin(ph), fwd = w * 0.8 * Math.sin(ph + 1.2);
    window.dispatchEvent(new DeviceMotionEvent("devicemotion", {
      acceleration: { x: 0, y: up, z: fwd },
      accelerationIncludingGravity: { x: 0.05, y: 9.81 + up, z: fwd },
      rotationRate: { alpha: w * 2 * Math.sin(ph / 2), beta: w * 3 * Math.sin(ph), gamma: 0.5 },
      interval: 12.5,
    }));
    n++;
  }, 12.5);
})
"""


@pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs /usr/bin/chromium")
def test_phone_page_posts_batches_that_the_server_accepts_and_tracks(server: Server) -> None:
    from playwright.sync_api import sync_playwright

    assert httpx.get(server.url + "/phone").status_code == 200  # the page itself needs no token
    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            headless=True,
            args=["--no-sandbox", "--disable-gpu", "--disable-background-networking"],
        )
        try:
            page = browser.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"{server.url}/phone?token={TOKEN}&api=devicemotion&device=web-test")
            assert page.evaluate("window.isSecureContext")  # 127.0.0.1 counts as secure
            page.click("#start")
            dispatched = page.evaluate(MOTION, [2.0, 10.0, 1.8])
            page.click("#stop")
            deadline = time.monotonic() + 20
            while page.evaluate("window.humantrack.state.pending.length") and time.monotonic() < deadline:
                time.sleep(0.2)
            time.sleep(0.5)  # one more display refresh (every 0.25 s)
            state = page.evaluate(
                "(() => { const s = window.humantrack.state; return {acked: s.acked, pending: s.pending.length,"
                " counts: s.counts, err: s.lastError, source: s.source, session: s.sessionId,"
                " rates: s.rates}; })()"
            )
            mag_text = page.inner_text("#mag")
            acked_shown = page.inner_text("#acked")
        finally:
            browser.close()
    assert not errors
    assert state["source"] == "devicemotion" and state["err"] == "" and state["pending"] == 0
    assert dispatched > 500  # ~80 Hz for 12 s, whatever the timer managed
    assert state["counts"]["totalacceleration"] == state["counts"]["gyroscope"] == dispatched
    assert 40 <= state["rates"]["gyroscope"] <= 100
    assert state["acked"] >= 30 and acked_shown == str(state["acked"])
    assert "No magnetometer" in mag_text
    headers = {"Authorization": f"Bearer {READ}"}
    (session,) = [
        s
        for s in httpx.get(server.url + "/api/v1/sessions", headers=headers).json()
        if s["device_id"] == "web-test"
    ]
    assert session["id"] == state["session"]
    assert session["n_messages"] == state["acked"]
    assert session["n_samples"] == 3 * dispatched  # totalacceleration, accelerometer, gyroscope
    deadline = time.monotonic() + 15
    steps = 0
    while time.monotonic() < deadline:
        (person,) = [q for q in server.get("/api/v1/persons") if q["device_id"] == "web-test"]
        steps = person["steps"] or 0
        if steps >= 10:
            break
        time.sleep(0.5)
    # 10 s of walking at 1.8 steps/s: 18 steps; the tracker warms up on the first few.
    assert 10 <= steps <= 22, json.dumps([person, server.get(f"/api/v1/sessions/{session['id']}")])


#: Runs in the page: emulate the page being hidden (the screen locked) or shown again. A hidden page
#: gets no motion events and the browser releases its screen wake lock, as here.
SET_HIDDEN = """
(hidden) => {
  for (const [name, value] of [["visibilityState", hidden ? "hidden" : "visible"], ["hidden", hidden]]) {
    Object.defineProperty(document, name, { configurable: true, get: () => value });
  }
  const lock = window.humantrack.state.wakeLock;
  if (hidden && lock) lock.release();
  document.dispatchEvent(new Event("visibilitychange"));
}
"""


@pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs /usr/bin/chromium")
def test_phone_page_holds_a_wake_lock_and_marks_the_time_it_was_hidden_in_the_session(server: Server) -> None:
    from playwright.sync_api import sync_playwright

    hidden_s = 4.0
    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            headless=True,
            args=["--no-sandbox", "--disable-gpu", "--disable-background-networking"],
        )
        try:
            page = browser.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"{server.url}/phone?token={TOKEN}&api=devicemotion&device=web-hidden")
            assert page.evaluate("'wakeLock' in navigator")
            page.click("#start")
            page.evaluate(MOTION, [1.0, 4.0, 1.8])
            first = page.evaluate(
                "[window.humantrack.state.wakeLockState, window.humantrack.state.wakeLockRequests]"
            )
            wake_text = page.inner_text("#wake")
            page.evaluate(SET_HIDDEN, True)
            released = page.evaluate("window.humantrack.state.wakeLockState")
            time.sleep(hidden_s)  # screen off: no motion events
            page.evaluate(SET_HIDDEN, False)
            page.wait_for_function("window.humantrack.state.wakeLockState === 'held'", timeout=5000)
            hidden_text = page.inner_text("#hidden")
            page.evaluate(MOTION, [0.0, 4.0, 1.8])
            page.click("#stop")
            deadline = time.monotonic() + 20
            while page.evaluate("window.humantrack.state.pending.length") and time.monotonic() < deadline:
                time.sleep(0.2)
            state = page.evaluate(
                "(() => { const s = window.humantrack.state; return {requests: s.wakeLockRequests,"
                " gaps: s.gaps.map((g) => g.seconds), session: s.sessionId, pending: s.pending.length,"
                " err: s.lastError}; })()"
            )
        finally:
            browser.close()
    assert not errors
    assert first == ["held", 1] and "Screen kept on" in wake_text
    assert released == "released"
    assert state["requests"] == 2  # taken again when the page was shown
    assert state["pending"] == 0 and state["err"] == ""
    (gap_s,) = state["gaps"]
    assert hidden_s <= gap_s < hidden_s + 2
    assert "hidden once" in hidden_text and f"{gap_s:.1f} s" in hidden_text
    report = server.get(f"/api/v1/sessions/{state['session']}/report.json")
    (marked,) = report["data_quality"]["logger_gaps"]
    assert marked["reason"] == "page hidden" and abs(marked["seconds"] - gap_s) < 0.01
    assert (
        "page hidden"
        in httpx.get(
            f"{server.url}/api/v1/sessions/{state['session']}/report.html",
            headers={"Authorization": f"Bearer {READ}"},
            timeout=30,
        ).text
    )
    server.stop()
    from server.store import LOGGER_GAP, Store

    with Store(server.db) as store:
        events = store.session_output(state["session"]).events
    (logged,) = [e for e in events if e.event == LOGGER_GAP]
    assert abs(float(logged.value) - gap_s) < 0.01
    # The tracker saw the same hole in the samples: its own IMU gap event, where the marked gap ends.
    tracker_gaps = [e for e in events if e.event == "gap"]
    assert any(abs(e.t_ns - (logged.t_ns + gap_s * 1e9)) < 1e9 for e in tracker_gaps), tracker_gaps

// humantrack browser phone logger: motion sensors -> Sensor Logger push messages -> the server.
//
// Sources, best first: the Generic Sensor API (Accelerometer, Gyroscope, Magnetometer,
// AbsoluteOrientationSensor) where the browser gives it, else DeviceMotionEvent (no magnetometer).
// Every batch period the samples become one Sensor Logger HTTP Push message
//   {messageId, sessionId, deviceId, payload: [{name, time, values: {x, y, z}}]}
// (time in epoch ns, gyroscope in rad/s, acceleration in m/s^2, magnetometer in uT) posted to
// /api/v1/ingest/sensorlogger?token=... . Unacknowledged messages are kept (in memory and in
// localStorage) and resent with the same messageId, with exponential backoff, in order.
//
// A hidden page (screen locked, another app in front) gets no motion events. While logging the
// page holds a screen wake lock (navigator.wakeLock) and takes it again when it is shown after a
// visibilitychange; when it was hidden it says so on screen (when, how long) and sends the gap in
// its next message as a reading {name: "gap", time: START_NS, values: {seconds, reason}}, which the
// server records as a "logger_gap" event of the session (the report lists them).
//
// Page address options: ?token=T (required by the server), &device=ID, &period=0.25 (s),
// &rate=80 (Hz asked of the Generic Sensor API), &api=auto|generic|devicemotion,
// &flip=1 (negate acceleration, for browsers that report it with the opposite sign).
"use strict";

(() => {
  const params = new URLSearchParams(location.search);
  const ROUTE = "/api/v1/ingest/sensorlogger";
  const TOKEN = params.get("token") || "";
  const PERIOD_S = Math.max(0.05, parseFloat(params.get("period") || "0.25"));
  const RATE_HZ = Math.max(1, parseFloat(params.get("rate") || "80"));
  const API = params.get("api") || "auto";
  const FLIP = params.get("flip") === "1" ? -1 : 1;
  const DEG = Math.PI / 180;
  const BACKOFF_INITIAL_S = 0.25, BACKOFF_MAX_S = 8, BACKOFF_FACTOR = 2;
  const POST_TIMEOUT_MS = 5000;
  const MAX_PENDING = 2400;          // 10 minutes of 0.25 s messages; older ones are dropped (counted)
  const GENERIC_GRACE_MS = 1500;     // Generic Sensor readings must start within this, else DeviceMotion
  const RATE_WINDOW_MS = 2000;       // sample rates are measured over this window
  const STORE_KEY = "humantrack.pending";

  const $ = (id) => document.getElementById(id);
  const state = {
    running: false, source: "none", sessionId: "", deviceId: "", messageId: 0,
    buffer: [], pending: [], sent: 0, acked: 0, retried: 0, dropped: 0, lastError: "",
    counts: {}, rateMarks: {}, rates: {}, failures: 0, sending: false, hasMag: false,
    sensors: [], genericSeen: false,
    wakeLock: null, wakeLockState: "not asked", wakeLockRequests: 0,
    hiddenAt: null, hiddenNs: "", gaps: [],
  };

  function log(text) {
    const el = $("log");
    el.textContent = `${new Date().toISOString().slice(11, 23)} ${text}\n` + el.textContent.slice(0, 4000);
  }

  // Epoch ns as a decimal string (a JS number cannot hold 19 digits exactly).
  function epochNs(highResMs) {
    const ms = performance.timeOrigin + highResMs;
    const whole = Math.floor(ms);
    const frac = Math.round((ms - whole) * 1e6);
    return frac >= 1e6 ? `${whole + 1}000000` : `${whole}${String(frac).padStart(6, "0")}`;
  }

  function add(name, t, x, y, z) {
    if (![x, y, z].every(Number.isFinite)) return;
    state.buffer.push({ name, time: t, values: { x, y, z } });
    state.counts[name] = (state.counts[name] || 0) + 1;
  }

  // ---- sources ------------------------------------------------------------------------------

  function onMotion(ev) {
    if (!state.running || state.genericSeen) return;
    if (state.source !== "devicemotion") { state.source = "devicemotion"; showSource(); }
    const t = epochNs(ev.timeStamp);
    const g = ev.accelerationIncludingGravity, a = ev.acceleration, r = ev.rotationRate;
    if (g && g.x !== null) add("totalacceleration", t, FLIP * g.x, FLIP * g.y, FLIP * g.z);
    if (a && a.x !== null) add("accelerometer", t, FLIP * a.x, FLIP * a.y, FLIP * a.z);
    // rotationRate is in deg/s: alpha about z, beta about x, gamma about y.
    if (r && r.alpha !== null) add("gyroscope", t, r.beta * DEG, r.gamma * DEG, r.alpha * DEG);
  }

  function startGeneric() {
    const made = [];
    const opts = { frequency: RATE_HZ };
    const mk = (Ctor, name, read) => {
      if (typeof Ctor !== "function") return null;
      try {
        const s = new Ctor(opts);
        s.addEventListener("reading", () => {
          if (!state.running) return;
          if (name === "totalacceleration" && !state.genericSeen) {
            state.genericSeen = true; state.source = "generic"; showSource();
          }
          if (!state.genericSeen) return;
          read(s, epochNs(s.timestamp));
        });
        s.addEventListener("error", (e) => log(`${name}: ${e.error ? e.error.name + " " + e.error.message : "error"}`));
        s.start();
        made.push(s);
        return s;
      } catch (e) {
        log(`${name}: ${e.name} ${e.message}`);
        return null;
      }
    };
    mk(window.Accelerometer, "totalacceleration", (s, t) => add("totalacceleration", t, FLIP * s.x, FLIP * s.y, FLIP * s.z));
    mk(window.Gyroscope, "gyroscope", (s, t) => add("gyroscope", t, s.x, s.y, s.z));
    const mag = mk(window.Magnetometer, "magnetometer", (s, t) => { state.hasMag = true; add("magnetometer", t, s.x, s.y, s.z); });
    mk(window.AbsoluteOrientationSensor, "orientation", (s, t) => {
      const q = s.quaternion;
      if (q) state.buffer.push({ name: "orientation", time: t, values: { qx: q[0], qy: q[1], qz: q[2], qw: q[3] } });
    });
    if (!mag) log("no Magnetometer in this browser");
    state.sensors = made;
  }

  async function askPermission() {
    // iOS Safari: motion needs a permission asked from a user gesture (this button tap).
    if (typeof DeviceMotionEvent !== "undefined" && typeof DeviceMotionEvent.requestPermission === "function") {
      const answer = await DeviceMotionEvent.requestPermission();
      if (answer !== "granted") throw new Error(`motion permission ${answer}`);
    }
    if (navigator.permissions && API !== "devicemotion") {
      for (const name of ["accelerometer", "gyroscope", "magnetometer"]) {
        try {
          const p = await navigator.permissions.query({ name });
          if (p.state === "denied") log(`${name} permission denied`);
        } catch (e) { /* this browser does not know the permission name */ }
      }
    }
  }

  function showSource() {
    const magEl = $("mag");
    if (state.source === "devicemotion" || (state.source === "generic" && !state.hasMag)) {
      magEl.hidden = false;
      magEl.textContent = "No magnetometer from this browser: sending accelerometer and gyroscope only " +
        "(the tracker uses gyroscope and UWB heading).";
    } else {
      magEl.hidden = true;
    }
    $("status").textContent = state.running ? `Recording from ${state.source}, session ${state.sessionId}.` : "Stopped.";
  }

  // ---- screen wake lock and page visibility --------------------------------------------------

  async function takeWakeLock() {
    if (!("wakeLock" in navigator)) { state.wakeLockState = "unsupported"; showWake(); return; }
    state.wakeLockRequests++;
    try {
      const lock = await navigator.wakeLock.request("screen");
      if (!state.running) { lock.release().catch(() => {}); return; }
      state.wakeLock = lock;
      state.wakeLockState = "held";
      // The browser releases the lock by itself when the page is hidden.
      lock.addEventListener("release", () => {
        if (state.wakeLock === lock) { state.wakeLock = null; state.wakeLockState = "released"; showWake(); }
      });
    } catch (e) {
      state.wakeLockState = `refused (${e.name}: ${e.message})`;
    }
    showWake();
  }

  function dropWakeLock() {
    const lock = state.wakeLock;
    state.wakeLock = null;
    state.wakeLockState = "not asked";
    if (lock) lock.release().catch(() => {});
    showWake();
  }

  function showWake() {
    const el = $("wake");
    if (state.wakeLockState === "held") {
      el.className = "ok";
      el.textContent = "Screen kept on while recording (wake lock held).";
    } else if (!state.running) {
      el.className = ""; el.textContent = "";
    } else {
      el.className = "warn";
      el.textContent = `The screen may turn off (wake lock ${state.wakeLockState}): the browser stops the ` +
        "motion sensors while the page is hidden. Keep the page in front, or use the Sensor Logger app.";
    }
  }

  function onVisibility() {
    if (!state.running) return;
    if (document.visibilityState === "hidden") {
      if (state.hiddenAt === null) { state.hiddenAt = performance.now(); state.hiddenNs = epochNs(state.hiddenAt); }
      makeMessage();  // what was recorded goes out now: a hidden page may be frozen
      sendLoop();
      return;
    }
    if (state.hiddenAt !== null) {
      const seconds = (performance.now() - state.hiddenAt) / 1000;
      state.buffer.push({
        name: "gap", time: state.hiddenNs, values: { seconds: Math.round(seconds * 1000) / 1000, reason: "page hidden" },
      });
      state.gaps.push({ at: new Date(performance.timeOrigin + state.hiddenAt), seconds });
      state.hiddenAt = null;
      log(`page was hidden for ${seconds.toFixed(1)} s: no motion data in that time`);
      showGaps();
    }
    if (!state.wakeLock) takeWakeLock();
  }

  function showGaps() {
    const el = $("hidden");
    if (!state.gaps.length) { el.hidden = true; return; }
    const last = state.gaps[state.gaps.length - 1];
    const total = state.gaps.reduce((a, g) => a + g.seconds, 0);
    el.hidden = false;
    el.textContent = `The page was hidden ${state.gaps.length === 1 ? "once" : `${state.gaps.length} times`} ` +
      `(${total.toFixed(1)} s in all), last at ${last.at.toLocaleTimeString()} for ${last.seconds.toFixed(1)} s: ` +
      "no motion data was recorded then (the gap is marked in the session).";
  }

  // ---- batching and sending -----------------------------------------------------------------

  function makeMessage() {
    if (!state.buffer.length) return;
    const payload = state.buffer;
    state.buffer = [];
    const body = { messageId: state.messageId++, sessionId: state.sessionId, deviceId: state.deviceId, payload };
    // Times go out as bare JSON integers (19 digits), exactly.
    const text = JSON.stringify(body).replace(/"time":"(\d+)"/g, '"time":$1');
    state.pending.push({ id: body.messageId, text });
    if (state.pending.length > MAX_PENDING) { state.pending.shift(); state.dropped++; }
    saveToDisk();
  }

  function saveToDisk() {
    try { localStorage.setItem(STORE_KEY, JSON.stringify(state.pending.slice(-MAX_PENDING))); } catch (e) { /* full */ }
  }

  function loadFromDisk() {
    try {
      const old = JSON.parse(localStorage.getItem(STORE_KEY) || "[]");
      if (Array.isArray(old) && old.length) { state.pending = old.concat(state.pending); log(`resending ${old.length} messages kept from before`); }
    } catch (e) { /* unreadable: ignore */ }
  }

  async function sendLoop() {
    if (state.sending) return;
    state.sending = true;
    try {
      while (state.pending.length) {
        const item = state.pending[0];
        state.sent++;
        let outcome = "retry";
        const ctl = new AbortController();
        const timer = setTimeout(() => ctl.abort(), POST_TIMEOUT_MS);
        try {
          const reply = await fetch(`${ROUTE}?token=${encodeURIComponent(TOKEN)}`, {
            method: "POST", headers: { "Content-Type": "application/json" }, body: item.text, signal: ctl.signal,
          });
          if (reply.ok) outcome = "ack";
          else {
            const text = (await reply.text()).slice(0, 300);
            state.lastError = `HTTP ${reply.status}: ${text}`;
            const retry = reply.status >= 500 || [401, 403, 408, 425, 429].includes(reply.status);
            outcome = retry ? "retry" : "reject";
          }
        } catch (e) {
          state.lastError = `${e.name}: ${e.message}`;
        } finally { clearTimeout(timer); }
        if (outcome === "ack" || outcome === "reject") {
          state.pending.shift();
          if (outcome === "ack") state.acked++; else log(`message ${item.id} refused: ${state.lastError}`);
          state.failures = 0;
          saveToDisk();
          continue;
        }
        state.retried++;
        state.failures++;
        const delay = Math.min(BACKOFF_MAX_S, BACKOFF_INITIAL_S * BACKOFF_FACTOR ** (state.failures - 1));
        log(`send failed (${state.lastError}); retrying in ${delay.toFixed(2)} s`);
        render();
        await new Promise((r) => setTimeout(r, delay * 1000));
      }
    } finally { state.sending = false; }
  }

  function tick() {
    if (state.running) makeMessage();
    sendLoop();
    const now = performance.now();
    for (const [name, n] of Object.entries(state.counts)) {
      const mark = state.rateMarks[name];
      if (!mark) state.rateMarks[name] = { t: now, n };
      else if (now - mark.t >= RATE_WINDOW_MS) {
        state.rates[name] = (n - mark.n) / ((now - mark.t) / 1000);
        state.rateMarks[name] = { t: now, n };
      }
    }
    render();
  }

  function render() {
    $("sent").textContent = state.sent;
    $("acked").textContent = state.acked;
    $("retried").textContent = state.retried;
    $("pending").textContent = state.pending.length + (state.dropped ? ` (${state.dropped} dropped)` : "");
    const err = $("error");
    err.textContent = state.lastError || "none";
    err.className = state.lastError ? "err" : "ok";
    $("rates").innerHTML = Object.keys(state.counts).sort().map((name) =>
      `<tr><td>${name}</td><td class="n">${(state.rates[name] || 0).toFixed(1)}</td><td class="n">${state.counts[name]}</td></tr>`
    ).join("");
  }

  async function start() {
    try { await askPermission(); } catch (e) {
      state.lastError = e.message; render(); log(`cannot start: ${e.message}`); return;
    }
    state.deviceId = $("device").value.trim() || state.deviceId;
    localStorage.setItem("humantrack.device", state.deviceId);
    state.sessionId = `web-${new Date().toISOString().replace(/[-:.]/g, "").slice(0, 15)}-${Math.random().toString(16).slice(2, 8)}`;
    state.messageId = 0;
    state.running = true;
    state.genericSeen = false;
    state.source = "starting";
    if (API !== "devicemotion") startGeneric();
    if (API !== "generic") window.addEventListener("devicemotion", onMotion);
    setTimeout(() => { if (state.running && state.source === "starting") { state.lastError = "no motion readings yet"; log("no motion readings yet"); } }, GENERIC_GRACE_MS);
    $("start").disabled = true; $("stop").disabled = false;
    showSource();
    takeWakeLock();
    log(`started session ${state.sessionId} as ${state.deviceId}`);
  }

  function stop() {
    state.running = false;
    for (const s of state.sensors) { try { s.stop(); } catch (e) { /* already stopped */ } }
    state.sensors = [];
    window.removeEventListener("devicemotion", onMotion);
    state.hiddenAt = null;
    dropWakeLock();
    makeMessage();
    sendLoop();
    $("start").disabled = false; $("stop").disabled = true;
    showSource();
    log("stopped");
  }

  function init() {
    state.deviceId = params.get("device") || localStorage.getItem("humantrack.device") ||
      `web-${Math.random().toString(16).slice(2, 10)}`;
    $("device").value = state.deviceId;
    $("period").textContent = PERIOD_S;
    $("secure").hidden = window.isSecureContext;
    $("tokenwarn").hidden = !!TOKEN;
    $("start").addEventListener("click", start);
    $("stop").addEventListener("click", stop);
    document.addEventListener("visibilitychange", onVisibility);
    loadFromDisk();
    setInterval(tick, PERIOD_S * 1000);
    render();
  }

  window.humantrack = { state, start, stop, flush: () => { makeMessage(); return sendLoop(); } };
  init();
})();

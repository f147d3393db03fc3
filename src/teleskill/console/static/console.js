// teleskill operator console: live state, uncertainty plot, help banner with a beep, pause / resume.
// Talks to the server in server.py: SSE /api/stream, GET /api/frame.jpg, POST /api/pause|resume.
"use strict";

(() => {
  const token = document.querySelector('meta[name="teleskill-token"]').content;
  const withToken = (path, extra) => {
    const p = new URLSearchParams(extra || {});
    if (token) p.set("token", token);
    const q = p.toString();
    return q ? `${path}?${q}` : path;
  };
  const $ = (id) => document.getElementById(id);
  const COLORS = { xi: "#ff9f1c", speed: "#4cc9f0", help: "#ffd60a", takeover: "#ef476f",
                   handback: "#06d6a0", pause: "#bdb2ff", resume: "#8a929e" };

  const plot = new ScrollPlot($("plot"), {
    windowS: 20, yMin: 0, yMax: 1,
    series: [{ key: "xi_hat", color: COLORS.xi }, { key: "speed_factor", color: COLORS.speed }],
    hlines: [{ y: 0.5, color: "#6b5a2a" }],
  });

  // State the tests (and curious operators, from the devtools console) can read.
  const state = { ticks: 0, events: [], bannerShown: false, paused: false, lastTick: null, beeps: 0,
                  connected: false, frames: 0 };
  window.teleskillConsole = state;
  Object.defineProperty(state, "points", { get: () => plot.count });

  // -- sound: a short WebAudio beep, no file. Browsers allow audio after a user gesture; the first
  // click anywhere on the page unlocks it.
  let audio = null;
  const unlockAudio = () => {
    if (!audio && window.AudioContext) audio = new AudioContext();
    if (audio && audio.state === "suspended") audio.resume();
  };
  document.addEventListener("pointerdown", unlockAudio, { once: false });
  const beep = () => {
    unlockAudio();
    if (!audio) return;
    const now = audio.currentTime;
    for (let k = 0; k < 3; k++) {
      const osc = audio.createOscillator(), gain = audio.createGain();
      osc.type = "square"; osc.frequency.value = 880;
      gain.gain.setValueAtTime(0.0001, now + k * 0.25);
      gain.gain.exponentialRampToValueAtTime(0.2, now + k * 0.25 + 0.01);
      gain.gain.exponentialRampToValueAtTime(0.0001, now + k * 0.25 + 0.18);
      osc.connect(gain).connect(audio.destination);
      osc.start(now + k * 0.25); osc.stop(now + k * 0.25 + 0.2);
    }
    state.beeps += 1;
  };

  // -- banners and state panel
  const showHelp = (ev) => {
    const d = ev.detail || {};
    const xi = typeof d.xi_hat === "number" ? ` (ξ̂ = ${d.xi_hat.toFixed(2)})` : "";
    $("help-text").textContent = `at t = ${ev.t.toFixed(1)} s${xi}: take over with the trigger or pause the robot.`;
    $("help-banner").hidden = false;
    state.bannerShown = true;
  };
  const hideHelp = () => { $("help-banner").hidden = true; state.bannerShown = false; };
  $("help-dismiss").addEventListener("click", hideHelp);

  const setPaused = (p) => {
    state.paused = p;
    $("paused-banner").hidden = !p;
    $("pause").disabled = p;
    $("resume").disabled = !p;
  };

  const fmt = (v, digits) => (v === null || v === undefined ? "–" : v.toFixed(digits));
  const onTick = (tk, redraw) => {
    state.ticks += 1;
    state.lastTick = tk;
    plot.push(tk.t, tk);
    if (!redraw) return;
    $("controller").textContent = tk.controller;
    $("controller").className = `who ${tk.controller}`;
    $("mode").textContent = tk.mode;
    $("gripper").textContent = tk.gripper === null ? "–" : `${Math.round(tk.gripper * 100)} % open`;
    $("xi").textContent = fmt(tk.xi_hat, 3);
    $("speed").textContent = fmt(tk.speed_factor, 2);
    $("task").textContent = tk.task;
    $("episode").textContent = tk.episode;
    $("round").textContent = tk.round;
    $("time").textContent = `${tk.t.toFixed(1)} s`;
  };

  const LABELS = { help_request: "help", takeover: "takeover", handback: "hand-back", pause: "pause",
                   resume: "resume" };
  const onEvent = (ev, live) => {
    state.events.push(ev);
    if (ev.kind in LABELS) plot.mark(ev.t, COLORS[ev.kind === "help_request" ? "help" : ev.kind], LABELS[ev.kind]);
    const li = document.createElement("li");
    const short = (k, v) => (typeof v === "number" && !Number.isInteger(v) ? Number(v.toFixed(3)) : v);
    const d = ev.detail && Object.keys(ev.detail).length ? " " + JSON.stringify(ev.detail, short) : "";
    li.textContent = `t=${ev.t.toFixed(2)} s  ${ev.kind}${d}`;
    li.className = ev.kind;
    $("events").prepend(li);
    while ($("events").children.length > 60) $("events").lastChild.remove();
    switch (ev.kind) {
      case "help_request":
        if (typeof ev.detail?.threshold === "number") plot.hlines[0].y = ev.detail.threshold;
        showHelp(ev);
        if (live) beep();
        break;
      case "takeover": hideHelp(); break;
      case "episode_start":
        hideHelp();
        $("outcome").textContent = "running"; $("outcome").className = "";
        break;
      case "episode_end": {
        hideHelp();
        const ok = ev.detail?.success;
        $("outcome").textContent = ok === true ? "success" : ok === false ? `failure: ${ev.detail.failure ?? "?"}` : "ended";
        $("outcome").className = ok === true ? "ok" : ok === false ? "bad" : "";
        break;
      }
      case "pause": setPaused(true); break;
      case "resume": setPaused(false); break;
      default: break;
    }
  };

  // -- the live stream
  let dirty = false;
  const connect = () => {
    const es = new EventSource(withToken("api/stream"));
    es.addEventListener("hello", (m) => {
      const snap = JSON.parse(m.data);
      plot.clear(); state.events = []; $("events").textContent = ""; hideHelp();
      snap.ticks.forEach((tk, i) => onTick(tk, i === snap.ticks.length - 1));
      snap.events.forEach((ev) => onEvent(ev, false));
      setPaused(snap.paused);
      dirty = true;
    });
    es.addEventListener("tick", (m) => { onTick(JSON.parse(m.data), true); dirty = true; });
    es.addEventListener("event", (m) => { onEvent(JSON.parse(m.data), true); dirty = true; });
    es.onopen = () => { state.connected = true; $("link").textContent = "live"; $("link").className = "pill on"; };
    es.onerror = () => {
      state.connected = false;
      $("link").textContent = "connection lost: reconnecting…"; $("link").className = "pill off";
    };
  };
  setInterval(() => { if (dirty) { dirty = false; plot.draw(); } }, 100);
  plot.draw();
  connect();

  // -- camera: fetch the next frame when the previous one has loaded (never piles up requests)
  const img = $("camera");
  let n = 0;
  const nextFrame = (delay) => setTimeout(() => { img.src = withToken("api/frame.jpg", { n: ++n }); }, delay);
  img.addEventListener("load", () => {
    state.frames += 1;
    $("frame-info").textContent = `${img.naturalWidth}×${img.naturalHeight}`;
    nextFrame(80);
  });
  img.addEventListener("error", () => nextFrame(400));  // 204 before the first frame, or a dropped link
  nextFrame(0);

  // -- pause / resume
  const post = async (path) => {
    const headers = { "X-Teleskill-Console": "1" };
    if (token) headers["X-Teleskill-Token"] = token;
    try {
      const r = await fetch(path, { method: "POST", headers });
      if (!r.ok) throw new Error(`${r.status} ${await r.text()}`);
      setPaused((await r.json()).paused);
    } catch (err) {
      $("link").textContent = `command failed: ${err.message}`; $("link").className = "pill off";
    }
  };
  $("pause").addEventListener("click", () => { unlockAudio(); post("api/pause"); });
  $("resume").addEventListener("click", () => post("api/resume"));
})();

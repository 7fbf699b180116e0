// ChatMPC live console. Plain JS, no dependencies. User text is only ever set with textContent.
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);
  const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];
  const S = { scene: null, frame: null, trails: [], chat: new Map(), thetaHistory: [], trials: [],
    status: {}, rates: {}, state: "", configs: [], config: "", record: "", dirty: true, ws: null,
    bounds: null, frames: 0, images: 0 };
  window.chatmpc = S; // for tests and the curious: the page's state

  // ---- connection ----------------------------------------------------------------------
  let retry = 250;
  function connect() {
    const proto = location.protocol === "https:" ? "wss" : "ws";
    const ws = new WebSocket(`${proto}://${location.host}/ws${location.search}`);
    S.ws = ws;
    ws.onopen = () => { retry = 250; setConn("live", "ok"); };
    ws.onclose = () => { setConn("reconnecting…", "bad"); setTimeout(connect, retry); retry = Math.min(retry * 2, 4000); };
    ws.onmessage = (ev) => { try { handle(JSON.parse(ev.data)); } catch (e) { console.error(e); } };
  }
  function send(msg) {
    if (S.ws && S.ws.readyState === WebSocket.OPEN) { S.ws.send(JSON.stringify(msg)); return true; }
    showError("not connected; retrying…"); return false;
  }
  function setConn(text, cls) { const c = $("conn"); c.textContent = text; c.className = "pill " + (cls || ""); }

  // ---- messages ------------------------------------------------------------------------
  function handle(m) {
    switch (m.type) {
      case "hello": return hello(m);
      case "state": return state(m);
      case "chat": return addChat(m.entry);
      case "theta": S.thetaHistory = m.history; renderTheta(); return;
      case "targets": S.targets = m.targets || {}; renderTheta(); return;
      case "trial_start": S.trails.push({ trial: m.trial, points: [] }); S.dirty = true; return;
      case "trial_end": S.trials = S.trials.filter((t) => t.index !== m.stats.index).concat([m.stats]); renderTrials(); return;
      case "run_state": S.state = m.state; if (m.message) showError(m.message); renderState(); return;
      case "error": return showError(m.message);
      case "notice": return;
      case "event": if (m.kind === "solver_fallback") showError("solver fallback at step " + (m.data && m.data.step)); return;
      case "reload": return send({ type: "hello" });
      case "image": return showImage(m);
    }
  }
  function hello(m) {
    S.scene = m.scene; S.frame = m.frame; S.trails = m.trails; S.thetaHistory = m.theta_history; S.targets = m.targets || {};
    S.trials = m.trials; S.status = m.status || {}; S.rates = m.rates || {}; S.state = m.state;
    S.configs = m.configs; S.config = m.config; S.record = m.record; S.bounds = null;
    if (!m.image) $("sim-panel").hidden = true; // a new session: its frames come as they render
    S.chat = new Map(); $("chat").replaceChildren();
    for (const e of m.chat) addChat(e);
    $("exp-name").textContent = m.scene.name || "";
    const sel = $("config"); sel.replaceChildren();
    for (const c of S.configs) { const o = document.createElement("option"); o.value = c.id; o.textContent = c.id; o.selected = c.id === S.config; sel.appendChild(o); }
    renderChips(m.scene.examples || []); renderTheta(); renderTrials(); renderState(); S.dirty = true;
  }
  function state(m) {
    if (m.frame) { S.frame = m.frame; S.frames++; }
    if (m.trail) {
      let t = S.trails.find((x) => x.trial === m.trail.trial);
      if (!t) { t = { trial: m.trail.trial, points: [] }; S.trails.push(t); }
      t.points = t.points.slice(0, m.trail.from).concat(m.trail.points);
    }
    S.status = m.status || S.status; S.rates = m.rates || S.rates; if (m.state) S.state = m.state;
    S.dirty = true; renderState();
  }

  // the simulator's own view (a plant that renders): its latest frame, a few times a second
  function showImage(m) {
    const img = $("sim-frame"); img.src = m.src; S.images++;
    $("views").classList.toggle("beside", m.width / Math.max(m.height, 1) < 2);
    $("sim-caption").textContent = `simulator (${S.scene ? S.scene.plant : "plant"}) · trial ${m.trial} · step ${m.step}`;
    $("sim-panel").hidden = false;
  }

  // ---- chat ----------------------------------------------------------------------------
  function el(tag, cls, text) { const e = document.createElement(tag); if (cls) e.className = cls; if (text !== undefined) e.textContent = text; return e; }
  const fmt = (v) => (v === null || v === undefined) ? "–" : (Math.abs(v) >= 1000 || (Math.abs(v) < 0.01 && v !== 0) ? v.toPrecision(3) : v.toFixed(2));
  function addChat(e) {
    if (S.chat.has(e.id)) return;
    S.chat.set(e.id, e);
    const li = el("li", e.role);
    if (e.role === "user") {
      li.appendChild(el("div", "text", e.text));
      li.appendChild(el("div", "meta", e.source === "voice" ? "spoken" : e.source === "chip" ? "chip" : "you"));
    } else {
      const q = e.question;
      if (q) {
        li.classList.add("question");
        li.appendChild(el("div", "qlabel", "Question"));
        li.appendChild(el("div", "text", q));
        if (e.reply && e.reply !== q) li.appendChild(el("div", "text", e.reply));
        if (e.options && e.options.length) {
          const row = el("div", "options");
          for (const o of e.options) { const b = el("button", "chip", o.label); b.type = "button"; b.onclick = () => sendPrompt(o.label, "chip"); row.appendChild(b); }
          li.appendChild(row);
        }
      } else {
        if (!e.understood) li.classList.add("not-understood");
        li.appendChild(el("div", "text", e.reply || ""));
      }
      if (e.answered_question) li.appendChild(el("div", "meta", "answers: " + e.answered_question));
      const meta = el("div", "meta");
      if (e.command) meta.appendChild(el("span", "intent", e.command));
      else if (e.understood) meta.appendChild(el("span", "intent", e.intent || "understood"));
      else if (q) meta.appendChild(el("span", "intent", "asking back"));
      else meta.appendChild(el("span", "intent", "not understood"));
      meta.appendChild(document.createTextNode(` · confidence ${(e.confidence ?? 0).toFixed(2)}` + (e.latency_ms !== undefined ? ` · ${e.latency_ms.toFixed(0)} ms` : "") + (e.step !== null && e.step !== undefined ? ` · trial ${e.trial} step ${e.step}` : e.trial ? ` · before trial ${e.trial}` : "")));
      li.appendChild(meta);
      if (e.theta_before && e.theta_after) {
        const keys = Object.keys(e.theta_after), moved = keys.filter((k) => e.theta_before[k] !== e.theta_after[k]);
        const parts = (moved.length ? moved : keys).map((k) => `θ_${k} ${fmt(e.theta_before[k])} → ${fmt(e.theta_after[k])}`);
        li.appendChild(el("div", "theta-change", moved.length ? parts.join("   ")
          : "θ unchanged: " + keys.map((k) => `θ_${k} = ${fmt(e.theta_after[k])}`).join(", ")));
      }
      if (e.examples && e.examples.length) {
        li.appendChild(el("div", "meta", "Try, for example:"));
        const ul = el("ul", "examples"); for (const x of e.examples) ul.appendChild(el("li", null, x)); li.appendChild(ul);
      }
      if ($("speak-replies").checked && "speechSynthesis" in window && Date.now() / 1000 - (e.at || 0) < 5) {
        try { speechSynthesis.speak(new SpeechSynthesisUtterance(q || e.reply)); } catch (err) { /* no voice */ }
      }
    }
    const list = $("chat"); list.appendChild(li); list.scrollTop = list.scrollHeight;
  }
  function renderChips(examples) {
    const box = $("chips"); box.replaceChildren();
    for (const x of examples) { const b = el("button", "chip", x); b.type = "button"; b.onclick = () => sendPrompt(x, "chip"); box.appendChild(b); }
  }
  function sendPrompt(text, source) {
    text = (text || "").trim(); if (!text) return;
    if (text.length > 500) { showError(`prompt too long: ${text.length} characters; at most 500`); return; }
    if (send({ type: "prompt", text, source })) showError("");
  }
  let errTimer = null;
  function showError(text) { $("error").textContent = text || ""; clearTimeout(errTimer); if (text) errTimer = setTimeout(() => { $("error").textContent = ""; }, 6000); }

  // ---- θ and trials --------------------------------------------------------------------
  function renderTheta() {
    if (!S.scene) return;
    const params = S.scene.parameters, hist = S.thetaHistory.map((h) => h.theta);
    const now = hist[hist.length - 1] || {};
    const body = $("theta-table").tBodies[0]; body.replaceChildren();
    params.forEach((p, i) => {
      const tr = el("tr"); const name = el("td", null, "θ_" + p.name); name.style.color = COLORS[i % 10]; tr.appendChild(name);
      tr.appendChild(el("td", null, fmt(now[p.name]))); tr.appendChild(el("td", "muted", `[${fmt(p.lower)}, ${fmt(p.upper)}]`));
      const t = (S.targets || {})[p.name]; // a standing request: its limit, how the last trial stood, its status
      tr.appendChild(el("td", t ? "target " + t.status : "muted", t ? `${t.object || p.name} ${t.describe}` + (t.z !== null && t.z !== undefined ? ` (last ${fmt(t.z)} m, ${t.status})` : ` (${t.status})`) : "—"));
      body.appendChild(tr);
    });
    const c = $("theta-plot"), g = c.getContext("2d"), W = c.width, H = c.height, L = 38, R = 8, T = 8, B = 22;
    g.clearRect(0, 0, W, H);
    let lo = Infinity, hi = -Infinity;
    for (const p of params) { for (const h of hist) { lo = Math.min(lo, h[p.name]); hi = Math.max(hi, h[p.name]); } if (p.lower !== null) lo = Math.min(lo, p.lower); if (p.upper !== null) hi = Math.max(hi, p.upper); }
    if (!isFinite(lo)) return; if (hi - lo < 1e-9) { hi += 0.5; lo -= 0.5; }
    const n = Math.max(hist.length - 1, 1), X = (i) => L + (W - L - R) * i / n, Y = (v) => T + (H - T - B) * (hi - v) / (hi - lo);
    g.strokeStyle = "#dfe3ea"; g.fillStyle = "#6b7385"; g.font = "11px system-ui"; g.lineWidth = 1;
    for (let k = 0; k <= 4; k++) { const v = lo + (hi - lo) * k / 4; g.beginPath(); g.moveTo(L, Y(v)); g.lineTo(W - R, Y(v)); g.stroke(); g.fillText(fmt(v), 2, Y(v) + 4); }
    g.fillText("change τ →", W - 70, H - 6);
    params.forEach((p, i) => {
      const col = COLORS[i % 10]; g.strokeStyle = col; g.fillStyle = col; g.setLineDash([3, 3]);
      for (const b of [p.lower, p.upper]) if (b !== null) { g.beginPath(); g.moveTo(L, Y(b)); g.lineTo(W - R, Y(b)); g.stroke(); }
      g.setLineDash([]); g.lineWidth = 2; g.beginPath();
      hist.forEach((h, k) => { const x = X(k), y = Y(h[p.name]); if (k === 0) g.moveTo(x, y); else { g.lineTo(x, Y(hist[k - 1][p.name])); g.lineTo(x, y); } });
      g.stroke(); hist.forEach((h, k) => { g.beginPath(); g.arc(X(k), Y(h[p.name]), 2.5, 0, 7); g.fill(); }); g.lineWidth = 1;
    });
  }
  function objectsText(objects) {
    return Object.entries(objects || {}).map(([name, o]) => {
      const moved = o.displacement_m || 0, what = o.toppled ? "toppled" : o.contact ? "touched" : "untouched";
      return `${name} ${what}` + (moved >= 0.005 ? ` (moved ${moved.toFixed(2)} m)` : "");
    }).join(", ");
  }
  function renderTrials() {
    const body = $("trials").tBodies[0]; body.replaceChildren();
    const withObjects = S.trials.some((t) => t.objects); $("th-objects").hidden = !withObjects;
    for (const t of [...S.trials].sort((a, b) => a.index - b.index)) {
      const tr = el("tr");
      tr.appendChild(el("td", null, String(t.index))); tr.appendChild(el("td", null, String(t.steps)));
      tr.appendChild(el("td", t.reached_goal ? "yes" : "no", t.reached_goal ? "yes" : "no"));
      tr.appendChild(el("td", t.collided ? "no" : "yes", t.collided ? (t.collided_with || []).join(", ") : "none"));
      const cl = t.min_clearance || {};
      tr.appendChild(el("td", null, Object.keys(cl).map((k) => `${k} ${fmt(cl[k])} m`).join(", ")));
      if (withObjects) tr.appendChild(el("td", Object.values(t.objects || {}).some((o) => o.toppled) ? "no" : null, objectsText(t.objects)));
      body.appendChild(tr);
    }
  }
  function renderState() {
    const st = S.status || {}, r = S.rates || {}, f = S.frame;
    const state = st.paused ? "paused" : (st.state || S.state || "");
    const rs = $("run-state"); rs.textContent = state; rs.className = "pill " + (state === "running" ? "ok" : state === "failed" ? "bad" : "");
    const parts = [];
    if (st.trial || (f && f.trial)) parts.push(`trial ${st.trial || f.trial}`);
    if (f) parts.push(`step ${f.step}/${S.scene ? S.scene.max_steps : "?"}`, `t = ${f.time.toFixed(2)} s`);
    if (r.step_rate_hz) parts.push(`${r.step_rate_hz.toFixed(1)} steps/s`);
    if (r.solve_time_ms !== null && r.solve_time_ms !== undefined) parts.push(`solve ${r.solve_time_ms.toFixed(1)} ms`);
    if (st.speed) parts.push(`×${st.speed}`);
    if (f && f.fallback) parts.push(`fallback: ${f.fallback}`);
    $("status").textContent = parts.join(" · ");
    $("record").textContent = S.record ? `record: ${S.record}` : "";
    if (st.speed) $("speed").value = String(st.speed);
  }

  // ---- the scene -----------------------------------------------------------------------
  function worldBounds() {
    const sc = S.scene; let xs = [sc.goal[0], sc.start[0]], ys = [sc.goal[1], sc.start[1]];
    for (const o of sc.obstacles) { xs.push(o.center[0] - o.radius, o.center[0] + o.radius); ys.push(o.center[1] - o.radius, o.center[1] + o.radius); }
    for (const t of S.trails) for (const p of t.points) { xs.push(p[0]); ys.push(p[1]); }
    let b = { x0: Math.min(...xs), x1: Math.max(...xs), y0: Math.min(...ys), y1: Math.max(...ys) };
    const pad = Math.max(b.x1 - b.x0, b.y1 - b.y0, 1) * 0.08; b.x0 -= pad; b.x1 += pad; b.y0 -= pad; b.y1 += pad;
    if (S.bounds) b = { x0: Math.min(b.x0, S.bounds.x0), x1: Math.max(b.x1, S.bounds.x1), y0: Math.min(b.y0, S.bounds.y0), y1: Math.max(b.y1, S.bounds.y1) };
    return b;
  }
  function draw() {
    requestAnimationFrame(draw);
    if (!S.dirty || !S.scene) return; S.dirty = false;
    const c = $("scene"), sc = S.scene, b = S.bounds = worldBounds();
    // a wide, flat world (a highway) gets a flatter canvas; square and tall ones keep 720 × 600
    const want = Math.round(Math.min(600, Math.max(260, c.width * (b.y1 - b.y0) / (b.x1 - b.x0))));
    if (c.height !== want) c.height = want;
    const g = c.getContext("2d"), W = c.width, H = c.height;
    const s = Math.min(W / (b.x1 - b.x0), H / (b.y1 - b.y0)), ox = (W - s * (b.x1 - b.x0)) / 2, oy = (H - s * (b.y1 - b.y0)) / 2;
    const P = (x, y) => [ox + (x - b.x0) * s, sc.invert_y ? oy + (y - b.y0) * s : H - oy - (y - b.y0) * s];
    g.clearRect(0, 0, W, H);
    // grid, 1-2-5 spacing
    const raw = 80 / s, mag = Math.pow(10, Math.floor(Math.log10(raw))), step = [1, 2, 5, 10].map((k) => k * mag).find((v) => v >= raw);
    g.strokeStyle = "#eceff4"; g.lineWidth = 1; g.fillStyle = "#98a0b0"; g.font = "11px system-ui";
    for (let x = Math.ceil(b.x0 / step) * step; x <= b.x1; x += step) { const [px] = P(x, 0); g.beginPath(); g.moveTo(px, 0); g.lineTo(px, H); g.stroke(); g.fillText(+x.toFixed(6) + "", px + 2, H - 4); }
    for (let y = Math.ceil(b.y0 / step) * step; y <= b.y1; y += step) { const [, py] = P(0, y); g.beginPath(); g.moveTo(0, py); g.lineTo(W, py); g.stroke(); g.fillText(+y.toFixed(6) + "", 2, py - 2); }
    g.fillText(sc.invert_y ? "x [m] →, y [m] ↓" : "x [m] →, y [m] ↑", W - 100, 14);
    // goal
    const [gx, gy] = P(sc.goal[0], sc.goal[1]);
    g.fillStyle = "rgba(0,128,0,0.35)"; g.beginPath(); g.arc(gx, gy, Math.max(sc.goal_tolerance * s, 4), 0, 7); g.fill();
    star(g, gx, gy, 9, "green");
    // obstacles as in the figures: recognised filled, unrecognised dashed
    const names = new Set(sc.obstacles.map((o) => o.name));
    for (const o of sc.obstacles) {
      const [px, py] = P(o.center[0], o.center[1]); g.beginPath(); g.arc(px, py, o.radius * s, 0, 7);
      if (o.recognized) { g.fillStyle = "rgba(77,77,77,0.35)"; g.fill(); } else { g.setLineDash([6, 4]); g.strokeStyle = "#4d4d4d"; g.lineWidth = 1.5; g.stroke(); g.setLineDash([]); }
      g.fillStyle = "#333"; g.textAlign = "center"; g.fillText(o.name + (o.recognized ? "" : " (unseen)"), px, py + 4); g.textAlign = "start";
    }
    // trails: earlier trials thin, the current one bold
    S.trails.forEach((t, i) => {
      if (!t.points.length) return; const cur = i === S.trails.length - 1, col = COLORS[(t.trial - 1) % 10];
      g.strokeStyle = col; g.globalAlpha = cur ? 1 : 0.55; g.lineWidth = cur ? 2.5 : 1.5; g.beginPath();
      t.points.forEach((p, k) => { const [x, y] = P(p[0], p[1]); if (k) g.lineTo(x, y); else g.moveTo(x, y); }); g.stroke();
      const [sx, sy] = P(t.points[0][0], t.points[0][1]); g.fillStyle = col; g.beginPath(); g.arc(sx, sy, 3, 0, 7); g.fill(); g.globalAlpha = 1;
    });
    const f = S.frame; if (!f) return;
    const col = COLORS[((f.trial || 1) - 1) % 10];
    // virtual obstacles the controller added (reports), dotted in the trial's colour
    for (const o of f.obstacles || []) {
      if (names.has(o.name)) continue; const [px, py] = P(o.center[0], o.center[1]);
      g.beginPath(); g.arc(px, py, o.radius * s, 0, 7); g.fillStyle = "rgba(214,39,40,0.10)"; g.fill(); g.setLineDash([2, 3]); g.strokeStyle = "#d62728"; g.lineWidth = 2; g.stroke(); g.setLineDash([]);
      g.fillStyle = "#d62728"; g.textAlign = "center"; g.fillText(o.name, px, py - o.radius * s - 4); g.textAlign = "start";
    }
    // the controller's predicted plan
    if (f.plan && f.plan.length) {
      g.strokeStyle = col; g.globalAlpha = 0.8; g.setLineDash([4, 3]); g.lineWidth = 1.5; g.beginPath();
      f.plan.forEach((q, k) => { const [x, y] = P(q[0], q[1]); if (k) g.lineTo(x, y); else g.moveTo(x, y); }); g.stroke(); g.setLineDash([]); g.globalAlpha = 1;
    }
    // the plant: a car (heading) or a disc
    const [px, py] = P(f.position[0], f.position[1]);
    const hasHeading = f.heading !== null && f.heading !== undefined;
    const [hx, hy] = hasHeading ? P(f.position[0] + Math.cos(f.heading), f.position[1] + Math.sin(f.heading)) : [px + 1, py];
    const angle = Math.atan2(hy - py, hx - px);
    if (hasHeading && (sc.plant === "bicycle" || sc.car)) {
      // a car, 4.5 m × 1.9 m to scale (never smaller than 16 × 8 px), windscreen forward
      const len = Math.max(4.5 * s, 16), wid = Math.max(1.9 * s, 8);
      g.save(); g.translate(px, py); g.rotate(angle);
      g.fillStyle = col; g.strokeStyle = "#1d2330"; g.lineWidth = 1.5; g.fillRect(-len / 2, -wid / 2, len, wid); g.strokeRect(-len / 2, -wid / 2, len, wid);
      g.fillStyle = "#fff"; g.fillRect(len / 2 - len * 0.3, -wid / 2 + 2, len * 0.14, wid - 4); g.restore();
    } else {
      const r = Math.max(0.12 * s, 7);
      g.fillStyle = col; g.strokeStyle = "#1d2330"; g.lineWidth = 1.5; g.beginPath(); g.arc(px, py, r, 0, 7); g.fill(); g.stroke();
      if (hasHeading && Math.hypot(...(f.x || []).slice(2, 4)) > 1e-3) {
        g.strokeStyle = "#1d2330"; g.lineWidth = 2; g.beginPath(); g.moveTo(px, py); g.lineTo(px + 2 * r * Math.cos(angle), py + 2 * r * Math.sin(angle)); g.stroke();
      }
    }
    legend(g, S.trails, col, (f.obstacles || []).some((o) => !names.has(o.name)), f.plan && f.plan.length);
    // scale bar
    g.fillStyle = "#1d2330"; g.fillRect(12, H - 26, step * s, 3); g.fillText(`${+step.toFixed(6)} m`, 12, H - 30);
  }
  function legend(g, trails, col, virtual, plan) {
    const rows = trails.slice(-4).map((t, i, a) => [COLORS[(t.trial - 1) % 10], `trial ${t.trial}${i === a.length - 1 ? " (now)" : ""}`, "solid"]);
    if (plan) rows.push([col, "predicted plan", "dash"]);
    if (virtual) rows.push(["#d62728", "reported obstacle", "dot"]);
    rows.push(["#4d4d4d", "seen / unseen obstacle", "obst"]);
    g.font = "12px system-ui"; const w = 170, h = 8 + rows.length * 17;
    g.fillStyle = "rgba(255,255,255,0.85)"; g.fillRect(8, 8, w, h); g.strokeStyle = "#dfe3ea"; g.lineWidth = 1; g.strokeRect(8, 8, w, h);
    rows.forEach(([c, label, kind], i) => {
      const y = 22 + i * 17; g.strokeStyle = c; g.lineWidth = 2;
      g.setLineDash(kind === "dash" ? [4, 3] : kind === "dot" ? [2, 3] : []);
      if (kind === "obst") { g.fillStyle = "rgba(77,77,77,0.35)"; g.beginPath(); g.arc(20, y - 4, 5, 0, 7); g.fill(); g.setLineDash([3, 2]); g.lineWidth = 1; g.beginPath(); g.arc(34, y - 4, 5, 0, 7); g.stroke(); }
      else { g.beginPath(); g.moveTo(14, y - 4); g.lineTo(40, y - 4); g.stroke(); }
      g.setLineDash([]); g.fillStyle = "#1d2330"; g.fillText(label, 48, y);
    });
  }
  function star(g, x, y, r, color) {
    g.fillStyle = color; g.beginPath();
    for (let k = 0; k < 10; k++) { const a = -Math.PI / 2 + k * Math.PI / 5, rr = k % 2 ? r * 0.45 : r; g.lineTo(x + rr * Math.cos(a), y + rr * Math.sin(a)); }
    g.closePath(); g.fill();
  }

  // ---- speech --------------------------------------------------------------------------
  function setupSpeech() {
    const SR = window.SpeechRecognition || window.webkitSpeechRecognition, mic = $("mic");
    if (!SR) { mic.hidden = true; return; }
    mic.hidden = false; let rec = null;
    mic.onclick = () => {
      if (rec) { rec.stop(); return; }
      rec = new SR(); rec.lang = "en-US"; rec.interimResults = false; rec.maxAlternatives = 1;
      rec.onresult = (ev) => { const r = ev.results[ev.results.length - 1]; const t = r[0].transcript; $("prompt").value = ""; sendPrompt(t, "voice"); };
      rec.onerror = (ev) => showError("speech recognition: " + (ev.error || "error"));
      rec.onend = () => { rec = null; mic.classList.remove("listening"); };
      mic.classList.add("listening"); rec.start();
    };
  }

  // ---- wiring --------------------------------------------------------------------------
  document.addEventListener("DOMContentLoaded", () => {
    for (const b of document.querySelectorAll("[data-action]")) b.onclick = () => send({ type: "control", action: b.dataset.action });
    for (const b of document.querySelectorAll("[data-say]")) b.onclick = () => sendPrompt(b.dataset.say, "console");
    $("speed").onchange = (e) => send({ type: "speed", factor: parseFloat(e.target.value) });
    $("config").onchange = (e) => { if (e.target.value !== S.config) send({ type: "switch", config: e.target.value }); };
    $("prompt-form").onsubmit = (e) => { e.preventDefault(); const v = $("prompt").value; $("prompt").value = ""; sendPrompt(v, "console"); };
    if (!("speechSynthesis" in window)) $("speak-replies").parentElement.hidden = true;
    setupSpeech(); connect(); requestAnimationFrame(draw);
  });
})();

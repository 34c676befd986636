// The built-in page of hybrid-live (docs/live.md): connects to the feed (Foxglove WebSocket protocol,
// subprotocol foxglove.sdk.v1), subscribes to the channels it draws (config.json's "shown"), decodes the CDR messages (cdr.js) and draws the
// building's elevation, drifts and forces against their limits, the ground acceleration and the status lights.
"use strict";
const live = { cfg: null, channels: {}, subs: {}, count: 0, last: {}, ag: [], status: {}, t: null,
               lastStatusWall: 0, lastCmdWall: 0, realtime: {}, lastRealtimeWall: 0, realtimeOnTime: false };
window.hybridLive = live;  // for tests and the console

function el(id) { return document.getElementById(id); }
function fmt(v) { return (v === null || v === undefined || !isFinite(v)) ? "-" : Number(v).toPrecision(4); }
function topicOf(key) { return live.cfg.topics[key]; }

async function start() {
  live.cfg = await (await fetch("config.json")).json();
  el("model").textContent = `${live.cfg.model} (${live.cfg.units})`;
  if (live.cfg.replay) setupReplay();
  connect();
  requestAnimationFrame(draw);
}

function connect() {
  const ws = new WebSocket(`ws://${location.hostname}:${live.cfg.ws_port}`, [live.cfg.subprotocol]);
  ws.binaryType = "arraybuffer";
  let nextSub = 1;
  ws.onopen = () => { el("link").textContent = "connected"; };
  ws.onclose = () => { el("link").textContent = "disconnected"; setTimeout(connect, 1000); };
  live.ws = ws;
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") {
      const msg = JSON.parse(ev.data);
      if (msg.op === "advertise") {
        const subs = [];
        const shown = new Set(live.cfg.shown);
        for (const ch of msg.channels) {
          live.channels[ch.id] = ch;
          if (!shown.has(ch.topic)) continue;  // not drawn: not sent
          const id = nextSub++;
          live.subs[id] = ch;
          subs.push({ id: id, channelId: ch.id });
        }
        ws.send(JSON.stringify({ op: "subscribe", subscriptions: subs }));
      }
      return;
    }
    const view = new DataView(ev.data);
    if (view.getUint8(0) !== 1) return;  // message data
    const ch = live.subs[view.getUint32(1, true)];
    if (!ch) return;
    const decoded = decodeCdr(ch.schemaName, new Uint8Array(ev.data, 13));
    if (decoded) onMessage(ch.topic, decoded);
  };
}

function unsubscribe(topic) {  // a channel no longer drawn: the feed stops reading it (docs/live.md)
  const ids = Object.keys(live.subs).filter((id) => live.subs[id].topic === topic).map(Number);
  if (!ids.length || !live.ws || live.ws.readyState !== WebSocket.OPEN) return;
  ids.forEach((id) => { delete live.subs[id]; });
  live.ws.send(JSON.stringify({ op: "unsubscribe", subscriptionIds: ids }));
}

function onMessage(topic, m) {
  live.count++;
  live.last[topic] = m;
  // once the true response comes, the floors are drawn from it for good (floors()): the sensors, its fallback,
  // are no longer needed (a 1 kHz topic the feed then does not read)
  if (topic === topicOf("structure/response")) unsubscribe(topicOf("structure/sensors"));
  if (topic === topicOf("structure/response")) {  // run time: from the first sample (again when stamps go back)
    if (live.t0 === undefined || m.header.stamp < live.tLast) live.t0 = m.header.stamp;
    live.tLast = m.header.stamp;
    live.t = m.header.stamp - live.t0;
  }
  if (topic === topicOf("structure/ground_acceleration")) {
    live.ag.push([m.header.stamp, m.accel.linear.x]);
    while (live.ag.length > 2 && live.ag[live.ag.length - 1][0] - live.ag[0][0] > 10) live.ag.shift();
    if (live.ag.length > 1 && live.ag[live.ag.length - 1][0] < live.ag[live.ag.length - 2][0]) live.ag = [live.ag.pop()];
  }
  if (topic === topicOf("actuators/command") || topic === topicOf("controller/shadow_command")) live.lastCmdWall = Date.now();
  if (topic === topicOf("controller/status") && m.status.length) {
    live.status = Object.fromEntries(m.status[0].values.map((kv) => [kv.key, kv.value]));
    live.lastStatusWall = Date.now();
  }
  if (topic === topicOf("structure/realtime_status") && m.status.length) {  // the plant's count
    live.realtime = Object.fromEntries(m.status[0].values.map((kv) => [kv.key, kv.value]));
    live.lastRealtimeWall = Date.now();
    // on time now: every sample since the previous status had its command applied in time (level OK); a status
    // that counts no new sample (the record's last) leaves the light as it was
    if (parseInt(live.realtime.interval_samples, 10) > 0) live.realtimeOnTime = m.status[0].level === 0;
  }
}

function floors() {  // q (relative displacement) per floor, from the true response or else the sensors
  const r = live.last[topicOf("structure/response")];
  if (r) return r.position;
  const s = live.last[topicOf("structure/sensors")];
  if (!s) return null;
  return s.name.map((n, i) => [n, s.position[i]]).filter(([n]) => n.endsWith(".position")).map(([, v]) => v);
}

function forces() {  // story forces by actuator name: the command, or the shadow command when not armed
  const mode = live.status.mode;
  const c = live.last[topicOf(mode === "shadow" ? "controller/shadow_command" : "actuators/command")]
         || live.last[topicOf("actuators/command")];
  const out = {};
  if (c) c.name.forEach((n, i) => { out[n] = c.effort[i]; });
  return out;
}

function lights() {
  const st = live.status, fresh = Date.now() - live.lastStatusWall < 3000;
  const mode = fresh ? st.mode : undefined;
  const period_us = live.cfg.sample_rate ? 1e6 / live.cfg.sample_rate : Infinity;
  const p99 = parseFloat(st["latency_us.p99"]);
  const rt = live.realtime, rtFresh = Date.now() - live.lastRealtimeWall < 3000;
  // the plant's own count when it publishes one (structure/realtime_status), else the controller's view
  const onTime = rtFresh ? live.realtimeOnTime
               : fresh && st.state === "running" && !st.rate_warning && (!isFinite(p99) || p99 < period_us)
                 && Date.now() - live.lastCmdWall < 1000;
  const set = (id, on) => { el("light-" + id).dataset.on = on ? "1" : "0"; };
  set("armed", mode === "armed"); set("shadow", mode === "shadow" || mode === "disarming");
  set("safe_hold", mode === "safe_hold" || (fresh && st.state === "safe_hold")); set("on_time", onTime);
  el("mode").textContent = mode || "-"; el("state").textContent = fresh ? (st.state || "-") : "-";
  const rows = Object.entries(st).filter(([k]) => /^(latency_us|count\.|faults|samples|commands|measured_rate|hold_reason|design_id)/.test(k));
  el("status-table").innerHTML = rows.map(([k, v]) => `<tr><td>${k}</td><td>${v}</td></tr>`).join("");
  const frac = parseFloat(rt.on_time_fraction);
  el("on-time").textContent = isFinite(frac) ? `${(100 * frac).toFixed(3)} %` : "-";
  const age = (v) => (v === undefined || v === "" ? "-" : `${v} samples`);
  const rtRows = rt.samples === undefined ? [] : [
    ["on time so far", `${el("on-time").textContent} (${rt.commands_on_time} of ${rt.samples} samples)`],
    ["late / missing", `${rt.commands_late} / ${rt.commands_missing}`],
    ["command age (last / max)", `${age(rt.command_age_samples)} / ${age(rt.max_command_age_samples)}`],
    ["safe hold episodes", rt.safe_hold_episodes], ["tick overruns", rt.tick_overruns],
    ["samples taken late", rt.samples_late]];
  el("realtime-table").innerHTML = rtRows.map(([k, v]) => `<tr><td>${k}</td><td>${v}</td></tr>`).join("");
}

function bars(canvas, values, limits, labels) {
  const ctx = canvas.getContext("2d"), W = canvas.width, H = canvas.height, n = values.length;
  ctx.clearRect(0, 0, W, H);
  const rowH = H / Math.max(n, 1), x0 = 70, span = (W - x0 - 10) / 2, mid = x0 + span;
  ctx.font = "11px sans-serif";
  for (let i = 0; i < n; i++) {
    const y = i * rowH, lim = limits[i], v = values[i];
    const scale = lim ? span / (1.2 * lim) : span / Math.max(1e-12, ...values.map(Math.abs));
    ctx.fillStyle = "#222"; ctx.fillText(labels[i], 2, y + rowH / 2 + 4);
    ctx.fillStyle = (lim && Math.abs(v) > lim) ? "#d22" : "#37a";
    ctx.fillRect(Math.min(mid, mid + v * scale), y + 3, Math.abs(v * scale), rowH - 6);
    if (lim) { ctx.strokeStyle = "#d22"; ctx.beginPath(); for (const s of [-1, 1]) {
      ctx.moveTo(mid + s * lim * scale, y + 1); ctx.lineTo(mid + s * lim * scale, y + rowH - 1); } ctx.stroke(); }
  }
  ctx.strokeStyle = "#888"; ctx.beginPath(); ctx.moveTo(mid, 0); ctx.lineTo(mid, H); ctx.stroke();
}

function table(id, labels, values, limits) {
  el(id).innerHTML = labels.map((l, i) => `<tr><td>${l}</td><td id="${id}-${i + 1}"` +
    `${limits[i] && Math.abs(values[i]) > limits[i] ? ' class="over"' : ""}>${fmt(values[i])}</td>` +
    `<td>limit ${fmt(limits[i])}</td></tr>`).join("");
}

function drawElevation(q) {
  const c = el("elevation"), ctx = c.getContext("2d"), W = c.width, H = c.height, N = live.cfg.floors;
  ctx.clearRect(0, 0, W, H);
  const totalH = live.cfg.story_heights.reduce((a, b) => a + b, 0);
  // exaggerated so that the largest displacement seen so far moves a floor a quarter of the width
  if (q) live.peak = Math.max(live.peak || 0, ...q.map(Math.abs));
  const scale = (W / 4) / Math.max(live.peak || 0, 1e-3 * Math.max(...live.cfg.drift_limits));
  el("scale").textContent = fmt(scale / ((H - 40) / totalH));
  const yOf = (z) => H - 20 - z / totalH * (H - 40), x0 = W / 2;
  let z = 0; const pts = [[x0, yOf(0)]];
  for (let i = 0; i < N; i++) { z += live.cfg.story_heights[i]; pts.push([x0 + (q ? q[i] : 0) * scale, yOf(z)]); }
  ctx.strokeStyle = "#555"; ctx.lineWidth = 3;
  ctx.beginPath(); ctx.moveTo(x0 - 60, yOf(0)); ctx.lineTo(x0 + 60, yOf(0)); ctx.stroke();
  for (const s of [-50, 50]) { ctx.beginPath(); pts.forEach(([x, y], i) => i ? ctx.lineTo(x + s, y) : ctx.moveTo(x + s, y)); ctx.stroke(); }
  ctx.strokeStyle = "#37a"; ctx.lineWidth = 5;
  pts.slice(1).forEach(([x, y]) => { ctx.beginPath(); ctx.moveTo(x - 55, y); ctx.lineTo(x + 55, y); ctx.stroke(); });
  ctx.lineWidth = 1;
}

function drawGround() {
  const c = el("ground"), ctx = c.getContext("2d"), W = c.width, H = c.height, a = live.ag;
  ctx.clearRect(0, 0, W, H);
  ctx.strokeStyle = "#888"; ctx.beginPath(); ctx.moveTo(0, H / 2); ctx.lineTo(W, H / 2); ctx.stroke();
  if (a.length < 2) return;
  const t1 = a[a.length - 1][0], amax = Math.max(1e-12, ...a.map((p) => Math.abs(p[1])));
  ctx.strokeStyle = "#a52"; ctx.beginPath();
  a.forEach(([t, v], i) => { const x = W - (t1 - t) / 10 * W, y = H / 2 - v / amax * (H / 2 - 5);
    i ? ctx.lineTo(x, y) : ctx.moveTo(x, y); });
  ctx.stroke();
  el("ag").textContent = `${fmt(a[a.length - 1][1])} (peak shown ${fmt(amax)})`;
}

function draw() {
  const cfg = live.cfg, N = cfg.floors, q = floors();
  el("t").textContent = live.t === null ? "-" : live.t.toFixed(3); el("count").textContent = live.count;
  drawElevation(q);
  const drift = [], labels = [];
  for (let i = 0; i < N; i++) { drift.push(q ? q[i] - (i ? q[i - 1] : 0) : NaN); labels.push(`story ${i + 1}`); }
  bars(el("drift"), drift.map((v) => isFinite(v) ? v : 0), cfg.drift_limits, labels);
  table("drift-table", labels, drift, cfg.drift_limits);
  const f = forces(), names = cfg.actuators.map((a) => a.name), flim = cfg.actuators.map((a) => a.force_limit);
  const fv = names.map((n) => (n in f ? f[n] : NaN));
  bars(el("force"), fv.map((v) => isFinite(v) ? v : 0), flim, names);
  table("force-table", names, fv, flim);
  drawGround(); lights();
  requestAnimationFrame(draw);
}

function setupReplay() {
  el("replay").hidden = false;
  const send = async (command) => {
    const r = await fetch("control", { method: "POST", body: JSON.stringify({ command, speed: parseFloat(el("speed").value) }) });
    const st = await r.json();
    el("replay-state").textContent = st.error || `${st.playing ? "playing" : st.ended ? "ended" : "paused"} x${st.speed} (${st.index}/${st.count})`;
  };
  el("play").onclick = () => send("play"); el("pause").onclick = () => send("pause");
  el("speed").onchange = () => send("speed");
}

start();

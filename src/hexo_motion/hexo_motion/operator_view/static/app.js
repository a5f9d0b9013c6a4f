/* HEXO operator view: renders the server's snapshots (operator_view/core.py) with uPlot.
 *
 * window.hexoState is the page's state, for people and for the browser tests:
 *   connected, messages (snapshots received), renders, session ({kind, token, ...}), last (the
 *   latest snapshot), safety {state, reason, changedAt (Date.now() ms when state changed), history},
 *   counts {joints: {name: {measured, reference, band}}, phase: {leg: points}, adaptation: {leg: n}},
 *   reset {pending, result {ok, message, status}}, errors [].
 */
(function () {
  "use strict";
  const S = window.hexoState = {
    connected: false, messages: 0, renders: 0, session: null, last: null,
    safety: { state: null, reason: "", changedAt: null, history: [] },
    counts: { joints: {}, phase: {}, adaptation: {} },
    reset: { pending: false, result: null }, errors: []
  };
  const $ = (id) => document.getElementById(id);
  const charts = { joints: {}, strips: {}, convergence: null };
  const strikes = { left: [], right: [] };
  let ws = null, dragging = false;

  const STATE_CLASS = { "ACTIVE": "active", "HOLD": "hold", "SAFE STOP": "stop", "WAITING": "waiting", "NO STATUS": "unknown" };
  const fmt = (v, d = 3) => (v === null || v === undefined) ? "–" : Number(v).toFixed(d);
  const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));

  // ROS time: an epoch time as UTC clock time, a simulation's small time as seconds
  function clockText(t) {
    if (t === null || t === undefined) return "";
    if (t > 1e9) return new Date(t * 1000).toISOString().substring(11, 22) + " UTC";
    return `t = ${fmt(t, 2)} s`;
  }

  function width(el) { return Math.max(260, el.clientWidth - 4); }

  // ---------------------------------------------------------------- charts
  function jointChart(el, name) {
    const opts = {
      title: name, width: width(el), height: 180,
      scales: { x: { time: false, range: [0, 1] } },
      axes: [{ label: "phase" }, { label: "rad", size: 50 }],
      series: [
        {},
        { label: "-2σ", stroke: "rgba(37,99,235,.35)", width: 1 },
        { label: "+2σ", stroke: "rgba(37,99,235,.35)", width: 1 },
        { label: "ProMP mean", stroke: "rgba(37,99,235,.6)", dash: [4, 4], width: 1 },
        { label: "reference", stroke: "#2563eb", width: 2 },
        { label: "measured", stroke: "#dc2626", width: 2 },
        { label: "previous cycle", stroke: "rgba(220,38,38,.25)", width: 1 },
      ],
      bands: [{ series: [2, 1], fill: "rgba(37,99,235,.12)" }],
      legend: { live: false },
    };
    return new uPlot(opts, [[0], [null], [null], [null], [null], [null], [null]], el);
  }

  function stripChart(el, leg) {
    const opts = {
      width: width(el), height: 100,
      scales: { x: { time: false, range: [-6, 0] }, y: { range: [0, 1] } },
      axes: [{}, { size: 40, splits: [0, 0.5, 1] }],
      series: [{}, { label: "phase", stroke: "#2563eb", width: 2 }],
      legend: { show: false },
      hooks: { draw: [(u) => {
        const ctx = u.ctx; ctx.save(); ctx.strokeStyle = "#dc2626"; ctx.lineWidth = 2;
        for (const t of strikes[leg]) {
          const x = u.valToPos(t, "x", true);
          ctx.beginPath(); ctx.moveTo(x, u.bbox.top); ctx.lineTo(x, u.bbox.top + u.bbox.height); ctx.stroke();
        }
        ctx.restore();
      }] },
    };
    return new uPlot(opts, [[-6, 0], [null, null]], el);
  }

  function convergenceChart(el) {
    const opts = {
      width: width(el), height: 200, scales: { x: { time: false } },
      axes: [{ label: "update", incrs: [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000] }, { label: "R (rad)", size: 60 }],
      series: [{},
        { label: "left before", stroke: "rgba(22,163,74,.45)", width: 1, spanGaps: true },
        { label: "left after", stroke: "#16a34a", width: 2, spanGaps: true },
        { label: "right before", stroke: "rgba(147,51,234,.45)", width: 1, spanGaps: true },
        { label: "right after", stroke: "#9333ea", width: 2, spanGaps: true }],
      legend: { live: false },
    };
    return new uPlot(opts, [[0], [null], [null], [null], [null]], el);
  }

  function setup(first) {
    const box = $("joints");
    for (const name of first.joint_names) {
      const div = document.createElement("div"); div.className = "joint"; div.id = "joint-" + name;
      box.appendChild(div);
      charts.joints[name] = jointChart(div, name);
    }
    for (const leg of ["left", "right"]) {
      const el = document.querySelector(`#leg-${leg} .strip`);
      charts.strips[leg] = stripChart(el, leg);
    }
    charts.convergence = convergenceChart($("convergence"));
    window.addEventListener("resize", () => {
      for (const [name, u] of Object.entries(charts.joints)) u.setSize({ width: width($("joint-" + name)), height: 180 });
      for (const leg of ["left", "right"]) {
        charts.strips[leg].setSize({ width: width(document.querySelector(`#leg-${leg} .strip`)), height: 100 });
      }
      charts.convergence.setSize({ width: width($("convergence")), height: 200 });
    });
  }

  // ---------------------------------------------------------------- rendering
  function renderSafety(s) {
    if (s.state !== S.safety.state) {
      const at = Date.now();
      S.safety.history.push({ state: s.state, reason: s.reason, at: at });
      if (S.safety.history.length > 100) S.safety.history.shift();
      S.safety.changedAt = at;
      S.safety.state = s.state;
    }
    S.safety.reason = s.reason;
    const box = $("safety");
    box.className = "safety " + (STATE_CLASS[s.state] || "unknown");
    $("safety-state").textContent = s.state;
    $("safety-reason").textContent = s.reason;
    const facts = [
      ["exoskeleton", s.arm_mode || "–"], ["commands", s.command_mode ? `${s.command_mode} (${fmt(s.command_age, 2)} s ago)` : "none"],
      ["reference", s.reference_status === null ? "–" : s.reference_status], ["status age", `${fmt(s.status_age, 2)} s`],
      ["envelope-limited ticks", s.envelope_limited_ticks], ["battery", s.battery_voltage === null ? "–" : `${s.battery_voltage} V`],
      ["operator resets", s.operator_resets === null ? "–" : s.operator_resets],
    ];
    $("safety-facts").innerHTML = facts.map(([k, v]) => `<span>${esc(k)} <b>${esc(v)}</b></span>`).join("");
    const trips = Object.entries(s.interlock_trips || {}).filter(([, n]) => n > 0);
    $("interlocks").innerHTML = trips.length ? trips.map(([k, n]) => `<span>${esc(k)} ${n}</span>`).join("") : "<span>none</span>";
    const rej = Object.entries(s.rejected || {}).filter(([, n]) => n > 0);
    $("rejected").innerHTML = rej.length ? rej.map(([k, n]) => `<span>${esc(k)} ${n}</span>`).join("") : "<span>none</span>";
    $("diagnostics").innerHTML = (s.diagnostics || []).slice(0, 12)
      .map((d) => `<li><b>${esc(d.level)}</b> ${esc(d.name)}: ${esc(d.message)}</li>`).join("");
    const live = S.session && S.session.kind === "live";
    $("reset-button").disabled = !live || S.reset.pending;
    const note = $("reset-note"), why = s.reset.why_not || "";
    note.textContent = !live ? "recording: no reset" :
      (s.reset.available ? "signed operator reset (asks for confirmation)" : "reset unavailable: " + why.split(": ")[0]);
    note.title = why;
    if (s.reset.last && !S.reset.result) showResetResult(s.reset.last.ok, s.reset.last.message, null);
  }

  function renderLegs(st) {
    for (const leg of ["left", "right"]) {
      const L = st.legs[leg]; if (!L) continue;
      const root = $("leg-" + leg);
      const fill = root.querySelector(".phasefill");
      fill.style.width = L.phase === null ? "0" : (100 * L.phase).toFixed(1) + "%";
      fill.classList.toggle("invalid", !L.valid);
      root.querySelector(".phasetext").textContent = L.phase === null ? "no phase" : `z = ${fmt(L.phase, 2)}${L.valid ? "" : " (invalid)"}`;
      root.querySelector(".legfacts").innerHTML = [
        ["cycle", L.cycle_index], ["cycle duration", `${fmt(L.cycle_duration, 2)} s`], ["rate", `${fmt(L.phase_rate, 2)} /s`],
        ["stance", L.in_stance ? "yes" : "no"], ["source", L.source || "–"], ["weights", (L.weights_version >= 0 ? `v${L.weights_version}` : "–") + (L.pending_version >= 0 ? ` (v${L.pending_version} pending)` : "")],
      ].map(([k, v]) => `<span>${esc(k)} <b>${esc(v)}</b></span>`).join("");
      strikes[leg] = L.strikes_t;
      charts.strips[leg].setData([L.strip_t.length ? L.strip_t : [-6, 0], L.strip_t.length ? L.strip_phase : [null, null]]);
      S.counts.phase[leg] = L.strip_t.length;
      root.querySelector(".strikes tbody").innerHTML = L.heel_strikes.slice(0, 5).map((h) =>
        `<tr class="${h.accepted ? "" : "rejected"}"><td>${h.accepted ? "accepted" : "rejected"}</td><td>${fmt(h.ago, 2)}</td>` +
        `<td>${fmt(h.cycle_duration, 2)}</td><td>${h.cycle_index}</td><td>${esc(h.reason || (h.cycle_valid ? "" : "cycle not valid"))}</td></tr>`).join("");
    }
  }

  function renderJoints(st) {
    for (const name of st.joint_names) {
      const J = st.joints[name], u = charts.joints[name];
      u.setData([st.x, J.band_lo, J.band_hi, J.band_mean, J.reference, J.measured, J.measured_prev]);
      S.counts.joints[name] = { measured: J.measured_points, reference: J.reference_points,
        previous: J.measured_prev_points, measured_total: J.measured_count, reference_total: J.reference_count,
        band: J.band_lo.filter((v) => v !== null).length, band_source: J.band_source };
    }
  }

  function renderAdaptation(st) {
    const A = st.adaptation, keys = new Set();
    for (const leg of ["left", "right"]) if (A[leg]) A[leg].update.forEach((k) => keys.add(k));
    const x = Array.from(keys).sort((a, b) => a - b);
    const col = (leg, what) => { const m = new Map(); if (A[leg]) A[leg].update.forEach((k, i) => m.set(k, A[leg][what][i]));
      return x.map((k) => m.has(k) ? m.get(k) : null); };
    if (x.length) charts.convergence.setData([x, col("left", "before"), col("left", "after"), col("right", "before"), col("right", "after")]);
    const facts = [];
    for (const leg of ["left", "right"]) {
      const a = A[leg]; S.counts.adaptation[leg] = a ? a.update.length : 0;
      if (a && a.last) facts.push(`<span>${leg}: update <b>${a.last.update}</b> (cycle ${a.last.cycle}) R ${fmt(a.last.before, 4)} &rarr; <b>${fmt(a.last.after, 4)}</b>${a.last.converged ? " converged" : ""}</span>`);
    }
    $("adaptation-facts").innerHTML = facts.join("") || "<span class='muted'>no update yet</span>";
  }

  function renderBag(st) {
    const b = st.bag; if (!b) return;
    $("bagbar").classList.remove("hidden");
    const slider = $("slider");
    slider.max = b.duration;
    if (!dragging) slider.value = b.position;
    $("bagtime").textContent = `${fmt(b.position, 2)} / ${fmt(b.duration, 2)} s`;
    $("play").innerHTML = b.playing ? "&#10074;&#10074; pause" : "&#9654; play";
    const sel = $("rate");
    if (!sel.options.length) for (const r of b.rates) { const o = document.createElement("option"); o.value = r; o.textContent = r + "x"; sel.appendChild(o); }
    if (document.activeElement !== sel) sel.value = String(b.rate);
  }

  // The safety banner is updated on every snapshot, at once; the plots are drawn once per animation
  // frame from the latest snapshot only, so a slow machine skips frames instead of queueing them
  // (a queue would delay the safety state too).
  let pending = null, scheduled = false;
  function draw() {
    scheduled = false;
    const st = pending; pending = null;
    if (!st) return;
    try {
      renderLegs(st); renderJoints(st); renderAdaptation(st); renderBag(st);
      $("clock").textContent = st.kind === "bag" ? clockText(st.t) + " (recorded)" : clockText(st.t);
      S.renders++;
    } catch (e) { S.errors.push(String(e)); if (S.errors.length > 20) S.errors.shift(); }
  }
  function render(st) {
    if (!S.last) setup(st);
    S.last = st;
    try { renderSafety(st.safety); } catch (e) { S.errors.push(String(e)); }
    pending = st;
    if (!scheduled) {
      scheduled = true;
      requestAnimationFrame(draw);
      setTimeout(() => { if (scheduled) draw(); }, 250);   // a hidden tab gets no animation frames
    }
  }

  // ---------------------------------------------------------------- transport
  function connect() {
    ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
    ws.onopen = () => { S.connected = true; $("conn").className = "conn on"; $("conn").textContent = S.session && S.session.kind === "bag" ? "connected" : "live link"; };
    ws.onclose = () => { S.connected = false; $("conn").className = "conn off"; $("conn").textContent = "offline";
      setTimeout(connect, 500); };
    ws.onmessage = (ev) => { S.messages++; render(JSON.parse(ev.data)); };
  }
  function send(cmd) { if (ws && ws.readyState === 1) ws.send(JSON.stringify(cmd)); }

  function showResetResult(ok, message, status) {
    S.reset.result = { ok: ok, message: message, status: status };
    const el = $("reset-result");
    el.className = "reset-result" + (ok ? "" : " refused");
    const text = String(message), short = text.split(": create one")[0];
    el.textContent = (ok ? "Reset done: " : "Reset REFUSED: ") + (short.length > 200 ? short.slice(0, 200) + "…" : short);
    el.title = text;
  }

  function doReset() {
    $("modal").classList.add("hidden");
    S.reset.pending = true; $("reset-button").disabled = true;
    $("reset-result").textContent = "reset sent, waiting for the bridge…";
    fetch("/api/reset", { method: "POST", headers: { "Content-Type": "application/json", "X-Hexo-Token": S.session.token },
      body: JSON.stringify({ confirm: true, reason: $("reset-reason").value }) })
      .then((r) => r.json().then((j) => showResetResult(!!j.ok, j.message, r.status)))
      .catch((e) => showResetResult(false, "no answer from the operator view: " + e, null))
      .finally(() => { S.reset.pending = false; });
  }

  function wire() {
    $("reset-button").addEventListener("click", () => { $("modal").classList.remove("hidden"); $("reset-reason").focus(); });
    $("reset-cancel").addEventListener("click", () => $("modal").classList.add("hidden"));
    $("reset-confirm").addEventListener("click", doReset);
    const slider = $("slider");
    slider.addEventListener("input", () => { dragging = true; send({ cmd: "seek", t: parseFloat(slider.value) }); });
    slider.addEventListener("change", () => { dragging = false; send({ cmd: "seek", t: parseFloat(slider.value) }); });
    $("play").addEventListener("click", () => send({ cmd: S.last && S.last.bag && S.last.bag.playing ? "pause" : "play" }));
    $("rate").addEventListener("change", () => send({ cmd: "rate", value: parseFloat($("rate").value) }));
  }

  fetch("/api/session").then((r) => r.json()).then((sess) => {
    S.session = sess;
    $("source").textContent = (sess.kind === "bag" ? "bag: " : "") + (sess.title || sess.kind);
    document.title = "HEXO operator view – " + (sess.kind === "bag" ? "bag" : "live");
    wire(); connect();
  }).catch((e) => S.errors.push("session: " + e));
})();

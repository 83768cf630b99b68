// hybrid-sched view: the map with the AGVs moving over time, the Gantt chart, conflicts and late tasks.
// Everything it draws comes from the JSON in <script id="data"> (hybrid_sched/view.py writes it); nothing is fetched.
(function () {
  "use strict";
  const D = JSON.parse(document.getElementById("data").textContent);
  const meta = D.meta, M = D.map, AGVS = D.agvs, TASKS = D.tasks, CONFLICTS = D.conflicts;
  const PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
    "#17becf", "#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#e6550d", "#31a354",
    "#756bb1", "#636363", "#6baed6"];
  const KIND_COLORS = ["#9ecae1", "#dddddd", "#fdae6b", "#3182bd", "#e6550d", "#c6dbef"];
  const KIND_LABELS = ["travel empty", "waiting (release or traffic)", "pickup service", "travel loaded",
    "delivery service", "moves after the last task"];
  const RED = "#ff0000";
  const unit = meta.time_unit;
  const horizon = Math.max(meta.horizon || 0, 1e-9);
  const $ = (id) => document.getElementById(id);
  const fmt = (x) => (x === null || x === undefined) ? "-" : (Number.isInteger(x) ? String(x)
    : Number(x.toPrecision(Math.abs(x) >= 1e5 ? 9 : 6)).toString());
  const color = (a) => PALETTE[a % PALETTE.length];

  // -- decoded paths: per AGV, node numbers and absolute times of its waypoints --------------------------
  for (const agv of AGVS) {
    const w = agv.waypoints, n = w.length / 2;
    agv.nodes = new Int32Array(n);
    agv.times = new Float64Array(n);
    let t = 0;
    for (let i = 0; i < n; i++) {
      agv.nodes[i] = w[2 * i];
      t += w[2 * i + 1];
      agv.times[i] = t;
    }
    if (n === 0) { agv.nodes = Int32Array.of(agv.start); agv.times = Float64Array.of(0); }
    agv.tasks = [];
  }
  TASKS.forEach((task, j) => { if (task.agv >= 0 && task.times) AGVS[task.agv].tasks.push(j); });
  for (const agv of AGVS) agv.tasks.sort((p, q) => TASKS[p].times[0] - TASKS[q].times[0]);

  function nodeXY(k) {
    if (M.kind === "grid") return [k % M.width, Math.floor(k / M.width)];
    return [M.x[k], M.y[k]];
  }

  function lastAtOrBefore(times, t) { // largest i with times[i] <= t, -1 when none
    let lo = 0, hi = times.length - 1, ans = -1;
    while (lo <= hi) {
      const mid = (lo + hi) >> 1;
      if (times[mid] <= t) { ans = mid; lo = mid + 1; } else hi = mid - 1;
    }
    return ans;
  }

  function position(agv, t) { // map coordinates of the AGV at time t (straight, constant speed between waypoints)
    const i = lastAtOrBefore(agv.times, t);
    if (i < 0) return nodeXY(agv.nodes[0]);
    if (i >= agv.nodes.length - 1) return nodeXY(agv.nodes[agv.nodes.length - 1]);
    const t0 = agv.times[i], t1 = agv.times[i + 1];
    const [x0, y0] = nodeXY(agv.nodes[i]), [x1, y1] = nodeXY(agv.nodes[i + 1]);
    const f = t1 > t0 ? (t - t0) / (t1 - t0) : 1;
    return [x0 + (x1 - x0) * f, y0 + (y1 - y0) * f];
  }

  function loadState(agv, t) { // 0 empty, 1 in service, 2 loaded
    for (const j of agv.tasks) {
      const [ps, pe, ds, c] = TASKS[j].times;
      if (t < ps) return 0;
      if (t <= pe || (t >= ds && t <= c)) return 1;
      if (t < ds) return 2;
    }
    return 0;
  }

  // -- header, legend, lists ---------------------------------------------------------------------------
  const mt = meta.metrics || {};
  const figs = [["status", meta.status], ["objective", fmt(meta.objective)], ["bound", fmt(meta.bound)],
    ["makespan", fmt(mt.makespan)], ["mean completion", fmt(mt.mean_completion)],
    ["mean tardiness", fmt(mt.mean_tardiness)], ["distance", fmt(mt.distance)]];
  if (mt.conflicts !== undefined) figs.push(["conflicts", fmt(mt.conflicts)]);
  if (mt.execution_delay !== undefined) figs.push(["execution delay", fmt(mt.execution_delay)]);
  figs.push(["AGVs", AGVS.length], ["tasks", TASKS.length], ["map", M.kind + (M.kind === "grid" ?
    ` ${M.width} x ${M.height}` : ` ${M.x.length} nodes`)], ["conflicts mode", meta.conflicts_mode +
    (meta.conflicts_mode === "avoid" ? `, clearance ${fmt(meta.clearance)}` : "")]);
  $("figures").innerHTML = "";
  figs.forEach(([k, v], i) => {
    const s = document.createElement("span");
    s.innerHTML = (i ? " &middot; " : "") + k + " ";
    const b = document.createElement("b");
    b.textContent = v;
    s.appendChild(b);
    $("figures").appendChild(s);
  });
  $("notes").textContent = meta.notes.join(" ") + (meta.violations.length ? " Other broken constraints: " +
    meta.violations.map((v) => v.constraint + (v.task ? " (" + v.task + ")" : "")).join(", ") + "." : "");

  const legend = $("legend");
  KIND_LABELS.forEach((label, k) => {
    const d = document.createElement("div");
    d.innerHTML = `<span class="sw" style="background:${KIND_COLORS[k]}"></span>`;
    d.appendChild(document.createTextNode(label));
    legend.appendChild(d);
  });
  for (const [html, text] of [[`<span class="sw" style="background:#fff;border:2px solid ${RED}"></span>`,
    "late task (red tick: due time)"], [`<span class="sw" style="background:${RED}"></span>`,
    "conflict (map: red ring while it happens)"], ["&#9650; / &#9660; ", "pickup / delivery still to do"],
  ["&#9679; ", "AGV; black ring: loaded, grey ring: in service"]]) {
    const d = document.createElement("div");
    d.innerHTML = html;
    d.appendChild(document.createTextNode(text));
    legend.appendChild(d);
  }

  const LIST_MAX = 500;
  const conflictItems = [];
  $("nconf").textContent = CONFLICTS.length + (meta.timed ? "" : " (not checked: no timed paths)");
  CONFLICTS.forEach((c, i) => {
    if (i >= LIST_MAX) return;
    const li = document.createElement("li");
    const [a, b] = c.agvs, [ta, tb] = c.times;
    li.textContent = `${c.kind} at ${c.label}: ${AGVS[a].id} [${fmt(ta[0])}, ${fmt(ta[1])}] / ` +
      `${AGVS[b].id} [${fmt(tb[0])}, ${fmt(tb[1])}]`;
    li.dataset.conflict = i;
    li.addEventListener("click", () => { pause(); setTime(c.window[0]); });
    $("conflicts").appendChild(li);
    conflictItems.push(li);
  });
  if (CONFLICTS.length > LIST_MAX) {
    const li = document.createElement("li");
    li.className = "more";
    li.textContent = `... and ${CONFLICTS.length - LIST_MAX} more`;
    $("conflicts").appendChild(li);
  }
  const late = TASKS.map((t, j) => j).filter((j) => TASKS[j].tardiness > 0);
  $("nlate").textContent = late.length;
  late.slice(0, LIST_MAX).forEach((j) => {
    const t = TASKS[j];
    const li = document.createElement("li");
    li.textContent = `${t.id} (${AGVS[t.agv].id}): completion ${fmt(t.times[3])} > due ${fmt(t.due)}, ` +
      `tardiness ${fmt(t.tardiness)}`;
    li.dataset.task = j;
    li.addEventListener("click", () => { pause(); setTime(t.times[3]); });
    $("late").appendChild(li);
  });
  if (late.length > LIST_MAX) {
    const li = document.createElement("li");
    li.className = "more";
    li.textContent = `... and ${late.length - LIST_MAX} more`;
    $("late").appendChild(li);
  }

  // -- the map ---------------------------------------------------------------------------------------------
  const dpr = window.devicePixelRatio || 1;
  const mapCanvas = $("map"), mctx = mapCanvas.getContext("2d");
  let world, scale, offX, offY, cssW, cssH;
  const yUp = M.kind !== "grid";  // grids: row 0 on top; graph and euclidean coordinates: y up (as the PNG plot)
  (function bounds() {
    if (M.kind === "grid") { world = [-0.5, -0.5, M.width - 0.5, M.height - 0.5]; return; }
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    for (let i = 0; i < M.x.length; i++) {
      x0 = Math.min(x0, M.x[i]); x1 = Math.max(x1, M.x[i]); y0 = Math.min(y0, M.y[i]); y1 = Math.max(y1, M.y[i]);
    }
    const pad = Math.max(x1 - x0, y1 - y0, 1) * 0.04;
    world = [x0 - pad, y0 - pad, x1 + pad, y1 + pad];
  })();
  const cell = M.kind === "grid" ? 1 : typicalSpacing();
  function typicalSpacing() { // half the median edge length (graphs), or a share of the extent
    const e = M.edges || [];
    if (e.length) {
      const ls = e.slice(0, 2000).map(([u, v]) => Math.hypot(M.x[u] - M.x[v], M.y[u] - M.y[v])).sort((p, q) => p - q);
      return Math.max(ls[ls.length >> 1], 1e-9);
    }
    return Math.max(world[2] - world[0], world[3] - world[1]) / Math.max(8, Math.sqrt(M.x.length) * 2);
  }
  function toCanvas(x, y) {
    return [offX + (x - world[0]) * scale, yUp ? offY + (world[3] - y) * scale : offY + (y - world[1]) * scale];
  }
  let background = null;
  function layoutMap() {
    const box = $("mapbox");
    cssW = Math.max(300, box.clientWidth - 2);
    const ww = world[2] - world[0], wh = world[3] - world[1];
    cssH = Math.min(640, Math.max(200, cssW * wh / ww));
    scale = Math.min(cssW / ww, cssH / wh);
    offX = (cssW - ww * scale) / 2;
    offY = (cssH - wh * scale) / 2;
    mapCanvas.style.width = cssW + "px";
    mapCanvas.style.height = cssH + "px";
    mapCanvas.width = Math.round(cssW * dpr);
    mapCanvas.height = Math.round(cssH * dpr);
    background = document.createElement("canvas");
    background.width = mapCanvas.width;
    background.height = mapCanvas.height;
    const b = background.getContext("2d");
    b.setTransform(dpr, 0, 0, dpr, 0, 0);
    b.fillStyle = "#ffffff";
    b.fillRect(0, 0, cssW, cssH);
    if (M.kind === "grid") {
      b.fillStyle = "#555555";
      for (let r = 0; r < M.height; r++) {
        const row = M.rows[r];
        let c = 0;
        while (c < M.width) { // one rectangle per run of blocked cells
          if (row[c] !== "@") { c++; continue; }
          let e = c;
          while (e < M.width && row[e] === "@") e++;
          const [px, py] = toCanvas(c - 0.5, r - 0.5);
          b.fillRect(px, py, (e - c) * scale + 0.5, scale + 0.5);
          c = e;
        }
      }
      if (scale >= 8) { // faint cell lines on small grids
        b.strokeStyle = "#eeeeee";
        b.lineWidth = 1;
        b.beginPath();
        for (let c = 0; c <= M.width; c++) { const [px] = toCanvas(c - 0.5, 0); b.moveTo(px, offY); b.lineTo(px, offY + M.height * scale); }
        for (let r = 0; r <= M.height; r++) { const [, py] = toCanvas(0, r - 0.5); b.moveTo(offX, py); b.lineTo(offX + M.width * scale, py); }
        b.stroke();
      }
    } else {
      if (M.edges) {
        b.strokeStyle = "#bbbbbb";
        b.lineWidth = 1;
        b.beginPath();
        for (const [u, v] of M.edges) {
          const p = toCanvas(M.x[u], M.y[u]), q = toCanvas(M.x[v], M.y[v]);
          b.moveTo(p[0], p[1]);
          b.lineTo(q[0], q[1]);
        }
        b.stroke();
      }
      b.fillStyle = "#999999";
      const r = Math.max(1, Math.min(3, cell * scale * 0.08));
      for (let i = 0; i < M.x.length; i++) {
        const [px, py] = toCanvas(M.x[i], M.y[i]);
        b.fillRect(px - r, py - r, 2 * r, 2 * r);
      }
    }
    // where conflicts happen, faintly, at all times
    b.strokeStyle = "rgba(255,0,0,0.35)";
    b.lineWidth = 1.5;
    for (const c of CONFLICTS) {
      const [px, py] = conflictXY(c);
      b.beginPath();
      b.arc(px, py, agvRadius() * 1.5, 0, 2 * Math.PI);
      b.stroke();
    }
  }
  function agvRadius() { return Math.max(3, Math.min(12, cell * scale * 0.42)); }
  function conflictXY(c) {
    if (c.edge) {
      const p = nodeXY(c.edge[0]), q = nodeXY(c.edge[1]);
      return toCanvas((p[0] + q[0]) / 2, (p[1] + q[1]) / 2);
    }
    return toCanvas(...nodeXY(c.node));
  }
  function conflictActive(c, t) {
    const tol = horizon / 400;
    const hi = c.window[1] === null ? Infinity : c.window[1];
    return t >= c.window[0] - tol && t <= hi + tol;
  }
  function triangle(ctx, x, y, s, up) {
    ctx.beginPath();
    ctx.moveTo(x, y + (up ? -s : s));
    ctx.lineTo(x - s, y + (up ? s : -s) * 0.8);
    ctx.lineTo(x + s, y + (up ? s : -s) * 0.8);
    ctx.closePath();
  }
  function drawMap(t) {
    mctx.setTransform(1, 0, 0, 1, 0, 0);
    mctx.drawImage(background, 0, 0);
    mctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const r = agvRadius();
    const s = Math.max(2.5, r * 0.6);
    // tasks still to do: pickup (up) until picked up, delivery (down) until completed
    TASKS.forEach((task) => {
      if (!task.times) return;
      const col = task.agv >= 0 ? color(task.agv) : "#000";
      const lateTask = task.tardiness > 0;
      if (t < task.times[1]) {
        const [px, py] = toCanvas(...nodeXY(task.pickup));
        triangle(mctx, px, py, s, true);
        mctx.fillStyle = t >= task.release ? col : "#ffffff";
        mctx.fill();
        mctx.strokeStyle = lateTask ? RED : col;
        mctx.lineWidth = lateTask ? 2 : 1;
        mctx.stroke();
      }
      if (t < task.times[3]) {
        const [px, py] = toCanvas(...nodeXY(task.delivery));
        triangle(mctx, px, py, s, false);
        mctx.fillStyle = "#ffffff";
        mctx.fill();
        mctx.strokeStyle = lateTask ? RED : col;
        mctx.lineWidth = lateTask ? 2 : 1;
        mctx.stroke();
      }
    });
    // the AGVs
    const label = AGVS.length <= 30 && r >= 5;
    AGVS.forEach((agv, a) => {
      const [x, y] = position(agv, t);
      const [px, py] = toCanvas(x, y);
      const state = loadState(agv, t);
      mctx.beginPath();
      mctx.arc(px, py, r, 0, 2 * Math.PI);
      mctx.fillStyle = color(a);
      mctx.fill();
      if (state) {
        mctx.lineWidth = Math.max(1.5, r * 0.25);
        mctx.strokeStyle = state === 2 ? "#000000" : "#999999";
        mctx.stroke();
      }
      if (label) {
        mctx.fillStyle = "#000";
        mctx.font = "11px system-ui, sans-serif";
        mctx.fillText(agv.id, px + r + 2, py - r);
      }
    });
    // conflicts happening now: a red ring (and the edge in red) on top of everything
    conflictItems.forEach((li) => li.classList.remove("active"));
    active = [];
    CONFLICTS.forEach((c, i) => {
      if (!conflictActive(c, t)) return;
      active.push(i);
      if (i < conflictItems.length) conflictItems[i].classList.add("active");
      const [px, py] = conflictXY(c);
      mctx.strokeStyle = RED;
      if (c.edge) {
        const p = toCanvas(...nodeXY(c.edge[0])), q = toCanvas(...nodeXY(c.edge[1]));
        mctx.lineWidth = 4;
        mctx.beginPath();
        mctx.moveTo(p[0], p[1]);
        mctx.lineTo(q[0], q[1]);
        mctx.stroke();
      }
      mctx.lineWidth = 3;
      mctx.beginPath();
      mctx.arc(px, py, r * 1.9, 0, 2 * Math.PI);
      mctx.stroke();
    });
  }
  let active = [];

  // -- the Gantt chart -------------------------------------------------------------------------------------
  const gCanvas = $("gantt"), gctx = gCanvas.getContext("2d");
  const G = { left: 70, right: 12, top: 8, axis: 26 };
  let rowH, gW, gH;
  function gx(t) { return G.left + (t / horizon) * (gW - G.left - G.right); }
  function layoutGantt() {
    gW = Math.max(400, $("ganttbox").clientWidth - 2);
    rowH = Math.max(3, Math.min(22, Math.floor(460 / Math.max(1, AGVS.length))));
    gH = G.top + rowH * AGVS.length + G.axis;
    gCanvas.style.width = gW + "px";
    gCanvas.style.height = gH + "px";
    gCanvas.width = Math.round(gW * dpr);
    gCanvas.height = Math.round(gH * dpr);
    $("cursor").style.height = gH + "px";
    const g = gctx;
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#ffffff";
    g.fillRect(0, 0, gW, gH);
    const bar = Math.max(2, rowH * 0.7);
    // time grid and axis
    const ticks = niceTicks(horizon);
    g.strokeStyle = "#eeeeee";
    g.fillStyle = "#444";
    g.font = "11px system-ui, sans-serif";
    g.lineWidth = 1;
    const yAxis = G.top + rowH * AGVS.length;
    for (const tk of ticks) {
      const x = gx(tk);
      g.beginPath(); g.moveTo(x, G.top); g.lineTo(x, yAxis); g.stroke();
      g.fillText(fmt(tk), x - 8, yAxis + 13);
    }
    g.fillText(`time [${unit}]`, gW - G.right - 60, yAxis + 24);
    AGVS.forEach((agv, a) => {
      const y = G.top + a * rowH + (rowH - bar) / 2;
      for (const [s, e, kind] of agv.segments) {
        g.fillStyle = KIND_COLORS[kind];
        g.fillRect(gx(s), y, Math.max(0.5, gx(e) - gx(s)), bar);
      }
      for (const j of agv.tasks) {
        const task = TASKS[j];
        const [ps, , , c] = task.times;
        const isLate = task.tardiness > 0;
        g.strokeStyle = isLate ? RED : "#666666";
        g.lineWidth = isLate ? (rowH >= 8 ? 2 : 1) : 0.5;
        g.strokeRect(gx(ps), y, Math.max(0.5, gx(c) - gx(ps)), bar);
        if (isLate && task.due !== null) {
          g.beginPath();
          g.moveTo(gx(task.due), y - 2);
          g.lineTo(gx(task.due), y + bar + 2);
          g.stroke();
        }
        if (rowH >= 14 && TASKS.length <= 80 && gx(c) - gx(ps) > 18) {
          g.fillStyle = isLate ? RED : "#000";
          g.fillText(task.id, gx(ps) + 2, y + bar - 3);
        }
      }
      if (rowH >= 8) {
        g.fillStyle = color(a);
        g.fillRect(2, y, 6, bar);
        g.fillStyle = "#000";
        g.font = `${Math.min(11, rowH - 1)}px system-ui, sans-serif`;
        g.fillText(agv.id, 11, y + bar - 1);
      }
    });
    // conflicts: a red mark on both AGVs' rows at the start of the clash
    g.fillStyle = RED;
    for (const c of CONFLICTS) {
      for (const a of c.agvs) {
        const y = G.top + a * rowH;
        const x = gx(c.window[0]);
        g.beginPath();
        g.moveTo(x, y + rowH * 0.5);
        g.lineTo(x - 4, y);
        g.lineTo(x + 4, y);
        g.closePath();
        g.fill();
        g.fillRect(x - 0.75, y, 1.5, rowH);
      }
    }
  }
  function niceTicks(h) {
    const raw = h / 8, p = Math.pow(10, Math.floor(Math.log10(raw)));
    const step = [1, 2, 5, 10].map((m) => m * p).find((s) => s >= raw) || raw;
    const out = [];
    for (let t = 0; t <= h + 1e-9; t += step) out.push(Number(t.toPrecision(12)));
    return out;
  }
  gCanvas.addEventListener("click", (ev) => {
    const rect = gCanvas.getBoundingClientRect();
    const f = (ev.clientX - rect.left - G.left) / (gW - G.left - G.right);
    setTime(Math.min(horizon, Math.max(0, f * horizon)));
  });

  // -- time: play, pause, scrub, speed ----------------------------------------------------------------------
  let t = 0, playing = false, lastFrame = null;
  const SPEEDS = [0.25, 0.5, 1, 2, 4, 8, 16, 32];
  const base = horizon / 30; // at 1x the whole plan plays in 30 s
  const speedSel = $("speed");
  for (const s of SPEEDS) {
    const o = document.createElement("option");
    o.value = s;
    o.textContent = s + "x";
    if (s === 1) o.selected = true;
    speedSel.appendChild(o);
  }
  function speed() { return base * parseFloat(speedSel.value); }
  function showSpeed() { $("speedinfo").textContent = `(${fmt(speed())} ${unit} of plan per second)`; }
  speedSel.addEventListener("change", showSpeed);
  const slider = $("slider");
  slider.max = horizon;
  slider.addEventListener("input", () => setTime(parseFloat(slider.value)));
  const playBtn = $("play");
  function play() {
    if (t >= horizon) setTime(0);
    playing = true;
    lastFrame = null;
    playBtn.textContent = "Pause";
    requestAnimationFrame(frame);
  }
  function pause() {
    playing = false;
    playBtn.textContent = "Play";
  }
  playBtn.addEventListener("click", () => (playing ? pause() : play()));
  document.addEventListener("keydown", (ev) => {
    if (ev.code === "Space" && ev.target.tagName !== "SELECT") { ev.preventDefault(); playing ? pause() : play(); }
  });
  function frame(now) {
    if (!playing) return;
    if (lastFrame !== null) {
      const next = t + ((now - lastFrame) / 1000) * speed();
      if (next >= horizon) { setTime(horizon); pause(); return; }
      setTime(next);
    }
    lastFrame = now;
    requestAnimationFrame(frame);
  }
  function setTime(x) {
    t = Math.min(horizon, Math.max(0, x));
    slider.value = t;
    $("clock").textContent = `t = ${t.toFixed(2)} / ${fmt(horizon)} ${unit}`;
    $("cursor").style.left = gx(t) + "px";
    drawMap(t);
  }
  function layout() { layoutMap(); layoutGantt(); setTime(t); }
  window.addEventListener("resize", layout);
  showSpeed();
  layout();

  // a small read-only handle for tests and the console
  window.hsView = {
    data: D,
    horizon: horizon,
    time: () => t,
    playing: () => playing,
    positions: () => AGVS.map((agv) => position(agv, t)),
    activeConflicts: () => active.slice(),
    conflictPixel: (i) => { const [px, py] = conflictXY(CONFLICTS[i]); return [px, py, agvRadius() * 1.9]; },
    setTime: setTime,
  };
  document.body.dataset.ready = "1";
})();

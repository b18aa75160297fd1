"""The viewer page's template: HTML, style and script in one string (``__TITLE__`` and ``__DATA__``, the
scene's JSON, are filled in by ``sgpred.viewer.page_html``). Plain SVG, no library, nothing fetched.

Layout (what the browser test relies on): a bar of ``BAR`` = 44 px at the top, and below it the map, an
SVG as wide as the window and as high as the rest; the scene's square extent is fitted into the map
and centred (scale = min(width / dx, height / dy)), north up.
"""

PAGE = r"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>__TITLE__</title>
<style>
  html, body { margin: 0; height: 100%; overflow: hidden; background: #fff;
               font: 13px/1.3 system-ui, -apple-system, "Segoe UI", sans-serif; color: #222; }
  #bar { position: fixed; top: 0; left: 0; right: 0; height: 44px; box-sizing: border-box;
         display: flex; align-items: center; gap: 10px; padding: 0 10px; white-space: nowrap;
         overflow: hidden; background: #f4f4f4; border-bottom: 1px solid #ddd; }
  #bar button { width: 34px; height: 28px; font-size: 15px; cursor: pointer; }
  #slider { flex: 1 1 200px; min-width: 80px; }
  #frameinfo { flex: none; font-variant-numeric: tabular-nums; }
  #toggles { flex: none; display: inline-flex; gap: 8px; }
  .toggle { display: inline-flex; align-items: center; gap: 3px; cursor: pointer; }
  .swatch { display: inline-block; width: 14px; height: 4px; border-radius: 2px; }
  #title { flex: 1 1 0; min-width: 0; color: #666; overflow: hidden; text-overflow: ellipsis; }
  #map { position: absolute; top: 44px; left: 0; display: block; }
  #tip { position: fixed; display: none; pointer-events: none; z-index: 9; max-width: 360px;
         background: rgba(255,255,255,0.96); border: 1px solid #bbb; border-radius: 4px;
         padding: 6px 8px; box-shadow: 0 2px 6px rgba(0,0,0,0.15); font-size: 12px; }
  #tip b { font-weight: 600; }
  #tip table { border-collapse: collapse; margin-top: 3px; }
  #tip td { padding: 0 6px 0 0; font-variant-numeric: tabular-nums; }
  .node, .edge { cursor: pointer; }
  .caption { font-size: 11px; paint-order: stroke; stroke: #fff; stroke-width: 3px;
             text-anchor: middle; pointer-events: none; }
</style>
</head>
<body>
<div id="bar">
  <button id="play" title="play / pause (space)">&#9654;</button>
  <input id="slider" type="range" min="0" value="0" step="1" aria-label="frame">
  <span id="frameinfo"></span>
  <span id="toggles"></span>
  <span id="title"></span>
</div>
<svg id="map" xmlns="http://www.w3.org/2000/svg">
  <defs id="defs"></defs>
  <g id="lanes"></g><g id="edges"></g><g id="nodes"></g>
</svg>
<div id="tip"></div>
<script type="application/json" id="sgpred-data">__DATA__</script>
<script>
"use strict";
const D = JSON.parse(document.getElementById("sgpred-data").textContent);
const S = D.style;
const BAR = 44;
const SVGNS = "http://www.w3.org/2000/svg";
const $ = (id) => document.getElementById(id);
const state = { index: 0, hidden: new Set(), node: null, timer: null };
let P = null;  // the projection of the current window
const zoom = { k: 1, x: 0, y: 0 };  // wheel zoom and drag pan over the fitted view (1, 0, 0: none)

function el(name, attrs, parent) {
  const e = document.createElementNS(SVGNS, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

function fmt(v, digits) { return v === null || v === undefined ? "–" : Number(v).toFixed(digits); }

function esc(s) {
  return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
}

function projection() {
  const W = window.innerWidth, H = Math.max(1, window.innerHeight - BAR);
  const [x0, x1, y0, y1] = D.extent;
  const s = Math.min(W / (x1 - x0), H / (y1 - y0));
  const ox = (W - s * (x1 - x0)) / 2, oy = (H - s * (y1 - y0)) / 2;
  return { W, H, s: s * zoom.k, x: (x) => zoom.x + zoom.k * (ox + (x - x0) * s),
           y: (y) => zoom.y + zoom.k * (oy + (y1 - y) * s) };
}

function readHash() {
  const p = new URLSearchParams(location.hash.slice(1));
  if (p.has("frame")) {
    const want = Number(p.get("frame"));
    let best = 0;
    D.frames.forEach((f, k) => {
      if (Math.abs(f.frame - want) < Math.abs(D.frames[best].frame - want)) best = k;
    });
    state.index = best;
  }
  state.hidden = new Set((p.get("hide") || "").split(",").filter((t) => S.edge_types.includes(t)));
  state.node = p.has("node") ? p.get("node") : null;
}

function writeHash() {
  let h = "frame=" + D.frames[state.index].frame;
  if (state.hidden.size) h += "&hide=" + S.edge_types.filter((t) => state.hidden.has(t)).join(",");
  if (state.node !== null) h += "&node=" + encodeURIComponent(state.node);
  history.replaceState(null, "", "#" + h);
}

function makeMarkers() {
  const defs = $("defs");
  for (const t of S.edge_types) {
    const m = el("marker", { id: "head-" + t, viewBox: "0 0 10 10", refX: "9", refY: "5",
      markerWidth: "7", markerHeight: "7", markerUnits: "userSpaceOnUse",
      orient: "auto-start-reverse" }, defs);
    el("path", { d: "M0,0 L10,5 L0,10 z", fill: S.edge_colours[t] }, m);
  }
}

function polyline(flat) {
  const pts = [];
  for (let k = 0; k < flat.length; k += 2) pts.push(P.x(flat[k]).toFixed(1) + "," + P.y(flat[k + 1]).toFixed(1));
  return pts.join(" ");
}

function drawLanes() {
  const g = $("lanes");
  g.replaceChildren();
  for (const b of D.lanes.bounds) el("polyline", { points: polyline(b), fill: "none", stroke: "#bbbbbb", "stroke-width": 1 }, g);
  for (const c of D.lanes.centers) el("polyline", { points: polyline(c), fill: "none", stroke: "#999999",
    "stroke-width": 0.8, "stroke-dasharray": "5 3" }, g);
}

function boxCorners(x, y, heading, length, width) {
  const c = Math.cos(heading || 0), s = Math.sin(heading || 0);
  return [[0.5, 0.5], [0.5, -0.5], [-0.5, -0.5], [-0.5, 0.5]].map(([a, b]) => {
    const lx = a * length, ly = b * width;
    return [x + lx * c - ly * s, y + lx * s + ly * c];
  });
}

function outline(n, k) {
  const role = n.role[k];
  if (S.role_outline[role]) return [S.role_outline[role].colour, S.role_outline[role].width * 1.2, null];
  if (n.ego[k]) return ["#000000", 1.6, null];
  return ["#555555", 0.8, n.label[k] === null ? "3 2" : null];
}

function drawEdges(f) {
  const g = $("edges"), n = f.nodes, e = f.edges;
  g.replaceChildren();
  const rows = e.i.map((_, k) => k).filter((k) => !state.hidden.has(e.type[k]));
  rows.sort((a, b) => S.edge_style[e.type[a]].z - S.edge_style[e.type[b]].z);
  const seen = new Map();
  for (const k of rows) {  // bends as render.EdgeTable.arcs: symmetric types straight, further rows of a pair bent more
    const i = e.i[k], j = e.j[k], t = e.type[k], symmetric = S.edge_style[t].symmetric;
    const key = Math.min(i, j) + ":" + Math.max(i, j);
    const count = seen.get(key) || 0;
    seen.set(key, count + 1);
    const rad = (symmetric ? 0 : 0.08) + 0.14 * count * (i < j ? 1 : -1);
    const gx = n.x[j] - n.x[i], gy = n.y[j] - n.y[i], norm = Math.hypot(gx, gy) || 1;
    const cut = Math.min(2.0, 0.3 * norm), ux = gx / norm, uy = gy / norm;
    const sx = n.x[i] + ux * cut, sy = n.y[i] + uy * cut, ex = n.x[j] - ux * cut, ey = n.y[j] - uy * cut;
    const cx = (sx + ex) / 2 + rad * (ey - sy), cy = (sy + ey) / 2 - rad * (ex - sx);
    const d = `M${P.x(sx).toFixed(1)},${P.y(sy).toFixed(1)} Q${P.x(cx).toFixed(1)},${P.y(cy).toFixed(1)} ${P.x(ex).toFixed(1)},${P.y(ey).toFixed(1)}`;
    const style = S.edge_style[t];
    const prob = Math.max(e.prob[k] ?? 1, e.prob_back[k] ?? 0);
    const grp = el("g", { class: "edge t-" + t, "data-row": k, "data-type": t,
      "data-i": D.tracks.id[n.track[i]], "data-j": D.tracks.id[n.track[j]], "data-both": e.both[k] }, g);
    const line = el("path", { d, fill: "none", stroke: S.edge_colours[t], "stroke-width": style.width * 1.5,
      "stroke-opacity": (style.opacity * (0.35 + 0.65 * Math.min(1, Math.max(0, prob)))).toFixed(3) }, grp);
    // a reciprocal pair of a symmetric type has no heads, of another type heads at both ends
    if (!(e.both[k] && symmetric)) line.setAttribute("marker-end", `url(#head-${t})`);
    if (e.both[k] && !symmetric) line.setAttribute("marker-start", `url(#head-${t})`);
    el("path", { d, fill: "none", stroke: "transparent", "stroke-width": 8 }, grp);  // a wider hover target
    grp.addEventListener("mousemove", (ev) => showTip(ev, edgeTip(f, k)));
    grp.addEventListener("mouseleave", hideTip);
  }
}

function drawNodes(f) {
  const g = $("nodes"), n = f.nodes;
  g.replaceChildren();
  for (let k = 0; k < n.x.length; k++) {
    const tr = n.track[k], id = D.tracks.id[tr];
    const corners = boxCorners(n.x[k], n.y[k], n.heading[k], D.tracks.length[tr], D.tracks.width[tr]);
    const pts = corners.map(([x, y]) => P.x(x).toFixed(1) + "," + P.y(y).toFixed(1)).join(" ");
    const grp = el("g", { class: "node", "data-track": id }, g);
    if (state.node === id) {
      const r = Math.max(D.tracks.length[tr], D.tracks.width[tr]) * P.s / 2 + 6;
      el("circle", { cx: P.x(n.x[k]), cy: P.y(n.y[k]), r, fill: "none", stroke: "#ffc400", "stroke-width": 4,
        class: "highlight" }, grp);
    }
    const [colour, width, dash] = outline(n, k);
    const box = el("polygon", { points: pts, fill: S.class_colours[n.kind[k]] || "#d9d9d9",
      "fill-opacity": n.label[k] === null ? S.unlabelled_alpha : 1, stroke: colour, "stroke-width": width }, grp);
    if (dash) box.setAttribute("stroke-dasharray", dash);
    if (n.heading[k] !== null) {
      el("line", { x1: P.x(corners[0][0]), y1: P.y(corners[0][1]), x2: P.x(corners[1][0]), y2: P.y(corners[1][1]),
        stroke: "#222222", "stroke-width": 2.6 }, grp);
    }
    const role = n.role[k];
    const caption = el("text", { x: P.x(n.x[k]), y: P.y(n.y[k]) - 9, class: "caption",
      fill: S.role_outline[role] ? S.role_outline[role].colour : "#000" }, grp);
    caption.textContent = (n.ego[k] ? "ego " : role === "focal" ? "focal " : "") + D.tracks.short[tr];
    grp.addEventListener("mousemove", (ev) => showTip(ev, nodeTip(f, k)));
    grp.addEventListener("mouseleave", hideTip);
    grp.addEventListener("click", () => { state.node = state.node === id ? null : id; writeHash(); draw(); });
  }
}

function nodeTip(f, k) {
  const n = f.nodes, tr = n.track[k];
  const marks = [n.kind[k], n.ego[k] ? "ego" : null, n.role[k] !== "none" ? n.role[k] : null,
    n.label[k] === null ? "no label" : null].filter(Boolean).join(" · ");
  let pred;
  if (D.run === null) pred = "<i>no run given (sgpred view --run NAME)</i>";
  else if (n.pred[k] === null) pred = `prediction <b>–</b> (run ${esc(D.run)} does not predict this node)`;
  else {
    const err = n.label[k] === null ? "" : ` · error ${fmt(n.pred[k] - n.label[k], 3)}`;
    pred = `prediction <b>${fmt(n.pred[k], 3)}</b> m/s² (${esc(D.run)})${err}`;
  }
  const feats = D.node_features.map((name, c) => `<tr><td>${esc(name)}</td><td>${fmt(n.features[k][c], 3)}</td></tr>`).join("");
  const deg = n.heading[k] === null ? "–" : fmt(n.heading[k] * 180 / Math.PI, 1) + "°";
  return `<b>track ${esc(D.tracks.id[tr])}</b> · ${esc(marks)}<br>` +
    `x ${fmt(n.x[k], 2)}, y ${fmt(n.y[k], 2)} m · speed ${fmt(n.speed[k], 2)} m/s · heading ${deg}<br>` +
    `label <b>${fmt(n.label[k], 3)}</b> m/s² · ${pred}<table>${feats}</table>`;
}

function edgeTip(f, k) {
  const n = f.nodes, e = f.edges, t = e.type[k];
  const a = D.tracks.id[n.track[e.i[k]]], b = D.tracks.id[n.track[e.j[k]]];
  const back = (v, d, unit) => (e.both[k] ? ` (${esc(b)} → ${esc(a)}: ${fmt(v, d)}${unit})` : "");
  const head = e.both[k] ? `${esc(a)} ↔ ${esc(b)}, both ways` : `${esc(a)} → ${esc(b)} (${esc(a)} hears ${esc(b)})`;
  return `<b style="color:${S.edge_colours[t]}">${t}</b> · ${head}<br>` +
    `distance <b>${fmt(e.dist[k], 2)}</b> m${back(e.dist_back[k], 2, " m")}<br>` +
    `probability <b>${fmt(e.prob[k], 3)}</b>${back(e.prob_back[k], 3, "")}`;
}

function showTip(ev, html) {
  const tip = $("tip");
  tip.innerHTML = html;
  tip.style.display = "block";
  const x = Math.min(ev.clientX + 14, window.innerWidth - tip.offsetWidth - 4);
  const y = Math.min(ev.clientY + 14, window.innerHeight - tip.offsetHeight - 4);
  tip.style.left = Math.max(0, x) + "px";
  tip.style.top = Math.max(0, y) + "px";
}

function pinnedTip() {  // the highlighted track's details, beside it (what a link with node= shows)
  const f = D.frames[state.index];
  const k = state.node === null ? -1 : f.nodes.track.findIndex((tr) => D.tracks.id[tr] === state.node);
  if (k < 0) return false;
  showTip({ clientX: P.x(f.nodes.x[k]) + 10, clientY: P.y(f.nodes.y[k]) + BAR + 10 }, nodeTip(f, k));
  return true;
}

function hideTip() { if (!pinnedTip()) $("tip").style.display = "none"; }

function makeToggles() {
  const box = $("toggles");
  for (const t of S.edge_types) {
    const label = document.createElement("label");
    label.className = "toggle";
    label.innerHTML = `<input type="checkbox" data-type="${t}"><span class="swatch" style="background:${S.edge_colours[t]}"></span>${t} <span class="count" data-type="${t}"></span>`;
    label.querySelector("input").addEventListener("change", (ev) => {
      if (ev.target.checked) state.hidden.delete(t); else state.hidden.add(t);
      writeHash();
      draw();
    });
    box.appendChild(label);
  }
}

function draw() {
  const f = D.frames[state.index];
  drawEdges(f);
  drawNodes(f);
  $("slider").value = state.index;
  const directed = f.edges.type.map((t, k) => 1 + f.edges.both[k]);
  const total = directed.reduce((a, b) => a + b, 0);
  $("frameinfo").textContent = `frame ${f.frame} · ${(f.t_ms / 1000).toFixed(1)} s · ${f.nodes.x.length} nodes, ${total} edges`;
  for (const input of document.querySelectorAll("#toggles input")) input.checked = !state.hidden.has(input.dataset.type);
  for (const span of document.querySelectorAll("#toggles .count")) {
    const t = span.dataset.type;
    span.textContent = String(f.edges.type.reduce((a, u, k) => a + (u === t ? 1 + f.edges.both[k] : 0), 0));
  }
  document.body.dataset.frame = f.frame;
  hideTip();
}

function layout() {
  P = projection();
  const map = $("map");
  map.setAttribute("width", P.W);
  map.setAttribute("height", P.H);
  drawLanes();
  draw();
}

function step(by) {
  state.index = (state.index + by + D.frames.length) % D.frames.length;
  writeHash();
  draw();
}

function period() {
  const dt = [];
  for (let k = 1; k < D.frames.length; k++) dt.push(D.frames[k].t_ms - D.frames[k - 1].t_ms);
  dt.sort((a, b) => a - b);
  return dt.length ? Math.max(20, dt[Math.floor(dt.length / 2)]) : 100;
}

function play() {
  if (state.timer !== null) { clearInterval(state.timer); state.timer = null; $("play").innerHTML = "&#9654;"; return; }
  state.timer = setInterval(() => step(1), period());
  $("play").innerHTML = "&#10074;&#10074;";
}

function zoomAndPan() {
  const map = $("map");
  let drag = null;
  map.addEventListener("wheel", (ev) => {
    ev.preventDefault();
    const k = Math.min(60, Math.max(1, zoom.k * Math.exp(-ev.deltaY * 0.0015)));
    const r = k / zoom.k, mx = ev.offsetX, my = ev.offsetY;  // the point under the cursor stays
    zoom.x = mx - r * (mx - zoom.x);
    zoom.y = my - r * (my - zoom.y);
    zoom.k = k;
    layout();
  }, { passive: false });
  map.addEventListener("mousedown", (ev) => { drag = { x: ev.clientX, y: ev.clientY, zx: zoom.x, zy: zoom.y }; });
  window.addEventListener("mousemove", (ev) => {
    if (drag === null || (ev.clientX === drag.x && ev.clientY === drag.y)) return;
    zoom.x = drag.zx + ev.clientX - drag.x;
    zoom.y = drag.zy + ev.clientY - drag.y;
    layout();
  });
  window.addEventListener("mouseup", () => { drag = null; });
  map.addEventListener("dblclick", () => { zoom.k = 1; zoom.x = 0; zoom.y = 0; layout(); });
}

function start() {
  readHash();
  $("title").textContent = `${D.scene} · ${D.dataset} · ${D.frames.length} frames` + (D.run ? ` · run ${D.run}` : "");
  $("title").title = "wheel: zoom · drag: pan · double-click: whole scene · click a participant: highlight";
  $("slider").max = D.frames.length - 1;
  $("slider").addEventListener("input", (ev) => { state.index = Number(ev.target.value); writeHash(); draw(); });
  $("play").addEventListener("click", play);
  document.addEventListener("keydown", (ev) => {
    if (ev.key === "ArrowRight") step(1);
    else if (ev.key === "ArrowLeft") step(-1);
    else if (ev.key === " ") { ev.preventDefault(); play(); }
  });
  window.addEventListener("hashchange", () => { readHash(); draw(); });
  window.addEventListener("resize", layout);
  makeMarkers();
  makeToggles();
  zoomAndPan();
  layout();
  document.body.dataset.ready = "1";
}

start();
</script>
</body>
</html>
"""

//! The HTML motion viewer: one self-contained file (inline JavaScript, no network, no
//! libraries) that animates the mocap skeleton beside or over the robot arm in 3-D.
//!
//! The positions are embedded as base64 of little-endian `f32` (x, y, z per point, frame-major),
//! decoded once on load; each animation frame draws only the current frame with a hand-written
//! perspective projection on a 2-D canvas, so a 10,000-frame motion stays smooth. Non-finite
//! coordinates are stored as NaN and the points (and the lines touching them) are skipped.
//!
//! Opening `viewer.html#frame=N` starts at frame N. For tests and tooling the page sets `window.viewerReady = true` after its first draw,
//! keeps `window.viewerFrame` (and the `data-viewer-frame` attribute of `<body>`) at the
//! current frame, and sets `<body data-viewer-status>` to `ok` once two animation frames have run
//! without an error, or to `error: <message>` if a script error happens. It logs nothing to
//! the console.

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::write_atomic;

/// Everything the viewer shows. Positions are in the robot frame, metres, z up.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewerData {
    pub title: String,
    /// Frames per second of the motion.
    pub fps: f64,
    pub frames: usize,
    /// One name per virtual marker (n of them).
    pub marker_names: Vec<String>,
    /// The parent of each virtual marker (a line is drawn to it); `None` for roots.
    pub marker_parents: Vec<Option<usize>>,
    /// Virtual-marker positions q, `[t * n + j]`.
    pub markers: Vec<[f64; 3]>,
    /// Number of robot joints M.
    pub robot_joints: usize,
    /// Joint positions from forward kinematics, `[t * M + m]`; the base is at the origin.
    pub robot: Vec<[f64; 3]>,
    /// Joint positions of the played-back (simulated) robot, same layout, when available.
    pub robot_simulated: Option<Vec<[f64; 3]>>,
    /// The legend label of that second arm (default "robot (simulated)"); `demo` shows the
    /// thesis mapping there beside an executable one.
    pub second_label: Option<String>,
    /// A line under the title: the robot, the verdict and the retiming.
    pub header: Option<String>,
    /// Height of the mounting plane, m, drawn as a plane under the arm (`None`: no floor).
    pub floor: Option<f64>,
    /// Per frame and link, 1 where the commanded link violates a position limit, the floor or
    /// another link (`[t * M + i]`); the viewer tints it red.
    pub link_violations: Option<Vec<u8>>,
    /// Per frame, the performer's time s(τ) the frame shows (§14: the human is drawn at s(τ)
    /// beside the arm at τ); `None` when frames are the performer's own.
    pub performer_s: Option<Vec<f64>>,
}

/// Writes the viewer for `data` to `path` (an `.html` file).
///
/// Errors when the arrays do not match `frames`, the marker count or `robot_joints`, when a
/// parent index is out of range, or when `fps` is not a positive, finite number.
pub fn write_viewer(path: &Path, data: &ViewerData) -> Result<()> {
    validate(path, data)?;
    let meta = serde_json::json!({
        "fps": data.fps,
        "frames": data.frames,
        "markers": data.marker_names.len(),
        "joints": data.robot_joints,
        "names": data.marker_names,
        "parents": data.marker_parents,
        "simulated": data.robot_simulated.is_some(),
        "second_label": data.second_label.as_deref().unwrap_or("robot (simulated)"),
        "header": data.header,
        "floor": data.floor,
        "violations": data.link_violations.as_ref().map(|v| base64(v)),
        "performer_s": data.performer_s,
    });
    // `<` only occurs inside JSON strings, where \u003c is the same character; this keeps a
    // marker name like "</script>" from ending the script element.
    let meta = meta.to_string().replace('<', "\\u003c");
    let title = escape_html(&data.title);
    // Placeholders are filled in one at a time, each into text that cannot contain the next
    // ones: the escaped title has no braces, and the JSON goes in last.
    let (head, tail) = TEMPLATE
        .split_once("{{DATA}}")
        .expect("the template has a data placeholder");
    let head = head.replace("{{TITLE}}", &title).replace("{{META}}", &meta);
    let points = data.markers.len() + 2 * data.robot.len();
    let mut html = String::with_capacity(head.len() + tail.len() + points * 16 + 256);
    html.push_str(&head);
    let blocks = [
        ("markers", Some(&data.markers)),
        ("robot", Some(&data.robot)),
        ("simulated", data.robot_simulated.as_ref()),
    ];
    for (id, points) in blocks {
        html.push_str(&format!(
            "<script id=\"data-{id}\" type=\"application/octet-stream\">"
        ));
        if let Some(points) = points {
            html.push_str(&base64_f32(points));
        }
        html.push_str("</script>\n");
    }
    html.push_str(tail);
    write_atomic(path, html.as_bytes())
}

fn validate(path: &Path, data: &ViewerData) -> Result<()> {
    let bad = |what: String| Error::Data {
        context: path.display().to_string(),
        what,
    };
    if !(data.fps.is_finite() && data.fps > 0.0) {
        return Err(Error::param(
            "fps",
            data.fps,
            "must be a positive, finite frame rate",
        ));
    }
    if data.frames == 0 {
        return Err(bad("the motion has no frames".into()));
    }
    let n = data.marker_names.len();
    if data.marker_parents.len() != n {
        return Err(bad(format!(
            "{} marker names but {} parents",
            n,
            data.marker_parents.len()
        )));
    }
    if let Some((j, p)) = data
        .marker_parents
        .iter()
        .enumerate()
        .find_map(|(j, p)| p.filter(|&p| p >= n || p == j).map(|p| (j, p)))
    {
        return Err(bad(format!(
            "marker `{}` has parent index {p}, but there are {n} markers",
            data.marker_names[j]
        )));
    }
    let expect = |name: &str, len: usize, per_frame: usize| {
        if len == data.frames * per_frame {
            Ok(())
        } else {
            Err(bad(format!(
                "{name} has {len} points, expected {} frames × {per_frame}",
                data.frames
            )))
        }
    };
    expect("markers", data.markers.len(), n)?;
    expect("robot", data.robot.len(), data.robot_joints)?;
    if let Some(sim) = &data.robot_simulated {
        expect("robot_simulated", sim.len(), data.robot_joints)?;
    }
    if let Some(v) = &data.link_violations {
        expect("link_violations", v.len(), data.robot_joints)?;
    }
    if let Some(p) = &data.performer_s {
        expect("performer_s", p.len(), 1)?;
    }
    Ok(())
}

/// Base64 (standard alphabet, padded) of the points as little-endian `f32` x, y, z.
fn base64_f32(points: &[[f64; 3]]) -> String {
    let bytes: Vec<u8> = points
        .iter()
        .flatten()
        .flat_map(|&v| (v as f32).to_le_bytes())
        .collect();
    base64(&bytes)
}

fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

fn escape_html(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('{', "&#123;")
        .replace('}', "&#125;")
}

/// The page. `{{TITLE}}` (HTML-escaped), `{{META}}` (JSON) and `{{DATA}}` (the base64 blocks)
/// are filled in by [`write_viewer`]. Colours: human rgb(230, 80, 20), robot rgb(30, 110, 220),
/// simulated robot rgb(40, 170, 80); tests look for the first two in screenshots.
const TEMPLATE: &str = r##"<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{{TITLE}}</title>
<style>
  html, body { margin: 0; height: 100%; overflow: hidden; background: #f7f7f5;
    font: 14px/1.3 system-ui, -apple-system, "Segoe UI", sans-serif; color: #222; }
  #view { display: block; width: 100%; cursor: grab; touch-action: none; }
  #view.dragging { cursor: grabbing; }
  #bar { position: absolute; left: 0; right: 0; bottom: 0; height: 44px; display: flex;
    align-items: center; gap: 12px; padding: 0 12px; background: #ffffffe8;
    border-top: 1px solid #ddd; box-sizing: border-box; }
  #bar button { min-width: 64px; }
  #slider { flex: 1; }
  #clock { font-variant-numeric: tabular-nums; white-space: nowrap; min-width: 190px; }
  #head { position: absolute; left: 12px; right: 280px; top: 8px; pointer-events: none; }
  #head h1 { font-size: 16px; margin: 0 0 4px 0; font-weight: 600; }
  #subhead { font-size: 13px; margin: 0 0 4px 0; color: #444; }
  #subhead.no { color: rgb(200, 30, 30); font-weight: 600; }
  .key { display: inline-block; width: 10px; height: 10px; border-radius: 5px;
    margin: 0 5px 0 16px; vertical-align: -1px; }
  #help { position: absolute; right: 12px; top: 8px; color: #666; font-size: 12px;
    pointer-events: none; text-align: right; }
</style>
</head>
<body data-viewer-status="loading" data-viewer-frame="0">
<canvas id="view"></canvas>
<div id="head"><h1>{{TITLE}}</h1><div id="subhead"></div>
  <div id="legend"><span class="key" style="background: rgb(230, 80, 20); margin-left: 0"></span>human
  (virtual markers)<span class="key" style="background: rgb(30, 110, 220)"></span>robot
  (commanded)<span id="simkey"><span class="key" style="background: rgb(40, 170, 80)"></span><span
  id="simlabel">robot (simulated)</span></span></div></div>
<div id="help">drag: orbit · wheel: zoom · double-click: reset view<br>space: play/pause · ←/→: step</div>
<div id="bar">
  <button id="play" type="button">Pause</button>
  <input id="slider" type="range" min="0" max="0" value="0" step="1" aria-label="frame">
  <span id="clock"></span>
  <label>speed <select id="speed">
    <option value="0.1">0.1×</option><option value="0.25">0.25×</option>
    <option value="0.5">0.5×</option><option value="1" selected>1×</option>
    <option value="2">2×</option><option value="4">4×</option></select></label>
  <label><input id="overlay" type="checkbox"> overlay</label>
</div>
<script id="meta" type="application/json">{{META}}</script>
{{DATA}}<script>
(function () {
  "use strict";
  var body = document.body;
  function setStatus(s) { body.setAttribute("data-viewer-status", s); }
  window.viewerReady = false;
  window.viewerFrame = 0;
  window.onerror = function (message) { setStatus("error: " + message); return true; };
  try {
    main();
  } catch (e) {
    setStatus("error: " + (e && e.message ? e.message : e));
  }

  function main() {
    var meta = JSON.parse(document.getElementById("meta").textContent);
    var F = meta.frames, N = meta.markers, M = meta.joints, fps = meta.fps;
    var parents = meta.parents;
    var Q = decode("data-markers"), R = decode("data-robot");
    var S = meta.simulated ? decode("data-simulated") : null;
    if (!S) { document.getElementById("simkey").style.display = "none"; }
    document.getElementById("simlabel").textContent = meta.second_label;
    var sub = document.getElementById("subhead");
    if (meta.header) {
      sub.textContent = meta.header;
      if (meta.header.indexOf(": NO") >= 0) { sub.className = "no"; }
    }
    var FLOOR = (meta.floor === null || meta.floor === undefined) ? null : meta.floor;
    var BAD = null;
    if (meta.violations) {
      var raw = atob(meta.violations);
      BAD = new Uint8Array(raw.length);
      for (var bi = 0; bi < raw.length; bi++) { BAD[bi] = raw.charCodeAt(bi); }
    }
    var PERF = meta.performer_s || null;
    var VIOLATION = "rgb(220, 30, 30)";

    var HUMAN = "rgb(230, 80, 20)", ROBOT = "rgb(30, 110, 220)", SIM = "rgb(40, 170, 80)";
    var ROBOT_DARK = "rgb(15, 60, 140)", SIM_DARK = "rgb(20, 100, 45)";

    // Scene size from every finite point of every frame (and the robot base at the origin).
    var reach = 0.1, zmin = 0, zmax = 0;
    [Q, R, S].forEach(function (a) {
      if (!a) { return; }
      for (var i = 0; i + 2 < a.length; i += 3) {
        var x = a[i], y = a[i + 1], z = a[i + 2];
        if (x === x && y === y && z === z) {
          reach = Math.max(reach, Math.abs(x), Math.abs(y));
          zmin = Math.min(zmin, z); zmax = Math.max(zmax, z);
        }
      }
    });
    var sep = 1.15 * reach;      // side by side: human at x − sep, robot at x + sep
    var height = Math.max(zmax - zmin, 0.1);

    var canvas = document.getElementById("view"), ctx = canvas.getContext("2d");
    var slider = document.getElementById("slider"), clock = document.getElementById("clock");
    var playBtn = document.getElementById("play"), speedSel = document.getElementById("speed");
    var overlayBox = document.getElementById("overlay");
    slider.max = String(F - 1);

    var view = {};
    function resetView() {
      view.yaw = -Math.PI / 2 + 0.5; view.pitch = 0.35;
      view.dist = 1.7 * (sep + reach) + 0.6 * height;
    }
    resetView();

    var frame = 0, playing = true, speed = 1, acc = 0, last = null, dirty = true, ticks = 0;
    var W = 1, H = 1, dpr = 1;

    function decode(id) {
      var text = document.getElementById(id).textContent.replace(/\s+/g, "");
      var bin = atob(text), len = bin.length, bytes = new Uint8Array(len);
      for (var i = 0; i < len; i++) { bytes[i] = bin.charCodeAt(i); }
      var dv = new DataView(bytes.buffer), out = new Float32Array(len >> 2);
      for (var k = 0; k < out.length; k++) { out[k] = dv.getFloat32(4 * k, true); }
      return out;
    }

    function resize() {
      dpr = window.devicePixelRatio || 1;
      W = window.innerWidth; H = Math.max(window.innerHeight - 44, 50);
      canvas.style.height = H + "px";
      canvas.width = Math.round(W * dpr); canvas.height = Math.round(H * dpr);
      dirty = true;
    }
    window.addEventListener("resize", resize);
    resize();

    // Camera: orbit around (0, 0, mid-height), z up.
    var cam = {};
    function camera() {
      var cy = Math.cos(view.yaw), sy = Math.sin(view.yaw);
      var cp = Math.cos(view.pitch), sp = Math.sin(view.pitch);
      var tz = zmin + 0.5 * height;
      cam.px = view.dist * cp * cy; cam.py = view.dist * cp * sy; cam.pz = tz + view.dist * sp;
      // forward f = −(cp cy, cp sy, sp); right r = f × z; up u = r × f
      cam.fx = -cp * cy; cam.fy = -cp * sy; cam.fz = -sp;
      var rl = Math.hypot(cam.fy, cam.fx) || 1;
      cam.rx = cam.fy / rl; cam.ry = -cam.fx / rl; cam.rz = 0;
      cam.ux = cam.ry * cam.fz - cam.rz * cam.fy;
      cam.uy = cam.rz * cam.fx - cam.rx * cam.fz;
      cam.uz = cam.rx * cam.fy - cam.ry * cam.fx;
      cam.focal = 0.5 * Math.min(W, H) / Math.tan(Math.PI / 8);
    }

    // Projects a point to [sx, sy, depth] in CSS pixels, or null when invalid or behind.
    function project(x, y, z) {
      if (!(x === x && y === y && z === z)) { return null; }
      var dx = x - cam.px, dy = y - cam.py, dz = z - cam.pz;
      var depth = dx * cam.fx + dy * cam.fy + dz * cam.fz;
      if (depth < 1e-3) { return null; }
      var s = cam.focal / depth;
      return [W / 2 + s * (dx * cam.rx + dy * cam.ry + dz * cam.rz),
              H / 2 - s * (dx * cam.ux + dy * cam.uy + dz * cam.uz), depth];
    }

    // Depth cue for dots: larger when nearer than the orbit centre, smaller when further.
    function nearness(p) { return Math.max(0.5, Math.min(2, view.dist / p[2])); }

    function segment(a, b) {
      if (!a || !b) { return; }
      ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]);
    }

    function drawGrid(cx, size) {
      var step = Math.pow(10, Math.floor(Math.log10(size / 2)));
      if (size / step > 12) { step *= 5; } else if (size / step > 6) { step *= 2; }
      var n = Math.ceil(size / step);
      ctx.beginPath();
      for (var i = -n; i <= n; i++) {
        segment(project(cx + i * step, -n * step, 0), project(cx + i * step, n * step, 0));
        segment(project(cx - n * step, i * step, 0), project(cx + n * step, i * step, 0));
      }
      ctx.strokeStyle = "rgba(0, 0, 0, 0.08)"; ctx.lineWidth = 1; ctx.stroke();
    }

    function drawAxes(cx, len) {
      var o = project(cx, 0, 0), names = ["x", "y", "z"];
      var ends = [[cx + len, 0, 0], [cx, len, 0], [cx, 0, len]];
      ctx.lineWidth = 1.5; ctx.strokeStyle = "rgb(110, 110, 110)";
      ctx.fillStyle = "rgb(90, 90, 90)"; ctx.font = "12px sans-serif";
      for (var k = 0; k < 3; k++) {
        var e = project(ends[k][0], ends[k][1], ends[k][2]);
        if (!o || !e) { continue; }
        ctx.beginPath(); ctx.moveTo(o[0], o[1]); ctx.lineTo(e[0], e[1]); ctx.stroke();
        ctx.fillText(names[k], e[0] + 3, e[1] - 3);
      }
    }

    function drawHuman(t, dx) {
      var pts = new Array(N), base = 3 * t * N;
      for (var j = 0; j < N; j++) {
        var o = base + 3 * j;
        pts[j] = project(Q[o] + dx, Q[o + 1], Q[o + 2]);
      }
      ctx.beginPath();
      for (j = 0; j < N; j++) {
        if (parents[j] !== null) { segment(pts[j], pts[parents[j]]); }
      }
      ctx.strokeStyle = HUMAN; ctx.lineWidth = 3.5; ctx.lineCap = "round"; ctx.stroke();
      ctx.fillStyle = HUMAN;
      for (j = 0; j < N; j++) {
        if (!pts[j]) { continue; }
        ctx.beginPath(); ctx.arc(pts[j][0], pts[j][1], 5 * nearness(pts[j]), 0, 2 * Math.PI);
        ctx.fill();
      }
    }

    // The mounting plane under the arm: a translucent square at z = floor.
    function drawFloor(cx, size) {
      if (FLOOR === null) { return; }
      var c = [[-size, -size], [size, -size], [size, size], [-size, size]].map(function (p) {
        return project(cx + p[0], p[1], FLOOR);
      });
      if (!c.every(function (p) { return p; })) { return; }
      ctx.beginPath(); ctx.moveTo(c[0][0], c[0][1]);
      for (var i = 1; i < 4; i++) { ctx.lineTo(c[i][0], c[i][1]); }
      ctx.closePath(); ctx.fillStyle = "rgba(120, 100, 70, 0.12)"; ctx.fill();
      ctx.strokeStyle = "rgba(120, 100, 70, 0.35)"; ctx.lineWidth = 1; ctx.stroke();
    }

    function drawArm(A, t, dx, colour, dark, width, flags) {
      var pts = [project(dx, 0, 0)], base = 3 * t * M;
      for (var m = 0; m < M; m++) {
        var o = base + 3 * m;
        pts.push(project(A[o] + dx, A[o + 1], A[o + 2]));
      }
      // Base plate: a small square on the floor.
      var b = 0.06 * reach, plate = [[-b, -b], [b, -b], [b, b], [-b, b]].map(function (p) {
        return project(dx + p[0], p[1], 0);
      });
      if (plate.every(function (p) { return p; })) {
        ctx.beginPath(); ctx.moveTo(plate[0][0], plate[0][1]);
        for (var i = 1; i < 4; i++) { ctx.lineTo(plate[i][0], plate[i][1]); }
        ctx.closePath(); ctx.fillStyle = "rgb(90, 90, 90)"; ctx.fill();
      }
      for (m = 0; m < M; m++) {
        var bad = flags && flags[t * M + m];
        ctx.beginPath(); segment(pts[m], pts[m + 1]);
        ctx.strokeStyle = bad ? VIOLATION : colour; ctx.lineWidth = width;
        ctx.lineCap = "round"; ctx.stroke();
      }
      for (m = 1; m <= M; m++) {
        if (!pts[m]) { continue; }
        ctx.beginPath();
        ctx.arc(pts[m][0], pts[m][1], width * 0.95 * nearness(pts[m]), 0, 2 * Math.PI);
        ctx.fillStyle = dark; ctx.fill();
      }
    }

    function draw() {
      ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
      ctx.fillStyle = "#f7f7f5"; ctx.fillRect(0, 0, W, H);
      camera();
      var overlay = overlayBox.checked, hx = overlay ? 0 : -sep, rx = overlay ? 0 : sep;
      drawGrid(0, overlay ? 1.3 * reach : sep + 1.3 * reach);
      drawFloor(rx, 1.1 * reach);
      drawAxes(rx, 0.25 * reach);
      drawHuman(frame, hx);
      if (S) { drawArm(S, frame, rx, SIM, SIM_DARK, 6, null); }
      drawArm(R, frame, rx, ROBOT, ROBOT_DARK, 8, BAD);
      clock.textContent = "frame " + (frame + 1) + " / " + F + " · " +
        (frame / fps).toFixed(3) + " s / " + ((F - 1) / fps).toFixed(2) + " s" +
        (PERF ? " · performer " + PERF[frame].toFixed(2) + " s" : "");
      if (!window.viewerReady) { window.viewerReady = true; }
    }

    function setFrame(f) {
      f = Math.max(0, Math.min(F - 1, f | 0));
      if (f !== frame) {
        frame = f; dirty = true;
        slider.value = String(f);
        window.viewerFrame = f;
        body.setAttribute("data-viewer-frame", String(f));
      }
    }

    function tick(now) {
      if (playing && last !== null) {
        acc += (now - last) / 1000 * fps * speed;
        var steps = Math.floor(acc);
        if (steps > 0) { acc -= steps; setFrame((frame + steps) % F); }
      }
      last = now;
      if (dirty) { dirty = false; draw(); }
      ticks++;
      if (ticks === 2 && body.getAttribute("data-viewer-status") === "loading") {
        setStatus("ok");
      }
      window.requestAnimationFrame(tick);
    }

    function setPlaying(p) {
      playing = p; acc = 0; playBtn.textContent = p ? "Pause" : "Play";
    }
    playBtn.addEventListener("click", function () { setPlaying(!playing); });
    slider.addEventListener("input", function () { acc = 0; setFrame(+slider.value); });
    speedSel.addEventListener("change", function () { speed = +speedSel.value; acc = 0; });
    overlayBox.addEventListener("change", function () { dirty = true; });

    var drag = null;
    canvas.addEventListener("pointerdown", function (e) {
      drag = { x: e.clientX, y: e.clientY }; canvas.setPointerCapture(e.pointerId);
      canvas.classList.add("dragging");
    });
    canvas.addEventListener("pointermove", function (e) {
      if (!drag) { return; }
      view.yaw -= (e.clientX - drag.x) * 0.008;
      view.pitch = Math.max(-1.5, Math.min(1.5, view.pitch + (e.clientY - drag.y) * 0.008));
      drag.x = e.clientX; drag.y = e.clientY; dirty = true;
    });
    function endDrag() { drag = null; canvas.classList.remove("dragging"); }
    canvas.addEventListener("pointerup", endDrag);
    canvas.addEventListener("pointercancel", endDrag);
    canvas.addEventListener("wheel", function (e) {
      e.preventDefault();
      view.dist *= Math.exp(Math.max(-1, Math.min(1, e.deltaY * 0.0015)));
      dirty = true;
    }, { passive: false });
    canvas.addEventListener("dblclick", function () { resetView(); dirty = true; });
    window.addEventListener("keydown", function (e) {
      if (e.target && e.target.tagName === "INPUT" && e.target.type === "range") { return; }
      if (e.key === " ") { e.preventDefault(); setPlaying(!playing); }
      else if (e.key === "ArrowRight") { setPlaying(false); setFrame(frame + 1); }
      else if (e.key === "ArrowLeft") { setPlaying(false); setFrame(frame - 1); }
    });

    // `viewer.html#frame=120` opens at frame 120 (links to a moment; used by the tests).
    var start = /(?:^#|&)frame=(\d+)/.exec(window.location.hash);
    if (start) { setFrame(+start[1]); }
    draw();
    dirty = false;
    window.requestAnimationFrame(tick);
  }
})();
</script>
</body>
</html>
"##;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_the_standard_alphabet_and_padding() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foo"), "Zm9v");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
        assert_eq!(base64(&[0xff, 0xfe, 0xfd, 0x00]), "//79AA==");
    }
}

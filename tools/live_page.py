"""The live view's page: one HTML document with its script, served by tools/live.py.

The script polls ``/state`` and fetches ``/frame.jpg`` when the frame's version changes. A
click on the frame's belief panel is mapped to the world through the transform ``/state``
sends (render.belief_panel_transform: column = col0 + k x, row = row0 - k y, in the frame's
own pixels, so the page scales by the image's natural over its displayed size). A click
kidnaps the robot there keeping its heading, and the next click sets the heading (facing it);
a drag does both at once. Stop and kidnap send the token from the page's URL.
"""

PAGE = """<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>beliefbot live</title>
<link rel="icon" href="data:,">
<style>
 body { font-family: sans-serif; margin: 1em; color: #222; }
 #frame { max-width: 100%; border: 1px solid #ccc; cursor: crosshair; display: block; min-height: 2em; }
 #figures td { padding: 0 1em 0 0; font-variant-numeric: tabular-nums; }
 #stop { font-size: 1.1em; padding: 0.3em 1.2em; margin: 0.5em 0; }
 #note { color: #555; }
</style>
</head>
<body>
<h1>beliefbot live: <span id="map"></span></h1>
<button id="stop" type="button">Stop</button>
<span id="note"></span>
<div id="view"><img id="frame" alt="waiting for the first frame"></div>
<table id="figures">
 <tr><td>step</td><td id="step">-</td></tr>
 <tr><td>update</td><td id="update">-</td></tr>
 <tr><td>estimate</td><td id="estimate">-</td></tr>
 <tr><td>error</td><td id="error">-</td></tr>
 <tr><td>sonar [m]</td><td id="sonar">-</td></tr>
 <tr><td>status</td><td id="status">running</td></tr>
</table>
<script>
"use strict";
const token = new URLSearchParams(location.search).get("token") || "";
const view = document.getElementById("view");
let img = document.getElementById("frame");
const note = document.getElementById("note");
let state = null, shownVersion = 0, finished = false, heading = null, down = null;

function text(id, value) { document.getElementById(id).textContent = value; }
function pose(p) {
  return p === null ? "-" : `(${p[0].toFixed(2)} m, ${p[1].toFixed(2)} m, ${(p[2] * 180 / Math.PI).toFixed(0)} deg)`;
}

async function poll() {
  if (finished) return;
  try {
    const response = await fetch("state", {cache: "no-store"});
    state = await response.json();
  } catch (e) {
    finished = true;
    text("status", "the run has ended (the server is gone)");
    document.getElementById("stop").disabled = true;
    return;
  }
  text("map", state.map);
  if (!state.can_kidnap && !note.textContent) note.textContent = "not a simulated robot: clicks do not kidnap it";
  text("step", `${state.step} of ${state.steps_total}`);
  text("update", state.update === null ? "-" : state.update);
  text("estimate", pose(state.estimate));
  text("error", state.error_m === null ? "unknown"
       : `${state.error_m.toFixed(2)} m, ${(state.error_rad * 180 / Math.PI).toFixed(1)} deg`);
  text("sonar", state.sonar.map(r => r.toFixed(2)).join("  "));
  if (state.finished) {
    finished = true;
    text("status", state.stopped_by ? `ended: ${state.stopped_by}` : "completed");
  }
  if (state.frame_version !== shownVersion && !loading) await showFrame(state.frame_version);
  setTimeout(poll, 200);
}

// a new frame is loaded off-screen and swapped in whole, so the image on the page is always a
// complete frame (clicks map through its size, which an image still loading does not have)
let loading = false;
async function showFrame(version) {
  loading = true;
  try {
    const response = await fetch(`frame.jpg?v=${version}`, {cache: "no-store"});
    if (!response.ok) return;
    const next = new Image();
    next.src = URL.createObjectURL(await response.blob());
    await next.decode();
    next.id = "frame";
    next.alt = "the belief and Pr(o|s)";
    next.dataset.version = version;
    const old = img;
    view.replaceChild(next, old);
    img = next;
    frameSize = [next.naturalWidth, next.naturalHeight];
    if (old.src.startsWith("blob:")) URL.revokeObjectURL(old.src);
    shownVersion = version;
  } catch (e) {
    // the run ended between /state and the frame: the next poll says so
  } finally {
    loading = false;
  }
}

async function post(path, body) {
  const response = await fetch(path, {method: "POST", headers: {"X-Token": token, "Content-Type": "application/json"},
                                      body: JSON.stringify(body || {})});
  const answer = await response.json();
  note.textContent = response.ok ? "" : answer.error;
  return response.ok;
}

// the frame's own size [px], of the frame shown
let frameSize = null;

// a point of the image, in the frame's own pixels, to the world [m]; null outside the map
function world(event) {
  if (state === null || frameSize === null) return null;
  const rect = img.getBoundingClientRect();  // the border box: the content starts inside the border
  const col = (event.clientX - rect.left - img.clientLeft) * frameSize[0] / img.clientWidth;
  const row = (event.clientY - rect.top - img.clientTop) * frameSize[1] / img.clientHeight;
  const t = state.transform;
  const x = (col - t.col0_px) / t.px_per_m, y = (t.row0_px - row) / t.px_per_m;
  const [xmin, ymin, xmax, ymax] = state.bounds;
  return (x < xmin || x > xmax || y < ymin || y > ymax) ? null : [x, y];
}

view.addEventListener("mousedown", event => { event.preventDefault(); down = world(event); });
view.addEventListener("mouseup", async event => {
  const up = world(event), start = down;
  down = null;
  if (!state || !state.can_kidnap || finished) return;
  if (start && up && Math.hypot(up[0] - start[0], up[1] - start[1]) * state.transform.px_per_m > 6) {
    heading = null;  // a drag: there, facing where it was released
    if (await post("kidnap", {x: start[0], y: start[1], theta: Math.atan2(up[1] - start[1], up[0] - start[0])}))
      note.textContent = "kidnapped";
  } else if (heading && up) {  // the click after a kidnap: its heading
    const [x, y] = heading;
    heading = null;
    if (await post("kidnap", {x: x, y: y, theta: Math.atan2(up[1] - y, up[0] - x)}))
      note.textContent = "kidnapped, heading set";
  } else if (up) {
    if (await post("kidnap", {x: up[0], y: up[1]})) {
      heading = up;
      note.textContent = "kidnapped; click again to set its heading";
    }
  }
});

document.getElementById("stop").addEventListener("click", async () => {
  if (await post("stop")) note.textContent = "stopping after this step";
});
if (!token) note.textContent = "no token in the URL: watching only (Stop and kidnap need it)";
poll();
</script>
</body>
</html>
"""

// humim viewer pages: meshcat's three.js viewer driven over one websocket by humim's server.
// Binary messages are meshcat commands (msgpack); text messages are humim's JSON frame markers,
// acknowledged once the update is on screen (flow control + lag measurement).
"use strict";

const humim = {
  viewer: null,
  ws: null,
  displayed: 0,        // updates shown on screen
  lastSeq: -1,
  lags: [],            // seconds from update() in Python to on-screen, recent
  timing: [],          // [ms marker -> drawn, ms drawn -> presented], recent
  displayTimes: [],    // performance.now() of recent displays
  messages: 0,
  connected: false,
  listeners: [],
  onDisplay(fn) { this.listeners.push(fn); },
  frameListeners: [],  // called with each new video frame (an Image, decoded) swapped into the scene
  onFrame(fn) { this.frameListeners.push(fn); },
  stats() {
    const n = this.lags.length;
    const sorted = [...this.lags].sort((a, b) => a - b);
    const t = this.displayTimes;
    const rate = t.length > 1 ? 1000 * (t.length - 1) / (t[t.length - 1] - t[0]) : 0;
    return { displayed: this.displayed, lastSeq: this.lastSeq, rate: rate,
             lagMedian: n ? sorted[Math.floor(n / 2)] : null, lagMax: n ? sorted[n - 1] : null };
  },
};
window.humim = humim;
// The session secret humim printed in the URL (?token=...): every API call and the websocket carry
// it, so that no other web page can drive or read this viewer.
humim.token = new URLSearchParams(location.search).get("token") || "";

function showBanner(text) {
  let b = document.getElementById("humim-banner");
  if (!b) {
    b = document.createElement("div");
    b.id = "humim-banner";
    document.body.appendChild(b);
  }
  b.textContent = text;
}

function splitPath(path) { return path.split("/").filter((s) => s.length > 0); }

function textureReady(path) {
  if (!path) return true;
  const node = humim.viewer.scene_tree.find(splitPath(path).concat(["<object>"]));
  const obj = node && node.object;
  if (!obj || !obj.material) return false;
  const map = obj.material.map;
  if (!map) return true;
  const img = map.image;
  return !!(img && img.complete && img.naturalWidth > 0);
}

let pending = null;
// An update is acknowledged (flow control: the server may send the next one) in the first
// animation frame after it was applied with its texture loaded — meshcat's render loop, whose
// callback was queued before ours, has drawn it in that frame — and counted as displayed (frame
// counter, lag) in the frame after, once that frame has been presented.
function onFrameMarker(msg) {
  pending = msg;
  const seq = msg.seq;
  const tArrive = performance.now();
  let tRendered = null;
  const step = () => {
    if (tRendered === null) {
      if (pending !== msg) return;  // superseded before it was drawn
      if (!textureReady(msg.image)) { requestAnimationFrame(step); return; }
      tRendered = performance.now();
      if (humim.ws && humim.ws.readyState === WebSocket.OPEN) {
        humim.ws.send(JSON.stringify({ type: "ack", seq: seq, t: msg.t }));
      }
      requestAnimationFrame(step);
      return;
    }
    if (pending === msg) pending = null;
    const now = Date.now() / 1000;
    humim.displayed += 1;
    humim.lastSeq = Math.max(humim.lastSeq, seq);
    humim.lags.push(now - msg.t);
    if (humim.lags.length > 200) humim.lags.shift();
    humim.displayTimes.push(performance.now());
    if (humim.displayTimes.length > 50) humim.displayTimes.shift();
    humim.timing.push([tRendered - tArrive, performance.now() - tRendered]);
    if (humim.timing.length > 200) humim.timing.shift();
    for (const fn of humim.listeners) fn(msg);
  };
  requestAnimationFrame(step);
}

// Antialiasing: meshcat asks for an MSAA context, which software WebGL (SwiftShader, headless
// Chromium without a GPU) renders at about half the frame rate. ?aa=1 / ?aa=0 force it on / off;
// by default it is off on software renderers only.
function softwareRenderer() {
  try {
    const gl = document.createElement("canvas").getContext("webgl");
    const ext = gl && gl.getExtension("WEBGL_debug_renderer_info");
    const name = ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL) : "";
    humim.renderer = name;
    return /swiftshader|llvmpipe|software/i.test(name);
  } catch (e) { return false; }
}

function configureAntialias() {
  const q = new URLSearchParams(location.search).get("aa");
  humim.software = softwareRenderer();
  humim.antialias = q === null ? !humim.software : q !== "0";
  if (humim.antialias) return;
  const getContext = HTMLCanvasElement.prototype.getContext;
  HTMLCanvasElement.prototype.getContext = function (type, attrs) {
    if (typeof type === "string" && type.startsWith("webgl")) attrs = Object.assign({}, attrs, { antialias: false });
    return getContext.call(this, type, attrs);
  };
}

// A humim update: b"H", u32 header length, JSON header, then (u32 length, msgpack command)*.
// Updates are applied in order. The first `header.first` commands (the new video frame) go first;
// the others (skeleton, goals) once the new frame's texture has loaded, so both change together.
const batches = [];
let applying = false;
function handleBatch(bytes) {
  const dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  let off = 1;
  const hl = dv.getUint32(off, true); off += 4;
  const header = JSON.parse(new TextDecoder().decode(bytes.subarray(off, off + hl))); off += hl;
  let jpeg = null;
  if (header.jpeg) { jpeg = bytes.slice(off, off + header.jpeg.n); off += header.jpeg.n; }
  const blobs = [];
  while (off < bytes.length) {
    const n = dv.getUint32(off, true); off += 4;
    blobs.push(bytes.subarray(off, off + n)); off += n;
  }
  batches.push({ header, blobs, jpeg });
  if (!applying) applyBatches();
}

function objectAt(path) {
  const node = humim.viewer.scene_tree.find(splitPath(path).concat(["<object>"]));
  return node ? node.object : null;
}

// Swap the texture image of the existing video plane (no new mesh, no base64, decoded off the main thread).
function swapTexture(path, jpeg, done) {
  const obj = objectAt(path);
  const map = obj && obj.material && obj.material.map;
  if (!map) { done(); return; }
  const url = URL.createObjectURL(new Blob([jpeg], { type: "image/jpeg" }));
  const img = new Image();
  img.src = url;
  img.decode().then(() => {
    map.image = img;
    map.needsUpdate = true;
    for (const fn of humim.frameListeners) fn(img, path);
  }).catch(() => {}).finally(() => { URL.revokeObjectURL(url); done(); });
}

function applyBatches() {
  applying = true;
  while (batches.length) {
    const { header, blobs, jpeg } = batches.shift();
    const first = header.first || 0;
    const old = header.image ? objectAt(header.image) : null;
    for (let i = 0; i < first; i++) humim.viewer.handle_command_bytearray(blobs[i]);
    const rest = () => {
      for (let i = first; i < blobs.length; i++) humim.viewer.handle_command_bytearray(blobs[i]);
      humim.viewer.set_dirty();
      onFrameMarker(header);
    };
    if (jpeg) {
      swapTexture(header.jpeg.path, jpeg, () => { rest(); applyBatches(); });
      return;  // applyBatches resumes once this update's frame is decoded
    }
    if (header.image && first > 0) {
      const t0 = performance.now();
      const wait = () => {
        const obj = objectAt(header.image);
        if ((obj !== old && textureReady(header.image)) || performance.now() - t0 > 2000) {
          rest();
          applyBatches();
        } else setTimeout(wait, 1);
      };
      wait();
      return;
    }
    rest();
  }
  applying = false;
}

function humimConnect(pane) {
  configureAntialias();
  const viewer = new MeshCat.Viewer(pane);
  humim.viewer = viewer;
  // the sky gradient is a full-screen textured pass: off on software renderers unless ?bg=1
  const bg = new URLSearchParams(location.search).get("bg");
  if (bg === "0" || (bg === null && humim.software)) viewer.set_property(["Background"], "visible", false);
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  if (!humim.token) showBanner("This page needs the URL humim printed (it ends in ?token=...).");
  const ws = new WebSocket(`${proto}//${location.host}/?token=${encodeURIComponent(humim.token)}`);
  ws.binaryType = "arraybuffer";
  viewer.connection = ws;  // meshcat's capture_image replies through it
  humim.ws = ws;
  ws.onopen = () => { humim.connected = true; ws.send(JSON.stringify({ type: "hello", client: "humim" })); };
  ws.onclose = () => {
    if (!humim.connected) showBanner("Not connected: open the URL humim printed (with its ?token=...), while humim runs.");
    humim.connected = false;
  };
  ws.onmessage = (msg) => {
    humim.messages += 1;
    if (typeof msg.data === "string") {
      const m = JSON.parse(msg.data);
      if (m.type === "frame") onFrameMarker(m);
    } else {
      const bytes = new Uint8Array(msg.data);
      if (bytes.length > 0 && bytes[0] === 0x48) handleBatch(bytes);  // "H": a humim update
      else viewer.handle_command_bytearray(bytes);
    }
  };
  return viewer;
}

// GET /api/<name> without a payload (read-only endpoints), else POST it as JSON.
async function api(name, payload) {
  const headers = { "X-Humim-Token": humim.token };
  const opts = payload === undefined ? { headers } : { method: "POST", body: JSON.stringify(payload),
                                                    headers: Object.assign(headers, { "Content-Type": "application/json" }) };
  const r = await fetch(`/api/${name}`, opts);
  const body = await r.json();
  if (!r.ok) throw new Error(body.error || r.statusText);
  return body;
}

// The page: sources (rear camera, a picked video or images), the worker, the overlay, the messages.
// window.fogsight holds what the page did (records, messages, timings) for `fogsight web check`.
import { advisoryText, checkCamera, daylightProblem, CAMERA_KEYS } from "./fogsight-core.js";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const page = {
  records: [], messages: [], timings: [], recordTimes: [], cameraFiles: 0,
  loaded: false, started: false, ready: false, done: false, firstRecordMs: null, worker: null,
};
window.fogsight = page;

function showMessage(text) {
  page.messages.push(text);
  const box = $("message");
  box.textContent = text;
  box.hidden = false;
}

// -- the camera's values ------------------------------------------------------------------------

function fillCameraForm(camera) {
  const form = $("camera-form");
  for (const key of CAMERA_KEYS) form.elements[key].value = camera[key];
}

function cameraFromForm() {
  const form = $("camera-form");
  return checkCamera(Object.fromEntries(CAMERA_KEYS.map((key) => [key, form.elements[key].value])));
}

/** The [camera] table of a camera.toml (key = number lines) or a camera.json ({camera: {...}} or flat). */
export function parseCameraFile(name, text) {
  if (name.toLowerCase().endsWith(".json")) {
    const data = JSON.parse(text);
    return data.camera ?? data;
  }
  const table = {};
  let inCamera = false;
  for (const raw of text.split(/\r?\n/)) {
    const line = raw.replace(/#.*$/, "").trim();
    if (!line) continue;
    const section = line.match(/^\[(.+)\]$/);
    if (section) {
      inCamera = section[1].trim() === "camera";
      continue;
    }
    const pair = line.match(/^([A-Za-z_]+)\s*=\s*(.+)$/);
    if (inCamera && pair) table[pair[1]] = Number(pair[2]);
  }
  if (!Object.keys(table).length) throw new Error("no [camera] table");
  return table;
}

async function loadCameraFile(file) {
  try {
    fillCameraForm(checkCamera(parseCameraFile(file.name, await file.text())));
  } catch (error) {
    showMessage(`${file.name}: ${error.message}`);
  }
  page.cameraFiles += 1;
}

// -- the worker -------------------------------------------------------------------------------

let config = null;
let pending = null; // the resolver of the frame in the worker

function workerReply(event) {
  const reply = event.data;
  if (reply.type === "error") {
    showMessage(reply.message);
    if (pending) pending.reject(new Error(reply.message));
    pending = null;
    return;
  }
  if (pending) pending.resolve(reply);
  pending = null;
}

function ask(message, transfer = []) {
  return new Promise((resolve, reject) => {
    pending = { resolve, reject };
    page.worker.postMessage(message, transfer);
  });
}

async function startWorker(camera) {
  if (page.worker) page.worker.terminate();
  page.worker = new Worker(new URL("./worker.js", import.meta.url), { type: "module" });
  page.worker.onmessage = workerReply;
  page.worker.onerror = (event) => {
    showMessage(`the worker failed: ${event.message || "could not start (see the console)"}`);
    if (pending) pending.reject(new Error("worker failed"));
  };
  const threads = Number(params.get("threads") ?? (self.crossOriginIsolated ? 2 : 1));
  const ready = await ask({
    type: "init",
    models: config.models,
    version: config.fogsight_version,
    camera,
    fps: Number($("fps").value) || 25,
    threads,
    dehaze: $("dehaze").checked,
    friction: params.get("friction") ?? "wet",
  });
  page.ready = true;
  page.threads = ready.threads;
  page.isolated = ready.isolated;
  page.loadMs = ready.load_ms;
  page.loading = ready.loading;
}

// -- one frame ------------------------------------------------------------------------------
//
// The frames go through three stages: the source's decoding (the browser's own threads), the
// capture here (draw at the camera's size, read the pixels, RGBA → RGB, the blank and daylight
// checks) and the worker (the graphs and the temporal logic). While the worker runs frame i the page
// decodes and captures frame i + 1 (`pipeline`), so the rate is that of the slowest stage, not of
// their sum. The frame buffers are transferred, never copied.

const view = $("view");
const viewContext = view.getContext("2d", { willReadFrequently: true });
let captureContext = null; // offscreen, the camera's size: the view keeps the frame being shown
let recentRecords = [];

const blank = (level) =>
  level === 0 ? "all black (covered lens or no signal?)" : level === 255 ? "all white (overexposed or blinded sensor?)" : `every pixel is ${level}`;

/** RGBA pixels → RGB levels, and the one level of a blank frame (null when there are several): as
 * every alpha is 255, the frame is blank when each pixel's 32-bit word is the first one's and that
 * pixel is grey (a real frame differs at its second pixel, so the test costs nothing). */
function toRgb(rgba) {
  const rgb = new Uint8Array((rgba.length / 4) * 3);
  for (let i = 0, j = 0; i < rgba.length; i += 4, j += 3) {
    rgb[j] = rgba[i]; rgb[j + 1] = rgba[i + 1]; rgb[j + 2] = rgba[i + 2];
  }
  const words = new Uint32Array(rgba.buffer, rgba.byteOffset, rgba.length / 4);
  let level = rgba[0] === rgba[1] && rgba[1] === rgba[2] ? rgba[0] : null;
  for (let i = 1; level !== null && i < words.length; i += 1) {
    if (words[i] !== words[0]) level = null;
  }
  return { rgb, level };
}

function toRgba(rgb) {
  const rgba = new Uint8ClampedArray((rgb.length / 3) * 4);
  for (let i = 0, j = 0; j < rgb.length; i += 4, j += 3) {
    rgba[i] = rgb[j]; rgba[i + 1] = rgb[j + 1]; rgba[i + 2] = rgb[j + 2]; rgba[i + 3] = 255;
  }
  return rgba;
}

/** `source` drawn at the camera's size and read: the frame to send to the worker (its RGB levels, or
 * the reason it is not measured) and the RGBA image the view shows with its result. */
function captureFrame(source, sourceWidth, sourceHeight, index, t, dropped = 0, timing = {}) {
  const arrived = performance.now();
  const { width, height } = page.camera;
  let note = null;
  if (sourceWidth !== width || sourceHeight !== height) {
    note = `resized from ${sourceWidth}×${sourceHeight} to the camera's ${width}×${height}`;
  }
  captureContext.drawImage(source, 0, 0, width, height);
  const image = captureContext.getImageData(0, 0, width, height);
  const { rgb, level } = toRgb(image.data);
  const frame = { message: { type: "frame", index, t, note, dropped }, image, arrived, timing };
  if (level !== null) {
    frame.message.reason = `blank frame: ${blank(level)}`;
  } else {
    // Koschmieder's law needs daylight: a dark, backlit or overexposed frame or a covered lens is not
    // measured (runtime/pipeline.py: no_estimate with the reason, nothing updated).
    const problem = daylightProblem(rgb, width, height);
    if (problem !== null) Object.assign(frame.message, { reason: problem, status: "no_estimate" });
    else frame.message.rgb = rgb.buffer;
  }
  timing.capture_ms = performance.now() - arrived;
  return frame;
}

/** A frame the source could not give: a bad_frame record with the reason, a dark view. */
function badFrame(index, t, reason) {
  return { message: { type: "frame", index, t, reason }, image: null, arrived: performance.now(), timing: {} };
}

function send(frame) {
  frame.sent = performance.now();
  return ask(frame.message, frame.message.rgb ? [frame.message.rgb] : []);
}

/** The frames `next()` gives (a promise of a captured frame, or of null at the end) through the
 * worker, the next one made while the worker runs the current one. */
async function pipeline(next) {
  let frame = await next();
  let reply = frame && send(frame);
  while (frame) {
    const following = next(); // decoding and capturing frame i + 1 while the worker runs frame i
    const result = await reply;
    result.timing = { ...result.timing, ...frame.timing, worker_roundtrip_ms: performance.now() - frame.sent };
    const shown = frame;
    frame = await following;
    reply = frame && send(frame); // the worker gets frame i + 1 before the page draws frame i
    show(result, shown);
  }
}

function show(reply, frame) {
  const { arrived, image } = frame;
  if (image) viewContext.putImageData(image, 0, 0);
  else {
    viewContext.fillStyle = "#181818";
    viewContext.fillRect(0, 0, view.width, view.height);
  }
  const record = reply.record;
  const now = performance.now();
  record.latency_ms = Math.round((now - arrived) * 1e3) / 1e3;
  page.records.push(record);
  page.timings.push(reply.timing ?? {});
  page.recordTimes.push(now);
  if (page.firstRecordMs === null) page.firstRecordMs = now;
  recentRecords = recentRecords.filter((time) => time > now - 1000);
  recentRecords.push(now);
  if (reply.overlay) drawOverlay(record, reply.overlay);
  if (reply.dehazed) {
    const dehazed = $("dehazed");
    dehazed.hidden = false;
    dehazed.getContext("2d").putImageData(new ImageData(toRgba(new Uint8Array(reply.dehazed)), view.width, view.height), 0, 0);
  }
  let text = advisoryText(record);
  if (record.status === "bad_frame") text = `bad frame: ${record.reason}`;
  else if (!reply.overlay && record.reason !== null) text = `${record.reason} | ${text}`; // not measured: why
  $("advisory").textContent = text;
  $("stats").textContent = `${recentRecords.length} fps · latency ${record.latency_ms.toFixed(0)} ms · ${page.threads} thread(s)`;
}

/** The overlay of mobile_stub/overlay.py: horizon blue, inflection pink, the band, the advisory green. */
function drawOverlay(record, overlay) {
  const c = viewContext;
  const { width, height } = view;
  c.lineWidth = 2;
  if (record.horizon_row !== null) line(c, "#0040ff", 0, record.horizon_row, width, record.horizon_row);
  if (record.inflection_row !== null) line(c, "#ff69b4", 0, record.inflection_row, width, record.inflection_row);
  if (overlay.band_top < height - 1) {
    for (const u of overlay.band) line(c, "#0040ff", u, overlay.band_top, u, height);
  }
  if (overlay.vp_found) {
    c.strokeStyle = "#ffdc00";
    c.strokeRect(overlay.vanishing_point[0] - 5, overlay.vanishing_point[1] - 5, 10, 10);
  }
  c.fillStyle = "rgba(0, 0, 0, 0.6)";
  c.fillRect(0, 0, width, 30);
  c.fillStyle = "#00d200";
  c.font = "18px system-ui, sans-serif";
  c.fillText(advisoryText(record), 8, 21);
}

function line(c, colour, x0, y0, x1, y1) {
  c.strokeStyle = colour;
  c.beginPath();
  c.moveTo(x0, y0);
  c.lineTo(x1, y1);
  c.stroke();
}

// -- the sources --------------------------------------------------------------------------------

async function begin() {
  page.records = [];
  page.timings = [];
  page.recordTimes = [];
  page.done = false;
  page.started = true;
  page.camera = cameraFromForm();
  view.width = page.camera.width;
  view.height = page.camera.height;
  $("dehazed").width = page.camera.width;
  $("dehazed").height = page.camera.height;
  captureContext = new OffscreenCanvas(page.camera.width, page.camera.height).getContext("2d", { willReadFrequently: true });
  await startWorker(page.camera);
}

async function runImages(files) {
  await begin();
  const fps = Number($("fps").value) || 25;
  const sorted = [...files].sort((a, b) => (a.name < b.name ? -1 : a.name > b.name ? 1 : 0));
  let index = 0;
  await pipeline(async () => {
    if (index >= sorted.length) return null;
    const [i, file] = [index, sorted[index]];
    index += 1;
    const decoding = performance.now();
    let bitmap;
    try {
      bitmap = await createImageBitmap(file, { colorSpaceConversion: "none", premultiplyAlpha: "none" });
    } catch {
      return badFrame(i, i / fps, `cannot decode ${file.name}`);
    }
    const timing = { decode_ms: performance.now() - decoding };
    const frame = captureFrame(bitmap, bitmap.width, bitmap.height, i, i / fps, 0, timing);
    bitmap.close();
    return frame;
  });
}

function once(target, ok, failed = "error") {
  return new Promise((resolve, reject) => {
    const done = () => { target.removeEventListener(failed, fail); resolve(); };
    const fail = () => { target.removeEventListener(ok, done); reject(target.error ?? new Error(failed)); };
    target.addEventListener(ok, done, { once: true });
    target.addEventListener(failed, fail, { once: true });
  });
}

/** Every frame of a picked video at the form's fps, by seeking (no frame is dropped, as `fogsight run`). */
async function runVideo(file) {
  const video = $("video");
  const fps = Number($("fps").value) || 25;
  video.src = URL.createObjectURL(file);
  try {
    await once(video, "loadeddata");
  } catch (error) {
    showMessage(`cannot read the video ${file.name}: the browser cannot decode it (${error.message || "media error"})`);
    return;
  }
  await begin();
  const frames = Math.floor(video.duration * fps + 1e-6);
  let index = 0;
  await pipeline(async () => {
    if (index >= frames) return null;
    const i = index;
    index += 1;
    video.currentTime = i / fps + 0.25 / fps;
    try {
      await once(video, "seeked");
    } catch {
      return badFrame(i, i / fps, `the video could not be decoded at ${(i / fps).toFixed(2)} s`);
    }
    return captureFrame(video, video.videoWidth, video.videoHeight, i, i / fps);
  });
}

const CAMERA_MESSAGES = {
  NotAllowedError: "No permission to use the camera: allow it in the browser's site settings, or pick a video file.",
  NotFoundError: "No camera found on this device: pick a video file instead.",
  NotReadableError: "The camera is in use by another app or cannot be read.",
  OverconstrainedError: "The camera cannot deliver frames of this size.",
  SecurityError: "The camera needs a secure page (https or localhost).",
};

/** The rear camera, live: the newest frame is captured while the worker runs the one before; the
 * frames in between are dropped. */
async function runCamera() {
  if (!navigator.mediaDevices?.getUserMedia) {
    showMessage("This browser offers no camera access (getUserMedia): open the page over https or localhost.");
    return;
  }
  const wanted = cameraFromForm();
  let stream;
  try {
    stream = await navigator.mediaDevices.getUserMedia({
      video: { facingMode: { ideal: "environment" }, width: { ideal: wanted.width }, height: { ideal: wanted.height } },
      audio: false,
    });
  } catch (error) {
    showMessage(CAMERA_MESSAGES[error.name] ?? `The camera could not be opened: ${error.message}`);
    return;
  }
  await begin();
  const video = $("video");
  video.srcObject = stream;
  await video.play();
  const started = performance.now();
  let index = 0;
  let presented = null;
  const maxFrames = Number(params.get("frames") ?? Infinity);
  await pipeline(async () => {
    if (index >= maxFrames || !stream.active) return null;
    const metadata = await new Promise((resolve) => video.requestVideoFrameCallback((now, meta) => resolve(meta)));
    const dropped = presented === null ? 0 : Math.max(0, metadata.presentedFrames - presented - 1);
    presented = metadata.presentedFrames;
    const t = (performance.now() - started) / 1e3;
    index += 1;
    return captureFrame(video, video.videoWidth, video.videoHeight, index - 1, t, dropped);
  });
  for (const track of stream.getTracks()) track.stop();
}

/** Runs a source; each starts the worker (`begin`) once its input is known to be readable. */
async function run(source) {
  page.started = true;
  page.done = false;
  try {
    await source();
  } catch (error) {
    if (!page.messages.length) showMessage(error.message ?? String(error));
  } finally {
    page.done = true;
  }
}

// -- start ----------------------------------------------------------------------------------

async function main() {
  if (typeof WebAssembly !== "object" || typeof Worker !== "function") {
    showMessage("This browser has no WebAssembly (or no Web Workers): fogsight cannot run the graphs here.");
    page.done = true;
    return;
  }
  try {
    const response = await fetch("models.json");
    if (!response.ok) throw new Error(`HTTP ${response.status}`);
    config = await response.json();
  } catch (error) {
    showMessage(`models.json could not be loaded (${error.message}): build the page with \`fogsight web build\``);
    page.done = true;
    return;
  }
  for (const graph of ["visibility", "dehaze"]) {
    const entry = config.models[graph];
    if (entry && entry.metadata.fogsight_version !== config.fogsight_version) {
      showMessage(`the ${graph} model is of another fogsight version (${entry.metadata.fogsight_version}); this page is fogsight ${config.fogsight_version}`);
    }
  }
  if (!config.models.dehaze) $("dehaze").disabled = true;
  fillCameraForm(config.camera);
  $("dehaze").checked = params.get("dehaze") === "1" && Boolean(config.models.dehaze);
  if (params.get("fps")) $("fps").value = params.get("fps");
  $("camera-file").addEventListener("change", (event) => event.target.files[0] && loadCameraFile(event.target.files[0]));
  $("start-camera").addEventListener("click", () => run(runCamera));
  $("source-file").addEventListener("change", (event) => {
    const files = [...event.target.files];
    if (!files.length) return;
    const videos = files.filter((file) => !file.type.startsWith("image/"));
    if (videos.length && files.length > 1) {
      showMessage("Pick one video file, or any number of images.");
      return;
    }
    run(videos.length ? () => runVideo(videos[0]) : () => runImages(files));
  });
  page.loaded = true;
  if (params.get("source") === "camera") run(runCamera);
}

main();

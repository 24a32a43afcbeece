// The page's Web Worker: the exported graphs in onnxruntime-web (WebAssembly) and the temporal logic
// of fogsight-core.js, one record per frame in the schema of `fogsight run --jsonl`.
import * as ort from "./ort/ort.wasm.min.mjs";
import { FogLogic, DEFAULT_MIN_VP_LINES, interleavePlanes, keepRoadBright, roadRegion } from "./fogsight-core.js";
import { checkModel } from "./onnx-metadata.js";

// The outputs the temporal logic reads (runtime/spec.py VISIBILITY declares them, and more).
const OUTPUTS = ["v_h", "vp_score", "vanishing_point", "v_i", "band", "band_top", "valid", "fog", "ambiguous", "k", "d_vis"];

let state = null;

const loading = {}; // ms per step of the models' loading, for `fogsight web check --bench`

async function openModel(entry, graph, version) {
  let t0 = performance.now();
  const response = await fetch(entry.url);
  if (!response.ok) throw new Error(`the ${graph} model ${entry.url} could not be loaded (HTTP ${response.status})`);
  const bytes = new Uint8Array(await response.arrayBuffer());
  const metadata = checkModel(bytes, graph, version, `the ${graph} model ${entry.url}`);
  loading[`${graph}_fetch_ms`] = performance.now() - t0;
  t0 = performance.now();
  let session;
  try {
    // As runtime/session.py: worker threads that spin between runs steal the cores (and a battery).
    session = await ort.InferenceSession.create(bytes, {
      executionProviders: ["wasm"],
      graphOptimizationLevel: "all",
      extra: { session: { intra_op: { allow_spinning: "0" } } },
    });
  } catch (error) {
    throw new Error(`the ${graph} model ${entry.url} is not loadable by onnxruntime-web (${error.message})`);
  }
  loading[`${graph}_session_ms`] = performance.now() - t0;
  return { session, metadata };
}

const scalarTensor = (value) => new ort.Tensor("float32", Float32Array.of(value), []);

/** The scalar inputs a model's metadata declares (runtime/modelinfo.py ModelInfo.feed): a camera
 * value from the form's camera, a parameter at the default the model was exported with. */
function scalarFeed(metadata, camera) {
  const feed = {};
  for (const input of metadata.inputs.slice(1)) {
    feed[input.name] = scalarTensor(input.source === "camera" ? camera[input.key] : input.default);
  }
  return feed;
}

async function init(message) {
  const started = performance.now();
  ort.env.wasm.wasmPaths = new URL("./ort/", import.meta.url).href;
  ort.env.wasm.numThreads = message.threads;
  ort.env.wasm.proxy = false;
  const visibility = await openModel(message.models.visibility, "visibility", message.version);
  const missing = OUTPUTS.filter((name) => !visibility.session.outputNames.includes(name));
  if (missing.length) throw new Error(`the visibility model has no output '${missing[0]}'`);
  const camera = message.camera;
  let dehaze = null;
  if (message.dehaze) {
    dehaze = await openModel(message.models.dehaze, "dehaze", message.version);
    dehaze.feed = scalarFeed(dehaze.metadata, camera);
  }
  const sides = Math.min(camera.width, camera.height);
  for (const [graph, model] of [["visibility", visibility], ["dehazing", dehaze]]) {
    if (model && sides < Number(model.metadata.min_side ?? 1)) {
      throw new Error(`the camera is ${camera.width}×${camera.height} px; the ${graph} graph needs ${model.metadata.min_side} px a side`);
    }
  }
  const hyper = visibility.metadata.hyper ?? {};
  state = {
    camera,
    visibility,
    dehaze,
    cameraFeed: scalarFeed(visibility.metadata, camera),
    logic: new FogLogic(camera, {
      fps: message.fps,
      friction: message.friction,
      minVpLines: Number(hyper.min_vp_lines ?? DEFAULT_MIN_VP_LINES),
    }),
  };
  return {
    type: "ready",
    threads: ort.env.wasm.numThreads,
    isolated: self.crossOriginIsolated === true,
    load_ms: performance.now() - started,
    loading,
  };
}

/** One frame: the page sends its RGB levels (it has already found a blank or non-daylight frame and
 * sends the reason and status instead), the worker runs the graphs and the temporal logic. */
async function frame(message) {
  const received = performance.now();
  const { camera, logic } = state;
  const options = { dropped: message.dropped ?? 0, note: message.note ?? null };
  if (message.reason !== undefined) {
    const status = message.status ?? "bad_frame";
    return { type: "result", ...logic.bad(message.index, message.t, message.reason, { ...options, status }) };
  }
  const rgb = new Uint8Array(message.rgb);
  const frameTensor = new ort.Tensor("uint8", rgb, [camera.height, camera.width, 3]);
  const timing = {};
  let outputs;
  let t0 = performance.now();
  try {
    const frameInput = state.visibility.metadata.inputs[0].name;
    outputs = await state.visibility.session.run({ [frameInput]: frameTensor, ...state.cameraFeed }, OUTPUTS);
  } catch (error) {
    return { type: "result", ...logic.bad(message.index, message.t, `the visibility graph failed: ${error.message}`, options) };
  }
  timing.visibility_ms = performance.now() - t0;
  const values = Object.fromEntries(OUTPUTS.map((name) => [name, outputs[name].data]));
  const { record, tracked } = logic.process(message.index, message.t, values, options);
  const estimate = tracked.frame;
  let dehazed = null;
  if (state.dehaze) {
    t0 = performance.now();
    const frameInput = state.dehaze.metadata.inputs[0].name;
    const restored = await state.dehaze.session.run({ [frameInput]: frameTensor, ...state.dehaze.feed }, ["restored"]);
    // The view is never darker than the scene on the road (runtime/view_guard.py); RGB: the page makes
    // the RGBA it draws.
    const region = roadRegion(camera.height, camera.width, estimate.band, estimate.band_top);
    const levels = keepRoadBright(rgb, interleavePlanes(restored.restored.data), camera.width, region).view;
    dehazed = levels.byteLength === levels.buffer.byteLength ? levels.buffer : levels.slice().buffer;
    timing.dehaze_ms = performance.now() - t0;
  }
  timing.worker_ms = performance.now() - received;
  const overlay = { band: estimate.band, band_top: estimate.band_top, vanishing_point: estimate.vanishing_point, vp_found: estimate.vp_found };
  return { type: "result", record, overlay, dehazed, timing };
}

self.onmessage = async (event) => {
  const message = event.data;
  try {
    if (message.type === "init") self.postMessage(await init(message));
    else if (message.type === "frame") {
      const reply = await frame(message);
      self.postMessage(reply, reply.dehazed ? [reply.dehazed] : []);
    }
  } catch (error) {
    self.postMessage({ type: "error", message: error.message ?? String(error) });
  }
};

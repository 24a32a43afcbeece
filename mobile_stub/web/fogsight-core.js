// The temporal logic of fogsight's runtime, written once for the web: the per-frame graph outputs in,
// one record per frame out, in the schema of `fogsight run --jsonl`. It mirrors, function by function,
// runtime/physics.py (the laws), runtime/advisory.py (advise, resolvable distance), runtime/temporal.py
// (HorizonFilter, InflectionFilter, AdvisoryHold), runtime/visibility.py (frame_visibility,
// VisibilityTracker), runtime/daylight.py (daylight_problem) and runtime/pipeline.py (the windows set
// in seconds, the record and its status);
// tests/mobile_stub/test_web.py holds it to them by replaying one recorded sequence through both.
// Plain ES module, no DOM: it runs in the page's Worker and under Node.

// -- runtime/physics.py ---------------------------------------------------------------------------

export const G = 9.8; // m/s²
export const REACTION_S = 5.0; // R_t, s
export const FRICTION = { wet: 0.35, dry: 0.7 };
export const VISIBILITY_FACTOR = 3.0;
// (lower bound of the visibility in m, class), densest last
const FOG_CLASS_BOUNDS = [
  [1000.0, "none"],
  [300.0, "low"],
  [100.0, "moderate"],
  [50.0, "dense"],
  [0.0, "very_dense"],
];
// "unknown" (nothing measured) ranks above "no fog" (runtime/temporal.py _DENSITY).
const DENSITY = ["unknown", "none", "low", "moderate", "dense", "very_dense"];

export const horizonRow = (cy, focalPx, pitchRad) => cy - focalPx * Math.tan(pitchRad);
export const lam = (focalPx, mountHeightM, pitchRad) => (focalPx * mountHeightM) / Math.cos(pitchRad);
export const pitchFromHorizon = (cy, focalPx, vH) => Math.atan((cy - vH) / focalPx);
export const visibilityFromExtinction = (k) => (k > 0 ? VISIBILITY_FACTOR / k : Infinity);
export const visibilityFromSeparation = (separationPx, lamPxM) =>
  (VISIBILITY_FACTOR * lamPxM) / (2.0 * separationPx);

export function fogCategory(visibilityM) {
  if (!(visibilityM >= 0)) throw new RangeError(`visibility must be a distance >= 0 m (got ${visibilityM})`);
  for (const [lower, category] of FOG_CLASS_BOUNDS) if (visibilityM >= lower) return category;
  throw new Error("unreachable");
}

export function frictionCoefficient(friction) {
  if (typeof friction === "string") {
    if (!(friction in FRICTION)) throw new RangeError(`friction must be a number or wet/dry (got ${friction})`);
    return FRICTION[friction];
  }
  if (!(Number.isFinite(friction) && friction > 0)) throw new RangeError(`friction must be > 0 (got ${friction})`);
  return friction;
}

export function safeSpeedMs(visibilityM, f, reactionS = REACTION_S, g = G) {
  const gf = g * f;
  if (visibilityM === Infinity) return Infinity;
  const a = gf * reactionS;
  // 2 gf d / (a + sqrt(a² + 2 gf d)), as in physics.py (no cancellation).
  return visibilityM > 0 ? (2.0 * gf * visibilityM) / (a + Math.sqrt(a * a + 2.0 * gf * visibilityM)) : 0.0;
}

export const brakingDistanceM = (v, f, g = G) => (v * v) / (2.0 * g * f);
export const brakingTimeS = (v, f, g = G) => v / (g * f);

// -- runtime/camera.py (the geometry the tracker uses) ----------------------------------------------

export const CAMERA_KEYS = ["width", "height", "focal_px", "cx", "cy", "mount_height_m", "pitch_deg", "tone_gamma"];
const CAMERA_OPTIONAL = { tone_gamma: 1.0 }; // keys camera.toml may leave out, with their default

/** The camera's values checked as runtime/camera.py checks them; throws an Error with the key. */
export function checkCamera(table) {
  const camera = {};
  for (const key of CAMERA_KEYS) {
    const given = table[key];
    const value = (given === undefined || given === "") && key in CAMERA_OPTIONAL ? CAMERA_OPTIONAL[key] : given;
    if (value === undefined || value === null || value === "") throw new Error(`[camera] is missing the key '${key}'`);
    const number = Number(value);
    if (!Number.isFinite(number)) throw new Error(`[camera] ${key} must be a number (got ${value})`);
    camera[key] = number;
  }
  for (const key of ["width", "height"]) {
    if (!Number.isInteger(camera[key]) || camera[key] <= 0) throw new Error(`[camera] ${key} must be an integer > 0`);
  }
  if (camera.focal_px <= 0) throw new Error(`[camera] focal_px must be > 0 (got ${camera.focal_px})`);
  if (!(camera.cx >= 0 && camera.cx <= camera.width)) throw new Error(`[camera] cx must lie inside the frame`);
  if (!(camera.cy >= 0 && camera.cy <= camera.height)) throw new Error(`[camera] cy must lie inside the frame`);
  if (!(camera.mount_height_m > 0 && camera.mount_height_m <= 10)) throw new Error(`[camera] mount_height_m must be in (0, 10] m`);
  if (Math.abs(camera.pitch_deg) > 30) throw new Error(`[camera] pitch_deg must be within ±30 degrees`);
  if (!(camera.tone_gamma >= 0.5 && camera.tone_gamma <= 3.5)) throw new Error(`[camera] tone_gamma must be in [0.5, 3.5]`);
  return camera;
}

const pitchRad = (camera) => (camera.pitch_deg * Math.PI) / 180;
const lamAt = (camera, vH) => lam(camera.focal_px, camera.mount_height_m, pitchFromHorizon(camera.cy, camera.focal_px, vH));

// -- runtime/advisory.py --------------------------------------------------------------------------

export const MIN_SEPARATION_PX = 4.0;

export const resolvableVisibilityM = (camera, vH, minSeparationPx = MIN_SEPARATION_PX) =>
  visibilityFromSeparation(minSeparationPx, lamAt(camera, vH));

function advisory(category, visibilityM, speedMs, brakingM, brakingS, atLeastM, friction, lowM = null, highM = null) {
  return {
    visibility_low_m: lowM,
    visibility_high_m: highM,
    category,
    visibility_m: visibilityM,
    speed_ms: speedMs,
    speed_kmh: speedMs === null ? null : speedMs * 3.6,
    braking_distance_m: brakingM,
    braking_time_s: brakingS,
    visibility_at_least_m: atLeastM,
    friction,
  };
}

/** advise(): the fog class and maximum safe speed for a visibility (null: not measurable);
 * measured false: nothing was measured, class "unknown" without a bound or a speed. */
export function advise(visibilityM, { friction = "wet", reactionS = REACTION_S, resolvableM = null, g = G, measured = true, lowM = null, highM = null } = {}) {
  const f = frictionCoefficient(friction);
  if (!measured) return advisory("unknown", null, null, null, null, null, f);
  if (visibilityM !== null) fogCategory(visibilityM);
  const beyond = visibilityM === null || visibilityM === Infinity;
  // No fog detected, or none the camera resolves: "no fog", and how far the camera sees.
  if (resolvableM !== null && (beyond || visibilityM >= resolvableM)) {
    return advisory("none", null, null, null, null, resolvableM, f);
  }
  if (beyond) return advisory("none", visibilityM, null, null, null, null, f);
  const category = fogCategory(visibilityM);
  if (lowM !== null && !(lowM > 0 && lowM <= visibilityM && visibilityM <= (highM === null ? Infinity : highM))) {
    throw new RangeError(`the range ${lowM}..${highM} m must hold the visibility ${visibilityM} m`);
  }
  if (category === "none") return advisory(category, visibilityM, null, null, null, null, f, lowM, highM);
  // The speed and braking figures are those of the range's lower end.
  const v = safeSpeedMs(lowM === null ? visibilityM : lowM, f, reactionS, g);
  return advisory(category, visibilityM, v, brakingDistanceM(v, f, g), brakingTimeS(v, f, g), null, f, lowM, highM);
}

// -- runtime/temporal.py --------------------------------------------------------------------------

const finite = (value) => value !== null && value !== undefined && Number.isFinite(value);

/** v_h from the vanishing point with the highest consensus score among the last `window` frames. */
export class HorizonFilter {
  constructor(calibratedRow, window = 75, minConsensus = 3.0) {
    if (window < 1) throw new RangeError(`window must be at least 1 frame, got ${window}`);
    this.calibratedRow = calibratedRow;
    this.minConsensus = minConsensus;
    this.window = window;
    this.seen = []; // [frame, score, row]
    this.frame = -1;
  }

  update(row, consensus) {
    this.frame += 1;
    while (this.seen.length && this.seen[0][0] <= this.frame - this.window) this.seen.shift();
    if (finite(row) && finite(consensus) && consensus >= this.minConsensus) this.seen.push([this.frame, consensus, row]);
    if (!this.seen.length) return { row: this.calibratedRow, consensus: 0.0, fromCalibration: true, ageFrames: 0 };
    // Highest score wins; on equal scores the newer one.
    let best = this.seen[0];
    for (const entry of this.seen) if (entry[1] > best[1] || (entry[1] === best[1] && entry[0] > best[0])) best = entry;
    return { row: best[2], consensus: best[1], fromCalibration: false, ageFrames: this.frame - best[0] };
  }
}

/** Median of the last `window` valid per-frame rows; dropped after `maxHold` frames without one;
 * reported only once `minValid` of the last `window` frames gave a value. */
export class InflectionFilter {
  constructor(window = 15, maxHold = 125, minValid = 1) {
    if (window < 1 || maxHold < 1 || minValid < 1) {
      throw new RangeError(`window, max_hold and min_valid must be at least 1, got ${window}, ${maxHold}, ${minValid}`);
    }
    this.window = window;
    this.maxHold = maxHold;
    this.minValid = minValid;
    this.values = [];
    this.validFrames = []; // whether each of the last `window` frames gave a value
    this.established = false;
    this.age = 0;
  }

  update(row) {
    const valid = finite(row);
    this.validFrames.push(valid);
    if (this.validFrames.length > this.window) this.validFrames.shift();
    if (valid) {
      this.values.push(row);
      if (this.values.length > this.window) this.values.shift();
      this.age = 0;
    } else {
      this.age += 1;
      if (this.age > this.maxHold) {
        this.values = [];
        this.established = false;
      }
    }
    if (this.validFrames.filter(Boolean).length >= this.minValid) this.established = true;
    if (!this.values.length || !this.established) return { row: null, validInWindow: this.values.length, ageFrames: this.age, spread: null };
    const m = median(this.values);
    const spread = MAD_TO_SIGMA * median(this.values.map((value) => Math.abs(value - m)));
    return { row: m, validInWindow: this.values.length, ageFrames: this.age, spread };
  }
}

export const MAD_TO_SIGMA = 1.4826; // the median absolute deviation of a normal distribution is 0.6745 σ

function median(values) {
  const ordered = [...values].sort((a, b) => a - b);
  const middle = Math.floor(ordered.length / 2);
  return ordered.length % 2 ? ordered[middle] : 0.5 * (ordered[middle - 1] + ordered[middle]);
}

// Lexicographic comparison of [speed, -density] ranks.
const compareRank = (a, b) => (a[0] !== b[0] ? (a[0] < b[0] ? -1 : 1) : a[1] - b[1]);

/** The advisory shown: a step down (fog onset, denser fog, a lower speed) once the median of the
 * frames of the last confirm_s (at least 3, after confirm_s of frames) ranks below the shown one, to
 * that median frame's; a frame of the shown class within margin of the shown speed with its own
 * figures (the shown speed stays the reference); a higher one only after it has held for hold_s (and
 * rises by more than margin, or changes the class). */
export class AdvisoryHold {
  static MIN_CONFIRM_FRAMES = 3; // a median of fewer frames is no confirmation across frames

  constructor(holdS = 3.0, { margin = 0.05, confirmS = 0.5, initial = null } = {}) {
    for (const value of [holdS, margin, confirmS]) {
      if (!(value >= 0 && Number.isFinite(value))) {
        throw new RangeError(`hold_s, margin and confirm_s must be >= 0, got ${holdS}, ${margin}, ${confirmS}`);
      }
    }
    this.holdS = holdS;
    this.margin = margin;
    this.confirmS = confirmS;
    this.recent = []; // [t, rank, advisory] over the last max(hold_s, confirm_s)
    this.shown = initial === null ? null : [-Infinity, AdvisoryHold.rank(initial), initial];
    this.start = null; // the first frame's time
  }

  static rank(adv) {
    return [adv.speed_ms === null ? Infinity : adv.speed_ms, -DENSITY.indexOf(adv.category)];
  }

  /** The shown class and a speed within margin of the shown one (both none: alike). */
  alike(rank, adv) {
    const [shownRank, shown] = [this.shown[1], this.shown[2]];
    if (adv.category !== shown.category) return false;
    // no limit: alike only to no limit
    if (!Number.isFinite(rank[0]) || !Number.isFinite(shownRank[0])) return rank[0] === shownRank[0];
    return Math.abs(rank[0] - shownRank[0]) <= this.margin * shownRank[0];
  }

  update(tS, adv) {
    const entry = [tS, AdvisoryHold.rank(adv), adv];
    if (this.start === null) this.start = entry[0];
    this.recent.push(entry);
    while (this.recent[0][0] < entry[0] - Math.max(this.holdS, this.confirmS)) this.recent.shift();
    const shown = this.shown;
    if (shown === null) {
      this.shown = entry;
      return adv;
    }
    if (this.alike(entry[1], adv)) {
      this.shown = [shown[0], shown[1], adv]; // the frame's own figures; the shown rank stays the reference
      return adv;
    }
    const window = this.recent.filter((e) => e[0] >= entry[0] - this.confirmS);
    const confirmable = this.confirmS === 0 || window.length >= AdvisoryHold.MIN_CONFIRM_FRAMES;
    if (entry[0] - this.start >= this.confirmS && confirmable) {
      window.sort((a, b) => compareRank(a[1], b[1]) || a[0] - b[0]);
      const chosen = window[Math.floor(window.length / 2)]; // the less severe of the two middle ones
      if (compareRank(chosen[1], shown[1]) < 0) {
        this.shown = [entry[0], chosen[1], chosen[2]]; // the hold counts from now
        return chosen[2];
      }
    }
    if (compareRank(entry[1], shown[1]) < 0) return shown[2]; // below, not yet confirmed
    let lowest = null; // the newest of the lowest rank over the last hold_s
    for (const e of this.recent) {
      if (e[0] < entry[0] - this.holdS) continue;
      const c = lowest === null ? -1 : compareRank(e[1], lowest[1]);
      if (c < 0 || (c === 0 && e[0] > lowest[0])) lowest = e;
    }
    if (shown[0] < entry[0] - this.holdS && compareRank(lowest[1], shown[1]) > 0) {
      const rises = lowest[1][0] > shown[1][0] * (1.0 + this.margin);
      if (rises || lowest[2].category !== shown[2].category) this.shown = lowest;
    }
    return this.shown[2];
  }
}

// -- runtime/visibility.py ------------------------------------------------------------------------

export const DEFAULT_MIN_VP_LINES = 3.0;
export const ROW_QUANTUM_PX = 0.5; // v_i and v_h are each found to about half a row

/** says_no_fog(): the frame's own evidence of no fog (an inflection point not below the horizon, or a
 * road band without one); a frame without a band measured nothing. */
export function saysNoFog(estimate, height) {
  if (estimate.valid) return !estimate.fog;
  if (estimate.ambiguous) return false; // a fit of the sky's profile without an error minimum
  return estimate.band_top < height - 1;
}
const scalar = (value) => Number(ArrayBuffer.isView(value) || Array.isArray(value) ? value[0] : value);
const pair = (value) => [Number(value[0]), Number(value[1])];

/** frame_visibility(): the typed per-frame estimate from the graph's outputs (arrays or numbers). */
export function frameVisibility(out, minVpLines = DEFAULT_MIN_VP_LINES) {
  const valid = Boolean(scalar(out.valid));
  const fog = Boolean(scalar(out.fog));
  const dVis = scalar(out.d_vis);
  const score = scalar(out.vp_score);
  return {
    v_h: scalar(out.v_h),
    vp_score: score,
    vanishing_point: pair(out.vanishing_point),
    vp_found: score >= minVpLines,
    band: pair(out.band),
    band_top: Math.trunc(scalar(out.band_top)),
    valid,
    fog,
    ambiguous: out.ambiguous === undefined ? false : Boolean(scalar(out.ambiguous)),
    v_i: valid ? scalar(out.v_i) : null,
    k_per_m: fog ? scalar(out.k) : null,
    d_vis_m: fog && Number.isFinite(dVis) ? dVis : null,
  };
}

/** VisibilityTracker.integrate(): filtered horizon and inflection row, then the advisory. */
export class VisibilityTracker {
  constructor(camera, { horizonWindow = 75, inflectionWindow = 15, maxHold = 125, minConsensus = DEFAULT_MIN_VP_LINES, friction = "wet", minValid = 1 } = {}) {
    this.camera = camera;
    this.friction = friction;
    this.minValid = minValid;
    this.inflectionWindow = inflectionWindow;
    this.noFog = []; // whether each of the last inflectionWindow frames said "no fog"
    this.fog = []; // whether each of them had an inflection point below the horizon
    this.horizon = new HorizonFilter(horizonRow(camera.cy, camera.focal_px, pitchRad(camera)), horizonWindow, minConsensus);
    this.separation = new InflectionFilter(inflectionWindow, maxHold, minValid);
    this.frames = 0;
  }

  integrate(estimate) {
    this.frames += 1;
    const horizon = this.horizon.update(
      estimate.vp_found ? estimate.vanishing_point[1] : null,
      estimate.vp_found ? estimate.vp_score : null,
    );
    let separation = null;
    if (estimate.v_i !== null) separation = estimate.v_i - (estimate.vp_found ? estimate.v_h : horizon.row);
    const filtered = this.separation.update(separation);
    this.noFog.push(saysNoFog(estimate, this.camera.height));
    this.fog.push(estimate.valid && estimate.fog);
    for (const votes of [this.noFog, this.fog]) if (votes.length > this.inflectionWindow) votes.shift();
    const noFogVotes = this.noFog.filter(Boolean).length;
    const outvoted = noFogVotes > this.fog.filter(Boolean).length;
    const measured = filtered.row !== null || noFogVotes >= this.minValid;
    const vH = horizon.row;
    const vI = filtered.row === null || outvoted ? null : vH + filtered.row;
    let k = null;
    let visibility = null;
    let low = null;
    let high = null;
    if (vI !== null && vI > vH) {
      k = (2.0 * (vI - vH)) / lamAt(this.camera, vH);
      visibility = visibilityFromExtinction(k);
      // VisibilityTracker.visibility_range: the separation ± (ROW_QUANTUM_PX + the window's spread).
      const separation = vI - vH;
      const delta = ROW_QUANTUM_PX + (filtered.spread ?? 0.0);
      const at = (row) => visibilityFromExtinction((2.0 * (row - vH)) / lamAt(this.camera, vH));
      low = at(vH + separation + delta);
      high = separation <= delta ? Infinity : at(vH + separation - delta);
    }
    const resolvable = resolvableVisibilityM(this.camera, vH);
    return {
      frame: estimate,
      horizon_row: vH,
      horizon_consensus: horizon.consensus,
      inflection_row: vI,
      fog: k !== null,
      k_per_m: k,
      visibility_m: visibility,
      resolvable_m: resolvable,
      advisory: advise(visibility, { friction: this.friction, resolvableM: resolvable, measured, lowM: low, highM: high }),
      measured,
    };
  }
}

// -- runtime/daylight.py -------------------------------------------------------------------------

export const TOO_DARK_LEVEL = 35; // median grey level below this: night, a tunnel, a hand over the lens
export const SATURATED_LEVEL = 250;
export const OVEREXPOSED_SHARE = 0.35; // share of the lower half (the road) saturated
export const BACKLIT_DARK_LEVEL = 60; // the sky half saturated while the road half's median is below this
export const COVERED_STD = 3.0; // grey levels: hardly anything but sensor noise in the whole frame

/** Python's format(x, f".{digits}f") for x >= 0: correctly rounded, ties (exact in binary) to even;
 * Number.toFixed rounds ties up. */
export function pyFixed(x, digits) {
  const scale = 10 ** digits;
  const twice = x * 2 ** (digits + 1); // exact: a power of two
  // x·10^d is a tie k + ½ exactly when x = odd / 2^(d+1) (the 5^d of 10^d cannot be in a binary fraction).
  if (Number.isInteger(twice) && twice % 2 === 1) {
    const floor = Math.floor(x * scale);
    return ((floor % 2 === 0 ? floor : floor + 1) / scale).toFixed(digits);
  }
  return x.toFixed(digits);
}

// np.median of a histogram of n uint8 values (the mean of the two middle ones for an even n).
function histogramMedian(histogram, n) {
  const at = (rank) => {
    let seen = 0;
    for (let level = 0; level < 256; level++) {
      seen += histogram[level];
      if (seen > rank) return level;
    }
    throw new Error("unreachable");
  };
  return n % 2 ? at((n - 1) / 2) : 0.5 * (at(n / 2 - 1) + at(n / 2));
}

/** daylight_problem(): why the (height, width, 3) uint8 RGB frame is not a daylight view of the road,
 * or null. The grey levels of every 4th pixel, as OpenCV's RGB2GRAY makes them (BT.601 in 15-bit
 * fixed point), in the sky half and the road half. */
export function daylightProblem(rgb, width, height) {
  const rows = Math.ceil(height / 4);
  const half = Math.floor(rows / 2);
  const upper = new Float64Array(256);
  const lower = new Float64Array(256);
  let n = 0;
  let upperN = 0;
  for (let y = 0; y < height; y += 4) {
    const histogram = y / 4 < half ? upper : lower;
    for (let x = 0; x < width; x += 4) {
      const i = (y * width + x) * 3;
      histogram[(rgb[i] * 9798 + rgb[i + 1] * 19235 + rgb[i + 2] * 3735 + 16384) >> 15] += 1;
      n += 1;
    }
    if (y / 4 < half) upperN = n;
  }
  const lowerN = n - upperN;
  const all = upper.map((count, level) => count + lower[level]);
  const median = histogramMedian(all, n);
  if (median < TOO_DARK_LEVEL) return `not daylight: too dark (median grey ${pyFixed(median, 0)} < ${TOO_DARK_LEVEL})`;
  const lowerMedian = histogramMedian(lower, lowerN);
  if (histogramMedian(upper, upperN) >= SATURATED_LEVEL && lowerMedian < BACKLIT_DARK_LEVEL) {
    return `not daylight: backlit (saturated sky over a road of median grey ${pyFixed(lowerMedian, 0)})`;
  }
  let saturatedCount = 0;
  for (let level = SATURATED_LEVEL; level < 256; level++) saturatedCount += lower[level];
  const saturated = saturatedCount / lowerN;
  if (saturated > OVEREXPOSED_SHARE) {
    return `not daylight: overexposed (${pyFixed(100 * saturated, 0)} % of the road half saturated)`;
  }
  let sum = 0;
  for (let level = 0; level < 256; level++) sum += all[level] * level;
  const mean = sum / n;
  let squares = 0;
  for (let level = 0; level < 256; level++) squares += all[level] * (level - mean) ** 2;
  const std = Math.sqrt(squares / n);
  if (std < COVERED_STD) {
    return `covered lens? the frame is almost uniform (grey ${pyFixed(median, 0)} ± ${pyFixed(std, 1)})`;
  }
  return null;
}

// -- runtime/pipeline.py --------------------------------------------------------------------------

/** Python's round(): half to even, so the windows set in seconds are the same frames. */
export function roundHalfEven(x) {
  const floor = Math.floor(x);
  const diff = x - floor;
  if (diff > 0.5) return floor + 1;
  if (diff < 0.5) return floor;
  return floor % 2 === 0 ? floor : floor + 1;
}

function jsonNumber(value) {
  if (typeof value !== "number") return value;
  if (!Number.isFinite(value)) return null;
  return Math.round(value * 1e4) / 1e4;
}

const RECORD_KEYS = [
  "frame", "t", "status", "reason", "fog", "category", "visibility_m", "visibility_at_least_m", "visibility_low_m", "visibility_high_m", "speed_ms",
  "speed_kmh", "braking_distance_m", "braking_time_s", "horizon_row", "inflection_row", "k", "consensus", "fade", "latency_ms",
  "dropped", "note",
];

/** The frame loop's state of FogPipeline: tracker, advisory hold, and the record of each frame. */
export class FogLogic {
  constructor(camera, { fps = 25.0, holdS = 3.0, confirmS = 0.5, minValid = null, friction = "wet", minVpLines = DEFAULT_MIN_VP_LINES } = {}) {
    this.camera = camera;
    this.minVpLines = minVpLines;
    this.tracker = new VisibilityTracker(camera, {
      horizonWindow: Math.max(1, roundHalfEven(3.0 * fps)),
      inflectionWindow: Math.max(3, roundHalfEven(0.6 * fps)),
      maxHold: Math.max(1, roundHalfEven(5.0 * fps)),
      minConsensus: minVpLines,
      friction,
      minValid: minValid === null ? Math.max(1, roundHalfEven(0.12 * fps)) : minValid,
    });
    // Before the first usable frame nothing is known: class "unknown", no limit (the records say why).
    this.shown = advise(null, { friction, measured: false });
    this.hold = new AdvisoryHold(holdS, { confirmS, initial: this.shown });
    this.last = null;
  }

  /** One frame's graph outputs → { record, tracked }. */
  process(index, tS, outputs, { dropped = 0, note = null } = {}) {
    const estimate = frameVisibility(outputs, this.minVpLines);
    const tracked = this.tracker.integrate(estimate);
    this.last = tracked;
    this.shown = this.hold.update(tS, tracked.advisory);
    let status = "ok";
    let reason = null;
    if (!estimate.valid) {
      status = "no_estimate";
      reason = estimate.band_top >= this.camera.height - 1
        ? "no road band crosses the region grown from the road"
        : "no inflection point in the road band's profile";
    }
    return { record: this.record(index, tS, status, reason, dropped, note), tracked };
  }

  /** A frame that could not be used (bad_frame), or one that is not daylight (no_estimate, with
   * daylightProblem's reason): nothing is updated, the held advisory repeats. */
  bad(index, tS, reason, { dropped = 0, status = "bad_frame" } = {}) {
    return { record: this.record(index, tS, status, reason, dropped, null), tracked: this.last };
  }

  record(index, tS, status, reason, dropped, note) {
    const tracked = this.last;
    const shown = this.shown;
    const values = {
      frame: index,
      t: Math.round(tS * 1e6) / 1e6,
      status,
      reason,
      fog: tracked ? tracked.fog : false,
      category: shown.category,
      visibility_m: shown.visibility_m,
      visibility_at_least_m: shown.visibility_at_least_m,
      visibility_low_m: shown.visibility_low_m,
      visibility_high_m: shown.visibility_high_m,
      speed_ms: shown.speed_ms,
      speed_kmh: shown.speed_kmh,
      braking_distance_m: shown.braking_distance_m,
      braking_time_s: shown.braking_time_s,
      horizon_row: tracked ? tracked.horizon_row : null,
      inflection_row: tracked ? tracked.inflection_row : null,
      k: tracked ? tracked.k_per_m : null,
      consensus: tracked ? tracked.horizon_consensus : null,
      fade: null, // the page does not run FADE
      latency_ms: 0.0, // set by the page when the record reaches it
      dropped,
      note,
    };
    const record = {};
    for (const key of RECORD_KEYS) record[key] = jsonNumber(values[key]);
    return record;
  }
}

/** The driver's speed: km/h rounded down to a multiple of 5 (mobile_stub/overlay.py display_speed_kmh). */
export const displaySpeedKmh = (speedMs) => Math.floor((speedMs * 3.6) / 5) * 5;

/** The advisory line of a record (mobile_stub/overlay.py advisory_text). */
export function advisoryText(record) {
  if (record.category === "unknown") return "no estimate | no speed advice"; // neither fog nor "no fog"
  let parts = [record.category === "none" ? "no fog" : `${record.category.replace("_", " ")} fog`];
  if (record.visibility_m !== null) parts.push(`visibility ${pyFixed(record.visibility_m, 0)} m`);
  else if (record.visibility_at_least_m !== null) {
    parts.push(`visibility > ${pyFixed(record.visibility_at_least_m, 0)} m`); // no fog: how far it sees
  }
  parts.push(record.speed_ms !== null ? `max ${displaySpeedKmh(record.speed_ms)} km/h` : "no fog speed limit");
  return parts.join(" | ");
}

// -- the dehazed view's guard (runtime/view_guard.py) ---------------------------------------------

export const MIN_ROAD_LUMA_RATIO = 0.8;
const LUMA = [0.299, 0.587, 0.114];

/** road_region(): rows [top, bottom) and columns [left, right) of the road — the graph's band (its
 * columns, from its top row down) when it has one, else the bottom third of the frame. */
export function roadRegion(height, width, band, bandTop) {
  const [left, right] = band;
  if (bandTop >= 0 && bandTop < height - 1 && left >= 0 && left < right && right <= width) {
    return { top: bandTop, bottom: height, left, right };
  }
  return { top: Math.floor((2 * height) / 3), bottom: height, left: 0, right: width };
}

/** (3, H, W) RGB planes → (H, W, 3) interleaved levels (the dehazing graph leaves its output planar, as
 * the Python runtime interleaves it with OpenCV's merge). */
export function interleavePlanes(planes) {
  const size = planes.length / 3;
  const rgb = new Uint8Array(planes.length);
  for (let i = 0, j = 0; i < size; i++, j += 3) {
    rgb[j] = planes[i];
    rgb[j + 1] = planes[size + i];
    rgb[j + 2] = planes[2 * size + i];
  }
  return rgb;
}

function meanLuma(rgb, width, region) {
  const sums = [0, 0, 0];
  for (let row = region.top; row < region.bottom; row++) {
    for (let i = (row * width + region.left) * 3, end = (row * width + region.right) * 3; i < end; i += 3) {
      sums[0] += rgb[i];
      sums[1] += rgb[i + 1];
      sums[2] += rgb[i + 2];
    }
  }
  const count = (region.bottom - region.top) * (region.right - region.left);
  return (sums[0] / count) * LUMA[0] + (sums[1] / count) * LUMA[1] + (sums[2] / count) * LUMA[2];
}

/** keep_road_bright(): the view to show (RGB levels) and the share α of the restoration in it: where
 * the restored road's mean luma is under `ratio` × the frame's, α·restored + (1 − α)·frame with the
 * largest α that keeps the ratio; otherwise the restoration as it is (α = 1). */
export function keepRoadBright(frame, restored, width, region, ratio = MIN_ROAD_LUMA_RATIO) {
  const before = meanLuma(frame, width, region);
  const after = meanLuma(restored, width, region);
  const floor = Math.min(ratio * before + 0.5, before);
  if (after >= floor) return { view: restored, alpha: 1.0 };
  const alpha = (before - floor) / (before - after);
  const view = new Uint8Array(restored.length); // a Uint8Array clamps; Math.round as OpenCV's rounding
  for (let i = 0; i < view.length; i++) view[i] = Math.round(alpha * restored[i] + (1.0 - alpha) * frame[i]);
  return { view, alpha };
}

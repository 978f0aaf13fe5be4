// mvtap in the browser: an ES module over mvtap_web_relaxed.wasm or
// mvtap_web.wasm (plain exports, no generated glue). See docs/web.md.
//
//   import { init, Tracker, simdLevel } from './mvtap.js';
//   await init();                               // or init({ simd: 'relaxed' | 'simd128' | 'auto' })
//   simdLevel();                                // 'relaxed' or 'simd128': the module init loaded
//   const tracker = Tracker.fromBytes(bytes);   // .safetensors / .pth / .ckpt
//   const klt = Tracker.klt();
//   const out = tracker.track(scene, { iters: 4, resolution: 'model', onProgress });
//   const stream = tracker.online({ views, height, width, queries, intrinsics, extrinsics });
//   for (const frame of live) for (const f of stream.push(frame)) draw(f);  // f.frame, f.tracks, ...
//   for (const f of stream.finish()) draw(f);
//   stream.free(); tracker.free(); klt.free();
//
// Also exported for the demo page: synth(params) and lift(scene, view).

let wasm = null; // the instance's exports
let broken = null; // message of a panic that stopped the instance
let panicMessage = null;
let progressCallback = null;
let progressError = null;

const textDecoder = new TextDecoder();

function memory() {
  return wasm.exports.memory.buffer;
}

function readString(ptr, len) {
  return textDecoder.decode(new Uint8Array(memory(), ptr >>> 0, len >>> 0));
}

const imports = {
  mvtap: {
    progress(done, total) {
      if (progressCallback === null) return 0;
      try {
        return progressCallback(done >>> 0, total >>> 0) === true ? 1 : 0;
      } catch (e) {
        // Never unwind through wasm frames: stop the run, rethrow after.
        progressError = e;
        return 1;
      }
    },
    panicked(ptr, len) {
      panicMessage = readString(ptr, len);
    },
  },
};

// Two builds of the engine sit next to this module (web/build.sh):
// mvtap_web_relaxed.wasm uses relaxed SIMD (f32x4.relaxed_madd: fused
// multiply-add where the CPU has it), mvtap_web.wasm plain simd128.
const MODULES = { relaxed: 'mvtap_web_relaxed.wasm', simd128: 'mvtap_web.wasm' };
const LEVELS = ['none', 'simd128', 'relaxed']; // mvtap_web_simd_level()'s answers

// The smallest modules using one instruction of each proposal: a function
// (v128, v128, v128) -> v128 returning f32x4.mul(a, b) (simd128) or
// f32x4.relaxed_madd(a, b, c) (relaxed SIMD). A browser validates a module
// only if it implements every instruction in it.
const PROBE_HEAD = [0x00, 0x61, 0x73, 0x6d, 0x01, 0x00, 0x00, 0x00,
  0x01, 0x08, 0x01, 0x60, 0x03, 0x7b, 0x7b, 0x7b, 0x01, 0x7b, // type: (v128 v128 v128) -> v128
  0x03, 0x02, 0x01, 0x00]; // one function of that type
const PROBE_SIMD128 = new Uint8Array([...PROBE_HEAD,
  0x0a, 0x0b, 0x01, 0x09, 0x00, 0x20, 0x00, 0x20, 0x01, 0xfd, 0xe6, 0x01, 0x0b]); // local.get 0 1, f32x4.mul
const PROBE_RELAXED = new Uint8Array([...PROBE_HEAD,
  0x0a, 0x0d, 0x01, 0x0b, 0x00, 0x20, 0x00, 0x20, 0x01, 0x20, 0x02, 0xfd, 0x85, 0x02, 0x0b]); // f32x4.relaxed_madd

/**
 * What this browser's WebAssembly implements: { simd128, relaxed }
 * (booleans). init({ simd: 'auto' }) takes the relaxed module when
 * `relaxed` is true.
 */
export function simdSupport() {
  const has = typeof WebAssembly === 'object' && typeof WebAssembly.validate === 'function';
  return {
    simd128: has && WebAssembly.validate(PROBE_SIMD128),
    relaxed: has && WebAssembly.validate(PROBE_RELAXED),
  };
}

/** A wasm source init can load: a URL, a Response, bytes or a compiled module. */
function isSource(x) {
  return typeof x === 'string' || x instanceof URL ||
    (typeof Response === 'function' && x instanceof Response) ||
    x instanceof ArrayBuffer || ArrayBuffer.isView(x) || x instanceof WebAssembly.Module;
}

/** init's argument as { simd: 'auto' | 'relaxed' | 'simd128' | null (a source given), source }. */
function initOptions(options) {
  if (options === undefined || options === null) return { simd: 'auto', source: null };
  if (isSource(options)) return { simd: null, source: options };
  if (typeof options !== 'object') {
    throw new Error(`mvtap: init takes { simd } or a wasm source (URL, Response, bytes, WebAssembly.Module), got ${typeof options}`);
  }
  const unknown = Object.keys(options).filter((k) => k !== 'simd');
  if (unknown.length > 0) {
    throw new Error(`mvtap: init: unknown option ${JSON.stringify(unknown[0])} (init takes { simd })`);
  }
  const simd = options.simd ?? 'auto';
  if (!['auto', 'relaxed', 'simd128'].includes(simd)) {
    throw new Error(`mvtap: init: options.simd must be 'auto', 'relaxed' or 'simd128', got ${JSON.stringify(simd)}`);
  }
  return { simd, source: null };
}

/**
 * Loads the engine; resolves once it is ready. `options`:
 * - `{ simd: 'auto' }` (the default): `mvtap_web_relaxed.wasm` where the
 *   browser has relaxed SIMD, else `mvtap_web.wasm` (simd128), both from
 *   beside this module;
 * - `{ simd: 'relaxed' }` or `{ simd: 'simd128' }`: that one; 'relaxed'
 *   rejects with an Error on a browser without relaxed SIMD;
 * - a source (a URL, a Response, bytes (ArrayBuffer / typed array) or a
 *   WebAssembly.Module): that module, whichever build it is.
 * A page runs one module: later calls share it (and reject when they ask
 * for the other level). `simdLevel()` says which one runs.
 */
export function init(options) {
  let want;
  try {
    want = initOptions(options);
  } catch (e) {
    return Promise.reject(e);
  }
  loading ??= instantiate(want).then((instance) => { wasm = instance; }, (e) => { loading = null; throw e; });
  return loading.then(() => {
    const level = simdLevel();
    if (want.simd !== null && want.simd !== 'auto' && want.simd !== level) {
      throw new Error(`mvtap: init({ simd: '${want.simd}' }): the ${level} module is already loaded on this page (reload it to change)`);
    }
  });
}

let loading = null;

/** 'relaxed' or 'simd128': the build the loaded module is ('none' for a build without SIMD). */
export function simdLevel() {
  return LEVELS[exportsOrThrow().mvtap_web_simd_level()] ?? 'none';
}

async function instantiate(want) {
  let src = want.source;
  let expect = null;
  if (src === null) {
    const support = simdSupport();
    if (!support.simd128) {
      throw new Error('mvtap: this browser does not support WebAssembly SIMD (simd128), which mvtap needs');
    }
    if (want.simd === 'relaxed' && !support.relaxed) {
      throw new Error("mvtap: init({ simd: 'relaxed' }): this browser does not support WebAssembly relaxed SIMD; use simd: 'auto' or 'simd128'");
    }
    expect = want.simd === 'auto' ? (support.relaxed ? 'relaxed' : 'simd128') : want.simd;
    src = new URL(`./${MODULES[expect]}`, import.meta.url);
  }
  let result;
  if (src instanceof WebAssembly.Module) {
    result = { instance: await WebAssembly.instantiate(src, imports) };
  } else if (src instanceof ArrayBuffer || ArrayBuffer.isView(src)) {
    result = await WebAssembly.instantiate(src, imports);
  } else {
    const response = src instanceof Response ? src : await fetch(src);
    if (!response.ok) {
      throw new Error(`mvtap: cannot load ${response.url}: HTTP ${response.status}`);
    }
    if (typeof WebAssembly.instantiateStreaming === 'function' &&
        (response.headers.get('content-type') || '').startsWith('application/wasm')) {
      result = await WebAssembly.instantiateStreaming(response, imports);
    } else {
      result = await WebAssembly.instantiate(await response.arrayBuffer(), imports);
    }
  }
  const instance = result.instance;
  if (expect !== null) {
    const got = LEVELS[instance.exports.mvtap_web_simd_level?.() ?? 0] ?? 'none';
    if (got !== expect) {
      throw new Error(`mvtap: ${MODULES[expect]} is the ${got} build, expected ${expect} (rebuild with web/build.sh)`);
    }
  }
  return instance;
}

function exportsOrThrow() {
  if (wasm === null) throw new Error('mvtap: call `await init()` first');
  if (broken !== null) throw new Error(`mvtap: the instance stopped after an internal error: ${broken}`);
  return wasm.exports;
}

/** Calls a wasm export, turning a trap (a panic) into an Error. */
function call(name, ...args) {
  const ex = exportsOrThrow();
  try {
    return ex[name](...args);
  } catch (e) {
    if (e instanceof WebAssembly.RuntimeError) {
      broken = panicMessage ?? String(e.message);
      throw new Error(`mvtap: internal error: ${broken}`);
    }
    throw e;
  }
}

function lastError() {
  const ptr = call('mvtap_web_error_ptr');
  const len = call('mvtap_web_error_len');
  return new Error(readString(ptr, len) || 'mvtap: unknown error');
}

function checked(id) {
  if (id === 0) throw lastError();
  return id >>> 0;
}

function partView(Type, id, part) {
  const ptr = call('mvtap_web_part_ptr', id, part) >>> 0;
  const len = call('mvtap_web_part_len', id, part) >>> 0;
  return new Type(memory(), ptr, len);
}

/** Copies `data` into a new wasm buffer; returns its handle. */
function copyIn(data, floats) {
  const id = checked(call(floats ? 'mvtap_web_alloc_floats' : 'mvtap_web_alloc_bytes', data.length));
  partView(floats ? Float32Array : Uint8Array, id, 0).set(data);
  return id;
}

function copyOut(Type, id, part) {
  return partView(Type, id, part).slice();
}

function isBytes(x) {
  return x instanceof Uint8Array || x instanceof Uint8ClampedArray;
}

function count(scene, key) {
  const v = scene[key];
  if (!Number.isInteger(v) || v < 0 || v > 0xffffffff) {
    throw new Error(`scene.${key} must be a non-negative integer, got ${v}`);
  }
  return v;
}

function floatsOf(value, what, optional) {
  if (value === null || value === undefined) {
    if (optional) return null;
    throw new Error(`${what} is missing`);
  }
  if (value instanceof Float32Array) return value;
  if (Array.isArray(value) || ArrayBuffer.isView(value)) return Float32Array.from(value);
  throw new Error(`${what} must be a Float32Array${optional ? ' or null' : ''}`);
}

/** Checks a scene's types; the library checks its sizes and values. */
function sceneParts(scene) {
  if (scene === null || typeof scene !== 'object') throw new Error('scene must be an object');
  const dims = ['views', 'frames', 'height', 'width'].map((k) => count(scene, k));
  if (!isBytes(scene.video)) throw new Error('scene.video must be a Uint8Array');
  return {
    dims,
    video: scene.video,
    queries: floatsOf(scene.queries, 'scene.queries', false),
    intrinsics: floatsOf(scene.intrinsics, 'scene.intrinsics', true),
    extrinsics: floatsOf(scene.extrinsics, 'scene.extrinsics', true),
  };
}

/** Copies a scene into wasm buffers: [video, queries, intrinsics, extrinsics] (0: none). */
function sceneIn(parts) {
  const ids = [];
  try {
    ids.push(copyIn(parts.video, false));
    ids.push(copyIn(parts.queries, true));
    ids.push(parts.intrinsics === null ? 0 : copyIn(parts.intrinsics, true));
    ids.push(parts.extrinsics === null ? 0 : copyIn(parts.extrinsics, true));
    return ids;
  } catch (e) {
    ids.forEach((id) => call('mvtap_web_free', id));
    throw e;
  }
}

function trackOptions(options) {
  const o = options ?? {};
  if (typeof o !== 'object') throw new Error('options must be an object');
  const iters = o.iters ?? 4;
  if (!Number.isInteger(iters) || iters < 0 || iters > 0xffffffff) {
    throw new Error(`options.iters must be a positive integer, got ${o.iters}`);
  }
  const r = o.resolution ?? 'model';
  let res;
  if (r === 'model') res = [0, 0, 0];
  else if (r === 'native') res = [1, 0, 0];
  else if (Array.isArray(r) && r.length === 2 &&
           r.every((x) => Number.isInteger(x) && x >= 0 && x <= 0xffffffff)) {
    res = [2, r[0], r[1]];
  } else {
    throw new Error(`options.resolution must be 'model', 'native' or [height, width], got ${JSON.stringify(r)}`);
  }
  const onProgress = o.onProgress ?? null;
  if (onProgress !== null && typeof onProgress !== 'function') {
    throw new Error('options.onProgress must be a function');
  }
  return { iters, res, onProgress };
}

const registry = typeof FinalizationRegistry === 'function'
  ? new FinalizationRegistry((id) => { if (wasm !== null && broken === null) wasm.exports.mvtap_web_free(id); })
  : null;

const constructing = Symbol('mvtap.Tracker');

/** A tracker: a learned model from weights, or the weight-free one. */
export class Tracker {
  #id;
  #kind;

  /** Not for callers: use Tracker.fromBytes or Tracker.klt. */
  constructor(token, id, kind) {
    if (token !== constructing) throw new Error('use Tracker.fromBytes(bytes) or Tracker.klt()');
    this.#id = id;
    this.#kind = kind;
    registry?.register(this, id, this);
  }

  /** A tracker from the bytes (Uint8Array) of a .safetensors, .pth or .ckpt file. */
  static fromBytes(bytes) {
    let data = bytes;
    if (data instanceof ArrayBuffer) data = new Uint8Array(data);
    if (!isBytes(data)) throw new Error('Tracker.fromBytes: bytes must be a Uint8Array');
    const buffer = copyIn(data, false);
    // The buffer is consumed by the call, whatever its outcome.
    return new Tracker(constructing, checked(call('mvtap_web_tracker_from_bytes', buffer)), 'model');
  }

  /** The weight-free tracker: Lucas-Kanade, triangulated when the scene has cameras. */
  static klt() {
    return new Tracker(constructing, checked(call('mvtap_web_tracker_klt')), 'klt');
  }

  /** 'model' or 'klt'. */
  get kind() {
    return this.#kind;
  }

  /**
   * Tracks `scene`'s queries. Returns { tracks, visibility, confidence }
   * (Float32Array, (views, frames, points, 2) and (views, frames, points)).
   * `onProgress(done, total)` may return true to stop the run (it throws).
   */
  track(scene, options) {
    if (this.#id === 0) throw new Error('the tracker was freed');
    const parts = sceneParts(scene);
    const o = trackOptions(options);
    const [video, queries, k, e] = sceneIn(parts);
    progressCallback = o.onProgress;
    progressError = null;
    let result;
    try {
      // The scene's buffers are consumed by the call.
      result = call('mvtap_web_track', this.#id, ...parts.dims, video, queries, k, e,
                    o.iters, ...o.res);
    } finally {
      progressCallback = null;
    }
    if (result === 0) {
      if (progressError !== null) {
        const pe = progressError;
        progressError = null;
        throw pe;
      }
      throw lastError();
    }
    const id = result >>> 0;
    try {
      return {
        tracks: copyOut(Float32Array, id, 0),
        visibility: copyOut(Float32Array, id, 1),
        confidence: copyOut(Float32Array, id, 2),
      };
    } finally {
      call('mvtap_web_free', id);
    }
  }

  /**
   * Opens an online stream: frames pushed as they arrive, each frame's
   * tracks returned once final (see OnlineStream). `setup`: { views,
   * height, width, queries (views*points*3, (t, x, y), t the stream's
   * frame index), intrinsics (views*9) and extrinsics (views*16) for
   * cameras that do not move, or perFrameCameras: true when every push
   * brings its own }. `options`: { iters, resolution } as for track.
   * The stream owns what it needs: the tracker may be freed first.
   */
  online(setup, options) {
    if (this.#id === 0) throw new Error('the tracker was freed');
    if (setup === null || typeof setup !== 'object') throw new Error('setup must be an object');
    const dims = ['views', 'height', 'width'].map((k) => count(setup, k));
    const queries = floatsOf(setup.queries, 'setup.queries', false);
    const k = floatsOf(setup.intrinsics, 'setup.intrinsics', true);
    const e = floatsOf(setup.extrinsics, 'setup.extrinsics', true);
    const perFrame = setup.perFrameCameras ?? false;
    if (typeof perFrame !== 'boolean') throw new Error('setup.perFrameCameras must be a boolean');
    const o = trackOptions(options);
    if (o.onProgress !== null) throw new Error('options.onProgress is not taken by online streams');
    const ids = [];
    try {
      ids.push(copyIn(queries, true));
      ids.push(k === null ? 0 : copyIn(k, true));
      ids.push(e === null ? 0 : copyIn(e, true));
    } catch (err) {
      ids.forEach((id) => { if (id !== 0) call('mvtap_web_free', id); });
      throw err;
    }
    // The buffers are consumed by the call, whatever its outcome.
    const id = checked(call('mvtap_web_online_open', this.#id, ...dims, ...ids, perFrame ? 1 : 0,
                            o.iters, ...o.res));
    return new OnlineStream(constructing, id, dims[0]);
  }

  /** Releases the tracker's memory; the object cannot track afterwards. */
  free() {
    if (this.#id !== 0) {
      registry?.unregister(this);
      if (wasm !== null && broken === null) call('mvtap_web_free', this.#id);
      this.#id = 0;
    }
  }
}

/** The frames of a frames object, copied out, and the object freed. */
function framesOut(id, views) {
  try {
    const out = [];
    const n = call('mvtap_web_frames_count', id) >>> 0;
    for (let i = 0; i < n; i++) {
      const visibility = copyOut(Float32Array, id, 3 * i + 1);
      out.push({
        frame: call('mvtap_web_frames_index', id, i) >>> 0,
        views,
        points: visibility.length / views,
        tracks: copyOut(Float32Array, id, 3 * i),
        visibility,
        confidence: copyOut(Float32Array, id, 3 * i + 2),
      });
    }
    return out;
  } finally {
    call('mvtap_web_free', id);
  }
}

/**
 * An online stream (from tracker.online). push(frames, cameras) takes
 * frame t of every view (Uint8Array views*height*width*3, view-major) and
 * cameras { intrinsics (views*9), extrinsics (views*16) } when the setup
 * said perFrameCameras; it returns the frames that became final, in
 * order: [{ frame, views, points, tracks (Float32Array (views, points, 2)),
 * visibility, confidence (views, points) }]. finish() returns the rest.
 * For the learned models they are, concatenated, bit for bit what track
 * gives on the whole clip. Errors throw an Error with the library's message.
 */
export class OnlineStream {
  #id;
  #views;

  /** Not for callers: use tracker.online(setup). */
  constructor(token, id, views) {
    if (token !== constructing) throw new Error('use tracker.online(setup)');
    this.#id = id;
    this.#views = views;
    registry?.register(this, id, this);
  }

  #live() {
    if (this.#id === 0) throw new Error('the online stream was freed');
  }

  /** Pushes the next frame of every view; returns the frames that became final. */
  push(frames, cameras) {
    this.#live();
    if (!isBytes(frames)) throw new Error('push: frames must be a Uint8Array');
    let k = null;
    let e = null;
    if (cameras !== undefined && cameras !== null) {
      if (typeof cameras !== 'object') throw new Error('push: cameras must be { intrinsics, extrinsics }');
      k = floatsOf(cameras.intrinsics, 'push: cameras.intrinsics', false);
      e = floatsOf(cameras.extrinsics, 'push: cameras.extrinsics', false);
    }
    const ids = [];
    try {
      ids.push(copyIn(frames, false));
      ids.push(k === null ? 0 : copyIn(k, true));
      ids.push(e === null ? 0 : copyIn(e, true));
    } catch (err) {
      ids.forEach((id) => { if (id !== 0) call('mvtap_web_free', id); });
      throw err;
    }
    return framesOut(checked(call('mvtap_web_online_push', this.#id, ...ids)), this.#views);
  }

  /** Adds queries (views*m*3, (t, x, y)) after every view's existing ones. */
  addQueries(queries) {
    this.#live();
    const q = copyIn(floatsOf(queries, 'addQueries: queries', false), true);
    checked(call('mvtap_web_online_add_queries', this.#id, q));
  }

  /** Ends the stream; returns the frames not returned yet. */
  finish() {
    this.#live();
    return framesOut(checked(call('mvtap_web_online_finish', this.#id)), this.#views);
  }

  /** Releases the stream's memory. */
  free() {
    if (this.#id !== 0) {
      registry?.unregister(this);
      if (wasm !== null && broken === null) call('mvtap_web_free', this.#id);
      this.#id = 0;
    }
  }
}

/**
 * A synthetic multi-view scene from the library's generator:
 * params { seed = 0, views = 3, frames = 24, height = 192, width = 256,
 * points = 32, movingCameras = false, supersample = 3 (samples per pixel
 * side) }. Returns a scene for `track`
 * (with cameras) plus gtTracks (Float32Array (V, T, N, 2)) and
 * gtVisibility (Uint8Array (V, T, N)).
 */
export function synth(params) {
  const p = { seed: 0, views: 3, frames: 24, height: 192, width: 256, points: 32, movingCameras: false, supersample: 3, ...(params ?? {}) };
  for (const key of ['seed', 'views', 'frames', 'height', 'width', 'points', 'supersample']) {
    if (!Number.isInteger(p[key]) || p[key] < 0 || p[key] > 0xffffffff) {
      throw new Error(`synth: ${key} must be a non-negative integer, got ${p[key]}`);
    }
  }
  const id = checked(call('mvtap_web_synth', p.seed, p.views, p.frames, p.height, p.width, p.points,
                          p.movingCameras ? 1 : 0, p.supersample));
  try {
    return {
      views: p.views,
      frames: p.frames,
      height: p.height,
      width: p.width,
      video: copyOut(Uint8Array, id, 0),
      queries: copyOut(Float32Array, id, 1),
      intrinsics: copyOut(Float32Array, id, 2),
      extrinsics: copyOut(Float32Array, id, 3),
      gtTracks: copyOut(Float32Array, id, 4),
      gtVisibility: copyOut(Uint8Array, id, 5),
    };
  } finally {
    call('mvtap_web_free', id);
  }
}

/**
 * Finds the queries of view `view` in the other views of `scene` (which
 * needs cameras): epipolar search and triangulation check. Returns the new
 * queries (Float32Array, views*points*3); a view where a point was not
 * found gets t = frames ("not queried").
 */
export function lift(scene, view) {
  const parts = sceneParts(scene);
  if (!Number.isInteger(view) || view < 0 || view > 0xffffffff) {
    throw new Error(`lift: view must be a non-negative integer, got ${view}`);
  }
  const [video, queries, k, e] = sceneIn(parts);
  const id = checked(call('mvtap_web_lift', ...parts.dims, video, queries, k, e, view));
  try {
    return copyOut(Float32Array, id, 0);
  } finally {
    call('mvtap_web_free', id);
  }
}

// The demo's worker: holds the wasm, the current scene and the trackers,
// so generating, lifting and tracking never block the page.
//
// Messages in: { id, type, ... }; out: { id, ok, result | error } and,
// while tracking, { type: 'progress', id, done, total }.

import { init, simdLevel, Tracker, synth, lift } from './mvtap.js';

// The page may pick the module (index.html?simd=simd128|relaxed; the
// worker's URL carries it); by default the best the browser runs.
const ready = init({ simd: new URLSearchParams(self.location.search).get('simd') ?? 'auto' });
let scene = null; // { views, frames, height, width, video, intrinsics, extrinsics }
let model = null; // Tracker from the weights the person opened
let klt = null;

function sceneWith(queries) {
  return { ...scene, queries };
}

const handlers = {
  synth({ params }) {
    const s = synth(params);
    scene = {
      views: s.views, frames: s.frames, height: s.height, width: s.width,
      video: s.video, intrinsics: s.intrinsics, extrinsics: s.extrinsics,
    };
    const result = { ...s, video: s.video.slice() };
    return [result, [result.video.buffer]];
  },
  scene({ scene: s }) {
    scene = s;
    return [{ ok: true, simd: simdLevel() }, []];
  },
  lift({ view, t, x, y }) {
    if (scene === null) throw new Error('no scene');
    const q = new Float32Array(scene.views * 3);
    for (let v = 0; v < scene.views; v++) q.set(v === view ? [t, x, y] : [scene.frames, 0, 0], v * 3);
    const lifted = lift(sceneWith(q), view);
    return [{ queries: lifted }, [lifted.buffer]];
  },
  weights({ bytes, name }) {
    const tracker = Tracker.fromBytes(new Uint8Array(bytes));
    model?.free();
    model = tracker;
    return [{ name }, []];
  },
  track({ id, method, queries, iters, resolution }) {
    if (scene === null) throw new Error('no scene');
    let tracker;
    if (method === 'model') {
      if (model === null) throw new Error('open a weights file first');
      tracker = model;
    } else {
      klt ??= Tracker.klt();
      tracker = klt;
    }
    const start = performance.now();
    const out = tracker.track(sceneWith(queries), {
      iters,
      resolution,
      onProgress: (done, total) => postMessage({ type: 'progress', id, done, total }),
    });
    const ms = performance.now() - start;
    return [{ ...out, ms }, [out.tracks.buffer, out.visibility.buffer, out.confidence.buffer]];
  },
};

self.onmessage = async (event) => {
  const { id, type } = event.data;
  try {
    await ready;
    const handler = handlers[type];
    if (handler === undefined) throw new Error(`worker: unknown request ${type}`);
    const [result, transfer] = handler(event.data);
    postMessage({ id, ok: true, result }, transfer);
  } catch (e) {
    postMessage({ id, ok: false, error: e instanceof Error ? e.message : String(e) });
  }
};

// web/dist/mvtap.js in node (its WebAssembly engine is V8 without relaxed
// SIMD unless node runs with --experimental-wasm-relaxed-simd): init({
// simd }) with the modules read from web/dist, then a small synthetic scene
// tracked by the weight-free tracker. Prints one JSON line:
// { support, level, finite } or { support, error }. run.mjs runs it.
//
//   node [--experimental-wasm-relaxed-simd] web/tests/node_init.mjs [auto|relaxed|simd128]

import { readFile } from 'node:fs/promises';
import { fileURLToPath } from 'node:url';

// mvtap.js fetches the module beside itself: a file: URL here.
const netFetch = globalThis.fetch;
globalThis.fetch = async (input, init) => {
  const url = new URL(input instanceof Request ? input.url : String(input));
  if (url.protocol !== 'file:') return netFetch(input, init);
  const body = await readFile(fileURLToPath(url));
  return new Response(body, { headers: { 'content-type': 'application/wasm' } });
};

const m = await import('../dist/mvtap.js');
const out = { support: m.simdSupport() };
try {
  await m.init({ simd: process.argv[2] ?? 'auto' });
  out.level = m.simdLevel();
  const s = m.synth({ seed: 3, views: 2, frames: 4, height: 64, width: 64, points: 4, supersample: 1 });
  const klt = m.Tracker.klt();
  const r = klt.track(s, { resolution: 'native' });
  klt.free();
  out.finite = r.tracks.length === 2 * 4 * 4 * 2 && r.tracks.every(Number.isFinite);
} catch (e) {
  out.error = e.message;
}
console.log(JSON.stringify(out));

// Speed of the wasm build (single thread, simd128) in headless Chromium
// against native single-threaded (RAYON_NUM_THREADS=1) on the same case:
// a synthetic scene (seed 1, the library's generator, identical bytes on
// both sides) tracked by the mvtap_tiny weights at native resolution with
// 4 iterations, and by the weight-free tracker.
//
//   bash web/build.sh && node web/tests/speed.mjs [--views 2 --frames 16 --height 192 --width 256 --points 64 --repeat 3 --rounds 2]
//
// Prints both figures and their ratio; exits 1 when the wasm is more than
// 4x slower than native on the model run (--max-ratio changes the bound).

import { spawnSync } from 'node:child_process';
import { mkdtemp, rm } from 'node:fs/promises';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { serve, launch, root } from './harness.mjs';

const args = process.argv.slice(2);
const opt = (name, fallback) => {
  const i = args.indexOf(`--${name}`);
  return i >= 0 ? Number(args[i + 1]) : fallback;
};
const c = {
  views: opt('views', 2), frames: opt('frames', 16), height: opt('height', 192),
  width: opt('width', 256), points: opt('points', 64), repeat: opt('repeat', 3),
};
const maxRatio = opt('max-ratio', 4);
const weights = 'fixtures/mvtap_tiny/weights.safetensors';

const rounds = opt('rounds', 2);

/** The wasm side in Chromium: fastest model and KLT runs of `repeat`. */
async function wasmRun() {
  const server = await serve();
  const profile = await mkdtemp(path.join(tmpdir(), 'mvtap-chromium-'));
  const browser = await launch(profile);
  try {
    const page = await browser.newPage();
    await page.goto(`${server.url}/__blank.html`);
    return await page.evaluate(async ({ c, weights }) => {
      const { init, Tracker, synth } = await import('/mvtap.js');
      await init();
      const s = synth({ seed: 1, views: c.views, frames: c.frames, height: c.height, width: c.width, points: c.points, supersample: 2 });
      const scene = { views: s.views, frames: s.frames, height: s.height, width: s.width,
        video: s.video, queries: s.queries, intrinsics: s.intrinsics, extrinsics: s.extrinsics };
      const model = Tracker.fromBytes(new Uint8Array(await (await fetch(`/${weights}`)).arrayBuffer()));
      const klt = Tracker.klt();
      const fastest = (f) => {
        f();
        let best = Infinity;
        for (let i = 0; i < Math.max(1, c.repeat); i++) {
          const t0 = performance.now();
          f();
          best = Math.min(best, (performance.now() - t0) / 1000);
        }
        return best;
      };
      let tracksSum = 0;
      const modelS = fastest(() => {
        const out = model.track(scene, { iters: 4, resolution: 'native' });
        tracksSum = out.tracks.reduce((a, b) => a + b, 0);
      });
      const kltS = fastest(() => klt.track(scene, { resolution: 'native' }));
      const videoSum = s.video.reduce((a, b) => a + b, 0);
      model.free();
      klt.free();
      return { modelS, kltS, videoSum, tracksSum, agent: navigator.userAgent };
    }, { c, weights });
  } finally {
    await browser.close();
    await server.close();
    await rm(profile, { recursive: true, force: true });
  }
}

/** The native side: examples/speed.rs with one rayon thread. */
function nativeRun() {
  const native = spawnSync('cargo', ['run', '--quiet', '--release', '-p', 'mvtap-web', '--example', 'speed', '--',
    weights, '--views', `${c.views}`, '--frames', `${c.frames}`, '--height', `${c.height}`, '--width', `${c.width}`,
    '--points', `${c.points}`, '--repeat', `${c.repeat}`],
  { cwd: root, env: { ...process.env, RAYON_NUM_THREADS: '1' }, encoding: 'utf8', stdio: ['ignore', 'pipe', 'inherit'] });
  if (native.status !== 0) {
    console.log(`native run failed (${native.status})`);
    process.exit(1);
  }
  return JSON.parse(native.stdout.trim().split('\n').at(-1));
}

// Alternate the two sides (the machine may be shared): the fastest of each.
let wasm = null;
let n = null;
for (let r = 0; r < rounds; r++) {
  const nr = nativeRun();
  const wr = await wasmRun();
  console.log(`round ${r + 1}: native ${nr.model_s.toFixed(3)} s, wasm ${wr.modelS.toFixed(3)} s (model); native ${nr.klt_s.toFixed(3)} s, wasm ${wr.kltS.toFixed(3)} s (klt)`);
  if (n === null) n = nr;
  else { n.model_s = Math.min(n.model_s, nr.model_s); n.klt_s = Math.min(n.klt_s, nr.klt_s); }
  if (wasm === null) wasm = wr;
  else { wasm.modelS = Math.min(wasm.modelS, wr.modelS); wasm.kltS = Math.min(wasm.kltS, wr.kltS); }
}

const caseText = `V=${c.views} T=${c.frames} ${c.height}x${c.width} N=${c.points}`;
console.log(`case: synth seed 1, ${caseText}; mvtap_tiny weights, native resolution, 4 iterations; fastest of ${rounds} rounds x ${c.repeat} runs after a warm-up, sides alternating`);
console.log(`same scene on both sides: ${n.video_sum === wasm.videoSum ? 'yes' : 'NO'} (video byte sum ${wasm.videoSum}); tracks sum wasm ${wasm.tracksSum.toFixed(3)}, native ${n.tracks_sum}`);
console.log(`browser: ${wasm.agent}`);
const ratio = wasm.modelS / n.model_s;
const kltRatio = wasm.kltS / n.klt_s;
console.log(`model: wasm ${wasm.modelS.toFixed(3)} s, native 1 thread ${n.model_s.toFixed(3)} s: ${ratio.toFixed(2)}x`);
console.log(`klt:   wasm ${wasm.kltS.toFixed(3)} s, native 1 thread ${n.klt_s.toFixed(3)} s: ${kltRatio.toFixed(2)}x`);
const ok = n.video_sum === wasm.videoSum && ratio <= maxRatio;
console.log(ok ? `speed: within ${maxRatio}x of native` : `speed: FAIL (bound ${maxRatio}x)`);
process.exit(ok ? 0 : 1);

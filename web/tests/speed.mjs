// Speed of the wasm builds (single thread) in headless Chromium against
// native single-threaded (RAYON_NUM_THREADS=1) on the same case: a
// synthetic scene (seed 1, the library's generator, identical bytes on
// both sides) tracked by the mvtap_tiny weights at native resolution with
// 4 iterations, and by the weight-free tracker. Both modules run, each in
// its own page: init({ simd: 'simd128' }) and init({ simd: 'relaxed' }).
//
//   bash web/build.sh && node web/tests/speed.mjs [--views 2 --frames 16 --height 192 --width 256 --points 64 --repeat 3 --rounds 2]
//
// Prints the figures and ratios; exits 1 when the module init() picks in
// Chromium (relaxed) is more than 4x slower than native on the model run
// (--max-ratio changes the bound).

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

/** The wasm side in Chromium with module `simd`: fastest model and KLT runs of `repeat`. */
async function wasmRun(simd) {
  const server = await serve();
  const profile = await mkdtemp(path.join(tmpdir(), 'mvtap-chromium-'));
  const browser = await launch(profile);
  try {
    const page = await browser.newPage();
    await page.goto(`${server.url}/__blank.html`);
    return await page.evaluate(async ({ c, weights, simd }) => {
      const { init, simdLevel, Tracker, synth } = await import('/mvtap.js');
      await init({ simd });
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
      return { modelS, kltS, videoSum, tracksSum, level: simdLevel(), agent: navigator.userAgent };
    }, { c, weights, simd });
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

// Alternate the sides (the machine may be shared): the fastest of each.
const MODULES = ['simd128', 'relaxed'];
const wasm = {};
let n = null;
const faster = (best, r, keys) => {
  if (best === undefined || best === null) return r;
  for (const k of keys) best[k] = Math.min(best[k], r[k]);
  return best;
};
for (let r = 0; r < rounds; r++) {
  const nr = nativeRun();
  n = faster(n, nr, ['model_s', 'klt_s']);
  const line = [`round ${r + 1}: native ${nr.model_s.toFixed(3)} s model, ${nr.klt_s.toFixed(3)} s klt`];
  for (const simd of MODULES) {
    const wr = await wasmRun(simd);
    if (wr.level !== simd) {
      console.log(`init({ simd: '${simd}' }) ran the ${wr.level} module`);
      process.exit(1);
    }
    wasm[simd] = faster(wasm[simd], wr, ['modelS', 'kltS']);
    line.push(`wasm ${simd} ${wr.modelS.toFixed(3)} s model, ${wr.kltS.toFixed(3)} s klt`);
  }
  console.log(line.join('; '));
}

const caseText = `V=${c.views} T=${c.frames} ${c.height}x${c.width} N=${c.points}`;
console.log(`case: synth seed 1, ${caseText}; mvtap_tiny weights, native resolution, 4 iterations; fastest of ${rounds} rounds x ${c.repeat} runs after a warm-up, sides alternating`);
const same = MODULES.every((m) => wasm[m].videoSum === n.video_sum);
console.log(`same scene on every side: ${same ? 'yes' : 'NO'} (video byte sum ${n.video_sum}); tracks sum native ${n.tracks_sum}, ${MODULES.map((m) => `wasm ${m} ${wasm[m].tracksSum.toFixed(3)}`).join(', ')}`);
console.log(`browser: ${wasm.relaxed.agent}`);
const ratio = {};
for (const m of MODULES) {
  ratio[m] = wasm[m].modelS / n.model_s;
  console.log(`model, ${m.padEnd(7)}: wasm ${wasm[m].modelS.toFixed(3)} s, native 1 thread ${n.model_s.toFixed(3)} s: ${ratio[m].toFixed(2)}x`);
}
for (const m of MODULES) {
  console.log(`klt,   ${m.padEnd(7)}: wasm ${wasm[m].kltS.toFixed(3)} s, native 1 thread ${n.klt_s.toFixed(3)} s: ${(wasm[m].kltS / n.klt_s).toFixed(2)}x`);
}
const ok = same && ratio.relaxed <= maxRatio;
console.log(ok ? `speed: the relaxed module (init()'s choice here) within ${maxRatio}x of native` : `speed: FAIL (relaxed ${ratio.relaxed.toFixed(2)}x, bound ${maxRatio}x)`);
process.exit(ok ? 0 : 1);

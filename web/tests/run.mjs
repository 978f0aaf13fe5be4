// Browser tests of web/dist (build it first: bash web/build.sh).
//
//   node web/tests/run.mjs [--simd relaxed|simd128] [--screenshot docs/web-demo.png]
//
// Steps 1-4 run once per wasm module, init({ simd: 'simd128' }) and
// init({ simd: 'relaxed' }) (--simd: only that one), then 5:
// 1. The golden fixture mvtap_tiny through the JS API (safetensors, .pth
//    and .ckpt bytes) against expected.npz within the golden tolerances.
// 2. Bad bytes, scenes and options throw an Error with the library's
//    message; progress and cancellation.
// 2b. Online streams: the fixture pushed frame by frame equals track bit
//    for bit; the stream outlives its tracker; bad pushes throw an Error.
// 3. The demo page: generate, click a point (lifted), add samples, track
//    (weight-free, then with the fixture's weights), tracks drawn (canvas
//    pixels change), CSV, and no errors logged by the page.
// 4. The demo page opens a folder of PNG frames per view with a
//    cameras.npz (the fixture's video written as PNGs, its input.npz as
//    the cameras), lifts a click and tracks.
// 5. Choosing the module: init() takes relaxed SIMD in Chromium, which
//    has it; a browser without it (emulated: Chromium cannot turn it off)
//    gets simd128 from init() and an Error from init({ simd: 'relaxed' });
//    node 20's engine, without and with --experimental-wasm-relaxed-simd,
//    the same for real (node_init.mjs); repeated and bad init calls.

import { spawnSync } from 'node:child_process';
import { copyFile, mkdir, mkdtemp, rm, writeFile } from 'node:fs/promises';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { serve, launch, root } from './harness.mjs';

const TOL_TRACKS = 2e-3; // px (fixtures/README.md)
const TOL_PROB = 2e-4;

const args = process.argv.slice(2);
const shotAt = args.indexOf('--screenshot');
const screenshot = shotAt >= 0 ? path.resolve(args[shotAt + 1]) : null;

const simdAt = args.indexOf('--simd');
const modules = simdAt >= 0 ? [args[simdAt + 1]] : ['simd128', 'relaxed'];
if (!modules.every((m) => m === 'simd128' || m === 'relaxed')) {
  console.log(`--simd takes relaxed or simd128, got ${modules[0]}`);
  process.exit(2);
}

let failures = 0;
let tag = ''; // the module under test, in front of every line
function check(ok, what) {
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${tag}${what}`);
  if (!ok) failures++;
}

const server = await serve();
const profile = await mkdtemp(path.join(tmpdir(), 'mvtap-chromium-'));
const browser = await launch(profile);
try {
  for (const simd of modules) {
    tag = `[${simd}] `;
    await apiTests(browser, simd);
    await onlineTests(browser, simd);
    // One screenshot (of the first module's demo).
    await demoTests(browser, simd, simd === modules[0] ? screenshot : null);
    await folderTests(browser, simd);
  }
  tag = '[choice] ';
  await choiceTests(browser);
} catch (e) {
  console.log(`FAIL ${e.stack ?? e}`);
  failures++;
} finally {
  await browser.close();
  await server.close();
  await rm(profile, { recursive: true, force: true });
}
console.log(failures === 0 ? 'browser tests: all passed' : `browser tests: ${failures} failed`);
process.exit(failures === 0 ? 0 : 1);

/** A blank page of the test server, collecting its errors (uncaught
 * exceptions and console errors) into `errors`. */
async function blankPage(context) {
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  await page.goto(`${server.url}/__blank.html`);
  return { page, errors };
}

async function onlineTests(context, simd) {
  const { page, errors } = await blankPage(context);
  const r = await page.evaluate(async (simd) => {
    const { init, simdLevel, Tracker } = await import('/mvtap.js');
    const { readNpz, asFloat32 } = await import('/npz.js');
    await init({ simd });
    const level = simdLevel();
    const get = async (p) => new Uint8Array(await (await fetch(p)).arrayBuffer());
    const inp = await readNpz(await get('/fixtures/mvtap_tiny/input.npz'));
    const [views, frames, height, width] = inp.get('video').shape;
    const video = inp.get('video').data;
    const queries = asFloat32(inp.get('queries'));
    const intrinsics = asFloat32(inp.get('intrinsics'));
    const extrinsics = asFloat32(inp.get('extrinsics'));
    const points = queries.length / (3 * views);
    const scene = { views, frames, height, width, video, queries, intrinsics, extrinsics };
    const one = height * width * 3;
    const frameOf = (t) => {
      const out = new Uint8Array(views * one);
      for (let v = 0; v < views; v++) out.set(video.subarray((v * frames + t) * one, (v * frames + t + 1) * one), v * one);
      return out;
    };
    const camOf = (a, t, k) => {
      const out = new Float32Array(views * k);
      for (let v = 0; v < views; v++) out.set(a.subarray((v * frames + t) * k, (v * frames + t + 1) * k), v * k);
      return out;
    };
    const cams = (t) => ({ intrinsics: camOf(intrinsics, t, 9), extrinsics: camOf(extrinsics, t, 16) });
    const thrown = (f) => {
      try { f(); return null; } catch (e) { return { isError: e instanceof Error, message: e.message }; }
    };
    const tracker = Tracker.fromBytes(await get('/fixtures/mvtap_tiny/weights.safetensors'));
    const offline = tracker.track(scene, { resolution: 'native' });
    const stream = tracker.online({ views, height, width, queries, perFrameCameras: true }, { resolution: 'native' });
    tracker.free(); // the stream holds what it needs
    const got = [];
    for (let t = 0; t < frames; t++) got.push(...stream.push(frameOf(t), cams(t)));
    got.push(...stream.finish());
    const tracks = new Float32Array(offline.tracks.length);
    const visibility = new Float32Array(offline.visibility.length);
    const confidence = new Float32Array(offline.confidence.length);
    let order = true;
    got.forEach((f, i) => {
      order &&= f.frame === i && f.points === points && f.views === views;
      for (let v = 0; v < views; v++) {
        const dst = (v * frames + f.frame) * points;
        tracks.set(f.tracks.subarray(v * points * 2, (v + 1) * points * 2), dst * 2);
        visibility.set(f.visibility.subarray(v * points, (v + 1) * points), dst);
        confidence.set(f.confidence.subarray(v * points, (v + 1) * points), dst);
      }
    });
    const same = (a, b) => {
      const x = new Uint32Array(a.buffer, a.byteOffset, a.length);
      const y = new Uint32Array(b.buffer, b.byteOffset, b.length);
      return x.length === y.length && x.every((u, i) => u === y[i]);
    };
    const out = {
      level,
      count: got.length,
      order,
      bits: same(tracks, offline.tracks) && same(visibility, offline.visibility) && same(confidence, offline.confidence),
      isF32: got.length > 0 && got[0].tracks instanceof Float32Array,
    };
    out.afterFinish = thrown(() => stream.push(frameOf(0), cams(0)));
    stream.free();
    out.freed = thrown(() => stream.finish());
    const t2 = Tracker.fromBytes(await get('/fixtures/mvtap_tiny/weights.safetensors'));
    const s2 = t2.online({ views, height, width, queries, perFrameCameras: true }, { resolution: 'native' });
    out.wrongSize = thrown(() => s2.push(frameOf(0).subarray(1), cams(0)));
    out.noCameras = thrown(() => s2.push(frameOf(0)));
    out.notBytes = thrown(() => s2.push([1, 2, 3], cams(0)));
    out.shortCameras = thrown(() => s2.push(frameOf(0), { intrinsics: new Float32Array(3), extrinsics: cams(0).extrinsics }));
    out.emptyFinish = thrown(() => s2.finish());
    out.pushAfterErrors = thrown(() => s2.push(frameOf(0), cams(0)));
    out.badQueries = thrown(() => s2.addQueries(new Float32Array(5)));
    s2.free();
    out.needsCameras = thrown(() => t2.online({ views, height, width, queries }, { resolution: 'native' }));
    out.badSetup = thrown(() => t2.online({ views: 0, height, width, queries }));
    out.badOption = thrown(() => t2.online({ views, height, width, queries, perFrameCameras: true }, { iters: 0 }));
    const klt = Tracker.klt();
    const k = thrown(() => klt.online({ views, height, width, queries, perFrameCameras: true }).free());
    out.klt = k === null ? 'opened' : k;
    klt.free();
    t2.free();
    return out;
  }, simd);
  check(r.level === simd, `online: init({ simd: '${simd}' }) loaded the ${r.level} module`);
  check(r.count === 12 && r.order && r.isF32, `online: ${r.count} frames, each once, in order, Float32Array`);
  check(r.bits, 'online frames concatenated == track, bit for bit (pushed one at a time; tracker freed first)');
  const expect = (name, part) => {
    const x = r[name];
    check(x !== null && x.isError && x.message.includes(part), `online ${name} throws an Error: ${x ? JSON.stringify(x.message) : 'nothing thrown'}`);
  };
  expect('afterFinish', 'finished');
  expect('freed', 'freed');
  expect('wrongSize', 'bytes, expected V*H*W*3');
  expect('noCameras', 'frame 0');
  expect('notBytes', 'push: frames must be a Uint8Array');
  expect('shortCameras', 'intrinsics have 3 values');
  expect('emptyFinish', 'no frames were pushed');
  check(r.pushAfterErrors === null, 'online: the stream is usable after refused pushes');
  expect('badQueries', 'added queries have 5 values');
  expect('needsCameras', 'needs cameras');
  expect('badSetup', 'empty online setup');
  expect('badOption', 'options.iters');
  check(r.klt === 'opened' || (r.klt.isError && r.klt.message.includes('no online mode')),
    `online with the weight-free tracker opens or throws an Error: ${JSON.stringify(r.klt)}`);
  check(errors.length === 0, `online page logged no errors${errors.length ? `: ${errors.join('; ')}` : ''}`);
  await page.close();
}

async function apiTests(context, simd) {
  const { page, errors } = await blankPage(context);
  const r = await page.evaluate(async (simd) => {
    const { init, simdLevel, Tracker } = await import('/mvtap.js');
    const { readNpz, asFloat32 } = await import('/npz.js');
    await init({ simd });
    const get = async (p) => new Uint8Array(await (await fetch(p)).arrayBuffer());
    const inp = await readNpz(await get('/fixtures/mvtap_tiny/input.npz'));
    const exp = await readNpz(await get('/fixtures/mvtap_tiny/expected.npz'));
    const [views, frames, height, width] = inp.get('video').shape;
    const scene = {
      views, frames, height, width,
      video: inp.get('video').data,
      queries: asFloat32(inp.get('queries')),
      intrinsics: asFloat32(inp.get('intrinsics')),
      extrinsics: asFloat32(inp.get('extrinsics')),
    };
    const maxDiff = (a, b) => {
      if (a.length !== b.length) return Infinity;
      let m = 0;
      for (let i = 0; i < a.length; i++) m = Math.max(m, Math.abs(a[i] - b[i]));
      return m;
    };
    const out = { level: simdLevel() };
    for (const file of ['weights.safetensors', 'checkpoint.pth', 'checkpoint.ckpt']) {
      const tracker = Tracker.fromBytes(await get(`/fixtures/mvtap_tiny/${file}`));
      const progress = [];
      const res = tracker.track(scene, { iters: 4, resolution: 'native', onProgress: (d, t) => progress.push([d, t]) });
      tracker.free();
      out[file] = {
        tracks: maxDiff(res.tracks, exp.get('tracks').data),
        visibility: maxDiff(res.visibility, exp.get('visibility').data),
        confidence: maxDiff(res.confidence, exp.get('confidence').data),
        isF32: res.tracks instanceof Float32Array,
        progress,
      };
    }
    const thrown = (f) => {
      try { f(); return null; } catch (e) { return { isError: e instanceof Error, message: e.message }; }
    };
    const tracker = Tracker.fromBytes(await get('/fixtures/mvtap_tiny/weights.safetensors'));
    const klt = Tracker.klt();
    out.errors = {
      badBytes: thrown(() => Tracker.fromBytes(new Uint8Array([1, 2, 3, 4, 5, 6, 7, 8, 9]))),
      badZip: thrown(() => Tracker.fromBytes(new Uint8Array([0x50, 0x4b, 3, 4, 0, 0, 0, 0, 0, 0]))),
      emptyBytes: thrown(() => Tracker.fromBytes(new Uint8Array(0))),
      notBytes: thrown(() => Tracker.fromBytes('weights')),
      shortVideo: thrown(() => tracker.track({ ...scene, video: scene.video.subarray(1) })),
      badQuery: thrown(() => tracker.track({ ...scene, queries: scene.queries.map((x, i) => (i === 1 ? NaN : x)) })),
      noCameras: thrown(() => tracker.track({ ...scene, intrinsics: null, extrinsics: null })),
      oneCamera: thrown(() => klt.track({ ...scene, extrinsics: null })),
      zeroIters: thrown(() => tracker.track(scene, { iters: 0 })),
      badIters: thrown(() => tracker.track(scene, { iters: 2.5 })),
      badResolution: thrown(() => tracker.track(scene, { resolution: 'huge' })),
      oddResolution: thrown(() => tracker.track(scene, { resolution: [62, 64] })),
      cancelled: thrown(() => tracker.track(scene, { resolution: 'native', onProgress: (d) => d >= 3 })),
      callbackThrows: thrown(() => tracker.track(scene, { resolution: 'native', onProgress: () => { throw new Error('from the callback'); } })),
    };
    // A randomised scene-validation pass: wrong lengths, NaN and infinite
    // values, huge, negative and fractional dimensions, wrong types. Every
    // call returns tracks or throws an Error; never a wasm trap
    // (WebAssembly.RuntimeError: a panic or an abort) or a non-Error.
    let seed = 30;
    const rand = () => ((seed = (seed * 1103515245 + 12345) % 2147483648) / 2147483648);
    const pick = (xs) => xs[Math.floor(rand() * xs.length)];
    const dims = ['views', 'frames', 'height', 'width'];
    const arrays = ['video', 'queries', 'intrinsics', 'extrinsics'];
    const odd = [0, -1, 1.5, NaN, Infinity, 2 ** 31, 2 ** 32 + 1, 100000, 65536, Number.MAX_SAFE_INTEGER, '3', null];
    const badValues = [NaN, Infinity, -Infinity, 1e39, -1e39, 1e-45, 0];
    const mutate = () => {
      const s = { ...scene };
      for (let k = 1 + Math.floor(rand() * 3); k > 0; k--) {
        const r = rand();
        if (r < 0.35) s[pick(dims)] = pick(odd);
        else if (r < 0.55) {
          const a = pick(arrays);
          // A typed array cut short (an earlier step may have put a non-array there).
          if (s[a] && typeof s[a].subarray === 'function') s[a] = s[a].subarray(0, Math.floor(rand() * s[a].length));
        } else if (r < 0.8) {
          const a = pick(['queries', 'intrinsics', 'extrinsics']);
          if (s[a]) {
            s[a] = Float32Array.from(s[a]);
            s[a][Math.floor(rand() * s[a].length)] = pick(badValues);
          }
        } else if (r < 0.9) s[pick(arrays)] = pick([null, undefined, [1, 2, 3], 'x', {}, new Uint8Array(7)]);
        else s.points = pick(odd);
      }
      return s;
    };
    const fuzz = { calls: 0, errors: 0, bad: [] };
    for (let i = 0; i < 300; i++) {
      const s = mutate();
      const who = i % 10 === 0 ? tracker : klt;
      const opts = i % 10 === 0 ? { resolution: pick(['native', 'model', [64, 64], [65536, 65536]]) } : undefined;
      fuzz.calls++;
      try {
        who.track(s, opts);
      } catch (e) {
        fuzz.errors++;
        if (!(e instanceof Error) || e instanceof WebAssembly.RuntimeError) {
          fuzz.bad.push(`${String(e)} on ${JSON.stringify(Object.fromEntries(dims.map((d) => [d, s[d]])))}`);
        }
      }
    }
    out.fuzz = fuzz;
    // Still usable after all those errors; klt gives finite tracks.
    const again = tracker.track(scene, { resolution: 'native' });
    out.againTracks = maxDiff(again.tracks, exp.get('tracks').data);
    const k = klt.track(scene);
    out.kltFinite = k.tracks.length === views * frames * 5 * 2 && k.tracks.every(Number.isFinite);
    tracker.free();
    klt.free();
    out.errors.freed = thrown(() => tracker.track(scene));
    return out;
  }, simd);
  check(r.level === simd, `init({ simd: '${simd}' }) loaded the ${r.level} module`);
  check(r.fuzz.bad.length === 0 && r.fuzz.errors > 0,
    `randomised scenes: ${r.fuzz.calls} calls, ${r.fuzz.errors} Errors thrown, ${r.fuzz.bad.length} traps or non-Errors${r.fuzz.bad.length ? `: ${r.fuzz.bad.slice(0, 3).join('; ')}` : ''}`);
  for (const file of ['weights.safetensors', 'checkpoint.pth', 'checkpoint.ckpt']) {
    const g = r[file];
    if (file === 'checkpoint.pth') {
      // A bare state dict carries no configuration: the library infers
      // model_resolution 384x512 from it (tests/checkpoint.rs overrides it
      // to compare), so here it only has to load and track.
      check(g.isF32 && Number.isFinite(g.tracks), `mvtap_tiny from ${file} loads and tracks (no configuration inside: not compared)`);
      continue;
    }
    check(g.isF32 && g.tracks <= TOL_TRACKS && g.visibility <= TOL_PROB && g.confidence <= TOL_PROB,
      `golden mvtap_tiny from ${file}: max |tracks| ${g.tracks.toExponential(2)} px, |visibility| ${g.visibility.toExponential(2)}, |confidence| ${g.confidence.toExponential(2)}`);
    const last = g.progress.at(-1);
    const monotone = g.progress.every(([d, t], i) => d <= t && (i === 0 || d >= g.progress[i - 1][0]));
    check(monotone && last[0] === last[1] && g.progress[0][0] === 0,
      `progress from ${file}: ${g.progress.length} calls, 0 -> ${last[0]}/${last[1]}`);
  }
  const e = r.errors;
  const expect = (name, prefix) => {
    const x = e[name];
    check(x !== null && x.isError && x.message.startsWith(prefix), `${name} throws an Error: ${x ? JSON.stringify(x.message) : 'nothing thrown'}`);
  };
  expect('badBytes', 'weights: ');
  expect('badZip', 'checkpoint: ');
  expect('emptyBytes', 'weights: ');
  expect('notBytes', 'Tracker.fromBytes: ');
  expect('shortVideo', 'input: video has 294911 bytes');
  expect('badQuery', 'input: query 0 of view 0 has a non-finite value');
  expect('noCameras', 'input: this MV-TAP model uses the camera embedding');
  expect('oneCamera', 'input: intrinsics and extrinsics must be given together');
  expect('zeroIters', 'options.iters must be at least 1');
  expect('badIters', 'options.iters must be a positive integer');
  expect('badResolution', "options.resolution must be 'model', 'native' or [height, width]");
  expect('oddResolution', 'input: the model runs at 62x64');
  expect('cancelled', 'cancelled');
  expect('callbackThrows', 'from the callback');
  expect('freed', 'the tracker was freed');
  check(r.againTracks <= TOL_TRACKS, `the tracker still tracks after the errors (${r.againTracks.toExponential(2)} px)`);
  check(r.kltFinite, 'Tracker.klt() tracks the fixture (finite tracks)');
  check(errors.length === 0, `API page logged no errors${errors.length ? `: ${errors.join(' | ')}` : ''}`);
  await page.close();
}

/** A fingerprint of every view canvas's pixels (PNG data URL, hashed). */
async function canvasPixels(page) {
  return page.evaluate(() => [...document.querySelectorAll('#views canvas')].map((c) => {
    const d = c.toDataURL('image/png');
    let h = 0;
    for (let i = 0; i < d.length; i++) h = (h * 31 + d.charCodeAt(i)) >>> 0;
    return h;
  }));
}

async function waitIdle(page) {
  await page.waitForFunction(() => document.body.dataset.busy === '0');
}

async function demoTests(context, simd, screenshot) {
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`pageerror: ${e}`));
  page.on('console', (m) => { if (m.type() === 'error' || m.type() === 'warning') errors.push(`${m.type()}: ${m.text()}`); });
  page.on('requestfailed', (r) => errors.push(`request failed: ${r.url()}`));
  page.on('response', (r) => { if (r.status() >= 400) errors.push(`HTTP ${r.status()}: ${r.url()}`); });
  await page.goto(`${server.url}/index.html?simd=${simd}`);
  await page.waitForFunction(() => document.body.dataset.phase === 'ready', null, { timeout: 30000 });
  const engine = await page.textContent('#engine');
  check(await page.evaluate(() => document.body.dataset.simd) === simd,
    `demo: the engine started in the worker with the ${simd} module (${engine.trim()})`);

  await page.fill('#synth-frames', '16');
  await page.fill('#synth-views', '4');
  await page.click('#generate');
  await page.waitForFunction(() => document.body.dataset.phase === 'scene', null, { timeout: 60000 });
  const views = await page.locator('#views canvas').count();
  check(views === 4, `demo: generated a scene with ${views} views`);

  // Click a textured spot of view 0 (the middle of the frame) at frame 0.
  const canvas = page.locator('#views canvas').first();
  const box = await canvas.boundingBox();
  await page.mouse.click(box.x + box.width * 0.5, box.y + box.height * 0.62);
  await waitIdle(page);
  await page.waitForFunction(() => window.mvtapDemo.points.length === 1);
  const lifted = await page.evaluate(() => {
    const s = window.mvtapDemo.scene;
    const p = window.mvtapDemo.points[0];
    let n = 0;
    for (let v = 0; v < s.views; v++) if (p.queries[v * 3] < s.frames) n++;
    return n;
  });
  check(lifted >= 1, `demo: clicked point queried in ${lifted} of ${views} views (lifted from view 0)`);
  await page.click('#sample');
  const points = await page.evaluate(() => window.mvtapDemo.points.length);
  check(points > 1, `demo: ${points} points after adding samples`);

  // Pixels at frame 8 before tracking (frames and query markers).
  await page.fill('#time', '8');
  await page.dispatchEvent('#time', 'input');
  await page.waitForTimeout(100);
  const before = await canvasPixels(page);

  await page.click('#track');
  await page.waitForFunction(() => document.body.dataset.phase === 'tracked', null, { timeout: 120000 });
  await page.waitForTimeout(150);
  const after = await canvasPixels(page);
  const changed = after.filter((h, i) => h !== before[i]).length;
  check(changed === views, `demo: weight-free tracks drawn (${changed} of ${views} canvases changed)`);
  const width = await page.evaluate(() => document.getElementById('progress-bar').style.width);
  check(width === '100%', `demo: progress bar at ${width}`);
  const status = await page.textContent('#status');
  console.log(`     demo status: ${status.trim()}`);
  if (screenshot !== null) {
    await page.setViewportSize({ width: 1440, height: 1010 });
    await page.waitForTimeout(300);
    await page.screenshot(screenshot.endsWith('.jpg') ? { path: screenshot, quality: 90 } : { path: screenshot });
    await page.setViewportSize({ width: 1440, height: 900 });
    console.log(`     screenshot: ${path.relative(root, screenshot)}`);
  }

  const [download] = await Promise.all([page.waitForEvent('download'), page.click('#csv')]);
  const csv = await (await download.createReadStream()).toArray();
  const lines = Buffer.concat(csv).toString('utf8').trim().split('\n');
  check(lines[0] === 'view,frame,point,x,y,visibility,confidence,visible,queried' && lines.length === 1 + views * 16 * points,
    `demo: CSV with ${lines.length - 1} rows`);

  // With the fixture's weights (opened like a person would).
  await page.check('input[name=method][value=model]');
  await page.setInputFiles('#weights', path.join(root, 'fixtures', 'mvtap_tiny', 'weights.safetensors'));
  await waitIdle(page);
  const name = await page.textContent('#weights-name');
  check(name === 'weights.safetensors', `demo: weights opened (${name})`);
  await page.click('#track');
  await page.waitForFunction(() => document.body.dataset.busy === '0' && document.body.dataset.phase === 'tracked' &&
    window.mvtapDemo.result?.method === 'model', null, { timeout: 120000 });
  check(true, 'demo: tracked with the fixture weights');

  // A bad weights file is reported on the page, not thrown.
  await page.setInputFiles('#weights', { name: 'bad.safetensors', mimeType: 'application/octet-stream', buffer: Buffer.from('not weights at all') });
  await waitIdle(page);
  const bad = await page.textContent('#status');
  check(bad.includes('Cannot use bad.safetensors: weights:'), `demo: bad weights reported: ${bad.trim()}`);
  // That one was expected to warn; nothing else may.
  const unexpected = errors.filter((e) => !e.includes('Cannot use bad.safetensors'));
  check(unexpected.length === 0, `demo: the page logged no errors${unexpected.length ? `: ${unexpected.join(' | ')}` : ''}`);
  await page.close();
}

async function folderTests(context, simd) {
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`pageerror: ${e}`));
  page.on('console', (m) => { if (m.type() === 'error' || m.type() === 'warning') errors.push(`${m.type()}: ${m.text()}`); });
  await page.goto(`${server.url}/index.html?simd=${simd}`);
  await page.waitForFunction(() => document.body.dataset.phase === 'ready', null, { timeout: 30000 });
  check(await page.evaluate(() => document.body.dataset.simd) === simd, `folder: the demo runs the ${simd} module`);
  // The fixture's frames as PNG files, one folder per view.
  const pngs = await page.evaluate(async () => {
    const { readNpz } = await import('/npz.js');
    const z = await readNpz(await (await fetch('/fixtures/mvtap_tiny/input.npz')).arrayBuffer());
    const video = z.get('video');
    const [V, T, H, W] = video.shape;
    const out = [];
    const canvas = new OffscreenCanvas(W, H);
    const ctx = canvas.getContext('2d');
    for (let v = 0; v < V; v++) {
      for (let t = 0; t < T; t++) {
        const img = new ImageData(W, H);
        const src = video.data.subarray((v * T + t) * H * W * 3);
        for (let i = 0; i < H * W; i++) {
          img.data.set([src[3 * i], src[3 * i + 1], src[3 * i + 2], 255], 4 * i);
        }
        ctx.putImageData(img, 0, 0);
        const blob = await canvas.convertToBlob({ type: 'image/png' });
        const bytes = new Uint8Array(await blob.arrayBuffer());
        let bin = '';
        for (const b of bytes) bin += String.fromCharCode(b);
        out.push({ v, t, png: btoa(bin) });
      }
    }
    return out;
  });
  const dir = await mkdtemp(path.join(tmpdir(), 'mvtap-frames-'));
  const folder = path.join(dir, 'rig');
  for (const { v, t, png } of pngs) {
    await mkdir(path.join(folder, `cam${v}`), { recursive: true });
    await writeFile(path.join(folder, `cam${v}`, `frame_${t}.png`), Buffer.from(png, 'base64'));
  }
  await copyFile(path.join(root, 'fixtures', 'mvtap_tiny', 'input.npz'), path.join(folder, 'cameras.npz'));
  try {
    await page.click('.tab[data-tab=folder]');
    await page.setInputFiles('#folder', folder);
    await page.waitForFunction(() => document.body.dataset.phase === 'scene', null, { timeout: 60000 });
    const got = await page.evaluate(async () => {
      const { readNpz } = await import('/npz.js');
      const z = await readNpz(await (await fetch('/fixtures/mvtap_tiny/input.npz')).arrayBuffer());
      const s = window.mvtapDemo.scene;
      const ref = z.get('video').data;
      let maxDiff = 0;
      for (let i = 0; i < ref.length; i++) maxDiff = Math.max(maxDiff, Math.abs(ref[i] - s.video[i]));
      return { views: s.views, frames: s.frames, height: s.height, width: s.width, cameras: s.intrinsics !== null,
        same: s.video.length === ref.length, maxDiff };
    });
    check(got.views === 2 && got.frames === 12 && got.height === 64 && got.width === 64 && got.cameras,
      `folder: ${got.views} views x ${got.frames} frames of ${got.width}x${got.height}, cameras ${got.cameras ? 'from cameras.npz' : 'missing'}`);
    check(got.same && got.maxDiff === 0, `folder: decoded PNG frames equal the fixture's video (max diff ${got.maxDiff})`);
    const canvas = page.locator('#views canvas').first();
    const box = await canvas.boundingBox();
    await page.mouse.click(box.x + box.width * 0.45, box.y + box.height * 0.5);
    await waitIdle(page);
    await page.click('#track');
    await page.waitForFunction(() => document.body.dataset.phase === 'tracked', null, { timeout: 60000 });
    const queried = await page.evaluate(() => {
      const s = window.mvtapDemo.scene;
      const p = window.mvtapDemo.points[0];
      return [0, 1].filter((v) => p.queries[v * 3] < s.frames).length;
    });
    check(true, `folder: clicked point queried in ${queried} of 2 views, tracked`);
    check(errors.length === 0, `folder: the page logged no errors${errors.length ? `: ${errors.join(' | ')}` : ''}`);
  } finally {
    await rm(dir, { recursive: true, force: true });
    await page.close();
  }
}

/** Which module init loads: Chromium, Chromium without relaxed SIMD (emulated), node's engine. */
async function choiceTests(context) {
  const open = async (noRelaxed) => {
    const page = await context.newPage();
    if (noRelaxed) {
      // A browser without relaxed SIMD refuses every module that uses one
      // of its instructions (opcodes 0xfd 0x100-0x113, LEB128-encoded).
      await page.addInitScript(() => {
        const validate = WebAssembly.validate;
        WebAssembly.validate = (bytes) => {
          const b = bytes instanceof ArrayBuffer ? new Uint8Array(bytes) : new Uint8Array(bytes.buffer, bytes.byteOffset, bytes.byteLength);
          for (let i = 0; i + 2 < b.length; i++) {
            if (b[i] === 0xfd && b[i + 1] >= 0x80 && b[i + 1] <= 0x93 && b[i + 2] === 0x02) return false;
          }
          return validate(bytes);
        };
      });
    }
    await page.goto(`${server.url}/__blank.html`);
    return page;
  };
  // Chromium has relaxed SIMD: init() takes it; later calls share it.
  let page = await open(false);
  let r = await page.evaluate(async () => {
    const caught = (e) => ({ isError: e instanceof Error, message: e.message });
    const m = await import('/mvtap.js');
    const out = { support: m.simdSupport() };
    try { m.simdLevel(); out.early = null; } catch (e) { out.early = caught(e); }
    out.bad = await m.init({ simd: 'avx2' }).then(() => null, caught);
    out.badType = await m.init(42).then(() => null, caught);
    out.badKey = await m.init({ smid: 'relaxed' }).then(() => null, caught);
    await Promise.all([m.init(), m.init()]);
    out.level = m.simdLevel();
    out.again = await m.init({ simd: 'relaxed' }).then(() => m.simdLevel(), caught);
    out.other = await m.init({ simd: 'simd128' }).then(() => null, caught);
    return out;
  });
  await page.close();
  check(r.support.simd128 && r.support.relaxed, `Chromium: simdSupport() ${JSON.stringify(r.support)}`);
  check(r.level === 'relaxed', `Chromium: init() (auto) loaded the ${r.level} module`);
  check(r.early?.isError && r.early.message.includes('call `await init()` first'), `simdLevel() before init throws: ${r.early?.message}`);
  check(r.bad?.isError && r.bad.message.includes("options.simd must be 'auto', 'relaxed' or 'simd128', got \"avx2\""), `init({ simd: 'avx2' }) rejects: ${r.bad?.message}`);
  check(r.badType?.isError && r.badType.message.includes('init takes { simd }'), `init(42) rejects: ${r.badType?.message}`);
  check(r.badKey?.isError && r.badKey.message.includes('unknown option "smid"'), `init({ smid: 'relaxed' }) rejects: ${r.badKey?.message}`);
  check(r.again === 'relaxed', `a second init({ simd: 'relaxed' }) shares the module (${JSON.stringify(r.again)})`);
  check(r.other?.isError && r.other.message.includes('the relaxed module is already loaded'), `init({ simd: 'simd128' }) after it rejects: ${r.other?.message}`);

  // A module given by the page: its own build says which it is.
  page = await open(false);
  r = await page.evaluate(async () => {
    const m = await import('/mvtap.js');
    await m.init(await fetch('/mvtap_web.wasm'));
    return m.simdLevel();
  });
  await page.close();
  check(r === 'simd128', `init(fetch('/mvtap_web.wasm')) runs the ${r} module`);

  // Without relaxed SIMD: auto falls back, a forced 'relaxed' is an Error.
  page = await open(true);
  r = await page.evaluate(async () => {
    const m = await import('/mvtap.js');
    const support = m.simdSupport();
    await m.init();
    return { support, level: m.simdLevel() };
  });
  await page.close();
  check(!r.support.relaxed && r.support.simd128 && r.level === 'simd128',
    `no relaxed SIMD (emulated): simdSupport() ${JSON.stringify(r.support)}, init() loaded the ${r.level} module`);
  page = await open(true);
  r = await page.evaluate(async () => {
    const m = await import('/mvtap.js');
    const forced = await m.init({ simd: 'relaxed' }).then(() => null, (e) => ({ isError: e instanceof Error, message: e.message }));
    await m.init({ simd: 'simd128' }); // the failed call left nothing behind
    return { forced, level: m.simdLevel() };
  });
  await page.close();
  check(r.forced?.isError && r.forced.message.includes('does not support WebAssembly relaxed SIMD'),
    `no relaxed SIMD (emulated): init({ simd: 'relaxed' }) rejects: ${r.forced?.message}`);
  check(r.level === 'simd128', `no relaxed SIMD (emulated): init({ simd: 'simd128' }) afterwards loads the ${r.level} module`);

  // node 20's V8 has relaxed SIMD only behind a flag: a real engine each way.
  const node = (flags, simd) => {
    const p = spawnSync(process.execPath, [...flags, path.join(root, 'web', 'tests', 'node_init.mjs'), simd],
      { encoding: 'utf8', stdio: ['ignore', 'pipe', 'inherit'] });
    try {
      return JSON.parse(p.stdout.trim().split('\n').at(-1));
    } catch {
      return { error: `node_init.mjs exited ${p.status}: ${p.stdout}` };
    }
  };
  const plain = node([], 'auto');
  if (plain.support?.relaxed) {
    // A newer node has relaxed SIMD by default: no engine without it here.
    check(plain.level === 'relaxed' && plain.finite, `node (relaxed SIMD by default): init() loaded ${plain.level}, tracks finite: ${JSON.stringify(plain)}`);
  } else {
    check(plain.support?.simd128 && plain.level === 'simd128' && plain.finite,
      `node without relaxed SIMD: init() loaded ${plain.level}, tracks finite: ${JSON.stringify(plain)}`);
    const refused = node([], 'relaxed');
    check(refused.error?.includes('does not support WebAssembly relaxed SIMD'), `node without relaxed SIMD: init({ simd: 'relaxed' }) rejects: ${refused.error}`);
  }
  const flagged = node(['--experimental-wasm-relaxed-simd'], 'auto');
  check(flagged.support?.relaxed && flagged.level === 'relaxed' && flagged.finite,
    `node --experimental-wasm-relaxed-simd: init() loaded ${flagged.level}, tracks finite: ${JSON.stringify(flagged)}`);
}

// The demo page: scene in (synthetic, a folder of frames, or a scene npz),
// points clicked and lifted, tracking in a worker, tracks drawn over every
// view with a time slider, CSV out. All computation runs in worker.js.

import { readNpz, asFloat32 } from './npz.js';

const $ = (id) => document.getElementById(id);
const PALETTE = ['#ff6b6b', '#ffd166', '#5ad19a', '#4fc3f7', '#b388ff', '#ff9f43', '#f78fb3',
  '#7bed9f', '#70a1ff', '#eccc68', '#ff4757', '#2ed573', '#1e90ff', '#e056fd', '#badc58', '#fdcb6e'];
const MAX_SIDE = 640;
const VISIBLE = 0.6; // visibility x confidence above this: drawn filled

const state = {
  scene: null, // { views, frames, height, width, video, intrinsics, extrinsics, source, gt }
  points: [], // { color, view, t, x, y, queries: Float32Array(views*3) }
  result: null, // { tracks, visibility, confidence, points, ms, method }
  time: 0,
  busy: false,
  weights: null, // { name, bytes } (kept to restart the worker after a cancel)
  frameCanvases: [], // per view: OffscreenCanvas of the current frame
  frameImages: new Map(), // `${v},${t}` -> ImageData
  playing: null,
};
window.mvtapDemo = state; // for the browser tests and the curious

// ---------------------------------------------------------------- worker

let worker = null;
let nextId = 1;
const pending = new Map();

function startWorker() {
  // ?simd=simd128|relaxed on the page's URL forces that module (default: the best the browser runs).
  const url = new URL('./worker.js', import.meta.url);
  const simd = new URLSearchParams(window.location.search).get('simd');
  if (simd !== null) url.searchParams.set('simd', simd);
  worker = new Worker(url, { type: 'module' });
  worker.onmessage = (event) => {
    const m = event.data;
    if (m.type === 'progress') {
      pending.get(m.id)?.onProgress?.(m.done, m.total);
      return;
    }
    const p = pending.get(m.id);
    if (p === undefined) return;
    pending.delete(m.id);
    if (m.ok) p.resolve(m.result);
    else p.reject(new Error(m.error));
  };
  worker.onerror = (event) => {
    event.preventDefault();
    const message = event.message || 'the worker failed to start';
    for (const p of pending.values()) p.reject(new Error(message));
    pending.clear();
    setEngine(`engine failed: ${message}`, 'failed');
  };
}

function request(type, payload = {}, transfer = [], onProgress = null) {
  const id = nextId++;
  return new Promise((resolve, reject) => {
    pending.set(id, { resolve, reject, onProgress });
    worker.postMessage({ id, type, ...payload }, transfer);
  });
}

async function restartWorker() {
  worker.terminate();
  for (const p of pending.values()) p.reject(new Error('cancelled'));
  pending.clear();
  startWorker();
  const s = state.scene;
  if (s !== null) {
    await request('scene', { scene: { views: s.views, frames: s.frames, height: s.height, width: s.width,
      video: s.video, intrinsics: s.intrinsics, extrinsics: s.extrinsics } });
  }
  if (state.weights !== null) await request('weights', { bytes: state.weights.bytes.slice(0), name: state.weights.name });
}

// ---------------------------------------------------------------- status

function setEngine(text, cls) {
  const e = $('engine');
  e.textContent = text;
  e.className = `engine ${cls ?? ''}`;
}

function status(text, error = false) {
  const s = $('status');
  s.textContent = text;
  s.classList.toggle('error', error);
  if (error) console.warn(`mvtap demo: ${text}`);
}

function setBusy(busy, what = '') {
  state.busy = busy;
  document.body.dataset.busy = busy ? '1' : '0';
  for (const id of ['generate', 'track', 'sample', 'clear', 'folder', 'npz', 'weights']) $(id).disabled = busy;
  $('cancel').disabled = !busy || what !== 'track';
  updateButtons();
}

function setPhase(phase) {
  document.body.dataset.phase = phase;
}

function progress(fraction) {
  $('progress-bar').style.width = `${Math.round(100 * Math.max(0, Math.min(1, fraction)))}%`;
}

function updateButtons() {
  const s = state.scene;
  $('track').disabled = state.busy || s === null || state.points.length === 0;
  $('sample').disabled = state.busy || s === null || !s.gt;
  $('clear').disabled = state.busy || state.points.length === 0;
  $('csv').disabled = state.result === null;
  $('play').disabled = s === null;
  $('time').disabled = s === null;
}

// ---------------------------------------------------------------- scene

function describeScene(s) {
  const cams = s.intrinsics ? 'calibrated' : 'no cameras';
  return `${s.source} · ${s.views} view${s.views > 1 ? 's' : ''} · ${s.frames} frames · ${s.width}×${s.height} · ${cams}`;
}

function setScene(scene) {
  stopPlaying();
  state.scene = scene;
  state.points = [];
  state.result = null;
  state.time = 0;
  state.frameImages.clear();
  $('scene-info').textContent = describeScene(scene);
  $('time').max = String(scene.frames - 1);
  $('time').value = '0';
  $('lift').disabled = !scene.intrinsics || scene.views < 2;
  buildViews();
  renderPoints();
  updateButtons();
  draw();
}

function buildViews() {
  const s = state.scene;
  const root = $('views');
  root.replaceChildren();
  state.frameCanvases = [];
  for (let v = 0; v < s.views; v++) {
    const box = document.createElement('div');
    box.className = 'view';
    const head = document.createElement('header');
    head.innerHTML = `<b>View ${v}</b><span class="view-note" data-view="${v}"></span>`;
    const canvas = document.createElement('canvas');
    canvas.dataset.view = String(v);
    canvas.style.aspectRatio = `${s.width} / ${s.height}`;
    canvas.addEventListener('click', (e) => onViewClick(v, canvas, e));
    box.append(head, canvas);
    root.append(box);
    state.frameCanvases.push(new OffscreenCanvas(s.width, s.height));
  }
  layoutViews();
}

/** Columns and tile width that make the views as large as the stage allows. */
function layoutViews() {
  const s = state.scene;
  if (s === null) return;
  const root = $('views');
  const style = getComputedStyle(root);
  const gap = parseFloat(style.columnGap) || 12;
  const availW = root.clientWidth - parseFloat(style.paddingLeft) - parseFloat(style.paddingRight);
  const availH = root.clientHeight - parseFloat(style.paddingTop) - parseFloat(style.paddingBottom);
  const header = 29;
  let best = { cols: 1, width: 0 };
  for (let cols = 1; cols <= s.views; cols++) {
    const rows = Math.ceil(s.views / cols);
    const byWidth = (availW - gap * (cols - 1)) / cols;
    const byHeight = ((availH - gap * (rows - 1)) / rows - header) * s.width / s.height;
    const width = Math.min(byWidth, byHeight);
    if (width > best.width) best = { cols, width };
  }
  const width = Math.max(160, Math.floor(best.width));
  root.style.gridTemplateColumns = `repeat(${best.cols}, ${width}px)`;
  draw();
}

const resizeObserver = new ResizeObserver(() => layoutViews());
resizeObserver.observe(document.getElementById('views'));

function frameImage(v, t) {
  const key = `${v},${t}`;
  let img = state.frameImages.get(key);
  if (img === undefined) {
    const s = state.scene;
    const n = s.width * s.height;
    img = new ImageData(s.width, s.height);
    const src = s.video.subarray((v * s.frames + t) * n * 3, (v * s.frames + t + 1) * n * 3);
    const dst = img.data;
    for (let i = 0, j = 0; i < n; i++, j += 3) {
      dst[4 * i] = src[j];
      dst[4 * i + 1] = src[j + 1];
      dst[4 * i + 2] = src[j + 2];
      dst[4 * i + 3] = 255;
    }
    if (state.frameImages.size > 4096) state.frameImages.clear();
    state.frameImages.set(key, img);
  }
  return img;
}

// ---------------------------------------------------------------- drawing

let drawQueued = false;
function draw() {
  if (drawQueued) return;
  drawQueued = true;
  requestAnimationFrame(() => {
    drawQueued = false;
    drawNow();
  });
}

function drawNow() {
  const s = state.scene;
  if (s === null) return;
  const t = state.time;
  $('time-label').textContent = `frame ${t + 1} / ${s.frames}`;
  const canvases = $('views').querySelectorAll('canvas');
  canvases.forEach((canvas, v) => {
    const dpr = window.devicePixelRatio || 1;
    const cw = Math.max(1, Math.round(canvas.clientWidth * dpr));
    const ch = Math.max(1, Math.round(cw * s.height / s.width));
    if (canvas.width !== cw || canvas.height !== ch) { canvas.width = cw; canvas.height = ch; }
    const ctx = canvas.getContext('2d');
    const off = state.frameCanvases[v];
    off.getContext('2d').putImageData(frameImage(v, t), 0, 0);
    ctx.imageSmoothingEnabled = true;
    ctx.drawImage(off, 0, 0, cw, ch);
    const sx = cw / s.width;
    const sy = ch / s.height;
    const at = (x, y) => [(x + 0.5) * sx, (y + 0.5) * sy];
    const r = Math.max(4, 5 * dpr);
    ctx.lineWidth = Math.max(1.5, 1.5 * dpr);
    if (state.result !== null) drawTracks(ctx, v, t, at, r);
    else drawQueries(ctx, v, t, at, r);
  });
  for (const note of document.querySelectorAll('.view-note')) {
    const v = Number(note.dataset.view);
    const queried = state.points.filter((p) => p.queries[v * 3] < s.frames).length;
    note.textContent = state.points.length ? `${queried}/${state.points.length} points queried` : '';
  }
}

function drawQueries(ctx, v, t, at, r) {
  const T = state.scene.frames;
  state.points.forEach((p) => {
    const [qt, qx, qy] = p.queries.subarray(v * 3, v * 3 + 3);
    if (qt >= T) return;
    const [x, y] = at(qx, qy);
    ctx.globalAlpha = Math.trunc(qt) === t ? 1 : 0.45;
    ctx.strokeStyle = p.color;
    ctx.beginPath();
    ctx.moveTo(x - 2 * r, y); ctx.lineTo(x - r / 2, y);
    ctx.moveTo(x + r / 2, y); ctx.lineTo(x + 2 * r, y);
    ctx.moveTo(x, y - 2 * r); ctx.lineTo(x, y - r / 2);
    ctx.moveTo(x, y + r / 2); ctx.lineTo(x, y + 2 * r);
    ctx.stroke();
    if (p.view === v) {
      ctx.beginPath();
      ctx.arc(x, y, r, 0, 2 * Math.PI);
      ctx.stroke();
    }
  });
  ctx.globalAlpha = 1;
}

function drawTracks(ctx, v, t, at, r) {
  const res = state.result;
  const { frames: T } = state.scene;
  const N = res.points;
  const trails = $('trails').checked;
  for (let i = 0; i < N; i++) {
    // A view where the point is not queried (t = T) has no track to draw.
    if (state.points[i] && state.points[i].queries[v * 3] >= T) continue;
    const color = state.points[i]?.color ?? PALETTE[i % PALETTE.length];
    const xy = (tt) => {
      const o = ((v * T + tt) * N + i) * 2;
      return at(res.tracks[o], res.tracks[o + 1]);
    };
    const vis = (tt) => {
      const o = (v * T + tt) * N + i;
      return res.visibility[o] * res.confidence[o] > VISIBLE;
    };
    if (trails) {
      ctx.strokeStyle = color;
      for (let tt = Math.max(0, t - 10); tt < t; tt++) {
        const [x0, y0] = xy(tt);
        const [x1, y1] = xy(tt + 1);
        ctx.globalAlpha = 0.25 + 0.6 * (1 - (t - tt) / 11);
        ctx.setLineDash(vis(tt) && vis(tt + 1) ? [] : [3, 4]);
        ctx.beginPath();
        ctx.moveTo(x0, y0);
        ctx.lineTo(x1, y1);
        ctx.stroke();
      }
      ctx.setLineDash([]);
      ctx.globalAlpha = 1;
    }
    const [x, y] = xy(t);
    ctx.beginPath();
    ctx.arc(x, y, r, 0, 2 * Math.PI);
    if (vis(t)) {
      ctx.fillStyle = color;
      ctx.fill();
      ctx.strokeStyle = 'rgba(0,0,0,0.7)';
      ctx.stroke();
    } else {
      ctx.strokeStyle = color;
      ctx.stroke();
    }
  }
}

// ---------------------------------------------------------------- points

function renderPoints() {
  const list = $('points');
  list.replaceChildren();
  const s = state.scene;
  state.points.forEach((p, i) => {
    const li = document.createElement('li');
    const views = s ? countQueried(p) : 0;
    li.innerHTML = `<span class="swatch" style="background:${p.color}"></span>` +
      `<span class="where">P${i + 1} <span class="muted">· view ${p.view} · frame ${p.t + 1} ·</span> ` +
      `(${p.x.toFixed(0)}, ${p.y.toFixed(0)})</span>` +
      `<span class="muted" title="views where the point is queried">${views}/${s.views}</span>`;
    const x = document.createElement('button');
    x.className = 'x';
    x.title = 'Remove';
    x.textContent = '×';
    x.onclick = () => { if (!state.busy) { state.points.splice(i, 1); pointsChanged(); } };
    li.append(x);
    list.append(li);
  });
}

function countQueried(p) {
  const T = state.scene.frames;
  let n = 0;
  for (let v = 0; v < state.scene.views; v++) if (p.queries[v * 3] < T) n++;
  return n;
}

function pointsChanged() {
  if (state.result !== null) {
    state.result = null;
    setPhase('scene');
    $('track-status').textContent = 'Points changed: track again.';
  }
  renderPoints();
  updateButtons();
  draw();
}

function nextColor() {
  return PALETTE[state.points.length % PALETTE.length];
}

async function onViewClick(v, canvas, event) {
  const s = state.scene;
  if (s === null || state.busy) return;
  const rect = canvas.getBoundingClientRect();
  const x = (event.clientX - rect.left) * s.width / rect.width - 0.5;
  const y = (event.clientY - rect.top) * s.height / rect.height - 0.5;
  const t = state.time;
  const queries = new Float32Array(s.views * 3);
  for (let u = 0; u < s.views; u++) queries.set(u === v ? [t, x, y] : [s.frames, 0, 0], u * 3);
  const point = { color: nextColor(), view: v, t, x, y, queries };
  if ($('lift').checked && s.intrinsics && s.views > 1) {
    setBusy(true, 'lift');
    status('Lifting the point to the other views…');
    try {
      point.queries = (await request('lift', { view: v, t, x, y })).queries;
      const found = countQueried(point) - 1;
      status(`Point ${state.points.length + 1}: found in ${found} of ${s.views - 1} other view${s.views > 2 ? 's' : ''}.`);
    } catch (e) {
      status(`Lifting failed: ${e.message}`, true);
    } finally {
      setBusy(false);
    }
  } else {
    status(`Point ${state.points.length + 1} added in view ${v}` + (s.intrinsics ? '.' : ' (no cameras: tracked in this view only).'));
  }
  state.points.push(point);
  pointsChanged();
}

function addSamplePoints() {
  const s = state.scene;
  if (!s?.gt) return;
  const N = s.gt.points;
  const take = Math.min(8, N);
  for (let k = 0; k < take; k++) {
    const i = Math.floor(k * N / take);
    const q = new Float32Array(s.views * 3);
    let view = -1;
    for (let v = 0; v < s.views; v++) {
      const o = (v * N + i) * 3;
      q.set(s.gt.queries.subarray(o, o + 3), v * 3);
      if (view < 0 && q[v * 3] < s.frames) view = v;
    }
    if (view < 0) continue;
    state.points.push({ color: nextColor(), view, t: Math.trunc(q[view * 3]), x: q[view * 3 + 1], y: q[view * 3 + 2], queries: q });
  }
  status(`Added ${take} points of the generator's ground truth (queried in every view where they are seen).`);
  pointsChanged();
}

function queriesOfPoints() {
  const s = state.scene;
  const N = state.points.length;
  const q = new Float32Array(s.views * N * 3);
  state.points.forEach((p, i) => {
    for (let v = 0; v < s.views; v++) q.set(p.queries.subarray(v * 3, v * 3 + 3), (v * N + i) * 3);
  });
  return q;
}

// ---------------------------------------------------------------- sources

async function generate() {
  const [h, w] = $('synth-size').value.split('x').map(Number);
  const params = {
    seed: Number($('synth-seed').value) | 0,
    views: Number($('synth-views').value) | 0,
    frames: Number($('synth-frames').value) | 0,
    height: h,
    width: w,
    points: 64,
    movingCameras: $('synth-moving').checked,
    supersample: 2,
  };
  setBusy(true, 'synth');
  status('Generating the scene…');
  const start = performance.now();
  try {
    const s = await request('synth', { params });
    setScene({
      views: s.views, frames: s.frames, height: s.height, width: s.width,
      video: s.video, intrinsics: s.intrinsics, extrinsics: s.extrinsics,
      source: `synthetic (seed ${params.seed})`,
      gt: { points: params.points, queries: s.queries, tracks: s.gtTracks, visibility: s.gtVisibility },
    });
    setPhase('scene');
    status(`Generated in ${((performance.now() - start) / 1000).toFixed(1)} s. Click a point in any view, or add sample points.`);
  } catch (e) {
    status(`Generating failed: ${e.message}`, true);
  } finally {
    setBusy(false);
  }
}

/** Sends a scene loaded in the page to the worker and shows it. */
async function useScene(scene, queries) {
  await request('scene', { scene: { views: scene.views, frames: scene.frames, height: scene.height,
    width: scene.width, video: scene.video, intrinsics: scene.intrinsics, extrinsics: scene.extrinsics } });
  setScene(scene);
  if (queries) {
    const N = queries.length / (3 * scene.views);
    for (let i = 0; i < N; i++) {
      const q = new Float32Array(scene.views * 3);
      let view = -1;
      for (let v = 0; v < scene.views; v++) {
        q.set(queries.subarray((v * N + i) * 3, (v * N + i) * 3 + 3), v * 3);
        if (view < 0 && q[v * 3] < scene.frames) view = v;
      }
      if (view >= 0) state.points.push({ color: nextColor(), view, t: Math.trunc(q[view * 3]), x: q[view * 3 + 1], y: q[view * 3 + 2], queries: q });
    }
    pointsChanged();
  }
  setPhase('scene');
}

async function openNpz(file) {
  setBusy(true, 'load');
  status(`Reading ${file.name}…`);
  try {
    const z = await readNpz(await file.arrayBuffer());
    const video = z.get('video');
    if (!video || video.shape.length !== 5 || video.shape[4] !== 3 || video.dtype.slice(1) !== 'u1') {
      throw new Error('the npz needs `video` uint8 (V,T,H,W,3)');
    }
    const [V, T, H, W] = video.shape;
    const k = z.get('intrinsics');
    const e = z.get('extrinsics');
    const cams = k && e ? cameraArrays(k, e, V, T) : null;
    const scene = { views: V, frames: T, height: H, width: W, video: video.data,
      intrinsics: cams?.intrinsics ?? null, extrinsics: cams?.extrinsics ?? null, source: file.name };
    const q = z.get('queries');
    await useScene(scene, q ? asFloat32(q) : null);
    status(`Opened ${file.name}${q ? ` with ${state.points.length} queries` : ''}.`);
  } catch (err) {
    status(`Cannot open ${file.name}: ${err.message}`, true);
  } finally {
    setBusy(false);
  }
}

/** Cameras (V,T,·,·) or (V,·,·) repeated over T; null if the shapes do not fit. */
function cameraArrays(k, e, V, T) {
  const expand = (a, size) => {
    const data = asFloat32(a);
    if (data.length === V * T * size) return data;
    if (data.length === V * size) {
      const out = new Float32Array(V * T * size);
      for (let v = 0; v < V; v++) for (let t = 0; t < T; t++) out.set(data.subarray(v * size, (v + 1) * size), (v * T + t) * size);
      return out;
    }
    throw new Error(`camera array of shape (${a.shape}) does not fit ${V} views x ${T} frames`);
  };
  return { intrinsics: expand(k, 9), extrinsics: expand(e, 16) };
}

async function openFolder(files) {
  const images = files.filter((f) => /\.(png|jpe?g)$/i.test(f.name));
  const camFile = files.find((f) => /(^|\/)cameras\.npz$/i.test(f.webkitRelativePath || f.name));
  if (images.length === 0) { status('No PNG or JPEG frames in that folder.', true); return; }
  // Group by the folder right under the one opened: one view each.
  const groups = new Map();
  for (const f of images) {
    const parts = (f.webkitRelativePath || f.name).split('/');
    const key = parts.length > 2 ? parts[1] : '.';
    if (!groups.has(key)) groups.set(key, []);
    groups.get(key).push(f);
  }
  const natural = (a, b) => a.localeCompare(b, undefined, { numeric: true });
  const viewNames = [...groups.keys()].sort(natural);
  const views = viewNames.map((k) => groups.get(k).sort((a, b) => natural(a.name, b.name)));
  const T = Math.min(...views.map((v) => v.length));
  setBusy(true, 'load');
  try {
    const first = await createImageBitmap(views[0][0]);
    const scale = Math.min(1, MAX_SIDE / Math.max(first.width, first.height));
    const W = Math.max(16, Math.round(first.width * scale));
    const H = Math.max(16, Math.round(first.height * scale));
    first.close();
    const bytes = views.length * T * H * W * 3;
    if (bytes > 768 * 2 ** 20) throw new Error(`${views.length} views x ${T} frames at ${W}x${H} would take ${(bytes / 2 ** 20).toFixed(0)} MB; use fewer frames`);
    const video = new Uint8Array(bytes);
    const canvas = new OffscreenCanvas(W, H);
    const ctx = canvas.getContext('2d', { willReadFrequently: true });
    for (let v = 0; v < views.length; v++) {
      for (let t = 0; t < T; t++) {
        status(`Decoding view ${v + 1}/${views.length}, frame ${t + 1}/${T}…`);
        progress((v * T + t) / (views.length * T));
        const bmp = await createImageBitmap(views[v][t]);
        ctx.drawImage(bmp, 0, 0, W, H);
        bmp.close();
        const rgba = ctx.getImageData(0, 0, W, H).data;
        const o = (v * T + t) * H * W * 3;
        for (let i = 0, j = o; i < rgba.length; i += 4, j += 3) {
          video[j] = rgba[i]; video[j + 1] = rgba[i + 1]; video[j + 2] = rgba[i + 2];
        }
      }
    }
    progress(0);
    let cams = null;
    let camNote = '';
    if (camFile) {
      const z = await readNpz(await camFile.arrayBuffer());
      const k = z.get('intrinsics');
      const e = z.get('extrinsics');
      if (k && e) {
        cams = cameraArrays(k, e, views.length, T);
        if (scale !== 1) {
          // The frames were resized: x' = (x + 0.5) s - 0.5 (pixel centres at integers).
          const sx = W / first.width;
          const sy = H / first.height;
          for (let i = 0; i < cams.intrinsics.length; i += 9) {
            cams.intrinsics[i] *= sx; cams.intrinsics[i + 1] *= sx;
            cams.intrinsics[i + 2] = (cams.intrinsics[i + 2] + 0.5) * sx - 0.5;
            cams.intrinsics[i + 4] *= sy;
            cams.intrinsics[i + 5] = (cams.intrinsics[i + 5] + 0.5) * sy - 0.5;
          }
        }
        camNote = ', cameras from cameras.npz';
      } else {
        camNote = ' (cameras.npz lacks intrinsics or extrinsics: ignored)';
      }
    }
    const root = (images[0].webkitRelativePath || '').split('/')[0] || 'frames';
    await useScene({ views: views.length, frames: T, height: H, width: W, video,
      intrinsics: cams?.intrinsics ?? null, extrinsics: cams?.extrinsics ?? null, source: root }, null);
    status(`Opened ${views.length} view${views.length > 1 ? 's' : ''} (${viewNames.join(', ')}) of ${T} frames${camNote}.`);
  } catch (err) {
    status(`Cannot open the frames: ${err.message}`, true);
  } finally {
    setBusy(false);
  }
}

// ---------------------------------------------------------------- tracking

async function track() {
  const s = state.scene;
  if (s === null || state.points.length === 0) return;
  const method = document.querySelector('input[name=method]:checked').value;
  if (method === 'model' && state.weights === null) {
    status('Open a weights file first (or choose the weight-free tracker).', true);
    return;
  }
  const iters = Math.max(1, Number($('iters').value) | 0);
  const resolution = $('resolution').value;
  setBusy(true, 'track');
  progress(0);
  status('Tracking…');
  try {
    const out = await request('track', { method, queries: queriesOfPoints(), iters, resolution }, [],
      (done, total) => {
        progress(done / total);
        $('track-status').textContent = `${done} / ${total}`;
      });
    progress(1);
    state.result = { ...out, points: state.points.length, method };
    const name = method === 'model' ? state.weights.name : 'weight-free';
    $('track-status').textContent = `${state.points.length} points · ${name} · ${(out.ms / 1000).toFixed(2)} s`;
    status(gtSummary() ?? 'Done. Scrub the timeline to follow the points.');
    setPhase('tracked');
  } catch (e) {
    progress(0);
    $('track-status').textContent = ' ';
    if (e.message === 'cancelled') status('Cancelled.');
    else status(`Tracking failed: ${e.message}`, true);
  } finally {
    setBusy(false);
    draw();
  }
}

/** Median distance to the generator's truth where the point is visible, for sample points. */
function gtSummary() {
  const s = state.scene;
  if (!s.gt) return null;
  const N = state.points.length;
  const G = s.gt.points;
  const errs = [];
  state.points.forEach((p, i) => {
    // A sample point's queries equal the truth's; find it.
    for (let g = 0; g < G; g++) {
      const o = (p.view * G + g) * 3;
      if (s.gt.queries[o] === p.t && s.gt.queries[o + 1] === p.x && s.gt.queries[o + 2] === p.y) {
        for (let v = 0; v < s.views; v++) {
          for (let t = 0; t < s.frames; t++) {
            if (!s.gt.visibility[(v * s.frames + t) * G + g]) continue;
            const a = ((v * s.frames + t) * N + i) * 2;
            const b = ((v * s.frames + t) * G + g) * 2;
            errs.push(Math.hypot(state.result.tracks[a] - s.gt.tracks[b], state.result.tracks[a + 1] - s.gt.tracks[b + 1]));
          }
        }
        break;
      }
    }
  });
  if (errs.length === 0) return null;
  errs.sort((a, b) => a - b);
  return `Done. Against the generator's truth (visible samples): median error ${errs[errs.length >> 1].toFixed(2)} px.`;
}

async function cancel() {
  if (!state.busy) return;
  status('Cancelling…');
  try {
    await restartWorker();
  } catch (e) {
    status(`Restarting the engine failed: ${e.message}`, true);
  }
}

function downloadCsv() {
  const r = state.result;
  const s = state.scene;
  if (r === null) return;
  const N = r.points;
  const lines = ['view,frame,point,x,y,visibility,confidence,visible,queried'];
  for (let v = 0; v < s.views; v++) {
    for (let t = 0; t < s.frames; t++) {
      for (let i = 0; i < N; i++) {
        const o = (v * s.frames + t) * N + i;
        const vis = r.visibility[o] * r.confidence[o] > VISIBLE ? 1 : 0;
        const queried = state.points[i] && state.points[i].queries[v * 3] < s.frames ? 1 : 0;
        lines.push(`${v},${t},${i},${r.tracks[2 * o].toFixed(3)},${r.tracks[2 * o + 1].toFixed(3)},${r.visibility[o].toFixed(5)},${r.confidence[o].toFixed(5)},${vis},${queried}`);
      }
    }
  }
  const blob = new Blob([lines.join('\n') + '\n'], { type: 'text/csv' });
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = 'tracks.csv';
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

// ---------------------------------------------------------------- timeline

function setTime(t) {
  state.time = t;
  $('time').value = String(t);
  draw();
}

function stopPlaying() {
  if (state.playing !== null) clearInterval(state.playing);
  state.playing = null;
  $('play').textContent = '▶';
}

function togglePlay() {
  if (state.playing !== null) { stopPlaying(); return; }
  $('play').textContent = '❚❚';
  state.playing = setInterval(() => {
    const T = state.scene?.frames ?? 1;
    setTime((state.time + 1) % T);
  }, 1000 / 10);
}

// ---------------------------------------------------------------- wiring

function wire() {
  for (const tab of document.querySelectorAll('.tab')) {
    tab.onclick = () => {
      for (const t of document.querySelectorAll('.tab')) t.classList.toggle('active', t === tab);
      for (const b of document.querySelectorAll('.tab-body')) b.hidden = b.dataset.body !== tab.dataset.tab;
    };
  }
  $('generate').onclick = generate;
  $('sample').onclick = addSamplePoints;
  $('clear').onclick = () => { state.points = []; pointsChanged(); };
  $('track').onclick = track;
  $('cancel').onclick = cancel;
  $('csv').onclick = downloadCsv;
  $('trails').onchange = draw;
  $('play').onclick = togglePlay;
  $('time').oninput = () => setTime(Number($('time').value));
  $('folder').onchange = (e) => { const files = [...e.target.files]; e.target.value = ''; if (files.length) openFolder(files); };
  $('npz').onchange = (e) => { const f = e.target.files[0]; e.target.value = ''; if (f) openNpz(f); };
  for (const r of document.querySelectorAll('input[name=method]')) {
    r.onchange = () => { $('model-options').hidden = r.value !== 'model' || !r.checked; };
  }
  $('weights').onchange = async (e) => {
    const f = e.target.files[0];
    e.target.value = '';
    if (!f) return;
    setBusy(true, 'weights');
    status(`Loading ${f.name}…`);
    try {
      const bytes = await f.arrayBuffer();
      await request('weights', { bytes: bytes.slice(0), name: f.name });
      state.weights = { name: f.name, bytes };
      $('weights-name').textContent = f.name;
      status(`Loaded ${f.name} (${(bytes.byteLength / 2 ** 20).toFixed(1)} MB).`);
    } catch (err) {
      status(`Cannot use ${f.name}: ${err.message}`, true);
    } finally {
      setBusy(false);
    }
  };
  window.addEventListener('keydown', (e) => {
    if (state.scene === null || e.target instanceof HTMLInputElement && e.target.type !== 'range') return;
    if (e.key === 'ArrowRight') setTime(Math.min(state.scene.frames - 1, state.time + 1));
    else if (e.key === 'ArrowLeft') setTime(Math.max(0, state.time - 1));
    else if (e.key === ' ') { e.preventDefault(); togglePlay(); }
  });
}

wire();
startWorker();
setBusy(false);
request('scene', { scene: null }).then(({ simd }) => {
  document.body.dataset.simd = simd;
  setEngine(`engine ready · wasm ${simd === 'relaxed' ? 'relaxed SIMD' : simd}`, 'ready');
  setPhase('ready');
}).catch((e) => {
  setEngine('engine failed', 'failed');
  status(`The engine did not start: ${e.message}`, true);
});

// player.js — surfstream's web player: opens a cache by URL (?cache=…, default "cache/" as
// `surfstream serve` lays it out), draws one frame's bricks (culled by their manifest boxes,
// one level of detail each), plays / scrubs / steps, and keeps a prefetch ring of the next frames
// within a memory cap. window.surfstream exposes state and controls for tests and benches.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { loadManifest, chooseLevel, levelBytes, groupKey, ChunkStore } from './cache.js';

const params = new URLSearchParams(location.search);
const num = (k, d) => (params.has(k) && params.get(k) !== '' && isFinite(+params.get(k)) ? +params.get(k) : d);
const opts = {
  cache: params.get('cache') ?? 'cache/',
  memMB: num('mem', 512),        // decoded-chunk memory cap
  ring: num('ring', 8),          // frames prefetched ahead
  lod: params.has('lod') ? num('lod', 0) : null,  // force a level; else by projected error
  lodPx: num('lodpx', 1.0),      // largest projected level error, pixels
  fps: params.has('fps') ? num('fps', 24) : null,
  autoplay: params.get('autoplay') === '1',
  loop: params.get('loop') !== '0',
  workers: num('workers', Math.min(8, Math.max(2, navigator.hardwareConcurrency || 4))),
  group: Math.max(1, Math.round(num('group', 4))),  // bricks per draw group and batch: group³
  normals: params.get('normals') === 'compute' ? 'compute' : 'flat',  // chunks without normals
  httpCache: params.get('httpcache') ?? 'no-store',  // fetch()'s cache mode for chunks
  batchFetch: params.get('batch') !== '0',  // one request per batch (`serve`'s @batch), else per chunk
};

const canvas = document.getElementById('view');
const overlay = document.getElementById('overlay');
const ui = {
  play: document.getElementById('play'), prev: document.getElementById('prev'),
  next: document.getElementById('next'), scrub: document.getElementById('scrub'),
  label: document.getElementById('label'), fps: document.getElementById('fps'),
};

const state = {
  ready: false, error: null, errors: [], manifest: null, store: null,
  shown: -1,            // frame position on screen (index into manifest.frames)
  target: 0,            // frame position wanted
  playing: false, fps: 24, lastAdvance: 0, stalls: 0, stalled: false, due: false,
  drawn: { triangles: 0, points: 0, calls: 0, bricks: 0, culled: 0 },
  lastLoad: null,       // {frame, ms, decodeMs, bytes, triangles} of the last frame shown after a wait
  requestedAt: new Map(),  // position -> when it became the target (seek or playback)
  fpsTimes: [], levels: new Map(),
  shownAt: 0, shownKey: -1, shownFiles: new Set(), shownGeometries: [],
  dirty: true, renders: 0, overlayAt: 0, overlayShown: -2,
};
window.addEventListener('error', (e) => state.errors.push(String(e.message)));
window.addEventListener('unhandledrejection', (e) => state.errors.push(String(e.reason?.message ?? e.reason)));

/// Whether WebGL is software (SwiftShader, llvmpipe): multisampling then doubles the draw time.
function softwareGL() {
  try {
    const gl = document.createElement('canvas').getContext('webgl2');
    if (!gl) return false;
    const info = gl.getExtension('WEBGL_debug_renderer_info');
    const name = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
    gl.getExtension('WEBGL_lose_context')?.loseContext();
    return /swiftshader|llvmpipe|software/i.test(name);
  } catch { return false; }
}
const antialias = params.has('aa') ? params.get('aa') !== '0' : !softwareGL();
opts.antialias = antialias;
const renderer = new THREE.WebGLRenderer({ canvas, antialias });
renderer.setPixelRatio(Math.min(2, window.devicePixelRatio || 1));
renderer.setClearColor(0x1d2127);
renderer.sortObjects = false;  // one opaque material: no sort, no bounding spheres to compute
// GPU staging: each batch's geometry is uploaded as soon as it is decoded, while the workers
// decode the rest, by "rendering" it with an invisible material into a 1×1 target (three.js
// uploads the buffers of every object it visits; nothing is drawn). ?stage=0 turns it off.
const stage = { on: params.get('stage') !== '0', scene: new THREE.Scene(),
                target: new THREE.WebGLRenderTarget(1, 1), material: new THREE.MeshBasicMaterial({ visible: false }) };
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(40, 1, 0.001, 1000);
const controls = new OrbitControls(camera, canvas);
controls.addEventListener('change', () => { state.dirty = true; });
scene.add(new THREE.HemisphereLight(0xdde8ff, 0x303030, 1.4));
const sun = new THREE.DirectionalLight(0xffffff, 2.0);
sun.position.set(0.5, 1, 0.3);
camera.add(sun);
scene.add(camera);
const meshMaterial = new THREE.MeshPhongMaterial({ color: 0x4f9bd9, specular: 0x333333, shininess: 40 });
// Chunks stored without normals: flat shading from screen-space derivatives (no normal attribute
// to compute, upload or interpolate); `normals=compute` computes vertex normals per group instead.
const flatMaterial = new THREE.MeshPhongMaterial({ color: 0x4f9bd9, specular: 0x333333, shininess: 40, flatShading: true });
let pointMaterial = null;
const group = new THREE.Group();
scene.add(group);
const frustum = new THREE.Frustum();
const projView = new THREE.Matrix4();

function resize() {
  const w = canvas.clientWidth || window.innerWidth, h = canvas.clientHeight || window.innerHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  state.dirty = true;
}
window.addEventListener('resize', resize);

function pointSprite(radius) {
  const c = document.createElement('canvas');
  c.width = c.height = 64;
  const g = c.getContext('2d');
  const grad = g.createRadialGradient(32, 32, 0, 32, 32, 32);
  grad.addColorStop(0, 'rgba(255,255,255,1)');
  grad.addColorStop(0.7, 'rgba(255,255,255,0.9)');
  grad.addColorStop(1, 'rgba(255,255,255,0)');
  g.fillStyle = grad;
  g.fillRect(0, 0, 64, 64);
  return new THREE.PointsMaterial({ size: 2 * radius, sizeAttenuation: true, color: 0xbfe3ff,
                                    map: new THREE.CanvasTexture(c), alphaTest: 0.3, transparent: false });
}

function fitCamera(box, up) {
  const c = box.getCenter(new THREE.Vector3());
  const r = Math.max(box.getSize(new THREE.Vector3()).length() / 2, 1e-6);
  if (up === 'z') camera.up.set(0, 0, 1);
  else if (up === 'x') camera.up.set(1, 0, 0);
  const d = r / Math.sin(THREE.MathUtils.degToRad(camera.fov) / 2) * 1.05;
  const dir = up === 'z' ? new THREE.Vector3(0.6, -1, 0.5) : new THREE.Vector3(0.6, 0.5, 1);
  camera.position.copy(c).addScaledVector(dir.normalize(), d);
  camera.near = d / 1000;
  camera.far = d * 10;
  camera.updateProjectionMatrix();
  controls.target.copy(c);
  controls.update();
}

/// The bricks of frame position `p` in view, each with its chosen level: [{rec, lv}].
function plan(p) {
  const f = state.manifest.frames[p];
  camera.updateMatrixWorld();
  projView.multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse);
  frustum.setFromProjectionMatrix(projView);
  const h = renderer.domElement.height;
  const out = [];
  let culled = 0;
  const brick = (rec) => {
    if (!frustum.intersectsBox(rec.box)) { culled++; return; }
    const l = rec.kind === 'mesh' ? chooseLevel(rec, camera, h, opts.lodPx, opts.lod) : 0;
    out.push({ rec, lv: rec.levels[l] });
  };
  // Merged regions (--lod-region): a region at level k ≥ 1 is one chunk; at level 0 its bricks.
  for (const g of f.regions ?? []) {
    if (!frustum.intersectsBox(g.box)) { culled += g.members.length; continue; }
    const l = chooseLevel(g, camera, h, opts.lodPx, opts.lod);
    if (l === 0) for (const rec of g.members) brick(rec);
    else out.push({ rec: g, lv: g.levels[l] });
  }
  for (const rec of f.chunks) if (!rec.region) brick(rec);
  for (const rec of f.points) brick(rec);
  out.culled = culled;
  return out;
}

/// Requests what frame `p` needs (its bricks in view, at their levels); returns whether all of
/// it is settled and a key of the choice (it changes when the view brings other bricks or levels).
function want(p, keep) {
  const store = state.store;
  let ready = true, key = 0x811c9dc5;
  for (const { rec, lv } of plan(p)) {
    const e = store.request(rec, lv);
    keep.add(lv.file);
    if (e.state === 'loading') ready = false;
    key = Math.imul(key ^ (rec.id * 8 + lv.level), 16777619) >>> 0;
  }
  return { ready, key };
}

function estimate(p) {
  let b = 0;
  for (const { rec, lv } of plan(p)) if (!state.store.entries.has(lv.file)) b += levelBytes(lv, rec.kind);
  return b;
}

/// Puts frame position `p` on screen (its entries are all settled): one geometry per draw group
/// (groupKey), the batch's own arrays when the group was decoded as one batch.
function show(p, key) {
  group.clear();
  const old = state.shownGeometries;
  state.shownGeometries = [];
  state.shownKey = key;
  state.shownFiles = new Set();
  const store = state.store;
  const pl = plan(p);
  const levels = new Map();
  const groups = new Map();  // group key -> {kind, box, parts}
  let tris = 0, loadMs = 0, decodeMs = 0, bytes = 0;
  for (const { rec, lv } of pl) {
    const e = store.get(lv.file);
    if (!e || e.state !== 'ready') continue;
    const k = groupKey(rec, opts.group);
    let g = groups.get(k);
    if (!g) groups.set(k, g = { kind: rec.kind, box: new THREE.Box3(), parts: [] });
    g.parts.push({ batch: e.batch, c: e.c });
    g.box.union(rec.box);
    if (rec.kind === 'mesh') {
      tris += lv.triangles;
      levels.set(lv.level, (levels.get(lv.level) ?? 0) + 1);
    }
    state.shownFiles.add(lv.file);
    loadMs = Math.max(loadMs, e.loadMs ?? 0);
    decodeMs += e.decodeMs ?? 0;
    bytes += lv.bytes;
  }
  const keepGeo = new Set();
  for (const g of groups.values()) {
    const { geometry, copied } = store.geometry(g.parts);
    if (g.kind === 'mesh' && !geometry.getAttribute('normal') && opts.normals === 'compute') geometry.computeVertexNormals();
    let obj;
    if (g.kind === 'mesh') {
      obj = new THREE.Mesh(geometry, geometry.getAttribute('normal') ? meshMaterial : flatMaterial);
    } else {
      pointMaterial ??= pointSprite(state.manifest.radius);
      obj = new THREE.Points(geometry, pointMaterial);
    }
    obj.frustumCulled = false;  // culled here, by the manifest's boxes
    obj.matrixAutoUpdate = false;
    obj.userData.box = g.box;
    group.add(obj);
    keepGeo.add(geometry);
    state.shownGeometries.push({ geometry, copied });
  }
  // Geometries of the previous frame not shown now: GPU buffers freed (a batch's own stays
  // cached on the CPU side for a later show; merged copies are dropped).
  for (const o of old) if (!keepGeo.has(o.geometry)) o.geometry.dispose();
  const now = performance.now();
  const t0 = state.requestedAt.get(p);
  if (t0 !== undefined) {
    state.lastLoad = { frame: state.manifest.frames[p].index, ms: now - t0, decodeMs, bytes, triangles: tris };
    state.requestedAt.delete(p);
  }
  state.levels = levels;
  state.drawn.bricks = pl.length;
  state.drawn.culled = pl.culled;
  state.drawn.groups = groups.size;
  state.shown = p;
  state.shownAt = now;
  state.dirty = true;
  state.fpsTimes.push(now);
  if (state.fpsTimes.length > 48) state.fpsTimes.shift();
  ui.scrub.value = String(p);
  ui.label.textContent = `frame ${state.manifest.frames[p].index} (${p + 1}/${state.manifest.frames.length})`;
}

/// Uploads the batches decoded since the last step (see `stage`).
function uploadArrived() {
  const store = state.store;
  if (store.arrived.length === 0) return;
  const batches = store.arrived.splice(0);
  if (!stage.on) return;
  for (const batch of batches) {
    if (batch.live === 0) continue;  // evicted or flushed already
    const { geometry } = store.geometry(batch.chunks.map((c) => ({ batch, c })));
    const obj = new THREE.Mesh(geometry, stage.material);
    obj.frustumCulled = false;
    stage.scene.add(obj);
  }
  renderer.setRenderTarget(stage.target);
  renderer.render(stage.scene, camera);
  renderer.setRenderTarget(null);
  stage.scene.clear();
  state.staged = (state.staged ?? 0) + batches.length;
}

/// One step of the loop: choose the target, load, swap when ready, prefetch, draw.
function update(now) {
  const m = state.manifest, n = m.frames.length;
  if (state.playing && state.shown === state.target && now - state.lastAdvance >= 1000 / state.fps) {
    const next = state.target + 1;
    if (next < n || opts.loop) { seek(next); state.due = true; }
    else pause();
    state.lastAdvance = now;
  }
  const keep = new Set(state.shownFiles);
  const t = want(state.target, keep);
  uploadArrived();
  if (state.due) {  // a playback step: its frame should be decoded (prefetched) by now
    state.due = false;
    if (!t.ready) { state.stalls++; state.stalled = true; }
  }
  if (t.ready && (state.shown !== state.target || t.key !== state.shownKey)) {
    show(state.target, t.key);
    if (state.stalled) { state.stalled = false; state.lastAdvance = now; }  // a full period after a wait
  }
  // Prefetch ring: the next frames, in order, while their estimated size fits the cap.
  let budget = state.store.cap - state.store.bytes;
  for (let k = 1; k <= Math.min(opts.ring, n - 1); ++k) {
    const p = opts.loop ? (state.target + k) % n : state.target + k;
    if (p >= n) break;
    const need = estimate(p);
    if (need > budget) break;
    budget -= need;
    want(p, keep);
  }
  state.store.evict(keep);
  // The frame on screen follows the camera: bricks outside the view are not drawn.
  camera.updateMatrixWorld();
  projView.multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse);
  frustum.setFromProjectionMatrix(projView);
  let culled = 0;
  for (const obj of group.children) {
    const v = frustum.intersectsBox(obj.userData.box);
    if (v !== obj.visible) { obj.visible = v; state.dirty = true; }
    culled += !v;
  }
  state.drawn.hidden = culled;
  if (state.dirty) {  // render on demand: software GL would spend every core redrawing
    state.dirty = false;
    renderer.render(scene, camera);
    state.drawn.triangles = renderer.info.render.triangles;
    state.drawn.points = renderer.info.render.points;
    state.drawn.calls = renderer.info.render.calls;
    state.renders++;
  }
  if (now - state.overlayAt > 1000 || state.shown !== state.overlayShown) {  // each change re-composites
    state.overlayAt = now;
    state.overlayShown = state.shown;
    drawOverlay();
  }
}

function drawOverlay() {
  const m = state.manifest, s = state.store.stats, f = m.frames[Math.max(state.shown, 0)];
  const ts = state.fpsTimes;
  const fps = ts.length > 1 ? (1000 * (ts.length - 1)) / (ts[ts.length - 1] - ts[0]) : 0;
  const ll = state.lastLoad;
  const mbps = s.busyMs > 0 ? s.fetchBytes / 1e6 / (s.busyMs / 1000) : 0;
  const tps = s.decodeBusyMs > 0 ? s.decodeTriangles / (s.decodeBusyMs / 1000) : 0;
  const lv = [...state.levels.entries()].sort((a, b) => a[0] - b[0]).map(([l, c]) => `L${l}×${c}`).join(' ');
  overlay.textContent = [
    `frame ${f.index}  (${state.shown + 1}/${m.frames.length})${state.playing ? '  ▶' : ''}`,
    `triangles ${state.drawn.triangles.toLocaleString()}  of ${f.triangles.toLocaleString()}` +
      (state.drawn.points ? `   points ${state.drawn.points.toLocaleString()}` : ''),
    `bricks ${state.drawn.bricks} drawn in ${state.drawn.groups ?? 0} groups, ${state.drawn.culled} culled   ${lv}`,
    ll ? `last wait ${ll.ms.toFixed(0)} ms for frame ${ll.frame} (${(ll.bytes / 1e6).toFixed(2)} MB)` : 'last wait –',
    `decode ${(tps / 1e6).toFixed(2)} M tri/s (${opts.workers} workers), ${mbps.toFixed(1)} MB/s of chunks loaded, ${s.decoded} chunks`,
    `fps ${fps.toFixed(1)} / ${state.fps}   stalls ${state.stalls}   memory ${(state.store.bytes / 1e6).toFixed(0)} / ${opts.memMB} MB` +
      (opts.antialias ? '' : '   no MSAA') +
      (s.errors ? `   errors ${s.errors}` : ''),
  ].join('\n');
}

function play() { state.playing = true; state.lastAdvance = performance.now(); ui.play.textContent = '❚❚'; }
function pause() { state.playing = false; ui.play.textContent = '▶'; }
function seek(p) {
  const n = state.manifest.frames.length;
  state.target = ((p % n) + n) % n;
  state.requestedAt.clear();
  if (state.target !== state.shown) state.requestedAt.set(state.target, performance.now());
}

/// Resolves once frame position `p` is on screen and drawn (for tests and benches).
function drawnFrame(p) {
  return new Promise((resolve) => {
    const check = () => (state.shown === p ? requestAnimationFrame(() => resolve(snapshot())) : requestAnimationFrame(check));
    check();
  });
}

function snapshot() {
  const m = state.manifest, f = m.frames[state.shown];
  return {
    position: state.shown, frame: f.index, manifestTriangles: f.triangles, manifestPoints: f.pointCount,
    drawnTriangles: state.drawn.triangles, drawnPoints: state.drawn.points, bricks: state.drawn.bricks,
    culled: state.drawn.culled, groups: state.drawn.groups, calls: state.drawn.calls, levels: Object.fromEntries(state.levels), lastLoad: state.lastLoad,
    stalls: state.stalls, store: { ...state.store.stats, bytes: state.store.bytes },
  };
}

/// Pixel statistics of a fresh render: fraction of pixels differing from the background.
function pixelStats() {
  renderer.render(scene, camera);
  const gl = renderer.getContext();
  const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
  const px = new Uint8Array(w * h * 4);
  gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
  let lit = 0, sum = 0, sum2 = 0;
  for (let i = 0; i < px.length; i += 4) {
    const d = Math.abs(px[i] - 0x1d) + Math.abs(px[i + 1] - 0x21) + Math.abs(px[i + 2] - 0x27);
    if (d > 12) lit++;
    const y = 0.299 * px[i] + 0.587 * px[i + 1] + 0.114 * px[i + 2];
    sum += y; sum2 += y * y;
  }
  const n = w * h, mean = sum / n;
  return { width: w, height: h, litFraction: lit / n, mean, stddev: Math.sqrt(Math.max(0, sum2 / n - mean * mean)) };
}

function loop(now) {
  try { update(now); } catch (err) { state.errors.push(String(err?.message ?? err)); console.error(err); }
  requestAnimationFrame(loop);
}

async function main() {
  resize();
  const base = new URL(opts.cache, location.href).href;
  const manifest = await loadManifest(base);
  if (manifest.frames.length === 0) throw new Error('the cache has no complete frame');
  state.manifest = manifest;
  state.fps = opts.fps ?? manifest.fps ?? 24;
  ui.fps.value = String(state.fps);
  const decoder = new URL('node_modules/three/examples/jsm/libs/draco/', import.meta.url).href;
  state.store = new ChunkStore(manifest.base, decoder, opts.workers, opts.memMB * 1e6, opts.group);
  state.store.cacheMode = opts.httpCache;
  state.store.batchFetch = opts.batchFetch;
  fitCamera(manifest.box, manifest.upAxis);
  ui.scrub.max = String(manifest.frames.length - 1);
  ui.play.onclick = () => (state.playing ? pause() : play());
  ui.prev.onclick = () => { pause(); seek(state.target - 1); };
  ui.next.onclick = () => { pause(); seek(state.target + 1); };
  ui.scrub.oninput = () => seek(+ui.scrub.value);
  ui.fps.onchange = () => { state.fps = Math.max(1, +ui.fps.value || 24); };
  window.addEventListener('keydown', (e) => {
    if (e.target === ui.fps) return;
    if (e.key === ' ') { e.preventDefault(); ui.play.onclick(); }
    else if (e.key === 'ArrowLeft') ui.prev.onclick();
    else if (e.key === 'ArrowRight') ui.next.onclick();
  });
  state.ready = true;
  if (opts.autoplay) play();
  requestAnimationFrame(loop);
}

window.surfstream = {
  state, opts,
  get manifest() { return state.manifest; },
  seek: (p) => { pause(); seek(p); return drawnFrame(state.target); },
  seekFrame: (index) => {
    const p = state.manifest.frames.findIndex((f) => f.index === index);
    if (p < 0) throw new Error(`no frame ${index}`);
    return window.surfstream.seek(p);
  },
  play, pause, snapshot, pixelStats,
  /// Draws the frame on screen `n` times, each finished (a 1-pixel readback); returns ms per draw.
  redraw: (n = 1) => {
    const gl = renderer.getContext(), px = new Uint8Array(4);
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
    const t0 = performance.now();
    for (let k = 0; k < n; ++k) { renderer.render(scene, camera); gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px); }
    return (performance.now() - t0) / n;
  },
  /// Drops every decoded chunk and the frame on screen (benches: the next seek loads cold).
  flush: () => {
    group.clear();
    for (const o of state.shownGeometries) o.geometry.dispose();
    state.shownGeometries = [];
    state.store.clear();
    state.shown = -1;
    state.shownKey = -1;
    state.shownFiles = new Set();
    state.dirty = true;
  },
  fps: () => { const ts = state.fpsTimes; return ts.length > 1 ? (1000 * (ts.length - 1)) / (ts[ts.length - 1] - ts[0]) : 0; },
};

main().catch((err) => {
  state.error = String(err?.message ?? err);
  overlay.textContent = `surfstream player: ${state.error}`;
  console.error(err);
});

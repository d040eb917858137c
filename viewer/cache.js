// cache.js — the surfstream chunk cache seen from the browser: the manifest (io/manifest.h),
// per brick its levels of detail, a level choice by projected size, and a memory-capped store of
// decoded chunks (draco_worker.js: chunks fetched and decoded in batches, one message and one set
// of arrays per batch) that the player's prefetch ring fills; bricks merged into few geometries.
import * as THREE from 'three';

/// Reads `base`/manifest.json; returns the frames with their chunk records (meshes and spray
/// points; unknown arrays are ignored) and the scene bounds.
export async function loadManifest(base) {
  if (!base.endsWith('/')) base += '/';
  const res = await fetch(base + 'manifest.json', { cache: 'no-cache' });
  if (!res.ok) throw new Error(`${base}manifest.json: HTTP ${res.status}`);
  return parseManifest(await res.json(), base);
}

/// The player's view of a parsed manifest.json (see loadManifest).
export function parseManifest(json, base = '') {
  if (json.format !== 'surfstream-mesh-cache') throw new Error('not a surfstream mesh cache');
  if (typeof json.version !== 'number' || json.version < 1)
    throw new Error(`unsupported manifest version ${json.version}`);
  const dx = json.lattice?.cell_size ?? 1;
  const box = new THREE.Box3();
  const frames = [];
  for (const f of json.frames ?? []) {
    if (!f.complete) continue;  // a frame still being written
    const chunks = (f.chunks ?? []).map((c, i) => brickRecord(c, 'mesh', dx, i, f.index));
    const points = (f.points ?? []).map((c, i) => brickRecord(c, 'points', dx, chunks.length + i, f.index));
    for (const c of chunks) box.union(c.box);
    for (const c of points) box.union(c.box);
    const regions = regionRecords(f.lod_regions, chunks, dx, chunks.length + points.length, f.index);
    frames.push({
      index: f.index,
      chunks,
      points,
      regions,
      triangles: chunks.reduce((s, c) => s + c.levels[0].triangles, 0),
      pointCount: points.reduce((s, c) => s + c.levels[0].vertices, 0),
    });
  }
  frames.sort((a, b) => a.index - b.index);
  const radius = Number(json.parameters?.particle_radius ?? json.parameters?.radius ?? 0) || dx;
  return { base, json, frames, box, dx, radius, fps: json.fps ?? null, upAxis: json.up_axis ?? null };
}

/// One brick's record: its bounding box and its levels, level 0 first. Level 0 is the chunk
/// itself; coarser levels come from its "lod" array (`reconstruct --lod N`, docs/player.md):
/// {level, file, vertices, triangles, bytes, bbox, xxh64, error_dx}, error_dx the measured
/// Hausdorff distance to level 0 in cells. Levels weld with any level of the neighbours, so
/// each brick picks its own. Errors here are in world units.
function brickRecord(c, kind, dx, id, frame) {
  const [lo, hi] = c.bbox;
  const levels = [{ level: 0, file: c.file, vertices: c.vertices ?? c.points ?? 0,
                    triangles: c.triangles ?? 0, bytes: c.bytes ?? 0, error: 0 }];
  for (const l of (Array.isArray(c.lod) ? c.lod : [])) {
    if (typeof l?.file !== 'string' || !(l.level > 0)) continue;  // unknown shapes: ignored
    levels.push({ level: l.level, file: l.file, vertices: l.vertices ?? 0,
                  triangles: l.triangles ?? 0, bytes: l.bytes ?? 0,
                  error: (Number(l.error_dx) || 0) * dx });
  }
  levels.sort((a, b) => a.level - b.level);
  return { id, kind, frame, brick: Array.isArray(c.brick) ? c.brick : [0, 0, 0], box: new THREE.Box3(new THREE.Vector3(...lo), new THREE.Vector3(...hi)), levels };
}

/// A frame's merged regions (`reconstruct --lod N --lod-region R`: "lod_regions", docs/player.md):
/// [{region, bricks: R, lod: [{level, file, ...}]}], region r covering bricks r·R .. r·R+R−1 per
/// axis. Each becomes a record like a brick's whose level 0 stands for its bricks' own chunks
/// (`members`, which get `region` set) and whose levels k ≥ 1 are the merged chunks; its box is
/// the union of its bricks' boxes. Regions without a file of their own at level 1 are ignored.
function regionRecords(list, chunks, dx, firstId, frame) {
  if (!Array.isArray(list) || list.length === 0) return [];
  const byKey = new Map();
  let id = firstId;
  for (const r of list) {
    const R = Number(r?.bricks);
    if (!Array.isArray(r?.region) || !(R >= 1) || !Array.isArray(r.lod)) continue;
    const levels = [{ level: 0, file: null, vertices: 0, triangles: 0, bytes: 0, error: 0 }];
    for (const l of r.lod) {
      if (typeof l?.file !== 'string' || !(l.level > 0)) continue;
      levels.push({ level: l.level, file: l.file, vertices: l.vertices ?? 0, triangles: l.triangles ?? 0,
                    bytes: l.bytes ?? 0, error: (Number(l.error_dx) || 0) * dx });
    }
    if (levels.length < 2) continue;
    levels.sort((a, b) => a.level - b.level);
    byKey.set(`${R}:${r.region.join(',')}`, { id: id++, kind: 'mesh', frame, region: r.region, R,
      brick: r.region.map((v) => v * R), box: new THREE.Box3(), levels, members: [] });
  }
  const sizes = [...new Set([...byKey.values()].map((g) => g.R))];
  for (const c of chunks)
    for (const R of sizes) {
      const g = byKey.get(`${R}:${c.brick.map((v) => Math.floor(v / R)).join(',')}`);
      if (!g) continue;
      g.members.push(c);
      g.box.union(c.box);
      g.levels[0].vertices += c.levels[0].vertices;
      g.levels[0].triangles += c.levels[0].triangles;
      g.levels[0].bytes += c.levels[0].bytes;
      c.region = g;
      break;
    }
  return [...byKey.values()].filter((g) => g.members.length > 0);
}

/// The level (index into rec.levels) to draw for a brick: `forced` when given (clamped), else the
/// coarsest whose error projects to at most `maxErrorPx` pixels at the brick's point nearest to
/// the camera (a perspective camera; inside the box: level 0).
export function chooseLevel(rec, camera, viewportHeight, maxErrorPx, forced) {
  const n = rec.levels.length;
  if (n === 1) return 0;
  if (forced !== null && forced !== undefined) return Math.max(0, Math.min(n - 1, forced));
  const d = rec.box.distanceToPoint(camera.position);
  if (!(d > 0)) return 0;
  const pxPerUnit = viewportHeight / (2 * d * Math.tan(THREE.MathUtils.degToRad(camera.fov) / 2));
  let pick = 0;
  for (let i = 1; i < n; ++i) if (rec.levels[i].error * pxPerUnit <= maxErrorPx) pick = i;
  return pick;
}

/// Estimated bytes a decoded level holds (positions, normals, indices as the decoder returns them).
export function levelBytes(lv, kind) {
  return kind === 'points' ? lv.vertices * 12 : lv.vertices * 24 + lv.triangles * 12;
}

/// The draw group of a brick: bricks of one frame and kind within the same `size`³ block of
/// bricks are fetched and decoded as one batch and drawn as one geometry (culled by the union
/// of their boxes). size 1: one geometry per brick (as before batching).
export function groupKey(rec, size) {
  const [x, y, z] = rec.brick;
  const g = (v) => Math.floor(v / size);
  return `${rec.kind}:${rec.frame}:${g(x)},${g(y)},${g(z)}`;
}

/// One geometry's arrays for the decoded chunks `parts` ([{batch, c}], c a chunk record of its
/// batch: vStart, vCount, iStart, iCount, normals): the batch's own arrays when `parts` are
/// exactly that batch's chunks in order (no copy), else a merged copy with indices rebased.
/// Normals only when every part has them.
export function mergeChunks(parts) {
  if (parts.length === 0) return { positions: new Float32Array(0), normals: null, indices: null, copied: false };
  const b0 = parts[0].batch;
  const normals = parts.every((p) => p.c.normals);
  if (parts.length === b0.chunks.length && parts.every((p, k) => p.batch === b0 && p.c === b0.chunks[k]))
    return { positions: b0.positions, normals: normals ? b0.normals : null, indices: b0.indices, copied: false };
  let nv = 0, ni = 0;
  for (const { c } of parts) { nv += c.vCount; ni += c.iCount; }
  const positions = new Float32Array(nv * 3);
  const nrm = normals ? new Float32Array(nv * 3) : null;
  const indices = b0.indices ? new (nv <= 65536 ? Uint16Array : Uint32Array)(ni) : null;
  let v = 0, i = 0;
  for (const { batch, c } of parts) {
    positions.set(batch.positions.subarray(c.vStart * 3, (c.vStart + c.vCount) * 3), v * 3);
    if (nrm) nrm.set(batch.normals.subarray(c.vStart * 3, (c.vStart + c.vCount) * 3), v * 3);
    if (indices) {
      const src = batch.indices, d = v - c.vStart;
      for (let q = 0; q < c.iCount; ++q) indices[i + q] = src[c.iStart + q] + d;
    }
    v += c.vCount;
    i += c.iCount;
  }
  return { positions, normals: nrm, indices, copied: true };
}

/// Decoded chunks keyed by file, least recently used evicted beyond `capBytes` (entries in use by
/// the frame on screen or requested are pinned by the caller through `keep`). Requests made in
/// one task are batched by draw group (groupKey) and sent to the worker with the least queued.
export class ChunkStore {
  /// `decoder`: URL of three's libs/draco/ folder (draco_wasm_wrapper.js, draco_decoder.wasm).
  constructor(base, decoder, workers, capBytes, groupSize = 4) {
    this.base = base;
    this.cap = capBytes;
    this.groupSize = groupSize;
    this.entries = new Map();  // file -> {state, batch, c, bytes, used, kind, triangles, promise}
    this.bytes = 0;            // decoded bytes held (ready + estimated for pending)
    // decodeMs / fetchMs: summed per batch (queueing included); busyMs / decodeBusyMs: wall time
    // with any load / any decode in flight (throughput = amount / busy time).
    this.stats = { fetched: 0, fetchBytes: 0, decoded: 0, decodeTriangles: 0, decodePoints: 0,
                   errors: 0, decodeMs: 0, fetchMs: 0, busyMs: 0, decodeBusyMs: 0, batches: 0,
                   requests: 0 };  // HTTP requests for chunks (one per batch with `serve`'s @batch)
    this.inflight = { load: 0, loadSince: 0 };
    this.decodeUntil = 0;  // end of the decode interval union so far (page clock)
    this.tick = 0;
    this.pending = new Map();  // group key -> [{lv, e}] not yet sent
    this.jobs = new Map();     // batch id -> {items, worker, cost, resolve}
    this.nextId = 1;
    // Chunks are fetched past the HTTP cache ('no-store': the store above is the cache; each
    // response written to chromium's disk cache costs the network service CPU).
    this.cacheMode = 'no-store';
    this.batchFetch = true;  // try `serve`'s GET <cache>@batch (draco_worker.js); false: per chunk
    this.arrived = [];         // batches decoded since the caller last took them (GPU staging)
    const wrapperUrl = new URL('draco_wasm_wrapper.js', decoder).href;
    const workerUrl = new URL('draco_worker.js', import.meta.url).href;
    this.workers = [];
    const wasm = fetch(new URL('draco_decoder.wasm', decoder).href).then((r) => {
      if (!r.ok) throw new Error(`draco_decoder.wasm: HTTP ${r.status}`);
      return r.arrayBuffer();
    });
    for (let k = 0; k < workers; ++k) {
      const w = new Worker(workerUrl);
      w.queued = 0;
      w.onmessage = (ev) => this.#done(ev.data);
      w.onerror = (ev) => console.error('surfstream player: decoder worker:', ev.message);
      this.workers.push(w);
    }
    this.started = wasm.then((bin) => {
      for (const w of this.workers) w.postMessage({ type: 'init', wrapperUrl, wasmBinary: bin.slice(0) });
    });
  }

  get(file) {
    const e = this.entries.get(file);
    if (e) e.used = ++this.tick;
    return e;
  }

  /// Starts loading level `lv` of brick record `rec` unless held; returns the entry.
  request(rec, lv) {
    let e = this.get(lv.file);
    if (e) return e;
    e = { state: 'loading', batch: null, c: null, bytes: levelBytes(lv, rec.kind), used: ++this.tick,
          kind: rec.kind, triangles: lv.triangles, t0: performance.now() };
    e.promise = new Promise((resolve) => { e.settle = resolve; });
    this.entries.set(lv.file, e);
    this.bytes += e.bytes;
    const key = groupKey(rec, this.groupSize);
    if (this.pending.size === 0) queueMicrotask(() => this.#dispatch());
    if (!this.pending.has(key)) this.pending.set(key, []);
    this.pending.get(key).push({ lv, e, kind: rec.kind });
    return e;
  }

  /// Sends the pending requests, one batch per draw group, in request order.
  #dispatch() {
    const groups = [...this.pending.values()];
    this.pending.clear();
    for (const items of groups) {
      const id = this.nextId++;
      // Cost: triangles plus a fixed per-chunk overhead (fetch, decoder setup).
      const cost = items.reduce((s, it) => s + it.lv.triangles + it.lv.vertices + 2000, 0);
      const w = this.workers.reduce((a, b) => (b.queued < a.queued ? b : a));
      w.queued += cost;
      this.jobs.set(id, { items, worker: w, cost });
      if (this.inflight.load++ === 0) this.inflight.loadSince = performance.now();
      const msg = { type: 'batch', id, base: this.base, kind: items[0].kind, cacheMode: this.cacheMode, batch: this.batchFetch,
                    items: items.map((it) => ({ file: it.lv.file, vertices: it.lv.vertices, triangles: it.lv.triangles })) };
      this.started.then(() => w.postMessage(msg), (err) => this.#done({ id, error: String(err?.message ?? err) }));
    }
  }

  #done(r) {
    const job = this.jobs.get(r.id);
    if (!job) return;
    this.jobs.delete(r.id);
    job.worker.queued -= job.cost;
    const now = performance.now();
    if (--this.inflight.load === 0) this.stats.busyMs += now - this.inflight.loadSince;
    this.stats.batches++;
    if (!r.error) {
      // Decode interval on the page's clock; busy time is the union of the workers' intervals.
      const t0 = r.decodeStart - performance.timeOrigin, t1 = r.decodeEnd - performance.timeOrigin;
      this.stats.decodeBusyMs += Math.max(0, t1 - Math.max(t0, this.decodeUntil));
      this.decodeUntil = Math.max(this.decodeUntil, t1);
      this.stats.decodeMs += t1 - t0;
      this.stats.fetchMs += r.fetchMs;
      this.stats.fetchBytes += r.fetchBytes;
      this.stats.requests += r.requests ?? 0;
    }
    const byFile = new Map((r.chunks ?? []).map((c) => [c.file, c]));
    const batch = r.error ? null : { positions: r.positions, normals: r.normals, indices: r.indices,
                                      chunks: r.chunks.filter((c) => !c.error), live: 0, geometry: null };
    if (batch && batch.chunks.length) this.arrived.push(batch);
    for (const { lv, e } of job.items) {
      const c = byFile.get(lv.file);
      const err = r.error ?? c?.error ?? (c ? null : `${lv.file}: not decoded`);
      e.loadMs = now - e.t0;
      if (err) {
        e.state = 'error';
        e.error = err;
        this.stats.errors++;
        console.error('surfstream player:', err);
      } else {
        this.stats.fetched++;
        this.stats.decoded++;
        if (e.kind === 'mesh') this.stats.decodeTriangles += c.iCount / 3;
        else this.stats.decodePoints += c.vCount;
        e.decodeMs = (r.decodeEnd - r.decodeStart) * (c.vCount / Math.max(1, r.positions.length / 3));
        if (this.entries.get(lv.file) === e) {
          e.batch = batch;
          e.c = c;
          batch.live++;
          e.state = 'ready';
        }
      }
      e.settle(e);
    }
  }

  /// The BufferGeometry of decoded parts (mergeChunks; the batch's own, cached, when they are
  /// exactly one batch). `copied`: the geometry is the caller's to dispose.
  geometry(parts) {
    const m = mergeChunks(parts);
    if (!m.copied && parts[0].batch.geometry) return { geometry: parts[0].batch.geometry, copied: false };
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.BufferAttribute(m.positions, 3));
    if (m.normals) g.setAttribute('normal', new THREE.BufferAttribute(m.normals, 3));
    if (m.indices) g.setIndex(new THREE.BufferAttribute(m.indices, 1));
    if (!m.copied) parts[0].batch.geometry = g;
    return { geometry: g, copied: m.copied };
  }

  #drop(f, e) {
    this.entries.delete(f);
    this.bytes -= e.bytes;
    if (e.batch && --e.batch.live === 0) { e.batch.geometry?.dispose(); e.batch.geometry = null; }
  }

  /// Frees least recently used entries not in `keep` (a Set of files) until under the cap.
  evict(keep) {
    if (this.bytes <= this.cap) return;
    const order = [...this.entries.entries()].filter(([f, e]) => !keep.has(f) && e.state !== 'loading')
      .sort((a, b) => a[1].used - b[1].used);
    for (const [f, e] of order) {
      if (this.bytes <= this.cap) break;
      this.#drop(f, e);
    }
  }

  /// Drops every settled entry (benches: the next request loads cold); loading ones stay.
  clear() {
    for (const [f, e] of [...this.entries.entries()]) if (e.state !== 'loading') this.#drop(f, e);
  }
}

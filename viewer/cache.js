// cache.js — the surfstream chunk cache seen from the browser: the manifest (io/manifest.h),
// per brick its levels of detail, a level choice by projected size, and a memory-capped store of
// decoded chunks (fetch + DRACOLoader's worker pool) that the player's prefetch ring fills.
import * as THREE from 'three';
import { DRACOLoader } from 'three/addons/loaders/DRACOLoader.js';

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
    const chunks = (f.chunks ?? []).map((c, i) => brickRecord(c, 'mesh', dx, i));
    const points = (f.points ?? []).map((c, i) => brickRecord(c, 'points', dx, chunks.length + i));
    for (const c of chunks) box.union(c.box);
    for (const c of points) box.union(c.box);
    frames.push({
      index: f.index,
      chunks,
      points,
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
function brickRecord(c, kind, dx, id) {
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
  return { id, kind, brick: c.brick, box: new THREE.Box3(new THREE.Vector3(...lo), new THREE.Vector3(...hi)), levels };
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

/// Decoded chunks keyed by file, least recently used evicted beyond `capBytes` (entries in use by
/// the frame on screen or requested are pinned by the caller through `keep`).
export class ChunkStore {
  constructor(base, decoderPath, workers, capBytes) {
    this.base = base;
    this.cap = capBytes;
    this.loader = new DRACOLoader().setDecoderPath(decoderPath).setWorkerLimit(workers);
    this.loader.preload();
    this.entries = new Map();  // file -> {state, geometry, bytes, promise, used, kind}
    this.bytes = 0;            // decoded bytes held (ready + estimated for pending)
    // decodeMs / fetchMs: summed per chunk (queueing included); busyMs / decodeBusyMs: wall time
    // with any load / any decode in flight (throughput = amount / busy time).
    this.stats = { fetched: 0, fetchBytes: 0, decoded: 0, decodeTriangles: 0, decodePoints: 0,
                   errors: 0, decodeMs: 0, fetchMs: 0, busyMs: 0, decodeBusyMs: 0 };
    this.inflight = { load: 0, decode: 0, loadSince: 0, decodeSince: 0 };
    this.tick = 0;
  }

  get(file) {
    const e = this.entries.get(file);
    if (e) e.used = ++this.tick;
    return e;
  }

  /// Starts loading `lv` of a record unless held; returns the entry.
  request(lv, kind) {
    let e = this.get(lv.file);
    if (e) return e;
    e = { state: 'loading', geometry: null, bytes: levelBytes(lv, kind), used: ++this.tick, kind,
          triangles: lv.triangles, t0: performance.now() };
    this.entries.set(lv.file, e);
    this.bytes += e.bytes;
    e.promise = this.#load(lv.file, e);
    return e;
  }

  #begin(kind) {
    if (this.inflight[kind]++ === 0) this.inflight[kind + 'Since'] = performance.now();
  }

  #end(kind, stat) {
    if (--this.inflight[kind] === 0) this.stats[stat] += performance.now() - this.inflight[kind + 'Since'];
  }

  async #load(file, e) {
    this.#begin('load');
    try {
      const t0 = performance.now();
      const res = await fetch(this.base + file);
      if (!res.ok) throw new Error(`${file}: HTTP ${res.status}`);
      const buf = await res.arrayBuffer();
      const t1 = performance.now();
      this.stats.fetched++;
      this.stats.fetchBytes += buf.byteLength;
      this.stats.fetchMs += t1 - t0;
      this.#begin('decode');
      const geometry = await new Promise((resolve, reject) =>
        this.loader.decodeDracoFile(buf, resolve, null, null, THREE.LinearSRGBColorSpace, reject))
        .finally(() => this.#end('decode', 'decodeBusyMs'));
      const t2 = performance.now();
      e.decodeMs = t2 - t1;
      e.loadMs = t2 - t0;
      this.stats.decoded++;
      this.stats.decodeMs += t2 - t1;
      if (geometry.index) {
        this.stats.decodeTriangles += geometry.index.count / 3;
        if (!geometry.getAttribute('normal')) geometry.computeVertexNormals();
      } else {
        this.stats.decodePoints += geometry.getAttribute('position')?.count ?? 0;
      }
      if (!this.entries.has(file) || this.entries.get(file) !== e) { geometry.dispose(); return e; }
      e.geometry = geometry;
      e.state = 'ready';
    } catch (err) {
      e.state = 'error';
      e.error = String(err?.message ?? err);
      this.stats.errors++;
      console.error('surfstream player:', e.error);
    } finally {
      this.#end('load', 'busyMs');
    }
    return e;
  }

  /// Frees least recently used entries not in `keep` (a Set of files) until under the cap.
  evict(keep) {
    if (this.bytes <= this.cap) return;
    const order = [...this.entries.entries()].filter(([f, e]) => !keep.has(f) && e.state !== 'loading')
      .sort((a, b) => a[1].used - b[1].used);
    for (const [f, e] of order) {
      if (this.bytes <= this.cap) break;
      this.entries.delete(f);
      this.bytes -= e.bytes;
      e.geometry?.dispose();
    }
  }
}

// draco_worker.js — the player's decoder worker (classic worker; cache.js starts `workers` of
// them): a batch message names several chunk files of one kind with their manifest counts; the
// worker fetches them (in parallel, keep-alive), decodes each with the Draco decoder (wasm from
// the `three` package) straight into one set of preallocated typed arrays for the whole batch
// (positions, normals when a chunk has them, indices rebased to the batch: 16-bit when the batch
// has at most 65536 vertices) and posts them back in
// one message (transferred). One round trip per batch instead of per chunk; no per-chunk arrays.
/* global DracoDecoderModule */
let draco = null;
let ready = null;
let chain = Promise.resolve();  // decodes run one after another; fetches overlap them

self.onmessage = (e) => {
  const m = e.data;
  if (m.type === 'init') {
    importScripts(m.wrapperUrl);
    ready = new Promise((resolve) => {
      DracoDecoderModule({ wasmBinary: m.wasmBinary, onModuleLoaded: (d) => { draco = d; resolve(); } });
    });
    return;
  }
  if (m.type === 'batch') {
    const t0 = now();
    const requests = { n: 0 };
    const bodies = fetchBodies(m, requests);
    // Each chunk is decoded as soon as it and the chunks before it have arrived (in order), while
    // the rest are still in flight; batches decode one after another.
    const job = chain.then(() => ready).then(() => decodeBatch(m.kind, m.items, bodies)).then((out) => {
      out.fetchMs = out.firstBody - t0;
      out.decodeEnd = now();
      out.decodeStart = out.decodeEnd - out.decodeMs;
      out.id = m.id;
      out.requests = requests.n;
      const transfer = [out.positions.buffer];
      if (out.normals) transfer.push(out.normals.buffer);
      if (out.indices) transfer.push(out.indices.buffer);
      self.postMessage(out, transfer);
    }).catch((err) => self.postMessage({ id: m.id, error: String(err?.message ?? err) }));
    chain = job;
  }
};

// `surfstream serve` answers GET <cache>@batch?f=A&f=B… with the files concatenated (sizes in
// X-Surfstream-Sizes): one request per batch instead of one per chunk (each request costs the
// browser's network service and this worker more CPU than decoding a small chunk). Another
// server answers 404 or without the header: then (remembered) one fetch per chunk.
let batchEndpoint = null;  // null: untried; true / false once known
const kBatchQuery = 6000;  // characters of query per request (the server's URI limit is 8192)

/// Promises aligned with m.items: {b: Int8Array} or {err}.
function fetchBodies(m, requests) {
  const single = (it) => (requests.n++, fetch(m.base + it.file, { cache: m.cacheMode }).then(async (res) => {
    if (!res.ok) throw new Error(`${it.file}: HTTP ${res.status}`);
    return new Int8Array(await res.arrayBuffer());
  }).then((b) => ({ b }), (err) => ({ err: String(err?.message ?? err) })));
  // Start every fetch at once: the network stack pipelines them over its connections.
  if (batchEndpoint === false || m.batch === false) return m.items.map(single);
  const out = [];
  for (let k = 0; k < m.items.length;) {
    const part = [];
    let len = 0;
    while (k < m.items.length && part.length < 256 && (part.length === 0 || len < kBatchQuery)) {
      const it = m.items[k++];
      part.push(it);
      len += encodeURIComponent(it.file).length + 3;
    }
    const q = part.map((it) => 'f=' + encodeURIComponent(it.file)).join('&');
    requests.n++;
    const whole = fetch(`${m.base}@batch?${q}`, { cache: m.cacheMode }).then(async (res) => {
      const sizes = res.headers.get('X-Surfstream-Sizes');
      if (!res.ok || sizes === null) {
        // Not `surfstream serve`: no batches from now on. serve's own refusals (a missing file,
        // too large, busy) fall back for this batch only.
        if (res.headers.get('X-Surfstream-Batch') === null && batchEndpoint !== true) batchEndpoint = false;
        return null;
      }
      const buf = await res.arrayBuffer(), n = sizes.split(',').map(Number);
      if (n.length !== part.length || n.reduce((a, b) => a + b, 0) !== buf.byteLength) throw new Error('@batch: sizes differ from the body');
      batchEndpoint = true;
      let at = 0;
      return n.map((len) => { const b = new Int8Array(buf, at, len); at += len; return { b }; });
    }).catch(() => null);
    part.forEach((it, j) => out.push(whole.then((r) => {
      if (r) return r[j];
      return single(it);  // fallback: this chunk on its own (reports its own HTTP status)
    })));
  }
  return out;
}

/// Absolute time (ms since the epoch, fractional): comparable across the page and its workers.
function now() { return performance.timeOrigin + performance.now(); }

/// Decodes the chunks `bodies` (promises aligned with `items`) into one set of arrays, sized by
/// the manifest's counts (grown if a chunk holds more). Per chunk: its vertex and index ranges.
async function decodeBatch(kind, items, bodies) {
  let nv = 0, ni = 0;
  for (const it of items) { nv += it.vertices; ni += 3 * it.triangles; }
  let positions = new Float32Array(nv * 3);
  let normals = null;
  // 16-bit indices when the batch's vertices allow (half the bytes to upload and for the GPU to
  // read; the usual case at the player's default draw groups of 2³ bricks), else 32-bit.
  let indices = kind === 'mesh' ? new (nv <= 65536 ? Uint16Array : Uint32Array)(ni) : null;
  let fetchBytes = 0;
  const chunks = [];
  let v = 0, i = 0;
  let decodeMs = 0, firstBody = 0;
  const decoder = new draco.Decoder();
  try {
    for (let k = 0; k < items.length; ++k) {
      const g = await bodies[k];
      const td = now();
      if (k === 0) firstBody = td;
      if (g.err) { chunks.push({ file: items[k].file, error: g.err }); continue; }
      fetchBytes += g.b.byteLength;
      const type = decoder.GetEncodedGeometryType(g.b);
      const geo = type === draco.TRIANGULAR_MESH ? new draco.Mesh() : new draco.PointCloud();
      // The encoded bytes copied into the wasm heap with one set() (the wrapper's own copy of an
      // array argument is an element-by-element loop); the binding takes the pointer as is.
      const enc = draco._malloc(g.b.byteLength);
      draco.HEAP8.set(g.b, enc);
      try {
        const st = type === draco.TRIANGULAR_MESH ? decoder.DecodeArrayToMesh(enc, g.b.byteLength, geo)
                                                  : decoder.DecodeArrayToPointCloud(enc, g.b.byteLength, geo);
        if (!st.ok() || geo.ptr === 0) throw new Error(`${items[k].file}: Draco: ${st.error_msg()}`);
        const cv = geo.num_points();
        const ct = type === draco.TRIANGULAR_MESH ? geo.num_faces() : 0;
        if (indices === null && ct > 0) throw new Error(`${items[k].file}: a mesh in a point batch`);
        if ((v + cv) * 3 > positions.length) positions = grow(positions, (v + cv) * 3);
        if (normals && (v + cv) * 3 > normals.length) normals = grow(normals, (v + cv) * 3);
        if (indices && i + 3 * ct > indices.length) indices = grow(indices, i + 3 * ct);
        if (indices instanceof Uint16Array && v + cv > 65536) indices = Uint32Array.from(indices);  // counts beyond the manifest's
        readFloats(decoder, geo, draco.POSITION, cv, positions, v * 3);
        const hasNormals = decoder.GetAttributeId(geo, draco.NORMAL) >= 0;
        if (hasNormals) {
          normals ??= new Float32Array(positions.length);
          readFloats(decoder, geo, draco.NORMAL, cv, normals, v * 3);
        }
        if (indices) {
          const bytes = ct * 12, ptr = draco._malloc(bytes);
          decoder.GetTrianglesUInt32Array(geo, bytes, ptr);
          const src = new Uint32Array(draco.HEAPF32.buffer, ptr, ct * 3);
          for (let q = 0; q < src.length; ++q) indices[i + q] = src[q] + v;
          draco._free(ptr);
        }
        chunks.push({ file: items[k].file, vStart: v, vCount: cv, iStart: i, iCount: 3 * ct, normals: hasNormals,
                      bytes: g.b.byteLength });
        v += cv;
        i += 3 * ct;
      } catch (err) {
        chunks.push({ file: items[k].file, error: String(err?.message ?? err) });
      } finally {
        draco._free(enc);
        draco.destroy(geo);
        decodeMs += now() - td;
      }
    }
  } finally {
    draco.destroy(decoder);
  }
  // Exact lengths (counts differing from the manifest's leave a tail otherwise).
  if (positions.length !== v * 3) positions = positions.slice(0, v * 3);
  if (normals && normals.length !== v * 3) normals = normals.slice(0, v * 3);
  if (indices && indices.length !== i) indices = indices.slice(0, i);
  return { kind, positions, normals, indices, chunks, fetchBytes, decodeMs, firstBody };
}

function grow(a, n) { const b = new a.constructor(Math.max(n, a.length * 2)); b.set(a); return b; }

/// Attribute `which` (draco.POSITION / NORMAL, 3 floats) of `geo` into dst at float offset `at`.
function readFloats(decoder, geo, which, count, dst, at) {
  const attr = decoder.GetAttribute(geo, decoder.GetAttributeId(geo, which));
  if (attr.num_components() !== 3) throw new Error('attribute with other than 3 components');
  const bytes = count * 12, ptr = draco._malloc(bytes);
  decoder.GetAttributeDataArrayForAllPoints(geo, attr, draco.DT_FLOAT32, bytes, ptr);
  dst.set(new Float32Array(draco.HEAPF32.buffer, ptr, count * 3), at);
  draco._free(ptr);
}

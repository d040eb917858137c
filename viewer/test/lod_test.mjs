// lod_test.mjs — node unit test of the player's manifest reading and level choice (no browser):
// level records from a chunk's "lod" array, errors in world units, the coarsest level whose
// error projects to <= the pixel bound, nearer bricks finer, forced levels clamped, unknown
// chunk kinds and malformed level records ignored. Exit 0 pass, 1 fail, 77 skip (no three).
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const viewer = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');
if (!fs.existsSync(path.join(viewer, 'node_modules/three/build/three.module.js'))) {
  console.log('SKIP player_lod: viewer/node_modules missing (npm ci --prefix viewer)');
  process.exit(77);
}
const THREE = await import('three');
const { parseManifest, chooseLevel, groupKey, mergeChunks } = await import('../cache.js');

let failed = 0;
const check = (c, what) => { console.log(`${c ? 'ok  ' : 'FAIL'} ${what}`); if (!c) failed++; };

const dx = 0.01;
const chunk = (i, lod) => ({ brick: [i, 0, 0], file: `frames/000000/b_${i}_0_0.drc`, vertices: 100,
  triangles: 196, bytes: 900, bbox: [[i * 0.64, 0, 0], [(i + 1) * 0.64, 0.64, 0.64]], xxh64: '0'.repeat(16), lod });
const levels = (i) => [
  { level: 2, file: `frames/000000/b_${i}_0_0.l2.drc`, vertices: 10, triangles: 16, bytes: 90, error_dx: 2.0 },
  { level: 1, file: `frames/000000/b_${i}_0_0.l1.drc`, vertices: 40, triangles: 60, bytes: 300, error_dx: 0.4 },
  { level: 3, triangles: 1 },  // no file: ignored
];
const json = {
  format: 'surfstream-mesh-cache', version: 2, fps: 24, up_axis: null, lattice: { cell_size: dx, anchor: [0, 0, 0] },
  parameters: { particle_radius: 0.02 },
  frames: [
    { index: 7, complete: true, chunks: [chunk(0, levels(0)), chunk(1)], points: [
      { brick: [0, 0, 0], file: 'frames/000007/p_0_0_0.drc', points: 5, bytes: 60, bbox: [[0, 0, 0], [0.1, 0.1, 0.1]] }],
      volumes: [{ file: 'frames/000007/v.bin' }], empty_bricks: [] },
    { index: 3, complete: true, chunks: [chunk(0)], empty_bricks: [] },
    { index: 9, complete: false, chunks: [chunk(0)], empty_bricks: [] },
  ],
};
const m = parseManifest(json, 'http://x/cache/');
check(m.frames.map((f) => f.index).join() === '3,7', 'complete frames only, sorted by index');
const f7 = m.frames[1];
check(f7.chunks.length === 2 && f7.points.length === 1, 'mesh and point chunks read, unknown kinds ignored');
check(f7.triangles === 392 && f7.pointCount === 5, 'frame totals are level 0 triangles and points');
const r = f7.chunks[0];
check(r.levels.map((l) => l.level).join() === '0,1,2', 'levels sorted 0,1,2; a record without a file ignored');
check(Math.abs(r.levels[1].error - 0.4 * dx) < 1e-12 && r.levels[0].error === 0, 'error_dx in world units');
check(f7.chunks[1].levels.length === 1, 'a chunk without lod has level 0 only');
check(m.radius === 0.02 && m.fps === 24, 'particle radius and fps from the manifest');

const cam = new THREE.PerspectiveCamera(40, 1.5, 0.01, 100);
const H = 640;
const pxPerUnitAt = (d) => H / (2 * d * Math.tan(THREE.MathUtils.degToRad(40) / 2));
const at = (d) => { cam.position.set(0.32, 0.32, 0.64 + d); cam.updateMatrixWorld(); return chooseLevel(r, cam, H, 1.0, null); };
// Level 1 (0.004 world units) projects to 1 px at d1, level 2 (0.02) at d2.
const d1 = 0.004 * H / (2 * Math.tan(THREE.MathUtils.degToRad(40) / 2)), d2 = 5 * d1;
check(at(d1 * 0.9) === 0 && at(d1 * 1.1) === 1, `level 1 from ${d1.toFixed(2)} world units away (1 px error)`);
check(at(d2 * 0.9) === 1 && at(d2 * 1.1) === 2, `level 2 from ${d2.toFixed(2)}`);
check(Math.abs(0.004 * pxPerUnitAt(d1) - 1) < 1e-9, 'projected error formula');
cam.position.set(0.3, 0.3, 0.3);
check(chooseLevel(r, cam, H, 1.0, null) === 0, 'camera inside the brick: level 0');
check(chooseLevel(r, cam, H, 1.0, 1) === 1 && chooseLevel(r, cam, H, 1.0, 9) === 2 &&
      chooseLevel(f7.chunks[1], cam, H, 1.0, 2) === 0, 'forced levels clamp to what a brick has');

// Draw groups: bricks of one frame and kind in the same size³ block (negative indices floor).
const rb = (brick, kind = 'mesh', frame = 7) => ({ brick, kind, frame });
check(groupKey(rb([0, 0, 0]), 4) === groupKey(rb([3, 3, 3]), 4) && groupKey(rb([-1, 0, 0]), 4) !== groupKey(rb([0, 0, 0]), 4) &&
      groupKey(rb([-4, 0, 0]), 4) === groupKey(rb([-1, 0, 0]), 4) && groupKey(rb([0, 0, 0], 'points'), 4) !== groupKey(rb([0, 0, 0]), 4) &&
      groupKey(rb([0, 0, 0], 'mesh', 8), 4) !== groupKey(rb([0, 0, 0]), 4) && groupKey(rb([1, 0, 0]), 1) !== groupKey(rb([0, 0, 0]), 1),
      'group keys: 4³ blocks of bricks per frame and kind (floored for negative bricks)');
// A batch as draco_worker.js returns it: two chunks, indices rebased to the batch.
const batch = {
  positions: new Float32Array([0, 0, 0, 1, 0, 0, 0, 1, 0, /* chunk 2 */ 5, 5, 5, 6, 5, 5, 5, 6, 5, 6, 6, 5]),
  normals: null,
  indices: new Uint32Array([0, 1, 2, /* chunk 2 */ 3, 4, 5, 4, 6, 5]),
  chunks: [{ vStart: 0, vCount: 3, iStart: 0, iCount: 3, normals: false },
           { vStart: 3, vCount: 4, iStart: 3, iCount: 6, normals: false }],
};
const whole = mergeChunks(batch.chunks.map((c) => ({ batch, c })));
check(!whole.copied && whole.positions === batch.positions && whole.indices === batch.indices && whole.normals === null,
      'a whole batch in order is drawn from its own arrays (no copy)');
const second = mergeChunks([{ batch, c: batch.chunks[1] }]);
check(second.copied && second.positions.length === 12 && second.positions[0] === 5 &&
      second.indices.join() === '0,1,2,1,3,2', 'a part of a batch is copied with indices rebased to 0');
const batch2 = { ...batch, normals: new Float32Array(21).fill(1), chunks: batch.chunks.map((c) => ({ ...c, normals: true })) };
const mixed = mergeChunks([{ batch: batch2, c: batch2.chunks[1] }, { batch, c: batch.chunks[0] }]);
check(mixed.copied && mixed.indices.join() === '0,1,2,1,3,2,4,5,6' && mixed.normals === null &&
      mixed.positions.slice(12).join() === '0,0,0,1,0,0,0,1,0',
      'chunks of two batches merge (reordered, rebased); normals only when every part has them');
const both = mergeChunks([{ batch: batch2, c: batch2.chunks[0] }, { batch: batch2, c: batch2.chunks[1] }]);
check(!both.copied && both.normals === batch2.normals, 'normals kept when every part has them');
let tri = 0;
for (const m of [whole, second, mixed]) for (const i of m.indices) tri = Math.max(tri, i < m.positions.length / 3 ? tri : Infinity);
check(tri !== Infinity, 'every merged index addresses a vertex of its geometry');
// Index width: 16-bit up to 65536 vertices (draco_worker.js does the same per batch), else 32.
const big = (n) => { const b = { positions: new Float32Array(3 * n), normals: null, indices: new Uint16Array([0, 1, n - 1]),
                                 chunks: [{ vStart: 0, vCount: n, iStart: 0, iCount: 3, normals: false }] };
                     return { batch: b, c: b.chunks[0] }; };
const wide = mergeChunks([big(35000), big(35000)]), narrow = mergeChunks([big(30000), big(30000)]);
check(second.indices instanceof Uint16Array && narrow.indices instanceof Uint16Array && wide.indices instanceof Uint32Array &&
      wide.indices.join() === '0,1,34999,35000,35001,69999' && narrow.indices.join() === '0,1,29999,30000,30001,59999',
      'merged indices are 16-bit up to 65536 vertices, else 32-bit, rebased either way');
// Merged regions (--lod-region): bricks 0..3 in regions of 2; region 0 has levels 1 and 2,
// region 1 one level; a malformed region and one holding no chunk are ignored.
{
  const rj = { ...json, frames: [{ index: 1, complete: true, empty_bricks: [],
    chunks: [0, 1, 2, 3].map((i) => chunk(i)),
    lod_regions: [
      { region: [0, 0, 0], bricks: 2, lod: [
        { level: 2, file: 'frames/000001/r_0_0_0.l2.drc', vertices: 20, triangles: 30, bytes: 100, error_dx: 1.5 },
        { level: 1, file: 'frames/000001/r_0_0_0.l1.drc', vertices: 50, triangles: 80, bytes: 300, error_dx: 0.3 }] },
      { region: [1, 0, 0], bricks: 2, lod: [{ level: 1, file: 'frames/000001/r_1_0_0.l1.drc', triangles: 90, error_dx: 0.2 }] },
      { region: [5, 0, 0], bricks: 2, lod: [{ level: 1, file: 'frames/000001/r_5_0_0.l1.drc', triangles: 9 }] },
      { region: 'x', bricks: 2, lod: [] }] }] };
  const fr = parseManifest(rj).frames[0];
  check(fr.regions.length === 2, 'regions read; malformed ones and those without chunks ignored');
  const g0 = fr.regions[0];
  check(g0.members.map((c) => c.brick[0]).join() === '0,1' && fr.chunks[2].region === fr.regions[1],
        'each chunk belongs to its region (floor(brick / R))');
  check(g0.levels.map((l) => l.level).join() === '0,1,2' && g0.levels[0].triangles === 392 && g0.levels[0].file === null,
        "a region's level 0 stands for its bricks (their triangles summed, no file of its own)");
  check(g0.box.min.x === 0 && Math.abs(g0.box.max.x - 1.28) < 1e-12, "a region's box is its bricks' union");
  check(Math.abs(g0.levels[1].error - 0.3 * dx) < 1e-12, 'region errors in world units');
  check(chooseLevel(g0, cam, H, 1.0, 5) === 2 && chooseLevel(fr.regions[1], cam, H, 1.0, 5) === 1,
        'a forced level is clamped per region');
  check(new Set(fr.regions.map((g) => g.id)).size === 2 && fr.regions.every((g) => g.id >= fr.chunks.length),
        'region ids are unique and apart from the chunks\'');
  check(fr.triangles === 4 * 196, 'frame totals stay level 0');
}
if (failed) { console.log(`FAIL player_lod: ${failed} check(s)`); process.exit(1); }
console.log('PASS player_lod');

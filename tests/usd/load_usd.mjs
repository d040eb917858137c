// Loads a .usdz or .usda with three.js's USDLoader (pinned in package-lock.json) in node and
// prints one line per mesh: "mesh NAME vertices V triangles T", then "total vertices V
// triangles T". Used by tests/cli/test_cli_lod_usd.cpp; exits 1 with a message on failure.
import { readFileSync } from 'node:fs';
import { USDLoader } from 'three/examples/jsm/loaders/USDLoader.js';

const file = process.argv[2];
try {
  const bytes = readFileSync(file);
  const input = file.endsWith('.usda') ? bytes.toString('utf8')
                                       : bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
  const group = new USDLoader().parse(input);
  let vertices = 0, triangles = 0;
  group.traverse((o) => {
    if (!o.isMesh) return;
    const g = o.geometry;
    const v = g.attributes.position.count;
    const t = g.index ? g.index.count / 3 : v / 3;
    console.log(`mesh ${o.name} vertices ${v} triangles ${t} normals ${g.attributes.normal ? g.attributes.normal.count : 0}`);
    vertices += v;
    triangles += t;
  });
  console.log(`total vertices ${vertices} triangles ${triangles}`);
} catch (e) {
  console.log(`FAIL ${e && e.stack ? e.stack : e}`);
  process.exit(1);
}

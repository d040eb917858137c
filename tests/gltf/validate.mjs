// validate.mjs — validates glTF/GLB files with the Khronos glTF-Validator (npm gltf-validator,
// pinned in package.json) and, since that validator cannot check KHR_draco_mesh_compression,
// decodes every Draco primitive of a GLB with Google's own decoder (npm draco3d, pinned): the
// extension's attribute ids must name POSITION / NORMAL / custom (_VELOCITY, ...) attributes of
// the bitstream, and the accessors' counts and the min/max of POSITION and custom attributes
// must equal what that decoder sees.
// Usage: node tests/gltf/validate.mjs FILE.glb [FILE2.glb ...]
// Prints per file "gltf-validator <version>: FILE: N error(s), N warning(s), ..." (and every
// error/warning) and "draco3d: FILE: N primitive(s) decoded, N error(s)"; exits 1 when any file
// has an error (or cannot be read / parsed), 0 otherwise. Install first: npm ci --prefix tests/gltf
import { readFile } from 'node:fs/promises';
import { basename } from 'node:path';
import validator from 'gltf-validator';
import draco3d from 'draco3d';

const draco = await draco3d.createDecoderModule({});

// Decodes every KHR_draco_mesh_compression primitive of a GLB; returns the error messages.
function checkDraco(bytes, counts) {
  const errors = [];
  const dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const jsonLen = dv.getUint32(12, true);
  const doc = JSON.parse(new TextDecoder().decode(bytes.subarray(20, 20 + jsonLen)));
  const binStart = 20 + jsonLen + 8;
  const decoder = new draco.Decoder();
  for (const [mi, mesh] of (doc.meshes ?? []).entries()) {
    for (const [pi, prim] of mesh.primitives.entries()) {
      const where = `/meshes/${mi}/primitives/${pi}`;
      const ext = prim.extensions?.KHR_draco_mesh_compression;
      // Spray points (mode 0, POINTS) are plain accessors: the Khronos validator checks them.
      if (!ext && prim.mode === 0 && prim.indices === undefined) continue;
      if (!ext) { errors.push(`${where}: no KHR_draco_mesh_compression`); continue; }
      const view = doc.bufferViews[ext.bufferView];
      const data = bytes.subarray(binStart + (view.byteOffset ?? 0),
                                  binStart + (view.byteOffset ?? 0) + view.byteLength);
      const buf = new draco.DecoderBuffer();
      buf.Init(new Int8Array(data.buffer, data.byteOffset, data.byteLength), data.byteLength);
      const m = new draco.Mesh();
      const st = decoder.DecodeBufferToMesh(buf, m);
      draco.destroy(buf);
      if (!st.ok() || m.ptr === 0) {
        errors.push(`${where}: draco3d cannot decode: ${st.error_msg()}`);
        draco.destroy(m);
        continue;
      }
      counts.primitives++;
      const np = m.num_points(), nf = m.num_faces();
      const idx = doc.accessors[prim.indices];
      if (idx.count !== 3 * nf) errors.push(`${where}: indices count ${idx.count}, draco3d ${3 * nf}`);
      for (const [sem, id] of Object.entries(ext.attributes)) {
        const acc = doc.accessors[prim.attributes[sem]];
        const att = decoder.GetAttributeByUniqueId(m, id);
        const type = { POSITION: draco.POSITION, NORMAL: draco.NORMAL }[sem];
        if (!att || att.ptr === 0) { errors.push(`${where}: ${sem}: no attribute with unique id ${id}`); continue; }
        if (type !== undefined && att.attribute_type() !== type)
          errors.push(`${where}: ${sem}: unique id ${id} is attribute type ${att.attribute_type()}`);
        if (acc.count !== np) errors.push(`${where}: ${sem} count ${acc.count}, draco3d ${np}`);
        // min/max of POSITION and of custom attributes (_VELOCITY VEC3, _DENSITY SCALAR, ...).
        if (sem === 'POSITION' || (sem.startsWith('_') && acc.min !== undefined)) {
          const nc = { SCALAR: 1, VEC2: 2, VEC3: 3, VEC4: 4 }[acc.type];
          if (att.num_components() !== nc)
            errors.push(`${where}: ${sem}: ${att.num_components()} components, accessor ${acc.type}`);
          const arr = new draco.DracoFloat32Array();
          decoder.GetAttributeFloatForAllPoints(m, att, arr);
          const lo = Array(nc).fill(Infinity), hi = Array(nc).fill(-Infinity);
          for (let i = 0; i < nc * np; ++i) {
            const v = arr.GetValue(i), a = i % nc;
            if (v < lo[a]) lo[a] = v;
            if (v > hi[a]) hi[a] = v;
          }
          draco.destroy(arr);
          if ([...Array(nc).keys()].some((a) => Math.fround(acc.min[a]) !== lo[a] || Math.fround(acc.max[a]) !== hi[a]))
            errors.push(`${where}: ${sem} min/max ${acc.min}/${acc.max}, draco3d ${lo}/${hi}`);
        }
      }
      draco.destroy(m);
    }
  }
  draco.destroy(decoder);
  return errors;
}

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error('usage: node validate.mjs FILE.glb [...]');
  process.exit(2);
}
let failed = false;
for (const file of files) {
  try {
    const bytes = new Uint8Array(await readFile(file));
    const report = await validator.validateBytes(bytes, {
      uri: basename(file),
      maxIssues: 100,
      // Draco-compressed primitives carry no buffer data the validator could inspect.
      externalResourceFunction: () => Promise.reject(new Error('no external resources')),
    });
    const i = report.issues;
    console.log(`gltf-validator ${validator.version()}: ${file}: ${i.numErrors} error(s), ` +
                `${i.numWarnings} warning(s), ${i.numInfos} info(s), ${i.numHints} hint(s)`);
    for (const m of i.messages)
      if (m.severity <= 1)
        console.log(`  ${m.severity === 0 ? 'ERROR' : 'WARNING'} ${m.code} ${m.pointer ?? ''}: ${m.message}`);
    if (i.numErrors > 0) failed = true;
    if (bytes.length >= 20 && new TextDecoder().decode(bytes.subarray(0, 4)) === 'glTF') {
      const counts = { primitives: 0 };
      const errors = checkDraco(bytes, counts);
      console.log(`draco3d: ${file}: ${counts.primitives} primitive(s) decoded, ${errors.length} error(s)`);
      for (const e of errors.slice(0, 20)) console.log(`  ERROR ${e}`);
      if (errors.length > 0) failed = true;
    }
  } catch (e) {
    console.log(`gltf-validator: ${file}: cannot validate: ${e}`);
    failed = true;
  }
}
process.exit(failed ? 1 : 0);

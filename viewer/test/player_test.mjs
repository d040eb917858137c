// player_test.mjs — the headless browser test of the web player (ctest player_browser):
// `surfstream demo` writes a short animated cache, `surfstream serve --port 0` serves it on a free
// loopback port, Debian's chromium (SwiftShader WebGL) driven by puppeteer-core opens the player;
// checks: the page loads without errors, the canvas is not blank, the drawn triangle count of a
// frame equals the manifest's, scrubbing to another frame changes it (to that frame's count);
// levels of detail from chunks' "lod" arrays and merged regions (--lod-region); spray point chunks drawn as points.
// Usage: node viewer/test/player_test.mjs SURFSTREAM_BINARY [--cache DIR] [--keep]
// Exit 0 pass, 1 fail, 77 skip (no chromium or no `npm ci --prefix viewer`): prints SKIP.
import { spawn, spawnSync } from 'node:child_process';
import fs from 'node:fs';
import http from 'node:http';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const viewer = path.resolve(here, '..');
const args = process.argv.slice(2);
const bin = args[0];
const opt = (k) => { const i = args.indexOf(k); return i >= 0 ? args[i + 1] : undefined; };
const chromium = process.env.CHROMIUM ?? '/usr/bin/chromium';

function skip(why) { console.log(`SKIP player_browser: ${why}`); process.exit(77); }
function fail(why) { console.error(`FAIL player_browser: ${why}`); process.exitCode = 1; throw new Error(why); }
function check(cond, what) { if (!cond) fail(what); console.log(`ok   ${what}`); }

if (!bin || !fs.existsSync(bin)) { console.error('usage: player_test.mjs SURFSTREAM_BINARY'); process.exit(2); }
if (!fs.existsSync(chromium)) skip(`${chromium} not found (apt-get install chromium)`);
if (!fs.existsSync(path.join(viewer, 'node_modules/puppeteer-core')) ||
    !fs.existsSync(path.join(viewer, 'node_modules/three/build/three.module.js')))
  skip('viewer/node_modules missing (npm ci --prefix viewer)');
const { default: puppeteer } = await import('puppeteer-core');

let cache = opt('--cache');
let tmp = null;
if (!cache) {
  tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'surfstream_player_'));
  cache = path.join(tmp, 'demo_out');
  const t0 = Date.now();
  const r = spawnSync(bin, ['demo', '-o', cache, '--frames', '6', '--scene', 'scene:dambreak:12000',
                            '--threads', '2', '--quiet'], { encoding: 'utf8' });
  if (r.status !== 0) fail(`surfstream demo failed: ${r.stderr}`);
  console.log(`demo cache: 6 frames in ${((Date.now() - t0) / 1000).toFixed(1)} s`);
}
const manifest = JSON.parse(fs.readFileSync(path.join(cache, 'manifest.json'), 'utf8'));
const triangles = manifest.frames.map((f) => f.chunks.reduce((s, c) => s + c.triangles, 0));

const servers = [];
async function serve(dir) {
  const server = spawn(bin, ['serve', dir, '--port', '0', '--viewer', viewer], { stdio: ['ignore', 'pipe', 'pipe'] });
  servers.push(server);
  let out = '';
  return new Promise((resolve, reject) => {
    const t = setTimeout(() => reject(new Error(`serve printed no URL: ${out}`)), 15000);
    server.stdout.on('data', (d) => {
      out += d;
      const m = /http:\/\/127\.0\.0\.1:(\d+)\//.exec(out);
      if (m) { clearTimeout(t); resolve(m[0]); }
    });
    server.stderr.on('data', (d) => { out += d; });
    server.on('exit', (c) => reject(new Error(`serve exited ${c}: ${out}`)));
  });
}
const url = await serve(cache);
console.log(`serving at ${url}`);

const browser = await puppeteer.launch({
  executablePath: chromium,
  headless: true,
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
         '--disable-dev-shm-usage', '--window-size=960,640'],
  defaultViewport: { width: 960, height: 640 },
});
const pageErrors = [];
let plain = null;  // a static server without @batch
const benign = /deprecat|GPU stall due to ReadPixels|GroupMarkerNotSet|Automatic fallback to software WebGL/i;
try {
  const page = await browser.newPage();
  page.on('pageerror', (e) => pageErrors.push(`pageerror: ${e.message}`));
  page.on('console', (m) => {
    if (m.type() === 'error' && !benign.test(m.text())) pageErrors.push(`console.error: ${m.text()}`);
  });
  page.on('requestfailed', (r) => pageErrors.push(`request failed: ${r.url()} ${r.failure()?.errorText}`));
  page.on('response', (r) => { if (r.status() >= 400 && !r.url().includes('/@batch?')) pageErrors.push(`HTTP ${r.status()}: ${r.url()}`); });

  const t0 = Date.now();
  await page.goto(url, { waitUntil: 'load' });
  await page.waitForFunction(() => window.surfstream?.state.ready || window.surfstream?.state.error, { timeout: 30000 });
  const err = await page.evaluate(() => window.surfstream.state.error);
  check(!err, `the player opened the cache (${err ?? 'no error'})`);

  const k = Math.min(2, manifest.frames.length - 1);
  let j = manifest.frames.findIndex((f, i) => i !== k && triangles[i] !== triangles[k]);
  check(j >= 0, `the demo's frames differ in triangle count (${triangles.join(', ')})`);
  const a = await page.evaluate((p) => window.surfstream.seek(p), k);
  console.log(`first frame drawn ${Date.now() - t0} ms after navigation`);
  check(a.frame === manifest.frames[k].index, `frame position ${k} is frame ${a.frame}`);
  check(a.drawnTriangles === triangles[k],
        `frame ${a.frame}: drawn triangles ${a.drawnTriangles} = manifest ${triangles[k]}`);
  const px = await page.evaluate(() => window.surfstream.pixelStats());
  check(px.litFraction > 0.02 && px.stddev > 2,
        `canvas not blank: ${(100 * px.litFraction).toFixed(1)} % of ${px.width}x${px.height} pixels drawn, luma sd ${px.stddev.toFixed(1)}`);
  const b = await page.evaluate((p) => window.surfstream.seek(p), j);
  check(b.drawnTriangles !== a.drawnTriangles && b.drawnTriangles === triangles[j],
        `scrub to frame ${b.frame}: drawn triangles ${b.drawnTriangles} (manifest ${triangles[j]}) != ${a.drawnTriangles}`);
  check(a.groups > 0 && a.calls === a.groups && a.groups < a.bricks,
        `frame ${a.frame}: ${a.bricks} bricks drawn as ${a.groups} merged geometries in ${a.calls} draw calls`);
  // Play the whole sequence once from the prefetch ring.
  const play = await page.evaluate(async () => {
    const s = window.surfstream;
    await s.seek(0);
    const stalls0 = s.state.stalls, t0 = performance.now();
    s.play();
    const n = s.manifest.frames.length;
    await new Promise((r) => { const c = () => (s.state.shown === n - 1 ? r() : setTimeout(c, 5)); c(); });
    s.pause();
    return { frames: n, seconds: (performance.now() - t0) / 1000, stalls: s.state.stalls - stalls0, fps: s.fps() };
  });
  const st = b.store;
  console.log(`decode: ${st.decoded} chunks, ${st.decodeTriangles} triangles, ${(st.fetchBytes / 1e6).toFixed(2)} MB; ` +
              `${(st.decodeTriangles / Math.max(st.decodeBusyMs, 1e-3) / 1e3).toFixed(2)} M triangles/s decoded (pool wall time), ` +
              `${(st.fetchBytes / 1e3 / Math.max(st.busyMs, 1e-3)).toFixed(1)} MB/s loaded, ` +
              `scrub-to-drawn ${b.lastLoad?.ms?.toFixed(0)} ms`);
  console.log(`playback: ${play.frames} frames in ${play.seconds.toFixed(2)} s, ${play.fps.toFixed(1)} fps, ${play.stalls} stall(s)`);
  pageErrors.push(...(await page.evaluate(() => window.surfstream.state.errors)));

  check(st.requests > 0 && st.requests < st.fetched,
        `chunks fetched in batches (serve's @batch): ${st.requests} requests for ${st.fetched} chunks`);

  // One geometry per brick (group=1), computed normals, one request per chunk (batch=0) and a
  // static server without @batch (plain: the cache from a bare node server, which answers 404 to
  // it; the worker falls back to one request per chunk) draw the same triangles.
  plain = http.createServer((req, res) => {
    const rel = decodeURIComponent(new URL(req.url, 'http://x').pathname).replace(/^\/+/, '');
    const file = path.join(cache, rel);
    res.setHeader('Access-Control-Allow-Origin', '*');
    if (rel.includes('..') || !fs.existsSync(file) || !fs.statSync(file).isFile()) { res.statusCode = 404; res.end(); return; }
    res.end(fs.readFileSync(file));
  });
  await new Promise((r) => plain.listen(0, '127.0.0.1', r));
  const plainCache = `http://127.0.0.1:${plain.address().port}/`;
  for (const query of ['group=1', 'normals=compute&workers=1', 'batch=0', `cache=${encodeURIComponent(plainCache)}`]) {
    await page.goto(`${url}?${query}`, { waitUntil: 'load' });
    await page.waitForFunction(() => window.surfstream?.state.ready || window.surfstream?.state.error, { timeout: 30000 });
    const s = await page.evaluate((p) => window.surfstream.seek(p), k);
    check(s.drawnTriangles === triangles[k] && (query !== 'group=1' || s.groups === s.bricks),
          `?${query}: ${s.drawnTriangles} triangles in ${s.groups} geometries for ${s.bricks} bricks`);
    if (!query.startsWith('group') && !query.startsWith('normals')) {
      // One request per chunk, plus (plain server) a refused @batch per batch sent before the
      // first refusal came back.
      check(s.store.requests >= s.store.fetched && s.store.requests <= s.store.fetched + s.store.batches,
            `?${query}: ${s.store.requests} requests for ${s.store.fetched} chunks`);
    }
    pageErrors.push(...(await page.evaluate(() => window.surfstream.state.errors)));
  }

  // Levels of detail: a copy of the cache whose chunks list a level 1 (a copy of level 0, so the
  // counts stay checkable): forced, and chosen by the projected-error bound (0 px: level 0).
  const lodCache = path.join(tmp ?? fs.mkdtempSync(path.join(os.tmpdir(), 'surfstream_player_')), 'lod');
  fs.cpSync(cache, lodCache, { recursive: true });
  const text = fs.readFileSync(path.join(lodCache, 'manifest.json'), 'utf8');
  const lm = JSON.parse(text);
  for (const f of lm.frames) for (const c of f.chunks) {
    const l1 = c.file.replace(/\.drc$/, '.l1.drc');
    fs.copyFileSync(path.join(lodCache, c.file), path.join(lodCache, l1));
    c.lod = [{ level: 1, file: l1, vertices: c.vertices, triangles: c.triangles, bytes: c.bytes,
               bbox: c.bbox, xxh64: c.xxh64, error_dx: 0.4 }];
  }
  // The parameters keep their text: their hash is over nlohmann's dump (0.0 stays 0.0).
  const at = text.indexOf('"parameters"'), open = text.indexOf('{', at);
  let depth = 0, end = open;
  for (; end < text.length; ++end) if (text[end] === '{') depth++; else if (text[end] === '}' && --depth === 0) break;
  lm.parameters = '@PARAMETERS@';
  fs.writeFileSync(path.join(lodCache, 'manifest.json'),
                   JSON.stringify(lm).replace('"@PARAMETERS@"', text.slice(open, end + 1)));
  const lodUrl = await serve(lodCache);
  for (const [query, level] of [['lod=1', 1], ['lodpx=1e9', 1], ['lodpx=0', 0]]) {
    await page.goto(`${lodUrl}?${query}`, { waitUntil: 'load' });
    await page.waitForFunction(() => window.surfstream?.state.ready || window.surfstream?.state.error, { timeout: 30000 });
    const s = await page.evaluate((p) => window.surfstream.seek(p), k);
    const n = lm.frames[k].chunks.length;
    check(s.levels[level] === n && s.drawnTriangles === triangles[k],
          `LOD ?${query}: ${JSON.stringify(s.levels)} (level ${level} for all ${n} bricks), ${s.drawnTriangles} triangles`);
  }
  pageErrors.push(...(await page.evaluate(() => window.surfstream.state.errors)));

  // Spray: a version-2 cache with point chunks draws them as points, beside the surface.
  const sprayCache = path.join(path.dirname(lodCache), 'spray');
  const sr = spawnSync(bin, ['reconstruct', 'scene:spray:3000', '-r', '0.01', '--spray', '-o', sprayCache,
                             '--threads', '2', '--quiet'], { encoding: 'utf8' });
  if (sr.status !== 0) fail(`reconstruct --spray failed: ${sr.stderr}`);
  const sm = JSON.parse(fs.readFileSync(path.join(sprayCache, 'manifest.json'), 'utf8'));
  const sprayPoints = sm.frames[0].points.reduce((a, c) => a + c.points, 0);
  await page.goto(await serve(sprayCache), { waitUntil: 'load' });
  await page.waitForFunction(() => window.surfstream?.state.ready || window.surfstream?.state.error, { timeout: 30000 });
  const sp = await page.evaluate(() => window.surfstream.seek(0));
  check(sm.version === 2 && sprayPoints > 0 && sp.drawnPoints === sprayPoints &&
        sp.drawnTriangles === sm.frames[0].chunks.reduce((a, c) => a + c.triangles, 0),
        `spray: ${sp.drawnPoints} points drawn = manifest ${sprayPoints}, ${sp.drawnTriangles} triangles`);
  pageErrors.push(...(await page.evaluate(() => window.surfstream.state.errors)));
  // Merged regions (--lod-region): a forced level draws each region's one chunk (its
  // triangles the manifest's), the 0 px bound every brick at level 0.
  const regionCache = path.join(path.dirname(lodCache), 'regions');
  const rr = spawnSync(bin, ['reconstruct', 'scene:ball:8000:jitter=0.3', '-r', '0.01', '--brick-cells', '16',
                             '--lod', '2', '--lod-region', '2', '-o', regionCache, '--threads', '2', '--quiet'],
                       { encoding: 'utf8' });
  if (rr.status !== 0) fail(`reconstruct --lod-region failed: ${rr.stderr}`);
  const rm = JSON.parse(fs.readFileSync(path.join(regionCache, 'manifest.json'), 'utf8'));
  const rf = rm.frames[0], regionUrl = await serve(regionCache);
  for (const [query, level] of [['lod=1', 1], ['lod=2', 2], ['lodpx=0', 0]]) {
    await page.goto(`${regionUrl}?${query}`, { waitUntil: 'load' });
    await page.waitForFunction(() => window.surfstream?.state.ready || window.surfstream?.state.error, { timeout: 30000 });
    const s = await page.evaluate(() => window.surfstream.seek(0));
    const want = level === 0 ? rf.chunks.reduce((a, c) => a + c.triangles, 0)
                             : rf.lod_regions.reduce((a, g) => a + g.lod[level - 1].triangles, 0);
    const units = level === 0 ? rf.chunks.length : rf.lod_regions.length;
    check(rf.lod_regions.length > 1 && s.levels[level] === units && s.drawnTriangles === want,
          `regions ?${query}: ${JSON.stringify(s.levels)} (level ${level} for all ${units}), ` +
          `${s.drawnTriangles} triangles (manifest ${want})`);
  }
  pageErrors.push(...(await page.evaluate(() => window.surfstream.state.errors)));
  check(pageErrors.length === 0, `no page errors${pageErrors.length ? ': ' + pageErrors.join(' | ') : ''}`);
} catch (e) {
  if (!process.exitCode) { console.error(`FAIL player_browser: ${e.stack ?? e}`); process.exitCode = 1; }
} finally {
  plain?.close();
  await browser.close();
  for (const server of servers) {
    if (server.exitCode !== null) continue;
    const gone = new Promise((r) => server.on('exit', r));
    server.kill('SIGTERM');
    await gone;
  }
  if (tmp && !args.includes('--keep')) fs.rmSync(tmp, { recursive: true, force: true });
}
if (!process.exitCode) console.log('PASS player_browser');

// player_bench.mjs — the web player in headless chromium (SwiftShader: software GL, so draw rates
// are a floor): time from a scrub to the frame drawn (cold: nothing decoded; LOD 0 and, when the
// cache has levels, the coarsest), decode throughput in the page (triangles/s over the worker
// pool's busy time), one redraw's cost (the frame drawn again, nothing decoded) and, for a
// sequence, playback fps and stalls from the prefetch ring. "Drawn" = finished (a readback).
// Usage: nice node bench/player_bench.mjs SURFSTREAM_BINARY CACHE_DIR [--runs N] [--query 'aa=1'] [--viewer DIR]
// Needs `npm ci --prefix viewer` and /usr/bin/chromium (CHROMIUM overrides). docs/player.md.
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const args = process.argv.slice(2);
const optArg = (k) => { const i = args.indexOf(k); return i >= 0 ? args[i + 1] : undefined; };
// --viewer DIR: another player (e.g. main's, for a before/after on the same machine state).
const viewer = path.resolve(optArg('--viewer') ?? path.join(path.dirname(fileURLToPath(import.meta.url)), '../viewer'));
const puppeteerDir = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../viewer');
const [bin, cache] = args;
const opt = (k, d) => { const i = args.indexOf(k); return i >= 0 ? args[i + 1] : d; };
const runs = +opt('--runs', 3);
const extra = opt('--query', '');
if (!bin || !cache) { console.error('usage: player_bench.mjs SURFSTREAM_BINARY CACHE_DIR [--runs N] [--query Q]'); process.exit(2); }
const { default: puppeteer } = await import(path.join(puppeteerDir, 'node_modules/puppeteer-core/lib/esm/puppeteer/puppeteer-core.js'));

const manifest = JSON.parse(fs.readFileSync(path.join(cache, 'manifest.json'), 'utf8'));
const maxLevel = Math.max(0, ...manifest.frames.flatMap((f) => [...f.chunks, ...(f.lod_regions ?? [])]
  .flatMap((c) => (c.lod ?? []).map((l) => l.level))));  // per brick or merged regions (--lod-region)

const server = spawn(bin, ['serve', cache, '--port', '0', '--viewer', viewer], { stdio: ['ignore', 'pipe', 'inherit'] });
const url = await new Promise((resolve, reject) => {
  let out = '';
  server.stdout.on('data', (d) => { out += d; const m = /http:\/\/127\.0\.0\.1:\d+\//.exec(out); if (m) resolve(m[0]); });
  server.on('exit', (c) => reject(new Error(`serve exited ${c}`)));
});
const browser = await puppeteer.launch({
  executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium', headless: true,
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--disable-dev-shm-usage'],
  defaultViewport: { width: 1280, height: 720 },
  protocolTimeout: 600000,
});
const median = (v) => [...v].sort((a, b) => a - b)[v.length >> 1];
/// CPU seconds used so far by the browser's process tree (Linux /proc; clock ticks of 1/100 s):
/// on a shared machine the CPU a scrub costs says more than its wall time. `.byType`: per process
/// type (gpu-process, renderer, utility = network service, browser).
function browserCpu() {
  const root = browser.process()?.pid;
  const procs = new Map();
  for (const d of fs.readdirSync('/proc')) {
    if (!/^\d+$/.test(d)) continue;
    try {
      const st = fs.readFileSync(`/proc/${d}/stat`, 'utf8');
      const f = st.slice(st.lastIndexOf(')') + 2).split(' ');  // fields from 3 (state) on
      procs.set(+d, { ppid: +f[1], cpu: (+f[11] + +f[12]) / 100, pid: +d });
    } catch { /* gone */ }
  }
  let sum = 0;
  const byType = {};
  const inTree = (pid) => { for (let p = pid, k = 0; p > 1 && k < 64; p = procs.get(p)?.ppid ?? 0, ++k) if (p === root) return true; return false; };
  for (const [pid, p] of procs) {
    if (!inTree(pid)) continue;
    sum += p.cpu;
    let type = 'browser';
    try { type = /--type=([\w-]+)/.exec(fs.readFileSync(`/proc/${pid}/cmdline`, 'utf8'))?.[1] ?? 'browser'; } catch { /* gone */ }
    byType[type] = (byType[type] ?? 0) + p.cpu;
    if (process.env.THREADS) {  // THREADS=1: per thread name too ("renderer/DedicatedWorker")
      try {
        for (const t of fs.readdirSync(`/proc/${pid}/task`)) {
          const st = fs.readFileSync(`/proc/${pid}/task/${t}/stat`, 'utf8');
          const name = st.slice(st.indexOf('(') + 1, st.lastIndexOf(')')).replace(/[\d:]+$/, '');
          const f = st.slice(st.lastIndexOf(')') + 2).split(' ');
          const k = `${type}/${name}`;
          byType[k] = (byType[k] ?? 0) + (+f[11] + +f[12]) / 100;
        }
      } catch { /* gone */ }
    }
  }
  return { sum, byType };
}
const cpuDelta = (a, b) => {
  const t = {};
  for (const k of new Set([...Object.keys(a.byType), ...Object.keys(b.byType)])) t[k] = (b.byType[k] ?? 0) - (a.byType[k] ?? 0);
  return { sum: b.sum - a.sum, byType: t };
};
const fmtTypes = (t) => Object.entries(t).filter(([, v]) => v > 0.005).sort((a, b) => b[1] - a[1])
  .map(([k, v]) => `${k} ${v.toFixed(2)}`).join(', ');
try {
  const page = await browser.newPage();
  page.on('pageerror', (e) => console.error('pageerror:', e.message));
  const open = async (q) => {
    await page.goto(`${url}?${[q, extra].filter(Boolean).join('&')}`, { waitUntil: 'load' });
    await page.waitForFunction(() => window.surfstream?.state.ready || window.surfstream?.state.error, { timeout: 120000 });
  };
  const n = manifest.frames.length;
  console.log(`cache ${cache}: ${n} frame(s), ${manifest.frames[0].chunks.length} chunks in frame ${manifest.frames[0].index}, ` +
              `levels 0..${maxLevel}; chromium ${await browser.version()}, 1280x720${extra ? ', ' + extra : ''}`);
  for (const level of maxLevel > 0 ? [0, maxLevel] : [0]) {
    await open(`ring=0&mem=4096&lod=${level}`);
    await page.evaluate(() => window.surfstream.seek(0));  // warm: workers and decoder compiled
    const times = [], rates = [];
    let snap;
    const cpus = [], types = [];
    for (let r = 0; r < runs; ++r) {
      const p = n > 1 ? 1 + (r % (n - 1)) : 0;
      const cpu0 = browserCpu();
      const res = await page.evaluate(async (p) => {
        const s = window.surfstream;
        s.flush();
        const st0 = { ...s.state.store.stats };
        const t0 = performance.now();
        const snap = await s.seek(p);
        const submitted = performance.now() - t0;
        // Drawn means finished: the seek resolves once the frame's commands are issued, while the
        // GPU process (SwiftShader) may still be drawing. A 1-pixel readback waits for it.
        const gl = document.getElementById('view').getContext('webgl2');
        gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
        const ms = performance.now() - t0;
        const st = s.state.store.stats;
        return { ms, submitted, snap, tris: st.decodeTriangles - st0.decodeTriangles, busy: st.decodeBusyMs - st0.decodeBusyMs,
                 bytes: st.fetchBytes - st0.fetchBytes };
      }, p);
      times.push(res.ms);
      const cd = cpuDelta(cpu0, browserCpu());
      cpus.push(cd.sum);
      types.push(cd.byType);
      rates.push(res.tris / (res.busy / 1000));
      snap = res.snap;
      console.log(`  LOD ${level} run ${r + 1}: frame ${res.snap.frame} scrub-to-drawn ${res.ms.toFixed(0)} ms ` +
                  `(decoded at ${res.snap.lastLoad?.ms?.toFixed(0)} ms, drawn at ${res.submitted.toFixed(0)} ms, finished), ` +
                  `${res.snap.drawnTriangles.toLocaleString()} triangles drawn, ${(res.bytes / 1e6).toFixed(2)} MB, ` +
                  `decode ${(res.tris / (res.busy / 1000) / 1e6).toFixed(2)} M triangles/s, browser CPU ${cpus[r].toFixed(2)} s ` +
                  `(${fmtTypes(types[r])}), ${res.snap.calls} draw calls, ${res.snap.groups} groups`);
    }
    // One draw alone (no decode, no upload): the frame on screen drawn 3 times, each finished.
    const cpuR = browserCpu();
    const redrawMs = await page.evaluate(() => window.surfstream.redraw?.(3));
    if (redrawMs !== undefined) {
      const cd = cpuDelta(cpuR, browserCpu());
      console.log(`  LOD ${level} redraw: ${redrawMs.toFixed(0)} ms per draw, browser CPU ${(cd.sum / 3).toFixed(2)} s per draw`);
    }
    console.log(`LOD ${level}: scrub-to-drawn median ${median(times).toFixed(0)} ms over ${runs}, decode median ` +
                `${(median(rates) / 1e6).toFixed(2)} M triangles/s, browser CPU median ${median(cpus).toFixed(2)} s ` +
                `(${snap.drawnTriangles.toLocaleString()} triangles, ` +
                `${snap.bricks} bricks, ${await page.evaluate(() => `${window.surfstream.opts.workers} workers, MSAA ${window.surfstream.opts.antialias ? 'on' : 'off'}`)})`);
  }
  if (n > 1) {
    await open('mem=1024');
    const play = await page.evaluate(async () => {
      const s = window.surfstream, n = s.manifest.frames.length;
      await s.seek(0);
      await new Promise((r) => setTimeout(r, 3000));  // let the ring fill
      const stalls0 = s.state.stalls, t0 = performance.now();
      s.play();
      await new Promise((r) => { const c = () => (s.state.shown === n - 1 ? r() : setTimeout(c, 2)); c(); });
      s.pause();
      const sec = (performance.now() - t0) / 1000;
      return { n, sec, stalls: s.state.stalls - stalls0, target: s.state.fps };
    });
    console.log(`playback: ${play.n - 1} frame steps in ${play.sec.toFixed(2)} s = ${((play.n - 1) / play.sec).toFixed(1)} fps ` +
                `(target ${play.target}), ${play.stalls} stall(s)`);
  }
} finally {
  await browser.close();
  server.kill('SIGTERM');
}

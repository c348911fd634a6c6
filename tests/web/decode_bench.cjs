'use strict';
// Browser decode time of Draco and meshopt GLBs of one tree, in Debian's chromium headless
// (playwright-core, as tests/web/web_viewer.cjs drives it), through the web viewer itself:
// the figure is the page's own "decode" stat (GLTFLoader.parseAsync: DRACOLoader's
// WebAssembly worker, or MeshoptDecoder), the median of 2 RUNS - 1 loads of each codec after
// a warm-up load, the codecs alternating so that both see the same machine load.
// Also prints the bytes: the Draco GLB, the meshopt GLB and its gzip copy as served.
// A benchmark, not a test: it prints figures and asserts nothing.
//
// usage: node decode_bench.cjs BUILD_DIR [SPEC.json]
//   SPEC.json: a request body; the million-triangle tree is gen_tree.py 1000 --seed 2
//   as {"skeleton": ..., "mesh": {"voxel_size": 0.01, "max_error": 0}} (docs/performance.md,
//   "meshopt GLBs in the browser"); without it: {"species": "paper-birch", "seed": 1} at
//   CAMBIUM_BENCH_VOXEL (default 0.015), a small tree since its twigs are tubes.
//   CAMBIUM_BENCH_RUNS (default 5), CAMBIUM_CHROMIUM (default /usr/bin/chromium).
const { spawn } = require('node:child_process');
const fs = require('node:fs');
const http = require('node:http');
const os = require('node:os');
const path = require('node:path');
const { chromium } = require('playwright-core');
const { waitReady } = require('./harness.cjs');

const build = path.resolve(process.argv[2] || 'build');
const specFile = process.argv[3] || '';
const runs = Number(process.env.CAMBIUM_BENCH_RUNS || 5);
const voxel = Number(process.env.CAMBIUM_BENCH_VOXEL || 0.015);

function startDaemon(cache) {
  const child = spawn(path.join(build, 'server/cambiumd/cambiumd'), ['--listen', '127.0.0.1:0', '--cache-dir', cache], {
    stdio: ['ignore', 'pipe', 'pipe'],
    env: { ...process.env, POCL_CACHE_DIR: process.env.POCL_CACHE_DIR || path.join(build, 'pocl-cache') },
  });
  return new Promise((resolve, reject) => {
    let out = '';
    child.stdout.on('data', (d) => {
      out += d;
      const m = /listening on (http:\/\/[\d.]+:\d+)/.exec(out);
      if (m) resolve({ child, base: m[1] });
    });
    child.on('exit', (code) => reject(new Error(`cambiumd exited (${code})`)));
  });
}


// Bytes of an asset as sent for this Accept-Encoding (node's http: no automatic decoding).
function sentBytes(url, acceptEncoding) {
  return new Promise((resolve, reject) => {
    http.get(url, { headers: { 'Accept-Encoding': acceptEncoding } }, (res) => {
      let n = 0;
      res.on('data', (d) => (n += d.length));
      res.on('end', () => resolve({ bytes: n, encoding: res.headers['content-encoding'] || 'identity' }));
    }).on('error', reject);
  });
}

const median = (v) => [...v].sort((a, b) => a - b)[Math.floor(v.length / 2)];

async function main() {
  const cache = fs.mkdtempSync(path.join(os.tmpdir(), 'cambium-bench-'));
  const { child, base } = await startDaemon(cache);
  let context;
  try {
    await waitReady(base);
    context = await chromium.launchPersistentContext(fs.mkdtempSync(path.join(os.tmpdir(), 'cambium-bench-chromium-')), {
      executablePath: process.env.CAMBIUM_CHROMIUM || '/usr/bin/chromium', headless: true,
      args: ['--headless', '--no-sandbox', '--disable-gpu', '--no-first-run', '--disable-background-networking'],
      viewport: { width: 1280, height: 800 },
    });
    const page = context.pages()[0] || (await context.newPage());
    page.setDefaultTimeout(600000);
    const loads = () => page.evaluate(() => Number(document.getElementById('viewport').dataset.loads || 0));
    const waitLoad = async (after) => {
      await page.waitForFunction((n) => {
        const v = document.getElementById('viewport');
        return Number(v.dataset.loads || 0) > n && v.dataset.state === 'ready';
      }, after, { timeout: 600000 });
      return page.evaluate(() => ({ ...document.getElementById('viewport').dataset }));
    };
    // The viewer writes its voxel control into the body: give it the spec file's.
    const fileVoxel = specFile ? (JSON.parse(fs.readFileSync(specFile, 'utf8')).mesh || {}).voxel_size : undefined;
    await page.goto(`${base}/?species=paper-birch&voxel=${fileVoxel || voxel}`);
    await waitLoad(0);
    if (specFile) {
      const n = await loads();
      await page.fill('#spec', fs.readFileSync(specFile, 'utf8'));
      await page.click('#generate');
      await waitLoad(n);
    }
    // The two codecs alternate, load for load (each switch of the compression control loads
    // the tree again, from the cache after the first), so both see the same machine load on
    // this noisy VM; the first load of each is a warm-up.
    const codecs = [['draco', ''], ['meshopt', 'meshopt']];
    const times = { draco: [], meshopt: [] }, last = {};
    for (let i = 0; i <= runs; ++i)
      for (const [name, value] of codecs) {
        const n = await loads();
        await page.selectOption('#compression', value);
        last[name] = await waitLoad(n);
        if (i > 0) times[name].push(Number(last[name].decodeMs));
        if (i < runs && i > 0) {  // and once more by the generate button, as a user would
          const m = await loads();
          await page.click('#generate');
          last[name] = await waitLoad(m);
          times[name].push(Number(last[name].decodeMs));
        }
      }
    const results = {};
    for (const [name, value] of codecs) {
      await page.selectOption('#compression', value);
      const meta = await (await fetch(`${base}/v1/meshes`, {
        method: 'POST', headers: { 'Content-Type': 'application/json' }, body: await page.inputValue('#spec'),
      })).json();
      const identity = await sentBytes(`${base}${meta.asset}`, 'identity');
      const gzip = await sentBytes(`${base}${meta.asset}`, 'gzip');
      const t = times[name];
      results[name] = { triangles: Number(last[name].triangles), decode: median(t), times: t, bytes: identity.bytes, gzip };
      console.log(`${name}: ${results[name].triangles} triangles, decode median ${results[name].decode.toFixed(1)} ms ` +
        `(${t.map((x) => x.toFixed(0)).join(', ')}), ${identity.bytes} bytes, sent gzip-accepting: ${gzip.bytes} bytes (${gzip.encoding})`);
    }
    const dr = results.draco, mo = results.meshopt;
    console.log(`meshopt decode speed-up over Draco: ${(dr.decode / mo.decode).toFixed(2)}x (target >= 5x)`);
    console.log(`gzip'd meshopt bytes / Draco GLB bytes: ${(mo.gzip.bytes / dr.bytes).toFixed(3)} (target <= 1.5)`);
  } finally {
    if (context) await context.close();
    child.kill('SIGTERM');
    fs.rmSync(cache, { recursive: true, force: true });
  }
}

main().catch((e) => {
  console.error(e && e.stack ? e.stack : e);
  process.exit(1);
});

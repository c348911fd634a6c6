'use strict';
// What the browser tests of the viewer share: cambiumd on 127.0.0.1 (port 0, a temp
// cache), Debian's chromium headless through playwright-core (from NODE_PATH), a PNG
// decoder for screenshots, and the ok/FAIL tally.
const { spawn } = require('node:child_process');
const fs = require('node:fs');
const os = require('node:os');
const path = require('node:path');
const zlib = require('node:zlib');

function loadChromium() {
  try {
    return require('playwright-core').chromium;
  } catch (e) {
    console.error('playwright-core not found: npm ci in tests/e2e and set NODE_PATH (deploy/test.sh does both)');
    process.exit(1);
  }
}

const tally = { passed: 0, failed: 0 };
function check(name, ok, detail = '') {
  if (ok) ++tally.passed;
  else ++tally.failed;
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${name}${detail ? `: ${detail}` : ''}`);
  return ok;
}

const temps = [];
function tempDir(prefix) {
  const d = fs.mkdtempSync(path.join(os.tmpdir(), prefix));
  temps.push(d);
  return d;
}
function removeTemps() {
  for (const d of temps.splice(0)) fs.rmSync(d, { recursive: true, force: true });
}

function startDaemon(build) {
  const cache = tempDir('cambium-web-cache-');
  const exe = path.join(build, 'server/cambiumd/cambiumd');
  const child = spawn(exe, ['--listen', '127.0.0.1:0', '--cache-dir', cache], {
    stdio: ['ignore', 'pipe', 'pipe'],
    env: { ...process.env, POCL_CACHE_DIR: process.env.POCL_CACHE_DIR || path.join(build, 'pocl-cache') },
  });
  let log = '';
  child.stderr.on('data', (d) => (log += d));
  return new Promise((resolve, reject) => {
    let out = '';
    const timer = setTimeout(() => reject(new Error(`cambiumd printed no address in 60 s: ${log}`)), 60000);
    child.stdout.on('data', (d) => {
      out += d;
      const m = /listening on (http:\/\/[\d.]+:\d+)/.exec(out);
      if (m) {
        clearTimeout(timer);
        resolve({ child, base: m[1], log: () => log });
      }
    });
    child.on('exit', (code) => reject(new Error(`cambiumd exited (${code}): ${log}`)));
  });
}

async function stopDaemon(daemon) {
  daemon.child.kill('SIGTERM');
  await new Promise((r) => (daemon.child.exitCode !== null ? r() : daemon.child.on('exit', r)));
}

async function waitReady(base) {
  for (let i = 0; i < 600; ++i) {
    try {
      if ((await fetch(`${base}/readyz`)).status === 200) return;
    } catch {
      /* not yet */
    }
    await new Promise((r) => setTimeout(r, 200));
  }
  throw new Error('cambiumd not ready in 120 s');
}

function launch(chromium, browserPath) {
  return chromium.launchPersistentContext(tempDir('cambium-web-chromium-'), {
    executablePath: browserPath,
    headless: true,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync'],
    viewport: { width: 1280, height: 800 },
    acceptDownloads: true,
  });
}

// The context's page with a 120 s default timeout, and the list its page errors, console
// errors and failed requests are collected into (every web test asserts it stays empty).
async function openPage(context) {
  const page = context.pages()[0] || (await context.newPage());
  page.setDefaultTimeout(120000);
  const errors = [];
  page.on('pageerror', (e) => errors.push(`pageerror: ${e.message}`));
  page.on('console', (m) => {
    if (m.type() === 'error') errors.push(`console ${m.type()}: ${m.text()} (${m.location().url})`);
  });
  page.on('requestfailed', (r) => errors.push(`request failed: ${r.url()} ${r.failure() && r.failure().errorText}`));
  return { page, errors };
}

// A PNG decoder (8-bit RGB/RGBA, non-interlaced: what Chromium writes).
function decodePng(buf) {
  if (buf.readUInt32BE(0) !== 0x89504e47) throw new Error('not a PNG');
  let off = 8, w = 0, h = 0, type = 0;
  const idat = [];
  while (off < buf.length) {
    const len = buf.readUInt32BE(off);
    const tag = buf.toString('latin1', off + 4, off + 8);
    const data = buf.subarray(off + 8, off + 8 + len);
    if (tag === 'IHDR') {
      w = data.readUInt32BE(0);
      h = data.readUInt32BE(4);
      if (data[8] !== 8 || data[12] !== 0) throw new Error('unsupported PNG');
      type = data[9];
    } else if (tag === 'IDAT') idat.push(data);
    off += 12 + len;
  }
  const bpp = type === 6 ? 4 : type === 2 ? 3 : 0;
  if (!bpp) throw new Error(`unsupported PNG colour type ${type}`);
  const raw = zlib.inflateSync(Buffer.concat(idat));
  const stride = w * bpp;
  const px = Buffer.alloc(h * stride);
  for (let y = 0; y < h; ++y) {
    const f = raw[y * (stride + 1)];
    const src = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    for (let x = 0; x < stride; ++x) {
      const a = x >= bpp ? px[y * stride + x - bpp] : 0;
      const b = y > 0 ? px[(y - 1) * stride + x] : 0;
      const c = x >= bpp && y > 0 ? px[(y - 1) * stride + x - bpp] : 0;
      let v = src[x];
      if (f === 1) v += a;
      else if (f === 2) v += b;
      else if (f === 3) v += (a + b) >> 1;
      else if (f === 4) {
        const p = a + b - c, pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c);
        v += pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
      }
      px[y * stride + x] = v & 255;
    }
  }
  return { w, h, bpp, px };
}

// The JSON chunk of a .glb.
function glbJson(buf) {
  if (buf.toString('latin1', 0, 4) !== 'glTF') throw new Error('not a GLB');
  const len = buf.readUInt32LE(12);
  return JSON.parse(buf.toString('utf8', 20, 20 + len));
}

// POSTs a batch and polls its operation until done: { id, response, seconds }.
async function runBatch(base, body, timeoutS = 900) {
  const t0 = Date.now();
  const res = await fetch(`${base}/v1/batches`, { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: typeof body === 'string' ? body : JSON.stringify(body) });
  const op = await res.json();
  if (res.status !== 202) throw new Error(`POST /v1/batches: ${res.status} ${JSON.stringify(op)}`);
  const id = op.name.slice('operations/'.length);
  while (Date.now() - t0 < timeoutS * 1000) {
    const o = await (await fetch(`${base}/v1/operations/${id}`)).json();
    if (o.done) {
      if (o.error) throw new Error(`batch failed: ${JSON.stringify(o.error)}`);
      return { id, response: o.response, seconds: (Date.now() - t0) / 1000 };
    }
    await new Promise((r) => setTimeout(r, 250));
  }
  throw new Error(`the batch did not finish in ${timeoutS} s`);
}

// The forest view (/?operation=ID) on screen: every instance drawing what it wants
// (data-state "ready") after a frame drawn since forest.stats.frames was `frames`;
// resolves to the viewport's dataset.
async function forestOnScreen(page, frames, timeout = 300000) {
  await page.waitForFunction((f) => {
    const v = window.cambiumViewer.forest;
    return v && v.stats.frames > f + 1 && document.getElementById('viewport').dataset.state === 'ready';
  }, frames, { timeout });
  return page.evaluate(() => ({ ...document.getElementById('viewport').dataset }));
}

module.exports = { loadChromium, check, tally, tempDir, removeTemps, startDaemon, stopDaemon, waitReady, launch, openPage, decodePng, glbJson, runBatch, forestOnScreen };

'use strict';
// The web viewer in a real browser: starts cambiumd (127.0.0.1, port 0, a temp cache),
// drives Debian's chromium headless through playwright-core (npm, from NODE_PATH), and
// checks what docs/http.md says of GET / and the page: the default tree on load, another
// tree on a species change, a server problem shown at its JSON pointer, a screenshot that
// is not blank, thumbnails, the wind toggle (the tree sways, its trunk's base does not),
// downloads, the view toggles, and no page or console errors.
//
// usage: node web_viewer.cjs BUILD_DIR
//   CAMBIUM_WEB_SCREENSHOT=docs/images/web-viewer.png also writes a full-page screenshot.
//   CAMBIUM_CHROMIUM (default /usr/bin/chromium) names the browser.
const fs = require('node:fs');
const path = require('node:path');
const { decodePng, waitReady, tempDir, removeTemps, startDaemon } = require('./harness.cjs');  // shared with web_material.cjs

let chromium;
try {
  ({ chromium } = require('playwright-core'));
} catch (e) {
  console.error('playwright-core not found: npm ci in tests/e2e and set NODE_PATH (deploy/test.sh does both)');
  process.exit(1);
}

const build = path.resolve(process.argv[2] || 'build');
const SOURCE = path.resolve(__dirname, '..', '..');
const browserPath = process.env.CAMBIUM_CHROMIUM || '/usr/bin/chromium';
const screenshotOut = process.env.CAMBIUM_WEB_SCREENSHOT || '';
// Coarse trees keep the test short: the species presets mesh at 0.015.
const VOXEL = process.env.CAMBIUM_WEB_VOXEL || '0.05';
const FIRST = 'quaking-aspen';
const SECOND = 'paper-birch';

let passed = 0, failed = 0;
function check(name, ok, detail = '') {
  if (ok) ++passed;
  else ++failed;
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${name}${detail ? `: ${detail}` : ''}`);
  return ok;
}




// Fraction of pixels unlike the most common colour, the number of distinct colours, and
// the fraction of blue pixels.
function picture(png) {
  const counts = new Map();
  const n = png.w * png.h;
  for (let i = 0; i < n; ++i) {
    const o = i * png.bpp;
    const k = (png.px[o] << 16) | (png.px[o + 1] << 8) | png.px[o + 2];
    counts.set(k, (counts.get(k) || 0) + 1);
  }
  let bg = 0, best = -1;
  for (const [k, c] of counts) if (c > best) [bg, best] = [k, c];
  let differ = 0, blue = 0;
  for (let i = 0; i < n; ++i) {
    const o = i * png.bpp;
    if (png.px[o + 2] > png.px[o] + 40) ++blue;  // the UV checker's blue; bark and background are warm
    const d = Math.abs(png.px[o] - (bg >> 16)) + Math.abs(png.px[o + 1] - ((bg >> 8) & 255)) + Math.abs(png.px[o + 2] - (bg & 255));
    if (d > 30) ++differ;
  }
  return { fraction: differ / n, colours: counts.size, blue: blue / n };
}

// The pixels that differ between two pictures of the same size inside [x0, x1) x [y0, y1)
// (the whole picture by default): their fraction, count and bounding box.
function changedIn(a, b, x0 = 0, y0 = 0, x1 = a.w, y1 = a.h) {
  if (a.w !== b.w || a.h !== b.h) return { fraction: 1, n: a.w * a.h, box: { x0: 0, y0: 0, x1: a.w - 1, y1: a.h - 1 } };
  x0 = Math.max(0, x0), y0 = Math.max(0, y0), x1 = Math.min(a.w, x1), y1 = Math.min(a.h, y1);
  let n = 0;
  const box = { x0: Infinity, y0: Infinity, x1: -Infinity, y1: -Infinity };
  for (let y = y0; y < y1; ++y)
    for (let x = x0; x < x1; ++x) {
      const o = (y * a.w + x) * a.bpp, q = (y * b.w + x) * b.bpp;
      if (Math.abs(a.px[o] - b.px[q]) + Math.abs(a.px[o + 1] - b.px[q + 1]) + Math.abs(a.px[o + 2] - b.px[q + 2]) > 30) {
        ++n;
        box.x0 = Math.min(box.x0, x), box.y0 = Math.min(box.y0, y), box.x1 = Math.max(box.x1, x), box.y1 = Math.max(box.y1, y);
      }
    }
  return { fraction: n / Math.max(1, (x1 - x0) * (y1 - y0)), n, box };
}

// Fraction of pixels inside [x0, x1) x [y0, y1) unlike the background colour (the tree, and
// a grid line or two).
function coveredIn(png, bg, x0, y0, x1, y1) {
  let n = 0, all = 0;
  for (let y = Math.max(0, y0); y < Math.min(png.h, y1); ++y)
    for (let x = Math.max(0, x0); x < Math.min(png.w, x1); ++x, ++all) {
      const o = (y * png.w + x) * png.bpp;
      if (Math.abs(png.px[o] - bg[0]) + Math.abs(png.px[o + 1] - bg[1]) + Math.abs(png.px[o + 2] - bg[2]) > 30) ++n;
    }
  return n / Math.max(1, all);
}

// Fraction of pixels that differ between two pictures of the same size.
function changed(a, b) {
  if (a.w !== b.w || a.h !== b.h) return 1;
  let n = 0;
  for (let i = 0; i < a.w * a.h; ++i) {
    const o = i * a.bpp, q = i * b.bpp;
    if (Math.abs(a.px[o] - b.px[q]) + Math.abs(a.px[o + 1] - b.px[q + 1]) + Math.abs(a.px[o + 2] - b.px[q + 2]) > 30) ++n;
  }
  return n / (a.w * a.h);
}

async function httpChecks(base) {
  const r = await fetch(`${base}/`);
  const html = await r.text();
  check('GET / is the page', r.status === 200 && (r.headers.get('content-type') || '').startsWith('text/html'),
    `${r.status} ${r.headers.get('content-type')}`);
  const csp = r.headers.get('content-security-policy') || '';
  check('GET / has a strict CSP', csp.includes("default-src 'self'") && csp.includes("'wasm-unsafe-eval'"), csp);
  check('GET / is revalidated', r.headers.get('cache-control') === 'no-cache' && !!r.headers.get('etag'));
  const head = await fetch(`${base}/`, { method: 'HEAD' });
  check('HEAD / has the ETag and no body', head.status === 200 && head.headers.get('etag') === r.headers.get('etag') &&
    (await head.arrayBuffer()).byteLength === 0);
  const again = await fetch(`${base}/`, { headers: { 'If-None-Match': r.headers.get('etag') } });
  check('GET / answers 304 to its ETag', again.status === 304, String(again.status));
  const refs = [...html.matchAll(/(?:src|href|content)="(\/ui\/[^"]+)"/g)].map((m) => m[1]);
  check('the page names its bundle under /ui/', refs.some((u) => u.endsWith('.js')) && refs.some((u) => u.endsWith('.css')),
    refs.join(' '));
  const dracoDir = refs.find((u) => u.endsWith('/'));
  const files = refs.filter((u) => !u.endsWith('/'));
  if (dracoDir) files.push(`${dracoDir}draco_wasm_wrapper.js`, `${dracoDir}draco_decoder.wasm`);
  const want = { '.js': 'text/javascript', '.css': 'text/css', '.svg': 'image/svg+xml', '.wasm': 'application/wasm' };
  for (const u of files) {
    const a = await fetch(`${base}${u}`);
    const body = Buffer.from(await a.arrayBuffer());
    const type = want[path.extname(u)];
    check(`GET ${u}`, a.status === 200 && (a.headers.get('content-type') || '').startsWith(type) && body.length > 0 &&
      a.headers.get('cache-control') === 'public, max-age=31536000, immutable',
      `${a.status} ${a.headers.get('content-type')} ${body.length} bytes ${a.headers.get('cache-control')}`);
    if (u.endsWith('.wasm')) check('the Draco decoder is WebAssembly', body.readUInt32BE(0) === 0x0061736d);
  }
  const missing = await fetch(`${base}/ui/no-such-file.js`);
  check('an unknown /ui/ file is a 404 problem', missing.status === 404 &&
    (missing.headers.get('content-type') || '').startsWith('application/problem+json'), String(missing.status));
  const post = await fetch(`${base}/`, { method: 'POST', body: '{}', headers: { 'Content-Type': 'application/json' } });
  check('POST / is 405', post.status === 405 && post.headers.get('allow') === 'GET, HEAD, OPTIONS', String(post.status));
}

async function main() {
  const daemon = await startDaemon(build);
  const { base } = daemon;
  let context;
  try {
    await waitReady(base);
    await httpChecks(base);

    context = await chromium.launchPersistentContext(tempDir('cambium-web-chromium-'), {
      executablePath: browserPath,
      headless: true,
      args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
        '--disable-background-networking', '--disable-component-update', '--disable-sync'],
      viewport: { width: 1280, height: 800 },
      acceptDownloads: true,
    });
    const page = context.pages()[0] || (await context.newPage());
    page.setDefaultTimeout(120000);
    const errors = [];
    let expectRefusal = false, seenRefusals = 0;
    page.on('pageerror', (e) => errors.push(`pageerror: ${e.message}`));
    page.on('console', (m) => {
      if (m.type() !== 'error') return;
      // The browser logs a refused fetch: only the invalid specs' 400 and 422 are expected.
      if (expectRefusal && /status of 4(00|22)/.test(m.text()) && m.location().url === `${base}/v1/meshes`) ++seenRefusals;
      else errors.push(`console: ${m.text()} (${m.location().url})`);
    });
    page.on('requestfailed', (r) => errors.push(`request failed: ${r.url()} ${r.failure() && r.failure().errorText}`));

    const ready = async (notKey) => {
      await page.waitForFunction((k) => {
        const v = document.getElementById('viewport');
        return v.dataset.state === 'ready' && Number(v.dataset.triangles) > 0 && v.dataset.key !== k;
      }, notKey, { timeout: 120000 });
      return page.evaluate(() => {
        const v = document.getElementById('viewport');
        return { triangles: Number(v.dataset.triangles), leaves: Number(v.dataset.leaves || 0), key: v.dataset.key,
                 spec: document.getElementById('spec').value };
      });
    };

    // 1. The default tree, without a click.
    await page.goto(`${base}/?voxel=${VOXEL}`);
    const first = await ready(undefined);
    check('the page shows a default tree on load', first.triangles > 0, `${first.triangles} triangles`);
    check('the default is a species preset', JSON.parse(first.spec).species === FIRST, first.spec.replace(/\s+/g, ' '));
    // The server's own count for the same body: the page counts what it decoded.
    const meta = await (await fetch(`${base}/v1/meshes`, {
      method: 'POST', headers: { 'Content-Type': 'application/json' }, body: first.spec,
    })).json();
    check('data-triangles is the triangle count of the model', meta.triangles === first.triangles,
      `server ${meta.triangles}, page ${first.triangles}`);
    check('the same key', meta.key === first.key);
    // Its leaves: three.js's GLTFLoader turns each EXT_mesh_gpu_instancing node into an
    // InstancedMesh; the page counts the instances it drew.
    check('the leaves the server placed are drawn as instances', meta.foliage && meta.foliage.leaves > 0 &&
      first.leaves === meta.foliage.leaves, `server ${meta.foliage && meta.foliage.leaves}, page ${first.leaves}`);
    const stats = await page.$$eval('#stats tr', (rows) => Object.fromEntries(rows.map((r) => [r.dataset.stat, r.cells[1].textContent])));
    check('stats: triangles, bytes, timings, cache', stats.triangles.includes(first.triangles.toLocaleString('en-US')) &&
      /KiB|MiB/.test(stats.bytes) && /ms|s/.test(stats.server) && /decode/.test(stats.browser) && stats.cache === 'miss',
      JSON.stringify(stats));

    // meshopt: the same tree decoded by three.js's MeshoptDecoder, the server's triangle count,
    // upright (+Y up, the root node's rotation) and fetched gzipped.
    await page.selectOption('#compression', 'meshopt');
    const mo = await ready(first.key);
    const moMeta = await (await fetch(`${base}/v1/meshes`, {
      method: 'POST', headers: { 'Content-Type': 'application/json' }, body: mo.spec,
    })).json();
    check('meshopt: the body asks for it', JSON.parse(mo.spec).compression === 'meshopt', mo.spec.replace(/\s+/g, ' '));
    check('meshopt: data-triangles is the server\'s triangle count', moMeta.compression === 'meshopt' &&
      moMeta.triangles === mo.triangles && mo.triangles > 0, `server ${moMeta.triangles} (${moMeta.compression}), page ${mo.triangles}`);
    check('meshopt: its compressed leaf instances are drawn too', moMeta.foliage && moMeta.foliage.leaves > 0 &&
      mo.leaves === moMeta.foliage.leaves, `server ${moMeta.foliage && moMeta.foliage.leaves}, page ${mo.leaves}`);
    const moView = await page.evaluate(() => ({ ...document.getElementById('viewport').dataset }));
    check('meshopt: the browser got the gzip copy', Number(moView.transferBytes) > 0 &&
      Number(moView.transferBytes) < Number(moView.bytes), `${moView.transferBytes} bytes transferred for ${moView.bytes}`);
    const moStats = await page.$$eval('#stats tr', (rows) => Object.fromEntries(rows.map((r) => [r.dataset.stat, r.cells[1].textContent])));
    check('meshopt: stats name the codec and the decode time', /meshopt/.test(moStats.bytes) && /decode \d/.test(moStats.browser),
      JSON.stringify(moStats));
    // Upright: the tree's height is along +Y in the loaded scene.
    const upright = await page.evaluate(() => document.getElementById('viewport').dataset.upright);
    check('the tree stands along +Y', upright === 'y', String(upright));
    await page.selectOption('#compression', '');
    await ready(mo.key);

    // The view toggles: wireframe (changes the picture), UV checker, flow trails.
    const png0 = decodePng(await page.locator('#viewport').screenshot());
    const pic0 = picture(png0);
    await page.check('#wireframe');
    const wire = changed(png0, decodePng(await page.locator('#viewport').screenshot()));
    check('wireframe changes the picture', wire > 0.1 * pic0.fraction, `${(wire * 100).toFixed(2)}% of pixels changed`);
    await page.uncheck('#wireframe');
    // The checker itself is looked at on a thick tree at the end (step 7): the preset's
    // twigs and trunk, a few millimetres to centimetres across, are a pixel or two wide at
    // this framing, where the texture's mipmaps average its squares away.
    check('the UV checker is available (blobtree has texture coordinates)', await page.isEnabled('#uv'));
    await page.check('#flow');
    await page.waitForFunction(() => /\d+ trails/.test(document.getElementById('progress').textContent), null, { timeout: 120000 });
    const shownTrails = Number((/([\d,]+) trails/.exec(await page.textContent('#progress'))[1]).replace(/,/g, ''));
    const flow = await (await fetch(`${base}/v1/flows`, {
      method: 'POST', headers: { 'Content-Type': 'application/json' }, body: first.spec,
    })).json();
    const trails = changed(png0, decodePng(await page.locator('#viewport').screenshot()));
    check('flow trails: every trail of POST /v1/flows is drawn', shownTrails > 0 && shownTrails === flow.trails.length &&
      trails > 0.1 * pic0.fraction, `${shownTrails} trails of ${flow.trails.length}; ${(trails * 100).toFixed(2)}% of pixels changed`);
    await page.uncheck('#flow');
    const back = changed(png0, decodePng(await page.locator('#viewport').screenshot()));
    check('with the toggles off the picture is as before', back < 0.02 * pic0.fraction, `${(back * 100).toFixed(3)}% of pixels differ`);


    // Wind: the toggle asks for the wind data ("mesh": {"wind": true}); the wood (_wind)
    // and every leaf mesh (instanced _WIND) carry it, and the vertex shader sways the tree:
    // two pictures 300 ms apart differ, but not at the trunk's base (flex1 = 0 there).
    const viewport = () => page.evaluate(() => ({ ...document.getElementById('viewport').dataset }));
    check('wind: off by default', (await viewport()).wind === 'off' && !(await page.isChecked('#wind')));
    await page.check('#wind');
    const windy = await ready(first.key);
    const windBody = JSON.parse(windy.spec);
    check('wind: the body asks for the wind data', windBody.mesh && windBody.mesh.wind === true, windy.spec.replace(/\s+/g, ' '));
    // What the wind does to the tree on screen (`shown`, from ready()), for `label`.
    const sway = async (label, shown) => {
      const wv = await viewport();
      const [wood, leafMeshes, swaying] = [Number(wv.windWood), Number(wv.windLeaves), Number(wv.windAttributes)];
      check(`${label}: the wood and the leaf instances carry the wind data`, wv.wind === 'on' && wood > 0 && leafMeshes > 0 &&
        swaying === wood + leafMeshes && swaying === Number(wv.meshes) && shown.leaves === first.leaves &&
        shown.triangles === first.triangles,
        `${swaying} of ${wv.meshes} meshes: ${wood} wood, ${leafMeshes} leaf; ${shown.triangles} triangles, ${shown.leaves} leaves`);
      const still0 = decodePng(await page.locator('#viewport').screenshot());
      await page.waitForTimeout(300);
      const still1 = decodePng(await page.locator('#viewport').screenshot());
      const moved = changedIn(still0, still1);
      // where the trunk's base is now: the stats under the viewport may have resized it
      const [bx, by] = (await viewport()).base.split(',').map(Number);
      // the trunk just above the ground, 6 px across and 10 px up (narrow: a tree's lowest
      // branches may hang down to a few pixels beside it)
      const trunkBox = [bx - 3, by - 12, bx + 3, by - 2];
      const trunk = changedIn(still0, still1, ...trunkBox);
      const trunkThere = coveredIn(still0, [0xe9, 0xe6, 0xe0], ...trunkBox);
      check(`${label}: the tree moves`, moved.n > 200, `${moved.n} pixels changed in 300 ms (${(moved.fraction * 100).toFixed(2)}%), ` +
        `in x ${moved.box.x0}..${moved.box.x1}, y ${moved.box.y0}..${moved.box.y1}`);
      check(`${label}: the trunk's base stays still`, trunkThere > 0.3 && trunk.n === 0 && moved.box.y1 < by - 2,
        `base at ${bx},${by}: ${(trunkThere * 100).toFixed(0)}% of the region is the tree, ${trunk.n} pixels changed there; ` +
        `the lowest changed row ${moved.box.y1}`);
      return { w: moved.box.x1 - moved.box.x0, h: moved.box.y1 - moved.box.y0, view: still0.h };
    };
    const dracoBox = await sway('wind', windy);
    // meshopt: its wood node carries the quantization's scale and offset, which the
    // sway is turned into; the same tree moves about as far (not off the screen).
    await page.selectOption('#compression', 'meshopt');
    const windyMo = await ready(windy.key);
    const moBox = await sway('wind (meshopt)', windyMo);
    // the moving pixels' boxes, over the viewport's height (the stats under it may resize it)
    const ratio = ['w', 'h'].map((k) => (moBox[k] / moBox.view) / (dracoBox[k] / dracoBox.view));
    check('wind (meshopt): it sways as far as with Draco', ratio.every((r) => Math.abs(r - 1) < 0.2),
      `the moving pixels' box ${moBox.w}x${moBox.h} px of ${moBox.view}, with Draco ${dracoBox.w}x${dracoBox.h} of ${dracoBox.view}`);
    await page.selectOption('#compression', '');
    await ready(windyMo.key);
    await page.waitForFunction(() => Number(document.getElementById('viewport').dataset.frameMs) > 0, null, { timeout: 30000 });
    const windFrame = Number((await viewport()).frameMs);
    check('wind: the stats show the frame time', /\d ms|\d\.\d+ s/.test(await page.textContent('#stats tr[data-stat="frame"]')),
      await page.textContent('#stats tr[data-stat="frame"]'));
    // A pasted spec with the wind sets the toggle, and without it clears it.
    const withWind = windy.spec;
    await page.fill('#spec', first.spec);
    check('wind: a spec without it clears the toggle', !(await page.isChecked('#wind')));
    await page.fill('#spec', withWind);
    check('wind: a spec with it sets the toggle', await page.isChecked('#wind'));
    await page.uncheck('#wind');
    const calm = await ready(windy.key);
    const calmBody = JSON.parse(calm.spec);
    const cv = await viewport();
    check('wind off: the body no longer has it', !(calmBody.mesh && 'wind' in calmBody.mesh) && calm.key === first.key &&
      cv.wind === 'off' && cv.windAttributes === undefined, `${calm.spec.replace(/\s+/g, ' ')}; data-wind=${cv.wind}`);
    const calm0 = decodePng(await page.locator('#viewport').screenshot());
    await page.waitForTimeout(300);
    const calmMoved = changedIn(calm0, decodePng(await page.locator('#viewport').screenshot()));
    check('wind off: the tree is still', calmMoved.n === 0, `${calmMoved.n} pixels changed in 300 ms`);
    // The frame time without wind: orbit a little (damping renders frame after frame).
    const vb = await page.locator('#viewport').boundingBox();
    await page.mouse.move(vb.x + vb.width / 2, vb.y + vb.height / 2);
    await page.mouse.down();
    for (let i = 1; i <= 10; ++i) await page.mouse.move(vb.x + vb.width / 2 + 4 * i, vb.y + vb.height / 2);
    await page.mouse.up();
    await page.waitForTimeout(500);
    const calmFrame = Number((await viewport()).frameMs);
    console.log(`(frame time in this headless chromium (software WebGL): ${windFrame} ms with wind, ${calmFrame || '?'} ms orbiting without)`);

    // Levels of detail: two levels, each shown with fewer triangles than the base.
    await page.selectOption('#lod', '2');
    const lod = await ready(first.key);
    const levels = await page.$$eval('#lod-show option', (o) => o.map((x) => x.value));
    check('LOD levels are listed', levels.join(',') === '0,1,2', levels.join(','));
    let prevTriangles = lod.triangles;
    for (const level of ['1', '2']) {
      await page.selectOption('#lod-show', level);
      await page.waitForFunction((t) => {
        const v = document.getElementById('viewport');
        return v.dataset.state === 'ready' && Number(v.dataset.triangles) < t;
      }, prevTriangles);
      const t = await page.evaluate(() => Number(document.getElementById('viewport').dataset.triangles));
      check(`LOD level ${level} has fewer triangles`, t > 0 && t < prevTriangles, `${prevTriangles} -> ${t}`);
      prevTriangles = t;
    }
    await page.selectOption('#lod', '0');
    await ready(lod.key);

    // 2. Another species shows another tree.
    await page.selectOption('#species', SECOND);
    const second = await ready(first.key);
    check('a species change shows another tree', second.triangles > 0 && second.triangles !== first.triangles &&
      JSON.parse(second.spec).species === SECOND, `${first.triangles} -> ${second.triangles} triangles`);

    // Thumbnails of both results, from POST /v1/previews.
    await page.waitForFunction(() => {
      const imgs = [...document.querySelectorAll('#recent img')];
      return imgs.length >= 6 && imgs.length === document.querySelectorAll('#recent button').length &&
        imgs.every((i) => i.complete && i.naturalWidth > 0);
    }, null, { timeout: 120000 });
    const thumbs = await page.$$eval('#recent img', (imgs) => imgs.map((i) => i.getAttribute('src')));
    // six results: the first tree, its meshopt answer, both with the wind data (their
    // previews the same: the wind is the .glb's alone), its levels of detail, the second tree
    check('recent results have preview thumbnails', thumbs.length === 6 && thumbs.every((s) => /^\/v1\/assets\/[0-9a-f]{64}\.png$/.test(s)),
      thumbs.join(' '));

    // 3. A screenshot of the canvas is not blank.
    const shot = await page.locator('#viewport').screenshot();
    const pic = picture(decodePng(shot));
    check('the screenshot is not blank', pic.fraction > 0.01 && pic.fraction < 0.95 && pic.colours > 50,
      `${(pic.fraction * 100).toFixed(1)}% of pixels unlike the background, ${pic.colours} colours`);
    if (screenshotOut) {
      fs.mkdirSync(path.dirname(path.resolve(screenshotOut)), { recursive: true });
      await page.screenshot({ path: screenshotOut });
      console.log(`wrote ${screenshotOut}`);
    }

    // 5. Downloads: the GLB on screen, a DRC and a VDB of the same tree.
    const magic = { glb: 'glTF', drc: 'DRACO', vdb: ' BDV' };
    for (const kind of ['glb', 'drc', 'vdb']) {
      const [dl] = await Promise.all([page.waitForEvent('download', { timeout: 120000 }), page.click(`[data-download="${kind}"]`)]);
      const file = await dl.path();
      const head = fs.readFileSync(file).subarray(0, 5).toString('latin1');
      check(`download ${kind.toUpperCase()}`, dl.suggestedFilename() === `${SECOND}-1.${kind}` && head.startsWith(magic[kind]),
        `${dl.suggestedFilename()} ${fs.statSync(file).size} bytes`);
    }

    // 6. An invalid spec: the server's problem shown at the pointer it names.
    const bad = JSON.stringify({
      skeleton: { internodes: [{ id: 0, parent: null, start: [0, 0, 0], end: [0, 0, 1], base_radius: -0.1, tip_radius: 0.05 }] },
      mesh: { voxel_size: 0.05 },
    }, null, 2);
    await page.fill('#spec', bad);
    expectRefusal = true;
    await page.click('#generate');
    await page.waitForSelector('#problem:not([hidden])');
    await page.waitForFunction(() => document.getElementById('viewport').dataset.state === 'error');
    const problem = await page.evaluate(() => {
      const p = document.getElementById('problem');
      const t = document.getElementById('spec');
      return { text: p.textContent, pointer: p.dataset.pointer, selected: t.value.slice(t.selectionStart, t.selectionEnd) };
    });
    check('an invalid spec shows the message at its pointer', problem.pointer === '/skeleton/internodes/0/base_radius' &&
      problem.text.includes('/skeleton/internodes/0/base_radius') && /radius/i.test(problem.text),
      problem.text.replace(/\n/g, ' | '));
    check('the offending value is selected in the editor', problem.selected === '-0.1', JSON.stringify(problem.selected));
    const after = await page.evaluate(() => Number(document.getElementById('viewport').dataset.triangles));
    check('the last good tree stays on screen', after === second.triangles);

    // Not JSON at all: the parser's byte offset, shown as a line and column.
    await page.fill('#spec', '{\n  "species": "quaking-aspen"\n  "seed": 2\n}');
    await page.click('#generate');
    await page.waitForFunction(() => /Malformed JSON/.test(document.getElementById('problem').textContent));
    expectRefusal = false;
    const malformed = await page.textContent('#problem');
    check('malformed JSON shows the line and column', /at line 3, column \d+/.test(malformed), malformed.replace(/\n/g, ' | '));
    console.log(`(the browser logged ${seenRefusals} refused-fetch console message(s) for the 4xx answers, which are expected)`);

    // 7. The UV checker on a tree whose wood is wide on screen (proto/examples/two-branch.json:
    // a trunk of radius 0.5 and a branch of 0.2), its blue squares on the bark.
    await page.fill('#spec', fs.readFileSync(path.join(SOURCE, 'proto/examples/two-branch.json'), 'utf8'));
    await page.click('#generate');
    await ready(second.key);
    const thick0 = picture(decodePng(await page.locator('#viewport').screenshot()));
    await page.check('#uv');
    const uv = picture(decodePng(await page.locator('#viewport').screenshot()));
    check('the UV checker shows its blue squares on the bark', uv.blue > 0.01 * thick0.fraction && thick0.blue < 0.1 * uv.blue,
      `blue pixels ${(thick0.blue * 100).toFixed(2)}% -> ${(uv.blue * 100).toFixed(2)}%`);
    await page.uncheck('#uv');

    check('no page errors or console errors', errors.length === 0, errors.join('\n  '));
  } finally {
    if (context) await context.close();
    daemon.child.kill('SIGTERM');
    await new Promise((r) => (daemon.child.exitCode !== null ? r() : daemon.child.on('exit', r)));
    removeTemps();
  }
}

main().then(
  () => {
    console.log(`${passed} passed, ${failed} failed`);
    process.exit(failed ? 1 : 0);
  },
  (e) => {
    console.error(e && e.stack ? e.stack : e);
    console.log(`${passed} passed, ${failed + 1} failed`);
    removeTemps();
    process.exit(1);
  },
);

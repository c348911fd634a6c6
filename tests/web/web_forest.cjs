'use strict';
// The forest view and the 3D Tiles tileset in a real browser (issue 26 parts 3, 4 and 6):
// Debian's chromium headless through playwright-core, software WebGL, a real cambiumd.
//
// One batch: 40 instances of 3 distinct species trees (white oak, paper birch, Douglas fir,
// seed 1, voxel 0.05, a twentieth of their leaves) in a row 8 m apart along +x, with
// "lod": "auto", impostors of 8 x 8 views of 32 px and "output": "3dtiles".
//  1. /?operation=ID: the viewer's default camera has every instance in view and the
//     viewport reports data-triangles-drawn, data-draw-calls, data-bytes-downloaded once
//     the forest is on screen; what it downloaded is less than all of the batch's level
//     and impostor files.
//  2. The camera at the row's first tree: the near instances draw level 0, the far ones
//     their impostors, and along the row (per distinct tree) what an instance draws never
//     gets finer with distance; the impostors drawn there use a finer atlas mip than from
//     the default camera (or the same where it was already the finest).
//  3. spin(): a measured frame time.
//  4. The tileset (the response's "tileset") in NASA-AMMOS 3d-tiles-renderer (npm,
//     bundled here by esbuild with the viewer's three.js): from above the whole forest and
//     from the row's first tree, every tile loads (no load error), content is drawn, the
//     close view refines to a leaf tile, and the per-instance metadata
//     (EXT_structural_metadata) reads back with a species of the batch.
// Nothing may be logged as an error in either page.
//
// usage: node web_forest.cjs BUILD_DIR
//   CAMBIUM_WEB_SCREENSHOT=FILE also writes the close view's viewport.
const fs = require('node:fs');
const path = require('node:path');
const h = require('./harness.cjs');
const { check } = h;

const chromium = h.loadChromium();
const build = path.resolve(process.argv[2] || 'build');
const browserPath = process.env.CAMBIUM_CHROMIUM || '/usr/bin/chromium';
const screenshotOut = process.env.CAMBIUM_WEB_SCREENSHOT || '';
const SPECIES = ['white-oak', 'paper-birch', 'douglas-fir'];
const N = 40, STEP = 8;

function batchBody() {
  const trees = [];
  for (let i = 0; i < N; ++i)
    trees.push({ species: SPECIES[i % 3], seed: 1, position: [i * STEP, (i % 2) * 3, 0], rotation_z: (i * 37) % 360 });
  return {
    name: 'web_forest row',
    output: '3dtiles',
    defaults: { mesh: { voxel_size: 0.05 }, foliage: { density: 0.05 }, lod: 'auto', impostor: { views: 8, resolution: 32 } },
    trees,
  };
}

async function bundleTilesPage() {
  const esbuild = require(path.join(build, 'web-ui', 'node_modules', 'esbuild'));
  const r = await esbuild.build({
    entryPoints: [path.join(__dirname, 'tiles_page.mjs')],
    bundle: true, format: 'esm', write: false, target: ['es2022'], logLevel: 'silent',
    nodePaths: [path.join(build, 'e2e-tools', 'node_modules'), path.join(build, 'web-ui', 'node_modules')],
  });
  return r.outputFiles[0].text;
}

async function main() {
  const t0 = Date.now();
  const daemon = await h.startDaemon(build);
  const { base } = daemon;
  let context;
  try {
    await h.waitReady(base);
    const { id, response } = await h.runBatch(base, batchBody(), 600);
    console.log(`# batch ${id}: ${response.instances} instances of ${response.unique_trees} trees in ${((Date.now() - t0) / 1000).toFixed(1)} s`);
    const manifest = await (await fetch(base + response.manifest)).json();
    let allBytes = 0;
    for (const t of manifest.trees) {
      for (const l of t.lods) allBytes += l.bytes;
      const imp = await (await fetch(base + t.impostor.asset)).json();
      for (const b of Object.values(imp.part_bytes)) allBytes += b;
    }

    context = await h.launch(chromium, browserPath);
    const { page, errors } = await h.openPage(context);
    // on screen: ready after a frame drawn since `frames`
    const onScreen = (frames) => h.forestOnScreen(page, frames, 300000);
    await page.goto(`${base}/?operation=${id}`);
    const far = await onScreen(-2);
    console.log(`# default camera: ${JSON.stringify(far)}`);
    check('the default camera has every instance in view', Number(far.culled) === 0, `culled ${far.culled}`);
    check('data-triangles-drawn', Number(far.trianglesDrawn) > 0, far.trianglesDrawn);
    check('data-draw-calls', Number(far.drawCalls) > 0 && Number(far.drawCalls) <= 200, far.drawCalls);
    check('the view downloaded less than all level and impostor files', Number(far.bytesDownloaded) > 0 &&
      Number(far.bytesDownloaded) < allBytes, `${far.bytesDownloaded} of ${allBytes} bytes`);
    const mipsFar = await page.evaluate(() => window.cambiumViewer.forest.trees.map((t) => t.impostor.mip));

    // the camera at the row's first tree, looking along the row
    const frames = await page.evaluate(() => window.cambiumViewer.forest.stats.frames);
    await page.evaluate(({ step, n }) => {
      const v = window.cambiumViewer;
      v.controls.target.set(n * step / 2, 3, 0);
      v.camera.position.set(-12, 4, 6);
      v.controls.update();
    }, { step: STEP, n: N });
    const near = await onScreen(frames);
    console.log(`# close camera: ${JSON.stringify(near)}`);
    const levels = near.levels ? near.levels.split(',').map(Number) : [];
    check('near instances draw level 0', levels[0] > 0, near.levels);
    check('far instances draw their impostors', Number(near.impostors) > 0, near.impostors);
    const order = await page.evaluate(() => {
      const f = window.cambiumViewer.forest, cam = window.cambiumViewer.camera.position;
      const rank = (c) => (c === -2 ? 1e9 : c);
      const bad = [];
      for (let t = 0; t < f.trees.length; ++t) {
        const list = f.instances.filter((i) => i.tree === t && i.drawn !== -1)
          .map((i) => ({ d: cam.distanceTo(i.centre) / i.scale, r: rank(i.drawn) })).sort((a, b) => a.d - b.d);
        for (let k = 1; k < list.length; ++k) if (list[k].r < list[k - 1].r) bad.push(`tree ${t}: ${JSON.stringify(list[k - 1])} then ${JSON.stringify(list[k])}`);
      }
      return { bad, mips: f.trees.map((t) => t.impostor.mip) };
    });
    check('what an instance draws never gets finer with distance', order.bad.length === 0, order.bad.slice(0, 3).join('; '));
    check('closer impostors use finer (or the same) atlas mips', order.mips.every((m, t) => m <= mipsFar[t] || mipsFar[t] < 0),
      `default ${mipsFar.join(',')}, close ${order.mips.join(',')}`);
    const ms = await page.evaluate(() => window.cambiumViewer.spin(4));
    check('a measured frame time', ms > 0, `${ms.toFixed(1)} ms`);
    if (screenshotOut) fs.writeFileSync(screenshotOut, await page.locator('#viewport').screenshot());
    check('the forest view logs no error', errors.length === 0, errors.join(' | '));

    // the tileset in 3d-tiles-renderer
    const html = (await (await fetch(`${base}/`)).text());
    const dracoPath = new URL(/name="cambium-draco-path" content="([^"]+)"/.exec(html)[1], `${base}/`).href;
    const js = await bundleTilesPage();
    const tilesPage = await context.newPage();
    const tilesErrors = [];
    tilesPage.on('pageerror', (e) => tilesErrors.push(`pageerror: ${e.message}`));
    tilesPage.on('console', (m) => { if (m.type() === 'error') tilesErrors.push(`console: ${m.text()}`); else if (process.env.CAMBIUM_TILES_DEBUG) console.log('page:', m.type(), m.text()); });
    tilesPage.on('requestfailed', (r) => tilesErrors.push(`request failed: ${r.url()}`));
    await tilesPage.route(`${base}/__tiles/**`, (route) => {
      const u = new URL(route.request().url());
      if (u.pathname.endsWith('.js')) return route.fulfill({ contentType: 'text/javascript', body: js });
      return route.fulfill({ contentType: 'text/html', body: '<!doctype html><body style="margin:0"><script type="module" src="/__tiles/page.js"></script></body>' });
    });
    await tilesPage.goto(`${base}/__tiles/index.html`);
    await tilesPage.waitForFunction(() => window.tilesPageReady === true);
    const tileset = await (await fetch(base + response.tileset)).json();
    const [cx, cy, cz, hx] = tileset.root.boundingVolume.box;
    const views = [
      { position: [cx, cy - 2.2 * hx, cz + 1.2 * hx], target: [cx, cy, cz] },
      { position: [-6, -6, 5], target: [STEP, 0, 4] },
    ];
    const out = await tilesPage.evaluate(async ({ url, draco, v }) => window.runTiles(url, draco, v), { url: base + response.tileset, draco: dracoPath, v: views });
    console.log(`# 3d-tiles-renderer: ${JSON.stringify(out)}`);
    check('3d-tiles-renderer loads the tileset and its contents', out.tilesets >= 1 && out.models >= 1 && out.errors.length === 0,
      `${out.models} models, errors ${out.errors.join('; ')}`);
    check('the tiles draw from above the forest', out.views[0].triangles > 0, JSON.stringify(out.views[0]));
    check('the close view refines to a leaf tile', out.views[1].leaves >= 1 && out.views[1].depth >= 1, JSON.stringify(out.views[1]));
    const row = out.rows[0] && out.rows[0].row;
    check('per-instance metadata reads back', row && SPECIES.includes(row.species) && row.height > 0 && /^[0-9a-f]{64}$/.test(row.skeleton_hash),
      JSON.stringify(out.rows[0]));
    check('the tiles page logs no error', tilesErrors.length === 0, tilesErrors.join(' | '));
  } finally {
    if (context) await context.close();
    await h.stopDaemon(daemon);
    h.removeTemps();
  }
  console.log(`web_forest: ${h.tally.passed} passed, ${h.tally.failed} failed (${((Date.now() - t0) / 1000).toFixed(0)} s)`);
  process.exit(h.tally.failed ? 1 : 0);
}

main().catch((e) => {
  console.error(e);
  h.removeTemps();
  process.exit(1);
});

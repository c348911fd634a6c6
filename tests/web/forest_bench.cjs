'use strict';
// Issue 26's targets, measured (docs/performance.md): the 1,000-instance / 50-distinct
// species forest of `bench_batch --species` (the ten presets, seeds 1-5, voxel 0.02, a
// 200 m square, a tenth of the leaves) through a real cambiumd on a cold cache:
//  1. the batch as it was ("today": leaves, no levels, no impostors) and with
//     "lod": "auto" and "impostor": true, both timed in this run, with the scene's bytes;
//  2. the forest view (/?operation=ID) of the second in chromium (software WebGL, a
//     1280 x 800 window): from its default camera (the whole forest) and from a camera at
//     the forest's edge, 30 m up, looking across it: triangles drawn, draw calls, bytes
//     downloaded (the /v1/ bodies as sent), instances per level, impostors, and frame
//     time (spin(): 8 frames orbiting, half a degree a frame).
// Not a test (no pass or fail): it prints figures.
//
// usage: node forest_bench.cjs BUILD_DIR [--density 0.1]
const { execFileSync } = require('node:child_process');
const fs = require('node:fs');
const os = require('node:os');
const path = require('node:path');
const h = require('./harness.cjs');

const build = path.resolve(process.argv[2] || 'build');
const di = process.argv.indexOf('--density');
const density = di > 0 ? Number(process.argv[di + 1]) : 0.1;
const browserPath = process.env.CAMBIUM_CHROMIUM || '/usr/bin/chromium';

function request(defaults) {
  const file = path.join(os.tmpdir(), `cambium-forest-bench-${process.pid}.json`);
  execFileSync(path.join(build, 'tests/bench/bench_batch'), ['--species', '--defaults', JSON.stringify(defaults), '--write-request', file]);
  const text = fs.readFileSync(file, 'utf8');
  fs.rmSync(file);
  return text;
}

async function sceneBytes(base, response) {
  const res = await fetch(base + response.scene, { method: 'HEAD' });
  return Number(res.headers.get('Content-Length')) || 0;
}

async function main() {
  const today = request({ foliage: { density } });
  const full = request({ foliage: { density }, lod: 'auto', impostor: true });
  const out = {};
  for (const [name, body] of [['today', today], ['lod+impostor', full]]) {
    const daemon = await h.startDaemon(build);  // a cold cache each
    try {
      await h.waitReady(daemon.base);
      const r = await h.runBatch(daemon.base, body, 1800);
      const bytes = await sceneBytes(daemon.base, r.response);
      out[name] = { seconds: r.seconds, sceneBytes: bytes };
      console.log(`${name}: batch ${r.seconds.toFixed(2)} s, scene ${(bytes / 1e6).toFixed(1)} MB, ` +
        `${r.response.unique_trees} distinct trees, ${r.response.instances} instances`);
      if (name !== 'lod+impostor') continue;
      const context = await h.launch(h.loadChromium(), browserPath);
      try {
        const { page, errors } = await h.openPage(context);
        const onScreen = (frames) => h.forestOnScreen(page, frames, 900000);
        const t0 = Date.now();
        await page.goto(`${daemon.base}/?operation=${r.id}`);
        const views = [['default camera', null], ['edge, 30 m up', { position: [0, 30, 115], target: [0, 0, 0] }]];
        for (const [label, cam] of views) {
          if (cam) {
            const frames = await page.evaluate(() => window.cambiumViewer.forest.stats.frames);
            await page.evaluate((c) => {
              const v = window.cambiumViewer;
              v.camera.position.set(...c.position);
              v.controls.target.set(...c.target);
              v.controls.update();
            }, cam);
            var d = await onScreen(frames);
          } else d = await onScreen(-2);
          const ready = (Date.now() - t0) / 1000;
          const ms = await page.evaluate(() => window.cambiumViewer.spin(8));
          console.log(`  view "${label}": ${Number(d.trianglesDrawn).toLocaleString('en-US')} triangles drawn, ${d.drawCalls} draw calls, ` +
            `${(Number(d.bytesDownloaded) / 1e6).toFixed(2)} MB downloaded (all requests ${(Number(d.bytesAll) / 1e6).toFixed(2)} MB), ` +
            `levels [${d.levels}], impostors ${d.impostors}, outside the view ${d.culled}; on screen after ${ready.toFixed(1)} s; ` +
            `frame ${ms.toFixed(0)} ms (software WebGL)`);
        }
        if (errors.length) console.log(`  errors: ${errors.join(' | ')}`);
      } finally {
        await context.close();
      }
    } finally {
      await h.stopDaemon(daemon);
    }
  }
  console.log(`batch with levels and impostors / today: ${(out['lod+impostor'].seconds / out.today.seconds).toFixed(2)}x`);
  h.removeTemps();
}

main().catch((e) => {
  console.error(e);
  h.removeTemps();
  process.exit(1);
});

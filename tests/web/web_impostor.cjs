'use strict';
// The octahedral impostor material (client/web/src/impostor.js, docs/impostors.md) in a
// real browser (Debian's chromium headless through playwright-core, software WebGL): the
// viewer shows a tree's mesh (POST /v1/meshes); the page loads the same tree's impostor
// (POST /v1/impostors, default atlas: 8 x 8 views of 128 px) in the same place and, from
// several camera directions between and on the atlas's views, draws the mesh alone and the
// impostor alone and compares their silhouettes (pixels unlike the background): the
// intersection over the union of the two masks and the ratio of their areas. Then the
// viewer's "impostor beside" toggle, the impostor beside the mesh, lit, for a screenshot;
// and nothing is logged as an error.
//
// The tree is small and thick so that software WebGL draws its mesh fast and its
// silhouette is wider than the views' pixels: proto/examples/two-branch.json's two
// internodes with the white oak's bark, in winter (no leaves).
//
// usage: node web_impostor.cjs BUILD_DIR
//   CAMBIUM_WEB_SCREENSHOT=docs/images/impostor-web.png also writes the page's viewport
//   with the mesh (left) and the impostor (right), of the tree CAMBIUM_WEB_SCREENSHOT_SPEC
//   (a spec, JSON) when given (docs/impostors.md's picture: {"species": "white-oak", "seed": 3}).
//   CAMBIUM_CHROMIUM (default /usr/bin/chromium) names the browser.
const fs = require('node:fs');
const path = require('node:path');
const h = require('./harness.cjs');
const { check } = h;

const chromium = h.loadChromium();
const build = path.resolve(process.argv[2] || 'build');
const SOURCE = path.resolve(__dirname, '..', '..');
const browserPath = process.env.CAMBIUM_CHROMIUM || '/usr/bin/chromium';
const screenshotOut = process.env.CAMBIUM_WEB_SCREENSHOT || '';
const screenshotSpec = process.env.CAMBIUM_WEB_SCREENSHOT_SPEC ? JSON.parse(process.env.CAMBIUM_WEB_SCREENSHOT_SPEC) : null;

const twoBranch = JSON.parse(fs.readFileSync(path.join(SOURCE, 'proto/examples/two-branch.json'), 'utf8'));
const TREE = {
  species: 'white-oak',
  skeleton: twoBranch.skeleton,
  model: { type: 'blobtree' },
  mesh: { voxel_size: 0.03 },
  foliage: { season: 'winter' },
};
// Camera directions (degrees; azimuth about the vertical, elevation above the horizon):
// on one of the atlas's views (azimuth 90 at the horizon: view (7, 7)), near them and
// between them, low and high.
const DIRECTIONS = [[90, 0], [0, 10], [30, 25], [75, 5], [130, 40], [200, 60], [260, 15], [315, 80]];
// The bounds the test asserts: every direction's masks overlap with IoU >= MIN_IOU, areas
// within AREA of each other. Measured (software WebGL, 8 x 8 views of 128 px, a 1280 x
// 800 viewport, the ball filling its height): IoU 0.960 to 0.98 (mean 0.971), areas within
// 1.9% (docs/impostors.md).
const MIN_IOU = 0.93, AREA = 0.05;

async function main() {
  const t0 = Date.now();
  const daemon = await h.startDaemon(build);
  const { base } = daemon;
  let context;
  try {
    await h.waitReady(base);
    context = await h.launch(chromium, browserPath);
    const { page, errors } = await h.openPage(context);
    const viewport = () => page.evaluate(() => ({ ...document.getElementById('viewport').dataset }));
    const ready = async (notKey) => {
      await page.waitForFunction((k) => {
        const v = document.getElementById('viewport');
        return v.dataset.state === 'ready' && Number(v.dataset.triangles) > 0 && v.dataset.key !== k;
      }, notKey, { timeout: 120000 });
      return viewport();
    };
    await page.goto(`${base}/?voxel=0.1`);
    const first = await ready(undefined);
    await page.fill('#spec', JSON.stringify(TREE, null, 2));
    await page.click('#generate');
    const tree = await ready(first.key);
    check('the viewer shows the mesh', Number(tree.triangles) > 1000, `${tree.triangles} triangles`);

    // The impostor, in the tree's place.
    const meta = await page.evaluate(async (spec) => {
      const v = window.cambiumViewer;
      const mesh = await v.impostor.loadImpostor(location.origin, { ...spec, impostor: true });
      v.view.group.updateMatrixWorld(true);
      mesh.matrixAutoUpdate = false;
      mesh.matrix.copy(v.view.group.matrixWorld);
      mesh.visible = false;
      v.scene.add(mesh);
      window.testImpostor = mesh;
      return mesh.userData.impostor;
    }, TREE);
    check('the impostor\'s metadata: 8 x 8 views of 128 px, both atlases', meta.views === 8 && meta.resolution === 128 &&
      meta.atlas === 1024 && /\.png$/.test(meta.images.color) && /\.png$/.test(meta.images.normal_depth),
      `key ${meta.key.slice(0, 12)}, ball radius ${meta.sphere.radius.toFixed(3)}, coverage ${meta.coverage}`);

    // Silhouettes: the mesh alone, then the impostor alone, from each direction; masks
    // compared in the page (gl.readPixels right after the render).
    const results = await page.evaluate(({ dirs }) => {
      const v = window.cambiumViewer;
      const { scene, camera, renderer, view } = v;
      const imp = window.testImpostor;
      const hidden = [];
      for (const o of scene.children)
        if (o !== view.group && o !== imp && o !== camera && !o.isLight && o.visible) {
          hidden.push(o);
          o.visible = false;
        }
      const centre = new camera.position.constructor(...imp.userData.impostor.sphere.centre).applyMatrix4(imp.matrix);
      const r = imp.userData.impostor.sphere.radius;
      const gl = renderer.getContext();
      const w = gl.drawingBufferWidth, hgt = gl.drawingBufferHeight;
      const hex = scene.background.getHex();  // sRGB, as drawn
      const bgb = [(hex >> 16) & 255, (hex >> 8) & 255, hex & 255];
      const px = new Uint8Array(w * hgt * 4);
      const mask = () => {
        renderer.render(scene, camera);
        gl.readPixels(0, 0, w, hgt, gl.RGBA, gl.UNSIGNED_BYTE, px);
        const m = new Uint8Array(w * hgt);
        for (let i = 0; i < w * hgt; ++i)
          m[i] = Math.abs(px[4 * i] - bgb[0]) + Math.abs(px[4 * i + 1] - bgb[1]) + Math.abs(px[4 * i + 2] - bgb[2]) > 30 ? 1 : 0;
        return m;
      };
      const saved = { pos: camera.position.clone(), near: camera.near, far: camera.far };
      const out = [];
      for (const [az, el] of dirs) {
        const a = az * Math.PI / 180, e = el * Math.PI / 180;
        // the service frame's direction (cos e sin a, -cos e cos a, sin e) in y-up
        const d = new camera.position.constructor(Math.cos(e) * Math.sin(a), Math.sin(e), Math.cos(e) * Math.cos(a));
        const dist = r / Math.sin(camera.fov / 2 * Math.PI / 180) * 1.05;
        camera.position.copy(centre).addScaledVector(d, dist);
        camera.near = dist / 50;
        camera.far = dist * 4;
        camera.lookAt(centre);
        camera.updateProjectionMatrix();
        camera.updateMatrixWorld(true);
        view.group.visible = true;
        imp.visible = false;
        const mm = mask();
        view.group.visible = false;
        imp.visible = true;
        const mi = mask();
        let a1 = 0, a2 = 0, both = 0;
        for (let i = 0; i < mm.length; ++i) {
          a1 += mm[i];
          a2 += mi[i];
          both += mm[i] & mi[i];
        }
        out.push({ az, el, mesh: a1, impostor: a2, iou: both / Math.max(1, a1 + a2 - both), pixels: w * hgt });
      }
      camera.position.copy(saved.pos);
      camera.near = saved.near;
      camera.far = saved.far;
      camera.updateProjectionMatrix();
      view.group.visible = true;
      imp.visible = false;
      for (const o of hidden) o.visible = true;
      return out;
    }, { dirs: DIRECTIONS });
    let worstIou = 1, worstArea = 0;
    for (const r of results) {
      const area = Math.abs(r.impostor - r.mesh) / Math.max(1, r.mesh);
      worstIou = Math.min(worstIou, r.iou);
      worstArea = Math.max(worstArea, area);
      check(`silhouette from azimuth ${r.az}, elevation ${r.el}: IoU >= ${MIN_IOU}, areas within ${AREA * 100}%`,
        r.mesh > 2000 && r.mesh < 0.6 * r.pixels && r.iou >= MIN_IOU && area <= AREA,
        `of ${r.pixels} px: mesh ${r.mesh} px, impostor ${r.impostor} px, IoU ${r.iou.toFixed(3)}, area ${(100 * (r.impostor / r.mesh - 1)).toFixed(1)}%`);
    }
    console.log(`(silhouettes over ${results.length} directions: IoU min ${worstIou.toFixed(3)}, mean ` +
      `${(results.reduce((s, r) => s + r.iou, 0) / results.length).toFixed(3)}; worst area difference ${(100 * worstArea).toFixed(1)}%)`);

    // The viewer's own toggle: "impostor beside" shows the same impostor (its key) to the
    // right of the tree, and takes it away again.
    await page.check('#impostor');
    await page.waitForFunction(() => !!document.getElementById('viewport').dataset.impostor, null, { timeout: 120000 });
    const shown = await page.evaluate(() => {
      const v = window.cambiumViewer, m = v.view.impostor;
      return { key: document.getElementById('viewport').dataset.impostor, inScene: !!m && m.parent === v.scene && m.visible,
        dx: m ? m.matrix.elements[12] - v.view.group.matrixWorld.elements[12] : 0, r: m ? m.userData.impostor.sphere.radius : 0 };
    });
    check('the "impostor beside" toggle shows the tree\'s impostor beside it', shown.key === meta.key && shown.inScene &&
      Math.abs(shown.dx - 2.2 * shown.r) < 1e-6 * shown.r, JSON.stringify(shown));
    await page.uncheck('#impostor');
    const gone = await page.evaluate(() => ({ key: document.getElementById('viewport').dataset.impostor,
      left: window.cambiumViewer.scene.children.filter((o) => o.name === 'impostor' && o !== window.testImpostor).length }));
    check('unchecked: the impostor is gone', gone.key === undefined && gone.left === 0, JSON.stringify(gone));

    // Beside the mesh, lit: the picture for the docs (of CAMBIUM_WEB_SCREENSHOT_SPEC's tree
    // when given: the mesh in the viewer, its impostor loaded as above).
    if (screenshotSpec) {
      await page.fill('#spec', JSON.stringify(screenshotSpec, null, 2));
      await page.click('#generate');
      await ready(tree.key);
      await page.evaluate(async (spec) => {
        const v = window.cambiumViewer;
        v.scene.remove(window.testImpostor);
        const mesh = await v.impostor.loadImpostor(location.origin, { ...spec, impostor: spec.impostor || true });
        mesh.matrixAutoUpdate = false;
        v.scene.add(mesh);
        window.testImpostor = mesh;
      }, screenshotSpec);
    }
    await page.evaluate(() => {
      const v = window.cambiumViewer;
      const imp = window.testImpostor;
      const r = imp.userData.impostor.sphere.radius;
      imp.matrix.copy(v.view.group.matrixWorld).premultiply(new v.camera.matrix.constructor().makeTranslation(1.6 * r, 0, 0));
      imp.visible = true;
      const c = new v.camera.position.constructor(...imp.userData.impostor.sphere.centre);
      c.x += 0.8 * r;
      v.controls.target.copy(c);
      // far enough that a texel of the atlas is about a pixel on screen (impostors stand
      // in for distant trees): the ball's 2 r at about resolution px
      const dist = 2 * r / (imp.userData.impostor.resolution * 1.4) * v.renderer.domElement.height / (2 * Math.tan(v.camera.fov * Math.PI / 360)) + r;
      v.camera.position.set(c.x + 0.05 * dist, c.y + 0.12 * dist, c.z + dist);
      v.camera.near = 0.05 * r;
      v.camera.far = 4 * dist;
      v.camera.updateProjectionMatrix();
      v.controls.update();
      v.renderer.render(v.scene, v.camera);
    });
    await page.waitForTimeout(500);
    // the middle of the viewport: both trees
    const box = await page.locator('#viewport').boundingBox();
    const clip = { x: box.x + box.width / 2 - 260, y: box.y + box.height / 2 - 150, width: 520, height: 300 };
    const shotPng = await page.screenshot({ clip });
    const shot = h.decodePng(shotPng);
    let covered = 0;
    for (let i = 0; i < shot.w * shot.h; ++i) {
      const o = i * shot.bpp;
      if (Math.abs(shot.px[o] - 0xe9) + Math.abs(shot.px[o + 1] - 0xe6) + Math.abs(shot.px[o + 2] - 0xe0) > 30) ++covered;
    }
    check('the impostor beside the mesh is drawn', covered > 0.02 * shot.w * shot.h, `${(100 * covered / (shot.w * shot.h)).toFixed(1)}% of the viewport`);
    if (screenshotOut) {
      fs.writeFileSync(path.resolve(SOURCE, screenshotOut), shotPng);
      console.log(`(screenshot: ${screenshotOut})`);
    }
    check('no console errors, no failed requests', errors.length === 0, errors.join('; '));
  } finally {
    if (context) await context.close();
    await h.stopDaemon(daemon);
    h.removeTemps();
  }
  console.log(`web_impostor: ${h.tally.passed} passed, ${h.tally.failed} failed (${((Date.now() - t0) / 1000).toFixed(0)} s)`);
  process.exit(h.tally.failed ? 1 : 0);
}

main().catch((e) => {
  console.error(e);
  h.removeTemps();
  process.exit(1);
});

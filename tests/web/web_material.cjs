'use strict';
// The viewer and "material": {"type": "bark"} in a real browser (Debian's chromium headless
// through playwright-core, software WebGL): the "bark material" toggle asks for the bark
// maps; the page keeps the GLB's own PBR material (base colour, normal and ORM maps with
// their KHR_texture_transform scale) instead of its plain one, the trunk shows the
// texture, the UV checker swaps the base colour map and gives it back, the wireframe and
// the wind work on it, a pasted spec sets and clears the toggle, turning it off shows the
// plain tree again, and nothing is logged as an error.
//
// The tree is small and thick so that software WebGL draws it fast and its trunk is wide
// on screen: proto/examples/two-branch.json's two internodes (a trunk of radius 0.5 m)
// with the white oak's bark, in winter (no leaves).
//
// usage: node web_material.cjs BUILD_DIR
//   CAMBIUM_WEB_SCREENSHOT=docs/images/web-viewer-bark.png also writes a page screenshot
//   of the bark-material tree, the camera closer to the trunk.
//   CAMBIUM_CHROMIUM (default /usr/bin/chromium) names the browser.
const fs = require('node:fs');
const path = require('node:path');
const h = require('./harness.cjs');
const { check, decodePng, glbJson } = h;

const chromium = h.loadChromium();
const build = path.resolve(process.argv[2] || 'build');
const SOURCE = path.resolve(__dirname, '..', '..');
const browserPath = process.env.CAMBIUM_CHROMIUM || '/usr/bin/chromium';
const screenshotOut = process.env.CAMBIUM_WEB_SCREENSHOT || '';
const BACKGROUND = [0xe9, 0xe6, 0xe0];

const twoBranch = JSON.parse(fs.readFileSync(path.join(SOURCE, 'proto/examples/two-branch.json'), 'utf8'));
const PLAIN = {
  species: 'white-oak',  // the bark's colours and features
  skeleton: twoBranch.skeleton,
  model: { type: 'blobtree' },
  mesh: { voxel_size: 0.03 },
  foliage: { season: 'winter' },
};

// Luminance statistics of the pixels inside [x0, x1) x [y0, y1): their mean and standard
// deviation (0..255), the mean absolute difference between horizontal and vertical
// neighbours (texture: high frequencies, where the plain material's shading is smooth),
// and the fraction of pixels unlike the background.
function luminance(png, x0, y0, x1, y1) {
  const lum = (x, y) => {
    const o = (y * png.w + x) * png.bpp;
    return 0.2126 * png.px[o] + 0.7152 * png.px[o + 1] + 0.0722 * png.px[o + 2];
  };
  let n = 0, sum = 0, sum2 = 0, dn = 0, dsum = 0, covered = 0;
  for (let y = y0; y < y1; ++y)
    for (let x = x0; x < x1; ++x) {
      const l = lum(x, y);
      ++n, sum += l, sum2 += l * l;
      const o = (y * png.w + x) * png.bpp;
      const bg = Math.abs(png.px[o] - BACKGROUND[0]) + Math.abs(png.px[o + 1] - BACKGROUND[1]) + Math.abs(png.px[o + 2] - BACKGROUND[2]);
      if (bg > 30) ++covered;
      if (x + 1 < x1) ++dn, dsum += Math.abs(lum(x + 1, y) - l);
      if (y + 1 < y1) ++dn, dsum += Math.abs(lum(x, y + 1) - l);
    }
  const mean = sum / n;
  return { mean, std: Math.sqrt(Math.max(0, sum2 / n - mean * mean)), grain: dsum / Math.max(1, dn), covered: covered / n };
}

// Fraction of pixels that differ (by more than 30 in r + g + b) between two pictures.
function changed(a, b) {
  if (a.w !== b.w || a.h !== b.h) return 1;
  let n = 0;
  for (let i = 0; i < a.w * a.h; ++i) {
    const o = i * a.bpp;
    if (Math.abs(a.px[o] - b.px[o]) + Math.abs(a.px[o + 1] - b.px[o + 1]) + Math.abs(a.px[o + 2] - b.px[o + 2]) > 30) ++n;
  }
  return n / (a.w * a.h);
}

// The fraction of blue pixels (the UV checker's; bark and background are warm) inside
// [x0, x1) x [y0, y1).
function blueFraction(png, x0, y0, x1, y1) {
  let n = 0;
  for (let y = y0; y < y1; ++y)
    for (let x = x0; x < x1; ++x) {
      const o = (y * png.w + x) * png.bpp;
      if (png.px[o + 2] > png.px[o] + 40) ++n;
    }
  return n / Math.max(1, (x1 - x0) * (y1 - y0));
}

// The fraction of pixels unlike the background: the tree (and a grid line or two).
function treeFraction(png) {
  return luminance(png, 0, 0, png.w, png.h).covered;
}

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
      try {
        await page.waitForFunction((k) => {
          const v = document.getElementById('viewport');
          return v.dataset.state === 'ready' && Number(v.dataset.triangles) > 0 && v.dataset.key !== k;
        }, notKey, { timeout: 120000 });
      } catch (e) {
        const problem = await page.textContent('#problem').catch(() => '');
        throw new Error(`no new tree: ${JSON.stringify(await viewport())}, problem "${problem}", errors ${errors.join('; ')}`);
      }
      return { ...(await viewport()), spec: await page.inputValue('#spec') };
    };
    const shoot = async () => decodePng(await page.locator('#viewport').screenshot());
    // The middle of the trunk on screen, below the branch (at 1.9 m): its axis from 0.3 m
    // to 1.5 m up, 0.2 m either side of it (the trunk's radius is 0.5 to 0.4 there), as
    // CSS pixels of the viewport.
    const trunkBox = () => page.evaluate(() => {
      const { camera, view } = window.cambiumViewer;
      const el = document.getElementById('viewport');
      const pts = [];
      view.group.updateMatrixWorld(true);
      for (const [x, z] of [[-0.2, 0.3], [0.2, 0.3], [-0.2, 1.5], [0.2, 1.5]]) {
        // the tree's frame (z up) -> the world's (y up), as the GLB's root node turns it
        const p = view.group.localToWorld(new camera.position.constructor(x, z, 0)).project(camera);
        pts.push([(p.x + 1) / 2 * el.clientWidth, (1 - p.y) / 2 * el.clientHeight]);
      }
      const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
      return [Math.ceil(Math.min(...xs)), Math.ceil(Math.min(...ys)), Math.floor(Math.max(...xs)), Math.floor(Math.max(...ys))];
    });
    // What the page's wood meshes are drawn with (page evaluation of the scene).
    const materials = () => page.evaluate(() => window.cambiumViewer.view.meshes.map((m) => {
      const mat = m.material, tex = (t) => (t ? { w: t.image && t.image.width, h: t.image && t.image.height,
        repeat: [t.repeat.x, t.repeat.y], channel: t.channel, colorSpace: t.colorSpace, kept: !!m.userData.kept && t === m.userData.kept.map } : null);
      return { type: mat.type, map: tex(mat.map), normalMap: tex(mat.normalMap), roughnessMap: tex(mat.roughnessMap),
        metalnessMap: tex(mat.metalnessMap), aoMap: tex(mat.aoMap), wireframe: mat.wireframe, vertexColors: mat.vertexColors,
        uv: !!m.geometry.attributes.uv, wind: !!m.geometry.attributes._wind, color: mat.color.getHexString() };
    }));

    // The first tree the page shows on load (a preset), then the small plain tree.
    await page.goto(`${base}/?voxel=0.1`);
    const first = await ready(undefined);
    page.setDefaultTimeout(30000);
    check('the bark material toggle is off on load', !(await page.isChecked('#material')) && first.material === 'plain',
      `data-material=${first.material}`);
    await page.fill('#spec', JSON.stringify(PLAIN, null, 2));
    await page.click('#generate');
    const plain = await ready(first.key);
    const plainMats = await materials();
    check('plain: the viewer\'s own material, no maps', plain.material === 'plain' && plainMats.length > 0 &&
      plainMats.every((m) => !m.map && !m.normalMap && !m.roughnessMap), JSON.stringify(plainMats));
    const box = await trunkBox();
    const plainPng = await shoot();
    const plainLum = luminance(plainPng, ...box);

    // The toggle: the body asks for the bark maps; the answer's material is kept.
    await page.check('#material');
    const bark = await ready(plain.key);
    const barkBody = JSON.parse(bark.spec);
    check('bark: the body asks for "material": {"type": "bark"}', barkBody.material && barkBody.material.type === 'bark' &&
      barkBody.species === 'white-oak' && Object.keys(barkBody.material).length === 1, bark.spec.replace(/\s+/g, ' '));
    const res = await fetch(`${base}/v1/meshes`, { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: bark.spec });
    const meta = await res.json();
    const gltf = glbJson(Buffer.from(await (await fetch(`${base}${meta.asset}`)).arrayBuffer()));
    const barkMat = gltf.materials.find((m) => m.pbrMetallicRoughness && m.pbrMetallicRoughness.baseColorTexture);
    const scale = barkMat ? barkMat.pbrMetallicRoughness.baseColorTexture.extensions.KHR_texture_transform.scale : null;
    const size = barkMat ? gltf.images.length : 0;
    check('bark: the GLB has the bark material (the server\'s part)', meta.key === bark.key && !!barkMat && !!scale &&
      barkMat.normalTexture && barkMat.occlusionTexture && barkMat.pbrMetallicRoughness.metallicRoughnessTexture,
      `${size} images, KHR_texture_transform scale ${JSON.stringify(scale)}`);
    const barkMats = await materials();
    const wood = barkMats.filter((m) => m.uv);
    const near = (a, b) => Math.abs(a - b) < 1e-4 * Math.max(1, Math.abs(b));
    check('bark: the wood keeps the GLB\'s maps (base colour in sRGB, normal, ORM as roughness, metalness and occlusion)',
      wood.length > 0 && wood.every((m) => m.map && m.map.kept && m.map.colorSpace === 'srgb' && m.normalMap &&
        m.roughnessMap && m.metalnessMap && m.aoMap && m.map.w === 512 && m.map.h === 512 && m.normalMap.w === 512 &&
        m.roughnessMap.w === 512 && m.map.channel === 0),
      JSON.stringify(wood[0]));
    check('bark: every map has the KHR_texture_transform scale of the GLB', !!scale && wood.every((m) =>
      ['map', 'normalMap', 'roughnessMap', 'aoMap'].every((k) => m[k] && near(m[k].repeat[0], scale[0]) && near(m[k].repeat[1], scale[1]))),
      `GLB ${JSON.stringify(scale)}, page ${JSON.stringify(wood[0] && wood[0].map && wood[0].map.repeat)}`);
    check('bark: data-material and the maps\' sizes', bark.material === 'bark' && Number(bark.materialMeshes) === wood.length &&
      /map 512x512/.test(bark.materialMaps) && /normalMap 512x512/.test(bark.materialMaps) &&
      /roughnessMap 512x512/.test(bark.materialMaps) && /aoMap 512x512/.test(bark.materialMaps),
      `data-material=${bark.material}, ${bark.materialMeshes} meshes: ${bark.materialMaps}`);
    const stat = await page.textContent('#stats tr[data-stat="material"] td').catch(() => '');
    check('bark: a stats row names the maps', /^bark: base colour 512×512, normal 512×512, ORM 512×512/.test(stat), stat);
    console.log(`(triangles: ${plain.triangles} plain, ${bark.triangles} with the bark, which implies "uv": "flow" and its dense mesh)`);

    // The trunk shows the texture: its luminance varies more, and from pixel to pixel.
    const barkPng = await shoot();
    const box2 = await trunkBox();
    const barkLum = luminance(barkPng, ...box2);
    check('the trunk region is all trunk', plainLum.covered > 0.98 && barkLum.covered > 0.98 && box[2] - box[0] >= 20 &&
      box[3] - box[1] >= 40, `box ${box.join(',')} (${box[2] - box[0]}x${box[3] - box[1]} px): ` +
      `${(plainLum.covered * 100).toFixed(1)}% / ${(barkLum.covered * 100).toFixed(1)}% not background`);
    check('bark: the trunk shows texture variation (luminance std and pixel-to-pixel grain over the plain material\'s)',
      barkLum.std > 1.5 * plainLum.std && barkLum.grain > 3 * plainLum.grain,
      `std ${plainLum.std.toFixed(2)} -> ${barkLum.std.toFixed(2)}, neighbour difference ${plainLum.grain.toFixed(2)} -> ` +
      `${barkLum.grain.toFixed(2)}, mean ${plainLum.mean.toFixed(1)} -> ${barkLum.mean.toFixed(1)}`);

    // The UV checker swaps the base colour map for a while, and gives the bark's back.
    await page.check('#uv');
    const checkerPng = await shoot();
    const withChecker = await materials();
    const blueBark = blueFraction(barkPng, ...box2), blueChecker = blueFraction(checkerPng, ...(await trunkBox()));
    check('bark + UV checker: the checker replaces the base colour map, the other maps stay',
      withChecker.filter((m) => m.uv).every((m) => m.map && !m.map.kept && m.map.w === 64 && m.normalMap && m.roughnessMap) &&
      blueChecker > 0.03 && blueBark < 0.001,
      `blue pixels on the trunk ${(blueBark * 100).toFixed(2)}% -> ${(blueChecker * 100).toFixed(2)}%`);
    await page.uncheck('#uv');
    const back = await materials();
    const backPng = await shoot();
    check('bark: the UV checker off gives the bark map back', back.filter((m) => m.uv).every((m) => m.map && m.map.kept) &&
      changed(barkPng, backPng) < 0.001, `${(changed(barkPng, backPng) * 100).toFixed(3)}% of pixels differ from before`);

    // Wireframe on the kept material.
    await page.check('#wireframe');
    const wire = await materials();
    const wirePng = await shoot();
    const tree = treeFraction(barkPng);
    check('bark + wireframe: drawn as lines', wire.every((m) => m.wireframe) && changed(barkPng, wirePng) > 0.2 * tree,
      `${(changed(barkPng, wirePng) * 100).toFixed(1)}% of pixels changed, the tree covers ${(tree * 100).toFixed(1)}%`);
    await page.uncheck('#wireframe');

    // Wind: the kept material sways (its onBeforeCompile patched), maps and all.
    await page.check('#wind');
    const windy = await ready(bark.key);
    const windBody = JSON.parse(windy.spec);
    const windMats = await materials();
    check('bark + wind: the body has both, the wood keeps its maps and carries _wind',
      windBody.material && windBody.material.type === 'bark' && windBody.mesh.wind === true && windy.material === 'bark' &&
      Number(windy.windWood) > 0 && windMats.filter((m) => m.uv).every((m) => m.map && m.map.kept && m.wind),
      `data-wind-wood=${windy.windWood}, data-material=${windy.material}`);
    const w0 = await shoot();
    await page.waitForTimeout(400);
    const w1 = await shoot();
    const swayed = changed(w0, w1);
    const windLum = luminance(w0, ...(await trunkBox()));
    check('bark + wind: the tree moves and its trunk keeps the texture', swayed > 0.0005 && windLum.grain > 3 * plainLum.grain,
      `${(swayed * 100).toFixed(3)}% of pixels changed in 400 ms; trunk grain ${windLum.grain.toFixed(2)}`);
    // the page renders every frame while the wind blows: the frame time of the bark material
    await page.waitForFunction(() => Number(document.getElementById('viewport').dataset.frameMs) > 0, null, { timeout: 60000 });
    const barkFrame = Number((await viewport()).frameMs);
    await page.uncheck('#wind');
    await ready(windy.key);

    // A pasted spec sets and clears the toggle.
    await page.fill('#spec', JSON.stringify(PLAIN, null, 2));
    check('a spec without "material" clears the toggle', !(await page.isChecked('#material')));
    await page.fill('#spec', JSON.stringify({ ...PLAIN, material: { type: 'bark', resolution: 256 } }, null, 2));
    check('a spec with "material": {"type": "bark"} sets it', await page.isChecked('#material'));
    await page.fill('#spec', JSON.stringify({ ...PLAIN, material: { type: 'plain' } }, null, 2));
    check('a spec with "material": {"type": "plain"} clears it', !(await page.isChecked('#material')));
    // Its own resolution is kept by the other controls and shown.
    await page.fill('#spec', JSON.stringify({ ...PLAIN, material: { type: 'bark', resolution: 256 } }, null, 2));
    await page.selectOption('#junction', 'smooth');
    const small = await ready(bark.key);
    check('another control keeps the pasted material\'s resolution', JSON.parse(small.spec).material.resolution === 256 &&
      small.material === 'bark' && /map 256x256/.test(small.materialMaps), `${small.materialMaps}`);
    await page.fill('#spec', JSON.stringify({ ...PLAIN, material: { type: 'bark' } }, null, 2));
    await page.click('#generate');
    const again = await ready(small.key);
    check('the same body again: the same key as the toggle\'s', again.key === bark.key, `${again.key} vs ${bark.key}`);

    // With the geometric bark too ("bark": {"surface": "both"}): its COLOR_0 multiplies the
    // base colour map (GLTFLoader's vertexColors on the kept material).
    await page.selectOption('#bark', 'both');
    const both = await ready(again.key);
    const bothMats = (await materials()).filter((m) => m.uv);
    const bothLum = luminance(await shoot(), ...(await trunkBox()));
    check('bark maps + geometric bark: the kept material takes the vertex colours', both.material === 'bark' &&
      bothMats.length > 0 && bothMats.every((m) => m.map && m.map.kept && m.vertexColors && m.normalMap) &&
      bothLum.grain > 3 * plainLum.grain, `${JSON.stringify(bothMats[0])}; trunk grain ${bothLum.grain.toFixed(2)}`);
    await page.selectOption('#bark', '');
    await ready(both.key);

    // Off: the plain tree again, its key and its look.
    await page.uncheck('#material');
    const off = await ready(again.key);
    const offBody = JSON.parse(off.spec);
    const offMats = await materials();
    check('off: the body has no "material", the plain tree\'s key', !('material' in offBody) && off.key === plain.key,
      `${off.key} vs ${plain.key}`);
    check('off: the viewer\'s own material again', off.material === 'plain' && off.materialMaps === undefined &&
      offMats.every((m) => !m.map && !m.normalMap), JSON.stringify(offMats[0]));
    // (the viewport's height follows the stats and the thumbnails under it: the trunk's
    // region, not the whole picture, is compared)
    const offPng = await shoot();
    const offLum = luminance(offPng, ...(await trunkBox()));
    check('off: the trunk looks as the plain one again', Math.abs(offLum.mean - plainLum.mean) < 3 &&
      offLum.grain < 2 * plainLum.grain + 0.2 && offLum.std < 2 * plainLum.std + 1,
      `mean ${plainLum.mean.toFixed(1)} / ${offLum.mean.toFixed(1)}, std ${plainLum.std.toFixed(2)} / ${offLum.std.toFixed(2)}, ` +
      `grain ${plainLum.grain.toFixed(2)} / ${offLum.grain.toFixed(2)} (plain / off); pictures ${plainPng.w}x${plainPng.h}, ${offPng.w}x${offPng.h}`);

    if (screenshotOut) {
      // the bark again, the camera closer to the trunk: the texture at a readable scale
      await page.check('#material');
      await ready(off.key);
      await page.evaluate(() => {
        const { camera, controls } = window.cambiumViewer;
        camera.position.sub(controls.target).multiplyScalar(0.78).add(controls.target);
        controls.update();
      });
      await page.waitForTimeout(1500);
      fs.mkdirSync(path.dirname(path.resolve(screenshotOut)), { recursive: true });
      await page.screenshot({ path: screenshotOut });
      console.log(`wrote ${screenshotOut}`);
    }

    console.log(`(frame time with the bark material and the wind in this chromium (software WebGL): ${barkFrame.toFixed(0)} ms)`);
    check('no page errors or console errors', errors.length === 0, errors.join('\n  '));
    console.log(`(the trunk region ${box.join(',')}: plain std ${plainLum.std.toFixed(2)} grain ${plainLum.grain.toFixed(2)}; ` +
      `bark std ${barkLum.std.toFixed(2)} grain ${barkLum.grain.toFixed(2)}; ${((Date.now() - t0) / 1000).toFixed(1)} s)`);
  } finally {
    if (context) await context.close();
    await h.stopDaemon(daemon);
    h.removeTemps();
  }
}

main().then(
  () => {
    console.log(`${h.tally.passed} passed, ${h.tally.failed} failed`);
    process.exit(h.tally.failed ? 1 : 0);
  },
  (e) => {
    console.error(e && e.stack ? e.stack : e);
    console.log(`${h.tally.passed} passed, ${h.tally.failed + 1} failed`);
    h.removeTemps();
    process.exit(1);
  },
);

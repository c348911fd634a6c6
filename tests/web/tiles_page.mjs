// The page web_forest.cjs loads a batch's 3D Tiles tileset in (issue 26 part 3): NASA-AMMOS
// 3d-tiles-renderer (npm, tests/e2e) over three.js, Draco through the viewer's decoder,
// structural metadata read by its GLTFExtensionsPlugin. Bundled by esbuild at test time.
import * as THREE from 'three';
import { DRACOLoader } from 'three/addons/loaders/DRACOLoader.js';
import { TilesRenderer } from '3d-tiles-renderer';
import { GLTFExtensionsPlugin } from '3d-tiles-renderer/plugins';

const frame = () => new Promise((r) => requestAnimationFrame(r));

// Loads `url` and draws it from `views` (each {position, target}, tileset frame: z up),
// each until nothing is left to load; resolves to what was drawn and loaded.
window.runTiles = async (url, dracoPath, views) => {
  const renderer = new THREE.WebGLRenderer();
  renderer.setSize(800, 600);
  document.body.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2));
  const camera = new THREE.PerspectiveCamera(60, 800 / 600, 0.5, 10000);
  camera.up.set(0, 0, 1);
  const tiles = new TilesRenderer(url);
  const draco = new DRACOLoader();
  draco.setDecoderPath(dracoPath);
  tiles.registerPlugin(new GLTFExtensionsPlugin({ dracoLoader: draco, metadata: true }));
  // geometric errors are the levels' measured deviations (metres); refine where one
  // projects to more than a pixel, the rule the manifest's switch distances use
  tiles.errorTarget = 1;
  tiles.setCamera(camera);
  tiles.setResolutionFromRenderer(camera, renderer);
  scene.add(tiles.group);
  const out = { models: 0, errors: [], tilesets: 0, rows: [], views: [] };
  tiles.addEventListener('load-tileset', () => ++out.tilesets);
  tiles.addEventListener('load-error', (e) => out.errors.push(`${e.url}: ${e.error && e.error.message}`));
  tiles.addEventListener('load-model', ({ scene: s }) => {
    ++out.models;
    const md = s.userData.structuralMetadata;
    if (md && out.rows.length < 4) {
      try {
        out.rows.push({ info: md.getPropertyTableInfo(null), row: md.getPropertyTableData([0], [0], [])[0] });
      } catch (e) {
        out.errors.push(`metadata: ${e.message}`);
      }
    }
  });
  for (const v of views) {
    camera.position.set(...v.position);
    camera.lookAt(new THREE.Vector3(...v.target));
    camera.updateMatrixWorld();
    let quiet = 0;
    // until nothing is queued, downloading or parsing for 5 frames (loadProgress does not
    // count the parsing), at most 3 minutes
    const t0 = performance.now();
    for (let i = 0; performance.now() - t0 < 180000 && (quiet < 5 || i < 20); ++i) {
      tiles.update();
      renderer.render(scene, camera);
      const st = tiles.stats;
      quiet = out.tilesets > 0 && tiles.loadProgress === 1 && st.queued + st.downloading + st.parsing === 0 ? quiet + 1 : 0;
      await frame();
    }
    let leaves = 0, depth = 0;
    for (const t of tiles.visibleTiles) {
      if (t.geometricError === 0) ++leaves;
      depth = Math.max(depth, (t.internal && t.internal.depth) || 0);
    }
    out.views.push({ visible: tiles.visibleTiles.size, leaves, depth, triangles: renderer.info.render.triangles,
      calls: renderer.info.render.calls, progress: tiles.loadProgress });
  }
  return out;
};
window.tilesPageReady = true;


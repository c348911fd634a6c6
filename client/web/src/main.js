// The Cambium web viewer: designs a tree spec, asks cambiumd for its mesh and shows it.
// Everything comes from the server that serves this page (same origin, no CDN).
import './style.css';
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { DRACOLoader } from 'three/addons/loaders/DRACOLoader.js';
import { MeshoptDecoder } from 'three/addons/libs/meshopt_decoder.module.js';
import { lineColumn, locatePointer } from './pointer.js';
import { impostorMaterial, impostorMesh, loadImpostor } from './impostor.js';
import { ForestView, waitForOperation } from './forest.js';

const DEFAULT_SPECIES = 'quaking-aspen';
const LOD_LEVELS = [{ ratio: 0.5 }, { ratio: 0.2 }, { ratio: 0.05 }];
const RECENT_MAX = 8;
const THUMB_SIZE = 192;

const $ = (id) => document.getElementById(id);
const ui = {
  species: $('species'), seed: $('seed'), voxel: $('voxel'), model: $('model'), junction: $('junction'),
  bark: $('bark'), lod: $('lod'), lodShow: $('lod-show'), compression: $('compression'), spec: $('spec'), problem: $('problem'),
  generate: $('generate'), progress: $('progress'), wireframe: $('wireframe'), flow: $('flow'), uv: $('uv'), wind: $('wind'), material: $('material'), impostor: $('impostor'),
  stats: $('stats').tBodies[0], recent: $('recent'), viewport: $('viewport'),
};

// ---- scene ------------------------------------------------------------------------

const renderer = new THREE.WebGLRenderer({ antialias: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
ui.viewport.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xe9e6e0);
// glTF's +Y up: cambiumd's GLBs turn the service's z-up frame in their root node; what
// comes in that frame directly (.drc, flow trails) is turned by zUp().
const camera = new THREE.PerspectiveCamera(35, 1, 0.01, 2000);
camera.position.set(6, 5, 10);
scene.add(camera);
const controls = new OrbitControls(camera, renderer.domElement);
controls.enableDamping = true;
const hemi = new THREE.HemisphereLight(0xfffaf0, 0x5a4a3a, 1.4);
hemi.position.set(0, 1, 0);
scene.add(hemi);
const sun = new THREE.DirectionalLight(0xffffff, 2.2);
sun.position.set(-0.6, 0.8, 1);  // camera space: upper left, towards the viewer
camera.add(sun);
const grid = new THREE.GridHelper(20, 20, 0xb8b0a4, 0xd3ccc2);  // the xz plane: the ground, y up
scene.add(grid);

// An object in the service's z-up frame, turned to y-up as the GLBs' root node does
// (-90 degrees about x).
function zUp(obj) {
  obj.rotation.x = -Math.PI / 2;
  return obj;
}

// What is on screen.
const view = { group: null, meshes: [], flow: null, flowFor: null, meta: null, body: null, text: null, hasUv: false, base: null, impostor: null };

// For browser tests (page evaluation): the scene, what is on screen and the renderer.
// impostor: the octahedral impostor material (impostor.js, docs/impostors.md).
window.cambiumViewer = { scene, view, renderer, camera, controls, impostor: { loadImpostor, impostorMesh, impostorMaterial } };

// Renders only when something changed (a software renderer draws a million triangles a
// second or so): the controls moving (damping included), or requestRender().
let dirty = true;
const requestRender = () => {
  dirty = true;
};

function resize() {
  const w = Math.max(1, ui.viewport.clientWidth), h = Math.max(1, ui.viewport.clientHeight);
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  paintBase();
  requestRender();
}
new ResizeObserver(resize).observe(ui.viewport);
resize();
controls.addEventListener('change', () => {
  requestRender();
  paintBase();
});
// The time between consecutive rendered frames (orbiting, or every frame while the wind
// blows): a moving mean, shown in the stats and as the viewport's data-frame-ms.
const frames = { last: 0, mean: 0, n: 0, painted: 0 };
renderer.setAnimationLoop((now) => {
  const moved = controls.update();
  const blowing = windBlowing();
  if (spinning) {  // spin(): a measured orbit, a small step a frame
    spinning.step();
  }
  // the forest view chooses every instance's level (or impostor) for this camera
  if (forestView && forestView.update(now)) dirty = true;
  if (moved || dirty || blowing || spinning) {
    dirty = false;
    if (blowing) wind.uniforms.uTime.value = now / 1000;
    const r0 = performance.now();
    renderer.render(scene, camera);
    if (forestView) {
      forestView.renderMs = performance.now() - r0;
      forestDrawn();
    }
    if (frames.last && now - frames.last < 10000) {  // a software renderer may take seconds
      frames.mean = frames.n ? 0.9 * frames.mean + 0.1 * (now - frames.last) : now - frames.last;
      ++frames.n;
      if (now - frames.painted > 500) {
        frames.painted = now;
        paintFrame();
      }
    }
    frames.last = now;
  } else frames.last = 0;
});

// spin(frames): orbits the camera about its target by half a degree a frame for `frames`
// rendered frames and resolves to their mean frame time (ms): the figure the stats and
// data-frame-ms show, for a view that would otherwise render only once.
let spinning = null;
function spin(n) {
  return new Promise((resolve) => {
    frames.n = 0;
    frames.last = 0;
    let left = n;
    spinning = {
      step() {
        const off = camera.position.clone().sub(controls.target);
        off.applyAxisAngle(new THREE.Vector3(0, 1, 0), THREE.MathUtils.degToRad(0.5));
        camera.position.copy(controls.target).add(off);
        camera.lookAt(controls.target);
        if (--left <= 0) {
          spinning = null;
          requestAnimationFrame(() => resolve(frames.mean));
        }
      },
    };
  });
}
window.cambiumViewer.spin = spin;

const draco = new DRACOLoader();
draco.setDecoderPath(document.querySelector('meta[name="cambium-draco-path"]').content);
const gltfLoader = new GLTFLoader();
gltfLoader.setDRACOLoader(draco);
gltfLoader.setMeshoptDecoder(MeshoptDecoder);  // "compression": "meshopt" answers
// The images of a "material": {"type": "bark"} answer are PNGs in the GLB's buffer, which
// GLTFLoader turns into blob: URLs. Its ImageBitmapLoader would fetch() them, which the
// page's CSP (connect-src 'self') refuses; TextureLoader reads them through an <img>
// (img-src 'self' blob:), as GLTFLoader itself does on Safari.
gltfLoader.register((parser) => {
  parser.textureLoader = new THREE.TextureLoader(parser.options.manager);
  return { name: 'cambium_images_by_img' };
});

function checkerTexture() {
  const c = document.createElement('canvas');
  c.width = c.height = 64;
  const g = c.getContext('2d');
  const colors = ['#f2efe8', '#3d5a80', '#ee6c4d', '#f2efe8'];
  for (let y = 0; y < 2; ++y)
    for (let x = 0; x < 2; ++x) {
      g.fillStyle = colors[y * 2 + x];
      g.fillRect(x * 32, y * 32, 32, 32);
    }
  const t = new THREE.CanvasTexture(c);
  t.wrapS = t.wrapT = THREE.RepeatWrapping;
  t.magFilter = THREE.NearestFilter;
  t.colorSpace = THREE.SRGBColorSpace;
  t.repeat.set(4, 3);  // u in [0, 1) around a branch: 8 squares; v in metres: 6 squares a metre
  return t;
}
const checker = checkerTexture();

// ---- wind -------------------------------------------------------------------------

// With "mesh": {"wind": true} the server writes the wind data of server/mesh/wind.hpp on
// the wood (glTF _WIND; three.js's GLTFLoader names it _wind) and on every leaf instance
// (an InstancedBufferAttribute _WIND): x = flex1 (0 on the trunk, 1 at the farthest tip),
// y = phase1 (of the limb the point is on), z = flex2 (of the level-2 branch), w = phase2,
// all continuous in space. The vertex shader moves every point by a smooth function of
// these four values and the time, so the trunk stays still, the tips move most and the
// junctions, the twig tubes entering the wood and the leaves on their twigs move together
// (no tearing). In the tree's frame (metres, z up; the GLB's root node turns it to y up),
// with d the wind's horizontal direction, p = d turned 90 degrees about z, H the tree's
// height and t the time in seconds:
//   offset = d (A1 flex1^2 (sin(w1 t + 2 pi phase1) + 0.6) + A2 flex2^2 sin(w2 t + 2 pi phase2))
//          + p A3 flex1^2 sin(w3 t + 2 pi phase1 + 1.7)
// A1 = 0.012 H, A2 = 0.006 H, A3 = 0.004 H: a 10 m tree's tips lean 7 cm downwind and
// sway 12 cm either side of that; the limbs at about 0.2 Hz, the level-2 branches at
// 0.45 Hz (w1, w2, w3 = 1.3, 2.8, 1.1 rad/s). The offset is turned into each mesh's own frame by uTreeToLocal (the mesh
// node's transform under the root, which for meshopt carries the quantization scale); the
// wood adds it to `transformed` (object space), the leaves after the instance matrix
// (the node's frame, where the wood's offset lands too). Each leaf also flutters: its
// blade bends about its petiole's base (the leaf's origin; +y along the midrib, +z its
// upper side) by at most 12% of its length at the tip, at about 1.2 Hz with a phase
// hashed from the instance's translation.
const wind = {
  uniforms: {
    uTime: { value: 0 },
    uWindAmp: { value: new THREE.Vector3() },  // A1, A2, A3 (tree metres); 0 when off
    uWindDir: { value: new THREE.Vector3(0.96, 0.28, 0).normalize() },  // across the default view
  },
  count: 0,  // meshes that sway in the scene on screen
};
const WIND_GLSL = /* glsl */ `
uniform float uTime;
uniform vec3 uWindAmp;
uniform vec3 uWindDir;
uniform mat3 uTreeToLocal;
vec3 windOffset(vec4 w) {
  const float TAU = 6.2831853;
  float f1 = w.x * w.x, f2 = w.z * w.z;
  float along = uWindAmp.x * f1 * (sin(1.3 * uTime + TAU * w.y) + 0.6) + uWindAmp.y * f2 * sin(2.8 * uTime + TAU * w.w);
  float across = uWindAmp.z * f1 * sin(1.1 * uTime + TAU * w.y + 1.7);
  return uTreeToLocal * (uWindDir * along + vec3(-uWindDir.y, uWindDir.x, 0.0) * across);
}
`;

// The tree's frame (z up) to the world's (y up), as the GLBs' root node turns it.
const TREE_TO_WORLD = new THREE.Matrix4().makeRotationX(-Math.PI / 2);

// Makes a mesh's material sway by its wind attribute; `leaf`: an InstancedMesh (_WIND).
function windMaterial(mesh, leaf) {
  mesh.updateWorldMatrix(true, false);
  // tree frame -> the frame the offset is added in: the mesh's (instance matrix applied)
  const toLocal = new THREE.Matrix3().setFromMatrix4(
    new THREE.Matrix4().copy(mesh.matrixWorld).invert().multiply(TREE_TO_WORLD));
  const geo = mesh.geometry;
  if (!geo.boundingBox) geo.computeBoundingBox();
  const leafLength = Math.max(geo.boundingBox.max.y, 1e-6);  // the leaf's local units
  const mat = mesh.material;
  // The GLB's own material (a bark material kept as it came) may have a patch of its own:
  // run it first, then this one; the program cache key names both.
  const before = mat.onBeforeCompile, beforeKey = mat.customProgramCacheKey;
  const hadPatch = before !== THREE.Material.prototype.onBeforeCompile;
  mat.onBeforeCompile = (shader, r) => {
    before.call(mat, shader, r);
    Object.assign(shader.uniforms, wind.uniforms, { uTreeToLocal: { value: toLocal }, uLeafLength: { value: leafLength } });
    if (!leaf) {
      shader.vertexShader = shader.vertexShader
        .replace('#include <common>', `#include <common>\nattribute vec4 _wind;\n${WIND_GLSL}`)
        .replace('#include <begin_vertex>', '#include <begin_vertex>\ntransformed += windOffset(_wind);');
      return;
    }
    shader.vertexShader = shader.vertexShader
      .replace('#include <common>', `#include <common>\nattribute vec4 _WIND;\nuniform float uLeafLength;\n${WIND_GLSL}`)
      .replace('#include <begin_vertex>', `#include <begin_vertex>
{  // flutter: the blade bends about the petiole's base, its phase from the instance's place
  vec3 at = instanceMatrix[3].xyz;
  float phase = fract(sin(dot(at, vec3(12.9898, 78.233, 37.719))) * 43758.5453);
  float s = clamp(transformed.y / uLeafLength, 0.0, 1.0);
  transformed.z += 0.12 * uLeafLength * s * s * min(1.0, 4.0 * _WIND.x) * sign(uWindAmp.x) *
                   sin(7.5 * uTime + 6.2831853 * phase);
}`)
      .replace('#include <project_vertex>', `vec4 mvPosition = vec4( transformed, 1.0 );
mvPosition = instanceMatrix * mvPosition;
mvPosition.xyz += windOffset(_WIND);  // the node's frame, as the wood's
mvPosition = modelViewMatrix * mvPosition;
gl_Position = projectionMatrix * mvPosition;`);
  };
  const key = leaf ? 'cambium-wind-leaf' : 'cambium-wind-wood';
  mat.customProgramCacheKey = hadPatch ? () => `${beforeKey.call(mat)}|${key}` : () => key;
  mat.needsUpdate = true;
}

const windBlowing = () => ui.wind.checked && wind.count > 0;

// Sets the amplitudes for the tree on screen (0 with the toggle off: the tree at rest
// while the answer without the wind data comes) and the viewport's data-wind.
function applyWind() {
  const height = view.group ? new THREE.Box3().setFromObject(view.group).getSize(new THREE.Vector3()).y : 0;
  const on = ui.wind.checked;
  wind.uniforms.uWindAmp.value.set(0.012, 0.006, 0.004).multiplyScalar(on ? height : 0);
  ui.viewport.dataset.wind = on ? 'on' : 'off';
  if (!on) for (const k of ['windAttributes', 'windWood', 'windLeaves']) delete ui.viewport.dataset[k];
  frames.n = 0;  // a new measure for another scene or state
  delete ui.viewport.dataset.frameMs;
  requestRender();
}

const fps = (ms) => (ms > 100 ? (1000 / ms).toFixed(1) : (1000 / ms).toFixed(0));

function paintFrame() {
  ui.viewport.dataset.frameMs = frames.mean.toFixed(1);
  const row = ui.stats.querySelector('tr[data-stat="frame"] td');
  if (row) row.textContent = `${fmtMs(frames.mean)} (${fps(frames.mean)} fps)${windBlowing() ? ', wind' : ''}`;
}


// Where the trunk's base is on screen now, in CSS pixels of the viewport: data-base
// (again when the viewport is resized or the camera moves).
function paintBase() {
  if (!view.base) {
    delete ui.viewport.dataset.base;
    return;
  }
  const p = view.base.clone().project(camera);
  ui.viewport.dataset.base = `${Math.round((p.x + 1) / 2 * ui.viewport.clientWidth)},${Math.round((1 - p.y) / 2 * ui.viewport.clientHeight)}`;
}

const TEXTURE_SLOTS = ['map', 'normalMap', 'roughnessMap', 'metalnessMap', 'aoMap', 'emissiveMap'];

// The viewport's data-material: "plain", or the answer's material type ("bark") when the
// wood on screen has the GLB's own maps, with data-material-maps (three.js's slots and
// their images' sizes: "map 512x512, normalMap 512x512, ...") and data-material-meshes.
function paintMaterial(meta) {
  const t = view.textured, d = ui.viewport.dataset;
  if (t && t.meshes) {
    d.material = (meta && meta.material && meta.material.type) || t.name || 'textured';
    d.materialMeshes = String(t.meshes);
    d.materialMaps = Object.entries(t.maps).map(([slot, size]) => `${slot} ${size}`).join(', ');
  } else {
    d.material = 'plain';
    delete d.materialMeshes;
    delete d.materialMaps;
  }
}

function disposeGroup(g) {
  g.traverse((o) => {
    if (o.geometry) o.geometry.dispose();
    if (!o.material) return;
    // the GLB's own textures (a kept bark material; a mesh's map may be the checker now)
    const own = o.userData.kept ? [o.userData.kept.map] : [];
    for (const slot of TEXTURE_SLOTS) if (slot !== 'map') own.push(o.material[slot]);
    for (const t of own) if (t && t !== checker) t.dispose();
    o.material.dispose();
  });
}

function applyMaterials() {
  for (const m of view.meshes) {
    const mat = m.material;
    mat.wireframe = ui.wireframe.checked;
    // a kept material (the GLB's bark) lends its base colour map back after the checker
    const kept = m.userData.kept;
    const wantMap = ui.uv.checked && view.hasUv ? checker : kept ? kept.map : null;
    if (mat.map !== wantMap) {
      mat.map = wantMap;
      if (kept && wantMap === kept.map) mat.color.copy(kept.color);
      else mat.color.set(wantMap || mat.vertexColors ? 0xffffff : 0xb6a490);
      mat.needsUpdate = true;
    }
  }
  requestRender();
}

// Puts a decoded model on screen and returns its triangle count.
function showModel(root, reframe) {
  if (view.group) {
    scene.remove(view.group);
    disposeGroup(view.group);
  }
  const meshes = [];
  let triangles = 0, leaves = 0;
  let hasUv = false;
  const swaying = { wood: 0, leaves: 0, meshes: 0 };
  // wood meshes with the GLB's own maps: their sizes, the material's name, the maps' scale
  const textured = { meshes: 0, maps: {}, name: '', scale: null };
  root.updateMatrixWorld(true);
  root.traverse((o) => {
    if (!o.isMesh) return;
    ++swaying.meshes;
    const geo = o.geometry;
    if (o.isInstancedMesh) {  // foliage: leaf sheets tinted by their instance colour
      o.material = new THREE.MeshStandardMaterial({ color: 0xffffff, side: THREE.DoubleSide, roughness: 0.75, metalness: 0 });
      leaves += o.count;
      if (geo.attributes._WIND) {
        windMaterial(o, true);
        ++swaying.leaves;
      }
      return;
    }
    const colors = !!geo.attributes.color;
    hasUv = hasUv || !!geo.attributes.uv;
    if (!geo.attributes.normal) geo.computeVertexNormals();
    const own = o.material;
    if (own && own.isMeshStandardMaterial && geo.attributes.uv && TEXTURE_SLOTS.some((slot) => own[slot])) {
      // The GLB's own PBR material ("material": {"type": "bark"}): kept with its maps and
      // their KHR_texture_transform; COLOR_0 multiplies its base colour (GLTFLoader sets
      // vertexColors). A copy per mesh: the wind's uniforms are the mesh's own.
      o.material = own.clone();
      Object.assign(o.material, { polygonOffset: true, polygonOffsetFactor: 1, polygonOffsetUnits: 1 });
      o.userData.kept = { map: own.map, color: own.color.clone() };
      for (const slot of TEXTURE_SLOTS) {
        const t = own[slot];
        if (!t) continue;
        t.anisotropy = Math.min(8, renderer.capabilities.getMaxAnisotropy());  // bark seen along the trunk
        if (t.image && !textured.maps[slot]) textured.maps[slot] = `${t.image.width}x${t.image.height}`;
      }
      if (!textured.meshes) {
        textured.name = own.name;  // the glTF material's name: "bark"
        const t = own.map || own.normalMap;
        if (t) textured.scale = [t.repeat.x, t.repeat.y];  // KHR_texture_transform's, on the map
      }
      ++textured.meshes;
    } else o.material = new THREE.MeshStandardMaterial({
      color: colors ? 0xffffff : 0xb6a490, vertexColors: colors, roughness: 0.85, metalness: 0,
      polygonOffset: true, polygonOffsetFactor: 1, polygonOffsetUnits: 1,  // flow trails lie on it
    });
    own.dispose();
    if (geo.attributes._wind) {
      windMaterial(o, false);
      ++swaying.wood;
    }
    triangles += (geo.index ? geo.index.count : geo.attributes.position.count) / 3;
    meshes.push(o);
  });
  view.group = root;
  wind.count = swaying.wood + swaying.leaves;
  view.meshes = meshes;
  view.hasUv = hasUv;
  view.textured = textured;
  ui.uv.disabled = !hasUv;
  ui.uv.parentElement.title = hasUv ? '' : 'this mesh has no texture coordinates (cone-blend)';
  applyMaterials();
  scene.add(root);
  if (reframe) frame(root);
  // The axis the model is tallest along (tests check that trees stand along +Y).
  const size = new THREE.Box3().setFromObject(root).getSize(new THREE.Vector3());
  ui.viewport.dataset.upright = size.y >= size.x && size.y >= size.z ? 'y' : size.z >= size.x ? 'z' : 'x';
  // The trunk's base (tests look for the still trunk there): the mean of the wood's
  // vertices in the lowest 1% of the tree's height.
  const box = new THREE.Box3().setFromObject(root);
  const base = new THREE.Vector3(), p = new THREE.Vector3();
  let nBase = 0;
  for (const m of meshes) {
    const pos = m.geometry.attributes.position;
    for (let i = 0; i < pos.count; ++i) {
      p.fromBufferAttribute(pos, i).applyMatrix4(m.matrixWorld);
      if (p.y <= box.min.y + 0.01 * size.y) {
        base.add(p);
        ++nBase;
      }
    }
  }
  view.base = nBase ? base.divideScalar(nBase) : null;
  paintBase();
  // The meshes that carry the wind data: wood (_wind) and leaf instances (_WIND), shown
  // with the toggle on (applyWind drops them with it off).
  Object.assign(ui.viewport.dataset, {
    windAttributes: String(wind.count), windWood: String(swaying.wood), windLeaves: String(swaying.leaves),
    meshes: String(swaying.meshes),
  });
  applyWind();
  renderer.render(scene, camera);
  requestRender();
  ui.viewport.dataset.triangles = String(triangles);  // the wood's, as the server counts them
  ui.viewport.dataset.leaves = String(leaves);
  return triangles;
}

function frame(obj) {
  const box = new THREE.Box3().setFromObject(obj);
  if (box.isEmpty()) return;
  const center = box.getCenter(new THREE.Vector3());
  const size = box.getSize(new THREE.Vector3());
  // Fit the height (y) in the vertical field of view and the horizontal diagonal (x, z)
  // in the horizontal one, from a little above the tree.
  const across = Math.max(Math.hypot(size.x, size.z), 0.1);
  const tanV = Math.tan(THREE.MathUtils.degToRad(camera.fov / 2));
  const dist = 1.1 * Math.max(Math.max(size.y, 0.1) / 2 / tanV, across / 2 / (tanV * camera.aspect)) + across / 2;
  const dir = new THREE.Vector3(0.5, 0.3, 1).normalize();
  controls.target.copy(center);
  camera.position.copy(center).addScaledVector(dir, dist);
  camera.near = dist / 100;
  camera.far = dist * 10;
  camera.updateProjectionMatrix();
  const extent = Math.max(2, Math.ceil(Math.max(size.x, size.z) * 1.5));
  grid.scale.setScalar(extent / 20);
  grid.position.set(center.x, box.min.y, center.z);
  controls.update();
}

// ---- requests ---------------------------------------------------------------------

class ProblemError extends Error {
  constructor(problem, text) {
    super(problem.detail || problem.title || 'request failed');
    this.problem = problem;
    this.text = text;  // the body the pointer refers to
  }
}

async function readProblem(res) {
  const type = res.headers.get('Content-Type') || '';
  if (type.includes('json')) {
    try {
      return await res.json();
    } catch {
      /* fall through */
    }
  }
  return { title: `HTTP ${res.status}`, status: res.status, detail: (await res.text()).slice(0, 300) };
}

// POSTs a JSON body; retries on 503 with Retry-After (kernels still building, queue full).
async function post(path, text, onWait) {
  for (let attempt = 0; ; ++attempt) {
    const res = await fetch(path, {
      method: 'POST', headers: { 'Content-Type': 'application/json', Accept: 'application/json' }, body: text,
    });
    if (res.ok) return res;
    const problem = await readProblem(res);
    const retry = Number(res.headers.get('Retry-After'));
    if (res.status === 503 && retry > 0 && attempt < 20) {
      if (onWait) onWait(problem, retry);
      await new Promise((r) => setTimeout(r, retry * 1000));
      continue;
    }
    throw new ProblemError(problem, text);
  }
}

function serverTiming(res) {
  const out = {};
  for (const part of (res.headers.get('Server-Timing') || '').split(',')) {
    const m = /^\s*([\w-]+)\s*;\s*dur=([\d.]+)/.exec(part);
    if (m) out[m[1]] = Number(m[2]);
  }
  return out;
}

// Downloads an asset with progress; answers the bytes.
async function download(url, onProgress) {
  const res = await fetch(url);
  if (!res.ok) throw new ProblemError(await readProblem(res), null);
  // A gzip answer's Content-Length counts compressed bytes; the reader yields decoded ones.
  const total = res.headers.get('Content-Encoding') ? 0 : Number(res.headers.get('Content-Length')) || 0;
  const reader = res.body.getReader();
  const chunks = [];
  let got = 0;
  for (;;) {
    const { done, value } = await reader.read();
    if (done) break;
    chunks.push(value);
    got += value.length;
    onProgress(got, total);
  }
  const buf = new Uint8Array(got);
  let off = 0;
  for (const c of chunks) {
    buf.set(c, off);
    off += c.length;
  }
  return buf.buffer;
}

async function decode(buffer, format) {
  if (format === 'drc') {
    const geometry = await new Promise((resolve, reject) => draco.parse(buffer, resolve, reject));
    const g = new THREE.Group();
    g.add(zUp(new THREE.Mesh(geometry)));
    return g;
  }
  const gltf = await gltfLoader.parseAsync(buffer, '');
  return gltf.scene;
}

// ---- progress ---------------------------------------------------------------------

let busy = null;
function setBusy(phase) {
  if (!busy) {
    busy = { start: performance.now(), phase, timer: setInterval(() => paintBusy(), 100) };
    ui.viewport.dataset.state = 'loading';
  }
  busy.phase = phase;
  paintBusy();
}
function paintBusy() {
  if (busy) ui.progress.textContent = `${busy.phase} · ${((performance.now() - busy.start) / 1000).toFixed(1)} s`;
}
function endBusy(state, text) {
  if (busy) clearInterval(busy.timer);
  busy = null;
  ui.viewport.dataset.state = state;
  ui.progress.textContent = text || '';
}

// ---- the spec and the controls ----------------------------------------------------

function parseBody() {
  try {
    const body = JSON.parse(ui.spec.value);
    if (body && typeof body === 'object' && !Array.isArray(body)) return body;
  } catch {
    /* below */
  }
  return null;
}

function setPath(obj, keys, value) {
  let o = obj;
  for (const k of keys.slice(0, -1)) {
    if (typeof o[k] !== 'object' || o[k] === null || Array.isArray(o[k])) o[k] = {};
    o = o[k];
  }
  const last = keys[keys.length - 1];
  if (value === undefined) delete o[last];
  else o[last] = value;
  // drop objects the deletion left empty
  if (value === undefined && keys.length > 1) {
    const parent = keys.slice(0, -1).reduce((a, k) => a[k], obj);
    if (Object.keys(parent).length === 0) setPath(obj, keys.slice(0, -1), undefined);
  }
}

// Writes the controls' values into a request body.
function applyControls(body) {
  const voxel = ui.voxel.value.trim();
  setPath(body, ['mesh', 'voxel_size'], voxel === '' ? undefined : Number(voxel));
  setPath(body, ['model', 'type'], ui.model.value || undefined);
  setPath(body, ['model', 'junction'], ui.junction.value || undefined);
  setPath(body, ['bark', 'surface'], ui.bark.value || undefined);
  setPath(body, ['compression'], ui.compression.value || undefined);
  setPath(body, ['mesh', 'wind'], ui.wind.checked ? true : undefined);
  // the bark maps; off: no "material" at all (plain, the default)
  if (ui.material.checked) setPath(body, ['material', 'type'], 'bark');
  else delete body.material;
  const lod = Number(ui.lod.value);
  if (lod > 0) body.lod = LOD_LEVELS.slice(0, lod);
  else delete body.lod;
  // a seed picks a preset's L-system tree; beside a skeleton (the preset's bark and
  // defaults only) it is refused
  if (body.species !== undefined && body.skeleton === undefined) body.seed = Math.max(0, Math.floor(Number(ui.seed.value) || 0));
  return body;
}

// Shows the body's values in the controls.
function syncControls(body) {
  const known = [...ui.species.options].some((o) => o.value && o.value === body.species);
  ui.species.value = known ? body.species : '';
  if (Number.isInteger(body.seed)) ui.seed.value = body.seed;
  const voxel = body.mesh && body.mesh.voxel_size;
  ui.voxel.value = typeof voxel === 'number' ? voxel : '';
  const pick = (sel, v) => {
    sel.value = [...sel.options].some((o) => o.value === v) ? v : '';
  };
  pick(ui.model, body.model && body.model.type);
  pick(ui.junction, body.model && body.model.junction);
  pick(ui.bark, body.bark && body.bark.surface);
  pick(ui.compression, body.compression);
  ui.wind.checked = !!(body.mesh && body.mesh.wind === true);
  ui.material.checked = !!(body.material && body.material.type === 'bark');
  applyWind();
  ui.lod.value = String(Array.isArray(body.lod) ? Math.min(body.lod.length, 3) : 0);
}

function writeBody(body) {
  ui.spec.value = JSON.stringify(body, null, 2);
}

const SKELETON_EXAMPLE = {
  skeleton: {
    internodes: [
      { id: 0, parent: null, start: [0, 0, 0], end: [0, 0, 3.8], base_radius: 0.5, tip_radius: 0.3 },
      { id: 1, parent: 0, start: [0, 0, 1.9], end: [2, 0, 1.9], base_radius: 0.2, tip_radius: 0.1 },
    ],
  },
  model: { type: 'blobtree' },
  mesh: { voxel_size: 0.02 },
};

function onControl() {
  const body = parseBody();
  if (!body) {
    showProblem({ title: 'Not JSON', detail: 'fix the request body before changing the controls' }, null);
    return;
  }
  writeBody(applyControls(body));
  generate();
}

function onSpecies() {
  let body;
  if (ui.species.value) body = applyControls({ species: ui.species.value, seed: 1 });
  else {
    body = structuredClone(SKELETON_EXAMPLE);
    syncControls(body);
  }
  writeBody(body);
  generate();
}

// ---- problems ---------------------------------------------------------------------

const FIELD_CONTROLS = {
  '/species': 'species', '/seed': 'seed', '/mesh/voxel_size': 'voxel', '/model/type': 'model',
  '/model/junction': 'junction', '/bark': 'bark', '/bark/surface': 'bark', '/lod': 'lod', '/compression': 'compression',
  '/mesh/wind': 'wind', '/material': 'material', '/material/type': 'material',
};

function clearProblem() {
  ui.problem.hidden = true;
  ui.problem.textContent = '';
  delete ui.problem.dataset.pointer;
  ui.spec.classList.remove('invalid');
  for (const id of new Set(Object.values(FIELD_CONTROLS))) ui[id].classList.remove('invalid');
}

// Offset in a string of the character that starts at UTF-8 byte `bytes`.
function charOffset(text, bytes) {
  const enc = new TextEncoder();
  let lo = 0, hi = text.length;
  while (lo < hi) {
    const mid = (lo + hi) >> 1;
    if (enc.encode(text.slice(0, mid)).length < bytes) lo = mid + 1;
    else hi = mid;
  }
  return lo;
}

function showProblem(p, text) {
  clearProblem();
  const lines = [];
  const head = document.createElement('strong');
  head.textContent = `${p.title || 'Error'}${p.status ? ` (${p.status})` : ''}`;
  lines.push(head);
  if (p.detail) lines.push(document.createTextNode(`\n${p.detail}`));
  let span = null;
  const offset = text !== null && p.status === 400 ? /byte offset (\d+)/.exec(p.detail || '') : null;
  if (offset) {
    // malformed JSON: the parser's byte offset, in UTF-8 bytes of the body
    const at = charOffset(text, Number(offset[1]));
    const { line, column } = lineColumn(text, at);
    lines.push(document.createTextNode(`\nat line ${line}, column ${column}`));
    span = [at, Math.min(text.length, at + 1)];
  } else if (typeof p.pointer === 'string' && text !== null) {
    ui.problem.dataset.pointer = p.pointer;
    const where = document.createElement('div');
    const code = document.createElement('code');
    code.textContent = p.pointer === '' ? '(the whole document)' : p.pointer;
    where.append('at ', code);
    const loc = locatePointer(text, p.pointer);
    if (loc) {
      const { line, column } = lineColumn(text, loc.start);
      where.append(`, line ${line}, column ${column}`);
      if (loc.found !== p.pointer)
        where.append(` (the body has no value there; shown at ${loc.found || 'the document'}, merged from the preset)`);
      span = [loc.start, loc.end];
    }
    lines.push(where);
    const control = FIELD_CONTROLS[p.pointer] || FIELD_CONTROLS[p.pointer.replace(/\/\d+(\/.*)?$/, '')];
    if (control) ui[control].classList.add('invalid');
  }
  ui.problem.append(...lines);
  ui.problem.hidden = false;
  if (span && ui.spec.value === text) {
    ui.spec.classList.add('invalid');
    ui.spec.focus();
    ui.spec.setSelectionRange(span[0], span[1]);
  }
}

// ---- stats ------------------------------------------------------------------------

const fmtInt = (n) => Number(n).toLocaleString('en-US');
const fmtBytes = (n) => (n >= 1 << 20 ? `${(n / (1 << 20)).toFixed(2)} MiB` : `${(n / 1024).toFixed(1)} KiB`);
const fmtMs = (n) => (n >= 1000 ? `${(n / 1000).toFixed(2)} s` : `${n.toFixed(1)} ms`);

function showStats(rows) {
  ui.stats.replaceChildren(
    ...rows.filter(Boolean).map(([k, v]) => {
      const tr = document.createElement('tr');
      const th = document.createElement('th');
      const td = document.createElement('td');
      th.textContent = k;
      td.textContent = v;
      tr.dataset.stat = k;
      tr.append(th, td);
      return tr;
    }),
  );
}

// What the wood is drawn with: the GLB's own maps (their images' sizes, the PNG bytes and
// the texture transform's scale from the answer) or the viewer's plain material.
function materialRow(meta) {
  const t = view.textured;
  if (!t || !t.meshes) return meta.material ? ['material', `${meta.material.type}, not shown (no maps on the wood)`] : null;
  const names = { map: 'base colour', normalMap: 'normal', roughnessMap: 'ORM' };
  const maps = Object.keys(names).filter((k) => t.maps[k]).map((k) => `${names[k]} ${t.maps[k].replace('x', '×')}`);
  const m = meta.material || {};
  const scale = t.scale ? `, ${t.scale.map((x) => Number(x.toFixed(2))).join(' × ')} tiles per unit of u × v` : '';
  return ['material', `${m.type || t.name || 'textured'}: ${maps.join(', ')}${m.image_bytes ? `, ${fmtBytes(m.image_bytes)} PNG` : ''}${scale}` +
    (ui.uv.checked ? ' (base colour swapped for the checker)' : '')];
}

function statsRows(meta, level, shown) {
  const t = shown.timing;
  const stages = ['evaluate', 'mesh', 'encode'].filter((s) => t[s] !== undefined).map((s) => `${s} ${fmtMs(t[s])}`);
  return [
    ['triangles', `${fmtInt(shown.triangles)} on screen${level ? ` (level ${level})` : ''}`],
    ['vertices', fmtInt(shown.vertices)],
    ['bytes', `${fmtBytes(shown.bytes)} ${shown.format.toUpperCase()}${shown.format === 'glb' ? ` (${meta.compression || 'draco'})` : ''}` +
      (shown.transferBytes && shown.transferBytes !== shown.bytes ? `, ${fmtBytes(shown.transferBytes)} transferred (gzip)` : '')],
    ['cache', meta.cache],
    ['server', `${fmtMs(t.total ?? meta.timings_ms.total)}${stages.length ? ` (${stages.join(', ')})` : ''}`],
    ['browser', `request ${fmtMs(shown.requestMs)}, download ${fmtMs(shown.downloadMs)}, decode ${fmtMs(shown.decodeMs)}`],
    ['tree', `${fmtInt(meta.internodes)} internodes, ${fmtInt(meta.primitives)} field terms`],
    meta.bark && ['bark', `${meta.bark.surface}: ${fmtInt(meta.bark.triangles)} triangles, ${fmtInt(meta.bark.features)} features`],
    materialRow(meta),
    meta.foliage && ['foliage', `${fmtInt(meta.foliage.leaves)} leaves, ${fmtInt(meta.foliage.triangles)} triangles instanced`],
    meta.lods && ['levels', meta.lods.map((l) => fmtInt(l.triangles)).join(' → ') + ' triangles'],
    ['frame', frames.n ? `${fmtMs(frames.mean)} (${fps(frames.mean)} fps)` : '– (orbit, or turn the wind on)'],
    ['key', meta.key.slice(0, 16) + '…'],
  ];
}

// ---- generate ---------------------------------------------------------------------

let seq = 0;

async function fetchAndShow(meta, url, format, reframe, my, extra) {
  setBusy('downloading');
  const t0 = performance.now();
  const buffer = await download(url, (got, total) => {
    if (my === seq) setBusy(`downloading ${fmtBytes(got)}${total ? ` of ${fmtBytes(total)}` : ''}`);
  });
  const t1 = performance.now();
  if (my !== seq) return null;
  setBusy('decoding');
  const root = await decode(buffer, format);
  const t2 = performance.now();
  if (my !== seq) {
    disposeGroup(root);
    return null;
  }
  const triangles = showModel(root, reframe);
  paintMaterial(meta);
  let vertices = 0;
  for (const m of view.meshes) vertices += m.geometry.attributes.position.count;
  // What came over the wire: the gzip copy's size when the server sent one.
  const timing = performance.getEntriesByName(new URL(url, location.href).href).pop();
  const transferBytes = timing && timing.encodedBodySize ? timing.encodedBodySize : buffer.byteLength;
  Object.assign(ui.viewport.dataset, {
    decodeMs: (t2 - t1).toFixed(1), bytes: String(buffer.byteLength), transferBytes: String(transferBytes),
    loads: String(Number(ui.viewport.dataset.loads || 0) + 1),  // tests and benchmarks count loads
  });
  return { triangles, vertices, bytes: buffer.byteLength, transferBytes, format, downloadMs: t1 - t0, decodeMs: t2 - t1, ...extra };
}

async function generate() {
  const text = ui.spec.value;
  const body = parseBody();
  const my = ++seq;
  clearProblem();
  setBusy('computing on the server');
  try {
    const t0 = performance.now();
    const res = await post('/v1/meshes', text, (p, s) => my === seq && setBusy(`${String(p.title || 'busy').toLowerCase()}, retrying in ${s} s`));
    const meta = await res.json();
    const requestMs = performance.now() - t0;
    if (my !== seq) return;
    const shown = await fetchAndShow(meta, meta.asset, meta.format, true, my, { requestMs, timing: serverTiming(res) });
    if (!shown) return;
    view.meta = meta;
    view.body = body;
    view.text = text;
    view.shown = shown;
    ui.viewport.dataset.key = meta.key;
    // meta.lods lists the base as level 0, then the coarser levels
    ui.lodShow.replaceChildren(new Option('base', '0'),
      ...(meta.lods || []).filter((l) => l.level > 0).map((l) => new Option(`level ${l.level}`, String(l.level))));
    ui.lodShow.disabled = !meta.lods;
    showStats(statsRows(meta, 0, shown));
    endBusy('ready', `${fmtInt(shown.triangles)} triangles, ${meta.cache}`);
    addRecent(text, body, meta);
    if (ui.flow.checked) showFlow();
    if (ui.impostor.checked || view.impostor) showImpostor();
  } catch (e) {
    if (my !== seq) return;
    endBusy('error', 'failed');
    if (e instanceof ProblemError) showProblem(e.problem, e.text);
    else showProblem({ title: 'Request failed', detail: String(e && e.message ? e.message : e) }, null);
  }
}

async function showLevel() {
  if (!view.meta) return;
  const level = Number(ui.lodShow.value);
  const meta = view.meta;
  const l = level ? meta.lods.find((x) => x.level === level) : null;
  const my = ++seq;
  try {
    const shown = await fetchAndShow(meta, l ? l.asset : meta.asset, meta.format, false, my, {
      requestMs: 0, timing: l ? { total: l.compute_ms } : view.shown.timing,
    });
    if (!shown) return;
    showStats(statsRows(meta, level, shown));
    endBusy('ready', `${fmtInt(shown.triangles)} triangles`);
  } catch (e) {
    if (my !== seq) return;
    endBusy('error', 'failed');
    showProblem(e.problem || { title: 'Download failed', detail: String(e.message || e) }, null);
  }
}

// ---- derived requests: flow trails, downloads, thumbnails -------------------------

// The same tree for another endpoint: without what only meshes take.
function derived(body, extra = {}) {
  const b = structuredClone(body);
  for (const k of ['format', 'compression', 'lod', 'bark', 'thumbnail', 'material']) delete b[k];
  if (b.mesh && typeof b.mesh === 'object') setPath(b, ['mesh', 'wind'], undefined);  // the .glb's vertex data only
  return Object.assign(b, extra);
}

async function showFlow() {
  if (!view.body) return;
  const text = JSON.stringify(derived(view.body, { preview: undefined }));
  if (view.flow && view.flowFor === text) {
    view.flow.visible = true;
    requestRender();
    return;
  }
  if (view.flow) {
    scene.remove(view.flow);
    view.flow.geometry.dispose();
    view.flow = null;
    requestRender();
  }
  const prev = ui.progress.textContent;
  ui.progress.textContent = 'tracing flow trails…';
  try {
    const res = await post('/v1/flows', text);
    const flow = await res.json();
    if (!ui.flow.checked || text !== JSON.stringify(derived(view.body, { preview: undefined }))) return;
    const pos = [], col = [];
    const c = new THREE.Color();
    for (const trail of flow.trails) {
      c.setHSL(trail.u0, 0.75, trail.reached_tip ? 0.42 : 0.62);
      for (let i = 1; i < trail.points.length; ++i) {
        const a = trail.points[i - 1], b = trail.points[i];
        pos.push(a[0], a[1], a[2], b[0], b[1], b[2]);
        col.push(c.r, c.g, c.b, c.r, c.g, c.b);
      }
    }
    const geo = new THREE.BufferGeometry();
    geo.setAttribute('position', new THREE.Float32BufferAttribute(pos, 3));
    geo.setAttribute('color', new THREE.Float32BufferAttribute(col, 3));
    view.flow = zUp(new THREE.LineSegments(geo, new THREE.LineBasicMaterial({ vertexColors: true })));
    view.flowFor = text;
    scene.add(view.flow);
    requestRender();
    const s = flow.stats;
    ui.progress.textContent = `${fmtInt(flow.trails.length)} trails, ${s.tips_reached}/${s.tips_total} tips reached`;
  } catch (e) {
    ui.progress.textContent = prev;
    showProblem(e.problem || { title: 'Flow failed', detail: String(e.message || e) }, null);
    ui.flow.checked = false;
  }
}

// "impostor beside": the tree's octahedral impostor (impostor.js, docs/impostors.md) one
// ball diameter and a bit to the right of it, in the tree's frame; data-impostor is its key.
async function showImpostor() {
  if (view.impostor) {
    scene.remove(view.impostor);
    view.impostor.geometry.dispose();
    view.impostor.material.dispose();
    view.impostor = null;
    delete ui.viewport.dataset.impostor;
    requestRender();
  }
  if (!ui.impostor.checked || !view.body || !view.group) return;
  const body = derived(view.body, { preview: undefined });
  if (!body.impostor) body.impostor = true;
  const text = JSON.stringify(body);
  const prev = ui.progress.textContent;
  ui.progress.textContent = 'tracing the impostor…';
  try {
    const mesh = await loadImpostor('', text);
    if (!ui.impostor.checked || text !== JSON.stringify({ ...derived(view.body, { preview: undefined }), impostor: body.impostor })) {
      mesh.geometry.dispose();
      mesh.material.dispose();
      return;
    }
    const r = mesh.userData.impostor.sphere.radius;
    view.group.updateMatrixWorld(true);
    mesh.matrixAutoUpdate = false;
    mesh.matrix.copy(view.group.matrixWorld).premultiply(new THREE.Matrix4().makeTranslation(2.2 * r, 0, 0));
    view.impostor = mesh;
    scene.add(mesh);
    ui.viewport.dataset.impostor = mesh.userData.impostor.key;
    requestRender();
    const m = mesh.userData.impostor;
    ui.progress.textContent = `impostor ${m.views}×${m.views} views of ${m.resolution} px, ${m.cache}`;
  } catch (e) {
    ui.progress.textContent = prev;
    showProblem({ title: 'Impostor failed', detail: String(e.message || e) }, null);
    ui.impostor.checked = false;
  }
}

async function downloadAs(kind) {
  if (!view.body) return;
  const name = (view.body.species || 'tree') + (view.body.seed !== undefined ? `-${view.body.seed}` : '');
  let url;
  try {
    if (kind === view.meta.format) url = view.meta.asset;
    else {
      ui.progress.textContent = `making the ${kind.toUpperCase()}…`;
      const path = kind === 'vdb' ? '/v1/volumes' : '/v1/meshes';
      const body = kind === 'vdb' ? derived(view.body) : { ...view.body, format: kind };
      if (kind === 'drc') {
        delete body.compression;  // a drc is Draco
        delete body.material;  // and has no materials
      }
      const res = await post(path, JSON.stringify(body));
      url = (await res.json()).asset;
      ui.progress.textContent = '';
    }
  } catch (e) {
    showProblem(e.problem || { title: 'Download failed', detail: String(e.message || e) }, null);
    return;
  }
  const a = document.createElement('a');
  a.href = url;
  a.download = `${name}.${kind}`;
  document.body.append(a);
  a.click();
  a.remove();
}

// Recent results, newest first, with thumbnails from POST /v1/previews (kept in
// localStorage: the previews are cached assets, content-addressed).
let recent = [];
try {
  recent = JSON.parse(localStorage.getItem('cambium.recent') || '[]').filter((r) => r && r.text && r.key);
} catch {
  recent = [];
}
function saveRecent() {
  try {
    localStorage.setItem('cambium.recent', JSON.stringify(recent));
  } catch {
    /* private mode */
  }
}
function paintRecent() {
  ui.recent.replaceChildren(
    ...recent.map((r) => {
      const b = document.createElement('button');
      b.type = 'button';
      b.title = r.label;
      if (r.thumb) {
        const img = document.createElement('img');
        img.alt = r.label;
        img.addEventListener('error', () => {
          // evicted from the server's cache since: make it again next time
          r.thumb = null;
          r.failed = true;
          saveRecent();
          paintRecent();
        });
        img.src = r.thumb;
        b.append(img);
      } else {
        const s = document.createElement('span');
        s.className = 'pending';
        s.textContent = r.failed ? 'no preview' : 'rendering…';
        b.append(s);
      }
      b.addEventListener('click', () => {
        ui.spec.value = r.text;
        const body = parseBody();
        if (body) syncControls(body);
        generate();
      });
      return b;
    }),
  );
}
async function addRecent(text, body, meta) {
  const old = recent.find((r) => r.key === meta.key);
  recent = recent.filter((r) => r.key !== meta.key);
  const label = `${body && body.species ? `${body.species} ${body.seed ?? ''}` : 'spec'} · ${fmtInt(meta.triangles)} triangles`;
  const entry = old && old.thumb ? { ...old, text, label } : { key: meta.key, text, label, thumb: null };
  recent.unshift(entry);
  recent = recent.slice(0, RECENT_MAX);
  saveRecent();
  paintRecent();
  if (entry.thumb || !body) return;
  try {
    const preview = { ...(body.preview || {}), width: THUMB_SIZE, height: THUMB_SIZE };
    const res = await post('/v1/previews', JSON.stringify(derived(body, { preview })));
    entry.thumb = (await res.json()).asset;
  } catch {
    entry.failed = true;
  }
  saveRecent();
  paintRecent();
}

// ---- wiring -----------------------------------------------------------------------

ui.species.addEventListener('change', onSpecies);
for (const c of [ui.seed, ui.voxel, ui.model, ui.junction, ui.bark, ui.lod, ui.compression, ui.wind, ui.material]) c.addEventListener('change', onControl);
ui.lodShow.addEventListener('change', showLevel);
ui.generate.addEventListener('click', generate);
ui.spec.addEventListener('input', () => {
  const body = parseBody();
  if (body) syncControls(body);
});
ui.spec.addEventListener('keydown', (e) => {
  if (e.key === 'Enter' && (e.ctrlKey || e.metaKey)) generate();
});
ui.wireframe.addEventListener('change', applyMaterials);
ui.uv.addEventListener('change', () => {
  applyMaterials();
  const row = ui.stats.querySelector('tr[data-stat="material"] td');
  if (row && view.meta) row.textContent = materialRow(view.meta)[1];
});
ui.wind.addEventListener('change', applyWind);  // at rest at once; onControl asks for the data
ui.impostor.addEventListener('change', showImpostor);
ui.flow.addEventListener('change', () => {
  if (ui.flow.checked) showFlow();
  else if (view.flow) {
    view.flow.visible = false;
    requestRender();
  }
});
for (const b of document.querySelectorAll('[data-download]')) b.addEventListener('click', () => downloadAs(b.dataset.download));

// ---- the forest view (?operation=ID): forest.js ------------------------------------

let forestView = null;
let forestPainted = 0;

// After each render of the forest: what it drew (three.js counts an InstancedMesh's
// triangles times its instances), on the viewport once every instance draws what it
// wants: data-state "ready", data-triangles-drawn, data-draw-calls, data-bytes-downloaded
// (the /v1/ bodies since the view opened, as sent), data-levels ("n0,n1,...": instances
// drawn at each level), data-impostors, data-culled.
function forestDrawn() {
  const f = forestView, info = renderer.info.render, d = ui.viewport.dataset;
  f.stats.triangles = info.triangles;
  f.stats.calls = info.calls;
  ++f.stats.frames;
  const settled = f.settled();
  if (settled) {
    const c = f.counts(), bytes = f.downloaded();
    Object.assign(d, {
      trianglesDrawn: String(info.triangles), drawCalls: String(info.calls), bytesDownloaded: String(bytes.api),
      bytesAll: String(bytes.all), levels: c.levels.join(','), impostors: String(c.impostors), culled: String(c.culled),
    });
    if (d.state !== 'ready') endBusy('ready', `${fmtInt(f.instances.length)} instances on screen`);
  } else if (d.state === 'ready') {
    d.state = 'loading';
  }
  const now = performance.now();
  if (settled || now - forestPainted > 500) {
    forestPainted = now;
    showStats(forestRows());
  }
}

function forestRows() {
  const f = forestView, c = f.counts(), bytes = f.downloaded();
  let full = 0;
  for (const i of f.instances) {
    const l = f.trees[i.tree].levels[0];
    full += l.triangles + l.leafTriangles;
  }
  const drawn = c.levels.map((n, k) => `L${k} ${fmtInt(n)}`).concat([`impostors ${fmtInt(c.impostors)}`, `outside the view ${fmtInt(c.culled)}`]);
  return [
    ['forest', `${fmtInt(f.instances.length)} instances of ${fmtInt(f.trees.length)} distinct trees`],
    ['drawn as', drawn.join(' · ')],
    ['triangles', `${fmtInt(f.stats.triangles)} drawn (all at level 0: ${fmtInt(full)})`],
    ['draw calls', fmtInt(f.stats.calls)],
    ['downloaded', `${fmtBytes(bytes.api)} of trees, impostors and manifest${f.pending ? ` (${f.pending} loading)` : ''}`],
    ['frame', frames.n ? `${fmtMs(frames.mean)} (${fps(frames.mean)} fps)` : '– (orbit)'],
  ];
}

async function openForest(id) {
  document.body.classList.add('forest');
  performance.setResourceTimingBufferSize(100000);
  setBusy('waiting for the batch');
  try {
    const op = await waitForOperation(id, (done, total) => setBusy(`batch: ${done} of ${total} instances`));
    setBusy('reading the manifest');
    const f = new ForestView({ scene, camera, controls, renderer, gltfLoader, grid, viewport: ui.viewport, requestRender });
    await f.open(op.response.manifest);
    forestView = f;
    window.cambiumViewer.forest = f;
    setBusy('loading the trees in view');
    requestRender();
  } catch (e) {
    endBusy('error', 'failed');
    showProblem({ title: 'Cannot open the forest', detail: String(e.message || e) }, null);
  }
}

async function start() {
  paintRecent();
  const q = new URLSearchParams(location.search);
  if (q.has('operation')) {
    await openForest(q.get('operation'));
    return;
  }
  setBusy('loading species');
  let list = [];
  try {
    const res = await fetch('/v1/species');
    if (!res.ok) throw new ProblemError(await readProblem(res), null);
    list = (await res.json()).species;
  } catch (e) {
    endBusy('error', 'failed');
    showProblem(e.problem || { title: 'Cannot reach cambiumd', detail: String(e.message || e) }, null);
    return;
  }
  ui.species.replaceChildren(
    ...list.map((s) => new Option(`${s.common_name} (${s.scientific_name})`, s.name)),
    new Option('(custom spec)', ''),
  );
  const names = list.map((s) => s.name);
  const species = names.includes(q.get('species')) ? q.get('species') : names.includes(DEFAULT_SPECIES) ? DEFAULT_SPECIES : names[0];
  ui.species.value = species;
  ui.seed.value = q.has('seed') ? q.get('seed') : '1';
  ui.voxel.value = q.get('voxel') || '';  // empty: the preset's voxel size
  const body = applyControls({ species, seed: 1 });
  writeBody(body);
  await generate();
}
start();

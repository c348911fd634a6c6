// The forest view (docs/viewer.md#the-forest-view, issue 26 part 4): `/?operation=ID` opens
// a finished batch (POST /v1/batches) and draws its manifest's instances with per-instance
// levels of detail and octahedral impostors at distance.
//
// What is drawn, per distinct tree t and what it is drawn with (a level k or its impostor):
//  - wood: one THREE.InstancedMesh per mesh of level k's .glb, an instance per placement
//    drawn at k;
//  - leaves: one InstancedMesh per leaf mesh of level k's .glb (EXT_mesh_gpu_instancing in
//    the tree's own file), an instance per (placement drawn at k) x (leaf of level k): the
//    placement's matrix times the leaf's, composed here as the scene .glb composes them;
//  - impostor: one InstancedMesh of the impostor quad (impostor.js's material with
//    instancing), an instance per placement drawn as an impostor.
// So the draw calls are at most (meshes of the levels in use + 1) per distinct tree,
// whatever the number of instances, and nothing of a level is downloaded before an
// instance needs it.
//
// Which one an instance draws, from the camera's distance d to its bounding sphere's
// centre: the manifest's switch distances are for its `lod_switch` view (60 degrees, 1080
// pixels, 1 pixel); this viewport's are those times its own H / (2 tan(fov / 2)) over the
// manifest's (the deviation projected to at most one pixel of this viewport), times the
// instance's scale (the deviation was measured on the unscaled tree). The instance draws
// its impostor when d reaches the impostor's switch distance (one atlas texel at most one
// pixel), else the coarsest level whose switch distance d reaches. An instance whose
// sphere is outside the view frustum draws nothing. While a level is being downloaded its
// instances draw the nearest loaded stand-in (a coarser level first, then the impostor,
// then a finer level), so the view fills in from coarse to fine.
//
// The placements: the manifest's transforms are in the service's z-up frame and place the
// tree's mesh (the child of its .glb's y-up root node R), so a y-up viewer draws a mesh of
// the .glb at R T R^-1 times the mesh's own world matrix in the .glb (the impostor, which
// lives in the .glb's y-up frame, at R T R^-1).
import * as THREE from 'three';
import { impostorMaterial } from './impostor.js';

const TREE_TO_WORLD = new THREE.Matrix4().makeRotationX(-Math.PI / 2);
const WORLD_TO_TREE = new THREE.Matrix4().makeRotationX(Math.PI / 2);
const IMPOSTOR = -2;  // an instance's choice: its impostor (levels are 0, 1, ...; -1 culled)
const CULLED = -1;

async function getJson(url) {
  const res = await fetch(url);
  if (!res.ok) {
    let detail = '';
    try {
      const p = await res.json();
      detail = p.detail || p.title || '';
    } catch {
      /* not JSON */
    }
    throw new Error(`GET ${url}: ${res.status} ${detail}`);
  }
  return res.json();
}

// Polls GET /v1/operations/{id} until it is done; onProgress(done, total, metadata).
export async function waitForOperation(id, onProgress) {
  for (;;) {
    const op = await getJson(`/v1/operations/${encodeURIComponent(id)}`);
    if (op.done) {
      if (op.error) throw new Error(`operation ${id} failed: ${op.error.message || JSON.stringify(op.error)}`);
      return op;
    }
    const p = (op.metadata && op.metadata.progress) || {};
    onProgress(p.done || 0, p.total || 0, op.metadata || {});
    await new Promise((r) => setTimeout(r, 1000));
  }
}

// Grows an InstancedMesh's instance buffers to hold n instances (at least), keeping none.
function reserve(mesh, n) {
  if (mesh.instanceMatrix.count >= n) return;
  let cap = Math.max(16, mesh.instanceMatrix.count);
  while (cap < n) cap *= 2;
  mesh.instanceMatrix = new THREE.InstancedBufferAttribute(new Float32Array(cap * 16), 16);
  mesh.instanceMatrix.setUsage(THREE.DynamicDrawUsage);
  if (mesh.userData.leafColors) {
    mesh.instanceColor = new THREE.InstancedBufferAttribute(new Float32Array(cap * 3), 3);
    mesh.instanceColor.setUsage(THREE.DynamicDrawUsage);
  }
}

// The forest view. ctx: { scene, camera, controls, renderer, gltfLoader, grid, viewport,
// requestRender, status(text) }. Resolves once the manifest is read and the first view
// is being loaded; `forest.ready` resolves when that view is on screen.
export class ForestView {
  constructor(ctx) {
    this.ctx = ctx;
    this.group = new THREE.Group();
    this.group.name = 'forest';
    this.trees = [];
    this.instances = [];
    this.pending = 0;  // downloads under way
    this.dirty = true;  // the instances' choices must be made again
    this.stats = { triangles: 0, calls: 0, frames: 0 };
    this.lastFill = 0;
    this.renderMs = 0;  // the last render call's time (main.js measures it)
    this.t0 = performance.now();
    this.fetchedBytes = 0;  // the bodies this view fetched itself (manifest, levels, impostors)
    this.woodMaterial = new THREE.MeshStandardMaterial({ color: 0xb6a490, roughness: 0.85, metalness: 0 });
    this.woodColorMaterial = new THREE.MeshStandardMaterial({ color: 0xffffff, vertexColors: true, roughness: 0.85, metalness: 0 });
    this.leafMaterial = new THREE.MeshStandardMaterial({ color: 0xffffff, side: THREE.DoubleSide, roughness: 0.75, metalness: 0 });
    this.frustum = new THREE.Frustum();
    this.sphere = new THREE.Sphere();
  }

  async bytes(url) {
    const res = await fetch(url);
    if (!res.ok) throw new Error(`GET ${url}: ${res.status}`);
    const buf = await res.arrayBuffer();
    this.fetchedBytes += buf.byteLength;
    return buf;
  }

  // Reads the manifest (its URL, from the operation's response) and lays the forest out.
  async open(manifestUrl) {
    const text = new TextDecoder().decode(await this.bytes(manifestUrl));
    const m = JSON.parse(text);
    this.manifest = m;
    const sw = m.lod_switch || { fov_deg: 60, viewport_height_px: 1080, max_error_px: 1 };
    this.manifestK = sw.viewport_height_px / (2 * Math.tan(THREE.MathUtils.degToRad(sw.fov_deg / 2)) * sw.max_error_px);
    for (const t of m.trees) {
      const levels = (t.lods && t.lods.length ? t.lods : [{ level: 0, asset: t.asset, switch_distance: 0, triangles: t.triangles,
        leaf_triangles: (t.foliage && t.foliage.triangles) || 0 }]).map((l) => ({
        level: l.level, asset: l.asset, switchDistance: l.switch_distance || 0,
        triangles: l.triangles, leafTriangles: l.leaf_triangles || 0, state: 'none', parts: null,
      }));
      const b = t.bounds && t.bounds.min ? t.bounds : { min: [-1, -1, 0], max: [1, 1, 2] };
      const centre = new THREE.Vector3((b.min[0] + b.max[0]) / 2, (b.min[1] + b.max[1]) / 2, (b.min[2] + b.max[2]) / 2);
      const radius = 0.5 * Math.hypot(b.max[0] - b.min[0], b.max[1] - b.min[1], b.max[2] - b.min[2]);
      this.trees.push({
        index: t.tree, key: t.key, levels, centre, radius, count: 0,
        impostor: t.impostor ? {
          ...t.impostor, switchDistance: t.impostor.switch_distance, state: 'none', mesh: null,
          // mips of the atlases, halved down to 16 px a view (the metadata's "mips" say which)
          mips: Math.max(0, Math.floor(Math.log2(t.impostor.resolution / 16))), mip: -1, upgrading: false,
        } : null,
        wantMip: Infinity,  // the finest atlas mip an instance drawn as the impostor needs now
        drawn: new Map(),  // choice -> instance indices drawn with it (this frame's)
      });
    }
    const T = new THREE.Matrix4();
    for (const inst of m.instances) {
      const tree = this.trees[inst.tree];
      const r = inst.transform;
      T.set(...r[0], ...r[1], ...r[2], ...r[3]);
      const place = new THREE.Matrix4().multiplyMatrices(TREE_TO_WORLD, T).multiply(WORLD_TO_TREE);  // R T R^-1
      const centre = tree.centre.clone().applyMatrix4(new THREE.Matrix4().multiplyMatrices(TREE_TO_WORLD, T));
      const s = inst.scale ? Math.max(...inst.scale) : new THREE.Vector3().setFromMatrixScale(T).x;
      this.instances.push({ tree: inst.tree, place, centre, radius: tree.radius * s, scale: s, choice: CULLED, drawn: CULLED });
      ++tree.count;
    }
    this.ctx.scene.add(this.group);
    this.frame();
  }

  // The default camera: the whole forest in view (the box of its instances' spheres, all
  // 8 corners inside the view) from +z (the service frame's -y), 25 degrees above
  // the horizon, as the single-tree view frames its tree.
  frame() {
    const { camera, controls, grid } = this.ctx;
    const box = new THREE.Box3();
    for (const i of this.instances) {
      box.expandByPoint(i.centre.clone().addScalar(i.radius));
      box.expandByPoint(i.centre.clone().subScalar(i.radius));
    }
    if (box.isEmpty()) return;
    const c = box.getCenter(new THREE.Vector3());
    const el = THREE.MathUtils.degToRad(25), az = 0;
    const dir = new THREE.Vector3(Math.sin(az) * Math.cos(el), Math.sin(el), Math.cos(az) * Math.cos(el));
    // the nearest distance along dir from which the box's 8 corners are all in view (with
    // 4% to spare), by bisection on the frustum test
    const corners = [];
    for (let k = 0; k < 8; ++k)
      corners.push(new THREE.Vector3(k & 1 ? box.max.x : box.min.x, k & 2 ? box.max.y : box.min.y, k & 4 ? box.max.z : box.min.z));
    const fits = (dist) => {
      camera.position.copy(c).addScaledVector(dir, dist);
      camera.lookAt(c);
      camera.updateMatrixWorld();
      return corners.every((p) => {
        const q = p.clone().project(camera);
        return q.z < 1 && Math.abs(q.x) <= 0.96 && Math.abs(q.y) <= 0.96;
      });
    };
    let lo = 0, hi = box.getSize(new THREE.Vector3()).length() * 4;
    camera.near = 0.01;
    camera.far = hi * 2;
    camera.updateProjectionMatrix();
    for (let k = 0; k < 40; ++k) {
      const mid = 0.5 * (lo + hi);
      if (fits(mid)) hi = mid;
      else lo = mid;
    }
    const dist = hi;
    controls.target.copy(c);
    camera.position.copy(c).addScaledVector(dir, dist);
    camera.near = Math.max(0.1, dist / 1000);
    camera.far = dist * 4;
    camera.updateProjectionMatrix();
    const side = Math.max(box.max.x - box.min.x, box.max.z - box.min.z, 10);
    grid.scale.setScalar(side * 1.1 / 20);
    grid.position.set(c.x, 0, c.z);
    controls.update();
    this.dirty = true;
  }

  // This viewport's switch distances over the manifest's.
  viewScale() {
    const { camera, renderer } = this.ctx;
    const h = renderer.getDrawingBufferSize(new THREE.Vector2()).y;
    const k = h / (2 * Math.tan(THREE.MathUtils.degToRad(camera.fov / 2)));
    return k / this.manifestK;
  }

  // What instance i would like to draw, at distance d (in its tree's units: d / scale).
  want(tree, d) {
    if (tree.impostor && d >= tree.impostor.switchDistance) return IMPOSTOR;
    let k = 0;
    for (let j = 1; j < tree.levels.length; ++j) if (d >= tree.levels[j].switchDistance) k = j;
    return k;
  }

  ready(tree, choice) {
    return choice === IMPOSTOR ? tree.impostor && tree.impostor.state === 'ready' : tree.levels[choice].state === 'ready';
  }

  // The loaded stand-in for `choice`: coarser levels first, then the impostor, then finer.
  standIn(tree, choice) {
    if (this.ready(tree, choice)) return choice;
    const n = tree.levels.length;
    const from = choice === IMPOSTOR ? n : choice;
    for (let k = from + 1; k < n; ++k) if (this.ready(tree, k)) return k;
    if (choice !== IMPOSTOR && tree.impostor && this.ready(tree, IMPOSTOR)) return IMPOSTOR;
    for (let k = Math.min(from, n) - 1; k >= 0; --k) if (this.ready(tree, k)) return k;
    return CULLED;
  }

  load(tree, choice) {
    const item = choice === IMPOSTOR ? tree.impostor : tree.levels[choice];
    if (item.state !== 'none') return;
    item.state = 'loading';
    ++this.pending;
    const job = choice === IMPOSTOR ? this.loadImpostor(tree) : this.loadLevel(tree, item);
    job.then(() => {
      item.state = 'ready';
    }, (e) => {
      item.state = 'failed';
      console.warn(`forest: tree ${tree.index} ${choice === IMPOSTOR ? 'impostor' : `level ${choice}`}: ${e.message || e}`);
    }).finally(() => {
      --this.pending;
      tree.dirty = true;
      this.ctx.requestRender();
    });
  }

  async loadLevel(tree, item) {
    const gltf = await this.ctx.gltfLoader.parseAsync(await this.bytes(item.asset), '');
    const root = gltf.scene;
    root.updateMatrixWorld(true);
    const parts = [];
    root.traverse((o) => {
      if (!o.isMesh) return;
      const local = o.matrixWorld.clone();
      let mesh;
      if (o.isInstancedMesh) {
        // The tree's own leaf placements (and colours): composed with each placement here.
        const leaves = new Float32Array(o.count * 16);
        for (let j = 0; j < o.count; ++j) {
          const mj = new THREE.Matrix4();
          o.getMatrixAt(j, mj);
          mj.premultiply(local).toArray(leaves, j * 16);
        }
        let colors = null;
        if (o.instanceColor) {  // 8-bit normalized in the file: getX denormalizes
          const c = o.instanceColor;
          colors = new Float32Array(o.count * 3);
          for (let j = 0; j < o.count; ++j) colors.set([c.getX(j), c.getY(j), c.getZ(j)], j * 3);
        }
        const geo = o.geometry;
        for (const name of Object.keys(geo.attributes))  // per-leaf attributes (wind) would not line up
          if (geo.attributes[name].isInstancedBufferAttribute) geo.deleteAttribute(name);
        mesh = new THREE.InstancedMesh(geo, this.leafMaterial, 0);
        mesh.userData.leafColors = !!colors;
        Object.assign(mesh.userData, { leaves, colors, leafCount: o.count });
      } else {
        const geo = o.geometry;
        if (!geo.attributes.normal) geo.computeVertexNormals();
        for (const name of Object.keys(geo.attributes)) if (name.startsWith('_')) geo.deleteAttribute(name);
        mesh = new THREE.InstancedMesh(geo, geo.attributes.color ? this.woodColorMaterial : this.woodMaterial, 0);
        mesh.userData.local = local;
      }
      if (o.material && o.material.dispose) o.material.dispose();
      mesh.frustumCulled = false;  // culled per instance here
      mesh.count = 0;
      mesh.name = `tree ${tree.index} level ${item.level}${o.isInstancedMesh ? ' leaves' : ''}`;
      parts.push(mesh);
      this.group.add(mesh);
    });
    item.parts = parts;
  }

  // The coarsest atlas mip (0: the atlas itself, m: "mips"[m - 1], 2^m times coarser)
  // whose texels are at most a pixel at distance d (the tree's units): the impostor's
  // switch distance times 2^m.
  mipFor(tree, d) {
    const imp = tree.impostor;
    let m = imp.finest || 0;
    while (m < imp.mips && d >= imp.switchDistance * 2 ** (m + 1)) ++m;
    return m;
  }

  // The atlases of mip m as textures and the metadata the material reads for them.
  async atlas(meta, m) {
    const src = m === 0 ? { resolution: meta.resolution, ...meta.images } : meta.mips[m - 1];
    // the PNGs' bytes as they are (no premultiplied alpha, no colour conversion), decoded
    // from the fetched body (the page's CSP lets no loader fetch a blob: URL)
    const [color, nd] = await Promise.all([src.color, src.normal_depth].map(async (path) => {
      const buf = await this.bytes(path);
      const bitmap = await createImageBitmap(new Blob([buf], { type: 'image/png' }),
        { imageOrientation: 'none', premultiplyAlpha: 'none', colorSpaceConversion: 'none' });
      return new THREE.Texture(bitmap);
    }));
    return { color, nd, meta: { ...meta, resolution: src.resolution } };
  }

  // A finer mip for a tree whose nearest impostor instance came closer.
  upgradeImpostor(tree) {
    const imp = tree.impostor;
    if (imp.state !== 'ready' || imp.upgrading || tree.wantMip >= imp.mip) return;
    imp.upgrading = true;
    ++this.pending;
    const m = tree.wantMip;
    this.atlas(imp.meta, m).then(({ color, nd, meta }) => {
      const old = imp.mesh.material;
      imp.mesh.material = impostorMaterial(meta, color, nd);
      old.uniforms.uColor.value.dispose();
      old.uniforms.uNormalDepth.value.dispose();
      old.dispose();
      imp.mip = m;
    }, (e) => {
      imp.finest = imp.mip;  // no finer one will come
      console.warn(`forest: tree ${tree.index} impostor mip ${m}: ${e.message || e}`);
    }).finally(() => {
      imp.upgrading = false;
      --this.pending;
      this.ctx.requestRender();
    });
  }

  async loadImpostor(tree) {
    const meta = JSON.parse(new TextDecoder().decode(await this.bytes(tree.impostor.asset)));
    const imp = tree.impostor;
    imp.mips = Math.min(imp.mips, (meta.mips || []).length);
    const m = Math.min(imp.mips, Number.isFinite(tree.wantMip) ? tree.wantMip : imp.mips);
    const { color, nd, meta: at } = await this.atlas(meta, m);
    imp.mip = m;
    const geometry = new THREE.PlaneGeometry(2, 2);
    const mesh = new THREE.InstancedMesh(geometry, impostorMaterial(at, color, nd), 0);
    mesh.frustumCulled = false;
    mesh.count = 0;
    mesh.name = `tree ${tree.index} impostor`;
    tree.impostor.mesh = mesh;
    tree.impostor.meta = meta;
    this.group.add(mesh);
  }

  // Chooses what every instance draws and fills the instance buffers of the trees whose
  // instances changed; before a render. Returns whether anything is to be drawn anew.
  // While levels are still downloading, the buffers are refilled (and so the forest drawn
  // again) at most every `throttleMs` (3 times the last render's time, at least 250 ms): a
  // software renderer takes seconds a frame, and the downloads wait for the main thread.
  update(now = performance.now()) {
    const { camera } = this.ctx;
    camera.updateMatrixWorld();
    this.frustum.setFromProjectionMatrix(new THREE.Matrix4().multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse));
    const scale = this.viewScale();
    const cam = camera.position;
    if (this.dirty) for (const tree of this.trees) tree.dirty = true;
    this.dirty = false;
    for (const tree of this.trees) tree.wantMip = Infinity;
    for (const inst of this.instances) {
      const tree = this.trees[inst.tree];
      this.sphere.set(inst.centre, inst.radius);
      let choice = CULLED;
      if (this.frustum.intersectsSphere(this.sphere)) {
        const d = cam.distanceTo(inst.centre) / (inst.scale * scale);
        choice = this.want(tree, d);
        if (choice === IMPOSTOR) tree.wantMip = Math.min(tree.wantMip, this.mipFor(tree, d));
        this.load(tree, choice);
        inst.choice = choice;
        choice = this.standIn(tree, choice);
      } else inst.choice = CULLED;
      if (choice !== inst.drawn) {
        inst.drawn = choice;
        tree.dirty = true;
      }
    }
    for (const tree of this.trees) if (tree.impostor && Number.isFinite(tree.wantMip)) this.upgradeImpostor(tree);
    if (!this.trees.some((t) => t.dirty)) return false;
    if (this.pending > 0 && now - this.lastFill < Math.max(250, 3 * this.renderMs)) return false;
    this.lastFill = now;
    for (const tree of this.trees) if (tree.dirty) tree.drawn.clear();
    this.instances.forEach((inst, i) => {
      const d = this.trees[inst.tree].drawn;
      if (inst.drawn === CULLED || !this.trees[inst.tree].dirty) return;
      if (!d.has(inst.drawn)) d.set(inst.drawn, []);
      d.get(inst.drawn).push(i);
    });
    for (const tree of this.trees) if (tree.dirty) this.fill(tree);
    return true;
  }

  // Fills tree's instance buffers from tree.drawn (choice -> instances).
  fill(tree) {
    tree.dirty = false;
    const m = new THREE.Matrix4(), leaf = new THREE.Matrix4();
    for (let k = -2; k < tree.levels.length; ++k) {
      if (k === CULLED) continue;
      const list = tree.drawn.get(k) || [];
      if (k === IMPOSTOR) {
        const mesh = tree.impostor && tree.impostor.mesh;
        if (!mesh) continue;
        reserve(mesh, list.length);
        list.forEach((i, j) => mesh.setMatrixAt(j, this.instances[i].place));
        mesh.count = list.length;
        mesh.instanceMatrix.needsUpdate = true;
        continue;
      }
      for (const mesh of tree.levels[k].parts || []) {
        const u = mesh.userData;
        if (u.leaves) {
          const n = list.length * u.leafCount;
          reserve(mesh, n);
          const out = mesh.instanceMatrix.array, col = mesh.instanceColor && mesh.instanceColor.array;
          let at = 0;
          for (const i of list) {
            const place = this.instances[i].place;
            for (let j = 0; j < u.leafCount; ++j, ++at) {
              leaf.fromArray(u.leaves, j * 16);
              m.multiplyMatrices(place, leaf).toArray(out, at * 16);
              if (col) col.set(u.colors.subarray(j * 3, j * 3 + 3), at * 3);
            }
          }
          mesh.count = n;
          if (col) mesh.instanceColor.needsUpdate = true;
        } else {
          reserve(mesh, list.length);
          list.forEach((i, j) => mesh.setMatrixAt(j, m.multiplyMatrices(this.instances[i].place, u.local)));
          mesh.count = list.length;
        }
        mesh.instanceMatrix.needsUpdate = true;
      }
    }
  }

  // Whether every instance draws what it wants (nothing left to download for this view).
  settled() {
    if (this.trees.some((t) => t.impostor && t.impostor.state === 'ready' && t.wantMip < t.impostor.mip)) return false;
    return this.pending === 0 && this.instances.every((i) => i.choice === i.drawn || i.choice === CULLED ||
      (i.choice === IMPOSTOR ? this.trees[i.tree].impostor.state === 'failed' : this.trees[i.tree].levels[i.choice].state === 'failed'));
  }

  // Counts of instances by what they draw: { levels: [n0, n1, ...], impostors, culled }.
  counts() {
    const levels = [], c = { levels, impostors: 0, culled: 0 };
    for (const i of this.instances) {
      if (i.drawn === CULLED) ++c.culled;
      else if (i.drawn === IMPOSTOR) ++c.impostors;
      else levels[i.drawn] = (levels[i.drawn] || 0) + 1;
    }
    for (let k = 0; k < levels.length; ++k) levels[k] = levels[k] || 0;
    return c;
  }

  // What came over the network since the view opened: the resource timing entries' body
  // sizes (gzip as sent) of /v1/ requests, and of everything (the Draco decoder included).
  downloaded() {
    let api = 0, all = 0;
    for (const e of performance.getEntriesByType('resource')) {
      if (e.startTime < this.t0) continue;
      const n = e.encodedBodySize || 0;
      all += n;
      if (new URL(e.name, location.href).pathname.startsWith('/v1/')) api += n;
    }
    return { api, all, fetched: this.fetchedBytes };
  }
}

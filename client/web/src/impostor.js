// Octahedral impostors in three.js (docs/impostors.md): the material that draws a tree
// from cambiumd's atlases (POST /v1/impostors) on one camera-facing quad.
//
// The atlases hold views x views tiles; tile (i, j) (column i, row j from the top) is the
// tree seen orthographically from the hemi-octahedral direction of the grid point
// (i / (views - 1), j / (views - 1)) of the unit square, framing the ball (centre, radius)
// exactly (server/preview/impostor.hpp has the formulas; this file repeats them in GLSL):
//
//   a = 2 p - 1, x' = (a.x + a.y) / 2, y' = (a.x - a.y) / 2, z' = 1 - |x'| - |y'|,
//   d = normalize(x', y', z') in the service's z-up frame (x, y, z) = (X, -Z, Y) of glTF's y-up.
//
// Per fragment the material:
//  1. takes the direction from the ball's centre towards the camera in the impostor's own
//     frame (the glTF y-up frame of the tree's .glb, so the impostor is placed as the .glb
//     is), turns it into the service frame and encodes it: p = encode(d) (the horizon when
//     the camera is below it);
//  2. finds the three nearest views: the grid quad holding p (N - 1) split along its
//     (0, 0)-(1, 1) diagonal, weights the barycentric coordinates in that triangle;
//  3. for each view, marches the fragment's camera ray through that view's height field
//     (its tile's depth, the normal + depth atlas's alpha: radius (2 a - 1) along the
//     view's forward axis from the centre's plane) and takes the tile's texel where the ray
//     first passes behind a covered texel's depth, by at most 3 steps (32 steps, 4
//     bisections), at the point's
//     (right, up) coordinates (right = normalize(-d.y, d.x, 0), +x at the zenith; up =
//     right x -d): parallax-corrected, so the three views agree where the wood is;
//  4. blends colour (weighted by each view's coverage) and coverage, discards below
//     alphaTest (0.5), and with `lit` shades the blended normal of the normal + depth atlas
//     (world-space, y-up, 0..255) with one directional light and an ambient term.
// The quad is a billboard of the ball: the vertex shader turns it to the camera and sizes
// it to the ball's silhouette from the camera's position (radius d / sqrt(d^2 - r^2) in the
// plane through the centre), so the mesh's own orientation is not used.
//
// Colours are the atlas's sRGB bytes written as they are (no colour-space transform, as
// the previews are), so an impostor looks like the previews of its views.
import * as THREE from 'three';

const vertexShader = /* glsl */ `
uniform vec3 uCentre;
uniform float uRadius;
varying vec3 vPos;     // the billboard point, impostor frame
varying vec3 vCam;     // the camera, impostor frame
varying vec3 vAx, vAy, vAz;  // the impostor frame's axes in view space (the normals' transform)
void main() {
  // An InstancedMesh of impostors (the forest view): each instance's matrix places its
  // tree's .glb frame, as modelMatrix does a single mesh.
  mat4 model = modelMatrix;
#ifdef USE_INSTANCING
  model = modelMatrix * instanceMatrix;
#endif
  mat3 mv = mat3(viewMatrix * model);
  vAx = mv[0];
  vAy = mv[1];
  vAz = mv[2];
  vec3 cam = (inverse(model) * vec4(cameraPosition, 1.0)).xyz;
  vec3 toCam = cam - uCentre;
  float dist = max(length(toCam), 1.0001 * uRadius);
  toCam /= dist;
  vec3 upRef = abs(toCam.y) > 0.999 ? vec3(0.0, 0.0, -1.0) : vec3(0.0, 1.0, 0.0);
  vec3 right = normalize(cross(upRef, toCam));
  vec3 up = cross(toCam, right);
  float size = uRadius * dist / sqrt(dist * dist - uRadius * uRadius);
  vec3 p = uCentre + size * (position.x * right + position.y * up);
  vPos = p;
  vCam = cam;
  gl_Position = projectionMatrix * viewMatrix * model * vec4(p, 1.0);
}
`;

const fragmentShader = /* glsl */ `
uniform sampler2D uColor;
uniform sampler2D uNormalDepth;
uniform float uViews;
uniform float uResolution;
uniform vec3 uCentre;
uniform float uRadius;
uniform float uAlphaTest;
uniform bool uLit;
uniform vec3 uLight;      // towards the light, view space
uniform float uAmbient;
varying vec3 vPos;
varying vec3 vCam;
varying vec3 vAx, vAy, vAz;

vec3 toService(vec3 v) { return vec3(v.x, -v.z, v.y); }
vec3 toGltf(vec3 v) { return vec3(v.x, v.z, -v.y); }

vec2 hemiOctEncode(vec3 d) {
  d.z = max(d.z, 0.0);
  float s = abs(d.x) + abs(d.y) + d.z;
  vec2 q = d.xy / max(s, 1e-9);
  return vec2(q.x + q.y + 1.0, q.x - q.y + 1.0) * 0.5;
}
vec3 hemiOctDecode(vec2 p) {
  vec2 a = 2.0 * p - 1.0;
  vec2 q = vec2(a.x + a.y, a.x - a.y) * 0.5;
  return normalize(vec3(q, 1.0 - abs(q.x) - abs(q.y)));
}

// The tile coordinates (in [0, 1]^2, v down) of point x (service frame, relative to the
// centre) in the view with axes rt, up; false outside the tile.
bool tileUv(vec3 x, vec3 rt, vec3 up, out vec2 uv) {
  uv = vec2(0.5 + dot(x, rt) / (2.0 * uRadius), 0.5 - dot(x, up) / (2.0 * uRadius));
  return all(greaterThanEqual(uv, vec2(0.0))) && all(lessThanEqual(uv, vec2(1.0)));
}
void fetchView(vec2 ij, vec2 uv, out vec4 color, out vec4 nd) {
  float h = 0.5 / uResolution;  // stay inside the tile: no bleeding from the next one
  vec2 at = (ij + clamp(uv, vec2(h), vec2(1.0 - h))) / uViews;
  color = texture2D(uColor, at);
  nd = texture2D(uNormalDepth, at);
}

// One view's colour + coverage and normal + depth where the ray o + t r meets the surface
// that view shows: the view's tiles are a height field (depth along its forward axis,
// normal_depth's alpha), marched from radius in front of the centre to radius behind in
// STEPS steps for the first point of the ray behind the surface (the texel covered, its
// depth <= the point's, by at most THICK steps: a shell, not a solid extruded backwards),
// then bisected REFINE times (parallax: the views agree on where
// the wood is, not only on the plane through the centre). Coverage 0 when the ray meets
// nothing in that view.
#define STEPS 32
#define REFINE 4
#define THICK 3.0  // steps: how far behind a texel's depth a ray point still meets it
void sampleView(vec2 ij, vec3 o, vec3 r, out vec4 color, out vec4 nd) {
  vec3 d = hemiOctDecode(ij / (uViews - 1.0));
  vec3 rt = vec3(-d.y, d.x, 0.0);
  rt = dot(rt, rt) > 1e-12 ? normalize(rt) : vec3(1.0, 0.0, 0.0);
  vec3 up = cross(rt, -d);
  vec3 fwd = -d;
  vec3 c = toService(uCentre);
  color = vec4(0.0);
  nd = vec4(0.5, 0.5, 0.5, 1.0);
  float den = dot(r, fwd);
  if (den < 1e-3) return;  // the ray runs along the view's image plane or towards its camera
  vec3 oc = o - c;
  float z0 = dot(oc, fwd);  // the ray point at depth z: oc + ((z - z0) / den) r
  float zPrev = -uRadius;
  for (int s = 0; s <= STEPS; ++s) {
    float z = -uRadius + 2.0 * uRadius * float(s) / float(STEPS);
    vec2 uv;
    vec4 cs, ns;
    if (!tileUv(oc + ((z - z0) / den) * r, rt, up, uv)) {
      zPrev = z;
      continue;
    }
    fetchView(ij, uv, cs, ns);
    float surf = (ns.a * 2.0 - 1.0) * uRadius;
    if (cs.a >= 0.5 && surf <= z && z - surf <= THICK * 2.0 * uRadius / float(STEPS)) {
      // the surface lies between zPrev (in front of it) and z: bisect
      float lo = zPrev, hi = z;
      for (int k = 0; k < REFINE; ++k) {
        float m = 0.5 * (lo + hi);
        vec2 um;
        vec4 cm, nm;
        bool inside = tileUv(oc + ((m - z0) / den) * r, rt, up, um);
        if (inside) fetchView(ij, um, cm, nm);
        if (inside && cm.a >= 0.5 && (nm.a * 2.0 - 1.0) * uRadius <= m) hi = m;  // (behind: no thickness test)
        else lo = m;
      }
      tileUv(oc + ((hi - z0) / den) * r, rt, up, uv);
      fetchView(ij, uv, color, nd);
      color.a = 1.0;
      return;
    }
    zPrev = z;
  }
}

void main() {
  vec3 o = toService(vPos);
  vec3 r = normalize(toService(vPos - vCam));
  vec3 toCam = normalize(toService(vCam - uCentre));
  vec2 g = clamp(hemiOctEncode(toCam) * (uViews - 1.0), vec2(0.0), vec2(uViews - 1.0));
  vec2 cell = min(floor(g), vec2(uViews - 2.0));
  vec2 f = g - cell;
  vec2 v0 = cell, v1, v2;
  vec3 w;
  if (f.x >= f.y) {
    v1 = cell + vec2(1.0, 0.0);
    v2 = cell + vec2(1.0, 1.0);
    w = vec3(1.0 - f.x, f.x - f.y, f.y);
  } else {
    v1 = cell + vec2(1.0, 1.0);
    v2 = cell + vec2(0.0, 1.0);
    w = vec3(1.0 - f.y, f.x, f.y - f.x);
  }
  vec4 c0, c1, c2, n0, n1, n2;
  sampleView(v0, o, r, c0, n0);
  sampleView(v1, o, r, c1, n1);
  sampleView(v2, o, r, c2, n2);
  float alpha = w.x * c0.a + w.y * c1.a + w.z * c2.a;
  if (alpha < uAlphaTest) discard;
  vec3 wa = w * vec3(c0.a, c1.a, c2.a);
  vec3 rgb = (wa.x * c0.rgb + wa.y * c1.rgb + wa.z * c2.rgb) / max(wa.x + wa.y + wa.z, 1e-6);
  if (uLit) {
    vec3 n = wa.x * (n0.rgb * 2.0 - 1.0) + wa.y * (n1.rgb * 2.0 - 1.0) + wa.z * (n2.rgb * 2.0 - 1.0);
    n = normalize(mat3(vAx, vAy, vAz) * normalize(n));
    rgb *= uAmbient + (1.0 - uAmbient) * max(dot(n, normalize(uLight)), 0.0);
  }
  gl_FragColor = vec4(rgb, 1.0);
}
`;

// The material of an impostor whose metadata (POST /v1/impostors's answer) is `meta`, with
// its two atlases as textures. options: lit (default true), light (view space, towards
// the light), ambient (0.55), alphaTest (0.5).
export function impostorMaterial(meta, colorTexture, normalDepthTexture, options = {}) {
  for (const t of [colorTexture, normalDepthTexture]) {
    t.flipY = false;  // row 0 of the PNG is v = 0
    t.colorSpace = THREE.NoColorSpace;
    t.generateMipmaps = false;  // mip levels would mix the tiles
    t.minFilter = THREE.LinearFilter;
    t.magFilter = THREE.LinearFilter;
    t.needsUpdate = true;
  }
  const s = meta.sphere;
  return new THREE.ShaderMaterial({
    uniforms: {
      uColor: { value: colorTexture },
      uNormalDepth: { value: normalDepthTexture },
      uViews: { value: meta.views },
      uResolution: { value: meta.resolution },
      uCentre: { value: new THREE.Vector3(s.centre[0], s.centre[1], s.centre[2]) },
      uRadius: { value: s.radius },
      uAlphaTest: { value: options.alphaTest ?? 0.5 },
      uLit: { value: options.lit ?? true },
      uLight: { value: new THREE.Vector3(...(options.light || [-0.45, 0.55, 0.7])) },
      uAmbient: { value: options.ambient ?? 0.55 },
    },
    vertexShader,
    fragmentShader,
    side: THREE.DoubleSide,
  });
}

// A THREE.Mesh drawing the impostor (a 2 x 2 quad the vertex shader turns and sizes; its
// bounding sphere is the ball's, so frustum culling works). Place it where the tree's
// .glb would go: both are in the tree's glTF y-up frame.
export function impostorMesh(meta, colorTexture, normalDepthTexture, options = {}) {
  const geometry = new THREE.PlaneGeometry(2, 2);
  const s = meta.sphere;
  geometry.boundingSphere = new THREE.Sphere(new THREE.Vector3(...s.centre), s.radius);
  const mesh = new THREE.Mesh(geometry, impostorMaterial(meta, colorTexture, normalDepthTexture, options));
  mesh.name = 'impostor';
  mesh.userData.impostor = meta;
  return mesh;
}

// POSTs `spec` to base + /v1/impostors, loads both atlases and resolves to the mesh.
export async function loadImpostor(base, spec, options = {}) {
  const res = await fetch(`${base}/v1/impostors`, {
    method: 'POST',
    headers: { 'Content-Type': 'application/json' },
    body: typeof spec === 'string' ? spec : JSON.stringify(spec),
  });
  const meta = await res.json();
  if (!res.ok) throw new Error(`POST /v1/impostors: ${res.status} ${meta.detail || ''}`);
  // as ImageBitmaps: the bytes as they are (no premultiplied alpha, no colour conversion)
  const loader = new THREE.ImageBitmapLoader();
  loader.setOptions({ imageOrientation: 'none', premultiplyAlpha: 'none', colorSpaceConversion: 'none' });
  const [color, nd] = await Promise.all([meta.images.color, meta.images.normal_depth].map(
    async (path) => new THREE.Texture(await loader.loadAsync(base + path))));
  return impostorMesh(meta, color, nd, options);
}

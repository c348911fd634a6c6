// The one table of output versions: each number is part of the cache key of every result
// it affects, and is bumped when the same inputs would give other values or bytes (the
// golden test tests/engine/test_golden_values.cpp fails when values change and the
// version did not). Every layer reads its own entry from here, and the engine puts the
// entries a result depends on into its key (engine/key.cpp), so there is one place to
// look and one place to bump.
#pragma once

namespace cambium::versions {

// The layout of the key material itself (engine/key.cpp: canonical JSON; 3: mesh keys
// carry "twigs").
inline constexpr int key = 3;
// Field programs, per model: what model::build writes for the same parameters.
inline constexpr int blobtree = 5;    // 3: bent cones framed at the arc's middle; 4: joint compensation (JOINT terms); 5: its weight axial, smoothstepped, fading no faster than a crotch's fields
inline constexpr int cone_blend = 1;
// mesh::make_surface: the adaptive surface for the same field and options (2: a max_error
// that the first simplification misses is tightened only near the samples beyond it, also in
// simplify_within's levels of detail).
inline constexpr int surface = 2;
// lod: the levels of detail Engine::make_lods makes from the same base and chain (in the
// key of every mesh with "lod"; 1, not in the keys: every error and ratio level simplified
// from the base; 2: an error level after an error level of the base simplified from that
// level, a ratio level after a ratio level of the base from that level, both measured
// against the base).
inline constexpr int lod = 2;
// volume: the .vdb grids for the same field (2: distances reinitialised by
// LevelSetTracker::normalize).
inline constexpr int volume = 2;
// flow::simulate: the trails for the same field and parameters (2: u carried by the
// particles, the loop cap; 3: beams and assignment along a bent internode's arc).
inline constexpr int flow = 3;
// bark: the geometric bark for the same trails (3: trails extended to the base; 4: spots
// at most spot_max_height above their base, samples at jittered gaps along the trail, the
// background's shade a non-periodic noise over space, ribbons along the branch's axis).
inline constexpr int bark = 4;
// encode: the bytes written for the same mesh (2: a +Y-up root node, meshes welded on
// their quantization grid, the meshopt .glb; 3: texture seams split into u + 1 copies,
// TANGENT with the bark material, its texcoords at 16 bits; 4: the meshopt .glb's triangles in
// strip order; 5: the meshopt .glb in spatial chunks of at most 65,535 vertices, 16-bit indices).
inline constexpr int encoder = 5;
// foliage: the leaves placed and encoded for the same skeleton, species data and
// parameters (with the species presets' hash in the key).
inline constexpr int foliage = 2;  // 2: 20-byte instance views, meshopt-compressed in meshopt .glb
// twigs: the tubes mesh::make_tubes makes for the same skeleton and voxel, and which
// internodes mesh::select_tubes makes tubes (mesh/twigs.hpp); part of every mesh key with
// "twigs": "tubes".
inline constexpr int twigs = 1;
// wind: the _WIND data mesh::WindField writes (mesh/wind.hpp); part of every .glb key with
// "mesh": {"wind": true}.
inline constexpr int wind = 1;
// material: the bark maps material::make_bark_maps draws and how encode::add_bark_material
// embeds them; part of every .glb key with "material": {"type": "bark"} and of the maps'
// own asset key (engine material_key; 2: the material's and images' asset keys in extras).
inline constexpr int material = 2;
// ridges: the ridge discolouration mesh::darken_ridges writes into COLOR_0 (mesh/ridges.hpp);
// part of every .glb key with "material": {"ridges": r > 0}.
inline constexpr int ridges = 1;
// preview: the PNG sphere-traced for the same field and options (with the render kernels'
// hash; 2: the leaves composited in, framed with the wood, the foliage in the key).
inline constexpr int preview = 2;

// impostor: the octahedral impostor's atlases and quad (preview/impostor.hpp, the engine's
// run_impostor) for the same field, leaves and options; part of every impostor key with the
// render kernels' hash (engine impostor_key).
// 2: the atlases' mips (halve_atlas, down to 16 px a view) are parts of the impostor.
// 3: leaves at most 4 px across are splatted (ImpostorParams::splat_px, composite.hpp);
//    the PNGs deflated with Z_RLE over Paeth rows (preview::kImpostorPng).
// 4: the march no longer restarts lanes at most h apart (kernels/render_math.inc): rays
//    that float rounding kept at one point until the evaluation cap (a miss) now reach the
//    surface, and a few rays' samples move (the render kernels' hash rekeys previews too).
inline constexpr int impostor = 4;

}  // namespace cambium::versions

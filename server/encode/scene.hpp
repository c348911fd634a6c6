// Instanced scenes: one .glb holding each distinct tree once and placing every instance
// of it with EXT_mesh_gpu_instancing (the forest scenes of POST /v1/batches).
//
// Contract: each SceneTree's glb is a .glb as encode_glb writes it (any glTF 2.0 binary
// whose meshes use only accessors, buffer views, materials and their textures: no skins or
// animations), or as encode_glb_meshopt writes it, either of them possibly with leaves that
// add_instanced_meshes added (instances.hpp) and a textured material that
// add_bark_material added (material.hpp); its meshes are copied with their
// Draco or EXT_meshopt_compression buffer views untouched (a meshopt tree's views keep their
// data in the BIN chunk and their sizes in the scene's fallback buffer, buffer 1), so the
// scene decodes to exactly the trees' own meshes. The translation and uniform scale of a
// tree's mesh node (a meshopt tree's KHR_mesh_quantization dequantization) are folded into
// its instances' placements, since EXT_mesh_gpu_instancing applies a node's own transform
// after the instance's; the tree's own root (its y-up rotation) is replaced by the scene's. The scene has one root node,
// "forest", that turns the service's z-up frame into glTF's y-up (a -90 degree rotation
// about x), and below it one node per tree (named by SceneTree::name) with one mesh per
// source mesh and an EXT_mesh_gpu_instancing extension whose TRANSLATION, ROTATION
// (unit quaternion x, y, z, w) and SCALE accessors hold the placements in the z-up frame.
//
// Leaves: EXT_mesh_gpu_instancing does not nest, so a tree's leaf nodes (the children of
// its root with EXT_mesh_gpu_instancing, read with decode_instances) become, per leaf mesh
// (copied once, byte for byte), one node "<tree name>/<leaf mesh name>" below "forest"
// whose instances are every (tree placement x leaf placement): world = T_t R_t S_t T_l R_l
// S_l, the leaf's placement dequantized by its node in the tree's z-up frame, written by
// write_instances (add_instanced_meshes' quantized encoding, over the whole forest's extent:
// a translation step of half the leaves' extent / 32767, a scale step of that / 65535),
// with the leaf's colour. The tree's own leaf records are not copied. For a uniform tree
// scale the composition is exact; for a non-uniform one (R_t S_t R_l S_l is not a TRS in
// general) the leaf's position is exact, each leaf axis gets its exact length (|S_t R_l
// e_k| s_l,k) and the rotation is R_t times the rotation nearest (polar decomposition) to
// S_t R_l with unit columns: the shear that such a scale puts on a turned leaf is dropped.
// Levels: a tree with SceneTree::levels gets a group node "<name>" below "forest" holding
// its own nodes (wood and leaves, as above) and, per level k, a group node "<name> lod k"
// holding that level's, placed at the same instances; those groups are not in the scene's
// hierarchy but named by the first group's MSFT_lod extension ("ids", finest first; with
// extras "MSFT_screencoverage" when screen_coverage is given), declared in extensionsUsed
// only, so a viewer without MSFT_lod draws level 0. *foliage counts level 0's leaves.
// Images (in buffer views of the BIN chunk) are embedded once per identity: an image's
// asset key (extras "cambium_asset": the bark maps of a species and age, add_bark_material)
// or else the SHA-256 of its bytes; the scene has one sampler per distinct sampler and one
// texture per distinct (sampler, image), and every tree keeps its own materials (each
// tree's wood material its own KHR_texture_transform scale) referring to them. *images (if
// given) receives the images embedded and their bytes.
// *foliage (if given) receives the leaf instances, leaf meshes and the triangles those
// instances draw. EXT_mesh_gpu_instancing is declared in extensionsUsed (a viewer without
// it draws one instance per tree and leaf mesh); the trees' required extensions
// (KHR_draco_mesh_compression, EXT_meshopt_compression, KHR_mesh_quantization) stay
// required. Throws std::invalid_argument for a tree without instances or a non-finite
// placement, and std::runtime_error for a malformed or unsupported .glb.
#pragma once
#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace cambium::encode {

struct Placement {
    std::array<float, 3> translation{0, 0, 0};
    std::array<float, 4> rotation{0, 0, 0, 1};  // unit quaternion x, y, z, w
    std::array<float, 3> scale{1, 1, 1};
};

struct SceneTree {
    const std::vector<uint8_t>* glb = nullptr;
    std::vector<Placement> instances;
    std::string name;
    // Levels of detail after glb (each a .glb as glb may be), finest first: see the
    // contract's "Levels". screen_coverage (empty, or one per level and glb): MSFT_lod's
    // extras "MSFT_screencoverage", the fraction of the viewport's height below which a
    // viewer switches to the next level.
    std::vector<const std::vector<uint8_t>*> levels;
    std::vector<double> screen_coverage;
};

// What a scene's leaves come to.
struct SceneFoliage {
    size_t leaves = 0;       // leaf instances: over the trees, leaves x placements
    size_t leaf_meshes = 0;  // leaf meshes (each tree's, once)
    size_t triangles = 0;    // triangles the leaf instances draw
};

// What a scene's images come to.
struct SceneImages {
    size_t images = 0;  // embedded, each once
    size_t bytes = 0;   // their bytes
};

std::vector<uint8_t> encode_instanced_scene(const std::vector<SceneTree>& trees, SceneFoliage* foliage = nullptr,
                                            SceneImages* images = nullptr);

}  // namespace cambium::encode

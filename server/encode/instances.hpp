// Instanced meshes added to a single-tree .glb: the foliage of a tree (a few small leaf
// meshes, each drawn at thousands of placements with EXT_mesh_gpu_instancing).
//
// add_instanced_meshes() takes a .glb as encode_glb or encode_glb_meshopt writes it (node 0
// the +Y-up root "tree") and appends, per InstancedMesh: its mesh (plain accessors: float
// POSITION, NORMAL, TEXCOORD_0 with glTF's v, uint16 or uint32 indices), one material
// shared by all of them (double-sided, white base colour tinted by the instance colour),
// and a child node of the root with EXT_mesh_gpu_instancing attributes, each in its own
// buffer view, 20 bytes per instance (KHR_mesh_quantization types, declared required):
//   TRANSLATION  normalized short VEC3 (stride 8), over the node's own translation o and
//                uniform scale k (half the instances' extent: steps of k / 32767);
//   ROTATION     normalized byte VEC4 (stride 4), the unit quaternion x, y, z, w (steps of
//                1/127 per component: about a degree);
//   SCALE        normalized unsigned byte VEC3 (stride 4), the scale over the mesh's
//                largest smax (steps of smax / 255); the mesh's positions are stored
//                multiplied by f = smax / k, which the node's scale k undoes, so a leaf
//                keeps its size (f is in the node's extras, "cambium_mesh_scale");
//   _COLOR_0     normalized unsigned byte VEC4 (stride 4), linear RGB, A = 1;
//   _WIND        (when the mesh has it) normalized unsigned byte VEC4 (stride 4), the
//                wind data at the instance's translation (mesh/wind.hpp);
// in the service's z-up frame below the root's rotation. On a meshopt .glb (its
// EXT_meshopt_compression fallback buffer second) the four views are compressed with
// libmeshoptimizer's vertex codec ("ATTRIBUTES" mode, no filter; data in the BIN chunk,
// sizes in the fallback buffer, which grows by them); the leaf meshes stay plain.
// EXT_mesh_gpu_instancing is declared used, not required (a viewer without it draws each
// leaf mesh once). The wood's meshes, accessors and buffer views are kept byte for byte;
// the BIN chunk grows by the new data.
//
// Contract: throws std::invalid_argument for a mesh without triangles or instances, a
// non-finite placement, or a colour (or non-empty wind) count other than the instances';
// std::runtime_error for
// a .glb it cannot extend (not encode_glb's layout).
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/trimesh.hpp"
#include "encode/scene.hpp"

namespace cambium::encode {

struct InstancedMesh {
    std::string name;
    TriMesh mesh;                                    // positions, normals, texcoords (TriMesh's v)
    std::vector<Placement> instances;
    std::vector<std::array<float, 3>> colors;        // linear RGB in [0, 1], one per instance
    std::vector<std::array<uint8_t, 4>> wind;        // _WIND (mesh/wind.hpp), one per instance, or empty
};

struct InstancedMaterial {
    std::string name = "leaf";
    float roughness = 0.75f;
    bool double_sided = true;
};

std::vector<uint8_t> add_instanced_meshes(const std::vector<uint8_t>& glb, const std::vector<InstancedMesh>& meshes,
                                          const InstancedMaterial& material = {});

// The instances of `im` written into a document being built (a forest scene, scene.hpp),
// in add_instanced_meshes' encoding (plain views, no meshopt): their buffer views (buffer
// 0, the data appended to `bin` at 4-byte boundaries) and accessors appended to
// doc["bufferViews"] and doc["accessors"], and a float POSITION accessor of im.mesh's
// positions (the leaf's own, unscaled) multiplied by the node's mesh scale, for the mesh
// `mesh` that the caller has put in the document with its other attributes: the caller
// points that mesh's POSITION at `positions`. `node` draws mesh `mesh` (named im.name,
// its translation, scale and extras dequantizing the instances). The caller adds the node
// and declares EXT_mesh_gpu_instancing (used) and KHR_mesh_quantization (used and
// required). Throws std::invalid_argument for no instances or positions, a non-finite
// placement or a colour (or non-empty wind) count other than the instances'.
struct WrittenInstances {
    nlohmann::json node;
    size_t positions = 0;  // the accessor index
};
WrittenInstances write_instances(nlohmann::json& doc, std::vector<uint8_t>& bin, const InstancedMesh& im,
                                 size_t mesh);
// The POSITION accessor write_instances writes: `mesh`'s positions times `scale` (the
// node's extras "cambium_mesh_scale", 1 when absent), float, with min and max; its index.
// For a node whose instances another node already holds (a scene's level of detail with
// the same leaves on simplified leaf meshes).
size_t write_positions(nlohmann::json& doc, std::vector<uint8_t>& bin, const TriMesh& mesh, float scale);

// Adds `ext` to the document's `list` ("extensionsUsed" or "extensionsRequired"), made an
// array if absent, unless it is there.
void declare_extension(nlohmann::json& doc, const char* list, const char* ext);

// The instanced meshes of a .glb that add_instanced_meshes wrote: each node's mesh name,
// its instances dequantized (the node's translation and scale and the mesh scale applied,
// in the root's z-up frame; meshopt views decompressed), colours, wind when present, and
// the mesh's positions and indices when it is plain accessors (its first primitive's, the
// mesh scale divided out: the leaf's own; no other attribute is read; empty for a
// compressed mesh). For tests and tools;
// untrusted input: throws std::runtime_error when malformed.
std::vector<InstancedMesh> decode_instances(const std::vector<uint8_t>& glb);

}  // namespace cambium::encode

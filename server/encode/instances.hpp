// Instanced meshes added to a single-tree .glb: the foliage of a tree (a few small leaf
// meshes, each drawn at thousands of placements with EXT_mesh_gpu_instancing).
//
// add_instanced_meshes() takes a .glb as encode_glb or encode_glb_meshopt writes it (node 0
// the +Y-up root "tree") and appends, per InstancedMesh: its mesh (plain accessors: float
// POSITION, NORMAL, TEXCOORD_0 with glTF's v, uint16 or uint32 indices), one material
// shared by all of them (double-sided, white base colour tinted by the instance colour),
// and a child node of the root with EXT_mesh_gpu_instancing attributes in one interleaved
// 24-byte record per instance (KHR_mesh_quantization types, declared required):
// TRANSLATION (normalized short VEC3) and SCALE (normalized unsigned short VEC3) over the
// node's own translation and uniform scale (which dequantize them: the node's transform
// applies after the instance's), ROTATION (normalized short VEC4, a unit quaternion x, y,
// z, w), and _COLOR_0 (normalized unsigned byte VEC4 in its own view, linear RGB, A = 1), in the service's
// z-up frame below the root's rotation. EXT_mesh_gpu_instancing is declared used, not
// required (a viewer without it draws each leaf mesh once). The wood's meshes, accessors
// and buffer views are kept byte for byte; the BIN chunk grows by the new data.
//
// Contract: throws std::invalid_argument for a mesh without triangles or instances, a
// non-finite placement, or a colour count other than the instances'; std::runtime_error for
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
};

struct InstancedMaterial {
    std::string name = "leaf";
    float roughness = 0.75f;
    bool double_sided = true;
};

std::vector<uint8_t> add_instanced_meshes(const std::vector<uint8_t>& glb, const std::vector<InstancedMesh>& meshes,
                                          const InstancedMaterial& material = {});

// The instances of `im` (placements and colours; its mesh is not read) written into a
// document being built, in add_instanced_meshes' encoding: their buffer views (buffer 0,
// the data appended to `bin` at 4-byte boundaries) and accessors appended to
// doc["bufferViews"] and doc["accessors"]; returns the node that draws mesh `mesh` with
// them (named im.name, its translation and scale dequantizing them). The caller adds the
// node and declares EXT_mesh_gpu_instancing (used) and KHR_mesh_quantization (used and
// required). For the forest scenes' leaves (scene.hpp). Throws std::invalid_argument for
// no instances, a non-finite placement or a colour count other than the instances'.
nlohmann::json write_instances(nlohmann::json& doc, std::vector<uint8_t>& bin, const InstancedMesh& im, size_t mesh);

// The instanced meshes of a .glb that add_instanced_meshes wrote: each node's mesh name,
// its instances dequantized (the node's translation and scale applied, in the root's
// z-up frame), colours. The meshes' geometry is not read (empty). For tests and tools;
// untrusted input: throws std::runtime_error when malformed.
std::vector<InstancedMesh> decode_instances(const std::vector<uint8_t>& glb);

}  // namespace cambium::encode

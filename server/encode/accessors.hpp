// Internal to the encode library (meshopt.cpp): decode_glb's path for primitives stored as
// glTF accessors (the meshopt .glb, or plain buffer views), the accessor reader behind it
// (also decode_instances'), and the vertex codec the instanced meshes' views use.
#pragma once
#include <cstdint>
#include <vector>

#include <nlohmann/json.hpp>

#include "encode/encode.hpp"

namespace cambium::encode {

// True when the primitive has no KHR_draco_mesh_compression extension.
bool glb_uses_accessors(const nlohmann::json& prim);

// Appends a triangle primitive read from its accessors (EXT_meshopt_compression views are
// decompressed and unfiltered) to `out`: positions through the mesh node's translation and
// uniform scale (KHR_mesh_quantization), normals renormalised, texcoords in TriMesh's
// convention (v flipped back), colours and _WIND as 8-bit. The booleans choose which
// attributes to read (each must be present then). Untrusted input: throws
// std::runtime_error when malformed.
void append_accessor_primitive(const GlbParts& glb, const nlohmann::json& prim, bool normals, bool texcoords,
                               bool colors, TriMesh& out, bool wind = false, bool tangents = false);

// Accessor `ai` as `comps` doubles per element (its count in *count_out), through its
// buffer view (EXT_meshopt_compression views decompressed and unfiltered; normalized
// integers mapped to [-1, 1] or [0, 1]). Untrusted input: throws std::runtime_error.
std::vector<double> read_accessor(const nlohmann::json& doc, const GlbParts& glb, uint64_t ai, size_t comps,
                                  size_t* count_out);

// `count` elements of `stride` bytes (a multiple of 4, at most 256) compressed with
// libmeshoptimizer's vertex codec, format version 0 (EXT_meshopt_compression "ATTRIBUTES").
std::vector<uint8_t> meshopt_encode_attributes(const void* data, size_t count, size_t stride);

}  // namespace cambium::encode

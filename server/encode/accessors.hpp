// Internal to the encode library: decode_glb's path for primitives stored as glTF
// accessors (the meshopt .glb, or plain buffer views), in meshopt.cpp.
#pragma once
#include <nlohmann/json.hpp>

#include "encode/encode.hpp"

namespace cambium::encode {

// True when the primitive has no KHR_draco_mesh_compression extension.
bool glb_uses_accessors(const nlohmann::json& prim);

// Appends a triangle primitive read from its accessors (EXT_meshopt_compression views are
// decompressed and unfiltered) to `out`: positions through the mesh node's translation and
// uniform scale (KHR_mesh_quantization), normals renormalised, texcoords in TriMesh's
// convention (v flipped back), colours as 8-bit. The booleans choose which attributes to read
// (each must be present then). Untrusted input: throws std::runtime_error when malformed.
void append_accessor_primitive(const GlbParts& glb, const nlohmann::json& prim, bool normals, bool texcoords,
                               bool colors, TriMesh& out);

}  // namespace cambium::encode

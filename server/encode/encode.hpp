// Encoders: TriMesh -> Draco .drc bytes and -> .glb with KHR_draco_mesh_compression.
//
// Contract: the mesh is valid (see trimesh.hpp); options were validated by spec::parse.
// position_bits == 0 picks the smallest quantization whose error is <= voxel_size / 4
// (auto_position_bits). Decoders are for tests, the CLI and clients; they take untrusted
// bytes and throw std::runtime_error on malformed input.
#pragma once
#include <cstdint>
#include <vector>

#include "core/trimesh.hpp"
#include "spec/spec.hpp"

namespace cambium::encode {

// Smallest bit count in [8, 30] such that half a quantization step over the mesh's
// largest bounding-box extent is <= max_error.
int auto_position_bits(const TriMesh& mesh, double max_error);

std::vector<uint8_t> encode_drc(const TriMesh& mesh, const spec::Draco& opt, double voxel_size);
std::vector<uint8_t> encode_glb(const TriMesh& mesh, const spec::Draco& opt, double voxel_size);

TriMesh decode_drc(const std::vector<uint8_t>& bytes);
TriMesh decode_glb(const std::vector<uint8_t>& bytes);

}  // namespace cambium::encode

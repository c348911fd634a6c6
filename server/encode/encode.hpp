// Encoders: TriMesh -> Draco .drc bytes and -> .glb with KHR_draco_mesh_compression.
//
// Contract: the mesh is valid (see trimesh.hpp); options were validated by spec::parse.
// position_bits == 0 picks the smallest quantization whose error is <= voxel_size / 4
// (auto_position_bits). Decoders are for tests, the CLI and clients; they take untrusted
// bytes and throw std::runtime_error on malformed input. decode_glb merges all primitives of
// mesh 0 into one TriMesh; with several, it welds vertices on primitive boundaries whose
// position, normal and texcoord are bit-identical.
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
// One glTF mesh with glb_chunk_count(triangles) KHR_draco_mesh_compression primitives:
// spatial chunks of the mesh, encoded in parallel on one shared quantization grid, so
// shared vertices decode bit-identically and decode_glb welds them back. The chunk count,
// and so the bytes, follow the machine's thread count for meshes of >= 200 k triangles.
std::vector<uint8_t> encode_glb(const TriMesh& mesh, const spec::Draco& opt, double voxel_size);

// encode_glb with exactly `chunks` chunks (clamped to [1, triangle count]), encoded on up to
// one thread per hardware thread. The bytes depend only on the mesh, the options and `chunks`.
std::vector<uint8_t> encode_glb_chunks(const TriMesh& mesh, const spec::Draco& opt, double voxel_size,
                                       int chunks);

// encode_glb's chunk count, from the triangle count only (identical bytes on every
// machine): the largest power of two <= 16 that leaves >= 100 k triangles per chunk.
int glb_chunk_count(size_t triangles);

TriMesh decode_drc(const std::vector<uint8_t>& bytes);
TriMesh decode_glb(const std::vector<uint8_t>& bytes);

}  // namespace cambium::encode

// Encoders: TriMesh -> Draco .drc bytes and -> .glb with KHR_draco_mesh_compression.
//
// Contract: the mesh is valid (see trimesh.hpp); options were validated by spec::parse.
// position_bits == 0 picks the smallest quantization whose error is <= voxel_size / 4
// (auto_position_bits). Decoders are for tests, the CLI and clients; they take untrusted
// bytes and throw std::runtime_error on malformed input. decode_glb merges all primitives of
// mesh 0 into one TriMesh; with several, it welds vertices on primitive boundaries whose
// position, normal and texcoord are bit-identical.
//
// Shared quantization: the overloads taking a Quantization encode positions (and texcoords,
// when the Quantization has a uv box) on that explicit grid instead of one fitted to the
// mesh, so every level of detail and every chunk of every level made from one
// shared_quantization() lies on the same lattice: a decoded position is origin + q * step for
// an integer q in [0, 2^bits - 1] (computed as Draco does, in float), and a vertex present in
// two meshes at the same float position decodes to the same bits in both, so levels and
// chunks never crack against each other. Normals are quantized per value (octahedral), so
// equal normals in give equal normals out on any grid. Draco's encoder options keep floats
// as six-decimal text (std::to_string) and read them back, so an explicit origin and range
// must be Draco-exact (floats that survive that round trip: shared_quantization makes them
// so, rounding the origin down and the range up by < 1e-6); the overloads throw
// std::invalid_argument for one that is not, for bits outside [1, 30], and when a position
// (or texcoord) lies outside the grid's box. The overloads without a Quantization are
// unchanged, byte for byte.
#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include <nlohmann/json.hpp>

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

// One explicit quantization grid: positions over the cube [origin, origin + range]^3 with
// 2^bits - 1 steps; texcoords (has_uv) over the square fitted to the uv box [uv_lo, uv_hi]
// (TriMesh convention; the .glb flips v as glTF wants and fits the flipped box).
struct Quantization {
    int bits = 0;                      // position bits, [1, 30]
    std::array<float, 3> origin{};     // the minimum corner
    float range = 1;                   // the largest extent covered, > 0
    bool has_uv = false;
    std::array<float, 2> uv_lo{}, uv_hi{};
    double step() const { return double(range) / double((uint64_t(1) << bits) - 1); }
};

// The grid for a set of meshes encoded together (levels of detail, chunks): the union of
// their bounding boxes (origin its minimum corner rounded down to a Draco-exact float,
// range its largest extent from there rounded up) and the smallest bit count whose half step
// over that range is <= max_error (auto_position_bits' rule); the uv box is the union of the
// meshes' uv boxes when every non-empty mesh has texcoords. The finest level sets max_error.
Quantization shared_quantization(const std::vector<const TriMesh*>& meshes, double max_error);
// The same with encode_drc's rule for the bits: opt.position_bits when set, else
// max_error = voxel_size / 4 (pass the finest level's voxel size).
Quantization shared_quantization(const std::vector<const TriMesh*>& meshes, const spec::Draco& opt,
                                 double voxel_size);

std::vector<uint8_t> encode_drc(const TriMesh& mesh, const spec::Draco& opt, const Quantization& q);
std::vector<uint8_t> encode_glb(const TriMesh& mesh, const spec::Draco& opt, const Quantization& q);
std::vector<uint8_t> encode_glb_chunks(const TriMesh& mesh, const spec::Draco& opt, const Quantization& q,
                                       int chunks);

TriMesh decode_drc(const std::vector<uint8_t>& bytes);

// The .glb container (glTF 2.0 binary): split_glb checks the header and chunk framing of
// untrusted bytes and returns the JSON document and the BIN chunk (bin points into
// `bytes`; null and 0 without one), throwing std::runtime_error when malformed;
// glb_container writes a document and a BIN chunk (padded to 4 bytes) as a .glb, throwing
// std::runtime_error past 4 GiB.
struct GlbParts {
    nlohmann::json doc;
    const uint8_t* bin = nullptr;
    uint64_t bin_len = 0;
};
GlbParts split_glb(const std::vector<uint8_t>& bytes);
std::vector<uint8_t> glb_container(const nlohmann::json& doc, const std::vector<uint8_t>& bin);
TriMesh decode_glb(const std::vector<uint8_t>& bytes);

}  // namespace cambium::encode

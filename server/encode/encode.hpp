// Encoders: TriMesh -> Draco .drc bytes and -> .glb with KHR_draco_mesh_compression.
//
// Contract: the mesh is valid (see trimesh.hpp); options were validated by spec::parse.
// position_bits == 0 picks the smallest quantization whose error is <= voxel_size / 4
// (auto_position_bits), refined while a triangle would decode degenerate (prepare_grid).
// The overloads taking a voxel size encode a copy of the mesh welded on its grid
// (prepare_draco_grid over shared_quantization of the mesh alone), so what they write never
// decodes to a zero-area triangle; the engine welds its own meshes first (their triangle
// counts are what it reports) and calls the Quantization overloads. Decoders are for tests, the CLI and clients; they take untrusted
// bytes and throw std::runtime_error on malformed input. decode_glb merges all primitives of
// mesh 0 into one TriMesh; with several, or with texture coordinates (whose seams Draco's
// connectivity may split a vertex along), it welds vertices on boundary edges whose
// position, normal, texcoord and other attributes are bit-identical.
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
// (or texcoord) lies outside the grid's box. The Quantization overloads encode the mesh as
// given: weld it first (prepare_grid) for an answer without degenerate triangles.
#pragma once
#include "core/versions.hpp"
#include <array>
#include <cstdint>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/trimesh.hpp"
#include "spec/spec.hpp"

namespace cambium::encode {

// The version of what the encoders write, part of every mesh cache key (core/versions.hpp):
// a change that alters the bytes (or the meaning) of an encoded mesh bumps it.
inline constexpr int kEncoderVersion = versions::encoder;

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

// ---- Triangles that collapse on the grid (no decoded answer has a degenerate triangle).
//
// grid_coordinates: the integer grid point of every vertex (3 per vertex) as Draco quantizes
// on q (its float quantizer: floor((x - origin) * (2^bits - 1) / range + 0.5), clamped to the
// grid), which is also the meshopt GLB's 16-bit grid. Throws std::invalid_argument for bits
// outside [1, 30].
std::vector<uint32_t> grid_coordinates(const TriMesh& mesh, const Quantization& q);
// The triangles of `mesh` whose three grid points are collinear or coincide: zero area once
// decoded. Indices must be in range.
size_t degenerate_on_grid(const TriMesh& mesh, const Quantization& q);
// Collapses every edge whose two ends share a grid point, where the collapse keeps a closed
// 2-manifold (link condition), removing its two triangles and the merged vertex (the kept
// vertex keeps its own position, normal, texcoord and colour). Both ends decode to the same
// point, so the decoded surface is the one the grid gave, without its zero-area triangles;
// the mesh stays closed, manifold and outward, and every remaining vertex keeps its float
// position (so a shared grid's no-crack property holds). Returns the triangles removed.
// Throws std::invalid_argument for an index out of range.
size_t weld_on_grid(TriMesh& mesh, const Quantization& q);
// Flips the edge opposite the middle corner of each triangle whose three distinct grid
// points are collinear: (m, p, q) with m between p and q and its neighbour (q, p, d) become
// (m, p, d) and (m, d, q), unless the edge m-d already exists (manifoldness). Decoded, m lies
// on p-q, so the two new triangles tile the neighbour's decoded triangle exactly: the
// decoded surface is unchanged but for the zero-area triangle; vertices, triangle count and
// orientation are kept. Returns the flips made (a few passes). Indices must be in range.
size_t flip_flat_on_grid(TriMesh& mesh, const Quantization& q);
// Makes q a grid on which none of `meshes` (null entries skipped) has a degenerate
// triangle: welds every mesh (weld_on_grid) and flips its flat triangles
// (flip_flat_on_grid), and while some triangle is still flat (a collapse the link condition
// refused, a flip that would duplicate an edge) and `refine`, adds a position bit (at most 4
// past q.bits) and does both again. The meshes are changed in place;
// returns the grid to encode them on (q with its final bits), and the triangles removed in
// *welded when given. Without `refine` (explicit position bits) the bits stay; a flat
// triangle that welding cannot remove can then remain.
Quantization prepare_grid(const std::vector<TriMesh*>& meshes, Quantization q, bool refine,
                          size_t* welded = nullptr);
// prepare_grid over shared_quantization(meshes, opt, voxel_size), refining only automatic
// bits (opt.position_bits == 0): what the engine calls before encoding a mesh or a chain.
Quantization prepare_draco_grid(const std::vector<TriMesh*>& meshes, const spec::Draco& opt, double voxel_size,
                                size_t* welded = nullptr);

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
// The "nodes" of every single-tree .glb: node 0, the scene's root "tree", turns the
// service's z-up frame into glTF's +Y up (rotation -90 degrees about x, quaternion
// [-sqrt(1/2), 0, 0, sqrt(1/2)]) and has one child, node 1: `mesh_node` with "mesh": 0 (it may
// carry the translation and scale that dequantize KHR_mesh_quantization positions).
// Positions stay in the service's z-up frame; only the node turns them.
nlohmann::json y_up_nodes(nlohmann::json mesh_node);
// Decodes mesh 0 of a .glb: Draco primitives (as written by encode_glb) or accessor
// primitives (as written by encode_glb_meshopt: EXT_meshopt_compression views decoded with
// libmeshoptimizer's decoders and filters, KHR_mesh_quantization positions dequantized by the
// translation and uniform scale of the node holding mesh 0). Positions come back in the
// service's z-up frame: the root node's rotation to +Y up is not applied.
TriMesh decode_glb(const std::vector<uint8_t>& bytes);

// ---- meshopt .glb (spec "compression": "meshopt").
//
// The grid of meshes encoded together (a mesh, or every level of a chain: each level is its
// own .glb on this grid, so shared vertices dequantize to the same floats): prepare_grid over
// shared_quantization(meshes, max_error) (the Draco path's grid and rule: 2^bits - 1 steps
// over the shared cube, welded and flipped, refined while a triangle is flat), kept when it
// has at most 16 bits; else bits 0 (float positions). The meshes are changed in place;
// *welded gets the triangles removed.
Quantization prepare_meshopt_grid(const std::vector<TriMesh*>& meshes, double max_error, size_t* welded = nullptr);
// One .glb with EXT_meshopt_compression (required; the fallback buffer holds no data) and
// KHR_mesh_quantization: positions as uint16 on q (q.bits in [1, 16]; the mesh node's
// translation and scale dequantize them) or float (q.bits 0), octahedral 8-bit normals and
// tangents (TANGENT's w, the handedness, kept), exponent-filtered float texcoords (one
// exponent per vertex, a texcoord_bits mantissa as Draco's texcoord_bits), 8-bit colours;
// triangles and vertices reordered for the codecs; more than 65,535 vertices are written as
// several primitives (spatial chunks, 16-bit indices, seam vertices copied bit-identically,
// which decode_glb welds). The root node turns z-up into +Y up
// (y_up_nodes). Throws std::invalid_argument for a malformed mesh, other bits, or a
// position outside q's box.
std::vector<uint8_t> encode_glb_meshopt(const TriMesh& mesh, const Quantization& q, int texcoord_bits = 12);

}  // namespace cambium::encode

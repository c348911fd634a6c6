// Simplifier: closed tree mesh -> fewer triangles, and chains of levels of detail.
//
// Contract: simplify() runs meshoptimizer's (0.18) quadric edge-collapse simplifier,
// meshopt_simplify, on positions only (0.18 has no attribute-aware variant), with
// meshopt_SimplifyLockBorder (a closed input has no border; a cut piece keeps its rim), then
// orders the result with meshopt_optimizeVertexCache and meshopt_optimizeVertexFetch. It
// stops at whichever comes first: the target triangle count or the target error. Edge
// collapses only ever keep one of the two end points, so every output vertex is an input
// vertex, bit for bit: its position, normal and texcoord are copied through the remap
// (normals stay the field-gradient normals of the input unless recompute_normals), and a
// vertex kept by two levels encodes to the same quantized value on a shared grid.
//
// When the input is closed, 2-manifold, consistently oriented and free of degenerate
// triangles, so is the output, with the input's component count and Euler characteristic.
// meshoptimizer does not check the link condition: on thin twigs a collapse can pinch the
// surface into an edge shared by four triangles, or fold a tip into two triangles on the
// same three vertices. Each result is checked (those, and every defect is_closed_manifold
// names); the vertices at a
// defect are then locked (given three or more position-identical copies, which
// meshoptimizer never moves, and which lock their one-ring through the open edges they make)
// and the same target is tried again. When locking finds nothing new (or after
// kMaxAttempts - 4 tries), the target count is
// bisected between the broken result and the smallest valid one (the input at first) until
// they are within 0.5 % of the input's triangles; at most kMaxAttempts meshopt_simplify calls
// in all. The smallest valid result wins, so the output may have more triangles than asked;
// if no attempt is valid the input is returned unchanged (SimplifyStats::fell_back). An
// invalid input is simplified without that check.
//
// Errors: meshoptimizer's own error (the square root of its area-weighted quadric, the
// distance to the planes of the collapsed triangles) underestimates the distance between the
// surfaces, by up to ~2.5x on tree meshes. So with a target error the result is measured:
// the largest distance from every input vertex and triangle centroid to the output surface,
// and from every output vertex and triangle centroid to the input surface (a sampled,
// symmetric Hausdorff distance, SimplifyStats::deviation) is <= the target error; while it is
// not, meshoptimizer's error limit is scaled down by 0.8 * target / measured and the
// simplification redone (at most 5 times, within the same attempt budget; a result that
// never meets the bound is not returned: then the smallest valid one that did, or the
// input with fell_back).
// Relative errors are multiplied by meshopt_simplifyScale (the mesh's largest extent).
//
// lod_chain() simplifies the base once per level, each level from the base mesh (errors do
// not accumulate), and guarantees strictly decreasing triangle counts: a level whose result is
// not smaller than the previous level (or the base, for the first) is simplified again from
// the base with a target of one triangle less than the previous level, under the same error
// bound; if even that cannot get smaller (the mesh is at its topological minimum or at the
// level's error bound) the chain stops there, so it may hold fewer meshes than levels. It
// throws std::invalid_argument for a level with neither a ratio nor an error, a ratio outside
// [0, 1] or a negative or non-finite error.
#pragma once
#include <cstddef>
#include <cstdint>
#include <unordered_map>
#include <vector>

#include "core/trimesh.hpp"

namespace cambium::mesh {

struct SimplifyOptions {
    double ratio = 0.5;             // target triangles = ratio * input, in (0, 1]
    size_t target_triangles = 0;    // > 0: overrides ratio
    double target_error = 0;        // <= 0: no error bound (the count alone decides)
    bool error_absolute = false;    // target_error in world units, else relative to the extent
    bool recompute_normals = false; // area-weighted face normals instead of the input's
    bool validate = true;           // check (and retry / fall back) as in the contract
    bool check_deviation = true;    // with a target error, measure the result against the input
                                    // (false: meshoptimizer's error limit alone; the caller measures)
    bool lock_border = true;        // false: an open sheet's border simplifies too (a leaf's
                                    // outline; the result is not checked: an open input never is)
};

struct SimplifyStats {
    size_t triangles_in = 0, triangles_out = 0, vertices_in = 0, vertices_out = 0;
    double error = 0;         // meshoptimizer's result error, world units
    double deviation = 0;     // measured (see the contract) when there is an error bound
    double error_scale = 0;   // meshopt_simplifyScale: relative * scale = absolute
    int attempts = 0;         // meshopt_simplify calls
    size_t locked = 0;        // vertices locked to repair pinches (see the contract)
    bool fell_back = false;   // no attempt was valid (and within the bound): output == input
    size_t blocks_simplified = 0, blocks_reused = 0;  // simplify_parallel: block simplifications run / taken from its cache
    double ms = 0;            // wall time of the whole call
};

// One simplified level of detail: a fraction of the base triangle count and/or a maximum
// error in world units (0 = none; at least one of the two must be set).
struct LodLevel {
    double ratio = 0;         // (0, 1], or 0 for "as few as the error allows"
    double error = 0;         // world units, or 0 for "no bound"
};

inline constexpr int kMaxAttempts = 16;

TriMesh simplify(const TriMesh& mesh, const SimplifyOptions& opt, SimplifyStats* stats = nullptr);

// Levels in order, each with fewer triangles than the one before; result[i] is levels[i]
// (the base itself is not included). stats, when given, gets one entry per returned mesh.
std::vector<TriMesh> lod_chain(const TriMesh& base, const std::vector<LodLevel>& levels,
                               std::vector<SimplifyStats>* stats = nullptr);

// Parallel simplification for large meshes: the triangles are split into cubic blocks of
// edge `block` (by centroid) and each block is simplified on its own by meshopt_simplify,
// in parallel, with its rim locked (so blocks stitch back exactly); a second pass with the
// blocks shifted by half an edge simplifies the first pass's rims, and so on for `passes`.
// After each pass the whole result is checked as simplify() checks one (closed, manifold,
// the input's components and Euler characteristic); the vertices of any defect are locked
// (kept in place) and their blocks redone (4 rounds in all), then the blocks still holding
// a defect are put back as they were (3 rounds); a pass that still fails (or changes the
// topology with no local defect) is dropped and the previous pass's mesh returned. An input
// that is not a closed manifold is simplified without the check. Every pass works on indices
// into the input's vertices (the triangles vertex-cache ordered between passes, as compact
// orders them), and the result is compacted once. error: meshoptimizer's error limit in world units
// per block (0: none); target_triangles: each block is asked for its share of it (0: as
// far as the error allows). The result is not measured (the caller measures).
//
// tighter: smaller error limits in places, by cell of edge block / 2 (key parallel_cell_key(
// floor(x / (block / 2)), ...)): a block's limit is the smallest of error and its cells'
// (both passes' blocks cover whole cells). cache: the blocks' results kept from earlier
// calls on the same mesh (same positions and triangles, same block and passes); a block
// whose input (its triangles, locked vertices, limit and target) is the kept one's takes the
// kept result instead of being simplified again (meshopt_simplify is deterministic), so a
// call that tightens a few cells simplifies only their blocks and the blocks of later passes
// that their results reach (SimplifyStats::blocks_simplified, blocks_reused).
struct BlockCache {
    struct Entry {
        bool valid = false;
        double limit = 0;
        size_t target = 0;
        std::vector<uint32_t> input, locked, result;
    };
    // per pass, by block key: the block's last results (with and without the locks of the
    // topology rounds)
    std::vector<std::unordered_map<uint64_t, std::vector<Entry>>> passes;
};
struct ParallelOptions {
    double block = 0;
    double error = 0;
    size_t target_triangles = 0;
    int passes = 2;
    std::unordered_map<uint64_t, double> tighter;
    BlockCache* cache = nullptr;
};
uint64_t parallel_cell_key(int64_t i, int64_t j, int64_t k);
TriMesh simplify_parallel(const TriMesh& mesh, const ParallelOptions& opt, SimplifyStats* stats = nullptr);

// True when the mesh is closed, 2-manifold (edges and vertex fans), consistently oriented
// and has no repeated-index or zero-area triangles and no two triangles on the same three
// vertices; components and euler (V - E + F over referenced vertices) are filled either way
// when given.
bool is_closed_manifold(const TriMesh& mesh, size_t* components = nullptr, long* euler = nullptr);

}  // namespace cambium::mesh

// Surfaces with a stated error: the field's zero set meshed to a measured distance, or to a
// triangle budget.
//
// The reference is the field sampled at the request's voxel size (the `fine` field): its
// uniform contour, with every vertex moved onto the zero set of the trilinear interpolant of
// the samples (project_to_surface). surface_error() measures a mesh against it both ways,
// on samples, as a symmetric Hausdorff distance: the exact distance from every vertex and
// triangle centroid of the mesh to the reference's nearest triangle, and from every vertex
// of the reference to the mesh's nearest triangle (TriangleIndex), capped at `cap`; the
// deviation is the larger. (Measured against the interpolant's zero set itself, by Newton's
// method, the contour is up to 0.57 voxel off on gen_tree trees: cells where the contour
// bridges a gap thinner than a voxel. The uniform mesh is the reference the answer is held to.)
//
// make_surface() (SurfaceOptions) contours the fine field uniformly, moves the vertices onto
// the zero set (project_to_surface), then simplifies with meshoptimizer in parallel blocks
// (simplify_parallel: rims locked, two shifted passes, the topology of every block and of
// the whole kept, so no twig is pinched off or dropped):
//   max_error > 0 - with meshoptimizer's error limit at 0.35 max_error (its error, a distance
//     to planes, is 1.2-2.7x below the measured one on trees), measures the result; while the
//     measured deviation exceeds max_error, the limit is scaled by 0.7 max_error / distance
//     only in the cells (half a block) within four voxels of a sample farther than
//     max_error, and only the blocks whose limit or input changed are simplified again
//     (simplify_parallel's BlockCache); the result of every try is measured whole. After
//     kSimplifyTries, the projected contour itself is the answer (its deviation is ~0), and
//     SurfaceStats::error_met says whether the bound was met.
//   max_triangles = N > 0 - parallel passes with each block asked for its share of N, then
//     (when the blocks' rims held it above N) simplify() on the whole mesh; the result is
//     measured. A contour with fewer than N triangles is returned as it is, projected (the
//     finest this voxel gives); when the topology check stops the simplifier above N, throws
//     BudgetTooSmall with the smallest count it made.
//   both 0 - the uniform contour (extract()), not projected.
// Coarser contours (re-evaluating the field at 2-4 voxels) were tried and are not used: at
// thin twigs their vertices lie more than a voxel off the zero set, and twigs split from
// the tree (docs/performance.md).
// Normals come from the field gradient at the final vertices; blended texture coordinates
// (summed programs) when asked.
#pragma once
#include <array>
#include <cstddef>
#include <vector>
#include <stdexcept>
#include <string>

#include "compute/sparse_field.hpp"
#include "core/cancel.hpp"
#include "core/versions.hpp"
#include "core/trimesh.hpp"
#include "mesh/distance.hpp"

namespace cambium::mesh {

// Part of every mesh cache key (core/versions.hpp): bumped when make_surface() makes other
// meshes for the same inputs.
inline constexpr int kSurfaceVersion = versions::surface;
inline constexpr int kNewtonSteps = 6;
inline constexpr int kSimplifyTries = 4;
inline constexpr int kBlockVoxels = 64;  // edge of simplify_parallel's blocks, in fine voxels

struct SurfaceError {
    double to_surface = 0, from_surface = 0;
    size_t mesh_samples = 0, surface_samples = 0;
    double ms = 0;
    double deviation() const { return to_surface > from_surface ? to_surface : from_surface; }
};

// reference_index: a TriangleIndex of `reference` with a cap of at least `cap` (its distances are capped at cap). With `far`, also
// every sample (of either side) farther than `above` from the other: x, y, z, its distance.
SurfaceError surface_error(const TriMesh& mesh, const TriMesh& reference, const TriangleIndex& reference_index,
                           double cap, double above = 0, std::vector<std::array<float, 4>>* far = nullptr);

struct SurfaceOptions {
    double max_error = 0;      // world units; 0 with max_triangles 0: the uniform mesh
    size_t max_triangles = 0;  // > 0: a budget (max_error is then ignored)
    bool blended_texcoords = true;
    double first_limit = 0.35;  // max_error: meshoptimizer's error limit of the first try, times max_error
    CancelCheck cancelled;
};

struct SurfaceStats {
    double deviation = -1;         // measured (surface_error) on the result; -1: uniform, not measured
    bool error_met = true;         // max_error: deviation <= max_error (false: no mesh reached it, this
                                   // is the closest made, the uniform contour at the fine voxel)
    double to_surface = -1, from_surface = -1;
    double mesh_voxel = 0;         // the voxel contoured (the fine voxel)
    double contour_ms = 0, project_ms = 0, simplify_ms = 0, measure_ms = 0, normals_ms = 0;
    int tries = 0;                 // max_error: simplifications measured (the first everywhere, then local)
    size_t blocks_simplified = 0, blocks_reused = 0;  // over the tries: blocks simplified / taken from the cache
    std::vector<size_t> blocks_per_try;                // blocks simplified by each try
};

// No mesh of at most `requested` triangles could be made; `smallest` is the fewest made.
struct BudgetTooSmall : std::runtime_error {
    BudgetTooSmall(size_t requested, size_t smallest);
    size_t requested, smallest;
};

TriMesh make_surface(const compute::Runtime& rt, const model::FieldProgram& prog, const compute::SparseField& fine,
                     const SurfaceOptions& opt, SurfaceStats* stats = nullptr);

// `source` simplified by simplify_parallel (blocks of edge `block`) until its measured
// deviation from source (surface_error with source as the reference) is <= max_error, the
// error limit tightened where it is exceeded as make_surface() does; deviation gets the figure (0 when no
// simplification met the bound and source itself is returned). For levels of detail.
TriMesh simplify_within(const TriMesh& source, double max_error, double block, double* deviation);

// The same with the deviation measured against `reference` instead of `source` (a level of
// detail simplified from the level before, held to the base): reference_index is a
// TriangleIndex of reference of any cap (the distances to it are capped at 2 max_error
// here, as above). `met` says whether a simplification met the bound against reference;
// when none did, the result is empty and deviation 0.
TriMesh simplify_within(const TriMesh& source, const TriMesh& reference, const TriangleIndex& reference_index,
                        double max_error, double block, double* deviation, bool* met);

// Moves the vertices onto the reference (Newton on the trilinear interpolant of `fine`'s
// samples, kNewtonSteps steps of at most half a voxel), leaving in place the corners of any
// triangle the move would turn by more than ~70 degrees or flatten. Returns the vertices moved.
size_t project_to_surface(const compute::SparseField& fine, TriMesh& mesh);

}  // namespace cambium::mesh

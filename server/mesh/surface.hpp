// Surfaces with a stated error: the field's zero set meshed to a measured distance, or to a
// triangle budget.
//
// The reference is the zero set of the field sampled at the request's voxel size (the
// `fine` field; the uniform mesh at that voxel is its contour). surface_error() measures a
// mesh against it both ways, on samples:
//   to_surface   - from each vertex and triangle centroid of the mesh: the length of the
//                  Newton path (p <- p - f grad f / |grad f|^2, steps clamped to half a
//                  fine voxel, kNewtonSteps steps, on the trilinear interpolant of the fine
//                  samples) that takes it onto the zero set: the straight distance to where
//                  it ends plus the remaining |f| / |grad f|, an upper bound of the
//                  distance to the reference (first order in the remainder, which is
//                  below 1e-4 voxel once converged); a sample where the path fails (a
//                  vanishing gradient) counts as `cap`.
//   from_surface - from each zero crossing of the fine samples on the grid lines whose two
//                  other coordinates are even (lines 2 voxels apart, in all three
//                  directions; the crossing linearly interpolated, as the contour places
//                  it): the exact distance to the mesh's nearest triangle (TriangleIndex).
// Both are capped at `cap`; the deviation is the larger.
//
// make_surface() (SurfaceOptions) simplifies the uniform contour at the fine voxel with
// meshoptimizer through simplify() (whose topology check keeps the contour's components
// and Euler characteristic: no twig is pinched off or dropped):
//   max_error > 0 - measures the contour, then simplifies it with meshoptimizer's error
//     limit set to max_error and measures the result, scaling the limit down by the part of
//     the deviation the simplifier added until the measured deviation is <= max_error (after
//     kSimplifyTries, the contour itself is the answer). When even the contour's deviation
//     exceeds max_error, the contour is the answer and SurfaceStats::error_met is false.
//   max_triangles = N > 0 - simplifies the contour to at most N triangles (a contour with
//     fewer is returned as it is: the finest this voxel gives) and measures the result;
//     when the topology check stops the simplifier above N, throws BudgetTooSmall with the
//     smallest count it made.
//   both 0 - the uniform contour (extract()).
// Coarser contours (re-evaluating the field at 2-4 voxels) were tried and are not used: at
// thin twigs their vertices lie more than a voxel off the zero set, and twigs split from
// the tree (docs/performance.md).
// Normals come from the field gradient at the final vertices; blended texture coordinates
// (summed programs) when asked.
#pragma once
#include <cstddef>
#include <stdexcept>
#include <string>

#include "compute/sparse_field.hpp"
#include "core/cancel.hpp"
#include "core/trimesh.hpp"

namespace cambium::mesh {

// Part of every mesh cache key: bumped when make_surface() makes other meshes for the same inputs.
inline constexpr int kSurfaceVersion = 1;
inline constexpr int kNewtonSteps = 6;
inline constexpr int kSimplifyTries = 4;

struct SurfaceError {
    double to_surface = 0, from_surface = 0;
    size_t mesh_samples = 0, surface_samples = 0;
    size_t unresolved = 0;  // mesh samples counted as cap (no brick near, flat field)
    double ms = 0;
    double deviation() const { return to_surface > from_surface ? to_surface : from_surface; }
};

SurfaceError surface_error(const compute::SparseField& fine, const TriMesh& mesh, double cap);

// Zero crossings of the fine field on the grid lines `stride` voxels apart (see above).
std::vector<float> zero_set_samples(const compute::SparseField& field, int stride);

struct SurfaceOptions {
    double max_error = 0;      // world units; 0 with max_triangles 0: the uniform mesh
    size_t max_triangles = 0;  // > 0: a budget (max_error is then ignored)
    bool blended_texcoords = true;
    CancelCheck cancelled;
};

struct SurfaceStats {
    double deviation = -1;         // measured (surface_error) on the result; -1: uniform, not measured
    bool error_met = true;         // max_error: deviation <= max_error (false: no mesh reached it, this
                                   // is the closest made, the uniform contour at the fine voxel)
    double to_surface = -1, from_surface = -1;
    double mesh_voxel = 0;         // the voxel contoured (the fine voxel)
    double simplify_error = 0;     // meshoptimizer's error limit of the result (world units), 0: none
    size_t contour_triangles = 0;  // triangles of the contour the result was simplified from
    int contours = 0, measurements = 0, simplifications = 0;
    double contour_ms = 0, simplify_ms = 0, measure_ms = 0, normals_ms = 0;
};

// No mesh of at most `requested` triangles could be made; `smallest` is the fewest made.
struct BudgetTooSmall : std::runtime_error {
    BudgetTooSmall(size_t requested, size_t smallest);
    size_t requested, smallest;
};

TriMesh make_surface(const compute::Runtime& rt, const model::FieldProgram& prog, const compute::SparseField& fine,
                     const SurfaceOptions& opt, SurfaceStats* stats = nullptr);

}  // namespace cambium::mesh

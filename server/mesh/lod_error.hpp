// How far a level of detail is from its base, as a viewer sees it (issue 26 part 1).
//
// A level's plain Hausdorff distance from the base overstates what a viewer sees wherever
// the level drops or moves a thin part: a twig 1 cm thick that a coarse level leaves out
// is as far from the level as it is long (tens of centimetres), yet the pictures of the two
// differ only in a band 1 cm wide. The figure behind a switch distance is the width of the
// symmetric difference of the two surfaces' silhouettes, bounded per sample:
//
//   e(p) = min(distance from p to the other surface, thickness of the tree at p),
//
// over the samples of both meshes (vertices and triangle centroids, mesh_samples), where
// the thickness at p is the diameter of the skeleton's internode nearest to p (the one
// whose tapered capsule surface is nearest: 2 r at the closest point of its straight axis).
// A sample farther than 2 r + a quarter of the internode's length + a slack (two base
// voxels) from every axis (the blend, a bend or the level's own error put it there) has no bound: its e is the plain distance (capped at `cap`).
// deviation = max e, sampled like every deviation in server/mesh.
//
// Cost: O(samples x (triangles per cell + internodes per cell)); each distance query is
// capped at the sample's thickness, so dropped twigs cost what their thickness costs, not
// their length.
#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include "core/trimesh.hpp"
#include "mesh/distance.hpp"
#include "skeleton/skeleton.hpp"

namespace cambium::mesh {

// The diameter of the internode nearest to a point (above), from a uniform grid of the
// internodes' capsules.
class SkeletonThickness {
public:
    // slack: how far the mesh may stand off the internodes' surfaces (its own error).
    SkeletonThickness(const Skeleton& sk, double slack);
    // 2 r(t) of the internode whose capsule surface is nearest to p among those whose axis
    // is within reach of p (2 r + a quarter of its length + slack); +infinity when none is.
    double at(const std::array<double, 3>& p) const;

private:
    double reach(const Internode& in) const;
    // Per internode, what at() needs: start, axis, 1 / |axis|^2, base radius, radius
    // change, reach.
    struct Axis {
        double start[3], d[3], inv_len2, r0, dr, reach;
    };
    std::vector<Axis> axes_;
    double slack_ = 0;
    double cell_ = 1;
    std::array<double, 3> lo_{};
    std::array<int64_t, 3> n_{};
    std::vector<uint32_t> begin_, items_;  // CSR: cell -> internodes
};

struct LodError {
    double deviation = 0;  // max e (above)
    size_t samples = 0;
    size_t unbounded = 0;  // samples without an internode near (their e unbounded)
    double ms = 0;
};

// A mesh's samples (mesh_samples) with their thickness and bound min(thickness, cap): the
// base's, made once for all the levels measured against it.
struct LodSamples {
    std::vector<float> points;   // xyz triples
    std::vector<double> bound;   // min(thickness at the point, cap)
    std::vector<double> thickness;
    size_t unbounded = 0;        // points without an internode near
    double cap = 0;
};
LodSamples lod_samples(const TriMesh& mesh, const SkeletonThickness& thickness, double cap);

// `level` against `base` (base_index: a TriangleIndex of base with a cap of at least `cap`).
LodError lod_error(const TriMesh& level, const TriMesh& base, const TriangleIndex& base_index,
                   const SkeletonThickness& thickness, double cap);
// The same with the base's samples made once (lod_samples(base, thickness, cap)): the same figures.
LodError lod_error(const TriMesh& level, const LodSamples& base_samples, const TriangleIndex& base_index,
                   const SkeletonThickness& thickness, double cap);

}  // namespace cambium::mesh

// Point-to-mesh distances: the sampled Hausdorff measures behind every reported deviation.
//
// Contract: TriangleIndex bins the triangles of a mesh (which it references, not copies:
// the mesh must outlive it) in a uniform grid of cells the size of the mesh's mean edge, grown by 1.5 until a
// triangle overlaps at most 8 cells on average and the grid has fewer than 2^32 cells (`cap`
// must be > 0). distance(p) is the exact Euclidean distance from p to the nearest triangle
// when that is < cap, else cap: a query visits shells of cells around p's own, outward,
// until the next shell lies farther than the best distance found (or than cap), skipping
// cells whose box is no nearer than the best so far. Queries are const and may run on many threads at once.
// max_distance() is the largest distance over a point set (computed in parallel), capped:
// exact, though a point whose search meets a triangle no farther than the largest distance
// found so far stops there (it cannot raise the maximum).
// mesh_samples() are a mesh's vertices and triangle centroids, the samples every deviation
// in server/mesh is measured on.
#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include "core/trimesh.hpp"

namespace cambium::mesh {

class TriangleIndex {
public:
    TriangleIndex(const TriMesh& mesh, double cap);
    double distance(const std::array<double, 3>& p) const;
    // The same with the search capped at min(cap, the index's cap): the distance when
    // below that, else that cap (0 for cap <= 0). With `enough` >= 0 the search stops at the
    // first triangle no farther than enough, returning that triangle's distance (<= enough):
    // exact only above enough.
    double distance(const std::array<double, 3>& p, double cap, double enough = -1) const;
    // xyz triples; with `far`, also every point farther than `above` (x, y, z, its distance),
    // in no particular order. cap > 0: distances capped at min(cap, the index's cap) (one
    // index of a base serves callers with different caps).
    double max_distance(const std::vector<float>& points, double above = 0,
                        std::vector<std::array<float, 4>>* far = nullptr, double cap = 0) const;

private:
    uint32_t key(int64_t i, int64_t j, int64_t k) const { return uint32_t((i * n_[1] + j) * n_[2] + k); }
    const TriMesh& mesh_;
    double cap_, cell_;
    std::array<double, 3> lo_{};
    std::array<int64_t, 3> n_{};     // cells per axis (their product < 2^32)
    std::vector<uint32_t> keys_;     // sorted distinct cell keys
    std::vector<uint32_t> begin_;    // CSR rows into tris_, one per key (+1)
    std::vector<uint32_t> tris_;
    // key -> row (key << 32 | row), open addressing; kEmptySlot where none
    static constexpr uint64_t kEmptySlot = ~uint64_t(0);
    size_t slot_of(uint32_t k) const { return size_t((uint64_t(k) * 0x9E3779B97F4A7C15ull) >> 32) & slot_mask_; }
    std::vector<uint64_t> slots_;
    size_t slot_mask_ = 0;
};

// Vertices then triangle centroids of `mesh`, as xyz triples.
std::vector<float> mesh_samples(const TriMesh& mesh);

// Distance from p to triangle abc (Ericson, Real-Time Collision Detection, 5.1.5).
double point_triangle_distance(const std::array<double, 3>& p, const std::array<double, 3>& a,
                               const std::array<double, 3>& b, const std::array<double, 3>& c);

}  // namespace cambium::mesh

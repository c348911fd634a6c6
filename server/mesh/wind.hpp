// Wind-ready data (issue 25 part 4; docs/wind.md): per point of a tree, four values in
// [0, 1] that a vertex shader sways the tree by, written to the .glb as the glTF custom
// attribute _WIND (VEC4 of normalized unsigned bytes) on the wood's vertices and on every
// leaf instance. In the spirit of SpeedTree's wind data: two levels of branch motion, each
// a weight and a phase,
//   x  flex1   arc length along the skeleton from the trunk to the point, over the tree's
//              largest: 0 on the trunk, 1 at the farthest tip. The sway of the limb the
//              point is on (a branch that leaves the trunk, with everything it carries).
//   y  phase1  that limb's phase: a hash of the id of its first internode, in [0, 1).
//   z  flex2   arc length from the base of the level-2 branch the point is on (a branch
//              of a limb, with everything it carries), over the tree's largest: 0 on the
//              trunk and the limbs.
//   w  phase2  that level-2 branch's phase (a hash of its first internode's id).
// The branch level is implicit: trunk where flex1 = 0, a limb where flex1 > 0 = flex2,
// finer where flex2 > 0 (finer branches sway with the level-2 branch they are on, their
// weight still growing along them).
//
// Branches: at each internode, the child that is a continuation (starts at its end) and
// is most nearly aligned with it continues its branch if it is at least 1.25 times as thick
// at its base as every other child (apical dominance); every other child starts a branch
// one level finer. So a trunk that forks into co-dominant stems ends at the fork, and the
// stems sway as limbs. Values along an internode grow linearly with the arc length, so every
// value is continuous along the skeleton: where a branch leaves its parent, its own flex
// starts at 0 (its phase then does not show) and the other values are the parent's there.
// A point's values are the weighted mean of its nearby internodes' values at the point's
// projection on their axes, weight (1 - d / (3 r))^2 for a point d outside an
// internode's cone of radius r there (1 inside it, 0 beyond): continuous in space, so the
// blended junctions, the twig tubes entering their parents and the leaves on the twigs
// move together (the same function of position for all of them). A point no internode
// reaches takes the nearest internode's values.
//
// Contract: deterministic, thread-safe after construction; O(internodes) to build, a few
// internodes per point to query (a uniform grid over the internodes' inflated boxes).
#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include "core/trimesh.hpp"
#include "skeleton/skeleton.hpp"

namespace cambium::mesh {

class WindField {
public:
    explicit WindField(const Skeleton& skeleton);

    // The four values at p (see above), in [0, 1].
    std::array<float, 4> at(const std::array<float, 3>& p) const;
    // at(p) as normalized unsigned bytes (round(255 v)), the .glb's _WIND.
    std::array<uint8_t, 4> bytes_at(const std::array<float, 3>& p) const;
    // Fills mesh.wind (4 bytes per vertex) from the vertices' positions.
    void apply(TriMesh& mesh) const;

    // Per internode (skeleton order), for tests and docs: its branch level (0 trunk), and
    // the values at its start and end.
    struct Internode {
        int level = 0;
        float phase1 = 0, phase2 = 0;
        float flex1_start = 0, flex1_end = 0, flex2_start = 0, flex2_end = 0;  // normalized
    };
    const std::vector<Internode>& internodes() const { return nodes_; }

private:
    struct Axis {
        std::array<double, 3> a{}, b{};
        double ra = 0, rb = 0;
    };
    std::vector<Internode> nodes_;
    std::vector<Axis> axes_;
    std::array<double, 3> origin_{};
    double cell_ = 1;
    std::array<int, 3> dims_{1, 1, 1};
    std::vector<uint32_t> begin_, list_;  // CSR: cell -> internodes whose reach touches it
};

}  // namespace cambium::mesh

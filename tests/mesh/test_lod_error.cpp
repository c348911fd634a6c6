// A level of detail's deviation as a viewer sees it (mesh/lod_error.hpp; issue 26 part 1):
// distances bounded by the tree's thickness, so a dropped twig costs its width, not its
// length, while a moved trunk costs its move.
#include <gtest/gtest.h>

#include <cmath>

#include "mesh/lod_error.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"

using namespace cambium;
using nlohmann::json;

namespace {

constexpr double kPi = 3.14159265358979323846;

// A closed cylinder of `sides` facets from a to a + len * axis (axis x or z), radius r,
// rings every 5 cm, flat caps; appended to m.
void cylinder(TriMesh& m, std::array<double, 3> a, int axis, double len, double r, int sides = 32) {
    const uint32_t base = uint32_t(m.vertex_count());
    const int rings = std::max(2, int(std::ceil(len / 0.05)) + 1);
    auto put = [&](double along, double c, double s) {
        std::array<double, 3> p = a;
        if (axis == 2) p[2] += along, p[0] += c, p[1] += s;
        else p[0] += along, p[1] += c, p[2] += s;
        for (double v : p) m.positions.push_back(float(v));
    };
    for (int i = 0; i < rings; ++i)
        for (int k = 0; k < sides; ++k)
            put(len * i / (rings - 1), r * std::cos(2 * kPi * k / sides), r * std::sin(2 * kPi * k / sides));
    put(0, 0, 0);
    put(len, 0, 0);
    const uint32_t c0 = base + uint32_t(rings * sides), c1 = c0 + 1;
    auto at = [&](int i, int k) { return base + uint32_t(i * sides + (k % sides)); };
    for (int i = 0; i + 1 < rings; ++i)
        for (int k = 0; k < sides; ++k)
            m.indices.insert(m.indices.end(), {at(i, k), at(i, k + 1), at(i + 1, k + 1), at(i, k), at(i + 1, k + 1), at(i + 1, k)});
    for (int k = 0; k < sides; ++k) {
        m.indices.insert(m.indices.end(), {c0, at(0, k + 1), at(0, k)});
        m.indices.insert(m.indices.end(), {c1, at(rings - 1, k), at(rings - 1, k + 1)});
    }
}

json node(int id, json parent, std::array<double, 3> a, std::array<double, 3> b, double r) {
    return {{"id", id}, {"parent", parent}, {"start", a}, {"end", b}, {"base_radius", r}, {"tip_radius", r}};
}

struct Tree {
    Skeleton sk;
    TriMesh trunk_and_twig, trunk, wider_trunk_and_twig;
};

Tree make_tree() {
    const json nodes = json::array({node(0, nullptr, {0, 0, 0}, {0, 0, 2}, 0.2), node(1, 0, {0, 0, 1}, {1, 0, 1}, 0.01)});
    Tree t{Skeleton::from_spec(spec::parse({{"skeleton", {{"internodes", nodes}}}})), {}, {}, {}};
    cylinder(t.trunk_and_twig, {0, 0, 0}, 2, 2.0, 0.2);
    cylinder(t.trunk_and_twig, {0, 0, 1}, 0, 1.0, 0.01, 8);
    cylinder(t.trunk, {0, 0, 0}, 2, 2.0, 0.2);
    cylinder(t.wider_trunk_and_twig, {0, 0, 0}, 2, 2.0, 0.21);
    cylinder(t.wider_trunk_and_twig, {0, 0, 1}, 0, 1.0, 0.01, 8);
    return t;
}

}  // namespace

TEST(LodError, ADroppedTwigCostsItsWidthNotItsLength) {
    const Tree t = make_tree();
    const double cap = 4;
    const mesh::TriangleIndex base_index(t.trunk_and_twig, cap);
    const mesh::SkeletonThickness thick(t.sk, 0.02);
    // The same mesh: nothing.
    EXPECT_NEAR(mesh::lod_error(t.trunk_and_twig, t.trunk_and_twig, base_index, thick, cap).deviation, 0, 1e-6);
    // Without the twig: the band is the twig's 2 cm, though its tip is 0.8 m from the trunk.
    const mesh::LodError e = mesh::lod_error(t.trunk, t.trunk_and_twig, base_index, thick, cap);
    EXPECT_NEAR(e.deviation, 0.02, 1e-3);
    EXPECT_EQ(e.unbounded, 0u);
    const mesh::TriangleIndex trunk_index(t.trunk, cap);
    EXPECT_GT(trunk_index.distance({1, 0, 1}), 0.75);  // the plain distance of the twig's tip
    // A trunk 1 cm wider (twig kept): the move, 1 cm.
    EXPECT_NEAR(mesh::lod_error(t.wider_trunk_and_twig, t.trunk_and_twig, base_index, thick, cap).deviation, 0.01, 1.5e-3);
}

TEST(LodError, ThicknessIsTheNearestInternodesDiameter) {
    const Tree t = make_tree();
    const mesh::SkeletonThickness thick(t.sk, 0.02);
    EXPECT_NEAR(thick.at({0.2, 0.1, 0.3}), 0.4, 1e-9);     // near the trunk's surface
    EXPECT_NEAR(thick.at({0.6, 0.01, 1.0}), 0.02, 1e-9);   // on the twig
    EXPECT_TRUE(std::isinf(thick.at({5, 5, 5})));          // far from both
}

TEST(DistanceIndex, ACappedQueryStopsAtItsCap) {
    const Tree t = make_tree();
    const mesh::TriangleIndex index(t.trunk, 4);
    EXPECT_NEAR(index.distance({1, 0, 1}, 0.1), 0.1, 1e-12);
    EXPECT_NEAR(index.distance({1, 0, 1}, 10), index.distance({1, 0, 1}), 1e-12);
    EXPECT_EQ(index.distance({0, 0, 1}, 0), 0);
}

// The shared-maximum search (samples whose bound cannot raise the maximum skipped, searches
// stopped at the first triangle within it) and the base's samples made once give the exact
// maximum of e over the samples: the same figure as every sample measured to the end.
TEST(LodError, TheMaximumIsExactOverItsSamples) {
    const Tree t = make_tree();
    const double cap = 4;
    const mesh::SkeletonThickness thick(t.sk, 0.02);
    auto brute = [&](const TriMesh& level, const TriMesh& base) {
        double e = 0;
        auto side = [&](const TriMesh& from, const TriMesh& to) {
            const mesh::TriangleIndex index(to, cap);
            const std::vector<float> pts = mesh::mesh_samples(from);
            for (size_t i = 0; i < pts.size() / 3; ++i) {
                const std::array<double, 3> p{pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]};
                const double w = thick.at(p);
                e = std::max(e, std::min(index.distance(p, std::min(w, cap)), w));
            }
        };
        side(level, base);
        side(base, level);
        return e;
    };
    const mesh::TriangleIndex base_index(t.trunk_and_twig, cap);
    const mesh::LodSamples base_samples = mesh::lod_samples(t.trunk_and_twig, thick, cap);
    for (const TriMesh* level : {&t.trunk, &t.wider_trunk_and_twig, &t.trunk_and_twig}) {
        const double want = brute(*level, t.trunk_and_twig);
        const mesh::LodError a = mesh::lod_error(*level, t.trunk_and_twig, base_index, thick, cap);
        const mesh::LodError b = mesh::lod_error(*level, base_samples, base_index, thick, cap);
        EXPECT_EQ(a.deviation, want);
        EXPECT_EQ(b.deviation, want);
        EXPECT_EQ(a.unbounded, b.unbounded);
        EXPECT_EQ(a.samples, b.samples);
    }
}

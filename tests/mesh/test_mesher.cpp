// Mesher: closed, manifold, outward meshes at the right place, with field normals.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>

#include "mesh/mesher.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "support/mesh_check.hpp"
#include "support/random_tree.hpp"

using namespace cambium;

namespace {

std::shared_ptr<compute::Runtime> runtime() {
    static auto rt = compute::Runtime::create();
    return rt;
}

TriMesh mesh_of(const nlohmann::json& doc, model::FieldProgram* prog_out = nullptr) {
    auto s = spec::parse(doc);
    auto sk = Skeleton::from_spec(s);
    auto prog = model::build(sk, s.model);
    auto f = compute::evaluate(*runtime(), prog, s.mesh.voxel_size);
    auto m = mesh::extract(*runtime(), prog, f);
    if (prog_out) *prog_out = prog;
    return m;
}

nlohmann::json read_json(const std::string& rel) {
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/" + rel);
    return nlohmann::json::parse(f);
}

nlohmann::json single(double rb, double rt, double len, double voxel) {
    return {{"skeleton", {{"internodes", {{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, len}},
                                           {"base_radius", rb}, {"tip_radius", rt}}}}}},
            {"mesh", {{"voxel_size", voxel}}}};
}

// Random trees may touch and close a loop (genus > 0), so they are checked as one closed,
// manifold, outward shell without fixing the Euler characteristic.
void expect_one_closed_outward_shell(const test::MeshReport& r) {
    EXPECT_EQ(r.boundary_edges, 0u) << r.summary();
    EXPECT_EQ(r.nonmanifold_edges, 0u) << r.summary();
    EXPECT_EQ(r.nonmanifold_vertices, 0u) << r.summary();
    EXPECT_EQ(r.misoriented_edges, 0u) << r.summary();
    EXPECT_EQ(r.components, 1u) << r.summary();
    EXPECT_GT(r.volume, 0) << r.summary();
}

}  // namespace

TEST(Mesher, LoneCylinderSitsAtItsNominalRadius) {
    const double r = 0.25, len = 2.0, h = 0.02;
    auto m = mesh_of(single(r, r, len, h));
    EXPECT_VALID_TREE_MESH(m);
    // Away from the caps every vertex is at radius r, within a fraction of a voxel.
    double worst = 0;
    size_t n = 0;
    for (size_t v = 0; v < m.vertex_count(); ++v) {
        const float* p = &m.positions[3 * v];
        if (p[2] < 0.5 || p[2] > len - 0.5) continue;
        worst = std::max(worst, std::fabs(std::hypot(p[0], p[1]) - r));
        ++n;
        // normals point away from the axis
        const float* q = &m.normals[3 * v];
        const double radial = (q[0] * p[0] + q[1] * p[1]) / std::hypot(p[0], p[1]);
        ASSERT_GT(radial, 0.98) << "vertex " << v;
    }
    EXPECT_GT(n, 1000u);
    EXPECT_LT(worst, 0.1 * h) << "max radial error " << worst;
}

TEST(Mesher, LoneConeFollowsItsTaper) {
    const double rb = 0.4, rt = 0.1, len = 3.0, h = 0.02;
    auto m = mesh_of(single(rb, rt, len, h));
    EXPECT_VALID_TREE_MESH(m);
    double worst = 0;
    for (size_t v = 0; v < m.vertex_count(); ++v) {
        const float* p = &m.positions[3 * v];
        if (p[2] < 0.3 || p[2] > len - 0.3) continue;
        // nominal radius interpolates linearly from rb to rt
        const double nominal = rb + (rt - rb) * p[2] / len;
        worst = std::max(worst, std::fabs(std::hypot(p[0], p[1]) - nominal));
    }
    EXPECT_LT(worst, 0.25 * h) << "max error " << worst;
}

TEST(Mesher, ExamplesMeshToValidTrees) {
    for (const char* ex : {"proto/examples/two-branch.json", "proto/examples/sapling.json"}) {
        SCOPED_TRACE(ex);
        auto m = mesh_of(read_json(ex));
        EXPECT_VALID_TREE_MESH(m);
        EXPECT_GT(m.triangle_count(), 1000u);
    }
}

TEST(Mesher, RandomTreesAreClosedManifoldOutward) {
    for (uint64_t seed = 1; seed <= 6; ++seed) {
        SCOPED_TRACE("seed " + std::to_string(seed));
        test::RandomTreeOptions o;
        o.internodes = 15 + int(seed) * 5;
        o.voxel = 0.015 + 0.005 * double(seed % 3);
        auto m = mesh_of(test::random_tree(seed, o));
        const auto r = test::check_mesh(m);
        // Random branches may touch and close a loop (genus > 0): require a closed,
        // manifold, outward, connected surface with an even Euler characteristic <= 2.
        expect_one_closed_outward_shell(r);
        EXPECT_LE(r.euler, 2) << r.summary();
        EXPECT_EQ(r.euler % 2, 0) << r.summary();
    }
}

TEST(Mesher, GridHoldsLeavesAndInsideTiles) {
    auto s = spec::parse(single(0.5, 0.5, 2.0, 0.02));
    auto sk = Skeleton::from_spec(s);
    auto prog = model::build(sk, s.model);
    auto f = compute::evaluate(*runtime(), prog, 0.02);
    auto g = mesh::to_grid(f);
    EXPECT_EQ(g->tree().leafCount(), f.eval_origins.size());
    EXPECT_GT(f.inside_origins.size(), 0u);
    // the axis is inside, far outside is background
    auto acc = g->getConstAccessor();
    EXPECT_LT(acc.getValue(openvdb::Coord(0, 0, 50)), 0.0f);
    EXPECT_GT(acc.getValue(openvdb::Coord(200, 0, 50)), 0.0f);
}

// The cone-blend model meshes through the same pipeline: valid, with the trunk where the
// model puts it and outward normals from the distance field's gradient.
TEST(Mesher, ConeBlendMeshesAreValidTrees) {
    nlohmann::json doc = read_json("proto/examples/cone-blend.json");
    for (const char* blend : {"linear", "spatial"}) {
        SCOPED_TRACE(blend);
        doc["model"]["radius_blend"] = blend;
        auto m = mesh_of(doc);
        EXPECT_VALID_TREE_MESH(m);
        EXPECT_GT(m.triangle_count(), 10000u);
        // Linear blend: the trunk's far side is at its nominal radius (0.5 - 0.2 z / 3.8).
        double worst = 0, sum_out = 0;
        size_t n = 0;
        for (size_t v = 0; v < m.vertex_count(); ++v) {
            const float* p = &m.positions[3 * v];
            if (p[0] > -0.2 || p[2] < 0.5 || p[2] > 3.3) continue;
            const double r = std::hypot(p[0], p[1]), nominal = 0.5 - 0.2 * p[2] / 3.8;
            worst = std::max(worst, std::fabs(r - nominal));
            const float* q = &m.normals[3 * v];
            sum_out += (q[0] * p[0] + q[1] * p[1]) / r;
            ++n;
        }
        ASSERT_GT(n, 500u);
        EXPECT_GT(sum_out / double(n), 0.95);  // normals point away from the axis
        if (std::string(blend) == "linear") {
            EXPECT_LT(worst, 0.25 * 0.02) << "max error " << worst;
        }
    }
    for (uint64_t seed = 1; seed <= 3; ++seed) {
        SCOPED_TRACE("random tree seed " + std::to_string(seed));
        test::RandomTreeOptions o;
        o.internodes = 30;
        o.voxel = 0.02;
        auto t = test::random_tree(seed, o);
        t["model"] = {{"type", "cone-blend"}, {"reaction_wood", "auto"}, {"division", seed % 2 ? "gymnosperm" : "angiosperm"}};
        auto m = mesh_of(t);
        const auto r = test::check_mesh(m);
        expect_one_closed_outward_shell(r);
    }
}

// Seed 001 section 3.6: blended texture coordinates are continuous across junctions.
// The frames are transported from the root's, whose u seam faces +y here, so on the -y
// half no primitive has its seam: there every edge's change of u and v must be small.
TEST(Mesher, TextureCoordinatesAreContinuousAcrossJunctions) {
    nlohmann::json doc = {
        {"skeleton",
         {{"internodes",
           {{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, 1}}, {"base_radius", 0.12}, {"tip_radius", 0.1}},
            {{"id", 1}, {"parent", 0}, {"start", {0, 0, 1}}, {"end", {0.1, 0, 2}}, {"base_radius", 0.1}, {"tip_radius", 0.07}},
            {{"id", 2}, {"parent", 0}, {"start", {0, 0, 1}}, {"end", {0.6, 0, 1.6}}, {"base_radius", 0.06}, {"tip_radius", 0.04}},
            {{"id", 3}, {"parent", 0}, {"start", {0, 0, 0.5}}, {"end", {-0.5, 0, 0.9}}, {"base_radius", 0.05}, {"tip_radius", 0.03}}}}}},
        {"model", {{"junction", "ridge"}}},
        {"mesh", {{"voxel_size", 0.01}}}};
    model::FieldProgram prog;
    auto m = mesh_of(doc, &prog);
    EXPECT_VALID_TREE_MESH(m);
    ASSERT_EQ(m.texcoords.size(), 2 * m.vertex_count());
    double worst_u = 0, worst_v = 0;
    size_t edges = 0;
    for (size_t t = 0; t < m.triangle_count(); ++t)
        for (int e = 0; e < 3; ++e) {
            const uint32_t a = m.indices[3 * t + e], b = m.indices[3 * t + (e + 1) % 3];
            const float* pa = &m.positions[3 * a];
            const float* pb = &m.positions[3 * b];
            if (pa[1] > -0.02f || pb[1] > -0.02f) continue;
            const double len = std::sqrt(double(pa[0] - pb[0]) * (pa[0] - pb[0]) + double(pa[1] - pb[1]) * (pa[1] - pb[1]) +
                                         double(pa[2] - pb[2]) * (pa[2] - pb[2]));
            worst_u = std::max(worst_u, double(std::fabs(m.texcoords[2 * a] - m.texcoords[2 * b])));
            worst_v = std::max(worst_v, std::fabs(m.texcoords[2 * a + 1] - m.texcoords[2 * b + 1]) / len);
            ++edges;
        }
    std::printf("%zu edges away from the u seams: max |du| %.4f, max |dv| / edge length %.3f\n", edges, worst_u, worst_v);
    EXPECT_GT(edges, 5000u);
    // An edge is ~0.01 long on radii >= 0.03 (|du| <= ~0.05 on one primitive). Where the
    // directions of differently oriented primitives blend, u turns faster (0.16 here at
    // a lateral's base), but nowhere does it jump: a seam would be |du| ~ 1.
    EXPECT_LT(worst_u, 0.25);
    EXPECT_LT(worst_v, 4.0);   // v is arc length along the axes: changes about one per unit length
    // v grows from the root: the trunk's base is near 0, the tip of internode 1 near 2.
    float vmin = 1e9f, vmax = -1e9f;
    for (size_t v = 0; v < m.vertex_count(); ++v) {
        vmin = std::min(vmin, m.texcoords[2 * v + 1]);
        vmax = std::max(vmax, m.texcoords[2 * v + 1]);
    }
    EXPECT_NEAR(vmin, 0.0, 0.02);
    EXPECT_NEAR(vmax, 1.0 + std::hypot(0.1, 1.0), 0.05);

    // Device against host on the same vertices.
    auto s = spec::parse(doc);
    auto f = compute::evaluate(*runtime(), prog, s.mesh.voxel_size);
    std::vector<float> host;
    compute::texcoords_host(prog, f, m.positions, host);
    double diff = 0;
    for (size_t i = 0; i < host.size(); ++i) {
        double d = std::fabs(double(host[i]) - double(m.texcoords[i]));
        if (i % 2 == 0) d = std::min(d, std::fabs(1.0 - d));  // u is periodic: 0 and 1 are one seam
        diff = std::max(diff, d);
    }
    std::printf("texcoords: max |device - host| %.3g over %zu vertices\n", diff, m.vertex_count());
    EXPECT_LT(diff, 1e-4);
}

// The full BlobTree on random trees: ridge junctions, collars, bends, saw cuts and
// scars all mesh to closed, manifold, outward surfaces with texture coordinates.
TEST(Mesher, FullBlobTreeRandomTreesAreValid) {
    for (uint64_t seed = 1; seed <= 4; ++seed) {
        SCOPED_TRACE("seed " + std::to_string(seed));
        test::RandomTreeOptions o;
        o.internodes = 30;
        o.voxel = 0.015;
        auto t = test::random_tree(seed, o);
        t["model"] = {{"type", "blobtree"}, {"junction", "ridge"}, {"bend", 10.0 * double(seed)}};
        auto& in = t["skeleton"]["internodes"];
        for (size_t i = 1; i < in.size(); ++i) {
            if (i % 11 == 5) in[i]["pruned"] = 0.5;
            else if (i % 13 == 7) in[i]["scar"] = true;
        }
        auto m = mesh_of(t);
        const auto r = test::check_mesh(m);
        expect_one_closed_outward_shell(r);
        EXPECT_EQ(r.degenerate_triangles, 0u) << r.summary();
        EXPECT_EQ(m.texcoords.size(), 2 * m.vertex_count());
        for (float v : m.texcoords) ASSERT_TRUE(std::isfinite(v));
    }
}

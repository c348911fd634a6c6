// Tests of the shared mesh checker (tests/support/mesh_check.cpp) on small known shapes.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>

#include "support/mesh_check.hpp"

namespace cambium::test {
namespace {

// Axis-aligned cube [o, o + s]^3 appended to `m`; triangles wound CCW seen from outside.
void add_cube(TriMesh& m, float ox = 0, float oy = 0, float oz = 0, float s = 1) {
    const uint32_t base = uint32_t(m.vertex_count());
    for (int i = 0; i < 8; ++i) {
        m.positions.push_back(ox + s * float(i & 1));
        m.positions.push_back(oy + s * float((i >> 1) & 1));
        m.positions.push_back(oz + s * float((i >> 2) & 1));
    }
    // Quads as (a, b, c, d) in CCW order seen from outside.
    const uint32_t quads[6][4] = {
        {0, 2, 3, 1},  // z = 0
        {4, 5, 7, 6},  // z = 1
        {0, 1, 5, 4},  // y = 0
        {2, 6, 7, 3},  // y = 1
        {0, 4, 6, 2},  // x = 0
        {1, 3, 7, 5},  // x = 1
    };
    for (const auto& q : quads) {
        for (uint32_t k : {q[0], q[1], q[2], q[0], q[2], q[3]}) m.indices.push_back(base + k);
    }
}

// Torus with n x m quads (R = 2, r = 0.5), CCW outward.
TriMesh make_torus(int n, int m) {
    TriMesh t;
    const double R = 2, r = 0.5, pi = std::acos(-1.0);
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < m; ++j) {
            const double u = 2 * pi * i / n, v = 2 * pi * j / m;
            t.positions.push_back(float((R + r * std::cos(v)) * std::cos(u)));
            t.positions.push_back(float((R + r * std::cos(v)) * std::sin(u)));
            t.positions.push_back(float(r * std::sin(v)));
            t.normals.push_back(float(std::cos(v) * std::cos(u)));
            t.normals.push_back(float(std::cos(v) * std::sin(u)));
            t.normals.push_back(float(std::sin(v)));
        }
    auto id = [&](int i, int j) { return uint32_t(((i % n + n) % n) * m + (j % m + m) % m); };
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < m; ++j) {
            const uint32_t a = id(i, j), b = id(i + 1, j), c = id(i + 1, j + 1), d = id(i, j + 1);
            for (uint32_t k : {a, b, c, a, c, d}) t.indices.push_back(k);
        }
    return t;
}

TEST(MeshCheck, UnitCubeIsValid) {
    TriMesh m;
    add_cube(m);
    const MeshReport r = check_mesh(m);
    EXPECT_TRUE(is_valid_solid(r, 2)) << r.summary();
    EXPECT_EQ(r.vertices, 8u);
    EXPECT_EQ(r.triangles, 12u);
    EXPECT_EQ(r.edges, 18u);
    EXPECT_EQ(r.euler, 2);
    EXPECT_EQ(r.components, 1u);
    EXPECT_NEAR(r.volume, 1.0, 1e-9);
    EXPECT_NEAR(r.area, 6.0, 1e-9);
    EXPECT_VALID_TREE_MESH(m);
}

TEST(MeshCheck, FlippedTriangleIsMisoriented) {
    TriMesh m;
    add_cube(m);
    std::swap(m.indices[1], m.indices[2]);
    const MeshReport r = check_mesh(m);
    EXPECT_EQ(r.misoriented_edges, 3u) << r.summary();
    EXPECT_EQ(r.boundary_edges, 0u);
    EXPECT_FALSE(is_valid_solid(r, 2));
}

TEST(MeshCheck, RemovedTriangleGivesBoundary) {
    TriMesh m;
    add_cube(m);
    m.indices.resize(m.indices.size() - 3);
    const MeshReport r = check_mesh(m);
    EXPECT_EQ(r.boundary_edges, 3u) << r.summary();
    EXPECT_EQ(r.nonmanifold_vertices, 0u);
    EXPECT_EQ(r.euler, 1);
    EXPECT_FALSE(is_valid_solid(r, 2));
}

TEST(MeshCheck, InsideOutCubeHasNegativeVolume) {
    TriMesh m;
    add_cube(m);
    for (size_t t = 0; t < m.triangle_count(); ++t) std::swap(m.indices[3 * t + 1], m.indices[3 * t + 2]);
    const MeshReport r = check_mesh(m);
    EXPECT_EQ(r.misoriented_edges, 0u) << r.summary();
    EXPECT_NEAR(r.volume, -1.0, 1e-9);
    EXPECT_FALSE(is_valid_solid(r, 2));
}

TEST(MeshCheck, TorusHasEulerZero) {
    const TriMesh t = make_torus(24, 12);
    const MeshReport r = check_mesh(t);
    EXPECT_EQ(r.euler, 0) << r.summary();
    EXPECT_TRUE(is_valid_solid(r, 0)) << r.summary();
    EXPECT_FALSE(is_valid_solid(r, 2));
    EXPECT_EQ(r.bad_normals, 0u);
    // Torus volume 2 pi^2 R r^2 = 9.87; the polygonal one is a little smaller.
    EXPECT_GT(r.volume, 9.0);
    EXPECT_LT(r.volume, 9.87);
}

TEST(MeshCheck, TwoDisjointCubesAreTwoComponents) {
    TriMesh m;
    add_cube(m);
    add_cube(m, 3, 0, 0);
    const MeshReport r = check_mesh(m);
    EXPECT_EQ(r.components, 2u) << r.summary();
    EXPECT_EQ(r.euler, 4);
    EXPECT_EQ(r.nonmanifold_vertices, 0u);
    EXPECT_FALSE(is_valid_solid(r, 2));
    EXPECT_FALSE(is_valid_solid(r, 4));  // still two components
}

// The multi-component form (a tree's wood and its twigs' tubes): every component closed
// and outward, of any genus; an inverted component fails it though the total volume is
// positive.
TEST(MeshCheck, SeveralSolidsEachOutward) {
    TriMesh m = make_torus(24, 12);
    m.normals.clear();
    add_cube(m, 5, 0, 0);
    add_cube(m, 8, 0, 0, 0.5f);
    MeshReport r = check_mesh(m);
    EXPECT_TRUE(is_valid_solids(r, 3)) << r.summary();
    EXPECT_TRUE(is_valid_solids(r)) << r.summary();
    EXPECT_FALSE(is_valid_solids(r, 2));
    ASSERT_EQ(r.parts.size(), 3u);
    EXPECT_EQ(r.parts[0].euler, 0);  // the torus, largest first
    EXPECT_EQ(r.parts[1].euler, 2);
    EXPECT_NEAR(r.parts[1].volume, 1.0, 1e-6);
    EXPECT_NEAR(r.parts[2].volume, 0.125, 1e-6);
    EXPECT_EQ(r.inverted_components, 0u);
    // the small cube turned inside out: still closed and manifold, but inward
    const size_t n = m.indices.size();
    for (size_t t = n - 36; t < n; t += 3) std::swap(m.indices[t + 1], m.indices[t + 2]);
    r = check_mesh(m);
    EXPECT_GT(r.volume, 0);
    EXPECT_EQ(r.inverted_components, 1u) << r.summary();
    EXPECT_FALSE(is_valid_solids(r, 3));
}

TEST(MeshCheck, CubesSharingOneVertexAreNonmanifold) {
    TriMesh m;
    add_cube(m);
    add_cube(m, 1, 1, 1);
    // Weld the second cube's corner 0 (index 8) onto the first cube's corner 7.
    for (auto& i : m.indices) {
        if (i == 8) i = 7;
    }
    const MeshReport r = check_mesh(m);
    EXPECT_EQ(r.nonmanifold_vertices, 1u) << r.summary();
    EXPECT_EQ(r.nonmanifold_edges, 0u);
    EXPECT_EQ(r.boundary_edges, 0u);
    EXPECT_EQ(r.components, 1u);
    EXPECT_EQ(r.unreferenced_vertices, 1u);
    EXPECT_FALSE(is_valid_solid(r, 2));
}

TEST(MeshCheck, FinIsNonmanifoldEdge) {
    TriMesh m;
    add_cube(m);
    // An extra triangle on the cube edge 0-1 sticking out.
    m.positions.insert(m.positions.end(), {0.5f, -1.0f, -1.0f});
    m.indices.insert(m.indices.end(), {0, 1, 8});
    const MeshReport r = check_mesh(m);
    EXPECT_EQ(r.nonmanifold_edges, 1u) << r.summary();
    EXPECT_EQ(r.boundary_edges, 2u);
    EXPECT_FALSE(is_valid_solid(r, 2));
}

TEST(MeshCheck, BadIndicesAreReportedNotCrashing) {
    TriMesh m;
    add_cube(m);
    m.indices.insert(m.indices.end(), {0, 1, 4000000000u});
    const MeshReport r = check_mesh(m);
    EXPECT_EQ(r.bad_indices, 1u) << r.summary();
    EXPECT_FALSE(is_valid_solid(r, 2));
    EXPECT_NE(r.summary().find("bad_indices=1"), std::string::npos);
}

TEST(MeshCheck, DegenerateNonfiniteAndBadNormals) {
    TriMesh m;
    add_cube(m);
    m.indices.insert(m.indices.end(), {0, 0, 1});
    MeshReport r = check_mesh(m);
    EXPECT_EQ(r.degenerate_triangles, 1u) << r.summary();
    EXPECT_FALSE(is_valid_solid(r, 2));

    TriMesh n;
    add_cube(n);
    n.positions[4] = std::numeric_limits<float>::quiet_NaN();
    r = check_mesh(n);
    EXPECT_EQ(r.nonfinite_values, 1u) << r.summary();
    EXPECT_FALSE(is_valid_solid(r, 2));

    TriMesh z;  // zero-area triangle with distinct indices (collinear points)
    add_cube(z);
    z.positions.insert(z.positions.end(), {0.5f, 0.0f, 0.0f});
    z.indices.insert(z.indices.end(), {0, 1, 8});
    r = check_mesh(z);
    EXPECT_EQ(r.degenerate_triangles, 1u) << r.summary();

    TriMesh t = make_torus(8, 6);
    EXPECT_TRUE(is_valid_solid(check_mesh(t), 0));
    t.normals[0] = 2.0f;
    r = check_mesh(t);
    EXPECT_EQ(r.bad_normals, 1u) << r.summary();
    EXPECT_FALSE(is_valid_solid(r, 0));
    t.normals.resize(t.normals.size() - 1);  // last vertex without a whole normal
    EXPECT_EQ(check_mesh(t).bad_normals, 3u);  // the 2.0 one, the missing one, the partial triple
}

TEST(MeshCheck, EmptyMeshIsNotValid) {
    const TriMesh m;
    const MeshReport r = check_mesh(m);
    EXPECT_EQ(r.triangles, 0u);
    EXPECT_FALSE(is_valid_solid(r, 0));
    EXPECT_FALSE(is_valid_solid(r, 2));
}

// Prints its time for information; timings are asserted nowhere (CI is noisy).
TEST(MeshCheck, LargeTorusIsValid) {
    const TriMesh t = make_torus(1000, 1000);  // 2 M triangles
    const auto t0 = std::chrono::steady_clock::now();
    const MeshReport r = check_mesh(t);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("check_mesh: %zu triangles in %.3f s\n", r.triangles, s);
    EXPECT_TRUE(is_valid_solid(r, 0)) << r.summary();
}

}  // namespace
}  // namespace cambium::test

// Simplifier and LOD chains on meshes made by the real mesher: valid solids at every level,
// strictly fewer triangles level after level, vertices carried bit for bit, the error bound.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <set>
#include <unordered_map>

#include "mesh/mesher.hpp"
#include "mesh/simplify.hpp"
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

TriMesh mesh_of(const nlohmann::json& doc) {
    auto s = spec::parse(doc);
    auto sk = Skeleton::from_spec(s);
    auto prog = model::build(sk, s.model);
    auto f = compute::evaluate(*runtime(), prog, s.mesh.voxel_size);
    return mesh::extract(*runtime(), prog, f);
}

nlohmann::json read_json(const std::string& rel) {
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/" + rel);
    return nlohmann::json::parse(f);
}

const TriMesh& two_branch() {
    static const TriMesh m = mesh_of(read_json("proto/examples/two-branch.json"));
    return m;
}
double two_branch_voxel() { return read_json("proto/examples/two-branch.json")["mesh"]["voxel_size"].get<double>(); }

// Closed, manifold, outward, one shell, with the base mesh's Euler characteristic (random
// trees may have handles, so the genus is the base's rather than 0).
void expect_valid_like(const TriMesh& m, const test::MeshReport& base) {
    const auto r = test::check_mesh(m);
    EXPECT_EQ(r.boundary_edges, 0u) << r.summary();
    EXPECT_EQ(r.nonmanifold_edges, 0u) << r.summary();
    EXPECT_EQ(r.nonmanifold_vertices, 0u) << r.summary();
    EXPECT_EQ(r.misoriented_edges, 0u) << r.summary();
    EXPECT_EQ(r.degenerate_triangles, 0u) << r.summary();
    EXPECT_EQ(r.unreferenced_vertices, 0u) << r.summary();
    EXPECT_EQ(r.bad_normals, 0u) << r.summary();
    EXPECT_EQ(r.components, base.components) << r.summary();
    EXPECT_EQ(r.euler, base.euler) << r.summary();
    EXPECT_GT(r.volume, 0) << r.summary();
}

// Every vertex of `m` is a vertex of `base`: position, normal and texcoord bit-identical.
void expect_vertices_from(const TriMesh& m, const TriMesh& base) {
    auto key = [](const TriMesh& t, size_t v) {
        std::array<uint32_t, 8> k{};
        std::memcpy(k.data(), &t.positions[3 * v], 12);
        if (!t.normals.empty()) std::memcpy(k.data() + 3, &t.normals[3 * v], 12);
        if (!t.texcoords.empty()) std::memcpy(k.data() + 6, &t.texcoords[2 * v], 8);
        return k;
    };
    std::set<std::array<uint32_t, 8>> have;
    for (size_t v = 0; v < base.vertex_count(); ++v) have.insert(key(base, v));
    size_t missing = 0;
    for (size_t v = 0; v < m.vertex_count(); ++v) missing += have.count(key(m, v)) == 0;
    EXPECT_EQ(missing, 0u);
    EXPECT_EQ(m.normals.empty(), base.normals.empty());
    EXPECT_EQ(m.texcoords.empty(), base.texcoords.empty());
}

// ---- one-sided distance from points to a triangle mesh, searched within `radius`.
using V3 = std::array<double, 3>;
V3 sub(V3 a, V3 b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
double dot(V3 a, V3 b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

// Closest point on triangle abc to p (Ericson, Real-Time Collision Detection 5.1.5).
double point_triangle_distance(V3 p, V3 a, V3 b, V3 c) {
    const V3 ab = sub(b, a), ac = sub(c, a), ap = sub(p, a);
    auto at = [&](double v, double w) {
        const V3 q{a[0] + v * ab[0] + w * ac[0], a[1] + v * ab[1] + w * ac[1], a[2] + v * ab[2] + w * ac[2]};
        const V3 d = sub(p, q);
        return std::sqrt(dot(d, d));
    };
    const double d1 = dot(ab, ap), d2 = dot(ac, ap);
    if (d1 <= 0 && d2 <= 0) return at(0, 0);
    const V3 bp = sub(p, b);
    const double d3 = dot(ab, bp), d4 = dot(ac, bp);
    if (d3 >= 0 && d4 <= d3) return at(1, 0);
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) return at(d1 / (d1 - d3), 0);
    const V3 cp = sub(p, c);
    const double d5 = dot(ab, cp), d6 = dot(ac, cp);
    if (d6 >= 0 && d5 <= d6) return at(0, 1);
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) return at(0, d2 / (d2 - d6));
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
        const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return at(1 - w, w);
    }
    const double denom = 1 / (va + vb + vc);
    return at(vb * denom, vc * denom);
}

// Largest distance from any vertex or triangle centroid of `from` to the surface `to`,
// capped at `radius` (a point with no triangle within radius counts as radius).
double max_distance(const TriMesh& from, const TriMesh& to, double radius) {
    const auto lo = to.lo();
    const double cell = radius;
    auto cell_of = [&](double x, int k) { return long(std::floor((x - lo[k]) / cell)); };
    auto key = [](long i, long j, long k) { return (uint64_t(i & 0x1fffff) << 42) | (uint64_t(j & 0x1fffff) << 21) | uint64_t(k & 0x1fffff); };
    std::unordered_map<uint64_t, std::vector<uint32_t>> grid;
    auto P = [&](const TriMesh& m, uint32_t v) {
        return V3{m.positions[3 * size_t(v)], m.positions[3 * size_t(v) + 1], m.positions[3 * size_t(v) + 2]};
    };
    for (size_t t = 0; t < to.triangle_count(); ++t) {
        V3 a = P(to, to.indices[3 * t]), b = P(to, to.indices[3 * t + 1]), c = P(to, to.indices[3 * t + 2]);
        long l[3], h[3];
        for (int k = 0; k < 3; ++k) {
            l[k] = cell_of(std::min({a[k], b[k], c[k]}), k);
            h[k] = cell_of(std::max({a[k], b[k], c[k]}), k);
        }
        for (long i = l[0]; i <= h[0]; ++i)
            for (long j = l[1]; j <= h[1]; ++j)
                for (long k = l[2]; k <= h[2]; ++k) grid[key(i, j, k)].push_back(uint32_t(t));
    }
    auto dist = [&](V3 p) {
        double best = radius;
        const long ci = cell_of(p[0], 0), cj = cell_of(p[1], 1), ck = cell_of(p[2], 2);
        for (long i = ci - 1; i <= ci + 1; ++i)
            for (long j = cj - 1; j <= cj + 1; ++j)
                for (long k = ck - 1; k <= ck + 1; ++k) {
                    auto it = grid.find(key(i, j, k));
                    if (it == grid.end()) continue;
                    for (uint32_t t : it->second)
                        best = std::min(best, point_triangle_distance(p, P(to, to.indices[3 * t]),
                                                                      P(to, to.indices[3 * t + 1]),
                                                                      P(to, to.indices[3 * t + 2])));
                }
        return best;
    };
    double worst = 0;
    for (size_t v = 0; v < from.vertex_count(); ++v) worst = std::max(worst, dist(P(from, uint32_t(v))));
    for (size_t t = 0; t < from.triangle_count(); ++t) {
        const V3 a = P(from, from.indices[3 * t]), b = P(from, from.indices[3 * t + 1]), c = P(from, from.indices[3 * t + 2]);
        worst = std::max(worst, dist({(a[0] + b[0] + c[0]) / 3, (a[1] + b[1] + c[1]) / 3, (a[2] + b[2] + c[2]) / 3}));
    }
    return worst;
}

TriMesh random_tree_mesh(uint64_t seed, int internodes, double voxel) {
    test::RandomTreeOptions o;
    o.internodes = internodes;
    o.voxel = voxel;
    return mesh_of(test::random_tree(seed, o));
}

// Two tetrahedra with a face each, for the checker: a closed one and broken variants.
TriMesh tetra() {
    TriMesh m;
    m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1};
    m.indices = {0, 2, 1, 0, 1, 3, 1, 2, 3, 0, 3, 2};
    return m;
}

}  // namespace

TEST(Simplify, ClosedManifoldCheckerAgreesWithMeshCheck) {
    size_t comps = 0;
    long euler = 0;
    EXPECT_TRUE(mesh::is_closed_manifold(tetra(), &comps, &euler));
    EXPECT_EQ(comps, 1u);
    EXPECT_EQ(euler, 2);
    TriMesh open = tetra();
    open.indices.resize(9);  // a missing face: boundary
    EXPECT_FALSE(mesh::is_closed_manifold(open, &comps, &euler));
    EXPECT_EQ(euler, 4 - 6 + 3);  // its 6 distinct edges counted once each
    TriMesh twice = tetra();      // a face repeated: its three directed edges twice
    twice.indices.insert(twice.indices.end(), twice.indices.begin(), twice.indices.begin() + 3);
    EXPECT_FALSE(mesh::is_closed_manifold(twice, &comps, &euler));
    EXPECT_EQ(euler, 4 - 6 + 5);
    TriMesh flipped = tetra();
    std::swap(flipped.indices[0], flipped.indices[1]);  // misoriented
    EXPECT_FALSE(mesh::is_closed_manifold(flipped));
    TriMesh bowtie = tetra();  // a second tetrahedron sharing vertex 0: non-manifold vertex
    bowtie.positions.insert(bowtie.positions.end(), {-1, 0, 0, 0, -1, 0, 0, 0, -1});
    for (uint32_t i : {0u, 5u, 4u, 0u, 4u, 6u, 4u, 5u, 6u, 0u, 6u, 5u}) bowtie.indices.push_back(i);
    EXPECT_FALSE(test::check_mesh(bowtie).nonmanifold_vertices == 0);
    EXPECT_FALSE(mesh::is_closed_manifold(bowtie, &comps, &euler));
    TriMesh degenerate = tetra();
    degenerate.positions[9] = 0.5f, degenerate.positions[10] = 0.5f, degenerate.positions[11] = 0;  // flat
    EXPECT_FALSE(mesh::is_closed_manifold(degenerate));
    TriMesh folded = tetra();  // two triangles on the same vertices: closed, but a flat pocket
    folded.indices = {0, 1, 2, 0, 2, 1};
    EXPECT_FALSE(mesh::is_closed_manifold(folded));
    EXPECT_TRUE(mesh::is_closed_manifold(two_branch()));
}

TEST(Simplify, RatiosGiveValidSmallerMeshesOfInputVertices) {
    const TriMesh& base = two_branch();
    EXPECT_VALID_TREE_MESH(base);
    const auto r0 = test::check_mesh(base);
    size_t prev = base.triangle_count();
    for (double ratio : {0.5, 0.25, 0.1, 0.03}) {
        SCOPED_TRACE("ratio " + std::to_string(ratio));
        mesh::SimplifyOptions o;
        o.ratio = ratio;
        mesh::SimplifyStats st;
        const TriMesh m = mesh::simplify(base, o, &st);
        EXPECT_VALID_TREE_MESH(m);
        expect_valid_like(m, r0);
        expect_vertices_from(m, base);
        EXPECT_EQ(st.triangles_in, base.triangle_count());
        EXPECT_EQ(st.triangles_out, m.triangle_count());
        EXPECT_EQ(st.vertices_out, m.vertex_count());
        EXPECT_FALSE(st.fell_back);
        EXPECT_LT(m.triangle_count(), prev);
        // No error bound: meshoptimizer reaches the count (it may stop a little short).
        EXPECT_LE(double(m.triangle_count()), 1.1 * ratio * double(base.triangle_count()) + 8);
        EXPECT_GT(st.error, 0);
        prev = m.triangle_count();
    }
}

TEST(Simplify, TargetCountAndRecomputedNormals) {
    const TriMesh& base = two_branch();
    mesh::SimplifyOptions o;
    o.target_triangles = 2000;
    o.recompute_normals = true;
    const TriMesh m = mesh::simplify(base, o);
    EXPECT_VALID_TREE_MESH(m);
    EXPECT_LE(m.triangle_count(), 2200u);
    // Recomputed normals still point the way of the field normals at the same vertex.
    std::unordered_map<uint64_t, size_t> at;
    auto pk = [](const float* p) {
        uint32_t b[3];
        std::memcpy(b, p, 12);
        return (uint64_t(b[0]) * 0x9E3779B97F4A7C15ull) ^ (uint64_t(b[1]) * 0xC2B2AE3D27D4EB4Full) ^ b[2];
    };
    for (size_t v = 0; v < base.vertex_count(); ++v) at[pk(&base.positions[3 * v])] = v;
    double mean_dot = 0;
    for (size_t v = 0; v < m.vertex_count(); ++v) {
        const size_t b = at.at(pk(&m.positions[3 * v]));
        mean_dot += m.normals[3 * v] * base.normals[3 * b] + m.normals[3 * v + 1] * base.normals[3 * b + 1] +
                    m.normals[3 * v + 2] * base.normals[3 * b + 2];
    }
    mean_dot /= double(m.vertex_count());
    EXPECT_GT(mean_dot, 0.9);
}

TEST(Simplify, ErrorBoundKeepsTheSurfaceClose) {
    // Error only (as few triangles as the bound allows): the measured one-sided distances,
    // base -> simplified and simplified -> base (vertices and centroids), stay below it.
    const TriMesh& base = two_branch();
    const double h = two_branch_voxel();
    for (double bound : {0.25 * h, 0.5 * h, 1.0 * h}) {
        SCOPED_TRACE("bound " + std::to_string(bound));
        mesh::SimplifyOptions o;
        o.target_triangles = 1;
        o.target_error = bound;
        o.error_absolute = true;
        mesh::SimplifyStats st;
        const TriMesh m = mesh::simplify(base, o, &st);
        EXPECT_VALID_TREE_MESH(m);
        EXPECT_LT(m.triangle_count(), base.triangle_count() / 2);
        EXPECT_LE(st.error, bound * 1.0001);
        const double there = max_distance(base, m, 2 * bound), back = max_distance(m, base, 2 * bound);
        std::printf("  bound %.4f: %zu -> %zu triangles, %d attempt(s), meshopt error %.4f, max base->lod %.4f, "
                    "lod->base %.4f\n", bound, base.triangle_count(), m.triangle_count(), st.attempts, st.error, there, back);
        EXPECT_LE(st.deviation, bound);
        EXPECT_LE(there, bound * (1 + 1e-9));
        EXPECT_LE(back, bound * (1 + 1e-9));
    }
}

TEST(LodChain, TriangleCountsStrictlyDecreaseOnTwoBranch) {
    const TriMesh& base = two_branch();
    const auto r0 = test::check_mesh(base);
    const double h = two_branch_voxel();
    const std::vector<mesh::LodLevel> levels = {{0.5, 0}, {0.25, 0}, {0, 0.5 * h}, {0.05, 0}, {0.02, 2 * h}};
    std::vector<mesh::SimplifyStats> st;
    const auto chain = mesh::lod_chain(base, levels, &st);
    ASSERT_EQ(chain.size(), levels.size());
    ASSERT_EQ(st.size(), chain.size());
    size_t prev = base.triangle_count();
    for (size_t i = 0; i < chain.size(); ++i) {
        SCOPED_TRACE("level " + std::to_string(i));
        EXPECT_VALID_TREE_MESH(chain[i]);
        expect_valid_like(chain[i], r0);
        expect_vertices_from(chain[i], base);
        EXPECT_LT(chain[i].triangle_count(), prev);
        EXPECT_EQ(st[i].triangles_out, chain[i].triangle_count());
        if (levels[i].error > 0) {
            EXPECT_LE(st[i].error, levels[i].error * 1.0001);
        }
        prev = chain[i].triangle_count();
    }
}

TEST(LodChain, LevelThatCannotShrinkIsRetriedOrEndsTheChain) {
    const TriMesh& base = two_branch();
    // Same ratio twice: the second level is redone from the base below the first.
    auto chain = mesh::lod_chain(base, {{0.25, 0}, {0.25, 0}});
    ASSERT_EQ(chain.size(), 2u);
    EXPECT_LT(chain[1].triangle_count(), chain[0].triangle_count());
    EXPECT_VALID_TREE_MESH(chain[1]);
    // A tiny error bound after a coarse level: the third level cannot get below the second
    // within 1e-7 m, so the chain ends after two levels.
    chain = mesh::lod_chain(base, {{0.5, 0}, {0.1, 0}, {0, 1e-7}, {0.01, 0}});
    ASSERT_EQ(chain.size(), 2u);
    EXPECT_LT(chain[1].triangle_count(), chain[0].triangle_count());
    // Malformed levels.
    EXPECT_THROW(mesh::lod_chain(base, {{0, 0}}), std::invalid_argument);
    EXPECT_THROW(mesh::lod_chain(base, {{1.5, 0}}), std::invalid_argument);
    EXPECT_THROW(mesh::lod_chain(base, {{0.5, -1}}), std::invalid_argument);
    EXPECT_THROW(mesh::lod_chain(base, {{std::nan(""), 0}}), std::invalid_argument);
    EXPECT_TRUE(mesh::lod_chain(base, {}).empty());
}

TEST(LodChain, RandomTreesStayValidDownToFewTriangles) {
    // Aggressive ratios on branchy random trees, where thin twigs collapse first: every
    // level is checked (meshoptimizer does not check the link condition; simplify does).
    for (uint64_t seed = 1; seed <= 4; ++seed) {
        const int internodes = 20 + 10 * int(seed);
        const double voxel = 0.015 + 0.005 * double(seed % 3);
        SCOPED_TRACE("seed " + std::to_string(seed));
        std::printf("  random tree seed %llu, %d internodes, voxel %.3f\n", (unsigned long long)seed, internodes, voxel);
        const TriMesh base = random_tree_mesh(seed, internodes, voxel);
        const auto r0 = test::check_mesh(base);
        ASSERT_EQ(r0.boundary_edges + r0.nonmanifold_edges + r0.nonmanifold_vertices, 0u) << r0.summary();
        std::vector<mesh::SimplifyStats> st;
        const std::vector<mesh::LodLevel> levels = {{0.5, 0}, {0.2, 0}, {0.05, 0}, {0.01, 0}, {0.002, 0}};
        const auto chain = mesh::lod_chain(base, levels, &st);
        ASSERT_FALSE(chain.empty());
        size_t prev = base.triangle_count();
        for (size_t i = 0; i < chain.size(); ++i) {
            SCOPED_TRACE("level " + std::to_string(i));
            expect_valid_like(chain[i], r0);
            expect_vertices_from(chain[i], base);
            EXPECT_LT(chain[i].triangle_count(), prev);
            std::printf("    level %zu (ratio %.3f): %zu -> %zu triangles, %d attempt(s), %zu vertices locked%s\n", i,
                        levels[i].ratio, base.triangle_count(), chain[i].triangle_count(), st[i].attempts,
                        st[i].locked, st[i].fell_back ? ", fell back" : "");
            prev = chain[i].triangle_count();
        }
    }
}

TEST(Simplify, NothingToRemoveReturnsTheInput) {
    const TriMesh& base = two_branch();
    mesh::SimplifyOptions o;
    o.ratio = 1;
    mesh::SimplifyStats st;
    const TriMesh m = mesh::simplify(base, o, &st);
    EXPECT_EQ(m.indices, base.indices);
    EXPECT_EQ(m.positions, base.positions);
    EXPECT_EQ(st.attempts, 0);
    o.ratio = 0;
    EXPECT_THROW(mesh::simplify(base, o), std::invalid_argument);
    TriMesh bad = tetra();
    bad.indices[0] = 99;
    o.ratio = 0.5;
    EXPECT_THROW(mesh::simplify(bad, o), std::invalid_argument);
}



TEST(Simplify, PinchesFromMeshoptimizerAreRepairedByLocking) {
    // On this random tree meshoptimizer alone pinches twigs into edges with four triangles
    // (it does not check the link condition); simplify finds them, locks the vertices there
    // and tries again, and the result is a valid solid near the asked count.
    const uint64_t seed = 3;
    SCOPED_TRACE("seed " + std::to_string(seed));
    std::printf("  random tree seed %llu, 50 internodes, voxel 0.015\n", (unsigned long long)seed);
    const TriMesh base = random_tree_mesh(seed, 50, 0.015);
    const auto r0 = test::check_mesh(base);
    mesh::SimplifyOptions o;
    o.ratio = 0.5;
    o.validate = false;
    const auto raw = test::check_mesh(mesh::simplify(base, o));
    std::printf("  unchecked: %s\n", raw.summary().c_str());
    EXPECT_GT(raw.nonmanifold_edges + raw.nonmanifold_vertices + raw.degenerate_triangles, 0u)
        << "meshoptimizer no longer pinches this tree: pick another to exercise the repair";
    o.validate = true;
    mesh::SimplifyStats st;
    const TriMesh m = mesh::simplify(base, o, &st);
    expect_valid_like(m, r0);
    EXPECT_GT(st.locked, 0u);
    EXPECT_GT(st.attempts, 1);
    EXPECT_FALSE(st.fell_back);
    EXPECT_LE(double(m.triangle_count()), 0.51 * double(base.triangle_count()));
    std::printf("  checked: %zu -> %zu triangles, %d attempts, %zu vertices locked\n", base.triangle_count(),
                m.triangle_count(), st.attempts, st.locked);
}

TEST(Simplify, NoValidResultFallsBackToTheInput) {
    // A tetrahedron cannot lose a triangle and stay a closed solid: every attempt is refused
    // and the input comes back unchanged.
    mesh::SimplifyOptions o;
    o.target_triangles = 2;
    mesh::SimplifyStats st;
    const TriMesh t = tetra();
    const TriMesh m = mesh::simplify(t, o, &st);
    EXPECT_EQ(m.indices, t.indices);
    EXPECT_EQ(m.positions, t.positions);
    EXPECT_TRUE(st.fell_back);
    EXPECT_VALID_TREE_MESH(m);
    // A chain on it ends at once.
    EXPECT_TRUE(mesh::lod_chain(t, {{0.5, 0}}).empty());
}

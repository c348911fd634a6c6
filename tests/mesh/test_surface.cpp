// Surfaces with a stated error (server/mesh/surface.hpp): the measured deviation checked
// against an independent brute-force Hausdorff distance to the uniform mesh, budgets, the
// error bound, and the validity of every mesh made.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include "mesh/mesher.hpp"
#include "mesh/simplify.hpp"
#include "mesh/surface.hpp"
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

struct Tree {
    model::FieldProgram prog;
    compute::SparseField fine;
    TriMesh uniform;
};

Tree tree(uint64_t seed, int internodes, double voxel) {
    test::RandomTreeOptions o;
    o.internodes = internodes;
    o.voxel = voxel;
    const auto s = spec::parse(test::random_tree(seed, o));
    Tree t;
    t.prog = model::build(Skeleton::from_spec(s), s.model);
    t.fine = compute::evaluate(*runtime(), t.prog, voxel);
    t.uniform = mesh::extract(*runtime(), t.prog, t.fine);
    return t;
}

// Brute force, written apart from server/mesh/distance: the distance from p to triangle abc
// as the smallest of the distance to its plane (when the foot is inside) and to its edges.
double brute_point_triangle(const double p[3], const float* a, const float* b, const float* c) {
    auto sub = [](const double* x, const float* y, double* o) { for (int k = 0; k < 3; ++k) o[k] = x[k] - y[k]; };
    auto seg = [&](const float* u, const float* v) {
        double d[3], w[3];
        for (int k = 0; k < 3; ++k) d[k] = double(v[k]) - u[k];
        sub(p, u, w);
        const double dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        const double t = dd > 0 ? std::clamp((w[0] * d[0] + w[1] * d[1] + w[2] * d[2]) / dd, 0.0, 1.0) : 0.0;
        double e2 = 0;
        for (int k = 0; k < 3; ++k) e2 += (w[k] - t * d[k]) * (w[k] - t * d[k]);
        return std::sqrt(e2);
    };
    double best = std::min({seg(a, b), seg(b, c), seg(c, a)});
    double e1[3], e2[3], n[3], w[3];
    for (int k = 0; k < 3; ++k) e1[k] = double(b[k]) - a[k], e2[k] = double(c[k]) - a[k];
    n[0] = e1[1] * e2[2] - e1[2] * e2[1];
    n[1] = e1[2] * e2[0] - e1[0] * e2[2];
    n[2] = e1[0] * e2[1] - e1[1] * e2[0];
    const double nn = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    if (nn == 0) return best;
    sub(p, a, w);
    const double dist = (w[0] * n[0] + w[1] * n[1] + w[2] * n[2]) / nn;
    double q[3];
    for (int k = 0; k < 3; ++k) q[k] = p[k] - dist * n[k] / nn;
    // inside test by the signs of the three sub-triangle normals along n
    auto side = [&](const float* u, const float* v) {
        double x[3], y[3];
        for (int k = 0; k < 3; ++k) x[k] = double(v[k]) - u[k], y[k] = q[k] - u[k];
        return (x[1] * y[2] - x[2] * y[1]) * n[0] + (x[2] * y[0] - x[0] * y[2]) * n[1] + (x[0] * y[1] - x[1] * y[0]) * n[2];
    };
    if (side(a, b) >= 0 && side(b, c) >= 0 && side(c, a) >= 0) best = std::min(best, std::fabs(dist));
    return best;
}

// Largest distance from `count` random vertices and centroids of `from` to the surface `to`.
double brute_one_way(const TriMesh& from, const TriMesh& to, size_t count, std::mt19937_64& rng) {
    std::uniform_int_distribution<size_t> pickv(0, from.vertex_count() - 1), pickt(0, from.triangle_count() - 1);
    double worst = 0;
    for (size_t s = 0; s < count; ++s) {
        double p[3];
        if (s % 2 == 0) {
            const size_t v = pickv(rng);
            for (int k = 0; k < 3; ++k) p[k] = from.positions[3 * v + k];
        } else {
            const uint32_t* t = from.indices.data() + 3 * pickt(rng);
            for (int k = 0; k < 3; ++k)
                p[k] = (double(from.positions[3 * t[0] + k]) + from.positions[3 * t[1] + k] + from.positions[3 * t[2] + k]) / 3;
        }
        double best = 1e30;
        for (size_t t = 0; t < to.triangle_count(); ++t) {
            const uint32_t* i = to.indices.data() + 3 * t;
            best = std::min(best, brute_point_triangle(p, &to.positions[3 * i[0]], &to.positions[3 * i[1]],
                                                       &to.positions[3 * i[2]]));
        }
        worst = std::max(worst, best);
    }
    return worst;
}

// Closed, manifold, outward, with the uniform contour's components and Euler characteristic.
void expect_valid(const TriMesh& m, const TriMesh& uniform) {
    const auto r = test::check_mesh(m), u = test::check_mesh(uniform);
    EXPECT_TRUE(test::is_valid_solid_any_genus(r)) << r.summary();
    EXPECT_EQ(r.components, u.components) << r.summary();
    EXPECT_EQ(r.euler, u.euler) << r.summary();
    EXPECT_EQ(r.degenerate_triangles, 0u) << r.summary();
    EXPECT_EQ(r.bad_normals, 0u) << r.summary();
}

}  // namespace

// The reference: the uniform contour with its vertices on the zero set.
TriMesh reference_of(const Tree& t) {
    TriMesh r = t.uniform;
    const size_t moved = mesh::project_to_surface(t.fine, r);
    EXPECT_GT(moved, r.vertex_count() / 2);
    return r;
}

double deviation_from_reference(const Tree& t, const TriMesh& ref, const TriMesh& m) {
    const double cap = 64 * t.fine.voxel;
    const mesh::TriangleIndex index(ref, cap);
    return mesh::surface_error(m, ref, index, cap).deviation();
}

TEST(SurfaceError, ProjectionMovesLittleAndAShiftedMeshIsFar) {
    const Tree t = tree(11, 12, 0.02);
    const double h = t.fine.voxel;
    const TriMesh ref = reference_of(t);
    expect_valid(ref, t.uniform);
    const double cap = 64 * h;
    const mesh::TriangleIndex index(ref, cap);
    const mesh::SurfaceError e = mesh::surface_error(t.uniform, ref, index, cap);
    std::printf("uniform against its projection: to %.4g from %.4g (voxel %.3g), %zu + %zu samples\n", e.to_surface,
                e.from_surface, h, e.mesh_samples, e.surface_samples);
    EXPECT_EQ(e.surface_samples, ref.vertex_count());
    EXPECT_LT(e.deviation(), h);
    EXPECT_LT(mesh::surface_error(ref, ref, index, cap).deviation(), 1e-6);  // float centroids
    TriMesh shifted = t.uniform;
    for (size_t v = 0; v < shifted.vertex_count(); ++v) shifted.positions[3 * v] += float(3 * h);
    const mesh::SurfaceError s = mesh::surface_error(shifted, ref, index, cap);
    std::printf("shifted by 3 voxels: to %.4g from %.4g\n", s.to_surface, s.from_surface);
    EXPECT_GT(s.to_surface, 2 * h);
    EXPECT_GT(s.from_surface, 2 * h);
}

// max_distance() stops a point's search at the first triangle no farther than the largest
// distance found so far: the maximum it returns is still the exact one, the largest of the
// points' own distances (each searched to the end), and those match brute force.
TEST(TriangleIndex, MaxDistanceIsTheLargestExactDistance) {
    const Tree t = tree(5, 12, 0.02);
    const double h = t.fine.voxel, cap = 8 * h;
    const mesh::TriangleIndex index(t.uniform, cap);
    std::mt19937_64 rng(5);
    std::normal_distribution<double> jitter(0, 1.5 * h);
    std::vector<float> pts;
    for (size_t v = 0; v < t.uniform.vertex_count(); v += 7)
        for (int k = 0; k < 3; ++k) pts.push_back(float(t.uniform.positions[3 * v + k] + jitter(rng)));
    double worst = 0;
    size_t checked = 0;
    for (size_t i = 0; i < pts.size() / 3; ++i) {
        const std::array<double, 3> p{pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]};
        const double d = index.distance(p);
        worst = std::max(worst, d);
        if (i % 97 == 0) {  // brute force on a subset
            double best = cap;
            for (size_t tr = 0; tr < t.uniform.triangle_count(); ++tr) {
                const uint32_t* ti = t.uniform.indices.data() + 3 * tr;
                best = std::min(best, brute_point_triangle(p.data(), &t.uniform.positions[3 * ti[0]],
                                                           &t.uniform.positions[3 * ti[1]], &t.uniform.positions[3 * ti[2]]));
            }
            EXPECT_NEAR(d, best, 1e-9);
            ++checked;
        }
    }
    std::printf("%zu points, largest distance %.5g (voxel %.3g), %zu checked by brute force\n", pts.size() / 3, worst, h,
                checked);
    EXPECT_GT(worst, h);
    EXPECT_EQ(index.max_distance(pts), worst);
}

// simplify_parallel's BlockCache: a second call with the same options simplifies no block
// and gives the same mesh; a call that tightens one cell simplifies only the blocks over it
// and those of the second pass that its result reaches, and gives what a call without the
// cache gives.
TEST(SimplifyParallel, OnlyTheBlocksOfTightenedCellsOrChangedInputAreSimplifiedAgain) {
    const Tree t = tree(3, 24, 0.01);
    const double h = t.fine.voxel;
    TriMesh ref = reference_of(t);
    mesh::BlockCache cache;
    mesh::ParallelOptions po;
    po.block = 8 * h;  // many blocks on a small tree
    po.error = 0.35 * h;
    po.cache = &cache;
    mesh::SimplifyStats s1, s2, s3, s4;
    const TriMesh a = mesh::simplify_parallel(ref, po, &s1);
    const TriMesh b = mesh::simplify_parallel(ref, po, &s2);
    std::printf("%zu -> %zu triangles: %zu blocks simplified; again: %zu simplified, %zu reused\n", ref.triangle_count(),
                a.triangle_count(), s1.blocks_simplified, s2.blocks_simplified, s2.blocks_reused);
    EXPECT_GT(s1.blocks_simplified, 50u);
    EXPECT_EQ(s1.blocks_reused, 0u);
    EXPECT_EQ(s2.blocks_simplified, 0u);
    EXPECT_EQ(s2.blocks_reused, s1.blocks_simplified);
    EXPECT_EQ(b.indices, a.indices);
    EXPECT_EQ(b.positions, a.positions);
    // One cell (half a block) around a vertex of the middle of the mesh, tightened.
    const size_t v = ref.vertex_count() / 2;
    const double cell = 0.5 * po.block;
    po.tighter[mesh::parallel_cell_key(int64_t(std::floor(ref.positions[3 * v] / cell)),
                                       int64_t(std::floor(ref.positions[3 * v + 1] / cell)),
                                       int64_t(std::floor(ref.positions[3 * v + 2] / cell)))] = 1e-4 * h;
    const TriMesh c = mesh::simplify_parallel(ref, po, &s3);
    std::printf("one cell tightened: %zu triangles, %zu blocks simplified, %zu reused\n", c.triangle_count(),
                s3.blocks_simplified, s3.blocks_reused);
    EXPECT_GT(s3.blocks_simplified, 0u);
    EXPECT_LT(s3.blocks_simplified, s1.blocks_simplified / 4);
    EXPECT_GT(c.triangle_count(), a.triangle_count());
    expect_valid(c, t.uniform);
    po.cache = nullptr;
    const TriMesh d = mesh::simplify_parallel(ref, po, &s4);
    EXPECT_EQ(d.indices, c.indices);
    EXPECT_EQ(d.positions, c.positions);
}

TEST(Surface, BudgetsLandWithinRangeAndTheirDeviationHoldsAgainstTheUniformMesh) {
    const uint64_t seed = 20261223;
    SCOPED_TRACE("seed " + std::to_string(seed));
    std::printf("seed %llu\n", (unsigned long long)seed);
    const Tree t = tree(seed, 20, 0.02);
    const TriMesh ref = reference_of(t);
    EXPECT_TRUE(test::is_valid_solid_any_genus(test::check_mesh(t.uniform)));
    std::mt19937_64 rng(seed);
    for (const double frac : {0.5, 0.2, 0.1}) {
        const size_t N = size_t(frac * double(t.uniform.triangle_count()));
        mesh::SurfaceOptions o;
        o.max_triangles = N;
        mesh::SurfaceStats st;
        const TriMesh m = mesh::make_surface(*runtime(), t.prog, t.fine, o, &st);
        std::printf("budget %zu of %zu: %zu triangles, contoured at %.3g, deviation %.4g\n", N,
                    t.uniform.triangle_count(), m.triangle_count(), st.mesh_voxel, st.deviation);
        expect_valid(m, t.uniform);
        EXPECT_LE(m.triangle_count(), N);
        EXPECT_GE(m.triangle_count(), (4 * N + 4) / 5);
        ASSERT_GE(st.deviation, 0);
        // Independently: the brute-force Hausdorff distance to the uniform mesh, both ways, is
        // within the reported deviation plus the uniform mesh's own distance to the reference.
        const double own = deviation_from_reference(t, ref, t.uniform);
        const double brute = std::max(brute_one_way(m, t.uniform, 400, rng), brute_one_way(t.uniform, m, 400, rng));
        std::printf("  brute-force Hausdorff to the uniform mesh %.4g (uniform's own deviation %.4g)\n", brute, own);
        EXPECT_LE(brute, st.deviation + own + 1e-6);
    }
}

TEST(Surface, MaxErrorIsMetAndMeasuredOrSaidNotMet) {
    const Tree t = tree(7, 16, 0.02);
    const double h = t.fine.voxel;
    mesh::SurfaceOptions o;
    o.max_error = h;
    mesh::SurfaceStats st;
    const TriMesh m = mesh::make_surface(*runtime(), t.prog, t.fine, o, &st);
    std::printf("max_error %.3g: %zu triangles (uniform %zu), deviation %.4g, contoured at %.3g; %d tries, %zu blocks "
                "simplified, %zu reused\n",
                o.max_error, m.triangle_count(), t.uniform.triangle_count(), st.deviation, st.mesh_voxel, st.tries,
                st.blocks_simplified, st.blocks_reused);
    expect_valid(m, t.uniform);
    EXPECT_TRUE(st.error_met);
    EXPECT_LE(st.deviation, o.max_error);
    EXPECT_LT(m.triangle_count(), t.uniform.triangle_count());
    EXPECT_LE(deviation_from_reference(t, reference_of(t), m), o.max_error);  // measured again, same result
    // A bound no simplification meets: the reference itself (the projected contour).
    o.max_error = 1e-6;
    const TriMesh u = mesh::make_surface(*runtime(), t.prog, t.fine, o, &st);
    expect_valid(u, t.uniform);
    EXPECT_TRUE(st.error_met);
    EXPECT_EQ(u.triangle_count(), t.uniform.triangle_count());
    EXPECT_LE(st.deviation, o.max_error);
}

TEST(Surface, ImpossibleBudgetThrowsWithTheSmallestMade) {
    // A branch that bends back into the trunk makes a handle (genus 1): the smallest torus
    // has 14 triangles, so a budget of 4 cannot keep the topology.
    const nlohmann::json doc = {
        {"skeleton",
         {{"internodes",
           {{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, 2}}, {"base_radius", 0.15}, {"tip_radius", 0.1}},
            {{"id", 1}, {"parent", 0}, {"start", {0, 0, 2}}, {"end", {0.6, 0, 2}}, {"base_radius", 0.08}, {"tip_radius", 0.08}},
            {{"id", 2}, {"parent", 1}, {"start", {0.6, 0, 2}}, {"end", {0.6, 0, 1}}, {"base_radius", 0.08}, {"tip_radius", 0.08}},
            {{"id", 3}, {"parent", 2}, {"start", {0.6, 0, 1}}, {"end", {0.05, 0, 1}}, {"base_radius", 0.08}, {"tip_radius", 0.08}}}}}},
        {"mesh", {{"voxel_size", 0.02}}}};
    const auto s = spec::parse(doc);
    const auto prog = model::build(Skeleton::from_spec(s), s.model);
    const auto fine = compute::evaluate(*runtime(), prog, 0.02);
    const TriMesh uniform = mesh::extract(*runtime(), prog, fine);
    const auto u = test::check_mesh(uniform);
    ASSERT_TRUE(test::is_valid_solid_any_genus(u)) << u.summary();
    ASSERT_EQ(u.euler, 0) << u.summary();  // one handle
    mesh::SurfaceOptions o;
    o.max_triangles = 4;
    try {
        mesh::make_surface(*runtime(), prog, fine, o);
        FAIL() << "a 4-triangle budget was met";
    } catch (const mesh::BudgetTooSmall& e) {
        std::printf("smallest: %zu of %zu\n", e.smallest, uniform.triangle_count());
        EXPECT_EQ(e.requested, 4u);
        EXPECT_GE(e.smallest, 14u);
    }
}

// A first try whose limit is the bound itself misses it; the later tries tighten only the
// cells near the samples beyond it and simplify only their blocks (and the second pass's
// blocks their results reach); the answer is measured whole and within the bound.
TEST(Surface, LaterTriesSimplifyOnlyTheBlocksNearTheSamplesBeyondTheBound) {
    const Tree t = tree(1, 20, 0.01);
    const double h = t.fine.voxel;
    mesh::SurfaceOptions o;
    o.max_error = 0.5 * h;
    o.first_limit = 0.6;  // meshoptimizer's error is below the measured one: the first try misses
    mesh::SurfaceStats st;
    const TriMesh m = mesh::make_surface(*runtime(), t.prog, t.fine, o, &st);
    std::printf("max_error %.3g, first limit %.2f of it: %zu triangles (uniform %zu), deviation %.4g; %d tries, blocks "
                "simplified per try:",
                o.max_error, o.first_limit, m.triangle_count(), t.uniform.triangle_count(), st.deviation, st.tries);
    for (size_t b : st.blocks_per_try) std::printf(" %zu", b);
    std::printf(" (%zu reused)\n", st.blocks_reused);
    ASSERT_GT(st.tries, 1);
    ASSERT_EQ(st.blocks_per_try.size(), size_t(st.tries));
    for (int i = 1; i < st.tries; ++i) EXPECT_LT(st.blocks_per_try[i], st.blocks_per_try[0]) << "try " << i;
    EXPECT_GT(st.blocks_reused, 0u);
    expect_valid(m, t.uniform);
    EXPECT_TRUE(st.error_met);
    EXPECT_LE(st.deviation, o.max_error);
    EXPECT_DOUBLE_EQ(deviation_from_reference(t, reference_of(t), m), st.deviation);  // measured again, whole
    EXPECT_LT(m.triangle_count(), t.uniform.triangle_count() / 4);
}

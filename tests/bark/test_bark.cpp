// Geometric bark (server/bark, seed 000 section 4) on the two-branch tree and a seeded
// random tree: feature counts follow the density, spots keep height <= 2 x width, every
// feature vertex is on or just above the surface (host field over every term), ribbons
// follow the growth axis within the twist bound, the background covers the surface,
// the result is deterministic per seed, the polygon limit throws with the estimate.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <cstdio>
#include <fstream>
#include <random>
#include <map>
#include <set>
#include <sstream>

#include "bark/bark.hpp"
#include "bark/field4.hpp"
#include "compute/runtime.hpp"
#include "flow/flow.hpp"
#include "kernels/field_host.h"
#include "model/field_program.hpp"
#include "preview/preview.hpp"
#include "skeleton/skeleton.hpp"
#include "support/mesh_check.hpp"
#include "support/random_tree.hpp"

using namespace cambium;
using V3 = std::array<double, 3>;

namespace {

std::shared_ptr<compute::Runtime> runtime() {
    static auto rt = compute::Runtime::create();
    return rt;
}

nlohmann::json load(const std::string& rel) {
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/" + rel);
    std::stringstream ss;
    ss << f.rdbuf();
    return nlohmann::json::parse(ss.str());
}

struct FlowRun {
    spec::TreeSpec spec;
    Skeleton sk;
    model::FieldProgram prog;
    flow::FlowResult res;
    std::vector<uint32_t> all;  // every term's slot, for the host field
    // output of the program and its gradient over every term (not any cell list)
    double field(const V3& x) const {
        return kern::program_field(float(x[0]), float(x[1]), float(x[2]), prog.prims.data(), all.data(), 0,
                                   uint32_t(all.size()), prog.combine, 1e30f);
    }
    // output / |gradient| at x (positive outside) and the unit normal
    double first_order(const V3& x, V3* n = nullptr, V3* step = nullptr) const {
        const double e = 1e-3 * res.stats.scale;
        V3 g;
        for (int k = 0; k < 3; ++k) {
            V3 a = x, b = x;
            a[k] += e;
            b[k] -= e;
            g[k] = (field(a) - field(b)) / (2 * e);
        }
        const double gn = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
        const double f = field(x);
        if (n) *n = {g[0] / gn, g[1] / gn, g[2] / gn};
        if (step) *step = {-f * g[0] / (gn * gn), -f * g[1] / (gn * gn), -f * g[2] / (gn * gn)};
        return gn > 0 ? f / gn : 1e30;
    }
    // Signed distance from the surface. Inside (output < 0): output / |gradient| (near
    // the surface, where features' feet are, that first-order figure is exact enough).
    // Outside: an upper bound of the Euclidean distance, tightened locally: the distance to
    // the surface point reached by walking down the gradient in steps of
    // min(output / |gradient|, 0.01 scale), then closest-point iterations from there
    // (output / |gradient| alone is not one: above a thin limb the blobtree's field
    // flattens out and it grows several times faster than the distance).
    // `enough`: stop tightening once the bound is below it.
    double distance(const V3& x0, V3* n = nullptr, double enough = 0) const {
        const double d0 = first_order(x0, n);
        if (d0 <= 0) return d0;
        const double cap = 0.01 * res.stats.scale;
        V3 x = x0;
        double path = 0;
        for (int it = 0; it < 400; ++it) {
            V3 nn;
            const double d = first_order(x, &nn);
            if (d <= 1e-6 * res.stats.scale) break;
            const double stp = std::min(d, cap);
            for (int k = 0; k < 3; ++k) x[k] -= stp * nn[k];
            path += stp;
        }
        // the foot reached is on the surface, so |x0 - foot| bounds the distance too; then
        // closest-point iterations slide the foot along the surface towards x0 (move by the
        // tangential part of x0 - foot, Newton back onto the surface), keeping the best
        auto newton = [&](V3 y) {
            for (int it = 0; it < 6; ++it) {
                V3 st;
                first_order(y, nullptr, &st);
                for (int k = 0; k < 3; ++k) y[k] += st[k];
            }
            return y;
        };
        double best = std::min(path, len3(sub3(x, x0)));
        for (int it = 0; it < 12 && best > enough; ++it) {
            V3 ny;
            first_order(x, &ny);
            V3 t = sub3(x0, x);
            const double tn = t[0] * ny[0] + t[1] * ny[1] + t[2] * ny[2];
            for (int k = 0; k < 3; ++k) x[k] += t[k] - tn * ny[k];
            x = newton(x);
            if (std::fabs(first_order(x)) < 1e-6 * res.stats.scale) best = std::min(best, len3(sub3(x, x0)));
        }
        return best;
    }
    static V3 sub3(const V3& a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
    static double len3(const V3& a) { return std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]); }
};

FlowRun run(const nlohmann::json& doc) {
    auto s = spec::parse(doc);
    auto sk = Skeleton::from_spec(s);
    auto prog = model::build(sk, s.model);
    auto res = flow::simulate(*runtime(), prog, sk);
    FlowRun r{s, sk, prog, std::move(res), {}};
    for (const auto& b : r.prog.bounds) r.all.push_back(b.slot);
    return r;
}

const FlowRun& two_branch() {
    static const FlowRun r = run(load("proto/examples/two-branch.json"));
    return r;
}

constexpr uint64_t kRandomSeed = 20261215;
const FlowRun& random_run() {
    static const FlowRun r = [] {
        test::RandomTreeOptions o;
        o.internodes = 12;
        return run(test::random_tree(kRandomSeed, o));
    }();
    return r;
}

V3 vtx(const TriMesh& m, size_t v) { return {m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]}; }
V3 sub(const V3& a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
double len(const V3& a) { return std::sqrt(dot(a, a)); }
V3 cross(const V3& a, const V3& b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}

void print(const char* name, const bark::BarkStats& s) {
    std::printf(
        "%s: samples %zu decorated %zu (spots %zu, ribbons %zu in %zu layers) triangles %zu (estimate %zu) vertices "
        "%zu coverage %.4f of %zu probes, quad %.3g x %.3g, max spot aspect %.3g (clamped %zu), max twist %.3g deg, "
        "%.3f s\n",
        name, s.samples, s.decorated, s.spots, s.ribbons, s.ribbon_layers, s.triangles, s.estimate, s.vertices,
        s.coverage, s.probes, s.mean_width, s.mean_height, s.max_spot_aspect, s.clamped_spots, s.max_twist_deg,
        s.seconds);
}

// Plain validity: indices in range, finite, unit normals, no degenerate triangle, rgb per vertex.
void expect_sane(const bark::BarkResult& b, const char* name) {
    const auto r = test::check_mesh(b.mesh);
    EXPECT_EQ(r.bad_indices, 0u) << name;
    EXPECT_EQ(r.nonfinite_values, 0u) << name;
    EXPECT_EQ(r.bad_normals, 0u) << name;
    EXPECT_EQ(r.degenerate_triangles, 0u) << name << " " << r.summary();
    EXPECT_EQ(b.rgb.size(), 3 * b.mesh.vertex_count()) << name;
    EXPECT_EQ(b.mesh.normals.size(), b.mesh.positions.size()) << name;
    // the quads face outwards: their normal agrees with the winding
    for (size_t q = 0; q < b.quads; ++q) {
        const auto& m = b.mesh;
        const V3 a = vtx(m, m.indices[6 * q]), bb = vtx(m, m.indices[6 * q + 1]), c = vtx(m, m.indices[6 * q + 2]);
        const V3 n{m.normals[12 * q], m.normals[12 * q + 1], m.normals[12 * q + 2]};
        ASSERT_GT(dot(cross(sub(bb, a), sub(c, a)), n), 0) << name << " quad " << q;
    }
}

// The density test: decorated ~ binomial(samples, density), within 4.5 sigma (+1).
void expect_density(const bark::BarkStats& s, double density, const char* name) {
    const double mean = s.samples * density, sigma = std::sqrt(s.samples * density * (1 - density));
    std::printf("  %s: decorated %zu, expected %.1f +- %.1f\n", name, s.decorated, mean, sigma);
    EXPECT_NEAR(double(s.decorated), mean, 4.5 * sigma + 1) << name;
}

// Every feature vertex x lies on or above the surface and at most the feature's height
// above its background: distance(x) in [-eps, height + max(0, sag) + eps], where sag is
// the distance from the surface of the foot of x on a base plane of the feature (the
// background quad's plane for a spot; for a ribbon the tangent plane, with the host
// normal, at one of its centreline nodes that x stands over (tangential offset at most
// half the width plus one segment), the most favourable): a flat polygon on a
// convex surface stands off it by that sagitta. Above the height the distance is also
// bounded by the first surface crossings down the rays from x. eps = 3e-3 of the scale
// plus 10% of the height (the distance figures are upper bounds: a walk down a curved
// gradient line, rays). Prints the worst figures.
void expect_on_surface(const FlowRun& r, const bark::BarkResult& b, const char* name) {
    double worst_below = 0, worst_above = 0, worst_sag = 0;  // in units of eps, and sag / height
    size_t checked = 0;
    // every feature on meshes up to 60k feature vertices, else the features of every
    // stride-th quad
    const size_t stride = std::max<size_t>(1, (b.mesh.vertex_count() - 4 * b.quads) / 60000 + 1);
    const auto& m = b.mesh;
    for (const auto& f : b.features) {
        if (f.quad % stride != 0) continue;
        const double eps = 3e-3 * r.res.stats.scale + 0.1 * f.height;
        const V3 qc = vtx(m, m.indices[6 * f.quad]);
        const V3 qn{m.normals[12 * f.quad], m.normals[12 * f.quad + 1], m.normals[12 * f.quad + 2]};
        std::vector<std::pair<V3, V3>> nodes;  // ribbon: (node, host normal)
        double node_step = 0;                    // ribbon: longest segment
        for (uint32_t k = f.first_node; k < f.first_node + f.node_count; ++k) {
            const V3 x{b.nodes[3 * k], b.nodes[3 * k + 1], b.nodes[3 * k + 2]};
            V3 n;
            r.distance(x, &n);
            if (!nodes.empty()) node_step = std::max(node_step, len(sub(x, nodes.back().first)));
            nodes.push_back({x, n});
        }
        for (uint32_t t = f.first_triangle; t < f.first_triangle + f.triangle_count; ++t)
            for (int k = 0; k < 3; ++k) {
                const V3 x = vtx(m, m.indices[3 * t + k]);
                V3 gx;
                const double d0 = r.distance(x, &gx, 0.5 * f.height);
                ++checked;
                worst_below = std::max(worst_below, -d0 / eps);
                ASSERT_GE(d0, -eps) << name << " feature of trail " << f.trail << " point " << f.point;
                if (d0 <= f.height + 0.5 * eps) {
                    worst_above = std::max(worst_above, (d0 - f.height) / eps);
                    continue;
                }
                // above the height: the vertex must stand over some base (the quad; for a
                // ribbon any of its nodes' tangent planes) by at most height + sag
                std::vector<std::pair<V3, V3>> bases = nodes;
                if (bases.empty()) bases.push_back({qc, qn});
                double excess = 1e30, sag_used = 0;
                for (const auto& [o, n] : bases) {
                    const double hp = dot(sub(x, o), n);
                    // only a base x stands over: within half the width and one node spacing
                    const double tang = std::sqrt(std::max(0.0, dot(sub(x, o), sub(x, o)) - hp * hp));
                    if (!nodes.empty() && tang > 0.5 * f.width + node_step) continue;
                    const V3 foot{x[0] - hp * n[0], x[1] - hp * n[1], x[2] - hp * n[2]};
                    const double sag = std::max(0.0, r.distance(foot));
                    // the distance: the smaller of FlowRun::distance's bound and the first
                    // surface crossings (2e-3 scale steps) down -n, down the gradient, towards o
                    double d = d0;
                    const double stepl = 2e-3 * r.res.stats.scale;
                    const V3 to_o = sub(o, x);
                    const double lo = len(to_o);
                    const V3 rays[3] = {{-n[0], -n[1], -n[2]}, {-gx[0], -gx[1], -gx[2]},
                                        {to_o[0] / lo, to_o[1] / lo, to_o[2] / lo}};
                    for (const V3& ray : rays)
                        for (double tt = 0; tt < d; tt += stepl)
                            if (r.field({x[0] + tt * ray[0], x[1] + tt * ray[1], x[2] + tt * ray[2]}) <= 0) {
                                d = std::min(d, tt);
                                break;
                            }
                    if (d - f.height - sag < excess) excess = d - f.height - sag, sag_used = sag;
                }
                worst_above = std::max(worst_above, excess / eps);
                worst_sag = std::max(worst_sag, sag_used / f.height);
                ASSERT_LE(excess, eps) << name << " feature of trail " << f.trail << " point " << f.point
                                       << " layer " << f.layer << " vertex " << x[0] << " " << x[1] << " " << x[2]
                                       << " h " << f.height << " distance bound " << d0;
            }
    }
    std::printf(
        "  %s: %zu feature vertices (features of every %zu-th quad), worst below the surface %.3g eps, worst above "
        "height + sag %.3g eps, largest sag %.3g heights\n",
        name, checked, stride, worst_below, worst_above, worst_sag);
    EXPECT_GT(checked, 0u);
}

// Spots: height (peak above the quad's plane) / width (smallest diameter of the rings
// round the peak) <= 2, measured on the geometry.
void expect_spot_aspect(const bark::BarkResult& b, const char* name) {
    double worst = 0;
    for (const auto& f : b.features) {
        if (f.type != bark::BarkType::spotted) continue;
        const auto& m = b.mesh;
        const V3 c0 = vtx(m, m.indices[6 * f.quad]), c2 = vtx(m, m.indices[6 * f.quad + 2]);
        const V3 c{(c0[0] + c2[0]) / 2, (c0[1] + c2[1]) / 2, (c0[2] + c2[2]) / 2};  // near the particle
        const V3 n{m.normals[12 * f.quad], m.normals[12 * f.quad + 1], m.normals[12 * f.quad + 2]};
        double h = 0;
        V3 peak{};
        for (uint32_t t = f.first_triangle; t < f.first_triangle + f.triangle_count; ++t)
            for (int k = 0; k < 3; ++k) {
                const V3 x = vtx(m, m.indices[3 * t + k]);
                if (dot(sub(x, c), n) > h) {
                    h = dot(sub(x, c), n);
                    peak = x;
                }
            }
        double rmin = 1e30;
        for (uint32_t t = f.first_triangle; t < f.first_triangle + f.triangle_count; ++t)
            for (int k = 0; k < 3; ++k) {
                const V3 d = sub(vtx(m, m.indices[3 * t + k]), peak);
                const double lat = std::sqrt(std::max(0.0, dot(d, d) - dot(d, n) * dot(d, n)));
                if (lat > 1e-7) rmin = std::min(rmin, lat);
            }
        const double aspect = h / (2 * rmin);
        worst = std::max(worst, aspect);
        ASSERT_LE(aspect, 2.0 * 1.03) << name << " spot at trail " << f.trail << " point " << f.point;
    }
    std::printf("  %s: worst measured spot height / width %.3f (bound 2)\n", name, worst);
}

// The local branch axis at x (defined below): the nearest skeletal segment's direction.
V3 branch_axis(const FlowRun& r, const V3& x, int* internode = nullptr);

// A ribbon segment's frame: the surface's unit normal averaged over its two ends, and the
// unit projection of a direction onto the tangent plane of that normal.
struct SegmentFrame {
    V3 n;
    V3 tangent(V3 a) const {
        const double an = dot(a, n);
        a = {a[0] - an * n[0], a[1] - an * n[1], a[2] - an * n[2]};
        const double l = len(a);
        return V3{a[0] / l, a[1] / l, a[2] / l};
    }
};
SegmentFrame segment_frame(const FlowRun& r, const V3& p0, const V3& p1) {
    V3 n0, n1;
    r.distance(p0, &n0);
    r.distance(p1, &n1);
    const V3 n{n0[0] + n1[0], n0[1] + n1[1], n0[2] + n1[2]};
    const double nl = len(n);
    return {V3{n[0] / nl, n[1] / nl, n[2] / nl}};
}

// Ribbon segments against the growth axis, the local branch axis (branch_axis: the
// branch's own on a lateral, not the trail's, which crosses a lateral's), both made
// tangent with the mean of the two nodes' normals, leaving out tip caps (the axis within
// 45 degrees of the normal): 99% of the angles between the lines are within the twist
// bound (+ 3 degrees: the normal the library makes them tangent with is its own
// stencil's), and on average within it. The rest are in crotches, where a segment crosses
// from a lateral's bark onto its parent's (printed).
void expect_ribbon_alignment(const FlowRun& r, const bark::BarkResult& b, const bark::BarkParams& p,
                             const char* name) {
    const double max_twist = p.max_twist_deg;
    double worst = 0, sum = 0;
    size_t segs = 0;
    std::vector<double> angs;
    for (const auto& f : b.features) {
        if (f.type != bark::BarkType::ribbon) continue;
        ASSERT_GE(f.node_count, 2u);
        for (uint32_t k = f.first_node; k + 1 < f.first_node + f.node_count; ++k) {
            const V3 p0{b.nodes[3 * k], b.nodes[3 * k + 1], b.nodes[3 * k + 2]};
            const V3 p1{b.nodes[3 * k + 3], b.nodes[3 * k + 4], b.nodes[3 * k + 5]};
            EXPECT_LT(std::fabs(r.distance(p0)), 2e-3 * r.res.stats.scale) << name << ": node off the surface";
            const SegmentFrame sf = segment_frame(r, p0, p1);
            const V3& n = sf.n;
            auto tang = [&](const V3& a) { return sf.tangent(a); };
            const V3 bax = branch_axis(r, {(p0[0] + p1[0]) / 2, (p0[1] + p1[1]) / 2, (p0[2] + p1[2]) / 2});
            if (std::fabs(dot(bax, n)) > 0.7) continue;  // a tip cap: the axis is no direction on it
            const V3 axis = tang(bax);
            const V3 seg = tang(sub(p1, p0));
            const double ang = std::acos(std::min(1.0, std::fabs(dot(axis, seg)))) * 180 / M_PI;
            worst = std::max(worst, ang);
            angs.push_back(ang);
            sum += ang;
            ++segs;
        }
    }
    std::sort(angs.begin(), angs.end());
    const double p99 = angs.empty() ? 0 : angs[angs.size() * 99 / 100];
    const size_t over = size_t(angs.end() - std::upper_bound(angs.begin(), angs.end(), max_twist + 3));
    std::printf("  %s: %zu ribbon segments, angle to the local branch axis mean %.2f, 99%% %.2f, worst %.2f deg "
                "(twist bound %.1f; %zu beyond it + 3, in crotches)\n",
                name, segs, segs ? sum / segs : 0.0, p99, worst, max_twist, over);
    EXPECT_GT(segs, 0u);
    EXPECT_LE(p99, max_twist + 3) << name;
    EXPECT_LE(sum / std::max<size_t>(segs, 1), max_twist) << name;
}

// Vertex sharing (the mesh layout in bark.hpp): background quad q is exactly vertices
// 4q..4q+3, four distinct, with one normal (planar: exact flat shading), used by triangles
// 2q, 2q+1 only. A feature's vertices are consecutive and used by its triangles alone; a
// spot's facets have their own (3 per fan triangle, 4 per skirt quad); a ribbon layer of
// n nodes has 6 (n - 1) + 4 triangles (quadrilaterals A B C, A C D) on 6 n + 8 vertices
// (top strip and walls a pair per node, caps 4) plus 2 per crease (at most one per strip
// and inner node). Shading stays flat-looking: every vertex normal of a ribbon facet is
// within kCreaseDeg / 2 = 15 degrees of the facet's own flat normal (the normal it had
// before vertices were shared). Prints the distribution.
void expect_shared_vertices(const bark::BarkResult& b, const char* name) {
    const auto& m = b.mesh;
    std::vector<uint32_t> uses(m.vertex_count(), 0);
    for (uint32_t i : m.indices) ++uses[i];
    EXPECT_EQ(std::count(uses.begin(), uses.end(), 0u), 0) << name << ": unreferenced vertices";
    for (size_t q = 0; q < b.quads; ++q) {
        std::set<uint32_t> vs(m.indices.begin() + 6 * q, m.indices.begin() + 6 * q + 6);
        ASSERT_EQ(vs.size(), 4u) << name << " quad " << q;
        EXPECT_EQ(*vs.begin(), 4 * q) << name << " quad " << q;
        EXPECT_EQ(*vs.rbegin(), 4 * q + 3) << name << " quad " << q;
        for (uint32_t v = 1; v < 4; ++v)
            for (int k = 0; k < 3; ++k)
                ASSERT_EQ(m.normals[3 * (4 * q + v) + k], m.normals[3 * 4 * q + k]) << name << " quad " << q;
        for (uint32_t v = 0; v < 4; ++v) EXPECT_EQ(uses[4 * q + v], v == 0 || v == 2 ? 2u : 1u) << name;
    }
    std::vector<double> angs;
    size_t shared = 0, ribbon_vertices = 0, ribbon_triangles = 0;
    for (const auto& f : b.features) {
        std::map<uint32_t, uint32_t> vs;  // vertex -> uses by the feature
        for (uint32_t t = f.first_triangle; t < f.first_triangle + f.triangle_count; ++t)
            for (int k = 0; k < 3; ++k) ++vs[m.indices[3 * t + k]];
        const uint32_t lo = vs.begin()->first, hi = vs.rbegin()->first;
        EXPECT_EQ(hi - lo + 1, vs.size()) << name << ": a feature's vertices are consecutive";
        for (const auto& [v, n] : vs) ASSERT_EQ(uses[v], n) << name << ": vertex " << v << " used by another feature";
        if (f.type == bark::BarkType::spotted) {
            EXPECT_LE(vs.size(), 3 * f.triangle_count) << name;
            continue;
        }
        const size_t nn = f.node_count;
        EXPECT_EQ(f.triangle_count, 6 * (nn - 1) + 4) << name;
        EXPECT_GE(vs.size(), 6 * nn + 8) << name << " ribbon layer of " << nn << " nodes";
        EXPECT_LE(vs.size(), 6 * nn + 8 + 6 * (nn - 2)) << name << " ribbon layer of " << nn << " nodes";
        ribbon_vertices += vs.size();
        ribbon_triangles += f.triangle_count;
        for (uint32_t t = f.first_triangle; t < f.first_triangle + f.triangle_count; t += 2) {
            const uint32_t* ix = &m.indices[3 * t];
            ASSERT_EQ(ix[0], ix[3]) << name;  // A B C, A C D
            ASSERT_EQ(ix[2], ix[4]) << name;
            const uint32_t A = ix[0], B = ix[1], C = ix[2], D = ix[5];
            const V3 a = vtx(m, A), e1 = sub(vtx(m, B), a), e2 = sub(vtx(m, C), a), e3 = sub(vtx(m, D), a);
            const V3 c1 = cross(e1, e2), c2 = cross(e2, e3);
            const V3 qn{c1[0] + c2[0], c1[1] + c2[1], c1[2] + c2[2]};  // the facet's flat normal
            const double ql = len(qn);
            if (!(ql > 0)) continue;
            for (uint32_t v : {A, B, C, D}) {
                const V3 vn{m.normals[3 * v], m.normals[3 * v + 1], m.normals[3 * v + 2]};
                angs.push_back(std::acos(std::clamp(dot(qn, vn) / ql, -1.0, 1.0)) * 180 / M_PI);
                shared += vs[v] > 2;
            }
        }
    }
    std::printf("  %s: %zu vertices for %zu triangles (ribbons %zu for %zu)", name, m.vertex_count(),
                m.triangle_count(), ribbon_vertices, ribbon_triangles);
    if (!angs.empty()) {
        std::sort(angs.begin(), angs.end());
        std::printf("; ribbon vertex normals to their facet's flat normal: median %.2f, 99%% %.2f, worst %.2f deg "
                    "(%zu corners, %zu on shared vertices)",
                    angs[angs.size() / 2], angs[angs.size() * 99 / 100], angs.back(), angs.size(), shared);
        EXPECT_LE(angs.back(), 15.0 + 0.5) << name;  // + float rounding of thin facets
    }
    std::printf("\n");
}

// Independent coverage on the two-branch trunk: surface points found by bisection along
// rays from the trunk axis at seeded random (angle, height), each covered when its
// projection falls inside one of the background triangles within half a quad's size of
// its plane.
double trunk_coverage(const FlowRun& r, const bark::BarkResult& b, int samples, double z0 = 0.5, double z1 = 3.3) {
    std::mt19937_64 rng(5);
    std::uniform_real_distribution<double> U(0, 1);
    const auto& m = b.mesh;
    int covered = 0;
    for (int s = 0; s < samples; ++s) {
        const double th = 2 * M_PI * U(rng), z = z0 + (z1 - z0) * U(rng);
        const V3 dir{std::cos(th), std::sin(th), 0};
        double lo = 0, hi = 1.0;
        for (int k = 0; k < 50; ++k) {
            const double mid = (lo + hi) / 2;
            (r.field({mid * dir[0], mid * dir[1], z}) < 0 ? lo : hi) = mid;
        }
        const V3 x{lo * dir[0], lo * dir[1], z};
        bool hit = false;
        for (size_t t = 0; t < 2 * b.quads && !hit; ++t) {
            const V3 a = vtx(m, m.indices[3 * t]), bb = vtx(m, m.indices[3 * t + 1]), c = vtx(m, m.indices[3 * t + 2]);
            const V3 e1 = sub(bb, a), e2 = sub(c, a), n = cross(e1, e2);
            const double nn = len(n);
            const V3 d = sub(x, a);
            if (len(d) > 2 * (len(e1) + len(e2))) continue;
            if (std::fabs(dot(d, n)) / nn > 0.5 * std::max(len(e1), len(e2))) continue;
            const double u = dot(cross(d, e2), n) / (nn * nn), v = dot(cross(e1, d), n) / (nn * nn);
            hit = u >= 0 && v >= 0 && u + v <= 1;
        }
        covered += hit;
    }
    return double(covered) / samples;
}

}  // namespace

TEST(Bark, TwoBranchSpotted) {
    const auto& r = two_branch();
    auto p = bark::bark_params_for("quaking-aspen", 1.0);
    bark::BarkStats st;
    const auto b = bark::make_bark(r.prog, r.res, p, &st);
    print("two-branch quaking-aspen age 1", st);
    expect_sane(b, "aspen");
    EXPECT_EQ(st.samples, b.quads);
    EXPECT_EQ(st.spots, st.decorated);
    EXPECT_EQ(st.ribbons, 0u);
    expect_density(st, p.density, "aspen");
    expect_spot_aspect(b, "aspen");
    expect_on_surface(r, b, "aspen");
    EXPECT_GE(st.coverage, 0.97);
    const double cov = trunk_coverage(r, b, 1500);
    std::printf("  aspen: trunk coverage (1500 surface points by bisection) %.4f\n", cov);
    EXPECT_GE(cov, 0.95);
    EXPECT_LE(st.triangles, st.estimate * 1.1);
    EXPECT_EQ(st.triangles, b.mesh.triangle_count());
    EXPECT_EQ(st.vertices, b.mesh.vertex_count());
    expect_shared_vertices(b, "aspen");
}

// The flow starts on a ring 0.25 up the trunk; extend_to_base() walks its trails down to
// the base, so the bark covers the bottom of the trunk too.
TEST(Bark, TrailsExtendedToTheBaseCoverTheBottomOfTheTrunk) {
    const auto& r = two_branch();
    auto p = bark::bark_params_for("sugar-maple", 0.6);
    const auto before = bark::make_bark(r.prog, r.res, p);
    flow::FlowResult ext = r.res;
    const double spacing = p.sample_spacing * (ext.stats.scale > 0 ? ext.stats.scale : 1.0);
    const size_t added = bark::extend_to_base(ext, r.prog, {0, 0, 0}, {0, 0, 3.8}, spacing);
    EXPECT_GT(added, 0u);
    double lowest = 1e9;
    size_t extended = 0;
    for (size_t t = 0; t < ext.trails.size(); ++t) {
        const auto& a = ext.trails[t].points;
        const auto& o = r.res.trails[t].points;
        ASSERT_GE(a.size(), o.size());
        if (a.size() == o.size()) continue;
        ++extended;
        lowest = std::min<double>(lowest, a.front().z);
        // the original points follow the added ones unchanged; v decreases downwards; on the surface
        EXPECT_EQ(a[a.size() - o.size()].z, o.front().z);
        for (size_t k = 0; k + 1 < a.size() - o.size() + 1; ++k) {
            EXPECT_LT(a[k].z, a[k + 1].z);
            EXPECT_LT(a[k].v, a[k + 1].v);
            EXPECT_EQ(a[k].u, o.front().u);
        }
        for (size_t k = 0; k < a.size() - o.size(); ++k)
            EXPECT_LT(std::fabs(r.field({a[k].x, a[k].y, a[k].z})), 1e-3) << "point " << k << " of trail " << t;
    }
    EXPECT_GT(extended, 10u);
    EXPECT_LT(lowest, 0.5 * spacing);
    EXPECT_GE(lowest, 0.0);
    const auto after = bark::make_bark(r.prog, ext, p);
    const double cov_before = trunk_coverage(r, before, 600, 0.03, 0.22), cov_after = trunk_coverage(r, after, 600, 0.03, 0.22);
    std::printf("  maple: %zu points added to %zu trails; bottom of the trunk (z 0.03-0.22) covered %.3f before, %.3f after\n",
                added, extended, cov_before, cov_after);
    EXPECT_LT(cov_before, 0.5);
    EXPECT_GE(cov_after, 0.95);
    EXPECT_GE(trunk_coverage(r, after, 600), 0.95);  // and the rest stays covered
}

TEST(Bark, TwoBranchRaisedSpotsAndBirch) {
    const auto& r = two_branch();
    for (const char* sp : {"red-alder", "paper-birch"}) {
        auto p = bark::bark_params_for(sp, 0.8);
        bark::BarkStats st;
        const auto b = bark::make_bark(r.prog, r.res, p, &st);
        print(sp, st);
        expect_sane(b, sp);
        expect_density(st, p.density, sp);
        expect_spot_aspect(b, sp);
        expect_on_surface(r, b, sp);
        expect_shared_vertices(b, sp);
    }
}

TEST(Bark, SpotAspectIsClamped) {
    const auto& r = two_branch();
    auto p = bark::bark_params_for("quaking-aspen", 1.0);
    p.spot_height = 20;  // asks for spikes
    p.spot_max_height = 20;  // and lifts the silhouette rule (SpotsSitInTheSurface)
    bark::BarkStats st;
    const auto b = bark::make_bark(r.prog, r.res, p, &st);
    print("aspen with spot_height 20", st);
    EXPECT_EQ(st.clamped_spots, st.spots);
    EXPECT_GT(st.spots, 0u);
    EXPECT_LE(st.max_spot_aspect, 2.0 + 1e-9);
    expect_spot_aspect(b, "clamped");
    expect_on_surface(r, b, "clamped");
}

TEST(Bark, TwoBranchRibbon) {
    const auto& r = two_branch();
    for (const char* sp : {"sugar-maple", "coast-redwood", "white-mulberry"}) {
        auto p = bark::bark_params_for(sp, 1.0);
        bark::BarkStats st;
        const auto b = bark::make_bark(r.prog, r.res, p, &st);
        print(sp, st);
        expect_sane(b, sp);
        expect_density(st, p.density, sp);
        EXPECT_EQ(st.spots, 0u);
        EXPECT_LE(st.ribbons, st.decorated);
        EXPECT_GE(st.ribbons, st.decorated * 95 / 100);  // a few on too-short trails
        EXPECT_LE(st.ribbon_layers, st.ribbons * p.layers);
        EXPECT_LE(st.max_twist_deg, p.max_twist_deg + 1e-9);
        expect_on_surface(r, b, sp);
        expect_ribbon_alignment(r, b, p, sp);
        EXPECT_LE(st.triangles, st.estimate * 1.1);
        expect_shared_vertices(b, sp);
    }
}

TEST(Bark, RandomTree) {
    SCOPED_TRACE("random tree seed " + std::to_string(kRandomSeed));
    std::printf("random tree seed %llu (12 internodes)\n", (unsigned long long)kRandomSeed);
    const auto& r = random_run();
    for (const char* sp : {"quaking-aspen", "douglas-fir"}) {
        auto p = bark::bark_params_for(sp, 0.7);
        bark::BarkStats st;
        const auto b = bark::make_bark(r.prog, r.res, p, &st);
        print(sp, st);
        expect_sane(b, sp);
        expect_density(st, p.density, sp);
        expect_on_surface(r, b, sp);
        EXPECT_GE(st.coverage, 0.9) << sp;
        if (p.type == bark::BarkType::spotted)
            expect_spot_aspect(b, sp);
        else
            expect_ribbon_alignment(r, b, p, sp);
        expect_shared_vertices(b, sp);
    }
}

TEST(Bark, Deterministic) {
    const auto& r = two_branch();
    for (const char* sp : {"quaking-aspen", "sugar-maple"}) {
        auto p = bark::bark_params_for(sp, 0.6);
        const auto a = bark::make_bark(r.prog, r.res, p);
        const auto b = bark::make_bark(r.prog, r.res, p);
        auto q = p;
        q.threads = false;
        const auto c = bark::make_bark(r.prog, r.res, q);
        EXPECT_EQ(a.mesh.positions, b.mesh.positions) << sp;
        EXPECT_EQ(a.mesh.indices, b.mesh.indices) << sp;
        EXPECT_EQ(a.rgb, b.rgb) << sp;
        EXPECT_EQ(a.mesh.positions, c.mesh.positions) << sp << ": threads change the result";
        EXPECT_EQ(a.rgb, c.rgb) << sp;
        q = p;
        q.seed = p.seed + 1;
        const auto d = bark::make_bark(r.prog, r.res, q);
        EXPECT_NE(a.mesh.positions, d.mesh.positions) << sp << ": the seed changes nothing";
        EXPECT_NE(a.rgb, d.rgb) << sp;
    }
}

TEST(Bark, PolygonLimit) {
    const auto& r = two_branch();
    auto p = bark::bark_params_for("coast-redwood", 1.0);
    const size_t est = bark::estimate_polygons(r.res, p);
    std::printf("coast-redwood estimate %zu triangles\n", est);
    ASSERT_GT(est, 0u);
    p.max_triangles = est - 1;
    try {
        bark::make_bark(r.prog, r.res, p);
        FAIL() << "no std::length_error";
    } catch (const std::length_error& e) {
        std::printf("  thrown: %s\n", e.what());
        EXPECT_NE(std::string(e.what()).find(std::to_string(est)), std::string::npos) << e.what();
    }
    p.max_triangles = est;
    bark::BarkStats st;
    EXPECT_NO_THROW(bark::make_bark(r.prog, r.res, p, &st));
    EXPECT_EQ(st.estimate, est);
    EXPECT_GT(st.triangles, est / 2);
}

TEST(Bark, Presets) {
    const auto doc = load("proto/species.json");
    size_t n = 0;
    for (const auto& s : doc["species"]) {
        const std::string name = s["name"];
        const auto young = bark::bark_params_for(name, 0), old = bark::bark_params_for(name, 1);
        const auto want = s["bark"] == "spotted" ? bark::BarkType::spotted : bark::BarkType::ribbon;
        EXPECT_EQ(young.type, want) << name;
        EXPECT_LT(young.density, old.density) << name;
        if (want == bark::BarkType::spotted)
            EXPECT_LT(young.spot_height, old.spot_height) << name;
        else {
            EXPECT_LT(young.ribbon_height, old.ribbon_height) << name;
            EXPECT_LE(young.layers, old.layers) << name;
        }
        ++n;
    }
    EXPECT_EQ(n, bark::bark_species().size());
    EXPECT_THROW(bark::bark_params_for("no-such-tree", 0.5), std::invalid_argument);
    // age is clamped
    EXPECT_EQ(bark::bark_params_for("sugar-maple", 7).density, bark::bark_params_for("sugar-maple", 1).density);
    // young bark is smoother: fewer triangles on the same flow
    const auto& r = two_branch();
    bark::BarkStats sy, so;
    bark::make_bark(r.prog, r.res, bark::bark_params_for("sugar-maple", 0), &sy);
    bark::make_bark(r.prog, r.res, bark::bark_params_for("sugar-maple", 1), &so);
    std::printf("sugar-maple young %zu triangles, old %zu\n", sy.triangles, so.triangles);
    EXPECT_LT(sy.triangles, so.triangles);
}

// "Ribbons may hide the background completely" (issue 8 item 2): the bark alone, rendered
// with the background quads blue and the features red (the CPU rasteriser, vertex
// colours), seen square-on to the trunk between the ring and the junction: old redwood's
// fibrous strips leave almost no blue (measured 0.5%); a young maple most of it (75%).
TEST(Bark, OldRedwoodRibbonsHideTheBackground) {
    const auto& r = two_branch();
    auto visible_background = [&](bark::BarkParams p, const char* name) {
        p.background = {0, 0, 255};
        p.feature = {255, 0, 0};
        p.jitter = 0;
        bark::BarkResult b = bark::make_bark(r.prog, r.res, p);
        b.mesh.colors = b.rgb;
        preview::View v;
        v.width = 200;
        v.height = 300;
        v.supersample = 1;
        v.use_frame = true;
        v.frame_lo = {-0.45f, -0.45f, 0.6f};
        v.frame_hi = {0.45f, 0.45f, 1.5f};
        v.margin = 0;
        v.azimuth_deg = 200;  // away from the lateral (+x)
        v.elevation_deg = 0;
        v.ambient = 0.6f;
        v.specular = 0;
        v.cull_back_faces = false;
        const preview::Image im = preview::render(b.mesh, v);
        size_t blue = 0, red = 0;
        // the middle half of the trunk's width (square-on to the surface), rows 10% to 75%
        // down the view (clear of the bottom, where the bark starts above the flow's ring)
        for (int y = im.height / 10; y < im.height * 3 / 4; ++y)
            for (int x = im.width * 3 / 8; x < im.width * 5 / 8; ++x) {
                const preview::Rgb c = im.at(x, y);
                if (c.b > c.r + 40) ++blue;
                else if (c.r > c.b + 40) ++red;
            }
        const double f = blue + red ? double(blue) / double(blue + red) : 1.0;
        std::printf("%s: background visible on %.1f%% of the bark's pixels (%zu blue, %zu red)\n", name, 100 * f, blue,
                    red);
        EXPECT_GT(blue + red, 3000u) << name;
        return f;
    };
    EXPECT_LT(visible_background(bark::bark_params_for("coast-redwood", 1.0), "coast-redwood, age 1"), 0.03);
    EXPECT_GT(visible_background(bark::bark_params_for("sugar-maple", 0.2), "sugar-maple, age 0.2"), 0.3);
}

// server/bark's four-lane field (field4.hpp) gives program_field's values bit for bit,
// lane by lane: for the blobtree (summed) and cone-blend (min-combined) programs of the
// two-branch tree, at seeded random points around it (inside, on and outside the surface).
TEST(Bark, FourLaneFieldMatchesHostField) {
    for (const char* model : {"blobtree", "cone-blend"}) {
        auto doc = load("proto/examples/two-branch.json");
        doc["model"] = {{"type", model}};
        const auto s = spec::parse(doc);
        const auto sk = Skeleton::from_spec(s);
        const auto prog = model::build(sk, s.model);
        std::vector<uint32_t> all;
        for (const auto& bd : prog.bounds) all.push_back(bd.slot);
        std::mt19937_64 rng(11);
        std::uniform_real_distribution<float> U(-1.2f, 1.2f), Z(-0.2f, 4.5f);
        const float band = 0.3f;
        size_t n = 0, inside = 0;
        for (int it = 0; it < 20000; ++it) {
            float x[4], y[4], z[4];
            for (int k = 0; k < 4; ++k) {
                // half the points close together (the gradient stencil, a node's corners)
                x[k] = k && (it & 1) ? x[0] + 0.01f * U(rng) : U(rng);
                y[k] = k && (it & 1) ? y[0] + 0.01f * U(rng) : U(rng);
                z[k] = k && (it & 1) ? z[0] + 0.01f * U(rng) : Z(rng);
            }
            const auto f = bark::lanes4::program_field_4(bark::lanes4::V4(x[0], x[1], x[2], x[3]),
                                                         bark::lanes4::V4(y[0], y[1], y[2], y[3]),
                                                         bark::lanes4::V4(z[0], z[1], z[2], z[3]), prog.prims.data(),
                                                         all.data(), 0, uint32_t(all.size()), prog.combine, band);
            for (int k = 0; k < 4; ++k) {
                const float want = kern::program_field(x[k], y[k], z[k], prog.prims.data(), all.data(), 0,
                                                       uint32_t(all.size()), prog.combine, band);
                ASSERT_EQ(std::memcmp(&want, &f.v[k], sizeof(float)), 0)
                    << model << " at " << x[k] << " " << y[k] << " " << z[k] << ": " << want << " vs " << f[k];
                ++n;
                inside += want < 0;
            }
        }
        std::printf("%s: %zu points (%zu inside), four-lane values identical\n", model, n, inside);
        EXPECT_GT(inside, 100u) << model;
    }
}

// ---- issue 27 part 5: bark that reads as bark ----

namespace {

// Rays against a mesh: a uniform grid of the triangles' boxes.
struct RayCaster {
    const TriMesh& m;
    double cell;
    std::map<std::array<int64_t, 3>, std::vector<uint32_t>> grid;
    RayCaster(const TriMesh& mesh, double c) : m(mesh), cell(c) {
        for (uint32_t t = 0; t < m.triangle_count(); ++t) {
            V3 lo{1e30, 1e30, 1e30}, hi{-1e30, -1e30, -1e30};
            for (int k = 0; k < 3; ++k) {
                const V3 x = vtx(m, m.indices[3 * t + k]);
                for (int j = 0; j < 3; ++j) lo[j] = std::min(lo[j], x[j]), hi[j] = std::max(hi[j], x[j]);
            }
            for (int64_t i = int64_t(std::floor(lo[0] / cell)); i <= int64_t(std::floor(hi[0] / cell)); ++i)
                for (int64_t j = int64_t(std::floor(lo[1] / cell)); j <= int64_t(std::floor(hi[1] / cell)); ++j)
                    for (int64_t k = int64_t(std::floor(lo[2] / cell)); k <= int64_t(std::floor(hi[2] / cell)); ++k)
                        grid[{i, j, k}].push_back(t);
        }
    }
    // The first crossing of the segment o + t d, t in [0, tmax] (d unit), stepping through
    // the cells it passes at a quarter cell: t, the triangle and its barycentrics.
    bool first(const V3& o, const V3& d, double tmax, double& t_hit, uint32_t& tri, double& bu, double& bv) const {
        t_hit = 1e30;
        std::set<uint32_t> seen;
        for (double s = 0; s <= tmax + cell; s += 0.25 * cell) {
            const V3 x{o[0] + s * d[0], o[1] + s * d[1], o[2] + s * d[2]};
            auto it = grid.find({int64_t(std::floor(x[0] / cell)), int64_t(std::floor(x[1] / cell)),
                                 int64_t(std::floor(x[2] / cell))});
            if (it == grid.end()) continue;
            for (uint32_t t : it->second) {
                if (!seen.insert(t).second) continue;
                const V3 a = vtx(m, m.indices[3 * t]), e1 = sub(vtx(m, m.indices[3 * t + 1]), a),
                         e2 = sub(vtx(m, m.indices[3 * t + 2]), a);
                const V3 p = cross(d, e2);
                const double det = dot(e1, p);
                if (std::fabs(det) < 1e-18) continue;
                const V3 sv = sub(o, a);
                const double u = dot(sv, p) / det;
                if (u < 0 || u > 1) continue;
                const V3 q = cross(sv, e1);
                const double v = dot(d, q) / det;
                if (v < 0 || u + v > 1) continue;
                const double tt = dot(e2, q) / det;
                if (tt >= 0 && tt <= tmax && tt < t_hit) t_hit = tt, tri = t, bu = u, bv = v;
            }
            if (t_hit < s - cell) break;  // nothing nearer can come from further cells
        }
        return t_hit < 1e29;
    }
};

// The bark along the longest trails on the trunk of two-branch (z in [0.3, 3.0], the
// trunk below the junction): every h = spacing / 8 of arc, a ray from 0.06 scale above the
// surface down the surface normal to the bark; its first hit's luminance (vertex colours
// interpolated) and height above the smooth surface. The periodogram of each (mean
// removed, Hann window) averaged over the trails; returns the largest power at
// frequencies within [0.75, 1.1] / spacing (the samples are at least `spacing` apart
// along a trail, so the lattice's period is spacing or a little more) over the median
// power of all frequencies, for the luminance and the height.
// tile > 0 (the test's own check that it can fail): adds to each signal a sawtooth of
// period `spacing` (a tiled background of the sample spacing) of amplitude tile x the
// signal's standard deviation.
std::array<double, 2> trail_peak_to_median(const FlowRun& r, const bark::BarkResult& b, const bark::BarkParams& p,
                                           const char* name, double tile = 0) {
    const double scale = r.res.stats.scale, spacing = p.sample_spacing * scale, h = spacing / 8;
    const RayCaster rc(b.mesh, 0.05 * scale);
    // trails' arcs on the trunk
    std::vector<std::pair<double, size_t>> lens;
    for (size_t t = 0; t < r.res.trails.size(); ++t) {
        const auto& ps = r.res.trails[t].points;
        double v0 = -1, v1 = -1;
        for (const auto& q : ps)
            if (q.z > 0.3 && q.z < 3.0 && std::hypot(q.x, q.y) < 0.6) {
                if (v0 < 0) v0 = q.v;
                v1 = q.v;
            } else if (v0 >= 0) break;
        if (v0 >= 0) lens.push_back({v1 - v0, t});
    }
    std::sort(lens.rbegin(), lens.rend());
    const size_t ntrails = std::min<size_t>(24, lens.size());
    const size_t N = size_t(lens[ntrails - 1].first / h);
    std::vector<double> psd[2];
    for (auto& s : psd) s.assign(N / 2 + 1, 0);
    size_t misses = 0;
    for (size_t i = 0; i < ntrails; ++i) {
        const auto& ps = r.res.trails[lens[i].second].points;
        size_t j0 = 0;
        while (!(ps[j0].z > 0.3)) ++j0;
        std::vector<double> sig[2];
        size_t j = j0;
        for (size_t s = 0; s < N; ++s) {
            const double v = ps[j0].v + s * h;
            while (j + 1 < ps.size() && ps[j + 1].v < v) ++j;
            const double f = ps[j + 1].v > ps[j].v ? (v - ps[j].v) / (ps[j + 1].v - ps[j].v) : 0;
            V3 x{ps[j].x + f * (ps[j + 1].x - ps[j].x), ps[j].y + f * (ps[j + 1].y - ps[j].y),
                 ps[j].z + f * (ps[j + 1].z - ps[j].z)};
            V3 n;
            for (int it = 0; it < 4; ++it) {  // onto the surface
                const double d = r.first_order(x, &n);
                for (int k = 0; k < 3; ++k) x[k] -= d * n[k];
            }
            const double up = 0.06 * scale;
            const V3 o{x[0] + up * n[0], x[1] + up * n[1], x[2] + up * n[2]};
            double th, bu, bv;
            uint32_t tri;
            double lum = 0, hgt = 0;
            if (rc.first(o, {-n[0], -n[1], -n[2]}, 2 * up, th, tri, bu, bv)) {
                const double w[3] = {1 - bu - bv, bu, bv};
                for (int k = 0; k < 3; ++k) {
                    const size_t vi = b.mesh.indices[3 * tri + k];
                    lum += w[k] * (0.2126 * b.rgb[3 * vi] + 0.7152 * b.rgb[3 * vi + 1] + 0.0722 * b.rgb[3 * vi + 2]);
                }
                hgt = up - th;
            } else {
                ++misses;
                lum = hgt = std::nan("");  // filled with the mean of the hits below
            }
            sig[0].push_back(lum);
            sig[1].push_back(hgt);
        }
        for (auto& sg : sig) {
            double m0 = 0;
            size_t nh = 0;
            for (double y : sg)
                if (!std::isnan(y)) m0 += y, ++nh;
            for (double& y : sg)
                if (std::isnan(y)) y = nh ? m0 / nh : 0;
        }
        if (tile > 0)
            for (auto& sg : sig) {
                double m0 = 0, m2 = 0;
                for (double y : sg) m0 += y / N, m2 += y * y / N;
                const double sd = std::sqrt(std::max(0.0, m2 - m0 * m0));
                for (size_t k = 0; k < N; ++k) {
                    const double ph = k * h / spacing;
                    sg[k] += tile * sd * 2 * (ph - std::floor(ph) - 0.5);
                }
            }
        if (const char* dump = std::getenv("CAMBIUM_BARK_SIGNAL")) {  // for a look: h, luminance, height
            std::ofstream o(std::string(dump) + "-" + name + "-" + std::to_string(i) + ".txt");
            for (size_t s = 0; s < N; ++s) o << s * h << " " << sig[0][s] << " " << sig[1][s] << "\n";
        }
        for (int c = 0; c < 2; ++c) {
            double mean = 0;
            for (double y : sig[c]) mean += y / N;
            for (size_t k = 0; k <= N / 2; ++k) {
                double re = 0, im = 0;
                for (size_t s = 0; s < N; ++s) {
                    const double w = 0.5 - 0.5 * std::cos(2 * M_PI * s / (N - 1));
                    const double y = (sig[c][s] - mean) * w, a = 2 * M_PI * double(k * s % N) / N;
                    re += y * std::cos(a);
                    im -= y * std::sin(a);
                }
                psd[c][k] += (re * re + im * im) / ntrails;
            }
        }
    }
    std::array<double, 2> out{};
    for (int c = 0; c < 2; ++c) {
        // a line stands out of its neighbourhood: each frequency's power over the median
        // power within a factor 1.35 of its frequency (the spectrum's smooth envelope, which
        // the features' shapes give it, divides out)
        double peak = 0;
        size_t kpeak = 0;
        for (size_t k = 1; k <= N / 2; ++k) {
            const double f = double(k) / (N * h);  // cycles per unit arc
            if (!(f >= 0.75 / spacing && f <= 1.1 / spacing)) continue;
            std::vector<double> nb;
            for (size_t j = size_t(std::floor(k / 1.35)); j <= std::min(N / 2, size_t(std::ceil(k * 1.35))); ++j)
                if (j > 0) nb.push_back(psd[c][j]);
            std::nth_element(nb.begin(), nb.begin() + nb.size() / 2, nb.end());
            const double med = nb[nb.size() / 2];
            if (med > 0 && psd[c][k] / med > peak) peak = psd[c][k] / med, kpeak = k;
        }
        out[c] = peak;
        // for comparison: the band's largest power over the median power of all frequencies
        std::vector<double> all(psd[c].begin() + 1, psd[c].end());
        std::nth_element(all.begin(), all.begin() + all.size() / 2, all.end());
        double band = 0;
        for (size_t k = 1; k <= N / 2; ++k) {
            const double f = double(k) / (N * h);
            if (f >= 0.75 / spacing && f <= 1.1 / spacing) band = std::max(band, psd[c][k]);
        }
        std::printf("  %s%s: %s along %zu trails (%zu samples of %.4g, %zu rays missed): power at the sample period "
                    "(peak at %.4g x spacing) / the median within a factor 1.35 of its frequency %.2f (/ the median "
                    "of all frequencies %.2f)\n",
                    name, tile > 0 ? " with a tile added" : "", c == 0 ? "luminance" : "height", ntrails, N, h,
                    misses, kpeak ? double(N) * h / double(kpeak) / spacing : 0.0, out[c],
                    all[all.size() / 2] > 0 ? band / all[all.size() / 2] : 0.0);
    }
    return out;
}

// Largest distance of a spot's vertices above the smooth surface, per feature, against
// the documented bound: spot_max_height x its quad's size above the base plane (the
// quad's tangent plane at the sample), which itself stands off a convex surface by its
// sagitta: so each vertex x may stand at most bound + sag(x) above the surface, sag(x) the
// distance above the surface of x's foot on the base plane; plus 1e-3 of the scale (the
// distance is an upper bound from a gradient walk). Prints the largest raw displacement
// too. Returns the worst (displacement - sag - 1e-3 scale) / bound.
double expect_spots_within_height(const FlowRun& r, const bark::BarkResult& b, const bark::BarkParams& p,
                                  const char* name) {
    const auto& m = b.mesh;
    const double scale = r.res.stats.scale;
    double worst = 0, worst_abs = 0, worst_rel = 0, worst_sag = 0;
    size_t n = 0;
    for (const auto& f : b.features) {
        if (f.type != bark::BarkType::spotted) continue;
        const V3 c0 = vtx(m, 4 * f.quad), c1 = vtx(m, 4 * f.quad + 1), c3 = vtx(m, 4 * f.quad + 3);
        const V3 qn{m.normals[12 * f.quad], m.normals[12 * f.quad + 1], m.normals[12 * f.quad + 2]};
        const double size = std::sqrt(len(sub(c1, c0)) * len(sub(c3, c0)));
        const double bound = p.spot_max_height * size;
        double top = 0, over = -1e30;
        for (uint32_t t = f.first_triangle; t < f.first_triangle + f.triangle_count; ++t)
            for (int k = 0; k < 3; ++k) {
                const V3 x = vtx(m, m.indices[3 * t + k]);
                const double d = r.distance(x, nullptr, 0.2 * bound);
                const double hp = dot(sub(x, c0), qn);
                const double sag = std::max(0.0, r.distance({x[0] - hp * qn[0], x[1] - hp * qn[1], x[2] - hp * qn[2]}));
                top = std::max(top, d);
                if (d - sag > over) over = d - sag, worst_sag = std::max(worst_sag, sag / size);
            }
        ++n;
        worst = std::max(worst, (over - 1e-3 * scale) / bound);
        worst_abs = std::max(worst_abs, top);
        worst_rel = std::max(worst_rel, top / size);
        EXPECT_LE(over, bound + 1e-3 * scale) << name << " spot at trail " << f.trail << " point " << f.point;
    }
    std::printf("  %s: %zu spots, highest vertex %.4g above the surface (%.3g of the scale, %.3g of its quad's size; "
                "bound %.3g of the quad's size over the base plane, whose sagitta reaches %.3g), worst (height over "
                "the sagitta - 1e-3 scale) / bound %.3f\n",
                name, n, worst_abs, worst_abs / scale, worst_rel, p.spot_max_height, worst_sag, worst);
    EXPECT_GT(n, 0u);
    return worst;
}

// The local branch axis at x: the direction of the skeletal cone of any term whose
// nominal surface is nearest (the distance to its segment less its radius there).
V3 branch_axis(const FlowRun& r, const V3& x, int* internode) {
    double best = 1e30;
    V3 ax{0, 0, 1};
    for (const auto& bd : r.prog.bounds)
        for (int s = 0; s < 2; ++s) {
            const V3 a = s ? bd.a2 : bd.a, bb = s ? bd.b2 : bd.b, e = sub(bb, a);
            const double l2 = dot(e, e);
            if (!(l2 > 0)) continue;
            const double t = std::clamp(dot(sub(x, a), e) / l2, 0.0, 1.0);
            // less the cone's nominal radius there (the cone slot's base radius and slope)
            double rad = 0;
            const bool pair = bd.opcode == CM_OP_CB_PAIR;
            if ((bd.opcode == CM_OP_CONE || bd.opcode == CM_OP_CB_CONE || pair) && (!s || pair)) {
                const float* sl = &r.prog.prims[size_t(bd.slot + s) * CM_PRIM_STRIDE];
                rad = sl[CM_CONE_R0] + sl[CM_CONE_DR] * t;
            }
            const double d = len(sub(x, {a[0] + t * e[0], a[1] + t * e[1], a[2] + t * e[2]})) - rad;
            if (d < best) {
                best = d;
                const double l = std::sqrt(l2);
                ax = {e[0] / l, e[1] / l, e[2] / l};
                if (internode) *internode = bd.internode;
            }
        }
    return ax;
}

// Ribbon segments against the local branch axis (both made tangent with the mean of
// the two nodes' normals): mean and worst angle where the nearest segment is the root
// internode's (the trunk's, on two-branch) and elsewhere (laterals). Returns {trunk
// worst, lateral worst, lateral mean}.
std::array<double, 3> ribbon_axis_angles(const FlowRun& r, const bark::BarkResult& b, const char* name) {
    double worst[2] = {0, 0}, sum[2] = {0, 0};
    size_t segs[2] = {0, 0}, capped = 0;
    V3 worst_at[2] = {};
    std::vector<double> angs[2];
    for (const auto& f : b.features) {
        if (f.type != bark::BarkType::ribbon) continue;
        for (uint32_t k = f.first_node; k + 1 < f.first_node + f.node_count; ++k) {
            const V3 p0{b.nodes[3 * k], b.nodes[3 * k + 1], b.nodes[3 * k + 2]};
            const V3 p1{b.nodes[3 * k + 3], b.nodes[3 * k + 4], b.nodes[3 * k + 5]};
            const V3 mid{(p0[0] + p1[0]) / 2, (p0[1] + p1[1]) / 2, (p0[2] + p1[2]) / 2};
            const SegmentFrame sf = segment_frame(r, p0, p1);
            const V3& n = sf.n;
            auto tang = [&](const V3& a) { return sf.tangent(a); };
            int in = 0;
            const V3 bax = branch_axis(r, mid, &in);
            if (std::fabs(dot(bax, n)) > 0.7) {  // a tip cap: the axis is no direction on it
                ++capped;
                continue;
            }
            const V3 ax = tang(bax), seg = tang(sub(p1, p0));
            const double ang = std::acos(std::min(1.0, std::fabs(dot(ax, seg)))) * 180 / M_PI;
            const int lat = in != 0 ? 1 : 0;
            if (ang > worst[lat]) worst_at[lat] = mid;
            worst[lat] = std::max(worst[lat], ang);
            angs[lat].push_back(ang);
            sum[lat] += ang;
            ++segs[lat];
        }
    }
    std::printf("  %s: ribbon segments to the local branch axis: root internode %zu mean %.2f worst %.2f deg; "
                "other internodes %zu mean %.2f worst %.2f deg (%zu on tip caps, the axis within 45 deg of the "
                "normal, not counted)\n",
                name, segs[0], segs[0] ? sum[0] / segs[0] : 0.0, worst[0], segs[1],
                segs[1] ? sum[1] / segs[1] : 0.0, worst[1], capped);
    double p99[2] = {0, 0};
    for (int c = 0; c < 2; ++c) {
        if (angs[c].empty()) continue;
        std::sort(angs[c].begin(), angs[c].end());
        p99[c] = angs[c][angs[c].size() * 99 / 100];
        std::printf("    %s: 99%% within %.2f deg, worst at (%.3f, %.3f, %.3f)\n", c ? "other" : "root", p99[c],
                    worst_at[c][0], worst_at[c][1], worst_at[c][2]);
    }
    return {p99[0], p99[1], segs[1] ? sum[1] / segs[1] : 0.0};
}

}  // namespace

// (a) Spots sit in the surface: no spot vertex stands further above the smooth surface
// than spot_max_height x its quad's size, measured by the test's own distance (a gradient
// walk over every term), on two-branch for every spotted preset at age 1 and on the seeded
// random tree for quaking aspen.
TEST(Bark, SpotsSitInTheSurface) {
    std::printf("random tree seed %llu (12 internodes)\n", (unsigned long long)kRandomSeed);
    for (int tree = 0; tree < 2; ++tree) {
        const auto& r = tree ? random_run() : two_branch();
        for (const char* sp : {"quaking-aspen", "paper-birch", "red-alder"})
            for (double age : {1.0}) {
                if (tree && std::strcmp(sp, "quaking-aspen") != 0) continue;  // the random tree: aspen
                const auto p = bark::bark_params_for(sp, age);
                bark::BarkStats st;
                const auto b = bark::make_bark(r.prog, r.res, p, &st);
                const std::string name = std::string(tree ? "random " : "two-branch ") + sp + " age " +
                                         std::to_string(age).substr(0, 3);
                expect_sane(b, name.c_str());
                expect_spots_within_height(r, b, p, name.c_str());
            }
    }
}

// (b) No tiling along the trail: the power of the bark's luminance and height along the
// trunk's trails at the sample lattice's period is not a dominant peak (at most 4 x the
// median power of the frequencies around it; figures before and after in docs/bark.md),
// and the same measure flags a tile of that period added at the signal's deviation.
TEST(Bark, NoPeriodAlongTheTrail) {
    const auto& r = two_branch();
    for (const char* sp : {"quaking-aspen", "sugar-maple"}) {
        const auto p = bark::bark_params_for(sp, 1.0);
        const auto b = bark::make_bark(r.prog, r.res, p);
        expect_sane(b, sp);
        const auto ratio = trail_peak_to_median(r, b, p, sp);
        EXPECT_LE(ratio[0], 4.0) << sp << " luminance";
        EXPECT_LE(ratio[1], 4.0) << sp << " height";
        // the measure sees a tile: a sawtooth of the sample spacing at the signal's
        // standard deviation added to the same signals stands out
        const auto tiled = trail_peak_to_median(r, b, p, sp, 1.0);
        EXPECT_GT(tiled[0], 4.0) << sp << " luminance with a tile";
        EXPECT_GT(tiled[1], 4.0) << sp << " height with a tile";
    }
}

// (c) Ribbons follow their own branch: 99% of the ribbon segments within the twist bound
// (+ 3 degrees) of the local branch axis (branch_axis), and the mean within the bound, on
// the root internode and on the others (laterals) of two-branch and the random tree. The
// worst segments (in crotches, where the nearest cone changes) are printed with their
// place.
TEST(Bark, RibbonsFollowTheBranchAxis) {
    std::printf("random tree seed %llu (12 internodes)\n", (unsigned long long)kRandomSeed);
    for (int tree = 0; tree < 2; ++tree) {
        const auto& r = tree ? random_run() : two_branch();
        for (const char* sp : {"sugar-maple", "white-mulberry"}) {
            const auto p = bark::bark_params_for(sp, 1.0);
            const auto b = bark::make_bark(r.prog, r.res, p);
            const std::string name = std::string(tree ? "random " : "two-branch ") + sp;
            expect_sane(b, name.c_str());
            const auto a = ribbon_axis_angles(r, b, name.c_str());
            EXPECT_LE(a[0], p.max_twist_deg + 3) << name;
            EXPECT_LE(a[1], p.max_twist_deg + 3) << name;
            EXPECT_LE(a[2], p.max_twist_deg) << name;
        }
    }
}

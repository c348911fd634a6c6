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

// Ribbon segments against the trail's direction at the nearest point of their trail,
// both made tangent with the mean of the two nodes' normals: the angle between the lines is within the twist
// bound (+ 3 degrees: the normal the library makes them tangent with is its own stencil's).
void expect_ribbon_alignment(const FlowRun& r, const bark::BarkResult& b, const bark::BarkParams& p,
                             const char* name) {
    const double max_twist = p.max_twist_deg, seg_len = p.ribbon_segment * p.sample_spacing * r.res.stats.scale;
    double worst = 0, sum = 0;
    size_t segs = 0;
    for (const auto& f : b.features) {
        if (f.type != bark::BarkType::ribbon) continue;
        ASSERT_GE(f.node_count, 2u);
        const auto& ps = r.res.trails[f.trail].points;
        for (uint32_t k = f.first_node; k + 1 < f.first_node + f.node_count; ++k) {
            const V3 p0{b.nodes[3 * k], b.nodes[3 * k + 1], b.nodes[3 * k + 2]};
            const V3 p1{b.nodes[3 * k + 3], b.nodes[3 * k + 4], b.nodes[3 * k + 5]};
            EXPECT_LT(std::fabs(r.distance(p0)), 2e-3 * r.res.stats.scale) << name << ": node off the surface";
            // the growth axis there: the trail's chord over the segment's arc-length interval
            const double v = ps[f.point].v + (double(k - f.first_node) - f.centre_node) * seg_len;
            auto at = [&](double w) {  // the trail at arc length w, linear between its points
                size_t j = 0;
                while (j < ps.size() && ps[j].v < w) ++j;
                if (j == 0) return V3{ps[0].x, ps[0].y, ps[0].z};
                if (j == ps.size()) return V3{ps.back().x, ps.back().y, ps.back().z};
                const double t = ps[j].v > ps[j - 1].v ? (w - ps[j - 1].v) / (ps[j].v - ps[j - 1].v) : 1;
                return V3{ps[j - 1].x + t * (ps[j].x - ps[j - 1].x), ps[j - 1].y + t * (ps[j].y - ps[j - 1].y),
                          ps[j - 1].z + t * (ps[j].z - ps[j - 1].z)};
            };
            V3 n, n0, n1;
            r.distance(p0, &n0);
            r.distance(p1, &n1);
            n = {n0[0] + n1[0], n0[1] + n1[1], n0[2] + n1[2]};
            const double nl = len(n);
            n = {n[0] / nl, n[1] / nl, n[2] / nl};
            auto tang = [&](V3 a) {
                const double an = dot(a, n);
                a = {a[0] - an * n[0], a[1] - an * n[1], a[2] - an * n[2]};
                const double l = len(a);
                return V3{a[0] / l, a[1] / l, a[2] / l};
            };
            const V3 axis = tang(sub(at(v + seg_len), at(v)));
            const V3 seg = tang(sub(p1, p0));
            const double ang = std::acos(std::min(1.0, std::fabs(dot(axis, seg)))) * 180 / M_PI;
            worst = std::max(worst, ang);
            sum += ang;
            ++segs;
        }
    }
    std::printf("  %s: %zu ribbon segments, angle to the growth axis mean %.2f worst %.2f deg (twist bound %.1f)\n",
                name, segs, segs ? sum / segs : 0.0, worst, max_twist);
    EXPECT_GT(segs, 0u);
    EXPECT_LE(worst, max_twist + 3) << name;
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

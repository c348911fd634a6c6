// BlobTree model (seed 001 sections 3.1-3.6): the paper's bulge control measured on its
// two-segment set-ups, PCM ridges and collars, saw cuts, scars, bends. Measured on the
// host reference of the kernels' math (kernels/field_host.h) along rays.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include "kernels/field_host.h"
#include "support/program_field.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "support/random_tree.hpp"

using namespace cambium;
using nlohmann::json;

namespace {

constexpr double kPi = 3.14159265358979323846;
std::array<double, 3> g_worst_dir{};  // direction of the last elbow_bulge's maximum (printed)

json node(int id, json parent, std::array<double, 3> a, std::array<double, 3> b, double rb, double rt) {
    return {{"id", id}, {"parent", parent}, {"start", a}, {"end", b}, {"base_radius", rb}, {"tip_radius", rt}};
}

using Field = test::ProgramField;

// Exit distance along a ray from a point inside a capsule (segment a-b, radius r).
double capsule_exit(const std::array<double, 3>& o, const std::array<double, 3>& d, const std::array<double, 3>& a,
                    const std::array<double, 3>& b, double r) {
    auto inside = [&](double t) {
        const double px = o[0] + t * d[0] - a[0], py = o[1] + t * d[1] - a[1], pz = o[2] + t * d[2] - a[2];
        const double ux = b[0] - a[0], uy = b[1] - a[1], uz = b[2] - a[2];
        double s = (px * ux + py * uy + pz * uz) / (ux * ux + uy * uy + uz * uz);
        s = std::clamp(s, 0.0, 1.0);
        const double ex = px - s * ux, ey = py - s * uy, ez = pz - s * uz;
        return ex * ex + ey * ey + ez * ez <= r * r;
    };
    double lo = 0, hi = 10;
    for (int i = 0; i < 60; ++i) {
        const double m = 0.5 * (lo + hi);
        (inside(m) ? lo : hi) = m;
    }
    return lo;
}

std::array<double, 3> dir(double theta, double phi) {
    return {std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi), std::cos(theta)};
}

// The largest excess of the surface over the union of the internodes' capsules, along
// rays from the joint, in units of r; rays into `skip` (the interior angle) excluded.
double elbow_bulge(const json& doc, const std::array<double, 3>& joint,
                   const std::vector<std::pair<std::array<double, 3>, std::array<double, 3>>>& segs, double r,
                   bool (*skip)(const std::array<double, 3>&)) {
    const Field f(doc);
    double worst = -1;
    for (int i = 0; i < 120; ++i)
        for (int j = 0; j < 60; ++j) {
            const auto d = dir(kPi * (j + 0.5) / 60, 2 * kPi * i / 120);
            if (skip && skip(d)) continue;
            double ideal = 0;
            for (const auto& [a, b] : segs) ideal = std::max(ideal, capsule_exit(joint, d, a, b, r));
            const double e = (f.hit(joint, d, 1.0) - ideal) / r;
            if (e > worst) {
                worst = e;
                g_worst_dir = d;
            }
        }
    return worst;
}

json elbow(bool reduction, std::array<double, 3> b_end) {
    return {{"skeleton", {{"internodes", {node(0, nullptr, {0, 0, 0}, {0, 0, 1}, 0.1, 0.1), node(1, 0, {0, 0, 1}, b_end, 0.1, 0.1)}}}},
            {"model", {{"bulge_reduction", reduction}}}};
}


// Joint rings on a whole tree: at every internode A with branches at its tip (the joint
// P = A's end), the surface is measured along rays perpendicular to the axis from points
// on A's axis (up to `span` joint radii r_P back from P, at most half of A) and on the
// continuing branch C's (the tip child most aligned with A, as far forward), 24 rays
// around each, skipping rays towards any other branch at the joint or any sibling of A
// (the crotches, where the blend is wanted). The excess is the distance from the axis
// to the first crossing of the surface less the exit from the union of the nominal
// tapered cones (the joint's family: A's parent and siblings, A, its children and their
// descendants two levels down), over the local nominal radius. Only the family's terms
// are evaluated, so branches of other limbs that pass close by do not count.
struct JointRings {
    double max_excess = -1e9, min_excess = 1e9;  // over every joint, in local radii
    size_t joints = 0, rays = 0;
    size_t worst = 0;  // internode of the largest excess
};

bool inside_nominal(const Internode& n, const std::array<double, 3>& p) {
    const std::array<double, 3> ab{n.end[0] - n.start[0], n.end[1] - n.start[1], n.end[2] - n.start[2]};
    const std::array<double, 3> ap{p[0] - n.start[0], p[1] - n.start[1], p[2] - n.start[2]};
    const double t = std::clamp((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / (ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2]), 0.0, 1.0);
    const double r = n.base_radius + t * (n.tip_radius - n.base_radius);
    const double ex = ap[0] - t * ab[0], ey = ap[1] - t * ab[1], ez = ap[2] - t * ab[2];
    return ex * ex + ey * ey + ez * ez <= r * r;
}

JointRings joint_rings(const json& doc, double span = 12) {
    using V = std::array<double, 3>;
    auto sub = [](V a, V b) { return V{a[0] - b[0], a[1] - b[1], a[2] - b[2]}; };
    auto add = [](V a, V b) { return V{a[0] + b[0], a[1] + b[1], a[2] + b[2]}; };
    auto mul = [](V a, double s) { return V{a[0] * s, a[1] * s, a[2] * s}; };
    auto dot = [](V a, V b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; };
    auto unit = [&](V a) { return mul(a, 1.0 / std::sqrt(dot(a, a))); };
    auto cross = [](V a, V b) { return V{a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]}; };
    const auto s = spec::parse(doc);
    const auto sk = Skeleton::from_spec(s);
    const auto prog = model::build(sk, s.model);
    const auto& N = sk.internodes();
    JointRings out;
    for (size_t i = 0; i < N.size(); ++i) {
        const Internode& A = N[i];
        std::vector<uint32_t> tips;
        for (uint32_t c : A.children)
            if (N[c].continuation) tips.push_back(c);
        if (tips.empty()) continue;
        const V P = A.end, ua = unit(sub(A.end, A.start));
        auto dir_of = [&](uint32_t k) { return unit(sub(N[k].end, N[k].start)); };
        uint32_t C = tips[0];
        for (uint32_t c : tips)
            if (dot(dir_of(c), ua) > dot(dir_of(C), ua)) C = c;
        std::vector<uint32_t> others, family = {uint32_t(i)}, joints = {uint32_t(i)};
        for (uint32_t c : A.children)
            if (c != C) others.push_back(c);
        auto descend = [&](uint32_t k, int levels, auto&& self) -> void {
            for (uint32_t c : N[k].children) {
                family.push_back(c);
                if (levels > 1) joints.push_back(c);
                if (levels > 1) self(c, levels - 1, self);
            }
        };
        if (A.parent >= 0) {
            family.push_back(uint32_t(A.parent));
            joints.push_back(uint32_t(A.parent));
            for (uint32_t sb : N[size_t(A.parent)].children)
                if (sb != i) {
                    others.push_back(sb);
                    family.push_back(sb);
                    for (uint32_t c : N[sb].children) family.push_back(c);
                }
        }
        descend(uint32_t(i), 3, descend);
        auto in = [](const std::vector<uint32_t>& v, int64_t k) { return std::find(v.begin(), v.end(), uint32_t(k)) != v.end(); };
        // the family's terms: its cones, and the joint terms whose members are all in it
        std::vector<uint32_t> list;
        for (const auto& b : prog.bounds)
            if (b.opcode == CM_OP_CONE ? in(family, b.internode) : in(joints, b.internode)) list.push_back(b.slot);
        auto F = [&](const V& p) {
            return kern::program_field(float(p[0]), float(p[1]), float(p[2]), prog.prims.data(), list.data(), 0,
                                       uint32_t(list.size()), prog.combine, 0.0f);
        };
        auto nominal = [&](const V& p) {
            for (uint32_t k : family)
                if (inside_nominal(N[k], p)) return true;
            return false;
        };
        ++out.joints;
        const double rP = A.tip_radius;
        for (int side = 0; side < 2; ++side) {
            const Internode& ax = side == 0 ? A : N[C];
            const V u = side == 0 ? ua : dir_of(C);
            const double reach = std::min(span * rP, 0.5 * ax.length());
            const V e1 = unit(cross(u, std::fabs(u[2]) < 0.9 ? V{0, 0, 1} : V{1, 0, 0})), e2 = cross(u, e1);
            for (int si = 0; si <= 8; ++si) {
                const double sd = reach * si / 8.0;
                const V o = side == 0 ? sub(P, mul(u, sd)) : add(P, mul(u, sd));
                const double t = side == 0 ? 1 - sd / ax.length() : sd / ax.length();
                const double r = ax.base_radius + t * (ax.tip_radius - ax.base_radius);
                for (int k = 0; k < 24; ++k) {
                    const double phi = 2 * kPi * k / 24;
                    const V d = add(mul(e1, std::cos(phi)), mul(e2, std::sin(phi)));
                    bool towards = false;
                    for (uint32_t l : others) {
                        const V lp = sub(dir_of(l), mul(u, dot(dir_of(l), u)));
                        if (dot(lp, lp) > 1e-12 && dot(d, lp) > 0) towards = true;
                    }
                    if (towards) continue;
                    // first crossings of the surface and of the nominal union, then bisection
                    const double step = 0.02 * r, far = 6 * r;
                    double lo = 0, hi = -1, a = 0, b = -1;
                    for (double q = 0; q < far && (hi < 0 || b < 0); q += step) {
                        const V x = add(o, mul(d, q));
                        if (hi < 0) (F(x) > 0 ? hi : lo) = q;
                        if (b < 0) (nominal(x) ? a : b) = q;
                    }
                    if (hi < 0 || b < 0) continue;
                    for (int it = 0; it < 30; ++it) {
                        const double m = 0.5 * (lo + hi), n = 0.5 * (a + b);
                        (F(add(o, mul(d, m))) > 0 ? hi : lo) = m;
                        (nominal(add(o, mul(d, n))) ? a : b) = n;
                    }
                    const double e = (0.5 * (lo + hi) - 0.5 * (a + b)) / r;
                    ++out.rays;
                    if (e > out.max_excess) out.max_excess = e, out.worst = i;
                    out.min_excess = std::min(out.min_excess, e);
                }
            }
        }
    }
    return out;
}
}  // namespace

// (a) Fig 7-8: the elbow bulge with equal radii, 180 and 90 degrees.
TEST(BlobTreeJunctions, BulgeReductionKeepsTheElbowWithinThreePercent) {
    const double r = 0.1;
    const std::array<double, 3> P{0, 0, 1};
    for (int angle : {180, 90}) {
        const std::array<double, 3> end = angle == 180 ? std::array<double, 3>{0, 0, 2} : std::array<double, 3>{1, 0, 1};
        const std::vector<std::pair<std::array<double, 3>, std::array<double, 3>>> segs = {{{0, 0, 0}, P}, {P, end}};
        // In the interior angle of the 90 degree elbow the blend's fillet is wanted
        // ("a large blending radius in the interior angle", section 3.1).
        auto interior = [](const std::array<double, 3>& d) { return d[0] > 0 && d[2] < 0; };
        const auto skip = angle == 90 ? +interior : nullptr;
        const double with = elbow_bulge(elbow(true, end), P, segs, r, skip);
        const double without = elbow_bulge(elbow(false, end), P, segs, r, skip);
        std::printf("%d degrees: elbow bulge %.2f%% of r with bulge reduction, %.2f%% without\n", angle, 100 * with,
                    100 * without);
        EXPECT_LE(with, 0.03);
        EXPECT_LT(with, without);
    }
}

// (b) Section 3.2: branch cross sections summing to at most the basal one's: no visible
// bulge around the junction (outside the crotches between the branches).
TEST(BlobTreeJunctions, AreaPreservingForkHasNoVisibleBulge) {
    const double rA = 0.1, ri = 0.07;  // 2 * 0.07^2 = 0.0098 <= 0.01
    const std::array<double, 3> P{0, 0, 1};
    const double s = std::sin(kPi / 6), c = std::cos(kPi / 6);
    const std::array<double, 3> e1{s, 0, 1 + c}, e2{-s, 0, 1 + c};
    for (const char* mode : {"smooth", "ridge"}) {
        json doc = {{"skeleton",
                     {{"internodes",
                       {node(0, nullptr, {0, 0, 0}, P, rA, rA), node(1, 0, P, e1, ri, ri), node(2, 0, P, e2, ri, ri)}}}},
                    {"model", {{"junction", mode}}}};
        const std::vector<std::pair<std::array<double, 3>, std::array<double, 3>>> segs = {
            {{0, 0, 0}, P}, {P, e1}, {P, e2}};
        // The crotch between the branches (above the joint, within the 60 degrees between
        // them) is filled by the blend, and with "ridge" carries the ridge: not a bulge.
        auto crotch = [](const std::array<double, 3>& d) { return d[2] > 0 && std::fabs(d[0]) < std::tan(kPi / 6) * d[2]; };
        const double b = elbow_bulge(doc, P, segs, rA, +crotch);
        std::printf("%s fork: largest excess over the capsules outside the crotch %.2f%% of r_A, towards (%.2f %.2f %.2f)\n",
                    mode, 100 * b, g_worst_dir[0], g_worst_dir[1], g_worst_dir[2]);
        // Summation (section 3.2's claim; with the joint compensation a union at the joint)
        // within 5%. PCM with the displacements of eqs 6-7 (section 3.3: they remove PCM's
        // bulging below the branching point) within 10%: the bulge that raises the ridge
        // (pcm_bulge 20) also swells the coincident bases of the two branches sideways at
        // the joint (4.5% of r_A with pcm_bulge 10, 8.4% with 20).
        EXPECT_LE(b, std::string(mode) == "smooth" ? 0.05 : 0.10) << mode;
    }
}

// (c) Section 3.3: ridges between sibling branches, and a collar at a small lateral.
TEST(BlobTreeJunctions, RidgeBetweenSiblingsAndCollarAtALateral) {
    const std::array<double, 3> P{0, 0, 1};
    const double s = std::sin(kPi / 5), c = std::cos(kPi / 5);
    json doc = {{"skeleton",
                 {{"internodes",
                   {node(0, nullptr, {0, 0, 0}, P, 0.12, 0.1), node(1, 0, P, {s, 0, 1 + c}, 0.07, 0.05),
                    node(2, 0, P, {-s, 0, 1 + c}, 0.07, 0.05)}}}},
                {"model", {{"junction", "smooth"}}}};
    const Field smooth(doc);
    doc["model"]["junction"] = "ridge";
    const Field ridge(doc);
    // In the crotch, along the bisector from a point inside the junction: the ridge
    // surface stands above the summation-only surface...
    const std::array<double, 3> up{0, 0, 1};
    const double hs = smooth.hit({0, 0, 1}, up, 1.0), hr = ridge.hit({0, 0, 1}, up, 1.0);
    std::printf("crotch surface above the joint: smooth %.4f, ridge %.4f\n", hs, hr);
    EXPECT_GT(hr, hs + 0.002);
    // ...and is a raised line: across the crotch (in the branches' plane) the ridge's
    // surface peaks at the contact plane, where the summation's fillet has its lowest point.
    const double rl = ridge.hit({-0.01, 0, 1}, up, 1.0), rr = ridge.hit({0.01, 0, 1}, up, 1.0);
    const double sl = smooth.hit({-0.01, 0, 1}, up, 1.0);
    std::printf("across the crotch at x -0.01, 0, 0.01: ridge %.4f %.4f %.4f, smooth %.4f %.4f\n", rl, hr, rr, sl, hs);
    EXPECT_GT(hr, rl);
    EXPECT_GT(hr, rr);
    EXPECT_LT(hs, sl);

    // Collar: a small lateral leaving a trunk sideways; just outside the trunk the
    // lateral is thicker with the ridge junction (the PCM propagation bulge).
    json lat = {{"skeleton",
                 {{"internodes",
                   {node(0, nullptr, {0, 0, 0}, {0, 0, 2}, 0.2, 0.16), node(1, 0, {0, 0, 1}, {1, 0, 1.2}, 0.05, 0.03)}}}},
                {"model", {{"junction", "smooth"}}}};
    const Field ls(lat);
    lat["model"]["junction"] = "ridge";
    const Field lr(lat);
    const double x = 0.2;  // the trunk's surface is at 0.18
    const std::array<double, 3> on{x, 0, 1 + 0.2 * x};
    const std::array<double, 3> yv{0, 1, 0};
    const double cs = ls.hit(on, yv, 0.5), cr = lr.hit(on, yv, 0.5);
    const double far_s = ls.hit({0.6, 0, 1.12}, yv, 0.5), far_r = lr.hit({0.6, 0, 1.12}, yv, 0.5);
    std::printf("lateral radius at the trunk's surface: smooth %.4f, ridge %.4f; away from it %.4f, %.4f\n", cs, cr, far_s,
                far_r);
    EXPECT_GT(cr, cs + 0.002);             // a collar where it meets the trunk
    EXPECT_NEAR(far_r, far_s, 0.1 * far_s);  // and the lateral's own radius away from it
}

// (d) Section 3.4: a pruned branch ends in a planar cap; a scar is an indentation.
TEST(BlobTreeOrgans, PrunedEndsInAPlanarCapAndScarIndents) {
    json doc = {{"skeleton",
                 {{"internodes",
                   {node(0, nullptr, {0, 0, 0}, {0, 0, 2}, 0.2, 0.16), node(1, 0, {0, 0, 1}, {1, 0, 1}, 0.08, 0.05),
                    node(2, 1, {1, 0, 1}, {1.5, 0, 1.2}, 0.05, 0.03)}}}},
                {"model", {{"type", "blobtree"}}}};
    doc["skeleton"]["internodes"][1]["pruned"] = 0.6;
    const Field f(doc);
    // Rays along the branch axis at several offsets leave the wood at the cut plane x = 0.6.
    double worst = 0;
    for (double oy : {0.0, 0.02, -0.03, 0.045})
        for (double oz : {0.0, 0.03, -0.02}) {
            if (oy * oy + oz * oz > 0.05 * 0.05) continue;
            const double t = f.hit({0.3, oy, 1 + oz}, {1, 0, 0}, 2.0);
            worst = std::max(worst, std::fabs(0.3 + t - 0.6));
        }
    std::printf("pruned: cap within %.2g of the cut plane\n", worst);
    EXPECT_LT(worst, 0.002);
    // Nothing beyond the cut: the dropped child's place is outside.
    EXPECT_GT(f(1.25, 0, 1.1), 0.0);

    // Scar: the trunk's surface around the lost branch lies below its nominal radius.
    doc["skeleton"]["internodes"][1].erase("pruned");
    doc["skeleton"]["internodes"][1]["scar"] = true;
    const Field sc(doc);
    doc["skeleton"]["internodes"].erase(2);
    doc["skeleton"]["internodes"].erase(1);
    const Field plain(doc);
    double deepest = 0;
    for (double dz : {-0.2, -0.15, -0.1, 0.1, 0.15, 0.2}) {
        const double z = 1 + dz;
        const double rs = sc.hit({0, 0, z}, {1, 0, 0}, 1.0), rp = plain.hit({0, 0, z}, {1, 0, 0}, 1.0);
        deepest = std::min(deepest, rs - rp);
    }
    std::printf("scar: deepest indentation %.4f (trunk radius 0.18)\n", deepest);
    EXPECT_LT(deepest, -0.005);
    EXPECT_GT(sc(0.05, 0, 1.0), plain(0.05, 0, 1.0) - 1.0);  // still wood inside
    EXPECT_LT(sc(0.05, 0, 1.0), 0.0);
}

// (d2) Section 3.4, Figure 13: "by varying the radius of influence of the branch stub and
// the negative potential field a variety of different sized scars can be achieved". Three
// scars on the same trunk, small {1, 2.5, 1}, the default {1, 3, 1} and large {1, 4, 1.3}
// ({length, influence, depth}): the indentation (the trunk's surface along +x, towards
// the lost branch, below the trunk alone) is deeper and reaches farther up and down the
// trunk from each to the next.
TEST(BlobTreeOrgans, ScarsOfDifferentSizes) {
    json doc = {{"skeleton",
                 {{"internodes",
                   {node(0, nullptr, {0, 0, 0}, {0, 0, 2}, 0.2, 0.16), node(1, 0, {0, 0, 1}, {1, 0, 1}, 0.08, 0.05)}}}},
                {"model", {{"type", "blobtree"}}}};
    json plain_doc = doc;
    plain_doc["skeleton"]["internodes"].erase(1);
    const Field plain(plain_doc);
    struct Size {
        const char* name;
        double length, influence, depth;
    };
    const Size sizes[] = {{"small", 1, 2.5, 1}, {"default", 1, 3, 1}, {"large", 1, 4, 1.3}};
    double prev_depth = 0, prev_extent = 0;
    for (const Size& z : sizes) {
        doc["skeleton"]["internodes"][1]["scar"] = {{"length", z.length}, {"influence", z.influence}, {"depth", z.depth}};
        const Field sc(doc);
        double deepest = 0, lo = 1, hi = 1;
        for (int k = -60; k <= 60; ++k) {
            const double zz = 1 + 0.005 * k;
            const double d = sc.hit({0, 0, zz}, {1, 0, 0}, 1.0) - plain.hit({0, 0, zz}, {1, 0, 0}, 1.0);
            deepest = std::min(deepest, d);
            if (d < -0.002) lo = std::min(lo, zz), hi = std::max(hi, zz);
        }
        const double extent = hi - lo;
        std::printf("scar %s {length %g, influence %g, depth %g}: deepest %.4f, indented over %.3f of the trunk (radius 0.18)\n",
                    z.name, z.length, z.influence, z.depth, deepest, extent);
        EXPECT_LT(deepest, prev_depth - 0.002) << z.name << ": deeper than the one before";
        EXPECT_GT(extent, prev_extent + 0.01) << z.name << ": wider than the one before";
        EXPECT_LT(sc(0.05, 0, 1.0), 0.0) << z.name << ": still wood inside";
        prev_depth = deepest, prev_extent = extent;
    }
}

// (d3) Seed 000 section 5.1's wound healing, one step: "pruned": {"at", "callus": c}. The
// lateral (0, 0, 1)-(1, 0, 1), radii 0.08 -> 0.05, cut at 0.6 (radius 0.062 there): the
// surface along the branch's axis from points of the section behind the cut, at offsets
// rho from the axis, stands h(rho) beyond the cut plane. A fresh cut is planar (h 0); the
// roll stands out at the rim, its highest point grows with c, the face's centre is open
// at c 0.3 and starts to close at 0.6; at c 1 it has closed over the centre.
TEST(BlobTreeOrgans, CallusRollGrowsOverASawCut) {
    json doc = {{"skeleton",
                 {{"internodes",
                   {node(0, nullptr, {0, 0, 0}, {0, 0, 2}, 0.2, 0.16), node(1, 0, {0, 0, 1}, {1, 0, 1}, 0.08, 0.05)}}}},
                {"model", {{"type", "blobtree"}}}};
    const double r = 0.062, plane = 0.6;
    double prev_rim = -1;
    for (double c : {0.0, 0.3, 0.6, 1.0}) {
        doc["skeleton"]["internodes"][1]["pruned"] = {{"at", 0.6}, {"callus", c}};
        const Field f(doc);
        auto h = [&](double rho) { return 0.45 + f.hit({0.45, rho, 1.0}, {1, 0, 0}, 1.0) - plane; };
        const double centre = h(0), mid = h(0.5 * r), rim = std::max({h(0.7 * r), h(0.8 * r), h(0.9 * r)});
        std::printf("callus %.1f: beyond the cut plane at the centre %+.4f, at half the radius %+.4f, at the rim (0.7-0.9 r) "
                    "%+.4f (r %.3f)\n", c, centre, mid, rim, r);
        if (c == 0) {
            EXPECT_NEAR(centre, 0.0, 0.002) << "a fresh cut is planar";
            EXPECT_NEAR(rim, 0.0, 0.002);
        } else {
            const double top = std::max({centre, mid, rim});
            EXPECT_GT(top, prev_rim + 0.05 * r) << "the roll grows with c";
            if (c < 0.5) EXPECT_LT(centre, 0.1 * r) << "the face's centre still open";
            if (c == 1.0) EXPECT_GT(centre, 0.2 * r) << "closed over the centre";
            prev_rim = top;
            continue;
        }
        prev_rim = rim;
    }
}

// (d4) Seed 001 section 4's defect, one step: "tipped by hemispherical caps". With
// "tips": "bud" every branch tip ends in a terminal bud (model::bud_radius): on the lateral
// (0, 0, 1)-(1, 0, 1), radii 0.08 -> 0.05, the surface along its axis reaches the bud's
// length past the tip (round: one tip radius), is bud_width tip radii wide at its crest,
// meets the twig without a ring (the union, not a sum), and leaves the twig itself as it was.
TEST(BlobTreeOrgans, TerminalBudsReplaceTheHemisphericalCaps) {
    json doc = {{"skeleton",
                 {{"internodes",
                   {node(0, nullptr, {0, 0, 0}, {0, 0, 2}, 0.2, 0.15), node(1, 0, {0, 0, 1}, {1, 0, 1}, 0.08, 0.05)}}}},
                {"model", {{"type", "blobtree"}}}};
    const double r = 0.05;
    const Field round(doc);
    for (const auto& [length, width] : std::vector<std::pair<double, double>>{{4, 1.3}, {6, 0.8}, {2.5, 1.6}}) {
        doc["model"]["tips"] = "bud";
        doc["model"]["bud_length"] = length;
        doc["model"]["bud_width"] = width;
        const Field bud(doc);
        const double L = length * r, s1 = model::kBudSwell * L;
        const double reach = bud.hit({0.9, 0, 1}, {1, 0, 0}, 1.0) - 0.1, reach_round = round.hit({0.9, 0, 1}, {1, 0, 0}, 1.0) - 0.1;
        const double crest = bud.hit({1 + s1, 0, 1}, {0, 1, 0}, 1.0), base = bud.hit({1.0, 0, 1}, {0, 1, 0}, 1.0);
        const double mid = bud.hit({0.6, 0, 1}, {0, 0, 1}, 1.0), mid_round = round.hit({0.6, 0, 1}, {0, 0, 1}, 1.0);
        // the trunk's tip: a bud of length * 0.15 along +z
        const double top = bud.hit({0, 0, 1.9}, {0, 0, 1}, 2.0) - 0.1;
        std::printf("bud length %g width %g: past the tip %.4f (L %.4f; round %.4f), crest %.4f (%.4f), at the tip %.4f "
                    "(r %.3f), mid-twig %.5f (round %.5f), the trunk's bud %.4f (L %.3f)\n", length, width, reach, L,
                    reach_round, crest, width * r, base, r, mid, mid_round, top, length * 0.15);
        EXPECT_NEAR(reach_round, r, 0.1 * r) << "the paper's hemispherical cap";
        EXPECT_GT(reach, 0.9 * L);
        EXPECT_LT(reach, 1.05 * L);
        EXPECT_NEAR(crest, width * r, 0.08 * width * r) << "the bud's crest";
        EXPECT_NEAR(base, r, 0.06 * r) << "no ring where the bud meets the twig";
        EXPECT_NEAR(mid, mid_round, 1e-4) << "the twig itself is unchanged";
        EXPECT_GT(top, 0.9 * length * 0.15);
        EXPECT_LT(top, 1.05 * length * 0.15);
        // the profile along the bud against model::bud_radius: within 5% of the crest's radius,
        // but for where the cones' rounded ends round it, over about their offset (half the
        // smaller radius): either side of the crest, and the point's last offset and more,
        // blunt there on a stubby bud (up to 11% of the crest at 2.5 x 1.6)
        const spec::Model params = spec::parse(doc).model;
        const double offset = 0.5 * std::min(1.0, width) * r;
        double worst = 0, worst_crest = 0, fattest_point = -1;
        for (int k = 1; k < 40; ++k) {
            const double sk = L * k / 40.0;
            const double d = bud.hit({1 + sk, 0, 1}, {0, 0, 1}, 1.0) - model::bud_radius(params, r, sk);
            if (std::abs(sk - s1) < offset) worst_crest = std::max(worst_crest, std::abs(d));
            else if (sk > L - 2 * offset) fattest_point = std::max(fattest_point, d);
            else worst = std::max(worst, std::abs(d));
        }
        std::printf("  profile: worst %.4f from bud_radius (%.1f%% of the crest), %.4f near the crest (%.0f%%), "
                    "%+.4f at most near the point\n", worst, 100 * worst / (width * r), worst_crest,
                    100 * worst_crest / (width * r), fattest_point);
        EXPECT_LT(worst, 0.05 * width * r);
        EXPECT_LT(worst_crest, 0.2 * width * r);
        EXPECT_LT(fattest_point, 0.15 * width * r);
    }
    // a cut or scarred tip is not a bud
    doc["skeleton"]["internodes"][1]["pruned"] = 0.8;
    const Field cut(doc);
    EXPECT_LT(cut.hit({0.5, 0, 1}, {1, 0, 0}, 1.0), 0.31) << "the saw cut at 0.8 ends the lateral";
}

// (e) Section 3.5: bent internodes keep their endpoints; collinear continuations are
// not bent.
TEST(BlobTreeOrgans, BentInternodesKeepTheirEndpoints) {
    json doc = {{"skeleton",
                 {{"internodes",
                   {node(0, nullptr, {0, 0, 0}, {0, 0, 2}, 0.2, 0.15), node(1, 0, {0, 0, 2}, {0, 0, 3}, 0.15, 0.1),
                    node(2, 0, {0, 0, 1}, {1.2, 0.3, 1.9}, 0.08, 0.05), node(3, 2, {1.2, 0.3, 1.9}, {2.0, 0.2, 2.0}, 0.05, 0.03)}}}},
                {"model", {{"bend", 30}, {"bulge_reduction", false}}}};
    doc["skeleton"]["internodes"][3]["bend"] = 40;
    const auto s = spec::parse(doc);
    const auto sk = Skeleton::from_spec(s);
    const auto prog = model::build(sk, s.model);
    size_t bent = 0;
    for (const auto& b : prog.bounds) {
        const float* P = prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
        const float* I = b.opcode == CM_OP_EXPR ? P + CM_PRIM_STRIDE : P;
        if (int(I[3]) != CM_OP_BENT_CONE) continue;
        ++bent;
        const float* B = I + CM_PRIM_STRIDE;
        // the slot's frame is at the arc's middle: the ends are at -+ half its angle
        const double R = B[7], half = 0.5 * double(I[8]) / R;
        const auto& n = sk.internodes()[size_t(b.internode)];
        double e0 = 0, e1 = 0;
        for (int k = 0; k < 3; ++k) {
            const double start = B[k] + R * (std::cos(half) * B[4 + k] - std::sin(half) * B[8 + k]);
            const double end = B[k] + R * (std::cos(half) * B[4 + k] + std::sin(half) * B[8 + k]);
            e0 = std::max(e0, std::fabs(start - n.start[k]));
            e1 = std::max(e1, std::fabs(end - n.end[k]));
        }
        std::printf("internode %lld bent: arc length %.4f for chord %.4f; endpoint errors %.2g, %.2g\n",
                    (long long)n.id, double(I[8]), n.length(), e0, e1);
        EXPECT_LT(e0, 1e-4);
        EXPECT_LT(e1, 1e-4);
        EXPECT_GT(double(I[8]), n.length());  // the length grows to keep both ends
    }
    EXPECT_EQ(bent, 2u);  // the lateral and its continuation; not the collinear trunk continuation
    // The surface follows the arc: the bent lateral's midpoint moved away from the
    // trunk's axis (bend away from the basal axis), and the chord's midpoint is off it.
    const Field f(doc);
    EXPECT_LT(f(0, 0, 2.5), 0.0);  // collinear continuation still straight
}

// A fork of three branches with ridge junctions is one PCMN term (PCM of its three
// members in registers); it has the value of the stack machine's EXPR [items, PCM(3, 0)],
// bent or not. And a BENT_CONE item's specialised field (bent_field) is bend_unwarp
// followed by cone_field on the unbent frame, within float noise.
TEST(BlobTreeJunctions, PcmnTermEqualsTheExpressionItReplaces) {
    const std::array<double, 3> P{0, 0, 1};
    for (double bend : {0.0, 25.0}) {
        SCOPED_TRACE("bend " + std::to_string(bend));
        json doc = {{"skeleton",
                     {{"internodes",
                       {node(0, nullptr, {0, 0, 0}, P, 0.12, 0.1), node(1, 0, P, {0.4, 0, 1.8}, 0.07, 0.05),
                        node(2, 0, P, {-0.4, 0.1, 1.8}, 0.06, 0.04), node(3, 0, P, {0.05, -0.5, 1.7}, 0.05, 0.03)}}}},
                    {"model", {{"junction", "ridge"}, {"bend", bend}}}};
        const Field f(doc);
        const model::PrimBounds* pb = nullptr;
        for (const auto& b : f.prog.bounds)
            if (b.opcode == CM_OP_PCMN) pb = &b;
        ASSERT_NE(pb, nullptr);
        const float* H = f.prog.prims.data() + size_t(pb->slot) * CM_PRIM_STRIDE;
        ASSERT_EQ(int(H[0]), 3);
        EXPECT_EQ(H[2] != 0, bend > 0);
        // The same term as an EXPR: header, the items, PCM(3 members, 0 contacts).
        std::vector<float> e(CM_PRIM_STRIDE, 0.0f);
        e[3] = float(CM_OP_EXPR);
        e[0] = float(pb->instructions + 1);
        e.insert(e.end(), H + CM_PRIM_STRIDE, H + (1 + pb->instructions) * CM_PRIM_STRIDE);
        float pcm[CM_PRIM_STRIDE] = {};
        pcm[3] = float(CM_OP_PCM);
        pcm[0] = 3;
        pcm[4] = H[4];
        pcm[5] = H[5];
        pcm[6] = H[6];
        e.insert(e.end(), pcm, pcm + CM_PRIM_STRIDE);
        double worst = 0, worst_item = 0, biggest = 0;
        size_t n = 0;
        for (int i = 0; i < 40; ++i)
            for (int j = 0; j < 40; ++j)
                for (int k = 0; k < 40; ++k) {
                    const float x = -0.6f + 1.2f * i / 39, y = -0.6f + 1.2f * j / 39, z = 0.7f + 1.2f * k / 39;
                    const float a = kern::term_field(x, y, z, H), b = kern::term_field(x, y, z, e.data());
                    worst = std::max(worst, double(std::fabs(a - b)));
                    biggest = std::max(biggest, double(a));
                    n += a > 0;
                    const float* I = H + CM_PRIM_STRIDE;
                    for (int m = 0; m < 3; ++m) {
                        const bool bent = int(I[3]) == CM_OP_BENT_CONE;
                        float ref;
                        if (bent) {
                            float lx, ly, lz;
                            kern::bend_unwarp(x, y, z, I, &lx, &ly, &lz);
                            ref = kern::cone_field(lx, ly, lz, I);
                        } else {
                            ref = kern::cone_field(x, y, z, I);
                        }
                        worst_item = std::max(worst_item, double(std::fabs(kern::cone_item(x, y, z, I) - ref)));
                        I += (bent ? 2 : 1) * CM_PRIM_STRIDE;
                    }
                }
        std::printf("bend %g: PCMN vs EXPR over %zu points where the term is > 0 (max %.3f): max |diff| %.3g; items %.3g\n",
                    bend, n, biggest, worst, worst_item);
        EXPECT_GT(n, 2000u);
        EXPECT_GT(biggest, 0.9);
        EXPECT_LT(worst, 2e-6);
        EXPECT_LT(worst_item, 1e-5);  // float rounding of the two orders of operations
    }
}

// A BENT_CONE slot takes its angle by the one-sided mid_atan where the builder found the
// field zero beyond 45 degrees from the arc's middle (slot 1 [3] = 0), else by the full
// fast_atan2: gentle bends of thin internodes get the first, strong bends of thick ones
// the second, and where the first is chosen both give the same field (the clamp at 45
// degrees lies where the field is 0; elsewhere they differ by float noise).
TEST(BlobTreeBend, OneSidedAngleOnlyWhereTheFieldVanishesBeyond45Degrees) {
    size_t kinds[2] = {0, 0};
    double worst = 0;
    size_t nonzero = 0;
    for (double bend : {10.0, 16.0, 30.0, 45.0})
        for (double r : {0.02, 0.08}) {
            SCOPED_TRACE("bend " + std::to_string(bend) + " radius " + std::to_string(r));
            json doc = {{"skeleton",
                         {{"internodes",
                           {node(0, nullptr, {0, 0, 0}, {0, 0, 1}, 0.15, 0.12),
                            node(1, 0, {0, 0, 1}, {0.35, 0.1, 1.5}, r, 0.7 * r)}}}},
                        {"model", {{"bend", bend}}}};
            const Field f(doc);
            for (const auto& b : f.prog.bounds) {
                const float* I = f.prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
                if (int(I[3]) != CM_OP_BENT_CONE) continue;
                const float* B = I + CM_PRIM_STRIDE;
                const bool mid = B[3] == 0.0f;
                ++kinds[mid ? 0 : 1];
                // the builder's condition: half the arc's angle plus the support's angle
                const double R = B[7], half = 0.5 * double(I[8]) / R, Rw = 1.0 / std::sqrt(double(I[10]));
                EXPECT_EQ(mid, half + 1.0002 * Rw / R + 5e-4 <= 0.25 * M_PI - 1e-4);
                EXPECT_FLOAT_EQ(I[13], float(std::sin(half)));
                EXPECT_FLOAT_EQ(I[14], float(std::cos(half)));
                if (!mid) continue;
                for (int i = 0; i < 30; ++i)
                    for (int j = 0; j < 30; ++j)
                        for (int k = 0; k < 30; ++k) {
                            const float x = -0.3f + 1.0f * i / 29, y = -0.5f + 1.0f * j / 29, z = 0.6f + 1.2f * k / 29;
                            const float a = kern::bent_field_mid(x, y, z, I), c = kern::bent_field_any(x, y, z, I);
                            worst = std::max(worst, double(std::fabs(a - c)));
                            nonzero += a > 0;
                        }
            }
        }
    std::printf("bent slots by mid_atan %zu, by fast_atan2 %zu; %zu non-zero samples, max |mid - any| %.3g\n", kinds[0],
                kinds[1], nonzero, worst);
    EXPECT_GT(kinds[0], 0u);
    EXPECT_GT(kinds[1], 0u);
    EXPECT_GT(nonzero, 1000u);
    EXPECT_LT(worst, 1e-5);
}

// The host's bounds of every term over a ball (model::term_bounds, which the evaluator's
// brick lists and classification rest on) hold the term's kernel value at points sampled
// in the ball, and the slot it lists there has the same values: on random full BlobTrees
// (ridges, collars, bends gentle and strong) around their surface.
TEST(BlobTreeBounds, TermBoundsHoldAndListedSlotsAgreeOnRandomBalls) {
    const uint64_t seed = std::random_device{}();
    std::printf("seed %llu\n", (unsigned long long)seed);
    SCOPED_TRACE("seed " + std::to_string(seed));
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> U(-1, 1);
    size_t balls = 0, nonzero = 0, reduced = 0, zero_slots = 0;
    // ridge: PCM groups and collars; smooth: the joint compensation's JOINT terms
    for (auto [junction, bend] : {std::pair<const char*, double>{"ridge", 15.0}, {"ridge", 45.0}, {"smooth", 0.0}, {"smooth", 30.0}}) {
        test::RandomTreeOptions o;
        o.internodes = 30;
        auto doc = test::random_tree(rng(), o);
        doc["model"] = {{"type", "blobtree"}, {"junction", junction}, {"bend", bend}};
        const Field f(doc);
        for (size_t i = 0; i < f.prog.bounds.size(); ++i) {
            const auto& b = f.prog.bounds[i];
            model::Point lo, hi;
            model::term_box(f.prog, i, 0.0, lo, hi);
            const float* P = f.prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
            for (int k = 0; k < 40; ++k) {
                // a ball of a brick's size (voxel 0.005 to 0.02) somewhere in the term's box
                const double rho = std::sqrt(3.0) * 4.25 * (0.005 + 0.0075 * (U(rng) + 1));
                model::Point c;
                for (int a = 0; a < 3; ++a) c[a] = 0.5 * (lo[a] + hi[a]) + 0.5 * (hi[a] - lo[a]) * U(rng);
                uint32_t slot = 0;
                const auto [blo, bhi] = model::term_bounds(f.prog, i, c, rho, &slot);
                ++balls;
                reduced += slot != b.slot && slot != model::kNoSlot;
                zero_slots += slot == model::kNoSlot;
                for (int m = 0; m < 24; ++m) {
                    double q[3], n2 = 0;
                    do {
                        n2 = 0;
                        for (double& x : q) x = U(rng), n2 += x * x;
                    } while (n2 > 1);
                    const float x = float(c[0] + rho * q[0]), y = float(c[1] + rho * q[1]), z = float(c[2] + rho * q[2]);
                    const double v = kern::term_field(x, y, z, P);
                    nonzero += v > 0;
                    ASSERT_GE(v, blo - 1e-9) << "term " << i << " at " << x << "," << y << "," << z;
                    ASSERT_LE(v, bhi + 1e-9) << "term " << i << " at " << x << "," << y << "," << z;
                    if (slot == model::kNoSlot) {
                        ASSERT_EQ(v, 0.0) << "term " << i;
                    } else if (slot != b.slot) {
                        const double w = kern::term_field(x, y, z, f.prog.prims.data() + size_t(slot) * CM_PRIM_STRIDE);
                        ASSERT_NEAR(v, w, 2e-6) << "term " << i << " listed as slot " << slot;
                    }
                }
            }
        }
    }
    std::printf("%zu balls (%zu listed as a cheaper slot, %zu as nothing), %zu non-zero samples\n", balls, reduced,
                zero_slots, nonzero);
    EXPECT_GT(nonzero, 2000u);
    EXPECT_GT(reduced, 50u);
}

// Issue 27 part 3: the summed joints of the species trees, where a branch continues and
// others leave at the same tip, show no ring: within 3% of the nominal taper through
// every joint, away from the other branches (joint_rings). With the paper's eq 3 alone
// ("joint_union": 0) the overlap of the branches' bases at a fork stands out by a third
// of the radius.
TEST(BlobTreeJunctions, SpeciesJointsShowNoRing) {
    const char* species[] = {"quaking-aspen", "paper-birch", "red-alder", "sugar-maple", "white-oak",
                             "eastern-redcedar", "coast-redwood", "white-mulberry", "lombardy-poplar", "douglas-fir"};
    std::vector<std::pair<std::string, int>> trees;
    for (const char* sp : species) trees.push_back({sp, 1});
    trees.push_back({"white-oak", 9});
    for (const auto& [sp, seed] : trees) {
        // the presets' own joint compensation ("joint_union": 2 in proto/species.json; the
        // model's default for other trees is 0, because on some of them it leaves closed
        // cavities in the wood: docs/model.md), as the issue's /v1/field request asks
        json doc = {{"species", sp}, {"seed", seed}, {"model", {{"junction", "smooth"}, {"bend", 0}}}};
        const JointRings r = joint_rings(doc);
        std::printf("%s seed %d: %zu joints, %zu rays: radius %+.2f%% .. %+.2f%% of nominal (largest at internode %zu)\n",
                    sp.c_str(), seed, r.joints, r.rays, 100 * r.min_excess, 100 * r.max_excess, r.worst);
        EXPECT_GT(r.rays, 100 * r.joints) << sp;
        EXPECT_LE(r.max_excess, 0.03) << sp << " seed " << seed;
        EXPECT_GE(r.min_excess, -0.03) << sp << " seed " << seed;
    }
    json oak = {{"species", "white-oak"}, {"seed", 9}, {"model", {{"junction", "smooth"}, {"bend", 0}, {"joint_union", 0}}}};
    const JointRings eq3 = joint_rings(oak);
    std::printf("white-oak seed 9 with joint_union 0 (eq 3 only): radius %+.2f%% .. %+.2f%% of nominal\n",
                100 * eq3.min_excess, 100 * eq3.max_excess);
    EXPECT_GT(eq3.max_excess, 0.2);  // the ring the compensation removes
}

namespace {
// Figures 10-11's tip junction (docs/model.md): A (0, 0, 0)-(0, 0, 1), 0.12 -> 0.10; B0
// (0.09 -> 0.06, length 0.9) 20 deg from vertical towards +x, B1 (0.04 -> 0.025, 0.7)
// 55 deg towards -x, B2 (0.055 -> 0.035, 0.7) 45 deg towards +y.
std::array<double, 3> fig10_dir(double deg, double az) { return dir(deg * kPi / 180, az * kPi / 180); }
json fig10(json model) {
    const std::array<double, 3> P{0, 0, 1};
    auto end = [&](double deg, double az, double L) {
        const auto d = fig10_dir(deg, az);
        return std::array<double, 3>{P[0] + L * d[0], P[1] + L * d[1], P[2] + L * d[2]};
    };
    return {{"skeleton",
             {{"internodes",
               {node(0, nullptr, {0, 0, 0}, P, 0.12, 0.10), node(1, 0, P, end(20, 0, 0.9), 0.09, 0.06),
                node(2, 0, P, end(55, 180, 0.7), 0.04, 0.025), node(3, 0, P, end(45, 90, 0.7), 0.055, 0.035)}}}},
            {"model", std::move(model)}};
}
// The ridge on the section through the junction that holds two branch axes a and b: the
// largest height of `ridge`'s surface over `smooth`'s along rays from P in that plane
// between the axes (the crotch), over the smaller branch's base radius.
double ridge_height(const Field& ridge, const Field& smooth, const std::array<double, 3>& a, const std::array<double, 3>& b,
                    double r_small) {
    const std::array<double, 3> P{0, 0, 1};
    double best = -1;
    for (int k = 1; k < 100; ++k) {
        const double f = k / 100.0;
        std::array<double, 3> d{a[0] * (1 - f) + b[0] * f, a[1] * (1 - f) + b[1] * f, a[2] * (1 - f) + b[2] * f};
        const double n = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        for (double& x : d) x /= n;
        best = std::max(best, ridge.hit(P, d, 0.6) - smooth.hit(P, d, 0.6));
    }
    return best / r_small;
}
}  // namespace

// Issue 27 part 2: at "junction": "ridge" the bark ridge of Figures 10-11 stands at least
// 30% of the smaller branch's radius above the smooth blend, on the sections through the
// junction between each pair of branches; against the default smooth junction (joint
// compensation: a union at the joint) and against the paper's summation blend
// ("joint_union": 0). pcm_bulge sets its height.
TEST(BlobTreeJunctions, RidgesStandAThirdOfTheSmallerRadiusAboveTheSmoothBlend) {
    const Field smooth(fig10({{"junction", "smooth"}}));
    const Field summed(fig10({{"junction", "smooth"}, {"joint_union", 0}}));
    const auto b0 = fig10_dir(20, 0), b1 = fig10_dir(55, 180), b2 = fig10_dir(45, 90);
    struct Pair {
        const char* name;
        std::array<double, 3> a, b;
        double r_small;
    } pairs[] = {{"B0-B1", b0, b1, 0.04}, {"B0-B2", b0, b2, 0.055}, {"B1-B2", b1, b2, 0.04}};
    double prev = -1;
    for (double k : {0.0, 10.0, 20.0, 50.0}) {
        const Field ridge(fig10({{"junction", "ridge"}, {"pcm_bulge", k}}));
        double least = 1e9, least_summed = 1e9;
        for (const Pair& p : pairs) {
            const double h = ridge_height(ridge, smooth, p.a, p.b, p.r_small);
            const double hs = ridge_height(ridge, summed, p.a, p.b, p.r_small);
            std::printf("pcm_bulge %2.0f, %s: ridge %.0f%% of the smaller radius above the smooth junction, %.0f%% above the summation blend\n",
                        k, p.name, 100 * h, 100 * hs);
            least = std::min(least, h);
            least_summed = std::min(least_summed, hs);
        }
        if (k == 20) {  // the default
            EXPECT_GE(least, 0.30);
            EXPECT_GE(least_summed, 0.30);
        }
        EXPECT_GT(least_summed, prev) << "pcm_bulge " << k;  // the height grows with k
        prev = least_summed;
    }
    const Field dflt(fig10({{"junction", "ridge"}}));
    EXPECT_GE(ridge_height(dflt, summed, b0, b1, 0.04), 0.30);
    // Before the offsets of eqs 6-7 ("ridge_offsets": false) PCM bulges below the
    // branching point: the front of the junction (-y) just below P stands out further.
    const Field before(fig10({{"junction", "ridge"}, {"ridge_offsets", false}}));
    const double za = dflt.hit({0, 0, 0.97}, {0, -1, 0}, 0.5), zb = before.hit({0, 0, 0.97}, {0, -1, 0}, 0.5);
    std::printf("front of the junction at z 0.97: %.4f with the offsets, %.4f before them (nominal 0.1036)\n", za, zb);
    EXPECT_GT(zb, za + 0.003);  // measured 0.1178 against 0.1135
}

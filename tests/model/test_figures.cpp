// Seed 001 figures that had no reproduction before (docs/figures.md): Figure 3 (the model
// as a BlobTree of operators over primitives), Figure 4 (precise contact modelling's
// three regions), Figure 6 (the bulge of two segments with coincident end points) and
// Figure 15 (a poplar with branch bark ridges at its forks). Each test measures the claim
// the doc states under the picture that make_doc_images draws of the same set-up.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "kernels/field_host.h"
#include "support/program_field.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "support/blobtree_listing.hpp"

using namespace cambium;
using nlohmann::json;

namespace {

constexpr double kPi = 3.14159265358979323846;
using V = std::array<double, 3>;

json node(int id, json parent, V a, V b, double rb, double rt) {
    return {{"id", id}, {"parent", parent}, {"start", a}, {"end", b}, {"base_radius", rb}, {"tip_radius", rt}};
}
V dir(double polar_deg, double azimuth_deg) {
    const double p = polar_deg * kPi / 180, a = azimuth_deg * kPi / 180;
    return {std::sin(p) * std::cos(a), std::sin(p) * std::sin(a), std::cos(p)};
}
V add(V a, V b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
V mul(V a, double s) { return {a[0] * s, a[1] * s, a[2] * s}; }
double dot(V a, V b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
V unit(V a) { return mul(a, 1.0 / std::sqrt(dot(a, a))); }

using Field = test::ProgramField;

json read_json(const std::string& path) {
    std::ifstream f(path);
    std::stringstream ss;
    ss << f.rdbuf();
    return json::parse(ss.str());
}

}  // namespace

// Figure 3 ("A model built from the BlobTree"): proto/examples/blobtree-operators.json
// (docs/model.md, make_doc_images --only B) is one sum over the terms of a tree of
// operators: summation-blended cones, a PCM ridge junction (eq 4), a PCM collar (a member
// and its parent as contact), a saw cut (CSG min of a cone and a half-space), a scar (a
// stub summed with a negatively scaled point field) and bends (the warp over a cone).
// The counts are those docs/model.md lists; each operator node is one the builder makes
// only for that feature, so losing a feature changes them.
TEST(SeedFigures, Fig3ModelIsATreeOfOperatorsOverPrimitives) {
    const json doc = read_json(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/blobtree-operators.json");
    const auto s = spec::parse(doc);
    const auto sk = Skeleton::from_spec(s);
    const auto prog = model::build(sk, s.model);
    const test::BlobTreeListing L = test::blobtree_listing(prog);
    for (size_t i = 0; i < L.terms.size(); ++i)
        std::printf("term %zu (internode %d): %s\n", i, prog.bounds[i].internode, L.terms[i].text.c_str());
    for (const auto& [k, v] : L.nodes) std::printf("  %-12s %d\n", k.c_str(), v);
    auto count = [&](const char* k) { return L.nodes.count(k) ? L.nodes.at(k) : 0; };
    EXPECT_EQ(prog.size(), 7u);           // 8 internodes: the fork's two branches share a term
    EXPECT_EQ(count("cone"), 9);          // 8 internodes, the collar's contact (the trunk's cone again)
    EXPECT_EQ(count("point"), 1);         // the scar's negative field
    EXPECT_EQ(count("pcm"), 1);           // the ridge junction at the fork
    EXPECT_EQ(count("pcm-contact"), 1);   // the collar
    EXPECT_EQ(count("min"), 1);           // the saw cut
    EXPECT_EQ(count("halfspace"), 1);
    EXPECT_EQ(count("negative"), 1);      // the scar's field scaled below zero
    EXPECT_EQ(count("sum"), 1);           // stub + negative field
    EXPECT_EQ(count("bend"), 4);          // the fork's branches, the collared lateral, the turned continuation
    // each feature's term belongs to its internode
    for (size_t i = 0; i < prog.size(); ++i) {
        const auto& n = sk.internodes()[size_t(prog.bounds[i].internode)];
        const std::string& t = L.terms[i].text;
        if (n.organ.pruned_at >= 0) {
            EXPECT_EQ(t, "min(cone, halfspace)");
        }
        if (n.organ.scar) {
            EXPECT_EQ(t, "sum(cone, scale -1 (point))");
        }
    }
    // The operators act on the surface: nothing is left beyond the saw cut along the pruned
    // lateral's axis, and the scar leaves a hollow in the trunk where its branch was.
    const Field f(doc);
    for (const auto& n : sk.internodes()) {
        const V u = unit({n.end[0] - n.start[0], n.end[1] - n.start[1], n.end[2] - n.start[2]});
        if (n.organ.pruned_at >= 0) {
            const V cut = add(n.start, mul(u, n.organ.pruned_at * n.length()));
            const double t = f.hit(add(cut, mul(u, -0.1)), u, 1.0);
            std::printf("pruned internode %lld: the wood ends %.4f from the cut plane\n", (long long)n.id, t - 0.1);
            EXPECT_NEAR(t, 0.1, 0.003);
        }
        if (n.organ.scar) {
            json plain = doc;
            auto& in = plain["skeleton"]["internodes"];
            for (size_t k = 0; k < in.size(); ++k)
                if (in[k]["id"] == n.id) in.erase(k);
            const Field g(plain);
            const V h = unit({u[0], u[1], 0});
            const double rs = f.hit(n.start, h, 1.0), rp = g.hit(n.start, h, 1.0);
            std::printf("scarred internode %lld: the trunk towards it %.4f against %.4f without the branch\n", (long long)n.id,
                        rs, rp);
            EXPECT_LT(rs, rp - 0.005);
        }
    }
}

namespace {
// Figure 4's set-up (docs/model.md, make_doc_images --only C): a fork of two equal branches
// B0 (towards +x) and B1 (towards -x), 35 degrees either side of a short stub A, with
// "junction": "ridge". Their PCM term, and the same term with one member (B0) and B1 as
// its contact: the deformed B0, f_0 + chi(f_0) pcm(f_1 - iso), the paper's F + d.
struct Fig4 {
    model::FieldProgram prog;
    std::vector<float> pcm, b0_deformed;  // the PCM2 term; its copy with m = 1
    const float* item0 = nullptr;
    const float* item1 = nullptr;
    double w = 0, k = 0;
    Fig4() {
        const V P{0, 0, 0.3};
        const json doc = {{"skeleton",
                           {{"internodes",
                             {node(0, nullptr, {0, 0, 0}, P, 0.12, 0.1), node(1, 0, P, add(P, mul(dir(35, 0), 0.7)), 0.08, 0.06),
                              node(2, 0, P, add(P, mul(dir(35, 180), 0.7)), 0.08, 0.06)}}}},
                         {"model", {{"junction", "ridge"}}}};
        const auto s = spec::parse(doc);
        prog = model::build(Skeleton::from_spec(s), s.model);
        for (const auto& b : prog.bounds)
            if (b.opcode == CM_OP_PCM2) {
                const float* H = prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
                pcm.assign(H, H + CM_PRIM_STRIDE * (1 + size_t(H[CM_PCM_ITEM_SLOTS])));
            }
        if (pcm.empty()) throw std::runtime_error("Fig4: no PCM2 term");
        b0_deformed = pcm;
        b0_deformed[CM_PCM_M] = 1.0f;
        item0 = pcm.data() + CM_PRIM_STRIDE;
        item1 = pcm.data() + 2 * CM_PRIM_STRIDE;
        w = pcm[CM_PCM_W];
        k = pcm[CM_PCM_K];
    }
    double f0(const V& p) const { return kern::term_field(float(p[0]), float(p[1]), float(p[2]), item0); }
    double f1(const V& p) const { return kern::term_field(float(p[0]), float(p[1]), float(p[2]), item1); }
    double deformed0(const V& p) const { return kern::term_field(float(p[0]), float(p[1]), float(p[2]), b0_deformed.data()); }
    double both(const V& p) const { return kern::term_field(float(p[0]), float(p[1]), float(p[2]), pcm.data()); }
};
}  // namespace

// Figure 4 ("Precise contact modeling"): "in the interpenetration region: d < 0,
// simulating compression and creating a contact surface; in the propagation region: d > 0,
// modeling local expansion due to compression in the interpenetration region; elsewhere:
// d = 0". Measured on the kernels' PCM term over the section through both branch axes
// (y = 0), where B0 is present (f_0 >= iso / 2, presence 1): d = (B0 deformed) - f_0 is
// -(f_1 - iso) inside B1, positive in the band iso - w < f_1 < iso with its largest value
// the bulge pcm_bulge_max(w, k), and exactly 0 beyond; the deformed B0 meets the deformed
// B1 on the contact surface f_0 = f_1, the plane x = 0, where its field is exactly iso.
TEST(SeedFigures, Fig4PcmDeformsByRegion) {
    const Fig4 g;
    size_t inter = 0, prop = 0, beyond = 0, bad = 0;
    double dmax = 0, worst_inter = 0, worst_contact = 0;
    for (int i = 0; i <= 240; ++i)
        for (int j = 0; j <= 240; ++j) {
            const V p{-0.3 + 0.6 * i / 240.0, 0, 0.2 + 0.6 * j / 240.0};
            const double f0 = g.f0(p), f1 = g.f1(p);
            if (f0 < CM_ISO / 2) continue;  // B0's presence below 1
            const double d = g.deformed0(p) - f0;
            if (f1 >= CM_ISO) {
                ++inter;
                // where f_0 - (f_1 - iso) < 0 the term is clamped at 0 (the PCM never goes negative)
                if (g.deformed0(p) > 0) worst_inter = std::max(worst_inter, std::fabs(d + (f1 - CM_ISO)));
                if (!(d < 0) && f1 > CM_ISO + 1e-4) ++bad;
            } else if (f1 > CM_ISO - g.w) {
                ++prop;
                dmax = std::max(dmax, d);
                if (!(d > 0) && f1 > CM_ISO - g.w + 1e-3) ++bad;
            } else {
                ++beyond;
                if (d != 0) ++bad;
            }
        }
    // the contact surface: on the plane x = 0 inside both branches, B0 deformed is at iso
    for (int j = 0; j <= 100; ++j) {
        const V p{0, 0, 0.3 + 0.3 * j / 100.0};
        if (g.f0(p) > CM_ISO && g.f1(p) > CM_ISO) worst_contact = std::max(worst_contact, std::fabs(g.deformed0(p) - CM_ISO));
    }
    const double bulge = model::pcm_bulge_max(g.w, g.k);
    std::printf("w %.2f, k %.0f: %zu samples in the interpenetration region (d = -(f1 - iso) within %.1e), %zu in the "
                "propagation region (largest d %.4f, the bulge %.4f), %zu beyond (d = 0); %zu off; contact surface at "
                "iso within %.1e\n",
                g.w, g.k, inter, worst_inter, prop, dmax, bulge, beyond, bad, worst_contact);
    EXPECT_GT(inter, 500u);
    EXPECT_GT(prop, 500u);
    EXPECT_GT(beyond, 500u);
    EXPECT_EQ(bad, 0u);
    EXPECT_LT(worst_inter, 1e-5);
    EXPECT_NEAR(dmax, bulge, 0.05 * bulge);
    EXPECT_LT(worst_contact, 1e-5);
    // The PCM of both (the ridge junction's term) keeps the overlap solid and adds the
    // bulge outside: in the crotch on the bisector above the contact, its field exceeds
    // the plain sum of the two branches.
    double raised = 0;
    for (int j = 0; j <= 100; ++j) {
        const V p{0, 0, 0.3 + 0.4 * j / 100.0};
        raised = std::max(raised, g.both(p) - (g.f0(p) + g.f1(p)));
        if (g.f0(p) > CM_ISO) {
            EXPECT_GE(g.both(p), CM_ISO) << "the overlap stays solid at z " << p[2];
        }
    }
    std::printf("on the bisector the PCM term exceeds the plain sum by up to %.4f\n", raised);
    EXPECT_GT(raised, 0.5 * bulge);
}

// Figure 6 ("Bulge when two line segments with coincident end points are blended"): two
// segments of radius r meeting at P, summed without bulge reduction. Straight on, both are
// at distance d from a point of P's section, so the surface there is where 2 f(d) = iso:
// d = R sqrt(1 - (iso / 2)^(1/3)) = 1.3393 r (R = 2.2017 r, the Wyvill support). At 90
// degrees the outside of the elbow bulges too; eq 3 takes most of both away.
TEST(SeedFigures, Fig6BulgeOfTwoSegmentsWithCoincidentEndPoints) {
    const double r = 0.1;
    const V P{0, 0, 1};
    auto doc = [&](V end, bool reduction) {
        return json{{"skeleton", {{"internodes", {node(0, nullptr, {0, 0, 0}, P, r, r), node(1, 0, P, end, r, r)}}}},
                    {"model", {{"bulge_reduction", reduction}}}};
    };
    const double R = model::wyvill_support_for_offset(r);
    const double analytic = R * std::sqrt(1 - std::cbrt(0.5 * CM_ISO));
    const Field straight(doc({0, 0, 2}, false)), reduced(doc({0, 0, 2}, true));
    double lo = 1e9, hi = 0;
    for (int k = 0; k < 12; ++k) {
        const double h = straight.hit(P, dir(90, 30 * k), 0.5);
        lo = std::min(lo, h), hi = std::max(hi, h);
    }
    const double red = reduced.hit(P, {1, 0, 0}, 0.5);
    // the largest radius along the joint, and the elbow's outside along its outer bisector
    double top = 0, top_z = 0;
    for (int k = -40; k <= 40; ++k) {
        const double z = 1 + 0.01 * k, h = straight.hit({0, 0, z}, {1, 0, 0}, 0.5);
        if (h > top) top = h, top_z = z;
    }
    const Field elbow(doc({1, 0, 1}, false)), elbow_red(doc({1, 0, 1}, true));
    const V outer = unit({-1, 0, 1});
    const double e = elbow.hit(P, outer, 0.5), er = elbow_red.hit(P, outer, 0.5);
    std::printf("180 degrees: radius at P %.4f .. %.4f around (analytic %.4f, %.1f%% over r), largest %.4f at z %.2f; "
                "with eq 3 %.4f\n90 degrees: outer elbow %.4f from P (a round elbow of the tubes: %.4f), with eq 3 %.4f\n",
                lo, hi, analytic, 100 * (analytic / r - 1), top, top_z, red, e, r, er);
    EXPECT_NEAR(analytic / r, 1.3393, 1e-3);
    EXPECT_NEAR(lo, analytic, 2e-3 * r);
    EXPECT_NEAR(hi, analytic, 2e-3 * r);
    EXPECT_NEAR(top_z, 1.0, 0.011);       // the bulge's crest is at the shared end point
    EXPECT_GT(e, 1.25 * r);               // the elbow bulges outwards as well
    EXPECT_LT(red, r * 1.05);             // and eq 3 removes most of it
    EXPECT_LT(er, e - 0.2 * r);
}

// Figure 15 ("A poplar tree model using PCM to simulate the branch bark ridges"): the
// lombardy-poplar preset, seed 1, with "junction": "ridge". Every fork (an internode with
// two or more branches at its tip) becomes one PCM term, and at each fork the crotch
// between its two widest-apart branches stands above the summation blend ("junction":
// "smooth", "joint_union": 0) along rays from the branching point between their axes.
// Heights in units of the smaller branch's base radius; docs/model.md quotes the counts
// and the distribution.
TEST(SeedFigures, Fig15PoplarHasARidgeAtEveryFork) {
    const json base = {{"species", "lombardy-poplar"}, {"seed", 1}};
    json rj = base, sj = base;
    rj["model"] = {{"junction", "ridge"}};
    sj["model"] = {{"junction", "smooth"}, {"joint_union", 0}};
    const Field ridge(rj), smooth(sj);
    const auto s = spec::parse(rj);
    const auto sk = Skeleton::from_spec(s);
    const auto& N = sk.internodes();
    size_t forks = 0, laterals = 0, ridge_terms = 0, collar_terms = 0;
    for (const auto& n : N) {
        size_t tips = 0;
        for (uint32_t c : n.children) tips += N[c].continuation ? 1 : 0;
        forks += tips >= 2 ? 1 : 0;
        laterals += n.parent >= 0 && !n.continuation ? 1 : 0;
    }
    for (size_t i = 0; i < ridge.prog.size(); ++i) {
        const auto& b = ridge.prog.bounds[i];
        if (b.opcode != CM_OP_PCM2 && b.opcode != CM_OP_PCMN && b.opcode != CM_OP_EXPR) continue;
        const test::TermTree t = test::decode_term(ridge.prog, i);
        ridge_terms += t.nodes.count("pcm") ? 1 : 0;
        collar_terms += t.nodes.count("pcm-contact") ? 1 : 0;
    }
    std::vector<double> heights;
    for (const auto& A : N) {
        std::vector<uint32_t> tips;
        for (uint32_t c : A.children)
            if (N[c].continuation) tips.push_back(c);
        if (tips.size() < 2) continue;
        auto axis = [&](uint32_t c) { return unit({N[c].end[0] - N[c].start[0], N[c].end[1] - N[c].start[1], N[c].end[2] - N[c].start[2]}); };
        uint32_t a = tips[0], b = tips[1];
        for (uint32_t x : tips)
            for (uint32_t y : tips)
                if (x < y && dot(axis(x), axis(y)) < dot(axis(a), axis(b))) a = x, b = y;
        const double rs = std::min(N[a].base_radius, N[b].base_radius);
        const double reach = 8 * std::max(A.tip_radius, rs);
        const auto lr = ridge.near(A.end, reach), ls = smooth.near(A.end, reach);
        double best = -1;
        for (int k = 1; k < 20; ++k) {
            const double f = k / 20.0;
            const V d = unit(add(mul(axis(a), 1 - f), mul(axis(b), f)));
            best = std::max(best, ridge.hit(A.end, d, reach, rs / 40, lr) - smooth.hit(A.end, d, reach, rs / 40, ls));
        }
        heights.push_back(best / rs);
    }
    std::sort(heights.begin(), heights.end());
    ASSERT_FALSE(heights.empty());
    const size_t above = size_t(std::count_if(heights.begin(), heights.end(), [](double h) { return h > 0.05; }));
    std::printf("lombardy-poplar seed 1: %zu internodes, %zu forks, %zu laterals; %zu PCM ridge terms, %zu PCM collars\n"
                "ridge height over the summation blend, in the smaller branch radius: least %.0f%%, median %.0f%%, "
                "largest %.0f%%; %zu of %zu forks above 5%%\n",
                N.size(), forks, laterals, ridge_terms, collar_terms, 100 * heights.front(), 100 * heights[heights.size() / 2],
                100 * heights.back(), above, heights.size());
    EXPECT_EQ(ridge_terms, forks);
    EXPECT_GT(forks, 10u);
    EXPECT_EQ(collar_terms, laterals);
    EXPECT_GE(heights[heights.size() / 2], 0.2);
    EXPECT_GE(above, heights.size() * 9 / 10);
}

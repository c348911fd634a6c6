// Cone-blend model (Hart & Baker, seed 000 section 2): the paper's figures reproduced
// numerically on its footnote-3 configuration, the field's distance-like behaviour, and
// the bounds the sparse evaluator relies on.
//
// Figures 1-4 are shown by sampling the field along rays: the surface radius on a ray is
// where f first changes sign, found by marching and bisection on the host reference
// (kernels/field_host.h, the same math as the kernels).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <set>

#include "kernels/field_host.h"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"

using namespace cambium;

namespace {

constexpr double kPi = 3.14159265358979323846;

// Footnote 3: a vertical cone of length 3.8 with radii 0.5 and 0.3, and a horizontal cone
// of length 2 with radii 0.2 (at the trunk) and 0.1 whose skeleton starts at the
// vertical skeleton's midpoint.
nlohmann::json footnote3(nlohmann::json model) {
    model["type"] = "cone-blend";
    return {{"skeleton",
             {{"internodes",
               {{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, 3.8}}, {"base_radius", 0.5}, {"tip_radius", 0.3}},
                {{"id", 1}, {"parent", 0}, {"start", {0, 0, 1.9}}, {"end", {2, 0, 1.9}}, {"base_radius", 0.2}, {"tip_radius", 0.1}}}}}},
            {"model", model}};
}

struct Field {
    model::FieldProgram prog;
    std::vector<uint32_t> all;
    explicit Field(const nlohmann::json& doc) {
        const auto s = spec::parse(doc);
        prog = model::build(Skeleton::from_spec(s), s.model);
        for (const auto& b : prog.bounds) all.push_back(b.slot);
    }
    double operator()(double x, double y, double z) const {
        return kern::program_field(float(x), float(y), float(z), prog.prims.data(), all.data(), 0, uint32_t(all.size()),
                                   prog.combine, 1e30f);
    }
    // Distance from o along unit d to the first sign change of f (o is inside).
    double hit(double ox, double oy, double oz, double dx, double dy, double dz) const {
        EXPECT_LT((*this)(ox, oy, oz), 0.0) << "ray origin outside";
        double lo = 0, hi = 0;
        for (double t = 0; t < 4; t += 1e-3) {
            if ((*this)(ox + t * dx, oy + t * dy, oz + t * dz) > 0) {
                hi = t;
                break;
            }
            lo = t;
        }
        for (int i = 0; i < 40; ++i) {
            const double m = 0.5 * (lo + hi);
            ((*this)(ox + m * dx, oy + m * dy, oz + m * dz) > 0 ? hi : lo) = m;
        }
        return 0.5 * (lo + hi);
    }
    // Trunk surface radius minus the nominal cone radius, horizontally at height z and
    // azimuth theta (0 = towards the branch).
    double trunk_dev(double z, double theta) const {
        return hit(0, 0, z, std::cos(theta), std::sin(theta), 0) - (0.5 - 0.2 * z / 3.8);
    }
    // Branch surface radius at distance x from the trunk axis, along direction (0, dy, dz).
    double branch_radius(double x, double dy, double dz) const { return hit(x, 0, 1.9, 0, dy, dz); }
};

double branch_nominal(double x) { return 0.2 - 0.1 * x / 2.0; }

// The deepest trunk depression over the trunk surface near the junction, away from the
// rays that run into the branch itself.
struct Dip {
    double depth = 0, z = 0, theta = 0;
};
Dip deepest(const Field& f) {
    Dip d;
    for (double z = 1.0; z <= 2.8 + 1e-9; z += 0.05)
        for (int a = 0; a < 24; ++a) {
            const double th = a * kPi / 12;
            const double towards = std::fabs(std::remainder(th, 2 * kPi));
            if (towards < 0.6 && std::fabs(z - 1.9) < 0.6) continue;  // the branch
            const double dev = f.trunk_dev(z, th);
            if (dev < d.depth) d = {dev, z, th};
        }
    return d;
}

}  // namespace

// Fig 1: without swelling, the spatial-distance blend shrinks the trunk; the linear
// blend keeps the trunk's radius away from the branch but leaves a severe dimple.
TEST(ConeBlendFigures, Fig1SpatialShrinksTrunkLinearLeavesDimple) {
    const Field spatial(footnote3({{"radius_blend", "spatial"}, {"swelling", false}}));
    const Field linear(footnote3({{"radius_blend", "linear"}, {"swelling", false}}));
    // Far side of the trunk at the junction height, and well below the junction.
    const double sp_far = spatial.trunk_dev(1.9, kPi), sp_low = spatial.trunk_dev(1.0, kPi / 2);
    const double li_far = linear.trunk_dev(1.9, kPi), li_low = linear.trunk_dev(1.0, kPi / 2);
    std::printf("trunk radius - nominal: spatial far side %.4f, below %.4f; linear far side %.4f, below %.4f\n", sp_far,
                sp_low, li_far, li_low);
    EXPECT_LT(sp_far, -0.08);   // nominal 0.4; (r1 + r2) / 2 = 0.3 on the far side
    EXPECT_LT(sp_low, -0.05);   // and it shrinks the whole trunk, not only near the joint
    EXPECT_NEAR(li_far, 0.0, 2e-3);
    EXPECT_NEAR(li_low, 0.0, 2e-3);
    const Dip dl = deepest(linear);
    std::printf("linear dimple: depth %.4f at z %.2f, %.0f deg from the branch\n", dl.depth, dl.z, dl.theta * 180 / kPi);
    EXPECT_LT(dl.depth, -0.1);  // severe: over a quarter of the trunk's radius
    EXPECT_NEAR(dl.z, 1.9, 0.2);
    // A dimple, not a shrink: the trunk is at its nominal radius around it.
    EXPECT_NEAR(linear.trunk_dev(dl.z, dl.theta + kPi / 2), 0.0, 0.02);
}

// Fig 2 and 3: cubic swelling. The spatial blend swells the branch base towards the
// trunk's size; the linear blend keeps the branch radius with a faint dimple.
TEST(ConeBlendFigures, Fig2Fig3SwellingSpatialSwellsLinearKeepsBranchRadius) {
    const Field spatial(footnote3({{"radius_blend", "spatial"}, {"swelling", true}}));
    const Field linear(footnote3({{"radius_blend", "linear"}, {"swelling", true}}));
    const Field linear_plain(footnote3({{"radius_blend", "linear"}, {"swelling", false}}));
    // Just outside the trunk (radius 0.4 there), sideways from the branch axis.
    const double x = 0.5;
    const double sp = spatial.branch_radius(x, 1, 0), li = linear.branch_radius(x, 1, 0);
    const double nominal = branch_nominal(x), trunk = 0.4;
    std::printf("branch radius at %.2f from the trunk axis: spatial %.4f, linear %.4f (nominal %.4f, trunk %.2f)\n", x, sp,
                li, nominal, trunk);
    EXPECT_GT((sp - nominal) / (trunk - nominal), 0.3);    // a third of the way to the trunk's radius
    EXPECT_LT((li - nominal) / (trunk - nominal), 0.1);    // within 10% of that gap of the branch's own
    EXPECT_GT(sp - li, 0.04);                              // Fig 3: spatial swells more
    // Linear: past the swelling zone the branch is exactly its own radius.
    EXPECT_NEAR(linear.branch_radius(1.2, 1, 0), branch_nominal(1.2), 2e-3);
    // The swelling meets the trunk's radius where the skeletons meet: the branch's own
    // radius at its base (on the trunk axis) equals the trunk's there.
    const auto& P = linear.prog.prims;
    EXPECT_NEAR(double(P[9 + 16]) + double(P[14]), 0.4, 1e-6);
    // The faint dimple: much shallower than without swelling, but there.
    const Dip with = deepest(linear), without = deepest(linear_plain);
    std::printf("linear dimple: %.4f with swelling, %.4f without\n", with.depth, without.depth);
    EXPECT_LT(with.depth, -1e-3);
    EXPECT_GT(with.depth, 0.2 * without.depth);
}

// Fig 4 / eq 6: reaction wood thickens the underside of a gymnosperm's branch base and
// the upper side of an angiosperm's, decreasing towards the tip.
TEST(ConeBlendFigures, Fig4ReactionWoodThickensTheRightSide) {
    const nlohmann::json base = {{"radius_blend", "linear"}, {"swelling", false}};
    auto with = [&](const char* division, nlohmann::json rw) {
        nlohmann::json m = base;
        m["division"] = division;
        m["reaction_wood"] = rw;
        return Field(footnote3(m));
    };
    const Field none = with("gymnosperm", 0);
    const Field gym = with("gymnosperm", 0.08), ang = with("angiosperm", 0.08);
    double last = INFINITY;
    for (double x : {0.6, 1.0, 1.5}) {
        const double up0 = none.branch_radius(x, 0, 1), dn0 = none.branch_radius(x, 0, -1);
        const double gup = gym.branch_radius(x, 0, 1), gdn = gym.branch_radius(x, 0, -1);
        const double aup = ang.branch_radius(x, 0, 1), adn = ang.branch_radius(x, 0, -1);
        std::printf("x %.1f: none up %.4f down %.4f | gymnosperm up %.4f down %.4f | angiosperm up %.4f down %.4f\n", x,
                    up0, dn0, gup, gdn, aup, adn);
        // eq 6 on the side y points to: Delta r (1 - t), t = x / 2 along the branch; the
        // blend with the trunk amplifies it near the junction.
        const double expect = 0.08 * (1 - x / 2);
        EXPECT_GT(gdn - dn0, 0.8 * expect);
        EXPECT_LT(gdn - dn0, 1.6 * expect);
        EXPECT_GT(aup - up0, 0.8 * expect);
        EXPECT_LT(aup - up0, 1.6 * expect);
        if (x >= 1.0) {
            EXPECT_NEAR(gdn - dn0, expect, 0.15 * expect);
            EXPECT_NEAR(aup - up0, expect, 0.15 * expect);
        }
        EXPECT_NEAR(gup, up0, 0.05 * expect);  // and nothing on the opposite side
        EXPECT_NEAR(adn, dn0, 0.05 * expect);
        EXPECT_LT(gdn - dn0, last);  // decreasing towards the tip
        last = gdn - dn0;
    }
    // Sideways the factor (1 + n.y) / 2 is one half.
    const double x = 1.0;
    EXPECT_NEAR(gym.branch_radius(x, 1, 0) - none.branch_radius(x, 1, 0), 0.5 * 0.08 * (1 - x / 2), 0.005);
}

TEST(ConeBlendModel, AutoReactionWoodFollowsTheStaticMoment) {
    auto delta = [](const nlohmann::json& doc) {
        const Field f(doc);
        // The lateral's reaction wood at its base (slot 1 [10] of its pair).
        return double(f.prog.prims[16 + 10]);
    };
    const double horizontal = delta(footnote3({{"reaction_wood", "auto"}}));
    // The same branch pointing up at 45 degrees has a smaller lever arm.
    nlohmann::json up = footnote3({{"reaction_wood", "auto"}});
    up["skeleton"]["internodes"][1]["end"] = {std::sqrt(2.0), 0, 1.9 + std::sqrt(2.0)};
    const double raised = delta(up);
    // And straight up (parallel to the trunk, offset by the junction) has no moment.
    nlohmann::json vert = footnote3({{"reaction_wood", "auto"}});
    vert["skeleton"]["internodes"][1]["end"] = {0, 0, 3.9};
    std::printf("auto reaction wood: horizontal %.4f, 45 degrees %.4f\n", horizontal, raised);
    // Frustum r 0.2 -> 0.1, length 2: V = 0.14661, centroid 2 (0.11 / 0.28) = 0.78571
    // out: M = 0.11519, Delta r = 0.01 M / (pi 0.2^3) = 0.045833.
    EXPECT_NEAR(horizontal, 0.045833, 0.0001);
    EXPECT_NEAR(raised, horizontal / std::sqrt(2.0), 1e-4);
    EXPECT_NEAR(delta(vert), 0.0, 1e-9);
    // The trunk (root axis) never gets reaction wood.
    const Field f(footnote3({{"reaction_wood", 0.3}}));
    EXPECT_EQ(f.prog.prims[10], 0.0f);
    EXPECT_EQ(f.prog.prims[16 + 10], 0.2f);  // a fixed Delta r is capped at the base radius
}

TEST(ConeBlendModel, LoneConeIsASignedDistance) {
    const Field f({{"skeleton",
                    {{"internodes",
                      {{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, 2}}, {"base_radius", 0.3},
                        {"tip_radius", 0.3}}}}}},
                   {"model", {{"type", "cone-blend"}}}});
    ASSERT_EQ(f.prog.size(), 1u);
    EXPECT_EQ(f.prog.bounds[0].opcode, CM_OP_CB_CONE);
    EXPECT_NEAR(f(0.5, 0, 1), 0.2, 1e-6);
    EXPECT_NEAR(f(0, 0, 1), -0.3, 1e-6);
    EXPECT_NEAR(f(0, 0, 3), 0.7, 1e-6);   // past the end: rounded cap
    EXPECT_NEAR(f(0.3, 0.4, 1), 0.2, 1e-6);
}

// The evaluator's exactness rests on term_bounds: seeded random balls around a random
// tree, sampled densely, never leave the bounds.
TEST(ConeBlendModel, TermBoundsHoldOnRandomBalls) {
    const uint64_t seed = 7;
    std::printf("seed %llu\n", (unsigned long long)seed);
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> U(-1, 1);
    for (const char* blend : {"spatial", "linear"}) {
        nlohmann::json doc = footnote3({{"radius_blend", blend}, {"reaction_wood", 0.05}, {"division", "angiosperm"}});
        // A third internode: a continuation of the branch, bent down.
        doc["skeleton"]["internodes"].push_back({{"id", 2}, {"parent", 1}, {"start", {2, 0, 1.9}}, {"end", {3, 0.3, 1.5}},
                                                 {"base_radius", 0.1}, {"tip_radius", 0.05}});
        const Field f(doc);
        ASSERT_EQ(f.prog.size(), 2u);
        size_t samples = 0;
        for (int ball = 0; ball < 300; ++ball) {
            const model::Point c{1.5 * U(rng) + 1, 1.0 * U(rng), 1.9 + 2 * U(rng)};
            const double rho = 0.05 + 0.3 * (U(rng) + 1);
            for (size_t i = 0; i < f.prog.size(); ++i) {
                const auto [lo, hi] = model::term_bounds(f.prog, i, c, rho);
                const std::vector<uint32_t> one{f.prog.bounds[i].slot};
                for (int k = 0; k < 200; ++k) {
                    model::Point p;
                    double n2;
                    do {
                        p = {U(rng), U(rng), U(rng)};
                        n2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
                    } while (n2 > 1);
                    for (int d = 0; d < 3; ++d) p[d] = c[d] + rho * p[d];
                    const double v = kern::program_field(float(p[0]), float(p[1]), float(p[2]), f.prog.prims.data(),
                                                         one.data(), 0, 1, CM_COMBINE_MIN, 1e30f);
                    ASSERT_GE(v, lo) << blend << " term " << i << " ball " << ball;
                    ASSERT_LE(v, hi) << blend << " term " << i << " ball " << ball;
                    ++samples;
                }
            }
        }
        EXPECT_EQ(samples, 2u * 300u * 200u);
    }
}

TEST(ConeBlendModel, HullDistanceMatchesSampling) {
    const uint64_t seed = 5;
    std::printf("seed %llu\n", (unsigned long long)seed);
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> U(-1, 1);
    for (int trial = 0; trial < 200; ++trial) {
        model::Point v[4];
        for (auto& x : v) x = {U(rng), U(rng), U(rng)};
        if (trial % 3 == 0) v[3] = {0.5 * (v[0][0] + v[1][0]), 0.5 * (v[0][1] + v[1][1]), 0.5 * (v[0][2] + v[1][2])};  // coplanar
        const model::Point p{2 * U(rng), 2 * U(rng), 2 * U(rng)};
        const double d = model::hull4_distance(p, v[0], v[1], v[2], v[3]);
        // Sampled convex combinations are never closer than the hull distance, and some
        // come close to it.
        double best = INFINITY;
        for (int k = 0; k < 4000; ++k) {
            double w[4], s = 0;
            for (double& x : w) s += (x = -std::log(1 - 0.5 * (U(rng) + 1) * 0.999999));
            model::Point q{0, 0, 0};
            for (int j = 0; j < 4; ++j)
                for (int a = 0; a < 3; ++a) q[a] += w[j] / s * v[j][a];
            best = std::min(best, std::sqrt((q[0] - p[0]) * (q[0] - p[0]) + (q[1] - p[1]) * (q[1] - p[1]) +
                                            (q[2] - p[2]) * (q[2] - p[2])));
        }
        ASSERT_LE(d, best + 1e-12) << "trial " << trial;
        ASSERT_GE(d, best - 0.15) << "trial " << trial;
    }
}

TEST(ConeBlendModel, DescriptionNamesEveryParameter) {
    spec::Model a;
    a.type = spec::ModelType::cone_blend;
    spec::Model b = a;
    b.radius_blend = spec::RadiusBlend::spatial;
    spec::Model c = a;
    c.reaction_wood_auto = true;
    spec::Model d = a;
    d.swelling_extent = 3;
    spec::Model e = a;
    e.division = spec::Division::gymnosperm;
    const std::set<std::string> all{model::describe(a), model::describe(b), model::describe(c), model::describe(d),
                                    model::describe(e)};
    EXPECT_EQ(all.size(), 5u);
    spec::Model blob;
    EXPECT_NE(model::describe(blob), model::describe(a));
}

// Eqs 1-2 (Bloomenthal & Wyvill's generalized-cylinder blend) are the constant-radius
// case: with both cones of radius r, f(x) = e(x) - r whatever the radius blend, e(x) the
// distance from x to the segment joining closest(x, L1) and closest(x, L2). Checked
// against an independent computation at seeded random points.
TEST(ConeBlendModel, ConstantRadiiGiveTheGeneralizedCylinderBlend) {
    const uint64_t seed = 9;
    std::printf("seed %llu\n", (unsigned long long)seed);
    const double r = 0.2;
    auto doc = [&](const char* blend) {
        return nlohmann::json{
            {"skeleton",
             {{"internodes",
               {{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, 2}}, {"base_radius", r}, {"tip_radius", r}},
                {{"id", 1}, {"parent", 0}, {"start", {0, 0, 1}}, {"end", {1.2, 0.3, 1.6}}, {"base_radius", r}, {"tip_radius", r}}}}}},
            {"model", {{"type", "cone-blend"}, {"radius_blend", blend}, {"swelling", false}}}};
    };
    const Field spatial(doc("spatial")), linear(doc("linear"));
    auto closest = [](const model::Point& p, const model::Point& a, const model::Point& b) {
        const double ab[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
        double t = ((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1] + (p[2] - a[2]) * ab[2]) /
                   (ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2]);
        t = std::clamp(t, 0.0, 1.0);
        return model::Point{a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]};
    };
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> U(-1, 1);
    double worst = 0;
    for (int k = 0; k < 5000; ++k) {
        const model::Point p{0.8 * U(rng) + 0.4, 0.6 * U(rng), 1 + 0.9 * U(rng)};
        const auto c1 = closest(p, {0, 0, 0}, {0, 0, 2});
        const auto c2 = closest(p, {0, 0, 1}, {1.2, 0.3, 1.6});
        const double e = model::segment_distance(p, c1, c2);
        const double f = e - r;  // eq 1
        worst = std::max({worst, std::fabs(spatial(p[0], p[1], p[2]) - f), std::fabs(linear(p[0], p[1], p[2]) - f)});
    }
    std::printf("max |f - (e - r)| over 5000 points: %.3g\n", worst);
    EXPECT_LT(worst, 2e-5);
}

// The particle flow (server/flow, seed 000 section 3): Table 1 relinking on hand-made
// chains, and whole flows on small trees: every tip reached, drift bounded, trails on the
// surface (checked with the host field over every term), deterministic.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <sstream>

#include "compute/runtime.hpp"
#include "flow/flow.hpp"
#include "kernels/field_host.h"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "support/random_tree.hpp"

using namespace cambium;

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

nlohmann::json internode(int id, nlohmann::json parent, std::array<double, 3> s, std::array<double, 3> e, double rb,
                         double rt) {
    return {{"id", id}, {"parent", parent}, {"start", s}, {"end", e}, {"base_radius", rb}, {"tip_radius", rt}};
}

// A Y fork: a trunk whose tip forks into two children (the paper's Fig 5 / 6 situation).
nlohmann::json y_fork() {
    return {{"skeleton",
             {{"internodes",
               {internode(0, nullptr, {0, 0, 0}, {0, 0, 2}, 0.5, 0.35),
                internode(1, 0, {0, 0, 2}, {1.2, 0, 3.6}, 0.3, 0.15),
                internode(2, 0, {0, 0, 2}, {-1.2, 0, 3.6}, 0.3, 0.15)}}}},
            {"model", {{"type", "blobtree"}}}};
}

// Several children at one tip: a continuation and three laterals around it.
nlohmann::json several_children() {
    nlohmann::json in = nlohmann::json::array();
    in.push_back(internode(0, nullptr, {0, 0, 0}, {0, 0, 2}, 0.5, 0.35));
    in.push_back(internode(1, 0, {0, 0, 2}, {0, 0, 3.5}, 0.3, 0.15));
    for (int k = 0; k < 3; ++k) {
        const double a = 2 * M_PI * k / 3 + 0.3;
        in.push_back(internode(2 + k, 0, {0, 0, 2}, {1.3 * std::cos(a), 1.3 * std::sin(a), 3.1}, 0.22, 0.1));
    }
    return {{"skeleton", {{"internodes", in}}}, {"model", {{"type", "blobtree"}}}};
}

struct FlowRun {
    spec::TreeSpec spec;
    Skeleton sk;
    model::FieldProgram prog;
    flow::FlowResult res;
};

FlowRun run(const nlohmann::json& doc, const flow::FlowParams& p = {}) {
    auto s = spec::parse(doc);
    auto sk = Skeleton::from_spec(s);
    auto prog = model::build(sk, s.model);
    auto res = flow::simulate(*runtime(), prog, sk, p);
    return {s, sk, prog, std::move(res)};
}

void print(const char* name, const flow::FlowStats& st) {
    std::printf(
        "%s: scale %.3g tips %zu/%zu relinks %zu loops %zu (stalled %zu, spawned %zu, restarts %zu) splits %zu merges "
        "%zu particles peak %zu total %zu steps %zu particle-steps %.0f drift %.3g (distance %.3g) limits %d/%d, "
        "%.2f s (kernel %.2f s)\n",
        name, st.scale, st.tips_reached, st.tips_total, st.relinks, st.loops, st.loops_stalled, st.spawned, st.restarts,
        st.splits, st.merges, st.particles, st.particles_total, st.steps, st.particle_steps, st.max_drift,
        st.max_drift_distance, int(st.particle_limit_hit), int(st.step_limit_hit), st.seconds, st.kernel_seconds);
    if (!st.unreached_tips.empty()) {
        std::printf("  unreached tips:");
        for (auto id : st.unreached_tips) std::printf(" %lld", (long long)id);
        std::printf("\n");
    }
}

// Every trail point is on the surface: |output| / |gradient| of the host field over all
// terms (not the flow's cell lists) within `bound` (a distance).
double worst_trail_distance(const FlowRun& r, double eps) {
    std::vector<uint32_t> all(r.prog.size());
    for (size_t i = 0; i < all.size(); ++i) all[i] = r.prog.bounds[i].slot;
    const float band = 1e30f;
    auto F = [&](float x, float y, float z) {
        return kern::program_field(x, y, z, r.prog.prims.data(), all.data(), 0, uint32_t(all.size()), r.prog.combine,
                                   band);
    };
    double worst = 0;
    const float e = float(eps);
    for (const auto& t : r.res.trails)
        for (const auto& p : t.points) {
            const double f = F(p.x, p.y, p.z);
            const double gx = (F(p.x + e, p.y, p.z) - F(p.x - e, p.y, p.z)) / (2 * e);
            const double gy = (F(p.x, p.y + e, p.z) - F(p.x, p.y - e, p.z)) / (2 * e);
            const double gz = (F(p.x, p.y, p.z + e) - F(p.x, p.y, p.z - e)) / (2 * e);
            const double g = std::sqrt(gx * gx + gy * gy + gz * gz);
            worst = std::max(worst, g > 0 ? std::fabs(f) / g : 1e30);
        }
    return worst;
}

// The checks every whole flow must pass. Drift bound: 1e-3 of the scale as a distance
// (1e-3 of the paper's trunk radius 0.5 is 5e-4 paper units; three Newton steps leave
// float rounding, ~1e-6 of the coordinates).
void expect_good_flow(const FlowRun& r, const char* name) {
    const auto& st = r.res.stats;
    print(name, st);
    EXPECT_EQ(st.tips_reached, st.tips_total) << name;
    EXPECT_TRUE(st.unreached_tips.empty()) << name;
    EXPECT_FALSE(st.step_limit_hit) << name;
    EXPECT_FALSE(st.particle_limit_hit) << name;
    // The cone blend's field is discontinuous where a pair's blend ends with its parent
    // internode (the ledges of docs/model.md): a particle on such a step cannot be
    // projected exactly, so its bound is the looser 5e-3 of the scale.
    const double bound = (r.prog.is_distance() ? 5e-3 : 1e-3) * st.scale;
    EXPECT_LT(st.max_drift_distance, bound) << name;
    const double on = worst_trail_distance(r, 2e-3 * st.scale);
    std::printf("  trails %zu, worst trail point distance from the surface (host field) %.3g (bound %.3g)\n",
                r.res.trails.size(), on, bound);
    EXPECT_LT(on, bound) << name;
    EXPECT_EQ(st.lost, 0u) << name;
    // v grows along each trail, u is in [0, 1), every trail has points
    for (const auto& t : r.res.trails) {
        ASSERT_FALSE(t.points.empty());
        for (size_t k = 0; k < t.points.size(); ++k) {
            EXPECT_GE(t.points[k].u, 0.0f);
            EXPECT_LT(t.points[k].u, 1.0f);
            if (k) {
                EXPECT_GE(t.points[k].v, t.points[k - 1].v);
            }
        }
    }
}

}  // namespace

// ---- Table 1 on hand-made chains ----

struct Chain {
    std::vector<uint32_t> next, prev;
    std::vector<int> limb;
    std::vector<std::array<double, 3>> x;
    size_t relink(uint32_t a) {
        return flow::relink_table1(
            a, next[a], [&](uint32_t i) { return next[i]; }, [&](uint32_t i) { return limb[i]; },
            [&](uint32_t i, uint32_t j) {
                double s = 0;
                for (int k = 0; k < 3; ++k) s += (x[i][k] - x[j][k]) * (x[i][k] - x[j][k]);
                return s;
            },
            [&](uint32_t i, uint32_t j) {
                next[i] = j;
                prev[j] = i;
            });
    }
    // The loops as lists of particles, each from its smallest index.
    std::vector<std::vector<uint32_t>> loops() const {
        std::vector<bool> seen(next.size());
        std::vector<std::vector<uint32_t>> out;
        for (uint32_t s = 0; s < next.size(); ++s) {
            if (seen[s]) continue;
            out.emplace_back();
            uint32_t i = s;
            do {
                seen[i] = true;
                out.back().push_back(i);
                EXPECT_EQ(prev[next[i]], i);
                i = next[i];
            } while (i != s);
        }
        return out;
    }
};

Chain ring(const std::vector<std::array<double, 3>>& x, const std::vector<int>& limb) {
    Chain c;
    const uint32_t n = uint32_t(x.size());
    c.x = x;
    c.limb = limb;
    for (uint32_t i = 0; i < n; ++i) {
        c.next.push_back((i + 1) % n);
        c.prev.push_back((i + n - 1) % n);
    }
    return c;
}

// A ring pinched into a figure eight around the two limbs of a Y fork (Fig 5, before):
// limb 1 on the right lobe, limb 2 on the left, the two waists 0.02 apart while the links
// that cross between the lobes are 0.1 long. Table 1 cuts it into one loop per limb.
TEST(FlowRelink, YForkRingSplitsIntoTwoLoops) {
    std::vector<std::array<double, 3>> x;
    std::vector<int> limb;
    // right lobe: a circle of radius 0.3 about (0.35, 0), from the front waist clockwise
    // round to the back waist; then the left lobe, its mirror image, from the back waist
    // round to the front waist
    const int m = 10;
    const double delta = 0.1;
    auto angle = [&](int k) { return M_PI - delta - (2 * M_PI - 2 * delta) * k / (m - 1); };
    for (int k = 0; k < m; ++k) {
        x.push_back({0.35 + 0.3 * std::cos(angle(k)), 0.3 * std::sin(angle(k)), 0});
        limb.push_back(1);
    }
    for (int k = 0; k < m; ++k) {
        const double a = angle(m - 1 - k);
        x.push_back({-(0.35 + 0.3 * std::cos(a)), 0.3 * std::sin(a), 0});
        limb.push_back(2);
    }
    Chain c = ring(x, limb);
    // the two ends of each lobe are close, the crossing links long
    const uint32_t n = uint32_t(x.size());
    auto d = [&](uint32_t i, uint32_t j) {
        double s = 0;
        for (int k = 0; k < 3; ++k) s += (x[i][k] - x[j][k]) * (x[i][k] - x[j][k]);
        return std::sqrt(s);
    };
    std::printf("lobe ends %.3f apart, crossing link %.3f\n", d(0, m - 1), d(m - 1, m));
    ASSERT_LT(d(0, m - 1), d(m - 1, m));
    // start on the crossing link from the left lobe's last particle into the right lobe
    const size_t cuts = c.relink(n - 1);
    EXPECT_EQ(cuts, 1u);
    const auto loops = c.loops();
    ASSERT_EQ(loops.size(), 2u);
    for (const auto& l : loops) {
        std::set<int> limbs;
        for (uint32_t i : l) limbs.insert(c.limb[i]);
        EXPECT_EQ(limbs.size(), 1u) << "a loop still straddles limbs";
        EXPECT_EQ(l.size(), size_t(m));
    }
}

// Before the waist has pinched (the lobe's ends farther apart than the crossing link),
// Table 1 leaves the ring alone: it returns when the walk comes back to a0.
TEST(FlowRelink, UnpinchedRingIsLeftAlone) {
    std::vector<std::array<double, 3>> x;
    std::vector<int> limb;
    const int n = 16;
    for (int k = 0; k < n; ++k) {
        const double a = 2 * M_PI * k / n;
        x.push_back({0.5 * std::cos(a), 0.5 * std::sin(a), 0});
        limb.push_back(k < n / 2 ? 1 : 2);  // two halves on two limbs: ends 1.0 apart, links 0.2
    }
    Chain c = ring(x, limb);
    EXPECT_EQ(c.relink(n - 1), 0u);
    EXPECT_EQ(c.loops().size(), 1u);
}

// A lateral branch: most of the ring stays on the trunk (limb 0); a run of particles has
// been captured by the lateral (limb 1) and wrapped round it so that its two ends are
// close. One cut: the lateral's run becomes its own loop, the trunk's loop closes over
// the gap.
TEST(FlowRelink, LateralBranchCutsOffItsLoop) {
    std::vector<std::array<double, 3>> x;
    std::vector<int> limb;
    const int nt = 14, nl = 6;
    for (int k = 0; k < nt; ++k) {
        const double a = 0.4 + (2 * M_PI - 0.8) * k / (nt - 1);
        x.push_back({0.5 * std::cos(a), 0.5 * std::sin(a), 0});
        limb.push_back(0);
    }
    // lateral: a small loop near angle 0 (x ~ 0.55), ends 0.03 apart
    for (int k = 0; k < nl; ++k) {
        const double a = M_PI + 0.15 + (2 * M_PI - 0.3) * k / (nl - 1);  // from facing the trunk, round
        x.push_back({0.55 + 0.1 * std::cos(a), 0.1 * std::sin(a), 0});
        limb.push_back(1);
    }
    Chain c = ring(x, limb);
    const size_t cuts = c.relink(nt - 1);  // (last trunk particle, first lateral particle)
    EXPECT_EQ(cuts, 1u);
    const auto loops = c.loops();
    ASSERT_EQ(loops.size(), 2u);
    size_t lateral = 0, trunk = 0;
    for (const auto& l : loops) {
        std::set<int> limbs;
        for (uint32_t i : l) limbs.insert(c.limb[i]);
        ASSERT_EQ(limbs.size(), 1u);
        (*limbs.begin() == 1 ? lateral : trunk) = l.size();
    }
    EXPECT_EQ(lateral, size_t(nl));
    EXPECT_EQ(trunk, size_t(nt));
}

// Several children: a ring whose particles are on three limbs in three runs, each run
// wrapped round its limb (ends close). Table 1, started once, walks the whole ring and
// cuts it into three loops, one per limb.
TEST(FlowRelink, SeveralChildrenGiveOneLoopEach) {
    std::vector<std::array<double, 3>> x;
    std::vector<int> limb;
    const int m = 8;
    for (int c = 0; c < 3; ++c) {
        const double ca = 2 * M_PI * c / 3;
        const std::array<double, 2> centre{0.6 * std::cos(ca), 0.6 * std::sin(ca)};
        for (int k = 0; k < m; ++k) {
            // a lobe from angle ca + pi - 0.2 (facing the centre) around to ca - pi + 0.2
            const double a = ca + M_PI - 0.2 - (2 * M_PI - 0.4) * k / (m - 1);
            x.push_back({centre[0] + 0.3 * std::cos(a), centre[1] + 0.3 * std::sin(a), 0});
            limb.push_back(c + 1);
        }
    }
    Chain ch = ring(x, limb);
    const size_t cuts = ch.relink(uint32_t(x.size() - 1));
    EXPECT_EQ(cuts, 2u);
    const auto loops = ch.loops();
    ASSERT_EQ(loops.size(), 3u);
    for (const auto& l : loops) {
        std::set<int> limbs;
        for (uint32_t i : l) limbs.insert(ch.limb[i]);
        EXPECT_EQ(limbs.size(), 1u);
        EXPECT_EQ(l.size(), size_t(m));
    }
}

// ---- whole flows ----

TEST(Flow, LimbsFollowContinuations) {
    auto s = spec::parse(load("proto/examples/sapling.json"));
    auto sk = Skeleton::from_spec(s);
    const auto L = flow::limbs(sk);
    // sapling: trunk 0 -> 1 -> 2 -> 9 (the straighter of the fork 8, 9), laterals 3 -> 4, 5, 6, 7, 8
    EXPECT_EQ(L.terminal.size(), 6u);
    EXPECT_EQ(L.limb_of[0], L.limb_of[1]);
    EXPECT_EQ(L.limb_of[1], L.limb_of[2]);
    EXPECT_EQ(L.limb_of[3], L.limb_of[4]);
    EXPECT_NE(L.limb_of[0], L.limb_of[3]);
    EXPECT_NE(L.limb_of[8], L.limb_of[9]);
}

TEST(Flow, TwoBranchEveryTipReached) {
    for (const char* model : {"blobtree", "cone-blend"}) {
        auto doc = load("proto/examples/two-branch.json");
        doc["model"] = {{"type", model}};
        const FlowRun r = run(doc);
        expect_good_flow(r, (std::string("two-branch ") + model).c_str());
        EXPECT_EQ(r.res.stats.tips_total, 2u);
        EXPECT_GE(r.res.stats.relinks, 1u);        // the lateral's loop was cut off the trunk's
        EXPECT_DOUBLE_EQ(r.res.stats.scale, 1.0);  // trunk radius 0.5: the paper's units
    }
}

TEST(Flow, YForkSplitsIntoTwoLoops) {
    const FlowRun r = run(y_fork());
    expect_good_flow(r, "Y fork");
    EXPECT_EQ(r.res.stats.tips_total, 2u);
    EXPECT_GE(r.res.stats.relinks, 1u);
    EXPECT_GE(r.res.stats.loops, 2u);
}

TEST(Flow, SeveralChildrenEachGetALoop) {
    const FlowRun r = run(several_children());
    expect_good_flow(r, "several children");
    EXPECT_EQ(r.res.stats.tips_total, 4u);
    EXPECT_GE(r.res.stats.relinks, 3u);
    EXPECT_GE(r.res.stats.loops, 4u);
}

TEST(Flow, SaplingEveryTipReached) {
    for (const char* model : {"blobtree", "cone-blend"}) {
        auto doc = load("proto/examples/sapling.json");
        doc["model"] = {{"type", model}};
        const FlowRun r = run(doc);
        expect_good_flow(r, (std::string("sapling ") + model).c_str());
        EXPECT_EQ(r.res.stats.tips_total, 6u);
    }
}

TEST(Flow, SeededRandomTreesEveryTipReached) {
    for (uint64_t seed : {5u, 6u, 7u, 8u, 9u, 10u}) {
        SCOPED_TRACE("seed " + std::to_string(seed));
        std::printf("random tree seed %llu\n", (unsigned long long)seed);
        test::RandomTreeOptions o;
        o.internodes = 12;
        const FlowRun r = run(test::random_tree(seed, o));
        expect_good_flow(r, ("random seed " + std::to_string(seed)).c_str());
    }
}

TEST(Flow, DeterministicAndSpiral) {
    auto doc = load("proto/examples/two-branch.json");
    flow::FlowParams p;
    p.tangential_speed = 0.5;
    const FlowRun a = run(doc, p), b = run(doc, p);
    print("two-branch spiral", a.res.stats);
    EXPECT_EQ(a.res.stats.steps, b.res.stats.steps);
    EXPECT_EQ(a.res.stats.particles_total, b.res.stats.particles_total);
    EXPECT_EQ(a.res.stats.relinks, b.res.stats.relinks);
    ASSERT_EQ(a.res.trails.size(), b.res.trails.size());
    for (size_t i = 0; i < a.res.trails.size(); ++i) {
        ASSERT_EQ(a.res.trails[i].points.size(), b.res.trails[i].points.size());
        for (size_t k = 0; k < a.res.trails[i].points.size(); ++k) {
            EXPECT_EQ(a.res.trails[i].points[k].x, b.res.trails[i].points[k].x);
            EXPECT_EQ(a.res.trails[i].points[k].loop, b.res.trails[i].points[k].loop);
        }
    }
    // the spiral: the ring's particles turn about the trunk axis on the way up
    double turned = 0;
    for (const auto& t : a.res.trails) {
        if (t.points.size() < 10) continue;
        const auto& p0 = t.points.front();
        const auto& p1 = t.points[t.points.size() / 2];
        double d = std::atan2(p1.y, p1.x) - std::atan2(p0.y, p0.x);
        while (d > M_PI) d -= 2 * M_PI;
        while (d < -M_PI) d += 2 * M_PI;
        turned += d;
    }
    EXPECT_GT(turned, 0) << "a positive tangential speed turns the trails counter-clockwise about +z";
}

// The scaling of the paper's parameters (flow.hpp): the same tree scaled by 2 flows the
// same way, in the same number of steps, with twice the scale.
TEST(Flow, ScaledTreeFlowsAlike) {
    auto doc = load("proto/examples/two-branch.json");
    auto big = doc;
    for (auto& n : big["skeleton"]["internodes"]) {
        for (auto& c : n["start"]) c = c.get<double>() * 2;
        for (auto& c : n["end"]) c = c.get<double>() * 2;
        n["base_radius"] = n["base_radius"].get<double>() * 2;
        n["tip_radius"] = n["tip_radius"].get<double>() * 2;
    }
    const FlowRun a = run(doc), b = run(big);
    print("two-branch", a.res.stats);
    print("two-branch x2", b.res.stats);
    EXPECT_DOUBLE_EQ(b.res.stats.scale, 2 * a.res.stats.scale);
    EXPECT_EQ(b.res.stats.tips_reached, b.res.stats.tips_total);
    // scaling by a power of two is exact in binary floating point: the very same flow
    EXPECT_EQ(b.res.stats.steps, a.res.stats.steps);
    EXPECT_EQ(b.res.stats.relinks, a.res.stats.relinks);
    EXPECT_EQ(b.res.stats.particles_total, a.res.stats.particles_total);
}

// Issue 7 item 6: every tip of a few-hundred-internode tree. Without Cambium's rings
// (FlowParams::feed_limbs, flow.hpp) Table 1 chops the ring into one-particle loops at the
// first branch points and a single particle follows one child at each fork, so about half
// of these tips are never reached; with them every limb a loop passes gets a loop of its
// own. The seeds are printed (and the unreached tips, by expect_good_flow) on failure.
TEST(Flow, RandomTreeOfThreeHundredInternodesEveryTipReached) {
    for (uint64_t seed : {1u, 2u}) {
        SCOPED_TRACE("seed " + std::to_string(seed));
        test::RandomTreeOptions o;
        o.internodes = 300;
        const FlowRun r = run(test::random_tree(seed, o));
        const std::string name = "random 300 seed " + std::to_string(seed);
        expect_good_flow(r, name.c_str());
        EXPECT_GT(r.res.stats.tips_total, 150u);
        EXPECT_GT(r.res.stats.spawned, 0u);
        // the trails of the rings Cambium starts are trails like the others: they reach tips
        size_t at_tip = 0;
        for (const auto& t : r.res.trails) at_tip += t.reached_tip;
        EXPECT_GT(at_tip, r.res.stats.tips_total);
        if (seed == 2) {  // deterministic with the rings too
            const FlowRun b = run(test::random_tree(seed, o));
            EXPECT_EQ(b.res.stats.steps, r.res.stats.steps);
            EXPECT_EQ(b.res.stats.spawned, r.res.stats.spawned);
            EXPECT_EQ(b.res.stats.restarts, r.res.stats.restarts);
            ASSERT_EQ(b.res.trails.size(), r.res.trails.size());
            for (size_t i = 0; i < r.res.trails.size(); ++i) {
                ASSERT_EQ(b.res.trails[i].points.size(), r.res.trails[i].points.size());
                for (size_t k = 0; k < r.res.trails[i].points.size(); ++k)
                    ASSERT_EQ(b.res.trails[i].points[k].x, r.res.trails[i].points[k].x);
            }
        }
    }
}

// The same tree without Cambium's rings: the flow alone, as Table 1 leaves it (the cause
// the rings address: far fewer tips; no ring is started).
TEST(Flow, RandomTreeWithoutFeedingMissesTips) {
    test::RandomTreeOptions o;
    o.internodes = 300;
    flow::FlowParams p;
    p.feed_limbs = false;
    const FlowRun r = run(test::random_tree(1, o), p);
    print("random 300 seed 1, no feeding", r.res.stats);
    EXPECT_EQ(r.res.stats.spawned + r.res.stats.restarts, 0u);
    EXPECT_LT(r.res.stats.tips_reached, r.res.stats.tips_total);
}

// Crossing limbs whose surfaces touch (the crowns of real trees have them): a chain caught
// between the two must not split without end. The loop cap (kLoopCap in flow.cpp) stops
// such a loop as stalled. Here the uncapped chain grows to 430 particles and stops on its
// own (the 1,000-internode gen_tree.py seed 2 tree ran away to the 50,000 limit); capped,
// the peak is 202: the cap is hit and bounds it.
TEST(Flow, CrossingLimbsDoNotRunAway) {
    std::vector<nlohmann::json> in;
    in.push_back(internode(0, nullptr, {0, 0, 0}, {0, 0, 2}, 0.2, 0.15));
    in.push_back(internode(1, 0, {0, 0, 2}, {1, 0, 3}, 0.1, 0.08));
    in.push_back(internode(2, 0, {0, 0, 2}, {-1, 0, 3}, 0.1, 0.08));
    // from the tip of 1 back across 2, 0.12 from its axis: the two surfaces merge
    in.push_back(internode(3, 1, {1, 0, 3}, {-1, 0.03, 2.62}, 0.06, 0.04));
    const nlohmann::json doc = {{"skeleton", {{"internodes", in}}}, {"model", {{"type", "blobtree"}}}};
    for (bool feed : {true, false}) {
        flow::FlowParams p;
        p.feed_limbs = feed;
        p.max_steps = 4000;
        const FlowRun r = run(doc, p);
        print(feed ? "crossing limbs" : "crossing limbs, no rings", r.res.stats);
        std::printf("  loop cap hits %zu\n", r.res.stats.loop_cap_hits);
        EXPECT_FALSE(r.res.stats.particle_limit_hit);
        EXPECT_FALSE(r.res.stats.step_limit_hit);
        EXPECT_GE(r.res.stats.loop_cap_hits, 1u);
        EXPECT_LT(r.res.stats.particles, 300u);  // measured 202 (430 without the cap)
        if (feed) EXPECT_GE(r.res.stats.tips_reached, 2u);
    }
}

// Two twigs from one point whose ends are 0.008 apart (radius 0.02): one surface round two
// almost coincident axes, one cap. A tip not reached by a loop of its own counts as reached
// when its end lies within the tip radius of a reached tip's end (FlowStats::tips_shared).
// Here loops reach both of their own (tips_shared 0, printed); on the 1,000-internode
// benchmark tree twig 490 is the one the rule counts (bench_flow prints it).
TEST(Flow, CoincidentTwigsShareACap) {
    std::vector<nlohmann::json> in;
    in.push_back(internode(0, nullptr, {0, 0, 0}, {0, 0, 1.5}, 0.12, 0.08));
    in.push_back(internode(1, 0, {0, 0, 1.5}, {0.3, 0, 2.2}, 0.05, 0.02));
    in.push_back(internode(2, 0, {0, 0, 1.5}, {0.3, 0.008, 2.2}, 0.05, 0.02));
    in.push_back(internode(3, 0, {0, 0, 1.5}, {-0.3, 0, 2.3}, 0.06, 0.03));
    const nlohmann::json doc = {{"skeleton", {{"internodes", in}}}, {"model", {{"type", "blobtree"}}}};
    const FlowRun r = run(doc);
    print("coincident twigs", r.res.stats);
    std::printf("  tips shared %zu\n", r.res.stats.tips_shared);
    EXPECT_EQ(r.res.stats.tips_reached, r.res.stats.tips_total);
    EXPECT_LE(r.res.stats.tips_shared, 1u);
    EXPECT_TRUE(r.res.stats.unreached_tips.empty());
}

// Issue 27 part 4, "the flow by itself": "flow": {"fallbacks": false} turns every one of
// Cambium's additions off (rings on starved limbs and after stalls, forced relinks, the
// loop cap), so their counts are 0, on every species preset (seed 3, the model's bent axes
// as the engine passes them) and on the 1,000-internode benchmark tree (gen_tree.py seed
// 1, when ../shared/bench is there). The target, 95% of the tips by the flow
// alone, is NOT met (docs/flow.md#the-flow-by-itself: measured per tree, printed here);
// the floors below are the measured figures less a margin, to catch a regression. The
// flows are capped (max_particles 2,000, max_steps 3,000, a coarser setting than the
// defaults: without the loop cap a chain caught between touching limbs can split up to the
// particle limit, as the benchmark tree's does with FlowParams::limb_hysteresis_only), so
// the whole test stays within about 20 s on 2 cores.
TEST(Flow, PresetsAndBenchmarkTreeWithoutFallbacks) {
    struct Case {
        std::string name;
        nlohmann::json doc;
        double floor;  // tips reached / tips, measured (2026-12-24) less a margin
    };
    std::vector<Case> cases;
    const nlohmann::json presets = load("proto/species.json")["species"];
    // measured on the presets tuned to their habits (docs/species.md) with the blobtree v4
    // field at its defaults (eq 3, pcm_bulge 20): aspen 38/215, birch 50/279, alder 73/202,
    // maple 5/263, redcedar 12/454, redwood 33/407, poplar 55/165, fir 10/501, the
    // benchmark tree 169/583; the oak and mulberry rings stop on their trunks (0). (Field
    // v3, pcm_bulge 10: aspen 61, birch 69, alder 86, maple 37, redcedar 23, redwood 24,
    // poplar 76, fir 51; old presets: aspen 23/81, alder 29/87, poplar 72/95, fir 32/427.)
    const std::map<std::string, double> floors = {
        {"quaking-aspen", 0.15},   {"paper-birch", 0.15},      {"red-alder", 0.3},
        {"sugar-maple", 0.01},     {"eastern-redcedar", 0.02}, {"coast-redwood", 0.06},
        {"lombardy-poplar", 0.28}, {"douglas-fir", 0.015}};
    for (const auto& sp : presets) {
        const std::string name = sp["name"];
        cases.push_back({name, {{"species", name}, {"seed", 3}}, floors.count(name) ? floors.at(name) : 0.0});
    }
    const std::string gen = std::string(CAMBIUM_SOURCE_DIR) + "/../shared/bench/gen_tree.py";
    if (std::ifstream(gen).good()) {
        std::string skel;
        if (FILE* f = popen(("python3 " + gen + " 1000 --seed 1").c_str(), "r")) {
            char buf[65536];
            size_t n;
            while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) skel.append(buf, n);
            pclose(f);
        }
        if (!skel.empty()) cases.push_back({"gen_tree 1000 seed 1", {{"skeleton", nlohmann::json::parse(skel)}}, 0.25});
    } else {
        std::printf("no %s: the benchmark tree is left out\n", gen.c_str());
    }
    ASSERT_GE(cases.size(), 10u);
    for (const Case& c : cases) {
        SCOPED_TRACE(c.name);
        const auto s = spec::parse(c.doc);
        const auto sk = Skeleton::from_spec(s);
        const auto prog = model::build(sk, s.model);
        flow::FlowParams p;
        p.axes = model::internode_axes(sk, s.model);
        p.fallbacks = false;
        p.trails = false;
        p.max_particles = 2000;
        p.max_steps = 3000;
        const flow::FlowResult r = flow::simulate(*runtime(), prog, sk, p);
        const auto& st = r.stats;
        std::printf("%-22s without fallbacks: tips %zu/%zu (%.1f%%), steps %zu, particle-steps %.0f, %.2f s, crossings %.3g/m%s\n",
                    c.name.c_str(), st.tips_reached, st.tips_total, 100.0 * double(st.tips_reached) / double(st.tips_total),
                    st.steps, st.particle_steps, st.seconds, st.crossings_per_m,
                    st.particle_limit_hit ? " (particle limit)" : "");
        EXPECT_EQ(st.spawned, 0u);
        EXPECT_EQ(st.restarts, 0u);
        EXPECT_EQ(st.forced_relinks, 0u);
        EXPECT_EQ(st.loop_cap_hits, 0u);
        EXPECT_EQ(st.spawn_failed, 0u);
        EXPECT_GT(st.tips_total, 50u);
        EXPECT_GE(double(st.tips_reached), c.floor * double(st.tips_total));
    }
}

// FlowStats::lateral_crossings counts linked neighbours on a lateral whose angular order
// round its axis swaps. The two-branch tree's lateral leaves the trunk at a right angle:
// the ring's upward momentum turns into motion round it and its trails cross (docs/flow.md,
// Fig. 6); the Y fork's lateral leaves at 37 degrees and its trails mostly run along it.
// Measured: 0.58 and 0.11 per metre of lateral trail, with or without the fallbacks.
TEST(Flow, CrossingsOnLateralsAreCounted) {
    const FlowRun right = run(load("proto/examples/two-branch.json"));
    const FlowRun y = run(y_fork());
    for (const FlowRun* r : {&right, &y}) {
        std::printf("lateral crossings %zu over %.3g m: %.3g per m\n", r->res.stats.lateral_crossings,
                    r->res.stats.lateral_trail_length, r->res.stats.crossings_per_m);
        EXPECT_GT(r->res.stats.lateral_trail_length, 10.0);
        EXPECT_NEAR(r->res.stats.crossings_per_m,
                    double(r->res.stats.lateral_crossings) / r->res.stats.lateral_trail_length, 1e-12);
    }
    EXPECT_GT(right.res.stats.lateral_crossings, 20u);
    EXPECT_LT(y.res.stats.crossings_per_m, 0.3);
    EXPECT_GT(right.res.stats.crossings_per_m, 3 * y.res.stats.crossings_per_m);
    // the fallbacks change nothing on a tree the flow covers by itself
    flow::FlowParams p;
    p.fallbacks = false;
    const FlowRun right_alone = run(load("proto/examples/two-branch.json"), p);
    EXPECT_EQ(right_alone.res.stats.lateral_crossings, right.res.stats.lateral_crossings);
    EXPECT_EQ(right_alone.res.stats.tips_reached, right.res.stats.tips_total);
}

// Seed 000 Fig 5, "before and after relinking", on the real chain: the two-branch tree's
// ring reaches the lateral; at the first Table 1 cut that leaves loops of 3 particles or
// more (the first cuts pinch off single particles that stray onto the lateral) the loop
// straddling trunk and lateral (before) becomes loops of the same particles (after), with
// fewer links between limbs and a loop on the lateral alone. The doc figure
// (make_doc_images --only l, docs/flow.md) draws the same two snapshots.
TEST(FlowRelink, Fig5ACutSplitsTheStraddlingLoop) {
    std::vector<flow::ChainLoop> before, after;
    int calls = 0;
    flow::FlowParams p;
    p.on_relink = [&](const std::vector<flow::ChainLoop>& b, const std::vector<flow::ChainLoop>& a) {
        ++calls;
        for (const flow::ChainLoop& l : a)
            if (l.points.size() < 3) return false;
        before = b;
        after = a;
        return true;
    };
    const FlowRun r = run(load("proto/examples/two-branch.json"), p);
    ASSERT_GE(calls, 1);
    ASSERT_EQ(before.size(), 1u) << "no cut left loops of 3 particles or more";
    auto straddling = [](const flow::ChainLoop& l) {
        size_t n = 0;
        for (size_t i = 0; i < l.limbs.size(); ++i) n += l.limbs[i] != l.limbs[(i + 1) % l.limbs.size()];
        return n;
    };
    auto limbs_of = [](const flow::ChainLoop& l) { return std::set<int32_t>(l.limbs.begin(), l.limbs.end()); };
    size_t n_after = 0, cross_after = 0, single_limb_loops = 0;
    for (const flow::ChainLoop& l : after) {
        n_after += l.points.size();
        cross_after += straddling(l);
        single_limb_loops += limbs_of(l).size() == 1 && *limbs_of(l).begin() != 0;
    }
    std::printf("Fig 5: cut %d: before 1 loop of %zu particles on %zu limbs, %zu links between limbs; after %zu loops (",
                calls, before[0].points.size(), limbs_of(before[0]).size(), straddling(before[0]), after.size());
    for (const flow::ChainLoop& l : after) std::printf(" %zu", l.points.size());
    std::printf(" particles), %zu links between limbs; %zu relinks in the whole flow\n", cross_after, r.res.stats.relinks);
    EXPECT_GE(limbs_of(before[0]).size(), 2u);
    EXPECT_GE(after.size(), 2u);
    EXPECT_EQ(n_after, before[0].points.size());
    EXPECT_LT(cross_after, straddling(before[0]));
    EXPECT_GE(single_limb_loops, 1u) << "a loop on the lateral alone";
}

// Seed 000 section 5.1: "an initial tangential velocity component can cause the bark
// particles to simulate spiral bark, but it is currently unclear how such bark spins its
// way around a branching point." Measured on the two-branch tree (trunk along +z, radius
// 0.5 -> 0.3; lateral along +x from z 1.9): the trails' helix angle (between a trail
// segment and its limb's axis, signed by the turn about the axis, right-handed), weighted by
// length, on the trunk below the lateral, on the trunk above it and on the lateral, with
// the ring's tangential speed 0 and 1 (initial speed 2: atan(1 / 2) = 26.6 degrees at
// the start). docs/flow.md gives the figures.
TEST(Flow, SpiralThroughABranchPoint) {
    auto doc = load("proto/examples/two-branch.json");
    struct Angles {
        double below = 0, above = 0, lateral = 0;
    };
    auto measure = [&](double tangential) {
        flow::FlowParams p;
        p.tangential_speed = tangential;
        const FlowRun r = run(doc, p);
        double sum[3] = {0, 0, 0}, len[3] = {0, 0, 0};
        for (const auto& t : r.res.trails)
            for (size_t k = 0; k + 1 < t.points.size(); ++k) {
                const auto &a = t.points[k], &b = t.points[k + 1];
                const double m[3] = {0.5 * (a.x + b.x), 0.5 * (a.y + b.y), 0.5 * (a.z + b.z)};
                const double d[3] = {b.x - a.x, b.y - a.y, b.z - a.z};
                const double l = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                if (l < 1e-6) continue;
                int zone;
                double axial, turn;  // along the axis; round it (right-handed)
                if (m[0] > 0.9) {    // the lateral, axis +x through (0, 0, 1.9)
                    zone = 2;
                    axial = d[0];
                    const double ry = m[1], rz = m[2] - 1.9, rr = std::hypot(ry, rz);
                    turn = (ry * d[2] - rz * d[1]) / std::max(rr, 1e-9);
                } else if (m[2] < 1.4 || m[2] > 2.5) {  // the trunk, axis +z
                    zone = m[2] < 1.4 ? 0 : 1;
                    axial = d[2];
                    const double rr = std::hypot(m[0], m[1]);
                    turn = (m[0] * d[1] - m[1] * d[0]) / std::max(rr, 1e-9);
                } else {
                    continue;  // the junction itself
                }
                if (axial <= 0) continue;  // a trail running back: no helix
                sum[zone] += l * std::atan2(turn, axial) * 180 / M_PI;
                len[zone] += l;
            }
        Angles a;
        a.below = len[0] > 0 ? sum[0] / len[0] : 0;
        a.above = len[1] > 0 ? sum[1] / len[1] : 0;
        a.lateral = len[2] > 0 ? sum[2] / len[2] : 0;
        std::printf("tangential speed %g: helix angle %.1f deg on the trunk below the lateral, %.1f above it, %.1f on the "
                    "lateral (trail length %.1f / %.1f / %.1f); tips %zu/%zu\n",
                    tangential, a.below, a.above, a.lateral, len[0], len[1], len[2], r.res.stats.tips_reached,
                    r.res.stats.tips_total);
        EXPECT_GT(len[0], 1.0);
        EXPECT_GT(len[1], 1.0);
        EXPECT_GT(len[2], 1.0);
        return a;
    };
    const Angles straight = measure(0), spiral = measure(1);
    EXPECT_LT(std::fabs(straight.below), 3.0);
    EXPECT_LT(std::fabs(straight.above), 3.0);
    EXPECT_GT(spiral.below, 5.0) << "the ring's turn makes a right-handed helix up the trunk";
    EXPECT_GT(spiral.above, 2.0) << "and it goes on past the branching point";
}

// Batch admission (POST /v1/batches): the work a batch may cost before any compute is
// bounded and charged before it is done: one spec::ParseBudget per batch (L-system
// expansions, turtle drawings, skeletons), derivations shared by texts that differ only
// in what the turtle reads, the distinct trees' estimated voxels, the scene's estimated
// leaves, and the planner's threads, queue and deadline.
#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <string>
#include <thread>

#include "batch/forest.hpp"
#include "batch/planner.hpp"
#include "core/cancel.hpp"
#include "core/problem.hpp"
#include "spec/spec.hpp"

namespace cambium::batch {
namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

const Engine& engine() {
    static Engine e(compute::Runtime::create());
    return e;
}

// The review's spec: one drawn internode, and a derivation of 2^iterations modules whose
// every rewrite evaluates a condition of `terms` terms.
json heavy(int iterations, double angle = 25.7, int terms = 60) {
    std::string expr = "x";
    for (int i = 1; i < terms; ++i) expr += "+x";
    return {{"lsystem",
             {{"axiom", "F A(1)"},
              {"productions", {"A(x) : " + expr + " > 0 -> A(x)A(x)"}},
              {"iterations", iterations},
              {"turtle", {{"step", 0.5}, {"angle", angle}, {"width", 0.2}}}}},
            {"mesh", {{"voxel_size", 0.02}}}};
}

json copies(int n, int iterations) {
    json trees = json::array();
    for (int i = 0; i < n; ++i) trees.push_back({{"spec", heavy(iterations, 20 + 0.001 * i)}});
    return {{"trees", trees}};
}

Problem problem_of(const json& doc, const ForestLimits& lim, size_t* work = nullptr) {
    try {
        plan_forest(doc, engine(), lim, {}, work);
    } catch (const Problem& p) {
        return p;
    }
    return Problem(0, "", "", "no problem");
}

TEST(Admission, CopiesThatDifferOnlyInTheTurtleExpandOnce) {
    size_t one = 0, many = 0;
    plan_forest(copies(1, 12), engine(), {}, {}, &one);
    const ForestPlan plan = plan_forest(copies(200, 12), engine(), {}, {}, &many);
    EXPECT_EQ(plan.trees.size(), 1u);  // the same skeleton: one tree
    EXPECT_EQ(plan.instances.size(), 200u);
    // 199 more drawings of the one turtle module (F: the A modules only rewrite) and one
    // internode each, no expansion.
    const size_t per_copy = spec::kTurtleWorkPerModule + spec::kDrawnWorkPerInternode;
    EXPECT_EQ(many, one + 199 * per_copy) << "one " << one << ", 200 copies " << many;
    EXPECT_GT(one, size_t(1) << 12);  // the expansion itself was charged
}

TEST(Admission, ADeterministicSystemSharesItsDerivationAcrossSeeds) {
    json a = heavy(10), b = heavy(10);
    b["lsystem"]["seed"] = 99;  // no stochastic production: the seed changes nothing
    size_t w1 = 0, w2 = 0;
    plan_forest({{"trees", {{{"spec", a}}}}}, engine(), {}, {}, &w1);
    plan_forest({{"trees", {{{"spec", a}}, {{"spec", b}}}}}, engine(), {}, {}, &w2);
    EXPECT_LT(w2, w1 + w1 / 10) << w1 << " " << w2;
    // A stochastic one does not.
    json s = {{"lsystem",
               {{"axiom", "A"},
                {"productions", {"A -> F[+A]A : 0.5", "A -> F[-A]A : 0.5"}},
                {"iterations", 8}}}};
    json s2 = s;
    s2["lsystem"]["seed"] = 7;
    size_t v1 = 0, v2 = 0;
    plan_forest({{"trees", {{{"spec", s}}}}}, engine(), {}, {}, &v1);
    plan_forest({{"trees", {{{"spec", s}}, {{"spec", s2}}}}}, engine(), {}, {}, &v2);
    EXPECT_GT(v2, v1 + v1 / 2) << v1 << " " << v2;
}

TEST(Admission, TheBatchWorkBudgetIsA422NamingTheTreeBeforeTheWork) {
    size_t one = 0;
    plan_forest({{"trees", {{{"spec", heavy(12)}}}}}, engine(), {}, {}, &one);
    ForestLimits lim;
    lim.max_work = one * 5 / 2;  // two derivations fit, the third does not
    json trees = json::array();
    for (int i = 0; i < 4; ++i) {
        json h = heavy(12);
        h["lsystem"]["defines"] = {{"k", i}};  // another derivation each (the memo cannot share it)
        trees.push_back({{"spec", h}});
    }
    size_t work = 0;
    const Problem p = problem_of({{"trees", trees}}, lim, &work);
    EXPECT_EQ(p.status, 422);
    EXPECT_EQ(p.type, "limit-exceeded");
    EXPECT_EQ(p.pointer, "/trees/2/spec/lsystem") << p.detail;
    EXPECT_NE(p.detail.find("--max-batch-work"), std::string::npos) << p.detail;
    EXPECT_NE(p.detail.find(std::to_string(lim.max_work)), std::string::npos) << p.detail;

    // Skeletons count too: 2 explicit internodes each.
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/two-branch.json");
    json tb = json::parse(f);
    ForestLimits small;
    small.max_work = 3 * 2 * spec::kSkeletonWorkPerInternode;
    json four = json::array();
    for (int i = 0; i < 4; ++i) {
        json t = tb;
        t["mesh"]["voxel_size"] = 0.05 + 0.001 * i;
        four.push_back({{"spec", t}});
    }
    const Problem q = problem_of({{"trees", four}}, small);
    EXPECT_EQ(q.status, 422);
    EXPECT_EQ(q.pointer, "/trees/3/spec/skeleton/internodes") << q.detail;
}

TEST(Admission, TheBatchCostLimitIsA422NamingTheTree) {
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/two-branch.json");
    json tb = json::parse(f);
    tb["mesh"]["voxel_size"] = 0.01;
    const double one = spec::estimate_voxels(spec::parse(tb).internodes, 0.01);
    ForestLimits lim;
    lim.max_cost = one * 2.5;
    json trees = json::array();
    for (int i = 0; i < 3; ++i) {
        json t = tb;
        t["skeleton"]["internodes"][1]["tip_radius"] = 0.1 - 0.001 * i;  // three distinct trees
        trees.push_back({{"spec", t}});
    }
    const Problem p = problem_of({{"trees", trees}}, lim);
    EXPECT_EQ(p.status, 422);
    EXPECT_EQ(p.type, "limit-exceeded");
    EXPECT_EQ(p.pointer, "/trees/2") << p.detail;
    EXPECT_NE(p.detail.find("--max-batch-cost"), std::string::npos) << p.detail;
    lim.max_cost = one * 3.5;
    EXPECT_EQ(problem_of({{"trees", trees}}, lim).status, 0);
}

// Trees keep their leaves (the same key as POST /v1/meshes of the spec), and the scene's
// leaves, each tree's estimated leaves times its placements, are bounded before any
// geometry: past --max-scene-leaves, 422 limit-exceeded at the tree that crosses it.
// "foliage": {"enabled": false} (in "defaults" or a tree's spec) takes them off.
TEST(Admission, TheSceneLeafLimitIsA422NamingTheTree) {
    const json birch = {{"species", "paper-birch"}, {"seed", 1}, {"lsystem", {{"iterations", 5}}}};
    const ForestPlan one = plan_forest({{"trees", {{{"spec", birch}}}}}, engine());
    ASSERT_EQ(one.trees.size(), 1u);
    const double leaves = one.trees[0].leaves;
    EXPECT_GT(leaves, 100) << "the birch's estimated leaves";
    EXPECT_TRUE(one.trees[0].spec->foliage.enabled);
    EXPECT_EQ(one.trees[0].key.key, engine().key_for(spec::parse(birch), Format::glb).key);
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/two-branch.json");
    const json tb = json::parse(f);  // a bare skeleton: no leaves
    const json trees = {{{"spec", birch}},
                        {{"spec", birch}, {"position", {5, 0, 0}}, {"scale", 1.2}},
                        {{"spec", tb}},
                        {{"spec", birch}, {"rotation_z", 90}}};
    ForestLimits lim;
    lim.max_scene_leaves = leaves * 2.5;  // two placements fit, the third does not
    const Problem p = problem_of({{"trees", trees}}, lim);
    EXPECT_EQ(p.status, 422);
    EXPECT_EQ(p.type, "limit-exceeded");
    EXPECT_EQ(p.pointer, "/trees/3") << p.detail;
    EXPECT_NE(p.detail.find("--max-scene-leaves"), std::string::npos) << p.detail;
    EXPECT_NE(p.detail.find("/trees/0/spec"), std::string::npos) << p.detail;  // where its spec is
    EXPECT_NE(p.detail.find("x 3 placements"), std::string::npos) << p.detail;
    // Without leaves the same forest plans; so does it with room for three placements.
    json bare = {{"defaults", {{"foliage", {{"enabled", false}}}}}, {"trees", trees}};
    EXPECT_EQ(problem_of(bare, lim).status, 0);
    const ForestPlan wood = plan_forest(bare, engine(), lim);
    EXPECT_EQ(wood.trees[0].leaves, 0);
    EXPECT_NE(wood.trees[0].key.key, one.trees[0].key.key);
    lim.max_scene_leaves = leaves * 3.5;
    EXPECT_EQ(problem_of({{"trees", trees}}, lim).status, 0);
    // The default limit takes this small forest.
    EXPECT_EQ(problem_of({{"trees", trees}}, ForestLimits{}).status, 0);
}

TEST(Admission, ACancelledPlanStopsInsideTheExpansion) {
    // 2^20 modules: the check turns true after the expansion has begun (its first polls
    // are before the tree and between the first steps).
    int polls = 0;
    EXPECT_THROW(plan_forest(copies(1, 20), engine(), {}, [&] { return ++polls > 12; }), Cancelled);
    EXPECT_EQ(polls, 13);
}

TEST(Admission, ThePlannerAnswersPlansProblemsTimeoutsAndAFullQueue) {
    PlannerOptions po;
    po.threads = 1;
    po.max_queued = 2;
    po.deadline_s = 30;
    {
        Planner planner(po, engine(), {});
        const PlanResult r = planner.plan(std::make_shared<const json>(copies(3, 8)));
        ASSERT_TRUE(r.plan);
        EXPECT_EQ(r.plan->instances.size(), 3u);
        EXPECT_GT(r.work, 0u);
        try {
            planner.plan(std::make_shared<const json>(json{{"trees", 1}}));
            ADD_FAILURE() << "no problem";
        } catch (const Problem& p) {
            EXPECT_EQ(p.status, 422);
            EXPECT_EQ(p.pointer, "/trees");
        }
    }
    {
        // A deadline shorter than the plan: 503 planning-timeout, and the planner is free
        // again afterwards (the abandoned plan was stopped, not left running).
        po.deadline_s = 0.05;
        Planner planner(po, engine(), {});
        try {
            planner.plan(std::make_shared<const json>(copies(1, 20)));
            ADD_FAILURE() << "no timeout";
        } catch (const Problem& p) {
            EXPECT_EQ(p.status, 503);
            EXPECT_EQ(p.type, "planning-timeout");
        }
        for (int i = 0; i < 200 && planner.queued() != 0; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
        EXPECT_EQ(planner.queued(), 0u);
    }
    {
        // A full queue: with the only thread busy on a long plan and max_queued 2, the
        // third caller is refused at once.
        po.deadline_s = 30;
        po.max_queued = 2;
        Planner planner(po, engine(), {});
        std::thread a([&] { try { planner.plan(std::make_shared<const json>(copies(1, 20))); } catch (...) {} });
        std::thread b([&] { try { planner.plan(std::make_shared<const json>(copies(1, 20))); } catch (...) {} });
        while (planner.queued() < 2) std::this_thread::yield();
        try {
            planner.plan(std::make_shared<const json>(copies(1, 4)));
            ADD_FAILURE() << "not refused";
        } catch (const Problem& p) {
            EXPECT_EQ(p.status, 503);
            EXPECT_EQ(p.type, "overloaded");
        }
        a.join();
        b.join();
    }
}

}  // namespace
}  // namespace cambium::batch

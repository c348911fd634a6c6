// The batch layer: forest plans (validation with pointers, dedup, transforms), the device
// scheduler (placement by throughput, stealing, cancellation) and the operation manager
// (progress, dedup against the cache, cancel, persistence and resume), in-process.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>
#include <thread>

#include "core/sha256.hpp"
#include "batch/batches.hpp"
#include "batch/forest.hpp"
#include "batch/scheduler.hpp"
#include "core/problem.hpp"
#include "encode/encode.hpp"
#include "skeleton/skeleton.hpp"
#include "support/mesh_check.hpp"

namespace cambium::batch {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const Engine& engine() {
    static Engine e(compute::Runtime::create());
    return e;
}

json two_branch(double voxel = 0.05) {
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/two-branch.json");
    json j = json::parse(f);
    j["mesh"]["voxel_size"] = voxel;
    return j;
}

// The problem plan_forest throws for doc (status 0 when it does not throw).
Problem problem_of(const json& doc, const ForestLimits& lim = {}) {
    try {
        plan_forest(doc, engine(), lim);
    } catch (const Problem& p) {
        return p;
    }
    return Problem(0, "", "", "no problem");
}

TEST(Forest, DedupBySpecTextAndByRequest) {
    json tb = two_branch();
    json tb_spelled_out = tb;  // the same tree with a default written out: another text, same request
    tb_spelled_out["mesh"]["uv"] = "blend";
    json doc = {{"specs", {{"tb", tb}}},
                {"trees",
                 {{{"species", "quaking-aspen"}, {"seed", 1}},
                  {{"species", "quaking-aspen"}, {"seed", 1}, {"position", {1, 2, 0}}},
                  {{"species", "quaking-aspen"}, {"seed", 2}},
                  {{"spec", tb}},
                  {{"spec", "tb"}, {"rotation_z", 45}},
                  {{"spec", tb_spelled_out}, {"scale", 2}}}}};
    const ForestPlan plan = plan_forest(doc, engine());
    ASSERT_EQ(plan.instances.size(), 6u);
    ASSERT_EQ(plan.trees.size(), 3u);
    EXPECT_EQ(plan.trees[0].instances, 2u);
    EXPECT_EQ(plan.trees[1].instances, 1u);
    EXPECT_EQ(plan.trees[2].instances, 3u);
    EXPECT_EQ(plan.instances[4].tree, 2u);
    EXPECT_EQ(plan.instances[5].tree, 2u);
    EXPECT_EQ(plan.trees[0].pointer, "/trees/0");
    EXPECT_EQ(plan.trees[2].pointer, "/trees/3/spec");
    std::set<std::string> requests;
    for (const auto& t : plan.trees) {
        requests.insert(t.key.request);
        EXPECT_GT(t.cost, 0);
        EXPECT_EQ(t.key.key, engine().key_for(*t.spec, Format::glb).key);
    }
    EXPECT_EQ(requests.size(), 3u);
    // defaults are merged under each spec: another voxel size is another tree
    doc["defaults"] = {{"mesh", {{"voxel_size", 0.08}}}};
    const ForestPlan coarse = plan_forest(doc, engine());
    ASSERT_EQ(coarse.trees.size(), 3u);
    EXPECT_NE(coarse.trees[0].key.request, plan.trees[0].key.request);
    EXPECT_EQ(coarse.trees[0].spec->mesh.voxel_size, 0.08);
    EXPECT_EQ(coarse.trees[2].spec->mesh.voxel_size, 0.05);  // the spec's own value wins
}

TEST(Forest, TheExampleForestPlans) {
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/batches/forest.json");
    const ForestPlan plan = plan_forest(json::parse(f), engine());
    EXPECT_EQ(plan.name, "grove");
    EXPECT_EQ(plan.instances.size(), 6u);
    EXPECT_EQ(plan.trees.size(), 4u);  // aspen 1 (twice), aspen 2, maple, two-branch (twice)
    for (const auto& t : plan.trees) EXPECT_EQ(t.spec->mesh.voxel_size, 0.03);
}

TEST(Forest, ErrorsNameTheirPointer) {
    const json tb = two_branch();
    json bad_inner = tb;
    bad_inner["skeleton"]["internodes"][1]["base_radius"] = -1;
    const json shear = {{1, 0.5, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}};
    const json mirror = {{-1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}};
    json tb_drc = tb;
    tb_drc["format"] = "drc";
    const struct {
        json doc;
        const char* pointer;
    } cases[] = {
        {json::array(), ""},
        {json::object(), "/trees"},
        {{{"trees", json::array()}}, "/trees"},
        {{{"trees", {{{"spec", tb}}}}, {"colour", 1}}, "/colour"},
        {{{"trees", {{{"spec", tb}, {"colour", 1}}}}}, "/trees/0/colour"},
        {{{"trees", {{{"spec", tb}, {"species", "quaking-aspen"}}}}}, "/trees/0"},
        {{{"trees", {json::object()}}}, "/trees/0"},
        {{{"trees", {{{"spec", tb}}, {{"spec", "oak"}}}}}, "/trees/1/spec"},
        {{{"trees", {{{"spec", tb}, {"seed", 3}}}}}, "/trees/0/seed"},
        {{{"trees", {{{"spec", bad_inner}}}}}, "/trees/0/spec/skeleton/internodes/1/base_radius"},
        {{{"specs", {{"oak", bad_inner}}}, {"trees", {{{"spec", "oak"}}}}}, "/specs/oak/skeleton/internodes/1/base_radius"},
        {{{"trees", {{{"species", "no-such-tree"}}}}}, "/trees/0/species"},
        {{{"trees", {{{"spec", tb}, {"transform", shear}}}}}, "/trees/0/transform"},
        {{{"trees", {{{"spec", tb}, {"transform", mirror}}}}}, "/trees/0/transform"},
        {{{"trees", {{{"spec", tb}, {"transform", {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 1, 0}, {0, 0, 0, 1}}}}}}},
         "/trees/0/transform/2"},
        {{{"trees", {{{"spec", tb}, {"transform", shear}, {"scale", 2}}}}}, "/trees/0/scale"},
        {{{"trees", {{{"spec", tb}, {"position", {0, "1", 0}}}}}}, "/trees/0/position/1"},
        {{{"trees", {{{"spec", tb}, {"position", {0, 1e9, 0}}}}}}, "/trees/0/position/1"},
        {{{"trees", {{{"spec", tb}, {"scale", -1}}}}}, "/trees/0/scale"},
        {{{"trees", {{{"spec", tb}, {"scale", {1, 0, 1}}}}}}, "/trees/0/scale/1"},
        {{{"trees", {{{"spec", tb}, {"rotation_z", "north"}}}}}, "/trees/0/rotation_z"},
        {{{"trees", {{{"spec", tb_drc}}}}}, "/trees/0/spec/format"},
        {{{"defaults", {{"thumbnail", true}}}, {"trees", {{{"spec", tb}}}}}, "/trees/0/spec/thumbnail"},
        {{{"defaults", {{"lod", "fast"}}}, {"trees", {{{"spec", tb}}}}}, "/trees/0/spec/lod"},
        {{{"defaults", 3}, {"trees", {{{"spec", tb}}}}}, "/defaults"},
        {{{"name", 3}, {"trees", {{{"spec", tb}}}}}, "/name"},
    };
    for (const auto& c : cases) {
        const Problem p = problem_of(c.doc);
        EXPECT_EQ(p.status, 422) << c.doc.dump().substr(0, 300);
        EXPECT_EQ(p.pointer, c.pointer) << p.detail << " for " << c.doc.dump().substr(0, 300);
    }
    ForestLimits lim;
    lim.max_instances = 2;
    Problem p = problem_of({{"trees", {{{"spec", tb}}, {{"spec", tb}}, {{"spec", tb}}}}}, lim);
    EXPECT_EQ(p.type, "limit-exceeded");
    EXPECT_EQ(p.pointer, "/trees");
    lim = {};
    lim.max_unique_trees = 1;
    p = problem_of({{"trees", {{{"spec", tb}}, {{"spec", tb}}, {{"species", "sugar-maple"}}}}}, lim);
    EXPECT_EQ(p.type, "limit-exceeded");
    EXPECT_EQ(p.pointer, "/trees/2");
}

// Random rotations, scales and translations: a "transform" matrix decomposes to the TRS
// that made it, and position / rotation_z / scale give the matrix they mean.
TEST(Forest, TransformsRoundTripThroughTrs) {
    const unsigned seed = std::random_device{}();
    std::printf("seed %u\n", seed);
    std::mt19937 rng(seed);
    std::normal_distribution<double> n01;
    std::uniform_real_distribution<double> u(0.2, 3.0), t(-50, 50);
    for (int i = 0; i < 200; ++i) {
        double q[4] = {n01(rng), n01(rng), n01(rng), n01(rng)};
        const double qn = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        for (double& c : q) c /= qn;
        if (q[3] < 0)
            for (double& c : q) c = -c;
        const double s[3] = {u(rng), u(rng), u(rng)}, tr[3] = {t(rng), t(rng), t(rng)};
        const double x = q[0], y = q[1], z = q[2], w = q[3];
        const double r[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)},
                                {2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)},
                                {2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)}};
        std::array<double, 16> m{};
        for (int a = 0; a < 3; ++a) {
            for (int b = 0; b < 3; ++b) m[size_t(4 * a + b)] = r[a][b] * s[b];
            m[size_t(4 * a + 3)] = tr[a];
        }
        m[15] = 1;
        encode::Placement p;
        std::string why;
        ASSERT_TRUE(decompose(m, p, why)) << why << " seed " << seed;
        double sign = p.rotation[3] < 0 ? -1 : 1;  // q and -q are one rotation
        for (int k = 0; k < 4; ++k) EXPECT_NEAR(sign * p.rotation[size_t(k)], q[k], 1e-5) << "seed " << seed;
        for (int k = 0; k < 3; ++k) {
            EXPECT_NEAR(p.scale[size_t(k)], s[k], 1e-5 * s[k]) << "seed " << seed;
            EXPECT_NEAR(p.translation[size_t(k)], tr[k], 1e-5) << "seed " << seed;
        }
    }
    // position + rotation_z + scale -> matrix
    const ForestPlan plan = plan_forest(
        {{"trees", {{{"spec", two_branch()}, {"position", {1, 2, 3}}, {"rotation_z", 90}, {"scale", {2, 3, 4}}}}}},
        engine());
    const auto& m = plan.instances[0].matrix;
    const double want[16] = {0, -3, 0, 1, 2, 0, 0, 2, 0, 0, 4, 3, 0, 0, 0, 1};
    for (int k = 0; k < 16; ++k) EXPECT_NEAR(m[size_t(k)], want[k], 1e-12) << k;
    EXPECT_NEAR(plan.instances[0].placement.rotation[2], std::sqrt(0.5), 1e-7);
}

TEST(Forest, DecomposeRejectsShearMirrorsProjectionsAndZeroScale) {
    encode::Placement p;
    std::string why;
    std::array<double, 16> id{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    EXPECT_TRUE(decompose(id, p, why));
    auto m = id;
    m[1] = 0.3;  // shear
    EXPECT_FALSE(decompose(m, p, why));
    EXPECT_NE(why.find("orthogonal"), std::string::npos) << why;
    m = id;
    m[10] = -1;  // mirror
    EXPECT_FALSE(decompose(m, p, why));
    m = id;
    m[14] = 0.5;  // projective
    EXPECT_FALSE(decompose(m, p, why));
    m = id;
    m[0] = m[4] = m[8] = 0;  // a zero column
    EXPECT_FALSE(decompose(m, p, why));
}

// ---- scheduler

// A condition tasks signal: wait() returns once pred() holds (false after 30 s), woken
// by every notify(). The tasks change what pred() reads (atomics) before notifying.
struct Signal {
    std::mutex mu;
    std::condition_variable cv;
    void notify() {
        std::lock_guard<std::mutex> lk(mu);
        cv.notify_all();
    }
    template <class Pred>
    bool wait(Pred pred) {
        std::unique_lock<std::mutex> lk(mu);
        return cv.wait_for(lk, std::chrono::seconds(30), pred);
    }
};

// Two devices, the second slow by construction, not by timing: a task on device 1 does
// not finish until every other task has (and the tasks on device 0 wait until device 1
// has started one, so it does take one). Device 1 gets tasks queued (at submission
// neither is measured: they share the work), so device 0 can finish the 39 others only
// by taking device 1's queue. Device 1's one task then lasts longer than all of device
// 0's together, so its measured throughput is the lower one.
TEST(Scheduler, SpreadsByMeasuredThroughputAndSteals) {
    Scheduler s({"fast", "slow"}, {1, 1});
    std::atomic<int> ran[2] = {0, 0};
    std::vector<std::atomic<int>> runs(40);
    std::atomic<int> finished{0};
    std::atomic<bool> slow_started{false};
    Signal sig;
    for (int i = 0; i < 40; ++i) {
        Scheduler::Task t;
        t.cost = 1;
        t.run = [&, i](size_t d) {
            if (d == 1) {
                slow_started = true;
                sig.notify();
                EXPECT_TRUE(sig.wait([&] { return finished.load() == 39; }))
                    << "device 0 did not take device 1's queue: " << finished.load() << " finished";
            } else {
                EXPECT_TRUE(sig.wait([&] { return slow_started.load(); })) << "device 1 never started a task";
            }
            ++ran[d];
            ++runs[size_t(i)];
            ++finished;
            sig.notify();
        };
        s.submit(std::move(t));
    }
    ASSERT_TRUE(sig.wait([&] { return finished.load() == 40; })) << finished.load();
    for (auto& r : runs) EXPECT_EQ(r.load(), 1);  // each task exactly once
    EXPECT_EQ(ran[0].load(), 39);
    EXPECT_EQ(ran[1].load(), 1);
    // The counters are updated under the scheduler's lock after run() returns.
    const auto done = [&] {
        const auto st = s.stats();
        return st[0].tasks + st[1].tasks == 40;
    };
    for (int k = 0; k < 30000 && !done(); ++k) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    const auto st = s.stats();
    ASSERT_EQ(st.size(), 2u);
    EXPECT_TRUE(st[0].measured && st[1].measured);
    EXPECT_GT(st[0].throughput, st[1].throughput);
    EXPECT_EQ(st[0].tasks, 39u);
    EXPECT_EQ(st[1].tasks, 1u);
    EXPECT_GE(st[0].stolen, 1u) << "device 1 had tasks queued that device 0 ran";
    EXPECT_EQ(st[0].queued + st[1].queued, 0u);
    std::printf("fast: %llu tasks (%llu stolen), %.0f/s; slow: %llu tasks (%llu stolen), %.0f/s\n",
                (unsigned long long)st[0].tasks, (unsigned long long)st[0].stolen, st[0].throughput,
                (unsigned long long)st[1].tasks, (unsigned long long)st[1].stolen, st[1].throughput);
}

TEST(Scheduler, CancelGroupDropsQueuedTasksAndShutdownCancelsTheRest) {
    Scheduler s({"only"}, {1});
    std::mutex mu;
    std::condition_variable cv;
    bool release = false;
    std::atomic<int> ran1{0}, ran2{0}, cancelled2{0}, cancelled3{0};
    Signal sig;
    Scheduler::Task blocker;
    blocker.group = 9;
    blocker.run = [&](size_t) {
        std::unique_lock<std::mutex> lk(mu);
        cv.wait(lk, [&] { return release; });
    };
    s.submit(std::move(blocker));
    for (int i = 0; i < 5; ++i) {
        Scheduler::Task a, b;
        a.group = 1;
        a.run = [&](size_t) {
            ++ran1;
            sig.notify();
        };
        b.group = 2;
        b.run = [&](size_t) { ++ran2; };
        b.cancel = [&] { ++cancelled2; };
        s.submit(std::move(a));
        s.submit(std::move(b));
    }
    EXPECT_EQ(s.cancel_group(2), 5u);
    EXPECT_EQ(cancelled2.load(), 5);
    {
        std::lock_guard<std::mutex> lk(mu);
        release = true;
    }
    cv.notify_all();
    EXPECT_TRUE(sig.wait([&] { return ran1.load() == 5; })) << ran1.load();
    EXPECT_EQ(ran2.load(), 0);
    // shutdown: queued tasks are cancelled, not run
    {
        std::lock_guard<std::mutex> lk(mu);
        release = false;
    }
    Scheduler::Task block2;
    block2.run = [&](size_t) {
        std::unique_lock<std::mutex> lk(mu);
        cv.wait_for(lk, std::chrono::milliseconds(200), [&] { return release; });
    };
    s.submit(std::move(block2));
    for (int i = 0; i < 3; ++i) {
        Scheduler::Task c;
        c.run = [&](size_t) { ADD_FAILURE() << "ran after shutdown"; };
        c.cancel = [&] { ++cancelled3; };
        s.submit(std::move(c));
    }
    s.shutdown();
    EXPECT_EQ(cancelled3.load(), 3);
}

// ---- operations

// A compute that makes a small valid .glb per tree (an octahedron scaled by the tree's
// internode count), can be held back, and counts its calls.
struct FakeCompute {
    std::mutex mu;
    std::condition_variable cv;
    bool hold = false;
    std::atomic<int> calls{0};
    int entered = 0;  // calls begun (held or not), guarded by mu
    cache::Entry operator()(size_t, const spec::TreeSpec& s, const RequestKey& k, const CancelCheck&) {
        {
            std::unique_lock<std::mutex> lk(mu);
            ++entered;
            cv.notify_all();
            cv.wait(lk, [&] { return !hold; });
        }
        ++calls;
        TriMesh m;
        const float r = float(s.internodes.size());
        m.positions = {r, 0, 0, -r, 0, 0, 0, r, 0, 0, -r, 0, 0, 0, r, 0, 0, -r};
        m.normals = {1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1};
        m.indices = {0, 2, 4, 2, 1, 4, 1, 3, 4, 3, 0, 4, 2, 0, 5, 1, 2, 5, 3, 1, 5, 0, 3, 5};
        spec::Draco d;
        cache::Entry e;
        e.bytes = std::make_shared<const std::vector<uint8_t>>(encode::encode_glb(m, d, 0.01));
        e.meta = {{"key", k.key}, {"format", "glb"}, {"vertices", 6}, {"triangles", 8}};
        return e;
    }
    // Waits (at most 30 s) until n calls have begun; whether they did.
    bool wait_entered(int n) {
        std::unique_lock<std::mutex> lk(mu);
        return cv.wait_for(lk, std::chrono::seconds(30), [&] { return entered >= n; });
    }
    void set_hold(bool h) {
        {
            std::lock_guard<std::mutex> lk(mu);
            hold = h;
        }
        cv.notify_all();
    }
};

struct Dirs {
    fs::path root = fs::temp_directory_path() / ("cambium-batch-test-" + std::to_string(::getpid()) + "-" +
                                                 std::to_string(std::random_device{}()));
    Dirs() { fs::create_directories(root); }
    ~Dirs() { fs::remove_all(root); }
    std::string cache() const { return (root / "cache").string(); }
    std::string ops() const { return (root / "ops").string(); }
};

BatchOptions opts(const std::string& dir) {
    BatchOptions o;
    o.dir = dir;
    return o;
}

cache::Options store_opts(const std::string& dir) {
    cache::Options o;
    o.dir = dir;
    return o;
}

json wait_done(BatchManager& m, const std::string& id, std::vector<uint64_t>* progress = nullptr) {
    for (int k = 0; k < 6000; ++k) {
        const json op = *m.get(id);
        if (progress) progress->push_back(op["metadata"]["progress"]["done"].get<uint64_t>());
        if (op["done"].get<bool>()) return op;
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    ADD_FAILURE() << "operation " << id << " not done";
    return *m.get(id);
}

std::string id_of(const json& op) { return op["name"].get<std::string>().substr(11); }

json forest(int copies) {
    json trees = json::array();
    for (int i = 0; i < copies; ++i) {
        trees.push_back({{"species", "quaking-aspen"}, {"seed", 1}, {"position", {i, 0, 0}}});
        trees.push_back({{"species", "quaking-aspen"}, {"seed", 2}, {"position", {i, 5, 0}}});
        trees.push_back({{"spec", two_branch()}, {"position", {i, 10, 0}}, {"rotation_z", 30 * i}});
    }
    return {{"name", "test"}, {"trees", trees}};
}

TEST(Operations, DedupProgressCacheHitsAndOutputs) {
    Dirs dirs;
    cache::Store store(store_opts(dirs.cache()));
    FakeCompute fake;
    BatchManager m(opts(dirs.ops()), store, {&engine()}, std::ref(fake));
    std::vector<uint64_t> progress;
    const json first = wait_done(m, id_of(m.submit(forest(4))), &progress);
    ASSERT_TRUE(first.contains("response")) << first.dump();
    EXPECT_EQ(fake.calls.load(), 3);  // 12 instances, 3 distinct trees
    const json& md = first["metadata"];
    EXPECT_EQ(md["state"], "SUCCEEDED");
    EXPECT_EQ(md["progress"]["done"], 12);
    EXPECT_EQ(md["progress"]["total"], 12);
    EXPECT_EQ(md["unique_trees"], 3);
    EXPECT_EQ(md["computed"], 3);
    EXPECT_EQ(md["cache_hits"], 0);
    EXPECT_GT(md["bytes"].get<uint64_t>(), 0u);
    for (size_t i = 1; i < progress.size(); ++i) EXPECT_GE(progress[i], progress[i - 1]);
    const json& resp = first["response"];
    EXPECT_EQ(resp["instances"], 12);
    EXPECT_EQ(resp["trees"].size(), 3u);
    // The fake's trees have no leaves: nor has the scene (its encoder counts them).
    EXPECT_EQ(resp["foliage"], json({{"leaves", 0}, {"leaf_meshes", 0}, {"triangles", 0}})) << resp.dump();
    // manifest and scene are cache entries named by the response
    auto key_of = [](const std::string& asset) { return asset.substr(11, 64); };
    auto man = store.get(key_of(resp["manifest"]));
    ASSERT_TRUE(man);
    const json manifest = json::parse(man->bytes->begin(), man->bytes->end());
    EXPECT_EQ(manifest["instances"].size(), 12u);
    EXPECT_EQ(manifest["instances"][1]["asset"], resp["trees"][manifest["instances"][1]["tree"].get<size_t>()]);
    EXPECT_EQ(manifest["instances"][2]["transform"][0][3], 0);
    EXPECT_EQ(manifest["instances"][5]["transform"][1][3], 10);
    auto scene = store.get(key_of(resp["scene"]));
    ASSERT_TRUE(scene);
    const auto parts = encode::split_glb(*scene->bytes);
    EXPECT_EQ(parts.doc["meshes"].size(), 3u);
    const TriMesh mesh0 = encode::decode_glb(*scene->bytes);
    EXPECT_TRUE(test::is_valid_solid(test::check_mesh(mesh0), 2)) << test::check_mesh(mesh0).summary();

    // the same forest again: every tree a cache hit, nothing computed, the same outputs
    const json second = wait_done(m, id_of(m.submit(forest(4))));
    EXPECT_EQ(fake.calls.load(), 3);
    EXPECT_EQ(second["metadata"]["cache_hits"], 3);
    EXPECT_EQ(second["metadata"]["computed"], 0);
    EXPECT_EQ(second["response"]["scene"], resp["scene"]);
    EXPECT_EQ(second["response"]["manifest"], resp["manifest"]);
    EXPECT_EQ(second["response"]["foliage"], resp["foliage"]);  // from the cached scene's metadata
    const BatchStats st = m.stats();
    EXPECT_EQ(st.submitted, 2u);
    EXPECT_EQ(st.succeeded, 2u);
    EXPECT_EQ(st.trees_computed, 3u);
    EXPECT_EQ(st.trees_cached, 3u);
    EXPECT_EQ(st.active, 0u);
    EXPECT_EQ(m.list()["operations"].size(), 2u);
}

TEST(Operations, CancelEndsWithCancelledAndDropsQueuedTrees) {
    Dirs dirs;
    cache::Store store(store_opts(dirs.cache()));
    FakeCompute fake;
    fake.set_hold(true);
    BatchManager m(opts(dirs.ops()), store, {&engine()}, std::ref(fake));
    const json sub = m.submit(forest(1));
    const std::string id = id_of(sub);
    const std::string token = sub["cancel_token"];
    EXPECT_EQ(token.size(), 64u);
    // Cancelled while its first tree is running and the other two are queued behind it.
    ASSERT_TRUE(fake.wait_entered(1));
    // Only the token's holder (or an operator) may cancel it.
    EXPECT_THROW(m.cancel(id, std::string(64, '0')), Problem);
    EXPECT_THROW(m.cancel(id, ""), Problem);
    EXPECT_EQ((*m.get(id))["metadata"]["state"], "RUNNING");
    EXPECT_FALSE(m.get(id)->contains("cancel_token"));  // shown once, in the 202
    const json op = *m.cancel(id, token);
    EXPECT_TRUE(op["done"].get<bool>());
    EXPECT_EQ(op["error"]["code"], 1);
    EXPECT_EQ(op["metadata"]["state"], "CANCELLED");
    fake.set_hold(false);
    // A fence instead of a sleep: one device runs the trees in the order they were queued,
    // so once a batch submitted after the cancel is done, every tree of the cancelled one
    // that was going to run has run.
    const json fence = wait_done(m, id_of(m.submit({{"trees", {{{"species", "quaking-aspen"}, {"seed", 3}}}}})));
    EXPECT_EQ(fence["metadata"]["state"], "SUCCEEDED") << fence.dump();
    EXPECT_EQ(fence["metadata"]["computed"], 1);
    EXPECT_EQ(fake.calls.load(), 2);  // the tree that was running, and the fence's
    EXPECT_EQ((*m.get(id))["metadata"]["state"], "CANCELLED");
    EXPECT_FALSE(m.get(std::string(32, 'a')));
    EXPECT_FALSE(m.cancel(std::string(32, 'a'), token));
    EXPECT_EQ(m.stats().cancelled, 1u);
}

// A manager stopped mid-batch (as at a restart) leaves the operation on disk; a new one
// resumes it: trees made before are cache hits, progress never goes back, outputs appear.
TEST(Operations, ResumeAfterARestartFinishesWithoutGoingBack) {
    Dirs dirs;
    cache::Store store(store_opts(dirs.cache()));
    FakeCompute fake;
    std::string id;
    uint64_t before = 0;
    {
        BatchManager m(opts(dirs.ops()), store, {&engine()}, std::ref(fake));
        id = id_of(m.submit(forest(2)));
        // let one tree finish, then hold the rest
        for (int k = 0; k < 2000 && (*m.get(id))["metadata"]["progress"]["done"] == 0; ++k)
            std::this_thread::sleep_for(std::chrono::milliseconds(1));
        fake.set_hold(true);
        before = (*m.get(id))["metadata"]["progress"]["done"];
        std::thread release([&] {
            std::this_thread::sleep_for(std::chrono::milliseconds(50));
            fake.set_hold(false);
        });
        m.shutdown();
        release.join();
        before = std::max<uint64_t>(before, (*m.get(id))["metadata"]["progress"]["done"]);
    }
    ASSERT_TRUE(fs::exists(fs::path(dirs.ops()) / (id + ".json")));
    BatchManager again(opts(dirs.ops()), store, {&engine()}, std::ref(fake));
    const bool finished_before = (*json::parse(std::ifstream(fs::path(dirs.ops()) / (id + ".json"))).find("finished"));
    EXPECT_EQ(again.resume(), finished_before ? 0u : 1u);
    ASSERT_TRUE(again.get(id));
    EXPECT_GE((*again.get(id))["metadata"]["progress"]["done"].get<uint64_t>(), before);
    std::vector<uint64_t> progress;
    const json op = wait_done(again, id, &progress);
    EXPECT_EQ(op["metadata"]["state"], "SUCCEEDED") << op.dump();
    EXPECT_EQ(op["metadata"]["progress"]["done"], 6);
    for (size_t i = 1; i < progress.size(); ++i) EXPECT_GE(progress[i], progress[i - 1]);
    EXPECT_EQ(fake.calls.load(), 3);  // nothing made twice
    if (!finished_before) {
        EXPECT_EQ(again.stats().resumed, 1u);
    }
}

TEST(Operations, ExpiredOperationsAreRemovedAtStart) {
    Dirs dirs;
    cache::Store store(store_opts(dirs.cache()));
    FakeCompute fake;
    std::string id;
    {
        BatchOptions o = opts(dirs.ops());
        o.ttl_s = 0.05;
        BatchManager m(o, store, {&engine()}, std::ref(fake));
        id = id_of(m.submit(forest(1)));
        wait_done(m, id);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    BatchOptions o = opts(dirs.ops());
    o.ttl_s = 0.05;
    BatchManager m(o, store, {&engine()}, std::ref(fake));
    EXPECT_EQ(m.resume(), 0u);
    EXPECT_FALSE(m.get(id));
    EXPECT_FALSE(fs::exists(fs::path(dirs.ops()) / (id + ".json")));
    EXPECT_EQ(m.stats().expired, 1u);
}

TEST(Operations, AFailingTreeFailsTheOperationWithItsPointer) {
    Dirs dirs;
    cache::Store store(store_opts(dirs.cache()));
    BatchManager m(opts(dirs.ops()), store, {&engine()}, [](size_t, const spec::TreeSpec&, const RequestKey&, const CancelCheck&) -> cache::Entry {
        throw Problem(422, "bark-too-large", "Bark too large", "too many", "/bark/max_triangles");
    });
    const json op = wait_done(m, id_of(m.submit({{"trees", {{{"spec", two_branch()}}}}})));
    EXPECT_EQ(op["metadata"]["state"], "FAILED");
    EXPECT_EQ(op["error"]["code"], 3);
    EXPECT_EQ(op["error"]["details"][0]["pointer"], "/trees/0/spec/bark/max_triangles");
    EXPECT_EQ(m.stats().failed, 1u);
}

TEST(Operations, TooManyUnfinishedOperationsAre503) {
    Dirs dirs;
    cache::Store store(store_opts(dirs.cache()));
    FakeCompute fake;
    fake.set_hold(true);
    BatchOptions o = opts(dirs.ops());
    o.max_active = 1;
    BatchManager m(o, store, {&engine()}, std::ref(fake));
    m.submit(forest(1));
    try {
        m.submit(forest(1));
        ADD_FAILURE() << "second submit accepted";
    } catch (const Problem& p) {
        EXPECT_EQ(p.status, 503);
    }
    fake.set_hold(false);
}

// Finished operations are bounded by count (and bytes): the oldest finished go first, file
// and all; the operation files' bytes are reported (the service counts them in the cache's
// disk budget) and match the folder.
TEST(Operations, FinishedOperationsAreBoundedOldestFirstAndTheirBytesReported) {
    Dirs dirs;
    cache::Store store(store_opts(dirs.cache()));
    FakeCompute fake;
    BatchOptions o = opts(dirs.ops());
    o.max_finished = 2;
    std::atomic<uint64_t> reported{0};
    o.on_disk_bytes = [&](uint64_t b) { reported = b; };
    BatchManager m(o, store, {&engine()}, std::ref(fake));
    std::vector<std::string> ids;
    for (int i = 0; i < 4; ++i) {
        ids.push_back(id_of(m.submit(forest(1))));
        wait_done(m, ids.back());
    }
    // An operation is seen done a moment before the trim that follows its last write.
    for (int k = 0; k < 2000 && m.stats().evicted < 2; ++k) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    EXPECT_FALSE(m.get(ids[0]));
    EXPECT_FALSE(m.get(ids[1]));
    EXPECT_TRUE(m.get(ids[2]));
    EXPECT_TRUE(m.get(ids[3]));
    EXPECT_FALSE(fs::exists(fs::path(dirs.ops()) / (ids[0] + ".json")));
    EXPECT_TRUE(fs::exists(fs::path(dirs.ops()) / (ids[3] + ".json")));
    EXPECT_EQ(m.stats().evicted, 2u);
    uint64_t folder = 0;
    for (const auto& f : fs::directory_iterator(dirs.ops())) folder += f.file_size();
    EXPECT_EQ(m.stats().disk_bytes, folder);
    // The trim's report follows its eviction count.
    for (int k = 0; k < 2000 && reported.load() != folder; ++k) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    EXPECT_EQ(reported.load(), folder);

    // By bytes: a bound below two files keeps one.
    BatchOptions ob = opts(dirs.ops());
    ob.max_finished_bytes = folder * 3 / 4;
    BatchManager again(ob, store, {&engine()}, std::ref(fake));
    again.resume();
    EXPECT_FALSE(again.get(ids[2]));
    EXPECT_TRUE(again.get(ids[3]));
    EXPECT_EQ(again.stats().evicted, 1u);
}

// GET /v1/operations pages (AIP-158): newest first, every operation exactly once across
// the pages, tokens that round-trip and refuse what they did not make.
TEST(Operations, ListPagesNewestFirstWithOpaqueTokens) {
    Dirs dirs;
    cache::Store store(store_opts(dirs.cache()));
    FakeCompute fake;
    fake.set_hold(true);
    BatchManager m(opts(dirs.ops()), store, {&engine()}, std::ref(fake));
    std::vector<std::string> ids;
    for (int i = 0; i < 5; ++i) ids.push_back(id_of(m.submit(forest(1))));
    std::vector<std::string> seen;
    const ListCursor* cur = nullptr;
    ListCursor c;
    for (int page = 0; page < 10; ++page) {
        const auto items = m.list_page(cur, 2);
        for (const auto& it : items) seen.push_back(it.id);
        if (items.size() < 2) break;
        ASSERT_TRUE(parse_page_token(page_token({items.back().create_time, items.back().id}), c));
        EXPECT_EQ(c.id, items.back().id);
        cur = &c;
    }
    ASSERT_EQ(seen.size(), 5u);
    EXPECT_EQ(std::set<std::string>(seen.begin(), seen.end()).size(), 5u);
    for (size_t i = 0; i < seen.size(); ++i) EXPECT_EQ(seen[i], ids[ids.size() - 1 - i]) << i;  // newest first
    ListCursor bad;
    EXPECT_FALSE(parse_page_token("", bad));
    EXPECT_FALSE(parse_page_token("p1.zz", bad));
    EXPECT_FALSE(parse_page_token("p1." + std::string(10, 'a'), bad));
    EXPECT_FALSE(parse_page_token(ids[0], bad));
    fake.set_hold(false);
}

// A manifest's key is the SHA-256 of its bytes: two batches of the same trees whose
// manifests differ only in their spec pointers get two manifests, each under its own hash
// (before, the pointers were left out of the key and the first writer won).
TEST(Operations, AManifestsKeyIsTheHashOfAllItsBytes) {
    Dirs dirs;
    cache::Store store(store_opts(dirs.cache()));
    FakeCompute fake;
    BatchManager m(opts(dirs.ops()), store, {&engine()}, std::ref(fake));
    const json tb = two_branch();
    const json inline_doc = {{"trees", {{{"spec", tb}}}}};
    const json named_doc = {{"specs", {{"tb", tb}}}, {"trees", {{{"spec", "tb"}}}}};
    const json a = wait_done(m, id_of(m.submit(inline_doc))), b = wait_done(m, id_of(m.submit(named_doc)));
    EXPECT_EQ(a["response"]["scene"], b["response"]["scene"]);  // the same scene
    ASSERT_NE(a["response"]["manifest"], b["response"]["manifest"]);
    for (const json* op : {&a, &b}) {
        const std::string asset = (*op)["response"]["manifest"];
        const std::string key = asset.substr(asset.rfind('/') + 1, 64);
        const auto e = store.get(key);
        ASSERT_TRUE(e);
        EXPECT_EQ(sha256_hex(e->bytes->data(), e->bytes->size()), key);
    }
    EXPECT_EQ(json::parse(std::string(store.get(std::string(b["response"]["manifest"]).substr(11, 64))->bytes->begin(),
                                      store.get(std::string(b["response"]["manifest"]).substr(11, 64))->bytes->end()))
                  ["trees"][0]["spec_pointer"],
              "/specs/tb");
}

}  // namespace
}  // namespace cambium::batch

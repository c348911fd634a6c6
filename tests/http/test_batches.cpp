// Batch operations end to end against a real cambiumd on 127.0.0.1: POST /v1/batches
// (202 + Location), polling with monotone progress, dedup and cache hits, the scene (glTF
// Validator), manifest and tree assets, species trees' leaves in the scene, DELETE
// (cancel), kill -9 mid-batch and resume (with `cambium batch` polling through the
// restart), two OpenCL devices both used.
#include <gtest/gtest.h>

#include "support/affine.hpp"
#include <signal.h>
#include <sys/wait.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <functional>
#include <map>
#include <set>
#include <fstream>
#include <thread>

#include "daemon.hpp"
#include "encode/encode.hpp"
#include "encode/instances.hpp"
#include "support/mesh_check.hpp"

using nlohmann::json;
using namespace cambium::test;

namespace {

namespace fs = std::filesystem;

// Distinct two-branch trees (one per dx) at a coarse voxel, each placed `copies` times.
json forest(int distinct, int copies, double voxel = 0.08) {
    json trees = json::array();
    for (int c = 0; c < copies; ++c)
        for (int i = 0; i < distinct; ++i)
            trees.push_back({{"spec", two_branch(0.1 * i, voxel)}, {"position", {4 * c, 4 * i, 0}}, {"rotation_z", 15 * c}});
    return {{"name", "test forest"}, {"trees", trees}};
}

httplib::Result post(const Daemon& d, const json& body) {
    return d.client()->Post("/v1/batches", body.dump(), "application/json");
}

// The cancel tokens of the operations submit() made, by id.
std::map<std::string, std::string>& tokens() {
    static std::map<std::string, std::string> t;
    return t;
}

httplib::Headers bearer(const std::string& token) { return {{"Authorization", "Bearer " + token}}; }

// An operators' token file in dir, for --admin-token-file.
const char* kAdminToken = "operators-0123456789abcdef";
std::string admin_token_file(const std::string& dir) {
    const std::string path = dir + "/admin-token";
    std::ofstream(path) << kAdminToken << "\n";
    return path;
}

std::string submit(const Daemon& d, const json& body) {
    auto r = post(d, body);
    if (!r) {
        ADD_FAILURE() << httplib::to_string(r.error());
        return {};
    }
    EXPECT_EQ(r->status, 202) << r->body;
    const json op = json::parse(r->body);
    const std::string id = op["name"].get<std::string>().substr(11);
    EXPECT_EQ(r->get_header_value("Location"), "/v1/operations/" + id);
    EXPECT_EQ(id.size(), 32u);
    EXPECT_FALSE(op["done"].get<bool>());
    EXPECT_EQ(op["metadata"]["progress"]["total"].get<size_t>(), body["trees"].size());
    EXPECT_EQ(op.value("cancel_token", "").size(), 64u) << r->body;
    tokens()[id] = op.value("cancel_token", "");
    return id;
}

json get_op(const Daemon& d, const std::string& id) {
    auto r = d.client()->Get(("/v1/operations/" + id).c_str());
    if (!r || r->status != 200) {
        ADD_FAILURE() << (r ? r->body : httplib::to_string(r.error()));
        return json();
    }
    return json::parse(r->body);
}

json wait_done(const Daemon& d, const std::string& id, std::vector<uint64_t>* progress = nullptr) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(300);
    json op;
    while (std::chrono::steady_clock::now() < until) {
        op = get_op(d, id);
        if (op.is_null()) return op;
        if (progress) progress->push_back(op["metadata"]["progress"]["done"].get<uint64_t>());
        if (op["done"].get<bool>()) return op;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ADD_FAILURE() << "operation " << id << " not done: " << op.dump();
    return op;
}

// Runs the glTF Validator (tests/encode/validate_gltf.mjs) on bytes; skips when absent.
void expect_valid_gltf(const std::string& bytes, const std::string& dir) {
    if (std::system("command -v node > /dev/null 2>&1") != 0) GTEST_SKIP() << "node not on PATH";
    const std::string path = dir + "/scene.glb", log = dir + "/validator.log";
    std::ofstream(path, std::ios::binary) << bytes;
    const int rc = std::system(("node '" CAMBIUM_VALIDATE_GLTF_SCRIPT "' '" + path + "' > '" + log + "' 2>&1").c_str());
    if (WIFEXITED(rc) && WEXITSTATUS(rc) == 2) GTEST_SKIP() << "gltf-validator not installed: " << read_text(log);
    EXPECT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) == 0) << read_text(log);
    const std::string text = read_text(log);
    EXPECT_NE(text.find("numErrors=0"), std::string::npos) << text;
    EXPECT_NE(text.find("EXT_mesh_gpu_instancing"), std::string::npos) << text;
}

// Sum of a counter over its label sets ("name{...} value" lines).
std::vector<std::pair<std::string, double>> series(const std::string& text, const std::string& name) {
    std::vector<std::pair<std::string, double>> out;
    size_t at = 0;
    while ((at = text.find("\n" + name + "{", at)) != std::string::npos) {
        const size_t end = text.find('\n', at + 1);
        const std::string line = text.substr(at + 1, end - at - 1);
        const size_t sp = line.rfind(' ');
        out.emplace_back(line.substr(0, sp), std::atof(line.c_str() + sp + 1));
        at = end;
    }
    return out;
}

using cambium::test::Affine;
using cambium::test::affine_of;
using cambium::test::operator*;

// The JSON chunk of a .glb.
json glb_json(const std::string& glb) {
    uint32_t len = 0;
    if (glb.size() < 20) return json();
    std::memcpy(&len, glb.data() + 12, 4);
    return json::parse(glb.substr(20, len));
}

}  // namespace

// A species tree's .glb with its leaves (EXT_mesh_gpu_instancing nodes, KHR_mesh_quantization
// records) passes the glTF Validator, as the forest scenes below do.
TEST(Meshes, FoliageGlbPassesTheValidator) {
    TempDir dir, work;
    Daemon d(dir.path());
    const json spec = {{"species", "white-oak"}, {"seed", 2}, {"lsystem", {{"iterations", 7}}},
                       {"mesh", {{"voxel_size", 0.03}}}, {"foliage", {{"season", "autumn"}}}};
    httplib::Headers h = {{"Accept", "model/gltf-binary"}};
    auto r = d.client()->Post("/v1/meshes", h, spec.dump(), "application/json");
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    auto m = d.client()->Post("/v1/meshes", spec.dump(), "application/json");
    ASSERT_TRUE(m);
    const json meta = json::parse(m->body);
    ASSERT_TRUE(meta.contains("foliage")) << meta.dump();
    EXPECT_GT(meta["foliage"]["leaves"].get<int>(), 100);
    EXPECT_GE(meta["foliage"]["leaf_meshes"].get<int>(), 2);
    expect_valid_gltf(r->body, work.path());
}

TEST(Batches, AcceptedPolledDoneWithSceneManifestAndTrees) {
    TempDir dir, work;
    Daemon d(dir.path(), {"--debug-compute-delay-ms", "150", "--admin-token-file", admin_token_file(work.path())});
    const json body = forest(3, 2);
    std::vector<uint64_t> progress;
    const json op = wait_done(d, submit(d, body), &progress);
    ASSERT_TRUE(op.contains("response")) << op.dump();
    for (size_t i = 1; i < progress.size(); ++i) EXPECT_GE(progress[i], progress[i - 1]) << "progress went back";
    EXPECT_GT(progress.size(), 2u);
    const json& md = op["metadata"];
    EXPECT_EQ(md["state"], "SUCCEEDED");
    EXPECT_EQ(md["progress"]["done"], 6);
    EXPECT_EQ(md["unique_trees"], 3);
    EXPECT_EQ(md["computed"], 3);
    EXPECT_EQ(md["cache_hits"], 0);
    EXPECT_EQ(md["eta_s"], 0);
    EXPECT_EQ(md["batch_name"], "test forest");
    const json& resp = op["response"];
    EXPECT_EQ(resp["instances"], 6);
    ASSERT_EQ(resp["trees"].size(), 3u);

    auto cli = d.client();
    auto scene = cli->Get(resp["scene"].get<std::string>().c_str());
    ASSERT_TRUE(scene && scene->status == 200);
    EXPECT_EQ(scene->get_header_value("Content-Type"), "model/gltf-binary");
    auto manifest = cli->Get(resp["manifest"].get<std::string>().c_str());
    ASSERT_TRUE(manifest && manifest->status == 200);
    EXPECT_EQ(manifest->get_header_value("Content-Type"), "application/json");
    const json man = json::parse(manifest->body);
    ASSERT_EQ(man["instances"].size(), 6u);
    EXPECT_EQ(man["scene"], resp["scene"]);
    for (const json& in : man["instances"]) {
        EXPECT_EQ(in["asset"], resp["trees"][in["tree"].get<size_t>()]);
        EXPECT_EQ(in["transform"].size(), 4u);
    }
    EXPECT_EQ(man["instances"][4]["transform"][0][3], 4);  // copy 1, tree 1: position [4, 4, 0]
    EXPECT_EQ(man["instances"][4]["transform"][1][3], 4);
    for (const json& t : resp["trees"]) {
        auto g = cli->Get(t.get<std::string>().c_str());
        ASSERT_TRUE(g && g->status == 200) << t;
    }
    // A tree of the batch asked for on its own is a cache hit: batch and meshes share the cache.
    auto m = cli->Post("/v1/meshes", two_branch(0.1, 0.08).dump(), "application/json");
    ASSERT_TRUE(m && m->status == 200);
    EXPECT_EQ(json::parse(m->body)["cache"], "hit");

    // The same forest again: nothing computed, the same scene.
    const json again = wait_done(d, submit(d, body));
    EXPECT_EQ(again["metadata"]["cache_hits"], 3);
    EXPECT_EQ(again["metadata"]["computed"], 0);
    EXPECT_EQ(again["response"]["scene"], resp["scene"]);
    // The list is for operators: 401 without a token, 403 with another (a submitter's).
    auto list = cli->Get("/v1/operations");
    ASSERT_TRUE(list);
    EXPECT_EQ(list->status, 401);
    EXPECT_EQ(list->get_header_value("WWW-Authenticate"), "Bearer realm=\"cambium\"");
    EXPECT_EQ(cli->Get("/v1/operations", bearer(tokens().begin()->second))->status, 403);
    list = cli->Get("/v1/operations", bearer(kAdminToken));
    ASSERT_TRUE(list && list->status == 200);
    EXPECT_EQ(json::parse(list->body)["operations"].size(), 2u);
    for (const json& o : json::parse(list->body)["operations"]) EXPECT_FALSE(o.contains("cancel_token"));
    EXPECT_FALSE(json::parse(list->body).contains("next_page_token"));
    // Pages of one (AIP-158): newest first, then the other, then no token.
    auto p1 = cli->Get("/v1/operations?page_size=1", bearer(kAdminToken));
    ASSERT_TRUE(p1 && p1->status == 200);
    const json j1 = json::parse(p1->body);
    ASSERT_EQ(j1["operations"].size(), 1u);
    ASSERT_TRUE(j1.contains("next_page_token")) << p1->body;
    EXPECT_EQ(j1["operations"][0]["name"], json::parse(list->body)["operations"][0]["name"]);
    auto p2 = cli->Get(("/v1/operations?page_size=1&page_token=" + j1["next_page_token"].get<std::string>()).c_str(),
                       bearer(kAdminToken));
    ASSERT_TRUE(p2 && p2->status == 200);
    const json j2 = json::parse(p2->body);
    ASSERT_EQ(j2["operations"].size(), 1u);
    EXPECT_EQ(j2["operations"][0]["name"], json::parse(list->body)["operations"][1]["name"]);
    EXPECT_FALSE(j2.contains("next_page_token")) << p2->body;
    EXPECT_EQ(cli->Get("/v1/operations?page_size=-1", bearer(kAdminToken))->status, 400);
    EXPECT_EQ(cli->Get("/v1/operations?page_token=nonsense", bearer(kAdminToken))->status, 400);
    const std::string metrics = cli->Get("/metrics")->body;
    EXPECT_EQ(metric(metrics, "cambium_batch_operations_total{outcome=\"succeeded\"}"), 2);
    EXPECT_EQ(metric(metrics, "cambium_batch_trees_total{source=\"computed\"}"), 3);
    EXPECT_EQ(metric(metrics, "cambium_batch_trees_total{source=\"cache\"}"), 3);
    EXPECT_EQ(metric(metrics, "cambium_batch_instances_total"), 12);
    EXPECT_EQ(metric(metrics, "cambium_http_requests_total{route=\"/v1/batches\",status=\"202\"}"), 2);
    expect_valid_gltf(scene->body, work.path());
}

// Species trees keep their leaves in a batch: each distinct tree is the asset POST
// /v1/meshes of its spec gives (leaves and all), and the scene draws every tree placement x
// leaf placement: per leaf mesh one node whose instances are the manifest's placements
// composed with the tree asset's own leaves (within the scene's quantization), as many as
// the response's "foliage" says. The scene validates. "foliage": {"enabled": false} in the
// defaults gives the wood alone. Past --max-scene-leaves a batch is 422 at the tree that
// crosses it, before any compute.
TEST(Batches, SpeciesTreesBringTheirLeavesIntoTheScene) {
    TempDir dir, work;
    Daemon d(dir.path());
    const json specs = {{"birch", {{"species", "paper-birch"}, {"seed", 1}}},
                        {"maple", {{"species", "sugar-maple"}, {"seed", 2}}}};
    json trees = json::array();
    for (int i = 0; i < 3; ++i)
        trees.push_back({{"spec", "birch"}, {"position", {6 * i, 0, 0}}, {"rotation_z", 40 * i + 5}, {"scale", 0.8 + 0.2 * i}});
    for (int i = 0; i < 2; ++i)
        trees.push_back({{"spec", "maple"}, {"position", {6 * i, 8, 0.5}}, {"rotation_z", 70 * i + 10}, {"scale", 1.1}});
    trees.push_back({{"spec", "birch"},
                     {"transform", {{0, -1.5, 0, -7}, {1.5, 0, 0, 3}, {0, 0, 1.5, 0}, {0, 0, 0, 1}}}});  // turned, scale 1.5
    const json body = {{"name", "leafy"}, {"specs", specs}, {"trees", trees}};
    const auto t0 = std::chrono::steady_clock::now();
    const json op = wait_done(d, submit(d, body));
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    ASSERT_TRUE(op.contains("response")) << op.dump();
    const json& resp = op["response"];
    ASSERT_TRUE(resp.contains("foliage")) << resp.dump();
    auto cli = d.client();
    const json man = json::parse(cli->Get(resp["manifest"].get<std::string>().c_str())->body);
    ASSERT_EQ(man["trees"].size(), 2u);

    // Each tree is the mesh answer of its spec: a cache hit with the same leaves.
    size_t leaves = 0, triangles = 0, leaf_meshes = 0;
    std::map<size_t, std::string> tree_glb;
    for (const json& t : man["trees"]) {
        const std::string name = t["spec_pointer"] == "/specs/birch" ? "birch" : "maple";
        auto m = cli->Post("/v1/meshes", specs[name].dump(), "application/json");
        ASSERT_TRUE(m && m->status == 200);
        const json meta = json::parse(m->body);
        EXPECT_EQ(meta["cache"], "hit") << name;
        EXPECT_EQ(meta["key"], t["key"]) << name;
        ASSERT_TRUE(t.contains("foliage")) << t.dump();
        EXPECT_EQ(t["foliage"], meta["foliage"]) << name;
        EXPECT_GT(t["foliage"]["leaves"].get<size_t>(), 1000u) << name;
        leaves += t["foliage"]["leaves"].get<size_t>() * t["instances"].get<size_t>();
        triangles += t["foliage"]["triangles"].get<size_t>() * t["instances"].get<size_t>();
        leaf_meshes += t["foliage"]["leaf_meshes"].get<size_t>();
        tree_glb[t["tree"].get<size_t>()] = cli->Get(t["asset"].get<std::string>().c_str())->body;
    }
    EXPECT_EQ(resp["foliage"]["leaves"], leaves);
    EXPECT_EQ(resp["foliage"]["triangles"], triangles);
    EXPECT_EQ(resp["foliage"]["leaf_meshes"], leaf_meshes);

    // The scene's leaf nodes against the trees' own leaves and the manifest's placements.
    auto scene = cli->Get(resp["scene"].get<std::string>().c_str());
    ASSERT_TRUE(scene && scene->status == 200);
    const std::vector<uint8_t> scene_bytes(scene->body.begin(), scene->body.end());
    const json doc = glb_json(scene->body);
    const std::vector<cambium::encode::InstancedMesh> in_scene = cambium::encode::decode_instances(scene_bytes);
    ASSERT_EQ(in_scene.size(), doc["nodes"][0]["children"].size());
    std::map<size_t, std::vector<cambium::encode::Placement>> placements;  // by tree
    for (const json& in : man["instances"]) {
        cambium::encode::Placement p;
        for (size_t k = 0; k < 3; ++k) p.translation[k] = in["translation"][k], p.scale[k] = in["scale"][k];
        for (size_t k = 0; k < 4; ++k) p.rotation[k] = in["rotation"][k];
        placements[in["tree"].get<size_t>()].push_back(p);
    }
    size_t leaf_nodes = 0, scene_leaves = 0;
    for (size_t k = 0; k < in_scene.size(); ++k) {
        const json& node = doc["nodes"][doc["nodes"][0]["children"][k].get<size_t>()];
        const std::string node_name = node["name"];
        if (node_name.find("/foliage/") == std::string::npos) continue;  // a wood node
        ++leaf_nodes;
        const size_t t = std::stoul(node_name.substr(5));  // "tree <t>/foliage/..."
        const std::string& glb = tree_glb.at(t);
        const auto own_all = cambium::encode::decode_instances(std::vector<uint8_t>(glb.begin(), glb.end()));
        const cambium::encode::InstancedMesh* own = nullptr;
        for (const auto& im : own_all)
            if (im.name == in_scene[k].name) own = &im;
        ASSERT_TRUE(own) << node_name;
        const auto& tp = placements.at(t);
        const size_t n = own->instances.size();
        ASSERT_EQ(in_scene[k].instances.size(), tp.size() * n) << node_name;
        // The steps of the 20-byte instance records (instances.hpp): 16-bit translation over
        // the node's scale, 8-bit scale over the mesh's largest (smax), 8-bit quaternion
        // components (a matrix entry within about 2% of the scale).
        const double kk = node["scale"][0].get<double>();
        const double smax = kk * node["extras"]["cambium_mesh_scale"].get<double>();
        size_t bad = 0;
        for (size_t p = 0; p < tp.size(); ++p)
            for (size_t j = 0; j < n; ++j) {
                const Affine want = affine_of(tp[p]) * affine_of(own->instances[j]);
                const Affine have = affine_of(in_scene[k].instances[p * n + j]);
                const double s = double(tp[p].scale[0]) * own->instances[j].scale[0];
                for (int r = 0; r < 3; ++r) {
                    bad += std::fabs(have[r][3] - want[r][3]) > kk / 32767;
                    for (int c = 0; c < 3; ++c) bad += std::fabs(have[r][c] - want[r][c]) > 0.02 * s + smax / 510;
                }
                bad += in_scene[k].colors[p * n + j] != own->colors[j];
            }
        EXPECT_EQ(bad, 0u) << node_name << ": " << in_scene[k].instances.size() << " instances";
        scene_leaves += in_scene[k].instances.size();
    }
    EXPECT_EQ(leaf_nodes, leaf_meshes);
    EXPECT_EQ(scene_leaves, leaves);
    std::printf("leafy batch: %zu instances, scene %zu bytes with %zu leaves on %zu leaf nodes, %.0f ms\n",
                man["instances"].size(), scene->body.size(), scene_leaves, leaf_nodes, ms);
    expect_valid_gltf(scene->body, work.path());

    // The wood alone: other trees (their own keys), no leaves, a smaller scene.
    json bare = body;
    bare["defaults"] = {{"foliage", {{"enabled", false}}}};
    const json wood = wait_done(d, submit(d, bare));
    ASSERT_TRUE(wood.contains("response")) << wood.dump();
    EXPECT_EQ(wood["response"]["foliage"]["leaves"], 0);
    EXPECT_EQ(wood["response"]["foliage"]["leaf_meshes"], 0);
    EXPECT_NE(wood["response"]["trees"], resp["trees"]);
    auto wood_scene = cli->Get(wood["response"]["scene"].get<std::string>().c_str());
    ASSERT_TRUE(wood_scene && wood_scene->status == 200);
    EXPECT_LT(wood_scene->body.size(), scene->body.size());
    std::printf("the same without leaves: scene %zu bytes\n", wood_scene->body.size());

    // Past --max-scene-leaves: a leafless tree, then a birch of thousands of leaves.
    TempDir dir2;
    Daemon small(dir2.path(), {"--max-scene-leaves", "1000"});
    json over = {{"specs", specs},
                 {"trees", {{{"spec", two_branch(0, 0.08)}}, {{"spec", "birch"}, {"position", {5, 0, 0}}}}}};
    auto r = post(small, over);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 422) << r->body;
    EXPECT_EQ(r->get_header_value("Content-Type"), "application/problem+json");
    const json problem = json::parse(r->body);
    EXPECT_EQ(problem.value("type", ""), "https://cambium.dev/problems/limit-exceeded") << r->body;
    EXPECT_EQ(problem.value("pointer", ""), "/trees/1") << r->body;
    EXPECT_NE(problem.value("detail", "").find("--max-scene-leaves"), std::string::npos) << r->body;
    over["defaults"] = {{"foliage", {{"enabled", false}}}};  // the wood alone is accepted
    const json fine = wait_done(small, submit(small, over));
    EXPECT_EQ(fine["metadata"]["state"], "SUCCEEDED") << fine.dump();
    EXPECT_EQ(fine["response"]["foliage"]["leaves"], 0);
}

// "lod": "auto" in a batch (issue 26 part 1): every tree's chain in the manifest, each level
// a quarter or so of the one before (wood and leaves), with measured deviations and the
// switch distances derived from them by the documented formula, monotone; every level an
// asset of its own; the scene carries each level once per tree behind MSFT_lod, placed at
// the same instances, and validates.
TEST(Batches, LevelsOfDetailCarryMeasuredDeviationsAndMonotoneSwitchDistances) {
    TempDir dir, work;
    Daemon d(dir.path());
    const json defaults = {{"mesh", {{"voxel_size", 0.03}}}, {"foliage", {{"density", 0.3}}}, {"lod", "auto"}};
    json trees = json::array();
    for (int i = 0; i < 3; ++i) trees.push_back({{"species", "white-oak"}, {"seed", 1}, {"position", {6 * i, 0, 0}}});
    trees.push_back({{"species", "paper-birch"}, {"seed", 2}, {"position", {0, 7, 0}}, {"rotation_z", 40}});
    const json op = wait_done(d, submit(d, {{"name", "lod"}, {"defaults", defaults}, {"trees", trees}}));
    ASSERT_EQ(op["metadata"]["state"], "SUCCEEDED") << op.dump();
    auto cli = d.client();
    const json man = json::parse(cli->Get(op["response"]["manifest"].get<std::string>().c_str())->body);
    ASSERT_TRUE(man.contains("lod_switch")) << man.dump();
    const json& sw = man["lod_switch"];
    const double k = sw["viewport_height_px"].get<double>() /
                     (2 * std::tan(sw["fov_deg"].get<double>() * M_PI / 360) * sw["max_error_px"].get<double>());
    ASSERT_EQ(man["trees"].size(), 2u);
    for (const json& t : man["trees"]) {
        ASSERT_TRUE(t.contains("lods")) << t.dump();
        const json& lods = t["lods"];
        ASSERT_GE(lods.size(), 3u) << lods.dump();
        EXPECT_EQ(lods[0]["asset"], t["asset"]);
        EXPECT_EQ(lods[0]["switch_distance"], 0.0);
        double worst = 0;
        for (size_t i = 0; i < lods.size(); ++i) {
            const json& l = lods[i];
            const double drawn = l["triangles"].get<double>() + l["leaf_triangles"].get<double>();
            EXPECT_GT(l["leaf_triangles"].get<double>(), 0) << l.dump();
            if (i > 0) {
                const json& p = lods[i - 1];
                const double before = p["triangles"].get<double>() + p["leaf_triangles"].get<double>();
                EXPECT_LT(drawn, before) << i << " " << lods.dump();
                EXPECT_LT(drawn, 0.45 * before) << i;  // about a quarter: at most a little under half
                EXPECT_LE(l["triangles"].get<double>(), p["triangles"].get<double>()) << i;  // the wood may stop at its floor
                EXPECT_GE(l["switch_distance"].get<double>(), p["switch_distance"].get<double>()) << i;
                EXPECT_GT(l["deviation"].get<double>(), 0) << i;
                worst = std::max(worst, l["deviation"].get<double>());
                EXPECT_NEAR(l["switch_distance"].get<double>(), worst * k, 1e-9 * (1 + worst * k)) << i;
                EXPECT_GE(l["deviation"].get<double>(),
                          std::max(l["wood_deviation"].get<double>(), l["leaf_deviation"].get<double>()) - 1e-12);
            }
            if (i + 1 < lods.size()) EXPECT_GT(l["min_screen_coverage"].get<double>(), 0) << i;
            else EXPECT_EQ(l["min_screen_coverage"], 0.0);
            // Every level is an asset: a .glb of its wood and leaves.
            auto g = cli->Get(l["asset"].get<std::string>().c_str());
            ASSERT_TRUE(g && g->status == 200) << l["asset"];
            const cambium::TriMesh wood =
                cambium::encode::decode_glb(std::vector<uint8_t>(g->body.begin(), g->body.end()));
            EXPECT_EQ(wood.triangle_count(), l["triangles"].get<size_t>()) << i;
            const MeshReport mc = check_mesh(wood);
            EXPECT_TRUE(is_valid_solids(mc)) << i << " " << mc.summary();
        }
        std::printf("tree %s:", t["spec_pointer"].get<std::string>().c_str());
        for (const json& l : lods)
            std::printf(" [%zu+%zu tris, dev %.4f m, from %.1f m]", l["triangles"].get<size_t>(),
                        l["leaf_triangles"].get<size_t>(), l["deviation"].get<double>(),
                        l["switch_distance"].get<double>());
        std::printf("\n");
    }
    // The scene: per tree a group with MSFT_lod naming one group per level, each group
    // holding wood and leaf nodes at the tree's instances.
    auto scene = cli->Get(op["response"]["scene"].get<std::string>().c_str());
    ASSERT_TRUE(scene && scene->status == 200);
    const json doc = glb_json(scene->body);
    EXPECT_NE(std::find(doc["extensionsUsed"].begin(), doc["extensionsUsed"].end(), "MSFT_lod"), doc["extensionsUsed"].end());
    for (const json& t : man["trees"]) {
        const std::string name = "tree " + std::to_string(t["tree"].get<size_t>());
        const json* group = nullptr;
        for (const json& n : doc["nodes"])
            if (n.value("name", "") == name && n.contains("children")) group = &n;
        ASSERT_TRUE(group) << name;
        const json& ids = (*group)["extensions"]["MSFT_lod"]["ids"];
        ASSERT_EQ(ids.size(), t["lods"].size() - 1);
        const json& cov = (*group)["extras"]["MSFT_screencoverage"];
        ASSERT_EQ(cov.size(), t["lods"].size());
        for (size_t i = 0; i + 1 < cov.size(); ++i) EXPECT_GE(cov[i].get<double>(), cov[i + 1].get<double>());
        for (size_t k2 = 0; k2 < ids.size(); ++k2) {
            const json& g = doc["nodes"][ids[k2].get<size_t>()];
            EXPECT_EQ(g["name"], name + " lod " + std::to_string(k2 + 1));
            size_t instances = 0, leaf_nodes = 0;
            for (const json& c : g["children"]) {
                const json& n = doc["nodes"][c.get<size_t>()];
                const json& at = n["extensions"]["EXT_mesh_gpu_instancing"]["attributes"];
                if (n.value("name", "").find("/foliage/") != std::string::npos) ++leaf_nodes;
                else instances = doc["accessors"][at["TRANSLATION"].get<size_t>()]["count"];
            }
            EXPECT_EQ(instances, t["instances"].get<size_t>()) << g.dump();
            EXPECT_GT(leaf_nodes, 0u) << g.dump();
        }
    }
    std::printf("scene with levels: %zu bytes\n", scene->body.size());
    expect_valid_gltf(scene->body, work.path());
}

// "output": "3dtiles" (issue 26 part 3): a tileset.json served as an asset whose relative
// content URIs resolve; geometric errors that decrease with depth and bound the children's
// (0 at the leaves, which draw level 0); boxes that hold their children's; every instance in
// exactly one leaf tile; each content a .glb with EXT_mesh_gpu_instancing and per-instance
// metadata (EXT_instance_features, EXT_structural_metadata) that validates.
TEST(Batches, ThreeDTilesTilesetHasDecreasingErrorsNestedBoxesAndInstanceMetadata) {
    TempDir dir, work;
    Daemon d(dir.path());
    const json defaults = {{"lsystem", {{"iterations", 5}}}, {"mesh", {{"voxel_size", 0.04}}}, {"foliage", {{"density", 0.2}}}};
    json trees = json::array();
    for (int i = 0; i < 90; ++i)
        trees.push_back({{"species", i % 3 ? "white-oak" : "paper-birch"},
                         {"seed", 1 + i % 2},
                         {"position", {8.0 * (i % 10) + 0.5 * (i % 3), 9.0 * (i / 10), 0}},
                         {"rotation_z", 17 * i},
                         {"scale", 0.9 + 0.02 * (i % 7)}});
    const json op = wait_done(d, submit(d, {{"name", "tiles"}, {"output", "3dtiles"}, {"defaults", defaults}, {"trees", trees}}));
    ASSERT_EQ(op["metadata"]["state"], "SUCCEEDED") << op.dump();
    const json& resp = op["response"];
    ASSERT_TRUE(resp.contains("tileset")) << resp.dump();
    auto cli = d.client();
    const std::string url = resp["tileset"];
    auto got = cli->Get(url.c_str());
    ASSERT_TRUE(got && got->status == 200) << url;
    const json ts = json::parse(got->body);
    EXPECT_EQ(ts["asset"]["version"], "1.1");
    EXPECT_EQ(ts["root"]["refine"], "REPLACE");
    EXPECT_GE(ts["geometricError"].get<double>(), ts["root"]["geometricError"].get<double>());
    const std::string base = url.substr(0, url.rfind('/') + 1);
    size_t tiles = 0, leaf_instances = 0, contents_checked = 0;
    int depth = 0;
    std::function<void(const json&, int)> walk = [&](const json& tile, int level) {
        ++tiles;
        depth = std::max(depth, level);
        const json& b = tile["boundingVolume"]["box"];
        ASSERT_EQ(b.size(), 12u);
        // The content: a .glb at a relative URI, its instances with metadata rows.
        const std::string uri = tile["content"]["uri"];
        EXPECT_EQ(uri.find('/'), std::string::npos) << uri;
        auto g = cli->Get((base + uri).c_str());
        ASSERT_TRUE(g && g->status == 200) << uri;
        const json doc = glb_json(g->body);
        const json& table = doc["extensions"]["EXT_structural_metadata"]["propertyTables"][0];
        size_t in_nodes = 0;
        for (const json& n : doc["nodes"]) {
            if (!n.contains("extensions") || !n["extensions"].contains("EXT_instance_features")) continue;
            const json& at = n["extensions"]["EXT_mesh_gpu_instancing"]["attributes"];
            ASSERT_TRUE(at.contains("_FEATURE_ID_0"));
            in_nodes += doc["accessors"][at["TRANSLATION"].get<size_t>()]["count"].get<size_t>();
            EXPECT_EQ(n["extensions"]["EXT_instance_features"]["featureIds"][0]["featureCount"], table["count"]);
        }
        EXPECT_EQ(in_nodes, table["count"].get<size_t>());
        if (contents_checked++ < 2) expect_valid_gltf(g->body, work.path());
        if (!tile.contains("children")) {
            EXPECT_EQ(tile["geometricError"], 0.0);
            leaf_instances += in_nodes;
            return;
        }
        EXPECT_GT(tile["geometricError"].get<double>(), 0.0);
        for (const json& c : tile["children"]) {
            EXPECT_LE(c["geometricError"].get<double>(), tile["geometricError"].get<double>());
            const json& cb = c["boundingVolume"]["box"];
            for (int k = 0; k < 3; ++k) {  // axis-aligned boxes: centre +- the k-th half axis
                const double h = b[3 + 4 * k].get<double>(), ch = cb[3 + 4 * k].get<double>();
                EXPECT_LE(b[k].get<double>() - h, cb[k].get<double>() - ch + 1e-6);
                EXPECT_GE(b[k].get<double>() + h, cb[k].get<double>() + ch - 1e-6);
            }
            walk(c, level + 1);
        }
    };
    walk(ts["root"], 0);
    EXPECT_EQ(leaf_instances, 90u);
    EXPECT_GE(depth, 1);
    EXPECT_EQ(resp["tiles"]["tiles"].get<size_t>(), tiles);
    std::printf("tileset: %zu tiles, depth %d, %llu bytes, root error %.3f m\n", tiles, depth,
                (unsigned long long)resp["tiles"]["bytes"].get<uint64_t>(), ts["root"]["geometricError"].get<double>());
    // "output" other than the two is a 422 at /output.
    auto bad = post(d, {{"output", "cesium"}, {"trees", trees}});
    ASSERT_TRUE(bad);
    EXPECT_EQ(bad->status, 422);
    EXPECT_EQ(json::parse(bad->body).value("pointer", ""), "/output") << bad->body;
}

// "material": "bark" in a batch: each tree's .glb has its maps; the scene embeds each
// distinct material's three images once (by material key) and gives every tree its own
// material with its own texture scale over them; it validates.
TEST(Batches, BarkMaterialsAreEmbeddedOncePerSpeciesAndAge) {
    TempDir dir, work;
    Daemon d(dir.path());
    const json defaults = {{"lsystem", {{"iterations", 5}}},
                           {"mesh", {{"voxel_size", 0.04}}},
                           {"foliage", {{"enabled", false}}},
                           {"material", {{"type", "bark"}, {"resolution", 64}, {"age", 0.45}}}};
    json oaks = json::array();
    for (int i = 0; i < 3; ++i)
        oaks.push_back({{"species", "white-oak"}, {"seed", i + 1}, {"position", {5 * i, 0, 0}}, {"rotation_z", 30 * i}});
    oaks.push_back({{"species", "white-oak"}, {"seed", 1}, {"position", {0, 6, 0}}, {"scale", 1.3}});
    auto cli = d.client();
    struct Scene {
        json response, manifest, doc;
        std::string bytes;
        std::map<std::string, size_t> image_bytes;  // by material key, from the trees' metadata
        size_t tree_bytes = 0;                       // the distinct trees' .glb files
    };
    auto run = [&](const json& trees) {
        Scene sc;
        const json op = wait_done(d, submit(d, {{"name", "bark"}, {"defaults", defaults}, {"trees", trees}}));
        EXPECT_EQ(op["metadata"]["state"], "SUCCEEDED") << op.dump();
        sc.response = op["response"];
        sc.manifest = json::parse(cli->Get(sc.response["manifest"].get<std::string>().c_str())->body);
        auto g = cli->Get(sc.response["scene"].get<std::string>().c_str());
        EXPECT_TRUE(g && g->status == 200);
        if (g) sc.bytes = g->body;
        sc.doc = glb_json(sc.bytes);
        for (const json& t : sc.manifest["trees"]) {
            EXPECT_TRUE(t.contains("material")) << t.dump();
            const std::string tree_glb = cli->Get(t["asset"].get<std::string>().c_str())->body;
            sc.tree_bytes += tree_glb.size();
            // The tree's own .glb: its three images, its material named by the key.
            const json tj = glb_json(tree_glb);
            EXPECT_EQ(tj["images"].size(), 3u);
            EXPECT_EQ(tj["materials"][0]["extras"]["cambium_material"], t["material"]["key"]);
            size_t bytes = 0;
            for (const json& im : tj["images"]) bytes += tj["bufferViews"][im["bufferView"].get<size_t>()]["byteLength"].get<size_t>();
            sc.image_bytes[t["material"]["key"]] = bytes;
            for (const auto& [map, asset] : t["material"]["images"].items()) {
                auto png = cli->Get(asset.get<std::string>().c_str());
                EXPECT_TRUE(png && png->status == 200) << asset;
            }
        }
        return sc;
    };

    const Scene one = run(oaks);
    ASSERT_EQ(one.manifest["trees"].size(), 3u);
    ASSERT_EQ(one.image_bytes.size(), 1u);
    const size_t oak_images = one.image_bytes.begin()->second;
    EXPECT_EQ(one.response["materials"]["keys"].size(), 1u) << one.response.dump();
    EXPECT_EQ(one.response["materials"]["images"], 3);
    EXPECT_EQ(one.response["materials"]["image_bytes"], oak_images);
    EXPECT_EQ(one.doc["images"].size(), 3u);
    EXPECT_EQ(one.doc["textures"].size(), 3u);
    // Every tree's node draws its mesh with a material of its own, at its own scale.
    std::set<size_t> materials;
    for (const json& t : one.manifest["trees"]) {
        const size_t tree = t["tree"];
        const json* node = nullptr;
        for (const json& n : one.doc["nodes"])
            if (n.value("name", "") == "tree " + std::to_string(tree)) node = &n;
        ASSERT_TRUE(node) << tree;
        const size_t mi = one.doc["meshes"][(*node)["mesh"].get<size_t>()]["primitives"][0]["material"];
        materials.insert(mi);
        const json& mat = one.doc["materials"][mi];
        EXPECT_EQ(mat["pbrMetallicRoughness"]["baseColorTexture"]["extensions"]["KHR_texture_transform"]["scale"],
                  t["material"]["texture_scale"])
            << tree;
        EXPECT_LT(mat["normalTexture"]["index"].get<size_t>(), 3u);
    }
    EXPECT_EQ(materials.size(), 3u);
    // One copy of the images instead of three.
    EXPECT_LT(one.bytes.size(), one.tree_bytes - 2 * oak_images + 4096)
        << one.bytes.size() << " " << one.tree_bytes << " " << oak_images;
    expect_valid_gltf(one.bytes, work.path());

    // With two paper birches: a second material, three more images.
    json mixed = oaks;
    for (int i = 0; i < 2; ++i)
        mixed.push_back({{"species", "paper-birch"}, {"seed", i + 1}, {"position", {5 * i, -6, 0}}});
    const Scene two = run(mixed);
    ASSERT_EQ(two.image_bytes.size(), 2u);
    size_t birch_images = 0;
    for (const auto& [k, b] : two.image_bytes)
        if (k != one.image_bytes.begin()->first) birch_images = b;
    EXPECT_EQ(two.response["materials"]["keys"].size(), 2u);
    EXPECT_EQ(two.response["materials"]["images"], 6);
    EXPECT_EQ(two.response["materials"]["image_bytes"], oak_images + birch_images);
    EXPECT_EQ(two.doc["images"].size(), 6u);
    const size_t birch_trees = two.tree_bytes - one.tree_bytes;
    EXPECT_GT(two.bytes.size(), one.bytes.size() + birch_images);
    EXPECT_LT(two.bytes.size(), one.bytes.size() + birch_trees - birch_images + 4096);
    std::printf("bark batch: 3 oaks (4 instances) scene %zu bytes (trees %zu, oak images %zu); with 2 birches %zu bytes "
                "(birch images %zu)\n",
                one.bytes.size(), one.tree_bytes, oak_images, two.bytes.size(), birch_images);
    expect_valid_gltf(two.bytes, work.path());
}

TEST(Batches, BadBatchesAre422WithPointersAndWrongRoutesAre404Or405) {
    TempDir dir;
    Daemon d(dir.path());
    json body = forest(2, 1);
    body["trees"][1]["spec"]["skeleton"]["internodes"][0]["base_radius"] = "thick";
    auto r = post(d, body);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 422) << r->body;
    EXPECT_EQ(r->get_header_value("Content-Type"), "application/problem+json");
    EXPECT_EQ(json::parse(r->body)["pointer"], "/trees/1/spec/skeleton/internodes/0/base_radius") << r->body;
    body = forest(1, 1);
    body["trees"][0]["transform"] = {{1, 1, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}};
    body["trees"][0].erase("position");
    body["trees"][0].erase("rotation_z");
    r = post(d, body);
    EXPECT_EQ(r->status, 422);
    EXPECT_EQ(json::parse(r->body)["pointer"], "/trees/0/transform") << r->body;
    r = d.client()->Post("/v1/batches", "{\"trees\": [", "application/json");
    EXPECT_EQ(r->status, 400);
    r = d.client()->Post("/v1/batches", "{}", "text/plain");
    EXPECT_EQ(r->status, 415);

    auto cli = d.client();
    EXPECT_EQ(cli->Get(("/v1/operations/" + std::string(32, 'a')).c_str())->status, 404);
    EXPECT_EQ(cli->Get("/v1/operations/nope")->status, 404);
    EXPECT_EQ(cli->Delete(("/v1/operations/" + std::string(32, 'b')).c_str())->status, 401);
    EXPECT_EQ(cli->Delete(("/v1/operations/" + std::string(32, 'b')).c_str(), bearer(std::string(64, '0')))->status, 404);
    // Without --admin-token-file nobody may list the operations.
    EXPECT_EQ(cli->Get("/v1/operations", bearer(kAdminToken))->status, 403);
    auto g = cli->Get("/v1/batches");
    EXPECT_EQ(g->status, 405);
    EXPECT_EQ(g->get_header_value("Allow"), "POST, OPTIONS");
    auto p = cli->Put(("/v1/operations/" + std::string(32, 'a')).c_str(), "", "application/json");
    EXPECT_EQ(p->status, 405);
    EXPECT_EQ(p->get_header_value("Allow"), "GET, HEAD, DELETE, OPTIONS");
    EXPECT_EQ(cli->Delete("/v1/operations")->status, 405);
}

TEST(Batches, DeleteCancels) {
    TempDir dir, work;
    Daemon d(dir.path(), {"--debug-compute-delay-ms", "800", "--admin-token-file", admin_token_file(work.path())});
    const std::string id = submit(d, forest(4, 1)), other = submit(d, forest(2, 1, 0.09));
    const std::string path = "/v1/operations/" + id;
    // Only the holder of its cancel token may cancel it: 401 without one (with the
    // challenge), 403 with another batch's token or a malformed header.
    auto r = d.client()->Delete(path.c_str());
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 401) << r->body;
    EXPECT_EQ(r->get_header_value("WWW-Authenticate"), "Bearer realm=\"cambium\"");
    EXPECT_EQ(d.client()->Delete(path.c_str(), bearer(tokens()[other]))->status, 403);
    EXPECT_EQ(d.client()->Delete(path.c_str(), httplib::Headers{{"Authorization", "Basic " + tokens()[id]}})->status, 401);
    EXPECT_EQ(d.client()->Delete(path.c_str(), bearer(tokens()[id] + "0"))->status, 403);
    EXPECT_EQ(get_op(d, id)["metadata"]["state"], "RUNNING");
    r = d.client()->Delete(path.c_str(), bearer(tokens()[id]));
    ASSERT_TRUE(r && r->status == 200) << (r ? r->body : "");
    const json op = json::parse(r->body);
    EXPECT_TRUE(op["done"].get<bool>());
    EXPECT_EQ(op["error"]["code"], 1);
    EXPECT_EQ(op["metadata"]["state"], "CANCELLED");
    EXPECT_FALSE(op.contains("response"));
    EXPECT_EQ(get_op(d, id)["metadata"]["state"], "CANCELLED");
    // cancelling again changes nothing
    r = d.client()->Delete(path.c_str(), bearer(tokens()[id]));
    EXPECT_EQ(json::parse(r->body)["metadata"]["state"], "CANCELLED");
    // An operator may cancel any operation.
    r = d.client()->Delete(("/v1/operations/" + other).c_str(), bearer(kAdminToken));
    ASSERT_TRUE(r && r->status == 200) << (r ? r->body : "");
    EXPECT_EQ(json::parse(r->body)["metadata"]["state"], "CANCELLED");
    EXPECT_EQ(metric_of(d, "cambium_batch_operations_total{outcome=\"cancelled\"}"), 2);
    EXPECT_EQ(metric_of(d, "cambium_batch_operations_active"), 0);
}

// `cambium batch` keeps the cancel token (OUTDIR/cancel_token, mode 0600) and `cambium
// cancel -o OUTDIR` uses it; the token's hash outlives a restart (only the hash is on
// disk), so the submitter can still cancel and others still cannot.
TEST(Batches, TheClientKeepsTheCancelTokenAndItOutlivesARestart) {
    TempDir dir, work;
    auto d = std::make_unique<Daemon>(dir.path(), std::vector<std::string>{"--debug-compute-delay-ms", "3000"});
    const int port = d->port();
    const std::string url = d->url(), spec = work.path() + "/forest.json", out = work.path() + "/out",
                      log = work.path() + "/cli.log";
    std::ofstream(spec) << forest(4, 1).dump();
    const std::string cmd = built("client/cambium") + " batch " + spec + " --server " + url + " -o " + out +
                            " --timeout 300 > " + log + " 2>&1";
    int batch_rc = -1;
    std::thread client([&] { batch_rc = WEXITSTATUS(std::system(cmd.c_str())); });
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (!fs::exists(out + "/cancel_token") && std::chrono::steady_clock::now() < until)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ASSERT_TRUE(fs::exists(out + "/cancel_token")) << read_text(log);
    EXPECT_EQ(fs::status(out + "/cancel_token").permissions() & fs::perms::all, fs::perms::owner_read | fs::perms::owner_write);
    std::string id = read_text(out + "/operation.txt"), token = read_text(out + "/cancel_token");
    while (!id.empty() && id.back() == '\n') id.pop_back();
    while (!token.empty() && token.back() == '\n') token.pop_back();
    ASSERT_EQ(token.size(), 64u);
    // the operation file on disk holds the token's hash, never the token
    const std::string record = read_text(dir.path() + "/operations/" + id + ".json");
    EXPECT_EQ(record.find(token), std::string::npos);
    EXPECT_NE(record.find("cancel_sha256"), std::string::npos) << record;

    const std::string cancel = built("client/cambium") + " cancel --server " + url + " -o " + out + " > " +
                               work.path() + "/cancel.log 2>&1";
    EXPECT_EQ(WEXITSTATUS(std::system(cancel.c_str())), 0) << read_text(work.path() + "/cancel.log");
    EXPECT_NE(read_text(work.path() + "/cancel.log").find("CANCELLED"), std::string::npos)
        << read_text(work.path() + "/cancel.log");
    client.join();
    EXPECT_EQ(batch_rc, 1) << read_text(log);  // the client reports the cancelled operation
    EXPECT_NE(read_text(log).find("cancelled"), std::string::npos) << read_text(log);

    d->stop(SIGKILL);
    d.reset();
    Daemon again(dir.path(), {"--listen", "127.0.0.1:" + std::to_string(port)});
    const std::string path = "/v1/operations/" + id;
    EXPECT_EQ(again.client()->Delete(path.c_str(), bearer(std::string(64, 'f')))->status, 403);
    auto r = again.client()->Delete(path.c_str(), bearer(token));
    ASSERT_TRUE(r && r->status == 200) << (r ? r->body : "");
    EXPECT_EQ(json::parse(r->body)["metadata"]["state"], "CANCELLED");
}

// kill -9 in the middle of a batch, a new cambiumd on the same port and cache: the
// operation resumes and finishes, its progress never went back, and `cambium batch`,
// polling all along, downloads the results.
TEST(Batches, KillNineMidBatchThenRestartResumesAndTheClientFinishes) {
    TempDir dir, work;
    auto d = std::make_unique<Daemon>(dir.path(), std::vector<std::string>{"--debug-compute-delay-ms", "600"});
    const int port = d->port();
    const std::string url = d->url(), spec = work.path() + "/forest.json", out = work.path() + "/out",
                      log = work.path() + "/cli.log";
    std::ofstream(spec) << forest(4, 3).dump();
    const std::string cmd = built("client/cambium") + " batch " + spec + " --server " + url + " -o " + out +
                            " --timeout 300 > " + log + " 2>&1";
    std::thread client([&] { EXPECT_EQ(WEXITSTATUS(std::system(cmd.c_str())), 0) << read_text(log); });
    // wait until the client submitted and at least one tree is done, then kill the daemon
    std::string id;
    uint64_t before = 0;
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (std::chrono::steady_clock::now() < until) {
        if (id.empty() && fs::exists(out + "/operation.txt")) {
            id = read_text(out + "/operation.txt");
            while (!id.empty() && id.back() == '\n') id.pop_back();
        }
        if (!id.empty()) {
            const json op = get_op(*d, id);
            before = op["metadata"]["progress"]["done"].get<uint64_t>();
            if (before > 0) break;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ASSERT_FALSE(id.empty()) << read_text(log);
    ASSERT_GT(before, 0u);
    ASSERT_LT(before, 12u) << "the batch finished before the kill";
    d->stop(SIGKILL);
    d.reset();
    std::this_thread::sleep_for(std::chrono::milliseconds(700));  // the client sees a dead server
    Daemon again(dir.path(), {"--listen", "127.0.0.1:" + std::to_string(port)});
    ASSERT_EQ(again.port(), port);
    std::vector<uint64_t> progress = {before};
    const json op = wait_done(again, id, &progress);
    client.join();
    for (size_t i = 1; i < progress.size(); ++i) EXPECT_GE(progress[i], progress[i - 1]) << "progress went back";
    EXPECT_EQ(op["metadata"]["state"], "SUCCEEDED") << op.dump();
    EXPECT_EQ(op["metadata"]["progress"]["done"], 12);
    EXPECT_EQ(metric_of(again, "cambium_batch_operations_total{outcome=\"resumed\"}"), 1);
    // the client downloaded everything
    const std::string printed = read_text(log);
    EXPECT_NE(printed.find("polling again"), std::string::npos) << printed;
    EXPECT_NE(printed.find("12 instances of 4 distinct trees"), std::string::npos) << printed;
    EXPECT_TRUE(fs::exists(out + "/scene.glb"));
    const json man = json::parse(read_text(out + "/manifest.json"));
    EXPECT_EQ(man["instances"].size(), 12u);
    size_t trees = 0;
    for (const auto& f : fs::directory_iterator(out + "/trees")) trees += f.path().extension() == ".glb";
    EXPECT_EQ(trees, 4u);
    EXPECT_EQ(read_text(out + "/scene.glb"), again.client()->Get(op["response"]["scene"].get<std::string>().c_str())->body);
}

// "impostor" in a batch (issue 26 part 2): each distinct tree's octahedral impostor is a
// cached asset named in the manifest with its switch distance; kill -9 while the first
// tree's impostor is being rendered (its mesh stored, no tree done yet), restart on the same
// cache: the operation completes with every impostor, and a second batch is all cache hits.
TEST(Batches, ImpostorsPerDistinctTreeSurviveAKillDuringTheirRender) {
    TempDir dir, work;
    const json defaults = {{"lsystem", {{"iterations", 5}}},
                           {"mesh", {{"voxel_size", 0.04}}},
                           {"foliage", {{"enabled", false}}},
                           {"impostor", {{"views", 16}, {"resolution", 128}}}};
    json trees = json::array();
    for (int i = 0; i < 4; ++i) trees.push_back({{"species", "white-oak"}, {"seed", 1 + i % 2}, {"position", {6 * i, 0, 0}}});
    const json body = {{"name", "impostors"}, {"defaults", defaults}, {"trees", trees}};
    auto d = std::make_unique<Daemon>(dir.path());
    const int port = d->port();
    const std::string id = submit(*d, body);
    auto entries = [&] {
        size_t n = 0;
        std::error_code ec;  // the daemon writes (and renames) entries meanwhile
        for (auto it = fs::recursive_directory_iterator(dir.path(), ec); !ec && it != fs::recursive_directory_iterator();
             it.increment(ec))
            n += it->path().extension() == ".cbm";
        return n;
    };
    bool during = false;
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (std::chrono::steady_clock::now() < until) {
        const json op = get_op(*d, id);
        ASSERT_FALSE(op["done"].get<bool>()) << "the batch finished before the kill: " << op.dump();
        if (entries() >= 1 && op["metadata"]["progress"]["done"].get<uint64_t>() == 0) {
            during = true;  // the first tree's mesh is stored; its impostor is not done
            break;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    ASSERT_TRUE(during);
    d->stop(SIGKILL);
    d.reset();
    Daemon again(dir.path(), {"--listen", "127.0.0.1:" + std::to_string(port)});
    const json op = wait_done(again, id);
    ASSERT_EQ(op["metadata"]["state"], "SUCCEEDED") << op.dump();
    auto cli = again.client();
    const json man = json::parse(cli->Get(op["response"]["manifest"].get<std::string>().c_str())->body);
    ASSERT_EQ(man["trees"].size(), 2u);
    for (const json& t : man["trees"]) {
        ASSERT_TRUE(t.contains("impostor")) << t.dump();
        const json& im = t["impostor"];
        EXPECT_EQ(im["views"], 16);
        EXPECT_EQ(im["resolution"], 128);
        EXPECT_GT(im["switch_distance"].get<double>(), 0);
        // switch distance: the ball's diameter over the resolution is one pixel of the view
        const double k = man.contains("lod_switch") ? 0 : 1080 / (2 * std::tan(M_PI / 6));
        if (k > 0) EXPECT_NEAR(im["switch_distance"].get<double>(), 2 * im["radius"].get<double>() / 128 * k, 1e-6);
        auto meta = cli->Get(im["asset"].get<std::string>().c_str());
        ASSERT_TRUE(meta && meta->status == 200) << im.dump();
        const json m = json::parse(meta->body);
        EXPECT_EQ(m.value("type", ""), "impostor") << meta->body;
        std::printf("impostor of %s: r %.2f m, from %.1f m\n", t["spec_pointer"].get<std::string>().c_str(),
                    im["radius"].get<double>(), im["switch_distance"].get<double>());
    }
    // The same forest again: everything (meshes and impostors) from the cache.
    const json second = wait_done(again, submit(again, body));
    EXPECT_EQ(second["metadata"]["state"], "SUCCEEDED");
    EXPECT_EQ(second["metadata"]["cache_hits"], 2) << second.dump();
    EXPECT_EQ(second["metadata"]["computed"], 0);
}

// POCL_DEVICES="pthread basic": PoCL exposes two CPU devices; the service opens both and
// the batch's trees run on both (per-device counters in /metrics).
TEST(Batches, TwoDevicesAreBothUsed) {
    TempDir dir;
    Daemon d(dir.path(), {}, {"POCL_DEVICES=pthread basic"});
    auto ready = d.client()->Get("/readyz");
    ASSERT_TRUE(ready && ready->status == 200);
    ASSERT_EQ(json::parse(ready->body)["devices"].size(), 2u) << ready->body;
    const json op = wait_done(d, submit(d, forest(8, 1, 0.05)));
    ASSERT_EQ(op["metadata"]["state"], "SUCCEEDED") << op.dump();
    EXPECT_EQ(op["metadata"]["devices"].size(), 2u) << op.dump();
    // A device's counters are closed just after its last tree ended the operation: poll.
    std::string metrics;
    std::vector<std::pair<std::string, double>> tasks;
    double total = 0;
    for (int k = 0; k < 500 && total != 8; ++k) {
        if (k) std::this_thread::sleep_for(std::chrono::milliseconds(10));
        metrics = d.client()->Get("/metrics")->body;
        tasks = series(metrics, "cambium_device_tasks_total");
        total = 0;
        for (const auto& [name, v] : tasks) total += v;
    }
    EXPECT_EQ(total, 8) << metrics;
    ASSERT_EQ(tasks.size(), 2u) << metrics;
    for (const auto& [name, v] : tasks) EXPECT_GT(v, 0) << name << " made no tree";
    for (const auto& [name, v] : series(metrics, "cambium_device_throughput_voxels_per_second")) EXPECT_GT(v, 0) << name;
    for (const auto& [name, v] : series(metrics, "cambium_device_busy_seconds_total")) EXPECT_GT(v, 0) << name;
}

// cambiumd end to end: a real process on 127.0.0.1 per test, with its own cache folder.
// Covers every endpoint and status code of docs/http.md: 200 206 304 400 403 404 405 406
// 413 415 416 422 503 504, the caching headers, CORS, the cache (hit after miss, shared
// keys, restart, eviction, corruption), single flight, the compute queue, the time
// budget, graceful shutdown and the CLI's --server mode. No wall-clock bounds: waits
// poll /metrics until a state is reached.
#include <gtest/gtest.h>

#include <map>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <random>
#include <thread>

#include <zlib.h>

#include "daemon.hpp"

using nlohmann::json;
using namespace cambium::test;

namespace {

const char* kJson = "application/json";

httplib::Result post_json(const Daemon& d, const std::string& path, const std::string& body,
                          httplib::Headers headers = {}) {
    return d.client()->Post(path.c_str(), headers, body, kJson);
}

json body_json(const httplib::Result& r) {
    auto j = json::parse(r->body, nullptr, false);
    return j.is_discarded() ? json() : j;
}

// A problem+json answer with this status (and pointer, unless null).
void expect_problem(const httplib::Result& r, int status, const char* pointer = nullptr, const char* type = nullptr) {
    ASSERT_TRUE(r) << httplib::to_string(r.error());
    EXPECT_EQ(r->status, status) << r->body;
    EXPECT_EQ(r->get_header_value("Content-Type"), "application/problem+json") << r->body;
    const json j = body_json(r);
    ASSERT_TRUE(j.is_object()) << r->body;
    EXPECT_EQ(j.value("status", 0), status) << r->body;
    EXPECT_EQ(j.value("type", std::string()).rfind("https://cambium.dev/problems/", 0), 0u) << r->body;
    EXPECT_FALSE(j.value("title", std::string()).empty()) << r->body;
    EXPECT_FALSE(j.value("detail", std::string()).empty()) << r->body;
    if (pointer) {
        EXPECT_EQ(j.value("pointer", std::string("<none>")), pointer) << r->body;
    }
    if (type) {
        EXPECT_EQ(j.value("type", std::string()), std::string("https://cambium.dev/problems/") + type) << r->body;
    }
}

// Polls until pred() holds (the daemon's state is reached); false after a long time.
template <class P>
bool eventually(P pred) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (std::chrono::steady_clock::now() < until) {
        if (pred()) return true;
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return false;
}

json mesh_ok(const Daemon& d, const json& spec) {
    auto r = post_json(d, "/v1/meshes", spec.dump());
    if (!r) {
        ADD_FAILURE() << httplib::to_string(r.error());
        return json();
    }
    EXPECT_EQ(r->status, 200) << r->body;
    return body_json(r);
}

}  // namespace

TEST(Operations, HealthReadyMetricsAndDocuments) {
    TempDir dir;
    Daemon d(dir.path());
    auto c = d.client();
    auto h = c->Get("/healthz");
    ASSERT_TRUE(h);
    EXPECT_EQ(h->status, 200);
    EXPECT_EQ(body_json(h)["status"], "ok");

    auto r = c->Get("/readyz");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200);
    const json rj = body_json(r);
    EXPECT_EQ(rj["status"], "ready");
    EXPECT_EQ(rj["checks"]["kernels"], true);
    EXPECT_EQ(rj["checks"]["cache_writable"], true);

    auto o = c->Get("/openapi.json");
    ASSERT_TRUE(o);
    EXPECT_EQ(o->status, 200);
    EXPECT_EQ(o->get_header_value("Content-Type"), kJson);
    const json doc = body_json(o);
    EXPECT_EQ(doc.value("openapi", std::string()).rfind("3.1", 0), 0u);
    EXPECT_EQ(doc, json::parse(read_text(source_file("proto/openapi.json"))));
    for (const char* p : {"/v1/meshes", "/v1/assets/{key}.{ext}", "/v1/field", "/v1/skeletons", "/healthz", "/readyz",
                          "/metrics", "/openapi.json", "/spec-v1.schema.json"})
        EXPECT_TRUE(doc["paths"].contains(p)) << p;
    const std::string etag = o->get_header_value("ETag");
    ASSERT_FALSE(etag.empty());
    auto o304 = c->Get("/openapi.json", {{"If-None-Match", etag}});
    ASSERT_TRUE(o304);
    EXPECT_EQ(o304->status, 304);

    auto s = c->Get("/spec-v1.schema.json");
    ASSERT_TRUE(s);
    EXPECT_EQ(s->status, 200);
    EXPECT_EQ(json::parse(s->body), json::parse(read_text(source_file("proto/spec-v1.schema.json"))));

    auto m = c->Get("/metrics");
    ASSERT_TRUE(m);
    EXPECT_EQ(m->status, 200);
    EXPECT_EQ(m->get_header_value("Content-Type").rfind("text/plain; version=0.0.4", 0), 0u);
    for (const char* line :
         {"# TYPE cambium_http_requests_total counter", "# TYPE cambium_http_request_duration_seconds histogram",
          "# TYPE cambium_cache_hits_total counter", "# TYPE cambium_cache_evictions_total counter",
          "# TYPE cambium_compute_seconds_total counter", "# TYPE cambium_compute_queue_depth gauge",
          "# TYPE cambium_cache_bytes gauge"})
        EXPECT_NE(m->body.find(line), std::string::npos) << line;
    EXPECT_EQ(metric(m->body, "cambium_http_requests_total{route=\"/healthz\",status=\"200\"}"), 1);
    EXPECT_EQ(metric(m->body, "cambium_http_request_duration_seconds_count{route=\"/healthz\"}"), 1);
    EXPECT_EQ(metric(m->body, "cambium_http_request_duration_seconds_bucket{route=\"/healthz\",le=\"+Inf\"}"), 1);
    EXPECT_EQ(metric(m->body, "cambium_compute_queue_depth"), 0);
    EXPECT_EQ(metric(m->body, "cambium_ready"), 1);
    EXPECT_EQ(d.stop(), 0) << d.log();
}

TEST(Meshes, MissThenHitThenAsset) {
    TempDir dir;
    Daemon d(dir.path());
    const json spec = two_branch();
    const json a = mesh_ok(d, spec);
    ASSERT_TRUE(a.is_object());
    EXPECT_EQ(a["cache"], "miss");
    const std::string key = a["key"];
    EXPECT_EQ(key.size(), 64u);
    EXPECT_EQ(a["asset"], "/v1/assets/" + key + ".glb");
    EXPECT_EQ(a["format"], "glb");
    EXPECT_EQ(a["skeleton_hash"].get<std::string>().size(), 64u);
    EXPECT_GT(a["bytes"].get<int>(), 1000);
    EXPECT_GT(a["vertices"].get<int>(), 100);
    EXPECT_GT(a["triangles"].get<int>(), 100);
    EXPECT_EQ(a["internodes"], 2);
    EXPECT_EQ(a["bounds"]["min"].size(), 3u);
    EXPECT_LT(a["bounds"]["min"][2].get<double>(), 0);
    EXPECT_GT(a["bounds"]["max"][2].get<double>(), 3.8);
    for (const char* t : {"parse", "key", "wait", "skeleton", "evaluate", "mesh", "encode", "total"})
        EXPECT_TRUE(a["timings_ms"].contains(t)) << t;

    const json b = mesh_ok(d, spec);
    EXPECT_EQ(b["cache"], "hit");
    EXPECT_EQ(b["key"], key);
    EXPECT_EQ(b["bytes"], a["bytes"]);
    EXPECT_EQ(b["triangles"], a["triangles"]);
    EXPECT_EQ(b["bounds"], a["bounds"]);
    EXPECT_FALSE(b["timings_ms"].contains("evaluate"));

    auto g = d.client()->Get(a["asset"].get<std::string>().c_str());
    ASSERT_TRUE(g);
    EXPECT_EQ(g->status, 200);
    EXPECT_EQ(g->get_header_value("Content-Type"), "model/gltf-binary");
    EXPECT_EQ(g->get_header_value("ETag"), "\"" + key + "\"");
    EXPECT_EQ(g->get_header_value("Cache-Control"), "public, max-age=31536000, immutable");
    EXPECT_EQ(g->get_header_value("Accept-Ranges"), "bytes");
    EXPECT_EQ(g->body.size(), a["bytes"].get<size_t>());
    EXPECT_EQ(g->body.substr(0, 4), "glTF");

    const std::string m = d.client()->Get("/metrics")->body;
    EXPECT_EQ(metric(m, "cambium_mesh_requests_total{cache=\"miss\"}"), 1);
    EXPECT_EQ(metric(m, "cambium_mesh_requests_total{cache=\"hit\"}"), 1);
    EXPECT_EQ(metric(m, "cambium_cache_computes_total"), 1);
    EXPECT_EQ(metric(m, "cambium_http_requests_total{route=\"/v1/meshes\",status=\"200\"}"), 2);
    EXPECT_EQ(metric(m, "cambium_http_requests_total{route=\"/v1/assets/{key}.{ext}\",status=\"200\"}"), 1);
    EXPECT_GT(metric(m, "cambium_compute_seconds_total{stage=\"kernel\"}"), 0);
    EXPECT_GT(metric(m, "cambium_compute_seconds_total{stage=\"contour\"}"), 0);
    EXPECT_GE(metric(m, "cambium_cache_hits_total{tier=\"memory\"}"), 1);
    EXPECT_GT(metric(m, "cambium_cache_bytes{tier=\"memory\"}"), 1000);
    EXPECT_GT(metric(m, "cambium_cache_bytes{tier=\"disk\"}"), 1000);
    EXPECT_EQ(metric(m, "cambium_compute_duration_seconds_count{kind=\"mesh\"}"), 1);
}

// "lod" (issue 9 part 3): the answer lists every level as its own asset, with triangle
// counts and the shared quantization; a level evicted from the cache makes the chain again.
TEST(Meshes, LevelsOfDetailAreAssets) {
    TempDir dir;
    Daemon d(dir.path());
    json spec = two_branch();
    spec["lod"] = {{{"ratio", 0.3}}, {{"voxel_size", 0.06}, {"ratio", 0.5}}};
    const json a = mesh_ok(d, spec);
    ASSERT_TRUE(a.contains("lods")) << a.dump();
    ASSERT_EQ(a["lods"].size(), 3u);
    EXPECT_EQ(a["lods"][0]["key"], a["key"]);
    EXPECT_EQ(a["lods"][0]["triangles"], a["triangles"]);
    EXPECT_GT(a["quantization"]["position_bits"].get<int>(), 7);
    EXPECT_EQ(a["quantization"]["origin"].size(), 3u);
    long prev = 1L << 40;
    for (const json& l : a["lods"]) {
        EXPECT_LT(l["triangles"].get<long>(), prev);
        prev = l["triangles"].get<long>();
        auto g = d.client()->Get(l["asset"].get<std::string>().c_str());
        ASSERT_TRUE(g);
        EXPECT_EQ(g->status, 200);
        EXPECT_EQ(g->get_header_value("Content-Type"), "model/gltf-binary");
        EXPECT_EQ(g->body.size(), l["bytes"].get<size_t>());
    }
    const json b = mesh_ok(d, spec);
    EXPECT_EQ(b["cache"], "hit");
    EXPECT_EQ(b["lods"], a["lods"]);
    // errors name the level
    spec["lod"] = {{{"ratio", 0.3}}, {{"ratio", 0.5}}};
    auto bad = post_json(d, "/v1/meshes", spec.dump());
    ASSERT_TRUE(bad);
    EXPECT_EQ(bad->status, 422);
    EXPECT_EQ(body_json(bad)["pointer"], "/lod/1/ratio");
    spec["lod"] = {{{"ratio", 1.5}}};
    bad = post_json(d, "/v1/volumes", spec.dump());
    ASSERT_TRUE(bad);
    EXPECT_EQ(bad->status, 422);
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// POST /v1/previews (issue 9 part 2): a sphere-traced PNG, cached like any asset; a mesh
// request with "thumbnail": true links the same asset.
TEST(Previews, APngAssetAndAMeshThumbnail) {
    TempDir dir;
    Daemon d(dir.path());
    json spec = two_branch();
    spec["preview"] = {{"width", 200}, {"height", 300}, {"camera", {{"azimuth", 40}}}};
    auto r = post_json(d, "/v1/previews", spec.dump());
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const json a = body_json(r);
    EXPECT_EQ(a["format"], "png");
    EXPECT_EQ(a["width"], 200);
    EXPECT_EQ(a["height"], 300);
    EXPECT_EQ(a["cache"], "miss");
    std::printf("preview: %s of the image shows the tree\n", a["hit_fraction"].dump().c_str());
    EXPECT_GT(a["hit_fraction"].get<double>(), 0.05);
    EXPECT_LT(a["hit_fraction"].get<double>(), 0.6);
    const std::string asset = a["asset"];
    EXPECT_EQ(asset, "/v1/assets/" + a["key"].get<std::string>() + ".png");
    auto g = d.client()->Get(asset.c_str());
    ASSERT_TRUE(g);
    EXPECT_EQ(g->status, 200);
    EXPECT_EQ(g->get_header_value("Content-Type"), "image/png");
    ASSERT_GT(g->body.size(), 33u);
    EXPECT_EQ(g->body.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
    auto be32 = [&](size_t at) {
        return (uint32_t(uint8_t(g->body[at])) << 24) | (uint32_t(uint8_t(g->body[at + 1])) << 16) |
               (uint32_t(uint8_t(g->body[at + 2])) << 8) | uint32_t(uint8_t(g->body[at + 3]));
    };
    EXPECT_EQ(g->body.substr(12, 4), "IHDR");
    EXPECT_EQ(be32(16), 200u);
    EXPECT_EQ(be32(20), 300u);
    // the bytes themselves with Accept: image/png, from the cache
    auto b = post_json(d, "/v1/previews", spec.dump(), {{"Accept", "image/png"}});
    ASSERT_TRUE(b);
    EXPECT_EQ(b->status, 200);
    EXPECT_EQ(b->get_header_value("Content-Type"), "image/png");
    EXPECT_EQ(b->get_header_value("X-Cambium-Cache"), "hit");
    EXPECT_EQ(b->body, g->body);
    // a mesh with "thumbnail": true links the preview of the same spec
    spec["thumbnail"] = true;
    const json m = mesh_ok(d, spec);
    EXPECT_EQ(m["thumbnail"], asset);
    EXPECT_EQ(m["format"], "glb");
    spec.erase("preview");
    const json m2 = mesh_ok(d, spec);
    EXPECT_EQ(m2["key"], m["key"]);  // the preview options do not touch the mesh
    ASSERT_TRUE(m2["thumbnail"].is_string());
    EXPECT_NE(m2["thumbnail"], asset);
    auto t = d.client()->Get(m2["thumbnail"].get<std::string>().c_str());
    ASSERT_TRUE(t);
    EXPECT_EQ(t->status, 200);
    EXPECT_EQ(t->get_header_value("Content-Type"), "image/png");
    // errors name the field
    spec["preview"] = {{"width", 10}};
    auto bad = post_json(d, "/v1/previews", spec.dump());
    ASSERT_TRUE(bad);
    EXPECT_EQ(bad->status, 422);
    EXPECT_EQ(body_json(bad)["pointer"], "/preview/width");
    spec["preview"] = {{"light", {{"direction", {0, 0, 0}}}}};
    bad = post_json(d, "/v1/previews", spec.dump());
    ASSERT_TRUE(bad);
    EXPECT_EQ(body_json(bad)["pointer"], "/preview/light/direction");
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// POST /v1/impostors (issue 26 part 2): the metadata with the atlases' and the quad's
// assets, all served by GET /v1/assets; the same spec again is a cache hit (no render:
// the same key and parts); other options another key; errors name the member.
TEST(Impostors, MetadataPartsAndCacheHit) {
    TempDir dir;
    Daemon d(dir.path());
    json spec = {{"species", "paper-birch"}, {"seed", 1}, {"lsystem", {{"iterations", 6}}}};
    spec["impostor"] = {{"views", 4}, {"resolution", 32}};
    auto r = post_json(d, "/v1/impostors", spec.dump());
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const json a = body_json(r);
    EXPECT_EQ(a["type"], "impostor");
    EXPECT_EQ(a["cache"], "miss");
    EXPECT_EQ(a["views"], 4);
    EXPECT_EQ(a["resolution"], 32);
    EXPECT_EQ(a["atlas"], 128);
    EXPECT_EQ(a["mapping"], "hemi-octahedral");
    EXPECT_EQ(a["frame"], "gltf-y-up");
    EXPECT_GT(a["sphere"]["radius"].get<double>(), 0);
    EXPECT_GT(a["coverage"].get<double>(), 0.02) << a.dump();
    ASSERT_TRUE(a.contains("foliage")) << a.dump();
    EXPECT_GT(a["foliage"]["leaves"].get<size_t>(), 10u);
    const std::string key = a["key"];
    EXPECT_EQ(a["asset"], "/v1/assets/" + key + ".json");
    EXPECT_EQ(r->get_header_value("Location"), a["asset"]);
    std::printf("impostor: %s\n", a.dump().c_str());
    // the document itself
    auto doc = d.client()->Get(a["asset"].get<std::string>().c_str());
    ASSERT_TRUE(doc);
    EXPECT_EQ(doc->status, 200);
    const json stored = json::parse(doc->body);
    EXPECT_EQ(stored["images"], a["images"]);
    // the parts
    for (const char* part : {"color", "normal_depth"}) {
        const std::string path = a["images"][part];
        EXPECT_EQ(path, "/v1/assets/" + a["parts"][part].get<std::string>() + ".png");
        auto g = d.client()->Get(path.c_str());
        ASSERT_TRUE(g);
        ASSERT_EQ(g->status, 200) << path;
        EXPECT_EQ(g->get_header_value("Content-Type"), "image/png");
        EXPECT_EQ(g->body.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
        EXPECT_EQ(g->body.substr(12, 4), "IHDR");
        EXPECT_EQ(uint8_t(g->body[19]), 128);  // width (low byte), 128 px
        EXPECT_EQ(uint8_t(g->body[25]), 6);    // colour type RGBA
        EXPECT_EQ(a["part_bytes"][part].get<size_t>(), g->body.size());
    }
    auto q = d.client()->Get(a["quad"].get<std::string>().c_str());
    ASSERT_TRUE(q);
    ASSERT_EQ(q->status, 200);
    EXPECT_EQ(q->body.substr(0, 4), "glTF");
    EXPECT_NE(q->body.find("cambium_impostor"), std::string::npos);
    // again: a hit, the same parts
    r = post_json(d, "/v1/impostors", spec.dump());
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const json b = body_json(r);
    EXPECT_EQ(b["cache"], "hit");
    EXPECT_EQ(b["key"], key);
    EXPECT_EQ(b["parts"], a["parts"]);
    EXPECT_EQ(b["compute_ms"], a["compute_ms"]);  // the stored compute, not a new one
    // "impostor": true: the defaults, another key
    spec["impostor"] = true;
    spec["foliage"] = {{"enabled", false}};
    spec["lsystem"]["iterations"] = 4;
    r = post_json(d, "/v1/impostors", spec.dump());
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const json c = body_json(r);
    EXPECT_NE(c["key"], key);
    EXPECT_EQ(c["views"], 8);
    EXPECT_EQ(c["resolution"], 128);
    EXPECT_EQ(c["atlas"], 1024);
    EXPECT_FALSE(c.contains("foliage"));
    // errors
    spec["impostor"] = {{"views", 32}, {"resolution", 256}};
    expect_problem(post_json(d, "/v1/impostors", spec.dump()), 422, "/impostor/resolution", "limit-exceeded");
    spec["impostor"] = {{"resolution", 100}};
    expect_problem(post_json(d, "/v1/impostors", spec.dump()), 422, "/impostor/resolution");
    spec["impostor"] = true;
    spec["format"] = "glb";
    expect_problem(post_json(d, "/v1/impostors", spec.dump()), 422, "/format");
    spec.erase("format");
    expect_problem(post_json(d, "/v1/impostors", spec.dump(), {{"Accept", "image/png"}}), 406);
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// A preview with leaves (issue 24 part 3) answers "foliage" as the .glb's answer does:
// the same leaves, leaf meshes and triangles; its thumbnail is that preview.
TEST(Previews, FoliageInTheAnswer) {
    TempDir dir;
    Daemon d(dir.path());
    json spec = {{"species", "paper-birch"}, {"seed", 1}, {"lsystem", {{"iterations", 7}}}, {"mesh", {{"voxel_size", 0.03}}}};
    spec["preview"] = {{"width", 96}, {"height", 96}};
    auto r = post_json(d, "/v1/previews", spec.dump());
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const json p = body_json(r);
    ASSERT_TRUE(p.contains("foliage")) << p.dump();
    EXPECT_GT(p["foliage"]["leaves"].get<size_t>(), 100u);
    spec["thumbnail"] = true;
    const json m = mesh_ok(d, spec);
    EXPECT_EQ(m["foliage"], p["foliage"]);
    EXPECT_EQ(m["thumbnail"], p["asset"]);
    spec["foliage"] = {{"enabled", false}};
    spec.erase("thumbnail");
    r = post_json(d, "/v1/previews", spec.dump());
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const json bare = body_json(r);
    EXPECT_FALSE(bare.contains("foliage"));
    EXPECT_NE(bare["key"], p["key"]);
    EXPECT_LT(bare["hit_fraction"].get<double>(), p["hit_fraction"].get<double>());
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// "bark" (issue 8): a mesh answer with the bark's figures; other endpoints refuse it.
TEST(Meshes, GeometricBarkThroughTheService) {
    TempDir dir;
    Daemon d(dir.path());
    json spec = json::parse(read_text(source_file("proto/examples/bark.json")));
    const json a = mesh_ok(d, spec);
    ASSERT_TRUE(a.contains("bark")) << a.dump();
    EXPECT_EQ(a["bark"]["surface"], "both");
    EXPECT_GT(a["bark"]["triangles"].get<long>(), 1000);
    EXPECT_GT(a["bark"]["features"].get<long>(), 10);
    EXPECT_GT(a["bark"]["coverage"].get<double>(), 0.8);
    auto g = d.client()->Get(a["asset"].get<std::string>().c_str());
    ASSERT_TRUE(g);
    EXPECT_EQ(g->status, 200);
    EXPECT_NE(g->body.find("COLOR_0"), std::string::npos);
    EXPECT_EQ(mesh_ok(d, spec)["cache"], "hit");
    auto bad = post_json(d, "/v1/volumes", spec.dump());
    ASSERT_TRUE(bad);
    EXPECT_EQ(bad->status, 422);
    EXPECT_EQ(body_json(bad)["pointer"], "/bark/surface");
    spec["bark"]["age"] = 2;
    bad = post_json(d, "/v1/meshes", spec.dump());
    ASSERT_TRUE(bad);
    EXPECT_EQ(bad->status, 422);
    EXPECT_EQ(body_json(bad)["pointer"], "/bark/age");
    EXPECT_EQ(d.stop(), 0) << d.log();
}

TEST(Meshes, ReformattedAndReorderedSpecSharesTheKey) {
    TempDir dir;
    Daemon d(dir.path());
    const json a = mesh_ok(d, two_branch());
    // Same tree: other key order, whitespace, number spelling, internode order, and the
    // default model written out.
    const std::string text = R"({ "mesh" : { "voxel_size" : 5e-2 },
      "model": {"type": "blobtree", "bulge_reduction": true},
      "skeleton": { "internodes": [
        {"tip_radius": 1e-1, "base_radius": 0.20, "end": [2.0, 0, 1.9], "start": [0, 0.0, 1.90], "parent": 0, "id": 1},
        {"parent": null, "id": 0, "start": [0,0,0], "end": [0, 0, 3.8], "tip_radius": 0.3, "base_radius": 0.5} ] } })";
    auto r = post_json(d, "/v1/meshes", text);
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const json b = body_json(r);
    EXPECT_EQ(b["key"], a["key"]);
    EXPECT_EQ(b["skeleton_hash"], a["skeleton_hash"]);
    EXPECT_EQ(b["cache"], "hit");
    // Another format or voxel size is another key, the same skeleton.
    const json c = mesh_ok(d, two_branch(0, 0.05, "drc"));
    EXPECT_NE(c["key"], a["key"]);
    EXPECT_EQ(c["skeleton_hash"], a["skeleton_hash"]);
    EXPECT_EQ(c["asset"], "/v1/assets/" + c["key"].get<std::string>() + ".drc");
}

TEST(Meshes, BytesWhenAcceptAsksForThem) {
    TempDir dir;
    Daemon d(dir.path());
    auto r = post_json(d, "/v1/meshes", two_branch().dump(), {{"Accept", "model/gltf-binary"}});
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    EXPECT_EQ(r->get_header_value("Content-Type"), "model/gltf-binary");
    EXPECT_EQ(r->body.substr(0, 4), "glTF");
    const std::string key = r->get_header_value("X-Cambium-Key");
    ASSERT_EQ(key.size(), 64u);
    EXPECT_EQ(r->get_header_value("ETag"), "\"" + key + "\"");
    EXPECT_EQ(r->get_header_value("Location"), "/v1/assets/" + key + ".glb");
    EXPECT_EQ(r->get_header_value("X-Cambium-Format"), "glb");
    EXPECT_EQ(r->get_header_value("X-Cambium-Cache"), "miss");
    EXPECT_EQ(r->get_header_value("X-Cambium-Bytes"), std::to_string(r->body.size()));
    EXPECT_GT(std::stoi(r->get_header_value("X-Cambium-Triangles")), 100);
    EXPECT_GT(std::stoi(r->get_header_value("X-Cambium-Vertices")), 100);
    EXPECT_EQ(r->get_header_value("X-Cambium-Skeleton-Hash").size(), 64u);
    const std::string bounds = r->get_header_value("X-Cambium-Bounds");
    EXPECT_EQ(std::count(bounds.begin(), bounds.end(), ','), 5) << bounds;
    EXPECT_NE(r->get_header_value("Server-Timing").find("total;dur="), std::string::npos);
    auto g = d.client()->Get(("/v1/assets/" + key + ".glb").c_str());
    ASSERT_TRUE(g);
    EXPECT_EQ(g->body, r->body);

    // No format in the body: Accept application/octet-stream picks drc.
    auto drc = post_json(d, "/v1/meshes", two_branch().dump(), {{"Accept", "application/octet-stream"}});
    ASSERT_TRUE(drc);
    ASSERT_EQ(drc->status, 200) << drc->body;
    EXPECT_EQ(drc->get_header_value("Content-Type"), "application/octet-stream");
    EXPECT_EQ(drc->body.substr(0, 5), "DRACO");
    EXPECT_EQ(drc->get_header_value("X-Cambium-Format"), "drc");

    // q-values: JSON preferred over bytes.
    auto jq = post_json(d, "/v1/meshes", two_branch().dump(), {{"Accept", "model/gltf-binary;q=0.5, application/json"}});
    ASSERT_TRUE(jq);
    EXPECT_EQ(jq->get_header_value("Content-Type"), kJson);
    EXPECT_EQ(body_json(jq)["cache"], "hit");

    // 406: a drc mesh as glTF, or a type the server does not make.
    expect_problem(post_json(d, "/v1/meshes", two_branch(0, 0.05, "drc").dump(), {{"Accept", "model/gltf-binary"}}), 406,
                   nullptr, "not-acceptable");
    expect_problem(post_json(d, "/v1/meshes", two_branch().dump(), {{"Accept", "text/html"}}), 406, nullptr,
                   "not-acceptable");
}

// A conditional GET (or HEAD) of a key that is not in the cache is 404, as without the
// condition: the condition is evaluated on the asset, after the lookup (before, "*" and
// the key's own ETag were 304 with "immutable" for a key that never existed).
// --metrics-listen (deploy/k8s: a port the Service does not expose): /metrics is served
// there, in the same text as before, and is 404 on the API port; the metrics port serves
// nothing else.
TEST(Metrics, SeparateListenAddressKeepsMetricsOffTheApiPort) {
    const int mport = [] {  // a free port (bound, read, released)
        const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        socklen_t len = sizeof a;
        ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
        ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
        ::close(fd);
        return int(ntohs(a.sin_port));
    }();
    TempDir dir;
    Daemon d(dir.path(), {"--metrics-listen", "127.0.0.1:" + std::to_string(mport)});
    auto api = d.client();
    ASSERT_EQ(api->Get("/healthz")->status, 200);
    auto hidden = api->Get("/metrics");
    ASSERT_TRUE(hidden);
    EXPECT_EQ(hidden->status, 404);
    EXPECT_EQ(hidden->body.find("cambium_http_requests_total"), std::string::npos);
    httplib::Client mc("127.0.0.1", mport);
    auto m = mc.Get("/metrics");
    ASSERT_TRUE(m) << httplib::to_string(m.error()) << "\n" << d.log();
    EXPECT_EQ(m->status, 200);
    EXPECT_EQ(m->get_header_value("Content-Type").rfind("text/plain; version=0.0.4", 0), 0u);
    EXPECT_EQ(metric(m->body, "cambium_http_requests_total{route=\"/healthz\",status=\"200\"}"), 1);
    EXPECT_EQ(metric(m->body, "cambium_ready"), 1);
    for (const char* path : {"/healthz", "/v1/species", "/openapi.json"}) {
        auto r = mc.Get(path);
        ASSERT_TRUE(r) << path;
        EXPECT_EQ(r->status, 404) << path;
    }
    EXPECT_EQ(d.stop(), 0) << d.log();
    // a port the daemon cannot bind: it does not start
    const int rc = exit_status_of(built("server/cambiumd/cambiumd"),
                                  "--listen 127.0.0.1:0 --cache-dir " + dir.path() + "/x --metrics-listen 192.0.2.1:9");
    EXPECT_NE(rc, 0);
}

TEST(Assets, ConditionalGetOfMissingKeyIs404) {
    TempDir dir;
    Daemon d(dir.path());
    const json a = mesh_ok(d, two_branch());
    const std::string key = a["key"];
    std::string missing = key;
    missing[0] = missing[0] == 'f' ? 'e' : 'f';
    auto c = d.client();
    for (const std::string& path : {"/v1/assets/" + missing + ".glb", "/v1/assets/" + key + ".drc"}) {
        const std::string k = path.substr(11, 64);
        for (const std::string& inm : {std::string("*"), "\"" + k + "\"", "W/\"" + k + "\"", "\"" + k + "-gzip\""}) {
            for (const bool head : {false, true}) {
                SCOPED_TRACE(path + " If-None-Match: " + inm + (head ? " (HEAD)" : ""));
                const httplib::Headers h = {{"If-None-Match", inm}, {"Accept-Encoding", "gzip"}};
                auto r = head ? c->Head(path.c_str(), h) : c->Get(path.c_str(), h);
                ASSERT_TRUE(r);
                EXPECT_EQ(r->status, 404);
                EXPECT_EQ(r->get_header_value("Cache-Control").find("immutable"), std::string::npos);
                EXPECT_TRUE(r->get_header_value("ETag").empty());
            }
        }
    }
    // The asset that exists still answers 304 to the same conditions.
    auto hit = c->Get(a["asset"].get<std::string>().c_str(), {{"If-None-Match", "*"}});
    ASSERT_TRUE(hit);
    EXPECT_EQ(hit->status, 304);
}

TEST(Assets, ConditionalRequestsAndRanges) {
    TempDir dir;
    Daemon d(dir.path());
    const json a = mesh_ok(d, two_branch());
    const std::string path = a["asset"], key = a["key"], etag = "\"" + key + "\"";
    const size_t size = a["bytes"];
    auto c = d.client();
    const std::string whole = c->Get(path.c_str())->body;
    ASSERT_EQ(whole.size(), size);

    for (const std::string& inm : {etag, "W/" + etag, std::string("*"), "\"other\", " + etag}) {
        auto r = c->Get(path.c_str(), {{"If-None-Match", inm}});
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 304) << inm;
        EXPECT_TRUE(r->body.empty());
        EXPECT_EQ(r->get_header_value("ETag"), etag);
        EXPECT_EQ(r->get_header_value("Cache-Control"), "public, max-age=31536000, immutable");
    }
    auto other = c->Get(path.c_str(), {{"If-None-Match", "\"other\""}});
    EXPECT_EQ(other->status, 200);

    auto r1 = c->Get(path.c_str(), {{"Range", "bytes=0-9"}});
    ASSERT_TRUE(r1);
    EXPECT_EQ(r1->status, 206);
    EXPECT_EQ(r1->body, whole.substr(0, 10));
    EXPECT_EQ(r1->get_header_value("Content-Range"), "bytes 0-9/" + std::to_string(size));
    auto r2 = c->Get(path.c_str(), {{"Range", "bytes=-16"}});
    EXPECT_EQ(r2->status, 206);
    EXPECT_EQ(r2->body, whole.substr(size - 16));
    auto r3 = c->Get(path.c_str(), {{"Range", "bytes=100-"}});
    EXPECT_EQ(r3->status, 206);
    EXPECT_EQ(r3->body, whole.substr(100));
    auto r4 = c->Get(path.c_str(), {{"Range", "bytes=10-999999999"}});
    EXPECT_EQ(r4->status, 206);
    EXPECT_EQ(r4->body, whole.substr(10));
    EXPECT_EQ(r4->get_header_value("Content-Range"),
              "bytes 10-" + std::to_string(size - 1) + "/" + std::to_string(size));

    auto r416 = c->Get(path.c_str(), {{"Range", "bytes=" + std::to_string(size) + "-"}});
    expect_problem(r416, 416, nullptr, "range-not-satisfiable");
    EXPECT_EQ(r416->get_header_value("Content-Range"), "bytes */" + std::to_string(size));

    // Several ranges: the whole body, never multipart.
    auto multi = c->Get(path.c_str(), {{"Range", "bytes=0-9,20-29,40-49"}});
    EXPECT_EQ(multi->status, 200);
    EXPECT_EQ(multi->body, whole);
    EXPECT_EQ(multi->get_header_value("Content-Type"), "model/gltf-binary");
    // If-Range with another validator: the whole body.
    auto ifr = c->Get(path.c_str(), {{"Range", "bytes=0-9"}, {"If-Range", "\"old\""}});
    EXPECT_EQ(ifr->status, 200);
    EXPECT_EQ(ifr->body.size(), size);
    auto ifr2 = c->Get(path.c_str(), {{"Range", "bytes=0-9"}, {"If-Range", etag}});
    EXPECT_EQ(ifr2->status, 206);

    auto head = c->Head(path.c_str());
    ASSERT_TRUE(head);
    EXPECT_EQ(head->status, 200);
    EXPECT_EQ(head->get_header_value("Content-Length"), std::to_string(size));
    EXPECT_TRUE(head->body.empty());

    // A range on anything but an asset is ignored.
    auto hz = c->Get("/healthz", {{"Range", "bytes=0-1"}});
    EXPECT_EQ(hz->status, 200);
    EXPECT_EQ(body_json(hz)["status"], "ok");
}

// Inflates a gzip stream (zlib, independent of the server's code path).
std::string inflate_gzip(const std::string& gz) {
    z_stream z{};
    EXPECT_EQ(inflateInit2(&z, 15 + 16), Z_OK);
    std::string out;
    char buf[1 << 15];
    z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(gz.data()));
    z.avail_in = uInt(gz.size());
    int rc = Z_OK;
    while (rc == Z_OK) {
        z.next_out = reinterpret_cast<Bytef*>(buf);
        z.avail_out = sizeof buf;
        rc = inflate(&z, Z_NO_FLUSH);
        out.append(buf, sizeof buf - z.avail_out);
        if (rc == Z_BUF_ERROR) break;
    }
    inflateEnd(&z);
    EXPECT_EQ(rc, Z_STREAM_END) << "not a whole gzip stream";
    return out;
}

// The gzip representation of an asset: made once at cache write, sent to clients that accept
// gzip with its own ETag, decodes to the asset's bytes, and Range / If-Range / If-None-Match
// work on it; a client without Accept-Encoding gets the identity bytes.
TEST(Assets, GzipRepresentation) {
    TempDir dir;
    Daemon d(dir.path());
    json spec = two_branch();
    spec["compression"] = "meshopt";
    const json a = mesh_ok(d, spec);
    EXPECT_EQ(a.value("compression", std::string()), "meshopt") << a.dump();
    const std::string path = a["asset"], key = a["key"];
    const std::string id_etag = "\"" + key + "\"", gz_etag = "\"" + key + "-gzip\"";
    auto c = d.client();
    c->set_decompress(false);  // the gzip bytes as sent

    auto id = c->Get(path.c_str(), {{"Accept-Encoding", "identity"}});
    ASSERT_TRUE(id);
    ASSERT_EQ(id->status, 200);
    EXPECT_EQ(id->body.size(), a["bytes"].get<size_t>());
    EXPECT_FALSE(id->has_header("Content-Encoding"));
    EXPECT_EQ(id->get_header_value("ETag"), id_etag);
    EXPECT_NE(id->get_header_value("Vary").find("Accept-Encoding"), std::string::npos) << id->get_header_value("Vary");

    auto gz = c->Get(path.c_str(), {{"Accept-Encoding", "gzip, deflate"}});
    ASSERT_TRUE(gz);
    ASSERT_EQ(gz->status, 200);
    EXPECT_EQ(gz->get_header_value("Content-Encoding"), "gzip");
    EXPECT_EQ(gz->get_header_value("ETag"), gz_etag);
    EXPECT_NE(gz->get_header_value("Vary").find("Accept-Encoding"), std::string::npos);
    EXPECT_LT(gz->body.size(), id->body.size());
    EXPECT_EQ(inflate_gzip(gz->body), id->body);
    EXPECT_EQ(gz->get_header_value("Content-Length"), std::to_string(gz->body.size()));
    // The copy is the cache's, not made per request: the same bytes again.
    EXPECT_EQ(c->Get(path.c_str(), {{"Accept-Encoding", "gzip"}})->body, gz->body);
    for (const char* refuse : {"gzip;q=0", "br", "identity, *;q=0"}) {
        auto r = c->Get(path.c_str(), {{"Accept-Encoding", refuse}});
        EXPECT_EQ(r->body, id->body) << refuse;
        EXPECT_FALSE(r->has_header("Content-Encoding")) << refuse;
    }
    EXPECT_EQ(c->Get(path.c_str(), {{"Accept-Encoding", "*"}})->get_header_value("Content-Encoding"), "gzip");

    // Ranges count the gzip bytes.
    const size_t n = gz->body.size();
    auto r1 = c->Get(path.c_str(), {{"Accept-Encoding", "gzip"}, {"Range", "bytes=0-99"}});
    EXPECT_EQ(r1->status, 206);
    EXPECT_EQ(r1->body, gz->body.substr(0, 100));
    EXPECT_EQ(r1->get_header_value("Content-Range"), "bytes 0-99/" + std::to_string(n));
    EXPECT_EQ(r1->get_header_value("Content-Encoding"), "gzip");
    auto r2 = c->Get(path.c_str(), {{"Accept-Encoding", "gzip"}, {"Range", "bytes=100-"}});
    EXPECT_EQ(r2->status, 206);
    EXPECT_EQ(r1->body + r2->body, gz->body);
    auto r3 = c->Get(path.c_str(), {{"Accept-Encoding", "gzip"}, {"Range", "bytes=0-9"}, {"If-Range", gz_etag}});
    EXPECT_EQ(r3->status, 206);
    auto r4 = c->Get(path.c_str(), {{"Accept-Encoding", "gzip"}, {"Range", "bytes=0-9"}, {"If-Range", id_etag}});
    EXPECT_EQ(r4->status, 200);
    EXPECT_EQ(r4->body, gz->body);
    auto r416 = c->Get(path.c_str(), {{"Accept-Encoding", "gzip"}, {"Range", "bytes=" + std::to_string(n) + "-"}});
    EXPECT_EQ(r416->status, 416);
    EXPECT_EQ(r416->get_header_value("Content-Range"), "bytes */" + std::to_string(n));

    for (const std::string& etag : {gz_etag, id_etag}) {
        auto r = c->Get(path.c_str(), {{"Accept-Encoding", "gzip"}, {"If-None-Match", etag}});
        EXPECT_EQ(r->status, 304) << etag;
        EXPECT_EQ(r->get_header_value("ETag"), etag);
    }

    // No Accept-Encoding at all (a raw request): the identity bytes.
    bool closed = false;
    const std::string raw = raw_exchange(d.port(), "GET " + path + " HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n",
                                         5000, &closed);
    const size_t body_at = raw.find("\r\n\r\n");
    ASSERT_NE(body_at, std::string::npos) << raw.substr(0, 300);
    EXPECT_EQ(raw.substr(body_at + 4), id->body);
    EXPECT_EQ(raw.substr(0, body_at).find("Content-Encoding"), std::string::npos) << raw.substr(0, body_at);

    // The direct byte answer of POST /v1/meshes follows the same rule.
    auto post = c->Post("/v1/meshes", {{"Accept", "model/gltf-binary"}, {"Accept-Encoding", "gzip"}}, spec.dump(), kJson);
    ASSERT_TRUE(post);
    EXPECT_EQ(post->get_header_value("Content-Encoding"), "gzip");
    // (cpp-httplib's client inflates a POST answer whatever set_decompress says)
    EXPECT_EQ(post->body.rfind("glTF", 0) == 0 ? post->body : inflate_gzip(post->body), id->body);
    EXPECT_EQ(post->get_header_value("X-Cambium-Compression"), "meshopt");

    // meshopt with a drc answer: 422 naming /compression (format, or an Accept that leaves only drc).
    json drc = spec;
    drc["format"] = "drc";
    expect_problem(post_json(d, "/v1/meshes", drc.dump()), 422, "/compression");
    expect_problem(post_json(d, "/v1/meshes", spec.dump(), {{"Accept", "application/octet-stream"}}), 422, "/compression");
    json bad = spec;
    bad["compression"] = "zstd";
    expect_problem(post_json(d, "/v1/meshes", bad.dump()), 422, "/compression");
}

TEST(Assets, UnknownAndMalformedKeysAre404) {
    TempDir dir;
    Daemon d(dir.path());
    const json a = mesh_ok(d, two_branch());
    const std::string key = a["key"];
    auto c = d.client();
    const std::string unknown(64, 'a');
    expect_problem(c->Get(("/v1/assets/" + unknown + ".glb").c_str()), 404, nullptr, "not-found");
    expect_problem(c->Get(("/v1/assets/" + key + ".drc").c_str()), 404);  // the key is a glb's
    std::string upper = key;
    for (char& ch : upper) ch = char(std::toupper((unsigned char)ch));
    if (upper != key) expect_problem(c->Get(("/v1/assets/" + upper + ".glb").c_str()), 404);
    expect_problem(c->Get(("/v1/assets/" + key + ".obj").c_str()), 404);
    expect_problem(c->Get(("/v1/assets/" + key).c_str()), 404);
    expect_problem(c->Get(("/v1/assets/" + key.substr(1) + ".glb").c_str()), 404);
    expect_problem(c->Get("/v1/assets/"), 404);
    // Traversal, raw and percent-encoded: 404, never a file.
    for (const char* target : {"/v1/assets/../../../../etc/passwd", "/v1/assets/..%2f..%2f..%2fetc%2fpasswd",
                               "/v1/assets/%2e%2e/%2e%2e/etc/passwd.glb", "/v1/assets/..\\..\\etc\\passwd.glb"}) {
        const std::string got =
            raw_exchange(d.port(), std::string("GET ") + target + " HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n", 2000);
        EXPECT_EQ(got.rfind("HTTP/1.1 404", 0), 0u) << target << ": " << got.substr(0, 200);
        EXPECT_EQ(got.find("root:"), std::string::npos);
    }
}

TEST(Errors, BadInputsAreProblemDocuments) {
    TempDir dir;
    Daemon d(dir.path(), {"--max-body-bytes", "64KiB"});
    auto c = d.client();
    expect_problem(post_json(d, "/v1/meshes", "{\"skeleton\": "), 400, "", "malformed-json");
    expect_problem(post_json(d, "/v1/meshes", ""), 400, "", "malformed-json");
    expect_problem(post_json(d, "/v1/meshes", "[1, 2"), 400, "", "malformed-json");
    // Bytes that are not UTF-8, in a value and in a key (found by the mutation test).
    expect_problem(post_json(d, "/v1/meshes", "[3\xff, 1]"), 400, "", "malformed-json");
    expect_problem(post_json(d, "/v1/meshes", "{\"a\xff\": 1}"), 400, "", "malformed-json");
    expect_problem(post_json(d, "/v1/meshes", "{\"skeleton\": {}, \"skeleton\": {}}"), 422, "/skeleton", "invalid-spec");
    expect_problem(post_json(d, "/v1/meshes", "{\"colour\": 1}"), 422, "/colour", "invalid-spec");
    expect_problem(post_json(d, "/v1/meshes", "[]"), 422, "");
    expect_problem(post_json(d, "/v1/meshes", std::string(40, '[') + std::string(40, ']')), 422, nullptr,
                   "invalid-request");
    expect_problem(post_json(d, "/v1/meshes", two_branch(0, 0.05, "obj").dump()), 422, "/format");

    // Every invalid example, with the status and pointer proto/examples/invalid/expected.json gives.
    const json expected = json::parse(read_text(source_file("proto/examples/invalid/expected.json")));
    for (const auto& [file, want] : expected.items()) {
        SCOPED_TRACE(file);
        const std::string text = read_text(source_file("proto/examples/invalid/" + file));
        const std::string pointer = want["pointer"];
        expect_problem(post_json(d, "/v1/meshes", text), want["status"].get<int>(), pointer.c_str());
        // A skeleton samples no grid: the mesh's voxel limits do not refuse it.
        if (pointer == "/mesh/voxel_size") {
            auto r = post_json(d, "/v1/skeletons", text);
            ASSERT_TRUE(r);
            EXPECT_EQ(r->status, 200) << r->body;
        } else {
            expect_problem(post_json(d, "/v1/skeletons", text), want["status"].get<int>(), pointer.c_str());
        }
    }

    // 415: wrong or missing Content-Type.
    const std::string spec = two_branch().dump();
    expect_problem(c->Post("/v1/meshes", spec, "text/plain"), 415, nullptr, "unsupported-media-type");
    expect_problem(c->Post("/v1/field", spec, "application/x-www-form-urlencoded"), 415);
    const std::string no_type = raw_exchange(
        d.port(), "POST /v1/skeletons HTTP/1.1\r\nHost: x\r\nContent-Length: 2\r\nConnection: close\r\n\r\n{}", 2000);
    EXPECT_EQ(no_type.rfind("HTTP/1.1 415", 0), 0u) << no_type;
    auto plus_json = c->Post("/v1/skeletons", spec, "application/vnd.cambium.spec+json; charset=utf-8");
    EXPECT_EQ(plus_json->status, 200);

    // 413: a body over --max-body-bytes, with a length or chunked.
    const std::string big = "{\"pad\": \"" + std::string(70000, 'x') + "\"}";
    expect_problem(c->Post("/v1/meshes", big, kJson), 413, nullptr, "body-too-large");
    size_t sent = 0;
    auto chunked = c->Post(
        "/v1/meshes",
        [&](size_t, httplib::DataSink& sink) {
            const size_t n = std::min<size_t>(8192, big.size() - sent);
            sink.write(big.data() + sent, n);
            sent += n;
            if (sent == big.size()) sink.done();
            return true;
        },
        kJson);
    expect_problem(chunked, 413, nullptr, "body-too-large");

    // 404, 405 and bodies where none belong.
    expect_problem(c->Get("/nope"), 404, nullptr, "not-found");
    expect_problem(c->Post("/v1/nope", spec, kJson), 404);
    auto m405 = c->Get("/v1/meshes");
    expect_problem(m405, 405, nullptr, "method-not-allowed");
    EXPECT_EQ(m405->get_header_value("Allow"), "POST, OPTIONS");
    auto p405 = c->Put("/v1/meshes", spec, kJson);
    expect_problem(p405, 405);
    auto d405 = c->Delete(("/v1/assets/" + std::string(64, 'a') + ".glb").c_str());
    expect_problem(d405, 405);
    EXPECT_EQ(d405->get_header_value("Allow"), "GET, HEAD, OPTIONS");
    expect_problem(c->Post("/healthz", spec, kJson), 405);
    const std::string get_body = raw_exchange(
        d.port(), "GET /healthz HTTP/1.1\r\nHost: x\r\nContent-Length: 3\r\n\r\nabcGET /healthz HTTP/1.1\r\nHost: x\r\n\r\n",
        1000);
    EXPECT_EQ(get_body.rfind("HTTP/1.1 400", 0), 0u) << get_body;
    EXPECT_NE(get_body.find("unexpected-body"), std::string::npos);
    EXPECT_EQ(get_body.find("HTTP/1.1 400", 5), std::string::npos) << "the body was parsed as a request: " << get_body;

    // Malformed HTTP: a 4xx, never a crash.
    const std::string junk = raw_exchange(d.port(), "BLAH\r\n\r\n", 1000);
    EXPECT_EQ(junk.rfind("HTTP/1.1 4", 0), 0u) << junk;

    auto h = c->Get("/healthz");
    ASSERT_TRUE(h);
    EXPECT_EQ(h->status, 200);
    const std::string m = c->Get("/metrics")->body;
    EXPECT_EQ(metric(m, "cambium_http_requests_total{route=\"/v1/meshes\",status=\"500\"}"), -1);
    EXPECT_EQ(d.stop(), 0) << d.log();
}

TEST(Errors, OversizedBodiesLeaveTheConnectionSane) {
    TempDir dir;
    Daemon d(dir.path(), {"--max-body-bytes", "1KiB"});
    // Chunked, over the limit: 413, then the next request on the connection is answered
    // as itself (the rest of the body is drained or the connection closed, never parsed).
    std::string chunks;
    for (int i = 0; i < 4; ++i) chunks += "400\r\n" + std::string(1024, ' ') + "\r\n";
    const std::string req = "POST /v1/meshes HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                            "Transfer-Encoding: chunked\r\n\r\n" + chunks + "0\r\n\r\n" +
                            "GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n";
    const std::string got = raw_exchange(d.port(), req, 3000);
    EXPECT_EQ(got.rfind("HTTP/1.1 413", 0), 0u) << got;
    EXPECT_EQ(got.find("HTTP/1.1 400"), std::string::npos) << got;
    const size_t second = got.find("HTTP/1.1 ", 5);
    if (second != std::string::npos) {
        EXPECT_EQ(got.compare(second, 12, "HTTP/1.1 200"), 0) << got;
    }

    // Declared far beyond the limit and never sent: 413 at once, then the connection closes.
    bool closed = false;
    const std::string huge = raw_exchange(d.port(),
                                          "POST /v1/meshes HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                                          "Content-Length: 1000000000\r\n\r\n{",
                                          5000, &closed);
    EXPECT_EQ(huge.rfind("HTTP/1.1 413", 0), 0u) << huge;
    EXPECT_TRUE(closed);
    // Expect: 100-continue over the limit: refused before the body is sent.
    const std::string expect = raw_exchange(d.port(),
                                            "POST /v1/field HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                                            "Content-Length: 5000\r\nExpect: 100-continue\r\n\r\n",
                                            3000, &closed);
    EXPECT_EQ(expect.rfind("HTTP/1.1 413", 0), 0u) << expect;
    EXPECT_NE(expect.find("body-too-large"), std::string::npos);
    auto h = d.client()->Get("/healthz");
    EXPECT_EQ(h->status, 200);
}

TEST(Errors, BodiesInFlightAreBounded) {
    TempDir dir;
    Daemon d(dir.path(), {"--max-body-bytes", "1KiB"});  // bodies held at once: 4 KiB
    // Four slow clients each announce 1000 bytes and send 10 (with Expect: 100-continue,
    // so that their bodies are read by handlers: a small body without it is gathered
    // before any handler runs).
    std::vector<std::thread> slow;
    for (int i = 0; i < 4; ++i)
        slow.emplace_back([&] {
            raw_exchange(d.port(),
                         "POST /v1/skeletons HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                         "Content-Length: 1000\r\nExpect: 100-continue\r\n\r\n{\"skeleton\"",
                         1500);
        });
    ASSERT_TRUE(eventually([&] { return metric_of(d, "cambium_http_body_bytes_in_flight") == 4000; }));
    auto r = post_json(d, "/v1/skeletons", two_branch().dump());
    expect_problem(r, 503, nullptr, "overloaded");
    EXPECT_EQ(r->get_header_value("Retry-After"), "1");
    EXPECT_EQ(metric_of(d, "cambium_compute_rejected_total{reason=\"bodies_in_flight\"}"), 1);
    for (auto& t : slow) t.join();
    // The slow clients gave up (read timeout or close): their bytes are released.
    ASSERT_TRUE(eventually([&] { return metric_of(d, "cambium_http_body_bytes_in_flight") == 0; }));
    EXPECT_EQ(post_json(d, "/v1/skeletons", two_branch().dump())->status, 200);
}

TEST(Errors, ConfiguredLimitsAre422WithPointers) {
    TempDir dir;
    Daemon d(dir.path(), {"--max-internodes", "1", "--max-points", "2", "--max-voxels", "1000"});
    expect_problem(post_json(d, "/v1/meshes", two_branch().dump()), 422, "/skeleton/internodes", "limit-exceeded");
    json one = two_branch();
    one["skeleton"]["internodes"].erase(1);
    expect_problem(post_json(d, "/v1/meshes", one.dump()), 422, "/mesh/voxel_size", "limit-exceeded");
    one["mesh"]["voxel_size"] = 0.5;
    json f = one;
    f["points"] = {{0, 0, 1}, {0, 0, 2}, {0, 0, 3}};
    expect_problem(post_json(d, "/v1/field", f.dump()), 422, "/points", "limit-exceeded");
    f["points"] = {{0, 0, 1}, {0, 0, 2e7}};
    expect_problem(post_json(d, "/v1/field", f.dump()), 422, "/points/1/2", "limit-exceeded");
}

TEST(Errors, MutatedBodiesNeverGet5xx) {
    TempDir dir;
    Daemon d(dir.path());
    const uint32_t seed = 20240601;
    std::mt19937 rng(seed);
    json base = two_branch();
    base["points"] = {{0, 0, 1}, {3, 3, 3}};
    const std::string text = base.dump();
    const std::string alphabet = "{}[]\":,.-+eE0123456789 nulltruefalse\\\x01\xff";
    auto c = d.client();
    for (int i = 0; i < 200; ++i) {
        std::string t = text;
        const int edits = 1 + int(rng() % 4);
        for (int e = 0; e < edits; ++e) {
            const size_t at = rng() % t.size();
            switch (rng() % 4) {
                case 0: t[at] = alphabet[rng() % alphabet.size()]; break;
                case 1: t.erase(at, 1 + rng() % 8); break;
                case 2: t.insert(at, 1, alphabet[rng() % alphabet.size()]); break;
                default: t.resize(at); break;
            }
            if (t.empty()) t = "{";
        }
        for (const char* path : {"/v1/skeletons", "/v1/field"}) {
            auto r = c->Post(path, t, kJson);
            ASSERT_TRUE(r) << "seed " << seed << " case " << i << ": " << httplib::to_string(r.error());
            EXPECT_LT(r->status, 500) << "seed " << seed << " case " << i << " " << path << ": " << t << "\n" << r->body;
            if (r->status >= 400) {
                EXPECT_EQ(r->get_header_value("Content-Type"), "application/problem+json");
                EXPECT_TRUE(body_json(r).contains("pointer")) << r->body;
            }
        }
    }
}

// ABOP Fig. 2.8 (ternary branching, 200 units tall): POST /v1/skeletons and
// /v1/field sample no grid, so the mesh's voxel limits do not apply to them; the same
// spec as a mesh is still refused at /mesh/voxel_size.
TEST(Skeletons, MeshLimitsDoNotApplyToEndpointsThatMakeNoMesh) {
    TempDir dir;
    Daemon d(dir.path());
    const json ternary = {
        {"lsystem",
         {{"axiom", "!(1)F(200)/(45)A"},
          {"defines", {{"d1", 94.74}, {"d2", 132.63}, {"a", 18.95}, {"lr", 1.109}, {"vr", 1.732}}},
          {"productions",
           {"A -> !(vr)F(50)[&(a)F(50)A]/(d1)[&(a)F(50)A]/(d2)[&(a)F(50)A]", "F(l) -> F(l*lr)", "!(w) -> !(w*vr)"}},
          {"iterations", 6}}}};
    auto r = post_json(d, "/v1/skeletons", ternary.dump());
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    EXPECT_EQ(body_json(r)["skeleton"]["internodes"].size(), 1457u);
    json q = ternary;
    q["points"] = {{0, 0, 100}, {500, 500, 0}};
    auto f = post_json(d, "/v1/field", q.dump());
    ASSERT_TRUE(f);
    ASSERT_EQ(f->status, 200) << f->body;
    EXPECT_EQ(body_json(f)["inside"][0], true);
    expect_problem(post_json(d, "/v1/meshes", ternary.dump()), 422, "/mesh/voxel_size", "limit-exceeded");
}

// Field queries go through the same compute gate as meshes: past the time budget 504,
// and with the queue full 503 with Retry-After, while /healthz answers.
TEST(Field, TheComputeGateBoundsFieldQueriesToo) {
    TempDir dir;
    Daemon d(dir.path(), {"--time-budget", "1", "--debug-compute-delay-ms", "2500", "--queue", "1"});
    json req = two_branch();
    req["points"] = {{0, 0, 1}};
    std::vector<std::thread> ts;
    std::vector<int> statuses(3, 0);
    std::vector<std::string> retry(3);
    for (int i = 0; i < 3; ++i)
        ts.emplace_back([&, i] {
            auto r = post_json(d, "/v1/field", req.dump());
            if (r) {
                statuses[size_t(i)] = r->status;
                retry[size_t(i)] = r->get_header_value("Retry-After");
            }
        });
    for (auto& t : ts) t.join();
    int n504 = 0, n503 = 0;
    for (size_t i = 0; i < 3; ++i) {
        n504 += statuses[i] == 504;
        if (statuses[i] == 503) {
            ++n503;
            EXPECT_FALSE(retry[i].empty());
        }
    }
    EXPECT_EQ(n504 + n503, 3) << statuses[0] << " " << statuses[1] << " " << statuses[2];
    EXPECT_GE(n504, 1);
    EXPECT_GE(n503, 1);  // one runs, one waits in the queue of 1, the third finds it full
    auto h = d.client()->Get("/healthz");
    ASSERT_TRUE(h);
    EXPECT_EQ(h->status, 200);
}

TEST(Field, ValuesGradientsAndInsideInTheModelsConvention) {
    TempDir dir;
    Daemon d(dir.path());
    json req = two_branch();
    // On the trunk axis; just outside the trunk (radius ~0.447 at z = 1); far away.
    req["points"] = {{0, 0, 1}, {0.6, 0, 1}, {50, 50, 50}, {0.3, 0, 1}};
    auto r = post_json(d, "/v1/field", req.dump());
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const json j = body_json(r);
    EXPECT_EQ(j["iso"], 0.5);
    ASSERT_EQ(j["values"].size(), 4u);
    ASSERT_EQ(j["gradients"].size(), 4u);
    ASSERT_EQ(j["inside"].size(), 4u);
    const double axis = j["values"][0], outside = j["values"][1], far = j["values"][2], mid = j["values"][3];
    EXPECT_GE(axis, 0.5);
    EXPECT_EQ(j["inside"][0], true);
    EXPECT_LT(outside, 0.5);
    EXPECT_GT(outside, 0);
    EXPECT_EQ(j["inside"][1], false);
    EXPECT_EQ(far, 0);
    EXPECT_EQ(j["inside"][2], false);
    EXPECT_EQ(j["gradients"][2], json::array({0, 0, 0}));
    EXPECT_GT(mid, outside);
    // The gradient of F points into the wood: towards the axis (-x) just outside.
    EXPECT_LT(j["gradients"][1][0].get<double>(), 0);
    // And agrees with the values themselves (finite differences through the API).
    const double h = 1e-3;
    json fd = two_branch();
    fd["points"] = {{0.6 + h, 0, 1}, {0.6 - h, 0, 1}};
    const json fj = body_json(post_json(d, "/v1/field", fd.dump()));
    const double dfdx = (fj["values"][0].get<double>() - fj["values"][1].get<double>()) / (2 * h);
    EXPECT_NEAR(j["gradients"][1][0].get<double>(), dfdx, 1e-3 * std::max(1.0, std::fabs(dfdx)));
    // The field's surface is the mesh's: the mesh bounds reach about the trunk's radius.
    EXPECT_EQ(j["skeleton_hash"], mesh_ok(d, two_branch())["skeleton_hash"]);

    json bad = two_branch();
    expect_problem(post_json(d, "/v1/field", bad.dump()), 422, "/points", "invalid-request");
    bad["points"] = {{0, 0, 1}, {0, 0}};
    expect_problem(post_json(d, "/v1/field", bad.dump()), 422, "/points/1");
    bad["points"] = {{0, 0, "1"}};
    expect_problem(post_json(d, "/v1/field", bad.dump()), 422, "/points/0/2");
    bad["points"] = json::object();
    expect_problem(post_json(d, "/v1/field", bad.dump()), 422, "/points");
    bad["points"] = json::array();
    auto empty = post_json(d, "/v1/field", bad.dump());
    EXPECT_EQ(empty->status, 200);
    EXPECT_EQ(body_json(empty)["values"].size(), 0u);
    json bad_spec = two_branch();
    bad_spec["points"] = {{0, 0, 1}};
    bad_spec["skeleton"]["internodes"][1]["base_radius"] = -1;
    expect_problem(post_json(d, "/v1/field", bad_spec.dump()), 422, "/skeleton/internodes/1/base_radius");
    json many = two_branch();
    many["points"] = json::array();
    for (int i = 0; i < 100001; ++i) many["points"].push_back({0, 0, 1});
    expect_problem(post_json(d, "/v1/field", many.dump()), 422, "/points", "limit-exceeded");
}

TEST(Skeletons, ResolvedGraphAndHash) {
    TempDir dir;
    Daemon d(dir.path());
    json spec = two_branch();
    std::swap(spec["skeleton"]["internodes"][0], spec["skeleton"]["internodes"][1]);
    auto r = post_json(d, "/v1/skeletons", spec.dump());
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const json j = body_json(r);
    const json& n = j["skeleton"]["internodes"];
    ASSERT_EQ(n.size(), 2u);
    EXPECT_EQ(n[0]["id"], 0);  // sorted by id
    EXPECT_TRUE(n[0]["parent"].is_null());
    EXPECT_EQ(n[0]["children"], json::array({1}));
    EXPECT_EQ(n[1]["parent"], 0);
    EXPECT_DOUBLE_EQ(n[1]["parent_t"].get<double>(), 0.5);
    EXPECT_EQ(n[1]["continuation"], false);
    EXPECT_EQ(n[1]["end"], json::array({2.0, 0.0, 1.9}));
    EXPECT_EQ(j["skeleton"]["root"], 0);
    EXPECT_EQ(j["skeleton_hash"], mesh_ok(d, two_branch())["skeleton_hash"]);
}

TEST(Cors, OriginsPreflightAndExposedHeaders) {
    TempDir dir;
    // The environment variable, not the flag.
    Daemon d(dir.path(), {}, {"CAMBIUM_CORS_ORIGINS=https://app.example, https://other.example"});
    auto c = d.client();
    const json a = mesh_ok(d, two_branch());
    auto r = c->Get(a["asset"].get<std::string>().c_str(), {{"Origin", "https://app.example"}});
    ASSERT_TRUE(r);
    EXPECT_EQ(r->get_header_value("Access-Control-Allow-Origin"), "https://app.example");
    EXPECT_EQ(r->get_header_value("Vary"), "Accept-Encoding, Origin");  // assets also vary by their gzip copy
    const std::string expose = r->get_header_value("Access-Control-Expose-Headers");
    for (const char* h : {"ETag", "Location", "Content-Length", "X-Cambium-Key", "X-Cambium-Triangles", "X-Cambium-Cache"})
        EXPECT_NE(expose.find(h), std::string::npos) << h;
    auto p = c->Post("/v1/meshes", {{"Origin", "https://other.example"}}, two_branch().dump(), kJson);
    EXPECT_EQ(p->get_header_value("Access-Control-Allow-Origin"), "https://other.example");
    // Errors carry CORS too (a browser can read the problem).
    auto e = c->Post("/v1/meshes", {{"Origin", "https://app.example"}}, "{", kJson);
    EXPECT_EQ(e->status, 400);
    EXPECT_EQ(e->get_header_value("Access-Control-Allow-Origin"), "https://app.example");

    auto no = c->Get("/healthz", {{"Origin", "https://evil.example"}});
    EXPECT_EQ(no->status, 200);
    EXPECT_FALSE(no->has_header("Access-Control-Allow-Origin"));

    auto pre = c->Options("/v1/meshes", {{"Origin", "https://app.example"},
                                         {"Access-Control-Request-Method", "POST"},
                                         {"Access-Control-Request-Headers", "content-type"}});
    ASSERT_TRUE(pre);
    EXPECT_EQ(pre->status, 204);
    EXPECT_EQ(pre->get_header_value("Access-Control-Allow-Origin"), "https://app.example");
    EXPECT_NE(pre->get_header_value("Access-Control-Allow-Methods").find("POST"), std::string::npos);
    EXPECT_NE(pre->get_header_value("Access-Control-Allow-Headers").find("Content-Type"), std::string::npos);
    EXPECT_FALSE(pre->get_header_value("Access-Control-Max-Age").empty());
    EXPECT_FALSE(pre->has_header("Content-Length"));
    auto pre_asset = c->Options("/v1/assets/x.glb", {{"Origin", "https://app.example"},
                                                     {"Access-Control-Request-Method", "GET"},
                                                     {"Access-Control-Request-Headers", "range, if-none-match"}});
    EXPECT_EQ(pre_asset->status, 204);
    EXPECT_NE(pre_asset->get_header_value("Access-Control-Allow-Headers").find("Range"), std::string::npos);
    expect_problem(
        c->Options("/v1/meshes", {{"Origin", "https://evil.example"}, {"Access-Control-Request-Method", "POST"}}), 403,
        nullptr, "cors-origin-not-allowed");
    auto plain = c->Options("/v1/field");
    EXPECT_EQ(plain->status, 204);
    EXPECT_EQ(plain->get_header_value("Allow"), "POST, OPTIONS");
    expect_problem(c->Options("/nope"), 404);

    // "*" answers any origin with "*".
    TempDir dir2;
    Daemon any(dir2.path(), {"--cors-origins", "*"});
    auto star = any.client()->Get("/healthz", {{"Origin", "https://whoever.example"}});
    EXPECT_EQ(star->get_header_value("Access-Control-Allow-Origin"), "*");
    // CORS off by default.
    TempDir dir3;
    Daemon off(dir3.path());
    auto none = off.client()->Get("/healthz", {{"Origin", "https://app.example"}});
    EXPECT_FALSE(none->has_header("Access-Control-Allow-Origin"));
}

TEST(Cache, DiskCacheSurvivesARestart) {
    TempDir dir;
    std::string key, bytes;
    {
        Daemon a(dir.path());
        const json m = mesh_ok(a, two_branch());
        EXPECT_EQ(m["cache"], "miss");
        key = m["key"];
        bytes = a.client()->Get(m["asset"].get<std::string>().c_str())->body;
        EXPECT_EQ(a.stop(), 0) << a.log();
    }
    Daemon b(dir.path());
    auto g = b.client()->Get(("/v1/assets/" + key + ".glb").c_str());
    ASSERT_TRUE(g);
    EXPECT_EQ(g->status, 200);
    EXPECT_EQ(g->body, bytes);
    const json m = mesh_ok(b, two_branch());
    EXPECT_EQ(m["cache"], "hit");
    EXPECT_EQ(m["key"], key);
    EXPECT_EQ(metric_of(b, "cambium_cache_hits_total{tier=\"disk\"}"), 1);
    EXPECT_EQ(metric_of(b, "cambium_cache_computes_total"), 0);
}

// "material": "bark": the maps are assets of their own (GET /v1/assets/<key>.png), named
// by the mesh answer, made once for every tree of a species and age: a second tree takes
// them from the process, and after a restart a third takes them from the asset cache.
TEST(Meshes, BarkMapsAreAssetsSharedByTreesAndRestarts) {
    TempDir dir;
    auto tree = [](int seed) {
        return json{{"species", "white-oak"}, {"seed", seed}, {"lsystem", {{"iterations", 5}}},
                    {"mesh", {{"voxel_size", 0.04}}}, {"foliage", {{"enabled", false}}},
                    {"material", {{"type", "bark"}, {"resolution", 64}, {"age", 0.45}}}};
    };
    json first;
    std::map<std::string, std::string> pngs;
    {
        Daemon a(dir.path());
        first = mesh_ok(a, tree(1));
        ASSERT_TRUE(first.contains("material")) << first.dump();
        const json& m = first["material"];
        EXPECT_EQ(m["source"], "made");
        EXPECT_GT(m["ms"].get<double>(), 0);
        EXPECT_EQ(m["key"].get<std::string>().size(), 64u);
        ASSERT_EQ(m["images"].size(), 3u);
        size_t bytes = 0;
        for (const auto& [map, asset] : m["images"].items()) {
            auto g = a.client()->Get(asset.get<std::string>().c_str());
            ASSERT_TRUE(g);
            ASSERT_EQ(g->status, 200) << asset;
            EXPECT_EQ(g->get_header_value("Content-Type"), "image/png");
            EXPECT_EQ(g->body.substr(1, 3), "PNG");
            bytes += g->body.size();
            pngs[map] = g->body;
        }
        EXPECT_EQ(bytes, m["image_bytes"].get<size_t>());
        // The .glb embeds those bytes.
        const std::string glb = a.client()->Get(first["asset"].get<std::string>().c_str())->body;
        EXPECT_NE(glb.find(pngs["normal"]), std::string::npos);
        const json second = mesh_ok(a, tree(2));
        EXPECT_EQ(second["cache"], "miss");
        EXPECT_EQ(second["material"]["source"], "process");
        EXPECT_EQ(second["material"]["ms"], 0);
        EXPECT_EQ(second["material"]["key"], m["key"]);
        EXPECT_EQ(second["material"]["images"], m["images"]);
        EXPECT_EQ(a.stop(), 0) << a.log();
    }
    Daemon b(dir.path());
    const json third = mesh_ok(b, tree(3));
    EXPECT_EQ(third["cache"], "miss");
    ASSERT_TRUE(third.contains("material")) << third.dump();
    EXPECT_EQ(third["material"]["source"], "store");
    EXPECT_EQ(third["material"]["ms"], 0);
    EXPECT_EQ(third["material"]["key"], first["material"]["key"]);
    EXPECT_EQ(third["material"]["image_bytes"], first["material"]["image_bytes"]);
    for (const auto& [map, asset] : third["material"]["images"].items())
        EXPECT_EQ(b.client()->Get(asset.get<std::string>().c_str())->body, pngs[map]) << map;
    // Another age is other maps.
    json older = tree(3);
    older["material"]["age"] = 0.9;
    const json o = mesh_ok(b, older);
    EXPECT_EQ(o["material"]["source"], "made");
    EXPECT_NE(o["material"]["key"], first["material"]["key"]);
}

TEST(Cache, EvictionUnderTheDiskBound) {
    // Sizes of three similar assets, then a daemon whose disk holds two of them.
    // Uniform meshes (max_error 0): assets large next to the file headers and gzip copies.
    auto spec_of = [](int i) {
        nlohmann::json j = two_branch(10.0 * i);
        j["mesh"]["max_error"] = 0;
        return j;
    };
    std::vector<size_t> sizes;
    {
        TempDir probe;
        Daemon p(probe.path());
        for (int i = 0; i < 3; ++i) sizes.push_back(mesh_ok(p, spec_of(i))["bytes"].get<size_t>());
    }
    const size_t big = *std::max_element(sizes.begin(), sizes.end());
    const size_t small = *std::min_element(sizes.begin(), sizes.end());
    const uint64_t bound = 2 * big + 4096;  // file headers are a few hundred bytes
    ASSERT_LT(bound, 3 * small) << "assets too different in size for this test";
    TempDir dir;
    Daemon d(dir.path(), {"--cache-memory-bytes", "1", "--cache-disk-bytes", std::to_string(bound)});
    std::vector<std::string> assets;
    for (int i = 0; i < 3; ++i) assets.push_back(mesh_ok(d, spec_of(i))["asset"]);
    const std::string m = d.client()->Get("/metrics")->body;
    EXPECT_GE(metric(m, "cambium_cache_evictions_total{tier=\"disk\"}"), 1);
    EXPECT_LE(metric(m, "cambium_cache_bytes{tier=\"disk\"}"), double(bound));
    EXPECT_EQ(metric(m, "cambium_cache_entries{tier=\"memory\"}"), 0);
    auto c = d.client();
    EXPECT_EQ(c->Get(assets[0].c_str())->status, 404);  // least recently used: gone
    EXPECT_EQ(c->Get(assets[2].c_str())->status, 200);
    // Asking again recomputes it.
    const json again = mesh_ok(d, spec_of(0));
    EXPECT_EQ(again["cache"], "miss");
    EXPECT_EQ(c->Get(assets[0].c_str())->status, 200);
}

TEST(Cache, CorruptFileIsDetectedAndRecomputed) {
    TempDir dir;
    Daemon d(dir.path(), {"--cache-memory-bytes", "1"});
    const json m = mesh_ok(d, two_branch());
    const std::string key = m["key"], asset = m["asset"];
    auto c = d.client();
    const std::string good = c->Get(asset.c_str())->body;
    ASSERT_EQ(good.size(), m["bytes"].get<size_t>());
    const std::string file = dir.path() + "/" + key.substr(0, 2) + "/" + key + ".cbm";
    ASSERT_TRUE(std::filesystem::exists(file)) << file;
    {
        std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
        f.seekg(-1, std::ios::end);
        char ch = 0;
        f.get(ch);
        f.seekp(-1, std::ios::end);
        f.put(char(ch ^ 0x5a));
    }
    expect_problem(c->Get(asset.c_str()), 404);
    EXPECT_EQ(metric_of(d, "cambium_cache_corrupt_total"), 1);
    const json again = mesh_ok(d, two_branch());
    EXPECT_EQ(again["cache"], "miss");
    EXPECT_EQ(again["key"], key);
    EXPECT_EQ(metric_of(d, "cambium_cache_computes_total"), 2);
    auto g = c->Get(asset.c_str());
    EXPECT_EQ(g->status, 200);
    EXPECT_EQ(g->body, good);
}

TEST(Compute, ConcurrentIdenticalRequestsComputeOnce) {
    TempDir dir;
    Daemon d(dir.path(), {"--workers", "2", "--debug-compute-delay-ms", "500"});
    const int n = 8;
    std::vector<std::thread> threads;
    std::vector<json> answers(n);
    std::atomic<int> started{0};
    for (int i = 0; i < n; ++i)
        threads.emplace_back([&, i] {
            ++started;
            auto r = post_json(d, "/v1/meshes", two_branch().dump());
            if (r && r->status == 200) answers[size_t(i)] = body_json(r);
        });
    for (auto& t : threads) t.join();
    for (int i = 0; i < n; ++i) {
        ASSERT_TRUE(answers[size_t(i)].is_object()) << i;
        EXPECT_EQ(answers[size_t(i)]["key"], answers[0]["key"]);
    }
    const std::string m = d.client()->Get("/metrics")->body;
    EXPECT_EQ(metric(m, "cambium_cache_computes_total"), 1);
    EXPECT_EQ(metric(m, "cambium_compute_duration_seconds_count{kind=\"mesh\"}"), 1);
    EXPECT_EQ(metric(m, "cambium_singleflight_joins_total") + metric(m, "cambium_mesh_requests_total{cache=\"hit\"}"),
              n - 1);
}

TEST(Compute, FullQueueAnswers503WithRetryAfterAndHealthStaysUp) {
    TempDir dir;
    Daemon d(dir.path(), {"--workers", "1", "--queue", "0", "--debug-compute-delay-ms", "3000"});
    json first;
    std::thread t([&] { first = body_json(post_json(d, "/v1/meshes", two_branch(0).dump())); });
    ASSERT_TRUE(eventually([&] { return metric_of(d, "cambium_compute_running") == 1; }));
    // The worker is busy and nothing may queue: a different spec is refused at once...
    auto r = post_json(d, "/v1/meshes", two_branch(5).dump());
    expect_problem(r, 503, nullptr, "overloaded");
    const int retry = std::atoi(r->get_header_value("Retry-After").c_str());
    EXPECT_GE(retry, 1);
    json f = two_branch(5);
    f["points"] = {{0, 0, 1}};
    expect_problem(post_json(d, "/v1/field", f.dump()), 503, nullptr, "overloaded");
    // ...while the HTTP threads still answer.
    auto h = d.client()->Get("/healthz");
    EXPECT_EQ(h->status, 200);
    EXPECT_EQ(metric_of(d, "cambium_compute_rejected_total{reason=\"queue_full\"}"), 2);
    t.join();
    EXPECT_EQ(first["cache"], "miss");
}

// Past the budget, with nobody else waiting for it, the compute is cancelled (it stops at
// its next cancellation point, here the test delay) and nothing is cached.
TEST(Compute, PastTheTimeBudgetAnswers504AndTheComputeIsCancelled) {
    TempDir dir;
    Daemon d(dir.path(), {"--time-budget", "300ms", "--debug-compute-delay-ms", "1500"});
    expect_problem(post_json(d, "/v1/meshes", two_branch().dump()), 504, nullptr, "time-budget-exceeded");
    EXPECT_EQ(metric_of(d, "cambium_compute_timeouts_total"), 1);
    json f = two_branch();
    f["points"] = {{0, 0, 1}};
    expect_problem(post_json(d, "/v1/field", f.dump()), 504, nullptr, "time-budget-exceeded");
    ASSERT_TRUE(eventually([&] { return metric_of(d, "cambium_computes_cancelled_total") == 1; }));
    ASSERT_TRUE(eventually([&] { return metric_of(d, "cambium_compute_running") == 0; }));
    EXPECT_EQ(metric_of(d, "cambium_cache_computes_total"), 1);
    EXPECT_EQ(metric_of(d, "cambium_cache_entries{tier=\"memory\"}"), 0);  // nothing cached
    // The next request for it computes again (and, at this budget, is cancelled again).
    expect_problem(post_json(d, "/v1/meshes", two_branch().dump()), 504, nullptr, "time-budget-exceeded");
    ASSERT_TRUE(eventually([&] { return metric_of(d, "cambium_computes_cancelled_total") == 2; }));
    EXPECT_EQ(metric_of(d, "cambium_cache_computes_total"), 2);
}

TEST(Lifecycle, SigtermFinishesTheRequestInFlightThenExits0) {
    TempDir dir;
    Daemon d(dir.path(), {"--debug-compute-delay-ms", "1500"});
    json answer;
    std::thread t([&] { answer = body_json(post_json(d, "/v1/meshes", two_branch().dump())); });
    ASSERT_TRUE(eventually([&] { return metric_of(d, "cambium_compute_running") == 1; }));
    kill(d.pid(), SIGTERM);
    t.join();
    EXPECT_EQ(answer["cache"], "miss");
    EXPECT_EQ(d.wait_exit(), 0) << d.log();
    EXPECT_NE(d.log().find("shutting down"), std::string::npos);
}

TEST(Lifecycle, SigintExits0) {
    TempDir dir;
    Daemon d(dir.path());
    EXPECT_EQ(d.stop(SIGINT), 0) << d.log();
}

TEST(Flags, HelpBadFlagsAndEnvironment) {
    const std::string bin = built("server/cambiumd/cambiumd");
    auto run = [&](const std::string& args) { return exit_status_of(bin, args); };
    EXPECT_EQ(run("--help"), 0);
    EXPECT_EQ(run("--version"), 0);
    EXPECT_EQ(run("--bogus 1"), 2);
    EXPECT_EQ(run("--workers 0"), 2);
    EXPECT_EQ(run("--cache-memory-bytes 12parsecs"), 2);
    EXPECT_EQ(run("--listen nowhere"), 2);
    EXPECT_EQ(run("--time-budget"), 2);
    EXPECT_EQ(std::system(("CAMBIUM_WORKERS=abc " + bin + " --help >/dev/null 2>&1").c_str()) >> 8, 2);
    FILE* p = popen((bin + " --help").c_str(), "r");
    ASSERT_NE(p, nullptr);
    std::string help;
    char buf[4096];
    while (size_t n = fread(buf, 1, sizeof buf, p)) help.append(buf, n);
    pclose(p);
    for (const char* f : {"--listen", "--cache-dir", "--cache-memory-bytes", "--cache-disk-bytes", "--workers",
                          "--http-threads", "--cl-platform", "--cl-device", "--max-body-bytes", "--max-internodes",
                          "--max-points", "--max-voxels", "--time-budget", "--queue", "--cors-origins",
                          "CAMBIUM_CACHE_DIR", "CAMBIUM_LISTEN"})
        EXPECT_NE(help.find(f), std::string::npos) << f;
    // A port already taken: exit 1 with a message.
    TempDir dir;
    Daemon d(dir.path());
    TempDir dir2;
    const int st = std::system((bin + " --listen 127.0.0.1:" + std::to_string(d.port()) + " --cache-dir " + dir2.path() +
                                " >/dev/null 2>&1")
                                   .c_str());
    EXPECT_EQ(WEXITSTATUS(st), 1);
}

TEST(Client, ServerModeDownloadsTheAssetAndPrintsMetadata) {
    TempDir dir, work;
    Daemon d(dir.path());
    const std::string spec = work.path() + "/tree.json", out = work.path() + "/tree.glb", log = work.path() + "/out.txt";
    std::ofstream(spec) << two_branch().dump();
    const std::string cli = built("client/cambium");
    int st = std::system((cli + " mesh " + spec + " -o " + out + " --server " + d.url() + " > " + log + " 2>&1").c_str());
    ASSERT_EQ(WEXITSTATUS(st), 0) << read_text(log);
    const std::string printed = read_text(log);
    EXPECT_NE(printed.find("triangles"), std::string::npos) << printed;
    EXPECT_NE(printed.find("cache miss"), std::string::npos) << printed;
    EXPECT_NE(printed.find("key "), std::string::npos) << printed;
    const json m = mesh_ok(d, two_branch());
    EXPECT_EQ(m["cache"], "hit");
    EXPECT_NE(printed.find(m["key"].get<std::string>()), std::string::npos);
    EXPECT_EQ(read_text(out), d.client()->Get(m["asset"].get<std::string>().c_str())->body);

    // drc from the extension.
    st = std::system((cli + " mesh " + spec + " -o " + work.path() + "/tree.drc --server " + d.url() + " > " + log +
                      " 2>&1")
                         .c_str());
    EXPECT_EQ(WEXITSTATUS(st), 0) << read_text(log);
    EXPECT_EQ(read_text(work.path() + "/tree.drc").substr(0, 5), "DRACO");

    // png and vdb from the extension: POST /v1/previews and /v1/volumes.
    for (const char* ext : {"png", "vdb"}) {
        const std::string o = work.path() + "/tree." + ext;
        st = std::system((cli + " mesh " + spec + " -o " + o + " --server " + d.url() + " > " + log + " 2>&1").c_str());
        EXPECT_EQ(WEXITSTATUS(st), 0) << read_text(log);
        EXPECT_NE(read_text(log).find(std::string(" ") + ext + " (cache miss)"), std::string::npos) << read_text(log);
    }
    EXPECT_EQ(read_text(work.path() + "/tree.png").substr(1, 3), "PNG");

    // An invalid spec: exit 3 and the server's problem document with the pointer.
    std::ofstream(spec) << read_text(source_file("proto/examples/invalid/child-off-parent.json"));
    st = std::system((cli + " mesh " + spec + " -o " + work.path() + "/bad.glb --server " + d.url() + " > " + log +
                      " 2>&1")
                         .c_str());
    EXPECT_EQ(WEXITSTATUS(st), 3) << read_text(log);
    EXPECT_NE(read_text(log).find("/skeleton/internodes/1/start"), std::string::npos) << read_text(log);
    EXPECT_FALSE(std::filesystem::exists(work.path() + "/bad.glb"));
    // No server there: exit 1.
    const int port = d.port();
    EXPECT_EQ(d.stop(), 0);
    st = std::system((cli + " mesh " + spec + " -o " + out + " --server http://127.0.0.1:" + std::to_string(port) +
                      " > " + log + " 2>&1")
                         .c_str());
    EXPECT_EQ(WEXITSTATUS(st), 1) << read_text(log);
}

TEST(Field, ConeBlendIsASignedDistance) {
    TempDir dir;
    Daemon d(dir.path());
    json req = two_branch();
    req["model"] = {{"type", "cone-blend"}, {"radius_blend", "linear"}, {"swelling", false}};
    // On the trunk axis; just outside the trunk; far away; the trunk's far side at the
    // branch's height (inside for the linear blend, outside for the spatial one, Fig 1).
    req["points"] = {{0, 0, 1}, {0, 0.6, 1}, {50, 50, 50}, {-0.35, 0, 1.9}};
    auto r = post_json(d, "/v1/field", req.dump());
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const json j = body_json(r);
    EXPECT_EQ(j["iso"], 0.0);
    EXPECT_EQ(j["model"], "cone-blend");
    const double nominal = 0.5 - 0.2 * 1.0 / 3.8;
    EXPECT_NEAR(j["values"][0].get<double>(), -nominal, 1e-6);
    EXPECT_EQ(j["inside"][0], true);
    EXPECT_NEAR(j["values"][1].get<double>(), 0.6 - nominal, 1e-6);
    EXPECT_EQ(j["inside"][1], false);
    EXPECT_NEAR(j["gradients"][1][1].get<double>(), 1.0, 1e-4);  // outward, unit: a distance
    const double far = j["values"][2];
    EXPECT_GT(far, 60);
    EXPECT_LT(far, 90);
    const auto& g = j["gradients"][2];
    EXPECT_NEAR(std::hypot(g[0].get<double>(), g[1].get<double>(), g[2].get<double>()), 1.0, 0.05);
    EXPECT_NEAR(j["values"][3].get<double>(), 0.35 - 0.4, 1e-5);
    req["model"]["radius_blend"] = "spatial";
    const json s = body_json(post_json(d, "/v1/field", req.dump()));
    EXPECT_NEAR(s["values"][3].get<double>(), 0.35 - 0.3, 1e-3);
    EXPECT_EQ(s["inside"][3], false);
    // Meshes of the two models are different assets.
    json blob = two_branch(), cone = two_branch();
    cone["model"] = {{"type", "cone-blend"}};
    EXPECT_NE(mesh_ok(d, blob)["key"], mesh_ok(d, cone)["key"]);
    cone["model"]["swelling"] = 1;
    expect_problem(post_json(d, "/v1/meshes", cone.dump()), 422, "/model/swelling");
}

TEST(Meshes, BlobTreeOperatorsThroughTheService) {
    TempDir dir;
    Daemon d(dir.path());
    json spec = two_branch();
    spec["model"] = {{"type", "blobtree"}, {"junction", "ridge"}, {"bend", 20}};
    spec["skeleton"]["internodes"][1]["pruned"] = 0.7;
    const json a = mesh_ok(d, spec);
    ASSERT_TRUE(a.contains("asset"));
    auto g = d.client()->Get(a["asset"].get<std::string>().c_str());
    ASSERT_TRUE(g);
    ASSERT_EQ(g->status, 200);
    // The GLB's JSON chunk names the blended texture coordinates.
    EXPECT_NE(g->body.find("TEXCOORD_0"), std::string::npos);
    // A different option is a different skeleton (and asset).
    spec["skeleton"]["internodes"][1]["pruned"] = 0.6;
    EXPECT_NE(mesh_ok(d, spec)["skeleton_hash"], a["skeleton_hash"]);
    spec["skeleton"]["internodes"][1]["scar"] = true;
    expect_problem(post_json(d, "/v1/meshes", spec.dump()), 422, "/skeleton/internodes/1/scar");
}

TEST(Skeletons, AnLSystemResolvesToItsSkeletonAndSharesTheCache) {
    TempDir dir;
    Daemon d(dir.path());
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/lsystem.json");
    const json ls = json::parse(f);
    auto r = post_json(d, "/v1/skeletons", ls.dump());
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const json sk = body_json(r);
    ASSERT_EQ(sk["skeleton"]["internodes"].size(), 25u);
    // The resolved skeleton posted as a skeleton is the same tree: same hash, same asset.
    json explicit_spec = {{"skeleton", {{"internodes", json::array()}}}, {"model", ls["model"]}, {"mesh", ls["mesh"]}};
    for (const auto& n : sk["skeleton"]["internodes"])
        explicit_spec["skeleton"]["internodes"].push_back({{"id", n["id"]}, {"parent", n["parent"]}, {"start", n["start"]},
                                                           {"end", n["end"]}, {"base_radius", n["base_radius"]},
                                                           {"tip_radius", n["tip_radius"]}});
    const json a = mesh_ok(d, ls), b = mesh_ok(d, explicit_spec);
    EXPECT_EQ(a["skeleton_hash"], sk["skeleton_hash"]);
    EXPECT_EQ(a["key"], b["key"]);
    EXPECT_EQ(b["cache"], "hit");
    json bad = ls;
    bad["lsystem"]["productions"] = json::array({"F -> F(1/0)"});
    expect_problem(post_json(d, "/v1/skeletons", bad.dump()), 422, "/lsystem/productions/0", "invalid-lsystem");
}

TEST(Species, ListedAndEachServedAndResolvedThroughSkeletons) {
    TempDir dir;
    Daemon d(dir.path());
    auto c = d.client();
    auto r = c->Get("/v1/species");
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    EXPECT_EQ(r->get_header_value("Content-Type"), kJson);
    const json all = body_json(r);
    EXPECT_EQ(all, json::parse(read_text(source_file("proto/species.json"))));
    ASSERT_EQ(all["species"].size(), 10u);
    const std::string etag = r->get_header_value("ETag");
    ASSERT_FALSE(etag.empty());
    auto r304 = c->Get("/v1/species", {{"If-None-Match", etag}});
    ASSERT_TRUE(r304);
    EXPECT_EQ(r304->status, 304);

    auto one = c->Get("/v1/species/douglas-fir");
    ASSERT_TRUE(one);
    ASSERT_EQ(one->status, 200);
    const json fir = body_json(one);
    EXPECT_EQ(fir["name"], "douglas-fir");
    EXPECT_EQ(fir["division"], "gymnosperm");
    EXPECT_EQ(fir["bark"], "ribbon");
    EXPECT_TRUE(fir["lsystem"].contains("productions"));

    auto missing = c->Get("/v1/species/baobab");
    ASSERT_TRUE(missing);
    EXPECT_EQ(missing->status, 404);
    EXPECT_NE(missing->body.find("douglas-fir"), std::string::npos);
    auto post = c->Post("/v1/species", "{}", kJson);
    ASSERT_TRUE(post);
    EXPECT_EQ(post->status, 405);

    // A species request resolves to its skeleton; the same tree posted as an explicit
    // skeleton (with the preset's model and mesh) shares the cache entry.
    // (Without its leaves: a species' foliage is not in the skeleton.)
    const json req = {{"species", "white-oak"}, {"seed", 3}, {"lsystem", {{"iterations", 5}}}, {"mesh", {{"voxel_size", 0.03}}},
                      {"foliage", {{"enabled", false}}}};
    auto sk = post_json(d, "/v1/skeletons", req.dump());
    ASSERT_TRUE(sk);
    ASSERT_EQ(sk->status, 200) << sk->body;
    const json skj = body_json(sk);
    EXPECT_EQ(skj["species"]["name"], "white-oak");
    EXPECT_EQ(skj["species"]["bark"], "ribbon");
    json explicit_spec = {{"skeleton", {{"internodes", json::array()}}},
                          {"model", {{"type", "blobtree"}, {"junction", "ridge"}, {"joint_union", 2}, {"bend", 12}}},
                          {"mesh", {{"voxel_size", 0.03}}}};
    for (const auto& n : skj["skeleton"]["internodes"])
        explicit_spec["skeleton"]["internodes"].push_back({{"id", n["id"]}, {"parent", n["parent"]}, {"start", n["start"]},
                                                           {"end", n["end"]}, {"base_radius", n["base_radius"]},
                                                           {"tip_radius", n["tip_radius"]}});
    const json a = mesh_ok(d, req), b = mesh_ok(d, explicit_spec);
    EXPECT_EQ(a["skeleton_hash"], skj["skeleton_hash"]);
    EXPECT_EQ(a["key"], b["key"]);
    EXPECT_EQ(b["cache"], "hit");
    expect_problem(post_json(d, "/v1/meshes", json({{"species", "baobab"}}).dump()), 422, "/species", "invalid-spec");
}

TEST(Volumes, AVdbAssetLikeAMesh) {
    TempDir dir;
    Daemon d(dir.path());
    json spec = json::parse(read_text(source_file("proto/examples/two-branch.json")));
    spec["volume"] = {{"fog", true}};
    auto r = post_json(d, "/v1/volumes", spec.dump());
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const json v = body_json(r);
    EXPECT_EQ(v["format"], "vdb");
    EXPECT_EQ(v["cache"], "miss");
    EXPECT_EQ(v["grids"], json::array({"surface", "density"}));
    EXPECT_GT(v["active_voxels"].get<size_t>(), 1000u);
    const std::string asset = v["asset"];
    ASSERT_EQ(asset.substr(asset.size() - 4), ".vdb");
    // the same request again is a cache hit; the mesh of the same spec is another asset
    auto r2 = post_json(d, "/v1/volumes", spec.dump());
    ASSERT_TRUE(r2);
    EXPECT_EQ(body_json(r2)["cache"], "hit");
    const json m = mesh_ok(d, spec);
    EXPECT_NE(m["key"], v["key"]);
    EXPECT_EQ(m["skeleton_hash"], v["skeleton_hash"]);
    // the asset: OpenVDB's file magic, the size the metadata says
    auto c = d.client();
    auto a = c->Get(asset.c_str());
    ASSERT_TRUE(a);
    ASSERT_EQ(a->status, 200);
    EXPECT_EQ(a->body.size(), v["bytes"].get<size_t>());
    ASSERT_GE(a->body.size(), 8u);
    EXPECT_EQ(a->body.substr(0, 4), std::string("\x20\x42\x44\x56", 4));  // 0x56444220 little-endian
    // bytes directly with Accept
    auto b = c->Post("/v1/volumes", {{"Accept", "application/octet-stream"}}, spec.dump(), kJson);
    ASSERT_TRUE(b);
    EXPECT_EQ(b->status, 200);
    EXPECT_EQ(b->body, a->body);
    // formats belong to their endpoints
    json bad = spec;
    bad["format"] = "glb";
    expect_problem(post_json(d, "/v1/volumes", bad.dump()), 422, "/format", "invalid-spec");
    bad["format"] = "vdb";
    expect_problem(post_json(d, "/v1/meshes", bad.dump()), 422, "/format", "invalid-spec");
}

TEST(Flows, TrailsAndStatsCachedLikeAnAsset) {
    TempDir dir;
    Daemon d(dir.path());
    json spec = json::parse(read_text(source_file("proto/examples/two-branch.json")));
    spec["flow"] = {{"trail_every", 10}};
    auto r = post_json(d, "/v1/flows", spec.dump());
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body.substr(0, 500);
    EXPECT_EQ(r->get_header_value("Content-Type"), kJson);
    EXPECT_EQ(r->get_header_value("X-Cambium-Cache"), "miss");
    const json f = body_json(r);
    const json& st = f["stats"];
    EXPECT_GT(st["tips_total"].get<int>(), 0);
    EXPECT_EQ(st["tips_reached"], st["tips_total"]) << st.dump();
    EXPECT_TRUE(st["unreached_tips"].empty());
    for (const char* k : {"relinks", "max_drift", "particles", "steps"}) EXPECT_TRUE(st.contains(k)) << k;
    ASSERT_GT(f["trails"].size(), 10u);
    size_t points = 0;
    for (const auto& t : f["trails"]) {
        for (const auto& p : t["points"]) {
            ASSERT_EQ(p.size(), 6u);
            EXPECT_GE(p[3].get<double>(), 0.0);
            EXPECT_LT(p[3].get<double>(), 1.0);
        }
        points += t["points"].size();
    }
    EXPECT_GT(points, 100u);
    // cached: the same request is a hit with the same bytes; the asset serves them too
    auto r2 = post_json(d, "/v1/flows", spec.dump());
    ASSERT_TRUE(r2);
    EXPECT_EQ(r2->get_header_value("X-Cambium-Cache"), "hit");
    EXPECT_EQ(r2->body, r->body);
    auto c = d.client();
    auto a = c->Get(r->get_header_value("Location").c_str());
    ASSERT_TRUE(a);
    EXPECT_EQ(a->status, 200);
    EXPECT_EQ(a->body, r->body);
    // other parameters, another flow: spiral bark
    spec["flow"]["tangential_speed"] = 0.5;
    auto r3 = post_json(d, "/v1/flows", spec.dump());
    ASSERT_TRUE(r3);
    EXPECT_EQ(r3->get_header_value("X-Cambium-Cache"), "miss");
    EXPECT_NE(r3->body, r->body);
    // the flow by itself: its own key, no fallback counted; the crossing figures reported
    json alone = spec;
    alone["flow"]["fallbacks"] = false;
    auto r4 = post_json(d, "/v1/flows", alone.dump());
    ASSERT_TRUE(r4);
    ASSERT_EQ(r4->status, 200) << r4->body.substr(0, 500);
    EXPECT_EQ(r4->get_header_value("X-Cambium-Cache"), "miss");
    EXPECT_NE(r4->get_header_value("Location"), r3->get_header_value("Location"));
    const json st4 = body_json(r4)["stats"];
    for (const char* k : {"spawned", "restarts", "forced_relinks", "loop_cap_hits"}) EXPECT_EQ(st4[k], 0) << k;
    EXPECT_GE(st4["lateral_crossings"].get<double>(), 0.0);
    EXPECT_GE(st4["crossings_per_m"].get<double>(), 0.0);
    EXPECT_TRUE(st.contains("crossings_per_m"));
    json bad = spec;
    bad["flow"] = {{"fallbacks", "no"}};
    expect_problem(post_json(d, "/v1/flows", bad.dump()), 422, "/flow/fallbacks", "invalid-spec");
    bad["flow"] = {{"max_link", -1}};
    expect_problem(post_json(d, "/v1/flows", bad.dump()), 422, "/flow/max_link", "invalid-spec");
    bad["flow"] = {{"wind", 1}};
    expect_problem(post_json(d, "/v1/flows", bad.dump()), 422, "/flow/wind", "invalid-spec");
}

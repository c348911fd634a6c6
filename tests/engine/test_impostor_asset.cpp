// Octahedral impostors as engine results and cached assets (issue 26 part 2): the key
// (the tree and the atlas options, not the preview's picture options), the parts stored
// as assets, the second call a cache hit that renders nothing, and a tile of the stored
// PNG atlas against the same view traced on its own.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

#include "asset/asset.hpp"
#include "cache/store.hpp"
#include "engine/engine.hpp"
#include "model/field_program.hpp"
#include "preview/impostor.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"
#include "support/png_decode.hpp"

using namespace cambium;
using nlohmann::json;

namespace {

Engine& engine() {
    static std::unique_ptr<Engine> e = Engine::create_default();
    return *e;
}

spec::TreeSpec parse(const json& j) { return spec::parse(j); }

// A small sapling without leaves (fast) or with them (the monopodial birch at 5 iterations:
// 27 internodes; at 4 its seeds 2 and 3 drew the same 14).
json sapling(bool leaves) {
    json j = {{"species", "paper-birch"}, {"seed", 2}, {"lsystem", {{"iterations", 5}}}};
    if (!leaves) j["foliage"] = {{"enabled", false}};
    return j;
}

struct TempDir {
    std::filesystem::path path;
    TempDir() {
        std::random_device rd;
        path = std::filesystem::temp_directory_path() / ("cambium-impostor-" + std::to_string(rd()));
        std::filesystem::create_directories(path);
    }
    ~TempDir() { std::filesystem::remove_all(path); }
};

}  // namespace

TEST(ImpostorAsset, KeyedByTheTreeAndTheAtlasOptions) {
    const Engine& e = engine();
    const spec::TreeSpec s = parse(sapling(false));
    spec::Impostor o;
    const RequestKey k = e.impostor_key(s, o);
    EXPECT_EQ(k.key.size(), 64u);
    // the same tree spelled otherwise, and the preview's own picture options: the same key
    json other = sapling(false);
    other["preview"] = {{"width", 99}, {"camera", {{"azimuth", 70}}}};
    EXPECT_EQ(e.impostor_key(parse(other), o).key, k.key);
    // "enabled" is not read
    spec::Impostor on = o;
    on.enabled = true;
    EXPECT_EQ(e.impostor_key(s, on).key, k.key);
    // the options, the wood's colour, the leaves, the tree: other keys
    spec::Impostor v = o;
    v.views = 4;
    EXPECT_NE(e.impostor_key(s, v).key, k.key);
    v = o;
    v.resolution = 64;
    EXPECT_NE(e.impostor_key(s, v).key, k.key);
    other = sapling(false);
    other["preview"] = {{"color", {100, 90, 80}}};
    EXPECT_NE(e.impostor_key(parse(other), o).key, k.key);
    EXPECT_NE(e.impostor_key(parse(sapling(true)), o).key, k.key);
    other = sapling(false);
    other["seed"] = 3;
    EXPECT_NE(e.impostor_key(parse(other), o).key, k.key);
    // and never a mesh's or a preview's key
    EXPECT_NE(e.key_for(s, Format::png).key, k.key);
    EXPECT_NE(e.key_for(s, Format::glb).key, k.key);
    // the device-independent request identity, and rekey gives this engine's key back
    EXPECT_EQ(e.rekey(k).key, k.key);
    EXPECT_EQ(k.request.size(), 64u);
}

TEST(ImpostorAsset, PartsAreAssetsAndTheSecondCallIsAHit) {
    TempDir dir;
    cache::Options co;
    co.dir = dir.path.string();
    cache::Store store(co);
    const Engine& e = engine();
    // thick enough to cover tiles of 32 px: proto/examples/two-branch.json (no leaves)
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/two-branch.json");
    const spec::TreeSpec s = parse(json::parse(f));
    spec::Impostor o;
    o.views = 4;
    o.resolution = 32;
    const std::string key = e.impostor_key(s, o).key;
    int made = 0;
    auto make = [&] {
        ++made;
        return asset::make_impostor(e, s, o, key, store);
    };
    bool hit = true;
    const cache::Entry a = store.get_or_compute(key, make, &hit);
    EXPECT_FALSE(hit);
    EXPECT_EQ(made, 1);
    const json& m = a.meta;
    EXPECT_EQ(m["type"], "impostor");
    EXPECT_EQ(m["format"], "json");
    EXPECT_EQ(m["atlas"], 128);
    EXPECT_EQ(json::parse(std::string(a.bytes->begin(), a.bytes->end())), m);  // the bytes are the document
    ASSERT_TRUE(asset::impostor_cached(store, m));
    for (const char* part : asset::kImpostorParts) {
        const std::string pk = m["parts"][part];
        EXPECT_EQ(pk, asset::impostor_part_key(key, part));
        const std::optional<cache::Entry> pe = store.get(pk);
        ASSERT_TRUE(pe && pe->bytes) << part;
        EXPECT_EQ(pe->meta["impostor"]["base"], key);
        EXPECT_EQ(m["part_bytes"][part].get<size_t>(), pe->bytes->size());
        EXPECT_EQ(m[std::string(part) == "quad" ? "quad" : "images"].dump().find(pk) != std::string::npos, true) << part;
    }
    // the mips: 32 -> 16 px a view (kImpostorMipMin), each atlas a stored PNG of its side
    ASSERT_EQ(m["mips"].size(), 1u);
    EXPECT_EQ(m["mips"][0]["resolution"], 16);
    EXPECT_EQ(m["mips"][0]["atlas"], 64);
    for (const char* part : {"color@16", "normal_depth@16"}) {
        const std::string pk = m["parts"][part];
        EXPECT_EQ(pk, asset::impostor_part_key(key, part));
        const std::optional<cache::Entry> pe = store.get(pk);
        ASSERT_TRUE(pe && pe->bytes) << part;
        EXPECT_EQ(pe->meta["width"], 64);
        EXPECT_EQ(m["mips"][0].dump().find(pk) != std::string::npos, true) << part;
    }
    // the quad: a .glb with the impostor's extras
    const std::optional<cache::Entry> quad = store.get(m["parts"]["quad"]);
    ASSERT_TRUE(quad);
    EXPECT_EQ(std::string(quad->bytes->begin(), quad->bytes->begin() + 4), "glTF");
    // again: a hit, nothing made
    const cache::Entry b = store.get_or_compute(key, make, &hit);
    EXPECT_TRUE(hit);
    EXPECT_EQ(made, 1);
    EXPECT_EQ(*b.bytes, *a.bytes);
    // a part evicted (a mip's too): the entry no longer counts as cached (the HTTP route
    // makes it again)
    {
        const std::optional<cache::Entry> mip = store.get(m["parts"]["color@16"]);
        store.erase(m["parts"]["color@16"]);
        EXPECT_FALSE(asset::impostor_cached(store, m));
        store.put(m["parts"]["color@16"], *mip);
        EXPECT_TRUE(asset::impostor_cached(store, m));
    }
    store.erase(m["parts"]["normal_depth"]);
    EXPECT_FALSE(asset::impostor_cached(store, m));
    EXPECT_FALSE(asset::impostor_cached(store, json{{"type", "glb"}}));

    // a tile of the stored colour atlas is the view traced on its own (the documented
    // camera, the impostor's 64-cell grid, unlit preview colour), byte for byte; the ball
    // is the documented one, in y-up
    const std::optional<cache::Entry> ce = store.get(m["parts"]["color"]);
    ASSERT_TRUE(ce);
    int w = 0, h = 0;
    const std::vector<uint8_t> atlas = test::decode_png_pixels(*ce->bytes, 4, w, h);
    ASSERT_EQ(w, 128);
    ASSERT_EQ(h, 128);
    const model::FieldProgram prog = model::build(Skeleton::from_spec(s), s.model);
    preview::Dir c;
    double r;
    ASSERT_TRUE(preview::impostor_sphere(prog, TriMesh{}, c, r));
    EXPECT_NEAR(m["sphere"]["radius"].get<double>(), r, 1e-9 * r);
    EXPECT_NEAR(m["sphere"]["centre"][0].get<double>(), c[0], 1e-9);
    EXPECT_NEAR(m["sphere"]["centre"][1].get<double>(), c[2], 1e-9);
    EXPECT_NEAR(m["sphere"]["centre"][2].get<double>(), -c[1], 1e-9);
    size_t covered = 0, differ = 0;
    for (int j = 0; j < o.views; ++j)
        for (int i = 0; i < o.views; ++i) {
            preview::TraceView v = preview::impostor_trace_view(i, j, o.views, o.resolution, c, r);
            v.grid_cells = preview::ImpostorParams{}.grid_cells;
            v.base = {uint8_t(s.preview.color[0]), uint8_t(s.preview.color[1]), uint8_t(s.preview.color[2])};
            std::vector<float> depth;
            const preview::Image im = preview::trace(e.runtime(), prog, v, nullptr, &depth);
            for (int y = 0; y < o.resolution; ++y)
                for (int x = 0; x < o.resolution; ++x) {
                    const size_t q = size_t(y) * size_t(o.resolution) + size_t(x);
                    const size_t at = 4 * (size_t(j * o.resolution + y) * 128 + size_t(i * o.resolution + x));
                    const bool hitp = std::isfinite(depth[q]);
                    covered += hitp;
                    differ += (atlas[at + 3] == 255) != hitp;
                    if (hitp)
                        for (size_t k = 0; k < 3; ++k) differ += atlas[at + k] != im.rgb[3 * q + k];
                }
        }
    std::printf("impostor asset: %zu covered pixels, %zu bytes differ from the views traced alone\n", covered, differ);
    EXPECT_GT(covered, 1000u);
    EXPECT_EQ(differ, 0u);
    EXPECT_NEAR(m["coverage"].get<double>(), double(covered) / (128.0 * 128.0), 1e-3);
}

// "material": "bark" (issue 25 parts 1-2): the .glb's wood material textured by the bark
// maps, validated, keyed, shared between trees of a species and age; the spec's pointers.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "core/problem.hpp"
#include "core/versions.hpp"
#include "encode/encode.hpp"
#include "engine/engine.hpp"
#include "spec/spec.hpp"

using namespace cambium;
using nlohmann::json;

namespace {

const Engine& engine() {
    static std::unique_ptr<Engine> e = Engine::create_default();
    return *e;
}

std::string problem_pointer(const json& doc) {
    try {
        spec::parse(doc);
    } catch (const Problem& p) {
        return p.pointer;
    }
    return "(accepted)";
}

uint32_t be32(const uint8_t* p) { return uint32_t(p[0]) << 24 | uint32_t(p[1]) << 16 | uint32_t(p[2]) << 8 | p[3]; }

}  // namespace

TEST(Material, SpecFieldsAndPointers) {
    const json base = {{"species", "white-oak"}};
    json d = base;
    d["material"] = {{"type", "bark"}};
    const spec::TreeSpec s = spec::parse(d);
    EXPECT_EQ(s.material.type, spec::MaterialType::bark);
    EXPECT_EQ(s.mesh.uv, spec::Uv::flow);  // implied
    EXPECT_EQ(s.mesh.max_error, 0);        // flow's dense mesh
    EXPECT_EQ(s.material.resolution, 512);
    d["mesh"] = {{"uv", "blend"}};
    EXPECT_EQ(spec::parse(d).mesh.uv, spec::Uv::blend);  // the request's own
    d["mesh"] = {{"uv", "none"}};
    EXPECT_EQ(problem_pointer(d), "/material/type");
    for (const auto& [field, value] : std::vector<std::pair<std::string, json>>{
             {"type", "velvet"}, {"resolution", 500}, {"resolution", 8}, {"age", 2}, {"colour", 1}}) {
        json bad = base;
        bad["material"] = {{field, value}};
        EXPECT_EQ(problem_pointer(bad), "/material/" + field) << field;
    }
    EXPECT_EQ(spec::parse(base).material.type, spec::MaterialType::plain);
}

TEST(Material, BarkMapsAreTheWoodsTexturedMaterial) {
    const json doc = {{"species", "white-oak"}, {"seed", 1}, {"lsystem", {{"iterations", 6}}},
                      {"mesh", {{"voxel_size", 0.03}}}, {"foliage", {{"enabled", false}}},
                      {"material", {{"type", "bark"}, {"resolution", 128}}}};
    const RunResult r = engine().run_text(doc.dump(), {});
    ASSERT_TRUE(r.mesh().material);
    const MeshOutput::Material& m = *r.mesh().material;
    EXPECT_EQ(m.resolution, 128);
    const encode::GlbParts g = encode::split_glb(r.bytes);
    const json& mat = g.doc.at("materials").at(0);
    ASSERT_TRUE(mat.contains("normalTexture"));
    ASSERT_EQ(g.doc.at("images").size(), 3u);
    size_t bytes = 0;
    for (const json& im : g.doc["images"]) {  // each a 128 x 128 PNG in the BIN chunk
        EXPECT_EQ(im.at("mimeType"), "image/png");
        const json& v = g.doc["bufferViews"][im.at("bufferView").get<size_t>()];
        const uint8_t* p = g.bin + v.value("byteOffset", size_t(0));
        ASSERT_EQ(std::string(reinterpret_cast<const char*>(p + 1), 3), "PNG");
        EXPECT_EQ(be32(p + 16), 128u);
        EXPECT_EQ(be32(p + 20), 128u);
        bytes += v.at("byteLength").get<size_t>();
    }
    EXPECT_EQ(bytes, m.image_bytes);
    // A whole number of tiles around (u's seam stays seamless), and the same scale on
    // every map.
    const json scale = mat["pbrMetallicRoughness"]["baseColorTexture"]["extensions"]["KHR_texture_transform"]["scale"];
    EXPECT_EQ(scale[0].get<double>(), std::round(scale[0].get<double>()));
    EXPECT_GE(scale[0].get<double>(), 1);
    EXPECT_EQ(mat["normalTexture"]["extensions"]["KHR_texture_transform"]["scale"], scale);
    EXPECT_EQ(g.doc["samplers"][0]["wrapS"], 10497);
    // The mesh is the untextured one's, with texture coordinates; the key differs.
    const TriMesh mesh = encode::decode_glb(r.bytes);
    EXPECT_EQ(mesh.texcoords.size(), 2 * mesh.vertex_count());
    json plain = doc;
    plain["material"] = {{"type", "plain"}};
    plain["mesh"]["uv"] = "flow";
    plain["mesh"]["max_error"] = 0;
    const RunResult p = engine().run_text(plain.dump(), {});
    EXPECT_NE(p.key, r.key);
    EXPECT_FALSE(p.mesh().material);
    EXPECT_EQ(p.mesh().geometry.triangle_count(), r.mesh().geometry.triangle_count());
    std::printf(".glb %zu bytes with the bark maps (%zu of images), %zu plain; maps made in %.0f ms\n", r.bytes.size(),
                m.image_bytes, p.bytes.size(), m.ms);
    // A second tree of the species at that age shares the maps: none made again.
    json other = doc;
    other["seed"] = 2;
    const RunResult r2 = engine().run_text(other.dump(), {});
    ASSERT_TRUE(r2.mesh().material);
    EXPECT_EQ(r2.mesh().material->ms, 0);
    EXPECT_EQ(r2.mesh().material->source, "process");
    EXPECT_EQ(r2.mesh().material->image_bytes, m.image_bytes);
    // Both name the maps' asset key, in the metadata and in the .glb's extras.
    const std::optional<MaterialKey> mk = material_key(spec::parse(doc), Format::glb);
    ASSERT_TRUE(mk);
    EXPECT_EQ(m.key, mk->key);
    EXPECT_EQ(r2.mesh().material->key, mk->key);
    EXPECT_EQ(m.image_keys, mk->image_keys);
    EXPECT_EQ(mat["extras"]["cambium_material"], mk->key);
    for (size_t i = 0; i < 3; ++i) EXPECT_EQ(g.doc["images"][i]["extras"]["cambium_asset"], mk->image_keys[i]);
    ASSERT_TRUE(m.images);
    EXPECT_EQ(m.images->base_color_png.size() + m.images->normal_png.size() + m.images->orm_png.size(), m.image_bytes);
}

// The maps' identity: the bark parameters at the age, the resolution and the version;
// not the tree, its seed or its mesh.
TEST(Material, KeyedBySpeciesAgeAndResolutionNotByTree) {
    auto key_of = [](json d) {
        const std::optional<MaterialKey> k = material_key(spec::parse(d), Format::glb);
        return k ? k->key : std::string("none");
    };
    const json oak = {{"species", "white-oak"}, {"seed", 1}, {"material", {{"type", "bark"}, {"age", 0.6}}}};
    json other = oak;
    other["seed"] = 7;
    other["mesh"] = {{"voxel_size", 0.05}};
    EXPECT_EQ(key_of(oak), key_of(other));
    EXPECT_EQ(key_of(oak).size(), 64u);
    json d = oak;
    d["material"]["age"] = 0.3;
    EXPECT_NE(key_of(d), key_of(oak));
    d = oak;
    d["material"]["resolution"] = 256;
    EXPECT_NE(key_of(d), key_of(oak));
    d = oak;
    d["species"] = "paper-birch";
    EXPECT_NE(key_of(d), key_of(oak));
    d = oak;
    d["material"] = {{"type", "plain"}};
    EXPECT_EQ(key_of(d), "none");
    EXPECT_FALSE(material_key(spec::parse(oak), Format::drc));
    // The age defaults to "bark"'s: the same maps as the age written out.
    json by_bark = oak;
    by_bark["material"].erase("age");
    by_bark["bark"] = {{"age", 0.6}};
    EXPECT_EQ(key_of(by_bark), key_of(oak));
    const MaterialKey k = *material_key(spec::parse(oak), Format::glb);
    EXPECT_NE(k.text.find("\"version\":" + std::to_string(versions::material)), std::string::npos) << k.text;
    EXPECT_EQ(k.resolution, 512);
    for (size_t i = 0; i < 3; ++i) {
        EXPECT_EQ(k.image_keys[i].size(), 64u);
        EXPECT_NE(k.image_keys[i], k.key);
        for (size_t j = 0; j < i; ++j) EXPECT_NE(k.image_keys[i], k.image_keys[j]);
    }
}

// The process's first level is what the engine embeds: maps kept there under a key (as the
// asset layer does with the maps it found in the asset cache) are used, not made again.
TEST(Material, MapsKeptInTheFirstLevelAreUsedNotMade) {
    const json doc = {{"species", "douglas-fir"}, {"seed", 3}, {"lsystem", {{"iterations", 5}}},
                      {"mesh", {{"voxel_size", 0.04}}}, {"foliage", {{"enabled", false}}},
                      {"material", {{"type", "bark"}, {"resolution", 32}, {"age", 0.37}}}};
    const MaterialKey k = *material_key(spec::parse(doc), Format::glb);
    ASSERT_FALSE(cached_material(k.key));
    // Made once, then kept.
    const RunResult made = engine().run_text(doc.dump(), {});
    ASSERT_TRUE(made.mesh().material);
    EXPECT_EQ(made.mesh().material->source, "made");
    EXPECT_GT(made.mesh().material->ms, 0);
    ASSERT_TRUE(cached_material(k.key));
    // Replaced by other (valid) PNGs: the next tree embeds those.
    auto seeded = std::make_shared<encode::MaterialImages>(*cached_material(k.key));
    seeded->base_color_png = seeded->orm_png;
    keep_material(k.key, seeded);
    json other = doc;
    other["seed"] = 4;
    const RunResult r = engine().run_text(other.dump(), {});
    ASSERT_TRUE(r.mesh().material);
    EXPECT_EQ(r.mesh().material->source, "process");
    EXPECT_EQ(r.mesh().material->ms, 0);
    EXPECT_EQ(r.mesh().material->image_bytes, 2 * seeded->orm_png.size() + seeded->normal_png.size());
    EXPECT_EQ(r.mesh().material->images, std::shared_ptr<const encode::MaterialImages>(seeded));
}

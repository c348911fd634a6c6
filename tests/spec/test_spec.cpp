// Spec v1 parser: examples, every validation rule with its exact pointer, limits,
// deep chains, and agreement with proto/spec-v1.schema.json.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <string>

#include "spec/spec.hpp"

namespace fs = std::filesystem;
using cambium::Problem;
using nlohmann::json;
namespace spec = cambium::spec;

namespace {

const fs::path kSource = CAMBIUM_SOURCE_DIR;

std::string read_file(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    EXPECT_TRUE(in.good()) << "cannot open " << p;
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

// A valid two-internode document to mutate.
json base_doc() {
    return json::parse(R"({
      "skeleton": {"internodes": [
        {"id": 0, "parent": null, "start": [0, 0, 0], "end": [0, 0, 3.8], "base_radius": 0.5, "tip_radius": 0.3},
        {"id": 1, "parent": 0, "start": [0, 0, 1.9], "end": [2, 0, 1.9], "base_radius": 0.2, "tip_radius": 0.1}
      ]},
      "model": {"type": "blobtree"},
      "mesh": {"voxel_size": 0.02}
    })");
}

json& node(json& doc, size_t i) { return doc["skeleton"]["internodes"][i]; }

struct Outcome {
    bool threw = false;
    int status = 0;
    std::string type, pointer, detail;
};

template <class F>
Outcome run(F&& f) {
    Outcome o;
    try {
        f();
    } catch (const Problem& p) {
        o.threw = true;
        o.status = p.status;
        o.type = p.type;
        o.pointer = p.pointer;
        o.detail = p.detail;
    }
    return o;
}

Outcome parse_json(const json& doc, const spec::Limits& limits = {}) {
    return run([&] { (void)spec::parse(doc, limits); });
}
Outcome parse_str(const std::string& text, const spec::Limits& limits = {}) {
    return run([&] { (void)spec::parse_text(text, limits); });
}

#define EXPECT_PROBLEM_T(outcome, st, ty, ptr)                                          \
    do {                                                                                \
        Outcome o_ = (outcome);                                                         \
        ASSERT_TRUE(o_.threw) << "expected a Problem";                                  \
        EXPECT_EQ(o_.status, (st)) << o_.detail;                                        \
        EXPECT_EQ(o_.pointer, std::string(ptr)) << o_.detail;                           \
        EXPECT_EQ(o_.type, (ty)) << o_.detail;                                          \
        EXPECT_FALSE(o_.detail.empty());                                                \
    } while (0)
// 400 malformed-json or 422 invalid-spec.
#define EXPECT_PROBLEM(outcome, st, ptr) \
    EXPECT_PROBLEM_T(outcome, st, (st) == 400 ? "malformed-json" : "invalid-spec", ptr)
// A value beyond a documented limit: 422 limit-exceeded.
#define EXPECT_LIMIT(outcome, ptr) EXPECT_PROBLEM_T(outcome, 422, "limit-exceeded", ptr)

// Both through parse() and parse_text() of the dumped document.
#define EXPECT_INVALID(doc, st, ptr)                          \
    do {                                                      \
        {                                                     \
            SCOPED_TRACE("parse(json)");                      \
            EXPECT_PROBLEM(parse_json(doc), st, ptr);         \
        }                                                     \
        {                                                     \
            SCOPED_TRACE("parse_text");                       \
            EXPECT_PROBLEM(parse_str((doc).dump()), st, ptr); \
        }                                                     \
    } while (0)
#define EXPECT_INVALID_LIMIT(doc, ptr)                        \
    do {                                                      \
        {                                                     \
            SCOPED_TRACE("parse(json)");                      \
            EXPECT_LIMIT(parse_json(doc), ptr);               \
        }                                                     \
        {                                                     \
            SCOPED_TRACE("parse_text");                       \
            EXPECT_LIMIT(parse_str((doc).dump()), ptr);       \
        }                                                     \
    } while (0)

std::vector<fs::path> example_files() {
    std::vector<fs::path> files;
    for (const auto& e : fs::directory_iterator(kSource / "proto/examples"))
        if (e.is_regular_file() && e.path().extension() == ".json") files.push_back(e.path());
    std::sort(files.begin(), files.end());
    return files;
}

}  // namespace

// ---------------------------------------------------------------- examples

TEST(SpecExamples, EveryExampleParses) {
    auto files = example_files();
    ASSERT_GE(files.size(), 3u);
    for (const auto& f : files) {
        SCOPED_TRACE(f.string());
        Outcome o = parse_str(read_file(f));
        EXPECT_FALSE(o.threw) << o.status << " " << o.pointer << ": " << o.detail;
    }
}

TEST(SpecExamples, TwoBranchIsTheDocumentedExample) {
    auto s = spec::parse_text(read_file(kSource / "proto/examples/two-branch.json"));
    ASSERT_EQ(s.internodes.size(), 2u);
    EXPECT_EQ(s.internodes[0].id, 0);
    EXPECT_FALSE(s.internodes[0].parent.has_value());
    EXPECT_EQ(s.internodes[1].parent, std::optional<int64_t>(0));
    EXPECT_EQ(s.internodes[0].end, (spec::Vec3{0, 0, 3.8}));
    EXPECT_EQ(s.internodes[1].start, (spec::Vec3{0, 0, 1.9}));
    EXPECT_DOUBLE_EQ(s.internodes[0].base_radius, 0.5);
    EXPECT_DOUBLE_EQ(s.internodes[1].tip_radius, 0.1);
    EXPECT_EQ(s.model.type, spec::ModelType::blobtree);
    EXPECT_DOUBLE_EQ(s.mesh.voxel_size, 0.02);
}

TEST(SpecExamples, FullOptionsSpellsOutTheDefaults) {
    json doc = json::parse(read_file(kSource / "proto/examples/full-options.json"));
    for (const char* k : {"version", "format", "skeleton", "model", "mesh", "draco"}) EXPECT_TRUE(doc.contains(k)) << k;
    auto s = spec::parse(doc);
    spec::Model m;
    spec::Mesh me;
    spec::Draco d;
    EXPECT_EQ(s.model.type, m.type);
    EXPECT_EQ(s.model.bulge_reduction, m.bulge_reduction);
    EXPECT_EQ(s.model.bulge_factor, m.bulge_factor);
    EXPECT_EQ(s.model.junction, m.junction);
    EXPECT_EQ(s.mesh.voxel_size, me.voxel_size);
    EXPECT_EQ(s.draco.position_bits, d.position_bits);
    EXPECT_EQ(s.draco.normal_bits, d.normal_bits);
    EXPECT_EQ(s.draco.texcoord_bits, d.texcoord_bits);
    EXPECT_EQ(s.draco.encode_speed, d.encode_speed);
    EXPECT_EQ(s.draco.decode_speed, d.decode_speed);
    EXPECT_EQ(doc["model"].size(), 4u);
    EXPECT_EQ(doc["draco"].size(), 5u);
    EXPECT_EQ(s.format, spec::OutputFormat::glb);
}

TEST(SpecExamples, SaplingShape) {
    auto s = spec::parse_text(read_file(kSource / "proto/examples/sapling.json"));
    EXPECT_GE(s.internodes.size(), 8u);
    EXPECT_LE(s.internodes.size(), 12u);
    EXPECT_DOUBLE_EQ(s.mesh.voxel_size, 0.02);
}

TEST(SpecExamples, EveryInvalidExampleFailsAsExpected) {
    const fs::path dir = kSource / "proto/examples/invalid";
    json expected = json::parse(read_file(dir / "expected.json"));
    std::set<std::string> listed;
    for (const auto& [name, want] : expected.items()) {
        SCOPED_TRACE(name);
        listed.insert(name);
        Outcome o = parse_str(read_file(dir / name));
        ASSERT_TRUE(o.threw);
        EXPECT_EQ(o.status, want.at("status").get<int>()) << o.detail;
        EXPECT_EQ(o.pointer, want.at("pointer").get<std::string>()) << o.detail;
    }
    for (const auto& e : fs::directory_iterator(dir)) {
        std::string name = e.path().filename().string();
        if (name != "expected.json") {
            EXPECT_TRUE(listed.count(name)) << name << " is not in expected.json";
        }
    }
}

// ---------------------------------------------------------------- defaults / simple fields

TEST(SpecParse, DefaultsWhenOptionalObjectsAbsent) {
    json doc = base_doc();
    doc.erase("model");
    doc.erase("mesh");
    auto s = spec::parse(doc);
    EXPECT_EQ(s.model.type, spec::ModelType::blobtree);
    EXPECT_TRUE(s.model.bulge_reduction);
    EXPECT_DOUBLE_EQ(s.model.bulge_factor, 1.75);
    EXPECT_EQ(s.model.junction, spec::Junction::smooth);
    EXPECT_DOUBLE_EQ(s.mesh.voxel_size, 0.02);
    EXPECT_EQ(s.draco.position_bits, 0);
    EXPECT_EQ(s.draco.normal_bits, 8);
    EXPECT_EQ(s.draco.texcoord_bits, 12);
    EXPECT_EQ(s.draco.encode_speed, 3);
    EXPECT_EQ(s.draco.decode_speed, 3);
    EXPECT_FALSE(s.format.has_value());
    doc["model"] = json::object();
    doc["mesh"] = json::object();
    doc["draco"] = json::object();
    EXPECT_FALSE(parse_json(doc).threw);
}

TEST(SpecParse, ValuesAreRead) {
    json doc = base_doc();
    doc["model"] = {{"bulge_reduction", false}, {"bulge_factor", 0.5}};
    doc["mesh"] = {{"voxel_size", 0.05}};
    doc["draco"] = {{"position_bits", 14}, {"normal_bits", 8}, {"texcoord_bits", 9}, {"encode_speed", 0}, {"decode_speed", 10}};
    doc["format"] = "drc";
    doc["version"] = 1;
    auto s = spec::parse(doc);
    EXPECT_FALSE(s.model.bulge_reduction);
    EXPECT_DOUBLE_EQ(s.model.bulge_factor, 0.5);
    EXPECT_DOUBLE_EQ(s.mesh.voxel_size, 0.05);
    EXPECT_EQ(s.draco.position_bits, 14);
    EXPECT_EQ(s.draco.normal_bits, 8);
    EXPECT_EQ(s.draco.texcoord_bits, 9);
    EXPECT_EQ(s.draco.encode_speed, 0);
    EXPECT_EQ(s.draco.decode_speed, 10);
    EXPECT_EQ(s.format, spec::OutputFormat::drc);
}

TEST(SpecParse, InternodesKeepRequestOrder) {
    json doc = base_doc();
    std::swap(node(doc, 0), node(doc, 1));
    auto s = spec::parse(doc);
    EXPECT_EQ(s.internodes[0].id, 1);
    EXPECT_EQ(s.internodes[1].id, 0);
}

TEST(SpecParse, Version) {
    json doc = base_doc();
    doc["version"] = 1.0;
    EXPECT_FALSE(parse_json(doc).threw);
    doc["version"] = 2;
    EXPECT_INVALID(doc, 422, "/version");
    doc["version"] = "1";
    EXPECT_INVALID(doc, 422, "/version");
}

TEST(SpecParse, Format) {
    json doc = base_doc();
    doc["format"] = "glb";
    EXPECT_FALSE(parse_json(doc).threw);
    doc["format"] = "obj";
    EXPECT_INVALID(doc, 422, "/format");
    doc["format"] = 1;
    EXPECT_INVALID(doc, 422, "/format");
}

// ---------------------------------------------------------------- malformed JSON

TEST(SpecMalformed, ByteOffsetInDetail) {
    Outcome o = parse_str(R"({"skeleton": })");
    EXPECT_PROBLEM(o, 400, "");
    EXPECT_NE(o.detail.find("byte offset 13"), std::string::npos) << o.detail;
    EXPECT_PROBLEM(parse_str(""), 400, "");
    EXPECT_PROBLEM(parse_str("{\"skeleton\": {\"internodes\": ["), 400, "");
    EXPECT_PROBLEM(parse_str("{} trailing"), 400, "");
    EXPECT_PROBLEM(parse_str("{\"a\": \"\xff\"}"), 400, "");  // invalid UTF-8
    EXPECT_PROBLEM(parse_str("{\"a\": NaN}"), 400, "");
}

TEST(SpecMalformed, DuplicateKeyInText) {
    std::string text = base_doc().dump();
    // {"mesh":{"voxel_size":0.02},...}: duplicate voxel_size.
    auto k = text.find("\"voxel_size\":0.02");
    ASSERT_NE(k, std::string::npos);
    text.insert(k, "\"voxel_size\":0.5,");
    EXPECT_PROBLEM(parse_str(text), 422, "/mesh/voxel_size");
    std::string t2 = R"({"skeleton": {"internodes": [{"id": 0, "id": 1}]}})";
    EXPECT_PROBLEM(parse_str(t2), 422, "/skeleton/internodes/0/id");
}

// ---------------------------------------------------------------- unknown fields

TEST(SpecUnknownField, EveryLevel) {
    {
        json d = base_doc();
        d["colour"] = "brown";
        EXPECT_INVALID(d, 422, "/colour");
    }
    {
        json d = base_doc();
        d["skeleton"]["trunk"] = 1;
        EXPECT_INVALID(d, 422, "/skeleton/trunk");
    }
    {
        json d = base_doc();
        node(d, 1)["colour"] = "green";
        EXPECT_INVALID(d, 422, "/skeleton/internodes/1/colour");
    }
    {
        json d = base_doc();
        d["model"]["colour"] = "brown";
        EXPECT_INVALID(d, 422, "/model/colour");
    }
    {
        json d = base_doc();
        d["mesh"]["iso"] = 0.5;
        EXPECT_INVALID(d, 422, "/mesh/iso");
    }
    {
        json d = base_doc();
        d["draco"] = {{"color_bits", 8}};
        EXPECT_INVALID(d, 422, "/draco/color_bits");
    }
}

TEST(SpecUnknownField, PointerEscaping) {
    json d = base_doc();
    d["model"]["a/b~c"] = 1;
    EXPECT_INVALID(d, 422, "/model/a~1b~0c");
    EXPECT_EQ(spec::escape_pointer_token("~/~/"), "~0~1~0~1");
    EXPECT_EQ(spec::escape_pointer_token("plain"), "plain");
}

TEST(SpecUnknownField, InvalidUtf8KeyIsSanitized) {
    json d = base_doc();
    d["model"]["bad\xff"] = 1;  // only possible through parse(json)
    Outcome o = parse_json(d);
    ASSERT_TRUE(o.threw);
    EXPECT_EQ(o.status, 422);
    EXPECT_NO_THROW((void)json(o.pointer).dump());
    EXPECT_NO_THROW((void)json(o.detail).dump());
}

// ---------------------------------------------------------------- wrong types, missing fields

TEST(SpecTypes, WrongTypes) {
    struct Case {
        std::function<void(json&)> mutate;
        const char* pointer;
    };
    std::vector<Case> cases = {
        {[](json& d) { d = json::array(); }, ""},
        {[](json& d) { d["skeleton"] = json::array(); }, "/skeleton"},
        {[](json& d) { d["skeleton"]["internodes"] = json::object(); }, "/skeleton/internodes"},
        {[](json& d) { node(d, 1) = 5; }, "/skeleton/internodes/1"},
        {[](json& d) { node(d, 1)["id"] = "1"; }, "/skeleton/internodes/1/id"},
        {[](json& d) { node(d, 1)["id"] = true; }, "/skeleton/internodes/1/id"},
        {[](json& d) { node(d, 1)["parent"] = "0"; }, "/skeleton/internodes/1/parent"},
        {[](json& d) { node(d, 1)["start"] = "0,0,1.9"; }, "/skeleton/internodes/1/start"},
        {[](json& d) { node(d, 1)["start"] = {0, 0}; }, "/skeleton/internodes/1/start"},
        {[](json& d) { node(d, 1)["end"] = {0, 0, 1, 2}; }, "/skeleton/internodes/1/end"},
        {[](json& d) { node(d, 1)["end"][2] = "1"; }, "/skeleton/internodes/1/end/2"},
        {[](json& d) { node(d, 1)["end"][0] = nullptr; }, "/skeleton/internodes/1/end/0"},
        {[](json& d) { node(d, 0)["base_radius"] = "0.5"; }, "/skeleton/internodes/0/base_radius"},
        {[](json& d) { node(d, 0)["tip_radius"] = json::array(); }, "/skeleton/internodes/0/tip_radius"},
        {[](json& d) { d["model"] = "blobtree"; }, "/model"},
        {[](json& d) { d["model"]["type"] = 1; }, "/model/type"},
        {[](json& d) { d["model"]["bulge_reduction"] = 1; }, "/model/bulge_reduction"},
        {[](json& d) { d["model"]["bulge_factor"] = "1"; }, "/model/bulge_factor"},
        {[](json& d) { d["model"]["junction"] = false; }, "/model/junction"},
        {[](json& d) { d["mesh"] = 0.02; }, "/mesh"},
        {[](json& d) { d["mesh"]["voxel_size"] = "0.02"; }, "/mesh/voxel_size"},
        {[](json& d) { d["draco"] = nullptr; }, "/draco"},
        {[](json& d) { d["draco"] = {{"normal_bits", "10"}}; }, "/draco/normal_bits"},
        {[](json& d) { d["draco"] = {{"encode_speed", 5.5}}; }, "/draco/encode_speed"},
    };
    for (size_t i = 0; i < cases.size(); ++i) {
        SCOPED_TRACE("case " + std::to_string(i) + " " + cases[i].pointer);
        json d = base_doc();
        cases[i].mutate(d);
        EXPECT_INVALID(d, 422, cases[i].pointer);
    }
}

TEST(SpecTypes, MissingRequired) {
    {
        json d = base_doc();
        d.erase("skeleton");
        EXPECT_INVALID(d, 422, "/skeleton");
    }
    {
        json d = base_doc();
        d["skeleton"].erase("internodes");
        EXPECT_INVALID(d, 422, "/skeleton/internodes");
    }
    for (const char* f : {"id", "parent", "start", "end", "base_radius", "tip_radius"}) {
        SCOPED_TRACE(f);
        json d = base_doc();
        node(d, 1).erase(f);
        EXPECT_INVALID(d, 422, std::string("/skeleton/internodes/1/") + f);
    }
}

TEST(SpecTypes, EmptyInternodes) {
    json d = base_doc();
    d["skeleton"]["internodes"] = json::array();
    EXPECT_INVALID(d, 422, "/skeleton/internodes");
}

// ---------------------------------------------------------------- ids

TEST(SpecIds, IntegerRules) {
    auto with_ids = [](json id0, json parent1, json id1) {
        json d = base_doc();
        node(d, 0)["id"] = id0;
        node(d, 1)["parent"] = parent1;
        node(d, 1)["id"] = id1;
        return d;
    };
    // Extremes of int64 and integral floats are accepted.
    {
        auto s = spec::parse(with_ids(INT64_MIN, INT64_MIN, INT64_MAX));
        EXPECT_EQ(s.internodes[0].id, INT64_MIN);
        EXPECT_EQ(s.internodes[1].id, INT64_MAX);
        auto t = spec::parse_text(R"({"skeleton": {"internodes": [
          {"id": 2.0, "parent": null, "start": [0, 0, 0], "end": [0, 0, 1], "base_radius": 0.1, "tip_radius": 0.1},
          {"id": 3e0, "parent": 20e-1, "start": [0, 0, 1], "end": [0, 0, 2], "base_radius": 0.1, "tip_radius": 0.1}]}})");
        EXPECT_EQ(t.internodes[0].id, 2);
        EXPECT_EQ(t.internodes[1].id, 3);
        EXPECT_EQ(t.internodes[1].parent, std::optional<int64_t>(2));
    }
    EXPECT_INVALID(with_ids(0, 0, 1.5), 422, "/skeleton/internodes/1/id");
    EXPECT_INVALID(with_ids(0, 0.5, 1), 422, "/skeleton/internodes/1/parent");
    EXPECT_INVALID(with_ids(uint64_t(1) << 63, 0, 1), 422, "/skeleton/internodes/0/id");
    EXPECT_INVALID(with_ids(0, 0, 1e19), 422, "/skeleton/internodes/1/id");
    EXPECT_INVALID(with_ids(-1e19, 0, 1), 422, "/skeleton/internodes/0/id");
    EXPECT_PROBLEM(parse_str(R"({"skeleton": {"internodes": [
          {"id": 18446744073709551616, "parent": null, "start": [0, 0, 0], "end": [0, 0, 1], "base_radius": 0.1, "tip_radius": 0.1}]}})"),
                   422, "/skeleton/internodes/0/id");
    EXPECT_PROBLEM(parse_str(R"({"skeleton": {"internodes": [
          {"id": -9223372036854775809, "parent": null, "start": [0, 0, 0], "end": [0, 0, 1], "base_radius": 0.1, "tip_radius": 0.1}]}})"),
                   422, "/skeleton/internodes/0/id");
}

// ---------------------------------------------------------------- graph rules

TEST(SpecGraph, DuplicateId) {
    json d = base_doc();
    node(d, 1)["id"] = 0;
    node(d, 1)["parent"] = 0;
    EXPECT_INVALID(d, 422, "/skeleton/internodes/1/id");
}

TEST(SpecGraph, MissingParent) {
    json d = base_doc();
    node(d, 1)["parent"] = 42;
    EXPECT_INVALID(d, 422, "/skeleton/internodes/1/parent");
}

TEST(SpecGraph, SelfParentIsACycle) {
    json d = base_doc();
    d["skeleton"]["internodes"].push_back(
        {{"id", 2}, {"parent", 2}, {"start", {0, 0, 1}}, {"end", {1, 0, 1}}, {"base_radius", 0.1}, {"tip_radius", 0.1}});
    EXPECT_INVALID(d, 422, "/skeleton/internodes/2/parent");
}

TEST(SpecGraph, TwoCycleBesideRoot) {
    json d = base_doc();
    auto& a = d["skeleton"]["internodes"];
    a.push_back({{"id", 5}, {"parent", 6}, {"start", {0, 0, 1}}, {"end", {1, 0, 1}}, {"base_radius", 0.1}, {"tip_radius", 0.1}});
    a.push_back({{"id", 6}, {"parent", 5}, {"start", {1, 0, 1}}, {"end", {0, 0, 1}}, {"base_radius", 0.1}, {"tip_radius", 0.1}});
    EXPECT_INVALID(d, 422, "/skeleton/internodes/2/parent");
}

TEST(SpecGraph, NoRoot) {
    json d = base_doc();
    node(d, 0)["parent"] = 1;
    EXPECT_INVALID(d, 422, "/skeleton/internodes");
}

TEST(SpecGraph, SeveralRoots) {
    json d = base_doc();
    node(d, 1)["parent"] = nullptr;
    EXPECT_INVALID(d, 422, "/skeleton/internodes/1/parent");
}

TEST(SpecGraph, RootMayComeLast) {
    json d = base_doc();
    std::swap(node(d, 0), node(d, 1));
    EXPECT_FALSE(parse_json(d).threw);
}

// ---------------------------------------------------------------- geometry rules

TEST(SpecGeometry, NonFiniteInJson) {
    const double inf = std::numeric_limits<double>::infinity();
    const double nan = std::numeric_limits<double>::quiet_NaN();
    {
        json d = base_doc();
        node(d, 1)["end"][1] = nan;
        EXPECT_PROBLEM(parse_json(d), 422, "/skeleton/internodes/1/end/1");
    }
    {
        json d = base_doc();
        node(d, 0)["base_radius"] = inf;
        EXPECT_PROBLEM(parse_json(d), 422, "/skeleton/internodes/0/base_radius");
    }
    {
        json d = base_doc();
        d["mesh"]["voxel_size"] = inf;
        EXPECT_PROBLEM(parse_json(d), 422, "/mesh/voxel_size");
    }
    {
        json d = base_doc();
        d["model"]["bulge_factor"] = nan;
        EXPECT_PROBLEM(parse_json(d), 422, "/model/bulge_factor");
    }
}

TEST(SpecGeometry, NonFiniteInText) {
    std::string base = base_doc().dump();
    auto replace = [&](const std::string& from, const std::string& to) {
        std::string t = base;
        auto k = t.find(from);
        EXPECT_NE(k, std::string::npos) << from;
        t.replace(k, from.size(), to);
        return t;
    };
    EXPECT_PROBLEM(parse_str(replace("\"end\":[0,0,3.8]", "\"end\":[0,0,1e999]")), 422, "/skeleton/internodes/0/end/2");
    EXPECT_PROBLEM(parse_str(replace("\"end\":[0,0,3.8]", "\"end\":[-1e999,0,3.8]")), 422,
                   "/skeleton/internodes/0/end/0");
    EXPECT_PROBLEM(parse_str(replace("\"voxel_size\":0.02", "\"voxel_size\":1e400")), 422, "/mesh/voxel_size");
    EXPECT_PROBLEM(parse_str(replace("\"base_radius\":0.5", "\"base_radius\":2e308")), 422,
                   "/skeleton/internodes/0/base_radius");
    EXPECT_PROBLEM(parse_str("1e999"), 422, "");
    // Underflow to zero is a finite number (and here a zero radius).
    EXPECT_PROBLEM(parse_str(replace("\"base_radius\":0.5", "\"base_radius\":1e-999")), 422,
                   "/skeleton/internodes/0/base_radius");
}

TEST(SpecGeometry, Radii) {
    for (const char* f : {"base_radius", "tip_radius"}) {
        for (double r : {0.0, -0.0, -0.1}) {
            SCOPED_TRACE(std::string(f) + " " + std::to_string(r));
            json d = base_doc();
            node(d, 1)[f] = r;
            EXPECT_INVALID(d, 422, std::string("/skeleton/internodes/1/") + f);
        }
    }
    json d = base_doc();
    node(d, 1)["tip_radius"] = 0.4;  // wider than base: allowed
    EXPECT_FALSE(parse_json(d).threw);
}

TEST(SpecGeometry, ZeroLength) {
    json d = base_doc();
    node(d, 1)["end"] = node(d, 1)["start"];
    EXPECT_INVALID(d, 422, "/skeleton/internodes/1/end");
    // Scale-relative: 1e-10 at scale ~4.8 is zero length; 1e-6 is not.
    node(d, 1)["end"] = {0, 1e-10, 1.9};
    EXPECT_PROBLEM(parse_json(d), 422, "/skeleton/internodes/1/end");
    node(d, 1)["end"] = {0, 1e-6, 1.9};
    EXPECT_FALSE(parse_json(d).threw);
}

TEST(SpecGeometry, ChildMustStartOnParent) {
    json d = base_doc();
    node(d, 1)["start"] = {0.01, 0, 1.9};  // 0.01 off the axis; tolerance ~5e-4
    EXPECT_INVALID(d, 422, "/skeleton/internodes/1/start");
    node(d, 1)["start"] = {0, 0, 3.81};  // beyond the parent's end, on the axis line
    EXPECT_INVALID(d, 422, "/skeleton/internodes/1/start");
    node(d, 1)["start"] = {0, 0, -0.01};  // before its start
    EXPECT_INVALID(d, 422, "/skeleton/internodes/1/start");
    // Within tolerance 1e-6 * (1 + 3.8) + 1e-3 * 0.5 = 5.048e-4.
    node(d, 1)["start"] = {4e-4, 0, 1.9};
    EXPECT_FALSE(parse_json(d).threw);
    node(d, 1)["start"] = {6e-4, 0, 1.9};
    EXPECT_PROBLEM(parse_json(d), 422, "/skeleton/internodes/1/start");
    // At the parent's start and end.
    node(d, 1)["start"] = {0, 0, 0};
    EXPECT_FALSE(parse_json(d).threw);
    node(d, 1)["start"] = {0, 0, 3.8};
    EXPECT_FALSE(parse_json(d).threw);
}

TEST(SpecGeometry, FirstOffenderInArrayOrder) {
    json d = base_doc();
    auto& a = d["skeleton"]["internodes"];
    for (int i = 2; i < 6; ++i)
        a.push_back({{"id", i}, {"parent", 0}, {"start", {0, 0, 1}}, {"end", {1, 0, 1}}, {"base_radius", 0.1}, {"tip_radius", 0.1}});
    a[3]["tip_radius"] = -1;
    a[5]["base_radius"] = -1;
    EXPECT_INVALID(d, 422, "/skeleton/internodes/3/tip_radius");
    a[3]["tip_radius"] = 0.1;
    a[4]["parent"] = 99;
    a[5]["base_radius"] = 0.1;
    a[5]["parent"] = 98;
    EXPECT_INVALID(d, 422, "/skeleton/internodes/4/parent");
}

// ---------------------------------------------------------------- option ranges

TEST(SpecOptions, ModelRanges) {
    for (double f : {0.0, 1.0, 3.0}) {
        json d = base_doc();
        d["model"]["bulge_factor"] = f;
        EXPECT_FALSE(parse_json(d).threw) << f;
    }
    for (double f : {-0.01, 3.01}) {
        json d = base_doc();
        d["model"]["bulge_factor"] = f;
        EXPECT_INVALID(d, 422, "/model/bulge_factor");
    }
    json d = base_doc();
    d["model"]["type"] = "pcm";
    EXPECT_INVALID(d, 422, "/model/type");
    d = base_doc();
    d["model"]["junction"] = "pcm";
    EXPECT_INVALID(d, 422, "/model/junction");
}

TEST(SpecOptions, Compression) {
    EXPECT_EQ(spec::parse(base_doc()).compression, spec::Compression::draco);
    for (const char* c : {"draco", "meshopt"}) {
        json d = base_doc();
        d["compression"] = c;
        EXPECT_EQ(spec::compression_name(spec::parse(d).compression), std::string(c));
        d["format"] = "glb";
        EXPECT_FALSE(parse_json(d).threw) << c;
    }
    for (const json& bad : {json("zstd"), json(""), json(1), json(nullptr), json("MESHOPT")}) {
        json d = base_doc();
        d["compression"] = bad;
        EXPECT_INVALID(d, 422, "/compression");
    }
    json d = base_doc();
    d["compression"] = "meshopt";
    d["format"] = "drc";  // a drc is Draco
    EXPECT_INVALID(d, 422, "/compression");
    d["compression"] = "draco";
    EXPECT_FALSE(parse_json(d).threw);
}

TEST(SpecOptions, VoxelSize) {
    for (double h : {0.0, -0.02}) {
        json d = base_doc();
        d["mesh"]["voxel_size"] = h;
        EXPECT_INVALID(d, 422, "/mesh/voxel_size");
    }
}

TEST(SpecOptions, DracoRanges) {
    struct R {
        const char* field;
        std::vector<int> ok, bad;
    };
    std::vector<R> ranges = {
        {"position_bits", {0, 8, 20, 24}, {-1, 1, 7, 25, 30}},
        {"normal_bits", {4, 16}, {3, 17, 30, 0}},
        {"texcoord_bits", {4, 16}, {3, 17, 30}},
        {"encode_speed", {0, 10}, {-1, 11}},
        {"decode_speed", {0, 10}, {-1, 11}},
    };
    for (const auto& r : ranges) {
        for (int v : r.ok) {
            json d = base_doc();
            d["draco"] = {{r.field, v}};
            EXPECT_FALSE(parse_json(d).threw) << r.field << "=" << v;
        }
        for (int v : r.bad) {
            SCOPED_TRACE(std::string(r.field) + "=" + std::to_string(v));
            json d = base_doc();
            d["draco"] = {{r.field, v}};
            EXPECT_INVALID(d, 422, std::string("/draco/") + r.field);
        }
    }
    json d = base_doc();
    d["draco"] = {{"normal_bits", 12.0}};
    EXPECT_EQ(spec::parse(d).draco.normal_bits, 12);
}

// ---------------------------------------------------------------- limits

TEST(SpecLimits, InternodeCountBeforeContents) {
    spec::Limits lim;
    lim.max_internodes = 3;
    json d = base_doc();
    auto& a = d["skeleton"]["internodes"];
    a.push_back("garbage");
    a.push_back("garbage");  // 4 > 3: the count is checked before any element
    EXPECT_LIMIT(parse_json(d, lim), "/skeleton/internodes");
    EXPECT_LIMIT(parse_str(d.dump(), lim), "/skeleton/internodes");
    lim.max_internodes = 2;
    EXPECT_FALSE(parse_json(base_doc(), lim).threw);
}

TEST(SpecLimits, Coordinate) {
    spec::Limits lim;
    lim.max_coordinate = 3.0;
    json d = base_doc();
    EXPECT_LIMIT(parse_json(d, lim), "/skeleton/internodes/0/end/2");
    node(d, 0)["end"] = {0, 0, -3.0};  // |x| == limit is allowed
    node(d, 1)["start"] = {0, 0, -1.5};
    node(d, 1)["end"] = {-3.5, 0, -1.5};
    EXPECT_LIMIT(parse_json(d, lim), "/skeleton/internodes/1/end/0");
    // Default limit 1e6.
    json e = base_doc();
    node(e, 1)["end"] = {2, 0, 1.0e6 + 1};
    EXPECT_INVALID_LIMIT(e, "/skeleton/internodes/1/end/2");
}

TEST(SpecLimits, GridExtent) {
    spec::Limits lim;
    lim.max_grid_extent_voxels = 100;  // z extent 4.6 / 0.02 = 230 voxels
    Outcome o = parse_json(base_doc(), lim);
    EXPECT_LIMIT(o, "/mesh/voxel_size");
    lim.max_grid_extent_voxels = 240;
    EXPECT_FALSE(parse_json(base_doc(), lim).threw);
    // Huge radii blow the extent (finite, > 0, but absurd).
    json d = base_doc();
    node(d, 0)["base_radius"] = 1e300;
    EXPECT_INVALID_LIMIT(d, "/mesh/voxel_size");
}

TEST(SpecLimits, EstimatedVoxels) {
    json d = base_doc();
    auto s = spec::parse(d);
    double est = spec::estimate_voxels(s.internodes, 0.02);
    spec::Limits lim;
    lim.max_estimated_voxels = est * 0.99;
    Outcome o = parse_json(d, lim);
    EXPECT_LIMIT(o, "/mesh/voxel_size");
    EXPECT_NE(o.detail.find("estimated"), std::string::npos) << o.detail;
    EXPECT_NE(o.detail.find("limit"), std::string::npos) << o.detail;
    lim.max_estimated_voxels = est * 1.01;
    EXPECT_FALSE(parse_json(d, lim).threw);
    // Default limit: a tiny voxel.
    d["mesh"]["voxel_size"] = 1e-5;
    EXPECT_INVALID_LIMIT(d, "/mesh/voxel_size");
    d["mesh"]["voxel_size"] = 1e-300;  // h^2 underflows: estimate is inf, still rejected
    EXPECT_INVALID_LIMIT(d, "/mesh/voxel_size");
}

TEST(SpecLimits, EstimateFormula) {
    std::vector<spec::Internode> v(2);
    v[0].start = {0, 0, 0};
    v[0].end = {0, 0, 2};
    v[0].base_radius = 0.5;
    v[0].tip_radius = 0.25;
    v[1].start = {0, 0, 1};
    v[1].end = {3, 4, 1};  // length 5
    v[1].base_radius = 0.1;
    v[1].tip_radius = 0.1;
    const double pi = 3.14159265358979323846, h = 0.1;
    double want = (pi * 0.75 * 2 + pi * (0.25 + 0.0625) + pi * 0.2 * 5 + pi * 0.02) / (h * h) * 8;
    EXPECT_NEAR(spec::estimate_voxels(v, h), want, want * 1e-12);
}

// ---------------------------------------------------------------- big inputs

namespace {
json chain(size_t n) {
    json a = json::array();
    for (size_t i = 0; i < n; ++i) {
        double z = double(i);
        a.push_back({{"id", int64_t(i)},
                     {"parent", i == 0 ? json(nullptr) : json(int64_t(i) - 1)},
                     {"start", {0, 0, z}},
                     {"end", {0, 0, z + 1}},
                     {"base_radius", 0.1},
                     {"tip_radius", 0.1}});
    }
    return {{"skeleton", {{"internodes", a}}}, {"mesh", {{"voxel_size", 0.1}}}};
}
}  // namespace

TEST(SpecBig, Chain200kParses) {
    json d = chain(200000);
    std::string text = d.dump();
    auto s = spec::parse_text(text);
    EXPECT_EQ(s.internodes.size(), 200000u);
    // Reversed order (deepest first) too.
    std::reverse(d["skeleton"]["internodes"].begin(), d["skeleton"]["internodes"].end());
    EXPECT_EQ(spec::parse(d).internodes.front().id, 199999);
}

TEST(SpecBig, CycleInLongChain) {
    json d = chain(200000);
    auto& a = d["skeleton"]["internodes"];
    a[100]["parent"] = 150000;  // 100 .. 150000 form a cycle; 0 .. 99 still hang from the root
    Outcome o = parse_json(d);
    EXPECT_PROBLEM(o, 422, "/skeleton/internodes/100/parent");
    EXPECT_NE(o.detail.find("cycle"), std::string::npos);
    // Every node in one ring, one root elsewhere: 1 -> N-1 -> ... -> 1.
    json e = chain(200000);
    e["skeleton"]["internodes"][1]["parent"] = 199999;
    EXPECT_PROBLEM(parse_json(e), 422, "/skeleton/internodes/1/parent");
}

TEST(SpecBig, OverLimitDefault) {
    json d = chain(2);
    auto& a = d["skeleton"]["internodes"];
    for (size_t i = 0; i < 200000; ++i) a.push_back(nullptr);
    EXPECT_LIMIT(parse_json(d), "/skeleton/internodes");
}

TEST(SpecBig, DeepNestingDoesNotOverflowTheStack) {
    const size_t depth = 1000000;
    json base = base_doc();
    base.erase("model");
    std::string rest = base.dump().substr(1);  // after the opening brace
    std::string text = "{\"model\": ";
    text.append(depth, '[');
    text.append(depth, ']');
    text += "," + rest;
    // parse_text bounds the nesting (kMaxTextDepth): 422 at the container one level too
    // deep, however deep the document goes.
    std::string too_deep = "/model", unclosed_ptr;
    for (size_t i = 1; i < spec::kMaxTextDepth; ++i) too_deep += "/0";
    for (size_t i = 0; i < spec::kMaxTextDepth; ++i) unclosed_ptr += "/0";
    EXPECT_PROBLEM_T(parse_str(text), 422, "invalid-request", too_deep);
    std::string unclosed(depth, '[');
    EXPECT_PROBLEM_T(parse_str(unclosed), 422, "invalid-request", unclosed_ptr);
    // The DOM itself is built without recursion at any depth: the dumped document's own
    // check (parse of a DOM) rejects the array at /model.
    EXPECT_PROBLEM(run([&] { (void)spec::parse(spec::parse_document(text)); }), 422, "/model");
    EXPECT_PROBLEM(run([&] { (void)spec::parse_document(unclosed); }), 400, "");
    // A species document is copied and merged recursively: bounded before that (50,000
    // nested arrays under "model" overflowed the stack; regression input of fuzz_spec).
    const std::string species = "{\"species\": \"douglas-fir\", \"model\": " + std::string(50000, '[') +
                                std::string(50000, ']') + "}";
    EXPECT_PROBLEM_T(parse_str(species), 422, "invalid-request", too_deep);
    // 1e999 deep inside: the pointer still names it.
    std::string t2 = "{\"model\": [[[{\"a\": [0, 1e999]}]]]," + rest;
    EXPECT_PROBLEM(parse_str(t2), 422, "/model/0/0/0/a/1");
}

// ---------------------------------------------------------------- schema agreement

TEST(SpecSchema, IsValidJsonWithIdentity) {
    json schema = json::parse(read_file(kSource / "proto/spec-v1.schema.json"));
    EXPECT_EQ(schema.at("$schema"), "https://json-schema.org/draft/2020-12/schema");
    EXPECT_EQ(schema.at("$id"), "https://cambium.dev/proto/spec-v1.schema.json");
    EXPECT_TRUE(schema.contains("title"));
    EXPECT_TRUE(schema.contains("description"));
}

namespace {
const json& schema_object_at(const json& schema, const std::string& pattern) {
    const json* s = &schema;
    if (pattern.empty()) return *s;
    std::string p = pattern;
    size_t pos = 1;
    while (pos <= p.size()) {
        size_t next = p.find('/', pos);
        std::string tok = p.substr(pos, next == std::string::npos ? std::string::npos : next - pos);
        if (tok == "*" && !s->contains("items") && s->contains("oneOf"))  // "lod": "auto" or the levels
            for (const json& alt : s->at("oneOf"))
                if (alt.contains("items")) s = &alt;
        if (tok == "*") s = &s->at("items");
        else s = &s->at("properties").at(tok);
        if (next == std::string::npos) break;
        pos = next + 1;
    }
    return *s;
}

void check_properties_documented(const json& s, const std::string& where) {
    if (s.contains("properties")) {
        EXPECT_EQ(s.value("additionalProperties", true), false) << where;
        for (const auto& [k, v] : s.at("properties").items()) {
            EXPECT_TRUE(v.contains("description")) << where << "/" << k;
            check_properties_documented(v, where + "/" + k);
        }
    }
    if (s.contains("items")) check_properties_documented(s.at("items"), where + "/*");
    if (s.contains("oneOf"))
        for (const json& alt : s.at("oneOf")) check_properties_documented(alt, where);
}
}  // namespace

TEST(SpecSchema, PropertiesMatchParser) {
    json schema = json::parse(read_file(kSource / "proto/spec-v1.schema.json"));
    for (const auto& of : spec::accepted_fields()) {
        SCOPED_TRACE("object " + of.pointer);
        const json& obj = schema_object_at(schema, of.pointer);
        // an object, or ("impostor") a boolean or an object
        EXPECT_TRUE(obj.at("type") == "object" || obj.at("type") == json::array({"boolean", "object"})) << obj.at("type");
        EXPECT_EQ(obj.at("additionalProperties"), false);
        std::set<std::string> in_schema;
        for (const auto& [k, v] : obj.at("properties").items()) in_schema.insert(k);
        std::set<std::string> in_parser(of.fields.begin(), of.fields.end());
        EXPECT_EQ(in_schema, in_parser);
    }
    // And the parser really accepts exactly those top-level keys.
    std::set<std::string> top;
    for (const auto& [k, v] : schema.at("properties").items()) top.insert(k);
    EXPECT_EQ(top, (std::set<std::string>{"version", "format", "compression", "species", "seed", "skeleton", "lsystem",
                                          "model", "mesh", "draco", "volume", "flow", "lod", "preview", "thumbnail",
                                          "bark", "foliage", "material", "impostor"}));
    json full = json::parse(read_file(kSource / "proto/examples/full-options.json"));
    std::set<std::string> full_keys;
    for (const auto& [k, v] : full.items()) full_keys.insert(k);
    full_keys.insert("lsystem");  // the alternative to skeleton: proto/examples/lsystem.json
    full_keys.insert("species");  // presets: proto/examples/species.json
    full_keys.insert("seed");
    full_keys.insert("lod");  // levels of detail, no default: proto/examples/lod.json
    full_keys.insert("preview");  // previews: proto/examples/preview.json
    full_keys.insert("thumbnail");
    full_keys.insert("bark");  // geometric bark: proto/examples/bark.json
    full_keys.insert("foliage");  // leaves: proto/examples/foliage.json
    full_keys.insert("material");  // bark maps: proto/examples/bark-material.json
    full_keys.insert("impostor");  // octahedral impostors: proto/examples/impostor.json
    EXPECT_EQ(full_keys, top);
    EXPECT_FALSE(parse_json(full).threw);
}

TEST(SpecSchema, EveryPropertyDocumentedAndClosed) {
    json schema = json::parse(read_file(kSource / "proto/spec-v1.schema.json"));
    check_properties_documented(schema, "");
}

TEST(SpecSchema, DefaultsMatchStructs) {
    json schema = json::parse(read_file(kSource / "proto/spec-v1.schema.json"));
    const json& p = schema.at("properties");
    spec::Model m;
    spec::Mesh me;
    spec::Draco d;
    EXPECT_EQ(p["model"]["properties"]["type"]["default"], spec::model_type_name(m.type));
    EXPECT_EQ(p["model"]["properties"]["bulge_reduction"]["default"], m.bulge_reduction);
    EXPECT_EQ(p["model"]["properties"]["bulge_factor"]["default"].get<double>(), m.bulge_factor);
    EXPECT_EQ(p["model"]["properties"]["junction"]["default"], spec::junction_name(m.junction));
    EXPECT_EQ(p["model"]["properties"]["radius_blend"]["default"], spec::radius_blend_name(m.radius_blend));
    EXPECT_EQ(p["model"]["properties"]["swelling"]["default"], m.swelling);
    EXPECT_EQ(p["model"]["properties"]["swelling_extent"]["default"].get<double>(), m.swelling_extent);
    EXPECT_EQ(p["model"]["properties"]["division"]["default"], spec::division_name(m.division));
    EXPECT_EQ(p["model"]["properties"]["reaction_wood"]["default"].get<double>(), m.reaction_wood);
    EXPECT_FALSE(m.reaction_wood_auto);
    EXPECT_EQ(p["mesh"]["properties"]["voxel_size"]["default"].get<double>(), me.voxel_size);
    EXPECT_EQ(p["draco"]["properties"]["position_bits"]["default"], d.position_bits);
    EXPECT_EQ(p["draco"]["properties"]["normal_bits"]["default"], d.normal_bits);
    EXPECT_EQ(p["draco"]["properties"]["texcoord_bits"]["default"], d.texcoord_bits);
    EXPECT_EQ(p["draco"]["properties"]["encode_speed"]["default"], d.encode_speed);
    EXPECT_EQ(p["draco"]["properties"]["decode_speed"]["default"], d.decode_speed);
    spec::Limits lim;
    EXPECT_EQ(p["skeleton"]["properties"]["internodes"]["maxItems"].get<size_t>(), lim.max_internodes);
}

// The shared JSON reader: unbounded for specs, bounded for request bodies.
TEST(ParseDocument, DepthBoundNamesTheContainer) {
    const std::string deep = "{\"a\": [[[1]]]}";
    EXPECT_NO_THROW(cambium::spec::parse_document(deep));
    EXPECT_NO_THROW(cambium::spec::parse_document(deep, 4));
    try {
        cambium::spec::parse_document(deep, 3);
        FAIL() << "expected a Problem";
    } catch (const cambium::Problem& p) {
        EXPECT_EQ(p.status, 422);
        EXPECT_EQ(p.type, "invalid-request");
        EXPECT_EQ(p.pointer, "/a/0/0");  // the container that goes one level too deep
    }
    try {
        cambium::spec::parse_document("{\"k\": 1, \"k\": 2}", 8);
        FAIL() << "expected a Problem";
    } catch (const cambium::Problem& p) {
        EXPECT_EQ(p.status, 422);
        EXPECT_EQ(p.pointer, "/k");
    }
}

// ---------------------------------------------------------------- cone-blend model options

TEST(SpecModel, ConeBlendOptionsParse) {
    json doc = json::parse(read_file(kSource / "proto/examples/cone-blend.json"));
    auto s = spec::parse(doc);
    EXPECT_EQ(s.model.type, spec::ModelType::cone_blend);
    EXPECT_EQ(s.model.radius_blend, spec::RadiusBlend::linear);
    EXPECT_TRUE(s.model.swelling);
    EXPECT_EQ(s.model.swelling_extent, 1.5);
    EXPECT_EQ(s.model.division, spec::Division::gymnosperm);
    EXPECT_TRUE(s.model.reaction_wood_auto);
    doc["model"] = {{"type", "cone-blend"}, {"reaction_wood", 0.05}, {"radius_blend", "spatial"}, {"swelling", false}};
    s = spec::parse(doc);
    EXPECT_FALSE(s.model.reaction_wood_auto);
    EXPECT_EQ(s.model.reaction_wood, 0.05);
    EXPECT_EQ(s.model.radius_blend, spec::RadiusBlend::spatial);
    EXPECT_FALSE(s.model.swelling);
}

TEST(SpecModel, ConeBlendOptionsRejectedWithPointers) {
    json doc = json::parse(read_file(kSource / "proto/examples/cone-blend.json"));
    auto with = [&](json model) {
        json d = doc;
        d["model"] = std::move(model);
        return parse_json(d);
    };
    EXPECT_PROBLEM(with({{"type", "cone-blend"}, {"radius_blend", "cubic"}}), 422, "/model/radius_blend");
    EXPECT_PROBLEM(with({{"type", "cone-blend"}, {"swelling", 1}}), 422, "/model/swelling");
    EXPECT_PROBLEM(with({{"type", "cone-blend"}, {"swelling_extent", 0.1}}), 422, "/model/swelling_extent");
    EXPECT_PROBLEM(with({{"type", "cone-blend"}, {"swelling_extent", 9}}), 422, "/model/swelling_extent");
    EXPECT_PROBLEM(with({{"type", "cone-blend"}, {"division", "fern"}}), 422, "/model/division");
    EXPECT_PROBLEM(with({{"type", "cone-blend"}, {"reaction_wood", -0.1}}), 422, "/model/reaction_wood");
    EXPECT_PROBLEM(with({{"type", "cone-blend"}, {"reaction_wood", "some"}}), 422, "/model/reaction_wood");
    EXPECT_PROBLEM(with({{"type", "cone-blend"}, {"reaction_wood", true}}), 422, "/model/reaction_wood");
    EXPECT_PROBLEM(with({{"type", "cone-blend"}, {"bulge_factor", 1.0}}), 422, "/model/bulge_factor");
    EXPECT_PROBLEM(with({{"type", "blobtree"}, {"division", "gymnosperm"}}), 422, "/model/division");
    EXPECT_PROBLEM(with({{"swelling", true}}), 422, "/model/swelling");  // default type is blobtree
    EXPECT_PROBLEM(with({{"type", "cone"}}), 422, "/model/type");
}

// ---------------------------------------------------------------- BlobTree options

TEST(SpecOrgans, InternodeOptionsParse) {
    json doc = json::parse(read_file(kSource / "proto/examples/two-branch.json"));
    auto& in = doc["skeleton"]["internodes"];
    in[1]["pruned"] = {{"at", 0.5}, {"influence", 0.05}};
    in[0]["junction"] = "ridge";
    in[0]["bend"] = 12;
    doc["model"] = {{"type", "blobtree"}, {"junction", "ridge"}, {"pcm_width", 0.3}, {"pcm_bulge", 4}, {"collar_bulge", 2},
                    {"bend", 20}};
    auto s = spec::parse(doc);
    EXPECT_EQ(s.internodes[1].organ.pruned_at, 0.5);
    EXPECT_EQ(s.internodes[1].organ.pruned_influence, 0.05);
    EXPECT_EQ(s.internodes[1].organ.pruned_callus, 0.0);  // a fresh cut unless "callus" says
    EXPECT_EQ(s.internodes[0].organ.junction, std::optional<spec::Junction>(spec::Junction::ridge));
    EXPECT_EQ(s.internodes[0].organ.bend, 12);
    EXPECT_EQ(s.model.pcm_width, 0.3);
    EXPECT_EQ(s.model.collar_bulge, 2);
    in[1].erase("pruned");
    in[1]["scar"] = {{"length", 0.5}, {"influence", 3}, {"depth", 0.4}};
    s = spec::parse(doc);
    EXPECT_TRUE(s.internodes[1].organ.scar);
    EXPECT_EQ(s.internodes[1].organ.scar_influence, 3);
    in[1]["scar"] = true;
    EXPECT_TRUE(spec::parse(doc).internodes[1].organ.scar);
}

TEST(SpecOrgans, InternodeOptionsRejectedWithPointers) {
    const json base = json::parse(read_file(kSource / "proto/examples/two-branch.json"));
    auto with = [&](const char* key, json v) {
        json d = base;
        d["skeleton"]["internodes"][1][key] = std::move(v);
        return parse_json(d);
    };
    EXPECT_PROBLEM(with("junction", "pcm"), 422, "/skeleton/internodes/1/junction");
    EXPECT_PROBLEM(with("pruned", 0), 422, "/skeleton/internodes/1/pruned");
    EXPECT_PROBLEM(with("pruned", 1.5), 422, "/skeleton/internodes/1/pruned");
    EXPECT_PROBLEM(with("pruned", json{{"at", 2}}), 422, "/skeleton/internodes/1/pruned/at");
    EXPECT_PROBLEM(with("pruned", json{{"influence", 0.1}}), 422, "/skeleton/internodes/1/pruned/at");
    EXPECT_PROBLEM(with("pruned", json{{"at", 0.5}, {"influence", -1}}), 422, "/skeleton/internodes/1/pruned/influence");
    EXPECT_PROBLEM(with("pruned", json{{"at", 0.5}, {"callus", 1.5}}), 422, "/skeleton/internodes/1/pruned/callus");
    EXPECT_PROBLEM(with("pruned", json{{"at", 0.5}, {"callus", "yes"}}), 422, "/skeleton/internodes/1/pruned/callus");
    EXPECT_PROBLEM(with("pruned", json{{"at", 0.5}, {"depth", 1}}), 422, "/skeleton/internodes/1/pruned/depth");
    EXPECT_PROBLEM(with("scar", "yes"), 422, "/skeleton/internodes/1/scar");
    EXPECT_PROBLEM(with("scar", json{{"depth", 5}}), 422, "/skeleton/internodes/1/scar/depth");
    EXPECT_PROBLEM(with("bend", 50), 422, "/skeleton/internodes/1/bend");
    json both = base;
    both["skeleton"]["internodes"][1]["pruned"] = 0.5;
    both["skeleton"]["internodes"][1]["scar"] = true;
    EXPECT_PROBLEM(parse_json(both), 422, "/skeleton/internodes/1/scar");
    json cone = base;
    cone["model"] = {{"type", "cone-blend"}};
    cone["skeleton"]["internodes"][1]["bend"] = 10;
    EXPECT_PROBLEM(parse_json(cone), 422, "/skeleton/internodes/1/bend");
    json m = base;
    m["model"] = {{"pcm_width", 0.6}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/pcm_width");
    m["model"] = {{"pcm_bulge", 51}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/pcm_bulge");
    m["model"] = {{"type", "cone-blend"}, {"collar_bulge", 1}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/collar_bulge");
    m["model"] = {{"joint_union", 8.5}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/joint_union");
    m["model"] = {{"joint_union", -1}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/joint_union");
    m["model"] = {{"joint_union", "2"}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/joint_union");
    m["model"] = {{"type", "cone-blend"}, {"joint_union", 1}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/joint_union");
    m["model"] = {{"ridge_offsets", 1}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/ridge_offsets");
    m["model"] = {{"type", "cone-blend"}, {"ridge_offsets", false}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/ridge_offsets");
    m["model"] = {{"joint_union", 0}};
    EXPECT_EQ(spec::parse(m).model.joint_union, 0);
    // terminal buds
    m["model"] = {{"tips", "bud"}, {"bud_length", 5}, {"bud_width", 1.5}};
    const auto buds = spec::parse(m).model;
    EXPECT_TRUE(buds.tip_buds);
    EXPECT_EQ(buds.bud_length, 5);
    EXPECT_EQ(buds.bud_width, 1.5);
    m["model"] = {{"tips", "round"}};
    EXPECT_FALSE(spec::parse(m).model.tip_buds);
    m["model"] = {{"tips", "pointy"}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/tips");
    m["model"] = {{"tips", true}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/tips");
    m["model"] = {{"bud_length", 4}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/bud_length");
    m["model"] = {{"tips", "bud"}, {"bud_length", 13}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/bud_length");
    m["model"] = {{"tips", "bud"}, {"bud_width", 0.5}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/bud_width");
    m["model"] = {{"type", "cone-blend"}, {"tips", "bud"}};
    EXPECT_PROBLEM(parse_json(m), 422, "/model/tips");
}

// ---------------------------------------------------------------- L-system input

TEST(SpecLSystem, ExpandsIntoASkeleton) {
    json doc = json::parse(read_file(kSource / "proto/examples/lsystem.json"));
    auto s = spec::parse(doc);
    // F -> F[+F]F[-F]F, 2 iterations from F: 5^2 = 25 internodes
    EXPECT_EQ(s.internodes.size(), 25u);
    EXPECT_FALSE(s.internodes[0].parent.has_value());
    for (size_t i = 1; i < s.internodes.size(); ++i) EXPECT_TRUE(s.internodes[i].parent.has_value());
    // The same system written with an object production gives the same skeleton.
    json obj = doc;
    obj["lsystem"]["productions"] = {{{"predecessor", "F"}, {"successor", "F[+F]F[-F]F"}}};
    const auto s2 = spec::parse(obj);
    ASSERT_EQ(s2.internodes.size(), s.internodes.size());
    for (size_t i = 0; i < s.internodes.size(); ++i) EXPECT_EQ(s2.internodes[i].end, s.internodes[i].end);
}

TEST(SpecLSystem, ErrorsNameTheMember) {
    const json base = json::parse(read_file(kSource / "proto/examples/lsystem.json"));
    auto with = [&](const char* key, json v) {
        json d = base;
        d["lsystem"][key] = std::move(v);
        return parse_json(d);
    };
    EXPECT_PROBLEM(with("iterations", 65), 422, "/lsystem/iterations");
    EXPECT_PROBLEM_T(with("productions", json::array({"F -> F[+F"})), 422, "invalid-lsystem", "/lsystem/productions/0");
    EXPECT_PROBLEM_T(with("productions", json::array({"F -> F(1/0)"})), 422, "invalid-lsystem", "/lsystem/productions/0");
    EXPECT_PROBLEM_T(with("axiom", "F(x)"), 422, "invalid-lsystem", "/lsystem/axiom");
    EXPECT_PROBLEM(with("turtle", json{{"step", -1}}), 422, "/lsystem/turtle/step");
    EXPECT_PROBLEM(with("colour", 1), 422, "/lsystem/colour");
    // Growth past the limits stops with 422 before the string is built.
    json big = base;
    big["lsystem"]["productions"] = json::array({"F -> FF[+F][-F]"});
    big["lsystem"]["iterations"] = 30;
    EXPECT_PROBLEM_T(parse_json(big), 422, "limit-exceeded", "/lsystem/iterations");
    json both = base;
    both["skeleton"] = json::parse(read_file(kSource / "proto/examples/two-branch.json"))["skeleton"];
    EXPECT_PROBLEM(parse_json(both), 422, "/lsystem");
}

// "mesh": {"twigs": ...} (issue 24 part 1): "tubes" by default, "implicit", anything else a
// 422 naming /mesh/twigs.
TEST(SpecMesh, TwigsIsTubesOrImplicit) {
    json doc = json::parse(read_file(kSource / "proto/examples/two-branch.json"));
    EXPECT_EQ(spec::parse(doc).mesh.twigs, spec::Twigs::tubes);
    doc["mesh"]["twigs"] = "implicit";
    EXPECT_EQ(spec::parse(doc).mesh.twigs, spec::Twigs::implicit);
    doc["mesh"]["twigs"] = "tubes";
    EXPECT_EQ(spec::parse(doc).mesh.twigs, spec::Twigs::tubes);
    EXPECT_STREQ(spec::twigs_name(spec::Twigs::tubes), "tubes");
    EXPECT_STREQ(spec::twigs_name(spec::Twigs::implicit), "implicit");
    doc["mesh"]["twigs"] = "pipes";
    EXPECT_PROBLEM_T(parse_json(doc), 422, "invalid-spec", "/mesh/twigs");
    doc["mesh"]["twigs"] = true;
    EXPECT_PROBLEM_T(parse_json(doc), 422, "invalid-spec", "/mesh/twigs");
    doc["mesh"].erase("twigs");
    doc["mesh"]["twig"] = "tubes";
    EXPECT_PROBLEM_T(parse_json(doc), 422, "invalid-spec", "/mesh/twig");
    // a species request overrides it like any mesh member
    EXPECT_EQ(spec::parse({{"species", "paper-birch"}, {"mesh", {{"twigs", "implicit"}}}}).mesh.twigs,
              spec::Twigs::implicit);
}

// "flow": {"fallbacks"}: a boolean, true unless given (docs/flow.md, the flow by itself).
TEST(SpecFlow, FallbacksIsABooleanAtItsPointer) {
    json doc = json::parse(read_file(kSource / "proto/examples/two-branch.json"));
    EXPECT_TRUE(spec::parse(doc).flow.fallbacks);
    doc["flow"] = {{"fallbacks", false}};
    EXPECT_FALSE(spec::parse(doc).flow.fallbacks);
    doc["flow"] = {{"fallbacks", true}, {"trails", false}};
    EXPECT_TRUE(spec::parse(doc).flow.fallbacks);
    EXPECT_FALSE(spec::parse(doc).flow.trails);
    for (const json bad : {json(0), json("false"), json(nullptr), json::array({false})}) {
        doc["flow"] = {{"fallbacks", bad}};
        EXPECT_PROBLEM_T(parse_json(doc), 422, "invalid-spec", "/flow/fallbacks");
    }
    doc["flow"] = {{"fallback", false}};  // misspelt: unknown member, named
    EXPECT_PROBLEM_T(parse_json(doc), 422, "invalid-spec", "/flow/fallback");
    json schema = json::parse(read_file(kSource / "proto/spec-v1.schema.json"));
    EXPECT_EQ(schema["properties"]["flow"]["properties"]["fallbacks"]["default"], spec::Flow{}.fallbacks);
}

TEST(SpecMesh, MaxErrorAndMaxTrianglesAreValidatedAtTheirPointers) {
    json doc = json::parse(read_file(kSource / "proto/examples/two-branch.json"));
    auto with = [&](json mesh) {
        json d = doc;
        d["mesh"] = std::move(mesh);
        return d;
    };
    const spec::TreeSpec plain = spec::parse(doc);
    EXPECT_DOUBLE_EQ(plain.mesh.max_error, plain.mesh.voxel_size / 2);  // half a voxel unless asked
    EXPECT_EQ(spec::parse(with({{"max_error", 0}})).mesh.max_error, 0.0);  // the uniform mesh
    EXPECT_EQ(spec::parse(with({{"max_triangles", 100}})).mesh.max_error, 0.0);
    EXPECT_EQ(spec::parse(with({{"uv", "flow"}})).mesh.max_error, 0.0);  // flow uv needs the dense mesh
    EXPECT_EQ(plain.mesh.max_triangles, 0u);
    const spec::TreeSpec e = spec::parse(with({{"voxel_size", 0.02}, {"max_error", 0.01}}));
    EXPECT_DOUBLE_EQ(e.mesh.max_error, 0.01);
    const spec::TreeSpec n = spec::parse(with({{"max_triangles", 20000}}));
    EXPECT_EQ(n.mesh.max_triangles, 20000u);
    EXPECT_PROBLEM_T(parse_json(with({{"max_error", -0.1}})), 422, "invalid-spec", "/mesh/max_error");
    EXPECT_PROBLEM_T(parse_json(with({{"voxel_size", 0.01}, {"max_error", 0.65}})), 422, "invalid-spec", "/mesh/max_error");
    EXPECT_PROBLEM_T(parse_json(with({{"max_error", "fine"}})), 422, "invalid-spec", "/mesh/max_error");
    EXPECT_PROBLEM_T(parse_json(with({{"max_triangles", 3}})), 422, "invalid-spec", "/mesh/max_triangles");
    EXPECT_PROBLEM_T(parse_json(with({{"max_triangles", 1.5}})), 422, "invalid-spec", "/mesh/max_triangles");
    EXPECT_PROBLEM_T(parse_json(with({{"max_triangles", 1000}, {"max_error", 0.01}})), 422, "invalid-spec",
                     "/mesh/max_triangles");
}

// "lod": "auto" (issue 26 part 1): the engine picks the chain; any other string or a
// non-array is a 422 at /lod; with bark geometry as for an explicit chain.
TEST(SpecLod, AutoPicksTheChainAndOtherWordsAreRefused) {
    json doc = base_doc();
    doc["lod"] = "auto";
    const spec::TreeSpec s = spec::parse(doc);
    EXPECT_TRUE(s.lod_auto);
    EXPECT_TRUE(s.lod.empty());
    EXPECT_TRUE(s.wants_lod());
    EXPECT_FALSE(spec::parse(base_doc()).wants_lod());
    doc["lod"] = "fast";
    EXPECT_INVALID(doc, 422, "/lod");
    doc["lod"] = 3;
    EXPECT_INVALID(doc, 422, "/lod");
    doc["lod"] = "auto";
    doc["bark"] = {{"surface", "bark"}};
    EXPECT_INVALID(doc, 422, "/lod");
}

// ---------------------------------------------------------------- impostor (issue 26)

// "impostor": true takes the defaults, false none, an object its options; each bad value
// is refused with its pointer, and an atlas past 4096 px as a limit at the member that
// made it so.
TEST(SpecImpostor, DefaultsOptionsAndPointers) {
    json doc = json::parse(read_file(kSource / "proto/examples/two-branch.json"));
    EXPECT_FALSE(spec::parse(doc).impostor.enabled);
    doc["impostor"] = true;
    spec::Impostor d = spec::parse(doc).impostor;
    EXPECT_TRUE(d.enabled);
    EXPECT_EQ(d.views, 8);
    EXPECT_EQ(d.resolution, 128);
    doc["impostor"] = false;
    EXPECT_FALSE(spec::parse(doc).impostor.enabled);
    doc["impostor"] = {{"views", 16}, {"resolution", 256}};
    d = spec::parse(doc).impostor;
    EXPECT_TRUE(d.enabled);
    EXPECT_EQ(d.views, 16);
    EXPECT_EQ(d.resolution, 256);
    EXPECT_EQ(d.atlas(), 4096);
    doc["impostor"] = 3;
    EXPECT_INVALID(doc, 422, "/impostor");
    doc["impostor"] = {{"view", 8}};
    EXPECT_INVALID(doc, 422, "/impostor/view");
    doc["impostor"] = {{"views", 1}};
    EXPECT_INVALID(doc, 422, "/impostor/views");
    doc["impostor"] = {{"views", 33}};
    EXPECT_INVALID(doc, 422, "/impostor/views");
    doc["impostor"] = {{"views", 8.5}};
    EXPECT_INVALID(doc, 422, "/impostor/views");
    doc["impostor"] = {{"resolution", 100}};
    EXPECT_INVALID(doc, 422, "/impostor/resolution");
    doc["impostor"] = {{"resolution", 8}};
    EXPECT_INVALID(doc, 422, "/impostor/resolution");
    doc["impostor"] = {{"resolution", 1024}};
    EXPECT_INVALID(doc, 422, "/impostor/resolution");
    doc["impostor"] = {{"views", 32}, {"resolution", 256}};  // 8192 px
    EXPECT_INVALID_LIMIT(doc, "/impostor/resolution");
    doc["impostor"] = {{"views", 32}};  // 32 x 128 = 4096: allowed
    EXPECT_EQ(spec::parse(doc).impostor.atlas(), 4096);
    doc["impostor"] = {{"views", 32}, {"resolution", 128}};
    EXPECT_NO_THROW(spec::parse(doc));
    json big = json::parse(read_file(kSource / "proto/examples/two-branch.json"));
    big["impostor"] = {{"views", 32}, {"resolution", 512}};
    EXPECT_INVALID_LIMIT(big, "/impostor/resolution");
}

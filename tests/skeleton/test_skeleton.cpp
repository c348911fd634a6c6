// Skeleton: graph resolution, parent_t / continuation, bounds, canonical form and hash
// (stable under spelling and ordering, sensitive to geometry and graph).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>
#include <set>
#include <sstream>
#include <string>

#include "core/sha256.hpp"
#include "skeleton/skeleton.hpp"

using cambium::Skeleton;
using nlohmann::json;
namespace spec = cambium::spec;

namespace {

std::string read_file(const std::string& rel) {
    std::ifstream in(std::string(CAMBIUM_SOURCE_DIR) + "/" + rel, std::ios::binary);
    EXPECT_TRUE(in.good()) << rel;
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

Skeleton from_text(const std::string& text) { return Skeleton::from_spec(spec::parse_text(text)); }
Skeleton from_json(const json& doc) { return Skeleton::from_spec(spec::parse(doc)); }

const char* kTwoBranch = R"({"skeleton": {"internodes": [
  {"id": 0, "parent": null, "start": [0, 0, 0], "end": [0, 0, 3.8], "base_radius": 0.5, "tip_radius": 0.3},
  {"id": 1, "parent": 0, "start": [0, 0, 1.9], "end": [2, 0, 1.9], "base_radius": 0.2, "tip_radius": 0.1}]},
  "model": {"type": "blobtree"}, "mesh": {"voxel_size": 0.02}})";

}  // namespace

TEST(Sha256, KnownAnswers) {
    EXPECT_EQ(cambium::sha256_hex("", 0), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
    EXPECT_EQ(cambium::sha256_hex("abc", 3), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

TEST(Skeleton, TwoBranchGraph) {
    Skeleton s = from_text(kTwoBranch);
    ASSERT_EQ(s.size(), 2u);
    EXPECT_EQ(s.root(), 0u);
    const auto& n = s.internodes();
    EXPECT_EQ(n[0].parent, -1);
    EXPECT_EQ(n[1].parent, 0);
    EXPECT_EQ(n[0].children, (std::vector<uint32_t>{1}));
    EXPECT_TRUE(n[1].children.empty());
    EXPECT_DOUBLE_EQ(n[1].parent_t, 0.5);
    EXPECT_FALSE(n[1].continuation);
    EXPECT_DOUBLE_EQ(n[0].length(), 3.8);
    EXPECT_DOUBLE_EQ(n[1].length(), 2.0);
    EXPECT_EQ(s.lo(), (std::array<double, 3>{-0.5, -0.5, -0.5}));
    EXPECT_DOUBLE_EQ(s.hi()[0], 2.1);
    EXPECT_DOUBLE_EQ(s.hi()[1], 0.5);
    EXPECT_DOUBLE_EQ(s.hi()[2], 4.1);
}

TEST(Skeleton, CanonicalForm) {
    Skeleton s = from_text(kTwoBranch);
    EXPECT_EQ(s.canonical(),
              "cambium-skeleton-v1\n"
              "0 - 0 0 0 0 0 3.7999999999999998 0.5 0.29999999999999999\n"
              "1 0 0 0 1.8999999999999999 2 0 1.8999999999999999 0.20000000000000001 0.10000000000000001\n");
    EXPECT_EQ(s.hash(), cambium::sha256_hex(s.canonical().data(), s.canonical().size()));
    EXPECT_EQ(s.hash().size(), 64u);
}

TEST(Skeleton, SortedByIdWithIndices) {
    // Ids out of order and sparse; the root is last in the request.
    Skeleton s = from_text(R"({"skeleton": {"internodes": [
      {"id": 30, "parent": 10, "start": [0, 0, 2], "end": [0, 0, 3], "base_radius": 0.1, "tip_radius": 0.1},
      {"id": -5, "parent": 10, "start": [0, 0, 1], "end": [1, 0, 1], "base_radius": 0.1, "tip_radius": 0.1},
      {"id": 20, "parent": 10, "start": [0, 0, 2], "end": [0, 1, 3], "base_radius": 0.1, "tip_radius": 0.1},
      {"id": 10, "parent": null, "start": [0, 0, 0], "end": [0, 0, 2], "base_radius": 0.2, "tip_radius": 0.15}]}})");
    const auto& n = s.internodes();
    ASSERT_EQ(n.size(), 4u);
    EXPECT_EQ(n[0].id, -5);
    EXPECT_EQ(n[1].id, 10);
    EXPECT_EQ(n[2].id, 20);
    EXPECT_EQ(n[3].id, 30);
    EXPECT_EQ(s.root(), 1u);
    EXPECT_EQ(n[1].children, (std::vector<uint32_t>{0, 2, 3}));
    for (uint32_t i : {0u, 2u, 3u}) EXPECT_EQ(n[i].parent, 1);
    EXPECT_DOUBLE_EQ(n[0].parent_t, 0.5);
    EXPECT_FALSE(n[0].continuation);
    EXPECT_TRUE(n[2].continuation);
    EXPECT_TRUE(n[3].continuation);
    EXPECT_EQ(n[2].parent_t, 1.0);
}

TEST(Skeleton, SaplingContinuations) {
    Skeleton s = from_text(read_file("proto/examples/sapling.json"));
    const auto& n = s.internodes();
    ASSERT_EQ(n.size(), 10u);
    // Trunk 0 -> 1 -> 2 of continuations; 4 continues 3 (its only child).
    for (int i : {1, 2, 4, 6, 8, 9}) {
        EXPECT_TRUE(n[i].continuation) << i;
        EXPECT_EQ(n[i].parent_t, 1.0) << i;
    }
    for (int i : {3, 5, 7}) {
        EXPECT_FALSE(n[i].continuation) << i;
        EXPECT_NEAR(n[i].parent_t, 0.5, 1e-12) << i;
    }
    EXPECT_EQ(n[0].children, (std::vector<uint32_t>{1, 3}));
    EXPECT_EQ(n[3].children, (std::vector<uint32_t>{4}));
    EXPECT_EQ(n[2].children, (std::vector<uint32_t>{7, 8, 9}));
}

TEST(Skeleton, ContinuationWithinTolerance) {
    // End of parent at (0,0,1); tolerance 1e-6*(1+2) + 1e-3*0.1 = 1.03e-4.
    auto make = [](double dx) {
        json d = json::parse(R"({"skeleton": {"internodes": [
          {"id": 0, "parent": null, "start": [0, 0, 0], "end": [0, 0, 1], "base_radius": 0.1, "tip_radius": 0.1},
          {"id": 1, "parent": 0, "start": [0, 0, 1], "end": [0, 0, 2], "base_radius": 0.1, "tip_radius": 0.1}]}})");
        d["skeleton"]["internodes"][1]["start"] = {dx, 0, 1 - 5e-5};
        return from_json(d);
    };
    EXPECT_TRUE(make(0).internodes()[1].continuation);
    EXPECT_EQ(make(0).internodes()[1].parent_t, 1.0);
    EXPECT_FALSE(make(1e-4).internodes()[1].continuation);  // |(1e-4, 0, -5e-5)| > 1.03e-4
}

// ---------------------------------------------------------------- hash invariance

TEST(SkeletonHash, KeyOrderWhitespaceAndSpelling) {
    const std::string a = kTwoBranch;
    const std::string b = R"(
    {
      "mesh" : { "voxel_size" : 0.02 },
      "skeleton" : {
        "internodes" : [
          { "tip_radius" : 1e-1, "base_radius" : 2e-1, "end" : [ 2.0, 0.0, 19e-1 ], "start" : [ 0e0, -0.0, 1.90 ],
            "parent" : 0.0, "id" : 1.0 },
          { "end" : [0, 0, 3.80], "start" : [0.0, 0, 0], "parent" : null, "id" : 0,
            "tip_radius" : 0.3000000000000000000001, "base_radius" : 5E-1 }
        ]
      }
    }
    )";
    Skeleton sa = from_text(a), sb = from_text(b);
    EXPECT_EQ(sa.canonical(), sb.canonical());
    EXPECT_EQ(sa.hash(), sb.hash());
}

TEST(SkeletonHash, OptionsDoNotMatter) {
    json d = json::parse(kTwoBranch);
    std::string h0 = from_json(d).hash();
    d["mesh"]["voxel_size"] = 0.05;
    d["model"]["bulge_factor"] = 2.0;
    d["draco"] = {{"position_bits", 16}};
    d["format"] = "drc";
    EXPECT_EQ(from_json(d).hash(), h0);
}

TEST(SkeletonHash, NegativeZero) {
    json d = json::parse(kTwoBranch);
    std::string h0 = from_json(d).hash();
    d["skeleton"]["internodes"][0]["start"] = {-0.0, -0.0, -0.0};
    EXPECT_EQ(from_json(d).hash(), h0);
}

TEST(SkeletonHash, ChangesWithGeometry) {
    json d = json::parse(kTwoBranch);
    const std::string h0 = from_json(d).hash();
    struct Edit {
        const char* what;
        int node;
        const char* field;
        int k;
    };
    for (Edit e : {Edit{"root end z", 0, "end", 2}, Edit{"branch end x", 1, "end", 0}, Edit{"branch end y", 1, "end", 1},
                   Edit{"root start z", 0, "start", 2}, Edit{"base radius", 0, "base_radius", -1},
                   Edit{"tip radius", 1, "tip_radius", -1}}) {
        SCOPED_TRACE(e.what);
        json c = d;
        json& v = e.k < 0 ? c["skeleton"]["internodes"][e.node][e.field]
                          : c["skeleton"]["internodes"][e.node][e.field][e.k];
        double x = v.get<double>();
        v = std::nextafter(x, 1e9);  // one ulp
        EXPECT_NE(from_json(c).hash(), h0);
    }
}

TEST(SkeletonHash, ChangesWithParentAndId) {
    // Node 2 starts at (0,0,1): the end of 0 and the start of 1; either can be its parent.
    json d = json::parse(R"({"skeleton": {"internodes": [
      {"id": 0, "parent": null, "start": [0, 0, 0], "end": [0, 0, 1], "base_radius": 0.1, "tip_radius": 0.1},
      {"id": 1, "parent": 0, "start": [0, 0, 1], "end": [0, 0, 2], "base_radius": 0.1, "tip_radius": 0.1},
      {"id": 2, "parent": 0, "start": [0, 0, 1], "end": [1, 0, 2], "base_radius": 0.05, "tip_radius": 0.05}]}})");
    const std::string h0 = from_json(d).hash();
    json c = d;
    c["skeleton"]["internodes"][2]["parent"] = 1;
    Skeleton s1 = from_json(c);
    EXPECT_NE(s1.hash(), h0);
    EXPECT_EQ(s1.internodes()[2].parent_t, 0.0);
    json e = d;
    e["skeleton"]["internodes"][2]["id"] = 3;
    EXPECT_NE(from_json(e).hash(), h0);
}

namespace {

// A random valid tree: unique random ids, each child starting at a random point of a
// random earlier internode.
json random_tree(std::mt19937_64& rng, size_t n) {
    std::uniform_real_distribution<double> u(-1.0, 1.0), t01(0.0, 1.0), rad(0.01, 0.2);
    std::uniform_int_distribution<int64_t> idd(std::numeric_limits<int64_t>::min(), std::numeric_limits<int64_t>::max());
    std::set<int64_t> used;
    json a = json::array();
    std::vector<std::array<double, 6>> seg;
    for (size_t i = 0; i < n; ++i) {
        int64_t id;
        do id = idd(rng);
        while (!used.insert(id).second);
        std::array<double, 3> s{}, e{};
        json parent = nullptr;
        if (i > 0) {
            size_t p = std::uniform_int_distribution<size_t>(0, i - 1)(rng);
            double t = t01(rng);
            if (t > 0.8) t = 1.0;
            for (int k = 0; k < 3; ++k) s[k] = seg[p][k] + t * (seg[p][3 + k] - seg[p][k]);
            parent = a[p]["id"];
        } else {
            s = {u(rng) * 10, u(rng) * 10, 0};
        }
        for (int k = 0; k < 3; ++k) e[k] = s[k] + u(rng);
        e[2] = s[2] + 0.5 + t01(rng);
        seg.push_back({s[0], s[1], s[2], e[0], e[1], e[2]});
        double rb = rad(rng), rt = rb * t01(rng) + 1e-3;
        a.push_back({{"id", id}, {"parent", parent}, {"start", s}, {"end", e}, {"base_radius", rb}, {"tip_radius", rt}});
    }
    return {{"skeleton", {{"internodes", a}}}, {"mesh", {{"voxel_size", 0.05}}}};
}

}  // namespace

TEST(SkeletonHash, RandomTreesShuffleInvariant) {
    std::random_device rd;
    const uint64_t base_seed = (uint64_t(rd()) << 32) ^ rd();
    for (int round = 0; round < 20; ++round) {
        const uint64_t seed = base_seed + round;
        SCOPED_TRACE("seed " + std::to_string(seed));
        std::mt19937_64 rng(seed);
        size_t n = 1 + rng() % 200;
        json d = random_tree(rng, n);
        Skeleton s0 = from_json(d);
        ASSERT_EQ(s0.size(), n);
        for (int shuffle = 0; shuffle < 3; ++shuffle) {
            json c = d;
            auto& arr = c["skeleton"]["internodes"];
            std::shuffle(arr.begin(), arr.end(), rng);
            Skeleton s1 = from_json(c);
            EXPECT_EQ(s1.hash(), s0.hash());
            EXPECT_EQ(s1.canonical(), s0.canonical());
            // Through text (nlohmann prints round-trip doubles) too.
            EXPECT_EQ(from_text(c.dump(shuffle)).hash(), s0.hash());
        }
        // Graph consistency.
        const auto& nodes = s0.internodes();
        size_t roots = 0;
        for (size_t i = 0; i < nodes.size(); ++i) {
            if (i > 0) {
                EXPECT_LT(nodes[i - 1].id, nodes[i].id);
            }
            if (nodes[i].parent < 0) {
                ++roots;
                EXPECT_EQ(s0.root(), i);
                continue;
            }
            const auto& ch = nodes[size_t(nodes[i].parent)].children;
            EXPECT_NE(std::find(ch.begin(), ch.end(), uint32_t(i)), ch.end());
            EXPECT_GE(nodes[i].parent_t, 0.0);
            EXPECT_LE(nodes[i].parent_t, 1.0);
        }
        EXPECT_EQ(roots, 1u);
        // A one-ulp change anywhere changes the hash.
        if (n > 1) {
            json c = d;
            size_t i = 1 + rng() % (n - 1);
            json& v = c["skeleton"]["internodes"][i]["end"][rng() % 3];
            v = std::nextafter(v.get<double>(), 1e9);
            EXPECT_NE(from_json(c).hash(), s0.hash());
        }
    }
}

TEST(Skeleton, LongChain) {
    const size_t n = 200000;
    json a = json::array();
    for (size_t i = 0; i < n; ++i)
        a.push_back({{"id", int64_t(n - i)},  // ids descending along the chain
                     {"parent", i == 0 ? json(nullptr) : json(int64_t(n - i + 1))},
                     {"start", {0, 0, double(i)}},
                     {"end", {0, 0, double(i + 1)}},
                     {"base_radius", 0.1},
                     {"tip_radius", 0.1}});
    json d = {{"skeleton", {{"internodes", a}}}, {"mesh", {{"voxel_size", 0.1}}}};
    Skeleton s = from_json(d);
    EXPECT_EQ(s.size(), n);
    EXPECT_EQ(s.root(), n - 1);
    EXPECT_EQ(s.internodes()[0].children.size(), 0u);
    for (size_t i = 0; i + 1 < n; ++i) ASSERT_EQ(s.internodes()[i].parent, int32_t(i + 1));
    EXPECT_TRUE(s.internodes()[0].continuation);
    EXPECT_DOUBLE_EQ(s.hi()[2], double(n) + 0.1);
}

TEST(Skeleton, InternodeOptionsChangeTheHashOnlyWhenSet) {
    const std::string text = read_file("proto/examples/two-branch.json");
    nlohmann::json doc = nlohmann::json::parse(text);
    const Skeleton plain = from_text(text);
    doc["skeleton"]["internodes"][1]["pruned"] = 0.5;
    const Skeleton pruned = from_text(doc.dump());
    EXPECT_NE(plain.hash(), pruned.hash());
    doc["skeleton"]["internodes"][1]["pruned"] = 0.6;
    EXPECT_NE(from_text(doc.dump()).hash(), pruned.hash());
    doc["skeleton"]["internodes"][1].erase("pruned");
    EXPECT_EQ(from_text(doc.dump()).hash(), plain.hash());
    doc["skeleton"]["internodes"][1]["bend"] = 10;
    EXPECT_NE(from_text(doc.dump()).hash(), plain.hash());
}

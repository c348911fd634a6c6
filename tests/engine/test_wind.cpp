// Wind-ready data (issue 25 part 4, mesh/wind.hpp): the branch hierarchy and values along
// the skeleton, their continuity over a whole species tree's mesh (wood, blended junctions
// and twig tubes) as decoded from its .glb, the leaves' per-instance data, the codecs'
// round trips and the spec field.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdio>
#include <numeric>

#include "encode/encode.hpp"
#include "encode/instances.hpp"
#include "engine/engine.hpp"
#include "mesh/wind.hpp"
#include "skeleton/skeleton.hpp"
#include "core/problem.hpp"
#include "spec/spec.hpp"
#include "support/mesh_check.hpp"
#include <functional>

using namespace cambium;
using nlohmann::json;
using P3 = std::array<double, 3>;

namespace {

const Engine& engine() {
    static std::unique_ptr<Engine> e = Engine::create_default();
    return *e;
}

json node(int id, json parent, P3 a, P3 b, double rb, double rt) {
    return {{"id", id}, {"parent", parent}, {"start", a}, {"end", b}, {"base_radius", rb}, {"tip_radius", rt}};
}

// A trunk of two internodes; a limb leaving it half-way (level 1) and continuing; a branch
// of the limb (level 2) from the limb's first internode's end, beside its continuation; a
// twig on that branch (level 3).
Skeleton hierarchy() {
    const json nodes = json::array({
        node(0, nullptr, {0, 0, 0}, {0, 0, 1}, 0.1, 0.08),
        node(1, 0, {0, 0, 1}, {0, 0, 2}, 0.08, 0.06),
        node(2, 0, {0, 0, 0.5}, {0.6, 0, 0.9}, 0.04, 0.035),   // limb, at the trunk's middle
        node(3, 2, {0.6, 0, 0.9}, {1.2, 0, 1.2}, 0.035, 0.03),  // its continuation
        node(4, 2, {0.6, 0, 0.9}, {0.7, 0.5, 1.0}, 0.02, 0.015),  // a fork off the continuation's line
        node(5, 4, {0.7, 0.5, 1.0}, {0.75, 0.9, 1.05}, 0.015, 0.01),
        node(6, 5, {0.73, 0.74, 1.03}, {0.9, 0.8, 1.2}, 0.008, 0.006),  // a lateral of it
    });
    return Skeleton::from_spec(spec::parse({{"skeleton", {{"internodes", nodes}}}}));
}

std::complex<double> sway(const uint8_t* w) {  // the shader's two terms, as one complex number
    constexpr double kTau = 6.283185307179586;
    return std::polar(w[0] / 255.0, kTau * w[1] / 255.0) + std::polar(w[2] / 255.0, kTau * w[3] / 255.0);
}

}  // namespace

TEST(Wind, BranchLevelsPhasesAndFlexAlongTheSkeleton) {
    const Skeleton sk = hierarchy();
    const mesh::WindField w(sk);
    const auto& v = w.internodes();
    ASSERT_EQ(v.size(), 7u);
    const int level[7] = {0, 0, 1, 1, 2, 2, 3};
    for (size_t i = 0; i < 7; ++i) EXPECT_EQ(v[i].level, level[i]) << "internode " << i;
    // The trunk does not sway: no flex of either level.
    for (size_t i : {0u, 1u}) {
        EXPECT_EQ(v[i].flex1_start, 0);
        EXPECT_EQ(v[i].flex1_end, 0);
        EXPECT_EQ(v[i].flex2_end, 0);
    }
    // The limb: flex1 from 0 at the trunk, continuous into its continuation; no flex2.
    EXPECT_EQ(v[2].flex1_start, 0);
    EXPECT_GT(v[2].flex1_end, 0);
    EXPECT_FLOAT_EQ(v[3].flex1_start, v[2].flex1_end);
    EXPECT_EQ(v[3].flex2_end, 0);
    EXPECT_EQ(v[3].phase1, v[2].phase1);
    // The level-2 branch: the limb's phase1 and flex1 where it leaves, its own phase2 from 0.
    EXPECT_FLOAT_EQ(v[4].flex1_start, v[2].flex1_end);
    EXPECT_EQ(v[4].phase1, v[2].phase1);
    EXPECT_EQ(v[4].flex2_start, 0);
    EXPECT_NE(v[4].phase2, v[2].phase2);
    EXPECT_FLOAT_EQ(v[5].flex2_start, v[4].flex2_end);
    // The level-3 twig sways with its level-2 branch: the same phases, flex2 continuing from
    // where it leaves (60% along internode 5: the projection of its start on 5's axis).
    EXPECT_EQ(v[6].phase1, v[4].phase1);
    EXPECT_EQ(v[6].phase2, v[4].phase2);
    EXPECT_GT(v[6].flex2_start, v[5].flex2_start);
    EXPECT_LT(v[6].flex2_start, v[5].flex2_end);
    // The farthest tip has flex1 1 (normalized); the values at points agree with the table.
    float top1 = 0, top2 = 0;
    for (const auto& n : v) top1 = std::max(top1, n.flex1_end), top2 = std::max(top2, n.flex2_end);
    EXPECT_FLOAT_EQ(top1, 1.0f);
    EXPECT_FLOAT_EQ(top2, 1.0f);
    const std::array<float, 4> on_trunk = w.at({0.1f, 0, 0.2f});  // on the trunk's surface
    EXPECT_EQ(on_trunk[0], 0);
    EXPECT_EQ(on_trunk[2], 0);
    const std::array<float, 4> mid_limb = w.at({0.9f, 0.0f, 1.05f + 0.033f});  // above internode 3's axis
    EXPECT_NEAR(mid_limb[0], 0.5f * (v[3].flex1_start + v[3].flex1_end), 0.02);
    // Far from every internode: the nearest one's values (the limb's tip).
    const std::array<float, 4> far = w.at({5, 0, 3});
    EXPECT_NEAR(far[0], v[3].flex1_end, 1e-6);
}

// A species tree's .glb with "wind": the _WIND of every wood vertex, decoded, sways
// continuously: across every edge of the mesh (blended junctions included) and from every
// twig tube's base into the wood it enters (the tubes are components of their own), the
// shader's sway term changes by at most a bound proportional to the distance.
TEST(Wind, ContinuousOverAWholeTreeAndIntoItsTubes) {
    for (const char* species : {"paper-birch", "white-oak"}) {
        SCOPED_TRACE(species);
        const json doc = {{"species", species}, {"seed", 1}, {"mesh", {{"wind", true}}}, {"foliage", {{"enabled", false}}}};
        const RunResult r = engine().run_text(doc.dump(), {});
        const TriMesh m = encode::decode_glb(r.bytes);
        ASSERT_EQ(m.wind.size(), 4 * m.vertex_count());
        const test::MeshReport check = test::check_mesh(m);
        EXPECT_TRUE(test::is_valid_solids(check)) << check.summary();
        // The bound: flex grows by 1 over the tree's longest arc; 4x that per metre, and two
        // steps of the bytes.
        const Skeleton sk = Skeleton::from_spec(spec::parse(doc));
        const mesh::WindField w(sk);
        double rate = 0;
        for (size_t i = 0; i < sk.size(); ++i) {
            const double len = std::max(sk.internodes()[i].length(), 1e-9);
            rate = std::max({rate, (w.internodes()[i].flex1_end - w.internodes()[i].flex1_start) / len,
                             (w.internodes()[i].flex2_end - w.internodes()[i].flex2_start) / len});
        }
        const double k = 4 * 2 * rate, slack = 4.0 / 255;
        auto p = [&](uint32_t v) { return P3{m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]}; };
        auto dist = [](const P3& a, const P3& b) {
            return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]));
        };
        // Where two internodes that are not neighbours in the skeleton (parent, child or
        // sibling) both reach a point, branches cross and the blend makes them one surface:
        // the data changes over the crossing's width, which the bound does not hold for.
        auto reaching = [&](const P3& q) {
            std::vector<uint32_t> out;
            for (uint32_t i = 0; i < sk.size(); ++i) {
                const Internode& n = sk.internodes()[i];
                double ab[3], aq[3], t = 0, l2 = 0;
                for (int c = 0; c < 3; ++c) ab[c] = n.end[c] - n.start[c], aq[c] = q[c] - n.start[c];
                for (int c = 0; c < 3; ++c) t += ab[c] * aq[c], l2 += ab[c] * ab[c];
                t = std::clamp(t / std::max(l2, 1e-300), 0.0, 1.0);
                double d2 = 0;
                for (int c = 0; c < 3; ++c) d2 += (aq[c] - t * ab[c]) * (aq[c] - t * ab[c]);
                const double r = n.base_radius + t * (n.tip_radius - n.base_radius);
                if (std::sqrt(d2) < 4 * r) out.push_back(i);
            }
            return out;
        };
        auto neighbours = [&](uint32_t i, uint32_t j) {
            const Internode &a = sk.internodes()[i], &b = sk.internodes()[j];
            return i == j || a.parent == int32_t(j) || b.parent == int32_t(i) || (a.parent >= 0 && a.parent == b.parent);
        };
        auto crossing = [&](const P3& a, const P3& b) {
            std::vector<uint32_t> near = reaching(a), nb = reaching(b);
            near.insert(near.end(), nb.begin(), nb.end());
            for (uint32_t i : near)
                for (uint32_t j : near)
                    if (!neighbours(i, j)) return true;
            return false;
        };
        double worst = 0;
        size_t over = 0, crossings = 0;
        std::vector<uint32_t> comp(m.vertex_count());
        std::iota(comp.begin(), comp.end(), 0u);
        std::function<uint32_t(uint32_t)> find = [&](uint32_t x) { return comp[x] == x ? x : comp[x] = find(comp[x]); };
        for (size_t t = 0; t < m.triangle_count(); ++t)
            for (int e = 0; e < 3; ++e) {
                const uint32_t a = m.indices[3 * t + e], b = m.indices[3 * t + (e + 1) % 3];
                comp[find(a)] = find(b);
                const double d = std::abs(sway(&m.wind[4 * a]) - sway(&m.wind[4 * b]));
                const double allowed = k * dist(p(a), p(b)) + slack;
                if (d > allowed && crossing(p(a), p(b))) {
                    ++crossings;
                    continue;
                }
                worst = std::max(worst, d / allowed);
                if (d > allowed && over < 4)
                    std::printf("  edge %.3f %.3f %.3f -> %.3f %.3f %.3f: wind %d %d %d %d -> %d %d %d %d\n", p(a)[0],
                                p(a)[1], p(a)[2], p(b)[0], p(b)[1], p(b)[2], m.wind[4 * a], m.wind[4 * a + 1],
                                m.wind[4 * a + 2], m.wind[4 * a + 3], m.wind[4 * b], m.wind[4 * b + 1],
                                m.wind[4 * b + 2], m.wind[4 * b + 3]);
                over += d > allowed;
            }
        // Tubes into the wood: each vertex of a small component against the nearest vertex
        // of another component within 1.5 voxels.
        std::vector<size_t> size(m.vertex_count(), 0);
        for (uint32_t v = 0; v < m.vertex_count(); ++v) ++size[find(v)];
        uint32_t wood = 0;
        for (uint32_t v = 0; v < m.vertex_count(); ++v)
            if (size[find(v)] > size[find(wood)]) wood = v;
        const uint32_t wood_root = find(wood);
        std::vector<uint32_t> wood_vertices;
        for (uint32_t v = 0; v < m.vertex_count(); ++v)
            if (find(v) == wood_root) wood_vertices.push_back(v);
        double worst_tube = 0;
        size_t pairs = 0;
        for (uint32_t v = 0; v < m.vertex_count(); ++v) {
            if (find(v) == wood_root) continue;
            double best = 1e9;
            uint32_t at = 0;
            for (uint32_t u : wood_vertices) {
                const double d = dist(p(v), p(u));
                if (d < best) best = d, at = u;
            }
            if (best > 1.5 * 0.015) continue;
            ++pairs;
            const double d = std::abs(sway(&m.wind[4 * v]) - sway(&m.wind[4 * at]));
            worst_tube = std::max(worst_tube, d / (k * best + slack));
        }
        std::printf("%s: %zu vertices, sway change at most %.2f of the bound over edges (%zu over; %zu edges past it "
                    "where branches cross), %.2f from %zu tube vertices to the wood beside them\n",
                    species, m.vertex_count(), worst, over, crossings, worst_tube, pairs);
        EXPECT_EQ(over, 0u);
        EXPECT_GT(pairs, 10u);
        EXPECT_LE(worst_tube, 1.0);
        // Trunk still, tips most: the base of the trunk has no flex; some vertex is near 1.
        uint8_t top = 0;
        for (size_t v = 0; v < m.vertex_count(); ++v) top = std::max(top, m.wind[4 * v]);
        EXPECT_GE(top, 230);
    }
}

// The leaves carry the wind data of the point where their petiole meets the twig; without
// "wind" the .glb has no _WIND at all, and the key differs.
TEST(Wind, LeafInstancesCarryTheirTwigsDataAndTheKeyTheFlag) {
    json doc = {{"species", "red-alder"}, {"seed", 1}, {"mesh", {{"wind", true}}}};
    const RunResult r = engine().run_text(doc.dump(), {});
    const mesh::WindField w(Skeleton::from_spec(spec::parse(doc)));
    size_t n = 0;
    int worst = 0;
    for (const encode::InstancedMesh& im : encode::decode_instances(r.bytes)) {
        ASSERT_EQ(im.wind.size(), im.instances.size());
        for (size_t i = 0; i < im.instances.size(); ++i, ++n) {
            const std::array<uint8_t, 4> want = w.bytes_at(im.instances[i].translation);
            for (int c = 0; c < 4; ++c) worst = std::max(worst, std::abs(int(want[size_t(c)]) - int(im.wind[i][size_t(c)])));
        }
    }
    std::printf("%zu leaves, their _WIND within %d of the field at their decoded petiole\n", n, worst);
    EXPECT_GT(n, 1000u);
    EXPECT_LE(worst, 2);  // the translation's 16-bit quantization moves the point by < 0.1 mm
    doc["mesh"]["wind"] = false;
    const RunResult plain = engine().run_text(doc.dump(), {});
    EXPECT_NE(plain.key, r.key);
    EXPECT_TRUE(encode::decode_glb(plain.bytes).wind.empty());
    for (const encode::InstancedMesh& im : encode::decode_instances(plain.bytes)) EXPECT_TRUE(im.wind.empty());
    EXPECT_LT(plain.bytes.size(), r.bytes.size());
    std::printf(".glb %zu bytes with wind, %zu without\n", r.bytes.size(), plain.bytes.size());
    // A .drc ignores it: the same key either way.
    doc["format"] = "drc";
    const std::string k0 = engine().key_for(spec::parse(doc), Format::drc).key;
    doc["mesh"]["wind"] = true;
    EXPECT_EQ(engine().key_for(spec::parse(doc), Format::drc).key, k0);
}

TEST(Wind, LevelsOfDetailAndMeshoptCarryIt) {
    const json doc = {{"species", "quaking-aspen"}, {"seed", 1}, {"compression", "meshopt"},
                      {"mesh", {{"wind", true}}}, {"lod", {{{"ratio", 0.25}}}}, {"foliage", {{"enabled", false}}}};
    const RunResult r = engine().run_text(doc.dump(), {});
    const TriMesh base = encode::decode_glb(r.bytes);
    EXPECT_EQ(base.wind.size(), 4 * base.vertex_count());
    ASSERT_EQ(r.mesh().lods.size(), 1u);
    const TriMesh lod = encode::decode_glb(r.mesh().lods[0].bytes);
    EXPECT_EQ(lod.wind.size(), 4 * lod.vertex_count());
    // The same function of position: a level's vertex has the base's data where they coincide.
    const mesh::WindField w(Skeleton::from_spec(spec::parse(doc)));
    int worst = 0;
    for (size_t v = 0; v < lod.vertex_count(); ++v) {
        const std::array<uint8_t, 4> want =
            w.bytes_at({lod.positions[3 * v], lod.positions[3 * v + 1], lod.positions[3 * v + 2]});
        for (int c = 0; c < 4; ++c) worst = std::max(worst, std::abs(int(want[size_t(c)]) - int(lod.wind[4 * v + size_t(c)])));
    }
    // The data was written at the vertices' float positions; decoded, they sit on the
    // meshopt grid (half a step: a quarter of a voxel over 4 at most, about 2 mm here),
    // across which the data changes by a few steps at a junction's blend.
    EXPECT_LE(worst, 4);
}

TEST(Wind, SpecFieldIsABoolean) {
    try {
        spec::parse(json{{"species", "paper-birch"}, {"mesh", {{"wind", "yes"}}}});
        FAIL() << "accepted a string";
    } catch (const Problem& e) {
        EXPECT_EQ(e.pointer, "/mesh/wind");
    }
    EXPECT_TRUE(spec::parse(json{{"species", "paper-birch"}, {"mesh", {{"wind", true}}}}).mesh.wind);
    EXPECT_FALSE(spec::parse(json{{"species", "paper-birch"}}).mesh.wind);
}

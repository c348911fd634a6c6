// Engine: the whole pipeline from spec text to bytes, decoded again.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "encode/encode.hpp"
#include "encode/instances.hpp"
#include "engine/engine.hpp"
#include "foliage/foliage.hpp"
#include "species/species.hpp"
#include "flow/flow_uv.hpp"
#include "mesh/distance.hpp"
#include "mesh/surface.hpp"
#include "support/mesh_check.hpp"
#include "support/png_decode.hpp"

using namespace cambium;

namespace {
const Engine& engine() {
    static auto e = Engine::create_default();
    return *e;
}
// A decoded mesh has quantized positions: Draco keeps the connectivity, but a triangle
// smaller than a quantization step can collapse to zero area. Topology must survive.
void expect_decoded_topology(const TriMesh& m) {
    const auto r = test::check_mesh(m);
    EXPECT_EQ(r.boundary_edges, 0u) << r.summary();
    EXPECT_EQ(r.nonmanifold_edges, 0u) << r.summary();
    EXPECT_EQ(r.nonmanifold_vertices, 0u) << r.summary();
    EXPECT_EQ(r.misoriented_edges, 0u) << r.summary();
    EXPECT_EQ(r.bad_indices + r.nonfinite_values + r.bad_normals, 0u) << r.summary();
    EXPECT_EQ(r.components, 1u) << r.summary();
    EXPECT_EQ(r.euler, 2) << r.summary();
    EXPECT_GT(r.volume, 0) << r.summary();
    EXPECT_LT(r.degenerate_triangles, r.triangles / 100) << r.summary();
}

std::string read_file(const std::string& rel) {
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/" + rel);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
}
}  // namespace

TEST(Engine, ExampleToGlbAndDrcRoundTrips) {
    const std::string text = read_file("proto/examples/two-branch.json");
    ASSERT_FALSE(text.empty());
    RunOptions glb;
    glb.format = Format::glb;
    auto r = engine().run_text(text, glb);
    EXPECT_VALID_TREE_MESH(r.mesh().geometry);
    ASSERT_GT(r.bytes.size(), 1000u);
    auto back = encode::decode_glb(r.bytes);
    EXPECT_EQ(back.triangle_count(), r.mesh().geometry.triangle_count());
    expect_decoded_topology(back);

    RunOptions drc;
    drc.format = Format::drc;
    auto r2 = engine().run_text(text, drc);
    auto back2 = encode::decode_drc(r2.bytes);
    EXPECT_EQ(back2.triangle_count(), r2.mesh().geometry.triangle_count());
    expect_decoded_topology(back2);
    EXPECT_EQ(r.skeleton_hash, r2.skeleton_hash);
    EXPECT_NE(r.key, r2.key);  // the format is part of the key
    EXPECT_THROW((void)r.volume(), std::logic_error);  // a mesh result has no volume output
    EXPECT_THROW((void)r2.preview(), std::logic_error);
    // bounds: the trunk is 3.8 tall with radius 0.5; the surface covers it
    EXPECT_NEAR(r.lo[2], -0.3, 0.05);
    EXPECT_NEAR(r.hi[2], 3.8 + 0.3, 0.05);
    EXPECT_NEAR(r.hi[0], 2.0 + 0.1, 0.05);
}

TEST(Engine, KeyIgnoresSpellingButNotParameters) {
    const std::string a = R"({"skeleton":{"internodes":[{"id":0,"parent":null,"start":[0,0,0],"end":[0,0,1],"base_radius":0.2,"tip_radius":0.1}]},"mesh":{"voxel_size":0.05}})";
    const std::string b = R"({ "mesh": {"voxel_size": 5e-2},
      "skeleton": {"internodes": [{"tip_radius": 1e-1, "base_radius": 0.20, "end": [0.0, 0, 1.0], "start": [0, 0, 0], "parent": null, "id": 0}]}})";
    const std::string c = R"({"skeleton":{"internodes":[{"id":0,"parent":null,"start":[0,0,0],"end":[0,0,1],"base_radius":0.2,"tip_radius":0.1}]},"mesh":{"voxel_size":0.04}})";
    auto ra = engine().run_text(a, {});
    auto rb = engine().run_text(b, {});
    auto rc = engine().run_text(c, {});
    EXPECT_EQ(ra.key, rb.key);
    EXPECT_EQ(ra.bytes, rb.bytes);  // deterministic output
    EXPECT_EQ(ra.skeleton_hash, rc.skeleton_hash);
    EXPECT_NE(ra.key, rc.key);
    EXPECT_VALID_TREE_MESH(ra.mesh().geometry);
    EXPECT_VALID_TREE_MESH(rc.mesh().geometry);
}

TEST(Engine, InvalidSpecIsAProblemWithAPointer) {
    const std::string bad = R"({"skeleton":{"internodes":[{"id":0,"parent":null,"start":[0,0,0],"end":[0,0,1],"base_radius":-1,"tip_radius":0.1}]}})";
    try {
        engine().run_text(bad, {});
        FAIL() << "expected a Problem";
    } catch (const Problem& p) {
        EXPECT_EQ(p.status, 422);
        EXPECT_EQ(p.pointer, "/skeleton/internodes/0/base_radius");
    }
}

// "mesh": {"uv": "flow"} (issue 7 item 4): texture coordinates from the particle flow's
// trails; "none" drops them; each is its own cache key.
TEST(Engine, FlowTextureCoordinates) {
    nlohmann::json doc = nlohmann::json::parse(read_file("proto/examples/two-branch.json"));
    const RunResult blend = engine().run_text(doc.dump(), {});
    doc["mesh"]["uv"] = "flow";
    const RunResult f = engine().run_text(doc.dump(), {});
    EXPECT_VALID_TREE_MESH(f.mesh().geometry);
    ASSERT_EQ(f.mesh().geometry.texcoords.size(), 2 * f.mesh().geometry.vertex_count());
    EXPECT_NE(f.key, blend.key);
    EXPECT_EQ(f.mesh().tips_reached, f.mesh().tips_total);
    std::printf("uv flow: %zu vertices, %.1f%% within max_link of a trail\n", f.mesh().geometry.vertex_count(), 100 * f.mesh().uv->coverage);
    EXPECT_GT(f.mesh().uv->coverage, 0.8);  // measured 86.5% (docs/flow.md)
    // v is the arc length of the flow: on the trunk it grows with the height
    double sz = 0, sv = 0, szz = 0, svv = 0, szv = 0;
    size_t n = 0;
    for (size_t i = 0; i < f.mesh().geometry.vertex_count(); ++i) {
        const float* p = f.mesh().geometry.positions.data() + 3 * i;
        if (p[2] < 0.3 || p[2] > 1.7 || p[0] * p[0] + p[1] * p[1] > 0.6 * 0.6) continue;
        const double z = p[2], v = f.mesh().geometry.texcoords[2 * i + 1];
        sz += z, sv += v, szz += z * z, svv += v * v, szv += z * v;
        ++n;
    }
    ASSERT_GT(n, 100u);
    const double cov = szv / n - sz / n * sv / n, corr = cov / std::sqrt((szz / n - sz * sz / n / n) * (svv / n - sv * sv / n / n));
    std::printf("uv flow: corr(z, v) on the trunk %.3f\n", corr);
    EXPECT_GT(corr, 0.95);
    // u is continuous across most edges (circularly); it jumps at each loop's seam and
    // where a relink closes a cut loop (measured 2.7% of edges; docs/flow.md)
    size_t edges = 0, jumps = 0;
    for (size_t t = 0; t < f.mesh().geometry.triangle_count(); ++t)
        for (int k = 0; k < 3; ++k) {
            const uint32_t a = f.mesh().geometry.indices[3 * t + k], b = f.mesh().geometry.indices[3 * t + (k + 1) % 3];
            double du = std::fabs(f.mesh().geometry.texcoords[2 * a] - f.mesh().geometry.texcoords[2 * b]);
            du = std::min(du, 1 - du);
            ++edges;
            jumps += du > 0.1;
        }
    std::printf("uv flow: %zu of %zu edges jump in u by > 0.1\n", jumps, edges);
    EXPECT_LT(double(jumps), 0.1 * double(edges));
    // distortion (u in world units: times the root ring's circumference)
    EXPECT_NEAR(f.mesh().uv->period, 2 * M_PI * 0.5, 0.1);
    const flow::UvDistortion ud = flow::uv_distortion(f.mesh().geometry, f.mesh().geometry.texcoords, f.mesh().uv->period);
    std::printf("uv flow: distortion over %zu of %zu triangles (%zu at seams, %zu degenerate, %zu folded): "
                "anisotropy median %.3f p90 %.3f, stretch median %.3f [p10 %.3f, p90 %.3f]\n",
                ud.measured, ud.triangles, ud.seams, ud.degenerate, ud.flipped, ud.anisotropy_median,
                ud.anisotropy_p90, ud.stretch_median, ud.stretch_p10, ud.stretch_p90);
    // The answer's uv figures are measured on the mesh before it is welded on its
    // quantization grid (encode::prepare_grid drops its zero-area triangles, ~1 %).
    EXPECT_NEAR(f.mesh().uv->anisotropy_median, ud.anisotropy_median, 0.01);
    EXPECT_GT(ud.measured, ud.triangles * 6 / 10);  // the rest: below the ring, caps, seams
    EXPECT_LT(ud.anisotropy_median, 1.4);           // measured 1.21
    EXPECT_LT(double(ud.flipped), 0.12 * double(ud.triangles));
    // on the trunk, between the ring and the junction, the map is nearly conformal
    TriMesh trunk = f.mesh().geometry;
    trunk.indices.clear();
    for (size_t t = 0; t < f.mesh().geometry.triangle_count(); ++t) {
        bool in = true;
        for (int k = 0; k < 3; ++k) {
            const float* p = f.mesh().geometry.positions.data() + 3 * f.mesh().geometry.indices[3 * t + k];
            in = in && p[2] >= 0.3 && p[2] <= 1.7 && p[0] * p[0] + p[1] * p[1] <= 0.6 * 0.6;
        }
        if (in) trunk.indices.insert(trunk.indices.end(), &f.mesh().geometry.indices[3 * t], &f.mesh().geometry.indices[3 * t] + 3);
    }
    const flow::UvDistortion td = flow::uv_distortion(trunk, f.mesh().geometry.texcoords, f.mesh().uv->period);
    std::printf("uv flow: trunk: %zu of %zu triangles measured, anisotropy median %.3f p90 %.3f, stretch median %.3f\n",
                td.measured, td.triangles, td.anisotropy_median, td.anisotropy_p90, td.stretch_median);
    EXPECT_GT(td.measured, td.triangles * 9 / 10);
    EXPECT_LT(td.anisotropy_median, 1.2);  // measured 1.081
    EXPECT_LT(td.anisotropy_p90, 1.4);     // measured 1.181
    EXPECT_NEAR(td.stretch_median, 1.0, 0.15);
    doc["mesh"]["uv"] = "none";
    const RunResult none = engine().run_text(doc.dump(), {});
    EXPECT_TRUE(none.mesh().geometry.texcoords.empty());
    EXPECT_NE(none.key, f.key);
}

// "lod" (issue 9 part 3): a chain of levels, each smaller than the last, each with its own
// key, all on one quantization grid (decoded positions are origin + q * step).
TEST(Engine, LevelsOfDetailShareOneGrid) {
    nlohmann::json doc = nlohmann::json::parse(read_file("proto/examples/two-branch.json"));
    doc["lod"] = {{{"ratio", 0.25}}, {{"voxel_size", 0.05}}, {{"voxel_size", 0.08}, {"error", 0.02}}};
    // The uniform base and levels (max_error 0): the default half-voxel base of these two
    // cylinders is already too coarse for a third level within 0.02 that halves the second.
    doc["mesh"]["max_error"] = 0;
    const RunResult r = engine().run_text(doc.dump(), {});
    ASSERT_EQ(r.mesh().lods.size(), 3u);
    EXPECT_VALID_TREE_MESH(r.mesh().geometry);
    size_t prev = r.mesh().geometry.triangle_count();
    std::printf("lod 0: %zu triangles, %zu bytes\n", prev, r.bytes.size());
    const double step = double(r.mesh().quantization_range) / double((uint64_t(1) << r.mesh().quantization_bits) - 1);
    std::vector<std::vector<uint8_t>> all{r.bytes};
    for (size_t i = 0; i < r.mesh().lods.size(); ++i) {
        const LodResult& l = r.mesh().lods[i];
        std::printf("lod %zu: %zu triangles, %zu bytes, deviation %.4f, %.0f ms\n", i + 1, l.triangles, l.bytes.size(),
                    l.deviation, l.ms);
        EXPECT_LT(l.triangles, prev);
        prev = l.triangles;
        EXPECT_EQ(l.key, lod_key(r.key, i + 1));
        EXPECT_NE(l.key, r.key);
        all.push_back(l.bytes);
    }
    EXPECT_LE(r.mesh().lods[2].deviation, 0.02);
    for (size_t i = 0; i < all.size(); ++i) {
        const TriMesh m = encode::decode_glb(all[i]);
        // welded on the shared grid: no decoded triangle collapses, and the level stays closed
        const test::MeshReport rep = test::check_mesh(m);
        EXPECT_EQ(rep.boundary_edges + rep.nonmanifold_edges + rep.misoriented_edges, 0u) << "level " << i;
        EXPECT_EQ(rep.degenerate_triangles, 0u) << "level " << i << ": " << rep.summary();
        EXPECT_EQ(m.triangle_count(), i ? r.mesh().lods[i - 1].triangles : r.mesh().geometry.triangle_count());
        size_t off = 0;
        for (size_t v = 0; v < m.vertex_count(); ++v)
            for (int k = 0; k < 3; ++k) {
                const double q = (double(m.positions[3 * v + k]) - double(r.mesh().quantization_origin[k])) / step;
                off += std::fabs(q - std::round(q)) > 1e-3;
            }
        EXPECT_EQ(off, 0u);
    }
    // the base of a chain is on the chain's grid: another key than the plain mesh's
    doc.erase("lod");
    EXPECT_NE(engine().run_text(doc.dump(), {}).key, r.key);
}

// Error levels of the base (issue 21 part 3): each after the first is simplified from the
// level before, and every one is measured against the base: its deviation is within its
// error, the decoded level is within its error (and a grid step) of the decoded base, the
// counts strictly decrease, and every level is closed and manifold.
TEST(Engine, ErrorLevelsAreSimplifiedFromTheLevelBeforeAndMeasuredAgainstTheBase) {
    nlohmann::json doc = nlohmann::json::parse(read_file("proto/examples/two-branch.json"));
    doc["mesh"]["max_error"] = 0;
    doc["mesh"]["voxel_size"] = 0.02;
    const std::vector<double> errors = {0.004, 0.008, 0.016, 0.032};
    doc["lod"] = nlohmann::json::array();
    for (double e : errors) doc["lod"].push_back({{"error", e}});
    const RunResult r = engine().run_text(doc.dump(), {});
    ASSERT_GE(r.mesh().lods.size(), 3u);
    const TriMesh base = encode::decode_glb(r.bytes);
    const double step = double(r.mesh().quantization_range) / double((uint64_t(1) << r.mesh().quantization_bits) - 1);
    size_t prev = r.mesh().geometry.triangle_count();
    for (size_t i = 0; i < r.mesh().lods.size(); ++i) {
        const LodResult& l = r.mesh().lods[i];
        std::printf("error level %zu (%.3f): %zu triangles, deviation %.5f, from base %.5f, simplified from %zu\n", i + 1,
                    errors[i], l.triangles, l.deviation, l.from_base, l.simplified_from);
        EXPECT_LT(l.triangles, prev) << "level " << i + 1;
        prev = l.triangles;
        EXPECT_GT(l.deviation, 0) << "level " << i + 1;
        EXPECT_LE(l.deviation, errors[i]) << "level " << i + 1;
        EXPECT_FALSE(l.fell_back);
        if (i > 0) {
            EXPECT_EQ(l.simplified_from, i) << "level " << i + 1;  // the level before
        }
        const TriMesh m = encode::decode_glb(l.bytes);
        const test::MeshReport rep = test::check_mesh(m);
        EXPECT_EQ(rep.boundary_edges + rep.nonmanifold_edges + rep.misoriented_edges, 0u) << "level " << i + 1;
        EXPECT_EQ(rep.degenerate_triangles, 0u) << "level " << i + 1 << ": " << rep.summary();
        EXPECT_EQ(rep.components, 1u) << "level " << i + 1;
        // measured again here, on the decoded meshes, against the base (not the level before)
        const double cap = 4 * errors[i];
        const mesh::TriangleIndex base_index(base, cap);
        const double d = mesh::surface_error(m, base, base_index, cap).deviation();
        EXPECT_LE(d, errors[i] + 2 * step) << "level " << i + 1;
    }
}

// Ratio levels of the base (issue 26: "auto" chains are ratio levels): each after the
// first simplifies the level before, to its fraction of the base's triangles; at most half
// the level before, closed and manifold, its deviation from the base measured.
TEST(Engine, RatioLevelsAreSimplifiedFromTheLevelBefore) {
    nlohmann::json doc = nlohmann::json::parse(read_file("proto/examples/two-branch.json"));
    doc["mesh"]["max_error"] = 0;
    doc["mesh"]["voxel_size"] = 0.02;
    const std::vector<double> ratios = {0.25, 0.0625, 0.015625};
    doc["lod"] = nlohmann::json::array();
    for (double q : ratios) doc["lod"].push_back({{"ratio", q}});
    const RunResult r = engine().run_text(doc.dump(), {});
    ASSERT_EQ(r.mesh().lods.size(), ratios.size());
    const size_t base = r.mesh().geometry.triangle_count();
    size_t prev = base;
    double from_base = 0;
    for (size_t i = 0; i < r.mesh().lods.size(); ++i) {
        const LodResult& l = r.mesh().lods[i];
        std::printf("ratio level %zu (%.4f): %zu triangles, from base %.5f, simplified from %zu\n", i + 1, ratios[i],
                    l.triangles, l.from_base, l.simplified_from);
        EXPECT_LE(l.triangles, prev / 2) << "level " << i + 1;
        EXPECT_NEAR(double(l.triangles), ratios[i] * double(base), 0.02 * ratios[i] * double(base) + 8) << "level " << i + 1;
        prev = l.triangles;
        EXPECT_EQ(l.simplified_from, i) << "level " << i + 1;  // 0: the base, then the level before
        EXPECT_GT(l.from_base, 0) << "level " << i + 1;
        EXPECT_GE(l.from_base, from_base * 0.5) << "level " << i + 1;  // measured, coarser levels farther
        from_base = l.from_base;
        const TriMesh m = encode::decode_glb(l.bytes);
        const test::MeshReport rep = test::check_mesh(m);
        EXPECT_EQ(rep.boundary_edges + rep.nonmanifold_edges + rep.misoriented_edges, 0u) << "level " << i + 1;
        EXPECT_EQ(rep.degenerate_triangles, 0u) << "level " << i + 1 << ": " << rep.summary();
        EXPECT_EQ(rep.components, 1u) << "level " << i + 1;
    }
}

// "bark" (issue 8): the bark geometry alone, or with the implicit surface, with vertex
// colours, in GLB; its own key; deterministic.
TEST(Engine, GeometricBarkSurfaces) {
    nlohmann::json doc = nlohmann::json::parse(read_file("proto/examples/two-branch.json"));
    const RunResult plain = engine().run_text(doc.dump(), {});
    doc["bark"] = {{"surface", "bark"}, {"type", "spotted"}, {"age", 0.7}};
    const RunResult b = engine().run_text(doc.dump(), {});
    EXPECT_NE(b.key, plain.key);
    ASSERT_GT(b.mesh().geometry.triangle_count(), 1000u);
    EXPECT_EQ(b.mesh().geometry.colors.size(), 3 * b.mesh().geometry.vertex_count());
    EXPECT_EQ(b.mesh().bark->triangles, b.mesh().geometry.triangle_count());
    EXPECT_GT(b.mesh().bark->features, 0u);
    std::printf("bark: %zu triangles, %zu features, coverage %.3f, tips %zu/%zu\n", b.mesh().bark->triangles, b.mesh().bark->features,
                b.mesh().bark->coverage, b.mesh().tips_reached, b.mesh().tips_total);
    EXPECT_GT(b.mesh().bark->coverage, 0.8);
    const TriMesh dec = encode::decode_glb(b.bytes);
    EXPECT_EQ(dec.triangle_count(), b.mesh().geometry.triangle_count());
    EXPECT_EQ(dec.colors.size(), 3 * dec.vertex_count());
    EXPECT_EQ(engine().run_text(doc.dump(), {}).bytes, b.bytes);  // deterministic

    doc["bark"]["surface"] = "both";
    const RunResult both = engine().run_text(doc.dump(), {});
    // Each answer is welded on its own quantization grid (zero-area triangles removed), so
    // the union's count is the parts' within what welding takes (< 1 %), and what decodes.
    const double parts = double(plain.mesh().geometry.triangle_count() + b.mesh().geometry.triangle_count());
    EXPECT_NEAR(double(both.mesh().geometry.triangle_count()), parts, 0.01 * parts);
    EXPECT_EQ(encode::decode_glb(both.bytes).triangle_count(), both.mesh().geometry.triangle_count());
    EXPECT_EQ(both.mesh().geometry.colors.size(), 3 * both.mesh().geometry.vertex_count());
    EXPECT_EQ(both.mesh().geometry.texcoords.size(), 2 * both.mesh().geometry.vertex_count());
    EXPECT_NE(both.key, b.key);
    // the limit is a 422 naming the field, with the estimate
    doc["bark"]["max_triangles"] = 1000;
    try {
        engine().run_text(doc.dump(), {});
        ADD_FAILURE() << "expected a Problem";
    } catch (const Problem& p) {
        EXPECT_EQ(p.status, 422);
        EXPECT_EQ(p.pointer, "/bark/max_triangles");
        EXPECT_NE(p.detail.find("triangles"), std::string::npos);
    }
}

namespace {

// The EXT_mesh_gpu_instancing nodes of a .glb: (mesh name, instance count).
std::vector<std::pair<std::string, size_t>> instanced_nodes(const std::vector<uint8_t>& glb) {
    const encode::GlbParts parts = encode::split_glb(glb);
    std::vector<std::pair<std::string, size_t>> out;
    for (const auto& n : parts.doc.value("nodes", nlohmann::json::array()))
        if (n.contains("extensions") && n["extensions"].contains("EXT_mesh_gpu_instancing")) {
            const auto& at = n["extensions"]["EXT_mesh_gpu_instancing"]["attributes"];
            const size_t count = parts.doc["accessors"][at["TRANSLATION"].get<size_t>()]["count"].get<size_t>();
            EXPECT_EQ(parts.doc["accessors"][at["_COLOR_0"].get<size_t>()]["count"].get<size_t>(), count);
            out.emplace_back(parts.doc["meshes"][n["mesh"].get<size_t>()].value("name", ""), count);
        }
    return out;
}

nlohmann::json small_species(const char* name) {
    return {{"species", name}, {"seed", 1}, {"lsystem", {{"iterations", 7}}}, {"mesh", {{"voxel_size", 0.03}}}};
}

}  // namespace

TEST(Engine, FoliageIsInstancedInTheGlbAndKeyed) {
    nlohmann::json doc = small_species("sugar-maple");
    const RunResult r = engine().run_text(doc.dump(), {});
    ASSERT_TRUE(r.mesh().foliage);
    const MeshOutput::Foliage& f = *r.mesh().foliage;
    ASSERT_GT(f.leaves, 100u);
    EXPECT_GE(f.leaf_meshes, 2u);
    const auto nodes = instanced_nodes(r.bytes);
    EXPECT_EQ(nodes.size(), f.leaf_meshes);
    size_t total = 0;
    for (const auto& [name, count] : nodes) total += count;
    EXPECT_EQ(total, f.leaves);
    // The wood decodes as before: the leaves are other meshes of the file.
    EXPECT_EQ(encode::decode_glb(r.bytes).triangle_count(), r.mesh().geometry.triangle_count());
    std::printf("sugar-maple (7 iterations): %zu leaves on %zu meshes, %zu triangles instanced, %zu bytes\n", f.leaves,
                f.leaf_meshes, f.triangles, r.bytes.size());

    doc["foliage"] = {{"enabled", false}};
    const RunResult bare = engine().run_text(doc.dump(), {});
    EXPECT_FALSE(bare.mesh().foliage);
    EXPECT_TRUE(instanced_nodes(bare.bytes).empty());
    EXPECT_NE(bare.key, r.key);
    EXPECT_LT(bare.bytes.size(), r.bytes.size());
    EXPECT_EQ(bare.mesh().geometry.triangle_count(), r.mesh().geometry.triangle_count());

    doc["foliage"] = {{"season", "winter"}};  // a deciduous tree is bare in winter
    const RunResult winter = engine().run_text(doc.dump(), {});
    ASSERT_TRUE(winter.mesh().foliage);
    EXPECT_EQ(winter.mesh().foliage->leaves, 0u);
    EXPECT_TRUE(instanced_nodes(winter.bytes).empty());
    EXPECT_NE(winter.key, r.key);

    doc["foliage"] = {{"density", 0.5}};
    const RunResult half = engine().run_text(doc.dump(), {});
    EXPECT_NEAR(double(half.mesh().foliage->leaves), 0.5 * double(f.leaves), 0.05 * double(f.leaves));

    // A .drc is the wood alone: foliage parameters do not change its key or bytes.
    RunOptions drc;
    drc.format = Format::drc;
    const RunResult d1 = engine().run_text(small_species("sugar-maple").dump(), drc);
    const RunResult d2 = engine().run_text(doc.dump(), drc);
    EXPECT_EQ(d1.key, d2.key);
    EXPECT_EQ(d1.bytes, d2.bytes);
    EXPECT_FALSE(d1.mesh().foliage);
}

TEST(Engine, ConifersKeepNeedlesInWinter) {
    nlohmann::json doc = small_species("douglas-fir");
    doc["foliage"] = {{"season", "winter"}};
    const RunResult r = engine().run_text(doc.dump(), {});
    ASSERT_TRUE(r.mesh().foliage);
    EXPECT_GT(r.mesh().foliage->leaves, 100u);
    EXPECT_FALSE(instanced_nodes(r.bytes).empty());
}

TEST(Engine, LeafBladesLieOutsideTheWoodAndPetiolesOnTwigs) {
    // Every leaf of the answer (decoded from the .glb): the middle of its blade outside the
    // wood's field (Engine::sample_field: the model's own, on the host), its petiole's base
    // on a twig (within a few millimetres of the surface of the nearest internode).
    for (const char* name : {"paper-birch", "white-oak", "coast-redwood"}) {
        SCOPED_TRACE(name);
        const nlohmann::json doc = small_species(name);
        const RunResult r = engine().run_text(doc.dump(), {});
        const spec::TreeSpec s = spec::parse(doc);
        const Skeleton sk = Skeleton::from_spec(s);
        const species::Foliage& leaves = species::find(name)->foliage;
        std::vector<std::array<double, 3>> mids;
        const double along = leaves.leaf.petiole + 0.5 * leaves.leaf.length;
        double worst_petiole = 0;
        for (const encode::InstancedMesh& im : encode::decode_instances(r.bytes))
            for (const encode::Placement& l : im.instances) {
                const double x = l.rotation[0], y = l.rotation[1], z = l.rotation[2], w = l.rotation[3];
                const double Y[3] = {2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w)};  // leaf +y
                const double d = l.scale[0] * along;
                mids.push_back({l.translation[0] + d * Y[0], l.translation[1] + d * Y[1], l.translation[2] + d * Y[2]});
                double best = 1e9;  // distance of the petiole's base to the nearest twig surface
                for (const Internode& n : sk.internodes()) {
                    double ab[3], ap[3], t = 0, l2 = 0;
                    for (int k = 0; k < 3; ++k) ab[k] = n.end[k] - n.start[k], ap[k] = l.translation[k] - n.start[k];
                    for (int k = 0; k < 3; ++k) t += ab[k] * ap[k], l2 += ab[k] * ab[k];
                    t = std::clamp(t / l2, 0.0, 1.0);
                    double q = 0;
                    for (int k = 0; k < 3; ++k) q += (ap[k] - t * ab[k]) * (ap[k] - t * ab[k]);
                    best = std::min(best, std::fabs(std::sqrt(q) - (n.base_radius + t * (n.tip_radius - n.base_radius))));
                }
                worst_petiole = std::max(worst_petiole, best);
            }
        ASSERT_EQ(mids.size(), r.mesh().foliage->leaves);
        ASSERT_GT(mids.size(), 50u);
        const FieldSamples f = Engine::sample_field(s, mids);
        // Inside by more than the .glb's precision, by the field's first-order distance
        // |f - iso| / |grad f|: the blade's middle lies d = scale (petiole + length / 2) from
        // the petiole (at most 9 cm here, the oak's), and the records' 8-bit quaternions
        // turn it by at most about 0.9 degrees (half a step of 1/127 per component), 1.4 mm;
        // 16-bit translations and 8-bit scales add well under 0.1 mm.
        size_t inside = 0, deep = 0;
        for (size_t i = 0; i < mids.size(); ++i) {
            if (!f.inside[i]) continue;
            ++inside;
            const auto& g = f.gradients[i];
            const double gn = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
            deep += gn > 0 && std::fabs(f.values[i] - f.iso) / gn > 2e-3;
        }
        std::printf("%s: %zu leaves, %zu blade middles inside the wood (%zu by more than 2 mm), petiole base at most "
                    "%.2f mm off a twig\n", name, mids.size(), inside, deep, worst_petiole * 1e3);
        EXPECT_EQ(deep, 0u);
        EXPECT_LE(inside, mids.size() / 1000);
        EXPECT_LT(worst_petiole, 1e-3 + 2e-4);  // a millimetre, and the quantization's step
    }
}

namespace {

// The preview of a spec, 160 x 160, decoded.
struct Preview {
    RunResult r;
    preview::Image im;
};
Preview preview_of(nlohmann::json doc) {
    doc["preview"] = {{"width", 160}, {"height", 160}};
    RunOptions png;
    png.format = Format::png;
    Preview p{engine().run_text(doc.dump(), png), {}};
    p.im = test::decode_png(p.r.bytes);
    return p;
}

bool is_background(preview::Rgb c) { return c == preview::Rgb{255, 255, 255}; }

// Pixels of `leafy` the given colour test accepts where `bare` shows the background.
template <class Test>
size_t leaf_pixels(const preview::Image& leafy, const preview::Image& bare, Test leaf_colour) {
    size_t n = 0;
    for (int y = 0; y < leafy.height; ++y)
        for (int x = 0; x < leafy.width; ++x) n += is_background(bare.at(x, y)) && leaf_colour(leafy.at(x, y));
    return n;
}

bool green(preview::Rgb c) { return c.g > c.r + 15 && c.g > c.b + 15; }
bool orange(preview::Rgb c) { return c.r > c.g + 30 && c.r > c.b + 60; }

}  // namespace

// Previews show the leaves (issue 24 part 3): a birch preset's preview has green pixels
// where the leafless one shows the background, none where the bark is all there is; the
// leaves it reports are the .glb's; the framing holds them (the border is background);
// the foliage is in the png's key. A sugar maple in autumn has orange leaves.
TEST(Engine, PreviewShowsTheLeaves) {
    nlohmann::json doc = small_species("paper-birch");
    const Preview leafy = preview_of(doc);
    nlohmann::json bare_doc = doc;
    bare_doc["foliage"] = {{"enabled", false}};
    const Preview bare = preview_of(bare_doc);
    ASSERT_TRUE(leafy.r.preview().foliage);
    EXPECT_FALSE(bare.r.preview().foliage);
    const FoliageOutput& f = *leafy.r.preview().foliage;
    const size_t pixels = size_t(leafy.im.width) * size_t(leafy.im.height);
    const size_t leaves_only = leaf_pixels(leafy.im, bare.im, green);
    std::printf("paper-birch preview: %zu leaves, %zu triangles; %zu green pixels where the bare tree has none; hit "
                "fraction %.3f (bare %.3f)\n",
                f.leaves, f.triangles, leaves_only, leafy.r.preview().hit_fraction, bare.r.preview().hit_fraction);
    EXPECT_GT(f.leaves, 100u);
    EXPECT_GT(leaves_only, pixels / 50);
    size_t bare_green = 0;
    for (int y = 0; y < bare.im.height; ++y)
        for (int x = 0; x < bare.im.width; ++x) bare_green += green(bare.im.at(x, y));
    EXPECT_EQ(bare_green, 0u);
    EXPECT_GT(leafy.r.preview().hit_fraction, bare.r.preview().hit_fraction + 0.02);
    for (int k = 0; k < leafy.im.width; ++k) {  // not cut off at the frame
        EXPECT_TRUE(is_background(leafy.im.at(k, 0)));
        EXPECT_TRUE(is_background(leafy.im.at(k, leafy.im.height - 1)));
        EXPECT_TRUE(is_background(leafy.im.at(0, k)));
        EXPECT_TRUE(is_background(leafy.im.at(leafy.im.width - 1, k)));
    }
    // the leaves are the mesh answer's
    const RunResult glb = engine().run_text(doc.dump(), {});
    ASSERT_TRUE(glb.mesh().foliage);
    EXPECT_EQ(f.leaves, glb.mesh().foliage->leaves);
    EXPECT_EQ(f.leaf_meshes, glb.mesh().foliage->leaf_meshes);
    EXPECT_EQ(f.triangles, glb.mesh().foliage->triangles);
    // keyed: foliage on or off, and its parameters
    EXPECT_NE(leafy.r.key, bare.r.key);
    nlohmann::json same = doc;
    same["preview"] = {{"width", 160}, {"height", 160}};
    EXPECT_EQ(engine().key_for(spec::parse(same), Format::png).key, leafy.r.key);
    same["foliage"] = {{"density", 0.5}};
    EXPECT_NE(engine().key_for(spec::parse(same), Format::png).key, leafy.r.key);

    nlohmann::json maple = small_species("sugar-maple");
    maple["foliage"] = {{"season", "autumn"}};
    nlohmann::json maple_bare = small_species("sugar-maple");
    maple_bare["foliage"] = {{"enabled", false}};
    const Preview autumn = preview_of(maple), wood = preview_of(maple_bare);
    const size_t orange_leaves = leaf_pixels(autumn.im, wood.im, orange);
    std::printf("sugar-maple autumn preview: %zu orange pixels where the bare tree has none\n", orange_leaves);
    EXPECT_GT(orange_leaves, pixels / 50);
}

// A deciduous tree in winter has no leaves: its preview is the leafless one, byte for
// byte (under another key: the season is part of it); an evergreen keeps its needles.
TEST(Engine, WinterPreviewIsTheLeaflessOne) {
    nlohmann::json doc = small_species("sugar-maple");
    doc["foliage"] = {{"season", "winter"}};
    const Preview winter = preview_of(doc);
    doc["foliage"] = {{"enabled", false}};
    const Preview bare = preview_of(doc);
    ASSERT_TRUE(winter.r.preview().foliage);
    EXPECT_EQ(winter.r.preview().foliage->leaves, 0u);
    EXPECT_EQ(winter.r.bytes, bare.r.bytes);
    EXPECT_EQ(winter.r.preview().hit_fraction, bare.r.preview().hit_fraction);
    EXPECT_NE(winter.r.key, bare.r.key);

    nlohmann::json fir = small_species("douglas-fir");
    fir["foliage"] = {{"season", "winter"}};
    const Preview needles = preview_of(fir);
    fir["foliage"] = {{"enabled", false}};
    const Preview fir_bare = preview_of(fir);
    ASSERT_TRUE(needles.r.preview().foliage);
    EXPECT_GT(needles.r.preview().foliage->leaves, 100u);
    EXPECT_NE(needles.r.bytes, fir_bare.r.bytes);
}

namespace {
// A trunk and a limb the field holds at voxel 0.01 (wood), a continuation of the limb
// thinner than 1.5 voxels with a lateral of its own, a lateral on the limb and a thick
// second limb: three chains of tubes.
std::string twig_spec(const char* twigs = nullptr) {
    nlohmann::json doc = {
        {"skeleton",
         {{"internodes",
           {{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, 0.6}}, {"base_radius", 0.06}, {"tip_radius", 0.04}},
            {{"id", 1}, {"parent", 0}, {"start", {0, 0, 0.6}}, {"end", {0.15, 0.05, 0.9}}, {"base_radius", 0.03}, {"tip_radius", 0.02}},
            {{"id", 2}, {"parent", 1}, {"start", {0.15, 0.05, 0.9}}, {"end", {0.25, 0.1, 1.15}}, {"base_radius", 0.012}, {"tip_radius", 0.01}},
            {{"id", 3}, {"parent", 2}, {"start", {0.25, 0.1, 1.15}}, {"end", {0.3, 0.18, 1.4}}, {"base_radius", 0.01}, {"tip_radius", 0.006}},
            {{"id", 4}, {"parent", 1}, {"start", {0.075, 0.025, 0.75}}, {"end", {-0.15, 0.1, 0.95}}, {"base_radius", 0.01}, {"tip_radius", 0.006}},
            {{"id", 5}, {"parent", 2}, {"start", {0.2, 0.075, 1.025}}, {"end", {0.4, 0.0, 1.15}}, {"base_radius", 0.006}, {"tip_radius", 0.004}},
            {{"id", 6}, {"parent", 0}, {"start", {0, 0, 0.6}}, {"end", {-0.2, -0.1, 0.85}}, {"base_radius", 0.035}, {"tip_radius", 0.025}}}}}},
        {"model", {{"type", "blobtree"}, {"junction", "ridge"}}},
        {"mesh", {{"voxel_size", 0.01}}}};
    if (twigs) doc["mesh"]["twigs"] = twigs;
    return doc.dump();
}

// The component of each vertex (triangles sharing vertices) and which is the largest.
std::vector<uint32_t> component_of(const TriMesh& m, uint32_t* largest) {
    std::vector<uint32_t> p(m.vertex_count());
    for (uint32_t i = 0; i < p.size(); ++i) p[i] = i;
    auto find = [&](uint32_t x) {
        while (p[x] != x) x = p[x] = p[p[x]];
        return x;
    };
    for (size_t t = 0; t < m.triangle_count(); ++t)
        for (int k = 1; k < 3; ++k) p[find(m.indices[3 * t + k])] = find(m.indices[3 * t]);
    std::vector<size_t> count(p.size(), 0);
    for (uint32_t i = 0; i < p.size(); ++i) ++count[p[i] = find(i)];
    *largest = uint32_t(std::max_element(count.begin(), count.end()) - count.begin());
    return p;
}
}  // namespace

// "mesh": {"twigs": "tubes"} (the default; issue 24 part 1): the wood is the field's closed,
// manifold surface, every chain of internodes thinner than 1.5 voxels a closed tube beside
// it; "implicit" leaves them to the field; each its own key.
TEST(Engine, TwigsThinnerThanTheGridAreTubes) {
    RunOptions glb;
    const RunResult t = engine().run_text(twig_spec(), glb);
    const RunResult i = engine().run_text(twig_spec("implicit"), glb);
    const MeshOutput& m = t.mesh();
    EXPECT_EQ(m.twigs.tubes, 3u);  // 2 -> 3, 4, 5
    EXPECT_EQ(m.twigs.internodes, 4u);
    EXPECT_GT(m.twigs.triangles, 0u);
    EXPECT_EQ(t.primitives, 2u);  // the wood: the trunk and its two limbs (a ridge group)
    EXPECT_GT(i.primitives, t.primitives);
    EXPECT_EQ(t.skeleton_hash, i.skeleton_hash);  // the whole skeleton's
    EXPECT_NE(t.key, i.key);
    EXPECT_EQ(i.mesh().twigs.tubes, 0u);
    // the whole answer in the multi-component form; the wood (the largest part) a sphere
    const test::MeshReport r = test::check_mesh(m.geometry);
    EXPECT_TRUE(test::is_valid_solids(r, 1 + m.twigs.tubes)) << r.summary();
    ASSERT_EQ(r.parts.size(), 4u);
    EXPECT_EQ(r.parts[0].euler, 2) << "the wood is one closed genus-0 surface";
    for (size_t k = 1; k < r.parts.size(); ++k) EXPECT_EQ(r.parts[k].euler, 2);
    // tubes and wood alike have normals and texture coordinates
    EXPECT_EQ(m.geometry.normals.size(), m.geometry.positions.size());
    EXPECT_EQ(m.geometry.texcoords.size(), 2 * m.geometry.vertex_count());
    const test::MeshReport ri = test::check_mesh(i.mesh().geometry);
    std::printf("twigs: tubes %zu (%zu triangles), wood %zu triangles; implicit: %zu triangles in %zu components\n",
                m.twigs.tubes, m.twigs.triangles, r.parts[0].triangles, ri.triangles, ri.components);
    // the tubes survive the encoding (the grid is refined for the thinnest one)
    const TriMesh back = encode::decode_glb(t.bytes);
    const test::MeshReport rb = test::check_mesh(back);
    EXPECT_EQ(rb.components, 4u) << rb.summary();
    EXPECT_EQ(rb.boundary_edges + rb.nonmanifold_edges + rb.misoriented_edges + rb.inverted_components, 0u) << rb.summary();
    EXPECT_EQ(back.triangle_count(), m.geometry.triangle_count());
    // texture coordinates continue at the joint: tube 2 leaves the limb's end at (0.15,
    // 0.05, 0.9); its start ring's u and v match the wood's nearby in the same direction
    uint32_t wood = 0;
    const std::vector<uint32_t> comp = component_of(m.geometry, &wood);
    const double j[3] = {0.15, 0.05, 0.9}, limb[3] = {0.15, 0.05, 0.3};  // the limb's axis
    const double ll = std::sqrt(limb[0] * limb[0] + limb[1] * limb[1] + limb[2] * limb[2]);
    auto radial = [&](const float* p, double out[3]) {  // direction off the limb's axis
        double d[3] = {p[0] - j[0], p[1] - j[1], p[2] - j[2]};
        const double a = (d[0] * limb[0] + d[1] * limb[1] + d[2] * limb[2]) / ll;
        for (int k = 0; k < 3; ++k) d[k] -= a * limb[k] / ll;
        const double n = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        for (int k = 0; k < 3; ++k) out[k] = d[k] / n;
        return std::sqrt((p[0] - j[0]) * (p[0] - j[0]) + (p[1] - j[1]) * (p[1] - j[1]) + (p[2] - j[2]) * (p[2] - j[2]));
    };
    size_t compared = 0;
    double worst_u = 0, worst_v = 0;
    for (size_t v = 0; v < m.geometry.vertex_count(); ++v) {
        if (comp[v] == wood) continue;
        double w[3];
        if (std::fabs(radial(&m.geometry.positions[3 * v], w) - 0.012) > 1e-4) continue;  // tube 2's first ring
        double best = -1;
        size_t q = 0;
        for (size_t x = 0; x < m.geometry.vertex_count(); ++x) {
            if (comp[x] != wood) continue;
            double wx[3];
            const double d = radial(&m.geometry.positions[3 * x], wx);
            if (d < 0.012 || d > 0.03) continue;
            const double c = w[0] * wx[0] + w[1] * wx[1] + w[2] * wx[2];
            if (c > best) best = c, q = x;
        }
        if (best < std::cos(0.35)) continue;
        double du = std::fabs(m.geometry.texcoords[2 * v] - m.geometry.texcoords[2 * q]);
        du = std::min(du, 1 - du);
        worst_u = std::max(worst_u, du);
        worst_v = std::max(worst_v, double(std::fabs(m.geometry.texcoords[2 * v + 1] - m.geometry.texcoords[2 * q + 1])));
        ++compared;
    }
    std::printf("twigs: uv at the joint, %zu vertices: worst |du| %.3f, |dv| %.3f\n", compared, worst_u, worst_v);
    EXPECT_GE(compared, 6u);
    EXPECT_LT(worst_u, 0.08);
    EXPECT_LT(worst_v, 0.04);  // the wood's v on its rounded end is its end's
}

// No internode thinner than 1.5 voxels: no tubes, and the very bytes of "implicit".
TEST(Engine, NoThinInternodesNoTubes) {
    nlohmann::json doc = nlohmann::json::parse(read_file("proto/examples/two-branch.json"));
    const RunResult t = engine().run_text(doc.dump(), {});
    doc["mesh"]["twigs"] = "implicit";
    const RunResult i = engine().run_text(doc.dump(), {});
    EXPECT_EQ(t.mesh().twigs.tubes, 0u);
    EXPECT_EQ(t.mesh().twigs.triangles, 0u);
    EXPECT_EQ(t.bytes, i.bytes);
    EXPECT_EQ(t.primitives, i.primitives);
    EXPECT_NE(t.key, i.key);  // the mode is part of the key all the same
    EXPECT_VALID_TREE_MESH(t.mesh().geometry);
}

// A species preset with botanical twigs: most of it is tubes; with bark "both" they take the
// bark's background colour; levels of detail stay closed; budgets count the tubes.
TEST(Engine, TwigsOnASpeciesPreset) {
    const RunResult r = engine().run_text(R"({"species": "paper-birch", "seed": 1})", {});
    const MeshOutput& m = r.mesh();
    std::printf("paper-birch seed 1: %zu triangles (%zu tubes of %zu internodes, %zu triangles), %zu primitives, "
                "%zu bytes\n", m.geometry.triangle_count(), m.twigs.tubes, m.twigs.internodes, m.twigs.triangles,
                r.primitives, r.bytes.size());
    EXPECT_GT(m.twigs.tubes, 100u);
    EXPECT_GT(m.twigs.triangles, 0u);
    EXPECT_VALID_SOLIDS(m.geometry, 1 + m.twigs.tubes);
    const test::MeshReport back = test::check_mesh(encode::decode_glb(r.bytes));
    EXPECT_EQ(back.components, 1 + m.twigs.tubes) << back.summary();
    EXPECT_EQ(back.boundary_edges + back.nonmanifold_edges + back.misoriented_edges + back.inverted_components, 0u)
        << back.summary();

    // levels of detail: a ratio of the base (wood and tubes simplified) and a coarser voxel
    // (more tubes, a smaller wood)
    nlohmann::json doc = {{"species", "paper-birch"}, {"seed", 1}, {"lod", {{{"ratio", 0.5}}, {{"voxel_size", 0.06}}}}};
    const RunResult l = engine().run_text(doc.dump(), {});
    ASSERT_GE(l.mesh().lods.size(), 1u);
    size_t prev = l.mesh().geometry.triangle_count();
    for (const LodResult& lr : l.mesh().lods) {
        EXPECT_LT(lr.triangles, prev);
        prev = lr.triangles;
        const test::MeshReport rl = test::check_mesh(encode::decode_glb(lr.bytes));
        EXPECT_EQ(rl.boundary_edges + rl.nonmanifold_edges + rl.misoriented_edges, 0u) << rl.summary();
        std::printf("paper-birch lod: %zu triangles in %zu components\n", lr.triangles, rl.components);
    }

    // bark "both": the tubes get the bark's background colour
    doc = {{"species", "paper-birch"}, {"seed", 1}, {"bark", {{"surface", "both"}}}};
    const RunResult b = engine().run_text(doc.dump(), {});
    const TriMesh& g = b.mesh().geometry;
    ASSERT_EQ(g.colors.size(), 3 * g.vertex_count());
    ASSERT_TRUE(b.mesh().bark.has_value());
    const auto bg = b.mesh().bark->background;
    uint32_t wood = 0;
    const std::vector<uint32_t> comp = component_of(g, &wood);
    size_t tube_vertices = 0, other = 0;
    for (size_t v = g.vertex_count() - b.mesh().twigs.triangles / 2; v < g.vertex_count(); ++v) {  // the tubes come last
        if (comp[v] == wood) continue;
        ++tube_vertices;
        other += g.colors[3 * v] != bg[0] || g.colors[3 * v + 1] != bg[1] || g.colors[3 * v + 2] != bg[2];
    }
    EXPECT_GT(tube_vertices, 100u);
    EXPECT_EQ(other, 0u);

    // terminal buds ("tips": "bud"): every tip chain ends in one, the wood and tubes stay as
    // many closed solids, the answer is another key
    doc = {{"species", "paper-birch"}, {"seed", 1}, {"model", {{"tips", "bud"}}}};
    const RunResult bud = engine().run_text(doc.dump(), {});
    const MeshOutput& bm = bud.mesh();
    std::printf("paper-birch with buds: %zu triangles (%zu tubes, %zu triangles; round %zu)\n", bm.geometry.triangle_count(),
                bm.twigs.tubes, bm.twigs.triangles, m.twigs.triangles);
    EXPECT_EQ(bm.twigs.tubes, m.twigs.tubes);
    EXPECT_GT(bm.twigs.triangles, m.twigs.triangles);
    EXPECT_VALID_SOLIDS(bm.geometry, 1 + bm.twigs.tubes);
    EXPECT_NE(bud.key, r.key);

    // a budget counts the tubes: the answer is within it; below the tubes alone, a 422
    doc = {{"species", "paper-birch"}, {"seed", 1}, {"mesh", {{"max_triangles", m.twigs.triangles + 3000}}}};
    const RunResult n = engine().run_text(doc.dump(), {});
    EXPECT_LE(n.mesh().geometry.triangle_count(), m.twigs.triangles + 3000);
    EXPECT_GT(n.mesh().geometry.triangle_count(), m.twigs.triangles);
    doc["mesh"]["max_triangles"] = m.twigs.triangles / 2;
    try {
        engine().run_text(doc.dump(), {});
        ADD_FAILURE() << "expected a Problem";
    } catch (const Problem& p) {
        EXPECT_EQ(p.status, 422);
        EXPECT_EQ(p.pointer, "/mesh/max_triangles");
        EXPECT_NE(p.detail.find("tubes"), std::string::npos) << p.detail;
    }
}

// A tree thinner than the grid at its root (a preset at a coarse voxel): all tubes, no field
// to mesh (and so no geometric bark); texture coordinates as asked.
TEST(Engine, AllTubesWhenTheRootIsThinnerThanTheGrid) {
    nlohmann::json doc = {{"species", "quaking-aspen"}, {"seed", 1}, {"mesh", {{"voxel_size", 0.05}}}};
    const RunResult r = engine().run_text(doc.dump(), {});
    const MeshOutput& m = r.mesh();
    EXPECT_EQ(r.primitives, 0u);
    EXPECT_EQ(m.twigs.internodes, r.internodes);
    EXPECT_EQ(m.geometry.triangle_count(), m.twigs.triangles);
    EXPECT_VALID_SOLIDS(m.geometry, m.twigs.tubes);
    EXPECT_EQ(m.geometry.texcoords.size(), 2 * m.geometry.vertex_count());
    EXPECT_NEAR(r.lo[2], 0.0, 1e-3);  // the root's flat start cap on the ground
    EXPECT_EQ(test::check_mesh(encode::decode_glb(r.bytes)).components, m.twigs.tubes);
    doc["mesh"]["uv"] = "none";
    doc["bark"] = {{"surface", "both"}};
    const RunResult n = engine().run_text(doc.dump(), {});
    EXPECT_TRUE(n.mesh().geometry.texcoords.empty());
    EXPECT_FALSE(n.mesh().bark.has_value());
    EXPECT_EQ(n.mesh().geometry.triangle_count(), m.geometry.triangle_count());
    // a budget below the tubes: the 422
    doc = {{"species", "quaking-aspen"}, {"seed", 1}, {"mesh", {{"voxel_size", 0.05}, {"max_triangles", 100}}}};
    EXPECT_THROW(engine().run_text(doc.dump(), {}), Problem);
}

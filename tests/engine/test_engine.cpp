// Engine: the whole pipeline from spec text to bytes, decoded again.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "encode/encode.hpp"
#include "engine/engine.hpp"
#include "support/mesh_check.hpp"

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
    EXPECT_VALID_TREE_MESH(r.mesh);
    ASSERT_GT(r.bytes.size(), 1000u);
    auto back = encode::decode_glb(r.bytes);
    EXPECT_EQ(back.triangle_count(), r.mesh.triangle_count());
    expect_decoded_topology(back);

    RunOptions drc;
    drc.format = Format::drc;
    auto r2 = engine().run_text(text, drc);
    auto back2 = encode::decode_drc(r2.bytes);
    EXPECT_EQ(back2.triangle_count(), r2.mesh.triangle_count());
    expect_decoded_topology(back2);
    EXPECT_EQ(r.skeleton_hash, r2.skeleton_hash);
    EXPECT_NE(r.key, r2.key);  // the format is part of the key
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
    EXPECT_VALID_TREE_MESH(ra.mesh);
    EXPECT_VALID_TREE_MESH(rc.mesh);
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

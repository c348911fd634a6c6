// Golden values, pinned per output version (core/versions.hpp): for a few small trees,
// what each layer makes -- field samples (host, double precision), the uniform and the
// default surface, a volume, the encoder's bytes for a fixed mesh -- recorded in
// tests/engine/golden/values.json beside the versions they were made with.
//
// A case fails when its values differ from the golden ones:
//  - with the same versions: a change altered values without bumping the version that
//    keys them, so caches would serve stale results under unchanged keys. Bump the entry
//    of core/versions.hpp the message names;
//  - with other versions: the bump is there; record the new values with
//      CAMBIUM_UPDATE_GOLDEN=1 build/tests/engine/test_golden_values
//    (it rewrites the file in the source tree) and commit them with the bump.
// Signatures are rounded (field values to 9 significant digits, areas and volumes to 5)
// so that they do not depend on the CPU's floating-point contraction, only on the math.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "core/sha256.hpp"
#include "core/versions.hpp"
#include "encode/encode.hpp"
#include "engine/engine.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"
#include "support/mesh_check.hpp"

using namespace cambium;
using nlohmann::json;

namespace {

const Engine& engine() {
    static auto e = Engine::create_default();
    return *e;
}

std::string golden_path() { return std::string(CAMBIUM_SOURCE_DIR) + "/tests/engine/golden/values.json"; }

json example(const std::string& name) {
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/" + name);
    return json::parse(f);
}

double round_sig(double v, int digits) {
    if (v == 0 || !std::isfinite(v)) return v;
    char b[64];
    std::snprintf(b, sizeof b, "%.*g", digits, v);
    return std::strtod(b, nullptr);
}

// Field values at a 4 x 4 x 4 lattice over the tree's bounds (and a little beyond).
json field_signature(const json& doc) {
    const spec::TreeSpec s = spec::parse(doc);
    const Skeleton sk = Skeleton::from_spec(s);
    std::vector<std::array<double, 3>> pts;
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j)
            for (int k = 0; k < 4; ++k) {
                std::array<double, 3> p;
                const int ijk[3] = {i, j, k};
                for (int d = 0; d < 3; ++d) {
                    const double lo = sk.lo()[d], hi = sk.hi()[d], pad = 0.1 * (hi - lo);
                    p[d] = lo - pad + (hi - lo + 2 * pad) * (ijk[d] + 0.37) / 4.0;
                }
                pts.push_back(p);
            }
    const FieldSamples f = Engine::sample_field(s, pts);
    json values = json::array();
    for (double v : f.values) values.push_back(round_sig(v, 9));
    return values;
}

json mesh_signature(const TriMesh& m) {
    const auto r = test::check_mesh(m);
    return {{"triangles", m.triangle_count()},
            {"vertices", m.positions.size() / 3},
            {"area", round_sig(r.area, 5)},
            {"volume", round_sig(r.volume, 5)}};
}

json surface_signature(json doc, double max_error) {
    doc["mesh"]["max_error"] = max_error;
    RunOptions o;
    o.format = Format::glb;
    const RunResult r = engine().run_text(doc.dump(), o);
    EXPECT_VALID_TREE_MESH(r.mesh().geometry);
    return mesh_signature(r.mesh().geometry);
}

// A surface with tubes (mesh/twigs.hpp): the whole mesh, wood and tubes, and the tubes' figures.
json twigs_signature(const json& doc) {
    RunOptions o;
    o.format = Format::glb;
    const RunResult r = engine().run_text(doc.dump(), o);
    EXPECT_VALID_SOLIDS(r.mesh().geometry, 1 + r.mesh().twigs.tubes);
    json sig = mesh_signature(r.mesh().geometry);
    sig["tubes"] = r.mesh().twigs.tubes;
    sig["tube_triangles"] = r.mesh().twigs.triangles;
    return sig;
}

json volume_signature(const json& doc) {
    RunOptions o;
    o.format = Format::vdb;
    const RunResult r = engine().run_text(doc.dump(), o);
    return {{"active_voxels", r.volume().active_voxels}, {"grids", r.volume().grids}};
}

// The encoder alone: a fixed octahedron, encoded as .glb (Draco and meshopt) and .drc.
json encoder_signature() {
    TriMesh m;
    m.positions = {1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1};
    m.normals = {1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1};
    m.indices = {0, 2, 4, 2, 1, 4, 1, 3, 4, 3, 0, 4, 2, 0, 5, 1, 2, 5, 3, 1, 5, 0, 3, 5};
    spec::Draco d;
    auto hash = [](const std::vector<uint8_t>& b) { return sha256_hex(b.data(), b.size()); };
    std::vector<TriMesh*> one = {&m};
    const encode::Quantization q = encode::prepare_draco_grid(one, d, 0.01);
    TriMesh mo = m;
    std::vector<TriMesh*> one_mo = {&mo};
    const encode::Quantization qm = encode::prepare_meshopt_grid(one_mo, 0.0025);
    return {{"glb", hash(encode::encode_glb(m, d, q))},
            {"drc", hash(encode::encode_drc(m, d, q))},
            {"glb_meshopt", hash(encode::encode_glb_meshopt(mo, qm))}};
}

// Ridge discolouration (mesh/ridges.hpp) of a ridge junction with three branches: how
// many vertices of the uniform mesh darken and their mean red.
json ridges_signature() {
    auto node = [](int id, json parent, std::array<double, 3> a, std::array<double, 3> b, double rb, double rt) {
        return json{{"id", id}, {"parent", parent}, {"start", a}, {"end", b}, {"base_radius", rb}, {"tip_radius", rt}};
    };
    const json doc = {{"skeleton",
                       {{"internodes",
                         {node(0, nullptr, {0, 0, 0}, {0, 0, 1}, 0.12, 0.10), node(1, 0, {0, 0, 1}, {0.3, 0, 1.85}, 0.09, 0.06),
                          node(2, 0, {0, 0, 1}, {-0.57, 0, 1.4}, 0.04, 0.025),
                          node(3, 0, {0, 0, 1}, {0, 0.5, 1.5}, 0.055, 0.035)}}}},
                      {"model", {{"junction", "ridge"}}},
                      {"mesh", {{"voxel_size", 0.02}, {"uv", "blend"}, {"max_error", 0}}},
                      {"material", {{"type", "bark"}, {"resolution", 16}}}};
    RunOptions o;
    o.format = Format::glb;
    const RunResult r = engine().run_text(doc.dump(), o);
    const TriMesh& m = r.mesh().geometry;
    EXPECT_VALID_TREE_MESH(m);
    size_t dark = 0;
    double red = 0;
    for (size_t v = 0; v < m.vertex_count(); ++v)
        if (m.colors[3 * v] < 255) ++dark, red += m.colors[3 * v];
    return {{"vertices", m.vertex_count()}, {"darkened", dark}, {"mean_red", round_sig(dark ? red / double(dark) : 0, 3)}};
}

// A chain of levels of detail (Engine::make_lods): ratio levels, then error levels, of a
// uniform base; each level's triangles and its deviations (measured against the base).
json lod_signature(json doc) {
    doc["mesh"]["max_error"] = 0;
    doc["lod"] = {{{"ratio", 0.25}}, {{"ratio", 0.1}}, {{"error", 0.01}}, {{"error", 0.02}}};
    RunOptions o;
    o.format = Format::glb;
    const RunResult r = engine().run_text(doc.dump(), o);
    json levels = json::array();
    for (const LodResult& l : r.mesh().lods)
        levels.push_back({{"triangles", l.triangles},
                          {"vertices", l.vertices},
                          {"deviation", round_sig(l.deviation, 4)},
                          {"from_base", round_sig(l.from_base, 4)}});
    return levels;
}

struct Case {
    const char* name;
    json versions;                // the entries of core/versions.hpp its values depend on
    std::function<json()> make;   // its signature
};

std::vector<Case> cases() {
    json tb = example("two-branch.json");
    tb["mesh"]["voxel_size"] = 0.05;
    json cb = example("cone-blend.json");
    cb["mesh"]["voxel_size"] = 0.05;
    json ls = example("lsystem.json");
    json tw = example("two-branch.json");  // the branch (radius 0.2) thinner than 1.5 voxels: a tube
    tw["mesh"]["voxel_size"] = 0.15;
    return {
        {"field/blobtree two-branch", {{"blobtree", versions::blobtree}}, [tb] { return field_signature(tb); }},
        {"field/blobtree lsystem", {{"blobtree", versions::blobtree}}, [ls] { return field_signature(ls); }},
        {"field/cone-blend", {{"cone_blend", versions::cone_blend}}, [cb] { return field_signature(cb); }},
        // (the mesh as encoded: welded on its grid, its texture seams split)
        {"mesh/uniform two-branch",
         {{"blobtree", versions::blobtree}, {"surface", versions::surface}, {"encoder", versions::encoder}},
         [tb] { return surface_signature(tb, 0); }},
        {"mesh/default two-branch",
         {{"blobtree", versions::blobtree}, {"surface", versions::surface}, {"encoder", versions::encoder}},
         [tb] { return surface_signature(tb, 0.025); }},
        {"mesh/twigs two-branch",
         {{"blobtree", versions::blobtree},
          {"surface", versions::surface},
          {"twigs", versions::twigs},
          {"encoder", versions::encoder}},
         [tw] { return twigs_signature(tw); }},
        {"lod/two-branch",
         {{"blobtree", versions::blobtree},
          {"surface", versions::surface},
          {"lod", versions::lod},
          {"encoder", versions::encoder}},
         [tb] { return lod_signature(tb); }},
        {"volume/two-branch", {{"blobtree", versions::blobtree}, {"volume", versions::volume}},
         [tb] { return volume_signature(tb); }},
        {"encoder/octahedron", {{"encoder", versions::encoder}}, [] { return encoder_signature(); }},
        {"ridges/junction",
         {{"blobtree", versions::blobtree}, {"surface", versions::surface}, {"ridges", versions::ridges}},
         [] { return ridges_signature(); }},
    };
}

}  // namespace

TEST(GoldenValues, ValuesChangeOnlyWithTheirVersion) {
    json golden = json::object();
    {
        std::ifstream f(golden_path());
        if (f) golden = json::parse(f);
    }
    const bool update = std::getenv("CAMBIUM_UPDATE_GOLDEN") != nullptr;
    json out = {{"cases", json::object()}};
    for (const Case& c : cases()) {
        const json sig = c.make();
        out["cases"][c.name] = {{"versions", c.versions}, {"signature", sig}};
        if (update) continue;
        ASSERT_TRUE(golden.contains("cases") && golden["cases"].contains(c.name))
            << c.name << ": no golden values; record them with CAMBIUM_UPDATE_GOLDEN=1";
        const json& g = golden["cases"][c.name];
        if (g["signature"] == sig) continue;
        if (g["versions"] == c.versions)
            ADD_FAILURE() << c.name << ": values changed but the versions " << c.versions.dump()
                          << " did not; bump the entry of server/core/versions.hpp that keys them (then record "
                             "the new values with CAMBIUM_UPDATE_GOLDEN=1)\n  golden: "
                          << g["signature"].dump().substr(0, 600) << "\n  now:    " << sig.dump().substr(0, 600);
        else
            ADD_FAILURE() << c.name << ": versions bumped from " << g["versions"].dump() << " to " << c.versions.dump()
                          << "; record the new values with CAMBIUM_UPDATE_GOLDEN=1 and commit them with the bump";
    }
    if (update) {
        std::ofstream f(golden_path());
        f << out.dump(1) << "\n";
        std::printf("recorded %s\n", golden_path().c_str());
    }
}

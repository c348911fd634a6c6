// Ridge discolouration (issue 25 part 3, mesh/ridges.hpp; seed 001 section 5): a .glb with
// "material": "bark" of a "ridge" tree carries COLOR_0 darkened exactly where the PCM
// deforms the field (the crotches of a tip junction, a lateral's collar) and nowhere else;
// smooth junctions add no colours; each level of detail gets the values at its own
// vertices; existing colours are multiplied; the spec field and the key.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "compute/pcm_excess.hpp"
#include "core/problem.hpp"
#include "encode/encode.hpp"
#include "engine/engine.hpp"
#include "kernels/field_host.h"
#include "mesh/ridges.hpp"
#include "mesh/surface.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"
#include "support/mesh_check.hpp"

using namespace cambium;
using nlohmann::json;
using P3 = std::array<double, 3>;

namespace {

const Engine& engine() {
    static std::unique_ptr<Engine> e = Engine::create_default();
    return *e;
}

std::shared_ptr<compute::Runtime> runtime() {
    static auto rt = compute::Runtime::create();
    return rt;
}

json node(int id, json parent, P3 a, P3 b, double rb, double rt) {
    return {{"id", id}, {"parent", parent}, {"start", a}, {"end", b}, {"base_radius", rb}, {"tip_radius", rt}};
}

P3 toward(double from_vertical_deg, double azimuth_deg, double len, P3 from) {
    const double t = from_vertical_deg * M_PI / 180, a = azimuth_deg * M_PI / 180;
    return {from[0] + len * std::sin(t) * std::cos(a), from[1] + len * std::sin(t) * std::sin(a),
            from[2] + len * std::cos(t)};
}

// docs/model.md's Figure 10 junction (A, three branches at P = (0, 0, 1)) and a lateral
// leaving A at z = 0.45 towards -y (a collar), with bark maps and blended texture
// coordinates (no particle flow: a quick run).
const P3 kP{0, 0, 1}, kL{0, 0, 0.45};
json tree(const std::string& junction, double voxel = 0.008) {
    const json nodes = json::array({
        node(0, nullptr, {0, 0, 0}, kP, 0.12, 0.10),
        node(1, 0, kP, toward(20, 0, 0.9, kP), 0.09, 0.06),
        node(2, 0, kP, toward(55, 180, 0.7, kP), 0.04, 0.025),
        node(3, 0, kP, toward(45, 90, 0.7, kP), 0.055, 0.035),
        node(4, 0, kL, toward(60, -90, 0.5, kL), 0.04, 0.03),
    });
    return {{"skeleton", {{"internodes", nodes}}},
            {"model", {{"junction", junction}}},
            {"mesh", {{"voxel_size", voxel}, {"uv", "blend"}, {"max_error", 0}}},
            {"material", {{"type", "bark"}, {"resolution", 16}}}};
}

double dist(const float* p, const P3& q) { return std::hypot(p[0] - q[0], p[1] - q[1], p[2] - q[2]); }

bool darkened(const TriMesh& m, size_t v) {
    return m.colors[3 * v] < 255 || m.colors[3 * v + 1] < 255 || m.colors[3 * v + 2] < 255;
}

// Whether at least two items of some PCM term of prog are non-zero at p: where a PCM can
// act at all (a member alone is its own field, pcm(-iso) = 0).
bool pcm_can_act(const model::FieldProgram& prog, const float* p) {
    for (size_t i = 0; i < prog.size(); ++i) {
        const model::PrimBounds& b = prog.bounds[i];
        if (b.opcode != CM_OP_PCM2 && b.opcode != CM_OP_PCMN) continue;
        const float* H = prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
        const float* I = H + CM_PRIM_STRIDE;
        int reaching = 0;
        const int items = b.opcode == CM_OP_PCM2 ? 2 : int(H[CM_PCM_M]);
        for (int k = 0; k < items; ++k, I = kern::next_item(I)) reaching += kern::cone_item(p[0], p[1], p[2], I) > 0;
        if (reaching >= 2) return true;
    }
    return false;
}

}  // namespace

TEST(Ridges, DarkenedExactlyWherePcmActs) {
    const RunResult r = engine().run_text(tree("ridge").dump(), {});
    if (const char* out = std::getenv("CAMBIUM_RIDGES_GLB")) {  // for the glTF validator
        FILE* f = std::fopen(out, "wb");
        ASSERT_TRUE(f);
        std::fwrite(r.bytes.data(), 1, r.bytes.size(), f);
        std::fclose(f);
    }
    const TriMesh m = encode::decode_glb(r.bytes);
    EXPECT_VALID_TREE_MESH(m);
    ASSERT_EQ(m.colors.size(), 3 * m.vertex_count());
    const spec::TreeSpec s = spec::parse(tree("ridge"));
    const model::FieldProgram prog = model::build(Skeleton::from_spec(s), s.model);
    const std::vector<float> d = compute::pcm_excess_host(prog, m.positions);
    size_t dark = 0, near_p = 0, near_l = 0, mid = 0, acting = 0, wrong = 0;
    uint8_t darkest = 255;
    for (size_t v = 0; v < m.vertex_count(); ++v) {
        const float* p = &m.positions[3 * v];
        const bool can = pcm_can_act(prog, p);
        acting += can;
        if (!darkened(m, v)) continue;
        ++dark;
        darkest = std::min(darkest, m.colors[3 * v]);
        wrong += !can;  // darkened where no PCM can act
        if (dist(p, kP) < 0.3) ++near_p;
        else if (dist(p, kL) < 0.3) ++near_l;
        // mid-internode: A between the lateral and the junction, the branches' outer
        // halves, A's lower part
        if ((p[2] > 0.05 && p[2] < 0.25) || (dist(p, kP) > 0.4 && dist(p, kL) > 0.4)) ++mid;
    }
    size_t raised = 0;
    for (float x : d) raised += x > 0;
    std::printf("%zu vertices: %zu where a PCM can act, %zu with D > 0 (host), %zu darkened (%zu near the junction, "
                "%zu near the lateral's base), darkest red %d\n",
                m.vertex_count(), acting, raised, dark, near_p, near_l, int(darkest));
    EXPECT_GT(near_p, 200u);
    EXPECT_GT(near_l, 50u);
    EXPECT_EQ(near_p + near_l, dark);
    EXPECT_EQ(mid, 0u);
    EXPECT_EQ(wrong, 0u);
    EXPECT_LT(dark, m.vertex_count() / 4);
    EXPECT_LT(int(darkest), 180);  // white 255 times at most 1 - 0.5: some reach a ridge's full strength

    // Smooth junctions: no PCM, no colours at all.
    const RunResult smooth = engine().run_text(tree("smooth").dump(), {});
    const TriMesh ms = encode::decode_glb(smooth.bytes);
    EXPECT_VALID_TREE_MESH(ms);
    EXPECT_TRUE(ms.colors.empty());
    // "ridges": 0 turns it off.
    json off = tree("ridge");
    off["material"]["ridges"] = 0;
    EXPECT_TRUE(encode::decode_glb(engine().run_text(off.dump(), {}).bytes).colors.empty());
}

// Each level's colours are its own vertices' factor: at every vertex of every level (its
// own mesh: a simplified one, one re-meshed at 0.02), the colour is the factor of the
// deformation there, evaluated on the host at the decoded position.
TEST(Ridges, LevelsOfDetailGetTheirOwnValues) {
    json doc = tree("ridge");
    doc["lod"] = json::array({{{"ratio", 0.25}}, {{"voxel_size", 0.02}}});
    doc["draco"] = {{"position_bits", 18}};  // decoded within 1e-5 of where the colours were computed
    const RunResult r = engine().run_text(doc.dump(), {});
    ASSERT_EQ(r.mesh().lods.size(), 2u);
    const spec::TreeSpec s = spec::parse(doc);
    const model::FieldProgram prog = model::build(Skeleton::from_spec(s), s.model);
    std::vector<std::vector<uint8_t>> all{r.bytes, r.mesh().lods[0].bytes, r.mesh().lods[1].bytes};
    for (size_t level = 0; level < all.size(); ++level) {
        SCOPED_TRACE("level " + std::to_string(level));
        const TriMesh m = encode::decode_glb(all[level]);
        EXPECT_VALID_TREE_MESH(m);
        ASSERT_EQ(m.colors.size(), 3 * m.vertex_count());
        const std::vector<float> d = compute::pcm_excess_host(prog, m.positions);
        size_t dark = 0, off = 0;
        int worst = 0;
        for (size_t v = 0; v < m.vertex_count(); ++v) {
            const int want = int(std::lround(255 * mesh::ridge_factor(d[v], s.material.ridges)));
            const int e = std::abs(int(m.colors[3 * v]) - want);
            worst = std::max(worst, e);
            off += e > 1;
            if (e > 1 && off < 5)
                std::printf("  v %zu at (%.4f %.4f %.4f): D %.4f want %d got %d\n", v, m.positions[3 * v],
                            m.positions[3 * v + 1], m.positions[3 * v + 2], d[v], want, int(m.colors[3 * v]));
            dark += darkened(m, v);
        }
        std::printf("level %zu: %zu vertices, %zu darkened, %zu off by more than 1 (worst %d)\n", level,
                    m.vertex_count(), dark, off, worst);
        EXPECT_GT(dark, 20u);
        EXPECT_EQ(off, 0u);
    }
}

// Colours a mesh already has are multiplied by the factor; a program without PCM leaves
// the mesh exactly as it was.
TEST(Ridges, ExistingColoursAreMultiplied) {
    auto rt = runtime();
    for (const char* junction : {"ridge", "smooth"}) {
        SCOPED_TRACE(junction);
        const spec::TreeSpec s = spec::parse(tree(junction, 0.012));
        const model::FieldProgram prog = model::build(Skeleton::from_spec(s), s.model);
        const compute::SparseField f = compute::evaluate(*rt, prog, s.mesh.voxel_size);
        TriMesh m = mesh::make_surface(*rt, prog, f, {});
        EXPECT_VALID_TREE_MESH(m);
        TriMesh white = m;
        m.colors.assign(3 * m.vertex_count(), 0);
        for (size_t v = 0; v < m.vertex_count(); ++v)
            m.colors[3 * v] = 200, m.colors[3 * v + 1] = uint8_t(100 + v % 100), m.colors[3 * v + 2] = 40;
        const TriMesh before = m;
        const mesh::RidgeStats st = mesh::darken_ridges(*rt, prog, 0.6, m);
        const mesh::RidgeStats sw = mesh::darken_ridges(*rt, prog, 0.6, white);
        const std::vector<float> d = compute::pcm_excess(*rt, prog, m.positions);
        size_t changed = 0;
        for (size_t v = 0; v < m.vertex_count(); ++v) {
            const double fct = mesh::ridge_factor(d[v], 0.6);
            for (size_t k = 0; k < 3; ++k)
                ASSERT_EQ(int(m.colors[3 * v + k]), int(std::lround(before.colors[3 * v + k] * fct))) << v;
            changed += m.colors[3 * v + 1] != before.colors[3 * v + 1];
            if (!white.colors.empty()) ASSERT_EQ(int(white.colors[3 * v]), int(std::lround(255 * fct)));
        }
        std::printf("%s: %zu of %zu vertices darkened, max D %.4f, min factor %.3f\n", junction, st.darkened,
                    st.vertices, st.max_excess, st.min_factor);
        EXPECT_EQ(st.darkened, sw.darkened);
        if (std::string(junction) == "ridge") {
            EXPECT_GT(changed, 100u);
            EXPECT_EQ(white.colors.size(), 3 * white.vertex_count());
            EXPECT_LT(st.min_factor, 0.5);  // 1 - 0.6 at D >= kRidgeReference
        } else {
            EXPECT_EQ(st.darkened, 0u);
            EXPECT_EQ(changed, 0u);
            EXPECT_TRUE(white.colors.empty());
        }
    }
}

TEST(Ridges, SpecFieldDefaultsPointersAndKey) {
    const json base = tree("ridge");
    EXPECT_DOUBLE_EQ(spec::parse(base).material.ridges, spec::kDefaultRidges);
    json d = base;
    d["material"]["ridges"] = 0.8;
    EXPECT_DOUBLE_EQ(spec::parse(d).material.ridges, 0.8);
    for (const json& bad : {json(1.5), json(-0.1), json("yes")}) {
        json b = base;
        b["material"]["ridges"] = bad;
        try {
            spec::parse(b);
            ADD_FAILURE() << "accepted " << bad.dump();
        } catch (const Problem& p) {
            EXPECT_EQ(p.pointer, "/material/ridges") << bad.dump();
        }
    }
    json plain = base;
    plain["material"] = {{"type", "plain"}, {"ridges", 0.5}};
    EXPECT_THROW(spec::parse(plain), Problem);
    plain["material"]["ridges"] = 0;
    EXPECT_DOUBLE_EQ(spec::parse(plain).material.ridges, 0.0);
    plain.erase("material");
    EXPECT_DOUBLE_EQ(spec::parse(plain).material.ridges, 0.0);
    // The strength is in the .glb's key.
    const std::string k1 = engine().key_for(spec::parse(base), Format::glb).key, k2 = engine().key_for(spec::parse(d), Format::glb).key;
    EXPECT_NE(k1, k2);
    EXPECT_NE(engine().key_for(spec::parse(base), Format::glb).request_material.find("\"ridges\""), std::string::npos);
}

// Species presets (issue 6 part 6): every preset resolves, draws a plausible tree within
// the limits, is reproducible by seed, overridable member by member, and meshes into a
// valid surface; bad requests get a Problem naming /species or /seed.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>

#include "engine/engine.hpp"
#include "lsystem/expect_problem.hpp"
#include "spec/spec.hpp"
#include "species/species.hpp"
#include "support/mesh_check.hpp"

using namespace cambium;
using nlohmann::json;
using cambium::lsystem::test::expect_problem;

namespace {

spec::TreeSpec parse(const json& doc) { return spec::parse(doc); }

double height(const spec::TreeSpec& s) {
    spec::Vec3 lo, hi;
    spec::radius_bounds(s.internodes, lo, hi);
    return hi[2] - lo[2];
}

bool same_skeleton(const spec::TreeSpec& a, const spec::TreeSpec& b) {
    if (a.internodes.size() != b.internodes.size()) return false;
    for (size_t i = 0; i < a.internodes.size(); ++i) {
        const auto &x = a.internodes[i], &y = b.internodes[i];
        if (x.start != y.start || x.end != y.end || x.base_radius != y.base_radius || x.parent != y.parent) return false;
    }
    return true;
}

}  // namespace

// The issue names ten species, each with its division and bark type.
TEST(Species, TheTenNamedPresetsWithDivisionAndBark) {
    const std::map<std::string, std::pair<std::string, std::string>> want = {
        {"quaking-aspen", {"angiosperm", "spotted"}},  {"paper-birch", {"angiosperm", "spotted"}},
        {"red-alder", {"angiosperm", "spotted"}},      {"sugar-maple", {"angiosperm", "ribbon"}},
        {"white-oak", {"angiosperm", "ribbon"}},       {"eastern-redcedar", {"gymnosperm", "ribbon"}},
        {"coast-redwood", {"gymnosperm", "ribbon"}},   {"white-mulberry", {"angiosperm", "ribbon"}},
        {"lombardy-poplar", {"angiosperm", "ribbon"}}, {"douglas-fir", {"gymnosperm", "ribbon"}}};
    EXPECT_EQ(species::all().size(), want.size());
    for (const auto& [name, db] : want) {
        const species::Species* s = species::find(name);
        ASSERT_NE(s, nullptr) << name;
        EXPECT_EQ(species::division_name(s->division), db.first) << name;
        EXPECT_EQ(species::bark_type_name(s->bark), db.second) << name;
        EXPECT_FALSE(s->habit.empty());
        EXPECT_FALSE(s->scientific_name.empty());
    }
    EXPECT_EQ(species::find("Quaking-Aspen"), nullptr);  // names are exact
    EXPECT_EQ(species::sha256().size(), 64u);
}

// Every preset, for several seeds: a tree of hundreds to a few thousand internodes, metres
// tall, with pipe-model radii (issue 24 part 1): twigs of a few millimetres at every tip,
// radii that never grow towards the tips, a trunk as thick as a tree of that height (1 to
// 1.5 cm of radius per metre), whose base the field holds at the preset's voxel (1.5
// voxels: mesh/twigs.hpp; everything thinner is a tube); reproducible by seed, and
// different seeds give different trees.
TEST(Species, EveryPresetDrawsAReproducibleTree) {
    for (const species::Species& s : species::all()) {
        SCOPED_TRACE(s.name);
        std::vector<spec::TreeSpec> trees;
        for (int seed : {1, 2, 3, 4}) {
            const spec::TreeSpec t = parse({{"species", s.name}, {"seed", seed}});
            ASSERT_TRUE(t.species.has_value());
            EXPECT_EQ(t.species->name, s.name);
            EXPECT_EQ(t.species->division, s.division);
            EXPECT_EQ(t.species->bark, s.bark);
            EXPECT_GE(t.internodes.size(), 200u);
            EXPECT_LE(t.internodes.size(), 5000u);
            EXPECT_GT(height(t), 2.5);
            EXPECT_LT(height(t), 15.0);
            std::map<int64_t, const spec::Internode*> by_id;
            std::set<int64_t> parents;
            for (const auto& n : t.internodes) {
                by_id[n.id] = &n;
                if (n.parent) parents.insert(*n.parent);
            }
            double tip_min = 1e9, tip_max = 0, root = 0;
            size_t growing = 0;
            for (const auto& n : t.internodes) {
                if (!n.parent) root = n.base_radius;
                else growing += n.base_radius > by_id.at(*n.parent)->base_radius * (1 + 1e-12);
                growing += n.tip_radius > n.base_radius * (1 + 1e-12);
                if (!parents.count(n.id)) {
                    tip_min = std::min(tip_min, n.tip_radius);
                    tip_max = std::max(tip_max, n.tip_radius);
                }
            }
            EXPECT_GE(tip_min, 0.001);  // twigs 2 to 10 mm thick
            EXPECT_LE(tip_max, 0.005);
            EXPECT_EQ(growing, 0u);
            EXPECT_GE(root, 1.5 * t.mesh.voxel_size);
            EXPECT_GT(root / height(t), 0.005);
            EXPECT_LT(root / height(t), 0.015);
            EXPECT_EQ(spec::model_type_name(t.model.type), s.model.value("type", "blobtree"));
            trees.push_back(t);
        }
        EXPECT_TRUE(same_skeleton(trees[0], parse({{"species", s.name}, {"seed", 1}})));
        int distinct = 0;
        for (size_t i = 1; i < trees.size(); ++i) distinct += !same_skeleton(trees[0], trees[i]);
        EXPECT_GE(distinct, 2) << "seeds should give different trees";
    }
}

TEST(Species, SeedDefaultsToOne) {
    EXPECT_TRUE(same_skeleton(parse({{"species", "white-oak"}}), parse({{"species", "white-oak"}, {"seed", 1}})));
}

TEST(Species, LsystemMembersOverrideThePreset) {
    const spec::TreeSpec full = parse({{"species", "douglas-fir"}, {"seed", 5}});
    // fewer iterations: a younger, smaller tree
    const spec::TreeSpec young = parse({{"species", "douglas-fir"}, {"seed", 5}, {"lsystem", {{"iterations", 8}}}});
    EXPECT_LT(young.internodes.size(), full.internodes.size() / 2);
    EXPECT_LT(height(young), height(full));
    // one define changed, the others kept: a wider lateral angle spreads the crown
    const spec::TreeSpec flat =
        parse({{"species", "douglas-fir"}, {"seed", 5}, {"lsystem", {{"defines", {{"a0", 89}}}}}});
    EXPECT_EQ(flat.internodes.size(), full.internodes.size());
    EXPECT_FALSE(same_skeleton(flat, full));
    // lsystem.seed works as the top-level seed does
    EXPECT_TRUE(same_skeleton(full, parse({{"species", "douglas-fir"}, {"lsystem", {{"seed", 5}}}})));
    // the twigs' width: the pipe model carries it down to the trunk (twice the twigs, twice
    // every radius)
    const double wt = species::find("douglas-fir")->lsystem["defines"]["wt"].get<double>();
    const spec::TreeSpec thick =
        parse({{"species", "douglas-fir"}, {"seed", 5}, {"lsystem", {{"defines", {{"wt", 2 * wt}}}}}});
    EXPECT_NEAR(thick.internodes[0].base_radius / full.internodes[0].base_radius, 2.0, 1e-9);
}

TEST(Species, ModelAndMeshOverrideThePreset) {
    const spec::TreeSpec oak = parse({{"species", "white-oak"}});
    EXPECT_EQ(oak.model.type, spec::ModelType::blobtree);
    EXPECT_EQ(oak.model.junction, spec::Junction::ridge);
    EXPECT_DOUBLE_EQ(oak.model.bend, 12);
    EXPECT_DOUBLE_EQ(oak.mesh.voxel_size, 0.015);
    const spec::TreeSpec smooth = parse({{"species", "white-oak"}, {"model", {{"junction", "smooth"}}},
                                         {"mesh", {{"voxel_size", 0.03}}}});
    EXPECT_EQ(smooth.model.junction, spec::Junction::smooth);
    EXPECT_DOUBLE_EQ(smooth.model.bend, 12);  // kept from the preset
    EXPECT_DOUBLE_EQ(smooth.mesh.voxel_size, 0.03);
    // Another model type replaces the preset's model; cone-blend takes the species' division.
    const spec::TreeSpec fir = parse({{"species", "douglas-fir"}, {"model", {{"type", "cone-blend"}}}});
    EXPECT_EQ(fir.model.type, spec::ModelType::cone_blend);
    EXPECT_EQ(fir.model.division, spec::Division::gymnosperm);
    const spec::TreeSpec oak_cb = parse({{"species", "white-oak"}, {"model", {{"type", "cone-blend"}}}});
    EXPECT_EQ(oak_cb.model.division, spec::Division::angiosperm);
    const spec::TreeSpec fir_up =
        parse({{"species", "douglas-fir"}, {"model", {{"type", "cone-blend"}, {"division", "angiosperm"}}}});
    EXPECT_EQ(fir_up.model.division, spec::Division::angiosperm);
}

TEST(Species, WithAnExplicitSkeletonGivesModelDefaultsOnly) {
    const json skel = {{"internodes", json::array({{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}},
                                                     {"end", {0, 0, 1}}, {"base_radius", 0.1}, {"tip_radius", 0.08}}})}};
    const spec::TreeSpec t = parse({{"species", "white-oak"}, {"skeleton", skel}});
    EXPECT_EQ(t.internodes.size(), 1u);
    EXPECT_EQ(t.model.junction, spec::Junction::ridge);
    EXPECT_EQ(t.species->bark, spec::BarkType::ribbon);
    expect_problem([&] { parse({{"species", "white-oak"}, {"skeleton", skel}, {"seed", 2}}); }, "invalid-spec",
                   "own skeleton", "/seed");
}

TEST(Species, Errors) {
    expect_problem([] { parse({{"species", "baobab"}}); }, "invalid-spec", "known species: quaking-aspen", "/species");
    expect_problem([] { parse({{"species", 7}}); }, "invalid-spec", "must be a string", "/species");
    expect_problem([] { parse({{"seed", 3}, {"lsystem", {{"axiom", "F"}, {"productions", json::array()}, {"iterations", 0}}}}); },
                   "invalid-spec", "goes with \"species\"", "/seed");
    expect_problem([] { parse({{"species", "white-oak"}, {"seed", -1}}); }, "invalid-spec", "out of range", "/seed");
    expect_problem([] { parse({{"species", "white-oak"}, {"seed", "x"}}); }, "invalid-spec", "integer", "/seed");
    expect_problem([] { parse({{"species", "white-oak"}, {"seed", 1}, {"lsystem", {{"seed", 2}}}}); }, "invalid-spec",
                   "give the seed once", "/seed");
    // Overrides are validated like any request member, with their own pointers.
    expect_problem([] { parse({{"species", "white-oak"}, {"lsystem", {{"iterations", 65}}}}); }, "invalid-spec", "range",
                   "/lsystem/iterations");
    expect_problem([] { parse({{"species", "white-oak"}, {"model", {{"junction", "zigzag"}}}}); }, "invalid-spec", "zigzag",
                   "/model/junction");
    expect_problem([] { parse({{"species", "white-oak"}, {"lsystem", {{"colour", 1}}}}); }, "invalid-spec", "unknown field",
                   "/lsystem/colour");
    // Growing a preset past the limits is refused while expanding, naming the iterations.
    // (the sympodial oak doubles its apices every step; the maple's and the conifers' laterals
    // stop growing, so only their leaders would go on)
    expect_problem([] { parse({{"species", "white-oak"}, {"lsystem", {{"iterations", 40}}}}); }, "limit-exceeded", "",
                   "/lsystem/iterations");
}

// A preset tree through the real engine at the preset's voxel, for one preset of each
// L-system form: the wood the field meshes (the trunk and the thick limbs) and one tube per
// chain of twigs thinner than the grid, each a valid closed surface.
TEST(Species, PresetsMeshIntoValidSurfaces) {
    auto engine = Engine::create_default();
    for (const char* name : {"coast-redwood", "white-oak", "paper-birch"}) {
        SCOPED_TRACE(name);
        const json doc = {{"species", name}, {"seed", 2}};
        const RunResult r = engine->run_text(doc.dump(), {});
        EXPECT_GT(r.internodes, 200u);
        const MeshOutput& m = r.mesh();
        const test::MeshReport rep = test::check_mesh(m.geometry);
        EXPECT_TRUE(test::is_valid_solids(rep, 1 + m.twigs.tubes)) << rep.summary();
        EXPECT_GT(m.twigs.tubes, 100u);
        EXPECT_GT(m.twigs.internodes, r.internodes / 2);  // most of a tree is thinner than 1.5 cm
        EXPECT_GT(r.hi[2] - r.lo[2], 2.5);
    }
}

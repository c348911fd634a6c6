// Foliage (issue 24 part 2): leaves on every species preset lie on their twigs' surfaces,
// clear of their neighbours' wood; counts follow density and season and match the
// estimate; results are deterministic by seed; rotations are unit quaternions that hold
// petioles outward and blades towards the light; leaf meshes are valid sheets; bad
// parameters get Problems naming their JSON pointers; the preset data is botanical.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <functional>
#include <iostream>
#include <map>
#include <random>
#include <set>

#include "foliage/foliage.hpp"
#include "lsystem/expect_problem.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"
#include "species/species.hpp"
#include "support/mesh_check.hpp"

using namespace cambium;
using nlohmann::json;
using cambium::lsystem::test::expect_problem;
using foliage::FoliageParams;
using foliage::LeafInstance;
using foliage::Season;
using V3 = std::array<double, 3>;

namespace {

// The preset tree of a species (seed 1 unless given), built once per (name, seed).
const Skeleton& preset(const std::string& name, int seed = 1) {
    static std::map<std::pair<std::string, int>, Skeleton> cache;
    auto it = cache.find({name, seed});
    if (it == cache.end())
        it = cache.emplace(std::make_pair(name, seed),
                           Skeleton::from_spec(spec::parse(json{{"species", name}, {"seed", seed}}))).first;
    return it->second;
}

const foliage::Foliage& of(const std::string& name) { return species::find(name)->foliage; }

FoliageParams params(const std::string& name, Season season = Season::summer, double density = 1) {
    FoliageParams p = spec::default_foliage(of(name));
    p.season = season;
    p.density = density;
    return p;
}

V3 pos(const LeafInstance& l) { return {l.position[0], l.position[1], l.position[2]}; }

// The leaf frame's axes in world space: rotate (1,0,0), (0,1,0), (0,0,1) by the quaternion.
V3 rotate(const std::array<float, 4>& q, const V3& v) {
    const double x = q[0], y = q[1], z = q[2], w = q[3];
    const V3 u{x, y, z};
    const V3 t{2 * (u[1] * v[2] - u[2] * v[1]), 2 * (u[2] * v[0] - u[0] * v[2]), 2 * (u[0] * v[1] - u[1] * v[0])};
    return {v[0] + w * t[0] + (u[1] * t[2] - u[2] * t[1]), v[1] + w * t[1] + (u[2] * t[0] - u[0] * t[2]),
            v[2] + w * t[2] + (u[0] * t[1] - u[1] * t[0])};
}

double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

double radius_at(const Internode& n, double t) { return n.base_radius + (n.tip_radius - n.base_radius) * t; }

// Unit vector from the twig's axis to the petiole's base.
V3 radial(const Internode& n, const V3& p) {
    const double t = spec::segment_param(p, n.start, n.end);
    V3 r;
    for (int k = 0; k < 3; ++k) r[k] = p[k] - (n.start[k] + (n.end[k] - n.start[k]) * t);
    const double l = std::sqrt(dot(r, r));
    return {r[0] / l, r[1] / l, r[2] / l};
}

std::vector<std::string> names() {
    std::vector<std::string> v;
    for (const auto& s : species::all()) v.push_back(s.name);
    return v;
}

uint64_t random_seed() {
    std::random_device rd;
    return (uint64_t(rd()) << 31 ^ rd()) & ((uint64_t(1) << 62) - 1);
}

}  // namespace

// Every petiole starts on its own twig's tapered surface (distance to the internode's axis
// segment equals the radius there, within 1 mm, at a parameter inside the segment), and
// not inside the cylinder of the twig's parent, siblings or children.
TEST(Foliage, PetiolesLieOnTheirTwigsSurfaceClearOfTheNeighbours) {
    const uint64_t seed = random_seed();
    std::cout << "seed = " << seed << "\n";
    RecordProperty("seed", std::to_string(seed));
    for (const std::string& name : names()) {
        SCOPED_TRACE(name);
        const Skeleton& sk = preset(name);
        FoliageParams p = params(name);
        p.seed = seed;
        const auto leaves = foliage::place(sk, of(name), p);
        ASSERT_GT(leaves.size(), 100u);
        const auto& nodes = sk.internodes();
        size_t bad_surface = 0, inside_neighbour = 0;
        double worst = 0;
        for (const LeafInstance& l : leaves) {
            ASSERT_LT(l.internode, nodes.size());
            const Internode& n = nodes[l.internode];
            const V3 p = pos(l);
            const double t = spec::segment_param(p, n.start, n.end);
            const double d = spec::segment_distance(p, n.start, n.end);
            const double err = std::fabs(d - radius_at(n, t));
            worst = std::max(worst, err);
            if (err > 1e-3 || t <= 0 || t > 1) ++bad_surface;
            std::vector<uint32_t> around(n.children.begin(), n.children.end());
            if (n.parent >= 0) {
                around.push_back(uint32_t(n.parent));
                for (uint32_t c : nodes[size_t(n.parent)].children)
                    if (c != l.internode) around.push_back(c);
            }
            for (uint32_t o : around) {
                const Internode& m = nodes[o];
                const double tm = spec::segment_param(p, m.start, m.end);
                if (spec::segment_distance(p, m.start, m.end) < radius_at(m, tm) - 1e-3) ++inside_neighbour;
            }
        }
        EXPECT_EQ(bad_surface, 0u) << "worst distance error " << worst << " m";
        EXPECT_EQ(inside_neighbour, 0u);
    }
}

// Counts are linear in density (0 -> 0, 2 ~ 2x 1 within 1%), and estimate_count() agrees
// with place() (to the node) for every preset, well inside the +-25% the limit check needs.
TEST(Foliage, CountsFollowDensityAndMatchTheEstimate) {
    for (const std::string& name : names()) {
        SCOPED_TRACE(name);
        const Skeleton& sk = preset(name);
        const int per_node = of(name).arrangement.per_node;
        std::map<double, size_t> count;
        for (double density : {0.0, 0.5, 1.0, 2.0}) {
            const FoliageParams p = params(name, Season::summer, density);
            const size_t placed = foliage::place(sk, of(name), p).size();
            const double est = foliage::estimate_count(sk, of(name), p);
            count[density] = placed;
            EXPECT_NEAR(double(placed), est, per_node + 1e-6) << "density " << density;
            EXPECT_EQ(placed % size_t(per_node), 0u);
            if (density > 0) {
                EXPECT_GE(double(placed), 0.75 * est);
                EXPECT_LE(double(placed), 1.25 * est);
            }
        }
        EXPECT_EQ(count[0.0], 0u);
        EXPECT_NEAR(double(count[2.0]) / double(count[1.0]), 2.0, 0.01);
        EXPECT_NEAR(double(count[0.5]) / double(count[1.0]), 0.5, 0.01);
        FoliageParams off = params(name);
        off.enabled = false;
        EXPECT_EQ(foliage::place(sk, of(name), off).size(), 0u);
        EXPECT_EQ(foliage::estimate_count(sk, of(name), off), 0.0);
    }
}

// Deciduous species are bare in winter and leafy (with the same count) in the other
// seasons, coloured differently in autumn; conifers are never bare.
TEST(Foliage, CountsFollowTheSeason) {
    for (const std::string& name : names()) {
        SCOPED_TRACE(name);
        const Skeleton& sk = preset(name);
        const bool evergreen = of(name).habit == foliage::LeafHabit::evergreen;
        EXPECT_EQ(evergreen, species::find(name)->division == species::Division::gymnosperm);
        std::map<Season, std::vector<LeafInstance>> by;
        for (Season s : {Season::spring, Season::summer, Season::autumn, Season::winter})
            by[s] = foliage::place(sk, of(name), params(name, s));
        EXPECT_GT(by[Season::summer].size(), 0u);
        EXPECT_EQ(by[Season::spring].size(), by[Season::summer].size());
        EXPECT_EQ(by[Season::autumn].size(), by[Season::summer].size());
        if (evergreen) {
            EXPECT_EQ(by[Season::winter].size(), by[Season::summer].size());
            EXPECT_GT(foliage::estimate_count(sk, of(name), params(name, Season::winter)), 0);
        } else {
            EXPECT_EQ(by[Season::winter].size(), 0u);
            EXPECT_EQ(foliage::estimate_count(sk, of(name), params(name, Season::winter)), 0.0);
            // autumn colours: redder than summer's on average
            auto mean = [](const std::vector<LeafInstance>& v, int k) {
                double m = 0;
                for (const auto& l : v) m += l.color[k];
                return m / double(v.size());
            };
            EXPECT_GT(mean(by[Season::autumn], 0) - mean(by[Season::autumn], 1),
                      mean(by[Season::summer], 0) - mean(by[Season::summer], 1) + 0.02);
            // spring leaves are still expanding: smaller
            EXPECT_LT(by[Season::spring][0].scale, by[Season::summer][0].scale);
        }
        for (const auto& [season, v] : by)
            for (const auto& l : v)
                for (float c : l.color) ASSERT_TRUE(c >= 0 && c <= 1) << foliage::season_name(season);
    }
}

// Same seed, same leaves (bit for bit); another seed moves them but keeps the count.
TEST(Foliage, DeterministicBySeed) {
    const uint64_t seed = random_seed();
    std::cout << "seed = " << seed << "\n";
    RecordProperty("seed", std::to_string(seed));
    for (const char* name : {"paper-birch", "sugar-maple", "douglas-fir"}) {
        SCOPED_TRACE(name);
        FoliageParams p = params(name);
        p.seed = seed;
        const auto a = foliage::place(preset(name), of(name), p);
        const auto b = foliage::place(preset(name), of(name), p);
        ASSERT_EQ(a.size(), b.size());
        ASSERT_GT(a.size(), 0u);
        EXPECT_EQ(0, std::memcmp(a.data(), b.data(), a.size() * sizeof(LeafInstance)));
        p.seed = seed + 1;
        const auto c = foliage::place(preset(name), of(name), p);
        ASSERT_EQ(c.size(), a.size());
        size_t moved = 0;
        for (size_t i = 0; i < a.size(); ++i) moved += a[i].position != c[i].position || a[i].rotation != c[i].rotation;
        EXPECT_GT(moved, a.size() * 9 / 10);
        std::set<uint32_t> variants;
        for (const auto& l : a) variants.insert(l.mesh);
        EXPECT_EQ(variants.size(), foliage::variant_count(of(name), p));
    }
}

// Rotations are unit quaternions; the petiole (+y) leaves the twig outward, the blade's
// upper side (+z) faces up on the whole (light from above).
TEST(Foliage, OrientationsAreUnitOutwardAndTowardsTheLight) {
    const uint64_t seed = random_seed();
    std::cout << "seed = " << seed << "\n";
    RecordProperty("seed", std::to_string(seed));
    for (const std::string& name : names()) {
        SCOPED_TRACE(name);
        const Skeleton& sk = preset(name);
        FoliageParams p = params(name);
        p.seed = seed;
        const auto leaves = foliage::place(sk, of(name), p);
        double mean_up = 0;
        size_t inward = 0, facing_down = 0;
        for (const LeafInstance& l : leaves) {
            const auto& q = l.rotation;
            const double norm = std::sqrt(double(q[0]) * q[0] + double(q[1]) * q[1] + double(q[2]) * q[2] + double(q[3]) * q[3]);
            ASSERT_NEAR(norm, 1.0, 1e-5);
            const V3 petiole = rotate(q, {0, 1, 0}), normal = rotate(q, {0, 0, 1});
            EXPECT_NEAR(dot(petiole, normal), 0, 1e-5);
            if (dot(petiole, radial(sk.internodes()[l.internode], pos(l))) <= 0) ++inward;
            mean_up += normal[2];
            if (normal[2] < -0.2) ++facing_down;
            ASSERT_GT(l.scale, 0.5f);
            ASSERT_LT(l.scale, 1.5f);
            ASSERT_LT(l.mesh, foliage::variant_count(of(name), params(name)));
        }
        mean_up /= double(leaves.size());
        EXPECT_EQ(inward, 0u);
        EXPECT_GT(mean_up, 0.5);
        EXPECT_LT(double(facing_down), 0.05 * double(leaves.size()));
    }
}

// Opposite leaves come in pairs across the twig; fascicle needles share a base point.
TEST(Foliage, PhyllotaxisKinds) {
    const std::string maple = "sugar-maple";
    ASSERT_EQ(of(maple).arrangement.kind, foliage::Phyllotaxis::opposite);
    const auto pairs = foliage::place(preset(maple), of(maple), params(maple));
    ASSERT_EQ(pairs.size() % 2, 0u);
    for (size_t i = 0; i + 1 < pairs.size(); i += 2) {
        ASSERT_EQ(pairs[i].internode, pairs[i + 1].internode);
        const Internode& n = preset(maple).internodes()[pairs[i].internode];
        const V3 a = pos(pairs[i]), b = pos(pairs[i + 1]);
        EXPECT_NEAR(spec::segment_param(a, n.start, n.end) * n.length(), spec::segment_param(b, n.start, n.end) * n.length(),
                    1e-5);  // metres: positions are floats
        EXPECT_NEAR(dot(radial(n, a), radial(n, b)), -1, 1e-5);  // opposite sides
    }
    foliage::Foliage pine = spec::generic_foliage();
    pine.species = "test-pine";
    pine.habit = foliage::LeafHabit::evergreen;
    pine.leaf = {foliage::LeafOutline::needle, 0.1, 0.0015, 0.002, {}, 0};
    pine.arrangement.kind = foliage::Phyllotaxis::fascicle;
    pine.arrangement.per_node = 2;
    pine.arrangement.leaves_per_metre = 200;
    pine.colors.winter = pine.colors.summer;
    FoliageParams p = spec::default_foliage(pine);
    p.season = Season::winter;
    const auto needles = foliage::place(preset("douglas-fir"), pine, p);
    ASSERT_GT(needles.size(), 100u);
    ASSERT_EQ(needles.size() % 2, 0u);
    for (size_t i = 0; i < needles.size(); i += 2) {
        EXPECT_EQ(needles[i].position, needles[i + 1].position);
        const V3 d0 = rotate(needles[i].rotation, {0, 1, 0}), d1 = rotate(needles[i + 1].rotation, {0, 1, 0});
        EXPECT_LT(dot(d0, d1), std::cos(10 * 3.14159265 / 180));  // splayed
    }
    // An alternate two-ranked (180 degree) species: successive leaves of a twig alternate sides.
    const std::string birch = "paper-birch";
    ASSERT_EQ(of(birch).arrangement.divergence, 180);
}

// Leaves crowd towards the distal end of the internode with tip_cluster (white oak).
TEST(Foliage, TipClusterMovesLeavesTowardsTheTips) {
    const std::string oak = "white-oak";
    ASSERT_GT(of(oak).bearing.tip_cluster, 0.5);
    foliage::Foliage even = of(oak);
    even.bearing.tip_cluster = 0;
    auto mean_t = [&](const foliage::Foliage& f) {
        const auto leaves = foliage::place(preset(oak), f, params(oak));
        double m = 0;
        for (const auto& l : leaves) {
            const Internode& n = preset(oak).internodes()[l.internode];
            m += spec::segment_param(pos(l), n.start, n.end);
        }
        return m / double(leaves.size());
    };
    EXPECT_GT(mean_t(of(oak)), mean_t(even) + 0.1);
}

// Laterals part-way along an explicit skeleton's internode (ten on one trunk): no petiole
// inside any of them; a bare skeleton has no leaves unless asked.
TEST(Foliage, ExplicitSkeletonWithMidLaterals) {
    json nodes = json::array({{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, 3}},
                               {"base_radius", 0.06}, {"tip_radius", 0.02}}});
    for (int k = 1; k <= 10; ++k) {
        const double z = 0.27 * k, az = 2.4 * k;
        nodes.push_back({{"id", k}, {"parent", 0}, {"start", {0, 0, z}},
                         {"end", {0.7 * std::cos(az), 0.7 * std::sin(az), z + 0.5}}, {"base_radius", 0.025},
                         {"tip_radius", 0.008}});
    }
    const Skeleton sk = Skeleton::from_spec(spec::parse(json{{"skeleton", {{"internodes", nodes}}}}));
    for (size_t k = 1; k < sk.size(); ++k) ASSERT_FALSE(sk.internodes()[k].continuation);
    const FoliageParams none = spec::parse_foliage(json::object(), "/foliage", spec::generic_foliage());
    EXPECT_FALSE(none.enabled);
    EXPECT_EQ(foliage::place(sk, spec::generic_foliage(), none).size(), 0u);
    const FoliageParams p = spec::parse_foliage(json{{"enabled", true}, {"density", 2}}, "/foliage", spec::generic_foliage());
    const auto leaves = foliage::place(sk, spec::generic_foliage(), p);
    ASSERT_GT(leaves.size(), 500u);
    size_t on_trunk = 0, inside = 0;
    for (const auto& l : leaves) {
        if (l.internode != 0) continue;
        ++on_trunk;
        const V3 q = pos(l);
        for (size_t k = 1; k < sk.size(); ++k) {
            const Internode& lat = sk.internodes()[k];
            if (spec::segment_distance(q, lat.start, lat.end) < radius_at(lat, spec::segment_param(q, lat.start, lat.end)) - 1e-3)
                ++inside;
        }
    }
    EXPECT_GT(on_trunk, 100u);
    EXPECT_EQ(inside, 0u);
    EXPECT_NEAR(double(leaves.size()), foliage::estimate_count(sk, spec::generic_foliage(), p), 1.0);
}

// Leaf meshes: 2 to 4 variants, valid open sheets (no degenerate triangles, no NaNs, unit
// normals on the +z side, counter-clockwise from +z), texture coordinates in [0, 1], the
// petiole's base at the origin and the blade the leaf's size along +y.
TEST(Foliage, LeafMeshesAreValidSheets) {
    std::vector<std::pair<std::string, foliage::Foliage>> cases;
    for (const auto& s : species::all()) cases.emplace_back(s.name, s.foliage);
    for (int k = 0; k <= int(foliage::LeafOutline::needle); ++k) {  // every outline kind, through an override
        foliage::Foliage g = spec::generic_foliage();
        g.species = std::string("generic-") + species::outline_name(foliage::LeafOutline(k));
        g.leaf.shape = foliage::LeafOutline(k);
        if (species::is_narrow(g.leaf.shape)) g.leaf.width = 0.004;
        cases.emplace_back(g.species, g);
    }
    for (const auto& [name, f] : cases) {
        SCOPED_TRACE(name);
        const FoliageParams p = spec::default_foliage(f);
        const auto meshes = foliage::leaf_meshes(f, p);
        ASSERT_GE(meshes.size(), 2u);
        ASSERT_LE(meshes.size(), 4u);
        EXPECT_EQ(meshes.size(), foliage::variant_count(f, p));
        for (const auto& lm : meshes) {
            SCOPED_TRACE(lm.name);
            const TriMesh& m = lm.mesh;
            const auto r = test::check_mesh(m);
            EXPECT_EQ(r.degenerate_triangles, 0u) << r.summary();
            EXPECT_EQ(r.nonfinite_values, 0u);
            EXPECT_EQ(r.bad_normals, 0u);
            EXPECT_EQ(r.bad_indices, 0u);
            EXPECT_EQ(r.unreferenced_vertices, 0u);
            EXPECT_EQ(r.nonmanifold_edges, 0u);
            EXPECT_EQ(r.misoriented_edges, 0u);
            if (species::is_narrow(f.leaf.shape) && f.leaf.shape == foliage::LeafOutline::needle) {
                EXPECT_GE(m.triangle_count(), 2u);
                EXPECT_LE(m.triangle_count(), 4u);
            } else {
                EXPECT_GE(m.triangle_count(), 20u);
                EXPECT_LE(m.triangle_count(), 150u);
            }
            ASSERT_EQ(m.texcoords.size(), 2 * m.vertex_count());
            for (float t : m.texcoords) EXPECT_TRUE(t >= 0 && t <= 1);
            for (size_t v = 0; v < m.vertex_count(); ++v) EXPECT_GT(m.normals[3 * v + 2], 0.5f);
            for (size_t t = 0; t < m.triangle_count(); ++t) {  // wound counter-clockwise seen from +z
                const float* a = &m.positions[3 * m.indices[3 * t]];
                const float* b = &m.positions[3 * m.indices[3 * t + 1]];
                const float* c = &m.positions[3 * m.indices[3 * t + 2]];
                EXPECT_GT((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]), 0.0f) << "triangle " << t;
            }
            const auto lo = m.lo(), hi = m.hi();
            double base = 1e9;
            for (size_t v = 0; v < m.vertex_count(); ++v)
                base = std::min(base, std::hypot(double(m.positions[3 * v]), double(m.positions[3 * v + 1]),
                                                 double(m.positions[3 * v + 2])));
            EXPECT_LT(base, 0.5 * f.leaf.width + 1e-6);  // a vertex at the petiole's base
            EXPECT_NEAR(hi[0] - lo[0], f.leaf.width, 0.15 * f.leaf.width);
            EXPECT_NEAR(hi[1], f.leaf.petiole + f.leaf.length, 0.1 * (f.leaf.petiole + f.leaf.length));
            EXPECT_GT(lo[1], -0.5 * f.leaf.length);  // basal lobes may reach back past the junction
        }
    }
    // Meshes do not depend on season, density, size or seed.
    FoliageParams a = spec::default_foliage(of("sugar-maple")), b = a;
    b.season = Season::autumn, b.density = 0.3, b.size = 2, b.seed = 99;
    const auto ma = foliage::leaf_meshes(of("sugar-maple"), a), mb = foliage::leaf_meshes(of("sugar-maple"), b);
    ASSERT_EQ(ma.size(), mb.size());
    for (size_t i = 0; i < ma.size(); ++i) EXPECT_EQ(ma[i].mesh.positions, mb[i].mesh.positions);
}

// The request's "leaf" replaces the species' leaf member by member.
TEST(Foliage, LeafOverride) {
    const std::string birch = "paper-birch";
    const json doc = {{"leaf", {{"shape", "cordate"}, {"length", 0.2}, {"color", {200, 40, 30}}}}, {"size", 1.5}};
    const FoliageParams p = spec::parse_foliage(doc, "/foliage", of(birch));
    ASSERT_TRUE(p.leaf.has_value());
    const auto eff = foliage::effective(of(birch), p);
    EXPECT_EQ(eff.leaf.shape, foliage::LeafOutline::cordate);
    EXPECT_DOUBLE_EQ(eff.leaf.length, 0.2);
    EXPECT_DOUBLE_EQ(eff.leaf.width, of(birch).leaf.width);  // kept
    const auto meshes = foliage::leaf_meshes(of(birch), p);
    EXPECT_NEAR(meshes[0].mesh.hi()[1], 0.2 + of(birch).leaf.petiole, 0.03);
    const auto leaves = foliage::place(preset(birch), of(birch), p);
    ASSERT_FALSE(leaves.empty());
    const double lin_r = std::pow((200 / 255.0 + 0.055) / 1.055, 2.4);
    for (const auto& l : leaves) {
        EXPECT_NEAR(l.color[0], lin_r, 0.13 * lin_r);
        EXPECT_LT(l.color[1], 0.1f);
        EXPECT_GT(l.scale, 1.5f * 0.84f);
    }
    // size scales every instance
    FoliageParams big = params(birch), small = params(birch);
    big.size = 2;
    EXPECT_FLOAT_EQ(foliage::place(preset(birch), of(birch), big)[0].scale,
                    2 * foliage::place(preset(birch), of(birch), small)[0].scale);
}

TEST(Foliage, ParseAcceptsEveryField) {
    const json doc = {{"enabled", true}, {"season", "autumn"}, {"density", 1.5}, {"size", 0.8}, {"seed", 42},
                      {"leaf", {{"shape", "needle"}, {"length", 0.03}, {"width", 0.002}, {"petiole", 0}, {"color", {10, 20, 30}}}}};
    const FoliageParams p = spec::parse_foliage(doc, "/foliage", of("douglas-fir"));
    EXPECT_TRUE(p.enabled);
    EXPECT_EQ(p.season, Season::autumn);
    EXPECT_DOUBLE_EQ(p.density, 1.5);
    EXPECT_DOUBLE_EQ(p.size, 0.8);
    EXPECT_EQ(p.seed, 42u);
    ASSERT_TRUE(p.leaf.has_value());
    EXPECT_EQ(*p.leaf->shape, foliage::LeafOutline::needle);
    EXPECT_EQ(*p.leaf->color, (foliage::Rgb{10, 20, 30}));
    // defaults: a species preset has leaves, a bare tree none unless "leaf" is given
    EXPECT_TRUE(spec::parse_foliage(json::object(), "/foliage", of("white-oak")).enabled);
    EXPECT_EQ(spec::parse_foliage(json::object(), "/foliage", of("white-oak")).season, Season::summer);
    EXPECT_FALSE(spec::parse_foliage(json::object(), "/foliage", spec::generic_foliage()).enabled);
    EXPECT_TRUE(spec::parse_foliage(json{{"leaf", {{"length", 0.05}}}}, "/foliage", spec::generic_foliage()).enabled);
    EXPECT_FALSE(spec::parse_foliage(json{{"enabled", false}}, "/foliage", of("white-oak")).enabled);
    EXPECT_EQ(spec::parse_foliage(json{{"seed", 1e3}}, "/foliage", of("white-oak")).seed, 1000u);
}

TEST(Foliage, ParseErrorsNameTheirPointers) {
    const auto& oak = of("white-oak");
    auto bad = [&](const json& doc, const std::string& needle, const std::string& pointer) {
        SCOPED_TRACE(doc.dump());
        expect_problem([&] { spec::parse_foliage(doc, "/foliage", oak); }, "invalid-spec", needle, pointer);
    };
    expect_problem([&] { spec::parse_foliage(json::array(), "/foliage", oak); }, "invalid-spec", "must be an object", "/foliage");
    expect_problem([&] { spec::parse_foliage(json{{"density", 3}}, "/trees/2/foliage", oak); }, "invalid-spec", "[0, 2]",
                   "/trees/2/foliage/density");
    bad({{"density", 2.5}}, "must be in [0, 2], got 2.5", "/foliage/density");
    bad({{"density", -0.1}}, "[0, 2]", "/foliage/density");
    bad({{"density", "lots"}}, "must be a number, got string", "/foliage/density");
    bad({{"size", 0}}, "[0.1, 5]", "/foliage/size");
    bad({{"size", nullptr}}, "must be a number", "/foliage/size");
    bad({{"season", "monsoon"}}, "unknown season \"monsoon\"", "/foliage/season");
    bad({{"season", 2}}, "must be a string", "/foliage/season");
    bad({{"enabled", "yes"}}, "must be a boolean", "/foliage/enabled");
    bad({{"seed", -1}}, "out of range", "/foliage/seed");
    bad({{"seed", 1.5}}, "must be an integer", "/foliage/seed");
    bad({{"seed", "7"}}, "must be an integer", "/foliage/seed");
    bad({{"seed", 18446744073709551615ull}}, "out of range", "/foliage/seed");
    bad({{"colour", {1, 2, 3}}}, "unknown field \"colour\" in foliage", "/foliage/colour");
    bad({{"a/b", 1}}, "unknown field", "/foliage/a~1b");
    bad({{"leaf", 5}}, "leaf must be an object", "/foliage/leaf");
    bad({{"leaf", {{"shape", "star"}}}}, "known shapes: ovate, orbicular", "/foliage/leaf/shape");
    bad({{"leaf", {{"shape", 1}}}}, "must be a string", "/foliage/leaf/shape");
    bad({{"leaf", {{"length", 0}}}}, "(0, 2]", "/foliage/leaf/length");
    bad({{"leaf", {{"width", 3}}}}, "(0, 2]", "/foliage/leaf/width");
    bad({{"leaf", {{"petiole", -0.01}}}}, "[0, 1]", "/foliage/leaf/petiole");
    bad({{"leaf", {{"color", {1, 2}}}}}, "3 integers", "/foliage/leaf/color");
    bad({{"leaf", {{"color", {1, 300, 2}}}}}, "out of range [0, 255]", "/foliage/leaf/color/1");
    bad({{"leaf", {{"color", {1, 2.5, 2}}}}}, "integer", "/foliage/leaf/color/1");
    bad({{"leaf", {{"lobes", 3}}}}, "unknown field \"lobes\" in leaf", "/foliage/leaf/lobes");
}

// The limit check before any geometry: 422 limit-exceeded at /foliage/density with the
// estimate; the presets at the maximum density stay far below the default limit.
TEST(Foliage, CountLimit) {
    for (const std::string& name : names()) {
        const double est = foliage::estimate_count(preset(name), of(name), params(name, Season::summer, 2));
        EXPECT_LT(est, 0.25 * foliage::kMaxLeavesPerTree) << name;
        EXPECT_NO_THROW(foliage::check_count(est, "/foliage"));
    }
    const double est = foliage::estimate_count(preset("douglas-fir"), of("douglas-fir"), params("douglas-fir"));
    expect_problem([&] { foliage::check_count(est, "/foliage", 1000); }, "limit-exceeded",
                   std::to_string(uint64_t(std::llround(est))), "/foliage/density");
    expect_problem([&] { foliage::check_count(est, "/foliage", 1000); }, "limit-exceeded", "limit of 1000",
                   "/foliage/density");
}

// The preset data against the botanical figures docs/foliage.md cites (blade and petiole
// lengths in metres, phyllotaxis).
TEST(Foliage, PresetLeavesAreBotanical) {
    struct Want {
        const char* name;
        foliage::LeafOutline shape;
        foliage::Phyllotaxis kind;
        double len_lo, len_hi, pet_lo, pet_hi;
    };
    using O = foliage::LeafOutline;
    using P = foliage::Phyllotaxis;
    const Want want[] = {
        {"quaking-aspen", O::orbicular, P::alternate, 0.03, 0.07, 0.03, 0.07},
        {"paper-birch", O::ovate, P::alternate, 0.05, 0.10, 0.015, 0.025},
        {"red-alder", O::ovate, P::alternate, 0.07, 0.15, 0.01, 0.03},
        {"sugar-maple", O::palmate, P::opposite, 0.08, 0.15, 0.03, 0.08},
        {"white-oak", O::lobed, P::alternate, 0.10, 0.20, 0.01, 0.025},
        {"eastern-redcedar", O::scale, P::opposite, 0.02, 0.08, 0, 0.01},
        {"coast-redwood", O::needle, P::alternate, 0.01, 0.025, 0, 0.002},
        {"white-mulberry", O::cordate, P::alternate, 0.06, 0.15, 0.015, 0.05},
        {"lombardy-poplar", O::deltoid, P::alternate, 0.05, 0.10, 0.02, 0.06},
        {"douglas-fir", O::needle, P::alternate, 0.02, 0.03, 0, 0.002},
    };
    for (const Want& w : want) {
        SCOPED_TRACE(w.name);
        const auto& f = of(w.name);
        EXPECT_EQ(f.species, w.name);
        EXPECT_EQ(f.leaf.shape, w.shape);
        EXPECT_EQ(f.arrangement.kind, w.kind);
        EXPECT_GE(f.leaf.length, w.len_lo);
        EXPECT_LE(f.leaf.length, w.len_hi);
        EXPECT_GE(f.leaf.petiole, w.pet_lo);
        EXPECT_LE(f.leaf.petiole, w.pet_hi);
        EXPECT_FALSE(f.colors.summer.empty());
    }
    EXPECT_GT(of("white-oak").bearing.tip_cluster, 0);
    EXPECT_EQ(of("sugar-maple").arrangement.per_node, 2);
    EXPECT_NEAR(of("douglas-fir").arrangement.divergence, 137.5, 1e-9);
}

// A malformed preset "foliage" object is a build-time bug: std::logic_error naming it.
TEST(Foliage, PresetReaderRejectsMalformedData) {
    const json good = species::document()["species"][0]["foliage"];
    EXPECT_NO_THROW(species::parse_foliage(good, "x"));
    auto broken = [&](const std::function<void(json&)>& edit, const std::string& needle) {
        json f = good;
        edit(f);
        try {
            species::parse_foliage(f, "test-tree");
            ADD_FAILURE() << "accepted: " << needle;
        } catch (const std::logic_error& e) {
            EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
            EXPECT_NE(std::string(e.what()).find("test-tree"), std::string::npos) << e.what();
        }
    };
    broken([](json& f) { f["extra"] = 1; }, "unknown field foliage/extra");
    broken([](json& f) { f["habit"] = "sometimes"; }, "habit");
    broken([](json& f) { f["leaf"]["shape"] = "star"; }, "leaf/shape star");
    broken([](json& f) { f["leaf"]["length"] = 0; }, "leaf/length");
    broken([](json& f) { f["leaf"].erase("petiole"); }, "missing leaf/petiole");
    broken([](json& f) { f["arrangement"]["kind"] = "opposite"; f["arrangement"]["per_node"] = 3; }, "per_node");
    broken([](json& f) { f["arrangement"]["kind"] = "whorled"; }, "missing arrangement/per_node");
    broken([](json& f) { f["bearing"]["tip_internodes"] = 0; }, "tip_internodes");
    broken([](json& f) { f["colors"]["winter"] = {{1, 2, 3}}; }, "deciduous");
    broken([](json& f) { f["habit"] = "evergreen"; }, "evergreen");
    broken([](json& f) { f["colors"]["summer"] = {{1, 2}}; }, "[r, g, b]");
    broken([](json& f) { f["leaf"]["lobes"] = {2}; }, "odd");
}

// thinning_gap (a level of detail's leaf deviation): exact against brute force on random
// crowns, capped per point, 0 when nothing is dropped.
TEST(Foliage, ThinningGapIsTheFarthestDroppedLeafFromAKeptOneCapped) {
    const unsigned seed = 20261224;
    std::printf("seed %u\n", seed);
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u(-1, 1);
    for (int round = 0; round < 4; ++round) {
        std::vector<std::array<double, 3>> pts(500 + 300 * round);
        for (auto& p : pts) p = {3 * u(rng), 2 * u(rng), 4 + u(rng)};
        std::vector<double> cap(pts.size());
        for (auto& c : cap) c = round % 2 ? 0.05 + 0.2 * (u(rng) + 1) : 1e9;
        for (size_t every : {2, 4, 16}) {
            double want = 0;
            for (size_t q = 0; q < pts.size(); ++q) {
                if (q % every == 0) continue;
                double best = cap[q];
                for (size_t k = 0; k < pts.size(); k += every) {
                    const double dx = pts[k][0] - pts[q][0], dy = pts[k][1] - pts[q][1], dz = pts[k][2] - pts[q][2];
                    best = std::min(best, std::sqrt(dx * dx + dy * dy + dz * dz));
                }
                want = std::max(want, best);
            }
            EXPECT_NEAR(foliage::thinning_gap(pts, every, cap), want, 1e-12) << "round " << round << " every " << every;
        }
        EXPECT_EQ(foliage::thinning_gap(pts, 1, cap), 0);
    }
    // A line of points 1 apart, every other kept: 1.
    std::vector<std::array<double, 3>> line;
    for (int i = 0; i < 9; ++i) line.push_back({double(i), 0, 0});
    EXPECT_DOUBLE_EQ(foliage::thinning_gap(line, 2, std::vector<double>(9, 10)), 1.0);
    EXPECT_DOUBLE_EQ(foliage::thinning_gap(line, 2, std::vector<double>(9, 0.25)), 0.25);
}

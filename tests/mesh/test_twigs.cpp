// Twigs thinner than the grid (issue 24 part 1, mesh/twigs.hpp): which internodes are
// tubes, the wood skeleton without them, and the tubes themselves -- closed, manifold,
// outward, one component per chain, radii on the taper, the start inside the parent, and
// texture coordinates by the BlobTree's frame rule.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "kernels/field.h"
#include "mesh/twigs.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"
#include "support/mesh_check.hpp"

using namespace cambium;
using nlohmann::json;
using P3 = std::array<double, 3>;

namespace {

constexpr double kPi = 3.14159265358979323846;

json node(int id, json parent, P3 a, P3 b, double rb, double rt) {
    return {{"id", id}, {"parent", parent}, {"start", a}, {"end", b}, {"base_radius", rb}, {"tip_radius", rt}};
}

spec::TreeSpec parse(const json& nodes, double voxel = 0.01, json model = {{"type", "blobtree"}}) {
    return spec::parse({{"skeleton", {{"internodes", nodes}}}, {"model", model}, {"mesh", {{"voxel_size", voxel}}}});
}

// A trunk (wood) with a continuation twig of three internodes, a lateral on the twig and
// a lateral on the trunk, all thinner than 1.5 voxels of 0.01, and a thick limb.
json twig_tree() {
    return json::array({
        node(0, nullptr, {0, 0, 0}, {0, 0, 0.5}, 0.05, 0.04),
        node(1, 0, {0, 0, 0.5}, {0.02, 0.01, 0.7}, 0.012, 0.010),   // twig chain: 1 -> 2 -> 3
        node(2, 1, {0.02, 0.01, 0.7}, {0.05, 0.0, 0.9}, 0.010, 0.008),
        node(3, 2, {0.05, 0.0, 0.9}, {0.06, 0.03, 1.05}, 0.008, 0.005),
        node(4, 2, {0.035, 0.005, 0.8}, {0.15, 0.05, 0.85}, 0.006, 0.004),  // lateral on the twig
        node(5, 0, {0, 0, 0.25}, {-0.2, 0.05, 0.4}, 0.008, 0.005),          // lateral on the trunk
        node(6, 0, {0, 0, 0.5}, {-0.1, -0.1, 0.8}, 0.03, 0.02),             // a thick limb: wood
    });
}

double dist(const P3& a, const P3& b) { return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2])); }
P3 pos(const TriMesh& m, size_t v) { return {m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]}; }

struct Made {
    Skeleton sk;
    mesh::TubeSelection sel;
    std::vector<model::InternodeAxis> axes;
    TriMesh mesh;
    mesh::TubeStats stats;
};
Made make(const spec::TreeSpec& s) {
    Made m{Skeleton::from_spec(s), {}, {}, {}, {}};
    m.sel = mesh::select_tubes(m.sk, s.mesh.voxel_size);
    m.axes = model::internode_axes(m.sk, s.model);
    m.mesh = mesh::make_tubes(m.sk, m.axes, m.sel, s.mesh.voxel_size, &m.stats);
    return m;
}

// The vertices of the tube whose first ring is `first` (n sides): ring k, side j.
size_t ring_vertex(size_t first, int n, size_t k, int j) { return first + k * size_t(n) + size_t(j); }

}  // namespace

TEST(Twigs, SelectionByRadiusAndParent) {
    const spec::TreeSpec s = parse(twig_tree());
    const Skeleton sk = Skeleton::from_spec(s);
    const mesh::TubeSelection sel = mesh::select_tubes(sk, 0.01);
    // by id (the skeleton keeps id order here)
    EXPECT_EQ(std::vector<char>(sel.tube.begin(), sel.tube.end()), (std::vector<char>{0, 1, 1, 1, 1, 1, 0}));
    EXPECT_EQ(sel.tube, sel.drop);
    EXPECT_EQ(sel.tubes, 5u);
    EXPECT_DOUBLE_EQ(sel.min_radius, 0.004);
    EXPECT_FALSE(sel.no_wood);
    // a thick internode under a tube is a tube (a tube carries only tubes)
    json nodes = twig_tree();
    nodes[3]["base_radius"] = 0.05;
    EXPECT_TRUE(mesh::select_tubes(Skeleton::from_spec(parse(nodes)), 0.01).tube[3]);
    // a root thinner than the grid: the whole tree is tubes, there is no wood
    nodes[0]["base_radius"] = 0.01;
    nodes[0]["tip_radius"] = 0.01;
    const mesh::TubeSelection s2 = mesh::select_tubes(Skeleton::from_spec(parse(nodes)), 0.01);
    EXPECT_TRUE(s2.no_wood);
    EXPECT_EQ(s2.tubes, 7u);
    EXPECT_EQ(std::count(s2.drop.begin(), s2.drop.end(), 1), 7);
    // the threshold is strict: 1.5 voxels exactly is wood
    EXPECT_FALSE(mesh::select_tubes(sk, 0.012 / 1.5).tube[1]);
    EXPECT_TRUE(mesh::select_tubes(sk, 0.012 / 1.5 * 1.0001).tube[1]);
    // coarser voxels make more tubes, finer ones fewer
    EXPECT_GT(mesh::select_tubes(sk, 0.04).tubes, sel.tubes);
    EXPECT_EQ(mesh::select_tubes(sk, 0.001).tubes, 0u);
}

TEST(Twigs, SelectionLeavesTheModelsCutsAndScars) {
    json nodes = twig_tree();
    nodes[1]["pruned"] = 0.5;  // a thin pruned twig: a tube to its cut, nothing below
    nodes[5]["scar"] = true;   // a thin scar on wood: stays in the field (stub and dimple)
    const Skeleton sk = Skeleton::from_spec(parse(nodes));
    const mesh::TubeSelection sel = mesh::select_tubes(sk, 0.01);
    EXPECT_TRUE(sel.tube[1]);
    EXPECT_FALSE(sel.tube[2]);
    EXPECT_FALSE(sel.tube[3]);
    EXPECT_FALSE(sel.tube[4]);
    EXPECT_TRUE(sel.drop[2] && sel.drop[3] && sel.drop[4]);  // under a tube: not in the wood either
    EXPECT_FALSE(sel.tube[5]);
    EXPECT_FALSE(sel.drop[5]);
    mesh::TubeStats st;
    const TriMesh m = mesh::make_tubes(sk, model::internode_axes(sk, {}), sel, 0.01, &st);
    EXPECT_EQ(st.tubes, 1u);
    EXPECT_EQ(st.internodes, 1u);
    EXPECT_VALID_SOLIDS(m, 1);
    // the cut: nothing beyond half of internode 1 along its axis
    const Internode& n = sk.internodes()[1];
    const double L = n.length();
    const P3 u = {(n.end[0] - n.start[0]) / L, (n.end[1] - n.start[1]) / L, (n.end[2] - n.start[2]) / L};
    for (size_t v = 0; v < m.vertex_count(); ++v) {
        const P3 p = pos(m, v);
        const double along = (p[0] - n.start[0]) * u[0] + (p[1] - n.start[1]) * u[1] + (p[2] - n.start[2]) * u[2];
        EXPECT_LE(along, 0.5 * L + 1e-6);
    }
    // a scarred twig under a tube is left out with the branch it stands for
    nodes = twig_tree();
    nodes[4]["scar"] = true;
    const mesh::TubeSelection s2 = mesh::select_tubes(Skeleton::from_spec(parse(nodes)), 0.01);
    EXPECT_FALSE(s2.tube[4]);
    EXPECT_TRUE(s2.drop[4]);
}

TEST(Twigs, WoodSkeletonWithoutTheTubes) {
    const Skeleton sk = Skeleton::from_spec(parse(twig_tree()));
    const mesh::TubeSelection sel = mesh::select_tubes(sk, 0.01);
    const Skeleton wood = sk.without(sel.drop);
    ASSERT_EQ(wood.size(), 2u);
    EXPECT_EQ(wood.internodes()[0].id, 0);
    EXPECT_EQ(wood.internodes()[1].id, 6);
    EXPECT_EQ(wood.internodes()[1].parent, 0);
    EXPECT_EQ(wood.internodes()[0].children, std::vector<uint32_t>{1});
    EXPECT_EQ(wood.root(), 0u);
    EXPECT_TRUE(wood.internodes()[1].continuation);
    EXPECT_NE(wood.hash(), sk.hash());
    // bounds of the rest: the twigs reached z = 1.05 + 0.005
    EXPECT_NEAR(wood.hi()[2], 0.8 + 0.02, 1e-12);
    EXPECT_NEAR(sk.hi()[2], 1.05 + 0.005, 1e-12);
    // nothing dropped: the same skeleton
    const Skeleton same = sk.without(std::vector<char>(sk.size(), 0));
    EXPECT_EQ(same.hash(), sk.hash());
    EXPECT_EQ(same.canonical(), sk.canonical());
    // a kept child of a dropped parent, the root, or the wrong size: refused
    std::vector<char> bad = sel.drop;
    bad[3] = 0;
    EXPECT_THROW(sk.without(bad), std::invalid_argument);
    bad.assign(sk.size(), 1);
    EXPECT_THROW(sk.without(bad), std::invalid_argument);
    EXPECT_THROW(sk.without(std::vector<char>(3, 0)), std::invalid_argument);
}

TEST(Twigs, SidesFromRadiusAndVoxel) {
    EXPECT_EQ(mesh::tube_sides(0.0001, 0.01), 4);
    EXPECT_EQ(mesh::tube_sides(0.005, 0.01), 4);  // 3.1 voxels round
    EXPECT_EQ(mesh::tube_sides(0.008, 0.01), 6);  // 5.0 voxels round
    EXPECT_EQ(mesh::tube_sides(0.0149, 0.01), 8);
    EXPECT_EQ(mesh::tube_sides(1.0, 0.01), 8);
}

// Closed, manifold, outward, no degenerate triangles, one component per chain.
TEST(Twigs, TubesAreClosedOutwardOnePerChain) {
    const Made m = make(parse(twig_tree()));
    // chains: 1 -> 2 -> 3 (continuations), 4 (a lateral on the twig), 5 (a lateral on the trunk)
    EXPECT_EQ(m.stats.tubes, 3u);
    EXPECT_EQ(m.stats.internodes, 5u);
    EXPECT_EQ(m.stats.triangles, m.mesh.triangle_count());
    const test::MeshReport r = test::check_mesh(m.mesh);
    EXPECT_TRUE(test::is_valid_solids(r, 3)) << r.summary();
    for (const auto& c : r.parts) EXPECT_EQ(c.euler, 2);  // each a sphere
    EXPECT_EQ(r.unreferenced_vertices, 0u);
    EXPECT_EQ(m.mesh.normals.size(), m.mesh.positions.size());
    EXPECT_EQ(m.mesh.texcoords.size(), 2 * m.mesh.vertex_count());
    // a fork: two continuation children of one tube start two chains, one of them the one
    // the chain follows (the most aligned)
    json nodes = twig_tree();
    nodes.push_back(node(7, 2, {0.05, 0.0, 0.9}, {0.12, -0.05, 1.0}, 0.007, 0.004));
    const Made f = make(parse(nodes));
    EXPECT_EQ(f.stats.tubes, 4u);
    EXPECT_VALID_SOLIDS(f.mesh, 4);
    // deterministic
    EXPECT_EQ(make(parse(twig_tree())).mesh.positions, m.mesh.positions);
}

// Each ring lies at its tapered radius; the joint ring at the larger of the two radii; the
// triangle count is 2 n per ring gap plus n per cap.
TEST(Twigs, RingsFollowTheTaper) {
    const json nodes = json::array({node(0, nullptr, {0, 0, 0}, {0, 0, 0.5}, 0.05, 0.04),
                                    node(1, 0, {0, 0, 0.5}, {0, 0.1, 0.8}, 0.012, 0.009),
                                    node(2, 1, {0, 0.1, 0.8}, {0.05, 0.1, 1.1}, 0.008, 0.003)});
    const Made m = make(parse(nodes));
    ASSERT_EQ(m.stats.tubes, 1u);
    const int n = mesh::tube_sides(0.012, 0.01);
    ASSERT_EQ(n, 8);
    EXPECT_EQ(m.mesh.triangle_count(), size_t(2 * n * 2 + 2 * n));
    EXPECT_EQ(m.mesh.vertex_count(), size_t(3 * n + 2));
    const P3 centres[3] = {{0, 0, 0.5}, {0, 0.1, 0.8}, {0.05, 0.1, 1.1}};
    const double radii[3] = {0.012, 0.009, 0.003};  // the joint: max(0.009 tip, 0.008 base)
    for (size_t k = 0; k < 3; ++k)
        for (int j = 0; j < n; ++j) EXPECT_NEAR(dist(pos(m.mesh, ring_vertex(0, n, k, j)), centres[k]), radii[k], 1e-6);
    // smooth normals: radial, tilted forward by the taper, unit
    for (size_t v = 0; v < m.mesh.vertex_count(); ++v) {
        const float* nn = &m.mesh.normals[3 * v];
        EXPECT_NEAR(std::sqrt(nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2]), 1.0, 1e-5);
    }
    // the start ring's normals point away from the axis
    for (int j = 0; j < n; ++j) {
        const P3 p = pos(m.mesh, ring_vertex(0, n, 0, j));
        const float* nn = &m.mesh.normals[3 * ring_vertex(0, n, 0, j)];
        const double radial = (p[0] - centres[0][0]) * nn[0] + (p[1] - centres[0][1]) * nn[1] + (p[2] - centres[0][2]) * nn[2];
        EXPECT_GT(radial / 0.012, 0.95);
    }
    // the tip cap's apex is tip_radius beyond the end, along the axis
    const P3 apex = pos(m.mesh, m.mesh.vertex_count() - 1);
    EXPECT_NEAR(dist(apex, centres[2]), 0.003, 1e-6);
}

// "tips": "bud" (model::bud_radius): a chain that ends at a branch tip ends in its terminal
// bud -- the crest ring at kBudSwell L of bud_width tip radii, the apex at L = bud_length
// tip radii past the tip along the axis -- and stays one closed outward solid; a chain that
// ends at a saw cut keeps its flat cap; the rest of the tube is the same.
TEST(Twigs, TerminalBudsEndTheTipChains) {
    const json nodes = json::array({node(0, nullptr, {0, 0, 0}, {0, 0, 0.5}, 0.05, 0.04),
                                    node(1, 0, {0, 0, 0.5}, {0, 0.1, 0.8}, 0.012, 0.009),
                                    node(2, 1, {0, 0.1, 0.8}, {0.05, 0.1, 1.1}, 0.008, 0.003)});
    const Made round = make(parse(nodes));
    const spec::TreeSpec s = parse(nodes, 0.01, {{"type", "blobtree"}, {"tips", "bud"}, {"bud_length", 5}, {"bud_width", 1.5}});
    ASSERT_TRUE(s.model.tip_buds);
    Made m{Skeleton::from_spec(s), {}, {}, {}, {}};
    m.sel = mesh::select_tubes(m.sk, 0.01);
    m.axes = model::internode_axes(m.sk, s.model);
    m.mesh = mesh::make_tubes(m.sk, m.axes, m.sel, 0.01, &m.stats, &s.model);
    EXPECT_VALID_SOLIDS(m.mesh, 1);
    const int n = mesh::tube_sides(0.012, 0.01);
    EXPECT_EQ(m.mesh.vertex_count(), round.mesh.vertex_count() + size_t(n)) << "one ring more: the crest";
    EXPECT_EQ(m.mesh.triangle_count(), round.mesh.triangle_count() + size_t(2 * n));
    const P3 tip = {0.05, 0.1, 1.1}, a = {0, 0.1, 0.8};
    const double len = dist(tip, a);
    const P3 t = {(tip[0] - a[0]) / len, (tip[1] - a[1]) / len, (tip[2] - a[2]) / len};
    const double r = 0.003, L = 5 * r, s1 = model::kBudSwell * L;
    const P3 crest = {tip[0] + s1 * t[0], tip[1] + s1 * t[1], tip[2] + s1 * t[2]};
    for (int j = 0; j < n; ++j) EXPECT_NEAR(dist(pos(m.mesh, ring_vertex(0, n, 3, j)), crest), 1.5 * r, 1e-6);
    const P3 apex = pos(m.mesh, m.mesh.vertex_count() - 1);
    const P3 want = {tip[0] + L * t[0], tip[1] + L * t[1], tip[2] + L * t[2]};
    EXPECT_NEAR(dist(apex, want), 0.0, 1e-6);
    EXPECT_NEAR(model::bud_radius(s.model, r, s1), 1.5 * r, 1e-12);
    EXPECT_NEAR(model::bud_radius(s.model, r, L), model::kBudPoint * r, 1e-12);
    // the rings before the tip are the round tube's
    for (size_t v = 0; v < size_t(3 * n); ++v) EXPECT_EQ(pos(m.mesh, v), pos(round.mesh, v));
    // texture v runs on past the tip to the point
    EXPECT_GT(m.mesh.texcoords[2 * (m.mesh.vertex_count() - 1) + 1], m.mesh.texcoords[2 * ring_vertex(0, n, 3, 0) + 1]);
    // a saw cut is not a tip: flat, as without buds
    json cut = nodes;
    cut[2]["pruned"] = 0.5;
    const spec::TreeSpec sc = parse(cut, 0.01, {{"type", "blobtree"}, {"tips", "bud"}});
    Made c{Skeleton::from_spec(sc), {}, {}, {}, {}};
    c.sel = mesh::select_tubes(c.sk, 0.01);
    c.axes = model::internode_axes(c.sk, sc.model);
    c.mesh = mesh::make_tubes(c.sk, c.axes, c.sel, 0.01, &c.stats, &sc.model);
    EXPECT_EQ(c.mesh.vertex_count(), round.mesh.vertex_count());
    EXPECT_VALID_SOLIDS(c.mesh, 1);
}

// The start cap lies inside the parent's surface: a lateral's on the parent's axis,
// within its radius; a continuation's within the parent's tip radius of its end.
TEST(Twigs, StartCapInsideTheParent) {
    const spec::TreeSpec s = parse(twig_tree());
    const Made m = make(s);
    const test::MeshReport r = test::check_mesh(m.mesh);
    ASSERT_EQ(r.components, 3u);
    // Tubes are written chain by chain in head id order (1, 4, 5); each starts with its
    // first ring, and its start cap's centre follows its rings.
    const auto& nodes = m.sk.internodes();
    size_t first = 0;
    for (uint32_t head : {1u, 4u, 5u}) {
        const Internode& h = nodes[head];
        const Internode& par = nodes[size_t(h.parent)];
        const int n = mesh::tube_sides(h.base_radius, 0.01);
        const size_t rings = head == 1 ? 4 : 2;  // the chain's rings: 4 for 1 -> 2 -> 3, 2 for a lateral
        const double t = h.parent_t;
        const double r_par = par.base_radius + t * (par.tip_radius - par.base_radius);
        for (int j = 0; j <= n; ++j) {  // the start ring and the cap's centre
            const size_t v = j < n ? ring_vertex(first, n, 0, j) : first + rings * size_t(n);
            const P3 p = pos(m.mesh, v);
            const double d = spec::segment_distance(p, par.start, par.end);
            EXPECT_LE(d, r_par * (1 + 1e-6)) << "chain " << head << " vertex " << j;
            if (j == n) EXPECT_LT(d, 1e-6) << "the cap's centre is on the parent's axis";
        }
        first += rings * size_t(n) + 2;
    }
    EXPECT_EQ(first, m.mesh.vertex_count());
}

// Texture coordinates by the BlobTree frame rule: at a continuation tube's start the u, v
// the wood's cone gives (its e1 and v at its end, in the wood's own program) for the same
// directions; v grows by arc length along the chain.
TEST(Twigs, TexcoordsContinueTheWoodsFrame) {
    const json nodes = json::array({node(0, nullptr, {0, 0, 0}, {0, 0, 0.5}, 0.05, 0.04),
                                    node(1, 0, {0, 0, 0.5}, {0.01, 0.0, 0.8}, 0.012, 0.009),
                                    node(2, 1, {0.01, 0.0, 0.8}, {0.05, 0.04, 1.1}, 0.008, 0.003)});
    const spec::TreeSpec s = parse(nodes);
    const Made m = make(s);
    const Skeleton wood = m.sk.without(m.sel.drop);
    const model::FieldProgram prog = model::build(wood, s.model);
    ASSERT_EQ(prog.size(), 1u);
    ASSERT_EQ(prog.bounds[0].opcode, CM_OP_CONE);
    const float* P = prog.prims.data() + size_t(prog.bounds[0].slot) * CM_PRIM_STRIDE;
    const P3 ax = {P[CM_CONE_AXIS], P[CM_CONE_AXIS + 1], P[CM_CONE_AXIS + 2]};
    const P3 e1 = {P[CM_CONE_E1], P[CM_CONE_E1 + 1], P[CM_CONE_E1 + 2]};
    const double len = P[CM_CONE_LEN];
    const P3 e2 = {(ax[1] * e1[2] - ax[2] * e1[1]) / len, (ax[2] * e1[0] - ax[0] * e1[2]) / len,
                   (ax[0] * e1[1] - ax[1] * e1[0]) / len};
    const int n = mesh::tube_sides(0.012, 0.01);
    const P3 joint = {0, 0, 0.5};
    for (int j = 0; j < n; ++j) {
        const size_t v = ring_vertex(0, n, 0, j);
        const P3 p = pos(m.mesh, v);
        const P3 w = {p[0] - joint[0], p[1] - joint[1], p[2] - joint[2]};
        double u = std::atan2(w[0] * e2[0] + w[1] * e2[1] + w[2] * e2[2], w[0] * e1[0] + w[1] * e1[1] + w[2] * e1[2]) /
                       (2 * kPi) + 0.5;
        double du = std::fabs(u - m.mesh.texcoords[2 * v]);
        du = std::min(du, 1 - du);
        EXPECT_LT(du, 0.02) << "side " << j;  // the child's e1 is the parent's transported: a small turn
        // the wood's v at its end (t = 1): V0 + LEN
        EXPECT_NEAR(m.mesh.texcoords[2 * v + 1], P[CM_CONE_V0] + len, 1e-5);
    }
    // the first ring's vertices sit at u = (j + 1/2) / n (their frame is the internode's e1)
    const model::InternodeAxis& a1 = m.axes[1];
    for (int j = 0; j < n; ++j) EXPECT_NEAR(m.mesh.texcoords[2 * ring_vertex(0, n, 0, j)], (j + 0.5) / n, 0.03) << j;
    // v along the chain: the arc length from the root
    const double l1 = dist({0, 0, 0.5}, {0.01, 0.0, 0.8}), l2 = dist({0.01, 0.0, 0.8}, {0.05, 0.04, 1.1});
    EXPECT_NEAR(a1.v0, 0.5, 1e-12);
    EXPECT_NEAR(m.mesh.texcoords[2 * ring_vertex(0, n, 1, 0) + 1], 0.5 + l1, 1e-5);
    EXPECT_NEAR(m.mesh.texcoords[2 * ring_vertex(0, n, 2, 0) + 1], 0.5 + l1 + l2, 1e-5);
}

// A bent internode (blobtree "bend") follows its arc; its rings are sampled along it.
TEST(Twigs, BentTubesFollowTheArc) {
    const json nodes = json::array({node(0, nullptr, {0, 0, 0}, {0, 0, 0.5}, 0.05, 0.04),
                                    node(1, 0, {0, 0, 0.3}, {0.3, 0.0, 0.5}, 0.008, 0.005)});
    const spec::TreeSpec s = parse(nodes, 0.01, {{"type", "blobtree"}, {"bend", 30}});
    const Made m = make(s);
    const model::InternodeAxis& ax = m.axes[1];
    ASSERT_TRUE(ax.bent);
    EXPECT_LT(dist(ax.point(0), {0, 0, 0.3}), 1e-9);
    EXPECT_LT(dist(ax.point(1), {0.3, 0.0, 0.5}), 1e-9);
    // the arc leaves the parent's axis more steeply than the chord (away from the parent)
    const P3 chord = {0.3 / dist({0, 0, 0}, {0.3, 0, 0.2}), 0, 0.2 / dist({0, 0, 0}, {0.3, 0, 0.2})};
    const P3 t0 = ax.tangent(0);
    EXPECT_LT(t0[2], chord[2]);
    EXPECT_VALID_SOLIDS(m.mesh, 1);
    const int n = mesh::tube_sides(0.008, 0.01);
    const size_t rings = (m.mesh.vertex_count() - 2) / size_t(n);
    EXPECT_GE(rings, 4u);  // 60 degrees of turn, a ring every 8
    // every ring centre on the arc: a ring's vertices are at its radius from a point of the arc
    for (size_t k = 0; k < rings; ++k) {
        P3 c{0, 0, 0};
        for (int j = 0; j < n; ++j)
            for (int d = 0; d < 3; ++d) c[d] += pos(m.mesh, ring_vertex(0, n, k, j))[d] / n;
        double best = 1e9;
        for (int i = 0; i <= 4000; ++i) best = std::min(best, dist(c, ax.point(i / 4000.0)));
        EXPECT_LT(best, 1e-4) << "ring " << k;
    }
    // straight without the bend
    EXPECT_FALSE(model::internode_axes(m.sk, spec::Model{})[1].bent);
}

// Cost grows with the tubes, not with the tree's extent: the same twigs far apart make the
// same triangles.
TEST(Twigs, CostFollowsTheTubes) {
    json nodes = twig_tree();
    const size_t near = make(parse(nodes)).mesh.triangle_count();
    nodes[5]["end"] = {-200.0, 0.05, 0.4};  // a long lateral: a huge box, the same tube
    const Made far = make(parse(nodes));
    EXPECT_EQ(far.mesh.triangle_count(), near);
    EXPECT_VALID_SOLIDS(far.mesh, 3);
}

// A tree thinner than the grid at its root: all tubes, the root's chain starting flat on
// the ground; a coarser level of detail leaves out the thinnest, never the root.
TEST(Twigs, AllTubesAndTheLevelsFloor) {
    json nodes = twig_tree();
    for (json& n : nodes) {
        n["base_radius"] = n["base_radius"].get<double>() / 10;
        n["tip_radius"] = n["tip_radius"].get<double>() / 10;
    }
    const Made m = make(parse(nodes));
    EXPECT_TRUE(m.sel.no_wood);
    EXPECT_EQ(m.stats.internodes, 7u);
    // chains: 0 -> 1 -> 2 -> 3 (the root's continuation: the most aligned of 1 and 6), 4, 5, 6
    EXPECT_EQ(m.stats.tubes, 4u);
    EXPECT_VALID_SOLIDS(m.mesh, 4);
    for (size_t v = 0; v < m.mesh.vertex_count(); ++v) EXPECT_GE(m.mesh.positions[3 * v + 2], -1e-6);
    mesh::TubeSelection coarse = m.sel;
    mesh::leave_out_thinner(coarse, m.sk, 0.0011);  // 2 (0.0010) with 3 and 4 below it, and 5 (0.0008)
    EXPECT_EQ(coarse.tubes, 3u);
    EXPECT_EQ(std::vector<char>(coarse.tube.begin(), coarse.tube.end()), (std::vector<char>{1, 1, 0, 0, 0, 0, 1}));
    EXPECT_EQ(coarse.drop, m.sel.drop);  // still not wood
    EXPECT_DOUBLE_EQ(coarse.min_radius, 0.0010);  // 1's tip
    mesh::leave_out_thinner(coarse, m.sk, 1.0);  // everything but the root
    EXPECT_EQ(coarse.tubes, 1u);
    EXPECT_TRUE(coarse.tube[0]);
    EXPECT_VALID_SOLIDS(mesh::make_tubes(m.sk, m.axes, coarse, 0.01), 1);
}

// append_part keeps the attributes the target has.
TEST(Twigs, AppendPart) {
    const Made m = make(parse(twig_tree()));
    TriMesh wood;
    wood.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1};
    wood.normals = wood.positions;
    wood.colors = std::vector<uint8_t>(12, 9);
    wood.indices = {0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3};
    mesh::append_part(wood, m.mesh, {1, 2, 3});
    EXPECT_EQ(wood.vertex_count(), 4 + m.mesh.vertex_count());
    EXPECT_EQ(wood.normals.size(), wood.positions.size());
    EXPECT_TRUE(wood.texcoords.empty());  // the target had none
    ASSERT_EQ(wood.colors.size(), 3 * wood.vertex_count());
    EXPECT_EQ(wood.colors[12], 1);
    EXPECT_EQ(wood.colors[14], 3);
    EXPECT_EQ(test::check_mesh(wood).components, 4u);
    TriMesh empty;
    mesh::append_part(empty, m.mesh);
    EXPECT_EQ(empty.texcoords, m.mesh.texcoords);
}

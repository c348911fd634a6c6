// 3D turtle (server/lsystem/turtle.hpp): chaining, branching, every rotation symbol,
// '$', widths, and every error and limit case. No randomness except the derive() seed,
// which is printed.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <functional>

#include "core/problem.hpp"
#include "lsystem/lsystem.hpp"
#include "lsystem/turtle.hpp"
#include "expect_problem.hpp"

using namespace cambium;
using namespace cambium::lsystem;

namespace {

using Vec = std::array<double, 3>;
constexpr double kPi = 3.14159265358979323846;
constexpr double kEps = 1e-12;

ModuleString ms(const std::string& text) { return parse_module_string(text, {}, "/axiom"); }

std::vector<TurtleInternode> run(const std::string& text, TurtleParams p = {}, TurtleLimits lim = {}) {
    return interpret(ms(text), p, lim, "/turtle");
}

Vec dir(const TurtleInternode& n) {
    Vec d{n.end[0] - n.start[0], n.end[1] - n.start[1], n.end[2] - n.start[2]};
    const double len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    return {d[0] / len, d[1] / len, d[2] / len};
}
double dot(const Vec& a, const Vec& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
double length(const TurtleInternode& n) {
    const double dx = n.end[0] - n.start[0], dy = n.end[1] - n.start[1], dz = n.end[2] - n.start[2];
    return std::sqrt(dx * dx + dy * dy + dz * dz);
}
void expect_vec(const Vec& a, const Vec& b, double eps = 1e-9) {
    EXPECT_NEAR(a[0], b[0], eps);
    EXPECT_NEAR(a[1], b[1], eps);
    EXPECT_NEAR(a[2], b[2], eps);
}

// Every turtle error names the pointer run() passes.
void expect_problem(const std::function<void()>& f, const std::string& type, const std::string& needle) {
    test::expect_problem(f, type, needle, "/turtle");
}

// Every child starts at its parent's end; ids are in drawing order.
void expect_connected(const std::vector<TurtleInternode>& v) {
    for (std::size_t i = 0; i < v.size(); ++i) {
        EXPECT_EQ(v[i].id, static_cast<std::int64_t>(i));
        ASSERT_LT(v[i].parent, v[i].id);
        if (v[i].parent >= 0) expect_vec(v[i].start, v[static_cast<std::size_t>(v[i].parent)].end);
    }
}

}  // namespace

TEST(Turtle, StraightChain) {
    TurtleParams p;
    p.step = 2.5;
    const auto v = run("FFF", p);
    ASSERT_EQ(v.size(), 3u);
    for (int i = 0; i < 3; ++i) {
        EXPECT_EQ(v[i].id, i);
        EXPECT_EQ(v[i].parent, i - 1);
        EXPECT_NEAR(length(v[i]), 2.5, kEps);
        expect_vec(dir(v[i]), {0, 0, 1});
        EXPECT_DOUBLE_EQ(v[i].base_radius, 0.5);
        EXPECT_DOUBLE_EQ(v[i].tip_radius, 0.5);
    }
    expect_vec(v[0].start, {0, 0, 0});
    expect_vec(v[2].end, {0, 0, 7.5});
    expect_connected(v);
}

TEST(Turtle, ParameterLength) {
    const auto v = run("F(3)F(0.5)");
    ASSERT_EQ(v.size(), 2u);
    EXPECT_NEAR(length(v[0]), 3, kEps);
    EXPECT_NEAR(length(v[1]), 0.5, kEps);
    expect_vec(v[1].end, {0, 0, 3.5});
}

TEST(Turtle, Branch) {
    TurtleParams p;
    p.angle = 30;
    const auto v = run("F[+F]F", p);
    ASSERT_EQ(v.size(), 3u);
    EXPECT_EQ(v[0].parent, -1);
    EXPECT_EQ(v[1].parent, 0);  // branch starts on the first internode
    EXPECT_EQ(v[2].parent, 0);  // main axis continues after the pop
    EXPECT_NEAR(dot(dir(v[1]), dir(v[0])), std::cos(30 * kPi / 180), 1e-12);
    expect_vec(dir(v[2]), {0, 0, 1});
    expect_vec(v[1].start, v[0].end);
    expect_vec(v[2].start, {0, 0, 1});
    expect_connected(v);
}

TEST(Turtle, NestedBranchesRestoreState) {
    const auto v = run("F[+F[-F]F]!(0.4)F");
    ASSERT_EQ(v.size(), 5u);
    EXPECT_EQ(v[1].parent, 0);
    EXPECT_EQ(v[2].parent, 1);
    EXPECT_EQ(v[3].parent, 1);
    EXPECT_EQ(v[4].parent, 0);
    expect_vec(dir(v[2]), {0, 0, 1});  // + then - cancel
    expect_vec(dir(v[4]), {0, 0, 1});
    EXPECT_DOUBLE_EQ(v[4].base_radius, 0.2);
    expect_connected(v);
}

// Initial frame H=(0,0,1), L=(-1,0,0), U=(0,-1,0).
TEST(Turtle, RotationSymbols) {
    const double a = 90;
    TurtleParams p;
    p.angle = a;
    // + turns H towards L, - away from it.
    expect_vec(dir(run("+F", p)[0]), {-1, 0, 0});
    expect_vec(dir(run("-F", p)[0]), {1, 0, 0});
    // & pitches H away from U (down), ^ towards U.
    expect_vec(dir(run("&F", p)[0]), {0, 1, 0});
    expect_vec(dir(run("^F", p)[0]), {0, -1, 0});
    // \ and / roll: H is unchanged, but a following + turns towards the rolled L.
    expect_vec(dir(run("\\F", p)[0]), {0, 0, 1});
    expect_vec(dir(run("/F", p)[0]), {0, 0, 1});
    expect_vec(dir(run("\\+F", p)[0]), {0, -1, 0});  // L rolled onto U = (0,-1,0)
    expect_vec(dir(run("/+F", p)[0]), {0, 1, 0});    // L rolled onto -U
    // | turns around.
    expect_vec(dir(run("|F")[0]), {0, 0, -1});
    // Parameters override the angle; a small general angle checked with dot products.
    const auto v = run("F+(20)F&(35)F");
    EXPECT_NEAR(dot(dir(v[0]), dir(v[1])), std::cos(20 * kPi / 180), 1e-12);
    EXPECT_NEAR(dot(dir(v[1]), dir(v[2])), std::cos(35 * kPi / 180), 1e-12);
    // Default angle 45.
    EXPECT_NEAR(dot(dir(run("-F")[0]), Vec{0, 0, 1}), std::cos(kPi / 4), 1e-12);
    // A rotation and its inverse cancel.
    expect_vec(dir(run("+(17)&(23)\\(41)/(41)^(23)-(17)F")[0]), {0, 0, 1});
}

TEST(Turtle, DollarLevelsL) {
    // Pitch and roll to an arbitrary frame, then '$': the left vector of the frame must be
    // horizontal, which shows in the direction after turning 90 degrees left.
    const auto v = run("&(30)\\(50)$F+(90)F");
    ASSERT_EQ(v.size(), 2u);
    const Vec h = dir(v[0]);
    const Vec l = dir(v[1]);  // H turned 90 degrees towards L equals L
    EXPECT_NEAR(l[2], 0, 1e-12);
    EXPECT_NEAR(dot(h, l), 0, 1e-12);
    // Without '$' the roll leaves L tilted.
    const auto w = run("&(30)\\(50)F+(90)F");
    EXPECT_GT(std::abs(dir(w[1])[2]), 0.1);
    // H vertical: '$' leaves the frame unchanged.
    expect_vec(dir(run("\\(50)$+(90)F")[0]), dir(run("\\(50)+(90)F")[0]));
}

TEST(Turtle, Width) {
    const auto v = run("!(0.2)F!F!(3)F");
    ASSERT_EQ(v.size(), 3u);
    EXPECT_DOUBLE_EQ(v[0].base_radius, 0.1);
    EXPECT_DOUBLE_EQ(v[0].tip_radius, 0.1);
    EXPECT_DOUBLE_EQ(v[1].base_radius, 0.1);  // '!' without parameter keeps the width
    EXPECT_DOUBLE_EQ(v[2].base_radius, 1.5);
    TurtleParams p;
    p.width = 0.6;
    EXPECT_DOUBLE_EQ(run("F[!(0.2)F]F", p)[2].base_radius, 0.3);  // width restored by ']'
}

TEST(Turtle, MoveAndIgnoredSymbols) {
    const auto v = run("f(2)AB(1,2)F");
    ASSERT_EQ(v.size(), 1u);
    EXPECT_EQ(v[0].parent, -1);
    expect_vec(v[0].start, {0, 0, 2});
    expect_problem([] { run("FfF"); }, "invalid-lsystem", "detach");
    EXPECT_TRUE(run("").empty());
    EXPECT_TRUE(run("AB+-").empty());
}

TEST(Turtle, Errors) {
    // Unbalanced strings are built directly (parse_module_string refuses them).
    const ModuleString close{{'F', {}}, {']', {}}}, open{{'F', {}}, {'[', {}}, {'F', {}}};
    expect_problem([&] { interpret(close, {}, {}, "/turtle"); }, "invalid-lsystem", "unbalanced");
    expect_problem([&] { interpret(open, {}, {}, "/turtle"); }, "invalid-lsystem", "unclosed");
    TurtleLimits lim;
    lim.max_depth = 2;
    EXPECT_EQ(run("[[F]]", {}, lim).size(), 1u);
    expect_problem([&] { run("[[[F]]]", {}, lim); }, "limit-exceeded", "depth");
    lim = {};
    lim.max_internodes = 3;
    EXPECT_EQ(run("FFF", {}, lim).size(), 3u);
    expect_problem([&] { run("FFFF", {}, lim); }, "limit-exceeded", "internodes");
    expect_problem([] { run("!(0)F"); }, "invalid-lsystem", "width");
    expect_problem([] { run("!(-1)F"); }, "invalid-lsystem", "width");
    expect_problem([] { run("F(0)"); }, "invalid-lsystem", "length");
    expect_problem([] { run("F(-1)"); }, "invalid-lsystem", "length");
    TurtleParams p;
    p.width = 0;
    expect_problem([&] { run("F", p); }, "invalid-lsystem", "width");
    p = {};
    p.step = 1e308;
    expect_problem([&] { run("FF", p); }, "invalid-lsystem", "finite");
    p = {};
    p.step = std::nan("");
    expect_problem([&] { run("F", p); }, "invalid-lsystem", "step");
    p = {};
    p.angle = INFINITY;
    expect_problem([&] { run("F", p); }, "invalid-lsystem", "angle");
    // Non-finite module parameters (built directly; the parser refuses them).
    ModuleString s{{'+', {INFINITY}}, {'F', {}}};
    expect_problem([&] { interpret(s, {}, {}, "/turtle"); }, "invalid-lsystem", "angle");
    s = {{'!', {std::nan("")}}, {'F', {}}};
    expect_problem([&] { interpret(s, {}, {}, "/turtle"); }, "invalid-lsystem", "width");
}

TEST(Turtle, AbopBracketedPlant) {
    Source src;
    src.axiom = "F";
    src.axiom_pointer = "/lsystem/axiom";
    src.productions.push_back(parse_production("F -> F[+F]F[-F]F", "/lsystem/productions/0"));
    const std::uint64_t seed = 1;
    std::printf("derive seed: %llu\n", static_cast<unsigned long long>(seed));
    const ModuleString s = derive(compile(src), 3, seed, {});
    std::size_t fs = 0;
    for (const auto& m : s) fs += m.symbol == 'F';
    ASSERT_EQ(fs, 125u);  // 5^3
    TurtleParams p;
    p.angle = 25.7;
    const auto v = interpret(s, p, {}, "/turtle");
    EXPECT_EQ(v.size(), fs);
    EXPECT_EQ(v[0].parent, -1);
    for (std::size_t i = 1; i < v.size(); ++i) EXPECT_GE(v[i].parent, 0);
    expect_connected(v);
    // Every turn is around U, which stays (0,-1,0): the plant is planar (y = 0).
    for (const auto& n : v) {
        EXPECT_NEAR(n.end[1], 0, 1e-9);
        EXPECT_NEAR(length(n), 1, 1e-9);
    }
}

// Tropism (ABOP section 2.2): after each F the heading turns towards T by e |H x T|.
TEST(Turtle, TropismTurnsTheHeadingTowardsT) {
    TurtleParams p;
    p.tropism = {0, 0, -2};  // any length: normalised
    p.elasticity = 0.2;
    // Horizontal start (pitched down 90 degrees): |H x T| = 1, so each F after the first
    // heads a further 0.2 rad down; the first is drawn before any bending.
    const auto v = run("&(90)FFF", p);
    ASSERT_EQ(v.size(), 3u);
    for (int i = 0; i < 3; ++i) {
        const Vec d = dir(v[size_t(i)]);
        EXPECT_NEAR(d[2], i == 0 ? 0.0 : -std::sin(i == 1 ? 0.2 : 0.2 + 0.2 * std::cos(0.2)), 1e-9) << i;
    }
    // Vertical heading along -T (straight up against gravity): H x T = 0, no bending.
    const auto up = run("FFF", p);
    for (const auto& n : up) expect_vec(dir(n), {0, 0, 1});
    // Negative elasticity bends away from T (upwards).
    p.elasticity = -0.2;
    const auto w = run("&(90)FF", p);
    EXPECT_NEAR(dir(w[1])[2], std::sin(0.2), 1e-9);
    // The frame stays orthonormal: a roll after bending still draws unit-length internodes
    // at the given length, and a branch restores the unbent state.
    p.elasticity = 0.3;
    const auto b = run("&(90)F[F]/(45)F(2)", p);
    ASSERT_EQ(b.size(), 3u);
    EXPECT_NEAR(length(b[2]), 2.0, 1e-12);
    expect_vec(dir(b[1]), dir(b[2]), 1e-9);  // both drawn after the same single bend
    expect_connected(b);
    // Bad tropism parameters are refused.
    p.tropism = {0, 0, 0};
    expect_problem([&] { run("F", p); }, "invalid-lsystem", "tropism vector");
    p.tropism = {0, 0, -1};
    p.elasticity = std::nan("");
    expect_problem([&] { run("F", p); }, "invalid-lsystem", "elasticity");
}

// Pipe model: tips keep their radius, cross-section area (e = 2) is conserved through
// every branching point, and the main axis is continuous.
TEST(Turtle, PipeModelRadii) {
    TurtleParams p;
    p.width = 0.2;  // radius 0.1 everywhere before the pipe model
    // 0 -> 1 -> {2, [3 -> 4]}: internode 1 has children 2 and 3; 3 continues into 4.
    auto v = run("FF[+FF]F", p);
    ASSERT_EQ(v.size(), 5u);
    // drawing order: 0, 1, 2 (+F, child of 1), 3 (F, child of 2), 4 (F after ], child of 1)
    ASSERT_EQ(v[2].parent, 1);
    ASSERT_EQ(v[3].parent, 2);
    ASSERT_EQ(v[4].parent, 1);
    pipe_model(v, 2.0, "/turtle");
    EXPECT_DOUBLE_EQ(v[3].base_radius, 0.1);  // tips unchanged
    EXPECT_DOUBLE_EQ(v[4].base_radius, 0.1);
    EXPECT_DOUBLE_EQ(v[2].base_radius, 0.1);  // one child: same radius
    EXPECT_NEAR(v[1].base_radius, 0.1 * std::sqrt(2.0), 1e-15);
    EXPECT_DOUBLE_EQ(v[1].tip_radius, 0.1);     // its thickest child's base
    EXPECT_NEAR(v[0].base_radius, 0.1 * std::sqrt(2.0), 1e-15);
    EXPECT_NEAR(v[0].tip_radius, v[1].base_radius, 1e-15);  // continuous along the axis
    // exponent 3: r^3 conserved
    auto w = run("F[+F][-F]F", p);
    pipe_model(w, 3.0, "/turtle");
    EXPECT_NEAR(std::pow(w[0].base_radius, 3), 3 * std::pow(0.1, 3), 1e-15);
    expect_problem([&] { pipe_model(w, 0.5, "/turtle"); }, "invalid-lsystem", "exponent");
    expect_problem([&] { pipe_model(w, std::nan(""), "/turtle"); }, "invalid-lsystem", "exponent");
}

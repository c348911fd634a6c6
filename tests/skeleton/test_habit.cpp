// Habit figures (skeleton/habit.hpp) on a hand-built tree whose figures are known: a trunk
// of three internodes with a whorl of two drooping laterals at 1 m and a whorl of two short
// ones at 2 m.
#include <gtest/gtest.h>

#include <cmath>

#include "skeleton/habit.hpp"
#include "skeleton/skeleton.hpp"

using cambium::Skeleton;
using nlohmann::json;
namespace habit = cambium::habit;
namespace spec = cambium::spec;

namespace {

json node(int id, json parent, std::array<double, 3> a, std::array<double, 3> b, double r0, double r1) {
    return {{"id", id}, {"parent", parent}, {"start", a}, {"end", b}, {"base_radius", r0}, {"tip_radius", r1}};
}

Skeleton known_tree() {
    const double s = std::sqrt(0.5);
    json in = json::array();
    in.push_back(node(0, nullptr, {0, 0, 0}, {0, 0, 1}, 0.05, 0.04));
    in.push_back(node(1, 0, {0, 0, 1}, {0, 0, 2}, 0.04, 0.03));
    in.push_back(node(2, 1, {0, 0, 2}, {0, 0, 3}, 0.03, 0.005));
    // the whorl at 1 m: horizontal, then bent 45 degrees down at the tip
    in.push_back(node(3, 0, {0, 0, 1}, {1, 0, 1}, 0.02, 0.015));
    in.push_back(node(4, 3, {1, 0, 1}, {2, 0, 1}, 0.015, 0.01));
    in.push_back(node(5, 4, {2, 0, 1}, {2 + s, 0, 1 - s}, 0.01, 0.0025));
    in.push_back(node(6, 0, {0, 0, 1}, {-1, 0, 1}, 0.02, 0.015));
    in.push_back(node(7, 6, {-1, 0, 1}, {-2, 0, 1}, 0.015, 0.01));
    in.push_back(node(8, 7, {-2, 0, 1}, {-2 - s, 0, 1 - s}, 0.01, 0.0025));
    // the whorl at 2 m
    in.push_back(node(9, 1, {0, 0, 2}, {0, 1, 2}, 0.01, 0.0025));
    in.push_back(node(10, 1, {0, 0, 2}, {0, -1, 2}, 0.01, 0.0025));
    return Skeleton::from_spec(spec::parse(json{{"skeleton", {{"internodes", in}}}}));
}

}  // namespace

TEST(Habit, FiguresOfAKnownTree) {
    const habit::Habit h = habit::measure(known_tree());
    const double s = std::sqrt(0.5);
    EXPECT_NEAR(h.height, 3.0, 1e-12);
    EXPECT_NEAR(h.crown_width, 0.5 * ((4 + 2 * s) + 2), 1e-12);  // x: -2-s .. 2+s, y: -1 .. 1
    EXPECT_NEAR(h.width_to_height, h.crown_width / 3, 1e-12);
    EXPECT_NEAR(h.crown_base, 1.0 / 3, 1e-12);
    EXPECT_EQ(h.trunk_internodes, 3u);
    EXPECT_EQ(h.laterals, 4u);
    EXPECT_NEAR(h.branch_angle, 90, 1e-9);
    EXPECT_NEAR(h.internode_length, 1, 1e-12);
    // d(1.5) on internode 1: 2 * 0.035; d(0.3) on internode 0: 2 * 0.047
    EXPECT_NEAR(h.trunk_taper, 0.035 / 0.047, 1e-12);
    EXPECT_NEAR(h.base_diameter, 0.1, 1e-12);
    EXPECT_NEAR(h.twig_diameter, 0.005, 1e-12);  // tips: 0.005 (x4) and 0.01 -> median 2 * 0.0025
    EXPECT_NEAR(h.whorl_size, 2, 1e-12);
    EXPECT_NEAR(h.in_whorls, 1, 1e-12);
    EXPECT_NEAR(h.whorl_spacing, 1, 1e-12);
    EXPECT_NEAR(h.lateral_droop, 45, 1e-9);  // only the three-internode laterals: 0 - (-45)
    EXPECT_NEAR(h.lateral_tip_elevation, -45, 1e-9);
    // the crown (1 m .. 3 m) is widest in its lowest slices: its centroid below the middle
    EXPECT_GT(h.crown_centroid, 0.0);
    EXPECT_LT(h.crown_centroid, 0.5);
    EXPECT_DOUBLE_EQ(habit::figure(h, cambium::species::Figure::branch_angle), h.branch_angle);
    EXPECT_DOUBLE_EQ(habit::figure(h, cambium::species::Figure::whorl_size), h.whorl_size);
}

// A lone internode: no laterals, the crown base at the top, no whorls.
TEST(Habit, ALoneInternode) {
    json in = json::array({node(0, nullptr, {0, 0, 0}, {0, 0, 2}, 0.05, 0.01)});
    const habit::Habit h = habit::measure(Skeleton::from_spec(spec::parse(json{{"skeleton", {{"internodes", in}}}})));
    EXPECT_NEAR(h.height, 2, 1e-12);
    EXPECT_EQ(h.laterals, 0u);
    EXPECT_EQ(h.crown_base, 1);
    EXPECT_EQ(h.whorl_size, 0);
    EXPECT_EQ(h.branch_angle, 0);
    EXPECT_NEAR(h.twig_diameter, 0.02, 1e-12);
    EXPECT_NEAR(h.trunk_taper, (0.05 - 0.5 * 0.04) / (0.05 - 0.1 * 0.04), 1e-12);
}

// The documented habit of each species preset: the figures a tree of the species shows
// (crown width over height, crown shape, branch angle, yearly leader growth, trunk form,
// twig diameter, and for the conifers their whorls and drooping laterals), each with a
// tolerance and its source, so that a test can measure the presets' skeletons against them
// (skeleton/habit.hpp measures; tests/species/test_habits.cpp compares;
// docs/species.md has the table, sources and definitions).
//
// The values are approximate: published ranges (mature height and spread, crown shape
// words, twig descriptions) turned into one number each; `typical` marks the ones that are
// a typical value for such a tree rather than a number printed in the source.
#pragma once
#include <string_view>
#include <vector>

namespace cambium::species {

// One measurable figure (skeleton/habit.hpp defines each on a skeleton).
enum class Figure {
    width_to_height,   // crown width / height
    crown_centroid,    // 1/3 cone, 1/2 oval or column, >= 2/3 umbrella
    branch_angle,      // degrees between a first-order lateral and the trunk
    internode_length,  // m, median trunk internode (the leader's yearly shoot)
    trunk_taper,       // d(H/2) / d(H/10), Hohenadl's form quotient
    twig_diameter,     // m, median diameter of the terminal internodes
    whorl_size,        // first-order laterals per trunk node that bears any
    lateral_droop,     // degrees, first minus last internode elevation along a lateral
};
const char* figure_name(Figure f);

struct HabitFigure {
    Figure figure;
    double value, tolerance;  // documented value and the accepted |measured - value|
    bool typical;             // a typical value, not a figure printed in the source
    const char* source;       // a key of the sources in docs/species.md
};

struct DocumentedHabit {
    std::string_view species;
    std::vector<HabitFigure> figures;
};

// Every preset's documented habit, in proto/species.json's order.
const std::vector<DocumentedHabit>& documented_habits();
// The one of `name`, or nullptr.
const DocumentedHabit* documented_habit(std::string_view name);

}  // namespace cambium::species

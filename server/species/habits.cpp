// The documented habits (see habits.hpp; the sources are listed in docs/species.md).
#include "species/habits.hpp"

namespace cambium::species {

const char* figure_name(Figure f) {
    switch (f) {
        case Figure::width_to_height: return "width_to_height";
        case Figure::crown_centroid: return "crown_centroid";
        case Figure::branch_angle: return "branch_angle";
        case Figure::internode_length: return "internode_length";
        case Figure::trunk_taper: return "trunk_taper";
        case Figure::twig_diameter: return "twig_diameter";
        case Figure::whorl_size: return "whorl_size";
        case Figure::lateral_droop: return "lateral_droop";
    }
    return "?";  // unreachable: every enumerator is listed
}

namespace {

using F = Figure;
constexpr bool kTypical = true, kPrinted = false;

// Shape words to centroids (habit.hpp): conical/pyramidal 0.35, oval, rounded, columnar 0.5;
// taper: a stem between a cone (0.56) and a paraboloid (0.75), "excurrent" conifers and
// broadleaves 0.65-0.70; where the trunk divides below half the height the upper figure is
// a limb's.
std::vector<DocumentedHabit> make() {
    return {
        {"quaking-aspen",
         {{F::width_to_height, 0.56, 0.15, kPrinted, "nursery"},
          {F::crown_centroid, 0.50, 0.10, kTypical, "silvics"},
          {F::branch_angle, 45, 12, kTypical, "silvics"},
          {F::internode_length, 0.40, 0.15, kTypical, "silvics"},
          {F::trunk_taper, 0.65, 0.12, kTypical, "husch"},
          {F::twig_diameter, 0.0030, 0.0015, kTypical, "harlow"}}},
        {"paper-birch",
         {{F::width_to_height, 0.60, 0.15, kPrinted, "nursery"},
          {F::crown_centroid, 0.50, 0.10, kTypical, "silvics"},
          {F::branch_angle, 40, 12, kTypical, "silvics"},
          {F::internode_length, 0.40, 0.15, kTypical, "silvics"},
          {F::trunk_taper, 0.55, 0.15, kTypical, "husch"},
          {F::twig_diameter, 0.0025, 0.0015, kTypical, "harlow"}}},
        {"red-alder",
         {{F::width_to_height, 0.45, 0.15, kTypical, "silvics"},
          {F::crown_centroid, 0.45, 0.10, kTypical, "silvics"},
          {F::branch_angle, 60, 12, kTypical, "silvics"},
          {F::internode_length, 0.50, 0.20, kTypical, "silvics"},
          {F::trunk_taper, 0.65, 0.12, kTypical, "husch"},
          {F::twig_diameter, 0.0035, 0.0015, kTypical, "harlow"}}},
        {"sugar-maple",
         {{F::width_to_height, 0.67, 0.12, kPrinted, "nursery"},
          {F::crown_centroid, 0.50, 0.08, kTypical, "nursery"},
          {F::branch_angle, 40, 12, kTypical, "silvics"},
          {F::internode_length, 0.40, 0.20, kTypical, "silvics"},
          {F::trunk_taper, 0.65, 0.12, kTypical, "husch"},
          {F::twig_diameter, 0.0030, 0.0015, kTypical, "harlow"}}},
        {"white-oak",
         {{F::width_to_height, 1.00, 0.20, kPrinted, "nursery"},
          {F::crown_centroid, 0.55, 0.10, kTypical, "silvics"},
          {F::branch_angle, 60, 15, kTypical, "silvics"},
          {F::internode_length, 0.40, 0.20, kTypical, "silvics"},
          {F::trunk_taper, 0.55, 0.15, kTypical, "husch"},
          {F::twig_diameter, 0.0040, 0.0015, kTypical, "harlow"}}},
        {"eastern-redcedar",
         {{F::width_to_height, 0.30, 0.10, kPrinted, "nursery"},
          {F::crown_centroid, 0.35, 0.08, kTypical, "silvics"},
          {F::branch_angle, 45, 12, kTypical, "silvics"},
          {F::internode_length, 0.25, 0.10, kTypical, "silvics"},
          {F::trunk_taper, 0.68, 0.10, kTypical, "husch"},
          {F::twig_diameter, 0.0020, 0.0012, kTypical, "harlow"},
          {F::whorl_size, 3.0, 1.0, kTypical, "harlow"},
          {F::lateral_droop, 0, 15, kTypical, "silvics"}}},
        {"coast-redwood",
         {{F::width_to_height, 0.25, 0.08, kPrinted, "nursery"},
          {F::crown_centroid, 0.35, 0.08, kTypical, "silvics"},
          {F::branch_angle, 90, 12, kTypical, "silvics"},
          {F::internode_length, 0.50, 0.20, kTypical, "silvics"},
          {F::trunk_taper, 0.68, 0.10, kTypical, "husch"},
          {F::twig_diameter, 0.0025, 0.0015, kTypical, "harlow"},
          {F::whorl_size, 2.5, 1.0, kTypical, "silvics"},
          {F::lateral_droop, 25, 15, kTypical, "silvics"}}},
        {"white-mulberry",
         {{F::width_to_height, 1.00, 0.20, kPrinted, "nursery"},
          {F::crown_centroid, 0.50, 0.10, kTypical, "nursery"},
          {F::branch_angle, 55, 12, kTypical, "nursery"},
          {F::internode_length, 0.40, 0.20, kTypical, "nursery"},
          {F::trunk_taper, 0.55, 0.15, kTypical, "husch"},
          {F::twig_diameter, 0.0030, 0.0015, kTypical, "harlow"}}},
        {"lombardy-poplar",
         {{F::width_to_height, 0.19, 0.07, kPrinted, "kpu"},
          {F::crown_centroid, 0.50, 0.10, kTypical, "kpu"},
          {F::branch_angle, 20, 8, kTypical, "kpu"},
          {F::internode_length, 0.60, 0.25, kTypical, "silvics"},
          {F::trunk_taper, 0.65, 0.12, kTypical, "husch"},
          {F::twig_diameter, 0.0035, 0.0015, kTypical, "harlow"}}},
        {"douglas-fir",
         {{F::width_to_height, 0.35, 0.10, kPrinted, "nursery"},
          {F::crown_centroid, 0.35, 0.08, kTypical, "silvics"},
          {F::branch_angle, 75, 12, kTypical, "silvics"},
          {F::internode_length, 0.45, 0.20, kTypical, "silvics"},
          {F::trunk_taper, 0.68, 0.10, kTypical, "husch"},
          {F::twig_diameter, 0.0025, 0.0015, kTypical, "harlow"},
          {F::whorl_size, 4.0, 1.2, kTypical, "silvics"},
          {F::lateral_droop, 20, 15, kTypical, "silvics"}}},
    };
}

}  // namespace

const std::vector<DocumentedHabit>& documented_habits() {
    static const std::vector<DocumentedHabit> table = make();
    return table;
}

const DocumentedHabit* documented_habit(std::string_view name) {
    for (const DocumentedHabit& d : documented_habits())
        if (d.species == name) return &d;
    return nullptr;
}

}  // namespace cambium::species

// Leaves of a species preset: the botanical data behind the foliage layer (server/foliage).
//
// Each preset in proto/species.json has a "foliage" object (documented, with its sources,
// in docs/foliage.md):
//   habit        "deciduous" (bare in winter) | "evergreen" (keeps its leaves or needles)
//   leaf         {"shape", "length", "width", "petiole", "lobes", "lobe_depth"}: metres
//   arrangement  {"kind", "divergence", "per_node", "leaves_per_metre", "shoots",
//                 "insertion", "planar", "droop"}: phyllotaxis and how leaves are held
//   bearing      {"tip_internodes", "max_radius", "tip_cluster"}: which internodes carry them
//   colors       {"spring", "summer", "autumn", "winter"}: palettes of sRGB [r, g, b]
//                (0..255); "winter" is [] for a deciduous species and required otherwise
//   notes        free text (optional)
// The data lives here, in the species layer, so that species stays below foliage
// (core <- species <- foliage); server/foliage places and meshes the leaves.
//
// Contract: parse_foliage() checks every field (unknown keys, types, ranges, the
// per_node a kind implies, the winter palette against the habit) and throws
// std::logic_error naming the preset and the field: a malformed preset is a build-time
// bug, and the species tests load every entry.
#pragma once
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

namespace cambium::species {

// Outline kind of a leaf blade (docs/foliage.md has a drawing of each).
enum class LeafOutline {
    ovate,      // egg-shaped, widest below the middle (birch, alder)
    orbicular,  // nearly round with a short point (aspen)
    deltoid,    // triangular, broad flat base (poplars)
    palmate,    // palmately lobed around the petiole (maple)
    lobed,      // pinnately lobed along the midrib (oak)
    cordate,    // heart-shaped base, lobed or not (mulberry)
    scale,      // a flattened spray of scale leaves (junipers, cedars): one instance per spray
    needle,     // a single flat or angular needle (firs, redwood; pines in fascicles)
};
const char* outline_name(LeafOutline o);
std::optional<LeafOutline> outline_from_name(std::string_view name);
// "ovate, orbicular, ..." for error messages.
std::string outline_names();
// Needles and scale sprays (narrow strips) rather than broad blades.
bool is_narrow(LeafOutline o);

struct LeafShape {
    LeafOutline shape = LeafOutline::ovate;
    double length = 0.07;     // blade, from where the petiole meets it to the tip (m)
    double width = 0.05;      // blade at its widest (m)
    double petiole = 0.02;    // petiole length (m); 0 for sessile leaves
    std::vector<int> lobes;   // lobes of each mesh variant, cycled (empty: the shape's own:
                              // palmate 5, lobed 7, others 0)
    double lobe_depth = 0;    // sinus depth, fraction of the blade's half-width, [0, 0.9]
};

enum class Phyllotaxis { alternate, opposite, whorled, fascicle };
const char* phyllotaxis_name(Phyllotaxis p);
std::optional<Phyllotaxis> phyllotaxis_from_name(std::string_view name);

struct Arrangement {
    Phyllotaxis kind = Phyllotaxis::alternate;
    double divergence = 137.5;     // degrees around the twig between successive nodes
    int per_node = 1;              // leaves at a node: alternate 1, opposite 2, whorled >= 3,
                                   // fascicle 2..5 (needles sharing one base point)
    double leaves_per_metre = 30;  // botanical: leaves per metre of leafy shoot
    double shoots = 1;             // leafy shoots one modelled twig stands for (>= 1): the
                                   // skeleton models no twig finer than its last internodes
    double insertion = 50;         // angle between petiole and twig axis, degrees (0, 90]
    double planar = 0;             // [0, 1]: petioles of a horizontal shoot twisted into its
                                   // plane (1: two flat ranks, as fir and redwood sprays)
    double droop = 0;              // [0, 0.6]: petioles pulled towards the horizontal
    double leaves_per_metre_effective() const { return leaves_per_metre * shoots; }
};

// Which internodes carry leaves: the last `tip_internodes` of every path to a tip, and any
// internode whose mean radius is below `max_radius`.
struct Bearing {
    int tip_internodes = 3;   // >= 1: an internode whose nearest descendant tip is fewer than
                              // this many internodes away (a tip itself is 0)
    double max_radius = 0;    // m; 0: radius does not select
    double tip_cluster = 0;   // [0, 0.9]: leaves crowd towards an internode's distal end
};

using Rgb = std::array<uint8_t, 3>;  // sRGB, 0..255

struct SeasonColors {
    std::vector<Rgb> spring, summer, autumn;
    std::vector<Rgb> winter;  // empty: no leaves in winter (deciduous)
};

enum class LeafHabit { deciduous, evergreen };

struct Foliage {
    std::string species;      // the preset's name; "" for the generic foliage of a bare tree
    LeafHabit habit = LeafHabit::deciduous;
    LeafShape leaf;
    Arrangement arrangement;
    Bearing bearing;
    SeasonColors colors;
};

// Parses and checks a preset's "foliage" object; `where` names the preset in messages.
// Throws std::logic_error.
Foliage parse_foliage(const nlohmann::json& obj, const std::string& where);

}  // namespace cambium::species

// The request's "foliage" object (docs/foliage.md, "Parameters"), parsed once here with
// the rest of the spec: whether the tree has leaves, the season, density, size, seed and
// an optional override of the species' leaf. The foliage layer (server/foliage) places
// and meshes the leaves from these parameters and the species' leaf data
// (species/leaves.hpp).
//
// Contract: parse_foliage() throws cambium::Problem 422 "invalid-spec" naming the
// offending value's pointer (pointer + "/density", ...) for an unknown field, a wrong type
// or a value out of range; nothing else here throws.
#pragma once
#include <cstdint>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "species/leaves.hpp"

namespace cambium::spec {

enum class Season { spring, summer, autumn, winter };
const char* season_name(Season s);

// "foliage": {"leaf": {...}}: replaces the species' leaf (each member on its own).
struct LeafOverride {
    std::optional<species::LeafOutline> shape;
    std::optional<double> length, width, petiole;  // metres (the spec's units)
    std::optional<species::Rgb> color;             // sRGB: every season's palette becomes it
};

struct FoliageParams {
    bool enabled = false;    // default: true for a species preset, false for a bare
                             // skeleton or L-system unless "leaf" is given
    Season season = Season::summer;
    double density = 1;      // [0, 2]: multiplies the species' leaves per metre
    double size = 1;         // [0.1, 5]: multiplies every leaf's size
    uint64_t seed = 1;       // [0, 2^63 - 1]: jitter of angles, scale, colour, variant
    std::optional<LeafOverride> leaf;
};

// The foliage of a tree without a species preset: a generic ovate broadleaf (deciduous,
// alternate, spiral), species "".
const species::Foliage& generic_foliage();

// The parameters a request without "foliage" gets: enabled for a species preset.
FoliageParams default_foliage(const species::Foliage& species_default);

// Parses the request's "foliage" object at `pointer` (e.g. "/foliage"). Fields: "enabled"
// (boolean), "season" ("spring" | "summer" | "autumn" | "winter"), "density" (number in
// [0, 2]), "size" (number in [0.1, 5]), "seed" (integer in [0, 2^63 - 1]), "leaf" (object:
// "shape" (an outline name), "length" (0, 2], "width" (0, 2], "petiole" [0, 1] (metres),
// "color" [r, g, b] integers in [0, 255]).
FoliageParams parse_foliage(const nlohmann::json& obj, const std::string& pointer,
                            const species::Foliage& species_default);

// The parameters as canonical JSON (cache key material).
nlohmann::json foliage_json(const FoliageParams& p);

}  // namespace cambium::spec

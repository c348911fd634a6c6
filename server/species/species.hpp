// Species presets: named, documented L-systems with model and mesh defaults.
//
// The presets live in proto/species.json (the contract: served as is, less nothing, at
// GET /v1/species) and are embedded at build time. Each entry has
//   name             "quaking-aspen", ...: what a spec's "species" names
//   common_name, scientific_name, habit (a sentence on the form the L-system models)
//   division         "angiosperm" | "gymnosperm" (reaction wood side, seed 000 section 2)
//   bark             "spotted" | "ribbon" (geometric bark class, seed 000 section 4)
//   lsystem          a complete "lsystem" object of the spec (without "seed")
//   model            a complete-enough "model" object (its "type" and that type's params)
//   mesh             a "mesh" object (the voxel size the preset was designed for)
//   foliage          leaves or needles, their arrangement and colours by season
//                    (species/leaves.hpp; docs/foliage.md with the botanical sources)
// spec::parse() merges the caller's document over the preset (docs/spec.md, "species").
//
// Contract: all() parses and checks the embedded document once (thread-safe static
// initialisation); a malformed preset file is a build-time bug and throws
// std::logic_error naming the entry, which the tests exercise for every entry.
#pragma once
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "species/leaves.hpp"

namespace cambium::species {

// A preset's division and bark type, which a spec also selects (the cone-blend model's
// division, the bark's type): spec::Division and spec::BarkType name these, defined here,
// below spec, so that presets and specs read the same names.
enum class Division { angiosperm, gymnosperm };  // "angiosperm" | "gymnosperm"
enum class BarkType { spotted, ribbon };         // "spotted" | "ribbon"
const char* division_name(Division d);
const char* bark_type_name(BarkType b);

struct Species {
    std::string name, common_name, scientific_name, habit;
    Division division = Division::angiosperm;
    BarkType bark = BarkType::spotted;
    nlohmann::json lsystem, model, mesh;
    Foliage foliage;       // parsed and checked "foliage" (species/leaves.hpp)
};

// Every preset, in the file's order.
const std::vector<Species>& all();
// The preset called `name`, or nullptr.
const Species* find(std::string_view name);
// "quaking-aspen, paper-birch, ..." for error messages.
std::string names();
// The embedded proto/species.json document, parsed.
const nlohmann::json& document();
// SHA-256 of the embedded file (an ETag for GET /v1/species).
std::string_view sha256();

}  // namespace cambium::species

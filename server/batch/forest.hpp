// Forest scenes (POST /v1/batches): the request document, validated and reduced to the
// distinct trees it needs and the instances that place them.
//
// A forest is {"trees": [TREE, ...], "specs": {NAME: SPEC, ...}?, "defaults": SPEC?,
// "name": STRING?, "output": "scene" | "3dtiles"?}. A TREE names its tree one way:
//   "spec": SPEC (a tree spec, as POST /v1/meshes takes) or "spec": NAME (one of "specs"),
//   "species": NAME with an optional "seed" (the species preset, as {"species", "seed"}),
// and places it one way:
//   "position": [x, y, z] (default 0), "rotation_z": degrees about +z (default 0),
//   "scale": s or [sx, sy, sz] (> 0, default 1), or
//   "transform": a 4x4 matrix as 4 rows of 4 numbers (row-major, last row 0 0 0 1),
//   a rotation with positive scales along its axes and a translation (no shear, no
//   reflection: glTF instancing is translation, rotation and scale).
// "defaults" is merged under every tree's spec (RFC 7386 merge patch: the tree's members
// win). Every tree is a .glb mesh: "format" may only be "glb"; "lod" and "thumbnail" are
// for single meshes.
//
// Contract: plan_forest() validates everything before any compute and throws
// cambium::Problem (422, or 413-like 422 "limit-exceeded") whose pointer names the value in
// the request: /trees/3/transform/1/2, /specs/oak/internodes/4/start, /trees/9/spec/... Specs
// are parsed once per distinct text, then merged by RequestKey::request, so instances of
// the same skeleton and parameters share one tree whatever their wording. Cost: linear in
// the document plus one spec parse per distinct spec text, all of them charged to one
// spec::ParseBudget of ForestLimits::max_work (an L-system derivation shared by several
// texts, e.g. ones that differ only in "turtle", is expanded once), and the distinct trees'
// estimated voxels are bounded by ForestLimits::max_cost; beyond either, 422
// limit-exceeded naming the tree's pointer. Trees keep their leaves as their specs say (a
// species preset has them unless "foliage": {"enabled": false}, in its spec or in
// "defaults"): a tree's estimated leaves (Engine::key_for, foliage::estimate_count) are
// bounded per tree (foliage::kMaxLeavesPerTree, as POST /v1/meshes: 422 at the spec's
// /foliage/density) and, times its placements, summed over the scene
// (ForestLimits::max_scene_leaves: 422 limit-exceeded at the /trees/i that crosses it).
#pragma once
#include <array>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/cancel.hpp"
#include "encode/scene.hpp"
#include "engine/engine.hpp"
#include "spec/spec.hpp"

namespace cambium::batch {

// Documented in docs/http.md (POST /v1/batches).
struct ForestLimits {
    size_t max_instances = 100000;
    size_t max_unique_trees = 1000;
    size_t max_named_specs = 1000;
    // Parsing work of the whole batch (--max-batch-work): L-system expansions, turtle
    // drawings and skeletons, in spec::ParseBudget's units, charged before the work.
    size_t max_work = 1'000'000'000;
    // The summed spec::estimate_voxels of the distinct trees (--max-batch-cost).
    double max_cost = 2.0e10;
    // The scene's leaf instances: the summed estimated leaves x placements of the trees
    // (--max-scene-leaves; about 28 bytes each in the scene .glb).
    double max_scene_leaves = 4.0e6;
};

struct ForestTree {
    std::shared_ptr<const spec::TreeSpec> spec;
    nlohmann::json document;  // the spec document after defaults (what is persisted)
    RequestKey key;           // from the engine that planned (key.request is device-free)
    std::string pointer;      // where the first instance of it named it (/trees/i/spec, ...)
    size_t instances = 0;
    double cost = 0;          // spec::estimate_voxels at the tree's voxel size
    double leaves = 0;        // estimated leaves of one placement (0: none; Engine::key_for)
};

struct ForestInstance {
    size_t tree = 0;                   // index into ForestPlan::trees
    encode::Placement placement;       // the same transform as TRS
    std::array<double, 16> matrix{};   // row-major 4x4
};

struct ForestPlan {
    std::string name;
    // "output": "3dtiles": the outputs are a 3D Tiles 1.1 tileset as well (batch/tiles.hpp),
    // and every tree without "lod" gets "lod": "auto".
    bool tiles = false;
    std::vector<ForestTree> trees;
    std::vector<ForestInstance> instances;
    double total_cost() const;
};

// `cancelled` (may be empty) is polled between trees and during L-system expansions (the
// caller's deadline): true stops the planning with cambium::Cancelled. `work` (if given)
// receives the parsing work the plan charged (spec::ParseBudget units).
ForestPlan plan_forest(const nlohmann::json& doc, const Engine& engine, const ForestLimits& limits = {},
                       const CancelCheck& cancelled = {}, size_t* work = nullptr);

// Row-major matrix -> TRS; false (with why) when it has shear, a reflection, a zero or
// non-finite scale, or a last row other than 0 0 0 1 (tolerance 1e-4 relative).
bool decompose(const std::array<double, 16>& m, encode::Placement& out, std::string& why);

}  // namespace cambium::batch

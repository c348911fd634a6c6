// A forest as a 3D Tiles 1.1 tileset ("output": "3dtiles"; issue 26 part 3; docs/batches.md
// "3D Tiles").
//
// Contract: make_tileset() lays a quadtree over the footprint of the instances (the x-y
// box of their positions in the service's z-up frame), splitting a tile while it holds more
// than kTileInstances instances, at most kMaxTileDepth deep. A tile of height h (the
// longest path from it down to a leaf tile; 0 at the leaves) holds every instance below it,
// each drawn at its tree's level min(h, its chain's last): leaves draw level 0, the root
// the coarsest. refine is REPLACE (a tile's children replace it). Each tile's content is a
// .glb: the encode_instanced_scene of its instances at their levels (EXT_mesh_gpu_instancing
// per tree, leaves composed, y-up root as 3D Tiles expects of glTF content) with
// EXT_structural_metadata and EXT_instance_features (encode/features.hpp): class "tree"
// with species, seed, height, trunk_diameter, skeleton_hash, one row per instance in the
// tile. geometricError: of a leaf tile 0; of another the largest monotone deviation
// (switch_distance / the manifest's factor: the running maximum of the levels' measured
// deviations) of the levels it draws, and at least its children's; the tileset's is the
// root's doubled (at least 1 m). Bounding volumes are boxes holding every instance's
// transformed tree bounds, so a parent's holds its children's. Every file is an asset in
// `store`: tile contents under the SHA-256 of their bytes, referenced by relative URIs
// ("<key>.glb"), and tileset.json under the SHA-256 of its bytes; returns its key and
// figures. Cost: one scene encode per tile (the instances of a tile of height h are
// encoded once per level above them: O(instances x depth)).
#pragma once
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "batch/forest.hpp"
#include "cache/store.hpp"

namespace cambium::batch {

inline constexpr size_t kTileInstances = 32;
inline constexpr int kMaxTileDepth = 6;

struct TilesetInput {
    const ForestPlan* plan = nullptr;
    std::vector<std::string> keys;  // per tree: its base asset key
    std::vector<nlohmann::json> metas;  // per tree: its base entry's metadata
    std::vector<nlohmann::json> chains;  // per tree: lod_switches (null: level 0 only)
    // per tree: level 0's .glb, then its levels'
    std::vector<std::vector<std::shared_ptr<const std::vector<uint8_t>>>> glbs;
    double switch_factor = 1;  // H / (2 tan(fov / 2) px): switch_distance = deviation x this
};

struct TilesetOutput {
    std::string key;     // tileset.json's asset key
    size_t tiles = 0, contents = 0, depth = 0;
    uint64_t bytes = 0;  // tileset.json and every content
    double geometric_error = 0;
};

TilesetOutput make_tileset(const TilesetInput& in, cache::Store& store);

}  // namespace cambium::batch

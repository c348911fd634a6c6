// The asset format: what the cache stores for an engine result, used alike by the HTTP
// layer (requests) and the batch layer (forest trees).
//
// An asset is a cache entry (cache::Entry): the bytes of one format and a metadata
// document beside them (docs/cache.md). The metadata holds what every answer reports
// without decoding the bytes: key, skeleton hash, format, compression, sizes, bounds,
// compute time, and per format the surface's measured deviation and error, the bark and
// flow texture statistics (meshes), the grids (volumes), the picture's size (previews).
// A mesh with levels of detail lists them ("lods"); each level after the base is an asset
// of its own, with a "lod" member naming its base, put in the store before the base's
// entry so that a base found in the cache implies its levels were stored.
//
// A .glb with "material": "bark" names its maps (engine MaterialKey): each of the three
// PNGs is an asset of its own (format "png", /v1/assets/<image key>.png, metadata with the
// material's key, the map's name, its size and the patch's period), shared by every tree
// of a species and age. make() looks them up before running the engine when the process's
// first level (cached_material) lacks them, so that no process makes maps that any
// replica stored, also after a restart, and puts any that the store lacks afterwards.
//
// Contract: make() runs the engine and never touches the store except to put the levels
// and the material's maps; the caller stores the base (usually through
// Store::get_or_compute). Thread-safe.
#pragma once
#include <array>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "cache/store.hpp"
#include "engine/engine.hpp"

namespace cambium::asset {

// The public address of an asset: /v1/assets/<key>.<ext>.
std::string path(const std::string& key, std::string_view ext);

// The entry of (s, fmt) made by `eng` (any device's engine), whose key must be `key`
// (std::logic_error otherwise). The levels of detail are put in `store`; the stage times
// go to *times when given. `cancelled` as in RunOptions.
cache::Entry make(const Engine& eng, const spec::TreeSpec& s, Format fmt, const std::string& key, cache::Store& store,
                  StageTimes* times = nullptr, CancelCheck cancelled = {});

// The entry of a result already made: its bytes (moved out of r) and metadata; levels of
// detail (moved out of r too) are put in `store`.
cache::Entry entry_of(RunResult& r, const spec::TreeSpec& s, cache::Store& store);

// The maps of `k` from the store (all three, verified against k), or null.
std::shared_ptr<const encode::MaterialImages> load_material(cache::Store& store, const MaterialKey& k);
// Puts the maps of a mesh's material that the store lacks; returns how many it put.
size_t store_material(cache::Store& store, const MeshOutput::Material& m);

// Every level of detail a base entry lists is still in the store (and is touched, so that
// a chain in use stays together in the LRU order). True for an entry without levels.
bool levels_cached(cache::Store& store, const nlohmann::json& meta);

// ---- Octahedral impostors (docs/impostors.md)
//
// An impostor is a cache entry at Engine::impostor_key (format "json": GET
// /v1/assets/<key>.json serves its bytes, the metadata document itself) and three parts,
// each an asset of its own put in the store before the entry (as levels of detail are):
// the two atlases (format "png", /v1/assets/<part key>.png) and the quad (format "glb").
// A part's key is impostor_part_key(key, name), name "color", "normal_depth" or "quad".
// The metadata: key, skeleton_hash, format "json", type "impostor", views, resolution,
// atlas (px), mapping "hemi-octahedral", frame "gltf-y-up", sphere {centre, radius},
// images {color, normal_depth} and quad (asset paths), mips [{resolution, atlas, color,
// normal_depth}] (the atlases at half, a quarter, ... of the resolution, down to
// spec::kImpostorMipMin px a view: parts "color@R", "normal_depth@R"), parts {name: key}, part_bytes,
// coverage, internodes, primitives, foliage (when the spec has leaves), compute_ms and
// timings_ms (skeleton, build, trace, encode).
inline constexpr std::array<const char*, 3> kImpostorParts = {"color", "normal_depth", "quad"};
std::string impostor_part_key(const std::string& key, std::string_view part);

// The impostor of (s, o) made by `eng`, whose impostor_key(s, o).key must be `key`
// (std::logic_error otherwise): its parts are put in `store`, the entry is returned for
// the caller to store (Store::get_or_compute, as make()'s). `cancelled` is polled between
// the views (cambium::Cancelled: nothing stored). Thread-safe. Cost: views^2 traces of
// resolution^2 rays on eng's device (docs/performance.md).
cache::Entry make_impostor(const Engine& eng, const spec::TreeSpec& s, const spec::Impostor& o, const std::string& key,
                           cache::Store& store, CancelCheck cancelled = {});

// Every part an impostor entry lists is still in the store (and touched); false for an
// entry that is not an impostor's.
bool impostor_cached(cache::Store& store, const nlohmann::json& meta);

}  // namespace cambium::asset

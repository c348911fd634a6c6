// Engine: the whole pipeline for one request, spec -> skeleton -> field program ->
// sparse evaluation -> mesh -> encoded bytes (or, for Format::vdb, -> level set ->
// .vdb bytes, without meshing; for Format::flow, field program -> particle flow ->
// JSON trails, without evaluating a grid), with the time of every stage.
//
// Contract: an Engine owns one OpenCL Runtime (program built once) and is safe to use
// from several threads at once. run() throws cambium::Problem for caller faults (already
// raised by spec::parse) and std::runtime_error for environment faults.
#pragma once
#include "engine/field_query.hpp"
#include "core/cancel.hpp"
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <variant>
#include <vector>

#include "compute/runtime.hpp"
#include "core/trimesh.hpp"
#include "encode/material.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"

namespace cambium::model {
struct FieldProgram;
}
namespace cambium::compute {
struct SparseField;
}

namespace cambium {

// glb, drc: meshes; vdb: a level set; flow: the particle-flow trails and statistics as a
// JSON document (POST /v1/flows; format_name "json").
// png: a sphere-traced preview picture (POST /v1/previews, mesh thumbnails).
enum class Format { glb, drc, vdb, flow, png };
const char* format_name(Format f);

struct StageTimes {
    double parse_ms = 0, skeleton_ms = 0, build_ms = 0, index_ms = 0, classify_ms = 0, kernel_ms = 0;
    double grid_ms = 0, contour_ms = 0, normals_ms = 0, encode_ms = 0;  // vdb: level set in grid_ms,
                                                                       // extra grids in normals_ms
    // The surface's own work (mesh::SurfaceStats): projection onto the zero set,
    // simplification, measurement of the deviation.
    double project_ms = 0, simplify_ms = 0, measure_ms = 0;
    // spec "lod": the levels' own re-meshes and simplifications (their measured deviations
    // are in measure_ms, their encodes in encode_ms).
    double lod_ms = 0;
    double evaluate_ms() const { return index_ms + classify_ms + kernel_ms; }
    double mesh_ms() const {
        return grid_ms + contour_ms + normals_ms + project_ms + simplify_ms + measure_ms + lod_ms;
    }
    double total_ms() const { return parse_ms + skeleton_ms + build_ms + evaluate_ms() + mesh_ms() + encode_ms; }
};

// One level of detail after the base mesh (spec "lod"): its own cache key and bytes, on the
// chain's shared quantization grid.
struct LodResult {
    spec::LodLevel level;
    std::string key;              // lod_key(base key, index)
    std::vector<uint8_t> bytes;
    size_t vertices = 0, triangles = 0;
    // Error levels: the measured distance to the level's source surface, the base's mesh
    // (or the level's own re-mesh with a voxel_size), whichever mesh was simplified.
    double deviation = -1;
    // Error levels of the base: the mesh simplified, 0 the base, k level k (the level before,
    // itself within a smaller error of the base).
    size_t simplified_from = 0;
    // Measured on every level (mesh::surface_error, a sampled symmetric Hausdorff distance):
    // the wood's distance from the base mesh, whatever the level's source.
    double from_base = -1;
    // The leaves a level keeps (spec "foliage" on a glb; engine.cpp add_leaf_levels): its
    // simplified leaf meshes on every leaf_every-th of the base's leaves, each scaled by
    // sqrt(leaf_every) so the crown keeps its leaf area; the triangles those instances draw;
    // and leaf_deviation, measured: the widest band in which they differ from the base's
    // leaves (a simplified leaf's shape error, a kept leaf's growth, a dropped leaf's gap
    // to the nearest kept one bounded by its size). -1: no leaves.
    size_t leaf_every = 1, leaves = 0, leaf_triangles = 0;
    double leaf_deviation = -1;
    bool fell_back = false;       // the simplifier kept its input (mesh::SimplifyStats::fell_back)
    double ms = 0;                // re-mesh + simplify + encode
};

// Cache key of level `index` (1-based: 0 is the base, whose key is the request's) of the
// chain whose base has `base_key`.
std::string lod_key(const std::string& base_key, size_t index);

// spec "foliage" on a glb or png answer: the leaves placed (those whose blade the wood
// holds outside), the leaf meshes they use and the triangles they stand for (instanced in a
// .glb, drawn into a preview); the time of placement and encoding (glb) or of placement,
// expansion and the composite (png), part of StageTimes::encode_ms.
struct FoliageOutput {
    size_t leaves = 0, leaf_meshes = 0, triangles = 0;
    double ms = 0;
};

// What a mesh answer (glb, drc) has besides its bytes.
struct MeshOutput {
    TriMesh geometry;             // the mesh encoded (wood, bark or both)
    // The surface (mesh::SurfaceStats): its measured deviation from the field's zero set at
    // voxel_size (-1: the uniform mesh, not measured), the voxel it was contoured at, and
    // the error and budget it was made for.
    double deviation = -1, mesh_voxel = 0, max_error = 0;
    size_t max_triangles = 0;
    bool error_met = true;        // false: no mesh reached max_error (mesh::SurfaceStats::error_met)
    // spec "bark" with a surface "bark" or "both": its triangles, decorated features, and
    // the fraction of probes a background quad covers.
    struct Bark {
        size_t triangles = 0, features = 0;
        double coverage = 0;
        std::array<uint8_t, 3> background{};  // sRGB of the background polygons (and of the tubes)
    };
    std::optional<Bark> bark;
    // spec mesh.twigs "tubes": the internodes thinner than the grid, meshed as tubes beside the
    // field's surface (mesh/twigs.hpp) and part of geometry: chains (components), internodes,
    // triangles (all 0 without such internodes or with "implicit").
    struct Twigs {
        size_t tubes = 0, internodes = 0, triangles = 0;
    };
    Twigs twigs;
    // spec "material": "bark": the embedded bark maps (encode/material.hpp), an asset of
    // their own (MaterialKey: the same for every tree of a species and age).
    struct Material {
        int resolution = 0;
        size_t image_bytes = 0;           // the three PNGs
        std::array<double, 2> scale{};    // KHR_texture_transform's
        double ms = 0;                    // making the maps (0 when cached)
        std::string key;                  // MaterialKey::key
        std::array<std::string, 3> image_keys;  // MaterialKey::image_keys
        // "made": this run made the maps; "process": the process's first level had them
        // (cached_material; the asset layer says "store" when it put them there from the
        // asset cache).
        std::string source;
        // The maps as made or cached (scale: the patch's period, MaterialImages' convention
        // for the cached copy), for the asset layer to store.
        std::shared_ptr<const encode::MaterialImages> images;
    };
    std::optional<Material> material;
    // mesh.uv "flow": texture coordinates from the particle flow (flow::flow_texcoords).
    struct FlowUv {
        double coverage = 0;      // fraction of vertices within max_link of a trail
        double period = 0;        // world length of u = 1 (the root ring's circumference)
        double anisotropy_median = 0, anisotropy_p90 = 0;  // flow::uv_distortion
        double seam_fraction = 0;  // triangles straddling a u seam (span > 0.1)
    };
    std::optional<FlowUv> uv;
    size_t tips_total = 0, tips_reached = 0;  // of the flow behind uv or bark (0: no flow)
    // spec "foliage" (glb only): leaves as EXT_mesh_gpu_instancing nodes of a few leaf
    // meshes; the triangles the instances stand for; placement and encoding time.
    using Foliage = FoliageOutput;
    std::optional<Foliage> foliage;
    // spec "lod": the levels after the base and the Draco quantization grid every level
    // shares (bits 0 without levels: a meshopt chain with float positions).
    std::vector<LodResult> lods;
    size_t lod_levels_requested = 0;  // the chain asked for ("auto": the levels it picked)
    int quantization_bits = 0;
    std::array<float, 3> quantization_origin{};
    float quantization_range = 0;
};

// A vdb answer: the level set's active voxels and the grids written.
struct VolumeOutput {
    size_t active_voxels = 0, grids = 0;
};

// A png answer (a sphere-traced preview, its leaves composited in).
struct PreviewOutput {
    int width = 0, height = 0;
    double hit_fraction = 0;      // pixels showing the tree (wood or leaves)
    std::optional<FoliageOutput> foliage;  // spec "foliage" enabled: the leaves drawn
};

// An octahedral impostor (spec "impostor", docs/impostors.md, preview/impostor.hpp): the
// atlases as PNGs and the quad as a .glb, made by Engine::run_impostor; the asset layer
// stores them (asset::make_impostor).
struct ImpostorResult {
    std::string key, skeleton_hash;   // key: Engine::impostor_key
    spec::Impostor options;
    int atlas = 0;                    // px along each side of both atlases
    std::array<double, 3> centre{};   // the framing ball, glTF y-up frame (x, z, -y of the spec's)
    double radius = 0;
    std::vector<uint8_t> color_png, normal_depth_png, quad_glb;
    // The atlases at half, a quarter, ... of the views' resolution, down to 16 px a view
    // (preview::halve_atlas): what a viewer downloads for a tree that is far enough.
    struct Mip {
        int resolution = 0, atlas = 0;
        std::vector<uint8_t> color_png, normal_depth_png;
    };
    std::vector<Mip> mips;
    double coverage = 0;              // covered fraction of the atlas
    size_t internodes = 0, primitives = 0;
    std::optional<FoliageOutput> foliage;
    uint64_t rays = 0, hits = 0;
    // skeleton_ms, build_ms; index_ms, kernel_ms: the traces (all views); encode_ms: the
    // leaves (placement, composite), the atlas assembly, the PNGs and the quad
    StageTimes times;
    // encode_ms broken down (bench_impostor prints it): the leaves placed and expanded,
    // their splat index, the composite and the assembly (thread time summed over the views),
    // the mips, and every PNG (wall time, encoded at once); splats and triangles drawn,
    // summed over the views
    struct Breakdown {
        double leaves_ms = 0, splat_index_ms = 0, composite_ms = 0, assemble_ms = 0, mips_ms = 0, png_ms = 0;
        size_t leaf_splats = 0, leaf_triangles = 0;
        uint64_t rays_traced = 0;  // of rays, those traced (the others cannot meet the wood)
    } breakdown;
};

// A flow answer (the trails as JSON).
struct FlowOutput {
    size_t tips_total = 0, tips_reached = 0, trail_points = 0;
};

// The sparse evaluation behind a mesh or a volume (compute::EvalStats).
struct EvalCounts {
    size_t candidate_bricks = 0, evaluated_bricks = 0, inside_bricks = 0;
    double prim_evals = 0;
};

// One run's answer: what every format has, and the output of its format.
struct RunResult {
    std::string skeleton_hash;
    std::string key;              // cache key (Engine::key_for)
    Format format = Format::glb;
    std::vector<uint8_t> bytes;
    size_t internodes = 0, primitives = 0;
    EvalCounts eval;              // meshes and volumes
    std::array<float, 3> lo{}, hi{};  // bounds of the mesh or the level set (0 for png, flow)
    StageTimes times;
    std::variant<MeshOutput, VolumeOutput, PreviewOutput, FlowOutput> output;

    // The output of the result's format; std::logic_error for another format's.
    const MeshOutput& mesh() const { return get<MeshOutput>("a mesh"); }
    MeshOutput& mesh() { return const_cast<MeshOutput&>(std::as_const(*this).mesh()); }
    const VolumeOutput& volume() const { return get<VolumeOutput>("a volume"); }
    const PreviewOutput& preview() const { return get<PreviewOutput>("a preview"); }
    const FlowOutput& flow() const { return get<FlowOutput>("a flow"); }

private:
    template <class T>
    const T& get(const char* what) const {
        if (const T* o = std::get_if<T>(&output)) return *o;
        throw std::logic_error(std::string("this result (") + format_name(format) + ") is not " + what);
    }
};

// spec "material": "bark" on a .glb: the identity of its maps. They depend only on the
// bark parameters of the spec at its age (bark_params_for: the species' or the "bark"
// type's), the resolution and versions::material, not on the tree or the device (they are
// made on the host), so every tree of a species and age shares them.
inline constexpr std::array<const char*, 3> kMaterialMaps = {"base_color", "normal", "occlusion_roughness_metallic"};
struct MaterialKey {
    std::string text;                       // canonical JSON of what the maps depend on
    std::string key;                        // SHA-256 of text (64 lowercase hex)
    std::array<std::string, 3> image_keys;  // SHA-256 of text + "\n" + kMaterialMaps[i]
    int resolution = 0;
};
// nullopt unless f is glb and the spec's material is "bark".
std::optional<MaterialKey> material_key(const spec::TreeSpec& s, Format f);
// The process's first level of material images by MaterialKey::key, shared by every engine
// (at most 64 entries, the oldest dropped first; MaterialImages::scale holds the patch's
// period). cached_material: null when absent.
std::shared_ptr<const encode::MaterialImages> cached_material(const std::string& key);
void keep_material(const std::string& key, std::shared_ptr<const encode::MaterialImages> images);

struct RunOptions {
    Format format = Format::glb;
    std::function<void(const std::string& stage, double fraction)> progress;  // may be empty
    // Polled between stages, brick chunks, LOD levels and flow steps: true -> run() throws
    // cambium::Cancelled (core/cancel.hpp) and produces nothing. May be empty.
    CancelCheck cancelled;
};

// The cache identity of a request, computed without any heavy work.
struct RequestKey {
    std::string skeleton_hash;  // SHA-256 of the canonical skeleton
    std::string key;            // SHA-256 of everything that determines the output bytes
    std::string material;       // the text that was hashed into key (for logs and tests)
    // The request alone, without the device: SHA-256 of the material before its engine
    // version line plus the device-independent part of that version. Two engines on
    // different devices give one request the same `request` and their own `key`s
    // (Engine::rekey): batch dedup is by `request`, every cached result by `key`.
    std::string request;
    std::string request_material;  // material up to (without) the engine version line
};

class Engine {
public:
    explicit Engine(std::shared_ptr<compute::Runtime> rt, spec::Limits limits = {});
    // Creates the runtime from CAMBIUM_CL_PLATFORM / CAMBIUM_CL_DEVICE.
    static std::unique_ptr<Engine> create_default();

    RunResult run_text(std::string_view spec_json, const RunOptions& opt) const;
    RunResult run(const spec::TreeSpec& spec, const RunOptions& opt, double parse_ms = 0) const;

    // Key of (spec, format): canonical skeleton, model parameters after defaults, mesh
    // and Draco parameters, output format, and engine_version(). Specs that resolve to the
    // same skeleton and parameters share a key whatever their formatting or key order.
    RequestKey key_for(const spec::TreeSpec& spec, Format format) const;
    // The same, and *leaves (if given): the leaves the answer will hold at most, from the
    // same skeleton before any geometry (foliage::estimate_count with the species' foliage,
    // what run() checks against the per-tree limit; 0 without foliage or for another
    // format than glb). Forest plans bound a scene's leaves with it.
    RequestKey key_for(const spec::TreeSpec& spec, Format format, double* leaves) const;
    // Key of the octahedral impostor of `spec` with options `o` (o.enabled is not read):
    // the skeleton, model, leaves (foliage_key when the spec has them), the wood's colour
    // (spec preview.color), views, resolution, versions::impostor and the render kernels'
    // hash, then the engine's version as every key.
    RequestKey impostor_key(const spec::TreeSpec& spec, const spec::Impostor& o) const;
    // The impostor itself (preview/impostor.hpp's atlases with the leaves composited as
    // previews have them, PNG-encoded, and the quad .glb); `cancelled` is polled between
    // stages and views (cambium::Cancelled). Cost: views^2 traces of resolution^2 rays.
    // The leaves run_impostor composites into the atlas (the spec's foliage placed as a
    // preview has it, foliage::expand'ed; empty without "foliage"); for benchmarks that
    // render the atlas with other preview::ImpostorParams.
    TriMesh impostor_leaves(const spec::TreeSpec& spec) const;
    ImpostorResult run_impostor(const spec::TreeSpec& spec, const spec::Impostor& o,
                                const CancelCheck& cancelled = {}) const;
    // The same request's key on this engine's device (k from any engine's key_for).
    RequestKey rekey(const RequestKey& k) const;
    // Everything besides the request that can change the bytes: key schema version,
    // kernel source hash, Draco and OpenVDB versions, OpenCL device name and driver.
    const std::string& engine_version() const { return engine_version_; }

    const compute::Runtime& runtime() const { return *rt_; }
    const spec::Limits& limits() const { return limits_; }

    // POST /v1/field: the model's field, its gradient and inside-ness at `points`, on the
    // host in double precision (field_query.hpp); no device and no grid. *skeleton_hash (if
    // given) receives the skeleton's hash.
    static FieldSamples sample_field(const spec::TreeSpec& spec, const std::vector<std::array<double, 3>>& points,
                                     std::string* skeleton_hash = nullptr);

private:
    struct FlowUv;
    struct Wood;  // the skeleton the field meshes and the tubes beside it (engine.cpp)
    using Report = std::function<void(const char* stage, double fraction)>;
    void run_preview(const spec::TreeSpec& s, const model::FieldProgram& prog, const Skeleton& sk, RunResult& r,
                     const Report& report) const;
    void run_flow(const spec::TreeSpec& s, const model::FieldProgram& prog, const Skeleton& sk, const RunOptions& opt,
                  RunResult& r, const Report& report) const;
    void run_volume(const spec::TreeSpec& s, const model::FieldProgram& prog, const compute::SparseField& field,
                    RunResult& r, const Report& report) const;
    void run_mesh(const spec::TreeSpec& s, const model::FieldProgram& prog, const Skeleton& sk, const Wood& wood,
                  const compute::SparseField& field, const RunOptions& opt, RunResult& r, const Report& report) const;
    std::unique_ptr<FlowUv> flow_texcoords_of(const spec::TreeSpec& s, const model::FieldProgram& prog, const Skeleton& sk,
                                              const CancelCheck& cancelled, MeshOutput& out) const;
    void add_bark(const spec::TreeSpec& s, const model::FieldProgram& prog, const Skeleton& sk,
                  const std::string& skeleton_hash, MeshOutput& out, const FlowUv* flow_uv,
                  const CancelCheck& cancelled) const;
    void make_lods(const spec::TreeSpec& s, const model::FieldProgram& prog, const Skeleton& sk, const Wood& wood,
                   const RunOptions& opt, RunResult& r, const FlowUv* flow_uv, const Report& report) const;
    void add_foliage(const spec::TreeSpec& s, const Skeleton& sk, const model::FieldProgram& field, RunResult& r) const;
    RequestKey key_of(const Skeleton& sk, const spec::TreeSpec& spec, Format format) const;
    RequestKey finish_key(RequestKey k, const std::string& request_material) const;

    std::shared_ptr<compute::Runtime> rt_;
    spec::Limits limits_;
    std::string engine_version_, common_version_;
};

}  // namespace cambium

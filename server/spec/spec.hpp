// Spec v1: the JSON tree description every entry point accepts (see proto/spec-v1.schema.json).
//
// Contract: parse() validates everything a caller can get wrong before any heavy work
// and throws cambium::Problem (status 400 for malformed JSON, 422 for invalid values,
// 422 with type "limit-exceeded" for values beyond Limits) naming the JSON pointer of the first offending value.
// A TreeSpec returned by parse() is valid: ids unique, parents present, acyclic, one
// root, finite numbers, radii > 0, internodes of non-zero length, every child starting on
// its parent, and estimated work within the limits. Input is untrusted.
#pragma once
#include "spec/foliage.hpp"
#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/problem.hpp"
#include "species/species.hpp"

namespace cambium::spec {

using Vec3 = std::array<double, 3>;

// Modes a spec selects, parsed once here (the names are what the JSON says).
enum class ModelType { blobtree, cone_blend };    // "model.type": "blobtree", "cone-blend"
enum class Junction { smooth, ridge };            // "model.junction" and an internode's "junction"
enum class RadiusBlend { spatial, linear };       // "model.radius_blend"
using species::Division;                          // "model.division" (a species' division too)
using species::BarkType;                          // "bark.type" (a species' bark too)
enum class Uv { blend, flow, none };             // "mesh.uv"
enum class BarkSurface { implicit, bark, both };  // "bark.surface"
enum class Twigs { tubes, implicit };             // "mesh.twigs"
const char* model_type_name(ModelType t);
const char* junction_name(Junction j);
const char* radius_blend_name(RadiusBlend b);
using species::division_name;
using species::bark_type_name;
const char* uv_name(Uv u);
const char* bark_surface_name(BarkSurface s);
const char* twigs_name(Twigs t);

// Per-internode BlobTree options (blobtree model only; docs/spec.md).
struct Organ {
    std::optional<Junction> junction;  // none: the model's; "smooth" or "ridge" at this internode's junctions
    double pruned_at = -1;          // < 0: not pruned; else the saw cut's position t in (0, 1]
    double pruned_influence = 0;    // radius of influence of the cut (0: half the base radius)
    double pruned_callus = 0;       // wound healing: how far the callus roll has closed over the
                                    //   cut, [0, 1] of its radius (0: a fresh cut)
    bool scar = false;              // lost: a short stub and a negative field instead of the branch
    double scar_length = 1.0;       // stub length, in base radii
    double scar_influence = 3.0;    // negative field's radius of influence, in base radii
    double scar_depth = 1.0;        // negative field's strength (weight), in [0.05, 2]
    double bend = -1;               // < 0: the model's; else the bend angle in degrees [0, 45]
    bool any() const { return junction.has_value() || pruned_at >= 0 || scar || bend >= 0; }
};

struct Internode {
    int64_t id = 0;
    std::optional<int64_t> parent;  // nullopt for the root
    Vec3 start{}, end{};
    double base_radius = 0, tip_radius = 0;
    Organ organ;
};

// "model": field model and its parameters. Defaults are the documented ones.
// Parameters of one model type are rejected (422, naming them) on the other type.
struct Model {
    ModelType type = ModelType::blobtree;  // "blobtree" (seed 001) or "cone-blend" (seed 000)
    // blobtree
    bool bulge_reduction = true;     // shorten a basal internode continuing into one branch
    double bulge_factor = 1.75;      // delta_A = bulge_factor * r_Bt (seed 001 eq. 3)
    double joint_union = 0;          // joint compensation reach in joint radii, [0, 8]; 0 (default): eq 3 (docs/model.md: compensation leaves cavities at some reaches)
    Junction junction = Junction::smooth;  // "smooth" (summation) or "ridge" (PCM among branches, eqs 4-7)
    bool ridge_offsets = true;       // "ridge": the displacements of eqs 6-7 (false: the paper's panel before them)
    double pcm_width = 0.5;          // PCM propagation width, in field units (0, 0.5]
    double pcm_bulge = 20;           // PCM bulge parameter k in [0, 50] among a tip's branches (ridges)
    double collar_bulge = 3;         // PCM bulge k of a lateral against its parent (collars), [0, 20]
    double bend = 0;                 // Barr bend of laterals, degrees [0, 45]
    // "tips": "round" (the paper's hemispherical caps) or "bud": a terminal bud past every
    // branch tip (model/field_program.hpp, BudProfile), bud_length tip radii long, swelling
    // to bud_width tip radii; applies to the field and to the twig tubes
    bool tip_buds = false;
    double bud_length = 4;           // [1, 12] tip radii
    double bud_width = 1.3;          // [0.6, 3] tip radii
    // cone-blend (Hart & Baker, seed 000 section 2)
    RadiusBlend radius_blend = RadiusBlend::linear;  // "spatial" (eq 4) or "linear" (eq 5)
    bool swelling = true;            // cubic swelling of a lateral's base to its parent's radius
    double swelling_extent = 1.5;    // swelling length along the lateral, in parent radii at the junction
    Division division = Division::angiosperm;  // "angiosperm" (tension wood up) or "gymnosperm" (down)
    bool reaction_wood_auto = false; // "reaction_wood": "auto" (static moment estimate)
    double reaction_wood = 0;        // Delta r (eq 6) in spec units when not auto
};

// "mesh": sampling of the implicit surface.
struct Mesh {
    double voxel_size = 0.02;        // grid spacing in the caller's units
    Uv uv = Uv::blend;               // texture coordinates: "blend" (blobtree's blended frames;
                                     // none for cone-blend), "flow" (from the particle flow's
                                     // trails, with the "flow" parameters), "none"
    // The surface answered (server/mesh/surface.hpp): the largest distance, in world units,
    // from it to the field's zero set at voxel_size (0: the uniform mesh at voxel_size);
    double max_error = 0.01;         // voxel_size / 2 unless the request gives it or max_triangles
                                     // (0 by default with uv "flow")
    size_t max_triangles = 0;        // > 0: a triangle budget instead (between 0.8 N and N)
    // Internodes thinner than the grid (mesh/twigs.hpp): "tubes" meshes them as explicit
    // tapered tubes beside the field's surface, "implicit" leaves them to the field.
    Twigs twigs = Twigs::tubes;
    // Wind-ready vertex data (mesh/wind.hpp): the .glb's wood and leaf instances get the
    // _WIND attribute (a .drc and the other formats ignore it).
    bool wind = false;
};
constexpr size_t kMaxMeshTriangles = 50000000;

// "draco": compression options. 0 position bits = automatic (error <= voxel/4).
struct Draco {
    int position_bits = 0;           // 0 (auto) or 8..24
    int normal_bits = 8;             // 4..16 (Draco's own CLI default)
    int texcoord_bits = 12;          // 4..16
    int encode_speed = 3;            // 0 (smallest) .. 10 (fastest); see docs/performance.md
    int decode_speed = 3;            // 0 .. 10; Draco picks its tools from both speeds
};

// "volume": the .vdb output of POST /v1/volumes (docs/http.md).
struct Volume {
    double half_width = 3;  // narrow band half-width in voxels, [1, 8]
    bool fog = false;       // add a "density" fog volume
    bool uv = false;        // add a "uv" grid of texture coordinates (blobtree)
};

// "flow": parameters of POST /v1/flows (flow::FlowParams; docs/flow.md). Lengths and
// speeds in the paper's units, multiplied by `scale` (0: root base radius / 0.5).
struct Flow {
    double scale = 0;
    double steps_per_second = 100;
    double initial_speed = 2, tangential_speed = 0;  // tangential > 0: spiral bark
    double max_link = 0.15, min_link = 0.05;
    double link_k = 100, link_damping = 1, beam_k = 100, beam_damping = 10;
    int trail_every = 5;
    int max_steps = 20000;
    bool trails = true;
    bool fallbacks = true;  // false: the flow by itself, without Cambium's fallbacks (docs/flow.md)
};

// "species": the preset a request named (resolved by parse(); docs/spec.md).
struct SpeciesRef {
    std::string name;   // "quaking-aspen", ...
    Division division;  // its reaction wood side (seed 000 section 2)
    BarkType bark;      // its geometric bark class (seed 000 section 4)
};

// "preview": the picture of POST /v1/previews and of mesh thumbnails (docs/spec.md): a
// sphere-traced render of the field (server/preview/trace.hpp), orthographic, framing the
// whole tree by default.
struct Preview {
    int width = 512, height = 512;            // [16, 2048]
    double azimuth = 30, elevation = 15;      // camera, degrees (as preview::View)
    double margin = 0.04;                     // [0, 0.4] of the image on each side
    std::array<double, 3> light{-0.45, 0.55, 0.70};  // towards the light, camera space
    double ambient = 0.22, specular = 0.12;   // [0, 1]
    bool shadows = true;
    std::array<int, 3> background{255, 255, 255}, color{182, 164, 144};  // 0..255
};

// "bark": geometric bark (seed 000 section 4; server/bark/bark.hpp) on POST /v1/meshes.
struct Bark {
    BarkSurface surface = BarkSurface::implicit;  // "implicit" (the blended mesh), "bark" (the bark
                                       // geometry) or "both"
    double age = 0.5;                  // [0, 1]: smooth young bark .. heavily textured old bark
    double density = -1;               // [0, 1] fraction of polygons with a feature; < 0: the preset's
    std::optional<BarkType> type;      // "spotted" | "ribbon"; none: the species' (else spotted)
    size_t max_triangles = 4000000;    // 422 beyond (the estimate is in the problem)
};

// "material" (issue 25; docs/spec.md): the .glb's wood material. "plain" (the default for
// now) is one base colour; "bark" embeds tileable PBR bark maps of the species (or of the
// bark type) at `age` (server/material), `resolution` texels square, scaled onto the
// texture coordinates with KHR_texture_transform; it needs texture coordinates, and
// implies "mesh": {"uv": "flow"} when the request gives no "uv". `ridges` (issue 25 part 3,
// docs/bark.md "Ridge discolouration"): how much the bark darkens where the PCM ridges and
// collars push the surface out (glTF COLOR_0, mesh/ridges.hpp); resolved at parse time:
// 0.5 with "bark" unless given, 0 (and only 0) with "plain".
enum class MaterialType { plain, bark };
inline constexpr double kDefaultRidges = 0.5;
struct Material {
    MaterialType type = MaterialType::plain;
    int resolution = 512;             // [16, 2048], a power of two
    std::optional<double> age;        // [0, 1]; none: bark.age
    double ridges = 0;                // [0, 1]
};

// "impostor" (issue 26; docs/impostors.md): an octahedral impostor of the tree, an atlas of
// views x views tiles of resolution px over the upper hemisphere (server/preview/impostor.hpp),
// POST /v1/impostors and forest batches. `true` takes the defaults, `false` (the default)
// none; an object the options (and enabled). Limits: views in [2, 32], resolution a power
// of two in [16, 512], views * resolution (the atlas's side) at most kMaxImpostorAtlas.
inline constexpr int kMaxImpostorAtlas = 4096;
// An impostor's atlases come with their mips down to this many pixels a view.
inline constexpr int kImpostorMipMin = 16;
struct Impostor {
    bool enabled = false;
    int views = 8;
    int resolution = 128;
    int atlas() const { return views * resolution; }
};

// "lod": one level of detail after the base mesh (POST /v1/meshes; docs/spec.md). A
// level re-meshes the tree at `voxel_size` (> the base's) and/or simplifies (from the base,
// or from its own re-mesh) to `ratio` of the triangles or within `error` (world units) of
// the surface, with meshoptimizer (server/mesh/simplify.hpp). 0 = not set; at least one is.
struct LodLevel {
    double ratio = 0;       // (0, 1)
    double error = 0;       // > 0, in the caller's units
    double voxel_size = 0;  // > mesh.voxel_size
};
constexpr size_t kMaxLodLevels = 8;
// "lod": "auto": the chain picked from the tree's size once its base mesh is made (engine
// make_lods): ratio levels of the base, each about a quarter of the triangles of the one
// before (ratio 4^-k), while the level would keep at least kAutoLodMinTriangles, at most
// kMaxLodLevels; leaves thinned to every 4^k-th (docs/spec.md "lod").
constexpr size_t kAutoLodMinTriangles = 250;
constexpr double kAutoLodStep = 4;

// "compression": the codec of a glb answer (docs/spec.md). Draco (KHR_draco_mesh_compression)
// is the default; meshopt (EXT_meshopt_compression + KHR_mesh_quantization) decodes several
// times faster in a browser. A drc is always Draco.
enum class Compression { draco, meshopt };
const char* compression_name(Compression c);

// Top-level "format": the answer's file type (the HTTP layer picks the route's own or one
// Accept takes when absent).
enum class OutputFormat { glb, drc, vdb, png };
const char* output_format_name(OutputFormat f);

struct TreeSpec {
    std::vector<Internode> internodes;  // in request order
    std::optional<SpeciesRef> species;  // set when the request named a species
    Model model;
    Mesh mesh;
    Draco draco;
    Volume volume;
    Flow flow;
    std::vector<LodLevel> lod;          // "lod": the chain after the base mesh, fine to coarse
    bool lod_auto = false;              // "lod": "auto" (lod is then empty; see kAutoLodStep)
    bool wants_lod() const { return lod_auto || !lod.empty(); }
    Preview preview;                    // "preview"
    Bark bark;                          // "bark"
    Material material;                  // "material"
    bool thumbnail = false;             // "thumbnail": a mesh answer also links the preview
    Impostor impostor;                  // "impostor"

    std::optional<OutputFormat> format;  // top-level "format" if given; the HTTP layer reads it
    Compression compression = Compression::draco;  // "compression"; meshopt with "format": "drc" is a 422
    FoliageParams foliage;              // "foliage" (spec/foliage.hpp): leaves of a glb answer
};

// Documented limits; every value here appears in docs/spec.md.
struct Limits {
    size_t max_internodes = 200000;
    double max_coordinate = 1e6;        // |x|, |y|, |z| of every point
    double max_estimated_voxels = 1.0e9;  // narrow-band voxels the surface needs, estimated
    double max_grid_extent_voxels = 1 << 22;  // bounding box edge / voxel_size, per axis
    size_t max_lsystem_work = 0;  // lsystem::Limits::max_work of an expansion; 0: 64 per allowed module
};

// Work shared by the parses of several specs: the trees of one batch (docs/http.md,
// POST /v1/batches). Each L-system expansion, turtle drawing and explicit skeleton is
// charged to it before it runs, in the L-system's work units (Limits::max_work of
// lsystem.hpp: about 2-3 ns each on this machine); past `limit` the parse throws
// Problem 422 limit-exceeded naming the spec's /lsystem (or /skeleton/internodes) and the
// figures. Identical derivations (same axiom, productions, defines, ignore, iterations and
// seed: what neither the turtle nor the model changes) are expanded once; later specs
// that share one pay only for drawing the modules the turtle acts on. `cancelled` (may be
// empty) is polled during expansions: a caller's deadline (throws cambium::Cancelled).
// One budget per batch; not thread-safe.
struct ParseBudget {
    struct Derivation;  // spec.cpp: the turtle's modules of one derivation
    explicit ParseBudget(size_t limit_units, std::string flag = "--max-batch-work", std::function<bool()> cancel = {})
        : limit(limit_units), limit_name(std::move(flag)), cancelled(std::move(cancel)) {}
    size_t limit;
    std::string limit_name;  // how an operator raises it, for the 422's detail
    std::function<bool()> cancelled;
    size_t used = 0;
    std::unordered_map<std::string, std::shared_ptr<const Derivation>> derivations;
    size_t remaining() const { return used >= limit ? 0 : limit - used; }
};
// Units charged per internode of an explicit skeleton, per internode the turtle draws
// (validation, the model's checks and the skeleton hash follow), and per module the
// turtle reads; calibrated on this machine against the L-system's units (4.3 ns each
// there): 3 us per explicit internode, 1.5 us per drawn one (docs/http.md, "Batch limits").
inline constexpr size_t kSkeletonWorkPerInternode = 700;
inline constexpr size_t kDrawnWorkPerInternode = 350;
inline constexpr size_t kTurtleWorkPerModule = 4;

// Parses and validates a spec document. Throws cambium::Problem. A document with
// "species" is first resolved against the preset (resolve_species) and then parsed.
// `budget` (may be null): the batch's shared work (above).
TreeSpec parse(const nlohmann::json& doc, const Limits& limits = {}, ParseBudget* budget = nullptr);
// The document a "species" request stands for: the preset's lsystem (unless the request
// gives a skeleton), model and mesh, with the request's own members merged over them
// (objects member by member, recursively; anything else replaces the preset's value), the
// top-level "seed" moved into lsystem.seed, and "species"/"seed" removed. A request
// model of another type than the preset's replaces the preset's model entirely; a
// cone-blend model without "division" gets the species'. Throws Problem 422 naming
// /species (unknown name, with the known ones) or /seed. Documents without "species" are
// returned unchanged.
nlohmann::json resolve_species(const nlohmann::json& doc);
// Same, from text (malformed JSON -> 400 with the byte offset in detail; nesting deeper
// than kMaxTextDepth -> 422 invalid-request, as parse_document reports it).
TreeSpec parse_text(std::string_view text, const Limits& limits = {});
// The nesting parse_text accepts: far beyond any spec (5 levels), far below what the
// recursive parts of the validator (species merging, nlohmann's copies) can take.
inline constexpr size_t kMaxTextDepth = 64;

// Parses untrusted JSON text into a DOM without recursing on the input. Throws Problem:
// 400 malformed-json (byte offset in detail, pointer ""), 422 invalid-spec for a duplicate
// key or a number literal that overflows a double (pointer of that value), and, when
// max_depth > 0, 422 invalid-request for nesting deeper than max_depth (pointer of the
// container). parse_text() passes kMaxTextDepth; request bodies pass their own bound.
nlohmann::json parse_document(std::string_view text, size_t max_depth = 0);

// Estimated number of voxels in evaluated bricks for this skeleton at this voxel size:
// lateral surface area of all internodes / voxel^2, times 8 (the thickness of a brick).
// Used for the limit check before any allocation; documented in docs/spec.md.
double estimate_voxels(const std::vector<Internode>& internodes, double voxel_size);

// ---- Helpers shared with the skeleton layer (so both apply the same tolerances) ----

// The spec version parse() implements.
inline constexpr int kSpecVersion = 1;

// Field names each JSON object of the document accepts, keyed by the object's pointer
// pattern: "" (top level), "/skeleton", "/skeleton/internodes/*", "/model", "/mesh",
// "/draco". parse() rejects any other key; proto/spec-v1.schema.json lists the same.
struct ObjectFields {
    std::string pointer;
    std::vector<std::string> fields;
};
const std::vector<ObjectFields>& accepted_fields();

// RFC 6901 escaping of one reference token ("~" -> "~0", "/" -> "~1").
std::string escape_pointer_token(std::string_view token);

// Length scale of a skeleton: 1 + the largest |coordinate| of any start or end point.
double coordinate_scale(const std::vector<Internode>& internodes);
// An internode is of zero length when |end - start| <= min_internode_length(scale).
double min_internode_length(double scale);  // 1e-9 * scale
// A child starts on its parent when its start is within this distance of the parent's
// axis segment, and at the parent's end (a continuation) when within it of the end:
// 1e-6 * scale + 1e-3 * parent base_radius.
double attach_tolerance(double scale, double parent_base_radius);

double distance(const Vec3& a, const Vec3& b);
// Parameter in [0, 1] of the point of segment [a, b] closest to p (0 when a == b).
double segment_param(const Vec3& p, const Vec3& a, const Vec3& b);
// Distance from p to segment [a, b].
double segment_distance(const Vec3& p, const Vec3& a, const Vec3& b);

// Axis-aligned bounds of the internodes: start inflated by base_radius, end by tip_radius.
void radius_bounds(const std::vector<Internode>& internodes, Vec3& lo, Vec3& hi);

}  // namespace cambium::spec

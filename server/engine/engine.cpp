#include "engine/engine.hpp"
#include "core/timing.hpp"

#include "core/versions.hpp"

#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <mutex>

#include <draco/core/draco_version.h>
#include <openvdb/version.h>
#include <tbb/parallel_for.h>

#include "bark/bark.hpp"
#include "compute/sparse_field.hpp"
#include "encode/encode.hpp"
#include "mesh/lod_error.hpp"
#include "mesh/mesher.hpp"
#include "mesh/ridges.hpp"
#include "mesh/simplify.hpp"
#include "mesh/surface.hpp"
#include "mesh/twigs.hpp"
#include "mesh/texture_space.hpp"
#include "mesh/wind.hpp"
#include "encode/material.hpp"
#include "material/bark_maps.hpp"
#include "preview/composite.hpp"
#include "preview/impostor.hpp"
#include "preview/trace.hpp"
#include "flow/flow.hpp"
#include "flow/flow_uv.hpp"
#include "volume/volume.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "core/sha256.hpp"
#include "encode/instances.hpp"
#include "foliage/foliage.hpp"
#include "species/species.hpp"

namespace cambium {

namespace {
using clock_type = std::chrono::steady_clock;
}  // namespace

const char* format_name(Format f) {
    switch (f) {
        case Format::glb: return "glb";
        case Format::drc: return "drc";
        case Format::vdb: return "vdb";
        case Format::flow: return "json";
        case Format::png: return "png";
    }
    return "?";
}

namespace {

// The process's first level of material images (cached_material), oldest first.
struct MaterialLevel {
    std::mutex mu;
    std::vector<std::pair<std::string, std::shared_ptr<const encode::MaterialImages>>> entries;
};
MaterialLevel& material_level() {
    static MaterialLevel level;
    return level;
}

}  // namespace

std::shared_ptr<const encode::MaterialImages> cached_material(const std::string& key) {
    MaterialLevel& l = material_level();
    std::lock_guard<std::mutex> lock(l.mu);
    for (const auto& [k, v] : l.entries)
        if (k == key) return v;
    return nullptr;
}

void keep_material(const std::string& key, std::shared_ptr<const encode::MaterialImages> images) {
    if (!images) return;
    MaterialLevel& l = material_level();
    std::lock_guard<std::mutex> lock(l.mu);
    for (auto& [k, v] : l.entries)
        if (k == key) {
            v = std::move(images);
            return;
        }
    if (l.entries.size() >= 64) l.entries.erase(l.entries.begin());
    l.entries.emplace_back(key, std::move(images));
}

namespace {

flow::FlowParams flow_params(const spec::TreeSpec& s, const Skeleton& sk) {
    const spec::Flow& f = s.flow;
    flow::FlowParams p;
    p.axes = model::internode_axes(sk, s.model);  // bent internodes: the beam follows the arc
    p.scale = f.scale;
    p.steps_per_second = f.steps_per_second;
    p.initial_speed = f.initial_speed;
    p.tangential_speed = f.tangential_speed;
    p.max_link = f.max_link;
    p.min_link = f.min_link;
    p.link_k = f.link_k;
    p.link_damping = f.link_damping;
    p.beam_k = f.beam_k;
    p.beam_damping = f.beam_damping;
    p.trail_every = f.trail_every;
    p.max_steps = size_t(f.max_steps);
    p.trails = f.trails;
    p.fallbacks = f.fallbacks;
    return p;
}

// The flow parameters that change the trails, for cache keys (POST /v1/flows and
// "uv": "flow" alike), with the flow kernels' hash and the flow version: the trails
// change with either.
nlohmann::json flow_key(const spec::Flow& f, const std::string& flow_kernels) {
    return {{"scale", f.scale},
            {"steps_per_second", f.steps_per_second},
            {"initial_speed", f.initial_speed},
            {"tangential_speed", f.tangential_speed},
            {"max_link", f.max_link},
            {"min_link", f.min_link},
            {"link_k", f.link_k},
            {"link_damping", f.link_damping},
            {"beam_k", f.beam_k},
            {"beam_damping", f.beam_damping},
            {"trail_every", f.trail_every},
            {"max_steps", f.max_steps},
            {"fallbacks", f.fallbacks},
            {"version", versions::flow},
            {"kernels", flow_kernels}};
}

void put_num(std::string& out, double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.7g", std::isfinite(v) ? v : 0.0);
    out += b;
}

// The POST /v1/flows document (docs/http.md): trails as [x, y, z, u, v, loop] rows with 7
// significant digits (float precision), written directly: a large tree has millions of
// numbers.
std::string flow_document(const flow::FlowResult& fr, const std::string& skeleton_hash, size_t* points) {
    const flow::FlowStats& st = fr.stats;
    nlohmann::json stats = {{"tips_total", st.tips_total},
                            {"tips_reached", st.tips_reached},
                            {"tips_shared", st.tips_shared},
                            {"unreached_tips", st.unreached_tips},
                            {"relinks", st.relinks},
                            {"forced_relinks", st.forced_relinks},
                            {"splits", st.splits},
                            {"merges", st.merges},
                            {"loop_cap_hits", st.loop_cap_hits},
                            {"loops", st.loops},
                            {"loops_stalled", st.loops_stalled},
                            {"lost", st.lost},
                            {"spawned", st.spawned},
                            {"restarts", st.restarts},
                            {"spawn_failed", st.spawn_failed},
                            {"lateral_crossings", st.lateral_crossings},
                            {"crossings_per_m", st.crossings_per_m},
                            {"max_drift", st.max_drift},
                            {"max_drift_distance", st.max_drift_distance},
                            {"particles", st.particles},
                            {"particles_total", st.particles_total},
                            {"steps", st.steps},
                            {"particle_steps", st.particle_steps},
                            {"particle_limit_hit", st.particle_limit_hit},
                            {"step_limit_hit", st.step_limit_hit},
                            {"scale", st.scale},
                            {"u_period", st.u_period},
                            {"seconds", st.seconds}};
    std::string out = "{\"skeleton_hash\":\"" + skeleton_hash + "\",\"stats\":" + stats.dump() + ",\"trails\":[";
    size_t n = 0;
    for (size_t i = 0; i < fr.trails.size(); ++i) {
        const flow::Trail& t = fr.trails[i];
        if (i) out += ',';
        out += "{\"particle\":" + std::to_string(t.particle) + ",\"u0\":";
        put_num(out, t.u0);
        out += std::string(",\"reached_tip\":") + (t.reached_tip ? "true" : "false") + ",\"points\":[";
        for (size_t k = 0; k < t.points.size(); ++k) {
            const flow::TrailPoint& p = t.points[k];
            out += k ? ",[" : "[";
            for (double v : {double(p.x), double(p.y), double(p.z), double(p.u), double(p.v)}) {
                put_num(out, v);
                out += ',';
            }
            out += std::to_string(p.loop) + "]";
        }
        n += t.points.size();
        out += "]}";
    }
    out += "]}";
    if (points) *points = n;
    return out;
}

}  // namespace

namespace {

// The leaves a spec's foliage starts from: its species' own, or the generic broadleaf.
const species::Foliage& species_foliage(const spec::TreeSpec& s) {
    if (s.species)
        if (const species::Species* sp = species::find(s.species->name)) return sp->foliage;
    return spec::generic_foliage();
}

// The foliage parameters and the species data the leaves come from, for the keys of the
// answers that show them (glb, png).
nlohmann::json foliage_key(const spec::TreeSpec& s) {
    return {{"params", spec::foliage_json(s.foliage)},
            {"species", s.species ? s.species->name : std::string()},
            {"presets", std::string(species::sha256())},
            {"version", versions::foliage}};
}

// The codec of a mesh answer: meshopt only for a glb that asks for it (a drc is Draco).
bool use_meshopt(const spec::TreeSpec& s, Format f) {
    return f == Format::glb && s.compression == spec::Compression::meshopt;
}

const char* answer_compression(const spec::TreeSpec& s, Format f) {
    return spec::compression_name(use_meshopt(s, f) ? spec::Compression::meshopt : spec::Compression::draco);
}

// Welds `meshes` (a mesh, or a base and its levels) on the grid the answer's codec encodes
// them on, and returns that grid: after it no decoded triangle is degenerate
// (encode::prepare_draco_grid, or prepare_meshopt_grid with the Draco path's error voxel / 4).
// `voxel`: the spec's, or grid_voxel's finer one for meshes with tubes.
encode::Quantization answer_grid(const std::vector<TriMesh*>& meshes, const spec::TreeSpec& s, Format f,
                                 double voxel) {
    if (use_meshopt(s, f)) return encode::prepare_meshopt_grid(meshes, voxel / 4.0);
    return encode::prepare_draco_grid(meshes, s.draco, voxel);
}

// The voxel an answer's quantization grid is made for (its error is a quarter of it): the
// spec's, or with tubes kGridTubeRadii of the thinnest tube's radius where that is finer,
// so that a tube keeps its section on the grid (error <= r / 8; at the spec's voxel a
// twig of a few millimetres would be welded flat); at most kGridMaxRefine times finer than
// the spec's (4 bits; prepare_grid still refines where a triangle would collapse). On the
// paper birch preset this costs 5 % of its bytes against r / 2 (measured: 51.8 KB against
// 49.3 KB at r / 4 and 46.2 KB at r / 2, where 44 triangles of the thinnest tubes collapse).
constexpr double kGridTubeRadii = 0.5, kGridMaxRefine = 16.0;
double grid_voxel(double voxel, double thinnest_tube) {
    if (!(thinnest_tube > 0)) return voxel;
    return std::min(voxel, std::max(kGridTubeRadii * thinnest_tube, voxel / kGridMaxRefine));
}

// A triangle budget for the wood when the tubes take `tubes` triangles of `budget` (0: none).
size_t wood_budget(size_t budget, size_t tubes) {
    if (budget == 0) return 0;
    return budget > tubes + 4 ? budget - tubes : 4;  // at 4 the surface reports its smallest
}

// "material": {"ridges": r > 0} on a .glb: the bark darkened where the PCM deforms the wood's
// field (mesh/ridges.hpp), at every mesh's own vertices, after welding.
void add_ridges(const compute::Runtime& rt, const spec::TreeSpec& s, const model::FieldProgram& prog, Format f,
                const std::vector<TriMesh*>& meshes) {
    if (f != Format::glb || !(s.material.ridges > 0)) return;
    for (TriMesh* m : meshes) mesh::darken_ridges(rt, prog, s.material.ridges, *m);
}

// "mesh": {"wind": true} on a .glb: the _WIND data of every mesh (mesh/wind.hpp), from the
// whole skeleton, after welding (so it is what is encoded).
void add_wind(const spec::TreeSpec& s, const Skeleton& sk, Format f, const std::vector<TriMesh*>& meshes) {
    if (f != Format::glb || !s.mesh.wind) return;
    const mesh::WindField wind(sk);
    for (TriMesh* m : meshes) wind.apply(*m);
}

// Texture coordinates on an answer's meshes (mesh/texture_space.hpp), after welding on the
// grid (whose link condition needs the closed mesh): the u seams split, the grid's uv box
// widened to the copies' u + 1, and with the bark material (a normal map) the tangents.
void prepare_texture_space(const spec::TreeSpec& s, Format f, const std::vector<TriMesh*>& meshes,
                           encode::Quantization& q) {
    for (TriMesh* m : meshes) {
        if (m == nullptr || m->texcoords.empty()) continue;
        mesh::split_uv_seams(*m);
        if (q.has_uv)
            for (size_t v = 0; v < m->vertex_count(); ++v) q.uv_hi[0] = std::max(q.uv_hi[0], m->texcoords[2 * v]);
        if (f == Format::glb && s.material.type == spec::MaterialType::bark && !m->normals.empty())
            m->tangents = mesh::uv_tangents(*m);
    }
}

// The bark parameters of a spec at an age: its "bark" type's, else its species', else the
// generic spotted bark's.
bark::BarkParams bark_params_of(const spec::TreeSpec& s, double age) {
    if (s.bark.type)
        return bark::bark_params_for(*s.bark.type == spec::BarkType::ribbon ? bark::BarkType::ribbon : bark::BarkType::spotted, age);
    if (s.species) return bark::bark_params_for(s.species->name, age);
    return bark::bark_params_for(bark::BarkType::spotted, age);
}

// "material": "bark": the maps of the spec's bark at its age and resolution as PNGs, made
// once per process for each MaterialKey and shared by every tree of a species and age (the
// process's first level, cached_material; the asset layer keeps them in the asset cache
// too and seeds this level from it, so that another process or a restart does not make
// them again). *source: "made" or "process".
std::shared_ptr<const encode::MaterialImages> bark_images(const spec::TreeSpec& s, const MaterialKey& key, double* ms,
                                                          std::string* source) {
    if (std::shared_ptr<const encode::MaterialImages> v = cached_material(key.key)) {
        *ms = 0;
        *source = "process";
        return v;
    }
    const auto t0 = clock_type::now();
    const bark::BarkParams bp = bark_params_of(s, s.material.age.value_or(s.bark.age));
    const material::BarkMaps maps = material::make_bark_maps(bp, s.material.resolution);
    auto png = [&](const std::vector<uint8_t>& rgb) {
        preview::Image im(maps.size, maps.size, {0, 0, 0});
        // glTF's texture v runs down the image: image row 0 is the patch's v = 1 edge.
        for (int y = 0; y < maps.size; ++y)
            std::copy_n(rgb.begin() + long(3 * size_t(maps.size - 1 - y) * size_t(maps.size)), 3 * size_t(maps.size),
                        im.rgb.begin() + long(3 * size_t(y) * size_t(maps.size)));
        return preview::encode_png(im);
    };
    auto out = std::make_shared<encode::MaterialImages>();
    out->base_color_png = png(maps.base_color);
    out->normal_png = png(maps.normal);
    out->orm_png = png(maps.orm);
    // scale[0] is filled per tree (add_material); here the patch's period in paper units.
    out->scale = {maps.period, maps.period};
    out->key = key.key;
    out->image_keys = key.image_keys;
    *ms = ms_since(t0);
    *source = "made";
    keep_material(key.key, out);
    return out;
}

// "material": "bark" on a .glb: the bark maps embedded as the wood's material, one tile of
// the patch (its period in the flow's paper units, scale = root base radius / 0.5, as the
// geometric bark's) per tile of texture: u (around, period 1 = u_period of world length)
// gets a whole number of tiles, so the seam of u stays seamless; v (the arc length) gets
// 1 / the tile's world length.
void add_material(const spec::TreeSpec& s, const Skeleton& sk, Format f, RunResult& r) {
    MeshOutput& out = r.mesh();
    const std::optional<MaterialKey> key = material_key(s, f);
    if (!key) return;
    double ms = 0;
    MeshOutput::Material m;
    std::shared_ptr<const encode::MaterialImages> base = bark_images(s, *key, &ms, &m.source);
    encode::MaterialImages im = *base;
    im.key = key->key;
    im.image_keys = key->image_keys;
    const double root_r = sk.size() ? sk.internodes()[sk.root()].base_radius : 0.05;
    const double tile = base->scale[0] * (root_r / 0.5);
    const double u_period = out.uv ? out.uv->period : 2 * 3.14159265358979323846 * root_r;
    im.scale = {std::max(1.0, std::round(u_period / tile)), 1 / tile};
    r.bytes = encode::add_bark_material(r.bytes, im);
    for (LodResult& l : out.lods) l.bytes = encode::add_bark_material(l.bytes, im);
    m.resolution = s.material.resolution;
    m.image_bytes = im.base_color_png.size() + im.normal_png.size() + im.orm_png.size();
    m.scale = im.scale;
    m.ms = ms;
    m.key = key->key;
    m.image_keys = key->image_keys;
    m.images = std::move(base);
    out.material = std::move(m);
    r.times.encode_ms += ms;
}

// The bytes of one mesh on the grid answer_grid gave.
// With the bark material the texture coordinates get kMaterialTexcoordBits (at least): over
// a tree's height (v, up to ~10 m) 12 bits step 2.5 mm, a dozen texels of a 512 map of
// a 9 cm tile; 16 bits step 0.15 mm, under one (white oak seed 3: +22 KB, 3.6%).
constexpr int kMaterialTexcoordBits = 16;
std::vector<uint8_t> encode_answer(const TriMesh& m, const spec::TreeSpec& s, Format f, const encode::Quantization& q) {
    spec::Draco d = s.draco;
    if (f == Format::glb && s.material.type == spec::MaterialType::bark)
        d.texcoord_bits = std::max(d.texcoord_bits, kMaterialTexcoordBits);
    if (use_meshopt(s, f)) return encode::encode_glb_meshopt(m, q, d.texcoord_bits);
    return f == Format::glb ? encode::encode_glb(m, d, q) : encode::encode_drc(m, d, q);
}

}  // namespace

std::optional<MaterialKey> material_key(const spec::TreeSpec& s, Format f) {
    if (f != Format::glb || s.material.type != spec::MaterialType::bark) return std::nullopt;
    using nlohmann::json;
    const double age = s.material.age.value_or(s.bark.age);
    const bark::BarkParams p = bark_params_of(s, age);
    auto rgb = [](const bark::Rgb& c) { return json::array({c.r, c.g, c.b}); };
    // Every parameter make_bark_maps reads (bark_maps.hpp), not the geometric bark's limits.
    const json bark = {{"type", p.type == bark::BarkType::ribbon ? "ribbon" : "spotted"},
                       {"seed", p.seed},
                       {"sample_spacing", p.sample_spacing},
                       {"density", p.density},
                       {"spot_size", p.spot_size},
                       {"spot_height", p.spot_height},
                       {"spot_elongation", p.spot_elongation},
                       {"spot_raise", p.spot_raise},
                       {"spot_cover", p.spot_cover},
                       {"raise_fraction", p.raise_fraction},
                       {"ribbon_width", p.ribbon_width},
                       {"ribbon_height", p.ribbon_height},
                       {"ribbon_segments", p.ribbon_segments},
                       {"ribbon_segment", p.ribbon_segment},
                       {"max_twist_deg", p.max_twist_deg},
                       {"layers", p.layers},
                       {"background", rgb(p.background)},
                       {"feature", rgb(p.feature)},
                       {"jitter", p.jitter}};
    MaterialKey k;
    k.resolution = s.material.resolution;
    k.text = json{{"material", "bark-maps"},
                  {"version", versions::material},
                  {"bark", bark},
                  {"age", age},
                  {"resolution", s.material.resolution}}
                 .dump();
    k.key = sha256_hex(k.text.data(), k.text.size());
    for (size_t i = 0; i < kMaterialMaps.size(); ++i) {
        const std::string t = k.text + "\n" + kMaterialMaps[i];
        k.image_keys[i] = sha256_hex(t.data(), t.size());
    }
    return k;
}

Engine::Engine(std::shared_ptr<compute::Runtime> rt, spec::Limits limits) : rt_(std::move(rt)), limits_(limits) {
    common_version_ = std::string("kernels=") + rt_->kernel_hash() + " draco=" + draco::kDracoVersion +
                      " openvdb=" + openvdb::getLibraryVersionString();
    engine_version_ = common_version_ + " device=" + rt_->device_name() + " (" + rt_->describe() + ")";
}

FieldSamples Engine::sample_field(const spec::TreeSpec& spec, const std::vector<std::array<double, 3>>& points,
                                  std::string* skeleton_hash) {
    const Skeleton sk = Skeleton::from_spec(spec);
    const model::FieldProgram prog = model::build(sk, spec.model);
    if (skeleton_hash) *skeleton_hash = sk.hash();
    return evaluate_points(prog, points);
}

RequestKey Engine::rekey(const RequestKey& k) const {
    RequestKey out = k;
    out.material = k.request_material + "\n" + engine_version_;
    out.key = sha256_hex(out.material.data(), out.material.size());
    return out;
}

RequestKey Engine::key_for(const spec::TreeSpec& s, Format format) const {
    return key_of(Skeleton::from_spec(s), s, format);
}

RequestKey Engine::key_for(const spec::TreeSpec& s, Format format, double* leaves) const {
    const Skeleton sk = Skeleton::from_spec(s);
    if (leaves)
        *leaves = format == Format::glb && s.foliage.enabled
                      ? foliage::estimate_count(sk, species_foliage(s), s.foliage)
                      : 0.0;
    return key_of(sk, s, format);
}

// The key material is canonical JSON (nlohmann's objects keep their keys sorted; doubles
// are written with the digits that round-trip) of every resolved parameter the result
// depends on and the versions (core/versions.hpp) of the layers that make it; then a line
// of the engine's version (kernels, libraries, device).
RequestKey Engine::key_of(const Skeleton& sk, const spec::TreeSpec& s, Format format) const {
    using nlohmann::json;
    RequestKey k;
    k.skeleton_hash = sk.hash();
    json m = {{"key", versions::key},
              {"skeleton", k.skeleton_hash},
              {"model", model::describe_json(s.model)},
              {"format", format_name(format)}};
    const spec::Preview& pv = s.preview;
    if (format == Format::png) {  // the picture's own options and the render kernels
        m["preview"] = {{"width", pv.width},
                        {"height", pv.height},
                        {"azimuth", pv.azimuth},
                        {"elevation", pv.elevation},
                        {"margin", pv.margin},
                        {"light", pv.light},
                        {"ambient", pv.ambient},
                        {"specular", pv.specular},
                        {"shadows", pv.shadows},
                        {"background", pv.background},
                        {"color", pv.color},
                        {"version", versions::preview},
                        {"kernels", rt_->render_kernel_hash()}};
        if (s.foliage.enabled) m["foliage"] = foliage_key(s);  // the leaves drawn in
    } else if (format == Format::flow) {
        m["flow"] = flow_key(s.flow, rt_->flow_kernel_hash());
        m["trails"] = s.flow.trails;
    } else if (format == Format::vdb) {  // Draco parameters do not touch a volume; its own options do
        m["voxel"] = s.mesh.voxel_size;
        m["volume"] = {{"half_width", s.volume.half_width},
                       {"fog", s.volume.fog},
                       {"uv", s.volume.uv},
                       {"version", versions::volume}};
    } else {
        m["voxel"] = s.mesh.voxel_size;
        m["surface"] = {{"max_error", s.mesh.max_error},
                        {"max_triangles", s.mesh.max_triangles},
                        {"version", versions::surface}};
        m["draco"] = {{"position_bits", s.draco.position_bits},
                      {"normal_bits", s.draco.normal_bits},
                      {"texcoord_bits", s.draco.texcoord_bits},
                      {"encode_speed", s.draco.encode_speed},
                      {"decode_speed", s.draco.decode_speed}};
        m["compression"] = answer_compression(s, format);
        m["encoder"] = versions::encoder;
        if (s.lod_auto) {
            m["lod"] = {{"auto", {{"step", spec::kAutoLodStep}, {"min_triangles", spec::kAutoLodMinTriangles}}}};
        } else if (!s.lod.empty()) {
            json lod = json::array();
            for (const spec::LodLevel& l : s.lod)
                lod.push_back({{"ratio", l.ratio}, {"error", l.error}, {"voxel_size", l.voxel_size}});
            m["lod"] = lod;
        }
        if (s.lod_auto || !s.lod.empty()) m["lod_version"] = versions::lod;
        if (s.bark.surface != spec::BarkSurface::implicit)
            m["bark"] = {{"surface", spec::bark_surface_name(s.bark.surface)},
                         {"age", s.bark.age},
                         {"density", s.bark.density},
                         {"type", s.bark.type ? spec::bark_type_name(*s.bark.type) : ""},
                         {"max_triangles", s.bark.max_triangles},
                         {"species", s.species ? s.species->name : std::string()},
                         {"version", versions::bark},
                         {"flow", flow_key(s.flow, rt_->flow_kernel_hash())}};
        if (format == Format::glb && s.foliage.enabled) m["foliage"] = foliage_key(s);  // a .drc is the wood alone
        if (format == Format::glb && s.mesh.wind) m["wind"] = versions::wind;
        if (format == Format::glb && s.material.type == spec::MaterialType::bark)
            m["material"] = {{"type", "bark"},
                             {"resolution", s.material.resolution},
                             {"age", s.material.age.value_or(s.bark.age)},
                             {"bark_type", s.bark.type ? spec::bark_type_name(*s.bark.type) : ""},
                             {"species", s.species ? s.species->name : std::string()},
                             {"presets", std::string(species::sha256())},
                             {"version", versions::material}};
        if (format == Format::glb && s.material.ridges > 0)
            m["ridges"] = {{"strength", s.material.ridges}, {"version", versions::ridges}};
        m["twigs"] = {{"mode", spec::twigs_name(s.mesh.twigs)}};
        if (s.mesh.twigs == spec::Twigs::tubes) m["twigs"]["version"] = versions::twigs;
        if (s.mesh.uv != spec::Uv::blend) {
            m["uv"] = spec::uv_name(s.mesh.uv);
            if (s.mesh.uv == spec::Uv::flow) m["uv_flow"] = flow_key(s.flow, rt_->flow_kernel_hash());
        }
    }
    return finish_key(std::move(k), m.dump());
}

RequestKey Engine::finish_key(RequestKey k, const std::string& request_material) const {
    k.request_material = request_material;
    k.material = k.request_material + "\n" + engine_version_;
    k.key = sha256_hex(k.material.data(), k.material.size());
    const std::string req = k.request_material + "\n" + common_version_;
    k.request = sha256_hex(req.data(), req.size());
    return k;
}

RequestKey Engine::impostor_key(const spec::TreeSpec& s, const spec::Impostor& o) const {
    using nlohmann::json;
    RequestKey k;
    k.skeleton_hash = Skeleton::from_spec(s).hash();
    json m = {{"key", versions::key},
              {"skeleton", k.skeleton_hash},
              {"model", model::describe_json(s.model)},
              {"format", "impostor"},
              {"impostor",
               {{"views", o.views},
                {"resolution", o.resolution},
                {"color", s.preview.color},
                {"version", versions::impostor},
                {"kernels", rt_->render_kernel_hash()}}}};
    if (s.foliage.enabled) m["foliage"] = foliage_key(s);
    return finish_key(std::move(k), m.dump());
}

// The flow behind "uv": "flow", kept so that re-meshed levels of detail get the same trails.
struct Engine::FlowUv {
    flow::FlowResult result;
    double search = 0, within = 0;
};

// What the field meshes and what is meshed beside it (spec mesh.twigs, mesh/twigs.hpp): with
// "tubes" the internodes thinner than the grid are tubes and the wood is the skeleton
// without them (the field program is the wood's); with "implicit", and for previews,
// volumes and flows, the wood is the whole skeleton.
struct Engine::Wood {
    const Skeleton& skeleton;            // the skeleton the field program was built from
    bool tubes = false;                  // spec mesh.twigs "tubes" on a mesh answer
    mesh::TubeSelection selection;       // at the spec's voxel
    std::vector<model::InternodeAxis> axes;  // of the whole skeleton, with tubes
};

namespace {

// The tubes of `sel` at voxel v (empty without tubes), with their figures; their time is
// added to *ms (reported with the mesh stage, as the bark's). Texture coordinates unless the
// answer has none ("uv": "none", or cone-blend's "blend": append_part drops them anyway
// where there is a wood).
TriMesh twig_tubes(const spec::TreeSpec& s, const Skeleton& sk, const std::vector<model::InternodeAxis>& axes,
                   const mesh::TubeSelection& sel, double v, MeshOutput::Twigs* st, double* ms) {
    if (!sel.any()) return {};
    const auto t0 = clock_type::now();
    mesh::TubeStats ts;
    TriMesh m = mesh::make_tubes(sk, axes, sel, v, &ts, &s.model);
    if (s.mesh.uv == spec::Uv::none || (s.mesh.uv == spec::Uv::blend && s.model.type == spec::ModelType::cone_blend)) m.texcoords.clear();
    if (st) *st = {ts.tubes, ts.internodes, ts.triangles};
    if (ms) *ms += ms_since(t0);
    return m;
}

}  // namespace

// Geometric bark (spec "bark", server/bark): the flow's trails (those of "uv": "flow" when
// the request has them, else a flow of its own with the "flow" parameters), the bark
// parameters of the species (or of the type) at the request's age, then the mesh answered
// is the bark ("bark") or the implicit surface and the bark together ("both", the surface
// coloured with the bark's background colour; bark vertices get uv (0, 0) when the surface
// has texture coordinates). Per-vertex colours go out as COLOR_0 / Draco COLOR.
void Engine::add_bark(const spec::TreeSpec& s, const model::FieldProgram& prog, const Skeleton& sk,
                      const std::string& skeleton_hash, MeshOutput& out, const FlowUv* flow_uv,
                      const CancelCheck& cancelled) const {
    bark::BarkParams bp = bark_params_of(s, s.bark.age);
    if (s.bark.density >= 0) bp.density = s.bark.density;
    bp.max_triangles = s.bark.max_triangles;
    // deterministic per tree: the seed from the skeleton's hash
    uint64_t seed = 0;
    const std::string& h = skeleton_hash;
    for (size_t i = 0; i < 16 && i < h.size(); ++i) seed = seed * 16 + uint64_t(std::isdigit(h[i]) ? h[i] - '0' : h[i] - 'a' + 10);
    bp.seed = seed | 1;
    flow::FlowResult own;
    const flow::FlowResult* fr = flow_uv ? &flow_uv->result : nullptr;
    if (!fr) {
        flow::FlowParams fp = flow_params(s, sk);
        fp.trails = true;
        fp.cancelled = cancelled;
        own = flow::simulate(*rt_, prog, sk, fp);
        out.tips_total = own.stats.tips_total;
        out.tips_reached = own.stats.tips_reached;
        fr = &own;
    } else {
        own = *fr;  // extended below: the texture coordinates keep the flow as it was
    }
    // The flow starts on a ring above the root's base: its trails go down to the base first,
    // so the bark covers the whole trunk.
    if (!sk.internodes().empty()) {
        const Internode& root = sk.internodes()[sk.root()];
        const std::array<double, 3> base = {root.start[0], root.start[1], root.start[2]},
                                    axis = {root.end[0] - root.start[0], root.end[1] - root.start[1],
                                            root.end[2] - root.start[2]};
        bark::extend_to_base(own, prog, base, axis, bp.sample_spacing * (own.stats.scale > 0 ? own.stats.scale : 1.0));
    }
    fr = &own;
    const size_t estimate = bark::estimate_polygons(*fr, bp);
    if (estimate > bp.max_triangles)
        throw Problem(422, "bark-too-large", "Bark too large",
                      "the bark would have about " + std::to_string(estimate) + " triangles, above the limit of " +
                          std::to_string(bp.max_triangles) + " (raise \"max_triangles\", lower \"density\" or coarsen the flow)",
                      "/bark/max_triangles");
    bark::BarkStats bs;
    bark::BarkResult br = bark::make_bark(prog, *fr, bp, &bs);
    br.mesh.colors = std::move(br.rgb);
    out.bark = MeshOutput::Bark{br.mesh.triangle_count(), bs.decorated, bs.coverage,
                                {bp.background.r, bp.background.g, bp.background.b}};
    if (s.bark.surface == spec::BarkSurface::bark) {
        out.geometry = std::move(br.mesh);
    } else {
        TriMesh& m = out.geometry;
        const size_t nv = m.vertex_count();
        m.colors.resize(3 * nv);
        for (size_t v = 0; v < nv; ++v) {
            m.colors[3 * v] = bp.background.r;
            m.colors[3 * v + 1] = bp.background.g;
            m.colors[3 * v + 2] = bp.background.b;
        }
        const uint32_t base = uint32_t(nv);
        m.positions.insert(m.positions.end(), br.mesh.positions.begin(), br.mesh.positions.end());
        if (!m.normals.empty()) m.normals.insert(m.normals.end(), br.mesh.normals.begin(), br.mesh.normals.end());
        if (!m.texcoords.empty()) m.texcoords.resize(2 * m.vertex_count(), 0.0f);
        m.colors.insert(m.colors.end(), br.mesh.colors.begin(), br.mesh.colors.end());
        for (uint32_t i : br.mesh.indices) m.indices.push_back(base + i);
    }
}

std::string lod_key(const std::string& base_key, size_t index) {
    const std::string m = base_key + "/lod/" + std::to_string(index);
    return sha256_hex(m.data(), m.size());
}

// The levels of detail (spec "lod"): each level re-meshed at its voxel size (the level's own
// surface, mesh::make_surface with the base's max_error relative to the voxel) and/or
// simplified (mesh::simplify, from its own re-mesh or from the base; a ratio level after a
// ratio level of the base, and an error level after an error level of the base, from that
// level, the error level measured against the base); a level with more than
// half the triangles of the level before is simplified again from the same source to that
// half, within the level's error (so an error level may stay above half, never above its
// error; the chain ends at a level that cannot get smaller than the one before), then
// the base and every level encoded on one shared quantization grid
// (encode::shared_quantization, bits from the base's voxel size) so that levels and GLB
// chunks never crack.
void Engine::make_lods(const spec::TreeSpec& s, const model::FieldProgram& prog, const Skeleton& sk,
                       const Wood& wood, const RunOptions& opt, RunResult& r, const FlowUv* flow_uv,
                       const Report& report) const {
    MeshOutput& out = r.mesh();
    std::vector<TriMesh> meshes;
    size_t prev = out.geometry.triangle_count();
    double coarsest = s.mesh.voxel_size;  // the coarsest voxel a level was re-meshed at
    double thinnest = wood.selection.min_radius;  // the thinnest tube of any level (grid_voxel)
    // The surface at voxel v, with the base's error relative to the voxel (a uniform base,
    // max_error 0, gets uniform levels). With tubes, the level's own: at a coarser voxel more
    // internodes are thinner than the grid, so its wood is the skeleton without its tubes,
    // its tubes are made for v, and those thinner than a sixteenth of v are left out
    // (mesh::leave_out_thinner). Ratio and error levels simplify the base, tubes and all.
    auto level_surface = [&](double v) {
        throw_if_cancelled(opt.cancelled);
        mesh::TubeSelection sel = wood.tubes ? mesh::select_tubes(sk, v) : mesh::TubeSelection{};
        if (sel.any() && v > s.mesh.voxel_size) mesh::leave_out_thinner(sel, sk, mesh::kLodTubeVoxels * v);
        std::optional<model::FieldProgram> own;
        if (sel.drop != wood.selection.drop && !sel.no_wood) own = model::build(sk.without(sel.drop), s.model);
        const model::FieldProgram& lp = own ? *own : prog;
        const compute::SparseField f = sel.no_wood ? compute::SparseField{} : compute::evaluate(*rt_, lp, v, {});
        mesh::SurfaceOptions lo;
        lo.max_error = s.mesh.max_triangles == 0 ? s.mesh.max_error * v / s.mesh.voxel_size : 0.0;
        lo.blended_texcoords = s.mesh.uv == spec::Uv::blend;
        lo.cancelled = opt.cancelled;
        TriMesh m = f.eval_origins.empty() ? TriMesh{} : mesh::make_surface(*rt_, lp, f, lo);
        if (flow_uv && m.vertex_count() > 0)
            m.texcoords = flow::flow_texcoords(m, flow_uv->result, flow_uv->search, flow_uv->within);
        if (sel.any()) {
            thinnest = thinnest > 0 ? std::min(thinnest, sel.min_radius) : sel.min_radius;
            mesh::append_part(m, twig_tubes(s, sk, wood.axes, sel, v, nullptr, nullptr));
        }
        return m;
    };
    // "auto": ratio levels 4^-k of the base while the tree's drawn triangles (the wood's and,
    // on a glb with foliage, the leaves' estimate: foliage::estimate_count times the leaf
    // meshes' mean triangles) would keep kAutoLodMinTriangles.
    std::vector<spec::LodLevel> levels = s.lod;
    double leaf_triangles = 0;
    if (s.lod_auto && opt.format == Format::glb && s.foliage.enabled) {
        const species::Foliage leaves = foliage::effective(species_foliage(s), s.foliage);
        const std::vector<foliage::LeafMesh> lm = foliage::leaf_meshes(leaves, s.foliage);
        double mean = 0;
        for (const foliage::LeafMesh& m : lm) mean += double(m.mesh.triangle_count()) / double(lm.size());
        leaf_triangles = foliage::estimate_count(sk, species_foliage(s), s.foliage) * mean;
    }
    if (s.lod_auto)
        for (double ratio = 1 / spec::kAutoLodStep;
             levels.size() < spec::kMaxLodLevels &&
             (double(prev) + leaf_triangles) * ratio >= double(spec::kAutoLodMinTriangles);
             ratio /= spec::kAutoLodStep) {
            spec::LodLevel l;
            l.ratio = ratio;
            levels.push_back(l);
        }
    out.lod_levels_requested = levels.size();
    // The base's triangle index, built once: error levels simplified from the base or from
    // the level before are measured against it, and so is every level's lod_error below.
    const auto tb = clock_type::now();
    const std::array<float, 3> base_lo = out.geometry.lo(), base_hi = out.geometry.hi();
    const double cap = std::max({double(base_hi[0] - base_lo[0]), double(base_hi[1] - base_lo[1]),
                                 double(base_hi[2] - base_lo[2]), 1e-3});
    std::optional<mesh::TriangleIndex> base_index;
    if (!levels.empty() && prev > 1) base_index.emplace(out.geometry, cap);
    r.times.measure_ms += ms_since(tb);
    for (size_t i = 0; i < levels.size() && prev > 1; ++i) {
        const spec::LodLevel& L = levels[i];
        report("lod", double(i) / double(levels.size()));
        const auto t0 = clock_type::now();
        LodResult lr;
        lr.level = L;
        lr.key = lod_key(r.key, i + 1);
        TriMesh remeshed;
        const TriMesh* from = &out.geometry;
        if (L.voxel_size > 0) {
            remeshed = level_surface(L.voxel_size);
            coarsest = std::max(coarsest, L.voxel_size);
            from = &remeshed;
        }
        // An "auto" chain whose earlier level had to be re-meshed (coarsest grew: only
        // auto's own re-meshes do that) is past the base's simplification floor.
        const bool past_floor = s.lod_auto && coarsest > s.mesh.voxel_size && !meshes.empty();
        TriMesh m;
        mesh::SimplifyStats st;
        mesh::SimplifyOptions so;  // ratio levels, and halving levels without an error
        so.ratio = L.ratio > 0 ? L.ratio : 1;
        if (L.error > 0 && from == &out.geometry) {
            // As far as the error allows, measured against the base: from the level before
            // when that is an error level of the base's (within a smaller error of the base,
            // so a fraction of the base's triangles to simplify), else, or when that does
            // not get smaller than the level before, from the base itself.
            const double block = mesh::kBlockVoxels * s.mesh.voxel_size;
            double dev = 0;
            bool met = false;
            if (!meshes.empty() && out.lods.back().level.error > 0 && out.lods.back().level.voxel_size == 0 &&
                out.lods.back().level.error < L.error) {
                m = mesh::simplify_within(meshes.back(), out.geometry, *base_index, L.error, block, &dev, &met);
                lr.simplified_from = out.lods.size();  // the level before (1-based)
            }
            if (!met || m.triangle_count() >= prev) {
                m = mesh::simplify_within(out.geometry, out.geometry, *base_index, L.error, block, &dev, &met);
                lr.simplified_from = 0;
                if (!met) m = out.geometry, dev = 0;  // no simplification met the bound
            }
            lr.deviation = dev;
            lr.fell_back = !met;
        } else if (L.error > 0) {  // a re-mesh, as far as the error allows, measured against it
            double dev = 0;
            m = mesh::simplify_within(*from, L.error, mesh::kBlockVoxels * s.mesh.voxel_size, &dev);
            lr.deviation = dev;
            lr.fell_back = m.triangle_count() == from->triangle_count();
        } else if (past_floor) {
            // "auto" past its floor: a level before this one was already re-meshed because
            // the base would not simplify far enough, so simplifying the base again cannot
            // help; the re-mesh below starts from the level before.
            m = meshes.back();
        } else if (L.ratio > 0) {
            // A ratio of the source's triangles; a ratio level of the base after another
            // one simplifies that level (a fraction of the base's triangles to work through)
            // when it is still above the target.
            const size_t target = std::max<size_t>(size_t(std::ceil(so.ratio * double(from->triangle_count()))), 1);
            if (from == &out.geometry && !meshes.empty() && out.lods.back().level.ratio > 0 &&
                out.lods.back().level.voxel_size == 0 && meshes.back().triangle_count() > target) {
                from = &meshes.back();
                lr.simplified_from = out.lods.size();
                so.target_triangles = target;
            }
            m = mesh::simplify(*from, so, &st);
            lr.fell_back = st.fell_back;
        } else {
            m = remeshed;  // kept: the source if the level must be halved below
        }
        // An "auto" level whose simplification stopped far above its target (above 3/4 of
        // its source: the tubes' floor) goes straight to the re-mesh below: a second try at
        // half costs as much (up to kMaxAttempts simplifications) and ends at the same floor.
        const bool at_floor =
            past_floor || (s.lod_auto && double(m.triangle_count()) > 0.75 * double(from->triangle_count()));
        if (m.triangle_count() > prev / 2 && L.error == 0 && !at_floor) {  // at most half the level before
            so.target_triangles = std::max<size_t>(prev / 2, 1);
            TriMesh again = mesh::simplify(*from, so, &st);
            if (again.triangle_count() < m.triangle_count()) {
                m = std::move(again);
                lr.fell_back = st.fell_back;
            }
        }
        // A ratio level the simplifier cannot bring to half the level before (the source is at
        // its topological floor: thin twigs) is the surface re-meshed at twice the voxel, and
        // twice again, up to 64 base voxels, while that is not yet half.
        for (double v = 2 * coarsest; m.triangle_count() > prev / 2 && L.ratio > 0 && L.voxel_size == 0 &&
                                      v <= 64 * s.mesh.voxel_size;
             v *= 2) {
            TriMesh cand = level_surface(v);
            if (cand.triangle_count() > 0 && cand.triangle_count() < m.triangle_count())
                m = std::move(cand), coarsest = v, lr.level.voxel_size = v;
        }
        if (m.triangle_count() >= prev) {
            // Cannot get smaller: the chain ends here, unless an "auto" chain's leaves still
            // thin (add_leaf_levels): the level then keeps the last level's wood.
            if (!(s.lod_auto && leaf_triangles > 0) || meshes.empty()) break;
            m = meshes.back();
            lr.level.voxel_size = out.lods.back().level.voxel_size;
            lr.fell_back = true;
        }
        prev = m.triangle_count();
        lr.vertices = m.vertex_count();
        lr.triangles = m.triangle_count();
        lr.ms = ms_since(t0);
        r.times.lod_ms += lr.ms;  // in the request's total (compute_ms), not in any other stage
        meshes.push_back(std::move(m));
        out.lods.push_back(std::move(lr));
    }

    // Every level's deviation from the base as a viewer sees it (mesh::lod_error: distances
    // bounded by the tree's thickness), before welding and seams: the geometry the
    // simplifier made.
    if (!meshes.empty()) {
        const auto tm = clock_type::now();
        const mesh::SkeletonThickness thickness(sk, 2 * s.mesh.voxel_size);
        const mesh::LodSamples base_samples = mesh::lod_samples(out.geometry, thickness, cap);  // once for every level
        for (size_t i = 0; i < meshes.size(); ++i) {
            const mesh::LodError le = mesh::lod_error(meshes[i], base_samples, *base_index, thickness, cap);
            out.lods[i].from_base = le.deviation;
            out.lods[i].ms += le.ms;
        }
        r.times.measure_ms += ms_since(tm);
    }

    report("encode", 0);
    const auto t0 = clock_type::now();
    std::vector<TriMesh*> all{&out.geometry};
    for (TriMesh& m : meshes) all.push_back(&m);
    encode::Quantization q = answer_grid(all, s, opt.format, grid_voxel(s.mesh.voxel_size, thinnest));
    add_ridges(*rt_, s, prog, opt.format, all);  // before the seams: their copies take the colours
    prepare_texture_space(s, opt.format, all, q);
    add_wind(s, sk, opt.format, all);
    for (size_t i = 0; i < meshes.size(); ++i) {  // welding on the grid may drop triangles
        out.lods[i].vertices = meshes[i].vertex_count();
        out.lods[i].triangles = meshes[i].triangle_count();
    }
    out.quantization_bits = q.bits;
    out.quantization_origin = q.origin;
    out.quantization_range = q.range;
    auto enc = [&](const TriMesh& m) { return encode_answer(m, s, opt.format, q); };
    r.bytes = enc(out.geometry);
    for (size_t i = 0; i < meshes.size(); ++i) {
        const auto t1 = clock_type::now();
        out.lods[i].bytes = enc(meshes[i]);
        out.lods[i].ms += ms_since(t1);
    }
    r.times.encode_ms = ms_since(t0);
}

std::unique_ptr<Engine> Engine::create_default() {
    return std::make_unique<Engine>(compute::Runtime::create(compute::Selector::from_env()));
}

RunResult Engine::run_text(std::string_view text, const RunOptions& opt) const {
    const auto t0 = clock_type::now();
    spec::TreeSpec s = spec::parse_text(text, limits_);
    return run(s, opt, ms_since(t0));
}

// A run: the skeleton and the field program every format starts from, then the
// format's own path (run_preview, run_flow; run_volume and run_mesh after the sparse
// evaluation). Every stage boundary is a cancellation point.
RunResult Engine::run(const spec::TreeSpec& s, const RunOptions& opt, double parse_ms) const {
    RunResult r;
    r.format = opt.format;
    r.times.parse_ms = parse_ms;
    const Report report = [&](const char* stage, double f) {
        throw_if_cancelled(opt.cancelled);
        if (opt.progress) opt.progress(stage, f);
    };

    auto t0 = clock_type::now();
    const Skeleton sk = Skeleton::from_spec(s);
    r.skeleton_hash = sk.hash();
    r.key = key_of(sk, s, opt.format).key;
    r.internodes = sk.size();
    if ((opt.format == Format::glb || opt.format == Format::png) && s.foliage.enabled)  // the leaf count's limit, before any geometry
        foliage::check_count(foliage::estimate_count(sk, species_foliage(s), s.foliage), "/foliage");
    r.times.skeleton_ms = ms_since(t0);
    throw_if_cancelled(opt.cancelled);

    // Meshes with "twigs": "tubes": the field program is the wood's (Engine::Wood).
    const bool tubes = (opt.format == Format::glb || opt.format == Format::drc) && s.mesh.twigs == spec::Twigs::tubes;
    mesh::TubeSelection selection = tubes ? mesh::select_tubes(sk, s.mesh.voxel_size) : mesh::TubeSelection{};
    const std::optional<Skeleton> wood_skeleton = selection.any() && !selection.no_wood
                                                      ? std::optional<Skeleton>(sk.without(selection.drop))
                                                      : std::nullopt;
    const Wood wood{wood_skeleton ? *wood_skeleton : sk, tubes, std::move(selection),
                    tubes ? model::internode_axes(sk, s.model) : std::vector<model::InternodeAxis>{}};

    t0 = clock_type::now();
    const model::FieldProgram prog = wood.selection.no_wood ? model::FieldProgram{} : model::build(wood.skeleton, s.model);
    r.primitives = prog.size();
    r.times.build_ms = ms_since(t0);

    if (opt.format == Format::png) {
        run_preview(s, prog, sk, r, report);
    } else if (opt.format == Format::flow) {
        run_flow(s, prog, sk, opt, r, report);
    } else {
        compute::EvalOptions eo;
        if (opt.progress || opt.cancelled) eo.progress = [&](double f) { report("evaluate", f); };
        const compute::SparseField field =
            wood.selection.no_wood ? compute::SparseField{} : compute::evaluate(*rt_, prog, s.mesh.voxel_size, eo);
        r.times.index_ms = field.stats.index_ms;
        r.times.classify_ms = field.stats.classify_ms;
        r.times.kernel_ms = field.stats.kernel_ms;
        r.eval = {field.stats.candidate_bricks, field.stats.evaluated_bricks, field.stats.inside_bricks,
                  field.stats.prim_evals};
        if (opt.format == Format::vdb) run_volume(s, prog, field, r, report);
        else run_mesh(s, prog, sk, wood, field, opt, r, report);
    }
    report("done", 1);
    return r;
}

namespace {

// The leaves whose blade's middle the wood's field holds inside (where branches cross or
// blend wider than their radii) are dropped.
std::vector<foliage::LeafInstance> outside_the_wood(std::vector<foliage::LeafInstance> placed,
                                                   const species::Foliage& leaves, const model::FieldProgram& prog) {
    const std::vector<std::array<double, 3>> mids = foliage::blade_middles(placed, leaves);
    const FieldSamples f = evaluate_points(prog, mids, false);
    size_t kept = 0;
    for (size_t i = 0; i < placed.size(); ++i)
        if (!f.inside[i]) placed[kept++] = placed[i];
    placed.resize(kept);
    return placed;
}

// The leaves of a glb or png answer (spec "foliage", server/foliage), written once for
// both: placed on the skeleton, those whose blade `wood` holds outside kept, with the leaf
// meshes they refer to (none without leaves) and the figures the answer reports.
struct PlacedFoliage {
    std::vector<foliage::LeafInstance> placed;
    std::vector<foliage::LeafMesh> meshes;
    FoliageOutput output;
};

PlacedFoliage foliage_of(const spec::TreeSpec& s, const Skeleton& sk, const model::FieldProgram& wood) {
    PlacedFoliage f;
    const species::Foliage leaves = foliage::effective(species_foliage(s), s.foliage);
    f.placed = outside_the_wood(foliage::place(sk, leaves, s.foliage), leaves, wood);
    f.output.leaves = f.placed.size();
    if (f.placed.empty()) return f;
    f.meshes = foliage::leaf_meshes(leaves, s.foliage);
    f.output.leaf_meshes = f.meshes.size();
    f.output.triangles = foliage::instanced_triangles(f.placed, f.meshes);
    return f;
}

// Samples per pixel along each axis of the leaves drawn into a preview (composite.hpp):
// leaves a pixel or two across keep their area and soft edges.
constexpr int kPreviewLeafSamples = 2;

}  // namespace

// png: the preview traced on the device, the leaves (spec "foliage") composited into it
// against its depth, then PNG-encoded. With leaves the picture frames the wood's box and
// theirs (leaves reach past the wood by up to a leaf's length).
void Engine::run_preview(const spec::TreeSpec& s, const model::FieldProgram& prog, const Skeleton& sk, RunResult& r,
                         const Report& report) const {
    PreviewOutput out;
    TriMesh leaves;
    double foliage_ms = 0;
    if (s.foliage.enabled) {
        report("foliage", 0);
        const auto tf = clock_type::now();
        const PlacedFoliage f = foliage_of(s, sk, prog);
        out.foliage = f.output;
        if (!f.placed.empty()) leaves = foliage::expand(f.placed, f.meshes);
        foliage_ms = ms_since(tf);
    }
    report("preview", 0);
    preview::TraceView v;
    const spec::Preview& pv = s.preview;
    v.width = pv.width;
    v.height = pv.height;
    v.azimuth_deg = pv.azimuth;
    v.elevation_deg = pv.elevation;
    v.margin = pv.margin;
    for (int k = 0; k < 3; ++k) v.light[size_t(k)] = float(pv.light[size_t(k)]);
    v.ambient = float(pv.ambient);
    v.specular = float(pv.specular);
    v.shadows = pv.shadows;
    v.background = {uint8_t(pv.background[0]), uint8_t(pv.background[1]), uint8_t(pv.background[2])};
    v.base = {uint8_t(pv.color[0]), uint8_t(pv.color[1]), uint8_t(pv.color[2])};
    if (leaves.triangle_count() > 0) {
        std::array<double, 3> lo, hi;
        const bool wood = preview::trace_box(prog, lo, hi);
        const std::array<float, 3> llo = leaves.lo(), lhi = leaves.hi();
        v.use_frame = true;
        for (size_t k = 0; k < 3; ++k) {
            v.frame_lo[k] = wood ? std::min(float(lo[k]), llo[k]) : llo[k];
            v.frame_hi[k] = wood ? std::max(float(hi[k]), lhi[k]) : lhi[k];
        }
    }
    preview::TraceStats ts;
    std::vector<float> depth;
    preview::Image im = preview::trace(*rt_, prog, v, &ts, leaves.triangle_count() ? &depth : nullptr);
    r.times.index_ms = ts.index_ms;
    r.times.kernel_ms = ts.kernel_ms;
    size_t leaf_only = 0;  // pixels the leaves show where the ray found no wood
    if (leaves.triangle_count() > 0) {
        preview::CompositeStats cs;
        preview::composite(im, depth, leaves, preview::trace_frame(prog, v), v, kPreviewLeafSamples, &cs);
        leaf_only = cs.over_background;
        foliage_ms += cs.ms;
    }
    const auto t1 = clock_type::now();
    r.bytes = preview::encode_png(im);
    r.times.encode_ms = ms_since(t1) + foliage_ms;
    if (out.foliage) out.foliage->ms = foliage_ms;
    out.width = im.width;
    out.height = im.height;
    out.hit_fraction = ts.rays ? double(ts.hits + leaf_only) / double(ts.rays) : 0;
    r.output = std::move(out);
}

namespace {

// The impostor's quad (docs/impostors.md): one square of side 2 radius about the ball's
// centre, in the service frame's x-z plane facing -y (the view from azimuth 0, elevation
// 0) under the y-up root node as every .glb, texture coordinates over [0, 1]^2 (v down),
// an alpha-masked material; extras.cambium_impostor names the grid and the ball so that a
// viewer can turn it to the camera (client/web/src/impostor.js does) and pick the views.
std::vector<uint8_t> impostor_quad_glb(const preview::Dir& c, double r, const spec::Impostor& o) {
    const float x0 = float(c[0] - r), x1 = float(c[0] + r), y = float(c[1]), z0 = float(c[2] - r), z1 = float(c[2] + r);
    const float pos[12] = {x0, y, z0, x1, y, z0, x1, y, z1, x0, y, z1};
    const float nrm[12] = {0, -1, 0, 0, -1, 0, 0, -1, 0, 0, -1, 0};
    const float uv[8] = {0, 1, 1, 1, 1, 0, 0, 0};
    const uint16_t idx[6] = {0, 1, 2, 0, 2, 3};
    std::vector<uint8_t> bin;
    auto put = [&](const void* p, size_t n) {
        const size_t at = bin.size();
        bin.insert(bin.end(), static_cast<const uint8_t*>(p), static_cast<const uint8_t*>(p) + n);
        while (bin.size() % 4) bin.push_back(0);
        return at;
    };
    const size_t op = put(pos, sizeof pos), on = put(nrm, sizeof nrm), ou = put(uv, sizeof uv), oi = put(idx, sizeof idx);
    using nlohmann::json;
    const json views = json::array({{{"buffer", 0}, {"byteOffset", op}, {"byteLength", sizeof pos}, {"target", 34962}},
                                    {{"buffer", 0}, {"byteOffset", on}, {"byteLength", sizeof nrm}, {"target", 34962}},
                                    {{"buffer", 0}, {"byteOffset", ou}, {"byteLength", sizeof uv}, {"target", 34962}},
                                    {{"buffer", 0}, {"byteOffset", oi}, {"byteLength", sizeof idx}, {"target", 34963}}});
    const json accessors = json::array(
        {{{"bufferView", 0}, {"componentType", 5126}, {"count", 4}, {"type", "VEC3"}, {"min", {x0, y, z0}}, {"max", {x1, y, z1}}},
         {{"bufferView", 1}, {"componentType", 5126}, {"count", 4}, {"type", "VEC3"}},
         {{"bufferView", 2}, {"componentType", 5126}, {"count", 4}, {"type", "VEC2"}},
         {{"bufferView", 3}, {"componentType", 5123}, {"count", 6}, {"type", "SCALAR"}}});
    const json extras = {{"cambium_impostor",
                          {{"views", o.views},
                           {"resolution", o.resolution},
                           {"mapping", "hemi-octahedral"},
                           {"centre", {c[0], c[2], -c[1]}},  // glTF y-up
                           {"radius", r}}}};
    json prim = {{"attributes", {{"POSITION", 0}, {"NORMAL", 1}, {"TEXCOORD_0", 2}}}, {"indices", 3}, {"material", 0}, {"mode", 4}};
    json mesh = {{"name", "impostor"}, {"primitives", json::array({prim})}};
    json material = {{"name", "impostor"},
                     {"alphaMode", "MASK"},
                     {"alphaCutoff", 0.5},
                     {"doubleSided", true},
                     {"pbrMetallicRoughness",
                      {{"baseColorFactor", {1.0, 1.0, 1.0, 1.0}}, {"metallicFactor", 0.0}, {"roughnessFactor", 1.0}}}};
    json doc = json::object();
    doc["asset"] = {{"version", "2.0"}, {"generator", "cambium"}};
    doc["scene"] = 0;
    doc["scenes"] = json::array({json{{"nodes", json::array({0})}}});
    doc["nodes"] = encode::y_up_nodes(json{{"name", "impostor"}, {"extras", extras}});
    doc["meshes"] = json::array({mesh});
    doc["materials"] = json::array({material});
    doc["accessors"] = accessors;
    doc["bufferViews"] = views;
    doc["buffers"] = json::array({json{{"byteLength", bin.size()}}});
    return encode::glb_container(doc, bin);
}

}  // namespace

TriMesh Engine::impostor_leaves(const spec::TreeSpec& s) const {
    if (!s.foliage.enabled) return {};
    const Skeleton sk = Skeleton::from_spec(s);
    const model::FieldProgram prog = model::build(sk, s.model);
    const PlacedFoliage f = foliage_of(s, sk, prog);
    return f.placed.empty() ? TriMesh{} : foliage::expand(f.placed, f.meshes);
}

// The octahedral impostor: the skeleton, the wood's field program and its leaves as a
// preview has them, the views traced into the atlases (preview/impostor.hpp), the PNGs and
// the quad.
ImpostorResult Engine::run_impostor(const spec::TreeSpec& s, const spec::Impostor& o, const CancelCheck& cancelled) const {
    if (o.views < 2 || o.views > 32 || o.resolution < 16 || o.resolution > 512 || o.atlas() > spec::kMaxImpostorAtlas)
        throw std::invalid_argument("run_impostor: options outside spec::Impostor's limits");
    ImpostorResult r;
    r.options = o;
    auto t0 = clock_type::now();
    const Skeleton sk = Skeleton::from_spec(s);
    r.skeleton_hash = sk.hash();
    r.key = impostor_key(s, o).key;
    r.internodes = sk.size();
    if (s.foliage.enabled) foliage::check_count(foliage::estimate_count(sk, species_foliage(s), s.foliage), "/foliage");
    r.times.skeleton_ms = ms_since(t0);
    throw_if_cancelled(cancelled);
    t0 = clock_type::now();
    const model::FieldProgram prog = model::build(sk, s.model);
    r.primitives = prog.size();
    r.times.build_ms = ms_since(t0);
    throw_if_cancelled(cancelled);
    t0 = clock_type::now();
    TriMesh leaves;
    if (s.foliage.enabled) {
        const PlacedFoliage f = foliage_of(s, sk, prog);
        r.foliage = f.output;
        if (!f.placed.empty()) leaves = foliage::expand(f.placed, f.meshes);
    }
    double encode_ms = ms_since(t0);
    r.breakdown.leaves_ms = encode_ms;
    preview::Dir centre{0, 0, 0};
    double radius = 1;
    if (!preview::impostor_sphere(prog, leaves, centre, radius)) {  // nothing to draw: a unit ball at the base
        const std::array<double, 3> base = sk.size() ? sk.internodes().front().start : std::array<double, 3>{0, 0, 0};
        centre = base;
    }
    preview::ImpostorParams p;
    p.views = o.views;
    p.resolution = o.resolution;
    p.base = {uint8_t(s.preview.color[0]), uint8_t(s.preview.color[1]), uint8_t(s.preview.color[2])};
    const preview::ImpostorAtlas a = preview::render_impostor(*rt_, prog, leaves, centre, radius, p, cancelled);
    r.times.index_ms = a.trace.index_ms;
    r.times.kernel_ms = a.trace.kernel_ms;
    r.rays = a.trace.rays;
    r.hits = a.trace.hits;
    r.coverage = a.coverage;
    if (r.foliage) r.foliage->ms = a.composite_ms;
    r.breakdown.splat_index_ms = a.splat_index_ms;
    r.breakdown.composite_ms = a.composite_ms;
    r.breakdown.assemble_ms = a.assemble_ms;
    r.breakdown.leaf_splats = a.leaf_splats;
    r.breakdown.leaf_triangles = a.leaf_triangles;
    r.breakdown.rays_traced = a.rays_traced;
    throw_if_cancelled(cancelled);
    t0 = clock_type::now();
    r.atlas = a.size;
    // The mips (cheap), then every PNG of the atlas and its mips encoded at once on the
    // host's threads (deflate is most of the cost; each image is encoded as it would be
    // alone, so the bytes do not depend on the threads).
    std::vector<preview::ImpostorAtlas> mips;
    for (const preview::ImpostorAtlas* m = &a; m->resolution / 2 >= spec::kImpostorMipMin && m->resolution % 2 == 0;
         m = &mips.back())
        mips.push_back(preview::halve_atlas(*m));
    r.breakdown.mips_ms = ms_since(t0);
    throw_if_cancelled(cancelled);
    const auto tp = clock_type::now();
    r.mips.resize(mips.size());
    struct Png {
        int side;
        const std::vector<uint8_t>* rgba;
        std::vector<uint8_t>* out;
    };
    std::vector<Png> jobs = {{a.size, &a.color, &r.color_png}, {a.size, &a.normal_depth, &r.normal_depth_png}};
    for (size_t k = 0; k < mips.size(); ++k) {
        r.mips[k].resolution = mips[k].resolution;
        r.mips[k].atlas = mips[k].size;
        jobs.push_back({mips[k].size, &mips[k].color, &r.mips[k].color_png});
        jobs.push_back({mips[k].size, &mips[k].normal_depth, &r.mips[k].normal_depth_png});
    }
    tbb::parallel_for(size_t(0), jobs.size(), [&](size_t j) {  // an exception reaches the caller
        *jobs[j].out = preview::encode_png_rgba(jobs[j].side, jobs[j].side, *jobs[j].rgba, preview::kImpostorPng);
    });
    r.breakdown.png_ms = ms_since(tp);
    r.quad_glb = impostor_quad_glb(centre, radius, o);
    r.centre = {centre[0], centre[2], -centre[1]};
    r.radius = radius;
    r.times.encode_ms = encode_ms + a.composite_ms + a.assemble_ms + ms_since(t0);
    return r;
}

// flow: the particle flow over the field program, its trails as JSON; no grid.
void Engine::run_flow(const spec::TreeSpec& s, const model::FieldProgram& prog, const Skeleton& sk,
                      const RunOptions& opt, RunResult& r, const Report& report) const {
    report("flow", 0);
    flow::FlowParams fp = flow_params(s, sk);
    fp.cancelled = opt.cancelled;
    const flow::FlowResult fr = flow::simulate(*rt_, prog, sk, fp);
    r.times.kernel_ms = fr.stats.kernel_seconds * 1e3;
    r.times.grid_ms = fr.stats.seconds * 1e3 - r.times.kernel_ms;  // host part of the flow
    FlowOutput out;
    out.tips_total = fr.stats.tips_total;
    out.tips_reached = fr.stats.tips_reached;
    const auto t1 = clock_type::now();
    const std::string doc = flow_document(fr, r.skeleton_hash, &out.trail_points);
    r.bytes.assign(doc.begin(), doc.end());
    r.times.encode_ms = ms_since(t1);
    r.output = out;
}

// vdb: the level set (and the extra grids asked for) written as .vdb; no meshing.
void Engine::run_volume(const spec::TreeSpec& s, const model::FieldProgram& prog, const compute::SparseField& field,
                        RunResult& r, const Report& report) const {
    report("volume", 0);
    volume::Options vo;
    vo.half_width = s.volume.half_width;
    vo.fog = s.volume.fog;
    vo.uv = s.volume.uv;
    volume::Stats vs;
    const volume::Metadata meta = {{"cambium:skeleton_hash", r.skeleton_hash},
                                   {"cambium:model", model::describe(s.model)},
                                   {"cambium:units", "the spec's units (z up); voxel size " + std::to_string(s.mesh.voxel_size)},
                                   {"cambium:key", r.key}};
    r.bytes = volume::make_vdb(*rt_, prog, field, vo, meta, &vs);
    r.times.grid_ms = vs.level_set_ms;
    r.times.normals_ms = vs.extras_ms;
    r.times.encode_ms = vs.write_ms;
    r.output = VolumeOutput{vs.active_voxels, vs.grids};
    r.lo = {float(vs.lo[0]), float(vs.lo[1]), float(vs.lo[2])};
    r.hi = {float(vs.hi[0]), float(vs.hi[1]), float(vs.hi[2])};
}

// glb, drc: the surface within the request's error or budget, its texture coordinates
// (uv "flow"), geometric bark, then the levels of detail or the encoding of the one mesh.
void Engine::run_mesh(const spec::TreeSpec& s, const model::FieldProgram& prog, const Skeleton& sk, const Wood& wood,
                      const compute::SparseField& field, const RunOptions& opt, RunResult& r,
                      const Report& report) const {
    report("mesh", 0);
    r.output = MeshOutput{};
    MeshOutput& out = r.mesh();
    // Twigs thinner than the grid: tubes beside the wood's surface (appended below); a
    // triangle budget counts theirs.
    const TriMesh tubes = twig_tubes(s, sk, wood.axes, wood.selection, s.mesh.voxel_size, &out.twigs, &r.times.normals_ms);
    mesh::SurfaceOptions so;
    so.max_error = s.mesh.max_error;
    so.max_triangles = wood_budget(s.mesh.max_triangles, out.twigs.triangles);
    so.blended_texcoords = s.mesh.uv == spec::Uv::blend;
    so.cancelled = opt.cancelled;
    mesh::SurfaceStats ss;
    ss.mesh_voxel = s.mesh.voxel_size;
    try {
        // The tubes alone over the budget: refused whatever the wood (a small wood can vanish
        // at the coarse grid a 4-triangle budget asks for, and the answer would be the tubes).
        if (so.max_triangles && out.twigs.triangles > s.mesh.max_triangles) throw mesh::BudgetTooSmall(so.max_triangles, 0);
        if (!wood.selection.no_wood) out.geometry = mesh::make_surface(*rt_, prog, field, so, &ss);
    } catch (const mesh::BudgetTooSmall& e) {
        throw Problem(422, "budget-too-small", "Triangle budget too small",
                      "max_triangles " + std::to_string(s.mesh.max_triangles) +
                          " is below the smallest closed surface Cambium made for this tree: " +
                          std::to_string(e.smallest + out.twigs.triangles) + " triangles" +
                          (out.twigs.triangles ? " (" + std::to_string(out.twigs.triangles) + " of them its twigs' tubes)" : ""),
                      "/mesh/max_triangles");
    }
    out.deviation = ss.deviation;
    out.error_met = ss.error_met;
    out.mesh_voxel = ss.mesh_voxel;
    out.max_error = s.mesh.max_triangles ? 0 : s.mesh.max_error;
    out.max_triangles = s.mesh.max_triangles;
    r.times.contour_ms = ss.contour_ms;
    r.times.normals_ms = ss.normals_ms;
    r.times.project_ms = ss.project_ms;
    r.times.simplify_ms = ss.simplify_ms;
    r.times.measure_ms = ss.measure_ms;
    std::unique_ptr<FlowUv> flow_uv;  // kept for the levels of detail
    if (s.mesh.uv == spec::Uv::flow && out.geometry.vertex_count() > 0) {
        report("flow", 0);
        const auto tf = clock_type::now();
        flow_uv = flow_texcoords_of(s, prog, wood.skeleton, opt.cancelled, out);
        r.times.normals_ms += ms_since(tf);  // reported with the mesh stage
    }
    if (s.bark.surface != spec::BarkSurface::implicit && !wood.selection.no_wood) {
        report("bark", 0);
        const auto tb = clock_type::now();
        add_bark(s, prog, wood.skeleton, r.skeleton_hash, out, flow_uv.get(), opt.cancelled);
        r.times.normals_ms += ms_since(tb);  // reported with the mesh stage
    }
    mesh::append_part(out.geometry, tubes, out.bark ? out.bark->background : std::array<uint8_t, 3>{});
    r.lo = out.geometry.lo();
    r.hi = out.geometry.hi();
    if (s.wants_lod()) {
        make_lods(s, prog, sk, wood, opt, r, flow_uv.get(), report);
    } else {
        report("encode", 0);
        const auto t0 = clock_type::now();
        encode::Quantization grid =
            answer_grid({&out.geometry}, s, opt.format, grid_voxel(s.mesh.voxel_size, wood.selection.min_radius));
        add_ridges(*rt_, s, prog, opt.format, {&out.geometry});
        prepare_texture_space(s, opt.format, {&out.geometry}, grid);
        add_wind(s, sk, opt.format, {&out.geometry});
        r.bytes = encode_answer(out.geometry, s, opt.format, grid);
        r.times.encode_ms = ms_since(t0);
    }
    add_material(s, sk, opt.format, r);
    if (opt.format == Format::glb && s.foliage.enabled) {
        report("foliage", 0);
        // A blade must clear the twigs too: with tubes, the wood's program leaves them out,
        // so the leaves are checked against the whole skeleton's.
        if (wood.selection.any()) add_foliage(s, sk, model::build(sk, s.model), r);
        else add_foliage(s, sk, prog, r);
    }
}


namespace {

// The sampled two-way distance between a leaf mesh and its simplified copy (mesh_samples
// of each against the other), at scale 1.
double leaf_shape_error(const TriMesh& a, const TriMesh& b) {
    if (a.triangle_count() == 0 || b.triangle_count() == 0) return 0;
    const std::array<float, 3> lo = a.lo(), hi = a.hi();
    const double cap = std::max({double(hi[0] - lo[0]), double(hi[1] - lo[1]), double(hi[2] - lo[2]), 1e-6});
    return std::max(mesh::TriangleIndex(a, cap).max_distance(mesh::mesh_samples(b)),
                    mesh::TriangleIndex(b, cap).max_distance(mesh::mesh_samples(a)));
}

// The leaves of levels of detail 1, 2, ...: level i + 1 draws a factor F = 2^(i+1) (an
// explicit chain) or 4^(i+1) ("auto") fewer leaf triangles than the base. The leaf meshes
// are simplified first (meshoptimizer, their outlines free) to ceil(triangles / F), at
// least 2; what that leaves of F is taken by thinning: every `every`-th leaf kept, grown
// by sqrt(every) (every = the rounded remainder, at least 1). Each level's leaf deviation is
// measured (as the wood's, mesh/lod_error.hpp: the widest band in which the level's leaves
// differ from the base's): a simplified leaf's sampled distance from its own shape, times
// the leaf's scale; a kept leaf's growth (its reach from the petiole times sqrt(every) - 1,
// at its scale); a dropped leaf's gap to the nearest kept one's blade middle, at most the
// leaf's own size (twice its reach).
template <class WithLeaves>
void add_leaf_levels(const spec::TreeSpec& s, const std::vector<foliage::LeafInstance>& placed,
                     const std::vector<foliage::LeafMesh>& meshes, MeshOutput& out, WithLeaves&& with_leaves) {
    const std::vector<std::array<double, 3>> mids =
        foliage::blade_middles(placed, foliage::effective(species_foliage(s), s.foliage));
    std::vector<double> reach(meshes.size(), 0.0);  // the farthest a leaf mesh reaches from its petiole's base
    for (size_t m = 0; m < meshes.size(); ++m)
        for (size_t v = 0; v < meshes[m].mesh.vertex_count(); ++v) {
            const float* p = &meshes[m].mesh.positions[3 * v];
            reach[m] = std::max(reach[m], std::sqrt(double(p[0]) * p[0] + double(p[1]) * p[1] + double(p[2]) * p[2]));
        }
    std::vector<double> size(placed.size());
    double base_triangles = 0;
    for (size_t k = 0; k < placed.size(); ++k) {
        size[k] = 2 * double(placed[k].scale) * reach[placed[k].mesh];
        base_triangles += double(meshes[placed[k].mesh].mesh.triangle_count());
    }
    double factor = 1;
    for (size_t i = 0; i < out.lods.size(); ++i) {
        LodResult& l = out.lods[i];
        factor *= s.lod_auto ? spec::kAutoLodStep : 2;
        std::vector<TriMesh> shapes(meshes.size());
        std::vector<double> shape_error(meshes.size(), 0.0);
        for (size_t m = 0; m < meshes.size(); ++m) {
            const TriMesh& leaf = meshes[m].mesh;
            mesh::SimplifyOptions so;
            so.target_triangles = std::max<size_t>(2, size_t(std::ceil(double(leaf.triangle_count()) / factor)));
            so.lock_border = false;
            so.validate = false;
            shapes[m] = so.target_triangles < leaf.triangle_count() ? mesh::simplify(leaf, so) : leaf;
            shape_error[m] = leaf_shape_error(leaf, shapes[m]);
        }
        double simplified = 0;
        for (const foliage::LeafInstance& p : placed) simplified += double(shapes[p.mesh].triangle_count());
        const size_t every =
            base_triangles > 0 ? std::max<size_t>(1, size_t(std::llround(factor * simplified / base_triangles))) : 1;
        l.bytes = with_leaves(l.bytes, every, shapes);
        l.leaf_every = every;
        l.leaves = 0;
        l.leaf_triangles = 0;
        double dev = 0;
        const double grow = std::sqrt(double(every)) - 1;
        for (size_t k = 0; k < placed.size(); k += every) {
            const foliage::LeafInstance& p = placed[k];
            ++l.leaves;
            l.leaf_triangles += shapes[p.mesh].triangle_count();
            const double scale = double(p.scale) * (1 + grow);
            dev = std::max({dev, scale * shape_error[p.mesh], double(p.scale) * reach[p.mesh] * grow});
        }
        l.leaf_deviation = std::max(dev, foliage::thinning_gap(mids, every, size));
    }
}

}  // namespace

// Foliage on a .glb: the leaves (foliage_of) added as one EXT_mesh_gpu_instancing node per
// leaf mesh. A level of detail n keeps every 2^n-th leaf, scaled by sqrt(2^n) so the crown
// keeps its leaf area.
void Engine::add_foliage(const spec::TreeSpec& s, const Skeleton& sk, const model::FieldProgram& field,
                         RunResult& r) const {
    const auto t0 = clock_type::now();
    const PlacedFoliage f = foliage_of(s, sk, field);
    const std::vector<foliage::LeafInstance>& placed = f.placed;
    const std::vector<foliage::LeafMesh>& meshes = f.meshes;
    MeshOutput& out = r.mesh();
    out.foliage = f.output;
    if (placed.empty()) {
        out.foliage->ms = ms_since(t0);
        return;
    }
    std::optional<mesh::WindField> wind;  // "mesh": {"wind": true}: at each petiole's base
    if (s.mesh.wind) wind.emplace(sk);
    // The leaves at one level: every `every`-th leaf, scaled by sqrt(every) so the crown keeps
    // its leaf area, drawn with `shapes` (the leaf meshes of that level).
    auto with_leaves = [&](const std::vector<uint8_t>& glb, size_t every, const std::vector<TriMesh>& shapes) {
        std::vector<encode::InstancedMesh> inst(meshes.size());
        for (size_t m = 0; m < meshes.size(); ++m) inst[m].name = "foliage/" + meshes[m].name, inst[m].mesh = shapes[m];
        const float grow = float(std::sqrt(double(every)));
        for (size_t i = 0; i < placed.size(); i += every) {
            const foliage::LeafInstance& l = placed[i];
            encode::Placement p;
            p.translation = l.position;
            p.rotation = l.rotation;
            p.scale = {l.scale * grow, l.scale * grow, l.scale * grow};
            inst[l.mesh].instances.push_back(p);
            inst[l.mesh].colors.push_back(l.color);
            if (wind) inst[l.mesh].wind.push_back(wind->bytes_at(l.position));
        }
        inst.erase(std::remove_if(inst.begin(), inst.end(), [](const auto& im) { return im.instances.empty(); }),
                   inst.end());
        return inst.empty() ? glb : encode::add_instanced_meshes(glb, inst);
    };
    std::vector<TriMesh> shapes(meshes.size());
    for (size_t m = 0; m < meshes.size(); ++m) shapes[m] = meshes[m].mesh;
    r.bytes = with_leaves(r.bytes, 1, shapes);
    if (!out.lods.empty()) add_leaf_levels(s, placed, meshes, out, with_leaves);
    out.foliage->ms = ms_since(t0);
    r.times.encode_ms += out.foliage->ms;
}

// uv "flow": the particle flow's trails, the mesh's texture coordinates from them and
// their distortion; the flow is returned for the levels of detail.
std::unique_ptr<Engine::FlowUv> Engine::flow_texcoords_of(const spec::TreeSpec& s, const model::FieldProgram& prog,
                                                           const Skeleton& sk, const CancelCheck& cancelled,
                                                           MeshOutput& out) const {
    flow::FlowParams fp = flow_params(s, sk);
    fp.trails = true;
    fp.cancelled = cancelled;
    auto flow_uv = std::make_unique<FlowUv>();
    flow_uv->result = flow::simulate(*rt_, prog, sk, fp);
    const flow::FlowResult& fr = flow_uv->result;
    out.tips_total = fr.stats.tips_total;
    out.tips_reached = fr.stats.tips_reached;
    const double unit = fr.stats.scale;
    flow_uv->search = 2 * fp.max_link * unit;
    flow_uv->within = fp.max_link * unit;
    flow::UvStats us;
    TriMesh& m = out.geometry;
    m.texcoords = flow::flow_texcoords(m, fr, flow_uv->search, flow_uv->within, &us);
    const flow::UvDistortion ud = flow::uv_distortion(m, m.texcoords, fr.stats.u_period);
    MeshOutput::FlowUv uv;
    uv.coverage = us.vertices ? double(us.covered) / double(us.vertices) : 0;
    uv.period = fr.stats.u_period;
    uv.anisotropy_median = ud.anisotropy_median;
    uv.anisotropy_p90 = ud.anisotropy_p90;
    uv.seam_fraction = ud.triangles ? double(ud.seams) / double(ud.triangles) : 0;
    out.uv = uv;
    return flow_uv;
}

}  // namespace cambium

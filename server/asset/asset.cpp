#include "asset/asset.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "core/sha256.hpp"
#include "core/timing.hpp"

namespace cambium::asset {

using nlohmann::json;

namespace {

// A float as the shortest double that reads back as the same float (9 digits), so JSON
// shows 2.08492875 rather than 2.0849287509918213.
double float_json(float v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.9g", double(v));
    return std::strtod(b, nullptr);
}

json bounds_json(const RunResult& r) {
    return {{"min", {float_json(r.lo[0]), float_json(r.lo[1]), float_json(r.lo[2])}},
            {"max", {float_json(r.hi[0]), float_json(r.hi[1]), float_json(r.hi[2])}}};
}

// Levels of detail: every level after the base is put in the store as its own asset;
// returns the base's "lods", "lod_levels_requested" and "quantization" members.
json store_lods(RunResult& r, MeshOutput& m, const spec::TreeSpec& s, cache::Store& store) {
    const std::string ext = format_name(r.format);
    json lods = json::array();
    lods.push_back({{"level", 0},
                    {"key", r.key},
                    {"asset", path(r.key, ext)},
                    {"vertices", m.geometry.vertex_count()},
                    {"triangles", m.geometry.triangle_count()},
                    {"bytes", r.bytes.size()},
                    {"voxel_size", s.mesh.voxel_size},
                    {"deviation_from_base", 0.0}});
    if (m.foliage && m.foliage->leaves > 0) {
        lods[0]["leaves"] = m.foliage->leaves;
        lods[0]["leaf_triangles"] = m.foliage->triangles;
        lods[0]["leaf_deviation"] = 0.0;
    }
    for (size_t i = 0; i < m.lods.size(); ++i) {
        LodResult& l = m.lods[i];
        json level = {{"level", i + 1},
                      {"key", l.key},
                      {"asset", path(l.key, ext)},
                      {"vertices", l.vertices},
                      {"triangles", l.triangles},
                      {"bytes", l.bytes.size()},
                      {"voxel_size", l.level.voxel_size > 0 ? l.level.voxel_size : s.mesh.voxel_size}};
        if (l.level.ratio > 0) level["ratio"] = l.level.ratio;
        if (l.level.error > 0) {
            level["error"] = l.level.error;
            level["deviation"] = l.deviation;
        }
        if (l.from_base >= 0) level["deviation_from_base"] = l.from_base;
        if (l.leaf_deviation >= 0) {
            level["leaves"] = l.leaves;
            level["leaf_every"] = l.leaf_every;
            level["leaf_triangles"] = l.leaf_triangles;
            level["leaf_deviation"] = l.leaf_deviation;
        }
        if (l.fell_back) level["simplified"] = false;
        level["compute_ms"] = round_ms(l.ms);
        cache::Entry e;
        e.meta = {{"key", l.key},
                  {"skeleton_hash", r.skeleton_hash},
                  {"format", ext},
                  {"bytes", l.bytes.size()},
                  {"vertices", l.vertices},
                  {"triangles", l.triangles},
                  {"internodes", r.internodes},
                  {"primitives", r.primitives},
                  {"lod", {{"level", i + 1}, {"base", r.key}}}};
        e.bytes = std::make_shared<const std::vector<uint8_t>>(std::move(l.bytes));
        store.put(l.key, e);
        lods.push_back(std::move(level));
    }
    const double step = m.quantization_bits > 0
                            ? double(m.quantization_range) / double((uint64_t(1) << m.quantization_bits) - 1)
                            : 0.0;
    return {{"lods", lods},
            {"lod_levels_requested", m.lod_levels_requested},
            {"quantization",
             {{"position_bits", m.quantization_bits},
              {"origin", {m.quantization_origin[0], m.quantization_origin[1], m.quantization_origin[2]}},
              {"range", m.quantization_range},
              {"step", step}}}};
}

// The members of a mesh's metadata besides the common ones.
void describe_mesh(RunResult& r, MeshOutput& m, const spec::TreeSpec& s, cache::Store& store, json& meta) {
    meta["vertices"] = m.geometry.vertex_count();
    meta["triangles"] = m.geometry.triangle_count();
    json surf = {{"voxel_size", m.mesh_voxel}};
    if (m.max_triangles > 0) surf["max_triangles"] = m.max_triangles;
    else surf["max_error"] = m.max_error;
    if (m.deviation >= 0) {
        meta["deviation"] = m.deviation;
        surf["error_met"] = m.error_met;
    }
    meta["surface"] = std::move(surf);
    meta["twigs"] = {{"tubes", m.twigs.tubes}, {"triangles", m.twigs.triangles}};
    if (!m.lods.empty() || s.wants_lod()) meta.update(store_lods(r, m, s, store));
    if (m.bark)
        meta["bark"] = {{"surface", spec::bark_surface_name(s.bark.surface)},
                        {"triangles", m.bark->triangles},
                        {"features", m.bark->features},
                        {"coverage", round_ms(m.bark->coverage)}};
    if (m.material) {
        store_material(store, *m.material);
        json images = json::object();
        for (size_t i = 0; i < kMaterialMaps.size(); ++i) images[kMaterialMaps[i]] = path(m.material->image_keys[i], "png");
        meta["material"] = {{"type", "bark"},
                            {"key", m.material->key},
                            {"resolution", m.material->resolution},
                            {"images", images},
                            {"image_bytes", m.material->image_bytes},
                            {"texture_scale", {m.material->scale[0], m.material->scale[1]}},
                            {"source", m.material->source},
                            {"ms", round_ms(m.material->ms)}};
    }
    if (m.foliage)
        meta["foliage"] = {{"leaves", m.foliage->leaves},
                           {"leaf_meshes", m.foliage->leaf_meshes},
                           {"triangles", m.foliage->triangles}};
    if (m.uv)
        meta["uv"] = {{"source", "flow"},
                      {"coverage", round_ms(m.uv->coverage)},
                      {"u_period", m.uv->period},
                      {"anisotropy_median", round_ms(m.uv->anisotropy_median)},
                      {"anisotropy_p90", round_ms(m.uv->anisotropy_p90)},
                      {"seam_triangles", round_ms(m.uv->seam_fraction)},
                      {"tips_total", m.tips_total},
                      {"tips_reached", m.tips_reached}};
}

const std::vector<uint8_t>& map_png(const encode::MaterialImages& im, size_t i) {
    return i == 0 ? im.base_color_png : i == 1 ? im.normal_png : im.orm_png;
}

}  // namespace

std::shared_ptr<const encode::MaterialImages> load_material(cache::Store& store, const MaterialKey& k) {
    auto out = std::make_shared<encode::MaterialImages>();
    std::vector<uint8_t>* const maps[3] = {&out->base_color_png, &out->normal_png, &out->orm_png};
    double period = 0;
    for (size_t i = 0; i < kMaterialMaps.size(); ++i) {
        std::optional<cache::Entry> e = store.get(k.image_keys[i]);
        if (!e || !e->bytes || e->meta.value("format", "") != "png" || e->meta.value("material", "") != k.key ||
            e->meta.value("map", "") != kMaterialMaps[i] || e->meta.value("width", 0) != k.resolution)
            return nullptr;
        const double p = e->meta.value("period", 0.0);
        if (!(p > 0) || (i > 0 && p != period)) return nullptr;
        period = p;
        *maps[i] = *e->bytes;
    }
    out->scale = {period, period};
    out->key = k.key;
    out->image_keys = k.image_keys;
    return out;
}

size_t store_material(cache::Store& store, const MeshOutput::Material& m) {
    if (!m.images) return 0;
    size_t put = 0;
    for (size_t i = 0; i < kMaterialMaps.size(); ++i) {
        const std::string& key = m.image_keys[i];
        if (!cache::Store::valid_key(key)) continue;
        if (m.source != "made" && store.get(key)) continue;  // found elsewhere: still stored?
        const std::vector<uint8_t>& png = map_png(*m.images, i);
        cache::Entry e;
        e.meta = {{"key", key},
                  {"format", "png"},
                  {"bytes", png.size()},
                  {"width", m.resolution},
                  {"height", m.resolution},
                  {"material", m.key},
                  {"map", kMaterialMaps[i]},
                  {"period", m.images->scale[0]}};
        e.bytes = std::make_shared<const std::vector<uint8_t>>(png);
        store.put(key, e);
        ++put;
    }
    return put;
}

std::string path(const std::string& key, std::string_view ext) {
    return "/v1/assets/" + key + "." + std::string(ext);
}

cache::Entry entry_of(RunResult& r, const spec::TreeSpec& s, cache::Store& store) {
    json meta = {{"key", r.key},
                 {"skeleton_hash", r.skeleton_hash},
                 {"format", format_name(r.format)},
                 {"compression", r.format == Format::glb ? spec::compression_name(s.compression) : "draco"},
                 {"bytes", r.bytes.size()},
                 {"vertices", 0},
                 {"triangles", 0},
                 {"internodes", r.internodes},
                 {"primitives", r.primitives},
                 {"active_voxels", 0},
                 {"bounds", bounds_json(r)},
                 {"compute_ms", round_ms(r.times.total_ms())}};
    if (MeshOutput* m = std::get_if<MeshOutput>(&r.output)) {
        describe_mesh(r, *m, s, store, meta);
    } else if (const VolumeOutput* v = std::get_if<VolumeOutput>(&r.output)) {
        meta["active_voxels"] = v->active_voxels;
        json grids = json::array({"surface"});
        if (s.volume.fog) grids.push_back("density");
        if (s.volume.uv) grids.push_back("uv");
        meta["grids"] = grids;
    } else if (const PreviewOutput* p = std::get_if<PreviewOutput>(&r.output)) {
        meta["width"] = p->width;
        meta["height"] = p->height;
        meta["hit_fraction"] = round_ms(p->hit_fraction);
        if (p->foliage)  // as a mesh answer's
            meta["foliage"] = {{"leaves", p->foliage->leaves},
                               {"leaf_meshes", p->foliage->leaf_meshes},
                               {"triangles", p->foliage->triangles}};
    }
    cache::Entry e;
    e.bytes = std::make_shared<const std::vector<uint8_t>>(std::move(r.bytes));
    e.meta = std::move(meta);
    return e;
}

cache::Entry make(const Engine& eng, const spec::TreeSpec& s, Format fmt, const std::string& key, cache::Store& store,
                  StageTimes* times, CancelCheck cancelled) {
    // The material's maps from the asset cache when this process has none: another
    // process (a replica, or this service before a restart) made them.
    bool from_store = false;
    if (const std::optional<MaterialKey> mk = material_key(s, fmt); mk && !cached_material(mk->key))
        if (std::shared_ptr<const encode::MaterialImages> im = load_material(store, *mk)) {
            keep_material(mk->key, std::move(im));
            from_store = true;
        }
    RunOptions ro;
    ro.format = fmt;
    ro.cancelled = std::move(cancelled);
    RunResult r = eng.run(s, ro);
    if (r.key != key) throw std::logic_error("engine key mismatch: key_for gave " + key + ", run gave " + r.key);
    if (times) *times = r.times;
    if (from_store)
        if (MeshOutput* m = std::get_if<MeshOutput>(&r.output); m && m->material && m->material->source == "process")
            m->material->source = "store";
    return entry_of(r, s, store);
}

std::string impostor_part_key(const std::string& key, std::string_view part) {
    const std::string t = key + "\nimpostor " + std::string(part);
    return sha256_hex(t.data(), t.size());
}

cache::Entry make_impostor(const Engine& eng, const spec::TreeSpec& s, const spec::Impostor& o, const std::string& key,
                           cache::Store& store, CancelCheck cancelled) {
    ImpostorResult r = eng.run_impostor(s, o, cancelled);
    if (r.key != key)
        throw std::logic_error("impostor key mismatch: impostor_key gave " + key + ", run_impostor gave " + r.key);
    // The parts: the three of kImpostorParts, then each mip's two atlases ("color@64",
    // "normal_depth@64", ...), every one an asset of its own.
    struct Part {
        std::string name;
        std::vector<uint8_t>* bytes;
        const char* ext;
        int side;  // px, 0 for the quad
    };
    std::vector<Part> all = {{kImpostorParts[0], &r.color_png, "png", r.atlas},
                             {kImpostorParts[1], &r.normal_depth_png, "png", r.atlas},
                             {kImpostorParts[2], &r.quad_glb, "glb", 0}};
    for (ImpostorResult::Mip& m : r.mips) {
        const std::string at = "@" + std::to_string(m.resolution);
        all.push_back({std::string(kImpostorParts[0]) + at, &m.color_png, "png", m.atlas});
        all.push_back({std::string(kImpostorParts[1]) + at, &m.normal_depth_png, "png", m.atlas});
    }
    json parts = json::object(), sizes = json::object(), paths = json::object();
    for (Part& p : all) {
        const std::string pk = impostor_part_key(key, p.name);
        cache::Entry e;
        e.meta = {{"key", pk}, {"format", p.ext}, {"bytes", p.bytes->size()}, {"impostor", {{"base", key}, {"part", p.name}}}};
        if (p.side) {
            e.meta["width"] = p.side;
            e.meta["height"] = p.side;
        }
        e.bytes = std::make_shared<const std::vector<uint8_t>>(std::move(*p.bytes));
        sizes[p.name] = e.bytes->size();
        store.put(pk, e);
        parts[p.name] = pk;
        paths[p.name] = path(pk, p.ext);
    }
    json mips = json::array();
    for (const ImpostorResult::Mip& m : r.mips) {
        const std::string at = "@" + std::to_string(m.resolution);
        mips.push_back({{"resolution", m.resolution},
                        {"atlas", m.atlas},
                        {"color", paths[std::string(kImpostorParts[0]) + at]},
                        {"normal_depth", paths[std::string(kImpostorParts[1]) + at]}});
    }
    json meta = {{"key", key},
                 {"skeleton_hash", r.skeleton_hash},
                 {"format", "json"},
                 {"type", "impostor"},
                 {"views", o.views},
                 {"resolution", o.resolution},
                 {"atlas", r.atlas},
                 {"mapping", "hemi-octahedral"},
                 {"frame", "gltf-y-up"},
                 {"sphere", {{"centre", {r.centre[0], r.centre[1], r.centre[2]}}, {"radius", r.radius}}},
                 {"images", {{"color", paths["color"]}, {"normal_depth", paths["normal_depth"]}}},
                 {"quad", paths["quad"]},
                 {"mips", mips},
                 {"parts", parts},
                 {"part_bytes", sizes},
                 {"coverage", round_ms(r.coverage)},
                 {"internodes", r.internodes},
                 {"primitives", r.primitives},
                 {"compute_ms", round_ms(r.times.total_ms())},
                 {"timings_ms",
                  {{"skeleton", round_ms(r.times.skeleton_ms)},
                   {"build", round_ms(r.times.build_ms)},
                   {"trace", round_ms(r.times.evaluate_ms())},
                   {"encode", round_ms(r.times.encode_ms)}}}};
    if (r.foliage)
        meta["foliage"] = {{"leaves", r.foliage->leaves},
                           {"leaf_meshes", r.foliage->leaf_meshes},
                           {"triangles", r.foliage->triangles}};
    const std::string doc = meta.dump();
    cache::Entry e;
    e.bytes = std::make_shared<const std::vector<uint8_t>>(doc.begin(), doc.end());
    e.meta = std::move(meta);
    return e;
}

bool impostor_cached(cache::Store& store, const json& meta) {
    if (meta.value("type", "") != "impostor") return false;
    auto it = meta.find("parts");
    if (it == meta.end() || !it->is_object()) return false;
    for (const char* p : kImpostorParts)
        if (!it->contains(p)) return false;
    for (const auto& [name, k] : it->items()) {  // the mips' atlases too
        const std::string key = k.is_string() ? k.get<std::string>() : std::string();
        if (!cache::Store::valid_key(key) || !store.get(key)) return false;
    }
    return true;
}

bool levels_cached(cache::Store& store, const json& meta) {
    auto it = meta.find("lods");
    if (it == meta.end()) return true;
    for (const json& l : *it) {
        if (l.value("level", 0) == 0) continue;
        const std::string key = l.value("key", "");
        if (!cache::Store::valid_key(key) || !store.get(key)) return false;
    }
    return true;
}

}  // namespace cambium::asset

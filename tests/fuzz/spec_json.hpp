// The JSON form of a validated spec, for the round-trip invariants of fuzz_spec and
// fuzz_skeleton, and the limits both parse with.
#pragma once
#include <nlohmann/json.hpp>

#include "http/json_body.hpp"  // kMaxDepth (a constant: nothing of cambium_http is linked)
#include "spec/spec.hpp"

namespace cambium::fuzz {

// The nesting bound of request bodies (the HTTP layer's parse_body).
inline constexpr size_t kHttpMaxDepth = http::kMaxDepth;

// The default limits, except the L-system work budget (the default 2.56e8 units take
// 10-20 s under ASan; 2e7 keep one input near a second): work it does not count shows
// up as a timeout all the same.
inline spec::Limits fuzz_limits() {
    spec::Limits l;
    l.max_lsystem_work = 20'000'000;
    return l;
}

// The JSON document of a validated spec, in skeleton form (an L-system's drawn
// internodes, a species' resolved values; the species reference itself is not part of
// it). Members equal to their documented defaults are left out, so that the document is
// accepted again exactly when the spec was valid: parse(spec_json(parse(d))) must give
// back the same spec, i.e. the same spec_json.
inline nlohmann::json spec_json(const spec::TreeSpec& s) {
    using nlohmann::json;
    json d = json::object();
    d["version"] = spec::kSpecVersion;
    if (s.format) d["format"] = spec::output_format_name(*s.format);
    json nodes = json::array();
    for (const auto& n : s.internodes) {
        json j{{"id", n.id},
               {"parent", n.parent ? json(*n.parent) : json(nullptr)},
               {"start", n.start},
               {"end", n.end},
               {"base_radius", n.base_radius},
               {"tip_radius", n.tip_radius}};
        const spec::Organ& o = n.organ;
        if (o.junction) j["junction"] = spec::junction_name(*o.junction);
        if (o.pruned_at >= 0) {
            json p{{"at", o.pruned_at}};
            if (o.pruned_influence > 0) p["influence"] = o.pruned_influence;
            j["pruned"] = p;
        }
        if (o.scar) j["scar"] = {{"length", o.scar_length}, {"influence", o.scar_influence}, {"depth", o.scar_depth}};
        if (o.bend >= 0) j["bend"] = o.bend;
        nodes.push_back(std::move(j));
    }
    d["skeleton"] = {{"internodes", std::move(nodes)}};
    const spec::Model& m = s.model;
    json model{{"type", spec::model_type_name(m.type)}};
    if (m.type == spec::ModelType::blobtree) {
        model["bulge_reduction"] = m.bulge_reduction;
        model["bulge_factor"] = m.bulge_factor;
        model["junction"] = spec::junction_name(m.junction);
        model["pcm_width"] = m.pcm_width;
        model["pcm_bulge"] = m.pcm_bulge;
        model["collar_bulge"] = m.collar_bulge;
        model["bend"] = m.bend;
    } else {
        model["radius_blend"] = spec::radius_blend_name(m.radius_blend);
        model["swelling"] = m.swelling;
        model["swelling_extent"] = m.swelling_extent;
        model["division"] = spec::division_name(m.division);
        model["reaction_wood"] = m.reaction_wood_auto ? json("auto") : json(m.reaction_wood);
    }
    d["model"] = std::move(model);
    json mesh{{"voxel_size", s.mesh.voxel_size}};
    if (s.mesh.uv != spec::Uv::blend) mesh["uv"] = spec::uv_name(s.mesh.uv);  // "blend" is the default, refused when given with cone-blend
    d["mesh"] = std::move(mesh);
    d["draco"] = {{"position_bits", s.draco.position_bits}, {"normal_bits", s.draco.normal_bits},
                  {"texcoord_bits", s.draco.texcoord_bits}, {"encode_speed", s.draco.encode_speed},
                  {"decode_speed", s.draco.decode_speed}};
    d["volume"] = {{"half_width", s.volume.half_width}, {"fog", s.volume.fog}, {"uv", s.volume.uv}};
    const spec::Flow& f = s.flow;
    d["flow"] = {{"scale", f.scale}, {"steps_per_second", f.steps_per_second}, {"initial_speed", f.initial_speed},
                 {"tangential_speed", f.tangential_speed}, {"max_link", f.max_link}, {"min_link", f.min_link},
                 {"link_k", f.link_k}, {"link_damping", f.link_damping}, {"beam_k", f.beam_k},
                 {"beam_damping", f.beam_damping}, {"trail_every", f.trail_every}, {"max_steps", f.max_steps},
                 {"trails", f.trails}};
    if (!s.lod.empty()) {
        json lod = json::array();
        for (const auto& l : s.lod) {
            json j = json::object();
            if (l.ratio > 0) j["ratio"] = l.ratio;
            if (l.error > 0) j["error"] = l.error;
            if (l.voxel_size > 0) j["voxel_size"] = l.voxel_size;
            lod.push_back(std::move(j));
        }
        d["lod"] = std::move(lod);
    }
    const spec::Preview& p = s.preview;
    d["preview"] = {{"width", p.width},
                    {"height", p.height},
                    {"camera", {{"azimuth", p.azimuth}, {"elevation", p.elevation}, {"margin", p.margin}}},
                    {"light", {{"direction", p.light}, {"ambient", p.ambient}, {"specular", p.specular}, {"shadows", p.shadows}}},
                    {"background", p.background},
                    {"color", p.color}};
    json bark{{"surface", spec::bark_surface_name(s.bark.surface)}, {"age", s.bark.age}, {"max_triangles", s.bark.max_triangles}};
    if (s.bark.density >= 0) bark["density"] = s.bark.density;
    if (s.bark.type) bark["type"] = spec::bark_type_name(*s.bark.type);
    d["bark"] = std::move(bark);
    if (s.thumbnail) d["thumbnail"] = true;
    return d;
}

}  // namespace cambium::fuzz

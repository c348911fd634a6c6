// Assets: the cached bytes by key (GET /v1/assets/...) and the routes that make them.
#include <optional>

#include "asset/asset.hpp"
#include "core/timing.hpp"
#include "http/handlers.hpp"
#include "http/json_body.hpp"
#include "http/negotiate.hpp"
#include "http/respond.hpp"

namespace cambium::http {

using nlohmann::json;

namespace {

constexpr const char* kAssetPrefix = "/v1/assets/";

Problem invalid_spec(const std::string& detail, const char* pointer) {
    return Problem(422, "invalid-spec", "Invalid tree spec", detail, pointer);
}

// The spec of a POST body (Problem 400/422 otherwise); the body's memory is released.
std::shared_ptr<spec::TreeSpec> parse_spec(const ServiceState& st, std::string& body) {
    json doc = parse_body(body);
    std::string().swap(body);
    return std::make_shared<spec::TreeSpec>(spec::parse(doc, st.limits));
}

// Routes other than POST /v1/meshes answer no mesh: no levels of detail, no geometric bark.
void refuse_mesh_only(const spec::TreeSpec& s) {
    if (s.bark.surface != spec::BarkSurface::implicit)
        throw invalid_spec("geometric bark is a mesh: \"bark\" with a surface other than \"implicit\" applies to POST /v1/meshes",
                           "/bark/surface");
    if (s.wants_lod()) throw invalid_spec("levels of detail are meshes: \"lod\" applies to POST /v1/meshes", "/lod");
}

// The identity and gzip representations of a cached entry: which one this request gets
// (the gzip copy for a client that takes it), with its ETag and Content-Encoding.
std::shared_ptr<const std::vector<uint8_t>> representation(const Request& req, Response& res, const std::string& key,
                                                           const cache::Entry& e) {
    const bool gzipped = e.gzip && accepts_gzip(req.get_header_value("Accept-Encoding"));
    res.set_header("Vary", "Accept-Encoding");
    res.set_header("ETag", "\"" + key + (gzipped ? "-gzip\"" : "\""));
    if (gzipped) res.set_header("Content-Encoding", "gzip");
    return gzipped ? e.gzip : e.bytes;
}

// What an output request answers: the format, and whether the bytes themselves (else the
// JSON metadata), from the route, the spec's "format" and Accept. nullopt when Accept
// takes neither (res holds the 406); Problem 422 for a spec the route cannot answer.
struct OutputChoice {
    Format fmt = Format::glb;
    bool bytes_out = false;
};

std::optional<OutputChoice> choose_output(OutputKind kind, const spec::TreeSpec& s, const std::string& accept_header,
                                          Response& res) {
    const auto accept = parse_accept(accept_header.empty() ? "*/*" : accept_header);
    const double q_json = quality(accept, kJson);
    auto not_acceptable = [&](const std::string& what) {
        send_problem(res, problem(406, "not-acceptable", "Not acceptable", what), false);
        return std::nullopt;
    };
    if (kind != OutputKind::mesh) {
        refuse_mesh_only(s);
        // One format per route: the route's own type, or JSON.
        const bool preview = kind == OutputKind::preview;
        const spec::OutputFormat own = preview ? spec::OutputFormat::png : spec::OutputFormat::vdb;
        const char* name = spec::output_format_name(own);
        if (s.format && *s.format != own)
            throw invalid_spec(std::string(preview ? "POST /v1/previews" : "POST /v1/volumes") + " answers \"" + name +
                                   "\"; for a " + spec::output_format_name(*s.format) +
                                   (preview ? " use POST /v1/meshes or /v1/volumes" : " mesh use POST /v1/meshes"),
                               "/format");
        const char* type = preview ? kPngType : kDrcType;  // a volume is application/octet-stream
        const double q = quality(accept, type);
        if (std::max(q_json, q) <= 0)
            return not_acceptable(std::string(preview ? "a preview" : "a volume") + " is available as " + kJson + " or " +
                                  type + (preview ? "" : " (vdb)"));
        return OutputChoice{preview ? Format::png : Format::vdb, q > q_json};
    }
    if (s.format == spec::OutputFormat::vdb) throw invalid_spec("a vdb volume comes from POST /v1/volumes", "/format");
    if (s.format == spec::OutputFormat::png) throw invalid_spec("a png preview comes from POST /v1/previews", "/format");
    const double q_glb = quality(accept, kGlbType), q_drc = quality(accept, kDrcType);
    if (s.format) {
        const Format fmt = *s.format == spec::OutputFormat::glb ? Format::glb : Format::drc;  // drc + meshopt: a 422 of spec::parse
        const double q = fmt == Format::glb ? q_glb : q_drc;
        if (std::max(q_json, q) <= 0)
            return not_acceptable(std::string("a ") + format_name(fmt) + " mesh is available as " + kJson + " or " +
                                  (fmt == Format::glb ? kGlbType : kDrcType));
        return OutputChoice{fmt, q > q_json};
    }
    if (std::max({q_json, q_glb, q_drc}) <= 0)
        return not_acceptable(std::string("meshes are available as ") + kJson + ", " + kGlbType + " (glb) or " + kDrcType +
                              " (drc)");
    if (q_glb <= q_json && q_drc <= q_json) return OutputChoice{Format::glb, false};
    const Format fmt = q_glb >= q_drc ? Format::glb : Format::drc;
    if (fmt == Format::drc && s.compression == spec::Compression::meshopt)
        throw invalid_spec("\"meshopt\" compresses a glb; this request accepts only a drc (Draco by definition)",
                           "/compression");
    return OutputChoice{fmt, true};
}

// The cached result of k (made on any device, with every level of detail it lists), or
// the compute's through the gate. nullopt when res holds a 503/504.
struct Produced {
    cache::Entry entry;
    bool hit = false, computed_here = false;
    StageTimes times;
    double wait_ms = 0;
};

std::optional<Produced> lookup_or_compute(ServiceState& st, RequestKey& k, const std::shared_ptr<spec::TreeSpec>& spec,
                                          Format fmt, Response& res) {
    Produced p;
    std::optional<cache::Entry> cached = st.store->get(k.key);
    // Made on another device (batch work runs on all of them): that result is served.
    for (size_t d = 1; !cached && d < st.engines.size(); ++d) {
        RequestKey other = st.engines[d]->rekey(k);
        if ((cached = st.store->get(other.key))) k = std::move(other);
    }
    if (cached && !asset::levels_cached(*st.store, cached->meta)) {
        st.store->erase(k.key);  // a level was evicted: make the whole chain again
        cached.reset();
    }
    if (cached) {
        p.entry = std::move(*cached);
        p.hit = true;
        return p;
    }
    const Clock::time_point tw = Clock::now();
    ComputeGate::OutcomePtr out = st.gate->await_asset(k.key, spec, fmt, res);
    if (!out) return std::nullopt;
    p.wait_ms = ms_since(tw);
    if (out->error) std::rethrow_exception(out->error);
    p.entry = out->entry;
    p.hit = !out->computed;
    p.times = out->times;
    p.computed_here = out->computed;
    return p;
}

// "thumbnail": true on a mesh request: the preview of the same spec (the asset POST
// /v1/previews gives for it, so the two share the cache), made through the gate when
// missing. Returns its asset path, or "" when res holds a 503/504.
std::string thumbnail(ServiceState& st, const std::shared_ptr<spec::TreeSpec>& spec, Response& res) {
    const RequestKey pk = st.engine.load()->key_for(*spec, Format::png);
    if (!st.store->get(pk.key)) {
        ComputeGate::OutcomePtr out = st.gate->await_asset(pk.key, spec, Format::png, res);
        if (!out) return "";
        if (out->error) std::rethrow_exception(out->error);
    }
    return asset::path(pk.key, "png");
}

// The JSON answer of an output request.
void answer_metadata(ServiceState& st, Response& res, const RequestKey& k, OutputKind kind,
                     const std::shared_ptr<spec::TreeSpec>& spec, const Produced& made, const std::string& asset,
                     const json& timings) {
    const json& meta = made.entry.meta;
    json j = {{"key", k.key},
              {"asset", asset},
              {"skeleton_hash", k.skeleton_hash},
              {"format", asset.substr(asset.rfind('.') + 1)},
              {"bytes", made.entry.bytes ? made.entry.bytes->size() : 0}};
    if (kind == OutputKind::volume) {
        j["active_voxels"] = meta.value("active_voxels", 0);
        j["grids"] = meta.value("grids", json::array());
        j["voxel_size"] = spec->mesh.voxel_size;
    } else if (kind == OutputKind::preview) {
        j["width"] = meta.value("width", 0);
        j["height"] = meta.value("height", 0);
        j["hit_fraction"] = meta.value("hit_fraction", 0.0);
        if (meta.contains("foliage")) j["foliage"] = meta["foliage"];
    } else {
        j["compression"] = meta.value("compression", std::string("draco"));
        j["vertices"] = meta.value("vertices", 0);
        j["triangles"] = meta.value("triangles", 0);
        for (const char* m : {"uv", "bark", "material", "twigs", "foliage", "deviation", "surface", "lods",
                              "lod_levels_requested", "quantization"})
            if (meta.contains(m)) j[m] = meta[m];
        if (spec->thumbnail) {
            const std::string thumb = thumbnail(st, spec, res);
            if (thumb.empty()) return;  // res holds the 503/504
            j["thumbnail"] = thumb;
        }
    }
    j.update(json{{"internodes", meta.value("internodes", 0)},
                  {"primitives", meta.value("primitives", 0)},
                  {"bounds", meta.value("bounds", json::object())},
                  {"cache", made.hit ? "hit" : "miss"},
                  {"timings_ms", timings}});
    send_json(res, 200, j);
}

// The bytes of an output request (Accept asked for them), with the metadata in
// X-Cambium-* headers and the gzip copy for a client that takes it.
void answer_bytes(const Request& req, Response& res, const RequestKey& k, Format fmt, const Produced& made) {
    const json& meta = made.entry.meta;
    const json bounds = meta.value("bounds", json::object());
    std::string b;
    for (const char* side : {"min", "max"})
        if (bounds.contains(side))
            for (const auto& v : bounds[side]) b += (b.empty() ? "" : ",") + json(v).dump();
    const std::string ext = format_name(fmt);
    auto bytes = representation(req, res, k.key, made.entry);
    res.set_header("X-Cambium-Key", k.key);
    res.set_header("X-Cambium-Skeleton-Hash", k.skeleton_hash);
    res.set_header("X-Cambium-Format", ext);
    res.set_header("X-Cambium-Bytes", std::to_string(made.entry.bytes ? made.entry.bytes->size() : 0));
    res.set_header("X-Cambium-Vertices", std::to_string(meta.value("vertices", 0)));
    res.set_header("X-Cambium-Triangles", std::to_string(meta.value("triangles", 0)));
    res.set_header("X-Cambium-Internodes", std::to_string(meta.value("internodes", 0)));
    res.set_header("X-Cambium-Bounds", b);
    res.set_header("X-Cambium-Cache", made.hit ? "hit" : "miss");
    if (fmt == Format::glb) res.set_header("X-Cambium-Compression", meta.value("compression", std::string("draco")));
    res.status = 200;
    stream_bytes(res, bytes, asset_type(ext));
}

}  // namespace

void get_asset(ServiceState& st, const Request& req, Response& res) {
    const std::string_view name = std::string_view(req.path).substr(std::char_traits<char>::length(kAssetPrefix));
    const size_t dot = name.rfind('.');
    const std::string key(name.substr(0, dot == std::string_view::npos ? 0 : dot));
    const std::string ext(dot == std::string_view::npos ? std::string_view() : name.substr(dot + 1));
    if ((ext != "glb" && ext != "drc" && ext != "vdb" && ext != "json" && ext != "png") || !cache::Store::valid_key(key)) {
        send_problem(res, not_found("assets are /v1/assets/<64 lowercase hex>.glb or .drc"), false);
        return;
    }
    // Two representations: the bytes ("<key>") and, for clients that accept gzip, the
    // cache's gzip copy ("<key>-gzip"), when it has one (it is smaller).
    const std::string identity_etag = "\"" + key + "\"", gzip_etag = "\"" + key + "-gzip\"";
    res.set_header("Vary", "Accept-Encoding");
    // Conditions are evaluated on an asset that exists (RFC 9110 13.2.1): a key that is
    // not in the cache is 404 whatever If-None-Match says ("*" included).
    std::optional<cache::Entry> e = st.store->get(key);
    if (!e || !e->bytes || e->meta.value("format", std::string()) != ext) {
        send_problem(res, not_found("no asset " + key + "." + ext), false);
        return;
    }
    const bool gzipped = e->gzip && accepts_gzip(req.get_header_value("Accept-Encoding"));
    const std::string etag = gzipped ? gzip_etag : identity_etag;
    // Keys are content addresses: a client holding either ETag holds these bytes ("*"
    // names the representation this request would get).
    if (const std::string inm = req.get_header_value("If-None-Match"); !inm.empty()) {
        const std::string& other = gzipped ? identity_etag : gzip_etag;
        const bool mine = etag_matches(inm, etag), theirs = !mine && etag_matches(inm, other);
        if (mine || theirs) {
            res.status = 304;
            res.set_header("ETag", mine ? etag : other);
            res.set_header("Cache-Control", kImmutable);
            return;
        }
    }
    const std::shared_ptr<const std::vector<uint8_t>> bytes = gzipped ? std::move(e->gzip) : std::move(e->bytes);
    const uint64_t size = bytes->size();
    if (gzipped) res.set_header("Content-Encoding", "gzip");  // ranges count the gzip bytes
    ByteRange r;
    if (const std::string range = req.get_header_value("Range"); !range.empty()) {
        const std::string if_range = req.get_header_value("If-Range");
        if (if_range.empty() || if_range == etag) r = parse_range(range, size);
    }
    if (r.kind == ByteRange::unsatisfiable) {
        send_problem(res, problem(416, "range-not-satisfiable", "Range not satisfiable",
                                  "the asset has " + std::to_string(size) + " bytes"),
                     false);
        res.set_header("Content-Range", "bytes */" + std::to_string(size));
        res.set_header("Accept-Ranges", "bytes");
        return;
    }
    res.set_header("ETag", etag);
    res.set_header("Cache-Control", kImmutable);
    res.set_header("Accept-Ranges", "bytes");
    uint64_t first = 0, len = size;
    res.status = 200;
    if (r.kind == ByteRange::single) {
        first = r.first;
        len = r.last - r.first + 1;
        res.status = 206;
        res.set_header("Content-Range",
                       "bytes " + std::to_string(r.first) + "-" + std::to_string(r.last) + "/" + std::to_string(size));
    }
    stream_bytes(res, bytes, asset_type(ext), first, len);
}

// POST /v1/meshes (a .glb or .drc mesh), /v1/volumes (a .vdb level set), /v1/previews (a
// .png): parse, choose the answer, key, the cache or the gate, then the metadata or the
// bytes. The same flow, key, cache, flights and answer shapes; only the format differs.
void post_output(ServiceState& st, const Request& req, Response& res, std::string& body, OutputKind kind) {
    const Clock::time_point t0 = st.request_start();
    const std::shared_ptr<spec::TreeSpec> spec = parse_spec(st, body);
    const Clock::time_point t_parsed = Clock::now();
    const std::optional<OutputChoice> choice = choose_output(kind, *spec, req.get_header_value("Accept"), res);
    if (!choice) return;
    const Format fmt = choice->fmt;

    const Engine* eng = st.engine_or_503(res);
    if (!eng) return;
    RequestKey k = eng->key_for(*spec, fmt);
    const Clock::time_point t_key = Clock::now();
    std::optional<Produced> made = lookup_or_compute(st, k, spec, fmt, res);
    if (!made) return;  // res holds the 503/504
    st.metrics.count_mesh_result(made->hit);
    const Clock::time_point t_end = Clock::now();

    const std::string asset = asset::path(k.key, format_name(fmt));
    json timings = {{"parse", round_ms(ms_between(t0, t_parsed))},
                    {"key", round_ms(ms_between(t_parsed, t_key))},
                    {"wait", round_ms(made->wait_ms)}};
    if (made->computed_here) {
        const StageTimes& times = made->times;
        timings["skeleton"] = round_ms(times.skeleton_ms);
        timings["build"] = round_ms(times.build_ms);
        timings["evaluate"] = round_ms(times.evaluate_ms());
        timings["mesh"] = round_ms(times.mesh_ms());
        timings["encode"] = round_ms(times.encode_ms);
    }
    timings["total"] = round_ms(ms_between(t0, t_end));
    std::string server_timing;
    for (const auto& [name, v] : timings.items()) {
        if (!server_timing.empty()) server_timing += ", ";
        server_timing += name + ";dur=" + fmt_ms(v.get<double>());
    }
    res.set_header("Server-Timing", server_timing);
    res.set_header("Location", asset);
    if (choice->bytes_out) res.set_header("Content-Location", asset);
    res.set_header("Cache-Control", "no-store");
    if (choice->bytes_out) answer_bytes(req, res, k, fmt, *made);
    else answer_metadata(st, res, k, kind, spec, *made, asset, timings);
}

// POST /v1/flows: the particle flow of a spec (+ "flow" parameters): the JSON document of
// trails and stats (engine Format::flow), computed once per key through the gate and
// cached like any asset (/v1/assets/<key>.json).
void post_flow(ServiceState& st, const Request& req, Response& res, std::string& body) {
    const Clock::time_point t0 = st.request_start();
    const std::shared_ptr<spec::TreeSpec> spec = parse_spec(st, body);
    if (spec->format)
        throw invalid_spec("POST /v1/flows answers JSON; \"format\" is for meshes and volumes", "/format");
    refuse_mesh_only(*spec);
    const auto accept = parse_accept(req.get_header_value("Accept").empty() ? "*/*" : req.get_header_value("Accept"));
    if (quality(accept, kJson) <= 0) {
        send_problem(res, problem(406, "not-acceptable", "Not acceptable", std::string("flows are available as ") + kJson),
                     false);
        return;
    }
    const Engine* eng = st.engine_or_503(res);
    if (!eng) return;
    RequestKey k = eng->key_for(*spec, Format::flow);
    std::optional<Produced> made = lookup_or_compute(st, k, spec, Format::flow, res);
    if (!made) return;
    const std::string asset = asset::path(k.key, "json");
    res.set_header("Location", asset);
    res.set_header("Content-Location", asset);
    res.set_header("Cache-Control", "no-store");
    auto bytes = representation(req, res, k.key, made->entry);  // the gzip copy, as GET /v1/assets serves it
    res.set_header("X-Cambium-Key", k.key);
    res.set_header("X-Cambium-Skeleton-Hash", k.skeleton_hash);
    res.set_header("X-Cambium-Cache", made->hit ? "hit" : "miss");
    std::string timing = "total;dur=" + fmt_ms(ms_since(t0));
    if (made->computed_here)
        timing += ", flow;dur=" + fmt_ms(made->times.grid_ms + made->times.kernel_ms) +
                  ", encode;dur=" + fmt_ms(made->times.encode_ms);
    res.set_header("Server-Timing", timing);
    res.status = 200;
    if (!bytes || bytes->empty()) {
        res.set_content(std::string("{}"), kJson);
        return;
    }
    stream_bytes(res, bytes, kJson);
}

// POST /v1/impostors: the octahedral impostor of a spec (its "impostor" options, the
// defaults when it has none; docs/impostors.md): the metadata document (the asset
// /v1/assets/<key>.json) with the atlases' and the quad's asset paths, made once per key
// through the gate as any asset, a cache hit while the entry and its parts are stored.
void post_impostor(ServiceState& st, const Request& req, Response& res, std::string& body) {
    const Clock::time_point t0 = st.request_start();
    const std::shared_ptr<spec::TreeSpec> spec = parse_spec(st, body);
    if (spec->format)
        throw invalid_spec("POST /v1/impostors answers JSON (with the atlases' and the quad's asset paths); \"format\" is for meshes and volumes",
                           "/format");
    refuse_mesh_only(*spec);
    if (spec->thumbnail) throw invalid_spec("\"thumbnail\" applies to POST /v1/meshes", "/thumbnail");
    const auto accept = parse_accept(req.get_header_value("Accept").empty() ? "*/*" : req.get_header_value("Accept"));
    if (quality(accept, kJson) <= 0) {
        send_problem(res, problem(406, "not-acceptable", "Not acceptable", std::string("impostors are described as ") + kJson),
                     false);
        return;
    }
    const Engine* eng = st.engine_or_503(res);
    if (!eng) return;
    const spec::Impostor opts = spec->impostor;  // the defaults unless the spec gives options
    RequestKey k = eng->impostor_key(*spec, opts);
    Produced made;
    std::optional<cache::Entry> cached = st.store->get(k.key);
    // Made on another device (batch work runs on all of them): that impostor is served.
    for (size_t d = 1; !(cached && asset::impostor_cached(*st.store, cached->meta)) && d < st.engines.size(); ++d) {
        RequestKey other = st.engines[d]->rekey(k);
        std::optional<cache::Entry> there = st.store->get(other.key);
        if (there && asset::impostor_cached(*st.store, there->meta)) {
            cached = std::move(there);
            k = std::move(other);
        }
    }
    if (cached && asset::impostor_cached(*st.store, cached->meta)) {
        made.entry = std::move(*cached);
        made.hit = true;
    } else {
        if (cached) st.store->erase(k.key);  // a part was evicted: make it all again
        const Clock::time_point tw = Clock::now();
        ComputeGate::OutcomePtr out =
            st.gate->await(k.key, st.deadline(), res, [&st, spec, opts, key = k.key](ComputeGate::Outcome& o, const CancelCheck& cancelled) {
                bool hit = false;
                o.entry = st.store->get_or_compute(
                    key,
                    [&] {
                        st.fault.in_compute();
                        return asset::make_impostor(*st.engine.load(), *spec, opts, key, *st.store, cancelled);
                    },
                    &hit);
                o.computed = !hit;
            });
        if (!out) return;  // res holds the 503/504
        if (out->error) std::rethrow_exception(out->error);
        made.entry = out->entry;
        made.hit = !out->computed;
        made.wait_ms = ms_since(tw);
    }
    st.metrics.count_mesh_result(made.hit);
    json j = made.entry.meta;
    j["asset"] = asset::path(k.key, "json");
    j["cache"] = made.hit ? "hit" : "miss";
    j["request_ms"] = {{"wait", round_ms(made.wait_ms)}, {"total", round_ms(ms_since(t0))}};  // timings_ms: the compute's
    res.set_header("Location", j["asset"].get<std::string>());
    res.set_header("Cache-Control", "no-store");
    res.set_header("X-Cambium-Key", k.key);
    res.set_header("X-Cambium-Cache", made.hit ? "hit" : "miss");
    res.set_header("Server-Timing", "total;dur=" + fmt_ms(ms_since(t0)));
    send_json(res, 200, j);
}

}  // namespace cambium::http

// Status and documents: health, readiness, metrics, species presets, the OpenAPI
// document and spec schema, the web viewer.
#include "http/handlers.hpp"
#include "http/json_body.hpp"
#include "http/negotiate.hpp"
#include "http/respond.hpp"
#include "http/web_ui.hpp"
#include "core/timing.hpp"
#include "species/species.hpp"

namespace cambium::http {

namespace embedded {
extern const unsigned char openapi_data[];
extern const unsigned long openapi_size;
extern const char* const openapi_sha256;
extern const unsigned char spec_schema_data[];
extern const unsigned long spec_schema_size;
extern const char* const spec_schema_sha256;
}  // namespace embedded

std::string_view openapi_document() {
    return {reinterpret_cast<const char*>(embedded::openapi_data), size_t(embedded::openapi_size)};
}

using nlohmann::json;

namespace {

// A document that changes only with the build: ETag = its SHA-256, revalidated after 5 min.
void serve_document(const Request& req, Response& res, std::string_view text, const std::string& sha256,
                    const char* type) {
    const std::string etag = "\"" + sha256 + "\"";
    res.set_header("ETag", etag);
    res.set_header("Cache-Control", "public, max-age=300");
    if (const std::string inm = req.get_header_value("If-None-Match"); !inm.empty() && etag_matches(inm, etag)) {
        res.status = 304;
        return;
    }
    res.status = 200;
    res.set_content(std::string(text), type);
}

}  // namespace

void get_healthz(Response& res) {
    res.set_header("Cache-Control", "no-store");
    send_json(res, 200, {{"status", "ok"}});
}

void get_readyz(ServiceState& st, Response& res) {
    const Engine* engine = st.engine.load();
    const std::string write_problem = st.store->write_problem();
    const bool kernels = engine != nullptr, writable = write_problem.empty(), accepting = !st.stopping.load();
    json checks = {{"kernels", kernels}, {"cache_writable", writable}, {"accepting", accepting}};
    // Redis down is degraded service (local caches only), not unreadiness: reported, not failed.
    if (cache::RemoteTier* r = st.store->remote()) checks["shared_cache"] = r->available() ? "up" : "down";
    res.set_header("Cache-Control", "no-store");
    if (kernels && writable && accepting) {
        json devices = json::array();
        for (const auto& e : st.engines) devices.push_back(e->runtime().describe());
        send_json(res, 200,
                  {{"status", "ready"}, {"checks", checks}, {"device", engine->runtime().describe()}, {"devices", devices}});
        return;
    }
    std::string why;
    if (!kernels) why += st.engine_failed ? "the OpenCL engine failed to start; " : "the OpenCL kernels are being built; ";
    if (!writable) why += "the cache folder " + st.store->options().dir + " is not writable (" + write_problem + "); ";
    if (!accepting) why += "the server is shutting down; ";
    json j = problem_json(problem(503, "not-ready", "Not ready", why.substr(0, why.size() - 2)), false);
    j["checks"] = checks;
    res.status = 503;
    res.set_content(dump(j), kProblem);
    res.set_header("Retry-After", "1");
}

void get_metrics(ServiceState& st, const GuardedServer& server, Response& res) {
    Gauges g;
    g.queue_depth = st.pool->queued();
    g.running = st.pool->running();
    g.waiting = st.gate->waiting();
    g.body_bytes = st.body_bytes.load();
    g.ready = st.engine.load() != nullptr && !st.stopping.load();
    g.uptime_s = ms_since(st.started) * 1e-3;
    if (cache::RemoteTier* r = st.store->remote()) {
        g.has_remote = true;
        g.remote = r->stats();
    }
    if (st.engine.load()) {
        g.devices = st.batches->devices();
        g.batches = st.batches->stats();
        if (st.shared) {
            g.has_shared = true;
            g.shared = st.shared->stats();
        }
    }
    g.connections_open = server.open_connections();
    g.connections_rejected = server.rejected_connections();
    static_assert(int(Cutoff::count_) - 1 == std::tuple_size<decltype(g.cutoffs)>::value);
    for (int c = 1; c < int(Cutoff::count_); ++c) g.cutoffs[size_t(c - 1)] = server.cutoffs(Cutoff(c));
    g.supervised = st.opt.supervised;
    g.restarts = {st.opt.restarts_crash, st.opt.restarts_watchdog, st.opt.restarts_heartbeat, st.opt.restarts_exit};
    res.status = 200;
    res.set_header("Cache-Control", "no-store");
    res.set_content(st.metrics.render(st.store->stats(), g), "text/plain; version=0.0.4; charset=utf-8");
}

// GET /v1/species: every preset (proto/species.json as embedded); GET /v1/species/{name}:
// one of them, 404 naming the known ones otherwise. Both change only with the server
// build: ETag = the file's SHA-256 (+ the name).
void get_species(const Request& req, Response& res) {
    const std::string name = req.path.size() > 12 ? req.path.substr(12) : std::string();
    std::string etag = std::string(species::sha256());
    json body;
    if (req.path == "/v1/species") {
        body = species::document();
    } else {
        const species::Species* s = species::find(name);
        if (!s) {
            send_problem(res, problem(404, "unknown-species", "Unknown species",
                                      "no species preset \"" + name.substr(0, 80) + "\"; known: " + species::names()),
                         false);
            return;
        }
        for (const json& e : species::document().at("species"))
            if (e.at("name") == s->name) body = e;
        etag += "-" + s->name;
    }
    serve_document(req, res, body.dump(), etag, kJson);
}

// The embedded proto/openapi.json (GET /openapi.json) and proto/spec-v1.schema.json.
void get_document(const Request& req, Response& res) {
    if (req.path == "/openapi.json")
        serve_document(req, res, openapi_document(), embedded::openapi_sha256, kJson);
    else
        serve_document(req, res,
                       {reinterpret_cast<const char*>(embedded::spec_schema_data), size_t(embedded::spec_schema_size)},
                       embedded::spec_schema_sha256, "application/schema+json");
}

// The web viewer: / is revalidated (it names the current bundle), /ui/ files carry a
// content hash in their path and are immutable.
void get_web_ui(const Request& req, Response& res) {
    if (const std::string_view why = web_ui_not_built(); !why.empty()) {
        send_problem(res, problem(404, "viewer-not-built", "Web viewer not built",
                                  "this cambiumd was built without the web viewer: " + std::string(why)),
                     false);
        return;
    }
    const WebUiFile* f = find_web_ui_file(req.path);
    if (!f) {
        send_problem(res, not_found("no such file of the web viewer"), false);
        return;
    }
    const bool page = req.path == "/";
    const std::string etag = std::string("\"") + f->sha256 + "\"";
    res.set_header("ETag", etag);
    res.set_header("Cache-Control", page ? "no-cache" : kImmutable);
    res.set_header("X-Content-Type-Options", "nosniff");
    res.set_header("Vary", "Accept-Encoding");  // the library gzips text for clients that take it
    if (page) {
        res.set_header("Content-Security-Policy", kWebUiCsp);
        res.set_header("Referrer-Policy", "no-referrer");
    }
    if (const std::string inm = req.get_header_value("If-None-Match"); !inm.empty() && etag_matches(inm, etag)) {
        res.status = 304;
        return;
    }
    res.status = 200;
    res.set_content(f->data, size_t(f->size), f->type);
}

}  // namespace cambium::http

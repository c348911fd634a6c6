#include "http/routes.hpp"

#include "http/web_ui.hpp"

namespace cambium::http {

namespace {
constexpr unsigned kRead = kGet | kHead | kOptions;
constexpr unsigned kCompute = kPost | kOptions;
}  // namespace

const std::vector<RouteRow>& route_table() {
    static const std::vector<RouteRow> rows = {
        {Route::meshes, "/v1/meshes", false, kCompute, {"/v1/meshes"}},
        {Route::volumes, "/v1/volumes", false, kCompute, {"/v1/volumes"}},
        {Route::previews, "/v1/previews", false, kCompute, {"/v1/previews"}},
        {Route::flows, "/v1/flows", false, kCompute, {"/v1/flows"}},
        {Route::impostors, "/v1/impostors", false, kCompute, {"/v1/impostors"}},
        {Route::batches, "/v1/batches", false, kCompute, {"/v1/batches"}},
        {Route::field, "/v1/field", false, kCompute, {"/v1/field"}},
        {Route::skeletons, "/v1/skeletons", false, kCompute, {"/v1/skeletons"}},
        {Route::operations, "/v1/operations", false, kRead, {"/v1/operations"}},
        {Route::operations, "/v1/operations/", true, kRead | kDelete, {"/v1/operations/{id}"}},
        {Route::assets, "/v1/assets/", true, kRead, {"/v1/assets/{key}.{ext}"}},
        {Route::species, "/v1/species", false, kRead, {"/v1/species"}},
        {Route::species, "/v1/species/", true, kRead, {"/v1/species/{name}"}},
        {Route::healthz, "/healthz", false, kRead, {"/healthz"}},
        {Route::readyz, "/readyz", false, kRead, {"/readyz"}},
        {Route::metrics, "/metrics", false, kRead, {"/metrics"}},
        {Route::openapi, "/openapi.json", false, kRead, {"/openapi.json"}},
        {Route::openapi, "/spec-v1.schema.json", false, kRead, {"/spec-v1.schema.json"}},
    };
    return rows;
}

const RouteRow& viewer_route() {
    static const RouteRow viewer = {Route::viewer, "/", false, kRead, {"/", "/ui/{file}"}};
    return viewer;
}

const RouteRow* match_route(std::string_view path) {
    for (const RouteRow& r : route_table())
        if (r.prefix ? path.substr(0, std::string_view(r.path).size()) == r.path : path == r.path) return &r;
    if (is_web_ui_path(path)) return &viewer_route();
    return nullptr;
}

std::string allow_header(unsigned m) {
    std::string out;
    for (auto [bit, name] : {std::pair{kGet, "GET"}, std::pair{kHead, "HEAD"}, std::pair{kPost, "POST"},
                             std::pair{kDelete, "DELETE"}, std::pair{kOptions, "OPTIONS"}})
        if (m & bit) out += (out.empty() ? "" : ", ") + std::string(name);
    return out;
}

const char* route_label(Route r) {
    switch (r) {
        case Route::operations: return "/v1/operations/{id}";
        case Route::openapi: return "documents";
        case Route::viewer: return "viewer";
        case Route::preflight: return "OPTIONS";
        case Route::other:
        case Route::count_: return "other";
        default: break;
    }
    for (const RouteRow& row : route_table())
        if (row.route == r) return row.openapi.front();
    return "other";
}

}  // namespace cambium::http

// The route table: every path the service answers, once, with its metric label, the
// methods it takes and the OpenAPI paths it stands for. Dispatch (Impl::pre_route and the
// POST registrations), the Allow header, the metrics' route label and the test that
// compares routes with proto/openapi.json are all derived from it.
#pragma once
#include <string>
#include <string_view>
#include <vector>

namespace cambium::http {

// Routes as the metrics count them (cambium_http_requests_total{route}).
enum class Route : int {
    meshes, volumes, previews, flows, impostors, batches, operations, assets, field, skeletons, species, healthz, readyz, metrics,
    openapi, viewer, preflight, other, count_
};

enum Method : unsigned { kGet = 1, kHead = 2, kPost = 4, kDelete = 8, kOptions = 16 };

struct RouteRow {
    Route route;
    const char* path;    // an exact path, or a prefix when `prefix`
    bool prefix;
    unsigned methods;    // Method bits; every route also takes OPTIONS (CORS preflight)
    std::vector<const char*> openapi;  // the OpenAPI paths this row answers
};

// The table (routes.cpp), in match order, and the web viewer's row (its paths are
// web_ui.hpp's: "/" and the files under "/ui/").
const std::vector<RouteRow>& route_table();
const RouteRow& viewer_route();
// The row whose path (or prefix) matches; the web viewer's paths (web_ui.hpp) are
// Route::viewer; nullptr for any other path.
const RouteRow* match_route(std::string_view path);
// "POST, OPTIONS", "GET, HEAD, DELETE, OPTIONS", ...: the Allow header of a row.
std::string allow_header(unsigned methods);
// The metric label of a route: "/v1/meshes", "/v1/assets/{key}.{ext}", ..., "other".
const char* route_label(Route r);

}  // namespace cambium::http

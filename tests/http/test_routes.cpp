// The route table against proto/openapi.json: every OpenAPI path is a row of the table
// and every row's paths are in the document, with the same methods (GET routes take
// HEAD, every route takes OPTIONS for CORS); and matching, Allow and labels come from it.
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <set>

#include <nlohmann/json.hpp>

#include "http/routes.hpp"

using namespace cambium::http;
using nlohmann::json;

TEST(Routes, TheTableAndTheOpenApiDocumentListTheSamePathsAndMethods) {
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/proto/openapi.json");
    const json doc = json::parse(f);
    std::map<std::string, unsigned> table;
    std::vector<const RouteRow*> rows;
    for (const RouteRow& r : route_table()) rows.push_back(&r);
    rows.push_back(&viewer_route());
    for (const RouteRow* r : rows)
        for (const char* p : r->openapi) {
            EXPECT_FALSE(table.count(p)) << p << " is in two rows";
            table[p] = r->methods;
        }
    for (const auto& [path, ops] : doc["paths"].items()) {
        ASSERT_TRUE(table.count(path)) << "OpenAPI path " << path << " has no row in the route table";
        unsigned m = kOptions;
        for (const auto& [op, v] : ops.items()) {
            if (op == "get") m |= kGet | kHead;
            else if (op == "post") m |= kPost;
            else if (op == "delete") m |= kDelete;
            else if (op == "put" || op == "patch") ADD_FAILURE() << path << ": " << op << " is not served";
        }
        EXPECT_EQ(allow_header(table[path]), allow_header(m)) << path;
    }
    for (const auto& [path, m] : table) EXPECT_TRUE(doc["paths"].contains(path)) << path << " is not in the OpenAPI document";
}

TEST(Routes, MatchingAllowAndLabels) {
    const struct {
        const char* path;
        Route route;
        const char* allow;
        const char* label;
    } rows[] = {
        {"/v1/meshes", Route::meshes, "POST, OPTIONS", "/v1/meshes"},
        {"/v1/operations", Route::operations, "GET, HEAD, OPTIONS", "/v1/operations/{id}"},
        {"/v1/operations/0123", Route::operations, "GET, HEAD, DELETE, OPTIONS", "/v1/operations/{id}"},
        {"/v1/assets/abc.glb", Route::assets, "GET, HEAD, OPTIONS", "/v1/assets/{key}.{ext}"},
        {"/v1/species/white-oak", Route::species, "GET, HEAD, OPTIONS", "/v1/species"},
        {"/openapi.json", Route::openapi, "GET, HEAD, OPTIONS", "documents"},
        {"/healthz", Route::healthz, "GET, HEAD, OPTIONS", "/healthz"},
        {"/", Route::viewer, "GET, HEAD, OPTIONS", "viewer"},
    };
    for (const auto& r : rows) {
        const RouteRow* m = match_route(r.path);
        ASSERT_NE(m, nullptr) << r.path;
        EXPECT_EQ(m->route, r.route) << r.path;
        EXPECT_EQ(allow_header(m->methods), r.allow) << r.path;
        EXPECT_STREQ(route_label(m->route), r.label) << r.path;
    }
    for (const char* p : {"/v1/meshesx", "/v1/mesh", "/v2/meshes", "/v1/assets", "/healthz/", ""})
        EXPECT_EQ(match_route(p), nullptr) << p;
    EXPECT_STREQ(route_label(Route::other), "other");
    EXPECT_STREQ(route_label(Route::preflight), "OPTIONS");
}

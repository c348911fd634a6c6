#include "http/cors.hpp"

#include <algorithm>

#include "http/respond.hpp"

namespace cambium::http {

namespace {
constexpr const char* kExposeHeaders =
    "ETag, Location, Content-Location, Content-Length, Content-Range, Content-Encoding, Accept-Ranges, Retry-After, Server-Timing, "
    "X-Cambium-Key, X-Cambium-Skeleton-Hash, X-Cambium-Format, X-Cambium-Bytes, X-Cambium-Vertices, "
    "X-Cambium-Triangles, X-Cambium-Internodes, X-Cambium-Bounds, X-Cambium-Cache, X-Cambium-Compression";
constexpr const char* kAllowHeaders = "Content-Type, Accept, If-None-Match, If-Range, Range";
}  // namespace

Cors::Cors(std::vector<std::string> origins) : origins_(std::move(origins)) {
    any_ = std::find(origins_.begin(), origins_.end(), "*") != origins_.end();
}

bool Cors::allowed(const std::string& origin) const {
    if (origin.empty() || origins_.empty()) return false;
    return any_ || std::find(origins_.begin(), origins_.end(), origin) != origins_.end();
}

void Cors::decorate(const httplib::Request& req, httplib::Response& res) const {
    const std::string origin = req.get_header_value("Origin");
    if (!allowed(origin)) return;
    res.set_header("Access-Control-Allow-Origin", any_ ? "*" : origin);
    if (!any_) {
        const std::string vary = res.get_header_value("Vary");
        if (vary.empty()) {
            res.set_header("Vary", "Origin");
        } else if (vary.find("Origin") == std::string::npos) {
            res.headers.erase("Vary");  // set_header adds a header line; one Vary list
            res.set_header("Vary", vary + ", Origin");
        }
    }
    if (req.method != "OPTIONS") res.set_header("Access-Control-Expose-Headers", kExposeHeaders);
}

void Cors::preflight(const httplib::Request& req, httplib::Response& res, const std::string& allow) const {
    if (allow.empty()) {
        send_problem(res, not_found(), false);
        return;
    }
    const std::string origin = req.get_header_value("Origin");
    if (!origin.empty() && req.has_header("Access-Control-Request-Method")) {
        if (!allowed(origin)) {
            send_problem(res, problem(403, "cors-origin-not-allowed", "Origin not allowed",
                                      "origin \"" + origin.substr(0, 200) + "\" is not in the allowed CORS origins"),
                         false);
            return;
        }
        res.status = 204;
        res.set_header("Access-Control-Allow-Methods", allow);
        res.set_header("Access-Control-Allow-Headers", kAllowHeaders);
        res.set_header("Access-Control-Max-Age", "600");
        if (!any_) res.set_header("Vary", "Origin, Access-Control-Request-Method, Access-Control-Request-Headers");
        return;
    }
    res.status = 204;
    res.set_header("Allow", allow);
}

}  // namespace cambium::http

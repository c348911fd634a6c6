// How the HTTP layer writes answers: media types, problem+json (RFC 9457), JSON, cache
// entries streamed without a copy, and responses that close their connection.
//
// Contract: these only fill a httplib::Response; none of them blocks or throws (beyond
// std::bad_alloc).
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "core/problem.hpp"

namespace cambium::http {

inline constexpr const char* kJson = "application/json";
inline constexpr const char* kProblem = "application/problem+json";
inline constexpr const char* kGlbType = "model/gltf-binary";
inline constexpr const char* kDrcType = "application/octet-stream";  // .drc and .vdb
inline constexpr const char* kPngType = "image/png";
inline constexpr const char* kImmutable = "public, max-age=31536000, immutable";

inline Problem problem(int status, std::string type, std::string title, std::string detail, std::string pointer = {}) {
    return Problem(status, std::move(type), std::move(title), std::move(detail), std::move(pointer));
}
Problem not_found(std::string detail = "no such resource");

// JSON text; strings that are not UTF-8 (a parser's last token quoted in a problem) are
// written with U+FFFD instead of making dump() throw.
std::string dump(const nlohmann::json& j);
void send_problem(httplib::Response& res, const Problem& p, bool with_pointer);
void send_json(httplib::Response& res, int status, const nlohmann::json& j);

// Makes the library drop the connection right after this response (cpp-httplib 0.11.4
// keeps it open even with "Connection: close", so the unread body of a refused request
// would be parsed as the next request).
void close_after(httplib::Response& res);

// Streams `bytes` (a cache entry's shared buffer: no copy per request) from `first`,
// `len` of them (UINT64_MAX: to the end); an empty body is an empty content of `type`.
void stream_bytes(httplib::Response& res, std::shared_ptr<const std::vector<uint8_t>> bytes, const char* type,
                  uint64_t first = 0, uint64_t len = UINT64_MAX);

// The media type of an asset's extension (glb, drc, vdb, json, png).
const char* asset_type(const std::string& ext);

// Milliseconds with 3 decimals, as Server-Timing writes them.
std::string fmt_ms(double v);

// Whether the request has a body (chunked, or a Content-Length other than 0), and its
// declared Content-Length (negotiate.hpp's declared_length).
bool has_body(const httplib::Request& req);
uint64_t declared_length(const httplib::Request& req);

}  // namespace cambium::http

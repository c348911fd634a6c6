// Content negotiation and conditional requests as pure functions of header values
// (RFC 9110): the request's media type, Accept, Accept-Encoding, Range and If-None-Match.
// The HTTP layer calls them; tests/http/test_negotiate.cpp checks them on tables of
// header values.
#pragma once
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace cambium::http {

// "application/json", "application/json; charset=utf-8", "application/spec+json".
bool is_json_type(const std::string& content_type);

// Accept (RFC 9110 12.5.1): the q of the most specific range that matches a type.
struct MediaRange {
    std::string type;  // lower case "major/minor", "major/*" or "*/*"
    double q = 1;
};
std::vector<MediaRange> parse_accept(const std::string& header);
double quality(const std::vector<MediaRange>& accept, const std::string& type);

// A single byte range of RFC 9110 14.1.2; several ranges, or a syntax the caller cannot
// mean, are ignored (the whole body is sent, as 14.2 allows).
struct ByteRange {
    enum Kind { none, single, unsatisfiable } kind = none;
    uint64_t first = 0, last = 0;
};
ByteRange parse_range(const std::string& header, uint64_t size);

// If-None-Match (weak comparison, RFC 9110 13.1.2); `etag` with its quotes.
bool etag_matches(const std::string& header, const std::string& etag);

// Accept-Encoding (RFC 9110 12.5.3) takes gzip: "gzip" / "x-gzip" with q > 0, or "*" with
// q > 0 when gzip is not named.
bool accepts_gzip(const std::string& header);

// Content-Length as declared: 0 when absent or not digits (the library refuses those),
// UINT64_MAX when longer than 19 digits.
uint64_t declared_length(const std::string& content_length);

}  // namespace cambium::http

// Request bodies and problem documents as JSON, without cpp-httplib.
//
// Contract: parse_body() reads untrusted text and throws cambium::Problem: 400
// malformed-json (detail with the byte offset, pointer ""), 422 invalid-spec for a
// duplicate key or a number that overflows a double (pointer of that value, as
// spec::parse_text reports them), 422 invalid-request for nesting deeper than
// kMaxDepth (pointer of the container). It never recurses on the input.
#pragma once
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "core/problem.hpp"

namespace cambium::http {

inline constexpr size_t kMaxDepth = 32;

nlohmann::json parse_body(std::string_view text);

// RFC 9457 document of a Problem: type URI, title, status, detail and (when
// with_pointer) the JSON pointer, "" when the fault is the whole document.
nlohmann::json problem_json(const Problem& p, bool with_pointer);

}  // namespace cambium::http

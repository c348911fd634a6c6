#include "http/json_body.hpp"

#include <vector>

#include "spec/spec.hpp"

namespace cambium::http {

using nlohmann::json;

json parse_body(std::string_view text) { return spec::parse_document(text, kMaxDepth); }

json problem_json(const Problem& p, bool with_pointer) {
    json j = {{"type", "https://cambium.dev/problems/" + p.type},
              {"title", p.title},
              {"status", p.status},
              {"detail", p.detail}};
    if (with_pointer) j["pointer"] = p.pointer;
    return j;
}

}  // namespace cambium::http

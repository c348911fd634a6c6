// Fuzz target: the spec parser and validator on the path POST /v1/meshes takes
// (server/http: parse_body = spec::parse_document with http::kMaxDepth, then spec::parse
// with the default Limits; species presets and L-systems resolve inside parse), and, for
// documents nested deeper than that, spec::parse_text (Engine::run_text, the client).
// Findings: crashes, sanitizer reports, uncaught non-Problem exceptions, hangs, memory
// blow-ups, and these invariants:
// * every rejection is a 4xx Problem whose document serializes (fuzz::check_problem);
// * a validated spec round-trips through its JSON form: its spec_json document, dumped
//   and parsed again, is accepted and gives the same spec_json.
#include <cstdint>
#include <string_view>

#include "fuzz_common.hpp"
#include "spec_json.hpp"
#include "spec/spec.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    using namespace cambium;
    if (size > fuzz::kMaxInput) return -1;  // the HTTP layer's 413, before parsing
    const std::string_view text(reinterpret_cast<const char*>(data), size);
    nlohmann::json doc;
    bool too_deep = false;
    try {
        doc = spec::parse_document(text, fuzz::kHttpMaxDepth);
    } catch (const Problem& p) {
        fuzz::check_problem(p);
        too_deep = p.type == "invalid-request";
        if (!too_deep) return 0;
    }
    if (too_deep) {
        // Deeper than the HTTP layer takes: the engine's and the command-line client's
        // path (Engine::run_text -> spec::parse_text, a bound of its own) must cope too.
        fuzz::accepted([&] { (void)spec::parse_text(text, fuzz::fuzz_limits()); });
        return 0;
    }
    spec::TreeSpec s;
    if (!fuzz::accepted([&] { s = spec::parse(doc, fuzz::fuzz_limits()); })) return 0;
    FUZZ_CHECK(!s.internodes.empty(), "a validated spec without internodes");

    const nlohmann::json j1 = fuzz::spec_json(s);
    const std::string t1 = j1.dump();
    spec::TreeSpec s2;
    try {
        s2 = spec::parse(spec::parse_document(t1, fuzz::kHttpMaxDepth), fuzz::fuzz_limits());
    } catch (const Problem& p) {
        FUZZ_CHECK(false, "the JSON form of a valid spec is rejected: %s\n%.2000s", p.what(), t1.c_str());
    }
    const std::string t2 = fuzz::spec_json(s2).dump();
    FUZZ_CHECK(t1 == t2, "spec JSON round trip differs:\n%.2000s\n%.2000s", t1.c_str(), t2.c_str());
    return 0;
}

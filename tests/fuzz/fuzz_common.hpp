// Shared by the fuzz targets: invariant checks that abort (a finding, for libFuzzer and
// for replay.cpp alike) and the checks every cambium::Problem must pass. Header-only and
// free of nlohmann/json, so that the L-system targets compile quickly (spec_json.hpp
// has the JSON form of a spec).
#pragma once
#include <cstdio>
#include <cstdlib>
#include <string>
#include <string_view>

#include "core/problem.hpp"
#include "core/utf8.hpp"

namespace cambium::fuzz {

// The most bytes a target reads: the HTTP layer answers 413 before parsing anything past
// --max-body-bytes (64 MiB by default); the fuzzers stay well below it (libFuzzer's
// -max_len, 4096 by default, also applies), the cap keeps replayed files honest.
inline constexpr size_t kMaxInput = 1 << 20;

#define FUZZ_CHECK(cond, ...)                                                              \
    do {                                                                                   \
        if (!(cond)) {                                                                     \
            std::fprintf(stderr, "FUZZ INVARIANT FAILED: %s (%s:%d)\n", #cond, __FILE__,  \
                         __LINE__);                                                        \
            std::fprintf(stderr, __VA_ARGS__);                                             \
            std::fprintf(stderr, "\n");                                                    \
            std::abort();                                                                  \
        }                                                                                  \
    } while (0)

// A rejection is a normal outcome, but it must be one the HTTP layer can answer: a 4xx
// status, a type slug, and a detail and pointer that are valid UTF-8 (nlohmann's dump()
// throws on anything else: a 500 where the strict handler is used, a crash of the
// command-line client) with a pointer that is a syntactically valid RFC 6901 pointer.
inline bool valid_pointer(std::string_view p) {
    if (!p.empty() && p.front() != '/') return false;
    for (size_t i = 0; i < p.size(); ++i)
        if (p[i] == '~' && (i + 1 >= p.size() || (p[i + 1] != '0' && p[i + 1] != '1'))) return false;
    return true;
}

inline void check_problem(const Problem& p) {
    FUZZ_CHECK(p.status >= 400 && p.status < 500, "status %d for %s", p.status, p.what());
    FUZZ_CHECK(!p.type.empty() && !p.title.empty(), "empty type/title for %s", p.what());
    FUZZ_CHECK(sanitize_utf8(p.detail) == p.detail, "detail is not valid UTF-8: %s", p.what());
    FUZZ_CHECK(sanitize_utf8(p.pointer) == p.pointer, "pointer is not valid UTF-8: %s", p.what());
    FUZZ_CHECK(valid_pointer(p.pointer), "pointer '%s' is not a JSON pointer", p.pointer.c_str());
}

// Runs f(); a cambium::Problem is a normal outcome (checked, then false); anything else
// propagates (libFuzzer reports an uncaught exception as a crash).
template <class F>
bool accepted(F&& f) {
    try {
        f();
        return true;
    } catch (const Problem& p) {
        check_problem(p);
        return false;
    }
}

}  // namespace cambium::fuzz

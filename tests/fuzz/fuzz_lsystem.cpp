// Fuzz target: the L-system parser, compiler, expander and turtle (server/lsystem)
// without the spec layer around them. Input, one item per line:
//     #iterations N          (0..64, default 3; beyond 64 is the limit's business)
//     #seed S                (SplitMix64 seed, default 1)
//     #define NAME VALUE     (a define; VALUE as strtod reads it)
//     #ignore SYMBOLS
//     the first other line is the axiom, every further line a production in text form
// Limits are the documented defaults except max_modules (100,000 instead of the
// 4,000,000 the spec layer allows) and so max_work (6.4e6, 64 per allowed module as in the spec layer), so that one
// input stays well under libFuzzer's -timeout with the sanitizers; the code paths are the
// same, and work the budget does not count shows up as a timeout. Invariants besides "no crash": a derived string has balanced brackets within
// max_depth and at most max_modules modules, its text form (to_string) parses back to the
// same string, derivation is reproducible (same seed, same string), and the turtle's
// internodes are finite with positive radii, parents drawn before children.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "fuzz_common.hpp"
#include "lsystem/lsystem.hpp"
#include "lsystem/turtle.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    using namespace cambium;
    using namespace cambium::lsystem;
    if (size > fuzz::kMaxInput) return -1;
    const std::string_view text(reinterpret_cast<const char*>(data), size);

    Source src;
    src.axiom_pointer = "/lsystem/axiom";
    long iterations = 3;
    std::uint64_t seed = 1;
    bool have_axiom = false;
    size_t line_no = 0;
    for (size_t pos = 0; pos <= text.size();) {
        size_t eol = text.find('\n', pos);
        if (eol == std::string_view::npos) eol = text.size();
        const std::string line(text.substr(pos, eol - pos));
        pos = eol + 1;
        if (line.rfind("#iterations ", 0) == 0) {
            iterations = std::strtol(line.c_str() + 12, nullptr, 10);
            if (iterations < 0 || iterations > 64) return -1;
        } else if (line.rfind("#seed ", 0) == 0) {
            seed = std::strtoull(line.c_str() + 6, nullptr, 10);
        } else if (line.rfind("#define ", 0) == 0) {
            const size_t sp = line.find(' ', 8);
            if (sp == std::string::npos) continue;
            src.defines[line.substr(8, sp - 8)] = std::strtod(line.c_str() + sp + 1, nullptr);
        } else if (line.rfind("#ignore ", 0) == 0) {
            src.ignore += line.substr(8);
        } else if (!have_axiom) {
            src.axiom = line;
            have_axiom = true;
        } else if (!line.empty()) {
            const std::string ptr = "/lsystem/productions/" + std::to_string(line_no++);
            if (!fuzz::accepted([&] { src.productions.push_back(parse_production(line, ptr)); })) return 0;
        }
    }

    LSystem sys;
    if (!fuzz::accepted([&] { sys = compile(src); })) return 0;
    Limits lim;
    lim.max_modules = 100000;
    lim.max_work = 64 * lim.max_modules;  // 64 per allowed module, as the spec layer
    ModuleString s;
    if (!fuzz::accepted([&] { s = derive(sys, int(iterations), seed, lim, "/lsystem/iterations"); })) return 0;

    FUZZ_CHECK(s.size() <= lim.max_modules, "%zu modules > max_modules", s.size());
    long depth = 0, max_depth = 0;
    for (const Module& m : s) {
        if (m.symbol == '[') max_depth = std::max(max_depth, ++depth);
        if (m.symbol == ']') FUZZ_CHECK(--depth >= 0, "unbalanced ']' in a derived string");
        for (double v : m.params) FUZZ_CHECK(std::isfinite(v), "non-finite parameter of '%c'", m.symbol);
    }
    FUZZ_CHECK(depth == 0, "unbalanced '[' in a derived string");
    FUZZ_CHECK(max_depth <= lim.max_depth, "bracket depth %ld > max_depth", max_depth);

    const ModuleString again = derive(sys, int(iterations), seed, lim, "/lsystem/iterations");
    FUZZ_CHECK(again == s, "derivation is not reproducible");

    const std::string str = to_string(s);
    if (str.size() <= fuzz::kMaxInput) {
        ModuleString back;
        try {
            back = parse_module_string(str, {}, "/x");
        } catch (const Problem& p) {
            FUZZ_CHECK(false, "to_string output does not parse: %s\n%.500s", p.what(), str.c_str());
        }
        FUZZ_CHECK(back == s, "to_string round trip differs:\n%.500s\n%.500s", str.c_str(), to_string(back).c_str());
    }

    TurtleParams tp;
    TurtleLimits tl;
    std::vector<TurtleInternode> nodes;
    if (!fuzz::accepted([&] { nodes = interpret(s, tp, tl, "/lsystem"); })) return 0;
    FUZZ_CHECK(nodes.size() <= tl.max_internodes, "%zu internodes", nodes.size());
    for (size_t i = 0; i < nodes.size(); ++i) {
        const auto& n = nodes[i];
        FUZZ_CHECK(n.id == int64_t(i), "id %lld at %zu", (long long)n.id, i);
        FUZZ_CHECK(n.parent >= -1 && n.parent < n.id, "parent %lld of %lld", (long long)n.parent, (long long)n.id);
        for (int k = 0; k < 3; ++k) FUZZ_CHECK(std::isfinite(n.start[k]) && std::isfinite(n.end[k]), "non-finite point");
        FUZZ_CHECK(n.base_radius > 0 && n.tip_radius > 0 && std::isfinite(n.base_radius) && std::isfinite(n.tip_radius),
                   "radii %g %g", n.base_radius, n.tip_radius);
    }
    if (fuzz::accepted([&] { pipe_model(nodes, 2.0, "/lsystem/turtle/pipe_exponent"); }))
        for (const auto& n : nodes)
            FUZZ_CHECK(n.base_radius > 0 && n.tip_radius > 0 && std::isfinite(n.base_radius) && std::isfinite(n.tip_radius),
                       "pipe radii %g %g", n.base_radius, n.tip_radius);
    return 0;
}

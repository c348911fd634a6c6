// Fuzz target: the L-system expression parser and evaluator (lsystem::Expr). The input
// is one expression over the formals x, y, l and the defines a, b, r. Invariants besides
// "no crash": a value is finite, evaluation is deterministic, and the grammar is
// consistent: "(e)", "-(-(e))" and "0+(e)" evaluate to the same value as e (unless the
// extra nesting or length is what is refused).
#include <cmath>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "fuzz_common.hpp"
#include "lsystem/lsystem.hpp"

namespace {
const std::vector<std::string> kFormals = {"x", "y", "l"};
const std::vector<std::string> kGlobals = {"a", "b", "r"};
const double kF[2][3] = {{1.5, -2, 0.25}, {0, 1e300, -7}};
const double kG[3] = {10, 0.5, -1e-300};
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    using namespace cambium;
    using cambium::lsystem::Expr;
    if (size > fuzz::kMaxInput) return -1;
    const std::string text(reinterpret_cast<const char*>(data), size);
    Expr e;
    if (!fuzz::accepted([&] { e = Expr::parse(text, kFormals, kGlobals, "/lsystem/axiom"); })) return 0;
    for (const auto& f : kF) {
        double v = 0;
        if (!fuzz::accepted([&] { v = e.eval(f, kG); })) continue;
        FUZZ_CHECK(std::isfinite(v), "non-finite value %g of '%.200s'", v, text.c_str());
        FUZZ_CHECK(e.eval(f, kG) == v, "evaluation is not deterministic");
        for (const std::string& w : {"(" + text + ")", "-(-(" + text + "))", "0+(" + text + ")"}) {
            Expr e2;
            try {
                e2 = Expr::parse(w, kFormals, kGlobals, "/lsystem/axiom");
            } catch (const Problem& p) {
                FUZZ_CHECK(p.detail.find("nested too deeply") != std::string::npos || p.detail.find("too deep") != std::string::npos ||
                               p.detail.find("too long") != std::string::npos,
                           "'%.200s' parses, '%.200s' does not: %s", text.c_str(), w.c_str(), p.what());
                continue;
            }
            double v2 = 0;
            try {
                v2 = e2.eval(f, kG);
            } catch (const Problem& p) {
                FUZZ_CHECK(false, "'%.200s' evaluates, '%.200s' does not: %s", text.c_str(), w.c_str(), p.what());
            }
            FUZZ_CHECK(v2 == v, "'%.200s' = %.17g but '%.200s' = %.17g", text.c_str(), v, w.c_str(), v2);
        }
    }
    return 0;
}

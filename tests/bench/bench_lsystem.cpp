// bench_lsystem: L-system expansion and turtle interpretation speed (issue 6 part 8:
// a 100,000-internode system expanded and drawn in <= 0.5 s).
//
//   bench_lsystem [--repeat N]
//
// Systems (each drawn to >= 100,000 internodes):
//   sympodial  the white-oak preset's parametric sympodial system (ABOP Fig. 2.7) at
//              17 iterations: 131,073 internodes, 1.44 M modules, expressions in every
//              parameter, a stochastic choice per branch
//   ternary    the paper-birch preset (ABOP Fig. 2.8: F and ! productions, tropism) at 11
//   abop-1.24d bracketed OL-system X -> F[+X]F[-X]+X, F -> FF at 10 iterations
// Prints, per system, the median of N runs of: derive (expansion), interpret (turtle),
// and the whole spec::parse (expansion + turtle + skeleton validation), in ms, with the
// internode and module counts. Runs with the heap tuning cambiumd uses
// (core/process_tuning.hpp: transparent huge pages); CAMBIUM_HUGE_PAGES=0 measures
// without it (first-touch page faults then dominate expansion on the VMs).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "bench_util.hpp"
#include "core/process_tuning.hpp"
#include "lsystem/lsystem.hpp"
#include "lsystem/turtle.hpp"
#include "spec/spec.hpp"
#include "species/species.hpp"

using namespace cambium;
using bench::median;
using bench::run_capture;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

json preset_lsystem(const char* name, int iterations) {
    json ls = species::find(name)->lsystem;
    ls["iterations"] = iterations;
    ls["seed"] = 1;
    return ls;
}

lsystem::Source source_of(const json& ls) {
    lsystem::Source src;
    src.axiom = ls.at("axiom");
    for (size_t i = 0; i < ls.at("productions").size(); ++i)
        src.productions.push_back(lsystem::parse_production(ls["productions"][i].get<std::string>(),
                                                            "/lsystem/productions/" + std::to_string(i)));
    if (ls.contains("defines"))
        for (const auto& [k, v] : ls["defines"].items()) src.defines[k] = v.get<double>();
    return src;
}

lsystem::TurtleParams turtle_of(const json& ls) {
    lsystem::TurtleParams tp;
    const json t = ls.value("turtle", json::object());
    tp.step = t.value("step", 1.0);
    tp.angle = t.value("angle", 45.0);
    tp.width = t.value("width", 1.0);
    if (t.contains("tropism"))
        for (int k = 0; k < 3; ++k) tp.tropism[size_t(k)] = t["tropism"][size_t(k)].get<double>();
    tp.elasticity = t.value("elasticity", 0.0);
    return tp;
}

}  // namespace

int main(int argc, char** argv) {
    cambium::enable_huge_pages(argv);  // as cambiumd does (core/process_tuning.hpp)
    int repeat = 5;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--repeat" && i + 1 < argc) repeat = std::max(1, std::atoi(argv[++i]));
        else {
            std::fprintf(stderr, "usage: %s [--repeat N]\n", argv[0]);
            return 2;
        }
    }
    struct Case {
        const char* name;
        json ls;
    };
    std::vector<Case> cases = {
        {"sympodial", preset_lsystem("white-oak", 17)},
        {"ternary", preset_lsystem("paper-birch", 11)},
        {"abop-1.24d", json{{"axiom", "X"}, {"productions", {"X -> F[+X]F[-X]+X", "F -> FF"}}, {"iterations", 10},
                            {"turtle", {{"step", 0.01}, {"angle", 20}, {"width", 0.002}}}}},
    };
    spec::Limits limits;
    limits.max_estimated_voxels = 1e18;  // the mesh limits are not what is measured here
    limits.max_grid_extent_voxels = 1e18;
    std::printf("%-11s %10s %10s %12s %14s %12s %10s\n", "system", "internodes", "modules", "derive_ms",
                "interpret_ms", "expand+draw", "parse_ms");
    for (const Case& c : cases) {
        const lsystem::LSystem sys = lsystem::compile(source_of(c.ls));
        const lsystem::TurtleParams tp = turtle_of(c.ls);
        lsystem::Limits ll;
        ll.max_modules = 20 * limits.max_internodes;
        lsystem::TurtleLimits tl;
        tl.max_internodes = limits.max_internodes;
        std::vector<double> td, ti, tp_all;
        size_t internodes = 0, modules = 0;
        for (int r = 0; r < repeat; ++r) {
            auto t0 = Clock::now();
            const auto str = lsystem::derive(sys, c.ls["iterations"].get<int>(), 1, ll);
            td.push_back(ms_since(t0));
            t0 = Clock::now();
            const auto drawn = lsystem::interpret(str, tp, tl, "/lsystem");
            ti.push_back(ms_since(t0));
            internodes = drawn.size();
            modules = str.size();
            json doc = {{"lsystem", c.ls}, {"mesh", {{"voxel_size", 1.0}}}};
            t0 = Clock::now();
            const spec::TreeSpec s = spec::parse(doc, limits);
            tp_all.push_back(ms_since(t0));
            if (s.internodes.size() != internodes) std::fprintf(stderr, "mismatch\n");
        }
        const double d = median(td), i = median(ti);
        std::printf("%-11s %10zu %10zu %12.1f %14.1f %12.1f %10.1f\n", c.name, internodes, modules, d, i, d + i,
                    median(tp_all));
    }
    return 0;
}

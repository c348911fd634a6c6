// Octahedral impostor benchmark (issue 26 part 2; not part of the test suite): prints
// figures, asserts nothing.
//
//   bench_impostor [--spec JSON] [--views N] [--resolution PX] [--repeat R] [--out PREFIX]
//                  [--grid-sweep]
//
// Runs Engine::run_impostor for the spec (default {"species": "white-oak", "seed": 3}) with
// the given atlas (default 8 x 8 of 128 px) R times (default 3, after none: the first run
// builds the OpenCL program's cache) and prints per run the stage times (skeleton, build,
// trace: index + kernel over all views, encode: leaves + assembly + PNGs + quad), the
// bytes of both atlases and the quad, the coverage, and the median total. --out writes
// PREFIX-color.png, PREFIX-normal_depth.png and PREFIX-quad.glb. --grid-sweep also times
// one view's trace of the wood at several grid sizes (TraceView::grid_cells).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include "bench_util.hpp"
#include "engine/engine.hpp"
#include "model/field_program.hpp"
#include "preview/impostor.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"

using namespace cambium;

namespace {
void write(const std::string& path, const std::vector<uint8_t>& b) {
    std::ofstream f(path, std::ios::binary);
    f.write(reinterpret_cast<const char*>(b.data()), std::streamsize(b.size()));
}
}  // namespace

int main(int argc, char** argv) {
    std::string text = R"({"species": "white-oak", "seed": 3})", out;
    spec::Impostor o;
    int repeat = 3;
    bool sweep = false;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--spec" && i + 1 < argc) text = argv[++i];
        else if (a == "--views" && i + 1 < argc) o.views = std::atoi(argv[++i]);
        else if (a == "--resolution" && i + 1 < argc) o.resolution = std::atoi(argv[++i]);
        else if (a == "--repeat" && i + 1 < argc) repeat = std::max(1, std::atoi(argv[++i]));
        else if (a == "--out" && i + 1 < argc) out = argv[++i];
        else if (a == "--grid-sweep") sweep = true;
        else {
            std::fprintf(stderr, "usage: bench_impostor [--spec JSON] [--views N] [--resolution PX] [--repeat R] [--out PREFIX] [--grid-sweep]\n");
            return 2;
        }
    }
    auto eng = Engine::create_default();
    const spec::TreeSpec s = spec::parse_text(text, eng->limits());
    std::printf("impostor of %s: %d x %d views of %d px (atlas %d px), device %s\n", text.c_str(), o.views, o.views,
                o.resolution, o.atlas(), eng->runtime().device_name().c_str());
    if (sweep) {
        const Skeleton sk = Skeleton::from_spec(s);
        const model::FieldProgram prog = model::build(sk, s.model);
        preview::Dir c;
        double r;
        preview::impostor_sphere(prog, TriMesh{}, c, r);
        for (int g : {0, 32, 48, 64, 96, 128}) {
            preview::TraceView v = preview::impostor_trace_view(2, 3, 8, o.resolution, c, r);
            v.grid_cells = g;
            preview::TraceStats ts;
            const auto t0 = std::chrono::steady_clock::now();
            (void)preview::trace(eng->runtime(), prog, v, &ts);
            const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
            std::printf("  grid_cells %3d: one view %.1f ms (index %.1f, kernel %.1f), %llu hits, %.1f evals/ray\n", g, ms,
                        ts.index_ms, ts.kernel_ms, (unsigned long long)ts.hits, double(ts.steps) / double(ts.rays));
            if (g == 0 && ms > 20000) {
                std::printf("  (the automatic grid is this slow: the rest of the sweep skips it)\n");
            }
        }
    }
    std::vector<double> totals;
    for (int k = 0; k < repeat; ++k) {
        const auto t0 = std::chrono::steady_clock::now();
        const ImpostorResult res = eng->run_impostor(s, o);
        const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        totals.push_back(ms);
        std::printf("run %d: %.0f ms (skeleton %.0f, build %.0f, trace %.0f = index %.0f + kernel %.0f, encode %.0f), "
                    "coverage %.3f, %llu rays, color %zu B, normal_depth %zu B, quad %zu B, leaves %zu\n",
                    k, ms, res.times.skeleton_ms, res.times.build_ms, res.times.evaluate_ms(), res.times.index_ms,
                    res.times.kernel_ms, res.times.encode_ms, res.coverage, (unsigned long long)res.rays,
                    res.color_png.size(), res.normal_depth_png.size(), res.quad_glb.size(),
                    res.foliage ? res.foliage->leaves : size_t(0));
        if (k == 0 && !out.empty()) {
            write(out + "-color.png", res.color_png);
            write(out + "-normal_depth.png", res.normal_depth_png);
            write(out + "-quad.glb", res.quad_glb);
        }
    }
    std::printf("median total %.0f ms over %d runs\n", bench::median(totals), repeat);
    return 0;
}

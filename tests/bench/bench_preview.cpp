// Ray-marched preview benchmark (not part of the test suite): prints figures, asserts nothing.
//
//   bench_preview [--n N] [--gen gen_tree.py] [--seed S] [--model blobtree|cone-blend|both]
//                 [--size W] [--repeat R] [--step PX] [--grid CELLS] [--png PREFIX] [--no-shadows]
//                 [--host]
//
// Renders server/preview's trace() of the ../shared/bench/gen_tree.py tree of N internodes
// (default 1,000, seed 1) at W x W (default 512) for each model and prints the median over
// R runs (default 5, after one warm-up) of the index time (host grid), the kernel time
// (upload, kernel, read back) and the total, with rays/s and 8-sample evaluations per ray.
// Target: <= 0.5 s total for 512 x 512 on the 2-core machine. --png writes
// PREFIX-<model>.png; --host also times the C++ reference once.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "bench_util.hpp"
#include "compute/runtime.hpp"
#include "model/field_program.hpp"
#include "preview/trace.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"

using namespace cambium;
using bench::median;
using bench::run_capture;

int main(int argc, char** argv) {
    int n = 1000, seed = 1, repeat = 5, size = 512, grid = 0;
    double step = 0.5;
    bool host = false, shadows = true;
    std::string gen = std::string(CAMBIUM_SOURCE_DIR) + "/../shared/bench/gen_tree.py";
    std::string model = "both", png;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--n" && i + 1 < argc)
            n = std::atoi(argv[++i]);
        else if (a == "--gen" && i + 1 < argc)
            gen = argv[++i];
        else if (a == "--seed" && i + 1 < argc)
            seed = std::atoi(argv[++i]);
        else if (a == "--model" && i + 1 < argc)
            model = argv[++i];
        else if (a == "--size" && i + 1 < argc)
            size = std::atoi(argv[++i]);
        else if (a == "--repeat" && i + 1 < argc)
            repeat = std::max(1, std::atoi(argv[++i]));
        else if (a == "--step" && i + 1 < argc)
            step = std::atof(argv[++i]);
        else if (a == "--grid" && i + 1 < argc)
            grid = std::atoi(argv[++i]);
        else if (a == "--png" && i + 1 < argc)
            png = argv[++i];
        else if (a == "--no-shadows")
            shadows = false;
        else if (a == "--host")
            host = true;
        else {
            std::fprintf(stderr,
                         "usage: %s [--n N] [--gen gen_tree.py] [--seed S] [--model blobtree|cone-blend|both] "
                         "[--size W] [--repeat R] [--step PX] [--grid CELLS] [--png PREFIX] [--no-shadows] [--host]\n",
                         argv[0]);
            return 2;
        }
    }
    const std::string skel = run_capture("python3 " + gen + " " + std::to_string(n) + " --seed " + std::to_string(seed));
    if (skel.empty()) {
        std::fprintf(stderr, "cannot run %s\n", gen.c_str());
        return 1;
    }
    auto rt = compute::Runtime::create();
    std::vector<std::string> models;
    if (model == "both")
        models = {"blobtree", "cone-blend"};
    else
        models = {model};
    for (const auto& m : models) {
        nlohmann::json doc;
        doc["skeleton"] = nlohmann::json::parse(skel);
        doc["model"] = {{"type", m}};
        const auto sp = spec::parse(doc);
        const auto sk = Skeleton::from_spec(sp);
        const auto prog = model::build(sk, sp.model);
        preview::TraceView view;
        view.width = view.height = size;
        view.min_step_px = step;
        view.grid_cells = grid;
        view.shadows = shadows;
        std::vector<double> idx, ker, tot;
        preview::TraceStats st;
        preview::Image im;
        for (int r = 0; r <= repeat; ++r) {  // run 0 warms the kernel cache up
            const auto t0 = std::chrono::steady_clock::now();
            im = preview::trace(*rt, prog, view, &st);
            const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
            if (r == 0) continue;
            idx.push_back(st.index_ms);
            ker.push_back(st.kernel_ms);
            tot.push_back(ms);
        }
        const double t = median(tot);
        std::printf("bench_preview: gen_tree %d seed %d, model %s, %zu internodes, %zu terms, %dx%d, shadows %s, "
                    "device %s\n",
                    n, seed, m.c_str(), sk.size(), prog.size(), size, size, shadows ? "on" : "off",
                    rt->describe().c_str());
        std::printf("  grid %zu cells, %zu rows, %zu entries (%.1f terms/row)\n", st.cells, st.rows, st.entries,
                    st.rows ? double(st.entries) / st.rows : 0.0);
        std::printf("  index %.1f ms, kernel %.1f ms, total %.1f ms (median of %d; target <= 500 ms)\n", median(idx),
                    median(ker), t, repeat);
        std::printf("  %.3g rays/s, %.2f evaluations/ray (8 samples each), %.2f per hit ray, hits %.4f, capped %llu\n",
                    double(st.rays) / (t * 1e-3), double(st.steps) / double(st.rays),
                    st.hits ? double(st.steps) / double(st.hits) : 0.0, double(st.hits) / double(st.rays),
                    (unsigned long long)st.capped);
        if (!png.empty()) preview::save_png(png + "-" + m + ".png", im);
        if (host) {
            preview::TraceStats sh;
            const preview::Image hi = preview::trace_host(prog, view, &sh);
            size_t diff = 0;
            for (size_t i = 0; i < hi.rgb.size(); ++i) diff += hi.rgb[i] != im.rgb[i];
            std::printf("  host reference %.1f ms, %zu bytes differ from the device image\n", sh.kernel_ms, diff);
        }
    }
    return 0;
}

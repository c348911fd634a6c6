// bench_volume: the .vdb level set against the mesh for the same request (issue 9 part
// 5: VDB for the 1,000-internode benchmark tree within 1.2x of the mesh time).
//
//   bench_volume [--gen gen_tree.py] [--internodes N] [--voxel H] [--repeat N] [--model blobtree|cone-blend]
//
// Per run, on one warm engine: spec -> GLB (evaluate, mesh, normals, Draco) and spec ->
// VDB (evaluate, level set, write), both from spec::parse; prints each stage, the
// sizes, and the ratio of the totals (medians over the repeats).
#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>

#include "bench_util.hpp"
#include "core/process_tuning.hpp"
#include "engine/engine.hpp"

using namespace cambium;
using bench::median;
using bench::run_capture;


int main(int argc, char** argv) {
    enable_huge_pages(argv);
    std::string gen = std::string(CAMBIUM_SOURCE_DIR) + "/../shared/bench/gen_tree.py", model = "blobtree";
    int internodes = 1000, repeat = 5;
    double voxel = 0.01;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--gen" && i + 1 < argc) gen = argv[++i];
        else if (a == "--internodes" && i + 1 < argc) internodes = std::atoi(argv[++i]);
        else if (a == "--voxel" && i + 1 < argc) voxel = std::atof(argv[++i]);
        else if (a == "--repeat" && i + 1 < argc) repeat = std::max(1, std::atoi(argv[++i]));
        else if (a == "--model" && i + 1 < argc) model = argv[++i];
        else {
            std::fprintf(stderr, "usage: %s [--gen gen_tree.py] [--internodes N] [--voxel H] [--repeat N] [--model M]\n",
                         argv[0]);
            return 2;
        }
    }
    const std::string text = run_capture("python3 " + gen + " " + std::to_string(internodes) + " --seed 1");
    nlohmann::json doc;
    doc["skeleton"] = nlohmann::json::parse(text);
    doc["mesh"] = {{"voxel_size", voxel}};
    doc["model"] = {{"type", model}};
    auto engine = Engine::create_default();
    std::printf("device: %s; %d internodes, voxel %g, model %s\n", engine->runtime().device_name().c_str(), internodes,
                voxel, model.c_str());
    std::vector<double> tg, tv, ratio;
    for (int r = 0; r < repeat + 1; ++r) {  // the first run warms the kernel cache
        RunOptions g;
        g.format = Format::glb;
        const RunResult a = engine->run(spec::parse(doc), g);
        RunOptions v;
        v.format = Format::vdb;
        const RunResult b = engine->run(spec::parse(doc), v);
        std::printf("  glb %7.0f ms (evaluate %5.0f, mesh %5.0f, encode %5.0f; %8zu triangles, %6.1f MB) | "
                    "vdb %7.0f ms (evaluate %5.0f, level set %5.0f, write %5.0f; %9zu active voxels, %6.1f MB)%s\n",
                    a.times.total_ms(), a.times.evaluate_ms(), a.times.mesh_ms(), a.times.encode_ms,
                    a.mesh().geometry.triangle_count(), a.bytes.size() / 1e6, b.times.total_ms(), b.times.evaluate_ms(),
                    b.times.grid_ms + b.times.normals_ms, b.times.encode_ms, b.volume().active_voxels, b.bytes.size() / 1e6,
                    r == 0 ? "  (warm-up)" : "");
        if (r == 0) continue;
        tg.push_back(a.times.total_ms());
        tv.push_back(b.times.total_ms());
        ratio.push_back(b.times.total_ms() / a.times.total_ms());
    }
    std::printf("median: glb %.0f ms, vdb %.0f ms, vdb/glb %.2f\n", median(tg), median(tv), median(ratio));
    return 0;
}

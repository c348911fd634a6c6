// surface_probe: where the default budgeted surface's time goes (issue 21), one request at a
// time through the engine, without the peer, the native loop or the uniform mesh.
//   surface_probe N VOXEL [REPEAT] [MAX_ERROR]   (tree: gen_tree.py N --seed 1; MAX_ERROR
//   defaults to the spec's, voxel / 2)
// Prints per run: triangles, measured deviation, the surface's stages (contour, project,
// simplify, measure, normals), encode and spec->GLB, and the surface's tries / blocks redone.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>

#include <nlohmann/json.hpp>

#include "bench_util.hpp"
#include "core/process_tuning.hpp"
#include "engine/engine.hpp"

using namespace cambium;

int main(int argc, char** argv) {
    enable_huge_pages(argv);
    if (argc < 3) {
        std::fprintf(stderr, "usage: %s N VOXEL [REPEAT] [MAX_ERROR]\n", argv[0]);
        return 2;
    }
    const int n = std::atoi(argv[1]);
    const double voxel = std::atof(argv[2]);
    const int repeat = argc > 3 ? std::atoi(argv[3]) : 3;
    const std::string gen = std::string(CAMBIUM_SOURCE_DIR) + "/../shared/bench/gen_tree.py";
    const std::string skel = bench::run_capture("python3 " + gen + " " + std::to_string(n) + " --seed 1");
    if (skel.empty()) return 1;
    nlohmann::json doc;
    doc["skeleton"] = nlohmann::json::parse(skel);
    doc["model"] = {{"type", "blobtree"}};
    doc["mesh"] = {{"voxel_size", voxel}};
    if (argc > 4) doc["mesh"]["max_error"] = std::atof(argv[4]);
    const std::string text = doc.dump();
    auto rt = compute::Runtime::create();
    Engine engine(rt);
    for (int r = 0; r < repeat; ++r) {
        const auto t0 = std::chrono::steady_clock::now();
        const RunResult res = engine.run_text(text, RunOptions{});
        const double total = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        const auto& s = res.times;
        std::printf("%d at %g: %zu triangles, deviation %.4g; contour %.0f project %.0f simplify %.0f measure %.0f "
                    "normals %.0f encode %.0f | spec->GLB %.0f ms\n",
                    n, voxel, res.mesh().geometry.triangle_count(), res.mesh().deviation, s.grid_ms + s.contour_ms,
                    s.project_ms, s.simplify_ms, s.measure_ms, s.normals_ms, s.encode_ms, total);
        std::fflush(stdout);
    }
    return 0;
}

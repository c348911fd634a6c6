// cambium: command-line client.
//   cambium mesh SPEC.json -o tree.glb|tree.drc [--voxel V] [--quiet]
//       meshes a spec with the engine in-process; the format follows the extension.
//   cambium devices
//       lists the OpenCL platforms and devices (select with CAMBIUM_CL_PLATFORM /
//       CAMBIUM_CL_DEVICE: an index or a name substring).
// Exit codes: 0 ok, 1 runtime failure, 2 usage, 3 invalid spec (problem printed as JSON).
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

#include <sys/resource.h>
#include <unistd.h>

#include "core/process_tuning.hpp"
#include "engine/engine.hpp"

namespace {

int usage() {
    std::fprintf(stderr,
                 "usage: cambium mesh SPEC.json -o OUT.glb|OUT.drc [--voxel V] [--quiet]\n"
                 "       cambium devices\n");
    return 2;
}

bool ends_with(const std::string& s, const std::string& suf) {
    return s.size() >= suf.size() && s.compare(s.size() - suf.size(), suf.size(), suf) == 0;
}

void print_problem(const cambium::Problem& p) {
    nlohmann::json j = {{"type", "https://cambium.dev/problems/" + p.type},
                        {"title", p.title},
                        {"status", p.status},
                        {"detail", p.detail}};
    if (!p.pointer.empty()) j["pointer"] = p.pointer;
    std::fprintf(stderr, "%s\n", j.dump(2).c_str());
}

int cmd_mesh(int argc, char** argv) {
    std::string in, out;
    double voxel = 0;
    bool quiet = false;
    for (int i = 0; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "-o" && i + 1 < argc) out = argv[++i];
        else if (a == "--voxel" && i + 1 < argc) voxel = std::atof(argv[++i]);
        else if (a == "--quiet" || a == "-q") quiet = true;
        else if (!a.empty() && a[0] == '-') return usage();
        else if (in.empty()) in = a;
        else return usage();
    }
    if (in.empty() || out.empty()) return usage();
    cambium::RunOptions opt;
    if (ends_with(out, ".glb")) opt.format = cambium::Format::glb;
    else if (ends_with(out, ".drc")) opt.format = cambium::Format::drc;
    else {
        std::fprintf(stderr, "cambium: output must end in .glb or .drc: %s\n", out.c_str());
        return 2;
    }
    std::ifstream f(in, std::ios::binary);
    if (!f) {
        std::fprintf(stderr, "cambium: cannot read %s\n", in.c_str());
        return 1;
    }
    std::stringstream ss;
    ss << f.rdbuf();
    std::string text = ss.str();
    if (voxel > 0) {  // --voxel overrides mesh.voxel_size
        auto j = nlohmann::json::parse(text, nullptr, false);
        if (!j.is_discarded() && j.is_object()) {
            j["mesh"]["voxel_size"] = voxel;
            text = j.dump();
        }
    }
    if (!quiet && isatty(2)) {
        opt.progress = [](const std::string& stage, double fr) {
            std::fprintf(stderr, "\r%-9s %5.1f%%", stage.c_str(), 100 * fr);
            if (stage == "done") std::fprintf(stderr, "\n");
        };
    }
    try {
        auto engine = cambium::Engine::create_default();
        const cambium::MeshResult r = engine->run_text(text, opt);
        std::ofstream o(out, std::ios::binary);
        o.write(reinterpret_cast<const char*>(r.bytes.data()), std::streamsize(r.bytes.size()));
        if (!o) {
            std::fprintf(stderr, "cambium: cannot write %s\n", out.c_str());
            return 1;
        }
        struct rusage ru {};
        getrusage(RUSAGE_SELF, &ru);
        const auto& t = r.times;
        std::printf("%s: %zu internodes, %zu primitives, %zu active bricks (%zu candidates, %zu inside), "
                    "%zu vertices, %zu triangles, %zu bytes %s\n",
                    out.c_str(), r.internodes, r.primitives, r.evaluated_bricks, r.candidate_bricks, r.inside_bricks,
                    r.mesh.vertex_count(), r.mesh.triangle_count(), r.bytes.size(), cambium::format_name(r.format));
        std::printf("time ms: parse %.1f  skeleton %.1f  build %.1f  evaluate %.1f (index %.1f, classify %.1f, "
                    "kernel %.1f)  mesh %.1f (grid %.1f, contour %.1f, normals %.1f)  encode %.1f  total %.1f\n",
                    t.parse_ms, t.skeleton_ms, t.build_ms, t.evaluate_ms(), t.index_ms, t.classify_ms, t.kernel_ms,
                    t.mesh_ms(), t.grid_ms, t.contour_ms, t.normals_ms, t.encode_ms, t.total_ms());
        std::printf("kernel: %.3g primitive evaluations, %.3g evals/s on %s (program build %.0f ms); peak RSS %ld MiB\n",
                    r.prim_evals, t.kernel_ms > 0 ? r.prim_evals / (t.kernel_ms * 1e-3) : 0.0,
                    engine->runtime().describe().c_str(), engine->runtime().build_ms(), ru.ru_maxrss / 1024);
        std::printf("skeleton %s key %s\n", r.skeleton_hash.c_str(), r.key.c_str());
        return 0;
    } catch (const cambium::Problem& p) {
        print_problem(p);
        return 3;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "cambium: %s\n", e.what());
        return 1;
    }
}

int cmd_devices() {
    for (const auto& d : cambium::compute::list_devices())
        std::printf("[%d.%d] %s / %s (%s, %s)%s\n", d.platform_index, d.device_index, d.platform.c_str(),
                    d.device.c_str(), d.version.c_str(), d.driver.c_str(), d.is_cpu ? " cpu" : "");
    return 0;
}

}  // namespace

int main(int argc, char** argv) {
    cambium::enable_huge_pages(argv);
    if (argc < 2) return usage();
    const std::string cmd = argv[1];
    if (cmd == "mesh") return cmd_mesh(argc - 2, argv + 2);
    if (cmd == "devices") return cmd_devices();
    if (cmd == "--help" || cmd == "-h" || cmd == "help") {
        usage();
        return 0;
    }
    return usage();
}

// Geometric bark benchmark (issue 8; not part of the test suite): prints figures, asserts
// nothing.
//
//   bench_bark [--n N] [--gen gen_tree.py] [--seed S] [--spec FILE] [--model blobtree|cone-blend]
//              [--species a,b,...] [--age A] [--repeat R] [--obj PATH]
//
// Runs server/flow's flow on the ../shared/bench/gen_tree.py tree of N internodes
// (default 1,000, seed 1; or on a spec file), then server/bark's make_bark for each
// species (default quaking-aspen (spotted) and sugar-maple (ribbon), age 1: the heaviest
// presets of their kind but for coast-redwood), and prints the flow time and the bark time
// per species (target: bark <= 2 s on top of the flow for the 1,000-internode tree) with
// the bark's statistics. --obj PATH writes each bark mesh as OBJ with vertex colours
// ("v x y z r g b", colours in [0, 1]) and normals; with several species the species name
// is inserted before the extension (bark-quaking-aspen.obj).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "core/process_tuning.hpp"
#include "bark/bark.hpp"
#include "bench_util.hpp"
#include "compute/runtime.hpp"
#include "flow/flow.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"

using namespace cambium;
using bench::median;

namespace {

std::vector<std::string> split(const std::string& s) {
    std::vector<std::string> out;
    std::stringstream ss(s);
    std::string item;
    while (std::getline(ss, item, ','))
        if (!item.empty()) out.push_back(item);
    return out;
}

bool write_obj(const std::string& path, const bark::BarkResult& b) {
    std::FILE* f = std::fopen(path.c_str(), "w");
    if (!f) return false;
    const auto& m = b.mesh;
    std::fprintf(f, "# Cambium geometric bark: %zu vertices, %zu triangles (%zu background quads)\n", m.vertex_count(),
                 m.triangle_count(), b.quads);
    for (size_t v = 0; v < m.vertex_count(); ++v)
        std::fprintf(f, "v %.6g %.6g %.6g %.4f %.4f %.4f\n", m.positions[3 * v], m.positions[3 * v + 1],
                     m.positions[3 * v + 2], b.rgb[3 * v] / 255.0, b.rgb[3 * v + 1] / 255.0, b.rgb[3 * v + 2] / 255.0);
    for (size_t v = 0; v < m.vertex_count(); ++v)
        std::fprintf(f, "vn %.4f %.4f %.4f\n", m.normals[3 * v], m.normals[3 * v + 1], m.normals[3 * v + 2]);
    for (size_t t = 0; t < m.triangle_count(); ++t) {
        const uint32_t a = m.indices[3 * t] + 1, c = m.indices[3 * t + 1] + 1, d = m.indices[3 * t + 2] + 1;
        std::fprintf(f, "f %u//%u %u//%u %u//%u\n", a, a, c, c, d, d);
    }
    return std::fclose(f) == 0;
}

}  // namespace

int main(int argc, char** argv) {
    cambium::enable_huge_pages(argv);  // as cambiumd does (core/process_tuning.hpp); CAMBIUM_HUGE_PAGES=0: without
    int n = 1000, seed = 1, repeat = 1;
    double age = 1.0;
    std::string gen = std::string(CAMBIUM_SOURCE_DIR) + "/../shared/bench/gen_tree.py";
    std::string spec_file, model = "blobtree", obj;
    std::vector<std::string> species{"quaking-aspen", "sugar-maple"};
    bool model_set = false;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--n" && i + 1 < argc)
            n = std::atoi(argv[++i]);
        else if (a == "--gen" && i + 1 < argc)
            gen = argv[++i];
        else if (a == "--seed" && i + 1 < argc)
            seed = std::atoi(argv[++i]);
        else if (a == "--spec" && i + 1 < argc)
            spec_file = argv[++i];
        else if (a == "--model" && i + 1 < argc) {
            model = argv[++i];
            model_set = true;
        } else if (a == "--species" && i + 1 < argc)
            species = split(argv[++i]);
        else if (a == "--age" && i + 1 < argc)
            age = std::atof(argv[++i]);
        else if (a == "--repeat" && i + 1 < argc)
            repeat = std::max(1, std::atoi(argv[++i]));
        else if (a == "--obj" && i + 1 < argc)
            obj = argv[++i];
        else {
            std::fprintf(stderr,
                         "usage: %s [--n N] [--gen gen_tree.py] [--seed S] [--spec FILE] [--model M] "
                         "[--species a,b] [--age A] [--repeat R] [--obj PATH]\n",
                         argv[0]);
            return 2;
        }
    }
    std::string what;
    nlohmann::json doc = bench::tree_doc(spec_file, gen, n, seed, &what);
    if (doc.is_null()) return 1;
    if (model_set || spec_file.empty() || !doc.contains("model")) doc["model"] = {{"type", model}};
    const auto sp = spec::parse(doc);
    const auto sk = Skeleton::from_spec(sp);
    const auto prog = model::build(sk, sp.model);
    auto rt = compute::Runtime::create();
    std::printf("bench_bark: %s, model %s, %zu internodes, %zu terms, device %s\n", what.c_str(),
                doc["model"].value("type", "blobtree").c_str(), sk.size(), prog.size(), rt->describe().c_str());

    const auto t0 = std::chrono::steady_clock::now();
    const flow::FlowResult flow = flow::simulate(*rt, prog, sk);
    const double flow_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    size_t points = 0;
    for (const auto& tr : flow.trails) points += tr.points.size();
    std::printf("flow time %.3f s: tips %zu/%zu, trails %zu with %zu points, scale %.3g\n", flow_s,
                flow.stats.tips_reached, flow.stats.tips_total, flow.trails.size(), points, flow.stats.scale);

    for (const auto& name : species) {
        bark::BarkParams params;
        try {
            params = bark::bark_params_for(name, age);
        } catch (const std::exception& e) {
            std::fprintf(stderr, "%s\n", e.what());
            return 2;
        }
        params.max_triangles = size_t(1) << 40;  // the benchmark measures, it does not refuse
        std::vector<double> secs;
        bark::BarkResult res;
        bark::BarkStats st;
        for (int r = 0; r < repeat; ++r) {
            const auto b0 = std::chrono::steady_clock::now();
            res = bark::make_bark(prog, flow, params, &st);
            secs.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - b0).count());
        }
        const double t = median(secs);
        std::printf(
            "%s (%s, age %.2f): bark time %.3f s (median of %d; target <= 2 s on top of the flow), flow + bark %.3f "
            "s\n",
            name.c_str(), params.type == bark::BarkType::spotted ? "spotted" : "ribbon", age, t, repeat, flow_s + t);
        std::printf(
            "  samples %zu, decorated %zu (density %.3f; spots %zu, ribbons %zu in %zu layers), triangles %zu "
            "(estimate %zu), vertices %zu, coverage %.4f of %zu probes, quad %.3g x %.3g, max spot aspect %.3g, max "
            "twist %.3g deg\n",
            st.samples, st.decorated, params.density, st.spots, st.ribbons, st.ribbon_layers, st.triangles, st.estimate,
            st.vertices, st.coverage, st.probes, st.mean_width, st.mean_height, st.max_spot_aspect, st.max_twist_deg);
        if (!obj.empty()) {
            std::string path = obj;
            if (species.size() > 1) {
                const size_t dot = path.rfind('.');
                const size_t slash = path.rfind('/');
                if (dot != std::string::npos && (slash == std::string::npos || dot > slash))
                    path = path.substr(0, dot) + "-" + name + path.substr(dot);
                else
                    path += "-" + name;
            }
            if (!write_obj(path, res)) {
                std::fprintf(stderr, "cannot write %s\n", path.c_str());
                return 1;
            }
            std::printf("  wrote %s\n", path.c_str());
        }
    }
    return 0;
}

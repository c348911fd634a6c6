// Core benchmark (not part of the test suite): prints figures, asserts nothing.
//
//   bench_core [--repeat R] [--cases N:VOXEL,...] [--models M,...] [--gen gen_tree.py] [--peer openvdb_tree]
//
// --models: field models to run on each case (default blobtree,blobtree-full,cone-blend;
// blobtree-full = ridge junctions and bends of 15 degrees), each with
// its kernel throughput (term evaluations and voxel samples per second); the peer runs
// once per case.
// For each case: a tree from ../shared/bench/gen_tree.py (seed 1), the engine's stages
// (median of R runs, kernels already built), the kernel's primitive evaluations per
// second, the same field math as a native C++ loop (`#pragma omp simd`, -O3
// -march=native, 2 threads) over the same bricks, and the OpenVDB baseline peer
// (../shared/bench/peers/openvdb_tree) run in the same process session; then the ratios
// the core issue targets.
#include <omp.h>
#include <xmmintrin.h>
#include <sys/resource.h>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "bench_util.hpp"
#include "compute/sparse_field.hpp"
#include "core/process_tuning.hpp"
#include "encode/encode.hpp"
#include "engine/engine.hpp"
#include "kernels/field_host.h"
#include "mesh/mesher.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"

using namespace cambium;
using bench::median;
using bench::run_capture;
using clock_type = std::chrono::steady_clock;

namespace {

double ms_since(clock_type::time_point t0) {
    return std::chrono::duration<double, std::milli>(clock_type::now() - t0).count();
}

long peak_rss_mib() {
    std::ifstream f("/proc/self/status");
    std::string line;
    while (std::getline(f, line))
        if (line.rfind("VmHWM:", 0) == 0) return std::stol(line.substr(6)) / 1024;
    return -1;
}
void reset_peak_rss() {
    std::ofstream f("/proc/self/clear_refs");
    f << "5";
}

// Native loop: the same field math (kernels/field_host.h) over the same bricks and lists,
// one opcode's function per term (the dispatch outside the vector loop), combined as the
// program says.
template <class Fn>
void native_term(Fn fn, const float* X, const float* Y, const float* Z, float* acc, const float* P, bool min) {
    if (min) {
#pragma omp simd aligned(X, Y, Z, acc : 64)
        for (int v = 0; v < 512; ++v) acc[v] = cm_fmin(acc[v], fn(X[v], Y[v], Z[v], P));  // a value, not std::min's reference
    } else {
#pragma omp simd aligned(X, Y, Z, acc : 64)
        for (int v = 0; v < 512; ++v) acc[v] += fn(X[v], Y[v], Z[v], P);
    }
}

double native_eval(const model::FieldProgram& prog, const compute::SparseField& f, std::vector<float>& out) {
    const size_t nb = f.eval_origins.size();
    out.resize(nb * 512);
    const auto t0 = clock_type::now();
    const float h = float(f.voxel);
    const bool min = prog.is_distance();
    const float band = f.band;
    // Flush denormals to zero as OpenCL devices may (PoCL does): near the edge of a
    // primitive's support u^3 is denormal, and x86 denormal arithmetic is ~100x slower.
    // MXCSR is per thread; OpenMP keeps its pool threads between regions.
#pragma omp parallel num_threads(2)
    _mm_setcsr(_mm_getcsr() | 0x8040);
#pragma omp parallel for schedule(dynamic, 8) num_threads(2)
    for (size_t b = 0; b < nb; ++b) {
        alignas(64) float X[512], Y[512], Z[512], acc[512];
        const auto& o = f.eval_origins[b];
        for (int v = 0; v < 512; ++v) {
            X[v] = float(o[0] + (v >> 6)) * h;
            Y[v] = float(o[1] + ((v >> 3) & 7)) * h;
            Z[v] = float(o[2] + (v & 7)) * h;
            acc[v] = min ? band : 0.0f;
        }
        for (uint32_t i = f.row_begin[b]; i < f.row_begin[b + 1]; ++i) {
            // A private copy of the term: the loop then has no possible aliasing between
            // its stores and the parameters, and the compiler vectorises it without a
            // scalar fallback.
            float P[2 * CM_PRIM_STRIDE];
            const float* src = prog.prims.data() + size_t(f.row_list[i]) * CM_PRIM_STRIDE;
            const int op = int(src[3]);
            std::memcpy(P, src, (op == CM_OP_CB_PAIR ? 2 : 1) * CM_PRIM_STRIDE * sizeof(float));
            // Lambdas, not function pointers: the call must inline into the vector loop.
            if (op == CM_OP_CONE)
                native_term([](float x, float y, float z, const float* Q) { return kern::cone_field(x, y, z, Q); }, X, Y, Z,
                            acc, P, min);
            else if (op == CM_OP_CB_PAIR)
                native_term([](float x, float y, float z, const float* Q) { return kern::cb_pair_field(x, y, z, Q); }, X, Y,
                            Z, acc, P, min);
            else if (op == CM_OP_CB_CONE)
                native_term([](float x, float y, float z, const float* Q) { return kern::cb_cone_field(x, y, z, Q); }, X, Y,
                            Z, acc, P, min);
            else  // BlobTree expressions: the generic dispatch on the program's own slots
                native_term([src](float x, float y, float z, const float*) { return kern::term_field(x, y, z, src); }, X,
                            Y, Z, acc, P, min);
        }
        float* dst = out.data() + b * 512;
        for (int v = 0; v < 512; ++v) dst[v] = min ? std::max(acc[v], -band) : CM_ISO - acc[v];
    }
    return ms_since(t0);
}

struct PeerResult { double build_s = 0, mesh_s = 0; size_t tris = 0; bool ok = false; };

// huge_pages: run the peer with the same glibc huge-page tunable as this process
// (fair on allocation cost), or in its default environment (as a user would run it).
PeerResult run_peer(const std::string& peer, const std::string& tree, double voxel, bool huge_pages) {
    PeerResult r;
    char cmd[2048];
    std::snprintf(cmd, sizeof cmd, "%s%s %s %g --threads 2 2>&1", huge_pages ? "" : "env -u GLIBC_TUNABLES ",
                  peer.c_str(), tree.c_str(), voxel);
    const std::string out = run_capture(cmd);
    auto num = [&](const char* key) -> double {
        const auto p = out.find(key);
        return p == std::string::npos ? -1 : std::atof(out.c_str() + p + std::strlen(key));
    };
    r.build_s = num(" build_s=");
    r.mesh_s = num(" mesh_s=");
    r.tris = size_t(num(" tri_equiv="));
    r.ok = out.find("RESULT") != std::string::npos && r.build_s >= 0;
    return r;
}

}  // namespace

int main(int argc, char** argv) {
    enable_huge_pages(argv);
    int repeat = 3;
    std::string cases = "100:0.01,1000:0.01,1000:0.005,10000:0.02";
    std::string gen = std::string(CAMBIUM_SOURCE_DIR) + "/../shared/bench/gen_tree.py";
    std::string peer = std::string(CAMBIUM_BINARY_DIR) + "/peer/openvdb_tree";
    std::string models_arg = "blobtree,blobtree-full,cone-blend";
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--repeat" && i + 1 < argc) repeat = std::max(1, std::atoi(argv[++i]));
        else if (a == "--cases" && i + 1 < argc) cases = argv[++i];
        else if (a == "--gen" && i + 1 < argc) gen = argv[++i];
        else if (a == "--peer" && i + 1 < argc) peer = argv[++i];
        else if (a == "--models" && i + 1 < argc) models_arg = argv[++i];
        else {
            std::fprintf(stderr,
                         "usage: %s [--repeat R] [--cases N:VOXEL,...] [--models M,...] [--gen gen_tree.py] [--peer openvdb_tree]\n",
                         argv[0]);
            return 2;
        }
    }
    const bool have_peer = std::ifstream(peer).good();
    auto rt = compute::Runtime::create();
    Engine engine(rt);
    std::printf("device: %s, kernels %.12s, program build %.0f ms (PoCL cache %s)\n", rt->describe().c_str(),
                rt->kernel_hash().c_str(), rt->build_ms(), std::getenv("POCL_CACHE_DIR"));
    std::printf("peer: %s%s\n", peer.c_str(), have_peer ? "" : " (missing: build it, see tests/bench/README.md)");

    std::vector<std::string> models;
    {
        std::stringstream ms(models_arg);
        for (std::string m; std::getline(ms, m, ',');) models.push_back(m);
    }
    struct Row { std::string model; int n; double voxel; double total_ms, evalmesh_ms, peer_ms, kernel_ms; };
    std::vector<Row> rows;
    std::stringstream cs(cases);
    std::string item;
    while (std::getline(cs, item, ',')) {
        const int n = std::atoi(item.c_str());
        const double voxel = std::atof(item.substr(item.find(':') + 1).c_str());
        const std::string tree = "/tmp/cambium-bench-tree-" + std::to_string(n) + ".json";
        const std::string skel = run_capture("python3 " + gen + " " + std::to_string(n) + " --seed 1");
        if (skel.empty()) {
            std::fprintf(stderr, "cannot run %s\n", gen.c_str());
            return 1;
        }
        std::ofstream(tree) << skel;
        std::vector<double> pb, pm, pbh, pmh;
        size_t ptris = 0;
        for (size_t mi = 0; mi < models.size(); ++mi) {
        const std::string& model_name = models[mi];
        nlohmann::json doc;
        doc["skeleton"] = nlohmann::json::parse(skel);
        // "blobtree-full": the BlobTree with every operator the skeleton allows (ridge
        // junctions with PCM, collars, bends) against plain summation ("blobtree").
        if (model_name == "blobtree-full")
            doc["model"] = {{"type", "blobtree"}, {"junction", "ridge"}, {"bend", 15}};
        else if (model_name == "blobtree-ridge")
            doc["model"] = {{"type", "blobtree"}, {"junction", "ridge"}};
        else if (model_name == "blobtree-bend")
            doc["model"] = {{"type", "blobtree"}, {"bend", 15}};
        else
            doc["model"] = {{"type", model_name}};
        doc["mesh"] = {{"voxel_size", voxel}};
        const std::string text = doc.dump();

        reset_peak_rss();
        std::map<std::string, std::vector<double>> t;
        RunResult last;
        compute::SparseField field;
        model::FieldProgram prog;
        for (int r = 0; r < repeat; ++r) {
            // Whole pipeline as a request sees it: spec text -> GLB bytes.
            auto t0 = clock_type::now();
            last = engine.run_text(text, RunOptions{});
            t["total"].push_back(ms_since(t0));
            const auto& s = last.times;
            t["parse"].push_back(s.parse_ms);
            t["skeleton+build"].push_back(s.skeleton_ms + s.build_ms);
            t["evaluate"].push_back(s.evaluate_ms());
            t["index"].push_back(s.index_ms);
            t["classify"].push_back(s.classify_ms);
            t["kernel"].push_back(s.kernel_ms);
            t["mesh"].push_back(s.mesh_ms());
            t["contour"].push_back(s.contour_ms);
            t["project"].push_back(s.project_ms);
            t["simplify"].push_back(s.simplify_ms);
            t["measure"].push_back(s.measure_ms);
            t["normals"].push_back(s.normals_ms);
            t["encode"].push_back(s.encode_ms);
            t["evaluate+mesh"].push_back(s.evaluate_ms() + s.mesh_ms());
        }
        const long rss = peak_rss_mib();
        {
            auto sp = spec::parse_text(text);
            prog = model::build(Skeleton::from_spec(sp), sp.model);
            field = compute::evaluate(*rt, prog, voxel);
        }
        std::vector<double> nat;
        std::vector<float> native_out;
        for (int r = 0; r < repeat; ++r) nat.push_back(native_eval(prog, field, native_out));
        double maxdiff = 0;
        for (size_t i = 0; i < native_out.size(); ++i)
            maxdiff = std::max(maxdiff, double(std::fabs(native_out[i] - field.values.data()[i])));
        const double native_ms = median(nat);
        const double kernel_ms = median(t["kernel"]);
        const double evals = field.stats.prim_evals;

        if (have_peer && mi == 0)
            for (int r = 0; r < repeat; ++r) {
                auto p = run_peer(peer, tree, voxel, false);
                auto q = run_peer(peer, tree, voxel, true);
                if (!p.ok || !q.ok) break;
                pb.push_back(p.build_s * 1e3);
                pm.push_back(p.mesh_s * 1e3);
                pbh.push_back(q.build_s * 1e3);
                pmh.push_back(q.mesh_s * 1e3);
                ptris = p.tris;
            }
        const double peer_ms = pb.empty() ? 0 : median(pb) + median(pm);
        const double peer_huge_ms = pbh.empty() ? 0 : median(pbh) + median(pmh);

        const size_t tris = last.mesh().geometry.triangle_count(), verts = last.mesh().geometry.vertex_count();
        const double raw = double(verts) * 24 + double(tris) * 12;
        const int bits = encode::auto_position_bits(last.mesh().geometry, voxel / 4);
        double extent = 0;
        for (int k = 0; k < 3; ++k) extent = std::max(extent, double(last.hi[k] - last.lo[k]));
        std::printf("\n== %s: %d internodes, voxel %g (median of %d)\n", model_name.c_str(), n, voxel, repeat);
        std::printf("  bricks: %zu candidates, %zu evaluated, %zu inside; %zu brick-term pairs (%.1f per brick, %zu reduced)\n",
                    field.stats.candidate_bricks, field.stats.evaluated_bricks, field.stats.inside_bricks,
                    field.stats.brick_prim_pairs, double(field.stats.brick_prim_pairs) / std::max<size_t>(1, field.stats.evaluated_bricks),
                    field.stats.reduced_pairs);
        std::printf("  stages ms: parse %.1f  skeleton+build %.1f  evaluate %.1f (index %.1f, classify %.1f, kernel %.1f)  "
                    "mesh %.1f (contour %.1f, normals %.1f)  encode %.1f  | spec->GLB %.1f\n",
                    median(t["parse"]), median(t["skeleton+build"]), median(t["evaluate"]), median(t["index"]),
                    median(t["classify"]), kernel_ms, median(t["mesh"]), median(t["contour"]), median(t["normals"]),
                    median(t["encode"]), median(t["total"]));
        const double samples = double(field.stats.evaluated_bricks) * 512;
        std::printf("  kernel: %.3g term evaluations (%s) in %.1f ms = %.3g evals/s, %.3g voxel samples/s; native omp-simd "
                    "loop %.1f ms = %.3g evals/s; kernel/native = %.2f (max |diff| %.2g)\n",
                    evals, prog.is_distance() ? "cone-blend pairs" : "summed terms", kernel_ms, evals / (kernel_ms * 1e-3),
                    samples / (kernel_ms * 1e-3), native_ms, evals / (native_ms * 1e-3), native_ms / kernel_ms, maxdiff);
        std::printf("  mesh: %zu vertices, %zu triangles; GLB %zu bytes (%.2f B/triangle), raw %.0f bytes, raw/GLB = %.1f; "
                    "position quantization %d bits, max error %.3g (= %.2f voxel)\n",
                    verts, tris, last.bytes.size(), double(last.bytes.size()) / std::max<size_t>(1, tris), raw,
                    raw / std::max<size_t>(1, last.bytes.size()), bits, extent / ((1 << bits) - 1) / 2,
                    extent / ((1 << bits) - 1) / 2 / voxel);
        std::printf("  surface (max_error %g, the default voxel/2): deviation %.4g measured; project %.1f  simplify %.1f  "
                    "measure %.1f ms\n",
                    last.mesh().max_error, last.mesh().deviation, median(t["project"]), median(t["simplify"]), median(t["measure"]));
        if (mi == 0) {  // the uniform mesh of the same request, once, for the triangle ratio
            nlohmann::json u = doc;
            u["mesh"]["max_error"] = 0;
            const auto t0 = clock_type::now();
            const RunResult ur = engine.run_text(u.dump(), RunOptions{});
            std::printf("  uniform mesh (max_error 0): %zu triangles, GLB %zu bytes, spec->GLB %.1f ms; uniform / default "
                        "triangles = %.2f\n",
                        ur.mesh().geometry.triangle_count(), ur.bytes.size(), ms_since(t0),
                        double(ur.mesh().geometry.triangle_count()) / double(std::max<size_t>(1, tris)));
        }
        std::printf("  peak RSS %ld MiB\n", rss);
        if (peer_ms > 0) {
            std::printf("  peer openvdb_tree (default env): build %.1f ms + mesh %.1f ms = %.1f ms, %zu triangles; "
                        "cambium evaluate+mesh / peer = %.2f; spec->GLB / peer = %.2f\n",
                        median(pb), median(pm), peer_ms, ptris, median(t["evaluate+mesh"]) / peer_ms,
                        median(t["total"]) / peer_ms);
            std::printf("  peer openvdb_tree (huge pages, as cambium): build %.1f ms + mesh %.1f ms = %.1f ms; "
                        "cambium evaluate+mesh / peer = %.2f\n",
                        median(pbh), median(pmh), peer_huge_ms, median(t["evaluate+mesh"]) / peer_huge_ms);
        }
        rows.push_back({model_name, n, voxel, median(t["total"]), median(t["evaluate+mesh"]), peer_ms, kernel_ms});
        }
    }
    // Scaling figures from the cases present.
    std::printf("\n== scaling\n");
    for (const auto& a : rows)
        for (const auto& b : rows) {
            if (a.model != b.model) {
                if (a.model == models[0] && a.n == b.n && a.voxel == b.voxel)
                    std::printf("  %d internodes, voxel %g: %s / %s kernel time x%.2f, spec->GLB x%.2f\n", a.n, a.voxel,
                                b.model.c_str(), a.model.c_str(), b.kernel_ms / a.kernel_ms, b.total_ms / a.total_ms);
                continue;
            }
            if (a.voxel == b.voxel && b.n > a.n)
                std::printf("  %s voxel %g: %d -> %d internodes: spec->GLB log-log slope %.2f\n", a.model.c_str(), a.voxel,
                            a.n, b.n, std::log(b.total_ms / a.total_ms) / std::log(double(b.n) / a.n));
            if (a.n == b.n && std::fabs(b.voxel * 2 - a.voxel) < 1e-12)
                std::printf("  %s %d internodes: voxel %g -> %g costs x%.2f (spec->GLB)\n", a.model.c_str(), a.n, a.voxel,
                            b.voxel, b.total_ms / a.total_ms);
        }
    return 0;
}

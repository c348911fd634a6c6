// kernel_probe: where the eval_bricks kernel's time goes, per model and per opcode.
//   kernel_probe TREE.json VOXEL [REPEAT] [MODELS]   (MODELS: blobtree,blobtree-ridge,...)
// Environment: PROBE_CPU=1 times process CPU time instead of wall time (steadier on a
// shared machine), PROBE_QUICK=1 runs only the interleaved comparison, PROBE_CULL_ONLY=1
// only its step-culling rounds. It also checks that step culling changes no value, and
// counts the evaluated bricks by what they hold (the surface, only outside or inside values).
// PROBE_ALT=DIR/eval.cl builds a second eval program from that file (includes from DIR)
// and interleaves it with the embedded one in the same process (A/B of a kernel change on
// the same load and memory; compare the "alt" ratios with the embedded ones).
// For each BlobTree variant (summation, ridge, bend, full) on the skeleton in TREE.json:
// the brick-term pairs by what the bricks list (CONE, BENT_CONE, PCM2 of plain cones,
// PCM2 with a bent item, EXPR), the kernel time of the whole evaluation (median), and the
// kernel time of the same bricks with only one kind's pairs in their lists (and with empty
// lists: the per-brick cost), so that the cost per pair of each kind can be read off.
#include <algorithm>
#include <cmath>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench_util.hpp"
#include "compute/sparse_field.hpp"
#include "kernels/field_host.h"
#include "core/process_tuning.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"

using namespace cambium;
using bench::median;
using bench::run_capture;
using clock_type = std::chrono::steady_clock;

namespace {
int kind_of(const float* P) {
    const int op = int(P[3]);
    if (op == CM_OP_CONE) return 0;
    if (op == CM_OP_BENT_CONE) return 1;
    if (op == CM_OP_PCM2) return P[2] != 0 ? 3 : 2;
    if (op == CM_OP_EXPR) return 4;
    if (op == CM_OP_PCMN) return P[2] != 0 ? 6 : 5;
    return 7;
}
constexpr int kKinds = 8;
const char* kKind[kKinds] = {"CONE", "BENT_CONE", "PCM2", "PCM2-bent", "EXPR", "PCMN", "PCMN-bent", "other"};

// The kernel over sf's bricks with the given lists; returns the median ms.
double run(const compute::Runtime& rt, const model::FieldProgram& prog, const compute::SparseField& sf,
           const std::vector<uint32_t>& begin, const std::vector<uint32_t>& list, int repeat, int cull = 1,
           std::vector<float>* result = nullptr, const cl::Program* program = nullptr) {
    const size_t nb = sf.eval_origins.size();
    const cl::Context& ctx = rt.context();
    cl::CommandQueue q(ctx, rt.device());
    cl::Kernel k(program ? *program : rt.program(), "eval_bricks");
    std::vector<cl_int4> origins(nb);
    for (size_t b = 0; b < nb; ++b) origins[b] = cl_int4{{sf.eval_origins[b][0], sf.eval_origins[b][1], sf.eval_origins[b][2], 0}};
    auto ro = CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR;
    std::vector<uint32_t> l = list;
    if (l.empty()) l.push_back(0);
    std::vector<uint32_t> bg = begin;
    cl::Buffer d_prims(ctx, ro, prog.prims.size() * sizeof(float), const_cast<float*>(prog.prims.data()));
    cl::Buffer d_orig(ctx, ro, nb * sizeof(cl_int4), origins.data());
    cl::Buffer d_begin(ctx, ro, bg.size() * sizeof(uint32_t), bg.data());
    cl::Buffer d_list(ctx, ro, l.size() * sizeof(uint32_t), l.data());
    cl::Buffer d_out(ctx, CL_MEM_WRITE_ONLY, nb * 512 * sizeof(float));
    k.setArg(0, d_prims);
    k.setArg(1, d_orig);
    k.setArg(2, d_begin);
    k.setArg(3, d_list);
    k.setArg(4, float(sf.voxel));
    k.setArg(5, cl_uint(nb));
    k.setArg(6, cl_uint(sf.combine));
    k.setArg(7, sf.band);
    k.setArg(8, d_out);
    if (k.getInfo<CL_KERNEL_NUM_ARGS>() > 9) k.setArg(9, cl_uint(cull));  // older kernels: no step culling
    const size_t local = 16, items = (nb + local - 1) / local * local;
    std::vector<double> t;
    static const bool cpu = std::getenv("PROBE_CPU") != nullptr;  // process CPU time instead of wall time
    auto now = [] {
        timespec ts;
        clock_gettime(cpu ? CLOCK_PROCESS_CPUTIME_ID : CLOCK_MONOTONIC, &ts);
        return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
    };
    for (int r = 0; r < repeat + 1; ++r) {
        const double t0 = now();
        q.enqueueNDRangeKernel(k, cl::NullRange, cl::NDRange(items), cl::NDRange(local));
        q.finish();
        if (r > 0) t.push_back(now() - t0);
    }
    if (result) {
        result->resize(nb * 512);
        q.enqueueReadBuffer(d_out, CL_TRUE, 0, nb * 512 * sizeof(float), result->data());
    }
    return *std::min_element(t.begin(), t.end());  // the least disturbed run: the machine is shared
}
}  // namespace

int main(int argc, char** argv) {
    enable_huge_pages(argv);
    if (argc < 3) {
        std::fprintf(stderr, "usage: %s TREE.json VOXEL [REPEAT] [MODELS]\n", argv[0]);
        return 2;
    }
    std::ifstream in(argv[1]);
    std::stringstream ss;
    ss << in.rdbuf();
    const std::string skel = ss.str();
    const double voxel = std::atof(argv[2]);
    const int repeat = argc > 3 ? std::atoi(argv[3]) : 7;
    std::string models_arg = argc > 4 ? argv[4] : "blobtree,blobtree-ridge,blobtree-bend,blobtree-full";
    auto rt = compute::Runtime::create();
    std::stringstream ms(models_arg);
    double base_ms = 0;
    for (std::string m; std::getline(ms, m, ',') && !std::getenv("PROBE_QUICK");) {
        nlohmann::json doc;
        doc["skeleton"] = nlohmann::json::parse(skel);
        if (m == "blobtree-full") doc["model"] = {{"type", "blobtree"}, {"junction", "ridge"}, {"bend", 15}};
        else if (m == "blobtree-ridge") doc["model"] = {{"type", "blobtree"}, {"junction", "ridge"}};
        else if (m == "blobtree-bend") doc["model"] = {{"type", "blobtree"}, {"bend", 15}};
        else doc["model"] = {{"type", m}};
        doc["mesh"] = {{"voxel_size", voxel}};
        auto sp = spec::parse_text(doc.dump());
        const model::FieldProgram prog = model::build(Skeleton::from_spec(sp), sp.model);
        compute::SparseField sf;
        std::vector<double> kt;
        for (int r = 0; r < repeat; ++r) {
            sf = compute::evaluate(*rt, prog, voxel);
            kt.push_back(sf.stats.kernel_ms);
        }
        const size_t nb = sf.eval_origins.size();
        size_t cnt[kKinds] = {};
        for (uint32_t s : sf.row_list) ++cnt[kind_of(prog.prims.data() + size_t(s) * CM_PRIM_STRIDE)];
        size_t terms[kKinds] = {};
        for (const auto& b : prog.bounds) ++terms[kind_of(prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE)];
        const double whole = run(*rt, prog, sf, sf.row_begin, sf.row_list, repeat);
        if (base_ms == 0) base_ms = whole;
        std::printf("\n== %s voxel %g: %zu bricks, %zu pairs; evaluate()'s kernel %.2f ms, direct %.2f ms (x%.2f of the first model)\n",
                    m.c_str(), voxel, nb, sf.row_list.size(), median(kt), whole, whole / base_ms);
        // empty lists: the per-brick cost
        std::vector<uint32_t> eb(nb + 1, 0), el;
        const double empty = run(*rt, prog, sf, eb, el, repeat);
        std::printf("  empty lists: %.2f ms (%.3f us per brick)\n", empty, 1e3 * empty / nb);
        for (int kd = 0; kd < kKinds; ++kd) {
            if (!cnt[kd] && !terms[kd]) continue;
            std::vector<uint32_t> fb{0}, fl;
            for (size_t b = 0; b < nb; ++b) {
                for (uint32_t i = sf.row_begin[b]; i < sf.row_begin[b + 1]; ++i)
                    if (kind_of(prog.prims.data() + size_t(sf.row_list[i]) * CM_PRIM_STRIDE) == kd) fl.push_back(sf.row_list[i]);
                fb.push_back(uint32_t(fl.size()));
            }
            const double t = cnt[kd] ? run(*rt, prog, sf, fb, fl, repeat) : 0;
            std::printf("  %-10s %5zu terms, %6zu pairs: %.2f ms, %.3f us per pair beyond the empty lists\n", kKind[kd],
                        terms[kd], cnt[kd], t, cnt[kd] ? 1e3 * (t - empty) / cnt[kd] : 0.0);
        }
        // Items per pair and the 16-voxel steps (of 32 per brick) where an item is zero on
        // all 16 voxels, from the host math.
        size_t items = 0, item_steps = 0, zero_steps = 0, nz_hist[17] = {}, test_steps = 0, exact_steps = 0, wrong = 0;
        const float hh = float(voxel);
        for (size_t b = 0; b < nb; ++b) {
            const auto& o = sf.eval_origins[b];
            for (uint32_t i = sf.row_begin[b]; i < sf.row_begin[b + 1]; ++i) {
                const float* P = prog.prims.data() + size_t(sf.row_list[i]) * CM_PRIM_STRIDE;
                const int op = int(P[3]);
                std::vector<const float*> its;
                if (op == CM_OP_CONE || op == CM_OP_BENT_CONE) its.push_back(P);
                else if (op == CM_OP_PCM2 || op == CM_OP_EXPR || op == CM_OP_PCMN) {
                    const int n = int(P[op == CM_OP_EXPR ? 0 : 1]);
                    const float* I = P + CM_PRIM_STRIDE;
                    for (int k = 0; k < n; ++k, I += CM_PRIM_STRIDE) {
                        const int iop = int(I[3]);
                        if (iop == CM_OP_CONE) its.push_back(I);
                        else if (iop == CM_OP_BENT_CONE) { its.push_back(I); ++k; I += CM_PRIM_STRIDE; }
                    }
                }
                items += its.size();
                int nzb = 0;
                std::vector<int> nz_item(its.size(), 0);
                for (int lane = 0; lane < 32; ++lane) {
                    for (size_t j = 0; j < its.size(); ++j) {
                        bool zero = true;
                        for (int v = 0; v < 16 && zero; ++v) {
                            const float x = float(o[0] + (lane >> 2)) * hh, y = float(o[1] + (lane & 3) * 2 + (v >> 3)) * hh,
                                        z = float(o[2] + (v & 7)) * hh;
                            if (kern::cone_item(x, y, z, its[j]) != 0.0f) zero = false;
                        }
                        ++item_steps;
                        if (zero) ++zero_steps; else ++nz_item[j];
                    }
                }
                for (int c : nz_item) nzb += c > 0;
                // the kernel's cull test (eval.cl far_bits16) on the 2 x 2 x 4 steps, against exact zeros
                for (size_t j = 0; j < its.size(); ++j) {
                    const float* I = its[j];
                    const double rmax = std::max(double(I[9]), double(I[9]) + I[11]), Rw = 1.0 / std::sqrt(double(I[10]));
                    const double rs = 1.6584 * voxel;
                    for (int l = 0; l < 32; ++l) {
                        const int sx = 2 * (l >> 3), sy = 2 * ((l >> 1) & 3), sz = 4 * (l & 1);
                        const double cx = (o[0] + sx + 0.5) * voxel, cy = (o[1] + sy + 0.5) * voxel, cz = (o[2] + sz + 1.5) * voxel;
                        double d2, reach;
                        if (int(I[3]) == CM_OP_BENT_CONE) {
                            // eval.cl far_bits16 without its rounding margins: lower bounds of
                            // the unbent point's distance to the unbent axis over the ball
                            const float* B = I + CM_PRIM_STRIDE;
                            const double dx = cx - B[0], dy = cy - B[1], dz = cz - B[2];
                            const double X = dx * B[4] + dy * B[5] + dz * B[6], Y = dx * B[8] + dy * B[9] + dz * B[10],
                                         Z = dx * B[12] + dy * B[13] + dz * B[14];
                            const double lr = std::sqrt(X * X + Y * Y) - B[7];
                            const double kappa = B[7] / std::min(std::sqrt(X * X + Y * Y) + rs, B[7] + rmax + Rw);
                            const double hl = std::max(std::sqrt(lr * lr + Z * Z) - rs, 0.0);
                            const double al = std::max(kappa * (std::fabs(Y) * I[14] - X * I[13] - rs) - 5e-4 * B[7], 0.0);
                            d2 = al * al + hl * hl;
                            reach = rmax + Rw;
                        } else {
                            const double dx = cx - I[0], dy = cy - I[1], dz = cz - I[2];
                            const double t = std::clamp((dx * I[4] + dy * I[5] + dz * I[6]) * I[7], 0.0, 1.0);
                            const double ex = dx - t * I[4], ey = dy - t * I[5], ez = dz - t * I[6];
                            d2 = ex * ex + ey * ey + ez * ez;
                            reach = rmax + Rw + rs;
                        }
                        const bool test_live = d2 < reach * reach;
                        bool live = false;
                        for (int v = 0; v < 16 && !live; ++v) {
                            const float x = float(o[0] + sx + (v >> 3)) * hh, y = float(o[1] + sy + ((v >> 2) & 1)) * hh,
                                        z = float(o[2] + sz + (v & 3)) * hh;
                            live = kern::cone_item(x, y, z, I) != 0.0f;
                        }
                        test_steps += test_live;
                        exact_steps += live;
                        if (live && !test_live) ++wrong;
                    }
                }
                ++nz_hist[std::min(nzb, 16)];
            }
        }
        std::printf("  %zu items in the pairs (%.2f per pair); %.1f%% of item steps zero on all 16 voxels; pairs by items non-zero on the brick:",
                    items, double(items) / std::max<size_t>(1, sf.row_list.size()), 100.0 * zero_steps / std::max<size_t>(1, item_steps));
        for (int k = 0; k < 5; ++k) std::printf(" %d:%zu", k, nz_hist[k]);
        std::printf("\n  2x2x4 steps: %zu item-steps live by the cull test, %zu live exactly (%.1f%% of the test's), %zu live but culled\n",
                    test_steps, exact_steps, 100.0 * exact_steps / std::max<size_t>(1, test_steps), wrong);
    }
    // Interleaved: every model's whole kernel in turn, the minimum over the rounds, so
    // that the ratios see the same machine load.
    std::vector<std::string> names;
    std::vector<model::FieldProgram> progs;
    std::vector<compute::SparseField> fields;
    std::stringstream ms2(models_arg);
    for (std::string m; std::getline(ms2, m, ',');) {
        nlohmann::json doc;
        doc["skeleton"] = nlohmann::json::parse(skel);
        if (m == "blobtree-full") doc["model"] = {{"type", "blobtree"}, {"junction", "ridge"}, {"bend", 15}};
        else if (m == "blobtree-ridge") doc["model"] = {{"type", "blobtree"}, {"junction", "ridge"}};
        else if (m == "blobtree-bend") doc["model"] = {{"type", "blobtree"}, {"bend", 15}};
        else doc["model"] = {{"type", m}};
        doc["mesh"] = {{"voxel_size", voxel}};
        auto sp = spec::parse_text(doc.dump());
        names.push_back(m);
        progs.push_back(model::build(Skeleton::from_spec(sp), sp.model));
        fields.push_back(compute::evaluate(*rt, progs.back(), voxel));
    }
    for (size_t i = 0; i < names.size(); ++i) {
        std::vector<float> a, b;
        run(*rt, progs[i], fields[i], fields[i].row_begin, fields[i].row_list, 1, 0, &a);
        run(*rt, progs[i], fields[i], fields[i].row_begin, fields[i].row_list, 1, 1, &b);
        size_t diff = 0;
        double worst = 0;
        for (size_t v = 0; v < a.size(); ++v)
            if (a[v] != b[v]) ++diff, worst = std::max(worst, double(std::fabs(a[v] - b[v])));
        std::printf("%s: step culling changes %zu of %zu values (max %.3g)\n", names[i].c_str(), diff, a.size(), worst);
        // evaluated bricks by what they turned out to hold: the surface (both signs), only
        // outside (> 0) or only inside values
        size_t crossing = 0, outside = 0, inside = 0;
        for (size_t b0 = 0; b0 + 512 <= b.size(); b0 += 512) {
            bool pos = false, neg = false;
            for (size_t v = b0; v < b0 + 512; ++v) (b[v] > 0 ? pos : neg) = true;
            crossing += pos && neg;
            outside += pos && !neg;
            inside += neg && !pos;
        }
        std::printf("  evaluated bricks: %zu hold the surface, %zu only outside values, %zu only inside\n", crossing, outside,
                    inside);
    }
    std::optional<cl::Program> alt;
    if (const char* path = std::getenv("PROBE_ALT")) {
        std::ifstream af(path);
        std::stringstream as;
        as << af.rdbuf();
        std::string dir = path;
        dir = dir.substr(0, dir.find_last_of('/') + 1);
        alt.emplace(rt->context(), as.str());
        try {
            alt->build({rt->device()}, ("-cl-std=CL1.2 -I " + (dir.empty() ? std::string(".") : dir)).c_str());
        } catch (const cl::Error&) {
            std::fprintf(stderr, "PROBE_ALT build failed:\n%s\n", alt->getBuildInfo<CL_PROGRAM_BUILD_LOG>(rt->device()).c_str());
            return 1;
        }
        for (size_t i = 0; i < names.size(); ++i) {
            std::vector<float> a, b;
            run(*rt, progs[i], fields[i], fields[i].row_begin, fields[i].row_list, 1, 1, &a);
            run(*rt, progs[i], fields[i], fields[i].row_begin, fields[i].row_list, 1, 1, &b, &*alt);
            size_t diff = 0;
            double worst = 0;
            for (size_t v = 0; v < a.size(); ++v)
                if (a[v] != b[v]) ++diff, worst = std::max(worst, double(std::fabs(a[v] - b[v])));
            std::printf("%s: alt kernel changes %zu of %zu values (max %.3g)\n", names[i].c_str(), diff, a.size(), worst);
        }
    }
    const int variants = alt ? 2 : 1;
    std::vector<double> best[2][2];
    for (auto& v : best) v[0] = v[1] = std::vector<double>(names.size(), 1e30);
    // per-round ratios to the same round's first model (culling on): adjacent in time, so
    // they cancel the machine's slow drifts; their median is the steadier figure
    std::vector<std::vector<double>> ratios(2 * names.size());
    for (int r = 0; r < 3 * repeat; ++r)
        for (int cull : {0, 1}) {
            double first = 0;
            for (size_t i = 0; i < names.size(); ++i)
                for (int a = 0; a < variants; ++a)
                    if (cull || !std::getenv("PROBE_CULL_ONLY")) {
                        const double t = run(*rt, progs[i], fields[i], fields[i].row_begin, fields[i].row_list, 1, cull,
                                             nullptr, a ? &*alt : nullptr);
                        best[a][cull][i] = std::min(best[a][cull][i], t);
                        if (cull && i == 0 && a == 0) first = t;
                        if (cull) ratios[a * names.size() + i].push_back(t / first);
                    }
        }
    for (int a = 0; a < variants; ++a)
        for (int cull : {0, 1}) {
            if (!cull && std::getenv("PROBE_CULL_ONLY")) continue;
            std::printf("\n%sinterleaved, step culling %s, min of %d rounds:", a ? "alt kernel, " : "", cull ? "on" : "off",
                        3 * repeat);
            for (size_t i = 0; i < names.size(); ++i)
                std::printf("  %s %.2f ms (x%.2f)", names[i].c_str(), best[a][cull][i], best[a][cull][i] / best[0][cull][0]);
            std::printf("\n");
            if (!cull) continue;
            std::printf("%smedian of per-round ratios:", a ? "alt kernel, " : "");
            for (size_t i = 0; i < names.size(); ++i)
                std::printf("  %s x%.3f", names[i].c_str(), median(ratios[a * names.size() + i]));
            std::printf("\n");
        }
    return 0;
}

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
// --trace-sweep renders the wood's views (render_impostor, no leaves, the impostor's ball)
// at grids of 64 to 160 cells and prints the trace's rows, terms a row, evaluations a
// traced ray, the rays stopped by the evaluation cap, and how each atlas differs from the
// 64-cell one.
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
#include "preview/preview.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"

using namespace cambium;

namespace {
void write(const std::string& path, const std::vector<uint8_t>& b) {
    std::ofstream f(path, std::ios::binary);
    f.write(reinterpret_cast<const char*>(b.data()), std::streamsize(b.size()));
}
// --compare-splats: the atlas with every leaf rasterised (splat_px 0) against the atlas
// with leaves splatted below several sizes: composite thread time, and how the atlases
// agree (coverage IoU, the covered count, the mean coverage difference over 4 x 4 blocks
// (a texel of the 32 px mip), and over the pixels covered in both: colour, normal, depth).
// What one impostor of spec s is rendered from: its program, leaves, bounding sphere and
// the atlas options o.
struct Setup {
    model::FieldProgram prog;
    TriMesh leaves;
    preview::Dir c;
    double r = 0;
    preview::ImpostorParams p;
};
Setup setup_for(const Engine& eng, const spec::TreeSpec& s, const spec::Impostor& o) {
    Setup u{model::build(Skeleton::from_spec(s), s.model), eng.impostor_leaves(s), {}, 0, {}};
    preview::impostor_sphere(u.prog, u.leaves, u.c, u.r);
    u.p.views = o.views;
    u.p.resolution = o.resolution;
    u.p.base = {uint8_t(s.preview.color[0]), uint8_t(s.preview.color[1]), uint8_t(s.preview.color[2])};
    return u;
}

void compare_splats(const Engine& eng, const spec::TreeSpec& s, const spec::Impostor& o) {
    Setup u = setup_for(eng, s, o);
    const model::FieldProgram& prog = u.prog;
    const TriMesh& leaves = u.leaves;
    const preview::Dir c = u.c;
    const double r = u.r;
    preview::ImpostorParams& p = u.p;
    std::printf("compare splats: %zu leaf triangles\n", leaves.triangle_count());
    p.splat_px = 0;
    const preview::ImpostorAtlas ref = preview::render_impostor(eng.runtime(), prog, leaves, c, r, p);
    std::printf("  splat_px 0 (every triangle): composite %.0f ms (thread time), %zu triangles, coverage %.4f\n",
                ref.composite_ms, ref.leaf_triangles, ref.coverage);
    const size_t S = size_t(ref.size);
    auto agree = [&](const char* what, const preview::ImpostorAtlas& a) {
        size_t both = 0, either = 0, n_ref = 0, n_a = 0, col8 = 0, nrm8 = 0, dep4 = 0;
        double dcol = 0, dnrm = 0, ddep = 0;
        for (size_t q = 0; q < S * S; ++q) {
            const bool x = ref.color[4 * q + 3] == 255, y = a.color[4 * q + 3] == 255;
            n_ref += x;
            n_a += y;
            either += x || y;
            if (!(x && y)) continue;
            ++both;
            int cw = 0, nw = 0;
            for (int k = 0; k < 3; ++k) {
                const int dc = std::abs(int(ref.color[4 * q + k]) - int(a.color[4 * q + k]));
                const int dn = std::abs(int(ref.normal_depth[4 * q + k]) - int(a.normal_depth[4 * q + k]));
                dcol += dc;
                dnrm += dn;
                cw = std::max(cw, dc);
                nw = std::max(nw, dn);
            }
            const int dd = std::abs(int(ref.normal_depth[4 * q + 3]) - int(a.normal_depth[4 * q + 3]));
            ddep += dd;
            col8 += cw <= 8;
            nrm8 += nw <= 8;
            dep4 += dd <= 4;
        }
        // the 32 px mip (two halvings, what a viewer reads from 4x the distance): mean
        // |difference| of alpha, colour and normal over the texels either covers at all
        const preview::ImpostorAtlas mr = preview::halve_atlas(preview::halve_atlas(ref));
        const preview::ImpostorAtlas ma = preview::halve_atlas(preview::halve_atlas(a));
        double m_alpha = 0, m_col = 0, m_nrm = 0;
        size_t m_n = 0;
        for (size_t q = 0; q < size_t(mr.size) * size_t(mr.size); ++q) {
            if (!mr.color[4 * q + 3] && !ma.color[4 * q + 3]) continue;
            ++m_n;
            m_alpha += std::abs(int(mr.color[4 * q + 3]) - int(ma.color[4 * q + 3]));
            for (int k = 0; k < 3; ++k) {
                m_col += std::abs(int(mr.color[4 * q + k]) - int(ma.color[4 * q + k])) / 3.0;
                m_nrm += std::abs(int(mr.normal_depth[4 * q + k]) - int(ma.normal_depth[4 * q + k])) / 3.0;
            }
        }
        std::printf("  %s: composite %.0f ms (thread time), %zu splats + %zu triangles; covered %zu vs %zu (%+.2f%%), "
                    "IoU %.3f; covered in both: colour within 8 %.3f (mean %.2f), normal within 8 %.3f (mean %.2f), "
                    "depth within 4 %.3f (mean %.2f); 32 px mip (%zu texels): mean |d| alpha %.2f, colour %.2f, normal %.2f\n",
                    what, a.composite_ms, a.leaf_splats, a.leaf_triangles, n_a, n_ref,
                    100.0 * (double(n_a) - double(n_ref)) / double(n_ref), double(both) / double(either),
                    double(col8) / double(both), dcol / (3.0 * double(both)), double(nrm8) / double(both),
                    dnrm / (3.0 * double(both)), double(dep4) / double(both), ddep / double(both), m_n, m_alpha / double(m_n),
                    m_col / double(m_n), m_nrm / double(m_n));
    };
    {
        // the noise floor: the same rasterisation with the ball's centre moved a quarter
        // pixel along the zenith view's right (every view's picture moves by <= 1/4 px)
        p.splat_px = 0;
        const double q = 0.25 * 2 * r / double(p.resolution);
        const preview::ImpostorAtlas a = preview::render_impostor(eng.runtime(), prog, leaves, {c[0] + q, c[1], c[2]}, r, p);
        agree("every triangle, centre moved 1/4 px", a);
    }
    for (double px : {2.0, 3.0, 4.0}) {
        p.splat_px = px;
        char what[64];
        std::snprintf(what, sizeof what, "splat_px %.0f", px);
        agree(what, preview::render_impostor(eng.runtime(), prog, leaves, c, r, p));
    }
}

// --png-sweep: the atlas and its mips (as run_impostor makes them) encoded with several
// preview::PngOptions, one image after another on one thread: bytes and milliseconds.
void sweep_png(const Engine& eng, const spec::TreeSpec& s, const spec::Impostor& o) {
    Setup u = setup_for(eng, s, o);
    const model::FieldProgram& prog = u.prog;
    const TriMesh& leaves = u.leaves;
    const preview::Dir c = u.c;
    const double r = u.r;
    preview::ImpostorParams& p = u.p;
    std::vector<preview::ImpostorAtlas> atlases{preview::render_impostor(eng.runtime(), prog, leaves, c, r, p)};
    while (atlases.back().resolution / 2 >= spec::kImpostorMipMin) atlases.push_back(preview::halve_atlas(atlases.back()));
    struct Opt {
        const char* name;
        preview::PngOptions o;
    };
    const Opt opts[] = {{"level 6, adaptive filters (before)", {6, 0, -1}}, {"level 9, adaptive", {9, 0, -1}},
                        {"level 3, adaptive", {3, 0, -1}},   {"level 2, adaptive", {2, 0, -1}},
                        {"level 1, adaptive", {1, 0, -1}},   {"level 6, Paeth", {6, 0, 4}},
                        {"level 3, Paeth", {3, 0, 4}},       {"level 1, Paeth", {1, 0, 4}},
                        {"level 1, Sub", {1, 0, 1}},         {"level 1, Up", {1, 0, 2}},
                        {"level 6, RLE, adaptive", {6, 3, -1}}, {"level 6, RLE, Paeth", {6, 3, 4}},
                        {"level 2, Up", {2, 0, 2}}, {"level 3, Up", {3, 0, 2}},
                        {"level 6, RLE, Up", {6, 3, 2}}, {"level 6, RLE, Sub", {6, 3, 1}}};
    for (int pass = 0; pass < 2; ++pass)
    for (const Opt& x : opts) {
        size_t full = 0, mips = 0;
        const auto t0 = std::chrono::steady_clock::now();
        for (size_t k = 0; k < atlases.size(); ++k)
            for (const auto* img : {&atlases[k].color, &atlases[k].normal_depth}) {
                const size_t b = preview::encode_png_rgba(atlases[k].size, atlases[k].size, *img, x.o).size();
                (k ? mips : full) += b;
            }
        const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        std::printf("  png %-36s: %4.0f ms (one thread, %zu images), atlas %zu B, mips %zu B, all %zu B\n", x.name, ms,
                    2 * atlases.size(), full, mips, full + mips);
    }
}

}  // namespace

int main(int argc, char** argv) {
    std::string text = R"({"species": "white-oak", "seed": 3})", out;
    spec::Impostor o;
    int repeat = 3;
    bool sweep = false, compare = false, png_sweep = false, trace_sweep = false;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--spec" && i + 1 < argc) text = argv[++i];
        else if (a == "--views" && i + 1 < argc) o.views = std::atoi(argv[++i]);
        else if (a == "--resolution" && i + 1 < argc) o.resolution = std::atoi(argv[++i]);
        else if (a == "--repeat" && i + 1 < argc) repeat = std::max(1, std::atoi(argv[++i]));
        else if (a == "--out" && i + 1 < argc) out = argv[++i];
        else if (a == "--grid-sweep") sweep = true;
        else if (a == "--compare-splats") compare = true;
        else if (a == "--png-sweep") png_sweep = true;
        else if (a == "--trace-sweep") trace_sweep = true;
        else {
            std::fprintf(stderr, "usage: bench_impostor [--spec JSON] [--views N] [--resolution PX] [--repeat R] [--out PREFIX] [--grid-sweep] [--compare-splats] [--png-sweep] [--trace-sweep]\n");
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
    if (sweep) {
        // the fixed cost of one trace call: 64 views of 8 x 8 pixels on the impostor's grid
        const Skeleton sk = Skeleton::from_spec(s);
        const model::FieldProgram prog = model::build(sk, s.model);
        preview::Dir c;
        double r;
        preview::impostor_sphere(prog, TriMesh{}, c, r);
        preview::TraceView v = preview::impostor_trace_view(2, 3, 8, o.resolution, c, r);
        v.width = v.height = 8;  // the same pixel: a ball 8 / resolution the size
        v.frame_radius = r * 8.0 / double(o.resolution);
        v.grid_cells = 64;
        const preview::TraceIndex ix = preview::build_trace_index(prog, 64, 1.0 / preview::trace_frame(prog, v).scale);
        const auto t0 = std::chrono::steady_clock::now();
        for (int k = 0; k < 64; ++k) (void)preview::trace(eng->runtime(), prog, v, nullptr, nullptr, nullptr, &ix);
        std::printf("  64 traces of 8 x 8 pixels on the impostor's grid: %.1f ms\n",
                    std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    if (trace_sweep) {
        // the wood's 64 views (render_impostor, no leaves) at several grids: where the
        // trace's time goes (rows, terms a row, evaluations a traced ray) and how the
        // atlases differ from the 64-cell grid's (pixels whose coverage differs, bytes)
        const Skeleton sk = Skeleton::from_spec(s);
        const model::FieldProgram prog = model::build(sk, s.model);
        preview::Dir c;
        double r;
        preview::impostor_sphere(prog, TriMesh{}, c, r);
        std::printf("trace sweep: the wood's ball: centre (%.9g, %.9g, %.9g), radius %.9g\n", c[0], c[1], c[2], r);
        preview::impostor_sphere(prog, eng->impostor_leaves(s), c, r);
        std::printf("trace sweep: with the leaves (the impostor's): centre (%.9g, %.9g, %.9g), radius %.9g\n", c[0], c[1], c[2], r);
        preview::ImpostorParams p;
        p.views = o.views;
        p.resolution = o.resolution;
        std::vector<uint8_t> ref_c, ref_n;
        std::printf("trace sweep: %zu primitives, model %s\n", prog.size(), prog.is_distance() ? "min-combined" : "summed");
        for (int g : {64, 64, 96, 128, 160}) {
            p.grid_cells = g;
            const auto t0 = std::chrono::steady_clock::now();
            const preview::ImpostorAtlas a = preview::render_impostor(eng->runtime(), prog, TriMesh{}, c, r, p);
            const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
            const preview::TraceIndex ix = preview::build_trace_index(prog, g, 2 * r / o.resolution);
            size_t cov = 0, dc = 0, dn = 0;
            int maxc = 0, maxn = 0;
            if (ref_c.empty()) ref_c = a.color, ref_n = a.normal_depth;
            for (size_t q = 0; q < a.color.size() / 4; ++q) {
                cov += (a.color[4 * q + 3] != 0) != (ref_c[4 * q + 3] != 0);
                if (a.color[4 * q + 3] && ref_c[4 * q + 3]) {
                    for (int k = 0; k < 3; ++k) maxc = std::max(maxc, std::abs(int(a.color[4 * q + k]) - int(ref_c[4 * q + k])));
                    for (int k = 0; k < 4; ++k) maxn = std::max(maxn, std::abs(int(a.normal_depth[4 * q + k]) - int(ref_n[4 * q + k])));
                    for (int k = 0; k < 3; ++k) dc += a.color[4 * q + k] != ref_c[4 * q + k];
                    for (int k = 0; k < 4; ++k) dn += a.normal_depth[4 * q + k] != ref_n[4 * q + k];
                }
            }
            std::printf("  grid %3d: %.0f ms (index %.0f, kernel %.0f), rows %zu, %.1f terms a row, %llu rays traced, "
                        "%.1f evals a traced ray, %llu hits, %llu capped; vs 64: coverage differs at %zu px, colour bytes %zu (max %d), "
                        "normal/depth bytes %zu (max %d)\n",
                        g, ms, a.trace.index_ms, a.trace.kernel_ms, ix.begin.size() - 2,
                        double(ix.list.size()) / double(std::max<size_t>(1, ix.begin.size() - 2)),
                        (unsigned long long)a.rays_traced, double(a.trace.steps) / double(std::max<uint64_t>(1, a.rays_traced)),
                        (unsigned long long)a.trace.hits, (unsigned long long)a.trace.capped, cov, dc, maxc, dn, maxn);
        }
    }
    if (compare) compare_splats(*eng, s, o);
    if (png_sweep) sweep_png(*eng, s, o);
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
        size_t mip_bytes = 0;
        for (const auto& m : res.mips) mip_bytes += m.color_png.size() + m.normal_depth_png.size();
        const auto& b = res.breakdown;
        std::printf("  encode: leaves placed %.0f, splat index %.0f, composite %.0f (thread time; %zu splats, %zu "
                    "triangles over the views), assembly %.0f, mips %.0f, PNGs %.0f ms (wall); mips %zu B; rays traced %llu\n",
                    b.leaves_ms, b.splat_index_ms, b.composite_ms, b.leaf_splats, b.leaf_triangles, b.assemble_ms,
                    b.mips_ms, b.png_ms, mip_bytes, (unsigned long long)b.rays_traced);
        if (k == 0 && !out.empty()) {
            write(out + "-color.png", res.color_png);
            write(out + "-normal_depth.png", res.normal_depth_png);
            write(out + "-quad.glb", res.quad_glb);
        }
    }
    std::printf("median total %.0f ms over %d runs\n", bench::median(totals), repeat);
    return 0;
}

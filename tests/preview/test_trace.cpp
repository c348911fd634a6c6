// Preview by ray marching (server/preview/trace.hpp, kernels/render.cl): the device kernel
// against the host reference over the same math, and the picture against the skeleton it
// came from (silhouette inside and outside bounds), for the summed BlobTree and the
// min-combined cone blend, on the two-branch example and seeded random trees.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>

#include "compute/runtime.hpp"
#include "kernels/field_host.h"
#include "model/field_program.hpp"
#include "preview/trace.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"
#include "support/png_decode.hpp"
#include "support/random_tree.hpp"

using namespace cambium;
using preview::Image;
using preview::Rgb;
using preview::TraceView;

namespace {

std::shared_ptr<compute::Runtime> runtime() {
    static auto rt = compute::Runtime::create();
    return rt;
}

struct Tree {
    Skeleton sk;
    model::FieldProgram prog;
};

Tree build(nlohmann::json doc, const nlohmann::json& model) {
    doc["model"] = model.is_string() ? nlohmann::json{{"type", model}} : model;
    const auto s = spec::parse(doc);
    auto sk = Skeleton::from_spec(s);
    auto prog = model::build(sk, s.model);
    return {std::move(sk), std::move(prog)};
}

nlohmann::json two_branch() {
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/two-branch.json");
    std::stringstream ss;
    ss << f.rdbuf();
    return nlohmann::json::parse(ss.str());
}

nlohmann::json random_doc(uint64_t seed) {
    test::RandomTreeOptions o;
    o.internodes = 20;
    o.twig_radius = 0.05;
    return test::random_tree(seed, o);
}

bool is_hit(const Image& im, int x, int y, Rgb bg) { return im.at(x, y) != bg; }

double hit_fraction(const Image& im, Rgb bg) {
    size_t n = 0;
    for (int y = 0; y < im.height; ++y)
        for (int x = 0; x < im.width; ++x) n += is_hit(im, x, y, bg);
    return double(n) / (double(im.width) * im.height);
}

// 2D distance from (u, v) to the segment a-b, and the segment's parameter there.
double seg_dist(double u, double v, double ax, double ay, double bx, double by, double& t) {
    const double dx = bx - ax, dy = by - ay, l2 = dx * dx + dy * dy;
    t = l2 > 0 ? std::clamp(((u - ax) * dx + (v - ay) * dy) / l2, 0.0, 1.0) : 0.0;
    const double ex = u - (ax + t * dx), ey = v - (ay + t * dy);
    return std::sqrt(ex * ex + ey * ey);
}

struct Silhouette {
    size_t must = 0, missed = 0;  // pixels within 0.5 r of an axis, and those not hit
    size_t hits = 0, far = 0;     // hit pixels, and those farther than r + 2 px from all
    double worst = -1e9;          // largest (distance - r) over hits, pixels
};

// Every pixel centre whose ray passes within 0.5 r(t) of an internode's axis (t in
// [0.1, 0.9], where no tip or junction changes the nominal radius, and only where
// 0.5 r(t) is at least one pixel) must be a hit; no hit may lie farther than r(t) + 2
// pixels from every projected internode.
Silhouette silhouette(const Image& im, const Tree& tr, const TraceView& view, Rgb bg) {
    const auto f = preview::trace_frame(tr.prog, view);
    auto proj = [&](const std::array<double, 3>& p, double& u, double& v) {
        const double q[3] = {p[0] - f.centre[0], p[1] - f.centre[1], p[2] - f.centre[2]};
        u = 0.5 * im.width + f.scale * (q[0] * f.right[0] + q[1] * f.right[1] + q[2] * f.right[2]);
        v = 0.5 * im.height - f.scale * (q[0] * f.up[0] + q[1] * f.up[1] + q[2] * f.up[2]);
    };
    struct S {
        double ax, ay, bx, by, rb, rt;
    };
    std::vector<S> segs;
    for (const auto& n : tr.sk.internodes()) {
        S s;
        proj(n.start, s.ax, s.ay);
        proj(n.end, s.bx, s.by);
        s.rb = n.base_radius * f.scale;
        s.rt = n.tip_radius * f.scale;
        segs.push_back(s);
    }
    Silhouette r;
    for (int y = 0; y < im.height; ++y)
        for (int x = 0; x < im.width; ++x) {
            const double u = x + 0.5, v = y + 0.5;
            const bool hit = is_hit(im, x, y, bg);
            bool inner = false;
            double excess = 1e9;
            for (const S& s : segs) {
                double t;
                const double d = seg_dist(u, v, s.ax, s.ay, s.bx, s.by, t);
                const double rr = s.rb + t * (s.rt - s.rb);
                if (t >= 0.1 && t <= 0.9 && 0.5 * rr >= 1.0 && d < 0.5 * rr) inner = true;
                excess = std::min(excess, d - std::max(s.rb, s.rt));
            }
            r.must += inner;
            r.missed += inner && !hit;
            if (hit) {
                ++r.hits;
                r.far += excess > 2.0;
                r.worst = std::max(r.worst, excess);
            }
        }
    return r;
}

const char* kModels[] = {"blobtree", "cone-blend"};

// Models whose programs use every kind of term: plain cones (blobtree), Hart & Baker
// pairs (cone-blend), and PCM / bent-cone / EXPR terms (ridge junctions with bends).
const std::vector<nlohmann::json>& all_models() {
    static const std::vector<nlohmann::json> m = {
        {{"type", "blobtree"}},
        {{"type", "cone-blend"}},
        {{"type", "blobtree"}, {"junction", "ridge"}, {"bend", 20}},
    };
    return m;
}

// Brute force: does the ray of pixel (x, y) meet the surface? Samples every step along
// the whole ray through the whole program (no grid, no culling, no Lipschitz bound).
bool brute_hit(const model::FieldProgram& prog, const preview::TraceFrame& f, const TraceView& v, int x, int y,
               double radius, double step, const std::vector<uint32_t>& all) {
    double o[3];
    for (int k = 0; k < 3; ++k)
        o[k] = f.centre[k] + f.right[k] * (x + 0.5 - 0.5 * v.width) / f.scale +
               f.up[k] * (0.5 * v.height - y - 0.5) / f.scale - f.forward[k] * radius;
    for (double t = 0; t <= 2 * radius; t += step) {
        const float g = kern::program_field(float(o[0] + t * f.forward[0]), float(o[1] + t * f.forward[1]),
                                            float(o[2] + t * f.forward[2]), prog.prims.data(), all.data(), 0,
                                            uint32_t(all.size()), prog.combine, 1e30f);
        if (g <= 0) return true;
    }
    return false;
}

}  // namespace

TEST(Trace, RejectsBadViews) {
    const auto tr = build(two_branch(), "blobtree");
    TraceView v;
    v.width = 0;
    EXPECT_THROW(preview::trace_host(tr.prog, v), std::invalid_argument);
    v.width = 4097;
    EXPECT_THROW(preview::trace(*runtime(), tr.prog, v), std::invalid_argument);
    v = TraceView{};
    v.azimuth_deg = std::nan("");
    EXPECT_THROW(preview::trace_host(tr.prog, v), std::invalid_argument);
    v = TraceView{};
    v.elevation_deg = INFINITY;
    EXPECT_THROW(preview::trace(*runtime(), tr.prog, v), std::invalid_argument);
}

TEST(Trace, EmptyProgramIsBackground) {
    model::FieldProgram empty;
    TraceView v;
    v.width = 17;
    v.height = 9;
    preview::TraceStats st;
    std::vector<float> depth{1.0f};
    const Image im = preview::trace(*runtime(), empty, v, &st, &depth);
    ASSERT_EQ(depth.size(), 17u * 9u);
    for (float z : depth) EXPECT_EQ(z, INFINITY);
    EXPECT_EQ(im.width, 17);
    EXPECT_EQ(im.height, 9);
    EXPECT_EQ(hit_fraction(im, v.background), 0.0);
    EXPECT_EQ(st.hits, 0u);
}

// Device vs host on small images: the same pixels but for float rounding. Bound: hit
// masks differ on at most 1% of the hit pixels (+2: rays that graze the silhouette), and
// where both hit, every channel is within 6 and 99% of them within 2. Depths: finite
// exactly where the pixel shows the surface; where both hit, 99% within 0.05 pixel (both
// lie within half the final bracket, 1.5 h / 162 = 0.005 pixel at h = 0.5 pixel, of the
// same crossing; float rounding of t is some 1e-4 pixel here; the rest of the 0.05 is
// room for rays whose marches, rounded differently, bracket the crossing from other clear
// points), all within 2 pixels (a grazing ray may find its first crossing on another part
// of the surface, or, near a cell's exit, h later: DepthIsTheHitsDistance).
TEST(Trace, DeviceMatchesHost) {
    for (const auto& mj : all_models())
        for (int which = 0; which < 2; ++which) {
            const std::string ms = mj.dump();
            const char* m = ms.c_str();
            const auto tr = build(which == 0 ? two_branch() : random_doc(7), mj);
            TraceView v;
            v.width = 80;
            v.height = 72;
            v.azimuth_deg = 35 + 40 * which;
            preview::TraceStats sd, sh;
            std::vector<float> dd, dh, nd, nh;
            const Image dev = preview::trace(*runtime(), tr.prog, v, &sd, &dd, &nd);
            const Image host = preview::trace_host(tr.prog, v, &sh, &dh, &nh);
            ASSERT_EQ(nd.size(), size_t(3 * v.width * v.height));
            ASSERT_EQ(nh.size(), size_t(3 * v.width * v.height));
            // Normals (trace.hpp "Normals"): unit where the pixel hit, 0 where it missed, on
            // both; where both hit, 99% within 0.01 per component and all within 0.5 (a
            // grazing ray's hit may move along the surface by float rounding).
            size_t normal_bad = 0, normal_close = 0, normal_both = 0;
            double normal_worst = 0;
            for (size_t i = 0; i < dd.size(); ++i)
                for (const auto* n : {&nd, &nh}) {
                    const bool hit = std::isfinite(n == &nd ? dd[i] : dh[i]);
                    const double len = std::sqrt(double((*n)[3 * i]) * (*n)[3 * i] + double((*n)[3 * i + 1]) * (*n)[3 * i + 1] +
                                                 double((*n)[3 * i + 2]) * (*n)[3 * i + 2]);
                    normal_bad += hit ? std::fabs(len - 1) > 1e-4 : len != 0;
                }
            for (size_t i = 0; i < dd.size(); ++i) {
                if (!std::isfinite(dd[i]) || !std::isfinite(dh[i])) continue;
                ++normal_both;
                double w = 0;
                for (size_t k = 0; k < 3; ++k) w = std::max(w, std::fabs(double(nd[3 * i + k]) - nh[3 * i + k]));
                normal_worst = std::max(normal_worst, w);
                normal_close += w <= 0.01;
            }
            std::printf("trace normals device/host %s tree %d: %zu both hit, within 0.01: %.4f, worst %.4f\n", m, which,
                        normal_both, normal_both ? double(normal_close) / normal_both : 1.0, normal_worst);
            EXPECT_EQ(normal_bad, 0u) << m << " tree " << which;
            EXPECT_GE(double(normal_close), 0.99 * double(normal_both)) << m << " tree " << which;
            EXPECT_LE(normal_worst, 0.5) << m << " tree " << which;
            ASSERT_EQ(dd.size(), size_t(v.width * v.height));
            ASSERT_EQ(dh.size(), size_t(v.width * v.height));
            const double px = 1 / preview::trace_frame(tr.prog, v).scale;
            size_t mask_diff = 0, both = 0, close = 0, depth_close = 0, depth_mask = 0;
            int worst = 0;
            double worst_depth = 0;
            for (int y = 0; y < v.height; ++y)
                for (int x = 0; x < v.width; ++x) {
                    const bool a = is_hit(dev, x, y, v.background), b = is_hit(host, x, y, v.background);
                    const size_t i = size_t(y) * size_t(v.width) + size_t(x);
                    depth_mask += std::isfinite(dd[i]) != a;
                    depth_mask += std::isfinite(dh[i]) != b;
                    depth_mask += (!std::isfinite(dd[i]) && dd[i] != INFINITY) + (!std::isfinite(dh[i]) && dh[i] != INFINITY);
                    if (a != b) {
                        ++mask_diff;
                        continue;
                    }
                    if (!a) continue;
                    ++both;
                    const double dz = std::fabs(double(dd[i]) - double(dh[i])) / px;
                    worst_depth = std::max(worst_depth, dz);
                    depth_close += dz <= 0.05;
                    const Rgb p = dev.at(x, y), q = host.at(x, y);
                    const int d = std::max({std::abs(p.r - q.r), std::abs(p.g - q.g), std::abs(p.b - q.b)});
                    worst = std::max(worst, d);
                    close += d <= 2;
                }
            std::printf("trace device/host %s tree %d: hits %llu / %llu, mask differs %zu, worst channel %d, "
                        "within 2: %.4f, steps/ray %.2f / %.2f, %zu rows; depth: worst %.4f px, within 0.05 px "
                        "%.4f\n",
                        m, which, (unsigned long long)sd.hits, (unsigned long long)sh.hits, mask_diff, worst,
                        both ? double(close) / both : 1.0, double(sd.steps) / sd.rays, double(sh.steps) / sh.rays,
                        sd.rows, worst_depth, both ? double(depth_close) / both : 1.0);
            EXPECT_GT(sh.hits, 0u);
            EXPECT_LE(double(mask_diff), 0.01 * double(sh.hits) + 2) << m << " tree " << which;
            EXPECT_LE(worst, 6) << m << " tree " << which;
            EXPECT_GE(double(close), 0.99 * double(both)) << m << " tree " << which;
            EXPECT_EQ(sd.capped, 0u);
            EXPECT_EQ(depth_mask, 0u) << m << " tree " << which;
            EXPECT_GE(double(depth_close), 0.99 * double(both)) << m << " tree " << which;
            EXPECT_LE(worst_depth, 2.0) << m << " tree " << which;
        }
}

// The depth is the hit's distance along forward from the centre's plane (trace.hpp,
// "Depth"): the point of pixel (x, y) at that depth, built from trace_frame as the
// composite builds it, lies on the surface or at most h past its first crossing. The
// program's output (all terms, brute force) is not positive 0.05 pixel after it (the hit
// is within 1.5 h / 162 = 0.005 pixel of a crossing) and positive h + 0.05 pixel before it
// (the march takes a gap of up to h before a cell's exit as clear, so a crossing there is
// found at the next cell's entry), on all but 1% (+2) of the hits: rays that graze the
// surface may leave it again within 0.05 pixel. Most hits (85%) are within 0.05 pixel.
TEST(Trace, DepthIsTheHitsDistance) {
    for (const auto& mj : all_models())
        for (int which = 0; which < 2; ++which) {
            const auto tr = build(which == 0 ? two_branch() : random_doc(9), mj);
            TraceView v;
            v.width = 64;
            v.height = 64;
            v.azimuth_deg = 50 + 60 * which;
            v.elevation_deg = 25;
            std::vector<float> depth;
            preview::TraceStats st;
            const Image im = preview::trace(*runtime(), tr.prog, v, &st, &depth);
            const auto f = preview::trace_frame(tr.prog, v);
            std::vector<uint32_t> all;
            for (const auto& b : tr.prog.bounds) all.push_back(b.slot);
            auto g = [&](int x, int y, double z) {
                double q[3];
                for (int k = 0; k < 3; ++k)
                    q[k] = f.centre[k] + f.right[k] * (x + 0.5 - 0.5 * v.width) / f.scale +
                           f.up[k] * (0.5 * v.height - y - 0.5) / f.scale + f.forward[k] * z;
                return kern::program_field(float(q[0]), float(q[1]), float(q[2]), tr.prog.prims.data(), all.data(), 0,
                                           uint32_t(all.size()), tr.prog.combine, 1e30f);
            };
            const double d = 0.05 / f.scale, h = v.min_step_px / f.scale;
            size_t hits = 0, bad = 0, tight = 0;
            for (int y = 0; y < v.height; ++y)
                for (int x = 0; x < v.width; ++x) {
                    const float z = depth[size_t(y) * size_t(v.width) + size_t(x)];
                    EXPECT_EQ(std::isfinite(z), is_hit(im, x, y, v.background));
                    if (!std::isfinite(z)) continue;
                    ++hits;
                    const bool inside_after = g(x, y, z + d) <= 0;
                    bad += !(inside_after && g(x, y, z - h - d) > 0);
                    tight += inside_after && g(x, y, z - d) > 0;
                }
            std::printf("trace depth %s tree %d: %zu hits, %zu not within [crossing, crossing + h], %zu within 0.05 px\n",
                        mj.dump().c_str(), which, hits, bad, tight);
            EXPECT_EQ(hits, st.hits);
            EXPECT_GT(hits, 50u);
            EXPECT_LE(double(bad), 0.01 * double(hits) + 2) << mj.dump() << " tree " << which;
            EXPECT_GE(double(tight), 0.85 * double(hits)) << mj.dump() << " tree " << which;
        }
}

// The image shows the tree: its silhouette against the skeleton's projection, and the
// covered fraction within bounds, for both models on the two-branch tree and seeded
// random trees.
TEST(Trace, SilhouetteMatchesSkeleton) {
    for (const char* m : kModels)
        for (int which = 0; which < 3; ++which) {
            const auto tr = build(which == 0 ? two_branch() : random_doc(uint64_t(which) * 11), m);
            TraceView v;
            v.width = 256;
            v.height = 256;
            v.azimuth_deg = 20 + 50 * which;
            v.elevation_deg = 10 + 10 * which;
            preview::TraceStats st;
            const Image im = preview::trace(*runtime(), tr.prog, v, &st);
            const double frac = hit_fraction(im, v.background);
            const Silhouette s = silhouette(im, tr, v, v.background);
            std::printf("trace %s tree %d: fraction %.4f, must-hit %zu missed %zu, hits %zu beyond r+2px %zu "
                        "(worst %.2f px), index %.1f ms, kernel %.1f ms, steps/ray %.2f\n",
                        m, which, frac, s.must, s.missed, s.hits, s.far, s.worst, st.index_ms, st.kernel_ms,
                        double(st.steps) / st.rays);
            EXPECT_GT(s.must, 100u);
            EXPECT_EQ(s.missed, 0u) << m << " tree " << which;
            EXPECT_EQ(s.far, 0u) << m << " tree " << which;
            EXPECT_GT(frac, 0.02) << m << " tree " << which;
            EXPECT_LT(frac, 0.6) << m << " tree " << which;
            // the default framing holds the whole tree: no hit on the border rows/columns
            for (int k = 0; k < v.width; ++k) {
                EXPECT_FALSE(is_hit(im, k, 0, v.background));
                EXPECT_FALSE(is_hit(im, k, v.height - 1, v.background));
                EXPECT_FALSE(is_hit(im, 0, k, v.background));
                EXPECT_FALSE(is_hit(im, v.width - 1, k, v.background));
            }
        }
}

// The march steps over no surface: every ray a brute-force march (steps of a quarter
// pixel over the whole program) finds hits, and no other, but for rays that graze the
// surface (at most 1% of the hits + 2: the brute force's own resolution).
TEST(Trace, NoSurfaceSkipped) {
    for (const auto& m : all_models())
        for (int which = 0; which < 2; ++which) {
            const auto tr = build(which == 0 ? two_branch() : random_doc(5), m);
            TraceView v;
            v.width = 48;
            v.height = 48;
            v.azimuth_deg = 60 + 30 * which;
            v.min_step_px = 0.1;  // finer than the brute force: any ray it hits, the march must
            const Image im = preview::trace(*runtime(), tr.prog, v);
            const auto f = preview::trace_frame(tr.prog, v);
            std::vector<uint32_t> all;
            for (const auto& b : tr.prog.bounds) all.push_back(b.slot);
            const auto ix = preview::build_trace_index(tr.prog, 0, 1 / f.scale);
            double radius = 0;
            for (int k = 0; k < 3; ++k) radius += (ix.hi[k] - ix.lo[k]) * (ix.hi[k] - ix.lo[k]);
            radius = 0.5 * std::sqrt(radius) * 1.01;
            size_t brute = 0, only_brute = 0, only_trace = 0;
            for (int y = 0; y < v.height; ++y)
                for (int x = 0; x < v.width; ++x) {
                    const bool b = brute_hit(tr.prog, f, v, x, y, radius, 0.25 / f.scale, all);
                    const bool t = is_hit(im, x, y, v.background);
                    brute += b;
                    only_brute += b && !t;
                    only_trace += t && !b;
                }
            std::printf("trace vs brute force %s tree %d: %zu brute hits, %zu only brute, %zu only traced\n",
                        m.dump().c_str(), which, brute, only_brute, only_trace);
            EXPECT_GT(brute, 20u);
            EXPECT_LE(double(only_brute), 0.01 * double(brute) + 2) << m.dump() << " tree " << which;
            EXPECT_LE(double(only_trace), 0.01 * double(brute) + 2) << m.dump() << " tree " << which;
        }
}

// The empty-space jumps are safe: an empty cell's distance k means every cell within
// k - 1 of it on every axis is empty too (checked by brute force).
TEST(Trace, EmptyCellDistancesAreSafe) {
    for (const auto& m : all_models()) {
        const auto tr = build(random_doc(3), m);
        const auto ix = preview::build_trace_index(tr.prog, 24, 0.01);
        const int nx = ix.dims[0], ny = ix.dims[1], nz = ix.dims[2];
        auto at = [&](int x, int y, int z) { return ix.cells[size_t(x) + size_t(nx) * (size_t(y) + size_t(ny) * size_t(z))]; };
        size_t bad = 0, jumps = 0, rows = 0;
        for (int z = 0; z < nz; ++z)
            for (int y = 0; y < ny; ++y)
                for (int x = 0; x < nx; ++x) {
                    const uint32_t c = at(x, y, z);
                    if (!(c & 0x80000000u)) {
                        ++rows;
                        EXPECT_LT(c, ix.begin.size() - 1);
                        continue;
                    }
                    const int k = int(c & 0xFFFFu);
                    EXPECT_GE(k, 1);
                    jumps += k > 1;
                    for (int dz = -(k - 1); dz <= k - 1; ++dz)
                        for (int dy = -(k - 1); dy <= k - 1; ++dy)
                            for (int dx = -(k - 1); dx <= k - 1; ++dx) {
                                const int X = x + dx, Y = y + dy, Z = z + dz;
                                if (X < 0 || Y < 0 || Z < 0 || X >= nx || Y >= ny || Z >= nz) continue;
                                bad += !(at(X, Y, Z) & 0x80000000u);
                            }
                }
        std::printf("trace index %s: %dx%dx%d cells, %zu rows, %zu cells with jumps\n", m.dump().c_str(), nx, ny, nz,
                    rows, jumps);
        EXPECT_EQ(bad, 0u);
        EXPECT_GT(rows, 0u);
        EXPECT_GT(jumps, 0u);
    }
}

// Shadow rays only darken: the same hits, no pixel brighter, some darker (the two-branch
// lateral shades the trunk under it with the light overhead).
TEST(Trace, ShadowsOnlyDarken) {
    for (const char* m : kModels) {
        const auto tr = build(two_branch(), m);
        TraceView v;
        v.width = 128;
        v.height = 128;
        v.light = {0.1f, 0.95f, 0.2f};
        v.shadows = false;
        const Image lit = preview::trace(*runtime(), tr.prog, v);
        v.shadows = true;
        const Image sh = preview::trace(*runtime(), tr.prog, v);
        size_t darker = 0, brighter = 0, mask = 0;
        for (int y = 0; y < v.height; ++y)
            for (int x = 0; x < v.width; ++x) {
                const Rgb a = lit.at(x, y), b = sh.at(x, y);
                mask += is_hit(lit, x, y, v.background) != is_hit(sh, x, y, v.background);
                brighter += b.r > a.r || b.g > a.g || b.b > a.b;
                darker += b.r < a.r;
            }
        std::printf("trace shadows %s: %zu pixels darker\n", m, darker);
        EXPECT_EQ(mask, 0u);
        EXPECT_EQ(brighter, 0u);
        EXPECT_GT(darker, 10u);
    }
}

TEST(Trace, PngDecodes) {
    const auto tr = build(two_branch(), "cone-blend");
    TraceView v;
    v.width = 64;
    v.height = 48;
    const Image im = preview::trace(*runtime(), tr.prog, v);
    const auto png = preview::encode_png(im);
    const Image back = test::decode_png(png);
    EXPECT_EQ(back.width, 64);
    EXPECT_EQ(back.height, 48);
    EXPECT_EQ(back.rgb, im.rgb);
}

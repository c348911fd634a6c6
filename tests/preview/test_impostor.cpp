// Octahedral impostors (server/preview/impostor.hpp): the hemi-octahedral mapping (round
// trips, the grid, the three-view blend), the views' framing, and the atlases against
// views traced on their own, on the device and by the host reference.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include "compute/runtime.hpp"
#include "model/field_program.hpp"
#include "preview/composite.hpp"
#include "preview/impostor.hpp"
#include "preview/trace.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"
#include "support/png_decode.hpp"
#include "support/random_tree.hpp"

using namespace cambium;
using preview::Dir;

namespace {

std::shared_ptr<compute::Runtime> runtime() {
    static auto rt = compute::Runtime::create();
    return rt;
}

double dot(const Dir& a, const Dir& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

model::FieldProgram program(uint64_t seed, const char* model) {
    test::RandomTreeOptions o;
    o.internodes = 16;
    o.twig_radius = 0.1;
    nlohmann::json doc = test::random_tree(seed, o);
    doc["model"] = {{"type", model}};
    const auto s = spec::parse(doc);
    return model::build(Skeleton::from_spec(s), s.model);
}

}  // namespace

// p -> d -> p and d -> p -> d over the square and the hemisphere; the documented corners,
// centre and border.
TEST(Impostor, HemiOctahedralRoundTrip) {
    std::mt19937_64 rng(5);
    std::uniform_real_distribution<double> U(0, 1);
    double worst_p = 0, worst_d = 0;
    for (int n = 0; n < 20000; ++n) {
        const std::array<double, 2> p{U(rng), U(rng)};
        const Dir d = preview::hemi_oct_decode(p);
        EXPECT_NEAR(dot(d, d), 1.0, 1e-12);
        EXPECT_GE(d[2], -1e-15);
        const auto q = preview::hemi_oct_encode(d);
        worst_p = std::max({worst_p, std::fabs(q[0] - p[0]), std::fabs(q[1] - p[1])});
        // a direction of the upper hemisphere, uniformly
        const double z = U(rng), phi = 2 * M_PI * U(rng), r = std::sqrt(1 - z * z);
        const Dir e{r * std::cos(phi), r * std::sin(phi), z};
        const Dir f = preview::hemi_oct_decode(preview::hemi_oct_encode(e));
        worst_d = std::max(worst_d, std::sqrt(std::max(0.0, 2 - 2 * dot(e, f))));
    }
    EXPECT_LT(worst_p, 1e-12);
    EXPECT_LT(worst_d, 1e-7);
    auto near = [](const Dir& a, const Dir& b) { return std::fabs(a[0] - b[0]) + std::fabs(a[1] - b[1]) + std::fabs(a[2] - b[2]) < 1e-12; };
    EXPECT_TRUE(near(preview::hemi_oct_decode({0.5, 0.5}), {0, 0, 1}));
    EXPECT_TRUE(near(preview::hemi_oct_decode({1, 1}), {1, 0, 0}));
    EXPECT_TRUE(near(preview::hemi_oct_decode({0, 1}), {0, -1, 0}));
    EXPECT_TRUE(near(preview::hemi_oct_decode({0, 0}), {-1, 0, 0}));
    EXPECT_TRUE(near(preview::hemi_oct_decode({1, 0}), {0, 1, 0}));
    for (double t = 0; t <= 1; t += 0.125)  // the border is the horizon
        for (const std::array<double, 2>& p : {std::array<double, 2>{t, 0}, {t, 1}, {0, t}, {1, t}})
            EXPECT_NEAR(preview::hemi_oct_decode(p)[2], 0.0, 1e-12);
    // below the horizon: clamped onto it
    EXPECT_NEAR(preview::hemi_oct_decode(preview::hemi_oct_encode({0.6, 0.0, -0.8}))[2], 0.0, 1e-12);
}

// Cell (i, j) -> direction -> nearest cell is (i, j) for every grid size; the blend of a
// direction reproduces its square point from the three views' grid points, with weights
// >= 0 summing to 1, and puts weight 1 on a view seen from its own direction.
TEST(Impostor, GridCellsRoundTripAndBlend) {
    for (int n : {2, 3, 4, 8, 9, 16, 31, 32}) {
        for (int j = 0; j < n; ++j)
            for (int i = 0; i < n; ++i) {
                const Dir d = preview::impostor_view_direction(i, j, n);
                const auto c = preview::impostor_nearest_view(d, n);
                EXPECT_EQ(c[0], i) << n;
                EXPECT_EQ(c[1], j) << n;
                const preview::ImpostorBlend b = preview::impostor_blend(d, n);
                double on_self = 0;
                for (int k = 0; k < 3; ++k)
                    if (b.view[size_t(k)][0] == i && b.view[size_t(k)][1] == j) on_self += b.weight[size_t(k)];
                EXPECT_NEAR(on_self, 1.0, 1e-9) << n << " " << i << " " << j;
            }
        std::mt19937_64 rng{uint64_t(n)};
        std::uniform_real_distribution<double> U(0, 1);
        for (int s = 0; s < 2000; ++s) {
            const double z = U(rng), phi = 2 * M_PI * U(rng), r = std::sqrt(1 - z * z);
            const Dir d{r * std::cos(phi), r * std::sin(phi), z};
            const preview::ImpostorBlend b = preview::impostor_blend(d, n);
            const auto p = preview::hemi_oct_encode(d);
            double sum = 0, px = 0, py = 0, best = -2;
            for (int k = 0; k < 3; ++k) {
                EXPECT_GE(b.weight[size_t(k)], -1e-12);
                sum += b.weight[size_t(k)];
                px += b.weight[size_t(k)] * b.view[size_t(k)][0] / double(n - 1);
                py += b.weight[size_t(k)] * b.view[size_t(k)][1] / double(n - 1);
                best = std::max(best, dot(d, preview::impostor_view_direction(b.view[size_t(k)][0], b.view[size_t(k)][1], n)));
            }
            EXPECT_NEAR(sum, 1.0, 1e-12);
            EXPECT_NEAR(px, p[0], 1e-9);
            EXPECT_NEAR(py, p[1], 1e-9);
            // the nearest view is among the three
            const auto c = preview::impostor_nearest_view(d, n);
            const double nearest = dot(d, preview::impostor_view_direction(c[0], c[1], n));
            EXPECT_GE(best, nearest - 1e-12);
        }
    }
}

// Every view's camera (trace_frame) is the contract's: forward -d, right and up as
// impostor_view_frame, the ball's centre, resolution / (2 radius) pixels per unit.
TEST(Impostor, ViewsShareTheSphereFraming) {
    const model::FieldProgram prog = program(3, "blobtree");
    Dir c;
    double r;
    ASSERT_TRUE(preview::impostor_sphere(prog, TriMesh{}, c, r));
    for (int n : {3, 8})
        for (int j = 0; j < n; ++j)
            for (int i = 0; i < n; ++i) {
                const preview::TraceView v = preview::impostor_trace_view(i, j, n, 64, c, r);
                const preview::TraceFrame f = preview::trace_frame(prog, v);
                const Dir d = preview::impostor_view_direction(i, j, n);
                Dir right, up;
                preview::impostor_view_frame(d, right, up);
                for (size_t k = 0; k < 3; ++k) {
                    EXPECT_NEAR(f.forward[k], -d[k], 1e-9) << i << " " << j;
                    EXPECT_NEAR(f.right[k], right[k], 1e-9) << i << " " << j;
                    EXPECT_NEAR(f.up[k], up[k], 1e-9) << i << " " << j;
                    EXPECT_NEAR(f.centre[k], c[k], 1e-6);
                }
                EXPECT_NEAR(f.scale, 64 / (2 * r), 1e-9 * f.scale);
            }
}

// The atlas against previews of the same views traced on their own, tile by tile, from
// the documented TraceView (azimuth atan2(d.x, -d.y), elevation asin(d.z), sphere framing):
//  * on the device: the same bytes (the atlas is those traces, placed);
//  * by the host reference (trace_host): coverage (alpha vs hit) agrees on all but 1% of
//    the covered pixels (+2 per tile), 99% of the pixels covered in both have each colour
//    channel within 2 levels, normals within 2 levels, depth within 1 level.
TEST(Impostor, AtlasMatchesTracedViews) {
    for (const char* model : {"blobtree", "cone-blend"}) {
        const model::FieldProgram prog = program(11, model);
        Dir c;
        double r;
        ASSERT_TRUE(preview::impostor_sphere(prog, TriMesh{}, c, r));
        preview::ImpostorParams p;
        p.views = 4;
        p.resolution = 32;
        p.y_up = false;
        const preview::ImpostorAtlas a = preview::render_impostor(*runtime(), prog, TriMesh{}, c, r, p);
        ASSERT_EQ(a.size, 128);
        ASSERT_EQ(a.color.size(), 128u * 128u * 4u);
        size_t border = 0, covered = 0, device_diff = 0, mask_diff = 0, both = 0, color_close = 0, normal_close = 0, depth_close = 0;
        for (int j = 0; j < p.views; ++j)
            for (int i = 0; i < p.views; ++i) {
                const Dir d = preview::impostor_view_direction(i, j, p.views);
                preview::TraceView v;
                v.width = v.height = p.resolution;
                v.azimuth_deg = (d[0] == 0 && d[1] == 0) ? 0 : std::atan2(d[0], -d[1]) * 180 / M_PI;
                v.elevation_deg = std::asin(d[2]) * 180 / M_PI;
                v.margin = 0;
                v.use_frame = true;
                for (size_t k = 0; k < 3; ++k) v.frame_lo[k] = v.frame_hi[k] = float(c[k]);
                v.frame_radius = r;
                v.grid_cells = p.grid_cells;  // the impostor's one grid
                v.ambient = 1;
                v.specular = 0;
                v.shadows = false;
                v.background = {0, 0, 0};
                std::vector<float> dd, nd, dh, nh;
                const preview::Image dev = preview::trace(*runtime(), prog, v, nullptr, &dd, &nd);
                const preview::Image host = preview::trace_host(prog, v, nullptr, &dh, &nh);
                for (int y = 0; y < p.resolution; ++y)
                    for (int x = 0; x < p.resolution; ++x) {
                        const size_t q = size_t(y) * size_t(p.resolution) + size_t(x);
                        const size_t o = (size_t(j * p.resolution + y) * size_t(a.size) + size_t(i * p.resolution + x)) * 4;
                        const bool in_atlas = a.color[o + 3] == 255;
                        EXPECT_TRUE(a.color[o + 3] == 0 || in_atlas);
                        covered += in_atlas;
                        // the ball holds the tree: nothing on a tile's border
                        if (x == 0 || y == 0 || x == p.resolution - 1 || y == p.resolution - 1) border += in_atlas;
                        device_diff += in_atlas != std::isfinite(dd[q]);
                        if (in_atlas)
                            for (size_t k = 0; k < 3; ++k) device_diff += a.color[o + k] != dev.rgb[3 * q + k];
                        const bool hh = std::isfinite(dh[q]);
                        mask_diff += in_atlas != hh;
                        if (!in_atlas || !hh) continue;
                        ++both;
                        int cw = 0, nw = 0;
                        for (size_t k = 0; k < 3; ++k) {
                            cw = std::max(cw, std::abs(int(a.color[o + k]) - int(host.rgb[3 * q + k])));
                            const int want = int(std::lround(255 * (double(nh[3 * q + k]) + 1) / 2));
                            nw = std::max(nw, std::abs(int(a.normal_depth[o + k]) - want));
                        }
                        const int dz = int(std::lround(std::clamp(255 * (double(dh[q]) + r) / (2 * r), 0.0, 255.0)));
                        color_close += cw <= 2;
                        normal_close += nw <= 2;
                        depth_close += std::abs(int(a.normal_depth[o + 3]) - dz) <= 1;
                    }
            }
        std::printf("impostor atlas %s: %zu covered of %d, device tiles differ at %zu, host: coverage differs at %zu, "
                    "colour within 2 levels %.4f, normals within 2 %.4f, depth within 1 %.4f (of %zu)\n",
                    model, covered, a.size * a.size, device_diff, mask_diff, double(color_close) / double(both),
                    double(normal_close) / double(both), double(depth_close) / double(both), both);
        EXPECT_GT(covered, 500u);
        EXPECT_EQ(border, 0u) << model;
        EXPECT_NEAR(a.coverage, double(covered) / double(a.size * a.size), 1e-12);
        EXPECT_EQ(device_diff, 0u) << model;
        EXPECT_LE(double(mask_diff), 0.01 * double(covered) + 2.0 * p.views * p.views) << model;
        EXPECT_GE(double(color_close), 0.99 * double(both)) << model;
        EXPECT_GE(double(normal_close), 0.99 * double(both)) << model;
        EXPECT_GE(double(depth_close), 0.99 * double(both)) << model;
    }
}

// Leaves: a leaf triangle in front of the wood is drawn into every tile it covers with its
// colour, its normal (towards the viewer) and its depth; the uncovered pixels next to the
// silhouette take their neighbours' colour and depth (dilation) with alpha 0; the PNG of the atlas
// decodes to its bytes.
TEST(Impostor, LeavesAndDilation) {
    const model::FieldProgram prog = program(4, "blobtree");
    Dir c;
    double r;
    ASSERT_TRUE(preview::impostor_sphere(prog, TriMesh{}, c, r));
    // a horizontal triangle above the tree, seen from every upper direction
    TriMesh leaf;
    std::array<double, 3> lo, hi;
    ASSERT_TRUE(preview::trace_box(prog, lo, hi));
    const float top = float(hi[2] + 0.05 * r), s = float(0.3 * r);
    leaf.positions = {float(c[0]) - s, float(c[1]) - s, top, float(c[0]) + s, float(c[1]) - s, top,
                      float(c[0]), float(c[1]) + s, top};
    leaf.indices = {0, 1, 2};
    leaf.colors = {10, 200, 30, 10, 200, 30, 10, 200, 30};
    Dir c2;
    double r2;
    ASSERT_TRUE(preview::impostor_sphere(prog, leaf, c2, r2));
    EXPECT_GE(r2, r);
    preview::ImpostorParams p;
    p.views = 3;
    p.resolution = 32;
    const preview::ImpostorAtlas a = preview::render_impostor(*runtime(), prog, leaf, c2, r2, p);
    // the zenith view (1, 1) looks straight down on the leaf: its tile's centre is the leaf
    const size_t cx = size_t(p.resolution + p.resolution / 2), cy = cx;
    const size_t o = (cy * size_t(a.size) + cx) * 4;
    EXPECT_EQ(a.color[o + 0], 10);
    EXPECT_EQ(a.color[o + 1], 200);
    EXPECT_EQ(a.color[o + 2], 30);
    EXPECT_EQ(a.color[o + 3], 255);
    // normal +z (service) is +y in glTF: (128, 255, 128)
    EXPECT_EQ(a.normal_depth[o + 0], 128);
    EXPECT_EQ(a.normal_depth[o + 1], 255);
    EXPECT_EQ(a.normal_depth[o + 2], 128);
    // depth: the leaf's plane is top - c2.z above the centre, towards the viewer
    const int dz = int(std::lround(255 * (-(double(top) - c2[2]) + r2) / (2 * r2)));
    EXPECT_NEAR(a.normal_depth[o + 3], dz, 1);
    // dilation: every uncovered pixel next to a covered one in its tile has some colour
    size_t edge = 0, coloured = 0, near_depth = 0;
    for (int y = 1; y < a.size - 1; ++y)
        for (int x = 1; x < a.size - 1; ++x) {
            const size_t q = (size_t(y) * size_t(a.size) + size_t(x)) * 4;
            if (a.color[q + 3]) continue;
            const int tx = x / p.resolution, ty = y / p.resolution;
            bool next = false;
            for (int dy = -1; dy <= 1; ++dy)
                for (int dx = -1; dx <= 1; ++dx) {
                    const int X = x + dx, Y = y + dy;
                    if (X / p.resolution != tx || Y / p.resolution != ty) continue;
                    next |= a.color[(size_t(Y) * size_t(a.size) + size_t(X)) * 4 + 3] == 255;
                }
            if (!next) continue;
            ++edge;
            coloured += a.color[q] + a.color[q + 1] + a.color[q + 2] > 0;
            near_depth += a.normal_depth[q + 3] < 255;  // the neighbours' depth, not the far 255
        }
    EXPECT_GT(edge, 100u);
    EXPECT_EQ(coloured, edge);
    EXPECT_EQ(near_depth, edge);
    // farther than the dilation from every covered pixel: RGB 0, depth 255
    EXPECT_EQ(a.normal_depth[3], 255);
    EXPECT_EQ(a.color[0] + a.color[1] + a.color[2] + a.color[3], 0);
    int w = 0, h = 0;
    const std::vector<uint8_t> back = test::decode_png_pixels(preview::encode_png_rgba(a.size, a.size, a.color), 4, w, h);
    EXPECT_EQ(w, a.size);
    EXPECT_EQ(h, a.size);
    EXPECT_TRUE(back == a.color);
    // as the engine writes them (preview::kImpostorPng), and with every other option
    for (const preview::PngOptions& o : {preview::kImpostorPng, preview::PngOptions{1, 0, 2}, preview::PngOptions{9, 1, 0},
                                         preview::PngOptions{0, 2, 3}, preview::PngOptions{6, 3, 1}}) {
        const std::vector<uint8_t> nd = test::decode_png_pixels(preview::encode_png_rgba(a.size, a.size, a.normal_depth, o), 4, w, h);
        EXPECT_TRUE(nd == a.normal_depth) << o.level << " " << o.strategy << " " << o.filter;
    }
    EXPECT_TRUE(preview::encode_png_rgba(a.size, a.size, a.color, preview::PngOptions{}) ==
                preview::encode_png_rgba(a.size, a.size, a.color));  // the defaults: encode_png's bytes
    EXPECT_THROW(preview::encode_png_rgba(a.size, a.size, a.color, preview::PngOptions{10, 0, -1}), std::invalid_argument);
    EXPECT_THROW(preview::encode_png_rgba(a.size, a.size, a.color, preview::PngOptions{6, 4, -1}), std::invalid_argument);
    EXPECT_THROW(preview::encode_png_rgba(a.size, a.size, a.color, preview::PngOptions{6, 0, 5}), std::invalid_argument);
}

// Leaves a pixel or two across are splatted (ImpostorParams::splat_px, composite.hpp):
// the atlas against the one with every leaf's triangles rasterised (splat_px 0): the
// covered pixels within 3%, and the 4 x 4 blocks' coverage (a texel of the mip two
// levels down) within 0.1 on average; the mean colour of the covered pixels within 3
// levels (a pixel often shows another of the leaves over it: 70% within 12 levels).
TEST(Impostor, SplattedLeavesAgreeWithRasterised) {
    const model::FieldProgram prog = program(4, "blobtree");
    Dir c;
    double r;
    ASSERT_TRUE(preview::impostor_sphere(prog, TriMesh{}, c, r));
    preview::ImpostorParams p;
    p.views = 4;
    p.resolution = 32;
    const double px = 2 * r / p.resolution;
    // 4,000 leaves of 8 triangles (a fan about a centre: one cluster each), 1-2 px long
    std::mt19937 rng(5);
    std::uniform_real_distribution<double> u(-1, 1);
    TriMesh leaves;
    for (int i = 0; i < 4000; ++i) {
        Dir at{c[0] + 0.6 * r * u(rng), c[1] + 0.6 * r * u(rng), c[2] + 0.6 * r * u(rng)};
        Dir a{u(rng), u(rng), u(rng)}, b{u(rng), u(rng), u(rng)};
        const double la = std::sqrt(dot(a, a));
        for (double& x : a) x /= la;
        const double ab = dot(a, b);
        for (size_t k = 0; k < 3; ++k) b[k] -= ab * a[k];
        const double lb = std::sqrt(dot(b, b));
        for (double& x : b) x /= lb;
        const double len = px * (1 + (u(rng) + 1) / 2);
        const uint32_t base = uint32_t(leaves.vertex_count());
        for (size_t k = 0; k < 3; ++k) leaves.positions.push_back(float(at[k]));
        for (int j = 0; j < 8; ++j) {
            const double t = 2 * M_PI * j / 8;
            for (size_t k = 0; k < 3; ++k)
                leaves.positions.push_back(float(at[k] + 0.5 * len * (std::cos(t) * a[k] + 0.4 * std::sin(t) * b[k])));
        }
        const uint8_t g = uint8_t(100 + 50 * (u(rng) + 1));
        for (int j = 0; j < 9; ++j) leaves.colors.insert(leaves.colors.end(), {30, g, 40});
        for (uint32_t j = 0; j < 8; ++j) leaves.indices.insert(leaves.indices.end(), {base, base + 1 + j, base + 1 + (j + 1) % 8});
    }
    Dir c2;
    double r2;
    ASSERT_TRUE(preview::impostor_sphere(prog, leaves, c2, r2));
    p.splat_px = 0;
    const preview::ImpostorAtlas ref = preview::render_impostor(*runtime(), prog, leaves, c2, r2, p);
    p.splat_px = preview::ImpostorParams{}.splat_px;
    const preview::ImpostorAtlas a = preview::render_impostor(*runtime(), prog, leaves, c2, r2, p);
    EXPECT_EQ(ref.leaf_splats, 0u);
    EXPECT_GT(a.leaf_splats, 0u);
    const size_t S = size_t(a.size);
    size_t n_ref = 0, n_a = 0, both = 0, col = 0;
    double mean_ref[3] = {0, 0, 0}, mean_a[3] = {0, 0, 0};
    for (size_t q = 0; q < S * S; ++q) {
        const bool x = ref.color[4 * q + 3] == 255, y = a.color[4 * q + 3] == 255;
        n_ref += x;
        n_a += y;
        for (size_t k = 0; k < 3; ++k) {
            mean_ref[k] += x ? ref.color[4 * q + k] : 0;
            mean_a[k] += y ? a.color[4 * q + k] : 0;
        }
        if (!(x && y)) continue;
        ++both;
        int w = 0;
        for (size_t k = 0; k < 3; ++k) w = std::max(w, std::abs(int(ref.color[4 * q + k]) - int(a.color[4 * q + k])));
        col += w <= 12;
    }
    double dblock = 0;
    size_t blocks = 0;
    for (size_t by = 0; by < S; by += 4)
        for (size_t bx = 0; bx < S; bx += 4) {
            int x = 0, y = 0;
            for (size_t j = by; j < by + 4; ++j)
                for (size_t i = bx; i < bx + 4; ++i) {
                    x += ref.color[4 * (j * S + i) + 3] == 255;
                    y += a.color[4 * (j * S + i) + 3] == 255;
                }
            if (!x && !y) continue;
            dblock += std::abs(x - y) / 16.0;
            ++blocks;
        }
    std::printf("impostor splats: %zu splats, %zu triangles rasterised (%zu with splat_px 0); covered %zu vs %zu, "
                "4x4 blocks' coverage differs by %.3f, colour within 12 on %.3f of the pixels both cover, mean green "
                "%.2f vs %.2f\n",
                a.leaf_splats, a.leaf_triangles, ref.leaf_triangles, n_a, n_ref, dblock / double(blocks),
                double(col) / double(both), mean_a[1] / double(n_a), mean_ref[1] / double(n_ref));
    for (size_t k = 0; k < 3; ++k) EXPECT_NEAR(mean_a[k] / double(n_a), mean_ref[k] / double(n_ref), 3.0) << k;
    EXPECT_GT(n_ref, 2000u);
    EXPECT_NEAR(double(n_a), double(n_ref), 0.03 * double(n_ref));
    EXPECT_LE(dblock / double(blocks), 0.1);
    EXPECT_GE(double(col), 0.7 * double(both));
}

// The rays an impostor traces (preview::rays_over_cells): a view traced over them is the
// view traced whole (bytes, depth, normals), on both models, from several directions;
// fewer rays than pixels; a listed subset leaves the other pixels misses; a pixel outside
// the view is refused.
TEST(Impostor, RaysOverCellsTraceTheSamePicture) {
    for (const char* model : {"blobtree", "cone-blend"}) {
        const model::FieldProgram prog = program(11, model);
        Dir c;
        double r;
        ASSERT_TRUE(preview::impostor_sphere(prog, TriMesh{}, c, r));
        const int res = 48, views = 4;
        preview::TraceView v0 = preview::impostor_trace_view(0, 0, views, res, c, r);
        v0.grid_cells = 64;
        const preview::TraceIndex ix = preview::build_trace_index(prog, 64, 1.0 / preview::trace_frame(prog, v0).scale);
        size_t traced = 0, pixels = 0;
        for (int k = 0; k < views * views; k += 3) {
            preview::TraceView v = preview::impostor_trace_view(k % views, k / views, views, res, c, r);
            v.grid_cells = 64;
            std::vector<float> d0, n0, d1, n1;
            preview::TraceStats s0, s1;
            const preview::Image a = preview::trace(*runtime(), prog, v, &s0, &d0, &n0, &ix);
            const std::vector<uint32_t> rays = preview::rays_over_cells(ix, preview::trace_frame(prog, v), res, res);
            const preview::Image b = preview::trace(*runtime(), prog, v, &s1, &d1, &n1, &ix, &rays);
            EXPECT_EQ(a.rgb, b.rgb) << model << " view " << k;
            EXPECT_EQ(d0, d1) << model << " view " << k;
            EXPECT_EQ(n0, n1) << model << " view " << k;
            EXPECT_EQ(s0.hits, s1.hits);
            EXPECT_GT(s0.hits, 0u);
            traced += rays.size();
            pixels += size_t(res) * res;
        }
        std::printf("rays over cells %s: %zu of %zu pixels traced\n", model, traced, pixels);
        EXPECT_LT(traced, pixels);
        // a subset: the hits outside it become misses
        preview::TraceView v = preview::impostor_trace_view(1, 1, views, res, c, r);
        v.grid_cells = 64;
        std::vector<float> d0, n0, d1, n1;
        const preview::Image a = preview::trace(*runtime(), prog, v, nullptr, &d0, &n0, &ix);
        std::vector<uint32_t> half;
        for (uint32_t i = 0; i < uint32_t(res * res); i += 2) half.push_back(i);
        const preview::Image b = preview::trace(*runtime(), prog, v, nullptr, &d1, &n1, &ix, &half);
        size_t odd_hits = 0;
        for (size_t i = 0; i < d0.size(); ++i) {
            if (i % 2 == 0) {
                EXPECT_EQ(d0[i], d1[i]);
                continue;
            }
            odd_hits += std::isfinite(d0[i]);
            EXPECT_TRUE(std::isinf(d1[i]));
            EXPECT_EQ(n1[3 * i], 0.0f);
            for (size_t k = 0; k < 3; ++k) EXPECT_EQ(b.rgb[3 * i + k], 0);  // the impostor's background
        }
        EXPECT_GT(odd_hits, 0u);
        const std::vector<uint32_t> bad{uint32_t(res * res)};
        EXPECT_THROW(preview::trace(*runtime(), prog, v, nullptr, nullptr, nullptr, &ix, &bad), std::invalid_argument);
    }
}

TEST(Impostor, RejectsBadParameters) {
    const model::FieldProgram prog = program(3, "blobtree");
    preview::ImpostorParams p;
    p.views = 1;
    EXPECT_THROW(preview::render_impostor(*runtime(), prog, TriMesh{}, {0, 0, 0}, 1.0, p), std::invalid_argument);
    p.views = 8;
    p.resolution = 4;
    EXPECT_THROW(preview::render_impostor(*runtime(), prog, TriMesh{}, {0, 0, 0}, 1.0, p), std::invalid_argument);
    p.resolution = 32;
    EXPECT_THROW(preview::render_impostor(*runtime(), prog, TriMesh{}, {0, 0, 0}, 0.0, p), std::invalid_argument);
    EXPECT_THROW(preview::render_impostor(*runtime(), prog, TriMesh{}, {0, 0, 0}, NAN, p), std::invalid_argument);
    int calls = 0;
    EXPECT_THROW(preview::render_impostor(*runtime(), prog, TriMesh{}, {0, 0, 0}, 1.0, p, [&] { return ++calls > 3; }),
                 Cancelled);
    EXPECT_EQ(calls, 4);
}

// halve_atlas: a mip of every tile, by the documented 2 x 2 rules, on a seeded random atlas
// (each block covered by 0-4 texels); and coverage recounted.
TEST(Impostor, HalvedAtlasAveragesEachBlock) {
    const unsigned seed = 26;
    SCOPED_TRACE("seed " + std::to_string(seed));
    std::mt19937 rng(seed);
    preview::ImpostorAtlas a;
    a.views = 2;
    a.resolution = 8;
    a.size = 16;
    a.radius = 1;
    a.color.resize(16 * 16 * 4);
    a.normal_depth.resize(a.color.size());
    std::uniform_int_distribution<int> byte(0, 255), coin(0, 1);
    for (size_t i = 0; i < a.color.size(); i += 4) {
        for (int c = 0; c < 3; ++c) a.color[i + c] = uint8_t(byte(rng)), a.normal_depth[i + c] = uint8_t(byte(rng));
        a.color[i + 3] = coin(rng) ? 255 : 0;
        a.normal_depth[i + 3] = uint8_t(byte(rng));
    }
    const preview::ImpostorAtlas h = preview::halve_atlas(a);
    ASSERT_EQ(h.size, 8);
    ASSERT_EQ(h.resolution, 4);
    EXPECT_EQ(h.views, 2);
    size_t covered = 0;
    int blocks_by_cover[5] = {0, 0, 0, 0, 0};
    for (int y = 0; y < 8; ++y)
        for (int x = 0; x < 8; ++x) {
            std::vector<size_t> all, cov;
            for (int dy = 0; dy < 2; ++dy)
                for (int dx = 0; dx < 2; ++dx) {
                    const size_t o = (size_t(2 * y + dy) * 16 + size_t(2 * x + dx)) * 4;
                    all.push_back(o);
                    if (a.color[o + 3] == 255) cov.push_back(o);
                }
            ++blocks_by_cover[cov.size()];
            const std::vector<size_t>& use = cov.empty() ? all : cov;
            const size_t d = (size_t(y) * 8 + size_t(x)) * 4;
            EXPECT_EQ(h.color[d + 3], uint8_t((255 * cov.size() + 2) / 4));
            double n[3] = {0, 0, 0}, depth = 0;
            for (int c = 0; c < 3; ++c) {
                double rgb = 0;
                for (size_t o : use) rgb += a.color[o + c], n[c] += a.normal_depth[o + c] / 127.5 - 1;
                EXPECT_NEAR(h.color[d + c], rgb / use.size(), 0.51) << x << "," << y;
            }
            for (size_t o : use) depth += a.normal_depth[o + 3];
            EXPECT_NEAR(h.normal_depth[d + 3], depth / use.size(), 0.51);
            const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
            for (int c = 0; c < 3; ++c) EXPECT_NEAR(h.normal_depth[d + c], 127.5 * (n[c] / len + 1), 0.51);
            covered += h.color[d + 3] >= 128;
        }
    EXPECT_DOUBLE_EQ(h.coverage, double(covered) / 64);
    for (int k = 0; k <= 4; ++k) EXPECT_GT(blocks_by_cover[k], 0) << k << " covered texels: the case is not exercised";
    a.resolution = 7;
    EXPECT_THROW(preview::halve_atlas(a), std::invalid_argument);
}

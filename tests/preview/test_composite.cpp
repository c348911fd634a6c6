// Composite (server/preview/composite.hpp): triangles drawn into a traced preview against
// its depth. A blob-like program (one short fat internode) is traced; synthetic
// triangles facing the camera are placed in front of it, behind it and beside it on the
// trace's own camera (trace_frame), and the picture is checked pixel by pixel.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <random>

#include "compute/runtime.hpp"
#include "model/field_program.hpp"
#include "preview/composite.hpp"
#include "preview/trace.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"

using namespace cambium;
using preview::Image;
using preview::Rgb;
using preview::TraceView;

namespace {

std::shared_ptr<compute::Runtime> runtime() {
    static auto rt = compute::Runtime::create();
    return rt;
}

// A blob: one internode 0.2 long of radius 0.4 along z from the origin.
model::FieldProgram blob(const char* model) {
    const nlohmann::json doc = {
        {"skeleton",
         {{"internodes",
           {{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, 0.2}}, {"base_radius", 0.4},
             {"tip_radius", 0.4}}}}}},
        {"model", {{"type", model}}}};
    const auto s = spec::parse(doc);
    return model::build(Skeleton::from_spec(s), s.model);
}

using P3 = std::array<double, 3>;

// A triangle facing the camera around the point `at` (world), `size` across, in the
// picture plane; counter-clockwise seen from the camera unless `reversed`.
TriMesh facing_triangle(const preview::TraceFrame& f, const P3& at, double size, Rgb color, bool reversed = false) {
    TriMesh m;
    const double corners[3][2] = {{-0.5, -0.4}, {0.5, -0.4}, {0.0, 0.6}};
    for (int v = 0; v < 3; ++v) {
        const int c = reversed ? 2 - v : v;
        for (int k = 0; k < 3; ++k)
            m.positions.push_back(float(at[size_t(k)] + size * (corners[c][0] * f.right[size_t(k)] + corners[c][1] * f.up[size_t(k)])));
        m.colors.insert(m.colors.end(), {color.r, color.g, color.b});
    }
    m.indices = {0, 1, 2};
    return m;
}

P3 along(const preview::TraceFrame& f, const P3& p, double forward) {
    return {p[0] + forward * f.forward[0], p[1] + forward * f.forward[1], p[2] + forward * f.forward[2]};
}

// Pixel of a world point on the trace's camera (trace.hpp, TraceFrame).
std::array<double, 2> project(const preview::TraceFrame& f, const TraceView& v, const P3& p) {
    const P3 q{p[0] - f.centre[0], p[1] - f.centre[1], p[2] - f.centre[2]};
    return {0.5 * v.width + f.scale * (q[0] * f.right[0] + q[1] * f.right[1] + q[2] * f.right[2]),
            0.5 * v.height - f.scale * (q[0] * f.up[0] + q[1] * f.up[1] + q[2] * f.up[2])};
}

size_t changed(const Image& a, const Image& b) {
    size_t n = 0;
    for (int y = 0; y < a.height; ++y)
        for (int x = 0; x < a.width; ++x) n += a.at(x, y) != b.at(x, y);
    return n;
}

TraceView small_view() {
    TraceView v;
    v.width = 96;
    v.height = 80;
    v.azimuth_deg = 35;
    v.elevation_deg = 20;
    v.shadows = false;
    return v;
}

const Rgb kLeaf{40, 180, 60};

}  // namespace

// In front of the blob a triangle shows, with the contract's shading (its normal towards
// the viewer: n.l the light's z in camera space); behind it, it is hidden: not a byte
// changes. Both models; both windings give the same picture (double-sided).
TEST(Composite, FrontShowsBackHidden) {
    for (const char* model : {"cone-blend", "blobtree"}) {
        SCOPED_TRACE(model);
        const auto prog = blob(model);
        const TraceView v = small_view();
        std::vector<float> depth;
        const Image traced = preview::trace(*runtime(), prog, v, nullptr, &depth);
        const auto f = preview::trace_frame(prog, v);
        const P3 mid{0, 0, 0.1};
        const auto c = project(f, v, mid);
        const int cx = int(c[0]), cy = int(c[1]);
        ASSERT_TRUE(std::isfinite(depth[size_t(cy) * size_t(v.width) + size_t(cx)]));  // the blob is there

        // in front: 0.3 before the blob's front (its radius is 0.4 about the axis)
        Image front = traced;
        preview::CompositeStats cs;
        preview::composite(front, depth, facing_triangle(f, along(f, mid, -0.7), 0.3, kLeaf), f, v, 1, &cs);
        const double side = 0.3 * f.scale;  // pixels
        std::printf("composite %s: triangle %.1f px across, %zu pixels changed, %zu samples shown\n", model, side,
                    changed(front, traced), cs.samples);
        EXPECT_EQ(cs.triangles, 1u);
        EXPECT_EQ(cs.over_background, 0u);
        // area of the triangle in pixels: 0.5 * side * side (base 1, height 1 of `size`)
        EXPECT_NEAR(double(changed(front, traced)), 0.5 * side * side, 2.5 * side);
        EXPECT_EQ(cs.pixels, changed(front, traced));
        // the centre pixel: base * (ambient + (1 - ambient) l.z) + 255 specular h.z^shininess
        const double ln = std::sqrt(double(v.light[0]) * v.light[0] + double(v.light[1]) * v.light[1] +
                                    double(v.light[2]) * v.light[2]);
        const double lz = v.light[2] / ln;
        const double hx = v.light[0] / ln, hy = v.light[1] / ln, hz = lz + 1;
        const double hn = hz / std::sqrt(hx * hx + hy * hy + hz * hz);
        const double spec = 255.0 * v.specular * std::pow(hn, double(v.shininess));
        const Rgb got = front.at(cx, cy);
        const double lit = v.ambient + (1 - v.ambient) * lz;
        EXPECT_NEAR(got.r, kLeaf.r * lit + spec, 1.0);
        EXPECT_NEAR(got.g, kLeaf.g * lit + spec, 1.0);
        EXPECT_NEAR(got.b, kLeaf.b * lit + spec, 1.0);

        Image reversed = traced;
        preview::composite(reversed, depth, facing_triangle(f, along(f, mid, -0.7), 0.3, kLeaf, true), f, v, 1);
        EXPECT_EQ(reversed.rgb, front.rgb);

        // behind: 0.7 past the axis, behind the blob's back as well as its front
        Image back = traced;
        preview::composite(back, depth, facing_triangle(f, along(f, mid, 0.7), 0.3, kLeaf), f, v, 1, &cs);
        EXPECT_EQ(cs.triangles, 1u);
        EXPECT_EQ(cs.samples, 0u);
        EXPECT_EQ(back.rgb, traced.rgb);
        // just behind the front surface (inside the blob) is hidden too
        Image inside = traced;
        preview::composite(inside, depth, facing_triangle(f, along(f, mid, -0.2), 0.3, kLeaf), f, v, 2);
        EXPECT_EQ(inside.rgb, traced.rgb);
        // and just before it shows
        Image before = traced;
        preview::composite(before, depth, facing_triangle(f, along(f, mid, -0.5), 0.3, kLeaf), f, v, 2);
        EXPECT_GT(changed(before, traced), size_t(0.4 * side * side));
    }
}

// A triangle that pierces the blob's front: only its part in front shows, and a triangle
// beside the blob shows over the background; supersampling blends the edges and keeps
// the interior's colour; the output is deterministic.
TEST(Composite, PartlyHiddenAndOverBackground) {
    const auto prog = blob("cone-blend");
    TraceView v = small_view();
    v.use_frame = true;  // room beside the blob (the leaves' box, as the engine frames it)
    v.frame_lo = {-1.5f, -1.5f, -1.0f};
    v.frame_hi = {1.5f, 1.5f, 1.2f};
    std::vector<float> depth;
    const Image traced = preview::trace(*runtime(), prog, v, nullptr, &depth);
    const auto f = preview::trace_frame(prog, v);
    const P3 mid{0, 0, 0.1};

    // tilted about the blob's front (0.4 before the axis): the right corner 0.6 in front
    // of it, the left 0.6 behind it
    TriMesh tilt;
    for (const auto& [a, b, z] : {std::array<double, 3>{-0.25, -0.2, 0.2}, {0.25, -0.2, -1.0}, {0.0, 0.25, -0.4}}) {
        for (int k = 0; k < 3; ++k)
            tilt.positions.push_back(float(mid[size_t(k)] + a * f.right[size_t(k)] + b * f.up[size_t(k)] + z * f.forward[size_t(k)]));
        tilt.colors.insert(tilt.colors.end(), {kLeaf.r, kLeaf.g, kLeaf.b});
    }
    tilt.indices = {0, 1, 2};
    Image whole(v.width, v.height, v.background);  // the triangle alone, nothing in front
    std::vector<float> nothing(depth.size(), INFINITY);
    preview::CompositeStats all, part;
    preview::composite(whole, nothing, tilt, f, v, 1, &all);
    Image pierced = traced;
    preview::composite(pierced, depth, tilt, f, v, 1, &part);
    std::printf("composite pierced: %zu of %zu pixels shown\n", part.pixels, all.pixels);
    EXPECT_GT(part.pixels, all.pixels / 5);
    EXPECT_LT(part.pixels, all.pixels * 4 / 5);
    // the part shown is the part in front: right of the projected axis, more than left
    const double cx = project(f, v, mid)[0];
    size_t right = 0, left = 0;
    for (int y = 0; y < v.height; ++y)
        for (int x = 0; x < v.width; ++x)
            if (pierced.at(x, y) != traced.at(x, y)) (x + 0.5 > cx ? right : left) += 1;
    EXPECT_GT(right, 4 * left);

    // beside the blob (1 to its right): over the background
    const P3 beside{mid[0] + 0.9 * f.right[0], mid[1] + 0.9 * f.right[1], mid[2] + 0.9 * f.right[2]};
    const auto bp = project(f, v, beside);
    ASSERT_LT(bp[0], v.width - 4);
    Image out = traced;
    preview::CompositeStats cs;
    const TriMesh tri = facing_triangle(f, beside, 0.3, kLeaf);
    preview::composite(out, depth, tri, f, v, 2, &cs);
    EXPECT_GT(cs.over_background, 0u);
    EXPECT_EQ(cs.over_background, cs.pixels);
    const Rgb in = out.at(int(bp[0]), int(bp[1]));
    EXPECT_GT(int(in.g), int(in.r) + 50);  // leaf green, not the white background
    // supersampled edges: some pixels between background and leaf, the centre as at 1x1
    Image one = traced;
    preview::composite(one, depth, tri, f, v, 1);
    const Rgb in1 = one.at(int(bp[0]), int(bp[1]));
    EXPECT_NEAR(in.g, in1.g, 1);
    size_t blended = 0;
    for (int y = 0; y < v.height; ++y)
        for (int x = 0; x < v.width; ++x) {
            const Rgb p = out.at(x, y);
            blended += p != v.background && p.r > in.r + 10 && p.r < v.background.r - 10;
        }
    EXPECT_GT(blended, 3u);
    Image again = traced;
    preview::composite(again, depth, tri, f, v, 2);
    EXPECT_EQ(again.rgb, out.rgb);
}

TEST(Composite, RejectsMismatchesAndSkipsBadTriangles) {
    const auto prog = blob("cone-blend");
    const TraceView v = small_view();
    std::vector<float> depth;
    Image img = preview::trace(*runtime(), prog, v, nullptr, &depth);
    const auto f = preview::trace_frame(prog, v);
    const TriMesh tri = facing_triangle(f, {0, 0, 0.1}, 0.3, kLeaf);
    std::vector<float> short_depth(depth.begin(), depth.end() - 1);
    EXPECT_THROW(preview::composite(img, short_depth, tri, f, v), std::invalid_argument);
    EXPECT_THROW(preview::composite(img, depth, tri, f, v, 0), std::invalid_argument);
    EXPECT_THROW(preview::composite(img, depth, tri, f, v, 5), std::invalid_argument);
    Image wrong(v.width + 1, v.height, v.background);
    EXPECT_THROW(preview::composite(wrong, depth, tri, f, v), std::invalid_argument);
    // out-of-range indices, NaN and degenerate triangles: skipped
    TriMesh bad = tri;
    bad.indices = {0, 1, 7, 0, 0, 1};
    bad.positions.push_back(NAN);
    bad.positions.push_back(0);
    bad.positions.push_back(0);
    bad.indices.insert(bad.indices.end(), {0, 1, 3});
    const Image before = img;
    preview::CompositeStats cs;
    preview::composite(img, depth, bad, f, v, 2, &cs);
    EXPECT_EQ(cs.triangles, 0u);
    EXPECT_EQ(img.rgb, before.rgb);
    preview::composite(img, depth, TriMesh{}, f, v);
    EXPECT_EQ(img.rgb, before.rgb);
}

// index_splats: one cluster per connected component (shared vertex indices), numbered by
// its first triangle, with its area, centroid, radius, normal, colour and covariance;
// triangles that cannot be drawn belong to none.
TEST(Composite, SplatIndexClustersComponents) {
    TriMesh m;
    // a unit square in z = 0 (two triangles, shared vertices), a triangle in x = 5, and a
    // bad triangle (index out of range) and a degenerate one
    m.positions = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 5, 0, 0, 5, 2, 0, 5, 0, 2, 7, 7, 7};
    m.colors = {10, 20, 30, 10, 20, 30, 10, 20, 30, 10, 20, 30, 200, 100, 0, 200, 100, 0, 200, 100, 0, 0, 0, 0};
    m.indices = {4, 5, 6, 0, 1, 2, 0, 2, 3, 0, 1, 99, 7, 7, 7};
    const preview::SplatIndex ix = preview::index_splats(m);
    EXPECT_EQ(ix.mesh_triangles, 5u);
    ASSERT_EQ(ix.clusters.size(), 2u);
    const auto& tri = ix.clusters[0];  // triangle 0 comes first
    const auto& sq = ix.clusters[1];
    EXPECT_EQ(tri.count, 1u);
    EXPECT_EQ(ix.triangles[tri.first], 0u);
    ASSERT_EQ(sq.count, 2u);
    EXPECT_EQ(ix.triangles[sq.first], 1u);
    EXPECT_EQ(ix.triangles[sq.first + 1], 2u);
    EXPECT_NEAR(sq.area, 1.0, 1e-6);
    EXPECT_NEAR(tri.area, 2.0, 1e-6);
    EXPECT_NEAR(sq.centre[0], 0.5, 1e-6);
    EXPECT_NEAR(sq.centre[1], 0.5, 1e-6);
    EXPECT_NEAR(sq.centre[2], 0.0, 1e-6);
    EXPECT_NEAR(sq.radius, std::sqrt(0.5), 1e-6);
    // a flat square: normal area * (0, 0, +-1); moment zz = area; covariance of a uniform
    // unit square 1/12 along x and y, 0 along z and across
    EXPECT_NEAR(std::fabs(sq.normal[2]), 1.0, 1e-6);
    EXPECT_NEAR(sq.moment[2], 1.0, 1e-6);
    EXPECT_NEAR(sq.cov[0], 1.0 / 12, 1e-6);
    EXPECT_NEAR(sq.cov[1], 1.0 / 12, 1e-6);
    EXPECT_NEAR(sq.cov[2], 0.0, 1e-9);
    EXPECT_NEAR(sq.cov[3], 0.0, 1e-6);
    for (int k = 0; k < 9; ++k) EXPECT_NEAR(sq.ncov[size_t(k)], 0.0, 1e-9);  // a flat cluster: one normal
    EXPECT_NEAR(sq.color[0], 10, 1e-4);
    EXPECT_NEAR(tri.color[0], 200, 1e-4);
    EXPECT_NEAR(std::fabs(tri.normal[0]), 2.0, 1e-6);
}

namespace {

// Leaves: n small two-triangle quads (one cluster each), random positions in a box in
// front of the camera, random orientations, sides of side_px pixels or so, a colour each.
TriMesh random_leaves(const preview::TraceFrame& f, const P3& at, double spread, double side, size_t n, uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u(-1, 1);
    TriMesh m;
    for (size_t i = 0; i < n; ++i) {
        const P3 c{at[0] + spread * u(rng), at[1] + spread * u(rng), at[2] + spread * u(rng)};
        P3 a{u(rng), u(rng), u(rng)}, b{u(rng), u(rng), u(rng)};
        auto nrm = [](P3& v) {
            const double l = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
            for (double& x : v) x /= l;
        };
        nrm(a);
        // b orthogonal to a
        const double ab = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        for (size_t k = 0; k < 3; ++k) b[k] -= ab * a[k];
        nrm(b);
        const double s = side * (0.6 + 0.4 * (u(rng) + 1) / 2);
        const uint32_t base = uint32_t(m.vertex_count());
        const double corner[4][2] = {{-0.5, -0.3}, {0.5, -0.3}, {0.5, 0.3}, {-0.5, 0.3}};
        const uint8_t g = uint8_t(120 + 60 * (u(rng) + 1) / 2);
        for (const auto& q : corner) {
            for (size_t k = 0; k < 3; ++k) m.positions.push_back(float(c[k] + s * (q[0] * a[k] + q[1] * b[k])));
            m.colors.insert(m.colors.end(), {40, g, 50});
        }
        m.indices.insert(m.indices.end(), {base, base + 1, base + 2, base, base + 2, base + 3});
    }
    (void)f;
    return m;
}

}  // namespace

// Splats against the leaves rasterised: with splat_px 0 (or no leaf small enough) the
// same bytes as without splats; with every leaf splatted, over a blob, about the same
// pixels covered (within 3%, IoU >= 0.8) with about the same colour and depth; a leaf
// facing the camera whose centroid is on a pixel's centre shows there with its colour,
// its normal (towards the viewer) and its depth.
TEST(Composite, SplatsMatchRasterisedLeaves) {
    const auto prog = blob("blobtree");
    TraceView v = small_view();
    v.use_frame = true;
    v.frame_lo = {-1.5f, -1.5f, -1.0f};
    v.frame_hi = {1.5f, 1.5f, 1.2f};
    std::vector<float> depth, normals;
    const Image traced = preview::trace(*runtime(), prog, v, nullptr, &depth, &normals);
    const auto f = preview::trace_frame(prog, v);
    const double px = 1.0 / f.scale;  // a pixel in world units
    const TriMesh leaves = random_leaves(f, {0, 0, 0.1}, 0.9, 1.5 * px, 6000, 7);
    const preview::SplatIndex ix = preview::index_splats(leaves);
    ASSERT_EQ(ix.clusters.size(), 6000u);
    auto run = [&](const preview::SplatIndex* s, double splat_px, std::vector<float>* dn, std::vector<float>* nn,
                   preview::CompositeStats* cs) {
        Image im = traced;
        *dn = std::vector<float>(depth.size(), std::numeric_limits<float>::infinity());
        *nn = normals;
        const preview::CompositeLayers layers{nn, dn};
        preview::CompositeOptions o;
        o.supersample = 1;
        o.stats = cs;
        o.layers = &layers;
        o.splats = s;
        o.splat_px = splat_px;
        preview::composite(im, depth, leaves, f, v, o);
        return im;
    };
    std::vector<float> d0, n0, d1, n1, d2, n2;
    preview::CompositeStats c0, c1, c2;
    const Image ref = run(nullptr, 0, &d0, &n0, &c0);
    EXPECT_EQ(run(&ix, 0, &d1, &n1, &c1).rgb, ref.rgb);
    EXPECT_EQ(run(&ix, 0.5, &d1, &n1, &c1).rgb, ref.rgb);  // no leaf that small
    EXPECT_EQ(d1, d0);
    EXPECT_EQ(c1.splats, 0u);
    const Image sp = run(&ix, 1e9, &d2, &n2, &c2);
    EXPECT_EQ(c2.splats, 6000u);
    EXPECT_EQ(c2.triangles, 0u);
    size_t a = 0, b = 0, both = 0, either = 0, col = 0, dep = 0;
    for (size_t q = 0; q < depth.size(); ++q) {
        const bool x = std::isfinite(d0[q]), y = std::isfinite(d2[q]);
        a += x;
        b += y;
        either += x || y;
        if (!(x && y)) continue;
        ++both;
        int w = 0;
        for (size_t k = 0; k < 3; ++k) w = std::max(w, std::abs(int(ref.rgb[3 * q + k]) - int(sp.rgb[3 * q + k])));
        col += w <= 12;
        dep += std::fabs(d0[q] - d2[q]) <= 2 * px;
    }
    // 4 x 4 blocks: the covered fraction (what a mip two levels down reads)
    double dblock = 0;
    size_t blocks = 0;
    for (int by = 0; by + 4 <= v.height; by += 4)
        for (int bx = 0; bx + 4 <= v.width; bx += 4) {
            int x = 0, y = 0;
            for (int j = by; j < by + 4; ++j)
                for (int i = bx; i < bx + 4; ++i) {
                    const size_t q = size_t(j) * size_t(v.width) + size_t(i);
                    x += std::isfinite(d0[q]);
                    y += std::isfinite(d2[q]);
                }
            if (!x && !y) continue;
            dblock += std::abs(x - y) / 16.0;
            ++blocks;
        }
    std::printf("splats: rasterised leaves cover %zu pixels, splatted %zu, IoU %.3f, 4x4 blocks' coverage differs by "
                "%.3f; of both: colour within 12 %.3f, depth within 2 px %.3f\n",
                a, b, double(both) / double(either), dblock / double(blocks), double(col) / double(both),
                double(dep) / double(both));
    EXPECT_GT(a, 1000u);
    EXPECT_NEAR(double(b), double(a), 0.05 * double(a));
    // sub-pixel leaves are hit or miss pixel by pixel: the blocks agree better than the pixels
    EXPECT_GE(double(both), 0.6 * double(either));
    EXPECT_LE(dblock / double(blocks), 0.1);
    EXPECT_GE(double(col), 0.8 * double(both));
    EXPECT_GE(double(dep), 0.8 * double(both));

    // one leaf facing the camera, in front of the blob, its centroid on pixel (40, 30)'s centre
    const int X = 40, Y = 30;
    const P3 c = [&] {
        P3 p;
        for (size_t k = 0; k < 3; ++k)
            p[k] = f.centre[k] + (X + 0.5 - 0.5 * v.width) * px * f.right[k] - (Y + 0.5 - 0.5 * v.height) * px * f.up[k] -
                   0.8 * f.forward[k];
        return p;
    }();
    TriMesh one = facing_triangle(f, c, 0.9 * px, kLeaf, true);
    // facing_triangle's centroid is 0.6 - 0.4 ... = (0, -0.4 + 0.6 - 0.4) / 3: move it onto c
    const double cy = (-0.4 - 0.4 + 0.6) / 3 * 0.9 * px;
    for (size_t i = 0; i < 3; ++i)
        for (size_t k = 0; k < 3; ++k) one.positions[3 * i + k] -= float(cy * f.up[k]);
    const preview::SplatIndex ox = preview::index_splats(one);
    Image im = traced;
    std::vector<float> dz(depth.size(), std::numeric_limits<float>::infinity()), nz = normals;
    const preview::CompositeLayers layers{&nz, &dz};
    preview::CompositeOptions o;
    o.supersample = 1;
    o.layers = &layers;
    o.splats = &ox;
    o.splat_px = 4;
    preview::composite(im, depth, one, f, v, o);
    const size_t q = size_t(Y) * size_t(v.width) + size_t(X);
    const double along = (c[0] - f.centre[0]) * f.forward[0] + (c[1] - f.centre[1]) * f.forward[1] + (c[2] - f.centre[2]) * f.forward[2];
    EXPECT_NEAR(dz[q], along, 1e-4);
    for (size_t k = 0; k < 3; ++k) EXPECT_NEAR(nz[3 * q + k], -f.forward[k], 1e-5);
    const double ln = std::sqrt(double(v.light[0]) * v.light[0] + double(v.light[1]) * v.light[1] + double(v.light[2]) * v.light[2]);
    const double lit = v.ambient + (1 - v.ambient) * v.light[2] / ln;
    const double hx = v.light[0] / ln, hy = v.light[1] / ln, hz = v.light[2] / ln + 1;
    const double spec = 255.0 * v.specular * std::pow(hz / std::sqrt(hx * hx + hy * hy + hz * hz), double(v.shininess));
    EXPECT_NEAR(im.at(X, Y).g, kLeaf.g * lit + spec, 1.0);
    // the index must be of the mesh drawn
    EXPECT_THROW(preview::composite(im, depth, leaves, f, v, o), std::invalid_argument);
}

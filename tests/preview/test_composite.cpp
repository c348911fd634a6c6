// Composite (server/preview/composite.hpp): triangles drawn into a traced preview against
// its depth. A blob-like program (one short fat internode) is traced; synthetic
// triangles facing the camera are placed in front of it, behind it and beside it on the
// trace's own camera (trace_frame), and the picture is checked pixel by pixel.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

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

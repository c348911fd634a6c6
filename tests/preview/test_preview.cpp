// Preview: rasteriser coverage and shading, PNG bytes decoded independently with zlib,
// layout, degenerate inputs, determinism and speed.
#include <gtest/gtest.h>
#include <zlib.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
#include <thread>

#include "preview/preview.hpp"
#include "support/png_decode.hpp"

using namespace cambium;
using namespace cambium::preview;

namespace {

// UV sphere of radius r at c: outward normals, counter-clockwise seen from outside.
TriMesh sphere(double r, int stacks, int slices, std::array<double, 3> c = {0, 0, 0}, bool normals = true) {
    TriMesh m;
    auto vert = [&](double th, double ph) {
        const double n[3] = {std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th)};
        for (int k = 0; k < 3; ++k) m.positions.push_back(float(c[size_t(k)] + r * n[k]));
        if (normals)
            for (int k = 0; k < 3; ++k) m.normals.push_back(float(n[k]));
    };
    vert(0, 0);  // north pole: index 0
    for (int i = 1; i < stacks; ++i)
        for (int j = 0; j < slices; ++j) vert(M_PI * i / stacks, 2 * M_PI * j / slices);
    vert(M_PI, 0);  // south pole
    const uint32_t south = uint32_t(m.vertex_count() - 1);
    auto ring = [&](int i, int j) { return uint32_t(1 + (i - 1) * slices + (j % slices)); };
    auto tri = [&](uint32_t a, uint32_t b, uint32_t d) { m.indices.insert(m.indices.end(), {a, b, d}); };
    for (int j = 0; j < slices; ++j) tri(0, ring(1, j), ring(1, j + 1));
    for (int i = 1; i + 1 < stacks; ++i)
        for (int j = 0; j < slices; ++j) {
            tri(ring(i, j), ring(i + 1, j), ring(i + 1, j + 1));
            tri(ring(i, j), ring(i + 1, j + 1), ring(i, j + 1));
        }
    for (int j = 0; j < slices; ++j) tri(south, ring(stacks - 1, j + 1), ring(stacks - 1, j));
    return m;
}

View test_view(int size) {
    View v;
    v.width = v.height = size;
    v.background = {0, 0, 255};
    v.base = {200, 200, 200};
    v.specular = 0;
    v.margin = 0.1;
    v.azimuth_deg = 0;
    v.elevation_deg = 0;
    return v;
}

size_t covered(const Image& im, Rgb bg) {
    size_t n = 0;
    for (int y = 0; y < im.height; ++y)
        for (int x = 0; x < im.width; ++x) n += im.at(x, y) != bg;
    return n;
}

double luminance(const Image& im, int x0, int x1, Rgb bg) {
    double sum = 0;
    size_t n = 0;
    for (int y = 0; y < im.height; ++y)
        for (int x = x0; x < x1; ++x) {
            const Rgb c = im.at(x, y);
            if (c == bg) continue;
            sum += 0.3 * c.r + 0.59 * c.g + 0.11 * c.b;
            ++n;
        }
    return n ? sum / double(n) : 0;
}

using test::be32;
using test::decode_png;

}  // namespace

TEST(Preview, OrthographicSphereCoversPiRSquared) {
    const TriMesh m = sphere(1.0, 180, 360);
    for (double az : {0.0, 37.0, 90.0}) {
        for (double el : {0.0, 25.0, 80.0}) {
            View v = test_view(512);
            v.azimuth_deg = az;
            v.elevation_deg = el;
            const Image im = render(m, v);
            ASSERT_EQ(im.width, 512);
            ASSERT_EQ(im.height, 512);
            // the sphere spans 80% of the frame: about 204.8 pixels per unit
            EXPECT_NEAR(im.pixels_per_unit(), 204.8, 204.8 * 0.01) << az << " " << el;
            const double r = im.pixels_per_unit();  // radius 1
            const double expected = M_PI * r * r;
            EXPECT_NEAR(double(covered(im, v.background)), expected, 0.02 * expected) << "az " << az << " el " << el;
        }
    }
}

TEST(Preview, CoverageDoesNotDependOnNormalsOrSupersampling) {
    const TriMesh with = sphere(2.0, 90, 180, {5, -3, 1});
    const TriMesh without = sphere(2.0, 90, 180, {5, -3, 1}, false);
    for (int ss : {1, 2, 3, 4}) {
        View v = test_view(300);
        v.supersample = ss;
        const Image a = render(with, v), b = render(without, v);
        const double r = 2.0 * a.pixels_per_unit();
        EXPECT_NEAR(double(covered(a, v.background)), M_PI * r * r, 0.02 * M_PI * r * r) << ss;
        EXPECT_NEAR(double(covered(b, v.background)), M_PI * r * r, 0.02 * M_PI * r * r) << ss;
    }
}

TEST(Preview, LitSideIsBrighter) {
    const TriMesh m = sphere(1.0, 120, 240);
    for (float side : {1.0f, -1.0f}) {
        View v = test_view(256);
        v.light = {side, 0.0f, 0.3f};
        const Image im = render(m, v);
        const double left = luminance(im, 0, 128, v.background), right = luminance(im, 128, 256, v.background);
        if (side > 0)
            EXPECT_GT(right, left + 40) << "light from the right";
        else
            EXPECT_GT(left, right + 40) << "light from the left";
        // the far side from the light gets ambient only: base * ambient
        const Rgb dark = im.at(side > 0 ? 256 / 2 - 95 : 256 / 2 + 95, 128);
        EXPECT_NEAR(dark.r, 200 * v.ambient, 6);
    }
    // top-lit: the upper half is brighter
    View v = test_view(256);
    v.light = {0, 1, 0.2f};
    const Image im = render(m, v);
    double top = 0, bottom = 0;
    for (int y = 0; y < 128; ++y) top += 0.3 * im.at(128, y).r;
    for (int y = 128; y < 256; ++y) bottom += 0.3 * im.at(128, y).r;
    EXPECT_GT(top, bottom);
}

TEST(Preview, PerspectiveFramesTheObject) {
    const TriMesh m = sphere(1.0, 90, 180);
    View v = test_view(256);
    v.projection = Projection::perspective;
    v.fov_deg = 40;
    const Image im = render(m, v);
    EXPECT_EQ(im.pixels_per_unit(), 0.0);
    // tight framing: the silhouette (a circle) fills 80% of the width, so ~ pi (0.4 * 256)^2
    const double expected = M_PI * 102.4 * 102.4;
    EXPECT_NEAR(double(covered(im, v.background)), expected, 0.03 * expected);
    EXPECT_EQ(im.at(0, 0), v.background);
    EXPECT_NE(im.at(128, 128), v.background);
}

TEST(Preview, PngRoundTripsThroughZlib) {
    // a render (flat background, smooth shading) plus noise, so that every filter type is useful
    View v = test_view(157);
    v.height = 93;
    Image im = render(sphere(1.0, 40, 80), v);
    std::mt19937 rng(7);
    for (int y = 60; y < 93; ++y)
        for (int x = 0; x < 157; ++x) im.set(x, y, {uint8_t(rng()), uint8_t(x * 3), uint8_t(y * 2 + x)});
    const std::vector<uint8_t> png = encode_png(im);
    const Image back = decode_png(png);
    ASSERT_EQ(back.width, im.width);
    ASSERT_EQ(back.height, im.height);
    EXPECT_TRUE(back.rgb == im.rgb);

    const Image one(1, 1, {9, 8, 7});
    const Image b1 = decode_png(encode_png(one));
    ASSERT_EQ(b1.width, 1);
    EXPECT_EQ(b1.at(0, 0), (Rgb{9, 8, 7}));

    EXPECT_THROW(encode_png(Image()), std::invalid_argument);
    Image broken(4, 4, {});
    broken.rgb.pop_back();
    EXPECT_THROW(encode_png(broken), std::invalid_argument);
}

TEST(Preview, EmptyAndDegenerateMeshesGiveBackground) {
    View v = test_view(64);
    v.height = 48;
    const Image empty = render(TriMesh{}, v);
    ASSERT_EQ(empty.width, 64);
    ASSERT_EQ(empty.height, 48);
    EXPECT_EQ(covered(empty, v.background), 0u);
    EXPECT_EQ(decode_png(encode_png(empty)).rgb, empty.rgb);

    TriMesh points;  // vertices, no triangles
    points.positions = {0, 0, 0, 1, 1, 1};
    EXPECT_EQ(covered(render(points, v), v.background), 0u);

    TriMesh junk;  // a degenerate triangle, out-of-range indices, a NaN vertex
    junk.positions = {0, 0, 0, 1, 0, 0, 2, 0, 0, std::nanf(""), 0, 0, 0, 1, 0};
    junk.indices = {0, 1, 2, 0, 1, 99, 3, 1, 4, 0, 0, 0};
    EXPECT_EQ(covered(render(junk, v), v.background), 0u);

    TriMesh flat;  // a single point repeated: no extent
    flat.positions = {1, 1, 1, 1, 1, 1, 1, 1, 1};
    flat.indices = {0, 1, 2};
    EXPECT_EQ(covered(render(flat, v), v.background), 0u);

    View bad = v;
    bad.width = 0;
    EXPECT_THROW(render(TriMesh{}, bad), std::invalid_argument);
    bad = v;
    bad.supersample = 5;
    EXPECT_THROW(render(TriMesh{}, bad), std::invalid_argument);
}

// Mean absolute difference per channel of two images of the same size; with `mirror`,
// b is read point-reflected through the image centre (b(w-1-x, h-1-y)).
double mean_abs_diff(const Image& a, const Image& b, bool mirror = false) {
    EXPECT_EQ(a.width, b.width);
    EXPECT_EQ(a.height, b.height);
    double sum = 0;
    for (int y = 0; y < a.height; ++y)
        for (int x = 0; x < a.width; ++x) {
            const Rgb p = a.at(x, y), q = mirror ? b.at(b.width - 1 - x, b.height - 1 - y) : b.at(x, y);
            sum += std::abs(p.r - q.r) + std::abs(p.g - q.g) + std::abs(p.b - q.b);
        }
    return sum / (3.0 * a.width * a.height);
}

TEST(Preview, BackFacesCulledOrFlipped) {
    // An inside-out sphere (every triangle wound the other way, normals still outward)
    // against the same sphere the right way out, seen head on with the light from the
    // upper left. Without culling, the near half wins the depth test; its triangles are
    // back faces, drawn with the normal flipped: the picture is the ordinary sphere's.
    // With culling, the near half is dropped and the far half (its front faces, normal
    // flipped by the winding: towards the camera) is seen from inside: a bowl, lit from
    // the upper left, so the ordinary sphere's shading reflected through the centre.
    // Culling that does nothing, culls the wrong side or does not flip fails one of these.
    const TriMesh out = sphere(1.0, 60, 120, {0, 0, 0}, false);  // face normals from the winding
    TriMesh in = out;
    for (size_t t = 0; t < in.triangle_count(); ++t) std::swap(in.indices[3 * t + 1], in.indices[3 * t + 2]);
    View v = test_view(128);
    const Image sphere_image = render(out, v);
    const Image culled = render(in, v);
    v.cull_back_faces = false;
    const Image unculled = render(in, v);
    const double r = sphere_image.pixels_per_unit();
    for (const Image* im : {&sphere_image, &culled, &unculled})
        EXPECT_NEAR(double(covered(*im, v.background)), M_PI * r * r, 0.03 * M_PI * r * r);
    // The light is on the left: the sphere's left half is brighter, the bowl's right half.
    const Rgb bg = v.background;
    EXPECT_GT(luminance(sphere_image, 0, 64, bg), luminance(sphere_image, 64, 128, bg) + 20);
    EXPECT_GT(luminance(culled, 64, 128, bg), luminance(culled, 0, 64, bg) + 20);
    EXPECT_GT(luminance(unculled, 0, 64, bg), luminance(unculled, 64, 128, bg) + 20);
    // Whole pictures: unculled is the sphere, culled is the sphere mirrored, and the two
    // renders of the inside-out sphere differ by far more than their rasterisation noise.
    const double same = mean_abs_diff(unculled, sphere_image), mirrored = mean_abs_diff(culled, sphere_image, true),
                 apart = mean_abs_diff(culled, unculled);
    std::printf("inside-out sphere: |unculled - sphere| %.2f, |culled - mirrored sphere| %.2f, |culled - unculled| %.2f\n",
                same, mirrored, apart);
    EXPECT_LT(same, 1.0);
    EXPECT_LT(mirrored, 2.0);
    EXPECT_GT(apart, 10.0);
}

TEST(Preview, DeterministicAcrossThreadCounts) {
    const TriMesh m = sphere(1.0, 100, 200, {0.3, 0.1, -0.2});
    View v = test_view(200);
    v.azimuth_deg = 20;
    v.elevation_deg = 30;
    v.specular = 0.3f;
    v.threads = 1;
    const Image a = render(m, v);
    v.threads = 2;
    const Image b = render(m, v);
    v.threads = 7;
    const Image c = render(m, v);
    EXPECT_TRUE(a.rgb == b.rgb);
    EXPECT_TRUE(a.rgb == c.rgb);
}

TEST(Preview, SideBySide) {
    const Image a(10, 20, {1, 1, 1}), b(5, 8, {2, 2, 2});
    const Image s = side_by_side({a, b}, 3, {9, 9, 9});
    ASSERT_EQ(s.width, 18);
    ASSERT_EQ(s.height, 20);
    EXPECT_EQ(s.at(0, 0), (Rgb{1, 1, 1}));
    EXPECT_EQ(s.at(9, 19), (Rgb{1, 1, 1}));
    EXPECT_EQ(s.at(11, 10), (Rgb{9, 9, 9}));  // gap
    EXPECT_EQ(s.at(13, 0), (Rgb{9, 9, 9}));   // above the shorter image
    EXPECT_EQ(s.at(13, 6), (Rgb{2, 2, 2}));   // centred: rows 6..13
    EXPECT_EQ(s.at(17, 13), (Rgb{2, 2, 2}));
    EXPECT_EQ(s.at(17, 14), (Rgb{9, 9, 9}));
    const Image none = side_by_side({}, 4, {3, 3, 3});
    EXPECT_EQ(none.width, 1);
    EXPECT_EQ(none.at(0, 0), (Rgb{3, 3, 3}));
}

// Prints its time for information; timings are asserted nowhere (CI is noisy).
TEST(Preview, TwoMillionTrianglesAt1024) {
    const TriMesh m = sphere(1.0, 1000, 1000);  // ~2M triangles
    ASSERT_GT(m.triangle_count(), 1990000u);
    View v;  // defaults: 1024x1024, 2x2 supersampling, all cores
    const auto t0 = std::chrono::steady_clock::now();
    const Image im = render(m, v);
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    std::printf("render: %zu triangles at %dx%d (ss %d) in %.0f ms on %u threads\n", m.triangle_count(), v.width,
                v.height, v.supersample, ms, std::thread::hardware_concurrency());
    EXPECT_GT(covered(im, v.background), 500000u);
}

// View::texture: alternating colours by u colour the sectors of a sphere whose u is its
// longitude; without texcoords, or without a texture, the base colour is used.
TEST(Preview, TextureColoursFromTexcoords) {
    TriMesh m = sphere(1.0, 90, 180);
    m.texcoords.resize(2 * m.vertex_count());
    for (size_t i = 0; i < m.vertex_count(); ++i) {
        const float x = m.positions[3 * i], y = m.positions[3 * i + 1], z = m.positions[3 * i + 2];
        m.texcoords[2 * i] = float(std::atan2(y, x) / (2 * M_PI) + 0.5);
        m.texcoords[2 * i + 1] = z;
    }
    View v = test_view(200);
    v.light = {0, 0, 1};
    v.specular = 0;
    v.ambient = 1;  // flat: the colour is the texture's
    v.background = {0, 0, 0};
    // four sectors of longitude alternate: any view of the sphere sees both colours
    v.texture = [](double u, double) { return int(std::floor(4 * u)) % 2 == 0 ? Rgb{255, 0, 0} : Rgb{0, 0, 255}; };
    const Image im = render(m, v);
    size_t red = 0, blue = 0;
    for (int y = 0; y < im.height; ++y)
        for (int x = 0; x < im.width; ++x) {
            const Rgb c = im.at(x, y);
            if (c.r > 200 && c.b < 50) ++red;
            if (c.b > 200 && c.r < 50) ++blue;
        }
    std::printf("red %zu, blue %zu pixels\n", red, blue);
    EXPECT_GT(red, 3000u);
    EXPECT_GT(blue, 3000u);
    TriMesh plain = m;
    plain.texcoords.clear();
    const Image base = render(plain, v);
    size_t coloured = 0;
    for (int y = 0; y < base.height; ++y)
        for (int x = 0; x < base.width; ++x) {
            const Rgb c = base.at(x, y);
            if ((c.r > 200 && c.b < 50) || (c.b > 200 && c.r < 50)) ++coloured;
        }
    EXPECT_EQ(coloured, 0u);
}

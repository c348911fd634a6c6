// Bark material maps (issue 25 part 1, material/bark_maps.hpp): every species' maps tile
// (periodic in both directions), are deterministic, follow their params (feature count,
// the spots' 2:1 rule), and encode unit normals; pictures for the docs on request.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "bark/bark.hpp"
#include "material/bark_maps.hpp"
#include "preview/preview.hpp"

using namespace cambium;

namespace {

const char* kSpecies[] = {"quaking-aspen", "paper-birch", "red-alder", "sugar-maple", "white-oak",
                          "eastern-redcedar", "coast-redwood", "white-mulberry", "lombardy-poplar", "douglas-fir"};

}  // namespace

// The largest jump across the patch's wrap-around seams is no larger than the largest jump
// between neighbouring texels inside it: the field continues over the edge.
TEST(BarkMaps, EverySpeciesTiles) {
    for (const char* sp : kSpecies) {
        SCOPED_TRACE(sp);
        const material::BarkMaps m = material::make_bark_maps(bark::bark_params_for(sp, 0.6), 128);
        const int n = m.size;
        auto h = [&](int x, int y) { return m.height[size_t(y) * size_t(n) + size_t(x)]; };
        double inner = 0, seam = 0;
        for (int y = 0; y < n; ++y)
            for (int x = 0; x + 1 < n; ++x) {
                inner = std::max(inner, double(std::fabs(h(x + 1, y) - h(x, y))));
                inner = std::max(inner, double(std::fabs(h(y, x + 1) - h(y, x))));
            }
        for (int k = 0; k < n; ++k) {
            seam = std::max(seam, double(std::fabs(h(0, k) - h(n - 1, k))));
            seam = std::max(seam, double(std::fabs(h(k, 0) - h(k, n - 1))));
        }
        std::printf("%-17s %zu features, largest step inside %.3f, across the seams %.3f (cells)\n", sp, m.features,
                    inner, seam);
        EXPECT_GT(m.features, 0u);
        EXPECT_LE(seam, inner + 1e-6);
        float top = 0;
        for (float v : m.height) top = std::max(top, v);
        EXPECT_GT(top, 0.0f);
    }
}

TEST(BarkMaps, DeterministicAndSeeded) {
    bark::BarkParams p = bark::bark_params_for("white-oak", 0.5);
    const material::BarkMaps a = material::make_bark_maps(p, 64), b = material::make_bark_maps(p, 64);
    EXPECT_EQ(a.base_color, b.base_color);
    EXPECT_EQ(a.normal, b.normal);
    EXPECT_EQ(a.orm, b.orm);
    p.seed += 1;
    EXPECT_NE(material::make_bark_maps(p, 64).height, a.height);
    EXPECT_THROW(material::make_bark_maps(p, 8), std::invalid_argument);
    EXPECT_THROW(material::make_bark_maps(p, 5000), std::invalid_argument);
}

// Feature counts are binomial(64 cells, density); spots keep the bark's height <= 2 x width.
TEST(BarkMaps, FeaturesFollowTheParams) {
    for (double density : {0.1, 0.5, 0.9}) {
        bark::BarkParams p = bark::bark_params_for(bark::BarkType::spotted, 0.5);
        p.density = density;
        size_t total = 0;
        for (uint64_t seed = 1; seed <= 20; ++seed) {
            p.seed = seed;
            total += material::make_bark_maps(p, 32).features;
        }
        const double n = 20.0 * material::kCells * material::kCells, mean = n * density;
        EXPECT_NEAR(double(total), mean, 4 * std::sqrt(n * density * (1 - density))) << "density " << density;
    }
    bark::BarkParams p = bark::bark_params_for(bark::BarkType::spotted, 1.0);
    p.spot_raise = false;
    p.spot_height = 50;  // far above the rule: clamped
    p.spot_elongation = 4;
    const material::BarkMaps m = material::make_bark_maps(p, 128);
    const double half = 0.5 * p.spot_size, narrow = 2 * half / std::sqrt(p.spot_elongation);
    float top = 0;
    for (float v : m.height) top = std::max(top, v);
    // The clamp (peak <= 2 x the narrow width), plus the grain (at most 6% of the tallest).
    EXPECT_LE(top, 1.06 * 2 * narrow + 1e-6);
    EXPECT_GT(top, 0.9 * 2 * narrow);  // the clamp is reached (a texel near a peak)
}

TEST(BarkMaps, NormalsAreUnitAndFaceOut) {
    const material::BarkMaps m = material::make_bark_maps(bark::bark_params_for("douglas-fir", 0.8), 128);
    double worst = 0;
    size_t tilted = 0;
    for (size_t i = 0; i < m.normal.size(); i += 3) {
        double l2 = 0, z = 0;
        for (int c = 0; c < 3; ++c) {
            const double v = m.normal[i + size_t(c)] / 255.0 * 2 - 1;
            l2 += v * v;
            if (c == 2) z = v;
        }
        worst = std::max(worst, std::fabs(std::sqrt(l2) - 1));
        EXPECT_GT(z, 0);
        tilted += z < 0.95;
    }
    EXPECT_LT(worst, 0.02);  // 8-bit rounding of each component
    EXPECT_GT(tilted, 0u);   // the ridges slope
    for (size_t i = 0; i < m.orm.size(); i += 3) EXPECT_EQ(m.orm[i + 2], 0);  // not metallic
}

// Every species' maps at 512 as PNG (base colour, normal, occlusion-roughness-metallic side
// by side) in CAMBIUM_BARK_MAPS_OUT (default test-output/material), with their times; each
// PNG decodes to the size written.
TEST(BarkMaps, PicturesOfEverySpecies) {
    const char* env = std::getenv("CAMBIUM_BARK_MAPS_OUT");
    const std::string dir = env ? env : "test-output/material";
    std::filesystem::create_directories(dir);
    for (const char* sp : kSpecies) {
        const auto t0 = std::chrono::steady_clock::now();
        const material::BarkMaps m = material::make_bark_maps(bark::bark_params_for(sp, 0.6), 512);
        const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        std::vector<preview::Image> row;
        for (const std::vector<uint8_t>* map : {&m.base_color, &m.normal, &m.orm}) {
            preview::Image im(m.size, m.size, {0, 0, 0});
            for (int y = 0; y < m.size; ++y)  // v up: row 0 of the image is v = 1
                for (int x = 0; x < m.size; ++x) {
                    const size_t i = 3 * (size_t(m.size - 1 - y) * size_t(m.size) + size_t(x));
                    im.set(x, y, {(*map)[i], (*map)[i + 1], (*map)[i + 2]});
                }
            row.push_back(im);
        }
        const preview::Image sheet = preview::side_by_side(row, 8);
        const std::vector<uint8_t> png = preview::encode_png(sheet);
        ASSERT_GT(png.size(), 24u);
        EXPECT_EQ((uint32_t(png[16]) << 24 | uint32_t(png[17]) << 16 | uint32_t(png[18]) << 8 | png[19]),
                  uint32_t(sheet.width));
        preview::save_png(dir + "/bark-maps-" + sp + ".png", sheet);
        std::printf("%-17s %zu features, %.0f ms at 512 x 512\n", sp, m.features, ms);
    }
}

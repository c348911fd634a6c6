// The flow's texture coordinates on a textured .glb (issue 25 part 6): the u seam is
// invisible. A triangle across the seam (u from just below a whole number to just above)
// samples the bark map across its interior as any other triangle does; before the seam was
// split (mesh/texture_space.hpp) it interpolated u backwards over the whole period, and its
// inside showed texels of the far side of the map. Measured on the decoded .glb and the
// base colour map it embeds, sampled as glTF samples it (KHR_texture_transform scale,
// repeat, v flipped).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "encode/encode.hpp"
#include "engine/engine.hpp"
#include "support/mesh_check.hpp"
#include "support/png_decode.hpp"

using namespace cambium;
using nlohmann::json;

namespace {

struct Texture {
    preview::Image image;
    double scale[2] = {1, 1};
    // Luminance at texture coordinates (u, v) of the mesh (v up, as TriMesh holds them).
    double at(double u, double v) const {
        const double s = u * scale[0], t = (1 - v) * scale[1];  // glTF's t runs down the image
        const int x = std::clamp(int((s - std::floor(s)) * image.width), 0, image.width - 1);
        const int y = std::clamp(int((t - std::floor(t)) * image.height), 0, image.height - 1);
        const uint8_t* p = &image.rgb[3 * (size_t(y) * size_t(image.width) + size_t(x))];
        return (0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]) / 255.0;
    }
};

Texture base_color(const std::vector<uint8_t>& glb) {
    const encode::GlbParts g = encode::split_glb(glb);
    const json& ref = g.doc.at("materials").at(0).at("pbrMetallicRoughness").at("baseColorTexture");
    const json& image = g.doc.at("images").at(g.doc.at("textures").at(ref.at("index").get<size_t>()).at("source").get<size_t>());
    const json& view = g.doc.at("bufferViews").at(image.at("bufferView").get<size_t>());
    const uint8_t* p = g.bin + view.value("byteOffset", size_t(0));
    Texture t;
    t.image = test::decode_png(std::vector<uint8_t>(p, p + view.at("byteLength").get<size_t>()));
    const json& sc = ref.at("extensions").at("KHR_texture_transform").at("scale");
    t.scale[0] = sc[0].get<double>();
    t.scale[1] = sc[1].get<double>();
    return t;
}

}  // namespace

TEST(TextureSeams, TheFlowsSeamIsInvisibleInTheBarkMap) {
    const json doc = {{"species", "white-oak"}, {"seed", 1}, {"lsystem", {{"iterations", 6}}},
                      {"mesh", {{"voxel_size", 0.03}}}, {"foliage", {{"enabled", false}}},
                      {"material", {{"type", "bark"}, {"resolution", 256}}}};
    static std::unique_ptr<Engine> engine = Engine::create_default();
    const RunResult r = engine->run_text(doc.dump(), {});
    const TriMesh m = encode::decode_glb(r.bytes);
    EXPECT_VALID_SOLIDS(m, 0);  // the seam's copies weld back to the closed wood and tubes
    ASSERT_EQ(m.texcoords.size(), 2 * m.vertex_count());
    ASSERT_EQ(m.tangents.size(), 4 * m.vertex_count());  // the normal map's frame
    const Texture tex = base_color(r.bytes);
    ASSERT_GT(tex.image.width, 0);
    // Per triangle: the texels at two points of it 1.5 texels apart in the map (its centroid,
    // and a point toward its first corner). Across the seam as elsewhere they are
    // neighbours in the map; unsplit, the seam's triangles squeeze the whole period of u
    // between their corners, and the two points fall tiles apart.
    const double texel_u = 1 / (tex.scale[0] * tex.image.width), texel_v = 1 / (tex.scale[1] * tex.image.height);
    double seam = 0, seam_unsplit = 0, other = 0;
    size_t n_seam = 0, n_other = 0;
    for (size_t t = 0; t < m.triangle_count(); ++t) {
        double u[3], v[3];
        for (int k = 0; k < 3; ++k) {
            u[k] = m.texcoords[2 * size_t(m.indices[3 * t + size_t(k)])];
            v[k] = m.texcoords[2 * size_t(m.indices[3 * t + size_t(k)]) + 1];
        }
        const double lo = std::min({u[0], u[1], u[2]}), hi = std::max({u[0], u[1], u[2]});
        if (hi - lo > 0.5) continue;  // where a relink moved u's origin (not the seam)
        const double uc = (u[0] + u[1] + u[2]) / 3, vc = (v[0] + v[1] + v[2]) / 3;
        const double reach = std::hypot((u[0] - uc) / texel_u, (v[0] - vc) / texel_v);  // texels to corner 0
        if (!(reach > 1.5)) continue;
        const double e = 1.5 / reach;  // barycentric step toward corner 0
        auto pair = [&](const double* U) {
            const double c = (U[0] + U[1] + U[2]) / 3;
            return std::fabs(tex.at(c + e * (U[0] - c), vc + e * (v[0] - vc)) - tex.at(c, vc));
        };
        if (std::floor(lo) != std::floor(hi)) {  // across a whole number: the seam
            seam += pair(u);
            ++n_seam;
            double w[3];  // the same triangle with its u back in [0, 1): as before the split
            for (int k = 0; k < 3; ++k) w[k] = u[k] - std::floor(u[k]);
            seam_unsplit += pair(w);
        } else {
            other += pair(u);
            ++n_other;
        }
    }
    ASSERT_GT(n_seam, 20u);
    ASSERT_GT(n_other, 1000u);
    seam /= double(n_seam), seam_unsplit /= double(n_seam), other /= double(n_other);
    // The map's own variation: texels of random pairs of points (seed printed).
    const unsigned seed = 25;
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> U(0, 1);
    double random_pairs = 0;
    for (int i = 0; i < 20000; ++i) random_pairs += std::fabs(tex.at(U(rng), U(rng)) - tex.at(U(rng), U(rng))) / 20000;
    std::printf("texel difference 1.5 texels apart: %.4f on %zu seam triangles (%.4f if unsplit), %.4f on %zu others; "
                "random pairs %.4f (seed %u)\n",
                seam, n_seam, seam_unsplit, other, n_other, random_pairs, seed);
    EXPECT_LE(seam, 1.5 * other + 0.005);
    // the test tells: unsplit, the two points fall tens of texels apart round the grain
    // (measured 0.041 against 0.012 split)
    EXPECT_GT(seam_unsplit, 2 * seam);
    EXPECT_LT(seam, 0.5 * random_pairs);
}

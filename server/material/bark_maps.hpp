// Bark material maps (issue 25 part 1): tileable PBR images of a species' bark at an age,
// made from Cambium's own geometric bark model (bark::BarkParams, seed 000 section 4) by
// laying its features out on a flat periodic patch and rasterising them as a height field,
// instead of attaching them to the flow's particles as polygons (server/bark).
//
// The patch is kCells x kCells cells of the bark's sample spacing (around the stem = u,
// along it = v), one sample per cell at a jittered centre, as on a trail; a sample carries
// a feature with probability `density` (a splitmix64 hash of seed, cell: deterministic).
// Feature shapes follow bark.hpp's with the cell as the sample's quad:
//  * spotted: an elliptic lens, semi-axes spot_size x half a cell, stretched round the
//    stem by sqrt(spot_elongation) and shrunk along it by the same, a peak of spot_height
//    x the cell (at most twice its smallest diameter, bark.hpp's 2:1 rule) with a smooth
//    dome profile; spot_raise: raised plates (a shoulder at raise_fraction of the peak out
//    to 0.85 of the rim, rim at spot_cover of the cell);
//  * ribbon: `layers` strips along the stem from the sample, up to ribbon_segments
//    segments each way of ribbon_segment cells, each segment turned by a clamped random
//    walk of the twist (|twist| <= max_twist_deg); layer l stands (l + 1) / layers x
//    ribbon_height cells high and ribbon_width x (1 - 0.4 l / layers) cells wide, its
//    edges rounded.
// The height field is the largest feature height at each texel (features overlapping the
// patch's edges are drawn again one period over, so the field is exactly periodic in both
// directions), plus a grain of periodic value noise (two octaves, elongated along the
// stem) of at most 6% of the tallest feature, which also varies the colour by +-7%.
//
// Maps (size x size, rows from v = 0; u along a row; sRGB bytes):
//  * base_color: the background colour where the height is 0, the feature colour on
//    features (each feature's brightness jittered by +-jitter), darkened by occlusion;
//  * normal: tangent space (x along +u, y along +v, z out of the bark) from the height
//    field's periodic central differences, as glTF's normalTexture encodes it
//    ((n + 1) / 2 x 255);
//  * orm: glTF's occlusion (R: 1 - the depth below the local mean height over about a cell,
//    scaled),
//    roughness (G: 0.92 on furrows, 0.78 on feature tops) and metallic (B: 0).
// period: the patch's size in the bark's units (kCells x sample_spacing, the flow's paper
// units: a mesh's texture coordinates scale one tile onto that arc length).
//
// Contract: deterministic for its inputs; throws std::invalid_argument for a resolution
// outside [16, 4096]; thread safe.
#pragma once
#include <cstdint>
#include <vector>

#include "bark/bark.hpp"

namespace cambium::material {

inline constexpr int kCells = 8;  // the patch's cells along each side

struct BarkMaps {
    int size = 0;
    double period = 0;                 // the patch's side in the bark's units
    std::vector<float> height;         // size x size, in cells (0 = the background)
    std::vector<uint8_t> base_color;   // 3 x size x size
    std::vector<uint8_t> normal;       // 3 x size x size
    std::vector<uint8_t> orm;          // 3 x size x size
    size_t features = 0;               // samples that carry a feature
};

BarkMaps make_bark_maps(const bark::BarkParams& params, int resolution = 512);

}  // namespace cambium::material

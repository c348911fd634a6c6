// Texture coordinates from the particle flow ("uv": "flow"): every mesh
// vertex takes (u, v) from the trails nearest to it, v the arc length along the flow and
// u the position around the loop, so the texture follows the bark grain through the
// branching points, where the blended coordinates of seed 001 section 3.6 turn fast.
//
// Contract: flow_texcoords() interpolates along the two nearest trail segments of
// different particles (segments join consecutive points of one trail on one loop; u is
// interpolated circularly, period 1). v is their inverse-distance mean; u too when the
// two agree within 0.25 (circularly), else the nearest's (across a loop's seam). A vertex
// with no trail within `search` gets the nearest found by widening the search up to 8x,
// else (0, 0). Returns one (u, v) pair per vertex and fills the coverage figures.
// O(vertices x segments per cell) with a uniform hash grid of cell `search`.
#pragma once
#include <vector>

#include "core/trimesh.hpp"
#include "flow/flow.hpp"

namespace cambium::flow {

struct UvStats {
    size_t vertices = 0;
    size_t covered = 0;        // vertices within `within` of a trail segment
    double within = 0;         // the distance used for `covered`
    double max_distance = 0;   // largest vertex-to-nearest-trail distance
    size_t unassigned = 0;     // no trail found at all (uv (0, 0))
};

// Distortion of texture coordinates over a mesh. Per triangle, the
// Jacobian J of the map from the plane (u * u_period, v) to the surface has singular
// values s1 >= s2 (Sander et al. 2001): stretch s1 and s2 are lengths on the surface per
// unit of texture, anisotropy s1 / s2 is 1 for a conformal map. Triangles whose u spans
// more than `seam` (circularly) straddle a seam and are counted apart; so are triangles
// whose uv area is ~0 or whose uv orientation is reversed relative to the majority.
struct UvDistortion {
    size_t triangles = 0, measured = 0;
    size_t seams = 0;       // u span > seam
    size_t degenerate = 0;  // uv area < 1e-12 of the triangle's area
    size_t flipped = 0;     // uv orientation against the majority's
    double anisotropy_median = 0, anisotropy_p90 = 0;     // s1 / s2 over measured triangles
    double stretch_median = 0, stretch_p10 = 0, stretch_p90 = 0;  // sqrt(s1 s2): area scale
};
UvDistortion uv_distortion(const TriMesh& mesh, const std::vector<float>& uv, double u_period, double seam = 0.1);

std::vector<float> flow_texcoords(const TriMesh& mesh, const FlowResult& flow, double search, double within,
                                  UvStats* stats = nullptr);

}  // namespace cambium::flow

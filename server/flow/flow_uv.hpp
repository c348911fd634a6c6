// Texture coordinates from the particle flow (issue 7 item 4: "uv": "flow"): every mesh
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

std::vector<float> flow_texcoords(const TriMesh& mesh, const FlowResult& flow, double search, double within,
                                  UvStats* stats = nullptr);

}  // namespace cambium::flow

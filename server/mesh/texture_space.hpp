// Texture space of a mesh with periodic texture coordinates (the particle flow's, whose u
// runs once round each branch, in [0, 1), and the twig tubes'): the seam where u wraps from
// just below 1 back to 0, and the tangent frame a normal map needs.
//
// split_uv_seams: a triangle whose u values span more than half a period crosses the seam;
// its corners with u < 1/2 are replaced by copies of those vertices with u + 1 (position,
// normal, colour and wind data identical), so that its texture is interpolated across the
// seam (0.98 -> 1.02) and not backwards over the whole period (0.98 -> 0.02). A material
// tiling u a whole number of times (encode/material) samples u and u + 1 alike, so the seam
// is invisible. Every crossing triangle shares the copies of its seam's vertices (one copy
// per vertex), and the surface stays closed: the copies sit bit-identically on their
// originals (tests weld them: tests/support/mesh_check). A triangle that still spans more
// than half a period (a relink of the flow moved u's origin between its corners) is left
// as it is and counted. Returns the counts.
//
// uv_tangents: glTF TANGENT per vertex, xyz the surface direction of increasing u (round the
// branch) orthogonal to the vertex normal, w = +1 or -1 such that cross(normal, xyz) * w is
// the direction of increasing v (up the trail, the flow's direction): the frame of the uv
// map itself, from each triangle's uv Jacobian (dP/du, dP/dv), area weighted per vertex. A
// vertex whose triangles give no direction (degenerate uv) takes one perpendicular to its
// normal. Needs normals and texcoords; call it after split_uv_seams.
#pragma once
#include <cstddef>
#include <vector>

#include "core/trimesh.hpp"

namespace cambium::mesh {

struct SeamStats {
    size_t crossing = 0;   // triangles that crossed the seam and now use copies
    size_t copies = 0;     // vertices added
    size_t unresolved = 0; // triangles still spanning more than half a period
};

SeamStats split_uv_seams(TriMesh& mesh);

// 4 floats per vertex (see above); throws std::invalid_argument without normals and texcoords.
std::vector<float> uv_tangents(const TriMesh& mesh);

}  // namespace cambium::mesh

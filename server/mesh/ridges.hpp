// Ridge discolouration (issue 25 part 3; seed 001 section 5: "the deformed fields
// resulting from PCM may be used as input to a procedural texturing algorithm to modify
// the texture on the branch bark ridge, where a discolouration is observed";
// docs/bark.md, "Ridge discolouration").
//
// Per vertex, D = the PCM deformation at the vertex (compute/pcm_excess.hpp: the PCM
// terms' field less their undeformed blend, in field units; iso = 0.5), and the vertex's
// colour (glTF COLOR_0, which multiplies the material's base colour) is multiplied by
//     factor(D) = 1 - strength * clamp(D / kRidgeReference, 0, 1),
// so bark is darkened where the PCM pushed the surface out (ridges between branches,
// collars), by `strength` where D reaches kRidgeReference, and not at all where D <= 0
// (the interpenetration side) or where no PCM acts. Existing colours (geometric bark's)
// are multiplied; a mesh without colours gets white (255) times the factor. Each mesh gets
// the values at its own vertices.
//
// Contract: a mesh where no vertex is darkened is left exactly as it was (no colours
// added): a program without PCM terms (smooth junctions, cone-blend) changes nothing.
#pragma once
#include <cstddef>

#include "compute/runtime.hpp"
#include "core/trimesh.hpp"
#include "model/field_program.hpp"

namespace cambium::mesh {

// D (field units) at which the darkening is full: a fifth of iso. On ridge-mode trees at
// pcm_width 0.5, pcm_bulge 10 (the default before issue 27; now 20, higher ridges) the
// crotches' ridges reach 0.1-0.2 and collars ~0.05-0.1 (docs/bark.md gives the measured
// figures).
inline constexpr double kRidgeReference = 0.1;

// The multiplier of a vertex's colour for deformation d.
double ridge_factor(double d, double strength);

struct RidgeStats {
    size_t vertices = 0;   // of the mesh
    size_t darkened = 0;   // with factor < 1 (D > 0)
    double max_excess = 0;  // largest D over the vertices
    double min_factor = 1;
};

// Darkens m's colours by its vertices' PCM deformation under prog (on the device).
RidgeStats darken_ridges(const compute::Runtime& rt, const model::FieldProgram& prog, double strength, TriMesh& m);

}  // namespace cambium::mesh

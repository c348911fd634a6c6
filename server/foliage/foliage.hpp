// Foliage: leaves and needles on a skeleton, by species and season (issue 24 part 2;
// docs/foliage.md). A layer of its own above skeleton and species; the engine and the
// encoders use it, it uses neither.
//
//   (the request's "foliage" object is parsed in spec: spec/foliage.hpp, FoliageParams)
//   estimate_count() the number of leaves place() will make, in O(internodes), before any
//                    geometry: for the per-tree limit (kMaxLeavesPerTree; check_count())
//   place()          one LeafInstance per leaf: where its petiole meets the twig (on the
//                    twig's surface), its orientation, scale, mesh variant and colour
//   leaf_meshes()    the few small meshes the instances refer to (glTF
//                    EXT_mesh_gpu_instancing: TRANSLATION = position, ROTATION = rotation,
//                    SCALE = scale on all three axes)
//
// Model (docs/foliage.md, "Model"). An internode carries leaves when it is among the last
// Bearing::tip_internodes of a path to a tip, or thinner than Bearing::max_radius. Along it,
// leaves sit in nodes (Arrangement::per_node leaves each) spaced evenly over its leafy
// part: the internode less the clearance where another internode's wood meets it (its
// parent, its siblings, a child starting part-way along it), so that a petiole does not
// start inside a neighbour's cylinder. Successive nodes turn by Arrangement::divergence
// about the twig. A petiole starts on the twig's tapered surface, leaves it at
// Arrangement::insertion degrees from the axis (twisted into the shoot's plane by
// Arrangement::planar, pulled to the horizontal by Arrangement::droop); the blade's normal
// is the direction between up (+z) and outward from the twig that is perpendicular to
// the petiole. Jitter (angles, scale, colour, mesh variant) comes from a counter-based hash
// of (seed, internode id, node index, draw), so results are identical on every platform.
//
// The leaf's local frame (meshes and rotation): the petiole's base at the origin, the
// petiole and midrib along +y, the blade's upper side facing +z, +x across (x = y cross z);
// texture coordinates u across the blade, v along it (0 at the petiole's base, 1 at the
// tip). Meshes are single open sheets: render them double-sided.
//
// Counts: the number of nodes on an internode is density * leaves_per_metre * shoots *
// leafy length / per_node, rounded by carrying the fraction over to the next internode, so
// the total is floor of the sum (+-1 per node of per_node leaves) and linear in density.
// Deciduous species have no leaves in winter; evergreen ones keep them in every season.
//
// Contract: every function is deterministic for its inputs (seed included), thread-safe
// (no shared state) and takes a Skeleton that Skeleton::from_spec built. place() and
// estimate_count() agree: place() makes per_node * floor(estimate / per_node) leaves.
// Only check_count() throws cambium::Problem; place() allocates its leaves, so
// callers check the estimate against the limit first (check_count()).
#pragma once
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/trimesh.hpp"
#include "skeleton/skeleton.hpp"
#include "species/leaves.hpp"
#include "spec/foliage.hpp"

namespace cambium::foliage {

using species::Arrangement;
using species::Bearing;
using species::Foliage;
using species::LeafHabit;
using species::LeafOutline;
using species::LeafShape;
using species::Phyllotaxis;
using species::Rgb;
using species::SeasonColors;

using spec::FoliageParams;
using spec::LeafOverride;
using spec::Season;
using spec::season_name;

// Default leaves per tree beyond which a request is refused (check_count()).
inline constexpr double kMaxLeavesPerTree = 2'000'000;

// The species' foliage with the request's leaf override applied (what place() and
// leaf_meshes() use).
Foliage effective(const Foliage& species_default, const FoliageParams& params);

// The number of leaves place() makes (before rounding), in O(internodes): 0 when not
// enabled, at density 0, or for a deciduous species in winter.
double estimate_count(const Skeleton& skeleton, const Foliage& foliage, const FoliageParams& params);

// Throws cambium::Problem 422 "limit-exceeded" at pointer + "/density" when estimate >
// limit, with both figures in the detail.
void check_count(double estimate, const std::string& pointer, double limit = kMaxLeavesPerTree);

struct LeafInstance {
    std::array<float, 3> position;  // where the petiole meets the twig: on its surface
    std::array<float, 4> rotation;  // unit quaternion (x, y, z, w), leaf frame -> world
    float scale;                    // uniform: size, season and jitter (meshes are at the
                                    // species' size)
    std::array<float, 3> color;     // linear RGB in [0, 1] (glTF's colour space)
    uint32_t mesh;                  // index into leaf_meshes()
    uint32_t internode;             // index of the twig in skeleton.internodes()
};

// The leaves of the tree, internode by internode in the skeleton's order.
std::vector<LeafInstance> place(const Skeleton& skeleton, const Foliage& foliage, const FoliageParams& params);

struct LeafMesh {
    std::string name;  // "<species or generic>/<shape>/<variant>"
    TriMesh mesh;      // positions, unit normals (+z side), texcoords (u across, v along),
                       // indices; no colours (the instance colour tints it)
};

// How many mesh variants leaf_meshes() makes for this foliage (2 to 4; place() draws
// instance meshes from [0, variant_count)).
uint32_t variant_count(const Foliage& foliage, const FoliageParams& params);

// The leaf meshes of this foliage: broad leaves tens of triangles (the outline sampled
// from the shape, a drooping midrib and cupped halves), needles 3 triangles, scale sprays
// a lobed strip. Depend only on the effective leaf (species' or override), not on the
// seed, season, density or size: trees of one species share them.
std::vector<LeafMesh> leaf_meshes(const Foliage& foliage, const FoliageParams& params);

// The middle of every leaf's blade (petiole plus half the blade along the leaf's +y, at its
// scale), where a caller checks a leaf against the wood.
std::vector<std::array<double, 3>> blade_middles(const std::vector<LeafInstance>& leaves, const Foliage& foliage);

// The instances as one mesh: every leaf's triangles placed, with its colour as 8-bit sRGB
// vertex colours (for CPU pictures and previews; answers keep them instanced).
TriMesh expand(const std::vector<LeafInstance>& leaves, const std::vector<LeafMesh>& meshes);

// Thinning a crown for a level of detail (every `every`-th point kept: indices 0, every,
// 2 every, ...): the largest over the points q of min(distance from q to the nearest kept
// point, cap[q]), exact (a uniform grid of the kept points searched in shells, stopped at
// the cap). 0 for every <= 1 or no points; cap has one entry per point. O(n) expected for
// points spread through a volume.
double thinning_gap(const std::vector<std::array<double, 3>>& points, size_t every, const std::vector<double>& cap);

// Triangles the instances stand for (the "triangles" an answer reports).
size_t instanced_triangles(const std::vector<LeafInstance>& leaves, const std::vector<LeafMesh>& meshes);

}  // namespace cambium::foliage

// Twigs thinner than the grid (issue 24 part 1): explicit tapered tubes for the internodes
// an implicit surface sampled at voxel_size cannot hold, beside the field's mesh of the rest.
//
// Selection (select_tubes): an internode is a tube when its base radius is below
// kTubeRadiusVoxels voxels, or when its parent is a tube (a tube carries only tubes); with
// a root that thin the whole tree is tubes and there is no wood (no_wood). Never a scarred
// internode (its stub and the dimple in its parent are field features; under a tube parent
// it is left out with the lost branch it stands for), never what the model drops (anything
// below a pruned or scarred internode). A pruned tube ends at its cut, flat. `drop` is what
// the wood leaves out: the tubes and everything below them (Skeleton::without; everything
// with no_wood, when there is no skeleton to build a field from).
//
// Why 1.5 voxels: measured by tests/bench/bench_twigs.cpp (docs/spec.md, "Twigs"; a lone
// twig off a thick trunk, three directions, four sub-voxel shifts). Below one voxel of
// radius the field's contour of a twig slanted to the grid breaks into pieces (13 to 29
// components) or disappears; at 1.0 it still breaks on the grid's diagonal (4 pieces) and
// is up to 35 % thin; at 1.25 it holds but is up to 11 % thin (p95 deviation 24 %); from
// 1.5 up it is whole in every case, 6-8 % thin, p95 deviation 14 %, its slices' radii
// within 1.32 of each other (at 2 voxels: 3-5 %, 9 %). The old presets' floor, the species
// tests' "no branch thinner than 1.5 voxels", was the same figure.
//
// Tubes (make_tubes): one closed, consistently outward-oriented 2-manifold component per
// chain: a chain starts at a tube whose parent is wood (or at a thin root), or at a
// lateral, and follows the most aligned continuation child that is a tube (flow::limbs'
// rule); every other child starts a chain of its own. A ring per joint (perpendicular to the bisector of the two
// axes, radius the larger of the incoming tip radius and the outgoing base radius, so a
// sibling starting there starts inside it) and per end, with `tube_sides` vertices placed by
// parallel transport along the chain (no twist); a bent internode's arc (model::InternodeAxis)
// is sampled every 8 degrees of turn. Capped at both ends: a flat cap at the chain's start,
// which lies on the parent's axis (inside the parent's surface: an internode starts on its
// parent's axis, so the tube enters the parent's wood and no gap shows), a cone of height
// tip_radius at the tip (the field's rounded end), flat at a saw cut. Smooth normals (the
// ring's radial direction tilted by the taper; the caps' axis). Texture coordinates
// continue the wood's blended ones: u from the internode's BlobTree frame (model::
// InternodeAxis::frame, the cone's e1 rule), v = the arc length from the root along the
// skeleton's axes (InternodeAxis::v0 + f |b - a|). A ring shares its vertices all round,
// so as on the field's mesh one strip of triangles per ring crosses the u seam.
// Cost: O(tube internodes x sides), whatever the bounding box.
#pragma once
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "core/trimesh.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"

namespace cambium::mesh {

// An internode is a tube when its base radius is below this many voxels (above).
inline constexpr double kTubeRadiusVoxels = 1.5;
// Sides of a tube: one per voxel of its thickest ring's circumference, 4 to 8.
inline constexpr int kMinTubeSides = 4, kMaxTubeSides = 8;
int tube_sides(double radius, double voxel);

struct TubeSelection {
    std::vector<char> tube;  // per internode: meshed as a tube
    std::vector<char> drop;  // per internode: not in the wood (tubes and everything below them)
    size_t tubes = 0;        // internodes with tube set
    double min_radius = 0;   // the thinnest radius of a tube (0: none)
    bool no_wood = false;    // the root is a tube: everything is
    bool any() const { return tubes > 0; }
};

// The tubes of `sk` at `voxel` (above).
TubeSelection select_tubes(const Skeleton& sk, double voxel);

// A coarser level of detail at voxel v leaves out the tubes thinner than kLodTubeVoxels x v
// (a sixteenth of its voxel: sub-pixel where that level is shown), with everything
// they carry: neither tubes nor wood; never the root. The base mesh leaves out nothing.
inline constexpr double kLodTubeVoxels = 1.0 / 16;
void leave_out_thinner(TubeSelection& sel, const Skeleton& sk, double min_radius);

struct TubeStats {
    size_t tubes = 0;       // chains (components)
    size_t internodes = 0;  // internodes drawn
    size_t triangles = 0;
};

// The tubes of `sel` (select_tubes(sk, voxel), or any selection closed under children),
// axes from model::internode_axes(sk, model). With normals and texture coordinates. With
// `tips` whose tip_buds is set, a chain that ends at a branch tip (Internode::terminal, not
// cut) ends in the terminal bud of model::bud_radius: a ring at its crest (kBudSwell L,
// bud_width tip radii) and a cone to its point at L = bud_length tip radii, instead of the
// cone of height tip radius.
TriMesh make_tubes(const Skeleton& sk, const std::vector<model::InternodeAxis>& axes, const TubeSelection& sel,
                   double voxel, TubeStats* stats = nullptr, const spec::Model* tips = nullptr);

// Appends `part` to `into` as separate components: the attributes `into` has are kept
// (normals, texture coordinates: those of `part`, or (0, 0) where it has none; colours:
// `color` for every vertex of `part`), those it lacks are not added. An empty `into` takes
// `part`'s attributes.
void append_part(TriMesh& into, const TriMesh& part, const std::array<uint8_t, 3>& color = {0, 0, 0});

}  // namespace cambium::mesh

// Geometric bark (seed 000 section 4, Hart & Baker, Figs 7-8): polygons attached
// to the particles of the flow (server/flow), in two phases.
//
// Phase 1, background. Each trail is sampled along its arc, a sample after each gap drawn
// uniformly from [0.7, 1.2] x sample_spacing (paper units times the flow's scale; 0.1, the
// ring spacing, by default; a hash of trail and sample index), so the samples make no
// lattice along the trail whose period would show as tiles.
// Each sample gets a quadrilateral (two triangles on its own four vertices, one normal:
// the quad is planar, so that is exact flat shading) in
// the tangent plane at its trail point (which is on the surface): normal n = the field's
// normalized gradient (outward), growth axis a = the trail's direction there made tangent,
// side s = a x n. Sizing rule: along the axis the quad reaches overlap / 2 of the distance
// to the previous and to the next sample of its trail; to each side it reaches overlap / 2
// of the gap to the nearest sample of another trail on that side (samples of other
// particles within 0.6 x the larger of sample_spacing and the two along-trail distances
// along the axis, more to the side than along the normal, at least 0.25 sample_spacing and
// at most max_gap away); a side with no such neighbour takes the other side's gap, or
// sample_spacing. Together the quads cover the surface the trails
// pass over; BarkStats::coverage measures it on probe points: a point at a random tangent
// offset from each sample's trail point (uniform in the ellipse of semi-axes 1.5 x its
// quad's extents along a and s), projected onto the surface by Newton steps (probes that
// do not converge onto it are dropped), is covered when it lies within some quad's
// rectangle (and within half the quad's size of its plane).
//
// Phase 2, foreground. A sample carries a feature when hash(seed, trail, point) / 2^64 <
// density (splitmix64; no global state), so the count is binomial(samples, density).
// Feature sizes are relative to the sample's quad: size = sqrt(width x height).
//  * spotted: a fan of spot_sides triangles, the rim an ellipse in the quad's plane (semi-
//    axes spot_size times the quad's smaller half extents, stretched round the limb by
//    sqrt(spot_elongation) and shrunk along it by the same), the peak min(spot_height,
//    spot_max_height) x size above the centre along n: spots sit in the surface (0.1 of
//    the quad's size by default; with the flat base's sagitta, the most any spot vertex
//    stands above the smooth surface). The peak's height is also clamped to at most twice
//    the spot's width (the rim's smallest diameter): height-to-width <= 2:1. spot_raise: the whole spot
//    raised and enlarged (rim at spot_cover of the quad's half extents, a shoulder ring at
//    0.85 of the rim raised raise_fraction of the height, then the peak; the width is then
//    the shoulder's smallest diameter): alder-like plates rather than aspen/birch lenticels.
//  * ribbon: `layers` strips, each a centreline of nodes on the surface from the particle
//    up and down the trail, up to ribbon_segments segments each way (a random count in
//    [ceil(m/2), m] per layer and way), segment length ribbon_segment x sample_spacing. A
//    segment's direction is the growth axis -- the local branch axis, the direction of the
//    skeletal cone whose nominal surface is nearest (among the terms the cell lists: the
//    distance to its segment less its radius), taken at the step's middle and signed as the
//    trail runs; the trail's own direction on tip caps (the axis within 45 degrees of the
//    normal) -- made tangent at the node and rotated round n by a twist angle that does a
//    clamped random walk, |twist| <= max_twist_deg (steps up to max_twist_deg / 2). So on
//    a lateral the ribbons run along the lateral, not along the trails, which cross it. Each node is projected onto the surface. Layer l
//    (0 = lowest) stands (l + 1) / layers x ribbon_height x size above the surface and is
//    ribbon_width x width x (1 - 0.4 l / layers) wide: a top strip and two side walls down to
//    the surface per segment (6 triangles) and a cap at each end (2 x 2). A layer ends early
//    at its trail's ends (its arc length run out), where the surface turns a projected step
//    off the growth axis by more than max_twist_deg + 1 (in a crotch, on a tip cap), and
//    where the axis at the step's middle turns more than 15 degrees from the axis at its
//    start (a step crossing a crotch from one branch's cone to another's).
// A feature's base vertices (rim, wall feet) lie in the tangent plane, pushed out onto the
// surface where that plane dips inside it (in a crotch), so every feature vertex is on or
// above the surface, and at most its height (plus the tangent plane's sagitta) above it.
//
// Mesh layout (BarkResult): background quads first, quad q = vertices 4q..4q+3 (counter-
// clockwise round n) and triangles 2q, 2q+1 = (4q, 4q+1, 4q+2), (4q, 4q+2, 4q+3); then
// the features in sample order, each on consecutive vertices of its own:
//  * a spot: each facet (a fan triangle; a raised spot's skirt quadrilateral) with its own
//    vertices and flat normal (faceted: neighbouring facets are far from coplanar).
//  * a ribbon layer of n nodes: 6 (n - 1) + 4 triangles, quadrilaterals (A B C, A C D)
//    per segment -- top strip, left wall, right wall -- then the two end caps. The three
//    strips share their vertices along the layer: a pair per node and strip (the top's TL,
//    TR; the left wall's BL, TL; the right wall's BR, TR), whose normal is the unit sum of
//    its two segments' flat normals, except at a crease (the two normals more than 30
//    degrees apart: kCreaseDeg in bark.cpp), where each segment keeps its own pair; so a
//    vertex normal is within 15 degrees of each facet's flat normal. The caps have 4
//    vertices each (flat). 6 n + 8 vertices plus 2 per crease.
// rgb: 3 bytes per vertex. normals per vertex.
//
// Polygon limit: estimate_polygons() counts the samples (one pass over the trail points)
// and returns 2 per sample plus density x the triangles of one feature (a spot's exact
// count; a ribbon's expected count, its random lengths at their mean: ribbons cut short at
// trails' ends or by the twist bound make the actual count lower, the binomial feature
// count can make it a little higher); make_bark throws std::length_error (message "bark:
// estimated N triangles exceed the limit M") when it exceeds params.max_triangles, before
// building anything.
//
// Species and age (bark_params_for): presets for proto/species.json's species, age in
// [0, 1] from smooth young bark (density and heights low, few ribbon layers, young
// colours) to heavily textured old bark. Colours (Little 1994 as the paper uses it):
//   quaking-aspen    pale green-white (young greener, old greyer), black lenticel spots
//   paper-birch      chalk white, dark brown-black lenticels stretched round the stem
//   red-alder        smooth grey, raised near-covering grey-white lichen-like plates
//   sugar-maple      grey-brown plates/ribbons over dark brown furrows
//   white-oak        ash-grey scaly ribbons over dark grey
//   eastern-redcedar red-brown fibrous strips over dark brown, long, many layers
//   coast-redwood    red-brown thick fibrous ribbons, the most layers, over dark red-brown
//   white-mulberry   orange-tan twisted ribbons over brown
//   lombardy-poplar  dark grey ridges over grey-black furrows
//   douglas-fir      corky red-brown ridges over dark brown, tall
//
// Determinism: the result depends only on the inputs and params.seed (threads write
// fixed chunks, concatenated in order), so the same inputs give the same bytes.
//
// Contract: make_bark takes the field program the flow ran on and its result, and params in
// range (asserted: caller mistakes); it throws std::length_error for the polygon limit
// and std::invalid_argument from bark_params_for for an unknown species. Thread safe (no
// shared state).
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "core/trimesh.hpp"
#include "flow/flow.hpp"
#include "model/field_program.hpp"

namespace cambium::bark {

enum class BarkType { spotted, ribbon };

struct Rgb {
    uint8_t r = 0, g = 0, b = 0;
};

struct BarkParams {
    BarkType type = BarkType::spotted;
    uint64_t seed = 1;
    // phase 1
    double sample_spacing = 0.1;  // paper units (x flow scale): arc spacing of samples on a trail
    double overlap = 1.25;        // quad extents = overlap x half the gaps (>= 1 to tile)
    double max_gap = 0.15;        // paper units: gaps to other trails beyond this are not bridged
                                  //   (the flow's max_link: neighbours in a loop are closer)
    // phase 2
    double density = 0.3;  // fraction of samples with a feature, [0, 1]
    // spotted
    double spot_size = 0.6;        // rim semi-axes / the quad's smaller half extents
    double spot_height = 0.3;      // peak height in quad sizes (clamped: height <= 2 x width)
    double spot_max_height = 0.1;  // the most a spot stands above its base, in quad sizes
                                   //   (spots sit in the surface, not spikes on its silhouette)
    double spot_elongation = 1;    // round the limb / along it
    int spot_sides = 8;
    bool spot_raise = false;       // raise and enlarge the whole spot
    double spot_cover = 0.95;      // spot_raise: rim / quad half extents
    double raise_fraction = 0.6;   // spot_raise: shoulder height / peak height
    // ribbon
    double ribbon_width = 0.5;     // lowest layer's width / quad width
    double ribbon_height = 0.3;    // top layer's height in quad sizes
    int ribbon_segments = 3;       // at most this many segments each way from the particle
    double ribbon_segment = 1.0;   // segment length / sample_spacing
    double max_twist_deg = 10;     // bound of the twist from the growth axis
    int layers = 2;
    // colours: features jittered by +-jitter in brightness each; the background by a
    // non-periodic value noise over space of at most +-jitter at each quad corner
    Rgb background{200, 200, 190}, feature{60, 50, 40};
    double jitter = 0.08;
    size_t max_triangles = 4000000;
    bool threads = true;  // TBB over fixed chunks (same result either way)
};

// One feature part: a spot, or one layer of a ribbon.
struct BarkFeature {
    BarkType type = BarkType::spotted;
    uint32_t trail = 0, point = 0;  // trail index in FlowResult::trails, point index
    uint32_t quad = 0;              // its background quad
    uint32_t layer = 0;             // ribbon layer (0 = lowest)
    uint32_t first_triangle = 0, triangle_count = 0;  // its triangles in the mesh
    uint32_t first_node = 0, node_count = 0;          // ribbon: centreline in BarkResult::nodes,
    uint32_t centre_node = 0;                         //   node k at arc v + (k - centre_node) x
                                                      //   segment length of the particle's trail
    float height = 0, width = 0;    // peak / layer height above the surface, smallest width
};

struct BarkResult {
    TriMesh mesh;                      // positions, normals (flat), indices; no texcoords
    std::vector<uint8_t> rgb;          // 3 per vertex
    size_t quads = 0;                  // background quads (the first 4 x quads vertices)
    std::vector<BarkFeature> features; // in sample order
    std::vector<float> nodes;          // ribbon centrelines on the surface, xyz
};

struct BarkStats {
    size_t samples = 0;        // = background quads
    size_t decorated = 0;      // samples with a feature
    size_t spots = 0, ribbons = 0, ribbon_layers = 0;  // ribbons: samples with >= 1 layer (a layer
                                                       //   needs one segment of its trail)
    size_t estimate = 0;       // estimate_polygons()
    size_t vertices = 0, triangles = 0;
    double coverage = 0;       // fraction of probes covered by a quad (header comment)
    size_t probes = 0;
    double mean_width = 0, mean_height = 0;  // quads' world extents
    double max_spot_aspect = 0;              // height / width over spots
    double max_twist_deg = 0;                // largest |twist| used
    size_t clamped_spots = 0;                // spots whose height the 2:1 rule clamped
    double seconds = 0;
};

// The flow starts on a ring a little above the root's base (flow::FlowParams), so its
// trails, and the bark on them, leave the bottom of the trunk bare. extend_to_base()
// prepends to every trail that starts on that ring (its first point within one sample
// spacing of the lowest first point, measured along the root's axis) points stepping
// down: from the first point against the root's axis (base -> tip direction `axis`),
// `spacing` (BarkParams::sample_spacing x the flow's scale) at a time, each projected onto
// the surface, until the plane through `base` normal to the axis; u is kept, v decreases
// by the arc, loop is the first point's. A step the projection cannot keep on the surface
// ends the trail there. Returns the points added. O(trails x points added) field
// evaluations.
size_t extend_to_base(flow::FlowResult& flow, const model::FieldProgram& prog, const std::array<double, 3>& base,
                      const std::array<double, 3>& axis, double spacing);

// Triangles make_bark would make (the expected count: header comment). O(trail points).
size_t estimate_polygons(const flow::FlowResult& flow, const BarkParams& params);

BarkResult make_bark(const model::FieldProgram& prog, const flow::FlowResult& flow, const BarkParams& params,
                     BarkStats* stats = nullptr);

// Presets (header comment). species: a proto/species.json name; age in [0, 1] (clamped).
BarkParams bark_params_for(const std::string& species, double age);
// The generic young-to-old preset of a bark type (grey-brown colours).
BarkParams bark_params_for(BarkType type, double age);
// The species bark_params_for knows.
std::vector<std::string> bark_species();

}  // namespace cambium::bark

// Field program: the flat list of terms a model builds from a skeleton, in the layout of
// kernels/field.h, plus what the evaluator needs to bound each term.
//
// Contract: build() takes a skeleton built from a validated spec; it never throws for
// caller data. Each term comes with a box beyond which it cannot matter (term_box) and
// conservative bounds of its value over any ball (term_bounds); the evaluator relies on
// both for exactness, so every builder states them for the math it emits.
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "kernels/field.h"
#include "skeleton/skeleton.hpp"

namespace cambium::model {

using Point = std::array<double, 3>;

struct PrimBounds {
    uint32_t slot = 0;               // first slot of the term in FieldProgram::prims
    int32_t opcode = 0;              // CM_OP_*
    Point a{}, b{};                  // skeletal segment (the parent's, for a pair)
    Point a2{}, b2{};                // CB_PAIR: the child's segment
    double support_radius = 0;       // CONE: field is 0 beyond this distance from the segment
    double support = 0;              // CONE: R, support of the distance field itself
    double lipschitz = 1;            // CONE, CB_CONE: bound on |grad| of the distance part
    double rmin = 0, rmax = 0;       // CB_*: bounds of the radius r(x) the term subtracts
    Point box_lo{}, box_hi{};        // EXPR: the term is 0 outside this box
    uint32_t instructions = 0;       // EXPR: instruction slots after the header
    int32_t internode = -1;          // skeleton index it came from (the child, for a pair)
};

struct FieldProgram {
    std::vector<float> prims;        // CM_PRIM_STRIDE floats per slot
    std::vector<PrimBounds> bounds;  // one per term
    uint32_t combine = CM_COMBINE_SUM;
    std::string description;         // canonical text of the model parameters (cache key part)
    size_t size() const { return bounds.size(); }
    bool is_distance() const { return combine == CM_COMBINE_MIN; }
};

// The model the spec names ("blobtree" or "cone-blend").
FieldProgram build(const Skeleton& skeleton, const spec::Model& params);

// Checks that prog is a program the kernels and the host evaluators know (kernels/field.h):
// the combine operator; every term's opcode (and that it is the one its bounds record);
// every EXPR instruction, with the stack's depth and balance; the items of PCM2 and PCMN
// terms (CONE or BENT_CONE), their count, members and bend flag; and that no record runs
// past the program's end. Throws std::logic_error naming the first fault and its slot.
// The builders check their output; compute::evaluate, preview::trace and the flow check a
// program again before it reaches a kernel, where an opcode the kernels do not know gives
// CM_BAD_OPCODE_VALUE (NaN), which a min-combined program or a PCM's maximum may hide.
void check_program(const FieldProgram& prog);

// The slots of a cone item (CONE or BENT_CONE) of a PCM2 or PCMN term.
inline int item_slots(const float* item) {
    return int(item[CM_SLOT_OP]) == CM_OP_BENT_CONE ? CM_OP_SLOTS_BENT_CONE : CM_OP_SLOTS_CONE;
}

// seed 001 sections 3.1-3.6, a BlobTree flattened into terms (server/model/blobtree.cpp,
// docs/model.md): one skeletal cone per internode (r_cb = r_b - r_t, iso offset
// d_i = min(r_b, r_t), Wyvill field calibrated so a lone cone's surface is at its
// nominal radius), summed; bulge reduction at a tip (eq 3); with "ridge" junctions the
// tip branches combined by PCM (eq 4) and summed with the basal internode (eq 5), each
// displaced by eq 6 and the basal shortened by eq 7; PCM collars at laterals; pruning
// by a CSG half-space; scars as stubs with negative fields; Barr bends; and per-cone
// texture frames for the blended texture coordinates.
FieldProgram build_blobtree(const Skeleton& skeleton, const spec::Model& params);

// The axis of each internode as the BlobTree's cone draws it, with the cone's texture
// frame (blobtree.cpp): for explicit geometry that has to meet the field's surface and
// continue its blended texture coordinates (mesh/twigs.hpp). The frames follow the
// builder's rule: e1 parallel-transported from the root (the parent's e1 projected off the
// internode's axis), v the arc length from the root along the skeleton's axes (a lateral's
// v starts at its parent's v at parent_t); u = atan2(w . e2, w . e1) / 2 pi + 1/2 for a
// direction w off the axis. A Barr bend (blobtree, "bend" > 0, not pruned or scarred,
// the builder's limit on the angle) makes the axis a circular arc from start to end; its
// cone's frame is the bend's: e1 the outward normal of the arc, e2 the normal of its plane.
// Internodes the builder drops (below a pruned or scarred one) get their frames all the same.
struct InternodeAxis {
    Point a{}, b{};                 // the internode's start and end
    double v0 = 0;                  // texture v at a
    Point e1{};                     // straight: the u = 1/2 direction, perpendicular to b - a
    bool bent = false;
    Point centre{}, er{}, et{}, ez{};  // bent: the arc's circle (a = centre + radius er, et the tangent at a)
    double radius = 0, arc = 0;     // bent: the circle's radius and the arc's length
    // At fraction f of the axis (f in [0, 1]): its point, unit tangent and texture frame.
    Point point(double f) const;
    Point tangent(double f) const;
    void frame(double f, Point& u_e1, Point& u_e2) const;
};
std::vector<InternodeAxis> internode_axes(const Skeleton& skeleton, const spec::Model& params);

// Terminal buds ("model": {"tips": "bud"}). Seed 001 section 4 names its hemispherical tip
// caps as a defect ("more work needs to be done to correctly model the branch tips"); a
// growing shoot ends in a terminal bud, an ovoid of bud scales wider than the twig below and
// pointed. Past the tip of every terminal internode (Internode::terminal, not cut, not
// scarred) of tip radius r, along the axis's tangent there, a solid of revolution of length
// L = bud_length r whose radius runs linearly from r at its base to bud_width r at
// kBudSwell L and to kBudPoint r at L. The field takes it as the union of two cones with the
// twig's (blobtree.cpp emit_bud), the tubes as two rings and an apex (mesh/twigs.cpp).
inline constexpr double kBudSwell = 0.35, kBudPoint = 0.1;
// The profile's radius at distance s past the tip (0 beyond L).
double bud_radius(const spec::Model& params, double tip_radius, double s);

// The slot a brick (the ball of radius rho around p) should list for term i, which
// term_bounds gives with its bounds: the term's own, or a cheaper term with the same
// values over the ball -- a PCM2 term whose item is exactly zero there is its other item's
// cone, a PCMN term with one member left non-zero that member's -- or kNoSlot where the
// term is exactly zero over the ball (blobtree.cpp).
constexpr uint32_t kNoSlot = 0xFFFFFFFFu;

// Bounds of an EXPR term by interval evaluation of its instructions (blobtree.cpp); with
// slot, also the slot to list (kNoSlot above) for a PCM2 or PCMN term, from the same item
// intervals.
std::pair<double, double> expr_bounds(const FieldProgram& prog, size_t i, const Point& p, double rho,
                                      uint32_t* slot = nullptr);

// PCM deformation pcm(s) of kernels/field_math.inc in double, and its largest value over
// the propagation region (the bulge amount, in field units).
double pcm_deform(double s, double w, double k);
double pcm_bulge_max(double w, double k);

// seed 000 section 2 (Hart & Baker): f = min over (parent, child) internode pairs of the
// cone blend e(x) - r(x), with the radius blend, cubic swelling and reaction wood the
// parameters select; an internode with no connection is a lone cone. See docs/model.md.
FieldProgram build_cone_blend(const Skeleton& skeleton, const spec::Model& params);

// A model's parameters after defaults, with the builder's version (core/versions.hpp),
// as JSON (part of every cache key); describe() is its canonical text (sorted keys,
// numbers that round-trip).
nlohmann::json describe_json(const spec::Model& params);
std::string describe(const spec::Model& params);

// Axis-aligned box outside which term i cannot matter: a summed term is 0 there, a
// min-combined term is >= band there.
void term_box(const FieldProgram& prog, size_t i, double band, Point& lo, Point& hi);

// Conservative bounds {lower, upper} of term i's value (the summed field, or the
// min-combined distance) over the ball of radius rho around p, including the float
// rounding of the kernels.
// With slot, also the slot the ball should list for the term (kNoSlot above), from the
// same interval evaluation.
std::pair<double, double> term_bounds(const FieldProgram& prog, size_t i, const Point& p, double rho,
                                      uint32_t* slot = nullptr);

// The support radius R of the Wyvill field (1 - d^2/R^2)^3 whose value at distance
// `offset` equals CM_ISO.
double wyvill_support_for_offset(double offset);

// Host-side double-precision distance from point p to a CONE term's skeletal cone,
// matching the kernel's distance (used for conservative bounds), and the same for any
// cone slot (kernels/field.h layout).
double prim_distance(const FieldProgram& prog, size_t i, const Point& p);
double cone_slot_distance(const float* slot, const Point& p);

// Wyvill kernel value for a distance d and support R (double precision).
double wyvill(double d, double R);

// Distance from p to the segment [a, b] and to the convex hull of four points.
double segment_distance(const Point& p, const Point& a, const Point& b);
double hull4_distance(const Point& p, const Point& a, const Point& b, const Point& c, const Point& d);

}  // namespace cambium::model

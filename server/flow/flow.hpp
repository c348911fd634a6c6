// Particle flow on the implicit surface (seed 000 section 3, Hart & Baker,
// Table 1 and Figs 5-6): a chain of particles constrained to the tree surface, pushed from
// the trunk base to the tips. The trails of the particles are the grain of the bark.
//
// What it does, step by step (100 steps per simulated second):
//  * A ring of particles around the root internode, a little above its base, with an
//    initial upward velocity along the root axis (and optionally a tangential one, for
//    spiral bark); neighbours are linked into a loop.
//  * On the device (kernels/flow.cl, math in kernels/flow_math.inc, the same math on the
//    host in server/flow/flow_host.hpp): forces from zero-rest-length damped springs to
//    the two neighbours and from the "beam", a damped spring tying each particle to the closest
//    point of its limb's skeletal segment; semi-implicit Euler (v += a dt, v made tangent,
//    x += v dt); then Newton projection back onto the surface along the field gradient.
//  * On the host, between steps: each particle is assigned to the internode whose axis
//    (skeletal segment; a bent internode's arc, FlowParams::axes) is nearest, among its
//    current internode, the parent, children and siblings, with 5% hysteresis (between
//    limbs only with limb_hysteresis_only: between the internodes of one limb it brakes
//    the ring at every joint, the beam pulling a particle back to the end of the internode
//    it has passed): the skeleton's Voronoi partition, which near a junction
//    hands a child the part of the parent's surface around the child's base, so that a
//    ring rising past a branch wraps round it and its two ends meet above it;
//    a link longer than max_link gets a particle inserted at its midpoint (projected on
//    the host), one shorter than min_link loses its second particle (loops keep >= 3);
//    links whose two particles are on different limbs are relinked by Table 1 of the
//    paper, which cuts a loop that straddles several limbs into one loop per limb (a loop
//    that Table 1 has not cut after force_relink_steps is cut at every change of limb,
//    Cambium's fallback: without it a chain stretched between two limbs whose ends never
//    meet, as at the cone blend's ledges, fills with particles for ever); a loop
//    stops when it passes its limb's tip (every particle on the limb's terminal internode
//    and the mean axial parameter there >= 1: the loop is on the tip cap);
//  * Cambium's fallbacks (all off with FlowParams::fallbacks = false, "flow": {"fallbacks":
//    false}: the flow by itself, docs/flow.md): forced relinks, the loop cap, and
//  * Cambium's rings (FlowParams::feed_limbs, see "Why rings" below): a limb is "wanted"
//    once a loop on its parent limb has passed its base (every child limb of a limb whose
//    tip a loop reached, the root's limb from the start); a wanted limb, not yet reached,
//    with no particle on it gets a ring of its own (FlowStats::spawned): on its first
//    internode where it is clear of the parent ((r_parent + 2 r_child) / sin(angle) along
//    its axis, at most half the internode), or beyond the furthest point a loop on it had
//    reached; a loop that stalls is stopped and a ring starts 2 max_link further up its
//    limb (FlowStats::restarts), its child limbs below that point become wanted. At most
//    8 rings per limb (the root's counts), each at least 2 max_link beyond the last; once
//    they are spent every child limb of that limb is wanted. A ring's particles start
//    with the arc length v of the loop that wanted it, at initial_speed along the axis,
//    projected from the axis ray when Newton from the nominal radius overshoots a thin
//    limb's steep field into its flat outside.
//
// "On the surface" is where the program's output (kernels/field.h, what the mesher
// contours at 0: CM_ISO - F for the summed blobtree, the clamped distance for the
// min-combined cone blend) is 0, so drift is |output| after projection: in field units
// for blobtree, in distance units for cone-blend; FlowStats also gives it as a distance
// for both (|output| / |gradient|).
//
// Limbs. A limb is a chain of internodes from a limb's first internode through, at each
// tip, the continuation child (parent_t = 1) whose direction is closest to the parent's;
// every other child starts a new limb. The root starts limb 0. Each limb has one tip, its
// last (terminal) internode's end; FlowStats counts tips per limb.
//
// Scaling. The paper's parameters are in the units of its figures, whose trunk has base
// radius 0.5 (footnote 3: trunk radii 0.5 -> 0.3, branch 0.2 -> 0.1; our
// proto/examples/two-branch.json). Here lengths are multiplied by
//     scale = root base radius / 0.5        (FlowParams::scale = 0 selects this)
// so max_link = 0.15 scale, min_link = 0.05 scale, initial speed = 2 scale per second,
// the ring's spacing 0.1 scale, its height above the root's start 0.25 scale; times are
// not scaled (100 steps per second) and neither are the spring and damping constants:
// with unit mass the accelerations k x and c v scale like lengths, so a tree scaled by s
// flows like the original scaled by s (up to float rounding), in the same number of steps.
//
// Limits (so a run never runs away): at most max_particles live particles (beyond that
// long links are no longer split, FlowStats::particle_limit_hit) and max_steps steps
// (FlowStats::step_limit_hit); a loop whose mean position along the skeleton (distance
// from the root's start through the internodes) advances by less than stall_speed *
// stall_steps / steps_per_second within stall_steps steps is stopped (and restarted as
// above; without feed_limbs its limb's tip stays unreached unless another loop reaches
// it). A particle the projection loses (off the surface by more than min_link / 4 after
// a step, or on a flat part of the field) is taken out of its loop (FlowStats::lost) and
// its trail ends at its last verified point. Each step costs O(particles + limbs) host
// work plus one kernel launch; Table 1 walks a loop once per straddling link.
//
// Why rings. Table 1 read literally cuts off a run of a single particle that has changed
// limb (its two ends coincide, so the pinch test always holds): at a branch point the
// first particle the Voronoi assignment hands to the child is cut off at once, then the
// next, and so on, so the ring falls apart into one-particle loops at the first few
// branch points (on the 1,000-internode benchmark tree 197 of the 363 loops that ever
// lived reached their tip as one particle, 73 as two). A one-particle loop has no link
// to stretch, so the split rule never re-inflates it, and at each fork it follows one
// child: the other children get no particle at all. That, not the gating, hysteresis,
// stall or spacing parameters, is why the flow alone reaches 172 of the 583 tips
// (blobtree; 146 cone-blend). Requiring runs of 2 or 3 particles before a cut makes it
// worse (97 and 80 tips: the runs on thin limbs then never pinch), so Table 1 is kept
// as the paper gives it and the rings above feed the limbs it starves. With them 582 of
// the 583 tips are reached for both models (583 counting shared caps, FlowStats::tips_shared);
// the one left, twig 490, and its sibling 491
// start at the same point and end 0.0095 apart (radius 0.02): one surface round two
// almost coincident axes, where a particle belongs to whichever is nearer, and no loop
// stays on 490 up to its tip through its 8 rings (491's tip is reached).
// A restart leaves a gap of 2 max_link in its limb's trails (a spawned ring at a limb's
// base does not: the parent loop is there).
//
// Loop cap. Where two limbs that are not parent, child or sibling cross and their surfaces
// merge (crowns have such crossings), a chain tied by its beams to one limb is projected
// onto the other's surface; its links stretch across the blend, split, and the inserted
// particles stretch again: on the gen_tree.py seed 2 tree this ran to the 50,000-particle
// limit. A loop holding kLoopCap (4) times what a loop hugging its widest internode can
// hold after merging (2 pi r / min_link) splits no more and is stopped as stalled (so it
// restarts further up with the rings): FlowStats::loop_cap_hits.
//
// Crossing trails. Nothing in the paper's forces drives a particle along a limb: it keeps
// the momentum of the ring's upward start, the beam's damping acts along the beam only and
// the links' along the links. On a limb leaving at a wide angle that upward momentum turns
// into motion round the limb (the velocity is made tangent to the surface), so particles
// of one loop circle the limb in opposite senses and their trails cross (docs/flow.md,
// Fig. 6 picture, the lateral of the two-branch tree). Putting a particle's velocity
// along the new axis when it is handed to a branch straightens those trails but made the
// 1,000-internode benchmark tree run away (splits without end, drift 0.31), so it is not
// done; open.
//
// Determinism: the same inputs on the same device give the same result (host order is
// fixed, kernels are per-particle and do not reduce).
//
// Contract: simulate() takes a Runtime (flow_program built), a FieldProgram built from the
// skeleton it is given, and params in range (asserted: caller mistakes); it throws
// std::runtime_error only for OpenCL failures. Thread safety: it makes its own queue and
// kernels, so concurrent calls on one Runtime are fine.
#pragma once
#include "core/versions.hpp"
#include "core/cancel.hpp"
#include <array>
#include <cstdint>
#include <functional>
#include <vector>

#include "compute/runtime.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"

namespace cambium::flow {

// Part of every cache key of what simulate() makes (with the flow kernels' hash; the
// table is core/versions.hpp): bumped whenever the host algorithm changes the trails for
// the same inputs.
constexpr int kAlgorithmVersion = versions::flow;

// A loop of the chain at one step: its particles' positions in link order (closed: the
// last links to the first) and each particle's limb (flow::limbs order).
struct ChainLoop {
    std::vector<std::array<float, 3>> points;
    std::vector<int32_t> limbs;
};
// Seed 000 Fig 5 ("before and after relinking"): the loop Table 1 is about to cut, and the
// loops its particles are in right after; called at every cut until it returns true.
using RelinkObserver = std::function<bool(const std::vector<ChainLoop>& before, const std::vector<ChainLoop>& after)>;

struct FlowParams {
    double scale = 0;  // paper unit in caller units; 0: root base radius / 0.5
    // seed 000 section 3 defaults, in paper units (times scale)
    double steps_per_second = 100;
    double initial_speed = 2;     // along the root axis, paper units / s
    double tangential_speed = 0;  // around the root axis (right-handed), paper units / s
    double max_link = 0.15, min_link = 0.05;
    double link_k = 100, link_damping = 1;   // between linked particles
    double beam_k = 100, beam_damping = 10;  // between a particle and its limb's skeleton
    // Cambium's choices
    double ring_spacing = 0.1;      // initial distance between ring neighbours, paper units
    double start_height = 0.25;     // ring height above the root's start (capped at 1/4 of its length)
    bool gate_at_tips = false;      // true: a particle moves to a child at its internode's
                                    //   tip only past that tip (t > 1); false: nearest axis
    double hysteresis = 0.05;       // another axis must be this much nearer to take a particle
    int projection_iterations = 3;  // Newton steps per time step (Witkin-Heckbert projection)
    size_t max_particles = 50000;   // live particles at once
    size_t max_steps = 20000;       // 200 simulated seconds
    double stall_speed = 0.05;      // paper units / s: a loop whose mean position along the
    int stall_steps = 100;          //   skeleton advances slower than this over this many
                                    //   steps is stopped (stuck: circling, or in a crotch)
    bool feed_limbs = true;         // Cambium's rings on limbs no loop feeds and after stalls
                                    //   (false: the flow as the paper gives it; header comment)
    bool fallbacks = true;          // false: none of Cambium's fallbacks (no rings on starved
                                    //   limbs or after stalls, no forced relinks, no loop cap):
                                    //   the flow by itself, spawned = restarts = forced_relinks =
                                    //   loop_cap_hits = 0 ("flow": {"fallbacks": false})
    int force_relink_steps = 150;   // a loop straddling limbs this long is cut at every
                                    //   change of limb (relink_table1 without the pinch test)
    bool limb_hysteresis_only = false;  // true: hysteresis only between limbs, none between the
                                        //   internodes of one limb, where it brakes the ring at
                                        //   every joint (docs/flow.md: more tips on most presets
                                        //   without fallbacks, but the benchmark tree's flow
                                        //   2x the steps and a 40x drift; so not the default)
    int trail_every = 5;            // a trail point every this many steps (and at birth and death)
    bool trails = true;             // false: statistics only
    // The model's axes (model::internode_axes): a bent internode's (Barr bend) beam and
    // assignment follow its arc, not its chord. Empty: every axis straight.
    std::vector<model::InternodeAxis> axes;
    CancelCheck cancelled;          // polled every step: true -> throws Cancelled (not hashed)
    RelinkObserver on_relink;       // called at Table 1 cuts until it returns true (not hashed)
};

struct TrailPoint {
    float x, y, z;
    float u;        // position around the flow, [0, 1), in circumferences of the root's ring:
                    // a material coordinate the particle carries from its birth (i / N on the
                    // root's ring; on a ring started on a limb, i / N times r_limb / r_root;
                    // an inserted particle takes the circular mean of its neighbours', or the
                    // first's across a loop's seam). So u is continuous along every trail
                    // through branching points: a loop cut off for a limb keeps the part of
                    // the range its particles had and closes with a seam (a step of more than
                    // 0.25); the bark texture keeps one density, shrinking with the limb.
    float v;        // arc length travelled since the ring (an inserted particle starts at
                    // the mean of its neighbours')
    uint32_t loop;  // id of the particle's loop at that point (loops cut by relinking get new ids)
};

struct Trail {
    uint32_t particle = 0;     // particle id (birth order)
    float u0 = 0;              // birth parameter: i / N on the ring, circular mean of the
                               // neighbours' for an inserted particle
    bool reached_tip = false;  // its loop stopped at a tip
    std::vector<TrailPoint> points;
};

struct FlowStats {
    double scale = 0;  // the scale used (see the header comment)
    double u_period = 0;  // world length of u = 1: the circumference of the root's ring
    size_t tips_total = 0, tips_reached = 0;
    size_t tips_shared = 0;               // of tips_reached: not reached by a loop of their own, but
                                          //   their end lies within the tip radius of a reached
                                          //   tip's end (the two share one cap)
    std::vector<int64_t> unreached_tips;  // skeleton ids of the terminal internodes not reached
    size_t relinks = 0;                   // loop cuts by Table 1 (each splits one loop in two)
    size_t forced_relinks = 0;            // cuts by the fallback (force_relink_steps), not in relinks
    size_t splits = 0, merges = 0;        // particles inserted / removed on link length
    size_t loop_cap_hits = 0;             // splits refused: the loop held 4 x 2 pi r / min_link
                                          //   particles already (r: its widest internode)
    size_t loops = 0;                     // loops ever (the rings and every cut)
    size_t loops_stalled = 0;
    size_t spawned = 0;             // rings started on wanted limbs with no particle (Cambium's addition)
    size_t restarts = 0;            // rings started further up a limb after a stall (Cambium's addition)
    size_t spawn_failed = 0;        // rings of either kind not started: fewer than 3 particles projected
    size_t lost = 0;                // particles the projection lost (more than min_link / 4
                                    // off the surface, or a flat field), removed from their loop
    double max_drift = 0;           // max |output| after projection (field or distance units)
    double max_drift_distance = 0;  // the same as a distance: max |output| / |gradient|
    // Crossing trails on the laterals (every limb but the root's): linked neighbours of a loop
    // of 3 or more on one lateral limb whose angular order round their internode's axis
    // swaps (the signed angle from one to the other passes through 0 within a quarter turn:
    // their trails cross), per world unit (metre) of trail travelled on laterals.
    size_t lateral_crossings = 0;
    double lateral_trail_length = 0;  // world units travelled by particles on laterals
    double crossings_per_m = 0;       // lateral_crossings / lateral_trail_length
    // Per limb (flow::limbs order): the most particles a loop of its own (every particle on
    // that limb) held there, 0 where no such loop ever was (the diagnosis in docs/flow.md).
    std::vector<uint32_t> limb_peak;
    size_t particles = 0;           // peak live particles
    size_t particles_total = 0;     // particles ever
    size_t steps = 0;
    double particle_steps = 0;  // sum over steps of live particles
    bool particle_limit_hit = false, step_limit_hit = false;
    double seconds = 0, kernel_seconds = 0;  // wall time of simulate() and of the device steps
};

struct FlowResult {
    std::vector<Trail> trails;  // by particle id
    FlowStats stats;
};

// Runs the flow to completion (every loop stopped) or to a limit. See the header comment.
FlowResult simulate(const compute::Runtime& rt, const model::FieldProgram& prog, const Skeleton& skeleton,
                    const FlowParams& params = {});

// Table 1 of seed 000 (the relinking algorithm) on the link (a, b), b = next(a), over any
// chain representation: next(i) gives the particle after i, limb(i) its limb, d2(i, j)
// the squared distance between two particles, link(i, j) makes j follow i (and i precede
// j). The extracted text's "b = limb(b)" is the walk to the next particle, b = next(b):
//   relinked = FALSE; b0 = b; a0 = a
//   while limb(a0) != limb(b0)
//     repeat
//       a = b; b = next(b)
//       if b = a0 then return(relinked)
//     until limb(a) != limb(b) & |x(b0) - x(a)|^2 < |x(b) - x(a)|^2
//     relinked = TRUE
//     unlink(a0, b0); link(a, b0); unlink(a, b); link(a0, b)
//     b0 = b
//   return(relinked)
// Each cut closes the loop b0 .. a and leaves a0 linked to b: a loop that straddles
// several limbs is cut, where its two ends on a limb have come closer together than the
// straddling link, into one loop per limb. Returns the number of cuts (0: not relinked).
//
// require_pinch = false drops the distance test from the until-condition (every change of
// limb is cut): Cambium's fallback for a loop that has straddled limbs for
// FlowParams::force_relink_steps without Table 1 cutting it, not the paper's.
template <class Next, class Limb, class D2, class Link>
size_t relink_table1(uint32_t a, uint32_t b, Next next, Limb limb, D2 d2, Link link, bool require_pinch = true) {
    size_t cuts = 0;
    const uint32_t a0 = a;
    uint32_t b0 = b;
    while (limb(a0) != limb(b0)) {
        do {
            a = b;
            b = next(b);
            if (b == a0) return cuts;
        } while (!(limb(a) != limb(b) && (!require_pinch || d2(b0, a) < d2(b, a))));
        ++cuts;
        link(a, b0);
        link(a0, b);
        b0 = b;
    }
    return cuts;
}

// Helpers exposed for tests and for callers that want the same geometry.

// Limb of each internode and the terminal internode of each limb (see Limbs above).
struct Limbs {
    std::vector<int32_t> limb_of;    // per internode
    std::vector<uint32_t> terminal;  // per limb: index of its last internode
    std::vector<uint32_t> first;     // per limb: index of its first internode
};
Limbs limbs(const Skeleton& skeleton);

// The scale FlowParams::scale = 0 selects: root base radius / 0.5.
double default_scale(const Skeleton& skeleton);

// Spatial index of the program's terms: cells of side `cell`; each cell's CSR row lists
// every term whose model::term_box (with `band`) reaches the cell grown by `margin`, so a
// point anywhere within `margin` of its cell sees the exact field. Row 0 is empty (cells
// no term reaches).
struct TermCells {
    double cell = 0;
    std::vector<uint32_t> begin, list;  // CSR over rows
    std::vector<uint64_t> keys;         // sorted cell keys of rows 1..
    uint32_t row(float x, float y, float z) const;
};
TermCells index_terms(const model::FieldProgram& prog, double cell, double margin, double band);

// The kernel parameter block (kernels/flow_math.inc CM_FLOW_*) for given params and scale,
// and the band a min-combined program is evaluated with.
std::array<float, 8> kernel_params(const FlowParams& params, double scale);

}  // namespace cambium::flow

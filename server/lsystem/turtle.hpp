// 3D turtle interpretation of a module string into skeleton internodes (ABOP, Prusinkiewicz
// & Lindenmayer, "The Algorithmic Beauty of Plants", section 1.5).
//
// Frame
// -----
// The turtle state is a position P and a right-handed orthonormal frame of unit vectors
// H (heading), L (left), U (up) with H x L = U. It starts at the origin with
//     H = (0, 0, 1)   (world up, +z),   L = (-1, 0, 0),   U = (0, -1, 0).
// Rotations are written as in ABOP eq. 1.1: [H' L' U'] = [H L U] R, with right-handed
// rotation matrices (c = cos a, s = sin a)
//     R_U(a) = | c -s  0 |    R_L(a) = | c  0  s |    R_H(a) = | 1  0  0 |
//              | s  c  0 |             | 0  1  0 |             | 0  c -s |
//              | 0  0  1 |             |-s  0  c |             | 0  s  c |
// i.e. R_U(a): H' = c H + s L (the heading turns towards L), L' = -s H + c L;
//      R_L(a): H' = c H - s U (the heading dips away from U), U' = s H + c U;
//      R_H(a): L' = c L + s U, U' = -s L + c U.
// (ABOP prints these matrices transposed; the sign only fixes which way is "left"/"down".
// Here "+" turns H towards L and "&" pitches H away from U, as the words say.)
// After each rotation the frame is re-orthonormalised (Gram-Schmidt on H, then L).
//
// Symbols (a = first parameter if present, else TurtleParams::angle, in degrees)
// -------
//   F(l)  draw an internode of length l (default TurtleParams::step) from P along H;
//         P moves to its end. Its parent is the internode drawn last in the current
//         branch context (after a '[' that is the internode the branch starts on), or
//         -1 if there is none yet. Lengths must be finite and > 0.
//   f(l)  move by l along H without drawing. Allowed only while no internode has been
//         drawn at all (it then just moves where the first root starts); after any
//         internode has been drawn it raises Problem 422 invalid-lsystem, because the
//         next F would not start on its parent and the skeleton would come apart.
//   + -   turn left / right: R_U(+a) / R_U(-a).
//   & ^   pitch down / up:   R_L(+a) / R_L(-a).
//   \ /   roll left / right: R_H(+a) / R_H(-a).
//   |     turn around: R_U(180).
//   $     roll so that L is horizontal (ABOP eq. 1.5): L = V x H / |V x H|, U = H x L,
//         V = (0, 0, 1). When H is (nearly) vertical (|V x H| < 1e-9) the frame is left
//         unchanged.
//   [ ]   push / pop the state (position, frame, width, current parent internode).
//         Unbalanced brackets: Problem 422 invalid-lsystem. More than
//         TurtleLimits::max_depth open brackets: Problem 422 limit-exceeded.
//   !(w)  set the width (a diameter) to w; without a parameter the width is kept.
//         Widths must be finite and > 0 (TurtleParams::width too).
//   anything else is ignored.
// Tropism (ABOP section 2.2, p. 58, used for the ternary tree of Fig. 2.8): when
// TurtleParams::elasticity != 0, after each F the heading is rotated about H x T by
// alpha = elasticity * |H x T| (T = TurtleParams::tropism, any non-zero length, normalised),
// rotating L and U with it; T = (0, 0, -1) with e > 0 makes branches droop under gravity,
// e < 0 bends them up (phototropism). |H x T| < 1e-12 (H parallel to T) leaves the frame.
// Every internode has base_radius = tip_radius = width / 2 at the time it is drawn;
// pipe_model() below can replace those radii with the pipe model's. ids are 0, 1, 2, ...
// in drawing order, so a parent always has a smaller id than its children, and a child
// starts at its parent's end (P is the end of the last drawn internode of the branch
// context). Several roots
// (parent -1) occur only when branches are drawn before any internode of the main axis,
// e.g. "[+F]F"; they all start at the same point.
//
// Errors: all faults raise cambium::Problem(422, "invalid-lsystem" | "limit-exceeded", ...,
// pointer). Exceeding TurtleLimits::max_internodes is raised the moment the count would
// pass it (memory stays bounded by it). Any non-finite position, length, angle or width
// is invalid-lsystem. TurtleParams are validated the same way (step > 0, angle finite,
// width > 0).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "lsystem/lsystem.hpp"

namespace cambium::lsystem {

struct TurtleParams {
    double step = 1.0;    // default F / f length
    double angle = 45.0;  // default turn angle, degrees
    double width = 1.0;   // initial width: a DIAMETER; radius = width / 2
    std::array<double, 3> tropism{0, 0, -1};  // tropism vector T (normalised when used)
    double elasticity = 0;                    // susceptibility e to T; 0 = no tropism
};

struct TurtleInternode {
    std::int64_t id;
    std::int64_t parent;  // -1 for a root
    std::array<double, 3> start, end;
    double base_radius, tip_radius;
};

struct TurtleLimits {
    std::size_t max_internodes = 200000;
    std::size_t max_depth = 1024;
};

// `positions` (may be null): the index of each module of `s` in the string it was taken
// from (turtle_modules), so that errors name the module where the caller's string has it.
std::vector<TurtleInternode> interpret(const ModuleString& s, const TurtleParams& p, const TurtleLimits& lim,
                                       const std::string& pointer,
                                       const std::vector<std::size_t>* positions = nullptr);

// True for the symbols interpret() acts on: F f + - & ^ \ / | $ ! [ ]. It skips every
// other module, so a string without them draws exactly the same skeleton.
bool turtle_symbol(char symbol);
// The modules of `s` the turtle acts on, in order; `positions` (if not null) receives the
// index in `s` of each. A derived string is mostly modules that only rewrite (apices,
// counters), so this is what a caller keeps to draw one derivation several times.
ModuleString turtle_modules(const ModuleString& s, std::vector<std::size_t>* positions);

// Pipe model (Shinozaki et al. 1964, "A quantitative analysis of plant form"; with
// exponent 2 it is da Vinci's rule): radii flow from the tips down. A terminal internode (no
// children) keeps its drawn radius r = width / 2. Every other internode gets
//     base_radius = (sum over its children c of base_radius(c)^e)^(1/e)
//     tip_radius  = max over its children c of base_radius(c)
// so the cross-section area (e = 2) is conserved through every branching point, and the
// main axis is continuous: a parent's tip matches its thickest child's base. Children
// always start at their parent's end in a turtle skeleton, so the children of a node are
// all the internodes whose parent it is. `exponent` is e in [1, 4] (2 = area-preserving;
// Problem 422 invalid-lsystem at `pointer` otherwise). Ids are in drawing order (parent
// before child), so one reverse sweep suffices: O(n).
void pipe_model(std::vector<TurtleInternode>& nodes, double exponent, const std::string& pointer);

}  // namespace cambium::lsystem

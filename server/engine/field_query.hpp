// Point queries of a model's field for POST /v1/field (inspection, collision, tests).
//
// Field convention (the model's native one, docs/http.md), with the same math as the
// kernels (kernels/field_math.inc, instantiated here in double precision):
// - blobtree: F(p) is the summed Wyvill field of the program's primitives,
//   sum_i (1 - d_i(p)^2 / R_i^2)^3 clamped at 0. The surface is F = iso = CM_ISO = 0.5; a
//   point is inside where F >= 0.5. grad F points into the wood (the outward normal is
//   -grad F / |grad F|). Far from every primitive F = 0 and the gradient is (0, 0, 0).
// - cone-blend: f(p) is the min over the program's terms of Hart & Baker's e(p) - r(p),
//   roughly a distance: negative inside, 0 on the surface (iso = 0), inside where f <= 0;
//   grad f points outward. Not clamped: exact at any distance from the tree.
// Gradients are central differences in double precision.
//
// Contract: evaluate_points() takes a program built from a validated spec and any finite
// points; it never throws for caller data. Work is O(points x terms reaching each point)
// after an O(terms) spatial bucketing; a cone-blend query farther than four radii from
// every term costs O(terms). The caller bounds the point count.
#pragma once
#include <array>
#include <vector>

#include "model/field_program.hpp"

namespace cambium {

struct FieldSamples {
    std::vector<double> values;
    std::vector<std::array<double, 3>> gradients;
    std::vector<bool> inside;
    double iso = 0.5;
};

// With gradients false, `gradients` is left empty (a seventh of the work: the foliage's
// inside test needs the values only).
FieldSamples evaluate_points(const model::FieldProgram& prog, const std::vector<std::array<double, 3>>& points,
                             bool gradients = true);

}  // namespace cambium

// Point queries of a model's field for POST /v1/field (inspection, collision, tests).
//
// Field convention (the model's native one, docs/http.md): F(p) is the summed Wyvill
// field of the field program's primitives, sum_i (1 - d_i(p)^2 / R_i^2)^3 clamped at 0,
// the same math as the kernels (kernels/field_math.inc, instantiated here in double
// precision). The surface is F = iso = CM_ISO = 0.5; a point is inside where F >= 0.5.
// The gradient is that of F (central differences in double precision): it points into
// the wood, so the outward surface normal is -grad F / |grad F|. Far from every primitive
// F = 0 and the gradient is (0, 0, 0).
//
// Contract: evaluate_points() takes a program built from a validated spec and any finite
// points; it never throws for caller data. Work is O(points x primitives reaching each
// point) after an O(primitives) spatial bucketing, so the caller bounds the point count.
#pragma once
#include <array>
#include <vector>

#include "model/field_program.hpp"

namespace cambium::http {

struct FieldSamples {
    std::vector<double> values;
    std::vector<std::array<double, 3>> gradients;
    std::vector<bool> inside;
    double iso = 0.5;
};

FieldSamples evaluate_points(const model::FieldProgram& prog, const std::vector<std::array<double, 3>>& points);

}  // namespace cambium::http

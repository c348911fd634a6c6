// Field program: the flat list of skeletal primitives a model builds from a skeleton,
// in the layout of kernels/field.h, plus what the evaluator needs to bound each one.
//
// Contract: build_blobtree() takes a skeleton built from a validated spec; it never
// throws for caller data. Every primitive's field is zero outside its support capsule
// (segment a-b inflated by support_radius), and the surface of a lone primitive lies at
// its internode's nominal radius (base_radius at the start, tip_radius at the end).
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "kernels/field.h"
#include "skeleton/skeleton.hpp"

namespace cambium::model {

struct PrimBounds {
    std::array<double, 3> a{}, b{};  // skeletal segment
    double support_radius = 0;       // field is 0 beyond this distance from the segment
    double support = 0;              // R: support of the distance field itself
    double lipschitz = 1;            // bound on |grad d| of the primitive's distance
    int32_t internode = -1;          // skeleton index it came from
};

struct FieldProgram {
    std::vector<float> prims;        // CM_PRIM_STRIDE floats per primitive
    std::vector<PrimBounds> bounds;  // one per primitive
    std::string description;         // canonical text of the model parameters (cache key part)
    size_t size() const { return bounds.size(); }
};

// seed 001 section 3.1: one skeletal cone per internode with r_cb = r_b - r_t and
// iso offset d_i = r_t (generalised to d_i = min(r_b, r_t) when the tip is thicker),
// Wyvill field calibrated so a lone cone's surface is at its nominal radius, summation
// blend, and bulge reduction (shorten a basal internode that continues into a single
// branch by bulge_factor * r_Bt, at most 90% of its length).
FieldProgram build_blobtree(const Skeleton& skeleton, const spec::Model& params);

// Canonical text of a model's parameters after defaults (part of every cache key).
std::string describe(const spec::Model& params);

// The support radius R of the Wyvill field (1 - d^2/R^2)^3 whose value at distance
// `offset` equals CM_ISO.
double wyvill_support_for_offset(double offset);

// Host-side double-precision distance from point p to primitive i's skeletal cone,
// matching the kernel's distance (used for conservative bounds).
double prim_distance(const FieldProgram& prog, size_t i, const std::array<double, 3>& p);

// Wyvill kernel value for a distance d and support R (double precision).
double wyvill(double d, double R);

}  // namespace cambium::model

// The PCM deformation at points: how much the precise contact modelling of the BlobTree's
// ridge junctions and collars changed the field there (docs/bark.md, "Ridge
// discolouration"), for the darkening of the bark on the ridges (seed 001 section 5).
//
// At a point p, D(p) is the sum over the program's PCM terms (PCM2, PCMN, and EXPR terms
// with a PCM instruction) of the term's field less its undeformed blend, the plain sum of
// its members' fields (kernels/field_math.inc term_pcm_excess). In field units (the
// surface is at iso 0.5): positive where the PCM raised the field (the bulge: ridges,
// collars), negative where it lowered it (interpenetration), exactly 0 wherever no two of
// a term's items reach p (mid-internode, on smooth junctions, on a program without PCM).
//
// Contract: any finite points, any program model::check_program accepts; a distance
// (cone-blend) program has no PCM terms and gives 0 everywhere. pcm_excess() runs
// kernels/eval.cl eval_pcm_excess (one work-item per point); pcm_excess_host() is its host
// reference, the same math with one float lane (kernels/field_host.h), for the
// device-vs-host tests. Work: O(PCM terms) to bucket their boxes (model::term_box), then
// O(points x terms whose box holds the point).
#pragma once
#include <cstdint>
#include <vector>

#include "compute/runtime.hpp"
#include "model/field_program.hpp"

namespace cambium::compute {

// The program's PCM terms bucketed by a uniform grid of their boxes: row `row_of(p)` of
// the CSR (begin, list) lists the slots of every PCM term whose box holds p (row 0 is
// empty: no PCM term there).
struct PcmRows {
    std::vector<uint32_t> begin{0, 0}, list;
    std::vector<uint32_t> rows;  // per point
    size_t terms = 0;            // PCM terms in the program
};
PcmRows pcm_rows(const model::FieldProgram& prog, const std::vector<float>& points);

// Whether term i of the program has a PCM (a PCM2 or PCMN term, or an EXPR with a PCM
// instruction).
bool has_pcm(const model::FieldProgram& prog, size_t i);

// D at each point (xyz floats), one float per point.
std::vector<float> pcm_excess(const Runtime& rt, const model::FieldProgram& prog, const std::vector<float>& points);
std::vector<float> pcm_excess_host(const model::FieldProgram& prog, const std::vector<float>& points);

}  // namespace cambium::compute

// Sparse evaluation: the field sampled only in the 8^3 bricks the surface can cross.
//
// Contract: evaluate() classifies every brick within reach of some term (model::term_box)
// using the model's conservative bounds over the brick grown by 1.25 voxels (so that
// every sign change of the sampled field lies between two voxels of evaluated bricks).
// For a summed program (F, surface at F = iso):
//   outside  - upper bound of F < iso everywhere: skipped (background, +iso)
//   inside   - lower bound of F >= iso everywhere: an inactive tile (-iso)
//   evaluate - everything else: 512 samples of CM_ISO - F from the terms that reach it.
// For a min-combined program (a distance f, surface at f = 0, clamped to +-band with
// band = kBandVoxels voxels):
//   outside  - every term's lower bound > 0: skipped (background, +band)
//   inside   - some term's upper bound < 0: an inactive tile (-band)
//   evaluate - everything else, listing only the terms whose lower bound is below the
//              smallest upper bound (the others can never be the minimum there).
// Work grows with the number of bricks near the surface, not the bounding box.
// Voxel (i, j, k) is at (i h, j h, k h).
#pragma once
#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

#include "compute/runtime.hpp"
#include "model/field_program.hpp"

namespace cambium::compute {

using Coord = std::array<int32_t, 3>;

// Page-aligned float storage the device can use in place (CL_MEM_USE_HOST_PTR).
class AlignedFloats {
public:
    AlignedFloats() = default;
    explicit AlignedFloats(size_t n);
    AlignedFloats(AlignedFloats&&) noexcept;
    AlignedFloats& operator=(AlignedFloats&&) noexcept;
    AlignedFloats(const AlignedFloats&) = delete;
    AlignedFloats& operator=(const AlignedFloats&) = delete;
    ~AlignedFloats();
    float* data() { return p_; }
    const float* data() const { return p_; }
    size_t size() const { return n_; }

private:
    float* p_ = nullptr;
    size_t n_ = 0;
};

struct SparseStats {
    size_t candidate_bricks = 0;  // bricks within reach of some primitive's support
    size_t evaluated_bricks = 0;
    size_t inside_bricks = 0;
    size_t outside_bricks = 0;    // candidates proven outside without sampling
    size_t brick_prim_pairs = 0;  // sum of list lengths over evaluated bricks
    size_t reduced_pairs = 0;     // of those, listed as a cheaper equivalent (model::term_bounds' slot)
    double prim_evals = 0;        // brick_prim_pairs * 512
    double index_ms = 0, classify_ms = 0, kernel_ms = 0;
};

// Half-width, in voxels, of the band a min-combined field is exact in (clamped beyond).
constexpr double kBandVoxels = 3.0;

struct SparseField {
    double voxel = 0;
    uint32_t combine = CM_COMBINE_SUM;  // the program's
    float band = 0;                     // min-combined: the clamp (kBandVoxels * voxel)
    float outside_value = CM_ISO;       // value of unsampled space outside
    float inside_value = -CM_ISO;       // value of inside tiles
    std::vector<Coord> eval_origins;    // voxel coords of evaluated bricks (multiples of 8)
    AlignedFloats values;               // 512 per evaluated brick, OpenVDB leaf order
    std::vector<Coord> inside_origins;  // bricks entirely inside
    // CSR primitive lists, one row per evaluated brick (same order as eval_origins).
    std::vector<uint32_t> row_begin, row_list;
    std::vector<uint64_t> eval_keys;    // sorted brick keys of eval_origins (same order)
    SparseStats stats;
};

struct EvalOptions {
    size_t chunk_bricks = 16384;  // bricks per kernel launch (progress granularity)
    size_t local_size = 16;      // work-group size (work-items; one brick each)
    std::function<void(double fraction)> progress;  // called between chunks, may be empty
    // Skip cone items that are exactly zero on all 16 voxels of a kernel step
    // (kernels/field_math.inc item_far). Changes no value; off only to test that.
    bool step_culling = true;
};

SparseField evaluate(const Runtime& rt, const model::FieldProgram& prog, double voxel, const EvalOptions& opt = {});

// Gradient of the sampled field (negative inside: it points outward) at points (xyz floats), by central differences of step eps on the
// device, using the primitive list of an evaluated brick within one voxel of each
// point. Points must lie within one voxel of an evaluated brick (mesh vertices do).
std::vector<float> gradients(const Runtime& rt, const model::FieldProgram& prog, const SparseField& field,
                             const std::vector<float>& points, double eps);

// Blended texture coordinates (u, v) at points (kernels/eval.cl eval_texcoords): the
// field-weighted mean of the natural coordinates of every cone primitive in the brick
// list of each point. Same preconditions as gradients(). And its host reference.
std::vector<float> texcoords(const Runtime& rt, const model::FieldProgram& prog, const SparseField& field,
                             const std::vector<float>& points);
void texcoords_host(const model::FieldProgram& prog, const SparseField& field, const std::vector<float>& points,
                    std::vector<float>& out);

// Host reference for the same samples (one float lane, kernels/field_host.h).
void evaluate_brick_host(const model::FieldProgram& prog, const SparseField& field, size_t brick, float* out512);

// Brick key packing: 21 bits per axis of the brick index (voxel / 8), offset by 2^20.
uint64_t brick_key(int32_t bx, int32_t by, int32_t bz);
Coord brick_origin(uint64_t key);  // voxel coordinates

}  // namespace cambium::compute

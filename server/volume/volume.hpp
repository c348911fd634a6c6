// Volume: the tree's surface as an OpenVDB narrow-band level set.
//
// Contract: level_set() turns the SparseField the mesher would contour into a FloatGrid
// of grid class GRID_LEVEL_SET named "surface": a signed distance in the spec's units
// (negative inside), transform = linear with the request's voxel size (voxel (i, j, k)
// is the sample at (i, j, k) * voxel, as in the mesher), background = half_width *
// voxel, active voxels exactly those with |distance| < background, inactive tiles of
// -background inside. It is built from the evaluated bricks, never a dense grid:
//  * min-combined programs (cone-blend) already sample a distance, exact within their
//    clamp band (3 voxels): used as is (band <= 3 voxels; half_width above 3 is
//    clamped);
//  * summed programs (BlobTree) sample s = ISO - F, not a distance; the distance is
//    estimated to first order as d = s / |grad s| (central differences on the bricks),
//    exact at the surface, then the band is rebuilt to the half-width and renormalised
//    by OpenVDB's LevelSetTracker::normalize (8 first-order upwind steps of
//    |grad d| = 1 reinitialisation on the band; kNormalizeSteps in volume.cpp),
//    so that the zero crossing stays where the mesher puts it, within a small fraction
//    of a voxel.
// fog() is tools::sdfToFogVolume of a copy ("density": 1 deep inside, 0 outside, a ramp
// over the interior band). uv() samples the blended texture coordinates (u around,
// v along; summed programs only) at the active voxels within one voxel of the surface,
// as a Vec3SGrid "uv" with (u, v, 0).
// encode() writes grids into .vdb bytes (OpenVDB's own stream format, ZIP/Blosc
// compressed as the library defaults) with file metadata.
#pragma once
#include "core/versions.hpp"
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <openvdb/openvdb.h>

#include "compute/runtime.hpp"
#include "compute/sparse_field.hpp"
#include "model/field_program.hpp"

namespace cambium::volume {

// Part of the cache key of every .vdb (core/versions.hpp): bumped whenever the same inputs
// give other grids.
constexpr int kAlgorithmVersion = versions::volume;

struct Options {
    double half_width = 3;  // voxels, [1, 8] (min-combined programs: at most 3)
    bool fog = false;       // add a "density" fog volume
    bool uv = false;        // add a "uv" grid (summed programs)
};

struct Stats {
    double level_set_ms = 0, extras_ms = 0, write_ms = 0;
    size_t active_voxels = 0, leaves = 0, grids = 0;
    double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};  // world bounds of the surface's active voxels
};

openvdb::FloatGrid::Ptr level_set(const compute::SparseField& field, double half_width);
openvdb::FloatGrid::Ptr fog(const openvdb::FloatGrid& surface);
openvdb::Vec3SGrid::Ptr uv(const compute::Runtime& rt, const model::FieldProgram& prog,
                           const compute::SparseField& field, const openvdb::FloatGrid& surface);

// String metadata for the file (e.g. "cambium:skeleton_hash"); every grid also carries it.
using Metadata = std::map<std::string, std::string>;
std::vector<uint8_t> encode(const openvdb::GridPtrVec& grids, const Metadata& meta);

// The whole step: level set (+ extras per options) -> bytes.
std::vector<uint8_t> make_vdb(const compute::Runtime& rt, const model::FieldProgram& prog,
                              const compute::SparseField& field, const Options& opt, const Metadata& meta,
                              Stats* stats = nullptr);

}  // namespace cambium::volume

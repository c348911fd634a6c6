// Mesher: sparse field -> OpenVDB grid -> closed, outward triangle mesh with normals.
//
// Contract: to_grid() wraps a SparseField into an OpenVDB FloatGrid without resampling
// (evaluated bricks become active leaves, inside bricks inactive tiles of value -iso,
// the background is +iso). extract() runs tools::volumeToMesh at isovalue 0 with
// adaptivity 0, splits each quad along the diagonal whose smaller triangle is larger (the shorter one
// between equals), reverses the winding so
// faces point out, and sets normals from the field gradient (compute::gradients).
#pragma once
#include <openvdb/openvdb.h>

#include "compute/sparse_field.hpp"
#include "core/trimesh.hpp"

namespace cambium::mesh {

struct MeshStats {
    double grid_ms = 0, contour_ms = 0, normals_ms = 0;
    size_t quads = 0, triangles_in = 0;
};

openvdb::FloatGrid::Ptr to_grid(const compute::SparseField& field);
// The sample value to_grid() gives the contouring: samples closer to the iso-value than a
// tiny snap are moved just outside (so no vertex lands exactly on a voxel).
float contoured_value(const compute::SparseField& field, float sample);

// contour(): the grid and volumeToMesh part of extract(), positions and indices only
// (stats: grid_ms, contour_ms, quads, triangles_in).
TriMesh contour(const compute::SparseField& field, MeshStats* stats = nullptr);
// Unit outward normals from the field gradient at every vertex (replacing any), as
// extract() sets them; vertices must lie within a voxel of an evaluated brick of field.
void field_normals(const compute::Runtime& rt, const model::FieldProgram& prog, const compute::SparseField& field,
                   TriMesh& mesh);

// blended_texcoords: fill TriMesh::texcoords with the program's blended texture
// coordinates (summed programs only); false when the caller makes its own or none.
TriMesh extract(const compute::Runtime& rt, const model::FieldProgram& prog, const compute::SparseField& field,
                MeshStats* stats = nullptr, bool blended_texcoords = true);

}  // namespace cambium::mesh

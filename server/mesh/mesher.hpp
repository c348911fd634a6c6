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

// blended_texcoords: fill TriMesh::texcoords with the program's blended texture
// coordinates (summed programs only); false when the caller makes its own or none.
TriMesh extract(const compute::Runtime& rt, const model::FieldProgram& prog, const compute::SparseField& field,
                MeshStats* stats = nullptr, bool blended_texcoords = true);

}  // namespace cambium::mesh

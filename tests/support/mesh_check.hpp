// Shared mesh-validity helper: every mesh a test makes goes through check_mesh().
//
// A valid tree surface is closed (no boundary edges), 2-manifold (every edge has exactly
// two triangles, every vertex a single fan), consistently oriented (each edge is used
// once in each direction), outward (positive signed volume), free of degenerate
// triangles and NaNs, and for a tree a single component of Euler characteristic 2.
// A mesh with texture coordinates is checked with its texture seams welded: vertices of
// bit-identical position, normal and v whose u differs by whole periods
// (mesh/texture_space.hpp's copies) are one vertex of the geometry.
#pragma once
#include <cstddef>
#include <string>
#include <vector>

#include "core/trimesh.hpp"

namespace cambium::test {

struct MeshReport {
    size_t vertices = 0, triangles = 0, edges = 0;
    size_t boundary_edges = 0;      // edges with one triangle
    size_t nonmanifold_edges = 0;   // edges with three or more triangles
    size_t misoriented_edges = 0;   // edges used twice in the same direction
    size_t nonmanifold_vertices = 0;  // vertices whose triangles form more than one fan
    size_t degenerate_triangles = 0;  // repeated index or zero area
    size_t unreferenced_vertices = 0;
    size_t bad_indices = 0;         // triangles with an index >= vertex count (skipped otherwise)
    size_t nonfinite_values = 0;    // NaN / inf in positions or normals
    size_t bad_normals = 0;         // normals not unit length (|n| outside [0.99, 1.01])
    size_t components = 0;
    long euler = 0;                 // V - E + F over referenced vertices
    double volume = 0, area = 0;
    // Per component (triangles sharing vertices), largest first (by triangles): its
    // triangles, Euler characteristic and signed volume.
    struct Component {
        size_t triangles = 0;
        long euler = 0;
        double volume = 0;
    };
    std::vector<Component> parts;
    size_t inverted_components = 0;  // components of signed volume <= 0 (inward or flat)
    std::string summary() const;    // one line with every figure, for failure messages
};

MeshReport check_mesh(const TriMesh& mesh);

// True when the report describes a closed, manifold, outward, single-component mesh of
// Euler characteristic `euler` (2 for a tree).
bool is_valid_solid(const MeshReport& r, long euler = 2);
// The same, of any genus (Euler characteristic 2 - 2g, g >= 0): for L-system and random
// crowns whose branches cross each other and join into handles.
bool is_valid_solid_any_genus(const MeshReport& r);
// The multi-component form (a tree's wood and its twigs' tubes, mesh/twigs.hpp): closed,
// manifold, consistently oriented, free of degenerate triangles, NaNs and bad normals, and
// every component outward (positive volume) with an Euler characteristic 2 - 2g, g >= 0;
// `components` of them (0: any number).
bool is_valid_solids(const MeshReport& r, size_t components = 0);

}  // namespace cambium::test

// gtest assertion: EXPECT_VALID_TREE_MESH(mesh) checks is_valid_solid(check_mesh(mesh), 2)
// and prints the whole report on failure.
#define EXPECT_VALID_TREE_MESH(mesh)                                             \
    do {                                                                         \
        const auto cambium_report_ = ::cambium::test::check_mesh(mesh);          \
        EXPECT_TRUE(::cambium::test::is_valid_solid(cambium_report_, 2))         \
            << cambium_report_.summary();                                        \
    } while (0)

// EXPECT_VALID_SOLIDS(mesh, n): is_valid_solids(check_mesh(mesh), n), report on failure.
#define EXPECT_VALID_SOLIDS(mesh, n)                                             \
    do {                                                                         \
        const auto cambium_report_ = ::cambium::test::check_mesh(mesh);          \
        EXPECT_TRUE(::cambium::test::is_valid_solids(cambium_report_, (n)))      \
            << cambium_report_.summary();                                        \
    } while (0)

// EXPECT_VALID_CROWN_MESH(mesh): is_valid_solid_any_genus, report on failure.
#define EXPECT_VALID_CROWN_MESH(mesh)                                            \
    do {                                                                         \
        const auto cambium_report_ = ::cambium::test::check_mesh(mesh);          \
        EXPECT_TRUE(::cambium::test::is_valid_solid_any_genus(cambium_report_))  \
            << cambium_report_.summary();                                        \
    } while (0)

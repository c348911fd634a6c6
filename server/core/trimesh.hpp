// Indexed triangle mesh exchanged between the mesher and the encoders.
//
// Contract: positions and normals are xyz float triples (normals unit length, pointing
// out of the solid); texcoords, when present, are uv pairs with one pair per vertex;
// colors, when present, are 8-bit sRGB triples, one per vertex; wind, when present, four
// normalized bytes per vertex (mesh/wind.hpp); tangents, when present, glTF TANGENT xyzw
// quadruples (xyz unit, orthogonal to the normal, w = +-1: mesh/texture_space.hpp), made
// after welding;
// indices are triangles wound counter-clockwise seen from outside. The mesher fills it,
// encoders only read it.
#pragma once
#include <cstddef>
#include <array>
#include <cstdint>
#include <vector>

namespace cambium {

struct TriMesh {
    std::vector<float> positions;    // 3 * vertex_count
    std::vector<float> normals;      // 3 * vertex_count, or empty
    std::vector<float> texcoords;    // 2 * vertex_count, or empty
    std::vector<uint8_t> colors;     // 3 * vertex_count sRGB (glTF COLOR_0, Draco COLOR), or empty
    std::vector<uint8_t> wind;       // 4 * vertex_count, normalized (glTF _WIND: mesh/wind.hpp), or empty
    std::vector<float> tangents;     // 4 * vertex_count (glTF TANGENT: mesh/texture_space.hpp), or empty
    std::vector<uint32_t> indices;   // 3 * triangle_count

    size_t vertex_count() const { return positions.size() / 3; }
    size_t triangle_count() const { return indices.size() / 3; }
    std::array<float, 3> lo() const;
    std::array<float, 3> hi() const;
};

inline std::array<float, 3> TriMesh::lo() const {
    std::array<float, 3> r{0, 0, 0};
    for (size_t v = 0; v < vertex_count(); ++v)
        for (int k = 0; k < 3; ++k)
            r[k] = v == 0 ? positions[3 * v + k] : (positions[3 * v + k] < r[k] ? positions[3 * v + k] : r[k]);
    return r;
}
inline std::array<float, 3> TriMesh::hi() const {
    std::array<float, 3> r{0, 0, 0};
    for (size_t v = 0; v < vertex_count(); ++v)
        for (int k = 0; k < 3; ++k)
            r[k] = v == 0 ? positions[3 * v + k] : (positions[3 * v + k] > r[k] ? positions[3 * v + k] : r[k]);
    return r;
}

}  // namespace cambium

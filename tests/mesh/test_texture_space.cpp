// mesh/texture_space: the u seam split into copies (the surface still closed once they are
// welded by position), and tangents along u with the handedness of v.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "mesh/texture_space.hpp"
#include "support/mesh_check.hpp"

using namespace cambium;

namespace {

constexpr double kPi = 3.14159265358979323846;

// A closed cylinder of radius r and height h along z, `sides` vertices per ring, `rings`
// rings, capped by a centre vertex at each end; u = angle / (2 pi) in [0, 1) (one vertex
// per angle, shared all round: the flow's and the tubes' layout), v = z. `phase` turns the
// rings (the seam then falls inside a triangle, not on a vertex).
TriMesh cylinder(int sides, int rings, double r, double h, double phase = 0) {
    TriMesh m;
    auto add = [&](double x, double y, double z, double nx, double ny, double nz, double u, double v) {
        m.positions.insert(m.positions.end(), {float(x), float(y), float(z)});
        m.normals.insert(m.normals.end(), {float(nx), float(ny), float(nz)});
        m.texcoords.insert(m.texcoords.end(), {float(u), float(v)});
    };
    for (int j = 0; j < rings; ++j)
        for (int i = 0; i < sides; ++i) {
            const double u = std::fmod(double(i) / sides + phase, 1.0), a = 2 * kPi * u;
            add(r * std::cos(a), r * std::sin(a), h * j / (rings - 1), std::cos(a), std::sin(a), 0, u, h * j / (rings - 1));
        }
    const uint32_t bottom = uint32_t(m.vertex_count());
    add(0, 0, 0, 0, 0, -1, 0.25, 0);
    const uint32_t top = uint32_t(m.vertex_count());
    add(0, 0, h, 0, 0, 1, 0.25, h);
    auto at = [&](int j, int i) { return uint32_t(j * sides + (i % sides)); };
    for (int j = 0; j + 1 < rings; ++j)
        for (int i = 0; i < sides; ++i) {
            m.indices.insert(m.indices.end(), {at(j, i), at(j, i + 1), at(j + 1, i + 1)});
            m.indices.insert(m.indices.end(), {at(j, i), at(j + 1, i + 1), at(j + 1, i)});
        }
    for (int i = 0; i < sides; ++i) {
        m.indices.insert(m.indices.end(), {bottom, at(0, i + 1), at(0, i)});
        m.indices.insert(m.indices.end(), {top, at(rings - 1, i), at(rings - 1, i + 1)});
    }
    return m;
}

double span_u(const TriMesh& m, size_t t) {
    float lo = INFINITY, hi = -INFINITY;
    for (int k = 0; k < 3; ++k) {
        const float u = m.texcoords[2 * size_t(m.indices[3 * t + size_t(k)])];
        lo = std::min(lo, u), hi = std::max(hi, u);
    }
    return hi - lo;
}

}  // namespace

TEST(TextureSpace, SplitsTheSeamAndStaysClosed) {
    constexpr int sides = 24, rings = 6;
    constexpr size_t side_triangles = 2 * sides * (rings - 1);  // before the caps' triangles
    for (double phase : {0.0, 0.013}) {
        SCOPED_TRACE("phase " + std::to_string(phase));
        TriMesh m = cylinder(sides, rings, 0.1, 1.0, phase);
        EXPECT_VALID_TREE_MESH(m);
        size_t wide = 0;  // the strip that interpolates backwards over the whole period
        for (size_t t = 0; t < side_triangles; ++t) wide += span_u(m, t) > 0.5;
        EXPECT_EQ(wide, size_t(2 * (rings - 1)));
        const size_t nv = m.vertex_count();
        const mesh::SeamStats st = mesh::split_uv_seams(m);
        EXPECT_GE(st.crossing, wide);
        EXPECT_EQ(m.vertex_count(), nv + st.copies);
        EXPECT_GE(st.copies, size_t(rings));  // at least one per ring: the vertex past the seam
        EXPECT_EQ(m.texcoords.size(), 2 * m.vertex_count());
        EXPECT_EQ(m.normals.size(), 3 * m.vertex_count());
        for (size_t v = nv; v < m.vertex_count(); ++v) EXPECT_GE(m.texcoords[2 * v], 1.0f);
        // the side's triangles each span one step of u, the seam's strip included
        for (size_t t = 0; t < side_triangles; ++t) ASSERT_LE(span_u(m, t), 1.0 / sides + 1e-6) << t;
        EXPECT_VALID_TREE_MESH(m);  // the copies weld back to the closed cylinder
    }
}

TEST(TextureSpace, ASpanAcrossAMovedOriginIsLeftAndCounted) {
    // u 0.1, 0.45, 0.9: no whole period brings the three within half a period (a relink of
    // the flow moved u's origin between them), so the triangle is left and counted
    TriMesh m;
    m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    m.normals = {0, 0, 1, 0, 0, 1, 0, 0, 1};
    m.texcoords = {0.1f, 0, 0.45f, 0, 0.9f, 1};
    m.indices = {0, 1, 2};
    const mesh::SeamStats st = mesh::split_uv_seams(m);
    EXPECT_EQ(st.unresolved, 1u);
    EXPECT_EQ(st.crossing, 0u);
    EXPECT_EQ(m.vertex_count(), 3u);
    // 0.1, 0.2, 0.9 crosses: the two low corners get copies at 1.1 and 1.2
    m.texcoords = {0.1f, 0, 0.2f, 0, 0.9f, 1};
    const mesh::SeamStats st2 = mesh::split_uv_seams(m);
    EXPECT_EQ(st2.crossing, 1u);
    EXPECT_EQ(st2.copies, 2u);
    EXPECT_FLOAT_EQ(m.texcoords[2 * m.indices[0]], 1.1f);
    EXPECT_FLOAT_EQ(m.texcoords[2 * m.indices[1]], 1.2f);
}

TEST(TextureSpace, TangentsRunRoundWithVUp) {
    TriMesh m = cylinder(32, 8, 0.2, 1.0, 0.007);
    mesh::split_uv_seams(m);
    const std::vector<float> t = mesh::uv_tangents(m);
    ASSERT_EQ(t.size(), 4 * m.vertex_count());
    for (size_t v = 0; v < m.vertex_count(); ++v) {
        const float* T = &t[4 * v];
        const float* N = &m.normals[3 * v];
        const float* P = &m.positions[3 * v];
        EXPECT_NEAR(T[0] * T[0] + T[1] * T[1] + T[2] * T[2], 1.0, 1e-5) << v;
        EXPECT_NEAR(T[0] * N[0] + T[1] * N[1] + T[2] * N[2], 0.0, 1e-5) << v;
        EXPECT_TRUE(T[3] == 1.0f || T[3] == -1.0f);
        if (std::fabs(N[2]) > 0.5f) continue;  // the caps' rims and centres: a frame of their own
        // round the cylinder the way u grows (angle counter-clockwise about +z)
        const double r = std::hypot(P[0], P[1]);
        const double around[3] = {-P[1] / r, P[0] / r, 0};
        EXPECT_GT(T[0] * around[0] + T[1] * around[1] + T[2] * around[2], 0.99) << "vertex " << v;
        // glTF's bitangent cross(N, T) * w runs up v (+z)
        const double B[3] = {N[1] * T[2] - N[2] * T[1], N[2] * T[0] - N[0] * T[2], N[0] * T[1] - N[1] * T[0]};
        EXPECT_GT(B[2] * T[3], 0.99) << "vertex " << v;
    }
    // a seam's copy and its original share the frame
    for (size_t v = 0; v < m.vertex_count(); ++v)
        for (size_t w = v + 1; w < m.vertex_count(); ++w)
            if (std::equal(&m.positions[3 * v], &m.positions[3 * v] + 3, &m.positions[3 * w]) &&
                std::equal(&m.normals[3 * v], &m.normals[3 * v] + 3, &m.normals[3 * w]))
                for (int k = 0; k < 4; ++k) EXPECT_EQ(t[4 * v + size_t(k)], t[4 * w + size_t(k)]) << v << " " << w;
}

TEST(TextureSpace, TangentsNeedNormalsAndUv) {
    TriMesh m = cylinder(8, 2, 0.1, 1.0);
    m.normals.clear();
    EXPECT_THROW(mesh::uv_tangents(m), std::invalid_argument);
}

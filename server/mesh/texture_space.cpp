#include "mesh/texture_space.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>
#include <unordered_map>

namespace cambium::mesh {

namespace {

// Appends a copy of vertex v (every attribute present) with u + 1; returns its index.
uint32_t copy_shifted(TriMesh& m, uint32_t v) {
    const uint32_t c = uint32_t(m.vertex_count());
    for (int k = 0; k < 3; ++k) m.positions.push_back(m.positions[3 * size_t(v) + k]);
    if (!m.normals.empty())
        for (int k = 0; k < 3; ++k) m.normals.push_back(m.normals[3 * size_t(v) + k]);
    m.texcoords.push_back(m.texcoords[2 * size_t(v)] + 1.0f);
    m.texcoords.push_back(m.texcoords[2 * size_t(v) + 1]);
    if (!m.colors.empty())
        for (int k = 0; k < 3; ++k) m.colors.push_back(m.colors[3 * size_t(v) + k]);
    if (!m.wind.empty())
        for (int k = 0; k < 4; ++k) m.wind.push_back(m.wind[4 * size_t(v) + k]);
    return c;
}

}  // namespace

SeamStats split_uv_seams(TriMesh& m) {
    SeamStats st;
    const size_t nv = m.vertex_count();
    if (m.texcoords.size() != 2 * nv || nv == 0) return st;
    std::unordered_map<uint32_t, uint32_t> copy;  // vertex -> its u + 1 copy
    for (size_t t = 0; t < m.triangle_count(); ++t) {
        uint32_t* ix = m.indices.data() + 3 * t;
        float u[3];
        for (int k = 0; k < 3; ++k) u[k] = m.texcoords[2 * size_t(ix[k])];
        const float lo = std::min({u[0], u[1], u[2]}), hi = std::max({u[0], u[1], u[2]});
        if (hi - lo <= 0.5f) continue;
        float lo2 = INFINITY, hi2 = -INFINITY;  // the span once the low corners move up
        for (float x : u) {
            const float y = x < 0.5f ? x + 1.0f : x;
            lo2 = std::min(lo2, y), hi2 = std::max(hi2, y);
        }
        if (hi2 - lo2 > 0.5f) {  // not a seam: u's origin moved between the corners
            ++st.unresolved;
            continue;
        }
        ++st.crossing;
        for (int k = 0; k < 3; ++k) {
            if (!(u[k] < 0.5f)) continue;
            auto it = copy.find(ix[k]);
            if (it == copy.end()) {
                it = copy.emplace(ix[k], copy_shifted(m, ix[k])).first;
                ++st.copies;
            }
            ix[k] = it->second;
        }
    }
    return st;
}

std::vector<float> uv_tangents(const TriMesh& m) {
    const size_t nv = m.vertex_count();
    if (m.normals.size() != 3 * nv || m.texcoords.size() != 2 * nv)
        throw std::invalid_argument("uv_tangents: needs one normal and one uv per vertex");
    // A seam's copies (split_uv_seams: the same position and normal) share one frame, so
    // the normal map lights both sides of the seam alike.
    std::vector<uint32_t> canon(nv);
    {
        std::unordered_map<std::string, uint32_t> first;
        first.reserve(nv);
        std::string key(24, '\0');
        for (size_t v = 0; v < nv; ++v) {
            std::memcpy(key.data(), &m.positions[3 * v], 12);
            std::memcpy(key.data() + 12, &m.normals[3 * v], 12);
            canon[v] = first.emplace(key, uint32_t(v)).first->second;
        }
    }
    std::vector<double> su(3 * nv, 0.0), sv(3 * nv, 0.0);
    for (size_t t = 0; t < m.triangle_count(); ++t) {
        const uint32_t* ix = m.indices.data() + 3 * t;
        double P[3][3], U[3], V[3];
        for (int k = 0; k < 3; ++k) {
            for (int j = 0; j < 3; ++j) P[k][j] = m.positions[3 * size_t(ix[k]) + j];
            U[k] = m.texcoords[2 * size_t(ix[k])];
            V[k] = m.texcoords[2 * size_t(ix[k]) + 1];
        }
        const double du1 = U[1] - U[0], dv1 = V[1] - V[0], du2 = U[2] - U[0], dv2 = V[2] - V[0];
        const double det = du1 * dv2 - du2 * dv1;
        if (!(std::fabs(det) > 1e-20)) continue;
        double e1[3], e2[3], n[3];
        for (int j = 0; j < 3; ++j) e1[j] = P[1][j] - P[0][j], e2[j] = P[2][j] - P[0][j];
        n[0] = e1[1] * e2[2] - e1[2] * e2[1];
        n[1] = e1[2] * e2[0] - e1[0] * e2[2];
        n[2] = e1[0] * e2[1] - e1[1] * e2[0];
        const double area = 0.5 * std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        // dP/du and dP/dv, each normalized, weighted by the triangle's area: a sliver with a
        // nearly singular uv map must not outweigh its neighbours
        double Su[3], Sv[3], lu = 0, lv = 0;
        for (int j = 0; j < 3; ++j) {
            Su[j] = (e1[j] * dv2 - e2[j] * dv1) / det;
            Sv[j] = (e2[j] * du1 - e1[j] * du2) / det;
            lu += Su[j] * Su[j], lv += Sv[j] * Sv[j];
        }
        lu = std::sqrt(lu), lv = std::sqrt(lv);
        if (!(lu > 0) || !(lv > 0) || !std::isfinite(lu) || !std::isfinite(lv)) continue;
        for (int k = 0; k < 3; ++k)
            for (int j = 0; j < 3; ++j) {
                su[3 * size_t(canon[ix[k]]) + j] += area * Su[j] / lu;
                sv[3 * size_t(canon[ix[k]]) + j] += area * Sv[j] / lv;
            }
    }
    std::vector<float> out(4 * nv);
    for (size_t v = 0; v < nv; ++v) {
        const double N[3] = {m.normals[3 * v], m.normals[3 * v + 1], m.normals[3 * v + 2]};
        const size_t c = canon[v];
        double T[3] = {su[3 * c], su[3 * c + 1], su[3 * c + 2]};
        const double d = T[0] * N[0] + T[1] * N[1] + T[2] * N[2];
        for (int j = 0; j < 3; ++j) T[j] -= d * N[j];  // Gram-Schmidt against the normal
        double l = std::sqrt(T[0] * T[0] + T[1] * T[1] + T[2] * T[2]);
        if (!(l > 1e-12)) {  // no direction: any one perpendicular to the normal
            const int a = std::fabs(N[0]) < 0.9 ? 0 : 1;
            double A[3] = {0, 0, 0};
            A[a] = 1;
            T[0] = A[1] * N[2] - A[2] * N[1];
            T[1] = A[2] * N[0] - A[0] * N[2];
            T[2] = A[0] * N[1] - A[1] * N[0];
            l = std::sqrt(T[0] * T[0] + T[1] * T[1] + T[2] * T[2]);
        }
        for (int j = 0; j < 3; ++j) T[j] /= l;
        const double B[3] = {N[1] * T[2] - N[2] * T[1], N[2] * T[0] - N[0] * T[2], N[0] * T[1] - N[1] * T[0]};
        const double s = B[0] * sv[3 * c] + B[1] * sv[3 * c + 1] + B[2] * sv[3 * c + 2];
        for (int j = 0; j < 3; ++j) out[4 * v + size_t(j)] = float(T[j]);
        out[4 * v + 3] = s < 0 ? -1.0f : 1.0f;
    }
    return out;
}

}  // namespace cambium::mesh

// Triangles that collapse on a quantization grid, and their removal (see encode.hpp).
//
// Why weld rather than only refine: the mesher's dual vertices of neighbouring voxels can
// lie arbitrarily close, so on any grid a few edges fall inside one cell. Measured on a
// 300-internode gen_tree tree at voxel 0.01 (docs/performance.md), raising the bits until
// none collapse costs several bits (~10 % of the bytes each); collapsing those edges costs
// nothing, and because both ends decode to the same grid point the decoded surface is the
// one the grid gave anyway, minus its zero-area triangles.
#include <cstddef>  // before encode.hpp: core/trimesh.hpp uses size_t without including it

#include "encode/encode.hpp"

#include <algorithm>
#include <numeric>
#include <stdexcept>
#include <string>
#include <unordered_map>

#include <draco/core/quantization_utils.h>

namespace cambium::encode {
namespace {

// Automatic grids are refined at most this many bits past their error rule.
constexpr int kMaxRefineBits = 4;

bool same_cell(const std::vector<uint32_t>& g, uint32_t a, uint32_t b) {
    return g[3 * size_t(a)] == g[3 * size_t(b)] && g[3 * size_t(a) + 1] == g[3 * size_t(b) + 1] &&
           g[3 * size_t(a) + 2] == g[3 * size_t(b) + 2];
}

// True when the grid points of a, b, c are collinear (or coincide): zero area once decoded.
bool flat(const std::vector<uint32_t>& g, uint32_t a, uint32_t b, uint32_t c) {
    int64_t u[3], v[3];
    for (int k = 0; k < 3; ++k) {
        u[k] = int64_t(g[3 * size_t(b) + k]) - int64_t(g[3 * size_t(a) + k]);
        v[k] = int64_t(g[3 * size_t(c) + k]) - int64_t(g[3 * size_t(a) + k]);
    }
    // |components| < 2^30, so every product and difference fits in int64.
    return u[1] * v[2] - u[2] * v[1] == 0 && u[2] * v[0] - u[0] * v[2] == 0 && u[0] * v[1] - u[1] * v[0] == 0;
}

// Edge collapses on one mesh: union-find over merged vertices, the triangles of each
// vertex from a CSR table plus those it absorbed.
class Welder {
public:
    Welder(TriMesh& m, const std::vector<uint32_t>& g) : m_(m), g_(g), rep_(m.vertex_count()), dead_(m.triangle_count(), 0) {
        std::iota(rep_.begin(), rep_.end(), 0u);
        const size_t nv = m.vertex_count(), nt = m.triangle_count();
        start_.assign(nv + 1, 0);
        for (uint32_t i : m.indices) ++start_[size_t(i) + 1];
        for (size_t v = 0; v < nv; ++v) start_[v + 1] += start_[v];
        tris_.resize(3 * nt);
        std::vector<uint32_t> fill(start_.begin(), start_.end() - 1);
        for (size_t t = 0; t < nt; ++t)
            for (int k = 0; k < 3; ++k) tris_[fill[m.indices[3 * t + k]]++] = uint32_t(t);
    }

    // Collapses b into a when both lie in one cell and the collapse keeps the surface a
    // closed 2-manifold (link condition: the vertices next to both are exactly the two
    // opposite corners of the edge's two triangles). Returns the triangles removed (0 or 2).
    size_t collapse(uint32_t a, uint32_t b) {
        a = find(a), b = find(b);
        if (a == b || !same_cell(g_, a, b)) return 0;
        alive_tris(a, ta_);
        alive_tris(b, tb_);
        shared_.clear();
        std::vector<uint32_t> opposite;
        for (uint32_t t : ta_) {
            bool has_b = false;
            uint32_t other = a;
            for (int k = 0; k < 3; ++k) {
                const uint32_t c = find(m_.indices[3 * size_t(t) + k]);
                if (c == b) has_b = true;
                else if (c != a) other = c;
            }
            if (has_b) shared_.push_back(t), opposite.push_back(other);
        }
        if (shared_.size() != 2 || opposite[0] == opposite[1]) return 0;
        ring(ta_, a, ra_);
        ring(tb_, b, rb_);
        std::vector<uint32_t> common;
        std::set_intersection(ra_.begin(), ra_.end(), rb_.begin(), rb_.end(), std::back_inserter(common));
        std::sort(opposite.begin(), opposite.end());
        if (common != opposite) return 0;
        for (uint32_t t : shared_) dead_[t] = 1;
        rep_[b] = a;
        std::vector<uint32_t>& into = extra_[a];
        for (uint32_t t : tb_)
            if (!dead_[t]) into.push_back(t);
        return 2;
    }

    // Writes the surviving triangles with merged indices and drops unreferenced vertices
    // (the order of the rest is kept).
    void finish() {
        const size_t nv = m_.vertex_count(), nt = m_.triangle_count();
        std::vector<uint32_t> idx;
        idx.reserve(3 * nt);
        for (size_t t = 0; t < nt; ++t)
            if (!dead_[t])
                for (int k = 0; k < 3; ++k) idx.push_back(find(m_.indices[3 * t + k]));
        std::vector<uint32_t> id(nv, UINT32_MAX);
        for (uint32_t i : idx) id[i] = 0;
        size_t kept = 0;
        for (size_t v = 0; v < nv; ++v) {
            if (id[v] == UINT32_MAX) continue;
            id[v] = uint32_t(kept);
            move_vertex(v, kept++);
        }
        m_.positions.resize(3 * kept);
        if (!m_.normals.empty()) m_.normals.resize(3 * kept);
        if (!m_.texcoords.empty()) m_.texcoords.resize(2 * kept);
        if (!m_.colors.empty()) m_.colors.resize(3 * kept);
        if (!m_.wind.empty()) m_.wind.resize(4 * kept);
        if (!m_.tangents.empty()) m_.tangents.resize(4 * kept);
        for (uint32_t& i : idx) i = id[i];
        m_.indices = std::move(idx);
    }

private:
    uint32_t find(uint32_t v) {
        while (rep_[v] != v) v = rep_[v] = rep_[rep_[v]];
        return v;
    }
    void alive_tris(uint32_t v, std::vector<uint32_t>& out) {
        out.clear();
        for (uint32_t e = start_[v]; e < start_[v + 1]; ++e)
            if (!dead_[tris_[e]]) out.push_back(tris_[e]);
        if (auto it = extra_.find(v); it != extra_.end())
            for (uint32_t t : it->second)
                if (!dead_[t]) out.push_back(t);
        std::sort(out.begin(), out.end());
        out.erase(std::unique(out.begin(), out.end()), out.end());
    }
    // The vertices (representatives) of triangles `ts` other than v, sorted, unique.
    void ring(const std::vector<uint32_t>& ts, uint32_t v, std::vector<uint32_t>& out) {
        out.clear();
        for (uint32_t t : ts)
            for (int k = 0; k < 3; ++k) {
                const uint32_t c = find(m_.indices[3 * size_t(t) + k]);
                if (c != v) out.push_back(c);
            }
        std::sort(out.begin(), out.end());
        out.erase(std::unique(out.begin(), out.end()), out.end());
    }
    void move_vertex(size_t from, size_t to) {
        for (int k = 0; k < 3; ++k) m_.positions[3 * to + k] = m_.positions[3 * from + k];
        if (!m_.normals.empty())
            for (int k = 0; k < 3; ++k) m_.normals[3 * to + k] = m_.normals[3 * from + k];
        if (!m_.texcoords.empty())
            for (int k = 0; k < 2; ++k) m_.texcoords[2 * to + k] = m_.texcoords[2 * from + k];
        if (!m_.colors.empty())
            for (int k = 0; k < 3; ++k) m_.colors[3 * to + k] = m_.colors[3 * from + k];
        if (!m_.wind.empty())
            for (int k = 0; k < 4; ++k) m_.wind[4 * to + k] = m_.wind[4 * from + k];
        if (!m_.tangents.empty())
            for (int k = 0; k < 4; ++k) m_.tangents[4 * to + k] = m_.tangents[4 * from + k];
    }

    TriMesh& m_;
    const std::vector<uint32_t>& g_;
    std::vector<uint32_t> rep_, start_, tris_;
    std::vector<uint8_t> dead_;
    std::unordered_map<uint32_t, std::vector<uint32_t>> extra_;
    std::vector<uint32_t> ta_, tb_, shared_, ra_, rb_;
};


// Of three distinct collinear grid points, the index (0..2) of the one between the others.
int middle(const std::vector<uint32_t>& g, const uint32_t v[3]) {
    int axis = 0;  // the axis along which the points spread most orders them
    int64_t best = -1;
    for (int k = 0; k < 3; ++k) {
        const int64_t lo = std::min({g[3 * size_t(v[0]) + k], g[3 * size_t(v[1]) + k], g[3 * size_t(v[2]) + k]});
        const int64_t hi = std::max({g[3 * size_t(v[0]) + k], g[3 * size_t(v[1]) + k], g[3 * size_t(v[2]) + k]});
        if (hi - lo > best) best = hi - lo, axis = k;
    }
    const int64_t c[3] = {g[3 * size_t(v[0]) + axis], g[3 * size_t(v[1]) + axis], g[3 * size_t(v[2]) + axis]};
    for (int i = 0; i < 3; ++i)
        if ((c[i] - c[(i + 1) % 3]) * (c[i] - c[(i + 2) % 3]) < 0) return i;
    return -1;  // two points share the extreme coordinate: not distinct along the line
}

// One pass of edge flips over the flat triangles: a flat triangle (m, p, q) with m between p
// and q and its neighbour (q, p, d) across p-q become (m, p, d) and (m, d, q), unless the
// edge m-d exists. A flip whose four corners include one an earlier flip of this pass
// touched waits for the next pass, so the vertex-to-triangle table built at the start stays
// exact for every vertex a flip reads. Returns the flips made.
size_t flip_pass(TriMesh& m, const std::vector<uint32_t>& g) {
    const size_t nt = m.triangle_count(), nv = m.vertex_count();
    uint32_t* I = m.indices.data();
    std::vector<uint32_t> flats;
    for (size_t t = 0; t < nt; ++t) {
        const uint32_t* T = I + 3 * t;
        if (flat(g, T[0], T[1], T[2]) && !same_cell(g, T[0], T[1]) && !same_cell(g, T[1], T[2]) &&
            !same_cell(g, T[0], T[2]))
            flats.push_back(uint32_t(t));
    }
    if (flats.empty()) return 0;
    std::vector<uint32_t> start(nv + 1, 0), tris(3 * nt);
    for (size_t i = 0; i < 3 * nt; ++i) ++start[size_t(I[i]) + 1];
    for (size_t v = 0; v < nv; ++v) start[v + 1] += start[v];
    {
        std::vector<uint32_t> fill(start.begin(), start.end() - 1);
        for (size_t t = 0; t < nt; ++t)
            for (int k = 0; k < 3; ++k) tris[fill[I[3 * t + k]]++] = uint32_t(t);
    }
    auto has_directed = [&](uint32_t t, uint32_t a, uint32_t b) {
        const uint32_t* T = I + 3 * size_t(t);
        for (int k = 0; k < 3; ++k)
            if (T[k] == a && T[(k + 1) % 3] == b) return true;
        return false;
    };
    auto triangle_with = [&](uint32_t a, uint32_t b) -> int64_t {  // the triangle holding edge a -> b
        for (uint32_t e = start[a]; e < start[a + 1]; ++e)
            if (has_directed(tris[e], a, b)) return tris[e];
        return -1;
    };
    std::vector<uint8_t> touched(nv, 0);
    size_t flips = 0;
    for (uint32_t t : flats) {
        uint32_t* T = I + 3 * size_t(t);
        const int i = middle(g, T);
        if (i < 0) continue;
        const uint32_t mv = T[i], p = T[(i + 1) % 3], q = T[(i + 2) % 3];
        if (touched[mv] || touched[p] || touched[q]) continue;
        const int64_t u = triangle_with(q, p);
        if (u < 0) continue;
        uint32_t* U = I + 3 * size_t(u);
        const uint32_t d = U[0] + U[1] + U[2] - p - q;  // the neighbour's third corner
        if (d == mv || touched[d] || triangle_with(mv, d) >= 0 || triangle_with(d, mv) >= 0) continue;
        T[0] = mv, T[1] = p, T[2] = d;
        U[0] = mv, U[1] = d, U[2] = q;
        for (uint32_t v : {mv, p, q, d}) touched[v] = 1;
        ++flips;
    }
    return flips;
}

}  // namespace

size_t flip_flat_on_grid(TriMesh& mesh, const Quantization& q) {
    const std::vector<uint32_t> g = grid_coordinates(mesh, q);
    for (uint32_t i : mesh.indices)
        if (i >= mesh.vertex_count()) throw std::invalid_argument("encode: index out of range");
    size_t total = 0;
    for (int pass = 0; pass < 16; ++pass) {
        const size_t n = flip_pass(mesh, g);
        total += n;
        if (n == 0) break;
    }
    return total;
}

std::vector<uint32_t> grid_coordinates(const TriMesh& mesh, const Quantization& q) {
    if (q.bits < 1 || q.bits > 30) throw std::invalid_argument("encode: quantization bits must be in [1, 30]");
    const int32_t max_q = int32_t((uint32_t(1) << q.bits) - 1);
    draco::Quantizer quant;
    quant.Init(q.range, max_q);
    std::vector<uint32_t> g(mesh.positions.size());
    for (size_t i = 0; i < g.size(); ++i) {
        const int32_t c = quant.QuantizeFloat(mesh.positions[i] - q.origin[i % 3]);
        g[i] = uint32_t(std::clamp<int32_t>(c, 0, max_q));
    }
    return g;
}

size_t degenerate_on_grid(const TriMesh& mesh, const Quantization& q) {
    const std::vector<uint32_t> g = grid_coordinates(mesh, q);
    size_t n = 0;
    const uint32_t* I = mesh.indices.data();
    for (size_t t = 0; t < mesh.triangle_count(); ++t) n += flat(g, I[3 * t], I[3 * t + 1], I[3 * t + 2]);
    return n;
}

size_t weld_on_grid(TriMesh& mesh, const Quantization& q) {
    const std::vector<uint32_t> g = grid_coordinates(mesh, q);
    const size_t nv = mesh.vertex_count();
    for (uint32_t i : mesh.indices)
        if (i >= nv) throw std::invalid_argument("encode: index out of range");
    std::vector<std::pair<uint32_t, uint32_t>> cand;
    const uint32_t* I = mesh.indices.data();
    for (size_t t = 0; t < mesh.triangle_count(); ++t)
        for (int k = 0; k < 3; ++k) {
            const uint32_t a = I[3 * t + k], b = I[3 * t + (k + 1) % 3];
            if (a != b && same_cell(g, a, b)) cand.push_back({std::min(a, b), std::max(a, b)});
        }
    if (cand.empty()) return 0;
    std::sort(cand.begin(), cand.end());
    cand.erase(std::unique(cand.begin(), cand.end()), cand.end());
    Welder w(mesh, g);
    size_t removed = 0;
    // A pass can enable a collapse that an earlier one refused (a cell of three vertices).
    for (int pass = 0; pass < 4; ++pass) {
        size_t now = 0;
        for (const auto& [a, b] : cand) now += w.collapse(a, b);
        removed += now;
        if (now == 0) break;
    }
    if (removed) w.finish();
    return removed;
}

Quantization prepare_grid(const std::vector<TriMesh*>& meshes, Quantization q, bool refine, size_t* welded) {
    const int cap = std::min(30, q.bits + kMaxRefineBits);
    size_t total = 0;
    for (;;) {
        size_t left = 0;
        for (TriMesh* m : meshes) {
            if (m == nullptr) continue;
            total += weld_on_grid(*m, q);
            flip_flat_on_grid(*m, q);
            left += degenerate_on_grid(*m, q);
        }
        if (left == 0 || !refine || q.bits >= cap) break;
        ++q.bits;
    }
    if (welded) *welded = total;
    return q;
}

Quantization prepare_draco_grid(const std::vector<TriMesh*>& meshes, const spec::Draco& opt, double voxel_size,
                                size_t* welded) {
    std::vector<const TriMesh*> all(meshes.begin(), meshes.end());
    return prepare_grid(meshes, shared_quantization(all, opt, voxel_size), opt.position_bits == 0, welded);
}

}  // namespace cambium::encode

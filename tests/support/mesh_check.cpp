// Mesh validity checks shared by every test (see mesh_check.hpp).
//
// Built for meshes of several million triangles: edges are bucketed by their smaller
// vertex (a counting sort) and each short bucket is sorted by its 64-bit entries, so the
// whole edge table is a sorted vector without any node-based container. Fans and
// components use union-find over flat arrays.
#include "support/mesh_check.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <unordered_map>
#include <numeric>
#include <sstream>
#include <vector>

namespace cambium::test {
namespace {

// Union-find with path halving; roots are the smallest element of their set.
struct UnionFind {
    std::vector<uint32_t> parent;
    explicit UnionFind(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0u); }
    uint32_t find(uint32_t x) {
        while (parent[x] != x) {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        return x;
    }
    void unite(uint32_t a, uint32_t b) {
        a = find(a);
        b = find(b);
        if (a == b) return;
        if (a < b) parent[b] = a; else parent[a] = b;
    }
};

inline int corner_of(const uint32_t* tri, uint32_t v) {
    return tri[0] == v ? 0 : (tri[1] == v ? 1 : 2);
}

}  // namespace

namespace {

// The mesh with its texture seams welded (mesh/texture_space.hpp split_uv_seams: a copy
// of a vertex with the same position, normal and v, bit for bit, and u a whole number of
// periods away, within 1e-2 for the codecs' rounding: 12 bits over a 9 m uv box step 2e-3), without texcoords: the geometry
// the seams' copies close. Vertices that coincide with the same u stay apart (two
// tubes' caps starting at one point are two solids).
TriMesh weld_texture_seams(const TriMesh& mesh) {
    const size_t nv = mesh.vertex_count();
    const bool has_n = mesh.normals.size() == 3 * nv, has_uv = mesh.texcoords.size() == 2 * nv;
    std::unordered_map<std::string, std::vector<uint32_t>> group;  // key -> kept vertices (new ids)
    std::vector<uint32_t> id(nv);
    std::vector<float> kept_u;
    TriMesh out;
    std::string key(28, '\0');
    for (size_t v = 0; v < nv; ++v) {
        std::memcpy(key.data(), &mesh.positions[3 * v], 12);
        if (has_n) std::memcpy(key.data() + 12, &mesh.normals[3 * v], 12);
        if (has_uv) std::memcpy(key.data() + 24, &mesh.texcoords[2 * v + 1], 4);
        const float u = has_uv ? mesh.texcoords[2 * v] : 0.0f;
        std::vector<uint32_t>& g = group[key];
        uint32_t to = UINT32_MAX;
        for (uint32_t k : g) {
            const double d = double(u) - double(kept_u[k]), r = std::round(d);
            if (r != 0 && std::fabs(d - r) < 1e-2) {
                to = k;
                break;
            }
        }
        if (to != UINT32_MAX) {
            id[v] = to;
            continue;
        }
        id[v] = uint32_t(out.vertex_count());
        g.push_back(id[v]);
        kept_u.push_back(u);
        out.positions.insert(out.positions.end(), mesh.positions.begin() + long(3 * v), mesh.positions.begin() + long(3 * v + 3));
        if (has_n) out.normals.insert(out.normals.end(), mesh.normals.begin() + long(3 * v), mesh.normals.begin() + long(3 * v + 3));
    }
    out.indices.reserve(mesh.indices.size());
    for (uint32_t i : mesh.indices) out.indices.push_back(i < nv ? id[i] : uint32_t(out.vertex_count() + 1));
    return out;
}

MeshReport check_geometry(const TriMesh& mesh);

}  // namespace

// A mesh with texture coordinates may split vertices along its texture seams: it is
// checked with those welded.
MeshReport check_mesh(const TriMesh& mesh) {
    if (!mesh.texcoords.empty() && mesh.positions.size() % 3 == 0) return check_geometry(weld_texture_seams(mesh));
    return check_geometry(mesh);
}

namespace {

MeshReport check_geometry(const TriMesh& mesh) {
    MeshReport r;
    const size_t nv = mesh.vertex_count();
    const size_t nt = mesh.triangle_count();
    r.vertices = nv;
    r.triangles = nt;
    const float* P = mesh.positions.data();
    const uint32_t* I = mesh.indices.data();

    // --- Non-finite values, bounding box, normals.
    double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
    bool any = false;
    for (size_t v = 0; v < nv; ++v) {
        const float* p = P + 3 * v;
        bool finite = true;
        for (int k = 0; k < 3; ++k)
            if (!std::isfinite(p[k])) { ++r.nonfinite_values; finite = false; }
        if (!finite) continue;
        for (int k = 0; k < 3; ++k) {
            if (!any || p[k] < lo[k]) lo[k] = p[k];
            if (!any || p[k] > hi[k]) hi[k] = p[k];
        }
        any = true;
    }
    const double diag2 = (hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                         (hi[2] - lo[2]) * (hi[2] - lo[2]);
    const double center[3] = {0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])};

    if (!mesh.normals.empty()) {
        const size_t nn = mesh.normals.size() / 3;
        // Every vertex needs exactly one normal: missing or extra ones count as bad.
        r.bad_normals += nn > nv ? nn - nv : nv - nn;
        r.bad_normals += mesh.normals.size() % 3 != 0;
        for (size_t v = 0; v < nn; ++v) {
            const float* n = mesh.normals.data() + 3 * v;
            bool finite = true;
            for (int k = 0; k < 3; ++k)
                if (!std::isfinite(n[k])) { ++r.nonfinite_values; finite = false; }
            const double len = std::sqrt(double(n[0]) * n[0] + double(n[1]) * n[1] + double(n[2]) * n[2]);
            if (!finite || len < 0.99 || len > 1.01) ++r.bad_normals;
        }
    }

    // --- Per triangle: index range, degeneracy, area, volume, references.
    // topo[t]: triangle takes part in edge / fan analysis (in range, three distinct indices).
    std::vector<uint8_t> topo(nt, 0);
    std::vector<uint8_t> referenced(nv, 0);
    size_t topo_count = 0;
    double volume6 = 0, area2 = 0;
    const double degenerate_area2 = 2.0 * 1e-12 * diag2;  // compare against |cross| = 2 * area
    for (size_t t = 0; t < nt; ++t) {
        const uint32_t a = I[3 * t], b = I[3 * t + 1], c = I[3 * t + 2];
        if (a >= nv || b >= nv || c >= nv) { ++r.bad_indices; continue; }
        referenced[a] = referenced[b] = referenced[c] = 1;
        const bool repeated = a == b || b == c || a == c;
        double p[3][3];
        for (int k = 0; k < 3; ++k) {
            p[0][k] = double(P[3 * a + k]) - center[k];
            p[1][k] = double(P[3 * b + k]) - center[k];
            p[2][k] = double(P[3 * c + k]) - center[k];
        }
        const double e1[3] = {p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]};
        const double e2[3] = {p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]};
        const double cr[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                              e1[0] * e2[1] - e1[1] * e2[0]};
        const double cross_len = std::sqrt(cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]);
        if (std::isfinite(cross_len)) {
            area2 += cross_len;
            volume6 += p[0][0] * (p[1][1] * p[2][2] - p[1][2] * p[2][1]) +
                       p[0][1] * (p[1][2] * p[2][0] - p[1][0] * p[2][2]) +
                       p[0][2] * (p[1][0] * p[2][1] - p[1][1] * p[2][0]);
        }
        if (repeated || !(cross_len > degenerate_area2)) ++r.degenerate_triangles;
        if (!repeated) { topo[t] = 1; ++topo_count; }
    }
    r.area = 0.5 * area2;
    r.volume = volume6 / 6.0;
    size_t referenced_count = 0;
    for (size_t v = 0; v < nv; ++v) referenced_count += referenced[v];
    r.unreferenced_vertices = nv - referenced_count;

    // --- Edge table: bucket directed edges by their smaller vertex, entries are
    // (larger vertex << 32) | (triangle << 1) | (1 when the triangle goes smaller -> larger).
    std::vector<uint32_t> start(nv + 1, 0);
    for (size_t t = 0; t < nt; ++t) {
        if (!topo[t]) continue;
        for (int k = 0; k < 3; ++k) {
            const uint32_t a = I[3 * t + k], b = I[3 * t + (k + 1) % 3];
            ++start[std::min(a, b) + 1];
        }
    }
    for (size_t v = 0; v < nv; ++v) start[v + 1] += start[v];
    std::vector<uint64_t> entries(start[nv]);
    {
        std::vector<uint32_t> fill(start.begin(), start.end() - 1);
        for (size_t t = 0; t < nt; ++t) {
            if (!topo[t]) continue;
            for (int k = 0; k < 3; ++k) {
                const uint32_t a = I[3 * t + k], b = I[3 * t + (k + 1) % 3];
                const uint32_t lo_v = std::min(a, b), hi_v = std::max(a, b);
                entries[fill[lo_v]++] = (uint64_t(hi_v) << 32) | (uint64_t(t) << 1) | uint64_t(a < b);
            }
        }
    }

    // Corners are 3 * t + k; corners of one vertex that share an edge join one fan.
    UnionFind corners(3 * nt);
    for (size_t v = 0; v < nv; ++v) {
        uint64_t* b = entries.data() + start[v];
        uint64_t* e = entries.data() + start[v + 1];
        std::sort(b, e);
        for (uint64_t* g = b; g != e;) {
            const uint32_t other = uint32_t(*g >> 32);
            uint64_t* h = g;
            while (h != e && uint32_t(*h >> 32) == other) ++h;
            const size_t n = size_t(h - g);
            ++r.edges;
            if (n == 1) ++r.boundary_edges;
            else if (n >= 3) ++r.nonmanifold_edges;
            else if ((g[0] & 1) == (g[1] & 1)) ++r.misoriented_edges;
            // Join the corners at both ends of the edge.
            const uint32_t t0 = uint32_t((g[0] & 0xffffffffu) >> 1);
            const uint32_t c0v = 3 * t0 + corner_of(I + 3 * t0, uint32_t(v));
            const uint32_t c0o = 3 * t0 + corner_of(I + 3 * t0, other);
            for (uint64_t* x = g + 1; x != h; ++x) {
                const uint32_t t = uint32_t((*x & 0xffffffffu) >> 1);
                corners.unite(c0v, 3 * t + corner_of(I + 3 * t, uint32_t(v)));
                corners.unite(c0o, 3 * t + corner_of(I + 3 * t, other));
            }
            g = h;
        }
    }
    {
        std::vector<uint32_t> fans(nv, 0);
        for (size_t t = 0; t < nt; ++t) {
            if (!topo[t]) continue;
            for (int k = 0; k < 3; ++k) {
                const uint32_t c = uint32_t(3 * t + k);
                if (corners.find(c) == c) ++fans[I[c]];
            }
        }
        for (size_t v = 0; v < nv; ++v) r.nonmanifold_vertices += fans[v] > 1;
    }

    // --- Components: triangles connected through shared vertices.
    UnionFind verts(nv);
    for (size_t t = 0; t < nt; ++t) {
        const uint32_t a = I[3 * t], b = I[3 * t + 1], c = I[3 * t + 2];
        if (a >= nv || b >= nv || c >= nv) continue;
        verts.unite(a, b);
        verts.unite(a, c);
    }
    std::vector<int64_t> part_of(nv, -1);
    for (size_t v = 0; v < nv; ++v)
        if (referenced[v] && verts.find(uint32_t(v)) == v) part_of[v] = int64_t(r.components++);
    // Per component: vertices, edges (by their smaller vertex), triangles and volume.
    r.parts.assign(r.components, {});
    for (size_t v = 0; v < nv; ++v)
        if (referenced[v]) {
            MeshReport::Component& c = r.parts[size_t(part_of[verts.find(uint32_t(v))])];
            ++c.euler;
            for (uint64_t* g = entries.data() + start[v]; g != entries.data() + start[v + 1];) {  // sorted above
                const uint32_t other = uint32_t(*g >> 32);
                while (g != entries.data() + start[v + 1] && uint32_t(*g >> 32) == other) ++g;
                --c.euler;
            }
        }
    for (size_t t = 0; t < nt; ++t) {
        const uint32_t a = I[3 * t], b = I[3 * t + 1], c = I[3 * t + 2];
        if (a >= nv || b >= nv || c >= nv) continue;
        MeshReport::Component& part = r.parts[size_t(part_of[verts.find(a)])];
        ++part.triangles;
        if (topo[t]) ++part.euler;
        double p[3][3];
        for (int k = 0; k < 3; ++k) {
            p[0][k] = double(P[3 * a + k]) - center[k];
            p[1][k] = double(P[3 * b + k]) - center[k];
            p[2][k] = double(P[3 * c + k]) - center[k];
        }
        part.volume += (p[0][0] * (p[1][1] * p[2][2] - p[1][2] * p[2][1]) +
                        p[0][1] * (p[1][2] * p[2][0] - p[1][0] * p[2][2]) +
                        p[0][2] * (p[1][0] * p[2][1] - p[1][1] * p[2][0])) / 6.0;
    }
    for (const MeshReport::Component& c : r.parts) r.inverted_components += !(c.volume > 0);
    std::stable_sort(r.parts.begin(), r.parts.end(),
                     [](const MeshReport::Component& x, const MeshReport::Component& y) { return x.triangles > y.triangles; });

    r.euler = long(referenced_count) - long(r.edges) + long(topo_count);
    return r;
}

}  // namespace

std::string MeshReport::summary() const {
    std::ostringstream s;
    s << "vertices=" << vertices << " triangles=" << triangles << " edges=" << edges
      << " boundary_edges=" << boundary_edges << " nonmanifold_edges=" << nonmanifold_edges
      << " misoriented_edges=" << misoriented_edges << " nonmanifold_vertices=" << nonmanifold_vertices
      << " degenerate_triangles=" << degenerate_triangles << " unreferenced_vertices=" << unreferenced_vertices
      << " bad_indices=" << bad_indices << " nonfinite_values=" << nonfinite_values
      << " bad_normals=" << bad_normals << " components=" << components << " euler=" << euler
      << " volume=" << volume << " area=" << area << " inverted_components=" << inverted_components;
    return s.str();
}

bool is_valid_solid(const MeshReport& r, long euler) {
    return r.triangles > 0 && r.boundary_edges == 0 && r.nonmanifold_edges == 0 &&
           r.misoriented_edges == 0 && r.nonmanifold_vertices == 0 && r.degenerate_triangles == 0 &&
           r.bad_indices == 0 && r.nonfinite_values == 0 && r.bad_normals == 0 && r.components == 1 &&
           r.euler == euler && r.volume > 0;
}

bool is_valid_solid_any_genus(const MeshReport& r) {
    return r.euler <= 2 && r.euler % 2 == 0 && is_valid_solid(r, r.euler);
}

bool is_valid_solids(const MeshReport& r, size_t components) {
    bool genus_ok = true;
    for (const MeshReport::Component& c : r.parts) genus_ok = genus_ok && c.euler <= 2 && c.euler % 2 == 0;
    return r.triangles > 0 && r.boundary_edges == 0 && r.nonmanifold_edges == 0 && r.misoriented_edges == 0 &&
           r.nonmanifold_vertices == 0 && r.degenerate_triangles == 0 && r.bad_indices == 0 &&
           r.nonfinite_values == 0 && r.bad_normals == 0 && r.inverted_components == 0 && genus_ok &&
           (components == 0 || r.components == components);
}

}  // namespace cambium::test

// Simplifier and LOD chains on meshoptimizer (see simplify.hpp).
//
// meshopt_simplify returns an index buffer into the input's vertices; the result is then
// vertex-cache ordered, and meshopt_optimizeVertexFetchRemap builds the compact vertex order
// (first use), through which every vertex stream (positions, normals, texcoords) is copied.
// The topology check is exact and linear-ish: every directed edge looked up among its two
// vertices' corners (each must appear once, its reverse once), then one walk around every
// vertex's fan.
#include "mesh/simplify.hpp"
#include "core/timing.hpp"

#include "mesh/distance.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numeric>
#include <optional>
#include <stdexcept>
#include <string>
#include <unordered_map>

#include <meshoptimizer.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

namespace cambium::mesh {
namespace {

using Clock = std::chrono::steady_clock;


void check_shape(const TriMesh& m) {
    const size_t nv = m.vertex_count();
    if (m.positions.size() % 3 != 0 || m.indices.size() % 3 != 0)
        throw std::invalid_argument("simplify: positions / indices are not whole triples");
    if (!m.normals.empty() && m.normals.size() != 3 * nv)
        throw std::invalid_argument("simplify: normals must have one xyz per vertex");
    if (!m.texcoords.empty() && m.texcoords.size() != 2 * nv)
        throw std::invalid_argument("simplify: texcoords must have one uv per vertex");
    if (nv > std::numeric_limits<uint32_t>::max()) throw std::invalid_argument("simplify: too many vertices");
    for (uint32_t i : m.indices)
        if (i >= nv) throw std::invalid_argument("simplify: index out of range");
}

uint32_t find_root(std::vector<uint32_t>& parent, uint32_t v) {
    while (parent[v] != v) v = parent[v] = parent[parent[v]];
    return v;
}

// Area-weighted face normals, normalised; a vertex whose sum vanishes keeps `fallback`'s.
void recompute_normals(TriMesh& m, const std::vector<float>& fallback) {
    const size_t nv = m.vertex_count();
    std::vector<double> acc(3 * nv, 0.0);
    const float* P = m.positions.data();
    for (size_t t = 0; t < m.triangle_count(); ++t) {
        const uint32_t a = m.indices[3 * t], b = m.indices[3 * t + 1], c = m.indices[3 * t + 2];
        double e1[3], e2[3];
        for (int k = 0; k < 3; ++k) {
            e1[k] = double(P[3 * b + k]) - P[3 * a + k];
            e2[k] = double(P[3 * c + k]) - P[3 * a + k];
        }
        const double n[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                             e1[0] * e2[1] - e1[1] * e2[0]};  // length = 2 * area
        for (uint32_t v : {a, b, c})
            for (int k = 0; k < 3; ++k) acc[3 * size_t(v) + k] += n[k];
    }
    m.normals.resize(3 * nv);
    for (size_t v = 0; v < nv; ++v) {
        const double l = std::sqrt(acc[3 * v] * acc[3 * v] + acc[3 * v + 1] * acc[3 * v + 1] +
                                   acc[3 * v + 2] * acc[3 * v + 2]);
        for (int k = 0; k < 3; ++k)
            m.normals[3 * v + k] = l > 0 ? float(acc[3 * v + k] / l)
                                         : (fallback.empty() ? 0.0f : fallback[3 * v + k]);
    }
}

// The mesh made of `mesh`'s vertices referenced by `idx` (indices into mesh), vertex-cache
// then vertex-fetch ordered.
TriMesh compact(const TriMesh& mesh, const std::vector<uint32_t>& idx) {
    const size_t nv = mesh.vertex_count(), ni = idx.size();
    std::vector<uint32_t> ordered(ni);
    meshopt_optimizeVertexCache(ordered.data(), idx.data(), ni, nv);
    std::vector<uint32_t> remap(nv);
    const size_t used = meshopt_optimizeVertexFetchRemap(remap.data(), ordered.data(), ni, nv);
    TriMesh out;
    out.positions.resize(3 * used);
    meshopt_remapVertexBuffer(out.positions.data(), mesh.positions.data(), nv, 3 * sizeof(float), remap.data());
    if (!mesh.normals.empty()) {
        out.normals.resize(3 * used);
        meshopt_remapVertexBuffer(out.normals.data(), mesh.normals.data(), nv, 3 * sizeof(float), remap.data());
    }
    if (!mesh.texcoords.empty()) {
        out.texcoords.resize(2 * used);
        meshopt_remapVertexBuffer(out.texcoords.data(), mesh.texcoords.data(), nv, 2 * sizeof(float),
                                  remap.data());
    }
    out.indices.resize(ni);
    meshopt_remapIndexBuffer(out.indices.data(), ordered.data(), ni, remap.data());
    return out;
}

// Largest distance from the samples of `from` (its vertices and triangle centroids) to the
// surface `to`, or `cap` when some sample has no triangle of `to` within cap.
double deviation(const TriMesh& from, const TriMesh& to, double cap) {
    if (to.triangle_count() == 0) return cap;
    return TriangleIndex(to, cap).max_distance(mesh_samples(from));
}

}  // namespace

namespace {

struct Topology {
    bool ok = false;
    size_t components = 0;
    long euler = 0;
    std::vector<uint32_t> bad;  // vertices of defects (when collected), sorted, unique
};

// The closed-manifold check on positions P (nv vertices, bounding-box diagonal^2 diag2 for the
// zero-area threshold) and triangles I; indices must be < nv.
Topology check_topology(const float* P, size_t nv, double diag2, const std::vector<uint32_t>& indices,
                        bool collect) {
    Topology r;
    const size_t nt = indices.size() / 3;
    const uint32_t* I = indices.data();
    bool ok = nt > 0;
    auto flag = [&](uint32_t v) {
        ok = false;
        if (collect) r.bad.push_back(v);
    };

    // Degenerate triangles: repeated index, or |cross| below mesh_check's threshold.
    const double min_cross = 2.0 * 1e-12 * diag2;
    for (size_t t = 0; t < nt; ++t) {
        const uint32_t a = I[3 * t], b = I[3 * t + 1], c = I[3 * t + 2];
        double e1[3], e2[3];
        for (int k = 0; k < 3; ++k) {
            e1[k] = double(P[3 * size_t(b) + k]) - P[3 * size_t(a) + k];
            e2[k] = double(P[3 * size_t(c) + k]) - P[3 * size_t(a) + k];
        }
        const double cx = e1[1] * e2[2] - e1[2] * e2[1], cy = e1[2] * e2[0] - e1[0] * e2[2],
                     cz = e1[0] * e2[1] - e1[1] * e2[0];
        if (a == b || b == c || a == c || !(std::sqrt(cx * cx + cy * cy + cz * cz) > min_cross))
            for (uint32_t v : {a, b, c}) flag(v);
    }

    // Corners at each vertex (by vertex, CSR): triangle (v, b, c) gives v the corner (b, c),
    // so v's outgoing directed edges are its corners' first members.
    std::vector<uint32_t> start(nv + 1, 0);
    for (size_t i = 0; i < 3 * nt; ++i) ++start[I[i] + 1];
    for (size_t v = 0; v < nv; ++v) start[v + 1] += start[v];
    std::vector<std::pair<uint32_t, uint32_t>> corner(3 * nt);
    {
        std::vector<uint32_t> fill(start.begin(), start.end() - 1);
        for (size_t t = 0; t < nt; ++t)
            for (int k = 0; k < 3; ++k)
                corner[fill[I[3 * t + k]]++] = {I[3 * t + (k + 1) % 3], I[3 * t + (k + 2) % 3]};
    }
    auto has_edge = [&](uint32_t a, uint32_t b) {  // the directed edge a -> b
        for (uint32_t j = start[a]; j < start[a + 1]; ++j)
            if (corner[j].first == b) return true;
        return false;
    };

    // Directed edges: each exactly once, and its reverse present (closed, oriented, 2 per
    // edge), looked up in the two vertices' corners (linear in the triangles for bounded
    // valence; it replaced two sorts of all directed edges). `edges` counts the distinct
    // undirected edges: a -> b at its first occurrence, once per pair with a reverse.
    size_t edges = 0;
    for (uint32_t a = 0; a < nv; ++a)
        for (uint32_t j = start[a]; j < start[a + 1]; ++j) {
            const uint32_t b = corner[j].first;
            bool repeated = false;
            for (uint32_t i = start[a]; i < j && !repeated; ++i) repeated = corner[i].first == b;
            const bool reverse = has_edge(b, a);
            if (repeated || !reverse) {
                flag(a);
                flag(b);
            }
            if (!repeated) edges += !reverse || a <= b;
        }
    // Two triangles on the same three vertices: in a closed manifold they make a flat,
    // zero-volume pocket of their own (meshoptimizer folds a twig tip into one).
    {
        std::vector<std::array<uint32_t, 3>> sets(nt);
        for (size_t t = 0; t < nt; ++t) {
            sets[t] = {I[3 * t], I[3 * t + 1], I[3 * t + 2]};
            std::sort(sets[t].begin(), sets[t].end());
        }
        tbb::parallel_sort(sets.begin(), sets.end());
        for (size_t t = 1; t < nt; ++t)
            if (sets[t] == sets[t - 1])
                for (uint32_t v : sets[t]) flag(v);
    }

    // Vertex fans: the corners at v, as b -> c (triangle v, b, c), must form one cycle.
    if (ok || collect) {
        for (size_t v = 0; v < nv && (ok || collect); ++v) {
            const uint32_t s = start[v], e = start[v + 1];
            if (s == e) continue;
            uint32_t at = corner[s].second, steps = 1;
            while (at != corner[s].first && steps <= e - s) {
                uint32_t next = std::numeric_limits<uint32_t>::max();
                for (uint32_t j = s; j < e; ++j)
                    if (corner[j].first == at) next = corner[j].second;
                if (next == std::numeric_limits<uint32_t>::max()) break;
                at = next;
                ++steps;
            }
            if (at != corner[s].first || steps != e - s) flag(uint32_t(v));
        }
    }

    // Components (union-find over edges) and V - E + F over referenced vertices.
    std::vector<uint32_t> parent(nv);
    std::iota(parent.begin(), parent.end(), 0u);
    std::vector<uint8_t> referenced(nv, 0);
    for (size_t t = 0; t < nt; ++t)
        for (int k = 0; k < 3; ++k) {
            const uint32_t a = I[3 * t + k], b = I[3 * t + (k + 1) % 3];
            referenced[a] = 1;
            parent[find_root(parent, a)] = find_root(parent, b);
        }
    size_t verts = 0;
    for (size_t v = 0; v < nv; ++v)
        if (referenced[v]) {
            ++verts;
            r.components += find_root(parent, uint32_t(v)) == v;
        }
    r.euler = long(verts) - long(edges) + long(nt);
    r.ok = ok;
    std::sort(r.bad.begin(), r.bad.end());
    r.bad.erase(std::unique(r.bad.begin(), r.bad.end()), r.bad.end());
    return r;
}

double diagonal2(const TriMesh& m) {
    double d2 = 0;
    if (m.vertex_count() == 0) return 0;
    const auto lo = m.lo(), hi = m.hi();
    for (int k = 0; k < 3; ++k) d2 += double(hi[k] - lo[k]) * double(hi[k] - lo[k]);
    return d2;
}

// meshopt_simplify never moves or removes a vertex with three or more position-identical
// copies ("wedges"; meshoptimizer classifies it Kind_Locked), and the vertices around it get
// open edges, so meshopt_SimplifyLockBorder locks them too. lock_indices gives every triangle
// at a locked vertex but the first its own copy (appended after the input's vertices);
// positions_out has the copies' positions, origin[copy - nv] the vertex each copies.
void lock_indices(const TriMesh& mesh, const std::vector<uint8_t>& locked, std::vector<uint32_t>& indices_out,
                  std::vector<float>& positions_out, std::vector<uint32_t>& origin) {
    const size_t nv = mesh.vertex_count();
    indices_out = mesh.indices;
    positions_out = mesh.positions;
    origin.clear();
    std::vector<uint8_t> seen(nv, 0);
    for (uint32_t& i : indices_out) {
        if (!locked[i]) continue;
        if (!seen[i]) {
            seen[i] = 1;
            continue;
        }
        const uint32_t copy = uint32_t(nv + origin.size());
        origin.push_back(i);
        for (int k = 0; k < 3; ++k) positions_out.push_back(mesh.positions[3 * size_t(i) + k]);
        i = copy;
    }
}

}  // namespace

bool is_closed_manifold(const TriMesh& mesh, size_t* components, long* euler) {
    const size_t nv = mesh.vertex_count();
    for (uint32_t i : mesh.indices)
        if (i >= nv) return false;
    const Topology t = check_topology(mesh.positions.data(), nv, diagonal2(mesh), mesh.indices, false);
    if (components != nullptr) *components = t.components;
    if (euler != nullptr) *euler = t.euler;
    return t.ok;
}

TriMesh simplify(const TriMesh& mesh, const SimplifyOptions& opt, SimplifyStats* stats) {
    const auto t0 = Clock::now();
    check_shape(mesh);
    if (opt.target_triangles == 0 && !(opt.ratio > 0 && opt.ratio <= 1))
        throw std::invalid_argument("simplify: ratio must be in (0, 1]");
    if (!std::isfinite(opt.target_error)) throw std::invalid_argument("simplify: target_error must be finite");

    const size_t nv = mesh.vertex_count(), nt = mesh.triangle_count();
    SimplifyStats st;
    st.triangles_in = nt;
    st.vertices_in = nv;
    size_t target = opt.target_triangles > 0 ? opt.target_triangles
                                             : size_t(std::ceil(opt.ratio * double(nt)));
    target = std::clamp<size_t>(target, 1, std::max<size_t>(nt, 1));
    st.error_scale = nv > 0 ? double(meshopt_simplifyScale(mesh.positions.data(), nv, 3 * sizeof(float))) : 0;
    float rel_error = std::numeric_limits<float>::max();
    if (opt.target_error > 0)
        rel_error = opt.error_absolute ? (st.error_scale > 0 ? float(opt.target_error / st.error_scale) : 0.0f)
                                       : float(opt.target_error);
    const double bound = opt.target_error <= 0 ? 0.0
                         : opt.error_absolute  ? opt.target_error
                                               : opt.target_error * st.error_scale;
    TriMesh out;
    bool done = false;
    if (target < nt) {
        const double diag2 = diagonal2(mesh);
        const Topology in = opt.validate ? check_topology(mesh.positions.data(), nv, diag2, mesh.indices, false)
                                         : Topology{};
        const bool check = in.ok;
        // Defects are first repaired by locking the vertices around them (same target);
        // when locking finds nothing new, or after kLockRounds, the target count is bisected
        // between `bad` (a result count whose topology broke) and `good` (the smallest valid
        // result so far, or the input).
        constexpr int kLockRounds = kMaxAttempts - 4;
        std::vector<uint8_t> locked(nv, 0);
        bool any_locked = false;
        size_t bad = 0, good = nt;
        constexpr int kMaxTightening = 5;  // error-limit reductions before giving up
        int tightened = 0;
        const size_t close_enough = std::max<size_t>(2, nt / 200);
        std::vector<uint32_t> work_indices, origin, idx;
        std::vector<float> work_positions;
        for (int attempt = 0; attempt < kMaxAttempts && target < nt; ++attempt) {
            const uint32_t* I = mesh.indices.data();
            const float* P = mesh.positions.data();
            size_t work_nv = nv;
            if (any_locked) {
                lock_indices(mesh, locked, work_indices, work_positions, origin);
                I = work_indices.data();
                P = work_positions.data();
                work_nv = nv + origin.size();
            }
            idx.resize(mesh.indices.size());
            float err = 0;
            const size_t n = meshopt_simplify(idx.data(), I, mesh.indices.size(), P, work_nv, 3 * sizeof(float),
                                              3 * target, rel_error, opt.lock_border ? meshopt_SimplifyLockBorder : 0, &err);
            ++st.attempts;
            if (n / 3 >= nt) break;  // nothing collapses within the error bound: keep the input
            idx.resize(n);
            for (uint32_t& i : idx)
                if (i >= nv) i = origin[i - nv];
            Topology t;
            if (check) t = check_topology(mesh.positions.data(), nv, diag2, idx, true);
            const bool topo_ok = !check || (t.ok && t.components == in.components && t.euler == in.euler);
            if (!topo_ok) {
                size_t fresh = 0;
                for (uint32_t v : t.bad)
                    if (!locked[v]) locked[v] = 1, ++fresh;
                st.locked += fresh;
                any_locked = any_locked || fresh > 0;
                if (fresh > 0 && attempt + 1 < kLockRounds) continue;  // same target, more locks
                bad = std::max(bad, std::max(target, n / 3));
                if (good <= bad + close_enough) break;
                target = bad + (good - bad) / 2;  // less aggressive, half-way to the best valid
                continue;
            }
            TriMesh cand = compact(mesh, idx);
            if (bound > 0 && opt.check_deviation) {
                const double d = std::max(deviation(mesh, cand, 2 * bound), deviation(cand, mesh, 2 * bound));
                if (d > bound) {
                    // meshoptimizer's error underestimates the distance: tighten it and retry.
                    if (++tightened > kMaxTightening) break;
                    rel_error = float(double(rel_error) * 0.8 * bound / d);
                    continue;
                }
                st.deviation = d;
            }
            if (!done || cand.triangle_count() < out.triangle_count()) {
                out = std::move(cand);
                st.error = double(err) * st.error_scale;
                done = true;
            }
            good = std::min(good, n / 3);
            if (bad == 0 || good <= bad + close_enough) break;
            target = bad + (good - bad) / 2;
        }
        st.fell_back = !done;
    }
    if (!done) out = mesh;  // nothing to remove, or every attempt broke the topology
    if (opt.recompute_normals && done) {
        const std::vector<float> kept = out.normals;
        recompute_normals(out, kept);
    }
    st.triangles_out = out.triangle_count();
    st.vertices_out = out.vertex_count();
    st.ms = ms_since(t0);
    if (stats != nullptr) *stats = st;
    return out;
}

std::vector<TriMesh> lod_chain(const TriMesh& base, const std::vector<LodLevel>& levels,
                               std::vector<SimplifyStats>* stats) {
    for (size_t i = 0; i < levels.size(); ++i) {
        const LodLevel& l = levels[i];
        const std::string where = "lod_chain: level " + std::to_string(i);
        if (!(l.ratio >= 0 && l.ratio <= 1)) throw std::invalid_argument(where + ": ratio must be in (0, 1]");
        if (!(l.error >= 0) || std::isinf(l.error)) throw std::invalid_argument(where + ": error must be >= 0");
        if (l.ratio == 0 && l.error == 0) throw std::invalid_argument(where + ": needs a ratio or an error");
    }
    std::vector<TriMesh> chain;
    if (stats != nullptr) stats->clear();
    size_t prev = base.triangle_count();
    for (const LodLevel& l : levels) {
        if (prev <= 1) break;
        SimplifyOptions o;
        o.ratio = l.ratio > 0 ? l.ratio : 1;
        o.target_triangles = l.ratio > 0 ? 0 : 1;  // error only: as far as the error allows
        o.target_error = l.error;
        o.error_absolute = true;
        SimplifyStats st;
        TriMesh m = simplify(base, o, &st);
        if (m.triangle_count() >= prev) {
            SimplifyStats again;
            o.target_triangles = prev - 1;
            m = simplify(base, o, &again);
            again.ms += st.ms;
            again.attempts += st.attempts;
            again.locked += st.locked;
            st = again;
            if (m.triangle_count() >= prev) break;  // cannot get smaller: the chain ends here
        }
        prev = m.triangle_count();
        chain.push_back(std::move(m));
        if (stats != nullptr) stats->push_back(st);
    }
    return chain;
}

namespace {

// Euler characteristic (V - E + F over referenced vertices) and component count of triangles
// whose indices are all < nv: a block whose rim is kept has the same two after a
// simplification that kept its topology.
std::pair<long, size_t> dense_topology(const std::vector<uint32_t>& idx, size_t nv) {
    std::vector<uint32_t> parent(nv);
    std::iota(parent.begin(), parent.end(), 0u);
    std::vector<uint8_t> used(nv, 0);
    // Undirected edges bucketed by their smaller end (counting sort), deduplicated per bucket.
    std::vector<uint32_t> start(nv + 1, 0), other(idx.size());
    for (size_t t = 0; t + 2 < idx.size(); t += 3)
        for (int k = 0; k < 3; ++k) ++start[std::min(idx[t + k], idx[t + (k + 1) % 3]) + 1];
    for (size_t v = 0; v < nv; ++v) start[v + 1] += start[v];
    std::vector<uint32_t> fill(start.begin(), start.end() - 1);
    for (size_t t = 0; t + 2 < idx.size(); t += 3)
        for (int k = 0; k < 3; ++k) {
            const uint32_t a = idx[t + k], b = idx[t + (k + 1) % 3];
            used[a] = 1;
            parent[find_root(parent, a)] = find_root(parent, b);
            other[fill[std::min(a, b)]++] = std::max(a, b);
        }
    size_t ne = 0, nu = 0, comps = 0;
    for (size_t v = 0; v < nv; ++v) {
        std::sort(other.begin() + start[v], other.begin() + start[v + 1]);
        ne += size_t(std::unique(other.begin() + start[v], other.begin() + start[v + 1]) - (other.begin() + start[v]));
        if (used[v]) ++nu, comps += find_root(parent, uint32_t(v)) == v;
    }
    return {long(nu) - long(ne) + long(idx.size() / 3), comps};
}

// One block of a parallel pass: the triangles `tris` of `mesh` (which may also hold other
// blocks' triangles), simplified on their own with their rim locked (meshopt's border), and
// `locked` vertices kept in place by giving every triangle at one but the first its own
// copy. Returns the result's triangles as indices into mesh. `stamp` is this thread's
// scratch (mesh.vertex_count() entries, any content).
std::vector<uint32_t> simplify_block(const TriMesh& mesh, const uint32_t* tris, size_t count, double abs_error,
                                     size_t target, const std::vector<uint8_t>& locked,
                                     std::vector<uint32_t>& stamp, std::vector<uint32_t>& global,
                                     std::optional<std::pair<long, size_t>>& before) {
    global.clear();
    std::vector<uint32_t> idx(3 * count);
    std::vector<float> pos;
    std::vector<uint8_t> seen_locked;
    for (size_t t = 0; t < count; ++t)
        for (int k = 0; k < 3; ++k) {
            const uint32_t v = mesh.indices[3 * size_t(tris[t]) + k];
            uint32_t l = stamp[v];
            const bool fresh = !(l < global.size() && global[l] == v);
            if (fresh || (locked[v] && seen_locked[l])) {
                l = uint32_t(global.size());
                if (fresh) stamp[v] = l;
                global.push_back(v);
                seen_locked.push_back(0);
                pos.insert(pos.end(), mesh.positions.begin() + 3 * size_t(v), mesh.positions.begin() + 3 * size_t(v) + 3);
            }
            if (locked[v]) seen_locked[stamp[v]] = 1;
            idx[3 * t + k] = l;
        }
    const size_t nl = global.size();
    const float scale = meshopt_simplifyScale(pos.data(), nl, 3 * sizeof(float));
    const float rel = abs_error > 0 && scale > 0 ? float(abs_error / scale) : std::numeric_limits<float>::max();
    // Local indices without the locked copies: each copy stands for its vertex's first.
    std::vector<uint32_t> first(nl);
    for (size_t l = 0; l < nl; ++l) first[l] = stamp[global[l]];
    std::vector<uint32_t> plain(idx.size());
    for (size_t i = 0; i < idx.size(); ++i) plain[i] = first[idx[i]];
    if (!before) before = dense_topology(plain, nl);
    // A result that changed the piece's topology (a twig pinched off, a handle closed, a
    // small shell gone) is redone with half the error, then given up (the block unchanged).
    float limit = rel;
    std::vector<uint32_t> out(idx.size());
    for (int attempt = 0; attempt < 3; ++attempt, limit *= 0.5f) {
        out.resize(idx.size());
        const size_t n = meshopt_simplify(out.data(), idx.data(), idx.size(), pos.data(), nl, 3 * sizeof(float),
                                          std::max<size_t>(3 * target, 3), limit, meshopt_SimplifyLockBorder, nullptr);
        out.resize(n);
        for (uint32_t& i : out) i = first[i];
        if (n > 0 && dense_topology(out, nl) == *before) {
            for (uint32_t& i : out) i = global[i];
            return out;
        }
    }
    std::vector<uint32_t> original(3 * count);
    for (size_t t = 0; t < count; ++t)
        for (int k = 0; k < 3; ++k) original[3 * t + k] = mesh.indices[3 * size_t(tris[t]) + k];
    return original;
}

// One pass: the triangles of `mesh` in blocks of edge `block` offset by `shift` (world
// units, by centroid), each simplified by simplify_block in parallel; rounds of topology
// repair redo only the blocks that hold a newly locked vertex.
class ParallelPass {
public:
    // pass: which pass (its blocks are shifted by `shift`); opt: the limits and the cache.
    ParallelPass(const TriMesh& mesh, double block, double shift, int pass, const ParallelOptions& opt)
        : mesh_(mesh) {
        const size_t nt = mesh.triangle_count();
        std::vector<std::pair<uint64_t, uint32_t>> keyed(nt);
        tbb::parallel_for(tbb::blocked_range<size_t>(0, nt, 8192), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t t = r.begin(); t != r.end(); ++t) {
                uint64_t key = 0;
                for (int k = 0; k < 3; ++k) {
                    const double c = (double(mesh.positions[3 * size_t(mesh.indices[3 * t]) + k]) +
                                      mesh.positions[3 * size_t(mesh.indices[3 * t + 1]) + k] +
                                      mesh.positions[3 * size_t(mesh.indices[3 * t + 2]) + k]) / 3;
                    key = (key << 21) | (uint64_t(int64_t(std::floor((c - shift) / block)) + (1 << 20)) & 0x1fffff);
                }
                keyed[t] = {key, uint32_t(t)};
            }
        });
        tbb::parallel_sort(keyed.begin(), keyed.end());
        order_.resize(nt);
        for (size_t i = 0; i < nt; ++i) {
            if (i == 0 || keyed[i].first != keyed[i - 1].first) {
                starts_.push_back(i);
                keys_.push_back(keyed[i].first);
            }
            order_[i] = keyed[i].second;
        }
        starts_.push_back(nt);
        results_.resize(starts_.size() - 1);
        before_.resize(starts_.size() - 1);
        // Each block's error limit: the smallest of its cells' (edge block / 2; a block of
        // pass p covers cells 2 b + p % 2 and the next, per axis).
        limits_.assign(results_.size(), opt.error);
        if (!opt.tighter.empty())
            for (size_t b = 0; b < keys_.size(); ++b) {
                int64_t c[3];
                for (int k = 0; k < 3; ++k)
                    c[k] = 2 * (int64_t((keys_[b] >> (21 * (2 - k))) & 0x1fffff) - (1 << 20)) + pass % 2;
                for (int n = 0; n < 8; ++n) {
                    const auto it = opt.tighter.find(parallel_cell_key(c[0] + (n & 1), c[1] + ((n >> 1) & 1), c[2] + ((n >> 2) & 1)));
                    if (it != opt.tighter.end()) limits_[b] = std::min(limits_[b], it->second);
                }
            }
        if (opt.cache) {
            auto& kept = opt.cache->passes[pass];
            entries_.resize(keys_.size());
            for (size_t b = 0; b < keys_.size(); ++b) entries_[b] = &kept[keys_[b]];
        }
    }

    // Simplifies the blocks holding a vertex with redo[v] (every block when redo is null).
    // A block whose input (triangles, locked vertices, limit, target) is its kept result's
    // input takes that result.
    void run(double fraction, const std::vector<uint8_t>& locked, const std::vector<uint8_t>* redo) {
        const size_t nb = results_.size();
        tbb::enumerable_thread_specific<std::pair<std::vector<uint32_t>, std::vector<uint32_t>>> scratch(
            [&] { return std::make_pair(std::vector<uint32_t>(mesh_.vertex_count(), 0u), std::vector<uint32_t>()); });
        std::atomic<size_t> simplified{0}, reused{0};
        tbb::parallel_for(tbb::blocked_range<size_t>(0, nb, 1), [&](const tbb::blocked_range<size_t>& r) {
            auto& [stamp, global] = scratch.local();
            for (size_t b = r.begin(); b != r.end(); ++b) {
                const uint32_t* tris = order_.data() + starts_[b];
                const size_t count = starts_[b + 1] - starts_[b];
                if (redo && !holds(tris, count, *redo)) continue;
                const size_t target = fraction > 0 ? size_t(std::ceil(fraction * double(count))) : 1;
                std::vector<BlockCache::Entry>* kept = entries_.empty() ? nullptr : entries_[b];
                if (kept) {
                    std::vector<uint32_t> in(3 * count), locks;
                    for (size_t t = 0; t < count; ++t)
                        for (int k = 0; k < 3; ++k) {
                            const uint32_t v = mesh_.indices[3 * size_t(tris[t]) + k];
                            in[3 * t + k] = v;
                            if (locked[v]) locks.push_back(v);
                        }
                    std::sort(locks.begin(), locks.end());
                    locks.erase(std::unique(locks.begin(), locks.end()), locks.end());
                    bool hit = false;
                    for (const auto& e : *kept)
                        if (e.limit == limits_[b] && e.target == target && e.locked == locks && e.input == in) {
                            results_[b] = e.result;
                            hit = true;
                            break;
                        }
                    if (hit) {
                        ++reused;
                        continue;
                    }
                    results_[b] = simplify_block(mesh_, tris, count, limits_[b], target, locked, stamp, global, before_[b]);
                    constexpr size_t kKept = 4;  // results kept per block, the oldest replaced
                    if (kept->size() == kKept) kept->erase(kept->begin());
                    kept->emplace_back();
                    BlockCache::Entry* e = &kept->back();
                    e->valid = true;
                    e->limit = limits_[b];
                    e->target = target;
                    e->input = std::move(in);
                    e->locked = std::move(locks);
                    e->result = results_[b];
                } else {
                    results_[b] = simplify_block(mesh_, tris, count, limits_[b], target, locked, stamp, global, before_[b]);
                }
                ++simplified;
            }
        });
        simplified_ += simplified;
        reused_ += reused;
    }

    // Puts back the original triangles of every block holding a vertex with mark[v]: with
    // the rims locked they fit their neighbours' results exactly.
    void revert(const std::vector<uint8_t>& mark) {
        for (size_t b = 0; b < results_.size(); ++b) {
            const uint32_t* tris = order_.data() + starts_[b];
            const size_t count = starts_[b + 1] - starts_[b];
            if (!holds(tris, count, mark)) continue;
            results_[b].resize(3 * count);
            for (size_t t = 0; t < count; ++t)
                for (int k = 0; k < 3; ++k) results_[b][3 * t + k] = mesh_.indices[3 * size_t(tris[t]) + k];
        }
    }

    std::vector<uint32_t> indices() const {
        std::vector<uint32_t> out;
        for (const auto& r : results_) out.insert(out.end(), r.begin(), r.end());
        return out;
    }
    size_t simplified() const { return simplified_; }
    size_t reused() const { return reused_; }

private:
    bool holds(const uint32_t* tris, size_t count, const std::vector<uint8_t>& mark) const {
        for (size_t t = 0; t < count; ++t)
            for (int k = 0; k < 3; ++k)
                if (mark[mesh_.indices[3 * size_t(tris[t]) + k]]) return true;
        return false;
    }
    const TriMesh& mesh_;
    std::vector<uint32_t> order_;
    std::vector<size_t> starts_;
    std::vector<uint64_t> keys_;   // each block's key (its cell of edge `block`, 21 bits an axis)
    std::vector<double> limits_;   // each block's error limit
    std::vector<std::vector<BlockCache::Entry>*> entries_;
    std::vector<std::vector<uint32_t>> results_;
    std::vector<std::optional<std::pair<long, size_t>>> before_;  // each block's topology, once
    size_t simplified_ = 0, reused_ = 0;
};

}  // namespace

TriMesh simplify_parallel(const TriMesh& mesh, const ParallelOptions& opt, SimplifyStats* stats) {
    const auto t0 = Clock::now();
    check_shape(mesh);
    if (!(opt.block > 0)) throw std::invalid_argument("simplify_parallel: block must be > 0");
    SimplifyStats st;
    st.triangles_in = mesh.triangle_count();
    st.vertices_in = mesh.vertex_count();
    const size_t nv = mesh.vertex_count();
    const double diag2 = diagonal2(mesh);
    // The input's components and Euler characteristic (the result must keep them) without
    // the full check (see below for an input that is not a closed manifold).
    Topology in;
    in.ok = true;
    {
        const auto [euler, comps] = dense_topology(mesh.indices, nv);
        in.euler = euler;
        in.components = comps;
    }
    // Every pass works on indices into mesh's own vertices (compacted once, at the end), so
    // a block's input is the same from call to call wherever nothing before it changed.
    TriMesh cur;
    cur.positions = mesh.positions;
    cur.indices = mesh.indices;
    if (opt.cache && opt.cache->passes.size() < size_t(std::max(opt.passes, 0))) opt.cache->passes.resize(size_t(opt.passes));
    for (int pass = 0; pass < opt.passes; ++pass) {
        const size_t nt = cur.triangle_count();
        const double fraction =
            opt.target_triangles > 0 ? std::min(1.0, double(opt.target_triangles) / double(std::max<size_t>(nt, 1))) : 0.0;
        if (opt.target_triangles > 0 && nt <= opt.target_triangles) break;
        const double shift = (pass % 2) * 0.5 * opt.block;
        std::vector<uint8_t> locked(cur.vertex_count(), 0), fresh_mark;
        std::vector<uint32_t> idx;
        ParallelPass blocks(cur, opt.block, shift, pass, opt);
        bool ok = false;
        // Rounds of locking the vertices of defects (kLockRounds), then rounds that put back
        // the blocks still holding a defect.
        constexpr int kLockRounds = 2, kRevertRounds = 2;
        for (int round = 0; round < kLockRounds + kRevertRounds; ++round) {
            if (round < kLockRounds) blocks.run(fraction, locked, round == 0 ? nullptr : &fresh_mark);
            else blocks.revert(fresh_mark);
            idx = blocks.indices();
            ++st.attempts;
            const Topology t = check_topology(cur.positions.data(), cur.vertex_count(), diag2, idx, true);
            if (t.ok && t.components == in.components && t.euler == in.euler) {
                ok = true;
                break;
            }
            fresh_mark.assign(cur.vertex_count(), 0);
            size_t fresh = 0;
            for (uint32_t v : t.bad) {
                fresh_mark[v] = 1;
                if (!locked[v]) locked[v] = 1, ++fresh;
            }
            st.locked += fresh;
            if (t.bad.empty()) break;  // a change of topology without a local defect: give the pass up
            if (fresh == 0 && round < kLockRounds) round = kLockRounds - 1;  // locking is done: revert
        }
        // An input that is itself not a closed manifold (its defects never pass the check) is
        // simplified without the check, as simplify() does; the full input check is only run
        // then, since it costs as much as a pass.
        if (!ok && !check_topology(cur.positions.data(), cur.vertex_count(), diag2, cur.indices, false).ok) ok = true;
        st.blocks_simplified += blocks.simplified();
        st.blocks_reused += blocks.reused();
        if (!ok) break;  // this pass could not keep the topology: keep the previous one's mesh
        // In vertex-cache order, as compact() leaves a mesh: the next pass's blocks list their
        // triangles (and so meshopt_simplify its vertices) in this order (the last pass's
        // result is ordered by compact itself).
        if (pass + 1 < opt.passes) {
            cur.indices.resize(idx.size());
            meshopt_optimizeVertexCache(cur.indices.data(), idx.data(), idx.size(), nv);
        } else {
            cur.indices.swap(idx);
        }
    }
    TriMesh out = cur.indices.size() == mesh.indices.size() && cur.indices == mesh.indices ? mesh : compact(mesh, cur.indices);
    st.fell_back = out.triangle_count() == mesh.triangle_count();
    st.triangles_out = out.triangle_count();
    st.vertices_out = out.vertex_count();
    st.ms = ms_since(t0);
    if (stats) *stats = st;
    return out;
}

uint64_t parallel_cell_key(int64_t i, int64_t j, int64_t k) {
    return (uint64_t(i + (1 << 20)) & 0x1fffff) << 42 | (uint64_t(j + (1 << 20)) & 0x1fffff) << 21 |
           (uint64_t(k + (1 << 20)) & 0x1fffff);
}

}  // namespace cambium::mesh

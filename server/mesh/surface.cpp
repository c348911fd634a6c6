// Surfaces with a stated error (see surface.hpp).
#include "mesh/surface.hpp"
#include "core/timing.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <unordered_map>

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include "mesh/distance.hpp"
#include "mesh/mesher.hpp"
#include "mesh/simplify.hpp"

namespace cambium::mesh {

namespace {
using Clock = std::chrono::steady_clock;

// The reference surface: the zero set of the trilinear interpolant of the fine samples
// (the uniform contour at that voxel is its mesh), with samples as contour() sees them.
class SampledField {
public:
    explicit SampledField(const compute::SparseField& f) : f_(f), inv_h_(1.0 / f.voxel) {
        rows_.reserve(f.eval_keys.size() + f.inside_origins.size());
        for (size_t i = 0; i < f.eval_keys.size(); ++i) rows_.emplace(f.eval_keys[i], int64_t(i));
        for (const auto& o : f.inside_origins) rows_.emplace(compute::brick_key(o[0] / B, o[1] / B, o[2] / B), kInside);
    }
    double voxel() const { return f_.voxel; }

    // Value at voxel (i, j, k).
    float at(int64_t i, int64_t j, int64_t k) const {
        const int64_t b[3] = {floordiv(i), floordiv(j), floordiv(k)};
        const auto it = rows_.find(compute::brick_key(int32_t(b[0]), int32_t(b[1]), int32_t(b[2])));
        if (it == rows_.end()) return f_.outside_value;
        if (it->second == kInside) return f_.inside_value;
        const float v = f_.values.data()[size_t(it->second) * B * B * B +
                                         size_t(((i - b[0] * B) * B + (j - b[1] * B)) * B + (k - b[2] * B))];
        return contoured_value(f_, v);
    }

    // Trilinear value and gradient (world units) at p; false far outside the grid.
    bool value_gradient(const double p[3], double& val, double g[3]) const {
        double u[3];
        int64_t c[3];
        for (int a = 0; a < 3; ++a) {
            const double x = p[a] * inv_h_;
            if (!(std::fabs(x) < 1e9)) return false;
            c[a] = int64_t(std::floor(x));
            u[a] = x - double(c[a]);
        }
        double v[8];
        const int64_t b[3] = {floordiv(c[0]), floordiv(c[1]), floordiv(c[2])};
        const int l[3] = {int(c[0] - b[0] * B), int(c[1] - b[1] * B), int(c[2] - b[2] * B)};
        const auto it = l[0] < B - 1 && l[1] < B - 1 && l[2] < B - 1
                            ? rows_.find(compute::brick_key(int32_t(b[0]), int32_t(b[1]), int32_t(b[2])))
                            : rows_.end();
        if (it != rows_.end() && it->second != kInside) {  // the whole cell in one evaluated brick
            const float* src = f_.values.data() + size_t(it->second) * B * B * B;
            for (int n = 0; n < 8; ++n)
                v[n] = contoured_value(f_, src[((l[0] + (n & 1)) * B + l[1] + ((n >> 1) & 1)) * B + l[2] + ((n >> 2) & 1)]);
        } else {
            for (int n = 0; n < 8; ++n) v[n] = at(c[0] + (n & 1), c[1] + ((n >> 1) & 1), c[2] + ((n >> 2) & 1));
        }
        auto lerp = [](double a, double b, double t) { return a + (b - a) * t; };
        const double x00 = lerp(v[0], v[1], u[0]), x10 = lerp(v[2], v[3], u[0]), x01 = lerp(v[4], v[5], u[0]),
                     x11 = lerp(v[6], v[7], u[0]);
        const double y0 = lerp(x00, x10, u[1]), y1 = lerp(x01, x11, u[1]);
        val = lerp(y0, y1, u[2]);
        const double dx00 = v[1] - v[0], dx10 = v[3] - v[2], dx01 = v[5] - v[4], dx11 = v[7] - v[6];
        g[0] = lerp(lerp(dx00, dx10, u[1]), lerp(dx01, dx11, u[1]), u[2]) * inv_h_;
        g[1] = lerp(x10 - x00, x11 - x01, u[2]) * inv_h_;
        g[2] = (y1 - y0) * inv_h_;
        return true;
    }

private:
    static constexpr int B = CM_BRICK;
    static constexpr int64_t kInside = -2;
    static int64_t floordiv(int64_t a) { return a >= 0 ? a / B : -((-a + B - 1) / B); }
    const compute::SparseField& f_;
    double inv_h_;
    std::unordered_map<uint64_t, int64_t> rows_;
};

// Newton's method on the reference from every start point (xyz triples).
struct NewtonPaths {
    std::vector<float> pos;    // where each point ended (its start where the path failed)
    std::vector<double> dist;  // |end - start| + the remaining |f| / |grad f|; +inf where it failed
};

NewtonPaths newton(const SampledField& sf, const std::vector<float>& start, int steps) {
    const size_t n = start.size() / 3;
    const double h = sf.voxel(), max_step = 0.5 * h, converged = 1e-4 * h;
    NewtonPaths r{start, std::vector<double>(n, std::numeric_limits<double>::infinity())};
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1024), [&](const tbb::blocked_range<size_t>& br) {
        for (size_t i = br.begin(); i != br.end(); ++i) {
            double p[3] = {start[3 * i], start[3 * i + 1], start[3 * i + 2]}, f = 0, g[3];
            for (int it = 0; it <= steps; ++it) {
                if (!sf.value_gradient(p, f, g)) break;
                const double g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
                if (!(g2 > 1e-20)) break;
                const double rest = std::fabs(f) / std::sqrt(g2);
                if (rest <= converged || it == steps) {
                    double d2 = 0;
                    for (int k = 0; k < 3; ++k) d2 += (p[k] - start[3 * i + k]) * (p[k] - start[3 * i + k]);
                    r.dist[i] = std::sqrt(d2) + rest;
                    for (int k = 0; k < 3; ++k) r.pos[3 * i + k] = float(p[k]);
                    break;
                }
                const double s = -f / g2 * std::min(1.0, max_step / rest);
                for (int k = 0; k < 3; ++k) p[k] += s * g[k];
            }
        }
    });
    return r;
}

}  // namespace

BudgetTooSmall::BudgetTooSmall(size_t req, size_t small)
    : std::runtime_error("no closed surface of at most " + std::to_string(req) + " triangles; the smallest made has " +
                         std::to_string(small)),
      requested(req), smallest(small) {}

SurfaceError surface_error(const TriMesh& mesh, const TriMesh& reference, const TriangleIndex& reference_index,
                           double cap, double above, std::vector<std::array<float, 4>>* far) {
    const auto t0 = Clock::now();
    SurfaceError e;
    const std::vector<float> samples = mesh_samples(mesh);
    e.mesh_samples = samples.size() / 3;
    e.to_surface = reference_index.max_distance(samples, above, far, cap);
    e.surface_samples = reference.vertex_count();
    if (mesh.triangle_count()) {
        e.from_surface = TriangleIndex(mesh, cap).max_distance(reference.positions, above, far);
    } else {
        e.from_surface = cap;
        if (far)
            for (size_t v = 0; v < reference.vertex_count(); ++v)
                far->push_back({reference.positions[3 * v], reference.positions[3 * v + 1], reference.positions[3 * v + 2], float(cap)});
    }
    e.ms = ms_since(t0);
    return e;
}

namespace {
std::array<double, 3> tri_normal(const float* P, const uint32_t* t) {
    double e1[3], e2[3];
    for (int k = 0; k < 3; ++k) {
        e1[k] = double(P[3 * size_t(t[1]) + k]) - P[3 * size_t(t[0]) + k];
        e2[k] = double(P[3 * size_t(t[2]) + k]) - P[3 * size_t(t[0]) + k];
    }
    return {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]};
}
}  // namespace

size_t project_to_surface(const compute::SparseField& fine, TriMesh& m) {
    const NewtonPaths np = newton(SampledField(fine), m.positions, kNewtonSteps);
    const size_t nv = m.vertex_count(), nt = m.triangle_count();
    // How far along its Newton path each vertex goes: all the way, or (where that folds or
    // flattens a triangle) half as far, again, down to staying put.
    std::vector<float> along(nv, 1.0f);
    for (size_t v = 0; v < nv; ++v)
        if (!std::isfinite(np.dist[v])) along[v] = 0.0f;
    std::vector<float> moved(m.positions.size());
    const float* old = m.positions.data();
    for (int round = 0; round < 24; ++round) {
        tbb::parallel_for(tbb::blocked_range<size_t>(0, nv, 8192), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t v = r.begin(); v != r.end(); ++v)
                for (int k = 0; k < 3; ++k)
                    moved[3 * v + k] = old[3 * v + k] + along[v] * (np.pos[3 * v + k] - old[3 * v + k]);
        });
        tbb::enumerable_thread_specific<std::vector<uint32_t>> bad_acc;
        tbb::parallel_for(tbb::blocked_range<size_t>(0, nt, 8192), [&](const tbb::blocked_range<size_t>& r) {
            auto& bad = bad_acc.local();
            for (size_t t = r.begin(); t != r.end(); ++t) {
                const uint32_t* tri = m.indices.data() + 3 * t;
                if (along[tri[0]] == 0 && along[tri[1]] == 0 && along[tri[2]] == 0) continue;
                const auto a = tri_normal(old, tri), b = tri_normal(moved.data(), tri);
                const double la = std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
                const double lb = std::sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]);
                const double dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
                if (!(dot > 0.0) || !(lb > 1e-3 * la)) bad.insert(bad.end(), tri, tri + 3);
            }
        });
        std::vector<uint8_t> hit(nv, 0);
        size_t any = 0;
        for (const auto& bad : bad_acc)
            for (uint32_t v : bad)
                if (along[v] > 0 && !hit[v]) hit[v] = 1, ++any;
        if (any == 0) break;
        for (size_t v = 0; v < nv; ++v)
            if (hit[v]) along[v] = along[v] > 0.2f && round < 16 ? 0.5f * along[v] : 0.0f;
    }
    size_t n_moved = 0;
    for (size_t v = 0; v < nv; ++v) n_moved += along[v] > 0;
    m.positions.swap(moved);
    return n_moved;
}

namespace {

// simplify_parallel until the measured deviation from `reference` (the source) is <= E: the
// first try with meshoptimizer's limit at first_limit E (0.35 E) everywhere; each later try tightens the
// limit only in the cells (of half a block) within four voxels of a sample farther than E,
// by 0.7 E / the farthest such sample there, and simplifies again only the blocks whose limit
// or input changed (the others are taken from the cache). Not met after kSimplifyTries:
// `met` false, `mesh` empty.
struct WithinResult {
    TriMesh mesh;
    SurfaceError error;
    bool met = false;
    int tries = 0;
    size_t blocks_simplified = 0, blocks_reused = 0;
    std::vector<size_t> blocks_per_try;
    double simplify_ms = 0, measure_ms = 0;
};

WithinResult simplify_to(const TriMesh& source, const TriMesh& reference, const TriangleIndex& index, double E,
                         double first_limit, double block, double voxel, double cap, const CancelCheck& cancelled) {
    WithinResult r;
    BlockCache cache;
    ParallelOptions po;
    po.block = block;
    po.error = first_limit * E;
    po.passes = 2;
    po.cache = &cache;
    const double cell = 0.5 * block, reach = 4 * voxel;
    for (int i = 0; i < kSimplifyTries && source.triangle_count() > 0; ++i) {
        throw_if_cancelled(cancelled);
        SimplifyStats ss;
        TriMesh m = simplify_parallel(source, po, &ss);
        r.simplify_ms += ss.ms;
        r.blocks_simplified += ss.blocks_simplified;
        r.blocks_reused += ss.blocks_reused;
        r.blocks_per_try.push_back(ss.blocks_simplified);
        ++r.tries;
        throw_if_cancelled(cancelled);
        std::vector<std::array<float, 4>> far;
        const SurfaceError e = surface_error(m, reference, index, cap, E, &far);
        r.measure_ms += e.ms;
        if (e.deviation() <= E) {
            r.mesh = std::move(m);
            r.error = e;
            r.met = true;
            return r;
        }
        std::unordered_map<uint64_t, double> worst;  // cell -> the farthest sample within reach
        for (const auto& f : far) {
            int64_t l[3], h[3];
            for (int k = 0; k < 3; ++k) {
                l[k] = int64_t(std::floor((double(f[k]) - reach) / cell));
                h[k] = int64_t(std::floor((double(f[k]) + reach) / cell));
            }
            for (int64_t a = l[0]; a <= h[0]; ++a)
                for (int64_t b = l[1]; b <= h[1]; ++b)
                    for (int64_t c = l[2]; c <= h[2]; ++c) {
                        double& w = worst[parallel_cell_key(a, b, c)];
                        w = std::max(w, double(f[3]));
                    }
        }
        for (const auto& [key, d] : worst) {
            const auto it = po.tighter.find(key);
            const double limit = it == po.tighter.end() ? po.error : it->second;
            po.tighter[key] = limit * 0.7 * E / d;
        }
    }
    return r;
}

struct Builder {
    const compute::Runtime& rt;
    const model::FieldProgram& prog;
    const compute::SparseField& fine;
    const SurfaceOptions& opt;
    SurfaceStats& st;

    // The uniform contour at the fine voxel: the mesh every answer is simplified from.
    TriMesh uniform() {
        MeshStats ms;
        TriMesh m = contour(fine, &ms);
        st.contour_ms += ms.grid_ms + ms.contour_ms;
        st.mesh_voxel = fine.voxel;
        throw_if_cancelled(opt.cancelled);
        return m;
    }

    TriMesh reference{};                          // the projected uniform contour
    std::unique_ptr<TriangleIndex> reference_index{};

    // The deviation is exact below the cap: twice the bound (at least a voxel), or for
    // budgets 64 voxels.
    double cap() const { return opt.max_triangles > 0 ? 64 * fine.voxel : std::max(2 * opt.max_error, fine.voxel); }

    // The reference's index, built once (counted as measurement).
    const TriangleIndex& index() {
        if (!reference_index) {
            const auto t0 = Clock::now();
            reference_index = std::make_unique<TriangleIndex>(reference, cap());
            st.measure_ms += ms_since(t0);
        }
        return *reference_index;
    }

    SurfaceError measure(const TriMesh& m) {
        throw_if_cancelled(opt.cancelled);
        index();
        SurfaceError e = surface_error(m, reference, *reference_index, cap());
        st.measure_ms += e.ms;
        return e;
    }

    TriMesh simplified(const TriMesh& m, double error, size_t target, SimplifyStats* ss) {
        throw_if_cancelled(opt.cancelled);
        SimplifyOptions so;
        so.target_triangles = target > 0 ? target : 1;
        so.target_error = error;
        so.error_absolute = true;
        so.check_deviation = false;  // the surface is measured against the field instead
        TriMesh out = simplify(m, so, ss);
        st.simplify_ms += ss->ms;
        return out;
    }

    void finish(TriMesh& m) {
        const auto t0 = Clock::now();
        field_normals(rt, prog, fine, m);
        if (opt.blended_texcoords && !prog.is_distance() && m.vertex_count() > 0)
            m.texcoords = compute::texcoords(rt, prog, fine, m.positions);
        st.normals_ms += ms_since(t0);
    }

    void record(const SurfaceError& e) {
        st.deviation = e.deviation();
        st.error_met = opt.max_triangles > 0 || e.deviation() <= opt.max_error;
        st.to_surface = e.to_surface;
        st.from_surface = e.from_surface;
    }

    TriMesh projected_uniform();
    TriMesh parallel(const TriMesh& m, double error, size_t target, int passes);
    TriMesh to_error();
    TriMesh to_budget();
};

TriMesh Builder::projected_uniform() {
    TriMesh m = uniform();
    const auto t0 = Clock::now();
    if (m.vertex_count() > 0) project_to_surface(fine, m);
    reference = m;
    st.project_ms += ms_since(t0);
    throw_if_cancelled(opt.cancelled);
    return m;
}

TriMesh Builder::parallel(const TriMesh& m, double error, size_t target, int passes) {
    throw_if_cancelled(opt.cancelled);
    ParallelOptions po;
    po.block = kBlockVoxels * fine.voxel;
    po.error = error;
    po.target_triangles = target;
    po.passes = passes;
    SimplifyStats ss;
    TriMesh out = simplify_parallel(m, po, &ss);
    st.simplify_ms += ss.ms;
    return out;
}

TriMesh Builder::to_error() {
    const double E = opt.max_error;
    const TriMesh base = projected_uniform();
    // meshoptimizer's error is a distance to the collapsed triangles' planes, which the
    // measured deviation exceeds (by ~1.2-1.5x on trees): start below the bound, then
    // tighten only where the measured deviation exceeds it.
    WithinResult w = simplify_to(base, base, index(), E, opt.first_limit, kBlockVoxels * fine.voxel, fine.voxel, cap(), opt.cancelled);
    st.simplify_ms += w.simplify_ms;
    st.measure_ms += w.measure_ms;
    st.tries = w.tries;
    st.blocks_simplified = w.blocks_simplified;
    st.blocks_reused = w.blocks_reused;
    st.blocks_per_try = w.blocks_per_try;
    if (w.met) {
        record(w.error);
        finish(w.mesh);
        return std::move(w.mesh);
    }
    TriMesh m = base;  // no simplification met the bound: the projected contour, measured
    record(measure(m));
    finish(m);
    return m;
}

TriMesh Builder::to_budget() {
    const size_t N = opt.max_triangles;
    TriMesh m = projected_uniform();
    if (m.triangle_count() > N) m = parallel(m, 0, N, 3);
    if (m.triangle_count() > N) {  // the blocks' rims held it above N: finish on the whole mesh
        SimplifyStats ss;
        m = simplified(m, 0, N, &ss);
        if (m.triangle_count() > N) throw BudgetTooSmall(N, m.triangle_count());
    }
    record(measure(m));
    finish(m);
    return m;
}

}  // namespace

TriMesh simplify_within(const TriMesh& source, double max_error, double block, double* deviation) {
    if (source.triangle_count() == 0) {
        if (deviation) *deviation = 0;
        return source;
    }
    const TriangleIndex index(source, 2 * max_error);
    bool met = false;
    TriMesh m = simplify_within(source, source, index, max_error, block, deviation, &met);
    return met ? m : source;
}

TriMesh simplify_within(const TriMesh& source, const TriMesh& reference, const TriangleIndex& reference_index,
                        double max_error, double block, double* deviation, bool* met) {
    const double cap = 2 * max_error;
    if (met) *met = false;
    if (deviation) *deviation = 0;
    if (source.triangle_count() == 0) return {};
    // "Four voxels" of simplify_to: the blocks are kBlockVoxels voxels.
    WithinResult w = simplify_to(source, reference, reference_index, max_error, 0.35, block, block / kBlockVoxels, cap,
                                 CancelCheck{});
    if (!w.met) return {};
    if (deviation) *deviation = w.error.deviation();
    if (met) *met = true;
    return std::move(w.mesh);
}

TriMesh make_surface(const compute::Runtime& rt, const model::FieldProgram& prog, const compute::SparseField& fine,
                     const SurfaceOptions& opt, SurfaceStats* stats) {
    SurfaceStats local;
    SurfaceStats& st = stats ? *stats : local;
    st = SurfaceStats{};
    if (opt.max_triangles == 0 && opt.max_error <= 0) {
        MeshStats ms;
        TriMesh m = extract(rt, prog, fine, &ms, opt.blended_texcoords);
        st.mesh_voxel = fine.voxel;
        st.contour_ms = ms.grid_ms + ms.contour_ms;
        st.normals_ms = ms.normals_ms;
        return m;
    }
    Builder b{rt, prog, fine, opt, st};
    return opt.max_triangles > 0 ? b.to_budget() : b.to_error();
}

}  // namespace cambium::mesh

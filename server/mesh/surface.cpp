// Surfaces with a stated error (see surface.hpp).
#include "mesh/surface.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <unordered_map>

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include "mesh/distance.hpp"
#include "mesh/mesher.hpp"
#include "mesh/simplify.hpp"

namespace cambium::mesh {

namespace {
using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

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
    std::vector<double> dist;  // |end - start| + the remaining |f| / |grad f|; +inf where it failed
};

NewtonPaths newton(const SampledField& sf, const std::vector<float>& start, int steps) {
    const size_t n = start.size() / 3;
    const double h = sf.voxel(), max_step = 0.5 * h, converged = 1e-4 * h;
    NewtonPaths r{std::vector<double>(n, std::numeric_limits<double>::infinity())};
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

std::vector<float> zero_set_samples(const compute::SparseField& f, int stride) {
    constexpr int B = CM_BRICK;
    const size_t nb = f.eval_origins.size();
    const double h = f.voxel;
    auto row_of = [&](int32_t bx, int32_t by, int32_t bz) -> int64_t {
        const uint64_t key = compute::brick_key(bx, by, bz);
        auto it = std::lower_bound(f.eval_keys.begin(), f.eval_keys.end(), key);
        return (it != f.eval_keys.end() && *it == key) ? int64_t(it - f.eval_keys.begin()) : -1;
    };
    auto on_line = [stride](int64_t g) { return ((g % stride) + stride) % stride == 0; };
    tbb::enumerable_thread_specific<std::vector<float>> acc;
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nb, 64), [&](const tbb::blocked_range<size_t>& r) {
        std::vector<float>& out = acc.local();
        for (size_t b = r.begin(); b != r.end(); ++b) {
            const compute::Coord& o = f.eval_origins[b];
            const float* v = f.values.data() + b * B * B * B;
            int64_t nbr[3];
            for (int a = 0; a < 3; ++a) {
                int32_t bi[3] = {o[0] / B, o[1] / B, o[2] / B};
                ++bi[a];
                nbr[a] = row_of(bi[0], bi[1], bi[2]);
            }
            auto value = [&](const float* brick, int x, int y, int z) {
                return contoured_value(f, brick[(x * B + y) * B + z]);
            };
            // Along axis a: the lines whose other two coordinates are multiples of stride.
            for (int a = 0; a < 3; ++a) {
                const int b1 = (a + 1) % 3, b2 = (a + 2) % 3;
                const float* next = nbr[a] >= 0 ? f.values.data() + size_t(nbr[a]) * B * B * B : nullptr;
                for (int p = 0; p < B; ++p) {
                    if (!on_line(o[b1] + p)) continue;
                    for (int q = 0; q < B; ++q) {
                        if (!on_line(o[b2] + q)) continue;
                        int l[3];
                        l[b1] = p;
                        l[b2] = q;
                        l[a] = 0;
                        float v0 = value(v, l[0], l[1], l[2]);
                        for (int t = 0; t < B; ++t) {
                            float v1;
                            if (t + 1 < B) {
                                ++l[a];
                                v1 = value(v, l[0], l[1], l[2]);
                            } else {
                                if (!next) break;  // no sign change crosses into an unevaluated brick
                                l[a] = 0;
                                v1 = value(next, l[0], l[1], l[2]);
                            }
                            if ((v0 < 0) != (v1 < 0)) {
                                const double s = double(v0) / (double(v0) - double(v1));
                                for (int k = 0; k < 3; ++k) {
                                    const double g = double(o[k]) + (k == a ? double(t) + s : double(k == b1 ? p : q));
                                    out.push_back(float(g * h));
                                }
                            }
                            v0 = v1;
                        }
                    }
                }
            }
        }
    });
    std::vector<float> all;
    for (const auto& part : acc) all.insert(all.end(), part.begin(), part.end());
    return all;
}

SurfaceError surface_error(const compute::SparseField& fine, const TriMesh& mesh, double cap) {
    const auto t0 = Clock::now();
    SurfaceError e;
    const SampledField sf(fine);
    const std::vector<float> samples = mesh_samples(mesh);
    e.mesh_samples = samples.size() / 3;
    const NewtonPaths np = newton(sf, samples, kNewtonSteps);
    for (double d : np.dist) {
        if (!std::isfinite(d)) ++e.unresolved;
        e.to_surface = std::max(e.to_surface, std::min(cap, std::isfinite(d) ? d : cap));
    }
    const std::vector<float> z = zero_set_samples(fine, 2);
    e.surface_samples = z.size() / 3;
    e.from_surface = mesh.triangle_count() ? TriangleIndex(mesh, cap).max_distance(z) : cap;
    e.ms = ms_since(t0);
    return e;
}

namespace {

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
        st.contour_triangles = m.triangle_count();
        throw_if_cancelled(opt.cancelled);
        return m;
    }

    SurfaceError measure(const TriMesh& m) {
        throw_if_cancelled(opt.cancelled);
        // The deviation is exact below the cap: twice the bound (at least a voxel), or for
        // budgets 64 voxels.
        const double cap = opt.max_triangles > 0 ? 64 * fine.voxel : std::max(2 * opt.max_error, fine.voxel);
        SurfaceError e = surface_error(fine, m, cap);
        st.measure_ms += e.ms;
        ++st.measurements;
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
        ++st.simplifications;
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

    TriMesh to_error();
    TriMesh to_budget();
};

TriMesh Builder::to_error() {
    const double E = opt.max_error;
    const TriMesh base = uniform();
    const SurfaceError base_err = measure(base);
    TriMesh best = base;
    SurfaceError best_err = base_err;
    double limit = E;  // meshoptimizer's error is a distance to planes: start at the bound itself
    for (int i = 0; i < kSimplifyTries && base_err.deviation() < E; ++i) {
        SimplifyStats ss;
        TriMesh m = simplified(base, limit, 0, &ss);
        if (m.triangle_count() >= base.triangle_count()) break;
        const SurfaceError e = measure(m);
        if (e.deviation() <= E) {
            best = std::move(m);
            best_err = e;
            st.simplify_error = limit;
            break;
        }
        // The part of the deviation the simplifier added, scaled back into what is left.
        limit *= 0.8 * (E - base_err.deviation()) / std::max(e.deviation() - base_err.deviation(), 1e-30);
        limit = std::min(limit, 0.8 * E);
    }
    record(best_err);
    finish(best);
    return best;
}

TriMesh Builder::to_budget() {
    const size_t N = opt.max_triangles;
    TriMesh m = uniform();
    if (m.triangle_count() > N) {
        SimplifyStats ss;
        m = simplified(m, 0, N, &ss);
        if (m.triangle_count() > N) throw BudgetTooSmall(N, m.triangle_count());
    }
    record(measure(m));
    finish(m);
    return m;
}

}  // namespace

TriMesh make_surface(const compute::Runtime& rt, const model::FieldProgram& prog, const compute::SparseField& fine,
                     const SurfaceOptions& opt, SurfaceStats* stats) {
    SurfaceStats local;
    SurfaceStats& st = stats ? *stats : local;
    st = SurfaceStats{};
    if (opt.max_triangles == 0 && opt.max_error <= 0) {
        MeshStats ms;
        TriMesh m = extract(rt, prog, fine, &ms, opt.blended_texcoords);
        st.mesh_voxel = fine.voxel;
        st.contour_triangles = m.triangle_count();
        st.contour_ms = ms.grid_ms + ms.contour_ms;
        st.normals_ms = ms.normals_ms;
        st.contours = 1;
        return m;
    }
    Builder b{rt, prog, fine, opt, st};
    return opt.max_triangles > 0 ? b.to_budget() : b.to_error();
}

}  // namespace cambium::mesh

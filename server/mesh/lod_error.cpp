#include "mesh/lod_error.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

namespace cambium::mesh {

namespace {
using V3 = std::array<double, 3>;
constexpr double kInf = std::numeric_limits<double>::infinity();
double length(const Internode& in) {
    return std::sqrt((in.end[0] - in.start[0]) * (in.end[0] - in.start[0]) +
                     (in.end[1] - in.start[1]) * (in.end[1] - in.start[1]) +
                     (in.end[2] - in.start[2]) * (in.end[2] - in.start[2]));
}
}  // namespace

// The internode's reach from its straight axis: a sample within it may be on its surface
// (2 r, a quarter of its length for a bend's sagitta, and the mesh's slack).
double SkeletonThickness::reach(const Internode& in) const {
    return 2 * std::max(in.base_radius, in.tip_radius) + 0.25 * length(in) + slack_;
}

SkeletonThickness::SkeletonThickness(const Skeleton& sk, double slack) : slack_(slack) {
    const auto& nodes = sk.internodes();
    if (nodes.empty()) return;
    axes_.reserve(nodes.size());
    for (const Internode& in : nodes) {
        Axis a;
        double len2 = 0;
        for (int k = 0; k < 3; ++k) {
            a.start[k] = in.start[k];
            a.d[k] = in.end[k] - in.start[k];
            len2 += a.d[k] * a.d[k];
        }
        a.inv_len2 = len2 > 0 ? 1 / len2 : 0;
        a.r0 = in.base_radius;
        a.dr = in.tip_radius - in.base_radius;
        a.reach = reach(in);
        axes_.push_back(a);
    }
    lo_ = {kInf, kInf, kInf};
    V3 hi{-kInf, -kInf, -kInf};
    double total = 0;
    for (const Internode& in : nodes) {
        const double r = reach(in);
        for (int k = 0; k < 3; ++k) {
            lo_[k] = std::min({lo_[k], in.start[k] - r, in.end[k] - r});
            hi[k] = std::max({hi[k], in.start[k] + r, in.end[k] + r});
        }
        total += length(in);
    }
    // Cells about an internode long (at least 1 cm), at most 2^21 of them.
    cell_ = std::max(total / double(nodes.size()), 0.01);
    for (;;) {
        for (int k = 0; k < 3; ++k) n_[k] = std::max<int64_t>(1, int64_t((hi[k] - lo_[k]) / cell_) + 1);
        if (n_[0] * n_[1] * n_[2] <= (int64_t(1) << 21)) break;
        cell_ *= 1.5;
    }
    const size_t cells = size_t(n_[0] * n_[1] * n_[2]);
    std::vector<std::pair<uint32_t, uint32_t>> pairs;  // (cell, internode)
    for (size_t i = 0; i < nodes.size(); ++i) {
        const Internode& in = nodes[i];
        const double r = reach(in);
        int64_t l[3], h[3];
        for (int k = 0; k < 3; ++k) {
            l[k] = std::clamp<int64_t>(int64_t((std::min(in.start[k], in.end[k]) - r - lo_[k]) / cell_), 0, n_[k] - 1);
            h[k] = std::clamp<int64_t>(int64_t((std::max(in.start[k], in.end[k]) + r - lo_[k]) / cell_), 0, n_[k] - 1);
        }
        for (int64_t c = l[2]; c <= h[2]; ++c)
            for (int64_t b = l[1]; b <= h[1]; ++b)
                for (int64_t a = l[0]; a <= h[0]; ++a)
                    pairs.push_back({uint32_t((c * n_[1] + b) * n_[0] + a), uint32_t(i)});
    }
    std::sort(pairs.begin(), pairs.end());
    begin_.assign(cells + 1, 0);
    items_.resize(pairs.size());
    for (size_t i = 0; i < pairs.size(); ++i) {
        ++begin_[pairs[i].first + 1];
        items_[i] = pairs[i].second;
    }
    for (size_t c = 0; c < cells; ++c) begin_[c + 1] += begin_[c];
}

double SkeletonThickness::at(const V3& p) const {
    if (begin_.empty()) return kInf;
    int64_t c[3];
    for (int k = 0; k < 3; ++k) {
        c[k] = int64_t(std::floor((p[k] - lo_[k]) / cell_));
        if (c[k] < 0 || c[k] >= n_[k]) return kInf;
    }
    const size_t cell = size_t((c[2] * n_[1] + c[1]) * n_[0] + c[0]);
    double best = kInf, diameter = kInf;
    for (uint32_t n = begin_[cell]; n < begin_[cell + 1]; ++n) {
        const Axis& in = axes_[items_[n]];
        const double v[3] = {p[0] - in.start[0], p[1] - in.start[1], p[2] - in.start[2]};
        const double t = std::clamp((v[0] * in.d[0] + v[1] * in.d[1] + v[2] * in.d[2]) * in.inv_len2, 0.0, 1.0);
        const double w[3] = {v[0] - t * in.d[0], v[1] - t * in.d[1], v[2] - t * in.d[2]};
        const double axis2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
        if (axis2 > in.reach * in.reach) continue;
        const double axis = std::sqrt(axis2);
        const double r = in.r0 + t * in.dr;
        const double surface = std::abs(axis - r);
        if (surface < best) best = surface, diameter = 2 * r;
    }
    return diameter;
}

namespace {

struct Acc {
    double bounded = 0;
    size_t unbounded = 0;
};

// The largest e over the points, exact, as TriangleIndex::max_distance computes its maximum:
// the largest e found so far is shared, a point whose bound (min(thickness, cap)) is no
// larger is not searched (its e cannot raise the maximum), and a search stops at the first
// triangle no farther than it. (The points stay in the mesh's order: sorted by bound, so
// that the search could end at the first bound below the maximum, they measured slower,
// their neighbours in memory no longer neighbours in space.)
double max_bounded(const std::vector<float>& pts, const std::vector<double>& bound, const std::vector<double>& thickness,
                   const TriangleIndex& other) {
    std::atomic<double> worst{0.0};
    tbb::parallel_for(tbb::blocked_range<size_t>(0, bound.size(), 2048), [&](const tbb::blocked_range<size_t>& r) {
        double best = worst.load(std::memory_order_relaxed);
        for (size_t i = r.begin(); i != r.end(); ++i) {
            if (bound[i] <= best) continue;
            const V3 p{pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]};
            const double e = std::min(other.distance(p, bound[i], best), thickness[i]);
            if (e > best) {
                best = e;
                double cur = worst.load(std::memory_order_relaxed);
                while (cur < best && !worst.compare_exchange_weak(cur, best, std::memory_order_relaxed)) {
                }
                best = std::max(best, cur);
            }
        }
    });
    return worst.load();
}

}  // namespace

LodSamples lod_samples(const TriMesh& mesh, const SkeletonThickness& thickness, double cap) {
    LodSamples s;
    s.cap = cap;
    const std::vector<float> pts = mesh_samples(mesh);
    const size_t n = pts.size() / 3;
    std::vector<double> w(n);
    s.unbounded = tbb::parallel_reduce(
        tbb::blocked_range<size_t>(0, n, 4096), size_t(0),
        [&](const tbb::blocked_range<size_t>& r, size_t u) {
            for (size_t i = r.begin(); i != r.end(); ++i) {
                w[i] = thickness.at({pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]});
                u += std::isinf(w[i]);
            }
            return u;
        },
        std::plus<size_t>());
    s.points = pts;
    s.thickness = std::move(w);
    s.bound.resize(n);
    for (size_t i = 0; i < n; ++i) s.bound[i] = std::min(s.thickness[i], cap);
    return s;
}

LodError lod_error(const TriMesh& level, const TriMesh& base, const TriangleIndex& base_index,
                   const SkeletonThickness& thickness, double cap) {
    const auto t0 = std::chrono::steady_clock::now();
    const LodSamples bs = lod_samples(base, thickness, cap);
    LodError e = lod_error(level, bs, base_index, thickness, cap);
    e.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return e;
}

LodError lod_error(const TriMesh& level, const LodSamples& bs, const TriangleIndex& base_index,
                   const SkeletonThickness& thickness, double cap) {
    const auto t0 = std::chrono::steady_clock::now();
    LodError e;
    const LodSamples ls = lod_samples(level, thickness, cap);
    e.samples = ls.bound.size() + bs.bound.size();
    const double to = max_bounded(ls.points, ls.bound, ls.thickness, base_index);
    double from = cap;
    if (level.triangle_count() > 0) {
        const TriangleIndex level_index(level, cap);
        from = max_bounded(bs.points, bs.bound, bs.thickness, level_index);
    }
    e.deviation = std::max(to, from);
    e.unbounded = ls.unbounded + (level.triangle_count() > 0 ? bs.unbounded : bs.bound.size());
    e.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return e;
}

}  // namespace cambium::mesh

#include "mesh/lod_error.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include <tbb/blocked_range.h>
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

SkeletonThickness::SkeletonThickness(const Skeleton& sk, double slack) : sk_(sk), slack_(slack) {
    const auto& nodes = sk.internodes();
    if (nodes.empty()) return;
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
    const auto& nodes = sk_.internodes();
    for (uint32_t a = begin_[cell]; a < begin_[cell + 1]; ++a) {
        const Internode& in = nodes[items_[a]];
        V3 d{in.end[0] - in.start[0], in.end[1] - in.start[1], in.end[2] - in.start[2]};
        const double len2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        double t = len2 > 0 ? ((p[0] - in.start[0]) * d[0] + (p[1] - in.start[1]) * d[1] + (p[2] - in.start[2]) * d[2]) / len2 : 0;
        t = std::clamp(t, 0.0, 1.0);
        const V3 q{in.start[0] + t * d[0], in.start[1] + t * d[1], in.start[2] + t * d[2]};
        const double axis = std::sqrt((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) + (p[2] - q[2]) * (p[2] - q[2]));
        const double r = in.base_radius + t * (in.tip_radius - in.base_radius);
        if (axis > reach(in)) continue;
        const double surface = std::abs(axis - r);
        if (surface < best) best = surface, diameter = 2 * r;
    }
    return diameter;
}

LodError lod_error(const TriMesh& level, const TriMesh& base, const TriangleIndex& base_index,
                   const SkeletonThickness& thickness, double cap) {
    const auto t0 = std::chrono::steady_clock::now();
    LodError e;
    // Each sample's bounded distance; `unbounded` counts those without an internode near.
    struct Acc {
        double bounded = 0;
        size_t unbounded = 0;
    };
    auto run = [&](const std::vector<float>& pts, const TriangleIndex& other) {
        const size_t n = pts.size() / 3;
        return tbb::parallel_reduce(
            tbb::blocked_range<size_t>(0, n, 1024), Acc{},
            [&](const tbb::blocked_range<size_t>& r, Acc a) {
                for (size_t i = r.begin(); i != r.end(); ++i) {
                    const V3 p{pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]};
                    const double w = thickness.at(p);
                    a.bounded = std::max(a.bounded, std::min(other.distance(p, std::min(w, cap)), w));
                    a.unbounded += std::isinf(w);
                }
                return a;
            },
            [](Acc a, Acc b) { return Acc{std::max(a.bounded, b.bounded), a.unbounded + b.unbounded}; });
    };
    const std::vector<float> ls = mesh_samples(level), bs = mesh_samples(base);
    e.samples = ls.size() / 3 + bs.size() / 3;
    const Acc to = run(ls, base_index);
    Acc from;
    if (level.triangle_count() > 0) {
        const TriangleIndex level_index(level, cap);
        from = run(bs, level_index);
    } else {
        from = {cap, bs.size() / 3};
    }
    e.deviation = std::max(to.bounded, from.bounded);
    e.unbounded = to.unbounded + from.unbounded;
    e.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return e;
}

}  // namespace cambium::mesh

#include "mesh/distance.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_sort.h>

namespace cambium::mesh {

namespace {
using V3 = std::array<double, 3>;
V3 vsub(const V3& a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
double vdot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
V3 vertex(const TriMesh& m, uint32_t v) {
    return {m.positions[3 * size_t(v)], m.positions[3 * size_t(v) + 1], m.positions[3 * size_t(v) + 2]};
}
}  // namespace

double point_triangle_distance(const V3& p, const V3& a, const V3& b, const V3& c) {
    const V3 ab = vsub(b, a), ac = vsub(c, a), ap = vsub(p, a);
    auto at = [&](double v, double w) {
        const V3 q{a[0] + v * ab[0] + w * ac[0], a[1] + v * ab[1] + w * ac[1], a[2] + v * ab[2] + w * ac[2]};
        const V3 d = vsub(p, q);
        return std::sqrt(vdot(d, d));
    };
    const double d1 = vdot(ab, ap), d2 = vdot(ac, ap);
    if (d1 <= 0 && d2 <= 0) return at(0, 0);
    const V3 bp = vsub(p, b);
    const double d3 = vdot(ab, bp), d4 = vdot(ac, bp);
    if (d3 >= 0 && d4 <= d3) return at(1, 0);
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) return at(d1 / (d1 - d3), 0);
    const V3 cp = vsub(p, c);
    const double d5 = vdot(ab, cp), d6 = vdot(ac, cp);
    if (d6 >= 0 && d5 <= d6) return at(0, 1);
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) return at(0, d2 / (d2 - d6));
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
        const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return at(1 - w, w);
    }
    const double denom = 1 / (va + vb + vc);
    return at(vb * denom, vc * denom);
}

uint64_t TriangleIndex::key(int64_t i, int64_t j, int64_t k) const {
    return (uint64_t(i & 0x1fffff) << 42) | (uint64_t(j & 0x1fffff) << 21) | uint64_t(k & 0x1fffff);
}

TriangleIndex::TriangleIndex(const TriMesh& mesh, double cap) : mesh_(mesh), cap_(cap), cell_(cap) {
    if (!(cap > 0)) throw std::invalid_argument("TriangleIndex: cap must be > 0");
    const size_t nt = mesh.triangle_count();
    if (nt == 0) return;
    const auto lo = mesh.lo();
    lo_ = {lo[0], lo[1], lo[2]};
    double edge = 0;
    for (size_t t = 0; t < nt; ++t) {
        const V3 d = vsub(vertex(mesh, mesh.indices[3 * t]), vertex(mesh, mesh.indices[3 * t + 1]));
        edge += std::sqrt(vdot(d, d));
    }
    cell_ = edge / double(nt);
    if (!(cell_ > 0)) cell_ = cap;
    // A mesh of very uneven triangles (a coarse level's trunk beside its twigs) would put its
    // large triangles in thousands of cells of its mean edge: the cell grows until the
    // triangle-cell pairs are at most 8 per triangle (distances are exact either way).
    for (int grow = 0; grow < 24; ++grow) {
        double pairs_needed = 0;
        for (size_t t = 0; t < nt && pairs_needed <= 8.0 * double(nt); ++t) {
            const V3 a = vertex(mesh, mesh.indices[3 * t]), b = vertex(mesh, mesh.indices[3 * t + 1]),
                     c = vertex(mesh, mesh.indices[3 * t + 2]);
            double cells = 1;
            for (int k = 0; k < 3; ++k)
                cells *= std::floor((std::max({a[k], b[k], c[k]}) - lo_[k]) / cell_) -
                         std::floor((std::min({a[k], b[k], c[k]}) - lo_[k]) / cell_) + 1;
            pairs_needed += cells;
        }
        if (pairs_needed <= 8.0 * double(nt)) break;
        cell_ *= 1.5;
    }
    std::vector<std::pair<uint64_t, uint32_t>> pairs;
    pairs.reserve(nt * 2);
    for (size_t t = 0; t < nt; ++t) {
        const V3 a = vertex(mesh, mesh.indices[3 * t]), b = vertex(mesh, mesh.indices[3 * t + 1]),
                 c = vertex(mesh, mesh.indices[3 * t + 2]);
        int64_t l[3], h[3];
        for (int k = 0; k < 3; ++k) {
            l[k] = int64_t(std::floor((std::min({a[k], b[k], c[k]}) - lo_[k]) / cell_));
            h[k] = int64_t(std::floor((std::max({a[k], b[k], c[k]}) - lo_[k]) / cell_));
        }
        for (int64_t i = l[0]; i <= h[0]; ++i)
            for (int64_t j = l[1]; j <= h[1]; ++j)
                for (int64_t k = l[2]; k <= h[2]; ++k) pairs.push_back({key(i, j, k), uint32_t(t)});
    }
    tbb::parallel_sort(pairs.begin(), pairs.end());
    tris_.resize(pairs.size());
    for (size_t i = 0; i < pairs.size(); ++i) {
        if (i == 0 || pairs[i].first != pairs[i - 1].first) {
            keys_.push_back(pairs[i].first);
            begin_.push_back(uint32_t(i));
        }
        tris_[i] = pairs[i].second;
    }
    begin_.push_back(uint32_t(pairs.size()));
}

double TriangleIndex::distance(const V3& p) const { return distance(p, cap_); }

double TriangleIndex::distance(const V3& p, double cap) const {
    double best = std::min(cap, cap_);
    if (keys_.empty() || !(best > 0)) return std::max(best, 0.0);
    int64_t c0[3];
    for (int k = 0; k < 3; ++k) c0[k] = int64_t(std::floor((p[k] - lo_[k]) / cell_));
    auto visit = [&](int64_t i, int64_t j, int64_t k) {
        double d2 = 0;  // from p to the cell's box: a cell no nearer than the best is skipped
        const int64_t c[3] = {i, j, k};
        for (int a = 0; a < 3; ++a) {
            const double lo = lo_[a] + double(c[a]) * cell_, hi = lo + cell_;
            const double g = p[a] < lo ? lo - p[a] : (p[a] > hi ? p[a] - hi : 0.0);
            d2 += g * g;
        }
        if (d2 >= best * best) return;
        const uint64_t kk = key(i, j, k);
        const auto it = std::lower_bound(keys_.begin(), keys_.end(), kk);
        if (it == keys_.end() || *it != kk) return;
        const size_t row = size_t(it - keys_.begin());
        for (uint32_t n = begin_[row]; n < begin_[row + 1]; ++n) {
            const uint32_t* t = mesh_.indices.data() + 3 * size_t(tris_[n]);
            best = std::min(best, point_triangle_distance(p, vertex(mesh_, t[0]), vertex(mesh_, t[1]), vertex(mesh_, t[2])));
        }
    };
    // Shells of cells around p's own: every point of shell r + 1 is at least r cells away.
    const int64_t rings = int64_t(std::ceil(best / cell_)) + 1;
    for (int64_t r = 0; r <= rings && double(r - 1) * cell_ < best; ++r)
        for (int64_t i = -r; i <= r; ++i)
            for (int64_t j = -r; j <= r; ++j) {
                const bool face = i == -r || i == r || j == -r || j == r;
                for (int64_t k = -r; k <= r; k += face ? 1 : 2 * std::max<int64_t>(r, 1))
                    visit(c0[0] + i, c0[1] + j, c0[2] + k);
            }
    return best;
}

double TriangleIndex::max_distance(const std::vector<float>& pts) const {
    const size_t n = pts.size() / 3;
    return tbb::parallel_reduce(
        tbb::blocked_range<size_t>(0, n, 2048), 0.0,
        [&](const tbb::blocked_range<size_t>& r, double worst) {
            for (size_t i = r.begin(); i != r.end() && worst < cap_; ++i)
                worst = std::max(worst, distance({pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]}));
            return worst;
        },
        [](double a, double b) { return std::max(a, b); });
}

std::vector<float> mesh_samples(const TriMesh& m) {
    std::vector<float> out(m.positions);
    out.reserve(m.positions.size() + m.indices.size());
    for (size_t t = 0; t < m.triangle_count(); ++t) {
        const uint32_t* i = m.indices.data() + 3 * t;
        for (int k = 0; k < 3; ++k)
            out.push_back((m.positions[3 * size_t(i[0]) + k] + m.positions[3 * size_t(i[1]) + k] +
                           m.positions[3 * size_t(i[2]) + k]) / 3.0f);
    }
    return out;
}

}  // namespace cambium::mesh

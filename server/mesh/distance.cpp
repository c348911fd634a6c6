#include "mesh/distance.hpp"

#include <algorithm>
#include <atomic>
#include <functional>
#include <cmath>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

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

TriangleIndex::TriangleIndex(const TriMesh& mesh, double cap) : mesh_(mesh), cap_(cap), cell_(cap) {
    if (!(cap > 0)) throw std::invalid_argument("TriangleIndex: cap must be > 0");
    const size_t nt = mesh.triangle_count();
    if (nt == 0) return;
    const auto lo = mesh.lo(), hi = mesh.hi();
    lo_ = {lo[0], lo[1], lo[2]};
    const tbb::blocked_range<size_t> all(0, nt, 16384);
    const double edge = tbb::parallel_reduce(
        all, 0.0,
        [&](const tbb::blocked_range<size_t>& r, double sum) {
            for (size_t t = r.begin(); t != r.end(); ++t) {
                const V3 d = vsub(vertex(mesh, mesh.indices[3 * t]), vertex(mesh, mesh.indices[3 * t + 1]));
                sum += std::sqrt(vdot(d, d));
            }
            return sum;
        },
        std::plus<double>());
    cell_ = edge / double(nt);
    if (!(cell_ > 0)) cell_ = cap;
    // The cells (lo, hi) a triangle's box overlaps, per axis.
    auto range = [&](size_t t, int64_t l[3], int64_t h[3]) {
        const V3 a = vertex(mesh, mesh.indices[3 * t]), b = vertex(mesh, mesh.indices[3 * t + 1]),
                 c = vertex(mesh, mesh.indices[3 * t + 2]);
        for (int k = 0; k < 3; ++k) {
            l[k] = int64_t(std::floor((std::min({a[k], b[k], c[k]}) - lo_[k]) / cell_));
            h[k] = int64_t(std::floor((std::max({a[k], b[k], c[k]}) - lo_[k]) / cell_));
        }
    };
    // A mesh of very uneven triangles (a coarse level's trunk beside its twigs) would put its
    // large triangles in thousands of cells of its mean edge: the cell grows until the
    // triangle-cell pairs are at most 8 per triangle, and until the grid's cells number
    // fewer than 2^32 (distances are exact either way).
    for (int grow = 0; grow < 64; ++grow) {
        double cells = 1;
        for (int k = 0; k < 3; ++k) {
            n_[k] = int64_t(std::floor((double(hi[k]) - lo_[k]) / cell_)) + 1;
            cells *= double(n_[k]);
        }
        const double pairs_needed = cells >= 4294967295.0 ? 1e300 : tbb::parallel_reduce(
            all, 0.0,
            [&](const tbb::blocked_range<size_t>& r, double sum) {
                for (size_t t = r.begin(); t != r.end(); ++t) {
                    int64_t l[3], h[3];
                    range(t, l, h);
                    sum += double(h[0] - l[0] + 1) * double(h[1] - l[1] + 1) * double(h[2] - l[2] + 1);
                }
                return sum;
            },
            std::plus<double>());
        if (pairs_needed <= 8.0 * double(nt)) break;
        cell_ *= 1.5;
    }
    for (int k = 0; k < 3; ++k) n_[k] = int64_t(std::floor((double(hi[k]) - lo_[k]) / cell_)) + 1;
    // (cell << 32 | triangle), counted, filled in parallel, sorted: the cells' CSR rows.
    std::vector<uint32_t> offset(nt + 1, 0);
    tbb::parallel_for(all, [&](const tbb::blocked_range<size_t>& r) {
        for (size_t t = r.begin(); t != r.end(); ++t) {
            int64_t l[3], h[3];
            range(t, l, h);
            offset[t + 1] = uint32_t((h[0] - l[0] + 1) * (h[1] - l[1] + 1) * (h[2] - l[2] + 1));
        }
    });
    for (size_t t = 0; t < nt; ++t) offset[t + 1] += offset[t];
    std::vector<uint64_t> pairs(offset[nt]);
    tbb::parallel_for(all, [&](const tbb::blocked_range<size_t>& r) {
        for (size_t t = r.begin(); t != r.end(); ++t) {
            int64_t l[3], h[3];
            range(t, l, h);
            uint64_t* out = pairs.data() + offset[t];
            for (int64_t i = l[0]; i <= h[0]; ++i)
                for (int64_t j = l[1]; j <= h[1]; ++j)
                    for (int64_t k = l[2]; k <= h[2]; ++k) *out++ = (uint64_t(key(i, j, k)) << 32) | uint64_t(t);
        }
    });
    // Stable LSD radix sort on the cell (the high half; within a cell the triangles stay in
    // order), 11 bits a pass over the bits the grid's cells need: 2-3 passes where a
    // comparison sort of the pairs took ~2x as long.
    {
        const uint64_t cells = uint64_t(n_[0] * n_[1] * n_[2]);
        int bits = 1;
        while (bits < 32 && (uint64_t(1) << bits) < cells) ++bits;
        std::vector<uint64_t> tmp(pairs.size());
        constexpr int kDigit = 11;
        for (int shift = 0; shift < bits; shift += kDigit) {
            std::vector<uint32_t> count((size_t(1) << kDigit) + 1, 0);
            const uint64_t mask = (uint64_t(1) << kDigit) - 1;
            for (const uint64_t v : pairs) ++count[((v >> (32 + shift)) & mask) + 1];
            for (size_t d = 1; d < count.size(); ++d) count[d] += count[d - 1];
            for (const uint64_t v : pairs) tmp[count[(v >> (32 + shift)) & mask]++] = v;
            pairs.swap(tmp);
        }
    }
    tris_.resize(pairs.size());
    for (size_t i = 0; i < pairs.size(); ++i) {
        const uint32_t c = uint32_t(pairs[i] >> 32);
        if (i == 0 || c != keys_.back()) {
            keys_.push_back(c);
            begin_.push_back(uint32_t(i));
        }
        tris_[i] = uint32_t(pairs[i]);
    }
    begin_.push_back(uint32_t(pairs.size()));
    // The cells' rows by key in an open-addressing table (linear probing, at most half
    // full): a query's cells are found without a binary search over the keys.
    size_t slots = 16;
    while (slots < 2 * keys_.size()) slots *= 2;
    slot_mask_ = slots - 1;
    slots_.assign(slots, kEmptySlot);
    for (size_t row = 0; row < keys_.size(); ++row) {
        size_t h = slot_of(keys_[row]);
        while (slots_[h] != kEmptySlot) h = (h + 1) & slot_mask_;
        slots_[h] = (uint64_t(keys_[row]) << 32) | uint64_t(row);
    }
}

double TriangleIndex::distance(const V3& p) const { return distance(p, cap_); }

double TriangleIndex::distance(const V3& p, double cap, double enough) const {
    double best = std::min(cap, cap_);
    if (keys_.empty() || !(best > 0)) return std::max(best, 0.0);
    int64_t c0[3];
    for (int k = 0; k < 3; ++k) c0[k] = int64_t(std::floor((p[k] - lo_[k]) / cell_));
    bool done = false;
    auto visit = [&](int64_t i, int64_t j, int64_t k) {
        if (done || i < 0 || j < 0 || k < 0 || i >= n_[0] || j >= n_[1] || k >= n_[2]) return;
        double d2 = 0;  // from p to the cell's box: a cell no nearer than the best is skipped
        const int64_t c[3] = {i, j, k};
        for (int a = 0; a < 3; ++a) {
            const double lo = lo_[a] + double(c[a]) * cell_, hi = lo + cell_;
            const double g = p[a] < lo ? lo - p[a] : (p[a] > hi ? p[a] - hi : 0.0);
            d2 += g * g;
        }
        if (d2 >= best * best) return;
        const uint32_t kk = key(i, j, k);
        size_t h = slot_of(kk);
        while (slots_[h] != kEmptySlot && uint32_t(slots_[h] >> 32) != kk) h = (h + 1) & slot_mask_;
        if (slots_[h] == kEmptySlot) return;
        const size_t row = size_t(uint32_t(slots_[h]));
        for (uint32_t n = begin_[row]; n < begin_[row + 1]; ++n) {
            const uint32_t* t = mesh_.indices.data() + 3 * size_t(tris_[n]);
            best = std::min(best, point_triangle_distance(p, vertex(mesh_, t[0]), vertex(mesh_, t[1]), vertex(mesh_, t[2])));
            if (best <= enough) {
                done = true;
                return;
            }
        }
    };
    // Shells of cells around p's own: every point of shell r + 1 is at least r cells away.
    const int64_t rings = int64_t(std::ceil(best / cell_)) + 1;
    for (int64_t r = 0; r <= rings && double(r - 1) * cell_ < best && !done; ++r)
        for (int64_t i = -r; i <= r; ++i)
            for (int64_t j = -r; j <= r; ++j) {
                const bool face = i == -r || i == r || j == -r || j == r;
                for (int64_t k = -r; k <= r; k += face ? 1 : 2 * std::max<int64_t>(r, 1))
                    visit(c0[0] + i, c0[1] + j, c0[2] + k);
            }
    return best;
}

double TriangleIndex::max_distance(const std::vector<float>& pts, double above, std::vector<std::array<float, 4>>* far,
                                   double cap) const {
    const size_t n = pts.size() / 3;
    const double cap_ = cap > 0 ? std::min(cap, this->cap_) : this->cap_;  // this call's cap
    // The largest distance so far, shared: a point's search stops at the first triangle no
    // farther than it (or than `above`, when the points beyond that are asked for), so only
    // the points that can raise the maximum (or that are far) are measured to the end.
    std::atomic<double> worst{0.0};
    tbb::enumerable_thread_specific<std::vector<std::array<float, 4>>> found;
    const double limit = far ? std::max(above, 0.0) : cap_;
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 2048), [&](const tbb::blocked_range<size_t>& r) {
        double w = worst.load(std::memory_order_relaxed);
        auto* mine = far ? &found.local() : nullptr;
        for (size_t i = r.begin(); i != r.end() && (far || w < cap_); ++i) {
            const double d = distance({pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]}, cap_, std::min(w, limit));
            if (mine && d > limit) mine->push_back({pts[3 * i], pts[3 * i + 1], pts[3 * i + 2], float(d)});
            if (d > w) {
                w = d;
                double cur = worst.load(std::memory_order_relaxed);
                while (cur < w && !worst.compare_exchange_weak(cur, w, std::memory_order_relaxed)) {
                }
                w = std::max(w, cur);
            } else {
                w = std::max(w, worst.load(std::memory_order_relaxed));
            }
        }
    });
    if (far)
        for (const auto& v : found) far->insert(far->end(), v.begin(), v.end());
    return worst.load();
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

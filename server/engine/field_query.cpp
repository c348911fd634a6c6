#include "engine/field_query.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <unordered_map>

#include "kernels/field.h"
#include "kernels/field_host_double.h"

namespace cambium {

// The kernels' field math with one double lane (kernels/field_host_double.h).
namespace fieldd = cambium::kern_double;

namespace {

// Uniform buckets of terms by the cells their box (model::term_box) overlaps. A point's
// cell lists every term that can matter there: a summed term contributes exactly 0
// elsewhere, a min-combined term is >= the bucketing band elsewhere.
class Buckets {
public:
    Buckets(const model::FieldProgram& prog, double band) {
        const size_t n = prog.size();
        if (n == 0) return;
        boxes_.resize(n);
        std::vector<double> diam;
        diam.reserve(n);
        for (size_t d = 0; d < 3; ++d) {
            lo_[d] = INFINITY;
            hi_[d] = -INFINITY;
        }
        for (size_t i = 0; i < n; ++i) {
            auto& [blo, bhi] = boxes_[i];
            model::term_box(prog, i, band, blo, bhi);
            double dm = 0;
            for (size_t d = 0; d < 3; ++d) {
                lo_[d] = std::min(lo_[d], blo[d]);
                hi_[d] = std::max(hi_[d], bhi[d]);
                dm = std::max(dm, bhi[d] - blo[d]);
            }
            diam.push_back(dm);
        }
        std::nth_element(diam.begin(), diam.begin() + diam.size() / 2, diam.end());
        double extent = 0;
        for (size_t d = 0; d < 3; ++d) extent = std::max(extent, hi_[d] - lo_[d]);
        cell_ = std::max(diam[diam.size() / 2], extent / double(kMaxCells));
        if (!(cell_ > 0)) cell_ = 1;
        // Grow the cells until the bucket lists stay within a fixed budget.
        for (;;) {
            double total = 0;
            for (const auto& b : boxes_) total += cells_of(b);
            if (total <= kMaxInsertions) break;
            cell_ *= 2;
        }
        for (size_t i = 0; i < n; ++i) {
            const auto& [blo, bhi] = boxes_[i];
            int64_t c0[3], c1[3];
            for (size_t d = 0; d < 3; ++d) {
                c0[d] = index(blo[d], d);
                c1[d] = index(bhi[d], d);
            }
            for (int64_t x = c0[0]; x <= c1[0]; ++x)
                for (int64_t y = c0[1]; y <= c1[1]; ++y)
                    for (int64_t z = c0[2]; z <= c1[2]; ++z) cells_[key(x, y, z)].push_back(uint32_t(i));
        }
    }

    // Term indices that may matter at p (nullptr: none).
    const std::vector<uint32_t>* at(const std::array<double, 3>& p) const {
        if (cells_.empty()) return nullptr;
        for (size_t d = 0; d < 3; ++d)
            if (!(p[d] >= lo_[d] && p[d] <= hi_[d])) return nullptr;
        auto it = cells_.find(key(index(p[0], 0), index(p[1], 1), index(p[2], 2)));
        return it == cells_.end() ? nullptr : &it->second;
    }

private:
    using Box = std::pair<model::Point, model::Point>;
    static constexpr int64_t kMaxCells = 1 << 20;       // per axis: 21-bit key fields
    static constexpr double kMaxInsertions = 1 << 24;  // total list entries

    int64_t index(double v, size_t d) const {
        const double c = std::floor((v - lo_[d]) / cell_);
        return int64_t(std::clamp(c, 0.0, double(kMaxCells)));
    }
    double cells_of(const Box& b) const {
        double c = 1;
        for (size_t d = 0; d < 3; ++d) c *= double(index(b.second[d], d) - index(b.first[d], d) + 1);
        return c;
    }
    static uint64_t key(int64_t x, int64_t y, int64_t z) {
        return (uint64_t(x) << 42) | (uint64_t(y) << 21) | uint64_t(z);
    }

    std::vector<Box> boxes_;
    std::array<double, 3> lo_{}, hi_{};
    double cell_ = 1;
    std::unordered_map<uint64_t, std::vector<uint32_t>> cells_;
};

double term_at(const model::FieldProgram& prog, size_t i, const std::array<double, 3>& p) {
    return fieldd::term_field_d(p[0], p[1], p[2], prog.prims.data() + size_t(prog.bounds[i].slot) * CM_PRIM_STRIDE);
}

struct Query {
    const model::FieldProgram& prog;
    const Buckets& buckets;
    double band;  // min-combined: bucket lists are exact below this value

    double at(const std::array<double, 3>& p) const {
        const std::vector<uint32_t>* list = buckets.at(p);
        if (!prog.is_distance()) {
            double f = 0;
            if (list)
                for (uint32_t i : *list) f += term_at(prog, i, p);
            return f;
        }
        double f = INFINITY;
        if (list)
            for (uint32_t i : *list) f = std::min(f, term_at(prog, i, p));
        if (f < band) return f;
        // Far from the tree: every term, cheapest lower bound first (O(terms)).
        std::vector<std::pair<double, uint32_t>> order;
        order.reserve(prog.size());
        for (size_t i = 0; i < prog.size(); ++i) {
            model::Point lo, hi;
            model::term_box(prog, i, 0.0, lo, hi);  // segments' box grown by rmax
            double d2 = 0;
            for (size_t d = 0; d < 3; ++d) {
                const double e = std::max({lo[d] - p[d], 0.0, p[d] - hi[d]});
                d2 += e * e;
            }
            order.emplace_back(std::sqrt(d2) - 2 * prog.bounds[i].rmax, uint32_t(i));
        }
        std::sort(order.begin(), order.end());
        for (const auto& [lb, i] : order) {
            if (lb > f) break;
            f = std::min(f, term_at(prog, i, p));
        }
        return f;
    }
};

}  // namespace

FieldSamples evaluate_points(const model::FieldProgram& prog, const std::vector<std::array<double, 3>>& points,
                             bool gradients) {
    FieldSamples out;
    const bool dist = prog.is_distance();
    out.iso = dist ? 0.0 : double(CM_ISO);
    out.values.resize(points.size());
    if (gradients) out.gradients.resize(points.size());
    out.inside.resize(points.size());
    // Length scale of the field: the smallest support radius (summed) or radius (distance).
    double scale_len = INFINITY;
    for (const auto& b : prog.bounds) scale_len = std::min(scale_len, dist ? b.rmin : b.support_radius);
    if (!std::isfinite(scale_len) || !(scale_len > 0)) scale_len = 1;
    // Distance fields: exact from the buckets within a band of a few radii of the tree.
    double rmax = 0;
    for (const auto& b : prog.bounds) rmax = std::max(rmax, b.rmax);
    const double band = dist ? std::max(4 * rmax, 1e-6) : 0.0;
    const Buckets buckets(prog, band);
    const Query q{prog, buckets, band};
    for (size_t k = 0; k < points.size(); ++k) {
        const auto& p = points[k];
        const double f = q.at(p);
        out.values[k] = f;
        out.inside[k] = dist ? f <= 0 : f >= out.iso;
        if (!gradients) continue;
        // Step of the central differences: small against the field's length scale,
        // large against double rounding of the coordinates.
        const double scale = 1 + std::max({std::fabs(p[0]), std::fabs(p[1]), std::fabs(p[2])});
        const double h = std::max(1e-5 * scale_len, 1e-10 * scale);
        for (size_t d = 0; d < 3; ++d) {
            std::array<double, 3> a = p, b = p;
            a[d] += h;
            b[d] -= h;
            out.gradients[k][d] = (q.at(a) - q.at(b)) / (2 * h);
        }
    }
    return out;
}

}  // namespace cambium

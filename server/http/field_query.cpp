#include "http/field_query.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <unordered_map>

#include "kernels/field.h"

namespace cambium::http {

// The field math of the kernels, instantiated with one double lane: the same source as
// the device and the float host reference, evaluated without float rounding of the point
// (the primitives themselves are the program's floats).
namespace fieldd {
static inline double cm_fmax(double a, double b) { return a > b ? a : b; }
static inline double cm_clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }
static inline double cm_sqrt(double x) { return std::sqrt(x); }
#define CM_V double
#define CM_FN(name) name##_d
#include "kernels/field_math.inc"
#undef CM_V
#undef CM_FN
}  // namespace fieldd

namespace {

// Uniform buckets of primitives by the cells their support box overlaps. A point's cell
// lists every primitive whose support can contain it (others contribute exactly 0).
class Buckets {
public:
    explicit Buckets(const model::FieldProgram& prog) {
        const size_t n = prog.size();
        if (n == 0) return;
        std::vector<double> diam;
        diam.reserve(n);
        for (size_t d = 0; d < 3; ++d) {
            lo_[d] = INFINITY;
            hi_[d] = -INFINITY;
        }
        for (const auto& b : prog.bounds) {
            diam.push_back(2 * b.support_radius);
            for (size_t d = 0; d < 3; ++d) {
                lo_[d] = std::min(lo_[d], std::min(b.a[d], b.b[d]) - b.support_radius);
                hi_[d] = std::max(hi_[d], std::max(b.a[d], b.b[d]) + b.support_radius);
            }
        }
        std::nth_element(diam.begin(), diam.begin() + diam.size() / 2, diam.end());
        double extent = 0;
        for (size_t d = 0; d < 3; ++d) extent = std::max(extent, hi_[d] - lo_[d]);
        cell_ = std::max(diam[diam.size() / 2], extent / double(kMaxCells));
        if (!(cell_ > 0)) cell_ = 1;
        // Grow the cells until the bucket lists stay within a fixed budget.
        for (;;) {
            double total = 0;
            for (const auto& b : prog.bounds) total += cells_of(b);
            if (total <= kMaxInsertions) break;
            cell_ *= 2;
        }
        for (size_t i = 0; i < n; ++i) {
            const auto& b = prog.bounds[i];
            int64_t c0[3], c1[3];
            for (size_t d = 0; d < 3; ++d) {
                c0[d] = index(std::min(b.a[d], b.b[d]) - b.support_radius, d);
                c1[d] = index(std::max(b.a[d], b.b[d]) + b.support_radius, d);
            }
            for (int64_t x = c0[0]; x <= c1[0]; ++x)
                for (int64_t y = c0[1]; y <= c1[1]; ++y)
                    for (int64_t z = c0[2]; z <= c1[2]; ++z) cells_[key(x, y, z)].push_back(uint32_t(i));
        }
    }

    // Primitive indices that may reach p (nullptr: none).
    const std::vector<uint32_t>* at(const std::array<double, 3>& p) const {
        if (cells_.empty()) return nullptr;
        for (size_t d = 0; d < 3; ++d)
            if (!(p[d] >= lo_[d] && p[d] <= hi_[d])) return nullptr;
        auto it = cells_.find(key(index(p[0], 0), index(p[1], 1), index(p[2], 2)));
        return it == cells_.end() ? nullptr : &it->second;
    }

private:
    static constexpr int64_t kMaxCells = 1 << 20;       // per axis: 21-bit key fields
    static constexpr double kMaxInsertions = 1 << 24;  // total list entries

    int64_t index(double v, size_t d) const {
        const double c = std::floor((v - lo_[d]) / cell_);
        return int64_t(std::clamp(c, 0.0, double(kMaxCells)));
    }
    double cells_of(const model::PrimBounds& b) const {
        double c = 1;
        for (size_t d = 0; d < 3; ++d)
            c *= double(index(std::max(b.a[d], b.b[d]) + b.support_radius, d) -
                        index(std::min(b.a[d], b.b[d]) - b.support_radius, d) + 1);
        return c;
    }
    static uint64_t key(int64_t x, int64_t y, int64_t z) {
        return (uint64_t(x) << 42) | (uint64_t(y) << 21) | uint64_t(z);
    }

    std::array<double, 3> lo_{}, hi_{};
    double cell_ = 1;
    std::unordered_map<uint64_t, std::vector<uint32_t>> cells_;
};

double field_at(const model::FieldProgram& prog, const Buckets& buckets, const std::array<double, 3>& p) {
    const std::vector<uint32_t>* list = buckets.at(p);
    if (!list) return 0;
    double f = 0;
    for (uint32_t i : *list) f += fieldd::cone_field_d(p[0], p[1], p[2], prog.prims.data() + size_t(i) * CM_PRIM_STRIDE);
    return f;
}

}  // namespace

FieldSamples evaluate_points(const model::FieldProgram& prog, const std::vector<std::array<double, 3>>& points) {
    FieldSamples out;
    out.iso = double(CM_ISO);
    out.values.resize(points.size());
    out.gradients.resize(points.size());
    out.inside.resize(points.size());
    const Buckets buckets(prog);
    // Step of the central differences: small against the smallest support radius (the
    // length scale of the field), large against double rounding of the coordinates.
    double min_support = INFINITY;
    for (const auto& b : prog.bounds) min_support = std::min(min_support, b.support_radius);
    if (!std::isfinite(min_support)) min_support = 1;
    for (size_t k = 0; k < points.size(); ++k) {
        const auto& p = points[k];
        const double f = field_at(prog, buckets, p);
        out.values[k] = f;
        out.inside[k] = f >= out.iso;
        const double scale = 1 + std::max({std::fabs(p[0]), std::fabs(p[1]), std::fabs(p[2])});
        const double h = std::max(1e-5 * min_support, 1e-10 * scale);
        for (size_t d = 0; d < 3; ++d) {
            std::array<double, 3> a = p, b = p;
            a[d] += h;
            b[d] -= h;
            out.gradients[k][d] = (field_at(prog, buckets, a) - field_at(prog, buckets, b)) / (2 * h);
        }
    }
    return out;
}

}  // namespace cambium::http

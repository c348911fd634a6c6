// Wind-ready data: see wind.hpp.
#include "core/splitmix.hpp"
#include "mesh/wind.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace cambium::mesh {

namespace {

constexpr double kReach = 3.0;  // weights fall to 0 at kReach radii outside the cone
constexpr int kMaxCells = 64;   // grid cells along the longest side
constexpr double kDominance = 1.25;  // a continuation this much thicker than its siblings continues its branch

float phase_of(int64_t id) { return float(double(splitmix64(uint64_t(id) ^ 0x57A1D5ull) >> 11) * 0x1.0p-53); }

double dot(const std::array<double, 3>& a, const std::array<double, 3>& b) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
std::array<double, 3> sub(const std::array<double, 3>& a, const std::array<double, 3>& b) {
    return {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
}

}  // namespace

WindField::WindField(const Skeleton& sk) {
    const std::vector<cambium::Internode>& in = sk.internodes();
    const size_t n = in.size();
    nodes_.resize(n);
    axes_.resize(n);
    std::vector<double> f1(n, 0), f2(n, 0), len(n, 0);  // flex at the start, in metres
    for (size_t i = 0; i < n; ++i) {
        axes_[i] = {in[i].start, in[i].end, in[i].base_radius, in[i].tip_radius};
        len[i] = in[i].length();
    }
    // The child continuing each internode's branch: the continuation most nearly aligned,
    // when it dominates (kDominance times thicker than every other child); where a stem
    // forks into co-dominant ones, every child starts a branch.
    std::vector<int64_t> main(n, -1);
    for (size_t p = 0; p < n; ++p) {
        const std::array<double, 3> dp = sub(in[p].end, in[p].start);
        double best = -std::numeric_limits<double>::infinity();
        for (uint32_t c : in[p].children) {
            if (!in[c].continuation) continue;
            const std::array<double, 3> dc = sub(in[c].end, in[c].start);
            const double cosine = dot(dp, dc) / std::max(1e-300, std::sqrt(dot(dp, dp) * dot(dc, dc)));
            if (cosine > best) best = cosine, main[p] = c;
        }
        if (main[p] < 0) continue;
        for (uint32_t c : in[p].children)
            if (int64_t(c) != main[p] && in[size_t(main[p])].base_radius < kDominance * in[c].base_radius) main[p] = -1;
    }
    double m1 = 0, m2 = 0;
    for (uint32_t c : sk.breadth_first()) {
        Internode& w = nodes_[c];
        const int32_t p = in[c].parent;
        if (p < 0) {
            w.level = 0;
            w.phase1 = w.phase2 = phase_of(in[c].id);
        } else {
            const Internode& pw = nodes_[size_t(p)];
            const double along = in[c].parent_t * len[size_t(p)];  // where it leaves the parent
            const double a1 = f1[size_t(p)] + (pw.level >= 1 ? along : 0);
            const double a2 = f2[size_t(p)] + (pw.level >= 2 ? along : 0);
            w.level = main[size_t(p)] == int64_t(c) ? pw.level : pw.level + 1;
            w.phase1 = w.level == 1 && w.level != pw.level ? phase_of(in[c].id) : pw.phase1;
            w.phase2 = w.level == 2 && w.level != pw.level ? phase_of(in[c].id) : pw.phase2;
            f1[c] = w.level >= 1 ? (pw.level >= 1 ? a1 : 0) : 0;
            f2[c] = w.level >= 2 ? (pw.level >= 2 ? a2 : 0) : 0;
        }
        m1 = std::max(m1, f1[c] + (w.level >= 1 ? len[c] : 0));
        m2 = std::max(m2, f2[c] + (w.level >= 2 ? len[c] : 0));
    }
    if (!(m1 > 0)) m1 = 1;
    if (!(m2 > 0)) m2 = 1;
    for (size_t i = 0; i < n; ++i) {
        Internode& w = nodes_[i];
        w.flex1_start = float(f1[i] / m1);
        w.flex1_end = float((f1[i] + (w.level >= 1 ? len[i] : 0)) / m1);
        w.flex2_start = float(f2[i] / m2);
        w.flex2_end = float((f2[i] + (w.level >= 2 ? len[i] : 0)) / m2);
    }

    // The grid: each internode listed in the cells its reach (kReach radii outside its
    // cone) touches.
    std::array<double, 3> lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
    std::vector<std::array<double, 6>> box(n);
    for (size_t i = 0; i < n; ++i) {
        const double r = (1 + kReach) * std::max(axes_[i].ra, axes_[i].rb);
        for (int k = 0; k < 3; ++k) {
            box[i][size_t(k)] = std::min(axes_[i].a[size_t(k)], axes_[i].b[size_t(k)]) - r;
            box[i][size_t(k) + 3] = std::max(axes_[i].a[size_t(k)], axes_[i].b[size_t(k)]) + r;
            lo[size_t(k)] = std::min(lo[size_t(k)], box[i][size_t(k)]);
            hi[size_t(k)] = std::max(hi[size_t(k)], box[i][size_t(k) + 3]);
        }
    }
    if (n == 0) lo = hi = {0, 0, 0};
    const double extent = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1e-6});
    cell_ = extent / kMaxCells;
    origin_ = lo;
    for (int k = 0; k < 3; ++k) dims_[size_t(k)] = std::max(1, int(std::ceil((hi[size_t(k)] - lo[size_t(k)]) / cell_)));
    const size_t cells = size_t(dims_[0]) * size_t(dims_[1]) * size_t(dims_[2]);
    auto range = [&](size_t i, int k, int& c0, int& c1) {
        c0 = std::clamp(int(std::floor((box[i][size_t(k)] - origin_[size_t(k)]) / cell_)), 0, dims_[size_t(k)] - 1);
        c1 = std::clamp(int(std::floor((box[i][size_t(k) + 3] - origin_[size_t(k)]) / cell_)), 0, dims_[size_t(k)] - 1);
    };
    std::vector<uint32_t> count(cells + 1, 0);
    for (int pass = 0; pass < 2; ++pass) {
        for (size_t i = 0; i < n; ++i) {
            int x0, x1, y0, y1, z0, z1;
            range(i, 0, x0, x1), range(i, 1, y0, y1), range(i, 2, z0, z1);
            for (int z = z0; z <= z1; ++z)
                for (int y = y0; y <= y1; ++y)
                    for (int x = x0; x <= x1; ++x) {
                        const size_t c = (size_t(z) * size_t(dims_[1]) + size_t(y)) * size_t(dims_[0]) + size_t(x);
                        if (pass == 0) ++count[c + 1];
                        else list_[count[c]++] = uint32_t(i);
                    }
        }
        if (pass == 0) {
            for (size_t c = 0; c < cells; ++c) count[c + 1] += count[c];
            begin_ = count;
            list_.resize(count[cells]);
        }
    }
}

std::array<float, 4> WindField::at(const std::array<float, 3>& pf) const {
    const std::array<double, 3> p{pf[0], pf[1], pf[2]};
    double sw = 0, acc[4] = {0, 0, 0, 0};
    double nearest = std::numeric_limits<double>::infinity();
    size_t near_i = 0;
    double near_t = 0;
    auto visit = [&](size_t i) {
        const Axis& ax = axes_[i];
        const std::array<double, 3> ab = sub(ax.b, ax.a), ap = sub(p, ax.a);
        const double l2 = dot(ab, ab);
        const double t = l2 > 0 ? std::clamp(dot(ap, ab) / l2, 0.0, 1.0) : 0.0;
        const std::array<double, 3> q{ax.a[0] + t * ab[0], ax.a[1] + t * ab[1], ax.a[2] + t * ab[2]};
        const std::array<double, 3> pq = sub(p, q);
        const double r = ax.ra + t * (ax.rb - ax.ra);
        const double d = std::sqrt(dot(pq, pq)) - r;
        if (d < nearest) nearest = d, near_i = i, near_t = t;
        const double reach = kReach * std::max(r, 1e-9);
        if (d >= reach) return;
        const double w = d <= 0 ? 1.0 : (1 - d / reach) * (1 - d / reach);
        const Internode& v = nodes_[i];
        acc[0] += w * (v.flex1_start + t * (v.flex1_end - v.flex1_start));
        acc[1] += w * v.phase1;
        acc[2] += w * (v.flex2_start + t * (v.flex2_end - v.flex2_start));
        acc[3] += w * v.phase2;
        sw += w;
    };
    int c[3];
    bool inside = !nodes_.empty();
    for (int k = 0; k < 3; ++k) {
        c[k] = int(std::floor((p[size_t(k)] - origin_[size_t(k)]) / cell_));
        inside = inside && c[k] >= 0 && c[k] < dims_[size_t(k)];
    }
    if (inside) {
        const size_t cell = (size_t(c[2]) * size_t(dims_[1]) + size_t(c[1])) * size_t(dims_[0]) + size_t(c[0]);
        for (uint32_t k = begin_[cell]; k < begin_[cell + 1]; ++k) visit(list_[k]);
    }
    if (sw == 0) {  // outside the grid or past every listed internode's reach: all of them
        nearest = std::numeric_limits<double>::infinity();
        for (size_t i = 0; i < nodes_.size(); ++i) visit(i);
    }
    if (sw == 0) {  // no internode reaches p: the nearest one's values
        if (nodes_.empty()) return {0, 0, 0, 0};
        const Internode& v = nodes_[near_i];
        return {float(v.flex1_start + near_t * (v.flex1_end - v.flex1_start)), v.phase1,
                float(v.flex2_start + near_t * (v.flex2_end - v.flex2_start)), v.phase2};
    }
    std::array<float, 4> out{};
    for (int k = 0; k < 4; ++k) out[size_t(k)] = float(std::clamp(acc[k] / sw, 0.0, 1.0));
    return out;
}

std::array<uint8_t, 4> WindField::bytes_at(const std::array<float, 3>& p) const {
    const std::array<float, 4> v = at(p);
    std::array<uint8_t, 4> b{};
    for (int k = 0; k < 4; ++k) b[size_t(k)] = uint8_t(std::lround(std::clamp(v[size_t(k)], 0.0f, 1.0f) * 255.0f));
    return b;
}

void WindField::apply(TriMesh& mesh) const {
    const size_t nv = mesh.vertex_count();
    mesh.wind.resize(4 * nv);
    for (size_t v = 0; v < nv; ++v) {
        const std::array<uint8_t, 4> b =
            bytes_at({mesh.positions[3 * v], mesh.positions[3 * v + 1], mesh.positions[3 * v + 2]});
        std::copy(b.begin(), b.end(), mesh.wind.begin() + long(4 * v));
    }
}

}  // namespace cambium::mesh

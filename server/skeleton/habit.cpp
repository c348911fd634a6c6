// Habit figures of a skeleton (see habit.hpp for the definitions).
#include "skeleton/habit.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <vector>

namespace cambium::habit {
namespace {

using Vec = std::array<double, 3>;
constexpr double kDeg = 180.0 / 3.14159265358979323846;

Vec dir(const Internode& n) {
    const Vec d{n.end[0] - n.start[0], n.end[1] - n.start[1], n.end[2] - n.start[2]};
    const double len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    if (!(len > 0)) return {0, 0, 1};
    return {d[0] / len, d[1] / len, d[2] / len};
}

double angle_deg(const Vec& a, const Vec& b) {
    const double c = std::clamp(a[0] * b[0] + a[1] * b[1] + a[2] * b[2], -1.0, 1.0);
    return std::acos(c) * kDeg;
}

double elevation_deg(const Internode& n) { return std::asin(std::clamp(dir(n)[2], -1.0, 1.0)) * kDeg; }

double median(std::vector<double> v) {
    if (v.empty()) return 0;
    const size_t m = v.size() / 2;
    std::nth_element(v.begin(), v.begin() + long(m), v.end());
    const double hi = v[m];
    if (v.size() % 2) return hi;
    return 0.5 * (hi + *std::max_element(v.begin(), v.begin() + long(m)));
}

// The child of `i` that carries the axis on: the thickest, then a continuation, then the
// lowest index; -1 without children.
long thickest_child(const std::vector<Internode>& nodes, uint32_t i) {
    long best = -1;
    for (uint32_t c : nodes[i].children) {
        if (best < 0) {
            best = c;
            continue;
        }
        const Internode &a = nodes[c], &b = nodes[size_t(best)];
        if (a.base_radius > b.base_radius || (a.base_radius == b.base_radius && a.continuation && !b.continuation))
            best = c;
    }
    return best;
}

std::vector<uint32_t> axis_from(const std::vector<Internode>& nodes, uint32_t first) {
    std::vector<uint32_t> axis{first};
    for (long c = thickest_child(nodes, first); c >= 0; c = thickest_child(nodes, uint32_t(c)))
        axis.push_back(uint32_t(c));
    return axis;
}

// The trunk's diameter at height z (above the lowest point z0): linear in each internode
// between its base and tip radius; the last trunk internode's tip above the trunk's top.
double trunk_diameter_at(const std::vector<Internode>& nodes, const std::vector<uint32_t>& trunk, double z) {
    for (uint32_t i : trunk) {
        const Internode& n = nodes[i];
        const double za = n.start[2], zb = n.end[2];
        if (z >= std::min(za, zb) && z <= std::max(za, zb)) {
            const double t = zb != za ? (z - za) / (zb - za) : 0.0;
            return 2 * (n.base_radius + t * (n.tip_radius - n.base_radius));
        }
    }
    const Internode& first = nodes[trunk.front()];
    if (z < first.start[2]) return 2 * first.base_radius;
    return 2 * nodes[trunk.back()].tip_radius;
}

struct Point {
    double x, y, z;
};

std::vector<Point> points_of(const std::vector<Internode>& nodes) {
    std::vector<Point> pts;
    pts.reserve(nodes.size() * 3);
    for (const Internode& n : nodes) {
        pts.push_back({n.start[0], n.start[1], n.start[2]});
        pts.push_back({0.5 * (n.start[0] + n.end[0]), 0.5 * (n.start[1] + n.end[1]), 0.5 * (n.start[2] + n.end[2])});
        pts.push_back({n.end[0], n.end[1], n.end[2]});
    }
    return pts;
}

double mean_extent(const std::vector<Point>& pts) {
    if (pts.empty()) return 0;
    const double inf = std::numeric_limits<double>::infinity();
    double x0 = inf, x1 = -inf, y0 = inf, y1 = -inf;
    for (const Point& p : pts) {
        x0 = std::min(x0, p.x), x1 = std::max(x1, p.x);
        y0 = std::min(y0, p.y), y1 = std::max(y1, p.y);
    }
    return 0.5 * ((x1 - x0) + (y1 - y0));
}

// The centroid of the width profile between z = lo and z = hi, over (hi - lo).
double crown_centroid(const std::vector<Point>& pts, double lo, double hi) {
    constexpr int kSlices = 10;
    if (!(hi > lo)) return 0;
    std::array<std::vector<Point>, kSlices> slice;
    for (const Point& p : pts) {
        if (p.z < lo || p.z > hi) continue;
        const int k = std::min(kSlices - 1, int((p.z - lo) / (hi - lo) * kSlices));
        slice[size_t(k)].push_back(p);
    }
    double area = 0, moment = 0;
    for (int k = 0; k < kSlices; ++k) {
        const double w = mean_extent(slice[size_t(k)]);
        area += w;
        moment += w * (k + 0.5) / kSlices;
    }
    return area > 0 ? moment / area : 0;
}

}  // namespace

Habit measure(const Skeleton& skeleton) {
    const std::vector<Internode>& nodes = skeleton.internodes();
    Habit h;
    if (nodes.empty()) return h;
    const std::vector<Point> pts = points_of(nodes);
    double z0 = std::numeric_limits<double>::infinity(), z1 = -z0;
    for (const Point& p : pts) z0 = std::min(z0, p.z), z1 = std::max(z1, p.z);
    h.height = z1 - z0;
    h.crown_width = mean_extent(pts);
    h.width_to_height = h.height > 0 ? h.crown_width / h.height : 0;

    const std::vector<uint32_t> trunk = axis_from(nodes, skeleton.root());
    h.trunk_internodes = trunk.size();
    h.base_diameter = 2 * nodes[trunk.front()].base_radius;
    std::vector<double> lengths;
    for (uint32_t i : trunk) lengths.push_back(nodes[i].length());
    h.internode_length = median(lengths);
    const double d10 = trunk_diameter_at(nodes, trunk, z0 + 0.1 * h.height);
    h.trunk_taper = d10 > 0 ? trunk_diameter_at(nodes, trunk, z0 + 0.5 * h.height) / d10 : 0;

    std::vector<double> twigs;
    for (const Internode& n : nodes)
        if (n.children.empty()) twigs.push_back(2 * n.tip_radius);
    h.twig_diameter = median(twigs);

    // Laterals, node by node along the trunk.
    double angles = 0, lowest = std::numeric_limits<double>::infinity();
    size_t bearing = 0, whorled = 0, droop_n = 0;
    double droop = 0, tip_elev = 0, along = 0, last_whorl = -1;
    std::vector<double> spacings;
    for (size_t k = 0; k < trunk.size(); ++k) {
        const Internode& t = nodes[trunk[k]];
        along += t.length();
        const long next = k + 1 < trunk.size() ? long(trunk[k + 1]) : -1;
        size_t here = 0;
        for (uint32_t c : t.children) {
            if (long(c) == next) continue;
            const Internode& lat = nodes[c];
            ++here;
            angles += angle_deg(dir(lat), dir(t));
            lowest = std::min(lowest, lat.start[2]);
            const std::vector<uint32_t> axis = axis_from(nodes, c);
            if (axis.size() >= 3) {
                const double tip = elevation_deg(nodes[axis.back()]);
                droop += elevation_deg(lat) - tip;
                tip_elev += tip;
                ++droop_n;
            }
        }
        if (here == 0) continue;
        h.laterals += here;
        ++bearing;
        if (here >= 2) {
            whorled += here;
            if (last_whorl >= 0) spacings.push_back(along - last_whorl);
            last_whorl = along;
        }
    }
    if (h.laterals > 0) {
        h.branch_angle = angles / double(h.laterals);
        h.crown_base = h.height > 0 ? (lowest - z0) / h.height : 0;
        h.whorl_size = double(h.laterals) / double(bearing);
        h.in_whorls = double(whorled) / double(h.laterals);
    } else {
        h.crown_base = 1;
    }
    h.whorl_spacing = median(spacings);
    if (droop_n > 0) {
        h.lateral_droop = droop / double(droop_n);
        h.lateral_tip_elevation = tip_elev / double(droop_n);
    }
    h.crown_centroid = crown_centroid(pts, z0 + h.crown_base * h.height, z1);
    return h;
}

double figure(const Habit& h, species::Figure f) {
    switch (f) {
        case species::Figure::width_to_height: return h.width_to_height;
        case species::Figure::crown_centroid: return h.crown_centroid;
        case species::Figure::branch_angle: return h.branch_angle;
        case species::Figure::internode_length: return h.internode_length;
        case species::Figure::trunk_taper: return h.trunk_taper;
        case species::Figure::twig_diameter: return h.twig_diameter;
        case species::Figure::whorl_size: return h.whorl_size;
        case species::Figure::lateral_droop: return h.lateral_droop;
    }
    return 0;  // unreachable: every enumerator is listed
}

}  // namespace cambium::habit

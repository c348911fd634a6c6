// Foliage: request parameters, the leaf plan of a skeleton (which internodes, how many
// nodes, where), and the placement of every leaf. See foliage.hpp for the contract and
// docs/foliage.md for the model.
#include "foliage/foliage.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <stdexcept>

#include "core/problem.hpp"
#include "core/utf8.hpp"
#include "foliage/internal.hpp"
#include "spec/spec.hpp"

namespace cambium::foliage {

namespace {

using nlohmann::json;
using V3 = detail::V3;
using detail::add;
using detail::cross;
using detail::dot;
using detail::len;
using detail::mul;
using detail::normalize;
using detail::sub;

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180;

// ---- deterministic jitter --------------------------------------------------------------

// A stream of uniform numbers in [0, 1) for one leaf (or node): draws are splitmix64 of
// (key, counter), so a leaf's numbers do not depend on how many others came before it.
struct Draws {
    uint64_t key;
    uint64_t n = 0;
    double next() { return double(detail::mix64(key + 0x9E3779B97F4A7C15ull * ++n) >> 11) * 0x1.0p-53; }
    double signed_unit() { return 2 * next() - 1; }  // [-1, 1)
};

uint64_t node_key(uint64_t seed_key, int64_t internode_id, uint64_t node) {
    return detail::mix64(seed_key ^ detail::mix64(uint64_t(internode_id) * 0xD1B54A32D192ED03ull + node));
}

// ---- the plan: which internodes, their leafy part, their node counts -------------------

struct Interval {
    double a, b;  // arc length along the internode
};

struct Twig {
    uint32_t index;
    uint32_t nodes;       // nodes of per_node leaves on it
    double leafy;         // leafy arc length
    uint32_t first_part;  // its leafy intervals: parts[first_part, first_part + part_count)
    uint32_t part_count;
};

double radius_at(const Internode& n, double t) { return n.base_radius + (n.tip_radius - n.base_radius) * t; }

V3 dir(const Internode& n) { return normalize(sub(n.end, n.start)); }

// Distance along a ray `a` (unit, from a junction) beyond which a tube of radius r around
// it is clear of a tube of radius rn around the neighbour ray `e` (unit) from the same
// point. In the plane of a and e, with c = a.e and s = |a x e|, the tube's point at
// distance x on the side facing e is inside the neighbour while x s - r c < rn (acute
// angle, c > 0); at an obtuse angle while x s + r |c| < rn and it still projects onto e
// (x <= r s / |c|), or while it lies in the ball of radius rn around the junction.
double clearance(const V3& a, double r, const V3& e, double rn) {
    const double c = dot(a, e);
    const double s = std::sqrt(std::max(0.0, 1 - c * c));
    if (c > 0) return (rn + r * c) / std::max(s, 1e-3);
    const double ball = std::sqrt(std::max(0.0, rn * rn - r * r));
    if (s < 1e-9) return ball;  // straight behind
    const double side = std::min(r * s / std::max(-c, 1e-9), (rn + r * c) / s);
    return std::max(ball, side);
}

constexpr double kMargin = 1.15;  // on every clearance: the blend bulges past the cylinders

// The leafy intervals of internode i (arc length from its start) appended to `parts`, and
// their count and total length in `tw`. `cuts` is scratch.
void leafy_parts(const Skeleton& sk, uint32_t i, Twig& tw, std::vector<Interval>& parts, std::vector<Interval>& cuts) {
    const auto& nodes = sk.internodes();
    const Internode& n = nodes[i];
    const double L = n.length();
    const V3 a = dir(n);
    double s0 = 0, s1 = 0;
    cuts.clear();
    if (n.parent >= 0) {
        const Internode& p = nodes[size_t(n.parent)];
        const double rp = radius_at(p, n.parent_t);
        const V3 ap = dir(p);
        const double r0 = n.base_radius;
        s0 = std::max(s0, clearance(a, r0, mul(ap, -1), rp));        // the parent behind
        if (!n.continuation) s0 = std::max(s0, clearance(a, r0, ap, rp));  // and ahead
        for (uint32_t c : p.children) {
            if (c == i) continue;
            const Internode& sib = nodes[c];
            if (spec::distance(sib.start, n.start) > sib.base_radius + r0) continue;  // elsewhere on the parent
            s0 = std::max(s0, clearance(a, r0, dir(sib), sib.base_radius));
        }
    }
    const V3 back = mul(a, -1);
    for (uint32_t c : n.children) {
        const Internode& ch = nodes[c];
        if (ch.continuation) {
            s1 = std::max(s1, clearance(back, n.tip_radius, dir(ch), ch.base_radius));
        } else {  // a lateral part-way along: a window around its base
            const V3 ac = dir(ch);
            const double r = radius_at(n, ch.parent_t);
            const double h = std::max(clearance(a, r, ac, ch.base_radius), clearance(back, r, ac, ch.base_radius));
            const double m = ch.parent_t * L;
            cuts.push_back({m - kMargin * h, m + kMargin * h});
        }
    }
    const Interval whole{kMargin * s0, L - kMargin * s1};
    tw.first_part = uint32_t(parts.size());
    tw.part_count = 0;
    tw.leafy = 0;
    if (!(whole.b > whole.a)) return;
    std::sort(cuts.begin(), cuts.end(), [](const Interval& x, const Interval& y) { return x.a < y.a; });
    double from = whole.a;
    auto emit = [&](double lo, double hi) {
        if (!(hi > lo)) return;
        parts.push_back({lo, hi});
        ++tw.part_count;
        tw.leafy += hi - lo;
    };
    for (const Interval& c : cuts) {
        emit(from, std::min(c.a, whole.b));
        from = std::max(from, c.b);
    }
    emit(from, whole.b);
}

// Steps from each internode to its nearest descendant tip (a tip: 0).
std::vector<int32_t> steps_to_tip(const Skeleton& sk) {
    const auto& nodes = sk.internodes();
    const std::vector<uint32_t> order = sk.breadth_first();
    std::vector<int32_t> steps(nodes.size(), std::numeric_limits<int32_t>::max() / 2);
    for (auto it = order.rbegin(); it != order.rend(); ++it) {
        const Internode& n = nodes[*it];
        if (n.children.empty()) {
            steps[*it] = 0;
            continue;
        }
        int32_t best = std::numeric_limits<int32_t>::max() / 2;
        for (uint32_t c : n.children) best = std::min(best, steps[c] + 1);
        steps[*it] = best;
    }
    return steps;
}

bool leafless(const Foliage& f, const FoliageParams& p) {
    return !p.enabled || !(p.density > 0) || (p.season == Season::winter && f.colors.winter.empty());
}

// The plan: every leaf-bearing internode with its node count and leafy intervals (in
// `parts`); answers the fractional leaf count (what estimate_count answers). With `twigs`
// null only the total is computed.
double plan(const Skeleton& sk, const Foliage& f, const FoliageParams& p, std::vector<Twig>* twigs,
            std::vector<Interval>* parts) {
    if (leafless(f, p)) return 0;
    const auto& nodes = sk.internodes();
    const std::vector<int32_t> steps = steps_to_tip(sk);
    const double per_node = f.arrangement.per_node;
    const double nodes_per_metre = p.density * f.arrangement.leaves_per_metre_effective() / per_node;
    double acc = 0;        // nodes so far, fractional
    uint64_t emitted = 0;  // nodes placed so far
    std::vector<Interval> scratch, cuts;
    std::vector<Interval>& out_parts = parts ? *parts : scratch;
    for (uint32_t i = 0; i < nodes.size(); ++i) {
        const Internode& n = nodes[i];
        const bool bearing = steps[i] < f.bearing.tip_internodes ||
                             (f.bearing.max_radius > 0 && 0.5 * (n.base_radius + n.tip_radius) < f.bearing.max_radius);
        if (!bearing) continue;
        Twig tw{};
        tw.index = i;
        if (!twigs) out_parts.clear();  // only the totals are kept
        leafy_parts(sk, i, tw, out_parts, cuts);
        if (!(tw.leafy > 0)) continue;
        acc += nodes_per_metre * tw.leafy;
        const double whole = std::floor(acc);
        tw.nodes = uint32_t(std::clamp(whole - double(emitted), 0.0, double(UINT32_MAX)));
        emitted += tw.nodes;
        if (twigs && tw.nodes > 0) twigs->push_back(tw);
    }
    return acc * per_node;
}

// ---- placing ---------------------------------------------------------------------------

std::array<float, 3> srgb_to_linear(const Rgb& c) {
    std::array<float, 3> out{};
    for (int k = 0; k < 3; ++k) {
        const double s = c[k] / 255.0;
        out[k] = float(s <= 0.04045 ? s / 12.92 : std::pow((s + 0.055) / 1.055, 2.4));
    }
    return out;
}

const std::vector<Rgb>& palette(const Foliage& f, Season s) {
    switch (s) {
        case Season::spring: return f.colors.spring;
        case Season::summer: return f.colors.summer;
        case Season::autumn: return f.colors.autumn;
        case Season::winter: return f.colors.winter;
    }
    return f.colors.summer;
}

// Unit quaternion (x, y, z, w) of the rotation whose matrix has columns X, Y, Z.
std::array<float, 4> quaternion(const V3& X, const V3& Y, const V3& Z) {
    const double m00 = X[0], m10 = X[1], m20 = X[2];
    const double m01 = Y[0], m11 = Y[1], m21 = Y[2];
    const double m02 = Z[0], m12 = Z[1], m22 = Z[2];
    double x, y, z, w;
    const double tr = m00 + m11 + m22;
    if (tr > 0) {
        const double s = 2 * std::sqrt(tr + 1);
        w = 0.25 * s, x = (m21 - m12) / s, y = (m02 - m20) / s, z = (m10 - m01) / s;
    } else if (m00 > m11 && m00 > m22) {
        const double s = 2 * std::sqrt(1 + m00 - m11 - m22);
        w = (m21 - m12) / s, x = 0.25 * s, y = (m01 + m10) / s, z = (m02 + m20) / s;
    } else if (m11 > m22) {
        const double s = 2 * std::sqrt(1 + m11 - m00 - m22);
        w = (m02 - m20) / s, x = (m01 + m10) / s, y = 0.25 * s, z = (m12 + m21) / s;
    } else {
        const double s = 2 * std::sqrt(1 + m22 - m00 - m11);
        w = (m10 - m01) / s, x = (m02 + m20) / s, y = (m12 + m21) / s, z = 0.25 * s;
    }
    const double q = std::sqrt(x * x + y * y + z * z + w * w);
    if (w < 0) x = -x, y = -y, z = -z, w = -w;  // one of the two signs, always the same
    return {float(x / q), float(y / q), float(z / q), float(w / q)};
}

// cos and sin of a small angle (|x| <= 0.4: errors below 1e-7), without libm.
inline void small_sincos(double x, double& c, double& s) {
    const double x2 = x * x;
    c = 1 - x2 / 2 * (1 - x2 / 12 * (1 - x2 / 30));
    s = x * (1 - x2 / 6 * (1 - x2 / 20 * (1 - x2 / 42)));
}

// Jitter amplitudes (docs/foliage.md, "Model").
constexpr double kPhaseJitter = 0.3;      // radians about the twig
constexpr double kInsertJitter = 15 * kDeg;
constexpr double kRollJitter = 35 * kDeg;  // the blade about its petiole
constexpr double kScaleJitter = 0.15;      // +- of the size
constexpr double kBrightJitter = 0.12;     // +- of the colour's brightness
constexpr double kOutward = 0.5;           // weight of "outward from the twig" against "up"
constexpr double kSpringSize = 0.8;        // deciduous leaves in spring: still expanding
constexpr double kFascicleSpread = 14 * kDeg;
const double kMinSinInsertion = std::sin(2 * kDeg);

struct Placer {
    const Skeleton& sk;
    const Foliage& f;
    const FoliageParams& p;
    uint64_t seed_key;
    uint32_t variants;
    const std::vector<Interval>& parts;        // the twigs' leafy intervals
    std::vector<std::array<float, 3>> colors;  // the season's palette, linear
    double size;
    std::vector<LeafInstance>& out;

    // One leaf: base point b on the twig, radial direction r (unit, perpendicular to the
    // axis), petiole direction d (unit), its own draws.
    void emit(const V3& b, const V3& r, V3 d, uint32_t twig, Draws& rnd) {
        const V3 up{0, 0, 1};
        V3 w = normalize(add(up, mul(r, kOutward)));
        V3 nrm = sub(w, mul(d, dot(w, d)));
        if (len(nrm) < 1e-6) nrm = sub(r, mul(d, dot(r, d)));
        if (len(nrm) < 1e-6) nrm = detail::any_perpendicular(d);
        nrm = normalize(nrm);
        const double roll = kRollJitter * rnd.signed_unit();  // about d: nrm is perpendicular to it
        double croll, sroll;
        small_sincos(roll, croll, sroll);
        nrm = normalize(add(mul(nrm, croll), mul(cross(d, nrm), sroll)));
        const V3 x = normalize(cross(d, nrm));
        nrm = cross(x, d);  // re-orthogonalized
        LeafInstance leaf;
        leaf.position = {float(b[0]), float(b[1]), float(b[2])};
        leaf.rotation = quaternion(x, d, nrm);
        leaf.scale = float(size * (1 + kScaleJitter * rnd.signed_unit()));
        leaf.mesh = uint32_t(rnd.next() * variants) % variants;
        const double pick = rnd.next() * double(colors.size());
        const size_t c0 = size_t(pick) % colors.size(), c1 = (c0 + 1) % colors.size();
        const double mixw = colors.size() > 1 ? 0.5 * (pick - std::floor(pick)) : 0;
        const double bright = 1 + kBrightJitter * rnd.signed_unit();
        for (int k = 0; k < 3; ++k) {
            const double v = ((1 - mixw) * colors[c0][k] + mixw * colors[c1][k]) * bright;
            leaf.color[k] = float(std::clamp(v, 0.0, 1.0));
        }
        leaf.internode = twig;
        out.push_back(leaf);
    }

    void twig(const Twig& tw) {
        const Internode& n = sk.internodes()[tw.index];
        const double L = n.length();
        const V3 a = dir(n);
        const V3 up{0, 0, 1};
        // The shoot's frame: u "up" perpendicular to the axis, s to the side.
        V3 u = sub(up, mul(a, dot(up, a)));
        if (len(u) < 1e-6) u = sub(V3{1, 0, 0}, mul(a, a[0]));
        u = normalize(u);
        const V3 s = cross(a, u);
        const Arrangement& arr = f.arrangement;
        const double verticality = std::fabs(dot(a, up));
        const double planar = arr.planar * (1 - verticality);  // an upright shoot is radial
        const double div = arr.divergence * kDeg;
        const int per = arr.per_node;
        const bool fascicle = arr.kind == Phyllotaxis::fascicle;
        const double cluster = 1 + 3 * f.bearing.tip_cluster;
        Draws twig_rnd{node_key(seed_key, n.id, ~0ull)};
        const double phase0 = 2 * kPi * twig_rnd.next();
        const double cos_ins = std::cos(arr.insertion * kDeg), sin_ins = std::sin(arr.insertion * kDeg);
        for (uint32_t j = 0; j < tw.nodes; ++j) {
            Draws rnd{node_key(seed_key, n.id, j)};
            // where along the leafy parts
            double sigma = (j + 0.5 + 0.6 * (rnd.next() - 0.5)) / tw.nodes;
            if (cluster != 1) sigma = 1 - std::pow(1 - sigma, cluster);
            const Interval* iv = parts.data() + tw.first_part;
            double arc = sigma * tw.leafy, pos = iv[0].a;
            for (uint32_t k = 0; k < tw.part_count; ++k) {
                const double span = iv[k].b - iv[k].a;
                if (arc <= span || k + 1 == tw.part_count) {
                    pos = iv[k].a + std::min(arc, span);
                    break;
                }
                arc -= span;
            }
            const double t = std::clamp(pos / L, 0.0, 1.0);
            const V3 axis_pt = add(n.start, mul(sub(n.end, n.start), t));
            const double radius = radius_at(n, t);
            const double phase = phase0 + j * div + kPhaseJitter * rnd.signed_unit();
            for (int k = 0; k < per; ++k) {
                const double phi = fascicle ? phase : phase + 2 * kPi * k / per;
                const double cphi = std::cos(phi), sphi = std::sin(phi);
                const V3 r = add(mul(s, cphi), mul(u, sphi));
                const V3 b = add(axis_pt, mul(r, radius));
                // the petiole's radial direction, twisted towards the shoot's plane (its
                // angle from the side direction s is atan2((1 - planar) sin phi, cos phi))
                V3 r2 = add(mul(s, cphi), mul(u, (1 - planar) * sphi));
                r2 = len(r2) > 1e-9 ? normalize(r2) : r;
                // insertion angle plus jitter: cos and sin by the angle-sum formulas
                double cj, sj;
                small_sincos(kInsertJitter * rnd.signed_unit(), cj, sj);
                double cins = cos_ins * cj - sin_ins * sj, sins = sin_ins * cj + cos_ins * sj;
                if (sins < kMinSinInsertion) {  // kept between 2 and 90 degrees from the axis
                    sins = kMinSinInsertion, cins = std::sqrt(1 - sins * sins);
                } else if (cins < 0) {
                    cins = 0, sins = 1;
                }
                V3 d = add(mul(a, cins), mul(r2, sins));
                if (arr.droop > 0) {  // towards the horizontal, but never back into the twig
                    const V3 dd = normalize(sub(d, mul(up, arr.droop * d[2])));
                    if (dot(dd, r) >= 0.5 * dot(d, r)) d = dd;
                }
                d = normalize(d);
                if (fascicle) {  // needles of one fascicle splay around its axis
                    const V3 e1 = normalize(cross(d, r2));
                    const V3 e2 = cross(d, e1);
                    const double psi = 2 * kPi * k / per;
                    d = normalize(add(mul(d, std::cos(kFascicleSpread)),
                                      mul(add(mul(e1, std::cos(psi)), mul(e2, std::sin(psi))),
                                          std::sin(kFascicleSpread))));
                }
                emit(b, r, d, tw.index, rnd);
            }
        }
    }
};

}  // namespace

Foliage effective(const Foliage& species_default, const FoliageParams& params) {
    Foliage f = species_default;
    if (!params.leaf) return f;
    const LeafOverride& o = *params.leaf;
    if (o.shape && *o.shape != f.leaf.shape) {
        f.leaf.shape = *o.shape;
        f.leaf.lobes.clear();  // the new shape's own
        f.leaf.lobe_depth = f.leaf.shape == LeafOutline::palmate ? 0.45
                            : f.leaf.shape == LeafOutline::lobed ? 0.55
                                                                 : 0;
    }
    if (o.length) f.leaf.length = *o.length;
    if (o.width) f.leaf.width = *o.width;
    if (o.petiole) f.leaf.petiole = *o.petiole;
    if (o.color) {
        f.colors.spring = f.colors.summer = f.colors.autumn = {*o.color};
        if (f.habit == LeafHabit::evergreen) f.colors.winter = {*o.color};
    }
    return f;
}

double estimate_count(const Skeleton& skeleton, const Foliage& foliage, const FoliageParams& params) {
    return plan(skeleton, effective(foliage, params), params, nullptr, nullptr);
}

void check_count(double estimate, const std::string& pointer, double limit) {
    if (estimate > limit)
        throw Problem(422, "limit-exceeded", "Limit exceeded",
                      "the foliage would have about " + std::to_string(uint64_t(std::llround(estimate))) +
                          " leaves, beyond the limit of " + std::to_string(uint64_t(std::llround(limit))) +
                          " per tree; lower the density",
                      sanitize_utf8(pointer + "/density"));
}

std::vector<LeafInstance> place(const Skeleton& skeleton, const Foliage& foliage, const FoliageParams& params) {
    std::vector<LeafInstance> out;
    const Foliage f = effective(foliage, params);
    std::vector<Twig> twigs;
    std::vector<Interval> parts;
    const double total = plan(skeleton, f, params, &twigs, &parts);
    if (twigs.empty()) return out;
    out.reserve(size_t(total) + size_t(f.arrangement.per_node));
    const double season_size = params.season == Season::spring && f.habit == LeafHabit::deciduous ? kSpringSize : 1.0;
    Placer pl{skeleton, f, params, detail::mix64(params.seed ^ 0x6C8E9CF570932BD5ull), detail::variants_of(f), parts,
              {}, params.size * season_size, out};
    for (const Rgb& c : palette(f, params.season)) pl.colors.push_back(srgb_to_linear(c));
    for (const Twig& tw : twigs) pl.twig(tw);
    return out;
}

namespace {

// The rotation matrix of a leaf's unit quaternion (x, y, z, w): leaf frame -> world.
std::array<std::array<double, 3>, 3> rotation_of(const LeafInstance& l) {
    const double x = l.rotation[0], y = l.rotation[1], z = l.rotation[2], w = l.rotation[3];
    return {{{1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)},
             {2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)},
             {2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)}}};
}

}  // namespace

std::vector<std::array<double, 3>> blade_middles(const std::vector<LeafInstance>& leaves, const Foliage& foliage) {
    std::vector<std::array<double, 3>> out;
    out.reserve(leaves.size());
    const double along = foliage.leaf.petiole + 0.5 * foliage.leaf.length;
    for (const LeafInstance& l : leaves) {
        const auto R = rotation_of(l);
        const double d = double(l.scale) * along;
        out.push_back({l.position[0] + d * R[0][1], l.position[1] + d * R[1][1], l.position[2] + d * R[2][1]});
    }
    return out;
}

TriMesh expand(const std::vector<LeafInstance>& leaves, const std::vector<LeafMesh>& meshes) {
    TriMesh out;
    auto srgb = [](float c) {
        const double l = std::clamp(double(c), 0.0, 1.0);
        const double v = l <= 0.0031308 ? 12.92 * l : 1.055 * std::pow(l, 1 / 2.4) - 0.055;
        return uint8_t(std::lround(v * 255));
    };
    for (const LeafInstance& l : leaves) {
        const TriMesh& m = meshes.at(l.mesh).mesh;
        const uint32_t base = uint32_t(out.vertex_count());
        const auto R = rotation_of(l);
        const uint8_t rgb[3] = {srgb(l.color[0]), srgb(l.color[1]), srgb(l.color[2])};
        for (size_t v = 0; v < m.vertex_count(); ++v) {
            const float* p = &m.positions[3 * v];
            for (int r = 0; r < 3; ++r)
                out.positions.push_back(float(l.position[r] + l.scale * (R[r][0] * p[0] + R[r][1] * p[1] + R[r][2] * p[2])));
            if (m.normals.size() == m.positions.size()) {
                const float* n = &m.normals[3 * v];
                for (int r = 0; r < 3; ++r) out.normals.push_back(float(R[r][0] * n[0] + R[r][1] * n[1] + R[r][2] * n[2]));
            }
            out.colors.insert(out.colors.end(), rgb, rgb + 3);
        }
        for (uint32_t i : m.indices) out.indices.push_back(base + i);
    }
    if (out.normals.size() != out.positions.size()) out.normals.clear();
    return out;
}

size_t instanced_triangles(const std::vector<LeafInstance>& leaves, const std::vector<LeafMesh>& meshes) {
    size_t t = 0;
    for (const LeafInstance& l : leaves)
        if (l.mesh < meshes.size()) t += meshes[l.mesh].mesh.triangle_count();
    return t;
}

double thinning_gap(const std::vector<std::array<double, 3>>& points, size_t every, const std::vector<double>& cap) {
    if (every <= 1 || points.empty()) return 0;
    if (cap.size() != points.size()) throw std::invalid_argument("thinning_gap: one cap per point");
    std::array<double, 3> lo = points[0], hi = points[0];
    for (const auto& p : points)
        for (int k = 0; k < 3; ++k) lo[k] = std::min(lo[k], p[k]), hi[k] = std::max(hi[k], p[k]);
    const size_t kept = (points.size() + every - 1) / every;
    // Cells of about one kept point each over the box (at least 1 mm), also where the box
    // is flat or a line (its volume then says nothing: its longest side over the points).
    const double vol = (hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]);
    const double longest = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]});
    const double cell = std::max({std::cbrt(vol / double(kept)), longest / double(kept), 1e-3});
    std::array<int64_t, 3> n;
    for (int k = 0; k < 3; ++k) n[k] = std::max<int64_t>(1, int64_t((hi[k] - lo[k]) / cell) + 1);
    auto coord = [&](const std::array<double, 3>& p, int k) {
        return std::clamp<int64_t>(int64_t((p[k] - lo[k]) / cell), 0, n[k] - 1);
    };
    auto cell_of = [&](int64_t i, int64_t j, int64_t l) { return size_t((l * n[1] + j) * n[0] + i); };
    // CSR of the kept points by cell (n[0] n[1] n[2] <= about 2 kept + the box's slack).
    const size_t cells = size_t(n[0] * n[1] * n[2]);
    std::vector<uint32_t> begin(cells + 1, 0), order(kept);
    for (size_t q = 0; q < points.size(); q += every)
        ++begin[cell_of(coord(points[q], 0), coord(points[q], 1), coord(points[q], 2)) + 1];
    for (size_t c = 0; c < cells; ++c) begin[c + 1] += begin[c];
    {
        std::vector<uint32_t> at(begin.begin(), begin.end() - 1);
        for (size_t q = 0; q < points.size(); q += every)
            order[at[cell_of(coord(points[q], 0), coord(points[q], 1), coord(points[q], 2))]++] = uint32_t(q);
    }
    double gap = 0;
    for (size_t q = 0; q < points.size(); ++q) {
        if (q % every == 0) continue;  // kept: 0 from itself
        const auto& p = points[q];
        const int64_t ci = coord(p, 0), cj = coord(p, 1), cl = coord(p, 2);
        double best = cap[q];
        if (!(best > gap)) continue;  // cannot raise the maximum
        // Shell r holds the cells at Chebyshev distance r; every point beyond it is at least
        // r * cell away (p lies in its own cell), so the search stops once that exceeds best.
        for (int64_t r = 0;; ++r) {
            if (double(r - 1) * cell > best) break;
            if (r > n[0] && r > n[1] && r > n[2]) break;
            for (int64_t l = std::max<int64_t>(cl - r, 0); l <= std::min(cl + r, n[2] - 1); ++l)
                for (int64_t j = std::max<int64_t>(cj - r, 0); j <= std::min(cj + r, n[1] - 1); ++j) {
                    // Only the shell's cells: all of a face row, else its two ends.
                    const bool face = std::abs(l - cl) == r || std::abs(j - cj) == r;
                    for (int64_t i = ci - r; i <= ci + r; i += face ? 1 : std::max<int64_t>(2 * r, 1)) {
                        if (i < 0 || i >= n[0]) continue;
                        const size_t c = cell_of(i, j, l);
                        for (uint32_t a = begin[c]; a < begin[c + 1]; ++a) {
                            const auto& o = points[order[a]];
                            const double dx = o[0] - p[0], dy = o[1] - p[1], dz = o[2] - p[2];
                            best = std::min(best, std::sqrt(dx * dx + dy * dy + dz * dz));
                        }
                    }
                }
        }
        gap = std::max(gap, best);
    }
    return gap;
}

}  // namespace cambium::foliage

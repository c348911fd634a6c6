// Leaf meshes: a few small variants per foliage, built from the leaf's outline kind, size
// and lobes. See foliage.hpp for the frame and contract, docs/foliage.md for the outlines.
//
// Broad leaves are either a ribbon along the midrib (ovate, deltoid, lobed, scale: three
// vertices a row, the half-width a function of the position along the blade) or a fan
// around a point of the midrib (orbicular, palmate, cordate: the outline a function of
// the angle, with an inner ring so the blade can bend). Both are height fields z(x, y)
// over the flat outline: the midrib droops towards the tip and the halves cup, so
// normals are the height field's, exact and unit. Needles are a three-triangle strip.
#include <algorithm>
#include <cmath>
#include <string>

#include "foliage/foliage.hpp"
#include "foliage/internal.hpp"

namespace cambium::foliage {

namespace {

constexpr double kPi = 3.14159265358979323846;

struct Variant {
    LeafOutline shape;
    double L, W, P;     // blade length and width, petiole length
    int lobes;          // 0: none
    double depth;       // lobe sinus depth
    double droop, cup;  // midrib droop (fraction of L at the tip) and cupping (of W/2 at the margin)
};

// A flat outline being built: positions in the leaf plane and triangles (counter-clockwise
// seen from +z).
struct Sheet {
    std::vector<double> x, y;
    std::vector<bool> petiole;  // vertex of the petiole strip (its own height field)
    std::vector<uint32_t> idx;
    uint32_t vert(double X, double Y, bool pet = false) {
        x.push_back(X);
        y.push_back(Y);
        petiole.push_back(pet);
        return uint32_t(x.size() - 1);
    }
    void tri(uint32_t a, uint32_t b, uint32_t c) { idx.insert(idx.end(), {a, b, c}); }
};

// Pinnate lobes (or branchlets) along the blade: 1 at a lobe's middle, 1 - depth in a sinus.
double pinnate(double v, int lobes, double depth) {
    if (lobes < 3 || depth <= 0) return 1;
    const double f = (lobes - 1) / 2 + 0.5;  // half-cycles: a sinus at the base, a lobe at the tip
    const double l = 0.5 - 0.5 * std::cos(2 * kPi * f * v);
    return 1 - depth * (1 - l) * (1 - l);
}

// Half-width of a ribbon outline at v in [0, 1] along the blade, before normalisation.
double ribbon_raw(const Variant& s, double v) {
    switch (s.shape) {
        case LeafOutline::deltoid: return std::pow(v, 0.28) * std::pow(1 - v, 1.15);
        case LeafOutline::lobed: return std::pow(v, 0.9) * std::pow(1 - v, 0.55) * pinnate(v, s.lobes, s.depth);
        case LeafOutline::scale: return std::pow(v, 0.5) * std::pow(1 - v, 0.8) * pinnate(v, s.lobes, s.depth);
        default: return std::pow(v, 0.55) * std::pow(1 - v, 1.25);  // ovate, acuminate
    }
}

// Rows along the blade: enough to resolve the lobes (a row at each lobe and sinus).
int ribbon_rows(const Variant& s) {
    if (s.lobes >= 3 && s.depth > 0) {
        const int half_cycles = s.lobes;  // 2 * ((lobes - 1) / 2 + 0.5)
        return s.shape == LeafOutline::scale ? half_cycles : 2 * half_cycles;
    }
    return 8;  // unlobed: 28 triangles, rows spaced as (k / R)^2 (see build_ribbon)
}

// Where row k of R lies along the blade: evenly for lobed outlines (a row at each lobe and
// sinus), else as (k / R)^2, dense at the base where the outline rises steeply: 8 rows
// keep an ovate outline within 3.4% of the blade's width of its curve (12 even rows: 8.9%).
double ribbon_row(const Variant& s, int k, int R) {
    const double u = double(k) / R;
    return s.lobes >= 3 && s.depth > 0 ? u : u * u;
}

void build_ribbon(const Variant& s, Sheet& sh) {
    const int R = ribbon_rows(s);
    double peak = 0;
    for (int k = 1; k < 400; ++k) peak = std::max(peak, ribbon_raw(s, k / 400.0));
    const double hw_scale = 0.5 * s.W / peak;
    const uint32_t base = sh.vert(0, 0);
    uint32_t prev[3] = {0, 0, 0};
    for (int k = 1; k < R; ++k) {
        const double v = ribbon_row(s, k, R);
        const double hw = std::max(ribbon_raw(s, v) * hw_scale, 1e-3 * s.W);
        const double y = v * s.L;
        const uint32_t l = sh.vert(-hw, y), m = sh.vert(0, y), r = sh.vert(hw, y);
        if (k == 1) {
            sh.tri(base, r, m);
            sh.tri(base, m, l);
        } else {
            sh.tri(prev[1], prev[2], r);
            sh.tri(prev[1], r, m);
            sh.tri(prev[0], prev[1], m);
            sh.tri(prev[0], m, l);
        }
        prev[0] = l, prev[1] = m, prev[2] = r;
    }
    const uint32_t tip = sh.vert(0, s.L);
    sh.tri(prev[1], prev[2], tip);
    sh.tri(prev[0], prev[1], tip);
}

// Palmate (or cordate) lobes around the fan's centre: the largest of the lobes' bumps.
double radial_lobes(const Variant& s, double theta) {
    if (s.lobes < 3 || s.depth <= 0) return 1;
    const int n = s.lobes;
    const double spacing = n <= 3 ? 70 * kPi / 180 : std::min(55 * kPi / 180, (220 * kPi / 180) / (n - 1));
    double best = 0;
    for (int k = 0; k < n; ++k) {
        const double c = (k - (n - 1) / 2.0) * spacing;
        const double x = (theta - c) / (0.5 * spacing);
        if (std::fabs(x) >= 1) continue;
        const double side = std::fabs(c) / (0.5 * (n - 1) * spacing);  // 0 middle .. 1 outermost
        const double amp = s.shape == LeafOutline::palmate ? 1 - 0.35 * side * side : 1 - 0.15 * side;
        double bump = std::sqrt(0.5 + 0.5 * std::cos(kPi * x));
        if (s.shape == LeafOutline::palmate) bump += 0.15 * std::max(0.0, 1 - 4 * std::fabs(x));  // a pointed tip
        best = std::max(best, amp * bump);
    }
    return (1 - s.depth) + s.depth * best;
}

// Radius of a fan outline at angle theta (0: towards the tip, +-pi: the petiole).
double fan_raw(const Variant& s, double theta) {
    const double back = kPi - std::fabs(theta);  // 0 at the petiole
    switch (s.shape) {
        case LeafOutline::orbicular:
            return 1 + 0.06 * std::cos(theta) + 0.16 * std::exp(-std::pow(theta / 0.22, 2)) -
                   0.10 * std::exp(-std::pow(back / 0.35, 2));
        case LeafOutline::palmate:
            return (1 + 0.05 * std::cos(theta)) * radial_lobes(s, theta) - 0.25 * std::exp(-std::pow(back / 0.3, 2));
        default: {  // cordate: ovate with a notch at the petiole and an acuminate tip
            const double c = std::cos(theta);
            const double e = 1 + (c > 0 ? 0.3 : 0.12) * c + 0.22 * std::exp(-std::pow(theta / 0.2, 2));
            return e * radial_lobes(s, theta) - 0.4 * std::exp(-std::pow(back / 0.3, 2));
        }
    }
}

void build_fan(const Variant& s, Sheet& sh) {
    // K outline vertices (even: one at the tip; about six per lobe), an inner ring of K / 2
    // at half the radius so the blade can cup and droop: 2 K triangles.
    const int K = s.lobes >= 5 ? 30 : s.lobes >= 3 ? 24 : 20;
    std::vector<double> ox(K), oy(K);
    for (int j = 0; j < K; ++j) {
        const double th = -kPi + 2 * kPi * j / K;  // j = 0: the petiole, j = K / 2: the tip
        const double r = std::max(fan_raw(s, th), 0.05);
        ox[j] = r * std::sin(th);
        oy[j] = r * std::cos(th);
    }
    const double xmin = *std::min_element(ox.begin(), ox.end()), xmax = *std::max_element(ox.begin(), ox.end());
    const double sx = s.W / (xmax - xmin);
    const double sy = s.L / (oy[K / 2] - oy[0]);  // junction to tip
    const double cy = -oy[0] * sy;                // the centre, with the junction at y = 0
    const uint32_t c = sh.vert(0, cy);
    const int H = K / 2;
    std::vector<uint32_t> inner(H), outer(K);
    for (int m = 0; m < H; ++m) inner[m] = sh.vert(0.5 * ox[2 * m] * sx, cy + 0.5 * oy[2 * m] * sy);
    for (int j = 0; j < K; ++j) outer[j] = sh.vert(ox[j] * sx, cy + oy[j] * sy);
    for (int m = 0; m < H; ++m) {  // counter-clockwise seen from +z (j runs clockwise)
        const uint32_t i0 = inner[m], i1 = inner[(m + 1) % H];
        const uint32_t o0 = outer[2 * m], o1 = outer[2 * m + 1], o2 = outer[(2 * m + 2) % K];
        sh.tri(c, i1, i0);
        sh.tri(i0, o1, o0);
        sh.tri(i0, i1, o1);
        sh.tri(i1, o2, o1);
    }
}

// Half-width of the petiole strip.
double petiole_half_width(const Variant& s) { return std::clamp(0.015 * s.W, 0.0004, 0.0015); }

void build_petiole(const Variant& s, Sheet& sh) {
    const double w = petiole_half_width(s);
    uint32_t a = sh.vert(-w, 0, true), b = sh.vert(w, 0, true);
    for (int k = 1; k <= 2; ++k) {
        const double y = s.P * k / 2.0;
        const uint32_t c = sh.vert(-w, y, true), d = sh.vert(w, y, true);
        sh.tri(a, b, d);
        sh.tri(a, d, c);
        a = c, b = d;
    }
}

void build_needle(const Variant& s, Sheet& sh) {
    const double T = s.P + s.L;
    const double a = 0.35 * 0.5 * s.W, b = 0.5 * s.W;
    const uint32_t v0 = sh.vert(-a, 0), v1 = sh.vert(a, 0);
    const uint32_t v2 = sh.vert(-b, s.P + 0.5 * s.L), v3 = sh.vert(b, s.P + 0.5 * s.L);
    const uint32_t v4 = sh.vert(0, T);
    sh.tri(v0, v1, v3);
    sh.tri(v0, v3, v2);
    sh.tri(v2, v3, v4);
}

// Height field of the sheet and its gradient: the midrib droops, the halves cup.
struct Bend {
    const Variant& s;
    double z(double x, double y, bool pet, double& gx, double& gy) const {
        if (s.shape == LeafOutline::needle) {  // a gentle curve along the needle
            const double T = s.P + s.L;
            gx = 0;
            gy = -2 * s.droop * s.L * y / (T * T);
            return -s.droop * s.L * (y / T) * (y / T);
        }
        if (pet) {  // the petiole arches up a little
            const double P = std::max(s.P, 1e-9);
            gx = 0;
            gy = 0.12 * kPi * std::cos(kPi * y / P);
            return 0.12 * P * std::sin(kPi * y / P);
        }
        const double yb = std::max(0.0, y - s.P);
        gx = s.cup * (4 / s.W) * x;
        gy = y > s.P ? -2 * s.droop * yb / s.L : 0;
        return -s.droop * s.L * (yb / s.L) * (yb / s.L) + s.cup * (2 / s.W) * x * x;
    }
};

TriMesh finish(const Variant& s, const Sheet& sh) {
    TriMesh m;
    const size_t n = sh.x.size();
    m.positions.resize(3 * n);
    m.normals.resize(3 * n);
    m.texcoords.resize(2 * n);
    const double xmin = *std::min_element(sh.x.begin(), sh.x.end()), xmax = *std::max_element(sh.x.begin(), sh.x.end());
    const double ymin = *std::min_element(sh.y.begin(), sh.y.end()), ymax = *std::max_element(sh.y.begin(), sh.y.end());
    const Bend bend{s};
    for (size_t i = 0; i < n; ++i) {
        double gx = 0, gy = 0;
        const double z = bend.z(sh.x[i], sh.y[i], sh.petiole[i], gx, gy);
        const double l = std::sqrt(gx * gx + gy * gy + 1);
        m.positions[3 * i] = float(sh.x[i]);
        m.positions[3 * i + 1] = float(sh.y[i]);
        m.positions[3 * i + 2] = float(z);
        m.normals[3 * i] = float(-gx / l);
        m.normals[3 * i + 1] = float(-gy / l);
        m.normals[3 * i + 2] = float(1 / l);
        m.texcoords[2 * i] = float((sh.x[i] - xmin) / (xmax - xmin));
        m.texcoords[2 * i + 1] = float((sh.y[i] - ymin) / (ymax - ymin));
    }
    m.indices = sh.idx;
    return m;
}

int default_lobes(LeafOutline o) {
    switch (o) {
        case LeafOutline::palmate: return 5;
        case LeafOutline::lobed: return 7;
        case LeafOutline::scale: return 9;  // branchlets of the spray
        default: return 0;
    }
}

}  // namespace

uint32_t variant_count(const Foliage& foliage, const FoliageParams& params) {
    return detail::variants_of(effective(foliage, params));
}

std::vector<LeafMesh> leaf_meshes(const Foliage& foliage, const FoliageParams& params) {
    const Foliage f = effective(foliage, params);
    const uint32_t count = detail::variants_of(f);
    const LeafShape& leaf = f.leaf;
    std::vector<LeafMesh> out;
    for (uint32_t v = 0; v < count; ++v) {
        // Variation between variants: fixed per variant, not seeded by the request.
        uint64_t h = detail::mix64(0xF011A6E5ull + v);
        auto draw = [&h] {
            h = detail::mix64(h + 0x9E3779B97F4A7C15ull);
            return double(h >> 11) * 0x1.0p-53 * 2 - 1;
        };
        Variant s;
        s.shape = leaf.shape;
        s.W = leaf.width * (1 + 0.06 * draw());
        s.L = leaf.length * (1 + 0.05 * draw());
        s.P = leaf.petiole;
        s.lobes = leaf.lobes.empty() ? default_lobes(leaf.shape) : leaf.lobes[v % leaf.lobes.size()];
        s.depth = leaf.shape == LeafOutline::scale ? 0.4 : leaf.lobe_depth;
        if (s.shape == LeafOutline::needle) {
            s.droop = 0.06 * draw();
            s.cup = 0;
        } else {
            s.droop = 0.14 + 0.06 * draw();
            s.cup = 0.05 + 0.05 * draw();
        }
        Sheet sh;
        switch (s.shape) {
            case LeafOutline::needle: build_needle(s, sh); break;
            case LeafOutline::orbicular:
            case LeafOutline::palmate:
            case LeafOutline::cordate: build_fan(s, sh); break;
            default: build_ribbon(s, sh); break;
        }
        if (s.shape != LeafOutline::needle) {
            for (double& y : sh.y) y += s.P;  // the blade starts where the petiole ends
            if (s.P > 0) build_petiole(s, sh);
        }
        LeafMesh lm;
        lm.name = (f.species.empty() ? std::string("generic") : f.species) + "/" + species::outline_name(s.shape) +
                  "/" + std::to_string(v);
        lm.mesh = finish(s, sh);
        out.push_back(std::move(lm));
    }
    return out;
}

}  // namespace cambium::foliage

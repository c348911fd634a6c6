// Bark material maps: see bark_maps.hpp.
#include "core/splitmix.hpp"
#include "material/bark_maps.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>

namespace cambium::material {

namespace {

constexpr double kPi = 3.14159265358979323846;


// A stream of uniform draws in [0, 1) for one cell (seed, cell, purpose).
struct Draws {
    uint64_t h;
    Draws(uint64_t seed, int cell, uint64_t purpose) : h(splitmix64(seed ^ splitmix64(uint64_t(cell) * 0x100000001B3ull + purpose))) {}
    double next() {
        h = splitmix64(h);
        return double(h >> 11) * 0x1.0p-53;
    }
};

struct Field {
    int n;
    double texel;               // cells per texel
    std::vector<float> h, bright;
    void put(int x, int y, double v, double b) {
        const size_t i = size_t(y) * size_t(n) + size_t(x);
        if (v > h[i]) h[i] = float(v), bright[i] = float(b);
    }
    // Calls f(x, y, u, v) for every texel whose centre (u, v), in cells, lies in the box
    // [u0, u1] x [v0, v1] shifted by whole periods so that it meets the patch.
    template <class F>
    void each(double u0, double u1, double v0, double v1, F&& f) {
        const double P = kCells;
        for (int sv = -1; sv <= 1; ++sv)
            for (int su = -1; su <= 1; ++su) {
                const double a0 = u0 + su * P, a1 = u1 + su * P, b0 = v0 + sv * P, b1 = v1 + sv * P;
                if (a1 < 0 || a0 > P || b1 < 0 || b0 > P) continue;
                const int x0 = std::max(0, int(std::floor(a0 / texel - 0.5))), x1 = std::min(n - 1, int(std::ceil(a1 / texel)));
                const int y0 = std::max(0, int(std::floor(b0 / texel - 0.5))), y1 = std::min(n - 1, int(std::ceil(b1 / texel)));
                for (int y = y0; y <= y1; ++y)
                    for (int x = x0; x <= x1; ++x) f(x, y, (x + 0.5) * texel - su * P, (y + 0.5) * texel - sv * P);
            }
    }
};

void spot(Field& fd, const bark::BarkParams& p, double cu, double cv, double bright) {
    const double e = std::sqrt(std::max(p.spot_elongation, 1e-3));
    const double half = 0.5 * (p.spot_raise ? p.spot_cover : p.spot_size);
    const double au = half * e, av = half / e;
    const double peak = std::min(p.spot_height, 2 * 2 * std::min(au, av));  // height <= 2 x width
    fd.each(cu - au, cu + au, cv - av, cv + av, [&](int x, int y, double u, double v) {
        const double r = std::hypot((u - cu) / au, (v - cv) / av);
        if (r >= 1) return;
        double h;
        if (!p.spot_raise) {
            h = peak * (1 - r * r);  // a lens
        } else if (r < 0.85) {
            const double q = r / 0.85;
            h = peak * (p.raise_fraction + (1 - p.raise_fraction) * (1 - q * q));
        } else {
            h = peak * p.raise_fraction * (1 - (r - 0.85) / 0.15);
        }
        fd.put(x, y, h, bright);
    });
}

void ribbon(Field& fd, const bark::BarkParams& p, double cu, double cv, double bright, Draws& d) {
    const int m = std::max(1, p.ribbon_segments);
    const double len = p.ribbon_segment, max_twist = p.max_twist_deg * kPi / 180;
    for (int l = 0; l < std::max(1, p.layers); ++l) {
        const double w = p.ribbon_width * (1 - 0.4 * l / std::max(1, p.layers));
        const double ht = (l + 1.0) / std::max(1, p.layers) * p.ribbon_height;
        // The layer's centreline: up and down from the sample, a clamped random walk of the twist.
        std::vector<std::array<double, 2>> nodes;
        for (int way : {-1, 1}) {
            const int count = int(std::ceil(m / 2.0)) + int(d.next() * (m - int(std::ceil(m / 2.0)) + 1));
            double u = cu, v = cv, twist = 0;
            std::vector<std::array<double, 2>> side{{u, v}};
            for (int k = 0; k < count; ++k) {
                twist = std::clamp(twist + (d.next() - 0.5) * max_twist, -max_twist, max_twist);
                u += len * std::sin(twist) * way, v += len * std::cos(twist) * way;
                side.push_back({u, v});
            }
            if (way < 0) nodes.assign(side.rbegin(), side.rend());
            else nodes.insert(nodes.end(), side.begin() + 1, side.end());
        }
        const double r = 0.5 * w;
        for (size_t s = 0; s + 1 < nodes.size(); ++s) {
            const auto a = nodes[s], b = nodes[s + 1];
            const double du = b[0] - a[0], dv = b[1] - a[1], l2 = du * du + dv * dv;
            const bool end0 = s == 0, end1 = s + 2 == nodes.size();
            fd.each(std::min(a[0], b[0]) - r, std::max(a[0], b[0]) + r, std::min(a[1], b[1]) - r, std::max(a[1], b[1]) + r,
                    [&](int x, int y, double u, double v) {
                        double t = l2 > 0 ? ((u - a[0]) * du + (v - a[1]) * dv) / l2 : 0;
                        // The strip's ends taper over its last half width.
                        double taper = 1;
                        if (end0 && t < 0) taper = std::max(0.0, 1 + t * std::sqrt(l2) / r);
                        if (end1 && t > 1) taper = std::max(0.0, 1 - (t - 1) * std::sqrt(l2) / r);
                        t = std::clamp(t, 0.0, 1.0);
                        const double q = std::hypot(u - a[0] - t * du, v - a[1] - t * dv) / r;
                        if (q >= 1 || taper <= 0) return;
                        fd.put(x, y, ht * std::sqrt(1 - q * q) * taper, bright);
                    });
        }
    }
}

uint8_t byte(double v) { return uint8_t(std::lround(std::clamp(v, 0.0, 1.0) * 255)); }

// Periodic value noise in [-1, 1]: a hashed lattice of `period` x `period` points over the
// patch, smoothstep-interpolated (the grain of the bark between its features).
double value_noise(uint64_t seed, double u, double v, int period) {
    const double x = u / kCells * period, y = v / kCells * period;
    const int x0 = int(std::floor(x)), y0 = int(std::floor(y));
    const double fx = x - x0, fy = y - y0;
    auto at = [&](int i, int j) {
        i = (i % period + period) % period, j = (j % period + period) % period;
        return double(splitmix64(seed ^ (uint64_t(j) * 7919u + uint64_t(i)) * 0x9E3779B97F4A7C15ull) >> 11) * 0x1.0p-52 - 1;
    };
    const double sx = fx * fx * (3 - 2 * fx), sy = fy * fy * (3 - 2 * fy);
    const double a = at(x0, y0) + sx * (at(x0 + 1, y0) - at(x0, y0));
    const double b = at(x0, y0 + 1) + sx * (at(x0 + 1, y0 + 1) - at(x0, y0 + 1));
    return a + sy * (b - a);
}

// Grain: two octaves, finer along the stem's cross direction than along it (bark's
// fibres run with the stem).
double grain(uint64_t seed, double u, double v) {
    return 0.65 * value_noise(seed, u, v * 0.25, 64) + 0.35 * value_noise(seed + 1, u, v * 0.25, 128);
}

}  // namespace

BarkMaps make_bark_maps(const bark::BarkParams& p, int resolution) {
    if (resolution < 16 || resolution > 4096) throw std::invalid_argument("bark maps: resolution outside [16, 4096]");
    const int n = resolution;
    Field fd{n, double(kCells) / n, std::vector<float>(size_t(n) * n, 0.0f), std::vector<float>(size_t(n) * n, 1.0f)};
    BarkMaps out;
    out.size = n;
    out.period = kCells * p.sample_spacing;
    for (int cell = 0; cell < kCells * kCells; ++cell) {
        Draws d(p.seed, cell, 0xBA4C);
        if (d.next() >= p.density) continue;
        ++out.features;
        const double cu = cell % kCells + 0.5 + 0.5 * (d.next() - 0.5), cv = cell / kCells + 0.5 + 0.5 * (d.next() - 0.5);
        const double bright = 1 + p.jitter * (2 * d.next() - 1);
        if (p.type == bark::BarkType::spotted) spot(fd, p, cu, cv, bright);
        else ribbon(fd, p, cu, cv, bright, d);
    }
    // The grain between and on the features: small against the features (3% of the
    // tallest), so the features keep their shapes.
    float top = 1e-6f;
    for (float h : fd.h) top = std::max(top, h);
    std::vector<float> tone(size_t(n) * n);
    for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
            const size_t i = size_t(y) * size_t(n) + size_t(x);
            const double g = grain(p.seed ^ 0x6A41Eull, (x + 0.5) * fd.texel, (y + 0.5) * fd.texel);
            fd.h[i] = float(std::max(0.0, fd.h[i] + 0.03 * top * (g + 1)));
            tone[i] = float(1 + 0.07 * g);
        }
    out.height = fd.h;

    // Occlusion: the depth below the mean height over about a cell (a periodic box blur,
    // separable), relative to the tallest feature.
    const int rad = std::max(1, n / kCells / 2);
    std::vector<float> tmp(size_t(n) * n), mean(size_t(n) * n);
    auto at = [n](int x, int y) { return size_t((y % n + n) % n) * size_t(n) + size_t((x % n + n) % n); };
    mean = fd.h;
    for (int pass = 0; pass < 2; ++pass) {  // two box passes: a tent, without square halos
        for (int y = 0; y < n; ++y) {
            double s = 0;
            for (int k = -rad; k <= rad; ++k) s += mean[at(k, y)];
            for (int x = 0; x < n; ++x) {
                tmp[at(x, y)] = float(s / (2 * rad + 1));
                s += mean[at(x + rad + 1, y)] - mean[at(x - rad, y)];
            }
        }
        for (int x = 0; x < n; ++x) {
            double s = 0;
            for (int k = -rad; k <= rad; ++k) s += tmp[at(x, k)];
            for (int y = 0; y < n; ++y) {
                mean[at(x, y)] = float(s / (2 * rad + 1));
                s += tmp[at(x, y + rad + 1)] - tmp[at(x, y - rad)];
            }
        }
    }
    float hmax = 1e-6f;
    for (float h : fd.h) hmax = std::max(hmax, h);

    out.base_color.resize(3 * size_t(n) * n);
    out.normal.resize(3 * size_t(n) * n);
    out.orm.resize(3 * size_t(n) * n);
    const double inv2t = 1 / (2 * fd.texel);
    const double bg[3] = {p.background.r / 255.0, p.background.g / 255.0, p.background.b / 255.0};
    const double fg[3] = {p.feature.r / 255.0, p.feature.g / 255.0, p.feature.b / 255.0};
    for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
            const size_t i = at(x, y);
            const double gu = (fd.h[at(x + 1, y)] - fd.h[at(x - 1, y)]) * inv2t;
            const double gv = (fd.h[at(x, y + 1)] - fd.h[at(x, y - 1)]) * inv2t;
            const double nl = std::sqrt(gu * gu + gv * gv + 1);
            out.normal[3 * i] = byte(0.5 + 0.5 * (-gu / nl));
            out.normal[3 * i + 1] = byte(0.5 + 0.5 * (-gv / nl));
            out.normal[3 * i + 2] = byte(0.5 + 0.5 * (1 / nl));
            const double depth = std::max(0.0, double(mean[i]) - fd.h[i]) / hmax;
            const double ao = 1 - 0.55 * std::clamp(2 * depth, 0.0, 1.0);
            const double t = std::clamp((fd.h[i] - 0.06 * hmax) / (0.08 * hmax), 0.0, 1.0);  // on a feature
            const double s = t * t * (3 - 2 * t);
            for (int c = 0; c < 3; ++c)
                out.base_color[3 * i + size_t(c)] =
                    byte((bg[c] * (1 - s) + fg[c] * fd.bright[i] * s) * tone[i] * (0.55 + 0.45 * ao));
            out.orm[3 * i] = byte(ao);
            out.orm[3 * i + 1] = byte(0.92 - 0.14 * s);
            out.orm[3 * i + 2] = 0;
        }
    return out;
}

}  // namespace cambium::material

// bench_twigs: how thin a twig the field's surface holds (issue 24 part 1), the measurement
// behind mesh::kTubeRadiusVoxels (mesh/twigs.hpp, docs/spec.md "Twigs").
//
//   bench_twigs [--voxel H]
//
// A trunk (radius 8 H) carries one lateral twig of base radius q H (tip 0.8 q H), 60 H
// long; for q from 0.35 to 3, at four sub-voxel shifts of the whole tree and three twig
// directions (two slanted to the grid, one along it), the tree is meshed with "twigs":
// "implicit", as the default half-voxel surface and as the uniform contour, and the twig's
// part of the uniform contour (the vertices nearest the twig's axis between 25 % and 90 % of
// its length, away from the trunk) is measured against the twig:
//   components  of the whole mesh, default / uniform (1: the twig is attached)
//   present     fraction of H-long slices of the twig with surface vertices in them (< 1: it
//               breaks or disappears)
//   radius      the vertices' distance to the axis over the twig's radius there: median,
//               and the largest deviation |d / r - 1| (p95)
//   slices      the spread of the slices' median radius (max / min): beads where > 1
// Figures only, no assertions.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "engine/engine.hpp"
#include "support/mesh_check.hpp"

using namespace cambium;
using nlohmann::json;

namespace {

using V = std::array<double, 3>;

double seg_t(const V& p, const V& a, const V& b) {
    V ab{b[0] - a[0], b[1] - a[1], b[2] - a[2]}, ap{p[0] - a[0], p[1] - a[1], p[2] - a[2]};
    const double l2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
    return std::clamp((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / l2, 0.0, 1.0);
}
double seg_dist(const V& p, const V& a, const V& b, double* t_out = nullptr) {
    const double t = seg_t(p, a, b);
    if (t_out) *t_out = t;
    double d2 = 0;
    for (int k = 0; k < 3; ++k) {
        const double c = a[k] + t * (b[k] - a[k]) - p[k];
        d2 += c * c;
    }
    return std::sqrt(d2);
}
double quantile(std::vector<double> v, double q) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    return v[std::min(v.size() - 1, size_t(q * double(v.size())))];
}

struct Figures {
    size_t components = 0;
    double present = 0, median = 0, p95 = 0, spread = 0;
};

Figures measure(const Engine& eng, double h, double q, const V& dir, double shift, double max_error) {
    const double R = 8 * h, L = 40 * h, l = 60 * h, rb = q * h, rt = 0.8 * q * h;
    const V o{shift, 0.5 * shift, 0.25 * shift};
    const V ts{o[0], o[1], o[2]}, te{o[0], o[1], o[2] + L};
    const V ls{o[0], o[1], o[2] + 0.5 * L};
    const V le{ls[0] + l * dir[0], ls[1] + l * dir[1], ls[2] + l * dir[2]};
    json doc = {{"skeleton",
                 {{"internodes",
                   {{{"id", 0}, {"parent", nullptr}, {"start", ts}, {"end", te}, {"base_radius", R}, {"tip_radius", R}},
                    {{"id", 1}, {"parent", 0}, {"start", ls}, {"end", le}, {"base_radius", rb}, {"tip_radius", rt}}}}}},
                {"model", {{"type", "blobtree"}}},
                {"mesh", {{"voxel_size", h}, {"twigs", "implicit"}, {"max_error", max_error}}}};
    const RunResult r = eng.run_text(doc.dump(), {});
    const TriMesh& m = r.mesh().geometry;
    Figures f;
    f.components = test::check_mesh(m).components;
    constexpr double t0 = 0.25, t1 = 0.9;  // clear of the junction's blend and of the rounded tip
    const int slices = int(std::floor((t1 - t0) * l / h));
    std::vector<std::vector<double>> in(static_cast<size_t>(slices));
    std::vector<double> rel;
    for (size_t v = 0; v < m.vertex_count(); ++v) {
        const V p{m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]};
        double t = 0;
        const double d = seg_dist(p, ls, le, &t);
        if (t < t0 || t > t1) continue;
        if (seg_dist(p, ts, te) < R + 3 * h) continue;
        if (d > 3 * rb + 2 * h) continue;  // not this twig's
        const double r_t = rb + t * (rt - rb);
        const int s = std::min(slices - 1, int((t - t0) * l / h));
        in[size_t(s)].push_back(d / r_t);
        rel.push_back(d / r_t);
    }
    int hit = 0;
    double lo = 1e300, hi = 0;
    for (auto& s : in) {
        if (s.empty()) continue;
        ++hit;
        const double med = quantile(s, 0.5);
        lo = std::min(lo, med);
        hi = std::max(hi, med);
    }
    f.present = double(hit) / double(slices);
    f.median = quantile(rel, 0.5);
    std::vector<double> dev;
    for (double x : rel) dev.push_back(std::fabs(x - 1));
    f.p95 = quantile(dev, 0.95);
    f.spread = hit ? hi / lo : 0;
    return f;
}

}  // namespace

int main(int argc, char** argv) {
    double h = 0.01;
    for (int i = 1; i < argc; ++i)
        if (!std::strcmp(argv[i], "--voxel") && i + 1 < argc) h = std::atof(argv[++i]);
    auto eng = Engine::create_default();
    const std::vector<double> qs = {0.35, 0.5, 0.75, 1.0, 1.1, 1.25, 1.4, 1.5, 1.75, 2.0, 3.0};
    const std::vector<std::pair<const char*, V>> dirs = {
        {"slanted", {0.62, 0.41, 0.67}}, {"diagonal", {1.0, 1.0, 1.0}}, {"along x", {1.0, 0.0, 0.0}}};
    std::printf("voxel %g; per q (twig base radius / voxel), over 4 shifts: worst components of the default "
                "(half-voxel) surface and of the uniform contour; on the uniform contour: worst present, median "
                "radius (range), worst p95 |d/r - 1|, worst slice spread\n", h);
    for (const auto& [name, d0] : dirs) {
        const double n = std::sqrt(d0[0] * d0[0] + d0[1] * d0[1] + d0[2] * d0[2]);
        const V d{d0[0] / n, d0[1] / n, d0[2] / n};
        std::printf("%s:\n", name);
        for (double q : qs) {
            size_t comp = 0, comp_default = 0;
            double present = 1, med_lo = 1e300, med_hi = 0, p95 = 0, spread = 0;
            for (double shift : {0.0, 0.23 * h, 0.5 * h, 0.71 * h}) {
                comp_default = std::max(comp_default, measure(*eng, h, q, d, shift, h / 2).components);
                const Figures f = measure(*eng, h, q, d, shift, 0.0);
                comp = std::max(comp, f.components);
                present = std::min(present, f.present);
                med_lo = std::min(med_lo, f.median);
                med_hi = std::max(med_hi, f.median);
                p95 = std::max(p95, f.p95);
                spread = std::max(spread, f.spread);
            }
            std::printf("  q %.2f: components %zu / %zu  present %.2f  radius median %.2f-%.2f  p95 dev %.2f  spread %.2f\n",
                        q, comp_default, comp, present, med_lo, med_hi, p95, spread);
        }
    }
    return 0;
}

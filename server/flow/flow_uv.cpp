#include "flow/flow_uv.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <unordered_map>

#include <tbb/parallel_for.h>

namespace cambium::flow {
namespace {

struct Seg {
    float a[3], b[3];
    float ua, ub, va, vb;
    uint32_t particle;
};

struct Hit {
    float d2 = INFINITY;
    float u = 0, v = 0;
    uint32_t particle = UINT32_MAX;
};

int64_t cell_key(int x, int y, int z) {
    return (int64_t(x) & 0x1FFFFF) | ((int64_t(y) & 0x1FFFFF) << 21) | ((int64_t(z) & 0x1FFFFF) << 42);
}

float wrap_near(float u, float ref) {  // u moved by +-1 to within 0.5 of ref
    while (u - ref > 0.5f) u -= 1;
    while (ref - u > 0.5f) u += 1;
    return u;
}

float frac1(float u) { return u - std::floor(u); }

}  // namespace

std::vector<float> flow_texcoords(const TriMesh& mesh, const FlowResult& flow, double search, double within,
                                  UvStats* stats) {
    std::vector<Seg> segs;
    for (const Trail& t : flow.trails)
        for (size_t k = 0; k + 1 < t.points.size(); ++k) {
            const TrailPoint &p = t.points[k], &q = t.points[k + 1];
            // across a relink too: u is the particle's own, continuous along its trail
            // (flow.hpp TrailPoint::u); skipping those segments left a band a trail step
            // high round the trunk where v stood still and the bark map stretched
            Seg s{{p.x, p.y, p.z}, {q.x, q.y, q.z}, p.u, wrap_near(q.u, p.u), p.v, q.v, t.particle};
            segs.push_back(s);
        }
    const float cell = float(search);
    std::unordered_map<int64_t, std::vector<uint32_t>> grid;
    grid.reserve(segs.size() * 2);
    for (uint32_t i = 0; i < segs.size(); ++i) {
        const Seg& s = segs[i];
        int lo[3], hi[3];
        for (int k = 0; k < 3; ++k) {
            lo[k] = int(std::floor(std::min(s.a[k], s.b[k]) / cell));
            hi[k] = int(std::floor(std::max(s.a[k], s.b[k]) / cell));
        }
        for (int x = lo[0]; x <= hi[0]; ++x)
            for (int y = lo[1]; y <= hi[1]; ++y)
                for (int z = lo[2]; z <= hi[2]; ++z) grid[cell_key(x, y, z)].push_back(i);
    }

    const size_t nv = mesh.vertex_count();
    std::vector<float> uv(2 * nv, 0.0f);
    std::vector<float> dist(nv, INFINITY);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nv, 1024), [&](const tbb::blocked_range<size_t>& r) {
        for (size_t v = r.begin(); v != r.end(); ++v) {
            const float* p = mesh.positions.data() + 3 * v;
            const int c[3] = {int(std::floor(p[0] / cell)), int(std::floor(p[1] / cell)), int(std::floor(p[2] / cell))};
            Hit best, second;  // nearest, and nearest of another particle
            for (int ring = 1; ring <= 8 && best.particle == UINT32_MAX; ring *= 2) {
                for (int x = c[0] - ring; x <= c[0] + ring; ++x)
                    for (int y = c[1] - ring; y <= c[1] + ring; ++y)
                        for (int z = c[2] - ring; z <= c[2] + ring; ++z) {
                            const auto it = grid.find(cell_key(x, y, z));
                            if (it == grid.end()) continue;
                            for (uint32_t i : it->second) {
                                const Seg& s = segs[i];
                                float e[3], w[3], ee = 0, we = 0;
                                for (int k = 0; k < 3; ++k) {
                                    e[k] = s.b[k] - s.a[k];
                                    w[k] = p[k] - s.a[k];
                                    ee += e[k] * e[k];
                                    we += w[k] * e[k];
                                }
                                const float t = ee > 0 ? std::clamp(we / ee, 0.0f, 1.0f) : 0.0f;
                                float d2 = 0;
                                for (int k = 0; k < 3; ++k) {
                                    const float dk = w[k] - t * e[k];
                                    d2 += dk * dk;
                                }
                                Hit h{d2, s.ua + t * (s.ub - s.ua), s.va + t * (s.vb - s.va), s.particle};
                                if (h.d2 < best.d2) {
                                    if (best.particle != h.particle) second = best;
                                    best = h;
                                } else if (h.particle != best.particle && h.d2 < second.d2) {
                                    second = h;
                                }
                            }
                        }
            }
            if (best.particle == UINT32_MAX) continue;
            float u = best.u, vv = best.v;
            if (second.particle != UINT32_MAX) {
                const float w1 = 1.0f / (std::sqrt(best.d2) + 1e-6f), w2 = 1.0f / (std::sqrt(second.d2) + 1e-6f);
                vv = (w1 * best.v + w2 * second.v) / (w1 + w2);
                const float u2 = wrap_near(second.u, best.u);
                if (std::fabs(u2 - best.u) < 0.25f) u = (w1 * best.u + w2 * u2) / (w1 + w2);
            }
            uv[2 * v] = frac1(u);
            uv[2 * v + 1] = vv;
            dist[v] = std::sqrt(best.d2);
        }
    });
    if (stats) {
        stats->vertices = nv;
        stats->within = within;
        stats->covered = stats->unassigned = 0;
        stats->max_distance = 0;
        for (size_t v = 0; v < nv; ++v) {
            if (!std::isfinite(dist[v])) {
                ++stats->unassigned;
                continue;
            }
            stats->covered += dist[v] <= within;
            stats->max_distance = std::max(stats->max_distance, double(dist[v]));
        }
    }
    return uv;
}

}  // namespace cambium::flow

namespace cambium::flow {

UvDistortion uv_distortion(const TriMesh& mesh, const std::vector<float>& uv, double u_period, double seam) {
    UvDistortion d;
    d.triangles = mesh.triangle_count();
    if (uv.size() != 2 * mesh.vertex_count()) return d;
    struct Tri {
        double aniso, stretch;
        int sign;
    };
    std::vector<Tri> tris;
    tris.reserve(d.triangles);
    for (size_t t = 0; t < d.triangles; ++t) {
        const uint32_t* ix = mesh.indices.data() + 3 * t;
        double P[3][3], U[3], V[3];
        for (int k = 0; k < 3; ++k) {
            for (int j = 0; j < 3; ++j) P[k][j] = mesh.positions[3 * ix[k] + j];
            U[k] = uv[2 * ix[k]];
            V[k] = uv[2 * ix[k] + 1];
        }
        // u circularly next to the first vertex's, then to world units
        double span = 0;
        for (int k = 1; k < 3; ++k) {
            while (U[k] - U[0] > 0.5) U[k] -= 1;
            while (U[0] - U[k] > 0.5) U[k] += 1;
        }
        span = std::max({U[0], U[1], U[2]}) - std::min({U[0], U[1], U[2]});
        if (span > seam) {
            ++d.seams;
            continue;
        }
        for (double& u : U) u *= u_period;
        const double du1 = U[1] - U[0], dv1 = V[1] - V[0], du2 = U[2] - U[0], dv2 = V[2] - V[0];
        const double det = du1 * dv2 - du2 * dv1;  // twice the signed uv area
        double e1[3], e2[3], n[3];
        for (int j = 0; j < 3; ++j) e1[j] = P[1][j] - P[0][j], e2[j] = P[2][j] - P[0][j];
        n[0] = e1[1] * e2[2] - e1[2] * e2[1];
        n[1] = e1[2] * e2[0] - e1[0] * e2[2];
        n[2] = e1[0] * e2[1] - e1[1] * e2[0];
        const double area2 = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        if (!(std::fabs(det) > 1e-12 * area2) || area2 == 0) {
            ++d.degenerate;
            continue;
        }
        // J = [Su Sv]: Su = (e1 dv2 - e2 dv1) / det, Sv = (e2 du1 - e1 du2) / det
        double Su[3], Sv[3];
        for (int j = 0; j < 3; ++j) {
            Su[j] = (e1[j] * dv2 - e2[j] * dv1) / det;
            Sv[j] = (e2[j] * du1 - e1[j] * du2) / det;
        }
        const double a = Su[0] * Su[0] + Su[1] * Su[1] + Su[2] * Su[2];
        const double b = Su[0] * Sv[0] + Su[1] * Sv[1] + Su[2] * Sv[2];
        const double c = Sv[0] * Sv[0] + Sv[1] * Sv[1] + Sv[2] * Sv[2];
        const double disc = std::sqrt(std::max(0.0, (a - c) * (a - c) + 4 * b * b));
        const double s1 = std::sqrt(std::max(0.0, 0.5 * (a + c + disc)));
        const double s2 = std::sqrt(std::max(0.0, 0.5 * (a + c - disc)));
        if (!(s2 > 0)) {
            ++d.degenerate;
            continue;
        }
        tris.push_back({s1 / s2, std::sqrt(s1 * s2), det > 0 ? 1 : -1});
    }
    // the majority orientation is the texture's; the rest are folds
    long sum = 0;
    for (const Tri& t : tris) sum += t.sign;
    const int major = sum >= 0 ? 1 : -1;
    std::vector<double> an, st;
    for (const Tri& t : tris) {
        if (t.sign != major) {
            ++d.flipped;
            continue;
        }
        an.push_back(t.aniso);
        st.push_back(t.stretch);
    }
    d.measured = an.size();
    auto pct = [](std::vector<double>& x, double q) {
        if (x.empty()) return 0.0;
        const size_t k = std::min(x.size() - 1, size_t(q * double(x.size() - 1) + 0.5));
        std::nth_element(x.begin(), x.begin() + long(k), x.end());
        return x[k];
    };
    d.anisotropy_median = pct(an, 0.5);
    d.anisotropy_p90 = pct(an, 0.9);
    d.stretch_median = pct(st, 0.5);
    d.stretch_p10 = pct(st, 0.1);
    d.stretch_p90 = pct(st, 0.9);
    return d;
}

}  // namespace cambium::flow

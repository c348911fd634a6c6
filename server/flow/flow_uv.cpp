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
            if (p.loop != q.loop) continue;  // a relink between them: u's seam moved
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

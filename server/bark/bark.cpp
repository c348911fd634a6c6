// Geometric bark: see bark.hpp.
#include "core/splitmix.hpp"
#include "bark/bark.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <cassert>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

#include "bark/field4.hpp"
#include "flow/flow_host.hpp"

namespace cambium::bark {
namespace {

using V3 = std::array<double, 3>;

V3 add(const V3& a, const V3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
V3 sub(const V3& a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
V3 mul(const V3& a, double s) { return {a[0] * s, a[1] * s, a[2] * s}; }
double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
V3 cross(const V3& a, const V3& b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double norm(const V3& a) { return std::sqrt(dot(a, a)); }
V3 unit(const V3& a, const V3& fallback) {
    const double n = norm(a);
    return n > 1e-30 ? mul(a, 1 / n) : fallback;
}
V3 pt(const flow::TrailPoint& p) { return {p.x, p.y, p.z}; }

uint64_t hash3(uint64_t seed, uint64_t trail, uint64_t point, uint64_t salt = 0) {
    return splitmix64(splitmix64(splitmix64(seed ^ (salt * 0xD1B54A32D192ED03ull)) ^ trail) ^ point);
}
double u01(uint64_t h) { return double(h >> 11) * (1.0 / 9007199254740992.0); }

// Value noise in [-1, 1] over unbounded 3D space: a hashed lattice of cell `cell` (no
// wrap-around, so no period), smoothstep-interpolated between its 8 corners.
double value_noise3(uint64_t seed, const V3& x, double cell) {
    const double p[3] = {x[0] / cell, x[1] / cell, x[2] / cell};
    int64_t i0[3];
    double f[3];
    for (int k = 0; k < 3; ++k) {
        i0[k] = int64_t(std::floor(p[k]));
        const double t = p[k] - double(i0[k]);
        f[k] = t * t * (3 - 2 * t);
    }
    double out = 0;
    for (int c = 0; c < 8; ++c) {
        double w = 1;
        uint64_t h = seed;
        for (int k = 0; k < 3; ++k) {
            const int b = (c >> k) & 1;
            w *= b ? f[k] : 1 - f[k];
            h = splitmix64(h ^ uint64_t(i0[k] + b));
        }
        out += w * (2 * u01(h) - 1);
    }
    return out;
}
// The background's brightness at x: 1 + jitter x two octaves of value noise at cells of
// 2.3 and 0.83 sample spacings (incommensurate, and neither a multiple of the sample
// lattice), so the background's shade varies smoothly over the bark with no period and
// overlapping quads agree where they overlap.
double background_bright(const BarkParams& P, const V3& x, double spacing) {
    const double g = 0.65 * value_noise3(P.seed ^ 0xBAC6ull, x, 2.3 * spacing) +
                     0.35 * value_noise3(P.seed ^ 0x6A41Eull, x, 0.83 * spacing);
    return 1 + P.jitter * std::clamp(1.6 * g, -1.0, 1.0);
}

// Small deterministic stream for one feature.
struct Rng {
    uint64_t s;
    double next() {
        s = splitmix64(s);
        return u01(s);
    }
};

// The nominal radius at fraction t of a term's segment (s2 = 1: a CB_PAIR's child cone):
// the cone slot's radius at the base plus its slope (CONE, CB_CONE, CB_PAIR); 0 for other
// terms.
double cone_radius(const model::FieldProgram& prog, const model::PrimBounds& b, int s2, double t) {
    const bool pair = b.opcode == CM_OP_CB_PAIR;
    if (!(b.opcode == CM_OP_CONE || b.opcode == CM_OP_CB_CONE || pair) || (s2 && !pair)) return 0;
    const size_t o = size_t(b.slot + uint32_t(s2)) * CM_PRIM_STRIDE;
    if (o + CM_PRIM_STRIDE > prog.prims.size()) return 0;
    return double(prog.prims[o + CM_CONE_R0]) + double(prog.prims[o + CM_CONE_DR]) * t;
}

// The program's output and gradient on the host (server/flow's stencil over cell lists).
struct Field {
    const model::FieldProgram& prog;
    flow::TermCells cells;
    float eps, band;
    double margin;
    uint64_t id;  // unique per Field: the key of the thread-local row cache
    Field(const model::FieldProgram& p, double scale)
        : prog(p), eps(float(2e-3 * scale)), band(float(0.3 * scale)), margin(0.05 * scale) {
        static std::atomic<uint64_t> next{0};
        id = ++next;
        cells = flow::index_terms(p, 0.3 * scale, margin, band);
        for (size_t i = 0; i < p.bounds.size(); ++i) {
            const uint32_t sl = p.bounds[i].slot;
            if (sl >= slot_term.size()) slot_term.resize(sl + 1, -1);
            slot_term[sl] = int32_t(i);
        }
    }
    std::vector<int32_t> slot_term;  // term index of each term's first slot, else -1
    // The local branch axis at x: the unit direction (base to tip) of the skeletal cone,
    // among the terms x's cell lists, whose nominal surface is nearest: the least distance
    // to its segment less its radius there (CONE, CB_CONE, and both cones of a CB_PAIR;
    // other terms by the distance to their segment alone). Nearest by its surface, not its
    // segment: on the parent's bark beside a junction the lateral's axis (which starts on
    // the parent's) is nearer than the parent's. False when x's cell lists no term.
    bool branch_axis(const V3& x, V3& out) const {
        // x's own row, not the thread's cached one (which lists the terms of a nearby cell:
        // the same field values, but not the same candidates, so the result would depend
        // on what the thread evaluated before)
        const uint32_t r = cells.row(float(x[0]), float(x[1]), float(x[2]));
        double best = 1e300;
        for (uint32_t k = cells.begin[r]; k < cells.begin[r + 1]; ++k) {
            const uint32_t sl = cells.list[k];
            if (sl >= slot_term.size() || slot_term[sl] < 0) continue;
            const model::PrimBounds& b = prog.bounds[size_t(slot_term[sl])];
            for (int s2 = 0; s2 < 2; ++s2) {
                const V3 a = s2 ? b.a2 : b.a, e = sub(s2 ? b.b2 : b.b, a);
                const double l2 = dot(e, e);
                if (!(l2 > 0)) continue;
                const double t = std::clamp(dot(sub(x, a), e) / l2, 0.0, 1.0);
                const double d = norm(sub(x, add(a, mul(e, t)))) - cone_radius(prog, b, s2, t);
                if (d < best) {
                    best = d;
                    out = mul(e, 1 / std::sqrt(l2));
                }
            }
        }
        return best < 1e300;
    }
    // The cell-list row to evaluate at x (and its +eps offsets) with: the thread's last row
    // while x lies in that row's cell grown by margin - 2 eps, else x's own row (then
    // cached). A row lists, in term order, every term whose box reaches its cell grown by
    // the margin, so any point within the margin sees the same non-zero (summed) or
    // below-band (min) terms in the same order as with its own row: the same values. Saves
    // the binary search over the cells for the many evaluations a ribbon makes close by.
    uint32_t row(float x, float y, float z) const {
        struct Cache {
            uint64_t id = 0;
            float lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
            uint32_t r = 0;
        };
        static thread_local Cache c;
        if (c.id == id && x >= c.lo[0] && x <= c.hi[0] && y >= c.lo[1] && y <= c.hi[1] && z >= c.lo[2] &&
            z <= c.hi[2])
            return c.r;
        c.r = cells.row(x, y, z);
        const double cs = cells.cell, grow = margin - 2.0 * eps;
        const float p[3] = {x, y, z};
        for (int k = 0; k < 3; ++k) {
            const double a = std::floor(p[k] / cs);
            c.lo[k] = float(a * cs - grow);
            c.hi[k] = float((a + 1) * cs + grow);
        }
        c.id = id;
        return c.r;
    }
    // Output at x (the cell lists of x's cell).
    double value(const V3& x) const {
        const float px = float(x[0]), py = float(x[1]), pz = float(x[2]);
        const uint32_t r = row(px, py, pz);
        return kern::program_field(px, py, pz, prog.prims.data(), cells.list.data(), cells.begin[r],
                                   cells.begin[r + 1], prog.combine, band);
    }
    // Output and gradient at x (forward differences: the point and its three offsets in one
    // four-lane pass, field4.hpp; the cells' margin covers the offsets).
    double eval(const V3& x, V3& g) const {
        const float px = float(x[0]), py = float(x[1]), pz = float(x[2]);
        const uint32_t r = row(px, py, pz);
        const lanes4::V4 f = lanes4::program_field_4(lanes4::V4(px, px + eps, px, px), lanes4::V4(py, py, py + eps, py),
                                                     lanes4::V4(pz, pz, pz, pz + eps), prog.prims.data(),
                                                     cells.list.data(), cells.begin[r], cells.begin[r + 1],
                                                     prog.combine, band);
        g = {(f[1] - f[0]) / eps, (f[2] - f[0]) / eps, (f[3] - f[0]) / eps};
        return f[0];
    }
    // Signed distance estimate f / |g| and the unit normal.
    double distance(const V3& x, V3& n) const {
        V3 g;
        const double f = eval(x, g);
        const double gn = norm(g);
        n = gn > 0 ? mul(g, 1 / gn) : V3{0, 0, 1};
        return gn > 0 ? f / gn : 1e30;
    }
    // Newton steps onto the surface along the gradient.
    V3 project(V3 x, int iters = 3) const {
        for (int k = 0; k < iters; ++k) {
            V3 g;
            const double f = eval(x, g);
            const double g2 = dot(g, g);
            if (!(g2 > 0)) break;
            x = sub(x, mul(g, f / g2));
        }
        return x;
    }
    // Up to `iters` Newton steps onto the surface, stopping once |f| / |g| < tol; n = the
    // unit normal at the point returned.
    V3 project_n(V3 x, int iters, V3& n, double tol = 0) const {
        for (int k = 0;; ++k) {
            V3 g;
            const double f = eval(x, g);
            const double g2 = dot(g, g);
            n = g2 > 0 ? mul(g, 1 / std::sqrt(g2)) : V3{0, 0, 1};
            if (k == iters || !(g2 > 0) || std::fabs(f) < tol * std::sqrt(g2)) break;
            x = sub(x, mul(g, f / g2));
        }
        return x;
    }
    // x itself when it is outside (or on) the surface, else x moved out onto it.
    V3 outside(const V3& x) const { return value(x) >= 0 ? x : project(x, 2); }
    // outside() of four points at once: one four-lane pass when they share a cell (the
    // same terms, so the same values as value()), else one by one.
    void outside4(V3 (&x)[4]) const {
        float p[4][3];
        uint32_t r[4];
        for (int k = 0; k < 4; ++k) {
            for (int c = 0; c < 3; ++c) p[k][c] = float(x[k][c]);
            r[k] = row(p[k][0], p[k][1], p[k][2]);
        }
        if (r[0] != r[1] || r[0] != r[2] || r[0] != r[3]) {
            for (auto& y : x) y = outside(y);
            return;
        }
        const lanes4::V4 f = lanes4::program_field_4(lanes4::V4(p[0][0], p[1][0], p[2][0], p[3][0]),
                                                     lanes4::V4(p[0][1], p[1][1], p[2][1], p[3][1]),
                                                     lanes4::V4(p[0][2], p[1][2], p[2][2], p[3][2]), prog.prims.data(),
                                                     cells.list.data(), cells.begin[r[0]], cells.begin[r[0] + 1],
                                                     prog.combine, band);
        for (int k = 0; k < 4; ++k)
            if (!(double(f[k]) >= 0)) x[k] = project(x[k], 2);
    }
};

// Uniform hash grid over points (sorted (key, index) pairs).
struct Grid {
    double cell = 1;
    std::vector<uint64_t> keys;
    std::vector<uint32_t> begin, items;
    static uint64_t key(int64_t a, int64_t b, int64_t c) {
        const uint64_t m = (1ull << 21) - 1;
        return (uint64_t(a + (1 << 20)) & m) << 42 | (uint64_t(b + (1 << 20)) & m) << 21 | (uint64_t(c + (1 << 20)) & m);
    }
    void build(const std::vector<V3>& pts, double c) {
        cell = c;
        std::vector<std::pair<uint64_t, uint32_t>> kv(pts.size());
        for (size_t i = 0; i < pts.size(); ++i)
            kv[i] = {key(int64_t(std::floor(pts[i][0] / c)), int64_t(std::floor(pts[i][1] / c)),
                         int64_t(std::floor(pts[i][2] / c))),
                     uint32_t(i)};
        std::sort(kv.begin(), kv.end());
        for (size_t i = 0; i < kv.size(); ++i) {
            if (i == 0 || kv[i].first != kv[i - 1].first) {
                keys.push_back(kv[i].first);
                begin.push_back(uint32_t(i));
            }
            items.push_back(kv[i].second);
        }
        begin.push_back(uint32_t(kv.size()));
    }
    template <class F>
    void near(const V3& x, F f) const {
        const int64_t a = int64_t(std::floor(x[0] / cell)), b = int64_t(std::floor(x[1] / cell)),
                      c = int64_t(std::floor(x[2] / cell));
        // the three cells (i, j, c - 1..c + 1) have consecutive keys: one search per column
        for (int64_t i = a - 1; i <= a + 1; ++i)
            for (int64_t j = b - 1; j <= b + 1; ++j) {
                const uint64_t k0 = key(i, j, c - 1), k1 = key(i, j, c + 1);
                for (auto it = std::lower_bound(keys.begin(), keys.end(), k0); it != keys.end() && *it <= k1; ++it) {
                    const size_t r = size_t(it - keys.begin());
                    for (uint32_t q = begin[r]; q < begin[r + 1]; ++q) f(items[q]);
                }
            }
    }
};

struct Sample {
    uint32_t trail, point;
};

double flow_scale(const flow::FlowResult& flow) { return flow.stats.scale > 0 ? flow.stats.scale : 1.0; }

// Samples along each trail: its first point, then each point at least a gap from the
// last sample, the gaps drawn uniformly from [0.7, 1.2] x `spacing` (a hash of the trail
// and the sample's index: deterministic), so the samples, and the background quads and
// features on them, keep the spacing on average but do not make a lattice along the trail
// (whose period would show as tiles; docs/bark.md, NoPeriodAlongTheTrail).
std::vector<Sample> sample_trails(const flow::FlowResult& flow, double spacing) {
    std::vector<Sample> out;
    for (size_t t = 0; t < flow.trails.size(); ++t) {
        const auto& ps = flow.trails[t].points;
        if (ps.empty()) continue;
        out.push_back({uint32_t(t), 0});
        V3 last = pt(ps[0]);
        uint64_t k = 0;
        double gap = spacing * (0.7 + 0.5 * u01(hash3(0x5A3Bull, t, k, 3)));
        for (size_t j = 1; j < ps.size(); ++j) {
            const V3 p = pt(ps[j]);
            if (norm(sub(p, last)) >= gap) {
                out.push_back({uint32_t(t), uint32_t(j)});
                last = p;
                gap = spacing * (0.7 + 0.5 * u01(hash3(0x5A3Bull, t, ++k, 3)));
            }
        }
    }
    return out;
}

int spot_triangles(const BarkParams& p) { return p.spot_raise ? 3 * p.spot_sides : p.spot_sides; }
// The most triangles one ribbon can have, and the expected number (each way a uniform
// count in [ceil(m / 2), m] segments; trails' ends not counted).
int ribbon_triangles(const BarkParams& p) { return p.layers * (2 * p.ribbon_segments * 6 + 4); }
double ribbon_triangles_expected(const BarkParams& p) {
    const int m = p.ribbon_segments, mmin = (m + 1) / 2;
    return p.layers * (2 * 0.5 * (mmin + m) * 6 + 4);
}
int feature_triangles_max(const BarkParams& p) {
    return p.type == BarkType::spotted ? spot_triangles(p) : ribbon_triangles(p);
}
size_t estimate_for(size_t samples, const BarkParams& p) {
    const double per = p.type == BarkType::spotted ? spot_triangles(p) : ribbon_triangles_expected(p);
    return 2 * samples + size_t(std::ceil(double(samples) * p.density * per));
}

void check_params(const BarkParams& p) {
    assert(p.sample_spacing > 0 && p.overlap > 0 && p.max_gap > 0);
    assert(p.density >= 0 && p.density <= 1);
    assert(p.spot_sides >= 3 && p.spot_size > 0 && p.spot_height >= 0 && p.spot_elongation > 0);
    assert(p.spot_cover > 0 && p.spot_cover <= 1 && p.raise_fraction >= 0 && p.raise_fraction <= 1);
    assert(p.ribbon_width > 0 && p.ribbon_height >= 0 && p.ribbon_segments >= 1 && p.ribbon_segment > 0);
    assert(p.max_twist_deg >= 0 && p.max_twist_deg < 90 && p.layers >= 1);
    (void)p;
}

// Geometry of one sample's quad.
struct Quad {
    V3 c, n, a, s;
    double down, up, left, right;  // extents from c along -a, +a, -s, +s
};

// A ribbon layer's node as phase 2 leaves it: the four corners of its cross-section (BL,
// TL, TR, BR), and the unit normals of the segment to the next node's top strip and two
// walls (oriented as Part::quad orients them, flip: B and D swapped, bits 0-2).
// crease: bit s set where strip s (0 top, 1 left wall, 2 right wall) creases at this node
// (the two segments' normals more than kCreaseDeg apart): there the strip keeps a pair of
// vertices for each segment.
struct RibbonNode {
    float c[4][3];
    float fn[3][3];
    uint8_t flip, crease;
};
// A ribbon layer: nodes [first, first + count) of Part::rnodes, its vertex count,
// colours, the end caps' normals and flips.
struct RibbonLayer {
    uint32_t first, count, vertices;
    std::array<uint8_t, 3> top, wall;
    float cap_n[2][3];
    uint8_t cap_flip[2];
};
// A strip's adjacent segments share their edge's two vertices (normal: the unit sum of
// the two flat normals, so within kCreaseDeg / 2 of each) unless their normals are more
// than kCreaseDeg apart (a wall folding where a corner was pushed out of a crotch, say).
constexpr double kCreaseDeg = 30;
// A ribbon ends where the branch axis at a step's middle turns more than this from the
// axis at its start (the step crosses a crotch from one branch's cone to another's).
constexpr double kAxisTurnDeg = 15;
// Vertices and triangles of a ribbon layer of `nodes` nodes (K = nodes - 1 segments): the
// top strip and the two walls 2 per node each (6 (K + 1)), plus 2 per crease, the two caps
// 4 each; 6 K + 4 triangles.
size_t ribbon_layer_vertices(size_t nodes, size_t creases) { return 6 * nodes + 2 * creases + 8; }
size_t ribbon_layer_triangles(size_t nodes) { return 6 * (nodes - 1) + 4; }

// Output buffer of one chunk of samples: spots as finished vertices and triangles,
// ribbons as layers (written out by emit_ribbon straight into the mesh).
struct Part {
    std::vector<RibbonLayer> layers;
    std::vector<RibbonNode> rnodes;
    size_t ribbon_vertices = 0;
    std::vector<float> pos, nrm;
    std::vector<uint8_t> rgb;
    std::vector<BarkFeature> features;  // first_triangle relative to the part's features
    std::vector<float> nodes;
    size_t tris = 0;
    double max_aspect = 0, max_twist = 0;
    size_t clamped = 0, decorated = 0;
    std::vector<uint32_t> idx;  // triangles, indices local to the part
    uint32_t vertex(const V3& x, const V3& n, const std::array<uint8_t, 3>& c) {
        for (int k = 0; k < 3; ++k) {
            pos.push_back(float(x[k]));
            nrm.push_back(float(n[k]));
            rgb.push_back(c[k]);
        }
        return uint32_t(pos.size() / 3 - 1);
    }
    // A flat triangle facing `want` (its winding flipped if needed), its own 3 vertices.
    void tri(V3 A, V3 B, V3 C, const V3& want, const std::array<uint8_t, 3>& col) {
        V3 fn = cross(sub(B, A), sub(C, A));
        if (dot(fn, want) < 0) {
            std::swap(B, C);
            fn = mul(fn, -1);
        }
        fn = unit(fn, want);
        idx.push_back(vertex(A, fn, col));
        idx.push_back(vertex(B, fn, col));
        idx.push_back(vertex(C, fn, col));
        ++tris;
    }
    // A flat quadrilateral A B C D facing `want`: 4 vertices with the normal of its two
    // triangles' sum, triangles (A B C), (A C D) in the winding that faces `want`.
    void quad(V3 A, V3 B, const V3& C, V3 D, const V3& want, const std::array<uint8_t, 3>& col) {
        V3 fn = add(cross(sub(B, A), sub(C, A)), cross(sub(C, A), sub(D, A)));
        if (dot(fn, want) < 0) {
            std::swap(B, D);
            fn = mul(fn, -1);
        }
        fn = unit(fn, want);
        const uint32_t a = vertex(A, fn, col), b = vertex(B, fn, col), c = vertex(C, fn, col), d = vertex(D, fn, col);
        for (uint32_t v : {a, b, c, a, c, d}) idx.push_back(v);
        tris += 2;
    }
    size_t vertex_count() const { return pos.size() / 3 + ribbon_vertices; }
};

// The unit normal of the flat quadrilateral A B C D and whether it faces away from `want`
// (then B and D swap), as Part::quad computes them.
bool quad_normal(const V3& A, const V3& B, const V3& C, const V3& D, const V3& want, float out[3]) {
    V3 fn = add(cross(sub(B, A), sub(C, A)), cross(sub(C, A), sub(D, A)));
    const bool flip = dot(fn, want) < 0;
    if (flip) fn = mul(fn, -1);
    fn = unit(fn, want);
    for (int k = 0; k < 3; ++k) out[k] = float(fn[k]);
    return flip;
}

// Writes ribbon layer L of part p at vertex vb, triangle tb of the mesh (vertex layout:
// per strip -- the top strip's TL, TR, the left wall's BL, TL, the right wall's BR, TR --
// a pair per node, two pairs at a crease, then the caps' four corners each). A shared
// pair's normal is the unit sum of its two segments' normals.
void emit_ribbon(const Part& p, const RibbonLayer& L, size_t vb, size_t tb, float* pos, float* nrm, uint8_t* rgb,
                 uint32_t* idx) {
    const RibbonNode* nd = p.rnodes.data() + L.first;
    const size_t n = L.count, K = n - 1;
    auto put = [&](size_t v, const float* x, const float* nn, const std::array<uint8_t, 3>& col) {
        for (int k = 0; k < 3; ++k) {
            pos[3 * v + k] = x[k];
            nrm[3 * v + k] = nn[k];
            rgb[3 * v + k] = col[k];
        }
    };
    // the pair segment k starts from (out) and the pair segment k - 1 ends on (in), per strip
    static thread_local std::vector<uint32_t> out_pair, in_pair;
    out_pair.resize(3 * n);
    in_pair.resize(3 * n);
    // strips: s = 0 top (corners TL, TR), 1 left wall (BL, TL), 2 right wall (BR, TR)
    static constexpr int corner[3][2] = {{1, 2}, {0, 1}, {3, 2}};
    size_t v = vb;
    for (int s = 0; s < 3; ++s) {
        const auto& col = s == 0 ? L.top : L.wall;
        auto pair = [&](size_t k, const float* nn) {
            put(v, nd[k].c[corner[s][0]], nn, col);
            put(v + 1, nd[k].c[corner[s][1]], nn, col);
            v += 2;
            return uint32_t(v - 2);
        };
        for (size_t k = 0; k < n; ++k) {
            if (k == 0) {
                in_pair[3 * k + s] = out_pair[3 * k + s] = pair(k, nd[0].fn[s]);
            } else if (k == K) {
                in_pair[3 * k + s] = out_pair[3 * k + s] = pair(k, nd[K - 1].fn[s]);
            } else if ((nd[k].crease >> s) & 1) {
                in_pair[3 * k + s] = pair(k, nd[k - 1].fn[s]);
                out_pair[3 * k + s] = pair(k, nd[k].fn[s]);
            } else {
                const float* f0 = nd[k - 1].fn[s];
                const float* f1 = nd[k].fn[s];
                const V3 u = unit(V3{double(f0[0]) + f1[0], double(f0[1]) + f1[1], double(f0[2]) + f1[2]},
                                  V3{f1[0], f1[1], f1[2]});
                const float nn[3] = {float(u[0]), float(u[1]), float(u[2])};
                in_pair[3 * k + s] = out_pair[3 * k + s] = pair(k, nn);
            }
        }
    }
    uint32_t* t = idx + 3 * tb;
    auto quad = [&](uint32_t a, uint32_t b, uint32_t c, uint32_t d, bool flip) {
        if (flip) std::swap(b, d);
        for (uint32_t w : {a, b, c, a, c, d}) *t++ = w;
    };
    for (size_t k = 0; k < K; ++k)
        for (int s = 0; s < 3; ++s) {
            // A = first corner at k, B = second at k, C = second at k + 1, D = first at k + 1
            const uint32_t a = out_pair[3 * k + s], d = in_pair[3 * (k + 1) + s];
            quad(a, a + 1, d + 1, d, (nd[k].flip >> s) & 1);
        }
    for (int e = 0; e < 2; ++e) {
        const RibbonNode& end = nd[e == 0 ? 0 : K];
        for (int c = 0; c < 4; ++c) put(v + c, end.c[c], L.cap_n[e], L.wall);
        quad(uint32_t(v), uint32_t(v + 1), uint32_t(v + 2), uint32_t(v + 3), L.cap_flip[e]);
        v += 4;
    }
    assert(v == vb + L.vertices);
}

std::array<uint8_t, 3> shade(const Rgb& c, double f) {
    auto q = [&](uint8_t v) { return uint8_t(std::clamp(std::lround(v * f), 0l, 255l)); };
    return {q(c.r), q(c.g), q(c.b)};
}

// The trail's position at arc length v (linear in v between its points, clamped).
V3 trail_at(const std::vector<flow::TrailPoint>& ps, double v) {
    const size_t j = size_t(std::lower_bound(ps.begin(), ps.end(), v, [](const flow::TrailPoint& p, double x) {
                                return p.v < x;
                            }) - ps.begin());
    if (j == 0) return pt(ps.front());
    if (j >= ps.size()) return pt(ps.back());
    const double dv = ps[j].v - ps[j - 1].v, t = dv > 0 ? (v - ps[j - 1].v) / dv : 1;
    return add(pt(ps[j - 1]), mul(sub(pt(ps[j]), pt(ps[j - 1])), t));
}

// The growth axis at arc length v: the chord of the trail from v - h to v + h.
V3 trail_dir(const std::vector<flow::TrailPoint>& ps, double v, double h, const V3& fallback) {
    if (ps.size() < 2) return fallback;
    return unit(sub(trail_at(ps, v + h), trail_at(ps, v - h)), fallback);
}

V3 tangent(const V3& a, const V3& n, const V3& fallback) { return unit(sub(a, mul(n, dot(a, n))), fallback); }

}  // namespace

size_t extend_to_base(flow::FlowResult& flow, const model::FieldProgram& prog, const std::array<double, 3>& base,
                      const std::array<double, 3>& axis_in, double spacing) {
    if (!(spacing > 0)) return 0;
    const double an = std::sqrt(axis_in[0] * axis_in[0] + axis_in[1] * axis_in[1] + axis_in[2] * axis_in[2]);
    if (!(an > 0)) return 0;
    const V3 axis = {axis_in[0] / an, axis_in[1] / an, axis_in[2] / an}, b = {base[0], base[1], base[2]};
    auto height = [&](const V3& x) { return dot(sub(x, b), axis); };
    double lowest = 1e300;
    for (const flow::Trail& t : flow.trails)
        if (!t.points.empty()) lowest = std::min(lowest, height(pt(t.points.front())));
    const Field field(prog, flow_scale(flow));
    size_t added = 0;
    for (flow::Trail& t : flow.trails) {
        if (t.points.empty()) continue;
        const flow::TrailPoint first = t.points.front();
        V3 x = pt(first);
        if (height(x) > lowest + spacing) continue;  // a particle born higher up
        std::vector<flow::TrailPoint> below;
        float v = first.v;
        // at most the ring's height over the spacing steps (plus slack for a slanted trunk)
        for (int k = 0; k < 1000 && height(x) > 0; ++k) {
            const double step = std::min(spacing, height(x));
            V3 n;
            const V3 y = field.project_n(sub(x, mul(axis, step)), 3, n);
            if (!(std::fabs(field.distance(y, n)) < 1e-3 * flow_scale(flow)) || height(y) >= height(x)) break;
            v -= float(norm(sub(y, x)));
            x = y;
            below.push_back({float(x[0]), float(x[1]), float(x[2]), first.u, v, first.loop});
            if (step < spacing) break;  // reached the base plane
        }
        if (below.empty()) continue;
        std::reverse(below.begin(), below.end());
        t.points.insert(t.points.begin(), below.begin(), below.end());
        added += below.size();
    }
    return added;
}

size_t estimate_polygons(const flow::FlowResult& flow, const BarkParams& params) {
    return estimate_for(sample_trails(flow, params.sample_spacing * flow_scale(flow)).size(), params);
}

// What the feature makers read of one make_bark call.
struct FeatureInputs {
    const BarkParams& P;
    const Field& field;
    const flow::FlowResult& flow;
    double spacing, scale;
    double tw;  // the ribbons' twist bound, radians
};

// A ribbon layer's centreline (nodes with normal and side) and corners, reused by a chunk.
struct RibbonNodeScratch {
    V3 x, n, s;
};
struct RibbonScratch {
    std::vector<RibbonNodeScratch> down_nodes, up_nodes, line;
    std::vector<std::array<V3, 4>> xs;
};

// A spotted feature (a lenticel or plate) on quad q of sample sm: a cone, or a raised
// shoulder and cone, over the quad's centre; its triangles go to `part`.
void add_spot(const FeatureInputs& in, Part& part, const Sample& sm, size_t i, const Quad& q, Rng& rng, double bright,
              double size, double ha, double hs) {
    const BarkParams& P = in.P;
    const Field& field = in.field;
    BarkFeature f;
    f.type = BarkType::spotted;
    f.trail = sm.trail;
    f.point = sm.point;
    f.quad = uint32_t(i);
    f.first_triangle = uint32_t(part.tris);
    const double e2 = std::sqrt(P.spot_elongation);
    double ra, rs;
    if (P.spot_raise) {
        ra = P.spot_cover * ha;
        rs = P.spot_cover * hs;
    } else {
        ra = std::min(P.spot_size * ha / e2, 0.95 * ha);
        rs = std::min(P.spot_size * hs * e2, 0.95 * hs);
    }
    const double shoulder = P.spot_raise ? 0.85 : 1.0;
    const int N = P.spot_sides;
    const double phase = 2 * M_PI * rng.next() / N;
    std::vector<V3> rim(N), off(N), sh(N);
    // width: the smallest diameter of the rings round the peak's axis, measured on
    // the placed vertices (a rim vertex pushed out of a crotch moves a little)
    double width = 1e30;
    for (int k = 0; k < N; ++k) {
        const double phi = phase + 2 * M_PI * k / N;
        off[k] = add(mul(q.a, ra * std::cos(phi)), mul(q.s, rs * std::sin(phi)));
        rim[k] = field.outside(add(q.c, off[k]));
        const V3 d = sub(rim[k], q.c);
        const double lat = norm(sub(d, mul(q.n, dot(d, q.n))));
        width = std::min(width, 2 * std::min(lat, shoulder * norm(off[k])));
    }
    double H = std::min(P.spot_height, P.spot_max_height) * size;
    if (H > 2 * width) {
        H = 2 * width;
        ++part.clamped;
    }
    f.height = float(H);
    f.width = float(width);
    part.max_aspect = std::max(part.max_aspect, width > 0 ? H / width : 0);
    const auto col = shade(P.feature, bright);
    const V3 peak = add(q.c, mul(q.n, H));
    for (int k = 0; k < N; ++k)
        sh[k] = P.spot_raise ? field.outside(add(add(q.c, mul(off[k], shoulder)), mul(q.n, P.raise_fraction * H)))
                             : rim[k];
    for (int k = 0; k < N; ++k) {
        const int k1 = (k + 1) % N;
        if (P.spot_raise) {
            const V3 mid = mul(add(add(rim[k], rim[k1]), add(sh[k], sh[k1])), 0.25);
            const V3 want = unit(add(sub(mid, q.c), mul(q.n, 0.25 * size)), q.n);
            part.quad(rim[k], rim[k1], sh[k1], sh[k], want, shade(P.feature, bright * 0.85));
            part.tri(sh[k], sh[k1], peak, q.n, col);
        } else {
            part.tri(rim[k], rim[k1], peak, q.n, col);
        }
    }
    f.triangle_count = uint32_t(part.tris - f.first_triangle);
    part.features.push_back(f);
}

// The ribbon layers of a feature on quad q of sample sm: each a strip walked down and up
// the trail from the particle, twisting within the bound, ending where the surface turns
// it away; their nodes and triangle counts go to `part`.
void add_ribbon(const FeatureInputs& in, Part& part, RibbonScratch& scratch, const Sample& sm, size_t i, const Quad& q,
                Rng& rng, double bright, double size, double w) {
    const BarkParams& P = in.P;
    const Field& field = in.field;
    const flow::FlowResult& flow = in.flow;
    const double spacing = in.spacing, scale = in.scale, tw = in.tw;
    using Node = RibbonNodeScratch;
    auto& down_nodes = scratch.down_nodes;
    auto& up_nodes = scratch.up_nodes;
    auto& line = scratch.line;
    auto& xs = scratch.xs;
    const auto& ps = flow.trails[sm.trail].points;
    const double L = P.ribbon_segment * spacing;
    const double v0 = ps[sm.point].v;
    // The growth axis at x: the local branch axis (the nearest skeletal segment), signed to
    // agree with `ref` (the trail's direction at the centre, then the last step's axis: a
    // trail crossing a lateral's axis must not turn the ribbon back); the trail's own chord
    // where no term is near.
    auto growth_axis = [&](const V3& x, const V3& n, double v, const V3& ref) {
        const V3 t = trail_dir(ps, v, 0.5 * L, q.a);
        V3 b;
        if (!field.branch_axis(x, b) || std::fabs(dot(b, n)) > 0.7) return t;
        // signed as the trail runs, or as the last step where the trail crosses the axis
        const double bt = dot(b, t);
        return (std::fabs(bt) > 0.3 ? bt : dot(b, ref)) < 0 ? mul(b, -1) : b;
    };
    for (int layer = 0; layer < P.layers; ++layer) {
        BarkFeature f;
        f.type = BarkType::ribbon;
        f.trail = sm.trail;
        f.point = sm.point;
        f.quad = uint32_t(i);
        f.layer = uint32_t(layer);
        f.first_triangle = uint32_t(part.tris);
        f.first_node = uint32_t(part.nodes.size() / 3);
        const double H = P.ribbon_height * size * (layer + 1) / P.layers;
        const double W = P.ribbon_width * w * (1 - 0.4 * layer / P.layers);
        f.height = float(H);
        f.width = float(W);
        const int m = P.ribbon_segments, mmin = (m + 1) / 2;
        const int n_up = mmin + int(rng.next() * (m - mmin + 1) * 0.999999);
        const int n_dn = mmin + int(rng.next() * (m - mmin + 1) * 0.999999);
        // centreline: walk down then up from the particle; nodes[k] with normal and side
        down_nodes.clear();
        up_nodes.clear();
        const double theta0 = tw * 0.5 * (2 * rng.next() - 1);
        for (int dir = -1; dir <= 1; dir += 2) {
            auto& out = dir < 0 ? down_nodes : up_nodes;
            const int count = dir < 0 ? n_dn : n_up;
            V3 x = q.c, n = q.n, ref = trail_dir(ps, v0, 0.5 * L, q.a);
            double theta = theta0, v = v0;
            for (int k = 0; k < count; ++k) {
                if (v + dir * L < ps.front().v || v + dir * L > ps.back().v) break;  // trail's end
                // the axis at the step's middle: predicted with the axis at x, then once more
                // with the axis halfway (where a step crosses from a lateral's bark onto
                // its parent's, it follows the one it is mostly on)
                // its parent's, it follows the one it is mostly on); where the two differ
                // by more than kAxisTurnDeg (a crotch: the step crosses from one branch's
                // cone to another's) the ribbon ends
                V3 axis = growth_axis(x, n, v + dir * 0.5 * L, ref), a, y, ny;
                bool turn = false;
                for (int pass = 0; pass < 2; ++pass) {
                    a = tangent(axis, n, q.a);
                    const V3 s = cross(a, n);
                    const V3 d = add(mul(a, std::cos(theta)), mul(s, std::sin(theta)));
                    y = field.project_n(add(x, mul(d, dir * L)), 8, ny, 2e-4 * scale);
                    if (pass == 0) {
                        const V3 mid = growth_axis(mul(add(x, y), 0.5), unit(add(n, ny), n), v + dir * 0.5 * L, axis);
                        turn = std::fabs(dot(mid, axis)) < std::cos(kAxisTurnDeg * M_PI / 180);
                        if (mid == axis) break;  // the same cone's axis: the step stands
                        axis = mid;
                    }
                }
                if (turn) break;
                ref = axis;
                // where the surface turns the projected step off the growth axis by
                // more than the twist bound (a crotch, a tip cap) the ribbon ends
                const V3 nm = unit(add(n, ny), ny);
                const V3 a2 = tangent(axis, nm, a), seg = tangent(sub(y, x), nm, a);
                if (std::fabs(dot(a2, seg)) < std::cos(tw + 1.0 * M_PI / 180)) break;
                part.max_twist = std::max(part.max_twist, std::fabs(theta));
                x = y;
                n = ny;
                out.push_back({x, n, V3{}});
                v += dir * L;
                theta = std::clamp(theta + tw * 0.5 * (2 * rng.next() - 1), -tw, tw);
            }
        }
        line.assign(down_nodes.rbegin(), down_nodes.rend());
        line.push_back({q.c, q.n, V3{}});
        line.insert(line.end(), up_nodes.begin(), up_nodes.end());
        if (line.size() < 2) continue;  // a trail too short for a segment
        // sides from the centreline's own direction (the strip follows its twist)
        for (size_t k = 0; k < line.size(); ++k) {
            const V3 d = sub(line[std::min(k + 1, line.size() - 1)].x, line[k > 0 ? k - 1 : 0].x);
            line[k].s = cross(tangent(d, line[k].n, q.a), line[k].n);
        }
        const double dark = 0.7 + 0.3 * (layer + 1) / P.layers;
        const auto top = shade(P.feature, bright * dark), wall = shade(P.feature, bright * dark * 0.8);
        RibbonLayer rl;
        rl.first = uint32_t(part.rnodes.size());
        rl.count = uint32_t(line.size());
        rl.top = top;
        rl.wall = wall;
        const size_t r0 = part.rnodes.size();
        part.rnodes.resize(r0 + line.size());
        RibbonNode* rn = part.rnodes.data() + r0;
        xs.resize(line.size());  // BL, TL, TR, BR
        for (size_t k = 0; k < line.size(); ++k) {
            const Node& nd = line[k];
            const V3 bl = sub(nd.x, mul(nd.s, 0.5 * W)), br = add(nd.x, mul(nd.s, 0.5 * W));
            V3 c4[4] = {bl, add(bl, mul(nd.n, H)), add(br, mul(nd.n, H)), br};
            field.outside4(c4);
            for (int j = 0; j < 4; ++j) {
                xs[k][j] = c4[j];
                for (int c3 = 0; c3 < 3; ++c3) rn[k].c[j][c3] = float(c4[j][c3]);
            }
            for (int c3 = 0; c3 < 3; ++c3) part.nodes.push_back(float(nd.x[c3]));
        }
        f.node_count = uint32_t(line.size());
        f.centre_node = uint32_t(down_nodes.size());
        for (size_t k = 0; k + 1 < line.size(); ++k) {
            const auto &A = xs[k], &B = xs[k + 1];
            const V3 n = unit(add(line[k].n, line[k + 1].n), q.n);
            const V3 s = unit(add(line[k].s, line[k + 1].s), q.s);
            rn[k].flip = uint8_t(quad_normal(A[1], A[2], B[2], B[1], n, rn[k].fn[0]) |
                                 quad_normal(A[0], A[1], B[1], B[0], mul(s, -1), rn[k].fn[1]) << 1 |
                                 quad_normal(A[3], A[2], B[2], B[3], s, rn[k].fn[2]) << 2);
        }
        rn[line.size() - 1].flip = 0;
        size_t creases = 0;
        const float cos_crease = float(std::cos(kCreaseDeg * M_PI / 180));
        for (size_t k = 0; k < line.size(); ++k) {
            rn[k].crease = 0;
            if (k == 0 || k + 1 == line.size()) continue;
            for (int j = 0; j < 3; ++j) {
                const float* f0 = rn[k - 1].fn[j];
                const float* f1 = rn[k].fn[j];
                if (f0[0] * f1[0] + f0[1] * f1[1] + f0[2] * f1[2] < cos_crease) {
                    rn[k].crease |= uint8_t(1 << j);
                    ++creases;
                }
            }
        }
        rl.vertices = uint32_t(ribbon_layer_vertices(line.size(), creases));
        const V3 ax0 = unit(sub(line.front().x, line[1].x), mul(q.a, -1));
        const V3 ax1 = unit(sub(line.back().x, line[line.size() - 2].x), q.a);
        rl.cap_flip[0] = quad_normal(xs.front()[0], xs.front()[1], xs.front()[2], xs.front()[3], ax0,
                                     rl.cap_n[0]);
        rl.cap_flip[1] =
            quad_normal(xs.back()[0], xs.back()[1], xs.back()[2], xs.back()[3], ax1, rl.cap_n[1]);
        part.layers.push_back(rl);
        part.ribbon_vertices += rl.vertices;
        part.tris += ribbon_layer_triangles(line.size());
        f.triangle_count = uint32_t(part.tris - f.first_triangle);
        part.features.push_back(f);
    }
}

BarkResult make_bark(const model::FieldProgram& prog, const flow::FlowResult& flow, const BarkParams& P,
                     BarkStats* stats_out) {
    check_params(P);
    const auto t0 = std::chrono::steady_clock::now();
    const double scale = flow_scale(flow);
    const double spacing = P.sample_spacing * scale, max_gap = P.max_gap * scale;
    const std::vector<Sample> samples = sample_trails(flow, spacing);
    const size_t estimate = estimate_for(samples.size(), P);
    if (estimate > P.max_triangles)
        throw std::length_error("bark: estimated " + std::to_string(estimate) + " triangles exceed the limit " +
                                std::to_string(P.max_triangles));
    BarkStats st;
    st.samples = samples.size();
    st.estimate = estimate;
    Field field(prog, scale);

    // The samples' points, for the gaps to other trails.
    std::vector<V3> all(samples.size());
    std::vector<uint32_t> owner(samples.size());
    for (size_t i = 0; i < samples.size(); ++i) {
        all[i] = pt(flow.trails[samples[i].trail].points[samples[i].point]);
        owner[i] = samples[i].trail;
    }
    Grid grid;
    grid.build(all, max_gap);

    const size_t S = samples.size();
    const size_t chunk = 512, nchunks = (S + chunk - 1) / chunk;
    auto for_chunks = [&](auto&& body) {
        if (P.threads)
            tbb::parallel_for(size_t(0), nchunks, [&](size_t c) { body(c, c * chunk, std::min(S, (c + 1) * chunk)); });
        else
            for (size_t c = 0; c < nchunks; ++c) body(c, c * chunk, std::min(S, (c + 1) * chunk));
    };

    // ---- phase 1: quads ----
    std::vector<Quad> quads(S);
    for_chunks([&](size_t, size_t b, size_t e) {
        for (size_t i = b; i < e; ++i) {
            const Sample sm = samples[i];
            const auto& ps = flow.trails[sm.trail].points;
            Quad& q = quads[i];
            q.c = pt(ps[sm.point]);
            field.distance(q.c, q.n);
            const size_t j0 = sm.point > 0 ? sm.point - 1 : 0, j1 = std::min<size_t>(sm.point + 1, ps.size() - 1);
            V3 any = std::fabs(q.n[2]) < 0.9 ? V3{0, 0, 1} : V3{1, 0, 0};
            const V3 fallback = tangent(any, q.n, V3{1, 0, 0});
            q.a = tangent(sub(pt(ps[j1]), pt(ps[j0])), q.n, fallback);
            q.s = cross(q.a, q.n);
            // along the trail: the neighbouring samples of the same trail
            const bool has_prev = i > 0 && samples[i - 1].trail == sm.trail;
            const bool has_next = i + 1 < S && samples[i + 1].trail == sm.trail;
            double dn = has_prev ? norm(sub(q.c, pt(ps[samples[i - 1].point]))) : -1;
            double dp = has_next ? norm(sub(pt(ps[samples[i + 1].point]), q.c)) : -1;
            if (dn < 0) dn = dp >= 0 ? dp : spacing;
            if (dp < 0) dp = dn;
            q.down = P.overlap * 0.5 * std::min(dn, max_gap);
            q.up = P.overlap * 0.5 * std::min(dp, max_gap);
            // to the sides: nearest point of another trail
            double gl = 1e30, gr = 1e30;
            const double window = 0.6 * std::max({spacing, dn, dp}), min_gap = 0.25 * spacing;
            grid.near(q.c, [&](uint32_t k) {
                if (owner[k] == sm.trail) return;
                const V3 d = sub(all[k], q.c);
                const double la = dot(d, q.s), g = std::fabs(la);  // the cheapest test first
                if (g < min_gap || g > max_gap) return;
                const double al = dot(d, q.a), nr = dot(d, q.n);
                if (std::fabs(al) > window || std::fabs(nr) > g) return;
                if (la > 0)
                    gr = std::min(gr, g);
                else
                    gl = std::min(gl, g);
            });
            if (gl > 1e29) gl = gr < 1e29 ? gr : spacing;
            if (gr > 1e29) gr = gl;
            q.left = P.overlap * 0.5 * gl;
            q.right = P.overlap * 0.5 * gr;
        }
    });

    // ---- coverage probes ----
    std::vector<V3> centres(S);
    double ext = 0;
    for (size_t i = 0; i < S; ++i) {
        centres[i] = quads[i].c;
        ext = std::max({ext, quads[i].down, quads[i].up, quads[i].left, quads[i].right});
    }
    Grid qgrid;
    // a rectangle's points are within sqrt(2) ext of its centre in every coordinate
    qgrid.build(centres, std::max(ext, 1e-9 * scale) * 1.5);
    std::vector<uint8_t> covered(S, 0), valid(S, 0);
    for_chunks([&](size_t, size_t b, size_t e) {
        for (size_t i = b; i < e; ++i) {
            const Quad& q = quads[i];
            const uint64_t h = hash3(P.seed, samples[i].trail, samples[i].point, 7);
            // uniform in the ellipse of semi-axes 1.5 x the quad's size along a and s
            const double ang = 2 * M_PI * u01(h), rad = 1.5 * std::sqrt(u01(splitmix64(h)));
            const V3 x0 = add(q.c, add(mul(q.a, rad * (q.down + q.up) * std::cos(ang)),
                                       mul(q.s, rad * (q.left + q.right) * std::sin(ang))));
            V3 n;
            const V3 x = field.project_n(x0, 3, n);
            // a probe Newton does not bring onto the surface (off a thin limb into its
            // flat outside) is not counted
            if (!(std::fabs(field.distance(x, n)) < 1e-3 * scale)) continue;
            valid[i] = 1;
            bool hit = false;
            qgrid.near(x, [&](uint32_t k) {
                if (hit) return;
                const Quad& o = quads[k];
                const V3 d = sub(x, o.c);
                const double al = dot(d, o.a), la = dot(d, o.s), nr = dot(d, o.n);
                if (al < -o.down || al > o.up || la < -o.left || la > o.right) return;
                if (std::fabs(nr) > 0.5 * std::max(o.down + o.up, o.left + o.right)) return;
                hit = true;
            });
            covered[i] = hit;
        }
    });

    // ---- phase 2: features, into per-chunk parts ----
    std::vector<Part> parts(nchunks);
    const FeatureInputs in{P, field, flow, spacing, scale, P.max_twist_deg * M_PI / 180};
    for_chunks([&](size_t c, size_t b, size_t e) {
        Part& part = parts[c];
        RibbonScratch scratch;  // a ribbon layer's centreline and corners, reused
        {  // reserve for the expected features of the chunk (at most the largest feature each)
            const size_t feats = size_t(double(e - b) * P.density + 8);
            if (P.type == BarkType::spotted) {
                const size_t expect = feats * size_t(feature_triangles_max(P));
                part.idx.reserve(3 * expect);
                part.pos.reserve(9 * expect);
                part.nrm.reserve(9 * expect);
                part.rgb.reserve(9 * expect);
            } else {
                const size_t nodes = feats * size_t(P.layers) * size_t(2 * P.ribbon_segments + 1);
                part.layers.reserve(feats * size_t(P.layers));
                part.rnodes.reserve(nodes);
                part.nodes.reserve(3 * nodes);
            }
        }
        for (size_t i = b; i < e; ++i) {
            const Sample sm = samples[i];
            if (!(u01(hash3(P.seed, sm.trail, sm.point)) < P.density)) continue;
            ++part.decorated;
            const Quad& q = quads[i];
            Rng rng{hash3(P.seed, sm.trail, sm.point, 1)};
            const double bright = 1 + P.jitter * (2 * rng.next() - 1);
            const double w = q.left + q.right, hgt = q.down + q.up, size = std::sqrt(w * hgt);
            const double ha = std::min(q.down, q.up), hs = std::min(q.left, q.right);
            if (P.type == BarkType::spotted)
                add_spot(in, part, sm, i, q, rng, bright, size, ha, hs);
            else
                add_ribbon(in, part, scratch, sm, i, q, rng, bright, size, w);
        }
    });

    // ---- assemble: quads, then the parts in order (fixed offsets, filled in parallel) ----
    BarkResult res;
    res.quads = S;
    const size_t np = parts.size();
    std::vector<size_t> voff(np + 1, 4 * S), toff(np + 1, 2 * S), noff(np + 1, 0);
    for (size_t c = 0; c < np; ++c) {
        voff[c + 1] = voff[c] + parts[c].vertex_count();
        toff[c + 1] = toff[c] + parts[c].tris;
        noff[c + 1] = noff[c] + parts[c].nodes.size();
    }
    TriMesh& m = res.mesh;
    // the buffers side by side: their first touch (the kernel zeroing fresh pages, a large
    // part of the time for millions of vertices) then runs on every thread
    auto sizes = [&, nv = 3 * voff[np], nt = 3 * toff[np], nn = noff[np]](int which) {
        switch (which) {
            case 0: m.positions.resize(nv); break;
            case 1: m.normals.resize(nv); break;
            case 2: m.indices.resize(nt); break;
            case 3: res.rgb.resize(nv); break;
            default: res.nodes.resize(nn); break;
        }
    };
    if (P.threads)
        tbb::parallel_invoke([&] { sizes(0); }, [&] { sizes(1); }, [&] { sizes(2); }, [&] { sizes(3); },
                             [&] { sizes(4); });
    else
        for (int w = 0; w < 5; ++w) sizes(w);
    for_chunks([&](size_t, size_t b, size_t e) {
        for (size_t i = b; i < e; ++i) {
            const Quad& q = quads[i];
            const V3 corners[4] = {add(q.c, add(mul(q.s, -q.left), mul(q.a, -q.down))),
                                   add(q.c, add(mul(q.s, q.right), mul(q.a, -q.down))),
                                   add(q.c, add(mul(q.s, q.right), mul(q.a, q.up))),
                                   add(q.c, add(mul(q.s, -q.left), mul(q.a, q.up)))};
            for (int v = 0; v < 4; ++v) {
                const auto col = shade(P.background, background_bright(P, corners[v], spacing));
                for (int k = 0; k < 3; ++k) {
                    m.positions[12 * i + 3 * v + k] = float(corners[v][k]);
                    m.normals[12 * i + 3 * v + k] = float(q.n[k]);
                    res.rgb[12 * i + 3 * v + k] = col[k];
                }
            }
            const uint32_t tri[6] = {0, 1, 2, 0, 2, 3};
            for (int t = 0; t < 6; ++t) m.indices[6 * i + t] = uint32_t(4 * i) + tri[t];
        }
    });
    auto copy_part = [&](size_t c) {
        const Part& p = parts[c];
        std::copy(p.pos.begin(), p.pos.end(), m.positions.begin() + 3 * voff[c]);
        std::copy(p.nrm.begin(), p.nrm.end(), m.normals.begin() + 3 * voff[c]);
        std::copy(p.rgb.begin(), p.rgb.end(), res.rgb.begin() + 3 * voff[c]);
        std::copy(p.nodes.begin(), p.nodes.end(), res.nodes.begin() + noff[c]);
        for (size_t k = 0; k < p.idx.size(); ++k) m.indices[3 * toff[c] + k] = uint32_t(voff[c]) + p.idx[k];
        // ribbons (a part holds spots or ribbons: one type per call), after its spots
        size_t vb = voff[c] + p.pos.size() / 3, tb = toff[c] + p.idx.size() / 3;
        for (const RibbonLayer& L : p.layers) {
            emit_ribbon(p, L, vb, tb, m.positions.data(), m.normals.data(), res.rgb.data(), m.indices.data());
            vb += L.vertices;
            tb += ribbon_layer_triangles(L.count);
        }
    };
    if (P.threads)
        tbb::parallel_for(size_t(0), np, copy_part);
    else
        for (size_t c = 0; c < np; ++c) copy_part(c);
    double sw = 0, sh = 0;
    for (size_t i = 0; i < S; ++i) {
        sw += quads[i].left + quads[i].right;
        sh += quads[i].down + quads[i].up;
        st.probes += valid[i];
        st.coverage += covered[i];
    }
    {
        size_t nf = 0;
        for (const Part& p : parts) nf += p.features.size();
        res.features.reserve(nf);
    }
    for (size_t c = 0; c < np; ++c) {
        const Part& p = parts[c];
        for (auto f : p.features) {
            f.first_triangle += uint32_t(toff[c]);
            f.first_node += uint32_t(noff[c] / 3);
            res.features.push_back(f);
        }
        st.max_spot_aspect = std::max(st.max_spot_aspect, p.max_aspect);
        st.max_twist_deg = std::max(st.max_twist_deg, p.max_twist * 180 / M_PI);
        st.clamped_spots += p.clamped;
        st.decorated += p.decorated;
    }
    for (size_t k = 0; k < res.features.size(); ++k) {
        const auto& f = res.features[k];
        if (f.type == BarkType::spotted)
            ++st.spots;
        else
            ++st.ribbon_layers;
        if (f.type == BarkType::ribbon && (k == 0 || res.features[k - 1].quad != f.quad)) ++st.ribbons;
    }
    st.coverage = st.probes ? st.coverage / double(st.probes) : 0;
    st.mean_width = S ? sw / double(S) : 0;
    st.mean_height = S ? sh / double(S) : 0;
    st.vertices = m.vertex_count();
    st.triangles = m.triangle_count();
    st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (stats_out) *stats_out = st;
    return res;
}

// ---- presets ----

namespace {

struct Preset {
    const char* name;
    BarkType type;
    double density0, density1;  // young, old
    double height0, height1;    // spot_height / ribbon_height, young, old
    double size_or_width;       // spot_size / ribbon_width
    double elongation;          // spots
    bool raise;                 // spots
    double twist;               // ribbons, degrees
    int layers1;                // ribbons: layers when old (1 when young)
    int segments0, segments1;   // ribbons
    Rgb bg0, bg1, fg;
};

const Preset kPresets[] = {
    {"quaking-aspen", BarkType::spotted, 0.05, 0.35, 0.08, 0.5, 0.55, 1.3, false, 0, 1, 1, 1,
     {200, 214, 182}, {170, 172, 160}, {40, 36, 32}},
    {"paper-birch", BarkType::spotted, 0.04, 0.25, 0.05, 0.3, 0.5, 3.0, false, 0, 1, 1, 1,
     {238, 235, 226}, {222, 218, 208}, {45, 35, 30}},
    {"red-alder", BarkType::spotted, 0.15, 0.7, 0.05, 0.25, 0.9, 1.0, true, 0, 1, 1, 1,
     {112, 112, 106}, {92, 92, 88}, {196, 196, 186}},
    {"sugar-maple", BarkType::ribbon, 0.1, 0.6, 0.08, 0.5, 0.6, 1, false, 10, 3, 1, 3,
     {74, 58, 46}, {58, 44, 36}, {134, 118, 102}},
    {"white-oak", BarkType::ribbon, 0.1, 0.65, 0.08, 0.45, 0.7, 1, false, 15, 3, 1, 2,
     {86, 82, 76}, {70, 66, 62}, {170, 164, 152}},
    {"eastern-redcedar", BarkType::ribbon, 0.2, 0.9, 0.06, 0.35, 0.45, 1, false, 6, 3, 2, 5,
     {96, 60, 44}, {80, 50, 38}, {146, 88, 62}},
    {"coast-redwood", BarkType::ribbon, 0.3, 1.0, 0.1, 0.7, 0.6, 1, false, 5, 4, 2, 5,
     {100, 48, 32}, {84, 40, 28}, {156, 78, 52}},
    {"white-mulberry", BarkType::ribbon, 0.1, 0.6, 0.06, 0.4, 0.55, 1, false, 20, 2, 1, 3,
     {112, 82, 56}, {96, 70, 48}, {168, 126, 84}},
    {"lombardy-poplar", BarkType::ribbon, 0.08, 0.55, 0.06, 0.45, 0.6, 1, false, 8, 2, 2, 4,
     {64, 62, 58}, {50, 48, 46}, {108, 104, 98}},
    {"douglas-fir", BarkType::ribbon, 0.15, 0.8, 0.1, 0.8, 0.65, 1, false, 10, 3, 1, 3,
     {64, 42, 32}, {50, 34, 26}, {116, 74, 52}},
};

Rgb lerp(const Rgb& a, const Rgb& b, double t) {
    auto l = [&](uint8_t x, uint8_t y) { return uint8_t(std::lround(x + (y - x) * t)); };
    return {l(a.r, b.r), l(a.g, b.g), l(a.b, b.b)};
}

BarkParams from_preset(const Preset& p, double age) {
    const double t = std::clamp(age, 0.0, 1.0);
    BarkParams b;
    b.type = p.type;
    b.density = p.density0 + (p.density1 - p.density0) * t;
    b.background = lerp(p.bg0, p.bg1, t);
    b.feature = p.fg;
    if (p.type == BarkType::spotted) {
        b.spot_height = p.height0 + (p.height1 - p.height0) * t;
        b.spot_size = p.size_or_width;
        b.spot_elongation = p.elongation;
        b.spot_raise = p.raise;
    } else {
        b.ribbon_height = p.height0 + (p.height1 - p.height0) * t;
        b.ribbon_width = p.size_or_width;
        b.max_twist_deg = p.twist;
        b.layers = 1 + int(std::lround((p.layers1 - 1) * t));
        b.ribbon_segments = p.segments0 + int(std::lround((p.segments1 - p.segments0) * t));
    }
    return b;
}

}  // namespace

BarkParams bark_params_for(const std::string& species, double age) {
    for (const auto& p : kPresets)
        if (species == p.name) return from_preset(p, age);
    throw std::invalid_argument("bark: unknown species '" + species + "'");
}

BarkParams bark_params_for(BarkType type, double age) {
    const Preset generic_spotted{"", BarkType::spotted, 0.05, 0.4, 0.08, 0.5, 0.6, 1.0, false, 0, 1, 1, 1,
                                 {190, 188, 178}, {160, 158, 150}, {50, 44, 38}};
    const Preset generic_ribbon{"", BarkType::ribbon, 0.1, 0.7, 0.08, 0.5, 0.6, 1, false, 10, 3, 1, 3,
                                {80, 64, 52}, {64, 50, 40}, {136, 120, 104}};
    return from_preset(type == BarkType::spotted ? generic_spotted : generic_ribbon, age);
}

std::vector<std::string> bark_species() {
    std::vector<std::string> out;
    for (const auto& p : kPresets) out.push_back(p.name);
    return out;
}

}  // namespace cambium::bark

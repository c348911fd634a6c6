// Preview by ray marching (trace.hpp): the grid index, the camera, the device driver and
// the host reference over kernels/render_math.inc.
//
// The step bound (render_math.inc takes from a sample with output g > 0 the clear radius
// g / L, L = lip[row] of the cell):
//  * Min-combined (cone blend) programs: the output is min(terms) clamped to [-band, band],
//    and min and clamp do not increase a Lipschitz constant, so L = the largest term bound
//    in the cell. A Hart & Baker term e(x) - r(x) has e the distance from x to the segment
//    joining the closest points c1(x), c2(x) of the two skeletons; each is a projection
//    onto a segment (1-Lipschitz), so the segment moves at most |dx| at either end and e is
//    2-Lipschitz; r(x) varies along the axis at the builder's bound (PrimBounds::lipschitz
//    = 1 + the radius slopes). We take L = 2 lipschitz per term: a true sphere trace with a
//    factor 2 of safety on the distance part.
//  * Summed (BlobTree) programs: F is a sum of Wyvill fields, not a distance. The output
//    iso - F has |grad| <= sum over the cell's terms of a bound per term, found from its
//    slots (slot_lipschitz below): a cone's Wyvill field (1 - d^2/R^2)^3 has
//    |dw/dd| <= 96 / (25 sqrt 5 R) = 1.7173 / R (at d = R / sqrt 5) and its distance d is
//    sqrt(1 + slope^2)-Lipschitz (the slope of r(t) per unit length); a Barr bend's unwarp
//    stretches by at most 2 where the cone is non-zero (the builder keeps the circle's
//    radius at least twice the support, blobtree.cpp); a half-space is iso / rho-Lipschitz;
//    SUM adds, MIN / MAX / DIFF take the larger, SCALE multiplies by |w|; a PCM member's
//    candidate f_i + chi(f_i) sum_j pcm(f_j - iso) is bounded by the product rule with
//    |chi'| <= (2 / iso)(2 - 2 min(0, q_lo)), |chi| <= max(1, |q_lo (2 - q_lo)|), |pcm| <=
//    max(bulge, f_hi - iso) and |pcm'| <= max(1, 4|k| + |2k - 3| + 1) (its slope
//    (1 + u)(4k u^2 + (2k - 3)u - 1) on u in [-1, 0]), value ranges carried with the
//    Lipschitz bounds through the postfix program. Every bound is taken up by 2% for the
//    float evaluation and the kernels' polynomial atan2.
//  Cells are culled on the host with model::term_bounds over each cell's circumscribed
//  ball (conservative, rounding included): a cell whose summed upper bound stays below
//  iso, or whose smallest distance lower bound is above 0, holds no surface and gets row 0;
//  terms that are exactly 0 over a cell are not listed, nor, min-combined, terms at least
//  band there or whose lower bound is above another term's upper bound (never the min).
//  The grid has cells of about 6 pixels (at most 128 along the box's longest side); a
//  min-combined program is evaluated with band = half a cell, so its terms' boxes grow by
//  that much only. Empty cells carry their chessboard distance to the nearest row for the
//  kernel's empty-space jumps.
#include "preview/trace.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>

#include "compute/launch.hpp"
#include "kernels/field_host.h"

namespace cambium::kern {
CM_INLINE void render_samples8(const float* o, const float* d, float t0, float dt, const float* prims,
                               const uint* list, uint b0, uint b1, uint combine, float band, float* g) {
    for (int k = 0; k < 8; ++k) {
        const float t = t0 + float(k) * dt;
        g[k] = program_field(o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2], prims, list, b0, b1, combine, band);
    }
}
CM_INLINE float render_stencil(float px, float py, float pz, float eps, const float* prims, const uint* list, uint b0,
                         uint b1, uint combine, float band, float* g) {
    return cm_stencil_host(px, py, pz, eps, prims, list, b0, b1, combine, band, g);
}
#include "kernels/render_math.inc"
}  // namespace cambium::kern

namespace cambium::preview {

namespace {

using V3 = std::array<double, 3>;
V3 add(const V3& a, const V3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
V3 mul(const V3& a, double s) { return {a[0] * s, a[1] * s, a[2] * s}; }
double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
V3 cross(const V3& a, const V3& b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
V3 unit(const V3& a) {
    const double n = std::sqrt(dot(a, a));
    return n > 0 ? mul(a, 1 / n) : a;
}

// ---- Lipschitz bounds of summed terms (see the header comment)

struct Lv {
    double L, lo, hi;  // gradient bound, value range
};

constexpr double kWyvillSlope = 96.0 / (25.0 * 2.2360679774997896);  // max |d/dd (1 - d^2)^3|, R = 1
constexpr double kMargin = 1.02;

Lv cone_lv(const float* P, double stretch) {
    const double R = 1.0 / std::sqrt(double(P[CM_CONE_INV_SUPPORT2]));
    const double slope = double(P[CM_CONE_DR]) / double(P[CM_CONE_LEN]);
    return {kWyvillSlope / R * std::sqrt(1 + slope * slope) * stretch, 0.0, 1.0};
}

Lv item_lv(const float* I) { return int(I[CM_SLOT_OP]) == CM_OP_BENT_CONE ? cone_lv(I, 2.0) : cone_lv(I, 1.0); }

// PCM of m members then n contacts (the top m + n entries of st), with the PCM record's
// CM_PCM_W, CM_PCM_K and CM_PCM_BULGE_MAX.
Lv pcm_lv(const Lv* v, int m, int all, double w, double k, double bulge) {
    (void)w;
    const double c = CM_ISO;
    const double dslope = std::max(1.0, 4 * std::fabs(k) + std::fabs(2 * k - 3) + 1);
    Lv r{0, 0, 0};
    double second_L = 0;
    for (int i = 0; i < m; ++i) {
        double dsum = 0, lsum = 0;
        for (int j = 0; j < all; ++j)
            if (j != i) {
                dsum += std::max({bulge, v[j].hi - c, 0.0});
                lsum += dslope * v[j].L;
            }
        const double qlo = std::min(2 * v[i].lo / c, 1.0);
        const double chi_slope = (2 / c) * (2 - 2 * std::min(0.0, qlo));
        const double chi_max = std::max(1.0, std::fabs(qlo * (2 - qlo)));
        r.L = std::max(r.L, v[i].L * (1 + chi_slope * dsum) + chi_max * lsum);
        r.hi = std::max(r.hi, v[i].hi + chi_max * dsum);
        second_L = std::max(second_L, v[i].L);
    }
    r.L = std::max(r.L, second_L);
    r.hi = std::max({r.hi, 0.0});
    return r;
}

// Gradient bound of the summed term whose first slot is P (any opcode a summed program
// lists, including the cone item term_bounds may list instead).
double slot_lipschitz(const float* P) {
    switch (int(P[CM_SLOT_OP])) {
    case CM_OP_CONE:
        return cone_lv(P, 1.0).L * kMargin;
    case CM_OP_BENT_CONE:
        return cone_lv(P, 2.0).L * kMargin;
    case CM_OP_PCM2:
    case CM_OP_PCMN: {
        const int m = int(P[CM_PCM_M]);
        const int all = int(P[CM_SLOT_OP]) == CM_OP_PCM2 ? 2 : m;
        Lv v[CM_EXPR_STACK];
        const float* I = P + CM_PRIM_STRIDE;
        for (int i = 0; i < all; ++i) {
            v[i] = item_lv(I);
            I += model::item_slots(I) * CM_PRIM_STRIDE;
        }
        return pcm_lv(v, m, all, P[CM_PCM_W], P[CM_PCM_K], P[CM_PCM_BULGE_MAX]).L * kMargin;
    }
    case CM_OP_EXPR:
        break;
    case CM_OP_CB_CONE:
    case CM_OP_CB_PAIR:
        return 0.0;  // distance terms: never in a summed program
    default:
        throw std::logic_error("trace: term opcode " + std::to_string(int(P[CM_SLOT_OP])));
    }
    Lv st[CM_EXPR_STACK];
    int sp = 0;
    const int n = int(P[CM_EXPR_N]);
    const float* I = P + CM_PRIM_STRIDE;
    for (int k = 0; k < n; ++k, I += CM_PRIM_STRIDE) {
        const int o = int(I[CM_SLOT_OP]);
        switch (o) {
        case CM_OP_CONE:
            st[sp++] = cone_lv(I, 1.0);
            break;
        case CM_OP_BENT_CONE:
            st[sp++] = cone_lv(I, 2.0);
            k += CM_OP_SLOTS_BENT_CONE - 1;
            I += (CM_OP_SLOTS_BENT_CONE - 1) * CM_PRIM_STRIDE;
            break;
        case CM_OP_HALFSPACE:
            st[sp++] = {CM_ISO * std::fabs(double(I[CM_HALF_INV_RHO])), 0.0, 1.0};
            break;
        case CM_OP_SUM:
            --sp;
            st[sp - 1] = {st[sp - 1].L + st[sp].L, st[sp - 1].lo + st[sp].lo, st[sp - 1].hi + st[sp].hi};
            break;
        case CM_OP_MIN:
        case CM_OP_MAX: {
            --sp;
            const Lv a = st[sp - 1], b = st[sp];
            st[sp - 1] = o == CM_OP_MIN ? Lv{std::max(a.L, b.L), std::min(a.lo, b.lo), std::min(a.hi, b.hi)}
                                        : Lv{std::max(a.L, b.L), std::max(a.lo, b.lo), std::max(a.hi, b.hi)};
            break;
        }
        case CM_OP_DIFF: {
            --sp;
            const Lv a = st[sp - 1], b = st[sp];
            st[sp - 1] = {std::max(a.L, b.L), std::min(a.lo, 2 * CM_ISO - b.hi), std::min(a.hi, 2 * CM_ISO - b.lo)};
            break;
        }
        case CM_OP_SCALE: {
            const double w = I[CM_SCALE_W];
            const Lv a = st[sp - 1];
            st[sp - 1] = {a.L * std::fabs(w), std::min(a.lo * w, a.hi * w), std::max(a.lo * w, a.hi * w)};
            break;
        }
        case CM_OP_JOINT: {
            // -J (sum - max): |grad| <= J_hi sum L_i + (sum - max)_hi L_J
            const int m = int(I[CM_JOINT_N]);
            const Lv J = st[--sp];
            sp -= m;
            double L = 0, hi = 0;
            for (int j = 0; j < m; ++j) {
                L += st[sp + j].L;
                hi += st[sp + j].hi;
            }
            const double over = std::max(hi, 0.0);
            // the weight smoothstep(clamp(J, 0, 1)): increasing, slope at most 1.5
            const double jc = std::clamp(J.hi, 0.0, 1.0), jhi = jc * jc * (3 - 2 * jc);
            // the rounded maximum's slopes are within [0, 1] (field.h), so are those of
            // sum - smax, which lies in [0, sum]
            st[sp++] = {jhi * L + over * 1.5 * J.L, -jhi * over, 0.0};
            break;
        }
        case CM_OP_PCM: {
            const int m = int(I[CM_PCM_M]), all = m + int(I[CM_PCM_CONTACTS]);
            const int base = sp - all;
            const Lv r = pcm_lv(st + base, m, all, I[CM_PCM_W], I[CM_PCM_K], I[CM_PCM_BULGE_MAX]);
            sp = base;
            st[sp++] = r;
            break;
        }
        default:
            throw std::logic_error("trace: instruction opcode " + std::to_string(o));
        }
    }
    return sp > 0 ? st[0].L * kMargin : 0.0;
}

// The box holding the surface: the union of the terms' boxes (band 0 for a min-combined
// program: the surface, where the distance is 0, lies inside).
bool surface_box(const model::FieldProgram& prog, V3& lo, V3& hi) {
    lo = {1e300, 1e300, 1e300};
    hi = {-1e300, -1e300, -1e300};
    for (size_t i = 0; i < prog.size(); ++i) {
        model::Point a, b;
        model::term_box(prog, i, 0.0, a, b);
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], a[k]);
            hi[k] = std::max(hi[k], b[k]);
        }
    }
    return lo[0] <= hi[0];
}

struct Camera {
    V3 centre, right, up, fwd, toward;
    double scale = 0;  // pixels per unit
};

Camera frame(const TraceView& v, const V3& lo, const V3& hi) {
    Camera c;
    const double az = v.azimuth_deg * M_PI / 180.0, el = v.elevation_deg * M_PI / 180.0;
    c.toward = {std::cos(el) * std::sin(az), -std::cos(el) * std::cos(az), std::sin(el)};
    c.fwd = mul(c.toward, -1.0);
    const V3 r = cross(c.fwd, {0, 0, 1});
    c.right = dot(r, r) > 1e-12 ? unit(r) : V3{std::cos(az), std::sin(az), 0};
    c.up = unit(cross(c.right, c.fwd));
    c.centre = mul(add(lo, hi), 0.5);
    double ex = 0, ey = 0;
    if (v.use_frame && v.frame_radius > 0) {
        ex = ey = v.frame_radius;  // a ball: the same in every direction
    } else {
        for (int k = 0; k < 8; ++k) {
            const V3 p{k & 1 ? hi[0] : lo[0], k & 2 ? hi[1] : lo[1], k & 4 ? hi[2] : lo[2]};
            const V3 q = add(p, mul(c.centre, -1.0));
            ex = std::max(ex, std::fabs(dot(q, c.right)));
            ey = std::max(ey, std::fabs(dot(q, c.up)));
        }
    }
    const double w = v.width * (1 - 2 * v.margin), h = v.height * (1 - 2 * v.margin);
    c.scale = std::min(w / std::max(2 * ex, 1e-12), h / std::max(2 * ey, 1e-12));
    return c;
}

struct Setup {
    bool empty = true;
    std::shared_ptr<const TraceIndex> index;  // built here, or the caller's (not owned)
    std::vector<float> rp;
    double scale = 0;
    double back = 0;  // the rays start this far behind the centre's plane (along forward)
};

Setup setup(const model::FieldProgram& prog, const TraceView& view, TraceStats* stats, const TraceIndex* shared) {
    validate_trace_view(view);
    Setup s;
    V3 lo, hi;
    const bool any = surface_box(prog, lo, hi);
    V3 flo = lo, fhi = hi;
    if (view.use_frame)
        for (int k = 0; k < 3; ++k) {
            flo[k] = std::min(view.frame_lo[k], view.frame_hi[k]);
            fhi[k] = std::max(view.frame_lo[k], view.frame_hi[k]);
        }
    if (!any && !view.use_frame) return s;
    const Camera cam = frame(view, flo, fhi);
    s.scale = cam.scale;
    if (!any) return s;
    const double pixel = 1.0 / cam.scale;
    const auto t0 = std::chrono::steady_clock::now();
    if (shared) {
        if (shared->grid_cells != view.grid_cells || shared->pixel != pixel)
            throw std::invalid_argument("preview trace: the shared index was built for another grid or pixel size");
        s.index = std::shared_ptr<const TraceIndex>(shared, [](const TraceIndex*) {});
    } else {
        s.index = std::make_shared<const TraceIndex>(build_trace_index(prog, view.grid_cells, pixel));
    }
    if (stats) {
        stats->index_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        stats->cells = s.index->cells.size();
        stats->rows = s.index->begin.size() - 1;
        stats->entries = s.index->list.size();
    }
    s.empty = s.index->begin.size() <= 2;  // no row but the empty one
    // the rays start outside the grid
    const double back = 0.5 * std::sqrt(dot(add(hi, mul(lo, -1.0)), add(hi, mul(lo, -1.0)))) +
                        std::sqrt(dot(add(cam.centre, mul(s.index->origin, -1.0)), add(cam.centre, mul(s.index->origin, -1.0)))) +
                        4 * s.index->cell;
    s.back = back;
    const V3 origin = add(add(add(cam.centre, mul(cam.right, (0.5 - 0.5 * view.width) * pixel)),
                              mul(cam.up, (0.5 * view.height - 0.5) * pixel)),
                          mul(cam.fwd, -back));
    const V3 l = unit(add(add(mul(cam.right, view.light[0]), mul(cam.up, view.light[1])), mul(cam.toward, view.light[2])));
    const V3 hv = unit(add(l, cam.toward));
    s.rp.assign(CM_R_NPARAMS, 0.0f);
    auto put3 = [&](int at, const V3& v) {
        for (int k = 0; k < 3; ++k) s.rp[size_t(at + k)] = float(v[k]);
    };
    put3(CM_R_ORIGIN, origin);
    put3(CM_R_DX, mul(cam.right, pixel));
    put3(CM_R_DY, mul(cam.up, -pixel));
    put3(CM_R_DIR, cam.fwd);
    put3(CM_R_GRID, s.index->origin);
    s.rp[CM_R_CELL] = float(s.index->cell);
    for (int k = 0; k < 3; ++k) s.rp[size_t(CM_R_DIMS + k)] = float(s.index->dims[size_t(k)]);
    s.rp[CM_R_STEP] = float(view.min_step_px * pixel);
    s.rp[CM_R_EPS] = float(0.5 * pixel);
    put3(CM_R_LIGHT, l);
    put3(CM_R_HALF, hv);
    put3(CM_R_BASE, {double(view.base.r), double(view.base.g), double(view.base.b)});
    put3(CM_R_BG, {double(view.background.r), double(view.background.g), double(view.background.b)});
    s.rp[CM_R_AMBIENT] = view.ambient;
    s.rp[CM_R_SPECULAR] = view.specular;
    s.rp[CM_R_SHININESS] = view.shininess;
    s.rp[CM_R_BAND] = s.index->band;
    s.rp[CM_R_COMBINE] = float(prog.combine);
    s.rp[CM_R_MAXEVAL] = 65536.0f;
    s.rp[CM_R_SHADOW] = view.shadows ? 1.0f : 0.0f;
    return s;
}

void count(TraceStats* stats, const std::vector<uint32_t>& info) {
    if (!stats) return;
    stats->rays = info.size();
    for (uint32_t v : info) {
        stats->hits += (v & CM_R_HIT) ? 1 : 0;
        const uint32_t e = v & ~CM_R_HIT;
        stats->steps += e;
        stats->capped += e >= 65536u ? 1 : 0;
    }
}

}  // namespace

void validate_trace_view(const TraceView& v) {
    auto bad = [](const std::string& what) { throw std::invalid_argument("preview trace: " + what); };
    if (v.width < 1 || v.width > 4096 || v.height < 1 || v.height > 4096) bad("width and height must be in [1, 4096]");
    if (!std::isfinite(v.azimuth_deg) || !std::isfinite(v.elevation_deg)) bad("azimuth and elevation must be finite");
    if (!(v.margin >= 0 && v.margin < 0.45)) bad("margin must be in [0, 0.45)");
    if (!(v.min_step_px >= 0.05 && v.min_step_px <= 4)) bad("min_step_px must be in [0.05, 4]");
    if (v.grid_cells != 0 && (v.grid_cells < 1 || v.grid_cells > 256)) bad("grid_cells must be 0 or in [1, 256]");
    for (float x : {v.light[0], v.light[1], v.light[2], v.ambient, v.specular, v.shininess})
        if (!std::isfinite(x)) bad("light and shading parameters must be finite");
    if (v.use_frame)
        for (int k = 0; k < 3; ++k)
            if (!std::isfinite(v.frame_lo[k]) || !std::isfinite(v.frame_hi[k])) bad("frame must be finite");
    if (!(std::isfinite(v.frame_radius) && v.frame_radius >= 0)) bad("frame_radius must be finite and >= 0");
}

bool trace_box(const model::FieldProgram& prog, std::array<double, 3>& lo, std::array<double, 3>& hi) {
    return surface_box(prog, lo, hi);
}

TraceFrame trace_frame(const model::FieldProgram& prog, const TraceView& view) {
    validate_trace_view(view);
    V3 lo, hi;
    const bool any = surface_box(prog, lo, hi);
    if (view.use_frame)
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(view.frame_lo[k], view.frame_hi[k]);
            hi[k] = std::max(view.frame_lo[k], view.frame_hi[k]);
        }
    TraceFrame f;
    if (!any && !view.use_frame) return f;
    const Camera c = frame(view, lo, hi);
    f.centre = c.centre;
    f.right = c.right;
    f.up = c.up;
    f.forward = c.fwd;
    f.scale = c.scale;
    return f;
}

namespace {

// The grid over the surface's box [lo, hi]: n cells along the longest side (grid_cells, or
// cells of about 6 pixels, at most 128), centred on the box.
void place_grid(const model::FieldProgram& prog, const V3& lo, const V3& hi, int grid_cells, double pixel,
                TraceIndex& ix) {
    ix.lo = lo;
    ix.hi = hi;
    const double ext = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1e-9});
    const int n = grid_cells > 0 ? grid_cells : std::clamp(int(std::ceil(ext / (6 * pixel))), 1, 128);
    ix.cell = ext / n * (1 + 1e-6);
    ix.band = prog.is_distance() ? float(0.5 * ix.cell) : 0.0f;
    for (int k = 0; k < 3; ++k) {
        ix.dims[size_t(k)] = std::max(1, int(std::ceil((hi[k] - lo[k]) / ix.cell)));
        ix.origin[size_t(k)] = 0.5 * (lo[k] + hi[k]) - 0.5 * ix.dims[size_t(k)] * ix.cell;
    }
}

// Terms per cell by their boxes (grown by band for a min-combined program: a term is at
// least band outside), as CSR over all cells: cell c's terms are terms[begin[c] .. begin[c + 1]).
struct CellTerms {
    std::vector<uint32_t> begin, terms;
};

CellTerms terms_by_cell(const model::FieldProgram& prog, const TraceIndex& ix) {
    const size_t nx = size_t(ix.dims[0]), ny = size_t(ix.dims[1]), nz = size_t(ix.dims[2]);
    const size_t ncell = nx * ny * nz;
    std::vector<std::array<int, 6>> range(prog.size());
    CellTerms ct;
    std::vector<uint32_t>& cnt = ct.begin;
    cnt.assign(ncell + 1, 0);
    for (size_t i = 0; i < prog.size(); ++i) {
        model::Point a, b;
        model::term_box(prog, i, ix.band, a, b);
        auto& r = range[i];
        for (int k = 0; k < 3; ++k) {
            r[size_t(k)] = std::clamp(int(std::floor((a[k] - ix.origin[size_t(k)]) / ix.cell)), 0, ix.dims[size_t(k)] - 1);
            r[size_t(k + 3)] = std::clamp(int(std::floor((b[k] - ix.origin[size_t(k)]) / ix.cell)), 0, ix.dims[size_t(k)] - 1);
        }
        for (int z = r[2]; z <= r[5]; ++z)
            for (int y = r[1]; y <= r[4]; ++y)
                for (int x = r[0]; x <= r[3]; ++x) ++cnt[size_t(x) + nx * (size_t(y) + ny * size_t(z)) + 1];
    }
    for (size_t c = 0; c < ncell; ++c) cnt[c + 1] += cnt[c];
    ct.terms.resize(cnt[ncell]);
    std::vector<uint32_t> at(cnt.begin(), cnt.end() - 1);
    for (size_t i = 0; i < prog.size(); ++i) {
        const auto& r = range[i];
        for (int z = r[2]; z <= r[5]; ++z)
            for (int y = r[1]; y <= r[4]; ++y)
                for (int x = r[0]; x <= r[3]; ++x) ct.terms[at[size_t(x) + nx * (size_t(y) + ny * size_t(z))]++] = uint32_t(i);
    }
    return ct;
}

// Cull per cell with the terms' bounds over the cell's circumscribed ball: a cell that can
// hold the surface gets a row of the slots that matter there and the row's Lipschitz bound.
void cull_cells(const model::FieldProgram& prog, const CellTerms& ct, TraceIndex& ix) {
    const size_t nx = size_t(ix.dims[0]), ny = size_t(ix.dims[1]), nz = size_t(ix.dims[2]);
    const size_t ncell = nx * ny * nz;
    const bool sum = !prog.is_distance();
    const std::vector<uint32_t>& cnt = ct.begin;
    ix.cells.assign(ncell, 0);
    std::vector<double> term_lip(prog.size(), -1.0);
    const double rho = ix.cell * std::sqrt(3.0) * 0.5;
    std::vector<uint32_t> keep;
    std::vector<std::pair<double, uint32_t>> cand;
    for (size_t c = 0; c < ncell; ++c) {
        if (cnt[c] == cnt[c + 1]) continue;
        const size_t x = c % nx, y = (c / nx) % ny, z = c / (nx * ny);
        const model::Point p{ix.origin[0] + (x + 0.5) * ix.cell, ix.origin[1] + (y + 0.5) * ix.cell,
                             ix.origin[2] + (z + 0.5) * ix.cell};
        keep.clear();
        cand.clear();
        double hi_sum = 0, lo_min = 1e300, hi_min = 1e300, L = 0;
        for (uint32_t e = cnt[c]; e < cnt[c + 1]; ++e) {
            const uint32_t i = ct.terms[e];
            uint32_t slot;
            const auto [blo, bhi] = model::term_bounds(prog, i, p, rho, &slot);
            if (sum) {
                if (blo == 0.0 && bhi == 0.0) continue;  // exactly zero over the cell
                if (slot == model::kNoSlot) continue;
                hi_sum += bhi;
                keep.push_back(slot);
                if (slot == prog.bounds[i].slot) {
                    if (term_lip[i] < 0) term_lip[i] = slot_lipschitz(prog.prims.data() + size_t(slot) * CM_PRIM_STRIDE);
                    L += term_lip[i];
                } else {
                    L += slot_lipschitz(prog.prims.data() + size_t(slot) * CM_PRIM_STRIDE);
                }
            } else {
                if (blo >= ix.band) continue;  // hidden by the clamp at band
                lo_min = std::min(lo_min, blo);
                hi_min = std::min(hi_min, bhi);
                cand.push_back({blo, i});
            }
        }
        if (!sum)  // a term whose lower bound is above another's upper bound is never the min
            for (const auto& [blo, i] : cand)
                if (blo <= hi_min) {
                    keep.push_back(prog.bounds[i].slot);
                    L = std::max(L, 2 * prog.bounds[i].lipschitz * kMargin);
                }
        const bool can_hold = sum ? hi_sum >= CM_ISO : lo_min <= 0.0;
        if (!can_hold || keep.empty()) continue;
        ix.cells[c] = uint32_t(ix.begin.size() - 1);
        ix.list.insert(ix.list.end(), keep.begin(), keep.end());
        ix.begin.push_back(uint32_t(ix.list.size()));
        ix.lip.push_back(float(std::max(L, 1e-6)));
    }
}

// Chessboard distance (in cells, capped at 0xFFFF) from each empty cell to the nearest
// cell with a row, by two raster passes over the 26-neighbourhood, for the kernel's
// empty-space jumps.
void mark_empty_distances(TraceIndex& ix) {
    const size_t nx = size_t(ix.dims[0]), ny = size_t(ix.dims[1]), nz = size_t(ix.dims[2]);
    const size_t ncell = nx * ny * nz;
    const uint32_t cap = 0xFFFFu;
    std::vector<uint32_t> dist(ncell);
    for (size_t c = 0; c < ncell; ++c) dist[c] = ix.cells[c] ? 0 : cap;
    auto pass = [&](bool forward) {
        for (size_t s = 0; s < ncell; ++s) {
            const size_t c = forward ? s : ncell - 1 - s;
            if (dist[c] == 0) continue;
            const int x = int(c % nx), y = int((c / nx) % ny), z = int(c / (nx * ny));
            uint32_t best = dist[c];
            for (int dz = -1; dz <= 1; ++dz)
                for (int dy = -1; dy <= 1; ++dy)
                    for (int dx = -1; dx <= 1; ++dx) {
                        // neighbours already visited in this pass's order
                        const int lin = (dz * 3 + dy) * 3 + dx;
                        if (forward ? lin >= 0 : lin <= 0) continue;
                        const int X = x + dx, Y = y + dy, Z = z + dz;
                        if (X < 0 || Y < 0 || Z < 0 || X >= int(nx) || Y >= int(ny) || Z >= int(nz)) continue;
                        best = std::min(best, dist[size_t(X) + nx * (size_t(Y) + ny * size_t(Z))] + 1);
                    }
            dist[c] = best;
        }
    };
    pass(true);
    pass(false);
    for (size_t c = 0; c < ncell; ++c)
        if (!ix.cells[c]) ix.cells[c] = CM_R_EMPTY | std::min(dist[c], cap);
}

}  // namespace

TraceIndex build_trace_index(const model::FieldProgram& prog, int grid_cells, double pixel) {
    TraceIndex ix;
    ix.grid_cells = grid_cells;
    ix.pixel = pixel;
    ix.begin = {0, 0};  // row 0: empty
    ix.lip = {0.0f};
    V3 lo, hi;
    if (!surface_box(prog, lo, hi)) {
        ix.lo = {1, 1, 1};
        ix.hi = {0, 0, 0};
        ix.dims = {1, 1, 1};
        ix.cell = 1;
        ix.cells = {0};
        return ix;
    }
    place_grid(prog, lo, hi, grid_cells, pixel, ix);
    cull_cells(prog, terms_by_cell(prog, ix), ix);
    mark_empty_distances(ix);
    return ix;
}

// The start of a trace: the stats reset, the setup, the picture filled with the background
// (and the depth with misses); true when there is nothing to trace (the picture is the answer).
static bool begin_trace(const model::FieldProgram& prog, const TraceView& view, TraceStats* stats, Setup& s, Image& img,
                        std::vector<float>* depth, std::vector<float>* normals, const TraceIndex* index) {
    if (stats) *stats = TraceStats{};
    s = setup(prog, view, stats, index);
    img = Image(view.width, view.height, view.background);
    img.scale = s.scale;
    if (depth) depth->assign(size_t(view.width) * size_t(view.height), std::numeric_limits<float>::infinity());
    if (normals) normals->assign(3 * size_t(view.width) * size_t(view.height), 0.0f);
    if (s.empty && stats) stats->rays = uint64_t(view.width) * uint64_t(view.height);
    return s.empty;
}

// The kernel's ray parameters as depths from the centre's plane (the contract's "Depth").
static void to_depth(std::vector<float>& t, double back) {
    for (float& v : t) v = v >= CM_R_MISS ? std::numeric_limits<float>::infinity() : float(double(v) - back);
}

Image trace_host(const model::FieldProgram& prog, const TraceView& view, TraceStats* stats, std::vector<float>* depth,
                 std::vector<float>* normals, const TraceIndex* index) {
    Setup s;
    Image img;
    if (begin_trace(prog, view, stats, s, img, depth, normals, index)) return img;
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<uint32_t> info(size_t(view.width) * size_t(view.height));
    std::vector<float> th(info.size());
    for (int y = 0; y < view.height; ++y)
        for (int x = 0; x < view.width; ++x) {
            float c[3], n[3];
            const size_t i = size_t(y) * size_t(view.width) + size_t(x);
            info[i] = kern::render_pixel(uint32_t(x), uint32_t(y), s.rp.data(), prog.prims.data(), s.index->begin.data(),
                                         s.index->list.data(), s.index->cells.data(), s.index->lip.data(), c, &th[i], n);
            if (normals)
                for (size_t k = 0; k < 3; ++k) (*normals)[3 * i + k] = n[k];
            img.set(x, y, {uint8_t(kern::render_byte(c[0])), uint8_t(kern::render_byte(c[1])), uint8_t(kern::render_byte(c[2]))});
        }
    if (stats) stats->kernel_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    count(stats, info);
    if (depth) {
        to_depth(th, s.back);
        *depth = std::move(th);
    }
    return img;
}

std::vector<uint32_t> rays_over_cells(const TraceIndex& ix, const TraceFrame& f, int width, int height) {
    std::vector<uint8_t> mark(size_t(std::max(width, 0)) * size_t(std::max(height, 0)), 0);
    const size_t nx = size_t(std::max(ix.dims[0], 0)), ny = size_t(std::max(ix.dims[1], 0));
    const double half = 0.5 * std::sqrt(3.0) * ix.cell * f.scale + 0.5;  // pixels, and half a pixel more
    for (size_t c = 0; c < ix.cells.size(); ++c) {
        const uint32_t v = ix.cells[c];
        if (v == 0 || (v & CM_R_EMPTY)) continue;
        const size_t g[3] = {c % nx, (c / nx) % ny, c / (nx * ny)};
        V3 q;
        for (size_t k = 0; k < 3; ++k) q[k] = ix.origin[k] + (double(g[k]) + 0.5) * ix.cell - f.centre[k];
        const double x = 0.5 * width + f.scale * (q[0] * f.right[0] + q[1] * f.right[1] + q[2] * f.right[2]);
        const double y = 0.5 * height - f.scale * (q[0] * f.up[0] + q[1] * f.up[1] + q[2] * f.up[2]);
        // pixel centres (X + 0.5, Y + 0.5) within [x - half, x + half] x [y - half, y + half]
        const int x0 = std::max(0, int(std::ceil(x - half - 0.5))), x1 = std::min(width - 1, int(std::floor(x + half - 0.5)));
        const int y0 = std::max(0, int(std::ceil(y - half - 0.5))), y1 = std::min(height - 1, int(std::floor(y + half - 0.5)));
        for (int Y = y0; Y <= y1; ++Y)
            for (int X = x0; X <= x1; ++X) mark[size_t(Y) * size_t(width) + size_t(X)] = 1;
    }
    std::vector<uint32_t> out;
    for (size_t i = 0; i < mark.size(); ++i)
        if (mark[i]) out.push_back(uint32_t(i));
    return out;
}

Image trace(const compute::Runtime& rt, const model::FieldProgram& prog, const TraceView& view, TraceStats* stats,
            std::vector<float>* depth, std::vector<float>* normals, const TraceIndex* index,
            const std::vector<uint32_t>* rays) {
    model::check_program(prog);
    Setup s;
    Image img;
    if (begin_trace(prog, view, stats, s, img, depth, normals, index)) return img;
    const auto t0 = std::chrono::steady_clock::now();
    const size_t npix = size_t(view.width) * size_t(view.height);
    if (rays)
        for (uint32_t i : *rays)
            if (i >= npix) throw std::invalid_argument("preview trace: a ray's pixel is outside the view");
    std::vector<uint32_t> info(npix);
    std::vector<float> th(depth || rays ? npix : 0, CM_R_MISS);
    try {
        auto ro = [&](const void* p, size_t bytes) {
            return cl::Buffer(rt.context(), CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR, bytes, const_cast<void*>(p));
        };
        cl::CommandQueue q(rt.context(), rt.device());
        compute::Launch<compute::sig::render_trace> render_trace(rt.render_program());
        cl::Buffer rp = ro(s.rp.data(), s.rp.size() * 4);
        cl::Buffer prims = ro(prog.prims.data(), prog.prims.size() * 4);
        cl::Buffer begin = ro(s.index->begin.data(), s.index->begin.size() * 4);
        cl::Buffer list = ro(s.index->list.data(), s.index->list.size() * 4);
        cl::Buffer cells = ro(s.index->cells.data(), s.index->cells.size() * 4);
        cl::Buffer lip = ro(s.index->lip.data(), s.index->lip.size() * 4);
        cl::Buffer rgb(rt.context(), CL_MEM_WRITE_ONLY, npix * 3);
        cl::Buffer inf(rt.context(), CL_MEM_WRITE_ONLY, npix * 4);
        cl::Buffer dep(rt.context(), CL_MEM_WRITE_ONLY, npix * 4);
        cl::Buffer nrm(rt.context(), CL_MEM_WRITE_ONLY, npix * 12);
        constexpr size_t kLocal = 64;
        if (rays) {
            // the misses' outputs first (the background, CM_R_MISS, zero normals), then
            // the listed pixels traced over them
            std::vector<float> zero(3 * npix, 0.0f);
            q.enqueueWriteBuffer(rgb, CL_FALSE, 0, npix * 3, img.rgb.data());
            q.enqueueWriteBuffer(inf, CL_FALSE, 0, npix * 4, info.data());
            q.enqueueWriteBuffer(dep, CL_FALSE, 0, npix * 4, th.data());
            q.enqueueWriteBuffer(nrm, CL_FALSE, 0, npix * 12, zero.data());
            if (!rays->empty()) {
                const cl_uint n = cl_uint(rays->size());
                cl::Buffer px = ro(rays->data(), rays->size() * 4);
                compute::Launch<compute::sig::render_trace_list> list_trace(rt.render_program());
                list_trace(cl::EnqueueArgs(q, cl::NDRange((n + kLocal - 1) / kLocal * kLocal), cl::NDRange(kLocal)), rp,
                           prims, begin, list, cells, lip, cl_uint(view.width), n, px, rgb, inf, dep, nrm);
            }
            q.finish();  // the writes' host buffers (zero) end with this scope
        } else {
            render_trace(cl::EnqueueArgs(q, cl::NDRange((npix + kLocal - 1) / kLocal * kLocal), cl::NDRange(kLocal)),
                         rp, prims, begin, list, cells, lip, cl_uint(view.width), cl_uint(view.height), rgb, inf, dep,
                         nrm);
        }
        q.enqueueReadBuffer(rgb, CL_FALSE, 0, npix * 3, img.rgb.data());
        if (depth) q.enqueueReadBuffer(dep, CL_FALSE, 0, npix * 4, th.data());
        if (normals) q.enqueueReadBuffer(nrm, CL_FALSE, 0, npix * 12, normals->data());
        q.enqueueReadBuffer(inf, CL_TRUE, 0, npix * 4, info.data());
    } catch (const cl::Error& e) {
        throw std::runtime_error(std::string("preview trace: OpenCL ") + e.what() + ": " + compute::cl_error_name(e.err()));
    }
    if (stats) stats->kernel_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    count(stats, info);
    if (depth) {
        to_depth(th, s.back);
        *depth = std::move(th);
    }
    return img;
}

}  // namespace cambium::preview

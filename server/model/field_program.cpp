#include "model/field_program.hpp"

#include "core/versions.hpp"
#include "model/vec.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

namespace cambium::model {

double wyvill_support_for_offset(double offset) {
    // (1 - o^2/R^2)^3 = iso  =>  R = o / sqrt(1 - iso^(1/3))
    return offset / std::sqrt(1.0 - std::cbrt(double(CM_ISO)));
}

double wyvill(double d, double R) {
    if (d >= R) return 0.0;
    const double u = 1.0 - (d * d) / (R * R);
    return u * u * u;
}

namespace {

constexpr double kPi = 3.14159265358979323846;

using vec::sub;
using vec::dot;
using vec::cross;
using vec::norm;
using vec::lerp;

// Closest point of triangle abc to p (Ericson, Real-Time Collision Detection 5.1.5).
Point closest_on_triangle(const Point& p, const Point& a, const Point& b, const Point& c) {
    const Point ab = sub(b, a), ac = sub(c, a), ap = sub(p, a);
    const double d1 = dot(ab, ap), d2 = dot(ac, ap);
    if (d1 <= 0 && d2 <= 0) return a;
    const Point bp = sub(p, b);
    const double d3 = dot(ab, bp), d4 = dot(ac, bp);
    if (d3 >= 0 && d4 <= d3) return b;
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) return lerp(a, b, d1 / (d1 - d3));
    const Point cp = sub(p, c);
    const double d5 = dot(ab, cp), d6 = dot(ac, cp);
    if (d6 >= 0 && d5 <= d6) return c;
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) return lerp(a, c, d2 / (d2 - d6));
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) return lerp(b, c, (d4 - d3) / ((d4 - d3) + (d5 - d6)));
    const double den = va + vb + vc;
    if (!(std::fabs(den) > 0)) {  // degenerate triangle: fall back to its edges
        const Point q[3] = {lerp(a, b, std::clamp(d1 / std::max(dot(ab, ab), 1e-300), 0.0, 1.0)),
                            lerp(a, c, std::clamp(d2 / std::max(dot(ac, ac), 1e-300), 0.0, 1.0)), b};
        Point best = q[0];
        for (const auto& x : q)
            if (norm(sub(p, x)) < norm(sub(p, best))) best = x;
        return best;
    }
    const double v = vb / den, w = vc / den;
    return {a[0] + ab[0] * v + ac[0] * w, a[1] + ab[1] * v + ac[1] * w, a[2] + ab[2] * v + ac[2] * w};
}

struct Cone {
    Point a, b;
    double rca, rcb;   // radius at a and b (blobtree: skeleton cone radius; cone-blend: surface radius)
    double offset = 0; // blobtree iso offset d_i
    double rw0 = 0, rw1 = 0;  // cone-blend reaction wood at a and b
};

void put_cone(float* p, const Cone& c) {
    const Point ba = sub(c.b, c.a);
    const double len2 = dot(ba, ba);
    for (int k = 0; k < 3; ++k) {
        p[CM_CONE_A + k] = float(c.a[k]);
        p[CM_CONE_AXIS + k] = float(ba[k]);
    }
    p[CM_CONE_INV_LEN2] = float(1.0 / len2);
    p[CM_CONE_LEN] = float(std::sqrt(len2));
    p[CM_CONE_R0] = float(c.rca);
    p[CM_CONE_DR] = float(c.rcb - c.rca);
}

}  // namespace

double segment_distance(const Point& p, const Point& a, const Point& b) {
    const Point ab = sub(b, a);
    const double l2 = dot(ab, ab);
    const double t = l2 > 0 ? std::clamp(dot(sub(p, a), ab) / l2, 0.0, 1.0) : 0.0;
    return norm(sub(p, lerp(a, b, t)));
}

double hull4_distance(const Point& p, const Point& a, const Point& b, const Point& c, const Point& d) {
    // Inside a non-degenerate tetrahedron: 0. Otherwise the distance to the hull is the
    // distance to its boundary, which the four triangles cover (also when coplanar).
    const double vol = dot(sub(b, a), cross(sub(c, a), sub(d, a)));
    const double scale = std::max({norm(sub(b, a)), norm(sub(c, a)), norm(sub(d, a)), 1e-300});
    if (std::fabs(vol) > 1e-12 * scale * scale * scale) {
        const double s0 = dot(sub(b, p), cross(sub(c, p), sub(d, p)));
        const double s1 = dot(sub(b, a), cross(sub(c, a), sub(p, a)));
        const double s2 = dot(sub(b, a), cross(sub(p, a), sub(d, a)));
        const double s3 = dot(sub(p, a), cross(sub(c, a), sub(d, a)));
        const bool pos = vol > 0;
        if ((s0 > 0) == pos && (s1 > 0) == pos && (s2 > 0) == pos && (s3 > 0) == pos) return 0.0;
    }
    const Point* v[4] = {&a, &b, &c, &d};
    double best = INFINITY;
    for (int skip = 0; skip < 4; ++skip) {
        const Point* t[3];
        int k = 0;
        for (int j = 0; j < 4; ++j)
            if (j != skip) t[k++] = v[j];
        best = std::min(best, norm(sub(p, closest_on_triangle(p, *t[0], *t[1], *t[2]))));
    }
    return best;
}

FieldProgram build(const Skeleton& sk, const spec::Model& params) {
    return params.type == spec::ModelType::cone_blend ? build_cone_blend(sk, params) : build_blobtree(sk, params);
}

void check_program(const FieldProgram& prog) {
    auto fail = [](size_t slot, const std::string& why) {
        throw std::logic_error("field program: slot " + std::to_string(slot) + ": " + why);
    };
    if (prog.prims.size() % CM_PRIM_STRIDE != 0) fail(prog.prims.size() / CM_PRIM_STRIDE, "a partial slot");
    if (prog.combine != CM_COMBINE_SUM && prog.combine != CM_COMBINE_MIN)
        throw std::logic_error("field program: combine operator " + std::to_string(prog.combine));
    const size_t nslots = prog.prims.size() / CM_PRIM_STRIDE;
    const float* P = prog.prims.data();
    auto at = [&](size_t slot, int field) { return P[slot * CM_PRIM_STRIDE + size_t(field)]; };
    auto op_at = [&](size_t slot) { return int(at(slot, CM_SLOT_OP)); };
    auto need = [&](size_t slot, size_t n) {
        if (slot + n > nslots) fail(slot, "a record of " + std::to_string(n) + " slots runs past the program's end");
    };
    for (const PrimBounds& b : prog.bounds) {
        const size_t s = b.slot;
        need(s, 1);
        const int op = op_at(s);
        if (op != b.opcode)
            fail(s, "opcode " + std::to_string(op) + " where its bounds say " + std::to_string(b.opcode));
        switch (op) {
        case CM_OP_CONE:
        case CM_OP_CB_CONE:
            break;
        case CM_OP_CB_PAIR:
            need(s, CM_OP_SLOTS_CB_PAIR);
            break;
        case CM_OP_BENT_CONE:
            need(s, CM_OP_SLOTS_BENT_CONE);
            break;
        case CM_OP_EXPR: {
            const size_t n = size_t(at(s, CM_EXPR_N));
            need(s, 1 + n);
            int depth = 0;
            for (size_t k = 0; k < n; ++k) {
                const size_t is = s + 1 + k;
                const int iop = op_at(is);
                switch (iop) {
                case CM_OP_CONE:
                case CM_OP_HALFSPACE:
                    ++depth;
                    break;
                case CM_OP_BENT_CONE:
                    if (k + CM_OP_SLOTS_BENT_CONE > n) fail(is, "a BENT_CONE past the EXPR's end");
                    k += CM_OP_SLOTS_BENT_CONE - 1;
                    ++depth;
                    break;
                case CM_OP_SUM:
                case CM_OP_MIN:
                case CM_OP_MAX:
                case CM_OP_DIFF:
                    if (depth < 2) fail(is, "a binary instruction on fewer than two values");
                    --depth;
                    break;
                case CM_OP_SCALE:
                    if (depth < 1) fail(is, "SCALE on an empty stack");
                    break;
                case CM_OP_JOINT: {
                    const int m = int(at(is, CM_JOINT_N));
                    if (m < 2 || m + 1 > depth) fail(is, "JOINT of more values than the stack holds");
                    if (!(at(is, CM_JOINT_SMOOTH) > 0)) fail(is, "JOINT without a positive rounding width");
                    depth -= m;
                    break;
                }
                case CM_OP_PCM: {
                    const int m = int(at(is, CM_PCM_M)), c = int(at(is, CM_PCM_CONTACTS));
                    if (m < 1 || c < 0 || m + c > depth) fail(is, "PCM of more values than the stack holds");
                    depth -= m + c - 1;
                    break;
                }
                default:
                    fail(is, "instruction opcode " + std::to_string(iop) + " is not an instruction's");
                }
                if (depth > CM_EXPR_STACK) fail(is, "EXPR deeper than CM_EXPR_STACK");
            }
            if (depth != 1) fail(s, "EXPR leaves " + std::to_string(depth) + " values");
            break;
        }
        case CM_OP_PCM2:
        case CM_OP_PCMN: {
            const int m = int(at(s, CM_PCM_M));
            const size_t n = size_t(at(s, CM_PCM_ITEM_SLOTS));
            need(s, 1 + n);
            size_t k = 0;
            int items = 0;
            bool bent = false;
            while (k < n) {
                const int iop = op_at(s + 1 + k);
                if (iop != CM_OP_CONE && iop != CM_OP_BENT_CONE)
                    fail(s + 1 + k, "item opcode " + std::to_string(iop) + " is not a cone's");
                bent = bent || iop == CM_OP_BENT_CONE;
                k += size_t(item_slots(P + (s + 1 + k) * CM_PRIM_STRIDE));
                ++items;
            }
            if (k != n) fail(s, "items run past the term's slots");
            if (bent != (at(s, CM_PCM_BENT) != 0.0f)) fail(s, "bend flag does not match the items");
            const bool ok = op == CM_OP_PCM2 ? items == 2 && (m == 1 || m == 2)
                                             : m >= 3 && items == m && m <= CM_EXPR_STACK;
            if (!ok) fail(s, std::to_string(items) + " items with " + std::to_string(m) + " members");
            break;
        }
        default:
            fail(s, "opcode " + std::to_string(op) + " is not a term's");
        }
    }
}

namespace {

// Branch bases for the cone blend: a lateral (starting inside its parent), or a child at
// its parent's tip other than the one that continues the parent's axis (the tip child
// most aligned with the parent; at a fork the others are branches, not continuations).
std::vector<char> branch_bases(const Skeleton& sk) {
    const auto& nodes = sk.internodes();
    std::vector<char> base(nodes.size(), 0);
    for (size_t i = 0; i < nodes.size(); ++i) {
        const Internode& n = nodes[i];
        const Point ax = sub(n.end, n.start);
        int64_t best = -1;
        double best_cos = -2;
        for (uint32_t c : n.children) {
            const Internode& ch = nodes[c];
            if (!ch.continuation) {
                base[c] = 1;
                continue;
            }
            const Point cx = sub(ch.end, ch.start);
            const double cs = dot(ax, cx) / (norm(ax) * norm(cx));
            if (cs > best_cos) { best_cos = cs; best = c; }
            base[c] = 1;
        }
        if (best >= 0) base[size_t(best)] = 0;
    }
    return base;
}

// Reaction wood of every internode (seed 000 eq 6, docs/model.md): a branch axis starts
// at a branch base (branch_bases) and follows the children that continue it; t runs from 0 at the axis base to 1 at its farthest tip. The trunk's
// axis (from the root) gets none. Delta r is the spec's number, or "auto": from the
// static moment M = |sum over the limb of V_j (c_j - p)_horizontal| (unit density; V_j
// and c_j each internode's frustum volume and centroid, p the junction) as
// Delta r = min(0.5 r_b, 0.01 M / (pi r_b^3)), r_b the lateral's base radius
// (4 M / (pi r_b^3) is the bending stress at the branch base). A fixed Delta r is
// capped at r_b too.
struct Reaction {
    std::vector<double> rw0, rw1;  // reaction wood at each internode's start and end
};

Reaction reaction_wood(const Skeleton& sk, const spec::Model& params, const std::vector<char>& is_base) {
    const auto& nodes = sk.internodes();
    const size_t n = nodes.size();
    Reaction r;
    r.rw0.assign(n, 0.0);
    r.rw1.assign(n, 0.0);
    if (!params.reaction_wood_auto && !(params.reaction_wood > 0)) return r;
    const std::vector<uint32_t> order = sk.breadth_first();
    // Subtree volume and volume-weighted centroid sums, children before parents.
    std::vector<double> vol(n, 0.0);
    std::vector<Point> moment(n, Point{0, 0, 0});
    for (size_t k = n; k-- > 0;) {
        const uint32_t i = order[k];
        const Internode& in = nodes[i];
        const double rb = in.base_radius, rt = in.tip_radius, L = in.length();
        const double q = rb * rb + rb * rt + rt * rt;
        const double V = kPi * L * q / 3.0;
        const double zc = (rb * rb + 2 * rb * rt + 3 * rt * rt) / (4.0 * q);  // frustum centroid along the axis
        const Point c = lerp(in.start, in.end, zc);
        vol[i] += V;
        for (int d = 0; d < 3; ++d) moment[i][d] += V * c[d];
        if (in.parent >= 0) {
            vol[in.parent] += vol[i];
            for (int d = 0; d < 3; ++d) moment[in.parent][d] += moment[i][d];
        }
    }
    // Arc length along each axis: s0 at each internode's start, and each axis' length.
    std::vector<double> s0(n, 0.0);
    std::vector<uint32_t> axis(n, 0);
    std::vector<double> axis_len(n, 0.0);  // indexed by the axis' base internode
    for (uint32_t i : order) {
        const Internode& in = nodes[i];
        if (in.parent < 0 || is_base[i]) {
            axis[i] = i;
            s0[i] = 0;
        } else {
            axis[i] = axis[in.parent];
            s0[i] = s0[in.parent] + nodes[in.parent].length();
        }
        axis_len[axis[i]] = std::max(axis_len[axis[i]], s0[i] + in.length());
    }
    std::vector<double> dr(n, 0.0);  // per axis base
    for (uint32_t i = 0; i < n; ++i) {
        const Internode& in = nodes[i];
        if (in.parent < 0 || !is_base[i]) continue;
        const double rb = in.base_radius;
        double d = params.reaction_wood;
        if (params.reaction_wood_auto) {
            const double hx = moment[i][0] - vol[i] * in.start[0], hy = moment[i][1] - vol[i] * in.start[1];
            const double M = std::sqrt(hx * hx + hy * hy);
            d = 0.01 * M / (kPi * rb * rb * rb);
        }
        dr[i] = std::min(d, 0.5 * rb * (params.reaction_wood_auto ? 1.0 : 2.0));
    }
    for (uint32_t i = 0; i < n; ++i) {
        const uint32_t ax = axis[i];
        const double d = dr[ax];
        if (!(d > 0)) continue;
        const double len = axis_len[ax];
        r.rw0[i] = d * (1.0 - s0[i] / len);
        r.rw1[i] = d * std::max(0.0, 1.0 - (s0[i] + nodes[i].length()) / len);
    }
    return r;
}

Cone cb_cone(const Internode& in, const Reaction& rw, size_t i) {
    Cone c;
    c.a = in.start;
    c.b = in.end;
    c.rca = in.base_radius;
    c.rcb = in.tip_radius;
    c.rw0 = rw.rw0[i];
    c.rw1 = rw.rw1[i];
    return c;
}

void put_cb(float* p, const Cone& c, const std::array<float, 3>& y) {
    put_cone(p, c);
    p[CM_CB_RW0] = float(c.rw0);
    p[CM_CB_RW_SLOPE] = float(c.rw1 - c.rw0);
    for (int k = 0; k < 3; ++k) p[CM_CB_Y + k] = y[k];
}

double cone_rmax(const Cone& c) { return std::max(c.rca, c.rcb) + std::max(c.rw0, c.rw1); }
double cone_rmin(const Cone& c) { return std::min(c.rca, c.rcb); }

}  // namespace

FieldProgram build_cone_blend(const Skeleton& sk, const spec::Model& params) {
    FieldProgram prog;
    prog.combine = CM_COMBINE_MIN;
    const auto& nodes = sk.internodes();
    const std::vector<char> is_base = branch_bases(sk);
    const Reaction rw = reaction_wood(sk, params, is_base);
    // z is up: compression wood (gymnosperms) on the underside, tension wood
    // (angiosperms) on the upper side.
    const std::array<float, 3> y = params.division == spec::Division::gymnosperm ? std::array<float, 3>{0, 0, -1}
                                                                     : std::array<float, 3>{0, 0, 1};
    const bool linear = params.radius_blend == spec::RadiusBlend::linear;
    prog.prims.reserve(nodes.size() * 2 * CM_PRIM_STRIDE);
    prog.bounds.reserve(nodes.size());
    for (size_t i = 0; i < nodes.size(); ++i) {
        const Internode& in = nodes[i];
        const Cone child = cb_cone(in, rw, i);
        PrimBounds b;
        b.slot = uint32_t(prog.prims.size() / CM_PRIM_STRIDE);
        b.internode = int32_t(i);
        if (in.parent < 0) {
            if (!in.children.empty()) continue;  // its pairs with its children cover it
            float p[CM_PRIM_STRIDE] = {};
            put_cb(p, child, y);
            p[CM_SLOT_OP] = float(CM_OP_CB_CONE);
            prog.prims.insert(prog.prims.end(), p, p + CM_PRIM_STRIDE);
            b.opcode = CM_OP_CB_CONE;
            b.a = child.a;
            b.b = child.b;
            const double len = in.length();
            b.lipschitz = 1.0 + (std::fabs(child.rcb - child.rca) + std::fabs(child.rw1 - child.rw0)) / len;
            b.rmin = cone_rmin(child);
            b.rmax = cone_rmax(child);
            prog.bounds.push_back(b);
            continue;
        }
        const Internode& par = nodes[in.parent];
        const Cone parent = cb_cone(par, rw, size_t(in.parent));
        float p[CM_OP_SLOTS_CB_PAIR * CM_PRIM_STRIDE] = {};
        // Slot 0 holds the blend and the swelling where a lone cone holds y (slot 1
        // carries y for both cones).
        put_cb(p, parent, y);
        put_cb(p + CM_PRIM_STRIDE, child, y);
        p[CM_SLOT_OP] = float(CM_OP_CB_PAIR);
        p[CM_CBP_BLEND] = linear ? 1.0f : 0.0f;
        p[CM_CBP_SWELL] = 0.0f;  // no swelling unless set below
        p[CM_CBP_SWELL_SPAN] = 0.0f;
        double swell = 0;
        if (params.swelling && is_base[i]) {
            // Cubic swelling: the lateral's radius reaches its parent's at the point where
            // their skeletons meet, fading over swelling_extent parent radii.
            const double rp = par.base_radius + in.parent_t * (par.tip_radius - par.base_radius);
            swell = std::max(0.0, rp - in.base_radius);
            const double ext = std::min(params.swelling_extent * rp, in.length());
            if (swell > 0) {
                p[CM_CBP_SWELL] = float(swell);
                p[CM_CBP_SWELL_SPAN] = float(in.length() / ext);
            }
        }
        p[CM_PRIM_STRIDE + CM_SLOT_OP] = 0.0f;  // continuation slot
        prog.prims.insert(prog.prims.end(), p, p + CM_OP_SLOTS_CB_PAIR * CM_PRIM_STRIDE);
        b.opcode = CM_OP_CB_PAIR;
        b.a = parent.a;
        b.b = parent.b;
        b.a2 = child.a;
        b.b2 = child.b;
        b.rmin = std::min(cone_rmin(parent), cone_rmin(child));
        b.rmax = std::max(cone_rmax(parent), cone_rmax(child) + swell);
        prog.bounds.push_back(b);
    }
    prog.description = describe(params);
    check_program(prog);
    return prog;
}

nlohmann::json describe_json(const spec::Model& params) {
    if (params.type == spec::ModelType::cone_blend)
        return {{"type", "cone-blend"},
                {"version", versions::cone_blend},
                {"radius_blend", spec::radius_blend_name(params.radius_blend)},
                {"swelling", params.swelling},
                {"swelling_extent", params.swelling_extent},
                {"division", spec::division_name(params.division)},
                {"reaction_wood", params.reaction_wood_auto ? nlohmann::json("auto") : nlohmann::json(params.reaction_wood)}};
    nlohmann::json d = {{"type", spec::model_type_name(params.type)},
            {"version", versions::blobtree},
            {"bulge_reduction", params.bulge_reduction},
            {"bulge_factor", params.bulge_factor},
            {"joint_union", params.joint_union},
            {"junction", spec::junction_name(params.junction)},
            {"ridge_offsets", params.ridge_offsets},
            {"pcm_width", params.pcm_width},
            {"pcm_bulge", params.pcm_bulge},
            {"collar_bulge", params.collar_bulge},
            {"bend", params.bend}};
    // named only when on, so the keys of round tips (every earlier result) hold
    if (params.tip_buds) d["tips"] = {{"bud_length", params.bud_length}, {"bud_width", params.bud_width}};
    return d;
}

std::string describe(const spec::Model& params) { return describe_json(params).dump(); }

double cone_slot_distance(const float* P, const Point& p) {
    const double dx = p[0] - P[CM_CONE_A], dy = p[1] - P[CM_CONE_A + 1], dz = p[2] - P[CM_CONE_A + 2];
    const double bx = P[CM_CONE_AXIS], by = P[CM_CONE_AXIS + 1], bz = P[CM_CONE_AXIS + 2];
    const double len2 = bx * bx + by * by + bz * bz;
    const double traw = (dx * bx + dy * by + dz * bz) / len2;
    const double t = std::clamp(traw, 0.0, 1.0);
    const double ex = dx - traw * bx, ey = dy - traw * by, ez = dz - traw * bz;
    const double h = std::sqrt(ex * ex + ey * ey + ez * ez);
    const double dr = std::max(h - (double(P[CM_CONE_R0]) + t * double(P[CM_CONE_DR])), 0.0);
    const double ax = (traw - t) * std::sqrt(len2);
    return std::sqrt(ax * ax + dr * dr);
}

double prim_distance(const FieldProgram& prog, size_t i, const Point& p) {
    return cone_slot_distance(prog.prims.data() + size_t(prog.bounds[i].slot) * CM_PRIM_STRIDE, p);
}

namespace {
[[noreturn]] void bad_term(const char* what, const PrimBounds& b) {
    throw std::logic_error(std::string(what) + ": term at slot " + std::to_string(b.slot) + " has opcode " +
                           std::to_string(b.opcode) + ", not a term's");
}
}  // namespace

void term_box(const FieldProgram& prog, size_t i, double band, Point& lo, Point& hi) {
    const PrimBounds& b = prog.bounds[i];
    double grow = 0;
    switch (b.opcode) {
    case CM_OP_EXPR:
    case CM_OP_BENT_CONE:
    case CM_OP_PCM2:
    case CM_OP_PCMN:
        lo = b.box_lo;
        hi = b.box_hi;
        return;
    case CM_OP_CONE:
        grow = b.support_radius;
        break;
    case CM_OP_CB_CONE:
    case CM_OP_CB_PAIR:
        grow = b.rmax + band;
        break;
    default:
        bad_term("term_box", b);
    }
    for (int k = 0; k < 3; ++k) {
        lo[k] = std::min(b.a[k], b.b[k]);
        hi[k] = std::max(b.a[k], b.b[k]);
        if (b.opcode == CM_OP_CB_PAIR) {
            lo[k] = std::min({lo[k], b.a2[k], b.b2[k]});
            hi[k] = std::max({hi[k], b.a2[k], b.b2[k]});
        }
        lo[k] -= grow;
        hi[k] += grow;
    }
}

std::pair<double, double> term_bounds(const FieldProgram& prog, size_t i, const Point& p, double rho, uint32_t* slot) {
    const PrimBounds& b = prog.bounds[i];
    if (slot) *slot = b.slot;
    switch (b.opcode) {
    case CM_OP_EXPR:
    case CM_OP_BENT_CONE:
    case CM_OP_PCM2:
    case CM_OP_PCMN:
        return expr_bounds(prog, i, p, rho, slot);
    case CM_OP_CONE: {
        const double d = prim_distance(prog, i, p);
        const double dlow = std::max(0.0, d - b.lipschitz * rho);
        const double dhigh = d + b.lipschitz * rho;
        if (dlow >= b.support) return {0.0, 0.0};  // exactly zero over the ball
        // float rounding margin: the kernel works in float on values in [0, 1]
        return {wyvill(dhigh, b.support) - 1e-5, wyvill(dlow, b.support) + 1e-5};
    }
    case CM_OP_CB_CONE:
    case CM_OP_CB_PAIR:
        break;
    default:
        bad_term("term_bounds", b);
    }
    // Distances in float carry a rounding error relative to the coordinates' size.
    const double scale = std::max({std::fabs(p[0]), std::fabs(p[1]), std::fabs(p[2])}) + rho + b.rmax;
    const double eps = 1e-6 + 1e-6 * scale;
    if (b.opcode == CM_OP_CB_CONE) {
        const float* P = prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
        // f = d - r(t) - rw(t) (1 + n.y) / 2 with |grad| <= lipschitz except for the
        // reaction term's direction factor, bounded by its range instead.
        const Point ab = sub(b.b, b.a);
        const double t = std::clamp(dot(sub(p, b.a), ab) / dot(ab, ab), 0.0, 1.0);
        const double d = norm(sub(p, lerp(b.a, b.b, t)));
        const double r = double(P[CM_CONE_R0]) + t * double(P[CM_CONE_DR]);
        const double rw = std::max(double(P[CM_CB_RW0]), double(P[CM_CB_RW0]) + double(P[CM_CB_RW_SLOPE]));
        const double f = d - r;
        return {f - b.lipschitz * rho - rw - eps, f + b.lipschitz * rho + eps};
    }
    // CB_PAIR: the segment joining the closest points lies in the hull of both
    // skeletons, so e(x) >= dist(x, hull); and e(x) <= min(d1, d2). r(x) is a convex
    // combination of the two cones' radii (plus swelling and reaction wood, both >= 0),
    // so it lies in [rmin, rmax]. Distances are 1-Lipschitz.
    // For the upper bound r(x) >= min(r1(x), r2(x)) >= the cones' own radii at the
    // closest points (swelling and reaction wood only add), each Lipschitz with
    // |slope| / length.
    const double dh = hull4_distance(p, b.a, b.b, b.a2, b.b2);
    const float* P = prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
    const float* Q = P + CM_PRIM_STRIDE;
    auto cone_at = [&](const Point& a, const Point& bb, const float* S, double& dist, double& lip) {
        const Point ab = sub(bb, a);
        const double t = std::clamp(dot(sub(p, a), ab) / dot(ab, ab), 0.0, 1.0);
        dist = norm(sub(p, lerp(a, bb, t)));
        lip = std::fabs(double(S[CM_CONE_DR])) / norm(ab);
        return double(S[CM_CONE_R0]) + t * double(S[CM_CONE_DR]);
    };
    double d1, d2, l1, l2;
    const double r1 = cone_at(b.a, b.b, P, d1, l1);
    const double r2 = cone_at(b.a2, b.b2, Q, d2, l2);
    const double upper = std::min(d1, d2) - std::min(r1, r2) + rho * (1.0 + std::max(l1, l2));
    // For the lower bound r(x) <= max(r1(x), r2(x)) with each radius at most its value at
    // p's closest point plus its Lipschitz change over the ball, the reaction wood's
    // largest value on that cone and (on the child) the swelling.
    auto rw_max = [](const float* S) { return std::max(double(S[CM_CB_RW0]), double(S[CM_CB_RW0]) + double(S[CM_CB_RW_SLOPE])); };
    const double r1max = r1 + l1 * rho + rw_max(P);
    const double r2max = r2 + l2 * rho + rw_max(Q) + double(P[CM_CBP_SWELL]);
    const double rhi = std::min(b.rmax, std::max(r1max, r2max));
    return {dh - rho - rhi - eps, upper + eps};
}

}  // namespace cambium::model

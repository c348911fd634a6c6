// The BlobTree model (seed 001 sections 3.1-3.6) flattened into field-program terms.
//
// Every internode's skeletal cone appears in exactly one term. A term is a plain CONE
// (summed) where no operator applies, or an EXPR: a postfix program (kernels/field.h)
// for a junction's PCM group, a lateral's PCM collar, a saw cut, a scar or a bend.
// The rules, in the order they are applied:
//  1. Descendants of a pruned or scarred internode are dropped.
//  2. Tip junction of an internode A with k children at its tip (the branches B_i):
//     "ridge" with k >= 2: the B_i are combined by PCM (eq 4) and summed with A (eq 5);
//     each B_i is displaced from the branching point along its axis by
//     delta_Bi = r_A - r_i (eq 6; r_A A's tip radius, r_i B_i's base radius); A's tip is
//     moved back by delta_A = 2.75 max(r_i) - r_A (eq 7, which folds in the paper's
//     lengthening of A by r_A - max(r_i); r_i there is each branch's tip radius, as r_Bt
//     in eq 3: with base radii A shrinks to a neck below the junction). Otherwise (smooth, or one branch) with
//     bulge_reduction: delta_A = bulge_factor max(r_Bi,t) (eq 3).
//  3. A lateral L starting inside A in a "ridge" junction is displaced by
//     r_A(t) - r_L and combined with A's field by PCM as a contact (a collar): the term
//     is PCM(members {L}, contacts {A}).
//  4. pruned: the cone intersected (CSG min) with a half-space at the cut; scar: a stub
//     plus a negative-field primitive at the parent's surface.
//  5. bend: a Barr bend of the cone (docs/model.md), endpoints kept.
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "model/field_program.hpp"
#include "model/vec.hpp"

namespace cambium::model {

using namespace vec;

double pcm_deform(double s, double w, double k) {
    const double u = std::clamp(s / w, -1.0, 0.0);
    return w * (1 + u) * (1 + u) * (k * u * u - u) - std::max(s, 0.0);
}

double pcm_bulge_max(double w, double k) {
    double best = 0;
    for (int i = 0; i <= 2000; ++i) best = std::max(best, pcm_deform(-w * i / 2000.0, w, k));
    // the sampled maximum is within (w / 2000)^2 * |d''| of the true one
    return best + 1e-6 * w * (1 + k);
}

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kMaxPcmGroup = CM_EXPR_STACK - 1;  // members + contacts on the stack at once

// A world-space skeletal cone with its texture frame.
struct Cone {
    P3 a, b;
    double rb = 0, rt = 0;   // nominal radii at a and b
    double v0 = 0;           // texture v at a
    P3 e1{1, 0, 0};          // texture u = 0 direction, perpendicular to b - a
    // Barr bend (angle theta > 0): the cone follows a circular arc from a to b.
    double bend = 0;
    // The iso offset of its Wyvill slot (cone_slot): < 0 for the nominal min(rb, rt).
    double offset = -1;
};

// Wyvill cone slot in the frame where the cone runs from `a` along `ab` (field.h), its
// surface `offset` outside the inner cone (default min(rb, rt): a lone cone's nominal
// radii; a larger one makes the inner cone's radius negative towards a point, which keeps
// the surface at the nominal radius while the field's support stays that of `offset`).
void cone_slot(float* p, const P3& a, const P3& ab, double rb, double rt, double v0, const P3& e1,
               double offset = -1) {
    if (offset < 0) offset = std::min(rb, rt);
    const double R = wyvill_support_for_offset(offset);
    const double len2 = dot(ab, ab);
    for (int k = 0; k < 3; ++k) {
        p[CM_CONE_A + k] = float(a[k]);
        p[CM_CONE_AXIS + k] = float(ab[k]);
        p[CM_CONE_E1 + k] = float(e1[k]);
    }
    p[CM_SLOT_OP] = float(CM_OP_CONE);
    p[CM_CONE_INV_LEN2] = float(1.0 / len2);
    p[CM_CONE_LEN] = float(std::sqrt(len2));
    p[CM_CONE_R0] = float(rb - offset);
    p[CM_CONE_INV_SUPPORT2] = float(1.0 / (R * R));
    p[CM_CONE_DR] = float(rt - rb);
    p[CM_CONE_V0] = float(v0);
}

double support_radius(double rb, double rt, double offset = -1) {
    if (offset < 0) offset = std::min(rb, rt);
    return std::max(rb, rt) - offset + wyvill_support_for_offset(offset);
}

// The bend of a cone: circle through a and b whose tangent at a is turned by theta
// away from the parent's axis `pv` (unit), in the plane of the chord and pv.
struct BendFrame {
    P3 C, er, et, ez;
    double R = 0, arc = 0;
};
bool bend_frame(const Cone& c, const P3& pv, BendFrame& f) {
    const P3 chord = sub(c.b, c.a);
    const double len = norm(chord);
    const P3 u = mul(chord, 1.0 / len);
    const double uv = dot(u, pv);
    P3 n = sub(mul(u, uv), pv);  // perpendicular to u, pointing away from the parent's axis
    const double nn = norm(n);
    if (nn < 0.02) return false;  // collinear with the basal internode (within ~1 degree): not bent
    n = mul(n, 1.0 / nn);
    double theta = c.bend * kPi / 180.0;
    // Keep the circle's radius at least twice the cone's support, so the warp is one to
    // one over everything the cone's field reaches.
    const double sup = support_radius(c.rb, c.rt);
    const double max_sin = len / (4.0 * sup);
    if (max_sin < 1.0) theta = std::min(theta, std::asin(max_sin));
    if (!(theta > 1e-4)) return false;
    f.et = add(mul(u, std::cos(theta)), mul(n, std::sin(theta)));
    f.R = len / (2.0 * std::sin(theta));
    f.arc = 2.0 * theta * f.R;
    // centre: from a, perpendicular to the tangent, towards the chord
    const P3 towards = unit(sub(u, mul(f.et, dot(u, f.et))));
    f.C = add(c.a, mul(towards, f.R));
    f.er = mul(towards, -1.0);
    f.ez = cross(f.er, f.et);
    return true;
}

class Writer {
public:
    explicit Writer(FieldProgram& prog) : prog_(prog) {}

    // Starts a term; `expr` false emits a single plain CONE term.
    void begin(int32_t internode) {
        slots_.clear();
        depth_ = max_depth_ = 0;
        has_box_ = false;
        internode_ = internode;
    }
    void cone(const Cone& c, const P3* parent_axis) {
        float s[CM_OP_SLOTS_BENT_CONE * CM_PRIM_STRIDE] = {};
        BendFrame bf;
        const double sup = support_radius(c.rb, c.rt, c.offset);
        if (c.bend > 0 && parent_axis && bend_frame(c, *parent_axis, bf)) {
            cone_slot(s, P3{0, 0, 0}, P3{bf.arc, 0, 0}, c.rb, c.rt, c.v0, P3{0, 1, 0}, c.offset);
            s[CM_SLOT_OP] = float(CM_OP_BENT_CONE);
            float* B = s + CM_PRIM_STRIDE;
            // The slot's frame is turned to the arc's middle (field.h): e_r, e_t there, so
            // that the arc spans the angles [-Theta / 2, Theta / 2] about e_r.
            const double half = bf.arc / (2 * bf.R);
            const P3 er = add(mul(bf.er, std::cos(half)), mul(bf.et, std::sin(half)));
            const P3 et = sub(mul(bf.et, std::cos(half)), mul(bf.er, std::sin(half)));
            for (int k = 0; k < 3; ++k) {
                B[CM_BEND_C + k] = float(bf.C[k]);
                B[CM_BEND_ER + k] = float(er[k]);
                B[CM_BEND_ET + k] = float(et[k]);
                B[CM_BEND_EZ + k] = float(bf.ez[k]);
            }
            B[CM_BEND_R] = float(bf.R);
            // Past an end by an angle alpha the field is 0 (its distance is at least R alpha
            // >= its Wyvill support Rw); alpha covers the kernels' atan error (measured 2.0e-4
            // rad at |y| = |x|, field_math.inc) with a margin. Within 45 degrees of e_r for
            // beta = Theta / 2 + alpha (every bend up to 16 degrees: R >= 2 support keeps
            // alpha below 28.7 degrees) the kernels take the angle by the one-sided
            // polynomial, clamped at 45 degrees, where the field is 0 already
            // (CM_BEND_ATAN 0); else (1) by the full fast_atan2.
            {
                const double Rw = 1.0 / std::sqrt(double(s[CM_CONE_INV_SUPPORT2]));
                const double alpha = 1.0002 * Rw / bf.R + 5e-4;
                B[CM_BEND_ATAN] = half + alpha <= 0.25 * kPi - 1e-4 ? 0.0f : 1.0f;
            }
            // The step culling's bound of the angle past an end (eval.cl far_bits16), in
            // place of the texture frame (a bent cone's is fixed: field_math.inc); the
            // slots' unnamed floats are 0 (slot 0's last: cone_slot's e1 z).
            s[CM_BENT_SIN_HALF] = float(std::sin(half));
            s[CM_BENT_COS_HALF] = float(std::cos(half));
            slots_.insert(slots_.end(), s, s + CM_OP_SLOTS_BENT_CONE * CM_PRIM_STRIDE);
            // The arc, sampled, grown by the support and the sampling's sagitta.
            const double theta = bf.arc / (2 * bf.R);
            const int n = 16;
            const double sag = bf.R * (1 - std::cos(theta / n)) + 1e-9;
            for (int k = 0; k <= n; ++k) {
                const double phi = 2 * theta * k / n;
                const P3 q = add(bf.C, add(mul(bf.er, bf.R * std::cos(phi)), mul(bf.et, bf.R * std::sin(phi))));
                grow(q, sup + sag);
            }
        } else {
            cone_slot(s, c.a, sub(c.b, c.a), c.rb, c.rt, c.v0, c.e1, c.offset);
            slots_.insert(slots_.end(), s, s + CM_PRIM_STRIDE);
            grow(c.a, sup);
            grow(c.b, sup);
        }
        push();
    }
    // A Wyvill line segment with support R (a negative-field primitive before SCALE).
    void segment(const P3& a, const P3& b, double R) {
        float s[CM_PRIM_STRIDE] = {};
        const P3 ab = sub(b, a);
        const double len2 = dot(ab, ab);
        for (int k = 0; k < 3; ++k) {
            s[CM_CONE_A + k] = float(a[k]);
            s[CM_CONE_AXIS + k] = float(ab[k]);
        }
        s[CM_SLOT_OP] = float(CM_OP_CONE);
        s[CM_CONE_INV_LEN2] = float(1.0 / len2);
        s[CM_CONE_LEN] = float(std::sqrt(len2));
        s[CM_CONE_INV_SUPPORT2] = float(1.0 / (R * R));
        // e1 = 0: no texture weight (field_math.inc cone_uv_acc)
        slots_.insert(slots_.end(), s, s + CM_PRIM_STRIDE);
        grow(a, R);
        grow(b, R);
        push();
    }
    // The joint weight: a Wyvill point field at p of support flat + fall, scaled so that
    // it reaches 1 at `flat` from p (JOINT clamps it to 1 within; no texture).
    void ball(const P3& p, double flat, double fall) {
        const double R = flat + fall, q = flat / R;
        segment(p, add(p, P3{0, 0, 1e-3 * R}), R);
        scale(1.0 / std::pow(1.0 - q * q, 3));
    }
    // JOINT over the n values below the top one, the maximum rounded over `smooth` (field.h).
    void joint(int n, double smooth) {
        float s[CM_PRIM_STRIDE] = {};
        s[CM_SLOT_OP] = float(CM_OP_JOINT);
        s[CM_JOINT_N] = float(n);
        s[CM_JOINT_SMOOTH] = float(smooth);
        slots_.insert(slots_.end(), s, s + CM_PRIM_STRIDE);
        depth_ -= n;
    }
    // Narrows the term's box to the one around p of half-size r (a term that is 0 beyond it).
    void clip_box(const P3& p, double r) {
        for (int k = 0; k < 3; ++k) {
            lo_[k] = std::max(lo_[k], p[k] - r);
            hi_[k] = std::min(hi_[k], p[k] + r);
        }
    }
    void halfspace(const P3& p, const P3& n, double rho) {
        float s[CM_PRIM_STRIDE] = {};
        for (int k = 0; k < 3; ++k) {
            s[CM_HALF_P + k] = float(p[k]);
            s[CM_HALF_N + k] = float(n[k]);
        }
        s[CM_SLOT_OP] = float(CM_OP_HALFSPACE);
        s[CM_HALF_INV_RHO] = float(1.0 / rho);
        slots_.insert(slots_.end(), s, s + CM_PRIM_STRIDE);
        push();  // unbounded: adds nothing to the box (only ever under MIN with a cone)
    }
    void op(int code) {
        float s[CM_PRIM_STRIDE] = {};
        s[CM_SLOT_OP] = float(code);
        slots_.insert(slots_.end(), s, s + CM_PRIM_STRIDE);
        --depth_;
    }
    void scale(double w) {
        float s[CM_PRIM_STRIDE] = {};
        s[CM_SLOT_OP] = float(CM_OP_SCALE);
        s[CM_SCALE_W] = float(w);
        slots_.insert(slots_.end(), s, s + CM_PRIM_STRIDE);
    }
    void pcm(int members, int contacts, double w, double k) {
        float s[CM_PRIM_STRIDE] = {};
        s[CM_SLOT_OP] = float(CM_OP_PCM);
        s[CM_PCM_M] = float(members);
        s[CM_PCM_CONTACTS] = float(contacts);
        s[CM_PCM_W] = float(w);
        s[CM_PCM_K] = float(k);
        s[CM_PCM_BULGE_MAX] = float(pcm_bulge_max(w, k));  // for the bounds only
        slots_.insert(slots_.end(), s, s + CM_PRIM_STRIDE);
        depth_ -= members + contacts - 1;
    }
    // Emits the term: a lone unbent cone as a plain CONE, anything else as an EXPR.
    void end() {
        if (depth_ != 1) throw std::logic_error("blobtree: term leaves " + std::to_string(depth_) + " values");
        PrimBounds b;
        b.slot = uint32_t(prog_.prims.size() / CM_PRIM_STRIDE);
        b.internode = internode_;
        b.box_lo = lo_;
        b.box_hi = hi_;
        const size_t n = slots_.size() / CM_PRIM_STRIDE;
        const float* last = slots_.data() + (n - 1) * CM_PRIM_STRIDE;
        const bool items_only = [&] {  // every slot before the last is a cone item
            for (size_t k = 0; k + 1 < n; ++k) {
                const int op = int(slots_[k * CM_PRIM_STRIDE + CM_SLOT_OP]);
                if (op == CM_OP_BENT_CONE) k += CM_OP_SLOTS_BENT_CONE - 1;
                else if (op != CM_OP_CONE) return false;
            }
            return true;
        }();
        // PCM2 and PCMN headers: the PCM instruction's members and parameters, and the items'
        // slots (a bent item takes two)
        auto pcm_header = [&](float* h, int op, size_t items) {
            h[CM_SLOT_OP] = float(op);
            h[CM_PCM_M] = last[CM_PCM_M];
            h[CM_PCM_ITEM_SLOTS] = float(n - 1);
            h[CM_PCM_BENT] = n - 1 > items ? 1.0f : 0.0f;
            h[CM_PCM_W] = last[CM_PCM_W];
            h[CM_PCM_K] = last[CM_PCM_K];
            h[CM_PCM_BULGE_MAX] = last[CM_PCM_BULGE_MAX];
        };
        const int last_op = int(last[CM_SLOT_OP]);
        if (last_op == CM_OP_PCM && int(last[CM_PCM_M]) + int(last[CM_PCM_CONTACTS]) == 2 && items_only) {
            // The common two-value PCM: a PCM2 term, in registers.
            float h[CM_PRIM_STRIDE] = {};
            pcm_header(h, CM_OP_PCM2, 2);
            prog_.prims.insert(prog_.prims.end(), h, h + CM_PRIM_STRIDE);
            prog_.prims.insert(prog_.prims.end(), slots_.begin(), slots_.end() - CM_PRIM_STRIDE);
            b.opcode = CM_OP_PCM2;
            b.instructions = uint32_t(n - 1);
            prog_.bounds.push_back(b);
            return;
        }
        if (last_op == CM_OP_PCM && int(last[CM_PCM_CONTACTS]) == 0 && int(last[CM_PCM_M]) >= 3 && items_only) {
            // PCM of three or more members: a PCMN term, without the stack machine.
            float h[CM_PRIM_STRIDE] = {};
            pcm_header(h, CM_OP_PCMN, size_t(last[CM_PCM_M]));
            prog_.prims.insert(prog_.prims.end(), h, h + CM_PRIM_STRIDE);
            prog_.prims.insert(prog_.prims.end(), slots_.begin(), slots_.end() - CM_PRIM_STRIDE);
            b.opcode = CM_OP_PCMN;
            b.instructions = uint32_t(n - 1);
            prog_.bounds.push_back(b);
            return;
        }
        if (n == CM_OP_SLOTS_BENT_CONE && int(slots_[CM_SLOT_OP]) == CM_OP_BENT_CONE) {
            b.opcode = CM_OP_BENT_CONE;  // a lone bent cone: a term of its own, no stack
            b.instructions = CM_OP_SLOTS_BENT_CONE;
        } else if (n == 1 && int(slots_[CM_SLOT_OP]) == CM_OP_CONE) {
            b.opcode = CM_OP_CONE;
            const float* P = slots_.data();
            b.a = {P[CM_CONE_A], P[CM_CONE_A + 1], P[CM_CONE_A + 2]};
            b.b = {double(P[CM_CONE_A]) + P[CM_CONE_AXIS], double(P[CM_CONE_A + 1]) + P[CM_CONE_AXIS + 1],
                   double(P[CM_CONE_A + 2]) + P[CM_CONE_AXIS + 2]};
            const double R = 1.0 / std::sqrt(double(P[CM_CONE_INV_SUPPORT2]));
            b.support = R;
            b.support_radius = std::max(double(P[CM_CONE_R0]), double(P[CM_CONE_R0]) + P[CM_CONE_DR]) + R;
            const double slope = double(P[CM_CONE_DR]) / double(P[CM_CONE_LEN]);
            b.lipschitz = std::sqrt(1.0 + slope * slope);
        } else {
            float h[CM_PRIM_STRIDE] = {};
            h[CM_SLOT_OP] = float(CM_OP_EXPR);
            h[CM_EXPR_N] = float(n);
            h[CM_EXPR_DEPTH] = float(max_depth_);
            prog_.prims.insert(prog_.prims.end(), h, h + CM_PRIM_STRIDE);
            b.opcode = CM_OP_EXPR;
            b.instructions = uint32_t(n);
        }
        prog_.prims.insert(prog_.prims.end(), slots_.begin(), slots_.end());
        prog_.bounds.push_back(b);
    }

    static P3 any_perpendicular(const P3& axis) {
        const P3 u = unit(axis);
        const P3 ref = std::fabs(u[2]) < 0.9 ? P3{0, 0, 1} : P3{1, 0, 0};
        return unit(cross(ref, u));
    }

private:
    void push() {
        ++depth_;
        max_depth_ = std::max(max_depth_, depth_);
        if (max_depth_ > CM_EXPR_STACK) throw std::logic_error("blobtree: expression deeper than CM_EXPR_STACK");
    }
    void grow(const P3& p, double r) {
        for (int k = 0; k < 3; ++k) {
            lo_[k] = has_box_ ? std::min(lo_[k], p[k] - r) : p[k] - r;
            hi_[k] = has_box_ ? std::max(hi_[k], p[k] + r) : p[k] + r;
        }
        has_box_ = true;
    }

    FieldProgram& prog_;
    std::vector<float> slots_;
    int depth_ = 0, max_depth_ = 0;
    bool has_box_ = false;
    P3 lo_{}, hi_{};
    int32_t internode_ = -1;
};

double radius_at(const Internode& n, double t) { return n.base_radius + t * (n.tip_radius - n.base_radius); }


// 1. Dropped: everything below a pruned or scarred internode.
std::vector<char> dropped_below_cuts(const std::vector<Internode>& nodes, const std::vector<uint32_t>& order) {
    std::vector<char> dropped(nodes.size(), 0);
    for (uint32_t i : order) {
        const Internode& n = nodes[i];
        const bool cut = n.organ.pruned_at >= 0 || n.organ.scar;
        if (dropped[i] || cut)
            for (uint32_t c : n.children) dropped[c] = 1;
    }
    return dropped;
}

// The kept children at an internode's tip (its branches).
std::vector<uint32_t> tip_children(const std::vector<Internode>& nodes, const std::vector<char>& dropped, uint32_t i) {
    std::vector<uint32_t> t;
    for (uint32_t c : nodes[i].children)
        if (!dropped[c] && nodes[c].continuation) t.push_back(c);
    return t;
}

// Every internode's cone and how the terms group them: group_of[i] is the basal internode
// of the PCM group i is a member of (-1: none); collar[i] marks a lateral combined with
// its parent's cone by PCM.
struct Cones {
    std::vector<Cone> cone;
    std::vector<int32_t> group_of;
    std::vector<char> collar;
    // Joint compensation at a basal internode's tip (joint_terms): its reach, 0 for none.
    std::vector<double> joint_flat, joint_fall;
};

constexpr int kMaxJointMembers = CM_EXPR_STACK - 2;  // members and two weights on the stack at once
// The width (field units) over which the joint's maximum is rounded (CM_JOINT_SMOOTH): a
// C1 union, so that the flow's particles project onto it; where members coincide it is
// s / 4 = 0.01 above their field (about 1% of the radius outwards).
constexpr double kJointSmooth = 0.04;
// The joint weight's fade across a crotch, in the thicker member's radii over
// tan(alpha / 2) (joint_reach): 1.0 where the fields' fall just keeps up with it, with a
// margin.
constexpr double kJointFade = 1.25;

// The reach of the joint compensation at A's tip with branches `tips` (docs/model.md,
// "Joint compensation"): J = 1 within `flat` of the branching point and falls to 0 over
// `fall` beyond. flat is joint_union joint radii r_P or, where two branches leave at a
// narrow angle theta, the arc length along them at which their nominal tubes part,
// (r_i + r_j) / (2 sin(theta / 2)); J reaches to where the thinner one's surface leaves
// the thicker one's field, (min(r_i, r_j) + R(max(r_i, r_j))) / (2 sin(theta / 2)), R the
// Wyvill support of that offset, and at least joint_union r_P past flat. Both stop at the
// shorter branch's length.
void joint_reach(const std::vector<Internode>& nodes, const Internode& A, const std::vector<uint32_t>& tips,
                 double joint_union, double& flat, double& fall) {
    const double rP = A.tip_radius;
    double part = 0, clear = 0;
    for (size_t x = 0; x < tips.size(); ++x)
        for (size_t y = x + 1; y < tips.size(); ++y) {
            const Internode &p = nodes[tips[x]], &q = nodes[tips[y]];
            const double cs = std::clamp(dot(unit(sub(p.end, p.start)), unit(sub(q.end, q.start))), -1.0, 1.0);
            const double chord = 2 * std::max(std::sin(0.5 * std::acos(cs)), 1e-9);
            const double len = std::min(p.length(), q.length());
            const double ri = p.base_radius, rj = q.base_radius;
            part = std::max(part, std::min((ri + rj) / chord, len));
            clear = std::max(clear, std::min((std::min(ri, rj) + wyvill_support_for_offset(std::max(ri, rj))) / chord, len));
        }
    // No faster than the members' fields fall across a crotch: along the bisector of two
    // members at an angle alpha the union's crotch widens and each field falls by about
    // 0.78 sin(alpha / 2) / r per unit length (a Wyvill field at its iso surface, r the
    // thicker one's radius), while the weight's smoothstep falls by up to 1.5 cos(alpha / 2)
    // / fall; faster, the returning summation fillet closes the crotch's mouth over the
    // union's crease beyond it (the cavities, docs/model.md). Over every pair of members,
    // A (back along its axis) among them, at most the shorter one's length.
    std::vector<std::pair<P3, double>> dirs{{unit(sub(A.start, A.end)), rP}};
    std::vector<double> lens{A.length()};
    for (uint32_t t : tips) {
        dirs.push_back({unit(sub(nodes[t].end, nodes[t].start)), nodes[t].base_radius});
        lens.push_back(nodes[t].length());
    }
    double steep = 0;
    for (size_t x = 0; x < dirs.size(); ++x)
        for (size_t y = x + 1; y < dirs.size(); ++y) {
            const double half = 0.5 * std::acos(std::clamp(dot(dirs[x].first, dirs[y].first), -1.0, 1.0));
            const double need = kJointFade * std::max(dirs[x].second, dirs[y].second) * std::cos(half) /
                                std::max(std::sin(half), 1e-9);
            steep = std::max(steep, std::min(need, std::min(lens[x], lens[y])));
        }
    flat = std::max(joint_union * rP, part);
    fall = std::max({joint_union * rP, clear - flat, steep});
}

// 2. At the tip of A (index i): a "ridge" group of two or more plain branches is displaced
// from the branching point (eq 6) and A's tip moved back (eq 7); otherwise, with
// bulge_reduction, A's tip is shortened by eq 3.
void tip_junction(const std::vector<Internode>& nodes, const std::vector<char>& dropped, const spec::Model& params,
                  uint32_t i, bool ridge, Cones& g) {
    const Internode& A = nodes[i];
    const std::vector<uint32_t> tips = tip_children(nodes, dropped, i);
    const double L = A.length();
    const P3 u = mul(sub(A.end, A.start), 1.0 / L);
    double delta_a = 0;
    bool simple_tips = true;  // a PCM group needs plain members
    for (uint32_t t : tips)
        if (nodes[t].organ.pruned_at >= 0 || nodes[t].organ.scar) simple_tips = false;
    if (ridge && tips.size() >= 2 && tips.size() <= size_t(kMaxPcmGroup) && simple_tips) {
        const double rA = A.tip_radius;
        double rmax = 0;  // eq 7's max(r_i): the branches' tip radii, as eq 3's r_Bt
        for (uint32_t t : tips) {
            const Internode& B = nodes[t];
            rmax = std::max(rmax, B.tip_radius);
            const double LB = B.length();
            const double d = params.ridge_offsets ? std::clamp(rA - B.base_radius, 0.0, 0.5 * LB) : 0.0;  // eq 6
            Cone& cb = g.cone[t];
            const P3 ub = mul(sub(B.end, B.start), 1.0 / LB);
            cb.a = add(B.start, mul(ub, d));
            cb.rb = radius_at(B, d / LB);
            cb.v0 = d;  // relative; the base v is added below
            g.group_of[t] = int32_t(i);
        }
        delta_a = params.ridge_offsets ? std::clamp(2.75 * rmax - rA, -rA, 0.9 * L) : 0.0;  // eq 7
    } else if (params.bulge_reduction && params.joint_union > 0 && !tips.empty() && simple_tips && !g.collar[i] &&
               tips.size() + 1 <= size_t(kMaxJointMembers) && A.tip_radius > 0) {
        // Joint compensation instead of shortening: A keeps its length, and a term of its
        // own (joint_terms) removes the overlap of A and its branches near the joint.
        joint_reach(nodes, A, tips, params.joint_union, g.joint_flat[i], g.joint_fall[i]);
    } else if (params.bulge_reduction && !tips.empty()) {
        double rbt = 0;
        for (uint32_t t : tips) rbt = std::max(rbt, nodes[t].tip_radius);
        delta_a = std::min(params.bulge_factor * rbt, 0.9 * L);  // eq 3
    }
    if (delta_a != 0) {
        Cone& ca = g.cone[i];
        ca.b = sub(A.end, mul(u, delta_a));
        ca.rt = radius_at(A, (L - delta_a) / L);
    }
}

// 3. Laterals inside A (index i) with a ridge junction: collars (PCM against A), each
// displaced by r_A(t) - r_L along its axis.
void collars(const std::vector<Internode>& nodes, const std::vector<char>& dropped, uint32_t i, Cones& g) {
    const Internode& A = nodes[i];
    for (uint32_t c : A.children) {
        const Internode& Lt = nodes[c];
        if (dropped[c] || Lt.continuation || Lt.organ.pruned_at >= 0 || Lt.organ.scar) continue;
        const double LL = Lt.length();
        const double d = std::clamp(radius_at(A, Lt.parent_t) - Lt.base_radius, 0.0, 0.5 * LL);
        Cone& cl = g.cone[c];
        const P3 ul = mul(sub(Lt.end, Lt.start), 1.0 / LL);
        cl.a = add(Lt.start, mul(ul, d));
        cl.rb = radius_at(Lt, d / LL);
        cl.v0 = d;
        g.collar[c] = 1;
    }
}

// 2-3. Cone geometry: start displacement (eq 6), tip shortening (eqs 3, 7), bend.
Cones cone_geometry(const std::vector<Internode>& nodes, const std::vector<uint32_t>& order,
                    const std::vector<char>& dropped, const spec::Model& params) {
    const size_t N = nodes.size();
    Cones g;
    g.cone.resize(N);
    g.group_of.assign(N, -1);
    g.collar.assign(N, 0);
    g.joint_flat.assign(N, 0.0);
    g.joint_fall.assign(N, 0.0);
    for (uint32_t i : order) {
        if (dropped[i]) continue;
        const Internode& n = nodes[i];
        Cone& c = g.cone[i];
        c.a = n.start;
        c.b = n.end;
        c.rb = n.base_radius;
        c.rt = n.tip_radius;
        c.bend = n.organ.bend >= 0 ? n.organ.bend : params.bend;
        if (n.parent < 0) c.bend = 0;
    }
    for (uint32_t i : order) {
        if (dropped[i]) continue;
        const Internode& A = nodes[i];
        if (A.organ.pruned_at >= 0 || A.organ.scar) continue;
        const bool ridge = A.organ.junction.value_or(params.junction) == spec::Junction::ridge;
        tip_junction(nodes, dropped, params, i, ridge, g);
        if (ridge) collars(nodes, dropped, i, g);
    }
    return g;
}

// Texture frames: parallel transport of e1 from the root; v is arc length from the root
// (`order` parents before children; internodes with dropped[i] are skipped).
void texture_frames(const std::vector<Internode>& nodes, const std::vector<uint32_t>& order,
                    const std::vector<char>& dropped, std::vector<P3>& e1, std::vector<double>& v_base) {
    const size_t N = nodes.size();
    std::vector<double> len_eff(N, 0.0);
    v_base.assign(N, 0.0);
    e1.assign(N, P3{});
    for (uint32_t i : order) {
        if (dropped[i]) continue;
        const Internode& n = nodes[i];
        const P3 axis = sub(n.end, n.start);
        if (n.parent < 0) {
            e1[i] = Writer::any_perpendicular(axis);
            v_base[i] = 0;
        } else {
            const uint32_t p = uint32_t(n.parent);
            const P3 ua = unit(axis);
            P3 t = sub(e1[p], mul(ua, dot(e1[p], ua)));
            e1[i] = norm(t) > 1e-3 ? unit(t) : Writer::any_perpendicular(axis);
            v_base[i] = v_base[p] + (n.continuation ? len_eff[p] : n.parent_t * nodes[p].length());
        }
        len_eff[i] = n.length();
    }
}

// The cones' texture frames (texture_frames), v added to each cone's own offset.
void frame_cones(const std::vector<Internode>& nodes, const std::vector<uint32_t>& order,
                 const std::vector<char>& dropped, std::vector<Cone>& cone) {
    std::vector<double> v_base;
    std::vector<P3> e1;
    texture_frames(nodes, order, dropped, e1, v_base);
    for (uint32_t i : order) {
        if (dropped[i]) continue;
        Cone& c = cone[i];
        c.e1 = e1[i];
        c.v0 += v_base[i];
    }
}

// The unit axis of internode i's parent (what a bend turns away from); nullptr for the
// root. Valid until the calling thread's next call.
const P3* parent_axis(const std::vector<Internode>& nodes, uint32_t i) {
    static thread_local P3 ax;
    if (nodes[i].parent < 0) return nullptr;
    const Internode& p = nodes[size_t(nodes[i].parent)];
    ax = unit(sub(p.end, p.start));
    return &ax;
}

// The PCM group at internode i's tip, if any: one term of its members' cones.
void emit_group(Writer& wr, const std::vector<Internode>& nodes, const Cones& g, uint32_t i, double w, double k) {
    std::vector<uint32_t> members;
    for (uint32_t t : nodes[i].children)
        if (g.group_of[t] == int32_t(i)) members.push_back(t);
    if (members.empty()) return;
    wr.begin(int32_t(members[0]));
    for (uint32_t t : members) wr.cone(g.cone[t], parent_axis(nodes, t));
    wr.pcm(int(members.size()), 0, w, k);
    wr.end();
}

// Scar: a stub reaching scar_length base radii past the parent's surface, and a negative
// field centred where the branch's axis leaves the parent.
void emit_scar(Writer& wr, const std::vector<Internode>& nodes, const Internode& n, const Cone& c) {
    const double L = n.length();
    const P3 u = mul(sub(n.end, n.start), 1.0 / L);
    const double rp = n.parent >= 0 ? radius_at(nodes[size_t(n.parent)], n.parent_t) : 0.0;
    double exit_len = rp;
    if (n.parent >= 0) {
        const Internode& par = nodes[size_t(n.parent)];
        const double cs = std::fabs(dot(u, unit(sub(par.end, par.start))));
        exit_len = rp / std::max(std::sqrt(std::max(0.0, 1 - cs * cs)), 0.3);
    }
    const double stub = std::min(exit_len + n.organ.scar_length * n.base_radius, L);
    Cone s = c;
    s.bend = 0;
    s.b = add(n.start, mul(u, stub));
    s.rt = radius_at(n, stub / L);
    wr.cone(s, nullptr);
    // where the branch's axis leaves the parent: r_p / sin(angle to the parent's axis)
    const P3 e = add(n.start, mul(u, std::min(exit_len, stub)));
    wr.segment(e, add(e, mul(u, 1e-3 * n.base_radius + 1e-9)), n.organ.scar_influence * n.base_radius);
    wr.scale(-n.organ.scar_depth);
    wr.op(CM_OP_SUM);
}

// Wound healing over a saw cut (seed 000 section 5.1, future work): a callus roll, summed
// onto the cut cone, that grows from the cut's rim over its face as it closes. With c the
// closure in (0, 1] and r the radius at the cut, a ring of kCallusSegments segments in the
// cut plane, of radius r (1 - 0.7 c), each segment's radius of influence r (0.4 + 0.4 c):
// a low roll at the rim for a young wound, a thick one whose opening shrinks as it grows,
// and at c = 1 a ring narrow and thick enough to close over the face's centre.
constexpr int kCallusSegments = 16;
void emit_callus(Writer& wr, const Internode& n, const P3& u) {
    const double c = n.organ.pruned_callus;
    const double r = radius_at(n, n.organ.pruned_at);
    const P3 centre = lerp(n.start, n.end, n.organ.pruned_at);
    const P3 helper = std::fabs(u[0]) < 0.9 ? P3{1, 0, 0} : P3{0, 1, 0};
    const P3 e1 = unit(cross(u, helper)), e2 = cross(u, e1);
    const double ring = r * (1 - 0.7 * c), influence = r * (0.4 + 0.4 * c);
    auto at = [&](int k) {
        const double a = 2 * M_PI * k / kCallusSegments;
        return add(centre, add(mul(e1, ring * std::cos(a)), mul(e2, ring * std::sin(a))));
    };
    for (int k = 0; k < kCallusSegments; ++k) {
        wr.segment(at(k), at(k + 1), influence);
        wr.op(CM_OP_SUM);
    }
}

// 4-5. The term of internode i (not in a PCM group): a saw cut, a scar, a collar or the
// plain (possibly bent) cone.
void emit_term(Writer& wr, const std::vector<Internode>& nodes, const Cones& g, uint32_t i, const spec::Model& params) {
    const Internode& n = nodes[i];
    const Cone& c = g.cone[i];
    wr.begin(int32_t(i));
    if (n.organ.pruned_at >= 0) {
        // Saw cut: the cone intersected with the half-space behind the cut plane.
        Cone straight = c;
        straight.bend = 0;
        wr.cone(straight, nullptr);
        const P3 u = unit(sub(n.end, n.start));
        const double rho = n.organ.pruned_influence > 0 ? n.organ.pruned_influence : 0.5 * n.base_radius;
        wr.halfspace(lerp(n.start, n.end, n.organ.pruned_at), u, rho);
        wr.op(CM_OP_MIN);
        if (n.organ.pruned_callus > 0) emit_callus(wr, n, u);
    } else if (n.organ.scar) {
        emit_scar(wr, nodes, n, c);
    } else if (g.collar[i]) {
        wr.cone(c, parent_axis(nodes, i));
        // the contact: the parent's cone exactly as its own term has it, without texture
        // weight (the parent's own term carries it)
        Cone contact = g.cone[size_t(n.parent)];
        contact.e1 = P3{0, 0, 0};
        wr.cone(contact, parent_axis(nodes, uint32_t(n.parent)));
        wr.pcm(1, 1, params.pcm_width, params.collar_bulge);
    } else {
        wr.cone(c, parent_axis(nodes, i));
    }
    wr.end();
}

// The unit direction in which cone c leaves the joint P: from its start a along its
// tangent there (`from_start`, a branch B_i), or from its end b back along it (A); a bent
// cone's tangents are its arc's (bend_frame), a straight one's its axis.
P3 joint_direction(const Cone& c, const P3* parent_axis, bool from_start) {
    const P3 u = unit(sub(c.b, c.a));
    BendFrame bf;
    if (!(c.bend > 0 && parent_axis && bend_frame(c, *parent_axis, bf))) return from_start ? u : mul(u, -1.0);
    if (from_start) return bf.et;
    // the arc's tangent at b is its tangent at a mirrored about the chord's normal plane
    return sub(bf.et, mul(u, 2.0 * dot(bf.et, u)));  // -(2 (et.u) u - et)
}

// The terminal bud past internode i's tip (field_program.hpp, kBudSwell): one term
// [C, A, MAX, B, MAX, C, SCALE -1, SUM] = max(C, A, B) - C, where C is the twig's cone as
// its own term has it (without texture weight) and A, B the bud's two cones along the tip's
// tangent. Summed with the twig's own term it gives the union of twig and bud: no bulge where
// they meet (a sum would swell there), the bud's surface at its profile's radius, and exactly
// 0 wherever A and B are (past their supports), so its box is theirs.
void emit_bud(Writer& wr, const std::vector<Internode>& nodes, const Cones& g, uint32_t i, const spec::Model& params) {
    const Internode& n = nodes[i];
    const Cone& c = g.cone[i];
    const double r = c.rt;
    const P3* pv = parent_axis(nodes, i);
    const P3 tip = c.b, t = mul(joint_direction(c, pv, false), -1.0);  // on along the tip's tangent
    const double L = params.bud_length * r, s1 = kBudSwell * L;
    const double rw = params.bud_width * r, rp = kBudPoint * r;
    // One offset for both cones, half the smaller radius: their rounded ends then reach at
    // most that far past the crest (a larger one lets B's start round out behind the crest,
    // past A's flank), and the field's support stays a fair part of the twig's. B ends at
    // L - c, with the profile's radius r_e there, where its rounded end reaches L:
    // c = sqrt(2 offset r_e - r_e^2) (a fixed point, found in a few steps).
    const double offset = 0.5 * std::min(r, rw);
    double c_end = 0, r_end = rp;
    for (int k = 0; k < 8; ++k) {
        c_end = std::sqrt(std::max(0.0, 2 * offset * r_end - r_end * r_end));
        r_end = bud_radius(params, r, L - c_end);
    }
    const P3 m = add(tip, mul(t, s1)), e = add(tip, mul(t, L - c_end));
    const double v1 = c.v0 + n.length();  // v past the tip (the arc length along the axis)
    wr.begin(int32_t(i));
    Cone plain = c;
    plain.e1 = P3{0, 0, 0};
    wr.cone(plain, pv);
    wr.cone(Cone{tip, m, r, rw, v1, c.e1, 0, offset}, nullptr);
    wr.op(CM_OP_MAX);
    wr.cone(Cone{m, e, rw, r_end, v1 + s1, c.e1, 0, offset}, nullptr);
    wr.op(CM_OP_MAX);
    wr.cone(plain, pv);
    wr.scale(-1);
    wr.op(CM_OP_SUM);
    wr.clip_box(add(tip, mul(t, 0.5 * L)), 0.5 * L + support_radius(r, rw, offset));
    wr.end();
}

// The joint compensation at internode i's tip (docs/model.md): one summed term
// [A, B_1 .. B_k, J, JOINT(k + 1)] of the same cones as the members' own terms (plain
// cones without texture weight), -J (sum - max). J is the least of one axial ramp per
// member, a HALFSPACE across the member's direction u_i from P: 1 where
// t_i = (x - P).u_i <= flat, 0 where t_i >= flat + fall, linear between (so J is a
// function of the axial distances from P only, constant across the notch between two
// members, where a weight falling with the distance from P left pockets: docs/model.md),
// and of a Wyvill ball at P that is 1 wherever the ramps and two members can be
// non-zero at once on straight members (t_i < flat + fall within a member's support
// radius S of its axis: |x - P| < flat + fall + S) and 0 a further S out: the term's box.
void emit_joint(Writer& wr, const std::vector<Internode>& nodes, const std::vector<char>& dropped, const Cones& g,
                uint32_t i) {
    const std::vector<uint32_t> tips = tip_children(nodes, dropped, i);
    wr.begin(int32_t(i));
    double S = 0;
    auto member = [&](uint32_t m) {
        Cone c = g.cone[m];
        c.e1 = P3{0, 0, 0};
        wr.cone(c, parent_axis(nodes, m));
        S = std::max(S, support_radius(c.rb, c.rt));
    };
    member(i);
    for (uint32_t t : tips) member(t);
    const P3 P = nodes[i].end;
    const double flat = g.joint_flat[i], fall = g.joint_fall[i];
    auto ramp = [&](uint32_t m, bool from_start) {
        const P3 u = joint_direction(g.cone[m], parent_axis(nodes, m), from_start);
        wr.halfspace(add(P, mul(u, flat + 0.5 * fall)), u, 0.5 * fall);
    };
    ramp(i, false);
    for (uint32_t t : tips) {
        ramp(t, true);
        wr.op(CM_OP_MIN);
    }
    wr.ball(P, flat + fall + S, S);
    wr.op(CM_OP_MIN);
    wr.joint(int(tips.size()) + 1, kJointSmooth);
    wr.clip_box(P, flat + fall + 2 * S);
    wr.end();
}

}  // namespace

double bud_radius(const spec::Model& params, double r, double s) {
    const double L = params.bud_length * r, s1 = kBudSwell * L;
    const double rw = params.bud_width * r, rp = kBudPoint * r;
    if (s < 0 || s > L) return 0;
    if (s <= s1) return r + (rw - r) * s / s1;
    return rw + (rp - rw) * (s - s1) / (L - s1);
}

Point InternodeAxis::point(double f) const {
    if (!bent) return lerp(a, b, f);
    const double phi = f * arc / radius;
    return add(centre, add(mul(er, radius * std::cos(phi)), mul(et, radius * std::sin(phi))));
}

Point InternodeAxis::tangent(double f) const {
    if (!bent) return unit(sub(b, a));
    const double phi = f * arc / radius;
    return add(mul(er, -std::sin(phi)), mul(et, std::cos(phi)));
}

void InternodeAxis::frame(double f, Point& u_e1, Point& u_e2) const {
    if (!bent) {
        u_e1 = e1;
        u_e2 = cross(unit(sub(b, a)), e1);  // the kernel's e2 = axis x e1 / |axis|
        return;
    }
    // The bent cone's unbent frame (field_math.inc): u = 1/2 along its local y, the outward
    // normal of the arc, and its local z along the bend's e_z.
    const double phi = f * arc / radius;
    u_e1 = add(mul(er, std::cos(phi)), mul(et, std::sin(phi)));
    u_e2 = ez;
}

std::vector<InternodeAxis> internode_axes(const Skeleton& sk, const spec::Model& params) {
    const auto& nodes = sk.internodes();
    const size_t N = nodes.size();
    const std::vector<uint32_t> order = sk.breadth_first();
    std::vector<P3> e1;
    std::vector<double> v_base;
    texture_frames(nodes, order, std::vector<char>(N, 0), e1, v_base);
    const bool blobtree = params.type != spec::ModelType::cone_blend;
    std::vector<InternodeAxis> out(N);
    for (size_t i = 0; i < N; ++i) {
        const Internode& n = nodes[i];
        InternodeAxis& ax = out[i];
        ax.a = n.start;
        ax.b = n.end;
        ax.v0 = v_base[i];
        ax.e1 = e1[i];
        const double bend = n.organ.bend >= 0 ? n.organ.bend : params.bend;
        if (!blobtree || n.parent < 0 || !(bend > 0) || n.organ.pruned_at >= 0 || n.organ.scar) continue;
        Cone c;
        c.a = n.start;
        c.b = n.end;
        c.rb = n.base_radius;
        c.rt = n.tip_radius;
        c.bend = bend;
        const Internode& p = nodes[size_t(n.parent)];
        const P3 pv = unit(sub(p.end, p.start));
        BendFrame bf;
        if (!bend_frame(c, pv, bf)) continue;
        ax.bent = true;
        ax.centre = bf.C;
        ax.er = bf.er;
        ax.et = bf.et;
        ax.ez = bf.ez;
        ax.radius = bf.R;
        ax.arc = bf.arc;
    }
    return out;
}


FieldProgram build_blobtree(const Skeleton& sk, const spec::Model& params) {
    FieldProgram prog;
    prog.combine = CM_COMBINE_SUM;
    const auto& nodes = sk.internodes();
    const size_t N = nodes.size();
    prog.prims.reserve(N * CM_PRIM_STRIDE);
    prog.bounds.reserve(N);

    const std::vector<uint32_t> order = sk.breadth_first();
    const std::vector<char> dropped = dropped_below_cuts(nodes, order);
    Cones g = cone_geometry(nodes, order, dropped, params);
    frame_cones(nodes, order, dropped, g.cone);

    // 4-5. Terms, parents first; a PCM group's term where its basal internode's is.
    Writer wr(prog);
    for (uint32_t i : order) {
        if (dropped[i]) continue;
        emit_group(wr, nodes, g, i, params.pcm_width, params.pcm_bulge);  // the PCM group at this internode's tip, if any
        if (g.group_of[i] >= 0) continue;  // its cone is in its parent's group
        emit_term(wr, nodes, g, i, params);
    }
    if (params.tip_buds)
        for (uint32_t i : order) {
            const Internode& n = nodes[i];
            if (!dropped[i] && n.terminal && n.organ.pruned_at < 0 && !n.organ.scar) emit_bud(wr, nodes, g, i, params);
        }
    for (uint32_t i : order)
        if (!dropped[i] && g.joint_flat[i] > 0) emit_joint(wr, nodes, dropped, g, i);
    prog.description = describe(params);
    check_program(prog);
    return prog;
}

namespace {

struct Iv {
    double lo, hi;
};

Iv cone_interval(const float* P, const P3& p, double rho, double stretch, double slack = 0) {
    const double R = 1.0 / std::sqrt(double(P[CM_CONE_INV_SUPPORT2]));
    const double slope = double(P[CM_CONE_DR]) / double(P[CM_CONE_LEN]);
    const double lip = std::sqrt(1.0 + slope * slope) * stretch;
    const double d = cone_slot_distance(P, p);
    return {wyvill(d + lip * rho + slack, R), wyvill(std::max(0.0, d - lip * rho - slack), R)};
}

// A BENT_CONE instruction's interval: the point in the bend's unbent frame, with the
// warp's stretch bound.
Iv bent_interval(const float* I, const P3& p, double rho) {
    const float* B = I + CM_PRIM_STRIDE;
    const P3 d{p[0] - B[CM_BEND_C], p[1] - B[CM_BEND_C + 1], p[2] - B[CM_BEND_C + 2]};
    const double X = d[0] * B[CM_BEND_ER] + d[1] * B[CM_BEND_ER + 1] + d[2] * B[CM_BEND_ER + 2];
    const double Y = d[0] * B[CM_BEND_ET] + d[1] * B[CM_BEND_ET + 1] + d[2] * B[CM_BEND_ET + 2];
    const double R = B[CM_BEND_R];
    const double rho_c = std::sqrt(X * X + Y * Y),
                 Zc = d[0] * B[CM_BEND_EZ] + d[1] * B[CM_BEND_EZ + 1] + d[2] * B[CM_BEND_EZ + 2];
    const double Rw = 1.0 / std::sqrt(double(I[CM_CONE_INV_SUPPORT2]));
    const double sup = std::max(double(I[CM_CONE_R0]), double(I[CM_CONE_R0]) + I[CM_CONE_DR]) + Rw;
    // Far from the bend's whole circle the field is 0 over the ball without the angle: the
    // kernel's distance is at least h - r_max, h (1-Lipschitz) the distance to the circle.
    if (std::sqrt((rho_c - R) * (rho_c - R) + Zc * Zc) - rho >= sup * (1.0 + 1e-9) + 1e-6) return {0.0, 0.0};
    // the slot's frame is at the arc's middle: angle 0 is the unbent x = L / 2
    const P3 local{R * std::atan2(Y, X) + 0.5 * I[CM_CONE_LEN], rho_c - R, Zc};
    // The unwarp stretches tangential distances by R / rho_c (rho_c the distance to the
    // bend's axis, through C along e_z) and keeps the others; where the cone's field is
    // non-zero rho_c >= R - support (the builder keeps R >= 2 support), and over the ball
    // rho_c >= rho_c(p) - rho (it is 1-Lipschitz), so the larger of the two bounds the
    // stretch. Outside the bend's circle that is below 1: radial distances keep their
    // scale there, so the stretch is at least 1.
    const double rho_min = std::max({R - sup, 0.5 * R, rho_c - rho});
    const double stretch = std::max(1.0, R / rho_min);
    // the kernels' polynomial atan2 is within 2.0e-4 rad of this one (field_math.inc)
    const double slack = 5e-4 * R;
    Iv f = cone_interval(I, local, rho, stretch, slack);
    if (f.hi == 0.0) return f;
    // A second lower bound of the kernel's distance d = sqrt(ax^2 + max(h - r(t), 0)^2),
    // by its two parts, which keeps the stretch off the radial one (the Lipschitz bound
    // above stretches every direction): over the ball h >= h(p) - rho and the arc length
    // moves by at most stretch rho, so h - r(t) >= h(p) - r(t(p)) - rho - |slope| stretch
    // rho; and ax = R Delta, Delta the angle past the nearer end, is at least kappa (g(p) -
    // rho) with g = |Y| cos(Theta / 2) - X sin(Theta / 2) (the bound eval.cl's far_bits16
    // takes for a kernel step). The larger of the two lower bounds holds.
    const double L = I[CM_CONE_LEN], slope = double(I[CM_CONE_DR]) / L;
    const double tc = std::clamp(local[0] / L, 0.0, 1.0);
    const double radial = std::sqrt(local[1] * local[1] + local[2] * local[2]) - (double(I[CM_CONE_R0]) + tc * I[CM_CONE_DR]) - rho -
                          std::fabs(slope) * (stretch * rho + slack) - slack;
    const double kappa = R / std::min(rho_c + rho, R + sup);
    const double g = std::fabs(Y) * double(I[CM_BENT_COS_HALF]) - X * double(I[CM_BENT_SIN_HALF]);
    const double ax = std::max(0.0, kappa * (g - rho) - slack);
    const double d2 = std::sqrt(ax * ax + std::max(radial, 0.0) * std::max(radial, 0.0));
    f.hi = std::min(f.hi, wyvill(d2, Rw));
    f.lo = std::min(f.lo, f.hi);
    return f;
}

// The slot to list (field_program.hpp kNoSlot) for a PCM2 or PCMN term, from the intervals
// of its items over the ball (in order).
uint32_t slot_from_items(const FieldProgram& prog, const PrimBounds& b, const Iv* items) {
    const float* H = prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
    auto zero = [](const Iv& f) { return f.lo == 0.0 && f.hi == 0.0; };
    if (b.opcode == CM_OP_PCMN) {
        // PCM of m >= 3 members, no contacts: an exactly zero member adds pcm(-iso) = 0 to
        // the others and is below the result itself (kernels/field_math.inc pcmn_field_z),
        // so with one member left non-zero over the ball the term is that member's cone.
        const int m = int(H[CM_PCM_M]);
        uint32_t slot = b.slot + 1, live_slot = kNoSlot;
        int live = 0;
        for (int k = 0; k < m && live < 2; ++k) {
            if (!zero(items[k])) ++live, live_slot = slot;
            slot += item_slots(prog.prims.data() + size_t(slot) * CM_PRIM_STRIDE);
        }
        if (live == 0) return kNoSlot;
        return live == 1 ? live_slot : b.slot;
    }
    // PCM of f0 (a member) and f1 (a member, or with m = 1 a contact). With f1 = 0 over
    // the ball, pcm(f1 - iso) = pcm(-iso) = 0 (w <= iso), so the term is f0; with f0 = 0
    // it is f1 for two members, and 0 when f0 is the only member (its presence is 0).
    const float* I0 = H + CM_PRIM_STRIDE;
    const int s0 = item_slots(I0);
    const bool z0 = zero(items[0]), z1 = zero(items[1]);
    const bool two = int(H[CM_PCM_M]) == 2;
    if (z0 && (z1 || !two)) return kNoSlot;
    if (z1) return b.slot + 1;
    if (z0) return b.slot + 1 + uint32_t(s0);
    return b.slot;
}
}  // namespace

std::pair<double, double> expr_bounds(const FieldProgram& prog, size_t i, const Point& p, double rho, uint32_t* slot) {
    const PrimBounds& b = prog.bounds[i];
    // An EXPR's instructions follow its header; a lone BENT_CONE term is one instruction.
    const bool expr = b.opcode == CM_OP_EXPR || b.opcode == CM_OP_PCM2 || b.opcode == CM_OP_PCMN;
    const float* H = prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
    const float* I = H + (expr ? CM_PRIM_STRIDE : 0);
    const double c = CM_ISO;
    Iv st[CM_EXPR_STACK];
    int sp = 0;
    const uint32_t n = expr ? b.instructions : uint32_t(CM_OP_SLOTS_BENT_CONE);
    auto pcm = [&](int m, int all, double w, double k, double D) {
        const int base = sp - all;
        // pcm(s) <= 0 for s >= 0 and pcm(s) >= -max(s, 0). On -w < s < 0 it is
        // w (1 + u)^2 (k u^2 - u), u = s / w: zero at both ends and unimodal (its slope
        // w (1 + u) (4 k u^2 + (2 k - 3) u - 1) has one root u* in (-1, 0)), so over
        // [slo, shi] its largest value is at u* if that lies inside, else at an end of the
        // interval; D (the largest value, with its margin) bounds it either way.
        const double ustar = k > 0 ? (-(2 * k - 3) - std::sqrt((2 * k - 3) * (2 * k - 3) + 16 * k)) / (8 * k) : -1.0 / 3.0;
        double dlo[CM_EXPR_STACK], dhi[CM_EXPR_STACK];
        for (int j = 0; j < all; ++j) {
            const double slo = st[base + j].lo - c, shi = st[base + j].hi - c;
            dlo[j] = -std::max(shi, 0.0);
            if (slo >= 0) {
                dhi[j] = -slo;
            } else if (shi <= -w) {
                dhi[j] = 0.0;
            } else {
                const double ua = std::max(slo / w, -1.0), ub = std::min(shi / w, 0.0);
                dhi[j] = ua <= ustar && ustar <= ub
                             ? D
                             : std::min(D, std::max(pcm_deform(ua * w, w, k), pcm_deform(ub * w, w, k)) + 1e-5);
            }
        }
        Iv r{-1e300, -1e300};
        for (int a = 0; a < m; ++a) {
            // presence chi(f) = q (2 - q), q = min(2 f / iso, 1): increasing, in [0, 1]
            const double q = std::clamp(2 * st[base + a].hi / c, 0.0, 1.0);
            const double chi_hi = q * (2 - q);
            double slo = 0, shi = 0;
            for (int j = 0; j < all; ++j)
                if (j != a) {
                    slo += dlo[j];
                    shi += dhi[j];
                }
            // slo <= 0 <= shi: the extremes take the largest presence
            r.lo = std::max(r.lo, st[base + a].lo + chi_hi * slo);
            r.hi = std::max(r.hi, st[base + a].hi + chi_hi * shi);
        }
        // the second-largest member field (kernel: keeps overlaps solid)
        double tl = -1e300, sl = -1e300, th = -1e300, sh = -1e300;
        for (int a = 0; a < m; ++a) {
            sl = std::max(sl, std::min(tl, st[base + a].lo));
            tl = std::max(tl, st[base + a].lo);
            sh = std::max(sh, std::min(th, st[base + a].hi));
            th = std::max(th, st[base + a].hi);
        }
        r.lo = std::max(r.lo, sl);
        r.hi = std::max(r.hi, sh);
        sp = base;
        st[sp++] = {std::max(r.lo, 0.0), std::max(r.hi, 0.0)};
    };
    for (uint32_t k = 0; k < n; ++k, I += CM_PRIM_STRIDE) {
        switch (int(I[CM_SLOT_OP])) {
        case CM_OP_CONE:
            st[sp++] = cone_interval(I, p, rho, 1.0);
            break;
        case CM_OP_BENT_CONE:
            st[sp++] = bent_interval(I, p, rho);
            k += CM_OP_SLOTS_BENT_CONE - 1;
            I += (CM_OP_SLOTS_BENT_CONE - 1) * CM_PRIM_STRIDE;
            break;
        case CM_OP_HALFSPACE: {
            const double s = (p[0] - I[CM_HALF_P]) * I[CM_HALF_N] + (p[1] - I[CM_HALF_P + 1]) * I[CM_HALF_N + 1] +
                             (p[2] - I[CM_HALF_P + 2]) * I[CM_HALF_N + 2];
            auto H = [&](double x) { return std::clamp(c * (1.0 - x * double(I[CM_HALF_INV_RHO])), 0.0, 1.0); };
            st[sp++] = {H(s + rho), H(s - rho)};
            break;
        }
        case CM_OP_SUM:
            --sp;
            st[sp - 1] = {st[sp - 1].lo + st[sp].lo, st[sp - 1].hi + st[sp].hi};
            break;
        case CM_OP_MIN:
            --sp;
            st[sp - 1] = {std::min(st[sp - 1].lo, st[sp].lo), std::min(st[sp - 1].hi, st[sp].hi)};
            break;
        case CM_OP_MAX:
            --sp;
            st[sp - 1] = {std::max(st[sp - 1].lo, st[sp].lo), std::max(st[sp - 1].hi, st[sp].hi)};
            break;
        case CM_OP_DIFF:
            --sp;
            st[sp - 1] = {std::min(st[sp - 1].lo, 2 * c - st[sp].hi), std::min(st[sp - 1].hi, 2 * c - st[sp].lo)};
            break;
        case CM_OP_SCALE: {
            const double s = I[CM_SCALE_W];
            const double a = st[sp - 1].lo * s, z = st[sp - 1].hi * s;
            st[sp - 1] = {std::min(a, z), std::max(a, z)};
            break;
        }
        case CM_OP_JOINT: {
            // sum - smax grows with every member (smax's slopes are in [0, 1]), and smax is
            // within (m - 1) s / 4 above the plain maximum.
            const int m = int(I[CM_JOINT_N]);
            const Iv J = st[--sp];
            sp -= m;
            double slo = 0, shi = 0, tlo = 0, thi = 0;
            for (int j = 0; j < m; ++j) {
                slo += st[sp + j].lo;
                shi += st[sp + j].hi;
                tlo = std::max(tlo, st[sp + j].lo);
                thi = std::max(thi, st[sp + j].hi);
            }
            // the rounding raises the maximum by at most s / 4 per fold
            const double olo = std::max(slo - tlo - 0.25 * double(I[CM_JOINT_SMOOTH]) * (m - 1), 0.0),
                         ohi = std::max(shi - thi, 0.0);
            // the weight is smoothstep(clamp(J, 0, 1)), increasing in J
            auto w = [](double j) {
                j = std::clamp(j, 0.0, 1.0);
                return j * j * (3 - 2 * j);
            };
            st[sp++] = {-w(J.hi) * ohi, -w(J.lo) * olo};
            break;
        }
        case CM_OP_PCM:
            pcm(int(I[CM_PCM_M]), int(I[CM_PCM_M]) + int(I[CM_PCM_CONTACTS]), double(I[CM_PCM_W]), double(I[CM_PCM_K]),
                double(I[CM_PCM_BULGE_MAX]) + 1e-6);
            break;
        default:
            throw std::logic_error("expr_bounds: instruction opcode " + std::to_string(int(I[CM_SLOT_OP])) +
                                   " at slot " + std::to_string(size_t(I - prog.prims.data()) / CM_PRIM_STRIDE));
        }
    }
    // a PCM2 or PCMN term's items are on the stack now, in order
    if (slot && (b.opcode == CM_OP_PCM2 || b.opcode == CM_OP_PCMN)) *slot = slot_from_items(prog, b, st);
    if (b.opcode == CM_OP_PCM2 || b.opcode == CM_OP_PCMN) {
        const int m = int(H[CM_PCM_M]);
        pcm(m, b.opcode == CM_OP_PCM2 ? 2 : m, double(H[CM_PCM_W]), double(H[CM_PCM_K]), double(H[CM_PCM_BULGE_MAX]) + 1e-6);
    }
    if (st[0].lo == 0.0 && st[0].hi == 0.0) return {0.0, 0.0};  // exactly zero over the ball
    // float rounding of the kernel, a little per instruction
    const double margin = 1e-5 * (1.0 + double(n));
    return {st[0].lo - margin, st[0].hi + margin};
}

}  // namespace cambium::model

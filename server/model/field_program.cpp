#include "model/field_program.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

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

struct Cone {
    std::array<double, 3> a, b;
    double rca, rcb;   // skeleton cone radius at a and b
    double offset;     // iso offset d_i
};

void append(FieldProgram& prog, const Cone& c, int32_t internode) {
    std::array<double, 3> ba{c.b[0] - c.a[0], c.b[1] - c.a[1], c.b[2] - c.a[2]};
    const double len2 = ba[0] * ba[0] + ba[1] * ba[1] + ba[2] * ba[2];
    const double len = std::sqrt(len2);
    const double R = wyvill_support_for_offset(c.offset);
    const double slope = c.rcb - c.rca;
    float p[CM_PRIM_STRIDE] = {};
    p[0] = float(c.a[0]); p[1] = float(c.a[1]); p[2] = float(c.a[2]);
    p[3] = float(CM_OP_CONE);
    p[4] = float(ba[0]); p[5] = float(ba[1]); p[6] = float(ba[2]);
    p[7] = float(1.0 / len2);
    p[8] = float(len);
    p[9] = float(c.rca);
    p[10] = float(1.0 / (R * R));
    p[11] = float(slope);
    prog.prims.insert(prog.prims.end(), p, p + CM_PRIM_STRIDE);
    PrimBounds b;
    b.a = c.a;
    b.b = c.b;
    b.support = R;
    b.support_radius = std::max(c.rca, c.rcb) + R;
    b.lipschitz = std::sqrt(1.0 + (slope / len) * (slope / len));
    b.internode = internode;
    prog.bounds.push_back(b);
}

}  // namespace

FieldProgram build_blobtree(const Skeleton& sk, const spec::Model& params) {
    FieldProgram prog;
    const auto& nodes = sk.internodes();
    prog.prims.reserve(nodes.size() * CM_PRIM_STRIDE);
    prog.bounds.reserve(nodes.size());
    for (size_t i = 0; i < nodes.size(); ++i) {
        const Internode& n = nodes[i];
        Cone c;
        c.a = n.start;
        c.b = n.end;
        c.offset = std::min(n.base_radius, n.tip_radius);
        double rb = n.base_radius, rt = n.tip_radius;
        // Bulge reduction (eq. 3): a basal internode A whose tip carries exactly one
        // branch B is shortened at its tip by delta_A = k * r_Bt; the radius profile is
        // kept, so the new tip radius is A's radius at the cut.
        if (params.bulge_reduction) {
            int at_tip = 0;
            uint32_t only = 0;
            for (uint32_t ch : n.children)
                if (nodes[ch].continuation) { ++at_tip; only = ch; }
            if (at_tip == 1) {
                const double L = n.length();
                const double delta = std::min(params.bulge_factor * nodes[only].tip_radius, 0.9 * L);
                const double s = (L - delta) / L;
                for (int k = 0; k < 3; ++k) c.b[k] = c.a[k] + s * (n.end[k] - n.start[k]);
                rt = rb + s * (rt - rb);
                c.offset = std::min(rb, rt);
            }
        }
        c.rca = rb - c.offset;
        c.rcb = rt - c.offset;
        append(prog, c, int32_t(i));
    }
    prog.description = describe(params);
    return prog;
}

std::string describe(const spec::Model& params) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "%s-v1 bulge_reduction=%d bulge_factor=%.17g junction=%s", params.type.c_str(),
                  params.bulge_reduction ? 1 : 0, params.bulge_factor, params.junction.c_str());
    return buf;
}

double prim_distance(const FieldProgram& prog, size_t i, const std::array<double, 3>& p) {
    const float* P = prog.prims.data() + i * CM_PRIM_STRIDE;
    const PrimBounds& b = prog.bounds[i];
    const double dx = p[0] - b.a[0], dy = p[1] - b.a[1], dz = p[2] - b.a[2];
    const double bx = b.b[0] - b.a[0], by = b.b[1] - b.a[1], bz = b.b[2] - b.a[2];
    const double len2 = bx * bx + by * by + bz * bz;
    const double proj = dx * bx + dy * by + dz * bz;
    const double traw = proj / len2;
    const double t = std::clamp(traw, 0.0, 1.0);
    const double ex = dx - traw * bx, ey = dy - traw * by, ez = dz - traw * bz;
    const double h = std::sqrt(ex * ex + ey * ey + ez * ez);
    const double dr = std::max(h - (double(P[9]) + t * double(P[11])), 0.0);
    const double ax = (traw - t) * std::sqrt(len2);
    return std::sqrt(ax * ax + dr * dr);
}

}  // namespace cambium::model

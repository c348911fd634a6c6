/* The field math, written once over a generic lane type.
 * Include with CM_V (float, float8, float16, ...) and CM_FN(name) (a name mangler)
 * defined; may be included several times for different lane types. Branchless within a
 * term on purpose: every lane takes the same path, which is what vectorises on PoCL and
 * under `#pragma omp simd` on the host. Branches on opcodes and on the combine operator
 * are uniform (the same for every lane of a work-item). */

/* Wyvill field of the distance from points to one skeletal cone primitive P. */
CM_INLINE CM_V CM_FN(cone_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P)
{
    CM_V dx = px - P[0], dy = py - P[1], dz = pz - P[2];
    CM_V proj = dx * P[4] + dy * P[5] + dz * P[6];   /* (x - a) . (b - a) */
    CM_V traw = proj * P[7];                         /* axial parameter, unclamped */
    CM_V t = cm_clamp(traw, 0.0f, 1.0f);
    /* distance to the axis line, from the perpendicular vector itself: |x-a|^2 - proj^2/L^2
     * cancels catastrophically far from a and differs between FMA and non-FMA builds */
    CM_V ex = dx - traw * P[4], ey = dy - traw * P[5], ez = dz - traw * P[6];
    CM_V h = cm_sqrt(ex * ex + ey * ey + ez * ez);
    CM_V dr = cm_fmax(h - (P[9] + t * P[11]), 0.0f);   /* radial distance past the cone */
    CM_V ax = (traw - t) * P[8];                     /* axial distance past an end */
    CM_V u = cm_fmax(1.0f - (ax * ax + dr * dr) * P[10], 0.0f);
    return u * u * u;
}

/* Hart & Baker cone radius at the point of segment slot P closest to x: r(t), plus in
 * *rw the reaction wood (seed 000 eq 6) on the side the unit vector y points to:
 *   rw(x) = dr(t) (1 + n.y) / 2,  n = (x - closest) / |x - closest|,
 *   dr(t) = P[10] + t P[12] (the builder folds Delta r (1 - t_axis) into it).
 * Also returns the closest point's parameter t, the vector x - closest and its length. */
CM_INLINE CM_V CM_FN(cb_radius)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P,
                                CM_GLOBAL const float* Y, CM_V* t, CM_V* vx, CM_V* vy,
                                CM_V* vz, CM_V* d, CM_V* rw)
{
    CM_V dx = px - P[0], dy = py - P[1], dz = pz - P[2];
    CM_V tc = cm_clamp((dx * P[4] + dy * P[5] + dz * P[6]) * P[7], 0.0f, 1.0f);
    CM_V ex = dx - tc * P[4], ey = dy - tc * P[5], ez = dz - tc * P[6];
    CM_V dd = cm_sqrt(ex * ex + ey * ey + ez * ez);
    CM_V ny = (ex * Y[13] + ey * Y[14] + ez * Y[15]) / cm_fmax(dd, 1e-30f);
    *t = tc;
    *vx = ex;
    *vy = ey;
    *vz = ez;
    *d = dd;
    *rw = (P[10] + tc * P[12]) * 0.5f * (1.0f + ny);
    return P[9] + tc * P[11];
}

/* Hart & Baker lone cone: distance to the skeleton minus the radius there. */
CM_INLINE CM_V CM_FN(cb_cone_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P)
{
    CM_V t, vx, vy, vz, d, rw;
    CM_V r = CM_FN(cb_radius)(px, py, pz, P, P, &t, &vx, &vy, &vz, &d, &rw);
    return d - (r + rw);
}

/* Hart & Baker cone blend of parent L1 (slot P) and child L2 (slot P + 16), seed 000
 * eqs 2-5: f = e(x) - r(x), e the distance from x to the segment joining the closest
 * points c1, c2 of the two skeletons; r(x) from spatial distance,
 *   r_sd = (d2 r1 + d1 r2) / (d1 + d2),
 * or from linear interpolation along that segment, r_lin = (1 - s) r1 + s r2, s the
 * parameter of its point closest to x; P[13] selects (0 spatial, 1 linear). The child's
 * radius gets the cubic swelling P[14] (1 - u)^2 (1 + 2u), u = min(t2 P[15], 1). */
CM_INLINE CM_V CM_FN(cb_pair_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P)
{
    CM_GLOBAL const float* Q = P + CM_PRIM_STRIDE;
    CM_V t1, v1x, v1y, v1z, d1, t2, v2x, v2y, v2z, d2, rw1, rw2;
    CM_V r1 = CM_FN(cb_radius)(px, py, pz, P, Q, &t1, &v1x, &v1y, &v1z, &d1, &rw1);
    CM_V r2 = CM_FN(cb_radius)(px, py, pz, Q, Q, &t2, &v2x, &v2y, &v2z, &d2, &rw2);
    CM_V u = cm_fmin(t2 * P[15], 1.0f);
    CM_V sw = (1.0f - u) * (1.0f - u) * (1.0f + 2.0f * u);
    /* With swelling the child's radius meets the parent's exactly at the junction; its
     * reaction wood fades in over the swelling so that it does not break that match
     * (a step on the trunk where eq 5's s jumps). */
    const float swelling = P[14] > 0.0f ? 1.0f : 0.0f;
    r1 += rw1;
    r2 += P[14] * sw + rw2 * (1.0f - swelling * sw);
    /* c1 = x - v1, c2 = x - v2: the segment from c1 to c2 is w = v1 - v2, and x - c1 = v1 */
    CM_V wx = v1x - v2x, wy = v1y - v2y, wz = v1z - v2z;
    /* Where c1 and c2 (nearly) coincide, eq 5's s is 0/0: rounding alone would pick any
     * value in [0, 1] (on the far side of a trunk at a lateral's height, for one). The
     * floor on |w|^2, (r1 + r2)^2 / 10^4, makes s fall continuously to 0 there, which is
     * its limit from either side of that set; elsewhere it changes nothing. */
    CM_V rr = r1 + r2;
    CM_V s = cm_clamp((v1x * wx + v1y * wy + v1z * wz) / cm_fmax(wx * wx + wy * wy + wz * wz, 1e-4f * rr * rr),
                      0.0f, 1.0f);
    CM_V qx = v1x - s * wx, qy = v1y - s * wy, qz = v1z - s * wz;
    CM_V e = cm_sqrt(qx * qx + qy * qy + qz * qz);
    /* eq 4 is 0/0 where both skeletons meet (d1 = d2 = 0): a tiny weight on each side
     * keeps it a convex combination there, without a visible change anywhere else. */
    CM_V k = 1e-6f * rr;
    CM_V rsd = ((d2 + k) * r1 + (d1 + k) * r2) / (d1 + d2 + 2.0f * k);
    CM_V rlin = r1 + s * (r2 - r1);
    return e - (rsd + P[13] * (rlin - rsd));
}

/* Precise contact deformation (after Gascuel 1993) that another object's field f_j
 * applies, as a function of s = f_j - iso (docs/model.md):
 *   s >= 0 (interpenetration):       -s, so the contact surface is where f_i = f_j
 *   -w < s < 0 (propagation region): w (1 + u)^2 (k u^2 - u), u = s / w, a bulge
 *   s <= -w:                          0
 * C1 everywhere: value and slope (-1) agree at s = 0, value and slope 0 at s = -w. */
CM_INLINE CM_V CM_FN(pcm_deform)(CM_V s, float w, float k)
{
    /* s * (1 / w): one scalar division per call instead of a vector division per lane */
    CM_V u = cm_clamp(s * (1.0f / w), -1.0f, 0.0f);
    CM_V q = (1.0f + u) * (1.0f + u);
    return w * q * (k * u * u - u) - cm_fmax(s, 0.0f);
}

/* atan2 by a polynomial (|error| <= 2.0e-4 rad, largest at |y| = |x|; the model's bounds
 * and culling margins allow 5e-4), the same on every device and the host: the library
 * atan2 is a slow software routine on CPU OpenCL devices. */
CM_INLINE CM_V CM_FN(fast_atan2)(CM_V y, CM_V x)
{
    CM_V ax = cm_fabs(x), ay = cm_fabs(y);
    /* min and max as maxps / minps (no NaN handling: x and y are never NaN) */
    CM_V a = cm_select(ay, ax, ax < ay) / cm_fmax(cm_select(ay, ax, ax > ay), 1e-30f);
    CM_V s = a * a;
    CM_V r = ((-0.0464964749f * s + 0.15931422f) * s - 0.327622764f) * s * a + a;
    r = cm_select(r, 1.57079632679f - r, ay > ax);
    r = cm_select(r, 3.14159265359f - r, x < 0.0f);
    return cm_select(r, -r, y < 0.0f);
}

/* The angle of (x, y) for x > 0 and |y| <= x, by fast_atan2's polynomial alone, clamped
 * to +-pi/4 (within 2e-4 rad) beyond |y| = x and wherever x <= 0. A BENT_CONE slot whose
 * field is zero beyond 45 degrees from its frame's e_r (B[3] 0: the builder checks that
 * the arc's half angle plus the support's angle stays below that) takes its angle this
 * way: no quadrant selects, one comparison. */
CM_INLINE CM_V CM_FN(mid_atan)(CM_V y, CM_V x)
{
    const CM_V a = cm_clamp(cm_select(y / x, (CM_V)1.0f, x <= 0.0f), -1.0f, 1.0f);
    const CM_V s = a * a;
    return ((-0.0464964749f * s + 0.15931422f) * s - 0.327622764f) * s * a + a;
}

/* A point in a Barr bend's unbent frame (BENT_CONE slot 0 I, slot 1 I + 16; layout in
 * field.h): the slot's frame is at the arc's middle, so angle 0 is x = L / 2. */
CM_INLINE void CM_FN(bend_unwarp)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* I, CM_V* lx,
                                  CM_V* ly, CM_V* lz)
{
    CM_GLOBAL const float* B = I + CM_PRIM_STRIDE;
    CM_V dx = px - B[0], dy = py - B[1], dz = pz - B[2];
    CM_V X = dx * B[4] + dy * B[5] + dz * B[6];
    CM_V Y = dx * B[8] + dy * B[9] + dz * B[10];
    *lx = B[7] * CM_FN(fast_atan2)(Y, X) + 0.5f * I[8];
    *ly = cm_sqrt(X * X + Y * Y) - B[7];
    *lz = dx * B[12] + dy * B[13] + dz * B[14];
}

/* A BENT_CONE item's field (slot 0 I, slot 1 I + 16): the Wyvill cone in the bend's
 * unbent frame, with the frame's known form folded in. bend_unwarp followed by cone_field
 * on slot 0 (a = 0, b - a = (L, 0, 0)) computes the same values: the unbent point is
 * (R phi + L / 2, rho - R, z), its axial parameter R phi / L + 1/2 and its distance to the
 * axis line sqrt((rho - R)^2 + z^2) (cone_field's extra term there is rounding noise, 0
 * exactly). bent_field_mid takes phi by mid_atan (for slot 1 [3] = 0: the field is 0
 * where it clamps), bent_field_any by fast_atan2; bent_field picks by the slot. The
 * kernels' hot loops pick once per item, outside the loop. */
#define CM_BENT_FIELD_BODY(ANGLE)                                                      \
    CM_GLOBAL const float* B = I + CM_PRIM_STRIDE;                                     \
    CM_V dx = px - B[0], dy = py - B[1], dz = pz - B[2];                               \
    CM_V X = dx * B[4] + dy * B[5] + dz * B[6];                                        \
    CM_V Y = dx * B[8] + dy * B[9] + dz * B[10];                                       \
    CM_V Z = dx * B[12] + dy * B[13] + dz * B[14];                                     \
    CM_V traw = CM_FN(ANGLE)(Y, X) * (B[7] * I[4] * I[7]) + 0.5f;                      \
    CM_V t = cm_clamp(traw, 0.0f, 1.0f);                                               \
    CM_V ly = cm_sqrt(X * X + Y * Y) - B[7];                                           \
    CM_V h = cm_sqrt(ly * ly + Z * Z);                                                 \
    CM_V dr = cm_fmax(h - (I[9] + t * I[11]), 0.0f);                                   \
    CM_V ax = (traw - t) * I[8];                                                       \
    CM_V u = cm_fmax(1.0f - (ax * ax + dr * dr) * I[10], 0.0f);                        \
    return u * u * u;
CM_INLINE CM_V CM_FN(bent_field_mid)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* I)
{
    CM_BENT_FIELD_BODY(mid_atan)
}
CM_INLINE CM_V CM_FN(bent_field_any)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* I)
{
    CM_BENT_FIELD_BODY(fast_atan2)
}
#undef CM_BENT_FIELD_BODY
CM_INLINE CM_V CM_FN(bent_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* I)
{
    if (I[CM_PRIM_STRIDE + 3] == 0.0f) return CM_FN(bent_field_mid)(px, py, pz, I);
    return CM_FN(bent_field_any)(px, py, pz, I);
}

/* An EXPR term (field.h): its postfix instructions over a private stack. */
CM_INLINE CM_V CM_FN(expr_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* H)
{
    CM_V st[CM_EXPR_STACK];
    int sp = 0;
    const int n = (int)H[0];
    CM_GLOBAL const float* I = H + CM_PRIM_STRIDE;
    for (int k = 0; k < n; ++k, I += CM_PRIM_STRIDE) {
        const int op = (int)I[3];
        if (op == CM_OP_CONE) {
            st[sp++] = CM_FN(cone_field)(px, py, pz, I);
        } else if (op == CM_OP_BENT_CONE) {
            st[sp++] = CM_FN(bent_field)(px, py, pz, I);
            ++k;
            I += CM_PRIM_STRIDE;
        } else if (op == CM_OP_HALFSPACE) {
            CM_V sd = (px - I[0]) * I[4] + (py - I[1]) * I[5] + (pz - I[2]) * I[6];
            st[sp++] = cm_clamp(CM_ISO * (1.0f - sd * I[7]), 0.0f, 1.0f);
        } else if (op == CM_OP_SUM) {
            --sp;
            st[sp - 1] += st[sp];
        } else if (op == CM_OP_MIN) {
            --sp;
            st[sp - 1] = cm_fmin(st[sp - 1], st[sp]);
        } else if (op == CM_OP_MAX) {
            --sp;
            st[sp - 1] = cm_fmax(st[sp - 1], st[sp]);
        } else if (op == CM_OP_DIFF) {
            --sp;
            st[sp - 1] = cm_fmin(st[sp - 1], 2.0f * CM_ISO - st[sp]);
        } else if (op == CM_OP_SCALE) {
            st[sp - 1] *= I[0];
        } else if (op == CM_OP_PCM) {
            const int m = (int)I[0], all = m + (int)I[1];
            const int base = sp - all;
            /* Each value's deformation once; member i gets all but its own. */
            CM_V dv[CM_EXPR_STACK];
            CM_V dtotal = 0.0f;
            for (int j = 0; j < all; ++j) {
                dv[j] = CM_FN(pcm_deform)(st[base + j] - CM_ISO, I[4], I[5]);
                dtotal += dv[j];
            }
            CM_V best = -1e30f;
            for (int i = 0; i < m; ++i) {
                /* The deformation acts where member i is: weighted by its presence
                 * chi = q (2 - q), q = min(2 f_i / iso, 1): 1 inside, on and near its
                 * surface (f_i >= iso / 2), 0 beyond its support, C1. */
                CM_V fi = st[base + i];
                CM_V q = cm_fmin(fi * (2.0f / CM_ISO), 1.0f);
                best = cm_fmax(best, fi + q * (2.0f - q) * (dtotal - dv[i]));
            }
            /* Inside two members at once (both fields above iso) the contact surface
             * f_i = f_j would be an inner wall at exactly iso: the second-largest member
             * field keeps that overlap solid. It is below iso wherever at most one member
             * is, so it moves no outer surface. */
            CM_V top = -1e30f, second = -1e30f;
            for (int i = 0; i < m; ++i) {
                CM_V fi = st[base + i];
                second = cm_fmax(second, cm_fmin(top, fi));
                top = cm_fmax(top, fi);
            }
            best = cm_fmax(best, second);
            /* A member deformed inside a contact that is not itself a member (a collar's
             * parent) goes negative there: the term never takes material away. */
            sp = base;
            st[sp++] = cm_fmax(best, 0.0f);
        }
    }
    return st[0];
}

/* One cone item (CONE or BENT_CONE) of a PCM2 or PCMN term. */
CM_INLINE CM_V CM_FN(cone_item)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* I)
{
    if ((int)I[3] == CM_OP_BENT_CONE) return CM_FN(bent_field)(px, py, pz, I);
    return CM_FN(cone_field)(px, py, pz, I);
}

/* Maximum and minimum of two values as x86 maxps / minps compute them (no NaN handling,
 * which fmax and fmin add; the field has no NaN). */
CM_INLINE CM_V CM_FN(vmax)(CM_V a, CM_V b) { return cm_select(b, a, a > b); }
CM_INLINE CM_V CM_FN(vmin)(CM_V a, CM_V b) { return cm_select(b, a, a < b); }

/* PCM of two values in registers (the EXPR PCM instruction's math for m + n = 2);
 * two: both are members (else f1 is a contact). */
CM_INLINE CM_V CM_FN(pcm2_combine)(CM_V f0, CM_V f1, int two, CM_GLOBAL const float* H)
{
    CM_V d0 = CM_FN(pcm_deform)(f0 - CM_ISO, H[4], H[5]);
    CM_V d1 = CM_FN(pcm_deform)(f1 - CM_ISO, H[4], H[5]);
    CM_V q0 = cm_fmin(f0 * (2.0f / CM_ISO), 1.0f);
    CM_V best = f0 + q0 * (2.0f - q0) * d1;
    if (two) {
        CM_V q1 = cm_fmin(f1 * (2.0f / CM_ISO), 1.0f);
        best = CM_FN(vmax)(CM_FN(vmax)(best, f1 + q1 * (2.0f - q1) * d0), CM_FN(vmin)(f0, f1));
    }
    return cm_fmax(best, 0.0f);
}

/* PCM of three members in registers (the PCM instruction's loops for m = 3, n = 0). */
CM_INLINE CM_V CM_FN(pcm3_combine)(CM_V f0, CM_V f1, CM_V f2, CM_GLOBAL const float* H)
{
    const CM_V d0 = CM_FN(pcm_deform)(f0 - CM_ISO, H[4], H[5]);
    const CM_V d1 = CM_FN(pcm_deform)(f1 - CM_ISO, H[4], H[5]);
    const CM_V d2 = CM_FN(pcm_deform)(f2 - CM_ISO, H[4], H[5]);
    const CM_V dt = d0 + d1 + d2;
    const CM_V q0 = cm_fmin(f0 * (2.0f / CM_ISO), 1.0f), q1 = cm_fmin(f1 * (2.0f / CM_ISO), 1.0f),
               q2 = cm_fmin(f2 * (2.0f / CM_ISO), 1.0f);
    CM_V best = CM_FN(vmax)((CM_V)0.0f, f0 + q0 * (2.0f - q0) * (dt - d0));
    best = CM_FN(vmax)(best, f1 + q1 * (2.0f - q1) * (dt - d1));
    best = CM_FN(vmax)(best, f2 + q2 * (2.0f - q2) * (dt - d2));
    const CM_V second = CM_FN(vmax)(CM_FN(vmin)(f0, f1), CM_FN(vmin)(CM_FN(vmax)(f0, f1), f2));
    return CM_FN(vmax)(best, second);
}

/* A PCM2 term; z0, z1: the item is known to be exactly zero on every point (eval_bricks'
 * step culling; 0 elsewhere), so it is not evaluated. PCM with an exactly zero item is the
 * other item's field (pcm(-iso) = 0; a zero member has presence 0), or 0 where the zero
 * item is the only member: the same values. */
CM_INLINE CM_V CM_FN(pcm2_field_z)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* H, int z0, int z1)
{
    CM_GLOBAL const float* I0 = H + CM_PRIM_STRIDE;
    CM_GLOBAL const float* I1 = I0 + ((int)I0[3] == CM_OP_BENT_CONE ? 2 : 1) * CM_PRIM_STRIDE;
    const int two = (int)H[0] == 2;
    if (z0 && (z1 || !two)) return 0.0f;
    if (z1) return CM_FN(cone_item)(px, py, pz, I0);
    if (z0) return CM_FN(cone_item)(px, py, pz, I1);
    if ((int)H[2] == 0) /* both items plain cones: no bend test on the way */
        return CM_FN(pcm2_combine)(CM_FN(cone_field)(px, py, pz, I0), CM_FN(cone_field)(px, py, pz, I1), two, H);
    return CM_FN(pcm2_combine)(CM_FN(cone_item)(px, py, pz, I0), CM_FN(cone_item)(px, py, pz, I1), two, H);
}

/* A PCMN term: PCM of m >= 3 members (no contacts) in a private array instead of the
 * EXPR stack machine; the same math as the EXPR PCM instruction. zmask: bit i set where
 * member i is known to be exactly zero on every point (step culling); those are left
 * out: an exactly zero member adds pcm(-iso) = 0 to the others and its own candidate,
 * 0 + 0, is below the result (at least 0); the second-largest member field is unchanged
 * while two members are left, and with one left the term is that member's field. */
CM_INLINE CM_V CM_FN(pcmn_field_z)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* H, uint zmask)
{
    CM_V f[CM_EXPR_STACK];
    const int m = (int)H[0];
    int na = 0;
    CM_GLOBAL const float* I = H + CM_PRIM_STRIDE;
    for (int i = 0; i < m; ++i) {
        const int bent = (int)I[3] == CM_OP_BENT_CONE;
        if (!((zmask >> i) & 1u))
            f[na++] = bent ? CM_FN(bent_field)(px, py, pz, I) : CM_FN(cone_field)(px, py, pz, I);
        I += (bent ? 2 : 1) * CM_PRIM_STRIDE;
    }
    if (na == 0) return 0.0f;
    if (na == 1) return f[0];
    if (na == 2) return CM_FN(pcm2_combine)(f[0], f[1], 1, H);
    if (na == 3) return CM_FN(pcm3_combine)(f[0], f[1], f[2], H);
    CM_V dv[CM_EXPR_STACK];
    CM_V dtotal = 0.0f;
    for (int j = 0; j < na; ++j) {
        dv[j] = CM_FN(pcm_deform)(f[j] - CM_ISO, H[4], H[5]);
        dtotal += dv[j];
    }
    CM_V best = 0.0f, top = -1e30f, second = -1e30f;
    for (int i = 0; i < na; ++i) {
        CM_V fi = f[i];
        CM_V q = cm_fmin(fi * (2.0f / CM_ISO), 1.0f);
        best = CM_FN(vmax)(best, fi + q * (2.0f - q) * (dtotal - dv[i]));
        second = CM_FN(vmax)(second, CM_FN(vmin)(top, fi));
        top = CM_FN(vmax)(top, fi);
    }
    return CM_FN(vmax)(best, second);
}

/* One term of a program, dispatched on its opcode (uniform across lanes). */
CM_INLINE CM_V CM_FN(term_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P)
{
    const int op = (int)P[3];
    if (op == CM_OP_CONE) return CM_FN(cone_field)(px, py, pz, P);
    if (op == CM_OP_PCM2) return CM_FN(pcm2_field_z)(px, py, pz, P, 0, 0);
    if (op == CM_OP_PCMN) return CM_FN(pcmn_field_z)(px, py, pz, P, 0u);
    if (op == CM_OP_BENT_CONE) return CM_FN(bent_field)(px, py, pz, P);
    if (op == CM_OP_EXPR) return CM_FN(expr_field)(px, py, pz, P);
    if (op == CM_OP_CB_PAIR) return CM_FN(cb_pair_field)(px, py, pz, P);
    return CM_FN(cb_cone_field)(px, py, pz, P);
}

/* The program's output (negative inside) from the terms list[begin, end) (slot indices
 * into prims), combined by `combine` (CM_COMBINE_*); band clamps a min-combined field. */
CM_INLINE CM_V CM_FN(program_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* prims,
                                   CM_GLOBAL const uint* list, uint begin, uint end,
                                   uint combine, float band)
{
    if (combine == CM_COMBINE_MIN) {
        CM_V f = band;
        for (uint i = begin; i < end; ++i)
            f = cm_fmin(f, CM_FN(term_field)(px, py, pz, prims + (size_t)list[i] * CM_PRIM_STRIDE));
        return cm_fmax(f, -band);
    }
    CM_V f = 0.0f;
    for (uint i = begin; i < end; ++i)
        f += CM_FN(term_field)(px, py, pz, prims + (size_t)list[i] * CM_PRIM_STRIDE);
    return CM_ISO - f;
}

/* Blended texture coordinates (seed 001 section 3.6): every cone primitive's natural
 * coordinates -- the direction around its axis (angle from e1) and v, its base's v plus
 * the distance along the axis -- weighted by its own field value. The angle blends as
 * the unit vector (cos, sin), so that primitives whose angles straddle the seam do not
 * average to the opposite side; u = atan2(sin, cos) / 2 pi + 1/2 at the end (u = 1/2 on
 * e1, the seam at -e1). A primitive with e1 = 0 (negative fields, PCM contacts that are
 * another term's cone) has no texture and no weight. Accumulates into wc, ws, wv, w. */
CM_INLINE void CM_FN(cone_uv_acc)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P, float ux,
                                  float uy, float uz, CM_V* wc, CM_V* ws, CM_V* wv, CM_V* w)
{
    /* (ux, uy, uz): e1, the unit vector at angle 0 (or 0); e2 = axis x e1 */
    CM_V f = CM_FN(cone_field)(px, py, pz, P) * (ux * ux + uy * uy + uz * uz);
    CM_V dx = px - P[0], dy = py - P[1], dz = pz - P[2];
    CM_V traw = (dx * P[4] + dy * P[5] + dz * P[6]) * P[7];
    CM_V ex = dx - traw * P[4], ey = dy - traw * P[5], ez = dz - traw * P[6];
    CM_V il = 1.0f / P[8];
    CM_V e2x = (P[5] * uz - P[6] * uy) * il, e2y = (P[6] * ux - P[4] * uz) * il, e2z = (P[4] * uy - P[5] * ux) * il;
    CM_V c = ex * ux + ey * uy + ez * uz, sn = ex * e2x + ey * e2y + ez * e2z;
    CM_V inv = 1.0f / cm_fmax(cm_sqrt(c * c + sn * sn), 1e-30f);
    CM_V v = P[12] + cm_clamp(traw, 0.0f, 1.0f) * P[8];
    *wc += f * c * inv;
    *ws += f * sn * inv;
    *wv += f * v;
    *w += f;
}

CM_INLINE void CM_FN(term_uv_acc)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P, CM_V* wc,
                                  CM_V* ws, CM_V* wv, CM_V* w)
{
    const int op = (int)P[3];
    if (op == CM_OP_CONE) {
        CM_FN(cone_uv_acc)(px, py, pz, P, P[13], P[14], P[15], wc, ws, wv, w);
        return;
    }
    if (op == CM_OP_BENT_CONE) {
        CM_V lx, ly, lz;
        CM_FN(bend_unwarp)(px, py, pz, P, &lx, &ly, &lz);
        CM_FN(cone_uv_acc)(lx, ly, lz, P, 0.0f, 1.0f, 0.0f, wc, ws, wv, w);
        return;
    }
    if (op != CM_OP_EXPR && op != CM_OP_PCM2 && op != CM_OP_PCMN) return;
    const int n = (int)P[op == CM_OP_EXPR ? 0 : 1]; /* instruction (item) slots */
    CM_GLOBAL const float* I = P + CM_PRIM_STRIDE;
    for (int k = 0; k < n; ++k, I += CM_PRIM_STRIDE) {
        const int iop = (int)I[3];
        if (iop == CM_OP_CONE) {
            CM_FN(cone_uv_acc)(px, py, pz, I, I[13], I[14], I[15], wc, ws, wv, w);
        } else if (iop == CM_OP_BENT_CONE) {
            CM_V lx, ly, lz;
            CM_FN(bend_unwarp)(px, py, pz, I, &lx, &ly, &lz);
            CM_FN(cone_uv_acc)(lx, ly, lz, I, 0.0f, 1.0f, 0.0f, wc, ws, wv, w);
            ++k;
            I += CM_PRIM_STRIDE;
        }
    }
}

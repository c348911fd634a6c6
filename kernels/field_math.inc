/* The field math, written once over a generic lane type.
 * Include with CM_V (float, float8, float16, ...) and CM_FN(name) (a name mangler)
 * defined; may be included several times for different lane types. Branchless within a
 * term on purpose: every lane takes the same path, which is what vectorises on PoCL and
 * under `#pragma omp simd` on the host. Branches on opcodes and on the combine operator
 * are uniform (the same for every lane of a work-item). */

/* Wyvill field of the distance from points to one skeletal cone primitive P. */
CM_INLINE CM_V CM_FN(cone_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P)
{
    CM_V dx = px - P[CM_CONE_A], dy = py - P[CM_CONE_A + 1], dz = pz - P[CM_CONE_A + 2];
    CM_V proj = dx * P[CM_CONE_AXIS] + dy * P[CM_CONE_AXIS + 1] + dz * P[CM_CONE_AXIS + 2]; /* (x - a) . (b - a) */
    CM_V traw = proj * P[CM_CONE_INV_LEN2];          /* axial parameter, unclamped */
    CM_V t = cm_clamp(traw, 0.0f, 1.0f);
    /* distance to the axis line, from the perpendicular vector itself: |x-a|^2 - proj^2/L^2
     * cancels catastrophically far from a and differs between FMA and non-FMA builds */
    CM_V ex = dx - traw * P[CM_CONE_AXIS], ey = dy - traw * P[CM_CONE_AXIS + 1], ez = dz - traw * P[CM_CONE_AXIS + 2];
    CM_V h = cm_sqrt(ex * ex + ey * ey + ez * ez);
    CM_V dr = cm_fmax(h - (P[CM_CONE_R0] + t * P[CM_CONE_DR]), 0.0f); /* radial distance past the cone */
    CM_V ax = (traw - t) * P[CM_CONE_LEN];           /* axial distance past an end */
    CM_V u = cm_fmax(1.0f - (ax * ax + dr * dr) * P[CM_CONE_INV_SUPPORT2], 0.0f);
    return u * u * u;
}

/* Hart & Baker cone radius at the point of segment slot P closest to x: r(t), plus in
 * *rw the reaction wood (seed 000 eq 6) on the side the unit vector y points to:
 *   rw(x) = dr(t) (1 + n.y) / 2,  n = (x - closest) / |x - closest|,
 *   dr(t) = P[CM_CB_RW0] + t P[CM_CB_RW_SLOPE] (the builder folds Delta r (1 - t_axis)
 *   into it); y is Y[CM_CB_Y].
 * Also returns the closest point's parameter t, the vector x - closest and its length. */
CM_INLINE CM_V CM_FN(cb_radius)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P,
                                CM_GLOBAL const float* Y, CM_V* t, CM_V* vx, CM_V* vy,
                                CM_V* vz, CM_V* d, CM_V* rw)
{
    CM_V dx = px - P[CM_CONE_A], dy = py - P[CM_CONE_A + 1], dz = pz - P[CM_CONE_A + 2];
    CM_V tc = cm_clamp((dx * P[CM_CONE_AXIS] + dy * P[CM_CONE_AXIS + 1] + dz * P[CM_CONE_AXIS + 2]) * P[CM_CONE_INV_LEN2],
                       0.0f, 1.0f);
    CM_V ex = dx - tc * P[CM_CONE_AXIS], ey = dy - tc * P[CM_CONE_AXIS + 1], ez = dz - tc * P[CM_CONE_AXIS + 2];
    CM_V dd = cm_sqrt(ex * ex + ey * ey + ez * ez);
    CM_V ny = (ex * Y[CM_CB_Y] + ey * Y[CM_CB_Y + 1] + ez * Y[CM_CB_Y + 2]) / cm_fmax(dd, 1e-30f);
    *t = tc;
    *vx = ex;
    *vy = ey;
    *vz = ez;
    *d = dd;
    *rw = (P[CM_CB_RW0] + tc * P[CM_CB_RW_SLOPE]) * 0.5f * (1.0f + ny);
    return P[CM_CONE_R0] + tc * P[CM_CONE_DR];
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
 * parameter of its point closest to x; P[CM_CBP_BLEND] selects (0 spatial, 1 linear). The
 * child's radius gets the cubic swelling s (1 - u)^2 (1 + 2u), s = P[CM_CBP_SWELL],
 * u = min(t2 P[CM_CBP_SWELL_SPAN], 1). */
CM_INLINE CM_V CM_FN(cb_pair_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P)
{
    CM_GLOBAL const float* Q = P + CM_PRIM_STRIDE;
    CM_V t1, v1x, v1y, v1z, d1, t2, v2x, v2y, v2z, d2, rw1, rw2;
    CM_V r1 = CM_FN(cb_radius)(px, py, pz, P, Q, &t1, &v1x, &v1y, &v1z, &d1, &rw1);
    CM_V r2 = CM_FN(cb_radius)(px, py, pz, Q, Q, &t2, &v2x, &v2y, &v2z, &d2, &rw2);
    CM_V u = cm_fmin(t2 * P[CM_CBP_SWELL_SPAN], 1.0f);
    CM_V sw = (1.0f - u) * (1.0f - u) * (1.0f + 2.0f * u);
    /* With swelling the child's radius meets the parent's exactly at the junction; its
     * reaction wood fades in over the swelling so that it does not break that match
     * (a step on the trunk where eq 5's s jumps). */
    const float swelling = P[CM_CBP_SWELL] > 0.0f ? 1.0f : 0.0f;
    r1 += rw1;
    r2 += P[CM_CBP_SWELL] * sw + rw2 * (1.0f - swelling * sw);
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
    return e - (rsd + P[CM_CBP_BLEND] * (rlin - rsd));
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
 * field is zero beyond 45 degrees from its frame's e_r (B[CM_BEND_ATAN] 0: the builder checks that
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
    CM_V dx = px - B[CM_BEND_C], dy = py - B[CM_BEND_C + 1], dz = pz - B[CM_BEND_C + 2];
    CM_V X = dx * B[CM_BEND_ER] + dy * B[CM_BEND_ER + 1] + dz * B[CM_BEND_ER + 2];
    CM_V Y = dx * B[CM_BEND_ET] + dy * B[CM_BEND_ET + 1] + dz * B[CM_BEND_ET + 2];
    *lx = B[CM_BEND_R] * CM_FN(fast_atan2)(Y, X) + 0.5f * I[CM_CONE_LEN];
    *ly = cm_sqrt(X * X + Y * Y) - B[CM_BEND_R];
    *lz = dx * B[CM_BEND_EZ] + dy * B[CM_BEND_EZ + 1] + dz * B[CM_BEND_EZ + 2];
}

/* A BENT_CONE item's field (slot 0 I, slot 1 I + 16): the Wyvill cone in the bend's
 * unbent frame, with the frame's known form folded in. bend_unwarp followed by cone_field
 * on slot 0 (a = 0, b - a = (L, 0, 0)) computes the same values: the unbent point is
 * (R phi + L / 2, rho - R, z), its axial parameter R phi / L + 1/2 and its distance to the
 * axis line sqrt((rho - R)^2 + z^2) (cone_field's extra term there is rounding noise, 0
 * exactly). bent_field_mid takes phi by mid_atan (for slot 1 CM_BEND_ATAN = 0: the field is 0
 * where it clamps), bent_field_any by fast_atan2; bent_field picks by the slot. The
 * kernels' hot loops pick once per item, outside the loop. */
#define CM_BENT_FIELD_BODY(ANGLE)                                                      \
    CM_GLOBAL const float* B = I + CM_PRIM_STRIDE;                                     \
    CM_V dx = px - B[CM_BEND_C], dy = py - B[CM_BEND_C + 1], dz = pz - B[CM_BEND_C + 2];          \
    CM_V X = dx * B[CM_BEND_ER] + dy * B[CM_BEND_ER + 1] + dz * B[CM_BEND_ER + 2];                \
    CM_V Y = dx * B[CM_BEND_ET] + dy * B[CM_BEND_ET + 1] + dz * B[CM_BEND_ET + 2];                \
    CM_V Z = dx * B[CM_BEND_EZ] + dy * B[CM_BEND_EZ + 1] + dz * B[CM_BEND_EZ + 2];                \
    CM_V traw = CM_FN(ANGLE)(Y, X) * (B[CM_BEND_R] * I[CM_CONE_AXIS] * I[CM_CONE_INV_LEN2]) + 0.5f; \
    CM_V t = cm_clamp(traw, 0.0f, 1.0f);                                                          \
    CM_V ly = cm_sqrt(X * X + Y * Y) - B[CM_BEND_R];                                              \
    CM_V h = cm_sqrt(ly * ly + Z * Z);                                                            \
    CM_V dr = cm_fmax(h - (I[CM_CONE_R0] + t * I[CM_CONE_DR]), 0.0f);                             \
    CM_V ax = (traw - t) * I[CM_CONE_LEN];                                                        \
    CM_V u = cm_fmax(1.0f - (ax * ax + dr * dr) * I[CM_CONE_INV_SUPPORT2], 0.0f);                 \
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
    if (I[CM_PRIM_STRIDE + CM_BEND_ATAN] == 0.0f) return CM_FN(bent_field_mid)(px, py, pz, I);
    return CM_FN(bent_field_any)(px, py, pz, I);
}

/* The item after cone item I (CONE or BENT_CONE) of a PCM2 or PCMN term. */
CM_INLINE CM_GLOBAL const float* CM_FN(next_item)(CM_GLOBAL const float* I)
{
    return I + ((int)I[CM_SLOT_OP] == CM_OP_BENT_CONE ? CM_OP_SLOTS_BENT_CONE : CM_OP_SLOTS_CONE) * CM_PRIM_STRIDE;
}

/* Maximum and minimum of two values as x86 maxps / minps compute them (no NaN handling,
 * which fmax and fmin add; the field has no NaN). */
CM_INLINE CM_V CM_FN(vmax)(CM_V a, CM_V b) { return cm_select(b, a, a > b); }
CM_INLINE CM_V CM_FN(vmin)(CM_V a, CM_V b) { return cm_select(b, a, a < b); }

/* The presence chi(f) = q (2 - q), q = min(2 f / iso, 1), of a PCM member of field f: 1
 * inside, on and near its surface (f >= iso / 2), 0 beyond its support, C1. */
CM_INLINE CM_V CM_FN(pcm_presence)(CM_V f)
{
    CM_V q = cm_fmin(f * (2.0f / CM_ISO), 1.0f);
    return q * (2.0f - q);
}

/* The precise contact combination (docs/model.md), member by member. Member i becomes
 * f_i + chi(f_i) o_i, o_i the sum over the other values j (members and contacts) of
 * pcm(f_j - iso); the combination is the largest of those, of the second-largest member
 * field and of 0. Inside two members at once (both fields above iso) the contact surface
 * f_i = f_j would be an inner wall at exactly iso: the second-largest member field keeps
 * that overlap solid; it is below iso wherever at most one member is, so it moves no
 * outer surface. A member deformed inside a contact that is not itself a member (a
 * collar's parent) goes negative there: the combination never takes material away.
 * Every PCM combines by pcm_member and pcm_result: the EXPR instruction and PCMN over an
 * array (pcm_combine), PCM2 and three-member PCMN in registers (pcm2_combine,
 * pcm3_combine; a private array there does not stay in registers on CPU devices). */
typedef struct {
    CM_V best, top, second; /* best candidate (and 0); largest, second-largest member field */
    int members;            /* members so far */
} CM_FN(pcm_acc);

CM_INLINE void CM_FN(pcm_member)(CM_FN(pcm_acc) * a, CM_V f, CM_V others)
{
    const CM_V c = f + CM_FN(pcm_presence)(f) * others;
    if (a->members == 0) {
        a->best = CM_FN(vmax)((CM_V)0.0f, c);
        a->top = f;
    } else {
        a->best = CM_FN(vmax)(a->best, c);
        if (a->members == 1) a->second = CM_FN(vmin)(a->top, f);
        else a->second = CM_FN(vmax)(a->second, CM_FN(vmin)(a->top, f));
        a->top = CM_FN(vmax)(a->top, f);
    }
    ++a->members;
}

CM_INLINE CM_V CM_FN(pcm_result)(const CM_FN(pcm_acc) * a)
{
    return a->members > 1 ? CM_FN(vmax)(a->best, a->second) : a->best;
}

/* PCM of the values f[0, all), the first m members, the others contacts; w, k the
 * deformation's width and bulge. Each value's deformation is taken once; o_i is their
 * total less the member's own (with two values, the other one's as it is). */
CM_INLINE CM_V CM_FN(pcm_combine)(const CM_V* f, int m, int all, float w, float k)
{
    CM_V dv[CM_EXPR_STACK];
    CM_V dtotal = 0.0f;
    for (int j = 0; j < all; ++j) {
        dv[j] = CM_FN(pcm_deform)(f[j] - CM_ISO, w, k);
        dtotal += dv[j];
    }
    CM_FN(pcm_acc) a;
    a.members = 0;
    for (int i = 0; i < m; ++i) CM_FN(pcm_member)(&a, f[i], all == 2 ? dv[1 - i] : dtotal - dv[i]);
    return CM_FN(pcm_result)(&a);
}

/* PCM of two values in registers under a PCM2 or PCMN header H; two: both are members
 * (else f1 is a contact). */
CM_INLINE CM_V CM_FN(pcm2_combine)(CM_V f0, CM_V f1, int two, CM_GLOBAL const float* H)
{
    const CM_V d0 = CM_FN(pcm_deform)(f0 - CM_ISO, H[CM_PCM_W], H[CM_PCM_K]);
    const CM_V d1 = CM_FN(pcm_deform)(f1 - CM_ISO, H[CM_PCM_W], H[CM_PCM_K]);
    CM_FN(pcm_acc) a;
    a.members = 0;
    CM_FN(pcm_member)(&a, f0, d1);
    if (two) CM_FN(pcm_member)(&a, f1, d0);
    return CM_FN(pcm_result)(&a);
}

/* PCM of three members in registers under a PCMN header H. */
CM_INLINE CM_V CM_FN(pcm3_combine)(CM_V f0, CM_V f1, CM_V f2, CM_GLOBAL const float* H)
{
    const CM_V d0 = CM_FN(pcm_deform)(f0 - CM_ISO, H[CM_PCM_W], H[CM_PCM_K]);
    const CM_V d1 = CM_FN(pcm_deform)(f1 - CM_ISO, H[CM_PCM_W], H[CM_PCM_K]);
    const CM_V d2 = CM_FN(pcm_deform)(f2 - CM_ISO, H[CM_PCM_W], H[CM_PCM_K]);
    const CM_V dt = d0 + d1 + d2;
    CM_FN(pcm_acc) a;
    a.members = 0;
    CM_FN(pcm_member)(&a, f0, dt - d0);
    CM_FN(pcm_member)(&a, f1, dt - d1);
    CM_FN(pcm_member)(&a, f2, dt - d2);
    return CM_FN(pcm_result)(&a);
}

/* An EXPR term (field.h): its postfix instructions over a private stack. An instruction
 * it does not know makes the term CM_BAD_OPCODE_VALUE. With plain set (uniform), every PCM
 * instruction pushes the plain sum of its members instead (contacts dropped): the
 * undeformed blend that term_pcm_excess measures the deformation against. */
CM_INLINE CM_V CM_FN(expr_field_mode)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* H, int plain)
{
    CM_V st[CM_EXPR_STACK];
    int sp = 0;
    const int n = (int)H[CM_EXPR_N];
    CM_GLOBAL const float* I = H + CM_PRIM_STRIDE;
    for (int k = 0; k < n; ++k, I += CM_PRIM_STRIDE) {
        switch ((int)I[CM_SLOT_OP]) {
        case CM_OP_CONE:
            st[sp++] = CM_FN(cone_field)(px, py, pz, I);
            break;
        case CM_OP_BENT_CONE:
            st[sp++] = CM_FN(bent_field)(px, py, pz, I);
            k += CM_OP_SLOTS_BENT_CONE - 1;
            I += (CM_OP_SLOTS_BENT_CONE - 1) * CM_PRIM_STRIDE;
            break;
        case CM_OP_HALFSPACE: {
            CM_V sd = (px - I[CM_HALF_P]) * I[CM_HALF_N] + (py - I[CM_HALF_P + 1]) * I[CM_HALF_N + 1] +
                      (pz - I[CM_HALF_P + 2]) * I[CM_HALF_N + 2];
            st[sp++] = cm_clamp(CM_ISO * (1.0f - sd * I[CM_HALF_INV_RHO]), 0.0f, 1.0f);
            break;
        }
        case CM_OP_SUM:
            --sp;
            st[sp - 1] += st[sp];
            break;
        case CM_OP_MIN:
            --sp;
            st[sp - 1] = cm_fmin(st[sp - 1], st[sp]);
            break;
        case CM_OP_MAX:
            --sp;
            st[sp - 1] = cm_fmax(st[sp - 1], st[sp]);
            break;
        case CM_OP_DIFF:
            --sp;
            st[sp - 1] = cm_fmin(st[sp - 1], 2.0f * CM_ISO - st[sp]);
            break;
        case CM_OP_SCALE:
            st[sp - 1] *= I[CM_SCALE_W];
            break;
        case CM_OP_JOINT: {
            const int m = (int)I[CM_JOINT_N];
            /* the weight, clamped to [0, 1], through smoothstep: C1 where it reaches 0 or 1 */
            const CM_V Jc = cm_clamp(st[--sp], 0.0f, 1.0f);
            const CM_V J = Jc * Jc * (3.0f - 2.0f * Jc);
            sp -= m;
            const float sw = I[CM_JOINT_SMOOTH];
            CM_V sum = st[sp], top = st[sp];
            for (int j = 1; j < m; ++j) {
                const CM_V f = st[sp + j];
                const CM_V h = cm_fmax(sw - cm_fabs(top - f), 0.0f) * (1.0f / sw);
                sum += f;
                top = CM_FN(vmax)(top, f) + (0.25f * sw) * h * h;
            }
            st[sp++] = -J * cm_fmax(sum - top, 0.0f);
            break;
        }
        case CM_OP_PCM: {
            const int m = (int)I[CM_PCM_M], all = m + (int)I[CM_PCM_CONTACTS];
            sp -= all;
            if (plain) {
                CM_V sum = 0.0f;
                for (int j = 0; j < m; ++j) sum += st[sp + j];
                st[sp] = sum;
            } else {
                st[sp] = CM_FN(pcm_combine)(st + sp, m, all, I[CM_PCM_W], I[CM_PCM_K]);
            }
            ++sp;
            break;
        }
        default:
            return (CM_V)CM_BAD_OPCODE_VALUE;
        }
    }
    return st[0];
}

CM_INLINE CM_V CM_FN(expr_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* H)
{
    return CM_FN(expr_field_mode)(px, py, pz, H, 0);
}

/* One cone item (CONE or BENT_CONE) of a PCM2 or PCMN term; CM_BAD_OPCODE_VALUE for any
 * other opcode. */
CM_INLINE CM_V CM_FN(cone_item)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* I)
{
    switch ((int)I[CM_SLOT_OP]) {
    case CM_OP_CONE:
        return CM_FN(cone_field)(px, py, pz, I);
    case CM_OP_BENT_CONE:
        return CM_FN(bent_field)(px, py, pz, I);
    default:
        return (CM_V)CM_BAD_OPCODE_VALUE;
    }
}

/* A PCM2 term; z0, z1: the item is known to be exactly zero on every point (eval_bricks'
 * step culling; 0 elsewhere), so it is not evaluated. PCM with an exactly zero item is the
 * other item's field (pcm(-iso) = 0; a zero member has presence 0), or 0 where the zero
 * item is the only member: the same values. */
CM_INLINE CM_V CM_FN(pcm2_field_z)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* H, int z0, int z1)
{
    CM_GLOBAL const float* I0 = H + CM_PRIM_STRIDE;
    CM_GLOBAL const float* I1 = CM_FN(next_item)(I0);
    const int two = (int)H[CM_PCM_M] == 2;
    if (z0 && (z1 || !two)) return 0.0f;
    if (z1) return CM_FN(cone_item)(px, py, pz, I0);
    if (z0) return CM_FN(cone_item)(px, py, pz, I1);
    if ((int)H[CM_PCM_BENT] == 0) /* both items plain cones: no bend test on the way */
        return CM_FN(pcm2_combine)(CM_FN(cone_field)(px, py, pz, I0), CM_FN(cone_field)(px, py, pz, I1), two, H);
    return CM_FN(pcm2_combine)(CM_FN(cone_item)(px, py, pz, I0), CM_FN(cone_item)(px, py, pz, I1), two, H);
}

/* A PCMN term: PCM of m >= 3 members (no contacts) in a private array instead of the
 * EXPR stack machine. zmask: bit i set where member i is known to be exactly zero on
 * every point (step culling); those are left out: an exactly zero member adds pcm(-iso)
 * = 0 to the others and its own candidate, 0 + 0, is below the result (at least 0); the
 * second-largest member field is unchanged while two members are left, and with one left
 * the term is that member's field. */
CM_INLINE CM_V CM_FN(pcmn_field_z)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* H, uint zmask)
{
    CM_V f[CM_EXPR_STACK];
    const int m = (int)H[CM_PCM_M];
    int na = 0;
    CM_GLOBAL const float* I = H + CM_PRIM_STRIDE;
    for (int i = 0; i < m; ++i, I = CM_FN(next_item)(I))
        if (!((zmask >> i) & 1u)) f[na++] = CM_FN(cone_item)(px, py, pz, I);
    if (na == 0) return 0.0f;
    if (na == 1) return f[0];
    if (na == 2) return CM_FN(pcm2_combine)(f[0], f[1], 1, H);
    if (na == 3) return CM_FN(pcm3_combine)(f[0], f[1], f[2], H);
    return CM_FN(pcm_combine)(f, na, na, H[CM_PCM_W], H[CM_PCM_K]);
}

/* One term of a program, dispatched on its opcode (uniform across lanes); an opcode that
 * is not a term's gives CM_BAD_OPCODE_VALUE. */
CM_INLINE CM_V CM_FN(term_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P)
{
    switch ((int)P[CM_SLOT_OP]) {
    case CM_OP_CONE:
        return CM_FN(cone_field)(px, py, pz, P);
    case CM_OP_PCM2:
        return CM_FN(pcm2_field_z)(px, py, pz, P, 0, 0);
    case CM_OP_PCMN:
        return CM_FN(pcmn_field_z)(px, py, pz, P, 0u);
    case CM_OP_BENT_CONE:
        return CM_FN(bent_field)(px, py, pz, P);
    case CM_OP_EXPR:
        return CM_FN(expr_field)(px, py, pz, P);
    case CM_OP_CB_PAIR:
        return CM_FN(cb_pair_field)(px, py, pz, P);
    case CM_OP_CB_CONE:
        return CM_FN(cb_cone_field)(px, py, pz, P);
    default:
        return (CM_V)CM_BAD_OPCODE_VALUE;
    }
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
    CM_V dx = px - P[CM_CONE_A], dy = py - P[CM_CONE_A + 1], dz = pz - P[CM_CONE_A + 2];
    CM_V traw = (dx * P[CM_CONE_AXIS] + dy * P[CM_CONE_AXIS + 1] + dz * P[CM_CONE_AXIS + 2]) * P[CM_CONE_INV_LEN2];
    CM_V ex = dx - traw * P[CM_CONE_AXIS], ey = dy - traw * P[CM_CONE_AXIS + 1], ez = dz - traw * P[CM_CONE_AXIS + 2];
    CM_V il = 1.0f / P[CM_CONE_LEN];
    CM_V e2x = (P[CM_CONE_AXIS + 1] * uz - P[CM_CONE_AXIS + 2] * uy) * il,
         e2y = (P[CM_CONE_AXIS + 2] * ux - P[CM_CONE_AXIS] * uz) * il,
         e2z = (P[CM_CONE_AXIS] * uy - P[CM_CONE_AXIS + 1] * ux) * il;
    CM_V c = ex * ux + ey * uy + ez * uz, sn = ex * e2x + ey * e2y + ez * e2z;
    CM_V inv = 1.0f / cm_fmax(cm_sqrt(c * c + sn * sn), 1e-30f);
    CM_V v = P[CM_CONE_V0] + cm_clamp(traw, 0.0f, 1.0f) * P[CM_CONE_LEN];
    *wc += f * c * inv;
    *ws += f * sn * inv;
    *wv += f * v;
    *w += f;
}

/* One cone record's texture: a CONE in its own frame, a BENT_CONE in its bend's unbent
 * frame (u = 0 along the unbent y, the outside of the bend). */
CM_INLINE void CM_FN(cone_record_uv_acc)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P, int bent, CM_V* wc,
                                         CM_V* ws, CM_V* wv, CM_V* w)
{
    if (bent) {
        CM_V lx, ly, lz;
        CM_FN(bend_unwarp)(px, py, pz, P, &lx, &ly, &lz);
        CM_FN(cone_uv_acc)(lx, ly, lz, P, 0.0f, 1.0f, 0.0f, wc, ws, wv, w);
    } else {
        CM_FN(cone_uv_acc)(px, py, pz, P, P[CM_CONE_E1], P[CM_CONE_E1 + 1], P[CM_CONE_E1 + 2], wc, ws, wv, w);
    }
}

/* A term's texture weights, accumulated into wc, ws, wv, w: its cones', those of the
 * cone instructions or items of an EXPR, PCM2 or PCMN, nothing for the Hart & Baker
 * terms (no texture frame). An opcode it does not know makes all four
 * CM_BAD_OPCODE_VALUE. */
CM_INLINE void CM_FN(term_uv_acc)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P, CM_V* wc,
                                  CM_V* ws, CM_V* wv, CM_V* w)
{
    int n = 0; /* instruction (item) slots after the header */
    switch ((int)P[CM_SLOT_OP]) {
    case CM_OP_CONE:
        CM_FN(cone_record_uv_acc)(px, py, pz, P, 0, wc, ws, wv, w);
        return;
    case CM_OP_BENT_CONE:
        CM_FN(cone_record_uv_acc)(px, py, pz, P, 1, wc, ws, wv, w);
        return;
    case CM_OP_CB_CONE:
    case CM_OP_CB_PAIR:
        return;
    case CM_OP_EXPR:
        n = (int)P[CM_EXPR_N];
        break;
    case CM_OP_PCM2:
    case CM_OP_PCMN:
        n = (int)P[CM_PCM_ITEM_SLOTS];
        break;
    default:
        *wc = *ws = *wv = *w = (CM_V)CM_BAD_OPCODE_VALUE;
        return;
    }
    CM_GLOBAL const float* I = P + CM_PRIM_STRIDE;
    for (int k = 0; k < n; ++k, I += CM_PRIM_STRIDE) {
        switch ((int)I[CM_SLOT_OP]) {
        case CM_OP_CONE:
            CM_FN(cone_record_uv_acc)(px, py, pz, I, 0, wc, ws, wv, w);
            break;
        case CM_OP_BENT_CONE:
            CM_FN(cone_record_uv_acc)(px, py, pz, I, 1, wc, ws, wv, w);
            k += CM_OP_SLOTS_BENT_CONE - 1;
            I += (CM_OP_SLOTS_BENT_CONE - 1) * CM_PRIM_STRIDE;
            break;
        case CM_OP_HALFSPACE:
        case CM_OP_SUM:
        case CM_OP_MIN:
        case CM_OP_MAX:
        case CM_OP_DIFF:
        case CM_OP_SCALE:
        case CM_OP_PCM:
        case CM_OP_JOINT:
            break; /* no texture of their own */
        default:
            *wc = *ws = *wv = *w = (CM_V)CM_BAD_OPCODE_VALUE;
            return;
        }
    }
}

/* The PCM deformation of one term (docs/bark.md, "Ridge discolouration"): the term's field
 * less its undeformed blend, the plain sum of the same members (a PCM's contacts, a
 * collar's parent cone, are terms of their own and not counted again). Positive where the
 * precise contact raises the field (the bulge of the propagation region: ridges and
 * collars), negative where it lowers it (the interpenetration region), exactly 0 where no
 * member's neighbour reaches (pcm(-iso) = 0) and for every term without a PCM.
 *   PCM2, PCMN: the combination less the sum of its member items;
 *   EXPR: expr_field less expr_field_mode with plain set (0 for an EXPR without PCM);
 *   other opcodes: 0 (CONE, BENT_CONE, the Hart & Baker terms); an opcode that is not a
 *   term's gives CM_BAD_OPCODE_VALUE. */
CM_INLINE CM_V CM_FN(term_pcm_excess)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P)
{
    switch ((int)P[CM_SLOT_OP]) {
    case CM_OP_CONE:
    case CM_OP_BENT_CONE:
    case CM_OP_CB_CONE:
    case CM_OP_CB_PAIR:
        return 0.0f;
    case CM_OP_PCM2: {
        CM_GLOBAL const float* I0 = P + CM_PRIM_STRIDE;
        CM_GLOBAL const float* I1 = CM_FN(next_item)(I0);
        const int two = (int)P[CM_PCM_M] == 2;
        const CM_V f0 = CM_FN(cone_item)(px, py, pz, I0), f1 = CM_FN(cone_item)(px, py, pz, I1);
        return CM_FN(pcm2_combine)(f0, f1, two, P) - (two ? f0 + f1 : f0);
    }
    case CM_OP_PCMN: {
        CM_V sum = 0.0f;
        CM_GLOBAL const float* I = P + CM_PRIM_STRIDE;
        for (int i = 0; i < (int)P[CM_PCM_M]; ++i, I = CM_FN(next_item)(I)) sum += CM_FN(cone_item)(px, py, pz, I);
        return CM_FN(pcmn_field_z)(px, py, pz, P, 0u) - sum;
    }
    case CM_OP_EXPR:
        return CM_FN(expr_field_mode)(px, py, pz, P, 0) - CM_FN(expr_field_mode)(px, py, pz, P, 1);
    default:
        return (CM_V)CM_BAD_OPCODE_VALUE;
    }
}

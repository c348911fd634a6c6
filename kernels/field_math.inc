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

/* Hart & Baker cone radius at the point of segment slot P closest to x: r(t) plus the
 * reaction wood (seed 000 eq 6) on the side the unit vector y points to:
 *   r(x) = r(t) + dr(t) (1 + n.y) / 2,  n = (x - closest) / |x - closest|,
 *   dr(t) = P[10] + t P[12] (the builder folds Delta r (1 - t_axis) into it).
 * Also returns the closest point's parameter t, the vector x - closest and its length. */
CM_INLINE CM_V CM_FN(cb_radius)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P,
                                CM_GLOBAL const float* Y, CM_V* t, CM_V* vx, CM_V* vy,
                                CM_V* vz, CM_V* d)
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
    return P[9] + tc * P[11] + (P[10] + tc * P[12]) * 0.5f * (1.0f + ny);
}

/* Hart & Baker lone cone: distance to the skeleton minus the radius there. */
CM_INLINE CM_V CM_FN(cb_cone_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P)
{
    CM_V t, vx, vy, vz, d;
    CM_V r = CM_FN(cb_radius)(px, py, pz, P, P, &t, &vx, &vy, &vz, &d);
    return d - r;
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
    CM_V t1, v1x, v1y, v1z, d1, t2, v2x, v2y, v2z, d2;
    CM_V r1 = CM_FN(cb_radius)(px, py, pz, P, Q, &t1, &v1x, &v1y, &v1z, &d1);
    CM_V r2 = CM_FN(cb_radius)(px, py, pz, Q, Q, &t2, &v2x, &v2y, &v2z, &d2);
    CM_V u = cm_fmin(t2 * P[15], 1.0f);
    r2 += P[14] * (1.0f - u) * (1.0f - u) * (1.0f + 2.0f * u);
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

/* One term of a program, dispatched on its opcode (uniform across lanes). */
CM_INLINE CM_V CM_FN(term_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* P)
{
    const int op = (int)P[3];
    if (op == CM_OP_CONE) return CM_FN(cone_field)(px, py, pz, P);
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

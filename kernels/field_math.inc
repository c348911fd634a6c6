/* The field math, written once over a generic lane type.
 * Include with CM_V (float, float8, float16, ...) and CM_FN(name) (a name mangler)
 * defined; may be included several times for different lane types. Branchless on
 * purpose: every lane takes the same path, which is what vectorises on PoCL and under
 * `#pragma omp simd` on the host. */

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

/* Summed field of primitives list[begin, end) (indices into prims). */
CM_INLINE CM_V CM_FN(sum_field)(CM_V px, CM_V py, CM_V pz, CM_GLOBAL const float* prims,
                               CM_GLOBAL const uint* list, uint begin, uint end)
{
    CM_V f = 0.0f;
    for (uint i = begin; i < end; ++i)
        f += CM_FN(cone_field)(px, py, pz, prims + (size_t)list[i] * CM_PRIM_STRIDE);
    return f;
}

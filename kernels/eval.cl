/* Cambium field kernels (OpenCL C 1.2). Built once per process from the embedded source. */
#include "field.h"

#define CM_V float16
#define CM_FN(name) name##_16
#include "field_math.inc"
#undef CM_V
#undef CM_FN

#define CM_V float8
#define CM_FN(name) name##_8
#include "field_math.inc"
#undef CM_V
#undef CM_FN

#define CM_V float
#define CM_FN(name) name##_1
#include "field_math.inc"
#undef CM_V
#undef CM_FN

/* Step culling: bit j of the result is set where cone item I (a CONE slot or a BENT_CONE
 * pair) is exactly zero at every voxel of step j, for 16 steps whose voxels lie in the
 * balls of radius rs around (sx, sy, sz). mag0 + the item's coordinates bound the size
 * of the coordinates, for the rounding margin.
 * A cone slot's field is zero where the distance d that cone_field measures is at least
 * its support R, and d >= |x - segment| - r_max (|x - segment|^2 = ax^2 + h^2 and
 * h <= dr + r(t)), so the item is zero on the ball where |centre - segment| >= r_max + R
 * + rs. A BENT_CONE's d is likewise at least D - r_max, D = sqrt(ax^2 + h^2) its unbent
 * point's distance to the unbent axis segment: h the distance to the bend's circle and ax
 * = R Delta, Delta the angle past the nearer end (the arc spans [-gamma, gamma], gamma =
 * Theta / 2, in the slot's frame). Over the ball h >= h(centre) - rs (h is 1-Lipschitz),
 * and R Delta >= R sin Delta = (R / rho) g with g = rho sin(|phi| - gamma) = |Y| cos gamma
 * - X sin gamma (1-Lipschitz, a maximum of two planes'), so, as rho <= rho(centre) + rs
 * over the ball and points with rho > R + r_max + R_w are zero by h alone, R Delta >=
 * kappa (g(centre) - rs) with kappa = R / min(rho(centre) + rs, R + r_max + R_w); less the
 * atan polynomial's error (5e-4 R) this bounds the kernel's ax. The item is
 * zero on the ball where those lower bounds of ax and h put D past r_max + R. The margin
 * (1e-4 relative, 1e-5 of the coordinates' size) is far above the float rounding of the
 * test and of the voxels' own field, which is therefore exactly 0 (u = max(1 - d^2 / R^2,
 * 0) = 0) on every voxel of a culled step. I is a CONE where it is not a BENT_CONE
 * (items_known). */
inline uint far_bits16(const float16 sx, const float16 sy, const float16 sz, const float rs, const float mag0,
                       __global const float* I)
{
    const float r0 = I[CM_CONE_R0], r1 = I[CM_CONE_R0] + I[CM_CONE_DR];
    const float rmax = r0 > r1 ? r0 : r1;
    float16 d2;
    float reach;
    if ((int)I[CM_SLOT_OP] == CM_OP_BENT_CONE) {
        __global const float* B = I + CM_PRIM_STRIDE;
        const float16 dx = sx - B[CM_BEND_C], dy = sy - B[CM_BEND_C + 1], dz = sz - B[CM_BEND_C + 2];
        const float16 X = dx * B[CM_BEND_ER] + dy * B[CM_BEND_ER + 1] + dz * B[CM_BEND_ER + 2];
        const float16 Y = dx * B[CM_BEND_ET] + dy * B[CM_BEND_ET + 1] + dz * B[CM_BEND_ET + 2];
        const float16 Z = dx * B[CM_BEND_EZ] + dy * B[CM_BEND_EZ + 1] + dz * B[CM_BEND_EZ + 2];
        const float16 rho = sqrt(X * X + Y * Y), l = rho - B[CM_BEND_R];
        const float mag = mag0 + fabs(B[CM_BEND_C]) + fabs(B[CM_BEND_C + 1]) + fabs(B[CM_BEND_C + 2]) + B[CM_BEND_R];
        const float slack = 1e-4f * rs + 1e-5f * (1.0f + mag);
        const float reach0 = rmax + 1.0f / sqrt(I[CM_CONE_INV_SUPPORT2]);
        const float16 kappa = B[CM_BEND_R] / (fmin(rho + rs, B[CM_BEND_R] + reach0) * 1.0001f + slack);
        const float16 hl = fmax(sqrt(l * l + Z * Z) - (rs * 1.0001f + slack), 0.0f);
        const float16 g = fabs(Y) * I[CM_BENT_COS_HALF] - X * I[CM_BENT_SIN_HALF];
        const float16 al = fmax(kappa * (g - (rs * 1.0001f + slack)) - (5e-4f * B[CM_BEND_R] + slack), 0.0f);
        d2 = al * al + hl * hl;
        reach = reach0 * 1.0001f + slack;
    } else {
        const float16 dx = sx - I[CM_CONE_A], dy = sy - I[CM_CONE_A + 1], dz = sz - I[CM_CONE_A + 2];
        const float16 t =
            clamp((dx * I[CM_CONE_AXIS] + dy * I[CM_CONE_AXIS + 1] + dz * I[CM_CONE_AXIS + 2]) * I[CM_CONE_INV_LEN2],
                  0.0f, 1.0f);
        const float16 ex = dx - t * I[CM_CONE_AXIS], ey = dy - t * I[CM_CONE_AXIS + 1], ez = dz - t * I[CM_CONE_AXIS + 2];
        d2 = ex * ex + ey * ey + ez * ez;
        const float mag = mag0 + fabs(I[CM_CONE_A]) + fabs(I[CM_CONE_A + 1]) + fabs(I[CM_CONE_A + 2]) + I[CM_CONE_LEN];
        reach = (rmax + 1.0f / sqrt(I[CM_CONE_INV_SUPPORT2]) + rs) * 1.0001f + 1e-5f * (1.0f + mag);
    }
    const int16 bits = isgreaterequal(d2, (float16)(reach * reach)) &
                       (int16)(1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096, 8192, 16384, 32768);
    const int8 b8 = bits.lo | bits.hi;
    const int4 b4 = b8.lo | b8.hi;
    const int2 b2 = b4.lo | b4.hi;
    return (uint)(b2.x | b2.y);
}

/* 1 if every item of the PCM2 or PCMN term H is a CONE or a BENT_CONE, the only items
 * the brick kernel's culled loops evaluate (they take an item that is not bent as a cone);
 * else the term's voxels get CM_BAD_OPCODE_VALUE. */
inline int items_known(__global const float* H)
{
    const int n = (int)H[CM_PCM_ITEM_SLOTS];
    for (int k = 0; k < n;) {
        const int op = (int)H[(1 + k) * CM_PRIM_STRIDE + CM_SLOT_OP];
        if (op == CM_OP_CONE) k += CM_OP_SLOTS_CONE;
        else if (op == CM_OP_BENT_CONE) k += CM_OP_SLOTS_BENT_CONE;
        else return 0;
    }
    return 1;
}

/* Evaluates the program's output (kernels/field.h) on the 512 voxels of each brick; one work-item per brick.
 * The brick is walked in 32 steps of 16 voxels: step l covers x = l / 4 and
 * y = 2 (l % 4) + {0, 1}, z = 0..7, so its 16 outputs are contiguous in OpenVDB leaf
 * order (offset = x * 64 + y * 8 + z) and one vstore16 writes them. A whole brick per
 * work-item amortises the per-work-item and per-work-group costs of CPU devices over
 * the few primitives a brick typically sees.
 * A summed program with cull set runs term by term over the 32 steps instead, and skips
 * the steps (and, in PCM terms, the items) where a cone item is exactly zero on all 16
 * voxels (far_bits16): most items reach only part of a brick. Its steps are blocks of
 * 2 x 2 x 4 voxels (x = 2 (l / 8) + {0, 1}, y = 2 (l / 2 % 4) + {0, 1}, z = 4 (l % 2) +
 * 0..3), which fit in smaller balls than a 1 x 2 x 8 row and so cull more. The sums are
 * taken in the same order, the voxels' coordinates are the same floats, and a skipped
 * item or term is exactly 0, so the values are the same.
 *   origins:  brick origin voxel coordinates (x, y, z, unused), one int4 per brick
 *   begin:    CSR offsets into list, nbricks + 1 entries
 *   list:     term slot indices per brick
 *   h:        voxel size; voxel (i, j, k) sits at (i h, j h, k h)
 *   combine:  CM_COMBINE_SUM or CM_COMBINE_MIN; band: the clamp of a min-combined field
 *   out:      512 floats per brick
 *   cull:     1: step culling (summed programs), 0: every item on every step */
__kernel void eval_bricks(__global const float* prims, __global const int4* origins,
                          __global const uint* begin, __global const uint* list,
                          const float h, const uint nbricks, const uint combine,
                          const float band, __global float* out, const uint cull)
{
    const uint brick = get_global_id(0);
    if (brick >= nbricks) return;
    const int4 o = origins[brick];
    const uint b0 = begin[brick], b1 = begin[brick + 1];
    const float16 yoff = (float16)(0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1);
    const float16 zoff = (float16)(0, 1, 2, 3, 4, 5, 6, 7, 0, 1, 2, 3, 4, 5, 6, 7);
    const float16 vz = ((float16)((float)o.z) + zoff) * h;
    if (!cull || combine != CM_COMBINE_SUM) {
        for (uint lane = 0; lane < 32u; ++lane) {
            const float16 vx = (float16)((float)(o.x + (int)(lane >> 2)) * h);
            const float16 vy = ((float16)((float)(o.y + (int)((lane & 3u) * 2u))) + yoff) * h;
            const float16 f = program_field_16(vx, vy, vz, prims, list, b0, b1, combine, band);
            vstore16(f, brick * 32u + lane, out);
        }
        return;
    }
    /* Step l's centre is at (2 (l / 8) + 1/2, 2 (l / 2 % 4) + 1/2, 4 (l % 2) + 3/2) voxels;
     * the ball of radius sqrt(1/4 + 1/4 + 9/4) voxels holds its 2 x 2 x 4 voxels. */
    const float16 cxo = (float16)(0.5f, 0.5f, 0.5f, 0.5f, 0.5f, 0.5f, 0.5f, 0.5f, 2.5f, 2.5f, 2.5f, 2.5f, 2.5f, 2.5f,
                                  2.5f, 2.5f);
    const float16 cyo = (float16)(0.5f, 0.5f, 2.5f, 2.5f, 4.5f, 4.5f, 6.5f, 6.5f, 0.5f, 0.5f, 2.5f, 2.5f, 4.5f, 4.5f,
                                  6.5f, 6.5f);
    const float16 czo = (float16)(1.5f, 5.5f, 1.5f, 5.5f, 1.5f, 5.5f, 1.5f, 5.5f, 1.5f, 5.5f, 1.5f, 5.5f, 1.5f, 5.5f,
                                  1.5f, 5.5f);
    const float16 sx0 = ((float16)((float)o.x) + cxo) * h, sx1 = ((float16)((float)(o.x + 4)) + cxo) * h;
    const float16 sy = ((float16)((float)o.y) + cyo) * h, sz = ((float16)((float)o.z) + czo) * h;
    const float rs = 1.6584f * h;
    const float mag0 = fabs((float)o.x * h) + fabs((float)o.y * h) + fabs((float)o.z * h) + 8.0f * h;
    /* voxel v of a step: (v / 8, v / 4 % 2, v % 4) from the step's first corner */
    const float16 xo = (float16)(0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1);
    const float16 yo = (float16)(0, 0, 0, 0, 1, 1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 1);
    const float16 zo = (float16)(0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3);
#define CM_FAR32(I) (far_bits16(sx0, sy, sz, rs, mag0, (I)) | (far_bits16(sx1, sy, sz, rs, mag0, (I)) << 16))
#define CM_VX(l) (((float16)((float)(o.x + (int)(2u * ((l) >> 3))))  + xo) * h)
#define CM_VY(l) (((float16)((float)(o.y + (int)(2u * (((l) >> 1) & 3u)))) + yo) * h)
#define CM_VZ(l) (((float16)((float)(o.z + (int)(4u * ((l) & 1u)))) + zo) * h)
/* the steps l_ of a mask in increasing order (its set bits) */
#define CM_EACH_STEP(mask) for (uint m_ = (mask); m_; m_ &= m_ - 1u) { const uint l_ = 31u - clz(m_ & (0u - m_));
#define CM_END_STEP }
/* A cone item's kind, for the loops below: 0 CONE, 1 BENT_CONE by mid_atan, 2 BENT_CONE by
 * fast_atan2 (field_math.inc bent_field); an item is a CONE where it is not a BENT_CONE
 * (items_known) */
#define CM_KIND(I) \
    ((int)(I)[CM_SLOT_OP] != CM_OP_BENT_CONE ? 0 : (I)[CM_PRIM_STRIDE + CM_BEND_ATAN] == 0.0f ? 1 : 2)
/* one cone item's own field on the steps of a mask, into DST[step] by OP (+= or =); the
 * kind's test is out of the loop, so that every loop is one straight body */
#define CM_ITEM_STEPS_OP(mask, I, DST, OP)                                                              \
    do {                                                                                                \
        const int k_ = CM_KIND(I);                                                                      \
        if (k_ == 1) {                                                                                  \
            CM_EACH_STEP(mask) DST[l_] OP bent_field_mid_16(CM_VX(l_), CM_VY(l_), CM_VZ(l_), (I)); CM_END_STEP \
        } else if (k_ == 2) {                                                                           \
            CM_EACH_STEP(mask) DST[l_] OP bent_field_any_16(CM_VX(l_), CM_VY(l_), CM_VZ(l_), (I)); CM_END_STEP \
        } else {                                                                                        \
            CM_EACH_STEP(mask) DST[l_] OP cone_field_16(CM_VX(l_), CM_VY(l_), CM_VZ(l_), (I)); CM_END_STEP \
        }                                                                                               \
    } while (0)
#define CM_ITEM_STEPS(mask, I) CM_ITEM_STEPS_OP(mask, I, acc, +=)
    float16 acc[32];
    /* the items' fields on the steps where a PCM term combines two or three of them */
    float16 t0[32], t1[32], t2[32];
    for (uint lane = 0; lane < 32u; ++lane) acc[lane] = (float16)(0.0f);
    for (uint i = b0; i < b1; ++i) {
        __global const float* P = prims + (size_t)list[i] * CM_PRIM_STRIDE;
        switch ((int)P[CM_SLOT_OP]) {
        case CM_OP_CONE: {
            const uint zero = CM_FAR32(P);
            for (uint lane = 0; lane < 32u; ++lane)
                if (!((zero >> lane) & 1u)) acc[lane] += cone_field_16(CM_VX(lane), CM_VY(lane), CM_VZ(lane), P);
            break;
        }
        case CM_OP_BENT_CONE:
            CM_ITEM_STEPS(~CM_FAR32(P), P);
            break;
        case CM_OP_PCM2: {
            if (!items_known(P)) {
                for (uint lane = 0; lane < 32u; ++lane) acc[lane] = (float16)CM_BAD_OPCODE_VALUE;
                break;
            }
            /* Each step takes the value pcm2_field_z gives it, split by which items are
             * live: one item alone is its own field (the other adds pcm(-iso) = 0 and, as a
             * member, has presence 0), the combination only where both are: each item's
             * field there first, then pcm2_combine. */
            __global const float* I0 = P + CM_PRIM_STRIDE;
            __global const float* I1 = next_item_16(I0);
            const uint z0 = CM_FAR32(I0), z1 = CM_FAR32(I1), both = ~z0 & ~z1;
            const int two = (int)P[CM_PCM_M] == 2;
            CM_ITEM_STEPS(~z0 & z1, I0);
            if (two) CM_ITEM_STEPS(z0 & ~z1, I1);
            if (both) {
                CM_ITEM_STEPS_OP(both, I0, t0, =);
                CM_ITEM_STEPS_OP(both, I1, t1, =);
                CM_EACH_STEP(both) acc[l_] += pcm2_combine_16(t0[l_], t1[l_], two, P); CM_END_STEP
            }
            break;
        }
        case CM_OP_PCMN: {
            if (!items_known(P)) {
                for (uint lane = 0; lane < 32u; ++lane) acc[lane] = (float16)CM_BAD_OPCODE_VALUE;
                break;
            }
            uint z[CM_EXPR_STACK];
            const int m = (int)P[CM_PCM_M];
            uint zero = 0xFFFFFFFFu;
            __global const float* I = P + CM_PRIM_STRIDE;
            __global const float* It[3];
            for (int k = 0; k < m; ++k) {
                z[k] = CM_FAR32(I);
                zero &= z[k];
                if (k < 3) It[k] = I;
                I = next_item_16(I);
            }
            if (m == 3) {
                /* pcmn_field_z by the live members: one alone is its own field, two their
                 * pcm2_combine (in member order), all three pcm3_combine; each member's
                 * field first where it is live beside another */
                const uint a = z[0], b = z[1], c = z[2];
                CM_ITEM_STEPS(~a & b & c, It[0]);
                CM_ITEM_STEPS(a & ~b & c, It[1]);
                CM_ITEM_STEPS(a & b & ~c, It[2]);
                CM_ITEM_STEPS_OP(~a & ~(b & c), It[0], t0, =);
                CM_ITEM_STEPS_OP(~b & ~(a & c), It[1], t1, =);
                CM_ITEM_STEPS_OP(~c & ~(a & b), It[2], t2, =);
                CM_EACH_STEP(~a & ~b & c) acc[l_] += pcm2_combine_16(t0[l_], t1[l_], 1, P); CM_END_STEP
                CM_EACH_STEP(~a & b & ~c) acc[l_] += pcm2_combine_16(t0[l_], t2[l_], 1, P); CM_END_STEP
                CM_EACH_STEP(a & ~b & ~c) acc[l_] += pcm2_combine_16(t1[l_], t2[l_], 1, P); CM_END_STEP
                CM_EACH_STEP(~a & ~b & ~c) acc[l_] += pcm3_combine_16(t0[l_], t1[l_], t2[l_], P); CM_END_STEP
            } else {
                for (uint lane = 0; lane < 32u; ++lane)
                    if (!((zero >> lane) & 1u)) {
                        uint zm = 0u;
                        for (int k = 0; k < m; ++k) zm |= ((z[k] >> lane) & 1u) << k;
                        acc[lane] += pcmn_field_z_16(CM_VX(lane), CM_VY(lane), CM_VZ(lane), P, zm);
                    }
            }
            break;
        }
        case CM_OP_EXPR:
        case CM_OP_CB_CONE:
        case CM_OP_CB_PAIR:
            for (uint lane = 0; lane < 32u; ++lane) acc[lane] += term_field_16(CM_VX(lane), CM_VY(lane), CM_VZ(lane), P);
            break;
        default:
            for (uint lane = 0; lane < 32u; ++lane) acc[lane] = (float16)CM_BAD_OPCODE_VALUE;
            break;
        }
    }
#undef CM_FAR32
#undef CM_VX
#undef CM_VY
#undef CM_VZ
#undef CM_EACH_STEP
#undef CM_END_STEP
#undef CM_ITEM_STEPS
#undef CM_ITEM_STEPS_OP
#undef CM_KIND
    for (uint lane = 0; lane < 32u; ++lane) {
        const float16 f = CM_ISO - acc[lane];
        /* the step's four runs of 4 voxels along z, at x * 64 + y * 8 + z in the leaf */
        const uint q = brick * 128u + (lane >> 3) * 32u + ((lane >> 1) & 3u) * 4u + (lane & 1u);
        vstore4(f.s0123, q, out);
        vstore4(f.s4567, q + 2u, out);
        vstore4(f.s89ab, q + 16u, out);
        vstore4(f.scdef, q + 18u, out);
    }
}

/* Field gradient by central differences at points, for vertex normals.
 * Lane k of one float8 is the stencil sample p + s_k * eps (s = +x, -x, +y, -y, +z, -z, 0, 0).
 *   points:   xyz per point
 *   brick_of: CSR row (into begin) whose primitive list covers the point +- eps
 *   out:      gradient of the program's output (negative inside, so it points
 *             outward), xyz per point */
__kernel void eval_gradients(__global const float* prims, __global const float* points,
                             __global const uint* brick_of, __global const uint* begin,
                             __global const uint* list, const float eps, const uint npoints,
                             const uint combine, const float band, __global float* out)
{
    const uint i = get_global_id(0);
    if (i >= npoints) return;
    const float8 sx = (float8)(1, -1, 0, 0, 0, 0, 0, 0);
    const float8 sy = (float8)(0, 0, 1, -1, 0, 0, 0, 0);
    const float8 sz = (float8)(0, 0, 0, 0, 1, -1, 0, 0);
    const float8 vx = (float8)(points[3 * i + 0]) + sx * eps;
    const float8 vy = (float8)(points[3 * i + 1]) + sy * eps;
    const float8 vz = (float8)(points[3 * i + 2]) + sz * eps;
    const uint r = brick_of[i];
    const float8 f = program_field_8(vx, vy, vz, prims, list, begin[r], begin[r + 1], combine, band);
    const float inv = 0.5f / eps;
    out[3 * i + 0] = (f.s0 - f.s1) * inv;
    out[3 * i + 1] = (f.s2 - f.s3) * inv;
    out[3 * i + 2] = (f.s4 - f.s5) * inv;
}

/* Blended texture coordinates at points (mesh vertices): the field-weighted mean of the
 * natural (u, v) of every cone primitive in the point's brick list (field_math.inc).
 *   out: uv per point; (0, 0) where no primitive reaches the point */
__kernel void eval_texcoords(__global const float* prims, __global const float* points,
                             __global const uint* brick_of, __global const uint* begin,
                             __global const uint* list, const uint npoints, __global float* out)
{
    const uint i = get_global_id(0);
    if (i >= npoints) return;
    const float x = points[3 * i + 0], y = points[3 * i + 1], z = points[3 * i + 2];
    const uint r = brick_of[i];
    float wc = 0.0f, ws = 0.0f, wv = 0.0f, w = 0.0f;
    for (uint k = begin[r]; k < begin[r + 1]; ++k)
        term_uv_acc_1(x, y, z, prims + (size_t)list[k] * CM_PRIM_STRIDE, &wc, &ws, &wv, &w);
    const float u = atan2(ws, wc) * 0.15915494309189535f + 0.5f;
    out[2 * i + 0] = u >= 1.0f ? 0.0f : u;
    out[2 * i + 1] = w > 0.0f ? wv / w : 0.0f;
}

/* The PCM deformation at points (mesh vertices; docs/bark.md, "Ridge discolouration"): the
 * sum over the terms in the point's list of term_pcm_excess (field_math.inc), each term's
 * field less its undeformed blend, in field units (iso = CM_ISO).
 *   rows:  per point, the row (into begin) listing the terms that can deform there
 *   out:   one float per point; 0 where no PCM term reaches */
__kernel void eval_pcm_excess(__global const float* prims, __global const float* points,
                              __global const uint* rows, __global const uint* begin,
                              __global const uint* list, const uint npoints, __global float* out)
{
    const uint i = get_global_id(0);
    if (i >= npoints) return;
    const float x = points[3 * i + 0], y = points[3 * i + 1], z = points[3 * i + 2];
    const uint r = rows[i];
    float d = 0.0f;
    for (uint k = begin[r]; k < begin[r + 1]; ++k) d += term_pcm_excess_1(x, y, z, prims + (size_t)list[k] * CM_PRIM_STRIDE);
    out[i] = d;
}

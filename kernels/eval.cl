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

/* Evaluates the program's output (kernels/field.h) on the 512 voxels of each brick; one work-item per brick.
 * The brick is walked in 32 steps of 16 voxels: step l covers x = l / 4 and
 * y = 2 (l % 4) + {0, 1}, z = 0..7, so its 16 outputs are contiguous in OpenVDB leaf
 * order (offset = x * 64 + y * 8 + z) and one vstore16 writes them. A whole brick per
 * work-item amortises the per-work-item and per-work-group costs of CPU devices over
 * the few primitives a brick typically sees.
 *   origins:  brick origin voxel coordinates (x, y, z, unused), one int4 per brick
 *   begin:    CSR offsets into list, nbricks + 1 entries
 *   list:     term slot indices per brick
 *   h:        voxel size; voxel (i, j, k) sits at (i h, j h, k h)
 *   combine:  CM_COMBINE_SUM or CM_COMBINE_MIN; band: the clamp of a min-combined field
 *   out:      512 floats per brick */
__kernel void eval_bricks(__global const float* prims, __global const int4* origins,
                          __global const uint* begin, __global const uint* list,
                          const float h, const uint nbricks, const uint combine,
                          const float band, __global float* out)
{
    const uint brick = get_global_id(0);
    if (brick >= nbricks) return;
    const int4 o = origins[brick];
    const uint b0 = begin[brick], b1 = begin[brick + 1];
    const float16 yoff = (float16)(0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1);
    const float16 zoff = (float16)(0, 1, 2, 3, 4, 5, 6, 7, 0, 1, 2, 3, 4, 5, 6, 7);
    const float16 vz = ((float16)((float)o.z) + zoff) * h;
    for (uint lane = 0; lane < 32u; ++lane) {
        const float16 vx = (float16)((float)(o.x + (int)(lane >> 2)) * h);
        const float16 vy = ((float16)((float)(o.y + (int)((lane & 3u) * 2u))) + yoff) * h;
        const float16 f = program_field_16(vx, vy, vz, prims, list, b0, b1, combine, band);
        vstore16(f, brick * 32u + lane, out);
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

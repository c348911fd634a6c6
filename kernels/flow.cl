/* Particle flow kernels (OpenCL C 1.2): seed 000 section 3, one work-item per particle.
 * The per-particle math is kernels/flow_math.inc (also the C++ host reference,
 * server/flow/flow_host.hpp); server/flow drives these kernels one step at a time.
 * Common arguments:
 *   prims:        the field program (kernels/field.h)
 *   begin, list:  CSR term lists of the spatial cells (server/flow)
 *   rows:         per particle, the CSR row covering it
 *   pos, vel:     4 floats per particle (x, y, z, unused)
 *   combine:      CM_COMBINE_SUM or CM_COMBINE_MIN
 *   fp:           CM_FLOW_NPARAMS floats (flow_math.inc) */
#include "field.h"

#define CM_V float8
#define CM_FN(name) name##_8
#define CM_BOTH_POS(a, b) any(isgreater((a), 0.0f) & isgreater((b), 0.0f)) /* as eval.cl */
#include "field_math.inc"
#undef CM_V
#undef CM_FN
#undef CM_BOTH_POS

#include "stencil8.inc"

/* The stencil the per-item math calls (kernels/stencil8.inc). */
#define flow_stencil cm_stencil8

#include "flow_math.inc"

/* Output and gradient at each particle: out = (f, df/dx, df/dy, df/dz) per particle. */
__kernel void flow_eval(__global const float* prims, __global const uint* begin,
                        __global const uint* list, __global const uint* rows,
                        __global const float* pos, const uint n, const uint combine,
                        __global const float* fp, __global float* out)
{
    const uint i = get_global_id(0);
    if (i >= n) return;
    const uint r = rows[i];
    float g[3];
    const float f = flow_stencil(pos[4 * i], pos[4 * i + 1], pos[4 * i + 2], fp[CM_FLOW_EPS], prims,
                                 list, begin[r], begin[r + 1], combine, fp[CM_FLOW_BAND], g);
    out[4 * i + 0] = f;
    out[4 * i + 1] = g[0];
    out[4 * i + 2] = g[1];
    out[4 * i + 3] = g[2];
}

/* Spring forces: acc (4 floats per particle) from the links to prev/next and the beam to
 * segment seg[i] of segs (8 floats per segment: a, unused, b, unused). */
__kernel void flow_forces(__global const float* pos, __global const float* vel,
                          __global const uint* prev, __global const uint* next,
                          __global const uint* seg, __global const float* segs, const uint n,
                          __global const float* fp, __global float* acc)
{
    const uint i = get_global_id(0);
    if (i >= n) return;
    float a[3];
    flow_forces_one(i, pos, vel, prev, next, seg, segs, fp, a);
    acc[4 * i + 0] = a[0];
    acc[4 * i + 1] = a[1];
    acc[4 * i + 2] = a[2];
    acc[4 * i + 3] = 0.0f;
}

/* Constrained semi-implicit Euler from given accelerations: pos_out, vel_out, and the
 * drift (2 floats per particle: the output at the entry position, |gradient| there). */
__kernel void flow_integrate(__global const float* prims, __global const uint* begin,
                             __global const uint* list, __global const uint* rows,
                             __global const float* pos, __global const float* vel,
                             __global const float* acc, const uint n, const uint combine,
                             __global const float* fp, __global float* pos_out,
                             __global float* vel_out, __global float* drift)
{
    const uint i = get_global_id(0);
    if (i >= n) return;
    float x[3], v[3], a[3];
    for (int k = 0; k < 3; ++k) {
        x[k] = pos[4 * i + k];
        v[k] = vel[4 * i + k];
        a[k] = acc[4 * i + k];
    }
    const uint r = rows[i];
    float gn;
    drift[2 * i] = flow_integrate_point(x, v, a, prims, list, begin[r], begin[r + 1], combine, fp, &gn);
    drift[2 * i + 1] = gn;
    for (int k = 0; k < 3; ++k) {
        pos_out[4 * i + k] = x[k];
        vel_out[4 * i + k] = v[k];
    }
    pos_out[4 * i + 3] = 0.0f;
    vel_out[4 * i + 3] = 0.0f;
}

/* Projection onto the surface (CM_FLOW_ITERS Newton steps): pos_out and the residual. */
__kernel void flow_project(__global const float* prims, __global const uint* begin,
                           __global const uint* list, __global const uint* rows,
                           __global const float* pos, const uint n, const uint combine,
                           __global const float* fp, __global float* pos_out,
                           __global float* resid)
{
    const uint i = get_global_id(0);
    if (i >= n) return;
    float x[3] = {pos[4 * i], pos[4 * i + 1], pos[4 * i + 2]};
    float g[3];
    const uint r = rows[i];
    resid[i] = flow_project_point(x, prims, list, begin[r], begin[r + 1], combine, fp, g);
    pos_out[4 * i + 0] = x[0];
    pos_out[4 * i + 1] = x[1];
    pos_out[4 * i + 2] = x[2];
    pos_out[4 * i + 3] = 0.0f;
}

/* One whole step (forces, then the constrained integration), what server/flow runs. */
__kernel void flow_step(__global const float* prims, __global const uint* begin,
                        __global const uint* list, __global const uint* rows,
                        __global const float* pos, __global const float* vel,
                        __global const uint* prev, __global const uint* next,
                        __global const uint* seg, __global const float* segs, const uint n,
                        const uint combine, __global const float* fp, __global float* pos_out,
                        __global float* vel_out, __global float* drift)
{
    const uint i = get_global_id(0);
    if (i >= n) return;
    flow_step_one(i, prims, begin, list, rows, pos, vel, prev, next, seg, segs, combine, fp,
                  pos_out, vel_out, drift);
}

/* flow_step with its per-particle inputs and outputs packed, what server/flow runs: state =
 * pos | vel (4 n floats each), idx = prev | next | seg | rows (n each), out = pos_out |
 * vel_out (4 n each) | drift (2 n). One write of each and one read a step instead of six
 * writes and three reads (each a command the CPU device schedules). */
__kernel void flow_step_packed(__global const float* prims, __global const uint* begin,
                               __global const uint* list, __global const float* state,
                               __global const uint* idx, __global const float* segs, const uint n,
                               const uint combine, __global const float* fp, __global float* out)
{
    const uint i = get_global_id(0);
    if (i >= n) return;
    flow_step_one(i, prims, begin, list, idx + 3 * n, state, state + 4 * n, idx, idx + n, idx + 2 * n,
                  segs, combine, fp, out, out + 4 * n, out + 8 * n);
}

/* Program output and its central-difference gradient at p, the seven samples (+x, -x, +y,
 * -y, +z, -z, p) evaluated as one float8 (the eval_gradients layout of eval.cl). Shared by
 * flow.cl and render.cl; include after field_math.inc has been included with CM_V float8
 * (it calls program_field_8). */
#ifndef CAMBIUM_KERNELS_STENCIL8_INC
#define CAMBIUM_KERNELS_STENCIL8_INC
inline float cm_stencil8(float px, float py, float pz, float eps, __global const float* prims,
                         __global const uint* list, uint b0, uint b1, uint combine, float band, float* g)
{
    const float8 sx = (float8)(1, -1, 0, 0, 0, 0, 0, 0);
    const float8 sy = (float8)(0, 0, 1, -1, 0, 0, 0, 0);
    const float8 sz = (float8)(0, 0, 0, 0, 1, -1, 0, 0);
    const float8 f = program_field_8((float8)(px) + sx * eps, (float8)(py) + sy * eps,
                                     (float8)(pz) + sz * eps, prims, list, b0, b1, combine, band);
    const float inv = 0.5f / eps;
    g[0] = (f.s0 - f.s1) * inv;
    g[1] = (f.s2 - f.s3) * inv;
    g[2] = (f.s4 - f.s5) * inv;
    return f.s6;
}
#endif

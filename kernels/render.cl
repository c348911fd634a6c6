/* Preview ray-marcher (OpenCL C 1.2): one work-item per pixel, an orthographic
 * ray sphere-traced through the field program over a uniform grid of term cells. The
 * per-ray math is kernels/render_math.inc (also the C++ host reference,
 * server/preview/trace.cpp); server/preview/trace.cpp builds the grid and drives it.
 * Arguments:
 *   rp:            CM_R_NPARAMS floats (render_math.inc)
 *   prims:         the field program (kernels/field.h)
 *   begin, list:   CSR term lists of the grid's rows (row 0: empty)
 *   cells:         per grid cell (x fastest), its row, 0 where no surface can be
 *   lip:           per row, the bound on the output's gradient there
 *   width, height: the image
 *   rgb:           3 bytes per pixel, rows top to bottom
 *   info:          per pixel, 8-sample evaluations, bit 31 set on a hit
 *   depth:         per pixel, the hit's ray parameter t (CM_R_MISS on a miss)
 *   normal:        3 floats per pixel, the unit normal of the shading (0 on a miss) */
#include "field.h"

#define CM_V float8
#define CM_FN(name) name##_8
#define CM_BOTH_POS(a, b) any(isgreater((a), 0.0f) & isgreater((b), 0.0f)) /* as eval.cl */
#include "field_math.inc"
#undef CM_V
#undef CM_FN
#undef CM_BOTH_POS

/* Eight samples along the ray as one float8. */
inline void render_samples8(const float* o, const float* d, float t0, float dt, __global const float* prims,
                            __global const uint* list, uint b0, uint b1, uint combine, float band, float* g)
{
    const float8 t = (float8)(t0) + (float8)(0, 1, 2, 3, 4, 5, 6, 7) * dt;
    const float8 f = program_field_8((float8)(o[0]) + t * d[0], (float8)(o[1]) + t * d[1],
                                     (float8)(o[2]) + t * d[2], prims, list, b0, b1, combine, band);
    vstore8(f, 0, g);
}

#include "stencil8.inc"

/* The stencil the per-item math calls (kernels/stencil8.inc). */
#define render_stencil cm_stencil8

#include "render_math.inc"

/* Traces pixel i (y * width + x) and writes its colour, info, depth and normal there. */
void trace_pixel(const uint i, __global const float* rp, __global const float* prims, __global const uint* begin,
                 __global const uint* list, __global const uint* cells, __global const float* lip, const uint width,
                 __global uchar* rgb, __global uint* info, __global float* depth, __global float* normal)
{
    const uint px = i % width, py = i / width;
    float c[3], t, n[3];
    info[i] = render_pixel(px, py, rp, prims, begin, list, cells, lip, c, &t, n);
    depth[i] = t;
    normal[3 * i + 0] = n[0];
    normal[3 * i + 1] = n[1];
    normal[3 * i + 2] = n[2];
    rgb[3 * i + 0] = (uchar)render_byte(c[0]);
    rgb[3 * i + 1] = (uchar)render_byte(c[1]);
    rgb[3 * i + 2] = (uchar)render_byte(c[2]);
}

__kernel void render_trace(__global const float* rp, __global const float* prims, __global const uint* begin,
                           __global const uint* list, __global const uint* cells, __global const float* lip,
                           const uint width, const uint height, __global uchar* rgb, __global uint* info,
                           __global float* depth, __global float* normal)
{
    const uint i = get_global_id(0);
    if (i >= width * height) return;
    trace_pixel(i, rp, prims, begin, list, cells, lip, width, rgb, info, depth, normal);
}

/* render_trace over a list of pixels: work-item k traces pixel pixels[k] (y * width + x)
 * and writes its outputs at that pixel's place; pixels not in the list are not written
 * (preview/trace.cpp leaves them as misses). */
__kernel void render_trace_list(__global const float* rp, __global const float* prims, __global const uint* begin,
                                __global const uint* list, __global const uint* cells, __global const float* lip,
                                const uint width, const uint count, __global const uint* pixels, __global uchar* rgb,
                                __global uint* info, __global float* depth, __global float* normal)
{
    const uint k = get_global_id(0);
    if (k >= count) return;
    trace_pixel(pixels[k], rp, prims, begin, list, cells, lip, width, rgb, info, depth, normal);
}

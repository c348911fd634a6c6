/* Host (C++) instantiation of the field math with one float lane: the reference that the
 * device-vs-host tests compare against, and the body of the native benchmark loop. */
#ifndef CAMBIUM_KERNELS_FIELD_HOST_H
#define CAMBIUM_KERNELS_FIELD_HOST_H
#include <cstddef>
#include "field.h"

namespace cambium::kern {
#define CM_V float
#define CM_FN(name) name
#include "field_math.inc"
#undef CM_V
#undef CM_FN

/* The field at (px, py, pz) and its central-difference gradient (step eps) into g: the
 * host's counterpart of the kernels' cm_stencil8, behind flow_stencil and render_stencil. */
CM_INLINE float cm_stencil_host(float px, float py, float pz, float eps, const float* prims, const uint* list, uint b0,
                                uint b1, uint combine, float band, float* g) {
    auto F = [&](float x, float y, float z) { return program_field(x, y, z, prims, list, b0, b1, combine, band); };
    const float inv = 0.5f / eps;
    g[0] = (F(px + eps, py, pz) - F(px - eps, py, pz)) * inv;
    g[1] = (F(px, py + eps, pz) - F(px, py - eps, pz)) * inv;
    g[2] = (F(px, py, pz + eps) - F(px, py, pz - eps)) * inv;
    return F(px, py, pz);
}
}  // namespace cambium::kern
#endif

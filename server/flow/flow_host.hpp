/* Host (C++) instantiation of the particle-flow math (kernels/flow_math.inc) over the
 * float field math of kernels/field_host.h: the reference the flow kernels are tested
 * against, and what server/flow uses to project the particles it inserts. The stencil
 * takes the same seven samples as kernels/flow.cl, one at a time. */
#pragma once

#include "kernels/field_host.h"

namespace cambium::kern {
CM_INLINE float flow_stencil(float px, float py, float pz, float eps, const float* prims, const uint* list, uint b0,
                         uint b1, uint combine, float band, float* g) {
    return cm_stencil_host(px, py, pz, eps, prims, list, b0, b1, combine, band, g);
}
#include "kernels/flow_math.inc"
}  // namespace cambium::kern

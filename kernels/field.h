/* Field program layout shared by host and kernels. Numbers here never change: they are
 * part of every cache key through the kernel source hash.
 *
 * A primitive is CM_PRIM_STRIDE floats:
 *   [0..2]  a: base point of the skeletal segment
 *   [3]     opcode (CM_OP_*), stored as a float holding a small integer
 *   [4..6]  b - a: segment axis
 *   [7]     1 / |b - a|^2
 *   [8]     |b - a|
 *   [9]     cone skeleton radius at the base (r_cb)
 *   [10]    1 / R^2, R the compact support radius of the distance field
 *   [11]    cone skeleton radius slope: r_c(t) = r_cb + t * [11]
 *   [12..15] reserved (0)
 * The surface is where the summed field equals CM_ISO; kernels write CM_ISO - F, which is
 * negative inside (the OpenVDB level-set convention). */
#ifndef CAMBIUM_KERNELS_FIELD_H
#define CAMBIUM_KERNELS_FIELD_H

#include "compat.h"

#define CM_PRIM_STRIDE 16
#define CM_ISO 0.5f
#define CM_BRICK 8 /* bricks are 8^3 voxels, the size of an OpenVDB leaf */

/* Fixed-numbered opcodes, one X-macro for host and kernels. Never renumber. */
#define CM_OPCODES(X) \
    X(CONE, 1) /* Wyvill (1 - d^2/R^2)^3 of the distance to a skeletal cone, summed */

#define CM_DEFINE_OP(name, num) CM_OP_##name = num,
enum { CM_OPCODES(CM_DEFINE_OP) CM_OP_COUNT_ };
#undef CM_DEFINE_OP

#endif

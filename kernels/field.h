/* Field program layout shared by host and kernels. Numbers here never change: they are
 * part of every cache key through the kernel source hash.
 *
 * A program is an array of 16-float slots holding terms. A term is one record of one or
 * more consecutive slots; slot [3] of its first slot is its opcode (CM_OP_*, a float
 * holding a small integer), which also fixes how many slots it spans. Per-brick lists
 * hold the slot index of each term's first slot. The program's terms are combined by one
 * operator (CM_COMBINE_*), passed to the kernels with the program.
 *
 * Cone slot (one skeletal segment with a linear radius profile), used by every opcode:
 *   [0..2]  a: base point of the skeletal segment
 *   [3]     opcode in a term's first slot; 0 in continuation slots
 *   [4..6]  b - a: segment axis
 *   [7]     1 / |b - a|^2
 *   [8]     |b - a|
 *   [9]     radius at the base: r(t) = [9] + t * [11], t the clamped axial parameter
 *   [10]    CONE: 1 / R^2, R the Wyvill support.  CB_*: reaction wood at the base
 *   [11]    radius slope per unit t
 *   [12]    CB_*: reaction wood slope per unit t (Delta r (1 - t_axis) over the cone)
 *   [13..15] per opcode, below
 *
 * CM_OP_CONE (1 slot, summed): Wyvill (1 - d^2/R^2)^3 of the distance past the cone
 *   (a skeletal cone of radius r(t) with the iso offset folded into R); [12..15] = 0.
 * CM_OP_CB_CONE (1 slot, min-combined): f = |x - closest(x, L)| - r(t) (Hart & Baker's
 *   lone cone); [13..15] y as in CB_PAIR slot 1.
 * CM_OP_CB_PAIR (2 slots, min-combined): the Hart & Baker cone blend (seed 000 eqs 2-6)
 *   of a parent L1 (slot 0) and a child L2 (slot 1):
 *     slot 0 [13] radius blend: 0 = spatial distance (eq 4), 1 = linear (eq 5)
 *     slot 0 [14] cubic swelling: radius added at the child's base
 *     slot 0 [15] cubic swelling: 1 / extent, in units of the child's t
 *     slot 1 [13..15] y: the reaction wood direction (a unit vector, or 0 for none),
 *                     used by both cones (one direction per tree)
 *
 * Output of the kernels, negative inside (the OpenVDB level-set convention):
 *   CM_COMBINE_SUM: CM_ISO - sum of terms (the surface is where the sum equals CM_ISO)
 *   CM_COMBINE_MIN: min of terms clamped to [-band, band] (roughly a distance) */
#ifndef CAMBIUM_KERNELS_FIELD_H
#define CAMBIUM_KERNELS_FIELD_H

#include "compat.h"

#define CM_PRIM_STRIDE 16 /* floats per slot */
#define CM_ISO 0.5f
#define CM_BRICK 8 /* bricks are 8^3 voxels, the size of an OpenVDB leaf */

/* Fixed-numbered opcodes and their slot counts, one X-macro for host and kernels.
 * Never renumber. */
#define CM_OPCODES(X)                                                           \
    X(CONE, 1, 1)    /* Wyvill field of the distance to a skeletal cone, summed */ \
    X(CB_CONE, 2, 1) /* Hart-Baker lone cone distance, min-combined */           \
    X(CB_PAIR, 3, 2) /* Hart-Baker cone blend of a parent and a child, min-combined */

#define CM_DEFINE_OP(name, num, slots) CM_OP_##name = num,
enum { CM_OPCODES(CM_DEFINE_OP) CM_OP_COUNT_ };
#undef CM_DEFINE_OP

#define CM_COMBINE_SUM 0u
#define CM_COMBINE_MIN 1u

#endif

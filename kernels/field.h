/* Field program layout shared by host and kernels. Numbers here never change: they are
 * part of every cache key through the kernel source hash. Every slot below has a name
 * (CM_CONE_*, CM_BEND_*, ... after the opcodes); the builders, the kernels and the host
 * evaluators index slots by those names only, and the layout checks at the end of this
 * file refuse to compile (as C++ and as OpenCL C) a layout whose fields overlap or leave
 * the slot.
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
 * CONE slot [12..15] (texture coordinates, not read by the field): v at the base (arc
 *   length from the root), and e1, the unit vector around the axis where u = 1/2 (the
 *   u seam is at -e1); e1 = 0 marks a primitive without texture (field_math.inc).
 *
 * CM_OP_EXPR (summed): slot 0 [0] = n, the number of instruction slots that follow;
 *   they run as a postfix program over a stack of at most CM_EXPR_STACK values and leave
 *   exactly one, the term's field. Instructions:
 *   CONE       one cone slot as above; pushes its Wyvill field
 *   BENT_CONE  slot 0: a cone slot in the bend's unbent frame (a = 0, b - a = (L, 0, 0),
 *              L the arc length); slot 1: [0..2] C the bend circle's centre, [4..6] e_r
 *              (unit, from C to the arc's middle), [8..10] e_t (unit tangent there),
 *              [12..14] e_z = e_r x e_t, [7] R the circle's radius. A point x maps to
 *              (R phi + L / 2, |d_rt| - R, d.e_z), phi = atan2(d.e_t, d.e_r), d = x - C,
 *              d_rt its part in the bend plane: the arc spans phi in [-Theta / 2,
 *              Theta / 2], Theta = L / R its angle. Slot 0 [12] holds v at the base; u is
 *              measured from e_r (the outside of the bend). Slot 1 [3]: 0 where the field
 *              is 0 beyond 45 degrees from e_r (phi by field_math.inc's mid_atan), 1 else
 *              (by fast_atan2). For eval.cl's step culling: slot 0 [13], [14] = sin,
 *              cos of Theta / 2 (0, 0: no bound of the angle past an end); slot 0 [15]
 *              and slot 1 [11], [15] are 0.
 *   HALFSPACE  [0..2] p on the plane, [4..6] unit normal n (out of the kept side),
 *              [7] 1 / rho: pushes clamp(iso (1 - (x - p).n / rho), 0, 1)
 *   SUM, MIN, MAX, DIFF   binary operators on the two top values
 *   SCALE      [0] w: multiplies the top value
 *   JOINT      [0] n members, [1] s > 0: pops J (the joint's weight, used as
 *              w = smoothstep(clamp(J, 0, 1)) = J^2 (3 - 2 J)) and then the n member
 *              values f_i below it; pushes -w max(sum f_i - smax f_i, 0), the part of the members' sum that counts
 *              their overlap more than once. smax folds m(a, b) = max(a, b) + s h^2 / 4,
 *              h = max(s - |a - b|, 0) / s, over the members in order: the maximum with
 *              its crease rounded over s (C1, slopes in [0, 1]; at most s / 4 above the
 *              maximum per fold). A term
 *              [members, J, JOINT] summed with the members' own terms makes the field
 *              smax f_i where J = 1 (no summation bulge at a shared joint) and sum f_i
 *              where J = 0 (docs/model.md, "Joint compensation").
 *   PCM        [0] m members, [1] n contacts, [4] w propagation width, [5] k bulge,
 *              [6] the bulge's maximum (for the host's bounds)
 *              (docs/model.md): member i becomes f_i + chi(f_i) sum over the others j
 *              of pcm(f_j - iso), chi its presence; pushes the max over members (at
 *              least 0).
 *
 * CM_OP_PCM2 (summed): the common PCM of exactly two values, in registers: header
 *   [0] m (2: two members; 1: a member and a contact), [1] the items' slot count,
 *   [2] 1 if an item is a BENT_CONE (0: two plain cones, the fast path),
 *   [4] w, [5] k, [6] the bulge's
 *   maximum, then two items, each a CONE slot or a BENT_CONE pair. Same value as the
 *   EXPR [item, item, PCM(m, 2 - m)].
 *
 * CM_OP_PCMN (summed): PCM of m >= 3 members without contacts, in a private array:
 *   header [0] m, [1] the items' slot count, [2] 1 if an item is a BENT_CONE, [4] w,
 *   [5] k, [6] the bulge's maximum, then m items, each a CONE slot or a BENT_CONE pair.
 *   Same value as the EXPR [item, ..., item, PCM(m, 0)].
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
 * Never renumber. A term's first slot holds CONE, CB_CONE, CB_PAIR or EXPR; the other
 * opcodes are instructions inside an EXPR term; BENT_CONE may also stand alone as a
 * term (a lone bent cone, summed, without the stack machine). */
#define CM_OPCODES(X)                                                                  \
    X(CONE, 1, 1)      /* Wyvill field of the distance to a skeletal cone */            \
    X(CB_CONE, 2, 1)   /* Hart-Baker lone cone distance, min-combined */                \
    X(CB_PAIR, 3, 2)   /* Hart-Baker cone blend of a parent and a child, min-combined */ \
    X(EXPR, 4, 1)      /* a BlobTree sub-tree: header of a postfix instruction list */  \
    X(HALFSPACE, 5, 1) /* push the field of a half-space (CSG cutter) */                \
    X(SUM, 6, 1)       /* pop b, a; push a + b (summation blend) */                     \
    X(MIN, 7, 1)       /* pop b, a; push min(a, b) (CSG intersection) */                \
    X(MAX, 8, 1)       /* pop b, a; push max(a, b) (CSG union) */                       \
    X(DIFF, 9, 1)      /* pop b, a; push min(a, 2 iso - b) (CSG difference a - b) */    \
    X(SCALE, 10, 1)    /* top *= w (w < 0: a negative-field primitive) */              \
    X(PCM, 11, 1)      /* pop m members then n contacts; push their precise contact */ \
    X(BENT_CONE, 12, 2) /* push a Wyvill cone under a Barr bend warp */           \
    X(PCM2, 13, 1)     /* a term: PCM of two cone items without the stack machine */ \
    X(PCMN, 14, 1)     /* a term: PCM of 3 or more member cone items, no stack machine */ \
    X(JOINT, 15, 1)    /* pop J, then n members; push -smoothstep(J) (sum - max) (joints) */

#define CM_DEFINE_OP(name, num, slots) CM_OP_##name = num,
enum { CM_OPCODES(CM_DEFINE_OP) CM_OP_COUNT_ };
#undef CM_DEFINE_OP
/* CM_OP_SLOTS_<name>: the slots one record of the opcode spans */
#define CM_DEFINE_OP_SLOTS(name, num, slots) CM_OP_SLOTS_##name = slots,
enum { CM_OPCODES(CM_DEFINE_OP_SLOTS) CM_OP_SLOTS_COUNT_ };
#undef CM_DEFINE_OP_SLOTS

#define CM_EXPR_STACK 16 /* deepest EXPR stack; builders stay within it */

#define CM_COMBINE_SUM 0u
#define CM_COMBINE_MIN 1u

/* Slot fields (float offsets into one slot); a field of 3 floats is a vector x, y, z at
 * name + 0, 1, 2. The layout above, by name. */
enum {
    CM_SLOT_OP = 3, /* the opcode, in a term's or an instruction's first slot */

    /* Cone slot (CONE, and slot 0 of a BENT_CONE in its unbent frame) */
    CM_CONE_A = 0,            /* 3: base point a */
    CM_CONE_AXIS = 4,         /* 3: b - a */
    CM_CONE_INV_LEN2 = 7,     /* 1 / |b - a|^2 */
    CM_CONE_LEN = 8,          /* |b - a| */
    CM_CONE_R0 = 9,           /* radius at the base */
    CM_CONE_INV_SUPPORT2 = 10, /* 1 / R^2, R the Wyvill support */
    CM_CONE_DR = 11,          /* radius slope per unit t */
    CM_CONE_V0 = 12,          /* texture v at the base */
    CM_CONE_E1 = 13,          /* 3: texture e1 (0: no texture) */

    /* Hart & Baker cone slot (CB_CONE, either slot of a CB_PAIR): the cone slot's A, AXIS,
     * INV_LEN2, LEN, R0 and DR, and */
    CM_CB_RW0 = 10,      /* reaction wood at the base */
    CM_CB_RW_SLOPE = 12, /* reaction wood slope per unit t */
    CM_CB_Y = 13,        /* 3: reaction wood direction (CB_CONE, CB_PAIR slot 1) */
    CM_CBP_BLEND = 13,   /* CB_PAIR slot 0: radius blend, 0 spatial, 1 linear */
    CM_CBP_SWELL = 14,   /* CB_PAIR slot 0: cubic swelling, radius at the child's base */
    CM_CBP_SWELL_SPAN = 15, /* CB_PAIR slot 0: cubic swelling, 1 / extent in the child's t */

    /* BENT_CONE slot 0 (a cone slot) for eval.cl's step culling */
    CM_BENT_SIN_HALF = 13, /* sin(Theta / 2) */
    CM_BENT_COS_HALF = 14, /* cos(Theta / 2) */
    /* BENT_CONE slot 1: the bend */
    CM_BEND_C = 0,    /* 3: the bend circle's centre */
    CM_BEND_ATAN = 3, /* 0: angle by mid_atan (field 0 beyond 45 degrees), 1: fast_atan2 */
    CM_BEND_ER = 4,   /* 3: e_r, unit, from C to the arc's middle */
    CM_BEND_R = 7,    /* the circle's radius */
    CM_BEND_ET = 8,   /* 3: e_t, the unit tangent at the arc's middle */
    CM_BEND_EZ = 12,  /* 3: e_z = e_r x e_t */

    /* HALFSPACE */
    CM_HALF_P = 0,       /* 3: a point on the plane */
    CM_HALF_N = 4,       /* 3: unit normal, out of the kept side */
    CM_HALF_INV_RHO = 7, /* 1 / rho */

    /* SCALE */
    CM_SCALE_W = 0,

    /* JOINT */
    CM_JOINT_N = 0,      /* members */
    CM_JOINT_SMOOTH = 1, /* s: the width, in field units, over which the maximum is rounded */

    /* EXPR header */
    CM_EXPR_N = 0,     /* instruction slots that follow */
    CM_EXPR_DEPTH = 1, /* the deepest stack the instructions reach (for the host) */

    /* PCM instruction, and the PCM2 and PCMN headers */
    CM_PCM_M = 0,          /* members */
    CM_PCM_CONTACTS = 1,   /* PCM instruction: contacts */
    CM_PCM_ITEM_SLOTS = 1, /* PCM2, PCMN: the items' slot count */
    CM_PCM_BENT = 2,       /* PCM2, PCMN: 1 if an item is a BENT_CONE */
    CM_PCM_W = 4,          /* propagation width w */
    CM_PCM_K = 5,          /* bulge k */
    CM_PCM_BULGE_MAX = 6   /* the bulge's maximum (for the host's bounds) */
};

/* A value no field takes: what the kernels' evaluators give for an opcode they do not
 * know (model::check_program refuses such programs before they reach a kernel). */
#ifdef __OPENCL_VERSION__
#define CM_BAD_OPCODE_VALUE NAN
#else
#define CM_BAD_OPCODE_VALUE __builtin_nanf("")
#endif

/* Layout checks, compiled by the host and by every kernel: within each record the fields
 * are disjoint and inside the slot. A field of width w at offset o covers the bits
 * ((1 << w) - 1) << o of a 16-bit mask; the fields are disjoint exactly when the sum of
 * their masks equals their union. */
#ifdef __cplusplus
#define CM_STATIC_ASSERT(cond, name) static_assert(cond, #name)
#else
#define CM_STATIC_ASSERT(cond, name) typedef char cm_layout_check_##name[(cond) ? 1 : -1]
#endif
#define CM_FIELD_MASK(off, width) ((((1u << (width)) - 1u) << (off)))
#define CM_FIELD_SUM(off, width) +CM_FIELD_MASK(off, width)
#define CM_FIELD_OR(off, width) | CM_FIELD_MASK(off, width)
#define CM_CHECK_RECORD(REC, name)                                                         \
    CM_STATIC_ASSERT((0u REC(CM_FIELD_SUM)) == (0u REC(CM_FIELD_OR)), name##_fields_disjoint); \
    CM_STATIC_ASSERT((0u REC(CM_FIELD_OR)) < (1u << CM_PRIM_STRIDE), name##_fields_in_slot)

#define CM_REC_CONE(F)                                                                     \
    F(CM_CONE_A, 3) F(CM_SLOT_OP, 1) F(CM_CONE_AXIS, 3) F(CM_CONE_INV_LEN2, 1) F(CM_CONE_LEN, 1) \
    F(CM_CONE_R0, 1) F(CM_CONE_INV_SUPPORT2, 1) F(CM_CONE_DR, 1) F(CM_CONE_V0, 1) F(CM_CONE_E1, 3)
#define CM_REC_CB_CONE(F)                                                                  \
    F(CM_CONE_A, 3) F(CM_SLOT_OP, 1) F(CM_CONE_AXIS, 3) F(CM_CONE_INV_LEN2, 1) F(CM_CONE_LEN, 1) \
    F(CM_CONE_R0, 1) F(CM_CB_RW0, 1) F(CM_CONE_DR, 1) F(CM_CB_RW_SLOPE, 1) F(CM_CB_Y, 3)
#define CM_REC_CB_PAIR0(F)                                                                 \
    F(CM_CONE_A, 3) F(CM_SLOT_OP, 1) F(CM_CONE_AXIS, 3) F(CM_CONE_INV_LEN2, 1) F(CM_CONE_LEN, 1) \
    F(CM_CONE_R0, 1) F(CM_CB_RW0, 1) F(CM_CONE_DR, 1) F(CM_CB_RW_SLOPE, 1) F(CM_CBP_BLEND, 1)   \
    F(CM_CBP_SWELL, 1) F(CM_CBP_SWELL_SPAN, 1)
#define CM_REC_BENT0(F)                                                                    \
    F(CM_CONE_A, 3) F(CM_SLOT_OP, 1) F(CM_CONE_AXIS, 3) F(CM_CONE_INV_LEN2, 1) F(CM_CONE_LEN, 1) \
    F(CM_CONE_R0, 1) F(CM_CONE_INV_SUPPORT2, 1) F(CM_CONE_DR, 1) F(CM_CONE_V0, 1)               \
    F(CM_BENT_SIN_HALF, 1) F(CM_BENT_COS_HALF, 1)
#define CM_REC_BENT1(F) \
    F(CM_BEND_C, 3) F(CM_BEND_ATAN, 1) F(CM_BEND_ER, 3) F(CM_BEND_R, 1) F(CM_BEND_ET, 3) F(CM_BEND_EZ, 3)
#define CM_REC_HALFSPACE(F) F(CM_HALF_P, 3) F(CM_SLOT_OP, 1) F(CM_HALF_N, 3) F(CM_HALF_INV_RHO, 1)
#define CM_REC_SCALE(F) F(CM_SCALE_W, 1) F(CM_SLOT_OP, 1)
#define CM_REC_JOINT(F) F(CM_JOINT_N, 1) F(CM_JOINT_SMOOTH, 1) F(CM_SLOT_OP, 1)
#define CM_REC_EXPR(F) F(CM_EXPR_N, 1) F(CM_EXPR_DEPTH, 1) F(CM_SLOT_OP, 1)
#define CM_REC_PCM(F) \
    F(CM_PCM_M, 1) F(CM_PCM_CONTACTS, 1) F(CM_SLOT_OP, 1) F(CM_PCM_W, 1) F(CM_PCM_K, 1) F(CM_PCM_BULGE_MAX, 1)
#define CM_REC_PCM_TERM(F)                                                                 \
    F(CM_PCM_M, 1) F(CM_PCM_ITEM_SLOTS, 1) F(CM_PCM_BENT, 1) F(CM_SLOT_OP, 1) F(CM_PCM_W, 1) \
    F(CM_PCM_K, 1) F(CM_PCM_BULGE_MAX, 1)

CM_CHECK_RECORD(CM_REC_CONE, cone);
CM_CHECK_RECORD(CM_REC_CB_CONE, cb_cone);
CM_CHECK_RECORD(CM_REC_CB_PAIR0, cb_pair0);
CM_CHECK_RECORD(CM_REC_BENT0, bent0);
CM_CHECK_RECORD(CM_REC_BENT1, bent1);
CM_CHECK_RECORD(CM_REC_HALFSPACE, halfspace);
CM_CHECK_RECORD(CM_REC_SCALE, scale);
CM_CHECK_RECORD(CM_REC_JOINT, joint);
CM_CHECK_RECORD(CM_REC_EXPR, expr);
CM_CHECK_RECORD(CM_REC_PCM, pcm);
CM_CHECK_RECORD(CM_REC_PCM_TERM, pcm_term);
/* every float of a cone and a Hart & Baker slot has its name */
CM_STATIC_ASSERT((0u CM_REC_CONE(CM_FIELD_OR)) == 0xFFFFu, cone_fields_cover_slot);
CM_STATIC_ASSERT((0u CM_REC_CB_CONE(CM_FIELD_OR)) == 0xFFFFu, cb_cone_fields_cover_slot);
CM_STATIC_ASSERT((0u CM_REC_CB_PAIR0(CM_FIELD_OR)) == 0xFFFFu, cb_pair0_fields_cover_slot);
/* the records the kernels step over by these counts */
CM_STATIC_ASSERT(CM_OP_SLOTS_BENT_CONE == 2 && CM_OP_SLOTS_CB_PAIR == 2 && CM_OP_SLOTS_CONE == 1, op_slots);

#endif

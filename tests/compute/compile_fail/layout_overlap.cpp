// Must not compile: a record whose fields overlap (a 3-float field at 12 over one at 13),
// checked by kernels/field.h's layout check.
#include "kernels/field.h"
#define CM_REC_BAD(F) F(CM_CONE_A, 3) F(CM_SLOT_OP, 1) F(CM_CONE_V0, 3) F(CM_CONE_E1, 3)
CM_CHECK_RECORD(CM_REC_BAD, bad);

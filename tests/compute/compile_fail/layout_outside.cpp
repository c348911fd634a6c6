// Must not compile: a record with a field past the slot's 16 floats.
#include "kernels/field.h"
#define CM_REC_BAD(F) F(CM_CONE_A, 3) F(CM_SLOT_OP, 1) F(CM_CONE_E1, 4)
CM_CHECK_RECORD(CM_REC_BAD, bad);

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
}  // namespace cambium::kern
#endif

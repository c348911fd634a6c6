/* Host instantiation of the field math with one double lane, for point queries that
 * should not round the point to float (POST /v1/field, the documentation's
 * measurements). The program's slots stay floats, as on the device. */
#ifndef CAMBIUM_KERNELS_FIELD_HOST_DOUBLE_H
#define CAMBIUM_KERNELS_FIELD_HOST_DOUBLE_H
#include <cmath>
#include <cstddef>
#include "field.h"

namespace cambium::kern_double {
static inline double cm_fmax(double a, double b) { return a > b ? a : b; }
static inline double cm_fmin(double a, double b) { return a < b ? a : b; }
static inline double cm_fabs(double x) { return std::fabs(x); }
static inline double cm_atan2(double y, double x) { return std::atan2(y, x); }
static inline double cm_clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }
static inline double cm_sqrt(double x) { return std::sqrt(x); }
#define CM_V double
#define CM_FN(name) name##_d
#include "field_math.inc"
#undef CM_V
#undef CM_FN
}  // namespace cambium::kern_double
#endif

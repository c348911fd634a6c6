/* Compatibility layer: lets the field math compile both as OpenCL C 1.2 (kernels) and as
 * C++17 (host reference, native benchmark loop). Only the C99 / OpenCL C overlap is used
 * by the math headers; everything that differs is named here. */
#ifndef CAMBIUM_KERNELS_COMPAT_H
#define CAMBIUM_KERNELS_COMPAT_H

#ifdef __OPENCL_VERSION__
#define CM_INLINE inline
#define CM_GLOBAL __global
#define CM_KERNEL __kernel
#define cm_fmax fmax
#define cm_fmin fmin
#define cm_atan2 atan2
#define cm_fabs fabs
#define cm_select(a, b, c) select(a, b, c)
#define cm_clamp clamp
#define cm_sqrt sqrt
#else
#include <cmath>
#include <cstdint>
#define CM_INLINE static inline __attribute__((always_inline)) /* into the host vector loops */
#define CM_GLOBAL
#define CM_KERNEL
typedef uint32_t uint;
static inline float cm_fmax(float a, float b) { return a > b ? a : b; }
static inline float cm_fmin(float a, float b) { return a < b ? a : b; }
static inline float cm_atan2(float y, float x) { return std::atan2(y, x); }
static inline float cm_fabs(float x) { return std::fabs(x); }
template <class T, class C> static inline T cm_select(T a, T b, C c) { return c ? b : a; }
static inline float cm_clamp(float x, float lo, float hi) { return x < lo ? lo : (x > hi ? hi : x); }
static inline float cm_sqrt(float x) { return std::sqrt(x); }
#endif

#endif

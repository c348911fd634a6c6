// Four-lane host instantiation of the field math (kernels/field_math.inc) for server/bark:
// program_field_4 evaluates the program at four points in one pass over a cell's terms,
// as SSE vectors (GCC vector extensions). Every lane does the same IEEE single-precision
// operations in the same order as the one-lane host instantiation (kernels/field_host.h;
// the build uses no FMA contraction and no fast-math), so each lane's value equals
// program_field's at that point bit for bit (tests/bark checks it). Used for the
// forward-difference gradient (the point and its three offsets) and for the four corners
// of a ribbon node.
#pragma once
#include <immintrin.h>

#include <cmath>

#include "kernels/field_host.h"

namespace cambium::bark::lanes4 {

typedef float f4 __attribute__((vector_size(16)));
typedef int i4 __attribute__((vector_size(16)));

struct M4 {
    i4 m;
};

struct V4 {
    f4 v;
    V4() = default;
    V4(float x) : v{x, x, x, x} {}  // NOLINT: implicit, as OpenCL's scalar widening
    V4(float a, float b, float c, float d) : v{a, b, c, d} {}
    explicit V4(f4 x) : v(x) {}
    float operator[](int i) const { return v[i]; }
    V4& operator+=(const V4& o) { v += o.v; return *this; }
    V4& operator-=(const V4& o) { v -= o.v; return *this; }
    V4& operator*=(const V4& o) { v *= o.v; return *this; }
    V4& operator/=(const V4& o) { v /= o.v; return *this; }
};

inline V4 operator+(const V4& a, const V4& b) { return V4(a.v + b.v); }
inline V4 operator-(const V4& a, const V4& b) { return V4(a.v - b.v); }
inline V4 operator*(const V4& a, const V4& b) { return V4(a.v * b.v); }
inline V4 operator/(const V4& a, const V4& b) { return V4(a.v / b.v); }
inline V4 operator-(const V4& a) { return V4(-a.v); }
inline M4 operator<(const V4& a, const V4& b) { return {a.v < b.v}; }
inline M4 operator>(const V4& a, const V4& b) { return {a.v > b.v}; }
inline M4 operator<=(const V4& a, const V4& b) { return {a.v <= b.v}; }
inline M4 operator>=(const V4& a, const V4& b) { return {a.v >= b.v}; }

// compat.h's functions, lane by lane with the same semantics (a > b ? a : b, ...)
inline V4 cm_select(const V4& a, const V4& b, const M4& c) { return V4(c.m ? b.v : a.v); }
inline V4 cm_fmax(const V4& a, const V4& b) { return V4(a.v > b.v ? a.v : b.v); }
inline V4 cm_fmin(const V4& a, const V4& b) { return V4(a.v < b.v ? a.v : b.v); }
inline V4 cm_clamp(const V4& x, float lo, float hi) {
    const f4 l = V4(lo).v, h = V4(hi).v;
    return V4(x.v < l ? l : (x.v > h ? h : x.v));
}
inline V4 cm_sqrt(const V4& x) { return V4(f4(_mm_sqrt_ps(__m128(x.v)))); }
inline V4 cm_fabs(const V4& x) {
    const i4 mask = {0x7fffffff, 0x7fffffff, 0x7fffffff, 0x7fffffff};
    return V4(f4(i4(x.v) & mask));
}
inline V4 cm_atan2(const V4& y, const V4& x) {
    return V4(std::atan2(y[0], x[0]), std::atan2(y[1], x[1]), std::atan2(y[2], x[2]), std::atan2(y[3], x[3]));
}
using ::cm_clamp;
using ::cm_fabs;
using ::cm_fmax;
using ::cm_fmin;
using ::cm_sqrt;

#define CM_V V4
#define CM_FN(name) name##_4
#include "kernels/field_math.inc"
#undef CM_V
#undef CM_FN

}  // namespace cambium::bark::lanes4

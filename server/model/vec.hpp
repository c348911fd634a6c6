// Small double-precision vector helpers shared by the model builders.
#pragma once
#include <array>
#include <cmath>

namespace cambium::model::vec {

using P3 = std::array<double, 3>;
inline P3 sub(const P3& a, const P3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
inline P3 add(const P3& a, const P3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
inline P3 mul(const P3& a, double s) { return {a[0] * s, a[1] * s, a[2] * s}; }
inline double dot(const P3& a, const P3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
inline P3 cross(const P3& a, const P3& b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
inline double norm(const P3& a) { return std::sqrt(dot(a, a)); }
inline P3 unit(const P3& a) { return mul(a, 1.0 / norm(a)); }
inline P3 lerp(const P3& a, const P3& b, double t) {
    return {a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])};
}

}  // namespace cambium::model::vec

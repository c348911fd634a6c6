// Helpers shared by the foliage sources (not part of the layer's interface): small vector
// algebra on std::array<double, 3>, the splitmix64 finaliser every random draw goes
// through, and the number of mesh variants of an effective foliage.
#pragma once
#include <array>
#include <cmath>
#include <cstdint>

#include "species/leaves.hpp"

namespace cambium::foliage::detail {

using V3 = std::array<double, 3>;

inline V3 add(const V3& a, const V3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
inline V3 sub(const V3& a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
inline V3 mul(const V3& a, double s) { return {a[0] * s, a[1] * s, a[2] * s}; }
inline double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
inline V3 cross(const V3& a, const V3& b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
inline double len(const V3& a) { return std::sqrt(dot(a, a)); }
inline V3 normalize(const V3& a) {
    const double l = len(a);
    return l > 0 ? mul(a, 1 / l) : V3{0, 0, 1};
}
// A unit vector perpendicular to the unit vector d.
inline V3 any_perpendicular(const V3& d) {
    const V3 ref = std::fabs(d[0]) < 0.9 ? V3{1, 0, 0} : V3{0, 1, 0};
    return normalize(cross(d, ref));
}

// splitmix64's output function (Steele, Lea and Flood 2014): a bijective 64-bit mix.
inline uint64_t mix64(uint64_t z) {
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

// Mesh variants of a foliage whose leaf override is already applied: 4 broad leaves (or
// as many as the lobe list, at least 2), 3 needles or scale sprays.
inline uint32_t variants_of(const species::Foliage& f) {
    if (species::is_narrow(f.leaf.shape)) return 3;
    return 4;
}

}  // namespace cambium::foliage::detail

// Test helper: an instance placement (encode::Placement) as a 3 x 4 matrix [R S | t] (its
// quaternion normalised), and the product of two, for checking composed placements.
#pragma once
#include <array>
#include <cmath>

#include "encode/scene.hpp"

namespace cambium::test {

using Affine = std::array<std::array<double, 4>, 3>;

inline Affine affine_of(const encode::Placement& p) {
    double n = 0;
    for (float c : p.rotation) n += double(c) * c;
    n = std::sqrt(n);
    const double x = p.rotation[0] / n, y = p.rotation[1] / n, z = p.rotation[2] / n, w = p.rotation[3] / n;
    const double r[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)},
                            {2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)},
                            {2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)}};
    Affine a;
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) a[i][j] = r[i][j] * p.scale[j];
        a[i][3] = p.translation[i];
    }
    return a;
}

inline Affine operator*(const Affine& a, const Affine& b) {
    Affine c;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 4; ++j) {
            c[i][j] = (j == 3 ? a[i][3] : 0.0);
            for (int k = 0; k < 3; ++k) c[i][j] += a[i][k] * b[k][j];
        }
    return c;
}

}  // namespace cambium::test

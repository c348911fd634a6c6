#include "mesh/ridges.hpp"

#include <algorithm>
#include <cmath>

#include "compute/pcm_excess.hpp"

namespace cambium::mesh {

double ridge_factor(double d, double strength) {
    return 1.0 - strength * std::clamp(d / kRidgeReference, 0.0, 1.0);
}

RidgeStats darken_ridges(const compute::Runtime& rt, const model::FieldProgram& prog, double strength, TriMesh& m) {
    RidgeStats st;
    const size_t nv = m.vertex_count();
    st.vertices = nv;
    if (nv == 0 || !(strength > 0)) return st;
    const std::vector<float> d = compute::pcm_excess(rt, prog, m.positions);
    for (size_t v = 0; v < nv; ++v) {
        st.max_excess = std::max(st.max_excess, double(d[v]));
        if (d[v] > 0) ++st.darkened;
    }
    if (st.darkened == 0) return st;
    if (m.colors.size() != 3 * nv) m.colors.assign(3 * nv, 255);
    for (size_t v = 0; v < nv; ++v) {
        if (!(d[v] > 0)) continue;
        const double f = ridge_factor(double(d[v]), strength);
        st.min_factor = std::min(st.min_factor, f);
        for (size_t k = 0; k < 3; ++k)
            m.colors[3 * v + k] = uint8_t(std::lround(double(m.colors[3 * v + k]) * f));
    }
    return st;
}

}  // namespace cambium::mesh

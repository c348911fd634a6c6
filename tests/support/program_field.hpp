// A spec's field program on the host reference of the kernels' math (kernels/field_host.h),
// for the model tests that measure surfaces along rays: the summed field of its terms in
// the kernels' output convention (CM_ISO - F, negative inside), the terms near a point, and
// the distance along a ray to where the surface is first crossed.
#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include <nlohmann/json.hpp>

#include "kernels/field_host.h"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"

namespace cambium::test {

struct ProgramField {
    using V = std::array<double, 3>;
    model::FieldProgram prog;
    std::vector<uint32_t> all;  // every term's slot

    ProgramField() = default;
    explicit ProgramField(const nlohmann::json& doc) {
        const auto s = spec::parse(doc);
        prog = model::build(Skeleton::from_spec(s), s.model);
        for (const auto& b : prog.bounds) all.push_back(b.slot);
    }
    // The sum of the listed terms at p.
    double at(const V& p, const std::vector<uint32_t>& list) const {
        return kern::program_field(float(p[0]), float(p[1]), float(p[2]), prog.prims.data(), list.data(), 0,
                                   uint32_t(list.size()), prog.combine, 0.0f);
    }
    double operator()(const V& p) const { return at(p, all); }
    double operator()(double x, double y, double z) const { return at({x, y, z}, all); }
    // The slots of the terms whose boxes reach the ball of radius r around c.
    std::vector<uint32_t> near(const V& c, double r) const {
        std::vector<uint32_t> out;
        for (size_t i = 0; i < prog.size(); ++i) {
            model::Point lo, hi;
            model::term_box(prog, i, 0.0, lo, hi);
            bool in = true;
            for (size_t k = 0; k < 3; ++k) in = in && c[k] + r >= lo[k] && c[k] - r <= hi[k];
            if (in) out.push_back(prog.bounds[i].slot);
        }
        return out;
    }
    // Distance from o (inside) along unit d to the first crossing of the listed terms'
    // surface, marched by `step` up to `max`, then bisected; `max` when the ray does not
    // leave the wood.
    double hit(const V& o, const V& d, double max, double step, const std::vector<uint32_t>& list) const {
        auto along = [&](double t) { return V{o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]}; };
        double lo = 0, hi = -1;
        for (double t = step; t <= max; t += step) {
            if (at(along(t), list) > 0) {
                hi = t;
                break;
            }
            lo = t;
        }
        if (hi < 0) return max;
        for (int i = 0; i < 40; ++i) {
            const double m = 0.5 * (lo + hi);
            (at(along(m), list) > 0 ? hi : lo) = m;
        }
        return 0.5 * (lo + hi);
    }
    // The same over every term, in steps of max / 5000.
    double hit(const V& o, const V& d, double max) const { return hit(o, d, max, 2e-4 * max, all); }
};

}  // namespace cambium::test

// Field model: calibration, bulge reduction, parameters.
#include <gtest/gtest.h>

#include <cmath>

#include "kernels/field_host.h"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"

using namespace cambium;

namespace {
nlohmann::json chain(bool bulge, double factor = 1.75) {
    return {{"skeleton",
             {{"internodes",
               {{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, 2}}, {"base_radius", 0.3}, {"tip_radius", 0.2}},
                {{"id", 1}, {"parent", 0}, {"start", {0, 0, 2}}, {"end", {0, 0, 4}}, {"base_radius", 0.2}, {"tip_radius", 0.1}},
                {{"id", 2}, {"parent", 1}, {"start", {0, 0, 4}}, {"end", {0, 0.5, 5}}, {"base_radius", 0.1}, {"tip_radius", 0.05}},
                {{"id", 3}, {"parent", 1}, {"start", {0, 0, 4}}, {"end", {0, -0.5, 5}}, {"base_radius", 0.1}, {"tip_radius", 0.05}}}}}},
            {"model", {{"type", "blobtree"}, {"bulge_reduction", bulge}, {"bulge_factor", factor}}}};
}
float field_at(const model::FieldProgram& p, float x, float y, float z) {
    std::vector<uint32_t> all(p.size());
    for (uint32_t i = 0; i < all.size(); ++i) all[i] = p.bounds[i].slot;
    return (CM_ISO - kern::program_field(x, y, z, p.prims.data(), all.data(), 0, uint32_t(all.size()), CM_COMBINE_SUM, 0.0f));
}
}  // namespace

TEST(Model, WyvillSupportPutsTheIsoSurfaceAtTheOffset) {
    for (double o : {0.01, 0.1, 1.0, 7.5}) {
        const double R = model::wyvill_support_for_offset(o);
        EXPECT_NEAR(model::wyvill(o, R), CM_ISO, 1e-12);
        EXPECT_EQ(model::wyvill(R, R), 0.0);
        EXPECT_EQ(model::wyvill(0, R), 1.0);
    }
}

TEST(Model, LoneInternodeSurfaceIsAtItsNominalRadius) {
    auto s = spec::parse(chain(false));
    auto sk = Skeleton::from_spec(s);
    auto p = model::build_blobtree(sk, s.model);
    ASSERT_EQ(p.size(), 4u);
    // Only primitive 0 matters at z = 0.5 (the others are beyond their supports).
    model::FieldProgram one;
    one.prims.assign(p.prims.begin(), p.prims.begin() + CM_PRIM_STRIDE);
    one.bounds.assign(p.bounds.begin(), p.bounds.begin() + 1);
    for (double z : {0.25, 0.5, 1.0, 1.5}) {
        const double r = 0.3 + (0.2 - 0.3) * z / 2;  // nominal radius along the axis
        // the distance is measured radially from the skeletal cone at the same axial
        // parameter, so the surface radius is exactly the nominal one
        const double rr = r;
        EXPECT_NEAR(field_at(one, float(rr), 0, float(z)), CM_ISO, 2e-4) << "z " << z;
        EXPECT_GT(field_at(one, float(rr * 0.95), 0, float(z)), CM_ISO);
        EXPECT_LT(field_at(one, float(rr * 1.05), 0, float(z)), CM_ISO);
    }
}

TEST(Model, BulgeReductionShortensBasalInternodesAtTips) {
    auto s = spec::parse(chain(true));
    auto sk = Skeleton::from_spec(s);
    auto p = model::build_blobtree(sk, s.model);
    // internode 0 continues into exactly one branch (1): shortened by 1.75 * r_Bt = 0.175
    EXPECT_NEAR(p.bounds[0].b[2], 2.0 - 1.75 * 0.1, 1e-6);  // stored as the float program
    // internode 1 carries two branches: eq 3 with the larger tip radius (seed 001 3.2)
    EXPECT_NEAR(p.bounds[1].b[2], 4.0 - 1.75 * 0.05, 1e-6);
    // radius profile kept: the new tip's nominal radius is the interpolated one
    const float* P0 = p.prims.data();
    const double rt_new = 0.3 + (0.2 - 0.3) * (2.0 - 0.175) / 2.0;
    EXPECT_NEAR(double(P0[9]) + double(P0[11]), 0.0, 1e-6);  // cone radius 0 at the tip...
    EXPECT_NEAR(model::wyvill_support_for_offset(rt_new), 1.0 / std::sqrt(double(P0[10])), 1e-5);  // ...offset r_t'
    auto s2 = spec::parse(chain(false));
    auto p2 = model::build_blobtree(Skeleton::from_spec(s2), s2.model);
    EXPECT_NEAR(p2.bounds[0].b[2], 2.0, 1e-6);
    EXPECT_NE(p.description, p2.description);
}

TEST(Model, BulgeReductionReducesTheBulge) {
    // At the joint of a straight continuation the summed field bulges; shortening A
    // brings the surface radius there back toward the nominal one.
    auto radius_at_joint = [](bool bulge) {
        auto s = spec::parse(chain(bulge));
        auto p = model::build_blobtree(Skeleton::from_spec(s), s.model);
        double lo = 0, hi = 1;
        for (int i = 0; i < 60; ++i) {
            const double m = 0.5 * (lo + hi);
            (field_at(p, float(m), 0, 2.0f) > CM_ISO ? lo : hi) = m;
        }
        return lo;
    };
    const double with = radius_at_joint(true), without = radius_at_joint(false);
    std::printf("radius at the joint (nominal 0.2): %.4f with bulge reduction, %.4f without\n", with, without);
    EXPECT_LT(std::fabs(with - 0.2), std::fabs(without - 0.2));
    EXPECT_GT(without, 0.22);
}

// Field model: calibration, bulge reduction, parameters.
#include <gtest/gtest.h>

#include <cmath>

#include "kernels/field_host.h"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"

using namespace cambium;

namespace {
nlohmann::json chain(bool bulge, double factor = 1.75, double joint_union = 0) {
    return {{"skeleton",
             {{"internodes",
               {{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, 2}}, {"base_radius", 0.3}, {"tip_radius", 0.2}},
                {{"id", 1}, {"parent", 0}, {"start", {0, 0, 2}}, {"end", {0, 0, 4}}, {"base_radius", 0.2}, {"tip_radius", 0.1}},
                {{"id", 2}, {"parent", 1}, {"start", {0, 0, 4}}, {"end", {0, 0.5, 5}}, {"base_radius", 0.1}, {"tip_radius", 0.05}},
                {{"id", 3}, {"parent", 1}, {"start", {0, 0, 4}}, {"end", {0, -0.5, 5}}, {"base_radius", 0.1}, {"tip_radius", 0.05}}}}}},
            {"model", {{"type", "blobtree"}, {"bulge_reduction", bulge}, {"bulge_factor", factor}, {"joint_union", joint_union}}}};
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

// With joint_union > 0 (asked for; 0 is the default) no internode is shortened; each joint gets a JOINT
// term of its members' cones and the joint weight, boxed to the weight's ball.
TEST(Model, JointCompensationKeepsLengthsAndAddsOneTermPerJoint) {
    auto s = spec::parse(chain(true, 1.75, 2));
    auto p = model::build_blobtree(Skeleton::from_spec(s), s.model);
    EXPECT_NEAR(p.bounds[0].b[2], 2.0, 1e-6);
    EXPECT_NEAR(p.bounds[1].b[2], 4.0, 1e-6);
    size_t joints = 0;
    for (const auto& b : p.bounds) {
        if (b.opcode != CM_OP_EXPR) continue;
        const float* H = p.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
        const int n = int(H[CM_EXPR_N]);
        const float* last = H + size_t(n) * CM_PRIM_STRIDE;
        ASSERT_EQ(int(last[CM_SLOT_OP]), CM_OP_JOINT);
        ++joints;
        // joint at z = 2 (internodes 0, 1; r_P 0.2) and z = 4 (1, 2, 3; r_P 0.1): the box is
        // the weight's ball, which is 2 * 2 r_P wide at least
        const double z = b.internode == 0 ? 2.0 : 4.0, rP = b.internode == 0 ? 0.2 : 0.1;
        EXPECT_EQ(int(last[CM_JOINT_N]), b.internode == 0 ? 2 : 3);
        EXPECT_LE(b.box_lo[2], z - 4 * rP + 1e-9);
        EXPECT_GE(b.box_hi[2], z + 4 * rP - 1e-9);
        EXPECT_LT(b.box_hi[2] - b.box_lo[2], 4.0);  // not the members' whole boxes
    }
    EXPECT_EQ(joints, 2u);
    // at the straight joint the surface is on the nominal radius 0.2 but for the rounding
    // of the union's maximum (where A and its continuation coincide, at most 0.01 above
    // their field: 0.2018 measured)
    double lo = 0, hi = 1;
    for (int i = 0; i < 60; ++i) {
        const double m = 0.5 * (lo + hi);
        (field_at(p, float(m), 0, 2.0f) > CM_ISO ? lo : hi) = m;
    }
    std::printf("radius at the compensated joint (nominal 0.2): %.4f\n", lo);
    EXPECT_GE(lo, 0.2 - 1e-4);
    EXPECT_LT(lo, 0.2 * 1.015);
    auto s0 = spec::parse(chain(true, 1.75, 0));
    EXPECT_NE(model::build_blobtree(Skeleton::from_spec(s0), s0.model).description, p.description);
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

namespace {
// A one-term program: a plain cone along z from the origin, radius 0.1, support 0.2.
model::FieldProgram one_cone() {
    model::FieldProgram prog;
    float s[CM_PRIM_STRIDE] = {};
    s[CM_SLOT_OP] = float(CM_OP_CONE);
    s[CM_CONE_AXIS + 2] = 1.0f;
    s[CM_CONE_INV_LEN2] = 1.0f;
    s[CM_CONE_LEN] = 1.0f;
    s[CM_CONE_R0] = 0.1f;
    s[CM_CONE_INV_SUPPORT2] = 25.0f;
    s[CM_CONE_E1] = 1.0f;
    prog.prims.assign(s, s + CM_PRIM_STRIDE);
    model::PrimBounds b;
    b.opcode = CM_OP_CONE;
    b.b = {0, 0, 1};
    b.support = 0.2;
    b.support_radius = 0.3;
    prog.bounds.push_back(b);
    return prog;
}
float term_at(const model::FieldProgram& prog, float x, float y, float z) {
    return kern::term_field(x, y, z, prog.prims.data() + size_t(prog.bounds[0].slot) * CM_PRIM_STRIDE);
}
}  // namespace

TEST(FieldProgram, CheckAcceptsWhatTheBuildersMake) {
    const auto prog = one_cone();
    EXPECT_NO_THROW(model::check_program(prog));
    EXPECT_GT(term_at(prog, 0.05f, 0, 0.5f), 0.0f);
}

// An opcode the evaluators do not know is refused by the host's check and by every host
// evaluator, and the kernels' math gives CM_BAD_OPCODE_VALUE (NaN) for it: never the
// field of some other term (an unknown term opcode used to evaluate as a lone cone).
TEST(FieldProgram, UnknownTermOpcodeIsDetected) {
    for (float bad : {0.0f, 15.0f, 99.0f, float(CM_OP_SUM), float(CM_OP_HALFSPACE)}) {
        SCOPED_TRACE("opcode " + std::to_string(bad));
        auto prog = one_cone();
        prog.prims[CM_SLOT_OP] = bad;
        prog.bounds[0].opcode = int(bad);
        EXPECT_THROW(model::check_program(prog), std::logic_error);
        model::Point lo, hi;
        EXPECT_THROW(model::term_box(prog, 0, 0.0, lo, hi), std::logic_error);
        EXPECT_THROW(model::term_bounds(prog, 0, {0, 0, 0.5}, 0.01), std::logic_error);
        EXPECT_TRUE(std::isnan(term_at(prog, 0.05f, 0, 0.5f)));
        const uint32_t all[1] = {0};
        EXPECT_TRUE(std::isnan(kern::program_field(0.05f, 0, 0.5f, prog.prims.data(), all, 0, 1, CM_COMBINE_SUM, 0.0f)));
        float wc = 0, ws = 0, wv = 0, w = 0;
        kern::term_uv_acc(0.05f, 0, 0.5f, prog.prims.data(), &wc, &ws, &wv, &w);
        EXPECT_TRUE(std::isnan(w) && std::isnan(wv) && std::isnan(wc) && std::isnan(ws));
        // and the recorded opcode must be the slot's
        auto mismatch = one_cone();
        mismatch.bounds[0].opcode = int(bad);
        EXPECT_THROW(model::check_program(mismatch), std::logic_error);
    }
}

TEST(FieldProgram, UnknownInstructionAndItemOpcodesAreDetected) {
    const auto cone = one_cone();
    auto expr = [&](float op2) {  // EXPR [cone, op2]
        model::FieldProgram prog;
        float h[CM_PRIM_STRIDE] = {};
        h[CM_SLOT_OP] = float(CM_OP_EXPR);
        h[CM_EXPR_N] = 2;
        h[CM_EXPR_DEPTH] = 1;
        float i2[CM_PRIM_STRIDE] = {};
        i2[CM_SLOT_OP] = op2;
        i2[CM_SCALE_W] = 0.5f;
        prog.prims.insert(prog.prims.end(), h, h + CM_PRIM_STRIDE);
        prog.prims.insert(prog.prims.end(), cone.prims.begin(), cone.prims.end());
        prog.prims.insert(prog.prims.end(), i2, i2 + CM_PRIM_STRIDE);
        model::PrimBounds b;
        b.opcode = CM_OP_EXPR;
        b.instructions = 2;
        b.box_lo = {-1, -1, -1};
        b.box_hi = {1, 1, 2};
        prog.bounds.push_back(b);
        return prog;
    };
    const auto good = expr(float(CM_OP_SCALE));
    EXPECT_NO_THROW(model::check_program(good));
    EXPECT_FLOAT_EQ(term_at(good, 0.05f, 0, 0.5f), 0.5f * term_at(cone, 0.05f, 0, 0.5f));
    for (float bad : {0.0f, 42.0f, float(CM_OP_EXPR), float(CM_OP_PCM2), float(CM_OP_CB_PAIR)}) {
        SCOPED_TRACE("instruction opcode " + std::to_string(bad));
        const auto prog = expr(bad);
        EXPECT_THROW(model::check_program(prog), std::logic_error);
        EXPECT_THROW(model::term_bounds(prog, 0, {0, 0, 0.5}, 0.01), std::logic_error);
        EXPECT_TRUE(std::isnan(term_at(prog, 0.05f, 0, 0.5f)));
    }
    // A PCM2 term whose second item is not a cone.
    auto pcm2 = [&](float item_op) {
        model::FieldProgram prog;
        float h[CM_PRIM_STRIDE] = {};
        h[CM_SLOT_OP] = float(CM_OP_PCM2);
        h[CM_PCM_M] = 2;
        h[CM_PCM_ITEM_SLOTS] = 2;
        h[CM_PCM_W] = 0.2f;
        h[CM_PCM_K] = 1.0f;
        prog.prims.insert(prog.prims.end(), h, h + CM_PRIM_STRIDE);
        prog.prims.insert(prog.prims.end(), cone.prims.begin(), cone.prims.end());
        prog.prims.insert(prog.prims.end(), cone.prims.begin(), cone.prims.end());
        prog.prims[2 * CM_PRIM_STRIDE + CM_SLOT_OP] = item_op;
        prog.prims[2 * CM_PRIM_STRIDE + CM_CONE_A] = 0.05f;
        model::PrimBounds b;
        b.opcode = CM_OP_PCM2;
        b.instructions = 2;
        b.box_lo = {-1, -1, -1};
        b.box_hi = {1, 1, 2};
        prog.bounds.push_back(b);
        return prog;
    };
    EXPECT_NO_THROW(model::check_program(pcm2(float(CM_OP_CONE))));
    EXPECT_FALSE(std::isnan(term_at(pcm2(float(CM_OP_CONE)), 0.05f, 0, 0.5f)));
    for (float bad : {0.0f, 77.0f, float(CM_OP_HALFSPACE)}) {
        SCOPED_TRACE("item opcode " + std::to_string(bad));
        const auto prog = pcm2(bad);
        EXPECT_THROW(model::check_program(prog), std::logic_error);
        EXPECT_TRUE(std::isnan(kern::cone_item(0.05f, 0, 0.5f, prog.prims.data() + 2 * CM_PRIM_STRIDE)));
    }
}

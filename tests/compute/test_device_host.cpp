// Device-vs-host: the OpenCL kernels against the C++ instantiation of the same math.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <set>
#include <unistd.h>

#include "compute/launch.hpp"
#include "compute/pcm_excess.hpp"
#include "compute/sparse_field.hpp"
#include "kernels/kernels.hpp"
#include "kernels/field_host.h"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "support/random_tree.hpp"

using namespace cambium;

namespace {

std::shared_ptr<compute::Runtime> runtime() {
    static auto rt = compute::Runtime::create();
    return rt;
}

struct Built {
    spec::TreeSpec spec;
    Skeleton sk;
    model::FieldProgram prog;
};

// Every model and opcode the kernels know: the blobtree's summed cones, and the cone
// blend with each radius blend, swelling on and off, and reaction wood both ways.
const std::vector<nlohmann::json>& models() {
    static const std::vector<nlohmann::json> m = {
        {{"type", "blobtree"}},
        {{"type", "cone-blend"}, {"radius_blend", "linear"}, {"division", "gymnosperm"}, {"reaction_wood", "auto"}},
        {{"type", "cone-blend"}, {"radius_blend", "spatial"}, {"swelling", false}, {"reaction_wood", 0.02}},
        // The full BlobTree: PCM ridges and collars, bends, and (organs below) saw cuts
        // and scars: every EXPR instruction.
        {{"type", "blobtree"}, {"junction", "ridge"}, {"bend", 25}},
        // Strong bends: their slots take the angle by the full fast_atan2 (field.h
        // BENT_CONE slot 1 [3] = 1), gentle ones by mid_atan.
        {{"type", "blobtree"}, {"bend", 45}, {"joint_union", 2}},  // JOINT terms: asked for (not the default)
    };
    return m;
}

// Pruned and scarred internodes on a random tree (for the BlobTree model).
void add_organs(nlohmann::json& doc) {
    auto& in = doc["skeleton"]["internodes"];
    for (size_t i = 1; i < in.size(); ++i) {
        if (i % 9 == 4) in[i]["pruned"] = {{"at", 0.6}, {"influence", 0.01}};
        else if (i % 9 == 7) in[i]["scar"] = {{"depth", 0.7}};
        else if (i % 9 == 2) in[i]["junction"] = "smooth";
    }
}

Built build(uint64_t seed, int n, double voxel, double twig = 0.03, const nlohmann::json& model = models()[0]) {
    test::RandomTreeOptions o;
    o.twig_radius = twig;
    o.internodes = n;
    o.voxel = voxel;
    auto doc = test::random_tree(seed, o);
    doc["model"] = model;
    if (model.value("junction", "") == "ridge") add_organs(doc);
    auto s = spec::parse(doc);
    auto sk = Skeleton::from_spec(s);
    auto prog = model::build(sk, s.model);
    return {s, sk, prog};
}

// The kernel output (negative inside) over every term of the program, on the host.
float output_all(const model::FieldProgram& prog, const std::vector<uint32_t>& all, float band, float x, float y,
                 float z) {
    return kern::program_field(x, y, z, prog.prims.data(), all.data(), 0, uint32_t(all.size()), prog.combine, band);
}
std::vector<uint32_t> all_slots(const model::FieldProgram& prog) {
    std::vector<uint32_t> all(prog.size());
    for (uint32_t i = 0; i < all.size(); ++i) all[i] = prog.bounds[i].slot;
    return all;
}

// Absolute tolerance on F (values in [0, n]): float rounding and FMA contraction differ
// between PoCL's vector code and the host compiler; the field is O(1) and smooth.
constexpr float kTol = 2e-5f;

}  // namespace

TEST(DeviceHost, BrickKernelMatchesHostOnEveryVoxel) {
    for (size_t mi = 0; mi < models().size(); ++mi)
    for (uint64_t seed : {11u, 12u, 13u}) {
        SCOPED_TRACE("seed " + std::to_string(seed) + " model " + models()[mi].dump());
        auto b = build(seed, 30, 0.02, 0.03, models()[mi]);
        auto rt = runtime();
        auto f = compute::evaluate(*rt, b.prog, b.spec.mesh.voxel_size);
        ASSERT_GT(f.eval_origins.size(), 200u);  // >= 100k voxels compared over the seeds
        std::vector<float> host(512);
        double worst = 0;
        size_t compared = 0;
        for (size_t i = 0; i < f.eval_origins.size(); ++i) {
            compute::evaluate_brick_host(b.prog, f, i, host.data());
            for (int v = 0; v < 512; ++v) {
                const double d = std::fabs(double(host[v]) - double(f.values.data()[i * 512 + v]));
                worst = std::max(worst, d);
                ++compared;
                if (d > kTol) {
                    ADD_FAILURE() << "brick " << i << " voxel " << v << " host " << host[v] << " device "
                                  << f.values.data()[i * 512 + v];
                    return;
                }
            }
        }
        EXPECT_GE(compared, 100000u);
        std::printf("seed %llu model %zu: %zu voxels, max |device - host| = %.3g\n", (unsigned long long)seed, mi, compared,
                    worst);
    }
}

// Worst |device - host| over every voxel of every evaluated brick of a program.
double device_host_worst(const model::FieldProgram& prog, double voxel, size_t& compared) {
    auto f = compute::evaluate(*runtime(), prog, voxel);
    std::vector<float> host(512);
    double worst = 0;
    compared = 0;
    for (size_t i = 0; i < f.eval_origins.size(); ++i) {
        compute::evaluate_brick_host(prog, f, i, host.data());
        for (int v = 0; v < 512; ++v, ++compared)
            worst = std::max(worst, std::fabs(double(host[v]) - double(f.values.data()[i * 512 + v])));
    }
    return worst;
}

// Operators no builder emits yet (MAX, DIFF) and the lone cone-blend cone (CB_CONE),
// in hand-written programs: the kernels and the host agree on them too.
TEST(DeviceHost, HandWrittenExpressionsMatchHost) {
    const nlohmann::json two = {
        {"skeleton",
         {{"internodes",
           {{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, 1}}, {"base_radius", 0.2}, {"tip_radius", 0.15}},
            {{"id", 1}, {"parent", 0}, {"start", {0, 0, 0.5}}, {"end", {0.6, 0, 0.9}}, {"base_radius", 0.12}, {"tip_radius", 0.08}}}}}},
        {"model", {{"type", "blobtree"}, {"bulge_reduction", false}}}};
    const auto s = spec::parse(two);
    const auto cones = model::build(Skeleton::from_spec(s), s.model);
    ASSERT_EQ(cones.size(), 2u);
    for (int op : {CM_OP_MAX, CM_OP_DIFF, CM_OP_MIN, CM_OP_SUM, CM_OP_PCM}) {
        SCOPED_TRACE("opcode " + std::to_string(op));
        model::FieldProgram prog;
        prog.combine = CM_COMBINE_SUM;
        float h[CM_PRIM_STRIDE] = {};
        h[3] = float(CM_OP_EXPR);
        h[0] = op == CM_OP_PCM ? 4 : 3;
        prog.prims.insert(prog.prims.end(), h, h + CM_PRIM_STRIDE);
        prog.prims.insert(prog.prims.end(), cones.prims.begin(), cones.prims.begin() + 2 * CM_PRIM_STRIDE);
        float o[CM_PRIM_STRIDE] = {};
        o[3] = float(op);
        if (op == CM_OP_PCM) {
            // PCM of two members and a contact (the first cone again): the general PCM
            // instruction, m + n = 3
            prog.prims.insert(prog.prims.end(), cones.prims.begin(), cones.prims.begin() + CM_PRIM_STRIDE);
            o[0] = 2;
            o[1] = 1;
            o[4] = 0.5f;
            o[5] = 10;
            o[6] = float(model::pcm_bulge_max(0.5, 10));
        }
        prog.prims.insert(prog.prims.end(), o, o + CM_PRIM_STRIDE);
        model::PrimBounds b;
        b.slot = 0;
        b.opcode = CM_OP_EXPR;
        b.instructions = op == CM_OP_PCM ? 4 : 3;
        b.box_lo = {-1, -1, -1};
        b.box_hi = {1.5, 1, 2};
        prog.bounds.push_back(b);
        size_t n = 0;
        const double worst = device_host_worst(prog, 0.01, n);
        std::printf("opcode %d: %zu voxels, max |device - host| = %.3g\n", op, n, worst);
        EXPECT_GT(n, 20000u);  // MIN: only the two cones' intersection
        EXPECT_LT(worst, kTol);
    }
    nlohmann::json lone = two;
    lone["skeleton"]["internodes"].erase(1);
    lone["model"] = {{"type", "cone-blend"}};
    const auto sl = spec::parse(lone);
    const auto cb = model::build(Skeleton::from_spec(sl), sl.model);
    ASSERT_EQ(cb.bounds[0].opcode, CM_OP_CB_CONE);
    size_t n = 0;
    const double worst = device_host_worst(cb, 0.01, n);
    std::printf("CB_CONE: %zu voxels, max |device - host| = %.3g\n", n, worst);
    EXPECT_GT(n, 50000u);
    EXPECT_LT(worst, kTol);
}

// Opcodes present in a program, instructions of EXPR terms included.
std::set<int> opcodes_in(const model::FieldProgram& prog) {
    std::set<int> ops;
    for (const auto& b : prog.bounds) {
        const float* P = prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
        ops.insert(int(P[3]));
        if (b.opcode != CM_OP_EXPR && b.opcode != CM_OP_PCM2 && b.opcode != CM_OP_PCMN) continue;
        for (uint32_t k = 1; k <= b.instructions; ++k) ops.insert(int(P[k * CM_PRIM_STRIDE + 3]));
    }
    ops.erase(0);  // continuation slots
    return ops;
}

TEST(DeviceHost, TheComparedProgramsUseEveryOpcode) {
    std::set<int> all;
    size_t bent_kinds[2] = {0, 0};  // BENT_CONE slots by mid_atan, by fast_atan2 (field.h)
    for (size_t mi = 0; mi < models().size(); ++mi)
        for (uint64_t seed : {11u, 12u, 13u}) {
            const auto prog = build(seed, 30, 0.02, 0.03, models()[mi]).prog;
            const auto ops = opcodes_in(prog);
            all.insert(ops.begin(), ops.end());
            for (size_t s = 0; s + 1 < prog.prims.size() / CM_PRIM_STRIDE; ++s)
                if (int(prog.prims[s * CM_PRIM_STRIDE + 3]) == CM_OP_BENT_CONE)
                    ++bent_kinds[prog.prims[(s + 1) * CM_PRIM_STRIDE + 3] == 0.0f ? 0 : 1];
        }
    std::printf("BENT_CONE slots compared: %zu by mid_atan, %zu by fast_atan2\n", bent_kinds[0], bent_kinds[1]);
    EXPECT_GT(bent_kinds[0], 0u);
    EXPECT_GT(bent_kinds[1], 0u);
    std::set<int> expected;
#define CM_EXPECT_OP(name, num, slots) expected.insert(num);
    CM_OPCODES(CM_EXPECT_OP)
#undef CM_EXPECT_OP
    // Not made from random trees: MAX and DIFF (no builder emits them yet), CB_CONE
    // (single-internode trees) and the EXPR PCM instruction (the builder's PCM groups are
    // PCM2 and PCMN terms); HandWrittenExpressionsMatchHost covers those.
    expected.erase(CM_OP_MAX);
    expected.erase(CM_OP_DIFF);
    expected.erase(CM_OP_CB_CONE);
    expected.erase(CM_OP_PCM);
    for (int op : expected) EXPECT_TRUE(all.count(op)) << "opcode " << op << " is never compared";
}

TEST(DeviceHost, GradientKernelMatchesHostAtRandomPoints) {
    for (size_t mi = 0; mi < models().size(); ++mi) {
    const uint64_t seed = 21;
    SCOPED_TRACE("seed " + std::to_string(seed) + " model " + models()[mi].dump());
    auto b = build(seed, 30, 0.02, 0.03, models()[mi]);
    auto rt = runtime();
    auto f = compute::evaluate(*rt, b.prog, b.spec.mesh.voxel_size);
    ASSERT_FALSE(f.eval_origins.empty());
    std::mt19937_64 rng(seed);
    std::uniform_int_distribution<size_t> pick(0, f.eval_origins.size() - 1);
    std::uniform_real_distribution<double> U(0, 8);
    const size_t n = 120000;
    const double h = f.voxel;
    std::vector<float> pts(3 * n);
    std::vector<size_t> brick(n);
    for (size_t i = 0; i < n; ++i) {
        brick[i] = pick(rng);
        for (int k = 0; k < 3; ++k) pts[3 * i + k] = float((f.eval_origins[brick[i]][k] + U(rng) - 0.5) * h);
    }
    const double eps = 0.25 * h;
    auto g = compute::gradients(*rt, b.prog, f, pts, eps);
    ASSERT_EQ(g.size(), pts.size());
    // Host: the same central differences over ALL primitives (not a brick list), which
    // also checks that the per-brick lists miss no primitive that matters.
    const std::vector<uint32_t> all = all_slots(b.prog);
    double worst = 0;
    for (size_t i = 0; i < n; ++i) {
        const float e = float(eps);
        auto F = [&](float x, float y, float z) { return output_all(b.prog, all, f.band, x, y, z); };
        const float x = pts[3 * i], y = pts[3 * i + 1], z = pts[3 * i + 2];
        const float hx = (F(x + e, y, z) - F(x - e, y, z)) * (0.5f / e);
        const float hy = (F(x, y + e, z) - F(x, y - e, z)) * (0.5f / e);
        const float hz = (F(x, y, z + e) - F(x, y, z - e)) * (0.5f / e);
        // Differences of O(1) values over eps: tolerance scales with 1/eps.
        const double tol = 4e-5 / eps;
        const double d = std::max({std::fabs(hx - g[3 * i]), std::fabs(hy - g[3 * i + 1]), std::fabs(hz - g[3 * i + 2])});
        worst = std::max(worst, d);
        if (d > tol) {
            ADD_FAILURE() << "point " << i << " host (" << hx << "," << hy << "," << hz << ") device (" << g[3 * i] << ","
                          << g[3 * i + 1] << "," << g[3 * i + 2] << ")";
            return;
        }
    }
    std::printf("model %zu: %zu points, max |device - host| gradient component = %.3g\n", mi, n, worst);
    }
}

TEST(SparseField, SkippedBricksAreOnTheRightSide) {
    // Inside bricks must be inside and skipped bricks outside at every voxel of the brick
    // grown by one voxel: checked on the host against all terms, for every model.
    for (size_t mi = 0; mi < models().size(); ++mi) {
    const uint64_t seed = 31;
    SCOPED_TRACE("seed " + std::to_string(seed) + " model " + models()[mi].dump());
    auto b = build(seed, 25, 0.02, 0.12, models()[mi]);
    auto rt = runtime();
    auto f = compute::evaluate(*rt, b.prog, b.spec.mesh.voxel_size);
    ASSERT_GT(f.stats.inside_bricks, 0u);
    ASSERT_GT(f.stats.outside_bricks, 0u);
    const std::vector<uint32_t> all = all_slots(b.prog);
    const float h = float(f.voxel);
    // The kernel output: negative inside for every model.
    auto F = [&](int x, int y, int z) { return output_all(b.prog, all, f.band, x * h, y * h, z * h); };
    for (const auto& o : f.inside_origins)
        for (int x = -1; x <= 8; ++x)
            for (int y = -1; y <= 8; ++y)
                for (int z = -1; z <= 8; ++z)
                    ASSERT_LE(F(o[0] + x, o[1] + y, o[2] + z), 0.0f) << "inside brick " << o[0] << "," << o[1] << "," << o[2];
    // Bricks that are not candidates and not evaluated: sample a shell around evaluated ones.
    std::set<uint64_t> known(f.eval_keys.begin(), f.eval_keys.end());
    for (const auto& o : f.inside_origins) known.insert(compute::brick_key(o[0] / 8, o[1] / 8, o[2] / 8));
    size_t checked = 0;
    for (size_t i = 0; i < f.eval_origins.size(); i += 7) {
        const auto& o = f.eval_origins[i];
        for (int dx = -1; dx <= 1; ++dx)
            for (int dy = -1; dy <= 1; ++dy)
                for (int dz = -1; dz <= 1; ++dz) {
                    const int bx = o[0] / 8 + dx, by = o[1] / 8 + dy, bz = o[2] / 8 + dz;
                    if (known.count(compute::brick_key(bx, by, bz))) continue;
                    for (int v = 0; v < 512; v += 3) {
                        ASSERT_GT(F(bx * 8 + (v >> 6), by * 8 + ((v >> 3) & 7), bz * 8 + (v & 7)), 0.0f);
                        ++checked;
                    }
                }
    }
    EXPECT_GT(checked, 1000u);
    }
}

TEST(SparseField, CostFollowsSurfaceNotVolume) {
    // Halving the voxel multiplies evaluated bricks by about 4 (area), not 8 (volume).
    for (size_t mi = 0; mi < models().size(); ++mi) {
    SCOPED_TRACE("model " + models()[mi].dump());
    auto b = build(41, 20, 0.04, 0.03, models()[mi]);
    auto rt = runtime();
    auto f1 = compute::evaluate(*rt, b.prog, 0.04);
    auto f2 = compute::evaluate(*rt, b.prog, 0.02);
    const double ratio = double(f2.stats.evaluated_bricks) / double(f1.stats.evaluated_bricks);
    std::printf("evaluated bricks %zu -> %zu (x%.2f)\n", f1.stats.evaluated_bricks, f2.stats.evaluated_bricks, ratio);
    EXPECT_LT(ratio, 5.5);
    // Below 4 on these small trees: at the coarse voxel the bounds' slack (most of all the
    // stretch of strong bends, 2.48 at 45 degrees) lists relatively more bricks.
    EXPECT_GT(ratio, 2.2);
    }
}

TEST(Runtime, BadSelectorNamesTheDevices) {
    compute::Selector s;
    s.device = "no-such-device-xyz";
    try {
        compute::Runtime::create(s);
        FAIL() << "expected an error";
    } catch (const std::runtime_error& e) {
        EXPECT_NE(std::string(e.what()).find("no-such-device-xyz"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find("available"), std::string::npos) << e.what();
    }
}

TEST(Runtime, KernelCacheDirectoryIsConfigured) {
    auto rt = runtime();
    const char* d = std::getenv("POCL_CACHE_DIR");
    ASSERT_NE(d, nullptr);
    EXPECT_EQ(::access(d, W_OK), 0) << d;
    EXPECT_EQ(rt->kernel_hash().size(), 64u);
}

// Step culling (kernels/eval.cl far_bits16) skips only cone items that are exactly zero
// on all 16 voxels of a kernel step: the device's values with and without it are the
// same, on every model (a PCMN term with fewer members left sums their deformations in
// another order: float noise).
TEST(DeviceHost, StepCullingChangesNoValue) {
    for (size_t mi = 0; mi < models().size(); ++mi)
        for (uint64_t seed : {11u, 14u}) {
            SCOPED_TRACE("seed " + std::to_string(seed) + " model " + models()[mi].dump());
            auto b = build(seed, 40, 0.01, 0.03, models()[mi]);
            compute::EvalOptions on, off;
            off.step_culling = false;
            auto fa = compute::evaluate(*runtime(), b.prog, b.spec.mesh.voxel_size, on);
            auto fb = compute::evaluate(*runtime(), b.prog, b.spec.mesh.voxel_size, off);
            ASSERT_EQ(fa.values.size(), fb.values.size());
            ASSERT_GT(fa.values.size(), 100000u);
            double worst = 0;
            size_t differ = 0;
            for (size_t v = 0; v < fa.values.size(); ++v) {
                const double d = std::fabs(double(fa.values.data()[v]) - double(fb.values.data()[v]));
                worst = std::max(worst, d);
                differ += d > 0;
            }
            std::printf("model %zu seed %llu: %zu voxels, %zu differ, max %.3g\n", mi, (unsigned long long)seed,
                        fa.values.size(), differ, worst);
            EXPECT_LT(worst, 1e-6);
            if (models()[mi].value("junction", "") != "ridge") EXPECT_EQ(differ, 0u);  // no PCMN term: bit for bit
        }
}

namespace {
// eval_bricks launched directly (past compute::evaluate's check_program) on one brick at
// the origin whose list is the program's first term.
std::vector<float> raw_brick(const std::vector<float>& prims, cl_uint cull) {
    const auto& rt = *runtime();
    cl::CommandQueue q(rt.context(), rt.device());
    auto ro = [&](const void* p, size_t bytes) {
        return cl::Buffer(rt.context(), CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR, bytes, const_cast<void*>(p));
    };
    const cl_int4 origin{{0, 0, 0, 0}};
    const uint32_t begin[2] = {0, 1}, list[1] = {0};
    cl::Buffer d_prims = ro(prims.data(), prims.size() * 4), d_orig = ro(&origin, sizeof origin),
               d_begin = ro(begin, sizeof begin), d_list = ro(list, sizeof list);
    cl::Buffer d_out(rt.context(), CL_MEM_WRITE_ONLY, 512 * 4);
    compute::Launch<compute::sig::eval_bricks> k(rt.program());
    k(cl::EnqueueArgs(q, cl::NDRange(1), cl::NDRange(1)), d_prims, d_orig, d_begin, d_list, cl_float(0.02f), cl_uint(1),
      cl_uint(CM_COMBINE_SUM), cl_float(0), d_out, cull);
    std::vector<float> out(512);
    q.enqueueReadBuffer(d_out, CL_TRUE, 0, 512 * 4, out.data());
    return out;
}
// A cone along z from the origin (radius 0.1, support 0.2), as one slot.
std::vector<float> cone_slot() {
    std::vector<float> s(CM_PRIM_STRIDE, 0.0f);
    s[CM_SLOT_OP] = float(CM_OP_CONE);
    s[CM_CONE_AXIS + 2] = 1.0f;
    s[CM_CONE_INV_LEN2] = 1.0f;
    s[CM_CONE_LEN] = 1.0f;
    s[CM_CONE_R0] = 0.1f;
    s[CM_CONE_INV_SUPPORT2] = 25.0f;
    return s;
}
}  // namespace

// The brick kernel gives NaN (CM_BAD_OPCODE_VALUE) on every voxel for a term or an EXPR
// instruction whose opcode it does not know, with and without step culling, where it once
// evaluated an unknown term as a lone cone; compute::evaluate refuses such a program.
TEST(DeviceHost, UnknownOpcodeGivesNaNOnTheDevice) {
    for (cl_uint cull : {0u, 1u}) {
        SCOPED_TRACE("cull " + std::to_string(cull));
        const auto good = raw_brick(cone_slot(), cull);
        EXPECT_LT(*std::min_element(good.begin(), good.end()), 0.0f);  // the cone is inside the brick
        for (float bad : {0.0f, 99.0f, float(CM_OP_SUM)}) {
            auto term = cone_slot();
            term[CM_SLOT_OP] = bad;
            for (float v : raw_brick(term, cull)) ASSERT_TRUE(std::isnan(v)) << "term opcode " << bad;
            if (bad == float(CM_OP_SUM)) continue;  // an instruction's opcode, below
            // EXPR [cone, bad]
            std::vector<float> expr(CM_PRIM_STRIDE, 0.0f);
            expr[CM_SLOT_OP] = float(CM_OP_EXPR);
            expr[CM_EXPR_N] = 2;
            const auto c = cone_slot();
            expr.insert(expr.end(), c.begin(), c.end());
            std::vector<float> ins(CM_PRIM_STRIDE, 0.0f);
            ins[CM_SLOT_OP] = bad;
            expr.insert(expr.end(), ins.begin(), ins.end());
            for (float v : raw_brick(expr, cull)) ASSERT_TRUE(std::isnan(v)) << "instruction opcode " << bad;
        }
    }
    model::FieldProgram prog;
    prog.prims = cone_slot();
    prog.prims[CM_SLOT_OP] = 99.0f;
    model::PrimBounds b;
    b.opcode = 99;
    prog.bounds.push_back(b);
    EXPECT_THROW(compute::evaluate(*runtime(), prog, 0.02), std::logic_error);
}

// kernels/field.h's layout checks hold in OpenCL C too: the embedded program with one
// field moved onto another does not build.
TEST(DeviceHost, LayoutCheckFailsTheKernelBuild) {
    std::string src = kernels::eval_source;
    const std::string field = "CM_CB_Y = 13";
    const size_t at = src.find(field);
    ASSERT_NE(at, std::string::npos);
    src.replace(at, field.size(), "CM_CB_Y = 12");
    const auto& rt = *runtime();
    cl::Program p(rt.context(), src);
    EXPECT_THROW(p.build({rt.device()}), cl::Error);
    const std::string log = p.getBuildInfo<CL_PROGRAM_BUILD_LOG>(rt.device());
    EXPECT_NE(log.find("cm_layout_check_cb_cone_fields_disjoint"), std::string::npos) << log;
    // and the embedded program itself builds
    cl::Program ok(rt.context(), std::string(kernels::eval_source));
    EXPECT_NO_THROW(ok.build({rt.device()}));
}

// The PCM deformation at points (kernels/eval.cl eval_pcm_excess, compute/pcm_excess.hpp)
// against its host reference, on random ridge-mode trees with bends, saw cuts and scars
// (PCM2 and PCMN terms, bent items) at points of their evaluated bricks, and on a
// hand-written EXPR with the general PCM instruction (two members and a contact), where
// the plain blend is also checked by hand: the EXPR's field less the sum of its members.
TEST(DeviceHost, PcmExcessKernelMatchesHost) {
    auto rt = runtime();
    std::mt19937_64 rng(5);
    std::uniform_real_distribution<float> U(0.0f, 1.0f);
    auto points_in = [&](const compute::SparseField& f, size_t n) {
        std::vector<float> q(3 * n);
        std::uniform_int_distribution<size_t> pick(0, f.eval_origins.size() - 1);
        for (size_t i = 0; i < n; ++i) {
            const size_t br = pick(rng);
            for (int k = 0; k < 3; ++k) q[3 * i + k] = float((f.eval_origins[br][k] + 8 * U(rng)) * f.voxel);
        }
        return q;
    };
    for (uint64_t seed : {11u, 12u, 13u}) {
        SCOPED_TRACE("seed " + std::to_string(seed));
        auto b = build(seed, 30, 0.02, 0.03, models()[3]);
        // points in evaluated bricks (near the surface) and in the PCM terms' boxes
        const auto f = compute::evaluate(*rt, b.prog, b.spec.mesh.voxel_size);
        std::vector<float> q = points_in(f, 10000);
        std::vector<std::pair<model::Point, model::Point>> boxes;
        for (size_t i = 0; i < b.prog.size(); ++i)
            if (compute::has_pcm(b.prog, i)) {
                boxes.emplace_back();
                model::term_box(b.prog, i, 0.0, boxes.back().first, boxes.back().second);
            }
        ASSERT_GE(boxes.size(), 2u);
        for (size_t i = 0; i < 60000; ++i) {
            const auto& [lo, hi] = boxes[i % boxes.size()];
            for (int k = 0; k < 3; ++k) q.push_back(float(lo[k] + (hi[k] - lo[k]) * U(rng)));
        }
        const std::vector<float> dev = compute::pcm_excess(*rt, b.prog, q), host = compute::pcm_excess_host(b.prog, q);
        ASSERT_EQ(dev.size(), host.size());
        double worst = 0, largest = 0;
        size_t nonzero = 0, positive = 0;
        for (size_t i = 0; i < dev.size(); ++i) {
            worst = std::max(worst, std::fabs(double(dev[i]) - double(host[i])));
            largest = std::max(largest, std::fabs(double(host[i])));
            nonzero += host[i] != 0.0f;
            positive += host[i] > 0.0f;
        }
        std::printf("seed %llu: %zu PCM terms, %zu points, %zu deformed (%zu raised), max |D| %.3g, max |device - "
                    "host| %.3g\n",
                    (unsigned long long)seed, compute::pcm_rows(b.prog, q).terms, dev.size(), nonzero, positive, largest,
                    worst);
        EXPECT_GT(positive, 150u);
        EXPECT_LT(worst, kTol);
    }
    // The hand-written EXPR: [cone 0, cone 1, cone 0, PCM(2 members, 1 contact)].
    const nlohmann::json two = {
        {"skeleton",
         {{"internodes",
           {{{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, 1}}, {"base_radius", 0.2}, {"tip_radius", 0.15}},
            {{"id", 1}, {"parent", 0}, {"start", {0, 0, 0.5}}, {"end", {0.6, 0, 0.9}}, {"base_radius", 0.12}, {"tip_radius", 0.08}}}}}},
        {"model", {{"type", "blobtree"}, {"bulge_reduction", false}}}};
    const auto s = spec::parse(two);
    const auto cones = model::build(Skeleton::from_spec(s), s.model);
    model::FieldProgram prog;
    prog.combine = CM_COMBINE_SUM;
    float h[CM_PRIM_STRIDE] = {};
    h[CM_SLOT_OP] = float(CM_OP_EXPR);
    h[CM_EXPR_N] = 4;
    prog.prims.insert(prog.prims.end(), h, h + CM_PRIM_STRIDE);
    prog.prims.insert(prog.prims.end(), cones.prims.begin(), cones.prims.begin() + 2 * CM_PRIM_STRIDE);
    prog.prims.insert(prog.prims.end(), cones.prims.begin(), cones.prims.begin() + CM_PRIM_STRIDE);
    float o[CM_PRIM_STRIDE] = {};
    o[CM_SLOT_OP] = float(CM_OP_PCM);
    o[CM_PCM_M] = 2;
    o[CM_PCM_CONTACTS] = 1;
    o[CM_PCM_W] = 0.5f;
    o[CM_PCM_K] = 10;
    o[CM_PCM_BULGE_MAX] = float(model::pcm_bulge_max(0.5, 10));
    prog.prims.insert(prog.prims.end(), o, o + CM_PRIM_STRIDE);
    model::PrimBounds bd;
    bd.slot = 0;
    bd.opcode = CM_OP_EXPR;
    bd.instructions = 4;
    bd.box_lo = {-1, -1, -1};
    bd.box_hi = {1.5, 1, 2};
    prog.bounds.push_back(bd);
    ASSERT_TRUE(compute::has_pcm(prog, 0));
    ASSERT_FALSE(compute::has_pcm(cones, 0));
    const auto f = compute::evaluate(*rt, prog, 0.01);
    const std::vector<float> q = points_in(f, 20000);
    const std::vector<float> dev = compute::pcm_excess(*rt, prog, q), host = compute::pcm_excess_host(prog, q);
    double worst = 0, by_hand = 0;
    size_t positive = 0;
    for (size_t i = 0; i < q.size() / 3; ++i) {
        const float x = q[3 * i], y = q[3 * i + 1], z = q[3 * i + 2];
        const float plain = kern::cone_field(x, y, z, cones.prims.data()) +
                            kern::cone_field(x, y, z, cones.prims.data() + CM_PRIM_STRIDE);
        by_hand = std::max(by_hand, std::fabs(double(host[i]) - (double(kern::expr_field(x, y, z, prog.prims.data())) - plain)));
        worst = std::max(worst, std::fabs(double(dev[i]) - double(host[i])));
        positive += host[i] > 0;
    }
    std::printf("EXPR PCM: %zu raised of %zu, max |device - host| %.3g, max |host - by hand| %.3g\n", positive,
                dev.size(), worst, by_hand);
    EXPECT_GT(positive, 100u);
    EXPECT_LT(worst, kTol);
    EXPECT_LT(by_hand, 1e-6);
}

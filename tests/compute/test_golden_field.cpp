// Golden values of the field program: fixed trees, every model and opcode, and digests of
// the bits of everything derived from their programs -- the builders' slots and bounds,
// the host field in float and double, the interval bounds, the device's bricks,
// gradients and texture coordinates, and the preview's grid and images. A refactoring of
// the program's layout, its dispatch or its kernels' launches must leave every bit as it
// was; a change of the math must change the recorded digests on purpose.
//
// The device digests hold for the toolchain that recorded them (PoCL's CPU code for this
// host, this compiler): on another one run with CAMBIUM_GOLDEN_PRINT=1, check the change
// is only that, and record the printed digests.
#include <gtest/gtest.h>

#include <array>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "compute/sparse_field.hpp"
#include "kernels/field_host.h"
#include "kernels/field_host_double.h"
#include "model/field_program.hpp"
#include "preview/trace.hpp"
#include "skeleton/skeleton.hpp"
#include "support/random_tree.hpp"

using namespace cambium;

namespace {

std::shared_ptr<compute::Runtime> runtime() {
    static auto rt = compute::Runtime::create();
    return rt;
}

// FNV-1a over the bytes of values (their exact bits).
struct Digest {
    uint64_t h = 1469598103934665603ull;
    void bytes(const void* p, size_t n) {
        const auto* c = static_cast<const unsigned char*>(p);
        for (size_t i = 0; i < n; ++i) h = (h ^ c[i]) * 1099511628211ull;
    }
    template <class T> void add(const T& v) { bytes(&v, sizeof v); }
    template <class T> void add(const std::vector<T>& v) {
        add(uint64_t(v.size()));
        if (!v.empty()) bytes(v.data(), v.size() * sizeof(T));
    }
};

// The trees of tests/compute/test_device_host.cpp: every model, with saw cuts, scars and
// smooth junctions among ridge ones.
const std::vector<nlohmann::json>& models() {
    static const std::vector<nlohmann::json> m = {
        {{"type", "blobtree"}},
        {{"type", "cone-blend"}, {"radius_blend", "linear"}, {"division", "gymnosperm"}, {"reaction_wood", "auto"}},
        {{"type", "cone-blend"}, {"radius_blend", "spatial"}, {"swelling", false}, {"reaction_wood", 0.02}},
        {{"type", "blobtree"}, {"junction", "ridge"}, {"bend", 25}},
        {{"type", "blobtree"}, {"bend", 45}, {"joint_union", 2}},  // JOINT terms: asked for (not the default)
        {{"type", "blobtree"}, {"junction", "ridge"}, {"bend", 45}, {"bulge_reduction", false}},
    };
    return m;
}

struct Built {
    spec::TreeSpec spec;
    Skeleton sk;
    model::FieldProgram prog;
};

// fork: two more branches at the root's tip (a ridge junction of four or five, a PCMN term
// beyond three members) and a lateral from its middle. Seed 1: a lone internode (a lone
// Hart-Baker cone).
Built build(uint64_t seed, const nlohmann::json& model, bool fork) {
    test::RandomTreeOptions o;
    o.internodes = seed == 1 ? 1 : 24;
    o.voxel = 0.02;
    auto doc = test::random_tree(seed, o);
    doc["model"] = model;
    if (model.value("junction", "") == "ridge") {
        auto& in = doc["skeleton"]["internodes"];
        for (size_t i = 1; i < in.size(); ++i) {
            if (i % 9 == 4) in[i]["pruned"] = {{"at", 0.6}, {"influence", 0.01}};
            else if (i % 9 == 7) in[i]["scar"] = {{"depth", 0.7}};
            else if (i % 9 == 2) in[i]["junction"] = "smooth";
        }
    }
    if (fork) {
        auto& in = doc["skeleton"]["internodes"];
        const auto tip = in[0]["end"].get<std::array<double, 3>>();
        const double r = in[0]["tip_radius"].get<double>();
        for (int k = 0; k < 2; ++k) {
            const double a = 2.0 + 2.2 * k;
            const std::array<double, 3> e{tip[0] + 0.5 * std::cos(a), tip[1] + 0.5 * std::sin(a), tip[2] + 0.45};
            in.push_back({{"id", in.size()}, {"parent", 0}, {"start", tip}, {"end", e}, {"base_radius", 0.8 * r},
                          {"tip_radius", 0.6 * r}});
        }
        // and a lateral from the middle of the root (a collar: PCM with a contact)
        const auto st = in[0]["start"].get<std::array<double, 3>>();
        const std::array<double, 3> m{0.5 * (st[0] + tip[0]), 0.5 * (st[1] + tip[1]), 0.5 * (st[2] + tip[2])};
        in.push_back({{"id", in.size()}, {"parent", 0}, {"start", m}, {"end", std::array<double, 3>{m[0] + 0.4, m[1], m[2] + 0.2}},
                      {"base_radius", 0.5 * r}, {"tip_radius", 0.4 * r}});
    }
    auto s = spec::parse(doc);
    auto sk = Skeleton::from_spec(s);
    auto prog = model::build(sk, s.model);
    return {s, sk, prog};
}

struct Digests {
    uint64_t program, bounds, host, host_double, intervals, bricks, gradients, uv, uv_host, trace_index, trace,
        trace_host;
};

Digests digests(const Built& b) {
    const model::FieldProgram& prog = b.prog;
    Digests d{};
    {
        Digest g;
        g.add(prog.prims);
        g.add(prog.combine);
        d.program = g.h;
    }
    {
        Digest g;
        for (const auto& pb : prog.bounds) {
            g.add(pb.slot), g.add(pb.opcode), g.add(pb.a), g.add(pb.b), g.add(pb.a2), g.add(pb.b2);
            g.add(pb.support_radius), g.add(pb.support), g.add(pb.lipschitz), g.add(pb.rmin), g.add(pb.rmax);
            g.add(pb.box_lo), g.add(pb.box_hi), g.add(pb.instructions), g.add(pb.internode);
        }
        d.bounds = g.h;
    }
    // Points in the box of the terms' supports.
    model::Point lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
    for (size_t i = 0; i < prog.size(); ++i) {
        model::Point a, z;
        model::term_box(prog, i, 0.06, a, z);
        for (int k = 0; k < 3; ++k) lo[k] = std::min(lo[k], a[k]), hi[k] = std::max(hi[k], z[k]);
    }
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> U(0, 1);
    std::vector<model::Point> pts(6000);
    for (auto& p : pts)
        for (int k = 0; k < 3; ++k) p[k] = lo[k] + U(rng) * (hi[k] - lo[k]);
    std::vector<uint32_t> all(prog.size());
    for (uint32_t i = 0; i < all.size(); ++i) all[i] = prog.bounds[i].slot;
    const float band = prog.is_distance() ? float(compute::kBandVoxels * b.spec.mesh.voxel_size) : 0.0f;
    {
        Digest g, gd;
        for (const auto& p : pts) {
            g.add(kern::program_field(float(p[0]), float(p[1]), float(p[2]), prog.prims.data(), all.data(), 0,
                                      uint32_t(all.size()), prog.combine, band));
            gd.add(kern_double::program_field_d(p[0], p[1], p[2], prog.prims.data(), all.data(), 0, uint32_t(all.size()),
                                                prog.combine, band));
        }
        d.host = g.h;
        d.host_double = gd.h;
    }
    {
        Digest g;
        for (size_t k = 0; k < 400; ++k)
            for (size_t i = 0; i < prog.size(); ++i) {
                uint32_t slot = 0;
                const auto [l, u] = model::term_bounds(prog, i, pts[k], 0.03, &slot);
                g.add(l), g.add(u), g.add(slot);
            }
        d.intervals = g.h;
    }
    auto rt = runtime();
    const auto f = compute::evaluate(*rt, prog, b.spec.mesh.voxel_size);
    {
        Digest g;
        g.add(f.eval_origins), g.add(f.inside_origins), g.add(f.row_begin), g.add(f.row_list);
        g.bytes(f.values.data(), f.eval_origins.size() * 512 * sizeof(float));
        d.bricks = g.h;
    }
    // Points within the evaluated bricks, for the point kernels.
    std::vector<float> q(3 * 5000);
    std::uniform_int_distribution<size_t> pick(0, f.eval_origins.size() - 1);
    for (size_t i = 0; i < q.size() / 3; ++i) {
        const size_t br = pick(rng);
        for (int k = 0; k < 3; ++k) q[3 * i + k] = float((f.eval_origins[br][k] + 7 * U(rng)) * f.voxel);
    }
    {
        Digest g;
        g.add(compute::gradients(*rt, prog, f, q, 0.25 * f.voxel));
        d.gradients = g.h;
    }
    {
        Digest g, gh;
        g.add(compute::texcoords(*rt, prog, f, q));
        std::vector<float> uv;
        compute::texcoords_host(prog, f, q, uv);
        gh.add(uv);
        d.uv = g.h;
        d.uv_host = gh.h;
    }
    preview::TraceView view;
    view.width = 48;
    view.height = 40;
    {
        const auto idx = preview::build_trace_index(prog, 0, 0.01);
        Digest g;
        g.add(idx.cells), g.add(idx.begin), g.add(idx.list), g.add(idx.lip), g.add(idx.dims), g.add(idx.origin);
        d.trace_index = g.h;
    }
    {
        Digest g, gh;
        g.add(preview::trace(*rt, prog, view).rgb);
        gh.add(preview::trace_host(prog, view).rgb);
        d.trace = g.h;
        d.trace_host = gh.h;
    }
    return d;
}

// Recorded digests, one row per (model, seed) as golden_cases() lists them.
struct Case {
    size_t model;
    uint64_t seed;
    Digests want;
};
const std::vector<Case>& golden_cases() {
    static const std::vector<Case> c = {
#include "golden_field.inc"
    };
    return c;
}

}  // namespace

TEST(GoldenField, EveryDerivedValueIsUnchanged) {
    const bool print = std::getenv("CAMBIUM_GOLDEN_PRINT") != nullptr;
    ASSERT_FALSE(golden_cases().empty());
    for (const Case& c : golden_cases()) {
        SCOPED_TRACE("model " + models()[c.model].dump() + " seed " + std::to_string(c.seed));
        const Digests got = digests(build(c.seed, models()[c.model], c.model == 5));
        if (print) {
            std::printf("{%zu, %" PRIu64 ", {", c.model, c.seed);
            const uint64_t* v = &got.program;
            for (size_t k = 0; k < sizeof(Digests) / sizeof(uint64_t); ++k)
                std::printf("%s0x%016" PRIx64 "ull", k ? ", " : "", v[k]);
            std::printf("}},\n");
        }
        EXPECT_EQ(got.program, c.want.program) << "builder slots";
        EXPECT_EQ(got.bounds, c.want.bounds) << "builder bounds";
        EXPECT_EQ(got.host, c.want.host) << "host float field";
        EXPECT_EQ(got.host_double, c.want.host_double) << "host double field";
        EXPECT_EQ(got.intervals, c.want.intervals) << "term bounds";
        EXPECT_EQ(got.bricks, c.want.bricks) << "device bricks";
        EXPECT_EQ(got.gradients, c.want.gradients) << "device gradients";
        EXPECT_EQ(got.uv, c.want.uv) << "device texture coordinates";
        EXPECT_EQ(got.uv_host, c.want.uv_host) << "host texture coordinates";
        EXPECT_EQ(got.trace_index, c.want.trace_index) << "preview grid";
        EXPECT_EQ(got.trace, c.want.trace) << "preview image (device)";
        EXPECT_EQ(got.trace_host, c.want.trace_host) << "preview image (host)";
    }
}

// The golden trees exercise every opcode the builders emit, and each PCM variant: PCM2
// with two members and with a contact, PCMN with three members and with more, bent items
// by both angle paths.
TEST(GoldenField, TreesCoverEveryOpcode) {
    std::set<std::string> seen;
    for (const Case& c : golden_cases()) {
        const auto b = build(c.seed, models()[c.model], c.model == 5);
        const float* P = b.prog.prims.data();
        auto item = [&](const float* I) {
            if (int(I[3]) == CM_OP_BENT_CONE) seen.insert(I[CM_PRIM_STRIDE + 3] == 0.0f ? "bent-mid" : "bent-any");
        };
        for (const auto& pb : b.prog.bounds) {
            const float* H = P + size_t(pb.slot) * CM_PRIM_STRIDE;
            const int op = int(H[3]);
            seen.insert("op" + std::to_string(op));
            if (op == CM_OP_PCM2) seen.insert(int(H[0]) == 2 ? "pcm2-members" : "pcm2-contact");
            if (op == CM_OP_PCMN) seen.insert(int(H[0]) == 3 ? "pcmn-3" : "pcmn-more");
            if (op == CM_OP_BENT_CONE) item(H);
            const uint32_t n = op == CM_OP_EXPR || op == CM_OP_PCM2 || op == CM_OP_PCMN ? pb.instructions : 0;
            const float* I = H + CM_PRIM_STRIDE;
            for (uint32_t k = 0; k < n; ++k, I += CM_PRIM_STRIDE) {
                seen.insert("op" + std::to_string(int(I[3])));
                item(I);
                if (int(I[3]) == CM_OP_BENT_CONE) ++k, I += CM_PRIM_STRIDE;
            }
        }
    }
    for (int op : {CM_OP_CONE, CM_OP_CB_CONE, CM_OP_CB_PAIR, CM_OP_EXPR, CM_OP_HALFSPACE, CM_OP_SUM, CM_OP_MIN,
                   CM_OP_SCALE, CM_OP_BENT_CONE, CM_OP_PCM2, CM_OP_PCMN, CM_OP_JOINT})
        EXPECT_TRUE(seen.count("op" + std::to_string(op))) << "opcode " << op;
    for (const char* v : {"pcm2-members", "pcm2-contact", "pcmn-3", "pcmn-more", "bent-mid", "bent-any"})
        EXPECT_TRUE(seen.count(v)) << v;
}

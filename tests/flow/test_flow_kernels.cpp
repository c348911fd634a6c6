// Device-vs-host for the particle-flow kernels (kernels/flow.cl) against the C++
// instantiation of the same math (server/flow/flow_host.hpp), like tests/compute's
// test_device_host: each kernel on random particles near the surface of seeded random
// trees, for both combine modes.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "compute/launch.hpp"
#include "compute/runtime.hpp"
#include "flow/flow.hpp"
#include "flow/flow_host.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "support/random_tree.hpp"

using namespace cambium;

namespace {

std::shared_ptr<compute::Runtime> runtime() {
    static auto rt = compute::Runtime::create();
    return rt;
}

const std::vector<nlohmann::json>& models() {
    static const std::vector<nlohmann::json> m = {
        {{"type", "blobtree"}},
        {{"type", "cone-blend"}},
        {{"type", "blobtree"}, {"junction", "ridge"}, {"bend", 20}},
    };
    return m;
}

struct FlowCase {
    spec::TreeSpec spec;
    Skeleton sk;
    model::FieldProgram prog;
    flow::TermCells cells;
    std::array<float, 8> fp;
    double scale;
    size_t n;
    std::vector<float> pos, vel, segs;
    std::vector<uint32_t> prev, next, seg, rows;
};

// n particles near the nominal surface of a random tree (projected on the host, then
// pushed off by up to 1% of the scale so the projections have work to do), random
// velocities, random links and beams.
FlowCase make(uint64_t seed, const nlohmann::json& model, size_t n) {
    test::RandomTreeOptions o;
    o.internodes = 25;
    auto doc = test::random_tree(seed, o);
    doc["model"] = model;
    auto s = spec::parse(doc);
    auto sk = Skeleton::from_spec(s);
    auto prog = model::build(sk, s.model);
    FlowCase S{s, sk, prog, {}, {}, 0, n, {}, {}, {}, {}, {}, {}, {}};
    S.scale = flow::default_scale(S.sk);
    flow::FlowParams p;
    S.fp = flow::kernel_params(p, S.scale);
    S.cells = flow::index_terms(S.prog, 2 * p.max_link * S.scale, p.max_link * S.scale, S.fp[CM_FLOW_BAND]);
    const auto& nodes = S.sk.internodes();
    for (const auto& nd : nodes)
        for (int k = 0; k < 8; ++k)
            S.segs.push_back(k == 3 || k == 7 ? 0.0f : float(k < 3 ? nd.start[k] : nd.end[k - 4]));
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> U(0, 1);
    std::uniform_int_distribution<size_t> pick(0, nodes.size() - 1);
    // Particles in small rings (loops of 1 to 12, as the flow makes them) around random
    // internodes, so that links have flow-like lengths. Candidates where the host
    // projection does not converge (a point on one internode's nominal surface deep
    // inside another's skeletal cone, where a summed field is flat) are drawn again: the
    // flow only ever projects points already near the surface.
    while (S.pos.size() < 4 * n) {
        const uint32_t ni = uint32_t(pick(rng));
        const auto& nd = nodes[ni];
        const double t = 0.1 + 0.8 * U(rng);
        std::array<double, 3> ax{nd.end[0] - nd.start[0], nd.end[1] - nd.start[1], nd.end[2] - nd.start[2]};
        const double L = std::sqrt(ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2]);
        for (auto& c : ax) c /= L;
        std::array<double, 3> e1{U(rng) - 0.5, U(rng) - 0.5, U(rng) - 0.5};
        const double d = e1[0] * ax[0] + e1[1] * ax[1] + e1[2] * ax[2];
        for (int k = 0; k < 3; ++k) e1[k] -= d * ax[k];
        const double en = std::sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]);
        for (auto& c : e1) c /= en;
        const std::array<double, 3> e2{ax[1] * e1[2] - ax[2] * e1[1], ax[2] * e1[0] - ax[0] * e1[2],
                                       ax[0] * e1[1] - ax[1] * e1[0]};
        const double r = nd.base_radius + t * (nd.tip_radius - nd.base_radius);
        const size_t m = std::min<size_t>(n - S.pos.size() / 4, 1 + size_t(U(rng) * 12));
        std::vector<float> ring;
        for (size_t q = 0; q < m; ++q) {
            const double a = 2 * M_PI * (double(q) + 0.3 * U(rng)) / double(m);
            float x[3];
            for (int k = 0; k < 3; ++k)
                x[k] = float(nd.start[k] + t * L * ax[k] + r * (std::cos(a) * e1[k] + std::sin(a) * e2[k]));
            float g[3];
            const uint32_t row = S.cells.row(x[0], x[1], x[2]);
            const float f = kern::flow_project_point(x, S.prog.prims.data(), S.cells.list.data(), S.cells.begin[row],
                                                     S.cells.begin[row + 1], S.prog.combine, S.fp.data(), g);
            const double gn = std::sqrt(double(g[0]) * g[0] + double(g[1]) * g[1] + double(g[2]) * g[2]);
            if (!(gn * S.scale > 0.05) || std::fabs(f) / gn > 1e-5 * S.scale) break;
            for (int k = 0; k < 3; ++k) ring.push_back(x[k] + float(0.01 * S.scale * (U(rng) - 0.5)));
            ring.push_back(0);
        }
        if (ring.size() != 4 * m) continue;
        const uint32_t base = uint32_t(S.pos.size() / 4);
        for (size_t q = 0; q < m; ++q) {
            for (int k = 0; k < 4; ++k) S.pos.push_back(ring[4 * q + k]);
            for (int k = 0; k < 3; ++k) S.vel.push_back(float(2 * S.scale * (U(rng) - 0.5)));
            S.vel.push_back(0);
            const size_t i = S.pos.size() / 4 - 1;
            S.rows.push_back(S.cells.row(S.pos[4 * i], S.pos[4 * i + 1], S.pos[4 * i + 2]));
            // the beam to this internode, or now and then to its parent (a particle in transit)
            S.seg.push_back(nd.parent >= 0 && U(rng) < 0.2 ? uint32_t(nd.parent) : ni);
            S.next.push_back(base + uint32_t((q + 1) % m));
            S.prev.push_back(base + uint32_t((q + m - 1) % m));
        }
    }
    return S;
}

cl::Buffer ro(const compute::Runtime& rt, const void* p, size_t bytes) {
    return cl::Buffer(rt.context(), CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR, std::max<size_t>(bytes, 16),
                      const_cast<void*>(p));
}

struct DeviceRun {
    std::vector<float> eval, acc, ipos, ivel, idrift, ppos, presid, spos, svel, sdrift;
    std::vector<float> packed;  // flow_step_packed's out: pos | vel | drift
};

DeviceRun run_device(const FlowCase& S, const std::vector<float>& acc_in) {
    const auto& rt = *runtime();
    cl::CommandQueue q(rt.context(), rt.device());
    const cl_uint n = cl_uint(S.n);
    auto prims = ro(rt, S.prog.prims.data(), S.prog.prims.size() * 4);
    auto begin = ro(rt, S.cells.begin.data(), S.cells.begin.size() * 4);
    auto list = ro(rt, S.cells.list.data(), S.cells.list.size() * 4);
    auto rows = ro(rt, S.rows.data(), S.n * 4);
    auto pos = ro(rt, S.pos.data(), S.n * 16);
    auto vel = ro(rt, S.vel.data(), S.n * 16);
    auto prev = ro(rt, S.prev.data(), S.n * 4);
    auto next = ro(rt, S.next.data(), S.n * 4);
    auto seg = ro(rt, S.seg.data(), S.n * 4);
    auto segs = ro(rt, S.segs.data(), S.segs.size() * 4);
    auto fp = ro(rt, S.fp.data(), 32);
    auto accb = ro(rt, acc_in.data(), S.n * 16);
    auto rw = [&](size_t bytes) { return cl::Buffer(rt.context(), CL_MEM_READ_WRITE, bytes); };
    auto o4a = rw(S.n * 16), o4b = rw(S.n * 16), o2 = rw(S.n * 8);
    const cl::NDRange global((S.n + 15) / 16 * 16);
    DeviceRun d;
    auto read = [&](cl::Buffer& b, std::vector<float>& v, size_t floats) {
        v.resize(floats);
        q.enqueueReadBuffer(b, CL_TRUE, 0, floats * 4, v.data());
    };
    const cl::EnqueueArgs range(q, global);
    const cl_uint combine = cl_uint(S.prog.combine);
    {
        compute::Launch<compute::sig::flow_eval> k(rt.flow_program());
        k(range, prims, begin, list, rows, pos, n, combine, fp, o4a);
        read(o4a, d.eval, 4 * S.n);
    }
    {
        compute::Launch<compute::sig::flow_forces> k(rt.flow_program());
        k(range, pos, vel, prev, next, seg, segs, n, fp, o4a);
        read(o4a, d.acc, 4 * S.n);
    }
    {
        compute::Launch<compute::sig::flow_integrate> k(rt.flow_program());
        k(range, prims, begin, list, rows, pos, vel, accb, n, combine, fp, o4a, o4b, o2);
        read(o4a, d.ipos, 4 * S.n);
        read(o4b, d.ivel, 4 * S.n);
        read(o2, d.idrift, 2 * S.n);
    }
    {
        compute::Launch<compute::sig::flow_project> k(rt.flow_program());
        k(range, prims, begin, list, rows, pos, n, combine, fp, o4a, o2);
        read(o4a, d.ppos, 4 * S.n);
        read(o2, d.presid, S.n);
    }
    {
        compute::Launch<compute::sig::flow_step> k(rt.flow_program());
        k(range, prims, begin, list, rows, pos, vel, prev, next, seg, segs, n, combine, fp, o4a, o4b, o2);
        read(o4a, d.spos, 4 * S.n);
        read(o4b, d.svel, 4 * S.n);
        read(o2, d.sdrift, 2 * S.n);
    }
    {  // the packed form server/flow runs: state = pos | vel, idx = prev | next | seg | rows
        std::vector<float> state(S.pos.begin(), S.pos.begin() + long(4 * S.n));
        state.insert(state.end(), S.vel.begin(), S.vel.begin() + long(4 * S.n));
        std::vector<uint32_t> idx;
        for (const std::vector<uint32_t>* v : {&S.prev, &S.next, &S.seg, &S.rows})
            idx.insert(idx.end(), v->begin(), v->begin() + long(S.n));
        auto st = ro(rt, state.data(), state.size() * 4);
        auto ix = ro(rt, idx.data(), idx.size() * 4);
        auto out = rw(S.n * 40);
        compute::Launch<compute::sig::flow_step_packed> k(rt.flow_program());
        k(range, prims, begin, list, st, ix, segs, n, combine, fp, out);
        read(out, d.packed, 10 * S.n);
    }
    return d;
}

// |a - b| over the first `count` of every group of `stride` floats.
double worst_diff(const std::vector<float>& a, const std::vector<float>& b, size_t stride, size_t count) {
    double w = 0;
    for (size_t i = 0; i + stride <= a.size(); i += stride)
        for (size_t k = 0; k < count; ++k) w = std::max(w, std::fabs(double(a[i + k]) - double(b[i + k])));
    return w;
}

}  // namespace

TEST(FlowKernels, EveryKernelMatchesTheHostReference) {
    for (size_t mi = 0; mi < models().size(); ++mi)
        for (uint64_t seed : {31u, 32u}) {
            SCOPED_TRACE("seed " + std::to_string(seed) + " model " + models()[mi].dump());
            std::printf("seed %llu model %s\n", (unsigned long long)seed, models()[mi].dump().c_str());
            const size_t n = 3000;
            FlowCase S = make(seed, models()[mi], n);
            const float eps = S.fp[CM_FLOW_EPS];
            // host reference, one particle at a time
            std::vector<float> eval(4 * n), acc(4 * n), ipos(4 * n), ivel(4 * n), idrift(2 * n), ppos(4 * n), presid(n),
                spos(4 * n), svel(4 * n), sdrift(2 * n);
            const float* prims = S.prog.prims.data();
            const uint32_t* list = S.cells.list.data();
            for (uint32_t i = 0; i < n; ++i) {
                const uint32_t r = S.rows[i], b0 = S.cells.begin[r], b1 = S.cells.begin[r + 1];
                float g[3];
                eval[4 * i] = kern::flow_stencil(S.pos[4 * i], S.pos[4 * i + 1], S.pos[4 * i + 2], eps, prims, list, b0,
                                                 b1, S.prog.combine, S.fp[CM_FLOW_BAND], g);
                for (int k = 0; k < 3; ++k) eval[4 * i + 1 + k] = g[k];
                kern::flow_forces_one(i, S.pos.data(), S.vel.data(), S.prev.data(), S.next.data(), S.seg.data(),
                                      S.segs.data(), S.fp.data(), &acc[4 * i]);
                float x[3], v[3], gn;
                for (int k = 0; k < 3; ++k) {
                    x[k] = S.pos[4 * i + k];
                    v[k] = S.vel[4 * i + k];
                }
                idrift[2 * i] = kern::flow_integrate_point(x, v, &acc[4 * i], prims, list, b0, b1, S.prog.combine,
                                                           S.fp.data(), &gn);
                idrift[2 * i + 1] = gn;
                for (int k = 0; k < 3; ++k) {
                    ipos[4 * i + k] = x[k];
                    ivel[4 * i + k] = v[k];
                    x[k] = S.pos[4 * i + k];
                }
                presid[i] = kern::flow_project_point(x, prims, list, b0, b1, S.prog.combine, S.fp.data(), g);
                for (int k = 0; k < 3; ++k) ppos[4 * i + k] = x[k];
                kern::flow_step_one(i, prims, S.cells.begin.data(), list, S.rows.data(), S.pos.data(), S.vel.data(),
                                    S.prev.data(), S.next.data(), S.seg.data(), S.segs.data(), S.prog.combine,
                                    S.fp.data(), spos.data(), svel.data(), sdrift.data());
            }
            const DeviceRun d = run_device(S, acc);
            // Tolerances: field values O(1) (blobtree) or O(scale) (distance), 2e-5 as in
            // tests/compute; gradients are differences over eps; positions after Newton
            // steps inherit the value tolerance over |gradient| (>= ~1 / scale).
            const double tf = 2e-5 * std::max(1.0, S.scale), tg = 4e-5 / eps * std::max(1.0, S.scale);
            const double tx = 2e-4 * S.scale, tv = 2e-3 * S.scale;
            const double we = worst_diff(eval, d.eval, 4, 1), wg = std::max(worst_diff(eval, d.eval, 4, 4), 0.0);
            double wgrad = 0;
            for (size_t i = 0; i < n; ++i)
                for (int k = 1; k < 4; ++k)
                    wgrad = std::max(wgrad, std::fabs(double(eval[4 * i + k]) - d.eval[4 * i + k]));
            (void)wg;
            // accelerations: plain float arithmetic, relative to their size
            double wacc = 0, amax = 0;
            for (size_t i = 0; i < 4 * n; ++i) {
                wacc = std::max(wacc, std::fabs(double(acc[i]) - d.acc[i]));
                amax = std::max(amax, std::fabs(double(acc[i])));
            }
            const double wip = worst_diff(ipos, d.ipos, 4, 3), wiv = worst_diff(ivel, d.ivel, 4, 3);
            const double wid = worst_diff(idrift, d.idrift, 2, 1);
            const double wpp = worst_diff(ppos, d.ppos, 4, 3), wpr = worst_diff(presid, d.presid, 1, 1);
            const double wsp = worst_diff(spos, d.spos, 4, 3), wsv = worst_diff(svel, d.svel, 4, 3);
            const double wsd = worst_diff(sdrift, d.sdrift, 2, 1);
            std::printf(
                "  %zu particles: |d-h| value %.3g grad %.3g acc %.3g (of %.3g) integrate x %.3g v %.3g drift %.3g "
                "project x %.3g resid %.3g step x %.3g v %.3g drift %.3g\n",
                n, we, wgrad, wacc, amax, wip, wiv, wid, wpp, wpr, wsp, wsv, wsd);
            EXPECT_LT(we, tf);
            EXPECT_LT(wgrad, tg);
            EXPECT_LT(wacc, 1e-5 * std::max(1.0, amax));
            EXPECT_LT(wip, tx);
            EXPECT_LT(wiv, tv);
            EXPECT_LT(wid, tf);
            EXPECT_LT(wpp, tx);
            EXPECT_LT(wpr, tf);
            EXPECT_LT(wsp, tx);
            EXPECT_LT(wsv, tv);
            EXPECT_LT(wsd, tf);
            // flow_step_packed is flow_step, bit for bit
            ASSERT_EQ(d.packed.size(), 10 * n);
            EXPECT_TRUE(std::equal(d.spos.begin(), d.spos.end(), d.packed.begin()));
            EXPECT_TRUE(std::equal(d.svel.begin(), d.svel.end(), d.packed.begin() + long(4 * n)));
            EXPECT_TRUE(std::equal(d.sdrift.begin(), d.sdrift.end(), d.packed.begin() + long(8 * n)));
            // the projection does its job: back on the surface to within 1e-4 of the scale
            double worst_resid = 0;
            for (size_t i = 0; i < n; ++i) {
                const float gx = eval[4 * i + 1], gy = eval[4 * i + 2], gz = eval[4 * i + 3];
                (void)gx;
                (void)gy;
                (void)gz;
                worst_resid = std::max(worst_resid, std::fabs(double(d.presid[i])));
            }
            std::printf("  projection residual (device) %.3g\n", worst_resid);
            EXPECT_LT(worst_resid, 1e-4 * std::max(1.0, S.scale));
        }
}

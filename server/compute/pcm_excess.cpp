#include "compute/pcm_excess.hpp"

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include "compute/launch.hpp"
#include "kernels/field_host.h"

namespace cambium::compute {

bool has_pcm(const model::FieldProgram& prog, size_t i) {
    const model::PrimBounds& b = prog.bounds[i];
    if (b.opcode == CM_OP_PCM2 || b.opcode == CM_OP_PCMN) return true;
    if (b.opcode != CM_OP_EXPR) return false;
    const float* H = prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
    const int n = int(H[CM_EXPR_N]);
    for (int k = 0; k < n; ++k) {
        const int op = int(H[size_t(1 + k) * CM_PRIM_STRIDE + CM_SLOT_OP]);
        if (op == CM_OP_PCM) return true;
        if (op == CM_OP_BENT_CONE) k += CM_OP_SLOTS_BENT_CONE - 1;
    }
    return false;
}

namespace {
constexpr int64_t kMaxCells = 1 << 20;      // per axis: 21-bit key fields
constexpr double kMaxInsertions = 1 << 22;  // total list entries

uint64_t cell_key(int64_t x, int64_t y, int64_t z) { return (uint64_t(x) << 42) | (uint64_t(y) << 21) | uint64_t(z); }
}  // namespace

PcmRows pcm_rows(const model::FieldProgram& prog, const std::vector<float>& points) {
    PcmRows out;
    const size_t n = points.size() / 3;
    out.rows.assign(n, 0);
    struct Box {
        model::Point lo, hi;
        uint32_t slot;
    };
    std::vector<Box> boxes;
    for (size_t i = 0; i < prog.size(); ++i) {
        if (!has_pcm(prog, i)) continue;
        Box b;
        model::term_box(prog, i, 0.0, b.lo, b.hi);
        b.slot = prog.bounds[i].slot;
        boxes.push_back(b);
    }
    out.terms = boxes.size();
    if (boxes.empty() || n == 0) return out;
    // The grid: cells about the median box's size, grown until the lists stay bounded.
    model::Point lo = boxes[0].lo, hi = boxes[0].hi;
    std::vector<double> diam;
    for (const Box& b : boxes) {
        double d = 0;
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], b.lo[k]);
            hi[k] = std::max(hi[k], b.hi[k]);
            d = std::max(d, b.hi[k] - b.lo[k]);
        }
        diam.push_back(d);
    }
    std::nth_element(diam.begin(), diam.begin() + long(diam.size() / 2), diam.end());
    double extent = 0;
    for (int k = 0; k < 3; ++k) extent = std::max(extent, hi[k] - lo[k]);
    double cell = std::max(diam[diam.size() / 2], extent / double(kMaxCells - 1));
    if (!(cell > 0)) cell = 1;
    auto index = [&](double v, int k) {
        return int64_t(std::clamp(std::floor((v - lo[k]) / cell), 0.0, double(kMaxCells - 1)));
    };
    for (;;) {
        double total = 0;
        for (const Box& b : boxes) {
            double c = 1;
            for (int k = 0; k < 3; ++k) c *= double(index(b.hi[k], k) - index(b.lo[k], k) + 1);
            total += c;
        }
        if (total <= kMaxInsertions) break;
        cell *= 2;
    }
    std::unordered_map<uint64_t, std::vector<uint32_t>> cells;
    for (const Box& b : boxes) {
        int64_t c0[3], c1[3];
        for (int k = 0; k < 3; ++k) c0[k] = index(b.lo[k], k), c1[k] = index(b.hi[k], k);
        for (int64_t x = c0[0]; x <= c1[0]; ++x)
            for (int64_t y = c0[1]; y <= c1[1]; ++y)
                for (int64_t z = c0[2]; z <= c1[2]; ++z) cells[cell_key(x, y, z)].push_back(b.slot);
    }
    // One row per cell that holds a point, listing the terms whose box holds that cell.
    std::unordered_map<uint64_t, uint32_t> row_of;
    for (size_t i = 0; i < n; ++i) {
        const float* p = &points[3 * i];
        bool in = true;
        for (int k = 0; k < 3; ++k) in = in && p[k] >= lo[k] && p[k] <= hi[k];
        if (!in) continue;
        const uint64_t key = cell_key(index(p[0], 0), index(p[1], 1), index(p[2], 2));
        auto it = cells.find(key);
        if (it == cells.end()) continue;
        auto [r, fresh] = row_of.emplace(key, uint32_t(out.begin.size() - 1));
        if (fresh) {
            out.list.insert(out.list.end(), it->second.begin(), it->second.end());
            out.begin.push_back(uint32_t(out.list.size()));
        }
        out.rows[i] = r->second;
    }
    return out;
}

std::vector<float> pcm_excess(const Runtime& rt, const model::FieldProgram& prog, const std::vector<float>& points) {
    const size_t n = points.size() / 3;
    std::vector<float> out(n, 0.0f);
    if (n == 0) return out;
    const PcmRows pr = pcm_rows(prog, points);
    if (pr.list.empty()) return out;  // no PCM term reaches any point: 0 exactly
    const cl::Context& ctx = rt.context();
    cl::CommandQueue q(ctx, rt.device());
    auto ro = CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR;
    cl::Buffer prims(ctx, ro, prog.prims.size() * sizeof(float), const_cast<float*>(prog.prims.data()));
    cl::Buffer pts(ctx, ro, points.size() * sizeof(float), const_cast<float*>(points.data()));
    cl::Buffer rows(ctx, ro, n * sizeof(uint32_t), const_cast<uint32_t*>(pr.rows.data()));
    cl::Buffer begin(ctx, ro, pr.begin.size() * sizeof(uint32_t), const_cast<uint32_t*>(pr.begin.data()));
    cl::Buffer list(ctx, ro, pr.list.size() * sizeof(uint32_t), const_cast<uint32_t*>(pr.list.data()));
    cl::Buffer res(ctx, CL_MEM_WRITE_ONLY, n * sizeof(float));
    const size_t local = 64;
    Launch<sig::eval_pcm_excess> k(rt.program());
    k(cl::EnqueueArgs(q, cl::NDRange((n + local - 1) / local * local), cl::NDRange(local)), prims, pts, rows, begin,
      list, cl_uint(n), res);
    q.enqueueReadBuffer(res, CL_TRUE, 0, n * sizeof(float), out.data());
    return out;
}

std::vector<float> pcm_excess_host(const model::FieldProgram& prog, const std::vector<float>& points) {
    const size_t n = points.size() / 3;
    std::vector<float> out(n, 0.0f);
    const PcmRows pr = pcm_rows(prog, points);
    for (size_t i = 0; i < n; ++i) {
        float d = 0;
        for (uint32_t k = pr.begin[pr.rows[i]]; k < pr.begin[pr.rows[i] + 1]; ++k)
            d += kern::term_pcm_excess(points[3 * i], points[3 * i + 1], points[3 * i + 2],
                                       prog.prims.data() + size_t(pr.list[k]) * CM_PRIM_STRIDE);
        out[i] = d;
    }
    return out;
}

}  // namespace cambium::compute

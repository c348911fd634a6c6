#include "compute/sparse_field.hpp"
#include "core/timing.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>

#include <sys/mman.h>
#include <stdexcept>

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include "compute/launch.hpp"
#include "kernels/field_host.h"

namespace cambium::compute {

namespace {
using clock_type = std::chrono::steady_clock;
constexpr int32_t kKeyBias = 1 << 20;
constexpr double kMargin = 1.25;  // voxels of growth around each brick for the bounds

struct Pair {
    uint64_t key;
    uint32_t prim;
    uint32_t slot;  // what the brick lists: the term's slot, or a reduced form of it
    float upper;    // upper bound of this primitive's field over the grown brick
    float lower;    // lower bound
    bool operator<(const Pair& o) const { return key != o.key ? key < o.key : prim < o.prim; }
};
}  // namespace

AlignedFloats::AlignedFloats(size_t n) : n_(n) {
    if (n == 0) return;
    // 2 MiB alignment and MADV_HUGEPAGE: first-touch page faults are the dominant cost
    // of large fresh buffers on the VMs this runs on (see core/process_tuning.hpp).
    constexpr size_t kHuge = size_t(2) << 20;
    const size_t align = n * sizeof(float) >= kHuge ? kHuge : 4096;
    const size_t bytes = ((n * sizeof(float) + align - 1) / align) * align;
    p_ = static_cast<float*>(std::aligned_alloc(align, bytes));
    if (!p_) throw std::bad_alloc();
    if (align == kHuge) ::madvise(p_, bytes, MADV_HUGEPAGE);  // advisory; failure is harmless
}
AlignedFloats::AlignedFloats(AlignedFloats&& o) noexcept : p_(o.p_), n_(o.n_) { o.p_ = nullptr; o.n_ = 0; }
AlignedFloats& AlignedFloats::operator=(AlignedFloats&& o) noexcept {
    if (this != &o) { std::free(p_); p_ = o.p_; n_ = o.n_; o.p_ = nullptr; o.n_ = 0; }
    return *this;
}
AlignedFloats::~AlignedFloats() { std::free(p_); }

uint64_t brick_key(int32_t bx, int32_t by, int32_t bz) {
    return (uint64_t(uint32_t(bx + kKeyBias)) << 42) | (uint64_t(uint32_t(by + kKeyBias)) << 21) |
           uint64_t(uint32_t(bz + kKeyBias));
}
Coord brick_origin(uint64_t key) {
    const int32_t bx = int32_t((key >> 42) & 0x1FFFFF) - kKeyBias;
    const int32_t by = int32_t((key >> 21) & 0x1FFFFF) - kKeyBias;
    const int32_t bz = int32_t(key & 0x1FFFFF) - kKeyBias;
    return {bx * CM_BRICK, by * CM_BRICK, bz * CM_BRICK};
}

namespace {

// 1. Spatial index: every (brick, term) pair where the term can matter on the grown brick
//    (voxels [-kMargin, 7 + kMargin] around the brick's own 0..7), with bounds of its
//    value there; sorted by brick, then term.
std::vector<Pair> brick_term_pairs(const model::FieldProgram& prog, double h, double band, bool dist) {
    const double B = CM_BRICK;
    const double half_span = (0.5 * (B - 1) + kMargin) * h;
    const double rho = std::sqrt(3.0) * half_span;
    tbb::enumerable_thread_specific<std::vector<Pair>> local_pairs;
    tbb::parallel_for(tbb::blocked_range<size_t>(0, prog.size(), 16), [&](const tbb::blocked_range<size_t>& r) {
        auto& out = local_pairs.local();
        for (size_t i = r.begin(); i != r.end(); ++i) {
            model::Point mn, mx;
            model::term_box(prog, i, band, mn, mx);
            int32_t lo[3], hi[3];
            for (int k = 0; k < 3; ++k) {
                // brick b's grown extent is [(8b - m) h, (8b + 7 + m) h]
                lo[k] = int32_t(std::floor((mn[k] / h - (B - 1) - kMargin) / B));
                hi[k] = int32_t(std::floor((mx[k] / h + kMargin) / B));
            }
            for (int32_t bx = lo[0]; bx <= hi[0]; ++bx)
                for (int32_t by = lo[1]; by <= hi[1]; ++by)
                    for (int32_t bz = lo[2]; bz <= hi[2]; ++bz) {
                        const model::Point c{(bx * B + 0.5 * (B - 1)) * h, (by * B + 0.5 * (B - 1)) * h,
                                             (bz * B + 0.5 * (B - 1)) * h};
                        uint32_t slot;
                        const auto [lower, upper] = model::term_bounds(prog, i, c, rho, &slot);
                        // summed terms: skip only where the term is exactly zero (negative
                        // fields have upper <= 0 and still matter)
                        if (dist ? !(lower < band) : (upper == 0.0 && lower == 0.0)) continue;
                        if (slot == model::kNoSlot) continue;  // exactly zero on this brick
                        out.push_back({brick_key(bx, by, bz), uint32_t(i), slot, float(upper), float(lower)});
                    }
        }
    });
    std::vector<Pair> pairs;
    size_t n = 0;
    for (auto& v : local_pairs) n += v.size();
    pairs.reserve(n);
    for (auto& v : local_pairs) {
        pairs.insert(pairs.end(), v.begin(), v.end());
        std::vector<Pair>().swap(v);
    }
    tbb::parallel_sort(pairs.begin(), pairs.end());
    return pairs;
}

// 2. Classification of each candidate brick from its terms' bounds (sorted pairs): outside
//    (counted), inside (listed) or evaluated (listed with its row of term slots).
void classify_bricks(const model::FieldProgram& prog, bool dist, const std::vector<Pair>& pairs, SparseField& sf) {
    const double iso = CM_ISO;
    sf.row_begin.push_back(0);
    for (size_t s = 0; s < pairs.size();) {
        size_t e = s;
        double upper = 0, lower = 0;
        if (dist) {
            upper = INFINITY;
            lower = INFINITY;
            while (e < pairs.size() && pairs[e].key == pairs[s].key) {
                upper = std::min(upper, double(pairs[e].upper));
                lower = std::min(lower, double(pairs[e].lower));
                ++e;
            }
        } else {
            while (e < pairs.size() && pairs[e].key == pairs[s].key) {
                upper += pairs[e].upper;
                lower += pairs[e].lower;  // negative-field terms pull it down
                ++e;
            }
        }
        ++sf.stats.candidate_bricks;
        const bool outside = dist ? lower > 0 : upper < iso;
        const bool inside = dist ? upper < 0 : lower >= iso;
        if (outside) {
            ++sf.stats.outside_bricks;
        } else if (inside) {
            sf.inside_origins.push_back(brick_origin(pairs[s].key));
        } else {
            sf.eval_origins.push_back(brick_origin(pairs[s].key));
            sf.eval_keys.push_back(pairs[s].key);
            for (size_t k = s; k < e; ++k)
                if (!dist || double(pairs[k].lower) <= upper) {
                    sf.row_list.push_back(pairs[k].slot);
                    if (pairs[k].slot != prog.bounds[pairs[k].prim].slot) ++sf.stats.reduced_pairs;
                }
            sf.row_begin.push_back(uint32_t(sf.row_list.size()));
        }
        s = e;
    }
}

// 3. Device evaluation of the evaluated bricks into sf.values, in chunks of
//    opt.chunk_bricks (progress reported after each when asked).
void evaluate_bricks_on_device(const Runtime& rt, const model::FieldProgram& prog, double h, const EvalOptions& opt,
                               SparseField& sf) {
    const size_t nb = sf.eval_origins.size();
    const size_t per = CM_BRICK * CM_BRICK * CM_BRICK;
    sf.values = AlignedFloats(nb * per);
    if (nb == 0) return;
    const cl::Context& ctx = rt.context();
    cl::CommandQueue q(ctx, rt.device());
    Launch<sig::eval_bricks> eval_bricks(rt.program());
    std::vector<cl_int4> origins(nb);
    for (size_t b = 0; b < nb; ++b) origins[b] = cl_int4{{sf.eval_origins[b][0], sf.eval_origins[b][1], sf.eval_origins[b][2], 0}};
    auto ro = CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR;
    cl::Buffer d_prims(ctx, ro, prog.prims.size() * sizeof(float), const_cast<float*>(prog.prims.data()));
    cl::Buffer d_orig(ctx, ro, nb * sizeof(cl_int4), origins.data());
    cl::Buffer d_begin(ctx, ro, sf.row_begin.size() * sizeof(uint32_t), sf.row_begin.data());
    cl::Buffer d_list(ctx, ro, std::max<size_t>(1, sf.row_list.size()) * sizeof(uint32_t),
                      sf.row_list.empty() ? nullptr : sf.row_list.data());
    cl::Buffer d_out(ctx, CL_MEM_WRITE_ONLY | CL_MEM_USE_HOST_PTR, nb * per * sizeof(float), sf.values.data());
    const size_t local = std::max<size_t>(1, opt.local_size);
    for (size_t b0 = 0; b0 < nb; b0 += opt.chunk_bricks) {
        const size_t cnt = std::min(opt.chunk_bricks, nb - b0);
        // The chunk's brick range travels as the global offset (sub-buffers would
        // need device-aligned offsets).
        const size_t items = ((cnt + local - 1) / local) * local;
        eval_bricks(cl::EnqueueArgs(q, cl::NDRange(b0), cl::NDRange(items), cl::NDRange(local)), d_prims, d_orig,
                    d_begin, d_list, cl_float(h), cl_uint(nb), cl_uint(sf.combine), sf.band, d_out,
                    cl_uint(opt.step_culling ? 1 : 0));
        if (opt.progress) {
            q.finish();
            opt.progress(double(b0 + cnt) / double(nb));
        }
    }
    // Map to make the results visible in the host buffer (no copy on CPU devices).
    void* mapped = q.enqueueMapBuffer(d_out, CL_TRUE, CL_MAP_READ, 0, nb * per * sizeof(float));
    if (mapped != sf.values.data()) std::memcpy(sf.values.data(), mapped, nb * per * sizeof(float));
    q.enqueueUnmapMemObject(d_out, mapped);
    q.finish();
}

}  // namespace

SparseField evaluate(const Runtime& rt, const model::FieldProgram& prog, double h, const EvalOptions& opt) {
    model::check_program(prog);
    SparseField sf;
    sf.voxel = h;
    sf.combine = prog.combine;
    const bool dist = prog.is_distance();
    const double band = dist ? kBandVoxels * h : 0.0;
    if (dist) {
        sf.band = float(band);
        sf.outside_value = float(band);
        sf.inside_value = -float(band);
    }

    auto t0 = clock_type::now();
    std::vector<Pair> pairs = brick_term_pairs(prog, h, band, dist);
    sf.stats.index_ms = ms_since(t0);

    t0 = clock_type::now();
    classify_bricks(prog, dist, pairs, sf);
    std::vector<Pair>().swap(pairs);
    sf.stats.inside_bricks = sf.inside_origins.size();
    sf.stats.evaluated_bricks = sf.eval_origins.size();
    sf.stats.brick_prim_pairs = sf.row_list.size();
    sf.stats.prim_evals = double(sf.row_list.size()) * CM_BRICK * CM_BRICK * CM_BRICK;
    sf.stats.classify_ms = ms_since(t0);

    t0 = clock_type::now();
    evaluate_bricks_on_device(rt, prog, h, opt, sf);
    sf.stats.kernel_ms = ms_since(t0);
    return sf;
}

void evaluate_brick_host(const model::FieldProgram& prog, const SparseField& sf, size_t b, float* out) {
    const Coord o = sf.eval_origins[b];
    const float h = float(sf.voxel);
    for (int x = 0; x < CM_BRICK; ++x)
        for (int y = 0; y < CM_BRICK; ++y)
            for (int z = 0; z < CM_BRICK; ++z) {
                out[(x << 6) | (y << 3) | z] =
                    kern::program_field(float(o[0] + x) * h, float(o[1] + y) * h, float(o[2] + z) * h, prog.prims.data(),
                                        sf.row_list.data(), sf.row_begin[b], sf.row_begin[b + 1], sf.combine, sf.band);
            }
}

namespace {
// Row of an evaluated brick within one voxel of each point: the bricks of the floor and
// ceil voxel along each axis.
std::vector<uint32_t> rows_for_points(const SparseField& sf, const std::vector<float>& points, const char* what) {
    const size_t n = points.size() / 3;
    std::vector<uint32_t> row(n);
    if (n == 0) return row;
    if (sf.eval_keys.empty()) throw std::logic_error(std::string(what) + ": field has no evaluated bricks");
    const double h = sf.voxel;
    auto find = [&](uint64_t key) -> int64_t {
        auto it = std::lower_bound(sf.eval_keys.begin(), sf.eval_keys.end(), key);
        return (it != sf.eval_keys.end() && *it == key) ? int64_t(it - sf.eval_keys.begin()) : -1;
    };
    auto floordiv = [](int64_t a) { return int32_t(a >= 0 ? a / CM_BRICK : -((-a + CM_BRICK - 1) / CM_BRICK)); };
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 4096), [&](const tbb::blocked_range<size_t>& r) {
        for (size_t i = r.begin(); i != r.end(); ++i) {
            int64_t v0[3], v1[3];
            for (int k = 0; k < 3; ++k) {
                const double u = double(points[3 * i + k]) / h;
                v0[k] = int64_t(std::floor(u));
                v1[k] = int64_t(std::ceil(u));
            }
            int64_t found = -1;
            for (int c = 0; c < 8 && found < 0; ++c) {
                const int32_t bx = floordiv((c & 1) ? v1[0] : v0[0]);
                const int32_t by = floordiv((c & 2) ? v1[1] : v0[1]);
                const int32_t bz = floordiv((c & 4) ? v1[2] : v0[2]);
                found = find(brick_key(bx, by, bz));
            }
            if (found < 0)
                throw std::logic_error(std::string(what) + ": point " + std::to_string(i) +
                                       " is not within a voxel of an evaluated brick");
            row[i] = uint32_t(found);
        }
    });
    return row;
}
}  // namespace

namespace {
// The buffers of a per-point kernel (the gradient and texture kernels): the program, the
// points, each point's row and the rows' lists, and n_out floats of output.
struct PointKernel {
    cl::CommandQueue q;
    cl::Buffer prims, points, rows, begin, list, out;
    size_t n = 0, n_out = 0;

    PointKernel(const Runtime& rt, const model::FieldProgram& prog, const SparseField& sf,
                const std::vector<float>& pts, const std::vector<uint32_t>& row, size_t n_out_)
        : q(rt.context(), rt.device()), n(pts.size() / 3), n_out(n_out_) {
        const cl::Context& ctx = rt.context();
        auto ro = CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR;
        prims = cl::Buffer(ctx, ro, prog.prims.size() * sizeof(float), const_cast<float*>(prog.prims.data()));
        points = cl::Buffer(ctx, ro, pts.size() * sizeof(float), const_cast<float*>(pts.data()));
        rows = cl::Buffer(ctx, ro, n * sizeof(uint32_t), const_cast<uint32_t*>(row.data()));
        begin = cl::Buffer(ctx, ro, sf.row_begin.size() * sizeof(uint32_t), const_cast<uint32_t*>(sf.row_begin.data()));
        list = cl::Buffer(ctx, ro, std::max<size_t>(1, sf.row_list.size()) * sizeof(uint32_t),
                          const_cast<uint32_t*>(sf.row_list.data()));
        out = cl::Buffer(ctx, CL_MEM_WRITE_ONLY, n_out * sizeof(float));
    }
    // One work-item per point, in work-groups of 64.
    cl::EnqueueArgs range() {
        const size_t local = 64;
        return cl::EnqueueArgs(q, cl::NDRange((n + local - 1) / local * local), cl::NDRange(local));
    }
    std::vector<float> read() {
        std::vector<float> o(n_out);
        q.enqueueReadBuffer(out, CL_TRUE, 0, o.size() * sizeof(float), o.data());
        return o;
    }
};
}  // namespace

std::vector<float> texcoords(const Runtime& rt, const model::FieldProgram& prog, const SparseField& sf,
                             const std::vector<float>& points) {
    const size_t n = points.size() / 3;
    if (n == 0) return {};
    const std::vector<uint32_t> row = rows_for_points(sf, points, "texcoords");
    PointKernel pk(rt, prog, sf, points, row, 2 * n);
    Launch<sig::eval_texcoords> eval_texcoords(rt.program());
    eval_texcoords(pk.range(), pk.prims, pk.points, pk.rows, pk.begin, pk.list, cl_uint(n), pk.out);
    return pk.read();
}

void texcoords_host(const model::FieldProgram& prog, const SparseField& sf, const std::vector<float>& points,
                    std::vector<float>& out) {
    const size_t n = points.size() / 3;
    out.assign(2 * n, 0.0f);
    if (n == 0) return;
    const std::vector<uint32_t> row = rows_for_points(sf, points, "texcoords_host");
    for (size_t i = 0; i < n; ++i) {
        float wc = 0, ws = 0, wv = 0, w = 0;
        for (uint32_t k = sf.row_begin[row[i]]; k < sf.row_begin[row[i] + 1]; ++k)
            kern::term_uv_acc(points[3 * i], points[3 * i + 1], points[3 * i + 2],
                              prog.prims.data() + size_t(sf.row_list[k]) * CM_PRIM_STRIDE, &wc, &ws, &wv, &w);
        const float u = std::atan2(ws, wc) * 0.15915494309189535f + 0.5f;
        out[2 * i] = u >= 1.0f ? 0.0f : u;
        out[2 * i + 1] = w > 0 ? wv / w : 0.0f;
    }
}

std::vector<float> gradients(const Runtime& rt, const model::FieldProgram& prog, const SparseField& sf,
                             const std::vector<float>& points, double eps) {
    const size_t n = points.size() / 3;
    if (n == 0) return std::vector<float>(points.size());
    const std::vector<uint32_t> row = rows_for_points(sf, points, "gradients");
    PointKernel pk(rt, prog, sf, points, row, points.size());
    Launch<sig::eval_gradients> eval_gradients(rt.program());
    eval_gradients(pk.range(), pk.prims, pk.points, pk.rows, pk.begin, pk.list, cl_float(eps), cl_uint(n),
                   cl_uint(sf.combine), sf.band, pk.out);
    return pk.read();
}

}  // namespace cambium::compute

#include "flow/flow.hpp"

#include <algorithm>
#include <cassert>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <unordered_set>

#include "compute/launch.hpp"
#include "flow/flow_host.hpp"

namespace cambium::flow {

namespace {

using V3 = std::array<double, 3>;
using clock_type = std::chrono::steady_clock;

V3 sub(const V3& a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
double norm(const V3& a) { return std::sqrt(dot(a, a)); }
V3 cross(const V3& a, const V3& b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
V3 scaled(const V3& a, double s) { return {a[0] * s, a[1] * s, a[2] * s}; }
V3 unit(const V3& a) {
    const double n = norm(a);
    return n > 0 ? scaled(a, 1 / n) : V3{0, 0, 1};
}

// Axial parameter of p on internode n (unclamped).
double axial(const Internode& n, const V3& p) {
    const V3 ax = sub(n.end, n.start);
    const double l2 = dot(ax, ax);
    return l2 > 0 ? dot(sub(p, n.start), ax) / l2 : 0;
}

// Distance from p to internode n's skeletal segment: the particle belongs to the nearest
// axis (the skeleton's Voronoi partition), which near a junction gives the child the part
// of the parent's surface around the child's base, so a ring that rises past a branch
// wraps round it and its two ends there meet above it, where Table 1 cuts it.
double skeleton_metric(const Internode& n, const V3& p) {
    const double t = std::clamp(axial(n, p), 0.0, 1.0);
    const V3 ax = sub(n.end, n.start);
    const V3 c{n.start[0] + t * ax[0], n.start[1] + t * ax[1], n.start[2] + t * ax[2]};
    return norm(sub(p, c));
}

uint64_t cell_key(int64_t i, int64_t j, int64_t k) {
    auto w = [](int64_t v) { return uint64_t(std::clamp<int64_t>(v + (1 << 20), 0, (1 << 21) - 1)); };
    return (w(i) << 42) | (w(j) << 21) | w(k);
}

struct Particle {
    std::array<float, 4> x{}, v{};
    uint32_t prev = 0, next = 0;
    int32_t node = 0, limb = 0;
    uint32_t loop = 0;
    uint32_t id = 0;  // trail index
    double arc = 0;   // v
    float u0 = 0;     // u: birth parameter, then carried (see TrailPoint::u)
    bool fresh = true;  // inserted this step: no drift measured yet, birth point pending
    bool dead = false;
    bool lost = false;       // off the surface: removed before the next step
    size_t good_points = 0;  // trail points verified on the surface (by the next step's drift)
};

V3 pos3(const Particle& p) { return {p.x[0], p.x[1], p.x[2]}; }

double dist2(const Particle& a, const Particle& b) {
    double s = 0;
    for (int k = 0; k < 3; ++k) s += double(a.x[k] - b.x[k]) * double(a.x[k] - b.x[k]);
    return s;
}

// A link whose forward step in u (mod 1) exceeds this is a loop's seam (a link's step is
// at most max_link / (2 pi r_root) ~ 0.05 on the root's ring, and shrinks upwards).
constexpr float kSeamGap = 0.25f;

// Most particles a loop may hold, in multiples of what a loop hugging its widest internode
// can hold after merging (2 pi r / min_link): the guard against the runaway in which a
// chain caught between two limbs whose surfaces touch (crossing branches of a crown)
// splits without end (FlowStats::loop_cap_hits).
constexpr double kLoopCap = 4.0;

// Circular mean of two parameters in [0, 1).
float circular_mid(float a, float b) {
    float d = b - a;
    if (d > 0.5f) d -= 1;
    if (d < -0.5f) d += 1;
    float m = a + 0.5f * d;
    if (m < 0) m += 1;
    if (m >= 1) m -= 1;
    return m;
}

// OpenCL buffers of the particle state, grown as needed.
class Device {
   public:
    Device(const compute::Runtime& rt, const model::FieldProgram& prog, const TermCells& cells,
           const std::vector<float>& segs, const std::array<float, 8>& fp, uint32_t combine)
        : rt_(rt), q_(rt.context(), rt.device()), flow_step_(rt.flow_program()), combine_(combine) {
        auto ro = [&](const void* p, size_t bytes) {
            return cl::Buffer(rt.context(), CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR, std::max<size_t>(bytes, 16),
                              const_cast<void*>(p));
        };
        static const float zero[4] = {};
        prims_ = prog.prims.empty() ? ro(zero, 16) : ro(prog.prims.data(), prog.prims.size() * 4);
        begin_ = ro(cells.begin.data(), cells.begin.size() * 4);
        list_ = cells.list.empty() ? ro(zero, 16) : ro(cells.list.data(), cells.list.size() * 4);
        segs_ = ro(segs.data(), segs.size() * 4);
        fp_ = ro(fp.data(), fp.size() * 4);
    }

    // One step of n particles (flow_step_packed): in = state (pos | vel, 4 floats each) and
    // idx (prev | next | seg | rows); out = pos | vel | drift (2 floats each). One write of
    // each, one read.
    void step(size_t n, const std::vector<float>& state, const std::vector<uint32_t>& idx, std::vector<float>& out) {
        reserve(n);
        q_.enqueueWriteBuffer(state_buf_, CL_FALSE, 0, n * 32, state.data());
        q_.enqueueWriteBuffer(idx_buf_, CL_FALSE, 0, n * 16, idx.data());
        const size_t global = (n + 15) / 16 * 16;
        flow_step_(cl::EnqueueArgs(q_, cl::NDRange(global), cl::NDRange(16)), prims_, begin_, list_, state_buf_, idx_buf_,
                   segs_, cl_uint(n), cl_uint(combine_), fp_, out_buf_);
        out.resize(10 * n);
        q_.enqueueReadBuffer(out_buf_, CL_TRUE, 0, n * 40, out.data());
    }

   private:
    void reserve(size_t n) {
        if (n <= cap_) return;
        cap_ = std::max<size_t>(n + n / 2, 256);
        auto rw = [&](size_t bytes) { return cl::Buffer(rt_.context(), CL_MEM_READ_WRITE, bytes); };
        state_buf_ = rw(cap_ * 32);
        idx_buf_ = rw(cap_ * 16);
        out_buf_ = rw(cap_ * 40);
    }

    const compute::Runtime& rt_;
    cl::CommandQueue q_;
    compute::Launch<compute::sig::flow_step_packed> flow_step_;
    uint32_t combine_;
    size_t cap_ = 0;
    cl::Buffer prims_, begin_, list_, segs_, fp_;
    cl::Buffer state_buf_, idx_buf_, out_buf_;
};

class Simulation {
   public:
    Simulation(const compute::Runtime& rt, const model::FieldProgram& prog, const Skeleton& sk, const FlowParams& p)
        : prog_(prog), sk_(sk), p_(p), nodes_(sk.internodes()) {
        scale_ = p.scale > 0 ? p.scale : default_scale(sk);
        res_.stats.scale = scale_;
        limbs_ = limbs(sk);
        max_link_ = p.max_link * scale_;
        min_link_ = p.min_link * scale_;
        fp_ = kernel_params(p, scale_);
        // Cells twice the longest link; a particle moves far less than max_link per step
        // (2 scale / s * 0.01 s), so the lists cover it for the whole step.
        cells_ = index_terms(prog, 2 * max_link_, max_link_, fp_[CM_FLOW_BAND]);
        // The beam's segments: one per internode, its chord; a bent internode (the model's
        // Barr bend, FlowParams::axes) gets kBentPieces chords of its arc, and a particle's
        // beam goes to the nearest of them (sub_of), as does its assignment (metric).
        seg_begin_.assign(nodes_.size() + 1, 0);
        for (size_t i = 0; i < nodes_.size(); ++i) {
            const bool bent = i < p.axes.size() && p.axes[i].bent;
            const int pieces = bent ? kBentPieces : 1;
            seg_begin_[i + 1] = seg_begin_[i] + uint32_t(pieces);
            for (int j = 0; j < pieces; ++j) {
                const double f0 = double(j) / pieces, f1 = double(j + 1) / pieces;
                V3 a = nodes_[i].start, b = nodes_[i].end;
                if (bent) {
                    const auto pa = p.axes[i].point(f0), pb = p.axes[i].point(f1);
                    a = {pa[0], pa[1], pa[2]};
                    b = {pb[0], pb[1], pb[2]};
                }
                for (int k = 0; k < 3; ++k) segs_.push_back(float(a[k]));
                segs_.push_back(0.0f);
                for (int k = 0; k < 3; ++k) segs_.push_back(float(b[k]));
                segs_.push_back(0.0f);
            }
        }
        // Candidate internodes for reassignment: itself, parent, children, siblings.
        cand_.resize(nodes_.size());
        for (size_t i = 0; i < nodes_.size(); ++i) {
            auto& c = cand_[i];
            c.push_back(uint32_t(i));
            for (uint32_t ch : nodes_[i].children) c.push_back(ch);
            if (nodes_[i].parent >= 0) {
                c.push_back(uint32_t(nodes_[i].parent));
                for (uint32_t s : nodes_[nodes_[i].parent].children)
                    if (s != i) c.push_back(s);
            }
        }
        reached_.assign(limbs_.terminal.size(), false);
        res_.stats.limb_peak.assign(limbs_.terminal.size(), 0);
        depth_.assign(nodes_.size(), 0.0);
        for (size_t i = 0; i < nodes_.size(); ++i) {  // parents before children? not guaranteed: walk up
            double d = 0;
            for (int32_t j = nodes_[i].parent, c = int32_t(i); j >= 0; c = j, j = nodes_[j].parent)
                d += nodes_[c].parent_t * nodes_[j].length();
            depth_[i] = d;
        }
        // Child limbs of each limb, by the skeleton distance of their base, with the point
        // where a ring fed to them starts: clear of the parent's surface and in the child's
        // own Voronoi cell, (r_parent + 2 r_child) / sin(angle) along the child's axis
        // (at most half its first internode).
        const size_t nl = limbs_.first.size();
        child_limbs_.resize(nl);
        limb_nodes_.resize(nl);
        wanted_.assign(nl, false);
        rings_.assign(nl, 0);
        base_t_.assign(nl, 0.0);
        best_prog_.assign(nl, 0.0);
        arc_.assign(nl, 0.0);
        ring_at_.assign(nl, 0.0);
        on_limb_.assign(nl, 0);
        for (size_t l = 0; l < nl; ++l) {
            for (uint32_t j = limbs_.first[l];;) {
                limb_nodes_[l].push_back(j);
                int64_t nx = -1;
                for (uint32_t c : nodes_[j].children)
                    if (limbs_.limb_of[c] == int32_t(l)) nx = c;
                if (nx < 0) break;
                j = uint32_t(nx);
            }
            const uint32_t f = limbs_.first[l];
            if (nodes_[f].parent < 0) continue;
            const Internode& par = nodes_[nodes_[f].parent];
            const Internode& ch = nodes_[f];
            const double rp = par.base_radius + ch.parent_t * (par.tip_radius - par.base_radius);
            const double cosa = std::clamp(dot(unit(sub(par.end, par.start)), unit(sub(ch.end, ch.start))), -1.0, 1.0);
            const double sina = std::max(std::sqrt(1 - cosa * cosa), 0.2);
            const double len = ch.length();
            const double t = len > 0 ? std::min((rp + 2 * ch.base_radius) / sina / len, 0.5) : 0;
            base_t_[l] = t;
            child_limbs_[size_t(limbs_.limb_of[nodes_[f].parent])].push_back({depth_[f], t * len, int32_t(l)});
        }
        for (auto& v : child_limbs_)
            std::stable_sort(v.begin(), v.end(),
                             [](const ChildLimb& a, const ChildLimb& b) { return a.junction < b.junction; });
        wanted_[0] = true;
        rings_[0] = 1;  // the root's ring (seed_ring)
        ring_at_[0] = std::min(p.start_height * scale_, 0.25 * nodes_[sk.root()].length());
        device_ = std::make_unique<Device>(rt, prog, cells_, segs_, fp_, prog.combine);
    }

    FlowResult run() {
        const auto t0 = clock_type::now();
        seed_ring();
        // flow_step_packed's layout: state = pos | vel, idx = prev | next | seg | rows,
        // out = pos | vel | drift
        std::vector<float> state, out;
        std::vector<uint32_t> idx;
        size_t step = 0;
        while (!ps_.empty()) {
            throw_if_cancelled(p_.cancelled);
            if (step >= p_.max_steps) {
                res_.stats.step_limit_hit = true;
                break;
            }
            const size_t n = ps_.size();
            state.resize(8 * n);
            idx.resize(4 * n);
            for (size_t i = 0; i < n; ++i) {
                const Particle& q = ps_[i];
                std::copy(q.x.begin(), q.x.end(), state.begin() + long(4 * i));
                std::copy(q.v.begin(), q.v.end(), state.begin() + long(4 * (n + i)));
                idx[i] = q.prev;
                idx[n + i] = q.next;
                idx[2 * n + i] = sub_of(q);
                idx[3 * n + i] = cells_.row(q.x[0], q.x[1], q.x[2]);
            }
            const auto tk = clock_type::now();
            device_->step(n, state, idx, out);
            const float* pos_out = out.data();
            const float* vel_out = out.data() + 4 * n;
            const float* drift = out.data() + 8 * n;
            res_.stats.kernel_seconds += std::chrono::duration<double>(clock_type::now() - tk).count();
            res_.stats.particle_steps += double(n);
            for (size_t i = 0; i < n; ++i) {
                Particle& q = ps_[i];
                // a particle the projection has lost (off the surface by more than a
                // quarter of the shortest link, or where the field is flat) leaves its loop
                if (!(drift[2 * i + 1] > 0) || std::fabs(drift[2 * i]) > 0.25 * min_link_ * drift[2 * i + 1]) {
                    q.lost = true;
                    if (p_.trails) res_.trails[q.id].points.resize(q.good_points);
                    continue;
                }
                if (p_.trails) q.good_points = res_.trails[q.id].points.size();  // all on the surface
                if (!q.fresh) {
                    const double f = std::fabs(drift[2 * i]);
                    res_.stats.max_drift = std::max(res_.stats.max_drift, f);
                    if (drift[2 * i + 1] > 0)
                        res_.stats.max_drift_distance = std::max(res_.stats.max_drift_distance, f / drift[2 * i + 1]);
                }
                double d = 0;
                for (int k = 0; k < 3; ++k) {
                    d += double(pos_out[4 * i + k] - q.x[k]) * double(pos_out[4 * i + k] - q.x[k]);
                    q.x[k] = pos_out[4 * i + k];
                    q.v[k] = vel_out[4 * i + k];
                }
                q.arc += std::sqrt(d);
                if (q.limb != 0) res_.stats.lateral_trail_length += std::sqrt(d);
            }
            ++step;
            res_.stats.steps = step;
            step_ = step;
            topology(step);
        }
        for (size_t i = 0; i < ps_.size(); ++i) end_trail(ps_[i], false);
        ps_.clear();
        res_.stats.tips_total = limbs_.terminal.size();
        // A tip whose end lies within the tip radius of a reached tip's end shares that
        // tip's cap (one surface round two almost coincident axes): reached too, counted in
        // tips_shared.
        std::vector<bool> reached = reached_;
        for (size_t l = 0; l < reached_.size(); ++l) {
            if (reached_[l]) continue;
            const Internode& a = nodes_[limbs_.terminal[l]];
            for (size_t m = 0; m < reached_.size() && !reached[l]; ++m) {
                if (!reached_[m]) continue;
                const Internode& b = nodes_[limbs_.terminal[m]];
                if (norm(sub(a.end, b.end)) <= std::max(a.tip_radius, b.tip_radius)) {
                    reached[l] = true;
                    ++res_.stats.tips_shared;
                }
            }
        }
        for (size_t l = 0; l < reached.size(); ++l) {
            if (reached[l])
                ++res_.stats.tips_reached;
            else
                res_.stats.unreached_tips.push_back(nodes_[limbs_.terminal[l]].id);
        }
        res_.stats.crossings_per_m = res_.stats.lateral_trail_length > 0
                                         ? double(res_.stats.lateral_crossings) / res_.stats.lateral_trail_length
                                         : 0.0;
        res_.stats.seconds = std::chrono::duration<double>(clock_type::now() - t0).count();
        return std::move(res_);
    }

   private:
    // Distance from p to internode i's axis: its chord, or the nearest piece of its arc.
    double metric(uint32_t i, const V3& p) const {
        if (seg_begin_[i + 1] - seg_begin_[i] == 1) return skeleton_metric(nodes_[i], p);
        double best = 1e300;
        for (uint32_t s = seg_begin_[i]; s < seg_begin_[i + 1]; ++s) best = std::min(best, seg_distance(s, p));
        return best;
    }

    double seg_distance(uint32_t s, const V3& p) const {
        const float* S = &segs_[8 * size_t(s)];
        const V3 a{S[0], S[1], S[2]}, b{S[4], S[5], S[6]};
        const V3 ab = sub(b, a);
        const double l2 = dot(ab, ab);
        const double t = l2 > 0 ? std::clamp(dot(sub(p, a), ab) / l2, 0.0, 1.0) : 0.0;
        return norm(sub(p, V3{a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]}));
    }

    // The beam's segment of particle q: the nearest piece of its internode's axis.
    uint32_t sub_of(const Particle& q) const {
        const uint32_t i = uint32_t(q.node);
        uint32_t best = seg_begin_[i];
        if (seg_begin_[i + 1] - best == 1) return best;
        double bd = 1e300;
        const V3 x = pos3(q);
        for (uint32_t s = seg_begin_[i]; s < seg_begin_[i + 1]; ++s) {
            const double d = seg_distance(s, x);
            if (d < bd) {
                bd = d;
                best = s;
            }
        }
        return best;
    }

    // ---- particles and trails ----
    Particle make_particle() {
        Particle q;
        q.id = uint32_t(res_.stats.particles_total++);
        if (p_.trails) res_.trails.emplace_back();
        return q;
    }

    void record(const Particle& q) {
        if (!p_.trails) return;
        Trail& t = res_.trails[q.id];
        t.particle = q.id;
        t.u0 = q.u0;
        t.points.push_back({q.x[0], q.x[1], q.x[2], q.u0, float(q.arc), q.loop});
    }

    void end_trail(const Particle& q, bool at_tip) {
        if (!p_.trails) return;
        record(q);
        res_.trails[q.id].reached_tip = at_tip;
    }

    // Projects x onto the surface with the host reference; true when it converged.
    bool project(std::array<float, 4>& x) {
        float y[3] = {x[0], x[1], x[2]};
        bool ok = false;
        for (int round = 0; round < 4 && !ok; ++round) {
            const uint32_t r = cells_.row(y[0], y[1], y[2]);
            float g[3];
            const float f = kern::flow_project_point(y, prog_.prims.data(), cells_.list.data(), cells_.begin[r],
                                                     cells_.begin[r + 1], prog_.combine, fp_.data(), g);
            const float gn = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
            ok = gn > 0 && std::fabs(f) / gn < 1e-4 * scale_;
        }
        x = {y[0], y[1], y[2], 0};
        return ok;
    }

    // Output of the program at p (the kernels' cell lists).
    float field_at(const V3& p) const {
        const float x = float(p[0]), y = float(p[1]), z = float(p[2]);
        const uint32_t r = cells_.row(x, y, z);
        float g[3];
        return kern::flow_stencil(x, y, z, fp_[CM_FLOW_EPS], prog_.prims.data(), cells_.list.data(), cells_.begin[r],
                                  cells_.begin[r + 1], prog_.combine, fp_[CM_FLOW_BAND], g);
    }

    // The surface point on the ray c + s dir (s > 0) from an axis point c: the first sign
    // change of the output in steps of r / 4 up to 16 r, bisected, then projected.
    // Newton projection from c + r dir can overshoot a thin limb's steep summed field
    // into its flat outside (a twig's surface is ~1.2 r out and the field is flat from
    // ~2 r), which is why a ring on a thin limb is seeded this way. False when the ray
    // never leaves the inside or the result does not project.
    bool project_ray(const V3& c, const V3& dir, double r, std::array<float, 4>& x) {
        auto at = [&](double s) { return V3{c[0] + s * dir[0], c[1] + s * dir[1], c[2] + s * dir[2]}; };
        double lo = 0, hi = -1;
        if (!(field_at(c) < 0)) return false;
        for (int k = 1; k <= 64; ++k) {
            const double s = 0.25 * r * k;
            if (field_at(at(s)) >= 0) {
                hi = s;
                break;
            }
            lo = s;
        }
        if (hi < 0) return false;
        for (int it = 0; it < 30; ++it) {
            const double mid = 0.5 * (lo + hi);
            (field_at(at(mid)) < 0 ? lo : hi) = mid;
        }
        const V3 p = at(0.5 * (lo + hi));
        x = {float(p[0]), float(p[1]), float(p[2]), 0};
        return project(x);
    }

    void seed_ring() {
        const Internode& root = nodes_[sk_.root()];
        const double len = root.length();
        const double h = std::min(p_.start_height * scale_, 0.25 * len);
        const double t = len > 0 ? h / len : 0;
        u_radius_ = std::max(1e-12, root.base_radius + t * (root.tip_radius - root.base_radius));
        res_.stats.u_period = 2 * M_PI * u_radius_;
        ring(sk_.root(), t, 0.0, p_.tangential_speed, true);
        rebuild();
        births();
    }

    // A ring of particles round internode `node` at axial parameter t, ring_spacing apart
    // (at least 3), projected onto the surface, velocity initial_speed along the axis
    // (plus `tangential` around it), arc length `arc`; appended to ps_ as a new loop
    // (rebuild() orders it). Particles that do not project are left out; false (nothing
    // appended) when fewer than 3 remain.
    bool ring(uint32_t node, double t, double arc, double tangential, bool keep_all) {
        const Internode& nd = nodes_[node];
        const V3 axis = sub(nd.end, nd.start);
        const V3 d = unit(axis);
        const V3 c{nd.start[0] + t * axis[0], nd.start[1] + t * axis[1], nd.start[2] + t * axis[2]};
        const double r = nd.base_radius + t * (nd.tip_radius - nd.base_radius);
        V3 e1 = std::fabs(d[0]) < 0.9 ? V3{1, 0, 0} : V3{0, 1, 0};
        e1 = unit(sub(e1, scaled(d, dot(e1, d))));
        const V3 e2 = cross(d, e1);
        const size_t n = std::max<size_t>(3, size_t(std::ceil(2 * M_PI * r / (p_.ring_spacing * scale_))));
        std::vector<Particle> qs;
        for (size_t k = 0; k < n; ++k) {
            const double a = 2 * M_PI * double(k) / double(n);
            const V3 radial{std::cos(a) * e1[0] + std::sin(a) * e2[0], std::cos(a) * e1[1] + std::sin(a) * e2[1],
                            std::cos(a) * e1[2] + std::sin(a) * e2[2]};
            const V3 tangent = cross(d, radial);
            Particle q;
            for (int j = 0; j < 3; ++j) {
                q.x[j] = float(c[j] + r * radial[j]);
                q.v[j] = float(p_.initial_speed * scale_ * d[j] + tangential * scale_ * tangent[j]);
            }
            // the root's ring keeps every particle; a spawned one only those that project
            // (by Newton from c + r radial to within 4 r of the axis point, else found on
            // the ray from the axis: project_ray)
            if (keep_all) {
                project(q.x);
            } else if (!(project(q.x) && norm(sub(pos3(q), c)) < 4 * r) && !project_ray(c, radial, r, q.x)) {
                continue;
            }
            q.node = int32_t(node);
            q.limb = limbs_.limb_of[node];
            // u in root-ring circumferences: 0..1 round the trunk, 0..(r / r_root) round a
            // limb that gets a ring of its own, so the texture has one density everywhere
            q.u0 = float(double(k) / double(n) * std::min(1.0, r / u_radius_));
            q.arc = arc;
            qs.push_back(q);
        }
        if (qs.size() < 3) return false;
        const uint32_t loop = new_loop();
        const uint32_t base = uint32_t(ps_.size()), m = uint32_t(qs.size());
        for (uint32_t k = 0; k < m; ++k) {
            Particle q = qs[k];
            const Particle id = make_particle();
            q.id = id.id;
            q.loop = loop;
            q.prev = base + (k + m - 1) % m;
            q.next = base + (k + 1) % m;
            ps_.push_back(q);
        }
        return true;
    }

    uint32_t new_loop() {
        ++res_.stats.loops;
        return next_loop_++;
    }

    // ---- topology between steps ----
    void topology(size_t step) {
        for (uint32_t i = 0; i < ps_.size(); ++i)
            if (ps_[i].lost && !ps_[i].dead) {
                // its trail ends at its last point on the surface
                if (p_.trails) res_.trails[ps_[i].id].reached_tip = false;
                if (ps_[i].next != i) unlink_dead(i);
                ps_[i].dead = true;
                ++res_.stats.lost;
            }
        reassign();
        merge();
        split();
        relink_all();
        rebuild();
        stop_loops();
        rebuild();
        res_.stats.particles = std::max(res_.stats.particles, ps_.size());
        births();
        count_crossings();
        if (p_.trail_every > 0 && step % size_t(p_.trail_every) == 0)
            for (const Particle& q : ps_) record(q);
    }

    // FlowStats::lateral_crossings: the signed angle round the axis of a's internode from a
    // to its next b, for every link of a loop of 3 or more within one lateral limb; a link
    // whose angle changes sign within a quarter turn of 0 since the last step is a crossing.
    void count_crossings() {
        std::unordered_map<uint64_t, float> now;
        now.reserve(ps_.size());
        for (size_t i = 0; i < ps_.size();) {
            const size_t m = loop_size(uint32_t(i));
            if (m >= 3)
                for (size_t k = i; k < i + m; ++k) {
                    const Particle& a = ps_[k];
                    const Particle& b = ps_[a.next];
                    if (a.limb == 0 || b.limb != a.limb) continue;
                    const Internode& nd = nodes_[a.node];
                    const V3 d = unit(sub(nd.end, nd.start));
                    const V3 c{nd.start[0], nd.start[1], nd.start[2]};
                    V3 ra = sub(pos3(a), c), rb = sub(pos3(b), c);
                    ra = sub(ra, scaled(d, dot(ra, d)));
                    rb = sub(rb, scaled(d, dot(rb, d)));
                    const float ang = float(std::atan2(dot(d, cross(ra, rb)), dot(ra, rb)));
                    const uint64_t key = (uint64_t(a.id) << 32) | b.id;
                    now[key] = ang;
                    const auto it = link_angle_.find(key);
                    if (it != link_angle_.end() && (it->second > 0) != (ang > 0) && std::fabs(it->second) < M_PI / 2 &&
                        std::fabs(ang) < M_PI / 2)
                        ++res_.stats.lateral_crossings;
                }
            i += m;
        }
        link_angle_.swap(now);
    }

    void births() {
        for (Particle& q : ps_)
            if (q.fresh) {
                record(q);
                q.fresh = false;
            }
    }

    // A particle's internode is the nearest axis among its current internode, the parent,
    // the children and the siblings; the current one keeps it unless another is nearer by
    // the hysteresis fraction. With gate_at_tips a child that starts at the current
    // internode's end is a candidate only once the particle has passed that end (t > 1),
    // the parent only before the start (t < 0), a sibling only of the same kind.
    void reassign() {
        for (Particle& q : ps_) {
            const V3 x = pos3(q);
            const Internode& cur = nodes_[q.node];
            const double t = axial(cur, x);
            // the nearest axis of those that take the particle from its current internode:
            // another limb's must be nearer by the hysteresis fraction, the limb's own next or
            // previous internode only nearer (limb_hysteresis_only; else by the fraction too)
            int32_t best = q.node;
            const double cur_m = metric(uint32_t(q.node), x);
            double best_m = 1e300;
            auto consider = [&](uint32_t c) {
                const bool same = p_.limb_hysteresis_only && limbs_.limb_of[c] == q.limb;
                const double m = metric(c, x);
                if (m < cur_m * (same ? 1.0 : 1 - p_.hysteresis) && m < best_m) {
                    best_m = m;
                    best = int32_t(c);
                }
            };
            const bool gated = p_.gate_at_tips;
            for (uint32_t c : cur.children)
                if (!gated || !nodes_[c].continuation || t > 1) consider(c);
            if (cur.parent >= 0) {
                const Internode& par = nodes_[cur.parent];
                if (!gated || t < 0) consider(uint32_t(cur.parent));
                for (uint32_t sib : par.children)
                    if (int32_t(sib) != q.node && (!gated || nodes_[sib].continuation == cur.continuation))
                        consider(sib);
            }
            q.node = best;
            q.limb = limbs_.limb_of[best];
        }
    }

    size_t loop_size(uint32_t start) const {
        size_t n = 1;
        for (uint32_t i = ps_[start].next; i != start; i = ps_[i].next) ++n;
        return n;
    }

    void unlink_dead(uint32_t i) {
        const uint32_t a = ps_[i].prev, b = ps_[i].next;
        ps_[a].next = b;
        ps_[b].prev = a;
        ps_[i].dead = true;
    }

    void merge() {
        // live particles per loop (ids are unique per loop after rebuild())
        std::unordered_map<uint32_t, size_t> live;
        for (const Particle& q : ps_)
            if (!q.dead) ++live[q.loop];
        const double min2 = min_link_ * min_link_;
        for (size_t i = 0; i < ps_.size(); ++i) {
            Particle& a = ps_[i];
            if (a.dead) continue;
            size_t& n = live[a.loop];
            if (n <= 3) continue;
            const uint32_t b = a.next;
            if (b == i || ps_[b].dead) continue;
            if (dist2(a, ps_[b]) < min2) {
                end_trail(ps_[b], false);
                unlink_dead(b);
                --n;
                ++res_.stats.merges;
            }
        }
    }

    void split() {
        const double max2 = max_link_ * max_link_;
        const size_t n0 = ps_.size();
        // Per loop: live particles and the cap kLoopCap * 2 pi r / min_link, r the widest
        // internode its particles are on (a loop that hugs its limb holds at most
        // 2 pi r / min_link after merging; junctions widen it a few times at most).
        struct LoopCount {
            size_t live = 0;
            double r = 0;
        };
        std::unordered_map<uint32_t, LoopCount> loops;
        for (const Particle& q : ps_)
            if (!q.dead) {
                LoopCount& lc = loops[q.loop];
                ++lc.live;
                lc.r = std::max({lc.r, nodes_[q.node].base_radius, nodes_[q.node].tip_radius});
            }
        for (size_t i = 0; i < n0; ++i) {
            if (ps_[i].dead) continue;
            const uint32_t b = ps_[i].next;
            if (b == i) continue;
            // a loop of two has both links between the same pair: split only one
            if (ps_[b].next == i && b < i) continue;
            if (dist2(ps_[i], ps_[b]) <= max2) continue;
            LoopCount& lc = loops[ps_[i].loop];
            if (p_.fallbacks && double(lc.live) >= std::max(8.0, kLoopCap * 2 * M_PI * lc.r / min_link_)) {
                ++res_.stats.loop_cap_hits;  // a chain stretched across limbs that touch:
                capped_.insert(ps_[i].loop);  // stopped as stalled (and restarted above)
                continue;
            }
            ++lc.live;

            if (live_count() >= p_.max_particles) {
                res_.stats.particle_limit_hit = true;
                return;
            }
            const Particle& a = ps_[i];
            const Particle& c = ps_[b];
            std::array<float, 4> mx;
            for (int k = 0; k < 4; ++k) mx[k] = 0.5f * (a.x[k] + c.x[k]);
            // a midpoint that does not project onto the surface (deep in a flat part of a
            // summed field, between two limbs) is not inserted
            if (!project(mx)) continue;
            Particle m = make_particle();
            m.x = mx;
            for (int k = 0; k < 4; ++k) m.v[k] = 0.5f * (a.v[k] + c.v[k]);
            m.arc = 0.5 * (a.arc + c.arc);
            // u is carried by the particles (a material coordinate), so it is continuous
            // through relinks; a link whose forward step in u is large closes a loop cut
            // from a wider one (its seam): the new particle takes a's u there
            const float gap = c.u0 - a.u0 - std::floor(c.u0 - a.u0);
            m.u0 = gap > kSeamGap ? a.u0 : circular_mid(a.u0, c.u0);
            m.loop = a.loop;
            m.node = a.node;
            // its own limb, from the two neighbours' internodes
            const V3 x = pos3(m);
            if (metric(uint32_t(c.node), x) < metric(uint32_t(a.node), x)) m.node = c.node;
            m.limb = limbs_.limb_of[m.node];
            m.prev = uint32_t(i);
            m.next = b;
            const uint32_t mi = uint32_t(ps_.size());
            ps_.push_back(m);
            ps_[i].next = mi;
            ps_[b].prev = mi;
            ++res_.stats.splits;
        }
    }

    size_t live_count() const {
        size_t n = 0;
        for (const Particle& q : ps_) n += !q.dead;
        return n;
    }

    // The particles of the loop through s, in link order from s.
    std::vector<uint32_t> cycle(uint32_t s) const {
        std::vector<uint32_t> c;
        uint32_t i = s;
        do {
            c.push_back(i);
            i = ps_[i].next;
        } while (i != s && c.size() <= ps_.size());
        return c;
    }
    ChainLoop chain_loop(const std::vector<uint32_t>& c) const {
        ChainLoop l;
        for (uint32_t i : c) {
            l.points.push_back({ps_[i].x[0], ps_[i].x[1], ps_[i].x[2]});
            l.limbs.push_back(ps_[i].limb);
        }
        return l;
    }

    // Table 1 (relink_table1 in flow.hpp) on the link (a, next(a)).
    size_t relink(uint32_t a, uint32_t b, bool require_pinch) {
        return relink_table1(
            a, b, [&](uint32_t i) { return ps_[i].next; }, [&](uint32_t i) { return ps_[i].limb; },
            [&](uint32_t i, uint32_t j) { return dist2(ps_[i], ps_[j]); },
            [&](uint32_t i, uint32_t j) {
                ps_[i].next = j;
                ps_[j].prev = i;
            },
            require_pinch);
    }

    // Table 1 on every link whose particles are on different limbs; a loop that has
    // straddled limbs for force_relink_steps steps without a cut gets the fallback.
    void relink_all() {
        std::map<uint32_t, bool> mixed;
        for (uint32_t i = 0; i < ps_.size(); ++i) {
            if (ps_[i].dead) continue;
            const uint32_t b = ps_[i].next;
            if (b == i || ps_[i].limb == ps_[b].limb) continue;
            const uint32_t loop = ps_[i].loop;
            mixed[loop] = true;
            const bool force =
                p_.fallbacks && p_.force_relink_steps > 0 && straddle_[loop] >= p_.force_relink_steps;
            // Fig 5: the loop before a cut and the loops after it, to the observer
            const bool watch = p_.on_relink && !relink_observed_;
            std::vector<uint32_t> before;
            if (watch) before = cycle(i);
            const size_t cuts = relink(i, b, true);
            if (watch && cuts) {
                std::vector<ChainLoop> after;
                std::unordered_map<uint32_t, bool> done;
                for (uint32_t q : before) {
                    if (done.count(q)) continue;
                    const std::vector<uint32_t> c = cycle(q);
                    for (uint32_t r : c) done[r] = true;
                    after.push_back(chain_loop(c));
                }
                relink_observed_ = p_.on_relink({chain_loop(before)}, after);
            }
            res_.stats.relinks += cuts;
            if (!cuts && force) {
                res_.stats.forced_relinks += relink(i, b, false);
            }
        }
        std::map<uint32_t, int> next;
        for (const auto& [loop, m] : mixed)
            if (m) next[loop] = straddle_.count(loop) ? straddle_[loop] + 1 : 1;
        straddle_.swap(next);
    }

    // Drops dead particles, orders the live ones loop by loop (each from its seam, the
    // particle of smallest u0) and gives every loop cut by relinking a new id.
    void rebuild() {
        const size_t n = ps_.size();
        std::vector<uint8_t> seen(n, 0);
        std::vector<Particle> out;
        out.reserve(n);
        std::unordered_map<uint32_t, bool> used;
        std::vector<uint32_t> cyc;
        for (uint32_t s = 0; s < n; ++s) {
            if (ps_[s].dead || seen[s]) continue;
            cyc.clear();
            uint32_t i = s;
            do {
                seen[i] = 1;
                cyc.push_back(i);
                i = ps_[i].next;
            } while (i != s && cyc.size() <= n);
            assert(i == s);
            // seam: smallest u0 (then smallest id) so that u is stable while the loop lives
            size_t seam = 0;
            for (size_t k = 1; k < cyc.size(); ++k) {
                const Particle& a = ps_[cyc[k]];
                const Particle& b = ps_[cyc[seam]];
                if (a.u0 < b.u0 || (a.u0 == b.u0 && a.id < b.id)) seam = k;
            }
            std::rotate(cyc.begin(), cyc.begin() + long(seam), cyc.end());
            uint32_t loop = ps_[cyc[0]].loop;
            if (used.count(loop)) loop = new_loop();
            used[loop] = true;
            const uint32_t base = uint32_t(out.size());
            const uint32_t m = uint32_t(cyc.size());
            for (uint32_t k = 0; k < m; ++k) {
                Particle q = ps_[cyc[k]];
                q.prev = base + (k + m - 1) % m;
                q.next = base + (k + 1) % m;
                q.loop = loop;
                out.push_back(q);
            }
        }
        ps_.swap(out);
    }

    void stop_loops() {
        const double stall = p_.stall_speed * scale_;
        std::map<uint32_t, size_t> seen_loops;
        struct Seen {
            int32_t limb;
            double prog, arc;
            bool tip, stalled;
        };
        std::vector<Seen> seen;  // per loop and limb, in loop order
        std::fill(on_limb_.begin(), on_limb_.end(), 0);
        for (size_t i = 0; i < ps_.size();) {
            const size_t m = loop_size(uint32_t(i));
            const Particle& q0 = ps_[i];
            seen_loops[q0.loop] = 1;
            bool one_limb = true, on_terminal = true;
            double tsum = 0;
            for (size_t k = i; k < i + m; ++k) {
                const Particle& q = ps_[k];
                one_limb = one_limb && q.limb == q0.limb;
                on_terminal = on_terminal && uint32_t(q.node) == limbs_.terminal[q.limb];
                if (on_terminal) tsum += axial(nodes_[q.node], pos3(q));
            }
            double prog = 0, arc = 0;
            for (size_t k = i; k < i + m; ++k) {
                const Particle& q = ps_[k];
                prog += progress(q);
                arc += q.arc;
            }
            prog /= double(m);
            arc /= double(m);
            bool stop = false, tip = false;
            if (one_limb && on_terminal && tsum / double(m) >= 1.0) {
                stop = tip = true;
                reached_[q0.limb] = true;
            } else {
                // progress along the skeleton: a loop that has not advanced by stall_speed
                // over stall_steps is stuck (circling, or caught in a crotch)
                auto it = progress_.find(q0.loop);
                if (it == progress_.end()) {
                    progress_[q0.loop] = {prog, step_};
                } else if (prog > it->second.first + stall * double(p_.stall_steps) / p_.steps_per_second) {
                    it->second = {prog, step_};
                } else if (step_ - it->second.second >= size_t(p_.stall_steps) || capped_.count(q0.loop)) {
                    stop = true;
                    ++res_.stats.loops_stalled;
                }
            }
            if (!stop)
                for (size_t k = i; k < i + m; ++k) ++on_limb_[size_t(ps_[k].limb)];
            if (one_limb) {
                uint32_t& peak = res_.stats.limb_peak[size_t(q0.limb)];
                peak = std::max(peak, uint32_t(m));
                if (!stop) best_prog_[size_t(q0.limb)] = std::max(best_prog_[size_t(q0.limb)], prog);
                seen.push_back({q0.limb, prog, arc, tip, stop});
            } else if (stop) {
                // a stalled loop across limbs: each of its limbs restarts from where its
                // particles there are
                std::map<int32_t, std::pair<double, size_t>> per;
                for (size_t k = i; k < i + m; ++k) {
                    auto& e = per[ps_[k].limb];
                    e.first += progress(ps_[k]);
                    ++e.second;
                }
                for (const auto& [limb, e] : per) seen.push_back({limb, e.first / double(e.second), arc, false, true});
            }
            if (stop) {
                for (size_t k = i; k < i + m; ++k) {
                    end_trail(ps_[k], tip);
                    ps_[k].dead = true;
                }
                progress_.erase(q0.loop);
            }
            i += m;
        }
        for (auto it = progress_.begin(); it != progress_.end();)
            it = seen_loops.count(it->first) ? std::next(it) : progress_.erase(it);
        capped_.clear();
        // Cambium's additions (see the header comment): a limb is wanted once a loop on
        // its parent limb has passed its base (the root's from the start); a stalled loop
        // restarts further up its limb; a wanted limb, not reached, with no particle on
        // it gets a ring of its own. At most kMaxRings such rings per limb.
        if (!p_.feed_limbs || !p_.fallbacks) return;
        for (const Seen& e : seen) {
            double fed_to = e.prog;  // child limbs whose base is below this are wanted
            if (e.tip) {
                fed_to = 1e300;
            } else if (e.stalled) {
                fed_to = restart(e.limb, e.prog + 2 * max_link_, e.arc, true);
            }
            for (const ChildLimb& c : child_limbs_[size_t(e.limb)]) {
                if (c.junction + (e.stalled || e.tip ? 0.0 : c.offset) > fed_to) break;
                if (!wanted_[size_t(c.limb)]) {
                    wanted_[size_t(c.limb)] = true;
                    arc_[size_t(c.limb)] = e.arc;
                }
            }
        }
        for (size_t l = 0; l < wanted_.size(); ++l) {
            if (!wanted_[l] || reached_[l] || on_limb_[l] > 0) continue;
            restart(int32_t(l), best_prog_[l], arc_[l], false);
        }
    }

    // Distance along the skeleton from the root's start to the particle's closest point.
    double progress(const Particle& q) const {
        const Internode& nd = nodes_[q.node];
        return depth_[q.node] + std::clamp(axial(nd, pos3(q)), 0.0, 1.0) * nd.length();
    }

    // A new ring on `limb` (at most kMaxRings per limb) at skeleton distance prog along
    // it, and at least 2 max_link beyond its previous ring: at its base (its first
    // internode at base_t_) when that is not beyond, at most at 0.9 of its terminal
    // internode. Returns the skeleton distance up to which the limb is covered: the
    // ring's; prog when the limb is reached; everything (its child limbs are all wanted)
    // once its rings are spent.
    double restart(int32_t limb, double prog, double arc, bool stalled) {
        const size_t l = size_t(limb);
        if (reached_[l]) return prog;
        if (rings_[l] >= kMaxRings) return 1e300;
        if (rings_[l] > 0) prog = std::max(prog, ring_at_[l] + 2 * max_link_);
        uint32_t node = limbs_.first[l];
        double t = base_t_[l], at = depth_[node] + t * nodes_[node].length();
        if (prog > at) {
            for (uint32_t j : limb_nodes_[l]) {
                node = j;
                const double len = nodes_[j].length();
                t = len > 0 ? std::clamp((prog - depth_[j]) / len, 0.0, 0.9) : 0.0;
                if (prog < depth_[j] + len) break;
            }
            at = depth_[node] + t * nodes_[node].length();
        }
        ring_at_[l] = at;
        ++rings_[l];
        if (!ring(node, t, arc, 0.0, false)) {
            ++res_.stats.spawn_failed;
            return prog;
        }
        on_limb_[l] += 3;
        ++(stalled ? res_.stats.restarts : res_.stats.spawned);
        return at;
    }

    static constexpr int kMaxRings = 8;
    struct ChildLimb {
        double junction;  // skeleton distance of the child limb's base
        double offset;    // how far past the junction a parent loop must be to want it
        int32_t limb;
    };
    std::vector<std::vector<ChildLimb>> child_limbs_;  // per limb, by junction
    std::vector<std::vector<uint32_t>> limb_nodes_;    // per limb, its internodes root to tip
    // per limb: wanted (see stop_loops), rings started on it, the base ring's axial
    // parameter on its first internode, best progress of a loop on it, the arc length its
    // rings start with, particles on it in this step
    std::vector<bool> wanted_;
    std::vector<int> rings_;
    std::vector<double> base_t_, best_prog_, arc_, ring_at_;
    std::vector<size_t> on_limb_;

    const model::FieldProgram& prog_;
    const Skeleton& sk_;
    FlowParams p_;
    const std::vector<Internode>& nodes_;
    double scale_ = 1, max_link_ = 0, min_link_ = 0;
    double u_radius_ = 1;  // radius of the root's ring: u = 1 is its circumference
    std::unordered_set<uint32_t> capped_;  // loops that hit kLoopCap this step
    Limbs limbs_;
    std::array<float, 8> fp_{};
    TermCells cells_;
    std::vector<float> segs_;
    std::vector<uint32_t> seg_begin_;  // per internode: its beam segments in segs_ (8 floats each)
    static constexpr int kBentPieces = 6;
    std::vector<std::vector<uint32_t>> cand_;
    std::vector<bool> reached_;
    std::unique_ptr<Device> device_;
    std::vector<Particle> ps_;
    std::map<uint32_t, std::pair<double, size_t>> progress_;  // loop id -> best progress, its step
    std::vector<double> depth_;                               // per internode: skeleton distance from the root's start
    size_t step_ = 0;
    std::unordered_map<uint64_t, float> link_angle_;  // (id a << 32 | id b) -> angle a to b (count_crossings)
    std::map<uint32_t, int> straddle_;  // loop id -> consecutive steps straddling limbs
    uint32_t next_loop_ = 0;
    bool relink_observed_ = false;  // on_relink returned true
    FlowResult res_;
};

}  // namespace

double default_scale(const Skeleton& skeleton) {
    const double r = skeleton.internodes()[skeleton.root()].base_radius;
    return r > 0 ? r / 0.5 : 1.0;
}

Limbs limbs(const Skeleton& skeleton) {
    const auto& nodes = skeleton.internodes();
    Limbs L;
    L.limb_of.assign(nodes.size(), -1);
    // Depth-first from the root, so limb numbers follow the tree (limb 0 is the root's).
    std::vector<uint32_t> starts{skeleton.root()};
    while (!starts.empty()) {
        uint32_t i = starts.back();
        starts.pop_back();
        const int32_t limb = int32_t(L.terminal.size());
        L.first.push_back(i);
        L.terminal.push_back(i);
        std::vector<uint32_t> later;
        for (;;) {
            L.limb_of[i] = limb;
            L.terminal[limb] = i;
            const Internode& n = nodes[i];
            const V3 d = unit(sub(n.end, n.start));
            int64_t cont = -1;
            double best = -2;
            for (uint32_t c : n.children) {
                if (!nodes[c].continuation) continue;
                const double s = dot(d, unit(sub(nodes[c].end, nodes[c].start)));
                if (s > best) {
                    best = s;
                    cont = c;
                }
            }
            for (uint32_t c : n.children)
                if (int64_t(c) != cont) later.push_back(c);
            if (cont < 0) break;
            i = uint32_t(cont);
        }
        // later limbs in id order on the stack (reverse so the smallest pops first)
        std::sort(later.begin(), later.end(), std::greater<uint32_t>());
        starts.insert(starts.end(), later.begin(), later.end());
    }
    return L;
}

std::array<float, 8> kernel_params(const FlowParams& p, double scale) {
    assert(p.steps_per_second > 0 && p.projection_iterations >= 0 && p.max_link > p.min_link && scale > 0);
    std::array<float, 8> fp{};
    fp[CM_FLOW_DT] = float(1.0 / p.steps_per_second);
    fp[CM_FLOW_LINK_K] = float(p.link_k);
    fp[CM_FLOW_LINK_C] = float(p.link_damping);
    fp[CM_FLOW_BEAM_K] = float(p.beam_k);
    fp[CM_FLOW_BEAM_C] = float(p.beam_damping);
    fp[CM_FLOW_EPS] = float(2e-3 * scale);
    fp[CM_FLOW_BAND] = float(2 * p.max_link * scale);
    fp[CM_FLOW_ITERS] = float(p.projection_iterations);
    return fp;
}

uint32_t TermCells::row(float x, float y, float z) const {
    const uint64_t key =
        cell_key(int64_t(std::floor(x / cell)), int64_t(std::floor(y / cell)), int64_t(std::floor(z / cell)));
    const auto it = std::lower_bound(keys.begin(), keys.end(), key);
    if (it == keys.end() || *it != key) return 0;
    return uint32_t(it - keys.begin()) + 1;
}

TermCells index_terms(const model::FieldProgram& prog, double cell, double margin, double band) {
    assert(cell > 0 && margin >= 0);
    TermCells tc;
    tc.cell = cell;
    std::vector<std::pair<uint64_t, uint32_t>> pairs;  // (cell key, term slot), in term order
    for (size_t i = 0; i < prog.size(); ++i) {
        model::Point lo, hi;
        model::term_box(prog, i, band, lo, hi);
        int64_t c0[3], c1[3];
        for (int k = 0; k < 3; ++k) {
            c0[k] = int64_t(std::floor((lo[k] - margin) / cell));
            c1[k] = int64_t(std::floor((hi[k] + margin) / cell));
        }
        for (int64_t a = c0[0]; a <= c1[0]; ++a)
            for (int64_t b = c0[1]; b <= c1[1]; ++b)
                for (int64_t c = c0[2]; c <= c1[2]; ++c) pairs.push_back({cell_key(a, b, c), prog.bounds[i].slot});
    }
    std::stable_sort(pairs.begin(), pairs.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
    tc.begin.push_back(0);
    tc.begin.push_back(0);  // row 0: empty
    for (size_t k = 0; k < pairs.size(); ++k) {
        if (k == 0 || pairs[k].first != pairs[k - 1].first) {
            tc.keys.push_back(pairs[k].first);
            tc.begin.push_back(tc.begin.back());
        }
        tc.list.push_back(pairs[k].second);
        ++tc.begin.back();
    }
    return tc;
}

FlowResult simulate(const compute::Runtime& rt, const model::FieldProgram& prog, const Skeleton& skeleton,
                    const FlowParams& params) {
    assert(skeleton.size() > 0);
    model::check_program(prog);
    try {
        Simulation sim(rt, prog, skeleton, params);
        return sim.run();
    } catch (const cl::Error& e) {
        throw std::runtime_error(std::string("flow: OpenCL ") + e.what() +
                                 " failed: " + compute::cl_error_name(e.err()) + " on " + rt.describe());
    }
}

}  // namespace cambium::flow

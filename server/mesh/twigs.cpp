// Twigs thinner than the grid as explicit tubes (see twigs.hpp).
#include "mesh/twigs.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "model/vec.hpp"

namespace cambium::mesh {

using namespace model::vec;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kArcStepRad = 8.0 * kPi / 180.0;  // a bent axis: one ring per 8 degrees of turn

double radius_at(const Internode& n, double f) { return n.base_radius + f * (n.tip_radius - n.base_radius); }

// Rotates v by the smallest rotation taking unit a onto unit b (parallel transport).
P3 transport(const P3& v, const P3& a, const P3& b) {
    const P3 axis = cross(a, b);
    const double s = norm(axis), c = dot(a, b);
    if (s < 1e-12) return c > 0 ? v : mul(v, -1.0);  // reversed: any half turn; v stays off the axis
    const P3 k = mul(axis, 1.0 / s);
    // Rodrigues: v cos + (k x v) sin + k (k . v)(1 - cos)
    return add(add(mul(v, c), mul(cross(k, v), s)), mul(k, dot(k, v) * (1 - c)));
}

// One ring of a chain: its centre, the plane's normal (the direction along the tube), radius,
// the taper there (dr/ds), and the axis and fraction its texture coordinates come from.
struct Ring {
    P3 centre, t;
    double r = 0, slope = 0;
    uint32_t internode = 0;
    double f = 0;
};

class Builder {
public:
    Builder(const Skeleton& sk, const std::vector<model::InternodeAxis>& axes, double voxel, TriMesh& out,
            const spec::Model* buds)
        : nodes_(sk.internodes()), axes_(axes), voxel_(voxel), m_(out), buds_(buds) {}

    // The tube of one chain: its internodes in order, each the continuation of the one before.
    void chain(const std::vector<uint32_t>& path) {
        std::vector<Ring> rings;
        bool cut = false;  // ends at a saw cut: a flat tip cap
        for (size_t k = 0; k < path.size(); ++k) {
            const uint32_t i = path[k];
            const Internode& n = nodes_[i];
            const model::InternodeAxis& ax = axes_[i];
            const double end_f = n.organ.pruned_at >= 0 ? n.organ.pruned_at : 1.0;
            cut = n.organ.pruned_at >= 0;
            const double slope = (n.tip_radius - n.base_radius) / std::max(n.length(), 1e-300);
            // samples of this internode after its start (its start is the joint before, or
            // the chain's start ring)
            const int steps = ax.bent ? std::max(1, int(std::ceil(ax.arc / ax.radius / kArcStepRad))) : 1;
            if (k == 0) rings.push_back({ax.point(0), ax.tangent(0), n.base_radius, slope, i, 0.0});
            else {
                // the joint ring: perpendicular to the bisector of the axes, the larger radius
                Ring& j = rings.back();
                const P3 tin = j.t, tout = ax.tangent(0);
                const P3 bis = add(tin, tout);
                j.t = norm(bis) > 1e-6 ? unit(bis) : tout;
                j.r = std::max(j.r, n.base_radius);
                j.slope = 0.5 * (j.slope + slope);
                j.internode = i;
                j.f = 0;
            }
            for (int s = 1; s <= steps; ++s) {
                const double f = end_f * double(s) / double(steps);
                rings.push_back({ax.point(f), ax.tangent(f), radius_at(n, f), slope, i, f});
            }
        }
        const Internode& last = nodes_[path.back()];
        const bool bud = buds_ && !cut && last.terminal && !last.organ.scar;
        double apex = -1;  // the bud's point past its crest
        if (bud) {
            // the terminal bud (model/field_program.hpp): a ring where it is widest; the apex
            // comes as the tip cap's
            const Ring e = rings.back();
            const double L = buds_->bud_length * e.r, s1 = model::kBudSwell * L;
            const double rw = model::bud_radius(*buds_, e.r, s1);
            Ring w = e;
            w.centre = add(e.centre, mul(e.t, s1));
            w.r = rw;
            w.slope = 0;  // the crest: its normal is radial
            w.f = 1 + s1 / std::max(last.length(), 1e-300);
            rings.back().slope = 0.5 * (e.slope + (rw - e.r) / s1);  // the twig's taper and the bud's flare
            rings.push_back(w);
            apex = L - s1;
        }
        emit(rings, cut, path.size(), apex);
    }

private:
    // u, v of a direction w off the axis of `ring` (the BlobTree frame of its internode).
    void texcoord(const Ring& ring, const P3& w, float* uv) const {
        const model::InternodeAxis& ax = axes_[ring.internode];
        P3 e1, e2;
        ax.frame(ring.f, e1, e2);
        const double u = std::atan2(dot(w, e2), dot(w, e1)) / (2 * kPi) + 0.5;
        uv[0] = float(u);
        uv[1] = float(ax.v0 + ring.f * nodes_[ring.internode].length());
    }

    uint32_t vertex(const P3& p, const P3& n, const float* uv) {
        const uint32_t id = uint32_t(m_.vertex_count());
        for (int k = 0; k < 3; ++k) m_.positions.push_back(float(p[k]));
        const P3 nn = unit(n);
        for (int k = 0; k < 3; ++k) m_.normals.push_back(float(nn[k]));
        m_.texcoords.push_back(uv[0]);
        m_.texcoords.push_back(uv[1]);
        return id;
    }
    void tri(uint32_t a, uint32_t b, uint32_t c) {
        m_.indices.push_back(a);
        m_.indices.push_back(b);
        m_.indices.push_back(c);
    }

    // apex >= 0: the tip cap is a cone of that height (a bud's point) instead of the tip radius.
    void emit(const std::vector<Ring>& rings, bool cut, size_t internodes, double apex = -1) {
        double rmax = 0;
        for (const Ring& g : rings) rmax = std::max(rmax, g.r);
        const int n = tube_sides(rmax, voxel_);
        // The frame of the first ring: its internode's texture e1 (off its tangent), so the
        // first ring's vertices sit at u = (j + 1/2) / n; then parallel transport.
        P3 e1, e2;
        axes_[rings[0].internode].frame(rings[0].f, e1, e2);
        e1 = sub(e1, mul(rings[0].t, dot(e1, rings[0].t)));
        e1 = norm(e1) > 1e-9 ? unit(e1) : model_perpendicular(rings[0].t);
        const uint32_t first = uint32_t(m_.vertex_count());
        P3 prev_t = rings[0].t;
        for (const Ring& g : rings) {
            e1 = transport(e1, prev_t, g.t);
            e1 = unit(sub(e1, mul(g.t, dot(e1, g.t))));  // keep it exactly off the axis
            prev_t = g.t;
            const P3 f2 = cross(g.t, e1);
            for (int j = 0; j < n; ++j) {
                const double phi = 2 * kPi * (j + 0.5) / n - kPi;
                const P3 w = add(mul(e1, std::cos(phi)), mul(f2, std::sin(phi)));
                float uv[2];
                texcoord(g, w, uv);
                vertex(add(g.centre, mul(w, g.r)), sub(w, mul(g.t, g.slope)), uv);
            }
        }
        const size_t R = rings.size();
        for (size_t k = 0; k + 1 < R; ++k)
            for (int j = 0; j < n; ++j) {
                const uint32_t a = first + uint32_t(k * n + j), b = first + uint32_t(k * n + (j + 1) % n);
                const uint32_t c = b + uint32_t(n), d = a + uint32_t(n);
                tri(a, b, c);
                tri(a, c, d);
            }
        // start cap: flat, its centre on the start (the parent's axis)
        const Ring& s = rings.front();
        float uv[2];
        texcoord(s, P3{0, 0, 0}, uv);
        uv[0] = 0.5f;
        const uint32_t sc = vertex(s.centre, mul(s.t, -1.0), uv);
        for (int j = 0; j < n; ++j) tri(first + uint32_t((j + 1) % n), first + uint32_t(j), sc);
        // tip cap: a cone of height tip radius (flat at a saw cut; a bud's point past its crest)
        const Ring& e = rings.back();
        texcoord(e, P3{0, 0, 0}, uv);
        uv[0] = 0.5f;
        const double h = cut ? 0.0 : apex >= 0 ? apex : e.r;
        if (apex >= 0) uv[1] += float(apex);
        const uint32_t tc = vertex(add(e.centre, mul(e.t, h)), e.t, uv);
        const uint32_t last = first + uint32_t((R - 1) * n);
        for (int j = 0; j < n; ++j) tri(last + uint32_t(j), last + uint32_t((j + 1) % n), tc);
        ++stats_.tubes;
        stats_.internodes += internodes;
    }

    static P3 model_perpendicular(const P3& t) {
        const P3 ref = std::fabs(t[2]) < 0.9 ? P3{0, 0, 1} : P3{1, 0, 0};
        return unit(cross(ref, t));
    }

    const std::vector<Internode>& nodes_;
    const std::vector<model::InternodeAxis>& axes_;
    double voxel_;
    TriMesh& m_;
    const spec::Model* buds_;  // terminal buds (tips "bud"), or nullptr: round tips

public:
    TubeStats stats_;
};

}  // namespace

int tube_sides(double radius, double voxel) {
    const double around = 2 * kPi * radius / voxel;
    if (!(around > kMinTubeSides)) return kMinTubeSides;
    return std::min(kMaxTubeSides, int(std::ceil(around)));
}

TubeSelection select_tubes(const Skeleton& sk, double voxel) {
    const auto& nodes = sk.internodes();
    const size_t N = nodes.size();
    TubeSelection sel;
    sel.tube.assign(N, 0);
    sel.drop.assign(N, 0);
    std::vector<char> lost(N, 0);  // below a pruned or scarred internode: the model drops it
    // Parents before children: breadth first from the root.
    std::vector<uint32_t> order{sk.root()};
    order.reserve(N);
    for (size_t k = 0; k < order.size(); ++k)
        for (uint32_t c : nodes[order[k]].children) order.push_back(c);
    const double limit = kTubeRadiusVoxels * voxel;
    for (uint32_t i : order) {
        const Internode& n = nodes[i];
        if (n.parent < 0) {  // a root thinner than the grid: the whole tree is tubes
            sel.tube[i] = sel.drop[i] = n.base_radius < limit && !n.organ.scar;
            sel.no_wood = sel.tube[i];
            if (sel.tube[i]) ++sel.tubes, sel.min_radius = std::min(n.base_radius, n.tip_radius);
            continue;
        }
        const uint32_t p = uint32_t(n.parent);
        const Internode& par = nodes[p];
        lost[i] = lost[p] || par.organ.pruned_at >= 0 || par.organ.scar;
        sel.tube[i] = !lost[i] && !n.organ.scar && (n.base_radius < limit || sel.tube[p]);
        sel.drop[i] = sel.tube[i] || sel.drop[p] || (n.organ.scar && sel.tube[p]);
        if (sel.tube[i]) {
            ++sel.tubes;
            const double r = std::min(n.base_radius, n.tip_radius);
            sel.min_radius = sel.tubes == 1 ? r : std::min(sel.min_radius, r);
        }
    }
    return sel;
}

void leave_out_thinner(TubeSelection& sel, const Skeleton& sk, double min_radius) {
    const auto& nodes = sk.internodes();
    std::vector<uint32_t> order{sk.root()};
    order.reserve(nodes.size());
    for (size_t k = 0; k < order.size(); ++k)
        for (uint32_t c : nodes[order[k]].children) order.push_back(c);
    std::vector<char> out(nodes.size(), 0);
    sel.tubes = 0;
    sel.min_radius = 0;
    for (uint32_t i : order) {
        const Internode& n = nodes[i];
        if (n.parent >= 0 && out[size_t(n.parent)]) out[i] = 1;
        if (sel.tube[i] && n.base_radius < min_radius && n.parent >= 0) out[i] = 1;  // the root stays
        if (out[i]) sel.tube[i] = 0;
        if (sel.tube[i]) {
            ++sel.tubes;
            const double r = std::min(n.base_radius, n.tip_radius);
            sel.min_radius = sel.tubes == 1 ? r : std::min(sel.min_radius, r);
        }
    }
}

TriMesh make_tubes(const Skeleton& sk, const std::vector<model::InternodeAxis>& axes, const TubeSelection& sel,
                   double voxel, TubeStats* stats, const spec::Model* tips) {
    const auto& nodes = sk.internodes();
    const size_t N = nodes.size();
    if (sel.tube.size() != N || axes.size() != N) throw std::invalid_argument("make_tubes: one flag and axis per internode");
    TriMesh m;
    Builder b(sk, axes, voxel, m, tips && tips->tip_buds ? tips : nullptr);
    // The continuation a chain follows out of each internode: the most aligned tube.
    auto next_of = [&](uint32_t i) -> int64_t {
        const Internode& n = nodes[i];
        if (n.organ.pruned_at >= 0) return -1;  // the cut ends the chain (the model drops the rest)
        const P3 d = unit(sub(n.end, n.start));
        int64_t best = -1;
        double best_dot = -2;
        for (uint32_t c : n.children) {
            if (!sel.tube[c] || !nodes[c].continuation) continue;
            const double s = dot(d, unit(sub(nodes[c].end, nodes[c].start)));
            if (s > best_dot) best_dot = s, best = c;
        }
        return best;
    };
    std::vector<int64_t> next(N, -1);
    std::vector<char> followed(N, 0);
    for (size_t i = 0; i < N; ++i)
        if (sel.tube[i]) {
            next[i] = next_of(uint32_t(i));
            if (next[i] >= 0) followed[size_t(next[i])] = 1;
        }
    std::vector<uint32_t> path;
    for (size_t i = 0; i < N; ++i) {  // heads in id order: deterministic
        if (!sel.tube[i] || followed[i]) continue;
        path.clear();
        for (int64_t j = int64_t(i); j >= 0; j = next[size_t(j)]) path.push_back(uint32_t(j));
        b.chain(path);
    }
    if (stats) {
        *stats = b.stats_;
        stats->triangles = m.triangle_count();
    }
    return m;
}

void append_part(TriMesh& into, const TriMesh& part, const std::array<uint8_t, 3>& color) {
    if (part.vertex_count() == 0) return;
    if (into.vertex_count() == 0) {
        into = part;
        return;
    }
    const size_t nv = into.vertex_count(), pv = part.vertex_count();
    const uint32_t base = uint32_t(nv);
    into.positions.insert(into.positions.end(), part.positions.begin(), part.positions.end());
    if (!into.normals.empty()) {
        if (part.normals.size() == 3 * pv) into.normals.insert(into.normals.end(), part.normals.begin(), part.normals.end());
        else into.normals.resize(3 * (nv + pv), 0.0f);
    }
    if (!into.texcoords.empty()) {
        if (part.texcoords.size() == 2 * pv)
            into.texcoords.insert(into.texcoords.end(), part.texcoords.begin(), part.texcoords.end());
        else into.texcoords.resize(2 * (nv + pv), 0.0f);
    }
    if (!into.colors.empty())
        for (size_t v = 0; v < pv; ++v) into.colors.insert(into.colors.end(), color.begin(), color.end());
    into.indices.reserve(into.indices.size() + part.indices.size());
    for (uint32_t i : part.indices) into.indices.push_back(base + i);
}

}  // namespace cambium::mesh

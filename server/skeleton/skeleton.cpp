// Skeleton: resolves the internode graph of a validated spec, its bounds, canonical
// serialization and hash. See skeleton.hpp for the contract.
#include "skeleton/skeleton.hpp"

#include <algorithm>
#include <charconv>
#include <limits>
#include <numeric>
#include <stdexcept>

#include "core/sha256.hpp"

namespace cambium {

namespace {

// Canonical, locale-independent spelling of a double: "%.17g" (round-trips exactly),
// with -0.0 written as 0.
void append_double(std::string& out, double v) {
    if (v == 0) v = 0.0;  // -0.0 == 0: normalize the sign
    char buf[40];
    auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::general, 17);
    if (r.ec != std::errc()) throw std::logic_error("skeleton: to_chars failed");
    out.append(buf, r.ptr);
}

void append_int(std::string& out, int64_t v) {
    char buf[24];
    auto r = std::to_chars(buf, buf + sizeof buf, v);
    out.append(buf, r.ptr);
}

// The canonical form of internodes sorted by id.
std::string canonical_of(const std::vector<Internode>& nodes) {
    std::string c;
    // Canonical form: header, then per internode (by id):
    // "id parent sx sy sz ex ey ez base_radius tip_radius\n", parent "-" for the root.
    c.reserve(24 + nodes.size() * 200);
    c += "cambium-skeleton-v1\n";
    for (const Internode& node : nodes) {
        append_int(c, node.id);
        c += ' ';
        if (node.parent < 0) c += '-';
        else append_int(c, nodes[size_t(node.parent)].id);
        for (double v : {node.start[0], node.start[1], node.start[2], node.end[0], node.end[1], node.end[2],
                         node.base_radius, node.tip_radius}) {
            c += ' ';
            append_double(c, v);
        }
        // Per-internode options, only where set (trees without them keep their hashes):
        // " junction=<name>", " pruned=<at>,<influence>", " scar=<length>,<influence>,<depth>",
        // " bend=<degrees>".
        const spec::Organ& o = node.organ;
        if (o.junction) {
            c += " junction=";
            c += spec::junction_name(*o.junction);
        }
        auto list = [&](const char* key, std::initializer_list<double> vs) {
            c += ' ';
            c += key;
            c += '=';
            bool first = true;
            for (double v : vs) {
                if (!first) c += ',';
                first = false;
                append_double(c, v);
            }
        };
        if (o.pruned_at >= 0) list("pruned", {o.pruned_at, o.pruned_influence});
        if (o.pruned_at >= 0 && o.pruned_callus > 0) list("callus", {o.pruned_callus});  // (absent at 0: old hashes hold)
        if (o.scar) list("scar", {o.scar_length, o.scar_influence, o.scar_depth});
        if (o.bend >= 0) list("bend", {o.bend});
        c += '\n';
    }
    return c;
}

}  // namespace

double Internode::length() const { return spec::distance(start, end); }

std::vector<uint32_t> Skeleton::breadth_first() const {
    std::vector<uint32_t> order;
    order.reserve(nodes_.size());
    if (nodes_.empty()) return order;
    order.push_back(root_);
    for (size_t k = 0; k < order.size(); ++k)
        for (uint32_t c : nodes_[order[k]].children) order.push_back(c);
    return order;
}

Skeleton Skeleton::from_spec(const spec::TreeSpec& spec) {
    const auto& in = spec.internodes;
    const size_t n = in.size();
    if (n == 0) throw std::logic_error("Skeleton::from_spec: empty spec (was it validated by spec::parse?)");
    if (n > size_t(INT32_MAX)) throw std::logic_error("Skeleton::from_spec: too many internodes");

    std::vector<uint32_t> order(n);
    std::iota(order.begin(), order.end(), 0u);
    std::sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return in[a].id < in[b].id; });

    Skeleton s;
    s.nodes_.resize(n);
    std::vector<int64_t> ids(n);
    for (size_t k = 0; k < n; ++k) {
        const spec::Internode& src = in[order[k]];
        Internode& dst = s.nodes_[k];
        dst.id = src.id;
        dst.start = src.start;
        dst.end = src.end;
        dst.base_radius = src.base_radius;
        dst.tip_radius = src.tip_radius;
        dst.organ = src.organ;
        ids[k] = src.id;
        if (k > 0 && ids[k] == ids[k - 1]) throw std::logic_error("Skeleton::from_spec: duplicate id");
    }

    const double scale = spec::coordinate_scale(in);
    bool have_root = false;
    for (size_t k = 0; k < n; ++k) {
        const spec::Internode& src = in[order[k]];
        Internode& node = s.nodes_[k];
        if (!src.parent) {
            if (have_root) throw std::logic_error("Skeleton::from_spec: several roots");
            have_root = true;
            s.root_ = uint32_t(k);
            continue;
        }
        auto it = std::lower_bound(ids.begin(), ids.end(), *src.parent);
        if (it == ids.end() || *it != *src.parent) throw std::logic_error("Skeleton::from_spec: missing parent");
        const uint32_t p = uint32_t(it - ids.begin());
        node.parent = int32_t(p);
        Internode& par = s.nodes_[p];
        par.children.push_back(uint32_t(k));  // k ascending -> children sorted by id
        const double tol = spec::attach_tolerance(scale, par.base_radius);
        node.continuation = spec::distance(node.start, par.end) <= tol;
        node.parent_t = node.continuation ? 1.0 : spec::segment_param(node.start, par.start, par.end);
    }
    if (!have_root) throw std::logic_error("Skeleton::from_spec: no root");
    // a tip: nothing continues from its end (laterals along it leave the tip a tip)
    for (Internode& node : s.nodes_)
        node.terminal = std::none_of(node.children.begin(), node.children.end(),
                                     [&](uint32_t c) { return s.nodes_[c].continuation; });

    spec::radius_bounds(in, s.lo_, s.hi_);
    s.canonical_ = canonical_of(s.nodes_);
    s.hash_ = sha256_hex(s.canonical_.data(), s.canonical_.size());
    return s;
}

Skeleton Skeleton::without(const std::vector<char>& drop) const {
    const size_t n = nodes_.size();
    if (drop.size() != n) throw std::invalid_argument("Skeleton::without: one flag per internode");
    if (drop[root_]) throw std::invalid_argument("Skeleton::without: the root cannot be dropped");
    std::vector<uint32_t> index(n, UINT32_MAX);  // old index -> new
    Skeleton s;
    for (size_t k = 0; k < n; ++k) {
        if (drop[k]) continue;
        const Internode& node = nodes_[k];
        if (node.parent >= 0 && drop[size_t(node.parent)])
            throw std::invalid_argument("Skeleton::without: internode " + std::to_string(node.id) +
                                        " is kept but its parent is dropped");
        index[k] = uint32_t(s.nodes_.size());
        s.nodes_.push_back(node);
    }
    for (Internode& node : s.nodes_) {
        if (node.parent >= 0) node.parent = int32_t(index[size_t(node.parent)]);
        std::vector<uint32_t> kept;
        for (uint32_t c : node.children)
            if (!drop[c]) kept.push_back(index[c]);  // ascending: the order of ids is kept
        node.children = std::move(kept);
    }
    s.root_ = index[root_];
    const double inf = std::numeric_limits<double>::infinity();
    s.lo_ = {inf, inf, inf};
    s.hi_ = {-inf, -inf, -inf};
    for (const Internode& node : s.nodes_)  // as spec::radius_bounds
        for (int k = 0; k < 3; ++k) {
            s.lo_[k] = std::min({s.lo_[k], node.start[k] - node.base_radius, node.end[k] - node.tip_radius});
            s.hi_[k] = std::max({s.hi_[k], node.start[k] + node.base_radius, node.end[k] + node.tip_radius});
        }
    s.canonical_ = canonical_of(s.nodes_);
    s.hash_ = sha256_hex(s.canonical_.data(), s.canonical_.size());
    return s;
}



}  // namespace cambium

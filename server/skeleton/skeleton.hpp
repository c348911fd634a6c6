// Skeleton: the immutable, resolved internode graph built from a validated spec.
//
// Contract: from_spec() takes a TreeSpec that spec::parse() accepted (it asserts, not
// validates). Internodes are stored sorted by id; parent and children are indices into
// that order. canonical() is a byte string that depends only on the geometry and graph
// (not on JSON key order, whitespace, number spelling or internode order in the request);
// hash() is the lowercase hex SHA-256 of canonical().
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "spec/spec.hpp"

namespace cambium {

struct Internode {
    int64_t id = 0;
    int32_t parent = -1;                 // index, -1 for the root
    std::array<double, 3> start{}, end{};
    double base_radius = 0, tip_radius = 0;
    double parent_t = 0;                 // where it starts on the parent's axis, in [0, 1]
    bool continuation = false;           // starts at the parent's end (parent_t == 1)
    std::vector<uint32_t> children;      // indices, sorted by id
    bool terminal = false;               // a branch tip: no child continues from its end in the
                                         // whole skeleton (without() keeps it: where tubes
                                         // continue the wood is not a tip)
    spec::Organ organ;                   // per-internode BlobTree options
    double length() const;
};

class Skeleton {
public:
    static Skeleton from_spec(const spec::TreeSpec& spec);
    // The skeleton without the internodes i with drop[i] != 0 (one flag per internode; a
    // dropped internode's children must be dropped too, and the root must stay: else
    // std::invalid_argument). The rest keep their ids, geometry, organs, parent_t and
    // continuation flags, in id order; bounds are those of the rest; canonical() and hash()
    // are the smaller skeleton's own (an engine keys its answers by the whole skeleton's).
    Skeleton without(const std::vector<char>& drop) const;

    const std::vector<Internode>& internodes() const { return nodes_; }
    size_t size() const { return nodes_.size(); }
    uint32_t root() const { return root_; }
    // Axis-aligned bounds of all internodes inflated by their radii.
    const std::array<double, 3>& lo() const { return lo_; }
    const std::array<double, 3>& hi() const { return hi_; }
    const std::string& canonical() const { return canonical_; }
    const std::string& hash() const { return hash_; }

    // Internode indices breadth first from the root: every parent before its children.
    std::vector<uint32_t> breadth_first() const;

private:
    std::vector<Internode> nodes_;
    uint32_t root_ = 0;
    std::array<double, 3> lo_{}, hi_{};
    std::string canonical_, hash_;
};

}  // namespace cambium

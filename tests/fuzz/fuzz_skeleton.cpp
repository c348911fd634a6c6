// Fuzz target: the skeleton canonicalizer and hash (server/skeleton) on specs that
// spec::parse accepted (the input is a spec document, as for fuzz_spec). Invariants:
// * the hash is the lowercase hex SHA-256 of the canonical form, which has one header
//   line and one line per internode;
// * canonicalization does not depend on the internode order of the request (the input
//   reversed and rotated gives the same canonical form);
// * re-canonicalization is stable: the skeleton's own internodes (sorted by id, as
//   Skeleton stores them) give the same canonical form again;
// * the JSON form of the spec (fuzz::spec_json) gives the same hash;
// * the graph is consistent: one root, children sorted by id and pointing back at their
//   parent, parent_t in [0, 1], continuation iff parent_t == 1, bounds ordered.
#include <algorithm>
#include <cstdint>
#include <string_view>

#include "core/sha256.hpp"
#include "fuzz_common.hpp"
#include "spec_json.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"

namespace {

void check_graph(const cambium::Skeleton& sk) {
    const auto& nodes = sk.internodes();
    size_t roots = 0;
    for (size_t i = 0; i < nodes.size(); ++i) {
        const auto& n = nodes[i];
        if (i > 0) FUZZ_CHECK(nodes[i - 1].id < n.id, "internodes not sorted by id at %zu", i);
        if (n.parent < 0) {
            ++roots;
            FUZZ_CHECK(sk.root() == i, "root index %u, parentless internode %zu", sk.root(), i);
        } else {
            const auto& ch = nodes[size_t(n.parent)].children;
            FUZZ_CHECK(std::find(ch.begin(), ch.end(), uint32_t(i)) != ch.end(), "internode %zu missing from its parent's children", i);
            FUZZ_CHECK(n.parent_t >= 0 && n.parent_t <= 1, "parent_t %g", n.parent_t);
            FUZZ_CHECK(!n.continuation || n.parent_t == 1, "continuation with parent_t %g", n.parent_t);
        }
        for (size_t c = 0; c < n.children.size(); ++c) {
            FUZZ_CHECK(n.children[c] < nodes.size() && nodes[n.children[c]].parent == int32_t(i), "child %u of %zu", n.children[c], i);
            if (c > 0) FUZZ_CHECK(n.children[c - 1] < n.children[c], "children of %zu not sorted", i);
        }
    }
    FUZZ_CHECK(roots == 1, "%zu roots", roots);
    for (int k = 0; k < 3; ++k) FUZZ_CHECK(sk.lo()[k] <= sk.hi()[k], "bounds axis %d: %g > %g", k, sk.lo()[k], sk.hi()[k]);
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    using namespace cambium;
    if (size > fuzz::kMaxInput) return -1;
    const std::string_view text(reinterpret_cast<const char*>(data), size);
    spec::TreeSpec s;
    if (!fuzz::accepted([&] { s = spec::parse(spec::parse_document(text, fuzz::kHttpMaxDepth), fuzz::fuzz_limits()); })) return 0;

    const Skeleton a = Skeleton::from_spec(s);
    const size_t n = a.size();
    FUZZ_CHECK(n == s.internodes.size(), "%zu internodes, spec has %zu", n, s.internodes.size());
    FUZZ_CHECK(a.hash() == sha256_hex(a.canonical().data(), a.canonical().size()), "hash is not sha256(canonical)");
    FUZZ_CHECK(a.hash().size() == 64 && a.hash().find_first_not_of("0123456789abcdef") == std::string::npos, "hash '%s'",
               a.hash().c_str());
    FUZZ_CHECK(size_t(std::count(a.canonical().begin(), a.canonical().end(), '\n')) == n + 1, "canonical has %zu lines for %zu internodes",
               size_t(std::count(a.canonical().begin(), a.canonical().end(), '\n')), n);
    check_graph(a);

    // Request order does not matter.
    spec::TreeSpec perm = s;
    std::reverse(perm.internodes.begin(), perm.internodes.end());
    std::rotate(perm.internodes.begin(), perm.internodes.begin() + (size % n), perm.internodes.end());
    const Skeleton b = Skeleton::from_spec(perm);
    FUZZ_CHECK(b.canonical() == a.canonical(), "canonical form depends on internode order:\n%.1000s\n%.1000s",
               a.canonical().c_str(), b.canonical().c_str());

    // Re-canonicalization of the skeleton's own (id-sorted) internodes.
    spec::TreeSpec again = s;
    again.internodes.clear();
    for (const auto& node : a.internodes()) {
        spec::Internode x;
        x.id = node.id;
        if (node.parent >= 0) x.parent = a.internodes()[size_t(node.parent)].id;
        x.start = node.start;
        x.end = node.end;
        x.base_radius = node.base_radius;
        x.tip_radius = node.tip_radius;
        x.organ = node.organ;
        again.internodes.push_back(x);
    }
    const Skeleton c = Skeleton::from_spec(again);
    FUZZ_CHECK(c.canonical() == a.canonical() && c.hash() == a.hash(), "re-canonicalization changed the form:\n%.1000s\n%.1000s",
               a.canonical().c_str(), c.canonical().c_str());

    // Through the JSON form of the spec.
    const std::string t = fuzz::spec_json(s).dump();
    spec::TreeSpec s2;
    try {
        s2 = spec::parse(spec::parse_document(t, fuzz::kHttpMaxDepth), fuzz::fuzz_limits());
    } catch (const Problem& p) {
        FUZZ_CHECK(false, "the JSON form of a valid spec is rejected: %s", p.what());
    }
    const Skeleton d = Skeleton::from_spec(s2);
    FUZZ_CHECK(d.hash() == a.hash(), "hash changed through the JSON form:\n%.1000s\n%.1000s", a.canonical().c_str(),
               d.canonical().c_str());
    return 0;
}

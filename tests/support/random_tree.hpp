// Seeded random tree specs for property tests (a small sympodial process like
// ../shared/bench/gen_tree.py: a continuation plus one or two laterals per internode,
// Leonardo's-rule radii). Tests print the seed (SCOPED_TRACE) so a failure can be replayed.
#pragma once
#include <cmath>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace cambium::test {

struct RandomTreeOptions {
    int internodes = 20;
    double voxel = 0.02;
    double spread_deg = 50;    // lateral angle from the parent axis
    double twig_radius = 0.03;
};

inline nlohmann::json random_tree(uint64_t seed, const RandomTreeOptions& o = {}) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> U(0, 1);
    struct Node { int parent; std::array<double, 3> s, e; double len; };
    std::vector<Node> nodes;
    struct Todo { int parent; std::array<double, 3> s, d; double len; };
    std::vector<Todo> frontier{{-1, {0, 0, 0}, {0, 0, 1}, 1.0}};
    auto normalize = [](std::array<double, 3> v) {
        const double n = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        return std::array<double, 3>{v[0] / n, v[1] / n, v[2] / n};
    };
    auto rotate_away = [&](const std::array<double, 3>& d, double deg) {
        // a random direction at angle deg from d
        std::array<double, 3> t{U(rng) - 0.5, U(rng) - 0.5, U(rng) - 0.5};
        const double dot = t[0] * d[0] + t[1] * d[1] + t[2] * d[2];
        t = normalize({t[0] - dot * d[0], t[1] - dot * d[1], t[2] - dot * d[2]});
        const double a = deg * M_PI / 180;
        return normalize({std::cos(a) * d[0] + std::sin(a) * t[0], std::cos(a) * d[1] + std::sin(a) * t[1],
                          std::cos(a) * d[2] + std::sin(a) * t[2]});
    };
    size_t head = 0;
    while (head < frontier.size() && int(nodes.size()) < o.internodes) {
        const Todo td = frontier[head++];
        Node n{td.parent, td.s, {td.s[0] + td.len * td.d[0], td.s[1] + td.len * td.d[1], td.s[2] + td.len * td.d[2]}, td.len};
        const int id = int(nodes.size());
        nodes.push_back(n);
        frontier.push_back({id, n.e, rotate_away(td.d, 8 * U(rng)), td.len * 0.9});
        const int lat = U(rng) < 0.6 ? 1 : 2;
        for (int k = 0; k < lat; ++k) frontier.push_back({id, n.e, rotate_away(td.d, o.spread_deg + 20 * U(rng)), td.len * 0.7});
    }
    std::vector<std::vector<int>> kids(nodes.size());
    for (size_t i = 1; i < nodes.size(); ++i) kids[nodes[i].parent].push_back(int(i));
    std::vector<double> base(nodes.size());
    for (size_t i = nodes.size(); i-- > 0;) {
        double s = 0;
        for (int k : kids[i]) s += std::pow(base[k], 2.5);
        base[i] = kids[i].empty() ? o.twig_radius : std::pow(s, 1 / 2.5);
    }
    nlohmann::json arr = nlohmann::json::array();
    for (size_t i = 0; i < nodes.size(); ++i) {
        double tip = o.twig_radius * 0.8;
        for (int k : kids[i]) tip = std::max(tip, base[k]);
        tip = std::min(tip, base[i]);
        arr.push_back({{"id", i}, {"parent", nodes[i].parent < 0 ? nlohmann::json(nullptr) : nlohmann::json(nodes[i].parent)},
                       {"start", nodes[i].s}, {"end", nodes[i].e}, {"base_radius", base[i]}, {"tip_radius", tip}});
    }
    return {{"skeleton", {{"internodes", arr}}}, {"model", {{"type", "blobtree"}}}, {"mesh", {{"voxel_size", o.voxel}}}};
}

}  // namespace cambium::test

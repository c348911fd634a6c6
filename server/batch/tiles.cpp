#include "batch/tiles.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <limits>
#include <map>

#include "core/sha256.hpp"
#include "encode/features.hpp"
#include "encode/scene.hpp"

namespace cambium::batch {

namespace {
using nlohmann::json;
using Box = std::array<double, 6>;  // lo x y z, hi x y z

Box empty_box() {
    const double inf = std::numeric_limits<double>::infinity();
    return {inf, inf, inf, -inf, -inf, -inf};
}
void grow(Box& b, const Box& o) {
    for (int k = 0; k < 3; ++k) b[k] = std::min(b[k], o[k]), b[3 + k] = std::max(b[3 + k], o[3 + k]);
}

// The tree's bounds (its metadata's, z-up) through the instance's row-major matrix.
Box instance_box(const json& meta, const std::array<double, 16>& m) {
    Box b = empty_box();
    const json& bounds = meta.at("bounds");
    const std::array<double, 3> lo{bounds["min"][0].get<double>(), bounds["min"][1].get<double>(), bounds["min"][2].get<double>()};
    const std::array<double, 3> hi{bounds["max"][0].get<double>(), bounds["max"][1].get<double>(), bounds["max"][2].get<double>()};
    for (int c = 0; c < 8; ++c) {
        const std::array<double, 3> p{c & 1 ? hi[0] : lo[0], c & 2 ? hi[1] : lo[1], c & 4 ? hi[2] : lo[2]};
        Box q;
        for (int r = 0; r < 3; ++r) {
            const double v = m[4 * r] * p[0] + m[4 * r + 1] * p[1] + m[4 * r + 2] * p[2] + m[4 * r + 3];
            q[r] = q[3 + r] = v;
        }
        grow(b, q);
    }
    return b;
}

struct Tile {
    std::array<double, 4> cell;  // x0 y0 x1 y1 of the quadtree cell
    std::vector<size_t> instances;
    std::vector<Tile> children;
    int height = 0;
    Box box = empty_box();
    double error = 0;
};

void split(Tile& t, const std::vector<ForestInstance>& inst, int depth) {
    if (t.instances.size() <= kTileInstances || depth >= kMaxTileDepth) return;
    const double mx = 0.5 * (t.cell[0] + t.cell[2]), my = 0.5 * (t.cell[1] + t.cell[3]);
    for (int q = 0; q < 4; ++q) {
        Tile c;
        c.cell = {q & 1 ? mx : t.cell[0], q & 2 ? my : t.cell[1], q & 1 ? t.cell[2] : mx, q & 2 ? t.cell[3] : my};
        for (size_t i : t.instances) {
            const double x = inst[i].matrix[3], y = inst[i].matrix[7];
            const bool east = x >= mx, north = y >= my;
            if (east == bool(q & 1) && north == bool(q & 2)) c.instances.push_back(i);
        }
        if (!c.instances.empty()) t.children.push_back(std::move(c));
    }
    if (t.children.size() == 1 && t.children[0].instances.size() == t.instances.size()) {
        // All in one quadrant (a clump): split that cell instead of adding an empty level.
        Tile only = std::move(t.children[0]);
        t.children.clear();
        t.cell = only.cell;
        split(t, inst, depth + 1);
        return;
    }
    for (Tile& c : t.children) split(c, inst, depth + 1);
}

int heights(Tile& t) {
    int h = -1;
    for (Tile& c : t.children) h = std::max(h, heights(c));
    return t.height = h + 1;
}

size_t depth_of(const Tile& t) {
    size_t d = 0;
    for (const Tile& c : t.children) d = std::max(d, depth_of(c) + 1);
    return d;
}

}  // namespace

TilesetOutput make_tileset(const TilesetInput& in, cache::Store& store) {
    const ForestPlan& plan = *in.plan;
    TilesetOutput out;
    std::vector<Box> boxes(plan.instances.size());
    Tile root;
    root.cell = {std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
                 -std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()};
    for (size_t i = 0; i < plan.instances.size(); ++i) {
        boxes[i] = instance_box(in.metas[plan.instances[i].tree], plan.instances[i].matrix);
        const double x = plan.instances[i].matrix[3], y = plan.instances[i].matrix[7];
        root.cell = {std::min(root.cell[0], x), std::min(root.cell[1], y), std::max(root.cell[2], x), std::max(root.cell[3], y)};
        root.instances.push_back(i);
    }
    split(root, plan.instances, 0);
    heights(root);

    // Per instance, the columns of the property table (rows: the instance's index in the plan).
    const json schema = {
        {"id", "cambium_forest"},
        {"classes",
         {{"tree",
           {{"name", "Tree"},
            {"properties",
             {{"species", {{"type", "STRING"}, {"description", "Species preset, or empty for a spec of its own"}}},
              {"seed", {{"type", "SCALAR"}, {"componentType", "INT32"}, {"description", "The preset's seed (-1: none)"}}},
              {"height", {{"type", "SCALAR"}, {"componentType", "FLOAT32"}, {"description", "Placed height, metres"}}},
              {"trunk_diameter",
               {{"type", "SCALAR"}, {"componentType", "FLOAT32"}, {"description", "Placed diameter at the root, metres"}}},
              {"skeleton_hash", {{"type", "STRING"}, {"description", "SHA-256 of the canonical skeleton"}}}}}}}}}};
    auto tree_species = [&](size_t t) -> std::string {
        const ForestTree& ft = plan.trees[t];
        return ft.spec->species ? ft.spec->species->name : std::string();
    };
    auto tree_seed = [&](size_t t) -> double {
        const json& d = plan.trees[t].document;
        if (!d.contains("species")) return -1.0;  // a spec of its own
        const auto seed = d.find("seed");
        return seed != d.end() && seed->is_number_integer() ? seed->get<double>() : 0.0;
    };
    auto root_radius = [&](size_t t) {
        double r = 0;
        for (const spec::Internode& n : plan.trees[t].spec->internodes)
            if (!n.parent) r = std::max(r, n.base_radius);
        return r;
    };

    std::function<json(Tile&)> emit = [&](Tile& t) -> json {
        json children = json::array();
        double child_error = 0;
        for (Tile& c : t.children) {
            children.push_back(emit(c));
            grow(t.box, c.box);
            child_error = std::max(child_error, c.error);
        }
        // The content: the tile's instances at their trees' levels min(height, last).
        std::map<size_t, std::vector<size_t>> by_tree;
        for (size_t i : t.instances) by_tree[plan.instances[i].tree].push_back(i);
        std::vector<encode::SceneTree> scene;
        std::map<std::string, std::vector<uint32_t>> rows;
        std::vector<size_t> order;  // row -> instance
        std::string identity = "cambium-tile-v1\n";
        double error = 0;
        for (const auto& [tree, list] : by_tree) {
            const size_t level = std::min<size_t>(size_t(t.height), in.glbs[tree].size() - 1);
            if (level > 0 && !in.chains[tree].is_null())
                error = std::max(error, in.chains[tree][level]["switch_distance"].get<double>() / in.switch_factor);
            encode::SceneTree st;
            st.glb = in.glbs[tree][level].get();
            st.name = "tree " + std::to_string(tree);
            std::vector<uint32_t>& r = rows[st.name];
            for (size_t i : list) {
                st.instances.push_back(plan.instances[i].placement);
                r.push_back(uint32_t(order.size()));
                order.push_back(i);
                grow(t.box, boxes[i]);
            }
            identity += in.keys[tree] + "/" + std::to_string(level) + "\n";
            scene.push_back(std::move(st));
        }
        std::vector<encode::FeatureColumn> cols(5);
        cols[0].name = "species", cols[1].name = "seed", cols[2].name = "height", cols[3].name = "trunk_diameter",
        cols[4].name = "skeleton_hash";
        for (size_t i : order) {
            const ForestInstance& fi = plan.instances[i];
            const double s = (fi.placement.scale[0] + fi.placement.scale[1]) / 2;
            cols[0].strings.push_back(tree_species(fi.tree));
            cols[1].numbers.push_back(tree_seed(fi.tree));
            cols[2].numbers.push_back(boxes[i][5] - boxes[i][2]);
            cols[3].numbers.push_back(2 * root_radius(fi.tree) * s);
            cols[4].strings.push_back(plan.trees[fi.tree].key.skeleton_hash);
        }
        const std::vector<uint8_t> glb = encode::add_instance_features(encode::encode_instanced_scene(scene), schema,
                                                                       "tree", order.size(), cols, rows);
        const std::string key = sha256_hex(glb.data(), glb.size());
        if (!store.get(key)) {
            cache::Entry e;
            e.bytes = std::make_shared<const std::vector<uint8_t>>(glb);
            e.meta = {{"key", key}, {"format", "glb"}, {"bytes", glb.size()}, {"tile", true}, {"instances", order.size()}};
            store.put(key, e);
        }
        ++out.tiles;
        ++out.contents;
        out.bytes += glb.size();
        t.error = t.children.empty() ? 0.0 : std::max(error, child_error);
        const double cx = 0.5 * (t.box[0] + t.box[3]), cy = 0.5 * (t.box[1] + t.box[4]), cz = 0.5 * (t.box[2] + t.box[5]);
        const double hx = std::max(0.5 * (t.box[3] - t.box[0]), 1e-3), hy = std::max(0.5 * (t.box[4] - t.box[1]), 1e-3),
                     hz = std::max(0.5 * (t.box[5] - t.box[2]), 1e-3);
        json tile = {{"boundingVolume", {{"box", {cx, cy, cz, hx, 0, 0, 0, hy, 0, 0, 0, hz}}}},
                     {"geometricError", t.error},
                     {"content", {{"uri", key + ".glb"}}}};
        if (!children.empty()) tile["children"] = std::move(children);
        return tile;
    };
    json root_tile = emit(root);
    root_tile["refine"] = "REPLACE";
    out.depth = depth_of(root);
    out.geometric_error = std::max(1.0, 2 * root.error);
    const json tileset = {{"asset", {{"version", "1.1"}, {"generator", "cambium"}}},
                          {"geometricError", out.geometric_error},
                          {"root", root_tile}};
    const std::string text = tileset.dump();
    out.key = sha256_hex(text.data(), text.size());
    out.bytes += text.size();
    if (!store.get(out.key)) {
        cache::Entry e;
        e.bytes = std::make_shared<const std::vector<uint8_t>>(text.begin(), text.end());
        e.meta = {{"key", out.key}, {"format", "json"}, {"bytes", text.size()}, {"tileset", true}};
        store.put(out.key, e);
    }
    return out;
}

}  // namespace cambium::batch

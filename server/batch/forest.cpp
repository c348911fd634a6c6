#include "batch/forest.hpp"

#include <cmath>
#include <unordered_map>

#include "core/problem.hpp"
#include "foliage/foliage.hpp"

namespace cambium::batch {
namespace {

using nlohmann::json;

Problem invalid(const std::string& detail, const std::string& pointer) {
    return Problem(422, "invalid-batch", "Invalid batch", detail, pointer);
}

Problem limit(const std::string& detail, const std::string& pointer) {
    return Problem(422, "limit-exceeded", "Limit exceeded", detail, pointer);
}

// RFC 6901 escaping of one reference token.
std::string escape(const std::string& s) {
    std::string out;
    for (char c : s) {
        if (c == '~')
            out += "~0";
        else if (c == '/')
            out += "~1";
        else
            out += c;
    }
    return out;
}

double number(const json& v, const std::string& ptr, const char* what) {
    if (!v.is_number()) throw invalid(std::string(what) + " must be a number, got " + v.type_name(), ptr);
    const double d = v.get<double>();
    if (!std::isfinite(d)) throw invalid(std::string(what) + " must be finite", ptr);
    return d;
}

void check_coordinate(double v, const std::string& ptr, double max) {
    if (std::fabs(v) > max) throw limit("|coordinate| exceeds the limit of " + std::to_string(max), ptr);
}

// T R S from doubles (the float Placement would put 3e-8 where a 90 degree turn has 0).
std::array<double, 16> trs_matrix(const std::array<double, 3>& t, const std::array<double, 4>& q,
                                  const std::array<double, 3>& sc) {
    const double x = q[0], y = q[1], z = q[2], w = q[3];
    const double r[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)},
                            {2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)},
                            {2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)}};
    std::array<double, 16> m{};
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) m[4 * i + j] = r[i][j] * sc[size_t(j)];
        m[4 * i + 3] = t[size_t(i)];
    }
    m[15] = 1;
    return m;
}

// Parses one spec document (after defaults) with the pointer prefix of where it came from.
spec::TreeSpec parse_at(const json& doc, const Engine& eng, const std::string& prefix, spec::ParseBudget& budget) {
    try {
        return spec::parse(doc, eng.limits(), &budget);
    } catch (const Problem& p) {
        throw Problem(p.status, p.type, p.title, p.detail, prefix + p.pointer);
    }
}

}  // namespace

double ForestPlan::total_cost() const {
    double c = 0;
    for (const ForestTree& t : trees) c += t.cost;
    return c;
}

bool decompose(const std::array<double, 16>& m, encode::Placement& out, std::string& why) {
    for (double v : m)
        if (!std::isfinite(v)) {
            why = "the matrix has a non-finite element";
            return false;
        }
    if (std::fabs(m[12]) > 1e-9 || std::fabs(m[13]) > 1e-9 || std::fabs(m[14]) > 1e-9 || std::fabs(m[15] - 1) > 1e-9) {
        why = "the last row must be 0 0 0 1 (an affine transform)";
        return false;
    }
    double c[3][3], s[3];
    for (int j = 0; j < 3; ++j) {
        s[j] = std::sqrt(m[j] * m[j] + m[4 + j] * m[4 + j] + m[8 + j] * m[8 + j]);
        if (!(s[j] > 1e-9)) {
            why = "column " + std::to_string(j) + " has zero length (a degenerate scale)";
            return false;
        }
        for (int i = 0; i < 3; ++i) c[i][j] = m[4 * i + j] / s[j];
    }
    for (int a = 0; a < 3; ++a)
        for (int b = a + 1; b < 3; ++b) {
            const double d = c[0][a] * c[0][b] + c[1][a] * c[1][b] + c[2][a] * c[2][b];
            if (std::fabs(d) > 1e-4) {
                why = "columns " + std::to_string(a) + " and " + std::to_string(b) +
                      " are not orthogonal (shear cannot be instanced)";
                return false;
            }
        }
    const double det = c[0][0] * (c[1][1] * c[2][2] - c[1][2] * c[2][1]) -
                       c[0][1] * (c[1][0] * c[2][2] - c[1][2] * c[2][0]) +
                       c[0][2] * (c[1][0] * c[2][1] - c[1][1] * c[2][0]);
    if (det < 0) {
        why = "the matrix mirrors (negative determinant); glTF instancing needs a rotation";
        return false;
    }
    // Rotation matrix -> unit quaternion (Shepperd: the largest of w, x, y, z first).
    double q[4];  // x, y, z, w
    const double tr = c[0][0] + c[1][1] + c[2][2];
    if (tr > 0) {
        const double r = std::sqrt(1 + tr) * 2;
        q[3] = r / 4, q[0] = (c[2][1] - c[1][2]) / r, q[1] = (c[0][2] - c[2][0]) / r, q[2] = (c[1][0] - c[0][1]) / r;
    } else if (c[0][0] > c[1][1] && c[0][0] > c[2][2]) {
        const double r = std::sqrt(1 + c[0][0] - c[1][1] - c[2][2]) * 2;
        q[3] = (c[2][1] - c[1][2]) / r, q[0] = r / 4, q[1] = (c[0][1] + c[1][0]) / r, q[2] = (c[0][2] + c[2][0]) / r;
    } else if (c[1][1] > c[2][2]) {
        const double r = std::sqrt(1 + c[1][1] - c[0][0] - c[2][2]) * 2;
        q[3] = (c[0][2] - c[2][0]) / r, q[0] = (c[0][1] + c[1][0]) / r, q[1] = r / 4, q[2] = (c[1][2] + c[2][1]) / r;
    } else {
        const double r = std::sqrt(1 + c[2][2] - c[0][0] - c[1][1]) * 2;
        q[3] = (c[1][0] - c[0][1]) / r, q[0] = (c[0][2] + c[2][0]) / r, q[1] = (c[1][2] + c[2][1]) / r, q[2] = r / 4;
    }
    const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    for (int k = 0; k < 4; ++k) out.rotation[size_t(k)] = float(q[k] / n);
    for (int k = 0; k < 3; ++k) {
        out.scale[size_t(k)] = float(s[k]);
        out.translation[size_t(k)] = float(m[4 * k + 3]);
    }
    return true;
}

ForestPlan plan_forest(const json& doc, const Engine& eng, const ForestLimits& lim, const CancelCheck& cancelled,
                       size_t* work) {
    if (!doc.is_object()) throw invalid(std::string("a batch is a JSON object, got ") + doc.type_name(), "");
    for (const auto& [k, v] : doc.items())
        if (k != "trees" && k != "specs" && k != "defaults" && k != "name" && k != "output")
            throw invalid("unknown member \"" + k + "\" (a batch has trees, specs, defaults, name, output)",
                          "/" + escape(k));
    ForestPlan plan;
    if (auto o = doc.find("output"); o != doc.end()) {
        if (!o->is_string() || (*o != "scene" && *o != "3dtiles"))
            throw invalid("output must be \"scene\" or \"3dtiles\"", "/output");
        plan.tiles = *o == "3dtiles";
    }
    if (auto n = doc.find("name"); n != doc.end()) {
        if (!n->is_string() || n->get<std::string>().size() > 200)
            throw invalid("name must be a string of at most 200 bytes", "/name");
        plan.name = n->get<std::string>();
    }
    json defaults = json::object();
    if (auto d = doc.find("defaults"); d != doc.end()) {
        if (!d->is_object())
            throw invalid(std::string("defaults must be an object, got ") + d->type_name(), "/defaults");
        defaults = *d;
    }
    const json* specs = nullptr;
    if (auto s = doc.find("specs"); s != doc.end()) {
        if (!s->is_object()) throw invalid(std::string("specs must be an object, got ") + s->type_name(), "/specs");
        if (s->size() > lim.max_named_specs)
            throw limit(
                std::to_string(s->size()) + " named specs exceed the limit of " + std::to_string(lim.max_named_specs),
                "/specs");
        for (const auto& [k, v] : s->items())
            if (!v.is_object())
                throw invalid(std::string("a named spec must be an object, got ") + v.type_name(),
                              "/specs/" + escape(k));
        specs = &*s;
    }
    auto t = doc.find("trees");
    if (t == doc.end()) throw invalid("missing required member \"trees\"", "/trees");
    if (!t->is_array()) throw invalid(std::string("trees must be an array, got ") + t->type_name(), "/trees");
    if (t->empty()) throw invalid("trees is empty", "/trees");
    if (t->size() > lim.max_instances)
        throw limit(std::to_string(t->size()) + " trees exceed the limit of " + std::to_string(lim.max_instances) +
                        " instances per batch",
                    "/trees");

    const double max_coord = eng.limits().max_coordinate;
    spec::ParseBudget budget(lim.max_work, "--max-batch-work", cancelled);
    double cost = 0, scene_leaves = 0;
    std::unordered_map<std::string, size_t> by_text;     // spec document text -> tree index
    std::unordered_map<std::string, size_t> by_request;  // RequestKey::request -> tree index
    std::vector<size_t> text_tree;                       // by_text value -> tree index
    std::unordered_map<std::string, size_t> by_name;     // "spec": NAME -> tree index (the
                                                         // same merged text every time)
    // The tree of a spec document (before defaults) that sptr points at, found or added.
    auto tree_of = [&](const json& sdoc, const std::string& sptr, const std::string& ptr) -> size_t {
        json merged = defaults;
        merged.merge_patch(sdoc);
        // A tileset's tiles draw coarser levels higher up: every tree has its chain.
        if (plan.tiles && !merged.contains("lod")) merged["lod"] = "auto";
        if (auto f = merged.find("format"); f != merged.end() && !(f->is_string() && *f == "glb"))
            throw invalid("the trees of a batch are .glb meshes: \"format\" may only be \"glb\"", sptr + "/format");
        if (merged.contains("thumbnail"))
            throw invalid("\"thumbnail\" applies to POST /v1/meshes, not to the trees of a batch", sptr + "/thumbnail");

        std::string text = merged.dump();
        if (auto it = by_text.find(text); it != by_text.end()) return text_tree[it->second];
        throw_if_cancelled(cancelled);
        auto parsed = std::make_shared<spec::TreeSpec>(parse_at(merged, eng, sptr, budget));
        // The tree keeps its leaves (the scene composes them with its placements); the
        // same key as a POST /v1/meshes of the spec.
        double leaves = 0;
        RequestKey key = eng.key_for(*parsed, Format::glb, &leaves);
        // The per-tree limit POST /v1/meshes has, before any compute. A "species" tree has
        // no spec to set its density in: its own pointer then.
        if (sptr != ptr) foliage::check_count(leaves, sptr + "/foliage");
        else if (leaves > foliage::kMaxLeavesPerTree)
            throw limit("the foliage would have about " + std::to_string(uint64_t(std::llround(leaves))) +
                            " leaves, beyond the limit of " +
                            std::to_string(uint64_t(foliage::kMaxLeavesPerTree)) +
                            " per tree; lower \"foliage\": {\"density\"} in \"defaults\"",
                        ptr);
        size_t tree_index;
        if (auto r = by_request.find(key.request); r != by_request.end()) {
            tree_index = r->second;
        } else {
            if (plan.trees.size() >= lim.max_unique_trees)
                throw limit("more than " + std::to_string(lim.max_unique_trees) + " distinct trees in one batch", ptr);
            tree_index = plan.trees.size();
            ForestTree ft;
            ft.cost = spec::estimate_voxels(parsed->internodes, parsed->mesh.voxel_size);
            if (ft.cost > lim.max_cost - cost) {
                char b[200];
                std::snprintf(b, sizeof b,
                              "the distinct trees up to this one need an estimated %.3g voxels, beyond the batch "
                              "limit of %.3g (--max-batch-cost)",
                              cost + ft.cost, lim.max_cost);
                throw limit(b, ptr);
            }
            cost += ft.cost;
            ft.leaves = leaves;
            ft.spec = std::move(parsed);
            ft.document = merged;
            ft.key = std::move(key);
            ft.pointer = sptr;
            by_request.emplace(ft.key.request, tree_index);
            plan.trees.push_back(std::move(ft));
        }
        by_text.emplace(std::move(text), text_tree.size());
        text_tree.push_back(tree_index);
        return tree_index;
    };
    plan.instances.reserve(t->size());
    for (size_t i = 0; i < t->size(); ++i) {
        const json& tree = (*t)[i];
        const std::string ptr = "/trees/" + std::to_string(i);
        if (!tree.is_object()) throw invalid(std::string("a tree must be an object, got ") + tree.type_name(), ptr);
        for (const auto& [k, v] : tree.items())
            if (k != "spec" && k != "species" && k != "seed" && k != "position" && k != "rotation_z" && k != "scale" &&
                k != "transform")
                throw invalid("unknown member \"" + k +
                                  "\" (a tree has spec or species and seed, and position, rotation_z and scale or "
                                  "transform)",
                              ptr + "/" + escape(k));
        // The tree's spec document and where errors in it point.
        json sdoc;
        std::string sptr, named;  // named: "spec": NAME
        const bool has_spec = tree.contains("spec"), has_species = tree.contains("species");
        if (has_spec == has_species) throw invalid("a tree needs exactly one of \"spec\" and \"species\"", ptr);
        if (has_spec) {
            if (tree.contains("seed"))
                throw invalid("\"seed\" goes with \"species\" (inside a spec, give it there)", ptr + "/seed");
            const json& s = tree["spec"];
            if (s.is_string()) {
                const std::string name = s.get<std::string>();
                if (!specs || !specs->contains(name))
                    throw invalid("no spec \"" + name.substr(0, 100) + "\" in specs", ptr + "/spec");
                named = name;
                sptr = "/specs/" + escape(name);
            } else if (s.is_object()) {
                sdoc = s;
                sptr = ptr + "/spec";
            } else {
                throw invalid(
                    std::string("spec must be a spec object or the name of one in specs, got ") + s.type_name(),
                    ptr + "/spec");
            }
        } else {
            sdoc = json{{"species", tree["species"]}};
            if (tree.contains("seed")) sdoc["seed"] = tree["seed"];
            sptr = ptr;
        }
        size_t tree_index;
        if (named.empty()) {
            tree_index = tree_of(sdoc, sptr, ptr);
        } else if (auto known = by_name.find(named); known != by_name.end()) {
            tree_index = known->second;  // merged and parsed before: no copy, no text
        } else {
            tree_index = tree_of((*specs)[named], sptr, ptr);
            by_name.emplace(named, tree_index);
        }

        // Placement.
        ForestInstance inst;
        inst.tree = tree_index;
        if (auto tr = tree.find("transform"); tr != tree.end()) {
            for (const char* k : {"position", "rotation_z", "scale"})
                if (tree.contains(k))
                    throw invalid(std::string("\"transform\" replaces \"") + k + "\": give one or the other",
                                  ptr + "/" + k);
            if (!tr->is_array() || tr->size() != 4)
                throw invalid("transform must be 4 rows of 4 numbers", ptr + "/transform");
            for (size_t r = 0; r < 4; ++r) {
                const json& row = (*tr)[r];
                const std::string rp = ptr + "/transform/" + std::to_string(r);
                if (!row.is_array() || row.size() != 4) throw invalid("a transform row must be 4 numbers", rp);
                for (size_t c = 0; c < 4; ++c)
                    inst.matrix[4 * r + c] = number(row[c], rp + "/" + std::to_string(c), "a matrix element");
            }
            for (size_t r = 0; r < 3; ++r)
                check_coordinate(inst.matrix[4 * r + 3], ptr + "/transform/" + std::to_string(r) + "/3", max_coord);
            std::string why;
            if (!decompose(inst.matrix, inst.placement, why)) throw invalid("transform: " + why, ptr + "/transform");
        } else {
            std::array<double, 3> tr_d{0, 0, 0}, sc_d{1, 1, 1};
            std::array<double, 4> q_d{0, 0, 0, 1};
            if (auto p = tree.find("position"); p != tree.end()) {
                if (!p->is_array() || p->size() != 3) throw invalid("position must be [x, y, z]", ptr + "/position");
                for (size_t k = 0; k < 3; ++k) {
                    const std::string pp = ptr + "/position/" + std::to_string(k);
                    const double v = number((*p)[k], pp, "a coordinate");
                    check_coordinate(v, pp, max_coord);
                    tr_d[k] = v;
                }
            }
            if (auto r = tree.find("rotation_z"); r != tree.end()) {
                const double deg = number(*r, ptr + "/rotation_z", "rotation_z");
                if (std::fabs(deg) > 1e6) throw limit("|rotation_z| exceeds 1e6 degrees", ptr + "/rotation_z");
                const double turn = std::remainder(deg, 360.0);  // exact quarter turns stay exact
                const double half = turn * M_PI / 360.0;
                q_d = {0, 0, std::sin(half), std::cos(half)};
                if (std::fabs(std::fabs(turn) - 180) < 1e-12) q_d = {0, 0, turn > 0 ? 1.0 : -1.0, 0};
            }
            if (auto s = tree.find("scale"); s != tree.end()) {
                auto one = [&](const json& v, const std::string& sp) {
                    const double d = number(v, sp, "scale");
                    if (!(d > 0) || d > 1e6) throw invalid("scale must be in (0, 1e6]", sp);
                    return d;
                };
                if (s->is_array()) {
                    if (s->size() != 3) throw invalid("scale must be a number or [sx, sy, sz]", ptr + "/scale");
                    for (size_t k = 0; k < 3; ++k) sc_d[k] = one((*s)[k], ptr + "/scale/" + std::to_string(k));
                } else {
                    const double v = one(*s, ptr + "/scale");
                    sc_d = {v, v, v};
                }
            }
            for (size_t k = 0; k < 3; ++k) {
                inst.placement.translation[k] = float(tr_d[k]);
                inst.placement.scale[k] = float(sc_d[k]);
            }
            for (size_t k = 0; k < 4; ++k) inst.placement.rotation[k] = float(q_d[k]);
            inst.matrix = trs_matrix(tr_d, q_d, sc_d);
        }
        ForestTree& ft = plan.trees[tree_index];
        ++ft.instances;
        scene_leaves += ft.leaves;
        if (scene_leaves > lim.max_scene_leaves) {
            char b[400];
            std::snprintf(b, sizeof b,
                          "the scene's leaves up to this tree are an estimated %.3g (this tree's spec at %s: %.3g "
                          "leaves x %zu placements so far), beyond the limit of %.3g (--max-scene-leaves); lower "
                          "\"foliage\": {\"density\"} or set \"foliage\": {\"enabled\": false} in its spec or "
                          "in \"defaults\"",
                          scene_leaves, ft.pointer.c_str(), ft.leaves, ft.instances, lim.max_scene_leaves);
            throw limit(b, ptr);
        }
        plan.instances.push_back(inst);
    }
    if (work) *work = budget.used;
    return plan;
}

}  // namespace cambium::batch

// Instanced scenes (see scene.hpp): the trees' .glb documents are merged index by index
// (accessors, buffer views, materials, meshes shifted by what came before, their BIN chunks
// concatenated at 4-byte boundaries), then each tree gets its placement accessors and a
// node carrying EXT_mesh_gpu_instancing; a tree's leaf nodes become nodes of their own whose
// instances compose the tree's placements with the leaves'. Written by hand: no Debian glTF library merges
// documents (draco::Scene can hold instances but re-encodes every mesh, the slowest stage).
#include "encode/scene.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include "core/sha256.hpp"
#include "encode/encode.hpp"
#include "encode/instances.hpp"

namespace cambium::encode {
namespace {

using nlohmann::json;

constexpr int kFloat = 5126;
constexpr const char* kInstancing = "EXT_mesh_gpu_instancing";
constexpr const char* kLod = "MSFT_lod";
constexpr const char* kMeshopt = "EXT_meshopt_compression";
constexpr const char* kQuantization = "KHR_mesh_quantization";
constexpr uint64_t kDropped = std::numeric_limits<uint64_t>::max();

[[noreturn]] void fail(const std::string& what) { throw std::runtime_error("scene: " + what); }

uint64_t index_of(const json& v, const char* what) {
    if (v.is_number_unsigned()) return v.get<uint64_t>();
    if (v.is_number_integer() && v.get<int64_t>() >= 0) return uint64_t(v.get<int64_t>());
    fail(std::string(what) + " is not a non-negative integer");
}

// A copy of `arr` (an array or absent) as an array.
json array_of(const json& doc, const char* key) {
    auto it = doc.find(key);
    if (it == doc.end()) return json::array();
    if (!it->is_array()) fail(std::string("\"") + key + "\" is not an array");
    return *it;
}

// obj[key], an index into a tree's array, as the scene's: map[i] (kDropped: not in the scene).
void remap(json& obj, const char* key, const std::vector<uint64_t>& map, const char* what) {
    auto it = obj.find(key);
    if (it == obj.end()) return;
    const uint64_t i = index_of(*it, what);
    if (i >= map.size()) fail(std::string(what) + " index out of range");
    if (map[i] == kDropped) fail(std::string(what) + " refers to a leaf node's instance data");
    *it = map[i];
}

// The scene's index of each kept element of a tree's array (the kept ones numbered from base).
std::vector<uint64_t> renumber(const std::vector<bool>& keep, uint64_t base) {
    std::vector<uint64_t> map(keep.size(), kDropped);
    for (size_t i = 0; i < keep.size(); ++i)
        if (keep[i]) map[i] = base++;
    return map;
}

// The translation and uniform scale of the node holding mesh `m` of a tree's document
// (a meshopt tree's KHR_mesh_quantization dequantization; identity for a Draco tree).
struct Dequant {
    std::array<double, 3> t{0, 0, 0};
    double s = 1;
    bool operator==(const Dequant& o) const { return t == o.t && s == o.s; }
};

Dequant dequant_of(const json& doc, uint64_t m) {
    Dequant d;
    for (const json& n : array_of(doc, "nodes")) {
        if (!n.is_object() || !n.contains("mesh") || index_of(n.at("mesh"), "node.mesh") != m) continue;
        if (n.contains("rotation") || n.contains("matrix")) fail("a mesh node with a rotation or matrix is not supported");
        if (auto it = n.find("translation"); it != n.end())
            for (int k = 0; k < 3; ++k) d.t[k] = it->at(k).get<double>();
        if (auto it = n.find("scale"); it != n.end()) {
            d.s = it->at(0).get<double>();
            if (it->at(1).get<double>() != d.s || it->at(2).get<double>() != d.s) fail("a mesh node scale is not uniform");
        }
        break;
    }
    return d;
}

// Instance * dequantization as one placement: T R S (t_q + s_q x) = (T + R S t_q) R (S s_q) x.
Placement folded(const Placement& p, const Dequant& d) {
    const double qx = p.rotation[0], qy = p.rotation[1], qz = p.rotation[2], qw = p.rotation[3];
    const double v[3] = {p.scale[0] * d.t[0], p.scale[1] * d.t[1], p.scale[2] * d.t[2]};
    const double c1[3] = {qy * v[2] - qz * v[1], qz * v[0] - qx * v[2], qx * v[1] - qy * v[0]};  // q x v
    const double c2[3] = {qy * c1[2] - qz * c1[1], qz * c1[0] - qx * c1[2], qx * c1[1] - qy * c1[0]};
    Placement out = p;
    for (int k = 0; k < 3; ++k) {
        out.translation[k] = float(p.translation[k] + v[k] + 2 * (qw * c1[k] + c2[k]));
        out.scale[k] = float(p.scale[k] * d.s);
    }
    return out;
}

// ---- leaves

// A leaf node of a tree's document (add_instanced_meshes' EXT_mesh_gpu_instancing children
// of the root): its mesh, the accessors of its instance attributes and its instances.
struct LeafNode {
    uint64_t mesh = 0;
    std::vector<uint64_t> accessors;
    InstancedMesh instances;  // decode_instances: dequantized, in the tree's z-up frame
};

std::vector<LeafNode> leaf_nodes(size_t t, const std::vector<uint8_t>& glb, const json& doc, size_t n_meshes,
                                 size_t n_accessors) {
    const std::string tree = "tree " + std::to_string(t);
    std::vector<LeafNode> out;
    for (const json& n : array_of(doc, "nodes")) {
        if (!n.is_object()) continue;
        auto ext = n.find("extensions");
        if (ext == n.end() || !ext->is_object() || !ext->contains(kInstancing)) continue;
        if (n.contains("rotation") || n.contains("matrix") || n.contains("children"))
            fail(tree + ": a leaf node with a rotation, a matrix or children is not supported");
        if (auto sc = n.find("scale"); sc != n.end())
            if (!sc->is_array() || sc->size() != 3 || sc->at(1) != sc->at(0) || sc->at(2) != sc->at(0))
                fail(tree + ": a leaf node's scale is not uniform");
        LeafNode ln;
        ln.mesh = index_of(n.at("mesh"), "leaf node mesh");
        if (ln.mesh >= n_meshes) fail(tree + ": a leaf node's mesh is out of range");
        const json& attributes = ext->at(kInstancing).at("attributes");
        if (!attributes.is_object()) fail(tree + ": a leaf node's attributes are not an object");
        for (const auto& [name, a] : attributes.items()) {
            const uint64_t i = index_of(a, "leaf instance accessor");
            if (i >= n_accessors) fail(tree + ": leaf instance attribute " + name + " out of range");
            ln.accessors.push_back(i);
        }
        out.push_back(std::move(ln));
    }
    if (out.empty()) return out;
    std::vector<InstancedMesh> decoded = decode_instances(glb);  // its instancing nodes, in order
    if (decoded.size() != out.size()) fail(tree + ": its leaf nodes do not decode");
    for (size_t k = 0; k < out.size(); ++k) {
        if (decoded[k].colors.size() != decoded[k].instances.size()) decoded[k].colors.resize(decoded[k].instances.size(), {1, 1, 1});
        out[k].instances = std::move(decoded[k]);
    }
    return out;
}

// Which of a tree's accessors and buffer views the scene keeps: all but those that only its
// leaf nodes' instance attributes use (the scene writes the leaves' instances anew).
struct Kept {
    std::vector<bool> accessors, views;
    bool all = true;
};

Kept kept_of(const std::vector<LeafNode>& leaves, const json& ta, const json& tv, const json& tmesh) {
    Kept k;
    k.accessors.assign(ta.size(), true);
    k.views.assign(tv.size(), true);
    if (leaves.empty()) return k;
    for (const LeafNode& ln : leaves)
        for (uint64_t a : ln.accessors) k.accessors[a] = false;
    std::vector<bool> view_used(tv.size(), false);
    auto use_view = [&](const json& holder) {
        if (auto v = holder.find("bufferView"); v != holder.end()) {
            const uint64_t i = index_of(*v, "bufferView");
            if (i < tv.size()) view_used[i] = true;
        }
    };
    std::vector<bool> leaf_mesh(tmesh.size(), false);
    for (const LeafNode& ln : leaves) {
        leaf_mesh[ln.mesh] = true;
        for (const json& prim : tmesh[ln.mesh].value("primitives", json::array()))
            if (prim.is_object() && prim.contains("attributes") && prim["attributes"].contains("POSITION")) {
                const uint64_t i = index_of(prim["attributes"]["POSITION"], "attribute accessor");
                if (i < ta.size()) k.accessors[i] = false;  // unless another mesh uses it (below)
            }
    }
    for (size_t mi = 0; mi < tmesh.size(); ++mi) {
        const json& mesh = tmesh[mi];
        if (!mesh.is_object() || !mesh.contains("primitives") || !mesh["primitives"].is_array()) continue;
        for (const json& prim : mesh["primitives"]) {
            if (!prim.is_object()) continue;
            const json attributes = prim.value("attributes", json::object());
            for (const auto& [name, a] : attributes.items()) {
                // A leaf mesh's positions are written anew with its scene node's mesh scale
                // (instances.hpp, write_instances).
                if (leaf_mesh[mi] && name == "POSITION") continue;
                const uint64_t i = index_of(a, "attribute accessor");
                if (i < ta.size()) k.accessors[i] = true;
            }
            if (prim.contains("indices")) {
                const uint64_t i = index_of(prim["indices"], "primitive.indices");
                if (i < ta.size()) k.accessors[i] = true;
            }
            if (auto ext = prim.find("extensions"); ext != prim.end())
                if (auto d = ext->find("KHR_draco_mesh_compression"); d != ext->end()) use_view(*d);
        }
    }
    for (size_t a = 0; a < ta.size(); ++a)
        if (k.accessors[a]) use_view(ta[a]);
    for (size_t a = 0; a < ta.size(); ++a) {
        if (k.accessors[a]) continue;
        k.all = false;
        if (auto v = ta[a].find("bufferView"); v != ta[a].end()) {
            const uint64_t i = index_of(*v, "accessor.bufferView");
            if (i < tv.size() && !view_used[i]) k.views[i] = false;
        }
    }
    return k;
}

// A tree's BIN chunk with only the bytes of `views` (each at a 4-byte boundary), their
// offsets (a meshopt view's: its data's) rewritten into it.
std::vector<uint8_t> compact_bin(json& views, const uint8_t* bin, uint64_t bin_len, uint64_t tree_fallback) {
    std::vector<uint8_t> out;
    for (json& v : views) {
        const uint64_t buf = index_of(v.value("buffer", json(0)), "bufferView.buffer");
        json* data = &v;
        if (buf == 1 && tree_fallback > 0) data = &v.at("extensions").at(kMeshopt);
        else if (buf != 0) continue;  // add_views refuses it
        const uint64_t off = index_of(data->value("byteOffset", json(0)), "bufferView.byteOffset");
        const uint64_t len = index_of(data->at("byteLength"), "bufferView.byteLength");
        if (off > bin_len || len > bin_len - off) fail("bufferView overruns the BIN chunk");
        while (out.size() % 4) out.push_back(0);
        (*data)["byteOffset"] = out.size();
        out.insert(out.end(), bin + off, bin + off + len);
    }
    return out;
}

using Quat = std::array<double, 4>;  // x, y, z, w
using Vec3 = std::array<double, 3>;

Quat mul(const Quat& a, const Quat& b) {
    return {a[3] * b[0] + b[3] * a[0] + a[1] * b[2] - a[2] * b[1], a[3] * b[1] + b[3] * a[1] + a[2] * b[0] - a[0] * b[2],
            a[3] * b[2] + b[3] * a[2] + a[0] * b[1] - a[1] * b[0], a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2]};
}

Vec3 rotate(const Quat& q, const Vec3& v) {  // q v q*, q a unit quaternion
    const Vec3 c1 = {q[1] * v[2] - q[2] * v[1], q[2] * v[0] - q[0] * v[2], q[0] * v[1] - q[1] * v[0]};
    const Vec3 c2 = {q[1] * c1[2] - q[2] * c1[1], q[2] * c1[0] - q[0] * c1[2], q[0] * c1[1] - q[1] * c1[0]};
    return {v[0] + 2 * (q[3] * c1[0] + c2[0]), v[1] + 2 * (q[3] * c1[1] + c2[1]), v[2] + 2 * (q[3] * c1[2] + c2[2])};
}

using Mat3 = std::array<std::array<double, 3>, 3>;

Mat3 matrix_of(const Quat& q) {
    const double x = q[0], y = q[1], z = q[2], w = q[3];
    return {{{1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)},
             {2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)},
             {2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)}}};
}

Quat quat_of(const Mat3& c) {  // a rotation matrix (Shepperd: the largest of w, x, y, z first)
    Quat q;
    const double tr = c[0][0] + c[1][1] + c[2][2];
    if (tr > 0) {
        const double r = std::sqrt(1 + tr) * 2;
        q = {(c[2][1] - c[1][2]) / r, (c[0][2] - c[2][0]) / r, (c[1][0] - c[0][1]) / r, r / 4};
    } else if (c[0][0] > c[1][1] && c[0][0] > c[2][2]) {
        const double r = std::sqrt(1 + c[0][0] - c[1][1] - c[2][2]) * 2;
        q = {r / 4, (c[0][1] + c[1][0]) / r, (c[0][2] + c[2][0]) / r, (c[2][1] - c[1][2]) / r};
    } else if (c[1][1] > c[2][2]) {
        const double r = std::sqrt(1 + c[1][1] - c[0][0] - c[2][2]) * 2;
        q = {(c[0][1] + c[1][0]) / r, r / 4, (c[1][2] + c[2][1]) / r, (c[0][2] - c[2][0]) / r};
    } else {
        const double r = std::sqrt(1 + c[2][2] - c[0][0] - c[1][1]) * 2;
        q = {(c[0][2] + c[2][0]) / r, (c[1][2] + c[2][1]) / r, r / 4, (c[1][0] - c[0][1]) / r};
    }
    return q;
}

// The rotation nearest to x (det > 0): the polar decomposition's, by x <- (x + x^-T) / 2.
Mat3 nearest_rotation(Mat3 x) {
    for (int it = 0; it < 30; ++it) {
        Mat3 cof;
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) {
                const int i1 = (i + 1) % 3, i2 = (i + 2) % 3, j1 = (j + 1) % 3, j2 = (j + 2) % 3;
                cof[i][j] = x[i1][j1] * x[i2][j2] - x[i1][j2] * x[i2][j1];
            }
        const double det = x[0][0] * cof[0][0] + x[0][1] * cof[0][1] + x[0][2] * cof[0][2];
        double change = 0;
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) {
                const double next = 0.5 * (x[i][j] + cof[i][j] / det);
                change = std::max(change, std::fabs(next - x[i][j]));
                x[i][j] = next;
            }
        if (change < 1e-13) break;
    }
    return x;
}

// A leaf's placement l (in its tree's z-up frame) placed by its tree's placement p (unit
// rotation): T_p R_p S_p T_l R_l S_l as a TRS, exact for a uniform S_p (see scene.hpp for a
// non-uniform one).
Placement compose(const Placement& p, const Placement& l) {
    const Quat qp = {p.rotation[0], p.rotation[1], p.rotation[2], p.rotation[3]};
    Quat ql = {l.rotation[0], l.rotation[1], l.rotation[2], l.rotation[3]};
    const double ln = std::sqrt(ql[0] * ql[0] + ql[1] * ql[1] + ql[2] * ql[2] + ql[3] * ql[3]);
    for (double& c : ql) c /= ln;
    const Vec3 sp = {p.scale[0], p.scale[1], p.scale[2]};
    const Vec3 at = rotate(qp, {sp[0] * l.translation[0], sp[1] * l.translation[1], sp[2] * l.translation[2]});
    Placement out;
    for (int k = 0; k < 3; ++k) out.translation[k] = float(p.translation[k] + at[k]);
    Quat q;
    Vec3 s;
    const double lo = std::min({sp[0], sp[1], sp[2]}), hi = std::max({sp[0], sp[1], sp[2]});
    if (hi - lo <= 1e-6 * hi) {
        const double su = lo == hi ? lo : (sp[0] + sp[1] + sp[2]) / 3;
        q = mul(qp, ql);
        for (int k = 0; k < 3; ++k) s[k] = su * l.scale[k];
    } else {
        const Mat3 r = matrix_of(ql);
        Mat3 n;  // S_p R_l, its columns made unit
        for (int j = 0; j < 3; ++j) {
            const double len = std::sqrt(sp[0] * sp[0] * r[0][j] * r[0][j] + sp[1] * sp[1] * r[1][j] * r[1][j] +
                                         sp[2] * sp[2] * r[2][j] * r[2][j]);
            for (int i = 0; i < 3; ++i) n[i][j] = sp[i] * r[i][j] / len;
            s[j] = len * l.scale[j];
        }
        q = mul(qp, quat_of(nearest_rotation(n)));
    }
    const double qn = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    for (int k = 0; k < 4; ++k) out.rotation[k] = float(q[k] / qn);
    for (int k = 0; k < 3; ++k) out.scale[k] = float(s[k]);
    return out;
}

// Triangles one instance of mesh m draws (its primitives' index counts / 3).
size_t triangles_of(const json& mesh, const json& ta) {
    size_t n = 0;
    const json primitives = mesh.value("primitives", json::array());
    for (const json& prim : primitives) {
        uint64_t a = kDropped;
        if (prim.contains("indices")) a = index_of(prim["indices"], "primitive.indices");
        else if (prim.contains("attributes") && prim["attributes"].contains("POSITION"))
            a = index_of(prim["attributes"]["POSITION"], "POSITION");
        if (a < ta.size()) n += size_t(index_of(ta[a].value("count", json(0)), "accessor.count") / 3);
    }
    return n;
}

void append_floats(std::vector<uint8_t>& bin, const float* v, size_t n) {
    const size_t at = bin.size();
    bin.resize(at + n * sizeof(float));
    std::memcpy(bin.data() + at, v, n * sizeof(float));
}

void add_unique(std::vector<std::string>& v, const std::string& s) {
    for (const auto& x : v)
        if (x == s) return;
    v.push_back(s);
}

// Checks what a tree's document may hold (no skins or animations; images only in buffer
// views; data only in the BIN chunk) and returns the byte length of its meshopt fallback
// buffer (buffer 1, without data; 0 for a Draco tree).
uint64_t check_tree_document(size_t t, const json& doc) {
    for (const char* unsupported : {"skins", "animations"})
        if (doc.contains(unsupported) && !doc[unsupported].empty())
            fail(std::string("tree ") + std::to_string(t) + " has " + unsupported + " (not supported)");
    for (const json& im : array_of(doc, "images"))
        if (!im.is_object() || im.contains("uri") || !im.contains("bufferView"))
            fail("tree " + std::to_string(t) + ": an image not in a buffer view (not supported)");
    const json buffers = array_of(doc, "buffers");
    if (buffers.size() > 2 || (!buffers.empty() && buffers[0].contains("uri")))
        fail("tree " + std::to_string(t) + ": only the BIN chunk may hold data");
    uint64_t tree_fallback = 0;
    if (buffers.size() == 2) {
        const json& fb = buffers[1];
        if (fb.contains("uri") || !fb.contains("extensions") || !fb["extensions"].contains(kMeshopt) ||
            !fb["extensions"][kMeshopt].value("fallback", false))
            fail("tree " + std::to_string(t) + ": a second buffer must be an EXT_meshopt_compression fallback");
        tree_fallback = index_of(fb.at("byteLength"), "buffer.byteLength");
    }
    return tree_fallback;
}

// A tree's placements with unit rotations, checked once (finite, rotation not zero).
std::vector<Placement> unit_placements(size_t t, const SceneTree& tree) {
    std::vector<Placement> placed;
    placed.reserve(tree.instances.size());
    for (const Placement& p : tree.instances) {
        double qn = 0;
        for (float q : p.rotation) qn += double(q) * q;
        qn = std::sqrt(qn);
        bool finite = qn > 0 && std::isfinite(qn);
        for (float v : p.translation) finite = finite && std::isfinite(v);
        for (float v : p.scale) finite = finite && std::isfinite(v);
        if (!finite) throw std::invalid_argument("scene: tree " + std::to_string(t) + " has a non-finite placement");
        Placement u = p;
        for (int k = 0; k < 4; ++k) u.rotation[k] = float(p.rotation[k] / qn);
        placed.push_back(u);
    }
    return placed;
}

// The merged document, built tree by tree: every index of a tree's document shifted by
// what the trees before it put in each array, its BIN chunk appended at a 4-byte boundary.
class SceneBuilder {
public:
    // A tree without levels: its nodes below "forest". With levels: a group node "<name>"
    // below "forest" holding level 0's nodes, and per level k a group node "<name> lod k"
    // (outside the scene's hierarchy) holding that level's, named by the group's MSFT_lod.
    void add_tree(size_t t, const SceneTree& tree) {
        if (tree.levels.empty()) return add_one(t, tree);
        const std::string name = tree.name.empty() ? "tree " + std::to_string(t) : tree.name;
        auto group = [&](const SceneTree& level, const std::string& group_name) {
            const size_t first = children_.size();
            add_one(t, level);
            json kids = json::array();
            for (size_t c = first; c < children_.size(); ++c) kids.push_back(children_[c]);
            children_.erase(children_.begin() + long(first), children_.end());
            nodes_.push_back({{"name", group_name}, {"children", kids}});
            return nodes_.size() - 1;
        };
        const size_t top = group(tree, name);
        children_.push_back(top);
        const SceneFoliage drawn = foliage_;  // a viewer without MSFT_lod draws level 0
        json ids = json::array();
        for (size_t k = 0; k < tree.levels.size(); ++k) {
            if (!tree.levels[k]) throw std::invalid_argument("scene: tree " + std::to_string(t) + " has a level without a .glb");
            SceneTree level = tree;
            level.glb = tree.levels[k];
            level.levels.clear();
            level.name = name + " lod " + std::to_string(k + 1);
            ids.push_back(group(level, level.name));
        }
        foliage_ = drawn;
        nodes_[top]["extensions"] = {{kLod, {{"ids", ids}}}};
        if (tree.screen_coverage.size() == tree.levels.size() + 1)
            nodes_[top]["extras"] = {{"MSFT_screencoverage", tree.screen_coverage}};
        add_unique(used_, kLod);
    }

    void add_one(size_t t, const SceneTree& tree) {
        if (!tree.glb) throw std::invalid_argument("scene: tree " + std::to_string(t) + " has no .glb");
        if (tree.instances.empty()) throw std::invalid_argument("scene: tree " + std::to_string(t) + " has no instances");
        const GlbParts parts = split_glb(*tree.glb);
        const json& doc = parts.doc;
        const uint64_t tree_fallback = check_tree_document(t, doc);
        for (const json& e : array_of(doc, "extensionsUsed")) add_unique(used_, e.get<std::string>());
        for (const json& e : array_of(doc, "extensionsRequired")) add_unique(required_, e.get<std::string>());

        json tv = array_of(doc, "bufferViews"), ta = array_of(doc, "accessors"), tm = array_of(doc, "materials"),
             tmesh = array_of(doc, "meshes");
        if (tmesh.empty()) fail("tree " + std::to_string(t) + " has no mesh");
        const std::vector<LeafNode> leaves = leaf_nodes(t, *tree.glb, doc, tmesh.size(), ta.size());
        Kept kept = kept_of(leaves, ta, tv, tmesh);
        json timg = array_of(doc, "images");
        const std::vector<uint64_t> image_map = match_images(t, timg, tv, ta, parts, kept);
        std::vector<size_t> leaf_triangles;
        for (const LeafNode& ln : leaves) leaf_triangles.push_back(triangles_of(tmesh[ln.mesh], ta));

        align();
        const uint64_t bin_base = bin_.size();
        Maps maps{renumber(kept.views, views_.size()), renumber(kept.accessors, accessors_.size()),
                  renumber(std::vector<bool>(tm.size(), true), materials_.size()), {}};
        const uint64_t mesh_base = meshes_.size();
        const uint64_t fallback_base = fallback_;
        fallback_ += (tree_fallback + 3) / 4 * 4;
        if (kept.all) {
            if (parts.bin_len) bin_.insert(bin_.end(), parts.bin, parts.bin + parts.bin_len);
            add_views(tv, parts.bin_len, bin_base, tree_fallback, fallback_base);
        } else {
            // Without the leaves' own instance records: only the kept views' bytes.
            json views = json::array();
            for (size_t v = 0; v < tv.size(); ++v)
                if (kept.views[v]) views.push_back(std::move(tv[v]));
            const std::vector<uint8_t> bin = compact_bin(views, parts.bin, parts.bin_len, tree_fallback);
            bin_.insert(bin_.end(), bin.begin(), bin.end());
            add_views(views, bin.size(), bin_base, tree_fallback, fallback_base);
        }
        for (size_t i = 0; i < ta.size(); ++i) {
            if (!kept.accessors[i]) continue;
            json& a = ta[i];
            if (a.contains("sparse")) fail("sparse accessors are not supported");
            remap(a, "bufferView", maps.view, "accessor.bufferView");
            accessors_.push_back(std::move(a));
        }
        add_textures(doc, timg, image_map, maps);
        for (json& m : tm) {
            remap_textures(m, maps.texture);
            materials_.push_back(std::move(m));
        }
        for (const LeafNode& ln : leaves)  // POSITION comes from add_leaf_node
            for (json& prim : tmesh[ln.mesh]["primitives"])
                if (prim.is_object() && prim.contains("attributes")) prim["attributes"].erase("POSITION");
        add_meshes(tmesh, maps);
        std::vector<bool> is_leaf(tmesh.size(), false);
        for (const LeafNode& ln : leaves) is_leaf[ln.mesh] = true;
        add_instance_nodes(t, tree, doc, mesh_base, is_leaf);
        for (size_t k = 0; k < leaves.size(); ++k) add_leaf_node(t, tree, leaves[k], mesh_base, leaf_triangles[k]);
    }

    SceneFoliage foliage() const { return foliage_; }
    SceneImages images() const { return images_stats_; }

    std::vector<uint8_t> finish() {
        align();
        nodes_[0]["children"] = children_;
        json doc = {{"asset", {{"version", "2.0"}, {"generator", "cambium"}}},
                    {"extensionsUsed", used_},
                    {"scene", 0},
                    {"scenes", {{{"name", "forest"}, {"nodes", {0}}}}},
                    {"nodes", nodes_},
                    {"meshes", meshes_},
                    {"accessors", accessors_},
                    {"bufferViews", views_},
                    {"buffers", {{{"byteLength", bin_.size()}}}}};
        if (fallback_ > 0)
            doc["buffers"].push_back({{"byteLength", fallback_}, {"extensions", {{kMeshopt, {{"fallback", true}}}}}});
        if (!required_.empty()) doc["extensionsRequired"] = required_;
        if (!materials_.empty()) doc["materials"] = materials_;
        if (!images_.empty()) doc["images"] = images_;
        if (!textures_.empty()) doc["textures"] = textures_;
        if (!samplers_.empty()) doc["samplers"] = samplers_;
        return glb_container(doc, bin_);
    }

private:
    struct Maps {
        std::vector<uint64_t> view, accessor, material, texture;  // a tree's index -> the scene's
    };

    // The scene's index of each of a tree's images. An image is known by its asset key
    // (extras "cambium_asset", encode/material.hpp), else by the SHA-256 of its bytes; one
    // the scene has (from an earlier tree, or earlier in this tree) is not copied again:
    // its buffer view is dropped from `kept`. New images get the next indices, in order.
    std::vector<uint64_t> match_images(size_t t, const json& timg, const json& tv, const json& ta,
                                       const GlbParts& parts, Kept& kept) {
        std::vector<uint64_t> map(timg.size(), kDropped);
        uint64_t next = images_.size();
        std::vector<std::pair<std::string, uint64_t>> fresh;  // this tree's new images
        for (size_t i = 0; i < timg.size(); ++i) {
            const uint64_t v = index_of(timg[i].at("bufferView"), "image.bufferView");
            if (v >= tv.size()) fail("tree " + std::to_string(t) + ": an image's buffer view is out of range");
            for (const json& a : ta)
                if (a.contains("bufferView") && index_of(a["bufferView"], "accessor.bufferView") == v)
                    fail("tree " + std::to_string(t) + ": an image's buffer view is an accessor's too");
            std::string id;
            if (auto ex = timg[i].find("extras"); ex != timg[i].end() && ex->is_object() && ex->contains("cambium_asset"))
                id = "asset " + ex->at("cambium_asset").get<std::string>();
            else {
                const uint64_t off = index_of(tv[v].value("byteOffset", json(0)), "bufferView.byteOffset");
                const uint64_t len = index_of(tv[v].at("byteLength"), "bufferView.byteLength");
                if (index_of(tv[v].value("buffer", json(0)), "bufferView.buffer") != 0 || off > parts.bin_len ||
                    len > parts.bin_len - off)
                    fail("tree " + std::to_string(t) + ": an image outside the BIN chunk");
                id = "sha256 " + sha256_hex(parts.bin + off, len);
            }
            auto known = image_ids_.find(id);
            if (known == image_ids_.end())
                for (const auto& [fid, at] : fresh)
                    if (fid == id) {
                        map[i] = at;
                        break;
                    }
            if (known != image_ids_.end()) map[i] = known->second;
            if (map[i] != kDropped) {
                kept.views[v] = false;
                kept.all = false;
                continue;
            }
            map[i] = next++;
            fresh.emplace_back(id, map[i]);
        }
        for (const auto& [id, at] : fresh) image_ids_[id] = at;
        return map;
    }

    // A tree's new images (their views renumbered), samplers (one per distinct sampler),
    // textures (one per distinct sampler and image) into the scene; maps.texture filled.
    void add_textures(const json& doc, json& timg, const std::vector<uint64_t>& image_map, Maps& maps) {
        for (size_t i = 0; i < timg.size(); ++i) {
            if (image_map[i] != images_.size()) continue;  // known, or a repeat within this tree
            json& im = timg[i];
            const uint64_t v = index_of(im.at("bufferView"), "image.bufferView");
            im["bufferView"] = maps.view.at(v);
            images_stats_.images += 1;
            images_stats_.bytes += index_of(views_.at(maps.view[v]).at("byteLength"), "bufferView.byteLength");
            images_.push_back(std::move(im));
        }
        const json ts = array_of(doc, "samplers");
        std::vector<uint64_t> sampler_map(ts.size());
        for (size_t i = 0; i < ts.size(); ++i) sampler_map[i] = unique_index(samplers_, ts[i]);
        const json tt = array_of(doc, "textures");
        maps.texture.assign(tt.size(), kDropped);
        for (size_t i = 0; i < tt.size(); ++i) {
            json tex = tt[i];
            remap(tex, "sampler", sampler_map, "texture.sampler");
            remap(tex, "source", image_map, "texture.source");
            maps.texture[i] = unique_index(textures_, tex);
        }
    }

    // The index of `v` in `arr`, appended when absent.
    static uint64_t unique_index(json& arr, const json& v) {
        for (size_t i = 0; i < arr.size(); ++i)
            if (arr[i] == v) return i;
        arr.push_back(v);
        return arr.size() - 1;
    }

    // A material's texture references (the core glTF ones) renumbered; every other member,
    // KHR_texture_transform on a reference included, kept: each tree keeps its own scale.
    static void remap_textures(json& m, const std::vector<uint64_t>& texture) {
        auto ref = [&](json& holder, const char* key) {
            if (auto it = holder.find(key); it != holder.end() && it->is_object())
                remap(*it, "index", texture, "material texture index");
        };
        if (auto pbr = m.find("pbrMetallicRoughness"); pbr != m.end() && pbr->is_object()) {
            ref(*pbr, "baseColorTexture");
            ref(*pbr, "metallicRoughnessTexture");
        }
        for (const char* k : {"normalTexture", "occlusionTexture", "emissiveTexture"}) ref(m, k);
    }

    void align() {
        while (bin_.size() % 4) bin_.push_back(0);
    }

    // A tree's buffer views, into the scene's BIN chunk (buffer 0) or, for meshopt views,
    // sized in the scene's fallback buffer with their data in the BIN chunk.
    void add_views(json& tv, uint64_t bin_len, uint64_t bin_base, uint64_t tree_fallback, uint64_t fallback_base) {
        for (json& v : tv) {
            const uint64_t buf = index_of(v.value("buffer", json(0)), "bufferView.buffer");
            const uint64_t off = index_of(v.value("byteOffset", json(0)), "bufferView.byteOffset");
            const uint64_t len = index_of(v.at("byteLength"), "bufferView.byteLength");
            if (buf == 1 && tree_fallback > 0) {
                if (off + len > tree_fallback) fail("bufferView overruns the fallback buffer");
                // A meshopt view: its data in the BIN chunk, its size in the fallback buffer.
                json& ext = v.at("extensions").at(kMeshopt);
                const uint64_t eoff = index_of(ext.value("byteOffset", json(0)), "meshopt byteOffset");
                const uint64_t elen = index_of(ext.at("byteLength"), "meshopt byteLength");
                if (index_of(ext.at("buffer"), "meshopt buffer") != 0 || eoff + elen > bin_len)
                    fail("meshopt data outside the BIN chunk");
                ext["byteOffset"] = bin_base + eoff;
                v["byteOffset"] = fallback_base + off;
                views_.push_back(std::move(v));
                continue;
            }
            if (buf != 0) fail("bufferView of another buffer");
            if (off + len > bin_len) fail("bufferView overruns the BIN chunk");
            v["buffer"] = 0;
            v["byteOffset"] = bin_base + off;
            views_.push_back(std::move(v));
        }
    }

    // A tree's meshes with their attributes, indices, materials and Draco views renumbered.
    void add_meshes(json& tmesh, const Maps& maps) {
        for (json& mesh : tmesh) {
            for (json& prim : mesh.at("primitives")) {
                if (prim.contains("targets")) fail("morph targets are not supported");
                for (auto& [name, acc] : prim.at("attributes").items()) {
                    const uint64_t i = index_of(acc, "attribute accessor");
                    if (i >= maps.accessor.size()) fail("attribute " + name + " accessor out of range");
                    acc = maps.accessor[i];  // a mesh's accessors are always kept
                }
                remap(prim, "indices", maps.accessor, "primitive.indices");
                remap(prim, "material", maps.material, "primitive.material");
                if (auto ext = prim.find("extensions"); ext != prim.end())
                    if (auto d = ext->find("KHR_draco_mesh_compression"); d != ext->end())
                        remap(*d, "bufferView", maps.view, "KHR_draco_mesh_compression.bufferView");
            }
            meshes_.push_back(std::move(mesh));
        }
    }

    // One EXT_mesh_gpu_instancing node per mesh of the tree. Three accessors, each in its
    // own buffer view, per distinct mesh dequantization (the instancing node's own
    // transform would apply after the instance's).
    // The leaf meshes (is_leaf) get add_leaf_node's nodes instead.
    void add_instance_nodes(size_t t, const SceneTree& tree, const json& doc, uint64_t mesh_base,
                            const std::vector<bool>& is_leaf) {
        placed_ = unit_placements(t, tree);
        const std::vector<Placement>& placed = placed_;
        const size_t n_meshes = is_leaf.size();
        const size_t n_wood = size_t(std::count(is_leaf.begin(), is_leaf.end(), false));
        std::vector<std::pair<Dequant, json>> made;
        for (size_t m = 0; m < n_meshes; ++m) {
            if (is_leaf[m]) continue;
            const Dequant d = dequant_of(doc, m);
            const json* attributes = nullptr;
            for (const auto& [dq, at] : made)
                if (dq == d) {
                    attributes = &at;
                    break;
                }
            if (!attributes) {
                made.push_back({d, placement_attributes(placed, d)});
                attributes = &made.back().second;
            }
            json node = {{"mesh", mesh_base + m}, {"extensions", {{kInstancing, {{"attributes", *attributes}}}}}};
            const std::string name = tree.name.empty() ? "tree " + std::to_string(t) : tree.name;
            node["name"] = n_wood == 1 ? name : name + "/" + std::to_string(m);
            children_.push_back(nodes_.size());
            nodes_.push_back(std::move(node));
        }
    }

    // One leaf mesh of a tree: one node drawing it at every (tree placement x leaf
    // placement), tree placement first, in write_instances' quantized encoding.
    void add_leaf_node(size_t t, const SceneTree& tree, const LeafNode& leaf, uint64_t mesh_base, size_t triangles) {
        const InstancedMesh& own = leaf.instances;
        if (own.instances.empty())  // add_instanced_meshes writes none: its POSITION would be missing
            fail("tree " + std::to_string(t) + ": a leaf node without instances");
        const std::string node_name = (tree.name.empty() ? "tree " + std::to_string(t) : tree.name) + "/" + own.name;
        // The same leaves already placed for this tree (a level of detail that simplified its
        // leaf meshes but kept every leaf): their instance accessors again, with this mesh.
        std::string same = std::to_string(t) + "/";
        {
            std::string raw;
            auto add = [&raw](const void* p, size_t n) { raw.append(static_cast<const char*>(p), n); };
            add(own.instances.data(), own.instances.size() * sizeof(Placement));
            add(own.colors.data(), own.colors.size() * sizeof(own.colors[0]));
            add(own.wind.data(), own.wind.size() * sizeof(own.wind[0]));
            same += sha256_hex(raw.data(), raw.size());
        }
        if (auto hit = placed_leaves_.find(same); hit != placed_leaves_.end()) {
            json node = nodes_[hit->second];
            node["name"] = node_name;
            node["mesh"] = mesh_base + leaf.mesh;
            const float f = node.contains("extras") ? node["extras"].value("cambium_mesh_scale", 1.0f) : 1.0f;
            json doc = {{"bufferViews", std::move(views_)}, {"accessors", std::move(accessors_)}};
            const size_t positions = write_positions(doc, bin_, own.mesh, f);
            views_ = std::move(doc["bufferViews"]);
            accessors_ = std::move(doc["accessors"]);
            for (json& prim : meshes_[mesh_base + leaf.mesh]["primitives"]) prim["attributes"]["POSITION"] = positions;
            children_.push_back(nodes_.size());
            nodes_.push_back(std::move(node));
            const size_t n = placed_.size() * own.instances.size();
            foliage_.leaves += n;
            foliage_.leaf_meshes += 1;
            foliage_.triangles += triangles * n;
            return;
        }
        InstancedMesh im;
        im.name = node_name;
        im.mesh = own.mesh;  // the leaf's own positions
        im.instances.reserve(placed_.size() * own.instances.size());
        im.colors.reserve(placed_.size() * own.instances.size());
        for (const Placement& p : placed_)
            for (size_t i = 0; i < own.instances.size(); ++i) {
                im.instances.push_back(compose(p, own.instances[i]));
                im.colors.push_back(own.colors[i]);
                if (!own.wind.empty()) im.wind.push_back(own.wind[i]);
            }
        json doc = {{"bufferViews", std::move(views_)}, {"accessors", std::move(accessors_)}};
        WrittenInstances written = write_instances(doc, bin_, im, mesh_base + leaf.mesh);
        json node = std::move(written.node);
        views_ = std::move(doc["bufferViews"]);
        accessors_ = std::move(doc["accessors"]);
        for (json& prim : meshes_[mesh_base + leaf.mesh]["primitives"]) prim["attributes"]["POSITION"] = written.positions;
        placed_leaves_.emplace(same, nodes_.size());
        children_.push_back(nodes_.size());
        nodes_.push_back(std::move(node));
        add_unique(used_, kQuantization);
        add_unique(required_, kQuantization);
        foliage_.leaves += im.instances.size();
        foliage_.leaf_meshes += 1;
        foliage_.triangles += triangles * im.instances.size();
    }

    // The TRANSLATION, ROTATION and SCALE accessors of the placements folded with `d`.
    json placement_attributes(const std::vector<Placement>& placed, const Dequant& d) {
        std::vector<float> tr, rot, sc;
        for (const Placement& p0 : placed) {
            const Placement p = d == Dequant{} ? p0 : folded(p0, d);
            tr.insert(tr.end(), p.translation.begin(), p.translation.end());
            rot.insert(rot.end(), p.rotation.begin(), p.rotation.end());
            sc.insert(sc.end(), p.scale.begin(), p.scale.end());
        }
        json attributes = json::object();
        auto add = [&](const char* semantic, const std::vector<float>& v, const char* type) {
            align();
            views_.push_back({{"buffer", 0}, {"byteOffset", bin_.size()}, {"byteLength", v.size() * sizeof(float)}});
            append_floats(bin_, v.data(), v.size());
            attributes[semantic] = accessors_.size();
            accessors_.push_back(
                {{"bufferView", views_.size() - 1}, {"componentType", kFloat}, {"count", placed.size()}, {"type", type}});
        };
        add("TRANSLATION", tr, "VEC3");
        add("ROTATION", rot, "VEC4");
        add("SCALE", sc, "VEC3");
        return attributes;
    }

    json accessors_ = json::array(), views_ = json::array(), materials_ = json::array(), meshes_ = json::array();
    json images_ = json::array(), textures_ = json::array(), samplers_ = json::array();
    std::unordered_map<std::string, uint64_t> image_ids_;  // match_images' identities -> scene image
    SceneImages images_stats_;
    json nodes_ = json::array({json{{"name", "forest"}, {"rotation", {-std::sqrt(0.5), 0.0, 0.0, std::sqrt(0.5)}}}});
    json children_ = json::array();
    std::vector<std::string> used_{kInstancing}, required_;
    std::vector<uint8_t> bin_;
    uint64_t fallback_ = 0;  // the scene's meshopt fallback buffer (buffer 1), when a tree has one
    std::vector<Placement> placed_;  // the tree being added's placements, unit rotations
    // "<tree>/<SHA-256 of a leaf node's own instances>" -> the scene node that holds them.
    std::unordered_map<std::string, size_t> placed_leaves_;
    SceneFoliage foliage_;
};

}  // namespace

std::vector<uint8_t> encode_instanced_scene(const std::vector<SceneTree>& trees, SceneFoliage* foliage,
                                            SceneImages* images) {
    SceneBuilder scene;
    for (size_t t = 0; t < trees.size(); ++t) scene.add_tree(t, trees[t]);
    if (foliage) *foliage = scene.foliage();
    if (images) *images = scene.images();
    return scene.finish();
}

}  // namespace cambium::encode

// Instanced scenes (see scene.hpp): the trees' .glb documents are merged index by index
// (accessors, buffer views, materials, meshes shifted by what came before, their BIN chunks
// concatenated at 4-byte boundaries), then each tree gets its placement accessors and a
// node carrying EXT_mesh_gpu_instancing. Written by hand: no Debian glTF library merges
// documents (draco::Scene can hold instances but re-encodes every mesh, the slowest stage).
#include "encode/scene.hpp"

#include <array>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include "encode/encode.hpp"

namespace cambium::encode {
namespace {

using nlohmann::json;

constexpr int kFloat = 5126;
constexpr const char* kInstancing = "EXT_mesh_gpu_instancing";
constexpr const char* kMeshopt = "EXT_meshopt_compression";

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

void shift(json& obj, const char* key, uint64_t by, uint64_t limit, const char* what) {
    auto it = obj.find(key);
    if (it == obj.end()) return;
    const uint64_t i = index_of(*it, what);
    if (i >= limit) fail(std::string(what) + " index out of range");
    *it = i + by;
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

// Checks what a tree's document may hold (no images, textures, samplers, skins or
// animations; data only in the BIN chunk) and returns the byte length of its meshopt
// fallback buffer (buffer 1, without data; 0 for a Draco tree).
uint64_t check_tree_document(size_t t, const json& doc) {
    for (const char* unsupported : {"images", "textures", "samplers", "skins", "animations"})
        if (doc.contains(unsupported) && !doc[unsupported].empty())
            fail(std::string("tree ") + std::to_string(t) + " has " + unsupported + " (not supported)");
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
    void add_tree(size_t t, const SceneTree& tree) {
        if (!tree.glb) throw std::invalid_argument("scene: tree " + std::to_string(t) + " has no .glb");
        if (tree.instances.empty()) throw std::invalid_argument("scene: tree " + std::to_string(t) + " has no instances");
        const GlbParts parts = split_glb(*tree.glb);
        const json& doc = parts.doc;
        const uint64_t tree_fallback = check_tree_document(t, doc);
        for (const json& e : array_of(doc, "extensionsUsed")) add_unique(used_, e.get<std::string>());
        for (const json& e : array_of(doc, "extensionsRequired")) add_unique(required_, e.get<std::string>());

        align();
        const uint64_t bin_base = bin_.size();
        if (parts.bin_len) bin_.insert(bin_.end(), parts.bin, parts.bin + parts.bin_len);
        const Bases base{views_.size(), accessors_.size(), materials_.size()};
        const uint64_t mesh_base = meshes_.size();
        json tv = array_of(doc, "bufferViews"), ta = array_of(doc, "accessors"), tm = array_of(doc, "materials"),
             tmesh = array_of(doc, "meshes");
        const uint64_t fallback_base = fallback_;
        fallback_ += (tree_fallback + 3) / 4 * 4;
        add_views(tv, parts.bin_len, bin_base, tree_fallback, fallback_base);
        for (json& a : ta) {
            if (a.contains("sparse")) fail("sparse accessors are not supported");
            shift(a, "bufferView", base.view, tv.size(), "accessor.bufferView");
            accessors_.push_back(std::move(a));
        }
        for (json& m : tm) materials_.push_back(std::move(m));
        add_meshes(tmesh, base, tv.size(), ta.size(), tm.size());
        if (tmesh.empty()) fail("tree " + std::to_string(t) + " has no mesh");
        add_instance_nodes(t, tree, doc, mesh_base, tmesh.size());
    }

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
        return glb_container(doc, bin_);
    }

private:
    struct Bases {
        uint64_t view, accessor, material;  // the merged arrays' sizes before this tree
    };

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

    // A tree's meshes with their attributes, indices, materials and Draco views shifted.
    void add_meshes(json& tmesh, const Bases& base, size_t n_views, size_t n_accessors, size_t n_materials) {
        for (json& mesh : tmesh) {
            for (json& prim : mesh.at("primitives")) {
                if (prim.contains("targets")) fail("morph targets are not supported");
                for (auto& [name, acc] : prim.at("attributes").items()) {
                    const uint64_t i = index_of(acc, "attribute accessor");
                    if (i >= n_accessors) fail("attribute " + name + " accessor out of range");
                    acc = i + base.accessor;
                }
                shift(prim, "indices", base.accessor, n_accessors, "primitive.indices");
                shift(prim, "material", base.material, n_materials, "primitive.material");
                if (auto ext = prim.find("extensions"); ext != prim.end())
                    if (auto d = ext->find("KHR_draco_mesh_compression"); d != ext->end())
                        shift(*d, "bufferView", base.view, n_views, "KHR_draco_mesh_compression.bufferView");
            }
            meshes_.push_back(std::move(mesh));
        }
    }

    // One EXT_mesh_gpu_instancing node per mesh of the tree. Three accessors, each in its
    // own buffer view, per distinct mesh dequantization (the instancing node's own
    // transform would apply after the instance's).
    void add_instance_nodes(size_t t, const SceneTree& tree, const json& doc, uint64_t mesh_base, size_t n_meshes) {
        const std::vector<Placement> placed = unit_placements(t, tree);
        std::vector<std::pair<Dequant, json>> made;
        for (size_t m = 0; m < n_meshes; ++m) {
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
            node["name"] = n_meshes == 1 ? name : name + "/" + std::to_string(m);
            children_.push_back(nodes_.size());
            nodes_.push_back(std::move(node));
        }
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
    json nodes_ = json::array({json{{"name", "forest"}, {"rotation", {-std::sqrt(0.5), 0.0, 0.0, std::sqrt(0.5)}}}});
    json children_ = json::array();
    std::vector<std::string> used_{kInstancing}, required_;
    std::vector<uint8_t> bin_;
    uint64_t fallback_ = 0;  // the scene's meshopt fallback buffer (buffer 1), when a tree has one
};

}  // namespace

std::vector<uint8_t> encode_instanced_scene(const std::vector<SceneTree>& trees) {
    SceneBuilder scene;
    for (size_t t = 0; t < trees.size(); ++t) scene.add_tree(t, trees[t]);
    return scene.finish();
}

}  // namespace cambium::encode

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

}  // namespace

std::vector<uint8_t> encode_instanced_scene(const std::vector<SceneTree>& trees) {
    json accessors = json::array(), views = json::array(), materials = json::array(), meshes = json::array();
    json nodes = json::array({json{{"name", "forest"}, {"rotation", {-std::sqrt(0.5), 0.0, 0.0, std::sqrt(0.5)}}}});
    json children = json::array();
    std::vector<std::string> used{kInstancing}, required;
    auto add_unique = [](std::vector<std::string>& v, const std::string& s) {
        for (const auto& x : v)
            if (x == s) return;
        v.push_back(s);
    };
    std::vector<uint8_t> bin;
    uint64_t fallback = 0;  // the scene's meshopt fallback buffer (buffer 1), when a tree has one
    auto align = [&bin] {
        while (bin.size() % 4) bin.push_back(0);
    };

    for (size_t t = 0; t < trees.size(); ++t) {
        const SceneTree& tree = trees[t];
        if (!tree.glb) throw std::invalid_argument("scene: tree " + std::to_string(t) + " has no .glb");
        if (tree.instances.empty()) throw std::invalid_argument("scene: tree " + std::to_string(t) + " has no instances");
        const GlbParts parts = split_glb(*tree.glb);
        const json& doc = parts.doc;
        for (const char* unsupported : {"images", "textures", "samplers", "skins", "animations"})
            if (doc.contains(unsupported) && !doc[unsupported].empty())
                fail(std::string("tree ") + std::to_string(t) + " has " + unsupported + " (not supported)");
        const json buffers = array_of(doc, "buffers");
        if (buffers.size() > 2 || (!buffers.empty() && buffers[0].contains("uri")))
            fail("tree " + std::to_string(t) + ": only the BIN chunk may hold data");
        uint64_t tree_fallback = 0;  // a meshopt tree's fallback buffer (buffer 1): no data
        if (buffers.size() == 2) {
            const json& fb = buffers[1];
            if (fb.contains("uri") || !fb.contains("extensions") || !fb["extensions"].contains(kMeshopt) ||
                !fb["extensions"][kMeshopt].value("fallback", false))
                fail("tree " + std::to_string(t) + ": a second buffer must be an EXT_meshopt_compression fallback");
            tree_fallback = index_of(fb.at("byteLength"), "buffer.byteLength");
        }
        for (const json& e : array_of(doc, "extensionsUsed")) add_unique(used, e.get<std::string>());
        for (const json& e : array_of(doc, "extensionsRequired")) add_unique(required, e.get<std::string>());

        align();
        const uint64_t bin_base = bin.size();
        if (parts.bin_len) bin.insert(bin.end(), parts.bin, parts.bin + parts.bin_len);
        const uint64_t view_base = views.size(), acc_base = accessors.size(), mat_base = materials.size(),
                       mesh_base = meshes.size();
        json tv = array_of(doc, "bufferViews"), ta = array_of(doc, "accessors"), tm = array_of(doc, "materials"),
             tmesh = array_of(doc, "meshes");
        const uint64_t fallback_base = fallback;
        fallback += (tree_fallback + 3) / 4 * 4;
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
                if (index_of(ext.at("buffer"), "meshopt buffer") != 0 || eoff + elen > parts.bin_len)
                    fail("meshopt data outside the BIN chunk");
                ext["byteOffset"] = bin_base + eoff;
                v["byteOffset"] = fallback_base + off;
                views.push_back(std::move(v));
                continue;
            }
            if (buf != 0) fail("bufferView of another buffer");
            if (off + len > parts.bin_len) fail("bufferView overruns the BIN chunk");
            v["buffer"] = 0;
            v["byteOffset"] = bin_base + off;
            views.push_back(std::move(v));
        }
        for (json& a : ta) {
            if (a.contains("sparse")) fail("sparse accessors are not supported");
            shift(a, "bufferView", view_base, tv.size(), "accessor.bufferView");
            accessors.push_back(std::move(a));
        }
        for (json& m : tm) materials.push_back(std::move(m));
        for (json& mesh : tmesh) {
            for (json& prim : mesh.at("primitives")) {
                if (prim.contains("targets")) fail("morph targets are not supported");
                for (auto& [name, acc] : prim.at("attributes").items()) {
                    const uint64_t i = index_of(acc, "attribute accessor");
                    if (i >= ta.size()) fail("attribute " + name + " accessor out of range");
                    acc = i + acc_base;
                }
                shift(prim, "indices", acc_base, ta.size(), "primitive.indices");
                shift(prim, "material", mat_base, tm.size(), "primitive.material");
                if (auto ext = prim.find("extensions"); ext != prim.end())
                    if (auto d = ext->find("KHR_draco_mesh_compression"); d != ext->end())
                        shift(*d, "bufferView", view_base, tv.size(), "KHR_draco_mesh_compression.bufferView");
            }
            meshes.push_back(std::move(mesh));
        }
        if (tmesh.empty()) fail("tree " + std::to_string(t) + " has no mesh");

        // Placements (unit rotations), checked once.
        const size_t n = tree.instances.size();
        std::vector<Placement> placed;
        placed.reserve(n);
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
        // Three accessors, each in its own buffer view, per distinct mesh dequantization
        // (the instancing node's own transform would apply after the instance's).
        std::vector<std::pair<Dequant, json>> made;
        auto attributes_for = [&](const Dequant& d) -> json {
            for (const auto& [dq, at] : made)
                if (dq == d) return at;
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
                views.push_back({{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", v.size() * sizeof(float)}});
                append_floats(bin, v.data(), v.size());
                attributes[semantic] = accessors.size();
                accessors.push_back({{"bufferView", views.size() - 1}, {"componentType", kFloat}, {"count", n}, {"type", type}});
            };
            add("TRANSLATION", tr, "VEC3");
            add("ROTATION", rot, "VEC4");
            add("SCALE", sc, "VEC3");
            made.push_back({d, attributes});
            return made.back().second;
        };
        for (size_t m = 0; m < tmesh.size(); ++m) {
            const json attributes = attributes_for(dequant_of(doc, m));
            json node = {{"mesh", mesh_base + m}, {"extensions", {{kInstancing, {{"attributes", attributes}}}}}};
            const std::string name = tree.name.empty() ? "tree " + std::to_string(t) : tree.name;
            node["name"] = tmesh.size() == 1 ? name : name + "/" + std::to_string(m);
            children.push_back(nodes.size());
            nodes.push_back(std::move(node));
        }
    }
    align();
    nodes[0]["children"] = children;
    json doc = {{"asset", {{"version", "2.0"}, {"generator", "cambium"}}},
                {"extensionsUsed", used},
                {"scene", 0},
                {"scenes", {{{"name", "forest"}, {"nodes", {0}}}}},
                {"nodes", nodes},
                {"meshes", meshes},
                {"accessors", accessors},
                {"bufferViews", views},
                {"buffers", {{{"byteLength", bin.size()}}}}};
    if (fallback > 0)
        doc["buffers"].push_back({{"byteLength", fallback}, {"extensions", {{kMeshopt, {{"fallback", true}}}}}});
    if (!required.empty()) doc["extensionsRequired"] = required;
    if (!materials.empty()) doc["materials"] = materials;
    return glb_container(doc, bin);
}

}  // namespace cambium::encode

#include "encode/instances.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstring>
#include <stdexcept>

#include "encode/encode.hpp"

namespace cambium::encode {

using nlohmann::json;

namespace {

constexpr const char* kInstancing = "EXT_mesh_gpu_instancing";
constexpr const char* kQuantization = "KHR_mesh_quantization";
constexpr int kFloat = 5126, kShort = 5122, kUnsignedByte = 5121, kUnsignedShort = 5123, kUnsignedInt = 5125;
constexpr int kArrayBuffer = 34962, kElementArrayBuffer = 34963;

template <class T>
void append(std::vector<uint8_t>& bin, const T* v, size_t n) {
    const size_t at = bin.size();
    bin.resize(at + n * sizeof(T));
    std::memcpy(bin.data() + at, v, n * sizeof(T));
}

struct Writer {
    json& doc;
    std::vector<uint8_t>& bin;

    // A tightly packed buffer view of `bytes` from `data`, 4-byte aligned, and its index.
    size_t view(const void* data, size_t bytes, int target) {
        while (bin.size() % 4) bin.push_back(0);
        json v = {{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", bytes}};
        if (target) v["target"] = target;
        append(bin, static_cast<const uint8_t*>(data), bytes);
        doc["bufferViews"].push_back(v);
        return doc["bufferViews"].size() - 1;
    }
    size_t accessor(size_t view, int component, size_t count, const char* type, bool normalized = false,
                    const json& min = nullptr, const json& max = nullptr) {
        json a = {{"bufferView", view}, {"componentType", component}, {"count", count}, {"type", type}};
        if (normalized) a["normalized"] = true;
        if (!min.is_null()) a["min"] = min, a["max"] = max;
        doc["accessors"].push_back(a);
        return doc["accessors"].size() - 1;
    }
};

// The mesh's primitive: float attributes, the smallest index type.
json leaf_primitive(Writer& w, const TriMesh& m, size_t material) {
    const size_t nv = m.vertex_count();
    std::array<float, 3> lo = m.lo(), hi = m.hi();
    json attributes = {{"POSITION", w.accessor(w.view(m.positions.data(), m.positions.size() * 4, kArrayBuffer), kFloat,
                                               nv, "VEC3", false, {lo[0], lo[1], lo[2]}, {hi[0], hi[1], hi[2]})}};
    if (m.normals.size() == 3 * nv)
        attributes["NORMAL"] =
            w.accessor(w.view(m.normals.data(), m.normals.size() * 4, kArrayBuffer), kFloat, nv, "VEC3");
    if (m.texcoords.size() == 2 * nv) {
        std::vector<float> uv(m.texcoords);
        for (size_t i = 1; i < uv.size(); i += 2) uv[i] = 1.0f - uv[i];  // glTF's v points down
        attributes["TEXCOORD_0"] = w.accessor(w.view(uv.data(), uv.size() * 4, kArrayBuffer), kFloat, nv, "VEC2");
    }
    size_t indices;
    if (nv <= 65535) {
        std::vector<uint16_t> ix(m.indices.begin(), m.indices.end());
        indices = w.accessor(w.view(ix.data(), ix.size() * 2, kElementArrayBuffer), kUnsignedShort, ix.size(), "SCALAR");
    } else {
        indices = w.accessor(w.view(m.indices.data(), m.indices.size() * 4, kElementArrayBuffer), kUnsignedInt,
                             m.indices.size(), "SCALAR");
    }
    return {{"attributes", attributes}, {"indices", indices}, {"material", material}, {"mode", 4}};
}

int16_t snorm16(double v) { return int16_t(std::lround(std::clamp(v, -1.0, 1.0) * 32767.0)); }
uint16_t unorm16(double v) { return uint16_t(std::lround(std::clamp(v, 0.0, 1.0) * 65535.0)); }
uint8_t unorm8(float v) { return uint8_t(std::lround(std::clamp(v, 0.0f, 1.0f) * 255.0f)); }

// One interleaved instance record (KHR_mesh_quantization types): translation and scale
// normalized over the node's dequantization (translation o, uniform scale k), rotation a
// normalized unit quaternion.
struct Record {
    int16_t t[3];
    int16_t pad0 = 0;
    int16_t q[4];
    uint16_t s[3];
    uint16_t pad1 = 0;
};
static_assert(sizeof(Record) == 24, "instance records are 24 bytes");

// The node and the instance attributes of one mesh: world = T(o) S(k) T(p) R S(s / k) v
// = T(o + k p) R S(s) v, so the node dequantizes p in [-1, 1] and the leaf keeps its size.
json instance_node(Writer& w, const InstancedMesh& im, size_t mesh) {
    const size_t n = im.instances.size();
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300}, smax = 0;
    for (const Placement& p : im.instances) {
        double qn = 0;
        for (float q : p.rotation) qn += double(q) * double(q);
        bool finite = qn > 0 && std::isfinite(qn);
        for (float v : p.translation) finite = finite && std::isfinite(v);
        for (float v : p.scale) finite = finite && std::isfinite(v) && v >= 0;
        if (!finite) throw std::invalid_argument("instances: " + im.name + " has a non-finite placement");
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], double(p.translation[k]));
            hi[k] = std::max(hi[k], double(p.translation[k]));
            smax = std::max(smax, double(p.scale[k]));
        }
    }
    const double o[3] = {float(0.5 * (lo[0] + hi[0])), float(0.5 * (lo[1] + hi[1])), float(0.5 * (lo[2] + hi[2]))};
    double k = std::max({0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1]), 0.5 * (hi[2] - lo[2]), smax, 1e-6});
    k = double(float(k * (1 + 1e-6)));  // the float the node holds, covering every instance
    std::vector<Record> rec(n);
    std::vector<uint8_t> col;
    col.reserve(4 * n);
    for (size_t i = 0; i < n; ++i) {
        const Placement& p = im.instances[i];
        double qn = 0;
        for (float q : p.rotation) qn += double(q) * double(q);
        qn = std::sqrt(qn);
        for (int c = 0; c < 3; ++c) {
            rec[i].t[c] = snorm16((double(p.translation[c]) - o[c]) / k);
            rec[i].s[c] = unorm16(double(p.scale[c]) / k);
        }
        for (int c = 0; c < 4; ++c) rec[i].q[c] = snorm16(double(p.rotation[c]) / qn);
        for (float c : im.colors[i]) col.push_back(unorm8(c));
        col.push_back(255);
    }
    while (w.bin.size() % 4) w.bin.push_back(0);
    json view = {{"buffer", 0}, {"byteOffset", w.bin.size()}, {"byteLength", n * sizeof(Record)},
                 {"byteStride", sizeof(Record)}};
    append(w.bin, reinterpret_cast<const uint8_t*>(rec.data()), n * sizeof(Record));
    w.doc["bufferViews"].push_back(view);
    const size_t v = w.doc["bufferViews"].size() - 1;
    auto field = [&](size_t offset, int component, const char* type) {
        w.doc["accessors"].push_back({{"bufferView", v}, {"byteOffset", offset}, {"componentType", component},
                                      {"normalized", true}, {"count", n}, {"type", type}});
        return w.doc["accessors"].size() - 1;
    };
    json attributes = {{"TRANSLATION", field(offsetof(Record, t), kShort, "VEC3")},
                       {"ROTATION", field(offsetof(Record, q), kShort, "VEC4")},
                       {"SCALE", field(offsetof(Record, s), kUnsignedShort, "VEC3")},
                       {"_COLOR_0", w.accessor(w.view(col.data(), col.size(), 0), kUnsignedByte, n, "VEC4", true)}};
    return {{"name", im.name},
            {"mesh", mesh},
            {"translation", {o[0], o[1], o[2]}},
            {"scale", {k, k, k}},
            {"extensions", {{kInstancing, {{"attributes", attributes}}}}}};
}

}  // namespace

std::vector<uint8_t> add_instanced_meshes(const std::vector<uint8_t>& glb, const std::vector<InstancedMesh>& meshes,
                                          const InstancedMaterial& material) {
    for (const InstancedMesh& im : meshes) {
        if (im.mesh.triangle_count() == 0) throw std::invalid_argument("instances: " + im.name + " has no triangles");
        if (im.instances.empty()) throw std::invalid_argument("instances: " + im.name + " has no instances");
        if (im.colors.size() != im.instances.size())
            throw std::invalid_argument("instances: " + im.name + " needs one colour per instance");
    }
    const GlbParts parts = split_glb(glb);
    json doc = parts.doc;
    if (!doc.contains("nodes") || doc["nodes"].empty() || !doc["nodes"][0].contains("children") ||
        !doc.contains("buffers") || doc["buffers"].empty())
        throw std::runtime_error("instances: not a single-tree .glb (no root node with children, or no buffer)");
    std::vector<uint8_t> bin(parts.bin, parts.bin + parts.bin_len);
    for (const char* k : {"accessors", "bufferViews", "meshes", "materials"})
        if (!doc.contains(k)) doc[k] = json::array();
    Writer w{doc, bin};
    doc["materials"].push_back({{"name", material.name},
                                {"doubleSided", material.double_sided},
                                {"pbrMetallicRoughness",
                                 {{"baseColorFactor", {1.0, 1.0, 1.0, 1.0}},
                                  {"metallicFactor", 0.0},
                                  {"roughnessFactor", material.roughness}}}});
    const size_t mat = doc["materials"].size() - 1;
    for (const InstancedMesh& im : meshes) {
        doc["meshes"].push_back({{"name", im.name}, {"primitives", {leaf_primitive(w, im.mesh, mat)}}});
        json node = instance_node(w, im, doc["meshes"].size() - 1);
        doc["nodes"][0]["children"].push_back(doc["nodes"].size());
        doc["nodes"].push_back(std::move(node));
    }
    while (bin.size() % 4) bin.push_back(0);
    doc["buffers"][0]["byteLength"] = bin.size();
    auto declare = [&doc](const char* list, const char* ext) {
        json& l = doc[list];
        if (!l.is_array()) l = json::array();
        if (std::find(l.begin(), l.end(), ext) == l.end()) l.push_back(ext);
    };
    declare("extensionsUsed", kInstancing);
    declare("extensionsUsed", kQuantization);  // the instances' normalized shorts
    declare("extensionsRequired", kQuantization);
    return glb_container(doc, bin);
}

nlohmann::json write_instances(nlohmann::json& doc, std::vector<uint8_t>& bin, const InstancedMesh& im, size_t mesh) {
    if (im.instances.empty()) throw std::invalid_argument("instances: " + im.name + " has no instances");
    if (im.colors.size() != im.instances.size())
        throw std::invalid_argument("instances: " + im.name + " needs one colour per instance");
    for (const char* k : {"accessors", "bufferViews"})
        if (!doc.contains(k)) doc[k] = json::array();
    Writer w{doc, bin};
    return instance_node(w, im, mesh);
}

namespace {

// Component `c` of element `i` of an accessor, normalized integers mapped to [-1, 1] / [0, 1].
double component(const GlbParts& g, const json& a, size_t i, size_t c) {
    const json& v = g.doc.at("bufferViews").at(a.at("bufferView").get<size_t>());
    const int type = a.at("componentType").get<int>();
    const size_t size = type == kFloat || type == kUnsignedInt ? 4 : type == kShort || type == kUnsignedShort ? 2 : 1;
    const std::string t = a.at("type").get<std::string>();
    const size_t comps = t == "SCALAR" ? 1 : t == "VEC2" ? 2 : t == "VEC3" ? 3 : 4;
    const size_t stride = v.value("byteStride", comps * size);
    const size_t at = v.value("byteOffset", size_t(0)) + a.value("byteOffset", size_t(0)) + i * stride + c * size;
    if (c >= comps || at + size > g.bin_len) throw std::runtime_error("instances: accessor out of range");
    const uint8_t* p = g.bin + at;
    const bool norm = a.value("normalized", false);
    switch (type) {
        case kFloat: { float f; std::memcpy(&f, p, 4); return f; }
        case kShort: { int16_t x; std::memcpy(&x, p, 2); return norm ? std::max(-1.0, x / 32767.0) : x; }
        case kUnsignedShort: { uint16_t x; std::memcpy(&x, p, 2); return norm ? x / 65535.0 : x; }
        case kUnsignedByte: return norm ? p[0] / 255.0 : p[0];
        default: throw std::runtime_error("instances: unsupported component type");
    }
}

}  // namespace

std::vector<InstancedMesh> decode_instances(const std::vector<uint8_t>& glb) {
    const GlbParts g = split_glb(glb);
    std::vector<InstancedMesh> out;
    for (const json& n : g.doc.value("nodes", json::array())) {
        if (!n.contains("extensions") || !n["extensions"].contains(kInstancing)) continue;
        const json& at = n["extensions"][kInstancing].at("attributes");
        const json& tr = g.doc.at("accessors").at(at.at("TRANSLATION").get<size_t>());
        const json& rot = g.doc.at("accessors").at(at.at("ROTATION").get<size_t>());
        const json& sc = g.doc.at("accessors").at(at.at("SCALE").get<size_t>());
        const size_t count = tr.at("count").get<size_t>();
        const json t0 = n.value("translation", json::array({0.0, 0.0, 0.0}));
        const double k = n.contains("scale") ? n["scale"][0].get<double>() : 1.0;
        InstancedMesh im;
        im.name = g.doc.at("meshes").at(n.at("mesh").get<size_t>()).value("name", "");
        for (size_t i = 0; i < count; ++i) {
            Placement p;
            for (size_t c = 0; c < 3; ++c) {
                p.translation[c] = float(t0[c].get<double>() + k * component(g, tr, i, c));
                p.scale[c] = float(k * component(g, sc, i, c));
            }
            for (size_t c = 0; c < 4; ++c) p.rotation[c] = float(component(g, rot, i, c));
            im.instances.push_back(p);
            if (at.contains("_COLOR_0")) {
                const json& col = g.doc.at("accessors").at(at["_COLOR_0"].get<size_t>());
                im.colors.push_back({float(component(g, col, i, 0)), float(component(g, col, i, 1)),
                                     float(component(g, col, i, 2))});
            }
        }
        out.push_back(std::move(im));
    }
    return out;
}

}  // namespace cambium::encode

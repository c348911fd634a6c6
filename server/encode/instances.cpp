#include "encode/instances.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstring>
#include <stdexcept>

#include "encode/accessors.hpp"
#include "encode/encode.hpp"

namespace cambium::encode {

using nlohmann::json;

namespace {

constexpr const char* kInstancing = "EXT_mesh_gpu_instancing";
constexpr const char* kQuantization = "KHR_mesh_quantization";
constexpr const char* kMeshopt = "EXT_meshopt_compression";
constexpr const char* kMeshScale = "cambium_mesh_scale";  // node extras: the mesh's positions over the leaf's
constexpr int kFloat = 5126, kByte = 5120, kShort = 5122, kUnsignedByte = 5121, kUnsignedShort = 5123,
              kUnsignedInt = 5125;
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
    size_t material = 0;  // the instanced meshes' material

    // A tightly packed buffer view of `bytes` from `data`, 4-byte aligned, and its index.
    size_t view(const void* data, size_t bytes, int target) {
        while (bin.size() % 4) bin.push_back(0);
        json v = {{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", bytes}};
        if (target) v["target"] = target;
        append(bin, static_cast<const uint8_t*>(data), bytes);
        doc["bufferViews"].push_back(v);
        return doc["bufferViews"].size() - 1;
    }
    // The view of `count` instance attributes of `stride` bytes: plain, or with meshopt set
    // compressed by the vertex codec (its data in the BIN chunk, its size in the fallback
    // buffer, buffer 1, which grows by it).
    size_t attributes(const void* data, size_t count, size_t stride, bool meshopt) {
        if (!meshopt) {
            const size_t v = view(data, count * stride, 0);
            doc["bufferViews"][v]["byteStride"] = stride;
            return v;
        }
        const std::vector<uint8_t> packed = meshopt_encode_attributes(data, count, stride);
        while (bin.size() % 4) bin.push_back(0);
        json& fallback = doc["buffers"][1];
        const uint64_t at = fallback.at("byteLength").get<uint64_t>(), len = uint64_t(count) * stride;
        json ext = {{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", packed.size()}, {"byteStride", stride},
                    {"count", count}, {"mode", "ATTRIBUTES"}};
        bin.insert(bin.end(), packed.begin(), packed.end());
        fallback["byteLength"] = at + (len + 3) / 4 * 4;
        doc["bufferViews"].push_back({{"buffer", 1}, {"byteOffset", at}, {"byteLength", len}, {"byteStride", stride},
                                      {"extensions", {{kMeshopt, ext}}}});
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

// True for a .glb as encode_glb_meshopt writes it: EXT_meshopt_compression used, its
// fallback buffer second.
bool is_meshopt(const json& doc) {
    const json used = doc.value("extensionsUsed", json::array());
    if (std::find(used.begin(), used.end(), kMeshopt) == used.end()) return false;
    const json& b = doc["buffers"];
    if (b.size() < 2 || !b[1].contains("extensions") || !b[1]["extensions"].contains(kMeshopt) ||
        !b[1].contains("byteLength"))
        throw std::runtime_error("instances: a meshopt .glb without its fallback buffer second");
    return true;
}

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
int8_t snorm8(double v) { return int8_t(std::lround(std::clamp(v, -1.0, 1.0) * 127.0)); }
uint8_t unorm8(double v) { return uint8_t(std::lround(std::clamp(v, 0.0, 1.0) * 255.0)); }

// The instance attributes, one buffer view each (KHR_mesh_quantization types; every
// element padded to 4 bytes, as EXT_meshopt_compression's ATTRIBUTES mode needs).
struct Translation { int16_t t[3]; int16_t pad = 0; };
struct Rotation { int8_t q[4]; };
struct Scale { uint8_t s[3]; uint8_t pad = 0; };
struct Colour { uint8_t c[4]; };
static_assert(sizeof(Translation) == 8 && sizeof(Rotation) == 4 && sizeof(Scale) == 4 && sizeof(Colour) == 4,
              "instance attributes are 20 bytes");

// The node and the instance attributes of one mesh. With the node's translation o and
// uniform scale k (dequantizing p in [-1, 1]), the instance's scale stored as s / smax and
// the mesh's positions as the leaf's times f = smax / k:
//   world = T(o) S(k) T(p) R S(s / smax) (f v) = T(o + k p) R S(s) v,
// so the leaf keeps its size while its scale has 8 bits over the instances' own range.
json instance_node(Writer& w, const InstancedMesh& im, bool meshopt, float& mesh_scale) {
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
    double k = std::max({0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1]), 0.5 * (hi[2] - lo[2]), 1e-6});
    k = double(float(k * (1 + 1e-6)));  // the float the node holds, covering every instance
    if (smax <= 0) smax = 1;
    const float f = float(smax / k);
    std::vector<Translation> tr(n);
    std::vector<Rotation> rot(n);
    std::vector<Scale> sc(n);
    std::vector<Colour> col(n);
    for (size_t i = 0; i < n; ++i) {
        const Placement& p = im.instances[i];
        double qn = 0;
        for (float q : p.rotation) qn += double(q) * double(q);
        qn = std::sqrt(qn);
        for (int c = 0; c < 3; ++c) {
            tr[i].t[c] = snorm16((double(p.translation[c]) - o[c]) / k);
            sc[i].s[c] = unorm8(double(p.scale[c]) / smax);
            col[i].c[c] = unorm8(im.colors[i][size_t(c)]);
        }
        col[i].c[3] = 255;
        for (int c = 0; c < 4; ++c) rot[i].q[c] = snorm8(double(p.rotation[c]) / qn);
    }
    auto field = [&](const void* data, size_t stride, int component, const char* type) {
        return w.accessor(w.attributes(data, n, stride, meshopt), component, n, type, true);
    };
    json attributes = {{"TRANSLATION", field(tr.data(), sizeof(Translation), kShort, "VEC3")},
                       {"ROTATION", field(rot.data(), sizeof(Rotation), kByte, "VEC4")},
                       {"SCALE", field(sc.data(), sizeof(Scale), kUnsignedByte, "VEC3")},
                       {"_COLOR_0", field(col.data(), sizeof(Colour), kUnsignedByte, "VEC4")}};
    if (!im.wind.empty()) attributes["_WIND"] = field(im.wind.data(), 4, kUnsignedByte, "VEC4");
    mesh_scale = f;
    return {{"name", im.name},
            {"translation", {o[0], o[1], o[2]}},
            {"scale", {k, k, k}},
            {"extras", {{kMeshScale, f}}},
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
        if (!im.wind.empty() && im.wind.size() != im.instances.size())
            throw std::invalid_argument("instances: " + im.name + " needs one wind record per instance, or none");
    }
    const GlbParts parts = split_glb(glb);
    json doc = parts.doc;
    if (!doc.contains("nodes") || doc["nodes"].empty() || !doc["nodes"][0].contains("children") ||
        !doc.contains("buffers") || doc["buffers"].empty())
        throw std::runtime_error("instances: not a single-tree .glb (no root node with children, or no buffer)");
    std::vector<uint8_t> bin(parts.bin, parts.bin + parts.bin_len);
    for (const char* k : {"accessors", "bufferViews", "meshes", "materials"})
        if (!doc.contains(k)) doc[k] = json::array();
    const bool meshopt = is_meshopt(doc);
    Writer w{doc, bin};
    doc["materials"].push_back({{"name", material.name},
                                {"doubleSided", material.double_sided},
                                {"pbrMetallicRoughness",
                                 {{"baseColorFactor", {1.0, 1.0, 1.0, 1.0}},
                                  {"metallicFactor", 0.0},
                                  {"roughnessFactor", material.roughness}}}});
    w.material = doc["materials"].size() - 1;
    for (const InstancedMesh& im : meshes) {
        float f = 1;
        json node = instance_node(w, im, meshopt, f);
        TriMesh leaf = im.mesh;
        for (float& v : leaf.positions) v *= f;
        doc["meshes"].push_back({{"name", im.name}, {"primitives", {leaf_primitive(w, leaf, w.material)}}});
        node["mesh"] = doc["meshes"].size() - 1;
        doc["nodes"][0]["children"].push_back(doc["nodes"].size());
        doc["nodes"].push_back(std::move(node));
    }
    while (bin.size() % 4) bin.push_back(0);
    doc["buffers"][0]["byteLength"] = bin.size();
    declare_extension(doc, "extensionsUsed", kInstancing);
    declare_extension(doc, "extensionsUsed", kQuantization);  // the instances' normalized integers
    declare_extension(doc, "extensionsRequired", kQuantization);
    return glb_container(doc, bin);
}

void declare_extension(nlohmann::json& doc, const char* list, const char* ext) {
    json& l = doc[list];
    if (!l.is_array()) l = json::array();
    if (std::find(l.begin(), l.end(), ext) == l.end()) l.push_back(ext);
}

WrittenInstances write_instances(nlohmann::json& doc, std::vector<uint8_t>& bin, const InstancedMesh& im,
                                 size_t mesh) {
    if (im.instances.empty()) throw std::invalid_argument("instances: " + im.name + " has no instances");
    if (im.colors.size() != im.instances.size())
        throw std::invalid_argument("instances: " + im.name + " needs one colour per instance");
    if (!im.wind.empty() && im.wind.size() != im.instances.size())
        throw std::invalid_argument("instances: " + im.name + " needs one wind record per instance, or none");
    if (im.mesh.vertex_count() == 0) throw std::invalid_argument("instances: " + im.name + " has no positions");
    for (const char* k : {"accessors", "bufferViews"})
        if (!doc.contains(k)) doc[k] = json::array();
    Writer w{doc, bin};
    WrittenInstances out;
    float f = 1;
    out.node = instance_node(w, im, false, f);
    out.node["mesh"] = mesh;
    out.positions = write_positions(doc, bin, im.mesh, f);
    return out;
}

size_t write_positions(nlohmann::json& doc, std::vector<uint8_t>& bin, const TriMesh& mesh, float scale) {
    if (mesh.vertex_count() == 0) throw std::invalid_argument("instances: a leaf mesh without positions");
    for (const char* k : {"accessors", "bufferViews"})
        if (!doc.contains(k)) doc[k] = json::array();
    Writer w{doc, bin};
    std::vector<float> pos(mesh.positions);
    for (float& v : pos) v *= scale;
    float lo[3] = {pos[0], pos[1], pos[2]}, hi[3] = {pos[0], pos[1], pos[2]};
    for (size_t i = 0; i < pos.size(); ++i) lo[i % 3] = std::min(lo[i % 3], pos[i]), hi[i % 3] = std::max(hi[i % 3], pos[i]);
    return w.accessor(w.view(pos.data(), pos.size() * 4, kArrayBuffer), kFloat, pos.size() / 3, "VEC3", false,
                      {lo[0], lo[1], lo[2]}, {hi[0], hi[1], hi[2]});
}

std::vector<InstancedMesh> decode_instances(const std::vector<uint8_t>& glb) {
    const GlbParts g = split_glb(glb);
    std::vector<InstancedMesh> out;
    for (const json& n : g.doc.value("nodes", json::array())) {
        if (!n.contains("extensions") || !n["extensions"].contains(kInstancing)) continue;
        const json& at = n["extensions"][kInstancing].at("attributes");
        size_t count = 0, c2 = 0, c3 = 0;
        const std::vector<double> t = read_accessor(g.doc, g, at.at("TRANSLATION").get<uint64_t>(), 3, &count);
        const std::vector<double> q = read_accessor(g.doc, g, at.at("ROTATION").get<uint64_t>(), 4, &c2);
        const std::vector<double> sc = read_accessor(g.doc, g, at.at("SCALE").get<uint64_t>(), 3, &c3);
        if (c2 != count || c3 != count) throw std::runtime_error("instances: attribute counts differ");
        std::vector<double> col;
        if (at.contains("_COLOR_0")) {
            col = read_accessor(g.doc, g, at["_COLOR_0"].get<uint64_t>(), 3, &c2);
            if (c2 != count) throw std::runtime_error("instances: attribute counts differ");
        }
        std::vector<double> wind;
        if (at.contains("_WIND")) {
            wind = read_accessor(g.doc, g, at["_WIND"].get<uint64_t>(), 4, &c2);
            if (c2 != count) throw std::runtime_error("instances: attribute counts differ");
        }
        const json t0 = n.value("translation", json::array({0.0, 0.0, 0.0}));
        const double k = n.contains("scale") ? n["scale"][0].get<double>() : 1.0;
        const double f = n.contains("extras") ? n["extras"].value(kMeshScale, 1.0) : 1.0;
        InstancedMesh im;
        const json& mesh = g.doc.at("meshes").at(n.at("mesh").get<size_t>());
        im.name = mesh.value("name", "");
        // The leaf's positions, when the mesh is plain accessors (a forest scene's trees
        // are Draco or meshopt meshes: not read).
        if (mesh.contains("primitives") && !mesh["primitives"].empty() &&
            mesh["primitives"][0].at("attributes").contains("POSITION") &&
            !mesh["primitives"][0].contains("extensions")) {
            const uint64_t ai = mesh["primitives"][0]["attributes"]["POSITION"].get<uint64_t>();
            if (g.doc.at("accessors").at(ai).contains("bufferView")) {
                size_t nv = 0;
                for (double v : read_accessor(g.doc, g, ai, 3, &nv)) im.mesh.positions.push_back(float(v / f));
                if (mesh["primitives"][0].contains("indices")) {
                    size_t ni = 0;
                    for (double v : read_accessor(g.doc, g, mesh["primitives"][0]["indices"].get<uint64_t>(), 1, &ni)) {
                        if (!(v >= 0 && v < double(nv))) throw std::runtime_error("instances: index out of range");
                        im.mesh.indices.push_back(uint32_t(v));
                    }
                }
            }
        }
        for (size_t i = 0; i < count; ++i) {
            Placement p;
            for (size_t c = 0; c < 3; ++c) {
                p.translation[c] = float(t0[c].get<double>() + k * t[3 * i + c]);
                p.scale[c] = float(k * f * sc[3 * i + c]);
            }
            for (size_t c = 0; c < 4; ++c) p.rotation[c] = float(q[4 * i + c]);
            im.instances.push_back(p);
            if (!col.empty()) im.colors.push_back({float(col[3 * i]), float(col[3 * i + 1]), float(col[3 * i + 2])});
            if (!wind.empty()) {
                std::array<uint8_t, 4> w{};
                for (int c = 0; c < 4; ++c) w[size_t(c)] = uint8_t(std::lround(wind[4 * i + size_t(c)] * 255.0));
                im.wind.push_back(w);
            }
        }
        out.push_back(std::move(im));
    }
    return out;
}

}  // namespace cambium::encode

#include "encode/features.hpp"

#include <cstring>
#include <stdexcept>

#include "encode/encode.hpp"
#include "encode/instances.hpp"

namespace cambium::encode {

namespace {
using nlohmann::json;
constexpr int kFloat = 5126;

}  // namespace

std::vector<uint8_t> add_instance_features(const std::vector<uint8_t>& glb, const json& schema, const std::string& cls,
                                           size_t count, const std::vector<FeatureColumn>& columns,
                                           const std::map<std::string, std::vector<uint32_t>>& node_rows) {
    const GlbParts parts = split_glb(glb);
    json doc = parts.doc;
    std::vector<uint8_t> bin(parts.bin, parts.bin + parts.bin_len);
    if (!doc.contains("bufferViews")) doc["bufferViews"] = json::array();
    if (!doc.contains("accessors")) doc["accessors"] = json::array();
    // A buffer view of `n` bytes at an 8-byte boundary of the BIN chunk (buffer 0).
    auto view = [&](const void* data, size_t n) {
        while (bin.size() % 8) bin.push_back(0);
        const size_t off = bin.size();
        bin.resize(off + n);
        if (n) std::memcpy(bin.data() + off, data, n);
        doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", off}, {"byteLength", n}});
        return doc["bufferViews"].size() - 1;
    };
    const json& props = schema.at("classes").at(cls).at("properties");
    json table = {{"class", cls}, {"count", count}, {"properties", json::object()}};
    for (const FeatureColumn& c : columns) {
        const json& p = props.at(c.name);
        const std::string type = p.at("type");
        if (type == "STRING") {
            if (c.strings.size() != count) throw std::invalid_argument("features: column " + c.name + " length");
            std::string values;
            std::vector<uint32_t> offsets{0};
            for (const std::string& v : c.strings) {
                values += v;
                offsets.push_back(uint32_t(values.size()));
            }
            const size_t vv = view(values.data(), values.size());
            const size_t ov = view(offsets.data(), offsets.size() * 4);
            table["properties"][c.name] = {{"values", vv}, {"stringOffsets", ov}};
        } else {
            if (c.numbers.size() != count) throw std::invalid_argument("features: column " + c.name + " length");
            const std::string ct = p.at("componentType");
            size_t vv;
            if (ct == "FLOAT32") {
                std::vector<float> v(c.numbers.begin(), c.numbers.end());
                vv = view(v.data(), v.size() * 4);
            } else if (ct == "INT32") {
                std::vector<int32_t> v;
                for (double x : c.numbers) v.push_back(int32_t(x));
                vv = view(v.data(), v.size() * 4);
            } else {
                throw std::invalid_argument("features: component type " + ct + " is not written");
            }
            table["properties"][c.name] = {{"values", vv}};
        }
    }
    std::map<std::string, bool> seen;
    for (json& n : doc.at("nodes")) {
        const std::string name = n.value("name", "");
        if (!n.contains("extensions") || !n["extensions"].contains("EXT_mesh_gpu_instancing") ||
            name.find("/foliage/") != std::string::npos)
            continue;
        // "tree <t>", or "tree <t>/<m>" for a tree of several wood meshes.
        auto it = node_rows.find(name);
        if (it == node_rows.end()) it = node_rows.find(name.substr(0, name.rfind('/')));
        if (it == node_rows.end()) continue;
        json& at = n["extensions"]["EXT_mesh_gpu_instancing"]["attributes"];
        const size_t instances = doc["accessors"].at(at.at("TRANSLATION").get<size_t>()).at("count");
        if (instances != it->second.size())
            throw std::invalid_argument("features: node " + name + " has " + std::to_string(instances) + " instances, not " +
                                        std::to_string(it->second.size()));
        std::vector<float> ids(it->second.begin(), it->second.end());
        for (uint32_t r : it->second)
            if (r >= count) throw std::invalid_argument("features: row out of range in " + name);
        const size_t v = view(ids.data(), ids.size() * 4);
        doc["accessors"].push_back({{"bufferView", v}, {"componentType", kFloat}, {"count", ids.size()}, {"type", "SCALAR"}});
        at["_FEATURE_ID_0"] = doc["accessors"].size() - 1;
        n["extensions"]["EXT_instance_features"] = {
            {"featureIds", {{{"featureCount", count}, {"attribute", 0}, {"propertyTable", 0}}}}};
        seen[it->first] = true;
    }
    for (const auto& [name, rows] : node_rows)
        if (!seen.count(name)) throw std::invalid_argument("features: no instancing node named " + name);
    doc["extensions"]["EXT_structural_metadata"] = {{"schema", schema}, {"propertyTables", {table}}};
    declare_extension(doc, "extensionsUsed", "EXT_structural_metadata");
    declare_extension(doc, "extensionsUsed", "EXT_instance_features");
    while (bin.size() % 4) bin.push_back(0);
    doc["buffers"][0]["byteLength"] = bin.size();
    return glb_container(doc, bin);
}

}  // namespace cambium::encode

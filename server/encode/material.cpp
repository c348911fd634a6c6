// The wood's PBR material in a .glb: see material.hpp.
#include "encode/material.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "encode/encode.hpp"

namespace cambium::encode {

using nlohmann::json;

namespace {

constexpr const char* kTransform = "KHR_texture_transform";
constexpr int kLinear = 9729, kLinearMipmapLinear = 9987, kRepeat = 10497;

bool is_png(const std::vector<uint8_t>& b) {
    static const uint8_t sig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
    return b.size() > 8 && std::equal(sig, sig + 8, b.begin());
}

}  // namespace

std::vector<uint8_t> add_bark_material(const std::vector<uint8_t>& glb, const MaterialImages& im) {
    for (const std::vector<uint8_t>* p : {&im.base_color_png, &im.normal_png, &im.orm_png})
        if (!is_png(*p)) throw std::invalid_argument("material: an image is not a PNG");
    if (!im.key.empty())
        for (const std::string& k : im.image_keys)
            if (k.empty()) throw std::invalid_argument("material: a material key needs its three image keys");
    for (double s : im.scale)
        if (!(std::isfinite(s) && s > 0)) throw std::invalid_argument("material: the texture scale must be finite and > 0");
    const GlbParts parts = split_glb(glb);
    json doc = parts.doc;
    if (!doc.contains("materials") || !doc["materials"].is_array() || doc["materials"].empty())
        throw std::runtime_error("material: the .glb has no material 0");
    if (!doc.contains("buffers") || doc["buffers"].empty() || doc["buffers"][0].contains("uri"))
        throw std::runtime_error("material: the .glb's first buffer is not its BIN chunk");
    std::vector<uint8_t> bin(parts.bin, parts.bin + parts.bin_len);
    for (const char* k : {"bufferViews", "images", "textures", "samplers"})
        if (!doc.contains(k)) doc[k] = json::array();
    const size_t sampler = doc["samplers"].size();
    doc["samplers"].push_back(
        {{"magFilter", kLinear}, {"minFilter", kLinearMipmapLinear}, {"wrapS", kRepeat}, {"wrapT", kRepeat}});
    auto texture = [&](const std::vector<uint8_t>& png, const char* name, size_t i) {
        while (bin.size() % 4) bin.push_back(0);
        doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", png.size()}});
        bin.insert(bin.end(), png.begin(), png.end());
        json image = {{"name", im.name + "/" + name},
                      {"bufferView", doc["bufferViews"].size() - 1},
                      {"mimeType", "image/png"}};
        if (!im.key.empty()) image["extras"] = {{"cambium_asset", im.image_keys[i]}};
        doc["images"].push_back(std::move(image));
        doc["textures"].push_back({{"sampler", sampler}, {"source", doc["images"].size() - 1}});
        return doc["textures"].size() - 1;
    };
    const json transform = {{kTransform, {{"scale", {im.scale[0], im.scale[1]}}}}};
    auto ref = [&](size_t t) { return json{{"index", t}, {"texCoord", 0}, {"extensions", transform}}; };
    const size_t base = texture(im.base_color_png, "base_color", 0), normal = texture(im.normal_png, "normal", 1),
                 orm = texture(im.orm_png, "occlusion_roughness_metallic", 2);
    doc["materials"][0] = {{"name", im.name},
                           {"pbrMetallicRoughness",
                            {{"baseColorTexture", ref(base)},
                             {"metallicRoughnessTexture", ref(orm)},
                             {"metallicFactor", 1.0},
                             {"roughnessFactor", 1.0}}},
                           {"normalTexture", ref(normal)},
                           {"occlusionTexture", ref(orm)}};
    if (!im.key.empty()) doc["materials"][0]["extras"] = {{"cambium_material", im.key}};
    while (bin.size() % 4) bin.push_back(0);
    doc["buffers"][0]["byteLength"] = bin.size();
    json& used = doc["extensionsUsed"];
    if (!used.is_array()) used = json::array();
    if (std::find(used.begin(), used.end(), kTransform) == used.end()) used.push_back(kTransform);
    return glb_container(doc, bin);
}

}  // namespace cambium::encode

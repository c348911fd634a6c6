// The wood's PBR material in a .glb (issue 25 part 1): add_bark_material() takes a .glb as
// encode_glb or encode_glb_meshopt writes it (material 0 the wood's "bark") and replaces
// that material with a metallic-roughness material textured by three PNG images appended
// to the BIN chunk (buffer 0, plain views): base colour (baseColorTexture), the
// tangent-space normal map (normalTexture) and one occlusion-roughness-metallic image
// (occlusionTexture reads R, metallicRoughnessTexture G and B), one REPEAT sampler with
// trilinear minification, every texture reference with KHR_texture_transform's `scale`
// (declared used, not required: a viewer without it tiles once per texture unit). With a
// `key` (the material's asset identity), the material's extras carry it as
// "cambium_material" and each image's extras its own key (image_keys, in the order base
// colour, normal, occlusion-roughness-metallic) as "cambium_asset": forest scenes embed an
// image once per key (scene.hpp). The meshes, accessors and other buffer views are kept
// byte for byte.
//
// Contract: throws std::invalid_argument for an image that is not a PNG (its signature)
// or a scale that is not finite and positive, std::runtime_error for a .glb it cannot
// extend (no material 0, or not one BIN buffer first).
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace cambium::encode {

struct MaterialImages {
    std::string name = "bark";
    std::vector<uint8_t> base_color_png, normal_png, orm_png;
    std::array<double, 2> scale{1, 1};  // KHR_texture_transform: texture units per texcoord unit
    std::string key;                       // empty: no extras
    std::array<std::string, 3> image_keys;  // with a key: each image's (all non-empty)
};

std::vector<uint8_t> add_bark_material(const std::vector<uint8_t>& glb, const MaterialImages& images);

}  // namespace cambium::encode

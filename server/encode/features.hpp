// Per-instance metadata on an instanced scene (3D Tiles 1.1 tile content, issue 26 part 3):
// EXT_structural_metadata (a schema and one property table) and EXT_instance_features
// (each instancing node's _FEATURE_ID_0 attribute naming its row).
//
// Contract: `glb` is a scene .glb as encode_instanced_scene writes it (without levels);
// `node_rows` gives, per tree (its SceneTree::name: the wood node "<name>", or "<name>/<m>"
// for each of several wood meshes; leaf nodes are left alone), the property table row of
// each of its instances, in its instancing order. Every node named keeps its EXT_mesh_gpu_instancing
// attributes and gains "_FEATURE_ID_0" (a FLOAT accessor: rows are exact below 2^24) and
// EXT_instance_features {"featureIds": [{"featureCount", "attribute": 0, "propertyTable":
// 0}]}; the document gains the schema `schema` (JSON, as the extension spells it) and the
// property table of class `cls` with `count` rows whose columns are `columns`: each either
// strings (STRING: UTF-8 values and UINT32 offsets) or numbers (SCALAR FLOAT32 or INT32 as
// the schema's class says), each column's buffer views 8-byte aligned in the BIN chunk.
// Both extensions are declared in extensionsUsed (not required: a viewer without them
// draws the same scene). Throws std::invalid_argument for a column of the wrong length, an
// unknown node name or a row count that differs from a node's instances.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace cambium::encode {

struct FeatureColumn {
    std::string name;
    std::vector<std::string> strings;  // STRING columns
    std::vector<double> numbers;       // SCALAR columns (FLOAT32 or INT32 by the schema)
};

std::vector<uint8_t> add_instance_features(const std::vector<uint8_t>& glb, const nlohmann::json& schema,
                                           const std::string& cls, size_t count,
                                           const std::vector<FeatureColumn>& columns,
                                           const std::map<std::string, std::vector<uint32_t>>& node_rows);

}  // namespace cambium::encode

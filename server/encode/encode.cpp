// Encoders TriMesh -> .drc / .glb and the matching decoders (see encode.hpp).
//
// Encoding builds one draco::Mesh straight from the TriMesh arrays (one memcpy per
// attribute, identity point mapping, no deduplication: the mesh is already indexed).
// GLB decoding parses the container itself (header, JSON chunk, BIN chunk) and decodes
// the KHR_draco_mesh_compression buffer view with draco::Decoder, so no glTF library is
// needed; every offset and length from the file is checked before it is used.
#include <cstddef>  // before encode.hpp: core/trimesh.hpp uses size_t without including it

#include "encode/encode.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>

#include <draco/compression/decode.h>
#include <draco/compression/draco_compression_options.h>
#include <draco/compression/encode.h>
#include <draco/core/decoder_buffer.h>
#include <draco/core/encoder_buffer.h>
#include <draco/io/gltf_encoder.h>
#include <draco/material/material.h>
#include <draco/mesh/mesh.h>
#include <nlohmann/json.hpp>

namespace cambium::encode {
namespace {

[[noreturn]] void fail(const std::string& what) { throw std::runtime_error(what); }

int resolve_position_bits(const TriMesh& mesh, const spec::Draco& opt, double voxel_size) {
    if (opt.position_bits != 0) return opt.position_bits;
    return auto_position_bits(mesh, voxel_size / 4.0);
}

// Copies `count` values of `comps` floats into a new float attribute with identity mapping.
void add_float_attribute(draco::Mesh& dm, draco::GeometryAttribute::Type type, int comps,
                         const std::vector<float>& data, size_t count) {
    draco::GeometryAttribute ga;
    ga.Init(type, nullptr, int8_t(comps), draco::DT_FLOAT32, false, int64_t(sizeof(float) * comps), 0);
    const int id = dm.AddAttribute(ga, true, uint32_t(count));
    if (id < 0) fail("draco: could not add attribute");
    dm.attribute(id)->buffer()->Write(0, data.data(), sizeof(float) * comps * count);
}

std::unique_ptr<draco::Mesh> to_draco(const TriMesh& mesh) {
    const size_t nv = mesh.vertex_count(), nt = mesh.triangle_count();
    if (mesh.positions.size() != 3 * nv || mesh.indices.size() != 3 * nt)
        throw std::invalid_argument("encode: positions / indices are not whole triples");
    if (nv > std::numeric_limits<uint32_t>::max() / 2 || nt > std::numeric_limits<uint32_t>::max() / 4)
        throw std::invalid_argument("encode: mesh too large for Draco");
    if (!mesh.normals.empty() && mesh.normals.size() != 3 * nv)
        throw std::invalid_argument("encode: normals must have one xyz per vertex");
    if (!mesh.texcoords.empty() && mesh.texcoords.size() != 2 * nv)
        throw std::invalid_argument("encode: texcoords must have one uv per vertex");

    auto dm = std::make_unique<draco::Mesh>();
    dm->set_num_points(uint32_t(nv));
    add_float_attribute(*dm, draco::GeometryAttribute::POSITION, 3, mesh.positions, nv);
    if (!mesh.normals.empty()) add_float_attribute(*dm, draco::GeometryAttribute::NORMAL, 3, mesh.normals, nv);
    if (!mesh.texcoords.empty())
        add_float_attribute(*dm, draco::GeometryAttribute::TEX_COORD, 2, mesh.texcoords, nv);

    // Faces: Mesh::Face is std::array<PointIndex, 3> and PointIndex wraps a uint32_t.
    dm->SetNumFaces(nt);
    const uint32_t* idx = mesh.indices.data();
    for (size_t t = 0; t < nt; ++t) {
        const uint32_t a = idx[3 * t], b = idx[3 * t + 1], c = idx[3 * t + 2];
        if (a >= nv || b >= nv || c >= nv) throw std::invalid_argument("encode: index out of range");
        dm->SetFace(draco::FaceIndex(uint32_t(t)),
                    {draco::PointIndex(a), draco::PointIndex(b), draco::PointIndex(c)});
    }
    return dm;
}

std::vector<uint8_t> to_bytes(const draco::EncoderBuffer& buf) {
    const auto* p = reinterpret_cast<const uint8_t*>(buf.data());
    return std::vector<uint8_t>(p, p + buf.size());
}

// Reads attribute `att` (any numeric type, >= comps components) for every point.
void read_attribute(const draco::PointAttribute* att, int comps, uint32_t num_points,
                    std::vector<float>& out, const char* name) {
    if (att == nullptr) fail(std::string("draco: missing ") + name + " attribute");
    if (att->num_components() < comps) fail(std::string("draco: ") + name + " has too few components");
    const size_t values = att->size();
    out.resize(size_t(num_points) * comps);
    if (att->is_mapping_identity() && att->data_type() == draco::DT_FLOAT32 &&
        att->num_components() == comps && att->byte_stride() == int64_t(sizeof(float) * comps) &&
        att->byte_offset() == 0 && values >= num_points &&
        att->buffer() != nullptr && att->buffer()->data_size() >= sizeof(float) * comps * num_points) {
        std::memcpy(out.data(), att->buffer()->data(), sizeof(float) * comps * num_points);
        return;
    }
    if (!att->is_mapping_identity() && att->indices_map_size() < num_points)
        fail(std::string("draco: ") + name + " point map too short");
    for (uint32_t p = 0; p < num_points; ++p) {
        const draco::AttributeValueIndex avi = att->mapped_index(draco::PointIndex(p));
        if (avi.value() >= values) fail(std::string("draco: ") + name + " value index out of range");
        if (!att->ConvertValue<float>(avi, int8_t(comps), out.data() + size_t(p) * comps))
            fail(std::string("draco: cannot read ") + name);
    }
}

// Appends decoded mesh `dm` to `out`; attribute pointers choose what to read (may be null).
void append_from_draco(const draco::Mesh& dm, const draco::PointAttribute* pos,
                       const draco::PointAttribute* nrm, const draco::PointAttribute* tex, bool flip_v,
                       TriMesh& out) {
    const uint32_t np = dm.num_points();
    const uint32_t nf = dm.num_faces();
    const size_t base = out.vertex_count();
    if (base + np > std::numeric_limits<uint32_t>::max()) fail("decode: too many vertices");

    std::vector<float> tmp;
    read_attribute(pos, 3, np, tmp, "POSITION");
    for (float v : tmp)
        if (!std::isfinite(v)) fail("decode: non-finite position");
    out.positions.insert(out.positions.end(), tmp.begin(), tmp.end());
    if (nrm != nullptr) {
        read_attribute(nrm, 3, np, tmp, "NORMAL");
        out.normals.insert(out.normals.end(), tmp.begin(), tmp.end());
    }
    if (tex != nullptr) {
        read_attribute(tex, 2, np, tmp, "TEX_COORD");
        if (flip_v)
            for (size_t i = 1; i < tmp.size(); i += 2) tmp[i] = 1.0f - tmp[i];
        out.texcoords.insert(out.texcoords.end(), tmp.begin(), tmp.end());
    }
    const size_t first = out.indices.size();
    out.indices.resize(first + size_t(nf) * 3);
    uint32_t* idx = out.indices.data() + first;
    for (uint32_t f = 0; f < nf; ++f) {
        const draco::Mesh::Face& face = dm.face(draco::FaceIndex(f));
        for (int k = 0; k < 3; ++k) {
            const uint32_t v = face[k].value();
            if (v >= np) fail("decode: face index out of range");
            idx[3 * f + k] = uint32_t(base + v);
        }
    }
}

std::unique_ptr<draco::Mesh> decode_draco_mesh(const uint8_t* data, size_t size) {
    if (size == 0) fail("draco: empty input");
    draco::DecoderBuffer buf;
    buf.Init(reinterpret_cast<const char*>(data), size);
    auto type = draco::Decoder::GetEncodedGeometryType(&buf);
    if (!type.ok()) fail("draco: " + type.status().error_msg_string());
    if (type.value() != draco::TRIANGULAR_MESH) fail("draco: not a triangle mesh");
    draco::Decoder dec;
    auto res = dec.DecodeMeshFromBuffer(&buf);
    if (!res.ok()) fail("draco: " + res.status().error_msg_string());
    std::unique_ptr<draco::Mesh> m = std::move(res).value();
    if (m == nullptr) fail("draco: decoder returned no mesh");
    return m;
}

// ---- GLB container helpers.
constexpr uint32_t kGlbMagic = 0x46546C67;      // "glTF"
constexpr uint32_t kChunkJson = 0x4E4F534A;     // "JSON"
constexpr uint32_t kChunkBin = 0x004E4942;      // "BIN\0"

uint32_t read_u32(const uint8_t* p) {
    return uint32_t(p[0]) | (uint32_t(p[1]) << 8) | (uint32_t(p[2]) << 16) | (uint32_t(p[3]) << 24);
}

const nlohmann::json& member(const nlohmann::json& obj, const char* key, const char* where) {
    if (!obj.is_object()) fail(std::string("glb: ") + where + " is not an object");
    auto it = obj.find(key);
    if (it == obj.end()) fail(std::string("glb: ") + where + " has no \"" + key + "\"");
    return *it;
}

uint64_t as_index(const nlohmann::json& v, const char* what) {
    if (v.is_number_unsigned()) return v.get<uint64_t>();
    if (v.is_number_integer() && v.get<int64_t>() >= 0) return uint64_t(v.get<int64_t>());
    fail(std::string("glb: ") + what + " is not a non-negative integer");
}

uint64_t optional_index(const nlohmann::json& obj, const char* key, uint64_t fallback, const char* what) {
    auto it = obj.find(key);
    return it == obj.end() ? fallback : as_index(*it, what);
}

const nlohmann::json& element(const nlohmann::json& arr, uint64_t i, const char* what) {
    if (!arr.is_array() || i >= arr.size()) fail(std::string("glb: ") + what + " index out of range");
    return arr[size_t(i)];
}

}  // namespace

int auto_position_bits(const TriMesh& mesh, double max_error) {
    const size_t nv = mesh.vertex_count();
    double extent = 0;
    if (nv > 0) {
        float lo[3], hi[3];
        for (int k = 0; k < 3; ++k) lo[k] = hi[k] = mesh.positions[k];
        const float* p = mesh.positions.data();
        for (size_t v = 1; v < nv; ++v)
            for (int k = 0; k < 3; ++k) {
                lo[k] = std::min(lo[k], p[3 * v + k]);
                hi[k] = std::max(hi[k], p[3 * v + k]);
            }
        for (int k = 0; k < 3; ++k) extent = std::max(extent, double(hi[k]) - double(lo[k]));
    }
    if (!(extent > 0)) return 8;                    // empty or single point: anything works
    if (!(max_error > 0) || !std::isfinite(extent)) return 30;
    for (int bits = 8; bits <= 30; ++bits) {
        const double step = extent / double((uint64_t(1) << bits) - 1);
        if (0.5 * step <= max_error) return bits;
    }
    return 30;
}

std::vector<uint8_t> encode_drc(const TriMesh& mesh, const spec::Draco& opt, double voxel_size) {
    const int bits = resolve_position_bits(mesh, opt, voxel_size);
    std::unique_ptr<draco::Mesh> dm = to_draco(mesh);
    draco::Encoder enc;
    enc.SetAttributeQuantization(draco::GeometryAttribute::POSITION, bits);
    enc.SetAttributeQuantization(draco::GeometryAttribute::NORMAL, opt.normal_bits);
    enc.SetAttributeQuantization(draco::GeometryAttribute::TEX_COORD, opt.texcoord_bits);
    enc.SetSpeedOptions(opt.encode_speed, opt.decode_speed);
    enc.SetEncodingMethod(opt.encode_speed < 10 ? draco::MESH_EDGEBREAKER_ENCODING
                                                : draco::MESH_SEQUENTIAL_ENCODING);
    draco::EncoderBuffer buf;
    const draco::Status st = enc.EncodeMeshToBuffer(*dm, &buf);
    if (!st.ok()) fail("draco encode: " + st.error_msg_string());
    return to_bytes(buf);
}

std::vector<uint8_t> encode_glb(const TriMesh& mesh, const spec::Draco& opt, double voxel_size) {
    const int bits = resolve_position_bits(mesh, opt, voxel_size);
    std::unique_ptr<draco::Mesh> dm = to_draco(mesh);

    // One plain PBR material so that the primitive's "material": 0 resolves.
    draco::Material* mat = dm->GetMaterialLibrary().MutableMaterial(0);
    mat->SetName("bark");
    mat->SetColorFactor(draco::Vector4f(0.45f, 0.33f, 0.22f, 1.0f));
    mat->SetMetallicFactor(0.0f);
    mat->SetRoughnessFactor(0.9f);
    mat->SetDoubleSided(false);

    // draco::GltfEncoder derives both speeds from compression_level (speed = 10 - level).
    draco::DracoCompressionOptions dco;
    dco.compression_level = std::clamp(10 - opt.encode_speed, 0, 10);
    dco.quantization_position.SetQuantizationBits(bits);
    dco.quantization_bits_normal = opt.normal_bits;
    dco.quantization_bits_tex_coord = opt.texcoord_bits;
    dm->SetCompressionOptions(dco);
    dm->SetCompressionEnabled(true);

    draco::GltfEncoder enc;
    draco::EncoderBuffer buf;
    const draco::Status st = enc.EncodeToBuffer(*dm, &buf);
    if (!st.ok()) fail("glTF encode: " + st.error_msg_string());
    return to_bytes(buf);
}

TriMesh decode_drc(const std::vector<uint8_t>& bytes) {
    std::unique_ptr<draco::Mesh> dm = decode_draco_mesh(bytes.data(), bytes.size());
    TriMesh out;
    append_from_draco(*dm, dm->GetNamedAttribute(draco::GeometryAttribute::POSITION),
                      dm->GetNamedAttribute(draco::GeometryAttribute::NORMAL),
                      dm->GetNamedAttribute(draco::GeometryAttribute::TEX_COORD), false, out);
    return out;
}

TriMesh decode_glb(const std::vector<uint8_t>& bytes) {
    const size_t n = bytes.size();
    const uint8_t* b = bytes.data();
    if (n < 20) fail("glb: shorter than header + chunk header");
    if (read_u32(b) != kGlbMagic) fail("glb: bad magic");
    if (read_u32(b + 4) != 2) fail("glb: unsupported version " + std::to_string(read_u32(b + 4)));
    const uint64_t length = read_u32(b + 8);
    if (length > n) fail("glb: header length " + std::to_string(length) + " exceeds " + std::to_string(n) + " bytes");
    if (length < 20) fail("glb: header length too small");

    const uint64_t json_len = read_u32(b + 12);
    if (read_u32(b + 16) != kChunkJson) fail("glb: first chunk is not JSON");
    if (20 + json_len > length) fail("glb: JSON chunk overruns the file");
    const uint8_t* json_begin = b + 20;
    const uint8_t* json_end = json_begin + json_len;

    const uint8_t* bin = nullptr;
    uint64_t bin_len = 0;
    const uint64_t next = 20 + json_len;
    if (next + 8 <= length) {
        bin_len = read_u32(b + next);
        if (read_u32(b + next + 4) != kChunkBin) fail("glb: second chunk is not BIN");
        if (next + 8 + bin_len > length) fail("glb: BIN chunk overruns the file");
        bin = b + next + 8;
    } else if (next != length) {
        fail("glb: trailing bytes after JSON chunk");
    }

    const nlohmann::json doc = nlohmann::json::parse(json_begin, json_end, nullptr, false);
    if (doc.is_discarded() || !doc.is_object()) fail("glb: JSON chunk is not a JSON object");

    const nlohmann::json& meshes = member(doc, "meshes", "document");
    if (!meshes.is_array() || meshes.empty()) fail("glb: no meshes");
    const nlohmann::json& prims = member(element(meshes, 0, "mesh"), "primitives", "mesh 0");
    if (!prims.is_array() || prims.empty()) fail("glb: mesh 0 has no primitives");
    const nlohmann::json& views = member(doc, "bufferViews", "document");

    // All primitives must be Draco-compressed triangles; they are concatenated.
    std::vector<std::unique_ptr<draco::Mesh>> decoded;
    std::vector<std::array<const draco::PointAttribute*, 3>> atts;
    bool all_normals = true, all_tex = true;
    for (const nlohmann::json& prim : prims) {
        if (!prim.is_object()) fail("glb: primitive is not an object");
        if (optional_index(prim, "mode", 4, "primitive mode") != 4) fail("glb: primitive is not triangles");
        const nlohmann::json& ext = member(member(prim, "extensions", "primitive"),
                                           "KHR_draco_mesh_compression", "primitive extensions");
        const uint64_t view_index = as_index(member(ext, "bufferView", "KHR_draco_mesh_compression"), "bufferView");
        const nlohmann::json& view = element(views, view_index, "bufferView");
        if (!view.is_object()) fail("glb: bufferView is not an object");
        const uint64_t buffer = as_index(member(view, "buffer", "bufferView"), "buffer");
        if (buffer != 0) fail("glb: Draco data outside the GLB BIN buffer");
        const nlohmann::json& buffers = member(doc, "buffers", "document");
        const nlohmann::json& buf0 = element(buffers, 0, "buffer");
        if (!buf0.is_object() || buf0.contains("uri")) fail("glb: buffer 0 is not the BIN chunk");
        const uint64_t offset = optional_index(view, "byteOffset", 0, "byteOffset");
        const uint64_t size = as_index(member(view, "byteLength", "bufferView"), "byteLength");
        if (bin == nullptr) fail("glb: no BIN chunk");
        if (offset > bin_len || size > bin_len - offset) fail("glb: bufferView outside the BIN chunk");

        std::unique_ptr<draco::Mesh> dm = decode_draco_mesh(bin + offset, size_t(size));
        const nlohmann::json& amap = member(ext, "attributes", "KHR_draco_mesh_compression");
        if (!amap.is_object()) fail("glb: Draco attributes is not an object");
        auto lookup = [&](const char* name) -> const draco::PointAttribute* {
            auto it = amap.find(name);
            if (it == amap.end()) return nullptr;
            const uint64_t uid = as_index(*it, "Draco attribute id");
            if (uid > std::numeric_limits<uint32_t>::max()) fail("glb: Draco attribute id out of range");
            const draco::PointAttribute* a = dm->GetAttributeByUniqueId(uint32_t(uid));
            if (a == nullptr) fail(std::string("glb: Draco data lacks attribute for ") + name);
            return a;
        };
        const draco::PointAttribute* pos = lookup("POSITION");
        if (pos == nullptr) fail("glb: primitive has no POSITION");
        const draco::PointAttribute* nrm = lookup("NORMAL");
        const draco::PointAttribute* tex = lookup("TEXCOORD_0");
        all_normals = all_normals && nrm != nullptr;
        all_tex = all_tex && tex != nullptr;
        atts.push_back({pos, nrm, tex});
        decoded.push_back(std::move(dm));
    }

    TriMesh out;
    for (size_t i = 0; i < decoded.size(); ++i)
        append_from_draco(*decoded[i], atts[i][0], all_normals ? atts[i][1] : nullptr,
                          all_tex ? atts[i][2] : nullptr, /*flip_v=*/true, out);
    return out;
}

}  // namespace cambium::encode

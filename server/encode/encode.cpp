// Encoders TriMesh -> .drc / .glb and the matching decoders (see encode.hpp).
//
// Encoding builds draco::Meshes straight from the TriMesh arrays (one memcpy per
// attribute, identity point mapping, no deduplication: the mesh is already indexed).
//
// The .glb is written by hand rather than with draco::GltfEncoder because GltfEncoder
// encodes a mesh's primitives one after another on the calling thread, and Draco had become
// the slowest stage. encode_glb cuts a large mesh into spatial chunks, encodes them
// concurrently with draco::Encoder and writes one glTF mesh with one
// KHR_draco_mesh_compression primitive per chunk. Measured on the 2-core VM, 1.31 M-triangle
// icosphere, best of 3, GLIBC_TUNABLES=glibc.malloc.hugetlb=1:glibc.malloc.arena_max=1:
// GltfEncoder 585 / 376 ms at encode speed 4 / 6, one chunk 613 / 371 ms, two chunks
// 332 / 229 ms, +0.9 % / +0.5 % bytes. Without arena_max=1 two chunks gain little
// (542 / 368 ms): the second thread allocates from its own malloc arena, which
// glibc.malloc.hugetlb=1 does not back with huge pages, and its ~25 k first-touch 4 KiB page
// faults per 650 k-triangle chunk cost ~200 ms here (see core/process_tuning.hpp).
// Every chunk uses the same explicit position (and texcoord) quantization grid, the whole
// mesh's bounding box, so a vertex shared by two chunks decodes to the same bits in both
// and the surface does not crack; normals are quantized per value (octahedral), so equal
// bits in give equal bits out.
//
// GLB decoding parses the container itself (header, JSON chunk, BIN chunk) and decodes
// each KHR_draco_mesh_compression buffer view with draco::Decoder, so no glTF library is
// needed; every offset and length from the file is checked before it is used. Several
// primitives are merged into one TriMesh and their seams welded (weld_seams).
#include <cstddef>  // before encode.hpp: core/trimesh.hpp uses size_t without including it

#include "encode/encode.hpp"
#include "encode/accessors.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <limits>
#include <memory>
#include <numeric>
#include <stdexcept>
#include <string>
#include <system_error>
#include <thread>
#include <utility>

#include <draco/compression/decode.h>
#include <draco/compression/encode.h>
#include <draco/core/decoder_buffer.h>
#include <draco/core/encoder_buffer.h>
#include <draco/core/quantization_utils.h>
#include <draco/mesh/mesh.h>
#include <nlohmann/json.hpp>

namespace cambium::encode {
namespace {

[[noreturn]] void fail(const std::string& what) { throw std::runtime_error(what); }

// Copies `count` values of `comps` floats into a new float attribute with identity mapping.
void add_float_attribute(draco::Mesh& dm, draco::GeometryAttribute::Type type, int comps,
                         const std::vector<float>& data, size_t count) {
    draco::GeometryAttribute ga;
    ga.Init(type, nullptr, int8_t(comps), draco::DT_FLOAT32, false, int64_t(sizeof(float) * comps), 0);
    const int id = dm.AddAttribute(ga, true, uint32_t(count));
    if (id < 0) fail("draco: could not add attribute");
    dm.attribute(id)->buffer()->Write(0, data.data(), sizeof(float) * comps * count);
}

// Array sizes consistent and within Draco's limits (indices are checked where they are read).
void check_shape(const TriMesh& mesh) {
    const size_t nv = mesh.vertex_count(), nt = mesh.triangle_count();
    if (mesh.positions.size() != 3 * nv || mesh.indices.size() != 3 * nt)
        throw std::invalid_argument("encode: positions / indices are not whole triples");
    if (nv > std::numeric_limits<uint32_t>::max() / 2 || nt > std::numeric_limits<uint32_t>::max() / 4)
        throw std::invalid_argument("encode: mesh too large for Draco");
    if (!mesh.normals.empty() && mesh.normals.size() != 3 * nv)
        throw std::invalid_argument("encode: normals must have one xyz per vertex");
    if (!mesh.texcoords.empty() && mesh.texcoords.size() != 2 * nv)
        throw std::invalid_argument("encode: texcoords must have one uv per vertex");
    if (!mesh.colors.empty() && mesh.colors.size() != 3 * nv)
        throw std::invalid_argument("encode: colors must have one rgb per vertex");
    if (!mesh.wind.empty() && mesh.wind.size() != 4 * nv)
        throw std::invalid_argument("encode: wind must have four bytes per vertex");
    if (!mesh.tangents.empty() && mesh.tangents.size() != 4 * nv)
        throw std::invalid_argument("encode: tangents must have four floats per vertex");
}

std::unique_ptr<draco::Mesh> to_draco(const TriMesh& mesh) {
    check_shape(mesh);
    const size_t nv = mesh.vertex_count(), nt = mesh.triangle_count();
    auto dm = std::make_unique<draco::Mesh>();
    dm->set_num_points(uint32_t(nv));
    add_float_attribute(*dm, draco::GeometryAttribute::POSITION, 3, mesh.positions, nv);
    if (!mesh.normals.empty()) add_float_attribute(*dm, draco::GeometryAttribute::NORMAL, 3, mesh.normals, nv);
    if (!mesh.texcoords.empty())
        add_float_attribute(*dm, draco::GeometryAttribute::TEX_COORD, 2, mesh.texcoords, nv);
    if (!mesh.colors.empty()) {  // 8-bit sRGB, normalized (glTF COLOR_0 as UNSIGNED_BYTE)
        draco::GeometryAttribute ga;
        ga.Init(draco::GeometryAttribute::COLOR, nullptr, 3, draco::DT_UINT8, true, 3, 0);
        const int id = dm->AddAttribute(ga, true, uint32_t(nv));
        if (id < 0) fail("draco: could not add attribute");
        dm->attribute(id)->buffer()->Write(0, mesh.colors.data(), 3 * nv);
    }
    if (!mesh.wind.empty()) {  // glTF _WIND: a generic attribute of four normalized bytes (lossless)
        draco::GeometryAttribute ga;
        ga.Init(draco::GeometryAttribute::GENERIC, nullptr, 4, draco::DT_UINT8, true, 4, 0);
        const int id = dm->AddAttribute(ga, true, uint32_t(nv));
        if (id < 0) fail("draco: could not add attribute");
        dm->attribute(id)->buffer()->Write(0, mesh.wind.data(), 4 * nv);
    }
    if (!mesh.tangents.empty())  // glTF TANGENT: a generic float attribute (quantized by the encoder)
        add_float_attribute(*dm, draco::GeometryAttribute::GENERIC, 4, mesh.tangents, nv);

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

// Speeds and connectivity method shared by .drc and .glb (speed 10 drops Edgebreaker).
void set_speeds(draco::Encoder& enc, const spec::Draco& opt) {
    enc.SetSpeedOptions(opt.encode_speed, opt.decode_speed);
    enc.SetEncodingMethod(opt.encode_speed < 10 ? draco::MESH_EDGEBREAKER_ENCODING
                                                : draco::MESH_SEQUENTIAL_ENCODING);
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

// Appends `comps` bytes per point of attribute `att` (COLOR, _WIND: normalized bytes) to `out`.
void append_bytes(const draco::PointAttribute* att, int comps, uint32_t np, const char* name, std::vector<uint8_t>& out) {
    if (att->num_components() < comps) fail(std::string("draco: ") + name + " has too few components");
    if (!att->is_mapping_identity() && att->indices_map_size() < np) fail(std::string("draco: ") + name + " point map too short");
    const size_t first = out.size();
    out.resize(first + size_t(comps) * size_t(np));
    for (uint32_t p = 0; p < np; ++p) {
        const draco::AttributeValueIndex avi = att->mapped_index(draco::PointIndex(p));
        if (avi.value() >= att->size()) fail(std::string("draco: ") + name + " value index out of range");
        if (!att->ConvertValue<uint8_t>(avi, int8_t(comps), out.data() + first + size_t(comps) * p))
            fail(std::string("draco: cannot read ") + name);
    }
}

// Appends decoded mesh `dm` to `out`; attribute pointers choose what to read (may be null).
void append_from_draco(const draco::Mesh& dm, const draco::PointAttribute* pos,
                       const draco::PointAttribute* nrm, const draco::PointAttribute* tex, bool flip_v,
                       TriMesh& out, const draco::PointAttribute* col = nullptr,
                       const draco::PointAttribute* wind = nullptr, const draco::PointAttribute* tan = nullptr) {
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
    if (col != nullptr) append_bytes(col, 3, np, "COLOR", out.colors);
    if (wind != nullptr) append_bytes(wind, 4, np, "_WIND", out.wind);
    if (tan != nullptr) {
        read_attribute(tan, 4, np, tmp, "TANGENT");
        out.tangents.insert(out.tangents.end(), tmp.begin(), tmp.end());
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

void put_u32(std::vector<uint8_t>& out, uint32_t v) {
    for (int k = 0; k < 4; ++k) out.push_back(uint8_t(v >> (8 * k)));
}

// ---- Chunked GLB encoding.

// encode_glb's automatic chunk count gives every chunk at least this many triangles:
// smaller chunks save less time than their cut edges and headers cost in bytes.
constexpr size_t kMinChunkTriangles = 100000;
constexpr int kTangentBits = 8;  // TANGENT's quantization: 1/255 of [-1, 1] per component
constexpr int kMaxChunks = 16;

// One quantization grid for every chunk: positions over the whole mesh's bounding box
// (origin = its minimum corner, range = its largest extent, as Draco picks for one mesh),
// texcoords likewise over the whole mesh's (glTF-flipped) uv box.
struct Grid {
    int position_bits = 0;
    std::array<float, 3> origin{};
    float range = 1;
    bool has_uv = false;
    std::array<float, 2> uv_origin{};
    float uv_range = 1;
};

}  // namespace

std::vector<float> triangle_centroids(const TriMesh& mesh) {
    const size_t nt = mesh.triangle_count();
    std::vector<float> centroid(3 * nt);
    for (size_t t = 0; t < nt; ++t)
        for (int c = 0; c < 3; ++c)
            centroid[3 * t + c] = mesh.positions[3 * size_t(mesh.indices[3 * t]) + c] +
                                  mesh.positions[3 * size_t(mesh.indices[3 * t + 1]) + c] +
                                  mesh.positions[3 * size_t(mesh.indices[3 * t + 2]) + c];
    return centroid;
}

// split_chunks (accessors.hpp): the cut is the matching quantile (the median for an even split) of the
// triangle centroids along the longest axis of their bounding box, then each side is split
// again. Ties are broken by triangle id, so the ranges depend only on the mesh; each range
// stays in ascending id order (a stable partition). Needs end - begin >= parts.
void split_chunks(const std::vector<float>& centroid, std::vector<uint32_t>& order, size_t begin, size_t end,
                  int parts, std::vector<std::pair<size_t, size_t>>& out) {
    if (parts <= 1) {
        out.push_back({begin, end});
        return;
    }
    float lo[3], hi[3];
    for (int k = 0; k < 3; ++k) lo[k] = hi[k] = centroid[3 * size_t(order[begin]) + k];
    for (size_t i = begin; i < end; ++i)
        for (int k = 0; k < 3; ++k) {
            const float c = centroid[3 * size_t(order[i]) + k];
            lo[k] = std::min(lo[k], c);
            hi[k] = std::max(hi[k], c);
        }
    int axis = 0;
    for (int k = 1; k < 3; ++k)
        if (hi[k] - lo[k] > hi[axis] - lo[axis]) axis = k;
    const int left = parts / 2;
    const size_t n = end - begin, nl = n * size_t(left) / size_t(parts);
    std::vector<std::pair<float, uint32_t>> keys(n);
    for (size_t i = 0; i < n; ++i) keys[i] = {centroid[3 * size_t(order[begin + i]) + axis], order[begin + i]};
    std::nth_element(keys.begin(), keys.begin() + long(nl), keys.end());
    const std::pair<float, uint32_t> cut = keys[nl];  // the first key of the right side
    std::stable_partition(order.begin() + long(begin), order.begin() + long(end), [&](uint32_t t) {
        return std::make_pair(centroid[3 * size_t(t) + axis], t) < cut;
    });
    split_chunks(centroid, order, begin, begin + nl, left, out);
    split_chunks(centroid, order, begin + nl, end, parts - left, out);
}

nlohmann::json y_up_nodes(nlohmann::json mesh_node) {
    const double h = std::sqrt(0.5);
    mesh_node["mesh"] = 0;
    return nlohmann::json::array(
        {nlohmann::json{{"name", "tree"}, {"rotation", {-h, 0.0, 0.0, h}}, {"children", {1}}}, std::move(mesh_node)});
}

namespace {

struct EncodedChunk {
    std::vector<uint8_t> bytes;
    size_t points = 0, faces = 0;          // as Draco encoded them (it may split vertices)
    int position_id = -1, normal_id = -1, texcoord_id = -1, color_id = -1, wind_id = -1, tangent_id = -1;  // Draco unique ids
    std::array<float, 3> lo{}, hi{};       // decoded (dequantized) position bounds
    std::exception_ptr error;
};

// Encodes triangles tris[0, count) of `mesh` (indices already checked) as one Draco mesh
// on `grid`. Vertices keep their relative order; texcoords get glTF's v = 1 - v.
void encode_chunk(const TriMesh& mesh, const uint32_t* tris, size_t count, const spec::Draco& opt,
                  const Grid& grid, EncodedChunk& out) {
    const size_t nv = mesh.vertex_count();
    const bool has_n = !mesh.normals.empty(), has_uv = !mesh.texcoords.empty(), has_c = !mesh.colors.empty(),
               has_w = !mesh.wind.empty(), has_t = !mesh.tangents.empty();
    constexpr uint32_t kUnused = std::numeric_limits<uint32_t>::max();
    std::vector<uint32_t> local(nv, kUnused);
    for (size_t i = 0; i < count; ++i)
        for (int k = 0; k < 3; ++k) local[mesh.indices[3 * size_t(tris[i]) + k]] = 0;
    uint32_t used = 0;
    for (uint32_t& l : local)
        if (l != kUnused) l = used++;
    TriMesh part;
    part.positions.resize(3 * size_t(used));
    if (has_n) part.normals.resize(3 * size_t(used));
    if (has_uv) part.texcoords.resize(2 * size_t(used));
    if (has_c) part.colors.resize(3 * size_t(used));
    if (has_w) part.wind.resize(4 * size_t(used));
    if (has_t) part.tangents.resize(4 * size_t(used));
    for (size_t v = 0; v < nv; ++v) {
        const size_t l = local[v];
        if (l == kUnused) continue;
        for (int k = 0; k < 3; ++k) part.positions[3 * l + k] = mesh.positions[3 * v + k];
        if (has_n)
            for (int k = 0; k < 3; ++k) part.normals[3 * l + k] = mesh.normals[3 * v + k];
        if (has_uv) {
            part.texcoords[2 * l] = mesh.texcoords[2 * v];
            part.texcoords[2 * l + 1] = 1.0f - mesh.texcoords[2 * v + 1];
        }
        if (has_c)
            for (int k = 0; k < 3; ++k) part.colors[3 * l + k] = mesh.colors[3 * v + k];
        if (has_w)
            for (int k = 0; k < 4; ++k) part.wind[4 * l + k] = mesh.wind[4 * v + k];
        if (has_t)
            for (int k = 0; k < 4; ++k) part.tangents[4 * l + k] = mesh.tangents[4 * v + k];
    }
    part.indices.resize(3 * count);
    for (size_t i = 0; i < count; ++i)
        for (int k = 0; k < 3; ++k) part.indices[3 * i + k] = local[mesh.indices[3 * size_t(tris[i]) + k]];
    local = {};

    std::unique_ptr<draco::Mesh> dm = to_draco(part);
    draco::Encoder enc;
    enc.SetAttributeExplicitQuantization(draco::GeometryAttribute::POSITION, grid.position_bits, 3,
                                         grid.origin.data(), grid.range);
    enc.SetAttributeQuantization(draco::GeometryAttribute::NORMAL, opt.normal_bits);
    // The only float generic attribute is TANGENT (its w is +-1 exactly: a bit of 8 is its step)
    if (has_t) enc.SetAttributeQuantization(draco::GeometryAttribute::GENERIC, kTangentBits);
    if (grid.has_uv)
        enc.SetAttributeExplicitQuantization(draco::GeometryAttribute::TEX_COORD, opt.texcoord_bits, 2,
                                             grid.uv_origin.data(), grid.uv_range);
    set_speeds(enc, opt);
    enc.SetTrackEncodedProperties(true);  // the accessors need the encoded point count
    draco::EncoderBuffer buf;
    const draco::Status st = enc.EncodeMeshToBuffer(*dm, &buf);
    if (!st.ok()) fail("draco encode: " + st.error_msg_string());
    out.bytes = to_bytes(buf);
    out.points = enc.num_encoded_points();
    out.faces = enc.num_encoded_faces();
    auto uid = [&](draco::GeometryAttribute::Type t) {
        const draco::PointAttribute* a = dm->GetNamedAttribute(t);
        return a == nullptr ? -1 : int(a->unique_id());
    };
    out.position_id = uid(draco::GeometryAttribute::POSITION);
    out.normal_id = uid(draco::GeometryAttribute::NORMAL);
    out.texcoord_id = uid(draco::GeometryAttribute::TEX_COORD);
    out.color_id = uid(draco::GeometryAttribute::COLOR);
    // generic attributes in to_draco's order: _WIND (bytes) then TANGENT (floats)
    auto generic = [&](int i) {
        const draco::PointAttribute* a = i < dm->NumNamedAttributes(draco::GeometryAttribute::GENERIC)
                                             ? dm->GetNamedAttribute(draco::GeometryAttribute::GENERIC, i)
                                             : nullptr;
        return a == nullptr ? -1 : int(a->unique_id());
    };
    out.wind_id = has_w ? generic(0) : -1;
    out.tangent_id = has_t ? generic(has_w ? 1 : 0) : -1;

    // Bounds the decoder will see: Draco's own quantize / dequantize of the float bounds
    // (both are monotonic, so the extreme values map to the extreme values).
    const int32_t max_q = int32_t((uint32_t(1) << grid.position_bits) - 1);
    draco::Quantizer q;
    q.Init(grid.range, max_q);
    draco::Dequantizer dq;
    if (!dq.Init(grid.range, max_q)) fail("draco: bad quantization range");
    for (int k = 0; k < 3; ++k) {
        float lo = part.positions.empty() ? 0 : part.positions[k], hi = lo;
        for (size_t v = 0; v < part.vertex_count(); ++v) {
            lo = std::min(lo, part.positions[3 * v + k]);
            hi = std::max(hi, part.positions[3 * v + k]);
        }
        out.lo[k] = dq.DequantizeFloat(q.QuantizeFloat(lo - grid.origin[k])) + grid.origin[k];
        out.hi[k] = dq.DequantizeFloat(q.QuantizeFloat(hi - grid.origin[k])) + grid.origin[k];
    }
}

// The .glb container: one mesh with one Draco primitive per chunk, one bark material,
// the y-up root node over the mesh's node (y_up_nodes), one scene; the chunks' Draco data back to back (4-byte aligned) in BIN.
std::vector<uint8_t> write_glb(const std::vector<EncodedChunk>& chunks) {
    constexpr int kFloat = 5126, kUnsignedInt = 5125;
    const std::string draco_ext = "KHR_draco_mesh_compression";
    nlohmann::json accessors = nlohmann::json::array(), views = nlohmann::json::array(),
                   prims = nlohmann::json::array();
    std::vector<uint8_t> bin;
    for (const EncodedChunk& c : chunks) {
        while (bin.size() % 4) bin.push_back(0);
        const size_t view = views.size();
        views.push_back({{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", c.bytes.size()}});
        bin.insert(bin.end(), c.bytes.begin(), c.bytes.end());

        nlohmann::json attributes = nlohmann::json::object(), draco_ids = nlohmann::json::object();
        auto add = [&](const char* name, int uid, const char* type, nlohmann::json extra) {
            if (uid < 0) return;
            attributes[name] = accessors.size();
            draco_ids[name] = uid;
            extra["count"] = c.points;
            if (!extra.contains("componentType")) extra["componentType"] = kFloat;
            extra["type"] = type;
            accessors.push_back(std::move(extra));
        };
        add("POSITION", c.position_id, "VEC3",
            {{"min", {c.lo[0], c.lo[1], c.lo[2]}}, {"max", {c.hi[0], c.hi[1], c.hi[2]}}});
        add("NORMAL", c.normal_id, "VEC3", nlohmann::json::object());
        add("TEXCOORD_0", c.texcoord_id, "VEC2", nlohmann::json::object());
        add("COLOR_0", c.color_id, "VEC3", {{"componentType", 5121}, {"normalized", true}});  // UNSIGNED_BYTE
        add("_WIND", c.wind_id, "VEC4", {{"componentType", 5121}, {"normalized", true}});      // mesh/wind.hpp
        add("TANGENT", c.tangent_id, "VEC4", nlohmann::json::object());  // mesh/texture_space.hpp
        const size_t indices = accessors.size();
        accessors.push_back({{"count", 3 * c.faces}, {"componentType", kUnsignedInt}, {"type", "SCALAR"}});
        prims.push_back({{"attributes", attributes},
                         {"indices", indices},
                         {"material", 0},
                         {"mode", 4},
                         {"extensions", {{draco_ext, {{"bufferView", view}, {"attributes", draco_ids}}}}}});
    }
    while (bin.size() % 4) bin.push_back(0);

    const nlohmann::json doc = {
        {"asset", {{"version", "2.0"}, {"generator", "cambium"}}},
        {"extensionsUsed", {draco_ext}},
        {"extensionsRequired", {draco_ext}},
        {"scene", 0},
        {"scenes", {{{"nodes", {0}}}}},
        {"nodes", y_up_nodes(nlohmann::json::object())},
        {"meshes", {{{"primitives", prims}}}},
        {"materials",
         {{{"name", "bark"},
           {"pbrMetallicRoughness",
            {{"baseColorFactor", {0.45, 0.33, 0.22, 1.0}}, {"metallicFactor", 0.0}, {"roughnessFactor", 0.9}}}}}},
        {"accessors", accessors},
        {"bufferViews", views},
        {"buffers", {{{"byteLength", bin.size()}}}},
    };
    return glb_container(doc, bin);
}

// ---- GLB decoding: seam welding.

// Flags the vertices of one primitive (global ids [base, base + np), triangles idx[0, 3 nf))
// that lie on a boundary edge: a directed edge a->b without b->a. In a chunk of a closed
// mesh these are the seam vertices, and the vertices Draco split where a chunk's triangles
// meet a vertex in more than one fan; interior vertices of a closed surface are never flagged.
void flag_boundary(const uint32_t* idx, size_t nf, size_t base, size_t np, std::vector<uint8_t>& flag) {
    std::vector<uint32_t> start(np + 1, 0), to(3 * nf);
    for (size_t i = 0; i < 3 * nf; ++i) ++start[idx[i] - base + 1];
    for (size_t v = 0; v < np; ++v) start[v + 1] += start[v];
    std::vector<uint32_t> fill(start.begin(), start.end() - 1);
    for (size_t f = 0; f < nf; ++f)
        for (int k = 0; k < 3; ++k) to[fill[idx[3 * f + k] - base]++] = uint32_t(idx[3 * f + (k + 1) % 3] - base);
    for (size_t a = 0; a < np; ++a)
        for (uint32_t e = start[a]; e < start[a + 1]; ++e) {
            const uint32_t b = to[e];
            const auto first = to.begin() + start[b], last = to.begin() + start[b + 1];
            if (std::find(first, last, uint32_t(a)) == last) flag[base + a] = flag[base + b] = 1;
        }
}

// Merges flagged vertices whose position, normal and texcoord are bit-identical (the same
// vertex of the encoded mesh, decoded in two chunks or split by Draco) into the one with the
// lowest index, drops the merged copies and renumbers; the order of the rest is kept.
void weld_seams(TriMesh& m, const std::vector<uint8_t>& flag) {
    const size_t nv = m.vertex_count();
    const bool has_n = !m.normals.empty(), has_uv = !m.texcoords.empty(), has_c = !m.colors.empty(),
               has_w = !m.wind.empty();
    auto bits = [&](uint32_t v) {
        std::array<uint32_t, 10> k{};
        std::memcpy(k.data(), &m.positions[3 * size_t(v)], 12);
        if (has_n) std::memcpy(k.data() + 3, &m.normals[3 * size_t(v)], 12);
        if (has_uv) std::memcpy(k.data() + 6, &m.texcoords[2 * size_t(v)], 8);
        if (has_c) std::memcpy(k.data() + 8, &m.colors[3 * size_t(v)], 3);
        if (has_w) std::memcpy(k.data() + 9, &m.wind[4 * size_t(v)], 4);
        return k;
    };
    std::vector<std::pair<std::array<uint32_t, 10>, uint32_t>> cand;
    for (size_t v = 0; v < nv; ++v)
        if (flag[v]) cand.push_back({bits(uint32_t(v)), uint32_t(v)});
    std::sort(cand.begin(), cand.end());
    std::vector<uint32_t> rep(nv);
    std::iota(rep.begin(), rep.end(), 0u);
    bool merged = false;
    for (size_t i = 1; i < cand.size(); ++i)
        if (cand[i].first == cand[i - 1].first) {
            rep[cand[i].second] = rep[cand[i - 1].second];  // sorted by index within equal keys
            merged = true;
        }
    if (!merged) return;

    std::vector<uint32_t> id(nv);
    size_t kept = 0;
    for (size_t v = 0; v < nv; ++v) {
        if (rep[v] != v) {
            id[v] = id[rep[v]];  // rep[v] < v: already numbered
            continue;
        }
        id[v] = uint32_t(kept);
        for (int k = 0; k < 3; ++k) m.positions[3 * kept + k] = m.positions[3 * v + k];
        if (has_n)
            for (int k = 0; k < 3; ++k) m.normals[3 * kept + k] = m.normals[3 * v + k];
        if (has_uv)
            for (int k = 0; k < 2; ++k) m.texcoords[2 * kept + k] = m.texcoords[2 * v + k];
        if (has_c)
            for (int k = 0; k < 3; ++k) m.colors[3 * kept + k] = m.colors[3 * v + k];
        if (has_w)
            for (int k = 0; k < 4; ++k) m.wind[4 * kept + k] = m.wind[4 * v + k];
        if (!m.tangents.empty())
            for (int k = 0; k < 4; ++k) m.tangents[4 * kept + k] = m.tangents[4 * v + k];
        ++kept;
    }
    m.positions.resize(3 * kept);
    if (has_n) m.normals.resize(3 * kept);
    if (has_uv) m.texcoords.resize(2 * kept);
    if (has_c) m.colors.resize(3 * kept);
    if (has_w) m.wind.resize(4 * kept);
    if (!m.tangents.empty()) m.tangents.resize(4 * kept);
    for (uint32_t& i : m.indices) i = id[i];
}

// The seams of a mesh decoded in parts (first vertex, vertex count, first triangle each):
// their boundary vertices flagged, then welded.
void weld_parts(TriMesh& out, const std::vector<std::array<size_t, 3>>& parts) {
    std::vector<uint8_t> flag(out.vertex_count(), 0);
    for (size_t i = 0; i < parts.size(); ++i) {
        const size_t t1 = i + 1 < parts.size() ? parts[i + 1][2] : out.triangle_count();
        flag_boundary(out.indices.data() + 3 * parts[i][2], t1 - parts[i][2], parts[i][0], parts[i][1], flag);
    }
    weld_seams(out, flag);
}

}  // namespace

namespace {

std::vector<uint8_t> encode_glb_on_grid(const TriMesh& mesh, const spec::Draco& opt, const Grid& grid,
                                        int chunks);

// Draco's encoder options keep floats as std::to_string text (six decimals) and read them
// back with strtof (vectors: the origin) or atof (scalars: the range), so an explicit grid is
// the one those read-backs give. A Draco-exact float reads back as itself both ways.
bool draco_exact(float x) {
    const std::string s = std::to_string(x);
    return std::isfinite(x) && std::strtof(s.c_str(), nullptr) == x && float(std::atof(s.c_str())) == x;
}

// The largest Draco-exact float <= x (down) or the smallest >= x (up), via six decimals.
float draco_round(float x, bool up) {
    double c = (up ? std::ceil(double(x) * 1e6) : std::floor(double(x) * 1e6)) / 1e6;
    for (int i = 0; i < 64; ++i, c += up ? 1e-6 : -1e-6) {
        const float f = float(c);
        if ((up ? f >= x : f <= x) && draco_exact(f)) return f;
    }
    throw std::invalid_argument("encode: no Draco-exact quantization bound near " + std::to_string(x));
}

// auto_position_bits' rule on a given largest extent.
int bits_for_extent(double extent, double max_error) {
    if (!(extent > 0)) return 8;                    // empty or single point: anything works
    if (!(max_error > 0) || !std::isfinite(extent)) return 30;
    for (int bits = 8; bits <= 30; ++bits) {
        const double step = extent / double((uint64_t(1) << bits) - 1);
        if (0.5 * step <= max_error) return bits;
    }
    return 30;
}

// The explicit grid for one mesh from a Quantization: checked, and with every position (and
// texcoord, when q has a uv box) inside it. Without a uv box in q, a mesh with texcoords gets
// the uv grid fitted to its own (glTF-flipped when flip_v) uv box, as encode_glb_chunks does.
Grid grid_of(const Quantization& q, const TriMesh& mesh, bool flip_v) {
    if (q.bits < 1 || q.bits > 30) throw std::invalid_argument("encode: quantization bits must be in [1, 30]");
    if (!(q.range > 0) || !draco_exact(q.range))
        throw std::invalid_argument("encode: quantization range must be positive and Draco-exact");
    for (float o : q.origin)
        if (!draco_exact(o)) throw std::invalid_argument("encode: quantization origin must be Draco-exact");
    Grid g;
    g.position_bits = q.bits;
    g.origin = q.origin;
    g.range = q.range;
    const size_t nv = mesh.vertex_count();
    for (size_t v = 0; v < nv; ++v)
        for (int k = 0; k < 3; ++k) {
            const float d = mesh.positions[3 * v + k] - q.origin[k];  // as Draco subtracts the origin
            if (!(d >= 0 && d <= q.range)) throw std::invalid_argument("encode: position outside the quantization grid");
        }
    if (mesh.texcoords.empty() || nv == 0) return g;
    g.has_uv = true;
    float ulo, uhi, vlo, vhi;
    if (q.has_uv) {
        ulo = q.uv_lo[0], uhi = q.uv_hi[0];
        vlo = flip_v ? 1.0f - q.uv_hi[1] : q.uv_lo[1];
        vhi = flip_v ? 1.0f - q.uv_lo[1] : q.uv_hi[1];
        for (size_t v = 0; v < nv; ++v) {
            const float u = mesh.texcoords[2 * v], w = mesh.texcoords[2 * v + 1];
            if (!(u >= q.uv_lo[0] && u <= q.uv_hi[0] && w >= q.uv_lo[1] && w <= q.uv_hi[1]))
                throw std::invalid_argument("encode: texcoord outside the quantization box");
        }
        // A function of q alone (every mesh on q gets the same uv grid), Draco-exact, and
        // covering the box.
        g.uv_origin = {draco_round(ulo, false), draco_round(vlo, false)};
        g.uv_range = draco_round(std::max({uhi - g.uv_origin[0], vhi - g.uv_origin[1], 1e-6f}), true);
        return g;
    } else {
        auto vv = [&](size_t v) { return flip_v ? 1.0f - mesh.texcoords[2 * v + 1] : mesh.texcoords[2 * v + 1]; };
        ulo = uhi = mesh.texcoords[0];
        vlo = vhi = vv(0);
        for (size_t v = 0; v < nv; ++v) {
            const float u = mesh.texcoords[2 * v], w = vv(v);
            ulo = std::min(ulo, u), uhi = std::max(uhi, u), vlo = std::min(vlo, w), vhi = std::max(vhi, w);
        }
    }
    g.uv_origin = {ulo, vlo};
    g.uv_range = std::max(uhi - ulo, vhi - vlo);
    if (!(g.uv_range > 0)) g.uv_range = 1;
    return g;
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
    return bits_for_extent(extent, max_error);
}

Quantization shared_quantization(const std::vector<const TriMesh*>& meshes, double max_error) {
    Quantization q;
    bool any = false, all_uv = true;
    std::array<float, 3> lo{}, hi{};
    for (const TriMesh* m : meshes) {
        if (m == nullptr || m->vertex_count() == 0) continue;
        if (m->positions.size() % 3 != 0) throw std::invalid_argument("encode: positions are not whole triples");
        const std::array<float, 3> mlo = m->lo(), mhi = m->hi();
        for (int k = 0; k < 3; ++k) {
            lo[k] = any ? std::min(lo[k], mlo[k]) : mlo[k];
            hi[k] = any ? std::max(hi[k], mhi[k]) : mhi[k];
        }
        if (m->texcoords.size() != 2 * m->vertex_count()) {
            all_uv = false;
        } else {
            for (size_t v = 0; v < m->vertex_count(); ++v)
                for (int k = 0; k < 2; ++k) {
                    const float t = m->texcoords[2 * v + k];
                    const bool first = !q.has_uv && v == 0;
                    q.uv_lo[k] = first ? t : std::min(q.uv_lo[k], t);
                    q.uv_hi[k] = first ? t : std::max(q.uv_hi[k], t);
                }
            q.has_uv = true;
        }
        any = true;
    }
    q.has_uv = any && all_uv && q.has_uv;
    if (!q.has_uv) q.uv_lo = q.uv_hi = {0, 0};
    // Draco-exact bounds: the origin rounded down, the range up, so that the grid Draco
    // reads back is this one and still holds every position (x - origin <= range in float).
    for (int k = 0; k < 3; ++k) q.origin[k] = draco_round(lo[k], false);
    q.range = std::max({hi[0] - q.origin[0], hi[1] - q.origin[1], hi[2] - q.origin[2]});
    q.range = q.range > 0 ? draco_round(q.range, true) : 1.0f;
    q.bits = bits_for_extent(any ? double(q.range) : 0.0, max_error);
    return q;
}

Quantization shared_quantization(const std::vector<const TriMesh*>& meshes, const spec::Draco& opt,
                                 double voxel_size) {
    Quantization q = shared_quantization(meshes, voxel_size / 4.0);
    if (opt.position_bits != 0) q.bits = opt.position_bits;
    return q;
}

std::vector<uint8_t> encode_drc(const TriMesh& mesh, const spec::Draco& opt, double voxel_size) {
    check_shape(mesh);
    TriMesh m = mesh;
    const Quantization q = prepare_draco_grid({&m}, opt, voxel_size);
    return encode_drc(m, opt, q);
}

std::vector<uint8_t> encode_drc(const TriMesh& mesh, const spec::Draco& opt, const Quantization& q) {
    check_shape(mesh);
    const Grid grid = grid_of(q, mesh, /*flip_v=*/false);
    std::unique_ptr<draco::Mesh> dm = to_draco(mesh);
    draco::Encoder enc;
    enc.SetAttributeExplicitQuantization(draco::GeometryAttribute::POSITION, grid.position_bits, 3,
                                         grid.origin.data(), grid.range);
    enc.SetAttributeQuantization(draco::GeometryAttribute::NORMAL, opt.normal_bits);
    if (grid.has_uv && q.has_uv)
        enc.SetAttributeExplicitQuantization(draco::GeometryAttribute::TEX_COORD, opt.texcoord_bits, 2,
                                             grid.uv_origin.data(), grid.uv_range);
    else
        enc.SetAttributeQuantization(draco::GeometryAttribute::TEX_COORD, opt.texcoord_bits);
    set_speeds(enc, opt);
    draco::EncoderBuffer buf;
    const draco::Status st = enc.EncodeMeshToBuffer(*dm, &buf);
    if (!st.ok()) fail("draco encode: " + st.error_msg_string());
    return to_bytes(buf);
}

int glb_chunk_count(size_t triangles) {
    // A function of the mesh alone, never of the machine: the asset's bytes (and so its
    // ETag, the cache key) must be the same on every replica. Powers of two keep the
    // chunks balanced over 2, 4, 8 threads.
    int chunks = 1;
    while (chunks < kMaxChunks && triangles / size_t(2 * chunks) >= kMinChunkTriangles) chunks *= 2;
    return chunks;
}

std::vector<uint8_t> encode_glb(const TriMesh& mesh, const spec::Draco& opt, double voxel_size) {
    return encode_glb_chunks(mesh, opt, voxel_size, glb_chunk_count(mesh.triangle_count()));
}

std::vector<uint8_t> encode_glb(const TriMesh& mesh, const spec::Draco& opt, const Quantization& q) {
    return encode_glb_chunks(mesh, opt, q, glb_chunk_count(mesh.triangle_count()));
}

std::vector<uint8_t> encode_glb_chunks(const TriMesh& mesh, const spec::Draco& opt, const Quantization& q,
                                       int chunks) {
    check_shape(mesh);
    const size_t nv = mesh.vertex_count();
    for (uint32_t i : mesh.indices)
        if (i >= nv) throw std::invalid_argument("encode: index out of range");
    return encode_glb_on_grid(mesh, opt, grid_of(q, mesh, /*flip_v=*/true), chunks);
}

std::vector<uint8_t> encode_glb_chunks(const TriMesh& mesh, const spec::Draco& opt, double voxel_size,
                                       int chunks) {
    check_shape(mesh);
    TriMesh m = mesh;
    const Quantization q = prepare_draco_grid({&m}, opt, voxel_size);
    return encode_glb_chunks(m, opt, q, chunks);
}

namespace {

// The chunked .glb of a checked mesh on `grid`.
std::vector<uint8_t> encode_glb_on_grid(const TriMesh& mesh, const spec::Draco& opt, const Grid& grid,
                                        int chunks) {
    const size_t nt = mesh.triangle_count();
    // Chunks: triangle ids split by centroid (sums of the corners: same order as the mean).
    const int k = int(std::clamp<size_t>(size_t(std::max(chunks, 1)), 1, std::max<size_t>(nt, 1)));
    std::vector<uint32_t> order(nt);
    std::iota(order.begin(), order.end(), 0u);
    std::vector<std::pair<size_t, size_t>> ranges;
    if (k == 1) {
        ranges.push_back({0, nt});
    } else {
        split_chunks(triangle_centroids(mesh), order, 0, nt, k, ranges);
    }

    // Each chunk writes only its own slot, so the bytes do not depend on scheduling.
    std::vector<EncodedChunk> out(ranges.size());
    run_each(ranges.size(), [&](size_t i) {
        try {
            encode_chunk(mesh, order.data() + ranges[i].first, ranges[i].second - ranges[i].first, opt, grid,
                         out[i]);
        } catch (...) {
            out[i].error = std::current_exception();
        }
    });
    for (const EncodedChunk& c : out)
        if (c.error) std::rethrow_exception(c.error);
    return write_glb(out);
}

}  // namespace

TriMesh decode_drc(const std::vector<uint8_t>& bytes) {
    std::unique_ptr<draco::Mesh> dm = decode_draco_mesh(bytes.data(), bytes.size());
    TriMesh out;
    append_from_draco(*dm, dm->GetNamedAttribute(draco::GeometryAttribute::POSITION),
                      dm->GetNamedAttribute(draco::GeometryAttribute::NORMAL),
                      dm->GetNamedAttribute(draco::GeometryAttribute::TEX_COORD), false, out,
                      dm->GetNamedAttribute(draco::GeometryAttribute::COLOR),
                      dm->GetNamedAttribute(draco::GeometryAttribute::GENERIC));
    return out;
}

namespace {

// decode_glb of a .glb whose primitives are plain accessors (the meshopt .glb).
TriMesh decode_accessor_glb(const GlbParts& glb, const nlohmann::json& prims) {
    bool normals = true, texcoords = true, colors = true, wind = true, tangents = true;
    for (const nlohmann::json& prim : prims) {
        if (!prim.is_object()) fail("glb: primitive is not an object");
        if (optional_index(prim, "mode", 4, "primitive mode") != 4) fail("glb: primitive is not triangles");
        if (!glb_uses_accessors(prim)) fail("glb: Draco and plain primitives mixed in one mesh");
        const nlohmann::json& atts = member(prim, "attributes", "primitive");
        normals = normals && atts.contains("NORMAL");
        texcoords = texcoords && atts.contains("TEXCOORD_0");
        colors = colors && atts.contains("COLOR_0");
        wind = wind && atts.contains("_WIND");
        tangents = tangents && atts.contains("TANGENT");
    }
    TriMesh out;
    std::vector<std::array<size_t, 3>> parts;  // first vertex, vertex count, first triangle
    for (const nlohmann::json& prim : prims) {
        const size_t v0 = out.vertex_count(), t0 = out.triangle_count();
        append_accessor_primitive(glb, prim, normals, texcoords, colors, out, wind, tangents);
        parts.push_back({v0, out.vertex_count() - v0, t0});
    }
    // Several primitives are chunks of one surface (encode_glb_meshopt's 16-bit chunks): weld
    // the vertices their seams copy.
    if (parts.size() > 1) weld_parts(out, parts);
    return out;
}

}  // namespace

TriMesh decode_glb(const std::vector<uint8_t>& bytes) {
    const GlbParts glb = split_glb(bytes);
    const nlohmann::json& doc = glb.doc;
    const uint8_t* bin = glb.bin;
    const uint64_t bin_len = glb.bin_len;

    const nlohmann::json& meshes = member(doc, "meshes", "document");
    if (!meshes.is_array() || meshes.empty()) fail("glb: no meshes");
    const nlohmann::json& prims = member(element(meshes, 0, "mesh"), "primitives", "mesh 0");
    if (!prims.is_array() || prims.empty()) fail("glb: mesh 0 has no primitives");
    const nlohmann::json& views = member(doc, "bufferViews", "document");
    if (glb_uses_accessors(prims[0])) return decode_accessor_glb(glb, prims);

    // All primitives must be Draco-compressed triangles; they are concatenated, then welded.
    // Decoding stays on this thread: on the VMs, a second thread's 4 KiB page faults (its
    // malloc arena gets no huge pages) made a two-primitive decode slower, not faster.
    std::vector<std::unique_ptr<draco::Mesh>> decoded;
    std::vector<std::array<const draco::PointAttribute*, 6>> atts;
    bool all_normals = true, all_tex = true, all_col = true, all_wind = true, all_tan = true;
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
        const draco::PointAttribute* col = lookup("COLOR_0");
        const draco::PointAttribute* wind = lookup("_WIND");
        all_normals = all_normals && nrm != nullptr;
        all_tex = all_tex && tex != nullptr;
        all_col = all_col && col != nullptr;
        const draco::PointAttribute* tan = lookup("TANGENT");
        all_wind = all_wind && wind != nullptr;
        all_tan = all_tan && tan != nullptr;
        atts.push_back({pos, nrm, tex, col, wind, tan});
        decoded.push_back(std::move(dm));
    }

    TriMesh out;
    std::vector<std::array<size_t, 3>> parts;  // first vertex, vertex count, first triangle
    for (size_t i = 0; i < decoded.size(); ++i) {
        const size_t v0 = out.vertex_count(), t0 = out.triangle_count();
        append_from_draco(*decoded[i], atts[i][0], all_normals ? atts[i][1] : nullptr,
                          all_tex ? atts[i][2] : nullptr, /*flip_v=*/true, out, all_col ? atts[i][3] : nullptr,
                          all_wind ? atts[i][4] : nullptr, all_tan ? atts[i][5] : nullptr);
        parts.push_back({v0, out.vertex_count() - v0, t0});
    }
    // Several primitives are chunks of one surface (encode_glb_chunks): weld their seams.
    // A single primitive is returned as decoded, but for texture coordinates: along their
    // seams (mesh/texture_space.hpp) Draco's connectivity splits points of one vertex in
    // two fans, which are welded back likewise.
    if (parts.size() > 1 || (parts.size() == 1 && !out.texcoords.empty())) weld_parts(out, parts);
    return out;
}


GlbParts split_glb(const std::vector<uint8_t>& bytes) {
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

    GlbParts parts;
    parts.doc = nlohmann::json::parse(json_begin, json_end, nullptr, false);
    if (parts.doc.is_discarded() || !parts.doc.is_object()) fail("glb: JSON chunk is not a JSON object");
    parts.bin = bin;
    parts.bin_len = bin_len;
    return parts;

}

std::vector<uint8_t> glb_container(const nlohmann::json& doc, const std::vector<uint8_t>& bin) {
    std::string json = doc.dump();
    while (json.size() % 4) json.push_back(' ');
    const size_t bin_size = (bin.size() + 3) / 4 * 4;
    if (28 + uint64_t(json.size()) + bin_size > std::numeric_limits<uint32_t>::max()) fail("glb: output over 4 GiB");

    std::vector<uint8_t> out;
    out.reserve(28 + json.size() + bin_size);
    put_u32(out, kGlbMagic);
    put_u32(out, 2);
    put_u32(out, uint32_t(12 + 8 + json.size() + 8 + bin_size));
    put_u32(out, uint32_t(json.size()));
    put_u32(out, kChunkJson);
    out.insert(out.end(), json.begin(), json.end());
    put_u32(out, uint32_t(bin_size));
    put_u32(out, kChunkBin);
    out.insert(out.end(), bin.begin(), bin.end());
    out.resize(out.size() + (bin_size - bin.size()), 0);
    return out;
}

}  // namespace cambium::encode

// The meshopt .glb (EXT_meshopt_compression + KHR_mesh_quantization; see encode.hpp).
//
// Layout: one primitive per chunk of at most 65,535 vertices (the Draco path's spatial split
// of the triangles by centroid, into as few chunks as fit), so every index is 16-bit: the
// decoded buffers of a 1.3 M-triangle tree shrink from 29.2 to 21.6 MB, which the browser
// must allocate and page in on every load; the chunks' seams copy 1-2% of the vertices
// (decode_glb welds them back) and the chunks are encoded in parallel. In each chunk every
// attribute has its own buffer view, each compressed with
// libmeshoptimizer's vertex codec (format version 0, the only one 0.18 writes and the one
// every EXT_meshopt_compression decoder reads), the indices with its index codec (version 1,
// "TRIANGLES" mode). Before encoding, triangles are ordered for the vertex cache in strips
// (meshopt_optimizeVertexCacheStrip) and vertices for fetch (meshopt_optimizeVertexFetch):
// the codecs predict from the previous vertex and triangle, so that order is what makes them
// small. The strip order (the codec's and gzip's favourite: neighbouring triangles share an
// edge, consecutive vertices are neighbours) gives 17% fewer gzip'd bytes than the plain
// cache order on a 1.3 M-triangle tree, for a vertex cache a little less well used (ACMR;
// docs/performance.md, "meshopt GLBs in the browser").
//   POSITION    uint16 x3 (+2 bytes padding, stride 8) on the shared grid (the Draco path's
//               error rule: 2^bits - 1 steps, bits <= 16), dequantized by the
//               mesh node's translation (grid origin) and uniform scale (grid step); or float x3
//   NORMAL      int8 x3 normalized (stride 4), OCTAHEDRAL filter, 8 bits
//   TEXCOORD_0  float x2, EXPONENTIAL filter (one exponent per vertex, 12-bit mantissa): v is the arc
//               length from the root, not in [0, 1], so normalized integers do not fit
//   COLOR_0     uint8 x3 normalized (stride 4)
// The fallback buffer (buffer 1) has no data, as the extension allows when it is required.
#include <cstddef>  // before encode.hpp: core/trimesh.hpp uses size_t without including it

#include "encode/encode.hpp"
#include "encode/accessors.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <exception>
#include <numeric>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <string>

#include <meshoptimizer.h>

namespace cambium::encode {
namespace {

using nlohmann::json;

constexpr int kByte = 5120, kUnsignedByte = 5121, kUnsignedShort = 5123, kUnsignedInt = 5125, kFloat = 5126;
constexpr const char* kMeshopt = "EXT_meshopt_compression";
constexpr const char* kQuantization = "KHR_mesh_quantization";

[[noreturn]] void fail(const std::string& what) { throw std::runtime_error(what); }

// The codec versions are process-wide settings of the library: set once, before any encode.
void set_codec_versions() {
    static std::once_flag once;
    std::call_once(once, [] {
        meshopt_encodeVertexVersion(0);
        meshopt_encodeIndexVersion(1);
    });
}

}  // namespace

std::vector<uint8_t> meshopt_encode_attributes(const void* data, size_t count, size_t stride) {
    set_codec_versions();
    std::vector<uint8_t> out(meshopt_encodeVertexBufferBound(count, stride));
    const size_t n = meshopt_encodeVertexBuffer(out.data(), out.size(), static_cast<const uint8_t*>(data), count, stride);
    if (n == 0) fail("meshopt: encoder buffer too small");
    out.resize(n);
    return out;
}

namespace {

// The mesh with triangles in strip-like vertex-cache order and vertices in first-use order.
TriMesh reordered(const TriMesh& in) {
    const size_t nv = in.vertex_count();
    TriMesh m;
    m.indices.resize(in.indices.size());
    meshopt_optimizeVertexCacheStrip(m.indices.data(), in.indices.data(), in.indices.size(), nv);
    std::vector<uint32_t> remap(nv);
    const size_t used = meshopt_optimizeVertexFetchRemap(remap.data(), m.indices.data(), m.indices.size(), nv);
    meshopt_remapIndexBuffer(m.indices.data(), m.indices.data(), m.indices.size(), remap.data());
    auto move = [&](const auto& src, auto& dst, size_t comps) {
        if (src.empty()) return;
        dst.assign(used * comps, 0);
        for (size_t v = 0; v < nv; ++v)
            if (remap[v] != ~0u)
                for (size_t k = 0; k < comps; ++k) dst[comps * remap[v] + k] = src[comps * v + k];
    };
    move(in.positions, m.positions, 3);
    move(in.normals, m.normals, 3);
    move(in.texcoords, m.texcoords, 2);
    move(in.colors, m.colors, 3);
    move(in.wind, m.wind, 4);
    move(in.tangents, m.tangents, 4);
    return m;
}

// The triangles tris[0, n) of `in` with the vertices they use (numbered in first use).
TriMesh sub_mesh(const TriMesh& in, const uint32_t* tris, size_t n) {
    std::vector<uint32_t> id(in.vertex_count(), ~0u), used;
    TriMesh m;
    m.indices.reserve(3 * n);
    for (size_t i = 0; i < n; ++i)
        for (int k = 0; k < 3; ++k) {
            const uint32_t v = in.indices[3 * size_t(tris[i]) + k];
            if (id[v] == ~0u) {
                id[v] = uint32_t(used.size());
                used.push_back(v);
            }
            m.indices.push_back(id[v]);
        }
    auto take = [&](const auto& src, auto& dst, size_t comps) {
        if (src.empty()) return;
        dst.resize(used.size() * comps);
        for (size_t j = 0; j < used.size(); ++j)
            for (size_t k = 0; k < comps; ++k) dst[comps * j + k] = src[comps * size_t(used[j]) + k];
    };
    take(in.positions, m.positions, 3);
    take(in.normals, m.normals, 3);
    take(in.texcoords, m.texcoords, 2);
    take(in.colors, m.colors, 3);
    take(in.wind, m.wind, 4);
    take(in.tangents, m.tangents, 4);
    return m;
}

// Accumulates compressed buffer views: data in `bin` (buffer 0), sizes in the fallback (buffer 1).
struct Writer {
    std::vector<uint8_t> bin;
    json views = json::array(), accessors = json::array();
    uint64_t fallback = 0;

    // Compresses count elements of `stride` bytes; returns the view index.
    size_t view(const void* data, size_t count, size_t stride, bool indices, const char* filter, int target) {
        std::vector<uint8_t> out;
        size_t n = 0;
        if (indices) {
            out.resize(meshopt_encodeIndexBufferBound(count, count));
            n = meshopt_encodeIndexBuffer(out.data(), out.size(), static_cast<const unsigned int*>(data), count);
            if (n == 0) fail("meshopt: encoder buffer too small");
        } else {
            out = meshopt_encode_attributes(data, count, stride);
            n = out.size();
        }
        while (bin.size() % 4) bin.push_back(0);
        json ext = {{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", n}, {"byteStride", stride},
                    {"count", count}, {"mode", indices ? "TRIANGLES" : "ATTRIBUTES"}};
        if (filter) ext["filter"] = filter;
        bin.insert(bin.end(), out.begin(), out.begin() + long(n));
        const uint64_t len = uint64_t(count) * stride;
        json v = {{"buffer", 1}, {"byteOffset", fallback}, {"byteLength", len}, {"target", target},
                  {"extensions", {{kMeshopt, ext}}}};
        if (!indices) v["byteStride"] = stride;
        fallback += (len + 3) / 4 * 4;
        views.push_back(std::move(v));
        return views.size() - 1;
    }

    size_t accessor(json a) {
        accessors.push_back(std::move(a));
        return accessors.size() - 1;
    }
};

constexpr int kArrayBuffer = 34962, kElementArrayBuffer = 34963;
// A primitive's vertex limit: 16-bit indices. The first guess at a chunk count leaves room
// for the vertices the chunks' seams copy.
constexpr size_t kMaxChunkVertices = 65535, kChunkVerticesGuess = 60000;

json positions(Writer& w, const TriMesh& m, const Quantization& q) {
    const size_t nv = m.vertex_count();
    if (q.bits == 0) {
        const std::array<float, 3> lo = m.lo(), hi = m.hi();
        const size_t view = w.view(m.positions.data(), nv, 12, false, nullptr, kArrayBuffer);
        return w.accessor({{"bufferView", view}, {"componentType", kFloat}, {"count", nv}, {"type", "VEC3"},
                           {"min", {lo[0], lo[1], lo[2]}}, {"max", {hi[0], hi[1], hi[2]}}});
    }
    const std::vector<uint32_t> g = grid_coordinates(m, q);
    std::vector<uint16_t> p(4 * nv, 0);
    uint32_t lo[3] = {65535, 65535, 65535}, hi[3] = {0, 0, 0};
    for (size_t v = 0; v < nv; ++v)
        for (int k = 0; k < 3; ++k) {
            const uint32_t c = g[3 * v + k];
            p[4 * v + k] = uint16_t(c);
            lo[k] = std::min(lo[k], c);
            hi[k] = std::max(hi[k], c);
        }
    if (nv == 0) lo[0] = lo[1] = lo[2] = 0;
    const size_t view = w.view(p.data(), nv, 8, false, nullptr, kArrayBuffer);
    return w.accessor({{"bufferView", view}, {"componentType", kUnsignedShort}, {"count", nv}, {"type", "VEC3"},
                       {"min", {lo[0], lo[1], lo[2]}}, {"max", {hi[0], hi[1], hi[2]}}});
}

json normals(Writer& w, const TriMesh& m) {
    const size_t nv = m.vertex_count();
    std::vector<float> in(4 * nv, 0.0f);
    for (size_t v = 0; v < nv; ++v)
        for (int k = 0; k < 3; ++k) in[4 * v + k] = m.normals[3 * v + k];
    std::vector<int8_t> out(4 * nv, 0);
    meshopt_encodeFilterOct(out.data(), nv, 4, 8, in.data());
    const size_t view = w.view(out.data(), nv, 4, false, "OCTAHEDRAL", kArrayBuffer);
    return w.accessor({{"bufferView", view}, {"componentType", kByte}, {"normalized", true}, {"count", nv},
                       {"type", "VEC3"}});
}

// TANGENT (mesh/texture_space.hpp): the octahedral filter's 8-bit form, whose fourth
// component keeps the handedness (+-1).
json tangents(Writer& w, const TriMesh& m) {
    const size_t nv = m.vertex_count();
    std::vector<int8_t> out(4 * nv, 0);
    meshopt_encodeFilterOct(out.data(), nv, 4, 8, m.tangents.data());
    const size_t view = w.view(out.data(), nv, 4, false, "OCTAHEDRAL", kArrayBuffer);
    return w.accessor({{"bufferView", view}, {"componentType", kByte}, {"normalized", true}, {"count", nv},
                       {"type", "VEC4"}});
}

json texcoords(Writer& w, const TriMesh& m, int mantissa) {
    const size_t nv = m.vertex_count();
    std::vector<float> in(2 * nv);
    for (size_t v = 0; v < nv; ++v) {
        in[2 * v] = m.texcoords[2 * v];
        in[2 * v + 1] = 1.0f - m.texcoords[2 * v + 1];  // glTF's v points down the image
    }
    std::vector<uint32_t> out(2 * nv);
    // One exponent per vertex (stride 8): u and v get the same absolute step, that of the
    // larger (v, up to the tree's height), as Draco's uv grid gives one step over the uv box.
    meshopt_encodeFilterExp(out.data(), nv, 8, mantissa, in.data());
    const size_t view = w.view(out.data(), nv, 8, false, "EXPONENTIAL", kArrayBuffer);
    return w.accessor({{"bufferView", view}, {"componentType", kFloat}, {"count", nv}, {"type", "VEC2"}});
}

json colors(Writer& w, const TriMesh& m) {
    const size_t nv = m.vertex_count();
    std::vector<uint8_t> c(4 * nv, 0);
    for (size_t v = 0; v < nv; ++v)
        for (int k = 0; k < 3; ++k) c[4 * v + k] = m.colors[3 * v + k];
    const size_t view = w.view(c.data(), nv, 4, false, nullptr, kArrayBuffer);
    return w.accessor({{"bufferView", view}, {"componentType", kUnsignedByte}, {"normalized", true}, {"count", nv},
                       {"type", "VEC3"}});
}

// _WIND (mesh/wind.hpp): four normalized bytes (stride 4).
json wind(Writer& w, const TriMesh& m) {
    const size_t nv = m.vertex_count();
    const size_t view = w.view(m.wind.data(), nv, 4, false, nullptr, kArrayBuffer);
    return w.accessor({{"bufferView", view}, {"componentType", kUnsignedByte}, {"normalized", true}, {"count", nv},
                       {"type", "VEC4"}});
}

json indices(Writer& w, const TriMesh& m) {
    const size_t n = m.indices.size();
    const bool narrow = m.vertex_count() <= 65535;
    // The index codec reads 32-bit input whatever the stride it is decoded to.
    const size_t view = w.view(m.indices.data(), n, narrow ? 2 : 4, true, nullptr, kElementArrayBuffer);
    return w.accessor({{"bufferView", view}, {"componentType", narrow ? kUnsignedShort : kUnsignedInt}, {"count", n},
                       {"type", "SCALAR"}});
}

}  // namespace

Quantization prepare_meshopt_grid(const std::vector<TriMesh*>& meshes, double max_error, size_t* welded) {
    std::vector<const TriMesh*> all(meshes.begin(), meshes.end());
    Quantization q = shared_quantization(all, max_error);
    if (welded) *welded = 0;
    if (q.bits > 16) {
        q.bits = 0;  // 16 bits miss the error: float positions
        return q;
    }
    // The error's own grid (as Draco's), not 2^16 steps: coarser integers are smaller deltas.
    q = prepare_grid(meshes, q, /*refine=*/true, welded);
    for (const TriMesh* m : meshes)
        if (q.bits > 16 || (m && degenerate_on_grid(*m, q) > 0)) {
            q.bits = 0;  // past 16 bits, or a triangle welding cannot remove: floats keep it
            break;
        }
    return q;
}

std::vector<uint8_t> encode_glb_meshopt(const TriMesh& mesh, const Quantization& q, int texcoord_bits) {
    const size_t nv = mesh.vertex_count();
    if (mesh.positions.size() != 3 * nv || mesh.indices.size() % 3 != 0)
        throw std::invalid_argument("encode: positions / indices are not whole triples");
    if (nv > std::numeric_limits<uint32_t>::max() / 2) throw std::invalid_argument("encode: mesh too large");
    for (uint32_t i : mesh.indices)
        if (i >= nv) throw std::invalid_argument("encode: index out of range");
    if ((!mesh.normals.empty() && mesh.normals.size() != 3 * nv) ||
        (!mesh.texcoords.empty() && mesh.texcoords.size() != 2 * nv) || (!mesh.colors.empty() && mesh.colors.size() != 3 * nv) ||
        (!mesh.wind.empty() && mesh.wind.size() != 4 * nv) || (!mesh.tangents.empty() && mesh.tangents.size() != 4 * nv))
        throw std::invalid_argument("encode: attribute arrays do not match the vertex count");
    if (q.bits < 0 || q.bits > 16) throw std::invalid_argument("encode: a meshopt grid has at most 16 bits (0: floats)");
    if (q.bits > 0)
        for (size_t i = 0; i < mesh.positions.size(); ++i) {
            const float d = mesh.positions[i] - q.origin[i % 3];
            if (!(d >= 0 && d <= q.range)) throw std::invalid_argument("encode: position outside the quantization grid");
        }
    set_codec_versions();

    // Chunks of at most 65,535 vertices (16-bit indices), spatially compact; one primitive each.
    const size_t nt = mesh.triangle_count();
    std::vector<uint32_t> order(nt);
    std::iota(order.begin(), order.end(), 0u);
    std::vector<std::pair<size_t, size_t>> ranges;
    if (nv <= kMaxChunkVertices || nt < 2) {
        ranges.push_back({0, nt});
    } else {
        const std::vector<float> centroid = triangle_centroids(mesh);
        std::vector<uint32_t> stamp(nv, ~0u);
        uint32_t mark = 0;
        // A first guess with room for the seams' copies, raised until every chunk fits.
        for (size_t parts = (nv + kChunkVerticesGuess - 1) / kChunkVerticesGuess;; ++parts) {
            std::iota(order.begin(), order.end(), 0u);
            ranges.clear();
            split_chunks(centroid, order, 0, nt, int(std::min(parts, nt)), ranges);
            bool fit = true;
            for (size_t c = 0; c < ranges.size() && fit; ++c, ++mark) {
                size_t used = 0;
                for (size_t i = ranges[c].first; i < ranges[c].second; ++i)
                    for (int k = 0; k < 3; ++k) {
                        uint32_t& s = stamp[mesh.indices[3 * size_t(order[i]) + k]];
                        if (s != mark) s = mark, ++used;
                    }
                fit = used <= kMaxChunkVertices;
            }
            if (fit || parts >= nt) break;
        }
    }
    std::vector<Writer> parts(ranges.size());
    std::vector<json> prims(ranges.size());
    std::vector<std::exception_ptr> errors(ranges.size());
    bool has_normals = false;
    run_each(ranges.size(), [&](size_t c) {
        try {
            const TriMesh m = ranges.size() == 1 ? reordered(mesh)
                                                 : reordered(sub_mesh(mesh, order.data() + ranges[c].first,
                                                                      ranges[c].second - ranges[c].first));
            Writer& w = parts[c];
            json attributes = {{"POSITION", positions(w, m, q)}};
            if (!m.normals.empty()) attributes["NORMAL"] = normals(w, m);
            if (!m.texcoords.empty()) attributes["TEXCOORD_0"] = texcoords(w, m, texcoord_bits);
            if (!m.colors.empty()) attributes["COLOR_0"] = colors(w, m);
            if (!m.wind.empty()) attributes["_WIND"] = wind(w, m);
            if (!m.tangents.empty()) attributes["TANGENT"] = tangents(w, m);
            prims[c] = {{"attributes", attributes}, {"indices", indices(w, m)}, {"material", 0}, {"mode", 4}};
        } catch (...) {
            errors[c] = std::current_exception();
        }
    });
    for (const std::exception_ptr& e : errors)
        if (e) std::rethrow_exception(e);
    has_normals = !mesh.normals.empty();
    // The chunks' views and accessors one after another, their offsets and indices moved.
    Writer w;
    for (size_t c = 0; c < parts.size(); ++c) {
        while (w.bin.size() % 4) w.bin.push_back(0);
        const size_t bin_base = w.bin.size(), view_base = w.views.size(), accessor_base = w.accessors.size();
        for (json v : parts[c].views) {
            v["byteOffset"] = v["byteOffset"].get<uint64_t>() + w.fallback;
            json& ext = v["extensions"][kMeshopt];
            ext["byteOffset"] = ext["byteOffset"].get<uint64_t>() + bin_base;
            w.views.push_back(std::move(v));
        }
        for (json a : parts[c].accessors) {
            a["bufferView"] = a["bufferView"].get<size_t>() + view_base;
            w.accessors.push_back(std::move(a));
        }
        for (auto& [name, a] : prims[c]["attributes"].items()) a = a.get<size_t>() + accessor_base;
        prims[c]["indices"] = prims[c]["indices"].get<size_t>() + accessor_base;
        w.bin.insert(w.bin.end(), parts[c].bin.begin(), parts[c].bin.end());
        w.fallback += parts[c].fallback;
    }
    while (w.bin.size() % 4) w.bin.push_back(0);

    json mesh_node = json::object();
    if (q.bits > 0) {
        const double s = q.step();
        mesh_node["translation"] = {q.origin[0], q.origin[1], q.origin[2]};
        mesh_node["scale"] = {s, s, s};
    }
    std::vector<std::string> exts{kMeshopt};
    if (q.bits > 0 || has_normals) exts.push_back(kQuantization);
    const json doc = {
        {"asset", {{"version", "2.0"}, {"generator", "cambium"}}},
        {"extensionsUsed", exts},
        {"extensionsRequired", exts},
        {"scene", 0},
        {"scenes", {{{"nodes", {0}}}}},
        {"nodes", y_up_nodes(mesh_node)},
        {"meshes", {{{"primitives", prims}}}},
        {"materials",
         {{{"name", "bark"},
           {"pbrMetallicRoughness",
            {{"baseColorFactor", {0.45, 0.33, 0.22, 1.0}}, {"metallicFactor", 0.0}, {"roughnessFactor", 0.9}}}}}},
        {"accessors", w.accessors},
        {"bufferViews", w.views},
        {"buffers",
         {{{"byteLength", w.bin.size()}},
          {{"byteLength", w.fallback}, {"extensions", {{kMeshopt, {{"fallback", true}}}}}}}},
    };
    return glb_container(doc, w.bin);
}

}  // namespace cambium::encode

// ---- Decoding glTF accessors (meshopt-compressed or plain buffer views).
namespace cambium::encode {
namespace {

uint64_t index_at(const json& obj, const char* key, const char* what) {
    auto it = obj.find(key);
    if (!obj.is_object() || it == obj.end()) fail(std::string("glb: ") + what + " has no \"" + key + "\"");
    if (it->is_number_unsigned()) return it->get<uint64_t>();
    if (it->is_number_integer() && it->get<int64_t>() >= 0) return uint64_t(it->get<int64_t>());
    fail(std::string("glb: ") + what + "." + key + " is not a non-negative integer");
}

uint64_t index_or(const json& obj, const char* key, uint64_t fallback, const char* what) {
    return obj.is_object() && obj.contains(key) ? index_at(obj, key, what) : fallback;
}

const json& item(const json& doc, const char* list, uint64_t i) {
    auto it = doc.find(list);
    if (it == doc.end() || !it->is_array() || i >= it->size()) fail(std::string("glb: ") + list + " index out of range");
    return (*it)[size_t(i)];
}

// The bytes of buffer view `vi`: decompressed when it carries EXT_meshopt_compression, else
// a copy of its range of the BIN chunk.
std::vector<uint8_t> view_bytes(const json& doc, const GlbParts& glb, uint64_t vi) {
    const json& view = item(doc, "bufferViews", vi);
    const uint64_t len = index_at(view, "byteLength", "bufferView");
    auto ranged = [&](uint64_t off, uint64_t n) {
        if (glb.bin == nullptr || off > glb.bin_len || n > glb.bin_len - off) fail("glb: bufferView outside the BIN chunk");
        return glb.bin + off;
    };
    const json* ext = nullptr;
    if (auto e = view.find("extensions"); e != view.end() && e->is_object())
        if (auto m = e->find(kMeshopt); m != e->end()) ext = &*m;
    if (ext == nullptr) {
        if (index_or(view, "buffer", 0, "bufferView") != 0) fail("glb: data outside the GLB BIN buffer");
        const uint8_t* p = ranged(index_or(view, "byteOffset", 0, "bufferView"), len);
        return std::vector<uint8_t>(p, p + len);
    }
    if (index_at(*ext, "buffer", kMeshopt) != 0) fail("glb: meshopt data outside the GLB BIN buffer");
    const uint64_t n = index_at(*ext, "byteLength", kMeshopt), stride = index_at(*ext, "byteStride", kMeshopt),
                   count = index_at(*ext, "count", kMeshopt);
    const uint8_t* src = ranged(index_or(*ext, "byteOffset", 0, kMeshopt), n);
    if (stride == 0 || stride > 256 || count > (uint64_t(1) << 32) || count * stride > len)
        fail("glb: meshopt count x byteStride does not fit the bufferView");
    const std::string mode = ext->value("mode", std::string());
    const std::string filter = ext->value("filter", std::string("NONE"));
    std::vector<uint8_t> out(size_t(count * stride));
    int rc = -1;
    if (mode == "ATTRIBUTES") {
        if (stride % 4) fail("glb: meshopt ATTRIBUTES byteStride is not a multiple of 4");
        rc = meshopt_decodeVertexBuffer(out.data(), size_t(count), size_t(stride), src, size_t(n));
    } else if (mode == "TRIANGLES") {
        if ((stride != 2 && stride != 4) || count % 3) fail("glb: meshopt TRIANGLES needs stride 2 or 4 and whole triangles");
        rc = meshopt_decodeIndexBuffer(out.data(), size_t(count), size_t(stride), src, size_t(n));
    } else {
        fail("glb: unsupported meshopt mode \"" + mode + "\"");
    }
    if (rc != 0) fail("glb: meshopt decoding failed (" + std::to_string(rc) + ")");
    if (filter == "OCTAHEDRAL") {
        if (stride != 4 && stride != 8) fail("glb: OCTAHEDRAL filter needs stride 4 or 8");
        meshopt_decodeFilterOct(out.data(), size_t(count), size_t(stride));
    } else if (filter == "EXPONENTIAL") {
        meshopt_decodeFilterExp(out.data(), size_t(count), size_t(stride));
    } else if (filter == "QUATERNION") {
        if (stride != 8) fail("glb: QUATERNION filter needs stride 8");
        meshopt_decodeFilterQuat(out.data(), size_t(count), size_t(stride));
    } else if (filter != "NONE") {
        fail("glb: unsupported meshopt filter \"" + filter + "\"");
    }
    out.resize(size_t(len), 0);
    return out;
}

double component(const uint8_t* p, int type, bool normalized) {
    switch (type) {
        case kByte: { int8_t v; std::memcpy(&v, p, 1); return normalized ? std::max(v / 127.0, -1.0) : v; }
        case kUnsignedByte: return normalized ? p[0] / 255.0 : p[0];
        case 5122: { int16_t v; std::memcpy(&v, p, 2); return normalized ? std::max(v / 32767.0, -1.0) : v; }
        case kUnsignedShort: { uint16_t v; std::memcpy(&v, p, 2); return normalized ? v / 65535.0 : v; }
        case kUnsignedInt: { uint32_t v; std::memcpy(&v, p, 4); return v; }
        case kFloat: { float v; std::memcpy(&v, p, 4); return v; }
    }
    fail("glb: unsupported componentType " + std::to_string(type));
}

size_t component_size(int type) {
    return type == kByte || type == kUnsignedByte ? 1 : type == 5122 || type == kUnsignedShort ? 2 : 4;
}

}  // namespace

std::vector<double> read_accessor(const json& doc, const GlbParts& glb, uint64_t ai, size_t comps, size_t* count_out) {
    const json& acc = item(doc, "accessors", ai);
    if (acc.contains("sparse")) fail("glb: sparse accessors are not supported");
    const uint64_t count = index_at(acc, "count", "accessor");
    const int type = int(index_at(acc, "componentType", "accessor"));
    const bool normalized = acc.value("normalized", false);
    const std::vector<uint8_t> bytes = view_bytes(doc, glb, index_at(acc, "bufferView", "accessor"));
    const json& view = item(doc, "bufferViews", index_at(acc, "bufferView", "accessor"));
    const size_t cs = component_size(type);
    const uint64_t stride = index_or(view, "byteStride", comps * cs, "bufferView");
    const uint64_t off = index_or(acc, "byteOffset", 0, "accessor");
    if (count > 0 && (off + (count - 1) * stride + comps * cs > bytes.size()))
        fail("glb: accessor overruns its bufferView");
    std::vector<double> out(size_t(count) * comps);
    for (uint64_t e = 0; e < count; ++e)
        for (size_t k = 0; k < comps; ++k)
            out[size_t(e) * comps + k] = component(bytes.data() + off + e * stride + k * cs, type, normalized);
    if (count_out) *count_out = size_t(count);
    return out;
}

namespace {

// The translation and uniform scale of the node that holds mesh 0 (KHR_mesh_quantization's
// dequantization); the root's rotation (z-up to y-up) is not applied.
void mesh_node_transform(const json& doc, std::array<double, 3>& t, double& s) {
    t = {0, 0, 0};
    s = 1;
    auto nodes = doc.find("nodes");
    if (nodes == doc.end() || !nodes->is_array()) return;
    for (const json& n : *nodes) {
        if (!n.is_object() || !n.contains("mesh") || index_at(n, "mesh", "node") != 0) continue;
        if (auto it = n.find("translation"); it != n.end() && it->is_array() && it->size() == 3)
            for (int k = 0; k < 3; ++k) t[k] = (*it)[k].get<double>();
        if (auto it = n.find("scale"); it != n.end() && it->is_array() && it->size() == 3) {
            s = (*it)[0].get<double>();
            if ((*it)[1].get<double>() != s || (*it)[2].get<double>() != s) fail("glb: mesh node scale is not uniform");
        }
        return;
    }
}

}  // namespace

bool glb_uses_accessors(const nlohmann::json& prim) {
    auto e = prim.find("extensions");
    return e == prim.end() || !e->is_object() || !e->contains("KHR_draco_mesh_compression");
}

void append_accessor_primitive(const GlbParts& glb, const nlohmann::json& prim, bool normals, bool texcoords,
                               bool colors, TriMesh& out, bool wind, bool tangents) {
    const json& doc = glb.doc;
    const json& atts = prim.at("attributes");
    size_t nv = 0;
    const std::vector<double> p = read_accessor(doc, glb, index_at(atts, "POSITION", "attributes"), 3, &nv);
    std::array<double, 3> t;
    double s;
    mesh_node_transform(doc, t, s);
    const size_t base = out.vertex_count();
    if (base + nv > std::numeric_limits<uint32_t>::max()) fail("decode: too many vertices");
    for (size_t i = 0; i < p.size(); ++i) {
        // As a GPU applies the node: float multiply-add.
        const float x = float(t[i % 3]) + float(s) * float(p[i]);
        if (!std::isfinite(x)) fail("decode: non-finite position");
        out.positions.push_back(x);
    }
    auto attribute = [&](const char* name, size_t comps, auto&& put) {
        const uint64_t ai = index_at(atts, name, "attributes");
        size_t n = 0;
        const std::vector<double> v = read_accessor(doc, glb, ai, comps, &n);
        if (n != nv) fail(std::string("glb: ") + name + " count differs from POSITION's");
        for (size_t e = 0; e < n; ++e) put(&v[e * comps]);
    };
    if (normals)
        attribute("NORMAL", 3, [&](const double* n) {
            const double l = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
            for (int k = 0; k < 3; ++k) out.normals.push_back(float(l > 0 ? n[k] / l : n[k]));
        });
    if (texcoords)
        attribute("TEXCOORD_0", 2, [&](const double* uv) {
            out.texcoords.push_back(float(uv[0]));
            out.texcoords.push_back(1.0f - float(uv[1]));
        });
    if (colors)
        attribute("COLOR_0", 3, [&](const double* c) {
            for (int k = 0; k < 3; ++k) out.colors.push_back(uint8_t(std::lround(std::clamp(c[k], 0.0, 1.0) * 255.0)));
        });
    if (wind)
        attribute("_WIND", 4, [&](const double* c) {
            for (int k = 0; k < 4; ++k) out.wind.push_back(uint8_t(std::lround(std::clamp(c[k], 0.0, 1.0) * 255.0)));
        });
    if (tangents)
        attribute("TANGENT", 4, [&](const double* c) {
            const double l = std::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
            for (int k = 0; k < 3; ++k) out.tangents.push_back(float(l > 0 ? c[k] / l : c[k]));
            out.tangents.push_back(c[3] < 0 ? -1.0f : 1.0f);
        });
    if (!prim.contains("indices")) fail("glb: primitive has no indices");
    size_t ni = 0;
    const std::vector<double> idx = read_accessor(doc, glb, index_at(prim, "indices", "primitive"), 1, &ni);
    if (ni % 3) fail("glb: index count is not whole triangles");
    for (double i : idx) {
        if (!(i >= 0 && i < double(nv))) fail("decode: face index out of range");
        out.indices.push_back(uint32_t(base + size_t(i)));
    }
}

}  // namespace cambium::encode

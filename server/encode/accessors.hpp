// Internal to the encode library: decode_glb's path for primitives stored as glTF accessors
// (the meshopt .glb, or plain buffer views), the accessor reader behind it (also
// decode_instances'), the vertex codec the instanced meshes' views use, and the chunking both
// .glb writers share (split_chunks, run_each).
#pragma once
#include <algorithm>
#include <cstdint>
#include <system_error>
#include <thread>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "encode/encode.hpp"

namespace cambium::encode {

// True when the primitive has no KHR_draco_mesh_compression extension.
bool glb_uses_accessors(const nlohmann::json& prim);

// Appends a triangle primitive read from its accessors (EXT_meshopt_compression views are
// decompressed and unfiltered) to `out`: positions through the mesh node's translation and
// uniform scale (KHR_mesh_quantization), normals renormalised, texcoords in TriMesh's
// convention (v flipped back), colours and _WIND as 8-bit. The booleans choose which
// attributes to read (each must be present then). Untrusted input: throws
// std::runtime_error when malformed.
void append_accessor_primitive(const GlbParts& glb, const nlohmann::json& prim, bool normals, bool texcoords,
                               bool colors, TriMesh& out, bool wind = false, bool tangents = false);

// Accessor `ai` as `comps` doubles per element (its count in *count_out), through its
// buffer view (EXT_meshopt_compression views decompressed and unfiltered; normalized
// integers mapped to [-1, 1] or [0, 1]). Untrusted input: throws std::runtime_error.
std::vector<double> read_accessor(const nlohmann::json& doc, const GlbParts& glb, uint64_t ai, size_t comps,
                                  size_t* count_out);

// `count` elements of `stride` bytes (a multiple of 4, at most 256) compressed with
// libmeshoptimizer's vertex codec, format version 0 (EXT_meshopt_compression "ATTRIBUTES").
std::vector<uint8_t> meshopt_encode_attributes(const void* data, size_t count, size_t stride);

// Splits order[begin, end) (ascending triangle ids) into `parts` consecutive ranges of
// nearly equal size by the triangles' centroids (triangle_centroids), cutting along the
// longest axis at the matching quantile, recursively; each range stays in ascending id order.
// Deterministic: depends only on the mesh. Needs end - begin >= parts.
void split_chunks(const std::vector<float>& centroid, std::vector<uint32_t>& order, size_t begin, size_t end,
                  int parts, std::vector<std::pair<size_t, size_t>>& out);

// Per triangle, the sum of its three corners (same order as the centroid), 3 floats each.
std::vector<float> triangle_centroids(const TriMesh& mesh);

// Calls fn(i) for every i in [0, n) on min(n, hardware threads) threads, this one included
// (thread t takes i = t, t + threads, ...). fn must not throw.
template <typename Fn>
void run_each(size_t n, Fn fn) {
    if (n == 0) return;
    const size_t threads = std::min<size_t>(n, std::max(1u, std::thread::hardware_concurrency()));
    auto stride = [&](size_t first, size_t step) {
        for (size_t i = first; i < n; i += step) fn(i);
    };
    std::vector<std::thread> pool;
    size_t started = 1;
    for (; started < threads; ++started) {
        try {
            pool.emplace_back(stride, started, threads);
        } catch (const std::system_error&) {
            break;  // cannot start more: this thread takes the remaining strides
        }
    }
    stride(0, threads);
    for (size_t t = started; t < threads; ++t) stride(t, threads);
    for (std::thread& t : pool) t.join();
}

}  // namespace cambium::encode

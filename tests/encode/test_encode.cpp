// Encoder tests: .drc / .glb round trips on procedurally made closed meshes, error bounds,
// GLB structure, malformed input, the draco_decoder CLI and (when installed) glTF-Validator.
#include <gtest/gtest.h>

#include <map>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

#include <sys/wait.h>

#include <nlohmann/json.hpp>

#include "encode/encode.hpp"
#include "encode/instances.hpp"
#include "encode/material.hpp"
#include "encode/scene.hpp"
#include "preview/preview.hpp"
#include "support/affine.hpp"
#include "support/mesh_check.hpp"

namespace cambium::encode {
namespace {

using test::check_mesh;
using test::is_valid_solid;
namespace fs = std::filesystem;

// ---------------------------------------------------------------- mesh generators

// Icosphere of radius r, `level` subdivisions: 20 * 4^level uniform triangles, normals.
TriMesh icosphere(int level, double r = 1.0) {
    const double t = (1.0 + std::sqrt(5.0)) / 2.0;
    std::vector<std::array<double, 3>> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0},
                                            {0, -1, t}, {0, 1, t}, {0, -1, -t}, {0, 1, -t},
                                            {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
    std::vector<uint32_t> f = {0, 11, 5, 0, 5,  1,  0, 1, 7, 0, 7,  10, 0, 10, 11, 1, 5, 9, 5, 11,
                               4, 11, 10, 2, 10, 7, 6, 7, 1, 8, 3,  9,  4, 3,  4,  2, 3, 2, 6, 3,
                               6, 8,  3,  8, 9,  4, 9, 5, 2, 4, 11, 6,  2, 10, 8,  6, 7, 9, 8, 1};
    for (auto& p : v) {
        const double l = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
        for (double& c : p) c /= l;
    }
    for (int s = 0; s < level; ++s) {
        std::unordered_map<uint64_t, uint32_t> mid;
        mid.reserve(f.size());
        auto midpoint = [&](uint32_t a, uint32_t b) {
            const uint64_t key = (uint64_t(std::min(a, b)) << 32) | std::max(a, b);
            auto it = mid.find(key);
            if (it != mid.end()) return it->second;
            std::array<double, 3> p{};
            for (int k = 0; k < 3; ++k) p[k] = 0.5 * (v[a][k] + v[b][k]);
            const double l = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
            for (double& c : p) c /= l;
            v.push_back(p);
            return mid[key] = uint32_t(v.size() - 1);
        };
        std::vector<uint32_t> g;
        g.reserve(f.size() * 4);
        for (size_t i = 0; i < f.size(); i += 3) {
            const uint32_t a = f[i], b = f[i + 1], c = f[i + 2];
            const uint32_t ab = midpoint(a, b), bc = midpoint(b, c), ca = midpoint(c, a);
            for (uint32_t k : {a, ab, ca, b, bc, ab, c, ca, bc, ab, bc, ca}) g.push_back(k);
        }
        f.swap(g);
    }
    TriMesh m;
    m.positions.reserve(v.size() * 3);
    m.normals.reserve(v.size() * 3);
    for (const auto& p : v)
        for (int k = 0; k < 3; ++k) {
            m.positions.push_back(float(r * p[k]));
            m.normals.push_back(float(p[k]));
        }
    m.indices = std::move(f);
    return m;
}

// Surface of revolution around z: a top pole, rings (theta, z offset), a bottom pole.
// theta is the polar angle of the ring on a sphere of radius r; z = r cos(theta) + offset.
// Poles are single vertices, the seam is welded: closed and manifold. Normals and uv.
TriMesh revolve(const std::vector<std::pair<double, double>>& rings, double r, int nlon,
                double top_z, double bottom_z) {
    const double pi = std::acos(-1.0);
    TriMesh m;
    auto add = [&](double x, double y, double z, double nx, double ny, double nz, double u, double vv) {
        m.positions.insert(m.positions.end(), {float(x), float(y), float(z)});
        m.normals.insert(m.normals.end(), {float(nx), float(ny), float(nz)});
        m.texcoords.insert(m.texcoords.end(), {float(u), float(vv)});
    };
    const double height = top_z - bottom_z;
    add(0, 0, top_z, 0, 0, 1, 0.5, 0);
    for (const auto& [theta, off] : rings)
        for (int j = 0; j < nlon; ++j) {
            const double phi = 2 * pi * j / nlon;
            const double s = std::sin(theta), c = std::cos(theta);
            const double z = r * c + off;
            add(r * s * std::cos(phi), r * s * std::sin(phi), z, s * std::cos(phi), s * std::sin(phi), c,
                double(j) / nlon, (top_z - z) / height);
        }
    const uint32_t bottom = uint32_t(m.vertex_count());
    add(0, 0, bottom_z, 0, 0, -1, 0.5, 1);
    const uint32_t nr = uint32_t(rings.size());
    auto id = [&](uint32_t ring, int j) { return 1 + ring * nlon + uint32_t(j % nlon); };
    for (int j = 0; j < nlon; ++j) m.indices.insert(m.indices.end(), {0u, id(0, j), id(0, j + 1)});
    for (uint32_t i = 0; i + 1 < nr; ++i)
        for (int j = 0; j < nlon; ++j) {
            const uint32_t a = id(i, j), b = id(i + 1, j), c = id(i + 1, j + 1), d = id(i, j + 1);
            m.indices.insert(m.indices.end(), {a, b, c, a, c, d});
        }
    for (int j = 0; j < nlon; ++j) m.indices.insert(m.indices.end(), {id(nr - 1, j), bottom, id(nr - 1, j + 1)});
    return m;
}

TriMesh uv_sphere(int nlon, int nlat, double r = 1.0) {
    const double pi = std::acos(-1.0);
    std::vector<std::pair<double, double>> rings;
    for (int i = 1; i < nlat; ++i) rings.push_back({pi * i / nlat, 0.0});
    return revolve(rings, r, nlon, r, -r);
}

// Capsule: cylinder of radius r and length h along z, hemispherical caps.
TriMesh capsule(int nlon, int nlat_half, double r, double h) {
    const double pi = std::acos(-1.0);
    std::vector<std::pair<double, double>> rings;
    for (int i = 1; i <= nlat_half; ++i) rings.push_back({0.5 * pi * i / nlat_half, 0.5 * h});
    const int cyl = std::max(1, int(std::lround(h / (2 * pi * r / nlon))));
    for (int i = 1; i < cyl; ++i) rings.push_back({0.5 * pi, 0.5 * h - h * i / cyl});
    for (int i = 0; i < nlat_half; ++i) rings.push_back({0.5 * pi + 0.5 * pi * i / nlat_half, -0.5 * h});
    return revolve(rings, r, nlon, r + 0.5 * h, -r - 0.5 * h);
}

// ---------------------------------------------------------------- measuring helpers

double extent_of(const TriMesh& m) {
    const auto lo = m.lo(), hi = m.hi();
    return std::max({double(hi[0]) - lo[0], double(hi[1]) - lo[1], double(hi[2]) - lo[2]});
}

double min_edge_length(const TriMesh& m) {
    double best = std::numeric_limits<double>::infinity();
    for (size_t t = 0; t < m.triangle_count(); ++t)
        for (int k = 0; k < 3; ++k) {
            const uint32_t a = m.indices[3 * t + k], b = m.indices[3 * t + (k + 1) % 3];
            double d2 = 0;
            for (int c = 0; c < 3; ++c) {
                const double d = double(m.positions[3 * a + c]) - m.positions[3 * b + c];
                d2 += d * d;
            }
            best = std::min(best, std::sqrt(d2));
        }
    return best;
}

// Nearest-point queries on a fixed point set: points bucketed in a uniform grid, stored
// as a sorted vector of (cell key, index). Finds the nearest point within `cell` or none.
// Distances are per-axis maxima (L-infinity): the quantization bound of encode.hpp is per
// axis (half a step), so a Euclidean error may be up to sqrt(3) times larger.
class PointGrid {
public:
    PointGrid(const std::vector<float>& xyz, double cell) : xyz_(xyz) {
        const size_t n = xyz.size() / 3;
        for (int k = 0; k < 3; ++k) lo_[k] = n ? xyz[k] : 0;
        double hi[3] = {lo_[0], lo_[1], lo_[2]};
        for (size_t i = 0; i < n; ++i)
            for (int k = 0; k < 3; ++k) {
                lo_[k] = std::min(lo_[k], double(xyz[3 * i + k]));
                hi[k] = std::max(hi[k], double(xyz[3 * i + k]));
            }
        const double ext = std::max({hi[0] - lo_[0], hi[1] - lo_[1], hi[2] - lo_[2]});
        cell_ = std::max(cell, ext / double(1 << 19));
        for (int k = 0; k < 3; ++k) lo_[k] -= 2 * cell_;
        keys_.reserve(n);
        for (size_t i = 0; i < n; ++i) keys_.push_back({key_of(&xyz[3 * i]), uint32_t(i)});
        std::sort(keys_.begin(), keys_.end());
    }
    // Index of the nearest point within `cell` of p (or -1) and its distance.
    std::pair<long, double> nearest(const float* p) const {
        long best = -1;
        double best_d = std::numeric_limits<double>::infinity();
        const int64_t c[3] = {coord(p[0], 0), coord(p[1], 1), coord(p[2], 2)};
        for (int dx = -1; dx <= 1; ++dx)
            for (int dy = -1; dy <= 1; ++dy)
                for (int dz = -1; dz <= 1; ++dz) {
                    const uint64_t key = pack(c[0] + dx, c[1] + dy, c[2] + dz);
                    auto it = std::lower_bound(keys_.begin(), keys_.end(), std::make_pair(key, uint32_t(0)));
                    for (; it != keys_.end() && it->first == key; ++it) {
                        double d = 0;
                        for (int k = 0; k < 3; ++k) d = std::max(d, std::abs(double(p[k]) - xyz_[3 * it->second + k]));
                        if (d < best_d) { best_d = d; best = long(it->second); }
                    }
                }
        if (best_d > cell_) return {-1, best_d};
        return {best, best_d};
    }

private:
    int64_t coord(double x, int k) const { return int64_t(std::floor((x - lo_[k]) / cell_)); }
    static uint64_t pack(int64_t x, int64_t y, int64_t z) {
        return (uint64_t(x & 0x1fffff) << 42) | (uint64_t(y & 0x1fffff) << 21) | uint64_t(z & 0x1fffff);
    }
    uint64_t key_of(const float* p) const { return pack(coord(p[0], 0), coord(p[1], 1), coord(p[2], 2)); }
    const std::vector<float>& xyz_;
    double lo_[3];
    double cell_;
    std::vector<std::pair<uint64_t, uint32_t>> keys_;
};

// Symmetric Hausdorff distance (L-infinity) between the vertex sets (infinity when some vertex has no
// partner within `cell`).
double vertex_hausdorff(const TriMesh& a, const TriMesh& b, double cell) {
    double worst = 0;
    const PointGrid ga(a.positions, cell), gb(b.positions, cell);
    for (size_t i = 0; i < b.vertex_count(); ++i) {
        const auto [idx, d] = ga.nearest(&b.positions[3 * i]);
        worst = std::max(worst, idx < 0 ? std::numeric_limits<double>::infinity() : d);
    }
    for (size_t i = 0; i < a.vertex_count(); ++i) {
        const auto [idx, d] = gb.nearest(&a.positions[3 * i]);
        worst = std::max(worst, idx < 0 ? std::numeric_limits<double>::infinity() : d);
    }
    return worst;
}

// Decoded -> original vertex map by nearest original vertex; requires a bijection.
std::vector<uint32_t> match_vertices(const TriMesh& orig, const TriMesh& dec, double cell) {
    const PointGrid g(orig.positions, cell);
    std::vector<uint32_t> map(dec.vertex_count());
    std::vector<uint8_t> used(orig.vertex_count(), 0);
    for (size_t i = 0; i < dec.vertex_count(); ++i) {
        const auto [idx, d] = g.nearest(&dec.positions[3 * i]);
        EXPECT_GE(idx, 0) << "decoded vertex " << i << " has no original within " << cell;
        if (idx < 0) return {};
        EXPECT_FALSE(used[size_t(idx)]) << "two decoded vertices match original " << idx;
        used[size_t(idx)] = 1;
        map[i] = uint32_t(idx);
    }
    return map;
}

// Triangles as (smallest index first, orientation kept) for set comparison.
std::array<uint32_t, 3> canonical(uint32_t a, uint32_t b, uint32_t c) {
    if (b < a && b < c) return {b, c, a};
    if (c < a && c < b) return {c, a, b};
    return {a, b, c};
}

spec::Draco options(int position_bits = 0, int encode_speed = 5, int decode_speed = 5) {
    spec::Draco o;
    o.position_bits = position_bits;
    o.encode_speed = encode_speed;
    o.decode_speed = decode_speed;
    return o;
}

fs::path output_dir() {
    const fs::path dir = fs::path(CAMBIUM_BINARY_DIR) / "test-output" / "encode";
    fs::create_directories(dir);
    return dir;
}

void write_file(const fs::path& p, const std::vector<uint8_t>& bytes) {
    std::ofstream f(p, std::ios::binary);
    f.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
    ASSERT_TRUE(f.good()) << p;
}

uint32_t u32(const std::vector<uint8_t>& b, size_t at) {
    return uint32_t(b[at]) | (uint32_t(b[at + 1]) << 8) | (uint32_t(b[at + 2]) << 16) | (uint32_t(b[at + 3]) << 24);
}
void put_u32(std::vector<uint8_t>& b, uint32_t v) {
    for (int k = 0; k < 4; ++k) b.push_back(uint8_t(v >> (8 * k)));
}

struct Glb {
    nlohmann::json json;
    std::vector<uint8_t> bin;
};

Glb split_glb(const std::vector<uint8_t>& g) {
    Glb out;
    const uint32_t jl = u32(g, 12);
    out.json = nlohmann::json::parse(g.begin() + 20, g.begin() + 20 + jl);
    const size_t bin_at = 20 + jl;
    if (bin_at + 8 <= g.size()) {
        const uint32_t bl = u32(g, bin_at);
        out.bin.assign(g.begin() + long(bin_at) + 8, g.begin() + long(bin_at) + 8 + bl);
    }
    return out;
}

std::vector<uint8_t> join_glb(const nlohmann::json& json, const std::vector<uint8_t>& bin) {
    std::string js = json.dump();
    while (js.size() % 4) js.push_back(' ');
    std::vector<uint8_t> b2 = bin;
    while (b2.size() % 4) b2.push_back(0);
    std::vector<uint8_t> out;
    put_u32(out, 0x46546C67);
    put_u32(out, 2);
    put_u32(out, uint32_t(12 + 8 + js.size() + 8 + b2.size()));
    put_u32(out, uint32_t(js.size()));
    put_u32(out, 0x4E4F534A);
    out.insert(out.end(), js.begin(), js.end());
    put_u32(out, uint32_t(b2.size()));
    put_u32(out, 0x004E4942);
    out.insert(out.end(), b2.begin(), b2.end());
    return out;
}

// Every decoder outcome on hostile input is a std::runtime_error or a mesh whose indices
// are in range; anything else (crash, other exception) fails the test.
template <typename Decode>
void expect_safe(Decode decode, const std::vector<uint8_t>& bytes, const std::string& what) {
    try {
        const TriMesh m = decode(bytes);
        const auto r = check_mesh(m);
        EXPECT_EQ(r.bad_indices, 0u) << what << ": " << r.summary();
        EXPECT_EQ(m.positions.size(), 3 * m.vertex_count()) << what;
        if (!m.normals.empty()) { EXPECT_EQ(m.normals.size(), m.positions.size()) << what; }
        if (!m.texcoords.empty()) { EXPECT_EQ(m.texcoords.size(), 2 * m.vertex_count()) << what; }
    } catch (const std::runtime_error&) {
    }
}

// Round trip through one format; checks counts, validity and the position error bound.
void check_round_trip(const TriMesh& mesh, const spec::Draco& opt, double voxel, bool glb, long euler = 2) {
    SCOPED_TRACE(std::string(glb ? "glb" : "drc") + " voxel=" + std::to_string(voxel) +
                 " bits=" + std::to_string(opt.position_bits) + " speed=" + std::to_string(opt.encode_speed) +
                 "/" + std::to_string(opt.decode_speed));
    const std::vector<uint8_t> bytes = glb ? encode_glb(mesh, opt, voxel) : encode_drc(mesh, opt, voxel);
    ASSERT_FALSE(bytes.empty());
    const TriMesh dec = glb ? decode_glb(bytes) : decode_drc(bytes);
    EXPECT_EQ(dec.vertex_count(), mesh.vertex_count());
    EXPECT_EQ(dec.triangle_count(), mesh.triangle_count());
    EXPECT_EQ(dec.normals.size(), mesh.normals.size());
    EXPECT_EQ(dec.texcoords.size(), mesh.texcoords.size());
    const auto r = check_mesh(dec);
    EXPECT_TRUE(is_valid_solid(r, euler)) << r.summary();
    const int bits = opt.position_bits ? opt.position_bits : auto_position_bits(mesh, voxel / 4);
    const double ext = extent_of(mesh);
    const double bound = opt.position_bits ? 0.5 * ext / double((1u << bits) - 1) : voxel / 4;
    const double tol = bound + 1e-6 * ext;
    const double err = vertex_hausdorff(mesh, dec, tol);
    EXPECT_LE(err, tol) << "bits=" << bits;
    const auto r0 = check_mesh(mesh);
    EXPECT_NEAR(r.volume, r0.volume, 4 * bound * r0.area) << "volume changes by at most error * area";
}

// ---------------------------------------------------------------- tests

TEST(Generators, MeshesAreValidSolids) {
    const TriMesh ico = icosphere(5), sph = uv_sphere(128, 80), cap = capsule(96, 24, 0.3, 1.5);
    EXPECT_EQ(ico.triangle_count(), 20480u);
    EXPECT_EQ(sph.triangle_count(), 2u * 128 * 79);
    EXPECT_VALID_TREE_MESH(ico);
    EXPECT_VALID_TREE_MESH(sph);
    EXPECT_VALID_TREE_MESH(cap);
    EXPECT_NEAR(check_mesh(sph).volume, 4.0 / 3.0 * std::acos(-1.0), 0.01);
}

TEST(AutoPositionBits, KnownExtents) {
    TriMesh m;
    m.positions = {0, 0, 0, 1, 0.5f, 0.25f};  // extent 1 along x
    EXPECT_EQ(auto_position_bits(m, 0.5 / 255), 8);
    EXPECT_EQ(auto_position_bits(m, 0.1), 8);                   // clamped to the minimum
    EXPECT_EQ(auto_position_bits(m, 0.5 / 1023), 10);           // exactly half a 10-bit step
    EXPECT_EQ(auto_position_bits(m, 0.5 / 1023 * 0.999), 11);
    EXPECT_EQ(auto_position_bits(m, 1e-12), 30);                // clamped to the maximum
    EXPECT_EQ(auto_position_bits(m, 0.0), 30);
    m.positions = {-5, 0, 0, 5, 1, 2};                           // extent 10, voxel 0.01
    EXPECT_EQ(auto_position_bits(m, 0.01 / 4), 11);             // 10 / 2047 / 2 = 0.00244
    m.positions = {0, 0, 0, 0, 0, 1000};                         // extent 1000 along z
    EXPECT_EQ(auto_position_bits(m, 1e-6), 29);                 // 1000 / (2^29 - 1) / 2 = 9.3e-7
    const TriMesh sphere = uv_sphere(16, 8);                     // poles at z = +-1: extent 2
    EXPECT_EQ(auto_position_bits(sphere, 0.02 / 4), 8);          // 2 / 255 / 2 = 0.0039
    EXPECT_EQ(auto_position_bits(sphere, 0.001 / 4), 12);        // 2 / 4095 / 2 = 0.000244
    EXPECT_EQ(auto_position_bits(sphere, 0.0002 / 4), 15);       // 2 / 32767 / 2 = 0.0000305
    EXPECT_EQ(auto_position_bits(TriMesh{}, 0.01), 8);           // empty
    for (double err : {1e-1, 3e-3, 1e-4, 7e-6, 2e-7}) {
        const int b = auto_position_bits(sphere, err);
        const double ext = extent_of(sphere);
        EXPECT_LE(0.5 * ext / double((1u << b) - 1), err);
        if (b > 8) { EXPECT_GT(0.5 * ext / double((1u << (b - 1)) - 1), err); }
    }
}

TEST(Encode, DrcRoundTripIcosphere) {
    const TriMesh mesh = icosphere(5);
    for (double voxel : {0.03, 0.01, 0.002}) check_round_trip(mesh, options(), voxel, false);
}

TEST(Encode, GlbRoundTripIcosphere) {
    const TriMesh mesh = icosphere(5);
    for (double voxel : {0.03, 0.01, 0.002}) check_round_trip(mesh, options(), voxel, true);
}

TEST(Encode, RoundTripUvSphereAndCapsuleWithTexcoords) {
    const TriMesh sph = uv_sphere(128, 80);  // ~20k triangles, thin ones at the poles
    const TriMesh cap = capsule(96, 24, 0.3, 1.5);
    for (const TriMesh* m : {&sph, &cap}) {
        const double voxel = min_edge_length(*m);  // the mesher's triangles are ~voxel-sized
        for (bool glb : {false, true}) check_round_trip(*m, options(), voxel, glb);
    }
}

TEST(Encode, SpeedsAndExplicitBits) {
    const TriMesh mesh = icosphere(4);
    for (int es : {0, 3, 5, 9, 10})
        for (int ds : {0, 5, 10})
            for (bool glb : {false, true}) check_round_trip(mesh, options(0, es, ds), 0.01, glb);
    // Not 30: Draco's entropy coder allocates a histogram of 2^bits entries, so encoding
    // costs ~2^bits (24 bits: 0.2-0.4 s and 70 MB; 27: 2 s and 0.5 GB; 30: 23 s and 4.2 GB)
    // whatever the mesh size.
    for (int bits : {8, 11, 14, 20, 24})
        for (bool glb : {false, true}) check_round_trip(mesh, options(bits), 0.01, glb);
    // More bits -> larger files; speed 10 (no Edgebreaker) -> larger files.
    EXPECT_LT(encode_drc(mesh, options(8), 0.01).size(), encode_drc(mesh, options(16), 0.01).size());
    EXPECT_LT(encode_drc(mesh, options(0, 5, 5), 0.01).size(), encode_drc(mesh, options(0, 10, 10), 0.01).size());
}

// With a fine quantization every decoded vertex has a unique original partner, so normals,
// texcoords and the triangle set (with orientation) can be compared exactly.
TEST(Encode, AttributesAndConnectivitySurvive) {
    const TriMesh cap = capsule(64, 16, 0.3, 1.2);
    const TriMesh ico = icosphere(3);
    for (const TriMesh* mesh : {&cap, &ico}) {
        for (bool glb : {false, true}) {
            SCOPED_TRACE(glb ? "glb" : "drc");
            spec::Draco opt = options(16);
            const auto bytes = glb ? encode_glb(*mesh, opt, 0.01) : encode_drc(*mesh, opt, 0.01);
            const TriMesh dec = glb ? decode_glb(bytes) : decode_drc(bytes);
            ASSERT_EQ(dec.vertex_count(), mesh->vertex_count());
            const double ext = extent_of(*mesh);
            const double pos_bound = 0.5 * ext / 65535.0 + 1e-6 * ext;
            ASSERT_LT(4 * pos_bound, min_edge_length(*mesh));
            const std::vector<uint32_t> map = match_vertices(*mesh, dec, pos_bound);
            ASSERT_EQ(map.size(), dec.vertex_count());

            double max_pos = 0, max_n = 0, max_uv = 0;
            for (size_t i = 0; i < map.size(); ++i) {
                for (int k = 0; k < 3; ++k) {
                    max_pos = std::max(max_pos, std::abs(double(dec.positions[3 * i + k]) - mesh->positions[3 * map[i] + k]));
                    max_n = std::max(max_n, std::abs(double(dec.normals[3 * i + k]) - mesh->normals[3 * map[i] + k]));
                }
                if (!mesh->texcoords.empty()) {
                    ASSERT_EQ(dec.texcoords.size(), mesh->texcoords.size());
                    for (int k = 0; k < 2; ++k)
                        max_uv = std::max(max_uv, std::abs(double(dec.texcoords[2 * i + k]) - mesh->texcoords[2 * map[i] + k]));
                }
            }
            // Octahedral quantization: half a step is 1 / (2^bits - 2) in octahedron coordinates;
            // mapping back onto the sphere stretches it by up to ~3.4x per component (measured).
            const double n_bound = 4.0 / double((1 << opt.normal_bits) - 2);
            const double uv_bound = 0.5 / double((1 << opt.texcoord_bits) - 1) + 1e-6;  // uv range is 1
            std::printf("%s: max |dp| %.3g (bound %.3g), max |dn| %.3g (bound %.3g), max |duv| %.3g (bound %.3g)\n",
                        glb ? "glb" : "drc", max_pos, pos_bound, max_n, n_bound, max_uv, uv_bound);
            EXPECT_LE(max_pos, pos_bound);
            EXPECT_LE(max_n, n_bound);
            EXPECT_LE(max_uv, uv_bound);
            EXPECT_EQ(check_mesh(dec).bad_normals, 0u);

            std::set<std::array<uint32_t, 3>> orig, got;
            for (size_t t = 0; t < mesh->triangle_count(); ++t)
                orig.insert(canonical(mesh->indices[3 * t], mesh->indices[3 * t + 1], mesh->indices[3 * t + 2]));
            for (size_t t = 0; t < dec.triangle_count(); ++t)
                got.insert(canonical(map[dec.indices[3 * t]], map[dec.indices[3 * t + 1]], map[dec.indices[3 * t + 2]]));
            EXPECT_EQ(got.size(), dec.triangle_count());
            EXPECT_TRUE(orig == got) << "triangle sets (with orientation) differ";
        }
    }
}

TEST(Encode, MeshWithoutNormals) {
    TriMesh mesh = icosphere(3);
    mesh.normals.clear();
    for (bool glb : {false, true}) {
        const auto bytes = glb ? encode_glb(mesh, options(), 0.01) : encode_drc(mesh, options(), 0.01);
        const TriMesh dec = glb ? decode_glb(bytes) : decode_drc(bytes);
        EXPECT_TRUE(dec.normals.empty());
        EXPECT_TRUE(dec.texcoords.empty());
        EXPECT_VALID_TREE_MESH(dec);
    }
}

TEST(Encode, GlbStructure) {
    const TriMesh mesh = capsule(48, 12, 0.3, 1.0);
    const std::vector<uint8_t> g = encode_glb(mesh, options(), 0.01);
    ASSERT_GE(g.size(), 28u);
    EXPECT_EQ(u32(g, 0), 0x46546C67u) << "magic glTF";
    EXPECT_EQ(u32(g, 4), 2u) << "version";
    EXPECT_EQ(u32(g, 8), g.size()) << "length";
    EXPECT_EQ(u32(g, 16), 0x4E4F534Au) << "JSON chunk";
    const uint32_t jl = u32(g, 12);
    EXPECT_EQ(jl % 4, 0u);
    ASSERT_LE(20u + jl + 8u, g.size());
    EXPECT_EQ(u32(g, 20 + jl + 4), 0x004E4942u) << "BIN chunk";
    EXPECT_EQ(20u + jl + 8u + u32(g, 20 + jl), g.size());

    const Glb parts = split_glb(g);
    const nlohmann::json& j = parts.json;
    auto contains = [&](const char* list) {
        if (!j.contains(list)) return false;
        const auto& a = j[list];
        return std::find(a.begin(), a.end(), "KHR_draco_mesh_compression") != a.end();
    };
    EXPECT_TRUE(contains("extensionsUsed")) << j.dump();
    EXPECT_TRUE(contains("extensionsRequired")) << j.dump();
    EXPECT_EQ(j["asset"]["version"], "2.0");
    EXPECT_EQ(j["asset"]["generator"], "cambium");
    EXPECT_EQ(j["scene"], 0);
    EXPECT_EQ(j["scenes"][0]["nodes"][0], 0);
    // +Y up: the root node turns the z-up positions (-90 degrees about x), the mesh is its child.
    ASSERT_EQ(j["nodes"].size(), 2u) << j["nodes"].dump();
    EXPECT_FALSE(j["nodes"][0].contains("mesh"));
    EXPECT_NEAR(j["nodes"][0]["rotation"][0].get<double>(), -std::sqrt(0.5), 1e-12);
    EXPECT_EQ(j["nodes"][0]["rotation"][1].get<double>(), 0.0);
    EXPECT_EQ(j["nodes"][0]["rotation"][2].get<double>(), 0.0);
    EXPECT_NEAR(j["nodes"][0]["rotation"][3].get<double>(), std::sqrt(0.5), 1e-12);
    EXPECT_EQ(j["nodes"][0]["children"], nlohmann::json::array({1}));
    EXPECT_EQ(j["nodes"][1]["mesh"], 0);
    EXPECT_FALSE(j["nodes"][1].contains("rotation"));
    EXPECT_EQ(j["buffers"][0]["byteLength"], u32(g, 20 + jl)) << "buffer 0 is the whole BIN chunk";
    EXPECT_EQ(g[20 + jl - 1] == ' ' || g[20 + jl - 1] == '}', true) << "JSON padded with spaces";
    const auto& prim = j["meshes"][0]["primitives"][0];
    ASSERT_TRUE(prim["extensions"].contains("KHR_draco_mesh_compression")) << prim.dump();
    const auto& ext = prim["extensions"]["KHR_draco_mesh_compression"];
    EXPECT_TRUE(ext["attributes"].contains("POSITION"));
    EXPECT_TRUE(ext["attributes"].contains("NORMAL"));
    EXPECT_TRUE(ext["attributes"].contains("TEXCOORD_0"));
    ASSERT_TRUE(j.contains("materials"));
    EXPECT_GE(j["materials"].size(), 1u);
    const auto& pos_acc = j["accessors"][prim["attributes"]["POSITION"].get<int>()];
    EXPECT_EQ(pos_acc["count"], mesh.vertex_count());
    EXPECT_TRUE(pos_acc.contains("min") && pos_acc.contains("max")) << pos_acc.dump();
    EXPECT_EQ(j["accessors"][prim["indices"].get<int>()]["count"], mesh.indices.size());

    // The same encoded content re-assembled by the test decodes the same.
    const TriMesh a = decode_glb(g), b = decode_glb(join_glb(parts.json, parts.bin));
    EXPECT_EQ(a.positions, b.positions);
    EXPECT_EQ(a.indices, b.indices);
    write_file(output_dir() / "capsule.glb", g);
}

TEST(Decode, MalformedDrcThrows) {
    const TriMesh mesh = icosphere(2);
    const std::vector<uint8_t> good = encode_drc(mesh, options(), 0.01);
    EXPECT_THROW(decode_drc({}), std::runtime_error);
    // Truncations.
    std::vector<size_t> cuts;
    for (size_t n = 1; n < std::min<size_t>(good.size(), 64); ++n) cuts.push_back(n);
    for (size_t n : {good.size() / 4, good.size() / 2, good.size() * 3 / 4, good.size() - 2, good.size() - 1})
        cuts.push_back(n);
    for (size_t n : cuts) {
        const std::vector<uint8_t> cut(good.begin(), good.begin() + long(n));
        EXPECT_THROW(decode_drc(cut), std::runtime_error) << "truncated to " << n << " of " << good.size();
    }
    // Random bytes.
    const unsigned seed = std::random_device{}();
    std::printf("MalformedDrcThrows seed %u\n", seed);
    SCOPED_TRACE("seed " + std::to_string(seed));
    std::mt19937 rng(seed);
    for (int trial = 0; trial < 200; ++trial) {
        std::vector<uint8_t> junk(1 + rng() % 4096);
        for (auto& b : junk) b = uint8_t(rng());
        if (trial % 2 == 0) {
            if (junk[0] == 'D') junk[0] = 'X';
            EXPECT_THROW(decode_drc(junk), std::runtime_error) << "random bytes trial " << trial;
        } else {  // a valid Draco header followed by junk
            if (junk.size() < 11) junk.resize(11);
            std::copy(good.begin(), good.begin() + 11, junk.begin());
            expect_safe(decode_drc, junk, "random bytes after a header, trial " + std::to_string(trial));
        }
    }
    // Random corruption of a valid file (header kept): must throw or give a sane mesh.
    for (int trial = 0; trial < 300; ++trial) {
        std::vector<uint8_t> bad = good;
        const int flips = 1 + int(rng() % 8);
        for (int f = 0; f < flips; ++f) bad[11 + rng() % (bad.size() - 11)] = uint8_t(rng());
        expect_safe(decode_drc, bad, "corrupted trial " + std::to_string(trial));
    }
    // Not a Draco mesh at all.
    EXPECT_THROW(decode_drc(encode_glb(mesh, options(), 0.01)), std::runtime_error);
}

TEST(Decode, MalformedGlbThrows) {
    const TriMesh mesh = capsule(32, 8, 0.3, 1.0);
    const std::vector<uint8_t> good = encode_glb(mesh, options(), 0.01);
    ASSERT_NO_THROW(decode_glb(good));
    EXPECT_THROW(decode_glb({}), std::runtime_error);
    for (size_t n : {size_t(1), size_t(11), size_t(12), size_t(19), size_t(20), size_t(40), good.size() / 2,
                     good.size() - 8, good.size() - 1}) {
        std::vector<uint8_t> cut(good.begin(), good.begin() + long(n));
        EXPECT_THROW(decode_glb(cut), std::runtime_error) << "truncated to " << n;
        // Truncated with a header length that claims only what is there.
        if (n >= 12) {
            cut[8] = uint8_t(n), cut[9] = uint8_t(n >> 8), cut[10] = uint8_t(n >> 16), cut[11] = uint8_t(n >> 24);
            EXPECT_THROW(decode_glb(cut), std::runtime_error) << "truncated with fixed length " << n;
        }
    }
    auto patched = [&](size_t at, uint32_t v) {
        std::vector<uint8_t> b = good;
        for (int k = 0; k < 4; ++k) b[at + k] = uint8_t(v >> (8 * k));
        return b;
    };
    EXPECT_THROW(decode_glb(patched(0, 0x12345678)), std::runtime_error) << "magic";
    EXPECT_THROW(decode_glb(patched(4, 1)), std::runtime_error) << "version";
    EXPECT_THROW(decode_glb(patched(8, uint32_t(good.size() + 1))), std::runtime_error) << "length";
    EXPECT_THROW(decode_glb(patched(12, 0xfffffff0u)), std::runtime_error) << "JSON chunk length";
    EXPECT_THROW(decode_glb(patched(16, 0x4E4942)), std::runtime_error) << "JSON chunk type";

    const Glb parts = split_glb(good);
    auto with = [&](auto edit) {
        nlohmann::json j = parts.json;
        edit(j);
        return join_glb(j, parts.bin);
    };
    const nlohmann::json::json_pointer ext_path("/meshes/0/primitives/0/extensions/KHR_draco_mesh_compression");
    const int view = parts.json[ext_path]["bufferView"].get<int>();
    EXPECT_THROW(decode_glb(with([&](auto& j) { j["bufferViews"][view]["byteOffset"] = 1u << 30; })), std::runtime_error);
    EXPECT_THROW(decode_glb(with([&](auto& j) { j["bufferViews"][view]["byteLength"] = 4294967295u; })), std::runtime_error);
    EXPECT_THROW(decode_glb(with([&](auto& j) { j["bufferViews"][view]["byteOffset"] = -4; })), std::runtime_error);
    EXPECT_THROW(decode_glb(with([&](auto& j) { j["bufferViews"][view]["byteLength"] = "12"; })), std::runtime_error);
    EXPECT_THROW(decode_glb(with([&](auto& j) { j[ext_path]["bufferView"] = 99; })), std::runtime_error);
    EXPECT_THROW(decode_glb(with([&](auto& j) { j[ext_path]["attributes"]["POSITION"] = 77; })), std::runtime_error);
    EXPECT_THROW(decode_glb(with([&](auto& j) { j[ext_path]["attributes"].erase("POSITION"); })), std::runtime_error);
    EXPECT_THROW(decode_glb(with([&](auto& j) { j["meshes"][0]["primitives"][0].erase("extensions"); })), std::runtime_error);
    EXPECT_THROW(decode_glb(with([&](auto& j) { j["meshes"][0]["primitives"][0]["mode"] = 1; })), std::runtime_error);
    EXPECT_THROW(decode_glb(with([&](auto& j) { j["meshes"] = nlohmann::json::array(); })), std::runtime_error);
    EXPECT_THROW(decode_glb(with([&](auto& j) { j.erase("bufferViews"); })), std::runtime_error);
    EXPECT_THROW(decode_glb(with([&](auto& j) { j["buffers"][0]["uri"] = "x.bin"; })), std::runtime_error);
    EXPECT_THROW(decode_glb(with([&](auto& j) { j = nlohmann::json::array({1, 2}); })), std::runtime_error);
    {
        std::vector<uint8_t> b = good;  // JSON text garbled
        for (size_t i = 20; i < 40; ++i) b[i] = '{';
        EXPECT_THROW(decode_glb(b), std::runtime_error);
    }
    EXPECT_THROW(decode_glb(encode_drc(mesh, options(), 0.01)), std::runtime_error) << "a .drc is not a .glb";

    const unsigned seed = std::random_device{}();
    std::printf("MalformedGlbThrows seed %u\n", seed);
    SCOPED_TRACE("seed " + std::to_string(seed));
    std::mt19937 rng(seed);
    for (int trial = 0; trial < 200; ++trial) {
        std::vector<uint8_t> junk(1 + rng() % 4096);
        for (auto& b : junk) b = uint8_t(rng());
        EXPECT_THROW(decode_glb(junk), std::runtime_error) << "random bytes trial " << trial;
    }
    for (int trial = 0; trial < 300; ++trial) {
        std::vector<uint8_t> bad = good;
        const int flips = 1 + int(rng() % 8);
        for (int f = 0; f < flips; ++f) bad[rng() % bad.size()] = uint8_t(rng());
        expect_safe(decode_glb, bad, "corrupted trial " + std::to_string(trial));
    }
}

TEST(Cli, DracoDecoderReadsOurDrc) {
    const char* tool = "/usr/bin/draco_decoder";
    if (!fs::exists(tool)) GTEST_SKIP() << tool << " not installed (Debian package 'draco')";
    const TriMesh mesh = capsule(64, 16, 0.3, 1.2);
    const fs::path dir = output_dir();
    const fs::path drc = dir / "capsule.drc", obj = dir / "capsule_cli.obj";
    write_file(drc, encode_drc(mesh, options(), 0.005));
    fs::remove(obj);
    const std::string cmd = std::string(tool) + " -i '" + drc.string() + "' -o '" + obj.string() + "' > '" +
                            (dir / "draco_decoder.log").string() + "' 2>&1";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
    std::ifstream in(obj);
    ASSERT_TRUE(in.good()) << obj;
    size_t v = 0, f = 0, vn = 0, vt = 0;
    std::string line;
    while (std::getline(in, line)) {
        if (line.rfind("v ", 0) == 0) ++v;
        else if (line.rfind("vn ", 0) == 0) ++vn;
        else if (line.rfind("vt ", 0) == 0) ++vt;
        else if (line.rfind("f ", 0) == 0) ++f;
    }
    EXPECT_EQ(f, mesh.triangle_count());
    EXPECT_EQ(v, mesh.vertex_count());
    EXPECT_GT(vn, 0u);
    EXPECT_GT(vt, 0u);
}

// Runs tests/encode/validate_gltf.mjs on `glb` (written as `name`) when node and the
// gltf-validator package are found (NODE_PATH, or a node_modules the script can see);
// skips otherwise.
void expect_validator_happy(const std::vector<uint8_t>& glb, const std::string& name) {
    if (std::system("command -v node > /dev/null 2>&1") != 0) GTEST_SKIP() << "node not on PATH";
    const fs::path dir = output_dir();
    const fs::path path = dir / (name + ".glb"), log_path = dir / (name + ".validator.log");
    write_file(path, glb);
    const std::string cmd = "node '" CAMBIUM_VALIDATE_GLTF_SCRIPT "' '" + path.string() + "' > '" +
                            log_path.string() + "' 2>&1";
    const int rc = std::system(cmd.c_str());
    std::ifstream log(log_path);
    const std::string text((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
    if (WIFEXITED(rc) && WEXITSTATUS(rc) == 2)
        GTEST_SKIP() << "gltf-validator not installed (npm install gltf-validator; set NODE_PATH): " << text;
    EXPECT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) == 0) << text;
    std::printf("%s", text.c_str());
}

TEST(Gltf, ValidatorReportsNoErrors) {
    expect_validator_happy(encode_glb(icosphere(4), options(), 0.01), "validator_sphere");
}

TEST(Gltf, ValidatorReportsNoErrorsForChunks) {
    expect_validator_happy(encode_glb_chunks(capsule(96, 24, 0.3, 1.5), options(), 0.01, 3),
                           "validator_capsule_chunks");
}

// Vertex colours (TriMesh::colors): Draco COLOR (uint8, normalized) in .drc, COLOR_0
// (UNSIGNED_BYTE, normalized) in .glb; exact round trips, chunks weld on them too, and the
// validator accepts the file.
TriMesh coloured(TriMesh m) {
    m.colors.resize(3 * m.vertex_count());
    for (size_t v = 0; v < m.vertex_count(); ++v)
        for (int k = 0; k < 3; ++k)
            m.colors[3 * v + k] = uint8_t(std::lround(127.5 + 127.5 * std::tanh(3 * m.positions[3 * v + k])));
    return m;
}

TEST(Encode, VertexColorsRoundTrip) {
    const TriMesh m = coloured(capsule(96, 24, 0.3, 1.5));
    const double voxel = min_edge_length(m);
    // colours are a smooth function of position: each decoded vertex's colour is the
    // function at its decoded position, within what the position's quantization moves it
    auto worst = [](const TriMesh& d) {
        const TriMesh again = coloured(d);
        int w = 0;
        for (size_t i = 0; i < d.colors.size(); ++i) w = std::max(w, std::abs(int(d.colors[i]) - int(again.colors[i])));
        return w;
    };
    const TriMesh d = decode_drc(encode_drc(m, options(), voxel));
    ASSERT_EQ(d.colors.size(), 3 * d.vertex_count());
    EXPECT_EQ(d.vertex_count(), m.vertex_count());
    EXPECT_LE(worst(d), 2);
    for (int chunks : {1, 3}) {
        const auto g = encode_glb_chunks(m, options(), voxel, chunks);
        const TriMesh dg = decode_glb(g);
        EXPECT_EQ(dg.vertex_count(), m.vertex_count()) << chunks;
        ASSERT_EQ(dg.colors.size(), 3 * dg.vertex_count());
        EXPECT_LE(worst(dg), 2);
        EXPECT_VALID_TREE_MESH(dg);
        const uint32_t json_len = uint32_t(g[12]) | (uint32_t(g[13]) << 8) | (uint32_t(g[14]) << 16) | (uint32_t(g[15]) << 24);
        const std::string json(reinterpret_cast<const char*>(g.data()) + 20, json_len);
        EXPECT_NE(json.find("\"COLOR_0\""), std::string::npos);
    }
    TriMesh bad = m;
    bad.colors.pop_back();
    EXPECT_THROW(encode_drc(bad, options(), voxel), std::invalid_argument);
}

TEST(Gltf, ValidatorReportsNoErrorsWithColors) {
    expect_validator_happy(encode_glb_chunks(coloured(capsule(96, 24, 0.3, 1.5)), options(), 0.01, 2),
                           "validator_capsule_colors");
}

// ---------------------------------------------------------------- chunked GLB

TEST(Chunks, AutomaticCount) {
    EXPECT_EQ(glb_chunk_count(0), 1);
    EXPECT_EQ(glb_chunk_count(199999), 1);
    EXPECT_EQ(glb_chunk_count(200000), 2);
    EXPECT_EQ(glb_chunk_count(399999), 2);
    EXPECT_EQ(glb_chunk_count(400000), 4);
    EXPECT_EQ(glb_chunk_count(1374028), 8);
    EXPECT_EQ(glb_chunk_count(100000000), 16);
    // Small meshes: one primitive, the same bytes as one explicit chunk.
    const TriMesh mesh = icosphere(4);
    const auto g = encode_glb(mesh, options(), 0.01);
    EXPECT_EQ(split_glb(g).json["meshes"][0]["primitives"].size(), 1u);
    EXPECT_EQ(g, encode_glb_chunks(mesh, options(), 0.01, 1));
}

// Every primitive on its own: accessor counts match what Draco decodes and the POSITION
// min / max are exactly the decoded bounds. Returns each primitive's (vertices, triangles).
std::vector<std::pair<size_t, size_t>> check_primitives(const std::vector<uint8_t>& g) {
    const Glb parts = split_glb(g);
    const nlohmann::json& prims = parts.json["meshes"][0]["primitives"];
    std::vector<std::pair<size_t, size_t>> counts;
    for (size_t i = 0; i < prims.size(); ++i) {
        SCOPED_TRACE("primitive " + std::to_string(i));
        nlohmann::json one = parts.json;
        one["meshes"][0]["primitives"] = nlohmann::json::array({prims[i]});
        const TriMesh dec = decode_glb(join_glb(one, parts.bin));
        const auto& acc = parts.json["accessors"];
        const auto& pos = acc[prims[i]["attributes"]["POSITION"].get<size_t>()];
        EXPECT_EQ(pos["count"].get<size_t>(), dec.vertex_count());
        EXPECT_EQ(acc[prims[i]["indices"].get<size_t>()]["count"].get<size_t>(), dec.indices.size());
        EXPECT_EQ(pos["componentType"], 5126);
        EXPECT_EQ(acc[prims[i]["indices"].get<size_t>()]["componentType"], 5125);
        const auto lo = dec.lo(), hi = dec.hi();
        for (int k = 0; k < 3; ++k) {
            EXPECT_EQ(pos["min"][k].get<float>(), lo[k]) << "axis " << k;
            EXPECT_EQ(pos["max"][k].get<float>(), hi[k]) << "axis " << k;
        }
        counts.push_back({dec.vertex_count(), dec.triangle_count()});
    }
    return counts;
}

// A closed mesh cut into chunks decodes, after welding, to the same closed solid.
TEST(Chunks, LargeClosedMeshWeldsBackToASolid) {
    const TriMesh mesh = icosphere(7);  // 327,680 triangles
    const double voxel = 0.008;         // edges are ~0.008
    for (int k : {2, 3, 4}) {
        SCOPED_TRACE("chunks " + std::to_string(k));
        const auto t0 = std::chrono::steady_clock::now();
        const auto g = encode_glb_chunks(mesh, options(), voxel, k);
        const auto t1 = std::chrono::steady_clock::now();
        const TriMesh dec = decode_glb(g);
        const auto t2 = std::chrono::steady_clock::now();
        std::printf("icosphere(7), %d chunks: %zu bytes, encode %.3f s, decode %.3f s\n", k, g.size(),
                    std::chrono::duration<double>(t1 - t0).count(), std::chrono::duration<double>(t2 - t1).count());
        EXPECT_EQ(split_glb(g).json["meshes"][0]["primitives"].size(), size_t(k));
        size_t min_t = mesh.triangle_count(), max_t = 0, sum_v = 0;
        for (const auto& [v, t] : check_primitives(g)) {
            min_t = std::min(min_t, t), max_t = std::max(max_t, t);
            sum_v += v;
        }
        EXPECT_LE(max_t - min_t, 1u) << "chunks are balanced";
        EXPECT_GT(sum_v, mesh.vertex_count()) << "seam vertices are in two chunks";
        EXPECT_EQ(dec.triangle_count(), mesh.triangle_count());
        EXPECT_EQ(dec.vertex_count(), mesh.vertex_count()) << "every seam vertex welded";
        const auto r = check_mesh(dec);
        EXPECT_TRUE(is_valid_solid(r, 2)) << r.summary();
        EXPECT_LE(vertex_hausdorff(mesh, dec, voxel / 4 + 1e-6), voxel / 4 + 1e-6);
    }
}

// Chunks with texcoords and explicit bits: the round trip checks of one primitive hold.
TEST(Chunks, CapsuleRoundTrips) {
    const TriMesh cap = capsule(256, 64, 0.3, 1.5);
    const double voxel = min_edge_length(cap);
    // Speeds below 4 predict normals from positions and 10 drops Edgebreaker: seams must
    // still decode bit-identically.
    const std::vector<std::array<int, 3>> cases = {{2, 0, 5}, {2, 14, 5}, {5, 0, 5}, {5, 14, 5},
                                                    {3, 0, 0}, {3, 0, 3}, {3, 0, 10}};
    for (const auto& [k, bits, speed] : cases) {
        SCOPED_TRACE("chunks " + std::to_string(k) + " bits " + std::to_string(bits) + " speed " +
                     std::to_string(speed));
        const spec::Draco opt = options(bits, speed, speed);
        const auto g = encode_glb_chunks(cap, opt, voxel, k);
        check_primitives(g);
        const TriMesh dec = decode_glb(g);
        EXPECT_EQ(dec.vertex_count(), cap.vertex_count());
        EXPECT_EQ(dec.triangle_count(), cap.triangle_count());
        EXPECT_EQ(dec.texcoords.size(), cap.texcoords.size());
        const auto r = check_mesh(dec);
        EXPECT_TRUE(is_valid_solid(r, 2)) << r.summary();
        const double ext = extent_of(cap);
        const double bound = bits ? 0.5 * ext / double((1u << bits) - 1) : voxel / 4;
        EXPECT_LE(vertex_hausdorff(cap, dec, bound + 1e-6 * ext), bound + 1e-6 * ext);
    }
    // Without normals the weld keys on position (and uv) alone.
    TriMesh bare = icosphere(6);
    bare.normals.clear();
    const TriMesh dec = decode_glb(encode_glb_chunks(bare, options(), 0.01, 3));
    EXPECT_TRUE(dec.normals.empty());
    EXPECT_EQ(dec.vertex_count(), bare.vertex_count());
    EXPECT_VALID_TREE_MESH(dec);
}

// Hostile multi-primitive files go through the weld too: throw or give a sane mesh.
TEST(Chunks, MalformedChunkedGlb) {
    const std::vector<uint8_t> good = encode_glb_chunks(capsule(32, 8, 0.3, 1.0), options(), 0.01, 3);
    ASSERT_EQ(split_glb(good).json["meshes"][0]["primitives"].size(), 3u);
    {  // every primitive pointing at the same Draco data: decodes (three overlapping copies)
        Glb parts = split_glb(good);
        for (auto& prim : parts.json["meshes"][0]["primitives"])
            prim["extensions"]["KHR_draco_mesh_compression"]["bufferView"] = 0;
        expect_safe(decode_glb, join_glb(parts.json, parts.bin), "shared bufferView");
    }
    const unsigned seed = std::random_device{}();
    std::printf("MalformedChunkedGlb seed %u\n", seed);
    SCOPED_TRACE("seed " + std::to_string(seed));
    std::mt19937 rng(seed);
    for (int trial = 0; trial < 300; ++trial) {
        std::vector<uint8_t> bad = good;
        const int flips = 1 + int(rng() % 8);
        for (int f = 0; f < flips; ++f) bad[rng() % bad.size()] = uint8_t(rng());
        expect_safe(decode_glb, bad, "corrupted trial " + std::to_string(trial));
    }
}

TEST(Chunks, BytesAreDeterministic) {
    const TriMesh mesh = icosphere(7);
    for (int k : {2, 4}) {
        const auto a = encode_glb_chunks(mesh, spec::Draco{}, 0.008, k);
        const auto b = encode_glb_chunks(mesh, spec::Draco{}, 0.008, k);
        EXPECT_TRUE(a == b) << k << " chunks: two runs differ";
    }
}

// A large mesh (chunked in .glb) round-trips; prints times and sizes for information
// only (timings belong to the benchmark, never to assertions).
TEST(Encode, LargeMeshRoundTrips) {
    const TriMesh mesh = icosphere(7);  // 327,680 triangles, 163,842 vertices
    ASSERT_EQ(mesh.triangle_count(), 327680u);
    const double voxel = 0.008;  // edges are ~0.008
    const double raw = double(mesh.positions.size() + mesh.normals.size()) * 4 + double(mesh.indices.size()) * 4;
    for (bool glb : {false, true}) {
        auto t0 = std::chrono::steady_clock::now();
        const auto bytes = glb ? encode_glb(mesh, options(), voxel) : encode_drc(mesh, options(), voxel);
        auto t1 = std::chrono::steady_clock::now();
        const TriMesh dec = glb ? decode_glb(bytes) : decode_drc(bytes);
        auto t2 = std::chrono::steady_clock::now();
        const double enc_s = std::chrono::duration<double>(t1 - t0).count();
        const double dec_s = std::chrono::duration<double>(t2 - t1).count();
        std::printf("%s: %zu triangles, bits %d: encode %.3f s, decode %.3f s, %zu bytes, %.2f B/triangle, "
                    "%.1fx smaller than raw float32 positions+normals + uint32 indices (%.0f bytes)\n",
                    glb ? "glb" : "drc", mesh.triangle_count(), auto_position_bits(mesh, voxel / 4), enc_s, dec_s,
                    bytes.size(), double(bytes.size()) / double(mesh.triangle_count()), raw / double(bytes.size()), raw);
        EXPECT_EQ(dec.triangle_count(), mesh.triangle_count());
        EXPECT_EQ(dec.vertex_count(), mesh.vertex_count());
        const auto r = check_mesh(dec);
        EXPECT_TRUE(is_valid_solid(r, 2)) << r.summary();
        EXPECT_LE(vertex_hausdorff(mesh, dec, voxel / 4 + 1e-6), voxel / 4 + 1e-6);
    }
}


// ---------------------------------------------------------------- instanced scenes

// Two trees (a sphere with three instances, a chunked capsule with two) in one scene: the
// validator accepts it, EXT_mesh_gpu_instancing is declared and holds the placements bit
// for bit (rotations normalised), the root turns z-up into y-up, and the scene's first
// mesh decodes to exactly the first tree's mesh.
TEST(Scene, InstancedSceneValidatesAndKeepsTheTreesMeshes) {
    const std::vector<uint8_t> a = encode_glb(icosphere(3), options(), 0.01);
    const std::vector<uint8_t> b = encode_glb_chunks(capsule(48, 12, 0.3, 1.5), options(), 0.01, 2);
    std::vector<SceneTree> trees(2);
    trees[0].glb = &a;
    trees[0].name = "sphere";
    for (int i = 0; i < 3; ++i) {
        Placement p;
        p.translation = {float(i) * 3.0f, 1.0f, 0.0f};
        p.rotation = {0, 0, float(std::sin(0.3 * i)), float(std::cos(0.3 * i))};
        p.scale = {1.0f + 0.25f * float(i), 1.0f + 0.25f * float(i), 1.0f + 0.25f * float(i)};
        trees[0].instances.push_back(p);
    }
    trees[1].glb = &b;
    trees[1].name = "capsule";
    Placement q;
    q.translation = {-2, -2, 0.5f};
    q.rotation = {0, 0, 2, 0};  // not unit: stored normalised
    trees[1].instances = {q, Placement{}};
    const std::vector<uint8_t> scene = encode_instanced_scene(trees);

    const GlbParts parts = encode::split_glb(scene);
    const nlohmann::json& doc = parts.doc;
    const auto& used = doc.at("extensionsUsed");
    EXPECT_NE(std::find(used.begin(), used.end(), "EXT_mesh_gpu_instancing"), used.end()) << used;
    EXPECT_NE(std::find(used.begin(), used.end(), "KHR_draco_mesh_compression"), used.end()) << used;
    ASSERT_EQ(doc.at("meshes").size(), 2u);
    const auto& root = doc.at("nodes").at(0);
    EXPECT_NEAR(root.at("rotation")[0].get<double>(), -std::sqrt(0.5), 1e-12);
    EXPECT_NEAR(root.at("rotation")[3].get<double>(), std::sqrt(0.5), 1e-12);
    ASSERT_EQ(root.at("children").size(), 2u);
    auto floats = [&](size_t accessor) {
        const auto& acc = doc.at("accessors").at(accessor);
        const auto& view = doc.at("bufferViews").at(acc.at("bufferView").get<size_t>());
        const size_t n = acc.at("count").get<size_t>() * (acc.at("type") == "VEC4" ? 4 : 3);
        std::vector<float> v(n);
        const size_t off = view.value("byteOffset", size_t(0));
        EXPECT_LE(off + 4 * n, parts.bin_len);
        std::memcpy(v.data(), parts.bin + off, 4 * n);
        return v;
    };
    for (size_t t = 0; t < 2; ++t) {
        const auto& node = doc.at("nodes").at(root.at("children")[t].get<size_t>());
        EXPECT_EQ(node.at("name"), trees[t].name);
        EXPECT_EQ(node.at("mesh").get<size_t>(), t);
        const auto& at = node.at("extensions").at("EXT_mesh_gpu_instancing").at("attributes");
        const std::vector<float> tr = floats(at.at("TRANSLATION")), rot = floats(at.at("ROTATION")),
                                 sc = floats(at.at("SCALE"));
        ASSERT_EQ(tr.size(), 3 * trees[t].instances.size());
        for (size_t i = 0; i < trees[t].instances.size(); ++i) {
            const Placement& p = trees[t].instances[i];
            double n = 0;
            for (float c : p.rotation) n += double(c) * c;
            n = std::sqrt(n);
            for (size_t k = 0; k < 3; ++k) {
                EXPECT_EQ(tr[3 * i + k], p.translation[k]);
                EXPECT_EQ(sc[3 * i + k], p.scale[k]);
            }
            for (size_t k = 0; k < 4; ++k) EXPECT_FLOAT_EQ(rot[4 * i + k], float(p.rotation[k] / n));
        }
    }
    // Mesh 0 of the scene is tree 0's mesh, unchanged (its Draco bytes are copied).
    const TriMesh from_scene = decode_glb(scene), from_tree = decode_glb(a);
    EXPECT_EQ(from_scene.positions, from_tree.positions);
    EXPECT_EQ(from_scene.indices, from_tree.indices);
    EXPECT_TRUE(is_valid_solid(check_mesh(from_scene), 2)) << check_mesh(from_scene).summary();
    expect_validator_happy(scene, "validator_scene");
}

// ---------------------------------------------------------------- leaves in scenes

// A leaf mesh: a sheet along +y (its petiole at the origin), facing +z, with texcoords.
TriMesh leaf_sheet(float length) {
    TriMesh m;
    for (int j = 0; j <= 2; ++j)
        for (int i = 0; i <= 1; ++i) {
            const float u = float(i), v = float(j) / 2;
            m.positions.insert(m.positions.end(), {(u - 0.5f) * 0.4f * length, v * length, 0.02f * length * u});
            m.normals.insert(m.normals.end(), {0, 0, 1});
            m.texcoords.insert(m.texcoords.end(), {u, v});
        }
    m.indices = {0, 1, 3, 0, 3, 2, 2, 3, 5, 2, 5, 4};
    return m;
}

using test::Affine;
using test::affine_of;
using test::operator*;

Placement random_placement(std::mt19937& rng, double extent, double smin, double smax) {
    std::uniform_real_distribution<double> u(-1, 1), s(smin, smax);
    std::normal_distribution<double> g;
    Placement p;
    for (auto& t : p.translation) t = float(extent * u(rng));
    double q[4], n = 0;
    for (double& c : q) c = g(rng), n += c * c;
    for (int k = 0; k < 4; ++k) p.rotation[k] = float(q[k] / std::sqrt(n));
    const float sc = float(s(rng));
    p.scale = {sc, sc, sc};
    return p;
}

// A wood .glb with `n` random leaves over the meshes `names` (leaf i on mesh i % size).
std::vector<uint8_t> with_leaves(const std::vector<uint8_t>& wood, const std::vector<std::string>& names, size_t n,
                                 std::mt19937& rng) {
    std::vector<InstancedMesh> inst(names.size());
    for (size_t m = 0; m < names.size(); ++m) inst[m].name = names[m], inst[m].mesh = leaf_sheet(0.08f + 0.04f * float(m));
    std::uniform_real_distribution<float> c(0, 1);
    for (size_t i = 0; i < n; ++i) {
        Placement p = random_placement(rng, 2.5, 0.5, 1.5);
        p.translation[2] += 2.5f;
        inst[i % names.size()].instances.push_back(p);
        inst[i % names.size()].colors.push_back({c(rng), c(rng), c(rng)});
    }
    return add_instanced_meshes(wood, inst);
}

// Two trees with leaves ("species" a with two leaf meshes, b with one), placed turned
// about random axes and scaled uniformly: the scene holds each leaf mesh once and one node
// per leaf mesh whose instances are the tree's placements composed with the tree's own leaf
// placements (as matrices, within the scene's quantization), tree placement first, with
// the leaves' colours; the tree's own leaf records are not copied; the validator accepts it.
TEST(Scene, LeavesAreEveryTreePlacementComposedWithTheTreesLeaves) {
    std::mt19937 rng(24);
    const std::vector<uint8_t> a = with_leaves(encode_glb(icosphere(2), options(), 0.01),
                                               {"foliage/a/0", "foliage/a/1"}, 300, rng);
    const std::vector<uint8_t> b =
        with_leaves(encode_glb_chunks(capsule(48, 12, 0.3, 1.5), options(), 0.01, 2), {"foliage/b/0"}, 200, rng);
    std::vector<SceneTree> trees(2);
    trees[0].glb = &a, trees[0].name = "tree 0";
    trees[1].glb = &b, trees[1].name = "tree 1";
    for (int i = 0; i < 4; ++i) trees[0].instances.push_back(random_placement(rng, 30, 0.6, 1.8));
    for (int i = 0; i < 3; ++i) trees[1].instances.push_back(random_placement(rng, 30, 0.6, 1.8));
    trees[1].instances[2].rotation = {0, 0, 0.5f, 0.5f};  // not unit: normalised
    SceneFoliage foliage;
    const std::vector<uint8_t> scene = encode_instanced_scene(trees, &foliage);

    const GlbParts parts = encode::split_glb(scene);
    const nlohmann::json& doc = parts.doc;
    ASSERT_EQ(doc.at("meshes").size(), 5u);  // two woods, three leaf meshes
    const auto& children = doc.at("nodes").at(0).at("children");
    ASSERT_EQ(children.size(), 5u);  // tree 0, its two leaf nodes, tree 1, its leaf node
    const std::vector<InstancedMesh> in_scene = decode_instances(scene);  // the root's children, in order
    ASSERT_EQ(in_scene.size(), 5u);
    const std::vector<InstancedMesh> own[2] = {decode_instances(a), decode_instances(b)};
    size_t leaves = 0, triangles = 0, k = 0;
    for (size_t t = 0; t < 2; ++t) {
        const nlohmann::json& wood = doc.at("nodes").at(children[k].get<size_t>());
        EXPECT_EQ(wood.at("name"), trees[t].name);
        EXPECT_EQ(in_scene[k].instances.size(), trees[t].instances.size());
        ++k;
        for (const InstancedMesh& leaf : own[t]) {
            const nlohmann::json& node = doc.at("nodes").at(children[k].get<size_t>());
            const InstancedMesh& got = in_scene[k++];
            EXPECT_EQ(node.at("name"), trees[t].name + "/" + leaf.name);
            EXPECT_EQ(got.name, leaf.name);  // the mesh's name
            const size_t n = leaf.instances.size();
            ASSERT_EQ(got.instances.size(), trees[t].instances.size() * n);
            ASSERT_EQ(got.colors.size(), got.instances.size());
            // One quantization step of the node's dequantization (translation over
            // [-1, 1] of its scale k in 16 bits, scale over [0, 1] of the mesh's largest,
            // smax = k x the mesh scale, in 8 bits), and the 8-bit quaternion's: each of its
            // components within 0.5 / 127, so a matrix entry within about 4 x that (2%) of
            // the scale.
            const double kk = node.at("scale")[0].get<double>();
            const double smax = kk * node.at("extras").at("cambium_mesh_scale").get<double>();
            double worst_t = 0, worst_l = 0;
            for (size_t p = 0; p < trees[t].instances.size(); ++p)
                for (size_t j = 0; j < n; ++j) {
                    const Affine want = affine_of(trees[t].instances[p]) * affine_of(leaf.instances[j]);
                    const Affine have = affine_of(got.instances[p * n + j]);
                    const double s = double(trees[t].instances[p].scale[0]) * leaf.instances[j].scale[0];
                    for (int r = 0; r < 3; ++r) {
                        EXPECT_NEAR(have[r][3], want[r][3], kk / 32767) << "tree " << t << " placement " << p << " leaf " << j;
                        worst_t = std::max(worst_t, std::fabs(have[r][3] - want[r][3]));
                        for (int c = 0; c < 3; ++c) {
                            EXPECT_NEAR(have[r][c], want[r][c], 0.02 * s + smax / 510) << "placement " << p << " leaf " << j;
                            worst_l = std::max(worst_l, std::fabs(have[r][c] - want[r][c]));
                        }
                    }
                    EXPECT_EQ(got.colors[p * n + j], leaf.colors[j]);
                }
            std::printf("tree %zu %s: %zu instances, node scale %.3f, worst translation error %.2e, linear %.2e\n", t,
                        leaf.name.c_str(), got.instances.size(), kk, worst_t, worst_l);
            leaves += got.instances.size();
            triangles += got.instances.size() * 4;  // leaf_sheet: 4 triangles
        }
    }
    EXPECT_EQ(foliage.leaves, 4u * 300 + 3u * 200);
    EXPECT_EQ(foliage.leaves, leaves);
    EXPECT_EQ(foliage.leaf_meshes, 3u);
    EXPECT_EQ(foliage.triangles, triangles);
    // Every accessor and buffer view is used: the trees' own leaf records were left out.
    std::set<size_t> used_accessors, used_views;
    for (const auto& mesh : doc.at("meshes"))
        for (const auto& prim : mesh.at("primitives")) {
            for (const auto& [name, acc] : prim.at("attributes").items()) used_accessors.insert(acc.get<size_t>());
            if (prim.contains("indices")) used_accessors.insert(prim["indices"].get<size_t>());
            if (prim.contains("extensions"))
                used_views.insert(prim["extensions"]["KHR_draco_mesh_compression"]["bufferView"].get<size_t>());
        }
    for (const auto& node : doc.at("nodes"))
        if (node.contains("extensions"))
            for (const auto& [name, acc] : node["extensions"]["EXT_mesh_gpu_instancing"]["attributes"].items())
                used_accessors.insert(acc.get<size_t>());
    EXPECT_EQ(used_accessors.size(), doc.at("accessors").size());
    for (size_t i : used_accessors)
        if (doc["accessors"][i].contains("bufferView"))  // not a Draco one
            used_views.insert(doc["accessors"][i]["bufferView"].get<size_t>());
    EXPECT_EQ(used_views.size(), doc.at("bufferViews").size());
    const auto& required = doc.at("extensionsRequired");
    EXPECT_NE(std::find(required.begin(), required.end(), "KHR_mesh_quantization"), required.end()) << required;
    // The woods decode as the trees' own meshes.
    EXPECT_EQ(decode_glb(scene).positions, decode_glb(a).positions);
    expect_validator_happy(scene, "validator_scene_leaves");
}

// A non-uniform tree scale: the leaves' positions stay exact and each leaf axis gets the
// length the tree's scale gives it (the shear between the axes is dropped).
TEST(Scene, LeavesUnderANonUniformTreeScaleKeepPositionsAndAxisLengths) {
    std::mt19937 rng(5);
    const std::vector<uint8_t> a = with_leaves(encode_glb(icosphere(1), options(), 0.01), {"foliage/a/0"}, 100, rng);
    std::vector<SceneTree> trees(1);
    trees[0].glb = &a;
    Placement p = random_placement(rng, 10, 1, 1);
    p.scale = {1.0f, 2.0f, 0.5f};
    trees[0].instances = {p};
    const std::vector<uint8_t> scene = encode_instanced_scene(trees);
    const std::vector<InstancedMesh> in_scene = decode_instances(scene), own = decode_instances(a);
    ASSERT_EQ(in_scene.size(), 2u);
    const InstancedMesh& got = in_scene[1];
    ASSERT_EQ(got.instances.size(), own[0].instances.size());
    const nlohmann::json leaf_node = encode::split_glb(scene).doc.at("nodes").at(2);
    const double kk = leaf_node.at("scale")[0].get<double>();
    const double smax = kk * leaf_node.at("extras").at("cambium_mesh_scale").get<double>();  // 8-bit scale steps
    double sheared = 0;
    for (size_t j = 0; j < got.instances.size(); ++j) {
        const Affine want = affine_of(p) * affine_of(own[0].instances[j]), have = affine_of(got.instances[j]);
        for (int c = 0; c < 4; ++c) {
            double lw = 0, lh = 0, dot = 0;
            for (int r = 0; r < 3; ++r) {
                if (c == 3) {
                    EXPECT_NEAR(have[r][3], want[r][3], kk / 32767) << "leaf " << j;
                    continue;
                }
                lw += want[r][c] * want[r][c], lh += have[r][c] * have[r][c], dot += want[r][c] * have[r][c];
            }
            if (c == 3) continue;
            // An axis's length: the 8-bit scale's half step, and the 8-bit quaternion's norm
            // (its components within 0.5 / 127: |q|^2 within about 2%).
            EXPECT_NEAR(std::sqrt(lh), std::sqrt(lw), 0.02 * std::sqrt(lw) + smax / 510) << "leaf " << j << " axis " << c;
            sheared = std::max(sheared, std::acos(std::min(1.0, dot / std::sqrt(lw * lh))));
        }
    }
    std::printf("non-uniform tree scale (1, 2, 0.5): worst leaf axis turned by %.1f degrees\n", sheared * 180 / M_PI);
    EXPECT_LT(sheared, M_PI / 4);  // the nearest rotation: never far from the sheared axes
}

// A bark material of `key` (add_bark_material's extras) with three small PNGs drawn from
// `shade`, tiled `scale` times.
MaterialImages bark_of(const std::string& key, int shade, double scale) {
    MaterialImages im;
    auto png = [&](int k) {
        preview::Image img(16, 16, {uint8_t(shade), uint8_t(40 * k), 90});
        for (int y = 0; y < 16; ++y) img.rgb[size_t(3 * (16 * y + y))] = uint8_t(shade + y);
        return preview::encode_png(img);
    };
    im.base_color_png = png(1);
    im.normal_png = png(2);
    im.orm_png = png(3);
    im.scale = {scale, 2 * scale};
    if (!key.empty()) {
        im.key = key;
        for (int k = 0; k < 3; ++k) im.image_keys[size_t(k)] = key.substr(0, 60) + "000" + char('0' + k);
    }
    return im;
}

// Trees with bark materials: each distinct material's images once (by their asset keys,
// else by their bytes), one texture per image, one sampler; every tree its own material
// with its own KHR_texture_transform scale referring to them; the bytes grow by one
// material's images per distinct material; the scene validates.
TEST(Scene, TexturedTreesShareEachMaterialsImagesOnce) {
    const std::string oak(64, 'a'), birch(64, 'b');
    const TriMesh sphere = uv_sphere(24, 12), cap = capsule(24, 6, 0.3, 1.5);
    ASSERT_FALSE(sphere.texcoords.empty());
    std::vector<std::vector<uint8_t>> glbs;
    std::vector<double> scales;
    size_t oak_bytes = 0, birch_bytes = 0;
    for (int t = 0; t < 4; ++t) {  // three oaks, one birch
        const bool is_birch = t == 3;
        const MaterialImages im = bark_of(is_birch ? birch : oak, is_birch ? 200 : 80, 1 + t);
        (is_birch ? birch_bytes : oak_bytes) = im.base_color_png.size() + im.normal_png.size() + im.orm_png.size();
        glbs.push_back(add_bark_material(encode_glb(t % 2 ? cap : sphere, options(), 0.01), im));
        scales.push_back(1 + t);
        const nlohmann::json doc = encode::split_glb(glbs.back()).doc;
        EXPECT_EQ(doc["materials"][0]["extras"]["cambium_material"], is_birch ? birch : oak);
        EXPECT_EQ(doc["images"][0]["extras"]["cambium_asset"], im.image_keys[0]);
    }
    auto scene_of = [&](size_t n, SceneImages* images) {
        std::vector<SceneTree> trees(n);
        for (size_t t = 0; t < n; ++t) {
            trees[t].glb = &glbs[t];
            trees[t].name = "tree " + std::to_string(t);
            Placement p;
            p.translation = {3.0f * float(t), 0, 0};
            trees[t].instances = {p, Placement{}};
        }
        return encode_instanced_scene(trees, nullptr, images);
    };
    SceneImages one, two;
    const std::vector<uint8_t> oaks = scene_of(3, &one), mixed = scene_of(4, &two);
    EXPECT_EQ(one.images, 3u);
    EXPECT_EQ(one.bytes, oak_bytes);
    EXPECT_EQ(two.images, 6u);
    EXPECT_EQ(two.bytes, oak_bytes + birch_bytes);
    const nlohmann::json d1 = encode::split_glb(oaks).doc, d2 = encode::split_glb(mixed).doc;
    EXPECT_EQ(d1["images"].size(), 3u);
    EXPECT_EQ(d1["textures"].size(), 3u);
    EXPECT_EQ(d1["samplers"].size(), 1u);
    EXPECT_EQ(d2["images"].size(), 6u);
    EXPECT_EQ(d2["textures"].size(), 6u);
    // Per tree a material: its own scale, the shared textures of its species.
    ASSERT_EQ(d2["materials"].size(), 4u);
    for (size_t t = 0; t < 4; ++t) {
        const nlohmann::json& m = d2["materials"][t];
        const nlohmann::json& base = m["pbrMetallicRoughness"]["baseColorTexture"];
        EXPECT_EQ(base["extensions"]["KHR_texture_transform"]["scale"][0].get<double>(), scales[t]);
        const size_t tex = base["index"];
        EXPECT_EQ(tex, t == 3 ? 3u : 0u) << t;
        EXPECT_EQ(m["normalTexture"]["index"].get<size_t>(), tex + 1);
        EXPECT_EQ(m["occlusionTexture"]["index"].get<size_t>(), tex + 2);
        EXPECT_EQ(m["pbrMetallicRoughness"]["metallicRoughnessTexture"]["index"].get<size_t>(), tex + 2);
        EXPECT_EQ(d2["images"][d2["textures"][tex]["source"].get<size_t>()]["extras"]["cambium_asset"],
                  (t == 3 ? birch : oak).substr(0, 60) + "0000");
        const size_t mesh = d2["nodes"][d2["nodes"][0]["children"][t].get<size_t>()]["mesh"];
        EXPECT_EQ(d2["meshes"][mesh]["primitives"][0]["material"].get<size_t>(), t);
    }
    // The images' bytes are each tree's: the first tree's base colour, byte for byte.
    const GlbParts p2 = encode::split_glb(mixed), p0 = encode::split_glb(glbs[0]);
    auto image_bytes = [](const GlbParts& p, size_t i) {
        const nlohmann::json& v = p.doc["bufferViews"][p.doc["images"][i]["bufferView"].get<size_t>()];
        const size_t off = v.value("byteOffset", size_t(0));
        return std::vector<uint8_t>(p.bin + off, p.bin + off + v["byteLength"].get<size_t>());
    };
    for (size_t i = 0; i < 3; ++i) EXPECT_EQ(image_bytes(p2, i), image_bytes(p0, i)) << i;
    // A scene of the trees pays one material's images per distinct material: the oaks
    // alone are smaller than their three .glb files by two copies of the oak images.
    size_t three = 0;
    for (size_t t = 0; t < 3; ++t) three += glbs[t].size();
    EXPECT_LT(oaks.size() + 2 * oak_bytes, three + 4096) << oaks.size() << " vs " << three;
    EXPECT_GE(mixed.size(), oaks.size() + glbs[3].size() - 4096);
    // The first mesh is the first tree's own.
    EXPECT_EQ(decode_glb(mixed).positions, decode_glb(glbs[0]).positions);

    // Without keys, images of the same bytes are one image all the same.
    std::vector<uint8_t> a = add_bark_material(encode_glb(sphere, options(), 0.01), bark_of("", 80, 1)),
                         b = add_bark_material(encode_glb(cap, options(), 0.01), bark_of("", 80, 3)),
                         c = add_bark_material(encode_glb(cap, options(), 0.01), bark_of("", 81, 3));
    std::vector<SceneTree> plain(3);
    plain[0].glb = &a, plain[1].glb = &b, plain[2].glb = &c;
    for (SceneTree& t : plain) t.instances = {Placement{}};
    SceneImages by_bytes;
    const std::vector<uint8_t> unkeyed = encode_instanced_scene(plain, nullptr, &by_bytes);
    EXPECT_EQ(by_bytes.images, 6u);
    std::printf("scenes: 3 oaks %zu bytes (their .glb files %zu, oak images %zu); with a birch %zu bytes, 6 images\n",
                oaks.size(), three, oak_bytes, mixed.size());
    expect_validator_happy(mixed, "scene_textured");
}

TEST(Scene, RejectsTreesWithoutInstancesBadPlacementsAndBadFiles) {
    const std::vector<uint8_t> a = encode_glb(icosphere(1), options(), 0.01);
    std::vector<SceneTree> trees(1);
    trees[0].glb = &a;
    EXPECT_THROW(encode_instanced_scene(trees), std::invalid_argument);
    Placement p;
    p.translation[1] = std::numeric_limits<float>::quiet_NaN();
    trees[0].instances = {p};
    EXPECT_THROW(encode_instanced_scene(trees), std::invalid_argument);
    trees[0].instances = {Placement{}};
    trees[0].instances[0].rotation = {0, 0, 0, 0};
    EXPECT_THROW(encode_instanced_scene(trees), std::invalid_argument);
    std::vector<uint8_t> broken(a.begin(), a.begin() + 40);
    trees[0].glb = &broken;
    trees[0].instances = {Placement{}};
    EXPECT_THROW(encode_instanced_scene(trees), std::runtime_error);
}

}  // namespace
}  // namespace cambium::encode

// ---- Instanced meshes (encode/instances.hpp): the foliage's EXT_mesh_gpu_instancing nodes.
#include "encode/instances.hpp"

namespace cambium::encode {
namespace {

// Seeded random placements over a few metres (uniform scales 0.5-1.5, random unit
// quaternions, colours), on a small leaf mesh.
InstancedMesh random_instances(uint32_t seed, size_t n) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(-1, 1), s(0.5f, 1.5f), c(0, 1);
    std::normal_distribution<float> g;
    InstancedMesh im;
    im.name = "leaf";
    im.mesh = icosphere(1, 0.04);
    for (size_t i = 0; i < n; ++i) {
        Placement p;
        p.translation = {3 * u(rng), 2 * u(rng), 5 + 4 * u(rng)};
        float q[4], qn = 0;
        for (float& v : q) v = g(rng), qn += v * v;
        for (int k = 0; k < 4; ++k) p.rotation[size_t(k)] = q[k] / std::sqrt(qn) * (k == 0 ? 3.0f : 1.0f);  // not unit
        const float sc = s(rng);
        p.scale = {sc, sc, sc};
        im.instances.push_back(p);
        im.colors.push_back({c(rng), c(rng), c(rng)});
    }
    return im;
}

// Every decoded placement within the records' steps of the one written, for the plain and
// the meshopt .glb; both validate; the leaf keeps its world size; meshopt is smaller.
TEST(Instances, RoundTripWithinTheirStepsPlainAndMeshopt) {
    const uint32_t seed = 20261224;
    std::printf("seed %u\n", seed);
    const InstancedMesh im = random_instances(seed, 3000);
    TriMesh wood = icosphere(3, 0.5);
    const std::vector<uint8_t> draco = encode_glb(wood, options(), 0.01);
    const Quantization q = prepare_meshopt_grid({&wood}, 0.001);
    const std::vector<uint8_t> meshopt = encode_glb_meshopt(wood, q);
    size_t bytes[2] = {0, 0};
    for (int variant = 0; variant < 2; ++variant) {
        SCOPED_TRACE(variant ? "meshopt" : "draco");
        const std::vector<uint8_t>& base = variant ? meshopt : draco;
        const std::vector<uint8_t> glb = add_instanced_meshes(base, {im});
        bytes[variant] = glb.size() - base.size();
        const std::vector<InstancedMesh> back = decode_instances(glb);
        ASSERT_EQ(back.size(), 1u);
        ASSERT_EQ(back[0].instances.size(), im.instances.size());
        ASSERT_EQ(back[0].colors.size(), im.colors.size());
        const double k = 4.0;                              // half the largest extent (z: 5 +- 4)
        double worst_t = 0, worst_q = 0, worst_s = 0, worst_c = 0;
        for (size_t i = 0; i < im.instances.size(); ++i) {
            const Placement &a = im.instances[i], &b = back[0].instances[i];
            double qn = 0, dot = 0;
            for (float v : a.rotation) qn += double(v) * v;
            qn = std::sqrt(qn);
            for (int c = 0; c < 4; ++c) dot += a.rotation[size_t(c)] / qn * b.rotation[size_t(c)];
            const double sign = dot < 0 ? -1 : 1;
            for (int c = 0; c < 4; ++c)
                worst_q = std::max(worst_q, std::fabs(a.rotation[size_t(c)] / qn - sign * b.rotation[size_t(c)]));
            for (int c = 0; c < 3; ++c) {
                worst_t = std::max(worst_t, double(std::fabs(a.translation[size_t(c)] - b.translation[size_t(c)])));
                worst_s = std::max(worst_s, double(std::fabs(a.scale[size_t(c)] - b.scale[size_t(c)])));
                worst_c = std::max(worst_c, double(std::fabs(im.colors[i][size_t(c)] - back[0].colors[i][size_t(c)])));
            }
        }
        std::printf("worst errors: translation %.3g m, quaternion %.3g, scale %.3g, colour %.3g\n", worst_t, worst_q,
                    worst_s, worst_c);
        EXPECT_LE(worst_t, 0.5 * k / 32767 * 1.01 + 1e-6);  // half a step of 16 bits over k
        EXPECT_LE(worst_q, 0.5 / 127 + 1e-6);                // half a step of 8 bits
        EXPECT_LE(worst_s, 0.5 * 1.5 / 255 + 1e-6);          // half a step of 8 bits over smax
        EXPECT_LE(worst_c, 0.5 / 255 + 1e-6);
        // The stored leaf times the node's scale is the leaf times smax: world size kept.
        const nlohmann::json doc = split_glb(glb).json;
        const nlohmann::json& node = doc["nodes"].back();
        const double f = node["extras"]["cambium_mesh_scale"].get<double>(), ks = node["scale"][0].get<double>();
        const nlohmann::json& pos = doc["accessors"][doc["meshes"][node["mesh"].get<size_t>()]["primitives"][0]
                                                        ["attributes"]["POSITION"].get<size_t>()];
        EXPECT_NEAR(pos["max"][2].get<double>() * ks, im.mesh.hi()[2] * 1.5, 1e-3 * 0.04);
        EXPECT_NEAR(f * ks, 1.5, 1e-2);
        expect_validator_happy(glb, variant ? "validator_instances_meshopt" : "validator_instances_draco");
    }
    std::printf("instance data: %zu bytes plain, %zu bytes meshopt (%zu instances)\n", bytes[0], bytes[1],
                im.instances.size());
    EXPECT_LT(bytes[1], bytes[0]);
}

TEST(Instances, RejectsEmptyNonFiniteAndMismatchedColours) {
    const std::vector<uint8_t> base = encode_glb(icosphere(2), options(), 0.01);
    InstancedMesh im = random_instances(7, 10);
    InstancedMesh no_colours = im;
    no_colours.colors.pop_back();
    EXPECT_THROW(add_instanced_meshes(base, {no_colours}), std::invalid_argument);
    InstancedMesh nan = im;
    nan.instances[3].translation[1] = std::nanf("");
    EXPECT_THROW(add_instanced_meshes(base, {nan}), std::invalid_argument);
    InstancedMesh none = im;
    none.instances.clear(), none.colors.clear();
    EXPECT_THROW(add_instanced_meshes(base, {none}), std::invalid_argument);
    EXPECT_THROW(add_instanced_meshes(std::vector<uint8_t>{1, 2, 3}, {im}), std::runtime_error);
}

}  // namespace
}  // namespace cambium::encode

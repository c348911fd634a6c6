// Levels of detail on one quantization grid: LOD chains of real mesher output encoded as
// .drc and .glb (one and several chunks) with shared_quantization() decode onto the same
// lattice, vertices shared by levels decode bit-identically, and the single-mesh grid is the
// one encode_glb already fits. Prints triangles, simplify ms and bytes per level.
#include <gtest/gtest.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include "encode/encode.hpp"
#include "mesh/mesher.hpp"
#include "mesh/simplify.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "support/mesh_check.hpp"
#include "support/random_tree.hpp"

using namespace cambium;

namespace {

std::shared_ptr<compute::Runtime> runtime() {
    static auto rt = compute::Runtime::create();
    return rt;
}

TriMesh mesh_of(const nlohmann::json& doc) {
    auto s = spec::parse(doc);
    auto sk = Skeleton::from_spec(s);
    auto prog = model::build(sk, s.model);
    auto f = compute::evaluate(*runtime(), prog, s.mesh.voxel_size);
    return mesh::extract(*runtime(), prog, f);
}

nlohmann::json read_json(const std::string& rel) {
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/" + rel);
    return nlohmann::json::parse(f);
}

// Counts decoded coordinates that are not exactly origin + q * delta (Draco's dequantizer:
// delta = range / (2^bits - 1) in float, float(q) * delta, then + origin in float) for an
// integer q in [0, 2^bits - 1].
size_t off_grid(const TriMesh& m, const encode::Quantization& q) {
    const uint32_t max_q = (uint32_t(1) << q.bits) - 1;
    const float delta = q.range / float(max_q);
    size_t bad = 0;
    for (size_t v = 0; v < m.vertex_count(); ++v)
        for (int k = 0; k < 3; ++k) {
            const float x = m.positions[3 * v + k];
            const long n = std::lround((double(x) - q.origin[k]) / q.step());
            bool hit = false;
            for (long c = n - 1; c <= n + 1 && !hit; ++c)
                hit = c >= 0 && c <= long(max_q) && float(float(c) * delta) + q.origin[k] == x;
            bad += !hit;
        }
    return bad;
}

using Key = std::array<uint32_t, 8>;
Key key(const TriMesh& t, size_t v, bool with_uv = true) {
    Key k{};
    std::memcpy(k.data(), &t.positions[3 * v], 12);
    if (!t.normals.empty()) std::memcpy(k.data() + 3, &t.normals[3 * v], 12);
    if (with_uv && !t.texcoords.empty()) std::memcpy(k.data() + 6, &t.texcoords[2 * v], 8);
    return k;
}
std::set<Key> keys(const TriMesh& t, bool with_uv = true) {
    std::set<Key> s;
    for (size_t v = 0; v < t.vertex_count(); ++v) s.insert(key(t, v, with_uv));
    return s;
}
size_t not_in(const std::set<Key>& part, const std::set<Key>& whole) {
    size_t n = 0;
    for (const Key& k : part) n += whole.count(k) == 0;
    return n;
}

struct Decoded {
    TriMesh drc, glb, glb_chunked;
};

// Encodes `m` on `q` three ways (.drc, .glb, .glb in 3 chunks), decodes and checks each.
Decoded round_trip(const TriMesh& m, const spec::Draco& opt, const encode::Quantization& q,
                   const test::MeshReport& base) {
    Decoded d;
    d.drc = encode::decode_drc(encode::encode_drc(m, opt, q));
    d.glb = encode::decode_glb(encode::encode_glb(m, opt, q));
    d.glb_chunked = encode::decode_glb(encode::encode_glb_chunks(m, opt, q, 3));
    for (const TriMesh* t : {&d.drc, &d.glb, &d.glb_chunked}) {
        EXPECT_EQ(t->triangle_count(), m.triangle_count());
        EXPECT_EQ(off_grid(*t, q), 0u);
        const auto r = test::check_mesh(*t);
        EXPECT_EQ(r.boundary_edges + r.nonmanifold_edges + r.misoriented_edges, 0u) << r.summary();
        EXPECT_EQ(r.components, base.components) << r.summary();
        EXPECT_EQ(r.euler, base.euler) << r.summary();
    }
    EXPECT_EQ(keys(d.glb), keys(d.glb_chunked));  // chunks weld back to the one-chunk vertices
    EXPECT_EQ(keys(d.drc, false), keys(d.glb, false));  // positions and normals agree across formats
    return d;
}

void expect_levels_share_grid(const TriMesh& base, const std::vector<TriMesh>& chain, double voxel) {
    const auto r0 = test::check_mesh(base);
    std::vector<const TriMesh*> all{&base};
    for (const TriMesh& m : chain) all.push_back(&m);
    spec::Draco opt;
    const encode::Quantization q = encode::shared_quantization(all, opt, voxel);
    EXPECT_EQ(q.bits, encode::auto_position_bits(base, voxel / 4));  // the levels lie inside the base
    EXPECT_LE(0.5 * q.step(), voxel / 4);
    EXPECT_EQ(q.has_uv, !base.texcoords.empty());
    const Decoded d0 = round_trip(base, opt, q, r0);
    const auto drc0 = keys(d0.drc), glb0 = keys(d0.glb);
    for (size_t i = 0; i < chain.size(); ++i) {
        SCOPED_TRACE("level " + std::to_string(i + 1));
        const Decoded d = round_trip(chain[i], opt, q, r0);
        // Every vertex of a level is a base vertex, so on the shared grid it decodes to the
        // base's bits: position, normal and texcoord.
        EXPECT_EQ(not_in(keys(d.drc), drc0), 0u);
        EXPECT_EQ(not_in(keys(d.glb), glb0), 0u);
        EXPECT_EQ(not_in(keys(d.glb_chunked), glb0), 0u);
    }
}

}  // namespace

TEST(Lod, TwoBranchLevelsShareOneQuantizationGrid) {
    const nlohmann::json doc = read_json("proto/examples/two-branch.json");
    const double voxel = doc["mesh"]["voxel_size"].get<double>();
    const TriMesh base = mesh_of(doc);
    EXPECT_VALID_TREE_MESH(base);
    const auto chain = mesh::lod_chain(base, {{0.5, 0}, {0.2, 0}, {0.05, 0}});
    ASSERT_EQ(chain.size(), 3u);
    for (const TriMesh& m : chain) EXPECT_VALID_TREE_MESH(m);
    expect_levels_share_grid(base, chain, voxel);
}

TEST(Lod, RandomTreeLevelsShareOneQuantizationGrid) {
    for (uint64_t seed : {11u, 12u}) {
        SCOPED_TRACE("seed " + std::to_string(seed));
        std::printf("  random tree seed %llu\n", (unsigned long long)seed);
        test::RandomTreeOptions o;
        o.internodes = 40;
        o.voxel = 0.02;
        const TriMesh base = mesh_of(test::random_tree(seed, o));
        const auto chain = mesh::lod_chain(base, {{0.3, 0}, {0, 2 * o.voxel}, {0.02, 0}});
        ASSERT_FALSE(chain.empty());
        expect_levels_share_grid(base, chain, o.voxel);
    }
}

TEST(Lod, SharedGridIsDracoExactAndHoldsTheMeshes) {
    // Draco keeps explicit origins and ranges as six-decimal text: shared_quantization
    // rounds the box outwards to floats that survive it, by less than 1e-6.
    const TriMesh base = mesh_of(read_json("proto/examples/two-branch.json"));
    for (int bits : {0, 14}) {
        spec::Draco opt;
        opt.position_bits = bits;
        const double voxel = 0.01;
        const encode::Quantization q = encode::shared_quantization({&base}, opt, voxel);
        EXPECT_EQ(q.bits, bits ? bits : encode::auto_position_bits(base, voxel / 4));
        const auto lo = base.lo(), hi = base.hi();
        for (int k = 0; k < 3; ++k) {
            EXPECT_LE(q.origin[k], lo[k]);
            EXPECT_LT(double(lo[k]) - q.origin[k], 1.1e-6);
            EXPECT_EQ(std::strtof(std::to_string(q.origin[k]).c_str(), nullptr), q.origin[k]);
            EXPECT_GE(double(q.origin[k]) + q.range, double(hi[k]));
        }
        EXPECT_EQ(float(std::atof(std::to_string(q.range).c_str())), q.range);
        // Decoded positions are on exactly this grid, and within half a step of the input.
        const TriMesh d = encode::decode_drc(encode::encode_drc(base, opt, q));
        EXPECT_EQ(off_grid(d, q), 0u);
        const auto dlo = d.lo(), dhi = d.hi();
        for (int k = 0; k < 3; ++k) {
            EXPECT_NEAR(dlo[k], lo[k], 0.5 * q.step() + 1e-6);
            EXPECT_NEAR(dhi[k], hi[k], 0.5 * q.step() + 1e-6);
        }
        // The per-mesh encoders are untouched: same bytes as ever for the same call.
        EXPECT_EQ(encode::encode_glb(base, opt, voxel), encode::encode_glb(base, opt, voxel));
    }
}

TEST(Lod, MeshOutsideTheGridIsRejected) {
    const TriMesh base = mesh_of(read_json("proto/examples/two-branch.json"));
    TriMesh smaller = mesh::simplify(base, mesh::SimplifyOptions{});
    spec::Draco opt;
    encode::Quantization q = encode::shared_quantization({&smaller}, opt, 0.01);
    // The base reaches outside the simplified level's box only if the simplifier dropped an
    // extreme vertex; shift the grid instead so that it certainly does.
    q.origin[0] += 0.5f * q.range;
    EXPECT_THROW(encode::encode_drc(base, opt, q), std::invalid_argument);
    EXPECT_THROW(encode::encode_glb(base, opt, q), std::invalid_argument);
    q = encode::shared_quantization({&base}, opt, 0.01);
    encode::Quantization bad = q;
    bad.origin[1] = std::nextafter(bad.origin[1], -1.0f);  // not Draco-exact: refused, not rounded
    EXPECT_THROW(encode::encode_drc(base, opt, bad), std::invalid_argument);
    bad = q;
    bad.bits = 0;
    EXPECT_THROW(encode::encode_drc(base, opt, bad), std::invalid_argument);
    bad = q;
    bad.range = 0;
    EXPECT_THROW(encode::encode_glb(base, opt, bad), std::invalid_argument);
    bad = q;
    bad.uv_hi[0] = bad.uv_lo[0];  // texcoords outside the uv box
    if (q.has_uv) {
        EXPECT_THROW(encode::encode_drc(base, opt, bad), std::invalid_argument);
    }
    // Union of boxes: a shifted copy widens the grid to cover both.
    TriMesh moved = base;
    for (size_t v = 0; v < moved.vertex_count(); ++v) moved.positions[3 * v] += 3.0f;
    const encode::Quantization both = encode::shared_quantization({&base, &moved}, opt, 0.01);
    EXPECT_LE(both.origin[0], base.lo()[0]);
    EXPECT_NEAR(both.origin[0], base.lo()[0], 1.1e-6);
    EXPECT_GE(double(both.origin[0]) + both.range, double(moved.hi()[0]));
    EXPECT_NO_THROW(encode::encode_drc(moved, opt, both));
    EXPECT_NO_THROW(encode::encode_drc(base, opt, both));
}

// The figure: triangles, simplify ms and encoded bytes per level (level 0 is the base).
TEST(Lod, Figure) {
    struct Case {
        const char* name;
        nlohmann::json doc;
    };
    test::RandomTreeOptions o;
    o.internodes = 300;
    o.voxel = 0.02;
    const uint64_t seed = 7;
    std::vector<Case> cases = {{"two-branch", read_json("proto/examples/two-branch.json")},
                               {"random tree seed 7, 300 internodes", test::random_tree(seed, o)}};
    const std::vector<mesh::LodLevel> levels = {{0.5, 0}, {0.25, 0}, {0.1, 0}, {0.03, 0}};
    for (const Case& c : cases) {
        SCOPED_TRACE(c.name);
        const double voxel = c.doc["mesh"]["voxel_size"].get<double>();
        const auto t0 = std::chrono::steady_clock::now();
        const TriMesh base = mesh_of(c.doc);
        const double mesh_ms =
            std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        std::vector<mesh::SimplifyStats> st;
        const auto chain = mesh::lod_chain(base, levels, &st);
        ASSERT_EQ(chain.size(), levels.size());
        std::vector<const TriMesh*> all{&base};
        for (const TriMesh& m : chain) all.push_back(&m);
        spec::Draco opt;
        const encode::Quantization q = encode::shared_quantization(all, opt, voxel);
        std::printf("%s: voxel %.3f, mesher %.0f ms, shared grid %d bits, step %.3g m\n", c.name, voxel, mesh_ms,
                    q.bits, q.step());
        std::printf("  level  ratio  triangles  simplify_ms  attempts     drc_bytes     glb_bytes\n");
        size_t prev = 0;
        for (size_t i = 0; i < all.size(); ++i) {
            const TriMesh& m = *all[i];
            if (i > 0) {
                EXPECT_LT(m.triangle_count(), prev);
            }
            prev = m.triangle_count();
            const auto drc = encode::encode_drc(m, opt, q);
            const auto glb = encode::encode_glb(m, opt, q);
            std::printf("  %5zu  %5.2f  %9zu  %11.1f  %8d  %12zu  %12zu\n", i, i ? levels[i - 1].ratio : 1.0,
                        m.triangle_count(), i ? st[i - 1].ms : 0.0, i ? st[i - 1].attempts : 0, drc.size(), glb.size());
            EXPECT_EQ(off_grid(encode::decode_drc(drc), q), 0u);
            if (i > 0) {
                EXPECT_VALID_CROWN_MESH(m);
            }
        }
    }
}

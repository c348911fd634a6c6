// Decoded answers of real mesher output: no degenerate triangle in the .drc, the Draco .glb
// (one and several chunks) or the meshopt .glb, each still closed and manifold; levels of
// detail welded on one grid keep it crack-free; the meshopt .glb decodes to the triangles of
// the mesh it encodes (on its 16-bit grid) and passes the Khronos validator. Prints the
// degenerate count before welding, the bits and the bytes.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include <sys/wait.h>

#include <meshoptimizer.h>

#include "encode/encode.hpp"
#include "encode/scene.hpp"
#include "mesh/mesher.hpp"
#include "mesh/simplify.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "support/mesh_check.hpp"
#include "support/random_tree.hpp"

using namespace cambium;
namespace fs = std::filesystem;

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

// A random tree of 150 internodes at voxel 0.01: ~100 k triangles of real mesher output.
const TriMesh& tree() {
    static const TriMesh m = [] {
        test::RandomTreeOptions o;
        o.internodes = 150;
        o.voxel = 0.01;
        return mesh_of(test::random_tree(21, o));
    }();
    return m;
}
constexpr double kVoxel = 0.01;

void expect_clean(const TriMesh& decoded, const char* what) {
    SCOPED_TRACE(what);
    const test::MeshReport r = test::check_mesh(decoded);
    EXPECT_EQ(r.degenerate_triangles, 0u) << r.summary();
    EXPECT_TRUE(test::is_valid_solid_any_genus(r)) << r.summary();
}

// Triangles as sorted-rotation triples of grid points: the geometry a decoder shows, free
// of vertex and triangle order.
using GridTri = std::array<uint32_t, 9>;
std::multiset<GridTri> grid_triangles(const TriMesh& m, const std::vector<uint32_t>& g) {
    std::multiset<GridTri> out;
    for (size_t t = 0; t < m.triangle_count(); ++t) {
        std::array<std::array<uint32_t, 3>, 3> c;
        for (int k = 0; k < 3; ++k)
            for (int j = 0; j < 3; ++j) c[k][j] = g[3 * size_t(m.indices[3 * t + k]) + j];
        const int first = int(std::min_element(c.begin(), c.end()) - c.begin());  // rotation keeps winding
        GridTri key;
        for (int k = 0; k < 3; ++k)
            for (int j = 0; j < 3; ++j) key[3 * k + j] = c[(first + k) % 3][j];
        out.insert(key);
    }
    return out;
}

// Grid points of decoded positions x = origin + step * q (float): q recovered by rounding.
std::vector<uint32_t> recovered_grid(const TriMesh& m, const encode::Quantization& q, double* worst) {
    std::vector<uint32_t> g(m.positions.size());
    *worst = 0;
    for (size_t i = 0; i < g.size(); ++i) {
        const double c = (double(m.positions[i]) - q.origin[i % 3]) / q.step();
        g[i] = uint32_t(std::lround(c));
        *worst = std::max(*worst, std::abs(c - std::round(c)) * q.step());
    }
    return g;
}

std::string validate(const std::vector<uint8_t>& glb, const std::string& name, int* status) {
    const fs::path dir = fs::path(CAMBIUM_BINARY_DIR) / "test-output" / "grid";
    fs::create_directories(dir);
    const fs::path path = dir / (name + ".glb"), log = dir / (name + ".log");
    std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(glb.data()), std::streamsize(glb.size()));
    const std::string cmd = "node '" CAMBIUM_VALIDATE_GLTF_SCRIPT "' '" + path.string() + "' > '" + log.string() + "' 2>&1";
    const int rc = std::system(cmd.c_str());
    *status = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
    std::ifstream in(log);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

}  // namespace

// The mesher's dual vertices of neighbouring voxels can share a cell of the voxel / 4 grid:
// without welding the decoded mesh has zero-area triangles.
TEST(Grid, RawMesherOutputCollapsesOnTheDracoGrid) {
    const TriMesh& m = tree();
    EXPECT_TRUE(test::is_valid_solid_any_genus(test::check_mesh(m))) << test::check_mesh(m).summary();
    const encode::Quantization q = encode::shared_quantization({&m}, spec::Draco{}, kVoxel);
    const size_t flat = encode::degenerate_on_grid(m, q);
    std::printf("  %zu triangles, %zu degenerate on the %d-bit grid before welding\n", m.triangle_count(), flat, q.bits);
    EXPECT_GT(flat, 0u) << "the tree no longer exercises welding; pick a finer voxel or more internodes";
    // Encoded as given (the Quantization overload does not weld), the .drc decodes them.
    EXPECT_GT(test::check_mesh(encode::decode_drc(encode::encode_drc(m, spec::Draco{}, q))).degenerate_triangles, 0u);
}

TEST(Grid, DecodedDrcAndGlbHaveNoDegenerateTriangles) {
    const TriMesh& m = tree();
    const spec::Draco opt;
    const std::vector<uint8_t> drc = encode::encode_drc(m, opt, kVoxel), glb = encode::encode_glb(m, opt, kVoxel),
                               glb3 = encode::encode_glb_chunks(m, opt, kVoxel, 3);
    expect_clean(encode::decode_drc(drc), "drc");
    expect_clean(encode::decode_glb(glb), "glb");
    expect_clean(encode::decode_glb(glb3), "glb, 3 chunks");
    std::printf("  drc %zu bytes, glb %zu bytes\n", drc.size(), glb.size());
}

// What the engine does: weld in place, then encode on the returned grid; the counts it
// reports are the welded mesh's, and they are what decodes.
TEST(Grid, PreparedMeshEncodesExactlyAndStaysSolid) {
    TriMesh m = tree();
    size_t welded = 0;
    const encode::Quantization q = encode::prepare_draco_grid({&m}, spec::Draco{}, kVoxel, &welded);
    std::printf("  welded away %zu triangles, %d bits\n", welded, q.bits);
    EXPECT_GT(welded, 0u);
    EXPECT_EQ(encode::degenerate_on_grid(m, q), 0u);
    EXPECT_TRUE(test::is_valid_solid_any_genus(test::check_mesh(m))) << test::check_mesh(m).summary();
    const TriMesh d = encode::decode_drc(encode::encode_drc(m, spec::Draco{}, q));
    EXPECT_EQ(d.triangle_count(), m.triangle_count());
    expect_clean(d, "drc on the prepared grid");
}

// Explicit low bits are not refined: welding alone must still leave a solid.
TEST(Grid, ExplicitBitsWeldWithoutOpeningTheSurface) {
    TriMesh m = tree();
    spec::Draco opt;
    opt.position_bits = 9;
    const encode::Quantization q = encode::prepare_draco_grid({&m}, opt, kVoxel);
    EXPECT_EQ(q.bits, 9);
    const test::MeshReport r = test::check_mesh(m);
    EXPECT_EQ(r.boundary_edges + r.nonmanifold_edges + r.misoriented_edges + r.nonmanifold_vertices, 0u) << r.summary();
    std::printf("  9 bits: %zu triangles left, %zu flat\n", m.triangle_count(), encode::degenerate_on_grid(m, q));
}

// Levels welded together on one grid: each decodes without degenerate triangles, and every
// vertex of a level that is a base vertex still decodes to the base's bits (no cracks).
TEST(Grid, LevelsWeldedOnOneGridStayCrackFree) {
    TriMesh base = tree();
    std::vector<TriMesh> chain = mesh::lod_chain(base, {{0.5, 0}, {0.2, 0}});
    ASSERT_EQ(chain.size(), 2u);
    std::vector<TriMesh*> all{&base, &chain[0], &chain[1]};
    const encode::Quantization q = encode::prepare_draco_grid(all, spec::Draco{}, kVoxel);
    std::set<std::array<float, 3>> base_points;
    const TriMesh d0 = encode::decode_glb(encode::encode_glb(base, spec::Draco{}, q));
    expect_clean(d0, "base");
    for (size_t v = 0; v < d0.vertex_count(); ++v)
        base_points.insert({d0.positions[3 * v], d0.positions[3 * v + 1], d0.positions[3 * v + 2]});
    std::set<std::array<float, 3>> base_in;
    for (size_t v = 0; v < base.vertex_count(); ++v)
        base_in.insert({base.positions[3 * v], base.positions[3 * v + 1], base.positions[3 * v + 2]});
    for (size_t i = 0; i < chain.size(); ++i) {
        SCOPED_TRACE("level " + std::to_string(i + 1));
        const TriMesh d = encode::decode_glb(encode::encode_glb(chain[i], spec::Draco{}, q));
        expect_clean(d, "level");
        // Vertices of the level at a base vertex's float position decode onto the base's points.
        const std::vector<uint32_t> g = encode::grid_coordinates(chain[i], q);
        size_t shared = 0, off = 0;
        const TriMesh& L = chain[i];
        for (size_t v = 0; v < L.vertex_count(); ++v) {
            if (!base_in.count({L.positions[3 * v], L.positions[3 * v + 1], L.positions[3 * v + 2]})) continue;
            ++shared;
            const float delta = q.range / float((uint32_t(1) << q.bits) - 1);
            const std::array<float, 3> p = {float(g[3 * v]) * delta + q.origin[0], float(g[3 * v + 1]) * delta + q.origin[1],
                                            float(g[3 * v + 2]) * delta + q.origin[2]};
            off += base_points.count(p) == 0;
        }
        EXPECT_GT(shared, 0u);
        EXPECT_EQ(off, 0u) << "of " << shared << " shared vertices";
    }
}

// The meshopt .glb of the real tree: the Draco path's grid in uint16 (voxel / 4 holds), no degenerate triangle,
// the same triangles on the grid as the mesh it encodes, positions within the quantization
// step, and the validator's approval.
TEST(Meshopt, DecodesToTheTrianglesItEncodes) {
    TriMesh m = tree();
    const encode::Quantization q = encode::prepare_meshopt_grid({&m}, kVoxel / 4);
    ASSERT_GT(q.bits, 0);
    ASSERT_LE(q.bits, 16);
    EXPECT_EQ(q.bits, encode::shared_quantization({&tree()}, kVoxel / 4).bits);  // nothing left flat to refine
    EXPECT_LE(0.5 * q.step(), kVoxel / 4);
    const std::vector<uint8_t> glb = encode::encode_glb_meshopt(m, q);
    const TriMesh d = encode::decode_glb(glb);
    expect_clean(d, "meshopt");
    ASSERT_EQ(d.triangle_count(), m.triangle_count());
    ASSERT_EQ(d.vertex_count(), m.vertex_count());
    EXPECT_LT(m.triangle_count(), tree().triangle_count());  // welded
    double worst = 0;
    const std::vector<uint32_t> gd = recovered_grid(d, q, &worst);
    EXPECT_LT(worst, 0.05 * q.step()) << "decoded positions are not origin + step * integer (float rounding aside)";
    EXPECT_TRUE(grid_triangles(d, gd) == grid_triangles(m, encode::grid_coordinates(m, q)));
    // Within the quantization step of the input, vertex for vertex (matched by grid point).
    const std::vector<uint32_t> gm = encode::grid_coordinates(m, q);
    double err = 0;
    for (size_t i = 0; i < m.positions.size(); ++i) {
        const double back = q.origin[i % 3] + double(gm[i]) * q.step();
        err = std::max(err, std::abs(back - m.positions[i]));
    }
    EXPECT_LE(err, 0.5 * q.step() * 1.01);  // Draco's float quantizer rounds in float
    EXPECT_FALSE(d.normals.empty());
    EXPECT_EQ(d.texcoords.size(), 2 * d.vertex_count());
    std::printf("  meshopt glb %zu bytes (%zu triangles)\n", glb.size(), d.triangle_count());
    // The strip order the encoder writes (meshoptimizer's order for compression: smaller once
    // gzip'd) uses the vertex cache at most a quarter worse than meshoptimizer's cache order
    // of the same triangles (average cache miss ratio, 16-entry FIFO; 0.81 against 0.68 on
    // this tree), and better than the mesher's own order.
    auto acmr = [&](const std::vector<uint32_t>& idx) {
        return meshopt_analyzeVertexCache(idx.data(), idx.size(), d.vertex_count(), 16, 0, 0).acmr;
    };
    std::vector<uint32_t> cache_order(d.indices.size());
    meshopt_optimizeVertexCache(cache_order.data(), d.indices.data(), d.indices.size(), d.vertex_count());
    const float written = acmr(d.indices), best = acmr(cache_order), mesher = acmr(m.indices);
    std::printf("  ACMR: written %.3f, cache order %.3f, mesher order %.3f\n", written, best, mesher);
    EXPECT_LE(written, 1.25f * best);
    EXPECT_LT(written, mesher);

    const encode::GlbParts parts = encode::split_glb(glb);
    const auto& used = parts.doc.at("extensionsRequired");
    EXPECT_NE(std::find(used.begin(), used.end(), "EXT_meshopt_compression"), used.end());
    EXPECT_NE(std::find(used.begin(), used.end(), "KHR_mesh_quantization"), used.end());
    EXPECT_EQ(parts.doc.at("nodes").at(1).at("mesh"), 0);
    EXPECT_TRUE(parts.doc.at("nodes").at(0).contains("rotation"));
    // Chunks of at most 65,535 vertices with 16-bit indices (decoded bytes and GPU memory),
    // whose seams copy few vertices: decode_glb welded them back above.
    const auto& prims = parts.doc.at("meshes").at(0).at("primitives");
    EXPECT_GE(prims.size(), (m.vertex_count() + 65534) / 65535);
    size_t written_vertices = 0;
    for (const auto& prim : prims) {
        const auto& pos = parts.doc.at("accessors").at(prim.at("attributes").at("POSITION").get<size_t>());
        EXPECT_LE(pos.at("count").get<size_t>(), 65535u);
        written_vertices += pos.at("count").get<size_t>();
        EXPECT_EQ(parts.doc.at("accessors").at(prim.at("indices").get<size_t>()).at("componentType"), 5123);
    }
    std::printf("  %zu primitives, %zu vertices written for %zu (seam copies %.2f%%)\n", prims.size(),
                written_vertices, m.vertex_count(), 100.0 * (double(written_vertices) / double(m.vertex_count()) - 1));
    EXPECT_LT(double(written_vertices), 1.05 * double(m.vertex_count()));
    if (std::system("command -v node > /dev/null 2>&1") != 0) GTEST_SKIP() << "node not on PATH";
    int status = 0;
    const std::string log = validate(glb, "meshopt_tree", &status);
    if (status == 2) GTEST_SKIP() << "gltf-validator not installed: " << log;
    EXPECT_EQ(status, 0) << log;
    std::printf("%s", log.c_str());
}

// Float positions (a grid coarser than the error asked) decode bit-exactly; a forest scene of
// meshopt trees validates and its folded placements put the tree where the node did.
TEST(Meshopt, FloatPositionsAndScenes) {
    TriMesh m = tree();
    const encode::Quantization qf = encode::prepare_meshopt_grid({&m}, 1e-9);
    ASSERT_EQ(qf.bits, 0);
    const TriMesh d = encode::decode_glb(encode::encode_glb_meshopt(m, qf));
    ASSERT_EQ(d.vertex_count(), m.vertex_count());
    std::multiset<std::array<float, 3>> a, b;
    for (size_t v = 0; v < m.vertex_count(); ++v) {
        a.insert({m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]});
        b.insert({d.positions[3 * v], d.positions[3 * v + 1], d.positions[3 * v + 2]});
    }
    EXPECT_TRUE(a == b);
    expect_clean(d, "float meshopt");

    TriMesh m16 = tree();
    const encode::Quantization q = encode::prepare_meshopt_grid({&m16}, kVoxel / 4);
    const std::vector<uint8_t> tree_glb = encode::encode_glb_meshopt(m16, q);
    const std::vector<uint8_t> draco_glb = encode::encode_glb(tree(), spec::Draco{}, kVoxel);
    std::vector<encode::SceneTree> trees(2);
    trees[0].glb = &tree_glb;
    trees[0].name = "meshopt";
    encode::Placement p;
    p.translation = {4, 0, 0};
    p.rotation = {0, 0, float(std::sin(0.4)), float(std::cos(0.4))};
    p.scale = {2, 2, 2};
    trees[0].instances = {p, encode::Placement{}};
    trees[1].glb = &draco_glb;
    trees[1].name = "draco";
    trees[1].instances = {encode::Placement{}};
    const std::vector<uint8_t> scene = encode::encode_instanced_scene(trees);
    const encode::GlbParts parts = encode::split_glb(scene);
    ASSERT_EQ(parts.doc.at("buffers").size(), 2u);
    // Instance 1 (identity) of the meshopt tree: the folded placement is the dequantization.
    const auto& node = parts.doc.at("nodes").at(1);
    EXPECT_FALSE(node.contains("translation"));
    const auto& at = node.at("extensions").at("EXT_mesh_gpu_instancing").at("attributes");
    auto floats = [&](size_t accessor, size_t comps) {
        const auto& acc = parts.doc.at("accessors").at(accessor);
        const auto& view = parts.doc.at("bufferViews").at(acc.at("bufferView").get<size_t>());
        std::vector<float> v(acc.at("count").get<size_t>() * comps);
        std::memcpy(v.data(), parts.bin + view.value("byteOffset", size_t(0)), 4 * v.size());
        return v;
    };
    const std::vector<float> tr = floats(at.at("TRANSLATION"), 3), sc = floats(at.at("SCALE"), 3);
    for (int k = 0; k < 3; ++k) {
        EXPECT_FLOAT_EQ(tr[3 + k], q.origin[k]);
        EXPECT_FLOAT_EQ(sc[3 + k], float(q.step()));
        EXPECT_FLOAT_EQ(sc[k], float(2 * q.step()));
    }
    if (std::system("command -v node > /dev/null 2>&1") != 0) GTEST_SKIP() << "node not on PATH";
    int status = 0;
    const std::string log = validate(scene, "meshopt_scene", &status);
    if (status == 2) GTEST_SKIP() << "gltf-validator not installed: " << log;
    EXPECT_EQ(status, 0) << log;
    std::printf("%s", log.c_str());
}

// The species presets ask for the joint compensation ("joint_union": 2 in
// proto/species.json): at their own ridge junctions (where it replaces eq 3 at the joints
// without a PCM group) and at smooth junctions (every tip junction) no preset's wood has an
// inverted component (a closed cavity), meshed at the preset's own voxel.
TEST(Grid, SpeciesPresetsJointCompensationLeavesNoCavity) {
    for (const char* sp : {"quaking-aspen", "paper-birch", "red-alder", "sugar-maple", "white-oak", "eastern-redcedar",
                           "coast-redwood", "white-mulberry", "lombardy-poplar", "douglas-fir"})
        for (const char* junction : {"ridge", "smooth"}) {
            SCOPED_TRACE(std::string(sp) + ", " + junction);
            const nlohmann::json doc = {{"species", sp}, {"seed", 2}, {"model", {{"junction", junction}}}};
            ASSERT_EQ(spec::parse(doc).model.joint_union, 2.0);
            const test::MeshReport r = test::check_mesh(mesh_of(doc));
            std::printf("  %s seed 2, %s: %zu components, %zu inverted\n", sp, junction, r.components,
                        r.inverted_components);
            EXPECT_EQ(r.inverted_components, 0u) << r.summary();
        }
}

// Issue 27 part 3: the joint compensation ("joint_union" > 0) leaves no inside-out shell in
// the wood of the Grid tests' random tree (seed 21) and of seeds 1-3, 5-7 at the reaches
// that left them: with a weight falling radially from the branching point and faster than
// the members' fields, the returning summation fillet closed over the union's crease
// between two branches where their tubes part, and a grid sample below iso there was
// cut off from the outside (2 shells at 1 and 1 at 2 on seed 21, before the fix;
// docs/model.md, "Joint compensation"). Seed 4 is left out: a sample in the union's sharp
// crease between two branches, every neighbour inside one of them, leaves a one-sample
// shell at every reach (the limitation docs/model.md describes).
TEST(Grid, JointCompensationLeavesNoCavityOnTheRandomTrees) {
    for (uint64_t seed : {21, 1, 2, 3, 5, 6, 7})
        for (double ju : {1.0, 2.0}) {
            SCOPED_TRACE("random tree seed " + std::to_string(seed) + ", joint_union " + std::to_string(ju));
            test::RandomTreeOptions o;
            o.internodes = 150;
            o.voxel = 0.01;
            nlohmann::json doc = test::random_tree(seed, o);
            doc["model"]["joint_union"] = ju;
            const test::MeshReport r = test::check_mesh(mesh_of(doc));
            std::printf("  random tree seed %llu, joint_union %.0f: %zu components, %zu inverted\n",
                        (unsigned long long)seed, ju, r.components, r.inverted_components);
            EXPECT_EQ(r.inverted_components, 0u) << r.summary();
            EXPECT_TRUE(test::is_valid_solid_any_genus(r)) << r.summary();
        }
}

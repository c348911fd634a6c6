// Volume: the .vdb level set reads back with OpenVDB (C++ and Debian's python3-openvdb),
// has the right class, voxel size, background and sign, and its zero crossing agrees
// with the mesher's surface within a fraction of a voxel, for both field models.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <openvdb/io/Stream.h>
#include <openvdb/tools/GridOperators.h>
#include <openvdb/tools/Interpolation.h>
#include <openvdb/tools/MeshToVolume.h>

#include "engine/engine.hpp"
#include "mesh/mesher.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "support/mesh_check.hpp"
#include "volume/volume.hpp"

using namespace cambium;
using nlohmann::json;

namespace {

std::shared_ptr<compute::Runtime> runtime() {
    static auto rt = compute::Runtime::create();
    return rt;
}

json read_json(const std::string& rel) {
    std::ifstream f(std::string(CAMBIUM_SOURCE_DIR) + "/" + rel);
    return json::parse(f);
}

struct Built {
    spec::TreeSpec spec;
    model::FieldProgram prog;
    compute::SparseField field;
    TriMesh mesh;
    openvdb::FloatGrid::Ptr surface;
};

Built build(const json& doc, double half_width = 3) {
    Built b;
    b.spec = spec::parse(doc);
    const Skeleton sk = Skeleton::from_spec(b.spec);
    b.prog = model::build(sk, b.spec.model);
    b.field = compute::evaluate(*runtime(), b.prog, b.spec.mesh.voxel_size);
    b.mesh = mesh::extract(*runtime(), b.prog, b.field);
    b.surface = volume::level_set(b.field, half_width);
    return b;
}

// |distance| at the mesh's vertices (trilinear), in voxels: max and mean.
std::pair<double, double> zero_crossing_error(const Built& b) {
    openvdb::tools::GridSampler<openvdb::FloatGrid, openvdb::tools::BoxSampler> s(*b.surface);
    double mx = 0, sum = 0;
    const size_t n = b.mesh.vertex_count();
    for (size_t v = 0; v < n; ++v) {
        const float* p = b.mesh.positions.data() + 3 * v;
        const double d = std::fabs(s.wsSample(openvdb::Vec3R(p[0], p[1], p[2])));
        mx = std::max(mx, d);
        sum += d;
    }
    const double h = b.spec.mesh.voxel_size;
    return {mx / h, sum / double(n) / h};
}

// Against the exact signed distance to the mesh (OpenVDB meshToLevelSet, world-space
// points): |d - d_mesh|
// in voxels over the active voxels within `within` voxels of the surface: max, mean.
std::pair<double, double> distance_error(const Built& b, double within) {
    std::vector<openvdb::Vec3s> pts;
    std::vector<openvdb::Vec3I> tris;
    const double h = b.spec.mesh.voxel_size;
    for (size_t v = 0; v < b.mesh.vertex_count(); ++v)
        pts.emplace_back(b.mesh.positions[3 * v], b.mesh.positions[3 * v + 1], b.mesh.positions[3 * v + 2]);
    for (size_t t = 0; t < b.mesh.triangle_count(); ++t)
        tris.emplace_back(b.mesh.indices[3 * t], b.mesh.indices[3 * t + 1], b.mesh.indices[3 * t + 2]);
    const auto ref = openvdb::tools::meshToLevelSet<openvdb::FloatGrid>(b.surface->transform(), pts, tris, 4.0f);
    auto acc = ref->getConstAccessor();
    double mx = 0, sum = 0;
    size_t n = 0;
    for (auto it = b.surface->cbeginValueOn(); it; ++it) {
        if (std::fabs(*it) > within * h) continue;
        const double e = std::fabs(*it - acc.getValue(it.getCoord())) / h;
        mx = std::max(mx, e);
        sum += e;
        ++n;
    }
    return {mx, n ? sum / double(n) : 0};
}

struct GradStats {
    double mean = 0, off = 0;  // mean |grad d|, fraction with | |grad d| - 1 | > 0.3
};
// On the active voxels within one voxel of the surface.
GradStats grad_stats(const Built& b) {
    openvdb::tools::Gradient<openvdb::FloatGrid> grad(*b.surface);
    const auto gmag = openvdb::tools::magnitude(*grad.process());
    double sum = 0;
    size_t n = 0, far = 0;
    auto acc = b.surface->getConstAccessor();
    for (auto it = gmag->cbeginValueOn(); it; ++it) {
        if (std::fabs(acc.getValue(it.getCoord())) > b.spec.mesh.voxel_size) continue;
        sum += *it;
        ++n;
        far += std::fabs(*it - 1) > 0.3;
    }
    GradStats g;
    if (n) g.mean = sum / double(n), g.off = double(far) / double(n);
    return g;
}

void expect_level_set(const openvdb::FloatGrid& g, double voxel, double half_width) {
    EXPECT_EQ(g.getGridClass(), openvdb::GRID_LEVEL_SET);
    EXPECT_EQ(g.getName(), "surface");
    EXPECT_NEAR(g.voxelSize()[0], voxel, 1e-12);
    EXPECT_NEAR(g.background(), half_width * voxel, 1e-6);
    EXPECT_GT(g.activeVoxelCount(), 1000u);
    // every active value inside the band, every inactive value exactly +-background
    size_t bad_active = 0, bad_inactive = 0;
    for (auto it = g.cbeginValueOn(); it; ++it)
        if (!(std::fabs(*it) < g.background() + 1e-6f)) ++bad_active;
    for (auto it = g.cbeginValueOff(); it; ++it)
        if (std::fabs(std::fabs(*it) - g.background()) > 1e-6f) ++bad_inactive;
    EXPECT_EQ(bad_active, 0u);
    EXPECT_EQ(bad_inactive, 0u);
}

}  // namespace

TEST(Volume, BlobTreeLevelSetMatchesTheMesh) {
    const Built b = build(read_json("proto/examples/sapling.json"));
    EXPECT_VALID_TREE_MESH(b.mesh);
    expect_level_set(*b.surface, b.spec.mesh.voxel_size, 3);
    const auto [mx, mean] = zero_crossing_error(b);
    std::printf("blobtree sapling: |d| at mesh vertices max %.3f, mean %.4f voxels\n", mx, mean);
    EXPECT_LT(mx, 1.0);  // the bound: within a voxel
    EXPECT_LT(mean, 0.1);
    // sign: a root axis point is inside, a point far from the tree outside
    const auto& root = b.spec.internodes[0];
    openvdb::tools::GridSampler<openvdb::FloatGrid, openvdb::tools::BoxSampler> s(*b.surface);
    const spec::Vec3 mid{(root.start[0] + root.end[0]) / 2, (root.start[1] + root.end[1]) / 2,
                         (root.start[2] + root.end[2]) / 2};
    EXPECT_LT(s.wsSample(openvdb::Vec3R(mid[0], mid[1], mid[2])), 0);
    EXPECT_GT(s.wsSample(openvdb::Vec3R(mid[0] + 50, mid[1], mid[2])), 0);
    // a distance: |grad d| ~ 1 on the voxels within one voxel of the surface
    // a distance, not just a zero crossing: against the exact distance to the mesh on the
    // voxels within 2 voxels of the surface (the outer band edge is cut where the field's
    // bricks end), and |grad d| near 1 there
    const auto [emax, emean] = distance_error(b, 2.0);
    std::printf("blobtree sapling: |d - d_mesh| within 2 voxels: max %.3f, mean %.4f voxels\n", emax, emean);
    EXPECT_LT(emax, 1.0);
    EXPECT_LT(emean, 0.15);
    const GradStats g = grad_stats(b);
    std::printf("blobtree sapling: |grad d| near the surface: mean %.3f, %.1f%% off by > 0.3\n", g.mean, 100 * g.off);
    EXPECT_NEAR(g.mean, 1.0, 0.3);
}

TEST(Volume, ConeBlendDistanceIsUsedAsIs) {
    const Built b = build(read_json("proto/examples/cone-blend.json"));
    expect_level_set(*b.surface, b.spec.mesh.voxel_size, 3);
    const auto [mx, mean] = zero_crossing_error(b);
    std::printf("cone-blend: |d| at mesh vertices max %.3f, mean %.4f voxels\n", mx, mean);
    const auto [emax, emean] = distance_error(b, 2.0);
    std::printf("cone-blend: |d - d_mesh| within 2 voxels: max %.3f, mean %.4f voxels\n", emax, emean);
    EXPECT_LT(emax, 2.0);  // the mesh chamfers the crease where two cones meet
    EXPECT_LT(emean, 0.1);
    const GradStats g = grad_stats(b);
    std::printf("cone-blend: |grad d| near the surface: mean %.3f, %.1f%% off by > 0.3\n", g.mean, 100 * g.off);
    EXPECT_NEAR(g.mean, 1.0, 0.1);
    EXPECT_LT(mx, 0.5);
    EXPECT_LT(mean, 0.1);
    // a wider band than the field's clamp is clamped to it
    const auto wide = volume::level_set(b.field, 6);
    EXPECT_NEAR(wide->background(), 3 * b.spec.mesh.voxel_size, 1e-6);
}

TEST(Volume, HalfWidthSetsTheBand) {
    const Built b = build(read_json("proto/examples/two-branch.json"), 5);
    expect_level_set(*b.surface, b.spec.mesh.voxel_size, 5);
    const auto narrow = volume::level_set(b.field, 2);
    expect_level_set(*narrow, b.spec.mesh.voxel_size, 2);
    EXPECT_LT(narrow->activeVoxelCount(), b.surface->activeVoxelCount());
}

TEST(Volume, EngineVdbReadsBackInCppAndPython) {
    auto engine = Engine::create_default();
    json doc = read_json("proto/examples/sapling.json");
    doc["volume"] = {{"fog", true}, {"uv", true}};
    RunOptions ro;
    ro.format = Format::vdb;
    const RunResult r = engine->run_text(doc.dump(), ro);
    EXPECT_EQ(r.format, Format::vdb);
    EXPECT_EQ(r.volume().grids, 3u);
    EXPECT_GT(r.volume().active_voxels, 1000u);
    EXPECT_FALSE(std::holds_alternative<MeshOutput>(r.output));  // no meshing for a volume
    EXPECT_NE(r.key, engine->key_for(spec::parse(doc), Format::glb).key);
    ASSERT_GT(r.bytes.size(), 1000u);

    std::istringstream is(std::string(r.bytes.begin(), r.bytes.end()), std::ios_base::binary);
    openvdb::io::Stream in(is);
    const openvdb::GridPtrVecPtr grids = in.getGrids();
    ASSERT_EQ(grids->size(), 3u);
    const auto surface = openvdb::gridPtrCast<openvdb::FloatGrid>((*grids)[0]);
    ASSERT_TRUE(surface);
    const double h = doc["mesh"]["voxel_size"].get<double>();
    expect_level_set(*surface, h, 3);
    EXPECT_EQ(in.getMetadata()->metaValue<std::string>("cambium:skeleton_hash"), r.skeleton_hash);
    EXPECT_EQ(surface->metaValue<std::string>("cambium:skeleton_hash"), r.skeleton_hash);
    EXPECT_NE(in.getMetadata()->metaValue<std::string>("cambium:model").find("blobtree"), std::string::npos);
    const auto density = openvdb::gridPtrCast<openvdb::FloatGrid>((*grids)[1]);
    ASSERT_TRUE(density);
    EXPECT_EQ(density->getName(), "density");
    EXPECT_EQ(density->getGridClass(), openvdb::GRID_FOG_VOLUME);
    const auto uvg = openvdb::gridPtrCast<openvdb::Vec3SGrid>((*grids)[2]);
    ASSERT_TRUE(uvg);
    EXPECT_EQ(uvg->getName(), "uv");
    EXPECT_GT(uvg->activeVoxelCount(), 100u);
    // v runs along the branches: on the trunk it is about the height (arc length from 0)
    double vmax = 0;
    for (auto it = uvg->cbeginValueOn(); it; ++it) vmax = std::max(vmax, double((*it)[1]));
    EXPECT_GT(vmax, 0.5);

    // Debian's python3-openvdb reads the same file.
    char path[] = "/tmp/cambium-vdb-XXXXXX";
    const int fd = mkstemp(path);
    ASSERT_GE(fd, 0);
    FILE* f = fdopen(fd, "wb");
    std::fwrite(r.bytes.data(), 1, r.bytes.size(), f);
    std::fclose(f);
    const std::string py =
        "import pyopenvdb as vdb, sys\n"
        "grids, meta = vdb.readAll(sys.argv[1])\n"
        "g = [x for x in grids if x.name == 'surface'][0]\n"
        "assert g.gridClass == vdb.GridClass.LEVEL_SET, g.gridClass\n"
        "print(len(grids), g.activeVoxelCount(), g.transform.voxelSize()[0], g.background, meta['cambium:skeleton_hash'])\n";
    const std::string cmd = "/usr/bin/python3 -c \"$(cat <<'EOF'\n" + py + "EOF\n)\" " + path;
    FILE* p = popen(cmd.c_str(), "r");
    ASSERT_NE(p, nullptr);
    char out[512] = {0};
    const size_t n = std::fread(out, 1, sizeof out - 1, p);
    const int rc = pclose(p);
    std::remove(path);
    ASSERT_EQ(rc, 0) << out;
    std::istringstream line(std::string(out, n));
    size_t ngrids = 0, active = 0;
    double voxel = 0, bg = 0;
    std::string hash;
    line >> ngrids >> active >> voxel >> bg >> hash;
    EXPECT_EQ(ngrids, 3u);
    EXPECT_EQ(active, surface->activeVoxelCount());
    EXPECT_NEAR(voxel, h, 1e-9);
    EXPECT_NEAR(bg, 3 * h, 1e-6);
    EXPECT_EQ(hash, r.skeleton_hash);
}

TEST(Volume, UvNeedsTheBlobTreeModel) {
    json doc = read_json("proto/examples/cone-blend.json");
    doc["volume"] = {{"uv", true}};
    try {
        spec::parse(doc);
        ADD_FAILURE() << "no Problem";
    } catch (const Problem& p) {
        EXPECT_EQ(p.pointer, "/volume/uv");
    }
    doc["volume"] = {{"half_width", 9}};
    try {
        spec::parse(doc);
        ADD_FAILURE() << "no Problem";
    } catch (const Problem& p) {
        EXPECT_EQ(p.pointer, "/volume/half_width");
    }
}

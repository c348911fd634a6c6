#include "volume/volume.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <mutex>
#include <sstream>

#include <openvdb/io/Stream.h>
#include <openvdb/tools/LevelSetTracker.h>
#include <openvdb/tools/LevelSetUtil.h>
#include <openvdb/tools/Prune.h>
#include <openvdb/tree/LeafManager.h>
#include <tbb/parallel_for.h>

#include "kernels/field.h"
#include "mesh/mesher.hpp"

namespace cambium::volume {

namespace {
using clock_type = std::chrono::steady_clock;
double ms_since(clock_type::time_point t0) {
    return std::chrono::duration<double, std::milli>(clock_type::now() - t0).count();
}
using LeafT = openvdb::FloatTree::LeafNodeType;
// Reinitialisation steps for summed fields (OpenVDB's LevelSetTracker::normalize: the
// PDE d_t + sign(d0)(|grad d| - 1) = 0, first-order upwind, TVD-RK1, CFL-limited steps, on
// the narrow band only). The first-order estimate (ISO - F) / |grad F| is exact at the
// surface and off by tens of percent a voxel out; 8 steps carry |grad d| = 1 across a
// 3-voxel half-width. Measured against fast sweeping (tools::sdfToSdf, one iteration) on the
// 1,000-internode tree (bench_volume): level set 530 ms instead of 946 ms, and in
// tests/volume the distance within 2 voxels of the surface is closer to the mesh's exact
// one (mean 0.049 voxels, was 0.061), the zero crossing mean 0.045 voxels (was 0.029).
constexpr int kNormalizeSteps = 8;
}  // namespace

openvdb::FloatGrid::Ptr level_set(const compute::SparseField& f, double half_width) {
    const bool distance = f.combine == CM_COMBINE_MIN;
    const double h = f.voxel;
    // A min-combined field is exact only inside its clamp band.
    const double hw = distance ? std::min(half_width, double(f.band) / h) : half_width;
    const float bg = float(hw * h);
    const openvdb::FloatGrid::Ptr src = mesh::to_grid(f);  // the mesher's grid, same bricks
    auto out = openvdb::FloatGrid::create(bg);
    out->setTransform(src->transform().copy());
    out->setGridClass(openvdb::GRID_LEVEL_SET);
    out->setName("surface");

    const size_t nb = f.eval_origins.size();
    std::vector<LeafT*> leaves(nb, nullptr);
    const float inv2h = float(0.5 / h);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nb, 64), [&](const tbb::blocked_range<size_t>& r) {
        openvdb::FloatGrid::ConstAccessor acc = src->getConstAccessor();
        for (size_t b = r.begin(); b != r.end(); ++b) {
            const auto& o = f.eval_origins[b];
            const openvdb::Coord origin(o[0], o[1], o[2]);
            auto* leaf = new LeafT(origin, bg, false);
            const LeafT* sl = src->tree().probeConstLeaf(origin);
            for (auto it = leaf->beginValueAll(); it; ++it) {
                const openvdb::Coord c = it.getCoord();
                const float s = sl ? sl->getValue(c) : acc.getValue(c);
                float d;
                if (distance) {
                    d = s;
                } else {
                    // first-order distance: s / |grad s|
                    const float gx = (acc.getValue(c.offsetBy(1, 0, 0)) - acc.getValue(c.offsetBy(-1, 0, 0))) * inv2h;
                    const float gy = (acc.getValue(c.offsetBy(0, 1, 0)) - acc.getValue(c.offsetBy(0, -1, 0))) * inv2h;
                    const float gz = (acc.getValue(c.offsetBy(0, 0, 1)) - acc.getValue(c.offsetBy(0, 0, -1))) * inv2h;
                    const float g = std::sqrt(gx * gx + gy * gy + gz * gz);
                    d = g > 1e-20f ? s / g : (s < 0 ? -bg : bg);
                }
                if (!(d > -bg)) d = -bg;  // also catches NaN
                if (d > bg) d = bg;
                it.setValue(d);
                if (std::fabs(d) < bg) it.setValueOn();
            }
            leaves[b] = leaf;
        }
    });
    auto& tree = out->tree();
    for (LeafT* leaf : leaves) tree.addLeaf(leaf);
    for (const auto& o : f.inside_origins) tree.addTile(1, openvdb::Coord(o[0], o[1], o[2]), -bg, false);
    openvdb::tools::pruneLevelSet(tree);
    if (!distance) {
        // Distances from the first-order estimate: reinitialised on the band (kNormalizeSteps).
        openvdb::FloatGrid::Ptr fs = out->deepCopy();
        openvdb::tools::LevelSetTracker<openvdb::FloatGrid> tracker(*fs);
        tracker.setState({openvdb::math::FIRST_BIAS, openvdb::math::TVD_RK1, kNormalizeSteps, 1});
        tracker.normalize();
        auto band = openvdb::FloatGrid::create(bg);
        band->setTransform(out->transform().copy());
        band->setGridClass(openvdb::GRID_LEVEL_SET);
        band->setName("surface");
        band->tree().topologyUnion(out->tree());  // same leaves and inside tiles
        openvdb::tree::LeafManager<openvdb::FloatTree> lm(band->tree());
        lm.foreach([&](LeafT& leaf, size_t) {
            openvdb::FloatGrid::ConstAccessor a = fs->getConstAccessor();
            for (auto it = leaf.beginValueAll(); it; ++it) {
                float d = a.getValue(it.getCoord());
                const bool on = std::fabs(d) < bg;
                if (!(d > -bg)) d = -bg;
                if (d > bg) d = bg;
                it.setValue(d);
                it.setValueOn(on);
            }
        });
        for (const auto& o : f.inside_origins) band->tree().addTile(1, openvdb::Coord(o[0], o[1], o[2]), -bg, false);
        openvdb::tools::pruneLevelSet(band->tree());
        out = band;
    }
    return out;
}

openvdb::FloatGrid::Ptr fog(const openvdb::FloatGrid& surface) {
    openvdb::FloatGrid::Ptr g = surface.deepCopy();
    openvdb::tools::sdfToFogVolume(*g);
    g->setName("density");
    return g;
}

openvdb::Vec3SGrid::Ptr uv(const compute::Runtime& rt, const model::FieldProgram& prog,
                           const compute::SparseField& field, const openvdb::FloatGrid& surface) {
    auto g = openvdb::Vec3SGrid::create(openvdb::Vec3s(0, 0, 0));
    g->setTransform(surface.transform().copy());
    g->setName("uv");
    g->setGridClass(openvdb::GRID_UNKNOWN);
    if (prog.is_distance()) return g;  // cone-blend programs carry no texture frames
    const float h = float(field.voxel);
    std::vector<openvdb::Coord> coords;
    std::vector<float> points;
    for (auto it = surface.cbeginValueOn(); it; ++it) {
        if (std::fabs(*it) > h) continue;
        const openvdb::Coord c = it.getCoord();
        coords.push_back(c);
        points.push_back(float(c.x()) * h);
        points.push_back(float(c.y()) * h);
        points.push_back(float(c.z()) * h);
    }
    if (coords.empty()) return g;
    const std::vector<float> t = compute::texcoords(rt, prog, field, points);
    auto acc = g->getAccessor();
    for (size_t i = 0; i < coords.size(); ++i) acc.setValue(coords[i], openvdb::Vec3s(t[2 * i], t[2 * i + 1], 0));
    return g;
}

std::vector<uint8_t> encode(const openvdb::GridPtrVec& grids, const Metadata& meta) {
    openvdb::MetaMap file_meta;
    for (const auto& [k, v] : meta) file_meta.insertMeta(k, openvdb::StringMetadata(v));
    openvdb::GridCPtrVec cgrids;
    for (const auto& g : grids) {
        for (const auto& [k, v] : meta) g->insertMeta(k, openvdb::StringMetadata(v));
        cgrids.push_back(g);
    }
    std::ostringstream os(std::ios_base::binary);
    openvdb::io::Stream(os).write(cgrids, file_meta);
    const std::string s = os.str();
    return std::vector<uint8_t>(s.begin(), s.end());
}

std::vector<uint8_t> make_vdb(const compute::Runtime& rt, const model::FieldProgram& prog,
                              const compute::SparseField& field, const Options& opt, const Metadata& meta,
                              Stats* stats) {
    Stats local;
    Stats& st = stats ? *stats : local;
    auto t0 = clock_type::now();
    openvdb::FloatGrid::Ptr surface = level_set(field, opt.half_width);
    st.level_set_ms = ms_since(t0);
    st.active_voxels = surface->activeVoxelCount();
    st.leaves = surface->tree().leafCount();
    if (st.active_voxels) {
        const openvdb::CoordBBox bb = surface->evalActiveVoxelBoundingBox();
        for (int k = 0; k < 3; ++k) {
            st.lo[k] = bb.min()[k] * field.voxel;
            st.hi[k] = bb.max()[k] * field.voxel;
        }
    }
    t0 = clock_type::now();
    openvdb::GridPtrVec grids{surface};
    if (opt.fog) grids.push_back(fog(*surface));
    if (opt.uv) grids.push_back(uv(rt, prog, field, *surface));
    st.grids = grids.size();
    st.extras_ms = ms_since(t0);
    t0 = clock_type::now();
    std::vector<uint8_t> bytes = encode(grids, meta);
    st.write_ms = ms_since(t0);
    return bytes;
}

}  // namespace cambium::volume

#include "mesh/mesher.hpp"
#include "core/timing.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <mutex>

#include <openvdb/tools/VolumeToMesh.h>
#include <tbb/parallel_for.h>

namespace cambium::mesh {

namespace {
using clock_type = std::chrono::steady_clock;
// Summed fields: near the surface samples change by 0.05-1 per voxel, so moving a sample
// this close to the iso-value outward moves the surface by at most ~0.002 voxel.
// Distance fields change by about one voxel per voxel: the snap is a fraction of it.
constexpr float kIsoSnap = 1e-4f;
float iso_snap(const compute::SparseField& f) {
    return f.combine == CM_COMBINE_MIN ? kIsoSnap * float(f.voxel) : kIsoSnap;
}
void init_openvdb() {
    static std::once_flag once;
    std::call_once(once, [] { openvdb::initialize(); });
}
}  // namespace

float contoured_value(const compute::SparseField& f, float v) {
    const float snap = iso_snap(f);
    return std::fabs(v) < snap ? snap : v;
}

openvdb::FloatGrid::Ptr to_grid(const compute::SparseField& f) {
    init_openvdb();
    using LeafT = openvdb::FloatTree::LeafNodeType;
    static_assert(LeafT::DIM == CM_BRICK, "bricks must match OpenVDB leaves");
    auto grid = openvdb::FloatGrid::create(f.outside_value);
    const float snap = iso_snap(f);
    grid->setTransform(openvdb::math::Transform::createLinearTransform(f.voxel));
    grid->setGridClass(openvdb::GRID_LEVEL_SET);
    grid->setName("field");
    auto& tree = grid->tree();
    const size_t nb = f.eval_origins.size();
    std::vector<LeafT*> leaves(nb);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nb, 256), [&](const tbb::blocked_range<size_t>& r) {
        for (size_t b = r.begin(); b != r.end(); ++b) {
            const auto& o = f.eval_origins[b];
            auto* leaf = new LeafT(openvdb::Coord(o[0], o[1], o[2]), 0.0f, true);
            // A sample exactly at the iso-value makes every cell around that voxel put its
            // vertex on the voxel itself (coincident vertices, zero-area triangles):
            // nudge such samples to the outside by far less than any visible amount.
            const float* src = f.values.data() + b * LeafT::SIZE;
            float* dst = leaf->buffer().data();
            for (size_t v = 0; v < LeafT::SIZE; ++v) dst[v] = std::fabs(src[v]) < snap ? snap : src[v];
            leaves[b] = leaf;
        }
    });
    for (LeafT* leaf : leaves) tree.addLeaf(leaf);  // the tree takes ownership
    for (const auto& o : f.inside_origins) tree.addTile(1, openvdb::Coord(o[0], o[1], o[2]), f.inside_value, false);
    return grid;
}

TriMesh contour(const compute::SparseField& f, MeshStats* stats) {
    MeshStats local;
    MeshStats& st = stats ? *stats : local;
    auto t0 = clock_type::now();
    auto grid = to_grid(f);
    st.grid_ms = ms_since(t0);

    t0 = clock_type::now();
    std::vector<openvdb::Vec3s> pts;
    std::vector<openvdb::Vec3I> tris;
    std::vector<openvdb::Vec4I> quads;
    openvdb::tools::volumeToMesh(*grid, pts, tris, quads, 0.0, 0.0);
    grid.reset();
    st.quads = quads.size();
    st.triangles_in = tris.size();

    TriMesh m;
    m.positions.resize(pts.size() * 3);
    std::memcpy(m.positions.data(), pts.data(), pts.size() * 3 * sizeof(float));
    std::vector<openvdb::Vec3s>().swap(pts);
    const size_t nq = quads.size(), nt = tris.size();
    m.indices.resize((2 * nq + nt) * 3);
    const float* P = m.positions.data();
    auto d2 = [P](uint32_t a, uint32_t b) {
        const float x = P[3 * a] - P[3 * b], y = P[3 * a + 1] - P[3 * b + 1], z = P[3 * a + 2] - P[3 * b + 2];
        return x * x + y * y + z * z;
    };
    auto area2 = [P](uint32_t a, uint32_t b, uint32_t c) {  // |cross|^2 = (2 area)^2
        const float ux = P[3 * b] - P[3 * a], uy = P[3 * b + 1] - P[3 * a + 1], uz = P[3 * b + 2] - P[3 * a + 2];
        const float vx = P[3 * c] - P[3 * a], vy = P[3 * c + 1] - P[3 * a + 1], vz = P[3 * c + 2] - P[3 * a + 2];
        const float cx = uy * vz - uz * vy, cy = uz * vx - ux * vz, cz = ux * vy - uy * vx;
        return cx * cx + cy * cy + cz * cz;
    };
    // volumeToMesh winds faces inward for negative-inside fields: emit them reversed.
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nq, 8192), [&](const tbb::blocked_range<size_t>& r) {
        for (size_t i = r.begin(); i != r.end(); ++i) {
            const auto& q = quads[i];
            uint32_t* o = m.indices.data() + 6 * i;
            // Split along the diagonal whose smaller triangle is larger (a non-planar quad
            // with three nearly collinear corners would otherwise give a sliver of zero
            // area); between two equally good splits, the shorter diagonal.
            const float a02 = std::min(area2(q[0], q[2], q[1]), area2(q[0], q[3], q[2]));
            const float a13 = std::min(area2(q[0], q[3], q[1]), area2(q[1], q[3], q[2]));
            const bool use02 = a02 > 1.5f * a13 || (a13 <= 1.5f * a02 && d2(q[0], q[2]) <= d2(q[1], q[3]));
            if (use02) {
                o[0] = q[0]; o[1] = q[2]; o[2] = q[1];
                o[3] = q[0]; o[4] = q[3]; o[5] = q[2];
            } else {
                o[0] = q[0]; o[1] = q[3]; o[2] = q[1];
                o[3] = q[1]; o[4] = q[3]; o[5] = q[2];
            }
        }
    });
    for (size_t i = 0; i < nt; ++i) {
        uint32_t* o = m.indices.data() + 6 * nq + 3 * i;
        o[0] = tris[i][0]; o[1] = tris[i][2]; o[2] = tris[i][1];
    }
    st.contour_ms = ms_since(t0);
    return m;
}

void field_normals(const compute::Runtime& rt, const model::FieldProgram& prog, const compute::SparseField& f,
                   TriMesh& m) {
    m.normals.clear();
    if (m.vertex_count() > 0) {
        m.normals = compute::gradients(rt, prog, f, m.positions, 0.25 * f.voxel);
        for (size_t v = 0; v < m.vertex_count(); ++v) {
            float* n = m.normals.data() + 3 * v;
            const float len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
            if (len > 1e-20f) {  // the field is negative inside: its gradient points outward
                n[0] /= len; n[1] /= len; n[2] /= len;
            } else {
                n[0] = 0; n[1] = 0; n[2] = 1;  // flat field: no direction; keep it unit
            }
        }
    }
}

TriMesh extract(const compute::Runtime& rt, const model::FieldProgram& prog, const compute::SparseField& f,
                MeshStats* stats, bool blended_texcoords) {
    MeshStats local;
    MeshStats& st = stats ? *stats : local;
    TriMesh m = contour(f, &st);
    const auto t0 = clock_type::now();
    field_normals(rt, prog, f, m);
    st.normals_ms = ms_since(t0);
    // Blended texture coordinates (summed BlobTree programs; seed 001 section 3.6).
    if (blended_texcoords && !prog.is_distance() && m.vertex_count() > 0) m.texcoords = compute::texcoords(rt, prog, f, m.positions);
    return m;
}

}  // namespace cambium::mesh

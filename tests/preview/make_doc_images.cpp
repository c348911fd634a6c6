// make_doc_images: meshes a few specs with the real engine and writes the pictures of
// docs/model.md to docs/images/ (PNG), printing the figures the doc quotes.
//
//   make_doc_images [--out DIR] [--gen gen_tree.py] [--quick] [--only LETTERS]
//
// DIR defaults to <source>/docs/images, gen_tree.py to <source>/../shared/bench/gen_tree.py.
// --quick uses coarser voxels (for a smoke run). --only runs the named sections only
// (letters a-p as printed, e.g. --only gh for the cone-blend pictures, --only i for the
// BlobTree operators, --only o for the foliage, --only p for the twigs, --only w for the
// wind data, --only q for the bark maps on trees, --only r for the ridge discolouration, --only v for
// the levels of detail, --only t for the geometric bark beside the bark maps and a whole
// mulberry: seed 000 Fig 7, --only y for Figures 10-11's union / blend / PCM panels, --only x for the octahedral impostor's atlases:
// docs/impostors.md, --only s for the presets before and after their habits: docs/species.md, --only z for
// whole trees with geometric bark: docs/bark.md; upper case for the seed 001 figures of docs/figures.md: --only B
// for Figure 3's BlobTree, --only C for Figure 4's precise contact, --only G for Figure 6's bulge, --only P for
// Figure 15's poplar, --only T for the branch tips: round caps against terminal buds). Not a test: run it
// by hand after changing the model and commit the
// pictures with the doc.
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <zlib.h>

#include "batch/batches.hpp"
#include "batch/forest.hpp"
#include "encode/encode.hpp"
#include "encode/scene.hpp"
#include "engine/engine.hpp"
#include "kernels/field.h"
#include "kernels/field_host_double.h"
#include "flow/flow.hpp"
#include "model/field_program.hpp"
#include "encode/instances.hpp"
#include "foliage/foliage.hpp"
#include "material/bark_maps.hpp"
#include "bark/bark.hpp"
#include "species/species.hpp"
#include "preview/preview.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"
#include "support/blobtree_listing.hpp"
#include "support/mesh_check.hpp"

using namespace cambium;

// The kernels' field math with one double lane (kernels/field_host_double.h).
namespace fieldd = cambium::kern_double;

namespace {

std::string out_dir;
double voxel_scale = 1.0;  // --quick multiplies voxel sizes

std::string read_file(const std::string& path) {
    std::ifstream f(path);
    if (!f) throw std::runtime_error("cannot read " + path);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
}

std::string run_command(const std::string& cmd) {
    FILE* p = popen(cmd.c_str(), "r");
    if (!p) throw std::runtime_error("cannot run " + cmd);
    std::string out;
    char buf[65536];
    for (size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) out.append(buf, n);
    if (pclose(p) != 0) throw std::runtime_error("command failed: " + cmd);
    return out;
}

std::string fmt(const char* f, double v) {
    char b[64];
    std::snprintf(b, sizeof b, f, v);
    return b;
}

struct Node {
    int id, parent;  // parent -1: root
    std::array<double, 3> a, b;
    double rb, rt;
    std::string extra = "";  // more members of the internode object, e.g. "\"scar\":true"
};

std::string spec_json(const std::vector<Node>& nodes, double voxel, const std::string& model = "") {
    std::string s = "{\"skeleton\":{\"internodes\":[";
    for (size_t i = 0; i < nodes.size(); ++i) {
        const Node& n = nodes[i];
        if (i) s += ",";
        s += "{\"id\":" + std::to_string(n.id) + ",\"parent\":" + (n.parent < 0 ? std::string("null") : std::to_string(n.parent));
        s += ",\"start\":[" + fmt("%.17g", n.a[0]) + "," + fmt("%.17g", n.a[1]) + "," + fmt("%.17g", n.a[2]) + "]";
        s += ",\"end\":[" + fmt("%.17g", n.b[0]) + "," + fmt("%.17g", n.b[1]) + "," + fmt("%.17g", n.b[2]) + "]";
        s += ",\"base_radius\":" + fmt("%.17g", n.rb) + ",\"tip_radius\":" + fmt("%.17g", n.rt);
        if (!n.extra.empty()) s += "," + n.extra;
        s += "}";
    }
    s += "]}";
    if (!model.empty()) s += ",\"model\":" + model;
    s += ",\"mesh\":{\"voxel_size\":" + fmt("%.17g", voxel * voxel_scale) + "}}";
    return s;
}

// A mesh run with its triangles at hand as `.mesh` (moved out of the mesh output).
struct MeshRun : RunResult {
    TriMesh mesh;
};

MeshRun mesh_of(const Engine& e, const std::string& name, const std::string& spec) {
    const auto t0 = std::chrono::steady_clock::now();
    MeshRun r;
    static_cast<RunResult&>(r) = e.run_text(spec, {});
    r.mesh = std::move(r.RunResult::mesh().geometry);
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    std::printf("  %-22s %3zu internodes  %8zu triangles  engine %7.0f ms\n", name.c_str(), r.internodes,
                r.mesh.triangle_count(), ms);
    return r;
}

preview::View doc_view(int w, int h) {
    preview::View v;
    v.width = w;
    v.height = h;
    v.supersample = 3;
    v.background = {255, 255, 255};
    v.base = {214, 197, 176};
    v.ambient = 0.38f;
    v.specular = 0.10f;
    v.azimuth_deg = 30;
    v.elevation_deg = 12;
    v.margin = 0.05;
    return v;
}

preview::Image draw(const TriMesh& m, const preview::View& v) {
    const auto t0 = std::chrono::steady_clock::now();
    preview::Image im = preview::render(m, v);
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    std::printf("  %-22s render %dx%d (ss %d): %.0f ms\n", "", v.width, v.height, v.supersample, ms);
    return im;
}

// v's texture: a preset's base colour bark map (material::make_bark_maps at the spec's age,
// 512 x 512) at the mesh's texture coordinates times the .glb's KHR_texture_transform
// scale (the material's), as glTF samples it with REPEAT (nearest texel).
void texture_with_bark_map(preview::View& v, const std::string& species, const spec::TreeSpec& ts,
                           const MeshOutput::Material& mat) {
    const bark::BarkParams bp = bark::bark_params_for(species, ts.material.age.value_or(ts.bark.age));
    const auto maps = std::make_shared<material::BarkMaps>(material::make_bark_maps(bp, 512));
    const double su = mat.scale[0], sv = mat.scale[1];
    v.texture = [maps, su, sv](double u, double vv) {
        const int n = maps->size;
        const double x = u * su - std::floor(u * su), y = vv * sv - std::floor(vv * sv);
        const size_t i = 3 * (size_t(std::min(n - 1, int(y * n))) * size_t(n) + size_t(std::min(n - 1, int(x * n))));
        return preview::Rgb{maps->base_color[i], maps->base_color[i + 1], maps->base_color[i + 2]};
    };
}

// The RGBA pixels of an n x n PNG as preview::encode_png_rgba writes it (8-bit RGBA, one
// IDAT run of the five row filters).
std::vector<uint8_t> rgba_of_png(const std::vector<uint8_t>& png, int n) {
    std::vector<uint8_t> idat;
    for (size_t at = 8; at + 12 <= png.size();) {
        const uint32_t len = uint32_t(png[at]) << 24 | uint32_t(png[at + 1]) << 16 | uint32_t(png[at + 2]) << 8 | png[at + 3];
        if (std::memcmp(&png[at + 4], "IDAT", 4) == 0) idat.insert(idat.end(), &png[at + 8], &png[at + 8] + len);
        at += 12 + len;
    }
    const size_t stride = size_t(n) * 4;
    std::vector<uint8_t> raw(size_t(n) * (stride + 1)), out(size_t(n) * stride);
    uLongf len = uLongf(raw.size());
    if (uncompress(raw.data(), &len, idat.data(), uLong(idat.size())) != Z_OK || len != raw.size())
        throw std::runtime_error("rgba_of_png: bad PNG");
    for (size_t y = 0; y < size_t(n); ++y) {
        const uint8_t f = raw[y * (stride + 1)];
        for (size_t i = 0; i < stride; ++i) {
            const int a = i >= 4 ? out[y * stride + i - 4] : 0, b = y ? out[(y - 1) * stride + i] : 0,
                      c = i >= 4 && y ? out[(y - 1) * stride + i - 4] : 0;
            int pred = f == 1 ? a : f == 2 ? b : f == 3 ? (a + b) / 2 : 0;
            if (f == 4) {
                const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
                pred = pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
            }
            out[y * stride + i] = uint8_t(raw[y * (stride + 1) + 1 + i] + pred);
        }
    }
    return out;
}

void save(const std::string& name, const preview::Image& im) {
    const std::string path = out_dir + "/" + name;
    preview::save_png(path, im);
    std::printf("  wrote %s (%dx%d)\n", path.c_str(), im.width, im.height);
}

// Stacks images top to bottom with `gap` white rows between them, each centred horizontally.
preview::Image stack(const std::vector<preview::Image>& images, int gap) {
    int w = 0, h = 0;
    for (size_t i = 0; i < images.size(); ++i) {
        w = std::max(w, images[i].width);
        h += images[i].height + (i ? gap : 0);
    }
    preview::Image out(std::max(w, 1), std::max(h, 1), {255, 255, 255});
    int y0 = 0;
    for (const preview::Image& im : images) {
        const int x0 = (w - im.width) / 2;
        for (int y = 0; y < im.height; ++y)
            for (int x = 0; x < im.width; ++x) out.set(x0 + x, y0 + y, im.at(x, y));
        y0 += im.height + gap;
    }
    return out;
}

// Frame both meshes identically (union of bounds), so side-by-side pictures share a scale.
void frame_union(preview::View& v, const std::vector<const TriMesh*>& ms) {
    v.use_frame = true;
    for (int k = 0; k < 3; ++k) {
        v.frame_lo[size_t(k)] = 1e30f;
        v.frame_hi[size_t(k)] = -1e30f;
    }
    for (const TriMesh* m : ms) {
        const auto lo = m->lo(), hi = m->hi();
        for (int k = 0; k < 3; ++k) {
            v.frame_lo[size_t(k)] = std::min(v.frame_lo[size_t(k)], lo[size_t(k)]);
            v.frame_hi[size_t(k)] = std::max(v.frame_hi[size_t(k)], hi[size_t(k)]);
        }
    }
}

// Surface radius about the z axis against the nominal radius profile, over vertices with
// z in [z0, z1]: the largest and smallest excess r_surface(z) - r_nominal(z).
struct Excess {
    double max_excess = -1e30, max_z = 0, min_excess = 1e30, min_z = 0, max_radius = 0;
};
template <class Nominal>
Excess radial_excess(const TriMesh& m, double z0, double z1, Nominal nominal, double r_max = 1e30, double x_min = -1e30) {
    Excess e;
    // the minimum is taken per z slab of the largest radius there (the silhouette), so a
    // vertex on a cap does not count as an indentation
    const int slabs = 60;
    std::vector<double> slab_max(slabs, -1.0);
    for (size_t v = 0; v < m.vertex_count(); ++v) {
        const double x = m.positions[3 * v], y = m.positions[3 * v + 1], z = m.positions[3 * v + 2];
        if (z < z0 || z > z1 || x < x_min) continue;
        const double r = std::sqrt(x * x + y * y), d = r - nominal(z);
        if (r > r_max) continue;
        if (d > e.max_excess) {
            e.max_excess = d;
            e.max_z = z;
            e.max_radius = r;
        }
        const int s = std::min(slabs - 1, int((z - z0) / (z1 - z0) * slabs));
        slab_max[size_t(s)] = std::max(slab_max[size_t(s)], d);
    }
    for (int s = 0; s < slabs; ++s)
        if (slab_max[size_t(s)] > -1.0 && slab_max[size_t(s)] < e.min_excess) {
            e.min_excess = slab_max[size_t(s)];
            e.min_z = z0 + (s + 0.5) * (z1 - z0) / slabs;
        }
    return e;
}

// Distance from p along unit direction d to the farthest crossing of the ray with the
// mesh (Moller-Trumbore over every triangle): where the ray leaves a solid containing p.
double ray_reach(const TriMesh& m, std::array<double, 3> p, std::array<double, 3> d) {
    double best = 0;
    auto at = [&](uint32_t i, int k) { return double(m.positions[3 * size_t(i) + size_t(k)]); };
    for (size_t t = 0; t < m.triangle_count(); ++t) {
        const uint32_t* ix = m.indices.data() + 3 * t;
        double e1[3], e2[3], s[3];
        for (int k = 0; k < 3; ++k) {
            e1[k] = at(ix[1], k) - at(ix[0], k);
            e2[k] = at(ix[2], k) - at(ix[0], k);
            s[k] = p[size_t(k)] - at(ix[0], k);
        }
        const double q[3] = {d[1] * e2[2] - d[2] * e2[1], d[2] * e2[0] - d[0] * e2[2], d[0] * e2[1] - d[1] * e2[0]};
        const double det = e1[0] * q[0] + e1[1] * q[1] + e1[2] * q[2];
        if (std::fabs(det) < 1e-18) continue;
        const double u = (s[0] * q[0] + s[1] * q[1] + s[2] * q[2]) / det;
        if (u < 0 || u > 1) continue;
        const double r[3] = {s[1] * e1[2] - s[2] * e1[1], s[2] * e1[0] - s[0] * e1[2], s[0] * e1[1] - s[1] * e1[0]};
        const double v = (d[0] * r[0] + d[1] * r[1] + d[2] * r[2]) / det;
        if (v < 0 || u + v > 1) continue;
        const double dist = (e2[0] * r[0] + e2[1] * r[1] + e2[2] * r[2]) / det;
        best = std::max(best, dist);
    }
    return best;
}


// The min-combined field of a cone-blend spec (negative inside), every term evaluated.
struct DistanceField {
    model::FieldProgram prog;
    explicit DistanceField(const std::string& spec_text) {
        const spec::TreeSpec s = spec::parse_text(spec_text);
        prog = model::build(Skeleton::from_spec(s), s.model);
        if (!prog.is_distance()) throw std::runtime_error("DistanceField: not a min-combined model");
    }
    double operator()(double x, double y, double z) const {
        double f = 1e30;
        for (const auto& b : prog.bounds)
            f = std::min(f, fieldd::term_field_d(x, y, z, prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE));
        return f;
    }
    // Distance from p (inside) along unit direction d to the first surface crossing.
    double reach(std::array<double, 3> p, std::array<double, 3> d, double smax = 3.0) const {
        auto at = [&](double s) { return (*this)(p[0] + s * d[0], p[1] + s * d[1], p[2] + s * d[2]); };
        if (!(at(0) < 0)) return 0;
        const double step = 1e-3;
        double s0 = 0, s1 = step;
        while (at(s1) < 0 && s1 < smax) {
            s0 = s1;
            s1 += step;
        }
        for (int k = 0; k < 50; ++k) {
            const double m = 0.5 * (s0 + s1);
            (at(m) < 0 ? s0 : s1) = m;
        }
        return 0.5 * (s0 + s1);
    }
};

// Surface radius about the z axis (a vertical trunk's) at height z, measured horizontally
// in direction theta (degrees from +x, the footnote-3 branch's direction, towards +y).
double trunk_radius(const DistanceField& f, double z, double theta_deg) {
    const double t = theta_deg * M_PI / 180.0;
    return f.reach({0, 0, z}, {std::cos(t), std::sin(t), 0});
}


// The summed field of a blobtree spec (the surface is F = CM_ISO, inside F > CM_ISO), every
// term evaluated with the kernels' math in double.
struct BlobField {
    model::FieldProgram prog;
    explicit BlobField(const std::string& spec_text) {
        const spec::TreeSpec s = spec::parse_text(spec_text);
        prog = model::build(Skeleton::from_spec(s), s.model);
        if (prog.is_distance()) throw std::runtime_error("BlobField: not a summed model");
    }
    double operator()(double x, double y, double z) const {
        double f = 0;
        for (const auto& b : prog.bounds) f += fieldd::term_field_d(x, y, z, prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE);
        return f;
    }
    double at(std::array<double, 3> p) const { return (*this)(p[0], p[1], p[2]); }
    // Distance from p along unit direction d to the first crossing of the surface: leaving
    // the solid when p is inside, entering it when p is outside; smax when there is none.
    double cross(std::array<double, 3> p, std::array<double, 3> d, double smax = 3.0, double step = 5e-4) const {
        auto in = [&](double s) { return (*this)(p[0] + s * d[0], p[1] + s * d[1], p[2] + s * d[2]) > CM_ISO; };
        const bool start = in(0);
        double s0 = 0, s1 = step;
        while (in(s1) == start) {
            if (s1 >= smax) return smax;
            s0 = s1;
            s1 += step;
        }
        for (int k = 0; k < 50; ++k) {
            const double m = 0.5 * (s0 + s1);
            (in(m) == start ? s0 : s1) = m;
        }
        return 0.5 * (s0 + s1);
    }
};

// Connected components of a mesh's triangles (sharing a vertex): their vertex counts,
// largest first, and the box around all but the largest. An internal cavity of the field
// or a speck of solid shows as a separate closed shell.
struct Shells {
    std::vector<size_t> sizes;
    std::array<double, 3> lo{1e30, 1e30, 1e30}, hi{-1e30, -1e30, -1e30};
};
Shells mesh_components(const TriMesh& m) {
    std::vector<uint32_t> parent(m.vertex_count());
    for (size_t i = 0; i < parent.size(); ++i) parent[i] = uint32_t(i);
    auto find = [&](uint32_t x) {
        while (parent[x] != x) x = parent[x] = parent[parent[x]];
        return x;
    };
    std::vector<char> used(parent.size(), 0);
    for (size_t t = 0; t < m.triangle_count(); ++t) {
        for (int k = 0; k < 3; ++k) used[m.indices[3 * t + size_t(k)]] = 1;
        const uint32_t a = find(m.indices[3 * t]), b = find(m.indices[3 * t + 1]);
        parent[b] = a;
        parent[find(m.indices[3 * t + 2])] = a;
    }
    std::vector<size_t> count(parent.size(), 0);
    for (size_t i = 0; i < parent.size(); ++i)
        if (used[i]) ++count[find(uint32_t(i))];
    Shells out;
    size_t largest = 0;
    for (size_t r = 0; r < count.size(); ++r)
        if (count[r]) {
            out.sizes.push_back(count[r]);
            if (count[r] > count[largest]) largest = r;
        }
    std::sort(out.sizes.rbegin(), out.sizes.rend());
    for (size_t i = 0; i < parent.size(); ++i)
        if (used[i] && find(uint32_t(i)) != largest)
            for (int k = 0; k < 3; ++k) {
                out.lo[size_t(k)] = std::min(out.lo[size_t(k)], double(m.positions[3 * i + size_t(k)]));
                out.hi[size_t(k)] = std::max(out.hi[size_t(k)], double(m.positions[3 * i + size_t(k)]));
            }
    return out;
}

// Vertices of a mesh whose summed field is off the iso-value by more than tol (the
// mesher interpolates linearly within a voxel, so a correct mesh has none at small tol).
template <class Field>
size_t off_iso(const TriMesh& m, const Field& f, double tol) {
    size_t n = 0;
    for (size_t v = 0; v < m.vertex_count(); ++v)
        if (std::fabs(f(m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]) - CM_ISO) > tol) ++n;
    return n;
}

using V3d = std::array<double, 3>;
V3d v_add(V3d a, V3d b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
V3d v_sub(V3d a, V3d b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
V3d v_mul(V3d a, double s) { return {a[0] * s, a[1] * s, a[2] * s}; }
double v_dot(V3d a, V3d b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
V3d v_unit(V3d a) { return v_mul(a, 1.0 / std::sqrt(v_dot(a, a))); }
// Unit direction at `polar` degrees from +z, turned `azimuth` degrees about z from +x.
V3d v_dir(double polar, double azimuth) {
    const double p = polar * M_PI / 180, a = azimuth * M_PI / 180;
    return {std::sin(p) * std::cos(a), std::sin(p) * std::sin(a), std::cos(p)};
}

}  // namespace

int main(int argc, char** argv) {
    out_dir = std::string(CAMBIUM_SOURCE_DIR) + "/docs/images";
    std::string gen = std::string(CAMBIUM_SOURCE_DIR) + "/../shared/bench/gen_tree.py";
    std::string only;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--out" && i + 1 < argc) out_dir = argv[++i];
        else if (a == "--gen" && i + 1 < argc) gen = argv[++i];
        else if (a == "--quick") voxel_scale = 2.5;
        else if (a == "--only" && i + 1 < argc) only = argv[++i];
        else {
            std::fprintf(stderr, "usage: %s [--out DIR] [--gen gen_tree.py] [--quick] [--only LETTERS] (a-z, and B C G P)\n", argv[0]);
            return 2;
        }
    }
    try {
        std::filesystem::create_directories(out_dir);
        auto engine = Engine::create_default();
        std::printf("device: %s\n", engine->runtime().device_name().c_str());
        auto want = [&](char section) { return only.empty() || only.find(section) != std::string::npos; };

        // (a) a lone tapered internode: the cone primitive
        if (want('a')) {
            std::printf("(a) cone primitive\n");
            auto r = mesh_of(*engine, "cone", spec_json({{0, -1, {0, 0, 0}, {0, 0, 1}, 0.15, 0.08}}, 0.003));
            preview::View v = doc_view(480, 800);
            v.elevation_deg = 20;
            save("cone-primitive.png", draw(r.mesh, v));
            const Excess e = radial_excess(r.mesh, 0.05, 0.95, [](double z) { return 0.15 - 0.07 * z; });
            std::printf("  radius error along the body: %+.4f .. %+.4f (voxel %.3f)\n", e.min_excess, e.max_excess,
                        0.003 * voxel_scale);
            std::printf("  z extent %.4f .. %.4f (the caps reach d_i = r_t = 0.08 past each end: -0.08 .. 1.08)\n",
                        r.lo[2], r.hi[2]);
        }

        // (b) Figure 7: a straight continuation A -> B, without and with bulge reduction
        if (want('b')) {
            std::printf("(b) Figure 7: straight continuation, bulge reduction off / on\n");
            const double rAb = 0.12, rAt = 0.10, rBb = 0.10, rBt = 0.07;
            const std::vector<Node> nodes = {{0, -1, {0, 0, 0}, {0, 0, 1}, rAb, rAt}, {1, 0, {0, 0, 1}, {0, 0, 2}, rBb, rBt}};
            auto nominal = [&](double z) { return z < 1 ? rAb + (rAt - rAb) * z : rBb + (rBt - rBb) * (z - 1); };
            const double h = 0.003;
            // the paper's eq 3: "joint_union": 0 (the default compensates the joint instead)
            auto off = mesh_of(*engine, "bulge_reduction false", spec_json(nodes, h, "{\"bulge_reduction\":false}"));
            auto on = mesh_of(*engine, "bulge_reduction true", spec_json(nodes, h, "{\"bulge_reduction\":true,\"joint_union\":0}"));
            preview::View v = doc_view(420, 900);
            v.elevation_deg = 8;
            frame_union(v, {&off.mesh, &on.mesh});
            save("fig7-bulge-reduction.png", preview::side_by_side({draw(off.mesh, v), draw(on.mesh, v)}, 24));
            for (const auto* r : {&off, &on}) {
                const Excess e = radial_excess(r->mesh, 0.6, 1.4, nominal);
                std::printf("  %-5s max radius near the joint (z in [0.6, 1.4]) %.4f at z %.3f; "
                            "excess over nominal %+.4f (%+.1f%% of r_P = %.2f); least excess %+.4f at z %.3f\n",
                            r == &off ? "off" : "on", e.max_radius, e.max_z, e.max_excess, 100 * e.max_excess / rAt, rAt,
                            e.min_excess, e.min_z);
            }
            // the paper: the factor 1.75 may vary by 3% without changing the bulge appreciably
            for (double k : {1.70, 1.75, 1.80}) {
                auto r = engine->run_text(spec_json(nodes, h, "{\"joint_union\":0,\"bulge_factor\":" + fmt("%.3f", k) + "}"), {});
                const Excess e = radial_excess(r.mesh().geometry, 0.6, 1.4, nominal);
                std::printf("  bulge_factor %.2f: max excess %+.4f (%+.1f%%), least %+.4f\n", k, e.max_excess,
                            100 * e.max_excess / rAt, e.min_excess);
            }
        }

        // (c) Figure 8: two cone primitives at 180 and 90 degrees, bulge reduction on
        if (want('c')) {
            std::printf("(c) Figure 8: 180- and 90-degree junctions\n");
            const double rAb = 0.12, rAt = 0.10, rBb = 0.10, rBt = 0.06, h = 0.003;
            auto straight = mesh_of(*engine, "180 degrees",
                                    spec_json({{0, -1, {0, 0, 0}, {0, 0, 1}, rAb, rAt}, {1, 0, {0, 0, 1}, {0, 0, 2}, rBb, rBt}}, h,
                                              "{\"joint_union\":0}"));
            auto elbow = mesh_of(*engine, "90 degrees",
                                 spec_json({{0, -1, {0, 0, 0}, {0, 0, 1}, rAb, rAt}, {1, 0, {0, 0, 1}, {1, 0, 1}, rBb, rBt}}, h,
                                           "{\"joint_union\":0}"));
            preview::View v = doc_view(560, 860);
            v.azimuth_deg = 20;
            v.elevation_deg = 10;
            preview::View ve = v;
            frame_union(v, {&straight.mesh, &elbow.mesh});
            ve = v;
            save("fig8-junctions.png", preview::side_by_side({draw(straight.mesh, v), draw(elbow.mesh, ve)}, 24));
            // interior angle of the elbow: the union of the two nominal surfaces has a concave
            // corner Q = (r_At, 0, 1 - r_Bb); the blend fills it, reaching beyond Q along the bisector
            const double s2 = std::sqrt(0.5);
            const double inner = ray_reach(elbow.mesh, {0, 0, 1}, {s2, 0, -s2});
            const double corner = std::sqrt(rAt * rAt + rBb * rBb);
            const double outer = ray_reach(elbow.mesh, {0, 0, 1}, {-s2, 0, s2});
            std::printf("  90 degrees: interior bisector from P reaches the surface at %.4f; union corner at %.4f; "
                        "fill %.4f (%.2f r_P)\n",
                        inner, corner, inner - corner, (inner - corner) / rAt);
            std::printf("  90 degrees: outer elbow from P at %.4f (nominal rounded elbow %.2f)\n", outer, rBb);
            const Excess e = radial_excess(straight.mesh, 0.6, 1.4, [&](double z) {
                return z < 1 ? rAb + (rAt - rAb) * z : rBb + (rBt - rBb) * (z - 1);
            });
            std::printf("  180 degrees: max excess %+.4f (%+.1f%%), least %+.4f\n", e.max_excess, 100 * e.max_excess / rAt,
                        e.min_excess);
        }

        // (d), (e) the examples
        const double vd = 0.008, ve = 0.004;
        if (want('d')) {
            std::printf("(d) two-branch.json\n");
            std::string text = read_file(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/two-branch.json");
            const std::string from = "\"voxel_size\": 0.02";
            if (text.find(from) == std::string::npos) throw std::runtime_error("two-branch.json: voxel_size not found");
            text.replace(text.find(from), from.size(), "\"voxel_size\": " + fmt("%.4f", vd * voxel_scale));
            auto r = mesh_of(*engine, "two-branch", text);
            preview::View v = doc_view(720, 1000);
            v.azimuth_deg = 25;
            save("two-branch.png", draw(r.mesh, v));
        }
        if (want('e')) {
            std::printf("(e) sapling.json\n");
            std::string text = read_file(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/sapling.json");
            const std::string from = "\"voxel_size\": 0.02";
            if (text.find(from) == std::string::npos) throw std::runtime_error("sapling.json: voxel_size not found");
            text.replace(text.find(from), from.size(), "\"voxel_size\": " + fmt("%.4f", ve * voxel_scale));
            auto r = mesh_of(*engine, "sapling", text);
            preview::View v = doc_view(760, 1000);
            v.azimuth_deg = 35;
            save("sapling.png", draw(r.mesh, v));
            // the trunk's joints: z 1.2 has one continuation (shortened), z 2.3 two (not)
            auto trunk = [](double z) {
                return z < 1.2 ? 0.12 - 0.02 * z / 1.2 : z < 2.3 ? 0.1 - 0.02 * (z - 1.2) / 1.1 : 0.08 - 0.03 * (z - 2.3) / 0.9;
            };
            const Excess one = radial_excess(r.mesh, 1.0, 1.4, trunk, 0.25);
            const Excess two = radial_excess(r.mesh, 2.1, 2.5, trunk, 0.25, 0.0);  // x > 0: away from lateral 6
            std::printf("  trunk joint z 1.2 (one continuation, shortened): max excess %+.4f (%+.1f%% of 0.10) at z %.3f\n",
                        one.max_excess, 100 * one.max_excess / 0.1, one.max_z);
            std::printf("  trunk joint z 2.3 (two children at the tip, not shortened): max excess %+.4f (%+.1f%% of 0.08) at z %.3f\n",
                        two.max_excess, 100 * two.max_excess / 0.08, two.max_z);
        }

        // (f) a 100-internode generated tree
        if (want('f')) {
            std::printf("(f) gen_tree.py 100 --seed 1\n");
            const std::string skel = run_command("python3 '" + gen + "' 100 --seed 1");
            const std::string text = "{\"skeleton\": " + skel + ", \"mesh\": {\"voxel_size\": " +
                                     fmt("%.4f", 0.01 * voxel_scale) + "}}";
            auto r = mesh_of(*engine, "tree-100", text);
            preview::View v = doc_view(860, 1000);
            v.azimuth_deg = 30;
            v.elevation_deg = 10;
            save("tree-100.png", draw(r.mesh, v));
        }

        // (g) Hart & Baker cone blend (seed 000 section 2), figures 1-4, on the configuration
        // of its footnote 3: a vertical cone (length 3.8, radii 0.5 -> 0.3) and a horizontal
        // one (length 2, radii 0.2 -> 0.1) whose skeleton starts at the middle of the trunk's
        // skeleton. z is up; the branch points along +x. Figures measured on the field.
        if (want('g')) {
            std::printf("(g) cone-blend: seed 000 figures 1-4 (footnote 3 configuration)\n");
            const std::vector<Node> fn3 = {{0, -1, {0, 0, 0}, {0, 0, 3.8}, 0.5, 0.3}, {1, 0, {0, 0, 1.9}, {2, 0, 1.9}, 0.2, 0.1}};
            const double h = 0.008, zj = 1.9;
            auto trunk_nominal = [](double z) { return 0.5 - 0.2 * z / 3.8; };
            auto branch_nominal = [](double x) { return 0.2 - 0.05 * x; };
            struct Case {
                MeshRun r;
                DistanceField f;
            };
            auto run_case = [&](const std::string& name, const std::string& opts) {
                const std::string text = spec_json(fn3, h, "{\"type\":\"cone-blend\"," + opts + "}");
                MeshRun r = mesh_of(*engine, name, text);
                return Case{std::move(r), DistanceField(text)};
            };
            // the trunk's surface radius at the junction height, all around the far side of
            // the branch, and the branch's at 0.5 from the trunk axis
            auto trunk_report = [&](const char* label, const DistanceField& f) {
                double least = 1e30, at = 0;
                for (int deg = 20; deg <= 180; ++deg) {
                    const double r = trunk_radius(f, zj, deg);
                    if (r < least) {
                        least = r;
                        at = deg;
                    }
                }
                std::printf("  %-16s trunk at z %.1f (nominal %.3f): 180 deg %.4f, 120 deg %.4f, 90 deg %.4f, "
                            "60 deg %.4f; least %.4f at %.0f deg (%+.4f)\n",
                            label, zj, trunk_nominal(zj), trunk_radius(f, zj, 180), trunk_radius(f, zj, 120),
                            trunk_radius(f, zj, 90), trunk_radius(f, zj, 60), least, at, least - trunk_nominal(zj));
                // least excess over nominal within z in [1.4, 2.4], all around (the rays at
                // under ~30 degrees run inside the branch and never give the least)
                double wl = 1e30, wz = 0, wdeg = 0;
                for (int iz = 0; iz <= 100; ++iz) {
                    const double z = 1.4 + 0.01 * iz;
                    for (int deg = 20; deg <= 180; ++deg) {
                        const double d = trunk_radius(f, z, deg) - trunk_nominal(z);
                        if (d < wl) {
                            wl = d;
                            wz = z;
                            wdeg = deg;
                        }
                    }
                }
                std::printf("  %-16s least excess within z in [1.4, 2.4]: %+.4f at z %.2f, %.0f deg\n", "", wl, wz, wdeg);
                std::printf("  %-16s trunk at z %.1f across the plane x = 0:", "", zj);
                for (double deg : {80.0, 85.0, 88.0, 89.0, 89.5, 90.0, 91.0}) std::printf("  %.1f deg %.4f", deg, trunk_radius(f, zj, deg));
                std::printf("\n");
                std::printf("  %-16s trunk far side (180 deg) against nominal:", "");
                for (double z : {0.5, 1.0, 1.5, 1.9, 2.3, 2.8, 3.3})
                    std::printf("  z %.1f %+.4f", z, trunk_radius(f, z, 180) - trunk_nominal(z));
                std::printf("\n");
            };
            auto branch_report = [&](const char* label, const DistanceField& f, double x) {
                std::printf("  %-16s branch at x %.2f (nominal %.4f): up %.4f, down %.4f, side %.4f\n", label, x,
                            branch_nominal(x), f.reach({x, 0, zj}, {0, 0, 1}), f.reach({x, 0, zj}, {0, 0, -1}),
                            f.reach({x, 0, zj}, {0, 1, 0}));
            };

            // Figure 1: no swelling, spatial distance (left) and linear interpolation (right)
            {
                Case sd = run_case("fig1 spatial", "\"radius_blend\":\"spatial\",\"swelling\":false");
                Case li = run_case("fig1 linear", "\"radius_blend\":\"linear\",\"swelling\":false");
                preview::View v = doc_view(460, 700);
                v.azimuth_deg = 35;
                v.elevation_deg = 10;
                frame_union(v, {&sd.r.mesh, &li.r.mesh});
                save("cb-fig1-no-swelling.png", preview::side_by_side({draw(sd.r.mesh, v), draw(li.r.mesh, v)}, 24));
                trunk_report("spatial", sd.f);
                trunk_report("linear", li.f);
                branch_report("spatial", sd.f, 0.5);
                branch_report("linear", li.f, 0.5);
            }
            // Figures 2 and 3: cubic swelling, spatial (left) and linear (right), two views
            {
                Case sd = run_case("fig2 spatial", "\"radius_blend\":\"spatial\",\"swelling\":true");
                Case li = run_case("fig2 linear", "\"radius_blend\":\"linear\",\"swelling\":true");
                preview::View v = doc_view(460, 700);
                v.azimuth_deg = 35;
                v.elevation_deg = 10;
                frame_union(v, {&sd.r.mesh, &li.r.mesh});
                save("cb-fig2-swelling.png", preview::side_by_side({draw(sd.r.mesh, v), draw(li.r.mesh, v)}, 24));
                // from above (the trunk's upper part and top cap in front), framed on the junction,
                // lit from the top of the picture
                preview::View b = doc_view(460, 400);
                b.azimuth_deg = 0;
                b.elevation_deg = 80;
                b.light = {-0.3f, -0.35f, 0.89f};
                b.use_frame = true;
                b.frame_lo = {-0.55f, -0.55f, 1.9f};
                b.frame_hi = {1.6f, 0.55f, 1.9f};
                save("cb-fig3-swelling-above.png", preview::side_by_side({draw(sd.r.mesh, b), draw(li.r.mesh, b)}, 24));
                trunk_report("spatial", sd.f);
                trunk_report("linear", li.f);
                for (double x : {0.5, 0.8, 1.2}) {
                    branch_report("spatial", sd.f, x);
                    branch_report("linear", li.f, x);
                }
            }
            // The same without swelling, with a continuation (0, 0, 3.8)-(0, 0, 5), radii
            // 0.3 -> 0.2, on the trunk: the pair (trunk, continuation) joins the union
            {
                std::vector<Node> fn4 = fn3;
                fn4.push_back({2, 0, {0, 0, 3.8}, {0, 0, 5.0}, 0.3, 0.2});
                for (const char* basis : {"spatial", "linear"}) {
                    const DistanceField f(spec_json(
                        fn4, h, std::string("{\"type\":\"cone-blend\",\"swelling\":false,\"radius_blend\":\"") + basis + "\"}"));
                    std::printf("  with a continuation on the trunk, no swelling:\n");
                    trunk_report(basis, f);
                }
            }
            // Figure 4: reaction wood Delta r = 0.08 with the linear basis: gymnosperm
            // (compression wood below, left) and angiosperm (tension wood above, right)
            {
                Case gy = run_case("fig4 gymnosperm", "\"division\":\"gymnosperm\",\"reaction_wood\":0.08");
                Case an = run_case("fig4 angiosperm", "\"division\":\"angiosperm\",\"reaction_wood\":0.08");
                preview::View v = doc_view(560, 400);
                v.azimuth_deg = 0;
                v.elevation_deg = 0;
                v.use_frame = true;
                v.frame_lo = {-0.5f, -0.3f, 1.45f};
                v.frame_hi = {2.15f, 0.3f, 2.35f};
                save("cb-fig4-reaction-wood.png", preview::side_by_side({draw(gy.r.mesh, v), draw(an.r.mesh, v)}, 24));
                trunk_report("gymnosperm", gy.f);
                trunk_report("angiosperm", an.f);
                for (double x : {0.5, 1.0, 1.5}) {
                    branch_report("gymnosperm", gy.f, x);
                    branch_report("angiosperm", an.f, x);
                }
            }
        }

        // (h) the sapling example with both models
        if (want('h')) {
            std::printf("(h) sapling.json: blobtree and cone-blend\n");
            std::string text = read_file(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/sapling.json");
            const std::string from = "\"voxel_size\": 0.02", model = "\"model\": {\"type\": \"blobtree\", \"bulge_reduction\": true}";
            if (text.find(from) == std::string::npos || text.find(model) == std::string::npos)
                throw std::runtime_error("sapling.json: voxel_size or model not found");
            text.replace(text.find(from), from.size(), "\"voxel_size\": " + fmt("%.4f", ve * voxel_scale));
            auto blob = mesh_of(*engine, "sapling blobtree", text);
            text.replace(text.find(model), model.size(), "\"model\": {\"type\": \"cone-blend\"}");
            auto cone = mesh_of(*engine, "sapling cone-blend", text);
            preview::View v = doc_view(560, 760);
            v.azimuth_deg = 35;
            frame_union(v, {&blob.mesh, &cone.mesh});
            save("cb-sapling.png", preview::side_by_side({draw(blob.mesh, v), draw(cone.mesh, v)}, 24));
            // the continuation joint at z 1.2, closer, with lateral 3 leaving at z 0.6 (+x)
            preview::View c = doc_view(500, 500);
            c.azimuth_deg = 0;
            c.elevation_deg = 10;
            c.use_frame = true;
            c.frame_lo = {-0.2f, -0.2f, 0.5f};
            c.frame_hi = {0.5f, 0.2f, 1.45f};
            save("cb-sapling-joint.png", preview::side_by_side({draw(blob.mesh, c), draw(cone.mesh, c)}, 24));
            // cone-blend: the trunk's radius on the side of lateral 3 (+x) and opposite (-x)
            // about the end of internode 0 (z 1.2), and on the side of lateral 5 (-y) about
            // the end of internode 1 (z 2.3)
            const DistanceField f(text);
            auto trunk = [](double z) {
                return z < 1.2 ? 0.12 - 0.02 * z / 1.2 : z < 2.3 ? 0.1 - 0.02 * (z - 1.2) / 1.1 : 0.08 - 0.03 * (z - 2.3) / 0.9;
            };
            for (double z : {0.9, 1.1, 1.19, 1.21, 1.25})
                std::printf("  cone-blend trunk at z %.2f (nominal %.4f): +x %.4f, -x %.4f\n", z, trunk(z), trunk_radius(f, z, 0),
                            trunk_radius(f, z, 180));
            for (double z : {2.0, 2.29, 2.31, 2.35})
                std::printf("  cone-blend trunk at z %.2f (nominal %.4f): -y %.4f, +y %.4f\n", z, trunk(z), trunk_radius(f, z, -90),
                            trunk_radius(f, z, 90));
        }

        // (i) BlobTree operators (seed 001 sections 3.2-3.6): PCM ridges and collars, saw
        // cuts, scars, bends and blended texture coordinates. Surface figures are measured
        // on the summed field (BlobField: the kernels' math in double), not on the mesh.
        if (want('i')) {
            std::printf("(i) BlobTree operators\n");
            {
                const spec::Model dm;
                std::printf("  model defaults: pcm_width %g, pcm_bulge %g, collar_bulge %g, bend %g, bulge_factor %g\n",
                            dm.pcm_width, dm.pcm_bulge, dm.collar_bulge, dm.bend, dm.bulge_factor);
            }
            const double h = 0.003;
            auto end_of = [](V3d a, V3d d, double len) { return v_add(a, v_mul(d, len)); };
            auto print_components = [](const char* label, const TriMesh& m) {
                const Shells c = mesh_components(m);
                std::printf("  %-22s %zu connected shell(s), vertices:", label, c.sizes.size());
                for (size_t k = 0; k < c.sizes.size() && k < 8; ++k) std::printf(" %zu", c.sizes[k]);
                std::printf("%s", c.sizes.size() > 8 ? " ..." : "");
                if (c.sizes.size() > 1)
                    std::printf("; the smaller ones within x %.3f..%.3f, y %.3f..%.3f, z %.3f..%.3f", c.lo[0], c.hi[0], c.lo[1],
                                c.hi[1], c.lo[2], c.hi[2]);
                std::printf("\n");
            };

            // i1: a tip junction (Figures 10, 11): basal A and three branches at its tip,
            // B0 nearly as thick as A, B1 small, B2 in between
            const V3d P{0, 0, 1};
            const V3d d0 = v_dir(20, 0), d1 = v_dir(55, 180), d2 = v_dir(45, 90);
            const double L0 = 0.9, L1 = 0.7, L2 = 0.7;
            const std::vector<Node> junction = {
                {0, -1, {0, 0, 0}, P, 0.12, 0.10},
                {1, 0, P, end_of(P, d0, L0), 0.09, 0.06},
                {2, 0, P, end_of(P, d1, L1), 0.04, 0.025},
                {3, 0, P, end_of(P, d2, L2), 0.055, 0.035},
            };
            const std::string js = spec_json(junction, h), jr = spec_json(junction, h, "{\"junction\":\"ridge\"}");
            auto jsm = mesh_of(*engine, "junction smooth", js);
            auto jrm = mesh_of(*engine, "junction ridge", jr);
            {
                // front, from above the small branch B1 (left), and closer from nearly
                // overhead, into the crotches around B2 (at the back)
                preview::View v = doc_view(360, 360);
                v.azimuth_deg = -15;
                v.elevation_deg = 35;
                v.use_frame = true;
                v.frame_lo = {-0.25f, -0.2f, 0.78f};
                v.frame_hi = {0.3f, 0.25f, 1.3f};
                preview::View t = v;
                t.elevation_deg = 75;
                t.frame_lo = {-0.2f, -0.15f, 1.0f};
                t.frame_hi = {0.25f, 0.25f, 1.15f};
                save("bt-junction.png", stack({preview::side_by_side({draw(jsm.mesh, v), draw(jrm.mesh, v)}, 24),
                                               preview::side_by_side({draw(jsm.mesh, t), draw(jrm.mesh, t)}, 24)},
                                              24));
            }
            print_components("junction smooth", jsm.mesh);
            print_components("junction ridge", jrm.mesh);
            const BlobField fs(js), fr(jr);
            // The outer surface along rays from P between two branch axes, marched inwards
            // from 0.6 out (an internal cavity does not count): in the crotch.
            const V3d dirs[3] = {d0, d1, d2};
            const char* names[3] = {"B0", "B1", "B2"};
            auto outer = [&](const BlobField& f, V3d d) {
                const V3d far = v_add(P, v_mul(d, 0.6));
                if (f.at(far) > CM_ISO) return 0.6;
                return 0.6 - f.cross(far, v_mul(d, -1.0), 0.6);
            };
            auto crotches = [&](const char* label, const BlobField& f) {
                for (auto [i, j] : {std::pair{0, 1}, std::pair{0, 2}, std::pair{1, 2}}) {
                    double best = -1, at = 0, dmin = 1e30, dmin_at = 0, smin = 1e30;
                    for (int k = 0; k <= 200; ++k) {
                        const double s = k / 200.0;
                        const V3d d = v_unit(v_add(v_mul(dirs[i], 1 - s), v_mul(dirs[j], s)));
                        const double a = outer(fs, d), b = outer(f, d);
                        if (b - a > best) best = b - a, at = s;
                        if (b - a < dmin) dmin = b - a, dmin_at = s;
                        smin = std::min(smin, a);
                    }
                    std::printf("  %-22s crotch %s-%s (smooth: surface %.4f from P at its deepest): outer surface "
                                "%+.4f at most (s %.3f), %+.4f at least (s %.3f) against smooth\n",
                                label, names[i], names[j], smin, best, at, dmin, dmin_at);
                }
            };
            crotches("ridge", fr);
            std::printf("  crotch profiles (outer surface from P; s from the first axis to the second):\n");
            for (auto [i, j] : {std::pair{0, 1}, std::pair{0, 2}, std::pair{1, 2}}) {
                std::printf("    %s-%s", names[i], names[j]);
                for (int k = 10; k <= 36; k += 2) {
                    const double s = k / 40.0;
                    const V3d d = v_unit(v_add(v_mul(dirs[i], 1 - s), v_mul(dirs[j], s)));
                    std::printf(" %.2f:%.3f/%.3f", s, outer(fs, d), outer(fr, d));
                }
                std::printf("\n");
            }
            // the small branch's radius along its axis, sideways (-y), and the outer side of
            // the junction (+x, below B0; -y, the front) against height
            std::printf("  B1 radius sideways at s from P along its axis (nominal / smooth / ridge):");
            for (double s : {0.08, 0.10, 0.12, 0.14, 0.16, 0.20})
                std::printf("  %.2f: %.4f %.4f %.4f", s, 0.04 - 0.015 * s / L1, fs.cross(end_of(P, d1, s), {0, -1, 0}),
                            fr.cross(end_of(P, d1, s), {0, -1, 0}));
            std::printf("\n");
            std::printf("  B2 radius sideways (+x / -x) at s from P along its axis (nominal / smooth / ridge):");
            for (double s : {0.08, 0.10, 0.12, 0.14, 0.16, 0.20})
                std::printf("  %.2f: %.4f %.4f/%.4f %.4f/%.4f", s, 0.055 - 0.02 * s / L2, fs.cross(end_of(P, d2, s), {1, 0, 0}),
                            fs.cross(end_of(P, d2, s), {-1, 0, 0}), fr.cross(end_of(P, d2, s), {1, 0, 0}),
                            fr.cross(end_of(P, d2, s), {-1, 0, 0}));
            std::printf("\n");
            std::printf("  B0 radius sideways at s from P along its axis (nominal / smooth / ridge):");
            for (double s : {0.04, 0.06, 0.08, 0.10, 0.14})
                std::printf("  %.2f: %.4f %.4f %.4f", s, 0.09 - 0.03 * s / L0, fs.cross(end_of(P, d0, s), {0, -1, 0}),
                            fr.cross(end_of(P, d0, s), {0, -1, 0}));
            std::printf("\n");
            for (auto [label, dir] : {std::pair{"+x (below B0)", V3d{1, 0, 0}}, std::pair{"-y (front)", V3d{0, -1, 0}}}) {
                std::printf("  junction surface towards %s from the axis, z: smooth / ridge\n   ", label);
                for (int k = 0; k <= 15; ++k) {
                    const double z = 0.80 + 0.02 * k;
                    std::printf(" %.2f: %.4f/%.4f", z, fs.cross({0, 0, z}, dir), fr.cross({0, 0, z}, dir));
                    if (k == 7) std::printf("\n   ");
                }
                std::printf("\n");
            }
            // the same junction with the earlier defaults and a few other PCM parameters
            for (const char* opts : {"\"pcm_width\":0.25,\"pcm_bulge\":1.5", "\"pcm_width\":0.5,\"pcm_bulge\":1.5",
                                     "\"pcm_width\":0.25,\"pcm_bulge\":10"}) {
                const std::string t = spec_json(junction, h, std::string("{\"junction\":\"ridge\",") + opts + "}");
                const BlobField f(t);
                crotches(opts, f);
                std::printf("  %-22s B1 sideways at s 0.10 / 0.12: %.4f / %.4f; +x at z 0.90 / 0.96 / 1.00: %.4f / %.4f / %.4f\n",
                            "", f.cross(end_of(P, d1, 0.10), {0, -1, 0}),
                            f.cross(end_of(P, d1, 0.12), {0, -1, 0}), f.cross({0, 0, 0.90}, {1, 0, 0}),
                            f.cross({0, 0, 0.96}, {1, 0, 0}), f.cross({0, 0, 1.00}, {1, 0, 0}));
                print_components(opts, engine->run_text(t, {}).mesh().geometry);
            }

            // i2: a lateral starting inside its parent (the trunk): smooth and ridge (collar)
            const V3d Q{0, 0, 0.8}, dl = v_dir(60, 0);
            const double LL = 0.8;
            auto trunk_r = [](double z) { return 0.15 - 0.02 * z; };
            const std::vector<Node> lateral = {
                {0, -1, {0, 0, 0}, {0, 0, 2}, 0.15, 0.11},
                {1, 0, Q, end_of(Q, dl, LL), 0.04, 0.025},
            };
            const std::string ls = spec_json(lateral, h), lr = spec_json(lateral, h, "{\"junction\":\"ridge\"}");
            const std::string lr20 = spec_json(lateral, h, "{\"junction\":\"ridge\",\"collar_bulge\":20}");
            auto lsm = mesh_of(*engine, "lateral smooth", ls);
            auto lrm = mesh_of(*engine, "lateral ridge", lr);
            auto lrm20 = mesh_of(*engine, "lateral ridge cb 20", lr20);
            {
                // from the side (-y), the lateral to the right, and from above
                preview::View v = doc_view(300, 260);
                v.azimuth_deg = 0;
                v.elevation_deg = 0;
                v.use_frame = true;
                v.frame_lo = {0.0f, 0.0f, 0.74f};
                v.frame_hi = {0.4f, 0.0f, 1.08f};
                preview::View t = v;
                t.elevation_deg = 89;
                t.light = {-0.3f, 0.35f, 0.89f};
                t.frame_lo = {0.0f, -0.15f, 0.9f};
                t.frame_hi = {0.4f, 0.15f, 0.9f};
                save("bt-collar.png", stack({preview::side_by_side({draw(lsm.mesh, v), draw(lrm.mesh, v), draw(lrm20.mesh, v)}, 24),
                                             preview::side_by_side({draw(lsm.mesh, t), draw(lrm.mesh, t), draw(lrm20.mesh, t)}, 24)},
                                            24));
            }
            print_components("lateral ridge", lrm.mesh);
            {
                const BlobField f1(ls), f2(lr);
                const double s_out = trunk_r(0.8) / std::sin(60 * M_PI / 180);
                std::printf("  lateral: its axis leaves the trunk's nominal surface at s %.3f; radius sideways (-y) at s "
                            "(nominal / smooth / ridge):\n   ",
                            s_out);
                for (int k = 0; k <= 14; ++k) {
                    const double s = 0.12 + 0.02 * k;
                    std::printf(" %.2f: %.4f %.4f %.4f", s, 0.04 - 0.015 * s / LL, f1.cross(end_of(Q, dl, s), {0, -1, 0}),
                                f2.cross(end_of(Q, dl, s), {0, -1, 0}));
                    if (k % 5 == 4) std::printf("\n   ");
                }
                std::printf("\n");
                // the trunk away from the lateral (-x, the far side), against its nominal radius
                std::printf("  lateral: trunk radius on the far side (-x) against nominal, z (smooth / ridge):");
                for (double z : {0.1, 0.3, 0.6, 0.8, 1.0, 1.4, 1.8, 1.95})
                    std::printf("  %.2f: %+.4f %+.4f", z, f1.cross({0, 0, z}, {-1, 0, 0}) - trunk_r(z), f2.cross({0, 0, z}, {-1, 0, 0}) - trunk_r(z));
                std::printf("\n");
                // above and below the lateral, vertically from its axis
                std::printf("  lateral: surface above / below its axis at s (smooth; ridge):");
                for (double s : {0.18, 0.20, 0.22, 0.25, 0.30}) {
                    const V3d c = end_of(Q, dl, s);
                    const V3d up = v_dir(-30, 0), down = v_mul(up, -1.0);  // perpendicular to the axis, in the xz plane
                    std::printf("  %.2f: %.4f/%.4f; %.4f/%.4f", s, f1.cross(c, up), f1.cross(c, down), f2.cross(c, up), f2.cross(c, down));
                }
                std::printf("\n");
                for (double cb : {0.0, 1.0, 3.0, 8.0, 20.0}) {
                    const BlobField f(spec_json(lateral, h, "{\"junction\":\"ridge\",\"collar_bulge\":" + fmt("%g", cb) + "}"));
                    double best = -1, at = 0;
                    for (int k = 0; k <= 40; ++k) {
                        const double s = 0.12 + 0.005 * k, e = f.cross(end_of(Q, dl, s), {0, -1, 0}) - f1.cross(end_of(Q, dl, s), {0, -1, 0});
                        if (e > best) best = e, at = s;
                    }
                    std::printf("  lateral ridge, collar_bulge %g: largest sideways excess over smooth %+.4f at s %.3f\n", cb, best, at);
                }
            }

            // i3: missing organs (Figures 12, 13): a lateral (and its continuation, dropped)
            // pruned at half its length, and replaced by a scar: the default one and
            // {length 1, influence 3, depth 1} ("1/3/1")
            const double rl = 0.07;
            auto organ = [&](const std::string& extra) {
                std::vector<Node> n = {
                    {0, -1, {0, 0, 0}, {0, 0, 2}, 0.15, 0.11},
                    {1, 0, Q, end_of(Q, dl, LL), rl, 0.05, extra},
                    {2, 1, end_of(Q, dl, LL), end_of(end_of(Q, dl, LL), v_dir(40, 0), 0.5), 0.05, 0.03},
                };
                return spec_json(n, h);
            };
            const std::string ps = organ("\"pruned\":0.5"), ss = organ("\"scar\":true"),
                              sl = organ("\"scar\":{\"length\":1,\"influence\":3,\"depth\":1}"),
                              s_small = organ("\"scar\":{\"length\":1,\"influence\":2.5,\"depth\":1}"),
                              s_large = organ("\"scar\":{\"length\":1,\"influence\":4,\"depth\":1.3}");
            auto pm = mesh_of(*engine, "pruned 0.5", ps);
            auto sm = mesh_of(*engine, "scar", ss);
            auto slm = mesh_of(*engine, "scar 1/3/1", sl);
            // Figure 13's "variety of different sized scars": smaller and larger than the
            // default (BlobTreeOrgans.ScarsOfDifferentSizes measures the three)
            auto ssm = mesh_of(*engine, "scar 1/2.5/1", s_small);
            auto slg = mesh_of(*engine, "scar 1/4/1.3", s_large);
            {
                preview::View v = doc_view(300, 420);
                v.azimuth_deg = 55;
                v.elevation_deg = 15;
                v.use_frame = true;
                v.frame_lo = {-0.2f, -0.2f, 0.45f};
                v.frame_hi = {0.5f, 0.2f, 1.25f};
                preview::View w = v;
                w.azimuth_deg = 70;
                w.frame_lo = {-0.2f, -0.2f, 0.45f};
                w.frame_hi = {0.3f, 0.2f, 1.25f};
                save("bt-prune-scar.png",
                     preview::side_by_side({draw(pm.mesh, v), draw(ssm.mesh, w), draw(sm.mesh, w), draw(slg.mesh, w)}, 24));
                // wound healing (seed 000 section 5.1, future work): the same cut with its
                // callus roll at closure 0, 0.3, 0.6 and 1 (BlobTreeOrgans.CallusRollGrowsOverASawCut)
                std::vector<preview::Image> healing;
                preview::View cv = v;
                cv.azimuth_deg = 20;
                cv.elevation_deg = 35;
                cv.frame_lo = {0.0f, -0.2f, 0.75f};
                cv.frame_hi = {0.45f, 0.2f, 1.25f};
                for (const char* c : {"0", "0.3", "0.6", "1"}) {
                    auto cm = mesh_of(*engine, std::string("callus ") + c,
                                      organ(std::string("\"pruned\":{\"at\":0.5,\"callus\":") + c + "}"));
                    healing.push_back(draw(cm.mesh, cv));
                }
                save("bt-callus.png", preview::side_by_side(healing, 24));
            }
            {
                const BlobField fp(ps), f1(ss), f2(sl), fplain(spec_json({{0, -1, {0, 0, 0}, {0, 0, 2}, 0.15, 0.11}}, h));
                // the cut: the surface along the lateral's axis direction from points of its
                // section at s 0.3, on the axis and off it (sideways, y); the cut is at s 0.4
                std::printf("  pruned at 0.5 (cut at s 0.400): the cap along the axis from the section at s 0.3, "
                            "at y offset:");
                for (double y : {0.0, 0.02, 0.04, 0.06}) {
                    const V3d c = v_add(end_of(Q, dl, 0.3), {0, y, 0});
                    std::printf("  %.2f: s %.4f", y, 0.3 + fp.cross(c, dl));
                }
                std::printf("\n  pruned: field at the dropped continuation's middle %.4f\n",
                            fp.at(end_of(end_of(Q, dl, LL), v_dir(40, 0), 0.25)));
                // the scars: the surface along the lateral's axis from its start, and the
                // trunk's radius towards +x around the scar against the trunk alone
                for (auto [label, f, len] : {std::tuple{"scar default", &f1, 1.0}, std::tuple{"scar 1/3/1", &f2, 1.0}}) {
                    const double rp = trunk_r(0.8);
                    std::printf("  %-12s stub along the axis: surface at s %.4f (stub skeleton ends at s %.4f = r_parent %.3f "
                                "+ %.1f r_b)\n",
                                label, f->cross(Q, dl), rp + len * rl, rp, len);
                    std::printf("  %-12s trunk radius towards +x against the trunk alone, at z:", "");
                    double lo = 1e30, lo_z = 0;
                    for (int k = 0; k <= 60; ++k) {
                        const double z = 0.5 + 0.01 * k, e = f->cross({0, 0, z}, {1, 0, 0}) - fplain.cross({0, 0, z}, {1, 0, 0});
                        if (e < lo) lo = e, lo_z = z;
                        if (k % 10 == 0) std::printf(" %.2f: %+.4f", z, e);
                    }
                    std::printf("; least %+.4f at z %.2f\n", lo, lo_z);
                    // sideways (y) at the scar's height: the indentation around the stub
                    std::printf("  %-12s trunk radius towards +x at y offset (z 0.80):", "");
                    for (double y : {0.0, 0.04, 0.08, 0.12})
                        std::printf(" %.2f: %+.4f", y, f->cross({0, y, 0.8}, {1, 0, 0}) - fplain.cross({0, y, 0.8}, {1, 0, 0}));
                    std::printf("\n");
                }
                for (auto [label, m, f] : {std::tuple{"pruned", &pm.mesh, &fp}, std::tuple{"scar default", &sm.mesh, &f1},
                                           std::tuple{"scar 1/3/1", &slm.mesh, &f2}})
                    std::printf("  %-12s mesh vertices off the field's iso-surface by > 0.02: %zu of %zu\n", label,
                                off_iso(*m, *f, 0.02), m->vertex_count());
                // texture v around the scar (v is arc length from the root: on the trunk, z)
                auto v_near = [](const TriMesh& m, V3d c, double r) {
                    double lo = 1e30, hi = -1e30, dz = 0;
                    for (size_t i = 0; i < m.vertex_count() && !m.texcoords.empty(); ++i) {
                        const V3d p{m.positions[3 * i], m.positions[3 * i + 1], m.positions[3 * i + 2]};
                        const V3d d = v_add(p, v_mul(c, -1.0));
                        if (v_dot(d, d) > r * r) continue;
                        const double e = m.texcoords[2 * i + 1] - p[2];
                        if (e < lo) lo = e;
                        if (e > hi) hi = e;
                        dz = std::max(dz, std::fabs(e));
                    }
                    return std::array<double, 2>{lo, hi};
                };
                const V3d scar_c{trunk_r(0.8), 0, 0.8};
                for (auto [label, m] : {std::pair{"pruned", &pm.mesh}, std::pair{"scar default", &sm.mesh}, std::pair{"scar 1/3/1", &slm.mesh}}) {
                    const auto e = v_near(*m, scar_c, 0.1);
                    std::printf("  %-12s texture v - z on vertices within 0.1 of (%.3f, 0, 0.8): %+.4f .. %+.4f\n", label,
                                scar_c[0], e[0], e[1]);
                }
            }

            // i4: bend (Figure 14): a small tree with bend 0 and 30 degrees
            {
                const V3d t0{0, 0, 1.4};
                const V3d l2a{0, 0, 0.5}, l2d = v_dir(55, 0), l3a{0, 0, 0.95}, l3d = v_dir(60, 180);
                const V3d l2b = end_of(l2a, l2d, 1.0), l3b = end_of(l3a, l3d, 0.9);
                const std::vector<Node> tree = {
                    {0, -1, {0, 0, 0}, t0, 0.10, 0.08},
                    {1, 0, t0, {0, 0, 2.4}, 0.08, 0.05},                       // continuation: collinear, not bent
                    {2, 0, l2a, l2b, 0.045, 0.025},                            // laterals
                    {3, 0, l3a, l3b, 0.04, 0.022},
                    {4, 0, t0, end_of(t0, v_dir(40, 0), 0.8), 0.045, 0.025},   // a second child at the tip
                    {5, 2, l2b, end_of(l2b, v_dir(30, 0), 0.5), 0.025, 0.015}, // continuation of 2, turned
                    {6, 1, {0, 0, 1.9}, end_of({0, 0, 1.9}, v_dir(50, 180), 0.6), 0.035, 0.02},
                };
                const std::string b0 = spec_json(tree, 0.004), b30 = spec_json(tree, 0.004, "{\"bend\":30}");
                auto m0 = mesh_of(*engine, "bend 0", b0);
                auto m30 = mesh_of(*engine, "bend 30", b30);
                preview::View v = doc_view(420, 560);
                v.azimuth_deg = 0;
                v.elevation_deg = 5;
                frame_union(v, {&m0.mesh, &m30.mesh});
                save("bt-bend.png", preview::side_by_side({draw(m0.mesh, v), draw(m30.mesh, v)}, 24));
                const BlobField f0(b0), f30(b30);
                // the axis at the middle of the chord: the midpoint of the two surface crossings
                // along the bend's normal n (in the plane of the chord and the parent's axis,
                // pointing away from the parent's axis)
                struct Bent {
                    const char* name;
                    V3d a, b, parent_axis;
                    double rb, rt;
                };
                for (const Bent& bt : {Bent{"lateral 2", l2a, l2b, {0, 0, 1}, 0.045, 0.025},
                                       Bent{"lateral 3", l3a, l3b, {0, 0, 1}, 0.04, 0.022},
                                       Bent{"tip child 4", t0, end_of(t0, v_dir(40, 0), 0.8), {0, 0, 1}, 0.045, 0.025},
                                       Bent{"continuation 5", l2b, end_of(l2b, v_dir(30, 0), 0.5), l2d, 0.025, 0.015}}) {
                    const V3d ch = v_add(bt.b, v_mul(bt.a, -1.0));
                    const double len = std::sqrt(v_dot(ch, ch));
                    const V3d u = v_mul(ch, 1 / len);
                    const V3d n = v_unit(v_add(u, v_mul(bt.parent_axis, -1.0 / v_dot(u, bt.parent_axis))));
                    // n: perpendicular to u in the plane of u and the parent axis, away from the axis
                    const V3d nn = v_unit(v_add(v_mul(u, v_dot(u, bt.parent_axis)), v_mul(bt.parent_axis, -1.0)));
                    (void)n;
                    const double theta = 30 * M_PI / 180, R = len / (2 * std::sin(theta)), sag = R * (1 - std::cos(theta));
                    auto axis_offset = [&](const BlobField& f) {
                        const V3d mid = v_add(bt.a, v_mul(ch, 0.5));
                        const double span = 0.2;
                        const double up = span - f.cross(v_add(mid, v_mul(nn, span)), v_mul(nn, -1.0), 2 * span);
                        const double down = span - f.cross(v_add(mid, v_mul(nn, -span)), nn, 2 * span);
                        return 0.5 * (up - down);
                    };
                    std::printf("  %-14s chord %.3f: axis at the chord's middle, off the chord towards n: bend 0 %+.4f, "
                                "bend 30 %+.4f (a 30-degree arc: %.4f); tip surface along the chord past b: %.4f / %.4f "
                                "(r_t %.3f)\n",
                                bt.name, len, axis_offset(f0), axis_offset(f30), sag, f0.cross(bt.b, u), f30.cross(bt.b, u), bt.rt);
                }
            }

            // i5: blended texture coordinates (section 3.6) on sapling.json with ridge junctions
            {
                std::string text = read_file(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/sapling.json");
                const std::string from = "\"voxel_size\": 0.02", model = "\"model\": {\"type\": \"blobtree\", \"bulge_reduction\": true}";
                if (text.find(from) == std::string::npos || text.find(model) == std::string::npos)
                    throw std::runtime_error("sapling.json: voxel_size or model not found");
                text.replace(text.find(from), from.size(), "\"voxel_size\": " + fmt("%.4f", 0.004 * voxel_scale));
                text.replace(text.find(model), model.size(), "\"model\": {\"type\": \"blobtree\", \"junction\": \"ridge\"}");
                auto r = mesh_of(*engine, "sapling ridge", text);
                const TriMesh& m = r.mesh;
                // a checker of 8 cells around each branch (u) by 0.1 spec units along it (v)
                auto checker = [](double u, double v) {
                    const long a = long(std::floor(u * 8)), b = long(std::floor(v / 0.1));
                    return ((a + b) & 1) ? preview::Rgb{116, 84, 60} : preview::Rgb{232, 216, 190};
                };
                // the whole tree; the fork at z 2.3 and the top fork; lateral 3's junction from
                // behind (+y), where the texture's seam (u = 0, on each branch's +y side) is
                preview::View v = doc_view(220, 420);
                v.azimuth_deg = 35;
                v.texture = checker;
                preview::View c = doc_view(260, 420);
                c.azimuth_deg = 35;
                c.elevation_deg = 20;
                c.texture = checker;
                c.use_frame = true;
                c.frame_lo = {-0.25f, -0.2f, 2.05f};
                c.frame_hi = {0.3f, 0.2f, 3.45f};
                preview::View b = c;
                b.azimuth_deg = 180;
                b.elevation_deg = 10;
                b.frame_lo = {-0.15f, 0.0f, 0.35f};
                b.frame_hi = {0.4f, 0.0f, 1.15f};
                save("bt-texture.png", preview::side_by_side({draw(m, v), draw(m, c), draw(m, b)}, 24));
                // continuity: mesh edges whose texcoords jump (u taken modulo 1), sorted by
                // where they are: at a cap's pole (a leaf's tip or the root's base, where u
                // is undefined), near a branching point, or elsewhere
                if (m.texcoords.size() != 2 * m.vertex_count()) throw std::runtime_error("sapling: no texcoords");
                const spec::TreeSpec sp = spec::parse_text(text);
                std::vector<V3d> poles, forks;
                for (const auto& n : sp.internodes) {
                    bool leaf = true;
                    for (const auto& c : sp.internodes) leaf = leaf && !(c.parent && *c.parent == n.id);
                    if (leaf) poles.push_back({n.end[0], n.end[1], n.end[2]});
                    if (!n.parent) poles.push_back({n.start[0], n.start[1], n.start[2]});
                    else forks.push_back({n.start[0], n.start[1], n.start[2]});
                }
                auto nearest = [](const std::vector<V3d>& ps, V3d q) {
                    double d = 1e30;
                    for (const V3d& p : ps) d = std::min(d, std::sqrt(v_dot(v_sub(p, q), v_sub(p, q))));
                    return d;
                };
                size_t edges = 0, vjump = 0, at_pole = 0, at_fork = 0, other = 0;
                double umax_fork = 0;
                for (size_t t = 0; t < m.triangle_count(); ++t)
                    for (int k = 0; k < 3; ++k) {
                        const uint32_t i = m.indices[3 * t + size_t(k)], j = m.indices[3 * t + size_t((k + 1) % 3)];
                        if (i > j) continue;
                        ++edges;
                        double du = std::fabs(m.texcoords[2 * i] - m.texcoords[2 * j]);
                        du = std::min(du, 1 - du);
                        const double dv = std::fabs(m.texcoords[2 * i + 1] - m.texcoords[2 * j + 1]);
                        if (dv > 0.02) ++vjump;
                        if (du <= 0.05) continue;
                        const V3d q{m.positions[3 * i], m.positions[3 * i + 1], m.positions[3 * i + 2]};
                        if (nearest(poles, q) < 0.1) ++at_pole;
                        else if (nearest(forks, q) < 0.3) ++at_fork, umax_fork = std::max(umax_fork, du);
                        else ++other;
                    }
                std::printf("  sapling ridge texcoords: %zu edges; jumps in v > 0.02: %zu; jumps in u > 0.05 (mod 1): %zu within 0.1 "
                            "of a cap's pole, %zu within 0.3 of a branching point (largest %.3f), %zu elsewhere\n",
                            edges, vjump, at_pole, at_fork, umax_fork, other);
                // v against arc length on the trunk away from its joints (v = z there)
                double vmax = 0;
                for (size_t i = 0; i < m.vertex_count(); ++i) {
                    const double x = m.positions[3 * i], y = m.positions[3 * i + 1], z = m.positions[3 * i + 2];
                    if (z < 0.1 || z > 0.4 || x * x + y * y > 0.2 * 0.2) continue;
                    vmax = std::max(vmax, std::fabs(m.texcoords[2 * i + 1] - z));
                }
                std::printf("  trunk z 0.1..0.4: |v - z| <= %.5f\n", vmax);
            }
        }

        // (y) Figures 10-11's panels (issue 27 part 2): the tip junction of (i) as the union of
        // its internodes, the summation blend, PCM before the offsets of eqs 6-7 and PCM with
        // them (the ridge junction), from the front; the ridges' height on the sections
        // through the junction between each pair of branches.
        if (want('y')) {
            std::printf("(y) Figures 10-11: union, blend, PCM before the offsets, PCM\n");
            const double h = 0.004;
            auto end_of = [](V3d a, V3d d, double len) { return v_add(a, v_mul(d, len)); };
            const V3d P{0, 0, 1};
            const V3d d0 = v_dir(20, 0), d1 = v_dir(55, 180), d2 = v_dir(45, 90);
            const std::vector<Node> junction = {
                {0, -1, {0, 0, 0}, P, 0.12, 0.10},
                {1, 0, P, end_of(P, d0, 0.9), 0.09, 0.06},
                {2, 0, P, end_of(P, d1, 0.7), 0.04, 0.025},
                {3, 0, P, end_of(P, d2, 0.7), 0.055, 0.035},
            };
            // the union: the joint compensation's J = 1 over the whole junction
            const std::string su = spec_json(junction, h, "{\"junction\":\"smooth\",\"joint_union\":8}");
            const std::string sb = spec_json(junction, h, "{\"junction\":\"smooth\",\"joint_union\":0}");
            const std::string sp0 = spec_json(junction, h, "{\"junction\":\"ridge\",\"ridge_offsets\":false}");
            const std::string sp = spec_json(junction, h, "{\"junction\":\"ridge\"}");
            auto mu = mesh_of(*engine, "union", su);
            auto mb = mesh_of(*engine, "blend", sb);
            auto mp0 = mesh_of(*engine, "PCM before offsets", sp0);
            auto mp = mesh_of(*engine, "PCM", sp);
            preview::View v = doc_view(300, 330);
            v.azimuth_deg = -15;
            v.elevation_deg = 35;
            v.use_frame = true;
            v.frame_lo = {-0.25f, -0.2f, 0.78f};
            v.frame_hi = {0.3f, 0.25f, 1.3f};
            save("bt-ridge-panels.png",
                 preview::side_by_side({draw(mu.mesh, v), draw(mb.mesh, v), draw(mp0.mesh, v), draw(mp.mesh, v)}, 18));
            for (const auto* m : {&mu, &mb, &mp0, &mp}) {
                const test::MeshReport r = test::check_mesh(m->mesh);
                std::printf("  %-22s mesh %s: %s\n", m == &mu ? "union" : m == &mb ? "blend" : m == &mp0 ? "PCM before offsets" : "PCM",
                            test::is_valid_solid(r) ? "valid" : "INVALID", r.summary().c_str());
            }
            const BlobField fb(sb), fs(spec_json(junction, h, "{\"junction\":\"smooth\"}"));
            const V3d dirs[3] = {d0, d1, d2};
            const char* names[3] = {"B0", "B1", "B2"};
            const double rb[3] = {0.09, 0.04, 0.055};
            auto height = [&](const BlobField& f, const BlobField& ref, int i, int j) {
                double best = -1;
                for (int k = 1; k < 100; ++k) {
                    const double t = k / 100.0;
                    const V3d d = v_unit(v_add(v_mul(dirs[i], 1 - t), v_mul(dirs[j], t)));
                    best = std::max(best, f.cross(P, d, 0.6) - ref.cross(P, d, 0.6));
                }
                return best / std::min(rb[i], rb[j]);
            };
            for (const char* opts : {"", ",\"pcm_bulge\":10", ",\"pcm_bulge\":50", ",\"pcm_width\":0.25",
                                     ",\"pcm_width\":0.25,\"pcm_bulge\":50", ",\"pcm_width\":0.35,\"pcm_bulge\":50"}) {
                const BlobField fr(spec_json(junction, h, std::string("{\"junction\":\"ridge\"") + opts + "}"));
                std::printf("  ridge%-34s over the blend / the default smooth junction, in the smaller radius:", opts);
                for (auto [i, j] : {std::pair{0, 1}, std::pair{0, 2}, std::pair{1, 2}})
                    std::printf("  %s-%s %.0f%% / %.0f%%", names[i], names[j], 100 * height(fr, fb, i, j), 100 * height(fr, fs, i, j));
                std::printf("\n");
            }
        }

        // (B) seed 001 Figure 3, "A model built from the BlobTree": one small tree that uses
        // every operator of the builder (proto/examples/blobtree-operators.json), each
        // vertex coloured by the BlobTree nodes its surface comes from (the terms' fields
        // there as weights), and the tree of operators printed (docs/model.md).
        if (want('B')) {
            std::printf("(B) Figure 3: a model built from the BlobTree\n");
            const std::string spec = read_file(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/blobtree-operators.json");
            auto r = mesh_of(*engine, "operators", spec);
            const BlobField f(spec);
            const test::BlobTreeListing L = test::blobtree_listing(f.prog);
            for (size_t i = 0; i < L.terms.size(); ++i)
                std::printf("  term %zu (internode %d): %s\n", i, f.prog.bounds[i].internode, L.terms[i].text.c_str());
            std::printf("  nodes:");
            for (const auto& [k, n] : L.nodes) std::printf(" %s %d,", k.c_str(), n);
            std::printf("\n");
            // the colour of a term by the node that makes it: saw cut, scar, ridge junction,
            // collar, bent cone, plain cone (the summation blend's leaves)
            std::vector<std::array<double, 3>> colour;
            size_t kinds[6] = {};
            for (const auto& t : L.terms) {
                const auto has = [&](const char* k) { return t.nodes.count(k) > 0; };
                const int kind = has("min") ? 0 : has("negative") ? 1 : has("pcm") ? 2 : has("pcm-contact") ? 3 : has("bend") ? 4 : 5;
                static const std::array<double, 3> palette[6] = {{205, 70, 60},  {95, 160, 75},  {70, 120, 205},
                                                                 {60, 170, 175}, {225, 150, 60}, {214, 197, 176}};
                colour.push_back(palette[kind]);
                ++kinds[kind];
            }
            std::printf("  terms by colour: saw cut %zu, scar %zu, ridge junction %zu, collar %zu, bent cone %zu, cone %zu\n",
                        kinds[0], kinds[1], kinds[2], kinds[3], kinds[4], kinds[5]);
            TriMesh m = r.mesh;
            m.texcoords.clear();
            m.colors.assign(3 * m.vertex_count(), 0);
            for (size_t v = 0; v < m.vertex_count(); ++v) {
                const double x = m.positions[3 * v], y = m.positions[3 * v + 1], z = m.positions[3 * v + 2];
                std::array<double, 3> c{0, 0, 0};
                double wsum = 0;
                for (size_t i = 0; i < f.prog.size(); ++i) {
                    const double t = fieldd::term_field_d(x, y, z, f.prog.prims.data() + size_t(f.prog.bounds[i].slot) * CM_PRIM_STRIDE);
                    const double w = t * t;  // the dominant node's colour, blended where two meet
                    for (int k = 0; k < 3; ++k) c[size_t(k)] += w * colour[i][size_t(k)];
                    wsum += w;
                }
                for (int k = 0; k < 3; ++k)
                    m.colors[3 * v + size_t(k)] = uint8_t(std::clamp(wsum > 0 ? c[size_t(k)] / wsum : 214.0, 0.0, 255.0));
            }
            preview::View v = doc_view(400, 820);
            v.azimuth_deg = -25;
            v.elevation_deg = 14;
            v.base = {255, 255, 255};
            v.ambient = 0.45f;
            preview::View c = doc_view(560, 820);
            c.base = v.base;
            c.ambient = v.ambient;
            c.azimuth_deg = -35;
            c.elevation_deg = 30;
            c.use_frame = true;
            c.frame_lo = {-0.45f, -0.45f, 0.35f};
            c.frame_hi = {0.35f, 0.2f, 2.15f};
            save("bt-fig3-operators.png", preview::side_by_side({draw(m, v), draw(m, c)}, 24));
        }

        // (C) seed 001 Figure 4, "Precise contact modeling": the section y = 0 through a
        // ridge fork's two branches (the set-up of SeedFigures.Fig4PcmDeformsByRegion), the
        // PCM term's deformation d of each point's own branch (the one of larger field, where
        // it is present) by the other, sampled from the kernels' PCM2 term: red d < 0
        // (interpenetration), blue d > 0 (propagation), pale where d = 0; grey the branches'
        // undeformed surfaces, black the deformed ones (the contact surface between them).
        if (want('C')) {
            std::printf("(C) Figure 4: precise contact modelling\n");
            const V3d P{0, 0, 0.3};
            const std::vector<Node> fork = {
                {0, -1, {0, 0, 0}, P, 0.12, 0.10},
                {1, 0, P, v_add(P, v_mul(v_dir(35, 0), 0.7)), 0.08, 0.06},
                {2, 0, P, v_add(P, v_mul(v_dir(35, 180), 0.7)), 0.08, 0.06},
            };
            const BlobField f(spec_json(fork, 0.004, "{\"junction\":\"ridge\"}"));
            std::vector<float> pcm;
            for (const auto& b : f.prog.bounds)
                if (b.opcode == CM_OP_PCM2) {
                    const float* H = f.prog.prims.data() + size_t(b.slot) * CM_PRIM_STRIDE;
                    pcm.assign(H, H + CM_PRIM_STRIDE * (1 + size_t(H[CM_PCM_ITEM_SLOTS])));
                }
            if (pcm.size() != 3 * CM_PRIM_STRIDE) throw std::runtime_error("Figure 4: no PCM2 term of two plain cones");
            // each branch deformed by the other: the term with one member and the other as contact
            std::vector<float> d0 = pcm, d1 = pcm;
            d0[CM_PCM_M] = d1[CM_PCM_M] = 1.0f;
            std::copy(pcm.begin() + 2 * CM_PRIM_STRIDE, pcm.end(), d1.begin() + CM_PRIM_STRIDE);
            std::copy(pcm.begin() + CM_PRIM_STRIDE, pcm.begin() + 2 * CM_PRIM_STRIDE, d1.begin() + 2 * CM_PRIM_STRIDE);
            const double w = pcm[CM_PCM_W], k = pcm[CM_PCM_K], bulge = model::pcm_bulge_max(w, k);
            std::printf("  w %.2f, k %.0f: the bulge's largest deformation %.4f field units\n", w, k, bulge);
            const double x0 = -0.42, x1 = 0.42, z0 = 0.12, z1 = 0.84, px = 0.0008;
            const int W = int(std::lround((x1 - x0) / px)), H = int(std::lround((z1 - z0) / px));
            struct S {
                double f0, f1, g0, g1;
            };
            std::vector<S> grid(size_t(W + 1) * size_t(H + 1));
            auto T = [](const float* t, double x, double z) { return fieldd::term_field_d(x, 0, z, t); };
            for (int j = 0; j <= H; ++j)
                for (int i = 0; i <= W; ++i) {
                    const double x = x0 + i * px, z = z1 - j * px;
                    grid[size_t(j) * size_t(W + 1) + size_t(i)] = {T(pcm.data() + CM_PRIM_STRIDE, x, z),
                                                                  T(pcm.data() + 2 * CM_PRIM_STRIDE, x, z), T(d0.data(), x, z),
                                                                  T(d1.data(), x, z)};
                }
            preview::Image im(W, H, {255, 255, 255});
            size_t inter = 0, prop = 0;
            auto mix = [](preview::Rgb a, preview::Rgb b, double t) {
                t = std::clamp(t, 0.0, 1.0);
                return preview::Rgb{uint8_t(a.r + (b.r - a.r) * t), uint8_t(a.g + (b.g - a.g) * t), uint8_t(a.b + (b.b - a.b) * t)};
            };
            for (int j = 0; j < H; ++j)
                for (int i = 0; i < W; ++i) {
                    // the pixel's colour from its centre: the four corners' mean
                    S s{0, 0, 0, 0};
                    for (int c = 0; c < 4; ++c) {
                        const S& q = grid[size_t(j + c / 2) * size_t(W + 1) + size_t(i + c % 2)];
                        s.f0 += q.f0 / 4, s.f1 += q.f1 / 4, s.g0 += q.g0 / 4, s.g1 += q.g1 / 4;
                    }
                    const bool own0 = s.f0 >= s.f1;
                    const double fo = own0 ? s.f0 : s.f1, d = (own0 ? s.g0 : s.g1) - fo;
                    if (fo < CM_ISO / 2) continue;  // neither branch present: white
                    const preview::Rgb pale = fo >= CM_ISO ? preview::Rgb{236, 228, 214} : preview::Rgb{255, 255, 255};
                    preview::Rgb c = pale;
                    if (d < -1e-7) c = mix(pale, {200, 45, 40}, 0.35 + 0.65 * (-d / 0.25)), ++inter;
                    else if (d > 1e-7) c = mix(pale, {40, 90, 200}, 0.35 + 0.65 * (d / bulge)), ++prop;
                    im.set(i, j, c);
                }
            // contours: where a value crosses iso between a pixel's corners
            auto contour = [&](auto value, preview::Rgb c, int thick, bool dashed) {
                for (int j = 0; j < H; ++j)
                    for (int i = 0; i < W; ++i) {
                        if (dashed && ((i + j) / 9) % 2) continue;
                        bool lo = false, hi = false;
                        for (int q = 0; q < 4; ++q) {
                            const double v = value(grid[size_t(j + q / 2) * size_t(W + 1) + size_t(i + q % 2)]);
                            (v > CM_ISO ? hi : lo) = true;
                        }
                        if (!(lo && hi)) continue;
                        for (int dy = -thick; dy <= thick; ++dy)
                            for (int dx = -thick; dx <= thick; ++dx)
                                if (i + dx >= 0 && i + dx < W && j + dy >= 0 && j + dy < H) im.set(i + dx, j + dy, c);
                    }
            };
            contour([](const S& s) { return s.f0; }, {120, 120, 120}, 0, true);
            contour([](const S& s) { return s.f1; }, {120, 120, 120}, 0, true);
            // the deformed branches' surfaces, each where it is its point's own branch
            contour([](const S& s) { return s.f0 >= s.f1 ? s.g0 : 0.0; }, {20, 20, 20}, 1, false);
            contour([](const S& s) { return s.f1 > s.f0 ? s.g1 : 0.0; }, {20, 20, 20}, 1, false);
            std::printf("  section %d x %d px (%.4f per px): %zu px interpenetration, %zu px propagation\n", W, H, px, inter, prop);
            save("bt-fig4-pcm.png", im);
        }

        // (G) seed 001 Figure 6, "Bulge when two line segments with coincident end points
        // are blended": two segments of radius 0.1 meeting at P = (0, 0, 1), summed with
        // "bulge_reduction": false, straight (left) and at 90 degrees (right).
        if (want('G')) {
            std::printf("(G) Figure 6: bulge of two segments with coincident end points\n");
            const double r = 0.1, h = 0.003;
            auto straight = mesh_of(*engine, "segments 180", spec_json({{0, -1, {0, 0, 0}, {0, 0, 1}, r, r}, {1, 0, {0, 0, 1}, {0, 0, 2}, r, r}}, h, "{\"bulge_reduction\":false}"));
            auto elbow = mesh_of(*engine, "segments 90", spec_json({{0, -1, {0, 0, 0}, {0, 0, 1}, r, r}, {1, 0, {0, 0, 1}, {1, 0, 1}, r, r}}, h, "{\"bulge_reduction\":false}"));
            const Excess e = radial_excess(straight.mesh, 0.5, 1.5, [r](double) { return r; });
            const double R = r / std::sqrt(1 - std::cbrt(0.5));
            std::printf("  straight: largest radius %.4f at z %.3f (+%.1f%% of r); two Wyvill fields summed at P: %.4f\n",
                        e.max_radius, e.max_z, 100 * e.max_excess / r, R * std::sqrt(1 - std::cbrt(0.25)));
            preview::View v = doc_view(380, 560);
            v.azimuth_deg = 0;
            v.elevation_deg = 8;
            v.use_frame = true;
            v.frame_lo = {-0.2f, -0.2f, 0.45f};
            v.frame_hi = {0.2f, 0.2f, 1.55f};
            preview::View u = v;
            u.frame_lo = {-0.2f, -0.2f, 0.45f};
            u.frame_hi = {0.55f, 0.2f, 1.3f};
            save("bt-fig6-bulge.png", preview::side_by_side({draw(straight.mesh, v), draw(elbow.mesh, u)}, 24));
        }

        // (P) seed 001 Figure 15, "A poplar tree model using PCM to simulate the branch bark
        // ridges": the lombardy-poplar preset with ridge junctions, leafless, its bark maps
        // times the ridge darkening (docs/bark.md), whole and close on forks.
        if (want('P')) {
            std::printf("(P) Figure 15: a poplar with branch bark ridges\n");
            const double voxel = std::getenv("FIG15_VOXEL") ? std::atof(std::getenv("FIG15_VOXEL")) : 0.005;
            auto poplar = [&](const char* junction) {
                return std::string("{\"species\":\"lombardy-poplar\",\"seed\":1,\"mesh\":{\"voxel_size\":") +
                       fmt("%.4f", voxel * voxel_scale) + ",\"max_error\":0},\"model\":{\"junction\":\"" + junction +
                       "\",\"joint_union\":0},\"foliage\":{\"enabled\":false},\"material\":{\"type\":\"bark\"}}";
            };
            const std::string spec = poplar("ridge");
            auto r = mesh_of(*engine, "poplar ridge", spec);
            const auto lo = r.mesh.lo(), hi = r.mesh.hi();
            std::printf("  extent x %.2f..%.2f y %.2f..%.2f z %.2f..%.2f\n", lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]);
            const spec::TreeSpec ts = spec::parse(nlohmann::json::parse(spec));
            // the fork with the thickest basal internode: the close-ups
            const Skeleton sk = Skeleton::from_spec(ts);
            const auto& N = sk.internodes();
            size_t forks = 0;
            int best = -1;
            double best_score = 0;
            auto unit_of = [&](const Internode& c) {
                return v_unit(v_sub({c.end[0], c.end[1], c.end[2]}, {c.start[0], c.start[1], c.start[2]}));
            };
            for (size_t i = 0; i < N.size(); ++i) {
                std::vector<uint32_t> tips;
                for (uint32_t c : N[i].children)
                    if (N[c].continuation) tips.push_back(c);
                if (tips.size() < 2) continue;
                ++forks;
                // the smaller of the two widest-apart branches' base radii, at 20 degrees or more
                double score = 0;
                for (uint32_t x : tips)
                    for (uint32_t y : tips)
                        if (x < y && v_dot(unit_of(N[x]), unit_of(N[y])) < std::cos(20 * M_PI / 180))
                            score = std::max(score, std::min(N[x].base_radius, N[y].base_radius));
                if (score > best_score) best_score = score, best = int(i);
            }
            if (best < 0) throw std::runtime_error("Figure 15: the poplar has no fork");
            const Internode& A = N[size_t(best)];
            const V3d P{A.end[0], A.end[1], A.end[2]};
            std::vector<V3d> axes;
            for (uint32_t c : A.children)
                if (N[c].continuation) axes.push_back(v_unit(v_sub({N[c].end[0], N[c].end[1], N[c].end[2]}, P)));
            // facing the plane of the two widest-apart branches, from the side of the crotch
            V3d a0 = axes[0], a1 = axes[1];
            for (const V3d& x : axes)
                for (const V3d& y : axes)
                    if (v_dot(x, y) < v_dot(a0, a1)) a0 = x, a1 = y;
            V3d n{a0[1] * a1[2] - a0[2] * a1[1], a0[2] * a1[0] - a0[0] * a1[2], a0[0] * a1[1] - a0[1] * a1[0]};
            if (n[1] > 0) n = v_mul(n, -1.0);
            std::printf("  %zu forks; close-ups on internode %lld's (tip radius %.4f, at z %.3f), branches %.0f degrees apart\n",
                        forks, (long long)A.id, A.tip_radius, P[2], std::acos(std::clamp(v_dot(a0, a1), -1.0, 1.0)) * 180 / M_PI);
            // a mesh cut to the ball of radius rad around P, so no other branch stands in front
            auto ball = [&](const TriMesh& m, double rad) {
                TriMesh c = m;
                c.indices.clear();
                auto in = [&](uint32_t v) {
                    const double dx = m.positions[3 * v] - P[0], dy = m.positions[3 * v + 1] - P[1], dz = m.positions[3 * v + 2] - P[2];
                    return dx * dx + dy * dy + dz * dz < rad * rad;
                };
                for (size_t t = 0; t < m.triangle_count(); ++t)
                    if (in(m.indices[3 * t]) && in(m.indices[3 * t + 1]) && in(m.indices[3 * t + 2]))
                        c.indices.insert(c.indices.end(), m.indices.begin() + 3 * t, m.indices.begin() + 3 * t + 3);
                return c;
            };
            auto frame = [&](preview::View& v, double half, V3d c) {
                v.use_frame = true;
                v.frame_lo = {float(c[0] - half), float(c[1] - half), float(c[2] - half)};
                v.frame_hi = {float(c[0] + half), float(c[1] + half), float(c[2] + half)};
                v.azimuth_deg = std::atan2(n[0], -n[1]) * 180 / M_PI;
                v.elevation_deg = 10;
            };
            preview::View whole = doc_view(420, 1040);
            whole.texture_times_colors = true;
            whole.ambient = 0.5f;
            texture_with_bark_map(whole, "lombardy-poplar", ts, *r.RunResult::mesh().material);
            whole.azimuth_deg = std::atan2(n[0], -n[1]) * 180 / M_PI;
            whole.elevation_deg = 6;
            whole.margin = 0.02;
            preview::View fork = whole;
            fork.width = 600;
            fork.height = 560;
            frame(fork, 9 * A.tip_radius, P);
            // the crotch's geometry alone (no texture, no darkening), ridge and summation
            // blend, meshed finer
            preview::View crotch = doc_view(288, 456);
            frame(crotch, 3.2 * A.tip_radius, P);
            crotch.vertex_colors = false;
            const double fine = std::getenv("FIG15_FINE") ? std::atof(std::getenv("FIG15_FINE")) : 0.0015;
            auto fine_spec = [&](const char* junction) {
                nlohmann::json d = nlohmann::json::parse(poplar(junction));
                d["mesh"]["voxel_size"] = fine * voxel_scale;
                d["material"] = {{"type", "plain"}};
                return d.dump();
            };
            auto rf = mesh_of(*engine, "poplar ridge fine", fine_spec("ridge"));
            auto sf = mesh_of(*engine, "poplar smooth fine", fine_spec("smooth"));
            const preview::Image right =
                stack({draw(ball(r.mesh, 12 * A.tip_radius), fork),
                       preview::side_by_side({draw(ball(rf.mesh, 7 * A.tip_radius), crotch), draw(ball(sf.mesh, 7 * A.tip_radius), crotch)}, 24)},
                      24);
            save("bt-fig15-poplar.png", preview::side_by_side({draw(r.mesh, whole), right}, 24));
            size_t dark = 0;
            for (size_t i = 0; i < r.mesh.vertex_count(); ++i) dark += !r.mesh.colors.empty() && r.mesh.colors[3 * i] < 255;
            std::printf("  %zu of %zu vertices darkened by the ridges\n", dark, r.mesh.vertex_count());
        }

        // (k) particle flow (issue 7; seed 000 section 3, Figs 5-6): the two-branch tree of
        // the paper's footnote with texture coordinates from the flow's trails, as a checker
        // and as grain lines (one line per 1/24 of a loop: the trails' paths), beside the
        // blended coordinates of seed 001 for comparison.
        if (want('k')) {
            std::printf("(k) particle flow texture coordinates\n");
            std::string text = read_file(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/two-branch.json");
            nlohmann::json doc = nlohmann::json::parse(text);
            doc["mesh"] = {{"voxel_size", 0.01 * voxel_scale}, {"uv", "flow"}};
            auto flowm = mesh_of(*engine, "two-branch uv flow", doc.dump());
            std::printf("  tips %zu of %zu reached; %.1f%% of vertices within max_link of a trail\n", flowm.RunResult::mesh().tips_reached,
                        flowm.RunResult::mesh().tips_total, 100 * flowm.RunResult::mesh().uv->coverage);
            doc["mesh"]["uv"] = "blend";
            auto blend = mesh_of(*engine, "two-branch uv blend", doc.dump());
            auto checker = [](double u, double v) {
                const long a = long(std::floor(u * 8)), b = long(std::floor(v / 0.25));
                return ((a + b) & 1) ? preview::Rgb{116, 84, 60} : preview::Rgb{232, 216, 190};
            };
            auto grain = [](double u, double) {
                const double f = u * 24 - std::floor(u * 24);
                return f < 0.18 ? preview::Rgb{90, 62, 44} : preview::Rgb{226, 208, 182};
            };
            preview::View v = doc_view(320, 520);
            v.azimuth_deg = 25;
            v.elevation_deg = 15;
            frame_union(v, {&flowm.mesh, &blend.mesh});
            preview::View g = v;
            v.texture = checker;
            g.texture = grain;
            preview::View b = v;
            save("flow-texture.png", preview::side_by_side({draw(flowm.mesh, v), draw(flowm.mesh, g), draw(blend.mesh, b)}, 24));
        }

        // (l) Fig. 6 of seed 000: the particles' trails over a branching point, drawn as thin
        // tubes on the surface of the two-branch tree, coloured by loop: the ring rising up
        // the trunk is one colour until Table 1 relinks it into one loop per limb.
        if (want('l')) {
            std::printf("(l) flow trails over the branching point (Fig. 6)\n");
            std::string text = read_file(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/two-branch.json");
            nlohmann::json doc = nlohmann::json::parse(text);
            doc["mesh"] = {{"voxel_size", 0.01 * voxel_scale}};
            auto tree = mesh_of(*engine, "two-branch", doc.dump());
            RunOptions fo;
            fo.format = Format::flow;
            const RunResult fr = engine->run_text(doc.dump(), fo);
            const nlohmann::json flow = nlohmann::json::parse(fr.bytes.begin(), fr.bytes.end());
            std::printf("  %zu trails, %zu points; relinks %d, tips %d of %d\n", flow["trails"].size(),
                        fr.flow().trail_points, flow["stats"]["relinks"].get<int>(), flow["stats"]["tips_reached"].get<int>(),
                        flow["stats"]["tips_total"].get<int>());
            // one merged mesh: the tree (u = -1) and a square tube of radius 0.007 per trail
            // segment (u = the segment's colour index, 0..5, from its loop id)
            TriMesh m = tree.mesh;
            m.texcoords.assign(2 * m.vertex_count(), -1.0f);
            // a square tube of radius `tube` from pa to pb into mesh t, its u the colour index
            auto add_tube = [](TriMesh& t, const V3d& pa, const V3d& pb, float colour, float tube) {
                const V3d d = v_sub(pb, pa);
                if (v_dot(d, d) < 1e-12) return false;
                const V3d e = v_unit(d);
                V3d s1 = std::fabs(e[0]) < 0.9 ? V3d{1, 0, 0} : V3d{0, 1, 0};
                s1 = v_unit(v_sub(s1, v_mul(e, v_dot(s1, e))));
                const V3d s2{e[1] * s1[2] - e[2] * s1[1], e[2] * s1[0] - e[0] * s1[2], e[0] * s1[1] - e[1] * s1[0]};
                const uint32_t base = uint32_t(t.vertex_count());
                for (int end = 0; end < 2; ++end)
                    for (int c = 0; c < 4; ++c) {
                        const double ang = M_PI / 2 * c;
                        const V3d off = v_add(v_mul(s1, std::cos(ang)), v_mul(s2, std::sin(ang)));
                        const V3d p = v_add(end ? pb : pa, v_mul(off, tube));
                        for (int j = 0; j < 3; ++j) {
                            t.positions.push_back(float(p[size_t(j)]));
                            t.normals.push_back(float(off[size_t(j)]));
                        }
                        t.texcoords.push_back(colour);
                        t.texcoords.push_back(0);
                    }
                for (uint32_t c = 0; c < 4; ++c) {
                    const uint32_t c1 = (c + 1) % 4;
                    for (uint32_t ix : {base + c, base + c1, base + 4 + c1, base + c, base + 4 + c1, base + 4 + c})
                        t.indices.push_back(ix);
                }
                return true;
            };
            size_t segments = 0;
            for (const auto& t : flow["trails"]) {
                const auto& pts = t["points"];
                for (size_t k = 0; k + 1 < pts.size(); ++k) {
                    const auto &a = pts[k], &b = pts[k + 1];
                    const V3d pa{a[0].get<double>(), a[1].get<double>(), a[2].get<double>()};
                    const V3d pb{b[0].get<double>(), b[1].get<double>(), b[2].get<double>()};
                    segments += add_tube(m, pa, pb, float(a[5].get<int>() % 6), 0.007f);
                }
            }
            std::printf("  %zu trail segments as tubes\n", segments);
            static const preview::Rgb palette[6] = {{178, 34, 34}, {30, 90, 180}, {34, 139, 34},
                                                    {200, 120, 0}, {128, 0, 128}, {0, 128, 128}};
            preview::View v = doc_view(560, 380);
            v.texture = [](double u, double) {
                return u < 0 ? preview::Rgb{236, 228, 216} : palette[std::clamp(int(u), 0, 5)];
            };
            v.texture_wrap_u = false;
            v.cull_back_faces = false;
            v.use_frame = true;
            v.frame_lo = {-0.6f, -0.6f, 1.3f};
            v.frame_hi = {2.15f, 0.6f, 2.5f};
            v.azimuth_deg = 20;
            v.elevation_deg = 15;
            preview::View w = v;
            w.azimuth_deg = 200;
            save("flow-trails.png", stack({draw(m, v), draw(m, w)}, 16));

            // Fig. 5 of seed 000, "before and after relinking": the chain (particles joined
            // by their links, closed) at the first Table 1 cut that leaves loops of 3
            // particles or more (FlowRelink.Fig5ACutSplitsTheStraddlingLoop), before (one
            // loop, red) and after (one loop per limb, blue and green)
            std::vector<flow::ChainLoop> before, after;
            flow::FlowParams fp;
            fp.on_relink = [&](const std::vector<flow::ChainLoop>& b, const std::vector<flow::ChainLoop>& a) {
                for (const flow::ChainLoop& l : a)
                    if (l.points.size() < 3) return false;
                before = b;
                after = a;
                return true;
            };
            {
                const spec::TreeSpec ts = spec::parse(doc);
                const Skeleton sk = Skeleton::from_spec(ts);
                flow::simulate(engine->runtime(), model::build(sk, ts.model), sk, fp);
            }
            if (before.size() == 1) {
                auto chain = [&](const std::vector<flow::ChainLoop>& loops, int colour0) {
                    TriMesh c = tree.mesh;
                    c.texcoords.assign(2 * c.vertex_count(), -1.0f);
                    int colour = colour0;
                    for (const flow::ChainLoop& l : loops) {
                        for (size_t k = 0; k < l.points.size(); ++k) {
                            const auto& a = l.points[k];
                            const auto& b = l.points[(k + 1) % l.points.size()];
                            add_tube(c, {a[0], a[1], a[2]}, {b[0], b[1], b[2]}, float(colour), 0.012f);
                        }
                        colour = colour + 1;
                    }
                    return c;
                };
                std::printf("  Fig 5: a loop of %zu particles cut into", before[0].points.size());
                for (const flow::ChainLoop& l : after) std::printf(" %zu", l.points.size());
                std::printf("\n");
                preview::View f = v;
                f.frame_lo = {-0.7f, -0.7f, 1.2f};
                f.frame_hi = {1.2f, 0.7f, 2.6f};
                f.azimuth_deg = 35;
                f.elevation_deg = 25;
                save("flow-relink.png", preview::side_by_side({draw(chain(before, 0), f), draw(chain(after, 1), f)}, 24));
            }

            // Seed 000 section 5.1, spiral bark: the ring started with a tangential speed
            // (0 and 1, initial speed 2), its trails coloured by loop, through the branching
            // point (Flow.SpiralThroughABranchPoint measures the helix angles)
            {
                const spec::TreeSpec ts = spec::parse(doc);
                const Skeleton sk = Skeleton::from_spec(ts);
                const model::FieldProgram prog = model::build(sk, ts.model);
                std::vector<preview::Image> panels;
                for (double tangential : {0.0, 1.0}) {
                    flow::FlowParams sp;
                    sp.tangential_speed = tangential;
                    const flow::FlowResult fr2 = flow::simulate(engine->runtime(), prog, sk, sp);
                    TriMesh c = tree.mesh;
                    c.texcoords.assign(2 * c.vertex_count(), -1.0f);
                    for (const flow::Trail& t : fr2.trails)
                        for (size_t k = 0; k + 1 < t.points.size(); ++k) {
                            const flow::TrailPoint &a = t.points[k], &b = t.points[k + 1];
                            add_tube(c, {a.x, a.y, a.z}, {b.x, b.y, b.z}, float(a.loop % 6), 0.007f);
                        }
                    std::printf("  spiral: tangential speed %g, %zu trails\n", tangential, fr2.trails.size());
                    panels.push_back(draw(c, v));
                }
                save("flow-spiral.png", preview::side_by_side(panels, 24));
            }
        }

        // (m) geometric bark (issue 8; seed 000 section 4, Figs 7-8) on the two-branch tree's
        // skeleton: spotted (quaking aspen) and ribbon (sugar maple) bark, and the maple young
        // and old, each as "surface": "both" (the implicit surface under the bark geometry).
        if (want('m')) {
            std::printf("(m) geometric bark\n");
            std::string text = read_file(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/two-branch.json");
            std::vector<preview::Image> row;
            for (const auto& [species, age] : std::vector<std::pair<std::string, double>>{
                     {"quaking-aspen", 0.6}, {"sugar-maple", 0.6}, {"sugar-maple", 0.1}, {"sugar-maple", 0.95}}) {
                nlohmann::json doc = nlohmann::json::parse(text);
                doc["species"] = species;
                doc["mesh"] = {{"voxel_size", 0.02 * voxel_scale}};
                doc["bark"] = {{"surface", "both"}, {"age", age}};
                auto r = mesh_of(*engine, species + " age " + fmt("%.2f", age), doc.dump());
                std::printf("  %-22s bark %zu triangles, %zu features, coverage %.3f\n", "", r.RunResult::mesh().bark->triangles,
                            r.RunResult::mesh().bark->features, r.RunResult::mesh().bark->coverage);
                preview::View v = doc_view(300, 420);
                v.use_frame = true;
                v.frame_lo = {-0.6f, -0.6f, 0.9f};
                v.frame_hi = {1.3f, 0.6f, 2.6f};
                v.azimuth_deg = 20;
                v.elevation_deg = 10;
                v.cull_back_faces = false;
                row.push_back(draw(r.mesh, v));
            }
            save("bark.png", preview::side_by_side(row, 16));
        }

        // (n) a forest batch (issue 10): a forest planned as POST /v1/batches plans it, each
        // distinct tree meshed once, the instanced scene written, and the picture drawn from
        // the scene's own EXT_mesh_gpu_instancing placements (read back from the .glb).
        if (want('n')) {
            std::printf("(n) forest scene\n");
            // The wood alone: the picture draws each tree's one mesh at its placements (a
            // scene's leaf nodes hold quantized instances of other meshes).
            nlohmann::json forest = {{"defaults", {{"mesh", {{"voxel_size", 0.03 * voxel_scale}}},
                                                   {"foliage", {{"enabled", false}}}}},
                                     {"trees", nlohmann::json::array()}};
            const std::vector<std::pair<const char*, int>> kinds = {
                {"quaking-aspen", 1}, {"quaking-aspen", 2}, {"sugar-maple", 1}, {"douglas-fir", 2}, {"paper-birch", 3}};
            uint32_t h = 12345;
            auto rnd = [&h] {
                h = h * 1664525u + 1013904223u;
                return double(h >> 8) / double(1u << 24);
            };
            for (int gx = 0; gx < 5; ++gx)
                for (int gy = 0; gy < 3; ++gy) {
                    const auto& k = kinds[size_t(gx * 3 + gy) % kinds.size()];
                    forest["trees"].push_back({{"species", k.first},
                                               {"seed", k.second},
                                               {"position", {gx * 6.0 + 2 * rnd(), gy * 6.0 + 2 * rnd(), 0}},
                                               {"rotation_z", 360 * rnd()},
                                               {"scale", 0.8 + 0.4 * rnd()}});
                }
            const batch::ForestPlan plan = batch::plan_forest(forest, *engine);
            std::printf("  %zu instances of %zu distinct trees\n", plan.instances.size(), plan.trees.size());
            std::vector<std::vector<uint8_t>> glbs(plan.trees.size());
            std::vector<TriMesh> meshes(plan.trees.size());
            for (size_t t = 0; t < plan.trees.size(); ++t) {
                RunResult r = engine->run(*plan.trees[t].spec, {});
                std::printf("  tree %zu: %zu internodes, %zu triangles, %zu bytes\n", t, r.internodes,
                            r.mesh().geometry.triangle_count(), r.bytes.size());
                glbs[t] = std::move(r.bytes);
                meshes[t] = std::move(r.mesh().geometry);
            }
            std::vector<encode::SceneTree> st(plan.trees.size());
            for (size_t t = 0; t < st.size(); ++t) st[t].glb = &glbs[t];
            for (const auto& in : plan.instances) st[in.tree].instances.push_back(in.placement);
            const std::vector<uint8_t> scene = encode::encode_instanced_scene(st);
            std::printf("  scene %zu bytes (the trees' .glb files: %zu bytes)\n", scene.size(),
                        [&] { size_t n = 0; for (auto& g : glbs) n += g.size(); return n; }());
            // Every instance from the scene's accessors, in the z-up frame.
            const encode::GlbParts parts = encode::split_glb(scene);
            const nlohmann::json& d = parts.doc;
            auto floats = [&](size_t accessor) {
                const auto& acc = d["accessors"][accessor];
                const auto& view = d["bufferViews"][acc["bufferView"].get<size_t>()];
                const size_t n = acc["count"].get<size_t>() * (acc["type"] == "VEC4" ? 4 : 3);
                std::vector<float> v(n);
                std::memcpy(v.data(), parts.bin + view.value("byteOffset", size_t(0)), 4 * n);
                return v;
            };
            TriMesh all;
            for (const auto& child : d["nodes"][0]["children"]) {
                const auto& node = d["nodes"][child.get<size_t>()];
                const TriMesh& m = meshes[node["mesh"].get<size_t>()];
                const auto& at = node["extensions"]["EXT_mesh_gpu_instancing"]["attributes"];
                const auto tr = floats(at["TRANSLATION"]), rot = floats(at["ROTATION"]), sc = floats(at["SCALE"]);
                for (size_t i = 0; i < tr.size() / 3; ++i) {
                    const double x = rot[4 * i], y = rot[4 * i + 1], z = rot[4 * i + 2], w = rot[4 * i + 3];
                    const double R[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)},
                                            {2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)},
                                            {2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)}};
                    const uint32_t base = uint32_t(all.vertex_count());
                    for (size_t v = 0; v < m.vertex_count(); ++v) {
                        double p[3], n[3];
                        for (int k = 0; k < 3; ++k) p[k] = m.positions[3 * v + size_t(k)] * sc[3 * i + size_t(k)];
                        for (int k = 0; k < 3; ++k) {
                            all.positions.push_back(float(R[k][0] * p[0] + R[k][1] * p[1] + R[k][2] * p[2] + tr[3 * i + size_t(k)]));
                            n[k] = R[k][0] * m.normals[3 * v] + R[k][1] * m.normals[3 * v + 1] + R[k][2] * m.normals[3 * v + 2];
                        }
                        for (int k = 0; k < 3; ++k) all.normals.push_back(float(n[k]));
                    }
                    for (uint32_t idx : m.indices) all.indices.push_back(base + idx);
                }
            }
            preview::View v = doc_view(1100, 520);
            v.elevation_deg = 22;
            v.azimuth_deg = 35;
            save("forest.png", draw(all, v));
        }

        // (p) twigs thinner than the grid (issue 24 part 1): the paper birch preset's crotch and
        // the twigs hanging past it, at the preset's voxel, with "twigs": "implicit" (the field
        // breaks the 5 mm twigs into beads) and "tubes" (the default), side by side.
        // (T) branch tips (seed 001 section 4's hemispherical caps; issue 27 part 7): a shoot
        // with two laterals, "tips" round against "bud", meshed fine enough that its tips are
        // field (left pair) and coarse enough that they are tubes (right pair).
        if (want('T')) {
            std::printf("(T) branch tips: round caps against terminal buds, field and tubes\n");
            const std::vector<Node> shoot = {
                {0, -1, {0, 0, 0}, {0, 0, 0.12}, 0.010, 0.0075},
                {1, 0, {0, 0, 0.12}, {0.012, 0, 0.23}, 0.0075, 0.005},
                {2, 0, {0, 0, 0.075}, {0.07, 0.005, 0.14}, 0.005, 0.0035},
                {3, 1, {0.006, 0, 0.175}, {-0.05, 0.01, 0.235}, 0.0045, 0.003},
            };
            std::vector<preview::Image> row;
            for (double voxel : {0.0012, 0.004}) {
                for (const char* tips : {"{\"tips\":\"round\"}", "{\"tips\":\"bud\"}"}) {
                    auto r = mesh_of(*engine, std::string("shoot ") + tips + " @" + fmt("%g", voxel), spec_json(shoot, voxel, tips));
                    std::printf("  %-22s %zu tubes, %zu tube triangles\n", "", r.RunResult::mesh().twigs.tubes,
                                r.RunResult::mesh().twigs.triangles);
                    preview::View v = doc_view(240, 420);
                    v.azimuth_deg = -75;
                    v.elevation_deg = 15;
                    v.use_frame = true;
                    v.frame_lo = {-0.06f, -0.02f, 0.08f};
                    v.frame_hi = {0.08f, 0.02f, 0.25f};
                    row.push_back(draw(r.mesh, v));
                }
            }
            save("bt-tips.png", preview::side_by_side(row, 20));
        }

        if (want('p')) {
            std::printf("(p) twigs: implicit against tubes, paper birch seed 1\n");
            std::vector<preview::Image> pair;
            for (const char* mode : {"implicit", "tubes"}) {
                const std::string spec = std::string("{\"species\":\"paper-birch\",\"seed\":1,\"mesh\":{\"twigs\":\"") +
                                         mode + "\"" +
                                         (voxel_scale != 1.0 ? ",\"voxel_size\":" + fmt("%.4f", 0.015 * voxel_scale) : "") +
                                         "}}";
                auto r = mesh_of(*engine, std::string("paper-birch ") + mode, spec);
                std::printf("  %-22s %zu tubes, %zu tube triangles\n", "", r.RunResult::mesh().twigs.tubes,
                            r.RunResult::mesh().twigs.triangles);
                preview::View v = doc_view(480, 480);
                v.elevation_deg = 10;
                v.use_frame = true;
                v.frame_lo = {-0.6f, -0.6f, 2.0f};
                v.frame_hi = {0.6f, 0.6f, 3.2f};
                pair.push_back(draw(r.mesh, v));
            }
            save("twigs.png", preview::side_by_side(pair, 12));
        }

        // (q) bark maps on a tree (issue 25 part 1): a preset's lower trunk and limbs with
        // "material": "bark", the base colour map sampled at the mesh's texture coordinates
        // times the .glb's KHR_texture_transform scale, lit by the mesh's normals (the
        // normal map is not applied by this renderer).
        if (want('q')) {
            std::printf("(q) bark maps on trees, seed 1\n");
            std::vector<preview::Image> row;
            for (const char* name : {"paper-birch", "white-oak", "douglas-fir"}) {
                const std::string spec = std::string("{\"species\":\"") + name +
                                         "\",\"seed\":1,\"foliage\":{\"enabled\":false},\"material\":{\"type\":\"bark\"}}";
                auto r = mesh_of(*engine, name, spec);
                const auto& mat = *r.RunResult::mesh().material;
                preview::View v = doc_view(300, 420);
                v.use_frame = true;
                const float zr = r.lo[2] + 0.35f * (r.hi[2] - r.lo[2]);
                v.frame_lo = {-0.4f, -0.4f, r.lo[2]}, v.frame_hi = {0.4f, 0.4f, zr};
                texture_with_bark_map(v, name, spec::parse(nlohmann::json::parse(spec)), mat);
                row.push_back(draw(r.mesh, v));
                std::printf("  %-22s texture scale %.0f x %.2f, %zu bytes of images\n", "", mat.scale[0], mat.scale[1],
                            mat.image_bytes);
            }
            save("bark-maps-trees.png", preview::side_by_side(row, 12));
        }

        // (t) seed 000 Fig 7 ("A general bark texturing example (left). Mulberry bark
        // (right)"): per preset, the geometric bark ("bark": {"surface": "bark"}, the
        // particle flow's polygons and features) beside the bark maps made from the same
        // feature model on the wood ("material": {"type": "bark"}), the lower trunk at the
        // same frame; then a white mulberry's trunk, fork and first limbs with the maps.
        if (want('t')) {
            std::printf("(t) geometric bark and bark maps, seed 1\n");
            std::vector<preview::Image> rows;
            std::vector<preview::Image> row;
            for (const char* name : {"quaking-aspen", "sugar-maple", "white-oak", "white-mulberry"}) {
                const std::string base = std::string("{\"species\":\"") + name +
                                         "\",\"seed\":1,\"foliage\":{\"enabled\":false}";
                auto g = mesh_of(*engine, std::string(name) + " geometric", base + ",\"bark\":{\"surface\":\"bark\"}}");
                const std::string ms = base + ",\"material\":{\"type\":\"bark\"}}";
                auto r = mesh_of(*engine, std::string(name) + " maps", ms);
                preview::View v = doc_view(240, 400);  // 60 cm of trunk from 30 cm up
                v.use_frame = true;
                v.frame_lo = {-0.2f, -0.2f, r.lo[2] + 0.3f}, v.frame_hi = {0.2f, 0.2f, r.lo[2] + 0.9f};
                row.push_back(draw(g.mesh, v));
                texture_with_bark_map(v, name, spec::parse(nlohmann::json::parse(ms)), *r.RunResult::mesh().material);
                row.push_back(draw(r.mesh, v));
            }
            save("bark-geometric-and-maps.png", preview::side_by_side(row, 8));
            const std::string ms = "{\"species\":\"white-mulberry\",\"seed\":1,\"foliage\":{\"enabled\":false},"
                                   "\"material\":{\"type\":\"bark\"}}";
            auto r = mesh_of(*engine, "white-mulberry trunk and fork", ms);
            preview::View v = doc_view(560, 640);  // the trunk, its fork and first limbs
            v.use_frame = true;
            const float h = r.hi[2] - r.lo[2];
            v.frame_lo = {-0.12f * h, -0.12f * h, r.lo[2]}, v.frame_hi = {0.12f * h, 0.12f * h, r.lo[2] + 0.45f * h};
            texture_with_bark_map(v, "white-mulberry", spec::parse(nlohmann::json::parse(ms)), *r.RunResult::mesh().material);
            save("bark-maps-mulberry.png", draw(r.mesh, v));
        }

        // (z) whole trees with geometric bark (issue 27 part 5; seed 000 Fig 7: "A general
        // bark texturing example (left). Mulberry bark (right)."): one preset per bark type,
        // quaking aspen (spotted) and white mulberry (ribbon), seed 1, leafless, "bark":
        // {"surface": "both"}: the whole tree, then its trunk, fork and first limbs.
        if (want('z')) {
            std::printf("(z) whole trees with geometric bark, seed 1\n");
            std::vector<preview::Image> row;
            for (const char* name : {"quaking-aspen", "white-mulberry"}) {
                const std::string spec = std::string("{\"species\":\"") + name +
                                         "\",\"seed\":1,\"foliage\":{\"enabled\":false},\"bark\":{\"surface\":\"both\"}}";
                auto r = mesh_of(*engine, std::string(name) + " geometric bark", spec);
                std::printf("  %-22s bark %zu triangles, %zu features, coverage %.3f\n", "",
                            r.RunResult::mesh().bark->triangles, r.RunResult::mesh().bark->features,
                            r.RunResult::mesh().bark->coverage);
                preview::View v = doc_view(360, 560);
                v.use_frame = true;
                v.frame_lo = r.lo, v.frame_hi = r.hi;
                v.cull_back_faces = false;
                row.push_back(draw(r.mesh, v));
                const float h = r.hi[2] - r.lo[2];
                v.frame_lo = {-0.12f * h, -0.12f * h, r.lo[2] + 0.1f * h};
                v.frame_hi = {0.12f * h, 0.12f * h, r.lo[2] + 0.45f * h};
                row.push_back(draw(r.mesh, v));
            }
            save("bark-whole-trees.png", preview::side_by_side(row, 12));
        }

        // (x) an octahedral impostor (issue 26 part 2, docs/impostors.md): the white oak's
        // (seed 3, summer leaves) two atlases at the defaults (8 x 8 views of 128 px): base
        // colour over a light grey where the coverage is 0, and the normal (glTF y-up) and
        // depth (near dark, far light) halves of the other, at half size.
        if (want('x')) {
            std::printf("(x) octahedral impostor of the white oak, seed 3\n");
            const spec::TreeSpec ts = spec::parse(nlohmann::json::parse(R"({"species":"white-oak","seed":3})"));
            spec::Impostor o;
            const auto t0 = std::chrono::steady_clock::now();
            const ImpostorResult r = engine->run_impostor(ts, o);
            std::printf("  %d x %d views of %d px: %.0f ms (trace %.0f, encode %.0f), coverage %.3f, color %zu B, "
                        "normal_depth %zu B, %zu leaves\n",
                        o.views, o.views, o.resolution,
                        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count(),
                        r.times.evaluate_ms(), r.times.encode_ms, r.coverage, r.color_png.size(), r.normal_depth_png.size(),
                        r.foliage ? r.foliage->leaves : size_t(0));
            const std::vector<uint8_t> color = rgba_of_png(r.color_png, r.atlas), nd = rgba_of_png(r.normal_depth_png, r.atlas);
            const int n = r.atlas;
            preview::Image c(n, n, {0, 0, 0}), nrm(n / 2, n / 2, {0, 0, 0}), dep(n / 2, n / 2, {0, 0, 0});
            for (int y = 0; y < n; ++y)
                for (int x = 0; x < n; ++x) {
                    const uint8_t* q = &color[4 * (size_t(y) * size_t(n) + size_t(x))];
                    c.set(x, y, q[3] ? preview::Rgb{q[0], q[1], q[2]} : preview::Rgb{236, 236, 236});
                }
            for (int y = 0; y < n / 2; ++y)  // 2 x 2 means of the covered texels
                for (int x = 0; x < n / 2; ++x) {
                    int s[4] = {0, 0, 0, 0}, k = 0;
                    for (int dy = 0; dy < 2; ++dy)
                        for (int dx = 0; dx < 2; ++dx) {
                            const size_t i = 4 * (size_t(2 * y + dy) * size_t(n) + size_t(2 * x + dx));
                            if (!color[i + 3]) continue;
                            for (int ch = 0; ch < 4; ++ch) s[ch] += nd[i + size_t(ch)];
                            ++k;
                        }
                    if (!k) {
                        nrm.set(x, y, {236, 236, 236});
                        dep.set(x, y, {236, 236, 236});
                        continue;
                    }
                    nrm.set(x, y, {uint8_t(s[0] / k), uint8_t(s[1] / k), uint8_t(s[2] / k)});
                    const uint8_t g = uint8_t(s[3] / k);
                    dep.set(x, y, {g, g, g});
                }
            save("impostor-atlas-white-oak.png", preview::side_by_side({c, stack({nrm, dep}, 0)}, 12));
        }

        // (w) wind data (issue 25 part 4, mesh/wind.hpp): a preset's wood coloured by flex1
        // (the limbs' sway weight) and by flex2 (the level-2 branches'), then swayed by the
        // viewer's model with an exaggerated amplitude: every junction and every twig tube
        // moves with the wood around it.
        if (want('w')) {
            std::printf("(w) wind data, seed 1\n");
            std::vector<preview::Image> rows;
            for (const char* name : {"white-oak", "paper-birch"}) {
                const std::string spec = std::string("{\"species\":\"") + name +
                                         "\",\"seed\":1,\"foliage\":{\"enabled\":false},\"mesh\":{\"wind\":true}}";
                auto r = mesh_of(*engine, name, spec);
                TriMesh m = r.mesh;
                if (m.wind.size() != 4 * m.vertex_count()) throw std::runtime_error("no wind data");
                m.texcoords.clear();
                auto heat = [](double x) {  // dark blue -> red -> yellow
                    const double r = std::clamp(2 * x, 0.0, 1.0), g = std::clamp(2 * x - 1, 0.0, 1.0);
                    return std::array<uint8_t, 3>{uint8_t(40 + 215 * r), uint8_t(40 + 200 * g), uint8_t(110 * (1 - r))};
                };
                preview::View v = doc_view(360, 420);
                v.use_frame = true;
                v.frame_lo = r.lo, v.frame_hi = r.hi;
                std::vector<preview::Image> row;
                for (int channel : {0, 2}) {
                    TriMesh c = m;
                    c.colors.resize(3 * c.vertex_count());
                    for (size_t i = 0; i < c.vertex_count(); ++i) {
                        const auto h = heat(c.wind[4 * i + size_t(channel)] / 255.0);
                        std::copy(h.begin(), h.end(), c.colors.begin() + long(3 * i));
                    }
                    row.push_back(draw(c, v));
                }
                TriMesh swayed = m;
                const double height = r.hi[2] - r.lo[2], tau = 6.283185307179586;
                for (size_t i = 0; i < swayed.vertex_count(); ++i) {
                    const double f1 = m.wind[4 * i] / 255.0, p1 = m.wind[4 * i + 1] / 255.0;
                    const double f2 = m.wind[4 * i + 2] / 255.0, p2 = m.wind[4 * i + 3] / 255.0;
                    const double a = 0.3 * height * f1 * f1 * (std::sin(tau * p1) + 0.6) +
                                     0.15 * height * f2 * f2 * std::sin(tau * p2 + 1.0);
                    const double b = 0.12 * height * f1 * f1 * std::cos(tau * p1);
                    swayed.positions[3 * i] += float(a);
                    swayed.positions[3 * i + 1] += float(b);
                }
                swayed.normals.clear();  // face normals: the sway bends them
                // The rest pose in light grey behind the swayed tree in brown.
                TriMesh both = m;
                both.normals.clear();
                both.colors.assign(3 * both.vertex_count(), 222);
                swayed.colors.assign(3 * swayed.vertex_count(), 0);
                for (size_t i = 0; i < swayed.vertex_count(); ++i)
                    swayed.colors[3 * i] = 110, swayed.colors[3 * i + 1] = 80, swayed.colors[3 * i + 2] = 60;
                const uint32_t base = uint32_t(both.vertex_count());
                both.positions.insert(both.positions.end(), swayed.positions.begin(), swayed.positions.end());
                both.colors.insert(both.colors.end(), swayed.colors.begin(), swayed.colors.end());
                for (uint32_t i : swayed.indices) both.indices.push_back(base + i);
                row.push_back(draw(both, v));
                std::printf("  %-22s %zu vertices with _WIND\n", "", m.vertex_count());
                rows.push_back(preview::side_by_side(row, 12));
            }
            save("wind.png", stack(rows, 12));
        }

        // (r) ridge discolouration (issue 25 part 3, mesh/ridges.hpp; seed 001 section 5 and
        // Figure 15): top, docs/model.md's Figure 10 junction with a lateral below it in
        // "ridge" mode, white times the .glb's COLOR_0 (the darkening alone), from the front
        // and from above; bottom, a lombardy poplar (Figure 15's species) in "ridge" mode
        // with "material": "bark": the base colour map times COLOR_0, with "ridges" 0 (left)
        // and the default 0.5 (right), close on the lower crown's forks.
        if (want('r')) {
            std::printf("(r) ridge discolouration\n");
            auto ridge_figures = [](const char* name, const TriMesh& m) {
                size_t dark = 0, full = 0;
                int darkest = 255;
                for (size_t i = 0; i < m.vertex_count(); ++i) {
                    const int c = m.colors.empty() ? 255 : m.colors[3 * i];
                    dark += c < 255;
                    full += c <= 128;
                    darkest = std::min(darkest, c);
                }
                std::printf("  %-22s %zu of %zu vertices darkened, %zu at full strength, darkest red %d\n", name, dark,
                            m.vertex_count(), full, darkest);
            };
            const V3d P{0, 0, 1}, Lb{0, 0, 0.45};
            auto end_of = [](V3d a, V3d d, double len) { return v_add(a, v_mul(d, len)); };
            const std::vector<Node> junction = {
                {0, -1, {0, 0, 0}, P, 0.12, 0.10},
                {1, 0, P, end_of(P, v_dir(20, 0), 0.9), 0.09, 0.06},
                {2, 0, P, end_of(P, v_dir(55, 180), 0.7), 0.04, 0.025},
                {3, 0, P, end_of(P, v_dir(45, 90), 0.7), 0.055, 0.035},
                {4, 0, Lb, end_of(Lb, v_dir(60, -90), 0.5), 0.04, 0.03},
            };
            std::string js = spec_json(junction, 0.003, "{\"junction\":\"ridge\"}");
            js.pop_back();  // the closing brace: add the material
            js += ",\"material\":{\"type\":\"bark\",\"resolution\":16}}";
            {
                nlohmann::json d = nlohmann::json::parse(js);
                d["mesh"]["uv"] = "blend";  // no particle flow: the darkening alone is drawn
                d["mesh"]["max_error"] = 0;
                js = d.dump();
            }
            auto jm = mesh_of(*engine, "junction ridge", js);
            ridge_figures("junction ridge", jm.mesh);
            preview::View v = doc_view(360, 360);
            v.base = {255, 255, 255};
            v.ambient = 0.85f;  // nearly flat shading: the darkening reads as colour, not shadow
            v.specular = 0;
            v.azimuth_deg = -15;
            v.elevation_deg = 35;
            v.use_frame = true;
            v.frame_lo = {-0.3f, -0.35f, 0.3f};
            v.frame_hi = {0.35f, 0.3f, 1.35f};
            preview::View t = v;
            t.elevation_deg = 75;
            t.frame_lo = {-0.2f, -0.15f, 1.0f};
            t.frame_hi = {0.25f, 0.25f, 1.15f};
            TriMesh jw = jm.mesh;
            jw.texcoords.clear();
            const preview::Image top = preview::side_by_side({draw(jw, v), draw(jw, t)}, 24);
            std::vector<preview::Image> row;
            const double poplar_voxel = std::getenv("RIDGE_VOXEL") ? std::atof(std::getenv("RIDGE_VOXEL")) : 0.006;
            std::array<float, 3> centre{0, 0, 0};
            for (double strength : {0.5, 0.0}) {
                const std::string spec = std::string("{\"species\":\"lombardy-poplar\",\"seed\":1,") +
                                         "\"mesh\":{\"voxel_size\":" + fmt("%.4f", poplar_voxel) + "}," +
                                         "\"model\":{\"junction\":\"ridge\"},\"foliage\":{\"enabled\":false}," +
                                         "\"material\":{\"type\":\"bark\",\"ridges\":" + fmt("%.2f", strength) + "}}";
                const char* name = strength > 0 ? "poplar ridges 0.5" : "poplar ridges 0";
                auto r = mesh_of(*engine, name, spec);
                ridge_figures(name, r.mesh);
                if (strength > 0) {  // the frame: around the lowest fully darkened vertex (a fork)
                    float zbest = 1e9f;
                    for (size_t i = 0; i < r.mesh.vertex_count(); ++i)
                        if (r.mesh.colors[3 * i] <= 128 && r.mesh.positions[3 * i + 2] < zbest)
                            zbest = r.mesh.positions[3 * i + 2], centre = {r.mesh.positions[3 * i], r.mesh.positions[3 * i + 1], zbest};
                    std::printf("  %-22s close-up at (%.3f, %.3f, %.3f)\n", "", centre[0], centre[1], centre[2]);
                }
                const auto& mat = *r.RunResult::mesh().material;
                spec::TreeSpec ts = spec::parse(nlohmann::json::parse(spec));
                const bark::BarkParams bp = bark::bark_params_for("lombardy-poplar", ts.bark.age);
                const auto maps = std::make_shared<material::BarkMaps>(material::make_bark_maps(bp, 512));
                preview::View pv = doc_view(360, 480);
                pv.texture_times_colors = true;
                pv.ambient = 0.6f;
                pv.use_frame = true;
                pv.azimuth_deg = std::atan2(centre[0], -centre[1]) * 180 / 3.14159265358979;  // facing it (azimuth 0: from -y)
                pv.elevation_deg = 15;
                const float hw = 0.09f;
                pv.frame_lo = {centre[0] - hw, centre[1] - hw, centre[2] - 1.3f * hw};
                pv.frame_hi = {centre[0] + hw, centre[1] + hw, centre[2] + 1.3f * hw};
                const double su = mat.scale[0], sv = mat.scale[1];
                pv.texture = [maps, su, sv](double u, double vv) {
                    const int n = maps->size;
                    const double x = u * su - std::floor(u * su), y = vv * sv - std::floor(vv * sv);
                    const size_t i = 3 * (size_t(std::min(n - 1, int(y * n))) * size_t(n) + size_t(std::min(n - 1, int(x * n))));
                    return preview::Rgb{maps->base_color[i], maps->base_color[i + 1], maps->base_color[i + 2]};
                };
                row.insert(row.begin(), draw(r.mesh, pv));  // ridges 0 on the left
            }
            save("ridges.png", stack({top, preview::side_by_side(row, 24)}, 24));
        }

        // (j) species presets (issue 6): every preset at seed 1 with its own defaults, in
        // two rows of five, each tree framed on its own (heights are printed).
        if (want('j')) {
            std::printf("(j) species presets, seed 1\n");
            std::vector<preview::Image> row;
            int n = 0;
            for (const char* name : {"quaking-aspen", "paper-birch", "red-alder", "sugar-maple", "white-oak",
                                     "eastern-redcedar", "coast-redwood", "white-mulberry", "lombardy-poplar",
                                     "douglas-fir"}) {
                std::string spec = std::string("{\"species\":\"") + name + "\",\"seed\":1";
                if (voxel_scale != 1.0) spec += ",\"mesh\":{\"voxel_size\":" + fmt("%.4f", 0.015 * voxel_scale) + "}";
                spec += "}";
                auto r = mesh_of(*engine, name, spec);
                std::printf("  %-22s height %.2f m, crown %.2f x %.2f m\n", "", r.hi[2] - r.lo[2], r.hi[0] - r.lo[0],
                            r.hi[1] - r.lo[1]);
                preview::View v = doc_view(300, 520);
                v.elevation_deg = 5;
                row.push_back(draw(r.mesh, v));
                if (++n % 5 == 0) {
                    save(n == 5 ? "species-1.png" : "species-2.png", preview::side_by_side(row, 12));
                    row.clear();
                }
            }
        }
        // (s) species against their habit (issue 27 part 6, docs/species.md): the sugar maple
        // and the three conifers before (their presets at 95d9d8b, given as "lsystem" overrides
        // from tests/preview/habits_before.json) and now, seed 1, leafless, each framed on its
        // own; and the douglas-fir from above, before and now.
        if (want('s')) {
            std::printf("(s) presets before and after their habits, seed 1\n");
            const nlohmann::json before = nlohmann::json::parse(
                read_file(std::string(CAMBIUM_SOURCE_DIR) + "/tests/preview/habits_before.json"));
            std::vector<preview::Image> top, bottom, above;
            for (const std::string name : {"sugar-maple", "douglas-fir", "coast-redwood", "eastern-redcedar"}) {
                nlohmann::json spec = {{"species", name}, {"seed", 1}};
                if (voxel_scale != 1.0) spec["mesh"] = {{"voxel_size", 0.015 * voxel_scale}};
                nlohmann::json old = spec;
                old["lsystem"] = before.at(name);
                preview::View v = doc_view(360, 560);
                v.elevation_deg = 5;
                const auto b = mesh_of(*engine, name + " before", old.dump());
                top.push_back(draw(b.mesh, v));
                const auto a = mesh_of(*engine, name + " now", spec.dump());
                bottom.push_back(draw(a.mesh, v));
                if (name == "douglas-fir") {
                    preview::View t = doc_view(420, 420);
                    t.elevation_deg = 70;
                    above.push_back(draw(b.mesh, t));
                    above.push_back(draw(a.mesh, t));
                }
            }
            save("habits-before-after.png", stack({preview::side_by_side(top, 12), preview::side_by_side(bottom, 12)}, 24));
            save("habits-fir-above.png", preview::side_by_side(above, 24));
        }
        // (o) foliage: every preset's wood, then its leaves in summer, autumn and winter: the
        // leaves of the .glb the service answers (decoded from its EXT_mesh_gpu_instancing
        // nodes, so quantized and without those the wood holds), drawn on the same wood.
        // One picture per species (docs/model.md, docs/foliage.md) and a grid of all of them
        // (README): columns the species, rows wood, summer, autumn, winter.
        if (want('v')) {
            std::printf("(v) levels of detail, \"lod\": \"auto\"\n");
            // Each level of a leafy preset (the .glb's wood and its instanced leaves, as a
            // viewer draws them), then each level beside the base at the size the tree has
            // at the level's switch distance (60 degrees, 1080 pixels: the manifest's).
            std::vector<preview::Image> rows, pairs_all;
            for (const char* name : {"white-oak", "douglas-fir"}) {
                nlohmann::json doc = {{"species", name}, {"seed", 1}, {"lod", "auto"}};
                if (voxel_scale != 1.0) doc["mesh"] = {{"voxel_size", 0.015 * voxel_scale}};
                RunResult r = engine->run_text(doc.dump(), {});
                const MeshOutput& out = r.mesh();
                // The manifest's switch distances, from the same figures the asset lists.
                nlohmann::json meta = {{"bounds", {{"min", {r.lo[0], r.lo[1], r.lo[2]}}, {"max", {r.hi[0], r.hi[1], r.hi[2]}}}},
                                       {"lods", {{{"level", 0}, {"deviation_from_base", 0.0}, {"leaf_deviation", 0.0}}}}};
                for (size_t i = 0; i < out.lods.size(); ++i)
                    meta["lods"].push_back({{"level", i + 1},
                                            {"deviation_from_base", out.lods[i].from_base},
                                            {"leaf_deviation", std::max(0.0, out.lods[i].leaf_deviation)}});
                const nlohmann::json chain = batch::lod_switches(meta);
                auto level_mesh = [&](const std::vector<uint8_t>& glb) {
                    TriMesh all = encode::decode_glb(glb);
                    all.colors.assign(3 * all.vertex_count(), 0);
                    for (size_t v = 0; v < all.vertex_count(); ++v)
                        all.colors[3 * v] = 120, all.colors[3 * v + 1] = 100, all.colors[3 * v + 2] = 84;
                    all.texcoords.clear();
                    all.tangents.clear();
                    std::vector<foliage::LeafMesh> meshes;
                    std::vector<foliage::LeafInstance> placed;
                    for (const encode::InstancedMesh& im : encode::decode_instances(glb)) {
                        meshes.push_back({im.name, im.mesh});
                        for (size_t i = 0; i < im.instances.size(); ++i) {
                            const encode::Placement& p = im.instances[i];
                            placed.push_back({p.translation, p.rotation, p.scale[0], im.colors[i], uint32_t(meshes.size() - 1), 0});
                        }
                    }
                    const TriMesh lm = foliage::expand(placed, meshes);
                    const uint32_t base = uint32_t(all.vertex_count());
                    all.positions.insert(all.positions.end(), lm.positions.begin(), lm.positions.end());
                    all.normals.clear();  // leaves without normals in the decode: face normals for all
                    all.colors.insert(all.colors.end(), lm.colors.begin(), lm.colors.end());
                    for (uint32_t i : lm.indices) all.indices.push_back(base + i);
                    return all;
                };
                std::vector<TriMesh> levels{level_mesh(r.bytes)};
                for (const LodResult& l : out.lods) levels.push_back(level_mesh(l.bytes));
                const double height = double(r.hi[2] - r.lo[2]);
                preview::View v = doc_view(240, int(std::clamp(240 * height / std::max(double(r.hi[0] - r.lo[0]), 1e-6), 240.0, 480.0)));
                v.elevation_deg = 5;
                v.cull_back_faces = false;
                std::vector<const TriMesh*> ptrs;
                for (const TriMesh& m : levels) ptrs.push_back(&m);
                frame_union(v, ptrs);
                std::vector<preview::Image> row;
                for (size_t k = 0; k < levels.size(); ++k) {
                    row.push_back(draw(levels[k], v));
                    const nlohmann::json& c = chain[k];
                    std::printf("  %-22s level %zu: %zu wood + %zu leaf triangles, deviation %.4f m, from %.1f m\n", name, k,
                                levels[k].triangle_count() - (k ? out.lods[k - 1].leaf_triangles : out.foliage ? out.foliage->triangles : 0),
                                k ? out.lods[k - 1].leaf_triangles : (out.foliage ? out.foliage->triangles : 0),
                                c["deviation"].get<double>(), c["switch_distance"].get<double>());
                }
                rows.push_back(preview::side_by_side(row, 8));
                // At the switch distance: the tree's height in pixels there, base beside level.
                for (size_t k = 1; k < levels.size(); ++k) {
                    const double d = chain[k]["switch_distance"].get<double>();
                    const double px = d > 0 ? height * 1080.0 / (2 * std::tan(M_PI / 6) * d) : 1080;
                    preview::View s = v;
                    s.height = std::clamp(int(std::lround(px / (1 - 2 * v.margin))), 16, 480);
                    s.width = std::max(8, int(std::lround(s.height * double(v.width) / double(v.height))));
                    s.supersample = 4;
                    const preview::Image a = preview::render(levels[0], s), b = preview::render(levels[k], s);
                    size_t differ = 0, covered = 0;
                    for (int y = 0; y < a.height; ++y)
                        for (int x = 0; x < a.width; ++x) {
                            const preview::Rgb p = a.at(x, y), q = b.at(x, y);
                            covered += p != s.background || q != s.background;
                            differ += std::abs(int(p.r) - q.r) > 32 || std::abs(int(p.g) - q.g) > 32 || std::abs(int(p.b) - q.b) > 32;
                        }
                    std::printf("  %-22s level %zu at %.1f m (%d px tall): %.1f%% of the tree's pixels differ from level 0 by more than 32 levels\n",
                                name, k, d, s.height, covered ? 100.0 * double(differ) / double(covered) : 0.0);
                    pairs_all.push_back(preview::side_by_side({a, b}, 2));
                }
            }
            save("lod-chains.png", stack(rows, 12));
            save("lod-at-switch.png", preview::side_by_side(pairs_all, 10));
        }
        if (want('o')) {
            std::printf("(o) foliage by season, seed 1\n");
            std::vector<preview::Image> columns, leaf_panels;
            for (const char* name : {"quaking-aspen", "paper-birch", "red-alder", "sugar-maple", "white-oak",
                                     "eastern-redcedar", "coast-redwood", "white-mulberry", "lombardy-poplar",
                                     "douglas-fir"}) {
                nlohmann::json doc = {{"species", name}, {"seed", 1}, {"foliage", {{"enabled", false}}}};
                if (voxel_scale != 1.0) doc["mesh"] = {{"voxel_size", 0.015 * voxel_scale}};
                auto r = mesh_of(*engine, name, doc.dump());
                TriMesh wood = r.mesh;
                wood.colors.assign(3 * wood.vertex_count(), 0);
                for (size_t v = 0; v < wood.vertex_count(); ++v)
                    wood.colors[3 * v] = 120, wood.colors[3 * v + 1] = 100, wood.colors[3 * v + 2] = 84;
                wood.texcoords.clear();
                const species::Foliage& leaves = species::find(name)->foliage;
                std::vector<TriMesh> seasons;
                std::array<float, 3> lo = r.lo, hi = r.hi;
                for (spec::Season season : {spec::Season::summer, spec::Season::autumn, spec::Season::winter}) {
                    doc["foliage"] = {{"season", spec::season_name(season)}};
                    const RunResult leafy = engine->run_text(doc.dump(), {});
                    const spec::FoliageParams fp = spec::parse(doc).foliage;
                    const std::vector<foliage::LeafMesh> meshes = foliage::leaf_meshes(foliage::effective(leaves, fp), fp);
                    std::vector<foliage::LeafInstance> placed;
                    for (const encode::InstancedMesh& im : encode::decode_instances(leafy.bytes)) {
                        uint32_t m = 0;
                        while (m < meshes.size() && "foliage/" + meshes[m].name != im.name) ++m;
                        if (m == meshes.size()) throw std::runtime_error("no leaf mesh named " + im.name);
                        for (size_t i = 0; i < im.instances.size(); ++i) {
                            const encode::Placement& p = im.instances[i];
                            placed.push_back({p.translation, p.rotation, p.scale[0], im.colors[i], m, 0});
                        }
                    }
                    TriMesh all = wood;
                    const TriMesh lm = foliage::expand(placed, meshes);
                    const uint32_t base = uint32_t(all.vertex_count());
                    all.positions.insert(all.positions.end(), lm.positions.begin(), lm.positions.end());
                    all.normals.insert(all.normals.end(), lm.normals.begin(), lm.normals.end());
                    all.colors.insert(all.colors.end(), lm.colors.begin(), lm.colors.end());
                    for (uint32_t i : lm.indices) all.indices.push_back(base + i);
                    for (size_t i = 0; i < lm.positions.size(); ++i)
                        lo[i % 3] = std::min(lo[i % 3], lm.positions[i]), hi[i % 3] = std::max(hi[i % 3], lm.positions[i]);
                    std::printf("  %-22s %s: %zu leaves, %zu leaf triangles\n", "", spec::season_name(season),
                                placed.size(), lm.triangle_count());
                    if (season == spec::Season::summer && !placed.empty()) {  // the leaf itself, large
                        const foliage::LeafInstance one{{0, 0, 0}, {0, 0, 0, 1}, 1, placed[0].color, 0, 0};
                        preview::View lv = doc_view(150, 190);
                        lv.cull_back_faces = false;
                        lv.azimuth_deg = 0, lv.elevation_deg = 70;
                        lv.margin = 0.08;
                        leaf_panels.push_back(draw(foliage::expand({one}, meshes), lv));
                        std::printf("  %-22s leaf mesh %s: %zu triangles\n", "", meshes[0].name.c_str(),
                                    meshes[0].mesh.triangle_count());
                    }
                    seasons.push_back(std::move(all));
                }
                // One frame for the four (the leafy crown's box), the tree filling its panel.
                const double w = std::max(hi[0] - lo[0], hi[1] - lo[1]), h = hi[2] - lo[2];
                preview::View v = doc_view(320, int(std::clamp(320 * h / std::max(w, 1e-6), 240.0, 560.0)));
                v.elevation_deg = 5;
                v.cull_back_faces = false;  // leaves are single sheets, seen from both sides
                v.use_frame = true;
                v.frame_lo = lo, v.frame_hi = hi;
                std::vector<preview::Image> row{draw(wood, v)};
                for (const TriMesh& m : seasons) row.push_back(draw(m, v));
                save(std::string("foliage-") + name + ".png", preview::side_by_side(row, 12));
                preview::View g = v;
                g.width = 150, g.height = 210, g.supersample = 3;
                std::vector<preview::Image> col{draw(wood, g)};
                for (const TriMesh& m : seasons) col.push_back(draw(m, g));
                columns.push_back(stack(col, 6));
            }
            save("foliage-all.png", preview::side_by_side(columns, 4));
            save("foliage-leaves.png", preview::side_by_side(leaf_panels, 8));
        }
    } catch (const std::exception& ex) {
        std::fprintf(stderr, "make_doc_images: %s\n", ex.what());
        return 1;
    }
    return 0;
}

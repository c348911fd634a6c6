// make_doc_images: meshes a few specs with the real engine and writes the pictures of
// docs/model.md to docs/images/ (PNG), printing the figures the doc quotes.
//
//   make_doc_images [--out DIR] [--gen gen_tree.py] [--quick] [--only LETTERS]
//
// DIR defaults to <source>/docs/images, gen_tree.py to <source>/../shared/bench/gen_tree.py.
// --quick uses coarser voxels (for a smoke run). --only runs the named sections only
// (letters a-h as printed, e.g. --only gh for the cone-blend pictures). Not a test: run it
// by hand after changing the model and commit the pictures with the doc.
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/engine.hpp"
#include "kernels/field.h"
#include "model/field_program.hpp"
#include "preview/preview.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"

using namespace cambium;

// The kernels' field math with one double lane (as in server/http/field_query.cpp), to
// measure the cone-blend surface on the field itself rather than on the mesh.
namespace fieldd {
static inline double cm_fmax(double a, double b) { return a > b ? a : b; }
static inline double cm_fmin(double a, double b) { return a < b ? a : b; }
static inline double cm_clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }
static inline double cm_sqrt(double x) { return std::sqrt(x); }
#define CM_V double
#define CM_FN(name) name##_d
#include "kernels/field_math.inc"
#undef CM_V
#undef CM_FN
}  // namespace fieldd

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
};

std::string spec_json(const std::vector<Node>& nodes, double voxel, const std::string& model = "") {
    std::string s = "{\"skeleton\":{\"internodes\":[";
    for (size_t i = 0; i < nodes.size(); ++i) {
        const Node& n = nodes[i];
        if (i) s += ",";
        s += "{\"id\":" + std::to_string(n.id) + ",\"parent\":" + (n.parent < 0 ? std::string("null") : std::to_string(n.parent));
        s += ",\"start\":[" + fmt("%.17g", n.a[0]) + "," + fmt("%.17g", n.a[1]) + "," + fmt("%.17g", n.a[2]) + "]";
        s += ",\"end\":[" + fmt("%.17g", n.b[0]) + "," + fmt("%.17g", n.b[1]) + "," + fmt("%.17g", n.b[2]) + "]";
        s += ",\"base_radius\":" + fmt("%.17g", n.rb) + ",\"tip_radius\":" + fmt("%.17g", n.rt) + "}";
    }
    s += "]}";
    if (!model.empty()) s += ",\"model\":" + model;
    s += ",\"mesh\":{\"voxel_size\":" + fmt("%.17g", voxel * voxel_scale) + "}}";
    return s;
}

MeshResult mesh_of(const Engine& e, const std::string& name, const std::string& spec) {
    const auto t0 = std::chrono::steady_clock::now();
    MeshResult r = e.run_text(spec, {});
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

void save(const std::string& name, const preview::Image& im) {
    const std::string path = out_dir + "/" + name;
    preview::save_png(path, im);
    std::printf("  wrote %s (%dx%d)\n", path.c_str(), im.width, im.height);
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
            std::fprintf(stderr, "usage: %s [--out DIR] [--gen gen_tree.py] [--quick] [--only LETTERS]\n", argv[0]);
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
            auto off = mesh_of(*engine, "bulge_reduction false", spec_json(nodes, h, "{\"bulge_reduction\":false}"));
            auto on = mesh_of(*engine, "bulge_reduction true", spec_json(nodes, h, "{\"bulge_reduction\":true}"));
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
                auto r = engine->run_text(spec_json(nodes, h, "{\"bulge_factor\":" + fmt("%.3f", k) + "}"), {});
                const Excess e = radial_excess(r.mesh, 0.6, 1.4, nominal);
                std::printf("  bulge_factor %.2f: max excess %+.4f (%+.1f%%), least %+.4f\n", k, e.max_excess,
                            100 * e.max_excess / rAt, e.min_excess);
            }
        }

        // (c) Figure 8: two cone primitives at 180 and 90 degrees, bulge reduction on
        if (want('c')) {
            std::printf("(c) Figure 8: 180- and 90-degree junctions\n");
            const double rAb = 0.12, rAt = 0.10, rBb = 0.10, rBt = 0.06, h = 0.003;
            auto straight = mesh_of(*engine, "180 degrees",
                                    spec_json({{0, -1, {0, 0, 0}, {0, 0, 1}, rAb, rAt}, {1, 0, {0, 0, 1}, {0, 0, 2}, rBb, rBt}}, h));
            auto elbow = mesh_of(*engine, "90 degrees",
                                 spec_json({{0, -1, {0, 0, 0}, {0, 0, 1}, rAb, rAt}, {1, 0, {0, 0, 1}, {1, 0, 1}, rBb, rBt}}, h));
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
                MeshResult r;
                DistanceField f;
            };
            auto run_case = [&](const std::string& name, const std::string& opts) {
                const std::string text = spec_json(fn3, h, "{\"type\":\"cone-blend\"," + opts + "}");
                MeshResult r = mesh_of(*engine, name, text);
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
    } catch (const std::exception& ex) {
        std::fprintf(stderr, "make_doc_images: %s\n", ex.what());
        return 1;
    }
    return 0;
}

// make_doc_images: meshes a few specs with the real engine and writes the pictures of
// docs/model.md to docs/images/ (PNG), printing the figures the doc quotes.
//
//   make_doc_images [--out DIR] [--gen gen_tree.py] [--quick]
//
// DIR defaults to <source>/docs/images, gen_tree.py to <source>/../shared/bench/gen_tree.py.
// --quick uses coarser voxels (for a smoke run). Not a test: run it by hand after changing
// the model and commit the pictures with the doc.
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
#include "preview/preview.hpp"

using namespace cambium;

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

}  // namespace

int main(int argc, char** argv) {
    out_dir = std::string(CAMBIUM_SOURCE_DIR) + "/docs/images";
    std::string gen = std::string(CAMBIUM_SOURCE_DIR) + "/../shared/bench/gen_tree.py";
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--out" && i + 1 < argc) out_dir = argv[++i];
        else if (a == "--gen" && i + 1 < argc) gen = argv[++i];
        else if (a == "--quick") voxel_scale = 2.5;
        else {
            std::fprintf(stderr, "usage: %s [--out DIR] [--gen gen_tree.py] [--quick]\n", argv[0]);
            return 2;
        }
    }
    try {
        std::filesystem::create_directories(out_dir);
        auto engine = Engine::create_default();
        std::printf("device: %s\n", engine->runtime().device_name().c_str());

        // (a) a lone tapered internode: the cone primitive
        std::printf("(a) cone primitive\n");
        {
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
        std::printf("(b) Figure 7: straight continuation, bulge reduction off / on\n");
        {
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
        std::printf("(c) Figure 8: 180- and 90-degree junctions\n");
        {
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
        std::printf("(d) two-branch.json\n");
        {
            std::string text = read_file(std::string(CAMBIUM_SOURCE_DIR) + "/proto/examples/two-branch.json");
            const std::string from = "\"voxel_size\": 0.02";
            if (text.find(from) == std::string::npos) throw std::runtime_error("two-branch.json: voxel_size not found");
            text.replace(text.find(from), from.size(), "\"voxel_size\": " + fmt("%.4f", vd * voxel_scale));
            auto r = mesh_of(*engine, "two-branch", text);
            preview::View v = doc_view(720, 1000);
            v.azimuth_deg = 25;
            save("two-branch.png", draw(r.mesh, v));
        }
        std::printf("(e) sapling.json\n");
        {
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
        std::printf("(f) gen_tree.py 100 --seed 1\n");
        {
            const std::string skel = run_command("python3 '" + gen + "' 100 --seed 1");
            const std::string text = "{\"skeleton\": " + skel + ", \"mesh\": {\"voxel_size\": " +
                                     fmt("%.4f", 0.01 * voxel_scale) + "}}";
            auto r = mesh_of(*engine, "tree-100", text);
            preview::View v = doc_view(860, 1000);
            v.azimuth_deg = 30;
            v.elevation_deg = 10;
            save("tree-100.png", draw(r.mesh, v));
        }
    } catch (const std::exception& ex) {
        std::fprintf(stderr, "make_doc_images: %s\n", ex.what());
        return 1;
    }
    return 0;
}

// bench_foliage: leaf placement speed (issue 24 part 5: 100,000 leaves placed in at most
// 50 ms) and the leaf counts of every species preset.
//
//   bench_foliage [--repeat N] [--leaves N]
//
// Prints, for every species preset (seed 1, its own L-system and voxel size): internodes,
// leaf-bearing twigs, the count estimate and the placed count in summer (and in winter),
// the leaf meshes (variants, triangles each), the leaf area (one side, from the meshes and
// the instance scales), the crown's leaf area index (leaf area over the ellipse of the
// leaves' x and y extent: a sanity figure for docs/foliage.md) and the median time of N
// runs of estimate_count() and place(). Then the headline: place() of N leaves (default 100,000)
// on the paper birch and on the douglas-fir preset, the density scaled so the estimate is N
// (density beyond the request's [0, 2] is allowed here: the bench calls the library, not the
// parser), in ms and ns per leaf. Single thread. No assertions: figures only.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "bench_util.hpp"
#include "foliage/foliage.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"
#include "species/species.hpp"

using namespace cambium;
using bench::median;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

size_t bearing_twigs(const std::vector<foliage::LeafInstance>& leaves) {
    std::vector<uint32_t> ids;
    ids.reserve(leaves.size());
    for (const auto& l : leaves) ids.push_back(l.internode);
    std::sort(ids.begin(), ids.end());
    return size_t(std::unique(ids.begin(), ids.end()) - ids.begin());
}

// One side's area of a mesh.
double mesh_area(const TriMesh& m) {
    double a = 0;
    for (size_t t = 0; t < m.triangle_count(); ++t) {
        const float* p[3];
        for (int k = 0; k < 3; ++k) p[k] = &m.positions[3 * m.indices[3 * t + k]];
        const double u[3] = {p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]};
        const double v[3] = {p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]};
        const double c[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
        a += 0.5 * std::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
    }
    return a;
}

// Leaf area and leaf area index over the ellipse of the leaves' x, y extent.
void leaf_area(const std::vector<foliage::LeafInstance>& leaves, const std::vector<foliage::LeafMesh>& meshes,
               double* area, double* lai) {
    std::vector<double> a;
    for (const auto& m : meshes) a.push_back(mesh_area(m.mesh));
    double lo[2] = {1e30, 1e30}, hi[2] = {-1e30, -1e30};
    *area = 0;
    for (const auto& l : leaves) {
        *area += a[l.mesh] * double(l.scale) * double(l.scale);
        for (int k = 0; k < 2; ++k) lo[k] = std::min(lo[k], double(l.position[k])), hi[k] = std::max(hi[k], double(l.position[k]));
    }
    const double crown = leaves.empty() ? 0 : 0.25 * 3.14159265358979 * (hi[0] - lo[0]) * (hi[1] - lo[1]);
    *lai = crown > 0 ? *area / crown : 0;
}

}  // namespace

int main(int argc, char** argv) {
    int repeat = 9;
    double target = 100000;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--repeat" && i + 1 < argc) repeat = std::max(1, std::atoi(argv[++i]));
        else if (a == "--leaves" && i + 1 < argc) target = std::max(1.0, std::atof(argv[++i]));
        else {
            std::fprintf(stderr, "usage: %s [--repeat N] [--leaves N]\n", argv[0]);
            return 2;
        }
    }

    std::printf("%-17s %10s %6s %10s %8s %8s %6s %15s %8s %5s %8s %8s\n", "species (seed 1)", "internodes", "twigs",
                "estimate", "summer", "winter", "meshes", "tris/mesh", "leaf_m2", "LAI", "estim_ms", "place_ms");
    for (const species::Species& s : species::all()) {
        const Skeleton sk = Skeleton::from_spec(spec::parse(json{{"species", s.name}, {"seed", 1}}));
        foliage::FoliageParams p = spec::default_foliage(s.foliage);
        const double est = foliage::estimate_count(sk, s.foliage, p);
        std::vector<double> te, tp;
        std::vector<foliage::LeafInstance> leaves;
        for (int r = 0; r < repeat; ++r) {
            auto t0 = Clock::now();
            volatile double e = foliage::estimate_count(sk, s.foliage, p);
            (void)e;
            te.push_back(ms_since(t0));
            t0 = Clock::now();
            leaves = foliage::place(sk, s.foliage, p);
            tp.push_back(ms_since(t0));
        }
        foliage::FoliageParams w = p;
        w.season = foliage::Season::winter;
        const size_t winter = foliage::place(sk, s.foliage, w).size();
        const auto meshes = foliage::leaf_meshes(s.foliage, p);
        std::string tris;
        for (const auto& m : meshes) tris += (tris.empty() ? "" : "/") + std::to_string(m.mesh.triangle_count());
        double area = 0, lai = 0;
        leaf_area(leaves, meshes, &area, &lai);
        std::printf("%-17s %10zu %6zu %10.0f %8zu %8zu %6zu %15s %8.1f %5.2f %8.2f %8.2f\n", s.name.c_str(), sk.size(),
                    bearing_twigs(leaves), est, leaves.size(), winter, meshes.size(), tris.c_str(), area, lai,
                    median(te), median(tp));
    }

    std::printf("\nplace() of about %.0f leaves (median of %d runs, one thread)\n", target, repeat);
    std::printf("%-17s %9s %10s %10s %10s %12s\n", "species (seed 1)", "density", "leaves", "place_ms", "ns/leaf",
                "instanced_tris");
    for (const char* name : {"paper-birch", "douglas-fir"}) {
        const species::Species& s = *species::find(name);
        const Skeleton sk = Skeleton::from_spec(spec::parse(json{{"species", s.name}, {"seed", 1}}));
        foliage::FoliageParams p = spec::default_foliage(s.foliage);
        p.density = target / foliage::estimate_count(sk, s.foliage, p);
        std::vector<double> tp;
        std::vector<foliage::LeafInstance> leaves;
        for (int r = 0; r < repeat; ++r) {
            const auto t0 = Clock::now();
            leaves = foliage::place(sk, s.foliage, p);
            tp.push_back(ms_since(t0));
        }
        const auto meshes = foliage::leaf_meshes(s.foliage, p);
        const double ms = median(tp);
        std::printf("%-17s %9.3f %10zu %10.2f %10.1f %12zu\n", name, p.density, leaves.size(), ms,
                    1e6 * ms / double(leaves.size()), foliage::instanced_triangles(leaves, meshes));
    }
    return 0;
}

// Forest batches (issue 10): a forest of --instances instances of --trees distinct
// 1,000-internode trees (../shared/bench/gen_tree.py, seeds 1..trees) against the same
// trees alone, each run on a cold cache, in-process through batch::BatchManager (the code
// behind POST /v1/batches: planning, dedup, scheduling, scene and manifest).
//
//   bench_batch [--trees 50] [--instances 1000] [--n 1000] [--voxel 0.01] [--devices 1|2] [--repeat R]
//
// Rows: "direct" (the distinct trees made back to back with Engine::run on one device, no
// batch machinery: the floor), "alone" (a batch of the distinct trees once each), "forest"
// (the batch of all instances), and the ratio forest / direct. --devices 2 reruns the
// batches in a child process with POCL_DEVICES="pthread basic" (PoCL's two CPU devices) and
// prints the per-device split. --repeat R alternates the alone and forest batches R times
// and reports medians (the ratio is then robust to other load on the machine).
// With "impostor" in --defaults the direct row is followed by the distinct trees' impostors
// made back to back with Engine::run_impostor: where their time went, the slowest trees.
// --write-request FILE writes the forest batch (with --defaults) as POST /v1/batches takes it
// and exits: tests/web/forest_bench.cjs runs it through a real cambiumd and the forest view.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <algorithm>
#include <random>
#include <string>
#include <thread>

#include "asset/asset.hpp"
#include "batch/batches.hpp"
#include "bench_util.hpp"
#include "core/process_tuning.hpp"

using namespace cambium;
using nlohmann::json;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

double secs(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

struct Result {
    double seconds = 0;
    json op;
    // What a viewer pays for the whole forest at full detail: the scene's bytes, and the
    // triangles its instances draw (each instance's tree mesh, and the leaf instances').
    size_t scene_bytes = 0;
    double wood_triangles = 0, leaf_triangles = 0;
    double impostor_ms = 0;  // the impostors' run_impostor time (their entries' compute_ms), summed
    size_t impostors = 0;
    std::vector<batch::Scheduler::DeviceStats> devices;
};

Result run_batch(const std::vector<const Engine*>& engines, const json& forest, const fs::path& dir) {
    fs::remove_all(dir);
    cache::Options co;
    co.dir = (dir / "cache").string();
    co.disk_bytes = 64ull << 30;
    co.memory_bytes = 4ull << 30;
    cache::Store store(co);
    batch::BatchOptions bo;
    bo.dir = (dir / "ops").string();
    Result res;
    {
        batch::BatchManager m(bo, store, engines, [&](size_t d, const spec::TreeSpec& s, const RequestKey& k, const CancelCheck& c) {
            return asset::make(*engines[d], s, Format::glb, k.key, store, nullptr, c);
        });
        const Clock::time_point t0 = Clock::now();
        const std::string id = m.submit(forest)["name"].get<std::string>().substr(11);
        for (;;) {
            res.op = *m.get(id);
            if (res.op["done"].get<bool>()) break;
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
        }
        res.seconds = secs(t0, Clock::now());
        if (res.op.contains("response")) {
            const json& r = res.op["response"];
            auto key_of = [](const std::string& asset) {
                const std::string k = asset.substr(asset.rfind('/') + 1);
                return k.substr(0, k.find('.'));
            };
            if (auto e = store.get(key_of(r["scene"].get<std::string>())); e && e->bytes) res.scene_bytes = e->bytes->size();
            if (auto e = store.get(key_of(r["manifest"].get<std::string>())); e && e->bytes) {
                const json man = json::parse(e->bytes->begin(), e->bytes->end());
                for (const json& t : man["trees"]) {
                    res.wood_triangles += t["triangles"].get<double>() * t["instances"].get<double>();
                    // the impostors' own compute (run_impostor, as stored in their entries)
                    if (t.contains("impostor"))
                        if (auto im = store.get(t["impostor"]["key"].get<std::string>()); im) {
                            res.impostor_ms += im->meta.value("compute_ms", 0.0);
                            ++res.impostors;
                        }
                }
            }
            res.leaf_triangles = r["foliage"].value("triangles", 0.0);
        }
        m.shutdown();  // the workers' books close just after the last tree finishes the operation
        res.devices = m.devices();
    }
    fs::remove_all(dir);
    return res;
}

}  // namespace

int main(int argc, char** argv) {
    int trees = 50, instances = 1000, n = 1000, devices = 1, repeat = 1;
    double voxel = 0.01, side = 1000;
    bool child = false, species = false, voxel_given = false, side_given = false;
    std::string defaults_text, write_request;
    std::string gen = std::string(CAMBIUM_SOURCE_DIR) + "/../shared/bench/gen_tree.py";
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        auto next = [&] { return i + 1 < argc ? std::string(argv[++i]) : std::string(); };
        if (a == "--trees") trees = std::atoi(next().c_str());
        else if (a == "--instances") instances = std::atoi(next().c_str());
        else if (a == "--n") n = std::atoi(next().c_str());
        else if (a == "--voxel") voxel = std::atof(next().c_str()), voxel_given = true;
        else if (a == "--species") species = true;
        else if (a == "--side") side = std::atof(next().c_str()), side_given = true;
        else if (a == "--defaults") defaults_text = next();
        else if (a == "--devices") devices = std::atoi(next().c_str());
        else if (a == "--repeat") repeat = std::max(1, std::atoi(next().c_str()));
        else if (a == "--gen") gen = next();
        else if (a == "--child") child = true;
        else if (a == "--write-request") write_request = next();
        else {
            std::fprintf(stderr, "usage: %s [--trees T] [--instances I] [--n N] [--voxel V] [--devices 1|2] [--gen gen_tree.py]\n"
                         "          [--species] [--side S] [--defaults JSON] [--write-request FILE]\n",
                         argv[0]);
            return 2;
        }
    }
    if (trees < 1 || instances < trees) {
        std::fprintf(stderr, "need 1 <= trees <= instances\n");
        return 2;
    }
    enable_huge_pages(argv);
    // The forests: the distinct trees as named specs; "alone" places each once, "forest"
    // places instance i of tree i % trees at a random spot.
    // --species (issue 26's forest): tree t is preset t % 10 (proto/species.json's order)
    // with seed 1 + t / 10, leaves and all, at voxel 0.02 in a 200 m square unless given.
    if (species && !voxel_given) voxel = 0.02;
    if (species && !side_given) side = 200;
    static const char* kPresets[] = {"quaking-aspen", "paper-birch",    "red-alder",      "sugar-maple",
                                     "white-oak",     "eastern-redcedar", "coast-redwood", "white-mulberry",
                                     "lombardy-poplar", "douglas-fir"};
    json specs = json::object();
    for (int t = 0; t < trees; ++t) {
        json doc;
        if (species) {
            doc = {{"species", kPresets[t % 10]}, {"seed", 1 + t / 10}};
        } else {
            std::string what;
            doc = bench::tree_doc("", gen, n, t + 1, &what);
            if (doc.is_null()) return 1;
        }
        doc["mesh"]["voxel_size"] = voxel;
        specs["t" + std::to_string(t)] = doc;
    }
    std::mt19937 rng(1);
    std::uniform_real_distribution<double> pos(-side / 2, side / 2), rot(0, 360), sc(0.8, 1.25);
    json alone = {{"specs", specs}, {"trees", json::array()}}, forest = {{"specs", specs}, {"trees", json::array()}};
    if (!defaults_text.empty()) alone["defaults"] = forest["defaults"] = json::parse(defaults_text);
    for (int t = 0; t < trees; ++t) alone["trees"].push_back({{"spec", "t" + std::to_string(t)}});
    for (int i = 0; i < instances; ++i)
        forest["trees"].push_back({{"spec", "t" + std::to_string(i % trees)},
                                   {"position", {pos(rng), pos(rng), 0}},
                                   {"rotation_z", rot(rng)},
                                   {"scale", sc(rng)}});
    if (!write_request.empty()) {  // the forest as POST /v1/batches takes it (the forest view's benchmark)
        forest["name"] = "bench_batch forest";
        std::ofstream(write_request) << forest.dump() << "\n";
        std::printf("wrote %s: %d instances of %d trees\n", write_request.c_str(), instances, trees);
        return 0;
    }
    const fs::path dir = fs::temp_directory_path() / ("cambium-bench-batch-" + std::to_string(::getpid()));

    std::vector<std::unique_ptr<Engine>> owned;
    std::vector<const Engine*> engines;
    if (child) {
        for (auto& rt : compute::Runtime::create_all({}))
            owned.push_back(std::make_unique<Engine>(rt)), engines.push_back(owned.back().get());
    } else {
        owned.push_back(std::make_unique<Engine>(compute::Runtime::create()));
        engines.push_back(owned.back().get());
    }
    std::string names;
    for (const Engine* e : engines) names += (names.empty() ? "" : " + ") + e->runtime().label();
    if (species)
        std::printf("%d distinct species trees (10 presets, seeds 1..%d) at voxel %g, %d instances in a %g m square; "
                    "%zu device(s): %s\n",
                    trees, (trees + 9) / 10, voxel, instances, side, engines.size(), names.c_str());
    else
        std::printf("%d distinct gen_tree %d trees (seeds 1..%d) at voxel %g, %d instances; %zu device(s): %s\n", trees,
                    n, trees, voxel, instances, engines.size(), names.c_str());
    if (!defaults_text.empty()) std::printf("defaults: %s\n", defaults_text.c_str());

    double direct = 0;
    if (!child) {
        const Clock::time_point t0 = Clock::now();
        size_t tris = 0, n_lods = 0;
        double st_eval = 0, st_mesh = 0, st_measure = 0, st_encode = 0, st_foliage = 0, st_total = 0, st_lods = 0;
        for (const auto& [name, doc] : specs.items()) {
            json merged = alone.value("defaults", json::object());
            merged.merge_patch(doc);
            const spec::TreeSpec s = spec::parse(merged);
            RunOptions ro;
            const RunResult rr = engines[0]->run(s, ro);
            tris += rr.mesh().geometry.triangle_count();
            const StageTimes& t = rr.times;
            st_eval += t.evaluate_ms();
            st_mesh += t.grid_ms + t.contour_ms + t.normals_ms + t.project_ms + t.simplify_ms;
            st_measure += t.measure_ms;
            st_encode += t.encode_ms;
            st_total += t.total_ms();
            if (rr.mesh().foliage) st_foliage += rr.mesh().foliage->ms;
            for (const LodResult& l : rr.mesh().lods) st_lods += l.ms, ++n_lods;
        }
        direct = secs(t0, Clock::now());
        std::printf("direct: %d trees back to back with Engine::run: %.2f s (%.2f trees/s, %.1f M triangles)\n", trees,
                    direct, trees / direct, double(tris) * 1e-6);
        // where it went (summed over the trees; a level's ms is its simplification or
        // re-mesh, its lod_error measurement and its encode, parts of the stages' times)
        std::printf("        stages: evaluate %.2f s, mesh %.2f s, measure %.2f s, encode %.2f s, leaves (placement and levels) %.2f s, "
                    "total %.2f s; %zu levels of detail: %.2f s\n",
                    st_eval * 1e-3, st_mesh * 1e-3, st_measure * 1e-3, st_encode * 1e-3, st_foliage * 1e-3,
                    st_total * 1e-3, n_lods, st_lods * 1e-3);
        // The impostors (spec "impostor"), made back to back with Engine::run_impostor, and
        // where their time went (summed over the trees; composite and assembly are thread
        // time, the rest wall time), the slowest trees named.
        double im_total = 0, im_sk = 0, im_build = 0, im_index = 0, im_kernel = 0, im_leaves = 0, im_splat = 0,
               im_comp = 0, im_asm = 0, im_mips = 0, im_png = 0;
        uint64_t im_rays = 0, im_traced = 0;
        int n_im = 0;
        std::vector<std::pair<double, std::string>> slow;
        const Clock::time_point ti = Clock::now();
        for (const auto& [name, doc] : specs.items()) {
            json merged = alone.value("defaults", json::object());
            merged.merge_patch(doc);
            const spec::TreeSpec s = spec::parse(merged);
            if (!s.impostor.enabled) continue;
            const Clock::time_point t1 = Clock::now();
            const ImpostorResult ir = engines[0]->run_impostor(s, s.impostor);
            const double ms = secs(t1, Clock::now()) * 1e3;
            ++n_im;
            im_total += ms;
            im_sk += ir.times.skeleton_ms;
            im_build += ir.times.build_ms;
            im_index += ir.times.index_ms;
            im_kernel += ir.times.kernel_ms;
            im_leaves += ir.breakdown.leaves_ms;
            im_splat += ir.breakdown.splat_index_ms;
            im_comp += ir.breakdown.composite_ms;
            im_asm += ir.breakdown.assemble_ms;
            im_mips += ir.breakdown.mips_ms;
            im_png += ir.breakdown.png_ms;
            im_rays += ir.rays;
            im_traced += ir.breakdown.rays_traced;
            slow.push_back({ms, doc.value("species", name) + " seed " + std::to_string(doc.value("seed", 0)) + " (" +
                                    std::to_string(ir.primitives) + " prims, " +
                                    std::to_string(ir.breakdown.rays_traced) + " rays, kernel " +
                                    std::to_string(int(ir.times.kernel_ms)) + " ms)"});
        }
        if (n_im) {
            const double wall = secs(ti, Clock::now());
            std::printf("direct impostors: %d back to back with Engine::run_impostor: %.2f s (%.3f s a tree)\n", n_im, wall,
                        wall / n_im);
            std::printf("        skeleton %.2f s, build %.2f s, trace index %.2f s, kernel %.2f s (%.1f M of %.1f M rays traced), "
                        "leaves %.2f s, splat index %.2f s, composite %.2f s (thread), assembly %.2f s (thread), mips %.2f s, "
                        "PNGs %.2f s\n",
                        im_sk * 1e-3, im_build * 1e-3, im_index * 1e-3, im_kernel * 1e-3, im_traced * 1e-6, im_rays * 1e-6,
                        im_leaves * 1e-3, im_splat * 1e-3, im_comp * 1e-3, im_asm * 1e-3, im_mips * 1e-3, im_png * 1e-3);
            std::sort(slow.rbegin(), slow.rend());
            for (size_t k = 0; k < std::min<size_t>(5, slow.size()); ++k)
                std::printf("        slowest %zu: %.0f ms %s\n", k + 1, slow[k].first, slow[k].second.c_str());
        }
    }
    std::vector<double> ta, tf;
    Result a, f;
    for (int k = 0; k < repeat; ++k) {
        a = run_batch(engines, alone, dir);
        ta.push_back(a.seconds);
        std::printf("alone:  batch of the %d trees once each: %.2f s (%.2f trees/s), %s\n", trees, a.seconds,
                    trees / a.seconds, a.op["metadata"]["state"].get<std::string>().c_str());
        f = run_batch(engines, forest, dir);
        tf.push_back(f.seconds);
        std::printf("forest: batch of %d instances: %.2f s (%.2f trees/s, %.0f instances/s), %s, %zu distinct, scene %s\n",
                    instances, f.seconds, trees / f.seconds, instances / f.seconds,
                    f.op["metadata"]["state"].get<std::string>().c_str(), f.op["metadata"]["unique_trees"].get<size_t>(),
                    f.op.contains("response") ? "made" : "missing");
        std::printf("        scene %.1f MB; at full detail it draws %.1f M triangles (wood %.1f M, leaves %.1f M)\n",
                    f.scene_bytes * 1e-6, (f.wood_triangles + f.leaf_triangles) * 1e-6, f.wood_triangles * 1e-6,
                    f.leaf_triangles * 1e-6);
        if (f.impostors)
            std::printf("        %zu impostors: their run_impostor time summed %.2f s (alone batch: %.2f s)\n", f.impostors,
                        f.impostor_ms * 1e-3, a.impostor_ms * 1e-3);
        std::fflush(stdout);
    }
    // Each forest run against the alone run just before it (the same machine state), then
    // the median of those ratios (the mean of the middle two for an even count).
    std::vector<double> ratios;
    std::string each;
    for (size_t k = 0; k < ta.size(); ++k) {
        ratios.push_back(tf[k] / ta[k]);
        each += (k ? ", " : "") + std::to_string(ratios.back()).substr(0, 5);
    }
    std::sort(ratios.begin(), ratios.end());
    const size_t h = ratios.size() / 2;
    const double ratio = ratios.size() % 2 ? ratios[h] : 0.5 * (ratios[h - 1] + ratios[h]);
    const double ma = bench::median(ta), mf = bench::median(tf);
    if (repeat > 1) std::printf("medians of %d: alone %.2f s, forest %.2f s; pair ratios %s\n", repeat, ma, mf, each.c_str());
    std::printf("ratio forest / alone: %.3f", ratio);
    if (direct > 0) std::printf(", forest / direct: %.3f", mf / direct);
    std::printf("\n");
    for (const auto& d : f.devices)
        std::printf("  device %s: %llu trees (%llu stolen), busy %.2f s, %.3g voxels/s\n", d.label.c_str(),
                    (unsigned long long)d.tasks, (unsigned long long)d.stolen, d.busy_s, d.throughput);
    std::fflush(stdout);
    if (!child && devices >= 2) {
        std::printf("\n-- two devices (POCL_DEVICES=\"pthread basic\") --\n");
        std::fflush(stdout);
        std::string cmd = "POCL_DEVICES='pthread basic' '" + std::string(argv[0]) + "' --child --trees " +
                          std::to_string(trees) + " --instances " + std::to_string(instances) + " --n " +
                          std::to_string(n) + " --voxel " + std::to_string(voxel) + " --repeat " +
                          std::to_string(repeat) + " --gen '" + gen + "' --side " + std::to_string(side) +
                          (species ? " --species" : "");
        if (!defaults_text.empty() && defaults_text.find('\'') == std::string::npos)
            cmd += " --defaults '" + defaults_text + "'";
        std::fputs(bench::run_capture(cmd).c_str(), stdout);
    }
    return 0;
}

// Particle-flow benchmark (not part of the test suite): prints figures, asserts nothing.
//
//   bench_flow [--n N] [--gen gen_tree.py] [--seed S] [--spec FILE] [--model blobtree|cone-blend]
//              [--max-steps K] [--no-trails] [--repeat R] [--dump trails.csv] [--random S]
//              [--gate] [--hysteresis H] [--force STEPS] [--stall-steps STEPS] [--spacing S] [--no-feed]
//              [--no-fallbacks] [--diag] [--straight] [--limb-hyst] [--speed V] [--beam-k K]
//              [--beam-c C] [--link-k K] [--link-c C] [--max-particles N] [--print-skeleton K]
// (--random: tests/support's random tree of --n internodes, 12 unless given; --no-feed: the
// flow without Cambium's rings on unfed limbs and after stalls; --no-fallbacks: without any
// fallback ("flow": {"fallbacks": false}); --diag: the starvation figures of docs/flow.md
// (limbs by circumference, entered, peak loop size); --straight: beams to the chords of bent
// internodes (the flow before issue 27 part 4), --limb-hyst: no hysteresis between the
// internodes of one limb; --print-skeleton K: the first K internodes; the other
// options set FlowParams fields)
//
// Runs server/flow's whole flow (seed 000 section 3) on the ../shared/bench/gen_tree.py
// tree of N internodes (default 1,000, seed 1; or on a spec file) and prints the particle
// steps per second, the total flow time (target: <= 2 s for the 1,000-internode tree),
// the time in the device steps, and the flow's statistics (tips reached, relinks, drift,
// peak particles, steps).
#include <algorithm>
#include <cmath>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "bench_util.hpp"
#include "compute/runtime.hpp"
#include "flow/flow.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "support/random_tree.hpp"

using namespace cambium;
using bench::median;


int main(int argc, char** argv) {
    int n = 1000, seed = 1, repeat = 1;
    std::string gen = std::string(CAMBIUM_SOURCE_DIR) + "/../shared/bench/gen_tree.py";
    std::string spec_file, model = "blobtree";
    flow::FlowParams params;
    bool model_set = false;
    int random_seed = -1;  // --random S: tests/support's random tree (--n internodes, 12 unless given)
    bool n_set = false;
    int print_nodes = 0;
    bool diag = false;
    bool straight = false;  // --straight: beams to the chords of bent internodes (as before the arcs)  // --diag: the starvation figures of docs/flow.md  // --print-skeleton K: the first K internodes (debugging)
    std::string dump;  // --dump FILE: trail points as CSV (particle,x,y,z,u,v,loop)
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--n" && i + 1 < argc) {
            n = std::atoi(argv[++i]);
            n_set = true;
        } else if (a == "--gen" && i + 1 < argc)
            gen = argv[++i];
        else if (a == "--seed" && i + 1 < argc)
            seed = std::atoi(argv[++i]);
        else if (a == "--spec" && i + 1 < argc)
            spec_file = argv[++i];
        else if (a == "--model" && i + 1 < argc) {
            model = argv[++i];
            model_set = true;
        } else if (a == "--max-steps" && i + 1 < argc)
            params.max_steps = size_t(std::atol(argv[++i]));
        else if (a == "--repeat" && i + 1 < argc)
            repeat = std::max(1, std::atoi(argv[++i]));
        else if (a == "--no-trails")
            params.trails = false;
        else if (a == "--gate")
            params.gate_at_tips = true;
        else if (a == "--stall-steps" && i + 1 < argc)
            params.stall_steps = std::atoi(argv[++i]);
        else if (a == "--spacing" && i + 1 < argc)
            params.ring_spacing = std::atof(argv[++i]);
        else if (a == "--random" && i + 1 < argc)
            random_seed = std::atoi(argv[++i]);
        else if (a == "--hysteresis" && i + 1 < argc)
            params.hysteresis = std::atof(argv[++i]);
        else if (a == "--force" && i + 1 < argc)
            params.force_relink_steps = std::atoi(argv[++i]);
        else if (a == "--beam-k" && i + 1 < argc)
            params.beam_k = std::atof(argv[++i]);
        else if (a == "--beam-c" && i + 1 < argc)
            params.beam_damping = std::atof(argv[++i]);
        else if (a == "--speed" && i + 1 < argc)
            params.initial_speed = std::atof(argv[++i]);
        else if (a == "--no-fallbacks")
            params.fallbacks = false;
        else if (a == "--limb-hyst")
            params.limb_hysteresis_only = true;
        else if (a == "--straight")
            straight = true;
        else if (a == "--diag")
            diag = true;
        else if (a == "--max-particles" && i + 1 < argc)
            params.max_particles = size_t(std::atol(argv[++i]));
        else if (a == "--link-k" && i + 1 < argc)
            params.link_k = std::atof(argv[++i]);
        else if (a == "--link-c" && i + 1 < argc)
            params.link_damping = std::atof(argv[++i]);
        else if (a == "--no-feed")
            params.feed_limbs = false;
        else if (a == "--print-skeleton" && i + 1 < argc)
            print_nodes = std::atoi(argv[++i]);
        else if (a == "--dump" && i + 1 < argc)
            dump = argv[++i];
        else {
            std::fprintf(stderr,
                         "usage: %s [--n N] [--gen gen_tree.py] [--seed S] [--spec FILE] [--model M] [--max-steps K] "
                         "[--no-trails] [--repeat R]\n",
                         argv[0]);
            return 2;
        }
    }
    nlohmann::json doc;
    std::string what;
    if (random_seed >= 0) {
        test::RandomTreeOptions o;
        o.internodes = n_set ? n : 12;
        doc = test::random_tree(uint64_t(random_seed), o);
        what = "random tree seed " + std::to_string(random_seed);
        spec_file = "random";
    } else {
        doc = bench::tree_doc(spec_file, gen, n, seed, &what);
        if (doc.is_null()) return 1;
    }
    if (model_set || spec_file.empty() || !doc.contains("model")) doc["model"] = {{"type", model}};
    const auto sp = spec::parse(doc);
    const auto sk = Skeleton::from_spec(sp);
    const auto prog = model::build(sk, sp.model);
    for (int i = 0; i < print_nodes && i < int(sk.size()); ++i) {
        const auto& nd = sk.internodes()[size_t(i)];
        std::printf("node %d id %lld parent %d t %.2f cont %d (%.3f %.3f %.3f) -> (%.3f %.3f %.3f) r %.4f -> %.4f\n", i,
                    (long long)nd.id, nd.parent, nd.parent_t, int(nd.continuation), nd.start[0], nd.start[1], nd.start[2],
                    nd.end[0], nd.end[1], nd.end[2], nd.base_radius, nd.tip_radius);
    }
    if (!straight) params.axes = model::internode_axes(sk, sp.model);
    auto rt = compute::Runtime::create();
    std::printf("bench_flow: %s, model %s, %zu internodes, %zu terms, device %s\n", what.c_str(),
                doc["model"].value("type", "blobtree").c_str(), sk.size(), prog.size(), rt->describe().c_str());
    std::vector<double> secs;
    flow::FlowResult res;
    for (int r = 0; r < repeat; ++r) {
        const auto t0 = std::chrono::steady_clock::now();
        res = flow::simulate(*rt, prog, sk, params);
        secs.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    std::sort(secs.begin(), secs.end());
    const double t = secs[secs.size() / 2];
    const auto& st = res.stats;
    size_t points = 0;
    for (const auto& tr : res.trails) points += tr.points.size();
    std::printf("flow time %.3f s (median of %d; target <= 2 s for the 1,000-internode tree), device steps %.3f s\n", t,
                repeat, st.kernel_seconds);
    std::printf("particle-steps %.0f, %.3g particle-steps/s, steps %zu (%.2f simulated s)\n", st.particle_steps,
                st.particle_steps / t, st.steps, double(st.steps) / params.steps_per_second);
    std::printf(
        "tips %zu/%zu reached (%zu sharing a reached tip's cap), relinks %zu (+%zu forced), loops %zu (stalled %zu, spawned %zu (+%zu failed), "
        "restarts %zu), splits %zu (refused at the loop cap %zu), merges %zu, lost %zu\n",
        st.tips_reached, st.tips_total, st.tips_shared, st.relinks, st.forced_relinks, st.loops, st.loops_stalled, st.spawned,
        st.spawn_failed, st.restarts, st.splits, st.loop_cap_hits, st.merges, st.lost);
    std::printf(
        "particles peak %zu, total %zu, trails %zu with %zu points; max drift %.3g (as a distance %.3g, scale %.3g)"
        "; limits hit: particles %d steps %d\n",
        st.particles, st.particles_total, res.trails.size(), points, st.max_drift, st.max_drift_distance, st.scale,
        int(st.particle_limit_hit), int(st.step_limit_hit));
    std::printf("lateral crossings %zu over %.3g m of lateral trails: %.3g per m\n", st.lateral_crossings,
                st.lateral_trail_length, st.crossings_per_m);
    if (diag) {
        // Why the chain starves: per limb, the most particles a loop of its own held there,
        // against its circumference in links (2 pi r / max_link at its base) and whether its
        // tip was reached; at each fork, how the parent limb's particles were shared.
        const auto L = flow::limbs(sk);
        const auto& nodes = sk.internodes();
        const double max_link = params.max_link * st.scale;
        std::vector<char> reached(L.terminal.size(), 1);
        for (int64_t id : st.unreached_tips)
            for (size_t l = 0; l < L.terminal.size(); ++l)
                if (nodes[L.terminal[l]].id == id) reached[l] = 0;
        // limbs by circumference in max_link: < 2, 2-4, 4-8, 8+
        const char* names[] = {"< 2", "2-4", "4-8", ">= 8"};
        size_t n[4] = {}, entered[4] = {}, ok[4] = {}, peak3[4] = {};
        size_t never = 0, never_parent_entered = 0;
        for (size_t l = 0; l < L.terminal.size(); ++l) {
            const double c = 2 * M_PI * nodes[L.first[l]].base_radius / max_link;
            const int b = c < 2 ? 0 : c < 4 ? 1 : c < 8 ? 2 : 3;
            ++n[b];
            entered[b] += st.limb_peak[l] > 0;
            peak3[b] += st.limb_peak[l] >= 3;
            ok[b] += reached[l];
            if (st.limb_peak[l] == 0) {
                ++never;
                const int32_t par = nodes[L.first[l]].parent;
                if (par >= 0 && st.limb_peak[size_t(L.limb_of[size_t(par)])] > 0) ++never_parent_entered;
            }
        }
        std::printf("diag: limbs by base circumference in max_link: [class] limbs, entered by a loop of their own, by one of >= 3, tips reached\n");
        for (int b = 0; b < 4; ++b)
            std::printf("diag:   %-5s %4zu %4zu %4zu %4zu\n", names[b], n[b], entered[b], peak3[b], ok[b]);
        std::printf("diag: limbs never entered %zu (of which %zu below an entered parent limb)\n", never,
                    never_parent_entered);
        std::vector<size_t> hist(8, 0);
        for (uint32_t p : st.limb_peak) ++hist[std::min<size_t>(p, 7)];
        std::printf("diag: limbs by peak loop size 0..6, 7+:");
        for (size_t h : hist) std::printf(" %zu", h);
        std::printf("\n");
    }
    if (!st.unreached_tips.empty()) {
        std::printf("unreached tips (%zu):", st.unreached_tips.size());
        for (size_t i = 0; i < st.unreached_tips.size() && i < 40; ++i)
            std::printf(" %lld", (long long)st.unreached_tips[i]);
        std::printf("%s\n", st.unreached_tips.size() > 40 ? " ..." : "");
    }
    if (!dump.empty()) {
        std::ofstream o(dump);
        o << "particle,x,y,z,u,v,loop\n";
        for (const auto& tr : res.trails)
            for (const auto& p : tr.points)
                o << tr.particle << ',' << p.x << ',' << p.y << ',' << p.z << ',' << p.u << ',' << p.v << ',' << p.loop
                  << '\n';
    }
    return 0;
}

// species_habits: prints the habit figures (skeleton/habit.hpp) of every species preset,
// or of the named ones, for several seeds, beside the figures documented for the species
// (species/habits.hpp). The table in docs/species.md is its output.
//
//   species_habits [--species a,b] [--seeds 1,2,3,4,5] [--spec JSON] [--markdown]
//
// --spec merges a JSON object over {"species": NAME, "seed": SEED} (to try an override of
// a preset, e.g. '{"lsystem": {"defines": {"a0": 60}}}'); --markdown prints the docs table.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/problem.hpp"
#include "skeleton/habit.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"
#include "species/habits.hpp"
#include "species/species.hpp"

using namespace cambium;

namespace {

std::vector<std::string> split(const std::string& s) {
    std::vector<std::string> out;
    size_t a = 0;
    while (a <= s.size()) {
        const size_t b = s.find(',', a);
        const std::string part = s.substr(a, b == std::string::npos ? std::string::npos : b - a);
        if (!part.empty()) out.push_back(part);
        if (b == std::string::npos) break;
        a = b + 1;
    }
    return out;
}

}  // namespace

int main(int argc, char** argv) {
    std::vector<std::string> names;
    std::vector<int> seeds{1, 2, 3, 4, 5};
    nlohmann::json extra = nlohmann::json::object();
    bool markdown = false;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--species" && i + 1 < argc) names = split(argv[++i]);
        else if (a == "--seeds" && i + 1 < argc) {
            seeds.clear();
            for (const std::string& s : split(argv[++i])) seeds.push_back(std::atoi(s.c_str()));
        } else if (a == "--spec" && i + 1 < argc) extra = nlohmann::json::parse(argv[++i]);
        else if (a == "--markdown") markdown = true;
        else {
            std::fprintf(stderr, "usage: %s [--species a,b] [--seeds 1,2,3] [--spec JSON] [--markdown]\n", argv[0]);
            return 2;
        }
    }
    if (names.empty())
        for (const species::Species& s : species::all()) names.push_back(s.name);
    if (seeds.empty()) {
        std::fprintf(stderr, "--seeds needs at least one seed\n");
        return 2;
    }
    std::string seed_list;
    for (int x : seeds) seed_list += (seed_list.empty() ? "" : ",") + std::to_string(x);
    if (markdown)
        std::printf("| species | figure | documented | tolerance | measured (mean over seeds %s) | min .. max |\n"
                    "|---|---|---|---|---|---|\n",
                    seed_list.c_str());
    for (const std::string& name : names) {
        std::vector<habit::Habit> hs;
        for (int seed : seeds) {
            nlohmann::json doc = {{"species", name}, {"seed", seed}};
            doc.merge_patch(extra);
            spec::TreeSpec tree;
            try {
                tree = spec::parse(doc);
            } catch (const Problem& p) {
                std::fprintf(stderr, "%s seed %d: %s at %s\n", name.c_str(), seed, p.detail.c_str(), p.pointer.c_str());
                return 1;
            }
            const Skeleton sk = Skeleton::from_spec(tree);
            hs.push_back(habit::measure(sk));
            if (!markdown) {
                const habit::Habit& h = hs.back();
                std::printf(
                    "%-17s seed %2d  n %4zu  H %5.2f  W %5.2f  W/H %.2f  base %.2f  centroid %.2f  angle %5.1f  "
                    "internode %.3f  taper %.2f  d0 %.1f cm  twig %.1f mm  laterals %3zu  whorl %.2f (%.2f in)  spacing %.3f  "
                    "droop %5.1f  tip %5.1f\n",
                    name.c_str(), seed, sk.size(), h.height, h.crown_width, h.width_to_height, h.crown_base,
                    h.crown_centroid, h.branch_angle, h.internode_length, h.trunk_taper, h.base_diameter * 100, h.twig_diameter * 1000,
                    h.laterals, h.whorl_size, h.in_whorls, h.whorl_spacing, h.lateral_droop, h.lateral_tip_elevation);
            }
        }
        const species::DocumentedHabit* doc = species::documented_habit(name);
        if (!doc) continue;
        for (const species::HabitFigure& f : doc->figures) {
            double sum = 0, lo = 1e300, hi = -1e300;
            for (const habit::Habit& h : hs) {
                const double v = habit::figure(h, f.figure);
                sum += v, lo = std::min(lo, v), hi = std::max(hi, v);
            }
            const double mean = sum / double(hs.size());
            const bool ok = std::fabs(mean - f.value) <= f.tolerance;
            if (markdown)
                std::printf("| %s | %s | %.3g%s | ±%.3g | %.3g%s | %.3g .. %.3g |\n", name.c_str(),
                            species::figure_name(f.figure), f.value, f.typical ? " (typical)" : "", f.tolerance, mean,
                            ok ? "" : " **out**", lo, hi);
            else
                std::printf("  %-22s documented %7.3f ±%-6.3g measured %7.3f (%.3f .. %.3f) %s\n",
                            species::figure_name(f.figure), f.value, f.tolerance, mean, lo, hi, ok ? "ok" : "OUT");
        }
    }
}

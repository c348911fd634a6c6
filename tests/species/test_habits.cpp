// Species against their habit (issue 27 part 6): every preset's skeletons, for several
// seeds (printed), measured (skeleton/habit.hpp) against the habit documented for the
// species (species/habits.hpp, docs/species.md): the mean over the seeds within the stated
// tolerance of the documented value, and every seed within 1.5 times it.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <set>
#include <string>

#include "skeleton/habit.hpp"
#include "skeleton/skeleton.hpp"
#include "spec/spec.hpp"
#include "species/habits.hpp"
#include "species/species.hpp"

using namespace cambium;

namespace {

constexpr int kSeeds[] = {1, 2, 3, 4, 5};

habit::Habit measure(const std::string& name, int seed) {
    return habit::measure(Skeleton::from_spec(spec::parse(nlohmann::json{{"species", name}, {"seed", seed}})));
}

}  // namespace

// Every preset has a documented habit with the five figures of every species, and the
// conifers their whorls and droop.
TEST(Habits, EveryPresetIsDocumented) {
    EXPECT_EQ(species::documented_habits().size(), species::all().size());
    for (const species::Species& s : species::all()) {
        SCOPED_TRACE(s.name);
        const species::DocumentedHabit* d = species::documented_habit(s.name);
        ASSERT_NE(d, nullptr);
        std::set<species::Figure> have;
        for (const species::HabitFigure& f : d->figures) {
            EXPECT_TRUE(have.insert(f.figure).second) << species::figure_name(f.figure) << " twice";
            EXPECT_GT(f.tolerance, 0);
            EXPECT_NE(std::string(f.source), "");
        }
        for (species::Figure f : {species::Figure::width_to_height, species::Figure::branch_angle,
                                  species::Figure::internode_length, species::Figure::twig_diameter})
            EXPECT_TRUE(have.count(f)) << species::figure_name(f);
        if (s.division == species::Division::gymnosperm) {
            EXPECT_TRUE(have.count(species::Figure::whorl_size));
            EXPECT_TRUE(have.count(species::Figure::lateral_droop));
        }
    }
}

TEST(Habits, EveryPresetMatchesItsHabit) {
    for (const species::DocumentedHabit& d : species::documented_habits()) {
        const std::string name(d.species);
        SCOPED_TRACE(name);
        std::vector<habit::Habit> hs;
        for (int seed : kSeeds) {
            hs.push_back(measure(name, seed));
            const habit::Habit& h = hs.back();
            std::printf("%-17s seed %d: W/H %.2f centroid %.2f angle %.1f internode %.3f taper %.2f twig %.1f mm "
                        "whorl %.2f droop %.1f\n",
                        name.c_str(), seed, h.width_to_height, h.crown_centroid, h.branch_angle, h.internode_length,
                        h.trunk_taper, h.twig_diameter * 1000, h.whorl_size, h.lateral_droop);
        }
        for (const species::HabitFigure& f : d.figures) {
            double sum = 0;
            for (size_t k = 0; k < hs.size(); ++k) {
                const double v = habit::figure(hs[k], f.figure);
                sum += v;
                EXPECT_NEAR(v, f.value, 1.5 * f.tolerance)
                    << species::figure_name(f.figure) << ", seed " << kSeeds[k];
            }
            EXPECT_NEAR(sum / double(hs.size()), f.value, f.tolerance)
                << species::figure_name(f.figure) << ", the mean over seeds 1-5";
        }
    }
}

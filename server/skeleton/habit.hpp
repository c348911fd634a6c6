// Habit: the figures a forester or a botanist reads off a tree, measured on a skeleton, so
// that a species preset can be checked against its species' documented habit
// (species/habits.hpp has those figures with their sources; docs/species.md the table).
//
// Definitions (z is up; "points" are the internodes' starts, middles and ends)
// -----------
// trunk        the path from the root through the thickest child at every internode (the
//              largest base radius; on a tie the continuation, then the lowest index): the
//              leader of an excurrent tree, the main limb of a decurrent one.
// laterals     the first-order laterals: every child of a trunk internode that is not the
//              next trunk internode.
// height       highest point minus lowest point.
// crown_width  the mean of the two horizontal extents (x and y) of the points: the average
//              of two perpendicular crown diameters, as foresters measure a crown.
// crown_base   the lowest lateral's base above the lowest point, over the height (1 - the
//              live crown ratio).
// crown_centroid  the height of the centroid of the crown's side silhouette above the
//              crown base, over the crown's length: the crown is cut into 10 slices between
//              its base and the top, each slice as wide as its points' mean x and y extent;
//              1/3 for a cone, 1/2 for an oval or a column, 2/3 and up for an umbrella.
// branch_angle the mean angle, in degrees, between a lateral's first internode and the trunk
//              internode it leaves (the insertion angle; 90 is horizontal on a vertical trunk).
// internode_length  the median length of the trunk internodes (in the monopodial presets
//              one internode of the leader is one year's shoot, from whorl to whorl).
// trunk_taper  the trunk's diameter at half the height over its diameter at a tenth of it
//              (Hohenadl's form quotient: 0.56 for a cone, 0.75 for a paraboloid).
// base_diameter the root internode's base diameter.
// twig_diameter the median diameter (2 x tip radius) of the internodes without children.
// whorls       trunk internodes with two or more laterals at their end (a whorl leaves one
//              node): whorl_size is the mean count of laterals per trunk node that has any,
//              in_whorls the fraction of the laterals that leave a node of two or more,
//              whorl_spacing the median trunk length between consecutive whorls (0 if fewer
//              than two).
// lateral_droop the mean, over laterals whose own main axis (thickest child each step) has
//              three or more internodes, of the elevation of their first internode minus
//              that of their last one, in degrees: > 0 when the laterals bend down towards
//              their tips (drooping), < 0 when they turn up.
// lateral_tip_elevation the mean elevation (degrees above horizontal) of those laterals'
//              last internodes.
//
// Contract: measure() is pure and deterministic; it takes any Skeleton (from_spec accepted
// it), and a skeleton without laterals gets 0 for the lateral figures and crown_base 1.
#pragma once
#include <cstddef>

#include "skeleton/skeleton.hpp"
#include "species/habits.hpp"

namespace cambium::habit {

struct Habit {
    double height = 0, crown_width = 0, width_to_height = 0;
    double crown_base = 0, crown_centroid = 0;
    double branch_angle = 0;
    double internode_length = 0;
    double trunk_taper = 0, base_diameter = 0;
    double twig_diameter = 0;
    std::size_t trunk_internodes = 0, laterals = 0;
    double whorl_size = 0, in_whorls = 0, whorl_spacing = 0;
    double lateral_droop = 0, lateral_tip_elevation = 0;
};

Habit measure(const Skeleton& skeleton);

// The member of `h` that `f` names (twig_diameter and internode_length in metres).
double figure(const Habit& h, species::Figure f);

}  // namespace cambium::habit

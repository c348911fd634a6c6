#include "spec/foliage.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <vector>

#include "core/problem.hpp"
#include "core/utf8.hpp"
#include "spec/spec.hpp"

namespace cambium::spec {

using nlohmann::json;
using species::Foliage;
using species::LeafHabit;
using species::LeafOutline;
using species::Phyllotaxis;
using species::Rgb;

namespace {

// The fields accepted_fields() lists for `pattern` (the schema test checks that list).
const std::vector<std::string>& fields_of_object(const char* pattern) {
    for (const auto& of : accepted_fields())
        if (of.pointer == pattern) return of.fields;
    throw std::logic_error(std::string("foliage: no accepted fields for ") + pattern);
}

// ---- request parsing -------------------------------------------------------------------

std::string num(double v) {
    for (int prec = 1; prec <= 17; ++prec) {
        char b[64];
        std::snprintf(b, sizeof b, "%.*g", prec, v);
        if (std::strtod(b, nullptr) == v) return b;
    }
    char b[64];
    std::snprintf(b, sizeof b, "%.17g", v);
    return b;
}

std::string kind_of(const json& v) {
    if (v.is_number_integer() || v.is_number_unsigned()) return "integer";
    if (v.is_number_float()) return "number";
    return v.type_name();
}

[[noreturn]] void invalid(const std::string& pointer, const std::string& detail) {
    throw Problem(422, "invalid-spec", "Invalid tree spec", sanitize_utf8(detail), sanitize_utf8(pointer));
}

std::string at(const std::string& pointer, std::string_view key) {
    return pointer + "/" + escape_pointer_token(key);
}

void check_fields(const json& v, const std::string& pointer, const char* what,
                  const std::vector<std::string>& fields) {
    if (!v.is_object()) invalid(pointer, std::string(what) + " must be an object, got " + kind_of(v));
    for (const auto& item : v.items())
        if (std::find(fields.begin(), fields.end(), item.key()) == fields.end()) {
            std::string list;
            for (const auto& f : fields) list += (list.empty() ? "" : ", ") + f;
            std::string key = item.key().substr(0, 80);
            invalid(at(pointer, item.key()),
                    "unknown field \"" + key + "\" in " + what + "; accepted fields: " + list);
        }
}

double number_in(const json& v, const std::string& pointer, double lo, double hi, bool lo_open) {
    if (!v.is_number()) invalid(pointer, "must be a number, got " + kind_of(v));
    const double d = v.get<double>();
    if (!std::isfinite(d)) invalid(pointer, "must be a finite number, got " + num(d));
    if ((lo_open ? !(d > lo) : !(d >= lo)) || d > hi)
        invalid(pointer, "must be in " + std::string(lo_open ? "(" : "[") + num(lo) + ", " + num(hi) + "], got " + num(d));
    return d;
}

bool boolean(const json& v, const std::string& pointer) {
    if (!v.is_boolean()) invalid(pointer, "must be a boolean, got " + kind_of(v));
    return v.get<bool>();
}

uint64_t seed_of(const json& v, const std::string& pointer) {
    const char* range = "[0, 2^63 - 1]";
    if (v.is_number_unsigned()) {
        const uint64_t u = v.get<uint64_t>();
        if (u > uint64_t(std::numeric_limits<int64_t>::max()))
            invalid(pointer, "integer " + std::to_string(u) + " is out of range " + range);
        return u;
    }
    if (v.is_number_integer()) {
        const int64_t i = v.get<int64_t>();
        if (i < 0) invalid(pointer, "integer " + std::to_string(i) + " is out of range " + range);
        return uint64_t(i);
    }
    if (v.is_number_float()) {  // integral floats count as integers, as in spec.cpp
        const double d = v.get<double>();
        if (!std::isfinite(d) || std::floor(d) != d) invalid(pointer, "must be an integer, got " + num(d));
        if (d < 0 || !(d <= 9007199254740992.0))
            invalid(pointer, "integer " + num(d) + " is out of range " + range +
                                 " or not exact (a number written with a fraction or exponent must be within 2^53)");
        return uint64_t(d);
    }
    invalid(pointer, "must be an integer, got " + kind_of(v));
}

LeafOverride parse_leaf(const json& v, const std::string& pointer) {
    check_fields(v, pointer, "leaf", fields_of_object("/foliage/leaf"));
    LeafOverride o;
    if (const auto it = v.find("shape"); it != v.end()) {
        const std::string p = at(pointer, "shape");
        if (!it->is_string()) invalid(p, "must be a string, got " + kind_of(*it));
        const auto s = species::outline_from_name(it->get_ref<const std::string&>());
        if (!s)
            invalid(p, "unknown leaf shape \"" + it->get_ref<const std::string&>().substr(0, 80) +
                           "\"; known shapes: " + species::outline_names());
        o.shape = *s;
    }
    if (const auto it = v.find("length"); it != v.end()) o.length = number_in(*it, at(pointer, "length"), 0, 2, true);
    if (const auto it = v.find("width"); it != v.end()) o.width = number_in(*it, at(pointer, "width"), 0, 2, true);
    if (const auto it = v.find("petiole"); it != v.end()) o.petiole = number_in(*it, at(pointer, "petiole"), 0, 1, false);
    if (const auto it = v.find("color"); it != v.end()) {
        const std::string p = at(pointer, "color");
        if (!it->is_array() || it->size() != 3) invalid(p, "must be an array of 3 integers in [0, 255] (sRGB)");
        Rgb c{};
        for (size_t k = 0; k < 3; ++k) {
            const json& x = (*it)[k];
            const std::string pk = p + "/" + std::to_string(k);
            if (!x.is_number()) invalid(pk, "must be an integer in [0, 255], got " + kind_of(x));
            const double d = x.get<double>();
            if (!std::isfinite(d) || std::floor(d) != d) invalid(pk, "must be an integer in [0, 255], got " + num(d));
            if (d < 0 || d > 255) invalid(pk, "integer " + num(d) + " is out of range [0, 255]");
            c[k] = uint8_t(d);
        }
        o.color = c;
    }
    return o;
}

}  // namespace

const char* season_name(Season s) {
    switch (s) {
        case Season::spring: return "spring";
        case Season::summer: return "summer";
        case Season::autumn: return "autumn";
        case Season::winter: return "winter";
    }
    return "summer";
}

const Foliage& generic_foliage() {
    static const Foliage g = [] {
        Foliage f;
        f.species = "";
        f.habit = LeafHabit::deciduous;
        f.leaf = {LeafOutline::ovate, 0.06, 0.04, 0.015, {}, 0};
        f.arrangement.kind = Phyllotaxis::alternate;
        f.arrangement.divergence = 137.5;
        f.arrangement.per_node = 1;
        f.arrangement.leaves_per_metre = 30;
        f.arrangement.shoots = 4;
        f.arrangement.insertion = 50;
        f.arrangement.planar = 0.3;
        f.arrangement.droop = 0.3;
        f.bearing = {3, 0, 0};
        f.colors.spring = {{150, 192, 86}};
        f.colors.summer = {{70, 114, 50}, {82, 124, 56}};
        f.colors.autumn = {{226, 180, 50}, {214, 120, 40}};
        f.colors.winter = {};
        return f;
    }();
    return g;
}

FoliageParams default_foliage(const Foliage& species_default) {
    FoliageParams p;
    p.enabled = !species_default.species.empty();
    return p;
}

FoliageParams parse_foliage(const json& obj, const std::string& pointer, const Foliage& species_default) {
    check_fields(obj, pointer, "foliage", fields_of_object("/foliage"));
    FoliageParams p = default_foliage(species_default);
    if (const auto it = obj.find("leaf"); it != obj.end()) {
        p.leaf = parse_leaf(*it, at(pointer, "leaf"));
        p.enabled = true;
    }
    if (const auto it = obj.find("enabled"); it != obj.end()) p.enabled = boolean(*it, at(pointer, "enabled"));
    if (const auto it = obj.find("season"); it != obj.end()) {
        const std::string ps = at(pointer, "season");
        if (!it->is_string()) invalid(ps, "must be a string, got " + kind_of(*it));
        const std::string& s = it->get_ref<const std::string&>();
        bool found = false;
        for (Season x : {Season::spring, Season::summer, Season::autumn, Season::winter})
            if (s == season_name(x)) p.season = x, found = true;
        if (!found)
            invalid(ps, "unknown season \"" + s.substr(0, 80) + "\"; expected \"spring\", \"summer\", \"autumn\" or \"winter\"");
    }
    if (const auto it = obj.find("density"); it != obj.end()) p.density = number_in(*it, at(pointer, "density"), 0, 2, false);
    if (const auto it = obj.find("size"); it != obj.end()) p.size = number_in(*it, at(pointer, "size"), 0.1, 5, false);
    if (const auto it = obj.find("seed"); it != obj.end()) p.seed = seed_of(*it, at(pointer, "seed"));
    return p;
}

json foliage_json(const FoliageParams& p) {
    json j = {{"enabled", p.enabled}, {"season", season_name(p.season)}, {"density", p.density},
              {"size", p.size}, {"seed", p.seed}};
    if (p.leaf) {
        json l = json::object();
        if (p.leaf->shape) l["shape"] = species::outline_name(*p.leaf->shape);
        if (p.leaf->length) l["length"] = *p.leaf->length;
        if (p.leaf->width) l["width"] = *p.leaf->width;
        if (p.leaf->petiole) l["petiole"] = *p.leaf->petiole;
        if (p.leaf->color) l["color"] = {(*p.leaf->color)[0], (*p.leaf->color)[1], (*p.leaf->color)[2]};
        j["leaf"] = l;
    }
    return j;
}

}  // namespace cambium::spec

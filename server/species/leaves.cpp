// Leaves of a species preset: names of the kinds and the checked reader of a preset's
// "foliage" object. See leaves.hpp for the contract.
#include "species/leaves.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace cambium::species {

namespace {

using nlohmann::json;

constexpr const char* kOutlines[] = {"ovate", "orbicular", "deltoid", "palmate", "lobed", "cordate", "scale", "needle"};
constexpr const char* kPhyllotaxis[] = {"alternate", "opposite", "whorled", "fascicle"};

[[noreturn]] void fail(const std::string& where, const std::string& what) {
    throw std::logic_error("proto/species.json: " + where + ": foliage: " + what);
}

void check_keys(const json& v, const std::string& where, const std::string& path,
                std::initializer_list<const char*> keys) {
    if (!v.is_object()) fail(where, path + " must be an object");
    for (const auto& item : v.items())
        if (std::find_if(keys.begin(), keys.end(), [&](const char* k) { return item.key() == k; }) == keys.end())
            fail(where, "unknown field " + path + "/" + item.key());
}

double number(const json& obj, const char* key, const std::string& where, const std::string& path, double lo,
              double hi, bool lo_open, std::optional<double> fallback = std::nullopt) {
    const auto it = obj.find(key);
    if (it == obj.end()) {
        if (fallback) return *fallback;
        fail(where, "missing " + path + "/" + key);
    }
    if (!it->is_number() || !std::isfinite(it->get<double>())) fail(where, path + "/" + key + " must be a number");
    const double d = it->get<double>();
    if ((lo_open ? !(d > lo) : !(d >= lo)) || d > hi)
        fail(where, path + "/" + key + " = " + std::to_string(d) + " is out of range " + (lo_open ? "(" : "[") +
                        std::to_string(lo) + ", " + std::to_string(hi) + "]");
    return d;
}

int integer(const json& obj, const char* key, const std::string& where, const std::string& path, int lo, int hi,
            std::optional<int> fallback = std::nullopt) {
    const auto it = obj.find(key);
    if (it == obj.end()) {
        if (fallback) return *fallback;
        fail(where, "missing " + path + "/" + key);
    }
    if (!it->is_number_integer()) fail(where, path + "/" + key + " must be an integer");
    const int64_t v = it->get<int64_t>();
    if (v < lo || v > hi)
        fail(where, path + "/" + key + " = " + std::to_string(v) + " is out of range [" + std::to_string(lo) + ", " +
                        std::to_string(hi) + "]");
    return int(v);
}

const std::string& text(const json& obj, const char* key, const std::string& where, const std::string& path) {
    const auto it = obj.find(key);
    if (it == obj.end() || !it->is_string()) fail(where, path + "/" + key + " must be a string");
    return it->get_ref<const std::string&>();
}

std::vector<Rgb> palette(const json& colors, const char* season, const std::string& where) {
    const auto it = colors.find(season);
    if (it == colors.end() || !it->is_array()) fail(where, std::string("colors/") + season + " must be an array");
    std::vector<Rgb> out;
    for (const json& c : *it) {
        if (!c.is_array() || c.size() != 3) fail(where, std::string("colors/") + season + ": each colour is [r, g, b]");
        Rgb rgb{};
        for (size_t k = 0; k < 3; ++k) {
            if (!c[k].is_number_integer() || c[k].get<int64_t>() < 0 || c[k].get<int64_t>() > 255)
                fail(where, std::string("colors/") + season + ": components are integers in [0, 255]");
            rgb[k] = uint8_t(c[k].get<int64_t>());
        }
        out.push_back(rgb);
    }
    if (out.size() > 8) fail(where, std::string("colors/") + season + ": at most 8 colours");
    return out;
}

}  // namespace

const char* outline_name(LeafOutline o) { return kOutlines[int(o)]; }

std::optional<LeafOutline> outline_from_name(std::string_view name) {
    for (size_t i = 0; i < std::size(kOutlines); ++i)
        if (name == kOutlines[i]) return LeafOutline(i);
    return std::nullopt;
}

std::string outline_names() {
    std::string s;
    for (const char* n : kOutlines) s += (s.empty() ? "" : ", ") + std::string(n);
    return s;
}

bool is_narrow(LeafOutline o) { return o == LeafOutline::needle || o == LeafOutline::scale; }

const char* phyllotaxis_name(Phyllotaxis p) { return kPhyllotaxis[int(p)]; }

std::optional<Phyllotaxis> phyllotaxis_from_name(std::string_view name) {
    for (size_t i = 0; i < std::size(kPhyllotaxis); ++i)
        if (name == kPhyllotaxis[i]) return Phyllotaxis(i);
    return std::nullopt;
}

Foliage parse_foliage(const json& obj, const std::string& where) {
    check_keys(obj, where, "foliage", {"habit", "leaf", "arrangement", "bearing", "colors", "notes"});
    Foliage f;
    f.species = where;
    const std::string& habit = text(obj, "habit", where, "");
    if (habit == "deciduous") f.habit = LeafHabit::deciduous;
    else if (habit == "evergreen") f.habit = LeafHabit::evergreen;
    else fail(where, "habit must be deciduous or evergreen, got " + habit);
    if (obj.contains("notes") && !obj["notes"].is_string()) fail(where, "notes must be a string");

    const auto leaf = obj.find("leaf");
    if (leaf == obj.end()) fail(where, "missing leaf");
    check_keys(*leaf, where, "leaf", {"shape", "length", "width", "petiole", "lobes", "lobe_depth"});
    const std::string& shape = text(*leaf, "shape", where, "leaf");
    const auto o = outline_from_name(shape);
    if (!o) fail(where, "leaf/shape " + shape + " is not one of " + outline_names());
    f.leaf.shape = *o;
    f.leaf.length = number(*leaf, "length", where, "leaf", 0, 1, true);
    f.leaf.width = number(*leaf, "width", where, "leaf", 0, 1, true);
    f.leaf.petiole = number(*leaf, "petiole", where, "leaf", 0, 0.5, false);
    f.leaf.lobe_depth = number(*leaf, "lobe_depth", where, "leaf", 0, 0.9, false, 0.0);
    if (const auto lobes = leaf->find("lobes"); lobes != leaf->end()) {
        if (!lobes->is_array() || lobes->empty() || lobes->size() > 4)
            fail(where, "leaf/lobes must be an array of 1 to 4 lobe counts (one per mesh variant)");
        for (const json& n : *lobes) {
            if (!n.is_number_integer() || n.get<int64_t>() < 0 || n.get<int64_t>() > 11 ||
                (n.get<int64_t>() != 0 && n.get<int64_t>() % 2 == 0))
                fail(where, "leaf/lobes: each count is 0 or an odd integer up to 11");
            f.leaf.lobes.push_back(int(n.get<int64_t>()));
        }
    }
    if (is_narrow(f.leaf.shape) && (!f.leaf.lobes.empty() || f.leaf.lobe_depth > 0))
        fail(where, "a needle or scale spray has no lobes");

    const auto arr = obj.find("arrangement");
    if (arr == obj.end()) fail(where, "missing arrangement");
    check_keys(*arr, where, "arrangement",
               {"kind", "divergence", "per_node", "leaves_per_metre", "shoots", "insertion", "planar", "droop"});
    const std::string& kind = text(*arr, "kind", where, "arrangement");
    const auto k = phyllotaxis_from_name(kind);
    if (!k) fail(where, "arrangement/kind must be alternate, opposite, whorled or fascicle, got " + kind);
    Arrangement& a = f.arrangement;
    a.kind = *k;
    a.divergence = number(*arr, "divergence", where, "arrangement", 0, 360, false);
    switch (a.kind) {
        case Phyllotaxis::alternate: a.per_node = integer(*arr, "per_node", where, "arrangement", 1, 1, 1); break;
        case Phyllotaxis::opposite: a.per_node = integer(*arr, "per_node", where, "arrangement", 2, 2, 2); break;
        case Phyllotaxis::whorled: a.per_node = integer(*arr, "per_node", where, "arrangement", 3, 8); break;
        case Phyllotaxis::fascicle: a.per_node = integer(*arr, "per_node", where, "arrangement", 2, 5); break;
    }
    a.leaves_per_metre = number(*arr, "leaves_per_metre", where, "arrangement", 0, 5000, true);
    a.shoots = number(*arr, "shoots", where, "arrangement", 1, 100, false, 1.0);
    a.insertion = number(*arr, "insertion", where, "arrangement", 0, 90, true);
    a.planar = number(*arr, "planar", where, "arrangement", 0, 1, false, 0.0);
    a.droop = number(*arr, "droop", where, "arrangement", 0, 0.6, false, 0.0);

    const auto bear = obj.find("bearing");
    if (bear == obj.end()) fail(where, "missing bearing");
    check_keys(*bear, where, "bearing", {"tip_internodes", "max_radius", "tip_cluster"});
    f.bearing.tip_internodes = integer(*bear, "tip_internodes", where, "bearing", 1, 64);
    f.bearing.max_radius = number(*bear, "max_radius", where, "bearing", 0, 1, false, 0.0);
    f.bearing.tip_cluster = number(*bear, "tip_cluster", where, "bearing", 0, 0.9, false, 0.0);

    const auto colors = obj.find("colors");
    if (colors == obj.end()) fail(where, "missing colors");
    check_keys(*colors, where, "colors", {"spring", "summer", "autumn", "winter"});
    f.colors.spring = palette(*colors, "spring", where);
    f.colors.summer = palette(*colors, "summer", where);
    f.colors.autumn = palette(*colors, "autumn", where);
    f.colors.winter = palette(*colors, "winter", where);
    if (f.colors.spring.empty() || f.colors.summer.empty() || f.colors.autumn.empty())
        fail(where, "colors: spring, summer and autumn each need at least one colour");
    if (f.habit == LeafHabit::deciduous && !f.colors.winter.empty())
        fail(where, "colors/winter must be [] for a deciduous species (bare in winter)");
    if (f.habit == LeafHabit::evergreen && f.colors.winter.empty())
        fail(where, "colors/winter needs a colour for an evergreen species");
    return f;
}

}  // namespace cambium::species

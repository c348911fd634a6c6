// Spec v1 parser and validator. See spec.hpp for the contract and docs/spec.md for the
// rules in the order they are checked.
#include "spec/spec.hpp"

#include "lsystem/lsystem.hpp"
#include "lsystem/turtle.hpp"
#include "species/species.hpp"
#include "core/utf8.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <unordered_map>
#include <unordered_set>
#include <utility>

namespace cambium::spec {

namespace {

using nlohmann::json;

constexpr size_t kMaxDetailBytes = 600;

// Details and pointers always serialize as JSON (in-process callers may hand us keys
// that were never validated): invalid UTF-8 becomes U+FFFD (core/utf8.hpp).
std::string sanitize_utf8(std::string_view s) { return cambium::sanitize_utf8(s); }

std::string clip(std::string_view s, size_t max = 80) {
    if (s.size() <= max) return std::string(s);
    return std::string(s.substr(0, max)) + "...";
}

std::string quote_str(std::string_view s) { return "\"" + clip(s) + "\""; }

std::string num(double v) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.17g", v);
    // Prefer the shortest spelling that round-trips, for readable details.
    for (int prec = 1; prec <= 17; ++prec) {
        char b2[64];
        std::snprintf(b2, sizeof b2, "%.*g", prec, v);
        if (std::strtod(b2, nullptr) == v) return b2;
    }
    return buf;
}

Problem make_problem(int status, const char* type, const char* title, std::string detail, std::string pointer) {
    if (detail.size() > kMaxDetailBytes) detail = detail.substr(0, kMaxDetailBytes) + "...";
    return Problem(status, type, title, sanitize_utf8(detail), sanitize_utf8(pointer));
}

[[noreturn]] void invalid(const std::string& pointer, std::string detail) {
    throw make_problem(422, "invalid-spec", "Invalid tree spec", std::move(detail), pointer);
}

[[noreturn]] void too_large(const std::string& pointer, std::string detail) {
    throw make_problem(422, "limit-exceeded", "Limit exceeded", std::move(detail), pointer);
}

// A JSON pointer built lazily: segments live on the caller's stack and the string is made
// only when a value is rejected (the hot path over 200k internodes allocates nothing).
class Ptr {
public:
    Ptr() = default;  // the whole document, ""
    Ptr(const Ptr& up, std::string_view key) : up_(&up), key_(key) {}
    Ptr(const Ptr& up, size_t index) : up_(&up), index_(index), is_index_(true) {}
    std::string str() const {
        std::vector<const Ptr*> chain;
        for (const Ptr* p = this; p->up_; p = p->up_) chain.push_back(p);
        std::string s;
        for (auto it = chain.rbegin(); it != chain.rend(); ++it)
            s += "/" + ((*it)->is_index_ ? std::to_string((*it)->index_) : escape_pointer_token((*it)->key_));
        return s;
    }

private:
    const Ptr* up_ = nullptr;
    std::string_view key_;
    size_t index_ = 0;
    bool is_index_ = false;
};

[[noreturn]] void invalid(const Ptr& pointer, std::string detail) { invalid(pointer.str(), std::move(detail)); }
[[noreturn]] void too_large(const Ptr& pointer, std::string detail) { too_large(pointer.str(), std::move(detail)); }

std::string kind_of(const json& v) {
    if (v.is_number_integer() || v.is_number_unsigned()) return "integer";
    if (v.is_number_float()) return "number";
    return v.type_name();
}

std::string join(const std::vector<std::string>& v) {
    std::string s;
    for (const auto& x : v) {
        if (!s.empty()) s += ", ";
        s += x;
    }
    return s;
}

const std::vector<std::string>& fields_of(const char* pattern) {
    for (const auto& of : accepted_fields())
        if (of.pointer == pattern) return of.fields;
    throw std::logic_error("spec: no field list for " + std::string(pattern));
}

// Checks that v is an object whose keys are all in `fields`.
void check_object(const json& v, const Ptr& ptr, const std::vector<std::string>& fields,
                  const char* what) {
    if (!v.is_object()) invalid(ptr, std::string(what) + " must be an object, got " + kind_of(v));
    for (const auto& item : v.items()) {
        const std::string& key = item.key();
        if (std::find(fields.begin(), fields.end(), key) == fields.end())
            invalid(Ptr(ptr, key),
                    "unknown field " + quote_str(key) + " in " + what + "; accepted fields: " + join(fields));
    }
}

const json* find(const json& obj, const char* key) {
    auto it = obj.find(key);
    return it == obj.end() ? nullptr : &*it;
}

const json& require(const json& obj, const Ptr& ptr, const char* key, const char* what) {
    const json* v = find(obj, key);
    if (!v) invalid(Ptr(ptr, key), std::string("missing required field \"") + key + "\" in " + what);
    return *v;
}

double get_number(const json& v, const Ptr& ptr) {
    if (!v.is_number()) invalid(ptr, "must be a number, got " + kind_of(v));
    double d = v.get<double>();
    if (!std::isfinite(d)) invalid(ptr, "must be a finite number, got " + num(d));
    return d;
}

// An integer in [lo, hi]; integral floats (1.0, 1e0) count as integers, as in JSON Schema.
int64_t get_integer(const json& v, const Ptr& ptr, int64_t lo, int64_t hi, const char* range) {
    int64_t r = 0;
    if (v.is_number_unsigned()) {  // before is_number_integer(), which is also true here
        uint64_t u = v.get<uint64_t>();
        if (u > uint64_t(std::numeric_limits<int64_t>::max()))
            invalid(ptr, "integer " + std::to_string(u) + " is out of range " + range);
        r = int64_t(u);
    } else if (v.is_number_integer()) {
        r = v.get<int64_t>();
    } else if (v.is_number_float()) {
        double d = v.get<double>();
        if (!std::isfinite(d)) invalid(ptr, "must be a finite integer, got " + num(d));
        if (std::floor(d) != d) invalid(ptr, "must be an integer, got " + num(d));
        // Integral floats only where they are exact: a literal such as -9223372036854775809
        // (which a double rounds to -2^63) must not alias an in-range integer.
        if (!(std::fabs(d) <= 9007199254740992.0))
            invalid(ptr, "integer " + num(d) + " is out of range " + range +
                             " or not exact (a number written with a fraction or exponent must be within 2^53)");
        r = int64_t(d);
    } else {
        invalid(ptr, "must be an integer, got " + kind_of(v));
    }
    if (r < lo || r > hi) invalid(ptr, "integer " + std::to_string(r) + " is out of range " + range);
    return r;
}

const std::string& get_string(const json& v, const Ptr& ptr) {
    if (!v.is_string()) invalid(ptr, "must be a string, got " + kind_of(v));
    return v.get_ref<const std::string&>();
}

void check_coordinate(double x, const Ptr& ptr, const Limits& limits) {
    if (std::fabs(x) > limits.max_coordinate)
        too_large(ptr, "coordinate " + num(x) + " exceeds the limit |x| <= " + num(limits.max_coordinate));
}

Vec3 get_point(const json& v, const Ptr& ptr, const Limits& limits) {
    if (!v.is_array()) invalid(ptr, "must be an array of 3 numbers [x, y, z], got " + kind_of(v));
    if (v.size() != 3)
        invalid(ptr, "must be an array of 3 numbers [x, y, z], got " + std::to_string(v.size()) + " elements");
    Vec3 p{};
    for (size_t k = 0; k < 3; ++k) {
        const Ptr pk(ptr, k);
        p[k] = get_number(v[k], pk);
        check_coordinate(p[k], pk, limits);
    }
    return p;
}

Model parse_model(const json& v) {
    const Ptr doc_root;
    const Ptr ptr(doc_root, "model");
    check_object(v, ptr, fields_of("/model"), "model");
    Model m;
    if (const json* t = find(v, "type")) {
        const std::string& s = get_string(*t, Ptr(ptr, "type"));
        if (s == "blobtree") m.type = ModelType::blobtree;
        else if (s == "cone-blend") m.type = ModelType::cone_blend;
        else invalid(Ptr(ptr, "type"), "unknown model type " + quote_str(s) + "; expected \"blobtree\" or \"cone-blend\"");
    }
    // Parameters belong to one model type; on the other they would be silently ignored.
    static const std::vector<const char*> blobtree_only = {"bulge_reduction", "bulge_factor", "joint_union",
                                                           "junction", "ridge_offsets", "pcm_width", "pcm_bulge", "collar_bulge", "bend",
                                                           "tips", "bud_length", "bud_width"};
    static const std::vector<const char*> cone_blend_only = {"radius_blend", "swelling", "swelling_extent",
                                                             "division", "reaction_wood"};
    const bool cone = m.type == ModelType::cone_blend;
    for (const char* k : cone ? blobtree_only : cone_blend_only) {
        if (find(v, k))
            invalid(Ptr(ptr, k), std::string("\"") + k + "\" applies to model type \"" + (cone ? "blobtree" : "cone-blend") +
                                     "\", not \"" + model_type_name(m.type) + "\"");
    }
    if (const json* b = find(v, "bulge_reduction")) {
        if (!b->is_boolean()) invalid(Ptr(ptr, "bulge_reduction"), "must be a boolean, got " + kind_of(*b));
        m.bulge_reduction = b->get<bool>();
    }
    if (const json* f = find(v, "bulge_factor")) {
        double d = get_number(*f, Ptr(ptr, "bulge_factor"));
        if (d < 0 || d > 3) invalid(Ptr(ptr, "bulge_factor"), "bulge_factor " + num(d) + " is outside [0, 3]");
        m.bulge_factor = d;
    }
    if (const json* f = find(v, "joint_union")) {
        double d = get_number(*f, Ptr(ptr, "joint_union"));
        if (!(d >= 0 && d <= 8)) invalid(Ptr(ptr, "joint_union"), "joint_union " + num(d) + " is outside [0, 8]");
        m.joint_union = d;
    }
    if (const json* j = find(v, "junction")) {
        const std::string& s = get_string(*j, Ptr(ptr, "junction"));
        if (s == "smooth") m.junction = Junction::smooth;
        else if (s == "ridge") m.junction = Junction::ridge;
        else invalid(Ptr(ptr, "junction"), "unknown junction " + quote_str(s) + "; expected \"smooth\" or \"ridge\"");
    }
    if (const json* b = find(v, "ridge_offsets")) {
        if (!b->is_boolean()) invalid(Ptr(ptr, "ridge_offsets"), "must be a boolean, got " + kind_of(*b));
        m.ridge_offsets = b->get<bool>();
    }
    if (const json* f = find(v, "pcm_width")) {
        double d = get_number(*f, Ptr(ptr, "pcm_width"));
        if (!(d > 0 && d <= 0.5)) invalid(Ptr(ptr, "pcm_width"), "pcm_width " + num(d) + " is outside (0, 0.5]");
        m.pcm_width = d;
    }
    if (const json* f = find(v, "pcm_bulge")) {
        double d = get_number(*f, Ptr(ptr, "pcm_bulge"));
        if (!(d >= 0 && d <= 50)) invalid(Ptr(ptr, "pcm_bulge"), "pcm_bulge " + num(d) + " is outside [0, 50]");
        m.pcm_bulge = d;
    }
    if (const json* f = find(v, "collar_bulge")) {
        double d = get_number(*f, Ptr(ptr, "collar_bulge"));
        if (!(d >= 0 && d <= 20)) invalid(Ptr(ptr, "collar_bulge"), "collar_bulge " + num(d) + " is outside [0, 20]");
        m.collar_bulge = d;
    }
    if (const json* f = find(v, "bend")) {
        double d = get_number(*f, Ptr(ptr, "bend"));
        if (!(d >= 0 && d <= 45)) invalid(Ptr(ptr, "bend"), "bend " + num(d) + " degrees is outside [0, 45]");
        m.bend = d;
    }
    if (const json* t = find(v, "tips")) {
        const std::string& s = get_string(*t, Ptr(ptr, "tips"));
        if (s == "round") m.tip_buds = false;
        else if (s == "bud") m.tip_buds = true;
        else invalid(Ptr(ptr, "tips"), "unknown tips " + quote_str(s) + "; expected \"round\" or \"bud\"");
    }
    for (const char* k : {"bud_length", "bud_width"})
        if (find(v, k) && !m.tip_buds)
            invalid(Ptr(ptr, k), std::string("\"") + k + "\" applies with \"tips\": \"bud\"");
    if (const json* f = find(v, "bud_length")) {
        double d = get_number(*f, Ptr(ptr, "bud_length"));
        if (!(d >= 1 && d <= 12)) invalid(Ptr(ptr, "bud_length"), "bud_length " + num(d) + " tip radii is outside [1, 12]");
        m.bud_length = d;
    }
    if (const json* f = find(v, "bud_width")) {
        double d = get_number(*f, Ptr(ptr, "bud_width"));
        if (!(d >= 0.6 && d <= 3)) invalid(Ptr(ptr, "bud_width"), "bud_width " + num(d) + " tip radii is outside [0.6, 3]");
        m.bud_width = d;
    }
    if (const json* j = find(v, "radius_blend")) {
        const std::string& s = get_string(*j, Ptr(ptr, "radius_blend"));
        if (s == "spatial") m.radius_blend = RadiusBlend::spatial;
        else if (s == "linear") m.radius_blend = RadiusBlend::linear;
        else invalid(Ptr(ptr, "radius_blend"), "unknown radius_blend " + quote_str(s) + "; expected \"spatial\" or \"linear\"");
    }
    if (const json* b = find(v, "swelling")) {
        if (!b->is_boolean()) invalid(Ptr(ptr, "swelling"), "must be a boolean, got " + kind_of(*b));
        m.swelling = b->get<bool>();
    }
    if (const json* f = find(v, "swelling_extent")) {
        double d = get_number(*f, Ptr(ptr, "swelling_extent"));
        if (d < 0.25 || d > 8) invalid(Ptr(ptr, "swelling_extent"), "swelling_extent " + num(d) + " is outside [0.25, 8]");
        m.swelling_extent = d;
    }
    if (const json* j = find(v, "division")) {
        const std::string& s = get_string(*j, Ptr(ptr, "division"));
        if (s == "gymnosperm") m.division = Division::gymnosperm;
        else if (s == "angiosperm") m.division = Division::angiosperm;
        else invalid(Ptr(ptr, "division"), "unknown division " + quote_str(s) + "; expected \"gymnosperm\" or \"angiosperm\"");
    }
    if (const json* r = find(v, "reaction_wood")) {
        const Ptr pr(ptr, "reaction_wood");
        if (r->is_string()) {
            if (r->get_ref<const std::string&>() != "auto")
                invalid(pr, "must be a number >= 0 or \"auto\", got " + quote_str(r->get_ref<const std::string&>()));
            m.reaction_wood_auto = true;
        } else {
            if (!r->is_number()) invalid(pr, "must be a number >= 0 or \"auto\", got " + kind_of(*r));
            double d = get_number(*r, pr);
            if (d < 0) invalid(pr, "reaction_wood " + num(d) + " must be >= 0");
            m.reaction_wood = d;
        }
    }
    return m;
}

Mesh parse_mesh(const json& v) {
    const Ptr doc_root;
    const Ptr ptr(doc_root, "mesh");
    check_object(v, ptr, fields_of("/mesh"), "mesh");
    Mesh m;
    if (const json* h = find(v, "voxel_size")) {
        double d = get_number(*h, Ptr(ptr, "voxel_size"));
        if (!(d > 0)) invalid(Ptr(ptr, "voxel_size"), "voxel_size must be > 0, got " + num(d));
        m.voxel_size = d;
    }
    if (const json* u = find(v, "uv")) {
        const std::string& t = get_string(*u, Ptr(ptr, "uv"));
        if (t == "blend") m.uv = Uv::blend;
        else if (t == "flow") m.uv = Uv::flow;
        else if (t == "none") m.uv = Uv::none;
        else invalid(Ptr(ptr, "uv"), "unknown uv " + quote_str(t) + "; expected \"blend\", \"flow\" or \"none\"");
    }
    if (const json* w = find(v, "twigs")) {
        const std::string& t = get_string(*w, Ptr(ptr, "twigs"));
        if (t == "tubes") m.twigs = Twigs::tubes;
        else if (t == "implicit") m.twigs = Twigs::implicit;
        else invalid(Ptr(ptr, "twigs"), "unknown twigs " + quote_str(t) + "; expected \"tubes\" or \"implicit\"");
    }
    if (const json* w = find(v, "wind")) {
        if (!w->is_boolean()) invalid(Ptr(ptr, "wind"), "must be a boolean, got " + kind_of(*w));
        m.wind = w->get<bool>();
    }
    const json* e = find(v, "max_error");
    const json* n = find(v, "max_triangles");
    if (e && n) invalid(Ptr(ptr, "max_triangles"), "give \"max_error\" or \"max_triangles\", not both");
    if (e) {
        const double d = get_number(*e, Ptr(ptr, "max_error"));
        if (!(d >= 0) || d > 64 * m.voxel_size)
            invalid(Ptr(ptr, "max_error"), "max_error must be in [0, " + num(64 * m.voxel_size) +
                                               "] (world units, at most 64 voxels), got " + num(d));
        m.max_error = d;
    } else if (n) {
        m.max_triangles = size_t(get_integer(*n, Ptr(ptr, "max_triangles"), 4, int64_t(kMaxMeshTriangles),
                                             "[4, 50000000]"));
        m.max_error = 0;
    } else {
        // Flow texture coordinates are per vertex, from trails max_link apart: they need the
        // dense mesh (on a simplified one a triangle spans trails and its uv folds).
        m.max_error = m.uv == Uv::flow ? 0.0 : m.voxel_size / 2;
    }
    return m;
}

// Draco's encoding cost grows with 2^bits whatever the mesh size (30 position bits took
// 23 s and 4.2 GB for 80 triangles), so the ranges stop well before Draco's own limit:
// 24 position bits resolve 1/16 M of the extent, 16 normal bits 0.003 degrees.
constexpr int kMaxPositionBits = 24;
constexpr int kMaxAttributeBits = 16;

Draco parse_draco(const json& v) {
    const Ptr doc_root;
    const Ptr ptr(doc_root, "draco");
    check_object(v, ptr, fields_of("/draco"), "draco");
    Draco d;
    if (const json* x = find(v, "position_bits")) {
        int64_t b = get_integer(*x, Ptr(ptr, "position_bits"), 0, kMaxPositionBits, "0 (automatic) or [8, 24]");
        if (b != 0 && b < 8)
            invalid(Ptr(ptr, "position_bits"),
                    "position_bits " + std::to_string(b) + " is out of range 0 (automatic) or [8, 24]");
        d.position_bits = int(b);
    }
    if (const json* x = find(v, "normal_bits")) d.normal_bits = int(get_integer(*x, Ptr(ptr, "normal_bits"), 4, kMaxAttributeBits, "[4, 16]"));
    if (const json* x = find(v, "texcoord_bits"))
        d.texcoord_bits = int(get_integer(*x, Ptr(ptr, "texcoord_bits"), 4, kMaxAttributeBits, "[4, 16]"));
    if (const json* x = find(v, "encode_speed"))
        d.encode_speed = int(get_integer(*x, Ptr(ptr, "encode_speed"), 0, 10, "[0, 10]"));
    if (const json* x = find(v, "decode_speed"))
        d.decode_speed = int(get_integer(*x, Ptr(ptr, "decode_speed"), 0, 10, "[0, 10]"));
    return d;
}

// "volume": options of the .vdb output (POST /v1/volumes).
Volume parse_volume(const json& v) {
    const Ptr doc_root;
    const Ptr ptr(doc_root, "volume");
    check_object(v, ptr, fields_of("/volume"), "volume");
    Volume o;
    if (const json* x = find(v, "half_width")) {
        o.half_width = get_number(*x, Ptr(ptr, "half_width"));
        if (o.half_width < 1 || o.half_width > 8)
            invalid(Ptr(ptr, "half_width"), "half_width must be in [1, 8] voxels, got " + num(o.half_width));
    }
    for (const char* k : {"fog", "uv"})
        if (const json* x = find(v, k)) {
            if (!x->is_boolean()) invalid(Ptr(ptr, k), "must be a boolean, got " + kind_of(*x));
            (std::string(k) == "fog" ? o.fog : o.uv) = x->get<bool>();
        }
    return o;
}

// "lod": the levels of detail after the base mesh, each finer-to-coarser than the last
// where that can be told from the request (voxel sizes grow, ratios and errors shrink and
// grow within levels of one voxel size); the engine makes triangle counts decrease.
std::vector<LodLevel> parse_lod(const json& v, const Mesh& mesh) {
    const Ptr doc_root;
    const Ptr ptr(doc_root, "lod");
    if (!v.is_array()) invalid(ptr, "must be an array of levels, got " + kind_of(v));
    if (v.empty()) invalid(ptr, "give at least one level, or leave \"lod\" out");
    if (v.size() > kMaxLodLevels)
        invalid(ptr, std::to_string(v.size()) + " levels exceed the limit of " + std::to_string(kMaxLodLevels));
    std::vector<LodLevel> out;
    for (size_t i = 0; i < v.size(); ++i) {
        const Ptr pi(ptr, i);
        check_object(v[i], pi, fields_of("/lod/*"), "a level");
        LodLevel l;
        if (const json* x = find(v[i], "ratio")) {
            l.ratio = get_number(*x, Ptr(pi, "ratio"));
            if (!(l.ratio > 0 && l.ratio < 1)) invalid(Ptr(pi, "ratio"), "ratio must be in (0, 1), got " + num(l.ratio));
        }
        if (const json* x = find(v[i], "error")) {
            l.error = get_number(*x, Ptr(pi, "error"));
            if (!(l.error > 0)) invalid(Ptr(pi, "error"), "error must be > 0 (world units), got " + num(l.error));
        }
        if (const json* x = find(v[i], "voxel_size")) {
            l.voxel_size = get_number(*x, Ptr(pi, "voxel_size"));
            if (!(l.voxel_size > mesh.voxel_size) || l.voxel_size > 64 * mesh.voxel_size)
                invalid(Ptr(pi, "voxel_size"), "a level's voxel_size must be in (" + num(mesh.voxel_size) + ", " +
                                                   num(64 * mesh.voxel_size) + "] (coarser than the mesh's, at most 64x), got " +
                                                   num(l.voxel_size));
        }
        if (l.ratio > 0 && l.error > 0) invalid(pi, "give \"ratio\" or \"error\", not both");
        if (l.ratio == 0 && l.error == 0 && l.voxel_size == 0)
            invalid(pi, "a level needs \"ratio\", \"error\" or \"voxel_size\"");
        if (!out.empty()) {
            const LodLevel& p = out.back();
            const double pv = p.voxel_size > 0 ? p.voxel_size : mesh.voxel_size;
            const double lv = l.voxel_size > 0 ? l.voxel_size : mesh.voxel_size;
            if (lv < pv) invalid(Ptr(pi, "voxel_size"), "levels go from fine to coarse: voxel_size " + num(lv) +
                                                            " after " + num(pv));
            if (lv == pv && l.ratio > 0 && p.ratio > 0 && l.ratio >= p.ratio)
                invalid(Ptr(pi, "ratio"), "levels go from fine to coarse: ratio " + num(l.ratio) + " after " + num(p.ratio));
            if (lv == pv && l.error > 0 && p.error > 0 && l.error <= p.error)
                invalid(Ptr(pi, "error"), "levels go from fine to coarse: error " + num(l.error) + " after " + num(p.error));
            if (lv == pv && l.ratio == 0 && l.error == 0)
                invalid(pi, "this level repeats the previous one's voxel_size without simplifying");
        }
        out.push_back(l);
    }
    return out;
}

// "bark": which surface a mesh request answers and the bark's age, density and type.
Bark parse_bark(const json& v) {
    const Ptr doc_root;
    const Ptr ptr(doc_root, "bark");
    check_object(v, ptr, fields_of("/bark"), "bark");
    Bark b;
    if (const json* x = find(v, "surface")) {
        const std::string& t = get_string(*x, Ptr(ptr, "surface"));
        if (t == "implicit") b.surface = BarkSurface::implicit;
        else if (t == "bark") b.surface = BarkSurface::bark;
        else if (t == "both") b.surface = BarkSurface::both;
        else invalid(Ptr(ptr, "surface"), "surface must be \"implicit\", \"bark\" or \"both\", got " + quote_str(t));
    }
    if (const json* x = find(v, "age")) {
        b.age = get_number(*x, Ptr(ptr, "age"));
        if (b.age < 0 || b.age > 1) invalid(Ptr(ptr, "age"), "age must be in [0, 1], got " + num(b.age));
    }
    if (const json* x = find(v, "density")) {
        b.density = get_number(*x, Ptr(ptr, "density"));
        if (b.density < 0 || b.density > 1) invalid(Ptr(ptr, "density"), "density must be in [0, 1], got " + num(b.density));
    }
    if (const json* x = find(v, "type")) {
        const std::string& t = get_string(*x, Ptr(ptr, "type"));
        if (t == "spotted") b.type = BarkType::spotted;
        else if (t == "ribbon") b.type = BarkType::ribbon;
        else invalid(Ptr(ptr, "type"), "type must be \"spotted\" or \"ribbon\", got " + quote_str(t));
    }
    if (const json* x = find(v, "max_triangles"))
        b.max_triangles = size_t(get_integer(*x, Ptr(ptr, "max_triangles"), 1000, 20000000, "[1000, 20000000]"));
    return b;
}

// "preview": size, camera, light and colours of a preview.
Preview parse_preview(const json& v) {
    const Ptr doc_root;
    const Ptr ptr(doc_root, "preview");
    check_object(v, ptr, fields_of("/preview"), "preview");
    Preview o;
    if (const json* x = find(v, "width")) o.width = int(get_integer(*x, Ptr(ptr, "width"), 16, 2048, "[16, 2048]"));
    if (const json* x = find(v, "height")) o.height = int(get_integer(*x, Ptr(ptr, "height"), 16, 2048, "[16, 2048]"));
    auto in_range = [](const json& x, const Ptr& p, double lo, double hi) {
        const double d = get_number(x, p);
        if (d < lo || d > hi) invalid(p, "must be in [" + num(lo) + ", " + num(hi) + "], got " + num(d));
        return d;
    };
    if (const json* c = find(v, "camera")) {
        const Ptr pc(ptr, "camera");
        check_object(*c, pc, fields_of("/preview/camera"), "camera");
        if (const json* x = find(*c, "azimuth")) o.azimuth = in_range(*x, Ptr(pc, "azimuth"), -360, 360);
        if (const json* x = find(*c, "elevation")) o.elevation = in_range(*x, Ptr(pc, "elevation"), -89, 89);
        if (const json* x = find(*c, "margin")) o.margin = in_range(*x, Ptr(pc, "margin"), 0, 0.4);
    }
    if (const json* l = find(v, "light")) {
        const Ptr pl(ptr, "light");
        check_object(*l, pl, fields_of("/preview/light"), "light");
        if (const json* x = find(*l, "direction")) {
            const Ptr pd(pl, "direction");
            if (!x->is_array() || x->size() != 3) invalid(pd, "must be an array of 3 numbers (camera space: x right, y up, z towards the viewer)");
            double n = 0;
            for (size_t k = 0; k < 3; ++k) {
                o.light[k] = get_number((*x)[k], Ptr(pd, k));
                n += o.light[k] * o.light[k];
            }
            if (!(n > 1e-12)) invalid(pd, "must not be the zero vector");
        }
        if (const json* x = find(*l, "ambient")) o.ambient = in_range(*x, Ptr(pl, "ambient"), 0, 1);
        if (const json* x = find(*l, "specular")) o.specular = in_range(*x, Ptr(pl, "specular"), 0, 1);
        if (const json* x = find(*l, "shadows")) {
            if (!x->is_boolean()) invalid(Ptr(pl, "shadows"), "must be a boolean, got " + kind_of(*x));
            o.shadows = x->get<bool>();
        }
    }
    for (const char* k : {"background", "color"})
        if (const json* x = find(v, k)) {
            const Ptr pk(ptr, k);
            if (!x->is_array() || x->size() != 3) invalid(pk, "must be an array of 3 integers in [0, 255] (sRGB)");
            auto& dst = std::string(k) == "color" ? o.color : o.background;
            for (size_t i = 0; i < 3; ++i) dst[i] = int(get_integer((*x)[i], Ptr(pk, i), 0, 255, "[0, 255]"));
        }
    return o;
}

// "flow": parameters of POST /v1/flows.
Flow parse_flow(const json& v) {
    const Ptr doc_root;
    const Ptr ptr(doc_root, "flow");
    check_object(v, ptr, fields_of("/flow"), "flow");
    Flow o;
    auto number = [&](const char* k, double& dst, double lo, double hi, bool lo_open) {
        if (const json* x = find(v, k)) {
            const double d = get_number(*x, Ptr(ptr, k));
            if ((lo_open ? !(d > lo) : !(d >= lo)) || d > hi)
                invalid(Ptr(ptr, k), std::string(k) + " must be in " + (lo_open ? "(" : "[") + num(lo) + ", " + num(hi) +
                                         "], got " + num(d));
            dst = d;
        }
    };
    number("scale", o.scale, 0, 1e6, false);
    number("steps_per_second", o.steps_per_second, 10, 1000, false);
    number("initial_speed", o.initial_speed, 0, 100, true);
    number("tangential_speed", o.tangential_speed, -100, 100, false);
    number("max_link", o.max_link, 0, 10, true);
    number("min_link", o.min_link, 0, 10, true);
    number("link_k", o.link_k, 0, 1e5, false);
    number("link_damping", o.link_damping, 0, 1e4, false);
    number("beam_k", o.beam_k, 0, 1e5, false);
    number("beam_damping", o.beam_damping, 0, 1e4, false);
    if (!(o.min_link < 0.5 * o.max_link))
        invalid(Ptr(ptr, "min_link"), "min_link must be below half of max_link (" + num(o.max_link) + "), got " +
                                          num(o.min_link));
    if (const json* x = find(v, "trail_every")) o.trail_every = int(get_integer(*x, Ptr(ptr, "trail_every"), 1, 1000, "[1, 1000]"));
    if (const json* x = find(v, "max_steps")) o.max_steps = int(get_integer(*x, Ptr(ptr, "max_steps"), 1, 20000, "[1, 20000]"));
    if (const json* x = find(v, "trails")) {
        if (!x->is_boolean()) invalid(Ptr(ptr, "trails"), "must be a boolean, got " + kind_of(*x));
        o.trails = x->get<bool>();
    }
    if (const json* x = find(v, "fallbacks")) {
        if (!x->is_boolean()) invalid(Ptr(ptr, "fallbacks"), "must be a boolean, got " + kind_of(*x));
        o.fallbacks = x->get<bool>();
    }
    return o;
}

std::string node_ptr(size_t i) { return "/skeleton/internodes/" + std::to_string(i); }

Internode parse_internode(const json& v, size_t i, const Limits& limits) {
    static const std::vector<std::string>& fields = fields_of("/skeleton/internodes/*");
    static const Ptr doc_root, skel(doc_root, "skeleton"), arr(skel, "internodes");
    const Ptr ptr(arr, i);
    check_object(v, ptr, fields, "internode");
    Internode n;
    const int64_t lo = std::numeric_limits<int64_t>::min(), hi = std::numeric_limits<int64_t>::max();
    const char* range = "[-2^63, 2^63 - 1]";
    n.id = get_integer(require(v, ptr, "id", "internode"), Ptr(ptr, "id"), lo, hi, range);
    const json& parent = require(v, ptr, "parent", "internode");
    if (!parent.is_null()) n.parent = get_integer(parent, Ptr(ptr, "parent"), lo, hi, range);
    n.start = get_point(require(v, ptr, "start", "internode"), Ptr(ptr, "start"), limits);
    n.end = get_point(require(v, ptr, "end", "internode"), Ptr(ptr, "end"), limits);
    n.base_radius = get_number(require(v, ptr, "base_radius", "internode"), Ptr(ptr, "base_radius"));
    if (!(n.base_radius > 0)) invalid(Ptr(ptr, "base_radius"), "base_radius must be > 0, got " + num(n.base_radius));
    n.tip_radius = get_number(require(v, ptr, "tip_radius", "internode"), Ptr(ptr, "tip_radius"));
    if (!(n.tip_radius > 0)) invalid(Ptr(ptr, "tip_radius"), "tip_radius must be > 0, got " + num(n.tip_radius));
    Organ& o = n.organ;
    if (const json* j = find(v, "junction")) {
        const std::string& s = get_string(*j, Ptr(ptr, "junction"));
        if (s == "smooth") o.junction = Junction::smooth;
        else if (s == "ridge") o.junction = Junction::ridge;
        else invalid(Ptr(ptr, "junction"), "unknown junction " + quote_str(s) + "; expected \"smooth\" or \"ridge\"");
    }
    if (const json* pr = find(v, "pruned")) {
        const Ptr pp(ptr, "pruned");
        const json* at = pr;
        if (pr->is_object()) {
            check_object(*pr, pp, {"at", "influence", "callus"}, "pruned");
            at = &require(*pr, pp, "at", "pruned");
            if (const json* inf = find(*pr, "influence")) {
                const double d = get_number(*inf, Ptr(pp, "influence"));
                if (!(d > 0)) invalid(Ptr(pp, "influence"), "influence must be > 0, got " + num(d));
                if (d > 4 * n.base_radius)
                    invalid(Ptr(pp, "influence"), "influence " + num(d) + " exceeds 4 base radii (" + num(4 * n.base_radius) + ")");
                o.pruned_influence = d;
            }
            if (const json* ca = find(*pr, "callus")) {
                const double d = get_number(*ca, Ptr(pp, "callus"));
                if (!(d >= 0 && d <= 1)) invalid(Ptr(pp, "callus"), "callus " + num(d) + " is outside [0, 1]");
                o.pruned_callus = d;
            }
        } else if (!pr->is_number()) {
            invalid(pp, "must be a number t in (0, 1] or an object {\"at\", \"influence\", \"callus\"}, got " + kind_of(*pr));
        }
        const Ptr pa = pr->is_object() ? Ptr(pp, "at") : pp;
        const double t = get_number(*at, pa);
        if (!(t > 0 && t <= 1)) invalid(pa, "the cut's position must be in (0, 1], got " + num(t));
        o.pruned_at = t;
    }
    if (const json* sc = find(v, "scar")) {
        const Ptr ps(ptr, "scar");
        if (sc->is_boolean()) {
            o.scar = sc->get<bool>();
        } else if (sc->is_object()) {
            check_object(*sc, ps, {"length", "influence", "depth"}, "scar");
            o.scar = true;
            auto ranged = [&](const char* k, double lo, double hi, double& dst) {
                if (const json* x = find(*sc, k)) {
                    const double d = get_number(*x, Ptr(ps, k));
                    if (!(d >= lo && d <= hi))
                        invalid(Ptr(ps, k), std::string(k) + " " + num(d) + " is outside [" + num(lo) + ", " + num(hi) + "]");
                    dst = d;
                }
            };
            ranged("length", 0.1, 4, o.scar_length);
            ranged("influence", 0.5, 6, o.scar_influence);
            ranged("depth", 0.05, 2, o.scar_depth);
        } else {
            invalid(ps, "must be a boolean or an object {\"length\", \"influence\", \"depth\"}, got " + kind_of(*sc));
        }
    }
    if (o.scar && o.pruned_at >= 0) invalid(Ptr(ptr, "scar"), "an internode is either pruned or a scar, not both");
    if (const json* b = find(v, "bend")) {
        const double d = get_number(*b, Ptr(ptr, "bend"));
        if (!(d >= 0 && d <= 45)) invalid(Ptr(ptr, "bend"), "bend " + num(d) + " degrees is outside [0, 45]");
        o.bend = d;
    }
    return n;
}

std::string id_str(int64_t id) { return std::to_string(id); }

// Graph checks: unique ids, parents present, exactly one root, no cycles. Iterative.
void check_graph(const std::vector<Internode>& nodes) {
    const size_t n = nodes.size();
    constexpr size_t NONE = std::numeric_limits<size_t>::max();
    std::unordered_map<int64_t, size_t> index;
    index.reserve(n);
    for (size_t i = 0; i < n; ++i) {
        auto [it, fresh] = index.emplace(nodes[i].id, i);
        if (!fresh)
            invalid(node_ptr(i) + "/id", "duplicate id " + id_str(nodes[i].id) + " (also used by internode " +
                                             std::to_string(it->second) + ")");
    }
    std::vector<size_t> parent(n, NONE);
    for (size_t i = 0; i < n; ++i) {
        if (!nodes[i].parent) continue;
        auto it = index.find(*nodes[i].parent);
        if (it == index.end())
            invalid(node_ptr(i) + "/parent", "parent id " + id_str(*nodes[i].parent) + " of internode id " +
                                                 id_str(nodes[i].id) + " does not exist");
        parent[i] = it->second;
    }
    size_t root = NONE;
    for (size_t i = 0; i < n; ++i) {
        if (parent[i] != NONE || nodes[i].parent) continue;
        if (root != NONE)
            invalid(node_ptr(i) + "/parent", "several roots: internodes id " + id_str(nodes[root].id) + " and id " +
                                                 id_str(nodes[i].id) +
                                                 " both have parent null; a skeleton has exactly one root");
        root = i;
    }
    if (root == NONE)
        invalid("/skeleton/internodes", "no root: exactly one internode must have parent null");

    // state: 0 unseen, i + 1 on the walk started at i, DONE reaches the root.
    constexpr size_t DONE = NONE;
    std::vector<size_t> state(n, 0);
    for (size_t i = 0; i < n; ++i) {
        if (state[i] == DONE) continue;
        const size_t walk = i + 1;
        size_t j = i;
        while (j != NONE && state[j] == 0) {
            state[j] = walk;
            j = parent[j];
        }
        if (j != NONE && state[j] == walk) {
            // j is on a cycle; report its member that comes first in the array.
            size_t first = j;
            std::string ids = id_str(nodes[j].id);
            size_t count = 0;
            for (size_t k = parent[j]; k != j; k = parent[k]) {
                first = std::min(first, k);
                if (++count < 8) ids += " -> " + id_str(nodes[k].id);
                else if (count == 8) ids += " -> ...";
            }
            ids += " -> " + id_str(nodes[j].id);
            invalid(node_ptr(first) + "/parent",
                    "cycle in parent links: internode id " + id_str(nodes[first].id) +
                        " is its own ancestor (" + ids + ")");
        }
        for (j = i; j != NONE && state[j] == walk; j = parent[j]) state[j] = DONE;
    }
}

std::string strip_json_prefix(const char* what) {
    std::string s = what;
    if (!s.empty() && s[0] == '[') {
        auto k = s.find("] ");
        if (k != std::string::npos) s = s.substr(k + 2);
    }
    return s;
}

// Builds the DOM for parse_document (like nlohmann's own DOM parser, without the slow
// callback machinery) while knowing the JSON pointer of the value being read, so that
// duplicate keys, overflowing numbers (1e999) and excessive nesting are reported at
// their pointer.
class DomBuilder : public nlohmann::json_sax<json> {
public:
    explicit DomBuilder(size_t max_depth) : max_depth_(max_depth) {}
    json root;

    bool null() override { value(nullptr); return true; }
    bool boolean(bool v) override { value(v); return true; }
    bool number_integer(number_integer_t v) override { value(v); return true; }
    bool number_unsigned(number_unsigned_t v) override { value(v); return true; }
    bool number_float(number_float_t v, const string_t&) override { value(v); return true; }
    bool string(string_t& v) override { value(std::move(v)); return true; }
    bool binary(binary_t& v) override { value(std::move(v)); return true; }
    bool start_object(std::size_t) override {
        open(value(json::value_t::object));
        return true;
    }
    bool key(string_t& k) override {
        json& obj = *stack_.back();
        keys_.back() = k;
        if (obj.contains(k)) invalid(pointer(false), "duplicate key " + quote_str(k) + " in an object");
        element_ = &obj[k];
        return true;
    }
    bool end_object() override { close(); return true; }
    bool start_array(std::size_t) override {
        open(value(json::value_t::array));
        return true;
    }
    bool end_array() override { close(); return true; }
    bool parse_error(std::size_t position, const std::string&, const json::exception& ex) override {
        if (ex.id == 406)  // a number literal that overflows a double: valid JSON, not finite
            invalid(pointer(true), "must be a finite number; the literal overflows a double");
        size_t offset = position > 0 ? position - 1 : 0;
        throw make_problem(400, "malformed-json", "Malformed JSON",
                           "malformed JSON at byte offset " + std::to_string(offset) + ": " + strip_json_prefix(ex.what()),
                           "");
    }

private:
    template <class V>
    json* value(V&& v) {
        if (stack_.empty()) {
            root = json(std::forward<V>(v));
            return &root;
        }
        json& top = *stack_.back();
        if (top.is_array()) {
            auto& arr = top.get_ref<json::array_t&>();
            arr.emplace_back(std::forward<V>(v));
            return &arr.back();
        }
        *element_ = json(std::forward<V>(v));
        return element_;
    }
    void open(json* container) {
        if (max_depth_ && stack_.size() >= max_depth_)
            throw make_problem(422, "invalid-request", "Invalid request",
                               "JSON nesting deeper than " + std::to_string(max_depth_) + " levels", pointer(false));
        stack_.push_back(container);
        keys_.emplace_back();
    }
    void close() {
        stack_.pop_back();
        keys_.pop_back();
    }
    // Pointer of the current value; `next`: of the value being read, not yet added.
    std::string pointer(bool next) const {
        std::string p;
        for (size_t d = 0; d < stack_.size(); ++d) {
            const json& c = *stack_[d];
            bool top = d + 1 == stack_.size();
            if (c.is_array()) p += "/" + std::to_string(top && next ? c.size() : c.size() - 1);
            else p += "/" + escape_pointer_token(keys_[d]);
        }
        return p;
    }

    size_t max_depth_;               // 0: unbounded
    std::vector<json*> stack_;       // open containers; pointers stay valid (only the top grows)
    std::vector<std::string> keys_;  // current key per open object
    json* element_ = nullptr;        // slot of the current key in the top object
};

}  // namespace

const char* model_type_name(ModelType t) {
    switch (t) {
        case ModelType::blobtree: return "blobtree";
        case ModelType::cone_blend: return "cone-blend";
    }
    return "blobtree";  // unreachable: every enumerator is listed
}

const char* junction_name(Junction j) {
    switch (j) {
        case Junction::smooth: return "smooth";
        case Junction::ridge: return "ridge";
    }
    return "smooth";  // unreachable: every enumerator is listed
}

const char* radius_blend_name(RadiusBlend b) {
    switch (b) {
        case RadiusBlend::spatial: return "spatial";
        case RadiusBlend::linear: return "linear";
    }
    return "linear";  // unreachable: every enumerator is listed
}

const char* uv_name(Uv u) {
    switch (u) {
        case Uv::blend: return "blend";
        case Uv::flow: return "flow";
        case Uv::none: return "none";
    }
    return "blend";  // unreachable: every enumerator is listed
}

const char* bark_surface_name(BarkSurface s) {
    switch (s) {
        case BarkSurface::implicit: return "implicit";
        case BarkSurface::bark: return "bark";
        case BarkSurface::both: return "both";
    }
    return "implicit";  // unreachable: every enumerator is listed
}

const char* output_format_name(OutputFormat f) {
    switch (f) {
        case OutputFormat::glb: return "glb";
        case OutputFormat::drc: return "drc";
        case OutputFormat::vdb: return "vdb";
        case OutputFormat::png: return "png";
    }
    return "glb";
}

const char* twigs_name(Twigs t) {
    switch (t) {
        case Twigs::tubes: return "tubes";
        case Twigs::implicit: return "implicit";
    }
    return "tubes";  // unreachable: every enumerator is listed
}

const char* compression_name(Compression c) {
    switch (c) {
        case Compression::draco: return "draco";
        case Compression::meshopt: return "meshopt";
    }
    return "draco";  // unreachable: every enumerator is listed
}

const std::vector<ObjectFields>& accepted_fields() {
    static const std::vector<ObjectFields> fields = {
        {"", {"version", "format", "compression", "species", "seed", "skeleton", "lsystem", "model", "mesh", "draco",
              "volume", "flow", "lod", "preview", "thumbnail", "bark", "foliage", "material", "impostor"}},
        {"/impostor", {"views", "resolution"}},
        {"/material", {"type", "resolution", "age", "ridges"}},
        {"/bark", {"surface", "age", "density", "type", "max_triangles"}},
        {"/foliage", {"enabled", "season", "density", "size", "seed", "leaf"}},
        {"/foliage/leaf", {"shape", "length", "width", "petiole", "color"}},
        {"/lod/*", {"ratio", "error", "voxel_size"}},
        {"/preview", {"width", "height", "camera", "light", "background", "color"}},
        {"/preview/camera", {"azimuth", "elevation", "margin"}},
        {"/preview/light", {"direction", "ambient", "specular", "shadows"}},
        {"/lsystem", {"axiom", "productions", "iterations", "defines", "seed", "ignore", "turtle"}},
        {"/lsystem/turtle", {"step", "angle", "width", "tropism", "elasticity", "radii", "pipe_exponent"}},
        {"/skeleton", {"internodes"}},
        {"/skeleton/internodes/*", {"id", "parent", "start", "end", "base_radius", "tip_radius", "junction", "pruned", "scar",
                                    "bend"}},
        {"/model", {"type", "bulge_reduction", "bulge_factor", "joint_union", "junction", "ridge_offsets", "pcm_width", "pcm_bulge", "collar_bulge", "bend", "tips", "bud_length", "bud_width", "radius_blend",
                    "swelling", "swelling_extent", "division", "reaction_wood"}},
        {"/mesh", {"voxel_size", "uv", "max_error", "max_triangles", "twigs", "wind"}},
        {"/draco", {"position_bits", "normal_bits", "texcoord_bits", "encode_speed", "decode_speed"}},
        {"/volume", {"half_width", "fog", "uv"}},
        {"/flow", {"scale", "steps_per_second", "initial_speed", "tangential_speed", "max_link", "min_link", "link_k",
                   "link_damping", "beam_k", "beam_damping", "trail_every", "max_steps", "trails", "fallbacks"}},
    };
    return fields;
}

std::string escape_pointer_token(std::string_view token) {
    std::string out;
    out.reserve(token.size());
    for (char c : token) {
        if (c == '~') out += "~0";
        else if (c == '/') out += "~1";
        else out.push_back(c);
    }
    return out;
}

double coordinate_scale(const std::vector<Internode>& internodes) {
    double m = 0;
    for (const auto& n : internodes)
        for (int k = 0; k < 3; ++k) m = std::max({m, std::fabs(n.start[k]), std::fabs(n.end[k])});
    return 1.0 + m;
}

double min_internode_length(double scale) { return 1e-9 * scale; }

double attach_tolerance(double scale, double parent_base_radius) { return 1e-6 * scale + 1e-3 * parent_base_radius; }

double distance(const Vec3& a, const Vec3& b) {
    return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]));
}

double segment_param(const Vec3& p, const Vec3& a, const Vec3& b) {
    double dd = 0, dp = 0;
    for (int k = 0; k < 3; ++k) {
        double d = b[k] - a[k];
        dd += d * d;
        dp += d * (p[k] - a[k]);
    }
    if (!(dd > 0)) return 0;
    return std::clamp(dp / dd, 0.0, 1.0);
}

double segment_distance(const Vec3& p, const Vec3& a, const Vec3& b) {
    double t = segment_param(p, a, b);
    Vec3 q{a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])};
    return distance(p, q);
}

void radius_bounds(const std::vector<Internode>& internodes, Vec3& lo, Vec3& hi) {
    const double inf = std::numeric_limits<double>::infinity();
    lo = {inf, inf, inf};
    hi = {-inf, -inf, -inf};
    for (const auto& n : internodes)
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min({lo[k], n.start[k] - n.base_radius, n.end[k] - n.tip_radius});
            hi[k] = std::max({hi[k], n.start[k] + n.base_radius, n.end[k] + n.tip_radius});
        }
}

double estimate_voxels(const std::vector<Internode>& internodes, double voxel_size) {
    const double pi = 3.14159265358979323846;
    double area = 0;
    for (const auto& n : internodes) {
        const double rb = n.base_radius, rt = n.tip_radius, L = distance(n.start, n.end);
        area += pi * (rb + rt) * L + pi * (rb * rb + rt * rt);
    }
    return area / (voxel_size * voxel_size) * 8.0;
}

struct ParseBudget::Derivation {
    lsystem::ModuleString modules;   // the derived string's turtle modules
    std::vector<size_t> positions;   // their indices in the derived string
};

namespace {

// How much of the batch's budget is left, for its 422s.
std::string budget_left(const ParseBudget& b) {
    return "what is left of the batch's " + std::to_string(b.limit) + " (" + std::to_string(b.used) +
           " used by the specs before; " + b.limit_name + ")";
}

// Charges `units` of a batch's work (ParseBudget) before the work runs.
void charge(ParseBudget& b, size_t units, const std::string& pointer, const std::string& what) {
    if (units > b.remaining())
        too_large(pointer, what + " needs " + std::to_string(units) + " work units, beyond " + budget_left(b));
    b.used += units;
}

// The derivation of `sys` from the budget's memo, or expanded now (charged to the budget;
// the per-spec max_work still applies). The memo's key is the L-system document without
// the members that only the turtle reads.
std::shared_ptr<const ParseBudget::Derivation> derivation(ParseBudget& b, const json& lsys, const lsystem::LSystem& sys,
                                                          int iterations, uint64_t seed, lsystem::Limits ll) {
    json key = lsys;
    key.erase("turtle");
    key["iterations"] = iterations;
    bool stochastic = false;
    for (const auto& p : sys.productions) stochastic = stochastic || p.probability.has_value();
    if (stochastic) key["seed"] = seed;  // a deterministic system draws the same string with every seed
    else key.erase("seed");
    std::string text = key.dump();
    if (auto it = b.derivations.find(text); it != b.derivations.end()) return it->second;
    const size_t own = ll.max_work;
    const bool batch_binds = b.remaining() < own;
    ll.max_work = std::min(own, b.remaining());
    ll.cancelled = b.cancelled;
    size_t work = 0;
    lsystem::ModuleString str;
    try {
        str = lsystem::derive(sys, iterations, seed, ll, "/lsystem/iterations", &work);
    } catch (const Problem& p) {
        if (!batch_binds || p.type != "limit-exceeded" || p.detail.find("max_work") == std::string::npos) throw;
        too_large("/lsystem", "expanding this L-system needs more work units than " + budget_left(b));
    }
    b.used += work;
    auto d = std::make_shared<ParseBudget::Derivation>();
    d->modules = lsystem::turtle_modules(str, &d->positions);
    b.derivations.emplace(std::move(text), d);
    return d;
}

// The L-system's source: axiom, defines, ignore and productions (each a text or an object
// {predecessor, condition, successor, probability}).
lsystem::Source lsystem_source(const json& v, const Ptr& ptr) {
    lsystem::Source src;
    src.axiom = get_string(require(v, ptr, "axiom", "lsystem"), Ptr(ptr, "axiom"));
    src.axiom_pointer = "/lsystem/axiom";
    if (const json* d = find(v, "defines")) {
        if (!d->is_object()) invalid(Ptr(ptr, "defines"), "must be an object of numbers, got " + kind_of(*d));
        for (const auto& [k, x] : d->items()) src.defines[k] = get_number(x, Ptr(Ptr(ptr, "defines"), k));
    }
    if (const json* g = find(v, "ignore")) src.ignore = get_string(*g, Ptr(ptr, "ignore"));
    const json& prods = require(v, ptr, "productions", "lsystem");
    if (!prods.is_array()) invalid(Ptr(ptr, "productions"), "must be an array of productions, got " + kind_of(prods));
    for (size_t i = 0; i < prods.size(); ++i) {
        const Ptr pp(Ptr(ptr, "productions"), i);
        const std::string pointer = "/lsystem/productions/" + std::to_string(i);
        if (prods[i].is_string()) {
            src.productions.push_back(lsystem::parse_production(prods[i].get_ref<const std::string&>(), pointer));
        } else if (prods[i].is_object()) {
            check_object(prods[i], pp, {"predecessor", "condition", "successor", "probability"}, "production");
            lsystem::ProductionSource ps;
            ps.pointer = pointer;
            ps.predecessor = get_string(require(prods[i], pp, "predecessor", "production"), Ptr(pp, "predecessor"));
            ps.successor = get_string(require(prods[i], pp, "successor", "production"), Ptr(pp, "successor"));
            if (const json* c = find(prods[i], "condition")) ps.condition = get_string(*c, Ptr(pp, "condition"));
            if (const json* q = find(prods[i], "probability")) {
                if (q->is_number()) ps.probability = num(get_number(*q, Ptr(pp, "probability")));
                else ps.probability = get_string(*q, Ptr(pp, "probability"));
            }
            src.productions.push_back(std::move(ps));
        } else {
            invalid(pp, "must be a production string or object, got " + kind_of(prods[i]));
        }
    }
    return src;
}

// "lsystem.turtle": the turtle's parameters and its radii: "width" (the turtle's own) or
// "pipe" (the pipe model, with pipe_exponent, applied after drawing).
struct TurtleOptions {
    lsystem::TurtleParams tp;
    bool pipe = false;
    double pipe_exponent = 2.0;
};

TurtleOptions turtle_options(const json& t, const Ptr& pt) {
    TurtleOptions o;
    lsystem::TurtleParams& tp = o.tp;
    check_object(t, pt, fields_of("/lsystem/turtle"), "turtle");
    auto positive = [&](const char* k, double& dst) {
        if (const json* x = find(t, k)) {
            const double d = get_number(*x, Ptr(pt, k));
            if (!(d > 0)) invalid(Ptr(pt, k), std::string(k) + " must be > 0, got " + num(d));
            dst = d;
        }
    };
    positive("step", tp.step);
    positive("width", tp.width);
    if (const json* x = find(t, "angle")) tp.angle = get_number(*x, Ptr(pt, "angle"));
    if (const json* x = find(t, "tropism")) {
        const Ptr px(pt, "tropism");
        if (!x->is_array() || x->size() != 3) invalid(px, "must be an array of 3 numbers [x, y, z]");
        for (size_t k = 0; k < 3; ++k) tp.tropism[k] = get_number((*x)[k], Ptr(px, k));
        if (tp.tropism[0] == 0 && tp.tropism[1] == 0 && tp.tropism[2] == 0)
            invalid(px, "the tropism vector must not be zero");
    }
    if (const json* x = find(t, "elasticity")) {
        tp.elasticity = get_number(*x, Ptr(pt, "elasticity"));
        if (std::fabs(tp.elasticity) > 1)
            invalid(Ptr(pt, "elasticity"), "elasticity must be in [-1, 1], got " + num(tp.elasticity));
    }
    if (const json* x = find(t, "radii")) {
        const std::string& r = get_string(*x, Ptr(pt, "radii"));
        if (r != "width" && r != "pipe")
            invalid(Ptr(pt, "radii"), "unknown radii mode " + quote_str(r) + "; expected \"width\" or \"pipe\"");
        o.pipe = r == "pipe";
    }
    if (const json* x = find(t, "pipe_exponent")) {
        o.pipe_exponent = get_number(*x, Ptr(pt, "pipe_exponent"));
        if (o.pipe_exponent < 1 || o.pipe_exponent > 4)
            invalid(Ptr(pt, "pipe_exponent"), "pipe_exponent must be in [1, 4], got " + num(o.pipe_exponent));
    }
    return o;
}

// The turtle's drawing of the derived string, within the limits. With a batch's budget
// (ParseBudget), the derivation comes from its memo and the drawing is charged to it.
std::vector<lsystem::TurtleInternode> draw(const json& v, const lsystem::LSystem& sys, int64_t iterations, uint64_t seed,
                                           const lsystem::TurtleParams& tp, const Limits& limits, ParseBudget* budget) {
    lsystem::Limits ll;
    ll.max_iterations = 64;
    ll.max_modules = std::max<size_t>(1000, 20 * limits.max_internodes);
    ll.max_work = limits.max_lsystem_work ? limits.max_lsystem_work
                                          : 64 * ll.max_modules;  // rewriting work: 64 units per allowed module (docs/spec.md)
    lsystem::TurtleLimits tl;
    tl.max_internodes = limits.max_internodes;
    if (!budget) {
        const lsystem::ModuleString str = lsystem::derive(sys, int(iterations), seed, ll, "/lsystem/iterations");
        return lsystem::interpret(str, tp, tl, "/lsystem");
    }
    const std::shared_ptr<const ParseBudget::Derivation> d = derivation(*budget, v, sys, int(iterations), seed, ll);
    charge(*budget, kTurtleWorkPerModule * d->modules.size(), "/lsystem",
           "drawing " + std::to_string(d->modules.size()) + " turtle modules");
    std::vector<lsystem::TurtleInternode> drawn = lsystem::interpret(d->modules, tp, tl, "/lsystem", &d->positions);
    // What follows is per internode (validation, the model's checks, the skeleton hash):
    // charged as an explicit skeleton's internodes are.
    charge(*budget, kDrawnWorkPerInternode * drawn.size(), "/lsystem",
           "a skeleton of " + std::to_string(drawn.size()) + " drawn internodes");
    return drawn;
}

// The spec's internodes of the turtle's, each within the coordinate limit.
std::vector<Internode> spec_internodes(const std::vector<lsystem::TurtleInternode>& drawn, const Limits& limits) {
    std::vector<Internode> out;
    out.reserve(drawn.size());
    for (const auto& d : drawn) {
        Internode n;
        n.id = d.id;
        if (d.parent >= 0) n.parent = d.parent;
        n.start = d.start;
        n.end = d.end;
        n.base_radius = d.base_radius;
        n.tip_radius = d.tip_radius;
        for (double c : {n.start[0], n.start[1], n.start[2], n.end[0], n.end[1], n.end[2]})
            if (std::fabs(c) > limits.max_coordinate)
                too_large("/lsystem", "the turtle's skeleton reaches |coordinate| " + num(c) + " beyond the limit " +
                                          num(limits.max_coordinate));
        out.push_back(n);
    }
    return out;
}

}  // namespace

// "lsystem": {"axiom", "productions": [text or {predecessor, condition, successor,
// probability}], "iterations", "defines", "seed", "ignore", "turtle": {step, angle, width}}
// (docs/spec.md). Errors name the offending member; the string and internode limits are
// checked while expanding, before anything large is built.
std::vector<Internode> internodes_from_lsystem(const json& v, const Limits& limits, ParseBudget* budget) {
    const Ptr doc_root, ptr(doc_root, "lsystem");
    check_object(v, ptr, fields_of("/lsystem"), "lsystem");
    const lsystem::Source src = lsystem_source(v, ptr);
    const int64_t iterations =
        get_integer(require(v, ptr, "iterations", "lsystem"), Ptr(ptr, "iterations"), 0, 64, "[0, 64]");
    uint64_t seed = 1;
    if (const json* sd = find(v, "seed"))
        seed = uint64_t(get_integer(*sd, Ptr(ptr, "seed"), 0, std::numeric_limits<int64_t>::max(), "[0, 2^63 - 1]"));
    TurtleOptions turtle;
    if (const json* t = find(v, "turtle")) turtle = turtle_options(*t, Ptr(ptr, "turtle"));
    const lsystem::LSystem sys = lsystem::compile(src);
    std::vector<lsystem::TurtleInternode> drawn = draw(v, sys, iterations, seed, turtle.tp, limits, budget);
    if (turtle.pipe) lsystem::pipe_model(drawn, turtle.pipe_exponent, "/lsystem/turtle/pipe_exponent");
    if (drawn.empty()) invalid("/lsystem", "the L-system draws no internode (no F after " + std::to_string(iterations) + " iterations)");
    return spec_internodes(drawn, limits);
}

namespace {

// Objects merge member by member (recursively); any other value replaces the base.
void merge_over(json& base, const json& over) {
    if (!base.is_object() || !over.is_object()) {
        base = over;
        return;
    }
    for (const auto& [k, v] : over.items()) {
        auto it = base.find(k);
        if (it == base.end()) base[k] = v;
        else merge_over(*it, v);
    }
}

}  // namespace

json resolve_species(const json& doc) {
    const Ptr root;
    const json* sp = doc.is_object() ? find(doc, "species") : nullptr;
    if (!sp) {
        if (doc.is_object() && find(doc, "seed"))
            invalid("/seed", "a top-level \"seed\" goes with \"species\"; an L-system takes \"lsystem\": {\"seed\": ...}");
        return doc;
    }
    const std::string& name = get_string(*sp, Ptr(root, "species"));
    const species::Species* s = species::find(name);
    if (!s) invalid("/species", "unknown species " + quote_str(name) + "; known species: " + species::names());
    json out = doc;
    out.erase("species");
    out.erase("seed");
    const json* user_ls = find(doc, "lsystem");
    if (find(doc, "skeleton")) {
        if (find(doc, "seed"))
            invalid("/seed", "the seed drives the species' L-system, but this request gives its own skeleton");
    } else {
        json ls = s->lsystem;
        if (user_ls) merge_over(ls, *user_ls);
        if (const json* seed = find(doc, "seed")) {
            get_integer(*seed, Ptr(root, "seed"), 0, std::numeric_limits<int64_t>::max(), "[0, 2^63 - 1]");
            if (user_ls && user_ls->is_object() && find(*user_ls, "seed"))
                invalid("/seed", "give the seed once: either \"seed\" or \"lsystem\": {\"seed\"}");
            if (ls.is_object()) ls["seed"] = *seed;
        }
        out["lsystem"] = std::move(ls);
    }
    json model = s->model;
    if (const json* m = find(doc, "model")) {
        const json* t = m->is_object() ? find(*m, "type") : nullptr;
        if (t && *t != s->model.value("type", json("blobtree"))) model = *m;
        else merge_over(model, *m);
    }
    if (model.is_object() && model.value("type", json("blobtree")) == "cone-blend" && !model.contains("division"))
        model["division"] = division_name(s->division);
    out["model"] = std::move(model);
    json mesh = s->mesh;
    if (const json* m = find(doc, "mesh")) merge_over(mesh, *m);
    out["mesh"] = std::move(mesh);
    return out;
}

namespace {

TreeSpec parse_resolved(const json& doc, const Limits& limits, ParseBudget* budget);

}  // namespace

TreeSpec parse(const json& doc, const Limits& limits, ParseBudget* budget) {
    check_object(doc, Ptr(), fields_of(""), "the document");
    const bool preset = find(doc, "species") || find(doc, "seed");
    TreeSpec spec = preset ? parse_resolved(resolve_species(doc), limits, budget) : parse_resolved(doc, limits, budget);
    const species::Species* s = nullptr;
    if (const json* v = find(doc, "species")) {
        s = species::find(v->get_ref<const std::string&>());
        spec.species = SpeciesRef{s->name, s->division, s->bark};
    }
    // "foliage" defaults to the species' leaves (none for a bare skeleton or L-system).
    const species::Foliage& leaves = s ? s->foliage : generic_foliage();
    const json* f = find(doc, "foliage");
    spec.foliage = f ? parse_foliage(*f, "/foliage", leaves) : default_foliage(leaves);
    return spec;
}

namespace {

// Top-level "version", "format" and "compression".
void parse_top_level(const json& doc, TreeSpec& spec) {
    const Ptr root;
    if (const json* v = find(doc, "version")) {
        int64_t ver = get_integer(*v, Ptr(root, "version"), std::numeric_limits<int64_t>::min(),
                                  std::numeric_limits<int64_t>::max(), "[-2^63, 2^63 - 1]");
        if (ver != kSpecVersion)
            invalid("/version", "unsupported spec version " + std::to_string(ver) + "; this server implements version 1");
    }
    if (const json* v = find(doc, "format")) {
        const std::string& s = get_string(*v, Ptr(root, "format"));
        for (OutputFormat f : {OutputFormat::glb, OutputFormat::drc, OutputFormat::vdb, OutputFormat::png})
            if (s == output_format_name(f)) spec.format = f;
        if (!spec.format)
            invalid("/format", "unknown format " + quote_str(s) + "; expected \"glb\", \"drc\", \"vdb\" or \"png\"");
    }
    if (const json* v = find(doc, "compression")) {
        const std::string& s = get_string(*v, Ptr(root, "compression"));
        if (s == "draco") spec.compression = Compression::draco;
        else if (s == "meshopt") spec.compression = Compression::meshopt;
        else invalid("/compression", "unknown compression " + quote_str(s) + "; expected \"draco\" or \"meshopt\"");
        if (spec.compression == Compression::meshopt && spec.format == OutputFormat::drc)
            invalid("/compression", "\"meshopt\" compresses a glb; a drc is Draco by definition (give \"format\": \"glb\")");
    }
}

// The option objects "model", "mesh", "draco", "volume" and "flow".
void parse_options(const json& doc, TreeSpec& spec) {
    if (const json* v = find(doc, "model")) spec.model = parse_model(*v);
    if (const json* v = find(doc, "mesh")) spec.mesh = parse_mesh(*v);
    if (const json* v = find(doc, "draco")) spec.draco = parse_draco(*v);
    if (const json* v = find(doc, "volume")) spec.volume = parse_volume(*v);
    if (const json* v = find(doc, "flow")) spec.flow = parse_flow(*v);
}

// An explicit "skeleton": cheap structural checks and the count limit (and the batch's
// charge) before touching any internode, then the options, then the internodes in array
// order.
void parse_skeleton(const json& doc, const Limits& limits, ParseBudget* budget, TreeSpec& spec) {
    const Ptr root, p_skel(root, "skeleton");
    const json& skel = require(doc, root, "skeleton", "the document (or \"lsystem\")");
    check_object(skel, p_skel, fields_of("/skeleton"), "skeleton");
    const json& arr = require(skel, p_skel, "internodes", "skeleton");
    if (!arr.is_array()) invalid("/skeleton/internodes", "must be an array of internodes, got " + kind_of(arr));
    if (arr.size() > limits.max_internodes)
        too_large("/skeleton/internodes", std::to_string(arr.size()) + " internodes exceed the limit of " +
                                              std::to_string(limits.max_internodes));
    if (arr.empty()) invalid("/skeleton/internodes", "a skeleton needs at least one internode (the root)");
    if (budget)
        charge(*budget, kSkeletonWorkPerInternode * arr.size(), "/skeleton/internodes",
               "a skeleton of " + std::to_string(arr.size()) + " internodes");
    parse_options(doc, spec);
    spec.internodes.reserve(arr.size());
    for (size_t i = 0; i < arr.size(); ++i) spec.internodes.push_back(parse_internode(arr[i], i, limits));
}

// "material": see spec.hpp. Bark maps need texture coordinates: "uv": "flow" unless the
// request names its own ("none" is a 422), with flow's default of the dense mesh.
void parse_material(const json& v, const json& doc, TreeSpec& spec) {
    Material& m = spec.material;
    const Ptr root, mp(root, "material");
    check_object(v, mp, fields_of("/material"), "material");
    if (const json* t = find(v, "type")) {
        const std::string& s = get_string(*t, Ptr(mp, "type"));
        if (s == "plain") m.type = MaterialType::plain;
        else if (s == "bark") m.type = MaterialType::bark;
        else invalid("/material/type", "unknown material type " + quote_str(s) + "; expected \"plain\" or \"bark\"");
    }
    if (const json* r = find(v, "resolution")) {
        m.resolution = int(get_integer(*r, Ptr(mp, "resolution"), 16, 2048, "[16, 2048]"));
        if (m.resolution & (m.resolution - 1))
            invalid("/material/resolution", "must be a power of two (16, 32, ... 2048), got " + std::to_string(m.resolution));
    }
    if (const json* a = find(v, "age")) {
        const double d = get_number(*a, Ptr(mp, "age"));
        if (!(d >= 0 && d <= 1)) invalid("/material/age", "must be in [0, 1], got " + num(d));
        m.age = d;
    }
    const json* ridges = find(v, "ridges");
    if (ridges) {
        const double d = get_number(*ridges, Ptr(mp, "ridges"));
        if (!(d >= 0 && d <= 1)) invalid("/material/ridges", "must be in [0, 1], got " + num(d));
        m.ridges = d;
    }
    if (m.type != MaterialType::bark) {
        if (m.ridges > 0)
            invalid("/material/ridges", "ridges darken the bark maps; they need \"type\": \"bark\"");
        return;
    }
    if (!ridges) m.ridges = kDefaultRidges;
    const json* mesh = find(doc, "mesh");
    const bool uv_given = mesh && mesh->is_object() && mesh->contains("uv");
    if (!uv_given) {
        spec.mesh.uv = Uv::flow;
        if (!mesh || !mesh->is_object() || (!mesh->contains("max_error") && !mesh->contains("max_triangles")))
            spec.mesh.max_error = 0;  // flow's dense mesh (parse_mesh's rule)
    } else if (spec.mesh.uv == Uv::none) {
        invalid("/material/type", "\"bark\" maps need texture coordinates; \"mesh\": {\"uv\": \"none\"} has none");
    }
}

// "impostor": true (the defaults), false, or {"views", "resolution"} (which enables it).
Impostor parse_impostor(const json& v) {
    const Ptr root, ptr(root, "impostor");
    Impostor o;
    if (v.is_boolean()) {
        o.enabled = v.get<bool>();
        return o;
    }
    if (!v.is_object()) invalid(ptr, "must be a boolean or an object {\"views\", \"resolution\"}, got " + kind_of(v));
    check_object(v, ptr, fields_of("/impostor"), "impostor");
    o.enabled = true;
    if (const json* x = find(v, "views")) o.views = int(get_integer(*x, Ptr(ptr, "views"), 2, 32, "[2, 32]"));
    if (const json* x = find(v, "resolution")) {
        o.resolution = int(get_integer(*x, Ptr(ptr, "resolution"), 16, 512, "[16, 512]"));
        if (o.resolution & (o.resolution - 1))
            invalid(Ptr(ptr, "resolution"), "resolution must be a power of two, got " + std::to_string(o.resolution));
    }
    if (o.atlas() > kMaxImpostorAtlas)
        too_large(Ptr(ptr, find(v, "resolution") ? "resolution" : "views"),
                  "the atlas would be " + std::to_string(o.atlas()) + " px square (views " + std::to_string(o.views) +
                      " x resolution " + std::to_string(o.resolution) + "); at most " +
                      std::to_string(kMaxImpostorAtlas));
    return o;
}

// "lod", "preview", "bark", "thumbnail" and "impostor" (levels of detail only of the
// implicit surface).
void parse_outputs(const json& doc, TreeSpec& spec) {
    if (const json* v = find(doc, "impostor")) spec.impostor = parse_impostor(*v);
    if (const json* v = find(doc, "lod")) {
        if (v->is_string()) {
            if (*v != "auto")
                invalid("/lod", "must be \"auto\" or an array of levels, got the string \"" + v->get<std::string>() + "\"");
            spec.lod_auto = true;
        } else {
            spec.lod = parse_lod(*v, spec.mesh);
        }
    }
    if (const json* v = find(doc, "preview")) spec.preview = parse_preview(*v);
    if (const json* v = find(doc, "bark")) spec.bark = parse_bark(*v);
    if (spec.bark.surface != BarkSurface::implicit && spec.wants_lod())
        invalid("/lod", "levels of detail are made from the implicit surface; with \"bark\" give \"surface\": \"implicit\"");
    if (const json* v = find(doc, "thumbnail")) {
        if (!v->is_boolean()) invalid("/thumbnail", "must be a boolean, got " + kind_of(*v));
        spec.thumbnail = v->get<bool>();
    }
    if (const json* v = find(doc, "material")) parse_material(*v, doc, spec);
}

// Per-internode options apply to the blobtree model only.
void check_organs_apply(const TreeSpec& spec) {
    if (spec.model.type == ModelType::blobtree) return;
    for (size_t i = 0; i < spec.internodes.size(); ++i)
        if (spec.internodes[i].organ.any()) {
            const Organ& o = spec.internodes[i].organ;
            const char* k = o.junction ? "junction" : o.pruned_at >= 0 ? "pruned" : o.scar ? "scar" : "bend";
            invalid(node_ptr(i) + "/" + k, std::string("\"") + k + "\" on an internode applies to model type \"blobtree\", not \"" +
                                               model_type_name(spec.model.type) + "\"");
        }
}

// The skeleton's geometry: no internode of zero length, a valid graph (check_graph), and
// every child starting on its parent's axis segment.
void check_geometry(const std::vector<Internode>& nodes) {
    const double scale = coordinate_scale(nodes);
    const double min_len = min_internode_length(scale);
    for (size_t i = 0; i < nodes.size(); ++i) {
        double L = distance(nodes[i].start, nodes[i].end);
        if (L <= min_len)
            invalid(node_ptr(i) + "/end", "internode id " + id_str(nodes[i].id) + " has zero length (|end - start| = " +
                                              num(L) + " <= " + num(min_len) + ")");
    }

    check_graph(nodes);

    std::unordered_map<int64_t, size_t> index;
    index.reserve(nodes.size());
    for (size_t i = 0; i < nodes.size(); ++i) index.emplace(nodes[i].id, i);
    for (size_t i = 0; i < nodes.size(); ++i) {
        if (!nodes[i].parent) continue;
        const Internode& p = nodes[index.at(*nodes[i].parent)];
        double d = segment_distance(nodes[i].start, p.start, p.end);
        double tol = attach_tolerance(scale, p.base_radius);
        if (d > tol)
            invalid(node_ptr(i) + "/start", "internode id " + id_str(nodes[i].id) + " starts " + num(d) +
                                                " away from the axis of its parent id " + id_str(p.id) +
                                                " (tolerance " + num(tol) + "); a child must start on its parent");
    }
}

// Work limits at the mesh's voxel size: the bounding box's extent per axis and the
// estimated voxels.
void check_work_limits(const std::vector<Internode>& nodes, double h, const Limits& limits) {
    Vec3 lo, hi;
    radius_bounds(nodes, lo, hi);
    static const char* axis[3] = {"x", "y", "z"};
    for (int k = 0; k < 3; ++k) {
        double cells = (hi[k] - lo[k]) / h;
        if (!(cells <= limits.max_grid_extent_voxels))
            too_large("/mesh/voxel_size", "the bounding box spans " + num(cells) + " voxels along " + axis[k] +
                                              " at voxel_size " + num(h) + "; the limit is " +
                                              num(limits.max_grid_extent_voxels) + " per axis");
    }
    double est = estimate_voxels(nodes, h);
    if (!(est <= limits.max_estimated_voxels))
        too_large("/mesh/voxel_size", "estimated " + num(std::round(est)) + " voxels at voxel_size " + num(h) +
                                          " exceed the limit of " + num(limits.max_estimated_voxels) +
                                          "; use a larger voxel_size");
}

TreeSpec parse_resolved(const json& doc, const Limits& limits, ParseBudget* budget) {
    check_object(doc, Ptr(), fields_of(""), "the document");
    TreeSpec spec;
    parse_top_level(doc, spec);

    // An L-system instead of a skeleton: expanded and interpreted by the turtle here, so
    // that everything after (validation, limits, hashing) sees an ordinary skeleton.
    const json* lsys = find(doc, "lsystem");
    if (lsys && find(doc, "skeleton"))
        invalid("/lsystem", "give either \"skeleton\" or \"lsystem\", not both");
    if (lsys) {
        parse_options(doc, spec);
        spec.internodes = internodes_from_lsystem(*lsys, limits, budget);
    } else {
        parse_skeleton(doc, limits, budget, spec);
    }
    parse_outputs(doc, spec);
    check_organs_apply(spec);
    check_geometry(spec.internodes);
    check_work_limits(spec.internodes, spec.mesh.voxel_size, limits);
    // Texture coordinates the model cannot give.
    if (spec.mesh.uv == Uv::blend && spec.model.type == ModelType::cone_blend && find(doc, "mesh") && find(*find(doc, "mesh"), "uv"))
        invalid("/mesh/uv", "blended texture coordinates come with the blobtree model; use \"flow\" for cone-blend");
    if (spec.volume.uv && spec.model.type == ModelType::cone_blend)
        invalid("/volume/uv", "texture coordinates come with the blobtree model; cone-blend programs carry none");
    return spec;
}

}  // namespace

json parse_document(std::string_view text, size_t max_depth) {
    DomBuilder builder(max_depth);
    json::sax_parse(text.begin(), text.end(), &builder);
    return std::move(builder.root);
}

// Bounded: a species document is copied and merged recursively (resolve_species), and an
// unbounded "model" of 50,000 nested arrays overflowed the stack there (seen while writing fuzz_spec;
// tests/fuzz/regressions/spec/species-deep-nesting.json).
TreeSpec parse_text(std::string_view text, const Limits& limits) {
    return parse(parse_document(text, kMaxTextDepth), limits);
}

}  // namespace cambium::spec

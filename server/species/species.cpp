#include "species/species.hpp"

#include <stdexcept>

namespace cambium::species {
namespace embedded {
extern const unsigned char presets_data[];
extern const unsigned long presets_size;
extern const char* const presets_sha256;
}  // namespace embedded

namespace {

std::string text(const nlohmann::json& e, const char* key, const std::string& where) {
    const auto it = e.find(key);
    if (it == e.end() || !it->is_string() || it->get_ref<const std::string&>().empty())
        throw std::logic_error("proto/species.json: " + where + " needs a non-empty string \"" + key + "\"");
    return it->get<std::string>();
}

nlohmann::json object(const nlohmann::json& e, const char* key, const std::string& where) {
    const auto it = e.find(key);
    if (it == e.end() || !it->is_object())
        throw std::logic_error("proto/species.json: " + where + " needs an object \"" + key + "\"");
    return *it;
}

struct Table {
    nlohmann::json doc;
    std::vector<Species> list;
    Table() {
        doc = nlohmann::json::parse(std::string_view(reinterpret_cast<const char*>(embedded::presets_data),
                                                     size_t(embedded::presets_size)));
        const auto arr = doc.find("species");
        if (!doc.is_object() || arr == doc.end() || !arr->is_array() || arr->empty())
            throw std::logic_error("proto/species.json: needs a non-empty array \"species\"");
        for (size_t i = 0; i < arr->size(); ++i) {
            const nlohmann::json& e = (*arr)[i];
            const std::string where = "species[" + std::to_string(i) + "]";
            if (!e.is_object()) throw std::logic_error("proto/species.json: " + where + " is not an object");
            Species s;
            s.name = text(e, "name", where);
            s.common_name = text(e, "common_name", where);
            s.scientific_name = text(e, "scientific_name", where);
            s.habit = text(e, "habit", where);
            const std::string division = text(e, "division", where);
            const std::string bark = text(e, "bark", where);
            if (division == division_name(Division::angiosperm)) s.division = Division::angiosperm;
            else if (division == division_name(Division::gymnosperm)) s.division = Division::gymnosperm;
            else throw std::logic_error("proto/species.json: " + s.name + ": division must be angiosperm or gymnosperm");
            if (bark == bark_type_name(BarkType::spotted)) s.bark = BarkType::spotted;
            else if (bark == bark_type_name(BarkType::ribbon)) s.bark = BarkType::ribbon;
            else throw std::logic_error("proto/species.json: " + s.name + ": bark must be spotted or ribbon");
            s.lsystem = object(e, "lsystem", s.name);
            s.model = object(e, "model", s.name);
            s.mesh = object(e, "mesh", s.name);
            s.foliage = parse_foliage(object(e, "foliage", s.name), s.name);
            if (s.lsystem.contains("seed"))
                throw std::logic_error("proto/species.json: " + s.name + ": the seed belongs to the request");
            for (const Species& o : list)
                if (o.name == s.name) throw std::logic_error("proto/species.json: duplicate name " + s.name);
            list.push_back(std::move(s));
        }
    }
};

const Table& table() {
    static const Table t;
    return t;
}

}  // namespace

const char* division_name(Division d) {
    switch (d) {
        case Division::angiosperm: return "angiosperm";
        case Division::gymnosperm: return "gymnosperm";
    }
    return "angiosperm";  // unreachable: every enumerator is listed
}

const char* bark_type_name(BarkType b) {
    switch (b) {
        case BarkType::spotted: return "spotted";
        case BarkType::ribbon: return "ribbon";
    }
    return "spotted";  // unreachable: every enumerator is listed
}

const std::vector<Species>& all() { return table().list; }

const Species* find(std::string_view name) {
    for (const Species& s : all())
        if (s.name == name) return &s;
    return nullptr;
}

std::string names() {
    std::string out;
    for (const Species& s : all()) out += (out.empty() ? "" : ", ") + s.name;
    return out;
}

const nlohmann::json& document() { return table().doc; }

std::string_view sha256() { return embedded::presets_sha256; }

}  // namespace cambium::species

#include "http/json_body.hpp"

#include <vector>

#include "spec/spec.hpp"

namespace cambium::http {

using nlohmann::json;

namespace {

std::string quote(const std::string& s) { return json(s).dump(); }

// A DOM builder over nlohmann's SAX interface that knows the JSON pointer of the value
// being read, so duplicate keys, overflowing numbers and excessive nesting are reported
// at their pointer (the same rules as spec::parse_text, plus the depth bound).
class Builder : public nlohmann::json_sax<json> {
public:
    json root;

    bool null() override { value(nullptr); return true; }
    bool boolean(bool v) override { value(v); return true; }
    bool number_integer(number_integer_t v) override { value(v); return true; }
    bool number_unsigned(number_unsigned_t v) override { value(v); return true; }
    bool number_float(number_float_t v, const string_t&) override { value(v); return true; }
    bool string(string_t& v) override { value(std::move(v)); return true; }
    bool binary(binary_t& v) override { value(std::move(v)); return true; }
    bool start_object(std::size_t) override { open(value(json::value_t::object)); return true; }
    bool key(string_t& k) override {
        json& obj = *stack_.back();
        keys_.back() = k;
        if (obj.contains(k))
            throw Problem(422, "invalid-spec", "Invalid tree spec", "duplicate key " + quote(k) + " in an object",
                          pointer(false));
        element_ = &obj[k];
        return true;
    }
    bool end_object() override { close(); return true; }
    bool start_array(std::size_t) override { open(value(json::value_t::array)); return true; }
    bool end_array() override { close(); return true; }
    bool parse_error(std::size_t position, const std::string&, const json::exception& ex) override {
        if (ex.id == 406)  // a number literal that overflows a double: valid JSON, not finite
            throw Problem(422, "invalid-spec", "Invalid tree spec",
                          "must be a finite number; the literal overflows a double", pointer(true));
        std::string what = ex.what();
        if (const size_t colon = what.find("syntax error"); colon != std::string::npos) what = what.substr(colon);
        const size_t offset = position > 0 ? position - 1 : 0;
        throw Problem(400, "malformed-json", "Malformed JSON",
                      "malformed JSON at byte offset " + std::to_string(offset) + ": " + what, "");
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
    void open(json* c) {
        if (stack_.size() >= kMaxDepth)
            throw Problem(422, "invalid-request", "Invalid request",
                          "JSON nesting deeper than " + std::to_string(kMaxDepth) + " levels", pointer(false));
        stack_.push_back(c);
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
            const bool top = d + 1 == stack_.size();
            if (c.is_array()) p += "/" + std::to_string(top && next ? c.size() : c.size() - 1);
            else p += "/" + spec::escape_pointer_token(keys_[d]);
        }
        return p;
    }

    std::vector<json*> stack_;
    std::vector<std::string> keys_;
    json* element_ = nullptr;
};

}  // namespace

json parse_body(std::string_view text) {
    Builder b;
    json::sax_parse(text.begin(), text.end(), &b);
    return std::move(b.root);
}

json problem_json(const Problem& p, bool with_pointer) {
    json j = {{"type", "https://cambium.dev/problems/" + p.type},
              {"title", p.title},
              {"status", p.status},
              {"detail", p.detail}};
    if (with_pointer) j["pointer"] = p.pointer;
    return j;
}

}  // namespace cambium::http

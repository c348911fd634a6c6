#include "http/negotiate.hpp"

#include <algorithm>
#include <cstdlib>

#include "core/text.hpp"

namespace cambium::http {

// "application/json", "application/json; charset=utf-8", "application/spec+json".
bool is_json_type(const std::string& content_type) {
    std::string t = lower(trim(content_type.substr(0, content_type.find(';'))));
    if (t == "application/json") return true;
    // A structured-syntax suffix needs a subtype name before it (RFC 6838 4.2.8).
    const size_t prefix = sizeof "application/" - 1, suffix = sizeof "+json" - 1;
    return t.rfind("application/", 0) == 0 && t.size() > prefix + suffix && t.compare(t.size() - suffix, suffix, "+json") == 0;
}

std::vector<MediaRange> parse_accept(const std::string& header) {
    std::vector<MediaRange> out;
    for (const std::string& item : split(header, ',')) {
        if (item.empty()) continue;
        const auto parts = split(item, ';');
        MediaRange m;
        m.type = lower(parts[0]);
        for (size_t i = 1; i < parts.size(); ++i) {
            const std::string p = lower(parts[i]);
            if (p.rfind("q=", 0) == 0) {
                char* end = nullptr;
                const double q = std::strtod(p.c_str() + 2, &end);
                m.q = (end && *end == 0 && q >= 0 && q <= 1) ? q : 0;
            }
        }
        out.push_back(m);
    }
    return out;
}
double quality(const std::vector<MediaRange>& accept, const std::string& type) {
    int best = 0;
    double q = 0;
    const std::string major = type.substr(0, type.find('/'));
    for (const MediaRange& m : accept) {
        int spec = 0;
        if (m.type == type) spec = 3;
        else if (m.type == major + "/*") spec = 2;
        else if (m.type == "*/*") spec = 1;
        if (spec > best) {
            best = spec;
            q = m.q;
        }
    }
    return q;
}

namespace {

bool parse_u64(std::string_view s, uint64_t& v) {
    if (s.empty() || s.size() > 19) return false;
    v = 0;
    for (char c : s) {
        if (c < '0' || c > '9') return false;
        v = v * 10 + uint64_t(c - '0');
    }
    return true;
}
}  // namespace

ByteRange parse_range(const std::string& header, uint64_t size) {
    ByteRange r;
    const std::string h = trim(header);
    if (h.size() < 6 || lower(h.substr(0, 6)) != "bytes=") return r;
    const auto specs = split(std::string_view(h).substr(6), ',');
    size_t n = 0;
    for (const auto& s : specs) n += !s.empty();
    if (n != 1) return r;  // multi-range: the whole body
    std::string spec;
    for (const auto& s : specs)
        if (!s.empty()) spec = s;
    const size_t dash = spec.find('-');
    if (dash == std::string::npos) return r;
    const std::string a = trim(spec.substr(0, dash)), b = trim(spec.substr(dash + 1));
    uint64_t x = 0, y = 0;
    if (a.empty()) {  // suffix: the last y bytes
        if (!parse_u64(b, y)) return r;
        if (y == 0 || size == 0) {
            r.kind = ByteRange::unsatisfiable;
            return r;
        }
        r.kind = ByteRange::single;
        r.first = size - std::min(y, size);
        r.last = size - 1;
        return r;
    }
    if (!parse_u64(a, x)) return r;
    if (b.empty()) y = UINT64_MAX;
    else if (!parse_u64(b, y) || y < x) return r;
    if (x >= size) {
        r.kind = ByteRange::unsatisfiable;
        return r;
    }
    r.kind = ByteRange::single;
    r.first = x;
    r.last = std::min(y, size - 1);
    return r;
}

// If-None-Match (weak comparison, RFC 9110 13.1.2).
bool etag_matches(const std::string& header, const std::string& etag) {
    for (std::string t : split(header, ',')) {
        if (t == "*") return true;
        if (t.rfind("W/", 0) == 0) t = t.substr(2);
        if (t == etag) return true;
    }
    return false;
}

// Accept-Encoding (RFC 9110 12.5.3) takes gzip: "gzip" / "x-gzip" with q > 0, or "*" with
// q > 0 when gzip is not named.
bool accepts_gzip(const std::string& header) {
    bool star = false, named = false, gzip = false;
    for (const std::string& part : split(header, ',')) {
        const size_t semi = part.find(';');
        std::string coding = part.substr(0, semi);
        while (!coding.empty() && (coding.back() == ' ' || coding.back() == '\t')) coding.pop_back();
        while (!coding.empty() && (coding.front() == ' ' || coding.front() == '\t')) coding.erase(0, 1);
        for (char& c : coding) c = char(std::tolower(static_cast<unsigned char>(c)));
        double q = 1;
        if (semi != std::string::npos) {
            const std::string params = part.substr(semi + 1);
            const size_t at = params.find("q=");
            if (at != std::string::npos) q = std::strtod(params.c_str() + at + 2, nullptr);
        }
        if (coding == "gzip" || coding == "x-gzip") named = true, gzip = gzip || q > 0;
        else if (coding == "*") star = q > 0;
    }
    return named ? gzip : star;
}

uint64_t declared_length(const std::string& cl) {
    if (cl.empty() || cl.size() > 19) return cl.size() > 19 ? UINT64_MAX : 0;
    uint64_t v = 0;
    for (char c : cl) {
        if (c < '0' || c > '9') return 0;
        v = v * 10 + uint64_t(c - '0');
    }
    return v;
}

}  // namespace cambium::http

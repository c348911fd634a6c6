// Small text helpers shared by the layers that parse headers, flags and names.
#pragma once
#include <cctype>
#include <string>
#include <string_view>
#include <vector>

namespace cambium {

// ASCII lower case.
inline std::string lower(std::string s) {
    for (char& c : s) c = char(std::tolower(static_cast<unsigned char>(c)));
    return s;
}

// Without leading and trailing white space (spaces, tabs, CR, LF, VT, FF).
inline std::string trim(std::string_view s) {
    size_t a = 0, b = s.size();
    while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
    while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
    return std::string(s.substr(a, b - a));
}

// Equality that takes the same time wherever the strings differ (tokens, MACs); strings
// of different lengths are unequal at once (callers compare fixed-length digests).
inline bool constant_time_equal(std::string_view a, std::string_view b) {
    if (a.size() != b.size()) return false;
    unsigned char diff = 0;
    for (size_t i = 0; i < a.size(); ++i) diff |= static_cast<unsigned char>(a[i] ^ b[i]);
    return diff == 0;
}

// The parts between `sep`, each trimmed; an empty string gives one empty part.
inline std::vector<std::string> split(std::string_view s, char sep) {
    std::vector<std::string> out;
    size_t a = 0;
    for (;;) {
        const size_t b = s.find(sep, a);
        out.push_back(trim(s.substr(a, b == std::string_view::npos ? std::string_view::npos : b - a)));
        if (b == std::string_view::npos) break;
        a = b + 1;
    }
    return out;
}

}  // namespace cambium

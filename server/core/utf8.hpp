// UTF-8 hygiene for text that ends up in problem documents: nlohmann::json::dump()
// throws on invalid UTF-8 (type_error 316), so every layer that copies caller bytes
// into a Problem detail or pointer passes them through sanitize_utf8 first.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace cambium {

// Replaces each invalid UTF-8 sequence (stray continuation bytes, truncated sequences,
// overlong forms, surrogates, values beyond U+10FFFF) by U+FFFD; valid text is unchanged.
inline std::string sanitize_utf8(std::string_view s) {
    std::string out;
    out.reserve(s.size());
    const auto* p = reinterpret_cast<const unsigned char*>(s.data());
    const size_t n = s.size();
    size_t i = 0;
    while (i < n) {
        unsigned char c = p[i];
        size_t len = 0;
        uint32_t cp = 0;
        if (c < 0x80) { out.push_back(char(c)); ++i; continue; }
        if ((c & 0xE0) == 0xC0) { len = 2; cp = c & 0x1F; }
        else if ((c & 0xF0) == 0xE0) { len = 3; cp = c & 0x0F; }
        else if ((c & 0xF8) == 0xF0) { len = 4; cp = c & 0x07; }
        bool ok = len != 0 && i + len <= n;
        for (size_t k = 1; ok && k < len; ++k) {
            if ((p[i + k] & 0xC0) != 0x80) ok = false;
            else cp = (cp << 6) | (p[i + k] & 0x3F);
        }
        if (ok) {
            // Reject overlong forms, surrogates and values beyond U+10FFFF.
            if ((len == 2 && cp < 0x80) || (len == 3 && cp < 0x800) || (len == 4 && cp < 0x10000) ||
                (cp >= 0xD800 && cp <= 0xDFFF) || cp > 0x10FFFF)
                ok = false;
        }
        if (ok) {
            out.append(s.substr(i, len));
            i += len;
        } else {
            out += "\xEF\xBF\xBD";
            ++i;
        }
    }
    return out;
}

}  // namespace cambium

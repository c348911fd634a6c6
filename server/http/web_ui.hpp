#pragma once
// The web viewer (client/web): static files bundled by esbuild at build time and embedded
// in cambiumd (cmake/embed_web.py), served at / (index.html) and /ui/... (docs/http.md).
#include <string_view>

namespace cambium::http {

struct WebUiFile {
    const char* path;    // URL path: "/" for index.html, "/ui/..." for the rest
    const char* type;    // Content-Type
    const char* sha256;  // of the bytes: the ETag
    const char* data;
    unsigned long size;
};

// Paths the viewer owns: "/" and everything under "/ui/".
bool is_web_ui_path(std::string_view path);
// The embedded file at a URL path, or nullptr.
const WebUiFile* find_web_ui_file(std::string_view path);
// Empty when the viewer is embedded; otherwise why it is not (npm missing, turned off).
std::string_view web_ui_not_built();

// The page's Content-Security-Policy: everything from this origin; WebAssembly (the Draco
// decoder) compiled in workers made from blob: URLs (DRACOLoader's), no inline script.
inline constexpr const char* kWebUiCsp =
    "default-src 'self'; script-src 'self' 'wasm-unsafe-eval'; worker-src 'self' blob:; "
    "img-src 'self' blob:; style-src 'self'; connect-src 'self'; "
    "object-src 'none'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

}  // namespace cambium::http

#include "http/web_ui.hpp"

namespace cambium::http {

namespace web_ui_embedded {
extern const WebUiFile files[];
extern const unsigned long file_count;
extern const char* const not_built;
}  // namespace web_ui_embedded

bool is_web_ui_path(std::string_view path) { return path == "/" || path.rfind("/ui/", 0) == 0; }

const WebUiFile* find_web_ui_file(std::string_view path) {
    for (unsigned long i = 0; i < web_ui_embedded::file_count; ++i)
        if (path == web_ui_embedded::files[i].path) return &web_ui_embedded::files[i];
    return nullptr;
}

std::string_view web_ui_not_built() { return web_ui_embedded::not_built; }

}  // namespace cambium::http

#include "http/respond.hpp"

#include <cstdio>

#include "core/text.hpp"
#include "http/json_body.hpp"
#include "http/negotiate.hpp"

namespace cambium::http {

using nlohmann::json;

Problem not_found(std::string detail) { return problem(404, "not-found", "Not found", std::move(detail)); }

std::string dump(const json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace); }

void send_problem(httplib::Response& res, const Problem& p, bool with_pointer) {
    res.status = p.status;
    res.set_content(dump(problem_json(p, with_pointer)), kProblem);
}

void send_json(httplib::Response& res, int status, const json& j) {
    res.status = status;
    res.set_content(dump(j), kJson);
}

// A content provider that returns false once it has written the whole body makes the
// library close the connection after this response.
void close_after(httplib::Response& res) {
    auto body = std::make_shared<std::string>(std::move(res.body));
    res.body.clear();
    std::string type = res.get_header_value("Content-Type");
    if (type.empty()) type = kProblem;
    res.headers.erase("Content-Type");
    res.set_header("Connection", "close");
    if (body->empty()) *body = "\n";
    res.set_content_provider(body->size(), type, [body](size_t off, size_t len, httplib::DataSink& sink) {
        sink.write(body->data() + off, len);
        return false;
    });
}

void stream_bytes(httplib::Response& res, std::shared_ptr<const std::vector<uint8_t>> bytes, const char* type,
                  uint64_t first, uint64_t len) {
    if (!bytes || bytes->empty()) {
        res.set_content(std::string(), type);
        return;
    }
    if (len == UINT64_MAX) len = bytes->size() - first;
    res.set_content_provider(size_t(len), type, [bytes, first](size_t off, size_t n, httplib::DataSink& sink) {
        sink.write(reinterpret_cast<const char*>(bytes->data()) + first + off, n);
        return true;
    });
}

const char* asset_type(const std::string& ext) {
    return ext == "glb" ? kGlbType : ext == "json" ? kJson : ext == "png" ? kPngType : kDrcType;
}

std::string fmt_ms(double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.3f", v);
    return b;
}

bool has_body(const httplib::Request& req) {
    if (lower(req.get_header_value("Transfer-Encoding")).find("chunked") != std::string::npos) return true;
    const std::string cl = req.get_header_value("Content-Length");
    return !cl.empty() && cl != "0";
}

uint64_t declared_length(const httplib::Request& req) {
    return declared_length(req.get_header_value("Content-Length"));
}

}  // namespace cambium::http

// CORS (Fetch standard): the allowed origins of --cors-origin ("*" for any), the headers
// every answer to an allowed origin carries, and the answers to preflight requests.
#pragma once
#include <string>
#include <vector>

#include <httplib.h>

namespace cambium::http {

class Cors {
public:
    explicit Cors(std::vector<std::string> origins);
    bool allowed(const std::string& origin) const;
    // After any answer: Access-Control-Allow-Origin, Vary and the exposed headers, for an
    // allowed Origin.
    void decorate(const httplib::Request& req, httplib::Response& res) const;
    // OPTIONS: a preflight (Origin + Access-Control-Request-Method) gets 204 with the
    // methods of `allow` or 403 for an origin not allowed; a plain OPTIONS gets 204 with
    // Allow; an unknown path ("" allow) 404.
    void preflight(const httplib::Request& req, httplib::Response& res, const std::string& allow) const;

private:
    std::vector<std::string> origins_;
    bool any_ = false;
};

}  // namespace cambium::http

// Request bodies of the POST routes: read whole, at most --max-body-bytes, whatever their
// framing, and counted against the bytes all handlers hold at once.
//
// cpp-httplib 0.11.4 bounds only Content-Length bodies; a chunked body is counted here.
// Past the limit the rest is drained (up to the same amount again) so the connection stays
// usable, or the connection is closed after the 413. A body and its JSON tree cost several
// times its size, so the sum of the bodies being handled is bounded (4 x max_body_bytes);
// past it a request gets 503 + Retry-After.
#pragma once
#include <atomic>
#include <cstdint>
#include <string>

#include <httplib.h>

#include "core/problem.hpp"
#include "http/guard.hpp"
#include "http/state.hpp"

namespace cambium::http {

// 413 for a body of `len` bytes (UINT64_MAX: unknown, only that it is too long).
Problem too_large(uint64_t len, uint64_t limit);

// The bytes one request's body holds of ServiceState::body_bytes, given back when it ends.
class BodyReservation {
public:
    explicit BodyReservation(std::atomic<uint64_t>& total) : total_(total) {}
    ~BodyReservation() { total_.fetch_sub(held_); }
    BodyReservation(const BodyReservation&) = delete;
    BodyReservation& operator=(const BodyReservation&) = delete;
    bool add(uint64_t n, uint64_t budget);  // false (nothing added) when it would pass budget
    uint64_t held() const { return held_; }

private:
    std::atomic<uint64_t>& total_;
    uint64_t held_ = 0;
};

// Reads the body into `body`; false when res has been answered (413, 400, 408, 503).
bool read_body(ServiceState& st, const GuardedServer& server, const httplib::Request& req, httplib::Response& res,
               const httplib::ContentReader& reader, std::string& body, BodyReservation& reservation);

}  // namespace cambium::http

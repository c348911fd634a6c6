// cambiumd's HTTP service: the REST API of docs/http.md and proto/openapi.json over
// cpp-httplib (the only code that includes httplib.h), the compute worker pool, the
// cache and the metrics.
//
// Contract:
//  * Service() opens the cache (throws std::runtime_error when its folder cannot be
//    created). bind() binds the listening socket and returns the port (throws
//    std::runtime_error). serve() starts the OpenCL engine build in the background
//    (/readyz answers 503 until it is done, compute requests 503 + Retry-After) and
//    serves until stop(); it returns the process exit status: 0 after stop(), 1 when
//    the engine could not be created (the reason is on stderr).
//  * stop() is thread-safe, idempotent and async-signal-unsafe (call it from a normal
//    thread, e.g. one that sigwait()s): /readyz turns 503 at once, the listener closes,
//    requests in progress finish (computes within their time budget), queued computes
//    are cancelled with 503, then serve() returns.
//  * Caller faults never produce a 5xx: every rejection is an RFC 9457
//    application/problem+json document.
#pragma once
#include <memory>
#include <string>

#include "http/options.hpp"

namespace cambium::http {

class Service {
public:
    explicit Service(ServiceOptions opt);
    ~Service();
    Service(const Service&) = delete;
    Service& operator=(const Service&) = delete;

    // With opt.listen_fd >= 0 (a socket inherited from the supervisor) bind() adopts it
    // and returns its port.
    int bind();
    int serve();
    void stop();

    // The watchdog's check (thread-safe): "" while no request compute has run longer than
    // time budget + watchdog grace, else which one has (http/watchdog.hpp).
    std::string overdue_compute() const;
    // CAMBIUM_FAULT=stall-heartbeat (a test hook): the process should stop heartbeating.
    bool fault_stall_heartbeat() const;

private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

// The embedded proto/openapi.json.
std::string_view openapi_document();

}  // namespace cambium::http

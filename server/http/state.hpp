// What the handlers of cambiumd share: the options and limits, the cache, the engines,
// the batch managers, the worker pool and its compute gate, the metrics. Service::Impl
// owns one ServiceState and wires the route table's handlers to it (service.cpp).
//
// Contract: the members are set up before the server accepts requests, except `engine`
// (null until every OpenCL engine is built; then `engines`, `batches` and `shared` are
// set, and stay until the service is destroyed). Handlers run on the server's threads
// and may use everything here concurrently.
#pragma once
#include <atomic>
#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include <httplib.h>

#include "batch/batches.hpp"
#include "batch/shared.hpp"
#include "cache/redis.hpp"
#include "cache/store.hpp"
#include "engine/engine.hpp"
#include "http/compute_gate.hpp"
#include "http/metrics.hpp"
#include "http/options.hpp"
#include "http/watchdog.hpp"
#include "http/worker_pool.hpp"

namespace cambium::http {

using Clock = std::chrono::steady_clock;

// When the request handled on this thread arrived at routing (cpp-httplib handles a
// request on one thread, from pre-routing to the logger); the time budget counts from it.
struct RequestClock {
    Clock::time_point start;
    bool active = false;
    double seconds = 0;  // routing to response, set after the response for the access log
};
RequestClock& request_clock();

struct ServiceState {
    explicit ServiceState(ServiceOptions o);

    ServiceOptions opt;
    spec::Limits limits;
    std::unique_ptr<cache::Store> store;
    Metrics metrics;
    std::unique_ptr<WorkerPool> pool;
    ComputeWatch watch;  // request computes on the workers, for the watchdog
    FaultHook fault;     // CAMBIUM_FAULT (tests only; inert unless set)
    std::unique_ptr<ComputeGate> gate;
    std::vector<std::unique_ptr<Engine>> engines;  // one per OpenCL device; [0] answers requests
    std::atomic<const Engine*> engine{nullptr};     // engines[0] once every engine is up
    std::unique_ptr<batch::BatchManager> batches;   // set before `engine`
    std::shared_ptr<cache::Redis> redis;            // --redis
    std::unique_ptr<batch::SharedBatches> shared;   // --redis: batches spread over replicas
    std::string admin_token_sha256;                 // of --admin-token-file's token; empty: none
    std::atomic<bool> stopping{false}, engine_failed{false};
    std::atomic<uint64_t> body_bytes{0};            // request bodies held by handlers (body.hpp)
    Clock::time_point started = Clock::now();

    // The limits of a request that samples no grid (POST /v1/skeletons, /v1/field): the
    // mesh's voxel estimate and grid extent do not apply to it.
    spec::Limits gridless_limits() const;
    Clock::time_point request_start() const;
    Clock::time_point deadline() const;  // request_start() + --time-budget

    // 503 problem+json with Retry-After, counted by reason.
    void send_unavailable(httplib::Response& res, Reject why, const std::string& detail, unsigned retry_s);
    // Expected seconds until a worker frees up (mean compute time x queue ahead / workers).
    unsigned retry_after_s() const;
    // The engine, or null with res set to 503 (shutting down, kernels being built).
    const Engine* engine_or_503(httplib::Response& res);

    // The cache entry of (s, fmt) made on `eng` with the service's hooks: the debug delay
    // (--debug-compute-delay-ms), the compute metrics.
    cache::Entry make_asset(const Engine& eng, const spec::TreeSpec& s, Format fmt, const std::string& key,
                            StageTimes* times, CancelCheck cancelled);
};

}  // namespace cambium::http

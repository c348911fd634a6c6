// The one compute gate of every request that computes (meshes, volumes, previews, flows,
// field queries): identical requests (the same non-empty key) join one flight (single
// flight beside the store's own, which also spans replicas); beyond --max-waiting waiters,
// or with the worker queue full, 503 with Retry-After; past the request's deadline 504,
// and a compute nobody waits for any more is cancelled at its next check; at shutdown 503.
//
// Contract: await() blocks the calling (HTTP) thread until the outcome or the deadline;
// the work runs on the worker pool. Thread-safe.
#pragma once
#include <atomic>
#include <chrono>
#include <exception>
#include <functional>
#include <future>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>

#include <httplib.h>

#include "cache/store.hpp"
#include "core/cancel.hpp"
#include "engine/engine.hpp"

namespace cambium::http {

struct ServiceState;

class ComputeGate {
public:
    // What a flight produced.
    struct Outcome {
        cache::Entry entry;
        bool computed = false;  // false: the cache had it after all
        StageTimes times;
        std::exception_ptr error;
        bool cancelled = false;  // dropped from the queue at shutdown, or abandoned
    };
    using OutcomePtr = std::shared_ptr<const Outcome>;
    // The work of a flight: fills the outcome, polling `cancelled` (true once nobody waits
    // for it) at its natural boundaries.
    using Work = std::function<void(Outcome&, const CancelCheck& cancelled)>;

    explicit ComputeGate(ServiceState& st) : st_(st) {}

    // Joins the flight of `key` (empty: a flight nobody may join), or starts one; waits
    // until `deadline`. nullptr when `res` has been answered (503, 504).
    OutcomePtr await(std::string key, std::chrono::steady_clock::time_point deadline, httplib::Response& res, Work work);

    // A mesh, volume, preview or flow of `key`: the store's single flight behind the gate.
    OutcomePtr await_asset(const std::string& key, std::shared_ptr<const spec::TreeSpec> spec, Format fmt,
                           httplib::Response& res);

    size_t waiting() const { return waiting_.load(); }

private:
    struct Flight {
        std::promise<OutcomePtr> promise;
        std::shared_future<OutcomePtr> future = promise.get_future().share();
        int waiters = 0;  // guarded by mu_
        // Set when every waiter has given up (504): the compute stops at its next
        // cancellation point (core/cancel.hpp) and frees its worker.
        std::atomic<bool> cancel{false};
    };
    void run(const std::shared_ptr<Flight>& flight, const std::string& key, const Work& work);
    void finish(const std::shared_ptr<Flight>& flight, const std::string& key, std::shared_ptr<Outcome> out);

    ServiceState& st_;
    std::mutex mu_;
    std::unordered_map<std::string, std::shared_ptr<Flight>> flights_;
    std::atomic<uint64_t> next_unshared_{0};
    std::atomic<size_t> waiting_{0};
};

}  // namespace cambium::http

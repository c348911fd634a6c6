// Prometheus metrics of cambiumd, rendered in the text exposition format 0.0.4.
//
// Contract: every observe/count call is lock-free (relaxed atomics on fixed arrays), so
// the cached asset path pays a few atomic adds. Label values come from fixed sets (route
// templates, not raw paths; status codes 100-599), so the series count is bounded
// whatever clients send. render() is consistent per counter, not across counters.
#pragma once
#include "http/routes.hpp"
#include <array>
#include <atomic>
#include <cstdint>
#include <string>

#include "batch/batches.hpp"
#include "batch/shared.hpp"
#include "cache/store.hpp"
#include "engine/engine.hpp"

namespace cambium::http {


enum class Reject : int { queue_full, too_many_waiting, not_ready, shutting_down, bodies_in_flight, count_ };

// Gauges sampled at render time.
struct Gauges {
    size_t queue_depth = 0, running = 0, waiting = 0;
    uint64_t body_bytes = 0;  // request bodies held by handlers
    bool ready = false;
    double uptime_s = 0;
    std::vector<batch::Scheduler::DeviceStats> devices;  // empty until the engines are up
    batch::BatchStats batches;
    bool has_shared = false;  // --redis: batches shared by replicas
    batch::SharedStats shared;
    bool has_remote = false;  // --redis
    cache::RemoteStats remote;
    // The connection guard (guard.hpp): open and refused connections, cut-off arrivals by
    // reason (Cutoff order: header_timeout, request_timeout, header_too_large, line_too_long).
    uint64_t connections_open = 0, connections_rejected = 0;
    std::array<uint64_t, 4> cutoffs{};
    // The process model (docs/operations.md): under the supervisor, and the restarts it
    // made before this serving process, by reason (crash, watchdog, heartbeat, exit).
    bool supervised = false;
    std::array<uint64_t, 4> restarts{};
};

class Metrics {
public:
    static constexpr size_t kLatencyBuckets = 17;
    static constexpr std::array<double, kLatencyBuckets> kLatencyBounds = {
        0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120};

    void observe_request(Route r, int status, double seconds);
    // One finished compute (mesh or field) with its stage times.
    void observe_mesh_compute(const StageTimes& t, double total_s);
    void observe_field_compute(double total_s, size_t points);
    void count_compute_failure() { compute_failures_.fetch_add(1, std::memory_order_relaxed); }
    void count_reject(Reject why) { rejects_[size_t(why)].fetch_add(1, std::memory_order_relaxed); }
    void count_timeout() { timeouts_.fetch_add(1, std::memory_order_relaxed); }
    // A compute stopped: every request waiting for it ran out of time, or its batch ended.
    void count_cancelled() { cancelled_.fetch_add(1, std::memory_order_relaxed); }
    void count_join() { joins_.fetch_add(1, std::memory_order_relaxed); }
    void count_mesh_result(bool hit) { (hit ? mesh_hits_ : mesh_misses_).fetch_add(1, std::memory_order_relaxed); }

    // Mean duration of the mesh computes so far (0 before the first).
    double mean_mesh_compute_s() const;

    std::string render(const cache::Stats& cache, const Gauges& g) const;

private:
    struct Histogram {
        std::array<std::atomic<uint64_t>, kLatencyBuckets + 1> buckets{};  // last = +Inf
        std::atomic<uint64_t> sum_ns{0};
        std::atomic<uint64_t> count{0};
        void observe(double seconds);
    };
    static constexpr size_t kRoutes = size_t(Route::count_);
    static constexpr size_t kStatuses = 500;  // 100..599

    std::array<std::array<std::atomic<uint64_t>, kStatuses>, kRoutes> requests_{};
    std::array<Histogram, kRoutes> latency_{};
    Histogram mesh_compute_, field_compute_;
    std::array<std::atomic<uint64_t>, 10> stage_ns_{};
    std::atomic<uint64_t> field_points_{0}, compute_failures_{0}, timeouts_{0}, cancelled_{0}, joins_{0};
    std::atomic<uint64_t> mesh_hits_{0}, mesh_misses_{0};
    std::array<std::atomic<uint64_t>, size_t(Reject::count_)> rejects_{};
};

}  // namespace cambium::http

#include "http/metrics.hpp"

#include <cmath>
#include <cstdio>

namespace cambium::http {

namespace {
constexpr const char* kStageNames[10] = {"parse",  "skeleton", "build",   "index",   "classify",
                                         "kernel", "grid",     "contour", "normals", "encode"};
constexpr const char* kRejectNames[] = {"queue_full", "too_many_waiting", "not_ready", "shutting_down",
                                        "bodies_in_flight"};

uint64_t to_ns(double s) { return s > 0 && std::isfinite(s) ? uint64_t(s * 1e9 + 0.5) : 0; }

std::string num(double v) {
    char b[64];
    std::snprintf(b, sizeof b, "%.17g", v);
    return b;
}

struct Writer {
    std::string out;
    void head(const char* name, const char* type, const char* help) {
        out += "# HELP ";
        out += name;
        out += ' ';
        out += help;
        out += "\n# TYPE ";
        out += name;
        out += ' ';
        out += type;
        out += '\n';
    }
    void sample(const std::string& name, const std::string& labels, double v) {
        out += name;
        if (!labels.empty()) out += "{" + labels + "}";
        out += ' ';
        out += num(v);
        out += '\n';
    }
    // A metric without labels: its head and its one sample.
    void single(const char* name, const char* type, const char* help, double v) {
        head(name, type, help);
        sample(name, "", v);
    }
};
}  // namespace

void Metrics::Histogram::observe(double seconds) {
    size_t i = 0;
    while (i < kLatencyBuckets && seconds > kLatencyBounds[i]) ++i;
    buckets[i].fetch_add(1, std::memory_order_relaxed);
    sum_ns.fetch_add(to_ns(seconds), std::memory_order_relaxed);
    count.fetch_add(1, std::memory_order_relaxed);
}

void Metrics::observe_request(Route r, int status, double seconds) {
    const size_t ri = size_t(r) < kRoutes ? size_t(r) : size_t(Route::other);
    if (status >= 100 && status <= 599) requests_[ri][size_t(status - 100)].fetch_add(1, std::memory_order_relaxed);
    latency_[ri].observe(seconds);
}

void Metrics::observe_mesh_compute(const StageTimes& t, double total_s) {
    const double ms[10] = {t.parse_ms,  t.skeleton_ms, t.build_ms,   t.index_ms,   t.classify_ms,
                           t.kernel_ms, t.grid_ms,     t.contour_ms, t.normals_ms, t.encode_ms};
    for (size_t i = 0; i < 10; ++i) stage_ns_[i].fetch_add(to_ns(ms[i] * 1e-3), std::memory_order_relaxed);
    mesh_compute_.observe(total_s);
}

void Metrics::observe_field_compute(double total_s, size_t points) {
    field_compute_.observe(total_s);
    field_points_.fetch_add(points, std::memory_order_relaxed);
}

double Metrics::mean_mesh_compute_s() const {
    const uint64_t n = mesh_compute_.count.load(std::memory_order_relaxed);
    return n ? double(mesh_compute_.sum_ns.load(std::memory_order_relaxed)) * 1e-9 / double(n) : 0;
}

namespace {

// The sections of the exposition that read only the snapshot handed to render().
void write_cache(Writer& w, const cache::Stats& c, const Gauges& g) {
    w.head("cambium_cache_hits_total", "counter", "Cache lookups answered, by tier.");
    w.sample("cambium_cache_hits_total", "tier=\"memory\"", double(c.memory_hits));
    w.sample("cambium_cache_hits_total", "tier=\"disk\"", double(c.disk_hits));
    w.single("cambium_cache_misses_total", "counter", "Cache lookups found in neither tier.", double(c.misses));
    w.head("cambium_cache_evictions_total", "counter", "Entries evicted by the size bound, by tier.");
    w.sample("cambium_cache_evictions_total", "tier=\"memory\"", double(c.memory_evictions));
    w.sample("cambium_cache_evictions_total", "tier=\"disk\"", double(c.disk_evictions));
    w.single("cambium_cache_corrupt_total", "counter", "Disk cache files that failed verification (deleted).",
             double(c.corrupt));
    w.single("cambium_cache_disk_write_errors_total", "counter",
             "Disk cache writes that failed (entry kept in memory).", double(c.disk_write_errors));
    w.head("cambium_cache_bytes", "gauge", "Bytes held, by tier.");
    w.sample("cambium_cache_bytes", "tier=\"memory\"", double(c.memory_bytes));
    w.sample("cambium_cache_bytes", "tier=\"disk\"", double(c.disk_bytes));
    w.head("cambium_cache_entries", "gauge", "Entries held, by tier.");
    w.sample("cambium_cache_entries", "tier=\"memory\"", double(c.memory_entries));
    w.sample("cambium_cache_entries", "tier=\"disk\"", double(c.disk_entries));
    w.single("cambium_cache_remote_hits_total", "counter",
             "Lookups answered by the shared (Redis) tier, then kept locally.", double(c.remote_hits));
    w.single("cambium_cache_remote_waits_total", "counter",
             "Computes that waited for another replica's lease instead of computing.", double(c.remote_waits));
    if (g.has_remote) {
        const cache::RemoteStats& r = g.remote;
        w.single("cambium_redis_up", "gauge",
                 "1 while the Redis tier is used; 0 during a backoff after a failure (local caches only).",
                 r.up ? 1 : 0);
        w.single("cambium_redis_commands_total", "counter", "Redis commands answered.", double(r.commands));
        w.single("cambium_redis_failures_total", "counter",
                 "Redis connections or commands that failed or timed out (each starts a backoff).", double(r.failures));
        w.single("cambium_redis_skipped_total", "counter",
                 "Redis calls skipped during a backoff (served locally instead).", double(r.skipped));
        w.single("cambium_redis_down_transitions_total", "counter", "Times the Redis tier went from up to down.",
                 double(r.down_transitions));
        w.head("cambium_redis_blobs_total", "counter",
               "Shared-tier blob operations: hit, miss, put, too_big (kept local), corrupt (deleted).");
        w.sample("cambium_redis_blobs_total", "op=\"hit\"", double(r.hits));
        w.sample("cambium_redis_blobs_total", "op=\"miss\"", double(r.misses));
        w.sample("cambium_redis_blobs_total", "op=\"put\"", double(r.puts));
        w.sample("cambium_redis_blobs_total", "op=\"too_big\"", double(r.too_big));
        w.sample("cambium_redis_blobs_total", "op=\"corrupt\"", double(r.corrupt));
        w.head("cambium_redis_leases_total", "counter",
               "Cross-replica single flight: leases taken, and computes that found another replica's.");
        w.sample("cambium_redis_leases_total", "outcome=\"taken\"", double(r.leases));
        w.sample("cambium_redis_leases_total", "outcome=\"held_elsewhere\"", double(r.lease_waits));
    }
    w.single("cambium_cache_computes_total", "counter", "Meshes computed because the cache did not have them.",
             double(c.computes));
    w.single("cambium_cache_waits_total", "counter", "Cache callers that waited for an identical compute.",
             double(c.waits));
}

void write_devices(Writer& w, const Gauges& g) {
    // Devices (batch work is scheduled across them by measured throughput).
    auto dev = [](const batch::Scheduler::DeviceStats& d) {
        std::string v;
        for (char ch : d.label) {
            if (ch == '"' || ch == '\\') v += '\\';
            if (ch == '\n') {
                v += "\\n";
                continue;
            }
            v += ch;
        }
        return "device=\"" + v + "\"";
    };
    w.head("cambium_device_tasks_total", "counter", "Batch trees made on each OpenCL device.");
    for (const auto& d : g.devices) w.sample("cambium_device_tasks_total", dev(d), double(d.tasks));
    w.head("cambium_device_stolen_tasks_total", "counter",
           "Of them, taken from another device's queue (work stealing).");
    for (const auto& d : g.devices) w.sample("cambium_device_stolen_tasks_total", dev(d), double(d.stolen));
    w.head("cambium_device_busy_seconds_total", "counter", "Seconds each device's batch worker spent on trees.");
    for (const auto& d : g.devices) w.sample("cambium_device_busy_seconds_total", dev(d), d.busy_s);
    w.head("cambium_device_work_voxels_total", "counter",
           "Estimated narrow-band voxels (the scheduler's cost unit) of the trees each device made.");
    for (const auto& d : g.devices) w.sample("cambium_device_work_voxels_total", dev(d), d.cost_done);
    w.head("cambium_device_throughput_voxels_per_second", "gauge",
           "Each device's measured throughput (moving average; an estimate from compute units until measured).");
    for (const auto& d : g.devices) w.sample("cambium_device_throughput_voxels_per_second", dev(d), d.throughput);
    w.head("cambium_device_queue_depth", "gauge", "Batch trees queued on each device.");
    for (const auto& d : g.devices) w.sample("cambium_device_queue_depth", dev(d), double(d.queued));
}

void write_batches(Writer& w, const Gauges& g) {
    // Local and shared (Redis) operations alike: each counted on the replica that
    // submitted it (submitted, instances) and on the one that ended it (the outcomes).
    batch::BatchStats b = g.batches;
    if (g.has_shared) {
        b.submitted += g.shared.submitted;
        b.succeeded += g.shared.succeeded;
        b.failed += g.shared.failed;
        b.cancelled += g.shared.cancelled;
        b.instances += g.shared.instances;
        b.trees_computed += g.shared.trees_computed;
        b.trees_cached += g.shared.trees_cached;
    }
    w.head("cambium_batch_operations_total", "counter",
           "Batch operations by how they ended (submitted: all), local and shared ones alike.");
    w.sample("cambium_batch_operations_total", "outcome=\"submitted\"", double(b.submitted));
    w.sample("cambium_batch_operations_total", "outcome=\"succeeded\"", double(b.succeeded));
    w.sample("cambium_batch_operations_total", "outcome=\"failed\"", double(b.failed));
    w.sample("cambium_batch_operations_total", "outcome=\"cancelled\"", double(b.cancelled));
    w.sample("cambium_batch_operations_total", "outcome=\"resumed\"", double(b.resumed));
    w.sample("cambium_batch_operations_total", "outcome=\"expired\"", double(b.expired));
    w.sample("cambium_batch_operations_total", "outcome=\"evicted\"", double(b.evicted));
    w.single("cambium_batch_operations_disk_bytes", "gauge",
             "Bytes of the operation files (counted in --cache-disk-bytes).", double(b.disk_bytes));
    w.single("cambium_batch_operations_active", "gauge", "Unfinished batch operations.", double(b.active));
    w.head("cambium_batch_trees_total", "counter",
           "Distinct batch trees, by whether they were computed or found in the cache.");
    w.sample("cambium_batch_trees_total", "source=\"computed\"", double(b.trees_computed));
    w.sample("cambium_batch_trees_total", "source=\"cache\"", double(b.trees_cached));
    w.single("cambium_batch_instances_total", "counter", "Tree instances submitted in batches.", double(b.instances));

    if (g.has_shared) {
        const batch::SharedStats& sh = g.shared;
        w.head("cambium_batch_shared_operations_total", "counter",
               "Shared (Redis) batch operations this replica submitted or ended.");
        w.sample("cambium_batch_shared_operations_total", "outcome=\"submitted\"", double(sh.submitted));
        w.sample("cambium_batch_shared_operations_total", "outcome=\"succeeded\"", double(sh.succeeded));
        w.sample("cambium_batch_shared_operations_total", "outcome=\"failed\"", double(sh.failed));
        w.sample("cambium_batch_shared_operations_total", "outcome=\"cancelled\"", double(sh.cancelled));
        w.head("cambium_batch_stream_items_total", "counter",
               "Batch work items (trees) from the Redis stream: taken by this replica, of them reclaimed from a "
               "replica that stopped, done.");
        w.sample("cambium_batch_stream_items_total", "event=\"taken\"", double(sh.items_taken));
        w.sample("cambium_batch_stream_items_total", "event=\"reclaimed\"", double(sh.items_reclaimed));
        w.sample("cambium_batch_stream_items_total", "event=\"done\"", double(sh.items_done));
    }
}

void write_process(Writer& w, const Gauges& g) {
    w.single("cambium_ready", "gauge", "1 when /readyz answers 200.", g.ready ? 1 : 0);
    w.single("cambium_uptime_seconds", "gauge", "Seconds since the process started serving.", g.uptime_s);

    w.single("cambium_http_connections_open", "gauge",
             "Connections accepted and not yet closed (idle, sending a head or waiting for a thread included)",
             double(g.connections_open));
    w.single("cambium_http_connections_rejected_total", "counter",
             "Connections answered 503 and closed at once past --max-connections", double(g.connections_rejected));
    w.head("cambium_http_request_cutoffs_total", "counter", "Requests whose arrival was cut off, by reason");
    static const char* cutoff_names[] = {"header_timeout", "request_timeout", "header_too_large", "line_too_long"};
    for (size_t i = 0; i < g.cutoffs.size(); ++i)
        w.sample("cambium_http_request_cutoffs_total", std::string("reason=\"") + cutoff_names[i] + "\"",
                 double(g.cutoffs[i]));

    w.single("cambium_supervised", "gauge", "1 when this serving process runs under cambiumd's supervisor",
             g.supervised ? 1 : 0);
    w.head("cambium_process_restarts_total", "counter", "Serving processes the supervisor restarted, by reason");
    static const char* restart_names[] = {"crash", "watchdog", "heartbeat", "exit"};
    for (size_t i = 0; i < g.restarts.size(); ++i)
        w.sample("cambium_process_restarts_total", std::string("reason=\"") + restart_names[i] + "\"",
                 double(g.restarts[i]));
}

}  // namespace

// The exposition, family by family in the order docs/http.md lists them: the request and
// compute counters this object keeps, then the sections of the snapshot.
std::string Metrics::render(const cache::Stats& c, const Gauges& g) const {
    Writer w;
    auto load = [](const std::atomic<uint64_t>& a) { return double(a.load(std::memory_order_relaxed)); };
    auto histogram = [&](const char* name, const Histogram& h, const std::string& labels) {
        uint64_t cum = 0;
        const std::string sep = labels.empty() ? "" : labels + ",";
        for (size_t i = 0; i <= kLatencyBuckets; ++i) {
            cum += h.buckets[i].load(std::memory_order_relaxed);
            const std::string le = i < kLatencyBuckets ? num(kLatencyBounds[i]) : "+Inf";
            w.sample(std::string(name) + "_bucket", sep + "le=\"" + le + "\"", double(cum));
        }
        w.sample(std::string(name) + "_sum", labels, double(h.sum_ns.load(std::memory_order_relaxed)) * 1e-9);
        w.sample(std::string(name) + "_count", labels, double(h.count.load(std::memory_order_relaxed)));
    };

    w.head("cambium_http_requests_total", "counter", "HTTP responses by route template and status code.");
    for (size_t r = 0; r < kRoutes; ++r)
        for (size_t s = 0; s < kStatuses; ++s) {
            const uint64_t v = requests_[r][s].load(std::memory_order_relaxed);
            if (v)
                w.sample(
                    "cambium_http_requests_total",
                    std::string("route=\"") + route_label(Route(r)) + "\",status=\"" + std::to_string(100 + s) + "\"",
                    double(v));
        }
    w.head("cambium_http_request_duration_seconds", "histogram",
           "Time from the request's routing to its response being ready to write (headers and body produced), by route "
           "template.");
    for (size_t r = 0; r < kRoutes; ++r)
        if (latency_[r].count.load(std::memory_order_relaxed))
            histogram("cambium_http_request_duration_seconds", latency_[r],
                      std::string("route=\"") + route_label(Route(r)) + "\"");

    w.head("cambium_mesh_requests_total", "counter", "Answered POST /v1/meshes by cache outcome.");
    w.sample("cambium_mesh_requests_total", "cache=\"hit\"", load(mesh_hits_));
    w.sample("cambium_mesh_requests_total", "cache=\"miss\"", load(mesh_misses_));

    w.head("cambium_compute_seconds_total", "counter", "Mesh compute time by pipeline stage.");
    for (size_t i = 0; i < 10; ++i)
        w.sample("cambium_compute_seconds_total", std::string("stage=\"") + kStageNames[i] + "\"",
                 double(stage_ns_[i].load(std::memory_order_relaxed)) * 1e-9);
    w.head("cambium_compute_duration_seconds", "histogram", "Duration of one compute on a worker, by kind.");
    histogram("cambium_compute_duration_seconds", mesh_compute_, "kind=\"mesh\"");
    histogram("cambium_compute_duration_seconds", field_compute_, "kind=\"field\"");
    w.single("cambium_field_points_total", "counter", "Points evaluated by POST /v1/field.", load(field_points_));
    w.single("cambium_compute_failures_total", "counter", "Computes that failed with an environment fault (5xx).",
             load(compute_failures_));
    w.head("cambium_compute_rejected_total", "counter",
           "Requests refused with 503 (Retry-After) before any work, by reason.");
    for (size_t i = 0; i < size_t(Reject::count_); ++i)
        w.sample("cambium_compute_rejected_total", std::string("reason=\"") + kRejectNames[i] + "\"",
                 load(rejects_[i]));
    w.single("cambium_compute_timeouts_total", "counter", "Requests answered 504 past their time budget.",
             load(timeouts_));
    w.single("cambium_computes_cancelled_total", "counter",
             "Computes stopped: every request waiting for them ran out of time, or their batch was deleted",
             load(cancelled_));
    w.single("cambium_singleflight_joins_total", "counter",
             "Mesh requests that joined an identical compute already in flight instead of starting one.", load(joins_));

    w.single("cambium_compute_queue_depth", "gauge", "Computes waiting for a worker.", double(g.queue_depth));
    w.single("cambium_compute_running", "gauge", "Computes running on workers.", double(g.running));
    w.single("cambium_compute_waiting_requests", "gauge", "Requests blocked on a compute (joiners included).",
             double(g.waiting));

    w.single("cambium_http_body_bytes_in_flight", "gauge", "Bytes of request bodies held by handlers (bounded).",
             double(g.body_bytes));

    write_cache(w, c, g);
    write_devices(w, g);
    write_batches(w, g);
    write_process(w, g);
    return w.out;
}

}  // namespace cambium::http

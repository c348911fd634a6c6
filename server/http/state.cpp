#include "http/state.hpp"

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <thread>

#include "asset/asset.hpp"
#include "core/text.hpp"
#include "core/timing.hpp"
#include "http/respond.hpp"

namespace cambium::http {

namespace {

thread_local RequestClock t_clock;

// A password, token or secret file (--redis-password-file, --redis-secret-file,
// --admin-token-file): its first line without surrounding white space, printable ASCII
// without spaces, at least `min_bytes` long. The service does not start otherwise.
std::string read_secret(const std::string& path, const std::string& flag, size_t min_bytes) {
    std::ifstream in(path, std::ios::binary);
    std::string line;
    if (!in || !std::getline(in, line))
        throw std::runtime_error(flag + " " + path + ": cannot read it (" + std::strerror(errno) + ")");
    line = trim(line);
    if (line.size() < min_bytes)
        throw std::runtime_error(flag + " " + path + ": the first line is " +
                                 (line.empty() ? std::string("empty") : "shorter than " + std::to_string(min_bytes) + " bytes"));
    for (char c : line)
        if (static_cast<unsigned char>(c) < 0x21 || static_cast<unsigned char>(c) > 0x7e)
            throw std::runtime_error(flag + " " + path + ": the first line must be printable ASCII without spaces");
    return line;
}

std::shared_ptr<cache::Redis> connect_redis(const ServiceOptions& opt) {
    cache::RedisOptions ro;
    ro.url = opt.redis_url;
    if (!opt.redis_password_file.empty()) ro.password = read_secret(opt.redis_password_file, "--redis-password-file", 1);
    ro.command_timeout_s = opt.redis_timeout_s;
    ro.connect_timeout_s = opt.redis_timeout_s / 4;
    ro.max_blob_bytes = opt.redis_max_blob_bytes;
    if (!opt.redis_secret_file.empty()) ro.secret = read_secret(opt.redis_secret_file, "--redis-secret-file", 16);
    ro.replica = opt.replica;
    if (ro.replica.empty()) {
        char host[256] = {0};
        ::gethostname(host, sizeof host - 1);
        ro.replica = std::string(host) + "-" + std::to_string(::getpid());
    }
    try {
        return std::make_shared<cache::Redis>(ro);
    } catch (const std::invalid_argument& e) {
        throw std::runtime_error(e.what());
    }
}

}  // namespace

RequestClock& request_clock() { return t_clock; }

ServiceState::ServiceState(ServiceOptions o) : opt(std::move(o)) {
    limits.max_internodes = size_t(opt.max_internodes);
    limits.max_estimated_voxels = opt.max_voxels;
    store = std::make_unique<cache::Store>(cache::Options{opt.cache_dir, opt.cache_memory_bytes, opt.cache_disk_bytes});
    if (!opt.redis_url.empty()) {
        redis = connect_redis(opt);
        store->set_remote(std::make_shared<cache::RedisTier>(redis));
        // a waiter gives up on another replica's lease within the request's budget
        store->set_remote_wait(std::max(1.0, opt.time_budget_s));
    }
    if (!opt.admin_token_file.empty())
        admin_token_sha256 = batch::token_sha256(read_secret(opt.admin_token_file, "--admin-token-file", 16));
    pool = std::make_unique<WorkerPool>(opt.workers, opt.queue);
    gate = std::make_unique<ComputeGate>(*this);
}

spec::Limits ServiceState::gridless_limits() const {
    spec::Limits l = limits;
    l.max_estimated_voxels = std::numeric_limits<double>::infinity();
    l.max_grid_extent_voxels = std::numeric_limits<double>::infinity();
    return l;
}

Clock::time_point ServiceState::request_start() const { return t_clock.active ? t_clock.start : Clock::now(); }

Clock::time_point ServiceState::deadline() const {
    return request_start() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(opt.time_budget_s));
}

void ServiceState::send_unavailable(httplib::Response& res, Reject why, const std::string& detail, unsigned retry_s) {
    metrics.count_reject(why);
    static const char* types[] = {"overloaded", "overloaded", "not-ready", "shutting-down", "overloaded"};
    static const char* titles[] = {"Service overloaded", "Service overloaded", "Not ready", "Shutting down",
                                   "Service overloaded"};
    send_problem(res, problem(503, types[int(why)], titles[int(why)], detail), false);
    res.set_header("Retry-After", std::to_string(retry_s));
}

unsigned ServiceState::retry_after_s() const {
    const double mean = metrics.mean_mesh_compute_s();
    const double ahead = double(pool->queued() + pool->running()) / double(std::max(1u, pool->workers()));
    const double s = std::ceil(std::max(mean, 0.5) * std::max(ahead, 1.0));
    return unsigned(std::clamp(s, 1.0, 60.0));
}

const Engine* ServiceState::engine_or_503(httplib::Response& res) {
    if (stopping.load()) {
        send_unavailable(res, Reject::shutting_down, "the server is shutting down", 1);
        return nullptr;
    }
    const Engine* e = engine.load();
    if (!e) send_unavailable(res, Reject::not_ready, "the OpenCL kernels are being built", 1);
    return e;
}

cache::Entry ServiceState::make_asset(const Engine& eng, const spec::TreeSpec& s, Format fmt, const std::string& key,
                                      StageTimes* times, CancelCheck cancelled) {
    if (opt.debug_compute_delay_ms) {  // a cancellable sleep (in 10 ms steps)
        const Clock::time_point until = Clock::now() + std::chrono::milliseconds(opt.debug_compute_delay_ms);
        while (Clock::now() < until) {
            throw_if_cancelled(cancelled);
            std::this_thread::sleep_for(std::min<Clock::duration>(std::chrono::milliseconds(10), until - Clock::now()));
        }
    }
    const Clock::time_point t0 = Clock::now();
    StageTimes t;
    cache::Entry e = asset::make(eng, s, fmt, key, *store, &t, std::move(cancelled));
    metrics.observe_mesh_compute(t, ms_since(t0) * 1e-3);
    if (times) *times = t;
    return e;
}

}  // namespace cambium::http

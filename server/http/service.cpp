#include "http/service.hpp"
#include "core/text.hpp"
#include "core/timing.hpp"

#include <httplib.h>
#include <netdb.h>
#include <sys/socket.h>
#include <netinet/in.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <future>
#include <limits>
#include <mutex>
#include <sstream>
#include <thread>
#include <unordered_map>

#include "batch/batches.hpp"
#include "batch/shared.hpp"
#include "cache/redis.hpp"
#include "cache/store.hpp"
#include "engine/engine.hpp"
#include "http/guard.hpp"
#include "http/negotiate.hpp"
#include "http/json_body.hpp"
#include "http/metrics.hpp"
#include "http/watchdog.hpp"
#include "http/web_ui.hpp"
#include "http/worker_pool.hpp"
#include "model/field_program.hpp"
#include "skeleton/skeleton.hpp"
#include "species/species.hpp"

namespace cambium::http {

namespace embedded {
extern const unsigned char openapi_data[];
extern const unsigned long openapi_size;
extern const char* const openapi_sha256;
extern const unsigned char spec_schema_data[];
extern const unsigned long spec_schema_size;
extern const char* const spec_schema_sha256;
}  // namespace embedded

std::string_view openapi_document() {
    return {reinterpret_cast<const char*>(embedded::openapi_data), size_t(embedded::openapi_size)};
}

namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;
using httplib::Request;
using httplib::Response;
using HR = httplib::Server::HandlerResponse;

constexpr const char* kAssetPrefix = "/v1/assets/";
constexpr const char* kImmutable = "public, max-age=31536000, immutable";
constexpr const char* kJson = "application/json";
constexpr const char* kProblem = "application/problem+json";
constexpr const char* kGlbType = "model/gltf-binary";
constexpr const char* kDrcType = "application/octet-stream";
constexpr const char* kPngType = "image/png";
constexpr const char* kExposeHeaders =
    "ETag, Location, Content-Location, Content-Length, Content-Range, Content-Encoding, Accept-Ranges, Retry-After, Server-Timing, "
    "X-Cambium-Key, X-Cambium-Skeleton-Hash, X-Cambium-Format, X-Cambium-Bytes, X-Cambium-Vertices, "
    "X-Cambium-Triangles, X-Cambium-Internodes, X-Cambium-Bounds, X-Cambium-Cache, X-Cambium-Compression";
constexpr const char* kAllowHeaders = "Content-Type, Accept, If-None-Match, If-Range, Range";

// Per connection thread: when the request being handled arrived at routing. cpp-httplib
// handles one request entirely on one thread, from pre-routing to the logger.
struct RequestClock {
    Clock::time_point start;
    bool active = false;
    double seconds = 0;  // routing to response, set in post_route() for the access log
};
thread_local RequestClock t_clock;


Problem problem(int status, std::string type, std::string title, std::string detail, std::string pointer = {}) {
    return Problem(status, std::move(type), std::move(title), std::move(detail), std::move(pointer));
}

// Problem details quote request bytes (a parser's last token), which need not be UTF-8:
// those are written as U+FFFD instead of making dump() throw.
std::string dump(const json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace); }

void send_problem(Response& res, const Problem& p, bool with_pointer) {
    res.status = p.status;
    res.set_content(dump(problem_json(p, with_pointer)), kProblem);
}

void send_json(Response& res, int status, const json& j) {
    res.status = status;
    res.set_content(dump(j), kJson);
}

// cpp-httplib 0.11.4 keeps a connection open even when a handler sets "Connection: close",
// so the unread body of a rejected request would be parsed as the next request. A
// content provider that returns false once it has written the whole body makes the
// library drop the connection right after this response.
void close_after(Response& res) {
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

// Streams `bytes` (a cache entry's shared buffer, no copy per request) from `first`,
// `len` of them; an empty body gets an empty content of `type`.
void stream_bytes(Response& res, std::shared_ptr<const std::vector<uint8_t>> bytes, const char* type,
                  uint64_t first = 0, uint64_t len = UINT64_MAX) {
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

// Whether binding host:port fails because the address is in use (a serving process
// before this one still holds it), rather than for good (no such local address).
bool address_in_use(const std::string& host, int port) {
    addrinfo hints{}, *res = nullptr;
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
    if (::getaddrinfo(host.c_str(), std::to_string(port).c_str(), &hints, &res) != 0 || !res) return false;
    bool in_use = false;
    const int fd = ::socket(res->ai_family, res->ai_socktype | SOCK_CLOEXEC, res->ai_protocol);
    if (fd >= 0) {
        int yes = 1;
        ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
        in_use = ::bind(fd, res->ai_addr, res->ai_addrlen) != 0 && errno == EADDRINUSE;
        ::close(fd);
    }
    ::freeaddrinfo(res);
    return in_use;
}

bool has_body(const Request& req) {
    if (lower(req.get_header_value("Transfer-Encoding")).find("chunked") != std::string::npos) return true;
    const std::string cl = req.get_header_value("Content-Length");
    return !cl.empty() && cl != "0";
}

uint64_t declared_length(const Request& req) { return http::declared_length(req.get_header_value("Content-Length")); }

std::string fmt_ms(double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.3f", v);
    return b;
}

double round3(double v) { return std::round(v * 1000) / 1000; }

// A float as the shortest double that reads back as the same float (9 digits), so JSON
// shows 2.08492875 rather than 2.0849287509918213.
double float_json(float v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.9g", double(v));
    return std::strtod(b, nullptr);
}

}  // namespace

// ---------------------------------------------------------------------------------------

// cpp-httplib's Server, able to serve a listening socket made elsewhere (the supervisor's,
// inherited across fork): listen_after_bind() accepts on svr_sock_ whoever made it.
struct AdoptingServer : GuardedServer {
    void adopt(int fd) { svr_sock_ = fd; }
};

struct Service::Impl {
    // A compute of one key in flight; identical requests join it (single flight).
    struct MeshOutcome {
        cache::Entry entry;
        bool computed = false;  // false: the cache had it after all
        StageTimes times;
        std::exception_ptr error;
        bool cancelled = false;  // dropped from the queue at shutdown, or abandoned
    };
    using OutcomePtr = std::shared_ptr<const MeshOutcome>;
    struct MeshFlight {
        std::promise<OutcomePtr> promise;
        std::shared_future<OutcomePtr> future = promise.get_future().share();
        int waiters = 0;  // guarded by flights_mu
        // Set when every waiter has given up (504): the compute stops at its next
        // cancellation point (core/cancel.hpp) and frees its worker.
        std::atomic<bool> cancel{false};
    };

    ServiceOptions opt;
    spec::Limits limits;
    std::unique_ptr<cache::Store> store;
    Metrics metrics;
    std::unique_ptr<WorkerPool> pool;
    AdoptingServer server;  // cpp-httplib with arrival deadlines and a connection cap (guard.hpp)
    ComputeWatch watch;  // request computes on the workers, for the watchdog
    FaultHook fault;     // CAMBIUM_FAULT (tests only; inert unless set)
    std::vector<std::unique_ptr<Engine>> engines;  // one per OpenCL device; [0] answers requests
    std::atomic<const Engine*> engine{nullptr};     // engines[0] once every engine is up
    std::unique_ptr<batch::BatchManager> batches;   // set before `engine`
    std::shared_ptr<cache::Redis> redis;            // --redis
    std::unique_ptr<batch::SharedBatches> shared;   // --redis: batches spread over replicas
    std::string admin_token_sha256;                 // of --admin-token-file's token; empty: none

    // The limits of a request that samples no grid (POST /v1/skeletons, /v1/field): the
    // mesh's voxel estimate and grid extent do not apply to it.
    spec::Limits gridless_limits() const {
        spec::Limits l = limits;
        l.max_estimated_voxels = std::numeric_limits<double>::infinity();
        l.max_grid_extent_voxels = std::numeric_limits<double>::infinity();
        return l;
    }

    std::atomic<bool> stopping{false}, engine_failed{false}, serving_done{false};
    std::thread engine_thread;
    std::mutex flights_mu;
    std::unordered_map<std::string, std::shared_ptr<MeshFlight>> flights;
    std::atomic<uint64_t> next_unshared{0};  // keys of flights nobody may join (field queries)
    std::atomic<size_t> waiting{0};
    Clock::time_point started = Clock::now();
    bool cors_any = false;

    explicit Impl(ServiceOptions o) : opt(std::move(o)) {
        limits.max_internodes = size_t(opt.max_internodes);
        limits.max_estimated_voxels = opt.max_voxels;
        store = std::make_unique<cache::Store>(
            cache::Options{opt.cache_dir, opt.cache_memory_bytes, opt.cache_disk_bytes});
        if (!opt.redis_url.empty()) {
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
                redis = std::make_shared<cache::Redis>(ro);
                store->set_remote(std::make_shared<cache::RedisTier>(redis));
            } catch (const std::invalid_argument& e) {
                throw std::runtime_error(e.what());
            }
            // a waiter gives up on another replica's lease within the request's budget
            store->set_remote_wait(std::max(1.0, opt.time_budget_s));
        }
        if (!opt.admin_token_file.empty())
            admin_token_sha256 = batch::token_sha256(read_secret(opt.admin_token_file, "--admin-token-file", 16));
        pool = std::make_unique<WorkerPool>(opt.workers, opt.queue);
        cors_any = std::find(opt.cors_origins.begin(), opt.cors_origins.end(), "*") != opt.cors_origins.end();
        install();
    }

    // ---- plumbing -------------------------------------------------------------------

    static Route route_of(const Request& req) {
        if (req.method == "OPTIONS") return Route::preflight;
        const RouteRow* r = match_route(req.path);
        return r ? r->route : Route::other;
    }

    Clock::time_point request_start() const { return t_clock.active ? t_clock.start : Clock::now(); }
    Clock::time_point deadline() const {
        return request_start() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(opt.time_budget_s));
    }

    bool origin_allowed(const std::string& origin) const {
        if (origin.empty() || opt.cors_origins.empty()) return false;
        return cors_any || std::find(opt.cors_origins.begin(), opt.cors_origins.end(), origin) != opt.cors_origins.end();
    }

    unsigned retry_after_s() const {
        // Expected time until a worker frees up: mean compute time x queue ahead / workers.
        const double mean = metrics.mean_mesh_compute_s();
        const double ahead = double(pool->queued() + pool->running()) / double(std::max(1u, pool->workers()));
        const double s = std::ceil(std::max(mean, 0.5) * std::max(ahead, 1.0));
        return unsigned(std::clamp(s, 1.0, 60.0));
    }

    void send_unavailable(Response& res, Reject why, const std::string& detail, unsigned retry_s) {
        metrics.count_reject(why);
        static const char* types[] = {"overloaded", "overloaded", "not-ready", "shutting-down", "overloaded"};
        static const char* titles[] = {"Service overloaded", "Service overloaded", "Not ready", "Shutting down",
                                       "Service overloaded"};
        send_problem(res, problem(503, types[int(why)], titles[int(why)], detail), false);
        res.set_header("Retry-After", std::to_string(retry_s));
    }

    using PostFn = void (Impl::*)(const Request&, Response&, std::string&);
    // The handler of each POST route of the table.
    static PostFn post_handler_of(Route r) {
        switch (r) {
            case Route::meshes: return &Impl::handle_mesh;
            case Route::volumes: return &Impl::handle_volume;
            case Route::previews: return &Impl::handle_preview;
            case Route::flows: return &Impl::handle_flow;
            case Route::batches: return &Impl::handle_batch;
            case Route::field: return &Impl::handle_field;
            case Route::skeletons: return &Impl::handle_skeletons;
            default: break;
        }
        throw std::logic_error(std::string("no POST handler for route ") + route_label(r));
    }

    void install() {
        const unsigned threads = opt.http_threads;
        server.configure(GuardOptions{threads, opt.max_connections, opt.header_timeout_s, opt.request_timeout_s,
                                      opt.max_header_bytes});
        server.set_payload_max_length(size_t(opt.max_body_bytes));
        auto split_s = [](double s, time_t& sec, time_t& usec) {
            sec = time_t(s);
            usec = time_t((s - double(sec)) * 1e6);
        };
        time_t sec, usec;
        split_s(opt.read_timeout_s, sec, usec);
        server.set_read_timeout(sec, usec);
        split_s(opt.write_timeout_s, sec, usec);
        server.set_write_timeout(sec, usec);
        server.set_keep_alive_timeout(std::max<time_t>(1, time_t(std::lround(opt.keep_alive_timeout_s))));
        server.set_keep_alive_max_count(opt.keep_alive_max);
        server.set_tcp_nodelay(true);
        // cpp-httplib sets SO_REUSEPORT by default, which lets a second cambiumd bind the
        // same port and silently take half the connections; only SO_REUSEADDR here.
        server.set_socket_options([](auto sock) {
            int yes = 1;
            setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, reinterpret_cast<const void*>(&yes), sizeof yes);
        });

        server.set_pre_routing_handler([this](const Request& req, Response& res) { return pre_route(req, res); });
        server.set_expect_100_continue_handler([this](const Request& req, Response& res) { return expect_100(req, res); });
        for (const RouteRow& row : route_table()) {
            if (!(row.methods & kPost)) continue;
            const PostFn fn = post_handler_of(row.route);
            server.Post(row.path, [this, fn](const Request& req, Response& res, const httplib::ContentReader& rd) {
                post_handler(req, res, rd, fn);
            });
        }
        server.set_error_handler(
            httplib::Server::HandlerWithResponse([this](const Request& req, Response& res) { return on_error(req, res); }));
        server.set_exception_handler([this](const Request& req, Response& res, std::exception_ptr ep) {
            std::string what = "unknown exception";
            try {
                if (ep) std::rethrow_exception(ep);
            } catch (const std::exception& e) {
                what = e.what();
            } catch (...) {
            }
            std::fprintf(stderr, "cambiumd: %s %s: internal error: %s\n", req.method.c_str(), req.path.c_str(), what.c_str());
            res.headers.clear();
            res.body.clear();
            send_problem(res, problem(500, "internal-error", "Internal error", "the server failed to answer; see its log"),
                         false);
            close_after(res);
        });
        server.set_post_routing_handler([this](const Request& req, Response& res) { post_route(req, res); });
        // The access log runs after the response is written; the request counter is bumped
        // in post_route(), before it is written, so a client that reads /metrics after its
        // answer always sees its own request counted.
        server.set_logger([this](const Request& req, const Response& res) {
            if (opt.access_log)
                std::fprintf(stderr, "%s:%d \"%s %s\" %d %.3fms\n", req.remote_addr.c_str(), req.remote_port,
                             req.method.c_str(), req.path.substr(0, 200).c_str(), res.status, t_clock.seconds * 1e3);
            t_clock.seconds = 0;
        });
    }

    // Runs before cpp-httplib's own routing, and before it reads any body. Everything but
    // the three POST routes is answered here (a string switch, no std::regex).
    HR pre_route(const Request& req, Response& res) {
        t_clock.start = Clock::now();
        t_clock.active = true;
        // Ranges are applied by handle_asset() alone: cpp-httplib would slice every
        // response (errors and JSON included) and answers multi-range with multipart.
        const_cast<Request&>(req).ranges.clear();
        // Ambiguous body framing (guard.hpp): 400 and closed before any body byte is read,
        // so nothing of it is taken for a second request.
        if (refuse_framing(res)) return HR::Handled;
        const std::string& m = req.method;
        const std::string& path = req.path;
        const bool body = has_body(req);
        const RouteRow* row = match_route(path);
        const std::string allow = row ? allow_header(row->methods) : std::string();
        const unsigned method = m == "GET" ? kGet : m == "HEAD" ? kHead : m == "POST" ? kPost : m == "DELETE" ? kDelete
                                : m == "OPTIONS" ? kOptions : 0u;

        if (row && method == kPost && (row->methods & kPost)) {
            // Declared far beyond the limit: refuse without draining it (the library would
            // read and discard every byte first).
            const uint64_t len = declared_length(req);
            if (len > opt.max_body_bytes && len - opt.max_body_bytes > (16ull << 20)) {
                send_problem(res, too_large(len), false);
                close_after(res);
                return HR::Handled;
            }
            return HR::Unhandled;  // the POST handler registered for the row (install())
        }
        if (method == kOptions) {
            preflight(req, res, allow.c_str());
        } else if (!row) {
            send_problem(res, problem(404, "not-found", "Not found", "no such resource"), false);
        } else if (!(row->methods & method)) {
            send_problem(res, problem(405, "method-not-allowed", "Method not allowed",
                                      m + " is not allowed here; allowed: " + allow),
                         false);
            res.set_header("Allow", allow);
        } else if (body) {
            send_problem(res, problem(400, "unexpected-body", "Unexpected request body", m + " requests take no body"),
                         false);
        } else {
            dispatch_read(row->route, req, res);
        }
        if (body) close_after(res);
        return HR::Handled;
    }

    // The GET / HEAD / DELETE routes of the table, answered from pre_route.
    void dispatch_read(Route route, const Request& req, Response& res) {
        switch (route) {
            case Route::assets: handle_asset(req, res); return;
            case Route::operations: handle_operation(req, res); return;
            case Route::healthz:
                res.set_header("Cache-Control", "no-store");
                send_json(res, 200, {{"status", "ok"}});
                return;
            case Route::readyz: handle_readyz(res); return;
            case Route::metrics:
                if (opt.metrics_port >= 0)  // --metrics-listen: served on that address alone
                    send_problem(res, problem(404, "not-found", "Not found", "no such resource"), false);
                else
                    handle_metrics(res);
                return;
            case Route::species: handle_species(req, res); return;
            case Route::openapi:
                if (req.path == "/openapi.json")
                    serve_document(req, res, openapi_document(), embedded::openapi_sha256, kJson);
                else
                    serve_document(req, res,
                                   {reinterpret_cast<const char*>(embedded::spec_schema_data),
                                    size_t(embedded::spec_schema_size)},
                                   embedded::spec_schema_sha256, "application/schema+json");
                return;
            case Route::viewer: handle_web_ui(req, res); return;
            case Route::meshes: case Route::volumes: case Route::previews: case Route::flows: case Route::batches:
            case Route::field: case Route::skeletons: case Route::preflight: case Route::other: case Route::count_:
                break;
        }
        throw std::logic_error(std::string("no read handler for route ") + route_label(route));
    }

    Problem too_large(uint64_t len) const {
        return problem(413, "body-too-large", "Request body too large",
                       (len == UINT64_MAX ? std::string("the request body exceeds")
                                          : std::to_string(len) + " bytes of body exceed") +
                           " the limit of " + std::to_string(opt.max_body_bytes) + " bytes");
    }

    // A request whose body framing is ambiguous gets 400 problem+json and the connection
    // closed after it (true), before the library reads its body.
    bool refuse_framing(Response& res) {
        const std::string why = GuardedServer::current_framing_error();
        if (why.empty()) return false;
        send_problem(res, problem(400, "bad-request", "Bad request", "ambiguous body framing: " + why), false);
        close_after(res);
        return true;
    }

    // Expect: 100-continue: refuse before the client sends the body.
    int expect_100(const Request& req, Response& res) {
        if (refuse_framing(res)) return 400;
        const RouteRow* row = match_route(req.path);
        if (req.method == "POST" && row && (row->methods & kPost)) {
            const uint64_t len = declared_length(req);
            if (len > opt.max_body_bytes) {
                send_problem(res, too_large(len), false);
                close_after(res);
                return 413;
            }
            if (!is_json_type(req.get_header_value("Content-Type"))) {
                send_problem(res, unsupported_type(req), false);
                close_after(res);
                return 415;
            }
        }
        return 100;
    }

    Problem unsupported_type(const Request& req) const {
        const std::string ct = req.get_header_value("Content-Type");
        return problem(415, "unsupported-media-type", "Unsupported media type",
                       (ct.empty() ? std::string("no Content-Type") : "Content-Type \"" + ct.substr(0, 100) + "\"") +
                           "; send application/json");
    }

    // Fills responses the library produced itself (a malformed request line or Range
    // header, a body over the limit) with a problem document. Responses that already
    // have one are left alone.
    HR on_error(const Request& req, Response& res) {
        const_cast<Request&>(req).ranges.clear();
        // The request's arrival was cut off (deadline, header bytes): the library saw a
        // failed read and answers 400; the client gets the real reason, then the close.
        if (auto cut = server.cutoff_problem(GuardedServer::current_cutoff())) {
            res.headers.clear();
            send_problem(res, *cut, false);
            close_after(res);
            return HR::Handled;
        }
        if (!res.body.empty() || res.content_provider_) return HR::Unhandled;
        Problem p = problem(res.status, "http-error", "HTTP error " + std::to_string(res.status),
                            "the request could not be handled");
        switch (res.status) {
            case 400: p = problem(400, "bad-request", "Bad request", "the request is not valid HTTP/1.1"); break;
            case 404: p = problem(404, "not-found", "Not found", "no such resource"); break;
            case 413: p = too_large(declared_length(req)); break;
            case 414: p = problem(414, "uri-too-long", "URI too long", "the request target is too long"); break;
            case 416:
                p = problem(416, "range-not-satisfiable", "Range not satisfiable", "the Range header is malformed");
                break;
            default: break;
        }
        send_problem(res, p, false);
        return HR::Handled;
    }

    // After every response's headers are prepared (library errors included): CORS, and
    // consistency of the framing headers.
    void post_route(const Request& req, Response& res) {
        t_clock.seconds = t_clock.active ? ms_between(t_clock.start, Clock::now()) * 1e-3 : 0;
        t_clock.active = false;
        metrics.observe_request(route_of(req), res.status, t_clock.seconds);
        if (res.get_header_value("Connection") == "close") res.headers.erase("Keep-Alive");
        if (res.status == 204 || res.status == 304) res.headers.erase("Content-Length");
        // Responses written without the library's range step (Expect: 100-continue
        // refusals) lack a Content-Length for their provider body.
        if (res.content_provider_ && res.content_length_ > 0 && !res.has_header("Content-Length"))
            res.set_header("Content-Length", std::to_string(res.content_length_));
        const std::string origin = req.get_header_value("Origin");
        if (!origin_allowed(origin)) return;
        res.set_header("Access-Control-Allow-Origin", cors_any ? "*" : origin);
        if (!cors_any) {
            const std::string vary = res.get_header_value("Vary");
            if (vary.empty()) res.set_header("Vary", "Origin");
            else if (vary.find("Origin") == std::string::npos) {
                res.headers.erase("Vary");  // set_header adds a header line; one Vary list
                res.set_header("Vary", vary + ", Origin");
            }
        }
        if (req.method != "OPTIONS") res.set_header("Access-Control-Expose-Headers", kExposeHeaders);
    }

    void preflight(const Request& req, Response& res, const char* allow) {
        if (!*allow) {
            send_problem(res, problem(404, "not-found", "Not found", "no such resource"), false);
            return;
        }
        const std::string origin = req.get_header_value("Origin");
        if (!origin.empty() && req.has_header("Access-Control-Request-Method")) {
            if (!origin_allowed(origin)) {
                send_problem(res, problem(403, "cors-origin-not-allowed", "Origin not allowed",
                                          "origin \"" + origin.substr(0, 200) + "\" is not in the allowed CORS origins"),
                             false);
                return;
            }
            res.status = 204;
            res.set_header("Access-Control-Allow-Methods", allow);
            res.set_header("Access-Control-Allow-Headers", kAllowHeaders);
            res.set_header("Access-Control-Max-Age", "600");
            if (!cors_any) res.set_header("Vary", "Origin, Access-Control-Request-Method, Access-Control-Request-Headers");
            return;
        }
        res.status = 204;
        res.set_header("Allow", allow);
    }

    // ---- GET routes -----------------------------------------------------------------

    void handle_asset(const Request& req, Response& res) {
        const std::string_view name = std::string_view(req.path).substr(std::char_traits<char>::length(kAssetPrefix));
        const size_t dot = name.rfind('.');
        const std::string key(name.substr(0, dot == std::string_view::npos ? 0 : dot));
        const std::string_view ext = dot == std::string_view::npos ? std::string_view() : name.substr(dot + 1);
        if ((ext != "glb" && ext != "drc" && ext != "vdb" && ext != "json" && ext != "png") || !cache::Store::valid_key(key)) {
            send_problem(res, problem(404, "not-found", "Not found",
                                      "assets are /v1/assets/<64 lowercase hex>.glb or .drc"),
                         false);
            return;
        }
        // Two representations: the bytes ("<key>") and, for clients that accept gzip, the
        // cache's gzip copy ("<key>-gzip"), when it has one (it is smaller).
        const std::string identity_etag = "\"" + key + "\"", gzip_etag = "\"" + key + "-gzip\"";
        res.set_header("Vary", "Accept-Encoding");
        // Conditions are evaluated on an asset that exists (RFC 9110 13.2.1): a key that
        // is not in the cache is 404 whatever If-None-Match says ("*" included).
        std::optional<cache::Entry> e = store->get(key);
        if (!e || !e->bytes || e->meta.value("format", std::string()) != ext) {
            send_problem(res, problem(404, "not-found", "Not found", "no asset " + key + "." + std::string(ext)), false);
            return;
        }
        const bool gzipped = e->gzip && accepts_gzip(req.get_header_value("Accept-Encoding"));
        const std::string etag = gzipped ? gzip_etag : identity_etag;
        // Keys are content addresses: a client holding either ETag holds these bytes ("*"
        // names the representation this request would get).
        if (const std::string inm = req.get_header_value("If-None-Match"); !inm.empty()) {
            const std::string& other = gzipped ? identity_etag : gzip_etag;
            const bool mine = etag_matches(inm, etag), theirs = !mine && etag_matches(inm, other);
            if (mine || theirs) {
                res.status = 304;
                res.set_header("ETag", mine ? etag : other);
                res.set_header("Cache-Control", kImmutable);
                return;
            }
        }
        const std::shared_ptr<const std::vector<uint8_t>> bytes = gzipped ? std::move(e->gzip) : std::move(e->bytes);
        const uint64_t size = bytes->size();
        if (gzipped) res.set_header("Content-Encoding", "gzip");  // ranges count the gzip bytes
        ByteRange r;
        if (const std::string range = req.get_header_value("Range"); !range.empty()) {
            const std::string if_range = req.get_header_value("If-Range");
            if (if_range.empty() || if_range == etag) r = parse_range(range, size);
        }
        if (r.kind == ByteRange::unsatisfiable) {
            send_problem(res, problem(416, "range-not-satisfiable", "Range not satisfiable",
                                      "the asset has " + std::to_string(size) + " bytes"),
                         false);
            res.set_header("Content-Range", "bytes */" + std::to_string(size));
            res.set_header("Accept-Ranges", "bytes");
            return;
        }
        res.set_header("ETag", etag);
        res.set_header("Cache-Control", kImmutable);
        res.set_header("Accept-Ranges", "bytes");
        uint64_t first = 0, len = size;
        res.status = 200;
        if (r.kind == ByteRange::single) {
            first = r.first;
            len = r.last - r.first + 1;
            res.status = 206;
            res.set_header("Content-Range", "bytes " + std::to_string(r.first) + "-" + std::to_string(r.last) + "/" +
                                                std::to_string(size));
        }
        stream_bytes(res, bytes, ext == "glb" ? kGlbType : ext == "json" ? kJson : ext == "png" ? kPngType : kDrcType,
                     first, len);
    }

    void handle_readyz(Response& res) {
        const bool kernels = engine.load() != nullptr;
        const std::string write_problem = store->write_problem();
        const bool writable = write_problem.empty();
        const bool accepting = !stopping.load();
        json checks = {{"kernels", kernels}, {"cache_writable", writable}, {"accepting", accepting}};
        // Redis down is degraded service (local caches only), not unreadiness: reported, not failed.
        if (cache::RemoteTier* r = store->remote()) checks["shared_cache"] = r->available() ? "up" : "down";
        res.set_header("Cache-Control", "no-store");
        if (kernels && writable && accepting) {
            json devices = json::array();
            for (const auto& e : engines) devices.push_back(e->runtime().describe());
            send_json(res, 200, {{"status", "ready"}, {"checks", checks}, {"device", engine.load()->runtime().describe()},
                                 {"devices", devices}});
            return;
        }
        std::string why;
        if (!kernels) why += engine_failed ? "the OpenCL engine failed to start; " : "the OpenCL kernels are being built; ";
        if (!writable) why += "the cache folder " + store->options().dir + " is not writable (" + write_problem + "); ";
        if (!accepting) why += "the server is shutting down; ";
        json j = problem_json(problem(503, "not-ready", "Not ready", why.substr(0, why.size() - 2)), false);
        j["checks"] = checks;
        res.status = 503;
        res.set_content(dump(j), kProblem);
        res.set_header("Retry-After", "1");
    }

    void handle_metrics(Response& res) {
        Gauges g;
        g.queue_depth = pool->queued();
        g.running = pool->running();
        g.waiting = waiting.load();
        g.body_bytes = body_bytes.load();
        g.ready = engine.load() != nullptr && !stopping.load();
        g.uptime_s = ms_between(started, Clock::now()) * 1e-3;
        if (cache::RemoteTier* r = store->remote()) {
            g.has_remote = true;
            g.remote = r->stats();
        }
        if (engine.load()) {
            g.devices = batches->devices();
            g.batches = batches->stats();
            if (shared) {
                g.has_shared = true;
                g.shared = shared->stats();
            }
        }
        g.connections_open = server.open_connections();
        g.connections_rejected = server.rejected_connections();
        static_assert(int(Cutoff::count_) - 1 == std::tuple_size<decltype(g.cutoffs)>::value);
        for (int c = 1; c < int(Cutoff::count_); ++c) g.cutoffs[size_t(c - 1)] = server.cutoffs(Cutoff(c));
        g.supervised = opt.supervised;
        g.restarts = {opt.restarts_crash, opt.restarts_watchdog, opt.restarts_heartbeat, opt.restarts_exit};
        res.status = 200;
        res.set_header("Cache-Control", "no-store");
        res.set_content(metrics.render(store->stats(), g), "text/plain; version=0.0.4; charset=utf-8");
    }

    // An embedded document (proto/openapi.json, proto/spec-v1.schema.json).
    // The web viewer: / is revalidated (it names the current bundle), /ui/ files carry a
    // content hash in their path and are immutable.
    void handle_web_ui(const Request& req, Response& res) {
        if (const std::string_view why = web_ui_not_built(); !why.empty()) {
            send_problem(res, problem(404, "viewer-not-built", "Web viewer not built",
                                      "this cambiumd was built without the web viewer: " + std::string(why)),
                         false);
            return;
        }
        const WebUiFile* f = find_web_ui_file(req.path);
        if (!f) {
            send_problem(res, problem(404, "not-found", "Not found", "no such file of the web viewer"), false);
            return;
        }
        const bool page = req.path == "/";
        const std::string etag = std::string("\"") + f->sha256 + "\"";
        res.set_header("ETag", etag);
        res.set_header("Cache-Control", page ? "no-cache" : kImmutable);
        res.set_header("X-Content-Type-Options", "nosniff");
        res.set_header("Vary", "Accept-Encoding");  // the library gzips text for clients that take it
        if (page) {
            res.set_header("Content-Security-Policy", kWebUiCsp);
            res.set_header("Referrer-Policy", "no-referrer");
        }
        if (const std::string inm = req.get_header_value("If-None-Match"); !inm.empty() && etag_matches(inm, etag)) {
            res.status = 304;
            return;
        }
        res.status = 200;
        res.set_content(f->data, size_t(f->size), f->type);
    }

    void serve_document(const Request& req, Response& res, std::string_view text, const char* sha256, const char* type) {
        const std::string etag = std::string("\"") + sha256 + "\"";
        res.set_header("ETag", etag);
        res.set_header("Cache-Control", "public, max-age=300");
        if (const std::string inm = req.get_header_value("If-None-Match"); !inm.empty() && etag_matches(inm, etag)) {
            res.status = 304;
            return;
        }
        res.status = 200;
        res.set_content(std::string(text), type);
    }

    // GET /v1/species: every preset (proto/species.json as embedded); GET
    // /v1/species/{name}: one of them, 404 naming the known ones otherwise. Both change
    // only with the server build: ETag = the file's SHA-256 (+ the name).
    void handle_species(const Request& req, Response& res) {
        const std::string name = req.path.size() > 12 ? req.path.substr(12) : std::string();
        std::string etag = std::string(species::sha256());
        json body;
        if (req.path == "/v1/species") {
            body = species::document();
        } else {
            const species::Species* s = species::find(name);
            if (!s) {
                send_problem(res, problem(404, "unknown-species", "Unknown species",
                                          "no species preset \"" + name.substr(0, 80) + "\"; known: " + species::names()),
                             false);
                return;
            }
            for (const json& e : species::document().at("species"))
                if (e.at("name") == s->name) body = e;
            etag += "-" + s->name;
        }
        serve_document(req, res, body.dump(), etag.c_str(), kJson);
    }

    // ---- POST routes ----------------------------------------------------------------


    void post_handler(const Request& req, Response& res, const httplib::ContentReader& reader, PostFn fn) {
        // The type first: the library parses a multipart/form-data body itself while
        // reading it (and fails with a 400); the body of a 415 is never read.
        if (!is_json_type(req.get_header_value("Content-Type"))) {
            send_problem(res, unsupported_type(req), false);
            close_after(res);
            return;
        }
        std::string body;
        BodyReservation reservation{body_bytes};
        if (!read_body(req, res, reader, body, reservation)) return;
        try {
            (this->*fn)(req, res, body);
        } catch (const Problem& p) {
            res.headers.clear();
            send_problem(res, p, true);
            if (p.status == 503) res.set_header("Retry-After", std::to_string(retry_after_s()));
        }
    }

    // Reads the whole body, at most max_body_bytes, whatever its framing. cpp-httplib
    // 0.11.4 bounds only Content-Length bodies; a chunked body is counted here. Past the
    // limit the rest is drained (up to the same amount again) so the connection stays
    // usable, or the connection is closed after the 413.
    // Bytes of request bodies held by handlers (read, parsed, turned into specs): a body
    // and its JSON tree cost several times its size, so their sum is bounded
    // (4 x max_body_bytes); past it a request gets 503 + Retry-After.
    struct BodyReservation {
        std::atomic<uint64_t>& total;
        uint64_t held = 0;
        bool add(uint64_t n, uint64_t budget) {
            if (total.fetch_add(n) + n > budget) {
                total.fetch_sub(n);
                return false;
            }
            held += n;
            return true;
        }
        ~BodyReservation() { total.fetch_sub(held); }
    };
    std::atomic<uint64_t> body_bytes{0};
    uint64_t body_budget() const { return 4 * opt.max_body_bytes; }

    bool read_body(const Request& req, Response& res, const httplib::ContentReader& reader, std::string& body,
                   BodyReservation& reservation) {
        const uint64_t limit = opt.max_body_bytes;
        const uint64_t drain_limit = limit + std::min<uint64_t>(limit, 16ull << 20);
        uint64_t total = 0;
        bool busy = false;
        const uint64_t declared = declared_length(req);
        if (declared > 0 && declared <= limit) {
            if (!reservation.add(declared, body_budget())) busy = true;
            else body.reserve(size_t(declared));
        }
        const bool ok = !busy && reader([&](const char* data, size_t n) {
            total += n;
            if (total <= limit) {
                if (total > reservation.held && !reservation.add(total - reservation.held, body_budget())) {
                    busy = true;
                    return false;
                }
                body.append(data, n);
                return true;
            }
            if (!body.empty()) std::string().swap(body);
            return total <= drain_limit;
        });
        if (busy) {
            res.headers.clear();
            send_unavailable(res, Reject::bodies_in_flight,
                             "request bodies in progress hold " + std::to_string(body_bytes.load()) +
                                 " bytes (limit " + std::to_string(body_budget()) + ")",
                             1);
            close_after(res);
            return false;
        }
        if (ok && total <= limit) return true;
        const bool over = total > limit || res.status == 413;
        res.headers.clear();
        if (auto cut = server.cutoff_problem(GuardedServer::current_cutoff())) {
            send_problem(res, *cut, false);  // a body too slow, or a chunk line too long
        } else if (over) {
            send_problem(res, too_large(total > limit ? (declared > limit ? declared : UINT64_MAX) : declared), false);
        } else {
            send_problem(res, problem(400, "bad-request", "Bad request", "the request body could not be read"), false);
        }
        if (!ok) close_after(res);
        return false;
    }

    const Engine* engine_or_503(Response& res) {
        if (stopping.load()) {
            send_unavailable(res, Reject::shutting_down, "the server is shutting down", 1);
            return nullptr;
        }
        const Engine* e = engine.load();
        if (!e) send_unavailable(res, Reject::not_ready, "the OpenCL kernels are being built", 1);
        return e;
    }

    enum class Kind { mesh, volume, preview };
    void handle_mesh(const Request& req, Response& res, std::string& body) { handle_output(req, res, body, Kind::mesh); }

    // POST /v1/flows: the particle flow of a spec (+ "flow" parameters): the JSON document
    // of trails and stats (engine Format::flow), computed once per key on the worker pool
    // and cached like any asset (/v1/assets/<key>.json).
    void handle_flow(const Request& req, Response& res, std::string& body) {
        const Clock::time_point t0 = request_start();
        json doc = parse_body(body);
        std::string().swap(body);
        auto spec = std::make_shared<spec::TreeSpec>(spec::parse(doc, limits));
        doc = json();
        if (spec->format)
            throw Problem(422, "invalid-spec", "Invalid tree spec", "POST /v1/flows answers JSON; \"format\" is for meshes and volumes",
                          "/format");
        if (!spec->lod.empty())
            throw Problem(422, "invalid-spec", "Invalid tree spec", "levels of detail are meshes: \"lod\" applies to POST /v1/meshes",
                          "/lod");
        if (spec->bark.surface != spec::BarkSurface::implicit)
            throw Problem(422, "invalid-spec", "Invalid tree spec",
                          "geometric bark is a mesh: \"bark\" with a surface other than \"implicit\" applies to POST /v1/meshes",
                          "/bark/surface");
        const auto accept = parse_accept(req.get_header_value("Accept").empty() ? "*/*" : req.get_header_value("Accept"));
        if (quality(accept, kJson) <= 0) {
            send_problem(res, problem(406, "not-acceptable", "Not acceptable", std::string("flows are available as ") + kJson),
                         false);
            return;
        }
        const Engine* eng = engine_or_503(res);
        if (!eng) return;
        const RequestKey k = eng->key_for(*spec, Format::flow);
        cache::Entry entry;
        bool hit = false;
        StageTimes times;
        if (std::optional<cache::Entry> e = store->get(k.key)) {
            entry = std::move(*e);
            hit = true;
        } else {
            std::shared_ptr<const MeshOutcome> out = await_mesh(k.key, spec, Format::flow, res);
            if (!out) return;
            if (out->error) std::rethrow_exception(out->error);
            entry = out->entry;
            hit = !out->computed;
            times = out->times;
        }
        const std::string asset = std::string(kAssetPrefix) + k.key + ".json";
        res.set_header("Location", asset);
        res.set_header("Content-Location", asset);
        res.set_header("Cache-Control", "no-store");
        // The gzip copy for clients that take it, as GET /v1/assets serves it.
        const bool gzipped = entry.gzip && accepts_gzip(req.get_header_value("Accept-Encoding"));
        res.set_header("Vary", "Accept-Encoding");
        res.set_header("ETag", "\"" + k.key + (gzipped ? "-gzip\"" : "\""));
        if (gzipped) res.set_header("Content-Encoding", "gzip");
        res.set_header("X-Cambium-Key", k.key);
        res.set_header("X-Cambium-Skeleton-Hash", k.skeleton_hash);
        res.set_header("X-Cambium-Cache", hit ? "hit" : "miss");
        std::string timing = "total;dur=" + fmt_ms(ms_between(t0, Clock::now()));
        if (!hit) timing += ", flow;dur=" + fmt_ms(times.grid_ms + times.kernel_ms) + ", encode;dur=" + fmt_ms(times.encode_ms);
        res.set_header("Server-Timing", timing);
        res.status = 200;
        auto bytes = gzipped ? entry.gzip : entry.bytes;
        if (!bytes || bytes->empty()) {
            res.set_content(std::string("{}"), kJson);
            return;
        }
        stream_bytes(res, bytes, kJson);
    }
    void handle_volume(const Request& req, Response& res, std::string& body) { handle_output(req, res, body, Kind::volume); }

    // POST /v1/batches: a forest scene, validated (422 naming the JSON pointer) and
    // persisted before the answer: 202 with the operation and its Location.
    void handle_batch(const Request&, Response& res, std::string& body) {
        auto doc = std::make_shared<const json>(parse_body(body));
        std::string().swap(body);
        if (!engine_or_503(res)) return;
        const batch::PlanResult planned = batches->plan(doc);  // on the planner's threads; Problem 422 / 503
        json op;
        bool submitted = false;
        if (shared) {
            try {
                op = shared->submit(*doc, planned.plan);  // any replica can answer it and take its trees
                submitted = true;
            } catch (const batch::SharedBatches::Unavailable& e) {
                std::fprintf(stderr, "cambiumd: %s: the batch runs on this replica alone\n", e.what());
            }
        }
        if (!submitted) op = batches->submit(*doc, planned);
        const std::string id = op["name"].get<std::string>().substr(std::char_traits<char>::length("operations/"));
        res.set_header("Location", "/v1/operations/" + id);
        res.set_header("Server-Timing", "plan-queue;dur=" + fmt_ms(planned.wait_ms) + ", plan;dur=" + fmt_ms(planned.ms) +
                                            ";desc=\"" + std::to_string(planned.work) + " work units\"");
        res.set_header("Cache-Control", "no-store");
        send_json(res, 202, op);
    }

    // The token of "Authorization: Bearer <token>" (RFC 6750; scheme case-insensitive).
    static bool bearer(const Request& req, std::string& token) {
        if (req.get_header_value_count("Authorization") != 1) return false;
        const std::string v = req.get_header_value("Authorization");
        if (v.size() < 8 || !std::equal(v.begin(), v.begin() + 7, "bearer ", [](char a, char b) {
                return std::tolower(static_cast<unsigned char>(a)) == b;
            }))
            return false;
        size_t b = 7;
        while (b < v.size() && v[b] == ' ') ++b;
        size_t e = v.size();
        while (e > b && v[e - 1] == ' ') --e;
        token = v.substr(b, e - b);
        return !token.empty();
    }
    static void unauthorized(Response& res, const std::string& detail) {
        res.set_header("WWW-Authenticate", "Bearer realm=\"cambium\"");
        send_problem(res, problem(401, "unauthorized", "Unauthorized", detail), false);
    }
    // The operators' token (--admin-token-file): 401 without a bearer token, 403 with
    // another; true when it is the operators'.
    bool operator_authorized(const Request& req, Response& res) {
        std::string token;
        if (!bearer(req, token)) {
            unauthorized(res, "this needs Authorization: Bearer <the operators' token>");
            return false;
        }
        if (!batch::token_matches(admin_token_sha256, token)) {
            send_problem(res, problem(403, "forbidden", "Forbidden", "the token is not the operators' token"), false);
            return false;
        }
        return true;
    }

    // GET /v1/operations?page_size=N&page_token=T (AIP-158): newest first, this replica's
    // operations and (with --redis) the shared ones merged; page_size 0 or absent is 50,
    // beyond 1000 it is 1000; "next_page_token" while more remain.
    void list_operations(const Request& req, Response& res) {
        size_t page_size = 50;
        if (req.has_param("page_size")) {
            const std::string v = req.get_param_value("page_size");
            long long n = -1;
            if (!v.empty() && v.size() <= 9 && std::all_of(v.begin(), v.end(), [](char c) { return c >= '0' && c <= '9'; }))
                n = std::stoll(v);
            if (n < 0) {
                send_problem(res, problem(400, "invalid-argument", "Invalid argument",
                                          "page_size must be a non-negative integer, got \"" + v.substr(0, 40) + "\""),
                             false);
                return;
            }
            page_size = n == 0 ? 50 : std::min<size_t>(size_t(n), 1000);
        }
        batch::ListCursor cursor;
        const bool paged = req.has_param("page_token") && !req.get_param_value("page_token").empty();
        if (paged && !batch::parse_page_token(req.get_param_value("page_token"), cursor)) {
            send_problem(res, problem(400, "invalid-argument", "Invalid argument",
                                      "page_token is not one this service gave (take next_page_token as it is)"),
                         false);
            return;
        }
        // One more than the page: whether a next page exists.
        std::vector<batch::ListedOperation> all = batches->list_page(paged ? &cursor : nullptr, page_size + 1);
        if (shared) {
            try {
                for (auto& o : shared->list_page(paged ? &cursor : nullptr, page_size + 1)) all.push_back(std::move(o));
            } catch (const std::exception&) {
                // Redis unavailable: this replica's own operations only
            }
        }
        // Local and shared operations are disjoint (a batch is submitted to one or the other).
        std::sort(all.begin(), all.end(), [](const auto& a, const auto& b) {
            return batch::listed_before(a.create_time, a.id, b.create_time, b.id);
        });
        json ops = json::array();
        const size_t n = std::min(page_size, all.size());
        for (size_t i = 0; i < n; ++i) ops.push_back(std::move(all[i].op));
        json out = {{"operations", ops}};
        if (all.size() > page_size)
            out["next_page_token"] = batch::page_token({all[n - 1].create_time, all[n - 1].id});
        send_json(res, 200, out);
    }

    // GET /v1/operations (AIP-151 ListOperations), GET and DELETE /v1/operations/{id}
    // (DELETE cancels: the operation ends with error code 1, CANCELLED, and stays readable
    // until it expires).
    void handle_operation(const Request& req, Response& res) {
        res.set_header("Cache-Control", "no-store");
        if (!engine.load()) {
            send_unavailable(res, Reject::not_ready, "the OpenCL kernels are being built", 1);
            return;
        }
        if (req.path == "/v1/operations") {
            if (admin_token_sha256.empty()) {
                send_problem(res, problem(403, "forbidden", "Forbidden",
                                          "listing operations is for operators: cambiumd was started without "
                                          "--admin-token-file"),
                             false);
                return;
            }
            if (!operator_authorized(req, res)) return;
            list_operations(req, res);
            return;
        }
        const std::string id = req.path.substr(std::char_traits<char>::length("/v1/operations/"));
        if (!batch::BatchManager::valid_id(id)) {
            send_problem(res, problem(404, "not-found", "Not found", "operations are /v1/operations/<32 lowercase hex>"),
                         false);
            return;
        }
        std::string token;
        bool admin = false;
        if (req.method == "DELETE") {
            if (!bearer(req, token)) {
                unauthorized(res, "DELETE needs Authorization: Bearer <the cancel_token of the batch's 202 answer>");
                return;
            }
            admin = !admin_token_sha256.empty() && batch::token_matches(admin_token_sha256, token);
        }
        std::optional<json> op;
        try {
            op = req.method == "DELETE" ? batches->cancel(id, token, admin) : batches->get(id);
        } catch (const Problem& p) {  // 403: not this operation's token
            send_problem(res, p, false);
            return;
        }
        if (!op && shared) {
            try {
                op = req.method == "DELETE" ? shared->cancel(id, token, admin) : shared->get(id);
            } catch (const Problem& p) {
                send_problem(res, p, false);
                return;
            } catch (const std::exception& e) {
                send_unavailable(res, Reject::not_ready,
                                 std::string("shared batch operations are unavailable: ") + e.what(), 2);
                return;
            }
        }
        if (!op) {
            send_problem(res, problem(404, "not-found", "Not found", "no operation " + id + " (unknown or expired)"),
                         false);
            return;
        }
        send_json(res, 200, *op);
    }

    // POST /v1/previews: a .png picture of the tree (engine Format::png), sphere-traced.
    void handle_preview(const Request& req, Response& res, std::string& body) { handle_output(req, res, body, Kind::preview); }

    // POST /v1/meshes (a .glb or .drc mesh) and POST /v1/volumes (a .vdb level set): the
    // same flow, key, cache, flights and answer shapes; only the engine's output differs.
    // What an output request answers: the format, and whether the bytes themselves (else
    // the JSON metadata), from the route, the spec's "format" and Accept. nullopt when
    // Accept takes neither (res holds the 406); Problem 422 for a spec the route cannot
    // answer.
    struct OutputChoice {
        Format fmt = Format::glb;
        bool bytes_out = false;
    };
    static std::optional<OutputChoice> choose_output(Kind kind, const spec::TreeSpec& s, const std::string& accept_header,
                                                     Response& res) {
        const auto accept = parse_accept(accept_header.empty() ? "*/*" : accept_header);
        const double q_json = quality(accept, kJson);
        auto invalid = [](const std::string& detail, const char* pointer) {
            return Problem(422, "invalid-spec", "Invalid tree spec", detail, pointer);
        };
        auto not_acceptable = [&](const std::string& what) {
            send_problem(res, problem(406, "not-acceptable", "Not acceptable", what), false);
            return std::nullopt;
        };
        if (kind != Kind::mesh) {
            if (s.bark.surface != spec::BarkSurface::implicit)
                throw invalid("geometric bark is a mesh: \"bark\" with a surface other than \"implicit\" applies to POST /v1/meshes",
                              "/bark/surface");
            if (!s.lod.empty()) throw invalid("levels of detail are meshes: \"lod\" applies to POST /v1/meshes", "/lod");
            // One format per route: the route's own type, or JSON.
            const bool preview = kind == Kind::preview;
            const char* name = preview ? "png" : "vdb";
            if (s.format && *s.format != name)
                throw invalid(std::string(preview ? "POST /v1/previews" : "POST /v1/volumes") + " answers \"" + name +
                                  "\"; for a " + *s.format + (preview ? " use POST /v1/meshes or /v1/volumes" : " mesh use POST /v1/meshes"),
                              "/format");
            const char* type = preview ? kPngType : kDrcType;  // a volume is application/octet-stream
            const double q = quality(accept, type);
            if (std::max(q_json, q) <= 0)
                return not_acceptable(std::string(preview ? "a preview" : "a volume") + " is available as " + kJson + " or " +
                                      type + (preview ? "" : " (vdb)"));
            return OutputChoice{preview ? Format::png : Format::vdb, q > q_json};
        }
        if (s.format && *s.format == "vdb") throw invalid("a vdb volume comes from POST /v1/volumes", "/format");
        if (s.format && *s.format == "png") throw invalid("a png preview comes from POST /v1/previews", "/format");
        const double q_glb = quality(accept, kGlbType), q_drc = quality(accept, kDrcType);
        if (s.format) {
            const Format fmt = format_from_name(*s.format);  // drc with meshopt: rejected by spec::parse
            const double q = fmt == Format::glb ? q_glb : q_drc;
            if (std::max(q_json, q) <= 0)
                return not_acceptable(std::string("a ") + format_name(fmt) + " mesh is available as " + kJson + " or " +
                                      (fmt == Format::glb ? kGlbType : kDrcType));
            return OutputChoice{fmt, q > q_json};
        }
        if (std::max({q_json, q_glb, q_drc}) <= 0)
            return not_acceptable(std::string("meshes are available as ") + kJson + ", " + kGlbType + " (glb) or " + kDrcType +
                                  " (drc)");
        if (q_glb <= q_json && q_drc <= q_json) return OutputChoice{Format::glb, false};
        const Format fmt = q_glb >= q_drc ? Format::glb : Format::drc;
        if (fmt == Format::drc && s.compression == spec::Compression::meshopt)
            throw invalid("\"meshopt\" compresses a glb; this request accepts only a drc (Draco by definition)", "/compression");
        return OutputChoice{fmt, true};
    }

    // The cached result of k (made on any device, with every level of detail it lists), or
    // the compute's through the gate. nullopt when res holds a 503/504.
    struct Produced {
        cache::Entry entry;
        bool hit = false, computed_here = false;
        StageTimes times;
        double wait_ms = 0;
    };
    std::optional<Produced> lookup_or_compute(RequestKey& k, const std::shared_ptr<spec::TreeSpec>& spec, Format fmt,
                                              Response& res) {
        Produced p;
        std::optional<cache::Entry> cached = store->get(k.key);
        // Made on another device (batch work runs on all of them): that result is served.
        for (size_t d = 1; !cached && d < engines.size(); ++d) {
            RequestKey other = engines[d]->rekey(k);
            if ((cached = store->get(other.key))) k = std::move(other);
        }
        if (cached && !levels_cached(cached->meta)) {
            store->erase(k.key);  // a level was evicted: make the whole chain again
            cached.reset();
        }
        if (cached) {
            p.entry = std::move(*cached);
            p.hit = true;
            return p;
        }
        const Clock::time_point tw = Clock::now();
        std::shared_ptr<const MeshOutcome> out = await_mesh(k.key, spec, fmt, res);
        if (!out) return std::nullopt;
        p.wait_ms = ms_between(tw, Clock::now());
        if (out->error) std::rethrow_exception(out->error);
        p.entry = out->entry;
        p.hit = !out->computed;
        p.times = out->times;
        p.computed_here = out->computed;
        return p;
    }

    // POST /v1/meshes, /v1/volumes, /v1/previews: parse, choose the answer, key, the
    // cache or the gate, then the metadata or the bytes.
    void handle_output(const Request& req, Response& res, std::string& body, Kind kind) {
        const Clock::time_point t0 = request_start();
        json doc = parse_body(body);
        std::string().swap(body);
        auto spec = std::make_shared<spec::TreeSpec>(spec::parse(doc, limits));
        doc = json();
        const Clock::time_point t_parsed = Clock::now();
        const std::optional<OutputChoice> choice = choose_output(kind, *spec, req.get_header_value("Accept"), res);
        if (!choice) return;
        const Format fmt = choice->fmt;

        const Engine* eng = engine_or_503(res);
        if (!eng) return;
        RequestKey k = eng->key_for(*spec, fmt);
        const Clock::time_point t_key = Clock::now();
        std::optional<Produced> made = lookup_or_compute(k, spec, fmt, res);
        if (!made) return;  // res holds the 503/504
        metrics.count_mesh_result(made->hit);
        const Clock::time_point t_end = Clock::now();

        const std::string ext = format_name(fmt);
        const std::string asset = std::string(kAssetPrefix) + k.key + "." + ext;
        json timings = {{"parse", round3(ms_between(t0, t_parsed))},
                        {"key", round3(ms_between(t_parsed, t_key))},
                        {"wait", round3(made->wait_ms)}};
        if (made->computed_here) {
            const StageTimes& times = made->times;
            timings["skeleton"] = round3(times.skeleton_ms);
            timings["build"] = round3(times.build_ms);
            timings["evaluate"] = round3(times.evaluate_ms());
            timings["mesh"] = round3(times.mesh_ms());
            timings["encode"] = round3(times.encode_ms);
        }
        timings["total"] = round3(ms_between(t0, t_end));
        std::string server_timing;
        for (const auto& [name, v] : timings.items()) {
            if (!server_timing.empty()) server_timing += ", ";
            server_timing += name + ";dur=" + fmt_ms(v.get<double>());
        }
        res.set_header("Server-Timing", server_timing);
        res.set_header("Location", asset);
        if (choice->bytes_out) res.set_header("Content-Location", asset);
        res.set_header("Cache-Control", "no-store");
        if (choice->bytes_out) answer_bytes(req, res, k, fmt, *made);
        else answer_metadata(res, k, kind, spec, *made, asset, timings);
    }

    // The JSON answer of an output request.
    void answer_metadata(Response& res, const RequestKey& k, Kind kind, const std::shared_ptr<spec::TreeSpec>& spec,
                         const Produced& made, const std::string& asset, const json& timings) {
        const json& meta = made.entry.meta;
        json j = {{"key", k.key},
                  {"asset", asset},
                  {"skeleton_hash", k.skeleton_hash},
                  {"format", asset.substr(asset.rfind('.') + 1)},
                  {"bytes", made.entry.bytes ? made.entry.bytes->size() : 0}};
        if (kind == Kind::volume) {
            j["active_voxels"] = meta.value("active_voxels", 0);
            j["grids"] = meta.value("grids", json::array());
            j["voxel_size"] = spec->mesh.voxel_size;
        } else if (kind == Kind::preview) {
            j["width"] = meta.value("width", 0);
            j["height"] = meta.value("height", 0);
            j["hit_fraction"] = meta.value("hit_fraction", 0.0);
        } else {
            j["compression"] = meta.value("compression", std::string("draco"));
            j["vertices"] = meta.value("vertices", 0);
            j["triangles"] = meta.value("triangles", 0);
            if (meta.contains("uv")) j["uv"] = meta["uv"];
            if (meta.contains("bark")) j["bark"] = meta["bark"];
            for (const char* m : {"deviation", "surface", "lods", "lod_levels_requested", "quantization"})
                if (meta.contains(m)) j[m] = meta[m];
            if (spec->thumbnail) {
                const std::string thumb = thumbnail(spec, res);
                if (thumb.empty()) return;  // res holds the 503/504
                j["thumbnail"] = thumb;
            }
        }
        j.update(json{{"internodes", meta.value("internodes", 0)},
                      {"primitives", meta.value("primitives", 0)},
                      {"bounds", meta.value("bounds", json::object())},
                      {"cache", made.hit ? "hit" : "miss"},
                      {"timings_ms", timings}});
        send_json(res, 200, j);
    }

    // The bytes of an output request (Accept asked for them), with the metadata in
    // X-Cambium-* headers and the gzip copy for a client that takes it.
    void answer_bytes(const Request& req, Response& res, const RequestKey& k, Format fmt, const Produced& made) {
        const json& meta = made.entry.meta;
        const json bounds = meta.value("bounds", json::object());
        std::string b;
        for (const char* side : {"min", "max"})
            if (bounds.contains(side))
                for (const auto& v : bounds[side]) b += (b.empty() ? "" : ",") + json(v).dump();
        const bool gzipped = made.entry.gzip && accepts_gzip(req.get_header_value("Accept-Encoding"));
        const std::string ext = format_name(fmt);
        res.set_header("Vary", "Accept-Encoding");
        res.set_header("ETag", "\"" + k.key + (gzipped ? "-gzip\"" : "\""));
        if (gzipped) res.set_header("Content-Encoding", "gzip");
        res.set_header("X-Cambium-Key", k.key);
        res.set_header("X-Cambium-Skeleton-Hash", k.skeleton_hash);
        res.set_header("X-Cambium-Format", ext);
        res.set_header("X-Cambium-Bytes", std::to_string(made.entry.bytes ? made.entry.bytes->size() : 0));
        res.set_header("X-Cambium-Vertices", std::to_string(meta.value("vertices", 0)));
        res.set_header("X-Cambium-Triangles", std::to_string(meta.value("triangles", 0)));
        res.set_header("X-Cambium-Internodes", std::to_string(meta.value("internodes", 0)));
        res.set_header("X-Cambium-Bounds", b);
        res.set_header("X-Cambium-Cache", made.hit ? "hit" : "miss");
        if (fmt == Format::glb) res.set_header("X-Cambium-Compression", meta.value("compression", std::string("draco")));
        res.status = 200;
        stream_bytes(res, gzipped ? made.entry.gzip : made.entry.bytes,
                     fmt == Format::glb ? kGlbType : fmt == Format::png ? kPngType : kDrcType);
    }

    // "thumbnail": true on a mesh request: the preview of the same spec (the asset POST
    // /v1/previews gives for it, so the two share the cache), made on the worker pool when
    // missing. Returns its asset path, or "" when res holds a 503/504.
    std::string thumbnail(const std::shared_ptr<spec::TreeSpec>& spec, Response& res) {
        const Engine* eng = engine.load();
        const RequestKey pk = eng->key_for(*spec, Format::png);
        if (!store->get(pk.key)) {
            std::shared_ptr<const MeshOutcome> out = await_mesh(pk.key, spec, Format::png, res);
            if (!out) return "";
            if (out->error) std::rethrow_exception(out->error);
        }
        return std::string(kAssetPrefix) + pk.key + ".png";
    }

    // Joins the flight computing `key`, or starts one on the worker pool; waits within the
    // request's time budget. Null (with res set to 503/504) when there is no answer.
    // The work of a flight: fills the outcome (entry, times, computed), polling `cancelled`
    // (true once nobody waits for it) at its natural boundaries.
    using ComputeWork = std::function<void(MeshOutcome&, const CancelCheck& cancelled)>;

    // A mesh, volume, preview or flow of `key`: the cache's single flight behind the gate.
    std::shared_ptr<const MeshOutcome> await_mesh(const std::string& key, std::shared_ptr<const spec::TreeSpec> spec,
                                                  Format fmt, Response& res) {
        return await_compute(key, res, [this, spec, fmt, key](MeshOutcome& out, const CancelCheck& cancelled) {
            bool hit = false;
            out.entry = store->get_or_compute(
                key,
                [&] {
                    fault.in_compute();
                    return compute_mesh(*spec, fmt, key, out.times, cancelled);
                },
                &hit);
            out.computed = !hit;
        });
    }

    // The one compute gate of every request that computes (meshes, volumes, previews,
    // flows, field queries): identical requests (the same non-empty `key`) join one flight;
    // beyond --max-waiting waiters, or with the worker queue full, 503 with Retry-After;
    // past the time budget 504, and a compute nobody waits for any more is cancelled at its
    // next check; at shutdown 503. nullptr when `res` has been answered.
    std::shared_ptr<const MeshOutcome> await_compute(std::string key, Response& res, ComputeWork work) {
        if (key.empty()) key = "unshared:" + std::to_string(next_unshared.fetch_add(1));  // never joined
        std::shared_ptr<MeshFlight> flight;
        {
            std::lock_guard<std::mutex> lk(flights_mu);
            if (waiting.load() >= opt.max_waiting) {
                send_unavailable(res, Reject::too_many_waiting,
                                 std::to_string(opt.max_waiting) + " requests are already waiting for computes",
                                 retry_after_s());
                return nullptr;
            }
            auto it = flights.find(key);
            if (it != flights.end() && !it->second->cancel.load()) {
                flight = it->second;
                metrics.count_join();
            } else {
                flight = std::make_shared<MeshFlight>();
                flights[key] = flight;  // replaces a cancelled flight of the key
                WorkerPool::Job job;
                job.run = [this, flight, key, work = std::move(work)] { run_flight(flight, key, work); };
                job.cancel = [this, flight, key] { finish_mesh(flight, key, nullptr); };
                if (!pool->try_submit(std::move(job))) {
                    flights.erase(key);
                    if (stopping.load()) {
                        send_unavailable(res, Reject::shutting_down, "the server is shutting down", 1);
                    } else {
                        send_unavailable(res, Reject::queue_full,
                                         "the compute queue is full (" + std::to_string(pool->workers()) + " running, " +
                                             std::to_string(pool->queue_capacity()) + " queued)",
                                         retry_after_s());
                    }
                    return nullptr;
                }
            }
            ++flight->waiters;
            ++waiting;
        }
        const std::future_status st = flight->future.wait_until(deadline());
        --waiting;
        if (st != std::future_status::ready) {
            bool last = false;
            {
                std::lock_guard<std::mutex> lk(flights_mu);
                // Nobody waits for it any more: the compute stops at its next stage, brick
                // chunk or flow step. Under the lock: a request joins only a flight not
                // cancelled (else it starts its own).
                last = --flight->waiters == 0;
                if (last) flight->cancel = true;
            }
            metrics.count_timeout();
            send_problem(res, problem(504, "time-budget-exceeded", "Time budget exceeded",
                                      "no answer within the time budget of " + fmt_ms(opt.time_budget_s) +
                                          (last ? " s; the compute is cancelled" : " s; the compute goes on for the other requests waiting for it")),
                         false);
            return nullptr;
        }
        std::shared_ptr<const MeshOutcome> out = flight->future.get();
        if (out->cancelled) {
            send_unavailable(res, Reject::shutting_down, "the server is shutting down", 1);
            return nullptr;
        }
        return out;
    }

    void finish_mesh(const std::shared_ptr<MeshFlight>& flight, const std::string& key,
                     std::shared_ptr<MeshOutcome> out) {
        if (!out) {
            out = std::make_shared<MeshOutcome>();
            out->cancelled = true;
        }
        {
            std::lock_guard<std::mutex> lk(flights_mu);
            auto it = flights.find(key);
            if (it != flights.end() && it->second == flight) flights.erase(it);
        }
        flight->promise.set_value(std::move(out));
    }

    void run_flight(const std::shared_ptr<MeshFlight>& flight, const std::string& key, const ComputeWork& work) {
        auto out = std::make_shared<MeshOutcome>();
        bool abandoned = false;
        {
            std::lock_guard<std::mutex> lk(flights_mu);
            abandoned = flight->waiters == 0;  // everyone gave up while it was queued
        }
        if (abandoned) {
            finish_mesh(flight, key, nullptr);
            return;
        }
        try {
            ComputeWatch::Scope watched(watch, key);
            work(*out, [flight] { return flight->cancel.load(); });
        } catch (const Problem&) {
            out->error = std::current_exception();
        } catch (const Cancelled&) {
            metrics.count_cancelled();
            std::fprintf(stderr, "cambiumd: compute of %s cancelled: every request for it ran out of time\n", key.c_str());
            out->cancelled = true;
        } catch (const std::exception& e) {
            std::fprintf(stderr, "cambiumd: compute of %s failed: %s\n", key.c_str(), e.what());
            metrics.count_compute_failure();
            out->error = std::current_exception();
        }
        finish_mesh(flight, key, std::move(out));
    }

    // Every level of detail a base entry lists is still in the cache (and is touched, so
    // that a chain in use stays together in the LRU order).
    bool levels_cached(const json& meta) {
        auto it = meta.find("lods");
        if (it == meta.end()) return true;
        for (const json& l : *it) {
            if (l.value("level", 0) == 0) continue;
            const std::string key = l.value("key", "");
            if (!cache::Store::valid_key(key) || !store->get(key)) return false;
        }
        return true;
    }

    // Levels of detail: every level after the base is put in the cache as its own asset
    // (before the base's entry, which lists them, is stored by the caller); returns the
    // base's "lods" and "quantization" members.
    json store_lods(MeshResult& r, const spec::TreeSpec& s, Format fmt) {
        const std::string ext = format_name(fmt);
        json lods = json::array();
        lods.push_back({{"level", 0},
                        {"key", r.key},
                        {"asset", std::string(kAssetPrefix) + r.key + "." + ext},
                        {"vertices", r.mesh.vertex_count()},
                        {"triangles", r.mesh.triangle_count()},
                        {"bytes", r.bytes.size()},
                        {"voxel_size", s.mesh.voxel_size}});
        for (size_t i = 0; i < r.lods.size(); ++i) {
            LodResult& l = r.lods[i];
            json level = {{"level", i + 1},
                          {"key", l.key},
                          {"asset", std::string(kAssetPrefix) + l.key + "." + ext},
                          {"vertices", l.vertices},
                          {"triangles", l.triangles},
                          {"bytes", l.bytes.size()},
                          {"voxel_size", l.level.voxel_size > 0 ? l.level.voxel_size : s.mesh.voxel_size}};
            if (l.level.ratio > 0) level["ratio"] = l.level.ratio;
            if (l.level.error > 0) {
                level["error"] = l.level.error;
                level["deviation"] = l.deviation;
            }
            if (l.fell_back) level["simplified"] = false;
            level["compute_ms"] = round3(l.ms);
            cache::Entry e;
            e.meta = {{"key", l.key},
                      {"skeleton_hash", r.skeleton_hash},
                      {"format", ext},
                      {"bytes", l.bytes.size()},
                      {"vertices", l.vertices},
                      {"triangles", l.triangles},
                      {"internodes", r.internodes},
                      {"primitives", r.primitives},
                      {"lod", {{"level", i + 1}, {"base", r.key}}}};
            e.bytes = std::make_shared<const std::vector<uint8_t>>(std::move(l.bytes));
            store->put(l.key, e);
            lods.push_back(std::move(level));
        }
        // bits 0: a meshopt chain with float positions (no grid)
        const double step = r.quantization_bits > 0
                                ? double(r.quantization_range) / double((uint64_t(1) << r.quantization_bits) - 1)
                                : 0.0;
        return {{"lods", lods},
                {"lod_levels_requested", s.lod.size()},
                {"quantization",
                 {{"position_bits", r.quantization_bits},
                  {"origin", {r.quantization_origin[0], r.quantization_origin[1], r.quantization_origin[2]}},
                  {"range", r.quantization_range},
                  {"step", step}}}};
    }

    cache::Entry compute_mesh(const spec::TreeSpec& s, Format fmt, const std::string& key, StageTimes& times,
                              CancelCheck cancelled = {}) {
        return compute_mesh_on(*engine.load(), s, fmt, key, times, std::move(cancelled));
    }

    // The cache entry of (s, fmt) made by `eng` (any device's engine), whose key is `key`.
    cache::Entry compute_mesh_on(const Engine& engine_d, const spec::TreeSpec& s, Format fmt, const std::string& key,
                                 StageTimes& times, CancelCheck cancelled = {}) {
        if (opt.debug_compute_delay_ms) {  // a cancellable sleep (in 10 ms steps)
            const Clock::time_point until = Clock::now() + std::chrono::milliseconds(opt.debug_compute_delay_ms);
            while (Clock::now() < until) {
                throw_if_cancelled(cancelled);
                std::this_thread::sleep_for(std::min<Clock::duration>(std::chrono::milliseconds(10), until - Clock::now()));
            }
        }
        const Engine* eng = &engine_d;
        const Clock::time_point t0 = Clock::now();
        RunOptions ro;
        ro.format = fmt;
        ro.cancelled = std::move(cancelled);
        MeshResult r = eng->run(s, ro);
        if (r.key != key)
            throw std::logic_error("engine key mismatch: key_for gave " + key + ", run gave " + r.key);
        times = r.times;
        metrics.observe_mesh_compute(r.times, ms_between(t0, Clock::now()) * 1e-3);
        json meta = {{"key", r.key},
                     {"skeleton_hash", r.skeleton_hash},
                     {"format", format_name(fmt)},
                     {"compression", fmt == Format::glb ? spec::compression_name(s.compression) : "draco"},
                     {"bytes", r.bytes.size()},
                     {"vertices", r.mesh.vertex_count()},
                     {"triangles", r.mesh.triangle_count()},
                     {"internodes", r.internodes},
                     {"primitives", r.primitives},
                     {"active_voxels", r.active_voxels},
                     {"bounds",
                      {{"min", {float_json(r.lo[0]), float_json(r.lo[1]), float_json(r.lo[2])}},
                       {"max", {float_json(r.hi[0]), float_json(r.hi[1]), float_json(r.hi[2])}}}},
                     {"compute_ms", round3(r.times.total_ms())}};
        if (fmt == Format::glb || fmt == Format::drc) {
            json surf = {{"voxel_size", r.mesh_voxel}};
            if (r.max_triangles > 0) surf["max_triangles"] = r.max_triangles;
            else surf["max_error"] = r.max_error;
            if (r.deviation >= 0) {
                meta["deviation"] = r.deviation;
                surf["error_met"] = r.error_met;
            }
            meta["surface"] = std::move(surf);
        }
        if (!r.lods.empty() || !s.lod.empty()) meta.update(store_lods(r, s, fmt));
        if (r.bark_coverage >= 0)
            meta["bark"] = {{"surface", spec::bark_surface_name(s.bark.surface)},
                            {"triangles", r.bark_triangles},
                            {"features", r.bark_features},
                            {"coverage", round3(r.bark_coverage)}};
        if (fmt == Format::png) {
            meta["width"] = r.width;
            meta["height"] = r.height;
            meta["hit_fraction"] = round3(r.hit_fraction);
        }
        if (r.uv_coverage >= 0)
            meta["uv"] = {{"source", "flow"},
                          {"coverage", round3(r.uv_coverage)},
                          {"u_period", r.uv_period},
                          {"anisotropy_median", round3(r.uv_anisotropy_median)},
                          {"anisotropy_p90", round3(r.uv_anisotropy_p90)},
                          {"seam_triangles", round3(r.uv_seam_fraction)},
                          {"tips_total", r.tips_total},
                          {"tips_reached", r.tips_reached}};
        if (fmt == Format::vdb) {
            json grids = json::array({"surface"});
            if (s.volume.fog) grids.push_back("density");
            if (s.volume.uv) grids.push_back("uv");
            meta["grids"] = grids;
        }
        cache::Entry e;
        e.bytes = std::make_shared<const std::vector<uint8_t>>(std::move(r.bytes));
        e.meta = std::move(meta);
        return e;
    }

    void handle_field(const Request&, Response& res, std::string& body) {
        json doc = parse_body(body);
        std::string().swap(body);
        if (!doc.is_object()) spec::parse(doc, gridless_limits());  // reports the top-level type
        auto it = doc.find("points");
        if (it == doc.end())
            throw problem(422, "invalid-request", "Invalid request", "missing required field \"points\"", "/points");
        if (!it->is_array())
            throw problem(422, "invalid-request", "Invalid request",
                          std::string("points must be an array of [x, y, z], got ") + it->type_name(), "/points");
        if (it->size() > opt.max_points)
            throw problem(422, "limit-exceeded", "Limit exceeded",
                          std::to_string(it->size()) + " points exceed the limit of " + std::to_string(opt.max_points),
                          "/points");
        auto points = std::make_shared<std::vector<std::array<double, 3>>>();
        points->reserve(it->size());
        for (size_t i = 0; i < it->size(); ++i) {
            const json& p = (*it)[i];
            const std::string ptr = "/points/" + std::to_string(i);
            if (!p.is_array() || p.size() != 3)
                throw problem(422, "invalid-request", "Invalid request", "a point must be an array of 3 numbers", ptr);
            std::array<double, 3> v{};
            for (size_t d = 0; d < 3; ++d) {
                if (!p[d].is_number())
                    throw problem(422, "invalid-request", "Invalid request",
                                  std::string("must be a number, got ") + p[d].type_name(), ptr + "/" + std::to_string(d));
                v[d] = p[d].get<double>();
                if (!std::isfinite(v[d]))
                    throw problem(422, "invalid-request", "Invalid request", "must be a finite number",
                                  ptr + "/" + std::to_string(d));
                if (std::fabs(v[d]) > limits.max_coordinate)
                    throw problem(422, "limit-exceeded", "Limit exceeded",
                                  "|coordinate| exceeds the limit of " + fmt_ms(limits.max_coordinate),
                                  ptr + "/" + std::to_string(d));
            }
            points->push_back(v);
        }
        doc.erase("points");
        auto spec = std::make_shared<const spec::TreeSpec>(spec::parse(doc, gridless_limits()));
        doc = json();
        if (stopping.load()) {
            send_unavailable(res, Reject::shutting_down, "the server is shutting down", 1);
            return;
        }

        auto samples = std::make_shared<FieldSamples>();
        auto skeleton_hash = std::make_shared<std::string>();
        std::shared_ptr<const MeshOutcome> out =
            await_compute({}, res, [this, spec, points, samples, skeleton_hash](MeshOutcome&, const CancelCheck&) {
                fault.in_compute();
                if (opt.debug_compute_delay_ms)
                    std::this_thread::sleep_for(std::chrono::milliseconds(opt.debug_compute_delay_ms));
                const Clock::time_point t0 = Clock::now();
                *samples = Engine::sample_field(*spec, *points, skeleton_hash.get());
                metrics.observe_field_compute(ms_between(t0, Clock::now()) * 1e-3, points->size());
            });
        if (!out) return;
        if (out->error) std::rethrow_exception(out->error);
        const FieldSamples& f = *samples;
        json grads = json::array();
        for (const auto& g : f.gradients) grads.push_back({g[0], g[1], g[2]});
        json inside = json::array();
        for (bool b : f.inside) inside.push_back(b);
        res.set_header("Cache-Control", "no-store");
        send_json(res, 200,
                  {{"values", f.values},
                   {"gradients", std::move(grads)},
                   {"inside", std::move(inside)},
                   {"iso", f.iso},
                   {"skeleton_hash", *skeleton_hash},
                   {"model", spec::model_type_name(spec->model.type)}});
    }

    void handle_skeletons(const Request&, Response& res, std::string& body) {
        json doc = parse_body(body);
        std::string().swap(body);
        const spec::TreeSpec s = spec::parse(doc, gridless_limits());
        doc = json();
        const Skeleton sk = Skeleton::from_spec(s);
        const auto& nodes = sk.internodes();
        json arr = json::array();
        for (const Internode& n : nodes) {
            json children = json::array();
            for (uint32_t c : n.children) children.push_back(nodes[c].id);
            arr.push_back({{"id", n.id},
                           {"parent", n.parent < 0 ? json(nullptr) : json(nodes[size_t(n.parent)].id)},
                           {"start", n.start},
                           {"end", n.end},
                           {"base_radius", n.base_radius},
                           {"tip_radius", n.tip_radius},
                           {"parent_t", n.parent_t},
                           {"continuation", n.continuation},
                           {"children", std::move(children)}});
        }
        res.set_header("Cache-Control", "no-store");
        json out = {{"skeleton", {{"internodes", std::move(arr)}, {"root", nodes.empty() ? json(nullptr) : json(nodes[sk.root()].id)}}},
                    {"skeleton_hash", sk.hash()}};
        if (s.species) out["species"] = {{"name", s.species->name}, {"division", s.species->division}, {"bark", s.species->bark}};
        send_json(res, 200, out);
    }

    // ---- lifecycle ------------------------------------------------------------------

    void build_engine() {
        try {
            const Clock::time_point t0 = Clock::now();
            const auto runtimes = compute::Runtime::create_all(compute::Selector{opt.cl_platform, opt.cl_device});
            std::vector<const Engine*> ptrs;
            double build_ms = 0;
            for (const auto& rt : runtimes) {
                engines.push_back(std::make_unique<Engine>(rt, limits));
                ptrs.push_back(engines.back().get());
                build_ms += rt->build_ms();
            }
            batch::BatchOptions bo;
            bo.dir = opt.operations_dir;
            bo.ttl_s = opt.operation_ttl_s;
            bo.max_active = opt.max_batches;
            bo.limits.max_instances = size_t(opt.max_batch_instances);
            bo.limits.max_unique_trees = size_t(opt.max_batch_trees);
            bo.limits.max_work = size_t(opt.max_batch_work);
            bo.limits.max_cost = opt.max_batch_cost;
            bo.planner.threads = opt.plan_threads;
            bo.planner.max_queued = opt.max_batches;
            bo.planner.deadline_s = opt.plan_timeout_s;
            bo.max_finished = size_t(opt.max_operations);
            bo.max_finished_bytes = opt.max_operations_bytes;
            bo.on_disk_bytes = [this](uint64_t b) { store->set_reserved_disk_bytes(b); };
            batches = std::make_unique<batch::BatchManager>(
                bo, *store, ptrs,
                [this](size_t d, const spec::TreeSpec& s, const RequestKey& k, const CancelCheck& cancelled) {
                    StageTimes t;
                    try {
                        return compute_mesh_on(*engines[d], s, Format::glb, k.key, t, cancelled);
                    } catch (const Cancelled&) {
                        metrics.count_cancelled();  // its batch operation ended (DELETE)
                        throw;
                    }
                });
            const size_t resumed = batches->resume();
            if (redis) {
                batch::SharedOptions so;
                so.ttl_s = opt.operation_ttl_s;
                so.claim_idle_s = opt.batch_claim_idle_s;
                so.limits = bo.limits;
                so.replica = redis->options().replica;
                shared = std::make_unique<batch::SharedBatches>(
                    so, *store, redis, ptrs,
                    [this](size_t d, const spec::TreeSpec& s, const RequestKey& k, const CancelCheck&) {
                        StageTimes t;
                        return compute_mesh_on(*engines[d], s, Format::glb, k.key, t);
                    },
                    batches->scheduler());
            }
            engine.store(engines[0].get());
            std::string names;
            for (const auto& rt : runtimes) names += (names.empty() ? "" : "; ") + rt->describe();
            std::fprintf(stderr,
                         "cambiumd: ready: %zu device%s: %s, kernels built in %.0f ms (start-up %.0f ms)%s\n",
                         runtimes.size(), runtimes.size() == 1 ? "" : "s", names.c_str(), build_ms,
                         ms_between(t0, Clock::now()),
                         resumed ? (", " + std::to_string(resumed) + " batch operation(s) resumed").c_str() : "");
        } catch (const std::exception& e) {
            std::fprintf(stderr, "cambiumd: cannot start the OpenCL engine: %s\n", e.what());
            engine_failed = true;
            request_stop();
        }
    }

    // --metrics-listen: a small plain server with GET /metrics alone, bound by bind() and
    // run beside the main one by serve().
    std::unique_ptr<httplib::Server> metrics_server;
    std::thread metrics_thread;

    void bind_metrics() {
        metrics_server = std::make_unique<httplib::Server>();
        httplib::Server& ms = *metrics_server;
        ms.new_task_queue = [] { return new httplib::ThreadPool(2); };
        ms.set_read_timeout(5, 0);
        ms.set_write_timeout(5, 0);
        ms.set_keep_alive_max_count(100);
        ms.set_socket_options([](auto sock) {
            int yes = 1;
            setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, reinterpret_cast<const void*>(&yes), sizeof yes);
        });
        ms.Get("/metrics", [this](const Request&, Response& res) { handle_metrics(res); });
        // A restarted serving process binds again at once; the one before may take a
        // moment to be gone (in use: retried for 5 s).
        for (int i = 0; !ms.bind_to_port(opt.metrics_host, opt.metrics_port); ++i) {
            if (i == 50 || !address_in_use(opt.metrics_host, opt.metrics_port))
                throw std::runtime_error("--metrics-listen: cannot bind " + opt.metrics_host + ":" +
                                         std::to_string(opt.metrics_port) + " (in use, or not an address of this machine)");
            std::this_thread::sleep_for(std::chrono::milliseconds(100));
        }
    }

    void stop_metrics() {
        if (!metrics_thread.joinable()) return;
        for (int i = 0; i < 1000 && !metrics_server->is_running(); ++i)
            std::this_thread::sleep_for(std::chrono::milliseconds(5));
        metrics_server->stop();
        metrics_thread.join();
    }

    void request_stop() {
        stopping = true;
        // stop() only acts on a running listener: wait (briefly) for serve() to start it.
        for (int i = 0; i < 1000 && !server.is_running() && !serving_done.load(); ++i)
            std::this_thread::sleep_for(std::chrono::milliseconds(5));
        server.stop();
        pool->close();
    }
};

Service::Service(ServiceOptions opt) : impl_(std::make_unique<Impl>(std::move(opt))) {}

Service::~Service() {
    if (impl_) {
        impl_->stopping = true;
        impl_->server.stop();
        impl_->pool->shutdown();
        if (impl_->engine_thread.joinable()) impl_->engine_thread.join();
        if (impl_->shared) impl_->shared->shutdown();
        if (impl_->batches) impl_->batches->shutdown();
    }
}

int Service::bind() {
    Impl& m = *impl_;
    if (m.opt.metrics_port >= 0 && !m.metrics_server) m.bind_metrics();
    if (m.opt.listen_fd >= 0) {  // the supervisor's socket, already bound and listening
        sockaddr_storage a{};
        socklen_t len = sizeof a;
        if (::getsockname(m.opt.listen_fd, reinterpret_cast<sockaddr*>(&a), &len) != 0)
            throw std::runtime_error("the inherited listening socket is not a socket");
        m.server.adopt(m.opt.listen_fd);
        return ntohs(a.ss_family == AF_INET6 ? reinterpret_cast<sockaddr_in6*>(&a)->sin6_port
                                             : reinterpret_cast<sockaddr_in*>(&a)->sin_port);
    }
    int port = m.opt.port;
    if (port == 0) {
        port = m.server.bind_to_any_port(m.opt.host);
        if (port < 0) throw std::runtime_error("cannot bind " + m.opt.host + ":0");
    } else if (!m.server.bind_to_port(m.opt.host, port)) {
        throw std::runtime_error("cannot bind " + m.opt.host + ":" + std::to_string(port) +
                                 " (in use, or not an address of this machine)");
    }
    return port;
}

int Service::serve() {
    Impl& m = *impl_;
    m.started = Clock::now();
    m.engine_thread = std::thread([&m] { m.build_engine(); });
    if (m.metrics_server) m.metrics_thread = std::thread([&m] { m.metrics_server->listen_after_bind(); });
    if (!m.stopping.load()) m.server.listen_after_bind();
    m.stop_metrics();
    m.serving_done = true;
    m.stopping = true;
    m.pool->shutdown();
    if (m.engine_thread.joinable()) m.engine_thread.join();
    if (m.shared) m.shared->shutdown();    // its pending items are taken by other replicas, or by us again
    if (m.batches) m.batches->shutdown();  // running batch trees finish; the rest resumes at the next start
    return m.engine_failed.load() ? 1 : 0;
}

void Service::stop() { impl_->request_stop(); }

std::string Service::overdue_compute() const {
    return impl_->watch.overdue(impl_->opt.time_budget_s + impl_->opt.watchdog_grace_s);
}

bool Service::fault_stall_heartbeat() const { return impl_->fault.stall_heartbeat(); }

}  // namespace cambium::http

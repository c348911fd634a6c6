// cambiumd's HTTP service: wires cpp-httplib to the route table (routes.hpp) and its
// handlers (handlers.hpp), with the guards every request passes before one (framing, body
// limits, media type, CORS), and runs the engines' start-up and the optional metrics
// listener. What a route answers is in its handler's file; what they share in state.hpp.
#include "http/service.hpp"

#include <httplib.h>
#include <netdb.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <stdexcept>
#include <thread>

#include "asset/asset.hpp"
#include "core/timing.hpp"
#include "http/body.hpp"
#include "http/cors.hpp"
#include "http/guard.hpp"
#include "http/handlers.hpp"
#include "http/json_body.hpp"
#include "http/negotiate.hpp"
#include "http/respond.hpp"
#include "http/routes.hpp"
#include "http/state.hpp"

namespace cambium::http {

namespace {

using nlohmann::json;
using HR = httplib::Server::HandlerResponse;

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

// The handlers of the route table's rows: `read` answers GET / HEAD / DELETE from
// pre-routing (before the library reads any body), `post` gets the body read and bounded.
using ReadFn = void (*)(ServiceState&, const GuardedServer&, const Request&, Response&);
using PostFn = void (*)(ServiceState&, const Request&, Response&, std::string&);
struct RouteHandlers {
    ReadFn read = nullptr;
    PostFn post = nullptr;
};

const std::array<RouteHandlers, size_t(Route::count_)>& route_handlers() {
    static const std::array<RouteHandlers, size_t(Route::count_)> table = [] {
        std::array<RouteHandlers, size_t(Route::count_)> t{};
        auto post = [&t](Route r, PostFn f) { t[size_t(r)].post = f; };
        auto read = [&t](Route r, ReadFn f) { t[size_t(r)].read = f; };
        post(Route::meshes, [](ServiceState& s, const Request& q, Response& a, std::string& b) {
            post_output(s, q, a, b, OutputKind::mesh);
        });
        post(Route::volumes, [](ServiceState& s, const Request& q, Response& a, std::string& b) {
            post_output(s, q, a, b, OutputKind::volume);
        });
        post(Route::previews, [](ServiceState& s, const Request& q, Response& a, std::string& b) {
            post_output(s, q, a, b, OutputKind::preview);
        });
        post(Route::flows, post_flow);
        post(Route::impostors, post_impostor);
        post(Route::batches, post_batch);
        post(Route::field, post_field);
        post(Route::skeletons, post_skeletons);
        read(Route::assets, [](ServiceState& s, const GuardedServer&, const Request& q, Response& a) { get_asset(s, q, a); });
        read(Route::operations, [](ServiceState& s, const GuardedServer&, const Request& q, Response& a) { operation(s, q, a); });
        read(Route::healthz, [](ServiceState&, const GuardedServer&, const Request&, Response& a) { get_healthz(a); });
        read(Route::readyz, [](ServiceState& s, const GuardedServer&, const Request&, Response& a) { get_readyz(s, a); });
        read(Route::metrics, [](ServiceState& s, const GuardedServer& g, const Request&, Response& a) {
            if (s.opt.metrics_port >= 0) send_problem(a, not_found(), false);  // --metrics-listen: served there alone
            else get_metrics(s, g, a);
        });
        read(Route::species, [](ServiceState&, const GuardedServer&, const Request& q, Response& a) { get_species(q, a); });
        read(Route::openapi, [](ServiceState&, const GuardedServer&, const Request& q, Response& a) { get_document(q, a); });
        read(Route::viewer, [](ServiceState&, const GuardedServer&, const Request& q, Response& a) { get_web_ui(q, a); });
        return t;
    }();
    return table;
}

unsigned method_bit(const std::string& m) {
    return m == "GET" ? kGet : m == "HEAD" ? kHead : m == "POST" ? kPost : m == "DELETE" ? kDelete
           : m == "OPTIONS" ? kOptions : 0u;
}

Route route_of(const Request& req) {
    if (req.method == "OPTIONS") return Route::preflight;
    const RouteRow* r = match_route(req.path);
    return r ? r->route : Route::other;
}

Problem unsupported_type(const Request& req) {
    const std::string ct = req.get_header_value("Content-Type");
    return problem(415, "unsupported-media-type", "Unsupported media type",
                   (ct.empty() ? std::string("no Content-Type") : "Content-Type \"" + ct.substr(0, 100) + "\"") +
                       "; send application/json");
}

}  // namespace

// cpp-httplib's Server, able to serve a listening socket made elsewhere (the supervisor's,
// inherited across fork): listen_after_bind() accepts on svr_sock_ whoever made it.
struct AdoptingServer : GuardedServer {
    void adopt(int fd) { svr_sock_ = fd; }
};

struct Service::Impl {
    ServiceState st;
    const ServiceOptions& opt = st.opt;
    AdoptingServer server;  // cpp-httplib with arrival deadlines and a connection cap (guard.hpp)
    Cors cors;
    std::thread engine_thread;
    std::atomic<bool> serving_done{false};

    explicit Impl(ServiceOptions o) : st(std::move(o)), cors(st.opt.cors_origins) { install(); }

    void install() {
        // Every row of the table has a handler for its methods.
        for (const RouteRow& row : route_table()) {
            const RouteHandlers& h = route_handlers()[size_t(row.route)];
            if (((row.methods & kPost) && !h.post) || ((row.methods & (kGet | kHead | kDelete)) && !h.read))
                throw std::logic_error(std::string("no handler for the methods of route ") + route_label(row.route));
        }
        server.configure(GuardOptions{opt.http_threads, opt.max_connections, opt.header_timeout_s, opt.request_timeout_s,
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
            const PostFn fn = route_handlers()[size_t(row.route)].post;
            server.Post(row.path, [this, fn](const Request& req, Response& res, const httplib::ContentReader& rd) {
                post(req, res, rd, fn);
            });
        }
        server.set_error_handler(
            httplib::Server::HandlerWithResponse([this](const Request& req, Response& res) { return on_error(req, res); }));
        server.set_exception_handler([](const Request& req, Response& res, std::exception_ptr ep) {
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
            RequestClock& clock = request_clock();
            if (opt.access_log)
                std::fprintf(stderr, "%s:%d \"%s %s\" %d %.3fms\n", req.remote_addr.c_str(), req.remote_port,
                             req.method.c_str(), req.path.substr(0, 200).c_str(), res.status, clock.seconds * 1e3);
            clock.seconds = 0;
        });
    }

    // Runs before cpp-httplib's own routing, and before it reads any body. Everything but
    // the POST routes is answered here, from the route table.
    HR pre_route(const Request& req, Response& res) {
        RequestClock& clock = request_clock();
        clock.start = Clock::now();
        clock.active = true;
        // Ranges are applied by get_asset() alone: cpp-httplib would slice every response
        // (errors and JSON included) and answers multi-range with multipart.
        const_cast<Request&>(req).ranges.clear();
        // Ambiguous body framing (guard.hpp): 400 and closed before any body byte is read,
        // so nothing of it is taken for a second request.
        if (refuse_framing(res)) return HR::Handled;
        const std::string& m = req.method;
        const bool body = has_body(req);
        const RouteRow* row = match_route(req.path);
        const std::string allow = row ? allow_header(row->methods) : std::string();
        const unsigned method = method_bit(m);

        if (row && method == kPost && (row->methods & kPost)) {
            // Declared far beyond the limit: refuse without draining it (the library would
            // read and discard every byte first).
            const uint64_t len = declared_length(req);
            if (len > opt.max_body_bytes && len - opt.max_body_bytes > (16ull << 20)) {
                send_problem(res, too_large(len, opt.max_body_bytes), false);
                close_after(res);
                return HR::Handled;
            }
            return HR::Unhandled;  // the POST handler registered for the row (install())
        }
        if (method == kOptions) {
            cors.preflight(req, res, allow);
        } else if (!row) {
            send_problem(res, not_found(), false);
        } else if (!(row->methods & method)) {
            send_problem(res, problem(405, "method-not-allowed", "Method not allowed",
                                      m + " is not allowed here; allowed: " + allow),
                         false);
            res.set_header("Allow", allow);
        } else if (body) {
            send_problem(res, problem(400, "unexpected-body", "Unexpected request body", m + " requests take no body"),
                         false);
        } else {
            route_handlers()[size_t(row->route)].read(st, server, req, res);
        }
        if (body) close_after(res);
        return HR::Handled;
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
                send_problem(res, too_large(len, opt.max_body_bytes), false);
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

    // A POST route: the media type, the body read within its limits, then the handler; a
    // Problem it throws is answered with its pointer.
    void post(const Request& req, Response& res, const httplib::ContentReader& reader, PostFn fn) {
        // The type first: the library parses a multipart/form-data body itself while
        // reading it (and fails with a 400); the body of a 415 is never read.
        if (!is_json_type(req.get_header_value("Content-Type"))) {
            send_problem(res, unsupported_type(req), false);
            close_after(res);
            return;
        }
        std::string body;
        BodyReservation reservation{st.body_bytes};
        if (!read_body(st, server, req, res, reader, body, reservation)) return;
        try {
            fn(st, req, res, body);
        } catch (const Problem& p) {
            res.headers.clear();
            send_problem(res, p, true);
            if (p.status == 503) res.set_header("Retry-After", std::to_string(st.retry_after_s()));
        }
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
            case 404: p = not_found(); break;
            case 413: p = too_large(declared_length(req), opt.max_body_bytes); break;
            case 414: p = problem(414, "uri-too-long", "URI too long", "the request target is too long"); break;
            case 416:
                p = problem(416, "range-not-satisfiable", "Range not satisfiable", "the Range header is malformed");
                break;
            default: break;
        }
        send_problem(res, p, false);
        return HR::Handled;
    }

    // After every response's headers are prepared (library errors included): the request
    // metrics, consistency of the framing headers, CORS.
    void post_route(const Request& req, Response& res) {
        RequestClock& clock = request_clock();
        clock.seconds = clock.active ? ms_since(clock.start) * 1e-3 : 0;
        clock.active = false;
        st.metrics.observe_request(route_of(req), res.status, clock.seconds);
        if (res.get_header_value("Connection") == "close") res.headers.erase("Keep-Alive");
        if (res.status == 204 || res.status == 304) res.headers.erase("Content-Length");
        // Responses written without the library's range step (Expect: 100-continue
        // refusals) lack a Content-Length for their provider body.
        if (res.content_provider_ && res.content_length_ > 0 && !res.has_header("Content-Length"))
            res.set_header("Content-Length", std::to_string(res.content_length_));
        cors.decorate(req, res);
    }

    // ---- lifecycle ------------------------------------------------------------------

    void build_engine() {
        try {
            const Clock::time_point t0 = Clock::now();
            const auto runtimes = compute::Runtime::create_all(compute::Selector{opt.cl_platform, opt.cl_device});
            std::vector<const Engine*> ptrs;
            double build_ms = 0;
            for (const auto& rt : runtimes) {
                st.engines.push_back(std::make_unique<Engine>(rt, st.limits));
                ptrs.push_back(st.engines.back().get());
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
            bo.limits.max_scene_leaves = opt.max_scene_leaves;
            bo.planner.threads = opt.plan_threads;
            bo.planner.max_queued = opt.max_batches;
            bo.planner.deadline_s = opt.plan_timeout_s;
            bo.max_finished = size_t(opt.max_operations);
            bo.max_finished_bytes = opt.max_operations_bytes;
            bo.on_disk_bytes = [this](uint64_t b) { st.store->set_reserved_disk_bytes(b); };
            // A batch tree is the same asset a POST /v1/meshes of its spec makes.
            st.batches = std::make_unique<batch::BatchManager>(
                bo, *st.store, ptrs,
                [this](size_t d, const spec::TreeSpec& s, const RequestKey& k, const CancelCheck& cancelled) {
                    try {
                        return st.make_asset(*st.engines[d], s, Format::glb, k.key, nullptr, cancelled);
                    } catch (const Cancelled&) {
                        st.metrics.count_cancelled();  // its batch operation ended (DELETE)
                        throw;
                    }
                });
            const size_t resumed = st.batches->resume();
            if (st.redis) {
                batch::SharedOptions so;
                so.ttl_s = opt.operation_ttl_s;
                so.claim_idle_s = opt.batch_claim_idle_s;
                so.limits = bo.limits;
                so.replica = st.redis->options().replica;
                st.shared = std::make_unique<batch::SharedBatches>(
                    so, *st.store, st.redis, ptrs,
                    [this](size_t d, const spec::TreeSpec& s, const RequestKey& k, const CancelCheck&) {
                        return st.make_asset(*st.engines[d], s, Format::glb, k.key, nullptr, {});
                    },
                    st.batches->scheduler());
            }
            st.engine.store(st.engines[0].get());
            std::string names;
            for (const auto& rt : runtimes) names += (names.empty() ? "" : "; ") + rt->describe();
            std::fprintf(stderr,
                         "cambiumd: ready: %zu device%s: %s, kernels built in %.0f ms (start-up %.0f ms)%s\n",
                         runtimes.size(), runtimes.size() == 1 ? "" : "s", names.c_str(), build_ms,
                         ms_between(t0, Clock::now()),
                         resumed ? (", " + std::to_string(resumed) + " batch operation(s) resumed").c_str() : "");
        } catch (const std::exception& e) {
            std::fprintf(stderr, "cambiumd: cannot start the OpenCL engine: %s\n", e.what());
            st.engine_failed = true;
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
        ms.Get("/metrics", [this](const Request&, Response& res) { get_metrics(st, server, res); });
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
        st.stopping = true;
        // stop() only acts on a running listener: wait (briefly) for serve() to start it.
        for (int i = 0; i < 1000 && !server.is_running() && !serving_done.load(); ++i)
            std::this_thread::sleep_for(std::chrono::milliseconds(5));
        server.stop();
        st.pool->close();
    }
};

Service::Service(ServiceOptions opt) : impl_(std::make_unique<Impl>(std::move(opt))) {}

Service::~Service() {
    if (impl_) {
        impl_->st.stopping = true;
        impl_->server.stop();
        impl_->st.pool->shutdown();
        if (impl_->engine_thread.joinable()) impl_->engine_thread.join();
        if (impl_->st.shared) impl_->st.shared->shutdown();
        if (impl_->st.batches) impl_->st.batches->shutdown();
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
    m.st.started = Clock::now();
    m.engine_thread = std::thread([&m] { m.build_engine(); });
    if (m.metrics_server) m.metrics_thread = std::thread([&m] { m.metrics_server->listen_after_bind(); });
    if (!m.st.stopping.load()) m.server.listen_after_bind();
    m.stop_metrics();
    m.serving_done = true;
    m.st.stopping = true;
    m.st.pool->shutdown();
    if (m.engine_thread.joinable()) m.engine_thread.join();
    if (m.st.shared) m.st.shared->shutdown();    // its pending items are taken by other replicas, or by us again
    if (m.st.batches) m.st.batches->shutdown();  // running batch trees finish; the rest resumes at the next start
    return m.st.engine_failed.load() ? 1 : 0;
}

void Service::stop() { impl_->request_stop(); }

std::string Service::overdue_compute() const {
    return impl_->st.watch.overdue(impl_->opt.time_budget_s + impl_->opt.watchdog_grace_s);
}

bool Service::fault_stall_heartbeat() const { return impl_->st.fault.stall_heartbeat(); }

}  // namespace cambium::http

#include "http/guard.hpp"

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>

#include <nlohmann/json.hpp>

namespace cambium::http {

namespace {

using Clock = std::chrono::steady_clock;

int ms_of(time_t sec, time_t usec) {
    const long long ms = (long long)sec * 1000 + (long long)usec / 1000;
    return int(std::clamp<long long>(ms, 1, 24ll * 3600 * 1000));
}

int ms_until(Clock::time_point t, Clock::time_point now) {
    const auto d = std::chrono::duration_cast<std::chrono::milliseconds>(t - now).count() + 1;
    return int(std::clamp<long long>(d, 1, 24ll * 3600 * 1000));
}

Clock::duration seconds(double s) {
    return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}

// poll() one descriptor, retrying on EINTR; > 0 ready, 0 timed out, < 0 error.
int poll_one(int fd, short events, int timeout_ms) {
    for (;;) {
        pollfd p{fd, events, 0};
        const int r = ::poll(&p, 1, timeout_ms);
        if (r < 0 && errno == EINTR) continue;
        return r;
    }
}

void ip_and_port(const sockaddr_storage& a, socklen_t len, std::string& ip, int& port) {
    char host[NI_MAXHOST] = {0};
    if (::getnameinfo(reinterpret_cast<const sockaddr*>(&a), len, host, sizeof host, nullptr, 0, NI_NUMERICHOST) == 0)
        ip = host;
    if (a.ss_family == AF_INET) port = ntohs(reinterpret_cast<const sockaddr_in&>(a).sin_port);
    else if (a.ss_family == AF_INET6) port = ntohs(reinterpret_cast<const sockaddr_in6&>(a).sin6_port);
}

std::string canned(int status, const char* reason, const Problem& p) {
    const nlohmann::json j = {{"type", "https://cambium.dev/problems/" + p.type},
                              {"title", p.title},
                              {"status", p.status},
                              {"detail", p.detail}};
    const std::string body = j.dump();
    std::string r = "HTTP/1.1 " + std::to_string(status) + " " + reason +
                    "\r\nContent-Type: application/problem+json\r\nContent-Length: " + std::to_string(body.size()) +
                    "\r\nCache-Control: no-store\r\nConnection: close\r\n";
    if (status == 503) r += "Retry-After: 1\r\n";
    return r + "\r\n" + body;
}

thread_local bool t_reject = false;  // set by Queue::enqueue while it runs a refused connection

}  // namespace

// ---- one connection's stream ----------------------------------------------------------

class GuardedServer::Conn final : public httplib::Stream {
public:
    Conn(GuardedServer& s, socket_t fd)
        : s_(s), fd_(fd), read_ms_(ms_of(s.read_timeout_sec_, s.read_timeout_usec_)),
          write_ms_(ms_of(s.write_timeout_sec_, s.write_timeout_usec_)) {}

    // Keep-alive idle wait before a request: true once a byte is available, false when
    // the idle timeout passes, the listener stops or the socket fails.
    bool wait_for_request(time_t idle_s) {
        if (pos_ < end_) return true;  // a pipelined request is already buffered
        const auto until = Clock::now() + std::chrono::seconds(std::max<time_t>(idle_s, 0));
        for (;;) {
            if (s_.svr_sock_ == INVALID_SOCKET) return false;
            const auto now = Clock::now();
            if (now >= until) return false;
            const int r = poll_one(fd_, POLLIN, std::min(100, ms_until(until, now)));
            if (r > 0) return true;
            if (r < 0) return false;
        }
    }

    void begin_request() {
        const auto now = Clock::now();
        request_deadline_ = now + seconds(s_.opt_.request_timeout_s);
        header_deadline_ = std::min(request_deadline_, now + seconds(s_.opt_.header_timeout_s));
        in_headers_ = true;
        header_bytes_ = 0;
        line_run_ = 0;
        written_ = 0;
        cut_ = Cutoff::none;
    }
    void headers_done() { in_headers_ = false; }
    Cutoff cutoff() const { return cut_; }
    bool wrote() const { return written_ > 0; }

    bool is_readable() const override {
        if (cut_ != Cutoff::none) return false;
        if (pos_ < end_) return true;
        return poll_one(fd_, POLLIN, read_ms_) > 0;
    }
    bool is_writable() const override { return poll_one(fd_, POLLOUT, write_ms_) > 0 && alive(); }

    ssize_t read(char* ptr, size_t size) override {
        if (cut_ != Cutoff::none) return -1;
        if (size == 0) return 0;
        if (pos_ == end_) {
            if (!wait_readable()) return -1;
            ssize_t n;
            do n = ::recv(fd_, buf_, sizeof buf_, 0);
            while (n < 0 && errno == EINTR);
            if (n <= 0) return n;
            pos_ = 0;
            end_ = size_t(n);
        }
        const size_t n = std::min(size, end_ - pos_);
        if (in_headers_) {
            if (header_bytes_ + n > s_.opt_.max_header_bytes) return cut(Cutoff::header_too_large);
            header_bytes_ += n;
        } else if (size == 1) {
            // The library reads lines (chunk sizes, trailers) one byte at a time and
            // bodies in blocks: a long run of single-byte reads is one long line.
            if (buf_[pos_] == '\n') line_run_ = 0;
            else if (++line_run_ > kMaxBodyLine) return cut(Cutoff::line_too_long);
        } else {
            line_run_ = 0;
        }
        std::memcpy(ptr, buf_ + pos_, n);
        pos_ += n;
        return ssize_t(n);
    }

    ssize_t write(const char* ptr, size_t size) override {
        if (!is_writable()) return -1;
        ssize_t n;
        do n = ::send(fd_, ptr, size, MSG_NOSIGNAL);
        while (n < 0 && errno == EINTR);
        if (n > 0) written_ += size_t(n);
        return n;
    }

    void get_remote_ip_and_port(std::string& ip, int& port) const override {
        sockaddr_storage a{};
        socklen_t len = sizeof a;
        if (::getpeername(fd_, reinterpret_cast<sockaddr*>(&a), &len) == 0) ip_and_port(a, len, ip, port);
    }
    void get_local_ip_and_port(std::string& ip, int& port) const override {
        sockaddr_storage a{};
        socklen_t len = sizeof a;
        if (::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len) == 0) ip_and_port(a, len, ip, port);
    }
    socket_t socket() const override { return fd_; }

private:
    ssize_t cut(Cutoff c) {
        cut_ = c;
        return -1;
    }

    // Waits for bytes within the per-read timeout and the request's deadline; past the
    // deadline the request is cut off.
    bool wait_readable() {
        for (;;) {
            const auto now = Clock::now();
            const Clock::time_point deadline = in_headers_ ? header_deadline_ : request_deadline_;
            if (now >= deadline) {
                cut(in_headers_ ? Cutoff::header_timeout : Cutoff::request_timeout);
                return false;
            }
            const int left = ms_until(deadline, now);
            const int r = poll_one(fd_, POLLIN, std::min(read_ms_, left));
            if (r > 0) return true;
            if (r < 0) return false;
            if (read_ms_ < left) return false;  // the plain per-read timeout
        }
    }

    bool alive() const {
        if (poll_one(fd_, POLLIN, 0) == 0) return true;
        char c;
        return ::recv(fd_, &c, 1, MSG_PEEK | MSG_DONTWAIT) > 0;
    }

    GuardedServer& s_;
    socket_t fd_;
    int read_ms_, write_ms_;
    char buf_[16384];
    size_t pos_ = 0, end_ = 0;
    Clock::time_point header_deadline_{}, request_deadline_{};
    bool in_headers_ = true;
    uint64_t header_bytes_ = 0;
    size_t line_run_ = 0;
    size_t written_ = 0;
    Cutoff cut_ = Cutoff::none;
};

namespace {
thread_local GuardedServer::Conn* t_conn = nullptr;
}

// ---- the connection-counting task queue -------------------------------------------------

class GuardedServer::Queue final : public httplib::TaskQueue {
public:
    Queue(GuardedServer& s, size_t threads) : s_(s), pool_(threads) {}
    void enqueue(std::function<void()> fn) override {
        if (s_.open_.load() >= s_.opt_.max_connections) {
            // Runs on the accepting thread: process_and_close_socket() sees t_reject and
            // answers 503 without blocking.
            s_.rejected_.fetch_add(1);
            t_reject = true;
            fn();
            t_reject = false;
            return;
        }
        s_.open_.fetch_add(1);
        GuardedServer* s = &s_;
        pool_.enqueue([s, fn = std::move(fn)] {
            fn();
            s->open_.fetch_sub(1);
        });
    }
    void shutdown() override { pool_.shutdown(); }

private:
    GuardedServer& s_;
    httplib::ThreadPool pool_;
};

// ---- GuardedServer ----------------------------------------------------------------------

void GuardedServer::configure(const GuardOptions& o) {
    opt_ = o;
    opt_.threads = std::max(1u, opt_.threads);
    opt_.max_connections = std::max(1u, opt_.max_connections);
    new_task_queue = [this] { return new Queue(*this, opt_.threads); };
}

Cutoff GuardedServer::current_cutoff() { return t_conn ? t_conn->cutoff() : Cutoff::none; }

std::optional<Problem> GuardedServer::cutoff_problem(Cutoff c) const {
    auto secs = [](double s) {
        char b[32];
        std::snprintf(b, sizeof b, "%g", s);
        return std::string(b);
    };
    switch (c) {
        case Cutoff::header_timeout:
            return Problem(408, "request-timeout", "Request timeout",
                           "the request line and headers did not arrive within " + secs(opt_.header_timeout_s) + " s");
        case Cutoff::request_timeout:
            return Problem(408, "request-timeout", "Request timeout",
                           "the request (headers and body) did not arrive within " + secs(opt_.request_timeout_s) + " s");
        case Cutoff::header_too_large:
            return Problem(431, "header-too-large", "Request header fields too large",
                           "the request line and headers exceed " + std::to_string(opt_.max_header_bytes) + " bytes");
        case Cutoff::line_too_long:
            return Problem(400, "bad-request", "Bad request",
                           "a line of the chunked body exceeds " + std::to_string(kMaxBodyLine) + " bytes");
        default: return std::nullopt;
    }
}

void GuardedServer::reject(socket_t sock) {
    static const std::string response =
        canned(503, "Service Unavailable",
               Problem(503, "overloaded", "Service overloaded", "too many open connections; retry later"));
    ::send(sock, response.data(), response.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
    ::shutdown(sock, SHUT_WR);
    // Whatever the client already sent is read and dropped, so that close() does not
    // reset the connection before the 503 reaches it.
    char buf[4096];
    for (int i = 0; i < 16 && ::recv(sock, buf, sizeof buf, MSG_DONTWAIT) > 0; ++i) {
    }
    ::close(sock);
}

bool GuardedServer::process_and_close_socket(socket_t sock) {
    if (t_reject) {
        reject(sock);
        return false;
    }
    Conn c(*this, sock);
    t_conn = &c;
    bool ret = false;
    size_t count = keep_alive_max_count_;
    while (count > 0 && c.wait_for_request(keep_alive_timeout_sec_)) {
        c.begin_request();
        bool connection_closed = false;
        ret = process_request(c, count == 1, connection_closed, [&c](httplib::Request&) { c.headers_done(); });
        if (const Cutoff cut = c.cutoff(); cut != Cutoff::none) {
            cutoffs_[int(cut)].fetch_add(1);
            // Cut off before the library wrote anything (inside the request line): the
            // client still gets the problem, on a best-effort write.
            if (!c.wrote()) {
                const Problem p = *cutoff_problem(cut);
                const char* reason = p.status == 408 ? "Request Timeout"
                                     : p.status == 431 ? "Request Header Fields Too Large"
                                                       : "Bad Request";
                const std::string r = canned(p.status, reason, p);
                size_t off = 0;
                while (off < r.size()) {
                    const ssize_t n = c.write(r.data() + off, r.size() - off);
                    if (n <= 0) break;
                    off += size_t(n);
                }
            }
            ret = false;
            break;
        }
        if (!ret || connection_closed) break;
        --count;
    }
    t_conn = nullptr;
    ::shutdown(sock, SHUT_RDWR);
    ::close(sock);
    return ret;
}

std::string GuardedServer::metrics_text() const {
    std::string s;
    s += "# HELP cambium_http_connections_open Connections accepted and not yet closed (waiting for a thread included)\n"
         "# TYPE cambium_http_connections_open gauge\n"
         "cambium_http_connections_open " + std::to_string(open_.load()) + "\n";
    s += "# HELP cambium_http_connections_rejected_total Connections answered 503 and closed at once past --max-connections\n"
         "# TYPE cambium_http_connections_rejected_total counter\n"
         "cambium_http_connections_rejected_total " + std::to_string(rejected_.load()) + "\n";
    s += "# HELP cambium_http_request_cutoffs_total Requests whose arrival was cut off, by reason\n"
         "# TYPE cambium_http_request_cutoffs_total counter\n";
    static const char* names[] = {"", "header_timeout", "request_timeout", "header_too_large", "line_too_long"};
    for (int i = 1; i < int(Cutoff::count_); ++i)
        s += std::string("cambium_http_request_cutoffs_total{reason=\"") + names[i] + "\"} " +
             std::to_string(cutoffs_[i].load()) + "\n";
    return s;
}

}  // namespace cambium::http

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
#include <string_view>
#include <mutex>
#include <thread>
#include <vector>

#include <fcntl.h>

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

}  // namespace

// ---- framing ----------------------------------------------------------------------------

std::string framing_error(std::string_view head) {
    auto lower = [](std::string_view v) {
        std::string s(v);
        for (char& ch : s) ch = char(std::tolower((unsigned char)ch));
        return s;
    };
    auto trim = [](std::string_view v) {
        while (!v.empty() && (v.front() == ' ' || v.front() == '\t')) v.remove_prefix(1);
        while (!v.empty() && (v.back() == ' ' || v.back() == '\t')) v.remove_suffix(1);
        return v;
    };
    size_t lengths = 0, encodings = 0;
    std::string length, encoding;
    size_t at = head.find("\r\n");  // past the request line
    while (at != std::string_view::npos && at + 2 < head.size()) {
        const size_t eol = head.find("\r\n", at + 2);
        const std::string_view line = head.substr(at + 2, (eol == std::string_view::npos ? head.size() : eol) - at - 2);
        at = eol;
        if (line.empty()) break;  // the blank line ending the head
        if (line.front() == ' ' || line.front() == '\t') return "a folded header line (obs-fold)";
        const size_t colon = line.find(':');
        if (colon == std::string_view::npos) continue;  // the library ignores it too
        const std::string_view name = line.substr(0, colon);
        if (name.find_first_of(" \t") != std::string_view::npos)
            return "whitespace between a header name and its colon";
        const std::string n = lower(name);
        const std::string_view value = trim(line.substr(colon + 1));
        if (n == "content-length") {
            size_t from = 0;
            for (;;) {  // each member of a comma list counts as one value
                const size_t comma = value.find(',', from);
                const std::string_view v =
                    trim(value.substr(from, comma == std::string_view::npos ? std::string_view::npos : comma - from));
                ++lengths;
                if (v.empty() || v.find_first_not_of("0123456789") != std::string_view::npos)
                    return "Content-Length \"" + std::string(value.substr(0, 40)) + "\" is not a number of bytes";
                length = std::string(v);
                if (comma == std::string_view::npos) break;
                from = comma + 1;
            }
        } else if (n == "transfer-encoding") {
            ++encodings;
            encoding = std::string(value.substr(0, 40));
        }
    }
    if (lengths && encodings) return "both Content-Length and Transfer-Encoding";
    if (lengths > 1) return "several Content-Length values";
    if (encodings > 1) return "several Transfer-Encoding headers";
    if (encodings && lower(encoding) != "chunked")
        return "Transfer-Encoding \"" + encoding + "\" (only \"chunked\" is accepted)";
    return {};
}

// ---- one connection's stream ----------------------------------------------------------

// A connection between requests: parked on the reactor until its next request's head
// has arrived.
struct GuardedServer::Parked {
    socket_t fd = INVALID_SOCKET;
    std::string buf;                      // bytes of the next request so far
    Clock::time_point idle_until{};       // no byte yet: closed silently then
    Clock::time_point first_byte{};       // the request's first byte (started)
    Clock::time_point deadline{};         // head (then whole request) deadline once started
    bool started = false;
    size_t requests_left = 1;             // keep-alive requests still allowed
    size_t scan_from = 0;                 // where to look for the blank line next
    size_t head_end = 0;                  // > 0 once the head is complete: its length
    size_t body_wanted = 0;               // small Content-Length body gathered here too
};

namespace {

// The Content-Length of a head whose body the reactor gathers as well: one valid
// Content-Length of at most kReactorBody bytes, no Transfer-Encoding, no Expect (the
// client waits for "100 Continue" first). npos: hand the connection on after the head.
constexpr size_t kReactorBody = 64 << 10;
size_t small_body_length(std::string_view head) {
    size_t length = 0, seen = 0;
    size_t at = head.find("\r\n");
    while (at != std::string_view::npos && at + 2 < head.size()) {
        const size_t eol = head.find("\r\n", at + 2);
        const std::string_view line = head.substr(at + 2, (eol == std::string_view::npos ? head.size() : eol) - at - 2);
        at = eol;
        const size_t colon = line.find(':');
        if (colon == std::string_view::npos) continue;
        std::string name(line.substr(0, colon));
        for (char& ch : name) ch = char(std::tolower((unsigned char)ch));
        if (name == "transfer-encoding" || name == "expect") return std::string_view::npos;
        if (name != "content-length") continue;
        std::string_view v = line.substr(colon + 1);
        while (!v.empty() && (v.front() == ' ' || v.front() == '\t')) v.remove_prefix(1);
        while (!v.empty() && (v.back() == ' ' || v.back() == '\t')) v.remove_suffix(1);
        if (v.empty() || v.size() > 7 || ++seen > 1) return std::string_view::npos;
        length = 0;
        for (char ch : v) {
            if (ch < '0' || ch > '9') return std::string_view::npos;
            length = length * 10 + size_t(ch - '0');
        }
    }
    return length <= kReactorBody ? length : std::string_view::npos;
}

}  // namespace

class GuardedServer::Conn final : public httplib::Stream {
public:
    Conn(GuardedServer& s, socket_t fd, std::string pre)
        : s_(s), fd_(fd), read_ms_(ms_of(s.read_timeout_sec_, s.read_timeout_usec_)),
          write_ms_(ms_of(s.write_timeout_sec_, s.write_timeout_usec_)), pre_(std::move(pre)) {}

    // A request starts (its first byte came at `first`): deadlines from there.
    void begin_request(Clock::time_point first) {
        request_deadline_ = first + seconds(s_.opt_.request_timeout_s);
        header_deadline_ = std::min(request_deadline_, first + seconds(s_.opt_.header_timeout_s));
        in_headers_ = true;
        head_.clear();
        framing_.clear();
        header_bytes_ = 0;
        line_run_ = 0;
        written_ = 0;
        cut_ = Cutoff::none;
    }
    // The head is read (the library has parsed it, no body byte is read yet): its framing
    // is judged on the bytes as they came, before the library's percent-decoding.
    void headers_done() {
        in_headers_ = false;
        framing_ = framing_error(head_);
        std::string().swap(head_);
    }
    const std::string& framing() const { return framing_; }
    Cutoff cutoff() const { return cut_; }
    bool wrote() const { return written_ > 0; }
    // Bytes already read from the socket and not yet consumed (a pipelined request).
    bool buffered() const { return pre_pos_ < pre_.size() || pos_ < end_; }

    bool is_readable() const override {
        if (cut_ != Cutoff::none) return false;
        if (buffered()) return true;
        return poll_one(fd_, POLLIN, read_ms_) > 0;
    }
    bool is_writable() const override { return poll_one(fd_, POLLOUT, write_ms_) > 0 && alive(); }

    ssize_t read(char* ptr, size_t size) override {
        if (cut_ != Cutoff::none) return -1;
        if (size == 0) return 0;
        const char* src;
        size_t avail;
        if (pre_pos_ < pre_.size()) {  // what the reactor gathered comes first
            src = pre_.data() + pre_pos_;
            avail = pre_.size() - pre_pos_;
        } else {
            if (pos_ == end_) {
                if (!wait_readable()) return -1;
                ssize_t n;
                do n = ::recv(fd_, buf_, sizeof buf_, 0);
                while (n < 0 && errno == EINTR);
                if (n <= 0) return n;
                pos_ = 0;
                end_ = size_t(n);
            }
            src = buf_ + pos_;
            avail = end_ - pos_;
        }
        const size_t n = std::min(size, avail);
        if (in_headers_) {
            if (header_bytes_ + n > s_.opt_.max_header_bytes) return cut(Cutoff::header_too_large);
            header_bytes_ += n;
            head_.append(src, n);
        } else if (size == 1) {
            // The library reads lines (chunk sizes, trailers) one byte at a time and
            // bodies in blocks: a long run of single-byte reads is one long line.
            if (*src == '\n') line_run_ = 0;
            else if (++line_run_ > kMaxBodyLine) return cut(Cutoff::line_too_long);
        } else {
            line_run_ = 0;
        }
        std::memcpy(ptr, src, n);
        if (pre_pos_ < pre_.size()) {
            pre_pos_ += n;
            if (pre_pos_ == pre_.size()) {
                std::string().swap(pre_);
                pre_pos_ = 0;
            }
        } else {
            pos_ += n;
        }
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
    std::string pre_;
    size_t pre_pos_ = 0;
    char buf_[16384];
    size_t pos_ = 0, end_ = 0;
    Clock::time_point header_deadline_{}, request_deadline_{};
    bool in_headers_ = true;
    std::string head_;     // the request line and headers as read (while in_headers_)
    std::string framing_;  // framing_error() of the last head
    uint64_t header_bytes_ = 0;
    size_t line_run_ = 0;
    size_t written_ = 0;
    Cutoff cut_ = Cutoff::none;
};

namespace {

thread_local GuardedServer::Conn* t_conn = nullptr;
enum class Mode { normal, reject, park };
thread_local Mode t_mode = Mode::normal;  // set by Queue::enqueue on the accepting thread

// Best effort on a socket nobody reads from any more: the answer, our FIN, whatever
// the client already sent dropped (so that close() does not reset the connection
// before the answer reaches it), then close.
void answer_and_close(socket_t sock, const std::string& response) {
    if (!response.empty()) ::send(sock, response.data(), response.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
    ::shutdown(sock, SHUT_WR);
    char buf[4096];
    for (int i = 0; i < 16 && ::recv(sock, buf, sizeof buf, MSG_DONTWAIT) > 0; ++i) {
    }
    ::close(sock);
}

}  // namespace

// ---- the task queue: connection count, reactor, connection threads ---------------------

class GuardedServer::Queue final : public httplib::TaskQueue {
public:
    Queue(GuardedServer& s, size_t threads) : s_(s), pool_(threads) {
        if (::pipe2(wake_, O_CLOEXEC | O_NONBLOCK) != 0) wake_[0] = wake_[1] = -1;
        s_.queue_ = this;
        reactor_ = std::thread([this] { run(); });
    }
    ~Queue() override {
        if (reactor_.joinable()) shutdown();
    }

    void enqueue(std::function<void()> fn) override {
        // fn is the library's [=] { process_and_close_socket(sock); }: run here, on the
        // accepting thread, it parks the connection or refuses it without blocking.
        if (s_.open_.load() >= s_.opt_.max_connections) {
            s_.rejected_.fetch_add(1);
            t_mode = Mode::reject;
        } else {
            s_.open_.fetch_add(1);
            t_mode = Mode::park;
        }
        fn();
        t_mode = Mode::normal;
    }

    void shutdown() override {
        {
            std::lock_guard<std::mutex> lock(mu_);
            if (stopping_) return;
            stopping_ = true;
        }
        wake();
        if (reactor_.joinable()) reactor_.join();
        for (Parked& p : items_) s_.close_conn(p.fd);
        items_.clear();
        for (Parked& p : incoming_) s_.close_conn(p.fd);
        incoming_.clear();
        pool_.shutdown();  // requests in progress finish; their connections close
        s_.queue_ = nullptr;
        for (int& fd : wake_)
            if (fd >= 0) ::close(fd), fd = -1;
    }

    // A connection waits for its next request here (closed when the queue is stopping).
    void park(Parked p) {
        {
            std::lock_guard<std::mutex> lock(mu_);
            if (!stopping_) {
                incoming_.push_back(std::move(p));
                p.fd = INVALID_SOCKET;
            }
        }
        if (p.fd != INVALID_SOCKET) s_.close_conn(p.fd);
        else wake();
    }

private:
    void wake() {
        const char c = 1;
        if (wake_[1] >= 0) (void)!::write(wake_[1], &c, 1);
    }

    void dispatch(Parked p) {
        auto shared = std::make_shared<Parked>(std::move(p));
        GuardedServer* s = &s_;
        s_.waiting_.fetch_add(1);
        pool_.enqueue([s, shared] { s->serve(std::move(*shared)); });
    }

    // Refuses a parked request's head: the problem, then close.
    void refuse(Parked& p, Cutoff c) {
        s_.cutoffs_[int(c)].fetch_add(1);
        const Problem pr = *s_.cutoff_problem(c);
        answer_and_close(p.fd,
                         canned(pr.status, pr.status == 408 ? "Request Timeout" : "Request Header Fields Too Large", pr));
        s_.open_.fetch_sub(1);
    }

    // Reads what a parked connection has; false when it is gone (closed or handed on).
    bool on_readable(Parked& p, Clock::time_point now) {
        const size_t limit = size_t(s_.opt_.max_header_bytes);
        char tmp[16384];
        for (;;) {
            const size_t want =
                p.head_end ? std::min(sizeof tmp, p.head_end + p.body_wanted - std::min(p.buf.size(), p.head_end + p.body_wanted))
                           : std::min(sizeof tmp, limit + 1 - std::min(limit, p.buf.size()));
            if (want == 0) {  // (not reached: a complete request is handed on)
                dispatch(std::move(p));
                return false;
            }
            const ssize_t n = ::recv(p.fd, tmp, want, MSG_DONTWAIT);
            if (n < 0 && errno == EINTR) continue;
            if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) return true;
            if (n <= 0) {  // closed by the client, or reset: nothing to answer
                s_.close_conn(p.fd);
                return false;
            }
            if (!p.started) {
                p.started = true;
                p.first_byte = now;
                p.deadline = now + seconds(std::min(s_.opt_.header_timeout_s, s_.opt_.request_timeout_s));
            }
            p.buf.append(tmp, size_t(n));
            if (!p.head_end) {
                const size_t end = p.buf.find("\r\n\r\n", p.scan_from);
                if (end != std::string::npos) {
                    // A small body is gathered here as well, within the request deadline,
                    // so a slow one holds no thread either; anything else goes on now.
                    const size_t body = small_body_length(std::string_view(p.buf).substr(0, end + 4));
                    if (body == std::string_view::npos || p.buf.size() >= end + 4 + body) {
                        dispatch(std::move(p));
                        return false;
                    }
                    p.head_end = end + 4;
                    p.body_wanted = body;
                    p.deadline = p.first_byte + seconds(s_.opt_.request_timeout_s);
                    continue;
                }
            }
            if (p.head_end) {
                if (p.buf.size() >= p.head_end + p.body_wanted) {
                    dispatch(std::move(p));
                    return false;
                }
                if (size_t(n) < want) return true;
                continue;
            }
            p.scan_from = p.buf.size() < 3 ? 0 : p.buf.size() - 3;
            if (p.buf.size() > limit) {
                refuse(p, Cutoff::header_too_large);
                return false;
            }
            if (size_t(n) < want) return true;
        }
    }

    void run() {
        std::vector<pollfd> fds;
        std::vector<Parked> keep;
        for (;;) {
            {
                std::lock_guard<std::mutex> lock(mu_);
                if (stopping_) return;
                for (Parked& p : incoming_) items_.push_back(std::move(p));
                incoming_.clear();
            }
            auto now = Clock::now();
            int timeout = 1000;
            for (const Parked& p : items_) timeout = std::min(timeout, ms_until(p.started ? p.deadline : p.idle_until, now));
            fds.clear();
            fds.push_back({wake_[0], POLLIN, 0});
            for (const Parked& p : items_) fds.push_back({p.fd, POLLIN, 0});
            const int r = ::poll(fds.data(), fds.size(), timeout);
            if (r < 0 && errno != EINTR) std::this_thread::sleep_for(std::chrono::milliseconds(10));
            if (fds[0].revents & POLLIN) {
                char b[64];
                while (::read(wake_[0], b, sizeof b) > 0) {
                }
            }
            now = Clock::now();
            keep.clear();
            for (size_t i = 0; i < items_.size(); ++i) {
                Parked& p = items_[i];
                if (r > 0 && (fds[i + 1].revents & (POLLIN | POLLHUP | POLLERR)) && !on_readable(p, now)) continue;
                if (p.started && now >= p.deadline) {
                    refuse(p, p.head_end ? Cutoff::request_timeout : Cutoff::header_timeout);
                    continue;
                }
                if (!p.started && now >= p.idle_until) {  // keep-alive idle timeout
                    s_.close_conn(p.fd);
                    continue;
                }
                keep.push_back(std::move(p));
            }
            items_.swap(keep);
        }
    }

    GuardedServer& s_;
    httplib::ThreadPool pool_;
    std::thread reactor_;
    int wake_[2] = {-1, -1};
    std::mutex mu_;
    bool stopping_ = false;          // guarded by mu_
    std::vector<Parked> incoming_;   // guarded by mu_
    std::vector<Parked> items_;      // the reactor's own
};

// ---- GuardedServer ----------------------------------------------------------------------

void GuardedServer::configure(const GuardOptions& o) {
    opt_ = o;
    opt_.threads = std::max(1u, opt_.threads);
    opt_.max_connections = std::max(1u, opt_.max_connections);
    new_task_queue = [this] { return new Queue(*this, opt_.threads); };
}

Cutoff GuardedServer::current_cutoff() { return t_conn ? t_conn->cutoff() : Cutoff::none; }

std::string GuardedServer::current_framing_error() { return t_conn ? t_conn->framing() : std::string(); }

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
    answer_and_close(sock, response);
}

void GuardedServer::close_conn(socket_t sock) {
    ::shutdown(sock, SHUT_RDWR);
    ::close(sock);
    open_.fetch_sub(1);
}

bool GuardedServer::process_and_close_socket(socket_t sock) {
    Queue* q = queue_.load();
    if (t_mode == Mode::reject || !q) {
        reject(sock);
        return false;
    }
    Parked p;
    p.fd = sock;
    p.idle_until = Clock::now() + std::chrono::seconds(std::max<time_t>(keep_alive_timeout_sec_, 0));
    p.requests_left = std::max<size_t>(1, keep_alive_max_count_);
    q->park(std::move(p));
    return true;
}

namespace {
// Whether a complete request head (through the blank line) is already readable, waiting
// up to 1 ms for it: a keep-alive client's next request usually follows its answer at
// once, and serving it on the same thread saves the trip through the reactor. A partial
// head is left to the reactor, so a slow one never holds this thread.
bool head_ready(socket_t fd) {
    if (poll_one(fd, POLLIN, 1) <= 0) return false;
    char buf[8192];
    const ssize_t n = ::recv(fd, buf, sizeof buf, MSG_PEEK | MSG_DONTWAIT);
    return n > 0 && std::string_view(buf, size_t(n)).find("\r\n\r\n") != std::string_view::npos;
}
}  // namespace

void GuardedServer::serve(Parked p) {
    waiting_.fetch_sub(1);
    Conn c(*this, p.fd, std::move(p.buf));
    t_conn = &c;
    size_t left = p.requests_left;
    Clock::time_point first = p.first_byte;
    bool again = false;
    while (left > 0) {
        c.begin_request(first);
        bool connection_closed = false;
        const bool ret =
            process_request(c, left == 1, connection_closed, [&c](httplib::Request&) { c.headers_done(); });
        if (const Cutoff cut = c.cutoff(); cut != Cutoff::none) {
            cutoffs_[int(cut)].fetch_add(1);
            // Cut off before the library wrote anything (inside the request line): the
            // client still gets the problem, on a best-effort write.
            if (!c.wrote()) {
                const Problem pr = *cutoff_problem(cut);
                const char* reason = pr.status == 408 ? "Request Timeout"
                                     : pr.status == 431 ? "Request Header Fields Too Large"
                                                        : "Bad Request";
                const std::string r = canned(pr.status, reason, pr);
                size_t off = 0;
                while (off < r.size()) {
                    const ssize_t n = c.write(r.data() + off, r.size() - off);
                    if (n <= 0) break;
                    off += size_t(n);
                }
            }
            break;
        }
        if (!ret || connection_closed || --left == 0 || svr_sock_ == INVALID_SOCKET) break;
        // The next head is here and no other connection waits for a thread: at once, on
        // this thread (else through the reactor, behind the others).
        if (c.buffered() || (waiting_.load() == 0 && head_ready(p.fd))) {
            first = Clock::now();
            continue;
        }
        again = true;
        break;
    }
    t_conn = nullptr;
    Queue* q = queue_.load();
    if (again && q) {
        Parked next;
        next.fd = p.fd;
        next.idle_until = Clock::now() + std::chrono::seconds(std::max<time_t>(keep_alive_timeout_sec_, 0));
        next.requests_left = left;
        q->park(std::move(next));
        return;
    }
    close_conn(p.fd);
}

}  // namespace cambium::http

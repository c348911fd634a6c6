// Connection guard for cambiumd's cpp-httplib 0.11.4 server: bounds what a hostile or
// broken client can hold, independently of the library's per-recv read timeout.
//
// cpp-httplib serves one connection per pool thread and times out each recv() alone, so
// a client that sends one header byte every few seconds (slowloris) holds a thread
// forever, and enough of them starve every other request (/healthz included). Its line
// reader also grows a request line, header line or chunk-size line without bound until
// the line ends. GuardedServer replaces the library's per-connection loop (the virtual
// Server::process_and_close_socket) with its own:
//
//  - no thread while a request's head arrives: an accepted connection, and a keep-alive
//    connection between requests, is parked on one poll() thread (the reactor) that
//    gathers the request line and headers (and a body of at most 64 KiB declared by
//    Content-Length) without blocking; only then does the connection go to a
//    connection thread, which reads the rest and answers through its own Stream. Slow
//    or idle clients hold a file descriptor and a small buffer, not a thread, so
//    /healthz is answered however many of them there are.
//  - header deadline: the request line and headers must arrive within header_timeout_s
//    of the request's first byte; then 408 request-timeout and the connection closed.
//  - request deadline: the whole request (headers and body, chunked or not) within
//    request_timeout_s of its first byte; then 408 and closed. The deadline covers
//    reading only: computing and writing the answer are bounded elsewhere (time budget,
//    write timeout).
//  - header bytes: at most max_header_bytes from the request line to the blank line;
//    then 431 header-too-large and closed, before more is buffered.
//  - body lines: a chunk-size line longer than kMaxBodyLine bytes fails the read (400,
//    closed) instead of growing the library's line buffer.
//  - framing: the raw head is kept while it arrives, and a request whose body framing is
//    ambiguous (RFC 9112 6.1-6.3: Content-Length with Transfer-Encoding, several
//    Content-Length values, a Content-Length that is not digits, a Transfer-Encoding
//    other than exactly "chunked", whitespace before a header's colon, a folded header
//    line) is flagged before the library reads any body (framing_error()); the service
//    answers it 400 and closes the connection, so no bytes of it are read as a second
//    request. cpp-httplib alone takes the first Content-Length, percent-decodes header
//    values, and reads a body with "Transfer-Encoding: chunked, identity" until close.
//  - open connections: at most max_connections accepted and not yet closed (parked,
//    waiting for a thread or served); past it a connection gets a canned 503 overloaded
//    and is closed at once on the accepting thread, before any of its bytes are read.
//
// Everything else (keep-alive idle timeout and request count, read/write timeouts, the
// handlers) is as in the library: a parked keep-alive connection is closed silently
// after keep_alive_timeout without a byte. Counters are exported as Prometheus text.
#pragma once
#include <httplib.h>

#include <atomic>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "core/problem.hpp"

namespace cambium::http {

struct GuardOptions {
    unsigned threads = 64;            // connection threads
    unsigned max_connections = 512;   // open connections (idle, slow and queued ones included)
    double header_timeout_s = 10;     // request line + headers, from the first byte
    double request_timeout_s = 60;    // headers + body, from the first byte
    uint64_t max_header_bytes = 64 << 10;  // request line + headers
};

// The longest line (chunk size + extensions) accepted inside a body.
inline constexpr size_t kMaxBodyLine = 8192;

// Why the reads of the request being handled on this thread were cut off.
enum class Cutoff : int { none, header_timeout, request_timeout, header_too_large, line_too_long, count_ };

// Why a raw request head (request line, header lines, each ending in CRLF) has ambiguous
// body framing, empty when it has not: see "framing" above.
std::string framing_error(std::string_view head);

class GuardedServer : public httplib::Server {
public:
    GuardedServer() = default;
    // Before listening: installs the connection-counting task queue.
    void configure(const GuardOptions& o);
    const GuardOptions& options() const { return opt_; }

    // The cutoff of the request being read or handled on the calling thread (a
    // connection thread), none elsewhere or when its reads were not cut off.
    static Cutoff current_cutoff();
    // Why the framing of the request being handled on the calling thread is ambiguous
    // (empty when it is not, or off a connection thread). Known once its headers are read,
    // before any of its body is.
    static std::string current_framing_error();

    // The problem a client gets for a cutoff (408, 431 or 400); nullopt for none.
    std::optional<Problem> cutoff_problem(Cutoff c) const;

    uint64_t open_connections() const { return open_.load(); }
    uint64_t rejected_connections() const { return rejected_.load(); }
    uint64_t cutoffs(Cutoff c) const { return cutoffs_[int(c)].load(); }

    // Implementation: the per-connection stream, the task queue with its reactor, and a
    // connection between requests.
    class Conn;
    class Queue;
    struct Parked;

private:
    bool process_and_close_socket(socket_t sock) override;
    void reject(socket_t sock);
    void serve(Parked p);        // on a connection thread: requests until it parks or closes
    void close_conn(socket_t sock);  // closes a counted connection

    friend class Conn;
    friend class Queue;

    GuardOptions opt_;
    std::atomic<Queue*> queue_{nullptr};  // while listening
    std::atomic<uint64_t> open_{0}, rejected_{0};
    std::atomic<uint64_t> waiting_{0};  // complete heads waiting for a connection thread
    std::atomic<uint64_t> cutoffs_[int(Cutoff::count_)]{};
};

}  // namespace cambium::http

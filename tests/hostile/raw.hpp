// Raw-socket helpers for the hostile HTTP suite: a TCP connection to 127.0.0.1 that a
// test can dribble bytes into, read from with timeouts, and watch for the peer's close;
// the daemon's resident memory; and parsing of one HTTP/1.1 response from raw bytes.
#pragma once
#include <sys/types.h>

#include <cstdint>
#include <map>
#include <string>

namespace cambium::test {

class RawConn {
public:
    explicit RawConn(int port);  // connects (fd() < 0 when that failed)
    ~RawConn();
    RawConn(const RawConn&) = delete;
    RawConn& operator=(const RawConn&) = delete;

    int fd() const { return fd_; }
    // Sends everything; false once the peer has closed or reset the connection.
    bool send_all(const std::string& bytes);
    // Sends `bytes` one at a time, `gap_ms` apart, stopping when the peer closes or
    // answers; returns how many were sent.
    size_t dribble(const std::string& bytes, int gap_ms);
    // Reads whatever arrives within `wait_ms` (appended to received()); false at EOF or
    // error (the peer closed), true otherwise.
    bool poll_read(int wait_ms);
    // Reads until the peer closes or `idle_ms` pass without data; true if it closed.
    bool read_until_close(int idle_ms);
    // True when the peer has closed (EOF or reset seen by a read).
    bool closed() const { return closed_; }
    const std::string& received() const { return got_; }

private:
    int fd_ = -1;
    bool closed_ = false;
    std::string got_;
};

// VmRSS of a process in KiB (/proc/<pid>/status), -1 when unreadable.
long rss_kib(pid_t pid);

// One response parsed from raw bytes: status (0 when none), lower-case header names,
// body (Content-Length bytes, or everything after the headers).
struct RawResponse {
    int status = 0;
    std::multimap<std::string, std::string> headers;
    std::string body;
    std::string header(const std::string& lower_name) const;
};
RawResponse parse_response(const std::string& bytes);

}  // namespace cambium::test

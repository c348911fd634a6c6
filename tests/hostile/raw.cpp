#include "raw.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <thread>

namespace cambium::test {

RawConn::RawConn(int port) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(uint16_t(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (fd_ >= 0 && ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
        ::close(fd_);
        fd_ = -1;
    }
}

RawConn::~RawConn() {
    if (fd_ >= 0) ::close(fd_);
}

bool RawConn::send_all(const std::string& bytes) {
    if (fd_ < 0 || closed_) return false;
    size_t sent = 0;
    while (sent < bytes.size()) {
        const ssize_t n = ::send(fd_, bytes.data() + sent, bytes.size() - sent, MSG_NOSIGNAL);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            closed_ = true;
            return false;
        }
        sent += size_t(n);
    }
    return true;
}

size_t RawConn::dribble(const std::string& bytes, int gap_ms) {
    size_t i = 0;
    for (; i < bytes.size(); ++i) {
        if (!send_all(bytes.substr(i, 1))) break;
        // An answer or a close ends the dribble.
        if (!poll_read(gap_ms) || !got_.empty()) {
            ++i;
            break;
        }
    }
    return i;
}

bool RawConn::poll_read(int wait_ms) {
    if (fd_ < 0 || closed_) return false;
    const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(wait_ms);
    for (;;) {
        const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - std::chrono::steady_clock::now());
        pollfd p{fd_, POLLIN, 0};
        const int r = ::poll(&p, 1, int(std::max<long long>(0, left.count())));
        if (r < 0 && errno == EINTR) continue;
        if (r <= 0) return true;
        char buf[65536];
        const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            closed_ = true;
            return false;
        }
        got_.append(buf, size_t(n));
        if (left.count() <= 0) return true;
    }
}

bool RawConn::read_until_close(int idle_ms) {
    for (;;) {
        const size_t before = got_.size();
        if (!poll_read(idle_ms)) return true;
        if (got_.size() == before) return false;  // idle_ms without data
    }
}

long rss_kib(pid_t pid) {
    std::ifstream f("/proc/" + std::to_string(pid) + "/status");
    std::string line;
    while (std::getline(f, line))
        if (line.rfind("VmRSS:", 0) == 0) return std::atol(line.c_str() + 6);
    return -1;
}

std::string RawResponse::header(const std::string& lower_name) const {
    auto it = headers.find(lower_name);
    return it == headers.end() ? std::string() : it->second;
}

RawResponse parse_response(const std::string& bytes) {
    RawResponse r;
    if (bytes.rfind("HTTP/1.", 0) != 0 || bytes.size() < 12) return r;
    r.status = std::atoi(bytes.c_str() + 9);
    const size_t end = bytes.find("\r\n\r\n");
    if (end == std::string::npos) return r;
    size_t at = bytes.find("\r\n") + 2;
    while (at < end) {
        const size_t eol = bytes.find("\r\n", at);
        const std::string line = bytes.substr(at, eol - at);
        const size_t colon = line.find(':');
        if (colon != std::string::npos) {
            std::string name = line.substr(0, colon);
            for (char& c : name) c = char(std::tolower((unsigned char)c));
            size_t v = colon + 1;
            while (v < line.size() && line[v] == ' ') ++v;
            r.headers.emplace(name, line.substr(v));
        }
        at = eol + 2;
    }
    r.body = bytes.substr(end + 4);
    const std::string cl = r.header("content-length");
    if (!cl.empty() && size_t(std::atoll(cl.c_str())) <= r.body.size()) r.body.resize(size_t(std::atoll(cl.c_str())));
    return r;
}

}  // namespace cambium::test

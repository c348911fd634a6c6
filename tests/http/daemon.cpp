#include "daemon.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

extern char** environ;

namespace cambium::test {

TempDir::TempDir() {
    std::string tmpl = (std::filesystem::temp_directory_path() / "cambium-http-XXXXXX").string();
    std::vector<char> buf(tmpl.begin(), tmpl.end());
    buf.push_back(0);
    if (!mkdtemp(buf.data())) throw std::runtime_error("mkdtemp failed");
    path_ = buf.data();
}

TempDir::~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
}

std::string built(const std::string& rel) { return std::string(CAMBIUM_BINARY_DIR) + "/" + rel; }
std::string source_file(const std::string& rel) { return std::string(CAMBIUM_SOURCE_DIR) + "/" + rel; }

std::string read_text(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
}

Daemon::Daemon(const std::string& cache_dir, std::vector<std::string> args, std::vector<std::string> env,
               bool wait_ready) {
    log_dir_ = std::make_unique<TempDir>();
    log_path_ = log_dir_->path() + "/cambiumd.log";
    int out[2];
    if (pipe(out) != 0) throw std::runtime_error("pipe failed");
    std::vector<std::string> argv_s = {built("server/cambiumd/cambiumd"), "--listen", "127.0.0.1:0", "--cache-dir",
                                       cache_dir};
    argv_s.insert(argv_s.end(), args.begin(), args.end());
    // The child's environment: ours, with `env` entries replacing same-named ones (built
    // before fork: only exec-safe calls happen in the child).
    std::vector<std::string> env_s;
    for (char** e = environ; *e; ++e) {
        const std::string kv = *e;
        const std::string name = kv.substr(0, kv.find('='));
        bool replaced = false;
        for (const std::string& x : env) replaced |= x.substr(0, x.find('=')) == name;
        if (!replaced) env_s.push_back(kv);
    }
    env_s.insert(env_s.end(), env.begin(), env.end());
    std::vector<char*> envp;
    for (auto& e : env_s) envp.push_back(const_cast<char*>(e.c_str()));
    envp.push_back(nullptr);
    std::vector<char*> av;
    for (auto& a : argv_s) av.push_back(const_cast<char*>(a.c_str()));
    av.push_back(nullptr);
    const std::string log_path = log_path_;
    pid_ = fork();
    if (pid_ < 0) throw std::runtime_error("fork failed");
    if (pid_ == 0) {
        dup2(out[1], 1);
        const int err = open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
        if (err >= 0) dup2(err, 2);
        close(out[0]);
        close(out[1]);
        prctl(PR_SET_PDEATHSIG, SIGKILL);  // no orphan daemons when a test process dies
        execve(av[0], av.data(), envp.data());
        _exit(127);
    }
    close(out[1]);
    // First stdout line: "cambiumd: listening on http://127.0.0.1:PORT".
    std::string line;
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (line.find('\n') == std::string::npos && std::chrono::steady_clock::now() < until) {
        pollfd p{out[0], POLLIN, 0};
        if (poll(&p, 1, 200) <= 0) continue;
        char buf[256];
        const ssize_t n = read(out[0], buf, sizeof buf);
        if (n <= 0) break;
        line.append(buf, size_t(n));
    }
    close(out[0]);
    const size_t colon = line.rfind(':');
    if (line.find("listening on") == std::string::npos || colon == std::string::npos) {
        ADD_FAILURE() << "cambiumd did not start; stdout: " << line << "\nstderr:\n" << log();
        stop(9);
        throw std::runtime_error("cambiumd did not start");
    }
    port_ = std::atoi(line.c_str() + colon + 1);
    if (!wait_ready) return;
    auto cli = client();
    while (std::chrono::steady_clock::now() < until + std::chrono::seconds(120)) {
        auto r = cli->Get("/readyz");
        if (r && r->status == 200) return;
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    ADD_FAILURE() << "cambiumd never became ready:\n" << log();
    throw std::runtime_error("cambiumd not ready");
}

Daemon::~Daemon() {
    if (pid_ > 0) stop(9);
}

std::unique_ptr<httplib::Client> Daemon::client() const {
    auto c = std::make_unique<httplib::Client>("127.0.0.1", port_);
    c->set_connection_timeout(10);
    c->set_read_timeout(300);
    return c;
}

int exit_status_of(const std::string& bin, const std::string& args) {
    const int st = std::system((bin + " " + args + " >/dev/null 2>&1").c_str());
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

int Daemon::wait_exit() {
    if (pid_ <= 0) return -1;
    int st = 0;
    while (waitpid(pid_, &st, 0) < 0 && errno == EINTR) {
    }
    pid_ = -1;
    if (WIFEXITED(st)) return WEXITSTATUS(st);
    if (WIFSIGNALED(st)) return 128 + WTERMSIG(st);
    return -1;
}

int Daemon::stop(int sig) {
    if (pid_ <= 0) return -1;
    kill(pid_, sig);
    return wait_exit();
}

std::string Daemon::log() const { return read_text(log_path_); }

std::string raw_exchange(int port, const std::string& request, int idle_ms, bool* closed) {
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(uint16_t(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
        close(fd);
        return {};
    }
    size_t sent = 0;
    std::string got;
    bool eof = false;
    while (sent < request.size()) {
        const ssize_t n = send(fd, request.data() + sent, request.size() - sent, MSG_NOSIGNAL);
        if (n <= 0) break;
        sent += size_t(n);
    }
    for (;;) {
        pollfd p{fd, POLLIN, 0};
        if (poll(&p, 1, idle_ms) <= 0) break;
        char buf[65536];
        const ssize_t n = recv(fd, buf, sizeof buf, 0);
        if (n <= 0) {
            eof = true;
            break;
        }
        got.append(buf, size_t(n));
    }
    close(fd);
    if (closed) *closed = eof;
    return got;
}

double metric(const std::string& text, const std::string& series) {
    std::istringstream ss(text);
    std::string line;
    while (std::getline(ss, line))
        if (line.size() > series.size() && line.compare(0, series.size(), series) == 0 && line[series.size()] == ' ')
            return std::atof(line.c_str() + series.size() + 1);
    return -1;
}

double metric_of(const Daemon& d, const std::string& series) {
    auto r = d.client()->Get("/metrics");
    if (!r || r->status != 200) return -2;
    return metric(r->body, series);
}

nlohmann::json two_branch(double dx, double voxel, const std::string& format) {
    using nlohmann::json;
    json j = {{"skeleton",
               {{"internodes", json::array({{{"id", 0},
                                             {"parent", nullptr},
                                             {"start", {dx, 0, 0}},
                                             {"end", {dx, 0, 3.8}},
                                             {"base_radius", 0.5},
                                             {"tip_radius", 0.3}},
                                            {{"id", 1},
                                             {"parent", 0},
                                             {"start", {dx, 0, 1.9}},
                                             {"end", {dx + 2, 0, 1.9}},
                                             {"base_radius", 0.2},
                                             {"tip_radius", 0.1}}})}}},
              {"mesh", {{"voxel_size", voxel}}}};
    if (!format.empty()) j["format"] = format;
    return j;
}

}  // namespace cambium::test

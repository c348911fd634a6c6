// Test helpers: a real cambiumd process on 127.0.0.1 (a free port it picks itself), with
// a temporary cache folder, plus raw-socket and metrics helpers.
#pragma once
#include <httplib.h>
#include <sys/types.h>

#include <map>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace cambium::test {

// A temporary folder removed with everything in it when destroyed.
class TempDir {
public:
    TempDir();
    ~TempDir();
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
    const std::string& path() const { return path_; }

private:
    std::string path_;
};

class Daemon {
public:
    // Starts build/server/cambiumd/cambiumd --listen 127.0.0.1:0 --cache-dir DIR ARGS...
    // with extra environment variables ("NAME=value"), waits for its port, and (ready)
    // for /readyz to answer 200. Aborts the test (fatal failure) when it cannot.
    Daemon(const std::string& cache_dir, std::vector<std::string> args = {}, std::vector<std::string> env = {},
           bool wait_ready = true);
    ~Daemon();  // SIGKILL if still running
    Daemon(const Daemon&) = delete;
    Daemon& operator=(const Daemon&) = delete;

    int port() const { return port_; }
    pid_t pid() const { return pid_; }
    std::string url() const { return "http://127.0.0.1:" + std::to_string(port_); }
    std::unique_ptr<httplib::Client> client() const;

    // Sends `sig` and waits for the exit; returns the exit status (128 + signal if killed).
    int stop(int sig = 15);
    // Waits for the process to exit on its own; returns the status like stop().
    int wait_exit();
    // The daemon's stderr so far (for failure messages).
    std::string log() const;

private:
    pid_t pid_ = -1;
    int port_ = 0;
    std::string log_path_;
    std::unique_ptr<TempDir> log_dir_;
};

// Path of a built executable under the build folder ("server/cambiumd/cambiumd").
std::string built(const std::string& rel);
std::string source_file(const std::string& rel);
std::string read_text(const std::string& path);
// Runs `bin args` through the shell with its output discarded; its exit status, or -1
// where it did not exit.
int exit_status_of(const std::string& bin, const std::string& args);

// Sends raw bytes on a new connection to 127.0.0.1:port and returns everything received
// until the peer closes or `idle_ms` pass without data. `closed` tells which.
std::string raw_exchange(int port, const std::string& request, int idle_ms, bool* closed = nullptr);

// The value of one series in Prometheus text ("name{labels}" exactly), or -1 if absent.
double metric(const std::string& text, const std::string& series);
double metric_of(const Daemon& d, const std::string& series);

// The two-branch example, translated by dx along x, at the given voxel size; with
// `format` when not empty.
nlohmann::json two_branch(double dx = 0, double voxel = 0.05, const std::string& format = "");

}  // namespace cambium::test

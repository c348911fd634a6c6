// The serving process's watchdog and its test-only fault hook (docs/operations.md,
// "Process model").
//
// ComputeWatch: every request compute (a mesh/volume/preview/flow flight or a field task)
// registers while it runs on a worker. overdue(limit) names one that has run longer than
// `limit` seconds: a compute that neither finished nor stopped at its time budget is
// stuck in a kernel (an enqueue or a finish that never returns, a loop that never ends),
// and the only sure way to get its worker back is to end the process; cambiumd's
// heartbeat thread then exits with kWatchdogExit and the supervisor starts a fresh one.
// Thread-safe; begin/end are a mutex and a map insert/erase per compute.
//
// FaultHook: a test hook, inert unless the environment variable CAMBIUM_FAULT is set
// when the process starts (read once, in the constructor). Values:
//   hang-kernel      the next request compute blocks forever (cannot be cancelled)
//   crash-kernel     the next request compute stores through a null pointer (SIGSEGV)
//   stall-heartbeat  the process stops heartbeating to its supervisor once ready
// The supervisor clears CAMBIUM_FAULT for the processes it restarts, so a fault fires in
// the first serving process only. An unknown value is a start-up error.
#pragma once
#include <chrono>
#include <cstdint>
#include <map>
#include <mutex>
#include <string>

namespace cambium::http {

constexpr int kWatchdogExit = 70;  // EX_SOFTWARE: the serving process ended itself

class ComputeWatch {
public:
    class Scope {
    public:
        Scope(ComputeWatch& w, std::string what) : w_(w), id_(w.begin(std::move(what))) {}
        ~Scope() { w_.end(id_); }
        Scope(const Scope&) = delete;
        Scope& operator=(const Scope&) = delete;

    private:
        ComputeWatch& w_;
        uint64_t id_;
    };

    uint64_t begin(std::string what);
    void end(uint64_t id);
    // "" when every registered compute has run at most limit_s; else a description of the
    // oldest one ("mesh <key> has run 125.1 s").
    std::string overdue(double limit_s) const;
    size_t running() const;

private:
    struct Item {
        std::chrono::steady_clock::time_point start;
        std::string what;
    };
    mutable std::mutex mu_;
    uint64_t next_ = 0;
    std::map<uint64_t, Item> items_;
};

class FaultHook {
public:
    enum class Kind { none, hang_kernel, crash_kernel, stall_heartbeat };
    FaultHook();  // reads CAMBIUM_FAULT; throws std::runtime_error for an unknown value
    Kind kind() const { return kind_; }
    // In the compute path: fires hang-kernel / crash-kernel once (never returns then).
    void in_compute();
    bool stall_heartbeat() const { return kind_ == Kind::stall_heartbeat; }

private:
    Kind kind_ = Kind::none;
    std::mutex mu_;
    bool fired_ = false;
};

}  // namespace cambium::http

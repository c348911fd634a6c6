#include "http/watchdog.hpp"

#include <signal.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <stdexcept>

namespace cambium::http {

uint64_t ComputeWatch::begin(std::string what) {
    std::lock_guard<std::mutex> lk(mu_);
    const uint64_t id = next_++;
    items_.emplace(id, Item{std::chrono::steady_clock::now(), std::move(what)});
    return id;
}

void ComputeWatch::end(uint64_t id) {
    std::lock_guard<std::mutex> lk(mu_);
    items_.erase(id);
}

std::string ComputeWatch::overdue(double limit_s) const {
    std::lock_guard<std::mutex> lk(mu_);
    const auto now = std::chrono::steady_clock::now();
    const Item* oldest = nullptr;
    for (const auto& [id, it] : items_)
        if (!oldest || it.start < oldest->start) oldest = &it;
    if (!oldest) return {};
    const double s = std::chrono::duration<double>(now - oldest->start).count();
    if (s <= limit_s) return {};
    char buf[64];
    std::snprintf(buf, sizeof buf, " has run %.1f s", s);
    return oldest->what + buf;
}

size_t ComputeWatch::running() const {
    std::lock_guard<std::mutex> lk(mu_);
    return items_.size();
}

FaultHook::FaultHook() {
    const char* v = std::getenv("CAMBIUM_FAULT");
    if (!v || !*v) return;
    const std::string s = v;
    if (s == "hang-kernel") kind_ = Kind::hang_kernel;
    else if (s == "crash-kernel") kind_ = Kind::crash_kernel;
    else if (s == "stall-heartbeat") kind_ = Kind::stall_heartbeat;
    else
        throw std::runtime_error("CAMBIUM_FAULT=" + s +
                                 ": unknown fault (a test hook: hang-kernel, crash-kernel or stall-heartbeat)");
    std::fprintf(stderr, "cambiumd: test fault hook armed: CAMBIUM_FAULT=%s\n", s.c_str());
}

void FaultHook::in_compute() {
    if (kind_ != Kind::hang_kernel && kind_ != Kind::crash_kernel) return;
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (fired_) return;
        fired_ = true;
    }
    if (kind_ == Kind::crash_kernel) {
        std::fprintf(stderr, "cambiumd: test fault: crash-kernel: a null-pointer store in a compute\n");
        // A real invalid access, not raise(): LLVM (loaded by PoCL) installs a SIGSEGV
        // handler that cleans up and returns, so only a faulting instruction, executed
        // again with the default action, ends the process as a kernel bug would.
        volatile int* volatile p = nullptr;
        *p = 1;
        return;
    }
    std::fprintf(stderr, "cambiumd: test fault: hang-kernel: this compute never returns\n");
    for (;;) ::pause();  // no cooperative way out, like a kernel that never finishes
}

}  // namespace cambium::http

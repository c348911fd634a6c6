#include "batch/planner.hpp"

#include <atomic>
#include <cstdio>
#include <exception>

#include "core/cancel.hpp"
#include "core/problem.hpp"
#include "core/timing.hpp"

namespace cambium::batch {

using Clock = std::chrono::steady_clock;

struct Planner::Job {
    std::shared_ptr<const nlohmann::json> doc;
    Clock::time_point arrival, deadline;
    std::atomic<bool> abandoned{false};  // the caller stopped waiting (deadline, shutdown)
    bool finished = false;               // under Planner::mu_
    PlanResult result;
    std::exception_ptr error;
};

Planner::Planner(PlannerOptions opt, const Engine& engine, ForestLimits limits)
    : opt_(opt), engine_(engine), limits_(limits) {
    if (opt_.threads == 0) opt_.threads = 1;
    for (size_t i = 0; i < opt_.threads; ++i) threads_.emplace_back([this] { worker(); });
}

Planner::~Planner() {
    {
        std::lock_guard<std::mutex> lk(mu_);
        stopping_ = true;
        for (auto& j : jobs_) j->abandoned = true;
    }
    cv_.notify_all();
    for (auto& t : threads_) t.join();
}

size_t Planner::queued() const {
    std::lock_guard<std::mutex> lk(mu_);
    return in_flight_;
}

PlanResult Planner::plan(std::shared_ptr<const nlohmann::json> doc) {
    auto job = std::make_shared<Job>();
    job->doc = std::move(doc);
    job->arrival = Clock::now();
    job->deadline = job->arrival + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(opt_.deadline_s));
    std::unique_lock<std::mutex> lk(mu_);
    if (stopping_) throw Problem(503, "shutting-down", "Shutting down", "the server is shutting down");
    if (in_flight_ >= opt_.max_queued)
        throw Problem(503, "overloaded", "Service overloaded",
                      std::to_string(in_flight_) + " batches are being planned (limit " +
                          std::to_string(opt_.max_queued) + "); retry later");
    ++in_flight_;
    jobs_.push_back(job);
    cv_.notify_all();
    const bool done = cv_.wait_until(lk, job->deadline, [&] { return job->finished || stopping_; });
    bool timed_out = !done || !job->finished;
    if (!timed_out && job->error) {  // the deadline's cancellation reached the worker first
        try {
            std::rethrow_exception(job->error);
        } catch (const Cancelled&) {
            timed_out = true;
        } catch (...) {
        }
    }
    if (timed_out) {
        job->abandoned = true;  // the worker drops it, or stops it at its next check
        if (stopping_) throw Problem(503, "shutting-down", "Shutting down", "the server is shutting down");
        char b[160];
        std::snprintf(b, sizeof b, "the batch was not planned within %.3g s (--plan-timeout); retry later",
                      opt_.deadline_s);
        throw Problem(503, "planning-timeout", "Planning timed out", b);
    }
    if (job->error) std::rethrow_exception(job->error);
    return job->result;
}

void Planner::worker() {
    std::unique_lock<std::mutex> lk(mu_);
    for (;;) {
        cv_.wait(lk, [&] { return stopping_ || !jobs_.empty(); });
        if (jobs_.empty()) return;  // stopping
        std::shared_ptr<Job> job = jobs_.front();
        jobs_.pop_front();
        if (job->abandoned || Clock::now() >= job->deadline) {
            --in_flight_;
            continue;
        }
        lk.unlock();
        const auto t0 = Clock::now();
        PlanResult r;
        std::exception_ptr err;
        try {
            const CancelCheck cancelled = [j = job.get()] { return j->abandoned.load() || Clock::now() >= j->deadline; };
            r.plan = std::make_shared<const ForestPlan>(plan_forest(*job->doc, engine_, limits_, cancelled, &r.work));
        } catch (...) {
            err = std::current_exception();
        }
        const auto t1 = Clock::now();
        r.ms = ms_between(t0, t1);
        r.wait_ms = ms_between(job->arrival, t0);
        lk.lock();
        job->result = std::move(r);
        job->error = err;
        job->finished = true;
        job->doc.reset();
        --in_flight_;
        cv_.notify_all();
    }
}

}  // namespace cambium::batch

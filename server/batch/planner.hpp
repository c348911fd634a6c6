// Batch planning off the connection threads (POST /v1/batches).
//
// plan_forest() parses every distinct spec of a batch and expands its L-systems: bounded
// work (ForestLimits::max_work), but seconds of it at the limit. A Planner runs it on its
// own few threads so that a burst of batches takes those threads and not the connection
// threads' cores (the 64 connection threads keep answering /healthz and assets), and
// under a deadline from the request's arrival, so that a queue of plans cannot grow
// without bound.
//
// Contract: thread-safe. plan() blocks the caller until its plan is made or refused:
//   - the plan;
//   - the Problem plan_forest threw (422, pointer into the batch);
//   - Problem 503 "overloaded" when max_queued plans already wait or run;
//   - Problem 503 "planning-timeout" when the deadline passes first: the planning is
//     cancelled at its next check (between trees and within L-system expansions).
// Destruction cancels queued and running plans and joins the threads.
#pragma once
#include <chrono>
#include <condition_variable>
#include <deque>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "batch/forest.hpp"

namespace cambium::batch {

struct PlannerOptions {
    size_t threads = 1;       // --plan-threads
    size_t max_queued = 16;   // plans waiting or running; beyond, 503
    double deadline_s = 10;   // --plan-timeout: arrival to plan
};

struct PlanResult {
    std::shared_ptr<const ForestPlan> plan;
    size_t work = 0;   // spec::ParseBudget units the plan charged
    double ms = 0;     // planning time on the planner thread
    double wait_ms = 0;  // time queued before it
};

class Planner {
public:
    Planner(PlannerOptions opt, const Engine& engine, ForestLimits limits);
    ~Planner();
    Planner(const Planner&) = delete;
    Planner& operator=(const Planner&) = delete;

    PlanResult plan(std::shared_ptr<const nlohmann::json> doc);
    size_t queued() const;

private:
    struct Job;
    void worker();

    PlannerOptions opt_;
    const Engine& engine_;
    ForestLimits limits_;
    mutable std::mutex mu_;
    std::condition_variable cv_;
    std::deque<std::shared_ptr<Job>> jobs_;
    size_t in_flight_ = 0;  // queued + running
    bool stopping_ = false;
    std::vector<std::thread> threads_;
};

}  // namespace cambium::batch

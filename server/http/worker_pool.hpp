// A bounded pool of compute workers, off the HTTP threads.
//
// Contract: try_submit() never blocks. It accepts a job only while the jobs running plus
// the jobs queued are fewer than workers + queue_capacity, and returns false otherwise
// (the caller answers 503 + Retry-After). Jobs run in submission order. close() stops
// accepting and calls cancel() (not run()) of every queued job, so the requests waiting
// on them get an answer; shutdown() also waits for the running jobs. Both are idempotent;
// the destructor calls shutdown(). run() and cancel() must not throw (exceptions there terminate: they are
// programming errors, the job itself catches what the compute throws).
#pragma once
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace cambium::http {

class WorkerPool {
public:
    struct Job {
        std::function<void()> run;
        std::function<void()> cancel;  // may be empty
    };

    WorkerPool(unsigned workers, unsigned queue_capacity);
    ~WorkerPool();
    WorkerPool(const WorkerPool&) = delete;
    WorkerPool& operator=(const WorkerPool&) = delete;

    bool try_submit(Job job);
    // Stops accepting and cancels the queued jobs; running jobs go on. Does not block.
    void close();
    // close(), then waits for the running jobs.
    void shutdown();

    size_t queued() const;
    size_t running() const;
    unsigned workers() const { return workers_; }
    unsigned queue_capacity() const { return capacity_; }

private:
    void loop();

    mutable std::mutex mu_;
    std::mutex join_mu_;  // serialises shutdown() callers
    std::condition_variable cv_;
    std::deque<Job> queue_;
    size_t running_ = 0;
    unsigned workers_, capacity_;
    bool stopping_ = false;
    std::vector<std::thread> threads_;
};

}  // namespace cambium::http

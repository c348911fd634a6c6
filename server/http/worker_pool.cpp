#include "http/worker_pool.hpp"

namespace cambium::http {

WorkerPool::WorkerPool(unsigned workers, unsigned queue_capacity)
    : workers_(workers ? workers : 1), capacity_(queue_capacity) {
    workers = workers_;
    threads_.reserve(workers);
    for (unsigned i = 0; i < workers; ++i) threads_.emplace_back([this] { loop(); });
}

WorkerPool::~WorkerPool() { shutdown(); }

bool WorkerPool::try_submit(Job job) {
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (stopping_) return false;
        if (running_ + queue_.size() >= size_t(workers_) + capacity_) return false;
        queue_.push_back(std::move(job));
    }
    cv_.notify_one();
    return true;
}

void WorkerPool::close() {
    std::deque<Job> dropped;
    {
        std::lock_guard<std::mutex> lk(mu_);
        stopping_ = true;
        dropped.swap(queue_);
    }
    cv_.notify_all();
    for (Job& j : dropped)
        if (j.cancel) j.cancel();
}

void WorkerPool::shutdown() {
    close();
    std::lock_guard<std::mutex> join_lock(join_mu_);
    for (std::thread& t : threads_)
        if (t.joinable()) t.join();
}

size_t WorkerPool::queued() const {
    std::lock_guard<std::mutex> lk(mu_);
    return queue_.size();
}

size_t WorkerPool::running() const {
    std::lock_guard<std::mutex> lk(mu_);
    return running_;
}

void WorkerPool::loop() {
    for (;;) {
        Job job;
        {
            std::unique_lock<std::mutex> lk(mu_);
            cv_.wait(lk, [this] { return stopping_ || !queue_.empty(); });
            if (queue_.empty()) return;  // stopping and nothing left
            job = std::move(queue_.front());
            queue_.pop_front();
            ++running_;
        }
        job.run();
        std::lock_guard<std::mutex> lk(mu_);
        --running_;
    }
}

}  // namespace cambium::http

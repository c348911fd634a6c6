#include "batch/scheduler.hpp"

#include <algorithm>
#include <chrono>

namespace cambium::batch {

using Clock = std::chrono::steady_clock;

Scheduler::Scheduler(std::vector<std::string> labels, std::vector<unsigned> compute_units) : dev_(labels.size()) {
    for (size_t d = 0; d < dev_.size(); ++d) {
        dev_[d].st.label = labels[d];
        dev_[d].st.compute_units = std::max(1u, d < compute_units.size() ? compute_units[d] : 1u);
    }
    for (size_t d = 0; d < dev_.size(); ++d) dev_[d].worker = std::thread([this, d] { loop(d); });
}

Scheduler::~Scheduler() { shutdown(); }

double Scheduler::throughput_locked(size_t d) const {
    const DeviceStats& s = dev_[d].st;
    if (s.measured) return s.throughput;
    double per_unit = 0;
    unsigned units = 0;
    for (const Device& o : dev_)
        if (o.st.measured) {
            per_unit += o.st.throughput;
            units += o.st.compute_units;
        }
    return units ? per_unit / units * s.compute_units : double(s.compute_units);
}

double Scheduler::backlog_locked(size_t d) const {
    const Device& v = dev_[d];
    double left = 0;
    if (v.st.running) {
        const double elapsed = std::chrono::duration<double>(Clock::now() - v.running_since).count();
        left = std::max(v.running_cost - elapsed * throughput_locked(d), 0.1 * v.running_cost);
    }
    return (left + v.queued_cost) / throughput_locked(d);
}

size_t Scheduler::submit(Task t) {
    std::unique_lock<std::mutex> lk(mu_);
    if (stopping_ || dev_.empty()) {
        lk.unlock();
        if (t.cancel) t.cancel();
        return 0;
    }
    size_t best = 0;
    double best_finish = 0;
    for (size_t d = 0; d < dev_.size(); ++d) {
        const double finish = backlog_locked(d) + t.cost / throughput_locked(d);
        if (d == 0 || finish < best_finish) {
            best = d;
            best_finish = finish;
        }
    }
    dev_[best].queued_cost += t.cost;
    dev_[best].queue.push_back(std::move(t));
    dev_[best].st.queued = dev_[best].queue.size();
    cv_.notify_all();
    return best;
}

size_t Scheduler::cancel_group(uint64_t group) {
    std::vector<Task> dropped;
    {
        std::lock_guard<std::mutex> lk(mu_);
        for (Device& v : dev_) {
            for (auto it = v.queue.begin(); it != v.queue.end();) {
                if (it->group == group) {
                    v.queued_cost -= it->cost;
                    dropped.push_back(std::move(*it));
                    it = v.queue.erase(it);
                } else {
                    ++it;
                }
            }
            v.st.queued = v.queue.size();
            if (v.queue.empty()) v.queued_cost = 0;
        }
    }
    for (Task& t : dropped)
        if (t.cancel) t.cancel();
    return dropped.size();
}

void Scheduler::shutdown() {
    std::vector<Task> dropped;
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (stopping_ && std::none_of(dev_.begin(), dev_.end(), [](const Device& v) { return v.worker.joinable(); }))
            return;
        stopping_ = true;
        for (Device& v : dev_) {
            for (Task& t : v.queue) dropped.push_back(std::move(t));
            v.queue.clear();
            v.queued_cost = 0;
            v.st.queued = 0;
        }
        cv_.notify_all();
    }
    for (Task& t : dropped)
        if (t.cancel) t.cancel();
    for (Device& v : dev_)
        if (v.worker.joinable() && v.worker.get_id() != std::this_thread::get_id()) v.worker.join();
}

std::vector<Scheduler::DeviceStats> Scheduler::stats() const {
    std::lock_guard<std::mutex> lk(mu_);
    std::vector<DeviceStats> out;
    for (size_t d = 0; d < dev_.size(); ++d) {
        DeviceStats s = dev_[d].st;
        s.throughput = throughput_locked(d);
        out.push_back(s);
    }
    return out;
}

double Scheduler::drain_seconds() const {
    std::lock_guard<std::mutex> lk(mu_);
    bool any = false;
    double cost = 0, thr = 0;
    for (size_t d = 0; d < dev_.size(); ++d) {
        any = any || dev_[d].st.measured;
        cost += backlog_locked(d) * throughput_locked(d);
        thr += throughput_locked(d);
    }
    return any && thr > 0 ? cost / thr : -1;
}

void Scheduler::loop(size_t d) {
    std::unique_lock<std::mutex> lk(mu_);
    for (;;) {
        Task task;
        bool stolen = false;
        cv_.wait(lk, [&] {
            if (stopping_ || !dev_[d].queue.empty()) return true;
            for (const Device& o : dev_)
                if (!o.queue.empty()) return true;  // maybe worth stealing
            return false;
        });
        if (stopping_) return;
        Device& me = dev_[d];
        if (!me.queue.empty()) {
            task = std::move(me.queue.front());
            me.queue.pop_front();
        } else {
            // Steal the last task of the queue whose holder would reach it latest, if this
            // device would finish it sooner.
            size_t from = dev_.size();
            double gain = 0;
            for (size_t o = 0; o < dev_.size(); ++o) {
                if (o == d || dev_[o].queue.empty()) continue;
                const double there = backlog_locked(o);
                const double here = dev_[o].queue.back().cost / throughput_locked(d);
                if (there - here > gain) {
                    gain = there - here;
                    from = o;
                }
            }
            if (from == dev_.size()) {
                // Nothing worth taking now: wait for a change (a task finishing elsewhere
                // or a new submission), re-checking periodically as estimates age.
                cv_.wait_for(lk, std::chrono::milliseconds(200));
                continue;
            }
            task = std::move(dev_[from].queue.back());
            dev_[from].queue.pop_back();
            dev_[from].queued_cost = dev_[from].queue.empty() ? 0 : dev_[from].queued_cost - task.cost;
            dev_[from].st.queued = dev_[from].queue.size();
            stolen = true;
            me.queued_cost += task.cost;
        }
        me.queued_cost = me.queue.empty() ? 0 : me.queued_cost - task.cost;
        me.st.queued = me.queue.size();
        me.st.running = true;
        me.running_cost = task.cost;
        me.running_since = Clock::now();
        lk.unlock();
        const Clock::time_point t0 = Clock::now();
        task.run(d);
        const double s = std::chrono::duration<double>(Clock::now() - t0).count();
        lk.lock();
        me.st.running = false;
        me.running_cost = 0;
        me.st.tasks += 1;
        me.st.stolen += stolen;
        me.st.busy_s += s;
        me.st.cost_done += task.cost;
        if (s > 0 && task.cost > 0) {
            const double rate = task.cost / s;
            me.st.throughput = me.st.measured ? 0.7 * me.st.throughput + 0.3 * rate : rate;
            me.st.measured = true;
        }
        cv_.notify_all();
    }
}

}  // namespace cambium::batch

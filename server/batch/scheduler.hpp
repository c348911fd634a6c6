// Heterogeneous scheduling of batch work over the OpenCL devices the service opened.
//
// One queue and one worker thread per device. A task carries its estimated cost (for a
// tree: spec::estimate_voxels, the narrow-band voxels its surface needs) and goes to the
// queue of the device where it is expected to finish first:
//     finish(d) = (left of the running task + queued cost + cost) / throughput(d),
// where throughput(d) is the device's measured rate in cost units per second (an
// exponentially weighted mean over its finished tasks, weight 0.3 for the newest). A
// device not measured yet is assumed to run as fast per compute unit as the measured ones
// (compute units alone before any measurement). An idle device with an empty queue takes
// the last task of another device's queue when it would finish it sooner than that
// device would reach it (work stealing corrects a bad guess).
//
// Contract: thread-safe. Task::run(device) runs on that device's worker thread and must
// not throw. cancel_group() drops the queued tasks of a group (calling their cancel()
// instead); running tasks finish. shutdown() (and the destructor) cancels what is queued
// and joins the workers. Statistics are cumulative since construction.
#pragma once
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace cambium::batch {

class Scheduler {
public:
    struct Task {
        uint64_t group = 0;
        double cost = 1;
        std::function<void(size_t device)> run;
        std::function<void()> cancel;  // may be empty
    };
    struct DeviceStats {
        std::string label;
        unsigned compute_units = 1;
        uint64_t tasks = 0, stolen = 0;  // finished; of them taken from another queue
        double busy_s = 0, cost_done = 0;
        double throughput = 0;           // cost units / s (estimated until measured)
        bool measured = false;
        size_t queued = 0;
        bool running = false;
    };

    // labels[i], compute_units[i]: device i (the same order as the service's engines).
    Scheduler(std::vector<std::string> labels, std::vector<unsigned> compute_units);
    ~Scheduler();
    Scheduler(const Scheduler&) = delete;
    Scheduler& operator=(const Scheduler&) = delete;

    // The device the task was queued on. After shutdown() the task is cancelled at once.
    size_t submit(Task t);
    size_t cancel_group(uint64_t group);  // tasks dropped
    void shutdown();

    std::vector<DeviceStats> stats() const;
    size_t devices() const { return dev_.size(); }
    // Queued plus running cost over the summed throughput: seconds until the devices are
    // idle, or a negative value when nothing has been measured yet.
    double drain_seconds() const;

private:
    struct Device {
        DeviceStats st;
        std::deque<Task> queue;
        double queued_cost = 0, running_cost = 0;
        std::chrono::steady_clock::time_point running_since;
        std::thread worker;
    };
    double throughput_locked(size_t d) const;
    double backlog_locked(size_t d) const;  // seconds until device d has done what it holds
    void loop(size_t d);

    mutable std::mutex mu_;
    std::condition_variable cv_;
    std::vector<Device> dev_;
    bool stopping_ = false;
};

}  // namespace cambium::batch

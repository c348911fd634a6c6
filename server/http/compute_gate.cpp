#include "http/compute_gate.hpp"

#include <cstdio>

#include "asset/asset.hpp"
#include "http/respond.hpp"
#include "http/state.hpp"

namespace cambium::http {

ComputeGate::OutcomePtr ComputeGate::await(std::string key, Clock::time_point deadline, httplib::Response& res,
                                           Work work) {
    if (key.empty()) key = "unshared:" + std::to_string(next_unshared_.fetch_add(1));  // never joined
    std::shared_ptr<Flight> flight;
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (waiting_.load() >= st_.opt.max_waiting) {
            st_.send_unavailable(res, Reject::too_many_waiting,
                                 std::to_string(st_.opt.max_waiting) + " requests are already waiting for computes",
                                 st_.retry_after_s());
            return nullptr;
        }
        auto it = flights_.find(key);
        if (it != flights_.end() && !it->second->cancel.load()) {
            flight = it->second;
            st_.metrics.count_join();
        } else {
            flight = std::make_shared<Flight>();
            flights_[key] = flight;  // replaces a cancelled flight of the key
            WorkerPool::Job job;
            job.run = [this, flight, key, work = std::move(work)] { run(flight, key, work); };
            job.cancel = [this, flight, key] { finish(flight, key, nullptr); };
            if (!st_.pool->try_submit(std::move(job))) {
                flights_.erase(key);
                if (st_.stopping.load()) {
                    st_.send_unavailable(res, Reject::shutting_down, "the server is shutting down", 1);
                } else {
                    st_.send_unavailable(res, Reject::queue_full,
                                         "the compute queue is full (" + std::to_string(st_.pool->workers()) +
                                             " running, " + std::to_string(st_.pool->queue_capacity()) + " queued)",
                                         st_.retry_after_s());
                }
                return nullptr;
            }
        }
        ++flight->waiters;
        ++waiting_;
    }
    const std::future_status status = flight->future.wait_until(deadline);
    --waiting_;
    if (status != std::future_status::ready) {
        bool last = false;
        {
            std::lock_guard<std::mutex> lk(mu_);
            // Nobody waits for it any more: the compute stops at its next stage, brick chunk
            // or flow step. Under the lock: a request joins only a flight not cancelled
            // (else it starts its own).
            last = --flight->waiters == 0;
            if (last) flight->cancel = true;
        }
        st_.metrics.count_timeout();
        send_problem(res, problem(504, "time-budget-exceeded", "Time budget exceeded",
                                  "no answer within the time budget of " + fmt_ms(st_.opt.time_budget_s) +
                                      (last ? " s; the compute is cancelled"
                                            : " s; the compute goes on for the other requests waiting for it")),
                     false);
        return nullptr;
    }
    OutcomePtr out = flight->future.get();
    if (out->cancelled) {
        st_.send_unavailable(res, Reject::shutting_down, "the server is shutting down", 1);
        return nullptr;
    }
    return out;
}

ComputeGate::OutcomePtr ComputeGate::await_asset(const std::string& key, std::shared_ptr<const spec::TreeSpec> spec,
                                                 Format fmt, httplib::Response& res) {
    return await(key, st_.deadline(), res, [this, spec, fmt, key](Outcome& out, const CancelCheck& cancelled) {
        bool hit = false;
        out.entry = st_.store->get_or_compute(
            key,
            [&] {
                st_.fault.in_compute();
                return st_.make_asset(*st_.engine.load(), *spec, fmt, key, &out.times, cancelled);
            },
            &hit);
        out.computed = !hit;
    });
}

void ComputeGate::finish(const std::shared_ptr<Flight>& flight, const std::string& key, std::shared_ptr<Outcome> out) {
    if (!out) {
        out = std::make_shared<Outcome>();
        out->cancelled = true;
    }
    {
        std::lock_guard<std::mutex> lk(mu_);
        auto it = flights_.find(key);
        if (it != flights_.end() && it->second == flight) flights_.erase(it);
    }
    flight->promise.set_value(std::move(out));
}

void ComputeGate::run(const std::shared_ptr<Flight>& flight, const std::string& key, const Work& work) {
    auto out = std::make_shared<Outcome>();
    bool abandoned = false;
    {
        std::lock_guard<std::mutex> lk(mu_);
        abandoned = flight->waiters == 0;  // everyone gave up while it was queued
    }
    if (abandoned) {
        finish(flight, key, nullptr);
        return;
    }
    try {
        ComputeWatch::Scope watched(st_.watch, key);
        work(*out, [flight] { return flight->cancel.load(); });
    } catch (const Problem&) {
        out->error = std::current_exception();
    } catch (const Cancelled&) {
        st_.metrics.count_cancelled();
        std::fprintf(stderr, "cambiumd: compute of %s cancelled: every request for it ran out of time\n", key.c_str());
        out->cancelled = true;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "cambiumd: compute of %s failed: %s\n", key.c_str(), e.what());
        st_.metrics.count_compute_failure();
        out->error = std::current_exception();
    }
    finish(flight, key, std::move(out));
}

}  // namespace cambium::http

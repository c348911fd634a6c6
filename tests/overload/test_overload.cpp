// Overload degrades gracefully (issue 13, part 3): a real cambiumd with one worker and a
// short queue gets more concurrent computes than it may hold. The excess is refused at
// once (503 problem+json with Retry-After) -- every refusal arrives before the first
// accepted compute finishes -- while /healthz keeps answering 200. Ordering, not clocks:
// each answer takes a ticket from one counter as it arrives.
#include <gtest/gtest.h>

#include <atomic>
#include <mutex>
#include <map>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "daemon.hpp"

using json = nlohmann::json;
using namespace cambium::test;

namespace {

struct Answer {
    int status = 0;  // 0: no response
    int ticket = -1;
    std::string type, retry_after, body;
};

// Fires every spec at once (one thread and connection each) and returns the answers with
// their arrival tickets; `health` collects the /healthz answers (status, ticket) polled
// on another connection all the while.
std::vector<Answer> fire(const Daemon& d, const std::vector<json>& specs, std::vector<std::pair<int, int>>* health) {
    std::atomic<int> tickets{0};
    std::atomic<int> left{int(specs.size())};
    std::vector<Answer> out(specs.size());
    std::mutex hmu;
    std::thread poller([&] {
        auto c = d.client();
        while (left.load() > 0) {
            auto r = c->Get("/healthz");
            const int t = tickets.fetch_add(1);
            std::lock_guard<std::mutex> lk(hmu);
            health->push_back({r ? r->status : 0, t});
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
    });
    std::atomic<int> ready{0};
    std::vector<std::thread> threads;
    for (size_t i = 0; i < specs.size(); ++i)
        threads.emplace_back([&, i] {
            auto c = d.client();
            const std::string body = specs[i].dump();
            ++ready;
            while (ready.load() < int(specs.size())) std::this_thread::yield();  // all at once
            auto r = c->Post("/v1/meshes", body, "application/json");
            Answer& a = out[i];
            a.ticket = tickets.fetch_add(1);
            if (r) {
                a.status = r->status;
                a.retry_after = r->get_header_value("Retry-After");
                a.body = r->body;
                const json j = json::parse(r->body, nullptr, false);
                if (j.is_object()) a.type = j.value("type", "");
            }
            --left;
        });
    for (auto& t : threads) t.join();
    poller.join();
    return out;
}

// The answers of fire(): 200s and 503s (each an `overloaded` problem with a Retry-After
// of at least 1 s), with the first 200's and the last 503's arrival tickets.
struct Outcome {
    int ok = 0, refused = 0, first_ok = 1 << 30, last_refused = -1;
};
void tally(const std::vector<Answer>& got, Outcome& o) {
    for (const Answer& a : got) {
        if (a.status == 200) {
            ++o.ok;
            o.first_ok = std::min(o.first_ok, a.ticket);
        } else {
            ASSERT_EQ(a.status, 503) << a.body;
            ++o.refused;
            o.last_refused = std::max(o.last_refused, a.ticket);
            EXPECT_EQ(a.type, "https://cambium.dev/problems/overloaded") << a.body;
            EXPECT_GE(std::atoi(a.retry_after.c_str()), 1) << "Retry-After: " << a.retry_after;
        }
    }
}

// One worker, one queue slot: of six distinct slow computes two are held (running and
// queued), four are refused with queue_full at once.
TEST(Overload, ExcessComputesAre503AtOnceWithRetryAfterWhileHealthStaysGreen) {
    TempDir dir;
    Daemon d(dir.path(), {"--workers", "1", "--queue", "1", "--max-waiting", "16", "--http-threads", "32",
                          "--debug-compute-delay-ms", "2500"});
    std::vector<json> specs;
    for (int i = 0; i < 6; ++i) specs.push_back(two_branch(5.0 * i, 0.1));
    std::vector<std::pair<int, int>> health;
    const std::vector<Answer> got = fire(d, specs, &health);

    Outcome o;
    ASSERT_NO_FATAL_FAILURE(tally(got, o));
    const int ok = o.ok, refused = o.refused, first_ok = o.first_ok, last_refused = o.last_refused;
    EXPECT_EQ(ok, 2);
    EXPECT_EQ(refused, 4);
    // At once: every refusal came before the first accepted compute finished.
    EXPECT_LT(last_refused, first_ok);
    // Health stayed green throughout, and answered while the computes were held.
    ASSERT_FALSE(health.empty());
    int during = 0;
    for (const auto& [status, ticket] : health) {
        EXPECT_EQ(status, 200) << "ticket " << ticket;
        during += ticket > last_refused && ticket < first_ok;
    }
    EXPECT_GT(during, 0) << "no /healthz answer between the refusals and the first compute";
    EXPECT_EQ(metric_of(d, "cambium_compute_rejected_total{reason=\"queue_full\"}"), 4);
    EXPECT_EQ(metric_of(d, "cambium_cache_computes_total"), 2);
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// Identical requests join one compute, but at most --max-waiting requests may wait: the
// others are refused (too_many_waiting) at once.
TEST(Overload, WaitersBeyondMaxWaitingAre503AtOnce) {
    TempDir dir;
    Daemon d(dir.path(), {"--workers", "1", "--max-waiting", "3", "--http-threads", "32", "--debug-compute-delay-ms",
                          "2500"});
    const std::vector<json> specs(7, two_branch(0, 0.1));
    std::vector<std::pair<int, int>> health;
    const std::vector<Answer> got = fire(d, specs, &health);
    Outcome o;
    ASSERT_NO_FATAL_FAILURE(tally(got, o));
    const int ok = o.ok, refused = o.refused, first_ok = o.first_ok, last_refused = o.last_refused;
    EXPECT_EQ(ok, 3);
    EXPECT_EQ(refused, 4);
    EXPECT_LT(last_refused, first_ok);
    for (const auto& [status, ticket] : health) EXPECT_EQ(status, 200) << "ticket " << ticket;
    EXPECT_EQ(metric_of(d, "cambium_compute_rejected_total{reason=\"too_many_waiting\"}"), 4);
    EXPECT_EQ(metric_of(d, "cambium_cache_computes_total"), 1);
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// Cooperative cancellation: a heavy compute past a small budget is answered 504 and
// stops at its next stage or brick chunk, freeing the only worker: the next request is
// served, and /metrics counts the cancel. Nothing of the heavy tree is cached.
TEST(Overload, ComputePastItsBudgetIsCancelledAndFreesItsWorker) {
    TempDir dir;
    Daemon d(dir.path(), {"--workers", "1", "--queue", "0", "--time-budget", "500ms"});
    auto r = d.client()->Post("/v1/meshes", two_branch(0, 0.002).dump(), "application/json");
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 504) << r->body;
    EXPECT_NE(r->body.find("cancelled"), std::string::npos) << r->body;
    // The worker comes back without the heavy tree finishing: cancelled, nothing cached.
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (metric_of(d, "cambium_computes_cancelled_total") != 1 && std::chrono::steady_clock::now() < until)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ASSERT_EQ(metric_of(d, "cambium_computes_cancelled_total"), 1) << d.log();
    EXPECT_EQ(metric_of(d, "cambium_compute_running"), 0);
    EXPECT_EQ(metric_of(d, "cambium_cache_entries{tier=\"memory\"}"), 0);
    EXPECT_NE(d.log().find("cancelled"), std::string::npos) << d.log();
    // With --queue 0 a busy worker would refuse it: served, so the worker is free.
    auto next = d.client()->Post("/v1/meshes", two_branch(5, 0.1).dump(), "application/json");
    ASSERT_TRUE(next);
    EXPECT_EQ(next->status, 200) << next->body;
    EXPECT_EQ(metric_of(d, "cambium_process_restarts_total{reason=\"watchdog\"}"), 0);
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// DELETE of a batch operation stops its running tree too (at its next cancellation point,
// here the test delay), and the device takes the next batch.
TEST(Overload, DeletingABatchCancelsItsRunningTree) {
    TempDir dir;
    Daemon d(dir.path(), {"--debug-compute-delay-ms", "2000"});
    auto get_op = [&](const std::string& id) {
        auto r = d.client()->Get(("/v1/operations/" + id).c_str());
        return r && r->status == 200 ? json::parse(r->body) : json();
    };
    std::map<std::string, std::string> tokens;  // cancel tokens by operation id
    auto submit = [&](double dx) {
        const json body = {{"trees", json::array({{{"spec", two_branch(dx, 0.1)}, {"position", {0, 0, 0}}}})}};
        auto r = d.client()->Post("/v1/batches", body.dump(), "application/json");
        EXPECT_TRUE(r && r->status == 202);
        if (!r) return std::string();
        const json op = json::parse(r->body);
        const std::string id = op["name"].get<std::string>().substr(11);
        tokens[id] = op["cancel_token"];
        return id;
    };
    const std::string id = submit(0);
    // Its tree is running once the cache counted the compute.
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (metric_of(d, "cambium_cache_computes_total") != 1 && std::chrono::steady_clock::now() < until)
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    ASSERT_EQ(metric_of(d, "cambium_cache_computes_total"), 1);
    auto del = d.client()->Delete(("/v1/operations/" + id).c_str(), httplib::Headers{{"Authorization", "Bearer " + tokens[id]}});
    ASSERT_TRUE(del && del->status == 200);
    EXPECT_EQ(json::parse(del->body)["metadata"]["state"], "CANCELLED") << del->body;
    while (metric_of(d, "cambium_computes_cancelled_total") != 1 && std::chrono::steady_clock::now() < until)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ASSERT_EQ(metric_of(d, "cambium_computes_cancelled_total"), 1) << d.log();
    EXPECT_NE(d.log().find("stopped: the operation ended"), std::string::npos) << d.log();
    EXPECT_EQ(metric_of(d, "cambium_cache_entries{tier=\"memory\"}"), 0);  // nothing cached
    const std::string next = submit(5);
    json op;
    while (std::chrono::steady_clock::now() < until) {
        op = get_op(next);
        if (op.is_object() && op["done"].get<bool>()) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    EXPECT_EQ(op["metadata"]["state"], "SUCCEEDED") << op.dump();
    EXPECT_EQ(d.stop(), 0) << d.log();
}

}  // namespace

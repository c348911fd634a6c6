// Batch operations shared by replicas (cambiumd --redis): any replica accepts a batch,
// answers its operation and takes its trees; the trees of a replica that died are taken
// over by the others.
//
// State in Redis (keys under cambium:):
//   op:<id>        hash: request, name, state (RUNNING | SUCCEEDED | FAILED | CANCELLED),
//                  create/update/end times, total_instances, unique_trees, done_instances,
//                  cache_hits, computed, response, error (JSON texts)
//   op:<id>:trees  hash: tree index -> {"key", "bytes", "hit", "by"} once it is made (HSETNX:
//                  the first result counts, so progress never goes back)
//   ops            sorted set of operation ids by creation time (GET /v1/operations)
//   batch:work     a stream of {op, tree} items, consumer group "cambium-batch"
//   op:<id>:assemble  a lease (SET NX PX) on making the scene and manifest
// Every replica runs a consumer: it reads an item (XREADGROUP) when one of its devices is
// free, makes the tree on the local Scheduler (through the Store, so the shared cache
// and its cross-replica leases apply), records it, and acknowledges the item (XACK).
// While a tree is being made its item is re-claimed by its holder every claim_idle_s / 3
// (XCLAIM, a heartbeat); an item idle for claim_idle_s (its holder died) is taken over by
// another replica (XAUTOCLAIM). A replica restarted under the same --replica name first
// takes back its own pending items. The replica that records the last tree takes the
// assemble lease and writes the scene, the manifest and the response. Finished
// operations expire ttl_s after they end (EXPIRE).
//
// Contract: thread-safe. submit() throws Problem 422 for a bad batch and Unavailable when
// Redis cannot be used (the service then runs the batch locally, BatchManager); get(),
// cancel() and list() throw Unavailable likewise.
#pragma once
#include <atomic>
#include <condition_variable>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "batch/batches.hpp"
#include "cache/redis.hpp"

namespace cambium::batch {

struct SharedOptions {
    double ttl_s = 86400;
    double claim_idle_s = 30;  // an item held this long without a heartbeat is taken over
    ForestLimits limits;
    std::string replica;       // consumer name (stable across restarts for a quick resume)
};

struct SharedStats {
    uint64_t submitted = 0, succeeded = 0, failed = 0, cancelled = 0, instances = 0;
    uint64_t items_taken = 0, items_reclaimed = 0, items_done = 0, trees_computed = 0, trees_cached = 0;
};

class SharedBatches {
public:
    struct Unavailable : std::runtime_error {
        using std::runtime_error::runtime_error;
    };

    SharedBatches(SharedOptions opt, cache::Store& store, std::shared_ptr<cache::Redis> redis,
                  std::vector<const Engine*> engines, ComputeFn compute, Scheduler& scheduler);
    ~SharedBatches();
    SharedBatches(const SharedBatches&) = delete;
    SharedBatches& operator=(const SharedBatches&) = delete;

    // A batch planned already (BatchManager::plan of the same document: planning runs on
    // its planner thread, under its deadline).
    nlohmann::json submit(const nlohmann::json& doc, std::shared_ptr<const ForestPlan> plan);
    std::optional<nlohmann::json> get(const std::string& id);
    // As BatchManager::cancel: the operation's cancel token, or an operator (`admin`).
    std::optional<nlohmann::json> cancel(const std::string& id, const std::string& token, bool admin = false);
    nlohmann::json list();
    // As BatchManager::list_page, for the operations in Redis.
    std::vector<ListedOperation> list_page(const ListCursor* cursor, size_t n);
    void shutdown();
    SharedStats stats() const;

private:
    struct Item {
        std::string entry, op;
        size_t tree = 0;
    };
    cache::RedisReply must(const std::vector<std::string>& argv);  // throws Unavailable
    std::shared_ptr<const ForestPlan> plan_of(const std::string& id, std::string* state);
    void consume();
    void take(const Item& item, bool reclaimed);
    void run_item(const Item& item, std::shared_ptr<const ForestPlan> plan, size_t device);
    bool record(const std::string& id, size_t tree, const std::string& key, uint64_t bytes, bool hit,
                const std::string& by, size_t instances);
    void maybe_finish(const std::string& id);
    void finish(const std::string& id, const char* state, const nlohmann::json& response, const nlohmann::json& error);
    void heartbeat();
    std::vector<Item> parse_entries(const cache::RedisReply& list);

    SharedOptions opt_;
    cache::Store& store_;
    std::shared_ptr<cache::Redis> redis_;
    std::vector<const Engine*> engines_;
    ComputeFn compute_;
    Scheduler& scheduler_;

    mutable std::mutex mu_;
    std::condition_variable cv_;
    std::map<std::string, std::shared_ptr<const ForestPlan>> plans_;  // small cache by op id
    std::set<std::string> in_flight_;                                  // stream entry ids being made here
    bool stopping_ = false;
    SharedStats st_;
    std::thread consumer_;
};

}  // namespace cambium::batch

// Batch operations (POST /v1/batches, /v1/operations): forest scenes computed in the
// background across every device, with progress, dedup, persistence and instanced output.
//
// An operation is a forest plan (forest.hpp) whose distinct trees are made once each:
// a tree already in the cache (under the key of any open device) is a cache hit and is not
// recomputed; the others go to the Scheduler, which runs them on the devices by measured
// throughput, each through Store::get_or_compute (so a batch and a POST /v1/meshes of the
// same tree on the same device compute it once). When every tree is there, the scene
// .glb (encode_instanced_scene: each tree once, instances by EXT_mesh_gpu_instancing) and
// the manifest (every instance with its tree's asset and transform) are stored in the cache
// as assets, and the operation is done with a response naming them.
//
// The 202 answer of submit() also carries "cancel_token" (new_cancel_token), which
// DELETE needs (cancel()); nothing else ever shows it again.
//
// Operations are Google AIP-151 long-running operations:
//   {"name": "operations/<id>", "done": bool,
//    "metadata": {"@type", "state", "progress": {"done", "total"}, "unique_trees",
//                 "cache_hits", "computed", "bytes", "eta_s", "devices", "create_time",
//                 "update_time"},
//    "response": {...} | "error": {"code", "message", "details"}}
// progress counts instances whose tree has been made (never decreases, also across a
// restart); "bytes" is the size of the trees' assets made so far.
//
// Persistence: every operation is a file <dir>/<id>.json (written to a temp file, fsync'ed
// and renamed), rewritten when a tree finishes and when it ends. resume() loads the folder
// at start-up: finished operations are served again until they expire (ttl_s after they
// ended: then the file is deleted), unfinished ones are planned again from their request
// and go on (trees made before the restart are cache hits). Cancelled operations (DELETE)
// end at once with error code 1 (CANCELLED); their queued trees are dropped, a running one
// finishes into the cache.
//
// Contract: thread-safe. submit() throws cambium::Problem for a bad request (422, pointer
// into the batch), Problem 503 "overloaded" when max_active operations are unfinished and
// Problem 507 "insufficient-storage" when the operation's file cannot be written (a full
// disk: nothing is left of it, and a later submit works once there is space).
#pragma once
#include "core/cancel.hpp"
#include <atomic>
#include <condition_variable>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "batch/forest.hpp"
#include "batch/planner.hpp"
#include "batch/scheduler.hpp"
#include "cache/store.hpp"
#include "engine/engine.hpp"

namespace cambium::batch {

struct BatchOptions {
    std::string dir;         // operations folder; created if missing
    double ttl_s = 86400;    // a finished operation is kept (and served) this long
    size_t max_active = 16;  // unfinished operations at once; 503 beyond
    ForestLimits limits;
    PlannerOptions planner;  // POST /v1/batches plans on these threads (planner.hpp)
    // Finished operations kept at most (--max-operations) and their files' bytes at most:
    // beyond either, the oldest finished are deleted (file and memory) before their ttl.
    size_t max_finished = 1000;
    uint64_t max_finished_bytes = 64ull << 20;
    // Told the bytes of every operation file in `dir` whenever they change (the service
    // counts them in the cache's disk budget: Store::set_reserved_disk_bytes). May be empty.
    std::function<void(uint64_t)> on_disk_bytes;
};

// A page of GET /v1/operations (AIP-158), newest first: operations are ordered by
// (create_time, id) descending; a cursor is the last one a page showed.
struct ListCursor {
    double create_time = 0;
    std::string id;
};
struct ListedOperation {
    double create_time = 0;
    std::string id;
    nlohmann::json op;
};
// The opaque page_token of a cursor, and back (false for a token this did not make).
std::string page_token(const ListCursor& c);
bool parse_page_token(const std::string& token, ListCursor& c);
// The list's order: (t1, id1) comes before (t2, id2), newest first (create times to the
// microsecond, then ids descending); after() is whether (t, id) comes after the cursor.
bool listed_before(double t1, const std::string& id1, double t2, const std::string& id2);
bool after(const ListCursor& c, double create_time, const std::string& id);

// Makes the cache entry of one tree on one device (the service's mesh compute: engine run,
// metadata). Throws Problem for a tree the engine refuses, std::exception otherwise.
// `cancelled` (may be empty) turns true when no operation wants the tree any more (its
// operation was cancelled or failed): the compute may stop by throwing cambium::Cancelled.
using ComputeFn = std::function<cache::Entry(size_t device, const spec::TreeSpec&, const RequestKey& key,
                                             const CancelCheck& cancelled)>;

struct BatchStats {
    uint64_t submitted = 0, succeeded = 0, failed = 0, cancelled = 0, resumed = 0, expired = 0;
    uint64_t evicted = 0;     // finished ones deleted early (max_finished, max_finished_bytes)
    uint64_t disk_bytes = 0;  // operation files now
    uint64_t trees_computed = 0, trees_cached = 0, instances = 0;
    uint64_t active = 0;  // unfinished now
};

// Shared by BatchManager and SharedBatches: the wall clock in seconds since the epoch, as
// RFC 3339 UTC with milliseconds, a new operation id (128 random bits, 32 lowercase hex),
// and the cached result of a request under the key of any of the engines (the first
// found, and its key in *key).
double unix_now();
std::string rfc3339(double unix_s);
std::string new_operation_id();
// Who may cancel an operation: its submitter, with the "cancel_token" of the 202 answer
// (256 random bits, 64 lowercase hex; only its SHA-256 is kept, on disk and in Redis), or
// an operator (the HTTP layer's --admin-token-file). token_matches compares the SHA-256 of
// `token` with `sha256_hex` in constant time.
std::string new_cancel_token();
std::string token_sha256(const std::string& token);
bool token_matches(const std::string& sha256_hex, const std::string& token);
std::optional<cache::Entry> find_cached(cache::Store& store, const std::vector<const Engine*>& engines,
                                        const RequestKey& k, std::string* key);

// Impostors of the trees whose spec asks for one ("impostor", docs/impostors.md): the key
// of s's impostor cached under any engine's key with all its parts ("" for none or not
// cached); ensure_impostor makes it on engines[device] when it is not (get_or_compute:
// one render per key), true when it was there (a cache hit); cached_impostors is
// cached_impostor per tree of a plan.
std::string cached_impostor(cache::Store& store, const std::vector<const Engine*>& engines, const spec::TreeSpec& s);
bool ensure_impostor(cache::Store& store, const std::vector<const Engine*>& engines, size_t device,
                     const spec::TreeSpec& s, const CancelCheck& cancelled);
std::vector<std::string> cached_impostors(cache::Store& store, const std::vector<const Engine*>& engines,
                                          const ForestPlan& plan);

// A tree's levels of detail with their switch distances (docs/batches.md "Levels of
// detail"), from its base entry's metadata ("lods", "bounds"): the manifest's "lods".
nlohmann::json lod_switches(const nlohmann::json& meta);

// The scene (.glb, instanced) and the manifest of a plan whose tree t is the cached asset
// keys[t]: both are put in the store, and the operation's response is returned; nullopt
// (with *missing) when some tree is not in the store. Throws what the scene encoder throws.
// impostors[t]: tree t's cached impostor key ("" for none; a tree whose spec asks for one
// without it is missing).
std::optional<nlohmann::json> make_forest_outputs(const ForestPlan& plan, const std::vector<std::string>& keys,
                                                  cache::Store& store, std::vector<size_t>* missing,
                                                  const std::vector<std::string>& impostors = {});

class BatchManager {
public:
    // engines[i] runs on scheduler device i; engines[0] plans and keys the requests.
    BatchManager(BatchOptions opt, cache::Store& store, std::vector<const Engine*> engines, ComputeFn compute);
    ~BatchManager();
    BatchManager(const BatchManager&) = delete;
    BatchManager& operator=(const BatchManager&) = delete;

    // Plans a batch on the planner's threads under its deadline (planner.hpp): the plan or
    // a Problem (422 for the batch, 503 overloaded / planning-timeout).
    PlanResult plan(std::shared_ptr<const nlohmann::json> doc);
    // The new operation of a planned batch (plan() of the same document).
    nlohmann::json submit(const nlohmann::json& doc, const PlanResult& plan);
    nlohmann::json submit(const nlohmann::json& doc);  // plan(), then submit()
    std::optional<nlohmann::json> get(const std::string& id) const;
    // Cancels the operation for a caller holding its cancel token, or for an operator
    // (`admin`): nullopt for no such operation, Problem 403 "forbidden" for a wrong token.
    std::optional<nlohmann::json> cancel(const std::string& id, const std::string& token, bool admin = false);
    nlohmann::json list() const;  // {"operations": [...]}, newest first (every one)
    // At most `n` operations after `cursor` (null: from the newest), newest first. The
    // batch lock is held only to copy the operations' pointers and to render each listed one.
    std::vector<ListedOperation> list_page(const ListCursor* cursor, size_t n) const;
    // Loads the folder (see above); call once, after construction. Returns the number of
    // operations resumed.
    size_t resume();
    // Cancels nothing: stops the scheduler (running trees finish), persists, joins.
    void shutdown();

    BatchStats stats() const;
    std::vector<Scheduler::DeviceStats> devices() const { return scheduler_.stats(); }
    Scheduler& scheduler() { return scheduler_; }  // shared with SharedBatches (one worker per device)
    static bool valid_id(const std::string& id);  // 32 lowercase hex

private:
    struct Op;
    void admit(const std::shared_ptr<Op>& op);                 // coordinator thread
    void run_tree(const std::shared_ptr<Op>& op, size_t tree, size_t device);
    void tree_done(const std::shared_ptr<Op>& op, size_t tree, const std::string& key, uint64_t bytes, bool hit,
                   size_t device);
    void fail(const std::shared_ptr<Op>& op, int code, const std::string& message, const nlohmann::json& details);
    void assemble(const std::shared_ptr<Op>& op);
    void release(const std::shared_ptr<Op>& op);
    nlohmann::json to_json_locked(const Op& op) const;
    nlohmann::json record_locked(const Op& op) const;  // what the file holds
    bool persist(const std::shared_ptr<Op>& op);  // false: the file could not be written
    void coordinator();
    void sweep();
    void trim();  // max_finished, max_finished_bytes
    void remove_files(const std::vector<std::string>& ids);
    void report_disk_bytes();  // opt_.on_disk_bytes with the current total

    BatchOptions opt_;
    cache::Store& store_;
    std::vector<const Engine*> engines_;
    ComputeFn compute_;
    Scheduler scheduler_;
    std::unique_ptr<Planner> planner_;

    mutable std::mutex mu_;
    std::mutex report_mu_;  // report_disk_bytes: one report at a time, in order
    std::condition_variable cv_;
    std::map<std::string, std::shared_ptr<Op>> ops_;
    std::deque<std::shared_ptr<Op>> admissions_;
    BatchStats st_;
    uint64_t next_group_ = 1;
    bool stopping_ = false;
    std::thread coordinator_;
};

}  // namespace cambium::batch

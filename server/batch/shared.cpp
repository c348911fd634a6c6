#include "batch/shared.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>

#include "core/problem.hpp"

namespace cambium::batch {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

constexpr const char* kStream = "cambium:batch:work";
constexpr const char* kGroup = "cambium-batch";
constexpr const char* kOps = "cambium:ops";
constexpr int kCancelled = 1, kInvalidArgument = 3, kInternal = 13;

std::string op_key(const std::string& id) { return "cambium:op:" + id; }
std::string trees_key(const std::string& id) { return "cambium:op:" + id + ":trees"; }
std::string assemble_key(const std::string& id) { return "cambium:op:" + id + ":assemble"; }

// HGETALL's flat field/value array as a map.
std::map<std::string, std::string> as_map(const cache::RedisReply& r) {
    std::map<std::string, std::string> m;
    for (size_t i = 0; i + 1 < r.elements.size(); i += 2) m[r.elements[i].str] = r.elements[i + 1].str;
    return m;
}

uint64_t group_of(const std::string& id) { return std::hash<std::string>{}(id) | (uint64_t(1) << 63); }

std::string num(double v) {
    char b[40];
    std::snprintf(b, sizeof b, "%.3f", v);
    return b;
}

}  // namespace

SharedBatches::SharedBatches(SharedOptions opt, cache::Store& store, std::shared_ptr<cache::Redis> redis,
                             std::vector<const Engine*> engines, ComputeFn compute, Scheduler& scheduler)
    : opt_(std::move(opt)),
      store_(store),
      redis_(std::move(redis)),
      engines_(std::move(engines)),
      compute_(std::move(compute)),
      scheduler_(scheduler) {
    if (opt_.replica.empty()) opt_.replica = redis_->options().replica;
    consumer_ = std::thread([this] { consume(); });
}

SharedBatches::~SharedBatches() { shutdown(); }

void SharedBatches::shutdown() {
    {
        std::lock_guard<std::mutex> lk(mu_);
        stopping_ = true;
        cv_.notify_all();
    }
    if (consumer_.joinable()) consumer_.join();
}

SharedStats SharedBatches::stats() const {
    std::lock_guard<std::mutex> lk(mu_);
    return st_;
}

cache::RedisReply SharedBatches::must(const std::vector<std::string>& argv) {
    std::optional<cache::RedisReply> r = redis_->command(argv);
    if (!r) throw Unavailable("Redis " + redis_->where() + " is unavailable");
    if (r->type == cache::RedisReply::error) throw std::runtime_error("Redis " + argv[0] + ": " + r->str);
    return *r;
}

std::shared_ptr<const ForestPlan> SharedBatches::plan_of(const std::string& id, std::string* state) {
    const cache::RedisReply r = must({"HMGET", op_key(id), "state", "request"});
    if (r.elements.size() != 2 || r.elements[0].type != cache::RedisReply::string) return nullptr;  // gone
    if (state) *state = r.elements[0].str;
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (auto it = plans_.find(id); it != plans_.end()) return it->second;
    }
    auto plan = std::make_shared<const ForestPlan>(plan_forest(json::parse(r.elements[1].str), *engines_[0], opt_.limits));
    std::lock_guard<std::mutex> lk(mu_);
    if (plans_.size() >= 64) plans_.erase(plans_.begin());
    plans_[id] = plan;
    return plan;
}

// ---- the API -------------------------------------------------------------------------------

json SharedBatches::submit(const json& doc, std::shared_ptr<const ForestPlan> plan) {
    if (!redis_->up()) throw Unavailable("Redis " + redis_->where() + " is unavailable");
    const std::string id = new_operation_id();
    const std::string token = new_cancel_token();
    const double now = unix_now();
    must({"HSET", op_key(id), "request", doc.dump(), "name", plan->name, "cancel_sha256", token_sha256(token), "state", "RUNNING", "create_time", num(now),
          "update_time", num(now), "total_instances", std::to_string(plan->instances.size()), "unique_trees",
          std::to_string(plan->trees.size()), "done_instances", "0", "cache_hits", "0", "computed", "0"});
    must({"ZADD", kOps, num(now), id});
    {
        std::lock_guard<std::mutex> lk(mu_);
        plans_[id] = plan;
        ++st_.submitted;
        st_.instances += plan->instances.size();
    }
    // Cache hits count at once; the other trees become work items, largest first.
    std::vector<size_t> todo;
    for (size_t t = 0; t < plan->trees.size(); ++t) {
        std::string key;
        if (std::optional<cache::Entry> hit = find_cached(store_, engines_, plan->trees[t].key, &key))
            record(id, t, key, hit->bytes ? hit->bytes->size() : 0, true, opt_.replica, plan->trees[t].instances);
        else
            todo.push_back(t);
    }
    std::sort(todo.begin(), todo.end(), [&](size_t a, size_t b) { return plan->trees[a].cost > plan->trees[b].cost; });
    for (size_t t : todo) must({"XADD", kStream, "*", "op", id, "tree", std::to_string(t)});
    cv_.notify_all();
    if (todo.empty()) maybe_finish(id);
    std::optional<json> op = get(id);
    if (!op) throw Unavailable("the operation vanished from Redis");
    (*op)["cancel_token"] = token;
    return *op;
}

std::optional<json> SharedBatches::get(const std::string& id) {
    const std::map<std::string, std::string> h = as_map(must({"HGETALL", op_key(id)}));
    if (h.empty()) {
        redis_->command({"ZREM", kOps, id});
        return std::nullopt;
    }
    auto val = [&](const char* f) {
        auto it = h.find(f);
        return it == h.end() ? std::string() : it->second;
    };
    auto u64 = [&](const char* f) { return uint64_t(std::strtoull(val(f).c_str(), nullptr, 10)); };
    const std::string state = val("state");
    const bool done = state != "RUNNING";
    const std::map<std::string, std::string> trees = as_map(must({"HGETALL", trees_key(id)}));
    uint64_t bytes = 0;
    json devices = json::object();
    for (const auto& [t, v] : trees) {
        const json j = json::parse(v, nullptr, false);
        if (j.is_discarded()) continue;
        bytes += j.value("bytes", uint64_t(0));
        if (!j.value("hit", false)) devices[j.value("by", "?")] = devices.value(j.value("by", "?"), 0) + 1;
    }
    const double create = std::atof(val("create_time").c_str()), update = std::atof(val("update_time").c_str());
    const uint64_t unique = u64("unique_trees");
    json eta = nullptr;
    if (done) {
        eta = 0;
    } else if (u64("computed") > 0) {
        const double per_tree = (unix_now() - create) / double(trees.size());
        eta = std::round(per_tree * double(unique - std::min<uint64_t>(unique, trees.size())) * 10) / 10;
    }
    json meta = {{"@type", "cambium.v1.BatchMetadata"},
                 {"state", state},
                 {"progress", {{"done", u64("done_instances")}, {"total", u64("total_instances")}}},
                 {"unique_trees", unique},
                 {"cache_hits", u64("cache_hits")},
                 {"computed", u64("computed")},
                 {"bytes", bytes},
                 {"eta_s", eta},
                 {"devices", devices},
                 {"shared", true},
                 {"create_time", rfc3339(create)},
                 {"update_time", rfc3339(update)}};
    if (!val("name").empty()) meta["batch_name"] = val("name");
    if (done) meta["expire_time"] = rfc3339(std::atof(val("end_time").c_str()) + opt_.ttl_s);
    json op = {{"name", "operations/" + id}, {"done", done}, {"metadata", meta}};
    if (done && state == "SUCCEEDED") op["response"] = json::parse(val("response"), nullptr, false);
    else if (done) op["error"] = json::parse(val("error"), nullptr, false);
    return op;
}

std::optional<json> SharedBatches::cancel(const std::string& id, const std::string& token, bool admin) {
    std::optional<json> op = get(id);
    if (!op) return op;
    if (!admin) {
        const cache::RedisReply h = must({"HGET", op_key(id), "cancel_sha256"});
        if (h.type != cache::RedisReply::string || !token_matches(h.str, token))
            throw Problem(403, "forbidden", "Forbidden", "the token is not this operation's cancel token");
    }
    if ((*op)["done"].get<bool>()) return op;
    finish(id, "CANCELLED", json(),
           {{"code", kCancelled}, {"message", "the operation was cancelled"}, {"details", json::array()}});
    scheduler_.cancel_group(group_of(id));
    return get(id);
}

std::vector<ListedOperation> SharedBatches::list_page(const ListCursor* cursor, size_t n) {
    // Scores are create times; ties with the cursor's time are filtered by id (fetched
    // with 64 to spare).
    char b[48];
    std::snprintf(b, sizeof b, "%.6f", cursor ? cursor->create_time + 1e-3 : 0.0);
    const std::string max = cursor ? std::string(b) : std::string("+inf");
    const cache::RedisReply r =
        must({"ZREVRANGEBYSCORE", kOps, max, "-inf", "WITHSCORES", "LIMIT", "0", std::to_string(n + 64)});
    std::vector<ListedOperation> out;
    for (size_t i = 0; i + 1 < r.elements.size() && out.size() < n; i += 2) {
        const std::string& id = r.elements[i].str;
        const double t = std::atof(r.elements[i + 1].str.c_str());
        if (cursor && !after(*cursor, t, id)) continue;
        if (std::optional<json> op = get(id)) out.push_back({t, id, std::move(*op)});
    }
    return out;
}

json SharedBatches::list() {
    const cache::RedisReply r = must({"ZREVRANGE", kOps, "0", "99"});
    json arr = json::array();
    for (const auto& e : r.elements)
        if (std::optional<json> op = get(e.str)) arr.push_back(*op);
    return {{"operations", arr}};
}

// ---- progress and the end ------------------------------------------------------------------

bool SharedBatches::record(const std::string& id, size_t tree, const std::string& key, uint64_t bytes, bool hit,
                           const std::string& by, size_t instances) {
    const json v = {{"key", key}, {"bytes", bytes}, {"hit", hit}, {"by", by}};
    const cache::RedisReply r = must({"HSETNX", trees_key(id), std::to_string(tree), v.dump()});
    if (r.integer_value != 1) return false;  // made before (progress counted once)
    must({"HINCRBY", op_key(id), "done_instances", std::to_string(instances)});
    must({"HINCRBY", op_key(id), hit ? "cache_hits" : "computed", "1"});
    must({"HSET", op_key(id), "update_time", num(unix_now())});
    std::lock_guard<std::mutex> lk(mu_);
    ++(hit ? st_.trees_cached : st_.trees_computed);
    return true;
}

void SharedBatches::finish(const std::string& id, const char* state, const json& response, const json& error) {
    // Only a running operation ends (a script: compare and set, atomically).
    static const char* kScript =
        "if redis.call('HGET', KEYS[1], 'state') ~= 'RUNNING' then return 0 end "
        "redis.call('HSET', KEYS[1], 'state', ARGV[1], 'response', ARGV[2], 'error', ARGV[3], 'end_time', ARGV[4], "
        "'update_time', ARGV[4]) "
        "redis.call('EXPIRE', KEYS[1], ARGV[5]) redis.call('EXPIRE', KEYS[2], ARGV[5]) return 1";
    const std::string ttl = std::to_string(std::max<long>(1, std::lround(opt_.ttl_s)));
    const cache::RedisReply r = must({"EVAL", kScript, "2", op_key(id), trees_key(id), state, response.dump(),
                                      error.dump(), num(unix_now()), ttl});
    if (r.integer_value != 1) return;
    std::lock_guard<std::mutex> lk(mu_);
    if (std::string(state) == "SUCCEEDED") ++st_.succeeded;
    else if (std::string(state) == "CANCELLED") ++st_.cancelled;
    else ++st_.failed;
    plans_.erase(id);
}

// When every tree is recorded: the replica that takes the assemble lease makes the scene
// and manifest. Trees evicted from every tier since are made again.
void SharedBatches::maybe_finish(const std::string& id) {
    std::string state;
    std::shared_ptr<const ForestPlan> plan = plan_of(id, &state);
    if (!plan || state != "RUNNING") return;
    const cache::RedisReply n = must({"HLEN", trees_key(id)});
    if (size_t(n.integer_value) < plan->trees.size()) return;
    const cache::RedisReply lease = must({"SET", assemble_key(id), opt_.replica, "NX", "PX", "300000"});
    if (lease.type != cache::RedisReply::status) return;  // another replica assembles
    const std::map<std::string, std::string> trees = as_map(must({"HGETALL", trees_key(id)}));
    std::vector<std::string> keys(plan->trees.size());
    for (const auto& [t, v] : trees) {
        const size_t i = size_t(std::strtoull(t.c_str(), nullptr, 10));
        if (i < keys.size()) keys[i] = json::parse(v, nullptr, false).value("key", "");
    }
    std::vector<size_t> missing;
    try {
        std::optional<json> response =
            make_forest_outputs(*plan, keys, store_, &missing, cached_impostors(store_, engines_, *plan));
        if (response) {
            finish(id, "SUCCEEDED", *response, json());
        } else {
            for (size_t t : missing) {
                must({"HDEL", trees_key(id), std::to_string(t)});
                must({"XADD", kStream, "*", "op", id, "tree", std::to_string(t)});
            }
        }
    } catch (const Unavailable&) {
        redis_->command({"DEL", assemble_key(id)});
        throw;
    } catch (const std::exception& e) {
        finish(id, "FAILED", json(),
               {{"code", kInternal}, {"message", std::string("the scene could not be made: ") + e.what()}, {"details", json::array()}});
    }
    redis_->command({"DEL", assemble_key(id)});
}

// ---- the consumer --------------------------------------------------------------------------

std::vector<SharedBatches::Item> SharedBatches::parse_entries(const cache::RedisReply& list) {
    std::vector<Item> out;
    for (const auto& e : list.elements) {
        if (e.type != cache::RedisReply::array || e.elements.size() < 2) continue;  // deleted entry
        Item it;
        it.entry = e.elements[0].str;
        const auto& f = e.elements[1].elements;
        for (size_t i = 0; i + 1 < f.size(); i += 2) {
            if (f[i].str == "op") it.op = f[i + 1].str;
            else if (f[i].str == "tree") it.tree = size_t(std::strtoull(f[i + 1].str.c_str(), nullptr, 10));
        }
        if (!it.op.empty()) out.push_back(it);
    }
    return out;
}

void SharedBatches::consume() {
    const long block_ms = std::clamp(long(redis_->options().command_timeout_s * 1000 / 2), 50L, 500L);
    const std::string claim_ms = std::to_string(long(std::lround(opt_.claim_idle_s * 1000)));
    bool group = false, own = false, claim_due = false;
    auto last_beat = Clock::now();
    while (true) {
        {
            std::lock_guard<std::mutex> lk(mu_);
            if (stopping_) return;
        }
        try {
            if (!group) {
                auto r = redis_->command({"XGROUP", "CREATE", kStream, kGroup, "0", "MKSTREAM"});
                if (!r) throw Unavailable("redis");
                group = true;  // created, or BUSYGROUP: it exists
            }
            if (Clock::now() - last_beat > std::chrono::duration<double>(opt_.claim_idle_s / 3)) {
                heartbeat();
                last_beat = Clock::now();
                claim_due = true;
            }
            bool full;
            {
                std::unique_lock<std::mutex> lk(mu_);
                // One item per device at a time: the rest stays in the stream for other replicas.
                full = in_flight_.size() >= scheduler_.devices();
                if (full) cv_.wait_for(lk, std::chrono::milliseconds(100));
            }
            if (full) continue;
            if (!own) {  // items delivered to this name before a restart
                const cache::RedisReply r =
                    must({"XREADGROUP", "GROUP", kGroup, opt_.replica, "COUNT", "100", "STREAMS", kStream, "0"});
                if (r.type == cache::RedisReply::array && !r.elements.empty() && r.elements[0].elements.size() >= 2)
                    for (const Item& it : parse_entries(r.elements[0].elements[1])) take(it, true);
                own = true;
                continue;
            }
            if (claim_due) {  // items whose holder stopped beating: take one over
                claim_due = false;
                const cache::RedisReply c =
                    must({"XAUTOCLAIM", kStream, kGroup, opt_.replica, claim_ms, "0-0", "COUNT", "1"});
                if (c.elements.size() >= 2)
                    for (const Item& it : parse_entries(c.elements[1])) take(it, true);
                continue;
            }
            const cache::RedisReply r = must({"XREADGROUP", "GROUP", kGroup, opt_.replica, "COUNT", "1", "BLOCK",
                                              std::to_string(block_ms), "STREAMS", kStream, ">"});
            if (r.type == cache::RedisReply::array && !r.elements.empty() && r.elements[0].elements.size() >= 2)
                for (const Item& it : parse_entries(r.elements[0].elements[1])) take(it, false);
        } catch (const std::exception& e) {
            std::unique_lock<std::mutex> lk(mu_);
            cv_.wait_for(lk, std::chrono::milliseconds(500));  // Redis down: try again later
        }
    }
}

// Renews the idle time of the items being made here (XCLAIM to ourselves, JUSTID).
void SharedBatches::heartbeat() {
    std::vector<std::string> ids;
    {
        std::lock_guard<std::mutex> lk(mu_);
        ids.assign(in_flight_.begin(), in_flight_.end());
    }
    if (ids.empty()) return;
    std::vector<std::string> argv = {"XCLAIM", kStream, kGroup, opt_.replica, "0"};
    argv.insert(argv.end(), ids.begin(), ids.end());
    argv.push_back("JUSTID");
    redis_->command(argv);
}

void SharedBatches::take(const Item& item, bool reclaimed) {
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (in_flight_.count(item.entry)) return;  // already being made here
    }
    std::string state;
    std::shared_ptr<const ForestPlan> plan;
    try {
        plan = plan_of(item.op, &state);
    } catch (const Unavailable&) {
        throw;
    } catch (const std::exception&) {
        plan = nullptr;  // the request no longer plans (limits changed): drop the item
    }
    const bool done_already =
        plan && item.tree < plan->trees.size() &&
        must({"HEXISTS", trees_key(item.op), std::to_string(item.tree)}).integer_value == 1;
    if (!plan || state != "RUNNING" || item.tree >= plan->trees.size() || done_already) {
        must({"XACK", kStream, kGroup, item.entry});
        return;
    }
    {
        std::lock_guard<std::mutex> lk(mu_);
        in_flight_.insert(item.entry);
        ++st_.items_taken;
        if (reclaimed) ++st_.items_reclaimed;
    }
    Scheduler::Task task;
    task.group = group_of(item.op);
    task.cost = std::max(1.0, plan->trees[item.tree].cost);
    task.run = [this, item, plan](size_t device) { run_item(item, plan, device); };
    task.cancel = [this, item] {
        std::lock_guard<std::mutex> lk(mu_);
        in_flight_.erase(item.entry);  // unacknowledged: another replica (or we, later) takes it
        cv_.notify_all();
    };
    scheduler_.submit(std::move(task));
}

void SharedBatches::run_item(const Item& item, std::shared_ptr<const ForestPlan> plan, size_t device) {
    const ForestTree& tree = plan->trees[item.tree];
    const std::string by = opt_.replica + "/" + engines_[device]->runtime().label();
    try {
        std::string state;
        if (plan_of(item.op, &state) && state == "RUNNING") {
            std::string key;
            std::optional<cache::Entry> found = find_cached(store_, engines_, tree.key, &key);
            bool hit = bool(found);
            if (!found) {
                const RequestKey dk = engines_[device]->rekey(tree.key);
                found = store_.get_or_compute(dk.key, [&] { return compute_(device, *tree.spec, dk, CancelCheck()); }, &hit);
                key = dk.key;
            }
            hit = ensure_impostor(store_, engines_, device, *tree.spec, CancelCheck()) && hit;
            record(item.op, item.tree, key, found->bytes ? found->bytes->size() : 0, hit, by, tree.instances);
        }
        must({"XACK", kStream, kGroup, item.entry});
        {
            std::lock_guard<std::mutex> lk(mu_);
            in_flight_.erase(item.entry);
            ++st_.items_done;
        }
        cv_.notify_all();
        maybe_finish(item.op);
    } catch (const Problem& p) {
        try {
            finish(item.op, "FAILED", json(),
                   {{"code", kInvalidArgument},
                    {"message", "tree at " + tree.pointer + ": " + p.detail},
                    {"details", json::array({{{"@type", "cambium.v1.TreeError"},
                                              {"tree", item.tree},
                                              {"pointer", tree.pointer + p.pointer},
                                              {"status", p.status},
                                              {"type", p.type},
                                              {"detail", p.detail}}})}});
            must({"XACK", kStream, kGroup, item.entry});
        } catch (const std::exception&) {
        }
        std::lock_guard<std::mutex> lk(mu_);
        in_flight_.erase(item.entry);
    } catch (const Unavailable& e) {
        // Redis down: the item stays pending and is taken again (by us after a restart, or
        // by another replica once it is idle).
        std::fprintf(stderr, "cambiumd: shared batch %s tree %zu: %s\n", item.op.c_str(), item.tree, e.what());
        std::lock_guard<std::mutex> lk(mu_);
        in_flight_.erase(item.entry);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "cambiumd: shared batch %s tree %zu failed: %s\n", item.op.c_str(), item.tree, e.what());
        try {
            finish(item.op, "FAILED", json(),
                   {{"code", kInternal},
                    {"message", "tree at " + tree.pointer + " could not be made: " + e.what()},
                    {"details", json::array()}});
            must({"XACK", kStream, kGroup, item.entry});
        } catch (const std::exception&) {
        }
        std::lock_guard<std::mutex> lk(mu_);
        in_flight_.erase(item.entry);
    }
    cv_.notify_all();
}

}  // namespace cambium::batch

#include "batch/batches.hpp"
#include "batch/tiles.hpp"

#include <algorithm>
#include <fcntl.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "asset/asset.hpp"
#include "core/problem.hpp"
#include "core/text.hpp"
#include "encode/scene.hpp"
#include "core/sha256.hpp"

namespace cambium::batch {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

constexpr const char* kAssetPrefix = "/v1/assets/";
// The view the levels' switch distances are stated for (lod_switches; docs/batches.md).
constexpr double kSwitchFovDeg = 60;
constexpr int kSwitchViewportPx = 1080;
constexpr double kSwitchErrorPx = 1;
// tan of half the stated field of view, and the distance per metre of deviation at which
// that deviation is kSwitchErrorPx pixels: switch_distance = deviation x switch_factor().
double half_fov_tan() { return std::tan(kSwitchFovDeg * M_PI / 360); }
double switch_factor() { return double(kSwitchViewportPx) / (2 * half_fov_tan() * kSwitchErrorPx); }
constexpr int kCancelled = 1, kInvalidArgument = 3, kInternal = 13, kResourceExhausted = 8;

// Atomic file replacement: temp file in the same folder, fsync, rename.
bool write_atomic(const fs::path& path, const std::string& text) {
    const fs::path tmp = path.string() + ".tmp." + std::to_string(::getpid());
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) return false;
    size_t off = 0;
    bool ok = true;
    while (off < text.size()) {
        const ssize_t n = ::write(fd, text.data() + off, text.size() - off);
        if (n <= 0) {
            ok = false;
            break;
        }
        off += size_t(n);
    }
    ok = ok && ::fsync(fd) == 0;
    ok = (::close(fd) == 0) && ok;
    std::error_code ec;
    if (ok) fs::rename(tmp, path, ec);
    if (!ok || ec) {
        fs::remove(tmp, ec);
        return false;
    }
    return true;
}

}  // namespace

double unix_now() {
    return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::string rfc3339(double unix_s) {
    const time_t t = time_t(std::floor(unix_s));
    std::tm tm{};
    gmtime_r(&t, &tm);
    char b[64];
    std::snprintf(b, sizeof b, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                  tm.tm_hour, tm.tm_min, tm.tm_sec, int((unix_s - std::floor(unix_s)) * 1000));
    return b;
}

std::string new_operation_id() {
    std::random_device rd;
    char b[40];
    std::snprintf(b, sizeof b, "%08x%08x%08x%08x", rd(), rd(), rd(), rd());  // 128 random bits
    return b;
}

std::string new_cancel_token() {
    std::random_device rd;
    std::string t;
    char b[9];
    for (int i = 0; i < 8; ++i) {  // 8 x 32 random bits
        std::snprintf(b, sizeof b, "%08x", unsigned(rd()));
        t += b;
    }
    return t;
}

std::string token_sha256(const std::string& token) { return sha256_hex(token.data(), token.size()); }

bool token_matches(const std::string& sha256_hex_, const std::string& token) {
    return constant_time_equal(token_sha256(token), sha256_hex_);  // fixed length whatever the token
}

std::optional<cache::Entry> find_cached(cache::Store& store, const std::vector<const Engine*>& engines,
                                        const RequestKey& k, std::string* key) {
    for (const Engine* e : engines) {
        const RequestKey dk = e->rekey(k);
        if (std::optional<cache::Entry> hit = store.get(dk.key)) {
            if (!asset::levels_cached(store, hit->meta)) {  // a level was evicted: the chain is made again
                store.erase(dk.key);
                continue;
            }
            if (key) *key = dk.key;
            return hit;
        }
    }
    return std::nullopt;
}

// The key of a tree's impostor (spec "impostor") in the store under any device's key whose
// parts are all still there; "" when the tree has none or it is not (all) cached.
std::string cached_impostor(cache::Store& store, const std::vector<const Engine*>& engines, const spec::TreeSpec& s) {
    if (!s.impostor.enabled) return "";
    for (const Engine* e : engines) {
        const RequestKey k = e->impostor_key(s, s.impostor);
        if (std::optional<cache::Entry> hit = store.get(k.key); hit && asset::impostor_cached(store, hit->meta))
            return k.key;
    }
    return "";
}

bool ensure_impostor(cache::Store& store, const std::vector<const Engine*>& engines, size_t device,
                     const spec::TreeSpec& s, const CancelCheck& cancelled) {
    if (!s.impostor.enabled || !cached_impostor(store, engines, s).empty()) return true;
    const RequestKey ik = engines[device]->impostor_key(s, s.impostor);
    bool hit = false;
    store.get_or_compute(
        ik.key, [&] { return asset::make_impostor(*engines[device], s, s.impostor, ik.key, store, cancelled); }, &hit);
    return hit;
}

std::vector<std::string> cached_impostors(cache::Store& store, const std::vector<const Engine*>& engines,
                                          const ForestPlan& plan) {
    std::vector<std::string> out(plan.trees.size());
    for (size_t t = 0; t < plan.trees.size(); ++t) out[t] = cached_impostor(store, engines, *plan.trees[t].spec);
    return out;
}

// ---------------------------------------------------------------------------------------

struct BatchManager::Op {
    std::string id;
    uint64_t group = 0;
    json request;
    std::shared_ptr<const ForestPlan> plan;  // null once finished (release())
    enum TreeState : uint8_t { pending, queued, done };
    std::vector<TreeState> state;
    std::vector<bool> ever_done;            // made at least once (progress counts these)
    std::vector<std::string> key;           // the tree's asset key once made
    std::vector<uint64_t> bytes;
    std::vector<int> device;                // the device that made it (-1: cache hit / unknown)
    size_t done_instances = 0, cache_hits = 0, computed = 0;
    size_t total_instances = 0, unique_trees = 0;  // kept when the plan is released
    std::string name;
    std::string cancel_sha256;  // of its cancel token; empty: operators only (older records)
    double remaining_cost = 0;
    int assembly_attempts = 0;
    bool finished = false, cancelled = false;
    json response, error;
    double create_time = 0, update_time = 0, end_time = 0;
    uint64_t version = 0, written = 0;      // persist(): a newer snapshot wins
    uint64_t file_bytes = 0;                // its file's size (under mu_)
    std::mutex write_mu;
};

BatchManager::BatchManager(BatchOptions opt, cache::Store& store, std::vector<const Engine*> engines, ComputeFn compute)
    : opt_(std::move(opt)),
      store_(store),
      engines_(std::move(engines)),
      compute_(std::move(compute)),
      scheduler_(
          [&] {
              std::vector<std::string> labels;
              for (const Engine* e : engines_) labels.push_back(e->runtime().label());
              return labels;
          }(),
          [&] {
              std::vector<unsigned> units;
              for (const Engine* e : engines_) units.push_back(e->runtime().compute_units());
              return units;
          }()) {
    if (engines_.empty()) throw std::invalid_argument("BatchManager needs at least one engine");
    std::error_code ec;
    fs::create_directories(opt_.dir, ec);
    if (ec) throw std::runtime_error("cannot create the operations folder " + opt_.dir + ": " + ec.message());
    planner_ = std::make_unique<Planner>(opt_.planner, *engines_[0], opt_.limits);
    coordinator_ = std::thread([this] { coordinator(); });
}

BatchManager::~BatchManager() { shutdown(); }

bool BatchManager::valid_id(const std::string& id) {
    if (id.size() != 32) return false;
    for (char c : id)
        if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
    return true;
}

void BatchManager::shutdown() {
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (stopping_ && !coordinator_.joinable()) return;
        stopping_ = true;
        cv_.notify_all();
    }
    if (coordinator_.joinable()) coordinator_.join();
    scheduler_.shutdown();  // queued trees are cancelled: their operations stay unfinished on disk
    std::vector<std::shared_ptr<Op>> all;
    {
        std::lock_guard<std::mutex> lk(mu_);
        for (auto& [id, op] : ops_) all.push_back(op);
    }
    for (auto& op : all) persist(op);
}

PlanResult BatchManager::plan(std::shared_ptr<const json> doc) { return planner_->plan(std::move(doc)); }

json BatchManager::submit(const json& doc) { return submit(doc, plan(std::make_shared<const json>(doc))); }

json BatchManager::submit(const json& doc, const PlanResult& planned) {
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (stopping_) throw Problem(503, "shutting-down", "Shutting down", "the server is shutting down");
        if (st_.active >= opt_.max_active)
            throw Problem(503, "overloaded", "Service overloaded",
                          std::to_string(st_.active) + " batch operations are unfinished (limit " +
                              std::to_string(opt_.max_active) + "); retry later");
    }
    auto op = std::make_shared<Op>();
    op->plan = planned.plan;
    op->request = doc;
    op->id = new_operation_id();
    const std::string token = new_cancel_token();
    op->cancel_sha256 = token_sha256(token);
    op->create_time = op->update_time = unix_now();
    op->total_instances = op->plan->instances.size();
    op->unique_trees = op->plan->trees.size();
    op->name = op->plan->name;
    const size_t n = op->unique_trees;
    op->state.assign(n, Op::pending);
    op->ever_done.assign(n, false);
    op->key.assign(n, std::string());
    op->bytes.assign(n, 0);
    op->device.assign(n, -1);
    json out;
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (st_.active >= opt_.max_active)
            throw Problem(503, "overloaded", "Service overloaded",
                          std::to_string(st_.active) + " batch operations are unfinished (limit " +
                              std::to_string(opt_.max_active) + "); retry later");
        op->group = next_group_++;
        ops_[op->id] = op;
        ++st_.submitted;
        ++st_.active;
        st_.instances += op->total_instances;
        ++op->version;
        out = to_json_locked(*op);
    }
    out["cancel_token"] = token;
    if (!persist(op)) {  // the 202 promises a persisted operation: take it back
        {
            std::lock_guard<std::mutex> lk(mu_);
            ops_.erase(op->id);
            --st_.submitted;
            --st_.active;
            st_.instances -= op->total_instances;
            op->finished = true;
        }
        throw Problem(507, "insufficient-storage", "Insufficient storage",
                      "the operation could not be written to the operations folder (" + opt_.dir +
                          "): the disk is full or not writable; retry when there is space");
    }
    {
        std::lock_guard<std::mutex> lk(mu_);
        admissions_.push_back(op);
        cv_.notify_all();
    }
    return out;
}

std::optional<json> BatchManager::get(const std::string& id) const {
    std::lock_guard<std::mutex> lk(mu_);
    auto it = ops_.find(id);
    if (it == ops_.end()) return std::nullopt;
    return to_json_locked(*it->second);
}

std::optional<json> BatchManager::cancel(const std::string& id, const std::string& token, bool admin) {
    std::shared_ptr<Op> op;
    {
        std::lock_guard<std::mutex> lk(mu_);
        auto it = ops_.find(id);
        if (it == ops_.end()) return std::nullopt;
        op = it->second;
        if (!admin && (op->cancel_sha256.empty() || !token_matches(op->cancel_sha256, token)))
            throw Problem(403, "forbidden", "Forbidden", "the token is not this operation's cancel token");
        if (op->finished) return to_json_locked(*op);
        op->cancelled = true;
    }
    scheduler_.cancel_group(op->group);
    fail(op, kCancelled, "the operation was cancelled", json::array());
    return get(id);
}

// page_token: "p1." then the cursor's create_time in microseconds and its id, as hex of
// those bytes (opaque to callers; parse_page_token takes back only what this makes).
std::string page_token(const ListCursor& c) {
    const std::string raw = std::to_string(int64_t(std::llround(c.create_time * 1e6))) + "." + c.id;
    std::string hex = "p1.";
    char b[3];
    for (unsigned char ch : raw) {
        std::snprintf(b, sizeof b, "%02x", ch);
        hex += b;
    }
    return hex;
}

bool parse_page_token(const std::string& token, ListCursor& c) {
    if (token.size() < 3 || token.compare(0, 3, "p1.") != 0 || (token.size() - 3) % 2 || token.size() > 200) return false;
    std::string raw;
    for (size_t i = 3; i < token.size(); i += 2) {
        int v = 0;
        for (size_t k = i; k < i + 2; ++k) {
            const char ch = token[k];
            v = v * 16 + (ch >= '0' && ch <= '9' ? ch - '0' : ch >= 'a' && ch <= 'f' ? ch - 'a' + 10 : -1000);
        }
        if (v < 0) return false;
        raw += char(v);
    }
    const size_t dot = raw.find('.');
    if (dot == std::string::npos || dot == 0 || dot > 20) return false;
    int64_t us = 0;
    for (size_t i = 0; i < dot; ++i) {
        if (raw[i] < '0' || raw[i] > '9') return false;
        us = us * 10 + (raw[i] - '0');
    }
    c.create_time = double(us) / 1e6;
    c.id = raw.substr(dot + 1);
    return BatchManager::valid_id(c.id);
}

bool listed_before(double t1, const std::string& id1, double t2, const std::string& id2) {
    const int64_t a = std::llround(t1 * 1e6), b = std::llround(t2 * 1e6);
    return a != b ? a > b : id1 > id2;
}

bool after(const ListCursor& c, double create_time, const std::string& id) {
    return listed_before(c.create_time, c.id, create_time, id);
}

std::vector<ListedOperation> BatchManager::list_page(const ListCursor* cursor, size_t n) const {
    std::vector<std::shared_ptr<Op>> all;
    {
        std::lock_guard<std::mutex> lk(mu_);  // pointers only
        all.reserve(ops_.size());
        for (const auto& [id, op] : ops_) all.push_back(op);
    }
    // create_time and id never change after submit (or resume): read without the lock.
    std::vector<std::shared_ptr<Op>> page;
    for (auto& op : all)
        if (!cursor || after(*cursor, op->create_time, op->id)) page.push_back(std::move(op));
    auto newer = [](const auto& a, const auto& b) { return listed_before(a->create_time, a->id, b->create_time, b->id); };
    if (page.size() > n) {
        std::partial_sort(page.begin(), page.begin() + std::ptrdiff_t(n), page.end(), newer);
        page.resize(n);
    } else {
        std::sort(page.begin(), page.end(), newer);
    }
    std::vector<ListedOperation> out;
    out.reserve(page.size());
    for (const auto& op : page) {
        json j;
        {
            std::lock_guard<std::mutex> lk(mu_);  // one operation at a time
            j = to_json_locked(*op);
        }
        out.push_back({op->create_time, op->id, std::move(j)});
    }
    return out;
}

json BatchManager::list() const {
    std::lock_guard<std::mutex> lk(mu_);
    std::vector<std::shared_ptr<Op>> v;
    for (const auto& [id, op] : ops_) v.push_back(op);
    std::sort(v.begin(), v.end(), [](const auto& a, const auto& b) { return a->create_time > b->create_time; });
    json arr = json::array();
    for (const auto& op : v) arr.push_back(to_json_locked(*op));
    return {{"operations", arr}};
}

BatchStats BatchManager::stats() const {
    std::lock_guard<std::mutex> lk(mu_);
    return st_;
}

// ---- state ------------------------------------------------------------------------------

json BatchManager::to_json_locked(const Op& op) const {
    const size_t total = op.total_instances;
    json devices = json::object();
    for (size_t t = 0; t < op.device.size(); ++t)
        if (op.device[t] >= 0) devices[engines_[size_t(op.device[t])]->runtime().label()] =
                                   devices.value(engines_[size_t(op.device[t])]->runtime().label(), 0) + 1;
    uint64_t bytes = 0;
    for (uint64_t b : op.bytes) bytes += b;
    json eta = nullptr;
    if (op.finished) {
        eta = 0;
    } else {
        double thr = 0;
        bool measured = false;
        for (const auto& d : scheduler_.stats()) {
            thr += d.throughput;
            measured = measured || d.measured;
        }
        if (measured && thr > 0) eta = std::round(op.remaining_cost / thr * 10) / 10;
    }
    const char* state = !op.finished ? "RUNNING" : op.cancelled ? "CANCELLED" : op.error.is_null() ? "SUCCEEDED" : "FAILED";
    json meta = {{"@type", "cambium.v1.BatchMetadata"},
                 {"state", state},
                 {"progress", {{"done", op.done_instances}, {"total", total}}},
                 {"unique_trees", op.unique_trees},
                 {"cache_hits", op.cache_hits},
                 {"computed", op.computed},
                 {"bytes", bytes},
                 {"eta_s", eta},
                 {"devices", devices},
                 {"create_time", rfc3339(op.create_time)},
                 {"update_time", rfc3339(op.update_time)}};
    if (!op.name.empty()) meta["batch_name"] = op.name;
    if (op.finished) meta["expire_time"] = rfc3339(op.end_time + opt_.ttl_s);
    json j = {{"name", "operations/" + op.id}, {"done", op.finished}, {"metadata", meta}};
    if (op.finished) {
        if (op.error.is_null()) j["response"] = op.response;
        else j["error"] = op.error;
    }
    return j;
}

json BatchManager::record_locked(const Op& op) const {
    json trees = json::array();
    for (size_t t = 0; t < op.key.size(); ++t)
        trees.push_back(op.ever_done[t] ? json{{"key", op.key[t]}, {"bytes", op.bytes[t]}, {"device", op.device[t]}}
                                         : json(nullptr));
    json r = {{"version", 1},
              {"id", op.id},
              {"request", op.finished ? json() : op.request},  // only an unfinished one is planned again
              {"trees", trees},
              {"done_instances", op.done_instances},
              {"total_instances", op.total_instances},
              {"unique_trees", op.unique_trees},
              {"name", op.name},
              {"cancel_sha256", op.cancel_sha256},
              {"cache_hits", op.cache_hits},
              {"computed", op.computed},
              {"create_time", op.create_time},
              {"update_time", op.update_time},
              {"finished", op.finished},
              {"cancelled", op.cancelled}};
    if (op.finished) {
        r["end_time"] = op.end_time;
        r["response"] = op.response;
        r["error"] = op.error;
    }
    return r;
}

bool BatchManager::persist(const std::shared_ptr<Op>& op) {
    std::string text;
    uint64_t version;
    {
        std::lock_guard<std::mutex> lk(mu_);
        text = record_locked(*op).dump();
        version = op->version;
    }
    std::lock_guard<std::mutex> wl(op->write_mu);
    if (version < op->written) return true;  // a newer snapshot is on disk already
    const bool ok = write_atomic(fs::path(opt_.dir) / (op->id + ".json"), text);
    if (!ok) std::fprintf(stderr, "cambiumd: cannot write operation %s to %s\n", op->id.c_str(), opt_.dir.c_str());
    op->written = version;
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (ok) {
            st_.disk_bytes += text.size();
            st_.disk_bytes -= std::min(st_.disk_bytes, op->file_bytes);
            op->file_bytes = text.size();
        }
    }
    report_disk_bytes();
    return ok;
}

// Reads the total and tells it under one mutex, so that reports from concurrent writers
// cannot arrive out of order: the last report carries the last total.
void BatchManager::report_disk_bytes() {
    if (!opt_.on_disk_bytes) return;
    std::lock_guard<std::mutex> rl(report_mu_);
    uint64_t total;
    {
        std::lock_guard<std::mutex> lk(mu_);
        total = st_.disk_bytes;
    }
    opt_.on_disk_bytes(total);
}

void BatchManager::remove_files(const std::vector<std::string>& ids) {
    std::error_code ec;
    for (const std::string& id : ids) fs::remove(fs::path(opt_.dir) / (id + ".json"), ec);
    if (!ids.empty()) report_disk_bytes();
}

// The oldest finished operations go first once there are more than max_finished of them
// or their files hold more than max_finished_bytes.
void BatchManager::trim() {
    std::vector<std::string> gone;
    {
        std::lock_guard<std::mutex> lk(mu_);
        std::vector<std::shared_ptr<Op>> done;
        uint64_t bytes = 0;
        for (const auto& [id, op] : ops_)
            if (op->finished) {
                done.push_back(op);
                bytes += op->file_bytes;
            }
        if (done.size() <= opt_.max_finished && bytes <= opt_.max_finished_bytes) return;
        std::sort(done.begin(), done.end(), [](const auto& a, const auto& b) {
            return a->end_time != b->end_time ? a->end_time < b->end_time : a->id < b->id;
        });
        size_t count = done.size();
        for (const auto& op : done) {
            if (count <= opt_.max_finished && bytes <= opt_.max_finished_bytes) break;
            --count;
            bytes -= op->file_bytes;
            st_.disk_bytes -= std::min(st_.disk_bytes, op->file_bytes);
            ops_.erase(op->id);
            ++st_.evicted;
            gone.push_back(op->id);
        }
    }
    remove_files(gone);
}

// ---- work ---------------------------------------------------------------------------------

void BatchManager::coordinator() {
    std::unique_lock<std::mutex> lk(mu_);
    auto last_sweep = Clock::now();
    while (!stopping_) {
        cv_.wait_for(lk, std::chrono::seconds(30), [&] { return stopping_ || !admissions_.empty(); });
        if (stopping_) break;
        if (!admissions_.empty()) {
            auto op = admissions_.front();
            admissions_.pop_front();
            lk.unlock();
            admit(op);
            lk.lock();
        }
        if (Clock::now() - last_sweep > std::chrono::seconds(60)) {
            lk.unlock();
            sweep();
            lk.lock();
            last_sweep = Clock::now();
        }
    }
}

// Cache hits first (they count at once), then the rest to the devices, largest first so
// that the devices finish together.
void BatchManager::admit(const std::shared_ptr<Op>& op) {
    std::shared_ptr<const ForestPlan> plan;
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (op->finished) return;
        plan = op->plan;
    }
    std::vector<size_t> todo;
    for (size_t t = 0; t < plan->trees.size(); ++t) {
        {
            std::lock_guard<std::mutex> lk(mu_);
            if (op->finished) return;
            if (op->state[t] == Op::done) continue;
        }
        std::string key;
        if (std::optional<cache::Entry> e = find_cached(store_, engines_, plan->trees[t].key, &key);
            e && (!plan->trees[t].spec->impostor.enabled || !cached_impostor(store_, engines_, *plan->trees[t].spec).empty())) {
            tree_done(op, t, key, e->bytes ? e->bytes->size() : 0, true, size_t(-1));
            continue;
        }
        todo.push_back(t);
    }
    std::sort(todo.begin(), todo.end(),
              [&](size_t a, size_t b) { return plan->trees[a].cost > plan->trees[b].cost; });
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (op->finished) return;
        op->remaining_cost = 0;
        for (size_t t : todo) {
            op->state[t] = Op::queued;
            op->remaining_cost += plan->trees[t].cost;
        }
    }
    if (todo.empty()) {
        assemble(op);
        return;
    }
    for (size_t t : todo) {
        Scheduler::Task task;
        task.group = op->group;
        task.cost = std::max(1.0, plan->trees[t].cost);
        task.run = [this, op, t](size_t device) { run_tree(op, t, device); };
        scheduler_.submit(std::move(task));
    }
}

void BatchManager::run_tree(const std::shared_ptr<Op>& op, size_t t, size_t device) {
    std::shared_ptr<const ForestPlan> plan;  // held: a cancel may release the operation's
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (op->finished) return;
        plan = op->plan;
    }
    const ForestTree& tree = plan->trees[t];
    try {
        std::string key;
        if (std::optional<cache::Entry> e = find_cached(store_, engines_, tree.key, &key);  // made meanwhile
            e && (!tree.spec->impostor.enabled || !cached_impostor(store_, engines_, *tree.spec).empty())) {
            tree_done(op, t, key, e->bytes ? e->bytes->size() : 0, true, size_t(-1));
            return;
        }
        const RequestKey dk = engines_[device]->rekey(tree.key);
        bool hit = false;
        // DELETE (or a failed tree) ends the operation: its running tree stops at the
        // next cancellation point instead of finishing for nobody.
        const CancelCheck ended = [this, op] {
            std::lock_guard<std::mutex> lk(mu_);
            return op->finished;
        };
        cache::Entry e = store_.get_or_compute(
            dk.key, [&] { return compute_(device, *tree.spec, dk, ended); }, &hit);
        hit = ensure_impostor(store_, engines_, device, *tree.spec, ended) && hit;
        tree_done(op, t, dk.key, e.bytes ? e.bytes->size() : 0, hit, hit ? size_t(-1) : device);
    } catch (const Cancelled&) {
        std::fprintf(stderr, "cambiumd: batch %s: tree %zu stopped: the operation ended\n", op->id.c_str(), t);
    } catch (const Problem& p) {
        json details = json::array({{{"@type", "cambium.v1.TreeError"},
                                     {"tree", t},
                                     {"pointer", tree.pointer + p.pointer},
                                     {"status", p.status},
                                     {"type", p.type},
                                     {"detail", p.detail}}});
        fail(op, kInvalidArgument, "tree at " + tree.pointer + ": " + p.detail, details);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "cambiumd: batch %s: tree %zu failed: %s\n", op->id.c_str(), t, e.what());
        fail(op, kInternal, std::string("tree at ") + tree.pointer + " could not be made: " + e.what(),
             json::array({{{"@type", "cambium.v1.TreeError"}, {"tree", t}, {"pointer", tree.pointer}}}));
    }
}

void BatchManager::tree_done(const std::shared_ptr<Op>& op, size_t t, const std::string& key, uint64_t bytes, bool hit,
                             size_t device) {
    bool all = false;
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (op->finished) return;
        const bool was_queued = op->state[t] == Op::queued;
        op->state[t] = Op::done;
        op->key[t] = key;
        op->bytes[t] = bytes;
        if (was_queued) op->remaining_cost = std::max(0.0, op->remaining_cost - op->plan->trees[t].cost);
        if (!op->ever_done[t]) {
            op->ever_done[t] = true;
            op->done_instances += op->plan->trees[t].instances;
            if (hit) {
                ++op->cache_hits;
                ++st_.trees_cached;
            } else {
                ++op->computed;
                ++st_.trees_computed;
            }
        }
        if (!hit && device < engines_.size()) op->device[t] = int(device);
        op->update_time = unix_now();
        ++op->version;
        all = std::all_of(op->state.begin(), op->state.end(), [](Op::TreeState s) { return s == Op::done; });
    }
    persist(op);
    if (all) assemble(op);
}

void BatchManager::fail(const std::shared_ptr<Op>& op, int code, const std::string& message, const json& details) {
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (op->finished) return;
        op->finished = true;
        op->error = {{"code", code}, {"message", message}, {"details", details}};
        op->end_time = op->update_time = unix_now();
        op->remaining_cost = 0;
        ++op->version;
        --st_.active;
        if (code == kCancelled) ++st_.cancelled;
        else ++st_.failed;
    }
    scheduler_.cancel_group(op->group);
    persist(op);
    release(op);
    trim();
}

// The switch distances of a tree's levels of detail (its base entry's "lods"): level k
// (k >= 1) is drawn from the distance where its deviation projects to kSwitchErrorPx pixels
// on a viewport kSwitchViewportPx high with a vertical field of view kSwitchFovDeg:
//   d_k = deviation_k * H / (2 tan(fov / 2) * px),
// deviation_k the larger of the wood's measured distance from the base mesh and the
// leaves' thinning deviation (engine LodResult), d_0 = 0, and each distance at least the
// one before (monotone even where a coarser level measured closer). min_screen_coverage
// (MSFT_lod): the fraction of the viewport's height the tree's bounding sphere covers at
// the next level's distance (0 for the last level: drawn however small).
json lod_switches(const json& meta) {
    const json& lods = meta["lods"];
    const double k = switch_factor();
    double radius = 0;
    if (auto b = meta.find("bounds"); b != meta.end() && b->contains("min") && b->contains("max"))
        for (int a = 0; a < 3; ++a) {
            const double e = (*b)["max"][a].get<double>() - (*b)["min"][a].get<double>();
            radius += 0.25 * e * e;
        }
    radius = std::sqrt(radius);
    json out = json::array();
    double dist = 0;
    for (const json& l : lods) {
        const double dev = std::max(l.value("deviation_from_base", 0.0), l.value("leaf_deviation", 0.0));
        if (l.value("level", 0) > 0) dist = std::max(dist, dev * k);
        json level = {{"level", l.value("level", 0)},
                      {"key", l.value("key", "")},
                      {"asset", l.value("asset", "")},
                      {"triangles", l.value("triangles", 0)},
                      {"leaf_triangles", l.value("leaf_triangles", 0)},
                      {"bytes", l.value("bytes", 0)},
                      {"deviation", dev},
                      {"wood_deviation", l.value("deviation_from_base", 0.0)},
                      {"switch_distance", dist}};
        if (l.contains("leaf_deviation")) level["leaf_deviation"] = l["leaf_deviation"];
        out.push_back(std::move(level));
    }
    for (size_t i = 0; i < out.size(); ++i) {
        const double next = i + 1 < out.size() ? out[i + 1]["switch_distance"].get<double>() : 0.0;
        out[i]["min_screen_coverage"] = next > 0 ? std::min(1.0, radius / (next * half_fov_tan())) : 0.0;
    }
    return out;
}

// Scene and manifest from the trees' cached assets. A tree evicted from the cache since it
// was made is made again (its progress stays counted); after three tries the operation
// fails (the cache is too small for the batch).
std::optional<json> make_forest_outputs(const ForestPlan& plan, const std::vector<std::string>& keys, cache::Store& store,
                                        std::vector<size_t>* missing, const std::vector<std::string>& impostors) {
    std::vector<std::shared_ptr<const std::vector<uint8_t>>> glbs(plan.trees.size());
    std::vector<std::vector<std::shared_ptr<const std::vector<uint8_t>>>> levels(plan.trees.size());
    std::vector<json> metas(plan.trees.size());
    missing->clear();
    for (size_t t = 0; t < plan.trees.size(); ++t) {
        std::optional<cache::Entry> e = cache::Store::valid_key(keys[t]) ? store.get(keys[t]) : std::nullopt;
        if (!e || !e->bytes) {
            missing->push_back(t);
            continue;
        }
        // Its levels of detail (the base's "lods"), each an asset of its own: one evicted
        // makes the tree missing, so the tree is made again with its chain.
        bool all = true;
        for (const json& l : e->meta.value("lods", json::array())) {
            if (l.value("level", 0) == 0) continue;
            const std::string lk = l.value("key", "");
            std::optional<cache::Entry> le = cache::Store::valid_key(lk) ? store.get(lk) : std::nullopt;
            if (!le || !le->bytes) {
                all = false;
                break;
            }
            levels[t].push_back(le->bytes);
        }
        if (!all) {
            levels[t].clear();
            missing->push_back(t);
            continue;
        }
        // Its impostor, when the spec asks for one and it is cached (else it is made again).
        if (plan.trees[t].spec->impostor.enabled && (t >= impostors.size() || impostors[t].empty())) {
            missing->push_back(t);
            continue;
        }
        glbs[t] = e->bytes;
        metas[t] = e->meta;
    }
    if (!missing->empty()) return std::nullopt;
    // The scene: placements grouped by tree, with its levels (MSFT_lod) and their switches.
    std::vector<encode::SceneTree> scene(plan.trees.size());
    std::vector<json> chains(plan.trees.size());
    for (size_t t = 0; t < plan.trees.size(); ++t) {
        scene[t].glb = glbs[t].get();
        scene[t].name = "tree " + std::to_string(t);
        if (!metas[t].contains("lods")) continue;
        chains[t] = lod_switches(metas[t]);
        if (levels[t].empty()) continue;  // a chain of the base alone (too small to simplify)
        for (const auto& l : levels[t]) scene[t].levels.push_back(l.get());
        for (const json& l : chains[t]) scene[t].screen_coverage.push_back(l["min_screen_coverage"].get<double>());
    }
    std::string identity = "cambium-forest-v1\n";
    for (const std::string& k : keys) identity += k + "\n";
    json instances = json::array();
    for (size_t i = 0; i < plan.instances.size(); ++i) {
        const ForestInstance& in = plan.instances[i];
        scene[in.tree].instances.push_back(in.placement);
        json rows = json::array();
        for (int r = 0; r < 4; ++r)
            rows.push_back({in.matrix[4 * r], in.matrix[4 * r + 1], in.matrix[4 * r + 2], in.matrix[4 * r + 3]});
        const auto& p = in.placement;
        instances.push_back({{"tree", in.tree},
                             {"asset", std::string(kAssetPrefix) + keys[in.tree] + ".glb"},
                             {"transform", rows},
                             {"translation", {p.translation[0], p.translation[1], p.translation[2]}},
                             {"rotation", {p.rotation[0], p.rotation[1], p.rotation[2], p.rotation[3]}},
                             {"scale", {p.scale[0], p.scale[1], p.scale[2]}}});
        char b[200];
        std::snprintf(b, sizeof b, "%zu %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g\n", in.tree, p.translation[0],
                      p.translation[1], p.translation[2], p.rotation[0], p.rotation[1], p.rotation[2], p.rotation[3],
                      p.scale[0], p.scale[1], p.scale[2]);
        identity += b;
    }
    const std::string scene_key = sha256_hex(identity.data(), identity.size());
    const std::string scene_asset = std::string(kAssetPrefix) + scene_key + ".glb";
    // The scene's leaves: what its encoder wrote (a cached scene keeps them in its metadata).
    // The scene's materials: the trees' distinct bark maps (by material key), each
    // embedded once.
    json material_keys = json::array();
    for (const json& m : metas)
        if (auto it = m.find("material"); it != m.end() && it->contains("key") &&
                                          std::find(material_keys.begin(), material_keys.end(), (*it)["key"]) ==
                                              material_keys.end())
            material_keys.push_back((*it)["key"]);
    json foliage, materials;
    if (std::optional<cache::Entry> cached = store.get(scene_key);
        cached && cached->meta.contains("foliage") && cached->meta.contains("materials")) {
        foliage = cached->meta["foliage"];
        materials = cached->meta["materials"];
    } else {
        encode::SceneFoliage leaves;
        encode::SceneImages images;
        auto bytes =
            std::make_shared<const std::vector<uint8_t>>(encode::encode_instanced_scene(scene, &leaves, &images));
        foliage = {{"leaves", leaves.leaves}, {"leaf_meshes", leaves.leaf_meshes}, {"triangles", leaves.triangles}};
        materials = {{"keys", material_keys}, {"images", images.images}, {"image_bytes", images.bytes}};
        cache::Entry e;
        e.meta = {{"key", scene_key},         {"format", "glb"},   {"bytes", bytes->size()},
                  {"scene", true},            {"instances", plan.instances.size()},
                  {"unique_trees", plan.trees.size()}, {"foliage", foliage}, {"materials", materials}};
        e.bytes = bytes;
        store.put(scene_key, e);
    }
    json trees = json::array(), tree_assets = json::array();
    for (size_t t = 0; t < plan.trees.size(); ++t) {
        const std::string asset = std::string(kAssetPrefix) + keys[t] + ".glb";
        tree_assets.push_back(asset);
        trees.push_back({{"tree", t},
                         {"key", keys[t]},
                         {"asset", asset},
                         {"skeleton_hash", plan.trees[t].key.skeleton_hash},
                         {"request", plan.trees[t].key.request},
                         {"spec_pointer", plan.trees[t].pointer},
                         {"instances", plan.trees[t].instances},
                         {"vertices", metas[t].value("vertices", 0)},
                         {"triangles", metas[t].value("triangles", 0)},
                         {"bytes", glbs[t]->size()},
                         {"bounds", metas[t].value("bounds", json::object())}});
        if (metas[t].contains("foliage")) trees.back()["foliage"] = metas[t]["foliage"];
        if (!chains[t].is_null()) trees.back()["lods"] = chains[t];
        if (t < impostors.size() && !impostors[t].empty()) {
            // Drawn from where one atlas texel (the framing ball's diameter over the view's
            // resolution) is at most one pixel of the stated view (docs/batches.md).
            const std::optional<cache::Entry> im = store.get(impostors[t]);
            const json meta = im ? im->meta : json::object();
            const double radius = meta.contains("sphere") ? meta["sphere"].value("radius", 0.0) : 0.0;
            const int res = meta.value("resolution", 0);
            trees.back()["impostor"] = {{"key", impostors[t]},
                                        {"asset", std::string(kAssetPrefix) + impostors[t] + ".json"},
                                        {"views", meta.value("views", 0)},
                                        {"resolution", res},
                                        {"radius", radius},
                                        {"switch_distance", res > 0 ? 2 * radius / res * switch_factor() : 0.0}};
        }
        if (auto m = metas[t].find("material"); m != metas[t].end() && m->contains("key"))
            trees.back()["material"] = {{"key", (*m)["key"]},
                                        {"images", m->value("images", json::object())},
                                        {"texture_scale", m->value("texture_scale", json::array())}};
    }
    // The manifest's key is the hash of its bytes: a content address that covers all of it
    // (the spec pointers and names too), so two batches that differ in any byte of their
    // manifests never share one, and every replica holds the same bytes under a key.
    json manifest = {{"format", "cambium-forest-manifest-1"},
                           {"name", plan.name},
                           {"up", "+z"},
                           {"scene", scene_asset},
                           {"unique_trees", plan.trees.size()},
                           {"trees", trees},
                           {"instance_count", plan.instances.size()},
                           {"instances", instances}};
    if (std::any_of(chains.begin(), chains.end(), [](const json& c) { return !c.is_null(); }))
        manifest["lod_switch"] = {{"fov_deg", kSwitchFovDeg},
                                  {"viewport_height_px", kSwitchViewportPx},
                                  {"max_error_px", kSwitchErrorPx},
                                  {"distance", "deviation * viewport_height_px / (2 * tan(fov_deg / 2) * max_error_px)"}};
    const std::string text = manifest.dump();
    const std::string manifest_key = sha256_hex(text.data(), text.size());
    const std::string manifest_asset = std::string(kAssetPrefix) + manifest_key + ".json";
    if (!store.get(manifest_key)) {
        cache::Entry e;
        e.bytes = std::make_shared<const std::vector<uint8_t>>(text.begin(), text.end());
        e.meta = {{"key", manifest_key}, {"format", "json"}, {"bytes", text.size()}, {"manifest", true}};
        store.put(manifest_key, e);
    }
    json response = {{"@type", "cambium.v1.BatchResponse"},
                     {"instances", plan.instances.size()},
                     {"unique_trees", plan.trees.size()},
                     {"manifest", manifest_asset},
                     {"scene", scene_asset},
                     {"foliage", foliage},
                     {"materials", materials},
                     {"trees", tree_assets}};
    if (plan.tiles) {  // "output": "3dtiles" (batch/tiles.hpp)
        TilesetInput ti;
        ti.plan = &plan;
        ti.keys = keys;
        ti.metas = metas;
        ti.chains = chains;
        ti.switch_factor = switch_factor();
        for (size_t t = 0; t < plan.trees.size(); ++t) {
            ti.glbs.push_back({glbs[t]});
            for (const auto& l : levels[t]) ti.glbs.back().push_back(l);
        }
        const TilesetOutput to = make_tileset(ti, store);
        response["tileset"] = std::string(kAssetPrefix) + to.key + ".json";
        response["tiles"] = {{"tiles", to.tiles}, {"depth", to.depth}, {"bytes", to.bytes},
                             {"geometric_error", to.geometric_error}};
    }
    return response;
}

// Scene and manifest from the trees' cached assets. A tree evicted from the cache since it
// was made is made again (its progress stays counted); after three tries the operation
// fails (the cache is too small for the batch).
void BatchManager::assemble(const std::shared_ptr<Op>& op) {
    std::shared_ptr<const ForestPlan> held;
    std::vector<std::string> keys;
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (op->finished) return;
        held = op->plan;
        keys = op->key;
        ++op->assembly_attempts;
    }
    std::vector<size_t> missing;
    std::optional<json> response;
    const std::vector<std::string> impostors = cached_impostors(store_, engines_, *held);
    try {
        response = make_forest_outputs(*held, keys, store_, &missing, impostors);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "cambiumd: batch %s: scene failed: %s\n", op->id.c_str(), e.what());
        fail(op, kInternal, std::string("the scene could not be made: ") + e.what(), json::array());
        return;
    }
    if (!response) {
        int attempts;
        {
            std::lock_guard<std::mutex> lk(mu_);
            attempts = op->assembly_attempts;
            for (size_t t : missing) op->state[t] = Op::pending;
        }
        if (attempts >= 3) {
            fail(op, kResourceExhausted,
                 std::to_string(missing.size()) + " trees were evicted from the cache before the scene could be made; "
                 "the cache is too small for this batch",
                 json::array());
            return;
        }
        std::lock_guard<std::mutex> lk(mu_);
        admissions_.push_back(op);
        cv_.notify_all();
        return;
    }
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (op->finished) return;
        op->response = std::move(*response);
        op->finished = true;
        op->end_time = op->update_time = unix_now();
        op->remaining_cost = 0;
        ++op->version;
        --st_.active;
        ++st_.succeeded;
    }
    persist(op);
    release(op);
    trim();
}

// A finished operation keeps only what GET shows: its plan and request go.
void BatchManager::release(const std::shared_ptr<Op>& op) {
    std::lock_guard<std::mutex> lk(mu_);
    op->plan.reset();
    op->request = json();
}

// ---- start-up and expiry ----------------------------------------------------------------

size_t BatchManager::resume() {
    size_t resumed = 0;
    std::error_code ec;
    const double now = unix_now();
    for (const auto& entry : fs::directory_iterator(opt_.dir, ec)) {
        const fs::path p = entry.path();
        const std::string name = p.filename().string();
        if (name.find(".tmp.") != std::string::npos) {
            fs::remove(p, ec);  // a write cut short
            continue;
        }
        if (p.extension() != ".json" || !valid_id(p.stem().string())) continue;
        std::ifstream in(p);
        json r = json::parse(in, nullptr, false);
        if (r.is_discarded() || !r.is_object() || r.value("id", "") != p.stem().string()) {
            std::fprintf(stderr, "cambiumd: ignoring unreadable operation file %s\n", p.c_str());
            continue;
        }
        auto op = std::make_shared<Op>();
        op->id = r["id"];
        op->file_bytes = entry.file_size(ec);
        if (ec) op->file_bytes = 0;
        op->request = r.value("request", json());
        op->create_time = r.value("create_time", now);
        op->update_time = r.value("update_time", now);
        op->finished = r.value("finished", false);
        op->cancelled = r.value("cancelled", false);
        op->done_instances = r.value("done_instances", size_t(0));
        op->cache_hits = r.value("cache_hits", size_t(0));
        op->computed = r.value("computed", size_t(0));
        if (op->finished) {
            op->end_time = r.value("end_time", op->update_time);
            if (op->end_time + opt_.ttl_s < now) {
                fs::remove(p, ec);
                std::lock_guard<std::mutex> lk(mu_);
                ++st_.expired;
                continue;
            }
            op->response = r.value("response", json());
            op->error = r.value("error", json());
        }
        op->total_instances = r.value("total_instances", size_t(0));
        op->unique_trees = r.value("unique_trees", size_t(0));
        op->name = r.value("name", "");
        op->cancel_sha256 = r.value("cancel_sha256", "");
        bool replanned = false;
        if (!op->finished) {
            try {
                op->plan = std::make_shared<const ForestPlan>(plan_forest(op->request, *engines_[0], opt_.limits));
                op->total_instances = op->plan->instances.size();
                op->unique_trees = op->plan->trees.size();
                op->name = op->plan->name;
                replanned = true;
            } catch (const std::exception& e) {
                op->finished = true;
                op->end_time = now;
                op->error = {{"code", kInvalidArgument},
                             {"message", std::string("the batch could not be planned again after a restart: ") + e.what()},
                             {"details", json::array()}};
            }
        }
        const size_t n = op->unique_trees;
        op->state.assign(n, op->finished ? Op::done : Op::pending);
        op->ever_done.assign(n, false);
        op->key.assign(n, std::string());
        op->bytes.assign(n, 0);
        op->device.assign(n, -1);
        const json trees = r.value("trees", json::array());
        for (size_t t = 0; t < n && t < trees.size(); ++t)
            if (trees[t].is_object()) {
                op->ever_done[t] = true;
                op->key[t] = trees[t].value("key", "");
                op->bytes[t] = trees[t].value("bytes", uint64_t(0));
                op->device[t] = trees[t].value("device", -1);
            }
        std::lock_guard<std::mutex> lk(mu_);
        op->group = next_group_++;
        ops_[op->id] = op;
        st_.disk_bytes += op->file_bytes;
        if (!op->finished && replanned) {
            ++st_.active;
            ++st_.resumed;
            ++resumed;
            admissions_.push_back(op);
        }
    }
    cv_.notify_all();
    trim();
    report_disk_bytes();
    return resumed;
}

void BatchManager::sweep() {
    const double now = unix_now();
    std::vector<std::string> expired;
    {
        std::lock_guard<std::mutex> lk(mu_);
        for (auto it = ops_.begin(); it != ops_.end();) {
            if (it->second->finished && it->second->end_time + opt_.ttl_s < now) {
                expired.push_back(it->first);
                st_.disk_bytes -= std::min(st_.disk_bytes, it->second->file_bytes);
                it = ops_.erase(it);
                ++st_.expired;
            } else {
                ++it;
            }
        }
    }
    remove_files(expired);
    trim();
}

}  // namespace cambium::batch

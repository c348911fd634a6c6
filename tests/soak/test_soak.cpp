// Soak: a bounded mixed load (cache misses, cache hits, asset reads, bad inputs, health
// checks) from several keep-alive clients against a real cambiumd on loopback, while a
// sampler reads the daemon's resident memory, open file descriptors and threads from
// /proc every second.
//
// Pass: no unexpected answer (every request kind has its expected statuses; any other
// status, a 5xx or a dropped connection counts), resident memory at the end within 10%
// of what it was when the warm-up ended, file descriptors and threads back to their
// warm-up levels (within the clients' own connections).
//
// CI runs 60 s (20 s of warm-up). The documented run (docs/security.md) is 10 minutes:
//   CAMBIUM_SOAK_SECONDS=600 build/tests/soak/test_soak
// Environment: CAMBIUM_SOAK_SECONDS (default 60), CAMBIUM_SOAK_CLIENTS (4),
// CAMBIUM_SOAK_SEED (default: from the clock; printed), CAMBIUM_SOAK_REPORT (a path:
// the figures as JSON).
#include <dirent.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <httplib.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "../http/daemon.hpp"

using nlohmann::json;
using namespace cambium::test;
using Clock = std::chrono::steady_clock;

namespace {

double env_num(const char* name, double def) {
    const char* v = std::getenv(name);
    return v && *v ? std::atof(v) : def;
}

// The daemon and every process under it (a supervisor's serving child included).
std::vector<pid_t> process_tree(pid_t root) {
    std::map<pid_t, pid_t> parent;
    if (DIR* d = opendir("/proc")) {
        while (dirent* e = readdir(d)) {
            const pid_t pid = pid_t(std::atoi(e->d_name));
            if (pid <= 0) continue;
            std::ifstream f(std::string("/proc/") + e->d_name + "/stat");
            std::string s;
            std::getline(f, s);
            const size_t rp = s.rfind(')');
            if (rp == std::string::npos) continue;
            std::istringstream rest(s.substr(rp + 2));
            char state;
            pid_t ppid;
            rest >> state >> ppid;
            parent[pid] = ppid;
        }
        closedir(d);
    }
    std::vector<pid_t> out = {root};
    for (size_t i = 0; i < out.size(); ++i)
        for (const auto& [pid, pp] : parent)
            if (pp == out[i]) out.push_back(pid);
    return out;
}

struct Sample {
    double t_s = 0;
    double rss_mib = 0;
    int fds = 0;
    int threads = 0;
};

Sample sample_tree(pid_t root, double t_s) {
    Sample s;
    s.t_s = t_s;
    for (pid_t pid : process_tree(root)) {
        std::ifstream f("/proc/" + std::to_string(pid) + "/status");
        std::string line;
        while (std::getline(f, line)) {
            if (line.rfind("VmRSS:", 0) == 0) s.rss_mib += std::atof(line.c_str() + 6) / 1024.0;
            if (line.rfind("Threads:", 0) == 0) s.threads += std::atoi(line.c_str() + 8);
        }
        if (DIR* d = opendir(("/proc/" + std::to_string(pid) + "/fd").c_str())) {
            while (dirent* e = readdir(d))
                if (e->d_name[0] != '.') ++s.fds;
            closedir(d);
        }
    }
    return s;
}

// One kind of request in the mix, with the statuses it may get.
enum Kind { kHit, kMiss, kAsset, kAssetRange, kBadJson, kBadSpec, kBadMethod, kBadType, kTraversal, kNotFound, kHealth, kKinds };
const char* kKindNames[kKinds] = {"hit",         "miss",       "asset",      "asset_range", "bad_json", "bad_spec",
                                  "wrong_method", "wrong_type", "traversal", "not_found",   "healthz"};

struct Tally {
    std::mutex m;
    std::map<std::string, long> by_kind_status;  // "kind status"
    std::vector<std::string> unexpected;         // first few, for the failure message
    long unexpected_count = 0;
    long requests = 0;
    void add(Kind k, int status, bool ok, const std::string& why) {
        std::lock_guard<std::mutex> l(m);
        ++requests;
        ++by_kind_status[std::string(kKindNames[k]) + " " + std::to_string(status)];
        if (!ok) {
            ++unexpected_count;
            if (unexpected.size() < 20) unexpected.push_back(std::string(kKindNames[k]) + ": " + why);
        }
    }
};

bool is_problem(const httplib::Result& r) {
    return r && r->get_header_value("Content-Type").rfind("application/problem+json", 0) == 0;
}

}  // namespace

TEST(Soak, MixedLoadKeepsResourcesFlat) {
    const double seconds = env_num("CAMBIUM_SOAK_SECONDS", 60);
    const int clients = int(env_num("CAMBIUM_SOAK_CLIENTS", 4));
    const double warmup_s = std::min(120.0, seconds / 3.0);
    const unsigned seed = std::getenv("CAMBIUM_SOAK_SEED") && *std::getenv("CAMBIUM_SOAK_SEED")
                              ? unsigned(std::strtoul(std::getenv("CAMBIUM_SOAK_SEED"), nullptr, 10))
                              : unsigned(std::chrono::system_clock::now().time_since_epoch().count() % 1000000007);
    std::printf("soak: seed %u, %.0f s (warm-up %.0f s), %d clients\n", seed, seconds, warmup_s, clients);
    std::fflush(stdout);

    TempDir cache;
    // A small memory tier and disk store so both reach their bounds (and evict) during
    // the warm-up: growth after it would be a leak, not a cache filling up.
    Daemon d(cache.path(), {"--cache-memory-bytes", "8MiB", "--cache-disk-bytes", "32MiB", "--workers", "1",
                            "--max-waiting", std::to_string(4 * clients + 8)});

    // Hit set: a few trees computed up front; their asset paths for the reads.
    const int kHitSet = 6;
    std::vector<std::string> hit_assets;
    {
        auto cli = d.client();
        for (int i = 0; i < kHitSet; ++i) {
            auto r = cli->Post("/v1/meshes", two_branch(0.25 * i, 0.1).dump(), "application/json");
            ASSERT_TRUE(r && r->status == 200) << (r ? r->body : "no answer") << d.log();
            hit_assets.push_back(json::parse(r->body).at("asset").get<std::string>());
        }
    }

    Tally tally;
    std::atomic<bool> stop{false};
    std::atomic<long> miss_counter{0};
    const auto t0 = Clock::now();
    auto elapsed = [&] { return std::chrono::duration<double>(Clock::now() - t0).count(); };

    auto client_loop = [&](int id) {
        std::mt19937 rng(seed * 7919u + unsigned(id));
        auto cli = d.client();
        cli->set_keep_alive(true);
        // Weights of the mix (hits dominate, as for cached asset serving; a third bad inputs).
        const std::vector<int> w = {30, 10, 10, 5, 8, 8, 5, 5, 5, 5, 9};
        std::discrete_distribution<int> pick(w.begin(), w.end());
        while (!stop.load()) {
            const Kind k = Kind(pick(rng));
            auto finish = [&](const httplib::Result& r, bool ok) {
                std::string why;
                if (!ok)
                    why = r ? "status " + std::to_string(r->status) + ": " + r->body.substr(0, 200)
                            : "no answer (" + httplib::to_string(r.error()) + ")";
                tally.add(k, r ? r->status : 0, ok, why);
            };
            switch (k) {
                case kHit: {
                    const int i = int(rng() % kHitSet);
                    auto r = cli->Post("/v1/meshes", two_branch(0.25 * i, 0.1).dump(), "application/json");
                    finish(r, r && r->status == 200 && json::parse(r->body).value("cache", "") == "hit");
                    break;
                }
                case kMiss: {
                    // A tree no one asked for yet: a new translation (a new skeleton hash).
                    const long n = miss_counter.fetch_add(1);
                    auto r = cli->Post("/v1/meshes", two_branch(100.0 + 0.001 * double(n), 0.1).dump(), "application/json");
                    finish(r, r && r->status == 200);
                    break;
                }
                case kAsset: {
                    // Hit-set assets may have been evicted from both tiers by the misses: 404 is
                    // a correct answer then (the client asks for the mesh again).
                    auto r = cli->Get(hit_assets[rng() % hit_assets.size()].c_str());
                    finish(r, r && (r->status == 200 || (r->status == 404 && is_problem(r))));
                    break;
                }
                case kAssetRange: {
                    httplib::Headers h = {{"Range", "bytes=0-99,200-299"}};
                    auto r = cli->Get(hit_assets[rng() % hit_assets.size()].c_str(), h);
                    finish(r, r && (r->status == 206 || r->status == 200 || (r->status == 404 && is_problem(r))));
                    break;
                }
                case kBadJson: {
                    auto r = cli->Post("/v1/meshes", "{\"skeleton\": {\"internodes\": [", "application/json");
                    finish(r, r && r->status == 400 && is_problem(r));
                    break;
                }
                case kBadSpec: {
                    json s = two_branch(0, 0.1);
                    s["skeleton"]["internodes"][1]["base_radius"] = -1;
                    auto r = cli->Post("/v1/meshes", s.dump(), "application/json");
                    finish(r, r && r->status == 422 && is_problem(r) &&
                         r->body.find("/skeleton/internodes/1/base_radius") != std::string::npos);
                    break;
                }
                case kBadMethod: {
                    auto r = cli->Delete("/v1/meshes");
                    finish(r, r && r->status == 405 && !r->get_header_value("Allow").empty());
                    break;
                }
                case kBadType: {
                    auto r = cli->Post("/v1/meshes", two_branch(0, 0.1).dump(), "text/plain");
                    finish(r, r && r->status == 415 && is_problem(r));
                    break;
                }
                case kTraversal: {
                    auto r = cli->Get("/v1/assets/..%2f..%2f..%2fetc%2fpasswd");
                    finish(r, r && r->status >= 400 && r->status < 500 && r->body.find("root:") == std::string::npos);
                    break;
                }
                case kNotFound: {
                    auto r = cli->Get("/v1/no-such-thing");
                    finish(r, r && r->status == 404 && is_problem(r));
                    break;
                }
                case kHealth: {
                    auto r = cli->Get("/healthz");
                    finish(r, r && r->status == 200);
                    break;
                }
                default:
                    break;
            }
        }
    };

    std::vector<Sample> samples;
    std::thread sampler([&] {
        while (!stop.load()) {
            samples.push_back(sample_tree(d.pid(), elapsed()));
            for (int i = 0; i < 10 && !stop.load(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
        }
    });
    std::vector<std::thread> pool;
    for (int i = 0; i < clients; ++i) pool.emplace_back(client_loop, i);
    while (elapsed() < seconds) std::this_thread::sleep_for(std::chrono::milliseconds(200));
    stop = true;
    for (auto& t : pool) t.join();
    sampler.join();
    // After the load: the clients' connections are closed; give the server a moment to
    // notice, then a last sample.
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    const Sample after = sample_tree(d.pid(), elapsed());

    ASSERT_GE(samples.size(), size_t(4));
    // Warm-up level: the highest of the samples in the last fifth of the warm-up.
    Sample base{};
    Sample end{};
    for (const Sample& s : samples) {
        if (s.t_s <= warmup_s && s.t_s >= 0.8 * warmup_s) {
            base.rss_mib = std::max(base.rss_mib, s.rss_mib);
            base.fds = std::max(base.fds, s.fds);
            base.threads = std::max(base.threads, s.threads);
        }
        if (s.t_s >= seconds - std::max(5.0, 0.1 * seconds)) {
            end.rss_mib = std::max(end.rss_mib, s.rss_mib);
            end.fds = std::max(end.fds, s.fds);
            end.threads = std::max(end.threads, s.threads);
        }
    }
    double peak = 0;
    for (const Sample& s : samples) peak = std::max(peak, s.rss_mib);
    const double growth = base.rss_mib > 0 ? end.rss_mib / base.rss_mib - 1.0 : 0;
    const double rps = double(tally.requests) / seconds;

    std::printf("soak: %ld requests (%.1f/s), %ld unexpected, %ld misses computed\n", tally.requests, rps,
                tally.unexpected_count, miss_counter.load());
    std::printf("soak: RSS %.1f MiB after warm-up, %.1f MiB at the end (%+.1f%%), peak %.1f MiB\n", base.rss_mib,
                end.rss_mib, 100 * growth, peak);
    std::printf("soak: fds %d -> %d (after the clients left: %d), threads %d -> %d (after: %d)\n", base.fds, end.fds,
                after.fds, base.threads, end.threads, after.threads);
    for (const auto& [ks, n] : tally.by_kind_status) std::printf("soak:   %-18s %ld\n", ks.c_str(), n);
    std::fflush(stdout);

    if (const char* path = std::getenv("CAMBIUM_SOAK_REPORT"); path && *path) {
        json samples_j = json::array();
        for (const Sample& s : samples) samples_j.push_back({s.t_s, s.rss_mib, s.fds, s.threads});
        json rep = {{"seed", seed},
                    {"seconds", seconds},
                    {"warmup_s", warmup_s},
                    {"clients", clients},
                    {"requests", tally.requests},
                    {"requests_per_s", rps},
                    {"unexpected", tally.unexpected_count},
                    {"misses", miss_counter.load()},
                    {"rss_mib", {{"warmup", base.rss_mib}, {"end", end.rss_mib}, {"peak", peak}, {"growth", growth}}},
                    {"fds", {{"warmup", base.fds}, {"end", end.fds}, {"after", after.fds}}},
                    {"threads", {{"warmup", base.threads}, {"end", end.threads}, {"after", after.threads}}},
                    {"by_kind_status", tally.by_kind_status},
                    {"samples_t_rss_fds_threads", samples_j}};
        std::ofstream(path) << rep.dump(1) << "\n";
    }

    std::string first;
    for (const auto& u : tally.unexpected) first += "\n  " + u;
    EXPECT_EQ(tally.unexpected_count, 0) << "seed " << seed << "; first unexpected answers:" << first;
    EXPECT_LT(growth, 0.10) << "seed " << seed << ": RSS grew from " << base.rss_mib << " to " << end.rss_mib << " MiB";
    // Each keep-alive client holds one connection; allow those plus a few in passing.
    EXPECT_LE(end.fds, base.fds + 4) << "seed " << seed;
    EXPECT_LE(after.fds, base.fds) << "seed " << seed << ": descriptors left open after the clients left";
    EXPECT_LE(end.threads, base.threads + 2) << "seed " << seed;
    EXPECT_LE(after.threads, base.threads + 2) << "seed " << seed;
    EXPECT_GT(tally.requests, 0);
}

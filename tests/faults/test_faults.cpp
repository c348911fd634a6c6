// Faults never corrupt the cache, and a hung or crashing kernel cannot wedge the service
// (issue 13, parts 3 and 4), against a real cambiumd:
//  * kill -9 (of the whole daemon, or of the supervised serving process) at a seeded
//    random moment among many concurrent computes of distinct trees, then a restart: every
//    cache file on disk and every asset served matches its SHA-256 (the entry header's,
//    and the bytes the client got before the kill); no temp file is left.
//  * a full disk (a small tmpfs) and a read-only cache folder (tmpfs remounted ro):
//    /readyz 503 naming the folder and the error, the asset still served from memory,
//    the write failure counted, no partial file.
//  * CAMBIUM_FAULT (the test hook): a compute that hangs past budget + grace, a compute
//    that crashes (SIGSEGV), a serving process that stops heartbeating: the supervisor
//    restarts it, /healthz answers again, a later compute succeeds, the cache is intact,
//    /metrics tells the restart and its reason; a batch resumes; SIGKILL of the supervisor
//    leaves no serving process behind.
// These tests mount tmpfs (they need root); when mount fails they fail, never skip.
// Seeds: CAMBIUM_TEST_SEED replays a run (the seed is printed).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <random>
#include <thread>

#include <nlohmann/json.hpp>

#include "core/sha256.hpp"
#include "cache/store.hpp"  // gunzip
#include "daemon.hpp"
#include "skeleton/skeleton.hpp"  // sha256_hex

using json = nlohmann::json;
using namespace cambium::test;
namespace fs = std::filesystem;

namespace {

std::string sha(const std::string& s) { return cambium::sha256_hex(s.data(), s.size()); }

template <class P>
bool eventually(P pred, int seconds = 120) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
    while (std::chrono::steady_clock::now() < until) {
        if (pred()) return true;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return false;
}

unsigned seed_of(const char* what) {
    unsigned s = std::random_device{}();
    if (const char* e = std::getenv("CAMBIUM_TEST_SEED")) s = unsigned(std::strtoul(e, nullptr, 10));
    std::printf("[ seed     ] %s: CAMBIUM_TEST_SEED=%u\n", what, s);
    std::fflush(stdout);
    ::testing::Test::RecordProperty("seed", std::to_string(s));
    return s;
}

// A tmpfs mounted on a fresh folder (unmounted when destroyed).
struct Tmpfs {
    TempDir base;
    std::string path = base.path() + "/cache";
    bool mounted = false;
    std::string error;
    explicit Tmpfs(const std::string& size) {
        fs::create_directories(path);
        const std::string cmd = "mount -t tmpfs -o size=" + size + ",mode=0755 tmpfs " + path + " 2>&1";
        mounted = std::system(cmd.c_str()) == 0;
        if (!mounted) error = "`" + cmd + "` failed: these tests need root and permission to mount tmpfs";
    }
    bool remount(const char* mode) {
        return std::system(("mount -o remount," + std::string(mode) + " " + path).c_str()) == 0;
    }
    ~Tmpfs() {
        if (mounted) ::umount2(path.c_str(), MNT_DETACH);
    }
};

// The serving process under the supervisor `sup` (its only child), or -1.
pid_t serving_pid(pid_t sup) {
    const std::string t = read_text("/proc/" + std::to_string(sup) + "/task/" + std::to_string(sup) + "/children");
    const long v = std::strtol(t.c_str(), nullptr, 10);
    return v > 0 ? pid_t(v) : -1;
}

bool process_gone(pid_t p) {
    const std::string stat = read_text("/proc/" + std::to_string(p) + "/stat");
    if (stat.empty()) return true;
    const size_t rp = stat.rfind(')');
    return rp != std::string::npos && rp + 2 < stat.size() && stat[rp + 2] == 'Z';
}

double restarts(const Daemon& d, const char* reason) {
    return metric_of(d, std::string("cambium_process_restarts_total{reason=\"") + reason + "\"}");
}

// A cache file (server/cache/store.hpp, version 2): <dir>/<2 hex>/<key>.cbm = magic line,
// JSON header line, the payload ("size" bytes), then the gzip copy when the header names
// one ("gzip": {"size", "sha256"}). `whole`: the file is exactly that long.
struct CacheFile {
    std::string key, header_sha, payload;
    uint64_t header_size = 0;
    bool has_gzip = false;
    std::string gzip_sha, gzip;
    uint64_t gzip_size = 0;
    bool parsed = false, whole = false;
};

CacheFile parse_cbm(const std::string& path) {
    CacheFile c;
    const std::string all = read_text(path);
    const std::string magic = "CAMBIUM-CACHE-2\n";
    if (all.compare(0, magic.size(), magic) != 0) return c;
    const size_t nl = all.find('\n', magic.size());
    if (nl == std::string::npos) return c;
    const json h = json::parse(all.substr(magic.size(), nl - magic.size()), nullptr, false);
    if (!h.is_object()) return c;
    c.key = h.value("key", "");
    c.header_sha = h.value("sha256", "");
    c.header_size = h.value("size", uint64_t(0));
    if (h.contains("gzip") && h["gzip"].is_object()) {
        c.has_gzip = true;
        c.gzip_sha = h["gzip"].value("sha256", "");
        c.gzip_size = h["gzip"].value("size", uint64_t(0));
    }
    const std::string rest = all.substr(nl + 1);
    c.whole = rest.size() == c.header_size + c.gzip_size;
    c.payload = rest.substr(0, std::min<uint64_t>(rest.size(), c.header_size));
    if (rest.size() > c.header_size) c.gzip = rest.substr(c.header_size);
    c.parsed = true;
    return c;
}

// The identity bytes of an asset, as sent (cpp-httplib's client would otherwise ask for
// gzip and inflate it).
httplib::Result get_identity(const Daemon& d, const std::string& key) {
    return d.client()->Get(("/v1/assets/" + key + ".glb").c_str(), {{"Accept-Encoding", "identity"}});
}

struct Scan {
    std::vector<std::string> cbm, tmp;
};
Scan scan(const std::string& dir) {
    Scan s;
    std::error_code ec;
    for (fs::recursive_directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
        const std::string p = it->path().string();
        if (p.find("/operations") != std::string::npos) continue;
        if (it->path().extension() == ".cbm") s.cbm.push_back(p);
        if (it->path().extension() == ".tmp") s.tmp.push_back(p);
    }
    return s;
}

httplib::Result post_glb(const Daemon& d, const json& spec) {
    return d.client()->Post("/v1/meshes", {{"Accept", "model/gltf-binary"}, {"Accept-Encoding", "identity"}},
                            spec.dump(), "application/json");
}

// Every cache file on disk is whole (its payload matches its header's size and SHA-256,
// and so does its gzip copy, which inflates to the payload) and is served byte for byte
// (the identity bytes, and the gzip copy to a client that takes gzip); every asset the
// clients got is served with the same bytes; no temp file is left. Returns the number of
// files checked.
size_t expect_cache_intact(const std::string& dir, const Daemon& d, const std::map<std::string, std::string>& got) {
    const Scan s = scan(dir);
    EXPECT_TRUE(s.tmp.empty()) << s.tmp.size() << " temp files left, e.g. " << s.tmp[0];
    for (const std::string& p : s.cbm) {
        const CacheFile c = parse_cbm(p);
        EXPECT_TRUE(c.parsed) << p << " is not a cache file";
        if (!c.parsed) continue;
        EXPECT_TRUE(c.whole) << p << ": a partial file";
        EXPECT_EQ(c.payload.size(), c.header_size) << p << ": a partial file";
        EXPECT_EQ(sha(c.payload), c.header_sha) << p << ": payload does not match its SHA-256";
        if (c.has_gzip) {
            EXPECT_EQ(c.gzip.size(), c.gzip_size) << p << ": a partial gzip copy";
            EXPECT_EQ(sha(c.gzip), c.gzip_sha) << p << ": gzip copy does not match its SHA-256";
            EXPECT_LT(c.gzip_size, c.header_size) << p << ": a gzip copy that is not smaller";
            std::string inflated;
            try {
                const auto v = cambium::cache::gunzip(std::vector<uint8_t>(c.gzip.begin(), c.gzip.end()));
                inflated.assign(v.begin(), v.end());
            } catch (const std::exception& ex) {
                ADD_FAILURE() << p << ": " << ex.what();
            }
            EXPECT_EQ(sha(inflated), c.header_sha) << p << ": the gzip copy does not inflate to the payload";
        }
        auto r = get_identity(d, c.key);
        if (!r) {
            ADD_FAILURE() << httplib::to_string(r.error());
            continue;
        }
        EXPECT_EQ(r->status, 200) << c.key << ": " << r->body;
        EXPECT_EQ(r->get_header_value("Content-Encoding"), "") << c.key;
        EXPECT_EQ(sha(r->body), c.header_sha) << c.key << ": served bytes differ from the entry's SHA-256";
        if (c.has_gzip) {
            auto cli = d.client();
            cli->set_decompress(false);  // the gzip bytes as sent
            auto g = cli->Get(("/v1/assets/" + c.key + ".glb").c_str(), {{"Accept-Encoding", "gzip"}});
            if (!g) {
                ADD_FAILURE() << httplib::to_string(g.error());
                continue;
            }
            EXPECT_EQ(g->status, 200) << c.key;
            EXPECT_EQ(g->get_header_value("Content-Encoding"), "gzip") << c.key;
            EXPECT_EQ(sha(g->body), c.gzip_sha) << c.key << ": served gzip bytes differ from the entry's gzip SHA-256";
        }
    }
    for (const auto& [key, digest] : got) {
        auto r = get_identity(d, key);
        if (!r) {
            ADD_FAILURE() << httplib::to_string(r.error());
            continue;
        }
        EXPECT_EQ(r->status, 200) << key << " was answered before the kill but is not served after";
        EXPECT_EQ(sha(r->body), digest) << key << ": served bytes differ from what the client got";
    }
    return s.cbm.size();
}

// `n` distinct small trees posted at once (a thread each); once `k` answers are in
// (k seeded in [1, n/2]) and a seeded 0-30 ms more, `kill` runs. Returns the key -> SHA-256
// of the bytes of every 200 answer (each checked against X-Cambium-Bytes).
std::map<std::string, std::string> storm_and_kill(const Daemon& d, int n, unsigned seed, const std::function<void()>& kill,
                                                  int* answered_before_kill) {
    std::mt19937 rng(seed);
    const int k = std::uniform_int_distribution<int>(1, n / 2)(rng);
    const int extra_ms = std::uniform_int_distribution<int>(0, 30)(rng);
    std::mutex mu;
    std::map<std::string, std::string> got;
    std::atomic<int> done{0};
    std::vector<std::thread> threads;
    for (int i = 0; i < n; ++i)
        threads.emplace_back([&, i] {
            auto r = post_glb(d, two_branch(3.0 * i, 0.08));
            if (r && r->status == 200) {
                EXPECT_EQ(std::to_string(r->body.size()), r->get_header_value("X-Cambium-Bytes"));
                std::lock_guard<std::mutex> lk(mu);
                got[r->get_header_value("X-Cambium-Key")] = sha(r->body);
            }
            ++done;
        });
    while (done.load() < k) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    std::this_thread::sleep_for(std::chrono::milliseconds(extra_ms));
    *answered_before_kill = done.load();
    kill();
    for (auto& t : threads) t.join();
    return got;
}

const std::vector<std::string> kStorm = {"--workers", "2", "--queue", "64", "--max-waiting", "64",
                                         "--http-threads", "80"};

TEST(Faults, KillNineOfTheWholeDaemonDuringCacheWritesThenRestartServesNoPartialAsset) {
    const unsigned seed = seed_of("kill -9 of cambiumd");
    TempDir dir;
    std::map<std::string, std::string> got;
    int before = 0;
    {
        auto args = kStorm;
        args.push_back("--no-supervise");
        Daemon d(dir.path(), args);
        const int n = 24;
        got = storm_and_kill(d, n, seed, [&] { d.stop(SIGKILL); }, &before);
        std::printf("[ info     ] killed after %d of %d answers; %zu assets answered\n", before, n, got.size());
    }
    ASSERT_GE(got.size(), 1u);
    Daemon again(dir.path());
    const size_t files = expect_cache_intact(dir.path(), again, got);
    EXPECT_GE(files, got.size());
    EXPECT_EQ(metric_of(again, "cambium_cache_corrupt_total"), 0);
}

TEST(Faults, KillNineOfTheServingProcessDuringCacheWritesTheSupervisorRestartsItIntact) {
    const unsigned seed = seed_of("kill -9 of the serving process");
    TempDir dir;
    Daemon d(dir.path(), kStorm);
    const pid_t child = serving_pid(d.pid());
    ASSERT_GT(child, 0);
    int before = 0;
    const auto got = storm_and_kill(d, 24, seed, [&] { ::kill(child, SIGKILL); }, &before);
    ASSERT_GE(got.size(), 1u);
    ASSERT_TRUE(eventually([&] { return restarts(d, "crash") == 1; })) << d.log();
    ASSERT_TRUE(eventually([&] {
        auto r = d.client()->Get("/readyz");
        return r && r->status == 200;
    }));
    EXPECT_NE(serving_pid(d.pid()), child);
    expect_cache_intact(dir.path(), d, got);
    EXPECT_EQ(metric_of(d, "cambium_cache_corrupt_total"), 0);
    EXPECT_EQ(metric_of(d, "cambium_supervised"), 1);
    EXPECT_NE(d.log().find("killed by signal 9"), std::string::npos) << d.log();
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// A full disk: the compute is answered (from memory), the failed write is counted and
// logged with its error, no partial file is left, /readyz says why it is not ready; once
// space is back the next asset is written.
TEST(Faults, FullDiskServesFromMemoryCountsTheFailureAndLeavesNoPartialFile) {
    Tmpfs t("4m");
    ASSERT_TRUE(t.mounted) << t.error;
    Daemon d(t.path, {"--no-supervise"});
    // Fill the tmpfs to the last page.
    const std::string filler = t.path + "/filler";
    {
        std::ofstream f(filler, std::ios::binary);
        const std::string block(4096, 'f');
        for (int i = 0; i < 100000 && f.write(block.data(), block.size()) && f.flush(); ++i) {
        }
    }
    {
        std::ofstream f(filler, std::ios::binary | std::ios::app);
        f.write("x", 1);
        f.flush();
        ASSERT_FALSE(f.good()) << "the tmpfs is not full";
    }
    auto ready = d.client()->Get("/readyz");
    ASSERT_TRUE(ready);
    EXPECT_EQ(ready->status, 503) << ready->body;
    EXPECT_NE(ready->body.find(t.path), std::string::npos) << ready->body;
    EXPECT_NE(ready->body.find("No space left on device"), std::string::npos) << ready->body;

    const json spec = two_branch(0, 0.05);
    auto r = post_glb(d, spec);
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    const std::string key = r->get_header_value("X-Cambium-Key");
    EXPECT_EQ(std::to_string(r->body.size()), r->get_header_value("X-Cambium-Bytes"));
    EXPECT_GE(metric_of(d, "cambium_cache_disk_write_errors_total"), 1);
    EXPECT_NE(d.log().find("No space left on device"), std::string::npos) << d.log();
    const Scan s = scan(t.path);
    EXPECT_TRUE(s.tmp.empty()) << s.tmp[0];
    EXPECT_TRUE(s.cbm.empty()) << s.cbm[0];
    auto a = get_identity(d, key);
    ASSERT_TRUE(a);
    EXPECT_EQ(a->status, 200);
    EXPECT_EQ(sha(a->body), sha(r->body));
    // A mesh with levels of detail and a thumbnail: answered too (from memory).
    json with_lod = two_branch(3, 0.05);
    with_lod["lod"] = json::array({{{"ratio", 0.5}}});
    auto rl = post_glb(d, with_lod);
    ASSERT_TRUE(rl);
    EXPECT_EQ(rl->status, 200) << rl->body;
    // A batch cannot be persisted: 507 (problem+json), nothing left of it in the folder.
    const json forest = {{"trees", json::array({{{"spec", two_branch(5, 0.08)}}})}};
    auto b = d.client()->Post("/v1/batches", forest.dump(), "application/json");
    ASSERT_TRUE(b);
    EXPECT_EQ(b->status, 507) << b->body;
    EXPECT_EQ(b->get_header_value("Content-Type"), "application/problem+json");
    EXPECT_EQ(json::parse(b->body)["type"], "https://cambium.dev/problems/insufficient-storage") << b->body;
    for (const auto& f : fs::directory_iterator(t.path + "/operations")) ADD_FAILURE() << "left behind: " << f.path();

    // Space again: ready, and the next asset is on disk, whole.
    fs::remove(filler);
    ASSERT_TRUE(eventually([&] {
        auto x = d.client()->Get("/readyz");
        return x && x->status == 200;
    }));
    auto r2 = post_glb(d, two_branch(7, 0.05));
    ASSERT_TRUE(r2);
    ASSERT_EQ(r2->status, 200);
    const std::string key2 = r2->get_header_value("X-Cambium-Key");
    const CacheFile c = parse_cbm(t.path + "/" + key2.substr(0, 2) + "/" + key2 + ".cbm");
    ASSERT_TRUE(c.parsed);
    EXPECT_TRUE(c.whole);
    EXPECT_EQ(c.header_sha, sha(r2->body));
    EXPECT_EQ(sha(c.payload), c.header_sha);
    if (c.has_gzip) {
        EXPECT_EQ(sha(c.gzip), c.gzip_sha);
    }
    b = d.client()->Post("/v1/batches", forest.dump(), "application/json");
    ASSERT_TRUE(b);
    EXPECT_EQ(b->status, 202) << b->body;
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// A cache folder that turns read-only: /readyz 503 naming the folder and the reason,
// /healthz still 200, computes still answered; writable again: ready again.
TEST(Faults, ReadOnlyCacheFolderFailsReadyzWithTheReason) {
    Tmpfs t("16m");
    ASSERT_TRUE(t.mounted) << t.error;
    Daemon d(t.path);
    ASSERT_TRUE(t.remount("ro")) << "mount -o remount,ro failed";
    auto ready = d.client()->Get("/readyz");
    ASSERT_TRUE(ready);
    EXPECT_EQ(ready->status, 503) << ready->body;
    EXPECT_EQ(ready->get_header_value("Content-Type"), "application/problem+json");
    const json j = json::parse(ready->body, nullptr, false);
    ASSERT_TRUE(j.is_object()) << ready->body;
    EXPECT_EQ(j["checks"]["cache_writable"], false) << ready->body;
    const std::string detail = j.value("detail", "");
    EXPECT_NE(detail.find(t.path), std::string::npos) << detail;
    EXPECT_NE(detail.find("Read-only file system"), std::string::npos) << detail;
    EXPECT_EQ(d.client()->Get("/healthz")->status, 200);
    auto r = post_glb(d, two_branch(0, 0.1));
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200) << r->body;
    EXPECT_GE(metric_of(d, "cambium_cache_disk_write_errors_total"), 1);
    ASSERT_TRUE(t.remount("rw"));
    ASSERT_TRUE(eventually([&] {
        auto x = d.client()->Get("/readyz");
        return x && x->status == 200;
    }));
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// A compute that never returns (CAMBIUM_FAULT=hang-kernel): 504 at the budget, then the
// watchdog ends the serving process at budget + grace and the supervisor starts a fresh
// one; the cache made before is intact and the same compute now succeeds.
TEST(Faults, HungKernelIsEndedByTheWatchdogAndTheSupervisorRestartsTheService) {
    TempDir dir;
    std::map<std::string, std::string> before;
    {
        Daemon d(dir.path());
        auto r = post_glb(d, two_branch(0, 0.08));
        ASSERT_TRUE(r && r->status == 200);
        before[r->get_header_value("X-Cambium-Key")] = sha(r->body);
        EXPECT_EQ(d.stop(), 0);
    }
    Daemon d(dir.path(), {"--time-budget", "3s", "--watchdog-grace", "1s"}, {"CAMBIUM_FAULT=hang-kernel"});
    const pid_t child = serving_pid(d.pid());
    auto r = post_glb(d, two_branch(9, 0.08));
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 504) << r->body;
    ASSERT_TRUE(eventually([&] { return restarts(d, "watchdog") == 1; })) << d.log();
    EXPECT_TRUE(process_gone(child));
    EXPECT_EQ(d.client()->Get("/healthz")->status, 200);
    ASSERT_TRUE(eventually([&] {
        auto x = d.client()->Get("/readyz");
        return x && x->status == 200;
    }));
    auto again = post_glb(d, two_branch(9, 0.08));
    ASSERT_TRUE(again);
    EXPECT_EQ(again->status, 200) << again->body;
    EXPECT_EQ(again->get_header_value("X-Cambium-Cache"), "miss");
    expect_cache_intact(dir.path(), d, before);
    EXPECT_NE(d.log().find("watchdog"), std::string::npos) << d.log();
    EXPECT_EQ(restarts(d, "crash"), 0);
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// A compute that crashes the process (CAMBIUM_FAULT=crash-kernel: SIGSEGV): the request
// gets no answer, the supervisor restarts the serving process, the next one succeeds.
TEST(Faults, CrashingKernelIsRestartedByTheSupervisor) {
    TempDir dir;
    Daemon d(dir.path(), {}, {"CAMBIUM_FAULT=crash-kernel"});
    auto r = post_glb(d, two_branch(0, 0.08));
    EXPECT_FALSE(r && r->status == 200);
    ASSERT_TRUE(eventually([&] { return restarts(d, "crash") == 1; })) << d.log();
    EXPECT_EQ(d.client()->Get("/healthz")->status, 200);
    ASSERT_TRUE(eventually([&] {
        auto x = d.client()->Get("/readyz");
        return x && x->status == 200;
    }));
    auto again = post_glb(d, two_branch(0, 0.08));
    ASSERT_TRUE(again);
    ASSERT_EQ(again->status, 200) << again->body;
    expect_cache_intact(dir.path(), d, {{again->get_header_value("X-Cambium-Key"), sha(again->body)}});
    EXPECT_NE(d.log().find("signal 11"), std::string::npos) << d.log();
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// A serving process that stops heartbeating (CAMBIUM_FAULT=stall-heartbeat) is SIGKILLed
// by the supervisor after --heartbeat-timeout and replaced.
TEST(Faults, SilentServingProcessIsKilledAndReplaced) {
    TempDir dir;
    Daemon d(dir.path(), {"--heartbeat-timeout", "2s"}, {"CAMBIUM_FAULT=stall-heartbeat"}, false);
    ASSERT_TRUE(eventually([&] { return restarts(d, "heartbeat") >= 1; })) << d.log();
    ASSERT_TRUE(eventually([&] {
        auto x = d.client()->Get("/readyz");
        return x && x->status == 200;
    }));
    auto r = post_glb(d, two_branch(0, 0.1));
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200);
    EXPECT_NE(d.log().find("no heartbeat"), std::string::npos) << d.log();
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// A batch whose serving process is killed mid-way resumes in the restarted one.
TEST(Faults, BatchResumesAfterTheServingProcessIsKilled) {
    TempDir dir;
    Daemon d(dir.path(), {"--debug-compute-delay-ms", "400"});
    json trees = json::array();
    for (int i = 0; i < 5; ++i) trees.push_back({{"spec", two_branch(0.1 * i, 0.08)}, {"position", {4 * i, 0, 0}}});
    auto p = d.client()->Post("/v1/batches", json{{"trees", trees}}.dump(), "application/json");
    ASSERT_TRUE(p && p->status == 202);
    const std::string id = json::parse(p->body)["name"].get<std::string>().substr(11);
    auto op = [&] {
        auto r = d.client()->Get(("/v1/operations/" + id).c_str());
        return r && r->status == 200 ? json::parse(r->body) : json();
    };
    ASSERT_TRUE(eventually([&] {
        const json o = op();
        return o.is_object() && o["metadata"]["progress"]["done"].get<int>() >= 1;
    }));
    const json mid = op();
    ASSERT_FALSE(mid["done"].get<bool>()) << "the batch finished before the kill";
    ::kill(serving_pid(d.pid()), SIGKILL);
    ASSERT_TRUE(eventually([&] { return restarts(d, "crash") == 1; })) << d.log();
    json done;
    ASSERT_TRUE(eventually([&] {
        done = op();
        return done.is_object() && done["done"].get<bool>();
    })) << d.log();
    EXPECT_EQ(done["metadata"]["state"], "SUCCEEDED") << done.dump();
    EXPECT_EQ(metric_of(d, "cambium_batch_operations_total{outcome=\"resumed\"}"), 1);
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// SIGKILL of the supervisor takes the serving process with it: no orphan holds the port.
TEST(Faults, SigkillOfTheSupervisorLeavesNoOrphan) {
    TempDir dir;
    Daemon d(dir.path());
    const pid_t child = serving_pid(d.pid());
    ASSERT_GT(child, 0);
    const int port = d.port();
    d.stop(SIGKILL);
    ASSERT_TRUE(eventually([&] { return process_gone(child); }, 30));
    EXPECT_TRUE(eventually([&] { return raw_exchange(port, "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n", 200).empty(); }, 30));
}

}  // namespace

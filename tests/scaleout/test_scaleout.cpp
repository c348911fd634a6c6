// Scale-out with real processes on 127.0.0.1, started by the tests themselves: cambiumd
// replicas with --redis, redis-server (Debian), nginx (Debian) in front with
// deploy/nginx/cambium.conf, and Prometheus (Debian) scraping every replica. A mesh
// made through replica A is a hit on B; concurrent identical requests on two replicas
// compute once; Redis stopped (or never there) and everything is still served; nginx
// spreads requests over the replicas and enforces its limits; Prometheus sees every
// replica up. No wall-clock bounds: waits poll for a state.
#include <gtest/gtest.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <future>
#include <thread>

#include "../http/daemon.hpp"

extern char** environ;

using nlohmann::json;
using namespace cambium::test;

namespace {

namespace fs = std::filesystem;

int free_port() {
    const int s = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = 0;
    ::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a);
    socklen_t len = sizeof a;
    ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &len);
    const int port = ntohs(a.sin_port);
    ::close(s);
    return port;
}

bool tcp_open(int port) {
    const int s = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(uint16_t(port));
    const bool ok = ::connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
    ::close(s);
    return ok;
}

template <class P>
bool eventually(P pred, int seconds = 60) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
    while (std::chrono::steady_clock::now() < until) {
        if (pred()) return true;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return false;
}

// A child process (stdout and stderr to `log`), killed with SIGKILL when destroyed.
class Proc {
public:
    Proc(std::vector<std::string> argv, const std::string& log) : log_(log) {
        pid_ = ::fork();
        if (pid_ == 0) {
            ::prctl(PR_SET_PDEATHSIG, SIGKILL);
            const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
            ::dup2(fd, 1);
            ::dup2(fd, 2);
            std::vector<char*> a;
            for (auto& s : argv) a.push_back(const_cast<char*>(s.c_str()));
            a.push_back(nullptr);
            ::execvp(a[0], a.data());
            ::_exit(127);
        }
    }
    ~Proc() { stop(SIGKILL); }
    void stop(int sig) {
        if (pid_ <= 0) return;
        ::kill(pid_, sig);
        int st = 0;
        ::waitpid(pid_, &st, 0);
        pid_ = -1;
    }
    std::string log() const { return read_text(log_); }

private:
    pid_t pid_ = -1;
    std::string log_;
};

bool have(const char* tool) { return std::system((std::string("command -v ") + tool + " > /dev/null 2>&1").c_str()) == 0; }

class Redis {
public:
    explicit Redis(const std::string& dir, int port = 0, std::vector<std::string> extra = {})
        : port_(port ? port : free_port()) {
        std::vector<std::string> argv{"redis-server", "--port", std::to_string(port_), "--bind", "127.0.0.1", "--save", "",
                                      "--appendonly", "no", "--maxmemory", "256mb", "--maxmemory-policy", "allkeys-lru",
                                      "--dir", dir};
        argv.insert(argv.end(), extra.begin(), extra.end());
        proc_ = std::make_unique<Proc>(argv, dir + "/redis-" + std::to_string(port_) + ".log");
        if (!eventually([&] { return tcp_open(port_); }, 30)) ADD_FAILURE() << "redis-server did not start: " << proc_->log();
    }
    void stop() { proc_->stop(SIGKILL); }
    int port() const { return port_; }
    std::string url() const { return "redis://127.0.0.1:" + std::to_string(port_); }

private:
    int port_;
    std::unique_ptr<Proc> proc_;
};

double computes(const Daemon& d) { return metric_of(d, "cambium_cache_computes_total"); }

json post_mesh(const Daemon& d, const json& spec, int* status = nullptr) {
    auto r = d.client()->Post("/v1/meshes", spec.dump(), "application/json");
    if (!r) {
        ADD_FAILURE() << httplib::to_string(r.error());
        return json();
    }
    if (status) *status = r->status;
    else EXPECT_EQ(r->status, 200) << r->body;
    return json::parse(r->body, nullptr, false);
}

}  // namespace

TEST(Scaleout, AMeshMadeOnAIsAHitOnBAndItsAssetIsServedByB) {
    if (!have("redis-server")) GTEST_SKIP() << "redis-server not installed (deploy/install-deps.sh installs it)";
    TempDir dir, ca, cb;
    Redis redis(dir.path());
    Daemon a(ca.path(), {"--redis", redis.url(), "--replica", "a"});
    Daemon b(cb.path(), {"--redis", redis.url(), "--replica", "b"});
    const json first = post_mesh(a, two_branch(0, 0.05));
    EXPECT_EQ(first["cache"], "miss");
    const json second = post_mesh(b, two_branch(0, 0.05));
    EXPECT_EQ(second["cache"], "hit");
    EXPECT_EQ(second["key"], first["key"]);
    EXPECT_EQ(computes(b), 0);
    EXPECT_EQ(metric_of(b, "cambium_cache_remote_hits_total"), 1);
    // an asset B never made is served by B from the shared tier, byte for byte
    const json other = post_mesh(a, two_branch(1, 0.05));
    auto ga = a.client()->Get(other["asset"].get<std::string>().c_str());
    auto gb = b.client()->Get(other["asset"].get<std::string>().c_str());
    ASSERT_TRUE(ga && gb);
    EXPECT_EQ(gb->status, 200);
    EXPECT_EQ(gb->body, ga->body);
    EXPECT_EQ(metric_of(b, "cambium_redis_up"), 1);
    EXPECT_GE(metric_of(a, "cambium_redis_blobs_total{op=\"put\"}"), 2);
    auto ready = b.client()->Get("/readyz");
    EXPECT_EQ(json::parse(ready->body)["checks"]["shared_cache"], "up");
}

TEST(Scaleout, ConcurrentIdenticalRequestsOnTwoReplicasComputeOnce) {
    if (!have("redis-server")) GTEST_SKIP() << "redis-server not installed";
    TempDir dir, ca, cb;
    Redis redis(dir.path());
    Daemon a(ca.path(), {"--redis", redis.url(), "--replica", "a", "--debug-compute-delay-ms", "1500"});
    Daemon b(cb.path(), {"--redis", redis.url(), "--replica", "b", "--debug-compute-delay-ms", "1500"});
    const json spec = two_branch(0.3, 0.05);
    auto fa = std::async(std::launch::async, [&] { return post_mesh(a, spec); });
    auto fb = std::async(std::launch::async, [&] { return post_mesh(b, spec); });
    const json ra = fa.get(), rb = fb.get();
    EXPECT_EQ(ra["key"], rb["key"]);
    EXPECT_EQ(computes(a) + computes(b), 1) << "a computed " << computes(a) << ", b " << computes(b);
    EXPECT_EQ(metric_of(a, "cambium_cache_remote_waits_total") + metric_of(b, "cambium_cache_remote_waits_total"), 1);
    EXPECT_EQ(metric_of(a, "cambium_redis_leases_total{outcome=\"taken\"}") +
                  metric_of(b, "cambium_redis_leases_total{outcome=\"taken\"}"),
              1);
    auto ga = a.client()->Get(ra["asset"].get<std::string>().c_str());
    auto gb = b.client()->Get(rb["asset"].get<std::string>().c_str());
    EXPECT_EQ(ga->body, gb->body);
}

// Redis killed: every request that can be computed locally is still answered (hits from
// the local tiers, misses computed), the failure is counted and readiness stays green;
// Redis back on the same port: the tier is used again after the backoff.
TEST(Scaleout, RedisDownEverythingStillServedThenBack) {
    if (!have("redis-server")) GTEST_SKIP() << "redis-server not installed";
    TempDir dir, ca;
    auto redis = std::make_unique<Redis>(dir.path());
    const int port = redis->port();
    Daemon a(ca.path(), {"--redis", redis->url(), "--redis-timeout", "0.5s"});
    const json before = post_mesh(a, two_branch(0, 0.06));
    redis->stop();
    EXPECT_EQ(post_mesh(a, two_branch(0, 0.06))["cache"], "hit");  // local memory tier
    for (int i = 1; i <= 3; ++i) {
        const json m = post_mesh(a, two_branch(0.2 * i, 0.06));
        EXPECT_EQ(m["cache"], "miss");
        EXPECT_GT(m["triangles"].get<int>(), 0);
    }
    EXPECT_EQ(a.client()->Get(before["asset"].get<std::string>().c_str())->status, 200);
    EXPECT_GE(metric_of(a, "cambium_redis_failures_total"), 1);
    EXPECT_EQ(metric_of(a, "cambium_redis_up"), 0);
    auto ready = a.client()->Get("/readyz");
    EXPECT_EQ(ready->status, 200);
    EXPECT_EQ(json::parse(ready->body)["checks"]["shared_cache"], "down");
    EXPECT_NE(a.log().find("unavailable"), std::string::npos) << a.log();
    // back
    redis = std::make_unique<Redis>(dir.path(), port);
    int n = 0;
    EXPECT_TRUE(eventually([&] {
        post_mesh(a, two_branch(1 + 0.01 * ++n, 0.06));  // a new tree each time: a miss asks Redis
        return metric_of(a, "cambium_redis_up") == 1 && metric_of(a, "cambium_redis_blobs_total{op=\"put\"}") >= 2;
    })) << a.log();
    EXPECT_NE(a.log().find("available again"), std::string::npos) << a.log();
}

// deploy/nginx/cambium.conf in front of two replicas: requests are spread over both,
// assets come through (one range at most), and the body limit is the front's.
TEST(Scaleout, NginxInFrontSpreadsRequestsAndEnforcesItsLimits) {
    if (!have("nginx")) GTEST_SKIP() << "nginx not installed";
    if (!have("redis-server")) GTEST_SKIP() << "redis-server not installed";
    TempDir dir, ca, cb;
    Redis redis(dir.path());
    Daemon a(ca.path(), {"--redis", redis.url()});
    Daemon b(cb.path(), {"--redis", redis.url()});
    const int port = free_port();
    const std::string ng = dir.path() + "/nginx";
    fs::create_directories(ng + "/logs");
    std::ofstream(ng + "/upstream.conf") << "upstream cambium {\n    least_conn;\n    server 127.0.0.1:" << a.port()
                                         << ";\n    server 127.0.0.1:" << b.port() << ";\n    keepalive 8;\n}\n";
    std::string site = read_text(source_file("deploy/nginx/cambium.conf"));
    const size_t at = site.find("listen 8080;");
    ASSERT_NE(at, std::string::npos);
    site.replace(at, 12, "listen 127.0.0.1:" + std::to_string(port) + ";");
    std::ofstream(ng + "/site.conf") << site;
    std::ofstream(ng + "/nginx.conf") << "daemon off;\nmaster_process on;\nworker_processes 1;\npid " << ng
                                      << "/nginx.pid;\nerror_log " << ng << "/logs/error.log;\nevents { worker_connections 256; }\n"
                                      << "http {\n access_log " << ng << "/logs/access.log;\n client_body_temp_path " << ng
                                      << "/body;\n proxy_temp_path " << ng << "/proxy;\n fastcgi_temp_path " << ng
                                      << "/fcgi;\n uwsgi_temp_path " << ng << "/uwsgi;\n scgi_temp_path " << ng
                                      << "/scgi;\n include " << ng << "/upstream.conf;\n include " << ng << "/site.conf;\n}\n";
    Proc nginx({"nginx", "-p", ng, "-e", ng + "/logs/error.log", "-c", ng + "/nginx.conf"}, ng + "/logs/stdout.log");
    ASSERT_TRUE(eventually([&] { return tcp_open(port); }, 30)) << read_text(ng + "/logs/error.log");
    httplib::Client front("127.0.0.1", port);
    front.set_read_timeout(120);
    for (int i = 0; i < 8; ++i) {
        auto r = front.Post("/v1/meshes", two_branch(0.1 * i, 0.08).dump(), "application/json");
        ASSERT_TRUE(r) << httplib::to_string(r.error());
        EXPECT_EQ(r->status, 200) << r->body;
    }
    const double na = metric_of(a, "cambium_http_requests_total{route=\"/v1/meshes\",status=\"200\"}"),
                 nb = metric_of(b, "cambium_http_requests_total{route=\"/v1/meshes\",status=\"200\"}");
    EXPECT_EQ(std::max(na, 0.0) + std::max(nb, 0.0), 8);
    EXPECT_GT(na, 0) << "replica a got nothing";
    EXPECT_GT(nb, 0) << "replica b got nothing";
    // an asset through the front, whole, one range, and several ranges (whole again)
    auto m = front.Post("/v1/meshes", two_branch(0, 0.08).dump(), "application/json");
    const std::string asset = json::parse(m->body)["asset"];
    auto whole = front.Get(asset.c_str());
    ASSERT_EQ(whole->status, 200);
    auto one = front.Get(asset.c_str(), {{"Range", "bytes=0-99"}});
    EXPECT_EQ(one->status, 206);
    EXPECT_EQ(one->body, whole->body.substr(0, 100));
    auto many = front.Get(asset.c_str(), {{"Range", "bytes=0-9,20-29,40-49"}});
    EXPECT_EQ(many->status, 200);
    EXPECT_EQ(many->body.size(), whole->body.size());
    // the body limit is enforced by the front (64 MiB): a 65 MiB body never reaches a replica
    auto big = front.Post("/v1/meshes", std::string(65u << 20, ' '), "application/json");
    ASSERT_TRUE(big);
    EXPECT_EQ(big->status, 413);
    // per-replica metrics are not exposed through the front
    EXPECT_EQ(front.Get("/metrics")->status, 404);
    EXPECT_EQ(front.Get("/healthz")->status, 200);
}

// Prometheus (Debian) with a test configuration scrapes every replica's /metrics.
TEST(Scaleout, PrometheusScrapesEveryReplica) {
    if (!have("prometheus")) GTEST_SKIP() << "prometheus not installed";
    TempDir dir, ca, cb;
    Daemon a(ca.path());
    Daemon b(cb.path());
    const int port = free_port();
    std::ofstream(dir.path() + "/prometheus.yml")
        << "global:\n  scrape_interval: 1s\n  scrape_timeout: 1s\nscrape_configs:\n  - job_name: cambiumd\n"
        << "    static_configs:\n      - targets: ['127.0.0.1:" << a.port() << "', '127.0.0.1:" << b.port() << "']\n";
    Proc prom({"prometheus", "--config.file=" + dir.path() + "/prometheus.yml", "--storage.tsdb.path=" + dir.path() + "/tsdb",
               "--web.listen-address=127.0.0.1:" + std::to_string(port)},
              dir.path() + "/prometheus.log");
    ASSERT_TRUE(eventually([&] { return tcp_open(port); }, 60)) << prom.log();
    httplib::Client p("127.0.0.1", port);
    std::string targets;
    EXPECT_TRUE(eventually(
        [&] {
            auto r = p.Get("/api/v1/targets");
            if (!r || r->status != 200) return false;
            targets = r->body;
            const json j = json::parse(r->body, nullptr, false);
            if (j.is_discarded()) return false;
            int up = 0;
            for (const auto& t : j["data"]["activeTargets"]) up += t["health"] == "up";
            return up == 2;
        },
        90))
        << targets << prom.log();
    // and the series arrive: the ready gauge of both replicas
    std::string q;
    EXPECT_TRUE(eventually(
        [&] {
            auto r = p.Get("/api/v1/query?query=sum(cambium_ready)");
            if (!r || r->status != 200) return false;
            q = r->body;
            const json j = json::parse(r->body, nullptr, false);
            return !j.is_discarded() && !j["data"]["result"].empty() && j["data"]["result"][0]["value"][1] == "2";
        },
        60))
        << q;
}

// A batch submitted to A is answered by B and made by both (Redis Streams consumer
// group); kill -9 of B while it makes a tree: A takes B's item over once it is idle
// (XAUTOCLAIM) and the batch completes.
TEST(Scaleout, ABatchSpreadsOverReplicasAndSurvivesKillNineOfOne) {
    if (!have("redis-server")) GTEST_SKIP() << "redis-server not installed";
    TempDir dir, ca, cb;
    Redis redis(dir.path());
    const std::vector<std::string> common = {"--redis", redis.url(), "--debug-compute-delay-ms", "1200",
                                             "--batch-claim-idle", "2s"};
    auto args = [&](const char* name) {
        std::vector<std::string> v = common;
        v.insert(v.end(), {"--replica", name});
        return v;
    };
    Daemon a(ca.path(), args("a"));
    auto b = std::make_unique<Daemon>(cb.path(), args("b"));
    json trees = json::array();
    for (int i = 0; i < 6; ++i) trees.push_back({{"spec", two_branch(0.1 * i, 0.07)}, {"position", {4 * i, 0, 0}}});
    auto r = a.client()->Post("/v1/batches", json{{"trees", trees}}.dump(), "application/json");
    ASSERT_TRUE(r && r->status == 202) << (r ? r->body : "");
    const std::string id = json::parse(r->body)["name"].get<std::string>().substr(11);
    // B answers the operation too
    auto on_b = b->client()->Get(("/v1/operations/" + id).c_str());
    ASSERT_TRUE(on_b && on_b->status == 200) << (on_b ? on_b->body : "");
    EXPECT_TRUE(json::parse(on_b->body)["metadata"]["shared"].get<bool>());
    // wait until B is in the middle of a tree, then kill it
    ASSERT_TRUE(eventually([&] {
        return metric_of(*b, "cambium_batch_stream_items_total{event=\"taken\"}") >
               metric_of(*b, "cambium_batch_stream_items_total{event=\"done\"}");
    })) << b->log();
    const double b_done = metric_of(*b, "cambium_batch_stream_items_total{event=\"done\"}");
    b->stop(SIGKILL);
    b.reset();
    json op;
    ASSERT_TRUE(eventually(
        [&] {
            auto g = a.client()->Get(("/v1/operations/" + id).c_str());
            if (!g || g->status != 200) return false;
            op = json::parse(g->body);
            return op["done"].get<bool>();
        },
        120))
        << op.dump() << a.log();
    EXPECT_EQ(op["metadata"]["state"], "SUCCEEDED") << op.dump();
    EXPECT_EQ(op["metadata"]["progress"]["done"], 6);
    EXPECT_EQ(op["metadata"]["computed"], 6);
    EXPECT_GE(metric_of(a, "cambium_batch_stream_items_total{event=\"reclaimed\"}"), 1) << "A took nothing over";
    EXPECT_EQ(metric_of(a, "cambium_batch_stream_items_total{event=\"done\"}") + b_done, 6);
    // The shared operation counts in the replicas' operation counters like a local one:
    // submitted on A (which took the POST) and ended on A (B is gone).
    EXPECT_EQ(metric_of(a, "cambium_batch_operations_total{outcome=\"submitted\"}"), 1);
    EXPECT_EQ(metric_of(a, "cambium_batch_operations_total{outcome=\"succeeded\"}"), 1);
    EXPECT_EQ(metric_of(a, "cambium_batch_instances_total"), 6);
    const json& devices = op["metadata"]["devices"];
    bool by_a = false;
    for (const auto& [k, v] : devices.items()) by_a |= k.rfind("a/", 0) == 0;
    EXPECT_TRUE(by_a) << devices;
    auto scene = a.client()->Get(op["response"]["scene"].get<std::string>().c_str());
    ASSERT_TRUE(scene);
    EXPECT_EQ(scene->status, 200);
}

// A blob altered in Redis is detected (size and SHA-256), deleted and never served: the
// replica that finds it recomputes. A bad --redis URL stops cambiumd at start with a message.
TEST(Scaleout, ACorruptBlobInRedisIsNeverServedAndBadUrlsAreRefused) {
    if (!have("redis-server") || !have("redis-cli")) GTEST_SKIP() << "redis-server not installed";
    TempDir dir, ca, cb;
    Redis redis(dir.path());
    Daemon a(ca.path(), {"--redis", redis.url()});
    json spec = two_branch(0.4, 0.06);
    spec["mesh"]["max_error"] = 0;  // the uniform mesh: a blob well past the flipped bytes at 400
    const json m = post_mesh(a, spec);
    const std::string key = m["key"];
    ASSERT_GT(m["bytes"].get<size_t>(), 1000u);
    const std::string cli = "redis-cli -p " + std::to_string(redis.port()) + " ";
    // flip the blob: same length, different bytes
    ASSERT_EQ(std::system((cli + "SETRANGE cambium:blob:" + key + " 400 XXXXXXXX > /dev/null").c_str()), 0);
    Daemon b(cb.path(), {"--redis", redis.url()});
    const json again = post_mesh(b, spec);
    EXPECT_EQ(again["cache"], "miss");
    EXPECT_EQ(computes(b), 1);
    EXPECT_EQ(metric_of(b, "cambium_redis_blobs_total{op=\"corrupt\"}"), 1);
    auto ga = a.client()->Get(m["asset"].get<std::string>().c_str());
    auto gb = b.client()->Get(m["asset"].get<std::string>().c_str());
    EXPECT_EQ(ga->body, gb->body);  // the recomputed asset is the same bytes
    for (const char* url : {"redis://", "http://127.0.0.1:6379", "redis://h:0", "redis://u:p@h:6379", "redis://h:6379/x"}) {
        const std::string cmd = built("server/cambiumd/cambiumd") + " --listen 127.0.0.1:0 --cache-dir " + dir.path() +
                                "/bad --redis '" + url + "' > " + dir.path() + "/bad.log 2>&1";
        const int rc = std::system(cmd.c_str());
        EXPECT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) != 0) << url;
        EXPECT_NE(read_text(dir.path() + "/bad.log").find("redis"), std::string::npos) << url << ": " << read_text(dir.path() + "/bad.log");
    }
}

// A blob is accepted only for the key it was written for, and with --redis-secret-file
// only when signed with the secret: whoever can write to Redis cannot make a replica
// serve chosen bytes for a key (the review's finding). A blob copied over another key's,
// and one written by a replica without the secret, are both refused (counted corrupt,
// deleted, recomputed); replicas sharing the secret share the cache as before.
TEST(Scaleout, ABlobIsServedOnlyForItsOwnKeyAndOnlyWhenSigned) {
    if (!have("redis-server") || !have("redis-cli")) GTEST_SKIP() << "redis-server not installed";
    TempDir dir, ca, cb, cc;
    Redis redis(dir.path());
    const std::string secret = dir.path() + "/secret";
    std::ofstream(secret) << "0123456789abcdef-shared-secret\n";
    Daemon a(ca.path(), {"--redis", redis.url(), "--redis-secret-file", secret});
    const json s1 = two_branch(0.4, 0.08), s2 = two_branch(0.7, 0.08), s3 = two_branch(1.0, 0.08);
    const json m1 = post_mesh(a, s1), m2 = post_mesh(a, s2);
    const std::string cli = "redis-cli -p " + std::to_string(redis.port()) + " ";
    ASSERT_EQ(std::system((cli + "COPY cambium:blob:" + m1["key"].get<std::string>() + " cambium:blob:" +
                           m2["key"].get<std::string>() + " REPLACE > /dev/null")
                              .c_str()),
              0);
    // An unsigned blob for s3, written by a replica that has no secret.
    {
        Daemon c(cc.path(), {"--redis", redis.url()});
        post_mesh(c, s3);
    }
    Daemon b(cb.path(), {"--redis", redis.url(), "--redis-secret-file", secret});
    const json h1 = post_mesh(b, s1);  // signed and in its place: shared
    EXPECT_EQ(h1["cache"], "hit");
    EXPECT_EQ(metric_of(b, "cambium_redis_blobs_total{op=\"corrupt\"}"), 0);
    const json h2 = post_mesh(b, s2);  // the copy of s1's blob under s2's key: refused
    EXPECT_EQ(h2["cache"], "miss");
    EXPECT_EQ(metric_of(b, "cambium_redis_blobs_total{op=\"corrupt\"}"), 1);
    const json h3 = post_mesh(b, s3);  // unsigned: refused
    EXPECT_EQ(h3["cache"], "miss");
    EXPECT_EQ(metric_of(b, "cambium_redis_blobs_total{op=\"corrupt\"}"), 2);
    EXPECT_EQ(computes(b), 2);
    auto g1 = b.client()->Get(m1["asset"].get<std::string>().c_str());
    auto g2 = b.client()->Get(m2["asset"].get<std::string>().c_str());
    ASSERT_TRUE(g1 && g2);
    EXPECT_NE(g1->body, g2->body);
    EXPECT_EQ(g2->body, a.client()->Get(m2["asset"].get<std::string>().c_str())->body);  // s2's own bytes
}

// A Redis that wants a password (requirepass, as deploy/k8s/redis.yaml sets it from a
// Secret): replicas given --redis-password-file share it; without the password, or with
// a wrong one, Redis is down for them (local cache only), and a missing file stops
// cambiumd at start.
TEST(Scaleout, RedisWithAPasswordFromAFile) {
    if (!have("redis-server")) GTEST_SKIP() << "redis-server not installed";
    TempDir dir, ca, cb, cc, cd;
    Redis redis(dir.path(), 0, {"--requirepass", "s3cret-Pa55"});
    {
        std::ofstream(dir.path() + "/password") << "s3cret-Pa55\n";
        std::ofstream(dir.path() + "/wrong") << "not-it\n";
    }
    Daemon a(ca.path(), {"--redis", redis.url(), "--redis-password-file", dir.path() + "/password"});
    Daemon b(cb.path(), {"--redis", redis.url()}, {"CAMBIUM_REDIS_PASSWORD_FILE=" + dir.path() + "/password"});
    const json first = post_mesh(a, two_branch(0, 0.05));
    EXPECT_EQ(first["cache"], "miss");
    const json second = post_mesh(b, two_branch(0, 0.05));
    EXPECT_EQ(second["cache"], "hit") << "B did not find A's mesh in Redis";
    EXPECT_EQ(metric_of(b, "cambium_redis_up"), 1);
    EXPECT_EQ(json::parse(b.client()->Get("/readyz")->body)["checks"]["shared_cache"], "up");

    Daemon none(cc.path(), {"--redis", redis.url()});
    Daemon wrong(cd.path(), {"--redis", redis.url(), "--redis-password-file", dir.path() + "/wrong"});
    for (const Daemon* d : {&none, &wrong}) {
        const json m = post_mesh(*d, two_branch(0, 0.05));
        EXPECT_EQ(m["cache"], "miss");  // served, but not from the shared tier
        EXPECT_EQ(metric_of(*d, "cambium_cache_remote_hits_total"), 0);
    }
    EXPECT_NE(wrong.log().find("AUTH failed"), std::string::npos) << wrong.log();
    EXPECT_EQ(wrong.log().find("not-it"), std::string::npos) << "the password is logged";

    const std::string cmd = built("server/cambiumd/cambiumd") + " --listen 127.0.0.1:0 --cache-dir " + dir.path() +
                            "/bad --redis " + redis.url() + " --redis-password-file " + dir.path() + "/missing > " +
                            dir.path() + "/bad.log 2>&1";
    const int rc = std::system(cmd.c_str());
    EXPECT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) != 0);
    EXPECT_NE(read_text(dir.path() + "/bad.log").find("--redis-password-file"), std::string::npos)
        << read_text(dir.path() + "/bad.log");
}

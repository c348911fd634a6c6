// The hostile HTTP suite: a real cambiumd on 127.0.0.1 attacked the ways a public
// endpoint is (docs/http.md, "Limits"). One test per attack class. Each attack must get
// a 4xx application/problem+json answer (naming the JSON pointer where the fault is in
// the body) or a closed connection: never a 5xx, never a crash. After each, /healthz
// answers 200 and the daemon's resident memory (VmRSS) is within kRssBoundMiB of what
// it was before the attack; for the attacks that stream bytes (huge bodies, headers,
// lines) the peak sampled during the attack is bounded too: the server refuses before
// it allocates. The RSS figures are printed ("rss ...") for the record.
//
// Short limits on the daemon keep it fast: a 2 s header deadline, a 3 s request
// deadline, 1 MiB bodies, 32 KiB of headers, 8 connection threads. No wall-clock
// assertion: a slow attack is one the server must end before the client gives up
// (many times the deadline).
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <set>
#include <string>
#include <thread>

#include "../http/daemon.hpp"
#include "raw.hpp"

using nlohmann::json;
using namespace cambium::test;

namespace {

constexpr long kRssBoundMiB = 64;   // RSS after an attack <= RSS before + this
constexpr long kPeakBoundMiB = 96;  // streamed attacks: sampled peak <= before + this
const char* kJson = "application/json";

// Samples the daemon's RSS every few milliseconds while an attack runs.
class RssProbe {
public:
    RssProbe(pid_t pid, std::string name) : pid_(pid), name_(std::move(name)) {
        before_ = rss_kib(pid);
        peak_ = before_;
        thread_ = std::thread([this] {
            while (!stop_.load()) {
                const long r = rss_kib(pid_);
                if (r > peak_.load()) peak_ = r;
                std::this_thread::sleep_for(std::chrono::milliseconds(5));
            }
        });
    }
    ~RssProbe() { finish(); }
    // Stops sampling (once) and checks the bounds.
    void finish(bool check_peak = false) {
        if (!thread_.joinable()) return;
        stop_ = true;
        thread_.join();
        // Let freed memory settle: a few samples after the attack, the lowest counts.
        long after = rss_kib(pid_);
        for (int i = 0; i < 10; ++i) {
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
            after = std::min(after, rss_kib(pid_));
        }
        std::printf("rss %-34s before %7.1f MiB  peak %7.1f MiB  after %7.1f MiB\n", name_.c_str(), before_ / 1024.0,
                    peak_.load() / 1024.0, after / 1024.0);
        ASSERT_GT(before_, 0);
        EXPECT_LE(after, before_ + kRssBoundMiB * 1024) << name_;
        if (check_peak) {
            EXPECT_LE(peak_.load(), before_ + kPeakBoundMiB * 1024) << name_ << ": the server allocated before refusing";
        }
    }

private:
    pid_t pid_;
    std::string name_;
    long before_ = 0;
    std::atomic<long> peak_{0};
    std::atomic<bool> stop_{false};
    std::thread thread_;
};

json body_json(const std::string& s) {
    auto j = json::parse(s, nullptr, false);
    return j.is_discarded() ? json() : j;
}

// A 4xx RFC 9457 document: status (0: any 4xx), type slug and pointer when given.
void expect_problem_doc(int got_status, const std::string& content_type, const std::string& full_body, int status,
                        const char* type = nullptr, const char* pointer = nullptr) {
    const std::string body = full_body.substr(0, 400);
    if (status) EXPECT_EQ(got_status, status) << body;
    EXPECT_GE(got_status, 400) << body;
    if (status < 500) EXPECT_LT(got_status, 500) << body;  // 5xx only where the test expects one
    const json j = body_json(full_body);
    EXPECT_EQ(content_type, "application/problem+json") << body;
    ASSERT_TRUE(j.is_object()) << body;
    EXPECT_EQ(j.value("status", 0), got_status) << body;
    EXPECT_EQ(j.value("type", std::string()).rfind("https://cambium.dev/problems/", 0), 0u) << body;
    EXPECT_FALSE(j.value("detail", std::string()).empty()) << body;
    if (type) EXPECT_EQ(j.value("type", std::string()), std::string("https://cambium.dev/problems/") + type) << body;
    if (pointer) EXPECT_EQ(j.value("pointer", std::string("<none>")), pointer) << body;
}

void expect_problem(const httplib::Result& r, int status, const char* type = nullptr, const char* pointer = nullptr) {
    ASSERT_TRUE(r) << httplib::to_string(r.error());
    expect_problem_doc(r->status, r->get_header_value("Content-Type"), r->body, status, type, pointer);
}

// Raw bytes the server sent: either nothing (it closed) or a 4xx problem document.
void expect_problem_or_close(const RawConn& c, int status = 0, const char* type = nullptr) {
    EXPECT_TRUE(c.closed()) << "the connection is still open; got: " << c.received().substr(0, 300);
    if (c.received().empty()) return;
    const RawResponse r = parse_response(c.received());
    expect_problem_doc(r.status, r.header("content-type"), r.body, status, type);
}

httplib::Result post(const Daemon& d, const std::string& path, const std::string& body,
                     const char* type = kJson) {
    return d.client()->Post(path.c_str(), body, type);
}

void expect_alive(const Daemon& d) {
    auto c = d.client();
    c->set_read_timeout(20);
    auto h = c->Get("/healthz");
    ASSERT_TRUE(h) << "the daemon does not answer: " << httplib::to_string(h.error()) << "\n" << d.log();
    EXPECT_EQ(h->status, 200);
    ASSERT_EQ(::kill(d.pid(), 0), 0) << "the daemon is gone";
}

// /healthz answers while n slow clients (finished counts those done) are still
// connected, not only after they were cut off.
void expect_healthz_while_held(const Daemon& d, const std::atomic<int>& finished, int n) {
    auto c = d.client();
    c->set_read_timeout(25);
    c->set_connection_timeout(25);
    auto h = c->Get("/healthz");
    const int finished_then = finished.load();
    ASSERT_TRUE(h) << "/healthz starved: " << httplib::to_string(h.error());
    EXPECT_EQ(h->status, 200);
    EXPECT_LT(finished_then, n);
}

// No 5xx was ever answered (the daemon's own counters, every route but /readyz, which
// is 503 while the kernels build at start).
void expect_no_5xx(const Daemon& d) {
    auto m = d.client()->Get("/metrics");
    ASSERT_TRUE(m);
    std::istringstream ss(m->body);
    std::string line;
    while (std::getline(ss, line))
        if (line.rfind("cambium_http_requests_total{", 0) == 0 && line.find("/readyz") == std::string::npos) EXPECT_EQ(line.find("status=\"5"), std::string::npos) << line;
}

std::string request_head(const std::string& method, const std::string& path, const std::string& extra = {}) {
    return method + " " + path + " HTTP/1.1\r\nHost: x\r\n" + extra + "\r\n";
}

// One daemon for the suite (each test measures its own RSS delta on it).
class Hostile : public ::testing::Test {
protected:
    static void SetUpTestSuite() {
        dir_ = new TempDir;
        cache_ = dir_->path() + "/cache";
        std::filesystem::create_directories(cache_);
        daemon_ = new Daemon(cache_, {"--http-threads", "8", "--header-timeout", "2s", "--request-timeout", "3s",
                                      "--max-body-bytes", "1MiB", "--max-header-bytes", "32KiB", "--keep-alive-timeout",
                                      "2", "--max-internodes", "2000", "--max-points", "1000"});
    }
    static void TearDownTestSuite() {
        if (daemon_) {
            expect_no_5xx(*daemon_);
            EXPECT_EQ(daemon_->stop(), 0) << daemon_->log();
        }
        delete daemon_;
        delete dir_;
        daemon_ = nullptr;
        dir_ = nullptr;
    }
    const Daemon& d() const { return *daemon_; }
    static std::string cache_dir() { return cache_; }
    static std::string temp_dir() { return dir_->path(); }

private:
    static inline TempDir* dir_ = nullptr;
    static inline Daemon* daemon_ = nullptr;
    static inline std::string cache_;
};

double cutoffs(const Daemon& d, const char* reason) {
    return metric_of(d, std::string("cambium_http_request_cutoffs_total{reason=\"") + reason + "\"}");
}

}  // namespace

// (d) JSON nested far deeper than the parser allows: refused while scanning, with the
// pointer of the first container too deep; the parser never recurses.
TEST_F(Hostile, DeepJsonNesting) {
    RssProbe rss(d().pid(), "deep nesting (100k levels)");
    const int n = 100000;
    expect_problem(post(d(), "/v1/meshes", std::string(n, '[')), 422, "invalid-request");
    expect_problem(post(d(), "/v1/meshes", std::string(n, '[') + std::string(n, ']')), 422, "invalid-request");
    std::string objects;
    for (int i = 0; i < n; ++i) objects += "{\"a\":";
    expect_problem(post(d(), "/v1/skeletons", objects), 422, "invalid-request");
    std::string mixed;
    for (int i = 0; i < n / 2; ++i) mixed += "[{\"k\":";
    expect_problem(post(d(), "/v1/field", mixed), 422, "invalid-request");
    // Just past the bound, inside a spec: the pointer names the container.
    auto r = post(d(), "/v1/meshes", "{\"skeleton\": " + std::string(40, '[') + std::string(40, ']') + "}");
    expect_problem(r, 422, "invalid-request");
    const std::string ptr = body_json(r->body).value("pointer", std::string());
    EXPECT_EQ(ptr.rfind("/skeleton/0/0/", 0), 0u) << r->body;
    expect_alive(d());
    rss.finish(true);
}

// (e) Huge numbers: literals that overflow a double are 422 at the number; ones that
// underflow read as 0 and fail the value's own check, at its pointer.
TEST_F(Hostile, HugeNumbers) {
    RssProbe rss(d().pid(), "huge numbers");
    auto with = [](const std::string& field, const std::string& literal) {
        std::string s = two_branch().dump();
        const std::string key = "\"" + field + "\":";
        const size_t at = s.find(key) + key.size();
        const size_t end = s.find_first_of(",}", at);
        return s.substr(0, at) + literal + s.substr(end);
    };
    for (const char* lit : {"1e999", "-1e999", "1e308000", "123456789e99999999999999999999"}) {
        SCOPED_TRACE(lit);
        expect_problem(post(d(), "/v1/meshes", with("base_radius", lit)), 422, nullptr, "/skeleton/internodes/0/base_radius");
    }
    // A 200000-digit integer: overflows a double too.
    expect_problem(post(d(), "/v1/meshes", with("base_radius", std::string(200000, '9'))), 422, nullptr,
                   "/skeleton/internodes/0/base_radius");
    // Underflow to 0: radii must be > 0.
    expect_problem(post(d(), "/v1/meshes", with("base_radius", "1e-400")), 422, "invalid-spec",
                   "/skeleton/internodes/0/base_radius");
    // Integers where integers are wanted, beyond every range.
    expect_problem(post(d(), "/v1/meshes", with("id", "18446744073709551616")), 422, nullptr, "/skeleton/internodes/0/id");
    expect_problem(post(d(), "/v1/meshes", with("id", "-9223372036854775809")), 422, nullptr, "/skeleton/internodes/0/id");
    json l = {{"lsystem", {{"axiom", "F"}, {"productions", {"F -> FF"}}, {"iterations", 1}}}};
    std::string text = l.dump();
    text.replace(text.find("\"iterations\":1") + 13, 1, "99999999999999999999999");
    expect_problem(post(d(), "/v1/skeletons", text), 422, nullptr, "/lsystem/iterations");
    expect_alive(d());
    rss.finish();
}

// (e) NaN and Infinity are not JSON: 400 malformed-json, pointer "" (the whole text).
TEST_F(Hostile, NaNAndInfinity) {
    const std::string base = two_branch().dump();
    const std::string key = "\"base_radius\":";
    const size_t at = base.find(key) + key.size();
    const size_t end = base.find_first_of(",}", at);
    for (const char* lit : {"NaN", "nan", "-NaN", "Infinity", "-Infinity", "inf", "+1", "0x10", "01", "1.", ".5", "1e"}) {
        SCOPED_TRACE(lit);
        expect_problem(post(d(), "/v1/meshes", base.substr(0, at) + lit + base.substr(end)), 400, "malformed-json", "");
    }
    expect_problem(post(d(), "/v1/field", "{\"points\": [[NaN, 0, 0]]}"), 400, "malformed-json", "");
    expect_alive(d());
}

// (e) Duplicate keys are refused (not last-wins): 422 naming the second occurrence.
TEST_F(Hostile, DuplicateKeys) {
    const std::string spec = two_branch().dump();
    // top level
    expect_problem(post(d(), "/v1/meshes", "{\"mesh\": {}, " + spec.substr(1) + ""), 0);  // either order is a duplicate
    expect_problem(post(d(), "/v1/meshes", spec.substr(0, spec.size() - 1) + ", \"mesh\": {\"voxel_size\": 1}}"), 422,
                   "invalid-spec", "/mesh");
    // inside an internode: two ids that would pick different parents
    std::string dup = spec;
    dup.replace(dup.find("\"id\":1"), 6, "\"id\":1,\"id\":0");
    expect_problem(post(d(), "/v1/meshes", dup), 422, "invalid-spec", "/skeleton/internodes/1/id");
    // inside a batch member
    expect_problem(post(d(), "/v1/batches", "{\"trees\": [{\"species\": \"red-alder\", \"species\": \"white-oak\"}]}"), 422,
                   nullptr, "/trees/0/species");
    // the same key thousands of times
    std::string many = "{";
    for (int i = 0; i < 20000; ++i) many += "\"x\":1,";
    many += "\"x\":1}";
    expect_problem(post(d(), "/v1/field", many), 422, nullptr, "/x");
    expect_alive(d());
}

// (e) Huge arrays: counted against the documented limits before any element is read,
// with the pointer of the array; one that fills the body limit is refused with its
// pointer and costs a bounded amount of memory.
TEST_F(Hostile, HugeArrays) {
    RssProbe rss(d().pid(), "huge arrays (1 MiB bodies)");
    json big = two_branch();
    json node = big["skeleton"]["internodes"][1];
    for (int i = 2; i <= 2000; ++i) {  // 2001 internodes > --max-internodes 2000
        node["id"] = i;
        big["skeleton"]["internodes"].push_back(node);
    }
    expect_problem(post(d(), "/v1/meshes", big.dump()), 422, "limit-exceeded", "/skeleton/internodes");
    json f = two_branch();
    f["points"] = json::array();
    for (int i = 0; i < 1001; ++i) f["points"].push_back({0, 0, i * 1e-3});  // > --max-points 1000
    expect_problem(post(d(), "/v1/field", f.dump()), 422, "limit-exceeded", "/points");
    // Bodies of ~1 MiB that are one array of zeros (half a million values).
    std::string zeros = "[";
    while (zeros.size() < (1u << 20) - 64) zeros += "0,";
    zeros += "0]";
    expect_problem(post(d(), "/v1/meshes", "{\"skeleton\":{\"internodes\":" + zeros + "}}"), 422, "limit-exceeded",
                   "/skeleton/internodes");
    expect_problem(post(d(), "/v1/meshes", "{\"pad\":" + zeros + "}"), 422, "invalid-spec", "/pad");
    expect_problem(post(d(), "/v1/field", "{\"points\":" + zeros + "}"), 422, "limit-exceeded", "/points");
    expect_problem(post(d(), "/v1/batches", "{\"trees\":" + zeros + "}"), 422, nullptr, "/trees");
    expect_problem(post(d(), "/v1/meshes", zeros), 422, "invalid-spec", "");
    expect_alive(d());
    rss.finish(true);
}

// Bodies over --max-body-bytes (1 MiB): declared, declared and sent, with Expect,
// chunked, and streamed forever. 413 and (when far over) the connection closed, with
// the memory of at most one limit.
TEST_F(Hostile, BodiesOverTheLimit) {
    RssProbe rss(d().pid(), "bodies over the limit");
    const std::string head = "POST /v1/meshes HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n";
    {  // declared 1 GiB, never sent: 413 at once, closed
        RawConn c(d().port());
        c.send_all(head + "Content-Length: 1073741824\r\n\r\n{");
        c.read_until_close(10000);
        expect_problem_or_close(c, 413, "body-too-large");
        EXPECT_FALSE(c.received().empty());
    }
    {  // declared 2 MiB and sent: 413
        RawConn c(d().port());
        c.send_all(head + "Content-Length: 2097152\r\nConnection: close\r\n\r\n" + std::string(2u << 20, ' '));
        c.read_until_close(10000);
        expect_problem_or_close(c, 413, "body-too-large");
        EXPECT_FALSE(c.received().empty());
    }
    {  // Expect: 100-continue: refused before the body
        RawConn c(d().port());
        c.send_all(head + "Content-Length: 2097152\r\nExpect: 100-continue\r\n\r\n");
        c.read_until_close(10000);
        expect_problem_or_close(c, 413, "body-too-large");
        EXPECT_EQ(c.received().find("100 Continue"), std::string::npos);
    }
    {  // a Content-Length that is not a number, or too long to be one
        for (const char* cl : {"99999999999999999999999999", "-1", "1e9", "0x100"}) {
            RawConn c(d().port());
            c.send_all(head + "Content-Length: " + cl + "\r\nConnection: close\r\n\r\n{}");
            c.read_until_close(10000);
            const RawResponse r = parse_response(c.received());
            EXPECT_TRUE(r.status == 0 || (r.status >= 400 && r.status < 500)) << cl << ": " << c.received();
        }
    }
    {  // chunked, streamed without end at full speed: 413, closed before 256 MiB are taken
        RawConn c(d().port());
        c.send_all(head + "Transfer-Encoding: chunked\r\n\r\n");
        const std::string chunk = "10000\r\n" + std::string(0x10000, 'x') + "\r\n";
        size_t sent = 0;
        while (sent < (256u << 20) && c.send_all(chunk)) sent += chunk.size();
        c.read_until_close(10000);
        EXPECT_LT(sent, 256u << 20) << "the server kept reading a body 256 times its limit";
        expect_problem_or_close(c, 413, "body-too-large");
    }
    {  // one chunk declared 16 EiB
        RawConn c(d().port());
        c.send_all(head + "Transfer-Encoding: chunked\r\n\r\nffffffffffffffff\r\n");
        size_t sent = 0;
        const std::string block(1 << 16, 'y');
        while (sent < (64u << 20) && c.send_all(block)) sent += block.size();
        c.read_until_close(10000);
        expect_problem_or_close(c, 0);
    }
    expect_alive(d());
    rss.finish(true);
}

// (b) Chunked bodies that never end, slowly: cut off at the request deadline (408);
// a chunk-size line without end: refused once it passes 8 KiB, not buffered.
TEST_F(Hostile, ChunkedBodiesThatNeverEnd) {
    RssProbe rss(d().pid(), "never-ending chunked bodies");
    const double before = cutoffs(d(), "request_timeout");
    {
        RawConn c(d().port());
        c.send_all("POST /v1/skeletons HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                   "Transfer-Encoding: chunked\r\n\r\n");
        // one byte of body every 100 ms for up to 30 s (ten times the deadline)
        for (int i = 0; i < 300 && c.send_all("1\r\n \r\n") && c.poll_read(100) && c.received().empty(); ++i) {
        }
        c.read_until_close(5000);
        expect_problem_or_close(c, 408, "request-timeout");
        EXPECT_FALSE(c.received().empty());
    }
    EXPECT_GE(cutoffs(d(), "request_timeout"), before + 1);
    {  // a chunk-size line of 64 MiB
        RawConn c(d().port());
        c.send_all("POST /v1/skeletons HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                   "Transfer-Encoding: chunked\r\n\r\n");
        const std::string block(1 << 16, '0');
        size_t sent = 0;
        while (sent < (64u << 20) && c.send_all(block)) sent += block.size();
        c.read_until_close(10000);
        EXPECT_LT(sent, 64u << 20) << "the server buffered a 64 MiB chunk-size line";
        expect_problem_or_close(c, 400, "bad-request");
    }
    {  // chunk extensions that never end
        RawConn c(d().port());
        c.send_all("POST /v1/skeletons HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                   "Transfer-Encoding: chunked\r\n\r\n1;ext=");
        const std::string block(1 << 16, 'e');
        size_t sent = 0;
        while (sent < (64u << 20) && c.send_all(block)) sent += block.size();
        c.read_until_close(10000);
        EXPECT_LT(sent, 64u << 20);
        expect_problem_or_close(c, 400);
    }
    EXPECT_GE(cutoffs(d(), "line_too_long"), 2);
    EXPECT_EQ(metric_of(d(), "cambium_http_body_bytes_in_flight"), 0);
    expect_alive(d());
    rss.finish(true);
}

// (a) Slowloris: twice as many clients as connection threads, each sending one header
// byte every 200 ms. Before the guard they held every thread for good (the read
// timeout is per recv); now their heads are gathered without a thread, each is cut off
// at the header deadline with a 408, and /healthz is answered meanwhile.
TEST_F(Hostile, SlowlorisKeepsHealthzAnswering) {
    RssProbe rss(d().pid(), "slowloris (16 clients, 8 threads)");
    const double before = cutoffs(d(), "header_timeout");
    const int n = 16;
    std::vector<std::unique_ptr<RawConn>> conns(n);
    std::atomic<int> answered{0}, finished{0};
    std::vector<std::thread> slow;
    for (int i = 0; i < n; ++i)
        slow.emplace_back([&, i] {
            // connected here, so that the first byte follows at once (an idle connection
            // is closed after --keep-alive-timeout without a cutoff)
            conns[size_t(i)] = std::make_unique<RawConn>(d().port());
            RawConn& c = *conns[size_t(i)];
            // 30 s of bytes at most: 15 times the deadline
            const std::string head = "GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: " + std::string(150, 'a');
            c.dribble(head, 200);
            c.read_until_close(5000);
            if (c.closed()) ++answered;
            ++finished;
        });
    std::this_thread::sleep_for(std::chrono::milliseconds(500));  // the slow ones hold the threads
    // a slow head holds no connection thread
    ASSERT_NO_FATAL_FAILURE(expect_healthz_while_held(d(), finished, n));
    for (auto& t : slow) t.join();
    EXPECT_EQ(answered.load(), n) << "slow clients still connected after 30 s";
    int with_408 = 0;
    for (auto& c : conns) {
        expect_problem_or_close(*c, 408, "request-timeout");
        with_408 += !c->received().empty();
    }
    EXPECT_GT(with_408, 0);
    EXPECT_GE(cutoffs(d(), "header_timeout"), before + n) << d().client()->Get("/metrics")->body;
    expect_alive(d());
    rss.finish();
}

// (a) Bodies that trickle in after prompt headers (R.U.D.Y.): 408 at the request
// deadline. Small ones (up to 64 KiB) are gathered before a thread is given, so twice
// as many as there are threads leave /healthz answering; a larger one is read, and cut
// off, on a connection thread.
TEST_F(Hostile, SlowBody) {
    const double before = cutoffs(d(), "request_timeout");
    const int n = 16;
    std::vector<std::unique_ptr<RawConn>> conns(n);
    std::atomic<int> finished{0};
    std::vector<std::thread> slow;
    for (int i = 0; i < n; ++i)
        slow.emplace_back([&, i] {
            conns[size_t(i)] = std::make_unique<RawConn>(d().port());
            RawConn& c = *conns[size_t(i)];
            c.send_all("POST /v1/skeletons HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                       "Content-Length: 10000\r\n\r\n");
            c.dribble(std::string(150, ' '), 200);  // 30 s at most: ten times the deadline
            c.read_until_close(5000);
            ++finished;
        });
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    ASSERT_NO_FATAL_FAILURE(expect_healthz_while_held(d(), finished, n));
    for (auto& t : slow) t.join();
    for (auto& c : conns) {
        expect_problem_or_close(*c, 408, "request-timeout");
        EXPECT_FALSE(c->received().empty());
    }
    EXPECT_GE(cutoffs(d(), "request_timeout"), before + n);
    {  // 200 KiB declared: read on a connection thread, cut off there
        RawConn c(d().port());
        c.send_all("POST /v1/skeletons HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                   "Content-Length: 204800\r\n\r\n" + std::string(100000, ' '));
        c.dribble(std::string(150, ' '), 200);
        c.read_until_close(5000);
        expect_problem_or_close(c, 408, "request-timeout");
        EXPECT_FALSE(c.received().empty());
    }
    EXPECT_GE(cutoffs(d(), "request_timeout"), before + n + 1);
    EXPECT_EQ(metric_of(d(), "cambium_http_body_bytes_in_flight"), 0);
    expect_alive(d());
}

// (f) Many ranges: cambiumd serves one range; several get the whole body once, never a
// multipart of thousands of parts; a Range header of 8 KiB never crashes the parser.
TEST_F(Hostile, ManyRangeRequests) {
    RssProbe rss(d().pid(), "many ranges");
    auto m = post(d(), "/v1/meshes", two_branch(0, 0.1).dump());
    ASSERT_TRUE(m);
    ASSERT_EQ(m->status, 200) << m->body;
    const json meta = body_json(m->body);
    const std::string asset = meta.at("asset");
    const size_t size = meta.at("bytes");
    auto c = d().client();
    std::string many = "bytes=";
    for (int i = 0; i < 1500; ++i) many += "0-0,";
    many += "1-1";
    std::string overlapping = "bytes=";
    for (int i = 0; i < 1500; ++i) overlapping += "0-,";
    overlapping += "0-";
    for (const std::string& range : {std::string("bytes=0-0,2-2"), many, overlapping}) {
        auto r = c->Get(asset.c_str(), {{"Range", range}});
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 200) << range.substr(0, 40);
        EXPECT_EQ(r->body.size(), size);
        EXPECT_TRUE(r->get_header_value("Content-Range").empty());
    }
    // One range is honoured; junk ranges are 416 or ignored, never 5xx.
    auto one = c->Get(asset.c_str(), {{"Range", "bytes=0-9"}});
    ASSERT_TRUE(one);
    EXPECT_EQ(one->status, 206);
    EXPECT_EQ(one->body.size(), 10u);
    for (const char* junk : {"bytes=99999999999999999999-", "bytes=-0", "bytes=5-1", "bytes=--", "chars=0-1",
                             "bytes=0-1,", "bytes=18446744073709551615-18446744073709551615"}) {
        auto r = c->Get(asset.c_str(), {{"Range", junk}});
        ASSERT_TRUE(r) << junk;
        EXPECT_TRUE(r->status == 200 || r->status == 206 || r->status == 416) << junk << " " << r->status;
        if (r->status == 416) expect_problem(r, 416, "range-not-satisfiable");
    }
    // A Range header as long as a header line may be, on every kind of route.
    std::string longest = "bytes=";
    while (longest.size() < 8000) longest += "1-2,";
    for (const char* path : {"/healthz", "/openapi.json", asset.c_str()}) {
        auto r = c->Get(path, {{"Range", longest}});
        ASSERT_TRUE(r) << path;
        EXPECT_LT(r->status, 500) << path;
        EXPECT_TRUE(r->get_header_value("Content-Range").empty()) << path;
    }
    expect_alive(d());
    rss.finish();
}

// (g) Path traversal in asset keys (plain, percent-encoded, NUL, backslashes): 400 or
// 404, never a file from outside the cache, never the planted one next to it.
TEST_F(Hostile, PathTraversalInAssetKeys) {
    const std::string secret = "root:x:0:0:planted-next-to-the-cache";
    {
        std::ofstream(temp_dir() + "/secret.glb") << secret;
        std::ofstream(temp_dir() + "/" + std::string(64, 'a') + ".glb") << secret;
        std::filesystem::create_directories(cache_dir() + "/aa");
        std::ofstream(cache_dir() + "/aa/" + std::string(64, 'a') + ".glb") << secret;  // not a cache entry file
    }
    const std::string key(64, 'a');
    const std::vector<std::string> paths = {
        "/v1/assets/../../etc/passwd",
        "/v1/assets/..%2f..%2f..%2fetc%2fpasswd",
        "/v1/assets/%2e%2e/%2e%2e/etc/passwd",
        "/v1/assets/%2e%2e%2fsecret.glb",
        "/v1/assets/..%2fsecret.glb",
        "/v1/assets/..%5csecret.glb",
        "/v1/assets/..\\secret.glb",
        "/v1/assets/" + key + "%00.glb",
        "/v1/assets/" + key + ".glb%00.txt",
        "/v1/assets/%00",
        "/v1/assets/....//....//etc/passwd",
        "/v1/assets//etc/passwd",
        "/v1/assets/%252e%252e%252fsecret.glb",
        "/v1/assets/" + key + ".glb/../../secret.glb",
        "/v1/assets/aa/" + key + ".glb",
        "/v1/assets/%c0%ae%c0%ae/secret.glb",
        "/v1/assets/" + std::string(4000, '.') + ".glb",
        "/../../etc/passwd",
        "/v1/species/../../etc/passwd",
        "/v1/operations/../../etc/passwd",
        "/etc/passwd",
    };
    for (const std::string& p : paths) {
        SCOPED_TRACE(p);
        RawConn c(d().port());
        c.send_all(request_head("GET", p, "Connection: close\r\n"));
        c.read_until_close(10000);
        const RawResponse r = parse_response(c.received());
        if (r.status == 0) continue;  // closed without an answer
        EXPECT_TRUE(r.status == 400 || r.status == 404) << r.status;
        expect_problem_doc(r.status, r.header("content-type"), r.body, 0);
        EXPECT_EQ(c.received().find("root:"), std::string::npos);
    }
    {  // a raw NUL byte and raw control bytes in the request target
        RawConn c(d().port());
        c.send_all(std::string("GET /v1/assets/") + key + std::string(1, '\0') + ".glb HTTP/1.1\r\nHost: x\r\n\r\n");
        c.read_until_close(5000);
        EXPECT_EQ(c.received().find("root:"), std::string::npos);
        const RawResponse r = parse_response(c.received());
        EXPECT_TRUE(r.status == 0 || (r.status >= 400 && r.status < 500)) << c.received();
    }
    expect_alive(d());
}

// (c) Header floods: many headers, one endless header line, an endless request line.
// 431 (or 414) or a closed connection, without buffering the flood.
TEST_F(Hostile, HeaderFloods) {
    RssProbe rss(d().pid(), "header floods");
    {  // 20000 small headers (~400 KiB > --max-header-bytes 32 KiB)
        RawConn c(d().port());
        std::string h = "GET /healthz HTTP/1.1\r\nHost: x\r\n";
        for (int i = 0; i < 20000; ++i) h += "X-F" + std::to_string(i) + ": v\r\n";
        c.send_all(h + "\r\n");
        c.read_until_close(10000);
        expect_problem_or_close(c, 431, "header-too-large");
        EXPECT_FALSE(c.received().empty());
    }
    {  // one header line without end (64 MiB)
        RawConn c(d().port());
        c.send_all("GET /healthz HTTP/1.1\r\nHost: x\r\nX-Long: ");
        const std::string block(1 << 16, 'a');
        size_t sent = 0;
        while (sent < (64u << 20) && c.send_all(block)) sent += block.size();
        c.read_until_close(10000);
        EXPECT_LT(sent, 64u << 20) << "the server buffered a 64 MiB header line";
        expect_problem_or_close(c, 431, "header-too-large");
    }
    {  // a request line without end (64 MiB)
        RawConn c(d().port());
        c.send_all("GET /");
        const std::string block(1 << 16, 'a');
        size_t sent = 0;
        while (sent < (64u << 20) && c.send_all(block)) sent += block.size();
        c.read_until_close(10000);
        EXPECT_LT(sent, 64u << 20) << "the server buffered a 64 MiB request line";
        expect_problem_or_close(c, 431, "header-too-large");
    }
    {  // a header line over the library's 8 KiB line limit: a 4xx
        auto r = d().client()->Get("/healthz", {{"X-Big", std::string(9000, 'b')}});
        if (r) {
            EXPECT_GE(r->status, 400);
            EXPECT_LT(r->status, 500);
        }
    }
    {  // a request URI over 8 KiB: 414
        RawConn c(d().port());
        c.send_all(request_head("GET", "/v1/assets/" + std::string(10000, 'a'), "Connection: close\r\n"));
        c.read_until_close(10000);
        const RawResponse r = parse_response(c.received());
        EXPECT_TRUE(r.status == 0 || (r.status >= 400 && r.status < 500)) << c.received().substr(0, 200);
    }
    // Ordinary requests with many (small) headers still pass.
    httplib::Headers h;
    for (int i = 0; i < 100; ++i) h.emplace("X-H" + std::to_string(i), std::string(100, 'h'));
    auto ok = d().client()->Get("/healthz", h);
    ASSERT_TRUE(ok);
    EXPECT_EQ(ok->status, 200);
    EXPECT_GE(cutoffs(d(), "header_too_large"), 3);
    expect_alive(d());
    rss.finish(true);
}

// How many responses raw bytes hold (status lines: a smuggled request's answer is one).
size_t responses_in(const std::string& bytes) {
    size_t n = 0;
    for (size_t at = bytes.find("HTTP/1.1 "); at != std::string::npos; at = bytes.find("HTTP/1.1 ", at + 1)) ++n;
    return n;
}

// (k) Request smuggling by ambiguous body framing (security.md, "Ambiguous framing"):
// no nginx in front (Kubernetes), so cambiumd itself must refuse what cpp-httplib
// would frame one way and a front another (it takes the first Content-Length,
// prefers chunked over Content-Length, reads "chunked, identity" until close).
// Each gets one 400 problem+json with Connection: close, the connection is closed,
// and the request hidden in its body is never answered.
TEST_F(Hostile, AmbiguousFramingIs400AndClosed) {
    const std::string smuggled = "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n";
    const std::string len = std::to_string(smuggled.size());
    const std::string post = "POST /v1/skeletons HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n";
    const std::string get = "GET /healthz HTTP/1.1\r\nHost: x\r\n";
    const std::vector<std::pair<std::string, std::string>> cases = {
        // Content-Length with Transfer-Encoding: httplib reads the empty chunked body,
        // a front honouring Content-Length would pass the rest on as this request's body.
        {"CL + TE", post + "Content-Length: " + len + "\r\nTransfer-Encoding: chunked\r\n\r\n0\r\n\r\n" + smuggled},
        {"TE + CL", post + "Transfer-Encoding: chunked\r\nContent-Length: 5\r\n\r\n0\r\n\r\n" + smuggled},
        {"GET CL + TE", get + "Content-Length: 5\r\nTransfer-Encoding: chunked\r\n\r\n0\r\n\r\n" + smuggled},
        // Two Content-Length headers: httplib takes the first (0), the rest is a request.
        {"two CL", post + "Content-Length: 0\r\nContent-Length: " + len + "\r\n\r\n" + smuggled},
        {"two equal CL", post + "Content-Length: " + len + "\r\nContent-Length: " + len + "\r\n\r\n" + smuggled},
        {"GET two CL", get + "Content-Length: 0\r\nContent-Length: " + len + "\r\n\r\n" + smuggled},
        {"CL list", post + "Content-Length: 0, " + len + "\r\n\r\n" + smuggled},
        {"GET CL list", get + "Content-Length: 0," + len + "\r\n\r\n" + smuggled},
        // Percent-encoded: httplib decodes header values ("%30" is "0").
        {"CL percent", get + "Content-Length: %30\r\n\r\n" + smuggled},
        // Whitespace before the colon, a folded line: httplib ignores those headers.
        {"CL space colon", get + "Content-Length : " + len + "\r\n\r\n" + smuggled},
        {"TE folded", post + "Transfer-Encoding:\r\n chunked\r\nContent-Length: 0\r\n\r\n" + smuggled},
        // Transfer-Encoding other than exactly chunked: httplib reads these until close.
        {"TE chunked, identity", post + "Transfer-Encoding: chunked, identity\r\n\r\n0\r\n\r\n" + smuggled},
        {"TE identity", post + "Transfer-Encoding: identity\r\n\r\n" + smuggled},
        {"TE gzip, chunked", post + "Transfer-Encoding: gzip, chunked\r\n\r\n0\r\n\r\n" + smuggled},
        {"two TE", post + "Transfer-Encoding: chunked\r\nTransfer-Encoding: chunked\r\n\r\n0\r\n\r\n" + smuggled},
        {"GET TE identity", get + "Transfer-Encoding: identity\r\n\r\n" + smuggled},
    };
    for (const auto& [name, bytes] : cases) {
        SCOPED_TRACE(name);
        RawConn c(d().port());
        ASSERT_GE(c.fd(), 0);
        c.send_all(bytes);  // and the connection left open: the server must close it
        c.read_until_close(2500);
        const RawResponse r = parse_response(c.received());
        EXPECT_EQ(r.status, 400) << c.received();
        if (r.header("content-type") == "application/problem+json") expect_problem_or_close(c, 400, "bad-request");
        else ADD_FAILURE() << "not a problem document: " << c.received();
        EXPECT_EQ(r.header("connection"), "close") << c.received();
        EXPECT_NE(r.body.find("ambiguous body framing"), std::string::npos) << r.body;
        EXPECT_EQ(responses_in(c.received()), 1u) << "the smuggled request was answered: " << c.received();
    }
    {  // Expect: 100-continue with ambiguous framing: 400 before any "100 Continue"
        RawConn c(d().port());
        c.send_all(post + "Content-Length: 2\r\nContent-Length: 2\r\nExpect: 100-continue\r\n\r\n");
        c.read_until_close(2500);
        expect_problem_or_close(c, 400, "bad-request");
        EXPECT_EQ(c.received().find("100 Continue"), std::string::npos) << c.received();
    }
    // The control: unambiguous framing on one kept-alive connection is answered request
    // by request (so a second answer above would have been seen), chunked in any case.
    for (const std::string te : {"chunked", "Chunked", "  chunked  "}) {
        SCOPED_TRACE(te);
        RawConn c(d().port());
        c.send_all(post + "Transfer-Encoding:" + te + "\r\n\r\n2\r\n{}\r\n0\r\n\r\n" + get + "Content-Length: 0\r\n\r\n" +
                   get + "Connection: close\r\n\r\n");
        c.read_until_close(5000);
        EXPECT_EQ(responses_in(c.received()), 3u) << c.received();
        EXPECT_EQ(c.received().find("ambiguous"), std::string::npos) << c.received();
    }
    expect_alive(d());
}

// (l) A conditional GET of an asset that does not exist is 404, as a plain GET is: not
// 304 with "immutable", which would let a cache keep an answer for a key never made.
TEST_F(Hostile, ConditionalGetOfMissingAssetIs404) {
    const std::string key(64, 'c');
    for (const std::string& path : {"/v1/assets/" + key + ".glb", "/v1/assets/" + key + ".drc"}) {
        for (const std::string& cond : {std::string("If-None-Match: *"), "If-None-Match: \"" + key + "\"",
                                       "If-None-Match: W/\"" + key + "-gzip\"",
                                       std::string("If-Modified-Since: Wed, 21 Oct 2015 07:28:00 GMT")}) {
            SCOPED_TRACE(path + " " + cond);
            RawConn c(d().port());
            c.send_all(request_head("GET", path, cond + "\r\nAccept-Encoding: gzip\r\nConnection: close\r\n"));
            c.read_until_close(5000);
            const RawResponse r = parse_response(c.received());
            expect_problem_doc(r.status, r.header("content-type"), r.body, 404, "not-found");
            EXPECT_EQ(r.header("cache-control").find("immutable"), std::string::npos) << c.received();
        }
    }
    expect_alive(d());
}

// (h) Wrong methods: 405 with Allow on known paths (400 for methods HTTP does not
// know); wrong or missing Content-Type on POST routes: 415.
TEST_F(Hostile, WrongMethodsAndContentTypes) {
    const std::string asset = "/v1/assets/" + std::string(64, 'a') + ".glb";
    const std::vector<std::pair<std::string, std::string>> cases = {
        {"GET", "/v1/meshes"},     {"PUT", "/v1/meshes"},      {"DELETE", "/v1/field"},   {"PATCH", "/v1/batches"},
        {"TRACE", "/v1/volumes"},  {"POST", "/healthz"},       {"PUT", "/metrics"},       {"POST", asset},
        {"DELETE", asset},         {"PATCH", "/v1/species"},   {"POST", "/v1/operations"}, {"PUT", "/openapi.json"},
        {"TRACE", "/healthz"},     {"CONNECT", "/v1/meshes"},  {"HEAD", "/v1/skeletons"},
    };
    for (const auto& [method, path] : cases) {
        SCOPED_TRACE(method + " " + path);
        RawConn c(d().port());
        c.send_all(request_head(method, path, "Content-Type: application/json\r\nContent-Length: 2\r\nConnection: close\r\n") +
                   "{}");
        c.read_until_close(10000);
        const RawResponse r = parse_response(c.received());
        ASSERT_NE(r.status, 0) << c.received();
        EXPECT_EQ(r.status, 405);
        EXPECT_FALSE(r.header("allow").empty());
        if (method != "HEAD") expect_problem_doc(r.status, r.header("content-type"), r.body, 405, "method-not-allowed");
    }
    for (const char* method : {"FOO", "get", "G\x01T", "BREW"}) {
        RawConn c(d().port());
        c.send_all(request_head(method, "/healthz", "Connection: close\r\n"));
        c.read_until_close(10000);
        const RawResponse r = parse_response(c.received());
        EXPECT_TRUE(r.status == 0 || r.status == 400 || r.status == 405) << method << ": " << c.received();
    }
    const std::string spec = two_branch().dump();
    for (const char* type : {"text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x",
                             "application/xml", "application/jsonx", "json", "application/", "*/*"}) {
        SCOPED_TRACE(type);
        expect_problem(post(d(), "/v1/meshes", spec, type), 415, "unsupported-media-type");
    }
    {  // no Content-Type at all
        RawConn c(d().port());
        c.send_all(request_head("POST", "/v1/skeletons", "Content-Length: 2\r\nConnection: close\r\n") + "{}");
        c.read_until_close(10000);
        const RawResponse r = parse_response(c.received());
        expect_problem_doc(r.status, r.header("content-type"), r.body, 415, "unsupported-media-type");
    }
    expect_alive(d());
}

// (i) L-system bombs: exponential rewriting, huge iteration counts, deep brackets,
// deeply nested expressions, heavy expressions on an exponential string. 422 with the
// pointer, before the string is built.
TEST_F(Hostile, LSystemBombs) {
    RssProbe rss(d().pid(), "L-system bombs");
    auto ls = [](json l) { return json{{"lsystem", l}}.dump(); };
    // Doubling every step: 2^64 modules.
    expect_problem(post(d(), "/v1/skeletons", ls({{"axiom", "F"}, {"productions", {"F -> FF"}}, {"iterations", 64}})), 422,
                   "limit-exceeded", "/lsystem/iterations");
    // 10 times every step, bracketed, on a mesh route.
    expect_problem(post(d(), "/v1/meshes", ls({{"axiom", "A"}, {"productions", {"A -> F[+A][-A][&A][^A]AAAAAA"}},
                                              {"iterations", 30}})),
                   422, "limit-exceeded", "/lsystem/iterations");
    // Iterations beyond the allowed range.
    for (const json it : {json(1000000000), json(65), json(-1), json(1.5)}) {
        expect_problem(post(d(), "/v1/skeletons", ls({{"axiom", "F"}, {"productions", {"F -> F"}}, {"iterations", it}})), 422,
                       nullptr, "/lsystem/iterations");
    }
    // Brackets nested deeper each step.
    expect_problem(post(d(), "/v1/skeletons", ls({{"axiom", "A"}, {"productions", {"A -> [[[[[[[[[[[[[[[[[FA]]]]]]]]]]]]]]]]]"}},
                                                  {"iterations", 64}})),
                   422, "limit-exceeded", nullptr);
    expect_problem(post(d(), "/v1/skeletons",
                        ls({{"axiom", std::string(5000, '[') + "F" + std::string(5000, ']')}, {"productions", json::array()}, {"iterations", 0}})),
                   422, "limit-exceeded", "/lsystem/iterations");
    // Expressions nested 100000 deep, and 1 MiB long.
    expect_problem(post(d(), "/v1/skeletons",
                        ls({{"axiom", "F(" + std::string(100000, '(') + "1" + std::string(100000, ')') + ")"},
                            {"productions", json::array()}, {"iterations", 0}})),
                   422, "invalid-lsystem", "/lsystem/axiom");
    std::string minus = "F(";
    for (int i = 0; i < 100000; ++i) minus += "-";
    expect_problem(post(d(), "/v1/skeletons", ls({{"axiom", minus + "1)"}, {"productions", json::array()}, {"iterations", 0}})), 422, "invalid-lsystem",
                   "/lsystem/axiom");
    std::string power = "F(2";
    for (int i = 0; i < 50000; ++i) power += "^2";
    expect_problem(post(d(), "/v1/skeletons", ls({{"axiom", power + ")"}, {"productions", json::array()}, {"iterations", 0}})), 422, nullptr,
                   "/lsystem/axiom");
    // A long expression evaluated on every module of a doubling string (900 terms: a
    // chain of more than 1000 operations is refused when it is parsed, docs/spec.md).
    std::string sum = "1";
    for (int i = 0; i < 900; ++i) sum += "+1";
    auto heavy = post(d(), "/v1/skeletons",
                      ls({{"axiom", "A(1)"}, {"productions", {"A(x) -> A(" + sum + ")A(" + sum + ")"}}, {"iterations", 24}}));
    expect_problem(heavy, 422, "limit-exceeded", "/lsystem/iterations");
    EXPECT_NE(heavy->body.find("max_work"), std::string::npos) << heavy->body;  // refused by the work budget
    // Thousands of productions tried on every module of a doubling string.
    json prods = json::array();
    for (int i = 0; i < 20000; ++i) prods.push_back("B -> C");
    prods.push_back("F -> FF");
    auto many = post(d(), "/v1/skeletons", ls({{"axiom", "F"}, {"productions", prods}, {"iterations", 15}}));
    expect_problem(many, 422, "limit-exceeded", "/lsystem/iterations");
    EXPECT_NE(many->body.find("max_work"), std::string::npos) << many->body;
    expect_alive(d());
    rss.finish();
}

// Batch admission (the second review): cosmetically different copies of a heavy spec are
// expanded once; distinct heavy derivations are refused by the batch's work budget at the
// tree that crosses it; nobody without a token may cancel a batch or list them.
TEST(HostileBatches, AdmissionIsBoundedAndCancellingNeedsTheToken) {
    TempDir dir;
    Daemon d(dir.path(), {"--max-batch-work", "2e7", "--debug-compute-delay-ms", "2000"});
    std::string ten = "x";
    for (int i = 1; i < 10; ++i) ten += "+x";
    auto heavy = [&](double angle, int define) {
        return json{{"lsystem",
                     {{"axiom", "F A(1)"},
                      {"productions", {"A(x) : " + ten + " > 0 -> A(x)A(x)"}},
                      {"iterations", 15},
                      {"defines", {{"k", define}}},
                      {"turtle", {{"angle", angle}}}}},
                    {"mesh", {{"voxel_size", 0.05}}}};
    };
    json cosmetic = json::array(), distinct = json::array();
    for (int i = 0; i < 1000; ++i) cosmetic.push_back({{"spec", heavy(20 + 0.001 * i, 0)}});
    for (int i = 0; i < 100; ++i) distinct.push_back({{"spec", heavy(25, i)}});
    auto ok = post(d, "/v1/batches", json{{"trees", cosmetic}}.dump());
    ASSERT_TRUE(ok);
    ASSERT_EQ(ok->status, 202) << ok->body;
    const json op = json::parse(ok->body);
    EXPECT_EQ(op["metadata"]["unique_trees"], 1);
    auto refused = post(d, "/v1/batches", json{{"trees", distinct}}.dump());
    expect_problem(refused, 422, "limit-exceeded", nullptr);
    const std::string pointer = json::parse(refused->body).value("pointer", "");
    EXPECT_EQ(pointer.rfind("/trees/", 0), 0u) << refused->body;
    EXPECT_NE(pointer.find("/spec/lsystem"), std::string::npos) << refused->body;
    EXPECT_NE(refused->body.find("--max-batch-work"), std::string::npos) << refused->body;

    const std::string path = "/v1/operations/" + op["name"].get<std::string>().substr(11);
    auto c = d.client();
    expect_problem(c->Delete(path.c_str()), 401, "unauthorized");
    expect_problem(c->Delete(path.c_str(), {{"Authorization", "Bearer " + std::string(64, 'a')}}), 403, "forbidden");
    expect_problem(c->Delete(path.c_str(), {{"Authorization", "Bearer"}}), 401, "unauthorized");
    expect_problem(c->Delete(path.c_str(), {{"Authorization", "Bearer x"}, {"Authorization", "Bearer y"}}), 401,
                   "unauthorized");
    expect_problem(c->Get("/v1/operations"), 403, "forbidden");  // no --admin-token-file: nobody lists
    auto g = c->Get(path.c_str());
    ASSERT_TRUE(g);
    EXPECT_EQ(json::parse(g->body)["metadata"]["state"], "RUNNING");
    EXPECT_EQ(g->body.find("cancel_token"), std::string::npos);
    auto del = c->Delete(path.c_str(), {{"Authorization", "Bearer " + op["cancel_token"].get<std::string>()}});
    ASSERT_TRUE(del);
    EXPECT_EQ(del->status, 200) << del->body;
    expect_no_5xx(d);
}

// The operators' list under hostile paging: bad page sizes and forged page tokens are
// 400, a huge page size is capped, and the token of one page never lists twice.
TEST(HostileBatches, ListPagingRefusesForgedTokens) {
    TempDir dir;
    const std::string token_file = dir.path() + "/admin";
    std::ofstream(token_file) << "operators-hostile-0123456789\n";
    Daemon d(dir.path() + "/cache", {"--admin-token-file", token_file, "--debug-compute-delay-ms", "2000"});
    const httplib::Headers admin = {{"Authorization", "Bearer operators-hostile-0123456789"}};
    auto c = d.client();
    for (int i = 0; i < 3; ++i) {
        json node = {{"id", 0}, {"parent", nullptr}, {"start", {0, 0, 0}}, {"end", {0, 0, 1 + i}},
                     {"base_radius", 0.2}, {"tip_radius", 0.1}};
        json spec = {{"skeleton", {{"internodes", json::array({node})}}}};
        json forest = {{"trees", json::array({json{{"spec", spec}}})}};
        auto r = post(d, "/v1/batches", forest.dump());
        ASSERT_TRUE(r);
        ASSERT_EQ(r->status, 202) << r->body;
    }
    for (const char* q : {"page_size=-1", "page_size=abc", "page_size=1e3", "page_size=99999999999", "page_token=p1.zz",
                          "page_token=p1.3030", "page_token=%00", "page_token=../../etc/passwd"})
        expect_problem(c->Get(("/v1/operations?" + std::string(q)).c_str(), admin), 400, "invalid-argument");
    auto big = c->Get("/v1/operations?page_size=100000000", admin);
    ASSERT_TRUE(big);
    EXPECT_EQ(big->status, 200);
    EXPECT_EQ(json::parse(big->body)["operations"].size(), 3u);
    std::set<std::string> seen;
    std::string next;
    for (int page = 0; page < 5; ++page) {
        auto r = c->Get(("/v1/operations?page_size=1" + (next.empty() ? "" : "&page_token=" + next)).c_str(), admin);
        ASSERT_TRUE(r && r->status == 200);
        const json j = json::parse(r->body);
        for (const json& o : j["operations"]) EXPECT_TRUE(seen.insert(o["name"]).second) << o["name"];
        if (!j.contains("next_page_token")) break;
        next = j["next_page_token"];
    }
    EXPECT_EQ(seen.size(), 3u);
    expect_no_5xx(d);
}

// A cap on open connections: past --max-connections a connection is answered 503 and
// closed at once, before a thread is given to it; the daemon recovers when they go.
TEST(HostileConnections, PastTheCapAre503AtOnce) {
    TempDir dir;
    Daemon d(dir.path(), {"--max-connections", "4", "--http-threads", "2", "--keep-alive-timeout", "30",
                          "--header-timeout", "2s"});
    RssProbe rss(d.pid(), "connection cap (4)");
    std::vector<std::unique_ptr<RawConn>> idle;
    for (int i = 0; i < 4; ++i) idle.push_back(std::make_unique<RawConn>(d.port()));
    // Once the four are accepted (idle, each holds its place for the 30 s keep-alive
    // wait), every further connection is refused.
    bool refused = false;
    for (int i = 0; i < 100 && !refused; ++i) {
        RawConn c(d.port());
        c.send_all(request_head("GET", "/healthz", "Connection: close\r\n"));
        c.read_until_close(10000);
        refused = parse_response(c.received()).status == 503;
        if (!refused) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    ASSERT_TRUE(refused);
    for (int i = 0; i < 8; ++i) {
        RawConn c(d.port());
        c.send_all(request_head("GET", "/healthz"));
        c.read_until_close(10000);
        expect_problem_or_close(c, 503, "overloaded");
        if (!c.received().empty()) EXPECT_EQ(parse_response(c.received()).header("retry-after"), "1");
    }
    idle.clear();
    // The idle ones are gone (closed by us): the daemon serves again.
    std::unique_ptr<httplib::Client> cli = d.client();
    int status = 0;
    for (int i = 0; i < 200 && status != 200; ++i) {
        auto h = cli->Get("/healthz");
        status = h ? h->status : 0;
        if (status != 200) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    EXPECT_EQ(status, 200);
    EXPECT_GE(metric_of(d, "cambium_http_connections_rejected_total"), 1);
    EXPECT_EQ(::kill(d.pid(), 0), 0);
    rss.finish();
    EXPECT_EQ(d.stop(), 0) << d.log();
}

// The new limits are flags with their defaults in --help, and bad values are refused.
TEST(HostileFlags, LimitsAreFlagsWithDefaults) {
    const std::string bin = built("server/cambiumd/cambiumd");
    FILE* p = popen((bin + " --help").c_str(), "r");
    ASSERT_NE(p, nullptr);
    std::string help;
    char buf[4096];
    while (size_t n = fread(buf, 1, sizeof buf, p)) help.append(buf, n);
    pclose(p);
    for (const char* f : {"--header-timeout SECONDS", "default 10s", "--request-timeout SECONDS", "default 60s",
                          "--max-header-bytes BYTES", "default 64KiB", "--max-connections N", "default 512",
                          "CAMBIUM_MAX_CONNECTIONS", "CAMBIUM_HEADER_TIMEOUT"})
        EXPECT_NE(help.find(f), std::string::npos) << f << "\n" << help;
    auto run = [&](const std::string& args) { return exit_status_of(bin, args); };
    EXPECT_EQ(run("--max-connections 0"), 2);
    EXPECT_EQ(run("--header-timeout 0"), 2);
    EXPECT_EQ(run("--request-timeout soon"), 2);
    EXPECT_EQ(run("--max-header-bytes 100"), 2);
}

#include "http/options.hpp"
#include "core/text.hpp"

#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <sstream>

namespace cambium::http {

namespace {


// Splits "1.5e3unit" into the number and the unit; false when no number leads.
bool split_number(const std::string& text, double& value, std::string& unit) {
    const std::string t = trim(text);
    if (t.empty()) return false;
    const char* s = t.c_str();
    char* end = nullptr;
    errno = 0;
    value = std::strtod(s, &end);
    if (end == s || errno == ERANGE || !std::isfinite(value)) return false;
    unit = lower(trim(std::string(end)));
    return true;
}

uint64_t parse_count(const std::string& text, uint64_t lo, uint64_t hi) {
    const std::string t = trim(text);
    if (t.empty() || t.size() > 19) throw OptionError("expected an integer, got \"" + text + "\"");
    uint64_t v = 0;
    for (char c : t) {
        if (c < '0' || c > '9') throw OptionError("expected an integer, got \"" + text + "\"");
        v = v * 10 + uint64_t(c - '0');
    }
    if (v < lo || v > hi)
        throw OptionError("value " + t + " is out of range [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
    return v;
}

bool parse_bool(const std::string& text) {
    const std::string t = lower(trim(text));
    if (t == "1" || t == "true" || t == "yes" || t == "on") return true;
    if (t == "0" || t == "false" || t == "no" || t == "off") return false;
    throw OptionError("expected true/false, got \"" + text + "\"");
}

std::vector<std::string> parse_list(const std::string& text) {
    std::vector<std::string> out;
    std::stringstream ss(text);
    std::string item;
    while (std::getline(ss, item, ',')) {
        item = trim(item);
        if (!item.empty()) out.push_back(item);
    }
    return out;
}

void parse_listen(const std::string& text, ServiceOptions& o) {
    const std::string t = trim(text);
    std::string host, port;
    if (!t.empty() && t[0] == '[') {  // [::1]:8080
        const size_t close = t.find(']');
        if (close == std::string::npos || close + 1 >= t.size() || t[close + 1] != ':')
            throw OptionError("expected HOST:PORT, got \"" + text + "\"");
        host = t.substr(1, close - 1);
        port = t.substr(close + 2);
    } else {
        const size_t colon = t.rfind(':');
        if (colon == std::string::npos) throw OptionError("expected HOST:PORT, got \"" + text + "\"");
        host = t.substr(0, colon);
        port = t.substr(colon + 1);
    }
    if (host.empty()) host = "0.0.0.0";
    o.host = host;
    o.port = int(parse_count(port, 0, 65535));
}

std::string fmt_bytes(uint64_t b) {
    if (b && b % (1ull << 30) == 0) return std::to_string(b >> 30) + "GiB";
    if (b && b % (1ull << 20) == 0) return std::to_string(b >> 20) + "MiB";
    if (b && b % (1ull << 10) == 0) return std::to_string(b >> 10) + "KiB";
    return std::to_string(b);
}

std::string fmt_num(double v) {
    std::ostringstream ss;
    ss << v;
    return ss.str();
}

// A plain number in [lo, hi] (1e9 and 2000000000 alike).
double parse_amount(const std::string& text, double lo, double hi) {
    double d = 0;
    std::string unit;
    if (!split_number(text, d, unit) || !unit.empty() || d < lo || d > hi)
        throw OptionError("expected a number in [" + fmt_num(lo) + ", " + fmt_num(hi) + "], got \"" + text + "\"");
    return d;
}

struct Flag {
    const char* name;   // without "--"
    const char* arg;    // value placeholder, nullptr for a switch
    std::function<std::string(const ServiceOptions&)> def;
    const char* help;
    std::function<void(ServiceOptions&, const std::string&)> set;
};

// The one table of flags (name, value, default, help, parser): long because it is a
// table, one row per flag; parsing, --help and the environment variables all read it.
const std::vector<Flag>& flags() {
    static const std::vector<Flag> f = {
        {"listen", "HOST:PORT", [](const ServiceOptions& o) { return o.host + ":" + std::to_string(o.port); },
         "address to listen on; port 0 picks a free port (printed on stdout)",
         [](ServiceOptions& o, const std::string& v) { parse_listen(v, o); }},
        {"metrics-listen", "HOST:PORT",
         [](const ServiceOptions& o) {
             return o.metrics_port < 0 ? std::string("(none: /metrics on --listen)")
                                       : o.metrics_host + ":" + std::to_string(o.metrics_port);
         },
         "serve GET /metrics on this address only (a port the Service and the public never reach); "
         "/metrics on --listen is then 404",
         [](ServiceOptions& o, const std::string& v) {
             if (trim(v).empty()) {
                 o.metrics_port = -1;
                 return;
             }
             ServiceOptions t;
             parse_listen(v, t);
             if (t.port == 0) throw OptionError("the metrics port must be given (not 0)");
             o.metrics_host = t.host;
             o.metrics_port = t.port;
         }},
        {"cache-dir", "DIR", [](const ServiceOptions&) { return std::string("$XDG_CACHE_HOME/cambium/assets"); },
         "disk cache folder (created if missing; kept across restarts)",
         [](ServiceOptions& o, const std::string& v) {
             if (trim(v).empty()) throw OptionError("must not be empty");
             o.cache_dir = v;
         }},
        {"cache-memory-bytes", "BYTES", [](const ServiceOptions& o) { return fmt_bytes(o.cache_memory_bytes); },
         "bound of the in-memory LRU (payload + metadata bytes)",
         [](ServiceOptions& o, const std::string& v) { o.cache_memory_bytes = parse_bytes(v); }},
        {"cache-disk-bytes", "BYTES", [](const ServiceOptions& o) { return fmt_bytes(o.cache_disk_bytes); },
         "bound of the disk store (file bytes, LRU eviction)",
         [](ServiceOptions& o, const std::string& v) { o.cache_disk_bytes = parse_bytes(v); }},
        {"redis", "URL", [](const ServiceOptions&) { return std::string("(none: local cache only)"); },
         "shared cache tier and cross-replica single flight: redis://HOST:PORT[/DB] (docs/operations.md)",
         [](ServiceOptions& o, const std::string& v) {
             const std::string t = trim(v);
             if (!t.empty() && t.rfind("redis://", 0) != 0) throw OptionError("expected redis://HOST:PORT[/DB]");
             o.redis_url = t;
         }},
        {"redis-password-file", "FILE", [](const ServiceOptions&) { return std::string("(none: no AUTH)"); },
         "with --redis: a file whose first line is the password Redis wants (AUTH on every connection; "
         "read at start, a Kubernetes Secret mounted as a file)",
         [](ServiceOptions& o, const std::string& v) { o.redis_password_file = trim(v); }},
        {"redis-max-blob-bytes", "BYTES", [](const ServiceOptions& o) { return fmt_bytes(o.redis_max_blob_bytes); },
         "assets bigger than this are not put in Redis (they stay in the local tiers)",
         [](ServiceOptions& o, const std::string& v) { o.redis_max_blob_bytes = parse_bytes(v); }},
        {"redis-secret-file", "PATH", [](const ServiceOptions& o) { return o.redis_secret_file.empty() ? std::string("(none: blobs bound to their key, unsigned)") : o.redis_secret_file; },
         "with --redis: file holding the secret (the same on every replica) that signs shared blobs (HMAC-SHA256); unsigned blobs are refused",
         [](ServiceOptions& o, const std::string& v) { o.redis_secret_file = v; }},
        {"redis-timeout", "SECONDS", [](const ServiceOptions& o) { return fmt_num(o.redis_timeout_s) + "s"; },
         "per Redis command (connect: a quarter of it); past it Redis counts as down for a backoff",
         [](ServiceOptions& o, const std::string& v) { o.redis_timeout_s = parse_seconds(v); }},
        {"replica", "NAME", [](const ServiceOptions&) { return std::string("<host name>-<pid>"); },
         "this replica's name in Redis leases and logs",
         [](ServiceOptions& o, const std::string& v) { o.replica = trim(v); }},
        {"workers", "N", [](const ServiceOptions& o) { return std::to_string(o.workers); },
         "concurrent computes (mesh and field); each already uses every core",
         [](ServiceOptions& o, const std::string& v) { o.workers = unsigned(parse_count(v, 1, 256)); }},
        {"queue", "N", [](const ServiceOptions& o) { return std::to_string(o.queue); },
         "computes that may wait for a worker; beyond it requests get 503 + Retry-After",
         [](ServiceOptions& o, const std::string& v) { o.queue = unsigned(parse_count(v, 0, 100000)); }},
        {"max-waiting", "N", [](const ServiceOptions& o) { return std::to_string(o.max_waiting); },
         "requests blocked on a compute at once (joiners of an identical compute included); beyond it 503",
         [](ServiceOptions& o, const std::string& v) { o.max_waiting = unsigned(parse_count(v, 1, 100000)); }},
        {"http-threads", "N", [](const ServiceOptions& o) { return std::to_string(o.http_threads); },
         "connection threads; keep it above max-waiting so /healthz always has one",
         [](ServiceOptions& o, const std::string& v) { o.http_threads = unsigned(parse_count(v, 2, 100000)); }},
        {"cl-platform", "P", [](const ServiceOptions&) { return std::string("all"); },
         "OpenCL platform: index or case-insensitive name substring",
         [](ServiceOptions& o, const std::string& v) { o.cl_platform = trim(v); }},
        {"cl-device", "LIST", [](const ServiceOptions&) { return std::string("all"); },
         "OpenCL devices to open: comma-separated indices or case-insensitive name substrings, or all; "
         "interactive requests run on the first, batch work on all of them",
         [](ServiceOptions& o, const std::string& v) { o.cl_device = trim(v); }},
        {"time-budget", "SECONDS", [](const ServiceOptions& o) { return fmt_num(o.time_budget_s) + "s"; },
         "per-request time budget (arrival to answer); past it 504",
         [](ServiceOptions& o, const std::string& v) { o.time_budget_s = parse_seconds(v); }},
        {"operations-dir", "DIR", [](const ServiceOptions&) { return std::string("<cache-dir>/operations"); },
         "folder of the persisted batch operations (kept across restarts)",
         [](ServiceOptions& o, const std::string& v) {
             if (trim(v).empty()) throw OptionError("must not be empty");
             o.operations_dir = v;
         }},
        {"operation-ttl", "SECONDS", [](const ServiceOptions& o) { return fmt_num(o.operation_ttl_s) + "s"; },
         "a finished batch operation is kept (and served) this long, then deleted",
         [](ServiceOptions& o, const std::string& v) { o.operation_ttl_s = parse_seconds(v); }},
        {"max-batches", "N", [](const ServiceOptions& o) { return std::to_string(o.max_batches); },
         "unfinished batch operations at once; beyond it POST /v1/batches gets 503 + Retry-After",
         [](ServiceOptions& o, const std::string& v) { o.max_batches = unsigned(parse_count(v, 1, 100000)); }},
        {"max-batch-instances", "N", [](const ServiceOptions& o) { return std::to_string(o.max_batch_instances); },
         "trees (instances) per batch; beyond it 422 limit-exceeded",
         [](ServiceOptions& o, const std::string& v) { o.max_batch_instances = parse_count(v, 1, 100000000); }},
        {"max-batch-trees", "N", [](const ServiceOptions& o) { return std::to_string(o.max_batch_trees); },
         "distinct trees per batch; beyond it 422 limit-exceeded",
         [](ServiceOptions& o, const std::string& v) { o.max_batch_trees = parse_count(v, 1, 1000000); }},
        {"max-batch-work", "N", [](const ServiceOptions& o) { return fmt_num(o.max_batch_work); },
         "parsing work per batch: L-system and skeleton work units, about 4 ns each (docs/http.md); beyond it 422 limit-exceeded",
         [](ServiceOptions& o, const std::string& v) { o.max_batch_work = parse_amount(v, 1e3, 1e13); }},
        {"max-batch-cost", "N", [](const ServiceOptions& o) { return fmt_num(o.max_batch_cost); },
         "estimated narrow-band voxels of a batch's distinct trees together; beyond it 422 limit-exceeded",
         [](ServiceOptions& o, const std::string& v) { o.max_batch_cost = parse_amount(v, 1, 1e15); }},
        {"max-scene-leaves", "N", [](const ServiceOptions& o) { return fmt_num(o.max_scene_leaves); },
         "estimated leaf instances of a batch's scene (each tree's leaves x its placements, summed; about 28 bytes "
         "each); beyond it 422 limit-exceeded",
         [](ServiceOptions& o, const std::string& v) { o.max_scene_leaves = parse_amount(v, 0, 1e9); }},
        {"plan-threads", "N", [](const ServiceOptions& o) { return std::to_string(o.plan_threads); },
         "threads that plan (parse and expand) submitted batches, off the connection threads",
         [](ServiceOptions& o, const std::string& v) { o.plan_threads = unsigned(parse_count(v, 1, 64)); }},
        {"plan-timeout", "SECONDS", [](const ServiceOptions& o) { return fmt_num(o.plan_timeout_s) + "s"; },
         "a batch not planned this long after it arrived gets 503 + Retry-After",
         [](ServiceOptions& o, const std::string& v) { o.plan_timeout_s = parse_seconds(v); }},
        {"max-operations", "N", [](const ServiceOptions& o) { return std::to_string(o.max_operations); },
         "finished batch operations kept (before their ttl); beyond it the oldest finished are deleted",
         [](ServiceOptions& o, const std::string& v) { o.max_operations = parse_count(v, 1, 100000000); }},
        {"max-operations-bytes", "BYTES", [](const ServiceOptions& o) { return fmt_bytes(o.max_operations_bytes); },
         "bytes of the finished operations' files; beyond it the oldest finished are deleted (all operation files count in --cache-disk-bytes)",
         [](ServiceOptions& o, const std::string& v) { o.max_operations_bytes = parse_bytes(v); }},
        {"admin-token-file", "PATH", [](const ServiceOptions& o) { return o.admin_token_file.empty() ? std::string("(none: GET /v1/operations is 403)") : o.admin_token_file; },
         "file holding the operators' bearer token (GET /v1/operations, cancelling any operation); read at start",
         [](ServiceOptions& o, const std::string& v) { o.admin_token_file = v; }},
        {"batch-claim-idle", "SECONDS", [](const ServiceOptions& o) { return fmt_num(o.batch_claim_idle_s) + "s"; },
         "with --redis: a batch item whose replica stopped renewing it this long is taken over by another",
         [](ServiceOptions& o, const std::string& v) { o.batch_claim_idle_s = parse_seconds(v); }},
        {"max-body-bytes", "BYTES", [](const ServiceOptions& o) { return fmt_bytes(o.max_body_bytes); },
         "request body limit, chunked bodies included; beyond it 413",
         [](ServiceOptions& o, const std::string& v) {
             o.max_body_bytes = parse_bytes(v);
             if (o.max_body_bytes == 0) throw OptionError("must be > 0");
         }},
        {"max-internodes", "N", [](const ServiceOptions& o) { return std::to_string(o.max_internodes); },
         "internodes per spec; beyond it 422 limit-exceeded",
         [](ServiceOptions& o, const std::string& v) { o.max_internodes = parse_count(v, 1, 100000000); }},
        {"max-points", "N", [](const ServiceOptions& o) { return std::to_string(o.max_points); },
         "points per POST /v1/field; beyond it 422 limit-exceeded",
         [](ServiceOptions& o, const std::string& v) { o.max_points = parse_count(v, 0, 100000000); }},
        {"max-voxels", "N", [](const ServiceOptions& o) { return fmt_num(o.max_voxels); },
         "estimated narrow-band voxels per mesh (docs/spec.md); beyond it 422 limit-exceeded",
         [](ServiceOptions& o, const std::string& v) {
             double d = 0;
             std::string unit;
             if (!split_number(v, d, unit) || !unit.empty() || d < 1)
                 throw OptionError("expected a number >= 1, got \"" + v + "\"");
             o.max_voxels = d;
         }},
        {"read-timeout", "SECONDS", [](const ServiceOptions& o) { return fmt_num(o.read_timeout_s) + "s"; },
         "socket read timeout while a request arrives",
         [](ServiceOptions& o, const std::string& v) { o.read_timeout_s = parse_seconds(v); }},
        {"write-timeout", "SECONDS", [](const ServiceOptions& o) { return fmt_num(o.write_timeout_s) + "s"; },
         "socket write timeout while a response leaves",
         [](ServiceOptions& o, const std::string& v) { o.write_timeout_s = parse_seconds(v); }},
        {"keep-alive-timeout", "SECONDS", [](const ServiceOptions& o) { return fmt_num(o.keep_alive_timeout_s) + "s"; },
         "idle keep-alive connections are closed after this",
         [](ServiceOptions& o, const std::string& v) { o.keep_alive_timeout_s = parse_seconds(v); }},
        {"keep-alive-max", "N", [](const ServiceOptions& o) { return std::to_string(o.keep_alive_max); },
         "requests served on one connection before it is closed",
         [](ServiceOptions& o, const std::string& v) { o.keep_alive_max = unsigned(parse_count(v, 1, 100000000)); }},
        {"header-timeout", "SECONDS", [](const ServiceOptions& o) { return fmt_num(o.header_timeout_s) + "s"; },
         "the request line and headers must arrive within this of the first byte; else 408, closed",
         [](ServiceOptions& o, const std::string& v) { o.header_timeout_s = parse_seconds(v); }},
        {"request-timeout", "SECONDS", [](const ServiceOptions& o) { return fmt_num(o.request_timeout_s) + "s"; },
         "the whole request (headers and body) must arrive within this of its first byte; else 408, closed",
         [](ServiceOptions& o, const std::string& v) { o.request_timeout_s = parse_seconds(v); }},
        {"max-header-bytes", "BYTES", [](const ServiceOptions& o) { return fmt_bytes(o.max_header_bytes); },
         "request line and headers; beyond it 431, closed",
         [](ServiceOptions& o, const std::string& v) {
             o.max_header_bytes = parse_bytes(v);
             if (o.max_header_bytes < 1024 || o.max_header_bytes > (64ull << 20))
                 throw OptionError("expected a size in [1KiB, 64MiB], got \"" + v + "\"");
         }},
        {"max-connections", "N", [](const ServiceOptions& o) { return std::to_string(o.max_connections); },
         "open connections (idle and slow ones included); beyond it 503 and closed at once",
         [](ServiceOptions& o, const std::string& v) { o.max_connections = unsigned(parse_count(v, 1, 1000000)); }},
        {"cors-origins", "LIST", [](const ServiceOptions&) { return std::string("(none: CORS off)"); },
         "comma-separated allowed origins (https://app.example.com), or *",
         [](ServiceOptions& o, const std::string& v) { o.cors_origins = parse_list(v); }},
        {"access-log", "BOOL", [](const ServiceOptions& o) { return std::string(o.access_log ? "true" : "false"); },
         "log one line per request on stderr",
         [](ServiceOptions& o, const std::string& v) { o.access_log = parse_bool(v); }},
        {"supervise", "BOOL", [](const ServiceOptions& o) { return std::string(o.supervise ? "true" : "false"); },
         "run as a supervisor that owns the socket and restarts a crashed or hung serving process "
         "(--no-supervise = --supervise false: one process, for debugging)",
         [](ServiceOptions& o, const std::string& v) { o.supervise = parse_bool(v); }},
        {"watchdog-grace", "SECONDS", [](const ServiceOptions& o) { return fmt_num(o.watchdog_grace_s) + "s"; },
         "a request's compute still running this long past the time budget makes the serving process "
         "exit (status 70) to be restarted",
         [](ServiceOptions& o, const std::string& v) { o.watchdog_grace_s = parse_seconds(v); }},
        {"heartbeat-timeout", "SECONDS", [](const ServiceOptions& o) { return fmt_num(o.heartbeat_timeout_s) + "s"; },
         "the supervisor SIGKILLs (and restarts) a serving process that has not heartbeated this long",
         [](ServiceOptions& o, const std::string& v) { o.heartbeat_timeout_s = parse_seconds(v); }},
        {"debug-compute-delay-ms", "MS", [](const ServiceOptions& o) { return std::to_string(o.debug_compute_delay_ms); },
         "testing only: every compute sleeps this long first",
         [](ServiceOptions& o, const std::string& v) { o.debug_compute_delay_ms = unsigned(parse_count(v, 0, 3600000)); }},
    };
    return f;
}

std::string env_name(const std::string& flag) {
    std::string e = "CAMBIUM_";
    for (char c : flag) e += c == '-' ? '_' : char(std::toupper((unsigned char)c));
    return e;
}

}  // namespace

EnvLookup process_env() {
    return [](const std::string& name) -> std::optional<std::string> {
        const char* v = std::getenv(name.c_str());
        if (!v) return std::nullopt;
        return std::string(v);
    };
}

uint64_t parse_bytes(const std::string& text) {
    double v = 0;
    std::string unit;
    if (!split_number(text, v, unit) || v < 0) throw OptionError("expected a byte size such as 256MiB, got \"" + text + "\"");
    double mul = 1;
    if (unit.empty() || unit == "b") mul = 1;
    else if (unit == "k" || unit == "kb" || unit == "kib") mul = 1024.0;
    else if (unit == "m" || unit == "mb" || unit == "mib") mul = 1024.0 * 1024;
    else if (unit == "g" || unit == "gb" || unit == "gib") mul = 1024.0 * 1024 * 1024;
    else if (unit == "t" || unit == "tb" || unit == "tib") mul = 1024.0 * 1024 * 1024 * 1024;
    else throw OptionError("unknown size unit \"" + unit + "\" in \"" + text + "\" (use B, KiB, MiB, GiB, TiB)");
    const double b = std::floor(v * mul);
    if (!(b < 1.8e19)) throw OptionError("size too large: \"" + text + "\"");
    return uint64_t(b);
}

double parse_seconds(const std::string& text) {
    double v = 0;
    std::string unit;
    if (!split_number(text, v, unit) || v <= 0) throw OptionError("expected a positive duration such as 30s, got \"" + text + "\"");
    if (unit.empty() || unit == "s") return v;
    if (unit == "ms") return v / 1000;
    if (unit == "m" || unit == "min") return v * 60;
    if (unit == "h") return v * 3600;
    throw OptionError("unknown duration unit \"" + unit + "\" in \"" + text + "\" (use ms, s, m, h)");
}

std::string default_cache_dir(const EnvLookup& env) {
    if (auto x = env("XDG_CACHE_HOME"); x && !x->empty()) return *x + "/cambium/assets";
    if (auto h = env("HOME"); h && !h->empty()) return *h + "/.cache/cambium/assets";
    return "/tmp/cambium-assets-" + std::to_string(::getuid());
}

ServiceOptions parse_options(int argc, const char* const* argv, const EnvLookup& env) {
    ServiceOptions o;
    // Environment first, then flags on top.
    for (const Flag& f : flags()) {
        const std::string name = env_name(f.name);
        if (auto v = env(name)) {
            try {
                f.set(o, *v);
            } catch (const OptionError& e) {
                throw OptionError(name + ": " + e.what());
            }
        }
    }
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--help" || a == "-h") {
            o.help = true;
            continue;
        }
        if (a == "--no-supervise") {
            o.supervise = false;
            continue;
        }
        if (a == "--version") {
            o.version = true;
            continue;
        }
        if (a.rfind("--", 0) != 0) throw OptionError("unexpected argument \"" + a + "\" (flags start with --)");
        std::string name = a.substr(2), value;
        bool has_value = false;
        if (const size_t eq = name.find('='); eq != std::string::npos) {
            value = name.substr(eq + 1);
            name = name.substr(0, eq);
            has_value = true;
        }
        const Flag* flag = nullptr;
        for (const Flag& f : flags())
            if (name == f.name) flag = &f;
        if (!flag) throw OptionError("unknown flag --" + name + " (see --help)");
        if (!has_value) {
            if (i + 1 >= argc) throw OptionError("--" + name + " needs a value (" + flag->arg + ")");
            value = argv[++i];
        }
        try {
            flag->set(o, value);
        } catch (const OptionError& e) {
            throw OptionError("--" + name + ": " + e.what());
        }
    }
    if (o.cache_dir.empty()) o.cache_dir = default_cache_dir(env);
    if (o.operations_dir.empty()) o.operations_dir = o.cache_dir + "/operations";
    return o;
}

std::string usage_text() {
    std::ostringstream ss;
    const ServiceOptions d;
    ss << "usage: cambiumd [FLAGS]\n"
          "Serves the Cambium REST API (docs/http.md). Every flag has an environment variable;\n"
          "a flag wins over its variable.\n\n";
    for (const Flag& f : flags()) {
        std::string left = std::string("  --") + f.name + " " + f.arg;
        ss << left;
        if (left.size() < 34) ss << std::string(34 - left.size(), ' ');
        else ss << "\n" << std::string(34, ' ');
        ss << f.help << "\n" << std::string(34, ' ') << "env " << env_name(f.name) << ", default " << f.def(d) << "\n";
    }
    ss << "  --help, --version\n";
    return ss.str();
}

}  // namespace cambium::http

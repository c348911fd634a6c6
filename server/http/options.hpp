// cambiumd configuration: command-line flags, each with an environment-variable
// equivalent, and the documented defaults (docs/http.md lists the same table).
//
// Contract: parse_options() never exits and never reads anything but argv and the
// environment callback it is given. A flag wins over its environment variable, which wins
// over the default. Every flag is `--name VALUE` or `--name=VALUE`; its variable is
// CAMBIUM_ + the name upper-cased with '-' as '_' (--cache-dir -> CAMBIUM_CACHE_DIR).
// Bad values throw OptionError naming the flag (or variable) and the value.
#pragma once
#include <cstdint>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace cambium::http {

struct OptionError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

struct ServiceOptions {
    // Network
    std::string host = "127.0.0.1";
    int port = 8080;                       // 0 = any free port (the bound one is printed)
    // --metrics-listen: GET /metrics on this address only (and 404 on --listen); port -1:
    // none, /metrics on --listen
    std::string metrics_host;
    int metrics_port = -1;
    unsigned http_threads = 64;            // connection threads (one per request being read or answered)
    double read_timeout_s = 30;            // per socket read while receiving a request
    double write_timeout_s = 30;           // per socket write while sending a response
    double keep_alive_timeout_s = 5;       // idle keep-alive connection lifetime
    unsigned keep_alive_max = 1000;        // requests per connection before it is closed
    double header_timeout_s = 10;          // request line + headers, from the request's first byte
    double request_timeout_s = 60;         // the whole request (headers + body), from its first byte
    uint64_t max_header_bytes = 64 << 10;  // request line + headers
    unsigned max_connections = 512;        // open connections (idle and slow ones included)
    std::vector<std::string> cors_origins; // allowed Origin values; "*" = any; empty = CORS off

    // Cache
    std::string cache_dir;                 // default: default_cache_dir()
    uint64_t cache_memory_bytes = 256ull << 20;
    uint64_t cache_disk_bytes = 4ull << 30;

    // Shared tier (scale-out): empty = local cache only
    std::string redis_url;                 // redis://HOST:PORT[/DB]
    std::string redis_password_file;       // its first line is sent with AUTH; empty: no AUTH
    uint64_t redis_max_blob_bytes = 64ull << 20;  // bigger assets stay local
    double redis_timeout_s = 1;            // per command (connect: a quarter of it)
    std::string redis_secret_file;         // HMAC key of the shared blobs (all replicas the same)
    std::string replica;                   // name in leases and logs; default host name + pid

    // Compute
    unsigned workers = 1;                  // concurrent computes (each uses every core)
    unsigned queue = 16;                   // computes waiting beyond the running ones
    unsigned max_waiting = 48;             // requests blocked on a compute (incl. joiners)
    std::string cl_platform;               // index or name substring; empty = every platform
    std::string cl_device;                 // comma-separated indices / name substrings, or
                                           // empty = every device (work is scheduled over them)
    double time_budget_s = 120;            // per request, from arrival to the answer

    // Batch operations (POST /v1/batches)
    std::string operations_dir;            // default: <cache_dir>/operations
    double operation_ttl_s = 86400;        // a finished operation is kept this long
    unsigned max_batches = 16;             // unfinished operations at once; 503 beyond
    uint64_t max_batch_instances = 100000; // trees per batch
    uint64_t max_batch_trees = 1000;       // distinct trees per batch
    double max_batch_work = 1e9;           // parsing work units per batch (spec::ParseBudget)
    double max_batch_cost = 2e10;          // summed estimated voxels of a batch's distinct trees
    double max_scene_leaves = 4e6;         // a batch scene's leaf instances (leaves x placements)
    unsigned plan_threads = 1;             // threads that plan batches (off the connection threads)
    double plan_timeout_s = 10;            // arrival to plan; past it 503
    double batch_claim_idle_s = 30;        // --redis: a batch item idle this long is taken over
    uint64_t max_operations = 1000;        // finished operations kept; the oldest go first
    uint64_t max_operations_bytes = 64ull << 20;  // their files' bytes
    std::string admin_token_file;          // operators' bearer token (GET /v1/operations, any DELETE)

    // Request limits
    uint64_t max_body_bytes = 64ull << 20;
    uint64_t max_internodes = 200000;
    uint64_t max_points = 100000;          // points per POST /v1/field
    double max_voxels = 1e9;               // estimated narrow-band voxels per mesh

    // Process model (docs/operations.md): a supervisor process owns the listening socket
    // and restarts the serving process when it crashes, hangs or stops heartbeating.
    bool supervise = true;                 // --supervise false / --no-supervise: one process
    double watchdog_grace_s = 60;          // a compute past time_budget + this: process restart
    double heartbeat_timeout_s = 10;       // supervisor SIGKILLs a serving process this silent
    // Set by cambiumd's main() in the serving process, not flags: the inherited listening
    // socket (-1 = bind() makes one) and the supervisor's restart counts by reason.
    int listen_fd = -1;
    bool supervised = false;
    uint64_t restarts_crash = 0, restarts_watchdog = 0, restarts_heartbeat = 0, restarts_exit = 0;

    bool access_log = false;               // one line per request on stderr
    unsigned debug_compute_delay_ms = 0;   // testing only: each compute sleeps first

    bool help = false, version = false;
};

using EnvLookup = std::function<std::optional<std::string>(const std::string&)>;
EnvLookup process_env();  // std::getenv

// Parses argv[1..argc) and the environment. Throws OptionError.
ServiceOptions parse_options(int argc, const char* const* argv, const EnvLookup& env = process_env());

// The usage text: every flag, its variable, default and meaning.
std::string usage_text();

// $XDG_CACHE_HOME/cambium/assets, $HOME/.cache/cambium/assets or /tmp/cambium-assets-<uid>.
std::string default_cache_dir(const EnvLookup& env = process_env());

// "1048576", "64KiB", "64k", "256MiB", "256M", "4GiB", "4G" (k/M/G are powers of 1024
// too: sizes of memory and disk). Throws OptionError.
uint64_t parse_bytes(const std::string& text);
// "120", "120s", "500ms", "2m". Throws OptionError.
double parse_seconds(const std::string& text);

}  // namespace cambium::http

// The Redis tier (cambiumd --redis redis://HOST:PORT[/DB]): a cache shared by replicas and
// cross-replica single flight, over hiredis.
//
// Why blobs in Redis (and not metadata in Redis with blobs on shared storage): replicas
// then share nothing but Redis (no shared filesystem to provision, mount or lock in
// Kubernetes), Redis bounds the shared tier itself (maxmemory with allkeys-lru evicts
// the least recently used asset), and a hit is one round trip. Assets are 0.05-10 MB;
// one bigger than max_blob_bytes (default 64 MiB) stays local only. Each blob is
// "CAMBIUM-REDIS-2\n" + {"key", "meta", "sha256", "size"[, "mac"]} + "\n" + payload under
// cambium:blob:<key>, verified on every read: the key in the header must be the key it was
// read for (a blob copied under another key is refused), the size and SHA-256 must match,
// and with a secret (--redis-secret-file) "mac" must be HMAC-SHA256(secret, the header
// without "mac"), so that only holders of the secret can write a blob any replica serves.
// A bad blob (or a version 1 blob, which names no key) is deleted and counted, never
// served.
//
// Single flight across replicas: before computing a key that no tier has, a replica takes
// the lease cambium:lease:<key> with SET NX PX (lease_s, 10 s, renewed every lease_s / 3 while the
// compute runs, released by a compare-and-delete script); a replica that finds the lease
// taken polls for the blob and computes itself only when the lease disappears without a
// blob (its holder died or failed).
//
// Degradation: every command has a connect and a command timeout (default 0.25 s / 1 s).
// After a failure the tier is "down" for a backoff (0.5 s doubling to 8 s) during which it
// is skipped without a network call: lookups are local misses, puts stay local, leases are
// granted locally. Transitions are logged once on stderr and counted (Stats). Nothing that
// can be computed locally fails because Redis is down or slow.
//
// Contract: thread-safe (a pool of connections, one per concurrent caller). Construction
// never connects (a bad URL throws std::invalid_argument).
#pragma once
#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "cache/store.hpp"

struct redisContext;

namespace cambium::cache {

struct RedisOptions {
    std::string url;                   // redis://HOST:PORT[/DB]
    std::string password;              // sent with AUTH on every new connection when not empty
    double connect_timeout_s = 0.25;
    double command_timeout_s = 1.0;
    uint64_t max_blob_bytes = 64ull << 20;
    double lease_s = 10;               // renewed every third of it while the compute runs
    std::string replica;               // this process's name in leases and logs
    std::string secret;                // HMAC key of the blobs (empty: key-bound, unsigned)
};

// One reply: string/status/error text, integer, array elements; nil.
struct RedisReply {
    enum Type { nil, string, integer, array, status, error } type = nil;
    std::string str;
    long long integer_value = 0;
    std::vector<RedisReply> elements;
};

class Redis {
public:
    explicit Redis(RedisOptions opt);
    ~Redis();
    Redis(const Redis&) = delete;
    Redis& operator=(const Redis&) = delete;

    // One command; nullopt when the tier is down, the connection fails or times out (an
    // error reply is returned as a reply of type error, and counted).
    // timeout_s > 0 replaces the command timeout for this command (blob transfers: their
    // size over the network takes longer than a round trip).
    std::optional<RedisReply> command(const std::vector<std::string>& argv, double timeout_s = 0);
    bool up() const;  // not in a backoff
    const RedisOptions& options() const { return opt_; }
    std::string where() const { return host_ + ":" + std::to_string(port_); }

    struct Stats {
        uint64_t commands = 0, failures = 0, skipped = 0, error_replies = 0, down_transitions = 0;
    };
    Stats stats() const;

private:
    redisContext* acquire();
    void release(redisContext* c, bool broken);
    void mark_down(const std::string& why);

    RedisOptions opt_;
    std::string host_;
    int port_ = 6379, db_ = 0;
    mutable std::mutex mu_;
    std::vector<redisContext*> idle_;
    std::chrono::steady_clock::time_point down_until_{};
    double backoff_s_ = 0;
    bool down_ = false;
    Stats st_;
};

// The Store's remote tier on Redis (see the file comment).
class RedisTier : public RemoteTier {
public:
    explicit RedisTier(std::shared_ptr<Redis> redis);
    std::optional<Entry> get(const std::string& key) override;
    bool put(const std::string& key, const Entry& e) override;
    Lease lease(const std::string& key) override;
    bool lease_held(const std::string& key) override;
    void renew(const std::string& key, const std::string& token) override;
    void release(const std::string& key, const std::string& token) override;
    bool available() const override { return redis_->up(); }
    double lease_seconds() const override { return redis_->options().lease_s; }
    std::string describe() const override { return "redis " + redis_->where(); }
    RemoteStats stats() const override;
    Redis& redis() { return *redis_; }

private:
    std::shared_ptr<Redis> redis_;
    std::atomic<uint64_t> hits_{0}, misses_{0}, puts_{0}, too_big_{0}, corrupt_{0}, leases_{0}, lease_waits_{0};
};

}  // namespace cambium::cache

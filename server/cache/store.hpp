// Cache: results keyed by RequestKey::key (64-char lowercase hex SHA-256).
//
// Two tiers: an in-memory LRU bounded in bytes, over a disk content-addressed store
// bounded in bytes. Disk files live at <dir>/<key[0:2]>/<key>.cbm and hold (version 2)
//   "CAMBIUM-CACHE-2\n"
//   one JSON line {"key": ..., "meta": ..., "sha256": <hex of payload>, "size": <payload bytes>
//                  [, "gzip": {"sha256": <hex of the gzip copy>, "size": <its bytes>}]}
//   the payload bytes (the identity representation), then the gzip copy's bytes when the
//   header names one (Entry::gzip; named only when it is smaller than the payload, so
//   0 < gzip size < size). The file is exactly magic + header line + size + gzip size bytes.
// Version 1 ("CAMBIUM-CACHE-1\n", before gzip copies) is the same without "gzip": it is
// still read (served without a gzip copy); a version 1 reader deletes version 2 files
// as corrupt (a miss, then a recompute), never serves them.
// Files are written to a temp file in the same folder, fsync'ed, then renamed (atomic),
// so readers (this process or another sharing the folder) never see partial files.
// Every disk read verifies the length and the SHA-256 of the payload and of the gzip copy;
// a bad file is deleted and counted as corrupt.
// Disk LRU order is the file mtime (hits touch it), so it survives restarts.
//
// Contract: thread-safe. Keys that fail valid_key() are programming errors: get/put/
// get_or_compute throw std::invalid_argument for them, and they never reach a path.
// Disk write failures (full disk, permissions) are not thrown: the entry stays in memory,
// Stats::disk_write_errors counts them, a line on stderr names the error, and the temp
// file is removed (no partial file is left). Disk accounting is per process: with two
// processes on one folder each bounds what it knows of (files it wrote, found at startup
// or read), and removals by the other are noticed on the next access.
#pragma once
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include <nlohmann/json.hpp>

namespace cambium::cache {

struct Entry {
    std::shared_ptr<const std::vector<uint8_t>> bytes;  // never null in entries the Store returns
    nlohmann::json meta;                                 // small JSON (format, counts, bounds, timings)
    // The gzip copy of `bytes` (RFC 1952, one member, mtime 0: the same bytes on every
    // replica), made once when the entry is put (add_gzip); null when it would not be
    // smaller, for PNGs (already deflated) and for an empty payload.
    std::shared_ptr<const std::vector<uint8_t>> gzip;
};

// Sets e.gzip when it is null and a gzip copy of e.bytes (zlib level 6) is smaller; what
// Store::put does to every entry (get_or_compute's result carries it too). PNG entries
// (meta "format": "png") are skipped. Throws std::runtime_error when zlib fails.
void add_gzip(Entry& e);
// Inflates a gzip stream (for tests and clients); throws std::runtime_error when malformed.
std::vector<uint8_t> gunzip(const std::vector<uint8_t>& gz);

struct Options {
    std::string dir;                        // cache folder; created if missing
    // Memory tier bound: what entries hold, payload + gzip copy + meta.dump() sizes (a
    // compressible payload costs more than its size; an incompressible one keeps no copy).
    uint64_t memory_bytes = 256ull << 20;
    uint64_t disk_bytes = 4ull << 30;       // disk tier bound (file sizes, gzip part included)
};

// A tier shared by replicas behind the local ones (cache/redis.hpp: RedisTier). Lookups
// that miss memory and disk ask it; puts go to it too; get_or_compute takes its lease
// before computing so that replicas compute a key once. Every method degrades instead of
// throwing: unavailable = a miss, a failed put, a lease granted locally.
struct RemoteStats {
    uint64_t hits = 0, misses = 0, puts = 0, too_big = 0, corrupt = 0, leases = 0, lease_waits = 0;
    uint64_t commands = 0, failures = 0, skipped = 0, down_transitions = 0;
    bool up = false;
};
class RemoteTier {
public:
    struct Lease {
        enum State { granted, held_elsewhere, unavailable } state = unavailable;
        std::string token;
    };
    virtual ~RemoteTier() = default;
    virtual std::optional<Entry> get(const std::string& key) = 0;
    virtual bool put(const std::string& key, const Entry& e) = 0;
    virtual Lease lease(const std::string& key) = 0;
    virtual bool lease_held(const std::string& key) = 0;  // false when unavailable
    virtual void renew(const std::string& key, const std::string& token) = 0;
    virtual void release(const std::string& key, const std::string& token) = 0;
    virtual bool available() const = 0;
    virtual double lease_seconds() const = 0;  // a lease's lifetime; renewed every third of it
    virtual std::string describe() const = 0;
    virtual RemoteStats stats() const = 0;
};

struct Stats {
    uint64_t memory_hits = 0, disk_hits = 0, misses = 0;
    uint64_t remote_hits = 0;     // found in the remote tier (then kept locally too)
    uint64_t remote_waits = 0;    // computes that waited for another replica's lease
    uint64_t memory_evictions = 0, disk_evictions = 0, corrupt = 0;
    uint64_t memory_bytes = 0, disk_bytes = 0, memory_entries = 0, disk_entries = 0;
    uint64_t computes = 0, waits = 0;  // get_or_compute: compute() runs / callers that joined a flight
    uint64_t disk_write_errors = 0;
};

class Store {
public:
    // Creates dir (mkdir -p), scans existing files to rebuild the disk index (LRU order
    // from mtime), removes stale temp files (owner process gone, or older than 10 min),
    // and evicts down to disk_bytes. Throws std::runtime_error if dir cannot be created.
    explicit Store(Options o);
    ~Store();
    Store(const Store&) = delete;
    Store& operator=(const Store&) = delete;

    // Exactly 64 lowercase hex chars: the only keys ever used to build paths.
    static bool valid_key(std::string_view k);

    // Memory LRU, then disk (verified; corrupt -> file deleted, counted, nullopt).
    // Disk hits are promoted into memory and touch the file's mtime.
    std::optional<Entry> get(const std::string& key);

    // Stores in memory and on disk, evicting LRU entries beyond the bounds. An entry
    // bigger than a tier's bound is not stored in that tier. e.bytes null = empty payload.
    // Makes the gzip copy (add_gzip) unless e has one, and returns the entry as stored
    // (with it). The remote tier gets the payload and meta only (replicas make the same
    // copy: deterministic bytes).
    Entry put(const std::string& key, const Entry& e);
    // put() without the remote tier (what a remote hit is kept as locally).
    Entry put_local(const std::string& key, const Entry& e);

    // Drops key from both tiers (and its file); a no-op when absent.
    void erase(const std::string& key);

    // Single flight: the first caller for a key looks it up, else runs compute() (outside
    // any lock) and puts the result; concurrent callers for the same key wait and get the
    // same Entry (or the same exception rethrown; but when the leader's compute threw
    // cambium::Cancelled, a waiter runs its own compute instead). Nothing is cached on exception, so a
    // later call retries. *hit is set true when the entry came from a tier (for waiters:
    // when the leader's did), false when it was computed.
    Entry get_or_compute(const std::string& key, const std::function<Entry()>& compute, bool* hit = nullptr);

    Stats stats() const;
    bool writable() const { return write_problem().empty(); }
    // "" when a file can be created and written in dir now (for /readyz), else why not
    // (strerror of the failing call: "Read-only file system", "No space left on device").
    std::string write_problem() const;

    // The shared tier (set once, before the store is used by other threads).
    void set_remote(std::shared_ptr<RemoteTier> remote) { remote_ = std::move(remote); }
    RemoteTier* remote() const { return remote_.get(); }
    // How long get_or_compute waits for another replica's lease before computing anyway.
    void set_remote_wait(double seconds) { remote_wait_s_ = seconds; }
    const Options& options() const { return opt_; }
    // Bytes of disk_bytes that others use (the batch operations' files): the disk tier
    // keeps to disk_bytes minus them, evicting LRU entries at once when they grow.
    void set_reserved_disk_bytes(uint64_t bytes);
    uint64_t reserved_disk_bytes() const { return reserved_disk_.load(); }

private:
    uint64_t disk_bound() const;  // disk_bytes less the reserved bytes
    void evict_to_bound_locked(std::vector<std::string>& victims);
    std::optional<Entry> lookup(const std::string& key, bool count_miss);
    struct MemItem {
        Entry entry;
        uint64_t size;
        std::list<std::string>::iterator lru;
    };
    struct DiskItem {
        uint64_t size;
        std::list<std::string>::iterator lru;
    };
    struct Flight;

    std::string path_of(const std::string& key) const;
    void mem_insert_locked(const std::string& key, const Entry& e, uint64_t size);
    void disk_index_locked(const std::string& key, uint64_t size, std::vector<std::string>* victims);
    void disk_forget_locked(const std::string& key);
    void remove_files(const std::vector<std::string>& keys) const;
    std::optional<Entry> read_disk(const std::string& key, uint64_t* file_size);
    bool write_disk(const std::string& key, const Entry& e, uint64_t* file_size);
    void scan();

    Options opt_;
    mutable std::mutex mu_;  // memory + disk index + stats
    std::list<std::string> mem_lru_, disk_lru_;  // front = most recently used
    std::unordered_map<std::string, MemItem> mem_;
    std::unordered_map<std::string, DiskItem> disk_;
    Stats st_;

    std::shared_ptr<RemoteTier> remote_;
    std::atomic<uint64_t> reserved_disk_{0};
    double remote_wait_s_ = 600;
    Entry compute_with_lease(const std::string& key, const std::function<Entry()>& compute, bool* hit);

    // Disk write failures are logged (stderr) once per outage: the first, then one every
    // 10 s while they go on, with the error.
    std::mutex log_mu_;
    std::chrono::steady_clock::time_point last_write_log_{};
    void log_write_error(const std::string& key, int err);

    std::mutex flights_mu_;
    std::unordered_map<std::string, std::shared_ptr<Flight>> flights_;
};

}  // namespace cambium::cache

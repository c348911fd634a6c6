#include "cache/store.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <thread>
#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <limits>
#include <future>
#include <stdexcept>
#include <tuple>

#include "core/cancel.hpp"
#include "core/sha256.hpp"

#include <zlib.h>

namespace cambium::cache {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// Written: version 2 (the payload, then the gzip copy the header names, if any). Read: 2,
// and 1 (before gzip copies: the payload only, i.e. a version 2 file without a "gzip"
// member, served without a gzip copy; the few version 1 files that name one, written
// before the version was bumped, are read and verified like version 2 files).
constexpr char kMagic[] = "CAMBIUM-CACHE-2\n";
constexpr char kMagicV1[] = "CAMBIUM-CACHE-1\n";
constexpr size_t kMagicLen = sizeof(kMagic) - 1;
static_assert(sizeof(kMagicV1) == sizeof(kMagic), "both magics have one length");
constexpr size_t kMaxHeader = 1u << 20;          // magic + JSON line
constexpr int64_t kStaleTempSeconds = 10 * 60;    // temp files older than this are debris
constexpr char kTempSuffix[] = ".tmp";

std::atomic<uint64_t> g_temp_counter{0};

struct Fd {
    int fd = -1;
    explicit Fd(int f) : fd(f) {}
    ~Fd() { if (fd >= 0) ::close(fd); }
    Fd(const Fd&) = delete;
    Fd& operator=(const Fd&) = delete;
};

bool write_all(int fd, const void* data, size_t n) {
    const char* p = static_cast<const char*>(data);
    while (n > 0) {
        ssize_t w = ::write(fd, p, n);
        if (w < 0) {
            if (errno == EINTR) continue;
            return false;
        }
        p += w;
        n -= static_cast<size_t>(w);
    }
    return true;
}

// Reads exactly n bytes at off; false on error or short file.
bool pread_all(int fd, void* data, size_t n, off_t off) {
    char* p = static_cast<char*>(data);
    while (n > 0) {
        ssize_t r = ::pread(fd, p, n, off);
        if (r < 0) {
            if (errno == EINTR) continue;
            return false;
        }
        if (r == 0) return false;
        p += r;
        n -= static_cast<size_t>(r);
        off += r;
    }
    return true;
}

void fsync_dir(const std::string& dir) {
    int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd < 0) return;
    ::fsync(fd);
    ::close(fd);
}

bool ends_with(std::string_view s, std::string_view suf) {
    return s.size() >= suf.size() && s.compare(s.size() - suf.size(), suf.size(), suf) == 0;
}

std::string temp_name(std::string_view stem) {
    return std::string(stem) + "." + std::to_string(::getpid()) + "." +
           std::to_string(g_temp_counter.fetch_add(1)) + kTempSuffix;
}

// Temp files are "<stem>.<pid>.<counter>.tmp". Stale: the owner process is gone, or the
// file is older than kStaleTempSeconds (covers pid reuse and other pid namespaces).
bool stale_temp(const std::string& path, const std::string& name) {
    struct stat sb;
    if (::lstat(path.c_str(), &sb) != 0) return false;
    if (std::time(nullptr) - sb.st_mtim.tv_sec > kStaleTempSeconds) return true;
    std::string_view s(name);
    s.remove_suffix(sizeof(kTempSuffix) - 1);
    size_t dot = s.rfind('.');
    if (dot == std::string_view::npos) return false;
    s = s.substr(0, dot);  // drop counter
    dot = s.rfind('.');
    if (dot == std::string_view::npos) return false;
    std::string_view pid_text = s.substr(dot + 1);
    if (pid_text.empty() || pid_text.size() > 10 ||
        !std::all_of(pid_text.begin(), pid_text.end(), [](char c) { return c >= '0' && c <= '9'; }))
        return false;
    long long pid = std::stoll(std::string(pid_text));
    if (pid <= 0 || pid > 0x7fffffffLL) return false;
    if (::kill(static_cast<pid_t>(pid), 0) == 0) return false;
    return errno == ESRCH;
}

uint64_t mem_size(const Entry& e) {
    return e.bytes->size() + (e.gzip ? e.gzip->size() : 0) + e.meta.dump().size();
}

// One deflate pass into a gzip wrapper (windowBits 15 + 16), growing the output as needed.
std::vector<uint8_t> gzip_of(const std::vector<uint8_t>& in) {
    z_stream z{};
    if (deflateInit2(&z, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) != Z_OK)
        throw std::runtime_error("cache: deflateInit2 failed");
    std::vector<uint8_t> out(deflateBound(&z, uLong(in.size())));
    z.next_in = const_cast<Bytef*>(in.data());
    z.avail_in = uInt(in.size());
    z.next_out = out.data();
    z.avail_out = uInt(out.size());
    const int rc = deflate(&z, Z_FINISH);
    const size_t n = z.total_out;
    deflateEnd(&z);
    if (rc != Z_STREAM_END) throw std::runtime_error("cache: deflate did not finish (" + std::to_string(rc) + ")");
    out.resize(n);
    return out;
}

enum class ReadStatus { ok, missing, corrupt };

}  // namespace

void add_gzip(Entry& e) {
    if (e.gzip || !e.bytes || e.bytes->empty() || e.bytes->size() > std::numeric_limits<uInt>::max() / 2) return;
    if (e.meta.is_object() && e.meta.value("format", std::string()) == "png") return;
    auto gz = std::make_shared<std::vector<uint8_t>>(gzip_of(*e.bytes));
    if (gz->size() < e.bytes->size()) e.gzip = std::move(gz);
}

std::vector<uint8_t> gunzip(const std::vector<uint8_t>& gz) {
    z_stream z{};
    if (inflateInit2(&z, 15 + 16) != Z_OK) throw std::runtime_error("gunzip: inflateInit2 failed");
    std::vector<uint8_t> out;
    uint8_t buf[1 << 16];
    z.next_in = const_cast<Bytef*>(gz.data());
    z.avail_in = uInt(gz.size());
    int rc = Z_OK;
    while (rc == Z_OK) {
        z.next_out = buf;
        z.avail_out = sizeof buf;
        rc = inflate(&z, Z_NO_FLUSH);
        out.insert(out.end(), buf, buf + (sizeof buf - z.avail_out));
        if (rc == Z_BUF_ERROR && z.avail_in == 0) break;
    }
    inflateEnd(&z);
    if (rc != Z_STREAM_END) throw std::runtime_error("gunzip: malformed or truncated gzip stream");
    return out;
}

struct Store::Flight {
    std::promise<Entry> promise;
    std::shared_future<Entry> future;
    bool hit = false;  // written by the leader before the promise is fulfilled
};

Store::Store(Options o) : opt_(std::move(o)) {
    if (opt_.dir.empty()) throw std::invalid_argument("cache: Options::dir is empty");
    std::error_code ec;
    fs::create_directories(opt_.dir, ec);
    if (ec || !fs::is_directory(opt_.dir))
        throw std::runtime_error("cache: cannot create directory " + opt_.dir + ": " + ec.message());
    scan();
}

Store::~Store() = default;

bool Store::valid_key(std::string_view k) {
    if (k.size() != 64) return false;
    return std::all_of(k.begin(), k.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

std::string Store::path_of(const std::string& key) const {
    return opt_.dir + "/" + key.substr(0, 2) + "/" + key + ".cbm";
}

void Store::scan() {
    struct Found {
        int64_t sec, nsec;
        std::string key;
        uint64_t size;
    };
    std::vector<Found> found;
    std::error_code ec;
    auto remove_if_stale = [](const fs::path& p) {
        std::string name = p.filename().string();
        if (ends_with(name, kTempSuffix) && stale_temp(p.string(), name)) ::unlink(p.c_str());
    };
    for (fs::directory_iterator top(opt_.dir, ec), end; !ec && top != end; top.increment(ec)) {
        const fs::path p = top->path();
        std::string name = p.filename().string();
        std::error_code ec2;
        if (top->is_regular_file(ec2)) {
            remove_if_stale(p);
            continue;
        }
        bool shard = name.size() == 2 && valid_key(name + std::string(62, '0')) && top->is_directory(ec2);
        if (!shard) continue;
        for (fs::directory_iterator in(p, ec2), end2; !ec2 && in != end2; in.increment(ec2)) {
            const fs::path f = in->path();
            std::string fname = f.filename().string();
            if (ends_with(fname, kTempSuffix)) {
                remove_if_stale(f);
                continue;
            }
            if (fname.size() != 68 || !ends_with(fname, ".cbm")) continue;
            std::string key = fname.substr(0, 64);
            if (!valid_key(key) || key.compare(0, 2, name) != 0) continue;
            struct stat sb;
            if (::lstat(f.c_str(), &sb) != 0 || !S_ISREG(sb.st_mode)) continue;
            found.push_back({sb.st_mtim.tv_sec, sb.st_mtim.tv_nsec, key, static_cast<uint64_t>(sb.st_size)});
        }
    }
    std::sort(found.begin(), found.end(), [](const Found& a, const Found& b) {
        return std::tie(a.sec, a.nsec, a.key) < std::tie(b.sec, b.nsec, b.key);
    });
    std::vector<std::string> victims;
    {
        std::lock_guard<std::mutex> lk(mu_);
        for (const Found& f : found) {  // oldest first, so the newest ends up at the front
            disk_lru_.push_front(f.key);
            disk_.emplace(f.key, DiskItem{f.size, disk_lru_.begin()});
            st_.disk_bytes += f.size;
        }
        evict_to_bound_locked(victims);
    }
    remove_files(victims);
}

void Store::mem_insert_locked(const std::string& key, const Entry& e, uint64_t size) {
    auto it = mem_.find(key);
    if (it != mem_.end()) {
        st_.memory_bytes -= it->second.size;
        mem_lru_.erase(it->second.lru);
        mem_.erase(it);
    }
    if (size > opt_.memory_bytes) return;  // too big for this tier
    mem_lru_.push_front(key);
    mem_.emplace(key, MemItem{e, size, mem_lru_.begin()});
    st_.memory_bytes += size;
    while (st_.memory_bytes > opt_.memory_bytes && mem_lru_.back() != key) {
        auto v = mem_.find(mem_lru_.back());
        st_.memory_bytes -= v->second.size;
        mem_.erase(v);
        mem_lru_.pop_back();
        ++st_.memory_evictions;
    }
}

// Drops LRU disk entries until the tier is within its bound; their files go to `victims`
// (removed outside the lock).
void Store::evict_to_bound_locked(std::vector<std::string>& victims) {
    while (st_.disk_bytes > disk_bound() && !disk_lru_.empty()) {
        std::string victim = disk_lru_.back();
        disk_forget_locked(victim);
        ++st_.disk_evictions;
        victims.push_back(std::move(victim));
    }
}

void Store::disk_forget_locked(const std::string& key) {
    auto it = disk_.find(key);
    if (it == disk_.end()) return;
    st_.disk_bytes -= it->second.size;
    disk_lru_.erase(it->second.lru);
    disk_.erase(it);
}

void Store::disk_index_locked(const std::string& key, uint64_t size, std::vector<std::string>* victims) {
    auto it = disk_.find(key);
    if (it != disk_.end()) {
        st_.disk_bytes = st_.disk_bytes - it->second.size + size;
        it->second.size = size;
        disk_lru_.splice(disk_lru_.begin(), disk_lru_, it->second.lru);
    } else {
        disk_lru_.push_front(key);
        disk_.emplace(key, DiskItem{size, disk_lru_.begin()});
        st_.disk_bytes += size;
    }
    while (st_.disk_bytes > disk_bound() && disk_lru_.back() != key) {
        std::string victim = disk_lru_.back();
        disk_forget_locked(victim);
        ++st_.disk_evictions;
        victims->push_back(std::move(victim));
    }
}

// Outside the lock. If a victim is re-put concurrently its fresh file may be removed; the
// next get() then finds it missing and drops it from the index (a miss, never bad data).
void Store::remove_files(const std::vector<std::string>& keys) const {
    for (const std::string& k : keys) ::unlink(path_of(k).c_str());
}

std::optional<Entry> Store::read_disk(const std::string& key, uint64_t* file_size) {
    const std::string path = path_of(key);
    Fd fd(::open(path.c_str(), O_RDONLY | O_CLOEXEC));
    if (fd.fd < 0) return std::nullopt;
    struct stat sb;
    auto corrupt = [&]() -> std::optional<Entry> {
        // Delete only the file we read: another writer may have renamed a good one in place.
        struct stat now;
        if (::lstat(path.c_str(), &now) == 0 && now.st_ino == sb.st_ino && now.st_dev == sb.st_dev)
            ::unlink(path.c_str());
        *file_size = UINT64_MAX;  // marks "corrupt" for the caller
        return std::nullopt;
    };
    if (::fstat(fd.fd, &sb) != 0) return std::nullopt;
    const uint64_t total = static_cast<uint64_t>(sb.st_size);
    std::string head(static_cast<size_t>(std::min<uint64_t>(total, kMaxHeader)), '\0');
    if (!pread_all(fd.fd, head.data(), head.size(), 0)) return corrupt();
    if (head.size() < kMagicLen) return corrupt();
    const bool v1 = head.compare(0, kMagicLen, kMagicV1) == 0;
    if (!v1 && head.compare(0, kMagicLen, kMagic) != 0) return corrupt();
    size_t nl = head.find('\n', kMagicLen);
    if (nl == std::string::npos) return corrupt();
    const size_t header_len = nl + 1;
    json h = json::parse(head.begin() + kMagicLen, head.begin() + nl, nullptr, false);
    if (h.is_discarded() || !h.is_object() || !h.contains("sha256") || !h["sha256"].is_string() ||
        !h.contains("size") || !h["size"].is_number_unsigned() || !h.contains("key") ||
        h["key"] != key || !h.contains("meta"))
        return corrupt();
    const uint64_t size = h["size"].get<uint64_t>();
    uint64_t gz_size = 0;
    if (h.contains("gzip")) {
        const json& g = h["gzip"];
        if (!g.is_object() || !g.contains("size") || !g["size"].is_number_unsigned() || !g.contains("sha256") ||
            !g["sha256"].is_string())
            return corrupt();
        gz_size = g["size"].get<uint64_t>();
        if (gz_size == 0 || gz_size >= size) return corrupt();  // kept only when smaller
    }
    if (size > total || gz_size > total || total != header_len + size + gz_size) return corrupt();
    auto payload = std::make_shared<std::vector<uint8_t>>(static_cast<size_t>(size));
    const size_t have = std::min<uint64_t>(head.size() - header_len, size);  // read with the header
    if (have > 0) std::memcpy(payload->data(), head.data() + header_len, have);
    if (size > have && !pread_all(fd.fd, payload->data() + have, size - have, static_cast<off_t>(header_len + have)))
        return corrupt();
    if (sha256_hex(payload->data(), payload->size()) != h["sha256"].get<std::string>()) return corrupt();
    std::shared_ptr<std::vector<uint8_t>> gz;
    if (gz_size > 0) {
        gz = std::make_shared<std::vector<uint8_t>>(static_cast<size_t>(gz_size));
        if (!pread_all(fd.fd, gz->data(), gz_size, static_cast<off_t>(header_len + size))) return corrupt();
        if (sha256_hex(gz->data(), gz->size()) != h["gzip"]["sha256"].get<std::string>()) return corrupt();
    }
    ::futimens(fd.fd, nullptr);  // touch: LRU order survives restarts
    *file_size = total;
    return Entry{std::move(payload), std::move(h["meta"]), std::move(gz)};
}

std::optional<Entry> Store::get(const std::string& key) { return lookup(key, true); }

std::optional<Entry> Store::lookup(const std::string& key, bool count_miss) {
    if (!valid_key(key)) throw std::invalid_argument("cache: invalid key");
    {
        std::lock_guard<std::mutex> lk(mu_);
        auto it = mem_.find(key);
        if (it != mem_.end()) {
            mem_lru_.splice(mem_lru_.begin(), mem_lru_, it->second.lru);
            ++st_.memory_hits;
            return it->second.entry;
        }
    }
    uint64_t file_size = 0;
    std::optional<Entry> e = read_disk(key, &file_size);
    std::vector<std::string> victims;
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (!e) {
            disk_forget_locked(key);
            if (file_size == UINT64_MAX) ++st_.corrupt;
            if (!remote_ && count_miss) ++st_.misses;
        }
    }
    if (!e) {
        if (remote_) {
            if (std::optional<Entry> r = remote_->get(key)) {
                put_local(key, *r);
                std::lock_guard<std::mutex> lk(mu_);
                ++st_.remote_hits;
                return r;
            }
            std::lock_guard<std::mutex> lk(mu_);
            if (count_miss) ++st_.misses;
        }
        return std::nullopt;
    }
    {
        std::lock_guard<std::mutex> lk(mu_);
        ++st_.disk_hits;
        if (file_size <= disk_bound()) disk_index_locked(key, file_size, &victims);
        mem_insert_locked(key, *e, mem_size(*e));
    }
    remove_files(victims);
    return e;
}

bool Store::write_disk(const std::string& key, const Entry& e, uint64_t* file_size) {
    const std::string shard = opt_.dir + "/" + key.substr(0, 2);
    bool made = ::mkdir(shard.c_str(), 0755) == 0;
    if (!made && errno != EEXIST) return false;
    if (made) fsync_dir(opt_.dir);
    json h = {{"key", key}, {"meta", e.meta}, {"sha256", sha256_hex(e.bytes->data(), e.bytes->size())},
              {"size", static_cast<uint64_t>(e.bytes->size())}};
    if (e.gzip)
        h["gzip"] = {{"sha256", sha256_hex(e.gzip->data(), e.gzip->size())}, {"size", uint64_t(e.gzip->size())}};
    std::string header = std::string(kMagic) + h.dump() + "\n";
    *file_size = header.size() + e.bytes->size() + (e.gzip ? e.gzip->size() : 0);
    if (*file_size > disk_bound()) return true;  // too big for this tier: not an error
    const std::string tmp = shard + "/" + temp_name(key + ".cbm");
    {
        Fd fd(::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644));
        if (fd.fd < 0) return false;
        bool ok = write_all(fd.fd, header.data(), header.size()) &&
                  write_all(fd.fd, e.bytes->data(), e.bytes->size()) &&
                  (!e.gzip || write_all(fd.fd, e.gzip->data(), e.gzip->size())) && ::fsync(fd.fd) == 0;
        if (!ok) {
            const int err = errno;
            ::unlink(tmp.c_str());  // no partial file is left behind
            errno = err;
            return false;
        }
    }
    if (::rename(tmp.c_str(), path_of(key).c_str()) != 0) {
        const int err = errno;
        ::unlink(tmp.c_str());
        errno = err;
        return false;
    }
    fsync_dir(shard);
    return true;
}

Entry Store::put(const std::string& key, const Entry& in) {
    Entry e = put_local(key, in);
    if (remote_) remote_->put(key, Entry{e.bytes, e.meta, nullptr});
    return e;
}

Entry Store::put_local(const std::string& key, const Entry& in) {
    if (!valid_key(key)) throw std::invalid_argument("cache: invalid key");
    Entry e{in.bytes ? in.bytes : std::make_shared<const std::vector<uint8_t>>(), in.meta, in.gzip};
    add_gzip(e);
    {
        std::lock_guard<std::mutex> lk(mu_);
        mem_insert_locked(key, e, mem_size(e));
    }
    uint64_t file_size = 0;
    bool ok = write_disk(key, e, &file_size);
    const int write_errno = errno;
    std::vector<std::string> victims;
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (!ok) ++st_.disk_write_errors;
    }
    if (!ok) {
        log_write_error(key, write_errno);
        return e;
    }
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (file_size > disk_bound()) return e;
        disk_index_locked(key, file_size, &victims);
    }
    remove_files(victims);
    return e;
}

uint64_t Store::disk_bound() const {
    const uint64_t r = reserved_disk_.load();
    return r >= opt_.disk_bytes ? 0 : opt_.disk_bytes - r;
}

void Store::set_reserved_disk_bytes(uint64_t bytes) {
    reserved_disk_.store(bytes);
    std::vector<std::string> victims;
    {
        std::lock_guard<std::mutex> lk(mu_);
        evict_to_bound_locked(victims);
    }
    remove_files(victims);
}

void Store::erase(const std::string& key) {
    if (!valid_key(key)) throw std::invalid_argument("cache: invalid key");
    {
        std::lock_guard<std::mutex> lk(mu_);
        auto it = mem_.find(key);
        if (it != mem_.end()) {
            st_.memory_bytes -= it->second.size;
            mem_lru_.erase(it->second.lru);
            mem_.erase(it);
        }
        disk_forget_locked(key);
    }
    remove_files({key});
}

Entry Store::get_or_compute(const std::string& key, const std::function<Entry()>& compute, bool* hit) {
    if (!valid_key(key)) throw std::invalid_argument("cache: invalid key");
    std::shared_ptr<Flight> fl;
    bool leader = false;
    {
        std::lock_guard<std::mutex> lk(flights_mu_);
        auto it = flights_.find(key);
        if (it != flights_.end()) {
            fl = it->second;
        } else {
            fl = std::make_shared<Flight>();
            fl->future = fl->promise.get_future().share();
            flights_.emplace(key, fl);
            leader = true;
        }
    }
    if (!leader) {
        {
            std::lock_guard<std::mutex> lk(mu_);
            ++st_.waits;
        }
        try {
            Entry e = fl->future.get();  // rethrows the leader's exception
            if (hit) *hit = fl->hit;
            return e;
        } catch (const Cancelled&) {
            // The leader's compute was cancelled (its requests ran out of time), not
            // this caller's: lead a fresh flight (the cancelled one is gone already).
            return get_or_compute(key, compute, hit);
        }
    }
    auto finish = [&] {
        std::lock_guard<std::mutex> lk(flights_mu_);
        flights_.erase(key);
    };
    try {
        Entry e;
        // A re-check (another process may have stored it); a miss here is counted as
        // the compute it leads to, not as a second miss of the caller's lookup.
        std::optional<Entry> got = lookup(key, false);
        if (got) {
            e = std::move(*got);
            fl->hit = true;
        } else if (remote_) {
            bool h = false;
            e = compute_with_lease(key, compute, &h);
            fl->hit = h;
        } else {
            {
                std::lock_guard<std::mutex> lk(mu_);
                ++st_.computes;
            }
            e = compute();
            e = put(key, e);  // with its gzip copy, made there once
        }
        finish();  // later callers now find it in memory (or retry)
        fl->promise.set_value(e);
        if (hit) *hit = fl->hit;
        return e;
    } catch (...) {
        finish();
        fl->promise.set_exception(std::current_exception());
        throw;
    }
}

// Cross-replica single flight: the remote lease first; another replica's lease means
// waiting for its result (polling the remote tier), unless the lease goes away without one
// or the wait passes remote_wait_s_; an unavailable remote tier means computing here.
Entry Store::compute_with_lease(const std::string& key, const std::function<Entry()>& compute, bool* hit) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                                                  std::chrono::duration<double>(remote_wait_s_));
    auto run = [&](const RemoteTier::Lease& lease) {
        {
            std::lock_guard<std::mutex> lk(mu_);
            ++st_.computes;
        }
        // Renew the lease while the compute runs (a third of its lifetime at a time).
        std::mutex m;
        std::condition_variable cv;
        bool done = false;
        std::thread keeper;
        if (lease.state == RemoteTier::Lease::granted)
            keeper = std::thread([&] {
                const auto every = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                    std::chrono::duration<double>(remote_->lease_seconds() / 3));
                std::unique_lock<std::mutex> lk(m);
                while (!cv.wait_for(lk, every, [&] { return done; })) remote_->renew(key, lease.token);
            });
        auto stop = [&] {
            {
                std::lock_guard<std::mutex> lk(m);
                done = true;
            }
            cv.notify_all();
            if (keeper.joinable()) keeper.join();
        };
        Entry e;
        try {
            e = compute();
        } catch (...) {
            stop();
            if (lease.state == RemoteTier::Lease::granted) remote_->release(key, lease.token);
            throw;
        }
        stop();
        e = put(key, e);  // before the release: a waiter that sees the lease gone finds the blob
        if (lease.state == RemoteTier::Lease::granted) remote_->release(key, lease.token);
        *hit = false;
        return e;
    };
    int wait_ms = 20;
    for (;;) {
        const RemoteTier::Lease lease = remote_->lease(key);
        if (lease.state != RemoteTier::Lease::held_elsewhere || std::chrono::steady_clock::now() > deadline)
            return run(lease);
        {
            std::lock_guard<std::mutex> lk(mu_);
            ++st_.remote_waits;
        }
        // Another replica computes it: wait for its blob while its lease lives.
        while (std::chrono::steady_clock::now() < deadline) {
            std::this_thread::sleep_for(std::chrono::milliseconds(wait_ms));
            wait_ms = std::min(wait_ms * 2, 200);
            if (std::optional<Entry> r = remote_->get(key)) {
                put_local(key, *r);
                std::lock_guard<std::mutex> lk(mu_);
                ++st_.remote_hits;
                *hit = true;
                return *r;
            }
            if (!remote_->lease_held(key)) break;  // its holder died or failed: try to take it
        }
    }
}

Stats Store::stats() const {
    std::lock_guard<std::mutex> lk(mu_);
    Stats s = st_;
    s.memory_entries = mem_.size();
    s.disk_entries = disk_.size();
    return s;
}

std::string Store::write_problem() const {
    const std::string probe = opt_.dir + "/" + temp_name(".probe");
    int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd < 0) return std::strerror(errno);
    // A block, as an entry would need: on a full disk creating the file can succeed.
    const std::string block(4096, 'x');
    int err = 0;
    if (!write_all(fd, block.data(), block.size())) err = errno;
    ::close(fd);
    ::unlink(probe.c_str());
    return err ? std::strerror(err) : std::string();
}

void Store::log_write_error(const std::string& key, int err) {
    const auto now = std::chrono::steady_clock::now();
    {
        std::lock_guard<std::mutex> lk(log_mu_);
        if (last_write_log_.time_since_epoch().count() != 0 && now - last_write_log_ < std::chrono::seconds(10)) return;
        last_write_log_ = now;
    }
    std::fprintf(stderr, "cambium cache: cannot write %s: %s (the entry is kept in memory only)\n",
                 path_of(key).c_str(), std::strerror(err));
}

}  // namespace cambium::cache

// Cache: memory LRU over a verified disk store, restart, corruption, key validation,
// single flight, stale temp cleanup.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <random>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "core/sha256.hpp"
#include "cache/store.hpp"
#include "skeleton/skeleton.hpp"

using cambium::cache::Entry;
using cambium::cache::Options;
using cambium::cache::Store;
namespace fs = std::filesystem;

namespace {

std::string key_of(const std::string& s) { return cambium::sha256_hex(s.data(), s.size()); }

// Pseudo-random bytes (the same for the same seed): they do not compress, so the store
// keeps no gzip copy and an entry holds its payload and meta only, which the byte bounds
// below are sized by. make_compressible is the other case.
Entry make_entry(size_t n, uint8_t seed, nlohmann::json meta = {{"format", "glb"}}) {
    auto v = std::make_shared<std::vector<uint8_t>>(n);
    std::mt19937 rng(seed);
    for (size_t i = 0; i < n; ++i) (*v)[i] = static_cast<uint8_t>(rng() >> 24);
    return Entry{v, std::move(meta), nullptr};
}

// A period of 256 bytes: gzip takes it to about a quarter of its size at n = 1000.
Entry make_compressible(size_t n, uint8_t seed, nlohmann::json meta = {{"format", "glb"}}) {
    auto v = std::make_shared<std::vector<uint8_t>>(n);
    for (size_t i = 0; i < n; ++i) (*v)[i] = static_cast<uint8_t>(seed + i * 7);
    return Entry{v, std::move(meta), nullptr};
}

struct CbmFile {
    std::string magic;
    nlohmann::json header;
    std::string rest;  // everything after the header line
};
CbmFile read_cbm(const std::string& path) {
    CbmFile c;
    std::ifstream in(path, std::ios::binary);
    std::string header;
    std::getline(in, c.magic);
    std::getline(in, header);
    c.header = nlohmann::json::parse(header);
    c.rest.assign((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    return c;
}

std::string file_of(const std::string& dir, const std::string& key) {
    return dir + "/" + key.substr(0, 2) + "/" + key + ".cbm";
}

void set_mtime(const std::string& path, time_t sec) {
    struct timespec ts[2] = {{sec, 0}, {sec, 0}};
    ASSERT_EQ(::utimensat(AT_FDCWD, path.c_str(), ts, 0), 0) << path;
}

class CacheTest : public ::testing::Test {
protected:
    void SetUp() override {
        std::random_device rd;
        dir_ = "/tmp/cambium-cache-test-" + std::to_string(::getpid()) + "-" + std::to_string(rd());
        fs::remove_all(dir_);
    }
    void TearDown() override {
        std::error_code ec;
        fs::remove_all(dir_, ec);
    }
    Options opts(uint64_t mem = 1 << 20, uint64_t disk = 1 << 24) {
        Options o;
        o.dir = dir_;
        o.memory_bytes = mem;
        o.disk_bytes = disk;
        return o;
    }
    std::string dir_;
};

}  // namespace

TEST(CacheKey, ValidKey) {
    EXPECT_TRUE(Store::valid_key(key_of("a")));
    EXPECT_TRUE(Store::valid_key(std::string(64, '0')));
    EXPECT_FALSE(Store::valid_key("../etc/passwd"));
    EXPECT_FALSE(Store::valid_key("../" + key_of("a").substr(3)));
    std::string upper = key_of("a");
    for (char& c : upper) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
    EXPECT_FALSE(Store::valid_key(upper));
    EXPECT_FALSE(Store::valid_key(key_of("a").substr(1)));
    EXPECT_FALSE(Store::valid_key(key_of("a") + "0"));
    EXPECT_FALSE(Store::valid_key(""));
    EXPECT_FALSE(Store::valid_key(std::string(63, 'a') + "g"));
    EXPECT_FALSE(Store::valid_key(std::string(63, 'a') + '\0'));
}

TEST_F(CacheTest, InvalidKeysThrowAndTouchNothing) {
    Store s(opts());
    EXPECT_THROW(s.put("../etc/passwd", make_entry(10, 1)), std::invalid_argument);
    EXPECT_THROW(s.get("../etc/passwd"), std::invalid_argument);
    EXPECT_THROW(s.get_or_compute("ABC", [] { return make_entry(1, 1); }), std::invalid_argument);
    EXPECT_TRUE(fs::is_empty(dir_));
}

TEST_F(CacheTest, PutGetRoundTrip) {
    Store s(opts());
    EXPECT_TRUE(fs::is_directory(dir_));
    EXPECT_TRUE(s.writable());
    const std::string k = key_of("round trip");
    EXPECT_FALSE(s.get(k).has_value());
    Entry e = make_entry(1000, 3, {{"format", "glb"}, {"triangles", 1234}, {"lo", {0, 0, 0}}});
    s.put(k, e);
    auto got = s.get(k);
    ASSERT_TRUE(got.has_value());
    EXPECT_EQ(*got->bytes, *e.bytes);
    EXPECT_EQ(got->meta, e.meta);
    ASSERT_TRUE(fs::exists(file_of(dir_, k)));
    EXPECT_FALSE(got->gzip);  // incompressible: no gzip copy
    {  // file format: magic, JSON header line, payload (no gzip part: it would not be smaller)
        const CbmFile c = read_cbm(file_of(dir_, k));
        EXPECT_EQ(c.magic, "CAMBIUM-CACHE-2");
        const auto& h = c.header;
        EXPECT_EQ(h["key"], k);
        EXPECT_EQ(h["size"], 1000);
        EXPECT_EQ(h["sha256"], cambium::sha256_hex(e.bytes->data(), e.bytes->size()));
        EXPECT_EQ(h["meta"], e.meta);
        EXPECT_FALSE(h.contains("gzip")) << h.dump();
        EXPECT_EQ(c.rest, std::string(e.bytes->begin(), e.bytes->end()));
    }
    auto st = s.stats();
    EXPECT_EQ(st.memory_hits, 1u);
    EXPECT_EQ(st.misses, 1u);
    EXPECT_EQ(st.memory_entries, 1u);
    EXPECT_EQ(st.disk_entries, 1u);
    EXPECT_EQ(st.disk_bytes, fs::file_size(file_of(dir_, k)));
    EXPECT_EQ(st.memory_bytes, 1000u + e.meta.dump().size());
    EXPECT_EQ(st.disk_write_errors, 0u);
}

// A payload that compresses gets its gzip copy at put: in memory, in the file after the
// payload (named by the header, both verified), counted in both tiers' bytes; a fresh
// store reads it back, and a damaged gzip part makes the file corrupt (never served).
TEST_F(CacheTest, GzipCopyWhenSmallerKeptInTheFileVerifiedAndCounted) {
    Store s(opts());
    const std::string k = key_of("gzip copy");
    const Entry e = make_compressible(1000, 3);
    const Entry stored = s.put(k, e);
    ASSERT_TRUE(stored.gzip);
    EXPECT_LT(stored.gzip->size(), e.bytes->size());
    EXPECT_EQ(cambium::cache::gunzip(*stored.gzip), *e.bytes);
    const std::string payload(e.bytes->begin(), e.bytes->end()), gz(stored.gzip->begin(), stored.gzip->end());
    {
        const CbmFile c = read_cbm(file_of(dir_, k));
        EXPECT_EQ(c.magic, "CAMBIUM-CACHE-2");
        EXPECT_EQ(c.header["size"], 1000);
        EXPECT_EQ(c.header["sha256"], cambium::sha256_hex(e.bytes->data(), e.bytes->size()));
        ASSERT_TRUE(c.header.contains("gzip")) << c.header.dump();
        EXPECT_EQ(c.header["gzip"]["size"], gz.size());
        EXPECT_EQ(c.header["gzip"]["sha256"], cambium::sha256_hex(gz.data(), gz.size()));
        EXPECT_EQ(c.rest, payload + gz);  // the identity bytes first, whole, then the copy
    }
    auto st = s.stats();
    EXPECT_EQ(st.memory_bytes, payload.size() + gz.size() + e.meta.dump().size());
    EXPECT_EQ(st.disk_bytes, fs::file_size(file_of(dir_, k)));
    {
        Store fresh(opts());
        auto got = fresh.get(k);
        ASSERT_TRUE(got);
        EXPECT_EQ(fresh.stats().disk_hits, 1u);
        EXPECT_EQ(*got->bytes, *e.bytes);
        ASSERT_TRUE(got->gzip);
        EXPECT_EQ(*got->gzip, *stored.gzip);
    }
    {  // the last byte of the file is the gzip copy's
        std::fstream f(file_of(dir_, k), std::ios::in | std::ios::out | std::ios::binary);
        f.seekg(-1, std::ios::end);
        char c;
        f.get(c);
        f.seekp(-1, std::ios::end);
        f.put(static_cast<char>(c ^ 0x01));
    }
    Store fresh(opts());
    EXPECT_FALSE(fresh.get(k));
    EXPECT_EQ(fresh.stats().corrupt, 1u);
    EXPECT_FALSE(fs::exists(file_of(dir_, k)));
    // Not kept where it would not be smaller, for PNGs, or for an empty payload.
    EXPECT_FALSE(s.put(key_of("random"), make_entry(1000, 1)).gzip);
    EXPECT_FALSE(s.put(key_of("png"), make_compressible(1000, 1, {{"format", "png"}})).gzip);
    EXPECT_FALSE(s.put(key_of("empty"), Entry{nullptr, {{"format", "glb"}}, nullptr}).gzip);
    EXPECT_FALSE(read_cbm(file_of(dir_, key_of("png"))).header.contains("gzip"));
    // get_or_compute's result carries the copy too.
    Entry c = s.get_or_compute(key_of("computed"), [] { return make_compressible(1000, 5); });
    ASSERT_TRUE(c.gzip);
    EXPECT_EQ(cambium::cache::gunzip(*c.gzip), *make_compressible(1000, 5).bytes);
}

// Version 1 files (before gzip copies: magic "CAMBIUM-CACHE-1", payload only) are read
// and served, without a gzip copy; a gzip part that is not smaller than the payload is
// refused as corrupt (the writer never makes one).
TEST_F(CacheTest, VersionOneFilesAreReadAndBadGzipHeadersAreCorrupt) {
    const std::string k1 = key_of("v1"), big = key_of("big gzip");
    const Entry e = make_compressible(1000, 2);
    const std::string payload(e.bytes->begin(), e.bytes->end());
    fs::create_directories(dir_ + "/" + k1.substr(0, 2));
    fs::create_directories(dir_ + "/" + big.substr(0, 2));
    {
        nlohmann::json h = {{"key", k1}, {"meta", e.meta}, {"sha256", cambium::sha256_hex(payload.data(), payload.size())},
                            {"size", payload.size()}};
        std::ofstream(file_of(dir_, k1), std::ios::binary) << "CAMBIUM-CACHE-1\n" << h.dump() << "\n" << payload;
    }
    {
        const std::string gz = payload;  // "gzip" as big as the payload
        nlohmann::json h = {{"key", big}, {"meta", e.meta}, {"sha256", cambium::sha256_hex(payload.data(), payload.size())},
                            {"size", payload.size()},
                            {"gzip", {{"sha256", cambium::sha256_hex(gz.data(), gz.size())}, {"size", gz.size()}}}};
        std::ofstream(file_of(dir_, big), std::ios::binary) << "CAMBIUM-CACHE-2\n" << h.dump() << "\n" << payload << gz;
    }
    Store s(opts());
    auto got = s.get(k1);
    ASSERT_TRUE(got);
    EXPECT_EQ(*got->bytes, *e.bytes);
    EXPECT_FALSE(got->gzip);
    EXPECT_FALSE(s.get(big));
    EXPECT_EQ(s.stats().corrupt, 1u);
    EXPECT_FALSE(fs::exists(file_of(dir_, big)));
}

TEST_F(CacheTest, MemoryLruEvictsUnderByteBound) {
    // Each entry ~ 300 bytes payload + small meta: three fit in 1000 bytes, four do not.
    Store s(opts(1000, 1 << 24));
    std::vector<std::string> k;
    for (int i = 0; i < 4; ++i) k.push_back(key_of("mem" + std::to_string(i)));
    for (int i = 0; i < 3; ++i) s.put(k[i], make_entry(300, static_cast<uint8_t>(i)));
    EXPECT_EQ(s.stats().memory_entries, 3u);
    ASSERT_TRUE(s.get(k[0]));  // k0 becomes most recent; k1 is now LRU
    s.put(k[3], make_entry(300, 3));
    auto st = s.stats();
    EXPECT_EQ(st.memory_entries, 3u);
    EXPECT_EQ(st.memory_evictions, 1u);
    EXPECT_LE(st.memory_bytes, 1000u);
    const uint64_t mh = st.memory_hits, dh = st.disk_hits;
    ASSERT_TRUE(s.get(k[0]));
    ASSERT_TRUE(s.get(k[2]));
    ASSERT_TRUE(s.get(k[3]));
    EXPECT_EQ(s.stats().memory_hits, mh + 3);
    auto again = s.get(k[1]);  // evicted from memory, still on disk
    ASSERT_TRUE(again);
    EXPECT_EQ(*again->bytes, *make_entry(300, 1).bytes);
    EXPECT_EQ(s.stats().disk_hits, dh + 1);
    EXPECT_EQ(s.stats().memory_entries, 3u);  // promoted, something else evicted
    // An entry bigger than the memory bound goes to disk only.
    const std::string big = key_of("big");
    s.put(big, make_entry(5000, 9));
    EXPECT_LE(s.stats().memory_bytes, 1000u);
    auto b = s.get(big);
    ASSERT_TRUE(b);
    EXPECT_EQ(b->bytes->size(), 5000u);
    EXPECT_LE(s.stats().memory_bytes, 1000u);
}

TEST_F(CacheTest, DiskLruEvictsUnderByteBound) {
    // Files are ~ 1000 payload + ~200 header; bound 4000 holds three.
    Store s(opts(0, 4000));  // memory tier disabled: every entry is bigger than 0
    std::vector<std::string> k;
    for (int i = 0; i < 5; ++i) k.push_back(key_of("disk" + std::to_string(i)));
    for (int i = 0; i < 3; ++i) s.put(k[i], make_entry(1000, static_cast<uint8_t>(i)));
    EXPECT_EQ(s.stats().disk_entries, 3u);
    EXPECT_EQ(s.stats().memory_entries, 0u);
    ASSERT_TRUE(s.get(k[0]));  // k0 most recent; k1 is LRU
    s.put(k[3], make_entry(1000, 3));
    auto st = s.stats();
    EXPECT_EQ(st.disk_evictions, 1u);
    EXPECT_EQ(st.disk_entries, 3u);
    EXPECT_LE(st.disk_bytes, 4000u);
    EXPECT_FALSE(fs::exists(file_of(dir_, k[1])));
    EXPECT_FALSE(s.get(k[1]));
    for (int i : {0, 2, 3}) EXPECT_TRUE(fs::exists(file_of(dir_, k[i]))) << i;
    uint64_t total = 0;
    for (int i : {0, 2, 3}) total += fs::file_size(file_of(dir_, k[i]));
    EXPECT_EQ(st.disk_bytes, total);
    // Bigger than the disk bound: not stored on disk.
    s.put(k[4], make_entry(5000, 4));
    EXPECT_FALSE(fs::exists(file_of(dir_, k[4])));
    EXPECT_EQ(s.stats().disk_entries, 3u);
    EXPECT_EQ(s.stats().disk_write_errors, 0u);
}

// Bytes reserved by others in the same disk budget (the batch operations' files): the
// disk tier evicts down to the bound less them at once and stays there.
TEST_F(CacheTest, ReservedDiskBytesShrinkTheDiskTier) {
    Store s(opts(0, 4000));
    std::vector<std::string> k;
    for (int i = 0; i < 4; ++i) k.push_back(key_of("reserved" + std::to_string(i)));
    for (int i = 0; i < 3; ++i) s.put(k[i], make_entry(1000, static_cast<uint8_t>(i)));
    EXPECT_EQ(s.stats().disk_entries, 3u);
    s.set_reserved_disk_bytes(1500);  // 2500 left: two files
    EXPECT_EQ(s.stats().disk_entries, 2u);
    EXPECT_FALSE(fs::exists(file_of(dir_, k[0])));  // the LRU one
    EXPECT_LE(s.stats().disk_bytes, 2500u);
    s.put(k[3], make_entry(1000, 3));
    EXPECT_EQ(s.stats().disk_entries, 2u);
    EXPECT_LE(s.stats().disk_bytes, 2500u);
    s.set_reserved_disk_bytes(5000);  // more than the bound: nothing fits, nothing is written
    EXPECT_EQ(s.stats().disk_entries, 0u);
    s.put(k[0], make_entry(1000, 0));
    EXPECT_FALSE(fs::exists(file_of(dir_, k[0])));
    EXPECT_EQ(s.stats().disk_write_errors, 0u);
}

TEST_F(CacheTest, RestartFindsOldEntriesInMtimeOrder) {
    std::vector<std::string> k;
    for (int i = 0; i < 4; ++i) k.push_back(key_of("restart" + std::to_string(i)));
    {
        Store s(opts());
        for (int i = 0; i < 3; ++i) s.put(k[i], make_entry(1000, static_cast<uint8_t>(i), {{"i", i}}));
    }
    // LRU order from mtime: k1 oldest, then k2, then k0.
    const time_t now = ::time(nullptr);
    set_mtime(file_of(dir_, k[1]), now - 300);
    set_mtime(file_of(dir_, k[2]), now - 200);
    set_mtime(file_of(dir_, k[0]), now - 100);
    const uint64_t one = fs::file_size(file_of(dir_, k[0]));
    {
        Store s(opts(1 << 20, 3 * one + 10));
        auto st = s.stats();
        EXPECT_EQ(st.disk_entries, 3u);
        EXPECT_EQ(st.memory_entries, 0u);
        EXPECT_EQ(st.disk_bytes, 3 * one);
        auto e = s.get(k[2]);  // disk hit, promoted, touched (now most recent)
        ASSERT_TRUE(e);
        EXPECT_EQ(*e->bytes, *make_entry(1000, 2).bytes);
        EXPECT_EQ(e->meta["i"], 2);
        EXPECT_EQ(s.stats().disk_hits, 1u);
        struct stat sb;
        ASSERT_EQ(::stat(file_of(dir_, k[2]).c_str(), &sb), 0);
        EXPECT_GE(sb.st_mtim.tv_sec, now - 5);  // touched on hit
        ASSERT_TRUE(s.get(k[2]));
        EXPECT_EQ(s.stats().memory_hits, 1u);
        s.put(k[3], make_entry(1000, 3, {{"i", 3}}));  // evicts the oldest: k1
        EXPECT_FALSE(fs::exists(file_of(dir_, k[1])));
        EXPECT_TRUE(fs::exists(file_of(dir_, k[0])));
    }
    {  // a smaller bound at startup evicts down to it, oldest first (k0 is now oldest)
        Store s(opts(1 << 20, 2 * one + 10));
        EXPECT_EQ(s.stats().disk_entries, 2u);
        EXPECT_EQ(s.stats().disk_evictions, 1u);
        EXPECT_FALSE(fs::exists(file_of(dir_, k[0])));
        EXPECT_TRUE(s.get(k[2]));
        EXPECT_TRUE(s.get(k[3]));
    }
}

TEST_F(CacheTest, CorruptFilesAreDetectedCountedRemoved) {
    const std::string flip = key_of("flip"), trunc = key_of("trunc"), junk = key_of("junk"), hdr = key_of("hdr");
    {
        Store s(opts());
        for (const auto& k : {flip, trunc, junk, hdr}) s.put(k, make_entry(2000, 5));
    }
    {  // flip one payload byte (the last byte of the file is payload: no gzip copy)
        std::fstream f(file_of(dir_, flip), std::ios::in | std::ios::out | std::ios::binary);
        f.seekg(-1, std::ios::end);
        char c;
        f.get(c);
        f.seekp(-1, std::ios::end);
        f.put(static_cast<char>(c ^ 0x01));
    }
    fs::resize_file(file_of(dir_, trunc), fs::file_size(file_of(dir_, trunc)) - 10);
    { std::ofstream(file_of(dir_, junk), std::ios::binary | std::ios::trunc) << "not a cache file"; }
    {  // header lies about the size
        std::ifstream in(file_of(dir_, hdr), std::ios::binary);
        std::string magic, header;
        std::getline(in, magic);
        std::getline(in, header);
        std::string rest((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
        auto h = nlohmann::json::parse(header);
        h["size"] = 1999;
        in.close();
        std::ofstream(file_of(dir_, hdr), std::ios::binary | std::ios::trunc) << magic << "\n" << h.dump() << "\n" << rest;
    }
    Store s(opts());  // fresh store: memory is empty, every get reads disk
    int n = 0;
    for (const auto& k : {flip, trunc, junk, hdr}) {
        EXPECT_FALSE(s.get(k).has_value()) << n;
        EXPECT_FALSE(fs::exists(file_of(dir_, k))) << n;
        ++n;
        EXPECT_EQ(s.stats().corrupt, static_cast<uint64_t>(n));
    }
    auto st = s.stats();
    EXPECT_EQ(st.misses, 4u);
    EXPECT_EQ(st.disk_hits, 0u);
    EXPECT_EQ(st.disk_entries, 0u);
    EXPECT_EQ(st.disk_bytes, 0u);
    // The key works again after a fresh put.
    s.put(flip, make_entry(2000, 5));
    Store s2(opts());
    ASSERT_TRUE(s2.get(flip));
}

// The HTTP layer looks up first and then computes through get_or_compute: one request
// that misses is one miss and one compute, not two misses.
TEST_F(CacheTest, LookupThenComputeCountsOneMiss) {
    Store s(opts());
    const std::string k = key_of("one miss");
    EXPECT_FALSE(s.get(k).has_value());
    bool hit = true;
    s.get_or_compute(k, [] { return make_entry(10, 1); }, &hit);
    EXPECT_FALSE(hit);
    auto st = s.stats();
    EXPECT_EQ(st.misses, 1u);
    EXPECT_EQ(st.computes, 1u);
    s.get_or_compute(k, [] { return make_entry(10, 2); }, &hit);
    EXPECT_TRUE(hit);
    EXPECT_EQ(s.stats().memory_hits, 1u);
    EXPECT_EQ(s.stats().computes, 1u);
}

namespace {
// Waits until pred() holds, checking every millisecond, for at most 30 s: whether it held.
// For counters the store bumps under its own lock (waiters joining a flight), which a test
// can read but not wait on.
template <class Pred>
bool until(Pred pred) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (!pred()) {
        if (std::chrono::steady_clock::now() > end) return false;
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    return true;
}
}  // namespace

TEST_F(CacheTest, SingleFlightComputesOnce) {
    Store s(opts());
    const std::string k = key_of("single flight");
    std::atomic<int> calls{0};
    std::atomic<bool> go{false};
    std::vector<std::thread> threads;
    std::vector<Entry> results(16);
    std::vector<int> hits(16, -1);
    for (int i = 0; i < 16; ++i) {
        threads.emplace_back([&, i] {
            while (!go.load()) std::this_thread::yield();
            bool hit = true;
            results[i] = s.get_or_compute(k, [&] {
                ++calls;
                // Finishes only once the 15 others have joined this flight (no fixed sleep:
                // a caller still on its way cannot arrive after the compute and hit).
                EXPECT_TRUE(until([&] { return s.stats().waits == 15; })) << s.stats().waits << " waiters";
                return make_entry(4096, 42, {{"format", "drc"}});
            }, &hit);
            hits[i] = hit ? 1 : 0;
        });
    }
    go = true;
    for (auto& t : threads) t.join();
    EXPECT_EQ(calls.load(), 1);
    auto st = s.stats();
    EXPECT_EQ(st.computes, 1u);
    EXPECT_EQ(st.waits, 15u);
    for (int i = 0; i < 16; ++i) {
        ASSERT_TRUE(results[i].bytes) << i;
        EXPECT_EQ(*results[i].bytes, *make_entry(4096, 42).bytes) << i;
        EXPECT_EQ(results[i].bytes, results[0].bytes) << i;  // the very same buffer
        EXPECT_EQ(results[i].meta["format"], "drc");
        EXPECT_EQ(hits[i], 0) << i;
    }
    bool hit = false;
    s.get_or_compute(k, [&] { ++calls; return make_entry(1, 1); }, &hit);
    EXPECT_TRUE(hit);
    EXPECT_EQ(calls.load(), 1);
}

TEST_F(CacheTest, ExceptionPropagatesToAllWaitersThenRetries) {
    Store s(opts());
    const std::string k = key_of("throws");
    std::atomic<int> calls{0}, caught{0};
    std::atomic<bool> go{false};
    std::vector<std::thread> threads;
    for (int i = 0; i < 8; ++i) {
        threads.emplace_back([&] {
            while (!go.load()) std::this_thread::yield();
            try {
                s.get_or_compute(k, [&]() -> Entry {
                    ++calls;
                    EXPECT_TRUE(until([&] { return s.stats().waits == 7; })) << s.stats().waits << " waiters";
                    throw std::runtime_error("boom");
                });
            } catch (const std::runtime_error& e) {
                if (std::string(e.what()) == "boom") ++caught;
            }
        });
    }
    go = true;
    for (auto& t : threads) t.join();
    EXPECT_EQ(calls.load(), 1);
    EXPECT_EQ(caught.load(), 8);
    EXPECT_EQ(s.stats().waits, 7u);
    EXPECT_FALSE(s.get(k));
    bool hit = true;
    Entry e = s.get_or_compute(k, [&] { ++calls; return make_entry(10, 1); }, &hit);
    EXPECT_EQ(calls.load(), 2);
    EXPECT_FALSE(hit);
    EXPECT_EQ(e.bytes->size(), 10u);
    EXPECT_TRUE(s.get(k));
}

TEST_F(CacheTest, DifferentKeysComputeConcurrently) {
    Store s(opts());
    constexpr int kN = 4;
    std::mutex mu;
    std::condition_variable cv;
    int inside = 0;
    bool all_met = true;
    std::vector<std::thread> threads;
    for (int i = 0; i < kN; ++i) {
        threads.emplace_back([&, i] {
            s.get_or_compute(key_of("concurrent" + std::to_string(i)), [&] {
                std::unique_lock<std::mutex> lk(mu);
                ++inside;
                cv.notify_all();
                // Each compute waits until all kN are inside at once: impossible if serialized.
                if (!cv.wait_for(lk, std::chrono::seconds(10), [&] { return inside == kN; })) all_met = false;
                return make_entry(100, static_cast<uint8_t>(i));
            });
        });
    }
    for (auto& t : threads) t.join();
    EXPECT_TRUE(all_met);
    EXPECT_EQ(s.stats().computes, static_cast<uint64_t>(kN));
    EXPECT_EQ(s.stats().waits, 0u);
}

TEST_F(CacheTest, StaleTempFilesRemovedAtStartup) {
    const std::string k = key_of("temp");
    fs::create_directories(dir_ + "/" + k.substr(0, 2));
    const std::string base = file_of(dir_, k);
    const std::string dead = base + ".2147483647.0.tmp";                          // owner pid cannot exist
    const std::string old = base + "." + std::to_string(::getpid()) + ".1.tmp";   // live pid, but an hour old
    const std::string live = base + "." + std::to_string(::getpid()) + ".2.tmp";  // in flight: kept
    const std::string probe = dir_ + "/.probe.2147483647.3.tmp";
    for (const auto& p : {dead, old, live, probe}) std::ofstream(p, std::ios::binary) << "partial";
    set_mtime(old, ::time(nullptr) - 3600);
    Store s(opts());
    EXPECT_FALSE(fs::exists(dead));
    EXPECT_FALSE(fs::exists(old));
    EXPECT_FALSE(fs::exists(probe));
    EXPECT_TRUE(fs::exists(live));
    EXPECT_EQ(s.stats().disk_entries, 0u);
    EXPECT_EQ(s.stats().disk_bytes, 0u);
    EXPECT_FALSE(s.get(k));
    // A normal put leaves no temp files behind.
    s.put(k, make_entry(100, 1));
    size_t tmp = 0;
    for (auto& f : fs::recursive_directory_iterator(dir_))
        if (f.path().extension() == ".tmp") ++tmp;
    EXPECT_EQ(tmp, 1u);  // only the "live" one we planted
}

TEST_F(CacheTest, TwoStoresShareADirectory) {
    Store a(opts()), b(opts());
    const std::string k = key_of("shared");
    a.put(k, make_entry(500, 7));
    auto e = b.get(k);  // not in b's index, but on disk
    ASSERT_TRUE(e);
    EXPECT_EQ(*e->bytes, *make_entry(500, 7).bytes);
    EXPECT_EQ(b.stats().disk_hits, 1u);
    EXPECT_EQ(b.stats().disk_entries, 1u);
}

TEST_F(CacheTest, NotWritableWhenDirectoryIsGone) {
    Store s(opts());
    EXPECT_TRUE(s.writable());
    // Replace the folder with a plain file (works as root too, unlike chmod).
    fs::remove_all(dir_);
    { std::ofstream(dir_) << "x"; }
    EXPECT_FALSE(s.writable());
    const std::string k = key_of("ro");
    s.put(k, make_entry(10, 1));  // disk write fails, memory keeps it, nothing thrown
    EXPECT_EQ(s.stats().disk_write_errors, 1u);
    EXPECT_EQ(s.stats().disk_entries, 0u);
    EXPECT_TRUE(s.get(k));
}

#include "cache/redis.hpp"

#include <hiredis/hiredis.h>
#include <sys/time.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <stdexcept>

#include <nlohmann/json.hpp>
#include <openssl/hmac.h>

#include "core/text.hpp"
#include "core/sha256.hpp"

namespace cambium::cache {

namespace {

constexpr const char* kBlobMagic = "CAMBIUM-REDIS-2\n";
constexpr size_t kMaxIdle = 32;

timeval to_timeval(double s) {
    timeval tv{};
    tv.tv_sec = time_t(s);
    tv.tv_usec = suseconds_t((s - double(tv.tv_sec)) * 1e6);
    return tv;
}

RedisReply convert(const redisReply* r) {
    RedisReply out;
    switch (r->type) {
        case REDIS_REPLY_STRING: out.type = RedisReply::string; out.str.assign(r->str, r->len); break;
        case REDIS_REPLY_STATUS: out.type = RedisReply::status; out.str.assign(r->str, r->len); break;
        case REDIS_REPLY_ERROR: out.type = RedisReply::error; out.str.assign(r->str, r->len); break;
        case REDIS_REPLY_INTEGER: out.type = RedisReply::integer; out.integer_value = r->integer; break;
        case REDIS_REPLY_ARRAY:
            out.type = RedisReply::array;
            for (size_t i = 0; i < r->elements; ++i) out.elements.push_back(convert(r->element[i]));
            break;
        default: out.type = RedisReply::nil; break;
    }
    return out;
}

std::string random_token() {
    std::random_device rd;
    char b[40];
    std::snprintf(b, sizeof b, "%08x%08x%08x", rd(), rd(), rd());
    return b;
}

std::string blob_key(const std::string& key) { return "cambium:blob:" + key; }

// A blob's transfer: the command timeout plus its size at 50 MB/s.
double blob_timeout(const RedisOptions& o, double bytes) { return o.command_timeout_s + bytes / 50e6; }
std::string lease_key(const std::string& key) { return "cambium:lease:" + key; }

// HMAC-SHA256(secret, text) as lowercase hex.
std::string hmac_hex(const std::string& secret, const std::string& text) {
    unsigned char mac[EVP_MAX_MD_SIZE];
    unsigned int len = 0;
    if (!HMAC(EVP_sha256(), secret.data(), int(secret.size()), reinterpret_cast<const unsigned char*>(text.data()),
              text.size(), mac, &len))
        throw std::runtime_error("HMAC-SHA256 failed");
    static const char* hex = "0123456789abcdef";
    std::string out;
    for (unsigned int i = 0; i < len; ++i) {
        out += hex[mac[i] >> 4];
        out += hex[mac[i] & 15];
    }
    return out;
}


}  // namespace

Redis::Redis(RedisOptions opt) : opt_(std::move(opt)) {
    const std::string& u = opt_.url;
    const std::string scheme = "redis://";
    if (u.rfind(scheme, 0) != 0) throw std::invalid_argument("--redis wants redis://HOST:PORT[/DB], got \"" + u + "\"");
    std::string rest = u.substr(scheme.size());
    if (const size_t slash = rest.find('/'); slash != std::string::npos) {
        const std::string db = rest.substr(slash + 1);
        rest = rest.substr(0, slash);
        if (!db.empty()) {
            if (db.find_first_not_of("0123456789") != std::string::npos || db.size() > 4)
                throw std::invalid_argument("--redis: database \"" + db + "\" is not a number");
            db_ = std::stoi(db);
        }
    }
    if (rest.find('@') != std::string::npos)
        throw std::invalid_argument("--redis: credentials in the URL are not supported (use a private network)");
    const size_t colon = rest.rfind(':');
    host_ = colon == std::string::npos ? rest : rest.substr(0, colon);
    if (colon != std::string::npos) {
        const std::string p = rest.substr(colon + 1);
        if (p.empty() || p.find_first_not_of("0123456789") != std::string::npos || p.size() > 5 || std::stoi(p) > 65535 ||
            std::stoi(p) == 0)
            throw std::invalid_argument("--redis: bad port \"" + p + "\"");
        port_ = std::stoi(p);
    }
    if (host_.empty()) throw std::invalid_argument("--redis: no host in \"" + u + "\"");
    if (opt_.replica.empty()) opt_.replica = "cambiumd-" + random_token().substr(0, 8);
}

Redis::~Redis() {
    for (redisContext* c : idle_) redisFree(c);
}

bool Redis::up() const {
    std::lock_guard<std::mutex> lk(mu_);
    return !down_ || std::chrono::steady_clock::now() >= down_until_;
}

Redis::Stats Redis::stats() const {
    std::lock_guard<std::mutex> lk(mu_);
    return st_;
}

void Redis::mark_down(const std::string& why) {
    std::lock_guard<std::mutex> lk(mu_);
    ++st_.failures;
    backoff_s_ = backoff_s_ == 0 ? 0.5 : std::min(backoff_s_ * 2, 8.0);
    down_until_ = std::chrono::steady_clock::now() +
                  std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(backoff_s_));
    if (!down_) {
        down_ = true;
        ++st_.down_transitions;
        std::fprintf(stderr, "cambiumd: redis %s:%d unavailable (%s); serving from the local cache\n", host_.c_str(), port_,
                     why.c_str());
    }
    for (redisContext* c : idle_) redisFree(c);
    idle_.clear();
}

redisContext* Redis::acquire() {
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (down_ && std::chrono::steady_clock::now() < down_until_) {
            ++st_.skipped;
            return nullptr;
        }
        if (!idle_.empty()) {
            redisContext* c = idle_.back();
            idle_.pop_back();
            return c;
        }
    }
    redisContext* c = redisConnectWithTimeout(host_.c_str(), port_, to_timeval(opt_.connect_timeout_s));
    if (!c || c->err) {
        mark_down(c ? c->errstr : "cannot allocate a connection");
        if (c) redisFree(c);
        return nullptr;
    }
    redisSetTimeout(c, to_timeval(opt_.command_timeout_s));
    if (!opt_.password.empty()) {
        auto* r = static_cast<redisReply*>(redisCommand(c, "AUTH %b", opt_.password.data(), opt_.password.size()));
        const std::string err = !r ? std::string(c->errstr) : r->type == REDIS_REPLY_ERROR ? std::string(r->str, r->len) : "";
        if (r) freeReplyObject(r);
        if (!r || !err.empty()) {
            mark_down("AUTH failed: " + err);
            redisFree(c);
            return nullptr;
        }
    }
    if (db_ != 0) {
        auto* r = static_cast<redisReply*>(redisCommand(c, "SELECT %d", db_));
        const bool ok = r && r->type != REDIS_REPLY_ERROR;
        if (r) freeReplyObject(r);
        if (!ok) {
            mark_down("SELECT failed");
            redisFree(c);
            return nullptr;
        }
    }
    return c;
}

void Redis::release(redisContext* c, bool broken) {
    if (broken) {
        redisFree(c);
        return;
    }
    std::lock_guard<std::mutex> lk(mu_);
    if (down_) {
        down_ = false;
        backoff_s_ = 0;
        std::fprintf(stderr, "cambiumd: redis %s:%d available again\n", host_.c_str(), port_);
    }
    if (idle_.size() < kMaxIdle) idle_.push_back(c);
    else redisFree(c);
}

std::optional<RedisReply> Redis::command(const std::vector<std::string>& argv, double timeout_s) {
    redisContext* c = acquire();
    if (!c) return std::nullopt;
    if (timeout_s > 0) redisSetTimeout(c, to_timeval(timeout_s));
    std::vector<const char*> args;
    std::vector<size_t> lens;
    for (const std::string& a : argv) {
        args.push_back(a.data());
        lens.push_back(a.size());
    }
    auto* r = static_cast<redisReply*>(redisCommandArgv(c, int(args.size()), args.data(), lens.data()));
    if (!r) {
        const std::string why = c->errstr[0] ? c->errstr : "no reply";
        redisFree(c);
        mark_down(why);
        return std::nullopt;
    }
    RedisReply out = convert(r);
    freeReplyObject(r);
    if (timeout_s > 0) redisSetTimeout(c, to_timeval(opt_.command_timeout_s));
    release(c, false);
    std::lock_guard<std::mutex> lk(mu_);
    ++st_.commands;
    if (out.type == RedisReply::error) ++st_.error_replies;
    return out;
}

// ---- RedisTier ---------------------------------------------------------------------------

RedisTier::RedisTier(std::shared_ptr<Redis> redis) : redis_(std::move(redis)) {}

std::optional<Entry> RedisTier::get(const std::string& key) {
    auto r = redis_->command({"GET", blob_key(key)}, blob_timeout(redis_->options(), double(redis_->options().max_blob_bytes)));
    if (!r || r->type != RedisReply::string) {
        ++misses_;
        return std::nullopt;
    }
    const std::string& v = r->str;
    const size_t magic = std::char_traits<char>::length(kBlobMagic);
    const size_t nl = v.size() > magic ? v.find('\n', magic) : std::string::npos;
    auto corrupt = [&]() -> std::optional<Entry> {
        ++corrupt_;
        ++misses_;
        redis_->command({"DEL", blob_key(key)});
        std::fprintf(stderr, "cambiumd: redis blob %s failed verification; deleted\n", key.c_str());
        return std::nullopt;
    };
    if (v.compare(0, magic, kBlobMagic) != 0 || nl == std::string::npos) return corrupt();
    const nlohmann::json h = nlohmann::json::parse(v.begin() + long(magic), v.begin() + long(nl), nullptr, false);
    if (h.is_discarded() || !h.is_object() || !h.contains("sha256") || !h.contains("size") || !h.contains("key") ||
        !h["key"].is_string() || h["key"] != key)
        return corrupt();  // not written for this key
    const std::string& secret = redis_->options().secret;
    if (!secret.empty()) {
        if (!h.contains("mac") || !h["mac"].is_string()) return corrupt();
        nlohmann::json unsigned_h = h;
        unsigned_h.erase("mac");
        if (!constant_time_equal(hmac_hex(secret, unsigned_h.dump()), h["mac"].get<std::string>())) return corrupt();
    }
    const size_t size = v.size() - nl - 1;
    if (h.value("size", uint64_t(0)) != size || sha256_hex(v.data() + nl + 1, size) != h.value("sha256", "")) return corrupt();
    Entry e;
    e.meta = h.value("meta", nlohmann::json::object());
    e.bytes = std::make_shared<const std::vector<uint8_t>>(v.begin() + long(nl) + 1, v.end());
    ++hits_;
    return e;
}

bool RedisTier::put(const std::string& key, const Entry& e) {
    const size_t size = e.bytes ? e.bytes->size() : 0;
    if (size > redis_->options().max_blob_bytes) {
        ++too_big_;
        return false;
    }
    nlohmann::json h = {{"key", key},
                        {"meta", e.meta},
                        {"sha256", sha256_hex(size ? e.bytes->data() : nullptr, size)},
                        {"size", size}};
    if (!redis_->options().secret.empty()) h["mac"] = hmac_hex(redis_->options().secret, h.dump());
    std::string v = std::string(kBlobMagic) + h.dump() + "\n";
    if (size) v.append(reinterpret_cast<const char*>(e.bytes->data()), size);
    auto r = redis_->command({"SET", blob_key(key), v}, blob_timeout(redis_->options(), double(v.size())));
    const bool ok = r && r->type == RedisReply::status;
    if (ok) ++puts_;
    return ok;
}

RemoteTier::Lease RedisTier::lease(const std::string& key) {
    Lease l;
    l.token = redis_->options().replica + ":" + random_token();
    const std::string ms = std::to_string(long(std::lround(redis_->options().lease_s * 1000)));
    auto r = redis_->command({"SET", lease_key(key), l.token, "NX", "PX", ms});
    if (!r || r->type == RedisReply::error) {
        l.state = Lease::unavailable;
    } else if (r->type == RedisReply::status) {
        l.state = Lease::granted;
        ++leases_;
    } else {
        l.state = Lease::held_elsewhere;
        ++lease_waits_;
    }
    return l;
}

bool RedisTier::lease_held(const std::string& key) {
    auto r = redis_->command({"EXISTS", lease_key(key)});
    return r && r->type == RedisReply::integer && r->integer_value == 1;
}

void RedisTier::renew(const std::string& key, const std::string& token) {
    static const char* kScript =
        "if redis.call('GET', KEYS[1]) == ARGV[1] then return redis.call('PEXPIRE', KEYS[1], ARGV[2]) end return 0";
    redis_->command({"EVAL", kScript, "1", lease_key(key), token,
                     std::to_string(long(std::lround(redis_->options().lease_s * 1000)))});
}

void RedisTier::release(const std::string& key, const std::string& token) {
    static const char* kScript = "if redis.call('GET', KEYS[1]) == ARGV[1] then return redis.call('DEL', KEYS[1]) end return 0";
    redis_->command({"EVAL", kScript, "1", lease_key(key), token});
}

RemoteStats RedisTier::stats() const {
    RemoteStats s;
    s.hits = hits_;
    s.misses = misses_;
    s.puts = puts_;
    s.too_big = too_big_;
    s.corrupt = corrupt_;
    s.leases = leases_;
    s.lease_waits = lease_waits_;
    const Redis::Stats r = redis_->stats();
    s.commands = r.commands;
    s.failures = r.failures;
    s.skipped = r.skipped;
    s.down_transitions = r.down_transitions;
    s.up = redis_->up();
    return s;
}

}  // namespace cambium::cache

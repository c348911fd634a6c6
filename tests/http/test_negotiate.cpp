// Content negotiation and conditional requests (http/negotiate.hpp) on tables of header
// values, without a server.
#include <gtest/gtest.h>

#include <cstdint>

#include "http/negotiate.hpp"

using namespace cambium::http;

TEST(Negotiate, JsonMediaTypes) {
    const struct {
        const char* type;
        bool json;
    } rows[] = {{"application/json", true},
                {"Application/JSON; charset=utf-8", true},
                {" application/json ;q=1", true},
                {"application/vnd.cambium.spec+json", true},
                {"application/+json", false},
                {"text/json", false},
                {"application/jsonx", false},
                {"", false},
                {"application/x-www-form-urlencoded", false}};
    for (const auto& r : rows) EXPECT_EQ(is_json_type(r.type), r.json) << r.type;
}

TEST(Negotiate, AcceptPicksTheMostSpecificRange) {
    const struct {
        const char* accept;
        const char* type;
        double q;
    } rows[] = {{"model/gltf-binary", "model/gltf-binary", 1},
                {"model/*;q=0.5, */*;q=0.1", "model/gltf-binary", 0.5},
                {"*/*;q=0.1, model/gltf-binary;q=0", "model/gltf-binary", 0},
                {"application/json, */*;q=0.2", "model/gltf-binary", 0.2},
                {"application/json", "model/gltf-binary", 0},
                {"MODEL/GLTF-BINARY;Q=0.7", "model/gltf-binary", 0.7},
                {"model/gltf-binary;q=2", "model/gltf-binary", 0},      // out of range: not acceptable
                {"model/gltf-binary;q=abc", "model/gltf-binary", 0},
                {"", "application/json", 0},
                {",,, application/json;q=0.3 ,", "application/json", 0.3}};
    for (const auto& r : rows) EXPECT_DOUBLE_EQ(quality(parse_accept(r.accept), r.type), r.q) << r.accept;
}

TEST(Negotiate, SingleByteRanges) {
    const uint64_t size = 1000;
    const struct {
        const char* header;
        ByteRange::Kind kind;
        uint64_t first, last;
    } rows[] = {{"bytes=0-99", ByteRange::single, 0, 99},
                {"bytes=900-", ByteRange::single, 900, 999},
                {"bytes=-100", ByteRange::single, 900, 999},
                {"bytes=-5000", ByteRange::single, 0, 999},
                {"bytes=990-5000", ByteRange::single, 990, 999},
                {"BYTES= 10 - 20", ByteRange::single, 10, 20},
                {"bytes=1000-", ByteRange::unsatisfiable, 0, 0},
                {"bytes=-0", ByteRange::unsatisfiable, 0, 0},
                {"bytes=0-1,5-6", ByteRange::none, 0, 0},  // several ranges: the whole body
                {"bytes=20-10", ByteRange::none, 0, 0},
                {"bytes=a-b", ByteRange::none, 0, 0},
                {"items=0-1", ByteRange::none, 0, 0},
                {"bytes=99999999999999999999-", ByteRange::none, 0, 0},
                {"", ByteRange::none, 0, 0}};
    for (const auto& r : rows) {
        const ByteRange b = parse_range(r.header, size);
        EXPECT_EQ(b.kind, r.kind) << r.header;
        if (r.kind == ByteRange::single) {
            EXPECT_EQ(b.first, r.first) << r.header;
            EXPECT_EQ(b.last, r.last) << r.header;
        }
    }
    EXPECT_EQ(parse_range("bytes=-1", 0).kind, ByteRange::unsatisfiable);  // an empty body has no last byte
}

TEST(Negotiate, IfNoneMatchIsAWeakComparison) {
    const std::string etag = "\"abc\"";
    const struct {
        const char* header;
        bool match;
    } rows[] = {{"\"abc\"", true},   {"W/\"abc\"", true}, {"\"x\", \"abc\"", true}, {"*", true},
                {"\"abc-gzip\"", false}, {"abc", false},      {"", false},              {"\"ABC\"", false}};
    for (const auto& r : rows) EXPECT_EQ(etag_matches(r.header, etag), r.match) << r.header;
}

TEST(Negotiate, AcceptEncodingGzip) {
    const struct {
        const char* header;
        bool gzip;
    } rows[] = {{"gzip", true},         {"GZIP;q=0.5", true},      {"x-gzip", true},          {"gzip;q=0", false},
                {"*", true},            {"*;q=0", false},          {"br, *;q=0.1", true},     {"*, gzip;q=0", false},
                {"identity", false},    {"", false},               {"deflate, br", false},    {" gzip ; q=1 ", true}};
    for (const auto& r : rows) EXPECT_EQ(accepts_gzip(r.header), r.gzip) << r.header;
}

TEST(Negotiate, DeclaredContentLength) {
    EXPECT_EQ(declared_length(""), 0u);
    EXPECT_EQ(declared_length("0"), 0u);
    EXPECT_EQ(declared_length("1234"), 1234u);
    EXPECT_EQ(declared_length("12a"), 0u);
    EXPECT_EQ(declared_length("-1"), 0u);
    EXPECT_EQ(declared_length("18446744073709551615"), UINT64_MAX);  // 20 digits: too long
    EXPECT_EQ(declared_length("9999999999999999999"), 9999999999999999999ull);
}

// A decoder for the PNGs preview::encode_png writes (8-bit RGB, one IDAT run, the five
// row filters), for tests: checks the signature, the chunks' CRCs and IHDR with gtest
// assertions and undoes the filters. Header-only; link zlib.
#pragma once
#include <gtest/gtest.h>
#include <zlib.h>

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "preview/preview.hpp"

namespace cambium::test {

inline uint32_t be32(const uint8_t* p) { return uint32_t(p[0]) << 24 | uint32_t(p[1]) << 16 | uint32_t(p[2]) << 8 | p[3]; }

// Independent PNG reader for 8-bit RGB (channels 3) or RGBA (channels 4, colour type 6),
// non-interlaced: checks the signature, every chunk's CRC and the IHDR fields, inflates
// the IDAT stream and undoes the filters. The pixels, rows top to bottom (empty on failure).
inline std::vector<uint8_t> decode_png_pixels(const std::vector<uint8_t>& png, int channels, int& w, int& h) {
    static const uint8_t sig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    std::vector<uint8_t> bad;
    w = h = 0;
    EXPECT_GE(png.size(), 8u);
    if (png.size() < 8 || std::memcmp(png.data(), sig, 8) != 0) {
        ADD_FAILURE() << "bad PNG signature";
        return bad;
    }
    size_t at = 8;
    std::vector<uint8_t> idat;
    bool seen_end = false, first = true;
    while (at + 12 <= png.size()) {
        const uint32_t len = be32(png.data() + at);
        if (at + 12 + len > png.size()) {
            ADD_FAILURE() << "chunk runs past the end";
            return bad;
        }
        const std::string type(reinterpret_cast<const char*>(png.data() + at + 4), 4);
        const uint8_t* data = png.data() + at + 8;
        const uint32_t crc = be32(data + len);
        const uLong want = crc32(crc32(0L, Z_NULL, 0), png.data() + at + 4, len + 4);
        EXPECT_EQ(crc, uint32_t(want)) << "CRC of chunk " << type;
        if (first) {
            EXPECT_EQ(type, "IHDR") << "IHDR must come first";
        }
        first = false;
        if (type == "IHDR") {
            EXPECT_EQ(len, 13u);
            w = int(be32(data));
            h = int(be32(data + 4));
            EXPECT_EQ(data[8], 8) << "bit depth";
            EXPECT_EQ(data[9], channels == 4 ? 6 : 2) << "colour type";
            EXPECT_EQ(data[10], 0);
            EXPECT_EQ(data[11], 0);
            EXPECT_EQ(data[12], 0) << "interlace";
        } else if (type == "IDAT") {
            idat.insert(idat.end(), data, data + len);
        } else if (type == "IEND") {
            EXPECT_EQ(len, 0u);
            seen_end = true;
            at += 12 + len;
            break;
        }
        at += 12 + len;
    }
    EXPECT_TRUE(seen_end);
    EXPECT_EQ(at, png.size()) << "bytes after IEND";
    if (w <= 0 || h <= 0) return bad;
    const size_t bpp = size_t(channels), stride = size_t(w) * bpp;
    std::vector<uint8_t> raw(size_t(h) * (stride + 1));
    uLongf rawlen = uLongf(raw.size());
    EXPECT_EQ(uncompress(raw.data(), &rawlen, idat.data(), uLong(idat.size())), Z_OK);
    EXPECT_EQ(rawlen, raw.size());
    std::vector<uint8_t> out(stride * size_t(h));
    std::vector<uint8_t> zero(stride, 0);
    for (int y = 0; y < h; ++y) {
        const uint8_t f = raw[size_t(y) * (stride + 1)];
        const uint8_t* src = raw.data() + size_t(y) * (stride + 1) + 1;
        uint8_t* cur = out.data() + size_t(y) * stride;
        const uint8_t* prev = y ? cur - stride : zero.data();
        EXPECT_LE(f, 4) << "filter type";
        for (size_t i = 0; i < stride; ++i) {
            const int a = i >= bpp ? cur[i - bpp] : 0, b = prev[i], c = i >= bpp ? prev[i - bpp] : 0;
            int pred = 0;
            if (f == 1) pred = a;
            if (f == 2) pred = b;
            if (f == 3) pred = (a + b) / 2;
            if (f == 4) {
                const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
                pred = (pa <= pb && pa <= pc) ? a : (pb <= pc ? b : c);
            }
            cur[i] = uint8_t(src[i] + pred);
        }
    }
    return out;
}

inline preview::Image decode_png(const std::vector<uint8_t>& png) {
    int w = 0, h = 0;
    std::vector<uint8_t> px = decode_png_pixels(png, 3, w, h);
    if (px.empty()) return preview::Image();
    preview::Image out(w, h, {0, 0, 0});
    out.rgb = std::move(px);
    return out;
}

}  // namespace cambium::test

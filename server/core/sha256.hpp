// Lowercase hex SHA-256 (OpenSSL EVP) of arbitrary bytes: skeleton hashes, cache keys,
// cancel tokens, blob checks.
#pragma once
#include <cstddef>
#include <stdexcept>
#include <string>

#include <openssl/evp.h>

namespace cambium {

inline std::string sha256_hex(const void* data, size_t size) {
    unsigned char md[EVP_MAX_MD_SIZE];
    unsigned int len = 0;
    if (EVP_Digest(data, size, md, &len, EVP_sha256(), nullptr) != 1 || len != 32)
        throw std::runtime_error("sha256: EVP_Digest failed");
    static const char* hex = "0123456789abcdef";
    std::string s(2 * len, '0');
    for (unsigned i = 0; i < len; ++i) {
        s[2 * i] = hex[md[i] >> 4];
        s[2 * i + 1] = hex[md[i] & 15];
    }
    return s;
}

}  // namespace cambium

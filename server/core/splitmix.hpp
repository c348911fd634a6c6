// splitmix64 (Steele, Lea and Flood 2014): one step of the generator, the golden-ratio
// increment then its output mix. The deterministic, platform-independent hash the bark,
// its maps and the wind data draw from.
#pragma once
#include <cstdint>

namespace cambium {

inline uint64_t splitmix64(uint64_t x) {
    x += 0x9E3779B97F4A7C15ull;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
    return x ^ (x >> 31);
}

}  // namespace cambium

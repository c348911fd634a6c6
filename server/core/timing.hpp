// Milliseconds between steady-clock instants, for the stage timings every layer reports,
// and their rounding in answers.
#pragma once
#include <chrono>
#include <cmath>

namespace cambium {

inline double ms_between(std::chrono::steady_clock::time_point a, std::chrono::steady_clock::time_point b) {
    return std::chrono::duration<double, std::milli>(b - a).count();
}

inline double ms_since(std::chrono::steady_clock::time_point t0) {
    return ms_between(t0, std::chrono::steady_clock::now());
}

// A duration or fraction rounded to 3 decimals, as answers and metadata report them.
inline double round_ms(double v) { return std::round(v * 1000) / 1000; }

}  // namespace cambium

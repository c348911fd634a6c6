// Small helpers shared by the benchmark executables (not tests).
#pragma once
#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>

namespace cambium::bench {

// Median of the samples (upper median for an even count); 0 for none.
inline double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0 : v[v.size() / 2];
}

// Standard output of a shell command ("" if it cannot be started).
inline std::string run_capture(const std::string& cmd) {
    std::string out;
    FILE* p = popen(cmd.c_str(), "r");
    if (!p) return out;
    char buf[65536];
    size_t n;
    while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
    pclose(p);
    return out;
}

}  // namespace cambium::bench

// Process start-up tuning shared by the executables (cambium, cambiumd, bench_core).
//
// Why: on the virtual machines this runs on, a first touch of a 4 KiB page costs
// ~15 us (measured: 122 MiB of fresh malloc memory takes 460-650 ms to fault in, and
// 15 ms with transparent huge pages). A mesh request allocates hundreds of MiB, so page
// faults would dominate every stage. glibc (>= 2.35) advises transparent huge pages
// for its heap when the tunable glibc.malloc.hugetlb=1 is set, but tunables are read
// only at process start: enable_huge_pages() adds it to GLIBC_TUNABLES and re-executes
// the program once. It does nothing when THP is unavailable ("never"), when the tunable
// is already set, or when CAMBIUM_HUGE_PAGES=0.
#pragma once
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>

namespace cambium {

inline void enable_huge_pages(char** argv) {
    const char* opt = std::getenv("CAMBIUM_HUGE_PAGES");
    if (opt && std::strcmp(opt, "0") == 0) return;
    const char* cur = std::getenv("GLIBC_TUNABLES");
    if (cur && std::strstr(cur, "glibc.malloc.hugetlb")) return;  // already decided
    std::ifstream thp("/sys/kernel/mm/transparent_hugepage/enabled");
    std::string mode;
    std::getline(thp, mode);
    if (mode.empty() || mode.find("[never]") != std::string::npos) return;
    // arena_max=1: memory of threads' own arenas gets no huge pages; with one arena the
    // parallel GLB encode ran 2 chunks in 332 ms instead of 542 ms (1.31 M triangles).
    const char* add = "glibc.malloc.hugetlb=1:glibc.malloc.arena_max=1";
    std::string v = cur && *cur ? std::string(cur) + ":" + add : add;
    ::setenv("GLIBC_TUNABLES", v.c_str(), 1);
    ::execv("/proc/self/exe", argv);
    // exec failed (no /proc): carry on without huge pages; the tunable stays set so a
    // child process does not try again.
}

}  // namespace cambium

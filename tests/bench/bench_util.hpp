// Small helpers shared by the benchmark executables (not tests).
#pragma once
#include <algorithm>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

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

// The benchmark's tree as a spec document: the file `spec_file` when given, else
// {"skeleton": <gen_tree.py n --seed seed>}. *what names it for the report. A null
// document (with the reason on stderr) when the generator cannot be run.
inline nlohmann::json tree_doc(const std::string& spec_file, const std::string& gen, int n, int seed,
                               std::string* what) {
    nlohmann::json doc;
    if (!spec_file.empty()) {
        std::ifstream f(spec_file);
        std::stringstream ss;
        ss << f.rdbuf();
        *what = spec_file;
        return nlohmann::json::parse(ss.str());
    }
    const std::string skel = run_capture("python3 " + gen + " " + std::to_string(n) + " --seed " + std::to_string(seed));
    if (skel.empty()) {
        std::fprintf(stderr, "cannot run %s\n", gen.c_str());
        return nullptr;
    }
    doc["skeleton"] = nlohmann::json::parse(skel);
    *what = "gen_tree " + std::to_string(n) + " seed " + std::to_string(seed);
    return doc;
}

}  // namespace cambium::bench

// cambium: command-line client.
//   cambium mesh SPEC.json -o tree.glb|tree.drc [--voxel V] [--quiet] [--server URL]
//       meshes a spec with the engine in-process; the format follows the extension.
//       With --server URL (e.g. http://127.0.0.1:8080) it submits the spec to cambiumd
//       instead (POST /v1/meshes), downloads the asset and prints the metadata.
//   cambium devices
//       lists the OpenCL platforms and devices (select with CAMBIUM_CL_PLATFORM /
//       CAMBIUM_CL_DEVICE: an index or a name substring).
// Exit codes: 0 ok, 1 runtime failure (or a server/network fault), 2 usage, 3 invalid spec
// (problem printed as JSON; with --server any 4xx problem the server answers).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

#include <sys/resource.h>
#include <unistd.h>

#include <httplib.h>

#include "core/process_tuning.hpp"
#include "engine/engine.hpp"

namespace {

int usage() {
    std::fprintf(stderr,
                 "usage: cambium mesh SPEC.json -o OUT.glb|OUT.drc|OUT.vdb|OUT.png [--voxel V] [--quiet] [--server URL]\n"
                 "       (.vdb: the OpenVDB level set, POST /v1/volumes; .png: the preview, POST /v1/previews)\n"
                 "       cambium devices\n");
    return 2;
}

bool ends_with(const std::string& s, const std::string& suf) {
    return s.size() >= suf.size() && s.compare(s.size() - suf.size(), suf.size(), suf) == 0;
}

void print_problem(const cambium::Problem& p) {
    nlohmann::json j = {{"type", "https://cambium.dev/problems/" + p.type},
                        {"title", p.title},
                        {"status", p.status},
                        {"detail", p.detail}};
    if (!p.pointer.empty()) j["pointer"] = p.pointer;
    std::fprintf(stderr, "%s\n", j.dump(2).c_str());
}

// Splits "http://host:port/prefix" into "http://host:port" and "/prefix" (no trailing /).
bool split_url(const std::string& url, std::string& origin, std::string& prefix) {
    const size_t scheme = url.find("://");
    if (scheme == std::string::npos) return false;
    const std::string s = url.substr(0, scheme);
    if (s != "http" && s != "https") return false;
    const size_t slash = url.find('/', scheme + 3);
    origin = url.substr(0, slash);
    prefix = slash == std::string::npos ? std::string() : url.substr(slash);
    while (!prefix.empty() && prefix.back() == '/') prefix.pop_back();
    return origin.size() > scheme + 3;
}

// Prints the server's answer to a failed request: its problem document when it sent one.
int report_http_failure(const std::string& what, const httplib::Result& r) {
    if (!r) {
        std::fprintf(stderr, "cambium: %s: %s\n", what.c_str(), httplib::to_string(r.error()).c_str());
        return 1;
    }
    auto j = nlohmann::json::parse(r->body, nullptr, false);
    if (!j.is_discarded() && j.is_object() && j.contains("status")) std::fprintf(stderr, "%s\n", j.dump(2).c_str());
    else std::fprintf(stderr, "cambium: %s: HTTP %d %s\n", what.c_str(), r->status, r->body.substr(0, 500).c_str());
    return r->status >= 400 && r->status < 500 ? 3 : 1;
}

// cambium mesh --server: POST /v1/meshes, then GET the asset (progress on stderr).
int mesh_remote(const std::string& server, std::string text, const std::string& out, cambium::Format fmt, bool progress) {
    std::string origin, prefix;
    if (!split_url(server, origin, prefix)) {
        std::fprintf(stderr, "cambium: --server wants http://HOST:PORT or https://HOST:PORT, got %s\n", server.c_str());
        return 2;
    }
    // The format follows the output's extension, as in-process.
    auto j = nlohmann::json::parse(text, nullptr, false);
    if (!j.is_discarded() && j.is_object()) {
        j["format"] = cambium::format_name(fmt);
        text = j.dump();
    }
    httplib::Client cli(origin);
    cli.set_connection_timeout(10);
    cli.set_read_timeout(3600);  // the server's time budget bounds a compute
    cli.set_write_timeout(60);
    auto show = [&](const char* stage, uint64_t cur, uint64_t total) {
        if (!progress) return;
        if (total) std::fprintf(stderr, "\r%-9s %5.1f%%", stage, 100.0 * double(cur) / double(total));
        else std::fprintf(stderr, "\r%-9s %8llu bytes", stage, (unsigned long long)cur);
    };

    const auto t0 = std::chrono::steady_clock::now();
    httplib::Headers headers = {{"Accept", "application/json"}};
    const std::string route = fmt == cambium::Format::vdb   ? "/v1/volumes"
                              : fmt == cambium::Format::png ? "/v1/previews"
                                                            : "/v1/meshes";
    auto r = cli.Post(
        prefix + route, headers, text.size(),
        [&](size_t off, size_t len, httplib::DataSink& sink) {
            const size_t n = std::min<size_t>(len, 1 << 16);
            sink.write(text.data() + off, n);
            show("upload", off + n, text.size());
            if (off + n == text.size() && progress) std::fprintf(stderr, "\r%-9s on %s   ", "meshing", server.c_str());
            return true;
        },
        "application/json");
    if (progress) std::fprintf(stderr, "\n");
    if (!r || r->status != 200) return report_http_failure("POST " + server + route, r);
    auto meta = nlohmann::json::parse(r->body, nullptr, false);
    if (meta.is_discarded() || !meta.is_object() || !meta.contains("asset")) {
        std::fprintf(stderr, "cambium: the server's answer is not mesh metadata: %s\n", r->body.substr(0, 500).c_str());
        return 1;
    }
    const auto t1 = std::chrono::steady_clock::now();
    const std::string asset = meta.value("asset", std::string());
    auto g = cli.Get(prefix + asset, httplib::Headers{}, [&](uint64_t cur, uint64_t total) {
        show("download", cur, total);
        return true;
    });
    if (progress) std::fprintf(stderr, "\n");
    if (!g || g->status != 200) return report_http_failure("GET " + server + asset, g);
    const auto t2 = std::chrono::steady_clock::now();
    const uint64_t want = meta.value("bytes", uint64_t(0));
    if (g->body.size() != want) {
        std::fprintf(stderr, "cambium: %s: got %zu bytes, the metadata says %llu\n", asset.c_str(), g->body.size(),
                     (unsigned long long)want);
        return 1;
    }
    std::ofstream o(out, std::ios::binary);
    o.write(g->body.data(), std::streamsize(g->body.size()));
    if (!o) {
        std::fprintf(stderr, "cambium: cannot write %s\n", out.c_str());
        return 1;
    }
    auto ms = [](auto a, auto b) { return std::chrono::duration<double, std::milli>(b - a).count(); };
    std::printf("%s: %llu internodes, %llu primitives, %llu vertices, %llu triangles, %llu bytes %s (cache %s)\n",
                out.c_str(), (unsigned long long)meta.value("internodes", uint64_t(0)),
                (unsigned long long)meta.value("primitives", uint64_t(0)),
                (unsigned long long)meta.value("vertices", uint64_t(0)),
                (unsigned long long)meta.value("triangles", uint64_t(0)), (unsigned long long)want,
                meta.value("format", std::string("?")).c_str(), meta.value("cache", std::string("?")).c_str());
    std::string times;
    if (meta.contains("timings_ms") && meta["timings_ms"].is_object())
        for (const auto& [k, v] : meta["timings_ms"].items())
            if (v.is_number()) {
                char b[64];
                std::snprintf(b, sizeof b, "%s%s %.1f", times.empty() ? "" : "  ", k.c_str(), v.get<double>());
                times += b;
            }
    std::printf("server time ms: %s\n", times.c_str());
    std::printf("client time ms: request %.1f  download %.1f  total %.1f\n", ms(t0, t1), ms(t1, t2), ms(t0, t2));
    if (meta.contains("bounds")) std::printf("bounds %s\n", meta["bounds"].dump().c_str());
    std::printf("server %s asset %s\n", server.c_str(), asset.c_str());
    std::printf("skeleton %s key %s\n", meta.value("skeleton_hash", std::string()).c_str(),
                meta.value("key", std::string()).c_str());
    return 0;
}

int cmd_mesh(int argc, char** argv) {
    std::string in, out, server;
    double voxel = 0;
    bool quiet = false;
    for (int i = 0; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "-o" && i + 1 < argc) out = argv[++i];
        else if (a == "--server" && i + 1 < argc) server = argv[++i];
        else if (a == "--voxel" && i + 1 < argc) voxel = std::atof(argv[++i]);
        else if (a == "--quiet" || a == "-q") quiet = true;
        else if (!a.empty() && a[0] == '-') return usage();
        else if (in.empty()) in = a;
        else return usage();
    }
    if (in.empty() || out.empty()) return usage();
    cambium::RunOptions opt;
    if (ends_with(out, ".glb")) opt.format = cambium::Format::glb;
    else if (ends_with(out, ".drc")) opt.format = cambium::Format::drc;
    else if (ends_with(out, ".vdb")) opt.format = cambium::Format::vdb;
    else if (ends_with(out, ".png")) opt.format = cambium::Format::png;
    else {
        std::fprintf(stderr, "cambium: output must end in .glb, .drc, .vdb or .png: %s\n", out.c_str());
        return 2;
    }
    std::ifstream f(in, std::ios::binary);
    if (!f) {
        std::fprintf(stderr, "cambium: cannot read %s\n", in.c_str());
        return 1;
    }
    std::stringstream ss;
    ss << f.rdbuf();
    std::string text = ss.str();
    if (voxel > 0) {  // --voxel overrides mesh.voxel_size
        auto j = nlohmann::json::parse(text, nullptr, false);
        if (!j.is_discarded() && j.is_object()) {
            j["mesh"]["voxel_size"] = voxel;
            text = j.dump();
        }
    }
    if (!server.empty()) return mesh_remote(server, text, out, opt.format, !quiet && isatty(2));
    if (!quiet && isatty(2)) {
        opt.progress = [](const std::string& stage, double fr) {
            std::fprintf(stderr, "\r%-9s %5.1f%%", stage.c_str(), 100 * fr);
            if (stage == "done") std::fprintf(stderr, "\n");
        };
    }
    try {
        auto engine = cambium::Engine::create_default();
        const cambium::MeshResult r = engine->run_text(text, opt);
        std::ofstream o(out, std::ios::binary);
        o.write(reinterpret_cast<const char*>(r.bytes.data()), std::streamsize(r.bytes.size()));
        if (!o) {
            std::fprintf(stderr, "cambium: cannot write %s\n", out.c_str());
            return 1;
        }
        struct rusage ru {};
        getrusage(RUSAGE_SELF, &ru);
        const auto& t = r.times;
        if (r.format == cambium::Format::png)
            std::printf("%s: %zu internodes, %zu primitives, %dx%d preview, %.1f%% of it the tree, %zu bytes png\n",
                        out.c_str(), r.internodes, r.primitives, r.width, r.height, 100 * r.hit_fraction, r.bytes.size());
        else if (r.format == cambium::Format::vdb)
            std::printf("%s: %zu internodes, %zu primitives, %zu active bricks, %zu active voxels, %zu grids, %zu bytes vdb\n",
                        out.c_str(), r.internodes, r.primitives, r.evaluated_bricks, r.active_voxels, r.grids,
                        r.bytes.size());
        else
            std::printf("%s: %zu internodes, %zu primitives, %zu active bricks (%zu candidates, %zu inside), "
                        "%zu vertices, %zu triangles, %zu bytes %s\n",
                        out.c_str(), r.internodes, r.primitives, r.evaluated_bricks, r.candidate_bricks, r.inside_bricks,
                        r.mesh.vertex_count(), r.mesh.triangle_count(), r.bytes.size(), cambium::format_name(r.format));
        std::printf("time ms: parse %.1f  skeleton %.1f  build %.1f  evaluate %.1f (index %.1f, classify %.1f, "
                    "kernel %.1f)  mesh %.1f (grid %.1f, contour %.1f, normals %.1f)  encode %.1f  total %.1f\n",
                    t.parse_ms, t.skeleton_ms, t.build_ms, t.evaluate_ms(), t.index_ms, t.classify_ms, t.kernel_ms,
                    t.mesh_ms(), t.grid_ms, t.contour_ms, t.normals_ms, t.encode_ms, t.total_ms());
        std::printf("kernel: %.3g primitive evaluations, %.3g evals/s on %s (program build %.0f ms); peak RSS %ld MiB\n",
                    r.prim_evals, t.kernel_ms > 0 ? r.prim_evals / (t.kernel_ms * 1e-3) : 0.0,
                    engine->runtime().describe().c_str(), engine->runtime().build_ms(), ru.ru_maxrss / 1024);
        std::printf("skeleton %s key %s\n", r.skeleton_hash.c_str(), r.key.c_str());
        return 0;
    } catch (const cambium::Problem& p) {
        print_problem(p);
        return 3;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "cambium: %s\n", e.what());
        return 1;
    }
}

int cmd_devices() {
    const auto devices = cambium::compute::list_devices();
    if (devices.empty()) {
        std::fprintf(stderr, "cambium: no OpenCL device found (is pocl-opencl-icd installed? POCL_DEVICES, if set, "
                             "is a space-separated list such as \"pthread basic\")\n");
        return 1;
    }
    for (const auto& d : devices)
        std::printf("[%d.%d] %s / %s (%s, %s)%s\n", d.platform_index, d.device_index, d.platform.c_str(),
                    d.device.c_str(), d.version.c_str(), d.driver.c_str(), d.is_cpu ? " cpu" : "");
    return 0;
}

}  // namespace

int main(int argc, char** argv) {
    cambium::enable_huge_pages(argv);
    if (argc < 2) return usage();
    const std::string cmd = argv[1];
    if (cmd == "mesh") return cmd_mesh(argc - 2, argv + 2);
    if (cmd == "devices") return cmd_devices();
    if (cmd == "--help" || cmd == "-h" || cmd == "help") {
        usage();
        return 0;
    }
    return usage();
}

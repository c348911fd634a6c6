// cambium: command-line client.
//   cambium mesh SPEC.json -o tree.glb|tree.drc [--voxel V] [--quiet] [--server URL]
//       meshes a spec with the engine in-process; the format follows the extension.
//       With --server URL (e.g. http://127.0.0.1:8080) it submits the spec to cambiumd
//       instead (POST /v1/meshes), downloads the asset and prints the metadata.
//   cambium batch FOREST.json --server URL -o OUTDIR [--quiet] [--operation ID] [--timeout SECONDS]
//       submits a forest scene (POST /v1/batches), polls its operation with a progress bar
//       (through dropped connections and server restarts, until --timeout, default 3600 s),
//       then downloads OUTDIR/scene.glb, OUTDIR/manifest.json and OUTDIR/trees/<key>.glb.
//       --operation ID follows an operation already submitted instead (no FOREST.json).
//       The operation's id goes to OUTDIR/operation.txt and its cancel token (the only
//       thing that may cancel it, besides an operator) to OUTDIR/cancel_token (mode 0600).
//   cambium cancel --server URL -o OUTDIR      (or --operation ID --token TOKEN)
//       cancels the batch that `cambium batch ... -o OUTDIR` submitted (DELETE
//       /v1/operations/ID with Authorization: Bearer <its cancel token>).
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
#include <functional>
#include <string>
#include <thread>

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <httplib.h>

#include "core/process_tuning.hpp"
#include "engine/engine.hpp"

namespace {

int usage() {
    std::fprintf(stderr,
                 "usage: cambium mesh SPEC.json -o OUT.glb|OUT.drc|OUT.vdb|OUT.png [--voxel V] [--quiet] [--server URL]\n"
                 "       (.vdb: the OpenVDB level set, POST /v1/volumes; .png: the preview, POST /v1/previews)\n"
                 "       cambium batch FOREST.json --server URL -o OUTDIR [--quiet] [--operation ID] [--timeout S]\n"
                 "       cambium cancel --server URL (-o OUTDIR | --operation ID --token TOKEN)\n"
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
        const cambium::RunResult r = engine->run_text(text, opt);
        std::ofstream o(out, std::ios::binary);
        o.write(reinterpret_cast<const char*>(r.bytes.data()), std::streamsize(r.bytes.size()));
        if (!o) {
            std::fprintf(stderr, "cambium: cannot write %s\n", out.c_str());
            return 1;
        }
        struct rusage ru {};
        getrusage(RUSAGE_SELF, &ru);
        const auto& t = r.times;
        if (r.format == cambium::Format::png) {
            std::printf("%s: %zu internodes, %zu primitives, %dx%d preview, %.1f%% of it the tree, %zu bytes png\n",
                        out.c_str(), r.internodes, r.primitives, r.preview().width, r.preview().height,
                        100 * r.preview().hit_fraction, r.bytes.size());
            if (const auto& f = r.preview().foliage)
                std::printf("foliage: %zu leaves on %zu meshes, %zu triangles drawn, %.1f ms (in encode)\n", f->leaves,
                            f->leaf_meshes, f->triangles, f->ms);
        } else if (r.format == cambium::Format::vdb)
            std::printf("%s: %zu internodes, %zu primitives, %zu active bricks, %zu active voxels, %zu grids, %zu bytes vdb\n",
                        out.c_str(), r.internodes, r.primitives, r.eval.evaluated_bricks, r.volume().active_voxels,
                        r.volume().grids, r.bytes.size());
        else
            std::printf("%s: %zu internodes, %zu primitives, %zu active bricks (%zu candidates, %zu inside), "
                        "%zu vertices, %zu triangles, %zu bytes %s\n",
                        out.c_str(), r.internodes, r.primitives, r.eval.evaluated_bricks, r.eval.candidate_bricks,
                        r.eval.inside_bricks, r.mesh().geometry.vertex_count(), r.mesh().geometry.triangle_count(),
                        r.bytes.size(), cambium::format_name(r.format));
        std::printf("time ms: parse %.1f  skeleton %.1f  build %.1f  evaluate %.1f (index %.1f, classify %.1f, "
                    "kernel %.1f)  mesh %.1f (grid %.1f, contour %.1f, project %.1f, simplify %.1f, "
                    "measure %.1f, normals %.1f, levels %.1f)  encode %.1f  total %.1f\n",
                    t.parse_ms, t.skeleton_ms, t.build_ms, t.evaluate_ms(), t.index_ms, t.classify_ms, t.kernel_ms,
                    t.mesh_ms(), t.grid_ms, t.contour_ms, t.project_ms, t.simplify_ms, t.measure_ms,
                    t.normals_ms, t.lod_ms, t.encode_ms, t.total_ms());
        if (r.format == cambium::Format::glb || r.format == cambium::Format::drc) {
            std::printf("surface: deviation %.6g (max_error %.6g, max_triangles %zu), contoured at voxel %.6g\n",
                        r.mesh().deviation, r.mesh().max_error, r.mesh().max_triangles, r.mesh().mesh_voxel);
            const cambium::MeshOutput::Twigs& tw = r.mesh().twigs;
            for (size_t i = 0; i < r.mesh().lods.size(); ++i) {
                const cambium::LodResult& l = r.mesh().lods[i];
                std::printf("lod %zu: %zu triangles, deviation %.6g, from base %.6g, %.1f ms%s\n", i + 1, l.triangles,
                            l.deviation, l.from_base, l.ms,
                            l.level.error > 0 ? (l.simplified_from ? " (simplified from the level before)" : " (simplified from the base)") : "");
            }
            if (tw.tubes) std::printf("twigs: %zu tubes of %zu internodes, %zu triangles\n", tw.tubes, tw.internodes, tw.triangles);
            if (const auto& fo = r.mesh().foliage)
                std::printf("foliage: %zu leaves, %zu leaf meshes, %zu triangles drawn, %.1f ms\n", fo->leaves,
                            fo->leaf_meshes, fo->triangles, fo->ms);
            if (const auto& uv = r.mesh().uv)
                std::printf("uv: flow, %.1f%% of vertices within max_link of a trail, period %.4g, tips %zu of %zu\n",
                            100 * uv->coverage, uv->period, r.mesh().tips_reached, r.mesh().tips_total);
            if (const auto& mt = r.mesh().material)
                std::printf("material: bark %dx%d, %zu bytes of images, %zu of mesh, scale %.4g x %.4g, maps %s in "
                            "%.1f ms (in encode)\n",
                            mt->resolution, mt->resolution, mt->image_bytes, r.bytes.size() - mt->image_bytes,
                            mt->scale[0], mt->scale[1], mt->source.empty() ? "made" : mt->source.c_str(), mt->ms);
        }
        std::printf("kernel: %.3g primitive evaluations, %.3g evals/s on %s (program build %.0f ms); peak RSS %ld MiB\n",
                    r.eval.prim_evals, t.kernel_ms > 0 ? r.eval.prim_evals / (t.kernel_ms * 1e-3) : 0.0,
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

// ---- cambium batch ------------------------------------------------------------------

using Clock = std::chrono::steady_clock;

// GET with retries through connection failures and 5xx until `deadline` (a restart of the
// server looks like both). 4xx answers are returned at once.
httplib::Result get_retrying(httplib::Client& cli, const std::string& path, Clock::time_point deadline,
                             const std::function<void(const std::string&)>& on_retry) {
    double wait = 0.25;
    for (;;) {
        auto r = cli.Get(path);
        if (r && r->status < 500) return r;
        if (Clock::now() + std::chrono::duration<double>(wait) > deadline) return r;
        on_retry(r ? "HTTP " + std::to_string(r->status) : httplib::to_string(r.error()));
        std::this_thread::sleep_for(std::chrono::duration<double>(wait));
        wait = std::min(wait * 2, 5.0);
    }
}

bool write_file(const std::string& path, const std::string& bytes) {
    std::ofstream o(path, std::ios::binary);
    o.write(bytes.data(), std::streamsize(bytes.size()));
    return bool(o);
}

int cmd_batch(int argc, char** argv) {
    std::string in, out, server, op_id;
    bool quiet = false;
    double timeout_s = 3600;
    for (int i = 0; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "-o" && i + 1 < argc) out = argv[++i];
        else if (a == "--server" && i + 1 < argc) server = argv[++i];
        else if (a == "--operation" && i + 1 < argc) op_id = argv[++i];
        else if (a == "--timeout" && i + 1 < argc) timeout_s = std::atof(argv[++i]);
        else if (a == "--quiet" || a == "-q") quiet = true;
        else if (!a.empty() && a[0] == '-') return usage();
        else if (in.empty()) in = a;
        else return usage();
    }
    if (out.empty() || server.empty() || (in.empty() == op_id.empty()) || !(timeout_s > 0)) return usage();
    std::string origin, prefix;
    if (!split_url(server, origin, prefix)) {
        std::fprintf(stderr, "cambium: --server wants http://HOST:PORT or https://HOST:PORT, got %s\n", server.c_str());
        return 2;
    }
    ::mkdir(out.c_str(), 0755);
    ::mkdir((out + "/trees").c_str(), 0755);
    struct stat st {};
    if (::stat((out + "/trees").c_str(), &st) != 0 || !S_ISDIR(st.st_mode)) {
        std::fprintf(stderr, "cambium: cannot create %s/trees\n", out.c_str());
        return 1;
    }
    const bool tty = !quiet && isatty(2);
    const Clock::time_point t0 = Clock::now();
    const Clock::time_point deadline = t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(timeout_s));
    httplib::Client cli(origin);
    cli.set_connection_timeout(5);
    cli.set_read_timeout(60);
    cli.set_write_timeout(60);
    auto retrying = [&](const std::string& why) {
        if (!quiet) std::fprintf(stderr, "%scambium: server unreachable (%s); polling again\n", tty ? "\n" : "", why.c_str());
    };

    if (op_id.empty()) {
        std::ifstream f(in, std::ios::binary);
        if (!f) {
            std::fprintf(stderr, "cambium: cannot read %s\n", in.c_str());
            return 1;
        }
        std::stringstream ss;
        ss << f.rdbuf();
        const std::string text = ss.str();
        // Only a refused connection is retried: once the body went out the server may have
        // accepted it, and a second POST would start a second operation.
        httplib::Result r = cli.Post(prefix + "/v1/batches", text, "application/json");
        for (double wait = 0.5; !r && r.error() == httplib::Error::Connection && Clock::now() < deadline; wait = std::min(wait * 2, 5.0)) {
            retrying(httplib::to_string(r.error()));
            std::this_thread::sleep_for(std::chrono::duration<double>(wait));
            r = cli.Post(prefix + "/v1/batches", text, "application/json");
        }
        if (!r || r->status != 202) return report_http_failure("POST " + server + "/v1/batches", r);
        auto j = nlohmann::json::parse(r->body, nullptr, false);
        if (j.is_discarded() || !j.contains("name")) {
            std::fprintf(stderr, "cambium: the server's answer is not an operation: %s\n", r->body.substr(0, 300).c_str());
            return 1;
        }
        op_id = j["name"].get<std::string>().substr(std::strlen("operations/"));
        if (!quiet)
            std::fprintf(stderr, "cambium: operation %s (follow it again with --operation %s; cancel it with cambium cancel -o %s)\n",
                         op_id.c_str(), op_id.c_str(), out.c_str());
        const std::string token = j.value("cancel_token", "");
        if (!token.empty()) {
            const std::string path = out + "/cancel_token";
            ::unlink(path.c_str());
            const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
            const std::string line = token + "\n";
            if (fd < 0 || ::write(fd, line.data(), line.size()) != ssize_t(line.size()))
                std::fprintf(stderr, "cambium: cannot write %s (the operation can only be cancelled with its token: %s)\n",
                             path.c_str(), token.c_str());
            if (fd >= 0) ::close(fd);
        }
    }
    write_file(out + "/operation.txt", op_id + "\n");

    // Poll until done.
    nlohmann::json op;
    uint64_t last_done = UINT64_MAX;
    double poll = 0.2;
    for (;;) {
        auto r = get_retrying(cli, prefix + "/v1/operations/" + op_id, deadline, retrying);
        if (!r || r->status != 200) return report_http_failure("GET " + server + "/v1/operations/" + op_id, r);
        op = nlohmann::json::parse(r->body, nullptr, false);
        if (op.is_discarded() || !op.is_object()) {
            std::fprintf(stderr, "cambium: the server's answer is not an operation\n");
            return 1;
        }
        const auto& md = op["metadata"];
        const uint64_t done = md["progress"].value("done", uint64_t(0)), total = md["progress"].value("total", uint64_t(0));
        const bool finished = op.value("done", false);
        const double secs = std::chrono::duration<double>(Clock::now() - t0).count();
        std::string eta = md.contains("eta_s") && md["eta_s"].is_number()
                              ? std::to_string(int(std::lround(md["eta_s"].get<double>()))) + "s"
                              : std::string("?");
        if (tty) {
            const int width = 30, fill = total ? int(width * double(done) / double(total)) : 0;
            std::fprintf(stderr, "\r[%s%s] %llu/%llu instances  %llu/%llu trees (%llu cached)  %.0fs  eta %s   ",
                         std::string(size_t(fill), '#').c_str(), std::string(size_t(width - fill), '.').c_str(),
                         (unsigned long long)done, (unsigned long long)total,
                         (unsigned long long)(md.value("computed", uint64_t(0)) + md.value("cache_hits", uint64_t(0))),
                         (unsigned long long)md.value("unique_trees", uint64_t(0)),
                         (unsigned long long)md.value("cache_hits", uint64_t(0)), secs, eta.c_str());
        } else if (!quiet && done != last_done) {
            std::fprintf(stderr, "progress %llu/%llu instances after %.1f s\n", (unsigned long long)done,
                         (unsigned long long)total, secs);
        }
        last_done = done;
        if (finished) break;
        if (Clock::now() > deadline) {
            std::fprintf(stderr, "%scambium: operation %s not done after %.0f s\n", tty ? "\n" : "", op_id.c_str(), timeout_s);
            return 1;
        }
        std::this_thread::sleep_for(std::chrono::duration<double>(poll));
        poll = std::min(poll * 1.5, 2.0);
    }
    if (tty) std::fprintf(stderr, "\n");
    if (op.contains("error")) {
        std::fprintf(stderr, "%s\n", op["error"].dump(2).c_str());
        return op["error"].value("code", 13) == 3 ? 3 : 1;
    }

    // Downloads.
    const auto& resp = op["response"];
    uint64_t bytes = 0;
    auto fetch = [&](const std::string& asset, const std::string& path) {
        auto r = get_retrying(cli, prefix + asset, deadline, retrying);
        if (!r || r->status != 200) return report_http_failure("GET " + server + asset, r);
        if (!write_file(path, r->body)) {
            std::fprintf(stderr, "cambium: cannot write %s\n", path.c_str());
            return 1;
        }
        bytes += r->body.size();
        return 0;
    };
    if (int rc = fetch(resp.value("scene", ""), out + "/scene.glb")) return rc;
    if (int rc = fetch(resp.value("manifest", ""), out + "/manifest.json")) return rc;
    size_t trees = 0;
    for (const auto& t : resp.value("trees", nlohmann::json::array())) {
        const std::string asset = t.get<std::string>();
        const std::string name = asset.substr(asset.rfind('/') + 1);
        if (int rc = fetch(asset, out + "/trees/" + name)) return rc;
        ++trees;
    }
    const auto& md = op["metadata"];
    std::printf("%s: %llu instances of %llu distinct trees (%llu computed, %llu from the cache), %zu files, %llu bytes, "
                "%.1f s\n",
                out.c_str(), (unsigned long long)resp.value("instances", uint64_t(0)),
                (unsigned long long)resp.value("unique_trees", uint64_t(0)),
                (unsigned long long)md.value("computed", uint64_t(0)), (unsigned long long)md.value("cache_hits", uint64_t(0)),
                trees + 2, (unsigned long long)bytes, std::chrono::duration<double>(Clock::now() - t0).count());
    std::printf("operation %s scene %s manifest %s\n", op_id.c_str(), resp.value("scene", "").c_str(),
                resp.value("manifest", "").c_str());
    return 0;
}

std::string read_line(const std::string& path) {
    std::ifstream f(path);
    std::string line;
    std::getline(f, line);
    while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) line.pop_back();
    return line;
}

int cmd_cancel(int argc, char** argv) {
    std::string out, server, op_id, token;
    for (int i = 0; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "-o" && i + 1 < argc) out = argv[++i];
        else if (a == "--server" && i + 1 < argc) server = argv[++i];
        else if (a == "--operation" && i + 1 < argc) op_id = argv[++i];
        else if (a == "--token" && i + 1 < argc) token = argv[++i];
        else return usage();
    }
    if (!out.empty()) {
        if (op_id.empty()) op_id = read_line(out + "/operation.txt");
        if (token.empty()) token = read_line(out + "/cancel_token");
    }
    if (server.empty() || op_id.empty() || token.empty()) return usage();
    std::string origin, prefix;
    if (!split_url(server, origin, prefix)) {
        std::fprintf(stderr, "cambium: --server wants http://HOST:PORT or https://HOST:PORT, got %s\n", server.c_str());
        return 2;
    }
    httplib::Client cli(origin);
    cli.set_connection_timeout(5);
    cli.set_read_timeout(60);
    auto r = cli.Delete(prefix + "/v1/operations/" + op_id, httplib::Headers{{"Authorization", "Bearer " + token}});
    if (!r || r->status != 200) return report_http_failure("DELETE " + server + "/v1/operations/" + op_id, r);
    auto op = nlohmann::json::parse(r->body, nullptr, false);
    const std::string state = op.is_object() ? op["metadata"].value("state", "") : "";
    std::printf("operation %s %s\n", op_id.c_str(), state.c_str());
    return 0;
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
    if (cmd == "batch") return cmd_batch(argc - 2, argv + 2);
    if (cmd == "cancel") return cmd_cancel(argc - 2, argv + 2);
    if (cmd == "devices") return cmd_devices();
    if (cmd == "--help" || cmd == "-h" || cmd == "help") {
        usage();
        return 0;
    }
    return usage();
}

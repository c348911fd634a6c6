// Octahedral impostors (impostor.hpp): the mapping, and the atlases traced view by view.
#include "preview/impostor.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <thread>

#include "preview/composite.hpp"

namespace cambium::preview {

namespace {

double dot3(const Dir& a, const Dir& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Dir unit3(const Dir& a) {
    const double n = std::sqrt(dot3(a, a));
    return n > 0 ? Dir{a[0] / n, a[1] / n, a[2] / n} : a;
}

uint8_t unorm(double v) { return uint8_t(std::clamp(std::lround(v * 255.0), 0L, 255L)); }

}  // namespace

std::array<double, 2> hemi_oct_encode(const Dir& d) {
    const double z = std::max(d[2], 0.0);
    const double s = std::fabs(d[0]) + std::fabs(d[1]) + z;
    if (!(s > 0)) return {0.5, 0.5};
    const double x = d[0] / s, y = d[1] / s;
    return {(x + y + 1) / 2, (x - y + 1) / 2};
}

Dir hemi_oct_decode(const std::array<double, 2>& p) {
    const double ax = 2 * p[0] - 1, ay = 2 * p[1] - 1;
    const double x = (ax + ay) / 2, y = (ax - ay) / 2;
    return unit3({x, y, 1 - std::fabs(x) - std::fabs(y)});
}

Dir impostor_view_direction(int i, int j, int views) {
    const double g = double(views - 1);
    return hemi_oct_decode({double(i) / g, double(j) / g});
}

std::array<int, 2> impostor_nearest_view(const Dir& d, int views) {
    const std::array<double, 2> p = hemi_oct_encode(d);
    const double g = double(views - 1);
    return {int(std::clamp(std::lround(p[0] * g), 0L, long(g))), int(std::clamp(std::lround(p[1] * g), 0L, long(g)))};
}

ImpostorBlend impostor_blend(const Dir& d, int views) {
    const std::array<double, 2> p = hemi_oct_encode(d);
    const double g = double(views - 1);
    const double gx = std::clamp(p[0] * g, 0.0, g), gy = std::clamp(p[1] * g, 0.0, g);
    const int i = std::min(int(std::floor(gx)), views - 2), j = std::min(int(std::floor(gy)), views - 2);
    const double fx = gx - i, fy = gy - j;
    ImpostorBlend b;
    if (fx >= fy) {
        b.view = {{{i, j}, {i + 1, j}, {i + 1, j + 1}}};
        b.weight = {1 - fx, fx - fy, fy};
    } else {
        b.view = {{{i, j}, {i + 1, j + 1}, {i, j + 1}}};
        b.weight = {1 - fy, fx, fy - fx};
    }
    return b;
}

void impostor_view_frame(const Dir& d, Dir& right, Dir& up) {
    const Dir r{-d[1], d[0], 0};
    right = dot3(r, r) > 1e-24 ? unit3(r) : Dir{1, 0, 0};
    const Dir f{-d[0], -d[1], -d[2]};
    up = unit3({right[1] * f[2] - right[2] * f[1], right[2] * f[0] - right[0] * f[2], right[0] * f[1] - right[1] * f[0]});
}

TraceView impostor_trace_view(int i, int j, int views, int resolution, const Dir& centre, double radius) {
    const Dir d = impostor_view_direction(i, j, views);
    TraceView v;
    v.width = v.height = resolution;
    const bool zenith = d[0] * d[0] + d[1] * d[1] <= 1e-24;
    v.azimuth_deg = zenith ? 0.0 : std::atan2(d[0], -d[1]) * 180.0 / M_PI;
    v.elevation_deg = std::asin(std::clamp(d[2], -1.0, 1.0)) * 180.0 / M_PI;
    v.margin = 0;
    v.use_frame = true;
    for (size_t k = 0; k < 3; ++k) v.frame_lo[k] = v.frame_hi[k] = float(centre[k]);
    v.frame_radius = radius;
    v.ambient = 1;  // unlit: the base colour itself
    v.specular = 0;
    v.shadows = false;
    v.background = {0, 0, 0};
    return v;
}

bool impostor_sphere(const model::FieldProgram& prog, const TriMesh& leaves, Dir& centre, double& radius) {
    // The corners of the grid cells that can hold the wood's surface (a 64-cell trace grid:
    // conservative, rounding included) and the leaves' vertices: their box's centre, and the
    // largest distance from it (tighter than the box's half diagonal: a crown is round).
    std::vector<std::array<double, 3>> pts;
    std::array<double, 3> lo, hi;
    if (trace_box(prog, lo, hi)) {
        const TraceIndex ix = build_trace_index(prog, 64, 0.0);
        const size_t nx = size_t(ix.dims[0]), ny = size_t(ix.dims[1]);
        for (size_t c = 0; c < ix.cells.size(); ++c) {
            const uint32_t v = ix.cells[c];
            if (v == 0 || (v & 0x80000000u)) continue;  // CM_R_EMPTY: no row
            const size_t g[3] = {c % nx, (c / nx) % ny, c / (nx * ny)};
            for (int k = 0; k < 8; ++k)
                pts.push_back({ix.origin[0] + double(g[0] + (k & 1)) * ix.cell, ix.origin[1] + double(g[1] + ((k >> 1) & 1)) * ix.cell,
                               ix.origin[2] + double(g[2] + ((k >> 2) & 1)) * ix.cell});
        }
    }
    for (size_t v = 0; v < leaves.vertex_count(); ++v)
        pts.push_back({leaves.positions[3 * v], leaves.positions[3 * v + 1], leaves.positions[3 * v + 2]});
    if (pts.empty()) return false;
    lo = hi = pts[0];
    for (const auto& p : pts)
        for (size_t k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], p[k]);
            hi[k] = std::max(hi[k], p[k]);
        }
    for (size_t k = 0; k < 3; ++k) centre[k] = 0.5 * (lo[k] + hi[k]);
    double r2 = 0;
    for (const auto& p : pts) r2 = std::max(r2, dot3({p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]}, {p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]}));
    radius = std::max(std::sqrt(r2) * (1 + 1e-6), 1e-6);
    return true;
}

ImpostorAtlas render_impostor(const compute::Runtime& rt, const model::FieldProgram& prog, const TriMesh& leaves,
                              const Dir& centre, double radius, const ImpostorParams& p, const CancelCheck& cancelled) {
    if (p.views < 2 || p.views > 64) throw std::invalid_argument("impostor: views must be in [2, 64]");
    if (p.resolution < 8 || p.resolution > 1024) throw std::invalid_argument("impostor: resolution must be in [8, 1024]");
    if (!(std::isfinite(radius) && radius > 0)) throw std::invalid_argument("impostor: radius must be finite and > 0");
    ImpostorAtlas a;
    a.views = p.views;
    a.resolution = p.resolution;
    a.size = p.views * p.resolution;
    a.centre = centre;
    a.radius = radius;
    const size_t S = size_t(a.size), R = size_t(p.resolution);
    a.color.assign(S * S * 4, 0);
    a.normal_depth.assign(S * S * 4, 0);
    std::vector<uint8_t> covered(S * S, 0);
    size_t n_covered = 0;
    // one grid for every view: they share the pixel size (the ball fills each)
    TraceView v0 = impostor_trace_view(0, 0, p.views, p.resolution, centre, radius);
    v0.grid_cells = p.grid_cells;
    const auto ti = std::chrono::steady_clock::now();
    const TraceIndex index = build_trace_index(prog, p.grid_cells, 1.0 / trace_frame(prog, v0).scale);
    a.trace.index_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - ti).count();
    // the views traced one after the other on the device, then the leaves composited and
    // the tiles written on the host's threads (disjoint tiles; each view's bytes do not
    // depend on the thread)
    struct ViewOut {
        TraceView v;
        Image im;
        std::vector<float> depth, normals;
        double composite_ms = 0, assemble_ms = 0;
        size_t covered = 0, splats = 0, triangles = 0;
    };
    const size_t nview = size_t(p.views) * size_t(p.views);
    std::vector<ViewOut> out(nview);
    for (size_t k = 0; k < nview; ++k) {
        throw_if_cancelled(cancelled);
        ViewOut& w = out[k];
        w.v = impostor_trace_view(int(k % size_t(p.views)), int(k / size_t(p.views)), p.views, p.resolution, centre, radius);
        w.v.base = p.base;
        w.v.grid_cells = p.grid_cells;
        TraceStats ts;
        // only the rays that can meet a cell with a row (the same picture: trace.hpp)
        const std::vector<uint32_t> rays = rays_over_cells(index, trace_frame(prog, w.v), p.resolution, p.resolution);
        a.rays_traced += rays.size();
        w.im = trace(rt, prog, w.v, &ts, &w.depth, &w.normals, &index, &rays);
        a.trace.rays += ts.rays;
        a.trace.hits += ts.hits;
        a.trace.steps += ts.steps;
        a.trace.capped += ts.capped;
        a.trace.kernel_ms += ts.kernel_ms;
    }
    // the leaves' clusters, once for every view (only when some may be splatted)
    SplatIndex splats;
    if (p.splat_px > 0 && leaves.triangle_count() > 0) {
        const auto ts = std::chrono::steady_clock::now();
        splats = index_splats(leaves);
        a.splat_index_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - ts).count();
    }
    auto finish_view = [&](size_t k) {
        ViewOut& w = out[k];
        const size_t i = k % size_t(p.views), j = k / size_t(p.views);
        std::vector<float> shown = w.depth;  // the trace's, then the leaves' where they are in front
        if (leaves.triangle_count() > 0) {
            CompositeStats cs;
            const CompositeLayers layers{&w.normals, &shown};
            CompositeOptions co;
            co.supersample = 1;
            co.stats = &cs;
            co.layers = &layers;
            if (p.splat_px > 0) {
                co.splats = &splats;
                co.splat_px = p.splat_px;
            }
            composite(w.im, w.depth, leaves, trace_frame(prog, w.v), w.v, co);
            w.composite_ms = cs.ms;
            w.splats = cs.splats;
            w.triangles = cs.triangles;
        }
        const auto t0 = std::chrono::steady_clock::now();
        for (size_t y = 0; y < R; ++y)
            for (size_t x = 0; x < R; ++x) {
                const size_t q = y * R + x;
                const size_t o = (j * R + y) * S + i * R + x;
                uint8_t* c = &a.color[4 * o];
                uint8_t* nd = &a.normal_depth[4 * o];
                if (!std::isfinite(shown[q])) {
                    nd[3] = 255;
                    continue;
                }
                covered[o] = 1;
                ++w.covered;
                for (size_t k3 = 0; k3 < 3; ++k3) c[k3] = w.im.rgb[3 * q + k3];
                c[3] = 255;
                const double nx = w.normals[3 * q], ny = w.normals[3 * q + 1], nz = w.normals[3 * q + 2];
                const Dir n = p.y_up ? Dir{nx, nz, -ny} : Dir{nx, ny, nz};
                for (size_t k3 = 0; k3 < 3; ++k3) nd[k3] = unorm((n[k3] + 1) / 2);
                nd[3] = unorm((double(shown[q]) + radius) / (2 * radius));
            }
        w.assemble_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        w.im = Image();
        std::vector<float>().swap(w.depth);
        std::vector<float>().swap(w.normals);
    };
    {
        std::atomic<size_t> next{0};
        std::atomic<bool> stop{false};
        auto worker = [&] {
            for (size_t k; !stop.load() && (k = next.fetch_add(1)) < nview;) {
                if (cancelled && cancelled()) {
                    stop = true;
                    break;
                }
                finish_view(k);
            }
        };
        const size_t nthreads = std::clamp<size_t>(std::thread::hardware_concurrency(), 1, 16);
        std::vector<std::thread> pool;
        for (size_t t = 1; t < std::min(nthreads, nview); ++t) pool.emplace_back(worker);
        worker();
        for (std::thread& t : pool) t.join();
        if (stop.load()) throw Cancelled();
    }
    for (const ViewOut& w : out) {
        a.composite_ms += w.composite_ms;
        a.assemble_ms += w.assemble_ms;
        a.leaf_splats += w.splats;
        a.leaf_triangles += w.triangles;
        n_covered += w.covered;
    }
    // the RGB (and depth) of uncovered pixels from their covered neighbours in the same tile
    const auto t1 = std::chrono::steady_clock::now();
    // (tile by tile, so that a neighbour is in the same tile by its bounds; rows of a tile
    // with nothing filled within one row are skipped: the same bytes as every pixel tested)
    std::vector<uint8_t> filled = covered;
    for (int pass = 0; pass < p.dilate; ++pass) {
        std::vector<uint8_t> next = filled;
        for (size_t ty = 0; ty < size_t(p.views); ++ty)
            for (size_t tx = 0; tx < size_t(p.views); ++tx) {
                const size_t x0 = tx * R, y0 = ty * R;
                std::vector<uint8_t> row_any(R, 0);  // a filled pixel in the tile's row
                for (size_t y = 0; y < R; ++y) {
                    const uint8_t* f = &filled[(y0 + y) * S + x0];
                    for (size_t x = 0; x < R && !row_any[y]; ++x) row_any[y] = f[x];
                }
                for (size_t y = 0; y < R; ++y) {
                    if (!row_any[y] && !(y > 0 && row_any[y - 1]) && !(y + 1 < R && row_any[y + 1])) continue;
                    const size_t ylo = y > 0 ? y - 1 : 0, yhi = y + 1 < R ? y + 1 : R - 1;
                    for (size_t x = 0; x < R; ++x) {
                        const size_t o = (y0 + y) * S + x0 + x;
                        if (filled[o]) continue;
                        const size_t xlo = x > 0 ? x - 1 : 0, xhi = x + 1 < R ? x + 1 : R - 1;
                        unsigned sc[3] = {0, 0, 0}, sn[4] = {0, 0, 0, 0}, n = 0;
                        for (size_t Y = ylo; Y <= yhi; ++Y)
                            for (size_t X = xlo; X <= xhi; ++X) {
                                const size_t q = (y0 + Y) * S + x0 + X;
                                if (!filled[q]) continue;
                                ++n;
                                for (size_t k = 0; k < 3; ++k) sc[k] += a.color[4 * q + k];
                                for (size_t k = 0; k < 4; ++k) sn[k] += a.normal_depth[4 * q + k];
                            }
                        if (!n) continue;
                        for (size_t k = 0; k < 3; ++k) a.color[4 * o + k] = uint8_t((sc[k] + n / 2) / n);
                        for (size_t k = 0; k < 4; ++k) a.normal_depth[4 * o + k] = uint8_t((sn[k] + n / 2) / n);
                        next[o] = 1;
                    }
                }
            }
        filled.swap(next);
    }
    a.assemble_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t1).count();
    a.coverage = double(n_covered) / double(S * S);
    return a;
}

ImpostorAtlas halve_atlas(const ImpostorAtlas& a) {
    if (a.resolution < 2 || a.resolution % 2 != 0 || a.size != a.views * a.resolution ||
        a.color.size() != size_t(a.size) * a.size * 4 || a.normal_depth.size() != a.color.size())
        throw std::invalid_argument("halve_atlas: an atlas of even views' resolution >= 2");
    ImpostorAtlas h;
    h.views = a.views;
    h.resolution = a.resolution / 2;
    h.size = a.size / 2;
    h.centre = a.centre;
    h.radius = a.radius;
    h.color.assign(size_t(h.size) * h.size * 4, 0);
    h.normal_depth.assign(h.color.size(), 0);
    size_t covered = 0;
    // Tiles are resolution x resolution: a 2 x 2 block never straddles two of them.
    for (int y = 0; y < h.size; ++y)
        for (int x = 0; x < h.size; ++x) {
            size_t src[4];
            int k = 0;
            for (int dy = 0; dy < 2; ++dy)
                for (int dx = 0; dx < 2; ++dx) src[k++] = (size_t(2 * y + dy) * a.size + size_t(2 * x + dx)) * 4;
            int n_cov = 0, alpha = 0;
            for (size_t o : src) {
                alpha += a.color[o + 3];
                n_cov += a.color[o + 3] >= 128;
            }
            double rgb[3] = {0, 0, 0}, nrm[3] = {0, 0, 0}, depth = 0;
            int n = 0;
            for (size_t o : src) {
                if (n_cov > 0 && a.color[o + 3] < 128) continue;
                for (int c = 0; c < 3; ++c) {
                    rgb[c] += a.color[o + c];
                    nrm[c] += a.normal_depth[o + c] / 127.5 - 1.0;
                }
                depth += a.normal_depth[o + 3];
                ++n;
            }
            const size_t d = (size_t(y) * h.size + size_t(x)) * 4;
            const double len = std::sqrt(nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]);
            for (int c = 0; c < 3; ++c) {
                h.color[d + c] = uint8_t(std::lround(rgb[c] / n));
                const double v = len > 1e-12 ? nrm[c] / len : 0.0;
                h.normal_depth[d + c] = uint8_t(std::clamp(std::lround(255.0 * (v + 1.0) / 2.0), 0L, 255L));
            }
            h.color[d + 3] = uint8_t((alpha + 2) / 4);
            h.normal_depth[d + 3] = uint8_t(std::lround(depth / n));
            covered += h.color[d + 3] >= 128;
        }
    h.coverage = double(covered) / (double(h.size) * h.size);
    return h;
}

}  // namespace cambium::preview

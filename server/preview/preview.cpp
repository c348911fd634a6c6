#include "preview/preview.hpp"

#include <zlib.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <thread>

namespace cambium::preview {

Image::Image(int w, int h, Rgb fill) : width(w), height(h), rgb(size_t(std::max(w, 0)) * size_t(std::max(h, 0)) * 3) {
    for (size_t i = 0; i < rgb.size(); i += 3) {
        rgb[i] = fill.r;
        rgb[i + 1] = fill.g;
        rgb[i + 2] = fill.b;
    }
}

Rgb Image::at(int x, int y) const {
    const size_t i = (size_t(y) * size_t(width) + size_t(x)) * 3;
    return {rgb[i], rgb[i + 1], rgb[i + 2]};
}

void Image::set(int x, int y, Rgb c) {
    const size_t i = (size_t(y) * size_t(width) + size_t(x)) * 3;
    rgb[i] = c.r;
    rgb[i + 1] = c.g;
    rgb[i + 2] = c.b;
}

namespace {

struct V3 {
    double x = 0, y = 0, z = 0;
};
V3 operator-(V3 a, V3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
V3 operator+(V3 a, V3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
V3 operator*(V3 a, double s) { return {a.x * s, a.y * s, a.z * s}; }
double dot(V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
V3 cross(V3 a, V3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
V3 normalized(V3 a) {
    const double n = std::sqrt(dot(a, a));
    return n > 0 ? a * (1.0 / n) : a;
}

// Runs f(thread_index) on `threads` threads (the caller's thread is index 0).
template <class F>
void run_threads(int threads, F&& f) {
    if (threads <= 1) {
        f(0);
        return;
    }
    std::vector<std::thread> pool;
    pool.reserve(size_t(threads - 1));
    for (int i = 1; i < threads; ++i) pool.emplace_back([&f, i] { f(i); });
    f(0);
    for (auto& t : pool) t.join();
}

// Contiguous share [begin, end) of n items for part i of parts.
std::pair<size_t, size_t> share(size_t n, int i, int parts) {
    return {n * size_t(i) / size_t(parts), n * size_t(i + 1) / size_t(parts)};
}

constexpr int kSub = 8;                  // fixed-point sub-sample bits
constexpr int64_t kOne = int64_t(1) << kSub;
constexpr int64_t kHalf = kOne / 2;
constexpr double kGuard = double(1 << 21);  // |screen coordinate| limit in samples
constexpr int32_t kInvalid = std::numeric_limits<int32_t>::min();
constexpr uint32_t kNone = std::numeric_limits<uint32_t>::max();
constexpr int kBand = 32;                // sample rows per raster band

int64_t floor_div(int64_t a, int64_t b) { return a >= 0 ? a / b : -((-a + b - 1) / b); }
int64_t ceil_div(int64_t a, int64_t b) { return -floor_div(-a, b); }

struct Camera {
    V3 right, up, toward;  // toward: from the target to the eye
    V3 centre, eye;
    bool ortho = true;
    // plane coordinates (u, w) and closeness c (larger = nearer, affine in screen space)
    bool project(V3 p, double& u, double& w, double& c) const {
        if (ortho) {
            const V3 d = p - centre;
            u = dot(d, right);
            w = dot(d, up);
            c = dot(d, toward);
            return true;
        }
        const V3 d = p - eye;
        const double zc = -dot(d, toward);
        if (!(zc > 1e-9)) return false;
        u = dot(d, right) / zc;
        w = dot(d, up) / zc;
        c = 1.0 / zc;
        return true;
    }
};

struct Setup {
    int64_t x[3], y[3];
    uint32_t v[3];     // vertex indices in the (possibly swapped) raster order
    int64_t area;      // > 0
    bool back;         // the triangle faces away from the camera
    int64_t xi0, xi1, yi0, yi1;  // inclusive sample ranges, clipped to the buffer
};

struct Raster {
    const TriMesh* mesh;
    const std::vector<int32_t>* X;
    const std::vector<int32_t>* Y;
    int64_t W, H;
    bool cull;

    bool setup(size_t t, Setup& s) const {
        const uint32_t* idx = mesh->indices.data() + 3 * t;
        const size_t nv = mesh->vertex_count();
        for (int k = 0; k < 3; ++k) {
            if (idx[k] >= nv) return false;
            s.v[k] = idx[k];
            s.x[k] = (*X)[idx[k]];
            if (s.x[k] == kInvalid) return false;
            s.y[k] = (*Y)[idx[k]];
        }
        int64_t a = (s.x[1] - s.x[0]) * (s.y[2] - s.y[0]) - (s.y[1] - s.y[0]) * (s.x[2] - s.x[0]);
        if (a == 0) return false;
        // counter-clockwise seen from outside is clockwise on the y-down screen: a < 0
        s.back = a > 0;
        if (s.back && cull) return false;
        if (a < 0) {
            std::swap(s.x[1], s.x[2]);
            std::swap(s.y[1], s.y[2]);
            std::swap(s.v[1], s.v[2]);
            a = -a;
        }
        s.area = a;
        const int64_t minx = std::min({s.x[0], s.x[1], s.x[2]}), maxx = std::max({s.x[0], s.x[1], s.x[2]});
        const int64_t miny = std::min({s.y[0], s.y[1], s.y[2]}), maxy = std::max({s.y[0], s.y[1], s.y[2]});
        // sample i has its centre at i * kOne + kHalf
        s.xi0 = std::max<int64_t>(ceil_div(minx - kHalf, kOne), 0);
        s.xi1 = std::min<int64_t>(floor_div(maxx - kHalf, kOne), W - 1);
        s.yi0 = std::max<int64_t>(ceil_div(miny - kHalf, kOne), 0);
        s.yi1 = std::min<int64_t>(floor_div(maxy - kHalf, kOne), H - 1);
        return s.xi0 <= s.xi1 && s.yi0 <= s.yi1;
    }
};

// The mesh's vertex positions, read as doubles.
struct Positions {
    const float* P;
    V3 operator()(size_t i) const { return V3{P[3 * i], P[3 * i + 1], P[3 * i + 2]}; }
    bool finite(size_t i) const {
        return std::isfinite(P[3 * i]) && std::isfinite(P[3 * i + 1]) && std::isfinite(P[3 * i + 2]);
    }
};

// The camera's basis for the view's azimuth and elevation (z up); its centre and eye
// come from what is framed (aim_camera).
Camera camera_basis(const View& view) {
    const double az = view.azimuth_deg * M_PI / 180.0, el = view.elevation_deg * M_PI / 180.0;
    Camera cam;
    cam.ortho = view.projection == Projection::orthographic;
    cam.toward = {std::cos(el) * std::sin(az), -std::cos(el) * std::cos(az), std::sin(el)};
    const V3 fwd = cam.toward * -1.0;
    V3 r = cross(fwd, {0, 0, 1});
    cam.right = dot(r, r) > 1e-12 ? normalized(r) : V3{std::cos(az), std::sin(az), 0};
    cam.up = normalized(cross(cam.right, fwd));
    return cam;
}

// Bounds of what is framed: the view's frame box (whose eight corners are then what the
// extents are taken of), else every finite vertex. lo.x > hi.x: nothing finite to frame.
struct Framed {
    V3 lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
    std::vector<V3> corners;  // the frame's, with use_frame
};

Framed framed_bounds(const View& view, const Positions& pos, size_t nv, int threads) {
    Framed f;
    V3& lo = f.lo;
    V3& hi = f.hi;
    if (view.use_frame) {
        const auto& a = view.frame_lo;
        const auto& b = view.frame_hi;
        lo = {std::min(a[0], b[0]) * 1.0, std::min(a[1], b[1]) * 1.0, std::min(a[2], b[2]) * 1.0};
        hi = {std::max(a[0], b[0]) * 1.0, std::max(a[1], b[1]) * 1.0, std::max(a[2], b[2]) * 1.0};
        for (int k = 0; k < 8; ++k)
            f.corners.push_back({k & 1 ? hi.x : lo.x, k & 2 ? hi.y : lo.y, k & 4 ? hi.z : lo.z});
        return f;
    }
    std::vector<V3> plo(size_t(threads), lo), phi(size_t(threads), hi);
    run_threads(threads, [&](int ti) {
        auto [b, e] = share(nv, ti, threads);
        V3 l = plo[size_t(ti)], h = phi[size_t(ti)];
        for (size_t i = b; i < e; ++i) {
            if (!pos.finite(i)) continue;
            const V3 p = pos(i);
            l = {std::min(l.x, p.x), std::min(l.y, p.y), std::min(l.z, p.z)};
            h = {std::max(h.x, p.x), std::max(h.y, p.y), std::max(h.z, p.z)};
        }
        plo[size_t(ti)] = l;
        phi[size_t(ti)] = h;
    });
    for (int ti = 0; ti < threads; ++ti) {
        const V3 l = plo[size_t(ti)], h = phi[size_t(ti)];
        lo = {std::min(lo.x, l.x), std::min(lo.y, l.y), std::min(lo.z, l.z)};
        hi = {std::max(hi.x, h.x), std::max(hi.y, h.y), std::max(hi.z, h.z)};
    }
    return f;
}

// The camera looks at the centre of the framed bounds; a perspective eye is far enough
// back for their bounding sphere to fit the field of view.
void aim_camera(Camera& cam, const Framed& f, const View& view) {
    cam.centre = (f.lo + f.hi) * 0.5;
    const double radius = std::max(0.5 * std::sqrt(dot(f.hi - f.lo, f.hi - f.lo)), 1e-9);
    const double half_fov = std::clamp(view.fov_deg, 1.0, 170.0) * M_PI / 360.0;
    cam.eye = cam.centre + cam.toward * (radius / std::sin(half_fov) * 1.05);
}

// Every vertex projected (plane coordinates U, Wp, closeness C, and whether it projects
// at all), with the extents {u min, u max, w min, w max} of the framed points.
struct Projected {
    std::vector<float> U, Wp, C;
    std::vector<uint8_t> ok;
    std::array<double, 4> extent{1e300, -1e300, 1e300, -1e300};
};

Projected project_vertices(const Camera& cam, const View& view, const Positions& pos, size_t nv,
                           const std::vector<V3>& corners, int threads) {
    Projected pr;
    pr.U.resize(nv);
    pr.Wp.resize(nv);
    pr.C.resize(nv);
    pr.ok.resize(nv);
    std::vector<std::array<double, 4>> ext(size_t(threads), {1e300, -1e300, 1e300, -1e300});
    run_threads(threads, [&](int ti) {
        auto [b, e] = share(nv, ti, threads);
        auto& x = ext[size_t(ti)];
        for (size_t i = b; i < e; ++i) {
            double u = 0, w = 0, c = 0;
            pr.ok[i] = pos.finite(i) && cam.project(pos(i), u, w, c);
            pr.U[i] = float(u);
            pr.Wp[i] = float(w);
            pr.C[i] = float(c);
            if (pr.ok[i] && !view.use_frame) {
                x[0] = std::min(x[0], u);
                x[1] = std::max(x[1], u);
                x[2] = std::min(x[2], w);
                x[3] = std::max(x[3], w);
            }
        }
    });
    std::array<double, 4>& E = pr.extent;
    if (view.use_frame) {
        for (const V3& p : corners) {
            double u, w, c;
            if (!cam.project(p, u, w, c)) continue;
            E = {std::min(E[0], u), std::max(E[1], u), std::min(E[2], w), std::max(E[3], w)};
        }
    } else {
        for (const auto& x : ext) E = {std::min(E[0], x[0]), std::max(E[1], x[1]), std::min(E[2], x[2]), std::max(E[3], x[3])};
    }
    return pr;
}

// Samples per plane unit (s) and the plane point at the image's centre (cu, cw) that fit
// the extents within the margins of a W x H sample buffer.
struct Fit {
    double s, cu, cw;
};

Fit fit_extent(const std::array<double, 4>& E, const View& view, int64_t W, int64_t H) {
    const double m = std::clamp(view.margin, 0.0, 0.45);
    const double span_u = E[1] - E[0], span_w = E[3] - E[2];
    const double avail_w = double(W) * (1 - 2 * m), avail_h = double(H) * (1 - 2 * m);
    double s = std::min(span_u > 0 ? avail_w / span_u : 1e300, span_w > 0 ? avail_h / span_w : 1e300);
    if (!(s < 1e300)) s = 1;
    return {s, 0.5 * (E[0] + E[1]), 0.5 * (E[2] + E[3])};
}

// Fixed-point screen coordinates (kSub bits) of every vertex; X is kInvalid where a vertex
// does not project or lands beyond kGuard.
void screen_coordinates(const Projected& pr, const Fit& fit, int64_t W, int64_t H, int threads,
                        std::vector<int32_t>& X, std::vector<int32_t>& Y) {
    const size_t nv = pr.U.size();
    X.resize(nv);
    Y.resize(nv);
    run_threads(threads, [&](int ti) {
        auto [b, e] = share(nv, ti, threads);
        for (size_t i = b; i < e; ++i) {
            const double sx = 0.5 * double(W) + (double(pr.U[i]) - fit.cu) * fit.s;
            const double sy = 0.5 * double(H) - (double(pr.Wp[i]) - fit.cw) * fit.s;
            if (!pr.ok[i] || !(std::fabs(sx) < kGuard) || !(std::fabs(sy) < kGuard) || !std::isfinite(pr.C[i])) {
                X[i] = kInvalid;
                Y[i] = 0;
                continue;
            }
            X[i] = int32_t(std::lround(sx * double(kOne)));
            Y[i] = int32_t(std::lround(sy * double(kOne)));
        }
    });
}

// Triangles binned by raster band, per thread; each thread takes a contiguous range of
// triangles, so that bins read thread by thread keep the mesh's order.
using Bins = std::vector<std::vector<uint32_t>>;

std::vector<Bins> bin_triangles(const Raster& R, size_t nt, int64_t bands, int threads) {
    std::vector<Bins> bins(static_cast<size_t>(threads), Bins(static_cast<size_t>(bands)));
    run_threads(threads, [&](int ti) {
        auto [b, e] = share(nt, ti, threads);
        auto& mine = bins[size_t(ti)];
        Setup st{};
        for (size_t t = b; t < e; ++t) {
            if (!R.setup(t, st)) continue;
            for (int64_t k = st.yi0 / kBand; k <= st.yi1 / kBand; ++k) mine[size_t(k)].push_back(uint32_t(t));
        }
    });
    return bins;
}

// The z-buffer pass, band by band: the triangle each sample sees (the nearest by
// closeness C; kNone where none covers it).
std::vector<uint32_t> rasterize(const Raster& R, const std::vector<Bins>& bins, const std::vector<float>& C,
                                int64_t bands, int threads) {
    const int64_t W = R.W, H = R.H;
    std::vector<float> zbuf(size_t(W * H), -std::numeric_limits<float>::infinity());
    std::vector<uint32_t> ids(size_t(W * H), kNone);
    std::atomic<int64_t> next_band{0};
    run_threads(threads, [&](int) {
        Setup st{};
        for (int64_t band; (band = next_band.fetch_add(1)) < bands;) {
            const int64_t y_lo = band * kBand, y_hi = std::min(H, y_lo + kBand) - 1;
            for (int ti = 0; ti < threads; ++ti) {
                for (uint32_t t : bins[size_t(ti)][size_t(band)]) {
                    if (!R.setup(t, st)) continue;  // cannot happen: binned triangles set up
                    const int64_t y0 = std::max(st.yi0, y_lo), y1 = std::min(st.yi1, y_hi);
                    const float c0 = C[st.v[0]], c1 = C[st.v[1]], c2 = C[st.v[2]];
                    const float inv = 1.0f / float(st.area);
                    // edge functions E_ij(p) = (xj - xi)(py - yi) - (yj - yi)(px - xi), all >= 0 inside
                    const int64_t px0 = st.xi0 * kOne + kHalf;
                    for (int64_t yi = y0; yi <= y1; ++yi) {
                        const int64_t py = yi * kOne + kHalf;
                        int64_t e01 = (st.x[1] - st.x[0]) * (py - st.y[0]) - (st.y[1] - st.y[0]) * (px0 - st.x[0]);
                        int64_t e12 = (st.x[2] - st.x[1]) * (py - st.y[1]) - (st.y[2] - st.y[1]) * (px0 - st.x[1]);
                        int64_t e20 = (st.x[0] - st.x[2]) * (py - st.y[2]) - (st.y[0] - st.y[2]) * (px0 - st.x[2]);
                        const int64_t d01 = (st.y[1] - st.y[0]) * kOne, d12 = (st.y[2] - st.y[1]) * kOne,
                                      d20 = (st.y[0] - st.y[2]) * kOne;
                        float* zrow = zbuf.data() + yi * W;
                        uint32_t* irow = ids.data() + yi * W;
                        for (int64_t xi = st.xi0; xi <= st.xi1; ++xi, e01 -= d01, e12 -= d12, e20 -= d20) {
                            if ((e01 | e12 | e20) < 0) continue;
                            const float c = (float(e12) * c0 + float(e20) * c1 + float(e01) * c2) * inv;
                            if (c > zrow[xi]) {
                                zrow[xi] = c;
                                irow[xi] = t;
                            }
                        }
                    }
                }
            }
        }
    });
    return ids;
}

// Deferred shading: a sample's colour from the triangle it sees, Blinn-Phong in camera
// space over the base colour (the texture's, the vertex colours' or the view's).
class Shader {
public:
    Shader(const TriMesh& mesh, const View& view, const Camera& cam, const Raster& R, const std::vector<float>& C)
        : mesh_(mesh), view_(view), cam_(cam), R_(R), C_(C), pos_{mesh.positions.data()} {
        const size_t nv = mesh.vertex_count();
        L_ = normalized({view.light[0], view.light[1], view.light[2]});
        Hv_ = normalized(L_ + V3{0, 0, 1});
        have_normals_ = mesh.normals.size() == mesh.positions.size();
        N_ = mesh.normals.data();
        base_rgb_[0] = view.base.r / 255.0;
        base_rgb_[1] = view.base.g / 255.0;
        base_rgb_[2] = view.base.b / 255.0;
        textured_ = bool(view.texture) && nv > 0 && mesh.texcoords.size() == 2 * nv;
        coloured_ = !textured_ && view.vertex_colors && nv > 0 && mesh.colors.size() == 3 * nv;
        modulated_ = textured_ && view.texture_times_colors && mesh.colors.size() == 3 * nv;
        T_ = mesh.texcoords.data();
        bg_[0] = view.background.r / 255.0;
        bg_[1] = view.background.g / 255.0;
        bg_[2] = view.background.b / 255.0;
        amb_ = std::clamp(double(view.ambient), 0.0, 1.0);
        spec_ = std::max(0.0, double(view.specular));
        shin_ = std::max(1.0, double(view.shininess));
    }

    // Adds the colour of sample (xi, yi), which sees triangle t (kNone: the background).
    void sample(uint32_t t, int64_t xi, int64_t yi, Setup& st, double acc[3]) const {
        if (t == kNone || !R_.setup(t, st)) {
            for (int k = 0; k < 3; ++k) acc[k] += bg_[k];
            return;
        }
        const int64_t px = xi * kOne + kHalf, py = yi * kOne + kHalf;
        const double e01 = double((st.x[1] - st.x[0]) * (py - st.y[0]) - (st.y[1] - st.y[0]) * (px - st.x[0]));
        const double e12 = double((st.x[2] - st.x[1]) * (py - st.y[1]) - (st.y[2] - st.y[1]) * (px - st.x[1]));
        const double e20 = double((st.x[0] - st.x[2]) * (py - st.y[2]) - (st.y[0] - st.y[2]) * (px - st.x[2]));
        double b[3] = {e12, e20, e01};  // barycentric weights, perspective-corrected below
        if (!cam_.ortho)
            for (int k = 0; k < 3; ++k) b[k] *= double(C_[st.v[k]]);
        const double bs = b[0] + b[1] + b[2];
        const V3 nc = camera_normal(t, st, b, bs);
        double base[3] = {base_rgb_[0], base_rgb_[1], base_rgb_[2]};
        if (textured_) texture_colour(st, b, bs, base);
        else if (coloured_) vertex_colour(st, b, bs, base);
        if (modulated_) {
            double c[3];
            vertex_colour(st, b, bs, c);
            for (int k = 0; k < 3; ++k) base[k] *= c[k];
        }
        const double ndl = std::max(0.0, dot(nc, L_));
        const double hl = spec_ > 0 ? spec_ * std::pow(std::max(0.0, dot(nc, Hv_)), shin_) : 0.0;
        for (int k = 0; k < 3; ++k) acc[k] += std::min(1.0, base[k] * (amb_ + (1 - amb_) * ndl) + hl);
    }

private:
    // The interpolated vertex normal (the face normal without usable normals), in camera
    // space, facing the camera.
    V3 camera_normal(uint32_t t, const Setup& st, const double b[3], double bs) const {
        V3 n;
        if (have_normals_ && bs > 0) {
            for (int k = 0; k < 3; ++k) {
                const float* nk = N_ + 3 * size_t(st.v[k]);
                n = n + V3{nk[0], nk[1], nk[2]} * (b[k] / bs);
            }
        }
        if (dot(n, n) < 1e-12) {  // no (usable) normals: the face normal
            const uint32_t* idx = mesh_.indices.data() + 3 * size_t(t);
            n = cross(pos_(idx[1]) - pos_(idx[0]), pos_(idx[2]) - pos_(idx[0]));
        }
        n = normalized(n);
        V3 nc{dot(n, cam_.right), dot(n, cam_.up), dot(n, cam_.toward)};
        if (st.back) nc = nc * -1.0;
        return nc;
    }
    // The texture at the interpolated texture coordinates (u unwrapped across the seam).
    void texture_colour(const Setup& st, const double b[3], double bs, double base[3]) const {
        double uk[3], vk[3];
        for (int k = 0; k < 3; ++k) {
            uk[k] = T_[2 * size_t(st.v[k])];
            vk[k] = T_[2 * size_t(st.v[k]) + 1];
        }
        if (view_.texture_wrap_u && std::max({uk[0], uk[1], uk[2]}) - std::min({uk[0], uk[1], uk[2]}) > 0.5)
            for (double& u : uk)
                if (u < 0.5) u += 1.0;
        double tu = 0, tv = 0;
        if (bs > 0) {
            for (int k = 0; k < 3; ++k) {
                tu += uk[k] * (b[k] / bs);
                tv += vk[k] * (b[k] / bs);
            }
        } else {
            tu = uk[0];
            tv = vk[0];
        }
        const Rgb c = view_.texture(tu, tv);
        base[0] = c.r / 255.0;
        base[1] = c.g / 255.0;
        base[2] = c.b / 255.0;
    }
    // The interpolated vertex colours.
    void vertex_colour(const Setup& st, const double b[3], double bs, double base[3]) const {
        for (int c = 0; c < 3; ++c) {
            double sum = 0;
            for (int k = 0; k < 3; ++k)
                sum += mesh_.colors[3 * size_t(st.v[k]) + c] * (bs > 0 ? b[k] / bs : k == 0 ? 1.0 : 0.0);
            base[c] = sum / 255.0;
        }
    }

    const TriMesh& mesh_;
    const View& view_;
    const Camera& cam_;
    const Raster& R_;
    const std::vector<float>& C_;
    Positions pos_;
    V3 L_, Hv_;
    bool have_normals_ = false, textured_ = false, coloured_ = false, modulated_ = false;
    const float* N_ = nullptr;
    const float* T_ = nullptr;
    double base_rgb_[3] = {}, bg_[3] = {};
    double amb_ = 0, spec_ = 0, shin_ = 1;
};

// Resolves the samples into the image: each pixel the mean of its ss x ss samples' colours.
void shade(Image& img, const Shader& shader, const std::vector<uint32_t>& ids, const View& view, int64_t W,
           int threads) {
    const int ss = view.supersample;
    const double inv_samples = 1.0 / double(ss * ss);
    std::atomic<int> next_row{0};
    run_threads(threads, [&](int) {
        Setup st{};
        for (int row; (row = next_row.fetch_add(1)) < view.height;) {
            for (int x = 0; x < view.width; ++x) {
                double acc[3] = {0, 0, 0};
                for (int sy = 0; sy < ss; ++sy) {
                    for (int sx = 0; sx < ss; ++sx) {
                        const int64_t yi = int64_t(row) * ss + sy, xi = int64_t(x) * ss + sx;
                        shader.sample(ids[size_t(yi * W + xi)], xi, yi, st, acc);
                    }
                }
                uint8_t* px = img.rgb.data() + (size_t(row) * size_t(view.width) + size_t(x)) * 3;
                for (int k = 0; k < 3; ++k) px[k] = uint8_t(std::lround(std::clamp(acc[k] * inv_samples, 0.0, 1.0) * 255.0));
            }
        }
    });
}

}  // namespace

Image render(const TriMesh& mesh, const View& view) {
    if (view.width < 1 || view.width > 16384 || view.height < 1 || view.height > 16384)
        throw std::invalid_argument("preview::render: width and height must be in [1, 16384]");
    if (view.supersample < 1 || view.supersample > 4)
        throw std::invalid_argument("preview::render: supersample must be in [1, 4]");
    Image img(view.width, view.height, view.background);
    const int ss = view.supersample;
    const int64_t W = int64_t(view.width) * ss, H = int64_t(view.height) * ss;
    const size_t nv = mesh.vertex_count(), nt = mesh.triangle_count();
    int threads = view.threads > 0 ? view.threads : int(std::thread::hardware_concurrency());
    threads = std::clamp(threads, 1, 256);

    const Positions pos{mesh.positions.data()};
    Camera cam = camera_basis(view);
    const Framed framed = framed_bounds(view, pos, nv, threads);
    if (!(framed.lo.x <= framed.hi.x)) return img;  // nothing finite to frame
    aim_camera(cam, framed, view);

    Projected pr = project_vertices(cam, view, pos, nv, framed.corners, threads);
    if (!(pr.extent[0] <= pr.extent[1])) return img;
    const Fit fit = fit_extent(pr.extent, view, W, H);
    if (cam.ortho) img.scale = fit.s / ss;
    if (nt == 0) return img;

    std::vector<int32_t> X, Y;
    screen_coordinates(pr, fit, W, H, threads, X, Y);
    std::vector<float>().swap(pr.U);
    std::vector<float>().swap(pr.Wp);

    Raster R{&mesh, &X, &Y, W, H, view.cull_back_faces};
    const int64_t bands = (H + kBand - 1) / kBand;
    std::vector<Bins> bins = bin_triangles(R, nt, bands, threads);
    const std::vector<uint32_t> ids = rasterize(R, bins, pr.C, bands, threads);
    bins.clear();
    bins.shrink_to_fit();

    shade(img, Shader(mesh, view, cam, R, pr.C), ids, view, W, threads);
    return img;
}

namespace {

void put_u32(std::vector<uint8_t>& out, uint32_t v) {
    out.push_back(uint8_t(v >> 24));
    out.push_back(uint8_t(v >> 16));
    out.push_back(uint8_t(v >> 8));
    out.push_back(uint8_t(v));
}

void put_chunk(std::vector<uint8_t>& out, const char type[4], const uint8_t* data, size_t n) {
    put_u32(out, uint32_t(n));
    const size_t start = out.size();
    out.insert(out.end(), type, type + 4);
    out.insert(out.end(), data, data + n);
    uLong crc = crc32(0L, Z_NULL, 0);
    // crc32 takes a uInt length; chunks here stay far below 4 GiB but feed it in pieces anyway
    const uint8_t* p = out.data() + start;
    size_t left = out.size() - start;
    while (left > 0) {
        const uInt step = uInt(std::min<size_t>(left, 1u << 30));
        crc = crc32(crc, p, step);
        p += step;
        left -= step;
    }
    put_u32(out, uint32_t(crc));
}

uint8_t paeth(int a, int b, int c) {
    const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
    if (pa <= pb && pa <= pc) return uint8_t(a);
    return uint8_t(pb <= pc ? b : c);
}

}  // namespace

namespace {

// 8-bit PNG of `channels` (3: RGB, colour type 2; 4: RGBA, colour type 6) per pixel.
std::vector<uint8_t> encode_png_bytes(int width, int height, int channels, const uint8_t* pixels,
                                      const PngOptions& o = PngOptions{}) {
    const size_t bpp = size_t(channels);
    const size_t stride = size_t(width) * bpp;

    // filtered scanlines: per row the filter (None, Sub, Up, Average, Paeth) with the
    // smallest sum of |signed residual|, the usual heuristic
    std::vector<uint8_t> raw(size_t(height) * (stride + 1));
    std::vector<uint8_t> cand[5];
    for (auto& c : cand) c.resize(stride);
    const std::vector<uint8_t> zero(stride, 0);
    for (int y = 0; y < height; ++y) {
        const uint8_t* cur = pixels + size_t(y) * stride;
        const uint8_t* prev = y > 0 ? cur - stride : zero.data();
        uint64_t best_sum = ~uint64_t(0);
        int best = o.filter >= 0 ? o.filter : 0;
        for (int f = o.filter >= 0 ? o.filter : 0; f < (o.filter >= 0 ? o.filter + 1 : 5); ++f) {
            uint64_t sum = 0;
            for (size_t i = 0; i < stride; ++i) {
                const int a = i >= bpp ? cur[i - bpp] : 0, b = prev[i], c = i >= bpp ? prev[i - bpp] : 0;
                uint8_t v = cur[i];
                switch (f) {
                    case 1: v = uint8_t(v - a); break;
                    case 2: v = uint8_t(v - b); break;
                    case 3: v = uint8_t(v - ((a + b) >> 1)); break;
                    case 4: v = uint8_t(v - paeth(a, b, c)); break;
                    default: break;
                }
                cand[f][i] = v;
                sum += uint64_t(std::abs(int(int8_t(v))));
            }
            if (o.filter < 0 && sum < best_sum) {
                best_sum = sum;
                best = f;
            }
        }
        uint8_t* dst = raw.data() + size_t(y) * (stride + 1);
        dst[0] = uint8_t(best);
        std::memcpy(dst + 1, cand[best].data(), stride);
    }

    uLongf zlen = compressBound(uLong(raw.size()));
    std::vector<uint8_t> z(zlen);
    if (o.strategy == 0) {
        if (compress2(z.data(), &zlen, raw.data(), uLong(raw.size()), o.level) != Z_OK)
            throw std::runtime_error("encode_png: zlib compress2 failed");
    } else {  // compress2's window and memory level, with the strategy
        z_stream zs{};
        if (deflateInit2(&zs, o.level, Z_DEFLATED, MAX_WBITS, 8, o.strategy) != Z_OK)
            throw std::runtime_error("encode_png: zlib deflateInit2 failed");
        zs.next_in = raw.data();
        zs.avail_in = uInt(raw.size());
        zs.next_out = z.data();
        zs.avail_out = uInt(z.size());
        const int rc = deflate(&zs, Z_FINISH);
        zlen = zs.total_out;
        deflateEnd(&zs);
        if (rc != Z_STREAM_END) throw std::runtime_error("encode_png: zlib deflate failed");
    }
    z.resize(zlen);

    std::vector<uint8_t> out = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    uint8_t ihdr[13];
    const uint32_t w = uint32_t(width), h = uint32_t(height);
    for (int k = 0; k < 4; ++k) {
        ihdr[k] = uint8_t(w >> (24 - 8 * k));
        ihdr[4 + k] = uint8_t(h >> (24 - 8 * k));
    }
    ihdr[8] = 8;                          // bit depth
    ihdr[9] = channels == 4 ? 6 : 2;      // colour type: RGBA or RGB
    ihdr[10] = 0;  // deflate
    ihdr[11] = 0;  // adaptive filtering
    ihdr[12] = 0;  // no interlace
    put_chunk(out, "IHDR", ihdr, sizeof ihdr);
    put_chunk(out, "IDAT", z.data(), z.size());
    put_chunk(out, "IEND", nullptr, 0);
    return out;
}

}  // namespace

std::vector<uint8_t> encode_png(const Image& image) {
    if (image.width <= 0 || image.height <= 0)
        throw std::invalid_argument("encode_png: image has no pixels");
    if (image.rgb.size() != size_t(image.width) * 3 * size_t(image.height))
        throw std::invalid_argument("encode_png: pixel buffer does not match width * height * 3");
    return encode_png_bytes(image.width, image.height, 3, image.rgb.data());
}

std::vector<uint8_t> encode_png_rgba(int width, int height, const std::vector<uint8_t>& rgba) {
    if (width <= 0 || height <= 0) throw std::invalid_argument("encode_png_rgba: image has no pixels");
    if (rgba.size() != size_t(width) * 4 * size_t(height))
        throw std::invalid_argument("encode_png_rgba: pixel buffer does not match width * height * 4");
    return encode_png_bytes(width, height, 4, rgba.data());
}

std::vector<uint8_t> encode_png_rgba(int width, int height, const std::vector<uint8_t>& rgba, const PngOptions& o) {
    if (width <= 0 || height <= 0) throw std::invalid_argument("encode_png_rgba: image has no pixels");
    if (rgba.size() != size_t(width) * 4 * size_t(height))
        throw std::invalid_argument("encode_png_rgba: pixel buffer does not match width * height * 4");
    if (o.level < 0 || o.level > 9 || o.strategy < 0 || o.strategy > 3 || o.filter < -1 || o.filter > 4)
        throw std::invalid_argument("encode_png_rgba: options outside level 0-9, strategy 0-3, filter -1-4");
    return encode_png_bytes(width, height, 4, rgba.data(), o);
}

void save_png(const std::string& path, const Image& image) {
    const std::vector<uint8_t> bytes = encode_png(image);
    std::FILE* f = std::fopen(path.c_str(), "wb");
    if (!f) throw std::runtime_error("save_png: cannot open " + path + " for writing");
    const size_t n = std::fwrite(bytes.data(), 1, bytes.size(), f);
    const bool closed = std::fclose(f) == 0;
    if (n != bytes.size() || !closed) throw std::runtime_error("save_png: cannot write " + path);
}

Image side_by_side(const std::vector<Image>& images, int gap, Rgb background) {
    gap = std::max(gap, 0);
    int w = 0, h = 0;
    for (size_t i = 0; i < images.size(); ++i) {
        w += images[i].width + (i > 0 ? gap : 0);
        h = std::max(h, images[i].height);
    }
    if (images.empty() || w <= 0 || h <= 0) return Image(1, 1, background);
    Image out(w, h, background);
    int x0 = 0;
    for (const Image& im : images) {
        const int y0 = (h - im.height) / 2;
        for (int y = 0; y < im.height; ++y)
            std::memcpy(out.rgb.data() + (size_t(y0 + y) * size_t(w) + size_t(x0)) * 3,
                        im.rgb.data() + size_t(y) * size_t(im.width) * 3, size_t(im.width) * 3);
        x0 += im.width + gap;
    }
    return out;
}

}  // namespace cambium::preview

// Composite (composite.hpp): a z-buffered rasteriser on the trace's camera, its buffer
// starting from the traced depth. Two passes: every triangle writes the nearest
// (triangle, barycentrics) per sample; then each covered pixel is shaded and resolved.
#include "preview/composite.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>

namespace cambium::preview {

namespace {

using V3 = std::array<double, 3>;
double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
V3 sub(const V3& a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
V3 cross(const V3& a, const V3& b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
V3 unit(const V3& a) {
    const double n = std::sqrt(dot(a, a));
    return n > 0 ? V3{a[0] / n, a[1] / n, a[2] / n} : a;
}

// render_math.inc's render_byte.
uint8_t to_byte(double v) { return uint8_t(unsigned(std::min(std::max(v, 0.0), 255.0) + 0.5)); }

struct Sample {
    float z;       // nearest so far: the traced depth until a triangle wins
    int32_t tri;   // -1: the traced pixel
    float b1, b2;  // barycentrics of vertices 1 and 2 of that triangle
};

// The first pass: every triangle into the samples (W S x H S, rows top to bottom), each
// starting at its pixel's traced depth; *drawn counts the triangles not skipped.
std::vector<Sample> rasterise(const TriMesh& mesh, const TraceFrame& frame, int W, int H, int S,
                              const std::vector<float>& depth, size_t* drawn) {
    // every vertex projected once: fine-grid coordinates (pixels times S) and depth
    const size_t nv = mesh.vertex_count();
    std::vector<double> px(nv), py(nv), pz(nv);
    std::vector<uint8_t> finite(nv);
    for (size_t v = 0; v < nv; ++v) {
        const V3 q{double(mesh.positions[3 * v]) - frame.centre[0], double(mesh.positions[3 * v + 1]) - frame.centre[1],
                   double(mesh.positions[3 * v + 2]) - frame.centre[2]};
        px[v] = (0.5 * W + frame.scale * dot(q, frame.right)) * S;
        py[v] = (0.5 * H - frame.scale * dot(q, frame.up)) * S;
        pz[v] = dot(q, frame.forward);
        finite[v] = std::isfinite(px[v]) && std::isfinite(py[v]) && std::isfinite(pz[v]);
    }
    const int FW = W * S, FH = H * S;
    std::vector<Sample> smp(size_t(FW) * size_t(FH));
    for (int Y = 0; Y < FH; ++Y)
        for (int X = 0; X < FW; ++X)
            smp[size_t(Y) * size_t(FW) + size_t(X)] = {depth[size_t(Y / S) * size_t(W) + size_t(X / S)], -1, 0, 0};
    *drawn = 0;
    for (size_t t = 0; t < mesh.triangle_count(); ++t) {
        const uint32_t a = mesh.indices[3 * t], b = mesh.indices[3 * t + 1], c = mesh.indices[3 * t + 2];
        if (a >= nv || b >= nv || c >= nv || !finite[a] || !finite[b] || !finite[c]) continue;
        const double area = (px[b] - px[a]) * (py[c] - py[a]) - (py[b] - py[a]) * (px[c] - px[a]);
        if (!(std::fabs(area) > 1e-12)) continue;
        ++*drawn;
        const double inv = 1.0 / area;
        const int x0 = std::max(0, int(std::ceil(std::min({px[a], px[b], px[c]}) - 0.5)));
        const int x1 = std::min(FW - 1, int(std::floor(std::max({px[a], px[b], px[c]}) - 0.5)));
        const int y0 = std::max(0, int(std::ceil(std::min({py[a], py[b], py[c]}) - 0.5)));
        const int y1 = std::min(FH - 1, int(std::floor(std::max({py[a], py[b], py[c]}) - 0.5)));
        for (int Y = y0; Y <= y1; ++Y) {
            const double sy = Y + 0.5;
            for (int X = x0; X <= x1; ++X) {
                const double sx = X + 0.5;
                // barycentrics by the edge functions, each normalised by the signed area
                const double w1 = ((sx - px[a]) * (py[c] - py[a]) - (sy - py[a]) * (px[c] - px[a])) * inv;
                const double w2 = ((px[b] - px[a]) * (sy - py[a]) - (py[b] - py[a]) * (sx - px[a])) * inv;
                const double w0 = 1.0 - w1 - w2;
                if (w0 < 0 || w1 < 0 || w2 < 0) continue;
                const double z = w0 * pz[a] + w1 * pz[b] + w2 * pz[c];
                Sample& s = smp[size_t(Y) * size_t(FW) + size_t(X)];
                if (z < double(s.z)) s = {float(z), int32_t(t), float(w1), float(w2)};
            }
        }
    }
    return smp;
}

// The shading of a sample a triangle shows: the trace's light (trace.cpp setup), no
// shadows, the normal towards the viewer (composite.hpp).
struct Shader {
    const TriMesh& mesh;
    const TraceView& view;
    V3 toward, l, hv;
    bool normals, colors;

    Shader(const TriMesh& m, const TraceFrame& f, const TraceView& v) : mesh(m), view(v) {
        toward = {-f.forward[0], -f.forward[1], -f.forward[2]};
        for (size_t k = 0; k < 3; ++k) l[k] = f.right[k] * v.light[0] + f.up[k] * v.light[1] + toward[k] * v.light[2];
        l = unit(l);
        hv = unit(V3{l[0] + toward[0], l[1] + toward[1], l[2] + toward[2]});
        normals = m.normals.size() == m.positions.size();
        colors = m.colors.size() == m.positions.size();
    }

    // the shown normal (unit, towards the viewer) into *normal when given
    void operator()(const Sample& s, double rgb[3], V3* normal = nullptr) const {
        const size_t t = size_t(s.tri);
        const uint32_t i[3] = {mesh.indices[3 * t], mesh.indices[3 * t + 1], mesh.indices[3 * t + 2]};
        const double w[3] = {1.0 - double(s.b1) - double(s.b2), double(s.b1), double(s.b2)};
        V3 n{0, 0, 0};
        if (normals)
            for (int v = 0; v < 3; ++v)
                for (size_t k = 0; k < 3; ++k) n[k] += w[v] * double(mesh.normals[3 * size_t(i[v]) + k]);
        if (!(dot(n, n) > 1e-24)) {
            auto P = [&](uint32_t v) {
                return V3{mesh.positions[3 * size_t(v)], mesh.positions[3 * size_t(v) + 1], mesh.positions[3 * size_t(v) + 2]};
            };
            n = cross(sub(P(i[1]), P(i[0])), sub(P(i[2]), P(i[0])));
        }
        n = unit(n);
        if (dot(n, toward) < 0) n = {-n[0], -n[1], -n[2]};
        if (normal) *normal = n;
        const double amb = view.ambient;
        const double dif = std::max(0.0, dot(n, l));
        const double spec = 255.0 * view.specular * std::pow(std::max(0.0, dot(n, hv)), double(view.shininess));
        for (int k = 0; k < 3; ++k) {
            double base = 0;
            if (colors)
                for (int v = 0; v < 3; ++v) base += w[v] * double(mesh.colors[3 * size_t(i[v]) + size_t(k)]);
            else
                base = k == 0 ? view.base.r : k == 1 ? view.base.g : view.base.b;
            rgb[k] = base * (amb + (1 - amb) * dif) + spec;
        }
    }
};

}  // namespace

void composite(Image& image, const std::vector<float>& depth, const TriMesh& mesh, const TraceFrame& frame,
               const TraceView& view, int supersample, CompositeStats* stats, const CompositeLayers* layers) {
    const auto t0 = std::chrono::steady_clock::now();
    if (stats) *stats = CompositeStats{};
    const int W = view.width, H = view.height, S = supersample;
    const size_t npix = size_t(std::max(W, 0)) * size_t(std::max(H, 0));
    if (image.width != W || image.height != H || image.rgb.size() != 3 * npix)
        throw std::invalid_argument("preview composite: the image is not the view's size");
    if (depth.size() != npix) throw std::invalid_argument("preview composite: the depth is not the view's size");
    if (S < 1 || S > 4) throw std::invalid_argument("preview composite: supersample must be in [1, 4]");
    if (layers && ((layers->normals && layers->normals->size() != 3 * npix) || (layers->depth && layers->depth->size() != npix)))
        throw std::invalid_argument("preview composite: the layers are not the view's size");
    if (!(frame.scale > 0) || mesh.indices.empty()) return;
    size_t drawn = 0;
    const std::vector<Sample> smp = rasterise(mesh, frame, W, H, S, depth, &drawn);
    const Shader shade(mesh, frame, view);
    const size_t FW = size_t(W) * size_t(S);
    // the second pass: each pixel the mean of its samples
    size_t shown = 0, pixels = 0, over_bg = 0;
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
            double sum[3] = {0, 0, 0};
            V3 nsum{0, 0, 0};
            float znear = std::numeric_limits<float>::infinity();
            int covered = 0;
            const size_t p = size_t(y) * size_t(W) + size_t(x);
            for (int j = 0; j < S; ++j)
                for (int i = 0; i < S; ++i) {
                    const Sample& s = smp[size_t(y * S + j) * FW + size_t(x * S + i)];
                    double c[3];
                    if (s.tri >= 0) {
                        V3 n;
                        shade(s, c, &n);
                        for (int k = 0; k < 3; ++k) nsum[k] += n[k];
                        znear = std::min(znear, s.z);
                        ++covered;
                    } else {
                        for (int k = 0; k < 3; ++k) c[k] = image.rgb[3 * p + size_t(k)];
                    }
                    for (int k = 0; k < 3; ++k) sum[k] += c[k];
                }
            if (!covered) continue;
            shown += size_t(covered);
            ++pixels;
            over_bg += std::isinf(depth[p]) ? 1 : 0;
            for (int k = 0; k < 3; ++k) image.rgb[3 * p + size_t(k)] = to_byte(sum[k] / double(S * S));
            if (layers && layers->normals) {
                const V3 n = unit(nsum);
                for (int k = 0; k < 3; ++k) (*layers->normals)[3 * p + size_t(k)] = float(n[k]);
            }
            if (layers && layers->depth) (*layers->depth)[p] = znear;
        }
    if (stats) {
        stats->triangles = drawn;
        stats->samples = shown;
        stats->pixels = pixels;
        stats->over_background = over_bg;
        stats->ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    }
}

}  // namespace cambium::preview

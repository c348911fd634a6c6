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

// Fine-grid coordinates (pixels times S) and depth of world points on the trace's camera.
struct Projector {
    const TraceFrame& frame;
    double W, H, S;
    void operator()(const float* p, double& x, double& y, double& z) const {
        const V3 q{double(p[0]) - frame.centre[0], double(p[1]) - frame.centre[1], double(p[2]) - frame.centre[2]};
        x = (0.5 * W + frame.scale * dot(q, frame.right)) * S;
        y = (0.5 * H - frame.scale * dot(q, frame.up)) * S;
        z = dot(q, frame.forward);
    }
};

// The samples (W S x H S, rows top to bottom), each starting at its pixel's traced depth.
std::vector<Sample> start_samples(int W, int H, int S, const std::vector<float>& depth) {
    const int FW = W * S, FH = H * S;
    std::vector<Sample> smp(size_t(FW) * size_t(FH));
    for (int Y = 0; Y < FH; ++Y)
        for (int X = 0; X < FW; ++X)
            smp[size_t(Y) * size_t(FW) + size_t(X)] = {depth[size_t(Y / S) * size_t(W) + size_t(X / S)], -1, 0, 0};
    return smp;
}

// One projected triangle (fine-grid x, y and depth of its vertices a, b, c) into the
// samples; false when it is skipped (non-finite or zero projected area).
bool draw_triangle(const double x[3], const double y[3], const double z[3], int32_t t, std::vector<Sample>& smp, int FW,
                   int FH) {
    for (int k = 0; k < 3; ++k)
        if (!std::isfinite(x[k]) || !std::isfinite(y[k]) || !std::isfinite(z[k])) return false;
    const double area = (x[1] - x[0]) * (y[2] - y[0]) - (y[1] - y[0]) * (x[2] - x[0]);
    if (!(std::fabs(area) > 1e-12)) return false;
    const double inv = 1.0 / area;
    const int x0 = std::max(0, int(std::ceil(std::min({x[0], x[1], x[2]}) - 0.5)));
    const int x1 = std::min(FW - 1, int(std::floor(std::max({x[0], x[1], x[2]}) - 0.5)));
    const int y0 = std::max(0, int(std::ceil(std::min({y[0], y[1], y[2]}) - 0.5)));
    const int y1 = std::min(FH - 1, int(std::floor(std::max({y[0], y[1], y[2]}) - 0.5)));
    for (int Y = y0; Y <= y1; ++Y) {
        const double sy = Y + 0.5;
        for (int X = x0; X <= x1; ++X) {
            const double sx = X + 0.5;
            // barycentrics by the edge functions, each normalised by the signed area
            const double w1 = ((sx - x[0]) * (y[2] - y[0]) - (sy - y[0]) * (x[2] - x[0])) * inv;
            const double w2 = ((x[1] - x[0]) * (sy - y[0]) - (y[1] - y[0]) * (sx - x[0])) * inv;
            const double w0 = 1.0 - w1 - w2;
            if (w0 < 0 || w1 < 0 || w2 < 0) continue;
            const double zz = w0 * z[0] + w1 * z[1] + w2 * z[2];
            Sample& s = smp[size_t(Y) * size_t(FW) + size_t(X)];
            if (zz < double(s.z)) s = {float(zz), t, float(w1), float(w2)};
        }
    }
    return true;
}

// The first pass: every triangle into the samples; *drawn counts the triangles not skipped.
std::vector<Sample> rasterise(const TriMesh& mesh, const TraceFrame& frame, int W, int H, int S,
                              const std::vector<float>& depth, size_t* drawn) {
    // every vertex projected once
    const size_t nv = mesh.vertex_count();
    const Projector proj{frame, double(W), double(H), double(S)};
    std::vector<double> px(nv), py(nv), pz(nv);
    for (size_t v = 0; v < nv; ++v) proj(&mesh.positions[3 * v], px[v], py[v], pz[v]);
    const int FW = W * S, FH = H * S;
    std::vector<Sample> smp = start_samples(W, H, S, depth);
    *drawn = 0;
    for (size_t t = 0; t < mesh.triangle_count(); ++t) {
        const uint32_t a = mesh.indices[3 * t], b = mesh.indices[3 * t + 1], c = mesh.indices[3 * t + 2];
        if (a >= nv || b >= nv || c >= nv) continue;
        const double x[3] = {px[a], px[b], px[c]}, y[3] = {py[a], py[b], py[c]}, z[3] = {pz[a], pz[b], pz[c]};
        *drawn += draw_triangle(x, y, z, int32_t(t), smp, FW, FH);
    }
    return smp;
}

// a^T M b for a symmetric M stored as xx, yy, zz, xy, xz, yz
double quad(const std::array<float, 6>& m, const double* a, const double* b) {
    return m[0] * a[0] * b[0] + m[1] * a[1] * b[1] + m[2] * a[2] * b[2] + m[3] * (a[0] * b[1] + a[1] * b[0]) +
           m[4] * (a[0] * b[2] + a[2] * b[0]) + m[5] * (a[1] * b[2] + a[2] * b[1]);
}

// A cluster's footprint on the fine grid (x along right, y down): its covariance, made at
// least 1/12 of a sample squared along each axis (a segment seen edge-on keeps a width).
struct Footprint {
    double sxx, syy, sxy, det;
};
Footprint footprint(const SplatIndex::Cluster& k, const TraceFrame& frame, int S) {
    const double fine2 = frame.scale * frame.scale * double(S) * double(S);
    Footprint p;
    p.sxx = quad(k.cov, frame.right.data(), frame.right.data()) * fine2 + 1.0 / 12;
    p.syy = quad(k.cov, frame.up.data(), frame.up.data()) * fine2 + 1.0 / 12;
    p.sxy = -quad(k.cov, frame.right.data(), frame.up.data()) * fine2;
    p.det = p.sxx * p.syy - p.sxy * p.sxy;
    return p;
}

// The splat's normal (not unit) at fine-grid offset (dx, dy) from its centre: the mean
// normal plus the least-squares linear fit of the normal over the footprint,
// Cov(n, d) Cov(d, d)^-1 d with d the projected offset (composite.hpp).
V3 splat_normal(const SplatIndex::Cluster& k, const TraceFrame& frame, int S, double dx, double dy) {
    V3 n{k.normal[0] / k.area, k.normal[1] / k.area, k.normal[2] / k.area};
    const Footprint p = footprint(k, frame, S);
    if (!(p.det > 0)) return n;
    const double sS = frame.scale * double(S);
    // w = Sigma^-1 d, then n += K M^T w with M = sS [right; -up]
    const double wx = (p.syy * dx - p.sxy * dy) / p.det, wy = (-p.sxy * dx + p.sxx * dy) / p.det;
    double m[3];
    for (size_t j = 0; j < 3; ++j) m[j] = sS * (frame.right[j] * wx - frame.up[j] * wy);
    for (size_t i = 0; i < 3; ++i) n[i] += k.ncov[3 * i] * m[0] + k.ncov[3 * i + 1] * m[1] + k.ncov[3 * i + 2] * m[2];
    return n;
}

// The first pass with splats (composite.hpp): each cluster either one disc of samples
// (Sample::tri = -2 - cluster) or its triangles.
std::vector<Sample> rasterise_splats(const TriMesh& mesh, const SplatIndex& ix, double splat_px, const TraceFrame& frame,
                                     int W, int H, int S, const std::vector<float>& depth, size_t* drawn,
                                     size_t* splats) {
    const Projector proj{frame, double(W), double(H), double(S)};
    const int FW = W * S, FH = H * S;
    std::vector<Sample> smp = start_samples(W, H, S, depth);
    *drawn = *splats = 0;
    const double f[3] = {frame.forward[0], frame.forward[1], frame.forward[2]};
    const double r[3] = {frame.right[0], frame.right[1], frame.right[2]}, u[3] = {frame.up[0], frame.up[1], frame.up[2]};
    const double fine2 = frame.scale * frame.scale * double(S) * double(S);
    for (size_t c = 0; c < ix.clusters.size(); ++c) {
        const SplatIndex::Cluster& k = ix.clusters[c];
        if (2.0 * double(k.radius) * frame.scale <= splat_px) {
            double cx, cy, cz;
            proj(k.centre.data(), cx, cy, cz);
            if (!std::isfinite(cx) || !std::isfinite(cy) || !std::isfinite(cz)) continue;
            ++*splats;
            // the projected area (fine samples) and the footprint
            const double area = std::sqrt(std::max(0.0, double(k.area) * quad(k.moment, f, f))) * fine2;
            if (!(area > 0)) continue;
            const Footprint fp = footprint(k, frame, S);
            const double sxx = fp.sxx, syy = fp.syy, sxy = fp.sxy, det = fp.det;
            if (!(det > 0)) continue;
            // the ellipse d^T Sigma^-1 d <= k2 of that area: pi k2 sqrt(det) = area
            const double k2 = area / (M_PI * std::sqrt(det));
            const double ixx = syy / det, iyy = sxx / det, ixy = -sxy / det;
            const double hx = std::sqrt(k2 * sxx), hy = std::sqrt(k2 * syy);
            // depth on the plane through the centre with the cluster's normal, within its radius
            V3 n = unit(V3{k.normal[0], k.normal[1], k.normal[2]});
            const double nf = dot(n, V3{f[0], f[1], f[2]});
            double gx = 0, gy = 0;
            if (std::fabs(nf) > 1e-3) {
                const double per = 1.0 / (frame.scale * double(S) * nf);
                gx = -dot(n, V3{r[0], r[1], r[2]}) * per;
                gy = dot(n, V3{u[0], u[1], u[2]}) * per;  // y grows downwards
            }
            const double zlo = cz - double(k.radius), zhi = cz + double(k.radius);
            const int x0 = std::max(0, int(std::ceil(cx - hx - 0.5))), x1 = std::min(FW - 1, int(std::floor(cx + hx - 0.5)));
            const int y0 = std::max(0, int(std::ceil(cy - hy - 0.5))), y1 = std::min(FH - 1, int(std::floor(cy + hy - 0.5)));
            for (int Y = y0; Y <= y1; ++Y)
                for (int X = x0; X <= x1; ++X) {
                    const double dx = X + 0.5 - cx, dy = Y + 0.5 - cy;
                    if (ixx * dx * dx + 2 * ixy * dx * dy + iyy * dy * dy > k2) continue;
                    const double z = std::clamp(cz + gx * dx + gy * dy, zlo, zhi);
                    Sample& s = smp[size_t(Y) * size_t(FW) + size_t(X)];
                    if (z < double(s.z)) s = {float(z), -2 - int32_t(c), float(dx), float(dy)};
                }
            continue;
        }
        for (uint32_t i = k.first; i < k.first + k.count; ++i) {
            const uint32_t t = ix.triangles[i];
            double x[3], y[3], z[3];
            for (int v = 0; v < 3; ++v) proj(&mesh.positions[3 * size_t(mesh.indices[3 * size_t(t) + size_t(v)])], x[v], y[v], z[v]);
            *drawn += draw_triangle(x, y, z, int32_t(t), smp, FW, FH);
        }
    }
    return smp;
}

// The shading of a sample a triangle shows: the trace's light (trace.cpp setup), no
// shadows, the normal towards the viewer (composite.hpp).
struct Shader {
    const TriMesh& mesh;
    const TraceView& view;
    const TraceFrame& frame;
    int S;
    V3 toward, l, hv;
    bool normals, colors;

    Shader(const TriMesh& m, const TraceFrame& f, const TraceView& v, int s) : mesh(m), view(v), frame(f), S(s) {
        toward = {-f.forward[0], -f.forward[1], -f.forward[2]};
        for (size_t k = 0; k < 3; ++k) l[k] = f.right[k] * v.light[0] + f.up[k] * v.light[1] + toward[k] * v.light[2];
        l = unit(l);
        hv = unit(V3{l[0] + toward[0], l[1] + toward[1], l[2] + toward[2]});
        normals = m.normals.size() == m.positions.size();
        colors = m.colors.size() == m.positions.size();
    }

    // base * (ambient + (1 - ambient) n.l) + specular for a unit normal n towards the viewer
    void light(const V3& n, const double base[3], double rgb[3]) const {
        const double amb = view.ambient;
        const double dif = std::max(0.0, dot(n, l));
        const double spec = 255.0 * view.specular * std::pow(std::max(0.0, dot(n, hv)), double(view.shininess));
        for (int k = 0; k < 3; ++k) rgb[k] = base[k] * (amb + (1 - amb) * dif) + spec;
    }

    // a splat's sample (cluster c of ix; b1, b2 its offset from the splat's centre)
    void splat(const SplatIndex::Cluster& c, const Sample& s, double rgb[3], V3* normal) const {
        V3 n = unit(splat_normal(c, frame, S, double(s.b1), double(s.b2)));
        if (!(dot(n, n) > 0.5)) n = toward;
        if (dot(n, toward) < 0) n = {-n[0], -n[1], -n[2]};
        if (normal) *normal = n;
        const double base[3] = {colors ? double(c.color[0]) : double(view.base.r), colors ? double(c.color[1]) : double(view.base.g),
                                colors ? double(c.color[2]) : double(view.base.b)};
        light(n, base, rgb);
    }

    // the shown normal (unit, towards the viewer) into *normal when given
    void operator()(const Sample& s, double rgb[3], V3* normal = nullptr, const SplatIndex* ix = nullptr) const {
        if (s.tri <= -2) return splat(ix->clusters[size_t(-2 - s.tri)], s, rgb, normal);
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
        double base[3];
        for (int k = 0; k < 3; ++k) {
            base[k] = 0;
            if (colors)
                for (int v = 0; v < 3; ++v) base[k] += w[v] * double(mesh.colors[3 * size_t(i[v]) + size_t(k)]);
            else
                base[k] = k == 0 ? view.base.r : k == 1 ? view.base.g : view.base.b;
        }
        light(n, base, rgb);
    }
};

}  // namespace

SplatIndex index_splats(const TriMesh& mesh) {
    SplatIndex ix;
    const size_t nv = mesh.vertex_count(), nt = mesh.triangle_count();
    ix.mesh_triangles = nt;
    auto P = [&](uint32_t v) {
        return V3{mesh.positions[3 * size_t(v)], mesh.positions[3 * size_t(v) + 1], mesh.positions[3 * size_t(v) + 2]};
    };
    // union-find over the vertices of the triangles that can be drawn
    std::vector<uint32_t> parent(nv);
    for (size_t v = 0; v < nv; ++v) parent[v] = uint32_t(v);
    auto find = [&](uint32_t v) {
        while (parent[v] != v) v = parent[v] = parent[parent[v]];
        return v;
    };
    std::vector<uint8_t> valid(nt, 0);
    std::vector<double> tri_area(nt, 0);
    for (size_t t = 0; t < nt; ++t) {
        const uint32_t a = mesh.indices[3 * t], b = mesh.indices[3 * t + 1], c = mesh.indices[3 * t + 2];
        if (a >= nv || b >= nv || c >= nv) continue;
        const V3 pa = P(a), pb = P(b), pc = P(c);
        bool finite = true;
        for (size_t k = 0; k < 3; ++k) finite = finite && std::isfinite(pa[k]) && std::isfinite(pb[k]) && std::isfinite(pc[k]);
        if (!finite) continue;
        const V3 n = cross(sub(pb, pa), sub(pc, pa));
        const double ar = 0.5 * std::sqrt(dot(n, n));
        if (!(ar > 0) || !std::isfinite(ar)) continue;
        valid[t] = 1;
        tri_area[t] = ar;
        const uint32_t ra = find(a), rb = find(b), rc = find(c);
        parent[rb] = ra;
        parent[find(rc)] = ra;
    }
    // clusters numbered by their first triangle; their triangles by a counting sort
    std::vector<uint32_t> id(nv, UINT32_MAX), of(nt, UINT32_MAX);
    std::vector<uint32_t> count;
    for (size_t t = 0; t < nt; ++t) {
        if (!valid[t]) continue;
        const uint32_t r = find(mesh.indices[3 * t]);
        if (id[r] == UINT32_MAX) {
            id[r] = uint32_t(count.size());
            count.push_back(0);
        }
        of[t] = id[r];
        ++count[id[r]];
    }
    ix.clusters.resize(count.size());
    uint32_t at = 0;
    for (size_t c = 0; c < count.size(); ++c) {
        ix.clusters[c].first = at;
        at += count[c];
    }
    ix.triangles.resize(at);
    std::vector<uint32_t> fill(count.size(), 0);
    for (size_t t = 0; t < nt; ++t)
        if (of[t] != UINT32_MAX) {
            SplatIndex::Cluster& k = ix.clusters[of[t]];
            ix.triangles[k.first + fill[of[t]]++] = uint32_t(t);
        }
    const bool normals = mesh.normals.size() == mesh.positions.size(), colors = mesh.colors.size() == mesh.positions.size();
    for (size_t c = 0; c < ix.clusters.size(); ++c) {
        SplatIndex::Cluster& k = ix.clusters[c];
        k.count = count[c];
        double A = 0, cen[3] = {0, 0, 0}, mom[6] = {0, 0, 0, 0, 0, 0}, nrm[3] = {0, 0, 0}, col[3] = {0, 0, 0};
        V3 ref{0, 0, 0};  // the first face's normal: the others are turned to agree with it
        for (uint32_t i = k.first; i < k.first + k.count; ++i) {
            const size_t t = ix.triangles[i];
            const uint32_t v[3] = {mesh.indices[3 * t], mesh.indices[3 * t + 1], mesh.indices[3 * t + 2]};
            const V3 p0 = P(v[0]), p1 = P(v[1]), p2 = P(v[2]);
            const double a = tri_area[t];
            const V3 fn = unit(cross(sub(p1, p0), sub(p2, p0)));
            if (i == k.first) ref = fn;
            A += a;
            for (size_t d = 0; d < 3; ++d) cen[d] += a * (p0[d] + p1[d] + p2[d]) / 3.0;
            mom[0] += a * fn[0] * fn[0];
            mom[1] += a * fn[1] * fn[1];
            mom[2] += a * fn[2] * fn[2];
            mom[3] += a * fn[0] * fn[1];
            mom[4] += a * fn[0] * fn[2];
            mom[5] += a * fn[1] * fn[2];
            V3 sn = fn;
            if (normals) {
                V3 vn{0, 0, 0};
                for (int j = 0; j < 3; ++j)
                    for (size_t d = 0; d < 3; ++d) vn[d] += double(mesh.normals[3 * size_t(v[j]) + d]);
                if (dot(vn, vn) > 1e-24) sn = unit(vn);
            }
            const double sgn = dot(sn, ref) < 0 ? -1.0 : 1.0;
            for (size_t d = 0; d < 3; ++d) nrm[d] += sgn * a * sn[d];
            if (colors)
                for (size_t d = 0; d < 3; ++d)
                    col[d] += a * (double(mesh.colors[3 * size_t(v[0]) + d]) + mesh.colors[3 * size_t(v[1]) + d] +
                                   mesh.colors[3 * size_t(v[2]) + d]) / 3.0;
        }
        k.area = float(A);
        for (size_t d = 0; d < 3; ++d) {
            k.centre[d] = float(cen[d] / A);
            k.normal[d] = float(nrm[d]);
            k.color[d] = float(col[d] / A);
        }
        for (size_t d = 0; d < 6; ++d) k.moment[d] = float(mom[d]);
        // the radius, and the covariance about the centre: per triangle (uniform) its own
        // sum (p_i - g)(p_i - g)^T / 12 plus (g - c)(g - c)^T, area-weighted
        double r2 = 0, cov[6] = {0, 0, 0, 0, 0, 0}, ncov[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
        const V3 nbar{nrm[0] / A, nrm[1] / A, nrm[2] / A};
        for (uint32_t i = k.first; i < k.first + k.count; ++i) {
            const size_t t = ix.triangles[i];
            V3 q[3], g{0, 0, 0};
            for (int j = 0; j < 3; ++j) {
                const V3 p = P(mesh.indices[3 * t + size_t(j)]);
                q[j] = {p[0] - double(k.centre[0]), p[1] - double(k.centre[1]), p[2] - double(k.centre[2])};
                r2 = std::max(r2, dot(q[j], q[j]));
                for (size_t d = 0; d < 3; ++d) g[d] += q[j][d] / 3.0;
            }
            auto add = [&](const V3& u, double w) {
                cov[0] += w * u[0] * u[0];
                cov[1] += w * u[1] * u[1];
                cov[2] += w * u[2] * u[2];
                cov[3] += w * u[0] * u[1];
                cov[4] += w * u[0] * u[2];
                cov[5] += w * u[1] * u[2];
            };
            const double a = tri_area[t];
            for (int j = 0; j < 3; ++j) add(sub(q[j], g), a / 12.0);
            add(g, a);
            // Cov(n, q): the normals as the shading has them (vertex normals, else the
            // face's), turned as for the mean
            const V3 fn = unit(cross(sub(q[1], q[0]), sub(q[2], q[0])));
            V3 nv[3] = {fn, fn, fn}, ng{0, 0, 0};
            if (normals) {
                V3 vn[3], sum{0, 0, 0};
                for (int j = 0; j < 3; ++j) {
                    const uint32_t v = mesh.indices[3 * t + size_t(j)];
                    vn[j] = {mesh.normals[3 * size_t(v)], mesh.normals[3 * size_t(v) + 1], mesh.normals[3 * size_t(v) + 2]};
                    for (size_t d = 0; d < 3; ++d) sum[d] += vn[j][d];
                }
                if (dot(sum, sum) > 1e-24)
                    for (int j = 0; j < 3; ++j) nv[j] = vn[j];
            }
            V3 nsum{0, 0, 0};
            for (int j = 0; j < 3; ++j)
                for (size_t d = 0; d < 3; ++d) nsum[d] += nv[j][d];
            const double sgn = dot(nsum, ref) < 0 ? -1.0 : 1.0;
            for (int j = 0; j < 3; ++j)
                for (size_t d = 0; d < 3; ++d) nv[j][d] *= sgn, ng[d] += nv[j][d] / 3.0;
            for (int j = 0; j < 3; ++j)
                for (size_t x = 0; x < 3; ++x)
                    for (size_t y = 0; y < 3; ++y) ncov[3 * x + y] += a / 12.0 * (nv[j][x] - ng[x]) * (q[j][y] - g[y]);
            for (size_t x = 0; x < 3; ++x)
                for (size_t y = 0; y < 3; ++y) ncov[3 * x + y] += a * (ng[x] - nbar[x]) * g[y];
        }
        for (size_t d = 0; d < 9; ++d) k.ncov[d] = float(ncov[d] / A);
        k.radius = float(std::sqrt(r2));
        for (size_t d = 0; d < 6; ++d) k.cov[d] = float(cov[d] / A);
    }
    return ix;
}

void composite(Image& image, const std::vector<float>& depth, const TriMesh& mesh, const TraceFrame& frame,
               const TraceView& view, int supersample, CompositeStats* stats, const CompositeLayers* layers) {
    CompositeOptions o;
    o.supersample = supersample;
    o.stats = stats;
    o.layers = layers;
    composite(image, depth, mesh, frame, view, o);
}

void composite(Image& image, const std::vector<float>& depth, const TriMesh& mesh, const TraceFrame& frame,
               const TraceView& view, const CompositeOptions& o) {
    const auto t0 = std::chrono::steady_clock::now();
    CompositeStats* stats = o.stats;
    const CompositeLayers* layers = o.layers;
    const int supersample = o.supersample;
    if (stats) *stats = CompositeStats{};
    const int W = view.width, H = view.height, S = supersample;
    const size_t npix = size_t(std::max(W, 0)) * size_t(std::max(H, 0));
    if (image.width != W || image.height != H || image.rgb.size() != 3 * npix)
        throw std::invalid_argument("preview composite: the image is not the view's size");
    if (depth.size() != npix) throw std::invalid_argument("preview composite: the depth is not the view's size");
    if (S < 1 || S > 4) throw std::invalid_argument("preview composite: supersample must be in [1, 4]");
    if (layers && ((layers->normals && layers->normals->size() != 3 * npix) || (layers->depth && layers->depth->size() != npix)))
        throw std::invalid_argument("preview composite: the layers are not the view's size");
    if (o.splats && o.splats->mesh_triangles != mesh.triangle_count())
        throw std::invalid_argument("preview composite: the splat index is not of this mesh");
    if (!(frame.scale > 0) || mesh.indices.empty()) return;
    size_t drawn = 0, splats = 0;
    const bool splatting = o.splats && o.splat_px > 0;
    const std::vector<Sample> smp = splatting
                                        ? rasterise_splats(mesh, *o.splats, o.splat_px, frame, W, H, S, depth, &drawn, &splats)
                                        : rasterise(mesh, frame, W, H, S, depth, &drawn);
    const Shader shade(mesh, frame, view, S);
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
                    if (s.tri != -1) {
                        V3 n;
                        shade(s, c, &n, o.splats);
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
        stats->splats = splats;
        stats->samples = shown;
        stats->pixels = pixels;
        stats->over_background = over_bg;
        stats->ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    }
}

}  // namespace cambium::preview

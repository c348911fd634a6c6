// Composite: triangles (a tree's leaves, foliage::expand) drawn into a traced preview
// (trace.hpp) with a z-test against the trace's depth, so that wood in front hides them
// and they hide wood behind them.
//
// Contract:
//  * composite() draws `mesh` into `image`, which trace() (or trace_host()) made for
//    `view` along with `depth` (trace.hpp's "Depth"); `frame` is trace_frame() of the
//    same program and view: exactly the trace's camera. A point q lands at pixel
//    coordinates (width / 2 + scale (q - centre).right, height / 2 - scale (q - centre).up)
//    at depth dot(q - centre, forward), the trace's depth measure.
//  * Samples: supersample x supersample per pixel, at (x + (i + 0.5) / s, y + (j + 0.5) / s)
//    (s = 1: the pixel's centre, where its ray went). A sample is covered by a triangle
//    when it lies inside or on its projected edges; depth is interpolated linearly
//    (orthographic). A sample shows the nearest covering triangle whose depth is below the
//    pixel's traced depth (strictly: the trace's surface wins a tie), else the traced
//    pixel. Every sample of a pixel is tested against the one depth of its centre's ray,
//    so along the wood's silhouette a leaf just behind a twig is hidden or shown by
//    whole pixels, as the trace's own silhouette is. Among triangles at the same depth
//    the first in the mesh's order wins.
//  * Shading of a shown sample, the trace's model without shadows: base * (ambient +
//    (1 - ambient) max(0, n.l)) + 255 specular max(0, n.h)^shininess with view's light,
//    ambient, specular and shininess, l and h built from view.light as trace.cpp builds
//    them; n the interpolated vertex normal (TriMesh::normals, one per vertex; else the
//    face normal), normalised and flipped towards the viewer when it faces away
//    (double-sided sheets, as leaf meshes are). base: the interpolated vertex colours
//    (TriMesh::colors, sRGB bytes used as they are, like the trace's base and
//    preview.hpp's render: no gamma transform), else view.base. Leaves cast no shadows
//    and receive none (neither from the wood nor from each other).
//  * A pixel's bytes: the mean of its samples' colours (a traced sample keeps the
//    traced pixel's bytes), rounded as the trace rounds (render_math.inc render_byte). A
//    pixel no triangle shows is left exactly as it was.
//  * Skipped, never an error: triangles with an index out of range or a non-finite
//    vertex, degenerate (zero projected area) triangles, parts outside the image. An
//    empty mesh, or a frame of scale 0, changes nothing.
//  * Layers (optional, impostor atlases): where a pixel shows a triangle, layers->normals
//    (3 floats per pixel, e.g. the trace's normals) gets the normalised mean of its shown
//    samples' normals (as shaded: towards the viewer) and layers->depth (1 float per pixel)
//    the depth of its nearest shown sample; other pixels are left as they were.
//  * Throws std::invalid_argument when image or depth do not have view's width x height
//    (3 bytes, 1 float per pixel), layers that are not its size, or supersample is outside
//    [1, 4].
//  * Deterministic: the same inputs give the same bytes (one thread, triangles in order).
//
// Splats (optional, CompositeOptions::splats; impostor atlases, where a leaf is a pixel or
// less): the mesh's connected components (clusters: a leaf each for foliage::expand's
// meshes) are summarised once (index_splats) and, per view, a cluster whose bounding
// sphere projects to at most splat_px pixels across is drawn as one coverage-weighted
// footprint instead of its triangles, so that the cost grows with the clusters and the
// pixels, not the triangles. The splat:
//  * covers the samples whose centres lie in an ellipse about the cluster's projected
//    centroid (area-weighted): the ellipse of the projected covariance of its surface
//    (plus 1/12 sample^2 along each axis, so that a cluster seen edge-on keeps a width),
//    scaled to the cluster's projected area, estimated as sqrt(A f^T M f) scale^2 (A the
//    area, M = sum of a_i n_i n_i^T over its faces, f the view's forward: exact for a flat
//    cluster, an upper bound of sum a_i |n_i.f| otherwise). So a splat smaller than a
//    sample covers the nearest sample's centre with probability its area over the
//    sample's, as a rasterised leaf of that size would, and a larger one about as many
//    samples as its triangles would, in about their shape;
//  * has the depth of the plane through the centroid with the cluster's normal (clamped
//    to the centroid's depth +- the cluster's radius), its area-weighted mean vertex
//    colour (else view.base) and its area-weighted mean normal (vertex normals, else face
//    normals, each turned to agree with the first face's), normalised and turned towards
//    the viewer, shaded as a triangle's sample is;
//  * takes part in the z-test with the traced depth and the rasterised triangles; among
//    samples at the same depth the first cluster (by its first triangle) wins.
// Clusters above splat_px are rasterised triangle by triangle as above. splats must be
// index_splats(mesh) of this mesh (else std::invalid_argument: a triangle count that
// differs); splat_px <= 0 rasterises everything (the same bytes as without splats).
#pragma once
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "core/trimesh.hpp"
#include "preview/preview.hpp"
#include "preview/trace.hpp"

namespace cambium::preview {

struct CompositeStats {
    size_t triangles = 0;      // drawn (not skipped)
    size_t samples = 0;        // samples showing a triangle at the end
    size_t pixels = 0;         // pixels with at least one such sample
    size_t over_background = 0;  // of those, pixels whose ray found no surface
    size_t splats = 0;         // clusters drawn as splats (their triangles not counted above)
    double ms = 0;
};

struct CompositeLayers {
    std::vector<float>* normals = nullptr;  // 3 per pixel
    std::vector<float>* depth = nullptr;    // 1 per pixel
};

// A mesh's connected components (triangles sharing a vertex index), each summarised for
// splatting (see the contract). Skipped triangles (bad index, non-finite vertex, zero
// area) belong to no cluster.
struct SplatIndex {
    struct Cluster {
        std::array<float, 3> centre{};   // area-weighted centroid
        float radius = 0;                // largest distance of its vertices from centre
        float area = 0;                  // sum of its triangles' areas
        std::array<float, 6> moment{};   // sum a n n^T: xx, yy, zz, xy, xz, yz
        std::array<float, 6> cov{};      // covariance of its surface about centre (area-uniform), same order
        std::array<float, 3> normal{};   // area-weighted normal sum (see the contract), not unit
        std::array<float, 9> ncov{};     // Cov(normal, position) over its surface, row-major
        std::array<float, 3> color{};    // area-weighted mean vertex colour (sRGB bytes)
        uint32_t first = 0, count = 0;   // its triangles: triangles[first .. first + count)
    };
    size_t mesh_triangles = 0;           // the mesh's triangle_count()
    std::vector<Cluster> clusters;       // in the order of their first triangle
    std::vector<uint32_t> triangles;     // the clusters' triangles, ascending in each
};

SplatIndex index_splats(const TriMesh& mesh);

struct CompositeOptions {
    int supersample = 2;
    CompositeStats* stats = nullptr;
    const CompositeLayers* layers = nullptr;
    const SplatIndex* splats = nullptr;  // index_splats(mesh), or none
    double splat_px = 0;                 // largest projected diameter splatted (pixels)
};

void composite(Image& image, const std::vector<float>& depth, const TriMesh& mesh, const TraceFrame& frame,
               const TraceView& view, int supersample = 2, CompositeStats* stats = nullptr,
               const CompositeLayers* layers = nullptr);
void composite(Image& image, const std::vector<float>& depth, const TriMesh& mesh, const TraceFrame& frame,
               const TraceView& view, const CompositeOptions& options);

}  // namespace cambium::preview

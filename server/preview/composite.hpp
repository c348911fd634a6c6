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
#pragma once
#include <cstddef>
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
    double ms = 0;
};

struct CompositeLayers {
    std::vector<float>* normals = nullptr;  // 3 per pixel
    std::vector<float>* depth = nullptr;    // 1 per pixel
};

void composite(Image& image, const std::vector<float>& depth, const TriMesh& mesh, const TraceFrame& frame,
               const TraceView& view, int supersample = 2, CompositeStats* stats = nullptr,
               const CompositeLayers* layers = nullptr);

}  // namespace cambium::preview

// Octahedral impostors (issue 26; docs/impostors.md): a tree drawn from N x N directions
// over the upper hemisphere into atlases of base colour + coverage and normal + depth, by the
// sphere tracer (trace.hpp) with the leaves composited in (composite.hpp).
//
// Contract:
//  * Mapping (hemi-octahedral, as Ryan Brucks' and Godot's octahedral impostors): a point
//    p = (u, v) of the unit square [0, 1]^2 stands for the direction
//        a = 2 p - 1,  x' = (a.x + a.y) / 2,  y' = (a.x - a.y) / 2,  z' = 1 - |x'| - |y'|,
//        d = (x', y', z') / |(x', y', z')|
//    (service frame, z up): the square's centre is the zenith, its border the horizon, its
//    corners (1, 1), (0, 1), (0, 0), (1, 0) the directions +x, -y, -x, +y. The inverse:
//    s = |d.x| + |d.y| + d.z, x' = d.x / s, y' = d.y / s, p = ((x' + y' + 1) / 2,
//    (x' - y' + 1) / 2), for any d with d.z >= 0 (d.z < 0 is clamped to the horizon first).
//  * Grid: view (i, j), i, j in [0, N), is the direction of the grid point p = (i / (N - 1),
//    j / (N - 1)): the grid's corners and edges lie on the horizon, so the views are the
//    vertices of a mesh over the square and a direction between them lies in one of its
//    quads. The three nearest views of a direction d: the quad (floor of p (N - 1)) split
//    along the diagonal from (0, 0) to (1, 1); on the lower triangle (f.x >= f.y for the
//    fraction f) the views (0, 0), (1, 0), (1, 1) with weights 1 - f.x, f.x - f.y, f.y, on
//    the upper one (0, 0), (1, 1), (0, 1) with 1 - f.y, f.x, f.y - f.x (barycentric, summing
//    to 1; the viewer's material, client/web/src/impostor.js, does the same).
//  * Each view is orthographic, looking at the sphere's centre from d, framing the ball of
//    the given radius exactly (margin 0, TraceView::frame_radius): pixels per world unit
//    resolution / (2 radius) in every view; right = (-d.y, d.x, 0) / |.| (at the zenith, +x),
//    up = right x (-d); pixel (x, y) of a view, rows top to bottom, shows the ray through
//    centre + (x + 0.5 - res / 2) / scale right + (res / 2 - y - 0.5) / scale up. In
//    trace.hpp's terms: azimuth atan2(d.x, -d.y), elevation asin(d.z) (azimuth 0 at the
//    zenith).
//  * Atlases: (N res) x (N res) pixels, rows top to bottom; view (i, j) is the tile whose
//    top-left pixel is (i res, j res). color: RGBA, the base colour the previews use (the
//    spec's preview colour for the wood, unlit: the trace's ambient 1, no specular, no
//    shadows; the leaves' vertex colours) and alpha 255 where the tile's pixel shows the
//    tree (its ray hit the wood or its centre a leaf), 0 elsewhere. normal_depth: RGBA, the
//    unit world-space normal n in the frame asked for (glTF y-up by default: (n.x, n.z,
//    -n.y) of the service frame) as round(255 (n + 1) / 2) per channel, and in alpha the
//    depth along the view from the plane through the centre, round(255 (depth + radius) /
//    (2 radius)) clamped to [0, 255]: 0 is radius in front of the centre (towards the
//    viewer), 255 radius behind it. Uncovered pixels: alpha 0 in color; their RGB in both
//    atlases and their depth are the mean of the covered (or already filled) pixels among
//    their 8 neighbours in the same tile, repeated `dilate` times (so that filtering at a
//    silhouette fetches neither black nor a far depth: a twig one texel wide keeps its
//    depth under bilinear filtering), else RGB 0 and depth 255.
//  * Throws std::invalid_argument for views outside [2, 64], a resolution outside [8,
//    1024], or a radius that is not finite and > 0; std::runtime_error when the device fails.
//  * Deterministic: the same program, leaves and parameters give the same bytes on a device.
#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include "compute/runtime.hpp"
#include "core/cancel.hpp"
#include "core/trimesh.hpp"
#include "model/field_program.hpp"
#include "preview/preview.hpp"
#include "preview/trace.hpp"

namespace cambium::preview {

using Dir = std::array<double, 3>;

// The mapping of the contract.
std::array<double, 2> hemi_oct_encode(const Dir& d);
Dir hemi_oct_decode(const std::array<double, 2>& p);
Dir impostor_view_direction(int i, int j, int views);
// The view whose direction is nearest d (the nearest grid point of hemi_oct_encode(d)).
std::array<int, 2> impostor_nearest_view(const Dir& d, int views);
struct ImpostorBlend {
    std::array<std::array<int, 2>, 3> view;  // (i, j) of the three views
    std::array<double, 3> weight;            // barycentric, >= 0, sum 1
};
ImpostorBlend impostor_blend(const Dir& d, int views);
// The TraceView of view (i, j) (azimuth, elevation and the sphere framing of the contract).
TraceView impostor_trace_view(int i, int j, int views, int resolution, const Dir& centre, double radius);
// right and up of a view from d (the contract's).
void impostor_view_frame(const Dir& d, Dir& right, Dir& up);

struct ImpostorParams {
    int views = 8, resolution = 128;
    Rgb base{182, 164, 144};  // the wood's colour
    int dilate = 2;
    // cells of the one grid every view walks (TraceView::grid_cells; built once): a view's
    // pixels are few, so the trace's automatic grid (cells of 6 pixels) would be coarse and
    // its rows long (docs/performance.md has the sweep)
    int grid_cells = 64;
    bool y_up = true;         // normals in the glTF y-up frame (else the service's z-up)
    // leaves (the mesh's connected components) whose bounding sphere projects to at most
    // this many pixels across are drawn as one coverage-weighted splat each, the others
    // triangle by triangle (composite.hpp); 0 rasterises every leaf
    double splat_px = 4.0;
};

struct ImpostorAtlas {
    int views = 0, resolution = 0, size = 0;  // size = views * resolution
    Dir centre{};                              // service frame (z up)
    double radius = 0;
    std::vector<uint8_t> color, normal_depth;  // RGBA, size x size
    double coverage = 0;                       // covered fraction of all atlas pixels
    TraceStats trace;                          // summed over the views (index_ms, kernel_ms too)
    double composite_ms = 0, assemble_ms = 0;  // summed over the views (run on the host's threads)
    double splat_index_ms = 0;                 // index_splats of the leaves (once)
    uint64_t rays_traced = 0;                  // of trace.rays, those traced (rays_over_cells)
    size_t leaf_splats = 0, leaf_triangles = 0;  // summed over the views: splats, triangles rasterised
};

// The ball framing a program and leaves: the corners of the cells of a 64-cell trace grid
// (build_trace_index) that can hold the surface, and the leaves' vertices; the centre of
// their box, the radius their largest distance from it (so every view holds the whole
// tree). false when there are none.
bool impostor_sphere(const model::FieldProgram& prog, const TriMesh& leaves, Dir& centre, double& radius);

// The atlases of the contract, traced on rt's device (one grid, TraceIndex, for all views),
// the leaves composited on up to 16 host threads; `cancelled` is polled between views.
ImpostorAtlas render_impostor(const compute::Runtime& rt, const model::FieldProgram& prog, const TriMesh& leaves,
                              const Dir& centre, double radius, const ImpostorParams& params,
                              const CancelCheck& cancelled = {});

// The atlas at half its views' resolution (a mip of every tile, for a viewer far enough
// that one texel of the coarser atlas is still at most a pixel: twice the distance). Each
// texel of the result is the 2 x 2 block of its tile: color's alpha the block's mean
// (rounded; a viewer's 0.5 threshold keeps a texel at least half covered), RGB the mean
// of the covered texels (of all four where none is: the dilated values), normal_depth's
// normal the normalized mean of the covered normals (encoded as above) and its depth their
// mean (likewise all four where none is covered). coverage is recounted (alpha >= 128);
// trace and timings are not carried over. Throws std::invalid_argument for an odd or
// below-2 resolution.
ImpostorAtlas halve_atlas(const ImpostorAtlas& a);

// How the atlases and their mips are written (encode_png_rgba): zlib level 6 with Z_RLE
// over Paeth-filtered rows. bench_impostor --png-sweep, the white oak's 8 PNGs on one
// thread: 3.3x faster than encode_png's adaptive filters with the default strategy, 3.7%
// more bytes (docs/impostors.md).
inline const PngOptions kImpostorPng{6, 3, 4};

}  // namespace cambium::preview

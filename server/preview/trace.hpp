// Preview by ray marching: a PNG-ready picture of a tree's implicit surface straight from
// its field program, sphere-traced in an OpenCL kernel (kernels/render.cl), without
// meshing it first.
//
// Contract:
//  * trace() renders `prog` as seen from `view` on the runtime's device; trace_host() runs
//    the same per-ray math (kernels/render_math.inc) in C++ on the calling thread: the
//    reference the device is tested against (slow; for small images). Both build the same
//    grid index (TraceIndex) first. Pixels agree up to float rounding (the device takes
//    eight samples as one float8, possibly fused differently), which can move a ray
//    that grazes the silhouette from hit to miss (on PoCL here the images have come out
//    identical at test sizes; at 512 x 512 a few dozen bytes differ).
//  * Camera: as preview::View (preview.hpp): looking at the centre of the framed box from
//    direction (azimuth, elevation), z up, orthographic; the 8 corners of the box (the
//    union of the terms' boxes, which holds the whole surface, or frame_lo/frame_hi when
//    use_frame is set) fill the image less `margin` on each side. Image::scale gives the
//    pixels per world unit. Every ray passes through a pixel's centre.
//  * Surface: where the program's output (kernels/field.h) is 0, found as the first
//    sign change along the ray. The march cannot step over the surface except where it
//    is thinner along the ray than the resolution h = min_step_px pixels (see
//    render_math.inc and the step bound in trace.cpp); the hit is the midpoint of a
//    bracket refined to 1.5 h / 81.
//  * Shading: base * (ambient + (1 - ambient) max(0, n.l)) + 255 specular max(0, n.h)^
//    shininess (Blinn), n the unit gradient of the output by central differences, l the
//    light direction in camera space (x right, y up, z towards the viewer), one
//    directional light; with `shadows` a lit hit whose ray towards the light (from 2 h off
//    the surface) meets the surface gets the ambient term only. Background elsewhere. No
//    gamma transform.
//  * Depth (optional: trace(..., depth), trace_host(..., depth)): per pixel, rows top to
//    bottom, the hit's distance along TraceFrame::forward from the plane through
//    TraceFrame::centre, i.e. dot(p - centre, forward) for the hit p (negative in front of
//    the centre), +infinity where the ray found no surface (so a point q of the scene is
//    in front of the surface at its pixel when dot(q - centre, forward) < depth). It is
//    the march's hit: within 1.5 h / 162 of a crossing, and that crossing at most h past
//    the first one along the ray (the march takes a gap of up to h before a grid cell's
//    exit as clear, so a crossing there is found at the next cell's entry). The kernel
//    reports the hit's ray parameter t in float; the host subtracts the rays' start
//    distance behind the centre in double (rounding: a few 1e-7 of t). Device and host
//    depths agree as their pixels do (float rounding; a grazing ray may hit on one and
//    miss on the other).
//  * Normals (optional: trace(..., depth, normals), trace_host(..., depth, normals)): per
//    pixel three floats, the unit normal the shading used (the output's normalised
//    central-difference gradient at the hit, world space; -forward where it vanishes),
//    0, 0, 0 where the ray found no surface. Device and host agree as their pixels do.
//  * Sphere framing (frame_radius > 0 with use_frame): the ball of that radius about the
//    centre of frame_lo/frame_hi fills the image less the margin, whatever the direction, so
//    views from different directions share the scale and the centre (octahedral impostors,
//    preview/impostor.hpp).
//  * An empty program gives a plain background image. Throws std::invalid_argument for an
//    unusable view (width or height outside [1, 4096], non-finite angles, margin outside
//    [0, 0.45), min_step_px outside [0.05, 4], grid_cells outside {0} or [1, 256],
//    non-finite light, shading or frame, frame_radius negative or not finite) and std::runtime_error (with the OpenCL error's
//    name) when the device fails.
//  * The tree's bounds come from model::term_box, so the framing is that of the terms'
//    supports (a BlobTree's Wyvill supports reach past its surface): it always holds the
//    whole tree, with some extra room around a summed program's surface.
//  * Deterministic: the same program and view give the same image on a given device.
#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include "compute/runtime.hpp"
#include "model/field_program.hpp"
#include "preview/preview.hpp"

namespace cambium::preview {

struct TraceView {
    int width = 512, height = 512;
    double azimuth_deg = 30;        // as View
    double elevation_deg = 15;
    double margin = 0.04;           // fraction of width/height left free on each side
    bool use_frame = false;         // frame frame_lo/frame_hi instead of the tree's box
    std::array<float, 3> frame_lo{0, 0, 0}, frame_hi{0, 0, 0};
    double frame_radius = 0;        // > 0 (with use_frame): frame this ball about the box's centre
    Rgb background{255, 255, 255};
    Rgb base{182, 164, 144};
    std::array<float, 3> light{-0.45f, 0.55f, 0.70f};  // towards the light, camera space
    float ambient = 0.22f;
    float specular = 0.12f;
    float shininess = 24;
    bool shadows = true;            // shadow rays towards the light
    double min_step_px = 0.5;       // resolution h of the march, in pixels
    int grid_cells = 0;             // cells along the box's longest side; 0: automatic
};

struct TraceStats {
    uint64_t rays = 0;              // pixels
    uint64_t hits = 0;              // rays that found the surface
    uint64_t steps = 0;             // 8-sample field evaluations over all rays (shadow rays
                                    // included)
    uint64_t capped = 0;            // rays stopped by the per-ray evaluation cap
    size_t cells = 0, rows = 0;     // grid cells, and those that can hold the surface
    size_t entries = 0;             // terms over all rows
    double index_ms = 0;            // building the grid (host)
    double kernel_ms = 0;           // upload, kernel and read back (device), or the host loop
};

// The grid the rays walk (built by both trace functions; exposed for tests).
struct TraceIndex {
    std::array<double, 3> lo{}, hi{};   // the box holding the surface (empty: lo > hi)
    std::array<double, 3> origin{};     // the grid's low corner
    std::array<int, 3> dims{0, 0, 0};
    double cell = 0;
    float band = 0;                      // min-combined: the kernel's clamp
    std::vector<uint32_t> cells;         // per cell (x fastest): its row, or CM_R_EMPTY (bit 31,
                                         // render_math.inc) | the chessboard distance to the
                                         // nearest cell with a row
    std::vector<uint32_t> begin, list;   // CSR over rows (row 0 empty), slot indices
    std::vector<float> lip;              // per row: bound on |grad output| (trace.cpp)
    int grid_cells = 0;                  // as asked (0: automatic)
    double pixel = 0;                    // the pixel size it was built for
};
// grid_cells: cells along the box's longest side (0: cells of about 6 pixels, at most 128);
// pixel: the world size of a pixel.
TraceIndex build_trace_index(const model::FieldProgram& prog, int grid_cells, double pixel);

// The camera of a view (for projecting points into the image, as tests do): a point q
// lands at pixel coordinates (width / 2 + scale (q - centre).right,
// height / 2 - scale (q - centre).up), pixel (x, y) covering [x, x + 1) x [y, y + 1).
struct TraceFrame {
    std::array<double, 3> centre{}, right{}, up{}, forward{};
    double scale = 0;  // pixels per world unit; 0 for an empty program without a frame
};
TraceFrame trace_frame(const model::FieldProgram& prog, const TraceView& view);

// The box the default framing frames: the union of the terms' boxes (model::term_box,
// band 0); false (and lo > hi) for an empty program. A caller that draws more than the
// program (preview/composite.hpp's leaves) frames the union of this box and its own with
// use_frame.
bool trace_box(const model::FieldProgram& prog, std::array<double, 3>& lo, std::array<double, 3>& hi);

// Throws std::invalid_argument as the contract says.
void validate_trace_view(const TraceView& view);

// depth: when given, resized to width * height and filled as the contract's "Depth" says;
// normals: when given, resized to 3 * width * height, as "Normals" says. index: when given,
// the grid to walk instead of building one (views that share the pixel size, as an
// impostor's do): build_trace_index(prog, view.grid_cells, 1 / trace_frame(prog,
// view).scale) of this program; std::invalid_argument when its grid_cells or pixel differ
// from the view's. The picture is the same as without it.
// rays: when given (with index), only these pixels (y * width + x, each below width *
// height, else std::invalid_argument) are traced; the others are misses (the background,
// an infinite depth, a zero normal) and count as rays of no evaluation in stats. With
// rays_over_cells(index, ...) of the view the picture is the same as without.
Image trace(const compute::Runtime& rt, const model::FieldProgram& prog, const TraceView& view,
            TraceStats* stats = nullptr, std::vector<float>* depth = nullptr, std::vector<float>* normals = nullptr,
            const TraceIndex* index = nullptr, const std::vector<uint32_t>* rays = nullptr);

// The pixels (y * width + x, ascending) of a view on `frame` whose ray can meet a cell of
// `index` that has a row: the ray only evaluates the field, so only finds the surface, in
// such a cell. Conservative: every pixel whose centre lies within half a pixel of the
// square bounding the projection of such a cell's circumscribed ball.
std::vector<uint32_t> rays_over_cells(const TraceIndex& index, const TraceFrame& frame, int width, int height);
Image trace_host(const model::FieldProgram& prog, const TraceView& view, TraceStats* stats = nullptr,
                 std::vector<float>* depth = nullptr, std::vector<float>* normals = nullptr,
                 const TraceIndex* index = nullptr);

}  // namespace cambium::preview

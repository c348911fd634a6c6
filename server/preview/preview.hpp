// Preview: a CPU z-buffer rasteriser for TriMesh, a PNG encoder and image layout helpers,
// for documentation pictures, tests and thumbnails (no GPU, no window system).
//
// Contract:
//  * render() never throws for caller data: an empty mesh, a mesh without normals (face
//    normals are used), degenerate triangles, NaN vertices (their triangles are skipped)
//    and out-of-range indices (skipped) all give an image; an empty mesh gives a plain
//    background image. It throws std::invalid_argument only for an unusable View
//    (width or height outside [1, 16384], supersample outside [1, 4]).
//  * The camera looks at the centre of the framed points from direction (azimuth,
//    elevation), z up: azimuth 0 puts the camera on the -y side looking towards +y with +x
//    to the right of the picture; azimuth 90 puts it on the +x side. Elevation > 0 looks
//    down. The framing is tight: the projected mesh vertices (or the 8 corners of
//    View::frame_lo/frame_hi when use_frame is set) fill the image less `margin` on each
//    side, keeping the aspect ratio (the shorter direction is centred).
//  * Orthographic: `pixels_per_unit()` of the returned Image tells the scale, so areas
//    measured in pixels convert to world units.
//  * Shading per sample: base * (ambient + (1 - ambient) * max(0, n.l)) + specular *
//    max(0, n.h)^shininess (Blinn), with n the perspective-correct interpolation of the
//    vertex normals, l the light direction given in camera space (x right, y up, z towards
//    the viewer). Samples are averaged over supersample x supersample per pixel.
//    Triangles facing away (counter-clockwise seen from outside is the front) are culled
//    when cull_back_faces is set; otherwise they are drawn with their normal flipped.
//  * Texture (optional): when View::texture is set and the mesh has one uv pair per vertex
//    (TriMesh::texcoords), `base` above is replaced per sample by texture(u, v), with (u, v)
//    the perspective-correct interpolation of the vertex texcoords. With texture_wrap_u, u
//    is taken as periodic with period 1 (the angle around a branch): a triangle whose u
//    values span more than 0.5 has its u values below 0.5 moved up by 1 before the
//    interpolation, so it does not run backwards through the whole range across the seam;
//    the texture is then called with u in [0, 2). Without texcoords (or with the wrong
//    count) `base` is used, as when no texture is set.
//  * Deterministic: the same mesh and View give the same bytes for any thread count
//    (given a texture function that depends only on its arguments).
//  * Image pixels are 8-bit RGB, rows top to bottom, no colour management (values are
//    written as sRGB without a gamma transform of the shading).
#pragma once
#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "core/trimesh.hpp"

namespace cambium::preview {

struct Rgb {
    uint8_t r = 0, g = 0, b = 0;
    bool operator==(const Rgb& o) const { return r == o.r && g == o.g && b == o.b; }
    bool operator!=(const Rgb& o) const { return !(*this == o); }
};

enum class Projection { orthographic, perspective };

struct View {
    double azimuth_deg = 30;        // camera position around the z axis (see contract)
    double elevation_deg = 15;      // camera height angle, degrees above the horizon
    int width = 1024, height = 1024;
    Rgb background{255, 255, 255};
    Rgb base{182, 164, 144};        // surface colour (light grey-brown bark)
    Projection projection = Projection::orthographic;
    double fov_deg = 30;            // perspective: full vertical field of view
    double margin = 0.04;           // fraction of width/height left free on each side
    bool use_frame = false;         // frame frame_lo/frame_hi instead of the mesh vertices
    std::array<float, 3> frame_lo{0, 0, 0}, frame_hi{0, 0, 0};
    std::array<float, 3> light{-0.45f, 0.55f, 0.70f};  // towards the light, camera space
    float ambient = 0.22f;          // fraction of base colour where the light does not reach
    float specular = 0.12f;         // Blinn highlight strength (0 = off)
    float shininess = 24;
    int supersample = 2;            // samples per pixel along each axis (1..4)
    bool cull_back_faces = true;
    int threads = 0;                // 0 = std::thread::hardware_concurrency()
    // Surface colour from the mesh's texture coordinates (see contract); empty: `base`.
    // Called concurrently from the render threads.
    std::function<Rgb(double u, double v)> texture;
    bool texture_wrap_u = true;     // u periodic with period 1 (see contract)
    bool vertex_colors = true;      // without a texture: `base` replaced by the interpolated
                                    // TriMesh::colors when the mesh has one per vertex
    bool texture_times_colors = false;  // with a texture and one colour per vertex: the texture
                                        // times the interpolated colours / 255 (as glTF's
                                        // COLOR_0 multiplies the base colour texture)
};

struct Image {
    int width = 0, height = 0;
    std::vector<uint8_t> rgb;       // 3 * width * height, rows top to bottom
    double scale = 0;               // orthographic: pixels per world unit; perspective: 0
    double pixels_per_unit() const { return scale; }

    Image() = default;
    Image(int w, int h, Rgb fill);
    Rgb at(int x, int y) const;
    void set(int x, int y, Rgb c);
};

// Renders the mesh as seen from `view`. See the contract above.
Image render(const TriMesh& mesh, const View& view);

// PNG bytes (8-bit RGB, colour type 2, non-interlaced; IHDR, one IDAT, IEND), zlib
// deflate with per-row adaptive filters. Throws std::invalid_argument for an image with
// zero or negative size or a pixel buffer of the wrong length.
std::vector<uint8_t> encode_png(const Image& image);

// The same for 8-bit RGBA pixels (colour type 6; rgba: 4 * width * height bytes, rows top
// to bottom, straight alpha), e.g. impostor atlases. Throws as encode_png does.
std::vector<uint8_t> encode_png_rgba(int width, int height, const std::vector<uint8_t>& rgba);

// How encode_png_rgba's overload below filters and deflates: zlib's level (0-9) and
// strategy (0 Z_DEFAULT_STRATEGY, 1 Z_FILTERED, 2 Z_HUFFMAN_ONLY, 3 Z_RLE), and the rows'
// filter (-1: per row the one of the five with the smallest sum of |signed residual|, as
// encode_png; 0-4: that filter on every row). The defaults are encode_png's bytes.
struct PngOptions {
    int level = 6;
    int strategy = 0;
    int filter = -1;
};
// Throws as encode_png_rgba does, and std::invalid_argument for options outside those ranges.
std::vector<uint8_t> encode_png_rgba(int width, int height, const std::vector<uint8_t>& rgba, const PngOptions& options);

// Writes encode_png(image) to `path`; throws std::runtime_error when it cannot.
void save_png(const std::string& path, const Image& image);

// Lays images left to right with `gap` pixels of `background` between them (no caption,
// no outer border), each centred vertically in the tallest one's height. No images: a
// 1x1 background image.
Image side_by_side(const std::vector<Image>& images, int gap = 16, Rgb background = {255, 255, 255});

}  // namespace cambium::preview

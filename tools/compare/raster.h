// Offscreen CPU rasterizer for the fidelity metric (`citylod compare`).
//
// Perspective camera, z-buffer (1/z interpolated linearly in screen space, pixel centres sampled),
// near-plane clipping, perspective-correct UVs, trilinear texture filtering on box-filtered mip
// pyramids (the footprint of a pixel is taken from the UV change to its right and lower
// neighbours, so a minified view averages the texels a pixel covers instead of aliasing), unlit
// (the photogrammetry textures hold the lighting), both faces drawn. Two passes: a visibility
// buffer (nearest triangle per pixel), then shading. Rows are split in bands rasterized in
// parallel (TBB); every pixel belongs to one band and triangles are visited in scene order with
// a strict depth test, so the image is the same for any thread count.
#pragma once

#include <array>
#include <cstdint>
#include <limits>
#include <vector>

#include "engine/core/mat4.h"
#include "engine/core/mesh.h"

namespace citylod::compare {

/// One texture as a mip pyramid of RGBA8 levels (level 0 = full size, each next level half the
/// size rounded down, at least 1, a 2x2 box filter of the previous one, edge texels clamped).
struct MipTexture {
  std::vector<int> width, height;
  std::vector<std::vector<std::uint8_t>> levels;
  bool empty() const { return levels.empty(); }
};

/// Builds the pyramid of an RGBA8 image (`rgba` is width*height*4 bytes).
MipTexture buildMips(const std::uint8_t* rgba, int width, int height);

/// A group of triangles culled together (one content file or one input tile).
struct SceneChunk {
  std::vector<float> positions;        ///< 3 per vertex, metres, scene frame minus Scene::origin
  std::vector<float> uvs;              ///< 2 per vertex (glTF: v down), or empty
  std::vector<std::uint32_t> indices;  ///< 3 per triangle
  std::vector<std::uint32_t> faceTexture;  ///< per triangle: index into Scene::textures or kNoTexture
  std::array<float, 3> bmin{}, bmax{};     ///< bounds of the positions
};

/// What a render draws: chunks and their decoded textures in one frame.
struct Scene {
  std::array<double, 3> origin{};  ///< subtracted from every position (keeps floats precise)
  std::vector<SceneChunk> chunks;
  std::vector<MipTexture> textures;
  std::size_t triangles() const;
  Box3 bounds() const;  ///< in the scene frame (origin added back)
};

/// Appends `mesh` (positions mapped by `frameFromMesh`) as one chunk; its textures are decoded
/// (JPEG/PNG/WebP through OpenCV) and get mip pyramids. A texture that does not decode becomes
/// "no texture" (drawn mid grey) and is counted in the return value (0 when all decoded).
std::size_t addMesh(Scene& scene, const Mesh& mesh, const Mat4& frameFromMesh);

/// A pinhole camera in the scene frame. fovY is the full vertical field of view.
struct Camera {
  std::array<double, 3> eye{}, target{}, up{0, 0, 1};
  double fovYRadians = 1.0471975511965976;  ///< 60 degrees
  int width = 512, height = 512;            ///< pixels
  double nearPlane = 0.1;                   ///< metres in front of the eye; closer geometry is clipped
};

/// RGB colour (8 bits) and coverage per pixel, row-major, row 0 at the top.
struct Render {
  int width = 0, height = 0;
  std::vector<std::uint8_t> rgb;      ///< 3 per pixel; 0 where not covered
  std::vector<std::uint8_t> covered;  ///< 1 where a triangle was drawn
  std::size_t coveredCount() const;
};

/// Colour of faces without texture.
constexpr std::uint8_t kUntexturedGrey = 128;

/// Renders `scene` seen from `camera`; with `chunkMask` (one entry per chunk), only the chunks
/// whose entry is non-zero.
Render render(const Scene& scene, const Camera& camera, const std::vector<std::uint8_t>* chunkMask = nullptr);

/// render() at n x n samples per pixel (a camera of n times the size, so the mip level drops by
/// log2 n), box-filtered down: a pixel is covered when more than half its samples are, and takes
/// the mean of its covered samples. n = 1 is render(). Supersampling keeps the texture's
/// mip pyramid from deciding the colour: mip levels of a chart-soup atlas average charts with
/// their neighbours and the padding, which the surface does not show.
Render renderSupersampled(const Scene& scene, const Camera& camera, int n,
                          const std::vector<std::uint8_t>* chunkMask = nullptr);

}  // namespace citylod::compare

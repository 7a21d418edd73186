// Queries on a textured mesh shared by the bake and the fidelity metric: closest point and
// rays (Embree 3 BVH over the triangles, float coordinates relative to the mesh centre), and
// bilinear colour lookup in the mesh's decoded textures.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "engine/core/diagnostics.h"
#include "engine/core/mesh.h"

namespace citylod::retex {

/// A point on the indexed mesh: face and barycentrics (point = (1-b1-b2) p0 + b1 p1 + b2 p2).
struct SurfaceHit {
  std::uint32_t face = kNoTexture;  ///< kNoTexture when nothing was found
  double b1 = 0, b2 = 0;
  double distance = 0;  ///< metres from the query point
  double t = 0;         ///< ray(): the hit's ray parameter (a float value), for a later ray's tfar
  bool found() const { return face != kNoTexture; }
};

/// BVH over `mesh`'s triangles. The mesh must outlive the index. Queries are thread-safe.
class SurfaceIndex {
 public:
  explicit SurfaceIndex(const Mesh& mesh);
  ~SurfaceIndex();
  SurfaceIndex(const SurfaceIndex&) = delete;
  SurfaceIndex& operator=(const SurfaceIndex&) = delete;

  /// Closest point of the mesh to `p` within `maxDistance` metres.
  SurfaceHit closest(const std::array<double, 3>& p, double maxDistance) const;
  /// closest() among the faces f with tags[f] == tag only (`tags`: one entry per triangle).
  /// Keep maxDistance finite: faces of other tags do not shrink the search.
  SurfaceHit closestTagged(const std::array<double, 3>& p, double maxDistance, const std::uint32_t* tags,
                           std::uint32_t tag) const;
  /// A face of the mesh closer than `limit` metres to `p` (strictly; the distance as closest()
  /// computes it), the first one found, or kNoTexture when there is none. Cheaper than closest().
  std::uint32_t anyWithin(const std::array<double, 3>& p, double limit) const;
  /// The distance from p to face f, computed as closest() computes it for that face.
  double distanceToFace(const std::array<double, 3>& p, std::uint32_t f) const;
  /// Nearest hit of the ray org + t*dir, t in [0, tfar] (dir need not be unit; t in its units).
  SurfaceHit ray(const std::array<double, 3>& org, const std::array<double, 3>& dir, double tfar) const;
  bool ok() const { return scene_ != nullptr; }
  const std::string& error() const { return error_; }

 private:
  const Mesh& mesh_;
  std::array<double, 3> centre_{0, 0, 0};
  void* device_ = nullptr;
  void* scene_ = nullptr;
  std::string error_;
};

/// The mesh's textures decoded once (BGR 8-bit), with bilinear lookup by face + barycentrics.
class TextureSampler {
 public:
  /// Decodes every texture; failures become errors in `diagnostics` (those faces sample black).
  /// fillPadding: texels farther than 1 texel from every face of the mesh (the padding
  /// between charts) are refilled by push-pull from the chart texels, so bilinear lookups
  /// at chart borders do not pull in the padding colour.
  /// keepRadius: texels whose centre lies within this many texels of a face are kept.
  TextureSampler(const Mesh& mesh, Diagnostics& diagnostics, bool fillPadding = false,
                 double keepRadius = 0.7071);
  /// RGB 0..255 of the mesh at a surface point; false when the face has no texture.
  bool sample(std::uint32_t face, double b1, double b2, std::array<float, 3>& rgb) const;
  /// Area-filtered colour at a surface point, for a texel of a coarser atlas whose sides are
  /// the 3D vectors ex and ey: the two are projected onto the face's plane and mapped through
  /// its UVs to the texel's footprint in the source texture (a parallelogram), and the colour is
  /// the mean of n x n bilinear lookups spread evenly over it, n = its longer side in source
  /// texels rounded (1 = one bilinear lookup at the point, as sample()), at most maxTaps; a
  /// footprint longer than 2 maxTaps texels (grazing faces) is shrunk to that. Without this a
  /// texel at half the source density takes one bilinear tap (a 2-texel tent) and aliases.
  /// Returns false when the face has no texture.
  bool sampleFootprint(std::uint32_t face, double b1, double b2, const std::array<double, 3>& ex,
                       const std::array<double, 3>& ey, int maxTaps, std::array<float, 3>& rgb) const;
  /// Bilinear lookup at glTF UV (u right, v down, 0..1) in texture t, clamped at the edges.
  void sampleUv(std::uint32_t t, double u, double v, std::array<float, 3>& rgb) const;
  const std::vector<cv::Mat>& images() const { return images_; }
  /// Texels of texture t that fillPadding replaced (0 without fillPadding).
  std::size_t filledTexels(std::uint32_t t) const { return t < filled_.size() ? filled_[t] : 0; }

 private:
  const Mesh& mesh_;
  std::vector<cv::Mat> images_;
  std::vector<std::size_t> filled_;
};

/// Fills texels of weight 0 (rgb: 3 floats per texel, w: 0..1 per texel, W x H) by pull-push
/// over a mip pyramid (premultiplied colour + weight; bilinear push). Sets every weight to 1.
void pushPull(std::vector<float>& rgb, std::vector<float>& w, int W, int H);

/// cv::saturate_cast<std::uint8_t>(std::lround(x)) for every float x (half away from zero,
/// clamped to 0..255; NaN gives 0), without the libm call.
inline std::uint8_t roundToByte(float x) {
  if (!(x >= 0.5f)) return 0;  // lround <= 0 (and NaN: LONG_MIN) saturate to 0
  if (x >= 254.5f) return 255;
  const int i = int(x);  // truncation; x - i is exact here
  return std::uint8_t(i + (x - float(i) >= 0.5f ? 1 : 0));
}

/// Classifies points against a 2D triangle (texel coordinates) for coverage masks: +1 surely
/// inside it (distance 0), -1 surely farther than `radius` from it, 0 near its border (take the
/// exact closestOnTriangle test). Thin or degenerate triangles: always 0.
class EdgeBand {
 public:
  EdgeBand(const double P[3][3], double radius);
  int classify(double x, double y) const {
    if (!valid_) return 0;
    bool inside = true;
    for (int i = 0; i < 3; ++i) {
      const double e = nx_[i] * x + ny_[i] * y + c_[i];
      if (e < out_) return -1;
      inside = inside && e > in_;
    }
    return inside ? 1 : 0;
  }
  /// On the row of points (x, y), x in [lo, hi]: narrows [lo, hi] to the points not surely
  /// farther than `radius` (band = true; classify() > -1) or to those surely inside (band =
  /// false; classify() == 1), rounding outwards (band) or inwards (inside) so that the points
  /// cut off really are outside the band (inside). false when nothing is left. Not valid(): no change.
  bool narrow(double y, double& lo, double& hi, bool band) const {
    if (!valid_) return true;
    constexpr double kEps = 1e-7;
    const double t = band ? out_ : in_;
    for (int i = 0; i < 3; ++i) {
      const double k = ny_[i] * y + c_[i];  // e(x) = nx x + k >= t (band) or > t (inside)
      if (nx_[i] > 0) {
        const double x = (t - k) / nx_[i];
        lo = std::max(lo, band ? x - kEps : x + kEps);
      } else if (nx_[i] < 0) {
        const double x = (t - k) / nx_[i];
        hi = std::min(hi, band ? x + kEps : x - kEps);
      } else if (band ? k < t - kEps : !(k > t + kEps)) {
        return false;
      }
    }
    return lo <= hi;
  }
  bool valid() const { return valid_; }

 private:
  double nx_[3] = {0, 0, 0}, ny_[3] = {0, 0, 0}, c_[3] = {0, 0, 0};
  double in_ = 0, out_ = 0;
  bool valid_ = false;
};

/// Closest point to p on triangle abc (Ericson, Real-Time Collision Detection 5.1.5);
/// returns barycentrics (b1, b2) of b and c.
std::array<double, 2> closestOnTriangle(const double* p, const double* a, const double* b, const double* c);

}  // namespace citylod::retex

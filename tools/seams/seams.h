// `citylod seams INPUT [--against ORIGINAL]`: the seam colour report of issue 5.
//
// For every border between adjacent tiles (geometric: sample pairs of coinciding surface points,
// see stages/colour) the CIEDE2000 colour difference between the two sides: mean, p95 and max per
// border and over all samples, and the worst borders. With `against`, per tile the SSIM of the
// high-pass L* image of each texture (original vs this input, matched by tile name and texture
// index): how much interior detail a balancing kept. Works on anything planInput reads, our own
// 3D Tiles output included.
#pragma once

#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "engine/core/diagnostics.h"
#include "engine/core/mesh.h"
#include "stages/colour/colour.h"

namespace citylod::seams {

struct SeamsOptions {
  /// Sampling of the metric: other points along boundary edges (1/8, 3/8, 5/8, 7/8) than balancing uses (tenths),
  /// so that a balancer is not graded on the exact points it fitted.
  colour::BorderOptions border = [] {
    colour::BorderOptions o;
    o.edgeFractions = {0.125f, 0.375f, 0.625f, 0.875f};
    return o;
  }();
  std::size_t minSamples = 4;    ///< borders with fewer sample pairs are not reported
  std::size_t worstBorders = 10; ///< how many worst borders the report lists
  double highPassSigma = 3.0;    ///< texels: the high-pass image is L* minus its Gaussian blur of this sigma
  std::size_t cacheTiles = 16;   ///< decoded tiles held at once while sampling borders
};

/// A set of tiles to measure: names (unique) and a reader. Reading twice must give the same mesh.
struct TileSet {
  std::vector<std::string> names;
  std::function<Mesh(std::uint32_t)> read;
};

/// Opens any input planInput reads (OSGB, OBJ, PLY, 3D Tiles). Errors go to `diagnostics`.
TileSet openTiles(const std::string& path, Diagnostics& diagnostics);

struct BorderStat {
  std::string a, b;  ///< tile names
  std::size_t samples = 0;
  double mean = 0, p95 = 0, max = 0;  ///< CIEDE2000
};

struct TileDetail {
  std::string name;
  std::size_t textures = 0;  ///< textures compared
  double ssim = 1;           ///< mean high-pass SSIM over the compared textures' covered texels
};

struct SeamReport {
  std::size_t tiles = 0;
  std::size_t samples = 0;
  double mean = 0, p95 = 0, max = 0;  ///< over all border samples
  std::vector<BorderStat> borders;    ///< sorted by tile names
  std::vector<TileDetail> detail;     ///< with `against` only
  double detailMean = 1, detailMin = 1;
  Diagnostics diagnostics;

  nlohmann::json toJson(std::size_t worstBorders = 10) const;
  std::string toText(std::size_t worstBorders = 10) const;
};

/// Measures `input`; with `against` (may be null) also the interior detail kept per tile.
SeamReport measureSeams(const TileSet& input, const TileSet* against, const SeamsOptions& options = {});

/// High-pass SSIM of two encodings of the same texture, averaged over texels that `coverage`'s
/// triangles with texture `textureIndex` cover (all texels when coverage is null). -1 when the
/// sizes differ or either does not decode.
double highPassSsim(const Texture& original, const Texture& changed, double sigma, const Mesh* coverage = nullptr,
                    std::uint32_t textureIndex = 0);

/// A before/after picture of one border: both tiles' textured surfaces around the border, seen
/// along the mean surface normal there (orthographic, z-buffered, bilinear texture reads), the
/// input on the left, the balanced tiles on the right.
struct PictureOptions {
  std::string a, b;        ///< tile names of the border; empty: the largest seam (mean ΔE x samples)
  int size = 400;          ///< pixels per panel (square)
  double radius = 0;       ///< metres: half the side of the window; 0 = a third of the border's length
  int jpegQuality = 88;
  colour::ColourOptions colour;  ///< the balancing (in memory, over all tiles of the input)
};
struct PictureResult {
  std::string a, b;
  double seamBefore = 0, seamAfter = 0;  ///< mean ΔE2000 of that border (metric sampling)
  std::vector<std::uint8_t> jpeg;
  Diagnostics diagnostics;
};
/// Balances `input` in memory (collectBorders, solveGraph, balanceTile on the border's two tiles)
/// and renders the picture. Errors (no border, unknown tile) in `diagnostics`, jpeg empty.
PictureResult borderPicture(const TileSet& input, const PictureOptions& options, const SeamsOptions& metric = {});

/// The CLI entry: JSON report, text report and exit code (0 ok, 1 input unusable).
struct SeamsResult {
  nlohmann::json json;
  std::string text;
  int exitCode = 0;
};
SeamsResult runSeams(const std::string& input, const std::string& against, const SeamsOptions& options = {});

}  // namespace citylod::seams

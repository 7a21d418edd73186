// Synthetic textured city: a deterministic stand-in for a ContextCapture OBJ production, for
// tests and benchmarks of any size.
//
// Writes the layout the OBJ reader (stages/ingest/obj) reads:
//   <outDir>/metadata.xml                                  <SRS> and <SRSOrigin>0,0,0</SRSOrigin>
//   <outDir>/Data/Tile_+XXX_+YYY/Tile_+XXX_+YYY.obj        triangles, v/vt (v up, OBJ convention)
//   <outDir>/Data/Tile_+XXX_+YYY/Tile_+XXX_+YYY.mtl        one material, map_Kd the atlas
//   <outDir>/Data/Tile_+XXX_+YYY/Tile_+XXX_+YYY_0.jpg      the tile's texture atlas
//
// Tile (i, j) covers [i*tileSize, (i+1)*tileSize] x [j*tileSize, (j+1)*tileSize] (metres, Z up,
// dataset frame = ENU at the SRS origin). Each tile holds
//  - ground: a height-field grid of groundCells x groundCells cells (2 triangles each), cut
//    exactly at the tile planes; border vertices are bit-identical to the neighbour's (the
//    grid coordinate and the height depend only on the global grid index and the seed);
//    2x2 UV charts, so the ground has UV seams; a street grid painted along lot borders,
//    continuous across tiles;
//  - buildingsPerTile buildings, one per lot of a k x k lot grid (k = ceil(sqrt(n))), strictly
//    inside the tile: boxes with flat roofs (possibly rotated), gable-roofed houses and
//    hexagonal/octagonal towers; every wall and roof face is its own UV chart (façades with
//    windows, roof textures), shelf-packed into the tile's atlas with a 2-pixel gutter.
//
// Deterministic: the same options give byte-identical files (own PRNG and noise, no clocks,
// fixed JPEG quality), whatever `threads` is. Streamed tile by tile: each worker builds one
// tile's mesh and atlas, writes its files and frees them, so memory is `threads` tiles
// (about 3 x textureSize^2 + 120 bytes per triangle each) whatever the city's size; a
// 64 x 64 city of 2048^2 atlases and ~100k triangles per tile is 4096 such steps.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "engine/core/diagnostics.h"

namespace citylod {

struct SynthOptions {
  int tilesX = 2;               ///< tiles along x (east), 1..999; default 2
  int tilesY = 2;               ///< tiles along y (north), 1..999; default 2
  double tileSize = 100;        ///< tile side, metres (> 0); default 100
  int groundCells = 64;         ///< ground grid cells per tile side, 1..2048; default 64 (8,192 triangles)
  int textureSize = 1024;       ///< atlas side, pixels, 64..16384; default 1024
  int buildingsPerTile = 6;     ///< buildings per tile, 0..256; default 6
  std::uint32_t seed = 1;       ///< PRNG seed; the same seed gives byte-identical files; default 1
  double colourDrift = 0;       ///< 0..1: per-tile, per-channel gain drawn from [1-d/2, 1+d/2]; 0 = none; default 0
  std::string srs = "ENU:22.5,113.38";  ///< written to metadata.xml <SRS> (origin 0,0,0); default ENU:22.5,113.38
  int jpegQuality = 90;         ///< JPEG quality of the atlases, 1..100; default 90
  int threads = 0;              ///< tiles generated at once, 0..256; 0 = all cores; the files do not depend on it; default 0
};

/// What one generated tile holds (for tests: the expected counts and the applied colour gain).
struct SynthTileInfo {
  std::string name;                      ///< "Tile_+000_+001"
  int ix = 0, iy = 0;                    ///< grid column (east) and row (north)
  std::uint64_t groundTriangles = 0;     ///< 2 * groundCells^2
  std::uint64_t buildingTriangles = 0;   ///< walls and roofs
  int buildings = 0;                     ///< buildings placed (= buildingsPerTile)
  std::array<double, 3> gain{1, 1, 1};   ///< colour gain applied to the atlas, R, G, B
};

struct SynthStats {
  std::vector<SynthTileInfo> tiles;  ///< in writing order (row-major, y outer)
  std::uint64_t triangles = 0;       ///< over all tiles
};

/// Writes the synthetic city into `outDir` (created if missing; existing files are
/// overwritten). Invalid options and I/O failures become errors; nothing is thrown.
/// `stats`, when given, receives what was written.
Diagnostics synthesizeCity(const std::string& outDir, const SynthOptions& options, SynthStats* stats = nullptr);

/// ContextCapture tile name of grid cell (ix, iy): "Tile_+000_+012".
std::string synthTileName(int ix, int iy);

/// Ground height (metres) of the synthetic terrain at (x, y) for `seed`: smooth value noise,
/// about ±3 m. The ground mesh samples it at its grid vertices.
double synthGroundHeight(double x, double y, std::uint32_t seed);

}  // namespace citylod

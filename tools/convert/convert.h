// `citylod convert`: a ContextCapture OSGB production's own LOD pyramid written out as
// 3D Tiles without rebuilding it (what the popular OSGB converters do). The baseline every
// later figure is compared to.
#pragma once

#include <memory>
#include <string>

#include <spdlog/logger.h>

#include "stages/export/export.h"

namespace citylod {

struct ConvertOptions {
  ExportOptions exportOptions;
  /// The screen-space error (pixels) at which a viewer should switch levels where the OSGB
  /// switched at its PagedLOD pixel range; default 16 (the 3D Tiles viewers' default).
  double maxScreenSpaceError = 16;
  unsigned threads = 0;  ///< tiles converted in parallel; 0 = all cores
  /// `--srs`, `--origin`, heights: as for build (a production without metadata.xml needs one).
  GeorefOptions georef;
};

struct ConvertSummary {
  std::string tilesetPath;
  std::size_t tiles = 0, nodes = 0, failedFiles = 0;
  bool ok = false;
};

/// Converts the production at `input` into `output`/tileset.json + tiles/<Tile>/<file>.glb.
/// A node's geometricError is 2 r * maxSSE / pixelRange (r: its bounding-sphere radius), so a
/// 3D Tiles viewer refines it at the distance where the OSGB viewer did; leaves get 0.
ConvertSummary convertAsIs(const std::string& input, const std::string& output, const ConvertOptions& options,
                           std::shared_ptr<spdlog::logger> log);

}  // namespace citylod

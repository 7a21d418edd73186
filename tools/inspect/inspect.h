// `citylod inspect`: levels, nodes, triangles, texels and bytes per level of an input
// production or an output tileset.
#pragma once

#include <cstddef>
#include <string>

#include <nlohmann/json.hpp>

namespace citylod {

struct InspectOptions {
  /// Tilesets only: measure every node's geometric-error honesty (tools/cracks: sampled
  /// Hausdorff distance between the node's mesh and the leaves below it, both ways) and the
  /// parent -> child monotonicity; per level declared vs measured.
  bool checkError = false;
  std::size_t errorSamples = 20000;  ///< area samples per node and direction (plus vertices)
};

struct InspectReport {
  std::string text;     ///< a table for people
  nlohmann::json json;  ///< {"kind": "tileset"|"input", "levels": [{level, nodes, triangles, texels, bytes}],
                        ///<  "checkError": {...} with options.checkError}
  int exitCode = 0;     ///< 1 when checkError finds a dishonest node or a parent -> child increase
};

/// Inspects a tileset.json (or a folder holding one), or an input production (any format
/// planInput reads; a ContextCapture OSGB production is listed per pyramid level).
/// checkError on an input production is an error (std::runtime_error).
InspectReport inspectAny(const std::string& path, const InspectOptions& options = {});

}  // namespace citylod

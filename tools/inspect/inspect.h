// `citylod inspect`: levels, nodes, triangles, texels and bytes per level of an input
// production or an output tileset, read with the readers `citylod build` uses (stages/ingest),
// and what build ingests from it (`ingest`: planInput + readTile of every input tile), so that
// inspect and build agree on every input.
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
  /// {"kind": "tileset"|"input (<format>)", "levels": [{level, nodes, triangles, texels, bytes,
  /// failed, skipped}], "ingest": {format, tiles, read, failed, triangles, texels, failures,
  /// planErrors, georeferenced}, "checkError": {...} with options.checkError}. Tilesets: per depth,
  /// every content read with the 3D Tiles reader (a content it rejects is `failed`, .pnts/.i3dm/.cmpt
  /// `skipped`); inputs: per level of the quadtree (OSGB: per LOD level of the production's own
  /// pyramid). `ingest.triangles` is what build's ingest stage stores.
  nlohmann::json json;
  int exitCode = 0;     ///< 1 when checkError finds a dishonest node or a parent -> child increase
};

/// Inspects a tileset.json (or a folder holding one), or an input production (any format
/// planInput reads; a ContextCapture OSGB production is listed per pyramid level).
/// checkError on an input production is an error (std::runtime_error).
InspectReport inspectAny(const std::string& path, const InspectOptions& options = {});

}  // namespace citylod

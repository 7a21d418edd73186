// `citylod inspect`: levels, nodes, triangles, texels and bytes per level of an input
// production or an output tileset.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace citylod {

struct InspectReport {
  std::string text;     ///< a table for people
  nlohmann::json json;  ///< {"kind": "tileset"|"input", "levels": [{level, nodes, triangles, texels, bytes}]}
};

/// Inspects a tileset.json (or a folder holding one), or an input production (any format
/// planInput reads; a ContextCapture OSGB production is listed per pyramid level).
InspectReport inspectAny(const std::string& path);

}  // namespace citylod

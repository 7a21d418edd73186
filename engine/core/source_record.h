// An input tile as the planner found it (stages/ingest planInput): which file(s) to read for
// which leaf. A value type of the ground floor: ingest produces it, the store keeps it
// (storage/codec SourceRecord record), the engine schedules by it.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "engine/core/tile_key.h"

namespace citylod {

struct SourceRecord {
  TileKey key;
  std::string name;                ///< tile name, e.g. "Tile_+000_+012"
  std::string format;              ///< "osgb", "obj", "ply", "3dtiles"
  std::vector<std::string> files;  ///< files to read (absolute paths)
  std::uint64_t inputBytes = 0;    ///< sum of file sizes
};

}  // namespace citylod

// Reader for the "tiles3d" input format; see stages/ingest/ingest.h for the contract.
#pragma once

#include "stages/ingest/ingest.h"

namespace citylod {

/// Finds the tiles of a tiles3d production at `root` (see ingest.h, planInput).
IngestPlan planTiles3d(const std::string& root, const IngestOptions& options);

/// Reads one tile found by planTiles3d. Problems become diagnostics naming the file.
IngestResult readTiles3dTile(const SourceRecord& source, const IngestPlan& plan, const IngestOptions& options);

}  // namespace citylod

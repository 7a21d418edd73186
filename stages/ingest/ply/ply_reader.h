// Reader for the "ply" input format; see stages/ingest/ingest.h for the contract.
#pragma once

#include "stages/ingest/ingest.h"

namespace citylod {

/// Finds the tiles of a ply production at `root` (see ingest.h, planInput).
IngestPlan planPly(const std::string& root, const IngestOptions& options);

/// Reads one tile found by planPly. Problems become diagnostics naming the file.
IngestResult readPlyTile(const SourceRecord& source, const IngestPlan& plan, const IngestOptions& options);

}  // namespace citylod

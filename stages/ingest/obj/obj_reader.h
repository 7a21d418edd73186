// Reader for the "obj" input format; see stages/ingest/ingest.h for the contract.
#pragma once

#include "stages/ingest/ingest.h"

namespace citylod {

/// Finds the tiles of a obj production at `root` (see ingest.h, planInput).
IngestPlan planObj(const std::string& root, const IngestOptions& options);

/// Reads one tile found by planObj. Problems become diagnostics naming the file.
IngestResult readObjTile(const SourceRecord& source, const IngestPlan& plan, const IngestOptions& options);

}  // namespace citylod

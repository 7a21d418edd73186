// Reader for the "osgb" input format; see stages/ingest/ingest.h for the contract.
#pragma once

#include "stages/ingest/ingest.h"

namespace citylod {

/// Finds the tiles of a osgb production at `root` (see ingest.h, planInput).
IngestPlan planOsgb(const std::string& root, const IngestOptions& options);

/// Reads one tile found by planOsgb. Problems become diagnostics naming the file.
IngestResult readOsgbTile(const SourceRecord& source, const IngestPlan& plan, const IngestOptions& options);

}  // namespace citylod

// The `ingest` section of a run config: IngestOptions described once (engine/core/options.h).
#pragma once

#include "engine/core/options.h"
#include "stages/ingest/ingest.h"

namespace citylod {

/// Every `ingest.*` key (Phase::Ingest: each changes every output).
const OptionTable<IngestOptions>& ingestOptionTable();

/// Every `georef.*` key: IngestOptions::georef (engine/core/georef.h GeorefOptions; Phase::Ingest:
/// each changes every output). The CLI's --srs, --origin, --height-offset, --vertical override them.
const OptionTable<GeorefOptions>& georefOptionTable();

}  // namespace citylod

// The `export` section of a run config: ExportOptions described once (engine/core/options.h).
#pragma once

#include "engine/core/options.h"
#include "stages/export/export.h"

namespace citylod {

/// Every `export.*` key (Phase::Export).
const OptionTable<ExportOptions>& exportOptionTable();

}  // namespace citylod

// The `lod` section of a run config: LodOptions described once (engine/core/options.h).
#pragma once

#include "engine/core/options.h"
#include "stages/lod/lod.h"

namespace citylod {

/// Every `lod.*` key: type, range, default, doc, phase (Phase::Lod unless said).
const OptionTable<LodOptions>& lodOptionTable();

}  // namespace citylod

// The `stitch` section of a run config: StitchOptions described once (engine/core/options.h).
#pragma once

#include "engine/core/options.h"
#include "stages/stitch/stitch.h"

namespace citylod::stitch {

/// Every `stitch.*` key (Phase::Stitch; they matter only while `enabled`).
const OptionTable<StitchOptions>& stitchOptionTable();

}  // namespace citylod::stitch

// The `merge` section of a run config: MergeOptions described once (engine/core/options.h).
#pragma once

#include "engine/core/options.h"
#include "stages/merge/merge.h"

namespace citylod {

/// Every `merge.*` key (Phase::Merge; they matter only while `enabled`).
const OptionTable<MergeOptions>& mergeOptionTable();

}  // namespace citylod

// The `colour` section of a run config: ColourOptions described once (engine/core/options.h).
#pragma once

#include "engine/core/options.h"
#include "stages/colour/colour.h"

namespace citylod::colour {

/// Every `colour.*` key (Phase::Colour; they matter only when `colour` is in the pipeline).
const OptionTable<ColourOptions>& colourOptionTable();

}  // namespace citylod::colour

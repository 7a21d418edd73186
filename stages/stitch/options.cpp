#include "stages/stitch/options.h"

namespace citylod::stitch {

namespace {

using S = StitchOptions;

OptionTable<S> makeTable() {
  OptionTable<S> t(Phase::Stitch);
  t.flag("enabled", [](S& o) -> bool& { return o.enabled; },
         "border stitching after ingest (`stages/stitch/README.md`): every leaf clipped to its quadtree cell where "
         "another leaf lies beyond (the production's outer edge keeps its overrun), one common border per neighbour "
         "pair and corner, before colour balancing and the LOD build (on in `configs/production5*.yaml`: "
         "ContextCapture tiles overlap instead of sharing vertices)");
  t.scalar<double>("tolerance", [](S& o) -> double& { return o.tolerance; },
                   [](const double& v) { return v > 0 && v <= 10; }, "must be in (0, 10] (metres)", "metres", "2",
                   "in the side plane: a border vertex is joined to the neighbour's border within this distance, else "
                   "it faces a hole of the neighbour and stays; moves are at most half of it");
  t.scalar<double>("snap", [](S& o) -> double& { return o.snap; }, [](const double& v) { return v >= 0 && v <= 10; },
                   "must be 0 .. 10 (metres)", "metres", "0.2",
                   "open-border vertices this close to a cell side are put onto it first");
  return t;
}

}  // namespace

const OptionTable<StitchOptions>& stitchOptionTable() {
  static const OptionTable<StitchOptions> table = makeTable();
  return table;
}

}  // namespace citylod::stitch

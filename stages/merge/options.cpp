#include "stages/merge/options.h"

namespace citylod {

namespace {

using M = MergeOptions;

OptionTable<M> makeTable() {
  OptionTable<M> t(Phase::Merge);
  t.flag("enabled", [](M& o) -> bool& { return o.enabled; }, "depth-first merge pass (`stages/merge/README.md`)");
  addBytes<std::uint64_t>(t, "min_bytes", [](M& o) -> std::uint64_t& { return o.minBytes; }, 0, true, "1MiB",
                          "sibling sets smaller than this in total are merged into their parent's place");
  t.scalar<double>("max_ratio", [](M& o) -> double& { return o.maxRatio; },
                   [](const double& v) { return v > 0 && std::isfinite(v); }, "must be > 0", "", "0.66",
                   "… or when the parent keeps at least this share of its children's triangles (above "
                   "`lod.target_ratio`'s 0.8, so the levels near the leaves are kept; 0.66 merged a synthetic 2x2 "
                   "city into one tile)");
  addBytes<std::uint64_t>(t, "max_tile_bytes", [](M& o) -> std::uint64_t& { return o.maxTileBytes; }, 0, true, "64KiB",
                          "never merge into a tile bigger than this (0 = no cap)");
  return t;
}

}  // namespace

const OptionTable<MergeOptions>& mergeOptionTable() {
  static const OptionTable<MergeOptions> table = makeTable();
  return table;
}

}  // namespace citylod

// The re-cut phase (issue 21 item 2): the ingested leaves re-cut into the quadtree's cells
// (stages/recut) after ingest and before stitch, colour and the LOD build, when they do not line
// up with the cells (`ingest.recut: auto`) or always (`on`).
//
// Passes (on the StreamingExecutor, within the byte budget):
//   1. cut jobs, one per source tile (one tile in memory): its ingested mesh moved out of the node
//      into `recut/src/<key>` (once; the small `recut/srch/<key>` says which ingest it is), cut by
//      the cell grid; each piece committed as `recut/piece/<cell><source>` and the list of its
//      pieces as `recut/cut/<source>`, hashed by the ingested mesh's identity, the frame, the
//      cell level and the algorithm version, so a rerun cuts only tiles whose input changed.
//   2. strips folded (caller's thread, from the cut records only: stages/recut foldStrips).
//   3. cell jobs, one per cell (its pieces in memory, never a whole tile): the pieces merged into
//      the cell's leaf node, with the completion record ("recut", cell) whose input identity is the
//      list of its pieces' hashes, so a rerun equals a fresh build or redoes exactly the cells
//      whose pieces changed.
// Then every node that is not a re-cut leaf or an ancestor of one is dropped, and the list of
// leaves is kept (`recut/leaves`) so that the next run's stale-node sweep keeps them.
// Switched off (or `auto` on aligned leaves) after a run that re-cut, the source tiles get their
// ingested nodes back and the re-cut leaves go: the store equals a build that never re-cut.
#pragma once

#include <spdlog/logger.h>

#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <vector>

#include "engine/config.h"
#include "engine/profile.h"
#include "stages/ingest/ingest.h"
#include "stages/recut/recut.h"
#include "storage/tile_store.h"

namespace citylod {

struct RecutPhaseResult {
  bool active = false;            ///< the leaves were re-cut: the tree's leaves are `leaves`
  std::vector<TileKey> leaves;    ///< the re-cut leaves, depth-first (empty when not active)
  nlohmann::json report;          ///< decision, alignment, cells, pieces, reuse, seconds
  std::size_t peakInFlightBytes = 0;
};

/// Re-cuts (or restores) the ingested source tiles `sources` (every tile of the plan; those that
/// failed ingest are skipped). `reingest(key)` reads a source tile again when the store no longer
/// holds its ingested mesh (its completion record is erased first). Throws StoreError when the
/// store gives out.
RecutPhaseResult runRecutPhase(TileStore& store, const std::vector<TileKey>& sources, const QuadtreeFrame& frame,
                               const recut::RecutOptions& options, const BudgetOptions& budget, Profiler& profiler,
                               std::size_t profilerStage, spdlog::logger& log,
                               const std::function<void(const TileKey&)>& reingest);

/// Whether an earlier run re-cut this store's leaves (the phase must then run to restore them).
bool recutBefore(const ReadTxn& txn);
/// The nodes of the earlier re-cut's tree (its leaves and their ancestors): not stale.
std::set<TileKey> recutTreeNodes(const ReadTxn& txn);
/// Whether the re-cut phase holds the ingested mesh of source `key` whose ingest completion record
/// has `ingestOutputHash` (moved out of its node, which may be gone or be a re-cut leaf).
bool recutHoldsSource(const ReadTxn& txn, const TileKey& key, std::uint64_t ingestOutputHash);

/// The tree above `leaves`: every ancestor, the number of children per internal node, and the
/// internal nodes whose children are all leaves (the first lod jobs), depth-first.
void recutTree(const std::vector<TileKey>& leaves, std::set<TileKey>& internal, std::map<TileKey, int>& pending,
               std::vector<TileKey>& ready);

}  // namespace citylod

// The stitch phase (issue 6): border stitching of the leaf tiles in the store (stages/stitch),
// after ingest and before colour balancing and the LOD build, so that every level is built from
// leaves whose shared borders are identical.
//
// Passes (the first and last on the StreamingExecutor, within the byte budget):
//   1. side jobs, one per tile: its ORIGINAL geometry clipped to its cell and snapped
//      (stitch::prepareTile), its four side chains committed as `stitch/side/<key>` (hashed by the
//      original geometry and the options), so a resumed run does not redo them. One tile in memory.
//   2. the joins (caller's thread, from the side records only, no mesh): one record per
//      neighbour pair (`stitch/pair/<a><b>`: both tiles' edits, hashed by the two side records)
//      and one per grid corner where 2-4 cells meet (`stitch/corner/<x><y>`). Cheap.
//   3. apply jobs, one per tile: its original geometry prepared again, its edits (its pairs' and
//      corners' records) applied, the mesh written back with the original geometry kept once
//      (`stitch/orig/<key>`) and the completion record ("stitch", key) hashed by the edits, in
//      one transaction. One tile in memory.
// Every pass works from the original (ingested) geometry, so a rerun with other options stitches
// the originals. Switched off, stitched tiles get their original geometry back.
//
// Subtree jobs (engine/jobs): passes 1 and 2 need every leaf, pass 3 one tile. A plan step can
// run passes 1-2 over every tile once (like colour's ColourGlobal) and hand each part the pair
// and corner records touching its tiles (StitchGlobal below: importStitchGlobal puts them in the
// part's store, where pass 2 finds them valid and pass 1 is skipped for the part's tiles whose
// side record came with them); the parts then run pass 3 only. Not wired into jobs.cpp yet.
#pragma once

#include <spdlog/logger.h>

#include <cstddef>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "engine/config.h"
#include "engine/profile.h"
#include "stages/ingest/ingest.h"
#include "stages/stitch/stitch.h"
#include "storage/tile_store.h"

namespace citylod {

struct StitchPhaseResult {
  nlohmann::json report;              ///< pairs, corners, vertices moved/inserted, max move, seconds
  std::size_t failedTiles = 0;        ///< tiles left as they were (their apply failed)
  std::size_t peakInFlightBytes = 0;  ///< largest sum of admitted working-set estimates
};

/// The global share of the phase (passes 1-2) as (meta key, value) records: every side, pair
/// and corner record. A plan computes it once (runStitchPhase with `recordsOut`); a part imports
/// it with importStitchGlobal before its own runStitchPhase.
struct StitchGlobal {
  std::vector<TileKey> leaves;  ///< every leaf of the plan (depth-first): a part's phase runs over all
  std::vector<std::pair<std::string, std::string>> records;
};
void importStitchGlobal(TileStore& store, const StitchGlobal& global);
/// The plan file `stitch.plan` (beside a job manifest): "SGP1", u32 leaves, 9-byte keys
/// (depth-first order), u32 records, per record u64 n + key bytes, u64 n + value bytes.
std::string encodeStitchGlobal(const StitchGlobal& g);
/// std::nullopt on a truncated or malformed buffer.
std::optional<StitchGlobal> decodeStitchGlobal(const std::string& bytes);
/// The stitch records that belong to leaf `key` (meta key, value): the backup of its original
/// geometry and the store's stitched flag, copied with the leaf by the merge of subtree jobs.
std::vector<std::pair<std::string, std::string>> stitchLeafRecords(const ReadTxn& txn, const TileKey& key);

/// Stitches the leaf tiles `leaves` stored in `store` in place (their meshes' geometry), out of
/// core within budget.memoryBytes, resumable (side and join records and finished tiles under the
/// same original geometry and `configHash` are reused). A tile whose apply throws gets a "stitch"
/// failure record and is left as it is; the others go on. Throws StoreError when the store gives
/// out. With options.enabled false, tiles stitched by an earlier run get their original geometry
/// back and nothing else happens. With `recordsOut`, stops after pass 2 and fills it.
StitchPhaseResult runStitchPhase(TileStore& store, const std::vector<TileKey>& leaves, const QuadtreeFrame& frame,
                                 const stitch::StitchOptions& options, const BudgetOptions& budget,
                                 const std::string& configHash, Profiler& profiler, std::size_t profilerStage,
                                 spdlog::logger& log, StitchGlobal* recordsOut = nullptr);

/// Whether an earlier run stitched leaves in this store (then the phase must run, switched off, to
/// put the originals back).
bool stitchedBefore(const ReadTxn& txn);

}  // namespace citylod

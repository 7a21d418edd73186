// The colour phase (issue 5): cross-tile colour balancing of the leaf tiles in the store, after
// ingest and before the LOD build, so that every level inherits the corrected textures.
//
// Three passes over the leaves, the first and last on the StreamingExecutor (byte budget):
//   1. border jobs, one per tile a: a and each candidate neighbour b (bounds within the
//      tolerance) decoded, one b at a time; the sample pairs of (a, b) are committed to the store
//      (meta `colour/border/...`), so a resumed run does not resample.
//   2. the graph solve (tiny, caller's thread), committed as `colour/graph`.
//   3. apply jobs, one per tile: its field solve from its own mesh and its borders' samples, the
//      texture rewrite, the original texture bytes kept once (`colour/orig/...`) and the tile's
//      completion record ("colour", key), all in one transaction.
// Every pass works from the ORIGINAL textures: a rerun with other options balances the originals,
// not already balanced textures. Record layouts: storage/README.md ("Colour phase records").
#pragma once

#include <spdlog/logger.h>

#include <cstddef>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "engine/config.h"
#include "engine/profile.h"
#include "stages/colour/colour.h"
#include "storage/tile_store.h"

namespace citylod {

struct ColourPhaseResult {
  nlohmann::json report;            ///< counts, reuse, gains, seconds (see runColourPhase)
  std::size_t failedTiles = 0;      ///< tiles left as they were because a texture could not be read
  std::size_t peakInFlightBytes = 0;  ///< largest sum of admitted working-set estimates (both passes)
};

/// Balances the leaf tiles `leaves` stored in `store` in place (their meshes' textures), out of
/// core within budget.memoryBytes (a single job larger than the budget runs alone), resumable:
/// border samples, the graph solution and finished tiles recorded under `configHash` (and the
/// same original textures) are reused. A tile whose texture cannot be decoded gets a "colour"
/// failure record and a warning naming it, and is left as is; the others go on. Throws
/// StoreError when the store gives out. `profilerStage` is the Profiler stage index its jobs
/// are measured under. With options.enabled false, tiles balanced by an earlier run get their
/// original textures back and nothing else happens.
ColourPhaseResult runColourPhase(TileStore& store, const std::vector<TileKey>& leaves,
                                 const colour::ColourOptions& options, const BudgetOptions& budget,
                                 const std::string& configHash, Profiler& profiler, std::size_t profilerStage,
                                 spdlog::logger& log);

/// Working-set estimates (bytes) of the phase's jobs, from a mesh whose textures carry their
/// sizes (bytes may be empty) and the tile's encoded texture bytes. A border job holds tile a
/// decoded (its encoded bytes dropped once decoded) and one neighbour b at a time: the sample
/// estimate of a + that of b + b's encoded bytes.
std::size_t estimateColourSampleBytes(const Mesh& mesh, std::size_t encodedBytes);
std::size_t estimateColourApplyBytes(const Mesh& mesh, std::size_t encodedBytes);

}  // namespace citylod

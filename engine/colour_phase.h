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
#include <cstdint>
#include <optional>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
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

/// The whole production's share of the colour phase, for subtree jobs (engine/jobs.h): every
/// leaf's fingerprint and the records of passes 1 and 2 (the border samples of every border,
/// the graph solution), computed once by `citylod plan` over all tiles, so that each part
/// applies exactly the corrections a single-machine build applies and no seam appears between
/// jobs. File layout (`colour.plan` beside the manifest): storage/README.md.
struct ColourGlobal {
  struct Tile {
    TileKey key;
    bool present = false;
    Box3 bounds;
    std::uint64_t originalHash = 0;  ///< fingerprint of the tile's original textures
    std::uint64_t geometryHash = 0;  ///< fingerprint of its geometry (stitching changes it)
  };
  struct Border {
    std::uint32_t a = 0, b = 0;  ///< indices into `tiles`
    std::string record;          ///< the pass-1 record (samples with their sampling hash)
  };
  std::vector<Tile> tiles;  ///< depth-first key order
  std::vector<Border> borders;
  std::string graph;  ///< the pass-2 record (graph hash and solution)
};
std::string encodeColourGlobal(const ColourGlobal& g);
/// std::nullopt on a truncated or malformed buffer.
std::optional<ColourGlobal> decodeColourGlobal(const std::string& bytes);

/// How much of the phase a run does (default: all of it, over `leaves`).
struct ColourPhaseScope {
  /// A part of a planned build: the tile set, border samples and graph solution are the plan's
  /// (a local leaf whose original textures differ from the plan's is a ConfigError), nothing is
  /// sampled or solved, and only `leaves` are balanced.
  const ColourGlobal* global = nullptr;
  /// The plan: stop after pass 2 and fill this with the phase's global share.
  ColourGlobal* planOut = nullptr;
};

/// Puts the plan's graph record and the border records of the borders touching `onlyTiles`
/// (every border when empty) into `store`, where runColourPhase finds and reuses them.
void importColourGlobal(TileStore& store, const ColourGlobal& global, const std::vector<TileKey>& onlyTiles = {});

/// The colour records that belong to leaf `key` (meta key, value): the backup of its original
/// textures, written once it is balanced. Copying them with the leaf's node (and its "colour"
/// completion record) into another store lets that store's colour phase find the leaf done.
std::vector<std::pair<std::string, std::string>> colourLeafRecords(const ReadTxn& txn, const TileKey& key);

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
                                 spdlog::logger& log, const ColourPhaseScope& scope = {});

/// Working-set estimates (bytes) of the phase's jobs, from a mesh whose textures carry their
/// sizes (bytes may be empty) and the tile's encoded texture bytes. A border job holds tile a
/// decoded (its encoded bytes dropped once decoded) and one neighbour b at a time: the sample
/// estimate of a + that of b + b's encoded bytes.
std::size_t estimateColourSampleBytes(const Mesh& mesh, std::size_t encodedBytes);
std::size_t estimateColourApplyBytes(const Mesh& mesh, std::size_t encodedBytes);

}  // namespace citylod

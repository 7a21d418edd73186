// `citylod build`: the whole run, from a config to a tileset.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <spdlog/logger.h>

#include "engine/config.h"
#include "engine/core/tile_key.h"

namespace citylod {

struct ColourGlobal;
struct StitchGlobal;

struct BuildSummary {
  std::string tilesetPath;   ///< <output>/tileset.json
  std::string reportPath;
  std::size_t tiles = 0;     ///< input tiles
  std::size_t failedTiles = 0;
  std::size_t nodes = 0;     ///< nodes in the output tree
  int levels = 0;
  bool ok = false;           ///< false if any tile or node failed
  /// Work items this run did or failed, over every phase: 0 when every record matched (a
  /// complete rerun: "nothing to do").
  std::size_t workItems = 0;
};

/// A part of a build (subtree jobs, engine/jobs.h): with `roots` set, only the input tiles at
/// or below one of the roots are ingested and only the parents at or below a root are built
/// (lod); no merge pass, no export, no tileset.json. Empty: the whole build.
struct BuildScope {
  std::vector<TileKey> roots;
  /// A part with `colour` in its pipeline: the plan's colour solution (tile set, border
  /// samples, graph), so the part balances its leaves as a single build would.
  const ColourGlobal* colour = nullptr;
  /// The plan's colour pass (with `colour` in the pipeline, empty roots): ingest every tile,
  /// sample every border, solve the graph into this, and stop (no lod, no export).
  ColourGlobal* colourPlanOut = nullptr;
  /// A part with stitching on: the plan's stitch records (every leaf's sides, pairs, corners).
  const StitchGlobal* stitch = nullptr;
  /// The plan's global pass with stitching on: the leaves are stitched in the plan's store (so
  /// its colour samples are taken on stitched borders) and the records filled in here.
  StitchGlobal* stitchPlanOut = nullptr;
  /// `citylod build --force` (a whole build only): the output folder starts fresh (its store,
  /// content files, tileset.json and report are removed first), also when its store belongs to
  /// another input (which is refused otherwise).
  bool force = false;
  /// `citylod build --repair`: every store record is checked first; damaged ones are dropped with
  /// the nodes they belong to and the completion records above them (TileStore::openRepaired).
  bool repair = false;
};

/// Runs the pipeline of `config`. Bad input tiles are reported and skipped (unless
/// on_error: stop); environment errors (store, disk) throw and leave the run resumable.
/// Holds an exclusive lock on the output folder (`<output>/.lock`) for the whole run: while
/// another process holds it, throws ConfigError naming that process's PID. A store in the output
/// folder that belongs to another input (another input path or format, or no tile name in
/// common) throws ConfigError unless `scope.force`.
BuildSummary runBuild(const RunConfig& config, std::shared_ptr<spdlog::logger> log, const BuildScope& scope = {});

}  // namespace citylod

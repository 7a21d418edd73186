// What the build's phases share (engine/pipeline.cpp runs them; the phase files do them). Internal
// to engine/: not a header for stages or tools.
//
// Phases, in registry order (pipeline.cpp kPhases): ingest (with lod streaming behind it unless a
// leaf phase must see every leaf first), recut, stitch, colour (the leaf phases: leaf_phases.cpp),
// lod (the held parents), merge, export (export_phase.cpp). Their executor stages (the jobs of
// ingest, lod and export on one StreamingExecutor) are in tree_phase.cpp.
#pragma once

#include <spdlog/logger.h>
#include <spdlog/spdlog.h>

#include <array>
#include <atomic>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/config.h"
#include "engine/pack_queue.h"
#include "engine/pipeline.h"
#include "engine/profile.h"
#include "engine/progress.h"
#include "engine/scheduler.h"
#include "stages/export/export.h"
#include "stages/ingest/ingest.h"
#include "stages/lod/lod.h"
#include "stages/merge/merge.h"
#include "stages/pack/pack.h"
#include "storage/tile_store.h"

namespace citylod::build {

/// The executor's stages (one StreamingExecutor runs the jobs of the tree phase: ingest, lod; and
/// later export's), and the Profiler's further stages, the leaf phases' jobs.
enum StageId : std::uint32_t { kIngest = 0, kLod = 1, kExport = 2, kStageCount = 3 };
constexpr std::size_t kColourProfile = 3;
constexpr std::size_t kStitchProfile = 4;
constexpr std::size_t kRecutProfile = 5;
inline std::vector<std::string> profileStages() { return {"ingest", "lod", "export", "colour", "stitch", "recut"}; }

/// The output folder cannot be written (disk full, permissions): the environment gave out, not
/// the tile; the run stops and can be resumed.
class OutputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct BuildContext {
  const RunConfig& cfg;
  TileStore& store;
  IngestPlan plan;
  /// The level of the tree's leaves, which lod.target_ratio's heights count from: the plan's
  /// leaf level, or the cells' when the re-cut ran (it may cut coarser than the plan's frame).
  int lodLeafLevel = 0;
  std::map<TileKey, SourceRecord> sources;
  std::map<TileKey, int> pendingChildren;  ///< internal node -> children not finished yet
  /// Every node of the whole input's tree (a part's neighbours included; the re-cut's tree when it
  /// ran): a parent's footprint side with no node across it is simplified freely (freeSides).
  std::set<TileKey> treeNodes;
  /// The sides of k's footprint (1 minX, 2 maxX, 4 minY, 8 maxY) with no node of treeNodes across.
  std::uint8_t freeSides(const TileKey& k) const {
    const std::uint32_t n = 1u << k.level;
    auto absent = [&](std::int64_t x, std::int64_t y) {
      return x < 0 || y < 0 || x >= std::int64_t(n) || y >= std::int64_t(n) || !treeNodes.count(TileKey{k.level, std::uint32_t(x), std::uint32_t(y)});
    };
    return std::uint8_t((absent(std::int64_t(k.x) - 1, k.y) ? 1 : 0) | (absent(std::int64_t(k.x) + 1, k.y) ? 2 : 0) |
                        (absent(k.x, std::int64_t(k.y) - 1) ? 4 : 0) | (absent(k.x, std::int64_t(k.y) + 1) ? 8 : 0));
  }
  /// treeNodes = the leaves and their ancestors.
  void setTreeNodes(const std::vector<TileKey>& treeLeaves) {
    treeNodes.clear();
    for (TileKey k : treeLeaves)
      while (treeNodes.insert(k).second && k.level > 0) k = k.parent();
  }
  std::set<TileKey> internal;
  std::array<std::string, kStageCount> hash;  ///< the executor stages' options hashes
  Profiler profiler;
  std::shared_ptr<spdlog::logger> log;
  std::atomic<std::size_t> failed{0};
  std::atomic<std::size_t> doneCount[kStageCount]{};
  std::size_t totalCount[kStageCount]{};
  std::mutex failMu;
  std::vector<nlohmann::json> failures;
  /// Producer quirks tolerated by the readers in this run (Diagnostic::kind): kind -> files
  /// (the plan's and the tiles read in this run; guarded by failMu).
  std::map<std::string, std::size_t> tolerated;
  void countTolerated(const Diagnostics& d) {
    const auto q = d.toleratedCounts();
    if (q.empty()) return;
    std::lock_guard lk(failMu);
    for (const auto& [k, n] : q) tolerated[k] += n;
  }
  /// Tree phase: hold lod jobs back instead of starting them (set while a phase that needs
  /// every leaf ingested has not run yet); they collect in `heldLod`.
  bool holdLod = false;
  std::vector<Job> heldLod;
  MergePlan output;                      ///< the output tree (merge)
  std::map<TileKey, std::size_t> outputIndex;  ///< output tile key -> index in output.nodes

  nlohmann::json colourReport;  ///< the colour phase's report (null when it did not run)
  nlohmann::json stitchReport;  ///< the stitch phase's report (null when it did not run)
  nlohmann::json recutReport;   ///< the re-cut phase's report (null when it did not run)
  std::set<TileKey> recutKeep;  ///< nodes of an earlier run's re-cut tree (not stale)
  std::vector<TileKey> recutLeaves;  ///< this run's re-cut leaves (empty: the input tiles are the leaves)
  std::map<std::string, std::size_t> packPaths;  ///< rebuilt atlases per chart placement path
  std::map<TileKey, LodResult::Atlas> atlases;    ///< the atlases rebuilt in this run (guarded by failMu)
  /// lod.simplify_borders, over the parents built in this run (failMu): side positions, removed, left,
  /// removed without the one-ring checks.
  std::uint64_t borderPositions = 0, borderRemoved = 0, borderLeft = 0, borderUnchecked = 0;
  /// export.rebake_leaves: the leaves re-atlased in this run, their page texels before (failMu).
  std::map<TileKey, std::pair<std::uint64_t, LodResult::Atlas>> rebaked;
  /// The pack queue (lod.pack_queue; null when off) and the lod options that use it.
  std::unique_ptr<PackQueue> packQueue;
  LodOptions lod;

  // ---- the run (runBuild) ----
  const BuildScope& scope;
  std::unique_ptr<Progress> progress;
  ExecutorStats stats;       ///< over every executor this run started
  std::size_t peakRss = 0;
  std::mutex pendMu;         ///< pendingChildren
  /// A part (scope.roots): the level a tile's ancestors stop at (-1: outside it); 0 for a whole build.
  int topLevel(const TileKey& k) const;
  bool part() const { return !scope.roots.empty(); }
  /// The plan's global pass (subtree jobs): ingest every tile, stitch, colour passes 1-2, stop.
  bool colourPlan() const { return scope.colourPlanOut != nullptr || scope.stitchPlanOut != nullptr; }
  /// No output tree, no export, no tileset.json (a part or the plan's pass).
  bool subset() const { return part() || colourPlan(); }
  // What runs (decided once the plan is read: decidePhases).
  bool balancedBefore = false, stitchBefore = false;
  bool stitchRuns = false, recutRuns = false, leafBarrier = false;
  std::vector<TileKey> leaves;  ///< the leaf phases' tiles (set when ingest ends)
  /// A whole build in which no input tile could be read (set by merge): no tileset, exit 2.
  bool noTileRead = false;
  /// The output tree as tiles (export) and the store's pyramid per level (report).
  std::vector<OutputTile> tiles;
  std::vector<std::uint64_t> tileBytes;  ///< exported bytes per output tile (0: no content)
  std::map<int, nlohmann::json> levels;
  int outLevels = 0;
  bool collected = false;
  nlohmann::json phasesReport;  ///< per registry phase: ran, seconds
  BuildSummary summary;

  BuildContext(const RunConfig& c, TileStore& s, const BuildScope& sc)
      : cfg(c), store(s), profiler(profileStages(), !c.trace.empty()), lod(c.lod), scope(sc) {
    // The pack queue batches the rebuilt atlases of the lod jobs running at once into one
    // packChartSets call (one GPU launch); results equal packing each alone.
    const bool queue = c.lod.packQueue == "on" || (c.lod.packQueue == "auto" && pack::cudaAvailable());
    if (queue && c.lod.texture == "rebuild" && c.lod.packer == "atlas") {
      const unsigned workers = c.budget.threads ? c.budget.threads : std::max(1u, std::thread::hardware_concurrency());
      packQueue = std::make_unique<PackQueue>(workers, std::chrono::milliseconds(5));
      lod.pack = [q = packQueue.get()](const std::vector<pack::Chart>& charts, const pack::PackOptions& o) {
        return q->pack(charts, o);
      };
    }
  }

  /// Identities of stored nodes (ReadTxn::contentHash) seen in this run; an entry is dropped
  /// whenever this run writes the node (forget), and all of them after the leaf phases.
  std::mutex contentMu;
  std::map<TileKey, std::optional<std::uint64_t>> contentCache;
  std::optional<std::uint64_t> contentHash(const TileKey& key) {
    {
      std::lock_guard lk(contentMu);
      if (auto it = contentCache.find(key); it != contentCache.end()) return it->second;
    }
    const auto h = store.read().contentHash(key);
    std::lock_guard lk(contentMu);
    contentCache[key] = h;
    return h;
  }
  void forget(const TileKey& key) {
    std::lock_guard lk(contentMu);
    contentCache.erase(key);
  }

  /// Records a failure; the stage's earlier output of this node is no longer valid: its completion
  /// record goes, and a leaf that no longer reads loses its node (as in a fresh build), so the
  /// parents above it are built again without it.
  void fail(const char* stage, const TileKey& key, const Diagnostics& d) {
    ++failed;
    const std::string text = d.summary();
    forget(key);
    store.write([&](WriteTxn& t) {
      t.putFailure(stage, key, text);
      t.eraseDone(stage, key);
      if (std::string_view(stage) == "ingest") {  // no node: nothing of it is done any more
        t.eraseNode(key);
        for (const char* st : {"stitch", "colour", "export"}) t.eraseDone(st, key);
      }
    });
    for (const auto& item : d.items)
      if (item.severity == Severity::Error) log->error("{} {}: {}{}", stage, key.name(), item.file.empty() ? "" : item.file + ": ", item.message);
    std::lock_guard lk(failMu);
    failures.push_back({{"stage", stage}, {"node", key.name()}, {"message", text}});
    if (cfg.stopOnError) throw std::runtime_error(std::string(stage) + " failed on " + key.name() + ":\n" + text);
  }
  /// Done: the completion record has this run's options hash and `inputHash` (the identity of
  /// the inputs now).
  bool isDone(std::uint32_t stage, const TileKey& key, const char* name, std::uint64_t inputHash) {
    auto r = store.read().getDone(name, key);
    return r && r->configHash == hash[stage] && r->inputHash == inputHash;
  }
};

// ---- tree_phase.cpp: the executor's stages ----
std::size_t estimateIngest(BuildContext& c, const TileKey& k);
void runIngest(BuildContext& c, const TileKey& k);
std::size_t estimateLod(BuildContext& c, const TileKey& k);
void runLod(BuildContext& c, const TileKey& k);
std::size_t estimateExport(BuildContext& c, const TileKey& k);
void runExport(BuildContext& c, const TileKey& k);
/// Runs `initial` and the parents they lead to on a fresh executor (held back while holdLod);
/// adds its figures to c.stats.
void runJobs(BuildContext& c, std::vector<Job> initial);
/// The names of the executor's stages (their completion records and hashes: "hash.<name>").
const char* stageName(std::uint32_t stage);

// ---- leaf_phases.cpp ----
void runRecutPhase(BuildContext& c);
void runStitchPhase(BuildContext& c);
void runColourPhase(BuildContext& c);

// ---- export_phase.cpp ----
void runMergePhase(BuildContext& c);
void runExportPhase(BuildContext& c);
/// c.tiles, c.tileBytes, c.levels, c.outLevels from the output tree and the store (export does it
/// when it runs).
void collectOutputTiles(BuildContext& c);
void writeFileAtomic(const std::filesystem::path& path, const std::vector<std::uint8_t>& bytes);

// ---- build_report.cpp ----
/// The summary's counts, report.json and the trace of the run.
void writeReport(BuildContext& c, double wallSeconds);

}  // namespace citylod::build

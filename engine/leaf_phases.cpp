// The leaf phases in the build: re-cut (engine/recut_phase), stitch (engine/stitch_phase) and
// colour (engine/colour_phase) run between ingest and lod over every leaf in the store, while no
// parent of this run has been built (the lod jobs that became ready are held: BuildContext::holdLod).
// Stitch and colour share one driver (engine/leaf_phase.h); build_context.h has the phases.
#include <algorithm>

#include "engine/build_context.h"
#include "engine/colour_phase.h"
#include "engine/recut_phase.h"
#include "engine/stitch_phase.h"

namespace citylod::build {

void runRecutPhase(BuildContext& c) {
  std::vector<TileKey> sourceKeys;
  for (const auto& [k, src] : c.sources) sourceKeys.push_back(k);
  recut::RecutOptions ro;
  ro.mode = c.cfg.ingest.recut;
  ro.tolerance = c.cfg.lod.borderTolerance;
  RecutPhaseResult rr = citylod::runRecutPhase(c.store, sourceKeys, c.plan.frame, ro, c.cfg.budget, c.profiler,
                                               kRecutProfile, *c.log, [&](const TileKey& k) { runIngest(c, k); });
  c.stats.peakInFlightBytes = std::max(c.stats.peakInFlightBytes, rr.peakInFlightBytes);
  c.recutReport = std::move(rr.report);
  if (!rr.active) return;
  // The tree above the re-cut leaves replaces the input tiles' tree.
  c.leaves = c.recutLeaves = rr.leaves;
  c.setTreeNodes(rr.leaves);
  if (!rr.leaves.empty()) c.lodLeafLevel = rr.leaves.front().level;  // every cell at the re-cut's level
  std::vector<TileKey> ready;
  recutTree(c.leaves, c.internal, c.pendingChildren, ready);
  c.heldLod.clear();
  for (const auto& k : ready) c.heldLod.push_back(Job{kLod, k, estimateLod(c, k)});
  c.totalCount[kLod] = c.internal.size();
  c.progress->setTotal(kLod, c.totalCount[kLod]);
}

void runStitchPhase(BuildContext& c) {
  const RunConfig& cfg = c.cfg;
  const BuildScope& scope = c.scope;
  c.progress->setTotal(kStitchProfile, 2 * c.leaves.size());  // a side job and an apply job per tile
  // A part joins its leaves with every leaf of the plan (the others' side records came with the
  // plan) and applies only its own; the plan's pass keeps the records and applies all.
  std::vector<TileKey> stitchLeaves = c.leaves;
  if (c.part() && scope.stitch && cfg.stitch.enabled) {
    importStitchGlobal(c.store, *scope.stitch);
    stitchLeaves = scope.stitch->leaves;
  }
  const std::string hash = stageConfigHash(cfg, "stitch");
  if (scope.stitchPlanOut) {
    citylod::runStitchPhase(c.store, c.leaves, c.plan.frame, cfg.stitch, cfg.budget, hash, c.profiler, kStitchProfile,
                            *c.log, scope.stitchPlanOut);
    scope.stitchPlanOut->leaves = c.leaves;
    std::sort(scope.stitchPlanOut->leaves.begin(), scope.stitchPlanOut->leaves.end(), depthFirstLess);
  }
  StitchPhaseResult sr = citylod::runStitchPhase(c.store, stitchLeaves, c.plan.frame, cfg.stitch, cfg.budget, hash,
                                                 c.profiler, kStitchProfile, *c.log);
  c.stats.peakInFlightBytes = std::max(c.stats.peakInFlightBytes, sr.peakInFlightBytes);
  c.stitchReport = std::move(sr.report);
  const auto sp = c.profiler.stages()[kStitchProfile];  // a copy: stages() returns by value
  c.progress->setTotal(kStitchProfile, sp.items + sp.skipped + sp.failed);
}

void runColourPhase(BuildContext& c) {
  c.progress->setTotal(kColourProfile, 2 * c.leaves.size());  // a border job and an apply job per tile
  colour::ColourOptions co = c.cfg.colour;
  co.enabled = c.cfg.runs("colour") && c.cfg.colour.enabled;
  ColourPhaseScope cs;
  cs.global = c.scope.colour;
  cs.planOut = c.scope.colourPlanOut;
  ColourPhaseResult cr = citylod::runColourPhase(c.store, c.leaves, co, c.cfg.budget, stageConfigHash(c.cfg, "colour"),
                                                 c.profiler, kColourProfile, *c.log, cs);
  c.stats.peakInFlightBytes = std::max(c.stats.peakInFlightBytes, cr.peakInFlightBytes);
  c.colourReport = std::move(cr.report);
  // The phase's job count is known now (tiles without a neighbour have no border job).
  const auto cp = c.profiler.stages()[kColourProfile];  // a copy: stages() returns by value
  c.progress->setTotal(kColourProfile, cp.items + cp.skipped + cp.failed);
}

}  // namespace citylod::build

// The run's report (report.json: config, input, georeference, phases, levels, merge, failures,
// tolerated quirks, pack paths, memory, wall time) and the trace; the summary's counts.
#include <fstream>
#include <thread>

#include "engine/build_context.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace citylod::build {

void writeReport(BuildContext& c, double wallSeconds) {
  if (!c.collected) collectOutputTiles(c);
  const auto failures = c.store.read().listFailures();
  c.summary.tiles = c.sources.size();
  c.summary.failedTiles = 0;
  for (const auto& [stage, key, msg] : failures)
    if (stage == "ingest") ++c.summary.failedTiles;
  c.summary.nodes = c.tiles.size();
  c.summary.levels = c.outLevels;
  c.summary.ok = failures.empty();
  c.summary.reportPath = c.cfg.report;
  for (const auto& st : c.profiler.stages()) c.summary.workItems += st.items + st.failed;

  json report;
  report["citylod_version"] = "0.1.0";
  report["config"] = resolvedConfigYaml(c.cfg);
  report["input"] = {{"path", c.cfg.input}, {"format", c.plan.format}, {"tiles", c.sources.size()}};
  report["georeference"] = {{"valid", c.plan.georef.valid}, {"srs", c.plan.georef.srs},
                            {"longitude", c.plan.georef.longitudeDeg}, {"latitude", c.plan.georef.latitudeDeg},
                            {"height", c.plan.georef.height}, {"source", c.plan.georef.source},
                            {"vertical_datum", c.plan.georef.verticalDatum},
                            {"geoid_undulation", c.plan.georef.geoidUndulation},
                            {"height_offset", c.plan.georef.heightOffset}};
  report["phases"] = c.phasesReport;
  report["stages"] = c.profiler.stagesJson();
  report["threads"] = c.cfg.budget.threads ? c.cfg.budget.threads : std::thread::hardware_concurrency();
  json lv = json::array();
  for (auto& [l, v] : c.levels) {
    v["level"] = l;
    lv.push_back(v);
  }
  report["levels"] = lv;
  {
    auto stat = [](const TreeStats& t) {
      return json{{"nodes", t.nodes}, {"contents", t.contents}, {"levels", t.levels}, {"bytes", t.bytes},
                  {"mean_bytes", t.meanBytes}, {"median_bytes", t.medianBytes}};
    };
    json m;
    m["enabled"] = c.cfg.merge.enabled;
    m["merges"] = c.output.merges;
    m["whole_levels"] = c.output.wholeLevels;  // lod.simplify_borders: a level everywhere or nowhere
    // Bytes: the pass's estimates (encoded textures + geometry), for the LOD tree as is and
    // for the output tree; "exported" has the output tree's real file sizes.
    m["before_estimated"] = stat(c.output.before);
    m["after_estimated"] = stat(c.output.after);
    m["exported"] = stat(treeStats(c.tileBytes, c.outLevels));
    report["merge"] = m;
  }
  json fl = json::array();
  for (const auto& [stage, key, msg] : failures) fl.push_back({{"stage", stage}, {"node", key.name()}, {"message", msg}});
  report["failures"] = fl;
  report["tolerated"] = c.tolerated;  // producer quirks read as meant: kind -> files, this run
  if (!c.colourReport.is_null()) report["colour"] = c.colourReport;
  if (!c.stitchReport.is_null()) report["stitch"] = c.stitchReport;
  if (!c.recutReport.is_null()) report["recut"] = c.recutReport;
  {
    // Which chart placement rebuilt the atlases (parents built in this run): stages/pack on the
    // GPU when CUDA is built in and a device is present, else its CPU path (same placements).
    json pk = {{"packer", c.cfg.lod.packer}, {"gpu_available", pack::cudaAvailable()}};
    if (c.packQueue) {
      const PackQueueStats q = c.packQueue->stats();
      pk["queue"] = {{"batches", q.batches}, {"sets", q.sets}, {"largest_batch", q.largestBatch},
                     {"mean_batch", q.batches ? double(q.sets) / double(q.batches) : 0.0}, {"pack_seconds", q.packSeconds}};
    } else {
      pk["queue"] = nullptr;
    }
    json paths = json::object();
    for (const auto& [path, n] : c.packPaths) paths[path] = n;
    pk["atlases_by_path"] = paths;
    // Per atlas rebuilt in this run: net utilization (rasterized chart texels without gutter / page
    // texels) and its bound whatever the packing (stages/pack PackStats), overall texel-weighted.
    json atlases = json::array();
    double net = 0, bound = 0, texels = 0;
    for (const auto& [key, a] : c.atlases) {
      atlases.push_back({{"node", key.name()}, {"level", key.level}, {"charts", a.charts}, {"pages", a.pages},
                         {"texels", a.texels}, {"net_utilization", a.net}, {"net_bound", a.netBound},
                         {"coverage", a.coverage}});
      net += a.net * double(a.texels), bound += a.netBound * double(a.texels), texels += double(a.texels);
    }
    pk["atlases"] = atlases;
    pk["net_utilization"] = texels > 0 ? json(net / texels) : json();
    pk["net_bound"] = texels > 0 ? json(bound / texels) : json();
    report["pack"] = pk;
  }
  if (c.cfg.lod.simplifyBorders)  // the parents built in this run; "left" may open T-junctions to a neighbour
    report["simplify_borders"] = {{"side_vertices", c.borderPositions}, {"removed", c.borderRemoved}, {"left", c.borderLeft}, {"unchecked", c.borderUnchecked}};
  if (c.cfg.exportOptions.rebakeLeaves) {  // the leaves exported in this run, re-atlased
    json leaves = json::array();
    std::uint64_t before = 0, after = 0;
    for (const auto& [key, v] : c.rebaked) {
      leaves.push_back({{"node", key.name()}, {"texels_before", v.first}, {"texels", v.second.texels},
                        {"charts", v.second.charts}, {"net_utilization", v.second.net}, {"coverage", v.second.coverage}});
      before += v.first, after += v.second.texels;
    }
    report["rebake_leaves"] = {{"leaves", leaves}, {"texels_before", before}, {"texels", after}};
  }
  report["budget_bytes"] = c.cfg.budget.memoryBytes;
  report["peak_in_flight_bytes"] = c.stats.peakInFlightBytes;
  report["budget_wait_seconds"] = c.stats.budgetWaitSeconds;
  report["peak_rss_bytes"] = std::max(c.peakRss, peakRssBytes());
  report["store_bytes"] = c.store.usedBytes();
  report["wall_seconds"] = wallSeconds;
  report["ok"] = c.summary.ok;
  {
    fs::create_directories(fs::path(c.cfg.report).parent_path());
    std::ofstream o(c.cfg.report);
    o << report.dump(2) << "\n";
  }
  if (!c.cfg.trace.empty()) {
    std::ofstream o(c.cfg.trace);
    o << c.profiler.traceJson().dump() << "\n";
  }
}

}  // namespace citylod::build

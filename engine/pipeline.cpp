// The build pipeline: ingest -> lod -> export over the LMDB store, on the streaming executor.
//
// Stage registry (one place): name, concurrency class, working-set estimator, work function.
// The stage options are parsed in engine/config.cpp; the stage code in stages/ knows nothing
// of the store, the graph or the engine.
#include "engine/pipeline.h"

#include <spdlog/spdlog.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <set>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include "engine/profile.h"
#include "engine/scheduler.h"
#include "stages/export/export.h"
#include "stages/ingest/ingest.h"
#include "stages/lod/lod.h"
#include "storage/tile_store.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace citylod {

namespace {

enum StageId : std::uint32_t { kIngest = 0, kLod = 1, kExport = 2, kStageCount = 3 };

struct BuildContext {
  const RunConfig& cfg;
  TileStore& store;
  IngestPlan plan;
  std::map<TileKey, SourceRecord> sources;
  std::map<TileKey, int> pendingChildren;  ///< internal node -> children not finished yet
  std::set<TileKey> internal;
  std::array<std::string, kStageCount> hash;
  Profiler profiler;
  std::shared_ptr<spdlog::logger> log;
  std::atomic<std::size_t> failed{0};
  std::atomic<std::size_t> doneCount[kStageCount]{};
  std::size_t totalCount[kStageCount]{};
  std::mutex failMu;
  std::vector<json> failures;

  BuildContext(const RunConfig& c, TileStore& s, bool trace) : cfg(c), store(s), profiler({"ingest", "lod", "export"}, trace) {}

  void fail(const char* stage, const TileKey& key, const Diagnostics& d) {
    ++failed;
    const std::string text = d.summary();
    store.write([&](WriteTxn& t) { t.putFailure(stage, key, text); });
    for (const auto& item : d.items)
      if (item.severity == Severity::Error) log->error("{} {}: {}{}", stage, key.name(), item.file.empty() ? "" : item.file + ": ", item.message);
    std::lock_guard lk(failMu);
    failures.push_back({{"stage", stage}, {"node", key.name()}, {"message", text}});
    if (cfg.stopOnError) throw std::runtime_error(std::string(stage) + " failed on " + key.name() + ":\n" + text);
  }
  bool isDone(std::uint32_t stage, const TileKey& key, const char* name) {
    auto r = store.read().getDone(name, key);
    return r && r->configHash == hash[stage];
  }
};

// ---- ingest ---------------------------------------------------------------------------

std::size_t estimateIngest(BuildContext& c, const TileKey& k) { return estimateReadBytes(c.sources.at(k)); }

void runIngest(BuildContext& c, const TileKey& k) {
  Profiler::Scope scope(c.profiler, kIngest, "ingest " + k.name());
  if (c.isDone(kIngest, k, "ingest")) {
    scope.finish(0, 0, false, true);
    return;
  }
  const SourceRecord& src = c.sources.at(k);
  IngestResult r = readTile(src, c.plan, c.cfg.ingest);
  for (const auto& d : r.diagnostics.items)
    if (d.severity == Severity::Warning) c.log->warn("ingest {}: {}: {}", src.name, d.file, d.message);
  if (r.diagnostics.hasErrors()) {
    c.fail("ingest", k, r.diagnostics);
    scope.finish(src.inputBytes, 0, true, false);
    return;
  }
  NodeInfo info;
  info.key = k;
  info.geometricError = 0;
  info.contentBounds = r.mesh.bounds();
  info.subtreeBounds = info.contentBounds;
  info.triangles = r.mesh.triangleCount();
  info.sourceTriangles = info.triangles;
  info.textureCount = std::uint32_t(r.mesh.textures.size());
  for (const auto& t : r.mesh.textures) info.texels += std::uint64_t(t.width) * t.height;
  info.source = src.name;
  const std::size_t out = r.mesh.storedBytes();
  c.store.write([&](WriteTxn& t) {
    t.putNode(info, r.mesh);
    t.eraseFailure("ingest", k);
    t.putDone("ingest", k, DoneRecord{c.hash[kIngest], out});
  });
  scope.finish(src.inputBytes, out, false, false);
}

// ---- lod ------------------------------------------------------------------------------

std::size_t estimateLod(BuildContext& c, const TileKey& k) {
  std::vector<NodeInfo> children;
  auto txn = c.store.read();
  for (int i = 0; i < 4; ++i)
    if (auto n = txn.getNode(k.child(i))) children.push_back(*n);
  return estimateParentBytes(children);
}

void runLod(BuildContext& c, const TileKey& k) {
  Profiler::Scope scope(c.profiler, kLod, "lod " + k.name());
  if (c.isDone(kLod, k, "lod")) {
    scope.finish(0, 0, false, true);
    return;
  }
  std::vector<std::pair<NodeInfo, Mesh>> children;
  std::uint64_t in = 0;
  {
    auto txn = c.store.read();
    for (int i = 0; i < 4; ++i) {
      auto info = txn.getNode(k.child(i));
      if (!info) continue;
      auto mesh = c.cfg.runs("lod") ? txn.getMesh(k.child(i), true) : std::optional<Mesh>(Mesh{});
      if (!mesh) continue;
      in += mesh->storedBytes();
      children.emplace_back(*info, std::move(*mesh));
    }
  }
  if (children.empty()) {  // every tile below failed: no node here
    c.store.write([&](WriteTxn& t) { t.putDone("lod", k, DoneRecord{c.hash[kLod], 0}); });
    scope.finish(0, 0, false, false);
    return;
  }
  NodeInfo info;
  Mesh mesh;
  if (c.cfg.runs("lod")) {
    std::vector<NodeInfo> childInfos;
    for (const auto& ch : children) childInfos.push_back(ch.first);
    LodResult r = buildParent(k, std::move(children), c.plan.frame, c.cfg.lod);
    for (const auto& d : r.diagnostics.items)
      if (d.severity == Severity::Warning) c.log->warn("lod {}: {}", k.name(), d.message);
    if (r.diagnostics.hasErrors()) {
      c.fail("lod", k, r.diagnostics);
      // Keep the tree whole: an empty grouping node stands in, so its children still stream.
      NodeInfo empty;
      empty.key = k;
      for (const auto& ci : childInfos) {
        empty.subtreeBounds.extend(ci.subtreeBounds);
        empty.geometricError = std::max(empty.geometricError, ci.geometricError);
        empty.sourceTriangles += ci.sourceTriangles;
        empty.childMask |= std::uint8_t(1u << ci.key.childIndex());
      }
      // Positive, so viewers refine into the children (an empty node shows nothing).
      empty.geometricError = std::max(empty.geometricError, c.plan.frame.nodeSize(k.level) / 16.0);
      c.store.write([&](WriteTxn& t) { t.putNode(empty, Mesh{}); });
      scope.finish(in, 0, true, false);
      return;
    }
    info = r.info;
    mesh = std::move(r.mesh);
  } else {
    // No rebuilt levels: an empty node that only groups its children.
    info.key = k;
    for (auto& [ci, cm] : children) {
      info.subtreeBounds.extend(ci.subtreeBounds);
      info.geometricError = std::max(info.geometricError, ci.geometricError);
      info.sourceTriangles += ci.sourceTriangles;
      info.childMask |= std::uint8_t(1u << ci.key.childIndex());
    }
    const auto& b = info.subtreeBounds;
    info.geometricError = std::max(info.geometricError,
                                   std::max(b.max[0] - b.min[0], b.max[1] - b.min[1]) / 16.0);
  }
  const std::size_t out = mesh.storedBytes();
  c.store.write([&](WriteTxn& t) {
    t.putNode(info, mesh);
    t.eraseFailure("lod", k);
    t.putDone("lod", k, DoneRecord{c.hash[kLod], out});
  });
  scope.finish(in, out, false, false);
}

// ---- export ---------------------------------------------------------------------------

std::size_t estimateExport(BuildContext& c, const TileKey& k) {
  auto n = c.store.read().getNode(k);
  if (!n) return 1 << 20;
  return std::size_t(n->texels) * 4 + std::size_t(n->triangles) * 120 + (4u << 20);
}

void writeFileAtomic(const fs::path& path, const std::vector<std::uint8_t>& bytes) {
  fs::create_directories(path.parent_path());
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream o(tmp, std::ios::binary | std::ios::trunc);
    o.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
    if (!o) throw std::runtime_error(tmp.string() + ": cannot write (disk full?)");
  }
  fs::rename(tmp, path);
}

void runExport(BuildContext& c, const TileKey& k) {
  Profiler::Scope scope(c.profiler, kExport, "export " + k.name());
  if (c.isDone(kExport, k, "export") && fs::exists(fs::path(c.cfg.output) / contentPath(k, c.cfg.exportOptions))) {
    scope.finish(0, 0, false, true);
    return;
  }
  auto txn = c.store.read();
  auto info = txn.getNode(k);
  if (!info || info->triangles == 0) {
    scope.finish(0, 0, false, false);
    return;
  }
  auto mesh = txn.getMesh(k, true);
  Diagnostics d;
  std::vector<std::uint8_t> bytes;
  if (mesh) bytes = encodeNode(*mesh, c.cfg.exportOptions, d);
  else d.error(k.name(), "node mesh missing from the store");
  if (d.hasErrors() || bytes.empty()) {
    if (!d.hasErrors()) d.error(k.name(), "encoder produced no bytes");
    c.fail("export", k, d);
    scope.finish(0, 0, true, false);
    return;
  }
  writeFileAtomic(fs::path(c.cfg.output) / contentPath(k, c.cfg.exportOptions), bytes);
  c.store.write([&](WriteTxn& t) {
    t.eraseFailure("export", k);
    t.putDone("export", k, DoneRecord{c.hash[kExport], bytes.size()});
  });
  scope.finish(mesh ? mesh->storedBytes() : 0, bytes.size(), false, false);
}

struct StageEntry {
  const char* name;
  std::size_t concurrency;  ///< 0 = as many as threads and budget allow
  std::size_t (*estimate)(BuildContext&, const TileKey&);
  void (*run)(BuildContext&, const TileKey&);
};

/// The registry table: the one place stages are wired into the engine.
const StageEntry kRegistry[kStageCount] = {
    {"ingest", 0, estimateIngest, runIngest},
    {"lod", 0, estimateLod, runLod},
    {"export", 0, estimateExport, runExport},
};

// Invalidates finished work whose options changed since it was done.
void invalidateChanged(BuildContext& c) {
  auto txn = c.store.read();
  std::vector<std::uint32_t> changed;
  bool downstream = false;
  for (std::uint32_t s = 0; s < kStageCount; ++s) {
    auto old = txn.getMeta(std::string("hash.") + kRegistry[s].name);
    if (downstream || (old && *old != c.hash[s])) {
      if (old) changed.push_back(s);
      downstream = true;
    }
  }
  if (changed.empty()) return;
  const auto nodes = txn.listNodes();
  for (auto s : changed) {
    std::size_t n = 0;
    for (const auto& info : nodes)
      if (txn.getDone(kRegistry[s].name, info.key)) ++n;
    c.log->warn("config changed since the last run: stage '{}' redoes its {} finished item(s)", kRegistry[s].name, n);
  }
  txn = c.store.read();
  c.store.write([&](WriteTxn& t) {
    for (auto s : changed)
      for (const auto& info : nodes) t.eraseDone(kRegistry[s].name, info.key);
  });
}

}  // namespace

BuildSummary runBuild(const RunConfig& cfg, std::shared_ptr<spdlog::logger> log) {
  const auto t0 = std::chrono::steady_clock::now();
  BuildSummary summary;
  fs::create_directories(cfg.output);
  {
    std::ofstream o(fs::path(cfg.output) / "config.resolved.yaml");
    o << resolvedConfigYaml(cfg);
  }
  TileStore::Options so;
  so.path = cfg.store;
  auto store = TileStore::open(so);
  BuildContext c(cfg, *store, !cfg.trace.empty());
  c.log = log;
  for (std::uint32_t s = 0; s < kStageCount; ++s) c.hash[s] = stageConfigHash(cfg, kRegistry[s].name);

  log->info("planning input {}", cfg.input);
  c.plan = planInput(cfg.input, cfg.ingest);
  for (const auto& d : c.plan.diagnostics.items) {
    if (d.severity == Severity::Error) log->error("{}: {}", d.file, d.message);
    else if (d.severity == Severity::Warning) log->warn("{}: {}", d.file, d.message);
  }
  if (c.plan.diagnostics.hasErrors() && c.plan.sources.empty())
    throw std::runtime_error("cannot read the input:\n" + c.plan.diagnostics.summary());
  if (c.plan.sources.empty()) throw std::runtime_error(cfg.input + ": no input tiles found");
  log->info("{} input: {} tiles, leaf level {}, {}", c.plan.format, c.plan.sources.size(), c.plan.frame.leafLevel,
            c.plan.georef.valid ? fmt::format("origin {:.5f}E {:.5f}N", c.plan.georef.longitudeDeg, c.plan.georef.latitudeDeg)
                                : std::string("not georeferenced"));

  invalidateChanged(c);
  for (const auto& s : c.plan.sources) c.sources[s.key] = s;
  for (const auto& s : c.plan.sources) {
    TileKey k = s.key;
    while (k.level > 0) {
      k = k.parent();
      c.internal.insert(k);
    }
  }
  {
    std::set<TileKey> childSeen;
    for (const auto& s : c.plan.sources) {
      TileKey k = s.key;
      while (k.level > 0) {
        if (!childSeen.insert(k).second) break;
        ++c.pendingChildren[k.parent()];
        k = k.parent();
      }
    }
  }
  c.store.write([&](WriteTxn& t) {
    json manifest = {{"format_version", 1}, {"input", cfg.input}, {"format", c.plan.format},
                     {"tiles", c.plan.sources.size()},
                     {"frame", {{"origin", {c.plan.frame.originX, c.plan.frame.originY}},
                                {"root_size", c.plan.frame.rootSize}, {"leaf_level", c.plan.frame.leafLevel}}},
                     {"georef", {{"valid", c.plan.georef.valid}, {"srs", c.plan.georef.srs},
                                 {"longitude", c.plan.georef.longitudeDeg}, {"latitude", c.plan.georef.latitudeDeg},
                                 {"height", c.plan.georef.height}}}};
    t.putMeta("manifest", manifest.dump());
    for (std::uint32_t s = 0; s < kStageCount; ++s) t.putMeta(std::string("hash.") + kRegistry[s].name, c.hash[s]);
    for (const auto& s : c.plan.sources) t.putSource(s);
  });

  c.totalCount[kIngest] = c.sources.size();
  c.totalCount[kLod] = c.internal.size();
  c.totalCount[kExport] = cfg.runs("export") ? c.sources.size() + c.internal.size() : 0;

  std::vector<StageSpec> specs;
  for (std::uint32_t s = 0; s < kStageCount; ++s) {
    const StageEntry& e = kRegistry[s];
    specs.push_back({e.name, e.concurrency, [&c, &e, s](const Job& j) {
                       e.run(c, j.key);
                       ++c.doneCount[s];
                     }});
  }
  StreamingExecutor exec(std::move(specs), cfg.budget.memoryBytes, cfg.budget.threads);
  std::mutex pendMu;
  std::size_t peakRss = 0;
  exec.onComplete([&](const Job& j) {
    std::vector<Job> next;
    if (cfg.runs("export") && j.stage != kExport) next.push_back({kExport, j.key, estimateExport(c, j.key)});
    if (j.stage != kExport && j.key.level > 0) {
      const TileKey p = j.key.parent();
      std::lock_guard lk(pendMu);
      if (--c.pendingChildren[p] == 0) next.push_back({kLod, p, estimateLod(c, p)});
    }
    return next;
  });
  exec.onTick(
      [&] {
        peakRss = std::max(peakRss, currentRssBytes());
        log->info("progress: ingest {}/{}  lod {}/{}  export {}/{}  in flight {:.0f}/{:.0f} MiB  rss {:.0f} MiB",
                  c.doneCount[kIngest].load(), c.totalCount[kIngest], c.doneCount[kLod].load(),
                  c.totalCount[kLod], c.doneCount[kExport].load(), c.totalCount[kExport],
                  double(exec.inFlightBytes()) / 1048576.0, double(cfg.budget.memoryBytes) / 1048576.0,
                  double(currentRssBytes()) / 1048576.0);
      },
      std::chrono::milliseconds(2000));

  std::vector<Job> initial;
  for (const auto& [k, s] : c.sources) initial.push_back({kIngest, k, estimateIngest(c, k)});
  const ExecutorStats stats = exec.run(std::move(initial));
  for (std::uint32_t s = 0; s < kStageCount; ++s) c.profiler.setWait(s, stats.stageWaitSeconds[s]);

  // tileset.json from the store: every node with its final info; nodes that failed export lose content.
  auto txn = store->read();
  std::vector<NodeInfo> nodes = txn.listNodes();
  std::map<int, json> levels;
  for (auto& n : nodes) {
    if (n.triangles > 0 && cfg.runs("export") && txn.getFailure("export", n.key)) n.triangles = 0;
    auto& L = levels[n.key.level];
    if (L.is_null()) L = {{"nodes", 0}, {"triangles", 0}, {"texels", 0}, {"bytes", 0}};
    L["nodes"] = L["nodes"].get<std::uint64_t>() + 1;
    L["triangles"] = L["triangles"].get<std::uint64_t>() + n.triangles;
    L["texels"] = L["texels"].get<std::uint64_t>() + n.texels;
    if (auto d = txn.getDone("export", n.key)) L["bytes"] = L["bytes"].get<std::uint64_t>() + d->outputBytes;
  }
  const auto failures = txn.listFailures();
  txn = store->read();
  summary.tilesetPath = (fs::path(cfg.output) / "tileset.json").string();
  if (cfg.runs("export")) {
    // Content files the tileset no longer references are stale output of an earlier run (the
    // content format changed, e.g. export.b3dm toggled, or the node lost its content): remove
    // them so the folder equals a fresh build's.
    ExportOptions other = cfg.exportOptions;
    other.b3dm = !other.b3dm;
    for (const auto& n : nodes) {
      std::error_code ec;
      const fs::path stale = fs::path(cfg.output) / contentPath(n.key, other);
      const fs::path mine = fs::path(cfg.output) / contentPath(n.key, cfg.exportOptions);
      fs::remove(stale, ec);
      fs::remove(stale.string() + ".tmp", ec);
      if (n.triangles == 0) {
        fs::remove(mine, ec);
        fs::remove(mine.string() + ".tmp", ec);
      }
    }
    const std::string js = buildTilesetJson(nodes, c.plan.georef, cfg.exportOptions);
    std::vector<std::uint8_t> bytes(js.begin(), js.end());
    writeFileAtomic(summary.tilesetPath, bytes);
  }

  summary.tiles = c.sources.size();
  summary.failedTiles = 0;
  for (const auto& [stage, key, msg] : failures)
    if (stage == "ingest") ++summary.failedTiles;
  summary.nodes = nodes.size();
  summary.levels = int(levels.size());
  summary.ok = failures.empty();
  summary.reportPath = cfg.report;

  json report;
  report["citylod_version"] = "0.1.0";
  report["config"] = resolvedConfigYaml(cfg);
  report["input"] = {{"path", cfg.input}, {"format", c.plan.format}, {"tiles", c.sources.size()}};
  report["georeference"] = {{"valid", c.plan.georef.valid}, {"srs", c.plan.georef.srs},
                            {"longitude", c.plan.georef.longitudeDeg}, {"latitude", c.plan.georef.latitudeDeg},
                            {"height", c.plan.georef.height}};
  json st = json::array();
  for (const auto& p : c.profiler.stages())
    st.push_back({{"name", p.name}, {"items", p.items}, {"skipped", p.skipped}, {"failed", p.failed},
                  {"bytes_in", p.bytesIn}, {"bytes_out", p.bytesOut}, {"wall_seconds", p.wallSeconds},
                  {"cpu_seconds", p.cpuSeconds}, {"wait_seconds", p.waitSeconds}});
  report["stages"] = st;
  json lv = json::array();
  for (auto& [l, v] : levels) {
    v["level"] = l;
    lv.push_back(v);
  }
  report["levels"] = lv;
  json fl = json::array();
  for (const auto& [stage, key, msg] : failures) fl.push_back({{"stage", stage}, {"node", key.name()}, {"message", msg}});
  report["failures"] = fl;
  report["budget_bytes"] = cfg.budget.memoryBytes;
  report["peak_in_flight_bytes"] = stats.peakInFlightBytes;
  report["budget_wait_seconds"] = stats.budgetWaitSeconds;
  report["peak_rss_bytes"] = std::max(peakRss, peakRssBytes());
  report["store_bytes"] = store->usedBytes();
  report["wall_seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  report["ok"] = summary.ok;
  {
    fs::create_directories(fs::path(cfg.report).parent_path());
    std::ofstream o(cfg.report);
    o << report.dump(2) << "\n";
  }
  if (!cfg.trace.empty()) {
    std::ofstream o(cfg.trace);
    o << c.profiler.traceJson().dump() << "\n";
  }
  return summary;
}

}  // namespace citylod

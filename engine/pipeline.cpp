// `citylod build`: the phase registry and the run (runBuild). The phases are the unit the design
// names; each is one registry entry below: its options (the phase whose hash its completion records
// carry), the store records it reads and writes, when it runs, and its work. runBuild checks the
// output folder, reads the plan and the tree, and runs the registry in order:
//
//   ingest  every input tile read into a leaf node; with no leaf phase due, the lod jobs of the
//           parents stream behind it on the same executor (a parent starts when its children are
//           done, while other tiles are still read);
//   recut   the leaves re-cut into the quadtree's cells (ingest.recut; engine/recut_phase);
//   stitch  the leaves' shared borders made identical (stitch.*; engine/stitch_phase);
//   colour  cross-tile colour balancing of the leaves (colour.*; engine/colour_phase);
//   lod     the parents held back while a leaf phase ran (the tree phase's second half);
//   merge   the output tree from the finished LOD tree (merge.*; stages/merge): "merge.plan";
//   export  one job per output tile with content, then tileset.json (export.*).
//
// The executor's stages (ingest, lod, export jobs) are engine/tree_phase.cpp and
// engine/export_phase.cpp; the leaf phases engine/leaf_phases.cpp (stitch and colour share one
// driver: engine/leaf_phase.h); what they share engine/build_context.h; the report
// engine/build_report.cpp.
//
// Resume and rerun: every job's output and its completion record (its phase's options hash and the
// identities of its inputs) go in one transaction, so a killed run redoes only what was not
// committed and a changed, added, removed or repaired tile redoes itself and every node above it;
// nodes of tiles gone from the input are dropped. The output folder is locked for the whole run
// (<output>/.lock), and a store that belongs to another input is refused unless BuildScope::force
// starts it fresh.
#include "engine/pipeline.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <set>

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "engine/build_context.h"
#include "engine/colour_phase.h"
#include "engine/recut_phase.h"
#include "engine/stitch_phase.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace citylod {

namespace build {

int BuildContext::topLevel(const TileKey& k) const {
  if (!part()) return 0;
  for (const auto& r : scope.roots)
    if (k.level >= r.level && (k.x >> (k.level - r.level)) == r.x && (k.y >> (k.level - r.level)) == r.y) return r.level;
  return -1;
}

namespace {

// Invalidates finished work whose options changed since it was done.
void invalidateChanged(BuildContext& c) {
  auto txn = c.store.read();
  std::vector<std::uint32_t> changed;
  bool downstream = false;
  for (std::uint32_t s = 0; s < kStageCount; ++s) {
    auto old = txn.getMeta(std::string("hash.") + stageName(s));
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
      if (txn.getDone(stageName(s), info.key)) ++n;
    c.log->warn("config changed since the last run: stage '{}' redoes its {} finished item(s)", stageName(s), n);
  }
  txn = c.store.read();
  c.store.write([&](WriteTxn& t) {
    for (auto s : changed)
      for (const auto& info : nodes) t.eraseDone(stageName(s), info.key);
  });
}

/// Drops what belongs to no node of this run's tree (tiles gone from the input, or moved to other
/// keys): their nodes, meshes and textures, source records, completion and failure records, so
/// the store, the merge pass and the output equal a fresh build's.
void dropStale(BuildContext& c) {
  auto inTree = [&](const TileKey& k) { return c.sources.count(k) || c.internal.count(k) || c.recutKeep.count(k); };
  auto txn = c.store.read();
  std::vector<TileKey> nodes, sources;
  std::vector<std::pair<std::string, TileKey>> done, failed;
  std::set<std::string> goneTiles;
  for (const auto& n : txn.listNodes())
    if (!inTree(n.key)) nodes.push_back(n.key);
  for (const auto& s : txn.listSources())
    if (!c.sources.count(s.key)) {
      sources.push_back(s.key);
      goneTiles.insert(s.name);
    }
  for (auto& [stage, key] : txn.listDone())
    if (!inTree(key)) done.emplace_back(stage, key);
  for (auto& [stage, key, msg] : txn.listFailures())
    if (!inTree(key)) failed.emplace_back(stage, key);
  txn = c.store.read();
  if (nodes.empty() && sources.empty() && done.empty() && failed.empty()) return;
  for (const auto& s : c.plan.sources) goneTiles.erase(s.name);  // moved to another key: not gone
  std::string names;
  for (const auto& n : goneTiles) names += (names.empty() ? "" : ", ") + n;
  c.log->warn("input changed since the last run: {} tile(s) gone{}{}; {} node(s) of them dropped", goneTiles.size(),
              names.empty() ? "" : ": ", names.size() > 300 ? names.substr(0, 300) + " ..." : names, nodes.size());
  c.store.write([&](WriteTxn& t) {
    for (const auto& k : nodes) t.eraseNode(k);
    for (const auto& k : sources) t.eraseSource(k);
    for (const auto& [stage, k] : done) t.eraseDone(stage, k);
    for (const auto& [stage, k] : failed) t.eraseFailure(stage, k);
  });
}

/// The exclusive lock on an output folder, held for the whole build: flock on `<output>/.lock`,
/// which holds the holder's PID while it runs (emptied when it ends, so the folder's files equal
/// any other build's). The kernel releases it when the process dies (SIGKILL included).
class OutputLock {
 public:
  explicit OutputLock(const fs::path& dir) : path_(dir / ".lock") {
    fd_ = ::open(path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd_ < 0) throw OutputError(path_.string() + ": cannot open the output folder's lock file: " + std::strerror(errno));
    if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
      const int err = errno;
      std::string holder;
      if (err == EWOULDBLOCK) {
        char buf[32] = {};
        const ssize_t n = ::pread(fd_, buf, sizeof buf - 1, 0);
        if (n > 0) holder = std::string(buf, std::size_t(n));
        while (!holder.empty() && (holder.back() == '\n' || holder.back() == ' ')) holder.pop_back();
      }
      ::close(fd_);
      if (err != EWOULDBLOCK) throw OutputError(path_.string() + ": cannot lock the output folder: " + std::strerror(err));
      throw ConfigError("output folder " + dir.string() + " is in use by another build (" +
                        (holder.empty() ? std::string("a process") : "PID " + holder) + " holds " + path_.string() +
                        "): wait for it to end, or build into another output folder");
    }
    const std::string pid = std::to_string(::getpid()) + "\n";
    if (::ftruncate(fd_, 0) != 0 || ::pwrite(fd_, pid.data(), pid.size(), 0) != ssize_t(pid.size())) {
      // The lock holds without the PID; a refused build then names "a process".
    }
  }
  ~OutputLock() {
    if (::ftruncate(fd_, 0) != 0) {
    }
    ::close(fd_);  // releases the lock
  }
  OutputLock(const OutputLock&) = delete;
  OutputLock& operator=(const OutputLock&) = delete;

 private:
  fs::path path_;
  int fd_ = -1;
};

/// Another input's store in this output folder: refused (exit 2) before anything is written. The
/// store's input is its manifest's path and format; the same production with tiles added or
/// removed is the same input (a change), but one sharing no tile name with the store's is not.
void checkSameInput(BuildContext& c) {
  auto txn = c.store.read();
  const auto text = txn.getMeta("manifest");
  if (!text) return;  // a new store, or one killed before its first manifest
  json m;
  try {
    m = json::parse(*text);
  } catch (const std::exception&) {
    return;
  }
  const std::string oldInput = m.value("input", std::string());
  const std::string oldFormat = m.value("format", std::string());
  auto canon = [](const std::string& p) {
    std::error_code ec;
    const fs::path q = fs::weakly_canonical(fs::absolute(p), ec);
    return ec ? fs::path(p).lexically_normal().string() : q.string();
  };
  std::string why;
  if (!oldInput.empty() && canon(oldInput) != canon(c.cfg.input)) why = "another input path";
  else if (!oldFormat.empty() && oldFormat != c.plan.format) why = "another format (" + oldFormat + ", now " + c.plan.format + ")";
  else {
    const auto stored = txn.listSources();
    std::set<std::string> now;
    for (const auto& s : c.plan.sources) now.insert(s.name);
    if (!stored.empty() && std::none_of(stored.begin(), stored.end(), [&](const SourceRecord& s) { return now.count(s.name); }))
      why = "no tile name in common";
  }
  if (why.empty()) return;
  throw ConfigError("output folder " + c.cfg.output + " holds the build of another input: " + oldInput + " (" +
                    std::to_string(m.value("tiles", 0)) + " tiles, store " + c.cfg.store + "); this build's input is " +
                    c.cfg.input + " (" + std::to_string(c.plan.sources.size()) + " tiles; " + why +
                    "). Use --force to start this output folder fresh (its store and the tiles it wrote are removed), "
                    "or build into another output folder");
}

/// --force: the output folder starts fresh: the store, the content files, tileset.json and the
/// report go (nothing else of the folder is touched).
void startFresh(const RunConfig& cfg, spdlog::logger& log) {
  std::error_code ec;
  const fs::path out(cfg.output);
  bool any = false;
  for (const fs::path& p : {fs::path(cfg.store), out / "tiles", out / "tileset.json", fs::path(cfg.report)}) {
    if (!fs::exists(p, ec)) continue;
    any = true;
    fs::remove_all(p, ec);
    if (ec) throw OutputError(p.string() + ": cannot remove (--force): " + ec.message());
  }
  if (any) log.warn("--force: {} starts fresh (its store, tiles, tileset.json and report removed)", cfg.output);
}

/// --repair: the store with every damaged record dropped (with the nodes they belong to), said in
/// the log.
std::unique_ptr<TileStore> openRepaired(const TileStore::Options& so, spdlog::logger& log) {
  TileStore::RepairReport rep;
  auto store = TileStore::openRepaired(so, rep);
  if (rep.damaged.empty()) {
    log.info("--repair: every record of the store checks; nothing to repair");
    return store;
  }
  for (std::size_t i = 0; i < rep.damaged.size() && i < 10; ++i) log.warn("--repair: damaged: {}", rep.damaged[i]);
  if (rep.damaged.size() > 10) log.warn("--repair: ... {} damaged in all", rep.damaged.size());
  if (rep.startedFresh) log.warn("--repair: the store starts fresh ({}): everything is built again", rep.freshReason);
  else log.warn("--repair: {} node(s) dropped with their completion records, {} record(s) kept: they and the nodes above them are built again", rep.droppedNodes, rep.keptRecords);
  return store;
}


// ---- the plan and the tree ---------------------------------------------------------------

/// The input's plan (a part: only the tiles under its roots), checked against the store; the
/// resolved config written; finished work of changed options invalidated; the tree above the
/// tiles; what belongs to no node of it dropped; the manifest and the source records stored.
void planTree(BuildContext& c) {
  const RunConfig& cfg = c.cfg;
  auto& log = *c.log;
  log.info("planning input {}", cfg.input);
  c.plan = planInput(cfg.input, cfg.ingest);
  c.lodLeafLevel = c.plan.frame.leafLevel;
  c.countTolerated(c.plan.diagnostics);
  for (const auto& d : c.plan.diagnostics.items) {
    if (d.severity == Severity::Error) log.error("{}: {}", d.file, d.message);
    else if (d.severity == Severity::Warning) log.warn("{}: {}", d.file, d.message);
  }
  if (c.plan.diagnostics.hasErrors() && c.plan.sources.empty())
    throw ConfigError("cannot read the input:\n" + c.plan.diagnostics.summary());  // exit 2: bad input, not environment
  if (c.plan.sources.empty()) throw ConfigError(cfg.input + ": no input tiles found");
  {
    std::vector<TileKey> keys;
    for (const auto& s : c.plan.sources) keys.push_back(s.key);
    c.setTreeNodes(keys);  // before a part drops the others: their nodes are its neighbours
  }
  if (c.part()) {  // only the tiles under its roots; the tree stops at the roots
    std::erase_if(c.plan.sources, [&](const SourceRecord& s) { return c.topLevel(s.key) < 0; });
    if (c.plan.sources.empty()) throw std::runtime_error(cfg.input + ": no input tiles under this part's subtree roots");
  }
  log.info("{} input: {} tiles, leaf level {}, {}", c.plan.format, c.plan.sources.size(), c.plan.frame.leafLevel,
           c.plan.georef.valid ? fmt::format("origin {:.5f}E {:.5f}N", c.plan.georef.longitudeDeg, c.plan.georef.latitudeDeg)
                               : std::string("not georeferenced"));

  checkSameInput(c);  // before anything of this run is written into the folder
  {
    std::ofstream o(fs::path(cfg.output) / "config.resolved.yaml");
    o << resolvedConfigYaml(cfg);
  }
  invalidateChanged(c);
  for (const auto& s : c.plan.sources) c.sources[s.key] = s;
  std::set<TileKey> childSeen;
  for (const auto& s : c.plan.sources) {
    const int top = c.topLevel(s.key);
    for (TileKey k = s.key; k.level > top; k = k.parent()) c.internal.insert(k.parent());
    for (TileKey k = s.key; k.level > top && childSeen.insert(k).second; k = k.parent()) ++c.pendingChildren[k.parent()];
  }
  c.recutKeep = recutTreeNodes(c.store.read());  // the re-cut phase sorts them out
  dropStale(c);
  c.store.write([&](WriteTxn& t) {
    json manifest = {{"format_version", 1}, {"input", cfg.input}, {"format", c.plan.format},
                     {"tiles", c.plan.sources.size()},
                     {"frame", {{"origin", {c.plan.frame.originX, c.plan.frame.originY}},
                                {"root_size", c.plan.frame.rootSize}, {"leaf_level", c.plan.frame.leafLevel}}},
                     {"georef", {{"valid", c.plan.georef.valid}, {"srs", c.plan.georef.srs},
                                 {"longitude", c.plan.georef.longitudeDeg}, {"latitude", c.plan.georef.latitudeDeg},
                                 {"height", c.plan.georef.height}}}};
    t.putMeta("manifest", manifest.dump());
    for (std::uint32_t s = 0; s < kStageCount; ++s) t.putMeta(std::string("hash.") + stageName(s), c.hash[s]);
    for (const auto& s : c.plan.sources) t.putSource(s);
  });
  c.totalCount[kIngest] = c.sources.size();
  c.totalCount[kLod] = c.internal.size();
  c.totalCount[kExport] = 0;
}

/// Which phases run. A leaf phase (re-cut, stitch, colour) needs every leaf ingested before any
/// parent is built: ingest then runs alone, ready lod jobs are held, the leaf phases run, then the
/// held lod jobs. Each leaf phase also runs, switched off, when an earlier run of this store
/// changed leaves (to put the originals back).
void decidePhases(BuildContext& c) {
  const RunConfig& cfg = c.cfg;
  const BuildScope& scope = c.scope;
  c.balancedBefore = c.store.read().getMeta("colour/graph").has_value();
  if (c.colourPlan() && c.part()) throw std::logic_error("runBuild: the plan's global pass is for a whole build");
  if (scope.colourPlanOut && !cfg.runs("colour"))
    throw std::logic_error("runBuild: the colour plan pass needs colour in the pipeline");
  if (scope.stitchPlanOut && !cfg.stitch.enabled) throw std::logic_error("runBuild: the stitch plan pass needs stitch.enabled");
  c.stitchBefore = stitchedBefore(c.store.read());
  if (cfg.stitch.enabled && c.part() && !scope.stitch)
    throw ConfigError("stitch: a part of a planned build needs the plan's stitch records (stitch.plan): plan again");
  c.stitchRuns = cfg.stitch.enabled || c.stitchBefore;
  if (cfg.ingest.recut == "on" && (c.part() || c.colourPlan()))  // subtree jobs do not re-cut yet
    throw ConfigError("ingest.recut: on is not supported for subtree jobs yet: set ingest.recut: off (or auto) to plan");
  c.recutRuns = !c.part() && !c.colourPlan() && (cfg.ingest.recut != "off" || recutBefore(c.store.read()));
  c.leafBarrier = cfg.runs("colour") || c.balancedBefore || c.colourPlan() || c.stitchRuns || c.recutRuns;
  c.holdLod = c.leafBarrier;
}

// ---- the phases ----------------------------------------------------------------------------

void runIngestPhase(BuildContext& c) {
  std::vector<Job> initial;
  for (const auto& [k, s] : c.sources) initial.push_back({kIngest, k, estimateIngest(c, k)});
  runJobs(c, std::move(initial));
  if (!c.leafBarrier) return;
  auto txn = c.store.read();
  for (const auto& [k, src] : c.sources)
    if (txn.getNode(k)) c.leaves.push_back(k);  // tiles that failed ingest have no node
}

/// The parents held back while the leaf phases ran (and the parents they lead to).
void runHeldLodPhase(BuildContext& c) {
  c.holdLod = false;
  {  // the leaf phases rewrote leaves: their identities are read again
    std::lock_guard lk(c.contentMu);
    c.contentCache.clear();
  }
  if (!c.colourPlan()) runJobs(c, std::move(c.heldLod));  // the plan's global pass stops before lod
  c.heldLod.clear();
}

struct PhaseEntry {
  const char* name;
  Phase options;       ///< the options it reads (its records carry stageConfigHash of this phase)
  const char* reads;   ///< the store records it reads
  const char* writes;  ///< the store records it writes
  bool (*runs)(const BuildContext&);
  void (*run)(BuildContext&);
};

/// The phase registry: the one place phases are wired into the build, in the order they run.
const PhaseEntry kPhases[] = {
    {"ingest", Phase::Ingest, "sources (the plan's tiles) and their files",
     "leaf nodes, done/ingest, failed/ingest (and the streamed lod's)", [](const BuildContext&) { return true; },
     runIngestPhase},
    {"recut", Phase::Ingest, "leaf nodes, recut/*", "recut/src|srch|cut|piece/*, recut/leaves, cell nodes, done/recut",
     [](const BuildContext& c) { return c.recutRuns; }, runRecutPhase},
    {"stitch", Phase::Stitch, "leaf nodes, stitch/*", "stitch/side|pair|corner|orig/*, stitch/state, leaf nodes, done/stitch",
     [](const BuildContext& c) { return c.stitchRuns; }, runStitchPhase},
    {"colour", Phase::Colour, "leaf nodes and textures, colour/*",
     "colour/border|orig/*, colour/graph, leaf textures, done/colour", [](const BuildContext& c) { return c.leafBarrier; },
     runColourPhase},
    {"lod", Phase::Lod, "children's nodes", "parent nodes, done/lod, failed/lod",
     [](const BuildContext& c) { return c.leafBarrier; }, runHeldLodPhase},
    {"merge", Phase::Merge, "every node record", "merge.plan", [](const BuildContext& c) { return !c.subset(); },
     runMergePhase},
    {"export", Phase::Export, "content nodes' meshes and textures, done/export",
     "tiles/**, tileset.json, done/export, failed/export",
     [](const BuildContext& c) { return c.cfg.runs("export") && !c.subset(); }, runExportPhase},
};

/// The build that no input tile could be read in ends with exit 2, naming the first failures.
[[noreturn]] void throwNoTileRead(BuildContext& c) {
  constexpr std::size_t kShown = 5;
  std::string msg = "no input tile could be read (all " + std::to_string(c.sources.size()) +
                    " failed); no tileset written. First failures:";
  std::size_t shown = 0;
  for (const auto& [stage, key, text] : c.store.read().listFailures()) {
    if (stage != "ingest" || !c.sources.count(key) || shown == kShown) continue;
    ++shown;
    msg += "\n  " + text.substr(0, text.find('\n'));  // the first (error) line: "error: FILE: PROBLEM"
  }
  if (c.sources.size() > shown) msg += "\n  ... (" + c.cfg.report + " lists them all)";
  throw ConfigError(msg);
}

/// Before anything is created: the input must exist, the output folder must be writable.
void checkPaths(const RunConfig& cfg) {
  std::error_code ec;
  if (!fs::exists(cfg.input, ec)) throw ConfigError("no such file or folder: " + cfg.input + " (the input)");
  fs::create_directories(cfg.output, ec);
  if (ec) throw ConfigError("cannot create the output folder " + cfg.output + ": " + ec.message());
  if (::access(cfg.output.c_str(), W_OK | X_OK) != 0)
    throw ConfigError("the output folder " + cfg.output + " is not writable: " + std::strerror(errno));
}

}  // namespace

}  // namespace build

BuildSummary runBuild(const RunConfig& cfg, std::shared_ptr<spdlog::logger> log, const BuildScope& scope) {
  using namespace build;
  const auto t0 = std::chrono::steady_clock::now();
  checkPaths(cfg);
  const OutputLock outputLock(cfg.output);  // refused at once while another build writes here
  if (scope.force) {
    if (!scope.roots.empty() || scope.colourPlanOut || scope.stitchPlanOut)
      throw std::logic_error("runBuild: force is for a whole build");
    startFresh(cfg, *log);
  }
  TileStore::Options so;
  so.path = cfg.store;
  auto store = scope.repair ? openRepaired(so, *log) : TileStore::open(so);
  BuildContext c(cfg, *store, scope);
  c.log = log;
  for (std::uint32_t s = 0; s < kStageCount; ++s) c.hash[s] = stageConfigHash(cfg, stageName(s));
  planTree(c);
  decidePhases(c);
  c.summary.tilesetPath = c.subset() ? std::string() : (fs::path(cfg.output) / "tileset.json").string();

  c.progress = std::make_unique<Progress>(&c.profiler, profileStages(), cfg.budget.memoryBytes, log);
  c.progress->setTotal(kIngest, c.totalCount[kIngest]);
  c.progress->setTotal(kLod, c.totalCount[kLod]);
  json phases = json::array();
  for (const PhaseEntry& p : kPhases) {
    const bool runs = p.runs(c);
    const auto tp = std::chrono::steady_clock::now();
    if (runs) p.run(c);
    phases.push_back({{"phase", p.name}, {"options", phaseName(p.options)}, {"ran", runs},
                      {"seconds", std::chrono::duration<double>(std::chrono::steady_clock::now() - tp).count()}});
  }
  c.progress->tick(0);  // a last sample with every job counted
  c.progress->finish();
  c.stats.stageWaitSeconds.resize(kStageCount, 0.0);
  for (std::uint32_t s = 0; s < kStageCount; ++s) c.profiler.setWait(s, c.stats.stageWaitSeconds[s]);
  c.phasesReport = std::move(phases);
  writeReport(c, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  if (c.noTileRead) throwNoTileRead(c);
  return c.summary;
}

}  // namespace citylod

// The build pipeline: ingest -> lod -> merge -> export over the LMDB store, on the streaming executor.
//
// Phases (runBuild):
//   1. the tree phase: ingest every tile and build every parent (lod) on one streaming executor;
//      a parent starts as soon as its children are done, while other tiles are still being read.
//      A phase that must see every leaf before any parent is built (colour balancing) splits it
//      in two: ingest only (ready lod jobs are held back), the phase, then the held lod jobs.
//   2. merge: the depth-first merge pass (stages/merge) computes the output tree from the
//      finished LOD tree; stored as the meta record "merge.plan".
//   3. export: one job per output tile with content (the meshes of its store nodes
//      concatenated), then tileset.json from the output tree.
// Resume: every job's output and its completion record (with the hash of the options it
// depends on; for export also the hash of the output tile's content list) go in one
// transaction, so a killed run redoes only what was not committed.
// Rerun (issue 22): a record counts only while its inputs' identities match too (DoneRecord
// inputHash): ingest the source files (stamp fast path, then content), lod which children exist
// and their stored records (ReadTxn::contentHash), export the content nodes'. A changed, added,
// removed or repaired tile redoes itself and every node above it; nodes of tiles gone from the
// input are dropped. The output folder is locked for the whole run (<output>/.lock), and a store
// that belongs to another input is refused unless BuildScope::force starts it fresh.
//
// Stage registry (one place): name, concurrency class, working-set estimator, work function.
// The stage options are parsed in engine/config.cpp; the stage code in stages/ knows nothing
// of the store, the graph or the engine.
#include "engine/pipeline.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <set>
#include <thread>

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "engine/colour_phase.h"
#include "engine/pack_queue.h"
#include "engine/stitch_phase.h"
#include "engine/recut_phase.h"
#include "engine/profile.h"
#include "engine/progress.h"
#include "engine/scheduler.h"
#include "stages/export/export.h"
#include "stages/ingest/ingest.h"
#include "stages/lod/lod.h"
#include "stages/pack/pack.h"
#include "stages/merge/merge.h"
#include "storage/hash.h"
#include "storage/tile_store.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace citylod {

namespace {

enum StageId : std::uint32_t { kIngest = 0, kLod = 1, kExport = 2, kStageCount = 3 };
/// Profiler index of the colour phase's jobs (a phase of its own, not a registry stage).
constexpr std::size_t kColourProfile = 3;
/// Profiler index of the stitch phase's jobs (engine/stitch_phase).
constexpr std::size_t kStitchProfile = 4;
/// Profiler index of the re-cut phase's jobs (engine/recut_phase).
constexpr std::size_t kRecutProfile = 5;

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
  MergePlan output;                      ///< the output tree (phase 2)
  std::map<TileKey, std::size_t> outputIndex;  ///< output tile key -> index in output.nodes

  nlohmann::json colourReport;  ///< the colour phase's report (null when it did not run)
  nlohmann::json stitchReport;  ///< the stitch phase's report (null when it did not run)
  nlohmann::json recutReport;   ///< the re-cut phase's report (null when it did not run)
  std::set<TileKey> recutKeep;  ///< nodes of an earlier run's re-cut tree (not stale)
  std::vector<TileKey> recutLeaves;  ///< this run's re-cut leaves (empty: the input tiles are the leaves)
  std::map<std::string, std::size_t> packPaths;  ///< rebuilt atlases per chart placement path
  /// The pack queue (lod.pack_queue; null when off) and the lod options that use it.
  std::unique_ptr<PackQueue> packQueue;
  LodOptions lod;

  BuildContext(const RunConfig& c, TileStore& s, bool trace)
      : cfg(c), store(s), profiler({"ingest", "lod", "export", "colour", "stitch", "recut"}, trace), lod(c.lod) {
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

// ---- ingest ---------------------------------------------------------------------------

std::size_t estimateIngest(BuildContext& c, const TileKey& k) { return estimateReadBytes(c.sources.at(k)); }

// ---- input identities (issue 22) -------------------------------------------------------

/// The cheap stamp of a tile's source files: per file its path, then size, mtime, ctime (ns) and
/// inode, or "absent" (3D Tiles sources list their placement as a second "file": it is hashed as
/// text). Any write to a file moves its ctime (which no tool can set back), so an equal stamp
/// means unchanged contents; a different one only means "hash the contents to know".
std::string sourceStamp(const SourceRecord& s) {
  std::string out;
  auto put = [&](std::uint64_t v) { out.append(reinterpret_cast<const char*>(&v), sizeof v); };
  put(s.files.size());
  for (const auto& f : s.files) {
    put(f.size());
    out += f;
    struct stat st {};
    if (::stat(f.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) {
      out += "absent";
      continue;
    }
    put(std::uint64_t(st.st_size));
    put(std::uint64_t(st.st_mtim.tv_sec) * 1000000000ull + std::uint64_t(st.st_mtim.tv_nsec));
    put(std::uint64_t(st.st_ctim.tv_sec) * 1000000000ull + std::uint64_t(st.st_ctim.tv_nsec));
    put(std::uint64_t(st.st_ino));
  }
  return out;
}

/// The identity of a tile's input: its name, format and every source file's path and contents
/// (Hash64, 1 MiB reads; a missing or unreadable file hashes as such, and reading it fails the
/// tile anyway).
std::uint64_t sourceContentHash(const SourceRecord& s) {
  Hash64 h(0x736f75726365ull);  // "source"
  h.str(s.name).str(s.format).u64(s.files.size());
  std::vector<char> buf(1u << 20);
  for (const auto& f : s.files) {
    h.str(f);
    std::FILE* fp = std::fopen(f.c_str(), "rb");
    if (!fp) {
      h.str("absent");
      continue;
    }
    std::uint64_t n = 0;
    for (;;) {
      const std::size_t got = std::fread(buf.data(), 1, buf.size(), fp);
      if (got == 0) break;
      h.bytes(buf.data(), got);
      n += got;
    }
    const bool bad = std::ferror(fp) != 0;
    std::fclose(fp);
    h.u64(n).str(bad ? "unreadable" : "read");
  }
  return h.digest();
}

/// Whether tile `k` is ingested from its files as they are now. An equal stamp is enough; else
/// the files' contents decide (a copied or touched production keeps its work, and the record gets
/// the new stamp). `identity` gets the contents' hash when it was computed.
bool ingestDone(BuildContext& c, const TileKey& k, const SourceRecord& src, std::uint64_t& identity, std::string& stamp) {
  stamp = sourceStamp(src);
  auto r = c.store.read().getDone("ingest", k);
  if (!r || r->configHash != c.hash[kIngest]) return false;
  // A re-cut run moved the ingested mesh out of its node (engine/recut_phase).
  if (!c.store.read().getNode(k) && !recutHoldsSource(c.store.read(), k, r->outputHash)) return false;
  if (r->inputHash != 0 && r->inputStamp == stamp) return true;
  identity = sourceContentHash(src);
  if (identity != r->inputHash) {
    c.log->info("ingest {}: its source files changed since the last run: read again", src.name);
    return false;
  }
  r->inputStamp = stamp;
  c.store.write([&](WriteTxn& t) { t.putDone("ingest", k, *r); });
  return true;
}

/// The identity of a parent's inputs: which children exist and their stored records.
std::uint64_t childrenIdentity(BuildContext& c, const TileKey& k) {
  Hash64 h(0x6368696c6472656eull);  // "children"
  for (int i = 0; i < 4; ++i)
    if (const auto ch = c.contentHash(k.child(i))) h.u64(std::uint64_t(i)).u64(*ch);
  return h.digest();
}

void runIngest(BuildContext& c, const TileKey& k) {
  Profiler::Scope scope(c.profiler, kIngest, "ingest " + k.name());
  const SourceRecord& src = c.sources.at(k);
  std::uint64_t identity = 0;
  std::string stamp;
  if (ingestDone(c, k, src, identity, stamp)) {
    scope.finish(0, 0, false, true);
    return;
  }
  // Identified before reading: a file changed while it is read gets another identity next time.
  if (identity == 0) identity = sourceContentHash(src);
  IngestResult r = readTile(src, c.plan, c.cfg.ingest);
  c.countTolerated(r.diagnostics);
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
  c.forget(k);
  c.store.write([&](WriteTxn& t) {
    t.putNode(info, r.mesh);
    t.eraseFailure("ingest", k);
    t.putDone("ingest", k, DoneRecord{c.hash[kIngest], out, identity, t.contentHash(k).value_or(0), stamp});
  });
  scope.setTriangles(info.triangles);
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
  const std::uint64_t identity = childrenIdentity(c, k);
  if (c.isDone(kLod, k, "lod", identity)) {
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
  c.forget(k);
  if (children.empty()) {  // every tile below failed: no node here (an earlier run's goes)
    c.store.write([&](WriteTxn& t) {
      t.eraseNode(k);
      t.putDone("lod", k, DoneRecord{c.hash[kLod], 0, identity});
    });
    scope.finish(0, 0, false, false);
    return;
  }
  NodeInfo info;
  Mesh mesh;
  if (c.cfg.runs("lod")) {
    std::vector<NodeInfo> childInfos;
    for (const auto& ch : children) childInfos.push_back(ch.first);
    LodResult r = buildParent(k, std::move(children), c.plan.frame, c.lod);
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
      c.forget(k);
      scope.finish(in, 0, true, false);
      return;
    }
    info = r.info;
    mesh = std::move(r.mesh);
    if (!r.packPath.empty()) {
      std::lock_guard lk(c.failMu);
      ++c.packPaths[r.packPath];
    }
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
    t.putDone("lod", k, DoneRecord{c.hash[kLod], out, identity, t.contentHash(k).value_or(0)});
  });
  scope.finish(in, out, false, false);
}

// ---- export ---------------------------------------------------------------------------

std::size_t estimateExport(BuildContext& c, const TileKey& k) {
  auto it = c.outputIndex.find(k);
  if (it == c.outputIndex.end()) return 1 << 20;
  const NodeInfo& n = c.output.nodes[it->second].info;
  return std::size_t(n.texels) * 4 + std::size_t(n.triangles) * 120 + (4u << 20);
}

/// The output folder cannot be written (disk full, permissions): the environment gave out, not
/// the tile; the run stops and can be resumed.
class OutputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

void writeFileAtomic(const fs::path& path, const std::vector<std::uint8_t>& bytes) {
  const fs::path tmp = path.string() + ".tmp";
  try {
    fs::create_directories(path.parent_path());
    {
      std::ofstream o(tmp, std::ios::binary | std::ios::trunc);
      o.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
      o.close();
      if (!o) throw OutputError(tmp.string() + ": cannot write (disk full?)");
    }
    fs::rename(tmp, path);
  } catch (const fs::filesystem_error& e) {
    throw OutputError(path.string() + ": " + e.what());
  }
}

/// Whether the output file is the one the export's completion record says it wrote: its size and
/// its bytes' Hash64 (a truncated, overwritten or missing file is exported again).
bool outputFileIntact(const fs::path& path, const DoneRecord& r) {
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  if (ec || size != r.outputBytes || r.outputHash == 0) return false;
  std::FILE* fp = std::fopen(path.c_str(), "rb");
  if (!fp) return false;
  Hash64 h;
  std::vector<char> buf(1u << 20);
  std::uint64_t n = 0;
  for (std::size_t got; (got = std::fread(buf.data(), 1, buf.size(), fp)) > 0; n += got) h.bytes(buf.data(), got);
  const bool bad = std::ferror(fp) != 0;
  std::fclose(fp);
  return !bad && n == r.outputBytes && h.digest() == r.outputHash;
}

/// The completion hash of an output tile: the export options and what its content is made of.
std::string exportHash(BuildContext& c, const OutputNode& o) { return c.hash[kExport] + "/" + outputNodeHash(o); }

void runExport(BuildContext& c, const TileKey& k) {
  Profiler::Scope scope(c.profiler, kExport, "export " + k.name());
  const OutputNode& o = c.output.nodes.at(c.outputIndex.at(k));
  const std::string hash = exportHash(c, o);
  std::uint64_t identity = 0;  // the stored records of the nodes its content is made of
  {
    Hash64 h(0x636f6e74656e74ull);  // "content"
    for (const auto& ck : o.content) h.u64(c.contentHash(ck).value_or(0));
    identity = h.digest();
  }
  {
    auto r = c.store.read().getDone("export", k);
    if (r && r->configHash == hash && r->inputHash == identity &&
        outputFileIntact(fs::path(c.cfg.output) / contentPath(k, c.cfg.exportOptions), *r)) {
      scope.finish(0, 0, false, true);
      return;
    }
  }
  Diagnostics d;
  std::vector<Mesh> parts;
  std::uint64_t in = 0;
  {
    auto txn = c.store.read();
    for (const auto& ck : o.content) {
      auto mesh = txn.getMesh(ck, true);
      if (!mesh) {
        d.error(k.name(), "node mesh " + ck.name() + " missing from the store");
        break;
      }
      in += mesh->storedBytes();
      parts.push_back(std::move(*mesh));
    }
  }
  std::vector<std::uint8_t> bytes;
  if (!d.hasErrors()) {
    const Mesh mesh = concatenateMeshes(std::move(parts));
    bytes = encodeNode(mesh, c.cfg.exportOptions, d);
  }
  if (d.hasErrors() || bytes.empty()) {
    if (!d.hasErrors()) d.error(k.name(), "encoder produced no bytes");
    c.fail("export", k, d);
    scope.finish(0, 0, true, false);
    return;
  }
  writeFileAtomic(fs::path(c.cfg.output) / contentPath(k, c.cfg.exportOptions), bytes);
  c.store.write([&](WriteTxn& t) {
    t.eraseFailure("export", k);
    t.putDone("export", k, DoneRecord{hash, bytes.size(), identity, Hash64::of(bytes.data(), bytes.size())});
  });
  scope.finish(in, bytes.size(), false, false);
}

// ---- merge ----------------------------------------------------------------------------

/// Phase 2: the output tree from the finished LOD tree (a pure function of the store's node
/// records and the merge options), stored as the meta record "merge.plan".
void planOutput(BuildContext& c) {
  std::vector<MergeInput> inputs;
  {
    auto txn = c.store.read();
    for (auto& n : txn.listNodes()) {
      MergeInput m;
      if (n.triangles > 0) {
        std::uint64_t tex = 0;
        for (std::uint32_t i = 0; i < n.textureCount; ++i)
          if (auto t = txn.getTexture(n.key, std::uint16_t(i))) tex += t->bytes.size();
        m.bytes = estimateContentBytes(tex, n.triangles);
      }
      m.info = std::move(n);
      inputs.push_back(std::move(m));
    }
  }
  c.output = planMerge(inputs, c.cfg.merge);
  c.outputIndex.clear();
  for (std::size_t i = 0; i < c.output.nodes.size(); ++i) c.outputIndex[c.output.nodes[i].info.key] = i;
  const std::string text = planJson(c.output);
  c.store.write([&](WriteTxn& t) { t.putMeta("merge.plan", text); });
  const auto& b = c.output.before;
  const auto& a = c.output.after;
  c.log->info("merge: {} sibling set(s) merged: {} tiles in {} levels -> {} tiles in {} levels, est. {:.1f} -> {:.1f} MiB",
              c.output.merges, b.contents, b.levels, a.contents, a.levels, double(b.bytes) / 1048576.0,
              double(a.bytes) / 1048576.0);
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

}  // namespace

BuildSummary runBuild(const RunConfig& cfg, std::shared_ptr<spdlog::logger> log, const BuildScope& scope) {
  const auto t0 = std::chrono::steady_clock::now();
  BuildSummary summary;
  {  // before anything is created: the input must exist, the output folder must be writable
    std::error_code ec;
    if (!fs::exists(cfg.input, ec)) throw ConfigError("no such file or folder: " + cfg.input + " (the input)");
    fs::create_directories(cfg.output, ec);
    if (ec) throw ConfigError("cannot create the output folder " + cfg.output + ": " + ec.message());
    if (::access(cfg.output.c_str(), W_OK | X_OK) != 0)
      throw ConfigError("the output folder " + cfg.output + " is not writable: " + std::strerror(errno));
  }
  const OutputLock outputLock(cfg.output);  // refused at once while another build writes here
  if (scope.force) {
    if (!scope.roots.empty() || scope.colourPlanOut || scope.stitchPlanOut)
      throw std::logic_error("runBuild: force is for a whole build");
    startFresh(cfg, *log);
  }
  TileStore::Options so;
  so.path = cfg.store;
  auto store = scope.repair ? openRepaired(so, *log) : TileStore::open(so);
  BuildContext c(cfg, *store, !cfg.trace.empty());
  c.log = log;
  for (std::uint32_t s = 0; s < kStageCount; ++s) c.hash[s] = stageConfigHash(cfg, kRegistry[s].name);

  log->info("planning input {}", cfg.input);
  c.plan = planInput(cfg.input, cfg.ingest);
  c.countTolerated(c.plan.diagnostics);
  for (const auto& d : c.plan.diagnostics.items) {
    if (d.severity == Severity::Error) log->error("{}: {}", d.file, d.message);
    else if (d.severity == Severity::Warning) log->warn("{}: {}", d.file, d.message);
  }
  if (c.plan.diagnostics.hasErrors() && c.plan.sources.empty())
    throw ConfigError("cannot read the input:\n" + c.plan.diagnostics.summary());  // exit 2: bad input, not environment
  if (c.plan.sources.empty()) throw ConfigError(cfg.input + ": no input tiles found");
  // A part (scope.roots): only the tiles under its roots; the tree stops at the roots.
  const bool part = !scope.roots.empty();
  auto topLevel = [&](const TileKey& k) -> int {  // the level a tile's ancestors stop at (-1: outside)
    if (!part) return 0;
    for (const auto& r : scope.roots)
      if (k.level >= r.level && (k.x >> (k.level - r.level)) == r.x && (k.y >> (k.level - r.level)) == r.y) return r.level;
    return -1;
  };
  if (part) {
    std::erase_if(c.plan.sources, [&](const SourceRecord& s) { return topLevel(s.key) < 0; });
    if (c.plan.sources.empty()) throw std::runtime_error(cfg.input + ": no input tiles under this part's subtree roots");
  }
  log->info("{} input: {} tiles, leaf level {}, {}", c.plan.format, c.plan.sources.size(), c.plan.frame.leafLevel,
            c.plan.georef.valid ? fmt::format("origin {:.5f}E {:.5f}N", c.plan.georef.longitudeDeg, c.plan.georef.latitudeDeg)
                                : std::string("not georeferenced"));

  checkSameInput(c);  // before anything of this run is written into the folder
  {
    std::ofstream o(fs::path(cfg.output) / "config.resolved.yaml");
    o << resolvedConfigYaml(cfg);
  }
  invalidateChanged(c);
  for (const auto& s : c.plan.sources) c.sources[s.key] = s;
  for (const auto& s : c.plan.sources) {
    TileKey k = s.key;
    while (k.level > topLevel(s.key)) {
      k = k.parent();
      c.internal.insert(k);
    }
  }
  {
    std::set<TileKey> childSeen;
    for (const auto& s : c.plan.sources) {
      TileKey k = s.key;
      while (k.level > topLevel(s.key)) {
        if (!childSeen.insert(k).second) break;
        ++c.pendingChildren[k.parent()];
        k = k.parent();
      }
    }
  }
  c.recutKeep = recutTreeNodes(store->read());  // the re-cut phase sorts them out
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
    for (std::uint32_t s = 0; s < kStageCount; ++s) t.putMeta(std::string("hash.") + kRegistry[s].name, c.hash[s]);
    for (const auto& s : c.plan.sources) t.putSource(s);
  });

  c.totalCount[kIngest] = c.sources.size();
  c.totalCount[kLod] = c.internal.size();
  c.totalCount[kExport] = 0;

  Progress progress(&c.profiler, {"ingest", "lod", "export", "colour", "stitch", "recut"}, cfg.budget.memoryBytes, log);
  progress.setTotal(kIngest, c.totalCount[kIngest]);
  progress.setTotal(kLod, c.totalCount[kLod]);
  std::mutex pendMu;
  std::size_t peakRss = 0;
  ExecutorStats stats;
  stats.stageWaitSeconds.assign(kStageCount, 0.0);
  // Runs `initial` and their follow-ups on a fresh executor; adds its figures to `stats`.
  auto runPhase = [&](std::vector<Job> initial) {
    std::vector<StageSpec> sp;
    for (std::uint32_t s = 0; s < kStageCount; ++s) {
      const StageEntry& e = kRegistry[s];
      sp.push_back({e.name, e.concurrency, [&c, &e, s](const Job& j) {
                      // A stage that throws on one tile fails that tile, not the run; the
                      // environment giving out (store, output folder, memory) still stops it
                      // (resumable).
                      try {
                        e.run(c, j.key);
                      } catch (const StoreError&) {
                        throw;
                      } catch (const OutputError&) {
                        throw;
                      } catch (const std::bad_alloc&) {
                        throw;
                      } catch (const std::exception& ex) {
                        Diagnostics d;
                        d.error(j.key.name(), std::string(e.name) + " threw: " + ex.what());
                        c.fail(e.name, j.key, d);
                      }
                      ++c.doneCount[s];
                    }});
    }
    StreamingExecutor exec(std::move(sp), cfg.budget.memoryBytes, cfg.budget.threads);
    exec.onComplete([&](const Job& j) {
      std::vector<Job> next;
      // Tree phase: a parent is ready when all its children are done.
      if (j.stage != kExport && j.key.level > 0 && c.internal.count(j.key.parent())) {
        const TileKey p = j.key.parent();
        std::lock_guard lk(pendMu);
        if (--c.pendingChildren[p] == 0) {
          Job lod{kLod, p, estimateLod(c, p)};
          if (c.holdLod) c.heldLod.push_back(lod);
          else next.push_back(lod);
        }
      }
      return next;
    });
    exec.onTick(
        [&] {
          peakRss = std::max(peakRss, currentRssBytes());
          progress.tick(exec.inFlightBytes());
        },
        std::chrono::milliseconds(250));
    const ExecutorStats st = exec.run(std::move(initial));
    stats.peakInFlightBytes = std::max(stats.peakInFlightBytes, st.peakInFlightBytes);
    stats.jobs += st.jobs;
    stats.budgetWaitSeconds += st.budgetWaitSeconds;
    for (std::size_t s = 0; s < st.stageWaitSeconds.size() && s < kStageCount; ++s)
      stats.stageWaitSeconds[s] += st.stageWaitSeconds[s];
  };

  // ---- phase 1: the LOD tree (ingest, lod) ----------------------------------------------
  // A phase that needs every leaf ingested before any parent is built (colour balancing)
  // sets this: ingest then runs alone, ready lod jobs are held, the phase runs, then the held
  // lod jobs (and the parents they lead to). Without one, ingest and lod overlap.
  // The colour phase runs when `colour` is in the pipeline, and also (switched off, to put the
  // original textures back) when an earlier run of this store balanced the leaves.
  const bool balancedBefore = store->read().getMeta("colour/graph").has_value();
  // The plan's global pass (subtree jobs): ingest every tile, stitch, colour passes 1-2, stop.
  const bool colourPlan = scope.colourPlanOut != nullptr || scope.stitchPlanOut != nullptr;
  if (colourPlan && part) throw std::logic_error("runBuild: the plan's global pass is for a whole build");
  if (scope.colourPlanOut && !cfg.runs("colour"))
    throw std::logic_error("runBuild: the colour plan pass needs colour in the pipeline");
  if (scope.stitchPlanOut && !cfg.stitch.enabled) throw std::logic_error("runBuild: the stitch plan pass needs stitch.enabled");
  // The stitch phase likewise (stitch.enabled, or off to put the original geometry back).
  const bool stitchBefore = stitchedBefore(store->read());
  if (cfg.stitch.enabled && part && !scope.stitch)
    throw ConfigError("stitch: a part of a planned build needs the plan's stitch records (stitch.plan): plan again");
  const bool stitchRuns = cfg.stitch.enabled || stitchBefore;
  // The re-cut phase (ingest.recut) likewise; subtree jobs do not re-cut yet.
  if (cfg.ingest.recut == "on" && (part || colourPlan))
    throw ConfigError("ingest.recut: on is not supported for subtree jobs yet: set ingest.recut: off (or auto) to plan");
  const bool recutRuns = !part && !colourPlan && (cfg.ingest.recut != "off" || recutBefore(store->read()));
  const bool leafBarrier = cfg.runs("colour") || balancedBefore || colourPlan || stitchRuns || recutRuns;
  c.holdLod = leafBarrier;
  {
    std::vector<Job> initial;
    for (const auto& [k, s] : c.sources) initial.push_back({kIngest, k, estimateIngest(c, k)});
    runPhase(std::move(initial));
  }
  if (leafBarrier) {
    // ---- phase 1b: every leaf is in the store, no parent has been built in this run -------
    std::vector<TileKey> leaves;
    {
      auto txn = store->read();
      for (const auto& [k, src] : c.sources)
        if (txn.getNode(k)) leaves.push_back(k);  // tiles that failed ingest have no node
    }
    if (recutRuns) {  // before stitch and colour: they work on the re-cut leaves
      std::vector<TileKey> sourceKeys;
      for (const auto& [k, src] : c.sources) sourceKeys.push_back(k);
      recut::RecutOptions ro;
      ro.mode = cfg.ingest.recut;
      ro.tolerance = cfg.lod.borderTolerance;
      RecutPhaseResult rr = runRecutPhase(*store, sourceKeys, c.plan.frame, ro, cfg.budget, c.profiler, kRecutProfile,
                                          *log, [&](const TileKey& k) { runIngest(c, k); });
      stats.peakInFlightBytes = std::max(stats.peakInFlightBytes, rr.peakInFlightBytes);
      c.recutReport = std::move(rr.report);
      if (rr.active) {  // the tree above the re-cut leaves replaces the input tiles' tree
        leaves = c.recutLeaves = rr.leaves;
        std::vector<TileKey> ready;
        recutTree(leaves, c.internal, c.pendingChildren, ready);
        c.heldLod.clear();
        for (const auto& k : ready) c.heldLod.push_back(Job{kLod, k, estimateLod(c, k)});
        c.totalCount[kLod] = c.internal.size();
        progress.setTotal(kLod, c.totalCount[kLod]);
      }
    }
    if (stitchRuns) {  // before colour: balancing samples the stitched borders
      progress.setTotal(kStitchProfile, 2 * leaves.size());  // a side job and an apply job per tile
      // A part joins its leaves with every leaf of the plan (the others' side records came with
      // the plan) and applies only its own; the plan's pass keeps the records and applies all.
      std::vector<TileKey> stitchLeaves = leaves;
      if (part && scope.stitch && cfg.stitch.enabled) {
        importStitchGlobal(*store, *scope.stitch);
        stitchLeaves = scope.stitch->leaves;
      }
      if (scope.stitchPlanOut) {
        runStitchPhase(*store, leaves, c.plan.frame, cfg.stitch, cfg.budget, stageConfigHash(cfg, "ingest"), c.profiler,
                       kStitchProfile, *log, scope.stitchPlanOut);
        scope.stitchPlanOut->leaves = leaves;
        std::sort(scope.stitchPlanOut->leaves.begin(), scope.stitchPlanOut->leaves.end(), depthFirstLess);
      }
      StitchPhaseResult sr = runStitchPhase(*store, stitchLeaves, c.plan.frame, cfg.stitch, cfg.budget,
                                            stageConfigHash(cfg, "ingest"), c.profiler, kStitchProfile, *log);
      stats.peakInFlightBytes = std::max(stats.peakInFlightBytes, sr.peakInFlightBytes);
      c.stitchReport = std::move(sr.report);
      const auto sp = c.profiler.stages()[kStitchProfile];  // a copy: stages() returns by value
      progress.setTotal(kStitchProfile, sp.items + sp.skipped + sp.failed);
    }
    progress.setTotal(kColourProfile, 2 * leaves.size());  // a border job and an apply job per tile
    colour::ColourOptions co = cfg.colour;
    co.enabled = cfg.runs("colour") && cfg.colour.enabled;
    ColourPhaseScope cs;
    cs.global = scope.colour;
    cs.planOut = scope.colourPlanOut;
    ColourPhaseResult cr = runColourPhase(*store, leaves, co, cfg.budget, stageConfigHash(cfg, "colour"), c.profiler,
                                          kColourProfile, *log, cs);
    stats.peakInFlightBytes = std::max(stats.peakInFlightBytes, cr.peakInFlightBytes);
    c.colourReport = std::move(cr.report);
    {  // the phase's job count is known now (tiles without a neighbour have no border job)
      const auto cp = c.profiler.stages()[kColourProfile];  // a copy: stages() returns by value
      progress.setTotal(kColourProfile, cp.items + cp.skipped + cp.failed);
    }
    c.holdLod = false;
    {  // the leaf phases rewrote leaves: their identities are read again
      std::lock_guard lk(c.contentMu);
      c.contentCache.clear();
    }
    if (!colourPlan) runPhase(std::move(c.heldLod));  // the plan's colour pass stops here
    c.heldLod.clear();
  }

  // ---- phase 2: merge (the output tree) ---------------------------------------------------
  const bool subset = part || colourPlan;  // no output tree, no export, no tileset.json
  // A whole build in which no input tile could be read has nothing to show: it writes no
  // tileset (an empty one would pass for a result and a viewer shows nothing) and ends with
  // exit 2 (unusable input) once report.json lists the failures.
  bool noTileRead = false;
  if (!subset) {
    auto txn = store->read();
    noTileRead = c.recutLeaves.empty() && std::none_of(c.sources.begin(), c.sources.end(), [&](const auto& s) { return txn.getNode(s.first).has_value(); });
  }
  if (!subset && !noTileRead) planOutput(c);

  // ---- phase 3: export --------------------------------------------------------------------
  if (cfg.runs("export") && !subset && !noTileRead) {
    std::vector<Job> initial;
    for (const auto& o : c.output.nodes)
      if (!o.content.empty()) initial.push_back({kExport, o.info.key, estimateExport(c, o.info.key)});
    c.totalCount[kExport] = initial.size();
    progress.setTotal(kExport, c.totalCount[kExport]);
    runPhase(std::move(initial));
  }
  progress.tick(0);  // a last sample with every job counted
  progress.finish();
  for (std::uint32_t s = 0; s < kStageCount; ++s) c.profiler.setWait(s, stats.stageWaitSeconds[s]);

  // tileset.json from the output tree; tiles that failed export lose their content.
  auto txn = store->read();
  std::vector<NodeInfo> nodes = txn.listNodes();
  std::map<int, json> levels;  // the store's LOD pyramid, per level
  for (auto& n : nodes) {
    auto& L = levels[n.key.level];
    if (L.is_null()) L = {{"nodes", 0}, {"triangles", 0}, {"texels", 0}, {"bytes", 0}};
    L["nodes"] = L["nodes"].get<std::uint64_t>() + 1;
    L["triangles"] = L["triangles"].get<std::uint64_t>() + n.triangles;
    L["texels"] = L["texels"].get<std::uint64_t>() + n.texels;
  }
  std::vector<OutputTile> tiles;
  std::vector<std::uint64_t> tileBytes;  // exported bytes per output tile (0: no content)
  std::set<std::string> referenced;
  int outLevels = 0;
  for (const auto& o : c.output.nodes) {
    OutputTile t;
    t.info = o.info;
    t.parent = o.parent;
    std::uint64_t b = 0;
    if (t.info.triangles > 0 && cfg.runs("export")) {
      auto d = txn.getDone("export", o.info.key);
      if (txn.getFailure("export", o.info.key) || !d) {
        t.info.triangles = 0;
      } else {
        b = d->outputBytes;
        referenced.insert(contentPath(o.info.key, cfg.exportOptions));
      }
    }
    if (b) {
      auto& L = levels[o.info.key.level];
      L["bytes"] = L["bytes"].get<std::uint64_t>() + b;
    }
    tileBytes.push_back(b);
    outLevels = std::max(outLevels, o.depth + 1);
    tiles.push_back(std::move(t));
  }
  const auto failures = txn.listFailures();
  txn = store->read();
  summary.tilesetPath = subset ? std::string() : (fs::path(cfg.output) / "tileset.json").string();
  if (cfg.runs("export") && !subset) {
    // Content files the tileset does not reference are stale output of an earlier run (the
    // content format or the merge changed, or the tile lost its content): remove them (and
    // emptied level folders) so the folder equals a fresh build's.
    const fs::path tilesDir = fs::path(cfg.output) / "tiles";
    std::error_code ec;
    if (fs::is_directory(tilesDir, ec)) {
      std::vector<fs::path> stale, dirs;
      for (auto it = fs::recursive_directory_iterator(tilesDir, ec); it != fs::recursive_directory_iterator(); ++it) {
        const fs::path rel = fs::relative(it->path(), cfg.output);
        const std::string ext = it->path().extension().string();
        if (it->is_directory()) dirs.push_back(it->path());
        else if ((ext == ".glb" || ext == ".b3dm" || ext == ".tmp") && !referenced.count(rel.generic_string()))
          stale.push_back(it->path());
      }
      for (const auto& f : stale) fs::remove(f, ec);
      std::sort(dirs.rbegin(), dirs.rend());
      for (const auto& d : dirs)
        if (fs::is_empty(d, ec)) fs::remove(d, ec);
    }
    if (noTileRead) {
      fs::remove(summary.tilesetPath, ec);  // an earlier run's tileset does not describe this input
      summary.tilesetPath.clear();
    } else {
      const std::string js = buildTilesetJson(tiles, c.plan.georef, cfg.exportOptions);
      std::vector<std::uint8_t> bytes(js.begin(), js.end());
      writeFileAtomic(summary.tilesetPath, bytes);
    }
  }

  summary.tiles = c.sources.size();
  summary.failedTiles = 0;
  for (const auto& [stage, key, msg] : failures)
    if (stage == "ingest") ++summary.failedTiles;
  summary.nodes = tiles.size();
  summary.levels = outLevels;
  summary.ok = failures.empty();
  summary.reportPath = cfg.report;
  for (const auto& st : c.profiler.stages()) summary.workItems += st.items + st.failed;

  json report;
  report["citylod_version"] = "0.1.0";
  report["config"] = resolvedConfigYaml(cfg);
  report["input"] = {{"path", cfg.input}, {"format", c.plan.format}, {"tiles", c.sources.size()}};
  report["georeference"] = {{"valid", c.plan.georef.valid}, {"srs", c.plan.georef.srs},
                            {"longitude", c.plan.georef.longitudeDeg}, {"latitude", c.plan.georef.latitudeDeg},
                            {"height", c.plan.georef.height}, {"source", c.plan.georef.source},
                            {"vertical_datum", c.plan.georef.verticalDatum},
                            {"geoid_undulation", c.plan.georef.geoidUndulation},
                            {"height_offset", c.plan.georef.heightOffset}};
  report["stages"] = c.profiler.stagesJson();
  report["threads"] = cfg.budget.threads ? cfg.budget.threads : std::thread::hardware_concurrency();
  json lv = json::array();
  for (auto& [l, v] : levels) {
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
    m["enabled"] = cfg.merge.enabled;
    m["merges"] = c.output.merges;
    // Bytes: the pass's estimates (encoded textures + geometry), for the LOD tree as is and
    // for the output tree; "exported" has the output tree's real file sizes.
    m["before_estimated"] = stat(c.output.before);
    m["after_estimated"] = stat(c.output.after);
    m["exported"] = stat(treeStats(tileBytes, outLevels));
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
    json pk = {{"packer", cfg.lod.packer}, {"gpu_available", pack::cudaAvailable()}};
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
    report["pack"] = pk;
  }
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
  if (noTileRead) {
    constexpr std::size_t kShown = 5;
    std::string msg = "no input tile could be read (all " + std::to_string(c.sources.size()) +
                      " failed); no tileset written. First failures:";
    std::size_t shown = 0;
    for (const auto& [stage, key, text] : failures) {
      if (stage != "ingest" || !c.sources.count(key) || shown == kShown) continue;
      ++shown;
      msg += "\n  " + text.substr(0, text.find('\n'));  // the first (error) line: "error: FILE: PROBLEM"
    }
    if (c.sources.size() > shown) msg += "\n  ... (" + cfg.report + " lists them all)";
    throw ConfigError(msg);
  }
  return summary;
}

}  // namespace citylod

// The tree phase's executor stages: ingest (a leaf from its source files) and lod (a parent from
// its children), which stream on one StreamingExecutor (a parent starts as soon as its children are
// done), and export's, run on a later executor (export_phase.cpp). build_context.h has the phases.
//
// Resume: every job's output and its completion record (with the hash of the options it depends
// on) go in one transaction, so a killed run redoes only what was not committed. Rerun (issue 22):
// a record counts only while its inputs' identities match too (DoneRecord inputHash): ingest the
// source files (stamp fast path, then content), lod which children exist and their stored records
// (ReadTxn::contentHash). A changed, added, removed or repaired tile redoes itself and every node
// above it.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>

#include <sys/stat.h>

#include "engine/build_context.h"
#include "engine/recut_phase.h"
#include "storage/hash.h"

namespace citylod::build {

namespace {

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
  h.u64(0x73696465ull << 8 | c.freeSides(k));  // "side": which sides have no neighbour (input tiles added or gone)
  return h.digest();
}

}  // namespace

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
    QuadtreeFrame frame = c.plan.frame;
    frame.leafLevel = c.lodLeafLevel;  // the heights of lod.target_ratio's list count from the tree's leaves
    LodResult r = buildParent(k, std::move(children), frame, c.lod, c.freeSides(k));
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
    if (!r.packPath.empty() || r.borderPositions) {
      std::lock_guard lk(c.failMu);
      if (!r.packPath.empty()) {
        ++c.packPaths[r.packPath];
        c.atlases[k] = r.atlas;
      }
      c.borderPositions += r.borderPositions;
      c.borderRemoved += r.borderRemoved;
      c.borderLeft += r.borderLeft;
      c.borderUnchecked += r.borderUnchecked;
      if (r.borderLeft)
        c.log->debug("lod {}: {} footprint-side vertices could not be collapsed away", k.name(), r.borderLeft);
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


namespace {

struct StageEntry {
  const char* name;
  std::size_t concurrency;  ///< 0 = as many as threads and budget allow
  std::size_t (*estimate)(BuildContext&, const TileKey&);
  void (*run)(BuildContext&, const TileKey&);
};

/// The executor's stages: the one place their work is wired into the engine.
const StageEntry kStages[kStageCount] = {
    {"ingest", 0, estimateIngest, runIngest},
    {"lod", 0, estimateLod, runLod},
    {"export", 0, estimateExport, runExport},
};

}  // namespace

std::size_t estimateIngest(BuildContext& c, const TileKey& k) { return estimateReadBytes(c.sources.at(k)); }

const char* stageName(std::uint32_t stage) { return kStages[stage].name; }

void runJobs(BuildContext& c, std::vector<Job> initial) {
  std::vector<StageSpec> sp;
  for (std::uint32_t s = 0; s < kStageCount; ++s) {
    const StageEntry& e = kStages[s];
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
  StreamingExecutor exec(std::move(sp), c.cfg.budget.memoryBytes, c.cfg.budget.threads);
  exec.onComplete([&c](const Job& j) {
    std::vector<Job> next;
    // A parent is ready when all its children are done.
    if (j.stage != kExport && j.key.level > 0 && c.internal.count(j.key.parent())) {
      const TileKey p = j.key.parent();
      std::lock_guard lk(c.pendMu);
      if (--c.pendingChildren[p] == 0) {
        Job lod{kLod, p, estimateLod(c, p)};
        if (c.holdLod) c.heldLod.push_back(lod);
        else next.push_back(lod);
      }
    }
    return next;
  });
  exec.onTick(
      [&c, &exec] {
        c.peakRss = std::max(c.peakRss, currentRssBytes());
        c.progress->tick(exec.inFlightBytes());
      },
      std::chrono::milliseconds(250));
  const ExecutorStats st = exec.run(std::move(initial));
  c.stats.peakInFlightBytes = std::max(c.stats.peakInFlightBytes, st.peakInFlightBytes);
  c.stats.jobs += st.jobs;
  c.stats.budgetWaitSeconds += st.budgetWaitSeconds;
  c.stats.stageWaitSeconds.resize(kStageCount, 0.0);
  for (std::size_t s = 0; s < st.stageWaitSeconds.size() && s < kStageCount; ++s) c.stats.stageWaitSeconds[s] += st.stageWaitSeconds[s];
}

}  // namespace citylod::build

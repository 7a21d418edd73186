// The stitch phase over the store (see stitch_phase.h). The method is stages/stitch; this file is
// the out-of-core, resumable driver: what is read when, what is kept, what is committed.
#include "engine/stitch_phase.h"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <map>
#include <mutex>
#include <optional>

#include "engine/core/record_io.h"
#include "engine/scheduler.h"

namespace citylod {

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

using record::fnv;
using record::hex;
using record::keyHex;
using record::kFnvBasis;
using Writer = record::Writer;
using Reader = record::Reader;
using record::fnvU64;
using record::fnvVec;
/// Hash of a mesh's geometry (what the phase changes): positions, UVs, indices, face arrays.
std::uint64_t geometryHash(const Mesh& m) {
  std::uint64_t h = kFnvBasis;
  h = fnvVec(m.positions, h);
  h = fnvVec(m.uvs, h);
  h = fnvVec(m.indices, h);
  h = fnvVec(m.faceTexture, h);
  return fnvVec(m.faceChart, h);
}

std::string origKey(const TileKey& k) { return "stitch/orig/" + keyHex(k); }
std::string sideKey(const TileKey& k) { return "stitch/side/" + keyHex(k); }
std::string pairKey(const TileKey& a, const TileKey& b) { return "stitch/pair/" + keyHex(a) + keyHex(b); }
std::string cornerKey(double x, double y) {
  std::uint64_t bx = 0, by = 0;
  std::memcpy(&bx, &x, 8);
  std::memcpy(&by, &y, 8);
  return "stitch/corner/" + hex(bx) + hex(by);
}
constexpr const char* kStateKey = "stitch/state";

// Records: little-endian, layouts in stages/stitch/README.md (engine/core/record_io.h).

/// The original geometry of a stitched tile and the hash of the geometry written over it.
struct Backup {
  std::uint64_t writtenHash = 0;
  Mesh geometry;  ///< positions, uvs, indices, faceTexture, faceChart (no textures)
};
std::string encodeBackup(const Backup& b) {
  Writer w;
  w.s = "SOB1";
  w.put(b.writtenHash);
  w.vec(b.geometry.positions);
  w.vec(b.geometry.uvs);
  w.vec(b.geometry.indices);
  w.vec(b.geometry.faceTexture);
  w.vec(b.geometry.faceChart);
  return w.s;
}
std::optional<Backup> decodeBackup(const std::string& s) {
  if (s.size() < 4 || s.compare(0, 4, "SOB1") != 0) return std::nullopt;
  Reader r{s, 4};
  Backup b;
  b.writtenHash = r.get<std::uint64_t>();
  b.geometry.positions = r.vec<double>();
  b.geometry.uvs = r.vec<float>();
  b.geometry.indices = r.vec<std::uint32_t>();
  b.geometry.faceTexture = r.vec<std::uint32_t>();
  b.geometry.faceChart = r.vec<std::uint32_t>();
  if (!r.ok || r.at != s.size()) return std::nullopt;
  return b;
}
/// A hashed record: "SHR1", the hash, then the payload strings.
std::string encodeHashed(std::uint64_t hash, const std::vector<std::string>& parts) {
  Writer w;
  w.s = "SHR1";
  w.put(hash);
  w.put(std::uint32_t(parts.size()));
  for (const auto& p : parts) w.str(p);
  return w.s;
}
/// The record's payload if its hash is `hash` (any hash when `hashOut`: it gets the stored one).
std::optional<std::vector<std::string>> decodeHashed(const std::string& s, std::uint64_t hash,
                                                     std::uint64_t* hashOut = nullptr) {
  if (s.size() < 4 || s.compare(0, 4, "SHR1") != 0) return std::nullopt;
  Reader r{s, 4};
  const auto stored = r.get<std::uint64_t>();
  if (hashOut) *hashOut = stored;
  else if (stored != hash) return std::nullopt;
  const auto n = r.get<std::uint32_t>();
  std::vector<std::string> parts;
  for (std::uint32_t i = 0; i < n && r.ok; ++i) parts.push_back(r.str());
  if (!r.ok || r.at != s.size()) return std::nullopt;
  return parts;
}

void takeGeometry(Mesh& into, Mesh&& from) {
  into.positions = std::move(from.positions);
  into.uvs = std::move(from.uvs);
  into.indices = std::move(from.indices);
  into.faceTexture = std::move(from.faceTexture);
  into.faceChart = std::move(from.faceChart);
}

struct TileState {
  TileKey key;
  bool present = false;
  bool remote = false;              ///< another part's tile: only its (imported) side record is here
  bool fromBackup = false;          ///< the stored geometry is ours: the original is the backup
  std::uint64_t currentHash = 0;    ///< geometry in the node now
  std::uint64_t originalHash = 0;   ///< the ingested geometry
  std::size_t geometryBytes = 0;
  std::size_t storedBytes = 0;
  std::uint64_t sideHash = 0;       ///< original geometry + options
  std::string doneHash;
};

void addJoin(stitch::JoinStats& into, const stitch::JoinStats& j) {
  into.matched += j.matched, into.inserted += j.inserted, into.unmatched += j.unmatched;
  into.maxMove = std::max(into.maxMove, j.maxMove);
}

}  // namespace

bool stitchedBefore(const ReadTxn& txn) { return txn.getMeta(kStateKey).has_value(); }

std::string encodeStitchGlobal(const StitchGlobal& g) {
  Writer w;
  w.s = "SGP1";
  w.put(std::uint32_t(g.leaves.size()));
  for (const auto& k : g.leaves) {
    const auto e = k.encode();
    w.s.append(reinterpret_cast<const char*>(e.data()), e.size());
  }
  w.put(std::uint32_t(g.records.size()));
  for (const auto& [k, v] : g.records) {
    w.str(k);
    w.str(v);
  }
  return std::move(w.s);
}

std::optional<StitchGlobal> decodeStitchGlobal(const std::string& s) {
  if (s.size() < 4 || s.compare(0, 4, "SGP1") != 0) return std::nullopt;
  Reader r{s};
  r.at = 4;
  StitchGlobal g;
  const auto n = r.get<std::uint32_t>();
  if (!r.ok || std::size_t(n) * 9 > s.size() - r.at) return std::nullopt;
  for (std::uint32_t i = 0; i < n; ++i) {
    std::uint8_t k[9];
    std::memcpy(k, s.data() + r.at, 9);
    r.at += 9;
    if (k[8] > TileKey::kMaxLevel) return std::nullopt;  // decode's precondition
    const TileKey key = TileKey::decode(k);
    const auto again = key.encode();  // written one way only
    if (!std::equal(again.begin(), again.end(), k)) return std::nullopt;
    if (!g.leaves.empty() && !depthFirstLess(g.leaves.back(), key)) return std::nullopt;
    g.leaves.push_back(key);
  }
  const auto nr = r.get<std::uint32_t>();
  if (!r.ok || std::size_t(nr) * 16 > s.size() - r.at) return std::nullopt;
  g.records.resize(nr);
  for (auto& [k, v] : g.records) {
    k = r.str();
    if (!r.ok || k.compare(0, 7, "stitch/") != 0) return std::nullopt;
    v = r.str();
    if (!r.ok) return std::nullopt;
  }
  if (r.at != s.size()) return std::nullopt;
  return g;
}

std::vector<std::pair<std::string, std::string>> stitchLeafRecords(const ReadTxn& txn, const TileKey& key) {
  std::vector<std::pair<std::string, std::string>> out;
  if (auto raw = txn.getMeta(origKey(key))) out.emplace_back(origKey(key), std::move(*raw));
  if (auto raw = txn.getMeta(kStateKey)) out.emplace_back(kStateKey, std::move(*raw));
  return out;
}

void importStitchGlobal(TileStore& store, const StitchGlobal& global) {
  store.write([&](WriteTxn& w) {
    for (const auto& [k, v] : global.records)
      if (w.getMeta(k) != v) w.putMeta(k, v);
  });
}

StitchPhaseResult runStitchPhase(TileStore& store, const std::vector<TileKey>& leafKeys, const QuadtreeFrame& frame,
                                 const stitch::StitchOptions& options, const BudgetOptions& budget,
                                 const std::string& configHash, Profiler& profiler, std::size_t profilerStage,
                                 spdlog::logger& log, StitchGlobal* recordsOut) {
  StitchPhaseResult result;
  const auto tStart = Clock::now();
  std::vector<TileKey> leaves = leafKeys;
  std::sort(leaves.begin(), leaves.end(), depthFirstLess);
  leaves.erase(std::unique(leaves.begin(), leaves.end()), leaves.end());
  const std::size_t n = leaves.size();
  std::map<TileKey, std::size_t> indexOf;
  for (std::size_t i = 0; i < n; ++i) indexOf[leaves[i]] = i;

  // ---- which geometry is the original (one tile at a time) ----
  std::vector<TileState> tiles(n);
  std::size_t stitchedEarlier = 0;
  {
    ReadTxn txn = store.read();
    for (std::size_t i = 0; i < n; ++i) {
      TileState& s = tiles[i];
      s.key = leaves[i];
      auto mesh = txn.getMesh(s.key, false);
      if (!mesh) continue;
      s.currentHash = geometryHash(*mesh);
      s.originalHash = s.currentHash;
      s.geometryBytes = mesh->positions.size() * 8 + mesh->uvs.size() * 4 + mesh->indices.size() * 4 +
                        mesh->faceTexture.size() * 4 + mesh->faceChart.size() * 4;
      s.storedBytes = mesh->storedBytes();
      for (const auto& t : mesh->textures) s.storedBytes += std::size_t(t.width) * t.height / 4;  // encoded, roughly
      if (auto raw = txn.getMeta(origKey(s.key)))
        if (auto b = decodeBackup(*raw); b && b->writtenHash == s.currentHash) {
          s.fromBackup = true;
          s.originalHash = geometryHash(b->geometry);
          s.geometryBytes = std::max(s.geometryBytes, raw->size());
          ++stitchedEarlier;
        }
      s.present = true;  // an empty mesh too: it has no sides, its neighbours keep theirs
    }
  }

  // The original geometry of tile i (textures as stored, with bytes if `withTextures`).
  auto loadOriginal = [&](const ReadTxn& txn, std::size_t i, bool withTextures) -> Mesh {
    const TileState& s = tiles[i];
    auto mesh = txn.getMesh(s.key, withTextures);
    if (!mesh) throw StoreError("stitch: mesh of " + s.key.name() + " disappeared");
    if (s.fromBackup) {
      auto raw = txn.getMeta(origKey(s.key));
      auto b = raw ? decodeBackup(*raw) : std::nullopt;
      if (!b) throw StoreError("stitch: backup of the original geometry of " + s.key.name() + " is unreadable");
      takeGeometry(*mesh, std::move(b->geometry));
    }
    return std::move(*mesh);
  };
  // Writes `mesh` (geometry `newHash`) as tile i's node, keeping the original geometry once.
  auto commitTile = [&](WriteTxn& w, std::size_t i, const Mesh& mesh, const Mesh* original, std::uint64_t newHash,
                        const std::string& doneHash) {
    const TileState& s = tiles[i];
    if (newHash != s.currentHash) {
      auto info = w.getNode(s.key);
      if (!info) throw StoreError("stitch: node " + s.key.name() + " disappeared");
      info->contentBounds = mesh.bounds();
      info->subtreeBounds = info->contentBounds;
      info->triangles = mesh.triangleCount();
      info->sourceTriangles = info->triangles;
      w.putNode(*info, mesh);
      if (original && newHash != s.originalHash) {
        Backup b;
        b.writtenHash = newHash;
        b.geometry.positions = original->positions;
        b.geometry.uvs = original->uvs;
        b.geometry.indices = original->indices;
        b.geometry.faceTexture = original->faceTexture;
        b.geometry.faceChart = original->faceChart;
        w.putMeta(origKey(s.key), encodeBackup(b));
        if (!w.getMeta(kStateKey)) w.putMeta(kStateKey, "1");
      }
    }
    w.eraseFailure("stitch", s.key);
    // outputHash: the geometry left in the store, so a tile ingested again since (changed, or
    // repaired) is applied again even where its edits and original hash came out the same.
    if (!doneHash.empty()) w.putDone("stitch", s.key, DoneRecord{doneHash, mesh.storedBytes(), 0, newHash});
  };

  if (!options.enabled) {
    std::size_t restored = 0;
    for (std::size_t i = 0; i < n; ++i) {
      if (!tiles[i].fromBackup) continue;
      ReadTxn txn = store.read();
      Mesh m = loadOriginal(txn, i, true);
      store.write([&](WriteTxn& w) {
        commitTile(w, i, m, nullptr, tiles[i].originalHash, "");
        w.eraseDone("stitch", tiles[i].key);
      });
      ++restored;
    }
    result.report = {{"enabled", false}, {"tiles", n}, {"restoredTiles", restored}};
    return result;
  }

  // ---- hashes ----
  char optText[160];
  std::snprintf(optText, sizeof optText, "stitch v%d tol %.17g snap %.17g frame %.17g %.17g %.17g %d",
                stitch::kStitchAlgorithmVersion, options.tolerance, options.snap, frame.originX, frame.originY,
                frame.rootSize, frame.leafLevel);
  const std::uint64_t optHash = fnv(std::string(optText));
  // Leaves without a mesh here but with a side record (imported from a plan, importStitchGlobal):
  // another part's tiles, joined with ours, never applied here. Their hash is the record's.
  {
    ReadTxn txn = store.read();
    for (std::size_t i = 0; i < n; ++i) {
      if (tiles[i].present) continue;
      if (auto raw = txn.getMeta(sideKey(leaves[i]))) {
        std::uint64_t h = 0;
        if (auto parts = decodeHashed(*raw, 0, &h); parts && parts->size() == 1)
          if (stitch::decodeSides((*parts)[0])) tiles[i].present = tiles[i].remote = true, tiles[i].sideHash = h;
      }
    }
  }
  // The sides each tile is clipped to: those facing another present leaf (stitch::neighbourSides).
  std::vector<std::uint8_t> clip(n, 0);
  {
    std::vector<std::array<double, 4>> cells;
    std::vector<std::size_t> at;
    for (std::size_t i = 0; i < n; ++i)
      if (tiles[i].present) cells.push_back(stitch::cellOf(leaves[i], frame)), at.push_back(i);
    const auto m = stitch::neighbourSides(cells);
    for (std::size_t k = 0; k < at.size(); ++k) clip[at[k]] = m[k];
  }
  for (std::size_t i = 0; i < n; ++i)
    if (!tiles[i].remote) tiles[i].sideHash = fnvU64(tiles[i].originalHash, fnv(keyHex(tiles[i].key), fnvU64(clip[i], optHash)));

  std::mutex mu;
  std::vector<std::string> failure(n);
  ExecutorStats stats1, stats3;
  std::size_t largestJob = 0;

  // ---- 1. side records ----
  const auto t1 = Clock::now();
  std::vector<std::optional<stitch::TileSides>> sides(n);
  std::size_t sidesReused = 0, sidesComputed = 0;
  stitch::PrepareStats prep;
  {
    ReadTxn txn = store.read();
    for (std::size_t i = 0; i < n; ++i) {
      if (!tiles[i].present) continue;
      if (auto raw = txn.getMeta(sideKey(leaves[i])))
        if (auto parts = decodeHashed(*raw, tiles[i].sideHash); parts && parts->size() == 1)
          if (auto sd = stitch::decodeSides((*parts)[0])) sides[i] = std::move(*sd), ++sidesReused;
    }
  }
  {
    std::vector<Job> jobs;
    for (std::size_t i = 0; i < n; ++i)
      if (tiles[i].present && !tiles[i].remote && !sides[i]) jobs.push_back(Job{0, leaves[i], 16 * tiles[i].geometryBytes + (1u << 20), 0});
    for (const Job& j : jobs) largestJob = std::max(largestJob, j.bytes);
    StageSpec spec{"stitch-sides", 0, [&](const Job& job) {
                     const std::size_t i = indexOf.at(job.key);
                     Profiler::Scope scope(profiler, profilerStage, "stitch sides " + job.key.name());
                     ReadTxn txn = store.read();
                     Mesh m = loadOriginal(txn, i, false);
                     const auto cell = stitch::cellOf(job.key, frame);
                     stitch::PrepareStats ps;
                     stitch::TileSides sd;
                     try {
                       ps = stitch::prepareTile(m, cell, options, clip[i]);
                       sd = stitch::extractSides(m, job.key, cell, clip[i]);
                     } catch (const std::bad_alloc&) {
                       throw;
                     } catch (const std::exception& e) {
                       std::lock_guard lk(mu);
                       failure[i] = e.what();
                       scope.finish(tiles[i].geometryBytes, 0, true, false);
                       return;
                     }
                     const std::string rec = encodeHashed(tiles[i].sideHash, {stitch::encodeSides(sd)});
                     store.write([&](WriteTxn& w) { w.putMeta(sideKey(job.key), rec); });
                     std::lock_guard lk(mu);
                     prep.clippedTriangles += ps.clippedTriangles;
                     prep.snappedVertices += ps.snappedVertices;
                     sides[i] = std::move(sd);
                     ++sidesComputed;
                     scope.finish(tiles[i].geometryBytes, rec.size(), false, false);
                   }};
    if (!jobs.empty()) {
      StreamingExecutor exec({spec}, budget.memoryBytes, budget.threads);
      stats1 = exec.run(std::move(jobs));
    }
  }
  const double sideSeconds = since(t1);

  // ---- 2. joins: pair and corner records (from the side records only) ----
  const auto t2 = Clock::now();
  std::vector<stitch::TileEdits> edits(n);
  stitch::JoinStats join;
  std::size_t pairs = 0, corners = 0, joinsReused = 0;
  std::vector<std::pair<std::string, std::string>> records;  // written ones and reused ones
  std::vector<std::pair<std::string, std::string>> fresh;    // written ones
  {
    ReadTxn txn = store.read();
    auto editsOf = [](const std::string& s) {
      auto e = stitch::decodeEdits(s);
      if (!e) throw StoreError("stitch: unreadable edits record");
      return std::move(*e);
    };
    auto append = [](stitch::TileEdits& into, const stitch::TileEdits& e) {
      into.moves.insert(into.moves.end(), e.moves.begin(), e.moves.end());
      into.splits.insert(into.splits.end(), e.splits.begin(), e.splits.end());
    };
    // Join statistics are stored with the record so that a reused record reports the same.
    auto statsText = [](const stitch::JoinStats& j) {
      Writer w;
      w.put(std::uint64_t(j.matched)), w.put(std::uint64_t(j.inserted)), w.put(std::uint64_t(j.unmatched)), w.put(j.maxMove);
      return w.s;
    };
    auto statsOf = [](const std::string& s) {
      Reader r{s};
      stitch::JoinStats j;
      j.matched = std::size_t(r.get<std::uint64_t>());
      j.inserted = std::size_t(r.get<std::uint64_t>());
      j.unmatched = std::size_t(r.get<std::uint64_t>());
      j.maxMove = r.get<double>();
      return j;
    };
    for (std::size_t i = 0; i < n; ++i) {
      if (!sides[i]) continue;
      for (std::size_t j = i + 1; j < n; ++j) {
        if (!sides[j] || !stitch::sharedSide(*sides[i], *sides[j])) continue;
        ++pairs;
        const std::uint64_t h = fnvU64(tiles[j].sideHash, fnvU64(tiles[i].sideHash, optHash));
        const std::string key = pairKey(leaves[i], leaves[j]);
        std::optional<std::vector<std::string>> parts;
        if (auto raw = txn.getMeta(key)) {
          parts = decodeHashed(*raw, h);
          if (parts && parts->size() == 3) {
            ++joinsReused;
            records.emplace_back(key, *raw);
          } else {
            parts.reset();
          }
        }
        if (!parts) {
          stitch::TileEdits ea, eb;
          const auto js = stitch::joinPair(*sides[i], *sides[j], options, ea, eb);
          parts = std::vector<std::string>{statsText(js), stitch::encodeEdits(ea), stitch::encodeEdits(eb)};
          fresh.emplace_back(key, encodeHashed(h, *parts));
          records.push_back(fresh.back());
        }
        addJoin(join, statsOf((*parts)[0]));
        append(edits[i], editsOf((*parts)[1]));
        append(edits[j], editsOf((*parts)[2]));
      }
    }
    std::map<std::array<double, 2>, std::vector<std::size_t>> cornerTiles;
    for (std::size_t i = 0; i < n; ++i)
      if (sides[i])
        for (const auto& c : stitch::cornersOf(*sides[i])) cornerTiles[c].push_back(i);
    for (const auto& [c, members] : cornerTiles) {
      if (members.size() < 2) continue;
      ++corners;
      std::uint64_t h = fnv(&c, sizeof c, optHash);
      for (auto i : members) h = fnvU64(tiles[i].sideHash, h);
      const std::string key = cornerKey(c[0], c[1]);
      std::optional<std::vector<std::string>> parts;
      if (auto raw = txn.getMeta(key)) {
        parts = decodeHashed(*raw, h);
        if (parts && parts->size() == members.size() + 1) {
          ++joinsReused;
          records.emplace_back(key, *raw);
        } else {
          parts.reset();
        }
      }
      if (!parts) {
        std::vector<const stitch::TileSides*> ts;
        std::vector<stitch::TileEdits> es(members.size());
        std::vector<stitch::TileEdits*> ep;
        for (std::size_t k = 0; k < members.size(); ++k) ts.push_back(&*sides[members[k]]), ep.push_back(&es[k]);
        const auto js = stitch::joinCorner(ts, c[0], c[1], options, ep);
        parts = std::vector<std::string>{statsText(js)};
        for (const auto& e : es) parts->push_back(stitch::encodeEdits(e));
        fresh.emplace_back(key, encodeHashed(h, *parts));
        records.push_back(fresh.back());
      }
      addJoin(join, statsOf((*parts)[0]));
      for (std::size_t k = 0; k < members.size(); ++k) append(edits[members[k]], editsOf((*parts)[k + 1]));
    }
  }
  if (!fresh.empty())
    store.write([&](WriteTxn& w) {
      for (const auto& [k, v] : fresh) w.putMeta(k, v);
    });
  const double joinSeconds = since(t2);

  if (recordsOut) {
    recordsOut->records.clear();
    ReadTxn txn = store.read();
    for (std::size_t i = 0; i < n; ++i)
      if (auto raw = txn.getMeta(sideKey(leaves[i]))) recordsOut->records.emplace_back(sideKey(leaves[i]), *raw);
    recordsOut->records.insert(recordsOut->records.end(), records.begin(), records.end());
    result.report = {{"enabled", true}, {"plan", true}, {"tiles", n}, {"pairs", pairs}, {"corners", corners}};
    return result;
  }

  // ---- 3. apply, one tile per job ----
  const auto t3 = Clock::now();
  std::size_t skipped = 0, changed = 0, unchanged = 0, failed = 0, missing = 0;
  stitch::ApplyStats applied;
  {
    std::vector<Job> jobs;
    ReadTxn txn = store.read();
    for (std::size_t i = 0; i < n; ++i) {
      if (!tiles[i].present || tiles[i].remote) continue;
      tiles[i].doneHash =
          configHash + "/" + hex(fnv(stitch::encodeEdits(edits[i]), fnvU64(tiles[i].originalHash, fnvU64(clip[i], optHash))));
      auto d = txn.getDone("stitch", leaves[i]);
      if (d && d->configHash == tiles[i].doneHash && d->outputHash == tiles[i].currentHash && !failure[i].size()) {
        ++skipped;
        continue;
      }
      jobs.push_back(Job{0, leaves[i], 16 * tiles[i].geometryBytes + 2 * tiles[i].storedBytes + (1u << 20), 0});
    }
    for (const Job& j : jobs) largestJob = std::max(largestJob, j.bytes);
    StageSpec spec{"stitch-apply", 0, [&](const Job& job) {
                     const std::size_t i = indexOf.at(job.key);
                     Profiler::Scope scope(profiler, profilerStage, "stitch apply " + job.key.name());
                     std::string problem;
                     {
                       std::lock_guard lk(mu);
                       problem = failure[i];
                     }
                     ReadTxn rtx = store.read();
                     Mesh mesh = loadOriginal(rtx, i, true);
                     const std::size_t bytesIn = mesh.storedBytes();
                     Mesh original;
                     stitch::ApplyStats as;
                     if (problem.empty()) {
                       try {
                         original.positions = mesh.positions;
                         original.uvs = mesh.uvs;
                         original.indices = mesh.indices;
                         original.faceTexture = mesh.faceTexture;
                         original.faceChart = mesh.faceChart;
                         stitch::prepareTile(mesh, stitch::cellOf(job.key, frame), options, clip[i]);
                         as = stitch::applyEdits(mesh, edits[i]);
                         if (const std::string v = mesh.validate(); !v.empty()) problem = "stitched mesh invalid: " + v;
                       } catch (const std::bad_alloc&) {
                         throw;
                       } catch (const std::exception& e) {
                         problem = e.what();
                       }
                     }
                     if (!problem.empty()) {
                       // Left as it is (its current geometry stays): a failure record names it.
                       store.write([&](WriteTxn& w) { w.putFailure("stitch", leaves[i], problem); });
                       log.warn("stitch {}: tile left as is: {}", job.key.name(), problem);
                       std::lock_guard lk(mu);
                       ++failed;
                       scope.finish(bytesIn, 0, true, false);
                       return;
                     }
                     if (as.missing)
                       log.warn("stitch {}: {} edits found no vertex or border edge", job.key.name(), as.missing);
                     const std::uint64_t newHash = geometryHash(mesh);
                     store.write([&](WriteTxn& w) { commitTile(w, i, mesh, &original, newHash, tiles[i].doneHash); });
                     std::lock_guard lk(mu);
                     ++(newHash == tiles[i].originalHash ? unchanged : changed);
                     applied.moved += as.moved, applied.inserted += as.inserted, applied.dropped += as.dropped;
                     applied.maxMove = std::max(applied.maxMove, as.maxMove);
                     missing += as.missing;
                     scope.finish(bytesIn, mesh.storedBytes(), false, false);
                   }};
    if (!jobs.empty()) {
      StreamingExecutor exec({spec}, budget.memoryBytes, budget.threads);
      stats3 = exec.run(std::move(jobs));
    }
  }
  const double applySeconds = since(t3);

  result.failedTiles = failed;
  result.peakInFlightBytes = std::max(stats1.peakInFlightBytes, stats3.peakInFlightBytes);
  result.report = {{"enabled", true},
                   {"tolerance", options.tolerance},
                   {"snap", options.snap},
                   {"tiles", n},
                   {"pairs", pairs},
                   {"corners", corners},
                   {"sidesComputed", sidesComputed},
                   {"sidesReused", sidesReused},
                   {"joinsReused", joinsReused},
                   {"clippedTriangles", prep.clippedTriangles},
                   {"snappedVertices", prep.snappedVertices},
                   {"verticesJoined", join.matched},
                   {"verticesInserted", join.inserted},
                   {"verticesUnmatched", join.unmatched},
                   {"maxMoveMetres", join.maxMove},
                   {"verticesMoved", applied.moved},
                   {"verticesAdded", applied.inserted},
                   {"trianglesDropped", applied.dropped},
                   {"editsMissing", missing},
                   {"tilesChanged", changed},
                   {"tilesUnchanged", unchanged},
                   {"tilesSkipped", skipped},
                   {"tilesFailed", failed},
                   {"tilesStitchedBefore", stitchedEarlier},
                   {"peakInFlightBytes", result.peakInFlightBytes},
                   {"largestJobBytes", largestJob},
                   {"seconds", {{"sides", sideSeconds}, {"joins", joinSeconds}, {"apply", applySeconds}, {"total", since(tStart)}}}};
  log.info("stitch: {} tiles, {} pairs, {} corners; {} joined, {} inserted, {} unmatched, max move {:.3f} m; {} tiles changed, "
           "{} skipped, {} failed ({:.1f} s)",
           n, pairs, corners, join.matched, join.inserted, join.unmatched, join.maxMove, changed, skipped, failed,
           since(tStart));
  return result;
}

}  // namespace citylod

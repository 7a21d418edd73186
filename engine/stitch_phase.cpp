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
#include "engine/leaf_phase.h"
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

/// The stitch phase's payload: a leaf's geometry (positions, UVs, triangles, face arrays).
class GeometryPayload : public LeafPayload {
 public:
  const char* name() const override { return "stitch"; }
  bool hashesTextures() const override { return false; }
  std::uint64_t hash(const Mesh& m) const override { return geometryHash(m); }
  std::string encodeBackup(const Mesh& original, std::uint64_t, std::uint64_t written) const override {
    Backup b;
    b.writtenHash = written;
    b.geometry = payloadOf(original);
    return citylod::encodeBackup(b);
  }
  bool decodeBackup(const std::string& raw, std::uint64_t& written, std::uint64_t& originalHash, Mesh* into) const override {
    auto b = citylod::decodeBackup(raw);
    if (!b) return false;
    written = b->writtenHash;
    originalHash = geometryHash(b->geometry);
    if (into) takeGeometry(*into, std::move(b->geometry));
    return true;
  }
  Mesh payloadOf(const Mesh& m) const override {
    Mesh g;
    g.positions = m.positions;
    g.uvs = m.uvs;
    g.indices = m.indices;
    g.faceTexture = m.faceTexture;
    g.faceChart = m.faceChart;
    return g;
  }
  void updateInfo(NodeInfo& info, const Mesh& mesh) const override {
    info.contentBounds = mesh.bounds();
    info.subtreeBounds = info.contentBounds;
    info.triangles = mesh.triangleCount();
    info.sourceTriangles = info.triangles;
  }
  const char* stateKey() const override { return kStateKey; }
};

/// What the phase knows of each leaf beside LeafTiles' state.
struct StitchTile {
  bool remote = false;           ///< another part's tile: only its (imported) side record is here
  std::size_t geometryBytes = 0;
  std::size_t storedBytes = 0;
  std::uint64_t sideHash = 0;    ///< original geometry + options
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

namespace {

/// One run of the phase: its leaves, options and what the passes found.
struct StitchRun {
  StitchRun(TileStore& st, const std::vector<TileKey>& leafKeys, const QuadtreeFrame& fr, const stitch::StitchOptions& o,
            const BudgetOptions& b, Profiler& profiler, std::size_t profilerStage, spdlog::logger& lg)
      : store(st), frame(fr), options(o), budget(b), log(lg), tiles(st, payload, leafKeys, profiler, profilerStage, lg) {
    const std::size_t n = tiles.size();
    extra.resize(n), clip.assign(n, 0), failure.resize(n), sides.resize(n), edits.resize(n);
  }
  TileStore& store;
  const QuadtreeFrame& frame;
  const stitch::StitchOptions& options;
  const BudgetOptions& budget;
  spdlog::logger& log;
  GeometryPayload payload;
  LeafTiles tiles;
  std::vector<StitchTile> extra;
  std::vector<std::uint8_t> clip;  ///< the sides each tile is clipped to (facing another present leaf)
  std::uint64_t optHash = 0;
  std::mutex mu;
  std::vector<std::string> failure;  ///< pass 1's problem per tile (the tile is left as it is)
  std::vector<std::optional<stitch::TileSides>> sides;
  std::vector<stitch::TileEdits> edits;
  std::size_t sidesReused = 0, sidesComputed = 0, pairs = 0, corners = 0, joinsReused = 0, largestJob = 0;
  stitch::PrepareStats prep;
  stitch::JoinStats join;
  std::vector<std::pair<std::string, std::string>> records;  ///< join records written and reused
  ExecutorStats stats1;

  const TileKey& key(std::size_t i) const { return tiles.keys()[i]; }
  bool present(std::size_t i) const { return tiles[i].present; }
};

/// Which geometry is the original, the sizes, and the leaves only a plan's side record stands for.
void scanTiles(StitchRun& r) {
  r.tiles.scan([&](std::size_t i, const Mesh& mesh) {
    StitchTile& e = r.extra[i];
    e.geometryBytes = std::max(mesh.positions.size() * 8 + mesh.uvs.size() * 4 + mesh.indices.size() * 4 +
                                   mesh.faceTexture.size() * 4 + mesh.faceChart.size() * 4,
                               r.tiles[i].backupBytes);
    e.storedBytes = mesh.storedBytes();
    for (const auto& t : mesh.textures) e.storedBytes += std::size_t(t.width) * t.height / 4;  // encoded, roughly
  });
  // Leaves without a mesh here but with a side record (imported from a plan, importStitchGlobal):
  // another part's tiles, joined with ours, never applied here. Their hash is the record's.
  ReadTxn txn = r.store.read();
  for (std::size_t i = 0; i < r.tiles.size(); ++i) {
    if (r.present(i)) continue;
    if (auto raw = txn.getMeta(sideKey(r.key(i)))) {
      std::uint64_t h = 0;
      if (auto parts = decodeHashed(*raw, 0, &h); parts && parts->size() == 1)
        if (stitch::decodeSides((*parts)[0])) {
          r.tiles[i].present = true, r.tiles[i].local = false;
          r.extra[i].remote = true, r.extra[i].sideHash = h;
        }
    }
  }
}

/// The options' hash, each tile's clipped sides and side hash.
void computeHashes(StitchRun& r) {
  char optText[160];
  std::snprintf(optText, sizeof optText, "stitch v%d tol %.17g snap %.17g frame %.17g %.17g %.17g %d",
                stitch::kStitchAlgorithmVersion, r.options.tolerance, r.options.snap, r.frame.originX, r.frame.originY,
                r.frame.rootSize, r.frame.leafLevel);
  r.optHash = fnv(std::string(optText));
  std::vector<std::array<double, 4>> cells;
  std::vector<std::size_t> at;
  for (std::size_t i = 0; i < r.tiles.size(); ++i)
    if (r.present(i)) cells.push_back(stitch::cellOf(r.key(i), r.frame)), at.push_back(i);
  const auto m = stitch::neighbourSides(cells);
  for (std::size_t k = 0; k < at.size(); ++k) r.clip[at[k]] = m[k];
  for (std::size_t i = 0; i < r.tiles.size(); ++i)
    if (!r.extra[i].remote)
      r.extra[i].sideHash = fnvU64(r.tiles[i].originalHash, fnv(keyHex(r.key(i)), fnvU64(r.clip[i], r.optHash)));
}

/// Pass 1: every present tile's side record, reused where its hash matches, else computed (one tile
/// in memory per job) and committed.
void sidePass(StitchRun& r) {
  const std::size_t n = r.tiles.size();
  {
    ReadTxn txn = r.store.read();
    for (std::size_t i = 0; i < n; ++i) {
      if (!r.present(i)) continue;
      if (auto raw = txn.getMeta(sideKey(r.key(i))))
        if (auto parts = decodeHashed(*raw, r.extra[i].sideHash); parts && parts->size() == 1)
          if (auto sd = stitch::decodeSides((*parts)[0])) r.sides[i] = std::move(*sd), ++r.sidesReused;
    }
  }
  std::vector<Job> jobs;
  for (std::size_t i = 0; i < n; ++i)
    if (r.present(i) && !r.extra[i].remote && !r.sides[i]) {
      jobs.push_back(Job{0, r.key(i), 16 * r.extra[i].geometryBytes + (1u << 20), 0});
      r.largestJob = std::max(r.largestJob, jobs.back().bytes);
    }
  r.stats1 = r.tiles.runJobs("sides", std::move(jobs), r.budget, [&](const Job& job, std::size_t i, Profiler::Scope& scope) {
    Mesh m = r.tiles.loadOriginal(r.store.read(), i, false);
    const auto cell = stitch::cellOf(job.key, r.frame);
    stitch::PrepareStats ps;
    stitch::TileSides sd;
    try {
      ps = stitch::prepareTile(m, cell, r.options, r.clip[i]);
      sd = stitch::extractSides(m, job.key, cell, r.clip[i]);
    } catch (const std::bad_alloc&) {
      throw;
    } catch (const std::exception& e) {
      std::lock_guard lk(r.mu);
      r.failure[i] = e.what();
      scope.finish(r.extra[i].geometryBytes, 0, true, false);
      return;
    }
    const std::string rec = encodeHashed(r.extra[i].sideHash, {stitch::encodeSides(sd)});
    r.store.write([&](WriteTxn& w) { w.putMeta(sideKey(job.key), rec); });
    std::lock_guard lk(r.mu);
    r.prep.clippedTriangles += ps.clippedTriangles;
    r.prep.snappedVertices += ps.snappedVertices;
    r.sides[i] = std::move(sd);
    ++r.sidesComputed;
    scope.finish(r.extra[i].geometryBytes, rec.size(), false, false);
  });
}

// Join statistics are stored with the record so that a reused record reports the same.
std::string statsText(const stitch::JoinStats& j) {
  Writer w;
  w.put(std::uint64_t(j.matched)), w.put(std::uint64_t(j.inserted)), w.put(std::uint64_t(j.unmatched)), w.put(j.maxMove);
  return w.s;
}
stitch::JoinStats statsOf(const std::string& s) {
  Reader r{s};
  stitch::JoinStats j;
  j.matched = std::size_t(r.get<std::uint64_t>());
  j.inserted = std::size_t(r.get<std::uint64_t>());
  j.unmatched = std::size_t(r.get<std::uint64_t>());
  j.maxMove = r.get<double>();
  return j;
}
void appendEdits(stitch::TileEdits& into, const std::string& record) {
  auto e = stitch::decodeEdits(record);
  if (!e) throw StoreError("stitch: unreadable edits record");
  into.moves.insert(into.moves.end(), e->moves.begin(), e->moves.end());
  into.splits.insert(into.splits.end(), e->splits.begin(), e->splits.end());
}

/// A join record (pair or corner) with `parts` payload strings: the stored one where its hash is
/// `h`, else `make()`'s, added to `fresh`.
std::vector<std::string> joinRecord(StitchRun& r, const ReadTxn& txn, const std::string& key, std::uint64_t h,
                                    std::size_t parts, const std::function<std::vector<std::string>()>& make,
                                    std::vector<std::pair<std::string, std::string>>& fresh) {
  if (auto raw = txn.getMeta(key))
    if (auto p = decodeHashed(*raw, h); p && p->size() == parts) {
      ++r.joinsReused;
      r.records.emplace_back(key, *raw);
      return std::move(*p);
    }
  std::vector<std::string> p = make();
  fresh.emplace_back(key, encodeHashed(h, p));
  r.records.push_back(fresh.back());
  return p;
}

/// Pass 2: one record per neighbour pair and per grid corner where 2-4 cells meet, from the side
/// records only; each tile's edits collected.
void joinPass(StitchRun& r) {
  const std::size_t n = r.tiles.size();
  std::vector<std::pair<std::string, std::string>> fresh;
  {
    ReadTxn txn = r.store.read();
    for (std::size_t i = 0; i < n; ++i) {
      if (!r.sides[i]) continue;
      for (std::size_t j = i + 1; j < n; ++j) {
        if (!r.sides[j] || !stitch::sharedSide(*r.sides[i], *r.sides[j])) continue;
        ++r.pairs;
        const std::uint64_t h = fnvU64(r.extra[j].sideHash, fnvU64(r.extra[i].sideHash, r.optHash));
        const auto parts = joinRecord(r, txn, pairKey(r.key(i), r.key(j)), h, 3, [&] {
          stitch::TileEdits ea, eb;
          const auto js = stitch::joinPair(*r.sides[i], *r.sides[j], r.options, ea, eb);
          return std::vector<std::string>{statsText(js), stitch::encodeEdits(ea), stitch::encodeEdits(eb)};
        }, fresh);
        addJoin(r.join, statsOf(parts[0]));
        appendEdits(r.edits[i], parts[1]);
        appendEdits(r.edits[j], parts[2]);
      }
    }
    std::map<std::array<double, 2>, std::vector<std::size_t>> cornerTiles;
    for (std::size_t i = 0; i < n; ++i)
      if (r.sides[i])
        for (const auto& c : stitch::cornersOf(*r.sides[i])) cornerTiles[c].push_back(i);
    for (const auto& [c, members] : cornerTiles) {
      if (members.size() < 2) continue;
      ++r.corners;
      std::uint64_t h = fnv(&c, sizeof c, r.optHash);
      for (auto i : members) h = fnvU64(r.extra[i].sideHash, h);
      const std::array<double, 2> at = c;
      const std::vector<std::size_t>& mem = members;
      const auto parts = joinRecord(r, txn, cornerKey(at[0], at[1]), h, mem.size() + 1, [&] {
        std::vector<const stitch::TileSides*> ts;
        std::vector<stitch::TileEdits> es(mem.size());
        std::vector<stitch::TileEdits*> ep;
        for (std::size_t k = 0; k < mem.size(); ++k) ts.push_back(&*r.sides[mem[k]]), ep.push_back(&es[k]);
        const auto js = stitch::joinCorner(ts, at[0], at[1], r.options, ep);
        std::vector<std::string> p{statsText(js)};
        for (const auto& e : es) p.push_back(stitch::encodeEdits(e));
        return p;
      }, fresh);
      addJoin(r.join, statsOf(parts[0]));
      for (std::size_t k = 0; k < mem.size(); ++k) appendEdits(r.edits[mem[k]], parts[k + 1]);
    }
  }
  if (!fresh.empty())
    r.store.write([&](WriteTxn& w) {
      for (const auto& [k, v] : fresh) w.putMeta(k, v);
    });
}

}  // namespace

StitchPhaseResult runStitchPhase(TileStore& store, const std::vector<TileKey>& leafKeys, const QuadtreeFrame& frame,
                                 const stitch::StitchOptions& options, const BudgetOptions& budget,
                                 const std::string& configHash, Profiler& profiler, std::size_t profilerStage,
                                 spdlog::logger& log, StitchGlobal* recordsOut) {
  StitchPhaseResult result;
  const auto tStart = Clock::now();
  StitchRun r(store, leafKeys, frame, options, budget, profiler, profilerStage, log);
  const std::size_t n = r.tiles.size();
  scanTiles(r);
  const std::size_t stitchedEarlier = r.tiles.fromBackupCount();
  if (!options.enabled) {
    const std::size_t restored = r.tiles.restoreAll();
    result.report = {{"enabled", false}, {"tiles", n}, {"restoredTiles", restored}};
    return result;
  }
  computeHashes(r);
  const auto t1 = Clock::now();
  sidePass(r);
  const double sideSeconds = since(t1);
  const auto t2 = Clock::now();
  joinPass(r);
  const double joinSeconds = since(t2);
  if (recordsOut) {
    recordsOut->records.clear();
    ReadTxn txn = store.read();
    for (std::size_t i = 0; i < n; ++i)
      if (auto raw = txn.getMeta(sideKey(r.key(i)))) recordsOut->records.emplace_back(sideKey(r.key(i)), *raw);
    recordsOut->records.insert(recordsOut->records.end(), r.records.begin(), r.records.end());
    result.report = {{"enabled", true}, {"plan", true}, {"tiles", n}, {"pairs", r.pairs}, {"corners", r.corners}};
    return result;
  }

  // ---- 3. apply, one tile per job ----
  const auto t3 = Clock::now();
  std::size_t missing = 0;
  stitch::ApplyStats applied;
  LeafTiles::ApplyPass pass;
  pass.doneHash = [&](std::size_t i) -> std::string {
    if (!r.failure[i].empty()) return "!";  // pass 1 failed on it: never done, its apply records the failure
    return configHash + "/" +
           hex(fnv(stitch::encodeEdits(r.edits[i]), fnvU64(r.tiles[i].originalHash, fnvU64(r.clip[i], r.optHash))));
  };
  pass.bytes = [&](std::size_t i) { return 16 * r.extra[i].geometryBytes + 2 * r.extra[i].storedBytes + (1u << 20); };
  pass.transform = [&](std::size_t i, Mesh& mesh) -> std::string {
    {
      std::lock_guard lk(r.mu);
      if (!r.failure[i].empty()) return r.failure[i];
    }
    stitch::prepareTile(mesh, stitch::cellOf(r.key(i), frame), options, r.clip[i]);
    const stitch::ApplyStats as = stitch::applyEdits(mesh, r.edits[i]);
    if (const std::string v = mesh.validate(); !v.empty()) return "stitched mesh invalid: " + v;
    if (as.missing) log.warn("stitch {}: {} edits found no vertex or border edge", r.key(i).name(), as.missing);
    std::lock_guard lk(r.mu);
    applied.moved += as.moved, applied.inserted += as.inserted, applied.dropped += as.dropped;
    applied.maxMove = std::max(applied.maxMove, as.maxMove);
    missing += as.missing;
    return "";
  };
  const LeafTiles::ApplyStats st = r.tiles.apply(pass, budget);
  const double applySeconds = since(t3);

  result.failedTiles = st.failed;
  result.peakInFlightBytes = std::max(r.stats1.peakInFlightBytes, st.exec.peakInFlightBytes);
  result.report = {{"enabled", true},
                   {"tolerance", options.tolerance},
                   {"snap", options.snap},
                   {"tiles", n},
                   {"pairs", r.pairs},
                   {"corners", r.corners},
                   {"sidesComputed", r.sidesComputed},
                   {"sidesReused", r.sidesReused},
                   {"joinsReused", r.joinsReused},
                   {"clippedTriangles", r.prep.clippedTriangles},
                   {"snappedVertices", r.prep.snappedVertices},
                   {"verticesJoined", r.join.matched},
                   {"verticesInserted", r.join.inserted},
                   {"verticesUnmatched", r.join.unmatched},
                   {"maxMoveMetres", r.join.maxMove},
                   {"verticesMoved", applied.moved},
                   {"verticesAdded", applied.inserted},
                   {"trianglesDropped", applied.dropped},
                   {"editsMissing", missing},
                   {"tilesChanged", st.changed},
                   {"tilesUnchanged", st.unchanged},
                   {"tilesSkipped", st.skipped},
                   {"tilesFailed", st.failed},
                   {"tilesStitchedBefore", stitchedEarlier},
                   {"peakInFlightBytes", result.peakInFlightBytes},
                   {"largestJobBytes", std::max(r.largestJob, st.largestJob)},
                   {"seconds", {{"sides", sideSeconds}, {"joins", joinSeconds}, {"apply", applySeconds}, {"total", since(tStart)}}}};
  log.info("stitch: {} tiles, {} pairs, {} corners; {} joined, {} inserted, {} unmatched, max move {:.3f} m; {} tiles changed, "
           "{} skipped, {} failed ({:.1f} s)",
           n, r.pairs, r.corners, r.join.matched, r.join.inserted, r.join.unmatched, r.join.maxMove, st.changed, st.skipped,
           st.failed, since(tStart));
  return result;
}

}  // namespace citylod

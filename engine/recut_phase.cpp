// The re-cut phase over the store (see recut_phase.h). The method is stages/recut; this file is the
// out-of-core, resumable driver: what is read when, what is kept, what is committed.
#include "engine/recut_phase.h"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <mutex>
#include <optional>

#include "engine/core/record_io.h"
#include "engine/scheduler.h"
#include "storage/codec.h"

namespace citylod {

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

using record::fnv;
using record::fnvU64;
using record::hex;
using record::keyHex;
using Writer = record::Writer;
using Reader = record::Reader;

std::string srcKey(const TileKey& k) { return "recut/src/" + keyHex(k); }
std::string srchKey(const TileKey& k) { return "recut/srch/" + keyHex(k); }
std::string cutKey(const TileKey& k) { return "recut/cut/" + keyHex(k); }
std::string pieceKey(const TileKey& cell, const TileKey& src) { return "recut/piece/" + keyHex(cell) + keyHex(src); }
constexpr const char* kLeavesKey = "recut/leaves";
constexpr const char* kStage = "recut";

void putBox(Writer& w, const Box3& b) {
  for (int i = 0; i < 3; ++i) w.put(b.min[i]);
  for (int i = 0; i < 3; ++i) w.put(b.max[i]);
}
Box3 getBox(Reader& r) {
  Box3 b;
  for (int i = 0; i < 3; ++i) b.min[i] = r.get<double>();
  for (int i = 0; i < 3; ++i) b.max[i] = r.get<double>();
  return b;
}
void putKey(Writer& w, const TileKey& k) {
  const auto e = k.encode();
  w.raw(e.data(), e.size());
}
TileKey getKey(Reader& r) {
  std::uint8_t b[9] = {};
  for (auto& x : b) x = r.get<std::uint8_t>();
  if (b[8] > TileKey::kMaxLevel) {
    r.ok = false;
    return {};
  }
  return TileKey::decode(b);
}

/// `recut/srch/<key>`: which ingest the held source mesh is (the ingest completion record's
/// outputHash), its bounds and its ingested NodeInfo record (to put it back as it was).
struct SourceHead {
  std::uint64_t ingestHash = 0;
  Box3 bounds;
  std::string nodeInfo;  ///< storage codec bytes of the ingested NodeInfo
};
std::string encodeHead(const SourceHead& h) {
  Writer w;
  w.s = "RSH1";
  w.put(h.ingestHash);
  putBox(w, h.bounds);
  w.str(h.nodeInfo);
  return std::move(w.s);
}
std::optional<SourceHead> decodeHead(const std::string& s) {
  Reader r{s};
  if (!r.magic("RSH1")) return std::nullopt;
  SourceHead h;
  h.ingestHash = r.get<std::uint64_t>();
  h.bounds = getBox(r);
  h.nodeInfo = r.str();
  if (!r.ok || r.at != s.size()) return std::nullopt;
  return h;
}

/// `recut/cut/<source>`: the hash it was cut under and its pieces (cell, hash, bounds, bytes).
struct CutPiece {
  TileKey cell;
  std::uint64_t hash = 0;
  Box3 bounds;
  std::uint64_t bytes = 0;
  std::uint64_t triangles = 0;
};
struct CutRecord {
  std::uint64_t hash = 0;
  std::vector<CutPiece> pieces;
};
std::string encodeCut(const CutRecord& c) {
  Writer w;
  w.s = "RCT1";
  w.put(c.hash);
  w.put(std::uint32_t(c.pieces.size()));
  for (const auto& p : c.pieces) {
    putKey(w, p.cell);
    w.put(p.hash);
    putBox(w, p.bounds);
    w.put(p.bytes);
    w.put(p.triangles);
  }
  return std::move(w.s);
}
std::optional<CutRecord> decodeCut(const std::string& s) {
  Reader r{s};
  if (!r.magic("RCT1")) return std::nullopt;
  CutRecord c;
  c.hash = r.get<std::uint64_t>();
  const auto n = r.get<std::uint32_t>();
  for (std::uint32_t i = 0; i < n && r.ok; ++i) {
    CutPiece p;
    p.cell = getKey(r);
    p.hash = r.get<std::uint64_t>();
    p.bounds = getBox(r);
    p.bytes = r.get<std::uint64_t>();
    p.triangles = r.get<std::uint64_t>();
    c.pieces.push_back(p);
  }
  if (!r.ok || r.at != s.size()) return std::nullopt;
  return c;
}

std::string encodeLeaves(const std::vector<TileKey>& leaves) {
  Writer w;
  w.s = "RLV1";
  w.put(std::uint32_t(leaves.size()));
  for (const auto& k : leaves) putKey(w, k);
  return std::move(w.s);
}
std::vector<TileKey> decodeLeaves(const std::string& s) {
  Reader r{s};
  std::vector<TileKey> out;
  if (!r.magic("RLV1")) return out;
  const auto n = r.get<std::uint32_t>();
  for (std::uint32_t i = 0; i < n && r.ok; ++i) out.push_back(getKey(r));
  if (!r.ok) out.clear();
  return out;
}

std::string nodeInfoBytes(const NodeInfo& info) {
  const codec::Bytes b = codec::encodeNodeInfo(info);
  return std::string(b.begin(), b.end());
}
NodeInfo nodeInfoOf(const std::string& s) {
  return codec::decodeNodeInfo(codec::ByteView(reinterpret_cast<const std::uint8_t*>(s.data()), s.size()));
}

/// Where a source tile's ingested mesh is now.
enum class Held { None, Node, Meta, Rewritten };
struct SourceState {
  TileKey key;
  Held held = Held::None;
  std::uint64_t ingestHash = 0;  ///< the ingest completion record's outputHash
  Box3 bounds;
  std::size_t bytes = 0;         ///< stored bytes, roughly (for the budget)
  std::string name;
};

std::set<TileKey> withAncestors(const std::vector<TileKey>& keys) {
  std::set<TileKey> out;
  for (TileKey k : keys) {
    out.insert(k);
    while (k.level > 0) {
      k = k.parent();
      if (!out.insert(k).second) break;
    }
  }
  return out;
}

/// Erases a node and every record of it (it is no node of this run's tree).
bool hasMeta(const ReadTxn& txn, const std::string& key) {
  const auto v = txn.getMeta(key);
  return v && !v->empty();  // an emptied record (as stores before WriteTxn::eraseMeta wrote) is absent
}

void dropNode(WriteTxn& w, const TileKey& k) {
  w.eraseNode(k);
  for (const char* st : {"recut", "stitch", "colour", "lod", "export"}) {
    w.eraseDone(st, k);
    w.eraseFailure(st, k);
  }
}

SourceState locate(TileStore& store, const TileKey& k) {
  SourceState s;
  s.key = k;
  ReadTxn txn = store.read();
  const auto done = txn.getDone("ingest", k);
  if (!done) return s;  // failed (or never read): no input
  s.ingestHash = done->outputHash;
  if (const auto info = txn.getNode(k); info && txn.contentHash(k) == done->outputHash) {
    s.held = Held::Node;
    s.bounds = info->contentBounds;
    s.name = info->source;
    s.bytes = std::size_t(info->triangles) * 64 + std::size_t(info->texels) / 2;
    return s;
  }
  if (const auto raw = txn.getMeta(srchKey(k)))
    if (const auto h = decodeHead(*raw); h && h->ingestHash == done->outputHash && hasMeta(txn, srcKey(k))) {
      s.held = Held::Meta;
      s.bounds = h->bounds;
      const NodeInfo info = nodeInfoOf(h->nodeInfo);
      s.name = info.source;
      s.bytes = std::size_t(info.triangles) * 64 + std::size_t(info.texels) / 2;
      return s;
    }
  if (const auto info = txn.getNode(k)) {
    // Rewritten since ingest (stitch, colour): its bounds decide the alignment; the ingested mesh
    // is read again only if the tile is to be re-cut.
    s.held = Held::Rewritten;
    s.bounds = info->contentBounds;
    s.name = info->source;
  }
  return s;
}

/// Every source back into its node as ingest left it; the re-cut tree and records dropped.
std::size_t restoreSources(TileStore& store, const std::vector<SourceState>& src, const std::vector<TileKey>& keys,
                           const recut::RecutOptions& options, spdlog::logger& log) {
  std::size_t restored = 0, dropped = 0;
  // Put every source back into its node, as ingest left it; drop the re-cut tree and records.
  std::vector<TileKey> sk;
  for (const auto& s : src) sk.push_back(s.key);
  const std::set<TileKey> tree = withAncestors(sk);
  for (const auto& s : src) {
    if (s.held != Held::Meta) continue;
    ReadTxn txn = store.read();
    const auto head = decodeHead(*txn.getMeta(srchKey(s.key)));
    auto mesh = recut::decodeMeshBlob(*txn.getMeta(srcKey(s.key)));
    if (!head || !mesh) throw StoreError("recut: the held mesh of " + s.key.name() + " is unreadable");
    NodeInfo info = nodeInfoOf(head->nodeInfo);
    store.write([&](WriteTxn& w) {
      dropNode(w, s.key);
      w.putNode(info, *mesh);
    });
    ++restored;
  }
  const auto nodes = store.read().listNodes();
  const auto cuts = keys;
  store.write([&](WriteTxn& w) {
    for (const auto& n : nodes)
      if (!tree.count(n.key)) dropNode(w, n.key), ++dropped;
    for (const auto& k : cuts) {
      if (auto raw = w.getMeta(cutKey(k)))
        if (auto c = decodeCut(*raw))
          for (const auto& p : c->pieces) w.putMeta(pieceKey(p.cell, k), "");
    }
  });
  store.write([&](WriteTxn& w) {
    for (const auto& k : cuts) {
      for (const auto& m : {srcKey(k), srchKey(k), cutKey(k)})
        if (w.getMeta(m)) w.eraseMeta(m);
    }
  });
  store.write([&](WriteTxn& w) { w.eraseMeta(kLeavesKey); });
  log.info("recut: off ({}): {} source tiles put back, {} re-cut nodes dropped", options.mode, restored, dropped);
  
  return restored;
}

/// A piece of a cell's leaf: which source (index into the sources) and its cut record entry.
struct PieceRef {
  std::size_t source;
  CutPiece piece;
};
using CellMap = std::map<TileKey, std::vector<PieceRef>, bool (*)(const TileKey&, const TileKey&)>;

struct CutPass {
  std::vector<std::optional<CutRecord>> cuts;  ///< per source
  std::size_t reused = 0, done = 0, written = 0, largestJob = 0;
  ExecutorStats stats;
};

/// Pass 1: every source tile cut by the cell grid of `level` (its pieces and cut record committed,
/// its ingested mesh moved out of its node), or its cut record reused.
CutPass cutSources(TileStore& store, std::vector<SourceState>& src, const QuadtreeFrame& frame, int level,
                   std::uint64_t cutOptHash, const BudgetOptions& budget, Profiler& profiler, std::size_t profilerStage) {
  CutPass pass;
  std::mutex mu;
  // ---- 1. cut jobs, one source tile each ----
  pass.cuts.resize(src.size());
  std::map<TileKey, std::size_t> srcIndex;
  for (std::size_t i = 0; i < src.size(); ++i) srcIndex[src[i].key] = i;
  {
    ReadTxn txn = store.read();
    for (std::size_t i = 0; i < src.size(); ++i) {
      const std::uint64_t h = fnvU64(src[i].ingestHash, cutOptHash);
      if (src[i].held != Held::Meta) continue;  // freshly ingested: its mesh is to be moved anyway
      if (auto raw = txn.getMeta(cutKey(src[i].key)))
        if (auto c = decodeCut(*raw); c && c->hash == h) pass.cuts[i] = std::move(*c), ++pass.reused;
    }
  }
  {
    std::vector<Job> jobs;
    for (std::size_t i = 0; i < src.size(); ++i)
      if (!pass.cuts[i]) jobs.push_back(Job{0, src[i].key, 6 * src[i].bytes + (4u << 20), 0});
    for (const Job& j : jobs) pass.largestJob = std::max(pass.largestJob, j.bytes);
    StageSpec spec{"recut-cut", 0, [&](const Job& job) {
                     const std::size_t i = srcIndex.at(job.key);
                     SourceState& s = src[i];
                     Profiler::Scope scope(profiler, profilerStage, "recut cut " + job.key.name());
                     Mesh mesh;
                     std::string head, blob;
                     std::optional<CutRecord> old;
                     {
                       ReadTxn txn = store.read();
                       if (s.held == Held::Node) {
                         auto m = txn.getMesh(s.key, true);
                         auto info = txn.getNode(s.key);
                         if (!m || !info) throw StoreError("recut: node " + s.key.name() + " disappeared");
                         mesh = std::move(*m);
                         blob = recut::encodeMeshBlob(mesh);
                         head = encodeHead(SourceHead{s.ingestHash, s.bounds, nodeInfoBytes(*info)});
                       } else {
                         auto raw = txn.getMeta(srcKey(s.key));
                         auto m = raw ? recut::decodeMeshBlob(*raw) : std::nullopt;
                         if (!m) throw StoreError("recut: the held mesh of " + s.key.name() + " is unreadable");
                         mesh = std::move(*m);
                       }
                       if (auto raw = txn.getMeta(cutKey(s.key))) old = decodeCut(*raw);
                     }
                     const std::uint64_t triangles = mesh.triangleCount();
                     auto pieces = recut::cutByGrid(mesh, frame, level);
                     mesh = Mesh{};
                     CutRecord rec;
                     rec.hash = fnvU64(s.ingestHash, cutOptHash);
                     std::vector<std::pair<std::string, std::string>> records;
                     for (auto& p : pieces) {
                       std::string b = recut::encodeMeshBlob(p.mesh);
                       rec.pieces.push_back({p.cell, fnv(b), p.bounds, b.size(), p.mesh.triangleCount()});
                       records.emplace_back(pieceKey(p.cell, s.key), std::move(b));
                     }
                     pieces.clear();
                     std::size_t out = 0;
                     store.write([&](WriteTxn& w) {
                       if (old)  // pieces of an earlier cut that this one has not
                         for (const auto& p : old->pieces)
                           if (std::none_of(rec.pieces.begin(), rec.pieces.end(), [&](const CutPiece& q) { return q.cell == p.cell; }))
                             w.putMeta(pieceKey(p.cell, s.key), "");
                       for (const auto& [k, v] : records) w.putMeta(k, v), out += v.size();
                       w.putMeta(cutKey(s.key), encodeCut(rec));
                       if (s.held == Held::Node) {  // the ingested mesh moves out of the tree
                         w.putMeta(srcKey(s.key), blob);
                         w.putMeta(srchKey(s.key), head);
                         w.eraseNode(s.key);
                       }
                     });
                     std::lock_guard lk(mu);
                     s.held = Held::Meta;
                     pass.cuts[i] = std::move(rec);
                     ++pass.done;
                     pass.written += records.size();
                     scope.setTriangles(triangles);
                     scope.finish(blob.size(), out, false, false);
                   }};
    if (!jobs.empty()) {
      StreamingExecutor exec({spec}, budget.memoryBytes, budget.threads);
      pass.stats = exec.run(std::move(jobs));
    }
  }
  return pass;
}

struct CellPass {
  std::size_t built = 0, reused = 0, largestJob = 0;
  ExecutorStats stats;
};

/// Pass 3: every cell's leaf node from its pieces (or kept where its completion record matches).
CellPass buildCells(TileStore& store, const std::vector<SourceState>& src, const CellMap& into,
                    const std::map<TileKey, std::uint64_t>& identity, const std::string& cellConfig,
                    const QuadtreeFrame& frame, const BudgetOptions& budget, Profiler& profiler,
                    std::size_t profilerStage) {
  CellPass pass;
  std::mutex mu;
  {
    std::vector<Job> jobs;
    ReadTxn txn = store.read();
    for (const auto& [k, ps] : into) {
      const auto d = txn.getDone(kStage, k);
      if (d && d->configHash == cellConfig && d->inputHash == identity.at(k) && txn.contentHash(k) == d->outputHash) {
        ++pass.reused;
        continue;
      }
      std::size_t bytes = 0;
      for (const auto& r : ps) bytes += std::size_t(r.piece.bytes);
      jobs.push_back(Job{0, k, 3 * bytes + (4u << 20), 0});
    }
    for (const Job& j : jobs) pass.largestJob = std::max(pass.largestJob, j.bytes);
    StageSpec spec{"recut-cell", 0, [&](const Job& job) {
                     const auto& ps = into.at(job.key);
                     Profiler::Scope scope(profiler, profilerStage, "recut cell " + job.key.name());
                     std::vector<Mesh> parts;
                     std::size_t in = 0;
                     std::string names;
                     {
                       ReadTxn rt = store.read();
                       for (const auto& r : ps) {
                         const TileKey& sk = src[r.source].key;
                         auto raw = rt.getMeta(pieceKey(r.piece.cell, sk));
                         auto m = raw && fnv(*raw) == r.piece.hash ? recut::decodeMeshBlob(*raw) : std::nullopt;
                         if (!m) {
                           // Lost: the source is cut again next run.
                           store.write([&](WriteTxn& w) { w.eraseMeta(cutKey(sk)); });
                           throw StoreError("recut: piece " + r.piece.cell.name() + " of " + sk.name() +
                                            " is missing from the store: run again");
                         }
                         in += raw->size();
                         parts.push_back(std::move(*m));
                         const std::string& n = src[r.source].name;
                         if (names.find(n) == std::string::npos) names += (names.empty() ? "" : ",") + n;
                       }
                     }
                     // The seams between the pieces welded inside the cell (float positions of other
                     // producers' tiles leave them micrometres apart), its sides left as cut.
                     Mesh mesh = recut::mergePieces(std::move(parts), recut::cellBox(job.key, frame));
                     if (const std::string v = mesh.validate(); !v.empty())
                       throw std::runtime_error("recut " + job.key.name() + ": merged mesh invalid: " + v);
                     NodeInfo info;
                     info.key = job.key;
                     info.geometricError = 0;
                     info.contentBounds = mesh.bounds();
                     info.subtreeBounds = info.contentBounds;
                     info.triangles = mesh.triangleCount();
                     info.sourceTriangles = info.triangles;
                     info.textureCount = std::uint32_t(mesh.textures.size());
                     for (const auto& t : mesh.textures) info.texels += std::uint64_t(t.width) * t.height;
                     info.source = names.size() > 200 ? names.substr(0, 200) + ",..." : names;
                     const std::size_t out = mesh.storedBytes();
                     store.write([&](WriteTxn& w) {
                       dropNode(w, job.key);  // whatever was here (a source tile, an older leaf) and its records
                       w.putNode(info, mesh);
                       w.putDone(kStage, job.key, DoneRecord{cellConfig, out, identity.at(job.key), w.contentHash(job.key).value_or(0)});
                     });
                     std::lock_guard lk(mu);
                     ++pass.built;
                     scope.setTriangles(info.triangles);
                     scope.finish(in, out, false, false);
                   }};
    if (!jobs.empty()) {
      StreamingExecutor exec({spec}, budget.memoryBytes, budget.threads);
      pass.stats = exec.run(std::move(jobs));
    }
  }
  return pass;
}

}  // namespace

bool recutBefore(const ReadTxn& txn) { return hasMeta(txn, kLeavesKey); }

std::set<TileKey> recutTreeNodes(const ReadTxn& txn) {
  const auto raw = txn.getMeta(kLeavesKey);
  if (!raw) return {};
  return withAncestors(decodeLeaves(*raw));
}

bool recutHoldsSource(const ReadTxn& txn, const TileKey& key, std::uint64_t ingestOutputHash) {
  const auto raw = txn.getMeta(srchKey(key));
  if (!raw) return false;
  const auto h = decodeHead(*raw);
  return h && h->ingestHash == ingestOutputHash && hasMeta(txn, srcKey(key));
}

void recutTree(const std::vector<TileKey>& leaves, std::set<TileKey>& internal, std::map<TileKey, int>& pending,
               std::vector<TileKey>& ready) {
  internal.clear();
  pending.clear();
  ready.clear();
  const std::set<TileKey> leafSet(leaves.begin(), leaves.end());
  for (const auto& k : withAncestors(leaves))
    if (!leafSet.count(k)) internal.insert(k);
  for (const auto& k : internal) pending[k] = 0;
  for (const auto& k : internal)
    if (k.level > 0) ++pending[k.parent()];  // internal children are not done yet; leaves are
  for (const auto& k : internal)
    if (pending[k] == 0) ready.push_back(k);
  std::sort(ready.begin(), ready.end(), depthFirstLess);
}

RecutPhaseResult runRecutPhase(TileStore& store, const std::vector<TileKey>& sourceKeys, const QuadtreeFrame& frame,
                               const recut::RecutOptions& options, const BudgetOptions& budget, Profiler& profiler,
                               std::size_t profilerStage, spdlog::logger& log,
                               const std::function<void(const TileKey&)>& reingest) {
  RecutPhaseResult result;
  const auto tStart = Clock::now();
  std::vector<TileKey> keys = sourceKeys;
  std::sort(keys.begin(), keys.end(), depthFirstLess);
  keys.erase(std::unique(keys.begin(), keys.end()), keys.end());

  // ---- where each source's ingested mesh is ----
  std::vector<SourceState> src;
  std::size_t reread = 0;
  for (const auto& k : keys)
    if (SourceState s = locate(store, k); s.held != Held::None) src.push_back(std::move(s));
  const bool before = recutBefore(store.read());

  // ---- decide ----
  std::vector<recut::LeafExtent> extents;
  for (const auto& s : src) extents.push_back({s.key, s.bounds});
  const recut::Alignment al = recut::checkAlignment(extents, frame, options.tolerance);
  const bool active = !src.empty() && (options.mode == "on" || (options.mode == "auto" && al.misaligned));
  nlohmann::json alignment = {{"misaligned", al.misaligned},      {"leaves", al.leaves},
                              {"off_level", al.offLevel},         {"overrunning", al.overrunning},
                              {"overlapping_pairs", al.overlapping}, {"max_overrun_m", al.maxOverrun}};

  if (!active) {
    std::size_t restored = 0;
    if (before) restored = restoreSources(store, src, keys, options, log);
    result.report = {{"mode", options.mode}, {"active", false}, {"alignment", alignment}, {"restored_tiles", restored}};
    if (al.misaligned && options.mode == "off") log.warn("recut: off, but the leaves do not line up with the cells: {}", al.why);
    return result;
  }
  for (auto& s : src) {
    if (s.held != Held::Rewritten) continue;
    // The store has no ingested mesh of it (an earlier run's stitch or colour phase rewrote its
    // node): read it again.
    log.info("recut {}: the ingested mesh is not in the store (rewritten by a leaf phase): read again", s.key.name());
    store.write([&](WriteTxn& w) { w.eraseDone("ingest", s.key); });
    reingest(s.key);
    s = locate(store, s.key);
    ++reread;
    if (s.held != Held::Node) throw StoreError("recut: the ingested mesh of " + s.key.name() + " is not in the store after reading it again");
  }
  if (options.mode == "auto") log.info("recut: the leaves do not line up with the quadtree cells ({}): re-cut", al.why);

  const int level = recut::recutLevel(extents, frame);
  char optText[200];
  std::snprintf(optText, sizeof optText, "recut v%d level %d frame %.17g %.17g %.17g %d", recut::kRecutAlgorithmVersion,
                level, frame.originX, frame.originY, frame.rootSize, frame.leafLevel);
  const std::uint64_t cutOptHash = fnv(std::string(optText));
  std::snprintf(optText, sizeof optText, "recut v%d level %d tol %.17g frame %.17g %.17g %.17g %d",
                recut::kRecutAlgorithmVersion, level, options.tolerance, frame.originX, frame.originY, frame.rootSize,
                frame.leafLevel);
  const std::string cellConfig = hex(fnv(std::string(optText)));

  const auto t1 = Clock::now();
  CutPass cp = cutSources(store, src, frame, level, cutOptHash, budget, profiler, profilerStage);
  auto& cuts = cp.cuts;
  const double cutSeconds = since(t1);

  // ---- 2. cells and strips (from the cut records only) ----
  CellMap byCell(&depthFirstLess);
  for (std::size_t i = 0; i < src.size(); ++i)
    for (const auto& p : cuts[i]->pieces) byCell[p.cell].push_back({i, p});
  std::vector<recut::CellContent> content;
  for (const auto& [k, ps] : byCell) {
    recut::CellContent c{k, {}};
    for (const auto& r : ps) c.bounds.extend(r.piece.bounds);
    content.push_back(c);
  }
  const auto target = recut::foldStrips(content, frame, options.tolerance);
  CellMap into(&depthFirstLess);
  {
    std::size_t i = 0;
    for (const auto& [k, ps] : byCell) {
      for (const auto& r : ps) into[target[i]].push_back(r);
      ++i;
    }
  }
  std::size_t folded = 0;
  for (std::size_t i = 0; i < content.size(); ++i) folded += target[i] == content[i].cell ? 0 : 1;
  std::vector<TileKey> leaves;
  for (auto& [k, ps] : into) {
    // The order recut::recutLeaves merges in: by source, then by the cell the piece was cut into.
    std::sort(ps.begin(), ps.end(), [](const PieceRef& a, const PieceRef& b) {
      if (a.source != b.source) return a.source < b.source;
      return depthFirstLess(a.piece.cell, b.piece.cell);
    });
    leaves.push_back(k);
  }

  // ---- 3. cell jobs ----
  const auto t3 = Clock::now();
  std::map<TileKey, std::uint64_t> identity;
  for (const auto& [k, ps] : into) {
    std::uint64_t h = fnv(cellConfig);
    for (const auto& r : ps) {
      const auto e = src[r.source].key.encode();
      h = fnv(e.data(), e.size(), h);
      const auto c = r.piece.cell.encode();
      h = fnv(c.data(), c.size(), h);
      h = fnvU64(r.piece.hash, h);
    }
    identity[k] = h;
  }
  const CellPass cells = buildCells(store, src, into, identity, cellConfig, frame, budget, profiler, profilerStage);
  const double cellSeconds = since(t3);

  // ---- the tree is the re-cut leaves and their ancestors: every other node goes ----
  std::size_t dropped = 0;
  {
    const std::set<TileKey> tree = withAncestors(leaves);
    const auto nodes = store.read().listNodes();
    std::vector<TileKey> oldLeaves;
    if (auto raw = store.read().getMeta(kLeavesKey)) oldLeaves = decodeLeaves(*raw);
    store.write([&](WriteTxn& w) {
      for (const auto& n : nodes)
        if (!tree.count(n.key)) dropNode(w, n.key), ++dropped;
      for (const auto& k : oldLeaves)
        if (!std::binary_search(leaves.begin(), leaves.end(), k, depthFirstLess)) w.eraseDone(kStage, k);
      w.putMeta(kLeavesKey, encodeLeaves(leaves));
    });
  }

  std::size_t sourceTriangles = 0, pieces = 0;
  for (const auto& c : cuts)
    for (const auto& p : c->pieces) sourceTriangles += p.triangles, ++pieces;
  result.active = true;
  result.leaves = leaves;
  result.peakInFlightBytes = std::max(cp.stats.peakInFlightBytes, cells.stats.peakInFlightBytes);
  result.report = {{"mode", options.mode},
                   {"active", true},
                   {"alignment", alignment},
                   {"level", level},
                   {"sources", src.size()},
                   {"sources_read_again", reread},
                   {"cuts_done", cp.done},
                   {"cuts_reused", cp.reused},
                   {"pieces", pieces},
                   {"pieces_written", cp.written},
                   {"cells", leaves.size()},
                   {"strips_folded", folded},
                   {"cells_built", cells.built},
                   {"cells_reused", cells.reused},
                   {"piece_triangles", sourceTriangles},
                   {"nodes_dropped", dropped},
                   {"peakInFlightBytes", result.peakInFlightBytes},
                   {"largestJobBytes", std::max(cp.largestJob, cells.largestJob)},
                   {"seconds", {{"cut", cutSeconds}, {"cells", cellSeconds}, {"total", since(tStart)}}}};
  log.info("recut: {} source tiles into {} cells of level {} ({} pieces, {} strips folded); {} tiles cut, {} reused; {} cells "
           "built, {} reused ({:.1f} s)",
           src.size(), leaves.size(), level, pieces, folded, cp.done, cp.reused, cells.built, cells.reused, since(tStart));
  return result;
}

}  // namespace citylod

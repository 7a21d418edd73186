// The colour phase over the store (see colour_phase.h). The method is stages/colour; this file is
// the out-of-core, resumable driver: what is read when, what is kept, what is committed.
#include "engine/colour_phase.h"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <map>
#include <mutex>
#include <optional>
#include <sstream>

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

/// Hash of a tile's textures: format, size and bytes of each, in order.
std::uint64_t texturesHash(const std::vector<Texture>& ts) {
  std::uint64_t h = kFnvBasis;
  for (const Texture& t : ts) {
    const std::uint64_t head[4] = {std::uint64_t(t.format), t.width, t.height, t.channels};
    h = fnv(head, sizeof head, h);
    h = fnv(t.bytes.data(), t.bytes.size(), h);
  }
  return h;
}

/// Hash of what border samples point into: positions, UVs, triangles and their texture ids (a
/// stitched tile has other triangles: its samples are taken again).
std::uint64_t geometryHash(const Mesh& m) {
  std::uint64_t h = fnv(m.positions.data(), m.positions.size() * sizeof(m.positions[0]));
  h = fnv(m.uvs.data(), m.uvs.size() * sizeof(m.uvs[0]), h);
  h = fnv(m.indices.data(), m.indices.size() * sizeof(m.indices[0]), h);
  return fnv(m.faceTexture.data(), m.faceTexture.size() * sizeof(m.faceTexture[0]), h);
}

// Records: little-endian, layouts in storage/README.md (engine/core/record_io.h).
std::string origKey(const TileKey& k) { return "colour/orig/" + keyHex(k); }
std::string borderKey(const TileKey& a, const TileKey& b) { return "colour/border/" + keyHex(a) + keyHex(b); }

/// Backup of a tile's original textures: "COT1", u64 originalHash, u64 writtenHash, u32 count,
/// per texture u8 format, u32 width, u32 height, u8 channels, u64 n, n bytes.
struct Backup {
  std::uint64_t originalHash = 0, writtenHash = 0;
  std::vector<Texture> textures;
};
std::string encodeBackup(const Backup& b) {
  Writer w;
  w.raw("COT1", 4);
  w.put(b.originalHash);
  w.put(b.writtenHash);
  w.put(std::uint32_t(b.textures.size()));
  for (const Texture& t : b.textures) {
    w.put(std::uint8_t(t.format));
    w.put(t.width);
    w.put(t.height);
    w.put(t.channels);
    w.put(std::uint64_t(t.bytes.size()));
    w.raw(t.bytes.data(), t.bytes.size());
  }
  return std::move(w.s);
}
std::optional<Backup> decodeBackup(const std::string& s, bool withTextures) {
  Reader r{s};
  if (!r.magic("COT1")) return std::nullopt;
  Backup b;
  b.originalHash = r.get<std::uint64_t>();
  b.writtenHash = r.get<std::uint64_t>();
  const auto n = r.get<std::uint32_t>();
  if (!r.ok) return std::nullopt;
  if (!withTextures) return b;
  for (std::uint32_t i = 0; i < n && r.ok; ++i) {
    Texture t;
    t.format = ImageFormat(r.get<std::uint8_t>());
    t.width = r.get<std::uint32_t>();
    t.height = r.get<std::uint32_t>();
    t.channels = r.get<std::uint8_t>();
    const auto len = r.get<std::uint64_t>();
    if (!r.ok || len > s.size() - r.at) return std::nullopt;
    t.bytes.assign(s.begin() + std::ptrdiff_t(r.at), s.begin() + std::ptrdiff_t(r.at + len));
    r.at += len;
    b.textures.push_back(std::move(t));
  }
  if (!r.ok || r.at != s.size()) return std::nullopt;
  return b;
}

/// Border samples of one pair: "CBS1", u64 samplingHash, u32 n, n x 60 bytes (u32 triangle,
/// 3 f32 bary, on a; the same on b; 3 f32 Lab on a; 3 f32 Lab on b; f32 distance).
std::string encodeBorder(std::uint64_t hash, const colour::BorderSamples& bs) {
  Writer w;
  w.raw("CBS1", 4);
  w.put(hash);
  w.put(std::uint32_t(bs.samples.size()));
  for (const auto& s : bs.samples) {
    w.put(s.a.triangle);
    for (float f : s.a.bary) w.put(f);
    w.put(s.b.triangle);
    for (float f : s.b.bary) w.put(f);
    for (float f : s.labA) w.put(f);
    for (float f : s.labB) w.put(f);
    w.put(s.distance);
  }
  return std::move(w.s);
}
std::optional<colour::BorderSamples> decodeBorder(const std::string& s, std::uint64_t expectHash) {
  Reader r{s};
  if (!r.magic("CBS1")) return std::nullopt;
  if (r.get<std::uint64_t>() != expectHash) return std::nullopt;
  const auto n = r.get<std::uint32_t>();
  if (!r.ok || std::size_t(n) * 60 != s.size() - r.at) return std::nullopt;
  colour::BorderSamples out;
  out.samples.resize(n);
  for (auto& x : out.samples) {
    x.a.triangle = r.get<std::uint32_t>();
    for (float& f : x.a.bary) f = r.get<float>();
    x.b.triangle = r.get<std::uint32_t>();
    for (float& f : x.b.bary) f = r.get<float>();
    for (float& f : x.labA) f = r.get<float>();
    for (float& f : x.labB) f = r.get<float>();
    x.distance = r.get<float>();
  }
  return out;
}

/// The graph solution: "CGS2", u64 graphHash, u32 tiles, per tile 3 f64 Lab gains, 3 f64 Lab
/// offsets, 3 f64 sRGB gammas, 3 f64 sRGB log gains (colour::GainOffset).
std::string encodeGraph(std::uint64_t hash, const std::vector<colour::GainOffset>& g) {
  Writer w;
  w.raw("CGS2", 4);
  w.put(hash);
  w.put(std::uint32_t(g.size()));
  for (const auto& x : g) {
    for (double v : x.gain) w.put(v);
    for (double v : x.offset) w.put(v);
    for (double v : x.rgbGamma) w.put(v);
    for (double v : x.rgbLogGain) w.put(v);
  }
  return std::move(w.s);
}
std::optional<std::vector<colour::GainOffset>> decodeGraph(const std::string& s, std::uint64_t hash, std::size_t tiles) {
  Reader r{s};
  if (!r.magic("CGS2") || r.get<std::uint64_t>() != hash || r.get<std::uint32_t>() != tiles) return std::nullopt;
  std::vector<colour::GainOffset> g(tiles);
  for (auto& x : g) {
    for (double& v : x.gain) v = r.get<double>();
    for (double& v : x.offset) v = r.get<double>();
    for (double& v : x.rgbGamma) v = r.get<double>();
    for (double& v : x.rgbLogGain) v = r.get<double>();
  }
  if (!r.ok || r.at != s.size()) return std::nullopt;
  return g;
}

std::string borderOptionsText(const colour::BorderOptions& o) {
  std::ostringstream s;
  s.precision(17);
  s << "tol=" << o.tolerance << ";centroids=" << o.sampleTriangleCentroids << ";inset=" << o.insetTexels << ";f=";
  for (float f : o.edgeFractions) s << f << ",";
  return s.str();
}

struct TileState {
  TileKey key;
  bool present = false;        ///< the store has the node and its mesh
  Box3 bounds;
  std::uint64_t currentHash = 0;   ///< textures in the store now
  std::uint64_t originalHash = 0;  ///< the original textures (= currentHash unless fromBackup)
  std::uint64_t geometryHash = 0;  ///< positions, UVs, triangles and their textures (samples point into them)
  bool fromBackup = false;         ///< the store holds our output; the originals are in colour/orig
  std::size_t sampleBytes = 0, applyBytes = 0;
  std::size_t textures = 0;
  std::size_t encodedBytes = 0;  ///< the original textures' encoded bytes
};

std::size_t meshBytes(const Mesh& m) {
  return m.positions.size() * 8 + m.uvs.size() * 4 + m.indices.size() * 4 + m.faceTexture.size() * 4 +
         m.faceChart.size() * 4;
}

}  // namespace

std::size_t estimateColourSampleBytes(const Mesh& mesh, std::size_t encodedBytes) {
  std::size_t decoded = 0;
  for (const Texture& t : mesh.textures) decoded += std::size_t(t.width) * t.height * std::max<std::size_t>(1, std::min<std::size_t>(t.channels, 3));
  // mesh + encoded bytes + decoded 8-bit images + grid, boundary mask and weld map (~64 B/triangle).
  return meshBytes(mesh) + encodedBytes + decoded + 64 * mesh.triangleCount() + 48 * mesh.vertexCount();
}

std::size_t estimateColourApplyBytes(const Mesh& mesh, std::size_t encodedBytes) {
  std::size_t largest = 0;
  for (const Texture& t : mesh.textures) largest = std::max(largest, std::size_t(t.width) * t.height);
  // The mesh and its putNode serialisation; the encoded textures six times at the commit (the
  // store's current ones, the originals, the copy in the backup, the backup record, the new ones
  // and their serialisation); one decoded texture with its float offsets, labels, triangle ids,
  // distance map and band index (~48 B/texel); the field's LDLT (~600 B/vertex) and weld map and
  // edges (~64 B/triangle). The field is freed before the textures are decoded, so its term is
  // also the room of the border band solve (~424 B per band texel + ~300 B per sample: triplets,
  // matrix, LDLT fill ~6.5/unknown, right-hand sides); the samples' own 200 B each are added per
  // job. Measured on production5 (3 tiles): largest band 24.7k texels (~10.5 MB) against a field
  // term of ~42 MB; apply pass 51.5 MB resident against a largest job of 113.4 MB
  // (stages/colour/README.md).
  return 2 * meshBytes(mesh) + 6 * encodedBytes + 48 * largest + 600 * mesh.vertexCount() + 64 * mesh.triangleCount();
}

// ---- the plan's global share (subtree jobs) ----
// "CGP1", u32 tiles, per tile 9-byte key, u8 present, 6 f64 bounds (min, max), u64 originalHash,
// u64 geometryHash;
// u32 borders, per border u32 a, u32 b, u64 n, n bytes (the CBS1 record); u64 n, n bytes (CGS2).
std::string encodeColourGlobal(const ColourGlobal& g) {
  Writer w;
  w.raw("CGP1", 4);
  w.put(std::uint32_t(g.tiles.size()));
  for (const auto& t : g.tiles) {
    const auto k = t.key.encode();
    w.raw(k.data(), k.size());
    w.put(std::uint8_t(t.present));
    for (double v : t.bounds.min) w.put(v);
    for (double v : t.bounds.max) w.put(v);
    w.put(t.originalHash);
    w.put(t.geometryHash);
  }
  w.put(std::uint32_t(g.borders.size()));
  for (const auto& b : g.borders) {
    w.put(b.a);
    w.put(b.b);
    w.put(std::uint64_t(b.record.size()));
    w.raw(b.record.data(), b.record.size());
  }
  w.put(std::uint64_t(g.graph.size()));
  w.raw(g.graph.data(), g.graph.size());
  return std::move(w.s);
}

std::optional<ColourGlobal> decodeColourGlobal(const std::string& s) {
  Reader r{s};
  if (!r.magic("CGP1")) return std::nullopt;
  ColourGlobal g;
  const auto n = r.get<std::uint32_t>();
  if (!r.ok || std::size_t(n) * 74 > s.size() - r.at) return std::nullopt;
  g.tiles.resize(n);
  for (auto& t : g.tiles) {
    std::uint8_t k[9];
    for (auto& b : k) b = r.get<std::uint8_t>();
    if (!r.ok || k[8] > TileKey::kMaxLevel) return std::nullopt;  // decode's precondition
    t.key = TileKey::decode(k);
    const auto again = t.key.encode();  // a key is written one way only
    if (!std::equal(again.begin(), again.end(), k)) return std::nullopt;
    const auto present = r.get<std::uint8_t>();
    if (present > 1) return std::nullopt;
    t.present = present == 1;
    for (double& v : t.bounds.min) v = r.get<double>();
    for (double& v : t.bounds.max) v = r.get<double>();
    t.originalHash = r.get<std::uint64_t>();
    t.geometryHash = r.get<std::uint64_t>();
  }
  for (std::size_t i = 1; i < g.tiles.size(); ++i)
    if (!depthFirstLess(g.tiles[i - 1].key, g.tiles[i].key)) return std::nullopt;
  const auto nb = r.get<std::uint32_t>();
  if (!r.ok || std::size_t(nb) * 16 > s.size() - r.at) return std::nullopt;
  g.borders.resize(nb);
  auto bytes = [&](std::string& out) {
    const auto len = r.get<std::uint64_t>();
    if (!r.ok || len > s.size() - r.at) return r.ok = false;
    out.assign(s, r.at, std::size_t(len));
    r.at += std::size_t(len);
    return true;
  };
  for (auto& b : g.borders) {
    b.a = r.get<std::uint32_t>();
    b.b = r.get<std::uint32_t>();
    if (!r.ok || b.a >= n || b.b >= n || b.a == b.b || !bytes(b.record)) return std::nullopt;
  }
  if (!bytes(g.graph) || r.at != s.size()) return std::nullopt;
  return g;
}

void importColourGlobal(TileStore& store, const ColourGlobal& g, const std::vector<TileKey>& onlyTiles) {
  std::vector<TileKey> only = onlyTiles;
  std::sort(only.begin(), only.end(), depthFirstLess);
  auto wanted = [&](std::uint32_t i) {
    return only.empty() || std::binary_search(only.begin(), only.end(), g.tiles[i].key, depthFirstLess);
  };
  store.write([&](WriteTxn& w) {
    for (const auto& b : g.borders) {
      if (!wanted(b.a) && !wanted(b.b)) continue;
      const std::string key = borderKey(g.tiles[b.a].key, g.tiles[b.b].key);
      if (w.getMeta(key) != b.record) w.putMeta(key, b.record);
    }
    if (w.getMeta("colour/graph") != g.graph) w.putMeta("colour/graph", g.graph);
  });
}

std::vector<std::pair<std::string, std::string>> colourLeafRecords(const ReadTxn& txn, const TileKey& key) {
  std::vector<std::pair<std::string, std::string>> out;
  if (auto raw = txn.getMeta(origKey(key))) out.emplace_back(origKey(key), std::move(*raw));
  return out;
}

ColourPhaseResult runColourPhase(TileStore& store, const std::vector<TileKey>& leafKeys,
                                 const colour::ColourOptions& options, const BudgetOptions& budget,
                                 const std::string& configHash, Profiler& profiler, std::size_t profilerStage,
                                 spdlog::logger& log, const ColourPhaseScope& part) {
  ColourPhaseResult result;
  const auto tStart = Clock::now();
  std::vector<TileKey> leaves = leafKeys;
  std::sort(leaves.begin(), leaves.end(), depthFirstLess);
  leaves.erase(std::unique(leaves.begin(), leaves.end()), leaves.end());
  const std::vector<TileKey> localKeys = leaves;
  // A part of a planned build: the index space is the plan's tiles; only ours are balanced.
  std::vector<char> local;
  if (part.global) {
    std::vector<TileKey> all;
    for (const auto& t : part.global->tiles) all.push_back(t.key);
    for (const auto& k : leaves)
      if (!std::binary_search(all.begin(), all.end(), k, depthFirstLess))
        throw ConfigError("colour: tile " + k.name() + " is not in the colour plan (the input changed since plan): plan again");
    local.assign(all.size(), 0);
    for (std::size_t i = 0; i < all.size(); ++i)
      local[i] = std::binary_search(leaves.begin(), leaves.end(), all[i], depthFirstLess) ? 1 : 0;
    leaves = std::move(all);
  }
  const std::uint32_t n = std::uint32_t(leaves.size());
  if (!part.global) local.assign(n, 1);
  std::map<TileKey, std::uint32_t> indexOf;
  for (std::uint32_t i = 0; i < n; ++i) indexOf[leaves[i]] = i;

  // ---- prepare: which textures are the originals, fingerprints, estimates (one tile at a time) ----
  std::vector<TileState> tiles(n);
  {
    ReadTxn txn = store.read();
    for (std::uint32_t i = 0; i < n; ++i) {
      TileState& s = tiles[i];
      s.key = leaves[i];
      if (!local[i]) {  // another part's tile: what the plan saw
        const auto& g = part.global->tiles[i];
        s.present = g.present;
        s.bounds = g.bounds;
        s.currentHash = s.originalHash = g.originalHash;
        s.geometryHash = g.geometryHash;
        continue;
      }
      auto mesh = txn.getMesh(s.key, false);
      if (!mesh || mesh->triangleCount() == 0) continue;
      s.present = true;
      s.bounds = mesh->bounds();
      s.textures = mesh->textures.size();
      s.geometryHash = geometryHash(*mesh);
      std::vector<Texture> cur;
      std::size_t encoded = 0;
      for (std::uint16_t t = 0; t < mesh->textures.size(); ++t) {
        auto tex = txn.getTexture(s.key, t);
        if (!tex) throw StoreError("colour: texture " + std::to_string(t) + " of " + s.key.name() + " missing");
        encoded += tex->bytes.size();
        cur.push_back(std::move(*tex));
      }
      s.currentHash = texturesHash(cur);
      s.originalHash = s.currentHash;
      if (auto raw = txn.getMeta(origKey(s.key))) {
        auto b = decodeBackup(*raw, false);
        if (b && b->writtenHash == s.currentHash) {
          s.fromBackup = true;
          s.originalHash = b->originalHash;
          encoded = std::max(encoded, raw->size());
        }
      }
      s.encodedBytes = encoded;
      s.sampleBytes = estimateColourSampleBytes(*mesh, 0);
      s.applyBytes = estimateColourApplyBytes(*mesh, encoded);
    }
  }
  if (part.global)
    for (std::uint32_t i = 0; i < n; ++i) {
      const auto& g = part.global->tiles[i];
      if (local[i] && (tiles[i].present != g.present || tiles[i].originalHash != g.originalHash ||
                       tiles[i].geometryHash != g.geometryHash))
        throw ConfigError("colour: tile " + leaves[i].name() +
                          " differs from the colour plan's (its mesh or original textures changed since plan): plan again");
    }
  std::size_t restoredTiles = 0, balancedBefore = 0;
  for (const auto& s : tiles) balancedBefore += s.fromBackup;

  // The mesh of tile i with its original textures.
  auto loadOriginal = [&](const ReadTxn& txn, std::uint32_t i, std::vector<Texture>* current) -> Mesh {
    const TileState& s = tiles[i];
    auto mesh = txn.getMesh(s.key, true);
    if (!mesh) throw StoreError("colour: mesh of " + s.key.name() + " disappeared");
    if (current) *current = mesh->textures;
    if (s.fromBackup) {
      auto raw = txn.getMeta(origKey(s.key));
      auto b = raw ? decodeBackup(*raw, true) : std::nullopt;
      if (!b || b->textures.size() != mesh->textures.size())
        throw StoreError("colour: backup of the original textures of " + s.key.name() + " is unreadable");
      mesh->textures = std::move(b->textures);
    }
    return std::move(*mesh);
  };

  // Common to both writers: put the tile's textures (and backup) so that the store shows `textures`.
  auto commitTile = [&](WriteTxn& w, std::uint32_t i, const Mesh& mesh, const std::vector<Texture>& originals,
                        std::uint64_t newHash, const std::string& doneHash) {
    const TileState& s = tiles[i];
    if (newHash != s.currentHash) {
      auto info = w.getNode(s.key);
      if (!info) throw StoreError("colour: node " + s.key.name() + " disappeared");
      w.putNode(*info, mesh);
      Backup b;
      b.originalHash = s.originalHash;
      b.writtenHash = newHash;
      b.textures = originals;
      if (newHash != s.originalHash || s.fromBackup) w.putMeta(origKey(s.key), encodeBackup(b));
    }
    w.eraseFailure("colour", s.key);
    // outputHash: the textures left in the store, so a tile ingested again since is balanced
    // again even where the graph came out the same.
    if (!doneHash.empty()) w.putDone("colour", s.key, DoneRecord{doneHash, mesh.storedBytes(), 0, newHash});
  };

  if (!options.enabled) {
    // Off: give balanced tiles their originals back.
    for (std::uint32_t i = 0; i < n; ++i) {
      if (!tiles[i].fromBackup) continue;
      ReadTxn txn = store.read();
      Mesh m = loadOriginal(txn, i, nullptr);
      const std::vector<Texture> orig = m.textures;
      store.write([&](WriteTxn& w) { commitTile(w, i, m, orig, tiles[i].originalHash, ""); });
      ++restoredTiles;
    }
    result.report = {{"enabled", false}, {"tiles", n}, {"restoredTiles", restoredTiles}};
    return result;
  }

  // ---- hashes ----
  const std::string borderText = borderOptionsText(options.border);
  std::uint64_t graphHash = fnv(configHash);
  for (const auto& s : tiles) {
    graphHash = fnv(keyHex(s.key), graphHash);
    const std::uint64_t v[3] = {s.originalHash, std::uint64_t(s.present), s.geometryHash};
    graphHash = fnv(v, sizeof v, graphHash);
  }
  const std::string doneHash = configHash + "/" + hex(graphHash);
  if (part.global) importColourGlobal(store, *part.global, localKeys);

  // ---- 1. border samples ----
  std::vector<Box3> bounds(n);
  for (std::uint32_t i = 0; i < n; ++i)
    if (tiles[i].present) bounds[i] = tiles[i].bounds;
  const auto pairs = colour::candidatePairs(bounds, options.border.tolerance);
  std::vector<std::uint64_t> pairHash(pairs.size());
  std::vector<std::vector<std::size_t>> pairsOf(n);   // pair indices where the tile is the first
  std::vector<std::vector<std::size_t>> touching(n);  // pair indices touching the tile
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    const auto [a, b] = pairs[p];
    const std::uint64_t v[4] = {tiles[a].originalHash, tiles[b].originalHash, tiles[a].geometryHash, tiles[b].geometryHash};
    pairHash[p] = fnv(v, sizeof v, fnv(borderText));
    pairsOf[a].push_back(p);
    touching[a].push_back(p);
    touching[b].push_back(p);
  }
  std::vector<colour::LinkMoments> moments(pairs.size());
  std::vector<std::size_t> sampleCount(pairs.size(), 0);
  std::vector<char> pairDone(pairs.size(), 0);
  std::size_t reusedBorders = 0, sampledBorders = 0;
  {
    ReadTxn txn = store.read();
    for (std::size_t p = 0; p < pairs.size(); ++p)
      if (auto raw = txn.getMeta(borderKey(leaves[pairs[p].first], leaves[pairs[p].second])))
        if (auto bs = decodeBorder(*raw, pairHash[p])) {
          colour::BorderLink l{pairs[p].first, pairs[p].second, std::move(*bs)};
          moments[p] = colour::momentsOf(l);
          sampleCount[p] = l.samples.samples.size();
          pairDone[p] = 1;
          ++reusedBorders;
        }
  }
  std::mutex mu;
  std::vector<std::string> unreadable(n);  // first texture problem seen per tile
  ExecutorStats stats1, stats2;
  std::size_t largestJob = 0;  // a job larger than the budget runs alone
  const auto t1 = Clock::now();
  {
    std::vector<Job> jobs;
    if (part.global)  // a part samples nothing: the plan has every border touching its tiles
      for (std::size_t p = 0; p < pairs.size(); ++p)
        if (!pairDone[p] && (local[pairs[p].first] || local[pairs[p].second]))
          throw ConfigError("colour: the colour plan has no border samples of " + leaves[pairs[p].first].name() + " | " +
                            leaves[pairs[p].second].name() + " (plan again)");
    for (std::uint32_t a = 0; a < n && !part.global; ++a) {
      // a decoded (its encoded bytes dropped once decoded), and one b at a time while it is decoded.
      std::size_t largestB = 0;
      bool any = false;
      for (std::size_t p : pairsOf[a])
        if (!pairDone[p]) {
          any = true;
          const TileState& b = tiles[pairs[p].second];
          largestB = std::max(largestB, b.sampleBytes + b.encodedBytes);
        }
      if (any) jobs.push_back(Job{0, leaves[a], std::max(tiles[a].sampleBytes + tiles[a].encodedBytes, tiles[a].sampleBytes + largestB), 0});
    }
    StageSpec spec{"colour-border", 0, [&](const Job& job) {
                     const std::uint32_t a = indexOf.at(job.key);
                     Profiler::Scope scope(profiler, profilerStage, "colour border " + job.key.name());
                     ReadTxn txn = store.read();
                     Mesh ma = loadOriginal(txn, a, nullptr);
                     const std::size_t bytesInA = ma.storedBytes();
                     const colour::TileSampler sa(ma);
                     for (auto& t : ma.textures) std::vector<std::uint8_t>().swap(t.bytes);  // decoded now
                     std::size_t bytesIn = bytesInA, bytesOut = 0;
                     std::vector<std::pair<std::string, std::string>> records;  // one commit per job
                     for (std::size_t p : pairsOf[a]) {
                       if (pairDone[p]) continue;
                       const std::uint32_t b = pairs[p].second;
                       Mesh mb = loadOriginal(txn, b, nullptr);
                       bytesIn += mb.storedBytes();
                       const colour::TileSampler sb(mb);
                       for (auto& t : mb.textures) std::vector<std::uint8_t>().swap(t.bytes);
                       colour::BorderLink l{a, b, colour::sampleBorder(sa, sb, options.border)};
                       const std::string rec = encodeBorder(pairHash[p], l.samples);
                       bytesOut += rec.size();
                       records.emplace_back(borderKey(leaves[a], leaves[b]), rec);
                       std::lock_guard lk(mu);
                       moments[p] = colour::momentsOf(l);
                       sampleCount[p] = l.samples.samples.size();
                       ++sampledBorders;
                       if (!sb.diagnostics().items.empty() && unreadable[b].empty()) unreadable[b] = sb.diagnostics().summary();
                     }
                     store.write([&](WriteTxn& w) {
                       for (const auto& [k, v] : records) w.putMeta(k, v);
                     });
                     if (!sa.diagnostics().items.empty()) {
                       std::lock_guard lk(mu);
                       if (unreadable[a].empty()) unreadable[a] = sa.diagnostics().summary();
                     }
                     scope.finish(bytesIn, bytesOut, false, false);
                   }};
    for (const Job& j : jobs) largestJob = std::max(largestJob, j.bytes);
    if (!jobs.empty()) {
      StreamingExecutor exec({spec}, budget.memoryBytes, budget.threads);
      stats1 = exec.run(std::move(jobs));
    }
  }
  const double borderSeconds = since(t1);

  // ---- 2. graph solve ----
  const auto t2 = Clock::now();
  std::vector<colour::GainOffset> graph;
  bool graphReused = false;
  {
    ReadTxn txn = store.read();
    if (auto raw = txn.getMeta("colour/graph"))
      if (auto g = decodeGraph(*raw, graphHash, n)) graph = std::move(*g), graphReused = true;
  }
  if (!graphReused && part.global)
    throw ConfigError("colour: the colour plan's graph solution is not for these tiles and options (plan again)");
  if (!graphReused) {
    std::vector<colour::LinkMoments> live;
    for (std::size_t p = 0; p < pairs.size(); ++p)
      if (sampleCount[p] > 0) live.push_back(moments[p]);
    graph = colour::solveGraph(n, live, options.graph);
    const std::string rec = encodeGraph(graphHash, graph);
    store.write([&](WriteTxn& w) { w.putMeta("colour/graph", rec); });
  }
  const double graphSeconds = since(t2);

  if (part.planOut) {  // the plan: the global share, no tile is balanced here
    ColourGlobal& g = *part.planOut;
    g = {};
    for (const auto& s : tiles) g.tiles.push_back({s.key, s.present, s.bounds, s.originalHash, s.geometryHash});
    ReadTxn txn = store.read();
    for (std::size_t p = 0; p < pairs.size(); ++p)
      if (auto raw = txn.getMeta(borderKey(leaves[pairs[p].first], leaves[pairs[p].second])))
        g.borders.push_back({pairs[p].first, pairs[p].second, std::move(*raw)});
    g.graph = encodeGraph(graphHash, graph);
    std::size_t samples = 0;
    for (std::size_t p = 0; p < pairs.size(); ++p) samples += sampleCount[p];
    result.peakInFlightBytes = stats1.peakInFlightBytes;
    result.report = {{"enabled", true}, {"plan", true}, {"tiles", n}, {"borders", g.borders.size()}, {"samples", samples},
                     {"bordersSampled", sampledBorders}, {"bordersReused", reusedBorders}, {"graphReused", graphReused},
                     {"seconds", {{"border", borderSeconds}, {"graph", graphSeconds}, {"total", since(tStart)}}}};
    log.info("colour plan: {} tiles, {} borders ({} sampled, {} reused), {} samples, graph solved", n, g.borders.size(),
             sampledBorders, reusedBorders, samples);
    return result;
  }

  // ---- 3. field solve + apply, one tile per job ----
  const auto t3 = Clock::now();
  std::size_t skipped = 0, changed = 0, unchanged = 0, failed = 0;
  {
    std::vector<Job> jobs;
    ReadTxn txn = store.read();
    for (std::uint32_t i = 0; i < n; ++i) {
      if (!tiles[i].present || !local[i]) continue;
      auto d = txn.getDone("colour", leaves[i]);
      if (d && d->configHash == doneHash && d->outputHash == tiles[i].currentHash) {
        ++skipped;
        continue;
      }
      std::size_t samples = 0;
      for (std::size_t p : touching[i]) samples += sampleCount[p];
      // Per border sample its record (~200 B). The border band solve runs after the field is
      // freed and fits in the field's term of applyBytes on the data measured (production5's
      // largest band ~10.5 MB against ~42 MB; stages/colour/README.md "Memory").
      jobs.push_back(Job{0, leaves[i], tiles[i].applyBytes + samples * 200, 0});
    }
    StageSpec spec{"colour-apply", 0, [&](const Job& job) {
                     const std::uint32_t i = indexOf.at(job.key);
                     Profiler::Scope scope(profiler, profilerStage, "colour apply " + job.key.name());
                     ReadTxn rtx = store.read();
                     std::vector<colour::BorderLink> links;
                     for (std::size_t p : touching[i]) {
                       if (sampleCount[p] == 0) continue;
                       auto raw = rtx.getMeta(borderKey(leaves[pairs[p].first], leaves[pairs[p].second]));
                       auto bs = raw ? decodeBorder(*raw, pairHash[p]) : std::nullopt;
                       if (!bs) throw StoreError("colour: border samples of " + leaves[pairs[p].first].name() + " | " +
                                                 leaves[pairs[p].second].name() + " missing");
                       links.push_back({pairs[p].first, pairs[p].second, std::move(*bs)});
                     }
                     std::vector<Texture> current;
                     Mesh mesh = loadOriginal(rtx, i, &current);
                     const std::vector<Texture> originals = mesh.textures;
                     const std::size_t bytesIn = mesh.storedBytes();
                     Diagnostics diag;
                     colour::balanceTile(mesh, i, graph, links, options, &diag);
                     std::string problem;
                     {
                       std::lock_guard lk(mu);
                       problem = unreadable[i];
                     }
                     for (const auto& d : diag.items)
                       if (problem.empty()) problem = d.message;
                     if (!problem.empty()) {
                       // Left as it is (the current textures stay): a failure record names it.
                       store.write([&](WriteTxn& w) { w.putFailure("colour", leaves[i], problem); });
                       log.warn("colour {}: texture unreadable, tile left as is: {}", job.key.name(), problem);
                       std::lock_guard lk(mu);
                       ++failed;
                       scope.finish(bytesIn, 0, true, false);
                       return;
                     }
                     const std::uint64_t newHash = texturesHash(mesh.textures);
                     store.write([&](WriteTxn& w) { commitTile(w, i, mesh, originals, newHash, doneHash); });
                     std::lock_guard lk(mu);
                     ++(newHash == tiles[i].originalHash ? unchanged : changed);
                     scope.finish(bytesIn, mesh.storedBytes(), false, false);
                   }};
    for (const Job& j : jobs) largestJob = std::max(largestJob, j.bytes);
    if (!jobs.empty()) {
      StreamingExecutor exec({spec}, budget.memoryBytes, budget.threads);
      stats2 = exec.run(std::move(jobs));
    }
  }
  const double applySeconds = since(t3);

  // ---- report ----
  std::size_t links = 0, samples = 0;
  double gainMin = 1, gainMax = 1, offMin = 0, offMax = 0;
  for (std::size_t p = 0; p < pairs.size(); ++p)
    if (sampleCount[p] > 0) ++links, samples += sampleCount[p];
  double gammaMin = 1, gammaMax = 1, logGainMin = 0, logGainMax = 0;
  for (const auto& g : graph) {
    for (std::size_t c = 0; c < 3; ++c) {
      gammaMin = std::min(gammaMin, g.rgbGamma[c]), gammaMax = std::max(gammaMax, g.rgbGamma[c]);
      logGainMin = std::min(logGainMin, g.rgbLogGain[c]), logGainMax = std::max(logGainMax, g.rgbLogGain[c]);
    }
    gainMin = std::min(gainMin, g.gain[0]), gainMax = std::max(gainMax, g.gain[0]);
    offMin = std::min(offMin, g.offset[0]), offMax = std::max(offMax, g.offset[0]);
  }
  result.failedTiles = failed;
  result.peakInFlightBytes = std::max(stats1.peakInFlightBytes, stats2.peakInFlightBytes);
  result.report = {
      {"enabled", true},
      {"tiles", localKeys.size()},
      {"tilesInPlan", part.global ? nlohmann::json(n) : nlohmann::json()},
      {"candidatePairs", pairs.size()},
      {"borders", links},
      {"samples", samples},
      {"bordersSampled", sampledBorders},
      {"bordersReused", reusedBorders},
      {"graphReused", graphReused},
      {"tilesChanged", changed},
      {"tilesUnchanged", unchanged},
      {"tilesSkipped", skipped},
      {"tilesFailed", failed},
      {"tilesBalancedBefore", balancedBefore},
      {"gainL", {gainMin, gainMax}},
      {"offsetL", {offMin, offMax}},
      {"gammaRgb", {gammaMin, gammaMax}},
      {"logGainRgb", {logGainMin, logGainMax}},
      {"peakInFlightBytes", result.peakInFlightBytes},
      {"budgetBytes", budget.memoryBytes},
      {"largestJobBytes", largestJob},
      {"budgetWaitSeconds", stats1.budgetWaitSeconds + stats2.budgetWaitSeconds},
      {"seconds", {{"border", borderSeconds}, {"graph", graphSeconds}, {"apply", applySeconds}, {"total", since(tStart)}}}};
  log.info("colour: {} tiles, {} borders ({} sampled, {} reused), {} samples; {} tiles changed, {} unchanged, {} skipped, {} failed",
           n, links, sampledBorders, reusedBorders, samples, changed, unchanged, skipped, failed);
  return result;
}

}  // namespace citylod

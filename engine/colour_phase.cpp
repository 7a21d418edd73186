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

/// The colour phase's payload: a leaf's textures (encoded bytes as stored).
class TexturePayload : public LeafPayload {
 public:
  const char* name() const override { return "colour"; }
  bool hashesTextures() const override { return true; }
  std::uint64_t hash(const Mesh& m) const override { return texturesHash(m.textures); }
  std::string encodeBackup(const Mesh& original, std::uint64_t originalHash, std::uint64_t written) const override {
    return citylod::encodeBackup(Backup{originalHash, written, original.textures});
  }
  bool decodeBackup(const std::string& raw, std::uint64_t& written, std::uint64_t& originalHash, Mesh* into) const override {
    auto b = citylod::decodeBackup(raw, into != nullptr);
    if (!b || (into && b->textures.size() != into->textures.size())) return false;
    written = b->writtenHash;
    originalHash = b->originalHash;
    if (into) into->textures = std::move(b->textures);
    return true;
  }
  Mesh payloadOf(const Mesh& m) const override {
    Mesh t;
    t.textures = m.textures;
    return t;
  }
};

/// What the phase knows of each leaf beside LeafTiles' state.
struct ColourTile {
  Box3 bounds;
  std::uint64_t geometryHash = 0;  ///< positions, UVs, triangles and their textures (samples point into them)
  std::size_t sampleBytes = 0, applyBytes = 0;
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

namespace {

/// One run of the phase: its leaves (a part's: the plan's, ours marked local), options and what
/// the passes found.
struct ColourRun {
  ColourRun(TileStore& st, const std::vector<TileKey>& keys, const colour::ColourOptions& o, const BudgetOptions& b,
            Profiler& profiler, std::size_t profilerStage, spdlog::logger& lg)
      : store(st), options(o), budget(b), log(lg), tiles(st, payload, keys, profiler, profilerStage, lg) {
    extra.resize(tiles.size());
    unreadable.resize(tiles.size());
  }
  TileStore& store;
  const colour::ColourOptions& options;
  const BudgetOptions& budget;
  spdlog::logger& log;
  TexturePayload payload;
  LeafTiles tiles;
  std::vector<ColourTile> extra;
  std::vector<char> local;  ///< balanced here (a part: its own tiles of the plan's)
  std::vector<std::pair<std::uint32_t, std::uint32_t>> pairs;
  std::vector<std::uint64_t> pairHash;
  std::vector<std::vector<std::size_t>> pairsOf;   ///< pair indices where the tile is the first
  std::vector<std::vector<std::size_t>> touching;  ///< pair indices touching the tile
  std::vector<colour::LinkMoments> moments;
  std::vector<std::size_t> sampleCount;
  std::vector<char> pairDone;
  std::vector<std::string> unreadable;  ///< first texture problem seen per tile
  std::mutex mu;
  std::uint64_t graphHash = 0;
  std::vector<colour::GainOffset> graph;
  bool graphReused = false;
  std::size_t reusedBorders = 0, sampledBorders = 0, largestJob = 0;
  ExecutorStats stats1;

  std::uint32_t size() const { return std::uint32_t(tiles.size()); }
  const TileKey& key(std::size_t i) const { return tiles.keys()[i]; }
  bool present(std::size_t i) const { return tiles[i].present; }
};

/// The run's tile list: `leaves`, or a part's plan's tiles with `leaves` among them.
std::vector<TileKey> runKeys(const std::vector<TileKey>& leaves, const ColourPhaseScope& part) {
  if (!part.global) return leaves;
  std::vector<TileKey> all;
  for (const auto& t : part.global->tiles) all.push_back(t.key);
  if (!std::is_sorted(all.begin(), all.end(), depthFirstLess) || std::adjacent_find(all.begin(), all.end()) != all.end())
    throw ConfigError("colour: the colour plan's tiles are not in depth-first order (a damaged plan): plan again");
  for (const auto& k : leaves)
    if (!std::binary_search(all.begin(), all.end(), k, depthFirstLess))
      throw ConfigError("colour: tile " + k.name() + " is not in the colour plan (the input changed since plan): plan again");
  return all;
}

/// Which textures are the originals, fingerprints, estimates (one tile at a time); another
/// part's tiles as the plan saw them, ours checked against it.
void scanTiles(ColourRun& r, const std::vector<TileKey>& localKeys, const ColourPhaseScope& part) {
  const std::uint32_t n = r.size();
  r.local.assign(n, 1);
  if (part.global)
    for (std::uint32_t i = 0; i < n; ++i)
      r.local[i] = std::binary_search(localKeys.begin(), localKeys.end(), r.key(i), depthFirstLess) ? 1 : 0;
  r.tiles.scan([&](std::size_t i, const Mesh& mesh) {
    LeafTiles::Tile& t = r.tiles[i];
    if (mesh.triangleCount() == 0) {  // nothing to balance
      t.present = t.fromBackup = false;
      return;
    }
    ColourTile& e = r.extra[i];
    e.bounds = mesh.bounds();
    e.geometryHash = geometryHash(mesh);
    for (const auto& tex : mesh.textures) e.encodedBytes += tex.bytes.size();
    if (t.fromBackup) e.encodedBytes = std::max(e.encodedBytes, t.backupBytes);
    e.sampleBytes = estimateColourSampleBytes(mesh, 0);
    e.applyBytes = estimateColourApplyBytes(mesh, e.encodedBytes);
  }, r.local);
  if (!part.global) return;
  for (std::uint32_t i = 0; i < n; ++i) {
    const auto& g = part.global->tiles[i];
    LeafTiles::Tile& t = r.tiles[i];
    if (!r.local[i]) {  // another part's tile: what the plan saw
      t.present = g.present;
      t.currentHash = t.originalHash = g.originalHash;
      r.extra[i].bounds = g.bounds;
      r.extra[i].geometryHash = g.geometryHash;
    } else if (t.present != g.present || t.originalHash != g.originalHash || r.extra[i].geometryHash != g.geometryHash) {
      throw ConfigError("colour: tile " + r.key(i).name() +
                        " differs from the colour plan's (its mesh or original textures changed since plan): plan again");
    }
  }
}

/// The candidate borders and their sampling hashes; the graph's hash.
void computeHashes(ColourRun& r, const std::string& configHash) {
  const std::uint32_t n = r.size();
  const std::string borderText = borderOptionsText(r.options.border);
  r.graphHash = fnv(configHash);
  for (std::uint32_t i = 0; i < n; ++i) {
    r.graphHash = fnv(keyHex(r.key(i)), r.graphHash);
    const std::uint64_t v[3] = {r.tiles[i].originalHash, std::uint64_t(r.present(i)), r.extra[i].geometryHash};
    r.graphHash = fnv(v, sizeof v, r.graphHash);
  }
  std::vector<Box3> bounds(n);
  for (std::uint32_t i = 0; i < n; ++i)
    if (r.present(i)) bounds[i] = r.extra[i].bounds;
  r.pairs = colour::candidatePairs(bounds, r.options.border.tolerance);
  r.pairHash.resize(r.pairs.size());
  r.pairsOf.assign(n, {});
  r.touching.assign(n, {});
  for (std::size_t p = 0; p < r.pairs.size(); ++p) {
    const auto a = r.pairs[p].first, b = r.pairs[p].second;
    const std::uint64_t v[4] = {r.tiles[a].originalHash, r.tiles[b].originalHash, r.extra[a].geometryHash, r.extra[b].geometryHash};
    r.pairHash[p] = fnv(v, sizeof v, fnv(borderText));
    r.pairsOf[a].push_back(p);
    r.touching[a].push_back(p);
    r.touching[b].push_back(p);
  }
  r.moments.assign(r.pairs.size(), {});
  r.sampleCount.assign(r.pairs.size(), 0);
  r.pairDone.assign(r.pairs.size(), 0);
}

std::string borderKeyOf(const ColourRun& r, std::size_t p) { return borderKey(r.key(r.pairs[p].first), r.key(r.pairs[p].second)); }

/// Pass 1: every border's samples, reused where the record's hash matches, else sampled: a job per
/// tile a holds a decoded and one neighbour b at a time.
void borderPass(ColourRun& r, bool part) {
  const std::uint32_t n = r.size();
  {
    ReadTxn txn = r.store.read();
    for (std::size_t p = 0; p < r.pairs.size(); ++p)
      if (auto raw = txn.getMeta(borderKeyOf(r, p)))
        if (auto bs = decodeBorder(*raw, r.pairHash[p])) {
          colour::BorderLink l{r.pairs[p].first, r.pairs[p].second, std::move(*bs)};
          r.moments[p] = colour::momentsOf(l);
          r.sampleCount[p] = l.samples.samples.size();
          r.pairDone[p] = 1;
          ++r.reusedBorders;
        }
  }
  if (part) {  // a part samples nothing: the plan has every border touching its tiles
    for (std::size_t p = 0; p < r.pairs.size(); ++p)
      if (!r.pairDone[p] && (r.local[r.pairs[p].first] || r.local[r.pairs[p].second]))
        throw ConfigError("colour: the colour plan has no border samples of " + r.key(r.pairs[p].first).name() + " | " +
                          r.key(r.pairs[p].second).name() + " (plan again)");
    return;
  }
  std::vector<Job> jobs;
  for (std::uint32_t a = 0; a < n; ++a) {
    std::size_t largestB = 0;
    bool any = false;
    for (std::size_t p : r.pairsOf[a])
      if (!r.pairDone[p]) {
        any = true;
        const ColourTile& b = r.extra[r.pairs[p].second];
        largestB = std::max(largestB, b.sampleBytes + b.encodedBytes);
      }
    const ColourTile& ea = r.extra[a];
    if (any) jobs.push_back(Job{0, r.key(a), std::max(ea.sampleBytes + ea.encodedBytes, ea.sampleBytes + largestB), 0});
  }
  for (const Job& j : jobs) r.largestJob = std::max(r.largestJob, j.bytes);
  r.stats1 = r.tiles.runJobs("border", std::move(jobs), r.budget, [&](const Job&, std::size_t ai, Profiler::Scope& scope) {
    const std::uint32_t a = std::uint32_t(ai);
    ReadTxn txn = r.store.read();
    Mesh ma = r.tiles.loadOriginal(txn, a, true);
    std::size_t bytesIn = ma.storedBytes(), bytesOut = 0;
    const colour::TileSampler sa(ma);
    for (auto& t : ma.textures) std::vector<std::uint8_t>().swap(t.bytes);  // decoded now
    std::vector<std::pair<std::string, std::string>> records;  // one commit per job
    for (std::size_t p : r.pairsOf[a]) {
      if (r.pairDone[p]) continue;
      const std::uint32_t b = r.pairs[p].second;
      Mesh mb = r.tiles.loadOriginal(txn, b, true);
      bytesIn += mb.storedBytes();
      const colour::TileSampler sb(mb);
      for (auto& t : mb.textures) std::vector<std::uint8_t>().swap(t.bytes);
      colour::BorderLink l{a, b, colour::sampleBorder(sa, sb, r.options.border)};
      const std::string rec = encodeBorder(r.pairHash[p], l.samples);
      bytesOut += rec.size();
      records.emplace_back(borderKeyOf(r, p), rec);
      std::lock_guard lk(r.mu);
      r.moments[p] = colour::momentsOf(l);
      r.sampleCount[p] = l.samples.samples.size();
      ++r.sampledBorders;
      if (!sb.diagnostics().items.empty() && r.unreadable[b].empty()) r.unreadable[b] = sb.diagnostics().summary();
    }
    r.store.write([&](WriteTxn& w) {
      for (const auto& [k, v] : records) w.putMeta(k, v);
    });
    if (!sa.diagnostics().items.empty()) {
      std::lock_guard lk(r.mu);
      if (r.unreadable[a].empty()) r.unreadable[a] = sa.diagnostics().summary();
    }
    scope.finish(bytesIn, bytesOut, false, false);
  });
}

/// Pass 2: the graph solve (reused where its hash matches; a part must reuse the plan's).
void graphPass(ColourRun& r, bool part) {
  {
    ReadTxn txn = r.store.read();
    if (auto raw = txn.getMeta("colour/graph"))
      if (auto g = decodeGraph(*raw, r.graphHash, r.size())) r.graph = std::move(*g), r.graphReused = true;
  }
  if (r.graphReused) return;
  if (part) throw ConfigError("colour: the colour plan's graph solution is not for these tiles and options (plan again)");
  std::vector<colour::LinkMoments> live;
  for (std::size_t p = 0; p < r.pairs.size(); ++p)
    if (r.sampleCount[p] > 0) live.push_back(r.moments[p]);
  r.graph = colour::solveGraph(r.size(), live, r.options.graph);
  const std::string rec = encodeGraph(r.graphHash, r.graph);
  r.store.write([&](WriteTxn& w) { w.putMeta("colour/graph", rec); });
}

/// The plan: the global share of passes 1-2, no tile balanced.
nlohmann::json fillPlan(ColourRun& r, ColourGlobal& g) {
  g = {};
  for (std::uint32_t i = 0; i < r.size(); ++i)
    g.tiles.push_back({r.key(i), r.present(i), r.extra[i].bounds, r.tiles[i].originalHash, r.extra[i].geometryHash});
  ReadTxn txn = r.store.read();
  for (std::size_t p = 0; p < r.pairs.size(); ++p)
    if (auto raw = txn.getMeta(borderKeyOf(r, p))) g.borders.push_back({r.pairs[p].first, r.pairs[p].second, std::move(*raw)});
  g.graph = encodeGraph(r.graphHash, r.graph);
  std::size_t samples = 0;
  for (std::size_t p = 0; p < r.pairs.size(); ++p) samples += r.sampleCount[p];
  r.log.info("colour plan: {} tiles, {} borders ({} sampled, {} reused), {} samples, graph solved", r.size(), g.borders.size(),
             r.sampledBorders, r.reusedBorders, samples);
  return {{"enabled", true}, {"plan", true}, {"tiles", r.size()}, {"borders", g.borders.size()}, {"samples", samples},
          {"bordersSampled", r.sampledBorders}, {"bordersReused", r.reusedBorders}, {"graphReused", r.graphReused}};
}

/// Pass 3: the field solve and texture rewrite, one tile per job (LeafTiles::apply).
LeafTiles::ApplyStats applyPass(ColourRun& r, const std::string& doneHash) {
  LeafTiles::ApplyPass pass;
  pass.leftAsIs = "texture unreadable, tile left as is";
  pass.doneHash = [&](std::size_t) { return doneHash; };
  pass.bytes = [&](std::size_t i) {
    std::size_t samples = 0;
    for (std::size_t p : r.touching[i]) samples += r.sampleCount[p];
    // Per border sample its record (~200 B). The border band solve runs after the field is freed
    // and fits in the field's term of applyBytes on the data measured (production5's largest band
    // ~10.5 MB against ~42 MB; stages/colour/README.md "Memory").
    return r.extra[i].applyBytes + samples * 200;
  };
  pass.transform = [&](std::size_t i, Mesh& mesh) -> std::string {
    std::vector<colour::BorderLink> links;
    {
      ReadTxn rtx = r.store.read();
      for (std::size_t p : r.touching[i]) {
        if (r.sampleCount[p] == 0) continue;
        auto raw = rtx.getMeta(borderKeyOf(r, p));
        auto bs = raw ? decodeBorder(*raw, r.pairHash[p]) : std::nullopt;
        if (!bs) throw StoreError("colour: border samples of " + r.key(r.pairs[p].first).name() + " | " +
                                  r.key(r.pairs[p].second).name() + " missing");
        links.push_back({r.pairs[p].first, r.pairs[p].second, std::move(*bs)});
      }
    }
    Diagnostics diag;
    colour::balanceTile(mesh, std::uint32_t(i), r.graph, links, r.options, &diag);
    {
      std::lock_guard lk(r.mu);
      if (!r.unreadable[i].empty()) return r.unreadable[i];
    }
    return diag.items.empty() ? std::string() : diag.items.front().message;
  };
  return r.tiles.apply(pass, r.budget);
}

}  // namespace

ColourPhaseResult runColourPhase(TileStore& store, const std::vector<TileKey>& leafKeys,
                                 const colour::ColourOptions& options, const BudgetOptions& budget,
                                 const std::string& configHash, Profiler& profiler, std::size_t profilerStage,
                                 spdlog::logger& log, const ColourPhaseScope& part) {
  ColourPhaseResult result;
  const auto tStart = Clock::now();
  std::vector<TileKey> localKeys = leafKeys;
  std::sort(localKeys.begin(), localKeys.end(), depthFirstLess);
  localKeys.erase(std::unique(localKeys.begin(), localKeys.end()), localKeys.end());
  ColourRun r(store, runKeys(localKeys, part), options, budget, profiler, profilerStage, log);
  const std::uint32_t n = r.size();
  scanTiles(r, localKeys, part);
  const std::size_t balancedBefore = r.tiles.fromBackupCount();
  if (!options.enabled) {  // off: balanced tiles get their originals back
    const std::size_t restored = r.tiles.restoreAll();
    result.report = {{"enabled", false}, {"tiles", n}, {"restoredTiles", restored}};
    return result;
  }
  computeHashes(r, configHash);
  const std::string doneHash = configHash + "/" + hex(r.graphHash);
  if (part.global) importColourGlobal(store, *part.global, localKeys);

  const auto t1 = Clock::now();
  borderPass(r, part.global != nullptr);
  const double borderSeconds = since(t1);
  const auto t2 = Clock::now();
  graphPass(r, part.global != nullptr);
  const double graphSeconds = since(t2);
  if (part.planOut) {
    result.peakInFlightBytes = r.stats1.peakInFlightBytes;
    result.report = fillPlan(r, *part.planOut);
    result.report["seconds"] = {{"border", borderSeconds}, {"graph", graphSeconds}, {"total", since(tStart)}};
    return result;
  }
  const auto t3 = Clock::now();
  const LeafTiles::ApplyStats st = applyPass(r, doneHash);
  const double applySeconds = since(t3);

  // ---- report ----
  std::size_t links = 0, samples = 0;
  double gainMin = 1, gainMax = 1, offMin = 0, offMax = 0;
  for (std::size_t p = 0; p < r.pairs.size(); ++p)
    if (r.sampleCount[p] > 0) ++links, samples += r.sampleCount[p];
  double gammaMin = 1, gammaMax = 1, logGainMin = 0, logGainMax = 0;
  for (const auto& g : r.graph) {
    for (std::size_t c = 0; c < 3; ++c) {
      gammaMin = std::min(gammaMin, g.rgbGamma[c]), gammaMax = std::max(gammaMax, g.rgbGamma[c]);
      logGainMin = std::min(logGainMin, g.rgbLogGain[c]), logGainMax = std::max(logGainMax, g.rgbLogGain[c]);
    }
    gainMin = std::min(gainMin, g.gain[0]), gainMax = std::max(gainMax, g.gain[0]);
    offMin = std::min(offMin, g.offset[0]), offMax = std::max(offMax, g.offset[0]);
  }
  result.failedTiles = st.failed;
  result.peakInFlightBytes = std::max(r.stats1.peakInFlightBytes, st.exec.peakInFlightBytes);
  result.report = {
      {"enabled", true},
      {"tiles", localKeys.size()},
      {"tilesInPlan", part.global ? nlohmann::json(n) : nlohmann::json()},
      {"candidatePairs", r.pairs.size()},
      {"borders", links},
      {"samples", samples},
      {"bordersSampled", r.sampledBorders},
      {"bordersReused", r.reusedBorders},
      {"graphReused", r.graphReused},
      {"tilesChanged", st.changed},
      {"tilesUnchanged", st.unchanged},
      {"tilesSkipped", st.skipped},
      {"tilesFailed", st.failed},
      {"tilesBalancedBefore", balancedBefore},
      {"gainL", {gainMin, gainMax}},
      {"offsetL", {offMin, offMax}},
      {"gammaRgb", {gammaMin, gammaMax}},
      {"logGainRgb", {logGainMin, logGainMax}},
      {"peakInFlightBytes", result.peakInFlightBytes},
      {"budgetBytes", budget.memoryBytes},
      {"largestJobBytes", std::max(r.largestJob, st.largestJob)},
      {"budgetWaitSeconds", r.stats1.budgetWaitSeconds + st.exec.budgetWaitSeconds},
      {"seconds", {{"border", borderSeconds}, {"graph", graphSeconds}, {"apply", applySeconds}, {"total", since(tStart)}}}};
  log.info("colour: {} tiles, {} borders ({} sampled, {} reused), {} samples; {} tiles changed, {} unchanged, {} skipped, {} failed",
           n, links, r.sampledBorders, r.reusedBorders, samples, st.changed, st.unchanged, st.skipped, st.failed);
  return result;
}

}  // namespace citylod

// The merge and export phases: the output tree from the finished LOD tree (stages/merge), one export
// job per output tile with content (the meshes of its store nodes concatenated, encoded:
// stages/export), then tileset.json. build_context.h has the phases.
//
// Rerun: an export completion record counts while its options, the content list and the content
// nodes' stored records match and the file it wrote is intact (size and hash); content files the
// tileset does not reference are removed, so the folder equals a fresh build's.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>
#include <fstream>

#include "engine/build_context.h"
#include "storage/hash.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace citylod::build {

namespace {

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

/// The output tree as tiles (tiles that failed export lose their content), the exported bytes per
/// tile and level, and the content files the tileset references.
void collectOutputTiles(BuildContext& c, std::set<std::string>& referenced) {
  auto txn = c.store.read();
  std::vector<NodeInfo> nodes = txn.listNodes();
  auto& levels = c.levels;  // the store's LOD pyramid, per level
  levels.clear();
  for (auto& n : nodes) {
    auto& L = levels[n.key.level];
    if (L.is_null()) L = {{"nodes", 0}, {"triangles", 0}, {"texels", 0}, {"bytes", 0}};
    L["nodes"] = L["nodes"].get<std::uint64_t>() + 1;
    L["triangles"] = L["triangles"].get<std::uint64_t>() + n.triangles;
    L["texels"] = L["texels"].get<std::uint64_t>() + n.texels;
  }
  c.tiles.clear();
  c.tileBytes.clear();
  referenced.clear();
  c.outLevels = 0;
  for (const auto& o : c.output.nodes) {
    OutputTile t;
    t.info = o.info;
    t.parent = o.parent;
    std::uint64_t b = 0;
    if (t.info.triangles > 0 && c.cfg.runs("export")) {
      auto d = txn.getDone("export", o.info.key);
      if (txn.getFailure("export", o.info.key) || !d) {
        t.info.triangles = 0;
      } else {
        b = d->outputBytes;
        referenced.insert(contentPath(o.info.key, c.cfg.exportOptions));
      }
    }
    if (b) {
      auto& L = levels[o.info.key.level];
      L["bytes"] = L["bytes"].get<std::uint64_t>() + b;
    }
    c.tileBytes.push_back(b);
    c.outLevels = std::max(c.outLevels, o.depth + 1);
    c.tiles.push_back(std::move(t));
  }
  c.collected = true;
}

}  // namespace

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

std::size_t estimateExport(BuildContext& c, const TileKey& k) {
  auto it = c.outputIndex.find(k);
  if (it == c.outputIndex.end()) return 1 << 20;
  const NodeInfo& n = c.output.nodes[it->second].info;
  std::size_t bytes = std::size_t(n.texels) * 4 + std::size_t(n.triangles) * 120 + (4u << 20);
  // Re-atlased leaves: retexture's working set (the leaf decoded, the new pages as floats, BVHs).
  if (c.cfg.exportOptions.rebakeLeaves) bytes += std::size_t(n.texels) * 20 + std::size_t(n.triangles) * 500;
  return bytes;
}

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
  std::vector<std::size_t> rebake;  // parts that are leaves to re-atlas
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
      if (c.cfg.exportOptions.rebakeLeaves)
        if (const auto info = txn.getNode(ck); info && info->childMask == 0) rebake.push_back(parts.size() - 1);
    }
  }
  for (const std::size_t i : rebake) {  // export.rebake_leaves: the leaves re-atlased from their own textures
    std::uint64_t before = 0;
    for (const auto& t : parts[i].textures) before += std::uint64_t(t.width) * t.height;
    LodResult::Atlas atlas;
    LodOptions lo = c.lod;  // the lod's chart, pack and bake settings; JPEG as the export re-encodes
    lo.jpegQuality = c.cfg.exportOptions.jpegQuality;
    parts[i] = rebakeLeaf(parts[i], lo, d, &atlas);
    for (const auto& item : d.items)
      if (item.severity == Severity::Warning) c.log->warn("export {}: {}", k.name(), item.message);
    std::lock_guard lk(c.failMu);
    c.rebaked[o.content[i]] = {before, atlas};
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

/// The output tree from the finished LOD tree (a pure function of the store's node records and the
/// merge options), stored as the meta record "merge.plan". A whole build in which no input tile
/// could be read has nothing to show: it writes no tileset (an empty one would pass for a result
/// and a viewer shows nothing) and ends with exit 2 (unusable input) once report.json lists the
/// failures.
void runMergePhase(BuildContext& c) {
  {
    auto txn = c.store.read();
    c.noTileRead = c.recutLeaves.empty() && std::none_of(c.sources.begin(), c.sources.end(), [&](const auto& s) {
      return txn.getNode(s.first).has_value();
    });
  }
  if (c.noTileRead) return;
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
  c.output = planMerge(inputs, c.cfg.merge, c.cfg.lod.simplifyBorders);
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

void runExportPhase(BuildContext& c) {
  if (!c.noTileRead) {
    std::vector<Job> initial;
    for (const auto& o : c.output.nodes)
      if (!o.content.empty()) initial.push_back({kExport, o.info.key, estimateExport(c, o.info.key)});
    c.totalCount[kExport] = initial.size();
    c.progress->setTotal(kExport, c.totalCount[kExport]);
    runJobs(c, std::move(initial));
  }
  std::set<std::string> referenced;
  collectOutputTiles(c, referenced);
  // Content files the tileset does not reference are stale output of an earlier run (the
  // content format or the merge changed, or the tile lost its content): remove them (and
  // emptied level folders) so the folder equals a fresh build's.
  const fs::path tilesDir = fs::path(c.cfg.output) / "tiles";
  std::error_code ec;
  if (fs::is_directory(tilesDir, ec)) {
    std::vector<fs::path> stale, dirs;
    for (auto it = fs::recursive_directory_iterator(tilesDir, ec); it != fs::recursive_directory_iterator(); ++it) {
      const fs::path rel = fs::relative(it->path(), c.cfg.output);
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
  if (c.noTileRead) {
    fs::remove(c.summary.tilesetPath, ec);  // an earlier run's tileset does not describe this input
    c.summary.tilesetPath.clear();
  } else {
    const std::string js = buildTilesetJson(c.tiles, c.plan.georef, c.cfg.exportOptions);
    std::vector<std::uint8_t> bytes(js.begin(), js.end());
    writeFileAtomic(c.summary.tilesetPath, bytes);
  }
}

void collectOutputTiles(BuildContext& c) {
  std::set<std::string> referenced;
  collectOutputTiles(c, referenced);
}

}  // namespace citylod::build

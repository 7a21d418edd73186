// ContextCapture OSGB production reader: planning (tiles, finest present level, placement),
// reading a tile's finest level, and reading a tile's whole pyramid (convert as is).
// The finest level rule is documented in osgb_reader.h.
#include "stages/ingest/osgb/osgb_reader.h"

#include <algorithm>
#include <deque>
#include <filesystem>
#include <map>
#include <regex>
#include <set>
#include <cstdint>

#include "stages/ingest/metadata_xml.h"
#include "stages/ingest/osgb/osgb_file.h"
#include "stages/ingest/tile_grid.h"

namespace fs = std::filesystem;

namespace citylod {

namespace {

bool isOsgb(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return ext == ".osgb";
}

/// Absolute and normalized, symlinks kept: a tile folder of links must be judged by its own
/// entries, not by the files the links point to.
std::string canonicalOr(const fs::path& p) {
  std::error_code ec;
  auto a = fs::absolute(p, ec);
  return (ec ? p : a).lexically_normal().string();
}

/// The L number in "..._L19_0uuuu0.osgb"; -1 if none.
int lodLevelOf(const std::string& file) {
  static const std::regex re(R"(_L(\d+)_[^/\\]*$)");
  std::smatch m;
  const std::string name = fs::path(file).filename().string();
  if (std::regex_search(name, m, re)) return std::stoi(m[1].str());
  return -1;
}

struct FinestResult {
  std::vector<std::string> files;  // absolute, sorted
  std::size_t scanned = 0;
};

/// Finest-present files of a tile folder (rule in osgb_reader.h). Scans file bytes for child
/// names; no OSG parsing.
FinestResult finestFiles(const fs::path& rootFile, const std::vector<fs::path>& all,
                         Diagnostics& diag) {
  FinestResult r;
  std::set<std::string> present;
  for (const auto& p : all) present.insert(canonicalOr(p));
  std::set<std::string> leaves;
  std::set<std::string> seen;
  std::deque<std::string> queue;
  if (!rootFile.empty()) {
    queue.push_back(canonicalOr(rootFile));
  } else {
    for (const auto& p : all) queue.push_back(canonicalOr(p));
  }
  for (const auto& q : queue) seen.insert(q);
  while (!queue.empty()) {
    const std::string f = queue.front();
    queue.pop_front();
    std::string bytes;
    Diagnostics local;
    if (!osgb::readBytes(f, bytes, local)) {
      diag.merge(local);
      continue;
    }
    ++r.scanned;
    std::size_t listed = 0, found = 0;
    for (const auto& c : osgb::scanChildNames(bytes)) {
      ++listed;
      const std::string cp = canonicalOr(fs::path(f).parent_path() / c);
      if (!present.count(cp)) {
        std::error_code ec;
        if (!fs::is_regular_file(cp, ec)) continue;  // absent child: normal truncation
      }
      ++found;
      if (seen.insert(cp).second) queue.push_back(cp);
    }
    if (found == 0) leaves.insert(f);
    else if (found < listed)
      // The parent stands for all its children together, so it cannot fill in for the absent ones.
      diag.warning(f, std::to_string(listed - found) + " of " + std::to_string(listed) +
                          " child files are absent: their part of the tile has no finest-level geometry");
  }
  r.files.assign(leaves.begin(), leaves.end());
  return r;
}

}  // namespace

namespace {

/// One tile found by the layout scan: its name, the folder its files are in, its root file (may
/// be empty) and the .osgb files that belong to it.
struct FoundTile {
  std::string name;
  fs::path dir;
  fs::path rootFile;
  std::vector<fs::path> files;
};

std::vector<fs::path> osgbFilesIn(const fs::path& dir) {
  std::vector<fs::path> out;
  std::error_code ec;
  for (const auto& f : fs::directory_iterator(dir, ec))
    if (f.is_regular_file(ec) && isOsgb(f.path())) out.push_back(f.path());
  std::sort(out.begin(), out.end());
  return out;
}

/// A flat folder of .osgb files: every file that no other file of the folder names as a PagedLOD
/// child is a tile's root; the tile is what its root reaches. Files no root reaches (cycles) are
/// left out with a warning.
std::vector<FoundTile> groupFlatFiles(const fs::path& dir, const std::vector<fs::path>& files, Diagnostics& diag) {
  std::map<std::string, std::vector<std::string>> kids;
  std::set<std::string> present, named;
  for (const auto& f : files) present.insert(canonicalOr(f));
  for (const auto& f : files) {
    const std::string cf = canonicalOr(f);
    std::string bytes;
    Diagnostics local;
    auto& k = kids[cf];
    if (!osgb::readBytes(cf, bytes, local)) continue;  // a root then; readTile reports it
    for (const auto& c : osgb::scanChildNames(bytes)) {
      const std::string cp = canonicalOr(fs::path(cf).parent_path() / c);
      if (present.count(cp) && cp != cf) {
        k.push_back(cp);
        named.insert(cp);
      }
    }
  }
  std::vector<FoundTile> tiles;
  std::set<std::string> taken;
  for (const auto& f : files) {
    const std::string cf = canonicalOr(f);
    if (named.count(cf)) continue;
    FoundTile t;
    t.name = fs::path(cf).stem().string();
    t.dir = dir;
    t.rootFile = cf;
    std::deque<std::string> q{cf};
    std::set<std::string> seen{cf};
    while (!q.empty()) {
      const std::string x = q.front();
      q.pop_front();
      if (!taken.insert(x).second) continue;  // already another root's
      t.files.push_back(x);
      for (const auto& c : kids[x])
        if (seen.insert(c).second) q.push_back(c);
    }
    tiles.push_back(std::move(t));
  }
  std::size_t left = 0;
  for (const auto& f : files) left += taken.count(canonicalOr(f)) ? 0 : 1;
  if (left)
    diag.warning(dir.string(), std::to_string(left) + " .osgb files are reached from no tile root file (they name "
                                                        "each other as children); left out");
  return tiles;
}

}  // namespace

IngestPlan planOsgb(const std::string& root, const IngestOptions& options) {
  (void)options;
  IngestPlan plan;
  plan.format = "osgb";
  plan.root = root;
  const fs::path rootPath(root);
  std::error_code ec;
  const bool singleFile = fs::is_regular_file(rootPath, ec) && isOsgb(rootPath);
  if (!singleFile && !fs::is_directory(rootPath, ec)) {
    plan.diagnostics.error(root, std::string("no such folder; expected one of: ") + kInputLayouts);
    return plan;
  }
  const fs::path prodDir = singleFile ? rootPath.parent_path() : rootPath;

  const fs::path meta = prodDir / "metadata.xml";
  if (fs::is_regular_file(meta, ec)) {
    // The rule of every reader with metadata.xml (OBJ too): optional, but a broken one or an
    // unknown / unsupported SRS stops the run: the output would be misplaced, silently.
    ProductionMetadata md;
    if (parseMetadataXml(meta.string(), md, plan.diagnostics))
      plan.georef = georeferenceFrom(md, meta.string(), plan.diagnostics);
    if (plan.diagnostics.hasErrors()) return plan;
    plan.metadataFile = meta.string();
  }  // else: planInput asks for --srs / --origin (options.georef)

  // The layouts (README "Input layouts"): tile folders of any name under Data/ or the folder
  // itself; else a flat folder of .osgb files (Data/*.osgb or *.osgb); a single .osgb file is
  // the tile it roots.
  std::vector<FoundTile> found;
  fs::path data = fs::is_directory(prodDir / "Data", ec) ? prodDir / "Data" : prodDir;
  if (singleFile) {
    data = prodDir;
    const auto flat = groupFlatFiles(prodDir, osgbFilesIn(prodDir), plan.diagnostics);
    for (const auto& t : flat)
      if (canonicalOr(t.rootFile) == canonicalOr(rootPath)) found.push_back(t);
  } else {
    std::vector<fs::path> dirs;
    for (const auto& e : fs::directory_iterator(data, ec))
      if (e.is_directory(ec)) dirs.push_back(e.path());
    std::sort(dirs.begin(), dirs.end());
    for (const auto& d : dirs) {
      const std::string name = d.filename().string();
      FoundTile t;
      t.name = name;
      t.dir = d;
      t.files = osgbFilesIn(d);
      if (t.files.empty()) {
        plan.diagnostics.warning(d.string(), "folder has no .osgb file; skipped");
        continue;
      }
      t.rootFile = d / (name + ".osgb");
      if (!fs::is_regular_file(t.rootFile, ec)) {
        plan.diagnostics.warning(t.rootFile.string(),
                                 "tile root file missing: every .osgb of the folder without a present child is input");
        t.rootFile.clear();
      }
      found.push_back(std::move(t));
    }
    const auto loose = osgbFilesIn(data);
    if (!found.empty() && !loose.empty())
      plan.diagnostics.warning(data.string(), std::to_string(loose.size()) +
                                                  " .osgb files lie next to the tile folders; left out (a flat folder "
                                                  "of .osgb files is read only where there are no tile folders)");
    else if (found.empty() && !loose.empty())
      found = groupFlatFiles(data, loose, plan.diagnostics);
  }

  std::vector<GridTile> grid;
  std::vector<bool> named;
  std::vector<SourceRecord> sources;
  for (auto& t : found) {
    GridTile gt;
    const bool hasName = parseAnyTileGridName(t.name, gt.ix, gt.iy);
    Diagnostics scanDiag;
    FinestResult fr = finestFiles(t.rootFile, t.files, scanDiag);
    for (auto& it : scanDiag.items) it.severity = Severity::Warning;
    plan.diagnostics.merge(scanDiag);
    if (fr.files.empty()) {
      plan.diagnostics.warning(t.rootFile.empty() ? t.dir.string() : t.rootFile.string(),
                               "no readable finest-level .osgb; skipped");
      continue;
    }
    SourceRecord s;
    s.name = t.name;
    s.format = "osgb";
    s.files = fr.files;
    for (const auto& f : s.files) s.inputBytes += fs::file_size(f, ec);

    // Bounds from the root file's geometry (small), else its bounding sphere, else a finest file.
    const std::string boundsFile = t.rootFile.empty() ? s.files.front() : t.rootFile.string();
    osgb::FileContent fc;
    Diagnostics bd;
    osgb::ReadOptions ro;
    ro.textures = false;
    if (osgb::readFile(boundsFile, fc, bd, ro) || fc.radius > 0) {
      gt.bounds = fc.mesh.bounds();
      if (gt.bounds.empty() && fc.radius > 0) {
        const double lo[3] = {fc.center[0] - fc.radius, fc.center[1] - fc.radius, fc.center[2] - fc.radius};
        const double hi[3] = {fc.center[0] + fc.radius, fc.center[1] + fc.radius, fc.center[2] + fc.radius};
        gt.bounds.extend(lo);
        gt.bounds.extend(hi);
      }
    } else {
      for (auto& it : bd.items) it.severity = Severity::Warning;
      plan.diagnostics.merge(bd);
      plan.diagnostics.warning(boundsFile, hasName ? "cannot read tile bounds; the tile is placed by its name only"
                                                   : "cannot read tile bounds");
    }
    grid.push_back(gt);
    named.push_back(hasName);
    sources.push_back(std::move(s));
  }
  if (sources.empty()) {
    plan.diagnostics.error(data.string(), std::string("no readable OSGB tiles here; expected one of: ") + kInputLayouts);
    return plan;
  }
  // Two spellings of one grid cell ("Tile_+1_+0", "Tile_001_000"): the later one is left out.
  {
    std::map<std::pair<int, int>, std::size_t> cells;
    std::size_t w = 0;
    for (std::size_t i = 0; i < sources.size(); ++i) {
      if (named[i] && !cells.try_emplace({grid[i].ix, grid[i].iy}, i).second) {
        plan.diagnostics.warning(sources[i].name, "same grid cell as another tile folder; skipped");
        continue;
      }
      if (w != i) {
        grid[w] = grid[i];
        named[w] = named[i];
        sources[w] = std::move(sources[i]);
      }
      ++w;
    }
    grid.resize(w);
    named.resize(w);
    sources.resize(w);
  }
  std::vector<TileKey> keys;
  std::string how;
  plan.frame = placeTiles(grid, named, keys, how);
  if (how != "names")
    plan.diagnostics.info(data.string(), "tiles placed by " + how);
  std::set<TileKey> used;
  for (std::size_t i = 0; i < sources.size(); ++i) {
    sources[i].key = keys[i];
    if (!used.insert(keys[i]).second) {
      plan.diagnostics.warning(sources[i].name, "same grid cell as another tile folder; skipped");
      continue;
    }
    plan.sources.push_back(std::move(sources[i]));
  }
  return plan;
}

IngestResult readOsgbTile(const SourceRecord& source, const IngestPlan& plan, const IngestOptions& options) {
  (void)plan;
  IngestResult r;
  osgb::ReadOptions ro;
  ro.maxTextureSize = options.maxTextureSize;
  if (source.files.empty()) {
    r.diagnostics.error(source.name, "tile lists no .osgb file");
    return r;
  }
  for (const auto& f : source.files) {
    osgb::FileContent fc;
    if (!osgb::readFile(f, fc, r.diagnostics, ro)) continue;
    r.mesh.append(std::move(fc.mesh));
  }
  if (r.diagnostics.hasErrors()) {
    r.mesh = Mesh{};
    return r;
  }
  if (r.mesh.triangleCount() == 0) r.diagnostics.warning(source.name, "tile has no triangles");
  const std::string invalid = r.mesh.validate();
  if (!invalid.empty()) {
    r.diagnostics.error(source.name, "mesh invalid after reading: " + invalid);
    r.mesh = Mesh{};
  }
  return r;
}

std::vector<OsgbPyramidNode> readOsgbPyramid(const SourceRecord& tile, const std::string& tileDir,
                                             Diagnostics& diagnostics) {
  std::vector<OsgbPyramidNode> nodes;
  const std::string rootFile = canonicalOr(fs::path(tileDir) / (tile.name + ".osgb"));
  std::map<std::string, std::size_t> index;
  std::deque<std::size_t> queue;
  std::error_code ec;
  nodes.push_back({});
  if (fs::is_regular_file(rootFile, ec)) {
    nodes[0].file = rootFile;
    index[rootFile] = 0;
    queue.push_back(0);
  } else {
    // No <tile>.osgb (other producers): node 0 is an empty root over the folder's files that no
    // other file of the folder names as a child.
    Diagnostics scan;
    const auto groups = groupFlatFiles(tileDir, osgbFilesIn(tileDir), scan);
    if (groups.empty()) {
      diagnostics.error(rootFile, "tile root file missing and no .osgb file in the folder");
      nodes.clear();
      return nodes;
    }
    for (const auto& g : groups) {
      const std::string f = canonicalOr(g.rootFile);
      index[f] = nodes.size();
      nodes[0].children.push_back(nodes.size());
      OsgbPyramidNode n;
      n.file = f;
      nodes.push_back(std::move(n));
      queue.push_back(nodes.size() - 1);
    }
  }
  std::vector<bool> failed;
  while (!queue.empty()) {
    const std::size_t i = queue.front();
    queue.pop_front();
    osgb::FileContent fc;
    if (!osgb::readFile(nodes[i].file, fc, diagnostics)) {
      failed.resize(nodes.size(), false);
      failed[i] = true;
      continue;
    }
    OsgbPyramidNode& n = nodes[i];
    n.lodLevel = lodLevelOf(n.file);
    n.mesh = std::move(fc.mesh);
    n.bounds = n.mesh.bounds();
    n.pixelRange = fc.pixelRange;
    n.boundingRadius = fc.radius;
    n.boundingCenter = fc.center;
    const std::string dir = fs::path(n.file).parent_path().string();
    std::vector<std::size_t> kids;
    for (const auto& c : fc.childFiles) {
      const std::string cp = canonicalOr(fs::path(dir) / c);
      if (!fs::is_regular_file(cp, ec)) continue;
      auto it = index.find(cp);
      if (it == index.end()) {
        it = index.emplace(cp, nodes.size()).first;
        OsgbPyramidNode child;
        child.file = cp;
        nodes.push_back(std::move(child));
        queue.push_back(it->second);
      }
      kids.push_back(it->second);
    }
    nodes[i].children = std::move(kids);  // `n` may dangle after push_back
  }
  // Drop unreadable files and their subtrees (keep order; remap indices).
  failed.resize(nodes.size(), false);
  std::vector<bool> keep(nodes.size(), false);
  if (!failed[0]) {
    keep[0] = true;
    for (std::size_t i = 0; i < nodes.size(); ++i)  // breadth-first order: parents come first
      if (keep[i])
        for (std::size_t c : nodes[i].children)
          if (!failed[c]) keep[c] = true;
  }
  std::vector<std::size_t> remap(nodes.size(), SIZE_MAX);
  std::vector<OsgbPyramidNode> out;
  for (std::size_t i = 0; i < nodes.size(); ++i)
    if (keep[i]) {
      remap[i] = out.size();
      out.push_back(std::move(nodes[i]));
    }
  for (auto& n : out) {
    std::vector<std::size_t> kids;
    for (std::size_t c : n.children)
      if (remap[c] != SIZE_MAX) kids.push_back(remap[c]);
    n.children = std::move(kids);
  }
  if (!out.empty() && out[0].lodLevel < 0) {
    int minChild = -1;
    for (std::size_t c : out[0].children)
      if (out[c].lodLevel >= 0 && (minChild < 0 || out[c].lodLevel < minChild)) minChild = out[c].lodLevel;
    if (minChild > 0) out[0].lodLevel = minChild - 1;
  }
  return out;
}

}  // namespace citylod

// OBJ reader for tiled reality-mesh exports (ContextCapture / iTwin Capture, Metashape,
// RealityCapture): <root>/metadata.xml (optional) + <root>/Data/Tile_+XXX_+YYY/*.obj (+ .mtl +
// textures), or Tile_* folders directly under <root>.
//
// Planning scans only the `v ` lines of each tile's .obj (for placement) and the `mtllib` /
// `map_Kd` names (for the byte estimate). Reading parses faces, materials and texture
// coordinates with tinyobjloader (no triangulation: polygons are fanned here after their
// indices are checked, so a broken index never makes anything read out of bounds) and the
// `v` lines with an exact parser of its own (doubles, correctly rounded, non-finite rejected).
//
// Conversions to the Mesh conventions (engine/core/mesh.h): positions as in the file (OBJ
// exports are already relative to metadata.xml's SRSOrigin), v flipped, one wedge vertex per
// distinct (position, uv) pair, textures kept as their file bytes.
#include "stages/ingest/obj/obj_reader.h"

#include <tiny_obj_loader.h>

#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <regex>
#include <set>
#include <sstream>

#include "stages/ingest/metadata_xml.h"
#include "stages/ingest/ply/reader_support.h"
#include "stages/ingest/tile_grid.h"

namespace fs = std::filesystem;

namespace citylod {

namespace {

using ingest_detail::WedgeBuilder;

bool hasExt(const fs::path& p, const char* lowerExt) {
  std::string e = p.extension().string();
  for (auto& c : e) c = char(std::tolower(static_cast<unsigned char>(c)));
  return e == lowerExt;
}

std::uint64_t fileSize(const fs::path& p) {
  std::error_code ec;
  const auto s = fs::file_size(p, ec);
  return ec ? 0 : std::uint64_t(s);
}

std::string normalizeName(std::string n) {
  std::replace(n.begin(), n.end(), '\\', '/');
  while (!n.empty() && (n.back() == ' ' || n.back() == '\t' || n.back() == '\r')) n.pop_back();
  return n;
}

/// The .obj files that are the tile's finest level. ContextCapture names LOD files
/// "<tile>_L<level>[_<part>].obj"; when such names exist, the highest level wins (all its parts).
/// Otherwise every .obj in the folder is a part of the tile.
std::vector<fs::path> chooseObjFiles(const fs::path& dir) {
  static const std::regex lodRe(R"(_L(\d+)(_[^.]*)?$)");
  std::vector<fs::path> all;
  std::error_code ec;
  for (const auto& f : fs::directory_iterator(dir, ec))
    if (f.is_regular_file(ec) && hasExt(f.path(), ".obj")) all.push_back(f.path());
  std::sort(all.begin(), all.end());
  int best = -1;
  std::vector<fs::path> finest;
  for (const auto& p : all) {
    std::smatch m;
    const std::string stem = p.stem().string();
    if (!std::regex_search(stem, m, lodRe)) continue;
    const int level = std::stoi(m[1].str());
    if (level > best) {
      best = level;
      finest.clear();
    }
    if (level == best) finest.push_back(p);
  }
  return best >= 0 ? finest : all;
}

/// Fast scan of an .obj for planning: bounds of the `v ` lines, and the mtllib names.
bool scanObj(const fs::path& file, Box3& bounds, std::vector<std::string>& mtllibs) {
  std::FILE* f = std::fopen(file.string().c_str(), "rb");
  if (!f) return false;
  std::vector<char> buf(1 << 22);
  std::size_t carry = 0;
  auto handleLine = [&](const char* s, const char* e) {
    if (e - s > 2 && s[0] == 'v' && (s[1] == ' ' || s[1] == '\t')) {
      double p[3];
      const char* q = s + 2;
      for (int k = 0; k < 3; ++k) {
        while (q < e && (*q == ' ' || *q == '\t')) ++q;
        if (q < e && *q == '+') ++q;
        auto [r, ec] = std::from_chars(q, e, p[k]);
        if (ec != std::errc() || !std::isfinite(p[k])) return;  // readObjTile reports it
        q = r;
      }
      bounds.extend(p);
    } else if (e - s > 7 && std::strncmp(s, "mtllib", 6) == 0 && (s[6] == ' ' || s[6] == '\t')) {
      mtllibs.push_back(normalizeName(std::string(s + 7, e)));
    }
  };
  for (;;) {
    const std::size_t got = std::fread(buf.data() + carry, 1, buf.size() - carry, f);
    const std::size_t n = carry + got;
    std::size_t start = 0;
    for (std::size_t i = 0; i < n; ++i) {
      if (buf[i] == '\n') {
        handleLine(buf.data() + start, buf.data() + i);
        start = i + 1;
      }
    }
    if (got == 0) {
      if (start < n) handleLine(buf.data() + start, buf.data() + n);
      break;
    }
    carry = n - start;
    if (carry == buf.size()) {  // a line longer than the buffer: not a vertex line; drop it
      carry = 0;
      continue;
    }
    std::memmove(buf.data(), buf.data() + start, carry);
  }
  std::fclose(f);
  return true;
}

/// map_Kd names of an .mtl (for the byte estimate only; tinyobjloader parses it for real).
std::vector<std::string> scanMtlTextures(const fs::path& mtl) {
  std::vector<std::string> out;
  std::FILE* f = std::fopen(mtl.string().c_str(), "rb");
  if (!f) return out;
  char line[4096];
  while (std::fgets(line, sizeof line, f)) {
    const char* s = line;
    while (*s == ' ' || *s == '\t') ++s;
    if (std::strncmp(s, "map_Kd", 6) == 0 && (s[6] == ' ' || s[6] == '\t')) {
      std::string n = normalizeName(s + 7);
      if (!n.empty() && n.back() == '\n') n.pop_back();
      n = normalizeName(n);
      // Options (-s, -o, ...) come before the file name; the name is the last token.
      if (auto sp = n.find_last_of(" \t"); sp != std::string::npos) n = n.substr(sp + 1);
      if (!n.empty()) out.push_back(n);
    }
  }
  std::fclose(f);
  return out;
}

struct TileFolder {
  std::string name;
  fs::path dir;
  std::vector<fs::path> objs;
};

}  // namespace

IngestPlan planObj(const std::string& rootArg, const IngestOptions& /*options*/) {
  IngestPlan plan;
  plan.format = "obj";
  plan.root = rootArg;
  std::error_code ec;
  const fs::path root = fs::absolute(rootArg, ec).lexically_normal();
  std::vector<TileFolder> tiles;
  fs::path metadataDir = root;
  if (fs::is_regular_file(root, ec)) {
    // A single .obj: one tile; metadata.xml next to it or at the production root above Data/.
    tiles.push_back({root.stem().string(), root.parent_path(), {root}});
    metadataDir = root.parent_path();
    const fs::path up = metadataDir.parent_path();
    if (!fs::exists(metadataDir / "metadata.xml") && up.filename() == "Data")
      metadataDir = up.parent_path();
  } else if (fs::is_directory(root, ec)) {
    std::set<std::string> seen;
    for (const fs::path& base : {root / "Data", root}) {
      if (!fs::is_directory(base, ec)) continue;
      std::vector<fs::path> dirs;
      for (const auto& d : fs::directory_iterator(base, ec))
        if (d.is_directory(ec) && d.path().filename().string().rfind("Tile_", 0) == 0) dirs.push_back(d.path());
      std::sort(dirs.begin(), dirs.end());
      for (const auto& d : dirs) {
        const std::string name = d.filename().string();
        auto objs = chooseObjFiles(d);
        if (objs.empty()) {
          plan.diagnostics.warning(d.string(), "tile folder holds no .obj file (left out)");
          continue;
        }
        if (!seen.insert(name).second) {
          plan.diagnostics.warning(d.string(), "tile " + name + " appears twice; the copy under Data/ is used");
          continue;
        }
        tiles.push_back({name, d, std::move(objs)});
      }
    }
  } else {
    plan.diagnostics.error(rootArg, "no such file or folder");
    return plan;
  }
  if (tiles.empty()) {
    plan.diagnostics.error(rootArg, "no Tile_* folder with an .obj file (looked in Data/ and the folder itself)");
    return plan;
  }

  // Georeference: metadata.xml is optional; a broken one is an error (the output would be misplaced).
  const fs::path meta = metadataDir / "metadata.xml";
  if (fs::is_regular_file(meta, ec)) {
    ProductionMetadata md;
    Diagnostics d;
    if (parseMetadataXml(meta.string(), md, d)) plan.georef = georeferenceFrom(md, meta.string(), d);
    plan.diagnostics.merge(d);
    if (d.hasErrors()) return plan;
    plan.metadataFile = meta.string();
  } else {
    plan.diagnostics.info(rootArg, "no metadata.xml: local coordinates, no georeference");
  }

  std::vector<GridTile> grid;
  std::vector<Box3> boxes;
  bool allGrid = true;
  for (auto& t : tiles) {
    SourceRecord s;
    s.name = t.name;
    s.format = "obj";
    Box3 b;
    std::set<std::string> extra;
    for (const auto& o : t.objs) {
      std::vector<std::string> mtllibs;
      if (!scanObj(o, b, mtllibs)) plan.diagnostics.warning(o.string(), "cannot read file");
      s.files.push_back(o.string());
      s.inputBytes += fileSize(o);
      for (const auto& ml : mtllibs) {
        const fs::path mp = (o.parent_path() / ml).lexically_normal();
        if (!fs::is_regular_file(mp, ec)) continue;  // readObjTile reports it
        extra.insert(mp.string());
        for (const auto& tex : scanMtlTextures(mp)) {
          const fs::path tp = (mp.parent_path() / tex).lexically_normal();
          if (fs::is_regular_file(tp, ec)) extra.insert(tp.string());
        }
      }
    }
    for (const auto& e : extra) {
      s.files.push_back(e);
      s.inputBytes += fileSize(e);
    }
    if (b.empty()) plan.diagnostics.warning(t.objs.front().string(), "no readable vertex found while planning");
    GridTile g;
    if (!parseTileGridName(t.name, g.ix, g.iy)) allGrid = false;
    g.bounds = b;
    grid.push_back(g);
    boxes.push_back(b);
    plan.sources.push_back(std::move(s));
  }
  std::vector<TileKey> keys;
  if (allGrid && tiles.size() > 0) {
    // Two spellings of one cell ("Tile_+1_+0", "Tile_+001_+000") would get one key: the later
    // one is left out, as the OSGB reader does.
    std::map<std::pair<int, int>, std::size_t> cells;
    std::vector<bool> keep(grid.size(), true);
    for (std::size_t i = 0; i < grid.size(); ++i) {
      const auto [it, fresh] = cells.try_emplace({grid[i].ix, grid[i].iy}, i);
      if (fresh) continue;
      keep[i] = false;
      plan.diagnostics.warning(tiles[i].dir.string(), "tile " + tiles[i].name + " names the same grid cell (" +
                                                          std::to_string(grid[i].ix) + ", " + std::to_string(grid[i].iy) +
                                                          ") as " + tiles[it->second].name + "; left out");
    }
    std::size_t w = 0;
    for (std::size_t i = 0; i < grid.size(); ++i)
      if (keep[i]) {
        if (w != i) {
          grid[w] = grid[i];
          boxes[w] = boxes[i];
          plan.sources[w] = std::move(plan.sources[i]);
        }
        ++w;
      }
    grid.resize(w);
    boxes.resize(w);
    plan.sources.resize(w);
  }
  if (allGrid) {
    plan.frame = placeGridTiles(grid, keys);
  } else {
    if (tiles.size() > 1)
      plan.diagnostics.info(rootArg, "tile names are not a unique Tile_+XXX_+YYY grid; placing tiles by their bounds");
    plan.frame = placeBoundedTiles(boxes, keys);
  }
  for (std::size_t i = 0; i < keys.size(); ++i) plan.sources[i].key = keys[i];
  return plan;
}

namespace {

/// The `v` lines of an OBJ text, parsed exactly (from_chars, correctly rounded), and the `vt`
/// lines checked (tinyobjloader's own parser turns unparsable numbers such as "nan" into 0
/// silently). Empty string on success, else what is wrong and where.
std::string parseVertexLines(const std::string& text, std::vector<double>& out) {
  std::size_t line = 0, pos = 0;
  while (pos < text.size()) {
    std::size_t e = text.find('\n', pos);
    if (e == std::string::npos) e = text.size();
    ++line;
    const char* s = text.data() + pos;
    const char* end = text.data() + e;
    while (s < end && (*s == ' ' || *s == '\t')) ++s;
    const bool isV = end - s > 1 && s[0] == 'v' && (s[1] == ' ' || s[1] == '\t');
    const bool isVt = end - s > 2 && s[0] == 'v' && s[1] == 't' && (s[2] == ' ' || s[2] == '\t');
    if (isV || isVt) {
      const char* q = s + (isV ? 2 : 3);
      const char* what = isV ? "vertex" : "texture";
      for (int k = 0; k < (isV ? 3 : 2); ++k) {
        while (q < end && (*q == ' ' || *q == '\t')) ++q;
        if (q < end && *q == '+') ++q;
        double v = 0;
        auto [r, ec] = std::from_chars(q, end, v);
        if (ec != std::errc() || (r < end && *r != ' ' && *r != '\t' && *r != '\r'))
          return "line " + std::to_string(line) + ": cannot parse " + what + " coordinate " + std::to_string(k + 1);
        if (!std::isfinite(v)) return "line " + std::to_string(line) + ": " + what + " has a non-finite coordinate";
        if (isV) out.push_back(v);
        q = r;
      }
    }
    pos = e + 1;
  }
  return {};
}

/// Reads one .obj into `mesh` (appending). False on an error (already in diag).
bool readOneObj(const std::string& file, const IngestOptions& options, Mesh& out, Diagnostics& diag) {
  std::string text;
  {
    std::vector<std::uint8_t> bytes;
    if (!ingest_detail::readWholeFile(file, bytes)) {
      diag.error(file, "cannot read file");
      return false;
    }
    text.assign(bytes.begin(), bytes.end());
  }
  std::vector<double> positions;
  if (auto why = parseVertexLines(text, positions); !why.empty()) {
    diag.error(file, why);
    return false;
  }
  tinyobj::attrib_t attrib;
  std::vector<tinyobj::shape_t> shapes;
  std::vector<tinyobj::material_t> materials;
  std::string warn, err;
  bool ok = false;
  {
    std::istringstream in(std::move(text));
    std::string base = fs::path(file).parent_path().string();
    if (!base.empty()) base += '/';
    tinyobj::MaterialFileReader mtlReader(base);
    // No triangulation: polygons are fanned below, after their indices are checked.
    ok = tinyobj::LoadObj(&attrib, &shapes, &materials, &warn, &err, &in, &mtlReader, /*triangulate=*/false,
                          /*default_vcols_fallback=*/false);
  }
  // tinyobjloader reports a missing .mtl or material only as a warning; for a textured tile
  // both mean a missing texture, so they are errors here.
  bool failed = false;
  {
    std::istringstream ws(warn);
    std::string w;
    while (std::getline(ws, w)) {
      if (w.empty()) continue;
      if (w.find("Material file") != std::string::npos && w.find("not found") != std::string::npos) {
        diag.error(file, "material library missing: " + w);
        failed = true;
      } else if (w.find("material") != std::string::npos && w.find("not found in .mtl") != std::string::npos) {
        diag.error(file, w);
        failed = true;
      } else if (w.find("Failed to load material file") != std::string::npos) {
        // Follows the "not found" line above; nothing to add.
      } else {
        diag.warning(file, w);
      }
    }
  }
  if (!ok) {
    while (!err.empty() && err.back() == '\n') err.pop_back();
    diag.error(file, "cannot parse OBJ: " + (err.empty() ? std::string("unknown error") : err));
    return false;
  }
  if (failed) return false;
  if (positions.size() != attrib.vertices.size()) {
    diag.error(file, "vertex lines parsed inconsistently (" + std::to_string(positions.size() / 3) + " vs " +
                         std::to_string(attrib.vertices.size() / 3) + ")");
    return false;
  }
  // Positions come from parseVertexLines (doubles, exact); tinyobjloader's float copy is dropped.
  attrib.vertices = {};

  const std::size_t nv = positions.size() / 3, nt = attrib.texcoords.size() / 2;
  for (std::size_t i = 0; i < attrib.texcoords.size(); ++i)
    if (!std::isfinite(attrib.texcoords[i])) {
      diag.error(file, "texture coordinate " + std::to_string(i / 2 + 1) + " is not finite");
      return false;
    }

  // Materials -> textures (one per distinct map_Kd file).
  Mesh m;
  std::vector<std::uint32_t> materialTexture(materials.size(), kNoTexture);
  std::map<std::string, std::uint32_t> byPath;
  const fs::path dir = fs::path(file).parent_path();
  for (std::size_t i = 0; i < materials.size(); ++i) {
    const std::string name = normalizeName(materials[i].diffuse_texname);
    if (name.empty()) continue;
    const fs::path p = fs::path(name).is_absolute() ? fs::path(name) : (dir / name).lexically_normal();
    auto it = byPath.find(p.string());
    if (it == byPath.end()) {
      Texture t;
      if (!ingest_detail::loadTextureFile(p.string(), options.maxTextureSize, t, diag)) {
        diag.error(file, "texture '" + name + "' of material '" + materials[i].name + "' cannot be used");
        return false;
      }
      it = byPath.emplace(p.string(), std::uint32_t(m.textures.size())).first;
      m.textures.push_back(std::move(t));
    }
    materialTexture[i] = it->second;
  }

  WedgeBuilder wedges(m);
  wedges.reserve(nv + nv / 2);
  std::uint64_t untextured = 0, faceNo = 0;
  std::vector<std::uint32_t> poly;
  for (const auto& shape : shapes) {
    const auto& mesh = shape.mesh;
    std::size_t offset = 0;
    for (std::size_t f = 0; f < mesh.num_face_vertices.size(); ++f, ++faceNo) {
      const std::size_t n = mesh.num_face_vertices[f];
      if (offset + n > mesh.indices.size()) {
        diag.error(file, "face " + std::to_string(faceNo + 1) + " is truncated");
        return false;
      }
      if (n < 3) {
        diag.error(file, "face " + std::to_string(faceNo + 1) + " has " + std::to_string(n) + " vertices");
        return false;
      }
      const int mat = f < mesh.material_ids.size() ? mesh.material_ids[f] : -1;
      const std::uint32_t tex =
          mat >= 0 && std::size_t(mat) < materialTexture.size() ? materialTexture[std::size_t(mat)] : kNoTexture;
      if (tex == kNoTexture) ++untextured;
      poly.clear();
      for (std::size_t k = 0; k < n; ++k) {
        const auto& idx = mesh.indices[offset + k];
        if (idx.vertex_index < 0 || std::size_t(idx.vertex_index) >= nv) {
          diag.error(file, "face " + std::to_string(faceNo + 1) + " refers to vertex " +
                               std::to_string(std::int64_t(idx.vertex_index) + 1) + ", the file has " +
                               std::to_string(nv) + " vertices");
          return false;
        }
        float u = 0, v = 0;
        if (tex != kNoTexture) {
          if (idx.texcoord_index == -1) {
            diag.error(file, "face " + std::to_string(faceNo + 1) +
                                 " is textured but has no texture coordinate (vt) on a corner");
            return false;
          }
          if (idx.texcoord_index < 0 || std::size_t(idx.texcoord_index) >= nt) {
            diag.error(file, "face " + std::to_string(faceNo + 1) + " refers to texture coordinate " +
                                 std::to_string(std::int64_t(idx.texcoord_index) + 1) + ", the file has " +
                                 std::to_string(nt));
            return false;
          }
          u = float(attrib.texcoords[2 * std::size_t(idx.texcoord_index)]);
          v = 1.0f - float(attrib.texcoords[2 * std::size_t(idx.texcoord_index) + 1]);
        }
        poly.push_back(wedges.add(&positions[3 * std::size_t(idx.vertex_index)], u, v));
      }
      for (std::size_t k = 1; k + 1 < n; ++k) {
        m.indices.insert(m.indices.end(), {poly[0], poly[k], poly[k + 1]});
        m.faceTexture.push_back(tex);
      }
      offset += n;
    }
  }
  if (m.triangleCount() > 0 && untextured == faceNo)
    diag.warning(file, "no face has a texture (no material with map_Kd)");
  else if (untextured > 0)
    diag.warning(file, std::to_string(untextured) + " of " + std::to_string(faceNo) + " faces have no texture");
  if (m.textures.empty()) m.uvs.clear();
  out.append(std::move(m));
  return true;
}

}  // namespace

IngestResult readObjTile(const SourceRecord& source, const IngestPlan& /*plan*/, const IngestOptions& options) {
  IngestResult res;
  std::size_t objs = 0;
  for (const auto& f : source.files) {
    if (!hasExt(f, ".obj")) continue;  // .mtl and textures are listed for the byte estimate
    ++objs;
    if (!readOneObj(f, options, res.mesh, res.diagnostics)) {
      res.mesh = Mesh{};
      return res;
    }
  }
  if (objs == 0) res.diagnostics.error(source.name, "source record lists no .obj file");
  return res;
}

}  // namespace citylod

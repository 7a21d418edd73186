// PLY reader (Turk 1994 polygon file format) for textured reality meshes written the
// SUM / ContextCapture / CGAL way: vertex x y z (float or double), face vertex_indices, and
// per-corner UVs as a face property `texcoord` (a list of 2 floats per corner), the texture
// named by a header comment `comment TextureFile <name>` (one per texnumber, in order).
// Per-vertex UVs (u/v, s/t, texture_u/texture_v) are read too.
//
// ASCII, binary_little_endian and binary_big_endian are parsed by the small parser below;
// every count and index is checked against the file, so broken input gives a diagnostic
// naming the file, never a crash or an allocation the file cannot back.
//
// Conversions to the Mesh conventions (engine/core/mesh.h): positions kept as they are (the
// file's frame is the dataset frame; no georeference), v flipped (PLY/OBJ v up, glTF v down),
// polygons fanned into triangles, one wedge vertex per distinct (position, uv) pair.
#include "stages/ingest/ply/ply_reader.h"

#include <charconv>
#include <cmath>
#include <filesystem>
#include <limits>
#include <sstream>

#include "stages/ingest/ply/reader_support.h"
#include "stages/ingest/tile_grid.h"

namespace fs = std::filesystem;

namespace citylod {

namespace {

using ingest_detail::WedgeBuilder;

enum class PlyType : std::uint8_t { None, Int8, UInt8, Int16, UInt16, Int32, UInt32, Float32, Float64 };

PlyType plyTypeFromName(const std::string& s) {
  if (s == "char" || s == "int8") return PlyType::Int8;
  if (s == "uchar" || s == "uint8") return PlyType::UInt8;
  if (s == "short" || s == "int16") return PlyType::Int16;
  if (s == "ushort" || s == "uint16") return PlyType::UInt16;
  if (s == "int" || s == "int32") return PlyType::Int32;
  if (s == "uint" || s == "uint32") return PlyType::UInt32;
  if (s == "float" || s == "float32") return PlyType::Float32;
  if (s == "double" || s == "float64") return PlyType::Float64;
  return PlyType::None;
}

std::size_t plyTypeSize(PlyType t) {
  switch (t) {
    case PlyType::Int8: case PlyType::UInt8: return 1;
    case PlyType::Int16: case PlyType::UInt16: return 2;
    case PlyType::Int32: case PlyType::UInt32: case PlyType::Float32: return 4;
    case PlyType::Float64: return 8;
    default: return 0;
  }
}

bool plyTypeIsInteger(PlyType t) { return t != PlyType::Float32 && t != PlyType::Float64 && t != PlyType::None; }

enum class PlyEncoding { Ascii, BinaryLittle, BinaryBig };

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::None;       ///< item type (list items for a list)
  PlyType countType = PlyType::None;  ///< None: scalar; else the list's count type
};

struct PlyElement {
  std::string name;
  std::uint64_t count = 0;
  std::vector<PlyProperty> properties;
};

struct PlyHeader {
  PlyEncoding encoding = PlyEncoding::Ascii;
  std::vector<PlyElement> elements;
  std::vector<std::string> textureFiles;  ///< from `comment TextureFile <name>`, in order
  std::size_t dataOffset = 0;             ///< first byte after end_header's newline
};

/// Parses the header. An error message on failure, empty on success.
std::string parseHeader(const std::vector<std::uint8_t>& buf, PlyHeader& h) {
  // The header is ASCII lines; find end_header without assuming the body is text.
  std::size_t pos = 0;
  int lineNo = 0;
  bool sawFormat = false;
  auto nextLine = [&](std::string& line) {
    if (pos >= buf.size()) return false;
    std::size_t e = pos;
    while (e < buf.size() && buf[e] != '\n') ++e;
    line.assign(reinterpret_cast<const char*>(buf.data()) + pos, e - pos);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    pos = e < buf.size() ? e + 1 : e;
    ++lineNo;
    return true;
  };
  std::string line;
  if (!nextLine(line) || line != "ply") return "not a PLY file (no 'ply' magic line)";
  for (;;) {
    if (!nextLine(line)) return "header ends before end_header";
    if (lineNo > 100000) return "header longer than 100000 lines";
    std::istringstream ls(line);
    std::string kw;
    ls >> kw;
    const std::string where = "header line " + std::to_string(lineNo) + ": ";
    if (kw.empty()) continue;
    if (kw == "end_header") break;
    if (kw == "format") {
      std::string enc, ver;
      ls >> enc >> ver;
      if (enc == "ascii") h.encoding = PlyEncoding::Ascii;
      else if (enc == "binary_little_endian") h.encoding = PlyEncoding::BinaryLittle;
      else if (enc == "binary_big_endian") h.encoding = PlyEncoding::BinaryBig;
      else return where + "unknown format '" + enc + "'";
      sawFormat = true;
    } else if (kw == "comment" || kw == "obj_info") {
      std::string tag;
      ls >> tag;
      if (tag == "TextureFile") {
        std::string name;
        std::getline(ls >> std::ws, name);
        while (!name.empty() && (name.back() == ' ' || name.back() == '\t')) name.pop_back();
        if (name.empty()) return where + "TextureFile comment without a file name";
        h.textureFiles.push_back(name);
      }
    } else if (kw == "element") {
      PlyElement e;
      std::string count;
      ls >> e.name >> count;
      std::uint64_t c = 0;
      auto [p, ec] = std::from_chars(count.data(), count.data() + count.size(), c);
      if (e.name.empty() || ec != std::errc() || p != count.data() + count.size())
        return where + "malformed element line '" + line + "'";
      e.count = c;
      h.elements.push_back(std::move(e));
    } else if (kw == "property") {
      if (h.elements.empty()) return where + "property before any element";
      PlyProperty pr;
      std::string t;
      ls >> t;
      if (t == "list") {
        std::string ct, it;
        ls >> ct >> it >> pr.name;
        pr.countType = plyTypeFromName(ct);
        pr.type = plyTypeFromName(it);
        if (pr.countType == PlyType::None || !plyTypeIsInteger(pr.countType) || pr.type == PlyType::None)
          return where + "bad list property types in '" + line + "'";
      } else {
        pr.type = plyTypeFromName(t);
        ls >> pr.name;
        if (pr.type == PlyType::None) return where + "unknown property type '" + t + "'";
      }
      if (pr.name.empty()) return where + "property without a name";
      h.elements.back().properties.push_back(std::move(pr));
    } else {
      return where + "unknown header keyword '" + kw + "'";
    }
  }
  if (!sawFormat) return "header has no format line";
  h.dataOffset = pos;
  return {};
}

/// Reads values of the body, ASCII or binary, with bounds checks. After a failure (ok() false)
/// every read returns 0.
class BodyReader {
 public:
  BodyReader(const std::vector<std::uint8_t>& buf, std::size_t offset, PlyEncoding enc)
      : p_(buf.data() + offset), end_(buf.data() + buf.size()), enc_(enc) {}

  bool ok() const { return ok_; }
  std::size_t remaining() const { return std::size_t(end_ - p_); }

  /// Reads one value of type t as a double (exact for every PLY integer type).
  double read(PlyType t) {
    if (!ok_) return 0;
    if (enc_ == PlyEncoding::Ascii) return readAscii(t);
    const std::size_t n = plyTypeSize(t);
    if (remaining() < n) {
      ok_ = false;
      return 0;
    }
    std::uint8_t b[8];
    std::memcpy(b, p_, n);
    p_ += n;
    if ((enc_ == PlyEncoding::BinaryBig) == (std::endian::native == std::endian::little)) std::reverse(b, b + n);
    switch (t) {
      case PlyType::Int8: { std::int8_t v; std::memcpy(&v, b, 1); return v; }
      case PlyType::UInt8: return b[0];
      case PlyType::Int16: { std::int16_t v; std::memcpy(&v, b, 2); return v; }
      case PlyType::UInt16: { std::uint16_t v; std::memcpy(&v, b, 2); return v; }
      case PlyType::Int32: { std::int32_t v; std::memcpy(&v, b, 4); return v; }
      case PlyType::UInt32: { std::uint32_t v; std::memcpy(&v, b, 4); return v; }
      case PlyType::Float32: { float v; std::memcpy(&v, b, 4); return v; }
      case PlyType::Float64: { double v; std::memcpy(&v, b, 8); return v; }
      default: ok_ = false; return 0;
    }
  }

  /// Skips one value (faster than read for binary).
  void skip(PlyType t) {
    if (!ok_) return;
    if (enc_ == PlyEncoding::Ascii) {
      readAscii(t);
      return;
    }
    const std::size_t n = plyTypeSize(t);
    if (remaining() < n) ok_ = false;
    else p_ += n;
  }

  /// Reads a list count: a non-negative integer.
  std::uint64_t readCount(PlyType t) {
    const double c = read(t);
    if (!ok_) return 0;
    if (!(c >= 0) || c != std::floor(c)) {
      ok_ = false;
      badValue_ = true;
      return 0;
    }
    return std::uint64_t(c);
  }

  bool badValue() const { return badValue_; }

 private:
  double readAscii(PlyType t) {
    while (p_ < end_ && (*p_ == ' ' || *p_ == '\t' || *p_ == '\n' || *p_ == '\r')) ++p_;
    const std::uint8_t* s = p_;
    while (p_ < end_ && !(*p_ == ' ' || *p_ == '\t' || *p_ == '\n' || *p_ == '\r')) ++p_;
    if (s == p_) {
      ok_ = false;
      return 0;
    }
    const char* b = reinterpret_cast<const char*>(s);
    const char* e = reinterpret_cast<const char*>(p_);
    if (*b == '+') ++b;  // from_chars rejects a leading '+'
    double v = 0;
    auto [q, ec] = std::from_chars(b, e, v);
    if (q != e || (ec != std::errc() && ec != std::errc::result_out_of_range)) {
      // "nan"/"inf" are parsed by from_chars; anything else is garbage.
      ok_ = false;
      badValue_ = true;
      return 0;
    }
    if (plyTypeIsInteger(t) && v != std::floor(v)) {
      ok_ = false;
      badValue_ = true;
      return 0;
    }
    return v;
  }

  const std::uint8_t* p_;
  const std::uint8_t* end_;
  PlyEncoding enc_;
  bool ok_ = true;
  bool badValue_ = false;
};

/// What one PLY file holds, in file terms (indexed vertices, per-corner UVs).
struct PlyData {
  PlyHeader header;
  std::vector<double> positions;  ///< 3 per vertex
  std::vector<float> vertexUvs;   ///< 2 per vertex (file convention, v up), or empty
  bool haveFaces = false;
  std::vector<std::uint32_t> faceStart;  ///< per face: first corner in `corners`; plus one end entry
  std::vector<std::uint32_t> corners;    ///< vertex index per corner
  std::vector<float> cornerUvs;          ///< 2 per corner (v up), or empty; NaN where a face has none
  std::vector<std::int32_t> texnumber;   ///< per face, or empty
  std::uint64_t facesWithoutUvs = 0;
};

int findProperty(const PlyElement& e, std::initializer_list<const char*> names) {
  for (const char* n : names)
    for (std::size_t i = 0; i < e.properties.size(); ++i)
      if (e.properties[i].name == n) return int(i);
  return -1;
}

/// Parses `buf`. With verticesOnly, stops after the vertex element. Errors go to `diag` under
/// `file`; returns false then.
bool parsePly(const std::vector<std::uint8_t>& buf, const std::string& file, bool verticesOnly, PlyData& out,
              Diagnostics& diag) {
  if (auto why = parseHeader(buf, out.header); !why.empty()) {
    diag.error(file, why);
    return false;
  }
  const PlyHeader& h = out.header;
  const PlyElement* vertexEl = nullptr;
  for (const auto& e : h.elements)
    if (e.name == "vertex") vertexEl = &e;
  if (!vertexEl) {
    diag.error(file, "no 'vertex' element in the header");
    return false;
  }
  BodyReader r(buf, h.dataOffset, h.encoding);
  std::uint64_t elementIndex = 0;
  for (const auto& e : h.elements) {
    ++elementIndex;
    // Every item takes at least one byte (binary: the sum of scalar sizes; ASCII: a digit and
    // a separator), so a count the file cannot hold is caught before any allocation.
    std::size_t minItem = 0;
    for (const auto& p : e.properties)
      minItem += h.encoding == PlyEncoding::Ascii ? 2 : plyTypeSize(p.countType != PlyType::None ? p.countType : p.type);
    if (minItem > 0 && e.count > r.remaining() / minItem + (h.encoding == PlyEncoding::Ascii ? 1 : 0)) {
      diag.error(file, "element '" + e.name + "' declares " + std::to_string(e.count) + " items but only " +
                           std::to_string(r.remaining()) + " bytes follow (truncated file or wrong count)");
      return false;
    }
    if (e.count > std::numeric_limits<std::uint32_t>::max() / 3) {
      diag.error(file, "element '" + e.name + "' has too many items (" + std::to_string(e.count) + ")");
      return false;
    }
    auto truncated = [&](std::uint64_t item) {
      diag.error(file, std::string(r.badValue() ? "malformed value" : "unexpected end of file") + " in element '" +
                           e.name + "' item " + std::to_string(item) + " of " + std::to_string(e.count));
      return false;
    };
    if (&e == vertexEl) {
      const int ix = findProperty(e, {"x"}), iy = findProperty(e, {"y"}), iz = findProperty(e, {"z"});
      if (ix < 0 || iy < 0 || iz < 0) {
        diag.error(file, "vertex element lacks x, y or z");
        return false;
      }
      const int iu = findProperty(e, {"u", "s", "texture_u"}), iv = findProperty(e, {"v", "t", "texture_v"});
      const bool uv = iu >= 0 && iv >= 0;
      out.positions.resize(e.count * 3);
      if (uv) out.vertexUvs.resize(e.count * 2);
      for (std::uint64_t i = 0; i < e.count; ++i) {
        for (std::size_t k = 0; k < e.properties.size(); ++k) {
          const auto& p = e.properties[k];
          if (p.countType != PlyType::None) {
            const auto n = r.readCount(p.countType);
            for (std::uint64_t j = 0; j < n && r.ok(); ++j) r.skip(p.type);
            continue;
          }
          const int ki = int(k);
          if (ki == ix || ki == iy || ki == iz) {
            const double v = r.read(p.type);
            if (r.ok() && !std::isfinite(v)) {
              diag.error(file, "vertex " + std::to_string(i) + " has a non-finite coordinate");
              return false;
            }
            out.positions[i * 3 + (ki == ix ? 0 : ki == iy ? 1 : 2)] = v;
          } else if (uv && (ki == iu || ki == iv)) {
            out.vertexUvs[i * 2 + (ki == iu ? 0 : 1)] = float(r.read(p.type));
          } else {
            r.skip(p.type);
          }
        }
        if (!r.ok()) return truncated(i);
      }
      if (verticesOnly) return true;
      continue;
    }
    if (e.name == "face") {
      out.haveFaces = true;
      const int ivi = findProperty(e, {"vertex_indices", "vertex_index"});
      if (ivi < 0 || e.properties[std::size_t(ivi)].countType == PlyType::None) {
        diag.error(file, "face element lacks a vertex_indices list");
        return false;
      }
      const int itc = findProperty(e, {"texcoord"});
      if (itc >= 0 && e.properties[std::size_t(itc)].countType == PlyType::None) {
        diag.error(file, "face property 'texcoord' is not a list");
        return false;
      }
      const int itn = findProperty(e, {"texnumber"});
      out.faceStart.reserve(e.count + 1);
      out.corners.reserve(e.count * 3);
      if (itc >= 0) out.cornerUvs.reserve(e.count * 6);
      if (itn >= 0) out.texnumber.reserve(e.count);
      const std::uint64_t nv = out.positions.size() / 3;
      for (std::uint64_t f = 0; f < e.count; ++f) {
        out.faceStart.push_back(std::uint32_t(out.corners.size()));
        std::uint64_t nCorners = 0;
        bool hadUv = false;
        for (std::size_t k = 0; k < e.properties.size(); ++k) {
          const auto& p = e.properties[k];
          const int ki = int(k);
          if (p.countType == PlyType::None) {
            if (ki == itn) {
              const double t = r.read(p.type);
              if (r.ok() && (t < 0 || t > 1e6 || t != std::floor(t))) {
                diag.error(file, "face " + std::to_string(f) + " has an invalid texnumber");
                return false;
              }
              out.texnumber.push_back(std::int32_t(t));
            } else {
              r.skip(p.type);
            }
            continue;
          }
          const std::uint64_t n = r.readCount(p.countType);
          if (!r.ok()) break;
          if (ki == ivi) {
            if (n < 3) {
              diag.error(file, "face " + std::to_string(f) + " has " + std::to_string(n) + " vertices (at least 3 needed)");
              return false;
            }
            if (n > r.remaining()) break;  // cannot be there; report as truncated
            nCorners = n;
            for (std::uint64_t j = 0; j < n && r.ok(); ++j) {
              const double vi = r.read(p.type);
              if (!r.ok()) break;
              if (vi < 0 || vi >= double(nv)) {
                diag.error(file, "face " + std::to_string(f) + " refers to vertex " + std::to_string(std::int64_t(vi)) +
                                     ", the file has " + std::to_string(nv) + " vertices");
                return false;
              }
              out.corners.push_back(std::uint32_t(vi));
            }
          } else if (ki == itc) {
            if (n == 0) continue;
            if (nCorners == 0 || n != 2 * nCorners) {
              diag.error(file, "face " + std::to_string(f) + " has " + std::to_string(n) + " texcoord values for " +
                                   std::to_string(nCorners) + " corners (expected " + std::to_string(2 * nCorners) +
                                   (nCorners == 0 ? "; texcoord must follow vertex_indices" : "") + ")");
              return false;
            }
            for (std::uint64_t j = 0; j < n && r.ok(); ++j) {
              const double t = r.read(p.type);
              if (r.ok() && !std::isfinite(t)) {
                diag.error(file, "face " + std::to_string(f) + " has a non-finite texture coordinate");
                return false;
              }
              out.cornerUvs.push_back(float(t));
            }
            hadUv = true;
          } else {
            for (std::uint64_t j = 0; j < n && r.ok(); ++j) r.skip(p.type);
          }
        }
        if (!r.ok()) return truncated(f);
        if (itc >= 0 && !hadUv) {
          ++out.facesWithoutUvs;
          out.cornerUvs.insert(out.cornerUvs.end(), 2 * nCorners, std::numeric_limits<float>::quiet_NaN());
        }
      }
      out.faceStart.push_back(std::uint32_t(out.corners.size()));
      continue;
    }
    // Any other element (edges, materials, ...): read through it.
    if (e.properties.empty()) continue;
    for (std::uint64_t i = 0; i < e.count; ++i) {
      for (const auto& p : e.properties) {
        if (p.countType != PlyType::None) {
          const auto n = r.readCount(p.countType);
          for (std::uint64_t j = 0; j < n && r.ok(); ++j) r.skip(p.type);
        } else {
          r.skip(p.type);
        }
      }
      if (!r.ok()) return truncated(i);
    }
  }
  return true;
}

std::uint64_t fileSize(const std::string& path) {
  std::error_code ec;
  const auto s = fs::file_size(path, ec);
  return ec ? 0 : std::uint64_t(s);
}

std::string texturePath(const std::string& plyFile, const std::string& name) {
  std::string n = name;
  std::replace(n.begin(), n.end(), '\\', '/');
  const fs::path p(n);
  return p.is_absolute() ? p.string() : (fs::path(plyFile).parent_path() / p).lexically_normal().string();
}

}  // namespace

IngestPlan planPly(const std::string& root, const IngestOptions& /*options*/) {
  IngestPlan plan;
  plan.format = "ply";
  plan.root = root;
  std::vector<std::string> files;
  std::error_code ec;
  const bool single = fs::is_regular_file(root, ec);
  if (single) {
    files.push_back(fs::absolute(root, ec).lexically_normal().string());
  } else if (fs::is_directory(root, ec)) {
    for (const auto& d : fs::directory_iterator(root, ec)) {
      const auto ext = d.path().extension().string();
      if (d.is_regular_file() && (ext == ".ply" || ext == ".PLY"))
        files.push_back(fs::absolute(d.path()).lexically_normal().string());
    }
    std::sort(files.begin(), files.end());
  }
  if (files.empty()) {
    plan.diagnostics.error(root, "no .ply file found");
    return plan;
  }
  std::vector<Box3> bounds;
  for (const auto& f : files) {
    Diagnostics d;
    std::vector<std::uint8_t> buf;
    PlyData data;
    Box3 b;
    if (!ingest_detail::readWholeFile(f, buf)) {
      d.error(f, "cannot read file");
    } else if (parsePly(buf, f, /*verticesOnly=*/true, data, d)) {
      for (std::size_t i = 0; i + 2 < data.positions.size(); i += 3) b.extend(&data.positions[i]);
      if (b.empty()) d.error(f, "file has no vertices");
    }
    if (d.hasErrors()) {
      // One unreadable file of several leaves the others usable; alone it makes the input unusable.
      if (single) {
        plan.diagnostics.merge(d);
        return plan;
      }
      for (const auto& item : d.items) plan.diagnostics.warning(item.file, item.message + " (file left out)");
      continue;
    }
    SourceRecord s;
    s.name = fs::path(f).stem().string();
    s.format = "ply";
    s.files.push_back(f);
    s.inputBytes = fileSize(f);
    for (const auto& t : data.header.textureFiles) {
      const auto tp = texturePath(f, t);
      if (fs::is_regular_file(tp, ec)) {
        s.files.push_back(tp);
        s.inputBytes += fileSize(tp);
      }
    }
    plan.sources.push_back(std::move(s));
    bounds.push_back(b);
  }
  if (plan.sources.empty()) {
    plan.diagnostics.error(root, "none of the .ply files could be read");
    return plan;
  }
  std::vector<TileKey> keys;
  plan.frame = placeBoundedTiles(bounds, keys);
  for (std::size_t i = 0; i < keys.size(); ++i) plan.sources[i].key = keys[i];
  return plan;
}

IngestResult readPlyTile(const SourceRecord& source, const IngestPlan& /*plan*/, const IngestOptions& options) {
  IngestResult res;
  if (source.files.empty()) {
    res.diagnostics.error(source.name, "source record lists no file");
    return res;
  }
  const std::string& file = source.files.front();
  std::vector<std::uint8_t> buf;
  if (!ingest_detail::readWholeFile(file, buf)) {
    res.diagnostics.error(file, "cannot read file");
    return res;
  }
  PlyData data;
  if (!parsePly(buf, file, /*verticesOnly=*/false, data, res.diagnostics)) return res;
  buf = {};
  if (!data.haveFaces || data.faceStart.size() <= 1) {
    res.diagnostics.error(file, "file has no faces");
    return res;
  }
  Mesh& m = res.mesh;
  for (const auto& t : data.header.textureFiles) {
    Texture tex;
    if (!ingest_detail::loadTextureFile(texturePath(file, t), options.maxTextureSize, tex, res.diagnostics)) {
      res.mesh = Mesh{};
      return res;  // a missing texture fails the tile
    }
    m.textures.push_back(std::move(tex));
  }
  const bool cornerUv = !data.cornerUvs.empty();
  const bool vertexUv = !data.vertexUvs.empty();
  const bool anyUv = cornerUv || vertexUv;
  if (anyUv && m.textures.empty())
    res.diagnostics.warning(file, "has texture coordinates but no 'comment TextureFile'; the mesh is untextured");
  if (!anyUv && !m.textures.empty())
    res.diagnostics.warning(file, "names a texture but has no texture coordinates");
  if (data.facesWithoutUvs > 0)
    res.diagnostics.warning(file, std::to_string(data.facesWithoutUvs) + " faces have no texcoord; they are untextured");

  const std::size_t nFaces = data.faceStart.size() - 1;
  WedgeBuilder wedges(m);
  wedges.reserve(data.positions.size() / 3 + data.positions.size() / 6);
  m.indices.reserve(data.corners.size());
  m.faceTexture.reserve(nFaces);
  std::uint64_t outOfRangeUvs = 0;
  std::vector<std::uint32_t> poly;
  for (std::size_t f = 0; f < nFaces; ++f) {
    const std::uint32_t b = data.faceStart[f], e = data.faceStart[f + 1];
    bool hasUv = vertexUv;
    if (cornerUv) hasUv = !std::isnan(data.cornerUvs[2 * std::size_t(b)]);
    std::uint32_t tex = kNoTexture;
    if (hasUv && !m.textures.empty()) {
      const std::int32_t tn = data.texnumber.empty() ? 0 : data.texnumber[f];
      if (std::size_t(tn) >= m.textures.size()) {
        res.diagnostics.error(file, "face " + std::to_string(f) + " has texnumber " + std::to_string(tn) + " but " +
                                        std::to_string(m.textures.size()) + " TextureFile comments");
        res.mesh = Mesh{};
        return res;
      }
      tex = std::uint32_t(tn);
    }
    poly.clear();
    for (std::uint32_t c = b; c < e; ++c) {
      const std::uint32_t vi = data.corners[c];
      float u = 0, v = 0;
      if (hasUv) {
        const float* uv = cornerUv ? &data.cornerUvs[2 * std::size_t(c)] : &data.vertexUvs[2 * std::size_t(vi)];
        u = uv[0];
        v = 1.0f - uv[1];
        if (u < -1e-3f || u > 1.001f || v < -1e-3f || v > 1.001f) ++outOfRangeUvs;
      }
      poly.push_back(wedges.add(&data.positions[3 * std::size_t(vi)], u, v));
    }
    for (std::size_t k = 1; k + 1 < poly.size(); ++k) {
      m.indices.insert(m.indices.end(), {poly[0], poly[k], poly[k + 1]});
      m.faceTexture.push_back(tex);
    }
  }
  if (outOfRangeUvs > 0)
    res.diagnostics.warning(file, std::to_string(outOfRangeUvs) + " face corners have UVs outside [0, 1]");
  if (!anyUv) m.uvs.clear();
  return res;
}

}  // namespace citylod

// The project's own checks of the 3D Tiles 1.1 rules (OGC 3D Tiles 1.1, sections "Tiles",
// "Bounding volumes", "Geometric error", "Refinement", "External tilesets") and of the glTF 2.0
// GLB / 3D Tiles 1.0 b3dm content layout. Content geometry is decoded (Draco included) and
// every vertex is tested against the tile's and the content's bounding volume, in the frame
// 3D Tiles defines: glTF node transforms, then glTF Y-up to 3D Tiles Z-up, then b3dm RTC_CENTER,
// then the tile transforms from the root down.
//
// gltf-validator checks the glTF itself far more thoroughly but cannot decode Draco; the
// decoded twins written here (TilesetCheckOptions::writeDecodedTo) let it check the geometry.
#include "tools/check/check.h"

#include "engine/core/mat4.h"

#include <array>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <set>

#include <draco/attributes/attribute_quantization_transform.h>
#include <draco/compression/decode.h>
#include <draco/mesh/mesh.h>
#include <nlohmann/json.hpp>

#include "stages/gltf/glb.h"

namespace citylod {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using ojson = nlohmann::ordered_json;
using Vec3 = std::array<double, 3>;
Vec3 apply(const Mat4& m, const Vec3& p) { return transformPoint(m, p); }
Vec3 applyLinear(const Mat4& m, const Vec3& v) { return transformVector(m, v); }
Vec3 sub(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec3 add(const Vec3& a, const Vec3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
Vec3 scale(const Vec3& a, double s) { return {a[0] * s, a[1] * s, a[2] * s}; }
double dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec3 cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double norm(const Vec3& a) { return std::sqrt(dot(a, a)); }

// WGS84.
constexpr double kA = 6378137.0, kF = 1 / 298.257223563, kE2 = kF * (2 - kF);
Vec3 geodeticToEcef(double lon, double lat, double h) {
  const double n = kA / std::sqrt(1 - kE2 * std::sin(lat) * std::sin(lat));
  return {(n + h) * std::cos(lat) * std::cos(lon), (n + h) * std::cos(lat) * std::sin(lon),
          (n * (1 - kE2) + h) * std::sin(lat)};
}
Vec3 ecefToGeodetic(const Vec3& p) {  // lon, lat (radians), h
  const double lon = std::atan2(p[1], p[0]);
  const double r = std::hypot(p[0], p[1]);
  double lat = std::atan2(p[2], r * (1 - kE2)), h = 0;
  for (int i = 0; i < 6; ++i) {
    const double n = kA / std::sqrt(1 - kE2 * std::sin(lat) * std::sin(lat));
    h = r > 1e-9 ? r / std::cos(lat) - n : std::abs(p[2]) - n * (1 - kE2);
    lat = std::atan2(p[2], r * (1 - kE2 * n / (n + h)));
  }
  return {lon, lat, h};
}

/// A bounding volume in the checked tileset's world frame (the frame of the first tileset's
/// root tile parent: the root transform is applied). Regions are never transformed.
struct Volume {
  enum Kind { Box, Region, Sphere } kind = Box;
  Vec3 center{};
  std::array<Vec3, 3> axes{};  ///< box half axes (world)
  double radius = 0;           ///< sphere
  std::array<double, 6> region{};

  /// How far `p` lies outside the volume, metres (<= 0 inside).
  double outside(const Vec3& p) const {
    if (kind == Sphere) return norm(sub(p, center)) - radius;
    if (kind == Region) {
      const Vec3 g = ecefToGeodetic(p);
      const double w = region[0], s = region[1], e = region[2], n = region[3];
      const double rLat = kA, rLon = std::max(kA * std::cos(g[1]), 1.0);
      double dLon = 0;
      const bool wraps = w > e;
      const bool inLon = wraps ? (g[0] >= w || g[0] <= e) : (g[0] >= w && g[0] <= e);
      if (!inLon) {
        auto angDist = [](double a, double b) {
          double d = std::fmod(std::abs(a - b), 2 * M_PI);
          return d > M_PI ? 2 * M_PI - d : d;
        };
        dLon = std::min(angDist(g[0], w), angDist(g[0], e)) * rLon;
      }
      const double dLat = std::max({s - g[1], g[1] - n, 0.0}) * rLat;
      const double dH = std::max({region[4] - g[2], g[2] - region[5], 0.0});
      const double d = std::max({dLon, dLat, dH});
      return d > 0 ? d : -1;
    }
    // Box: orthonormal frame from the half axes (zero axes completed by cross products).
    const Vec3 d = sub(p, center);
    std::array<double, 3> len{norm(axes[0]), norm(axes[1]), norm(axes[2])};
    bool orthogonal = true;
    for (int i = 0; i < 3; ++i)
      for (int j = i + 1; j < 3; ++j)
        if (len[std::size_t(i)] > 0 && len[std::size_t(j)] > 0 &&
            std::abs(dot(axes[std::size_t(i)], axes[std::size_t(j)])) > 1e-9 * len[std::size_t(i)] * len[std::size_t(j)])
          orthogonal = false;
    if (orthogonal) {
      std::array<Vec3, 3> u{};
      std::vector<int> zero;
      for (int i = 0; i < 3; ++i) {
        if (len[std::size_t(i)] > 0)
          u[std::size_t(i)] = scale(axes[std::size_t(i)], 1 / len[std::size_t(i)]);
        else
          zero.push_back(i);
      }
      if (zero.size() == 1) {
        const int z = zero[0];
        u[std::size_t(z)] = cross(u[std::size_t((z + 1) % 3)], u[std::size_t((z + 2) % 3)]);
      } else if (zero.size() >= 2) {
        if (zero.size() == 3) return norm(d);
        const int nz = 3 - zero[0] - zero[1];
        // Segment: distance from the line and along it.
        const double t = dot(d, u[std::size_t(nz)]);
        const Vec3 perp = sub(d, scale(u[std::size_t(nz)], t));
        return std::max(std::abs(t) - len[std::size_t(nz)], norm(perp));
      }
      double worst = -std::numeric_limits<double>::max();
      for (int i = 0; i < 3; ++i) worst = std::max(worst, std::abs(dot(d, u[std::size_t(i)])) - len[std::size_t(i)]);
      return worst;
    }
    // Skewed box: coefficients through the inverse of the axis matrix.
    const Vec3 c0 = cross(axes[1], axes[2]);
    const double det = dot(axes[0], c0);
    if (std::abs(det) < 1e-300) return norm(d);
    const std::array<Vec3, 3> inv{scale(c0, 1 / det), scale(cross(axes[2], axes[0]), 1 / det),
                                  scale(cross(axes[0], axes[1]), 1 / det)};
    double worst = -std::numeric_limits<double>::max();
    for (int i = 0; i < 3; ++i) worst = std::max(worst, (std::abs(dot(inv[std::size_t(i)], d)) - 1) * len[std::size_t(i)]);
    return worst;
  }

  /// Points on the volume's hull used to test that it lies inside another volume (exact
  /// for boxes; spheres and regions are sampled).
  std::vector<Vec3> samples() const {
    std::vector<Vec3> pts;
    if (kind == Box) {
      for (int i = 0; i < 8; ++i) {
        Vec3 p = center;
        for (int a = 0; a < 3; ++a) p = add(p, scale(axes[std::size_t(a)], (i >> a) & 1 ? 1.0 : -1.0));
        pts.push_back(p);
      }
    } else if (kind == Sphere) {
      const double k = radius / std::sqrt(3.0);
      for (int a = 0; a < 3; ++a)
        for (double s : {-1.0, 1.0}) {
          Vec3 p = center;
          p[std::size_t(a)] += s * radius;
          pts.push_back(p);
        }
      for (int i = 0; i < 8; ++i)
        pts.push_back({center[0] + ((i & 1) ? k : -k), center[1] + ((i & 2) ? k : -k), center[2] + ((i & 4) ? k : -k)});
    } else {
      double e = region[2];
      if (e < region[0]) e += 2 * M_PI;
      for (double lon : {region[0], (region[0] + e) / 2, e})
        for (double lat : {region[1], (region[1] + region[3]) / 2, region[3]})
          for (double h : {region[4], region[5]}) pts.push_back(geodeticToEcef(lon, lat, h));
    }
    return pts;
  }
};

bool isNumberArray(const json& j, std::size_t n) {
  if (!j.is_array() || j.size() != n) return false;
  for (const auto& v : j)
    if (!v.is_number() || !std::isfinite(v.get<double>())) return false;
  return true;
}

/// A GLB being decoded: its glTF JSON and its BIN chunk (which `data` of decodeGltf holds).
struct GltfDoc {
  GlbView glb;
  ojson gltf;

  /// gltf[name] when it is an array, else an empty array.
  const ojson& arr(const char* name) const {
    static const ojson empty = ojson::array();
    return gltf.contains(name) && gltf[name].is_array() ? gltf[name] : empty;
  }

  /// The bytes of bufferView `v`, which must lie inside buffer 0 (the BIN chunk).
  bool viewBytes(std::size_t v, const std::uint8_t*& p, std::size_t& n) const {
    const ojson& views = arr("bufferViews");
    const ojson& buffers = arr("buffers");
    if (v >= views.size() || !views[v].is_object()) return false;
    const auto& bv = views[v];
    const std::size_t buf = bv.value("buffer", std::size_t(~0ull));
    const std::size_t off = bv.value("byteOffset", std::size_t(0));
    const std::size_t len = bv.value("byteLength", std::size_t(0));
    if (buf != 0 || buffers.empty() || off + len > buffers[0]["byteLength"].get<std::size_t>() || off + len < off) return false;
    p = glb.bin + off;
    n = len;
    return true;
  }

  /// Reads an accessor as doubles (normalized integers dequantized), or fails.
  bool readAccessor(std::size_t a, std::vector<double>& out, int& comps) const {
    const ojson& accessors = arr("accessors");
    const ojson& views = arr("bufferViews");
    if (a >= accessors.size() || !accessors[a].is_object()) return false;
    const auto& acc = accessors[a];
    static const std::map<std::string, int> kComps{{"SCALAR", 1}, {"VEC2", 2}, {"VEC3", 3}, {"VEC4", 4}};
    const std::string type = acc.value("type", "");
    if (!kComps.count(type)) return false;
    comps = kComps.at(type);
    const int ct = acc.value("componentType", 0);
    const std::size_t csize = ct == 5126 || ct == 5125 ? 4 : ct == 5122 || ct == 5123 ? 2 : ct == 5120 || ct == 5121 ? 1 : 0;
    if (!csize) return false;
    const std::size_t count = acc.value("count", std::size_t(0));
    const bool normalized = acc.value("normalized", false);
    out.assign(count * std::size_t(comps), 0.0);
    if (acc.contains("sparse")) return false;
    if (!acc.contains("bufferView")) return true;  // all zeros
    const std::uint8_t* p = nullptr;
    std::size_t n = 0;
    if (!viewBytes(acc["bufferView"].get<std::size_t>(), p, n)) return false;
    const std::size_t off = acc.value("byteOffset", std::size_t(0));
    const std::size_t stride = views[acc["bufferView"].get<std::size_t>()].value("byteStride", csize * std::size_t(comps));
    if (count && off + stride * (count - 1) + csize * std::size_t(comps) > n) return false;
    for (std::size_t i = 0; i < count; ++i)
      for (std::size_t c = 0; c < std::size_t(comps); ++c) {
        const std::uint8_t* q = p + off + stride * i + csize * c;
        double v = 0;
        switch (ct) {
          case 5126: { float f; std::memcpy(&f, q, 4); v = f; break; }
          case 5125: { std::uint32_t u; std::memcpy(&u, q, 4); v = u; break; }
          case 5123: { std::uint16_t u; std::memcpy(&u, q, 2); v = normalized ? u / 65535.0 : u; break; }
          case 5122: { std::int16_t s; std::memcpy(&s, q, 2); v = normalized ? std::max(s / 32767.0, -1.0) : s; break; }
          case 5121: v = normalized ? q[0] / 255.0 : q[0]; break;
          case 5120: { const auto s = std::int8_t(q[0]); v = normalized ? std::max(s / 127.0, -1.0) : s; break; }
        }
        out[i * std::size_t(comps) + c] = v;
      }
    return true;
  }
};

/// The Draco-decoded twin of a GLB being built: its glTF JSON (a copy of the source's, Draco
/// primitives rewritten), a new BIN and its bufferViews.
struct TwinGlb {
  ojson json;
  std::vector<std::uint8_t> bin;
  ojson views = ojson::array();

  /// Appends `n` bytes (4-aligned) as a new bufferView; returns its index.
  std::size_t appendView(const void* src, std::size_t n, int target) {
    bin.resize((bin.size() + 3) & ~std::size_t(3), 0);
    ojson v{{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", n}};
    if (target) v["target"] = target;
    const auto* s = static_cast<const std::uint8_t*>(src);
    bin.insert(bin.end(), s, s + n);
    views.push_back(v);
    return views.size() - 1;
  }
};

/// A glTF node's local matrix: `matrix`, else translation * rotation * scale.
Mat4 nodeMatrix(const ojson& node) {
  Mat4 local = kIdentity;
  if (node.contains("matrix") && isNumberArray(node["matrix"], 16)) {
    for (std::size_t i = 0; i < 16; ++i) local[i] = node["matrix"][i].get<double>();
    return local;
  }
  Vec3 t{0, 0, 0}, s{1, 1, 1};
  std::array<double, 4> q{0, 0, 0, 1};
  if (node.contains("translation") && isNumberArray(node["translation"], 3))
    for (std::size_t i = 0; i < 3; ++i) t[i] = node["translation"][i].get<double>();
  if (node.contains("scale") && isNumberArray(node["scale"], 3))
    for (std::size_t i = 0; i < 3; ++i) s[i] = node["scale"][i].get<double>();
  if (node.contains("rotation") && isNumberArray(node["rotation"], 4))
    for (std::size_t i = 0; i < 4; ++i) q[i] = node["rotation"][i].get<double>();
  const double x = q[0], y = q[1], z = q[2], w = q[3];
  return {(1 - 2 * (y * y + z * z)) * s[0], 2 * (x * y + z * w) * s[0], 2 * (x * z - y * w) * s[0], 0,
          2 * (x * y - z * w) * s[1], (1 - 2 * (x * x + z * z)) * s[1], 2 * (y * z + x * w) * s[1], 0,
          2 * (x * z + y * w) * s[2], 2 * (y * z - x * w) * s[2], (1 - 2 * (x * x + y * y)) * s[2], 0,
          t[0], t[1], t[2], 1};
}

/// The state of one decodeGltf scene walk.
struct SceneWalk {
  const GltfDoc& doc;
  const Mat4& contentToTile;
  const std::string& file;
  std::vector<Vec3>& points;
  std::size_t& triangles;
  TwinGlb* twin;                      ///< null: no twin is built
  std::set<std::size_t>& dracoViews;  ///< bufferViews holding Draco streams
  std::map<std::size_t, bool> meshDone{};  ///< twin: each mesh's primitives rewritten once
  bool ok = true;
};

struct Checker {
  const TilesetCheckOptions& options;
  TilesetCheckReport& report;
  fs::path rootDir;             ///< folder of the top tileset (decoded twins mirror paths from here)
  std::set<std::string> openTilesets;  ///< external tilesets being checked (cycle guard)
  /// glTF up axis to 3D Tiles Z-up for the tileset being checked: Y-up per the spec; the
  /// pre-1.0 `asset.gltfUpAxis` ("X", "Y", "Z") that older writers emit is honoured.
  Mat4 gltfToZUp = kYUpToZUp;
  // loadTileMeshes: tile/content callbacks; while meshSink is set, decodePrimitive appends there.
  const std::function<void(const TileVisit&)>* onTile = nullptr;
  const std::function<void(TileContentMesh&&)>* onContent = nullptr;
  bool withoutRootTransform = false;
  std::vector<std::size_t> tileStack{};
  std::size_t contentTile = 0;
  TileContentMesh* meshSink = nullptr;
  std::size_t contentEntries = 0;  ///< content objects met (uri or not, external tilesets included)

  void error(const std::string& file, const std::string& msg) { report.diagnostics.error(file, msg); }
  void warning(const std::string& file, const std::string& msg) { report.diagnostics.warning(file, msg); }

  std::optional<Volume> parseVolume(const json& bv, const Mat4& world, const std::string& file,
                                    const std::string& where) {
    if (!bv.is_object()) {
      error(file, where + ": boundingVolume must be an object");
      return std::nullopt;
    }
    Volume v;
    if (bv.contains("box")) {
      const json& b = bv["box"];
      if (!isNumberArray(b, 12)) {
        error(file, where + ": boundingVolume.box must be an array of 12 finite numbers");
        return std::nullopt;
      }
      v.kind = Volume::Box;
      v.center = apply(world, {b[0].get<double>(), b[1].get<double>(), b[2].get<double>()});
      for (int a = 0; a < 3; ++a)
        v.axes[std::size_t(a)] = applyLinear(world, {b[std::size_t(3 + 3 * a)].get<double>(), b[std::size_t(4 + 3 * a)].get<double>(),
                                                      b[std::size_t(5 + 3 * a)].get<double>()});
      return v;
    }
    if (bv.contains("region")) {
      const json& r = bv["region"];
      if (!isNumberArray(r, 6)) {
        error(file, where + ": boundingVolume.region must be an array of 6 finite numbers");
        return std::nullopt;
      }
      v.kind = Volume::Region;
      for (std::size_t i = 0; i < 6; ++i) v.region[i] = r[i].get<double>();
      const auto& g = v.region;
      if (g[0] < -M_PI || g[0] > M_PI || g[2] < -M_PI || g[2] > M_PI)
        error(file, where + ": region west/east must be in [-pi, pi] radians");
      if (g[1] < -M_PI / 2 || g[1] > M_PI / 2 || g[3] < -M_PI / 2 || g[3] > M_PI / 2)
        error(file, where + ": region south/north must be in [-pi/2, pi/2] radians");
      if (g[1] > g[3]) error(file, where + ": region south is greater than north");
      if (g[4] > g[5]) error(file, where + ": region minimum height is greater than maximum height");
      return v;
    }
    if (bv.contains("sphere")) {
      const json& s = bv["sphere"];
      if (!isNumberArray(s, 4)) {
        error(file, where + ": boundingVolume.sphere must be an array of 4 finite numbers");
        return std::nullopt;
      }
      if (s[3].get<double>() < 0) {
        error(file, where + ": boundingVolume.sphere radius is negative");
        return std::nullopt;
      }
      v.kind = Volume::Sphere;
      v.center = apply(world, {s[0].get<double>(), s[1].get<double>(), s[2].get<double>()});
      double sc = 0;
      for (int a = 0; a < 3; ++a) sc = std::max(sc, norm(applyLinear(world, {a == 0 ? 1.0 : 0, a == 1 ? 1.0 : 0, a == 2 ? 1.0 : 0})));
      v.radius = s[3].get<double>() * sc;
      return v;
    }
    error(file, where + ": boundingVolume has none of box, region, sphere");
    return std::nullopt;
  }

  void checkInside(const Volume& inner, const Volume& outer, const std::string& file, const std::string& what) {
    double worst = 0;
    for (const auto& p : inner.samples()) worst = std::max(worst, outer.outside(p));
    if (worst > options.boundsTolerance)
      error(file, what + " (sticks out by " + std::to_string(worst) + " m)");
  }

  static std::optional<fs::path> resolveUri(const fs::path& base, const std::string& uri) {
    if (uri.find("://") != std::string::npos || uri.rfind("data:", 0) == 0) return std::nullopt;
    std::string decoded;
    for (std::size_t i = 0; i < uri.size(); ++i) {
      if (uri[i] == '%' && i + 2 < uri.size()) {
        decoded.push_back(char(std::stoi(uri.substr(i + 1, 2), nullptr, 16)));
        i += 2;
      } else if (uri[i] == '?' || uri[i] == '#') {
        break;
      } else {
        decoded.push_back(uri[i]);
      }
    }
    return (base / decoded).lexically_normal();
  }

  // ---- glTF content -------------------------------------------------------------------------

  /// World-frame (tile frame) vertices of a glTF, and triangle count. `twin`, when non-null,
  /// receives an uncompressed copy of the GLB.
  bool decodeGltf(const std::uint8_t* data, std::size_t size, const Mat4& contentToTile, const std::string& file,
                  std::vector<Vec3>& points, std::size_t& triangles, std::vector<std::uint8_t>* twin) {
    GltfDoc doc;
    if (!parseGltf(data, size, file, doc)) return false;
    TwinGlb tw;
    if (twin) tw.json = doc.gltf;
    std::set<std::size_t> dracoViews;
    const bool ok = decodeScene(doc, contentToTile, file, points, triangles, twin ? &tw : nullptr, dracoViews);
    if (!ok || !twin) return ok;
    return finishTwin(doc, file, dracoViews, tw, *twin);
  }

  /// Parses a GLB and checks what decoding needs of its glTF: asset.version "2.0",
  /// extensionsRequired within extensionsUsed (reported, not fatal), buffers. False (diagnosed)
  /// when the content cannot be decoded.
  bool parseGltf(const std::uint8_t* data, std::size_t size, const std::string& file, GltfDoc& doc) {
    std::string err;
    if (!parseGlb(data, size, doc.glb, err)) {
      error(file, err);
      return false;
    }
    try {
      doc.gltf = ojson::parse(doc.glb.json);
    } catch (const std::exception& e) {
      error(file, std::string("glTF JSON does not parse: ") + e.what());
      return false;
    }
    ojson& gltf = doc.gltf;
    if (!gltf.is_object() || !gltf.contains("asset") || !gltf["asset"].is_object() ||
        !gltf["asset"].contains("version") || gltf["asset"]["version"] != "2.0") {
      error(file, "glTF asset.version must be \"2.0\"");
      return false;
    }
    std::set<std::string> used;
    for (const auto& e : doc.arr("extensionsUsed"))
      if (e.is_string()) used.insert(e.get<std::string>());
    for (const auto& e : doc.arr("extensionsRequired"))
      if (!e.is_string() || !used.count(e.get<std::string>()))
        error(file, "glTF extensionsRequired entry " + e.dump() + " is not in extensionsUsed");
    return checkBuffers(doc, file);
  }

  /// Buffers: only the GLB BIN chunk (buffer 0 without uri) is supported here.
  bool checkBuffers(const GltfDoc& doc, const std::string& file) {
    const ojson& buffers = doc.arr("buffers");
    for (std::size_t i = 0; i < buffers.size(); ++i) {
      const auto& b = buffers[i];
      if (!b.is_object() || !b.contains("byteLength") || !b["byteLength"].is_number_unsigned()) {
        error(file, "glTF buffers[" + std::to_string(i) + "] has no valid byteLength");
        return false;
      }
      if (i == 0 && !b.contains("uri")) {
        const std::size_t len = b["byteLength"].get<std::size_t>();
        if (!doc.glb.bin || len > doc.glb.binSize) {
          error(file, "glTF buffers[0].byteLength " + std::to_string(len) + " exceeds the GLB BIN chunk (" +
                          std::to_string(doc.glb.binSize) + " bytes)");
          return false;
        }
        if (doc.glb.binSize - len > 3) warning(file, "GLB BIN chunk has more than 3 bytes of padding");
      } else {
        error(file, "glTF buffers[" + std::to_string(i) + "]: external or data-URI buffers are not supported by the checker");
        return false;
      }
    }
    return true;
  }

  /// Walks the default scene's node tree and decodes every mesh's primitives (node transforms,
  /// then `contentToTile`) into `points` and `triangles`; with a twin, rewrites each mesh's
  /// Draco primitives into it once. `dracoViews` receives the bufferViews of Draco streams.
  /// False when a node, mesh or primitive is unusable (diagnosed).
  bool decodeScene(const GltfDoc& doc, const Mat4& contentToTile, const std::string& file, std::vector<Vec3>& points,
                   std::size_t& triangles, TwinGlb* twin, std::set<std::size_t>& dracoViews) {
    std::vector<std::size_t> rootNodes;
    const ojson& scenes = doc.arr("scenes");
    const std::size_t sceneIndex = doc.gltf.value("scene", std::size_t(0));
    if (sceneIndex < scenes.size() && scenes[sceneIndex].contains("nodes"))
      for (const auto& n : scenes[sceneIndex]["nodes"]) rootNodes.push_back(n.get<std::size_t>());
    else if (!scenes.empty())
      error(file, "glTF scene index out of range");
    SceneWalk walk{doc, contentToTile, file, points, triangles, twin, dracoViews};
    for (auto n : rootNodes) visitNode(walk, n, kIdentity, 0);
    return walk.ok;
  }

  /// One node of decodeScene's walk, then its children.
  void visitNode(SceneWalk& w, std::size_t ni, const Mat4& parent, int depth) {
    const ojson& nodes = w.doc.arr("nodes");
    const ojson& meshes = w.doc.arr("meshes");
    if (ni >= nodes.size() || depth > 64) {
      error(w.file, "glTF node index " + std::to_string(ni) + " out of range (or a node cycle)");
      w.ok = false;
      return;
    }
    const auto& node = nodes[ni];
    const Mat4 world = mul(parent, nodeMatrix(node));
    if (node.contains("mesh")) {
      const std::size_t mi = node["mesh"].get<std::size_t>();
      if (mi >= meshes.size() || !meshes[mi].contains("primitives")) {
        error(w.file, "glTF mesh index " + std::to_string(mi) + " out of range");
        w.ok = false;
      } else {
        const Mat4 toTile = mul(w.contentToTile, world);
        const auto& prims = meshes[mi]["primitives"];
        auto viewBytes = [&](std::size_t v, const std::uint8_t*& p, std::size_t& n) { return w.doc.viewBytes(v, p, n); };
        auto readAccessor = [&](std::size_t a, std::vector<double>& out, int& comps) {
          return w.doc.readAccessor(a, out, comps);
        };
        auto appendView = [&](const void* src, std::size_t n, int target) { return w.twin->appendView(src, n, target); };
        for (std::size_t pi = 0; pi < prims.size(); ++pi)
          if (!decodePrimitive(prims[pi], mi, pi, toTile, w.file, w.doc.arr("accessors"), viewBytes, readAccessor, w.points,
                               w.triangles, w.twin && !w.meshDone[mi] ? &w.twin->json : nullptr, appendView,
                               w.dracoViews))
            w.ok = false;
        w.meshDone[mi] = true;
      }
    }
    if (node.contains("children"))
      for (const auto& c : node["children"]) visitNode(w, c.get<std::size_t>(), world, depth + 1);
  }

  /// Finishes the twin: copies the bufferViews that are not Draco streams, remaps references to
  /// them, drops the Draco extension, and writes the GLB to `out`. False (diagnosed) when a
  /// bufferView lies outside its buffer.
  bool finishTwin(const GltfDoc& doc, const std::string& file, const std::set<std::size_t>& dracoViews, TwinGlb& tw,
                  std::vector<std::uint8_t>& out) {
    const ojson& views = doc.arr("bufferViews");
    std::map<std::size_t, std::size_t> viewRemap;
    for (std::size_t v = 0; v < views.size(); ++v) {
      if (dracoViews.count(v)) continue;
      const std::uint8_t* p = nullptr;
      std::size_t n = 0;
      if (!doc.viewBytes(v, p, n)) {
        error(file, "glTF bufferViews[" + std::to_string(v) + "] lies outside its buffer");
        return false;
      }
      // Keep the original view's stride/target.
      const std::size_t nv = tw.appendView(p, n, 0);
      for (const char* k : {"byteStride", "target", "name"})
        if (views[v].contains(k)) tw.views[nv][k] = views[v][k];
      viewRemap[v] = nv;
    }
    ojson& twinJson = tw.json;
    auto remap = [&](ojson& obj) {
      if (obj.contains("bufferView") && !obj.contains("__decoded")) {
        const std::size_t v = obj["bufferView"].get<std::size_t>();
        if (viewRemap.count(v)) obj["bufferView"] = viewRemap[v];
      }
      obj.erase("__decoded");
    };
    if (twinJson.contains("accessors"))
      for (auto& a : twinJson["accessors"]) remap(a);
    if (twinJson.contains("images"))
      for (auto& im : twinJson["images"]) remap(im);
    for (const char* key : {"extensionsUsed", "extensionsRequired"}) {
      if (!twinJson.contains(key)) continue;
      ojson kept = ojson::array();
      for (const auto& e : twinJson[key])
        if (e != "KHR_draco_mesh_compression") kept.push_back(e);
      if (kept.empty())
        twinJson.erase(key);
      else
        twinJson[key] = kept;
    }
    tw.bin.resize((tw.bin.size() + 3) & ~std::size_t(3), 0);
    twinJson["bufferViews"] = tw.views;
    twinJson["buffers"] = ojson::array({{{"byteLength", tw.bin.size()}}});
    out = writeGlb(twinJson.dump(), tw.bin);
    return true;
  }

  template <class ViewBytes, class ReadAccessor, class AppendView>
  bool decodePrimitive(const ojson& prim, std::size_t mi, std::size_t pi, const Mat4& toTile, const std::string& file,
                       const ojson& accessors, ViewBytes& viewBytes, ReadAccessor& readAccessor,
                       std::vector<Vec3>& points, std::size_t& triangles, ojson* twinJson, AppendView& appendView,
                       std::set<std::size_t>& dracoViews) {
    const std::string where = "meshes[" + std::to_string(mi) + "].primitives[" + std::to_string(pi) + "]";
    if (!prim.contains("attributes") || !prim["attributes"].contains("POSITION")) {
      warning(file, where + " has no POSITION attribute");
      return true;
    }
    const int mode = prim.value("mode", 4);
    const std::size_t posAcc = prim["attributes"]["POSITION"].get<std::size_t>();
    if (posAcc >= accessors.size()) {
      error(file, where + ": POSITION accessor out of range");
      return false;
    }
    const auto& pa = accessors[posAcc];
    if (!pa.contains("min") || !pa.contains("max") || !isNumberArray(pa["min"], 3) || !isNumberArray(pa["max"], 3))
      error(file, where + ": POSITION accessor must have min and max of 3 numbers");
    std::vector<double> pos;
    std::size_t indexCount = 0;
    bool indexed = prim.contains("indices");
    std::vector<std::uint32_t> sinkIndices;  // meshSink only

    if (prim.contains("extensions") && prim["extensions"].contains("KHR_draco_mesh_compression")) {
      const auto& ext = prim["extensions"]["KHR_draco_mesh_compression"];
      const std::size_t view = ext.value("bufferView", std::size_t(~0ull));
      const std::uint8_t* p = nullptr;
      std::size_t n = 0;
      if (!viewBytes(view, p, n)) {
        error(file, where + ": KHR_draco_mesh_compression bufferView missing or outside its buffer");
        return false;
      }
      dracoViews.insert(view);
      draco::DecoderBuffer in;
      in.Init(reinterpret_cast<const char*>(p), n);
      draco::Decoder decoder;
      auto result = decoder.DecodeMeshFromBuffer(&in);
      if (!result.ok()) {
        error(file, where + ": Draco stream does not decode: " + result.status().error_msg());
        return false;
      }
      const std::unique_ptr<draco::Mesh> dm = std::move(result).value();
      const std::size_t np = dm->num_points();
      if (!ext.contains("attributes") || !ext["attributes"].contains("POSITION")) {
        error(file, where + ": KHR_draco_mesh_compression has no POSITION attribute id");
        return false;
      }
      // Every attribute named in the extension must exist and agree with its accessor's count.
      std::map<std::string, std::vector<float>> decodedAttrs;
      for (auto it = ext["attributes"].begin(); it != ext["attributes"].end(); ++it) {
        const draco::PointAttribute* att = dm->GetAttributeByUniqueId(it.value().get<std::uint32_t>());
        if (!att) {
          error(file, where + ": Draco stream has no attribute with id " + it.value().dump() + " (" + it.key() + ")");
          return false;
        }
        if (!prim["attributes"].contains(it.key())) {
          error(file, where + ": Draco attribute " + it.key() + " is not in the primitive's attributes");
          return false;
        }
        const std::size_t acc = prim["attributes"][it.key()].get<std::size_t>();
        if (acc >= accessors.size() || accessors[acc].value("count", std::size_t(0)) != np) {
          error(file, where + ": accessor count of " + it.key() + " differs from the Draco point count " + std::to_string(np));
          return false;
        }
        const int comps = att->num_components();
        std::vector<float> vals(np * std::size_t(comps));
        for (std::uint32_t i = 0; i < np; ++i)
          att->ConvertValue<float>(att->mapped_index(draco::PointIndex(i)), std::int8_t(comps), &vals[std::size_t(i) * std::size_t(comps)]);
        decodedAttrs[it.key()] = std::move(vals);
        if (it.key() == "POSITION" && comps != 3) {
          error(file, where + ": Draco POSITION does not have 3 components");
          return false;
        }
      }
      const auto& dpos = decodedAttrs["POSITION"];
      pos.assign(dpos.begin(), dpos.end());
      indexCount = std::size_t(dm->num_faces()) * 3;
      if (meshSink) {
        // The quantization grid is kept only when the decoder skips the dequantization.
        draco::DecoderBuffer qin;
        qin.Init(reinterpret_cast<const char*>(p), n);
        draco::Decoder qdecoder;
        qdecoder.SetSkipAttributeTransform(draco::GeometryAttribute::POSITION);
        auto qresult = qdecoder.DecodeMeshFromBuffer(&qin);
        const std::unique_ptr<draco::Mesh> qm = qresult.ok() ? std::move(qresult).value() : nullptr;
        const draco::PointAttribute* patt =
            qm ? qm->GetAttributeByUniqueId(ext["attributes"]["POSITION"].get<std::uint32_t>()) : nullptr;
        draco::AttributeQuantizationTransform qt;
        if (patt && qt.InitFromAttribute(*patt) && qt.quantization_bits() > 0) {
          const double step = double(qt.range()) / double((1u << qt.quantization_bits()) - 1u);
          meshSink->positionStep = std::max(meshSink->positionStep, step * norm(applyLinear(toTile, {1, 0, 0})));
        }
        sinkIndices.reserve(indexCount);
        for (std::uint32_t f = 0; f < dm->num_faces(); ++f)
          for (int k = 0; k < 3; ++k) sinkIndices.push_back(dm->face(draco::FaceIndex(f))[k].value());
      }
      if (!indexed) {
        error(file, where + ": a Draco primitive must have an indices accessor");
        return false;
      }
      const std::size_t ia = prim["indices"].get<std::size_t>();
      if (ia >= accessors.size() || accessors[ia].value("count", std::size_t(0)) != indexCount) {
        error(file, where + ": indices accessor count differs from the Draco face count x 3 (" + std::to_string(indexCount) + ")");
        return false;
      }
      if (twinJson) {
        ojson& tprim = (*twinJson)["meshes"][mi]["primitives"][pi];
        for (auto& [name, vals] : decodedAttrs) {
          ojson& a = (*twinJson)["accessors"][prim["attributes"][name].template get<std::size_t>()];
          a["bufferView"] = appendView(vals.data(), vals.size() * sizeof(float), 34962);
          a["byteOffset"] = 0;
          a["componentType"] = 5126;
          a.erase("normalized");
          a["__decoded"] = true;
        }
        ojson& ia2 = (*twinJson)["accessors"][ia];
        const int ct = ia2.value("componentType", 5125);
        std::vector<std::uint8_t> packed;
        for (std::uint32_t f = 0; f < dm->num_faces(); ++f)
          for (int k = 0; k < 3; ++k) {
            const std::uint32_t v = dm->face(draco::FaceIndex(f))[k].value();
            const std::size_t bytes = ct == 5121 ? 1 : ct == 5123 ? 2 : 4;
            for (std::size_t b = 0; b < bytes; ++b) packed.push_back(std::uint8_t((v >> (8 * b)) & 0xFF));
          }
        ia2["bufferView"] = appendView(packed.data(), packed.size(), 34963);
        ia2["byteOffset"] = 0;
        ia2["__decoded"] = true;
        tprim["extensions"].erase("KHR_draco_mesh_compression");
        if (tprim["extensions"].empty()) tprim.erase("extensions");
      }
    } else {
      int comps = 0;
      if (!readAccessor(posAcc, pos, comps) || comps != 3) {
        error(file, where + ": POSITION accessor cannot be read (bad bufferView, type or bounds)");
        return false;
      }
      if (indexed) {
        std::vector<double> idx;
        int ic = 0;
        if (!readAccessor(prim["indices"].get<std::size_t>(), idx, ic) || ic != 1) {
          error(file, where + ": indices accessor cannot be read");
          return false;
        }
        indexCount = idx.size();
        for (double v : idx)
          if (v >= double(pos.size() / 3)) {
            error(file, where + ": index " + std::to_string(std::uint64_t(v)) + " out of range");
            return false;
          }
        if (meshSink)
          for (double v : idx) sinkIndices.push_back(std::uint32_t(v));
      }
    }
    const std::size_t nv = pos.size() / 3;
    if (!indexed) indexCount = nv;
    if (mode == 4)
      triangles += indexCount / 3;
    else if ((mode == 5 || mode == 6) && indexCount >= 3)
      triangles += indexCount - 2;

    // Declared min/max must hold the data (exactly, up to float printing).
    if (pa.contains("min") && isNumberArray(pa["min"], 3) && isNumberArray(pa["max"], 3)) {
      for (std::size_t c = 0; c < 3; ++c) {
        double lo = std::numeric_limits<double>::max(), hi = std::numeric_limits<double>::lowest();
        for (std::size_t i = 0; i < nv; ++i) {
          lo = std::min(lo, pos[3 * i + c]);
          hi = std::max(hi, pos[3 * i + c]);
        }
        const double dmin = pa["min"][c].get<double>(), dmax = pa["max"][c].get<double>();
        const double tol = 1e-6 * std::max({1.0, std::abs(dmin), std::abs(dmax)});
        if (nv && (std::abs(lo - dmin) > tol || std::abs(hi - dmax) > tol)) {
          error(file, where + ": POSITION min/max [" + std::to_string(dmin) + ", " + std::to_string(dmax) +
                          "] on axis " + std::to_string(c) + " differ from the data [" + std::to_string(lo) + ", " +
                          std::to_string(hi) + "]");
          break;
        }
      }
    }
    for (std::size_t i = 0; i < nv; ++i) points.push_back(apply(toTile, {pos[3 * i], pos[3 * i + 1], pos[3 * i + 2]}));
    if (meshSink && mode == 4) {
      if (!indexed)
        for (std::size_t i = 0; i < nv; ++i) sinkIndices.push_back(std::uint32_t(i));
      Mesh& m = meshSink->mesh;
      const auto base = std::uint32_t(m.vertexCount());
      for (std::size_t i = points.size() - nv; i < points.size(); ++i) m.positions.insert(m.positions.end(), points[i].begin(), points[i].end());
      for (std::size_t i = 0; i + 2 < sinkIndices.size(); i += 3) {
        if (sinkIndices[i] >= nv || sinkIndices[i + 1] >= nv || sinkIndices[i + 2] >= nv) continue;
        for (std::size_t k = 0; k < 3; ++k) m.indices.push_back(base + sinkIndices[i + k]);
        m.faceTexture.push_back(kNoTexture);
      }
    }
    return true;
  }

  // ---- content files ------------------------------------------------------------------------

  void checkContentFile(const fs::path& path, const Mat4& tileWorld, const Volume* tileVolume,
                        const Volume* contentVolume, const std::string& label) {
    std::ifstream in(path, std::ios::binary);
    std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::string file = path.string();
    if (bytes.size() < 4) {
      error(file, "content file is empty or shorter than 4 bytes");
      return;
    }
    ++report.contents;
    Mat4 contentToTile = mul(tileWorld, gltfToZUp);
    const std::uint8_t* glbData = bytes.data();
    std::size_t glbSize = bytes.size();
    if (std::memcmp(bytes.data(), "b3dm", 4) == 0) {
      B3dmView b3dm;
      std::string err, warn;
      if (!parseB3dm(bytes.data(), bytes.size(), b3dm, err, warn)) {
        error(file, err);
        return;
      }
      if (!warn.empty()) warning(file, warn);
      try {
        const json ft = json::parse(b3dm.featureTableJson);
        if (!ft.contains("BATCH_LENGTH") || !ft["BATCH_LENGTH"].is_number_unsigned())
          error(file, "b3dm feature table has no BATCH_LENGTH");
        if (ft.contains("RTC_CENTER")) {
          if (!isNumberArray(ft["RTC_CENTER"], 3)) {
            error(file, "b3dm RTC_CENTER must be 3 numbers");
          } else {
            Mat4 rtc = kIdentity;
            for (std::size_t i = 0; i < 3; ++i) rtc[12 + i] = ft["RTC_CENTER"][i].get<double>();
            contentToTile = mul(mul(tileWorld, rtc), gltfToZUp);
          }
        }
      } catch (const std::exception& e) {
        error(file, std::string("b3dm feature table JSON does not parse: ") + e.what());
        return;
      }
      glbData = bytes.data() + b3dm.glbOffset;
      glbSize = b3dm.glbSize;
    } else if (std::memcmp(bytes.data(), "glTF", 4) != 0) {
      warning(file, "content is neither glb nor b3dm; not checked");
      return;
    }
    if (!options.decodeContent) {
      GlbView glb;
      std::string err;
      if (!parseGlb(glbData, glbSize, glb, err)) error(file, err);
      return;
    }
    std::vector<Vec3> points;
    std::size_t triangles = 0;
    std::vector<std::uint8_t> twin;
    const bool wantTwin = !options.writeDecodedTo.empty();
    TileContentMesh sink;
    sink.tile = contentTile;
    sink.file = file;
    if (onContent) meshSink = &sink;
    const bool decoded = decodeGltf(glbData, glbSize, contentToTile, file, points, triangles, wantTwin ? &twin : nullptr);
    meshSink = nullptr;
    if (!decoded) return;
    if (onContent && *onContent) (*onContent)(std::move(sink));
    report.triangles += triangles;
    auto testPoints = [&](const Volume& v, const std::string& what) {
      std::size_t bad = 0;
      double worst = 0;
      for (const auto& p : points) {
        const double d = v.outside(p);
        if (d > options.boundsTolerance) {
          ++bad;
          worst = std::max(worst, d);
        }
      }
      if (bad)
        error(file, std::to_string(bad) + " of " + std::to_string(points.size()) + " vertices lie outside " + what +
                        " of " + label + " (up to " + std::to_string(worst) + " m)");
    };
    if (tileVolume) testPoints(*tileVolume, "the tile bounding volume");
    if (contentVolume) testPoints(*contentVolume, "the content bounding volume");
    if (wantTwin) {
      fs::path rel = path.lexically_relative(rootDir);
      if (rel.empty() || *rel.begin() == "..") rel = path.filename();
      fs::path out = fs::path(options.writeDecodedTo) / rel;
      out.replace_extension(".glb");
      std::error_code ec;
      fs::create_directories(out.parent_path(), ec);
      std::ofstream o(out, std::ios::binary);
      o.write(reinterpret_cast<const char*>(twin.data()), std::streamsize(twin.size()));
      if (!o) error(out.string(), "cannot write the decoded twin");
    }
  }

  // ---- tiles --------------------------------------------------------------------------------

  void checkTile(const json& tile, const Mat4& parentWorld, const Volume* parentVolume, double parentError,
                 bool hasRefine, int depth, const fs::path& baseDir, const std::string& file, const std::string& where) {
    if (!tile.is_object()) {
      error(file, where + " must be an object");
      return;
    }
    ++report.tiles;
    report.depth = std::max(report.depth, depth);
    const std::size_t tileId = report.tiles - 1;
    const std::ptrdiff_t parentId = tileStack.empty() ? -1 : std::ptrdiff_t(tileStack.back());
    Mat4 world = parentWorld;
    if (tile.contains("transform") && !(withoutRootTransform && tileId == 0)) {
      if (!isNumberArray(tile["transform"], 16)) {
        error(file, where + ".transform must be an array of 16 finite numbers");
      } else {
        Mat4 t;
        for (std::size_t i = 0; i < 16; ++i) t[i] = tile["transform"][i].get<double>();
        if (t[3] != 0 || t[7] != 0 || t[11] != 0 || t[15] != 1)
          error(file, where + ".transform is not affine (last row must be 0 0 0 1)");
        world = mul(parentWorld, t);
      }
    }
    std::optional<Volume> volume;
    if (!tile.contains("boundingVolume"))
      error(file, where + ": boundingVolume is required");
    else
      volume = parseVolume(tile["boundingVolume"], world, file, where);
    if (volume && parentVolume)
      checkInside(*volume, *parentVolume, file, where + ".boundingVolume is not inside its parent's bounding volume");

    double geometricError = parentError;
    if (!tile.contains("geometricError") || !tile["geometricError"].is_number() ||
        !std::isfinite(tile["geometricError"].get<double>())) {
      error(file, where + ": geometricError is required and must be a finite number");
    } else {
      geometricError = tile["geometricError"].get<double>();
      if (geometricError < 0) error(file, where + ": geometricError is negative");
      if (geometricError > parentError * (1 + 1e-12) + 1e-12)
        error(file, where + ": geometricError " + std::to_string(geometricError) + " is larger than its parent's " +
                        std::to_string(parentError));
    }
    if (tile.contains("refine")) {
      if (!tile["refine"].is_string() || (tile["refine"] != "REPLACE" && tile["refine"] != "ADD"))
        error(file, where + ": refine must be \"ADD\" or \"REPLACE\"");
      hasRefine = true;
    } else if (!hasRefine) {
      error(file, where + ": refine is required on the root tile");
      hasRefine = true;
    }
    if (tile.contains("viewerRequestVolume")) parseVolume(tile["viewerRequestVolume"], world, file, where + ".viewerRequestVolume");
    if (tile.contains("implicitTiling")) warning(file, where + ": implicitTiling is not checked");

    if (onTile && *onTile) {
      TileVisit visit;
      visit.id = tileId;
      visit.parent = parentId;
      visit.depth = depth;
      visit.geometricError = geometricError;
      visit.where = file + " " + where;
      if (volume && volume->kind == Volume::Box) {
        visit.hasBox = true;
        visit.center = volume->center;
        visit.halfAxes = volume->axes;
      }
      (*onTile)(visit);
    }
    tileStack.push_back(tileId);
    std::vector<std::pair<const json*, std::string>> contents;
    if (tile.contains("content")) contents.push_back({&tile["content"], where + ".content"});
    if (tile.contains("contents")) {
      if (!tile["contents"].is_array())
        error(file, where + ".contents must be an array");
      else
        for (std::size_t i = 0; i < tile["contents"].size(); ++i)
          contents.push_back({&tile["contents"][i], where + ".contents[" + std::to_string(i) + "]"});
    }
    for (const auto& [content, cwhere] : contents) {
      ++contentEntries;
      if (!content->is_object()) {
        error(file, cwhere + " must be an object");
        continue;
      }
      std::string uri;
      if (content->contains("uri") && (*content)["uri"].is_string()) {
        uri = (*content)["uri"].get<std::string>();
      } else if (content->contains("url") && (*content)["url"].is_string()) {
        warning(file, cwhere + ": 'url' is the 3D Tiles 1.0 pre-release name; use 'uri'");
        uri = (*content)["url"].get<std::string>();
      } else {
        error(file, cwhere + ": uri is required and must be a string");
        continue;
      }
      std::optional<Volume> cvol;
      if (content->contains("boundingVolume")) {
        cvol = parseVolume((*content)["boundingVolume"], world, file, cwhere);
        if (cvol && volume)
          checkInside(*cvol, *volume, file, cwhere + ".boundingVolume is not inside the tile's bounding volume");
      }
      const auto path = resolveUri(baseDir, uri);
      if (!path) {
        warning(file, cwhere + ": uri '" + uri + "' is not a relative file; not checked");
        continue;
      }
      if (!fs::is_regular_file(*path)) {
        error(file, cwhere + ": content file '" + uri + "' does not exist");
        continue;
      }
      if (path->extension() == ".json") {
        checkTilesetFile(*path, world, volume ? &*volume : nullptr, geometricError, depth);
        continue;
      }
      contentTile = tileId;
      checkContentFile(*path, world, volume ? &*volume : nullptr, cvol ? &*cvol : nullptr, file + " " + cwhere);
    }

    if (tile.contains("children")) {
      const json& ch = tile["children"];
      if (!ch.is_array() || ch.empty()) {
        error(file, where + ".children must be a non-empty array");
      } else {
        for (std::size_t i = 0; i < ch.size(); ++i)
          checkTile(ch[i], world, volume ? &*volume : nullptr, geometricError, hasRefine, depth + 1, baseDir, file,
                    where + ".children[" + std::to_string(i) + "]");
      }
    }
    tileStack.pop_back();
  }

  void checkTilesetFile(const fs::path& path, const Mat4& world, const Volume* parentVolume, double parentError,
                        int depth) {
    const std::string file = path.string();
    const std::string canonical = fs::weakly_canonical(path).string();
    if (openTilesets.count(canonical)) {
      error(file, "external tileset refers back to itself (a cycle)");
      return;
    }
    std::ifstream in(path);
    if (!in) {
      error(file, "tileset file cannot be opened");
      return;
    }
    json ts;
    try {
      ts = json::parse(in);
    } catch (const std::exception& e) {
      error(file, std::string("tileset JSON does not parse: ") + e.what());
      return;
    }
    if (!ts.is_object()) {
      error(file, "tileset must be a JSON object");
      return;
    }
    openTilesets.insert(canonical);
    if (!ts.contains("asset") || !ts["asset"].is_object() || !ts["asset"].contains("version") ||
        !ts["asset"]["version"].is_string()) {
      error(file, "asset.version is required and must be a string");
    } else if (ts["asset"]["version"] != "1.1" && ts["asset"]["version"] != "1.0") {
      warning(file, "asset.version " + ts["asset"]["version"].dump() + " is neither \"1.0\" nor \"1.1\"");
    }
    if (ts.contains("asset") && ts["asset"].is_object() && ts["asset"].contains("tilesetVersion") &&
        !ts["asset"]["tilesetVersion"].is_string())
      error(file, "asset.tilesetVersion must be a string");
    const Mat4 savedUp = gltfToZUp;
    gltfToZUp = kYUpToZUp;
    if (ts.contains("asset") && ts["asset"].is_object() && ts["asset"].contains("gltfUpAxis")) {
      const json& up = ts["asset"]["gltfUpAxis"];
      warning(file, "asset.gltfUpAxis is not part of 3D Tiles (glTF is Y-up); honoured as " + up.dump());
      if (up == "Z")
        gltfToZUp = kIdentity;
      else if (up == "X")
        gltfToZUp = {0, 0, 1, 0, 0, 1, 0, 0, -1, 0, 0, 0, 0, 0, 0, 1};
      else if (up != "Y")
        error(file, "asset.gltfUpAxis must be \"X\", \"Y\" or \"Z\"");
    }
    double tsError = parentError;
    if (!ts.contains("geometricError") || !ts["geometricError"].is_number() || !std::isfinite(ts["geometricError"].get<double>())) {
      error(file, "geometricError is required and must be a finite number");
    } else {
      tsError = ts["geometricError"].get<double>();
      if (tsError < 0) error(file, "geometricError is negative");
    }
    std::set<std::string> used;
    if (ts.contains("extensionsUsed")) {
      if (!ts["extensionsUsed"].is_array()) error(file, "extensionsUsed must be an array");
      else
        for (const auto& e : ts["extensionsUsed"])
          if (!e.is_string()) error(file, "extensionsUsed entries must be strings");
          else used.insert(e.get<std::string>());
    }
    if (ts.contains("extensionsRequired")) {
      if (!ts["extensionsRequired"].is_array()) error(file, "extensionsRequired must be an array");
      else
        for (const auto& e : ts["extensionsRequired"])
          if (!e.is_string() || !used.count(e.get<std::string>()))
            error(file, "extensionsRequired entry " + e.dump() + " is not in extensionsUsed");
    }
    if (!ts.contains("root")) {
      error(file, "root is required");
    } else {
      // The root tile's error is compared with the tileset's (a viewer would otherwise never
      // need the root); an external tileset's root with the referring tile's.
      const double limit = std::isfinite(parentError) ? parentError : tsError;
      if (ts.contains("geometricError") && ts["root"].is_object() && ts["root"].contains("geometricError") &&
          ts["root"]["geometricError"].is_number() && ts["root"]["geometricError"].get<double>() > tsError)
        warning(file, "root geometricError is larger than the tileset's geometricError");
      checkTile(ts["root"], world, parentVolume, std::isfinite(parentError) ? limit : std::numeric_limits<double>::max(),
                false, depth + 1, path.parent_path(), file, "root");
    }
    openTilesets.erase(canonical);
    gltfToZUp = savedUp;
  }

  // The top tileset, then the rule on the whole: a tileset must show something. One without
  // any content (an empty build's, say) passes every per-tile rule and a viewer shows nothing.
  void checkAll(const fs::path& path) {
    checkTilesetFile(path, kIdentity, nullptr, std::numeric_limits<double>::infinity(), 0);
    if (report.contents > 0 || report.tiles == 0) return;  // no root: reported already
    if (contentEntries == 0)
      error(path.string(), "no tile has content: the tileset's " + std::to_string(report.tiles) +
                               " tile(s) hold no geometry, so a viewer shows nothing");
    else
      error(path.string(), "no content file of the tileset exists: " + std::to_string(report.tiles) +
                               " tile(s), nothing a viewer could show");
  }
};

}  // namespace

TilesetCheckReport checkTileset(const std::string& tilesetPath, const TilesetCheckOptions& options) {
  TilesetCheckReport report;
  Checker checker{options, report, fs::path(tilesetPath).parent_path(), {}};
  checker.checkAll(fs::path(tilesetPath));
  return report;
}

TilesetCheckReport loadTileMeshes(const std::string& tilesetPath, const std::function<void(const TileVisit&)>& onTile,
                                  const std::function<void(TileContentMesh&&)>& onContent, bool withoutRootTransform,
                                  TilesetCheckOptions options) {
  options.decodeContent = true;
  TilesetCheckReport report;
  Checker checker{options, report, fs::path(tilesetPath).parent_path(), {}};
  checker.onTile = &onTile;
  checker.onContent = &onContent;
  checker.withoutRootTransform = withoutRootTransform;
  checker.checkAll(fs::path(tilesetPath));
  return report;
}

}  // namespace citylod

// Test support: meshes written as a 3D Tiles 1.0 tileset of b3dm (or glb) leaves, the way other
// producers write them, to test the 3D Tiles reader and whole builds on such input.
//
// One leaf per mesh: a glTF 2.0 GLB (one primitive per texture and per 65,535 vertices,
// float POSITION and TEXCOORD_0, UNSIGNED_SHORT indices where they fit, else UNSIGNED_INT; one
// PBR material per texture with the image embedded in the binary chunk), wrapped in a
// b3dm whose feature table carries RTC_CENTER (the leaf's box centre in the tile frame) and
// BATCH_LENGTH 0. `integersAsFloats` writes every integer of the glTF JSON as a float
// ("index":0.0, "texCoord":0.0, "componentType":5123.0, ...), as CesiumLab does. tileset.json:
// asset.version "1.0", a root without content (transform optional, e.g. ENU-to-ECEF), one
// child tile per leaf with its box and geometricError 0, refine REPLACE.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/core/mat4.h"
#include "engine/core/mesh.h"
#include "stages/gltf/glb.h"

namespace citylod::test_support {

struct Tiles3dWriteOptions {
  bool integersAsFloats = true;  ///< the CesiumLab quirk: every glTF JSON integer as a float
  bool b3dm = true;              ///< .b3dm leaves (else .glb, without RTC_CENTER: a node translation)
  /// Dataset frame (Z up) to the tileset frame the leaves are written in (kIdentity, or e.g.
  /// (x, y, z) -> (x, z, -y) for a tileset tiled in X-Z with +Y as height, as JPL landform writes).
  Mat4 tilesetFromDataset = kIdentity;
  /// asset.gltfUpAxis: "Y" (glTF default: glTF positions are (x, z, -y) of the tile frame) or "Z"
  /// (glTF positions are tile-frame positions).
  std::string gltfUpAxis = "Y";
  std::optional<Mat4> rootTransform;  ///< the root tile's transform (column-major)
  double rootGeometricError = 50;
  /// A tileset-frame axis (0..2) along which every leaf's box spans the whole set, as JPL
  /// landform's quadtree boxes do along their height axis; -1: tight boxes.
  int fullExtentAxis = -1;
  /// b3dm: positions relative to the leaf's box centre, carried by the feature table's
  /// RTC_CENTER (as most producers write); false: absolute tileset-frame positions as floats.
  bool rtcCenter = true;
};

namespace tiles3d_writer_detail {

inline void floatify(nlohmann::json& j) {
  if (j.is_number_integer())
    j = double(j.get<std::int64_t>());
  else if (j.is_structured())
    for (auto& v : j) floatify(v);
}

inline void put32(std::vector<std::uint8_t>& v, std::uint32_t x) {
  for (int i = 0; i < 4; ++i) v.push_back(std::uint8_t(x >> (8 * i)));
}

template <class T>
void append(std::vector<std::uint8_t>& bin, const std::vector<T>& data) {
  const std::size_t at = bin.size();
  bin.resize(at + data.size() * sizeof(T));
  if (!data.empty()) std::memcpy(bin.data() + at, data.data(), data.size() * sizeof(T));
  while (bin.size() % 4) bin.push_back(0);
}

/// A b3dm holding `glb`, feature table JSON `ft`, sections padded to 8 bytes.
inline std::vector<std::uint8_t> makeB3dm(const std::vector<std::uint8_t>& glb, std::string ft) {
  while ((28 + ft.size()) % 8) ft.push_back(' ');
  std::vector<std::uint8_t> b = {'b', '3', 'd', 'm'};
  put32(b, 1);
  put32(b, std::uint32_t(28 + ft.size() + glb.size()));
  put32(b, std::uint32_t(ft.size()));
  put32(b, 0);
  put32(b, 0);
  put32(b, 0);
  b.insert(b.end(), ft.begin(), ft.end());
  b.insert(b.end(), glb.begin(), glb.end());
  return b;
}

}  // namespace tiles3d_writer_detail

/// Axis-aligned bounds of `m` in the tileset frame.
inline Box3 tilesetBounds(const Mesh& m, const Tiles3dWriteOptions& o) {
  Box3 b;
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    const auto p = transformPoint(o.tilesetFromDataset, &m.positions[3 * v]);
    b.extend(p.data());
  }
  return b;
}

/// The GLB of one leaf: positions relative to `center` (tileset frame), turned to glTF's axes
/// per o.gltfUpAxis. With `translate`, the glTF node carries `center` (glb leaves).
inline std::vector<std::uint8_t> meshGlb(const Mesh& m, const std::array<double, 3>& center,
                                         const Tiles3dWriteOptions& o, bool translate) {
  using nlohmann::json;
  using tiles3d_writer_detail::append;
  const bool yUp = o.gltfUpAxis != "Z";
  json g;
  g["asset"] = {{"version", "2.0"}, {"generator", "citylod tests (CesiumLab-style b3dm)"}};
  g["scene"] = 0;
  g["scenes"] = json::array({{{"nodes", json::array({0})}}});
  json node = {{"mesh", 0}};
  if (translate) {
    const std::array<double, 3> t = yUp ? std::array<double, 3>{center[0], center[2], -center[1]} : center;
    node["translation"] = {t[0], t[1], t[2]};
  }
  g["nodes"] = json::array({node});
  g["samplers"] = json::array({{{"magFilter", 9729}, {"minFilter", 9729}, {"wrapS", 33071}, {"wrapT", 33071}}});
  json accessors = json::array(), views = json::array(), prims = json::array(), materials = json::array(),
       textures = json::array(), images = json::array();
  std::vector<std::uint8_t> bin;
  auto view = [&](std::size_t offset, std::size_t length) {
    views.push_back({{"buffer", 0}, {"byteOffset", offset}, {"byteLength", length}});
    return views.size() - 1;
  };
  // Materials: one per texture, one untextured (for faces without a texture) when needed.
  for (std::size_t t = 0; t < m.textures.size(); ++t) {
    const Texture& tx = m.textures[t];
    const std::size_t at = bin.size();
    append(bin, tx.bytes);
    json img = {{"bufferView", view(at, tx.bytes.size())}, {"mimeType", mimeType(tx.format)}};
    images.push_back(img);
    textures.push_back({{"source", t}, {"sampler", 0}});
    materials.push_back({{"pbrMetallicRoughness",
                          {{"baseColorTexture", {{"index", t}, {"texCoord", 0}}}, {"metallicFactor", 0.0}, {"roughnessFactor", 1.0}}},
                         {"doubleSided", m.doubleSided}});
  }
  std::map<std::uint32_t, std::vector<std::uint32_t>> facesOf;  // texture -> faces, in order
  for (std::size_t f = 0; f < m.triangleCount(); ++f) {
    std::uint32_t t = m.faceTexture.empty() ? kNoTexture : m.faceTexture[f];
    if (t != kNoTexture && t >= m.textures.size()) t = kNoTexture;
    facesOf[t].push_back(std::uint32_t(f));
  }
  std::size_t untextured = 0;
  if (facesOf.count(kNoTexture)) {
    materials.push_back({{"pbrMetallicRoughness", {{"metallicFactor", 0.0}}}, {"doubleSided", m.doubleSided}});
    untextured = materials.size() - 1;
  }
  const bool hasUv = m.uvs.size() == 2 * m.vertexCount();
  for (const auto& [tex, faces] : facesOf) {
    std::size_t next = 0;
    while (next < faces.size()) {  // one primitive per run of faces whose vertices fit 16-bit indices
      std::map<std::uint32_t, std::uint32_t> local;
      std::vector<std::uint32_t> idx;
      std::vector<float> pos, uv;
      for (; next < faces.size(); ++next) {
        const std::uint32_t f = faces[next];
        std::size_t fresh = 0;
        for (int c = 0; c < 3; ++c) fresh += local.count(m.indices[3 * f + c]) ? 0 : 1;
        if (local.size() + fresh > 65535) break;
        for (int c = 0; c < 3; ++c) {
          const std::uint32_t v = m.indices[3 * f + c];
          auto [it, added] = local.emplace(v, std::uint32_t(local.size()));
          if (added) {
            const auto p = transformPoint(o.tilesetFromDataset, &m.positions[3 * v]);
            const double r[3] = {p[0] - center[0], p[1] - center[1], p[2] - center[2]};
            if (yUp)
              pos.insert(pos.end(), {float(r[0]), float(r[2]), float(-r[1])});
            else
              pos.insert(pos.end(), {float(r[0]), float(r[1]), float(r[2])});
            if (hasUv) uv.insert(uv.end(), {m.uvs[2 * v], m.uvs[2 * v + 1]});
          }
          idx.push_back(it->second);
        }
      }
      std::array<float, 3> lo{std::numeric_limits<float>::max(), std::numeric_limits<float>::max(),
                              std::numeric_limits<float>::max()};
      std::array<float, 3> hi{-lo[0], -lo[1], -lo[2]};
      for (std::size_t i = 0; i < pos.size(); ++i) lo[i % 3] = std::min(lo[i % 3], pos[i]), hi[i % 3] = std::max(hi[i % 3], pos[i]);
      json attributes;
      std::size_t at = bin.size();
      append(bin, pos);
      accessors.push_back({{"bufferView", view(at, pos.size() * 4)}, {"componentType", 5126}, {"count", pos.size() / 3},
                           {"type", "VEC3"}, {"min", {lo[0], lo[1], lo[2]}}, {"max", {hi[0], hi[1], hi[2]}}});
      attributes["POSITION"] = accessors.size() - 1;
      if (hasUv) {
        at = bin.size();
        append(bin, uv);
        accessors.push_back({{"bufferView", view(at, uv.size() * 4)}, {"componentType", 5126}, {"count", uv.size() / 2}, {"type", "VEC2"}});
        attributes["TEXCOORD_0"] = accessors.size() - 1;
      }
      at = bin.size();
      if (local.size() <= 65535) {
        std::vector<std::uint16_t> i16(idx.begin(), idx.end());
        append(bin, i16);
        accessors.push_back({{"bufferView", view(at, i16.size() * 2)}, {"componentType", 5123}, {"count", i16.size()}, {"type", "SCALAR"}});
      } else {  // a single face cannot exceed it; kept for completeness
        append(bin, idx);
        accessors.push_back({{"bufferView", view(at, idx.size() * 4)}, {"componentType", 5125}, {"count", idx.size()}, {"type", "SCALAR"}});
      }
      prims.push_back({{"attributes", attributes},
                       {"indices", accessors.size() - 1},
                       {"material", tex == kNoTexture ? untextured : std::size_t(tex)},
                       {"mode", 4}});
    }
  }
  g["meshes"] = json::array({{{"primitives", prims}}});
  g["accessors"] = accessors;
  g["bufferViews"] = views;
  g["buffers"] = json::array({{{"byteLength", bin.size()}}});
  g["materials"] = materials;
  if (!textures.empty()) {
    g["textures"] = textures;
    g["images"] = images;
  } else {
    g.erase("samplers");
  }
  if (o.integersAsFloats) tiles3d_writer_detail::floatify(g);
  return writeGlb(g.dump(), bin);
}

/// Writes `leaves` (name -> mesh in the dataset frame) under `dir`: `Data/<name>/<name>.b3dm`
/// (or .glb) and `dir/tileset.json`. Returns the tileset path.
inline std::filesystem::path writeTiles3d(const std::filesystem::path& dir,
                                          const std::vector<std::pair<std::string, Mesh>>& leaves,
                                          const Tiles3dWriteOptions& o = {}) {
  namespace fs = std::filesystem;
  using nlohmann::json;
  auto box = [](const Box3& b) {
    json a = json::array();
    for (std::size_t k = 0; k < 3; ++k) a.push_back(0.5 * (b.min[k] + b.max[k]));
    for (std::size_t k = 0; k < 3; ++k)
      for (std::size_t j = 0; j < 3; ++j) a.push_back(j == k ? std::max(0.5 * (b.max[k] - b.min[k]), 0.001) : 0.0);
    return json{{"box", a}};
  };
  json children = json::array();
  Box3 all;
  std::vector<Box3> bounds;
  for (const auto& leaf : leaves) {
    bounds.push_back(tilesetBounds(leaf.second, o));
    all.extend(bounds.back());
  }
  for (std::size_t i = 0; i < leaves.size(); ++i) {
    const std::string& name = leaves[i].first;
    const Mesh& mesh = leaves[i].second;
    Box3 b = bounds[i];
    std::array<double, 3> c{0.5 * (b.min[0] + b.max[0]), 0.5 * (b.min[1] + b.max[1]), 0.5 * (b.min[2] + b.max[2])};
    std::vector<std::uint8_t> bytes;
    const std::string ext = o.b3dm ? ".b3dm" : ".glb";
    if (o.b3dm) {
      json ft = {{"BATCH_LENGTH", 0}};
      if (o.rtcCenter)
        ft["RTC_CENTER"] = {c[0], c[1], c[2]};
      else
        c = {0, 0, 0};
      bytes = tiles3d_writer_detail::makeB3dm(meshGlb(mesh, c, o, false), ft.dump());
    } else {
      bytes = meshGlb(mesh, c, o, true);
    }
    if (o.fullExtentAxis >= 0 && o.fullExtentAxis < 3)
      b.min[std::size_t(o.fullExtentAxis)] = all.min[std::size_t(o.fullExtentAxis)],
      b.max[std::size_t(o.fullExtentAxis)] = all.max[std::size_t(o.fullExtentAxis)];
    const std::string rel = "Data/" + name + "/" + name + ext;
    fs::create_directories(dir / "Data" / name);
    std::ofstream(dir / rel, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
    children.push_back({{"boundingVolume", box(b)}, {"geometricError", 0.0}, {"content", {{"uri", rel}}}});
  }
  json root = {{"boundingVolume", box(all)}, {"geometricError", o.rootGeometricError}, {"refine", "REPLACE"},
               {"children", children}};
  if (o.rootTransform) root["transform"] = *o.rootTransform;
  json ts = {{"asset", {{"version", "1.0"}, {"gltfUpAxis", o.gltfUpAxis}}}, {"geometricError", o.rootGeometricError},
             {"root", root}};
  fs::create_directories(dir);
  std::ofstream(dir / "tileset.json") << ts.dump(1);
  return dir / "tileset.json";
}

}  // namespace citylod::test_support

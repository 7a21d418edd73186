// b3dm (3D Tiles 1.0 Batched 3D Model) and glb (glTF 2.0 binary) content reading.
//
// Every length and offset read from the file is checked against the bytes that are there
// before it is used, so a truncated or hostile file gives a diagnostic, never a read out of
// bounds. tinygltf parses the glTF JSON and copies the buffers; image bytes are taken as they
// are (a custom image callback keeps tinygltf from decoding them), accessors are read here
// with their own range checks, and KHR_draco_mesh_compression is decoded with Draco.
#include "stages/ingest/tiles3d/content.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>

#include <nlohmann/json.hpp>
#include <tiny_gltf.h>

#ifdef CITYLOD_HAVE_DRACO
#include <draco/compression/decode.h>
#include <draco/core/decoder_buffer.h>
#endif

#include "stages/ingest/tiles3d/image_header.h"

namespace citylod::tiles3d {

namespace {

constexpr std::size_t kMaxFileBytes = std::size_t(2) << 30;  // tinygltf takes 32-bit sizes
constexpr int kMaxNodeDepth = 64;

std::uint32_t le32(const std::uint8_t* p) {
  return std::uint32_t(p[0]) | std::uint32_t(p[1]) << 8 | std::uint32_t(p[2]) << 16 | std::uint32_t(p[3]) << 24;
}

// Keeps image bytes undecoded. For bufferView images tinygltf hands us a pointer computed
// from an unchecked offset, so those are skipped here and read later with range checks.
bool keepImageBytes(tinygltf::Image* image, const int, std::string*, std::string*, int, int,
                    const unsigned char* bytes, int size, void*) {
  if (image->bufferView < 0 && bytes != nullptr && size > 0)
    image->image.assign(bytes, bytes + size);
  return true;
}

struct Reader {
  const std::string& name;
  const IngestOptions& options;
  Diagnostics& diags;
  tinygltf::Model model;
  Mesh& mesh;
  std::map<int, std::uint32_t> textureOfImage;  // glTF image -> mesh texture
  bool anyUvs = false;
  bool failed = false;

  void error(const std::string& what) {
    diags.error(name, what);
    failed = true;
  }

  // --- accessors ---------------------------------------------------------------------------

  static int componentBytes(int type) {
    switch (type) {
      case TINYGLTF_COMPONENT_TYPE_BYTE:
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: return 1;
      case TINYGLTF_COMPONENT_TYPE_SHORT:
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: return 2;
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT:
      case TINYGLTF_COMPONENT_TYPE_FLOAT: return 4;
      default: return 0;
    }
  }

  static double component(const std::uint8_t* p, int type, bool normalized) {
    switch (type) {
      case TINYGLTF_COMPONENT_TYPE_BYTE: {
        const auto v = static_cast<std::int8_t>(p[0]);
        return normalized ? std::max(v / 127.0, -1.0) : v;
      }
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: return normalized ? p[0] / 255.0 : p[0];
      case TINYGLTF_COMPONENT_TYPE_SHORT: {
        std::int16_t v;
        std::memcpy(&v, p, 2);
        return normalized ? std::max(v / 32767.0, -1.0) : v;
      }
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
        std::uint16_t v;
        std::memcpy(&v, p, 2);
        return normalized ? v / 65535.0 : v;
      }
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: return le32(p);
      case TINYGLTF_COMPONENT_TYPE_FLOAT: {
        float v;
        std::memcpy(&v, p, 4);
        return v;
      }
      default: return 0;
    }
  }

  // Reads accessor `index` (its type must have `comps` components) as doubles.
  bool readAccessor(int index, int comps, const char* what, std::vector<double>& out) {
    const std::string tag = std::string(what) + " accessor " + std::to_string(index);
    if (index < 0 || std::size_t(index) >= model.accessors.size()) {
      error(tag + " does not exist");
      return false;
    }
    const auto& a = model.accessors[std::size_t(index)];
    const int cb = componentBytes(a.componentType);
    if (cb == 0 || tinygltf::GetNumComponentsInType(static_cast<std::uint32_t>(a.type)) != comps) {
      error(tag + " has an unexpected type or component type");
      return false;
    }
    if (a.sparse.isSparse) {
      error(tag + " is sparse (not supported)");
      return false;
    }
    const std::size_t count = a.count;
    out.assign(count * std::size_t(comps), 0.0);
    if (a.bufferView < 0) return true;  // all zeros, per the glTF spec
    if (std::size_t(a.bufferView) >= model.bufferViews.size()) {
      error(tag + ": bufferView " + std::to_string(a.bufferView) + " does not exist");
      return false;
    }
    const auto& bv = model.bufferViews[std::size_t(a.bufferView)];
    if (bv.buffer < 0 || std::size_t(bv.buffer) >= model.buffers.size()) {
      error(tag + ": buffer " + std::to_string(bv.buffer) + " does not exist");
      return false;
    }
    const auto& buf = model.buffers[std::size_t(bv.buffer)].data;
    const std::size_t elem = std::size_t(cb) * std::size_t(comps);
    const std::size_t stride = bv.byteStride ? bv.byteStride : elem;
    if (stride < elem) {
      error(tag + ": byteStride " + std::to_string(stride) + " is smaller than an element");
      return false;
    }
    if (bv.byteOffset > buf.size() || bv.byteLength > buf.size() - bv.byteOffset) {
      error(tag + ": bufferView " + std::to_string(a.bufferView) + " lies outside its buffer");
      return false;
    }
    if (count > 0 && (a.byteOffset > bv.byteLength || (count - 1) > (bv.byteLength - a.byteOffset) / stride ||
                      a.byteOffset + (count - 1) * stride + elem > bv.byteLength)) {
      error(tag + ": " + std::to_string(count) + " elements run past the end of bufferView " +
            std::to_string(a.bufferView));
      return false;
    }
    const std::uint8_t* base = buf.data() + bv.byteOffset + a.byteOffset;
    for (std::size_t i = 0; i < count; ++i)
      for (int c = 0; c < comps; ++c)
        out[i * std::size_t(comps) + std::size_t(c)] =
            component(base + i * stride + std::size_t(c * cb), a.componentType, a.normalized);
    return true;
  }

  // --- textures ------------------------------------------------------------------------------

  // Mesh texture of the primitive's base colour, kNoTexture when it has none; `texCoord` is
  // the TEXCOORD set it uses.
  std::uint32_t textureOf(const tinygltf::Primitive& prim, int& texCoord) {
    texCoord = 0;
    if (prim.material < 0) return kNoTexture;
    if (std::size_t(prim.material) >= model.materials.size()) {
      error("material " + std::to_string(prim.material) + " does not exist");
      return kNoTexture;
    }
    const auto& info = model.materials[std::size_t(prim.material)].pbrMetallicRoughness.baseColorTexture;
    if (info.index < 0) return kNoTexture;
    texCoord = info.texCoord;
    if (std::size_t(info.index) >= model.textures.size()) {
      error("texture " + std::to_string(info.index) + " does not exist");
      return kNoTexture;
    }
    const auto& tex = model.textures[std::size_t(info.index)];
    int source = tex.source;
    for (const char* ext : {"EXT_texture_webp", "KHR_texture_basisu", "MSFT_texture_dds"}) {
      const auto it = tex.extensions.find(ext);
      if (source < 0 && it != tex.extensions.end() && it->second.Has("source"))
        source = it->second.Get("source").GetNumberAsInt();
    }
    if (source < 0 || std::size_t(source) >= model.images.size()) {
      error("texture " + std::to_string(info.index) + " has no image (source " + std::to_string(source) + ")");
      return kNoTexture;
    }
    if (const auto it = textureOfImage.find(source); it != textureOfImage.end()) return it->second;

    const auto& img = model.images[std::size_t(source)];
    const std::string tag = "image " + std::to_string(source);
    Texture t;
    if (img.bufferView >= 0) {
      if (std::size_t(img.bufferView) >= model.bufferViews.size()) {
        error(tag + ": bufferView " + std::to_string(img.bufferView) + " does not exist");
        return kNoTexture;
      }
      const auto& bv = model.bufferViews[std::size_t(img.bufferView)];
      if (bv.buffer < 0 || std::size_t(bv.buffer) >= model.buffers.size()) {
        error(tag + ": buffer " + std::to_string(bv.buffer) + " does not exist");
        return kNoTexture;
      }
      const auto& buf = model.buffers[std::size_t(bv.buffer)].data;
      if (bv.byteOffset > buf.size() || bv.byteLength > buf.size() - bv.byteOffset) {
        error(tag + ": bufferView " + std::to_string(img.bufferView) + " lies outside its buffer");
        return kNoTexture;
      }
      t.bytes.assign(buf.begin() + std::ptrdiff_t(bv.byteOffset),
                     buf.begin() + std::ptrdiff_t(bv.byteOffset + bv.byteLength));
    } else {
      t.bytes = img.image;  // the undecoded file or data-URI content (keepImageBytes)
    }
    if (t.bytes.empty()) {
      error(tag + " is missing" + (img.uri.empty() ? std::string() : " ('" + img.uri + "' not found)"));
      return kNoTexture;
    }
    if (!readImageHeader(t.bytes.data(), t.bytes.size(), t)) {
      error(tag + (t.format == ImageFormat::Unknown ? " is not a JPEG, PNG or WebP image"
                                                     : " has a truncated or malformed header"));
      return kNoTexture;
    }
    if (t.width > options.maxTextureSize || t.height > options.maxTextureSize) {
      error(tag + " is " + std::to_string(t.width) + "x" + std::to_string(t.height) +
            ", larger than maxTextureSize " + std::to_string(options.maxTextureSize));
      return kNoTexture;
    }
    const auto id = static_cast<std::uint32_t>(mesh.textures.size());
    mesh.textures.push_back(std::move(t));
    textureOfImage[source] = id;
    return id;
  }

  // --- primitives ----------------------------------------------------------------------------

  // Positions, uvs (may stay empty) and triangle-list indices of one primitive.
  struct Geometry {
    std::vector<double> positions, uvs;
    std::vector<std::uint32_t> indices;  // as listed by the primitive (mode applied later)
    bool indexed = false;
  };

  bool readPlain(const tinygltf::Primitive& prim, int texCoord, Geometry& g) {
    const auto pos = prim.attributes.find("POSITION");
    if (pos == prim.attributes.end()) {
      error("primitive without POSITION");
      return false;
    }
    if (!readAccessor(pos->second, 3, "POSITION", g.positions)) return false;
    const auto uv = prim.attributes.find("TEXCOORD_" + std::to_string(texCoord));
    if (uv != prim.attributes.end()) {
      if (!readAccessor(uv->second, 2, "TEXCOORD", g.uvs)) return false;
      if (g.uvs.size() / 2 != g.positions.size() / 3) {
        error("TEXCOORD_" + std::to_string(texCoord) + " count differs from POSITION count");
        return false;
      }
    }
    if (prim.indices >= 0) {
      if (std::size_t(prim.indices) < model.accessors.size()) {
        const int ct = model.accessors[std::size_t(prim.indices)].componentType;
        if (ct != TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE && ct != TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT &&
            ct != TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT) {
          error("indices accessor " + std::to_string(prim.indices) + " is not an unsigned integer type");
          return false;
        }
        if (model.accessors[std::size_t(prim.indices)].normalized) {
          error("indices accessor " + std::to_string(prim.indices) + " is normalized");
          return false;
        }
      }
      std::vector<double> idx;
      if (!readAccessor(prim.indices, 1, "indices", idx)) return false;
      g.indices.reserve(idx.size());
      for (double v : idx) g.indices.push_back(static_cast<std::uint32_t>(v));
      g.indexed = true;
    }
    return true;
  }

#ifdef CITYLOD_HAVE_DRACO
  bool readDraco(const tinygltf::Value& ext, int texCoord, Geometry& g) {
    if (!ext.IsObject() || !ext.Has("bufferView") || !ext.Has("attributes") || !ext.Get("attributes").IsObject()) {
      error("malformed KHR_draco_mesh_compression extension");
      return false;
    }
    const int bvi = ext.Get("bufferView").GetNumberAsInt();
    if (bvi < 0 || std::size_t(bvi) >= model.bufferViews.size()) {
      error("Draco bufferView " + std::to_string(bvi) + " does not exist");
      return false;
    }
    const auto& bv = model.bufferViews[std::size_t(bvi)];
    if (bv.buffer < 0 || std::size_t(bv.buffer) >= model.buffers.size()) {
      error("Draco bufferView " + std::to_string(bvi) + " names a missing buffer");
      return false;
    }
    const auto& buf = model.buffers[std::size_t(bv.buffer)].data;
    if (bv.byteOffset > buf.size() || bv.byteLength > buf.size() - bv.byteOffset) {
      error("Draco bufferView " + std::to_string(bvi) + " lies outside its buffer");
      return false;
    }
    draco::DecoderBuffer in;
    in.Init(reinterpret_cast<const char*>(buf.data() + bv.byteOffset), bv.byteLength);
    draco::Decoder decoder;
    auto decoded = decoder.DecodeMeshFromBuffer(&in);
    if (!decoded.ok()) {
      error(std::string("Draco decoding failed: ") + decoded.status().error_msg());
      return false;
    }
    const std::unique_ptr<draco::Mesh> dm = std::move(decoded).value();
    const auto& attrs = ext.Get("attributes");
    auto attribute = [&](const std::string& key) -> const draco::PointAttribute* {
      if (!attrs.Has(key) || !attrs.Get(key).IsNumber()) return nullptr;
      return dm->GetAttributeByUniqueId(static_cast<std::uint32_t>(attrs.Get(key).GetNumberAsInt()));
    };
    const draco::PointAttribute* pa = attribute("POSITION");
    if (pa == nullptr || pa->num_components() != 3) {
      error("Draco mesh has no 3-component POSITION attribute");
      return false;
    }
    const std::uint32_t n = dm->num_points();
    g.positions.resize(std::size_t(n) * 3);
    const draco::PointAttribute* ta = attribute("TEXCOORD_" + std::to_string(texCoord));
    if (ta != nullptr && ta->num_components() != 2) ta = nullptr;
    if (ta != nullptr) g.uvs.resize(std::size_t(n) * 2);
    for (std::uint32_t i = 0; i < n; ++i) {
      float p[3] = {0, 0, 0};
      if (!pa->ConvertValue<float>(pa->mapped_index(draco::PointIndex(i)), 3, p)) {
        error("Draco POSITION value " + std::to_string(i) + " cannot be read");
        return false;
      }
      for (int k = 0; k < 3; ++k) g.positions[std::size_t(i) * 3 + std::size_t(k)] = p[k];
      if (ta != nullptr) {
        float t[2] = {0, 0};
        if (!ta->ConvertValue<float>(ta->mapped_index(draco::PointIndex(i)), 2, t)) {
          error("Draco TEXCOORD value " + std::to_string(i) + " cannot be read");
          return false;
        }
        g.uvs[std::size_t(i) * 2] = t[0];
        g.uvs[std::size_t(i) * 2 + 1] = t[1];
      }
    }
    g.indices.reserve(std::size_t(dm->num_faces()) * 3);
    for (draco::FaceIndex f(0); f < dm->num_faces(); ++f)
      for (int k = 0; k < 3; ++k) g.indices.push_back(dm->face(f)[k].value());
    g.indexed = true;
    return true;
  }
#endif

  void addPrimitive(const tinygltf::Primitive& prim, const Mat4& datasetFromMesh, bool flip) {
    const int mode = prim.mode < 0 ? TINYGLTF_MODE_TRIANGLES : prim.mode;
    if (mode != TINYGLTF_MODE_TRIANGLES && mode != TINYGLTF_MODE_TRIANGLE_STRIP && mode != TINYGLTF_MODE_TRIANGLE_FAN) {
      diags.warning(name, "primitive of mode " + std::to_string(mode) + " (points or lines) ignored");
      return;
    }
    int texCoord = 0;
    const std::uint32_t tex = textureOf(prim, texCoord);
    if (failed) return;
    Geometry g;
    if (const auto d = prim.extensions.find("KHR_draco_mesh_compression"); d != prim.extensions.end()) {
#ifdef CITYLOD_HAVE_DRACO
      if (!readDraco(d->second, texCoord, g)) return;
#else
      error("KHR_draco_mesh_compression content, but this build has no Draco decoder");
      return;
#endif
    } else if (!readPlain(prim, texCoord, g)) {
      return;
    }
    const std::size_t nv = g.positions.size() / 3;
    if (!g.indexed) {
      g.indices.resize(nv);
      for (std::size_t i = 0; i < nv; ++i) g.indices[i] = static_cast<std::uint32_t>(i);
    }
    for (std::uint32_t i : g.indices)
      if (i >= nv) {
        error("index " + std::to_string(i) + " out of range (" + std::to_string(nv) + " vertices)");
        return;
      }
    // Triangle list in the primitive's own winding.
    std::vector<std::uint32_t> tris;
    const std::size_t ni = g.indices.size();
    if (mode == TINYGLTF_MODE_TRIANGLES) {
      if (ni % 3 != 0) diags.warning(name, "triangle index count not a multiple of 3; the rest ignored");
      tris.assign(g.indices.begin(), g.indices.begin() + std::ptrdiff_t(ni - ni % 3));
    } else {
      for (std::size_t i = 2; i < ni; ++i) {
        std::uint32_t a, b, c = g.indices[i];
        if (mode == TINYGLTF_MODE_TRIANGLE_STRIP) {
          a = g.indices[(i % 2) ? i - 1 : i - 2];
          b = g.indices[(i % 2) ? i - 2 : i - 1];
        } else {
          a = g.indices[0];
          b = g.indices[i - 1];
        }
        if (a == b || b == c || a == c) continue;  // strip restarts
        tris.insert(tris.end(), {a, b, c});
      }
    }
    const auto base = static_cast<std::uint32_t>(mesh.vertexCount());
    if (std::size_t(base) + nv > std::numeric_limits<std::uint32_t>::max()) {
      error("too many vertices");
      return;
    }
    for (std::size_t i = 0; i < nv; ++i) {
      const auto p = transformPoint(datasetFromMesh, &g.positions[i * 3]);
      if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2])) {
        error("vertex " + std::to_string(i) + " is not finite");
        return;
      }
      mesh.positions.insert(mesh.positions.end(), p.begin(), p.end());
      if (!g.uvs.empty()) {
        const float u = static_cast<float>(g.uvs[i * 2]), v = static_cast<float>(g.uvs[i * 2 + 1]);
        if (!std::isfinite(u) || !std::isfinite(v)) {
          error("texture coordinate " + std::to_string(i) + " is not finite");
          return;
        }
        mesh.uvs.push_back(u);
        mesh.uvs.push_back(v);
      } else {
        mesh.uvs.push_back(0.f);
        mesh.uvs.push_back(0.f);
      }
    }
    if (!g.uvs.empty()) anyUvs = true;
    const bool textured = tex != kNoTexture && !g.uvs.empty();
    if (tex != kNoTexture && g.uvs.empty())
      diags.warning(name, "textured primitive without TEXCOORD_" + std::to_string(texCoord) + "; drawn untextured");
    for (std::size_t t = 0; t + 3 <= tris.size(); t += 3) {
      const std::uint32_t a = base + tris[t], b = base + tris[t + 1], c = base + tris[t + 2];
      if (flip)
        mesh.indices.insert(mesh.indices.end(), {a, c, b});
      else
        mesh.indices.insert(mesh.indices.end(), {a, b, c});
      mesh.faceTexture.push_back(textured ? tex : kNoTexture);
    }
  }

  static Mat4 nodeMatrix(const tinygltf::Node& n) {
    if (n.matrix.size() == 16) {
      Mat4 m;
      std::copy(n.matrix.begin(), n.matrix.end(), m.begin());
      return m;
    }
    Mat4 m = kIdentity;
    if (n.scale.size() == 3) {
      Mat4 s = kIdentity;
      s[0] = n.scale[0];
      s[5] = n.scale[1];
      s[10] = n.scale[2];
      m = s;
    }
    if (n.rotation.size() == 4) {
      const double x = n.rotation[0], y = n.rotation[1], z = n.rotation[2], w = n.rotation[3];
      const Mat4 r{1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w), 0,
                   2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w), 0,
                   2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y), 0,
                   0, 0, 0, 1};
      m = mul(r, m);
    }
    if (n.translation.size() == 3) m = mul(translation(n.translation[0], n.translation[1], n.translation[2]), m);
    return m;
  }

  void addNode(int index, const Mat4& parent, int depth) {
    if (failed) return;
    if (index < 0 || std::size_t(index) >= model.nodes.size()) {
      error("node " + std::to_string(index) + " does not exist");
      return;
    }
    if (depth > kMaxNodeDepth) {
      error("node hierarchy deeper than " + std::to_string(kMaxNodeDepth) + " (cycle?)");
      return;
    }
    const auto& node = model.nodes[std::size_t(index)];
    const Mat4 m = mul(parent, nodeMatrix(node));
    if (!allFinite(m)) {
      error("node " + std::to_string(index) + " has a non-finite transform");
      return;
    }
    if (node.mesh >= 0) {
      if (std::size_t(node.mesh) >= model.meshes.size()) {
        error("mesh " + std::to_string(node.mesh) + " does not exist");
        return;
      }
      const bool flip = det3(m) < 0;  // mirrored: front faces turn clockwise
      for (const auto& prim : model.meshes[std::size_t(node.mesh)].primitives) {
        addPrimitive(prim, m, flip);
        if (failed) return;
      }
    }
    for (int c : node.children) addNode(c, m, depth + 1);
  }

  void run(const Mat4& datasetFromGltf) {
    std::vector<int> roots;
    if (!model.scenes.empty()) {
      const std::size_t s = model.defaultScene >= 0 && std::size_t(model.defaultScene) < model.scenes.size()
                                ? std::size_t(model.defaultScene)
                                : 0;
      roots = model.scenes[s].nodes;
    } else {  // no scene: every node that is nobody's child
      std::vector<bool> child(model.nodes.size(), false);
      for (const auto& n : model.nodes)
        for (int c : n.children)
          if (c >= 0 && std::size_t(c) < child.size()) child[std::size_t(c)] = true;
      for (std::size_t i = 0; i < child.size(); ++i)
        if (!child[i]) roots.push_back(int(i));
    }
    for (int r : roots) addNode(r, datasetFromGltf, 0);
    if (!anyUvs) mesh.uvs.clear();
  }
};

bool readGlb(const std::uint8_t* data, std::size_t size, const std::string& name, const std::string& baseDir,
             const Mat4& datasetFromGltf, const IngestOptions& options, Mesh& mesh, Diagnostics& diags) {
  if (size < 20) {
    diags.error(name, "truncated glTF binary: " + std::to_string(size) + " bytes");
    return false;
  }
  if (std::memcmp(data, "glTF", 4) != 0) {
    diags.error(name, "bad glTF binary magic (expected 'glTF')");
    return false;
  }
  const std::uint32_t version = le32(data + 4), length = le32(data + 8);
  if (version != 2) {
    diags.error(name, "glTF binary version " + std::to_string(version) + " (only glTF 2.0 is read)");
    return false;
  }
  if (length < 20) {
    diags.error(name, "truncated glTF binary: header says " + std::to_string(length) + " bytes, too few for a JSON chunk");
    return false;
  }
  if (length > size) {
    diags.error(name, "truncated glTF binary: header says " + std::to_string(length) + " bytes, " +
                          std::to_string(size) + " present");
    return false;
  }
  // Chunks: JSON first, then an optional BIN; each must fit inside `length`.
  std::size_t at = 12;
  for (int chunk = 0; at + 8 <= length; ++chunk) {
    const std::size_t clen = le32(data + at);
    const std::uint32_t ctype = le32(data + at + 4);
    if (clen > length - at - 8) {
      diags.error(name, "glTF binary chunk " + std::to_string(chunk) + " runs past the end of the file");
      return false;
    }
    if (chunk == 0 && ctype != 0x4E4F534Au) {
      diags.error(name, "glTF binary does not start with a JSON chunk");
      return false;
    }
    at += 8 + clen;
  }
  // tinygltf 2.7 rejects an indices accessor without a bufferView, which is how
  // KHR_draco_mesh_compression primitives are written; Draco primitives take their indices
  // from the Draco faces, so drop `indices` from them before tinygltf sees the JSON.
  std::vector<std::uint8_t> patched;
  {
    const std::size_t jsonLen = le32(data + 12);
    const char* j = reinterpret_cast<const char*>(data + 20);
    auto doc = nlohmann::json::parse(j, j + jsonLen, nullptr, /*allow_exceptions=*/false);
    bool changed = false;
    if (doc.is_object() && doc.contains("meshes") && doc["meshes"].is_array())
      for (auto& m : doc["meshes"])
        if (m.is_object() && m.contains("primitives") && m["primitives"].is_array())
          for (auto& prim : m["primitives"])
            if (prim.is_object() && prim.contains("indices") && prim.contains("extensions") &&
                prim["extensions"].is_object() && prim["extensions"].contains("KHR_draco_mesh_compression")) {
              prim.erase("indices");
              changed = true;
            }
    if (changed) {
      std::string text = doc.dump();
      while (text.size() % 4) text.push_back(' ');
      const std::size_t rest = length - (20 + jsonLen);
      const auto total = static_cast<std::uint32_t>(20 + text.size() + rest);
      patched.assign(data, data + 12);
      std::memcpy(patched.data() + 8, &total, 4);
      const auto tl = static_cast<std::uint32_t>(text.size());
      patched.insert(patched.end(), reinterpret_cast<const std::uint8_t*>(&tl),
                     reinterpret_cast<const std::uint8_t*>(&tl) + 4);
      patched.insert(patched.end(), data + 16, data + 20);
      patched.insert(patched.end(), text.begin(), text.end());
      patched.insert(patched.end(), data + 20 + jsonLen, data + length);
    }
  }
  const std::uint8_t* glb = patched.empty() ? data : patched.data();
  const std::size_t glbLength = patched.empty() ? length : patched.size();
  tinygltf::TinyGLTF loader;
  loader.SetImageLoader(keepImageBytes, nullptr);
  Reader r{name, options, diags, {}, mesh, {}, false, false};
  std::string err, warn;
  bool ok = false;
  try {
    ok = loader.LoadBinaryFromMemory(&r.model, &err, &warn, glb, static_cast<unsigned int>(glbLength), baseDir);
  } catch (const std::exception& e) {
    err = e.what();
  }
  if (!warn.empty()) diags.warning(name, "glTF: " + warn);
  if (!ok) {
    diags.error(name, "glTF could not be parsed: " + (err.empty() ? std::string("unknown error") : err));
    return false;
  }
  for (const auto& ext : r.model.extensionsRequired) {
    if (ext != "KHR_draco_mesh_compression" && ext != "KHR_mesh_quantization" && ext != "KHR_materials_unlit" &&
        ext != "KHR_texture_transform" && ext != "EXT_texture_webp")
      diags.warning(name, "required glTF extension " + ext + " is not understood; read as if absent");
    if (ext == "KHR_texture_transform") diags.warning(name, "KHR_texture_transform is ignored");
  }
  r.run(datasetFromGltf);
  return !r.failed;
}

}  // namespace

bool readContent(const std::uint8_t* data, std::size_t size, const std::string& name, const std::string& baseDir,
                 const ContentPlacement& placement, const IngestOptions& options, Mesh& mesh, Diagnostics& diags) {
  mesh = Mesh{};
  if (size >= 4 && std::memcmp(data, "glTF", 4) == 0)
    return readGlb(data, size, name, baseDir, mul(placement.datasetFromTile, placement.gltfUpFix), options, mesh,
                   diags);
  if (size < 28) {
    diags.error(name, "truncated b3dm: " + std::to_string(size) + " bytes, the header alone needs 28");
    return false;
  }
  if (std::memcmp(data, "b3dm", 4) != 0) {
    diags.error(name, "bad magic: not a b3dm ('b3dm') or glb ('glTF') file");
    return false;
  }
  const std::uint32_t version = le32(data + 4), byteLength = le32(data + 8);
  if (version != 1) {
    diags.error(name, "b3dm version " + std::to_string(version) + " (only version 1 exists)");
    return false;
  }
  if (byteLength != size) {
    diags.error(name, "b3dm byteLength " + std::to_string(byteLength) + " does not match the file size " +
                          std::to_string(size) + (byteLength > size ? " (truncated)" : ""));
    return false;
  }
  const std::uint64_t ftJson = le32(data + 12), ftBin = le32(data + 16), btJson = le32(data + 20),
                      btBin = le32(data + 24);
  // Pre-1.0 writers put batchLength where the JSON lengths now are; CesiumJS detects them by
  // these implausible values (the bytes of a '{"' JSON start).
  if (btJson >= 570425344u || btBin >= 570425344u) {
    diags.error(name, "legacy (pre-1.0) b3dm header layout is not supported");
    return false;
  }
  const std::uint64_t glbAt = 28 + ftJson + ftBin + btJson + btBin;
  if (glbAt > size) {
    diags.error(name, "b3dm feature/batch table lengths (" + std::to_string(ftJson) + ", " + std::to_string(ftBin) +
                          ", " + std::to_string(btJson) + ", " + std::to_string(btBin) + ") run past the end of the " +
                          std::to_string(size) + "-byte file");
    return false;
  }
  Mat4 tileFromGltf = placement.gltfUpFix;
  if (ftJson > 0) {
    const char* j = reinterpret_cast<const char*>(data + 28);
    const auto ft = nlohmann::json::parse(j, j + ftJson, nullptr, /*allow_exceptions=*/false);
    if (ft.is_discarded() || !ft.is_object()) {
      diags.error(name, "b3dm feature table JSON is not a JSON object");
      return false;
    }
    if (const auto rtc = ft.find("RTC_CENTER"); rtc != ft.end()) {
      double c[3] = {0, 0, 0};
      bool ok = false;
      if (rtc->is_array() && rtc->size() == 3) {
        ok = true;
        for (std::size_t i = 0; i < 3; ++i) {
          ok = ok && (*rtc)[i].is_number();
          if (ok) c[i] = (*rtc)[i].get<double>();
        }
      } else if (rtc->is_object() && rtc->contains("byteOffset") && (*rtc)["byteOffset"].is_number_unsigned()) {
        const auto off = (*rtc)["byteOffset"].get<std::uint64_t>();
        if (off <= ftBin && ftBin - off >= 12) {
          ok = true;
          for (int i = 0; i < 3; ++i) {
            float f;
            std::memcpy(&f, data + 28 + ftJson + off + std::uint64_t(4 * i), 4);
            c[i] = f;
          }
        }
      }
      if (!ok || !std::isfinite(c[0]) || !std::isfinite(c[1]) || !std::isfinite(c[2])) {
        diags.error(name, "b3dm RTC_CENTER is malformed");
        return false;
      }
      tileFromGltf = mul(translation(c[0], c[1], c[2]), placement.gltfUpFix);
    }
  }
  return readGlb(data + glbAt, std::size_t(size - glbAt), name, baseDir, mul(placement.datasetFromTile, tileFromGltf),
                 options, mesh, diags);
}

bool readContentFile(const std::string& path, const ContentPlacement& placement, const IngestOptions& options,
                     Mesh& mesh, Diagnostics& diags) {
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) {
    diags.error(path, "cannot open content file: " + ec.message());
    return false;
  }
  if (size > kMaxFileBytes) {
    diags.error(path, "content file larger than 2 GiB");
    return false;
  }
  std::vector<std::uint8_t> bytes(static_cast<std::size_t>(size));
  std::ifstream in(path, std::ios::binary);
  if (!in || !in.read(reinterpret_cast<char*>(bytes.data()), std::streamsize(bytes.size()))) {
    diags.error(path, "cannot read content file");
    return false;
  }
  return readContent(bytes.data(), bytes.size(), path, std::filesystem::path(path).parent_path().string(), placement,
                     options, mesh, diags);
}

}  // namespace citylod::tiles3d

// Export: one LOD node as binary glTF 2.0 (or 3D Tiles 1.0 b3dm), and the 3D Tiles 1.1 tileset.
//
// Follows the glTF 2.0 specification, KHR_draco_mesh_compression (accessor count/min/max describe
// the decoded data, so the Draco stream is decoded again here and min/max taken from what a
// viewer will see), KHR_materials_unlit, EXT_texture_webp, and 3D Tiles 1.1 (boxes, REPLACE
// refinement, geometricError non-increasing towards the leaves). Output is deterministic: JSON
// is written by nlohmann::ordered_json in a fixed order and no field depends on time or memory
// addresses.
#include "stages/export/export.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <exception>
#include <functional>
#include <limits>
#include <map>
#include <memory>

#include <draco/compression/decode.h>
#include <draco/compression/encode.h>
#include <draco/mesh/mesh.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "stages/gltf/glb.h"

namespace citylod {
namespace {

using ojson = nlohmann::ordered_json;

constexpr int kFloat = 5126, kUByte = 5121, kUShort = 5123, kUInt = 5125;
constexpr int kArrayBuffer = 34962, kElementArrayBuffer = 34963;

/// One primitive's vertices (already relative to the node centre, Y-up) and local indices.
struct PrimitiveData {
  std::uint32_t texture = kNoTexture;  ///< mesh texture index or kNoTexture
  std::vector<float> positions;        ///< 3 per vertex
  std::vector<float> uvs;              ///< 2 per vertex, or empty
  std::vector<std::uint32_t> indices;
};

/// Smallest index type that holds `vertexCount - 1` without hitting the primitive-restart value
/// (the maximum of the type, which glTF forbids in index data).
int indexComponentType(std::size_t vertexCount) {
  if (vertexCount <= 255) return kUByte;
  if (vertexCount <= 65535) return kUShort;
  return kUInt;
}

void appendAligned(std::vector<std::uint8_t>& bin, const void* data, std::size_t size) {
  bin.resize((bin.size() + 3) & ~std::size_t(3), 0);
  const auto* p = static_cast<const std::uint8_t*>(data);
  bin.insert(bin.end(), p, p + size);
}

std::vector<std::uint8_t> packIndices(const std::vector<std::uint32_t>& idx, int componentType) {
  std::vector<std::uint8_t> out;
  if (componentType == kUByte) {
    for (auto i : idx) out.push_back(std::uint8_t(i));
  } else if (componentType == kUShort) {
    out.resize(idx.size() * 2);
    for (std::size_t k = 0; k < idx.size(); ++k) {
      const auto v = std::uint16_t(idx[k]);
      std::memcpy(&out[2 * k], &v, 2);
    }
  } else {
    out.resize(idx.size() * 4);
    std::memcpy(out.data(), idx.data(), out.size());
  }
  return out;
}

/// Adds a bufferView over bytes just appended (starting at `offset`) and returns its index.
int addBufferView(ojson& views, std::size_t offset, std::size_t length, int target) {
  ojson v;
  v["buffer"] = 0;
  v["byteOffset"] = offset;
  v["byteLength"] = length;
  if (target) v["target"] = target;
  views.push_back(std::move(v));
  return int(views.size() - 1);
}

std::pair<ojson, ojson> minMax(const std::vector<float>& values, int components) {
  std::vector<float> lo(std::size_t(components), std::numeric_limits<float>::max());
  std::vector<float> hi(std::size_t(components), std::numeric_limits<float>::lowest());
  for (std::size_t i = 0; i < values.size(); ++i) {
    const std::size_t c = i % std::size_t(components);
    lo[c] = std::min(lo[c], values[i]);
    hi[c] = std::max(hi[c], values[i]);
  }
  ojson jlo = ojson::array(), jhi = ojson::array();
  for (int c = 0; c < components; ++c) {
    jlo.push_back(double(lo[std::size_t(c)]));
    jhi.push_back(double(hi[std::size_t(c)]));
  }
  return {jlo, jhi};
}

/// Draco-encodes one primitive, then decodes the stream to learn exactly what a viewer gets:
/// the decoded positions/uvs replace `prim`'s (so accessor min/max are those of the decoded data).
bool dracoEncode(PrimitiveData& prim, const ExportOptions& options, const float* quantOrigin, float quantRange,
                 std::vector<std::uint8_t>& stream, int& positionId, int& uvId, std::string& error) {
  const std::size_t n = prim.positions.size() / 3;
  draco::Mesh dm;
  dm.set_num_points(std::uint32_t(n));
  draco::GeometryAttribute pos;
  pos.Init(draco::GeometryAttribute::POSITION, nullptr, 3, draco::DT_FLOAT32, false, sizeof(float) * 3, 0);
  const int posAtt = dm.AddAttribute(pos, true, std::uint32_t(n));
  for (std::size_t i = 0; i < n; ++i)
    dm.attribute(posAtt)->SetAttributeValue(draco::AttributeValueIndex(std::uint32_t(i)), &prim.positions[3 * i]);
  int uvAtt = -1;
  if (!prim.uvs.empty()) {
    draco::GeometryAttribute uv;
    uv.Init(draco::GeometryAttribute::TEX_COORD, nullptr, 2, draco::DT_FLOAT32, false, sizeof(float) * 2, 0);
    uvAtt = dm.AddAttribute(uv, true, std::uint32_t(n));
    for (std::size_t i = 0; i < n; ++i)
      dm.attribute(uvAtt)->SetAttributeValue(draco::AttributeValueIndex(std::uint32_t(i)), &prim.uvs[2 * i]);
  }
  const std::size_t nf = prim.indices.size() / 3;
  dm.SetNumFaces(nf);
  for (std::size_t f = 0; f < nf; ++f) {
    draco::Mesh::Face face;
    for (int k = 0; k < 3; ++k) face[k] = draco::PointIndex(prim.indices[3 * f + std::size_t(k)]);
    dm.SetFace(draco::FaceIndex(std::uint32_t(f)), face);
  }

  draco::Encoder encoder;
  const int speed = std::clamp(options.dracoSpeed, 0, 10);
  encoder.SetSpeedOptions(speed, speed);
  if (options.dracoPositionBits > 0)
    encoder.SetAttributeExplicitQuantization(draco::GeometryAttribute::POSITION,
                                             std::clamp(options.dracoPositionBits, 1, 30), 3, quantOrigin, quantRange);
  if (options.dracoTexcoordBits > 0 && uvAtt >= 0)
    encoder.SetAttributeQuantization(draco::GeometryAttribute::TEX_COORD, std::clamp(options.dracoTexcoordBits, 1, 30));
  draco::EncoderBuffer buffer;
  const draco::Status status = encoder.EncodeMeshToBuffer(dm, &buffer);
  if (!status.ok()) {
    error = std::string("Draco encoding failed: ") + status.error_msg();
    return false;
  }
  stream.assign(buffer.data(), buffer.data() + buffer.size());
  positionId = int(dm.attribute(posAtt)->unique_id());
  uvId = uvAtt >= 0 ? int(dm.attribute(uvAtt)->unique_id()) : -1;

  draco::DecoderBuffer in;
  in.Init(reinterpret_cast<const char*>(stream.data()), stream.size());
  draco::Decoder decoder;
  auto decoded = decoder.DecodeMeshFromBuffer(&in);
  if (!decoded.ok()) {
    error = std::string("Draco stream does not decode: ") + decoded.status().error_msg();
    return false;
  }
  const std::unique_ptr<draco::Mesh> out = std::move(decoded).value();
  const draco::PointAttribute* dp = out->GetAttributeByUniqueId(std::uint32_t(positionId));
  const draco::PointAttribute* du = uvId >= 0 ? out->GetAttributeByUniqueId(std::uint32_t(uvId)) : nullptr;
  if (!dp || (uvId >= 0 && !du)) {
    error = "Draco stream lost an attribute";
    return false;
  }
  const std::size_t m = out->num_points();
  prim.positions.assign(m * 3, 0.f);
  if (du) prim.uvs.assign(m * 2, 0.f);
  for (std::uint32_t i = 0; i < m; ++i) {
    dp->ConvertValue<float>(dp->mapped_index(draco::PointIndex(i)), 3, &prim.positions[3 * std::size_t(i)]);
    if (du) du->ConvertValue<float>(du->mapped_index(draco::PointIndex(i)), 2, &prim.uvs[2 * std::size_t(i)]);
  }
  prim.indices.assign(std::size_t(out->num_faces()) * 3, 0);
  for (std::uint32_t f = 0; f < out->num_faces(); ++f)
    for (int k = 0; k < 3; ++k) prim.indices[3 * std::size_t(f) + std::size_t(k)] = out->face(draco::FaceIndex(f))[k].value();
  return true;
}

/// The image bytes to embed for one texture: source bytes as is when they already have the
/// target format, else decoded and re-encoded with OpenCV. Empty on failure (`error` set).
std::vector<std::uint8_t> exportImage(const Texture& tex, const ExportOptions& options, ImageFormat& format,
                                      std::string& error) {
  const ImageFormat target = options.imageFormat == "webp" ? ImageFormat::Webp : ImageFormat::Jpeg;
  const ImageFormat source = sniffImageFormat(tex.bytes.data(), tex.bytes.size());
  format = target;
  if (source == target) return tex.bytes;
  try {
    cv::Mat img = cv::imdecode(cv::Mat(1, int(tex.bytes.size()), CV_8U, const_cast<std::uint8_t*>(tex.bytes.data())),
                               cv::IMREAD_UNCHANGED);
    if (img.empty()) {
      error = "texture cannot be decoded (" + std::to_string(tex.bytes.size()) + " bytes)";
      return {};
    }
    if (img.depth() != CV_8U) img.convertTo(img, CV_8U, img.depth() == CV_16U ? 1.0 / 257.0 : 1.0);
    std::vector<int> params;
    std::string ext;
    if (target == ImageFormat::Jpeg) {
      if (img.channels() == 4) cv::cvtColor(img, img, cv::COLOR_BGRA2BGR);
      ext = ".jpg";
      params = {cv::IMWRITE_JPEG_QUALITY, std::clamp(options.jpegQuality, 1, 100)};
    } else {
      ext = ".webp";
      params = {cv::IMWRITE_WEBP_QUALITY, std::clamp(options.webpQuality, 1, 100)};
    }
    std::vector<std::uint8_t> out;
    if (!cv::imencode(ext, img, out, params) || out.empty()) {
      error = "texture cannot be encoded as " + ext;
      return {};
    }
    return out;
  } catch (const std::exception& e) {
    error = std::string("texture re-encoding failed: ") + e.what();
    return {};
  }
}

/// Empty when `mesh` can be encoded with `options`, else why not.
std::string unusableInput(const Mesh& mesh, const ExportOptions& options) {
  if (const std::string bad = validateExportOptions(options); !bad.empty()) return bad;
  if (const std::string bad = mesh.validate(); !bad.empty()) return "invalid mesh: " + bad;
  for (double v : mesh.positions)
    if (!std::isfinite(v)) return "mesh has a non-finite vertex coordinate";
  for (float v : mesh.uvs)
    if (!std::isfinite(v)) return "mesh has a non-finite texture coordinate";
  return {};
}

/// Triangle ids by texture (kNoTexture last). Degenerate (index-repeating) triangles draw nothing
/// and are dropped; textured faces of a mesh without UVs go untextured (`droppedTextures` set).
std::map<std::uint32_t, std::vector<std::uint32_t>> groupByTexture(const Mesh& mesh, bool& droppedTextures) {
  const bool textured = mesh.hasUvs();
  std::map<std::uint32_t, std::vector<std::uint32_t>> groups;
  for (std::size_t t = 0; t < mesh.triangleCount(); ++t) {
    const std::uint32_t a = mesh.indices[3 * t], b = mesh.indices[3 * t + 1], c = mesh.indices[3 * t + 2];
    if (a == b || b == c || a == c) continue;
    std::uint32_t tex = mesh.faceTexture.empty() ? kNoTexture : mesh.faceTexture[t];
    if (tex != kNoTexture && !textured) {
      tex = kNoTexture;
      droppedTextures = true;
    }
    groups[tex].push_back(std::uint32_t(t));
  }
  return groups;
}

/// A node's glTF frame: the centre its positions are relative to (the glTF node translation) and
/// the Draco quantization box shared by all its primitives, so that the primitives' shared
/// borders quantize to the same grid (Draco needs the values inside [origin, origin + range]).
struct NodeFrame {
  std::array<double, 3> center{};
  std::array<float, 3> quantOrigin{};  ///< Y-up, relative to the centre, one float step below the box
  float quantRange = 0;
};

NodeFrame nodeFrame(const Mesh& mesh) {
  NodeFrame f;
  const Box3 box = mesh.bounds();
  const auto c = box.center();
  f.center = c;
  const float quantOrigin[3] = {float(box.min[0] - c[0]), float(box.min[2] - c[2]), float(-(box.max[1] - c[1]))};
  double extent = std::max({box.max[0] - box.min[0], box.max[1] - box.min[1], box.max[2] - box.min[2]});
  f.quantRange = float(std::max(extent * (1 + 1e-6), 1e-6)) + 1e-6f;
  for (std::size_t i = 0; i < 3; ++i) f.quantOrigin[i] = std::nextafter(quantOrigin[i], -std::numeric_limits<float>::infinity());
  return f;
}

/// One primitive per texture group: its vertices (first use order) as float positions relative
/// to `c`, converted to Y-up, with UVs when textured, and local indices.
std::vector<PrimitiveData> buildPrimitives(const Mesh& mesh, const std::map<std::uint32_t, std::vector<std::uint32_t>>& groups,
                                           const std::array<double, 3>& c) {
  auto toYUp = [&](std::uint32_t v, float* out) {
    const double* p = &mesh.positions[3 * std::size_t(v)];
    out[0] = float(p[0] - c[0]);
    out[1] = float(p[2] - c[2]);
    out[2] = float(-(p[1] - c[1]));
  };
  std::vector<PrimitiveData> prims;
  for (const auto& [tex, tris] : groups) {
    PrimitiveData p;
    p.texture = tex;
    std::vector<std::uint32_t> remap(mesh.vertexCount(), kNoTexture);
    for (auto t : tris)
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t v = mesh.indices[3 * std::size_t(t) + std::size_t(k)];
        if (remap[v] == kNoTexture) {
          remap[v] = std::uint32_t(p.positions.size() / 3);
          float q[3];
          toYUp(v, q);
          p.positions.insert(p.positions.end(), q, q + 3);
          if (tex != kNoTexture) p.uvs.insert(p.uvs.end(), {mesh.uvs[2 * std::size_t(v)], mesh.uvs[2 * std::size_t(v) + 1]});
        }
        p.indices.push_back(remap[v]);
      }
    prims.push_back(std::move(p));
  }
  return prims;
}

/// The glTF's asset, extensions (used / required), scene and its one node at the centre `c`
/// (Y-up).
ojson gltfHeader(const ExportOptions& options, const std::vector<PrimitiveData>& prims, const std::array<double, 3>& c) {
  ojson gltf;
  gltf["asset"] = {{"version", "2.0"}, {"generator", "citylod"}};
  std::vector<std::string> used, required;
  if (options.draco) {
    used.push_back("KHR_draco_mesh_compression");
    required.push_back("KHR_draco_mesh_compression");
  }
  used.push_back("KHR_materials_unlit");
  const bool webp = options.imageFormat == "webp";
  bool anyTexture = false;
  for (const auto& p : prims) anyTexture = anyTexture || p.texture != kNoTexture;
  if (webp && anyTexture) {
    used.push_back("EXT_texture_webp");
    required.push_back("EXT_texture_webp");
  }
  std::sort(used.begin(), used.end());
  gltf["extensionsUsed"] = used;
  if (!required.empty()) {
    std::sort(required.begin(), required.end());
    gltf["extensionsRequired"] = required;
  }
  gltf["scene"] = 0;
  gltf["scenes"] = ojson::array({{{"nodes", {0}}}});
  gltf["nodes"] = ojson::array({{{"mesh", 0}, {"translation", {c[0], c[2], -c[1]}}}});
  return gltf;
}

/// The glTF arrays being filled primitive by primitive, and the BIN chunk.
struct GltfBody {
  std::vector<std::uint8_t> bin;
  ojson views = ojson::array(), accessors = ojson::array(), primitives = ojson::array();
  ojson materials = ojson::array(), textures = ojson::array(), images = ojson::array();
  std::map<std::uint32_t, int> materialOfTexture;
};

/// Appends `size` bytes to the BIN chunk (4-aligned) as a new bufferView; returns its index.
int appendView(GltfBody& body, const void* data, std::size_t size, int target) {
  const std::size_t off = (body.bin.size() + 3) & ~std::size_t(3);
  appendAligned(body.bin, data, size);
  return addBufferView(body.views, off, size, target);
}

/// One primitive's geometry: a Draco stream (options.draco; `p` then holds the decoded data),
/// else indices, positions and UVs, as bufferViews and accessors of `body`, and `prim` (mode,
/// attributes, indices, Draco extension; no material yet). False with `error` when Draco fails.
bool addGeometry(PrimitiveData& p, const ExportOptions& options, const NodeFrame& frame, GltfBody& body, ojson& prim,
                 std::string& error) {
  prim["mode"] = 4;
  std::vector<std::uint8_t> stream;
  int posId = -1, uvId = -1;
  if (options.draco && !dracoEncode(p, options, frame.quantOrigin.data(), frame.quantRange, stream, posId, uvId, error))
    return false;
  const std::size_t nv = p.positions.size() / 3;
  const int indexType = indexComponentType(nv);
  int posView = -1, uvView = -1, idxView = -1, dracoView = -1;
  if (options.draco) {
    dracoView = appendView(body, stream.data(), stream.size(), 0);
  } else {
    const auto idx = packIndices(p.indices, indexType);
    idxView = appendView(body, idx.data(), idx.size(), kElementArrayBuffer);
    posView = appendView(body, p.positions.data(), p.positions.size() * sizeof(float), kArrayBuffer);
    if (!p.uvs.empty()) uvView = appendView(body, p.uvs.data(), p.uvs.size() * sizeof(float), kArrayBuffer);
  }
  auto accessor = [&](int view, int componentType, std::size_t count, const char* type) {
    ojson a;
    if (view >= 0) {
      a["bufferView"] = view;
      a["byteOffset"] = 0;
    }
    a["componentType"] = componentType;
    a["count"] = count;
    a["type"] = type;
    return a;
  };
  ojson& accessors = body.accessors;
  ojson pa = accessor(posView, kFloat, nv, "VEC3");
  auto [lo, hi] = minMax(p.positions, 3);
  pa["min"] = lo;
  pa["max"] = hi;
  accessors.push_back(pa);
  prim["attributes"]["POSITION"] = int(accessors.size() - 1);
  if (!p.uvs.empty()) {
    accessors.push_back(accessor(uvView, kFloat, nv, "VEC2"));
    prim["attributes"]["TEXCOORD_0"] = int(accessors.size() - 1);
  }
  accessors.push_back(accessor(idxView, indexType, p.indices.size(), "SCALAR"));
  prim["indices"] = int(accessors.size() - 1);
  if (options.draco) {
    ojson ext;
    ext["bufferView"] = dracoView;
    ext["attributes"]["POSITION"] = posId;
    if (uvId >= 0) ext["attributes"]["TEXCOORD_0"] = uvId;
    prim["extensions"]["KHR_draco_mesh_compression"] = ext;
  }
  return true;
}

/// The material of `texture` (one per texture plus one plain, unlit), made on first use: plain
/// grey, or the texture's image embedded in `body`. False with `error` when the image cannot be
/// exported.
bool addMaterial(const Mesh& mesh, std::uint32_t texture, const ExportOptions& options, GltfBody& body, int& material,
                 std::string& error) {
  auto it = body.materialOfTexture.find(texture);
  if (it == body.materialOfTexture.end()) {
    ojson mat;
    ojson pbr;
    if (texture == kNoTexture) {
      mat["name"] = "untextured";
      pbr["baseColorFactor"] = {0.8, 0.8, 0.8, 1.0};
    } else {
      ImageFormat fmt = ImageFormat::Unknown;
      std::string why;
      const auto bytes = exportImage(mesh.textures[texture], options, fmt, why);
      if (bytes.empty()) {
        error = "texture " + std::to_string(texture) + ": " + why;
        return false;
      }
      const int view = appendView(body, bytes.data(), bytes.size(), 0);
      body.images.push_back({{"bufferView", view}, {"mimeType", mimeType(fmt)}});
      ojson tex;
      tex["sampler"] = 0;
      if (fmt == ImageFormat::Webp)
        tex["extensions"]["EXT_texture_webp"]["source"] = int(body.images.size() - 1);
      else
        tex["source"] = int(body.images.size() - 1);
      body.textures.push_back(tex);
      mat["name"] = "texture" + std::to_string(texture);
      pbr["baseColorTexture"] = {{"index", int(body.textures.size() - 1)}};
    }
    pbr["metallicFactor"] = 0.0;
    pbr["roughnessFactor"] = 1.0;
    mat["pbrMetallicRoughness"] = pbr;
    // Both sides as the source's viewer draws them (Mesh::doubleSided); glTF's default is
    // single-sided, so the key is written only when true.
    if (mesh.doubleSided) mat["doubleSided"] = true;
    mat["extensions"]["KHR_materials_unlit"] = ojson::object();
    body.materials.push_back(mat);
    it = body.materialOfTexture.emplace(texture, int(body.materials.size() - 1)).first;
  }
  material = it->second;
  return true;
}

/// The glTF (header `gltf` plus `body`) as a GLB, wrapped as b3dm when options.b3dm.
std::vector<std::uint8_t> writeContent(ojson& gltf, GltfBody& body, const ExportOptions& options) {
  gltf["meshes"] = ojson::array({{{"primitives", body.primitives}}});
  gltf["accessors"] = body.accessors;
  gltf["materials"] = body.materials;
  if (!body.textures.empty()) {
    gltf["textures"] = body.textures;
    gltf["images"] = body.images;
    gltf["samplers"] = ojson::array({{{"magFilter", 9729}, {"minFilter", 9987}, {"wrapS", 33071}, {"wrapT", 33071}}});
  }
  body.bin.resize((body.bin.size() + 3) & ~std::size_t(3), 0);
  gltf["bufferViews"] = body.views;
  gltf["buffers"] = ojson::array({{{"byteLength", body.bin.size()}}});
  std::vector<std::uint8_t> glb = writeGlb(gltf.dump(), body.bin);
  return options.b3dm ? wrapB3dm(glb) : glb;
}

}  // namespace

std::string validateExportOptions(const ExportOptions& o) {
  if (o.imageFormat != "jpeg" && o.imageFormat != "webp") return "imageFormat must be \"jpeg\" or \"webp\", not \"" + o.imageFormat + "\"";
  if (o.jpegQuality < 1 || o.jpegQuality > 100) return "jpegQuality must be in 1..100";
  if (o.webpQuality < 1 || o.webpQuality > 100) return "webpQuality must be in 1..100";
  if (o.dracoPositionBits < 0 || o.dracoPositionBits > 30) return "dracoPositionBits must be in 0..30";
  if (o.dracoTexcoordBits < 0 || o.dracoTexcoordBits > 30) return "dracoTexcoordBits must be in 0..30";
  if (o.dracoSpeed < 0 || o.dracoSpeed > 10) return "dracoSpeed must be in 0..10";
  return {};
}

std::array<double, 3> contentCenter(const Mesh& mesh) { return mesh.bounds().center(); }

std::vector<std::uint8_t> encodeNode(const Mesh& mesh, const ExportOptions& options, Diagnostics& diagnostics) {
  const std::string where = "export";
  if (const std::string bad = unusableInput(mesh, options); !bad.empty()) {
    diagnostics.error(where, bad);
    return {};
  }
  bool droppedTextures = false;
  const auto groups = groupByTexture(mesh, droppedTextures);
  if (droppedTextures) diagnostics.warning(where, "mesh has textured faces but no UVs; exported untextured");
  if (groups.empty()) {
    diagnostics.error(where, "mesh has no (non-degenerate) triangles");
    return {};
  }
  const NodeFrame frame = nodeFrame(mesh);
  std::vector<PrimitiveData> prims = buildPrimitives(mesh, groups, frame.center);
  ojson gltf = gltfHeader(options, prims, frame.center);
  GltfBody body;
  for (auto& p : prims) {
    ojson prim;
    std::string error;
    int material = -1;
    if (!addGeometry(p, options, frame, body, prim, error) || !addMaterial(mesh, p.texture, options, body, material, error)) {
      diagnostics.error(where, error);
      return {};
    }
    prim["material"] = material;
    body.primitives.push_back(prim);
  }
  return writeContent(gltf, body, options);
}

std::string contentPath(const TileKey& key, const ExportOptions& options) {
  return "tiles/L" + std::to_string(int(key.level)) + "/" + key.name() + (options.b3dm ? ".b3dm" : ".glb");
}

namespace {

/// Slack added around a box so that the Draco-quantized, float-rounded vertices stay inside:
/// half a quantization step of the largest extent, float rounding, and 5 mm.
double boxPadding(const Box3& b, const ExportOptions& options) {
  const double extent = std::max({b.max[0] - b.min[0], b.max[1] - b.min[1], b.max[2] - b.min[2], 0.0});
  double pad = 0.005 + extent * 1e-6;
  if (options.draco && options.dracoPositionBits > 0) pad += extent / std::ldexp(1.0, std::clamp(options.dracoPositionBits, 1, 30) - 1);
  return pad;
}

ojson boxJson(const Box3& b, double pad) {
  const auto c = b.center();
  const double hx = (b.max[0] - b.min[0]) * 0.5 + pad, hy = (b.max[1] - b.min[1]) * 0.5 + pad,
               hz = (b.max[2] - b.min[2]) * 0.5 + pad;
  return {{"box", {c[0], c[1], c[2], hx, 0.0, 0.0, 0.0, hy, 0.0, 0.0, 0.0, hz}}};
}

}  // namespace

std::string buildTilesetJson(const std::vector<NodeInfo>& nodes, const Georeference& georef,
                             const ExportOptions& options) {
  std::map<TileKey, bool> present;
  for (const auto& n : nodes) present[n.key] = true;
  std::vector<OutputTile> tiles;
  tiles.reserve(nodes.size());
  for (const auto& n : nodes) {
    OutputTile t;
    t.info = n;
    if (n.key.level > 0 && present.count(n.key.parent())) t.parent = n.key.parent();
    tiles.push_back(std::move(t));
  }
  return buildTilesetJson(tiles, georef, options);
}

std::string buildTilesetJson(const std::vector<OutputTile>& tiles, const Georeference& georef,
                             const ExportOptions& options) {
  std::map<TileKey, const NodeInfo*> byKey;
  for (const auto& t : tiles) byKey[t.info.key] = &t.info;
  std::map<TileKey, std::vector<TileKey>> children;
  std::vector<TileKey> roots;
  for (const auto& t : tiles) {
    if (t.parent && byKey.count(*t.parent))
      children[*t.parent].push_back(t.info.key);
    else
      roots.push_back(t.info.key);
  }
  // Children in depth-first key order (by child index for direct children; a merged node's
  // grandchildren by their quadrant path). TileKey order is (level, x, y), so sort explicitly.
  for (auto& [k, list] : children) std::sort(list.begin(), list.end(), depthFirstLess);
  std::sort(roots.begin(), roots.end(), depthFirstLess);

  // Effective error and bounds, bottom-up.
  std::map<TileKey, double> error;
  std::map<TileKey, Box3> bounds;
  std::function<void(const TileKey&)> visit = [&](const TileKey& k) {
    const NodeInfo& n = *byKey[k];
    double e = std::isfinite(n.geometricError) && n.geometricError > 0 ? n.geometricError : 0.0;
    Box3 b = n.subtreeBounds;
    b.extend(n.contentBounds);
    for (const auto& ch : children[k]) {
      visit(ch);
      e = std::max(e, error[ch]);
      b.extend(bounds[ch]);
    }
    error[k] = e;
    bounds[k] = b;
  };
  for (const auto& r : roots) visit(r);

  std::function<ojson(const TileKey&, bool)> tileJson = [&](const TileKey& k, bool isRoot) {
    const NodeInfo& n = *byKey[k];
    ojson t;
    Box3 b = bounds[k];
    if (b.empty()) b.extend(std::array<double, 3>{0, 0, 0}.data());
    t["boundingVolume"] = boxJson(b, boxPadding(b, options));
    t["geometricError"] = error[k];
    if (isRoot) t["refine"] = "REPLACE";
    if (n.triangles > 0 && !n.contentBounds.empty()) {
      t["content"]["uri"] = contentPath(k, options);
      t["content"]["boundingVolume"] = boxJson(n.contentBounds, boxPadding(n.contentBounds, options));
    }
    const auto& ch = children[k];
    if (!ch.empty()) {
      ojson arr = ojson::array();
      for (const auto& c : ch) arr.push_back(tileJson(c, false));
      t["children"] = arr;
    }
    return t;
  };

  ojson root;
  if (roots.size() == 1) {
    root = tileJson(roots[0], true);
  } else {
    // Several top nodes (or none): an empty root over all of them.
    Box3 b;
    double e = 0;
    ojson arr = ojson::array();
    for (const auto& r : roots) {
      b.extend(bounds[r]);
      e = std::max(e, error[r]);
      arr.push_back(tileJson(r, false));
    }
    if (b.empty()) b.extend(std::array<double, 3>{0, 0, 0}.data());
    root["boundingVolume"] = boxJson(b, boxPadding(b, options));
    root["geometricError"] = e;
    root["refine"] = "REPLACE";
    if (!arr.empty()) root["children"] = arr;
  }
  if (georef.valid) {
    ojson m = ojson::array();
    for (double v : georef.ecefFromLocal) m.push_back(v);
    // Keys in the order a reader expects: transform after the volume is fine in JSON, but put
    // it first for readability.
    ojson withTransform;
    withTransform["transform"] = m;
    for (auto it = root.begin(); it != root.end(); ++it) withTransform[it.key()] = it.value();
    root = withTransform;
  }

  // Error of not rendering the tileset at all: at least the root's, and about the size of the
  // root box, so that a viewer loads the root from a sensible distance.
  const double rootError = root["geometricError"].get<double>();
  const auto& bv = root["boundingVolume"]["box"];
  const double diag = 2 * std::sqrt(std::pow(bv[3].get<double>(), 2) + std::pow(bv[7].get<double>(), 2) +
                                    std::pow(bv[11].get<double>(), 2));
  ojson ts;
  ts["asset"]["version"] = options.b3dm ? "1.0" : "1.1";
  ts["geometricError"] = std::max(2 * rootError, diag);
  ts["root"] = root;
  return ts.dump(2) + "\n";
}

}  // namespace citylod

// b3dm (3D Tiles 1.0 Batched 3D Model) and glb (glTF 2.0 binary) content reading.
//
// Every length and offset read from the file is checked against the bytes that are there
// before it is used, so a truncated or hostile file gives a diagnostic, never a read out of
// bounds. The containers are split by stages/gltf/glb.h, the glTF JSON is read with
// nlohmann::json, accessors, buffer views and buffers are resolved here with their own range
// checks, image bytes are kept as they are (never decoded), and KHR_draco_mesh_compression is
// decoded with Draco. No glTF library is used: Debian's libdraco.so exports an older copy of
// tinygltf's symbols, which clashed with ours.
#include "stages/ingest/tiles3d/content.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <set>
#include <vector>

#include <nlohmann/json.hpp>

#ifdef CITYLOD_HAVE_DRACO
#include <draco/compression/decode.h>
#include <draco/core/decoder_buffer.h>
#endif

#include "stages/gltf/glb.h"
#include "stages/gltf/json_integer.h"
#include "stages/ingest/jpeg_check.h"
#include "stages/ingest/tiles3d/image_header.h"
#include "stages/ingest/tiles3d/quirks.h"

namespace citylod::tiles3d {

namespace {

using json = nlohmann::json;

constexpr std::size_t kMaxFileBytes = std::size_t(2) << 30;
constexpr int kMaxNodeDepth = 64;
constexpr std::size_t kMaxNodeVisits = std::size_t(1) << 20;  // a DAG of shared children stays bounded
constexpr std::uint64_t kMaxUnbackedCount = std::uint64_t(1) << 26;  // accessors without a bufferView

// glTF componentType and primitive mode values.
constexpr std::uint64_t kByte = 5120, kUByte = 5121, kShort = 5122, kUShort = 5123, kUInt = 5125, kFloat = 5126;
constexpr std::uint64_t kModeTriangles = 4, kModeStrip = 5, kModeFan = 6;
// bufferView targets.
constexpr std::uint64_t kArrayBuffer = 34962, kElementArrayBuffer = 34963;
// Largest index into a glTF array that is accepted.
constexpr std::uint64_t kMaxIndex = std::uint64_t(std::numeric_limits<std::int32_t>::max());
constexpr std::uint64_t kMaxUnsigned = std::numeric_limits<std::uint64_t>::max();

std::uint32_t le32(const std::uint8_t* p) {
  return std::uint32_t(p[0]) | std::uint32_t(p[1]) << 8 | std::uint32_t(p[2]) << 16 | std::uint32_t(p[3]) << 24;
}

// --- JSON helpers ----------------------------------------------------------------------------

const json& emptyArray() {
  static const json e = json::array();
  return e;
}

// `obj[key]`, or null when `obj` is not an object or has no such member.
const json* member(const json& obj, const char* key) {
  if (!obj.is_object()) return nullptr;
  const auto it = obj.find(key);
  return it == obj.end() ? nullptr : &*it;
}

// --- URIs --------------------------------------------------------------------------------------

bool decodeBase64(const std::string& in, std::size_t from, std::vector<std::uint8_t>& out) {
  auto value = [](char c) -> int {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    if (c == '+' || c == '-') return 62;
    if (c == '/' || c == '_') return 63;
    return -1;
  };
  out.clear();
  out.reserve((in.size() - from) / 4 * 3);
  std::uint32_t acc = 0;
  int bits = 0;
  for (std::size_t i = from; i < in.size(); ++i) {
    const char c = in[i];
    if (c == '=') break;
    if (c == '\r' || c == '\n' || c == ' ') continue;
    const int v = value(c);
    if (v < 0) return false;
    acc = (acc << 6) | std::uint32_t(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out.push_back(std::uint8_t((acc >> bits) & 0xFF));
    }
  }
  return true;
}

// Reads a whole file; false (with `why`) when it is missing, unreadable or too large.
bool readFile(const std::filesystem::path& path, std::vector<std::uint8_t>& out, std::string& why) {
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) {
    why = "not found";
    return false;
  }
  if (size > kMaxFileBytes) {
    why = "larger than 2 GiB";
    return false;
  }
  out.resize(static_cast<std::size_t>(size));
  std::ifstream in(path, std::ios::binary);
  if (!in || !in.read(reinterpret_cast<char*>(out.data()), std::streamsize(out.size()))) {
    why = "cannot be read";
    return false;
  }
  return true;
}

// The one place an integer is taken from the content's JSON (gltf::readUnsignedInteger): `v`
// is field `field` of `where`. An integral float (0.0, 1e2) is read as the integer it is and
// noted as a producer quirk; a fraction or a value outside [0, max] is false with `why`
// naming the field and the value.
bool jsonInteger(const json& v, const std::string& where, const char* field, std::uint64_t max, std::uint64_t& out,
                 QuirkLog& quirks, std::string& why) {
  const gltf::IntegerForm form = gltf::readUnsignedInteger(v, max, out);
  if (form == gltf::IntegerForm::Integer) return true;
  const std::string what = where + " '" + field + "'";
  if (form == gltf::IntegerForm::IntegralFloat) {
    quirks.note("integer_as_float", field,
                "integer field " + what + " is written as the float " + v.dump() + "; read as " + std::to_string(out));
    return true;
  }
  why = gltf::integerError(what, v, form, max);
  return false;
}

// A range of bytes inside a buffer (GLB BIN chunk, data: URI or external file).
struct Bytes {
  const std::uint8_t* data = nullptr;
  std::size_t size = 0;
};

struct Reader {
  const std::string& name;
  const std::string& baseDir;
  const IngestOptions& options;
  Diagnostics& diags;
  const json& doc;
  const GlbView& glb;
  Mesh& mesh;
  QuirkLog& quirks;
  const json* accessors = &emptyArray();
  const json* bufferViews = &emptyArray();
  const json* buffers = &emptyArray();
  const json* meshes = &emptyArray();
  const json* nodes = &emptyArray();
  const json* materials = &emptyArray();
  const json* textures = &emptyArray();
  const json* images = &emptyArray();
  const json* scenes = &emptyArray();
  std::map<std::size_t, Bytes> bufferBytes{};                            // loaded buffers
  std::map<std::size_t, std::unique_ptr<std::vector<std::uint8_t>>> owned{};  // their storage (non-GLB)
  std::map<std::size_t, std::uint32_t> textureOfImage{};                 // glTF image -> mesh texture
  std::size_t nodeVisits = 0;
  bool anyUvs = false;
  bool anyDoubleSided = false;     // some triangle primitive's material is doubleSided
  std::size_t trianglePrimitives = 0;
  bool warnedTextureTransform = false;
  bool failed = false;

  void error(const std::string& what) {
    diags.error(name, what);
    failed = true;
  }

  // Top-level array `key` (absent: empty). False when it is there but not an array.
  bool topArray(const char* key, const json*& out) {
    const json* a = member(doc, key);
    if (a == nullptr) return true;
    if (!a->is_array()) {
      error(std::string("glTF '") + key + "' is not an array");
      return false;
    }
    out = a;
    return true;
  }

  // A glTF integer field (jsonInteger); false after an error naming the field.
  bool integer(const json& v, const std::string& where, const char* field, std::uint64_t max, std::uint64_t& out) {
    std::string why;
    if (jsonInteger(v, where, field, max, out, quirks, why)) return true;
    error(why);
    return false;
  }

  // Optional index member: -1 when absent; -2 (after an error) when malformed.
  std::int64_t index(const json& obj, const char* key, const std::string& where) {
    const json* v = member(obj, key);
    if (v == nullptr) return -1;
    std::uint64_t u = 0;
    if (!integer(*v, where, key, kMaxIndex, u)) return -2;
    return static_cast<std::int64_t>(u);
  }

  // Optional non-negative integer member with a default; false (after an error) when malformed.
  bool unsignedField(const json& obj, const char* key, std::uint64_t dflt, const std::string& where,
                     std::uint64_t& out) {
    const json* v = member(obj, key);
    if (v == nullptr) {
      out = dflt;
      return true;
    }
    return integer(*v, where, key, kMaxUnsigned, out);
  }

  // Elements of index array `key` of `obj` (node children, scene nodes); false after an error.
  bool indexArray(const json& obj, const char* key, const std::string& where, std::vector<std::int64_t>& out) {
    out.clear();
    const json* a = member(obj, key);
    if (a == nullptr) return true;
    if (!a->is_array()) {
      error(where + " " + key + " is not an array");
      return false;
    }
    for (std::size_t k = 0; k < a->size(); ++k) {
      std::uint64_t u = 0;
      if (!integer((*a)[k], where + " " + key + "[" + std::to_string(k) + "]", key, kMaxIndex, u)) return false;
      out.push_back(static_cast<std::int64_t>(u));
    }
    return true;
  }

  // Element `i` of array `arr` (named `what` in diagnostics) as an object; null after an error.
  const json* element(const json& arr, std::int64_t i, const std::string& what) {
    if (i < 0 || std::size_t(i) >= arr.size()) {
      error(what + " " + std::to_string(i) + " does not exist");
      return nullptr;
    }
    const json& e = arr[std::size_t(i)];
    if (!e.is_object()) {
      error(what + " " + std::to_string(i) + " is not a JSON object");
      return nullptr;
    }
    return &e;
  }

  // --- buffers and buffer views --------------------------------------------------------------

  bool buffer(std::int64_t i, const std::string& tag, Bytes& out) {
    if (const auto it = bufferBytes.find(std::size_t(i)); i >= 0 && it != bufferBytes.end()) {
      out = it->second;
      return true;
    }
    if (i < 0 || std::size_t(i) >= buffers->size()) {
      error(tag + ": buffer " + std::to_string(i) + " does not exist");
      return false;
    }
    const json* b = element(*buffers, i, "buffer");
    if (b == nullptr) return false;
    const std::string where = "buffer " + std::to_string(i);
    std::uint64_t byteLength = 0;
    if (!member(*b, "byteLength")) {
      error(where + " has no byteLength");
      return false;
    }
    if (!unsignedField(*b, "byteLength", 0, where, byteLength)) return false;
    const json* uri = member(*b, "uri");
    Bytes bytes;
    if (uri == nullptr) {
      if (i != 0 || glb.bin == nullptr) {
        error(where + " has no uri and is not the GLB BIN chunk");
        return false;
      }
      if (byteLength > glb.binSize) {
        error(where + " byteLength " + std::to_string(byteLength) + " exceeds the " + std::to_string(glb.binSize) +
              "-byte GLB BIN chunk");
        return false;
      }
      bytes = {glb.bin, std::size_t(byteLength)};
    } else {
      if (!uri->is_string()) {
        error(where + ": uri is not a string");
        return false;
      }
      auto data = std::make_unique<std::vector<std::uint8_t>>();
      if (!loadUri(uri->get<std::string>(), where, *data)) return false;
      if (byteLength > data->size()) {
        error(where + " byteLength " + std::to_string(byteLength) + " exceeds the " + std::to_string(data->size()) +
              " bytes of its uri");
        return false;
      }
      bytes = {data->data(), std::size_t(byteLength)};
      owned[std::size_t(i)] = std::move(data);
    }
    bufferBytes[std::size_t(i)] = bytes;
    out = bytes;
    return true;
  }

  // Bytes of a data: URI or of a file relative to the content's folder.
  bool loadUri(const std::string& uri, const std::string& where, std::vector<std::uint8_t>& out) {
    if (uri.rfind("data:", 0) == 0) {
      const auto comma = uri.find(',');
      if (comma == std::string::npos || uri.rfind(";base64", comma) == std::string::npos ||
          uri.rfind(";base64", comma) + 7 != comma) {
        error(where + ": data URI is not base64");
        return false;
      }
      if (!decodeBase64(uri, comma + 1, out)) {
        error(where + ": data URI holds invalid base64");
        return false;
      }
      return true;
    }
    std::string why;
    const std::filesystem::path path = std::filesystem::path(baseDir) / percentDecode(uri);
    if (!readFile(path, out, why)) {
      error(where + " is missing ('" + uri + "' " + why + ")");
      return false;
    }
    return true;
  }

  // Buffer view `i`: its bytes (checked to lie inside its buffer) and byteStride (0: packed).
  // `use` is the target its use needs (kArrayBuffer for vertex attributes, kElementArrayBuffer
  // for indices, 0 for images and Draco streams, which ask for none): a `target` that says
  // otherwise is a producer quirk (viewers bind by use) and is noted, not followed.
  bool bufferView(std::int64_t i, const std::string& tag, Bytes& out, std::uint64_t& stride, std::uint64_t use = 0) {
    if (i < 0 || std::size_t(i) >= bufferViews->size()) {
      error(tag + ": bufferView " + std::to_string(i) + " does not exist");
      return false;
    }
    const json* bv = element(*bufferViews, i, "bufferView");
    if (bv == nullptr) return false;
    const std::string where = "bufferView " + std::to_string(i);
    const std::int64_t b = index(*bv, "buffer", where);
    if (b == -2) return false;
    std::uint64_t off = 0, len = 0;
    if (!member(*bv, "byteLength")) {
      error(where + " has no byteLength");
      return false;
    }
    if (!unsignedField(*bv, "byteOffset", 0, where, off) || !unsignedField(*bv, "byteLength", 0, where, len) ||
        !unsignedField(*bv, "byteStride", 0, where, stride))
      return false;
    std::uint64_t target = 0;
    if (!unsignedField(*bv, "target", 0, where, target)) return false;
    if (target != 0 && use != 0 && target != use) {
      auto targetName = [](std::uint64_t t) {
        return t == kArrayBuffer          ? std::string("34962 (ARRAY_BUFFER)")
               : t == kElementArrayBuffer ? std::string("34963 (ELEMENT_ARRAY_BUFFER)")
                                          : std::to_string(t) + " (not a glTF target)";
      };
      quirks.note("buffer_view_target", "target",
                  where + " has target " + targetName(target) + " but is read as " + tag + ", which needs " +
                      targetName(use) + "; read by its use");
    }
    Bytes buf;
    if (!buffer(b, tag, buf)) return false;
    if (off > buf.size || len > buf.size - off) {
      error(tag + ": bufferView " + std::to_string(i) + " lies outside its buffer");
      return false;
    }
    out = {buf.data + off, std::size_t(len)};
    return true;
  }

  // --- accessors ---------------------------------------------------------------------------

  static std::size_t componentBytes(std::uint64_t type) {
    switch (type) {
      case kByte:
      case kUByte: return 1;
      case kShort:
      case kUShort: return 2;
      case kUInt:
      case kFloat: return 4;
      default: return 0;
    }
  }

  static double component(const std::uint8_t* p, std::uint64_t type, bool normalized) {
    switch (type) {
      case kByte: {
        const auto v = static_cast<std::int8_t>(p[0]);
        return normalized ? std::max(v / 127.0, -1.0) : v;
      }
      case kUByte: return normalized ? p[0] / 255.0 : p[0];
      case kShort: {
        std::int16_t v;
        std::memcpy(&v, p, 2);
        return normalized ? std::max(v / 32767.0, -1.0) : v;
      }
      case kUShort: {
        std::uint16_t v;
        std::memcpy(&v, p, 2);
        return normalized ? v / 65535.0 : v;
      }
      case kUInt: return le32(p);
      case kFloat: {
        float v;
        std::memcpy(&v, p, 4);
        return v;
      }
      default: return 0;
    }
  }

  static const char* typeName(int comps) {
    switch (comps) {
      case 1: return "SCALAR";
      case 2: return "VEC2";
      case 3: return "VEC3";
      default: return "VEC4";
    }
  }

  // Accessor `i` as an object (null after an error) with its componentType.
  const json* accessor(std::int64_t i, const std::string& tag, std::uint64_t& componentType) {
    if (i < 0 || std::size_t(i) >= accessors->size()) {
      error(tag + " does not exist");
      return nullptr;
    }
    const json* a = element(*accessors, i, "accessor");
    if (a == nullptr) return nullptr;
    const json* ct = member(*a, "componentType");
    if (ct == nullptr) {
      error(tag + " has no componentType");
      return nullptr;
    }
    if (!integer(*ct, tag, "componentType", kMaxUnsigned, componentType)) return nullptr;
    if (componentBytes(componentType) == 0) {
      error(tag + " has an unexpected component type " + std::to_string(componentType));
      return nullptr;
    }
    return a;
  }

  static bool isNormalized(const json& a) {
    const json* n = member(a, "normalized");
    return n != nullptr && n->is_boolean() && n->get<bool>();
  }

  // Reads accessor `i` (its type must have `comps` components) as doubles.
  bool readAccessor(std::int64_t i, int comps, const char* what, std::vector<double>& out) {
    const std::uint64_t use = std::strcmp(what, "indices") == 0 ? kElementArrayBuffer : kArrayBuffer;
    const std::string tag = std::string(what) + " accessor " + std::to_string(i);
    std::uint64_t ct = 0;
    const json* a = accessor(i, tag, ct);
    if (a == nullptr) return false;
    const json* type = member(*a, "type");
    if (type == nullptr || !type->is_string() || type->get<std::string>() != typeName(comps)) {
      error(tag + " has an unexpected type or component type");
      return false;
    }
    if (member(*a, "sparse") != nullptr) {
      error(tag + " is sparse (not supported)");
      return false;
    }
    std::uint64_t count = 0, byteOffset = 0;
    if (!member(*a, "count")) {
      error(tag + " has no count");
      return false;
    }
    if (!unsignedField(*a, "count", 0, tag, count) || !unsignedField(*a, "byteOffset", 0, tag, byteOffset))
      return false;
    const bool normalized = isNormalized(*a);
    const std::int64_t bvi = index(*a, "bufferView", tag);
    if (bvi == -2) return false;
    if (bvi < 0) {  // all zeros, per the glTF spec
      if (count > kMaxUnbackedCount) {
        error(tag + ": count " + std::to_string(count) + " without a bufferView is implausibly large");
        return false;
      }
      out.assign(std::size_t(count) * std::size_t(comps), 0.0);
      return true;
    }
    Bytes view;
    std::uint64_t stride = 0;
    if (!bufferView(bvi, tag, view, stride, use)) return false;
    const std::size_t cb = componentBytes(ct);
    const std::size_t elem = cb * std::size_t(comps);
    if (stride == 0) stride = elem;
    if (stride < elem) {
      error(tag + ": byteStride " + std::to_string(stride) + " is smaller than an element");
      return false;
    }
    const std::uint64_t len = view.size;
    if (count > 0 && (byteOffset > len || (count - 1) > (len - byteOffset) / stride ||
                      byteOffset + (count - 1) * stride + elem > len)) {
      error(tag + ": " + std::to_string(count) + " elements run past the end of bufferView " + std::to_string(bvi));
      return false;
    }
    out.assign(std::size_t(count) * std::size_t(comps), 0.0);
    const std::uint8_t* base = view.data + byteOffset;
    for (std::size_t k = 0; k < count; ++k)
      for (std::size_t c = 0; c < std::size_t(comps); ++c)
        out[k * std::size_t(comps) + c] = component(base + k * stride + c * cb, ct, normalized);
    return true;
  }

  // --- textures ------------------------------------------------------------------------------

  void ignoreTextureTransform() {
    if (warnedTextureTransform) return;
    warnedTextureTransform = true;
    diags.warning(name, "KHR_texture_transform is ignored");
  }

  // Mesh texture of the primitive's base colour, kNoTexture when it has none; `texCoord` is
  // the TEXCOORD set it uses, `doubleSided` its material's (glTF: false by default, and for
  // the default material of a primitive without one).
  std::uint32_t textureOf(const json& prim, std::uint64_t& texCoord, bool& doubleSided) {
    texCoord = 0;
    doubleSided = false;
    const std::int64_t mi = index(prim, "material", "primitive");
    if (mi < 0) return kNoTexture;
    if (std::size_t(mi) >= materials->size()) {
      error("material " + std::to_string(mi) + " does not exist");
      return kNoTexture;
    }
    const json* mat = element(*materials, mi, "material");
    if (mat == nullptr) return kNoTexture;
    if (const json* ds = member(*mat, "doubleSided")) {
      if (ds->is_boolean()) {
        doubleSided = ds->get<bool>();
      } else {
        // 0 / 1 (a writer without booleans) mean what they say; anything else the default.
        doubleSided = ds->is_number() && ds->get<double>() != 0;
        quirks.note("double_sided_not_boolean", "doubleSided",
                    "material " + std::to_string(mi) + " doubleSided is " + ds->dump() + ", not a boolean; read as " +
                        (doubleSided ? "true" : "false"));
      }
    }
    const json* pbr = member(*mat, "pbrMetallicRoughness");
    const json* info = pbr != nullptr ? member(*pbr, "baseColorTexture") : nullptr;
    if (info == nullptr) return kNoTexture;
    const std::string where = "material " + std::to_string(mi) + " baseColorTexture";
    const std::int64_t ti = index(*info, "index", where);
    if (ti == -2) return kNoTexture;
    if (ti < 0) {
      error(where + " has no index");
      return kNoTexture;
    }
    if (!unsignedField(*info, "texCoord", 0, where, texCoord)) return kNoTexture;
    if (const json* ext = member(*info, "extensions"); ext != nullptr && member(*ext, "KHR_texture_transform"))
      ignoreTextureTransform();
    if (std::size_t(ti) >= textures->size()) {
      error("texture " + std::to_string(ti) + " does not exist");
      return kNoTexture;
    }
    const json* tex = element(*textures, ti, "texture");
    if (tex == nullptr) return kNoTexture;
    const std::string texWhere = "texture " + std::to_string(ti);
    std::int64_t source = index(*tex, "source", texWhere);
    if (source == -2) return kNoTexture;
    if (const json* exts = member(*tex, "extensions"))
      for (const char* ext : {"EXT_texture_webp", "KHR_texture_basisu", "MSFT_texture_dds"})
        if (const json* e = member(*exts, ext); source < 0 && e != nullptr) {
          source = index(*e, "source", texWhere + " " + ext);
          if (source == -2) return kNoTexture;
        }
    if (source < 0 || std::size_t(source) >= images->size()) {
      error("texture " + std::to_string(ti) + " has no image (source " + std::to_string(source) + ")");
      return kNoTexture;
    }
    if (const auto it = textureOfImage.find(std::size_t(source)); it != textureOfImage.end()) return it->second;

    const std::string tag = "image " + std::to_string(source);
    const json* img = element(*images, source, "image");
    if (img == nullptr) return kNoTexture;
    Texture t;
    const std::int64_t bvi = index(*img, "bufferView", tag);
    if (bvi == -2) return kNoTexture;
    const json* uri = member(*img, "uri");
    if (bvi >= 0) {
      Bytes view;
      std::uint64_t stride = 0;
      if (!bufferView(bvi, tag, view, stride)) return kNoTexture;
      t.bytes.assign(view.data, view.data + view.size);
    } else if (uri != nullptr && uri->is_string()) {
      if (!loadUri(uri->get<std::string>(), tag, t.bytes)) return kNoTexture;
    }
    if (t.bytes.empty()) {
      error(tag + " is missing" + (uri != nullptr && uri->is_string() ? " ('" + uri->get<std::string>() + "' is empty)"
                                                                      : std::string(" (no bufferView or uri)")));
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
    if (t.format == ImageFormat::Jpeg) {
      std::uint32_t w = 0, h = 0;
      if (const std::string why = checkJpegDecodes(t.bytes.data(), t.bytes.size(), w, h); !why.empty()) {
        error(tag + " (JPEG) cannot be decoded cleanly: " + why);
        return kNoTexture;
      }
    }
    const auto id = static_cast<std::uint32_t>(mesh.textures.size());
    mesh.textures.push_back(std::move(t));
    textureOfImage[std::size_t(source)] = id;
    return id;
  }

  // --- primitives ----------------------------------------------------------------------------

  // Positions, uvs (may stay empty) and triangle-list indices of one primitive.
  struct Geometry {
    std::vector<double> positions, uvs;
    std::vector<std::uint32_t> indices;  // as listed by the primitive (mode applied later)
    bool indexed = false;
  };

  // Accessor index of attribute `key` of the primitive: -1 absent, -2 malformed (error given).
  std::int64_t attributeOf(const json& prim, const std::string& key) {
    const json* attrs = member(prim, "attributes");
    if (attrs == nullptr || !attrs->is_object()) {
      error("primitive without attributes");
      return -2;
    }
    return index(*attrs, key.c_str(), "primitive attributes");
  }

  bool readPlain(const json& prim, std::uint64_t texCoord, Geometry& g) {
    const std::int64_t pos = attributeOf(prim, "POSITION");
    if (pos == -2) return false;
    if (pos == -1) {
      error("primitive without POSITION");
      return false;
    }
    if (!readAccessor(pos, 3, "POSITION", g.positions)) return false;
    const std::string uvKey = "TEXCOORD_" + std::to_string(texCoord);
    const std::int64_t uv = attributeOf(prim, uvKey);
    if (uv == -2) return false;
    if (uv >= 0) {
      if (!readAccessor(uv, 2, "TEXCOORD", g.uvs)) return false;
      if (g.uvs.size() / 2 != g.positions.size() / 3) {
        error(uvKey + " count differs from POSITION count");
        return false;
      }
    }
    const std::int64_t ii = index(prim, "indices", "primitive");
    if (ii == -2) return false;
    if (ii >= 0) {
      const std::string tag = "indices accessor " + std::to_string(ii);
      std::uint64_t ct = 0;
      const json* a = accessor(ii, tag, ct);
      if (a == nullptr) return false;
      if (ct != kUByte && ct != kUShort && ct != kUInt) {
        error(tag + " is not an unsigned integer type");
        return false;
      }
      if (isNormalized(*a)) {
        error(tag + " is normalized");
        return false;
      }
      std::vector<double> idx;
      if (!readAccessor(ii, 1, "indices", idx)) return false;
      g.indices.reserve(idx.size());
      for (double v : idx) g.indices.push_back(static_cast<std::uint32_t>(v));
      g.indexed = true;
    }
    return true;
  }

#ifdef CITYLOD_HAVE_DRACO
  // KHR_draco_mesh_compression: positions, uvs and faces come from the Draco stream; the
  // primitive's own accessors (without bufferViews) only describe them and are not read.
  bool readDraco(const json& ext, std::uint64_t texCoord, Geometry& g) {
    const json* attrs = member(ext, "attributes");
    if (!ext.is_object() || member(ext, "bufferView") == nullptr || attrs == nullptr || !attrs->is_object()) {
      error("malformed KHR_draco_mesh_compression extension");
      return false;
    }
    const std::int64_t bvi = index(ext, "bufferView", "KHR_draco_mesh_compression");
    if (bvi < 0) return false;
    Bytes view;
    std::uint64_t stride = 0;
    if (!bufferView(bvi, "Draco", view, stride)) return false;
    draco::DecoderBuffer in;
    in.Init(reinterpret_cast<const char*>(view.data), view.size);
    draco::Decoder decoder;
    auto decoded = decoder.DecodeMeshFromBuffer(&in);
    if (!decoded.ok()) {
      error(std::string("Draco decoding failed: ") + decoded.status().error_msg());
      return false;
    }
    const std::unique_ptr<draco::Mesh> dm = std::move(decoded).value();
    if (!dm) {
      error("Draco decoding gave no mesh");
      return false;
    }
    auto attribute = [&](const std::string& key) -> const draco::PointAttribute* {
      const json* id = member(*attrs, key.c_str());
      std::uint64_t u = 0;
      if (id == nullptr ||
          !integer(*id, "KHR_draco_mesh_compression attributes", key.c_str(), std::numeric_limits<std::uint32_t>::max(), u))
        return nullptr;
      return dm->GetAttributeByUniqueId(static_cast<std::uint32_t>(u));
    };
    const draco::PointAttribute* pa = attribute("POSITION");
    if (failed) return false;
    if (pa == nullptr || pa->num_components() != 3) {
      error("Draco mesh has no 3-component POSITION attribute");
      return false;
    }
    const std::uint32_t n = dm->num_points();
    g.positions.resize(std::size_t(n) * 3);
    const draco::PointAttribute* ta = attribute("TEXCOORD_" + std::to_string(texCoord));
    if (failed) return false;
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

  void addPrimitive(const json& prim, const Mat4& datasetFromMesh, bool flip) {
    if (!prim.is_object()) {
      error("primitive is not a JSON object");
      return;
    }
    std::uint64_t mode = kModeTriangles;
    if (!unsignedField(prim, "mode", kModeTriangles, "primitive", mode)) return;
    if (mode != kModeTriangles && mode != kModeStrip && mode != kModeFan) {
      diags.warning(name, "primitive of mode " + std::to_string(mode) + " (points or lines) ignored");
      return;
    }
    std::uint64_t texCoord = 0;
    bool doubleSided = false;
    const std::uint32_t tex = textureOf(prim, texCoord, doubleSided);
    if (failed) return;
    ++trianglePrimitives;
    anyDoubleSided = anyDoubleSided || doubleSided;
    Geometry g;
    const json* exts = member(prim, "extensions");
    if (const json* d = exts != nullptr ? member(*exts, "KHR_draco_mesh_compression") : nullptr) {
#ifdef CITYLOD_HAVE_DRACO
      if (!readDraco(*d, texCoord, g)) return;
#else
      (void)d;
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
    if (mode == kModeTriangles) {
      if (ni % 3 != 0) diags.warning(name, "triangle index count not a multiple of 3; the rest ignored");
      tris.assign(g.indices.begin(), g.indices.begin() + std::ptrdiff_t(ni - ni % 3));
    } else {
      for (std::size_t i = 2; i < ni; ++i) {
        std::uint32_t a, b, c = g.indices[i];
        if (mode == kModeStrip) {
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

  // A node's numeric array member `key` of `n` numbers into `out`: false when absent; an error
  // (and false) when present but malformed.
  bool numbers(const json& node, const char* key, std::size_t n, std::int64_t index_, double* out) {
    const json* v = member(node, key);
    if (v == nullptr) return false;
    bool ok = v->is_array() && v->size() == n;
    for (std::size_t k = 0; ok && k < n; ++k) {
      ok = (*v)[k].is_number();
      if (ok) out[k] = (*v)[k].get<double>();
    }
    if (!ok) error("node " + std::to_string(index_) + " has a malformed " + key);
    return ok;
  }

  // The node's local transform (matrix, or T * R * S); false after an error.
  bool nodeMatrix(const json& n, std::int64_t i, Mat4& m) {
    m = kIdentity;
    if (member(n, "matrix") != nullptr) return numbers(n, "matrix", 16, i, m.data());
    double s[3], q[4], t[3];
    if (numbers(n, "scale", 3, i, s)) {
      m[0] = s[0];
      m[5] = s[1];
      m[10] = s[2];
    }
    if (failed) return false;
    if (numbers(n, "rotation", 4, i, q)) {
      const double x = q[0], y = q[1], z = q[2], w = q[3];
      const Mat4 r{1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w), 0,
                   2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w), 0,
                   2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y), 0,
                   0, 0, 0, 1};
      m = mul(r, m);
    }
    if (failed) return false;
    if (numbers(n, "translation", 3, i, t)) m = mul(translation(t[0], t[1], t[2]), m);
    return !failed;
  }

  // Child node indices of node `n`; false after an error.
  bool children(const json& n, std::int64_t i, std::vector<std::int64_t>& out) {
    return indexArray(n, "children", "node " + std::to_string(i), out);
  }

  void addNode(std::int64_t i, const Mat4& parent, int depth) {
    if (failed) return;
    if (i < 0 || std::size_t(i) >= nodes->size()) {
      error("node " + std::to_string(i) + " does not exist");
      return;
    }
    if (depth > kMaxNodeDepth) {
      error("node hierarchy deeper than " + std::to_string(kMaxNodeDepth) + " (cycle?)");
      return;
    }
    if (++nodeVisits > kMaxNodeVisits) {
      error("node hierarchy has more than " + std::to_string(kMaxNodeVisits) + " node instances");
      return;
    }
    const json* node = element(*nodes, i, "node");
    if (node == nullptr) return;
    Mat4 local;
    if (!nodeMatrix(*node, i, local)) return;
    const Mat4 m = mul(parent, local);
    if (!allFinite(m)) {
      error("node " + std::to_string(i) + " has a non-finite transform");
      return;
    }
    const std::int64_t mi = index(*node, "mesh", "node " + std::to_string(i));
    if (mi == -2) return;
    if (mi >= 0) {
      const json* gm = element(*meshes, mi, "mesh");
      if (gm == nullptr) return;
      const json* prims = member(*gm, "primitives");
      if (prims == nullptr || !prims->is_array()) {
        error("mesh " + std::to_string(mi) + " has no primitives array");
        return;
      }
      const bool flip = det3(m) < 0;  // mirrored: front faces turn clockwise
      for (const auto& prim : *prims) {
        addPrimitive(prim, m, flip);
        if (failed) return;
      }
    }
    std::vector<std::int64_t> kids;
    if (!children(*node, i, kids)) return;
    for (std::int64_t c : kids) addNode(c, m, depth + 1);
  }

  void run(const Mat4& datasetFromGltf) {
    if (!doc.is_object()) {
      error("glTF JSON is not a JSON object");
      return;
    }
    if (!topArray("accessors", accessors) || !topArray("bufferViews", bufferViews) || !topArray("buffers", buffers) ||
        !topArray("meshes", meshes) || !topArray("nodes", nodes) || !topArray("materials", materials) ||
        !topArray("textures", textures) || !topArray("images", images) || !topArray("scenes", scenes))
      return;
    noteUndeclaredExtensions();
    if (const json* req = member(doc, "extensionsRequired"))
      for (const auto& e : req->is_array() ? *req : emptyArray()) {
        if (!e.is_string()) continue;
        const std::string ext = e.get<std::string>();
        if (ext != "KHR_draco_mesh_compression" && ext != "KHR_mesh_quantization" && ext != "KHR_materials_unlit" &&
            ext != "KHR_texture_transform" && ext != "EXT_texture_webp")
          diags.warning(name, "required glTF extension " + ext + " is not understood; read as if absent");
        if (ext == "KHR_texture_transform") ignoreTextureTransform();
      }
    std::vector<std::int64_t> roots;
    if (!scenes->empty()) {
      std::int64_t s = index(doc, "scene", "glTF");
      if (s == -2) return;
      if (s < 0 || std::size_t(s) >= scenes->size()) s = 0;
      const json* scene = element(*scenes, s, "scene");
      if (scene == nullptr) return;
      if (!indexArray(*scene, "nodes", "scene " + std::to_string(s), roots)) return;
    } else {  // no scene: every node that is nobody's child
      std::vector<bool> child(nodes->size(), false);
      std::vector<std::int64_t> kids;
      for (std::size_t i = 0; i < nodes->size(); ++i) {
        const json& n = (*nodes)[i];
        if (!n.is_object()) continue;  // reported when visited
        if (!children(n, std::int64_t(i), kids)) return;
        for (std::int64_t c : kids)
          if (std::size_t(c) < child.size()) child[std::size_t(c)] = true;
      }
      for (std::size_t i = 0; i < child.size(); ++i)
        if (!child[i]) roots.push_back(std::int64_t(i));
    }
    for (std::int64_t r : roots) addNode(r, datasetFromGltf, 0);
    if (!anyUvs) mesh.uvs.clear();
    // Both sides are drawn when any primitive's material asks for it (a mesh has one flag);
    // primitives whose materials are all single-sided (glTF's default) give a culled mesh.
    if (trianglePrimitives > 0) mesh.doubleSided = anyDoubleSided;
  }

  // Extensions used on materials, textures, meshes, ... but missing from extensionsUsed
  // (KHR_materials_unlit is the usual one): the glTF is read as if they were declared, and
  // each is noted once.
  void noteUndeclaredExtensions() {
    std::set<std::string> declared;
    if (const json* used = member(doc, "extensionsUsed"); used != nullptr && used->is_array())
      for (const auto& e : *used)
        if (e.is_string()) declared.insert(e.get<std::string>());
    std::map<std::string, std::string> undeclared;  // extension -> where it is first used
    std::vector<std::pair<const json*, std::string>> stack{{&doc, std::string()}};
    while (!stack.empty()) {
      const auto [v, path] = stack.back();
      stack.pop_back();
      if (v->is_object()) {
        for (auto it = v->begin(); it != v->end(); ++it) {
          if (it.key() == "extras") continue;  // application data, not glTF
          if (it.key() == "extensions" && it->is_object()) {
            for (auto e = it->begin(); e != it->end(); ++e)
              if (!declared.count(e.key())) undeclared.emplace(e.key(), path.empty() ? "the glTF root" : path);
          }
          if (it->is_structured()) stack.push_back({&*it, path.empty() ? it.key() : path + "." + it.key()});
        }
      } else if (v->is_array()) {
        for (std::size_t k = 0; k < v->size(); ++k)
          if ((*v)[k].is_structured()) stack.push_back({&(*v)[k], path + "[" + std::to_string(k) + "]"});
      }
    }
    for (const auto& [ext, where] : undeclared)
      quirks.note("undeclared_extension", ext,
                  ext + " is used (" + where + ") but not listed in extensionsUsed; read as if it were");
  }
};

bool readGlb(const std::uint8_t* data, std::size_t size, const std::string& name, const std::string& baseDir,
             const Mat4& datasetFromGltf, const IngestOptions& options, Mesh& mesh, Diagnostics& diags,
             QuirkLog& quirks) {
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
  // Bytes after the GLB's own length (b3dm padding) are not part of it. Chunk lengths that are
  // not multiples of 4 come from older writers and are read as they are.
  GlbView glb;
  std::string err, misaligned;
  if (!parseGlb(data, length, glb, err, misaligned)) {
    diags.error(name, "malformed glTF binary: " + err);
    return false;
  }
  if (!misaligned.empty()) quirks.note("glb_chunk_misaligned", "", misaligned + "; read as it is");
  std::size_t jsonEnd = glb.json.size();
  while (jsonEnd > 0 && (glb.json[jsonEnd - 1] == ' ' || glb.json[jsonEnd - 1] == '\0')) --jsonEnd;
  json doc = json::parse(glb.json.begin(), glb.json.begin() + std::ptrdiff_t(jsonEnd), nullptr,
                         /*allow_exceptions=*/false);
  if (doc.is_discarded()) {
    diags.error(name, "glTF JSON could not be parsed");
    return false;
  }
  Reader r{name, baseDir, options, diags, doc, glb, mesh, quirks};
  try {
    r.run(datasetFromGltf);
  } catch (const std::exception& e) {  // a JSON type error missed above, or out of memory
    r.error(std::string("glTF could not be read: ") + e.what());
  }
  return !r.failed;
}

}  // namespace

std::string percentDecode(const std::string& s) {
  auto hex = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
  };
  std::string out;
  out.reserve(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '%' && i + 2 < s.size() && hex(s[i + 1]) >= 0 && hex(s[i + 2]) >= 0) {
      out.push_back(static_cast<char>(hex(s[i + 1]) * 16 + hex(s[i + 2])));
      i += 2;
    } else {
      out.push_back(s[i]);
    }
  }
  return out;
}

namespace {

bool readContentTolerant(const std::uint8_t* data, std::size_t size, const std::string& name, const std::string& baseDir,
                         const ContentPlacement& placement, const IngestOptions& options, Mesh& mesh,
                         Diagnostics& diags, QuirkLog& quirks) {
  if (size >= 4 && std::memcmp(data, "glTF", 4) == 0)
    return readGlb(data, size, name, baseDir, mul(placement.datasetFromTile, placement.gltfUpFix), options, mesh,
                   diags, quirks);
  if (size >= 4)
    for (const auto& [magic, what] : {std::pair{"pnts", "a point cloud (pnts)"}, std::pair{"i3dm", "instanced models (i3dm)"},
                                      std::pair{"cmpt", "a composite (cmpt)"}})
      if (std::memcmp(data, magic, 4) == 0) {
        diags.error(name, std::string("content is ") + what + ", not a b3dm or glb mesh");
        return false;
      }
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
  if (28 + ftJson + ftBin + btJson + btBin > size) {
    diags.error(name, "b3dm feature/batch table lengths (" + std::to_string(ftJson) + ", " + std::to_string(ftBin) +
                          ", " + std::to_string(btJson) + ", " + std::to_string(btBin) + ") run past the end of the " +
                          std::to_string(size) + "-byte file");
    return false;
  }
  // Sections off the 8-byte grid (older writers) are read as they are, noted as a quirk.
  B3dmView b3dm;
  std::string err, misaligned;
  if (!parseB3dm(data, size, b3dm, err, misaligned)) {
    diags.error(name, "malformed b3dm: " + err);
    return false;
  }
  if (!misaligned.empty()) quirks.note("b3dm_misaligned", "", misaligned + "; read as it is");
  Mat4 tileFromGltf = placement.gltfUpFix;
  if (!b3dm.featureTableJson.empty()) {
    const auto ft = nlohmann::json::parse(b3dm.featureTableJson, nullptr, /*allow_exceptions=*/false);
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
      } else if (rtc->is_object() && rtc->contains("byteOffset")) {
        std::uint64_t off = 0;
        std::string why;
        if (!jsonInteger((*rtc)["byteOffset"], "b3dm feature table RTC_CENTER", "byteOffset", kMaxUnsigned, off, quirks,
                         why)) {
          diags.error(name, why);
          return false;
        }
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
  return readGlb(data + b3dm.glbOffset, b3dm.glbSize, name, baseDir, mul(placement.datasetFromTile, tileFromGltf),
                 options, mesh, diags, quirks);
}

}  // namespace

bool readContent(const std::uint8_t* data, std::size_t size, const std::string& name, const std::string& baseDir,
                 const ContentPlacement& placement, const IngestOptions& options, Mesh& mesh, Diagnostics& diags) {
  mesh = Mesh{};
  QuirkLog quirks;
  const bool ok = readContentTolerant(data, size, name, baseDir, placement, options, mesh, diags, quirks);
  quirks.flush(diags, name);  // one warning per kind of quirk, also on a failed tile
  return ok;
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

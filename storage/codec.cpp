// Record codecs (layouts in storage/README.md). Writer and Reader below are the only code that
// touches bytes; every record is a fixed sequence of their calls, so encoder and decoder of a
// record read side by side.
#include "storage/codec.h"

#include "storage/hash.h"

#include <algorithm>
#include <bit>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <type_traits>

namespace citylod::codec {

namespace {

struct Tag {
  const char* name;  ///< record type, for messages
  char c[3];
};
constexpr Tag kNodeTag{"NodeInfo", {'N', 'O', 'D'}};
constexpr Tag kMeshTag{"Mesh", {'M', 'S', 'H'}};
constexpr Tag kTextureTag{"Texture", {'T', 'E', 'X'}};
constexpr Tag kSourceTag{"SourceRecord", {'S', 'R', 'C'}};
constexpr Tag kDoneTag{"DoneRecord", {'D', 'O', 'N'}};
constexpr Tag kFailureTag{"Failure", {'F', 'A', 'I'}};
constexpr Tag kMetaTag{"Meta", {'M', 'E', 'T'}};

// Size in bytes of one Texture's metadata in a Mesh record: format u8, width u32, height u32,
// channels u8, byte count u64.
constexpr std::size_t kTextureMetaSize = 1 + 4 + 4 + 1 + 8;
// Mesh record flags (the record's last byte).
constexpr std::uint8_t kMeshDoubleSided = 1;
constexpr std::uint8_t kMeshTexturesFilled = 2;

class Writer {
 public:
  explicit Writer(const Tag& tag, std::size_t reserve = 64) {
    out_.reserve(reserve + 4);
    for (char ch : tag.c) out_.push_back(std::uint8_t(ch));
    out_.push_back(kRecordVersion);
  }
  void u8(std::uint8_t v) { out_.push_back(v); }
  void u16(std::uint16_t v) { uint(v, 2); }
  void u32(std::uint32_t v) { uint(v, 4); }
  void u64(std::uint64_t v) { uint(v, 8); }
  void f64(double v) { u64(std::bit_cast<std::uint64_t>(v)); }
  void raw(const void* p, std::size_t n) {
    const auto* b = static_cast<const std::uint8_t*>(p);
    out_.insert(out_.end(), b, b + n);
  }
  void str(std::string_view s) {
    if (s.size() > std::numeric_limits<std::uint32_t>::max())
      throw std::length_error("codec: string longer than 4 GiB");
    u32(std::uint32_t(s.size()));
    raw(s.data(), s.size());
  }
  void key(const TileKey& k) {
    const auto e = k.encode();
    raw(e.data(), e.size());
  }
  void box(const Box3& b) {
    for (double v : b.min) f64(v);
    for (double v : b.max) f64(v);
  }
  /// An array of little-endian numbers, bulk-copied on little-endian hosts.
  template <class T>
  void array(const std::vector<T>& v) {
    static_assert(std::is_arithmetic_v<T>);
    if constexpr (std::endian::native == std::endian::little) {
      raw(v.data(), v.size() * sizeof(T));
    } else {
      for (T x : v) {
        if constexpr (std::is_same_v<T, double>) f64(x);
        else if constexpr (std::is_same_v<T, float>) u32(std::bit_cast<std::uint32_t>(x));
        else uint(std::uint64_t(x), sizeof(T));
      }
    }
  }
  Bytes take() { return std::move(out_); }

 private:
  void uint(std::uint64_t v, int n) {
    for (int i = 0; i < n; ++i) out_.push_back(std::uint8_t(v >> (8 * i)));
  }
  Bytes out_;
};

class Reader {
 public:
  Reader(const Tag& tag, ByteView in) : tag_(tag), in_(in) {
    need(4, "header");
    if (std::memcmp(in_.data(), tag.c, 3) != 0) {
      std::string got;
      for (int i = 0; i < 3; ++i) {
        const auto ch = in_[std::size_t(i)];
        got += (ch >= 0x20 && ch < 0x7f) ? char(ch) : '?';
      }
      fail("bad magic '" + got + "', expected '" + std::string(tag.c, 3) + "'");
    }
    if (in_[3] != kRecordVersion)
      fail("unsupported version " + std::to_string(in_[3]) + " (this build reads version " +
           std::to_string(kRecordVersion) + ")");
    pos_ = 4;
  }

  std::uint8_t u8() { return std::uint8_t(uint(1, "u8")); }
  std::uint16_t u16() { return std::uint16_t(uint(2, "u16")); }
  std::uint32_t u32() { return std::uint32_t(uint(4, "u32")); }
  std::uint64_t u64() { return uint(8, "u64"); }
  double f64() { return std::bit_cast<double>(u64()); }
  std::string str(const char* what) {
    const std::uint32_t n = u32();
    need(n, what);
    std::string s(reinterpret_cast<const char*>(in_.data() + pos_), n);
    pos_ += n;
    return s;
  }
  TileKey key() {
    need(kTileKeySize, "tile key");
    const TileKey k = decodeTileKey(in_.subspan(pos_, kTileKeySize));
    pos_ += kTileKeySize;
    return k;
  }
  Box3 box() {
    Box3 b;
    for (double& v : b.min) v = f64();
    for (double& v : b.max) v = f64();
    return b;
  }
  /// A count that is followed by `count` items of at least `itemBytes` bytes each: rejected
  /// before anything is allocated when the remaining input cannot hold them.
  std::size_t count64(std::size_t itemBytes, const char* what) {
    const std::uint64_t n = u64();
    checkCount(n, itemBytes, what);
    return std::size_t(n);
  }
  std::size_t count32(std::size_t itemBytes, const char* what) {
    const std::uint32_t n = u32();
    checkCount(n, itemBytes, what);
    return std::size_t(n);
  }
  template <class T>
  void array(std::vector<T>& v, std::size_t n, const char* what) {
    static_assert(std::is_arithmetic_v<T>);
    need(n * sizeof(T), what);  // n was bounded by count*(), so no overflow
    v.resize(n);
    if constexpr (std::endian::native == std::endian::little) {
      if (n) std::memcpy(v.data(), in_.data() + pos_, n * sizeof(T));
      pos_ += n * sizeof(T);
    } else {
      for (T& x : v) {
        if constexpr (std::is_same_v<T, double>) x = f64();
        else if constexpr (std::is_same_v<T, float>) x = std::bit_cast<float>(u32());
        else x = T(uint(sizeof(T), what));
      }
    }
  }
  void bytes(std::vector<std::uint8_t>& v, std::size_t n, const char* what) { array(v, n, what); }

  /// Every record ends exactly where its layout says.
  void end() {
    if (pos_ != in_.size())
      fail(std::to_string(in_.size() - pos_) + " trailing bytes after offset " + std::to_string(pos_));
  }

  [[noreturn]] void fail(const std::string& msg) const {
    throw StoreError("codec: " + std::string(tag_.name) + " record: " + msg);
  }

 private:
  void need(std::size_t n, const char* what) const {
    if (in_.size() - pos_ < n)
      fail("truncated: " + std::string(what) + " needs " + std::to_string(n) + " bytes at offset " +
           std::to_string(pos_) + ", " + std::to_string(in_.size() - pos_) + " left");
  }
  void checkCount(std::uint64_t n, std::size_t itemBytes, const char* what) const {
    if (itemBytes && n > (in_.size() - pos_) / itemBytes)
      fail("truncated or corrupt: " + std::string(what) + " count " + std::to_string(n) +
           " needs more than the " + std::to_string(in_.size() - pos_) + " bytes left at offset " +
           std::to_string(pos_));
  }
  std::uint64_t uint(int n, const char* what) {
    need(std::size_t(n), what);
    std::uint64_t v = 0;
    for (int i = 0; i < n; ++i) v |= std::uint64_t(in_[pos_ + std::size_t(i)]) << (8 * i);
    pos_ += std::size_t(n);
    return v;
  }

  const Tag& tag_;
  ByteView in_;
  std::size_t pos_ = 0;
};

ImageFormat checkedFormat(Reader& r) {
  const std::uint8_t f = r.u8();
  if (f > std::uint8_t(ImageFormat::Webp)) r.fail("unknown image format " + std::to_string(f));
  return ImageFormat(f);
}

}  // namespace

// ---- NodeInfo ----------------------------------------------------------------------------

Bytes encodeNodeInfo(const NodeInfo& n) {
  Writer w(kNodeTag, 9 + 8 + 96 + 8 + 8 + 4 + 8 + 1 + 4 + n.source.size());
  w.key(n.key);
  w.f64(n.geometricError);
  w.box(n.contentBounds);
  w.box(n.subtreeBounds);
  w.u64(n.triangles);
  w.u64(n.sourceTriangles);
  w.u32(n.textureCount);
  w.u64(n.texels);
  w.u8(n.childMask);
  w.str(n.source);
  return w.take();
}

NodeInfo decodeNodeInfo(ByteView bytes) {
  Reader r(kNodeTag, bytes);
  NodeInfo n;
  n.key = r.key();
  n.geometricError = r.f64();
  n.contentBounds = r.box();
  n.subtreeBounds = r.box();
  n.triangles = r.u64();
  n.sourceTriangles = r.u64();
  n.textureCount = r.u32();
  n.texels = r.u64();
  n.childMask = r.u8();
  n.source = r.str("source");
  r.end();
  return n;
}

// ---- Mesh --------------------------------------------------------------------------------

Bytes encodeMesh(const Mesh& m) {
  if (m.textures.size() > std::numeric_limits<std::uint32_t>::max())
    throw std::length_error("codec: more than 2^32 textures");
  const std::size_t size = 5 * 8 + 4 + m.positions.size() * 8 + m.uvs.size() * 4 +
                           (m.indices.size() + m.faceTexture.size() + m.faceChart.size()) * 4 +
                           m.textures.size() * kTextureMetaSize + 1;
  Writer w(kMeshTag, size);
  w.u64(m.positions.size());
  w.u64(m.uvs.size());
  w.u64(m.indices.size());
  w.u64(m.faceTexture.size());
  w.u64(m.faceChart.size());
  w.u32(std::uint32_t(m.textures.size()));
  w.array(m.positions);
  w.array(m.uvs);
  w.array(m.indices);
  w.array(m.faceTexture);
  w.array(m.faceChart);
  for (const Texture& t : m.textures) {
    w.u8(std::uint8_t(t.format));
    w.u32(t.width);
    w.u32(t.height);
    w.u8(t.channels);
    w.u64(t.bytes.size());
  }
  w.u8(std::uint8_t((m.doubleSided ? kMeshDoubleSided : 0) | (m.texturesFilled ? kMeshTexturesFilled : 0)));
  return w.take();
}

namespace {
Mesh decodeMeshImpl(ByteView bytes, std::vector<std::uint64_t>* sizes) {
  Reader r(kMeshTag, bytes);
  // Counts come first, so bound each by the bytes left (a loose bound; the exact check is
  // the array read itself).
  const std::size_t nPos = r.count64(8, "positions");
  const std::size_t nUv = r.count64(4, "uvs");
  const std::size_t nIdx = r.count64(4, "indices");
  const std::size_t nFt = r.count64(4, "faceTexture");
  const std::size_t nFc = r.count64(4, "faceChart");
  const std::size_t nTex = r.count32(kTextureMetaSize, "textures");
  Mesh m;
  r.array(m.positions, nPos, "positions");
  r.array(m.uvs, nUv, "uvs");
  r.array(m.indices, nIdx, "indices");
  r.array(m.faceTexture, nFt, "faceTexture");
  r.array(m.faceChart, nFc, "faceChart");
  m.textures.resize(nTex);
  if (sizes) sizes->resize(nTex);
  for (std::size_t i = 0; i < nTex; ++i) {
    Texture& t = m.textures[i];
    t.format = checkedFormat(r);
    t.width = r.u32();
    t.height = r.u32();
    t.channels = r.u8();
    const std::uint64_t n = r.u64();
    if (sizes) (*sizes)[i] = n;
  }
  const std::uint8_t flags = r.u8();
  if (flags & ~(kMeshDoubleSided | kMeshTexturesFilled)) r.fail("unknown mesh flags " + std::to_string(flags));
  m.doubleSided = (flags & kMeshDoubleSided) != 0;
  m.texturesFilled = (flags & kMeshTexturesFilled) != 0;
  r.end();
  return m;
}
}  // namespace

Mesh decodeMesh(ByteView bytes) { return decodeMeshImpl(bytes, nullptr); }

std::vector<std::uint64_t> decodeMeshTextureSizes(ByteView bytes) {
  std::vector<std::uint64_t> sizes;
  decodeMeshImpl(bytes, &sizes);
  return sizes;
}

// ---- Texture -----------------------------------------------------------------------------

Bytes encodeTexture(const Texture& t) {
  Writer w(kTextureTag, 1 + 4 + 4 + 1 + 8 + t.bytes.size());
  w.u8(std::uint8_t(t.format));
  w.u32(t.width);
  w.u32(t.height);
  w.u8(t.channels);
  w.u64(t.bytes.size());
  w.array(t.bytes);
  return w.take();
}

Texture decodeTexture(ByteView bytes) {
  Reader r(kTextureTag, bytes);
  Texture t;
  t.format = checkedFormat(r);
  t.width = r.u32();
  t.height = r.u32();
  t.channels = r.u8();
  const std::size_t n = r.count64(1, "texture bytes");
  r.bytes(t.bytes, n, "texture bytes");
  r.end();
  return t;
}

// ---- SourceRecord ------------------------------------------------------------------------

Bytes encodeSource(const SourceRecord& s) {
  if (s.files.size() > std::numeric_limits<std::uint32_t>::max())
    throw std::length_error("codec: more than 2^32 files");
  Writer w(kSourceTag, 9 + 4 + s.name.size() + 4 + s.format.size() + 4 + 8 + 64 * s.files.size());
  w.key(s.key);
  w.str(s.name);
  w.str(s.format);
  w.u32(std::uint32_t(s.files.size()));
  for (const std::string& f : s.files) w.str(f);
  w.u64(s.inputBytes);
  return w.take();
}

SourceRecord decodeSource(ByteView bytes) {
  Reader r(kSourceTag, bytes);
  SourceRecord s;
  s.key = r.key();
  s.name = r.str("name");
  s.format = r.str("format");
  const std::size_t n = r.count32(4, "files");
  s.files.reserve(n);
  for (std::size_t i = 0; i < n; ++i) s.files.push_back(r.str("file"));
  s.inputBytes = r.u64();
  r.end();
  return s;
}

// ---- DoneRecord, failures, meta ----------------------------------------------------------

Bytes encodeDone(const DoneRecord& d) {
  Writer w(kDoneTag, 4 + d.configHash.size() + 24 + 4 + d.inputStamp.size());
  w.str(d.configHash);
  w.u64(d.outputBytes);
  w.u64(d.inputHash);
  w.u64(d.outputHash);
  w.str(d.inputStamp);
  return w.take();
}

DoneRecord decodeDone(ByteView bytes) {
  Reader r(kDoneTag, bytes);
  DoneRecord d;
  d.configHash = r.str("configHash");
  d.outputBytes = r.u64();
  d.inputHash = r.u64();
  d.outputHash = r.u64();
  d.inputStamp = r.str("inputStamp");
  r.end();
  return d;
}

Bytes encodeFailure(std::string_view message) {
  Writer w(kFailureTag, 4 + message.size());
  w.str(message);
  return w.take();
}

std::string decodeFailure(ByteView bytes) {
  Reader r(kFailureTag, bytes);
  std::string s = r.str("message");
  r.end();
  return s;
}

Bytes encodeMeta(std::string_view value) {
  Writer w(kMetaTag, 4 + value.size());
  w.str(value);
  return w.take();
}

std::string decodeMeta(ByteView bytes) {
  Reader r(kMetaTag, bytes);
  std::string s = r.str("value");
  r.end();
  return s;
}

// ---- seals ---------------------------------------------------------------------------

namespace {
constexpr std::uint64_t kSealSeed = 0x7265636f72647333ull;  // "recordS3"
}

std::uint64_t sealOf(std::string_view db, ByteView key, ByteView record) {
  Hash64 h(kSealSeed);
  h.str(db).u64(key.size()).bytes(key.data(), key.size()).u64(record.size()).bytes(record.data(), record.size());
  return h.digest();
}

Bytes seal(std::string_view db, ByteView key, Bytes record) {
  const std::uint64_t c = sealOf(db, key, record);
  for (int i = 0; i < 8; ++i) record.push_back(std::uint8_t(c >> (8 * i)));
  return record;
}

std::uint64_t storedSeal(ByteView stored) {
  std::uint64_t c = 0;
  for (std::size_t i = 0; i < kSealSize; ++i) c |= std::uint64_t(stored[stored.size() - kSealSize + i]) << (8 * i);
  return c;
}

bool sealChecks(std::string_view db, ByteView key, ByteView stored) {
  return stored.size() >= kSealSize && storedSeal(stored) == sealOf(db, key, stored.first(stored.size() - kSealSize));
}

ByteView unseal(std::string_view db, ByteView key, ByteView stored) {
  if (stored.size() < kSealSize)
    throw StoreError("value of " + std::to_string(stored.size()) + " bytes, shorter than its checksum");
  if (!sealChecks(db, key, stored)) throw StoreError("checksum mismatch");
  return stored.first(stored.size() - kSealSize);
}

std::optional<std::string> legacyStoreFormat(ByteView b) {
  if (b.size() < 8 || b[0] != 'M' || b[1] != 'E' || b[2] != 'T' || b[3] == 0 || b[3] >= kRecordVersion) return std::nullopt;
  std::uint32_t n = 0;
  for (int i = 3; i >= 0; --i) n = (n << 8) | b[4 + std::size_t(i)];
  if (n == 0 || n > 16 || b.size() != 8 + std::size_t(n)) return std::nullopt;
  std::string s(reinterpret_cast<const char*>(b.data() + 8), n);
  if (!std::all_of(s.begin(), s.end(), [](char ch) { return ch >= '0' && ch <= '9'; })) return std::nullopt;
  return s;
}

// ---- keys --------------------------------------------------------------------------------

std::array<std::uint8_t, kTextureKeySize> textureKey(const TileKey& key, std::uint16_t index) {
  std::array<std::uint8_t, kTextureKeySize> k{};
  const auto e = key.encode();
  std::memcpy(k.data(), e.data(), kTileKeySize);
  k[9] = std::uint8_t(index >> 8);
  k[10] = std::uint8_t(index);
  return k;
}

Bytes stageKey(std::string_view stage, const TileKey& key) {
  if (stage.empty() || stage.find('\0') != std::string_view::npos)
    throw std::invalid_argument("tile store: stage name must be non-empty and hold no NUL byte");
  Bytes k(stage.begin(), stage.end());
  k.push_back(0);
  const auto e = key.encode();
  k.insert(k.end(), e.begin(), e.end());
  return k;
}

std::pair<std::string, TileKey> decodeStageKey(ByteView bytes) {
  if (bytes.size() < kTileKeySize + 2 || bytes[bytes.size() - kTileKeySize - 1] != 0)
    throw StoreError("codec: stage key of " + std::to_string(bytes.size()) +
                     " bytes is not <stage> 0x00 <9-byte tile key>");
  const std::size_t n = bytes.size() - kTileKeySize - 1;
  std::string stage(reinterpret_cast<const char*>(bytes.data()), n);
  if (stage.find('\0') != std::string::npos) throw StoreError("codec: stage key holds two NUL bytes");
  return {std::move(stage), decodeTileKey(bytes.subspan(n + 1))};
}

TileKey decodeTileKey(ByteView bytes) {
  if (bytes.size() != kTileKeySize)
    throw StoreError("codec: tile key of " + std::to_string(bytes.size()) + " bytes, expected 9");
  if (bytes[8] > TileKey::kMaxLevel)
    throw StoreError("codec: tile key level " + std::to_string(bytes[8]) + " exceeds " +
                     std::to_string(TileKey::kMaxLevel));
  const TileKey k = TileKey::decode(bytes.data());
  // Canonical form only: the Morton bits below the node's level must be zero.
  const auto e = k.encode();
  if (std::memcmp(e.data(), bytes.data(), kTileKeySize) != 0)
    throw StoreError("codec: tile key has Morton bits set below its level " + std::to_string(k.level));
  return k;
}

}  // namespace citylod::codec

// Record codecs: bit-exact round trips, the documented byte layout, and rejection of every
// malformed input with StoreError (never a crash, an out-of-bounds read or a huge allocation).
#include "storage/codec.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <functional>

#include "storage/hash.h"
#include "test_util.h"

namespace citylod {
namespace {

using codec::Bytes;
using codec::ByteView;
using namespace citylod::test;

SourceRecord makeSource() {
  SourceRecord s;
  s.key = {12, 1234, 3071};
  s.name = "Tile_+012_+034";
  s.format = "osgb";
  s.files = {"/data/production5/Data/Tile_+012_+034/Tile_+012_+034.osgb", "", "/x/\xE4\xB8\xAD.osgb"};
  s.inputBytes = 0xFEDCBA9876543210ull;
  return s;
}

/// One real encoded record of every type, with a decoder that throws on bad input.
struct Sample {
  const char* name;
  Bytes bytes;
  std::function<void(ByteView)> decode;
};

std::vector<Sample> samples() {
  std::mt19937_64 rng(7);
  const Mesh mesh = makeMesh(rng, 12, 3, 20);
  const NodeInfo node = makeNode({5, 17, 9}, mesh);
  return {
      {"NodeInfo", codec::encodeNodeInfo(node), [](ByteView b) { codec::decodeNodeInfo(b); }},
      {"Mesh", codec::encodeMesh(mesh), [](ByteView b) { codec::decodeMesh(b); }},
      {"MeshSizes", codec::encodeMesh(mesh), [](ByteView b) { codec::decodeMeshTextureSizes(b); }},
      {"Texture", codec::encodeTexture(mesh.textures[0]), [](ByteView b) { codec::decodeTexture(b); }},
      {"Source", codec::encodeSource(makeSource()), [](ByteView b) { codec::decodeSource(b); }},
      {"Done", codec::encodeDone({"cfg-hash", 99}), [](ByteView b) { codec::decodeDone(b); }},
      {"Failure", codec::encodeFailure("bad tile"), [](ByteView b) { codec::decodeFailure(b); }},
      {"Meta", codec::encodeMeta("value"), [](ByteView b) { codec::decodeMeta(b); }},
  };
}

TEST(Codec, NodeInfoRoundTripIsBitExact) {
  std::mt19937_64 rng(1);
  const Mesh mesh = makeMesh(rng, 50, 2);
  NodeInfo n = makeNode({17, 70000, 131071}, mesh, "Tile_+001_+002;Tile_+001_+003");
  n.geometricError = -0.0;
  const NodeInfo back = codec::decodeNodeInfo(codec::encodeNodeInfo(n));
  expectSameNode(n, back);

  NodeInfo empty;  // default NodeInfo: empty boxes (max / lowest doubles), empty source
  empty.key = {0, 0, 0};
  const NodeInfo emptyBack = codec::decodeNodeInfo(codec::encodeNodeInfo(empty));
  expectSameNode(empty, emptyBack);
  EXPECT_TRUE(emptyBack.contentBounds.empty()) << "an empty box must stay empty";
}

TEST(Codec, MeshRoundTripIsBitExactAndCarriesTextureMetadataOnly) {
  std::mt19937_64 rng(2);
  const Mesh mesh = makeMesh(rng, 200, 4, 1000);
  const Bytes bytes = codec::encodeMesh(mesh);
  // Exact size from the README layout: no texture bytes in the mesh record.
  const std::size_t want = 4 + 5 * 8 + 4 + mesh.positions.size() * 8 + mesh.uvs.size() * 4 +
                           (mesh.indices.size() + mesh.faceTexture.size() + mesh.faceChart.size()) * 4 +
                           mesh.textures.size() * 18 + 1;
  EXPECT_EQ(bytes.size(), want);
  const Mesh back = codec::decodeMesh(bytes);
  expectSameMesh(mesh, back, /*withBytes=*/false);
  EXPECT_TRUE(back.doubleSided);
  EXPECT_EQ(bytes.back(), 1) << "flags byte: bit 0 = doubleSided";
  const auto sizes = codec::decodeMeshTextureSizes(bytes);
  ASSERT_EQ(sizes.size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) EXPECT_EQ(sizes[i], mesh.textures[i].bytes.size());
}

TEST(Codec, MeshSidednessRoundTripsAndUnknownFlagsAreRefused) {
  std::mt19937_64 rng(5);
  Mesh mesh = makeMesh(rng, 20, 1, 100);
  mesh.doubleSided = false;
  Bytes bytes = codec::encodeMesh(mesh);
  EXPECT_EQ(bytes.back(), 0);
  EXPECT_FALSE(codec::decodeMesh(bytes).doubleSided);
  EXPECT_FALSE(codec::decodeMesh(bytes).texturesFilled);
  mesh.texturesFilled = true;
  bytes = codec::encodeMesh(mesh);
  EXPECT_EQ(bytes.back(), 2) << "flags byte: bit 1 = texturesFilled";
  EXPECT_TRUE(codec::decodeMesh(bytes).texturesFilled);
  EXPECT_FALSE(codec::decodeMesh(bytes).doubleSided);
  bytes.back() = 0x81;
  try {
    codec::decodeMesh(bytes);
    FAIL() << "unknown flags accepted";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("unknown mesh flags 129"), std::string::npos) << e.what();
  }
}

TEST(Codec, EmptyMeshRoundTrips) {
  const Mesh back = codec::decodeMesh(codec::encodeMesh(Mesh{}));
  EXPECT_TRUE(back.positions.empty() && back.uvs.empty() && back.indices.empty() &&
              back.faceTexture.empty() && back.faceChart.empty() && back.textures.empty());
}

TEST(Codec, TextureSourceDoneFailureMetaRoundTrip) {
  std::mt19937_64 rng(3);
  const Texture t = makeTexture(rng, 5000, ImageFormat::Webp);
  const Texture tb = codec::decodeTexture(codec::encodeTexture(t));
  expectSameTextureMeta(t, tb);
  EXPECT_EQ(t.bytes, tb.bytes);

  const SourceRecord s = makeSource();
  const SourceRecord sb = codec::decodeSource(codec::encodeSource(s));
  EXPECT_EQ(sb.key, s.key);
  EXPECT_EQ(sb.name, s.name);
  EXPECT_EQ(sb.format, s.format);
  EXPECT_EQ(sb.files, s.files);
  EXPECT_EQ(sb.inputBytes, s.inputBytes);

  const DoneRecord d{"sha256:abc", 1ull << 40};
  const DoneRecord db = codec::decodeDone(codec::encodeDone(d));
  EXPECT_EQ(db.configHash, d.configHash);
  EXPECT_EQ(db.outputBytes, d.outputBytes);
  const DoneRecord e{"h", 7, 0xdeadbeefcafef00dull, 42, std::string("st\0mp", 5)};
  const DoneRecord eb = codec::decodeDone(codec::encodeDone(e));
  EXPECT_EQ(eb.inputHash, e.inputHash);
  EXPECT_EQ(eb.outputHash, e.outputHash);
  EXPECT_EQ(eb.inputStamp, e.inputStamp);

  const std::string binary("a\0b\xff", 4);
  EXPECT_EQ(codec::decodeFailure(codec::encodeFailure(binary)), binary);
  EXPECT_EQ(codec::decodeMeta(codec::encodeMeta(binary)), binary);
  EXPECT_EQ(codec::decodeMeta(codec::encodeMeta("")), "");
}

TEST(Codec, LayoutIsTagVersionThenLittleEndianPayload) {
  // storage/README.md, DoneRecord: "DON" 0x03, u32 length, hash bytes, u64 outputBytes,
  // u64 inputHash, u64 outputHash, u32 length, stamp bytes.
  const Bytes got = codec::encodeDone({"ab", 0x0102030405060708ull, 0x11, 0x2200000000000000ull, "xy"});
  const Bytes want = {'D', 'O', 'N', 3, 2, 0, 0, 0, 'a', 'b', 8, 7, 6, 5, 4, 3, 2, 1, 0x11, 0, 0, 0, 0, 0, 0, 0,
                      0,   0,   0,   0, 0, 0, 0, 0x22, 2, 0, 0, 0, 'x', 'y'};
  EXPECT_EQ(got, want);
  for (const Sample& s : samples()) {
    ASSERT_GE(s.bytes.size(), 4u) << s.name;
    EXPECT_EQ(s.bytes[3], codec::kRecordVersion) << s.name << ": byte 3 is the version";
  }
  const Bytes node = codec::encodeNodeInfo(makeNode({3, 1, 2}, Mesh{}));
  const auto key = TileKey{3, 1, 2}.encode();
  EXPECT_TRUE(std::equal(key.begin(), key.end(), node.begin() + 4)) << "NodeInfo: the key follows the header";
}

TEST(Codec, RejectsEveryTruncation) {
  for (const Sample& s : samples()) {
    s.decode(s.bytes);  // the whole record decodes
    for (std::size_t n = 0; n < s.bytes.size(); ++n) {
      // A copy of exactly n bytes, so a read past the end would be caught by sanitizers.
      const Bytes cut(s.bytes.begin(), s.bytes.begin() + std::ptrdiff_t(n));
      EXPECT_THROW(s.decode(cut), StoreError) << s.name << " truncated to " << n << " of " << s.bytes.size();
    }
  }
}

TEST(Codec, RejectsTrailingBytes) {
  for (const Sample& s : samples()) {
    Bytes longer = s.bytes;
    longer.push_back(0);
    EXPECT_THROW(s.decode(longer), StoreError) << s.name;
  }
}

TEST(Codec, RejectsWrongMagicAndVersionWithClearMessage) {
  const Bytes mesh = codec::encodeMesh(Mesh{});
  try {
    codec::decodeNodeInfo(mesh);
    FAIL() << "a Mesh record decoded as NodeInfo";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("bad magic 'MSH', expected 'NOD'"), std::string::npos) << e.what();
  }
  Bytes other = mesh;
  other[3] = codec::kRecordVersion + 1;
  const std::string version = std::to_string(codec::kRecordVersion + 1);
  try {
    codec::decodeMesh(other);
    FAIL() << "version " << version << " accepted";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("unsupported version " + version), std::string::npos) << e.what();
  }
}

TEST(Codec, RejectsHugeCountsWithoutAllocating) {
  Bytes mesh = codec::encodeMesh(Mesh{});
  // positions count (u64 at offset 4) set to 2^60: would be 8 EiB.
  mesh[4 + 7] = 0x10;
  EXPECT_THROW(codec::decodeMesh(mesh), StoreError);
  Bytes tex = codec::encodeTexture(Texture{});
  tex[4 + 10 + 7] = 0xFF;  // byte count u64 at offset 14
  EXPECT_THROW(codec::decodeTexture(tex), StoreError);
  Bytes src = codec::encodeSource(SourceRecord{});
  // files count u32 after key(9) + two empty strings (4+4): offset 4+9+8 = 21.
  src[21 + 3] = 0xFF;
  EXPECT_THROW(codec::decodeSource(src), StoreError);
}

TEST(Codec, RejectsUnknownImageFormat) {
  Bytes tex = codec::encodeTexture(Texture{});
  tex[4] = 9;
  EXPECT_THROW(codec::decodeTexture(tex), StoreError);
  std::mt19937_64 rng(4);
  Bytes mesh = codec::encodeMesh(makeMesh(rng, 1, 1, 1));
  // The last texture metadata starts 18 bytes before the flags byte with its format byte.
  mesh[mesh.size() - 19] = 200;
  EXPECT_THROW(codec::decodeMesh(mesh), StoreError);
}

TEST(Codec, SurvivesRandomCorruption) {
  // Flipped bytes may still decode (a changed payload byte is a valid record), but anything
  // else than success or StoreError (bad_alloc, length_error, a crash) fails the test.
  std::mt19937_64 rng(5);
  int rejected = 0;
  for (const Sample& s : samples()) {
    for (int iter = 0; iter < 400; ++iter) {
      Bytes b = s.bytes;
      const int flips = 1 + int(rng() % 4);
      for (int f = 0; f < flips; ++f) b[rng() % b.size()] ^= std::uint8_t(1u << (rng() % 8));
      try {
        s.decode(b);
      } catch (const StoreError&) {
        ++rejected;
      }
    }
    for (int iter = 0; iter < 100; ++iter) {  // garbage after a valid header
      Bytes b(s.bytes.begin(), s.bytes.begin() + 4);
      b.resize(4 + rng() % 200);
      for (std::size_t i = 4; i < b.size(); ++i) b[i] = std::uint8_t(rng());
      try {
        s.decode(b);
      } catch (const StoreError&) {
        ++rejected;
      }
    }
  }
  EXPECT_GT(rejected, 0) << "corruption was never detected";
}

TEST(Seal, RoundTripsAndEndsWithTheLittleEndianChecksum) {
  const Bytes rec = codec::encodeMeta("value");
  const auto key = TileKey{4, 3, 2}.encode();
  const Bytes stored = codec::seal("meshes", key, rec);
  ASSERT_EQ(stored.size(), rec.size() + codec::kSealSize);
  EXPECT_TRUE(std::equal(rec.begin(), rec.end(), stored.begin())) << "the record comes first, as encoded";
  const std::uint64_t c = codec::sealOf("meshes", key, rec);
  for (std::size_t i = 0; i < 8; ++i) EXPECT_EQ(stored[rec.size() + i], std::uint8_t(c >> (8 * i)));
  EXPECT_EQ(codec::storedSeal(stored), c);
  const ByteView back = codec::unseal("meshes", key, stored);
  EXPECT_EQ(Bytes(back.begin(), back.end()), rec);
  EXPECT_EQ(codec::decodeMeta(back), "value");
  // The documented function: Hash64 seeded "recordS3" over str(db), u64 key size, key, u64 size, record.
  Hash64 h(0x7265636f72647333ull);
  h.str("meshes").u64(key.size()).bytes(key.data(), key.size()).u64(rec.size()).bytes(rec.data(), rec.size());
  EXPECT_EQ(c, h.digest());
}

TEST(Seal, EveryFlippedBitTruncationAndMoveIsCaught) {
  std::mt19937_64 rng(8);
  const Mesh mesh = makeMesh(rng, 30, 1, 50);
  const auto key = TileKey{6, 10, 20}.encode();
  const Bytes stored = codec::seal("meshes", key, codec::encodeMesh(mesh));
  for (std::size_t i = 0; i < stored.size(); ++i)
    for (int bit = 0; bit < 8; bit += 3) {
      Bytes b = stored;
      b[i] ^= std::uint8_t(1u << bit);
      EXPECT_FALSE(codec::sealChecks("meshes", key, b)) << "byte " << i << " bit " << bit;
      EXPECT_THROW(codec::unseal("meshes", key, b), StoreError);
    }
  for (std::size_t n = 0; n < stored.size(); ++n) {
    const Bytes cut(stored.begin(), stored.begin() + std::ptrdiff_t(n));
    EXPECT_FALSE(codec::sealChecks("meshes", key, cut)) << "cut to " << n;
  }
  const auto other = TileKey{6, 10, 21}.encode();
  EXPECT_FALSE(codec::sealChecks("meshes", other, stored)) << "a value under another key";
  EXPECT_FALSE(codec::sealChecks("nodes", key, stored)) << "a value in another database";
  try {
    codec::unseal("meshes", other, stored);
    FAIL();
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("checksum mismatch"), std::string::npos) << e.what();
  }
}

TEST(Seal, LegacyFormatRecordIsRecognizedAndNothingElse) {
  const Bytes v2 = {'M', 'E', 'T', 2, 1, 0, 0, 0, '2'};
  EXPECT_EQ(codec::legacyStoreFormat(v2), "2");
  const Bytes v1 = {'M', 'E', 'T', 1, 2, 0, 0, 0, '1', '0'};
  EXPECT_EQ(codec::legacyStoreFormat(v1), "10");
  EXPECT_FALSE(codec::legacyStoreFormat(codec::seal("meta", ByteView(), codec::encodeMeta("3")))) << "a sealed record";
  EXPECT_FALSE(codec::legacyStoreFormat(Bytes{'M', 'E', 'T', 2, 1, 0, 0, 0, 'x'})) << "not a number";
  EXPECT_FALSE(codec::legacyStoreFormat(Bytes{'M', 'E', 'T', 2, 2, 0, 0, 0, '2'})) << "truncated";
  EXPECT_FALSE(codec::legacyStoreFormat(Bytes{'N', 'O', 'D', 2, 1, 0, 0, 0, '2'}));
}

TEST(Codec, TextureKeyIsTileKeyThenBigEndianIndex) {
  const TileKey k{9, 300, 511};
  const auto tk = codec::textureKey(k, 0x0102);
  const auto e = k.encode();
  EXPECT_TRUE(std::equal(e.begin(), e.end(), tk.begin()));
  EXPECT_EQ(tk[9], 0x01);
  EXPECT_EQ(tk[10], 0x02);
  EXPECT_LT(codec::textureKey(k, 255), codec::textureKey(k, 256)) << "index order is numeric";
}

TEST(Codec, StageKeyRoundTripsAndRejectsBadInput) {
  const TileKey k{20, 1000000, 3};
  const Bytes sk = codec::stageKey("retexture", k);
  ASSERT_EQ(sk.size(), 9u + 1 + 9);
  EXPECT_EQ(sk[9], 0);
  const auto [stage, key] = codec::decodeStageKey(sk);
  EXPECT_EQ(stage, "retexture");
  EXPECT_EQ(key, k);
  EXPECT_THROW(codec::stageKey(std::string_view("a\0b", 3), k), std::invalid_argument);
  EXPECT_THROW(codec::stageKey("", k), std::invalid_argument);
  EXPECT_THROW(codec::decodeStageKey(ByteView(sk).first(sk.size() - 1)), StoreError) << "separator misplaced";
  EXPECT_THROW(codec::decodeStageKey(ByteView(sk).first(9)), StoreError);
}

TEST(Codec, TileKeyDecodeRejectsBadLevelAndNonCanonicalBits) {
  auto e = TileKey{3, 5, 6}.encode();
  EXPECT_EQ(codec::decodeTileKey(e), (TileKey{3, 5, 6}));
  auto deep = e;
  deep[8] = 31;
  EXPECT_THROW(codec::decodeTileKey(deep), StoreError);
  auto stray = e;
  stray[7] |= 1;  // a Morton bit far below level 3
  EXPECT_THROW(codec::decodeTileKey(stray), StoreError);
  EXPECT_THROW(codec::decodeTileKey(ByteView(e).first(8)), StoreError);
}

TEST(Keys, EncodeOrderIsDepthFirstPreOrder) {
  // A parent sorts right before its subtree, children in childIndex order.
  std::vector<TileKey> dfs;
  preOrder({0, 0, 0}, 5, dfs);
  std::vector<TileKey> sorted = dfs;
  std::mt19937_64 rng(6);
  std::shuffle(sorted.begin(), sorted.end(), rng);
  std::sort(sorted.begin(), sorted.end(), depthFirstLess);
  EXPECT_EQ(sorted, dfs);
}

}  // namespace
}  // namespace citylod

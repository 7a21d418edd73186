// libFuzzer: every record codec of the tile store (storage/codec.h). Byte 0 picks the decoder,
// the rest is the record. A decoder may only return a value or throw StoreError; a value that
// decodes must encode back to the same bytes (the codecs are canonical). Selector 10 is a stored
// (sealed) value as the store reads it: a database, a 9-byte key, then the value; its checksum
// must check exactly when sealing the record again gives the same bytes, and a record that
// checks is decoded as its database's reader does. Selector 11: the format record of an older
// (unsealed) store.
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "storage/codec.h"
#include "storage/tile_store.h"

using namespace citylod;
using codec::ByteView;
using codec::Bytes;

namespace {
template <class Decode, class Encode>
void roundTrip(ByteView b, Decode decode, Encode encode) {
  try {
    const auto v = decode(b);
    const Bytes again = encode(v);
    if (again.size() != b.size() || !std::equal(again.begin(), again.end(), b.begin())) std::abort();
  } catch (const StoreError&) {
  }
}

void writeSeed(const std::filesystem::path& dir, const std::string& name, std::uint8_t selector, const Bytes& b) {
  std::ofstream f(dir / name, std::ios::binary);
  f.put(char(selector));
  f.write(reinterpret_cast<const char*>(b.data()), std::streamsize(b.size()));
}
}  // namespace

// CITYLOD_FUZZ_WRITE_SEEDS=<dir>: write one valid record per decoder there and exit.
extern "C" int LLVMFuzzerInitialize(int*, char***) {
  const char* dir = std::getenv("CITYLOD_FUZZ_WRITE_SEEDS");
  if (dir == nullptr) return 0;
  const std::filesystem::path d(dir);
  std::filesystem::create_directories(d);
  Mesh m;
  m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0.5};
  m.uvs = {0, 0, 1, 0, 0, 1};
  m.indices = {0, 1, 2};
  m.faceTexture = {0};
  m.faceChart = {7};
  m.textures.resize(1);
  m.textures[0].format = ImageFormat::Jpeg;
  m.textures[0].width = 2;
  m.textures[0].height = 2;
  m.textures[0].channels = 3;
  m.textures[0].bytes = {0xFF, 0xD8, 0xFF, 0xD9};
  NodeInfo n;
  n.key = TileKey{3, 5, 2};
  n.geometricError = 1.5;
  n.contentBounds = m.bounds();
  n.subtreeBounds = m.bounds();
  n.triangles = 1;
  n.source = "Tile_+000_+012";
  SourceRecord s{TileKey{3, 5, 2}, "Tile_+000_+012", "osgb", {"/data/a.osgb", "/data/b.osgb"}, 1234};
  writeSeed(d, "node", 0, codec::encodeNodeInfo(n));
  writeSeed(d, "mesh", 1, codec::encodeMesh(m));
  writeSeed(d, "texture", 3, codec::encodeTexture(m.textures[0]));
  writeSeed(d, "source", 4, codec::encodeSource(s));
  writeSeed(d, "done", 5, codec::encodeDone(DoneRecord{"abcdef", 99}));
  writeSeed(d, "failure", 6, codec::encodeFailure("error: a.osgb: truncated"));
  writeSeed(d, "meta", 7, codec::encodeMeta("1"));
  writeSeed(d, "stagekey", 8, codec::stageKey("lod", TileKey{3, 5, 2}));
  const auto tk = TileKey{3, 5, 2}.encode();
  writeSeed(d, "tilekey", 9, Bytes(tk.begin(), tk.end()));
  {  // a sealed Mesh record under its key in "meshes" (database index 3)
    Bytes v{3};
    v.insert(v.end(), tk.begin(), tk.end());
    const Bytes sealed = codec::seal("meshes", tk, codec::encodeMesh(m));
    v.insert(v.end(), sealed.begin(), sealed.end());
    writeSeed(d, "sealed", 10, v);
  }
  writeSeed(d, "legacyformat", 11, Bytes{'M', 'E', 'T', 2, 1, 0, 0, 0, '2'});
  std::exit(0);
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 1) return 0;
  const ByteView b(data + 1, size - 1);
  switch (data[0] % 12) {
    case 0: roundTrip(b, codec::decodeNodeInfo, codec::encodeNodeInfo); break;
    case 1:
      try {
        const Mesh m = codec::decodeMesh(b);
        (void)m.validate();
      } catch (const StoreError&) {
      }
      break;
    case 2:
      try {
        (void)codec::decodeMeshTextureSizes(b);
      } catch (const StoreError&) {
      }
      break;
    case 3: roundTrip(b, codec::decodeTexture, codec::encodeTexture); break;
    case 4: roundTrip(b, codec::decodeSource, codec::encodeSource); break;
    case 5: roundTrip(b, codec::decodeDone, codec::encodeDone); break;
    case 6: roundTrip(b, codec::decodeFailure, [](const std::string& s) { return codec::encodeFailure(s); }); break;
    case 7: roundTrip(b, codec::decodeMeta, [](const std::string& s) { return codec::encodeMeta(s); }); break;
    case 8:
      try {
        const auto [stage, key] = codec::decodeStageKey(b);
        const Bytes again = codec::stageKey(stage, key);
        if (again.size() != b.size() || !std::equal(again.begin(), again.end(), b.begin())) std::abort();
      } catch (const StoreError&) {
      } catch (const std::invalid_argument&) {
      }
      break;
    case 9:
      try {
        (void)codec::decodeTileKey(b);
      } catch (const StoreError&) {
      }
      break;
    case 10: {
      static const char* const kDbs[] = {"meta", "sources", "nodes", "meshes", "textures", "done", "failed"};
      if (b.size() < 1 + codec::kTileKeySize) break;
      const char* db = kDbs[b[0] % 7];
      const ByteView key = b.subspan(1, codec::kTileKeySize), stored = b.subspan(1 + codec::kTileKeySize);
      bool checks = false;
      try {
        const ByteView rec = codec::unseal(db, key, stored);
        checks = true;
        const Bytes again = codec::seal(db, key, Bytes(rec.begin(), rec.end()));
        if (again.size() != stored.size() || !std::equal(again.begin(), again.end(), stored.begin())) std::abort();
        switch (b[0] % 7) {
          case 0: (void)codec::decodeMeta(rec); break;
          case 1: (void)codec::decodeSource(rec); break;
          case 2: (void)codec::decodeNodeInfo(rec); break;
          case 3: (void)codec::decodeMesh(rec); break;
          case 4: (void)codec::decodeTexture(rec); break;
          case 5: (void)codec::decodeDone(rec); break;
          default: (void)codec::decodeFailure(rec); break;
        }
      } catch (const StoreError&) {
      }
      if (checks != codec::sealChecks(db, key, stored)) std::abort();
      break;
    }
    case 11:
      if (const auto f = codec::legacyStoreFormat(b)) {
        if (f->empty() || b.size() < 8 || b[0] != 'M' || b[1] != 'E' || b[2] != 'T') std::abort();
        for (char ch : *f)
          if (ch < '0' || ch > '9') std::abort();
      }
      break;
  }
  return 0;
}

// Record codecs of the tile store: the byte layouts of every value and composite key that the
// store keeps, documented byte by byte in storage/README.md.
//
// Every value record starts with a 4-byte header: three ASCII tag characters naming the record
// type, then one version byte (read as a little-endian u32: tag0 | tag1<<8 | tag2<<16 |
// version<<24). Payload numbers are little-endian; doubles and floats are IEEE-754 bit
// patterns, so round trips are bit-exact. Keys are big-endian so that LMDB's byte order is
// numeric order (TileKey::encode gives depth-first pre-order).
//
// Decoders never read out of bounds: a wrong tag, an unknown version, a truncated record,
// trailing bytes, an out-of-range enum or an impossible count throws StoreError naming the
// record type, the offset and what was wrong. Decoders allocate only after checking that the
// bytes are present, so garbage cannot trigger huge allocations.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "engine/core/mesh.h"
#include "engine/core/node.h"
#include "engine/core/tile_key.h"
#include "storage/tile_store.h"

namespace citylod::codec {

using Bytes = std::vector<std::uint8_t>;
using ByteView = std::span<const std::uint8_t>;

/// Version written by the encoders of this build and the only one the decoders accept.
/// Version 3 (store format 3): the record layouts of version 2, stored sealed (below).
constexpr std::uint8_t kRecordVersion = 3;

/// Format version of the store as a whole, kept in meta under kStoreFormatKey. Bumped when a
/// database is added, removed or re-keyed, or any record version changes.
constexpr std::uint32_t kStoreFormat = 3;
constexpr std::string_view kStoreFormatKey = "citylod/store_format";

// ---- seals: the checksum that ends every stored value (store format 3) ---------------------
//
// The store writes every record as `record bytes, u64 checksum` (little-endian), where the
// checksum is Hash64 (storage/hash.h) over the database name, the LMDB key and the record bytes
// (each length-prefixed). A flipped bit anywhere in the value, a value moved under another key or
// into another database, or a value cut short fails the check before anything is decoded.

constexpr std::size_t kSealSize = 8;

/// The checksum of `record` stored under `key` in database `db`.
std::uint64_t sealOf(std::string_view db, ByteView key, ByteView record);
/// `record` followed by its checksum: the value the store writes.
Bytes seal(std::string_view db, ByteView key, Bytes record);
/// The checksum a stored value ends with (the value must be at least kSealSize bytes).
std::uint64_t storedSeal(ByteView stored);
/// The record inside a stored value, after checking its checksum. StoreError ("checksum
/// mismatch", "N bytes, shorter than its checksum") when it does not check.
ByteView unseal(std::string_view db, ByteView key, ByteView stored);
/// Whether the stored value checks (unseal without the exception).
bool sealChecks(std::string_view db, ByteView key, ByteView stored);

/// The format string of a store written before seals (formats 1 and 2): its format record is a
/// bare version-2 Meta record ("MET" 0x02, str). std::nullopt when `stored` is not one.
std::optional<std::string> legacyStoreFormat(ByteView stored);

// ---- values ------------------------------------------------------------------------------

Bytes encodeNodeInfo(const NodeInfo& info);
NodeInfo decodeNodeInfo(ByteView bytes);

/// Geometry and per-texture metadata (format, size, channels, byte count), never texture
/// bytes: those go in the `textures` database, one Texture record each.
Bytes encodeMesh(const Mesh& mesh);
/// The decoded mesh has `textures` sized and its metadata filled; every `bytes` is empty.
Mesh decodeMesh(ByteView bytes);
/// Byte count of each texture as recorded in a Mesh record (same order as mesh.textures).
std::vector<std::uint64_t> decodeMeshTextureSizes(ByteView bytes);

Bytes encodeTexture(const Texture& texture);
Texture decodeTexture(ByteView bytes);

Bytes encodeSource(const SourceRecord& rec);
SourceRecord decodeSource(ByteView bytes);

Bytes encodeDone(const DoneRecord& rec);
DoneRecord decodeDone(ByteView bytes);

Bytes encodeFailure(std::string_view message);
std::string decodeFailure(ByteView bytes);

Bytes encodeMeta(std::string_view value);
std::string decodeMeta(ByteView bytes);

// ---- keys --------------------------------------------------------------------------------

constexpr std::size_t kTileKeySize = 9;
constexpr std::size_t kTextureKeySize = 11;

/// TileKey::encode() followed by the texture index as a big-endian u16.
std::array<std::uint8_t, kTextureKeySize> textureKey(const TileKey& key, std::uint16_t index);

/// stage bytes, one 0x00 byte, then TileKey::encode(). `stage` must be non-empty and hold no
/// 0x00 byte (std::invalid_argument otherwise).
Bytes stageKey(std::string_view stage, const TileKey& key);

/// Inverse of stageKey. Throws StoreError when the key has no separator, a wrong length or an
/// invalid level.
std::pair<std::string, TileKey> decodeStageKey(ByteView bytes);

/// TileKey::decode after checking the size (9) and the level (<= TileKey::kMaxLevel).
TileKey decodeTileKey(ByteView bytes);

}  // namespace citylod::codec

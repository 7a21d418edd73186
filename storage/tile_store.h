// The LMDB tile store: the spine of a run. Every stage reads its inputs from it and commits
// its outputs to it; RAM holds only what is in flight. The only code that sees lmdb.h is
// storage/*.cpp.
//
// Named databases (record layouts in storage/README.md, codecs in storage/codec.h):
//   meta      utf-8 key -> bytes              run manifest, format version, config hash
//   sources   TileKey   -> SourceRecord       the input tiles found by ingest planning
//   nodes     TileKey   -> NodeInfo record    one per pyramid node
//   meshes    TileKey   -> Mesh record        geometry (no texture bytes)
//   textures  TileKey+u16 -> Texture record   encoded texture blobs of a node's mesh
//   done      stage\0TileKey -> DoneRecord    stage completion records
//   failed    stage\0TileKey -> message       tiles a stage could not process
//
// TileKey keys are TileKey::encode(): big-endian, depth-first pre-order. Every value is a record
// followed by its checksum (store format 3, storage/codec.h "seals"), checked on every read: a
// damaged record, a short data.mdb or a damaged B-tree page is StoreDamaged, never a crash.
//
// Concurrency: any number of ReadTxns from any threads (MDB_NOTLS); one write transaction
// at a time (write() serializes callers). A node's outputs and its completion record go in
// one write() so a crash leaves either both or neither.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <tuple>
#include <vector>

#include "engine/core/mesh.h"
#include "engine/core/node.h"
#include "engine/core/source_record.h"
#include "engine/core/tile_key.h"

namespace citylod {

/// The environment gave out (disk full, map cannot grow, corrupt file): stops the run
/// cleanly; the store stays consistent and the run is resumable.
class StoreError : public std::runtime_error {
 public:
  StoreError(const std::string& what, int code = 0) : std::runtime_error(what), code_(code) {}
  int code() const { return code_; }  ///< LMDB error code, 0 if none
 private:
  int code_;
};

/// A record of the store, or the store's file, is damaged: a checksum that does not check, a
/// record that does not decode, a record missing that another one lists, an LMDB structure error
/// (MDB_CORRUPTED, MDB_PAGE_NOTFOUND, MDB_INVALID, ...), a read that faulted (SIGBUS, SIGSEGV) or
/// a data.mdb shorter than its map needs. what() is "store damaged at <where> (<detail>) in
/// '<store>': rerun with --repair"; `where` is "<database>/<key>" or "data.mdb".
class StoreDamaged : public StoreError {
 public:
  StoreDamaged(const std::string& store, const std::string& where, const std::string& detail, int code = 0)
      : StoreError("store damaged at " + where + " (" + detail + ") in '" + store + "': rerun with --repair", code),
        where_(where),
        detail_(detail) {}
  const std::string& where() const { return where_; }
  const std::string& detail() const { return detail_; }

 private:
  std::string where_, detail_;
};

/// A stage's completion record. A node is done for a stage when the options AND the inputs'
/// identities match the record (engine/pipeline.cpp BuildContext::isDone).
struct DoneRecord {
  std::string configHash;  ///< hash of the stage options that produced the output
  std::uint64_t outputBytes = 0;
  /// Identity of the inputs the output was made from (0: none recorded). ingest: the source
  /// files' contents; lod: which children exist and their contentHash; export: the output tile's
  /// content nodes' contentHash.
  std::uint64_t inputHash = 0;
  /// Identity of what the stage wrote (0: none recorded): lod / ingest the node's contentHash,
  /// stitch the geometry hash, colour the textures hash it left in the store.
  std::uint64_t outputHash = 0;
  /// A cheap stamp of the inputs, checked before inputHash is recomputed (ingest: per source
  /// file its path, size, mtime, ctime, inode; empty for the other stages).
  std::string inputStamp{};
};

class TileStore;

/// A read-only snapshot. Cheap; use one per work item. Aborted (released) on destruction.
class ReadTxn {
 public:
  ReadTxn(ReadTxn&&) noexcept;
  ReadTxn& operator=(ReadTxn&&) noexcept;
  virtual ~ReadTxn();

  std::optional<std::string> getMeta(std::string_view key) const;
  std::optional<SourceRecord> getSource(const TileKey& key) const;
  std::vector<SourceRecord> listSources() const;  ///< depth-first key order
  std::optional<NodeInfo> getNode(const TileKey& key) const;
  /// All nodes in depth-first pre-order; `level` < 0 means every level.
  std::vector<NodeInfo> listNodes(int level = -1) const;
  /// The node's mesh; with `withTextures` its textures are loaded too. Without, `textures`
  /// still has one entry per stored texture with format, width, height and channels filled
  /// (from the mesh record) and empty `bytes`, so faceTexture ids stay valid; load a texture
  /// on demand with getTexture(key, index). StoreError if a listed texture is missing.
  std::optional<Mesh> getMesh(const TileKey& key, bool withTextures = true) const;
  std::optional<Texture> getTexture(const TileKey& key, std::uint16_t index) const;
  std::optional<DoneRecord> getDone(std::string_view stage, const TileKey& key) const;
  /// (stage, key) of every completion record, in key order.
  std::vector<std::pair<std::string, TileKey>> listDone() const;
  /// Identity of the node as stored: Hash64 over the sizes and checksums (seals) of its NodeInfo,
  /// Mesh and Texture values, each checked over all its bytes first (StoreDamaged if one does not
  /// check), without decoding them; std::nullopt when the node or its mesh is absent. Equal
  /// records give equal hashes in any store.
  std::optional<std::uint64_t> contentHash(const TileKey& key) const;
  std::optional<std::string> getFailure(std::string_view stage, const TileKey& key) const;
  /// (stage, key, message) of every failure record.
  std::vector<std::tuple<std::string, TileKey, std::string>> listFailures() const;

 protected:
  friend class TileStore;
  ReadTxn(TileStore* store, void* txn, bool writable);
  TileStore* store_ = nullptr;
  void* txn_ = nullptr;  ///< MDB_txn*
  bool writable_ = false;
};

/// A write transaction: aborts unless commit() is called (RAII). Only handed out by
/// TileStore::write(), which owns its lifetime.
class WriteTxn : public ReadTxn {
 public:
  void putMeta(std::string_view key, std::string_view value);
  void eraseMeta(std::string_view key);  ///< no-op when absent
  void putSource(const SourceRecord& rec);
  void eraseSource(const TileKey& key);
  /// Stores the node, its mesh and its textures (replacing any previous ones, including
  /// textures with higher indices left from an earlier version).
  void putNode(const NodeInfo& info, const Mesh& mesh);
  void putNodeInfo(const NodeInfo& info);  ///< updates the NodeInfo only
  void eraseNode(const TileKey& key);      ///< node, mesh and textures
  void putDone(std::string_view stage, const TileKey& key, const DoneRecord& rec);
  void eraseDone(std::string_view stage, const TileKey& key);
  void putFailure(std::string_view stage, const TileKey& key, std::string_view message);
  void eraseFailure(std::string_view stage, const TileKey& key);

 private:
  friend class TileStore;
  using ReadTxn::ReadTxn;
};

class TileStore {
 public:
  struct Options {
    std::string path;                          ///< directory of the LMDB environment (created)
    std::size_t initialMapBytes = 256u << 20;  ///< first map size; grows by doubling on MDB_MAP_FULL
    std::size_t maxMapBytes = std::size_t(1) << 40;  ///< never grow past this (then StoreError)
    bool readOnly = false;
  };

  /// Opens or creates the store. Throws StoreError (path, and what failed); StoreDamaged when
  /// data.mdb is shorter than its map needs or LMDB finds it corrupt.
  static std::unique_ptr<TileStore> open(const Options& options);

  /// What openRepaired() found and did.
  struct RepairReport {
    std::vector<std::string> damaged;  ///< "<where> (<detail>)" of every damaged record found
    std::size_t droppedNodes = 0;      ///< nodes dropped with their completion records
    std::size_t keptRecords = 0;       ///< verified records copied into the repaired store
    bool startedFresh = false;         ///< the store could not be repaired record by record
    std::string freshReason;           ///< why (with startedFresh)
  };
  /// Opens the store after checking every record (citylod build --repair). When something is
  /// damaged, the store is rebuilt from its verified records into a new environment, without the
  /// damaged records, the nodes they belong to (node, mesh, textures and every completion record
  /// of the node) and the "lod" completion records of every node above those, so the next build
  /// redoes exactly these; see storage/README.md "Damage and --repair" for what starts the store
  /// fresh instead. A store with nothing damaged is left as it is. Not for read-only options.
  static std::unique_ptr<TileStore> openRepaired(const Options& options, RepairReport& report);
  ~TileStore();

  ReadTxn read();

  /// Runs `body` in a write transaction and commits it. On MDB_MAP_FULL the transaction is
  /// aborted, the map grown and `body` run again, so `body` must only write through the txn.
  /// An exception from `body` aborts the transaction and propagates. Serialized across threads.
  /// A body that swallowed a map-full StoreError is still retried (its txn is unusable). A
  /// thread may hold ReadTxns while it calls write(), also when the map grows; calling write()
  /// from inside a body throws std::logic_error. Map full at maxMapBytes: StoreError.
  void write(const std::function<void(WriteTxn&)>& body);

  std::size_t mapBytes() const;   ///< current map size
  std::size_t usedBytes() const;  ///< pages in use * page size
  const std::string& path() const;

  struct Impl;
 private:
  explicit TileStore(std::unique_ptr<Impl> impl);
  /// open(); `salvage` (openRepaired reading a damaged store): no size check, a damaged format
  /// record is left to the scan.
  static std::unique_ptr<TileStore> openChecked(const Options& options, bool salvage);
  std::unique_ptr<Impl> impl_;
  friend class ReadTxn;
  friend class WriteTxn;
};

}  // namespace citylod

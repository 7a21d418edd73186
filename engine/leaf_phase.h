// The driver the leaf phases share (stitch, colour; issue 22 item 1): phases that rewrite one part
// of every leaf in place — its geometry (stitch) or its textures (colour) — after ingest and before
// the LOD build. What they have in common lives here, once:
//   - which of a leaf's payload is the ORIGINAL (the ingested one): the node's own, or, where the
//     node holds this phase's output, the backup `<phase>/orig/<key>` (written once, with the hash
//     of what was written over it, so a leaf ingested again since is seen as original);
//   - per-tile jobs on the StreamingExecutor within the byte budget, each measured by the Profiler;
//   - the apply pass: a tile whose completion record (`<phase>`, key) has this run's hash and the
//     store's current payload is skipped; else its original is loaded, transformed, and written
//     back with the backup and the completion record in one transaction; a tile the phase cannot
//     do gets a failure record and a warning naming it, and is left as it is;
//   - switched off: every tile holding this phase's output gets its original back.
// A phase says what its payload is (LeafPayload) and does its own passes between (sides and joins,
// border samples and the graph solve).
#pragma once

#include <spdlog/logger.h>

#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include "engine/config.h"
#include "engine/profile.h"
#include "engine/scheduler.h"
#include "storage/tile_store.h"

namespace citylod {

/// The part of a leaf a phase rewrites, and how its original is kept.
class LeafPayload {
 public:
  virtual ~LeafPayload() = default;
  /// The phase's name: the stage of its completion and failure records ("stitch", "colour").
  virtual const char* name() const = 0;
  /// The meta prefix of its backups ("<prefix><key hex>").
  std::string backupKey(const TileKey& key) const;
  /// Hash of the payload as `mesh` holds it. A mesh read with texture bytes when hashesTextures().
  virtual bool hashesTextures() const = 0;
  virtual std::uint64_t hash(const Mesh& mesh) const = 0;
  /// The backup record of the payload of `original` (hash `originalHash`) under which `written` is
  /// stored. Layouts: storage/README.md.
  virtual std::string encodeBackup(const Mesh& original, std::uint64_t originalHash, std::uint64_t written) const = 0;
  /// Decodes a backup: what was written over it and the original's hash; with `into`, the original
  /// payload replaces that of `into`. False on a malformed record.
  virtual bool decodeBackup(const std::string& raw, std::uint64_t& written, std::uint64_t& originalHash,
                            Mesh* into) const = 0;
  /// A copy of `mesh` with only the payload filled in (what encodeBackup reads).
  virtual Mesh payloadOf(const Mesh& mesh) const = 0;
  /// The node record after the payload became `mesh`'s (geometry: bounds, triangles).
  virtual void updateInfo(NodeInfo& info, const Mesh& mesh) const;
  /// Written with the first backup: "an earlier run changed leaves" (empty: none).
  virtual const char* stateKey() const { return ""; }
};

/// The leaves of one phase run and their state.
class LeafTiles {
 public:
  struct Tile {
    TileKey key;
    bool present = false;           ///< the store holds its node (a mesh, maybe empty)
    bool local = true;              ///< done in this store (a part of a plan holds others' too)
    bool fromBackup = false;        ///< the node holds this phase's output: the original is the backup
    std::uint64_t currentHash = 0;  ///< payload in the node now
    std::uint64_t originalHash = 0; ///< the original payload (= currentHash unless fromBackup)
    std::size_t backupBytes = 0;    ///< its backup record's size (0 without one)
  };
  /// `leaves` sorted depth-first and made unique here.
  LeafTiles(TileStore& store, const LeafPayload& payload, std::vector<TileKey> leaves, Profiler& profiler,
            std::size_t profilerStage, spdlog::logger& log);

  std::size_t size() const { return tiles_.size(); }
  const std::vector<TileKey>& keys() const { return keys_; }
  Tile& operator[](std::size_t i) { return tiles_[i]; }
  const Tile& operator[](std::size_t i) const { return tiles_[i]; }
  std::size_t indexOf(const TileKey& k) const { return index_.at(k); }
  std::size_t fromBackupCount() const;

  /// Reads each local tile's state, one tile at a time; `each(i, mesh)` sees its mesh as stored
  /// (texture bytes when the payload hashes them) for the phase's own facts. Tiles with
  /// `local[i] == 0` (another part's) are left to the caller.
  void scan(const std::function<void(std::size_t, const Mesh&)>& each, const std::vector<char>& local = {});

  /// Tile i's mesh with its original payload (texture bytes when `withTextures`).
  Mesh loadOriginal(const ReadTxn& txn, std::size_t i, bool withTextures) const;
  /// Writes `mesh` (payload hash `newHash`) as tile i's node: the backup of `original`'s payload
  /// when it differs from the original (else none), its failure record gone, and with a non-empty
  /// `doneHash` its completion record (outputHash: the payload left in the store).
  void commit(WriteTxn& w, std::size_t i, const Mesh& mesh, const Mesh& original, std::uint64_t newHash,
              const std::string& doneHash) const;
  /// The phase switched off: tiles holding its output get their originals back (and lose their
  /// completion records). Returns how many.
  std::size_t restoreAll();

  /// Runs one job per tile in `jobs` (Job::key a leaf, Job::bytes its estimate) on a fresh
  /// executor within `budget`; `work(job, i)` does tile i under a Profiler scope named
  /// "<label> <key>".
  using Work = std::function<void(const Job&, std::size_t, Profiler::Scope&)>;
  ExecutorStats runJobs(const char* label, std::vector<Job> jobs, const BudgetOptions& budget, const Work& work);

  /// The apply pass over the present local tiles.
  struct ApplyPass {
    std::function<std::string(std::size_t)> doneHash;  ///< tile i's completion hash this run
    std::function<std::size_t(std::size_t)> bytes;     ///< its working-set estimate
    /// Rewrites the payload of `mesh` (tile i, its original loaded with texture bytes); returns
    /// the problem that leaves the tile as it is, or "".
    std::function<std::string(std::size_t, Mesh&)> transform;
    /// How a left tile is said in the log ("tile left as is").
    std::string leftAsIs = "tile left as is";
  };
  struct ApplyStats {
    std::size_t skipped = 0, changed = 0, unchanged = 0, failed = 0;
    std::size_t largestJob = 0;
    ExecutorStats exec;
  };
  ApplyStats apply(const ApplyPass& pass, const BudgetOptions& budget);

 private:
  TileStore& store_;
  const LeafPayload& payload_;
  std::vector<TileKey> keys_;
  std::map<TileKey, std::size_t> index_;
  std::vector<Tile> tiles_;
  Profiler& profiler_;
  std::size_t profilerStage_;
  spdlog::logger& log_;
};

}  // namespace citylod

// The LMDB tile store (layouts and concurrency rules in storage/README.md).
//
// Map growth and the map gate. mdb_env_set_mapsize() re-maps the data file, so nothing may be
// inside an LMDB call, or hold a pointer into the map, while it runs. LMDB's documentation asks
// for "no active transactions"; gating whole transactions deadlocks in the natural pattern of a
// work item (hold a ReadTxn for the inputs, then write() the outputs) as soon as two workers do
// it at once and one of them must grow the map. So the gate covers LMDB *calls*, not
// transaction lifetimes: every ReadTxn/WriteTxn operation holds the gate shared for its
// duration, copies what it read out of the map, and releases it; growth holds it exclusive.
// An idle ("parked") read transaction keeps no pointer into the map — LMDB 0.9 addresses pages
// by number through env->me_map and copies the DB roots into the txn — and our API never hands
// out MDB_val views or cursors, so it survives the re-map with its snapshot intact (tested:
// TileStore.ParkedReadTxnSurvivesGrowth). The gate's shared side never waits on anything but
// growth, so no thread can hold it while waiting for the writer: no deadlock.
#include "storage/tile_store.h"

#include <cerrno>

#include <sys/mman.h>
#include <unistd.h>

#include <lmdb.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <condition_variable>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <thread>
#include <tuple>
#include <unistd.h>

#include "storage/codec.h"
#include "storage/hash.h"

namespace citylod {

namespace {

using codec::ByteView;

/// Readers-shared / growth-exclusive gate around LMDB calls. Growth has priority: once it is
/// pending, new shared entries wait, so a stream of readers cannot starve it (std::shared_mutex
/// on glibc prefers readers). Shared entries never nest.
class MapGate {
 public:
  void lockShared() {
    std::unique_lock lock(m_);
    cv_.wait(lock, [&] { return !exclusive_; });
    ++shared_;
  }
  void unlockShared() {
    bool wake;
    {
      std::lock_guard lock(m_);
      wake = --shared_ == 0 && exclusive_;
    }
    if (wake) cv_.notify_all();
  }
  void lockExclusive() {
    std::unique_lock lock(m_);
    cv_.wait(lock, [&] { return !exclusive_; });
    exclusive_ = true;
    cv_.wait(lock, [&] { return shared_ == 0; });
  }
  void unlockExclusive() {
    {
      std::lock_guard lock(m_);
      exclusive_ = false;
    }
    cv_.notify_all();
  }

 private:
  std::mutex m_;
  std::condition_variable cv_;
  int shared_ = 0;
  bool exclusive_ = false;
};

struct SharedGate {
  explicit SharedGate(MapGate& g) : g_(g) { g_.lockShared(); }
  ~SharedGate() { g_.unlockShared(); }
  SharedGate(const SharedGate&) = delete;
  SharedGate& operator=(const SharedGate&) = delete;
  MapGate& g_;
};

struct ExclusiveGate {
  explicit ExclusiveGate(MapGate& g) : g_(g) { g_.lockExclusive(); }
  ~ExclusiveGate() { g_.unlockExclusive(); }
  ExclusiveGate(const ExclusiveGate&) = delete;
  ExclusiveGate& operator=(const ExclusiveGate&) = delete;
  MapGate& g_;
};

MDB_val val(ByteView b) { return MDB_val{b.size(), const_cast<std::uint8_t*>(b.data())}; }
MDB_val val(std::string_view s) { return MDB_val{s.size(), const_cast<char*>(s.data())}; }
ByteView view(const MDB_val& v) { return {static_cast<const std::uint8_t*>(v.mv_data), v.mv_size}; }

constexpr std::size_t kMinMapPages = 16;

}  // namespace

struct TileStore::Impl {
  Options options;
  MDB_env* env = nullptr;
  MDB_dbi meta = 0, sources = 0, nodes = 0, meshes = 0, textures = 0, done = 0, failed = 0;

  MapGate gate;
  std::mutex writerMutex;                    ///< one write() at a time
  std::atomic<std::thread::id> writerThread;  ///< thread inside write(), to refuse nesting
  bool mapFull = false;  ///< a write op of the current attempt saw MDB_MAP_FULL (writer only)
  std::atomic<int> openTxns{0};

  ~Impl() {
    if (env) mdb_env_close(env);
  }

  std::string prefix() const { return "tile store '" + options.path + "': "; }

  [[noreturn]] void fail(int rc, const std::string& what) const {
    // LMDB reports a failed page write on a full disk as EIO (or ENOSPC): say what it most
    // likely is, the store itself is intact (the transaction was not committed).
    const char* hint = rc == EIO || rc == ENOSPC ? " (disk full? the last transaction was not committed)" : "";
    throw StoreError(prefix() + what + ": " + mdb_strerror(rc) + hint, rc);
  }
  void check(int rc, const std::string& what) {
    if (rc == MDB_SUCCESS) return;
    if (rc == MDB_MAP_FULL) mapFull = true;
    fail(rc, what);
  }

  std::size_t mapSizeLocked() const {  // caller holds the gate
    MDB_envinfo info;
    mdb_env_info(env, &info);
    return info.me_mapsize;
  }

  /// Doubles the map (up to maxMapBytes). Only the writer calls it, with no write txn open.
  void grow() {
    ExclusiveGate g(gate);
    const std::size_t cur = mapSizeLocked();
    const std::size_t max = options.maxMapBytes;
    if (cur >= max)
      throw StoreError(prefix() + "map full at " + std::to_string(cur) + " bytes and maxMapBytes is " +
                           std::to_string(max) + ": " + mdb_strerror(MDB_MAP_FULL),
                       MDB_MAP_FULL);
    const std::size_t next = cur > max / 2 ? max : cur * 2;
    check(mdb_env_set_mapsize(env, next), "mdb_env_set_mapsize(" + std::to_string(next) + ")");
  }

  /// Another process grew the map (MDB_MAP_RESIZED): adopt its size.
  void adoptForeignMapSize() {
    ExclusiveGate g(gate);
    check(mdb_env_set_mapsize(env, 0), "mdb_env_set_mapsize(0) after MDB_MAP_RESIZED");
  }

  // ---- raw operations; the caller holds the gate shared -----------------------------------

  /// Drops the process's mapping of the whole pages inside `v` once its bytes have been
  /// copied out (the pages stay in the kernel's page cache; a later read faults them back in).
  /// Without this, every large value read through LMDB's read-only map stays in the process's
  /// resident set, which grows with the store instead of the budget (bench/scale: 83% of peak
  /// RSS at 4x). Values under 64 KiB are left alone (not worth a system call).
  static void releasePages(ByteView v) {
    if (v.size() < (std::size_t(64) << 10)) return;
    static const std::uintptr_t page = std::uintptr_t(sysconf(_SC_PAGESIZE));
    const auto begin = (reinterpret_cast<std::uintptr_t>(v.data()) + page - 1) & ~(page - 1);
    const auto end = (reinterpret_cast<std::uintptr_t>(v.data()) + v.size()) & ~(page - 1);
    if (end > begin) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_DONTNEED);
  }

  std::optional<ByteView> get(MDB_txn* txn, MDB_dbi dbi, MDB_val k, const char* db,
                              const std::string& what) {
    MDB_val v;
    const int rc = mdb_get(txn, dbi, &k, &v);
    if (rc == MDB_NOTFOUND) return std::nullopt;
    check(rc, std::string("mdb_get ") + db + " " + what);
    return view(v);
  }
  void put(MDB_txn* txn, MDB_dbi dbi, MDB_val k, ByteView value, const char* db,
           const std::string& what) {
    MDB_val v = val(value);
    check(mdb_put(txn, dbi, &k, &v, 0), std::string("mdb_put ") + db + " " + what);
  }
  /// Deletes the key; returns false if it was absent.
  bool del(MDB_txn* txn, MDB_dbi dbi, MDB_val k, const char* db, const std::string& what) {
    const int rc = mdb_del(txn, dbi, &k, nullptr);
    if (rc == MDB_NOTFOUND) return false;
    check(rc, std::string("mdb_del ") + db + " " + what);
    return true;
  }

  /// Deletes every texture of `key` with an index >= `from`.
  void eraseTexturesFrom(MDB_txn* txn, const TileKey& key, std::uint32_t from) {
    if (from > 0xFFFF) return;
    const auto tk = key.encode();
    MDB_cursor* c = nullptr;
    check(mdb_cursor_open(txn, textures, &c), "mdb_cursor_open textures");
    struct Close {
      MDB_cursor* c;
      ~Close() { mdb_cursor_close(c); }
    } close{c};
    auto start = codec::textureKey(key, std::uint16_t(from));
    for (;;) {
      MDB_val k = val(ByteView(start)), v;
      const int rc = mdb_cursor_get(c, &k, &v, MDB_SET_RANGE);
      if (rc == MDB_NOTFOUND) return;
      check(rc, "mdb_cursor_get textures " + key.name());
      if (k.mv_size != codec::kTextureKeySize || std::memcmp(k.mv_data, tk.data(), tk.size()) != 0) return;
      check(mdb_cursor_del(c, 0), "mdb_cursor_del textures " + key.name());
    }
  }

  /// Calls fn(key, value) for every record of `dbi` in key order.
  template <class Fn>
  void scan(MDB_txn* txn, MDB_dbi dbi, const char* db, Fn&& fn) {
    MDB_cursor* c = nullptr;
    check(mdb_cursor_open(txn, dbi, &c), std::string("mdb_cursor_open ") + db);
    struct Close {
      MDB_cursor* c;
      ~Close() { mdb_cursor_close(c); }
    } close{c};
    MDB_val k, v;
    for (int rc = mdb_cursor_get(c, &k, &v, MDB_FIRST); rc != MDB_NOTFOUND;
         rc = mdb_cursor_get(c, &k, &v, MDB_NEXT)) {
      check(rc, std::string("mdb_cursor_get ") + db);
      fn(view(k), view(v));
    }
  }

  /// Runs a decoder, prefixing its StoreError with the store, database and key.
  template <class Fn>
  auto decode(const char* db, const std::string& what, Fn&& fn) -> decltype(fn()) {
    try {
      return fn();
    } catch (const StoreError& e) {
      throw StoreError(prefix() + db + " " + what + ": " + e.what(), e.code());
    }
  }
};

// ---- ReadTxn -----------------------------------------------------------------------------

ReadTxn::ReadTxn(TileStore* store, void* txn, bool writable) : store_(store), txn_(txn), writable_(writable) {
  if (txn_) ++store_->impl_->openTxns;
}

ReadTxn::ReadTxn(ReadTxn&& o) noexcept : store_(o.store_), txn_(o.txn_), writable_(o.writable_) {
  assert(!o.writable_ && "a WriteTxn cannot be moved");
  o.txn_ = nullptr;
}

ReadTxn& ReadTxn::operator=(ReadTxn&& o) noexcept {
  assert(!o.writable_ && !writable_ && "a WriteTxn cannot be moved");
  if (this != &o) {
    if (txn_) {
      TileStore::Impl& s = *store_->impl_;
      SharedGate g(s.gate);
      mdb_txn_abort(static_cast<MDB_txn*>(txn_));
      --s.openTxns;
    }
    store_ = o.store_;
    txn_ = o.txn_;
    writable_ = o.writable_;
    o.txn_ = nullptr;
  }
  return *this;
}

ReadTxn::~ReadTxn() {
  if (!txn_) return;
  TileStore::Impl& s = *store_->impl_;
  SharedGate g(s.gate);
  mdb_txn_abort(static_cast<MDB_txn*>(txn_));
  --s.openTxns;
}

#define CITYLOD_TXN                                   \
  TileStore::Impl& s = *store_->impl_;                \
  MDB_txn* const t = static_cast<MDB_txn*>(txn_);     \
  assert(t && "transaction already finished");        \
  SharedGate gate_(s.gate)

std::optional<std::string> ReadTxn::getMeta(std::string_view key) const {
  CITYLOD_TXN;
  const std::string what(key);
  const auto v = s.get(t, s.meta, val(key), "meta", what);
  if (!v) return std::nullopt;
  return s.decode("meta", what, [&] { return codec::decodeMeta(*v); });
}

std::optional<SourceRecord> ReadTxn::getSource(const TileKey& key) const {
  CITYLOD_TXN;
  const auto k = key.encode();
  const auto v = s.get(t, s.sources, val(ByteView(k)), "sources", key.name());
  if (!v) return std::nullopt;
  return s.decode("sources", key.name(), [&] {
    SourceRecord r = codec::decodeSource(*v);
    if (r.key != key) throw StoreError("record holds key " + r.key.name());
    return r;
  });
}

std::vector<SourceRecord> ReadTxn::listSources() const {
  CITYLOD_TXN;
  std::vector<SourceRecord> out;
  s.scan(t, s.sources, "sources", [&](ByteView k, ByteView v) {
    out.push_back(s.decode("sources", "cursor", [&] {
      const TileKey key = codec::decodeTileKey(k);
      SourceRecord r = codec::decodeSource(v);
      if (r.key != key) throw StoreError("record holds key " + r.key.name() + " under " + key.name());
      return r;
    }));
  });
  return out;
}

std::optional<NodeInfo> ReadTxn::getNode(const TileKey& key) const {
  CITYLOD_TXN;
  const auto k = key.encode();
  const auto v = s.get(t, s.nodes, val(ByteView(k)), "nodes", key.name());
  if (!v) return std::nullopt;
  return s.decode("nodes", key.name(), [&] {
    NodeInfo n = codec::decodeNodeInfo(*v);
    if (n.key != key) throw StoreError("record holds key " + n.key.name());
    return n;
  });
}

std::vector<NodeInfo> ReadTxn::listNodes(int level) const {
  CITYLOD_TXN;
  std::vector<NodeInfo> out;
  s.scan(t, s.nodes, "nodes", [&](ByteView k, ByteView v) {
    if (level >= 0 && k.size() == codec::kTileKeySize && k[8] != level) return;  // bad keys: decode throws
    out.push_back(s.decode("nodes", "cursor", [&] {
      const TileKey key = codec::decodeTileKey(k);
      NodeInfo n = codec::decodeNodeInfo(v);
      if (n.key != key) throw StoreError("record holds key " + n.key.name() + " under " + key.name());
      return n;
    }));
  });
  return out;
}

std::optional<Mesh> ReadTxn::getMesh(const TileKey& key, bool withTextures) const {
  CITYLOD_TXN;
  const auto k = key.encode();
  const auto v = s.get(t, s.meshes, val(ByteView(k)), "meshes", key.name());
  if (!v) return std::nullopt;
  Mesh m = s.decode("meshes", key.name(), [&] { return codec::decodeMesh(*v); });
  if (!withTextures) return m;
  if (m.textures.size() > 0x10000)
    throw StoreError(s.prefix() + "meshes " + key.name() + ": " + std::to_string(m.textures.size()) +
                     " textures, more than a u16 index can address");
  for (std::size_t i = 0; i < m.textures.size(); ++i) {
    const auto tk = codec::textureKey(key, std::uint16_t(i));
    const std::string what = key.name() + "#" + std::to_string(i);
    const auto tv = s.get(t, s.textures, val(ByteView(tk)), "textures", what);
    if (!tv)
      throw StoreError(s.prefix() + "textures " + what + " is missing (the mesh record lists " +
                       std::to_string(m.textures.size()) + ")");
    m.textures[i] = s.decode("textures", what, [&] { return codec::decodeTexture(*tv); });
    if (!writable_) TileStore::Impl::releasePages(*tv);  // a write txn's dirty pages are heap memory
  }
  if (!writable_) TileStore::Impl::releasePages(*v);
  return m;
}

std::optional<Texture> ReadTxn::getTexture(const TileKey& key, std::uint16_t index) const {
  CITYLOD_TXN;
  const auto tk = codec::textureKey(key, index);
  const std::string what = key.name() + "#" + std::to_string(index);
  const auto v = s.get(t, s.textures, val(ByteView(tk)), "textures", what);
  if (!v) return std::nullopt;
  Texture tex = s.decode("textures", what, [&] { return codec::decodeTexture(*v); });
  if (!writable_) TileStore::Impl::releasePages(*v);  // a write txn's dirty pages are heap memory
  return tex;
}

std::optional<DoneRecord> ReadTxn::getDone(std::string_view stage, const TileKey& key) const {
  CITYLOD_TXN;
  const auto k = codec::stageKey(stage, key);
  const std::string what = std::string(stage) + "/" + key.name();
  const auto v = s.get(t, s.done, val(ByteView(k)), "done", what);
  if (!v) return std::nullopt;
  return s.decode("done", what, [&] { return codec::decodeDone(*v); });
}

std::vector<std::pair<std::string, TileKey>> ReadTxn::listDone() const {
  CITYLOD_TXN;
  std::vector<std::pair<std::string, TileKey>> out;
  s.scan(t, s.done, "done", [&](ByteView k, ByteView) {
    out.push_back(s.decode("done", "cursor", [&] { return codec::decodeStageKey(k); }));
  });
  return out;
}

std::optional<std::uint64_t> ReadTxn::contentHash(const TileKey& key) const {
  CITYLOD_TXN;
  const auto k = key.encode();
  const auto nv = s.get(t, s.nodes, val(ByteView(k)), "nodes", key.name());
  if (!nv) return std::nullopt;
  const auto mv = s.get(t, s.meshes, val(ByteView(k)), "meshes", key.name());
  if (!mv) return std::nullopt;
  // The texture count T is the u32 at offset 44 of the Mesh record (storage/README.md); the
  // record is not decoded (its arrays are hashed as bytes).
  if (mv->size() < 48) throw StoreError(s.prefix() + "meshes " + key.name() + ": Mesh record truncated");
  std::size_t textures = 0;
  for (int i = 3; i >= 0; --i) textures = (textures << 8) | (*mv)[44 + std::size_t(i)];
  Hash64 h(0x6e6f6465636f6e74ull);  // "nodecont"
  h.u64(nv->size()).bytes(nv->data(), nv->size());
  h.u64(mv->size()).bytes(mv->data(), mv->size());
  h.u64(textures);
  for (std::size_t i = 0; i < textures && i <= 0xFFFF; ++i) {
    const auto tk = codec::textureKey(key, std::uint16_t(i));
    const std::string what = key.name() + "#" + std::to_string(i);
    const auto tv = s.get(t, s.textures, val(ByteView(tk)), "textures", what);
    if (!tv)
      throw StoreError(s.prefix() + "textures " + what + " is missing (the mesh record lists " + std::to_string(textures) +
                       ")");
    h.u64(tv->size()).bytes(tv->data(), tv->size());
    // Not in a write txn: its own writes live in malloc'd dirty pages, which MADV_DONTNEED zeroes.
    if (!writable_) TileStore::Impl::releasePages(*tv);
  }
  if (!writable_) TileStore::Impl::releasePages(*mv);
  return h.digest();
}

std::optional<std::string> ReadTxn::getFailure(std::string_view stage, const TileKey& key) const {
  CITYLOD_TXN;
  const auto k = codec::stageKey(stage, key);
  const std::string what = std::string(stage) + "/" + key.name();
  const auto v = s.get(t, s.failed, val(ByteView(k)), "failed", what);
  if (!v) return std::nullopt;
  return s.decode("failed", what, [&] { return codec::decodeFailure(*v); });
}

std::vector<std::tuple<std::string, TileKey, std::string>> ReadTxn::listFailures() const {
  CITYLOD_TXN;
  std::vector<std::tuple<std::string, TileKey, std::string>> out;
  s.scan(t, s.failed, "failed", [&](ByteView k, ByteView v) {
    out.push_back(s.decode("failed", "cursor", [&] {
      auto [stage, key] = codec::decodeStageKey(k);
      return std::tuple<std::string, TileKey, std::string>(std::move(stage), key, codec::decodeFailure(v));
    }));
  });
  return out;
}

// ---- WriteTxn ----------------------------------------------------------------------------

void WriteTxn::putMeta(std::string_view key, std::string_view value) {
  CITYLOD_TXN;
  s.put(t, s.meta, val(key), codec::encodeMeta(value), "meta", std::string(key));
}

void WriteTxn::putSource(const SourceRecord& rec) {
  CITYLOD_TXN;
  const auto k = rec.key.encode();
  s.put(t, s.sources, val(ByteView(k)), codec::encodeSource(rec), "sources", rec.key.name());
}

void WriteTxn::eraseSource(const TileKey& key) {
  CITYLOD_TXN;
  const auto k = key.encode();
  s.del(t, s.sources, val(ByteView(k)), "sources", key.name());
}

void WriteTxn::putNode(const NodeInfo& info, const Mesh& mesh) {
  if (mesh.textures.size() > 0x10000)
    throw std::invalid_argument("TileStore: node " + info.key.name() + " has " +
                                std::to_string(mesh.textures.size()) + " textures; at most 65536 fit a u16 index");
  CITYLOD_TXN;
  const auto k = info.key.encode();
  const std::string name = info.key.name();
  s.put(t, s.nodes, val(ByteView(k)), codec::encodeNodeInfo(info), "nodes", name);
  s.put(t, s.meshes, val(ByteView(k)), codec::encodeMesh(mesh), "meshes", name);
  for (std::size_t i = 0; i < mesh.textures.size(); ++i) {
    const auto tk = codec::textureKey(info.key, std::uint16_t(i));
    s.put(t, s.textures, val(ByteView(tk)), codec::encodeTexture(mesh.textures[i]), "textures",
          name + "#" + std::to_string(i));
  }
  s.eraseTexturesFrom(t, info.key, std::uint32_t(mesh.textures.size()));
}

void WriteTxn::putNodeInfo(const NodeInfo& info) {
  CITYLOD_TXN;
  const auto k = info.key.encode();
  s.put(t, s.nodes, val(ByteView(k)), codec::encodeNodeInfo(info), "nodes", info.key.name());
}

void WriteTxn::eraseNode(const TileKey& key) {
  CITYLOD_TXN;
  const auto k = key.encode();
  s.del(t, s.nodes, val(ByteView(k)), "nodes", key.name());
  s.del(t, s.meshes, val(ByteView(k)), "meshes", key.name());
  s.eraseTexturesFrom(t, key, 0);
}

void WriteTxn::putDone(std::string_view stage, const TileKey& key, const DoneRecord& rec) {
  CITYLOD_TXN;
  const auto k = codec::stageKey(stage, key);
  s.put(t, s.done, val(ByteView(k)), codec::encodeDone(rec), "done", std::string(stage) + "/" + key.name());
}

void WriteTxn::eraseDone(std::string_view stage, const TileKey& key) {
  CITYLOD_TXN;
  const auto k = codec::stageKey(stage, key);
  s.del(t, s.done, val(ByteView(k)), "done", std::string(stage) + "/" + key.name());
}

void WriteTxn::putFailure(std::string_view stage, const TileKey& key, std::string_view message) {
  CITYLOD_TXN;
  const auto k = codec::stageKey(stage, key);
  s.put(t, s.failed, val(ByteView(k)), codec::encodeFailure(message), "failed",
        std::string(stage) + "/" + key.name());
}

void WriteTxn::eraseFailure(std::string_view stage, const TileKey& key) {
  CITYLOD_TXN;
  const auto k = codec::stageKey(stage, key);
  s.del(t, s.failed, val(ByteView(k)), "failed", std::string(stage) + "/" + key.name());
}

#undef CITYLOD_TXN

// ---- TileStore ---------------------------------------------------------------------------

TileStore::TileStore(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

TileStore::~TileStore() {
  assert(impl_->openTxns == 0 && "every ReadTxn must be destroyed before its TileStore");
}

std::unique_ptr<TileStore> TileStore::open(const Options& options) {
  auto impl = std::make_unique<Impl>();
  Impl& s = *impl;
  s.options = options;
  if (options.path.empty()) throw StoreError("tile store: empty path");

  namespace fs = std::filesystem;
  std::error_code ec;
  if (!options.readOnly) {
    fs::create_directories(options.path, ec);
    if (ec) throw StoreError(s.prefix() + "cannot create the directory: " + ec.message(), ec.value());
  }
  if (!fs::is_directory(options.path, ec))
    throw StoreError(s.prefix() + "not a directory" + (options.readOnly ? " (read-only open)" : ""));

  const long page = sysconf(_SC_PAGESIZE);
  const std::size_t ps = page > 0 ? std::size_t(page) : 4096;
  std::size_t initial = std::max(options.initialMapBytes, kMinMapPages * ps);
  initial = (initial + ps - 1) / ps * ps;
  s.options.maxMapBytes = std::max(options.maxMapBytes, initial);

  s.check(mdb_env_create(&s.env), "mdb_env_create");
  s.check(mdb_env_set_maxdbs(s.env, 16), "mdb_env_set_maxdbs");
  s.check(mdb_env_set_maxreaders(s.env, 1024), "mdb_env_set_maxreaders");
  s.check(mdb_env_set_mapsize(s.env, initial), "mdb_env_set_mapsize");
  // MDB_NORDAHEAD: records are read at random (one node at a time), and read-ahead would only
  // bring neighbouring records into the process's resident set.
  const unsigned flags = MDB_NOTLS | MDB_NORDAHEAD | (options.readOnly ? MDB_RDONLY : 0u);
  s.check(mdb_env_open(s.env, options.path.c_str(), flags, 0644), "mdb_env_open");

  MDB_txn* txn = nullptr;
  s.check(mdb_txn_begin(s.env, nullptr, options.readOnly ? MDB_RDONLY : 0u, &txn), "mdb_txn_begin(open)");
  try {
    const struct {
      const char* name;
      MDB_dbi* dbi;
    } dbs[] = {{"meta", &s.meta},         {"sources", &s.sources}, {"nodes", &s.nodes},
               {"meshes", &s.meshes},     {"textures", &s.textures}, {"done", &s.done},
               {"failed", &s.failed}};
    for (const auto& d : dbs) {
      const int rc = mdb_dbi_open(txn, d.name, options.readOnly ? 0u : unsigned(MDB_CREATE), d.dbi);
      if (rc == MDB_NOTFOUND) throw StoreError(s.prefix() + "not a citylod store: database '" + d.name + "' is missing", rc);
      s.check(rc, std::string("mdb_dbi_open ") + d.name);
    }
    const std::string fmtKey(codec::kStoreFormatKey);
    const auto v = s.get(txn, s.meta, val(std::string_view(fmtKey)), "meta", fmtKey);
    const std::string want = std::to_string(codec::kStoreFormat);
    if (v) {
      const std::string have = s.decode("meta", fmtKey, [&] { return codec::decodeMeta(*v); });
      if (have != want)
        throw StoreError(s.prefix() + "store format " + have + ", this build reads format " + want);
    } else if (!options.readOnly) {
      s.put(txn, s.meta, val(std::string_view(fmtKey)), codec::encodeMeta(want), "meta", fmtKey);
    } else {
      throw StoreError(s.prefix() + "not a citylod store: meta '" + fmtKey + "' is missing");
    }
  } catch (...) {
    mdb_txn_abort(txn);
    throw;
  }
  s.check(mdb_txn_commit(txn), "mdb_txn_commit(open)");
  return std::unique_ptr<TileStore>(new TileStore(std::move(impl)));
}

ReadTxn TileStore::read() {
  Impl& s = *impl_;
  for (;;) {
    MDB_txn* txn = nullptr;
    int rc;
    {
      SharedGate g(s.gate);
      rc = mdb_txn_begin(s.env, nullptr, MDB_RDONLY, &txn);
    }
    if (rc == MDB_MAP_RESIZED) {
      s.adoptForeignMapSize();
      continue;
    }
    s.check(rc, "mdb_txn_begin(read)");
    return ReadTxn(this, txn, false);
  }
}

void TileStore::write(const std::function<void(WriteTxn&)>& body) {
  Impl& s = *impl_;
  if (s.options.readOnly) throw StoreError(s.prefix() + "write() on a store opened read-only");
  if (s.writerThread.load() == std::this_thread::get_id())
    throw std::logic_error("TileStore::write() called from inside a write() body: nested write "
                           "transactions are not supported");
  std::lock_guard lock(s.writerMutex);
  s.writerThread = std::this_thread::get_id();
  struct Reset {
    Impl& s;
    ~Reset() { s.writerThread = std::thread::id(); }
  } reset{s};

  for (;;) {
    MDB_txn* raw = nullptr;
    int rc;
    {
      SharedGate g(s.gate);
      rc = mdb_txn_begin(s.env, nullptr, 0, &raw);
    }
    if (rc == MDB_MAP_RESIZED) {
      s.adoptForeignMapSize();
      continue;
    }
    s.check(rc, "mdb_txn_begin(write)");
    s.mapFull = false;
    std::exception_ptr error;
    bool committed = false;
    {
      WriteTxn txn(this, raw, true);
      try {
        body(txn);
        if (txn.txn_ != raw) throw std::logic_error("TileStore::write(): the WriteTxn was moved out of its body");
        if (!s.mapFull) {  // the body may have swallowed a MAP_FULL; the txn is then unusable
          SharedGate g(s.gate);
          rc = mdb_txn_commit(raw);  // frees the txn whatever the outcome
          txn.txn_ = nullptr;
          --s.openTxns;
          if (rc == MDB_MAP_FULL) s.mapFull = true;
          else s.check(rc, "mdb_txn_commit");
          committed = !s.mapFull;
        }
      } catch (...) {
        error = std::current_exception();
      }
    }  // an uncommitted txn aborts here
    if (committed) return;
    if (s.mapFull) {
      s.grow();  // StoreError at maxMapBytes
      continue;
    }
    std::rethrow_exception(error);
  }
}

std::size_t TileStore::mapBytes() const {
  SharedGate g(impl_->gate);
  return impl_->mapSizeLocked();
}

std::size_t TileStore::usedBytes() const {
  SharedGate g(impl_->gate);
  MDB_envinfo info;
  MDB_stat st;
  mdb_env_info(impl_->env, &info);
  mdb_env_stat(impl_->env, &st);
  return (info.me_last_pgno + 1) * std::size_t(st.ms_psize);
}

const std::string& TileStore::path() const { return impl_->options.path; }

}  // namespace citylod

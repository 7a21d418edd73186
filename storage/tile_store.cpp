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
#include <csetjmp>
#include <csignal>

#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <lmdb.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <tuple>

#include "storage/codec.h"
#include "storage/hash.h"
#include "storage/page_check.h"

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

// ---- the fault guard ----------------------------------------------------------------------
// A damaged data.mdb can make LMDB (or our checksum over a value in the map) read past the end
// of the file (SIGBUS) or outside the map (SIGSEGV): a page number, a node offset or a value size
// that is garbage. Every LMDB call and every read of map memory runs inside guarded(): a fault
// there jumps back out and becomes StoreDamaged. A fault anywhere else goes to the handler that
// was installed before (or the default action: the process dies as it would have). The guarded
// regions hold no object with a destructor (only LMDB calls and Hash64), so the jump skips no
// cleanup; the transaction they were in is aborted by its owner as for any other error.

thread_local sigjmp_buf* tlFaultJump = nullptr;
struct sigaction gOldBus {}, gOldSegv {};

extern "C" void onStoreFault(int sig, siginfo_t* info, void* ctx) {
  if (tlFaultJump) siglongjmp(*tlFaultJump, sig);
  const struct sigaction& old = sig == SIGBUS ? gOldBus : gOldSegv;
  if ((old.sa_flags & SA_SIGINFO) && old.sa_sigaction) {
    old.sa_sigaction(sig, info, ctx);
    return;
  }
  if (!(old.sa_flags & SA_SIGINFO) && old.sa_handler != SIG_DFL && old.sa_handler != SIG_IGN) {
    old.sa_handler(sig);
    return;
  }
  ::signal(sig, SIG_DFL);  // returning re-runs the faulting instruction: the default action
}

/// LMDB's own assertions (mdb_assert, on in Debian's build) on a damaged page: inside a guarded
/// call, jump back as for a fault (the message is kept for StoreDamaged); elsewhere LMDB aborts.
thread_local char tlAssertText[256];
extern "C" void onLmdbAssert(MDB_env*, const char* msg) {
  if (!tlFaultJump) return;
  std::snprintf(tlAssertText, sizeof tlAssertText, "%s", msg);
  siglongjmp(*tlFaultJump, SIGABRT);
}

void installFaultGuard() {
  static std::once_flag once;
  std::call_once(once, [] {
    struct sigaction sa {};
    sa.sa_sigaction = onStoreFault;
    // SA_NODEFER: the signal stays unblocked after the jump (sigsetjmp saves no mask: no syscall).
    sa.sa_flags = SA_SIGINFO | SA_NODEFER | SA_ONSTACK;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGBUS, &sa, &gOldBus);
    sigaction(SIGSEGV, &sa, &gOldSegv);
  });
}

/// Runs fn(); returns 0, or the signal (SIGBUS, SIGSEGV) it faulted with.
template <class Fn>
int guarded(Fn&& fn) {
  sigjmp_buf jb;
  sigjmp_buf* const prev = tlFaultJump;
  if (const int sig = sigsetjmp(jb, 0)) {
    tlFaultJump = prev;
    return sig;
  }
  tlFaultJump = &jb;
  try {
    fn();
  } catch (...) {
    tlFaultJump = prev;
    throw;
  }
  tlFaultJump = prev;
  return 0;
}

/// LMDB errors that mean the file is damaged (not the environment giving out).
bool isDamage(int rc) {
  return rc == MDB_CORRUPTED || rc == MDB_PAGE_NOTFOUND || rc == MDB_INVALID || rc == MDB_VERSION_MISMATCH ||
         rc == MDB_CURSOR_FULL || rc == MDB_PAGE_FULL;
}

std::string faultText(int sig) {
  if (sig == SIGABRT) return std::string("LMDB: ") + tlAssertText;
  return sig == SIGBUS ? "a read past the end of data.mdb (SIGBUS)" : "a read outside the store's map (SIGSEGV)";
}

/// A key as text for messages: printable bytes as they are, others as \xNN, at most 80 bytes.
std::string printable(ByteView k) {
  std::string out;
  for (std::size_t i = 0; i < k.size() && i < 80; ++i) {
    const auto ch = k[i];
    if (ch >= 0x20 && ch < 0x7f) {
      out += char(ch);
    } else {
      static const char* hex = "0123456789abcdef";
      out += "\\x";
      out += hex[ch >> 4];
      out += hex[ch & 15];
    }
  }
  if (k.size() > 80) out += "...";
  return out;
}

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

  [[noreturn]] void fail(int rc, const std::string& what, const std::string& where = "data.mdb") const {
    if (isDamage(rc)) damaged(where, what + ": " + mdb_strerror(rc), rc);
    // LMDB reports a failed page write on a full disk as EIO (or ENOSPC): say what it most
    // likely is, the store itself is intact (the transaction was not committed).
    const char* hint = rc == EIO || rc == ENOSPC ? " (disk full? the last transaction was not committed)" : "";
    throw StoreError(prefix() + what + ": " + mdb_strerror(rc) + hint, rc);
  }
  void check(int rc, const std::string& what, const std::string& where = "data.mdb") {
    if (rc == MDB_SUCCESS) return;
    if (rc == MDB_MAP_FULL) mapFull = true;
    fail(rc, what, where);
  }
  [[noreturn]] void damaged(const std::string& where, const std::string& detail, int code = 0) const {
    throw StoreDamaged(options.path, where, detail, code);
  }
  /// Runs an LMDB call (or a read of map memory) under the fault guard.
  template <class Fn>
  void safely(const std::string& where, Fn&& fn) const {
    if (const int sig = guarded(fn)) damaged(where, faultText(sig));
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

  /// The stored value (record and checksum) of `k`, checked: its checksum, under the fault
  /// guard. StoreDamaged at "<db>/<what>" when it does not check.
  std::optional<ByteView> getStored(MDB_txn* txn, MDB_dbi dbi, MDB_val k, const char* db, const std::string& what) {
    const std::string where = std::string(db) + "/" + what;
    MDB_val v{};
    int rc = 0;
    safely(where, [&] { rc = mdb_get(txn, dbi, &k, &v); });
    if (rc == MDB_NOTFOUND) return std::nullopt;
    check(rc, std::string("mdb_get ") + db + " " + what, where);
    const ByteView stored = view(v);
    verify(db, view(k), stored, where);
    return stored;
  }
  /// The record of `k` (the checked value without its checksum).
  std::optional<ByteView> get(MDB_txn* txn, MDB_dbi dbi, MDB_val k, const char* db, const std::string& what) {
    auto v = getStored(txn, dbi, k, db, what);
    if (v) v = v->first(v->size() - codec::kSealSize);
    return v;
  }
  /// Checks a stored value's checksum (under the fault guard: a garbage size can reach past the
  /// file); StoreDamaged at `where` when it does not check.
  void verify(const char* db, ByteView key, ByteView stored, const std::string& where) const {
    if (stored.size() < codec::kSealSize)
      damaged(where, "value of " + std::to_string(stored.size()) + " bytes, shorter than its checksum");
    if (stored.size() > mapSizeLocked()) damaged(where, "value size " + std::to_string(stored.size()) + " exceeds the map");
    bool ok = false;
    safely(where, [&] { ok = codec::sealChecks(db, key, stored); });
    if (!ok) damaged(where, "checksum mismatch");
  }
  /// Writes `record` sealed (record bytes, then its checksum).
  void put(MDB_txn* txn, MDB_dbi dbi, MDB_val k, codec::Bytes record, const char* db, const std::string& what) {
    putStored(txn, dbi, k, codec::seal(db, view(k), std::move(record)), db, what);
  }
  /// Writes a value that is already sealed (a checked value copied from another store).
  void putStored(MDB_txn* txn, MDB_dbi dbi, MDB_val k, ByteView stored, const char* db, const std::string& what) {
    MDB_val v = val(stored);
    const std::string where = std::string(db) + "/" + what;
    int rc = 0;
    safely(where, [&] { rc = mdb_put(txn, dbi, &k, &v, 0); });
    check(rc, std::string("mdb_put ") + db + " " + what, where);
  }
  /// Deletes the key; returns false if it was absent.
  bool del(MDB_txn* txn, MDB_dbi dbi, MDB_val k, const char* db, const std::string& what) {
    const std::string where = std::string(db) + "/" + what;
    int rc = 0;
    safely(where, [&] { rc = mdb_del(txn, dbi, &k, nullptr); });
    if (rc == MDB_NOTFOUND) return false;
    check(rc, std::string("mdb_del ") + db + " " + what, where);
    return true;
  }

  /// Deletes every texture of `key` with an index >= `from`.
  void eraseTexturesFrom(MDB_txn* txn, const TileKey& key, std::uint32_t from) {
    if (from > 0xFFFF) return;
    const auto tk = key.encode();
    MDB_cursor* c = nullptr;
    const std::string where = "textures/" + key.name();
    check(mdb_cursor_open(txn, textures, &c), "mdb_cursor_open textures", where);
    struct Close {
      MDB_cursor* c;
      ~Close() { mdb_cursor_close(c); }
    } close{c};
    auto start = codec::textureKey(key, std::uint16_t(from));
    for (;;) {
      MDB_val k = val(ByteView(start)), v;
      int rc = 0;
      bool mine = false;
      safely(where, [&] {
        rc = mdb_cursor_get(c, &k, &v, MDB_SET_RANGE);
        mine = rc == MDB_SUCCESS && k.mv_size == codec::kTextureKeySize && std::memcmp(k.mv_data, tk.data(), tk.size()) == 0;
      });
      if (rc == MDB_NOTFOUND) return;
      check(rc, "mdb_cursor_get textures " + key.name(), where);
      if (!mine) return;
      safely(where, [&] { rc = mdb_cursor_del(c, 0); });
      check(rc, "mdb_cursor_del textures " + key.name(), where);
    }
  }

  /// Calls fn(key, stored value) for every record of `dbi` in key order, unchecked (the cursor
  /// moves under the fault guard; the caller checks the value).
  template <class Fn>
  void scanStored(MDB_txn* txn, MDB_dbi dbi, const char* db, Fn&& fn) {
    const std::string where = std::string(db) + "/(cursor)";
    MDB_cursor* c = nullptr;
    check(mdb_cursor_open(txn, dbi, &c), std::string("mdb_cursor_open ") + db, where);
    struct Close {
      MDB_cursor* c;
      ~Close() { mdb_cursor_close(c); }
    } close{c};
    MDB_val k{}, v{};
    int rc = 0;
    safely(where, [&] { rc = mdb_cursor_get(c, &k, &v, MDB_FIRST); });
    while (rc != MDB_NOTFOUND) {
      check(rc, std::string("mdb_cursor_get ") + db, where);
      fn(view(k), view(v));
      safely(where, [&] { rc = mdb_cursor_get(c, &k, &v, MDB_NEXT); });
    }
  }
  /// Calls fn(key, record) for every record of `dbi` in key order, each one's checksum checked.
  template <class Fn>
  void scan(MDB_txn* txn, MDB_dbi dbi, const char* db, Fn&& fn) {
    scanStored(txn, dbi, db, [&](ByteView k, ByteView stored) {
      verify(db, k, stored, std::string(db) + "/" + keyText(db, k));
      fn(k, stored.first(stored.size() - codec::kSealSize));
    });
  }
  /// A key of database `db` as text: a tile key's name, a texture's "<name>#<index>", a stage
  /// key's "<stage>/<name>", a meta key as it is; undecodable keys as escaped bytes.
  static std::string keyText(std::string_view db, ByteView k) {
    try {
      if (db == "sources" || db == "nodes" || db == "meshes") return codec::decodeTileKey(k).name();
      if (db == "textures" && k.size() == codec::kTextureKeySize)
        return codec::decodeTileKey(k.first(codec::kTileKeySize)).name() + "#" + std::to_string((k[9] << 8) | k[10]);
      if (db == "done" || db == "failed") {
        const auto [stage, key] = codec::decodeStageKey(k);
        return printable(ByteView(reinterpret_cast<const std::uint8_t*>(stage.data()), stage.size())) + "/" + key.name();
      }
    } catch (const StoreError&) {
    }
    return printable(k);
  }

  /// Runs a decoder; a record that does not decode (or holds another key) is damage at
  /// "<db>/<what>".
  template <class Fn>
  auto decode(const char* db, const std::string& what, Fn&& fn) -> decltype(fn()) {
    try {
      return fn();
    } catch (const StoreDamaged&) {
      throw;
    } catch (const StoreError& e) {
      damaged(std::string(db) + "/" + what, e.what(), e.code());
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
    out.push_back(s.decode("sources", TileStore::Impl::keyText("sources", k), [&] {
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
    out.push_back(s.decode("nodes", TileStore::Impl::keyText("nodes", k), [&] {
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
    s.damaged("meshes/" + key.name(), std::to_string(m.textures.size()) + " textures, more than a u16 index can address");
  for (std::size_t i = 0; i < m.textures.size(); ++i) {
    const auto tk = codec::textureKey(key, std::uint16_t(i));
    const std::string what = key.name() + "#" + std::to_string(i);
    const auto tv = s.get(t, s.textures, val(ByteView(tk)), "textures", what);
    if (!tv) s.damaged("textures/" + what, "missing: the mesh record lists " + std::to_string(m.textures.size()));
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
    out.push_back(s.decode("done", TileStore::Impl::keyText("done", k), [&] { return codec::decodeStageKey(k); }));
  });
  return out;
}

std::optional<std::uint64_t> ReadTxn::contentHash(const TileKey& key) const {
  CITYLOD_TXN;
  const auto k = key.encode();
  const auto nv = s.getStored(t, s.nodes, val(ByteView(k)), "nodes", key.name());
  if (!nv) return std::nullopt;
  const auto mv = s.getStored(t, s.meshes, val(ByteView(k)), "meshes", key.name());
  if (!mv) return std::nullopt;
  // The texture count T is the u32 at offset 44 of the Mesh record (storage/README.md); the
  // record is not decoded. Each record's checksum was just checked over all its bytes, so the
  // identity is the hash of the records' sizes and checksums (one pass over the bytes, not two).
  if (mv->size() < 48 + codec::kSealSize) s.damaged("meshes/" + key.name(), "Mesh record truncated");
  std::size_t textures = 0;
  for (int i = 3; i >= 0; --i) textures = (textures << 8) | (*mv)[44 + std::size_t(i)];
  Hash64 h(0x6e6f6465636f6e74ull);  // "nodecont"
  h.u64(nv->size()).u64(codec::storedSeal(*nv));
  h.u64(mv->size()).u64(codec::storedSeal(*mv));
  h.u64(textures);
  if (textures > 0x10000) s.damaged("meshes/" + key.name(), std::to_string(textures) + " textures, more than a u16 index can address");
  for (std::size_t i = 0; i < textures; ++i) {
    const auto tk = codec::textureKey(key, std::uint16_t(i));
    const std::string what = key.name() + "#" + std::to_string(i);
    const auto tv = s.getStored(t, s.textures, val(ByteView(tk)), "textures", what);
    if (!tv) s.damaged("textures/" + what, "missing: the mesh record lists " + std::to_string(textures));
    h.u64(tv->size()).u64(codec::storedSeal(*tv));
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
    out.push_back(s.decode("failed", TileStore::Impl::keyText("failed", k), [&] {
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

void WriteTxn::eraseMeta(std::string_view key) {
  CITYLOD_TXN;
  s.del(t, s.meta, val(key), "meta", std::string(key));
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

namespace {

/// data.mdb's size in bytes, or -1 when it does not exist.
long long dataFileBytes(const std::string& dir) {
  struct stat st {};
  if (::stat((std::filesystem::path(dir) / "data.mdb").c_str(), &st) != 0) return -1;
  return static_cast<long long>(st.st_size);
}

}  // namespace

std::unique_ptr<TileStore> TileStore::open(const Options& options) { return openChecked(options, false); }

std::unique_ptr<TileStore> TileStore::openChecked(const Options& options, bool salvage) {
  installFaultGuard();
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
  // An existing data.mdb shorter than its two meta pages: LMDB would take an empty one for a new
  // store (silently losing everything) and a cut one for garbage.
  const long long fileBytes = dataFileBytes(options.path);
  if (fileBytes >= 0 && fileBytes < 2 * (long long)ps && !salvage)
    s.damaged("data.mdb", "truncated to " + std::to_string(fileBytes) + " bytes, shorter than its two meta pages");
  std::size_t initial = std::max(options.initialMapBytes, kMinMapPages * ps);
  initial = (initial + ps - 1) / ps * ps;
  s.options.maxMapBytes = std::max(options.maxMapBytes, initial);

  s.check(mdb_env_create(&s.env), "mdb_env_create");
  mdb_env_set_assert(s.env, onLmdbAssert);
  s.check(mdb_env_set_maxdbs(s.env, 16), "mdb_env_set_maxdbs");
  s.check(mdb_env_set_maxreaders(s.env, 1024), "mdb_env_set_maxreaders");
  s.check(mdb_env_set_mapsize(s.env, initial), "mdb_env_set_mapsize");
  // MDB_NORDAHEAD: records are read at random (one node at a time), and read-ahead would only
  // bring neighbouring records into the process's resident set.
  const unsigned flags = MDB_NOTLS | MDB_NORDAHEAD | (options.readOnly ? MDB_RDONLY : 0u);
  s.check(mdb_env_open(s.env, options.path.c_str(), flags, 0644), "mdb_env_open");

  // Before any page is read through the map: the file must hold every page the map says is in
  // use (last page number + 1, times the page size), or a read of the missing tail is a SIGBUS.
  {
    MDB_envinfo info;
    MDB_stat st;
    mdb_env_info(s.env, &info);
    mdb_env_stat(s.env, &st);
    const unsigned long long need = (unsigned long long)(info.me_last_pgno + 1) * st.ms_psize;
    mdb_filehandle_t fd;
    struct stat fst {};
    if (mdb_env_get_fd(s.env, &fd) == MDB_SUCCESS && ::fstat(fd, &fst) == 0 && (unsigned long long)fst.st_size < need &&
        !salvage)
      s.damaged("data.mdb", "truncated: " + std::to_string(fst.st_size) + " bytes, its map needs " + std::to_string(need) +
                                " (page " + std::to_string(info.me_last_pgno) + " of " + std::to_string(st.ms_psize) +
                                " bytes)");
  }

  // Every B-tree page checked before LMDB walks one (storage/page_check.h): a write on a damaged
  // tree would write through its garbage offsets into the heap.
  if (!salvage)
    if (const auto bad = checkLmdbPages((std::filesystem::path(options.path) / "data.mdb").string()))
      s.damaged(bad->where, bad->detail);

  MDB_txn* txn = nullptr;
  {
    int rc = 0;
    s.safely("data.mdb", [&] { rc = mdb_txn_begin(s.env, nullptr, options.readOnly ? MDB_RDONLY : 0u, &txn); });
    s.check(rc, "mdb_txn_begin(open)");
  }
  try {
    const struct {
      const char* name;
      MDB_dbi* dbi;
    } dbs[] = {{"meta", &s.meta},         {"sources", &s.sources}, {"nodes", &s.nodes},
               {"meshes", &s.meshes},     {"textures", &s.textures}, {"done", &s.done},
               {"failed", &s.failed}};
    for (const auto& d : dbs) {
      int rc = 0;
      s.safely(std::string(d.name) + "/(database)",
               [&] { rc = mdb_dbi_open(txn, d.name, options.readOnly ? 0u : unsigned(MDB_CREATE), d.dbi); });
      if (rc == MDB_NOTFOUND && salvage) s.damaged(std::string(d.name) + "/(database)", "missing from the main tree");
      if (rc == MDB_NOTFOUND) throw StoreError(s.prefix() + "not a citylod store: database '" + d.name + "' is missing", rc);
      s.check(rc, std::string("mdb_dbi_open ") + d.name, std::string(d.name) + "/(database)");
    }
    const std::string fmtKey(codec::kStoreFormatKey);
    const std::string want = std::to_string(codec::kStoreFormat);
    const std::string where = "meta/" + fmtKey;
    MDB_val k = val(std::string_view(fmtKey)), v{};
    int rc = 0;
    s.safely(where, [&] { rc = mdb_get(txn, s.meta, &k, &v); });
    if (rc != MDB_NOTFOUND) s.check(rc, "mdb_get meta " + fmtKey, where);
    const ByteView kb(reinterpret_cast<const std::uint8_t*>(fmtKey.data()), fmtKey.size());
    std::optional<std::string> legacy;
    if (rc == MDB_SUCCESS) s.safely(where, [&] { legacy = codec::legacyStoreFormat(view(v)); });
    if (legacy) {
      // A store written before records were sealed (format 2 and older): refused as any other
      // format is, naming both, never read as damage.
      throw StoreError(s.prefix() + "store format " + *legacy + ", this build reads format " + want +
                       " (a store of an older citylod: start it fresh with `citylod build --force`, or use another "
                       "output folder)");
    }
    if (rc == MDB_SUCCESS) {
      std::optional<std::string> have;
      try {
        s.verify("meta", kb, view(v), where);
        const ByteView record = view(v).first(v.mv_size - codec::kSealSize);
        have = s.decode("meta", fmtKey, [&] { return codec::decodeMeta(record); });
      } catch (const StoreDamaged&) {
        if (!salvage) throw;  // --repair: the scan reports it; the repaired store is stamped anew
      }
      if (have && *have != want)
        throw StoreError(s.prefix() + "store format " + *have + ", this build reads format " + want);
    } else if (!options.readOnly) {
      s.put(txn, s.meta, k, codec::encodeMeta(want), "meta", fmtKey);
    } else if (!salvage) {
      throw StoreError(s.prefix() + "not a citylod store: meta '" + fmtKey + "' is missing");
    }
  } catch (...) {
    mdb_txn_abort(txn);
    throw;
  }
  {
    int rc = 0;
    s.safely("data.mdb", [&] { rc = mdb_txn_commit(txn); });
    s.check(rc, "mdb_txn_commit(open)");
  }
  return std::unique_ptr<TileStore>(new TileStore(std::move(impl)));
}

ReadTxn TileStore::read() {
  Impl& s = *impl_;
  for (;;) {
    MDB_txn* txn = nullptr;
    int rc;
    {
      SharedGate g(s.gate);
      s.safely("data.mdb", [&] { rc = mdb_txn_begin(s.env, nullptr, MDB_RDONLY, &txn); });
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
      s.safely("data.mdb", [&] { rc = mdb_txn_begin(s.env, nullptr, 0, &raw); });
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
          // Frees the txn whatever the outcome; a fault inside leaves it to the process's exit.
          txn.txn_ = nullptr;  // not aborted by ~WriteTxn after this, whatever happens
          --s.openTxns;
          s.safely("data.mdb", [&] { rc = mdb_txn_commit(raw); });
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

// ---- --repair ------------------------------------------------------------------------------

namespace {

using DbMember = MDB_dbi TileStore::Impl::*;
struct DbRef {
  const char* name;
  DbMember dbi;
};
const DbRef kDbs[] = {{"meta", &TileStore::Impl::meta},         {"sources", &TileStore::Impl::sources},
                      {"nodes", &TileStore::Impl::nodes},       {"meshes", &TileStore::Impl::meshes},
                      {"textures", &TileStore::Impl::textures}, {"done", &TileStore::Impl::done},
                      {"failed", &TileStore::Impl::failed}};

/// The node a meta record belongs to: the leaf phases' backups of a tile's original data
/// ("colour/orig/<hex key>", "stitch/orig/<hex key>"; storage/README.md).
std::optional<TileKey> metaNode(std::string_view key) {
  std::string_view hex;
  for (std::string_view p : {std::string_view("colour/orig/"), std::string_view("stitch/orig/")})
    if (key.substr(0, p.size()) == p) hex = key.substr(p.size());
  if (hex.size() != 2 * codec::kTileKeySize) return std::nullopt;
  std::uint8_t b[codec::kTileKeySize];
  auto digit = [](char c) { return c >= '0' && c <= '9' ? c - '0' : c >= 'a' && c <= 'f' ? c - 'a' + 10 : -1; };
  for (std::size_t i = 0; i < codec::kTileKeySize; ++i) {
    const int hi = digit(hex[2 * i]), lo = digit(hex[2 * i + 1]);
    if (hi < 0 || lo < 0) return std::nullopt;
    b[i] = std::uint8_t(hi * 16 + lo);
  }
  try {
    return codec::decodeTileKey(ByteView(b, codec::kTileKeySize));
  } catch (const StoreError&) {
    return std::nullopt;
  }
}

/// Meta records every build writes again (or that only mark a finished part): dropping one loses
/// nothing.
bool metaRewritten(std::string_view key) {
  return key == "manifest" || key == "merge.plan" || key == "job.complete" || key.substr(0, 5) == "hash." ||
         key == codec::kStoreFormatKey;
}

std::string_view asText(ByteView k) { return {reinterpret_cast<const char*>(k.data()), k.size()}; }

/// Decodes a checked record of database `db` as its readers do (StoreError when it does not).
void decodeRecord(std::string_view db, ByteView k, ByteView rec) {
  if (db == "meta") {
    codec::decodeMeta(rec);
  } else if (db == "sources") {
    if (codec::decodeSource(rec).key != codec::decodeTileKey(k)) throw StoreError("record holds another key");
  } else if (db == "nodes") {
    if (codec::decodeNodeInfo(rec).key != codec::decodeTileKey(k)) throw StoreError("record holds another key");
  } else if (db == "meshes") {
    codec::decodeTileKey(k);
    codec::decodeMeshTextureSizes(rec);
  } else if (db == "textures") {
    if (k.size() != codec::kTextureKeySize) throw StoreError("texture key of " + std::to_string(k.size()) + " bytes");
    codec::decodeTileKey(k.first(codec::kTileKeySize));
    codec::decodeTexture(rec);
  } else if (db == "done") {
    codec::decodeStageKey(k);
    codec::decodeDone(rec);
  } else {
    codec::decodeStageKey(k);
    codec::decodeFailure(rec);
  }
}

/// The tile key of a record of `db` (the node it belongs to), when its key decodes.
std::optional<TileKey> recordNode(std::string_view db, ByteView k) {
  try {
    if (db == "sources" || db == "nodes" || db == "meshes") return codec::decodeTileKey(k);
    if (db == "textures" && k.size() == codec::kTextureKeySize) return codec::decodeTileKey(k.first(codec::kTileKeySize));
    if (db == "done" || db == "failed") return codec::decodeStageKey(k).second;
    if (db == "meta") return metaNode(asText(k));
  } catch (const StoreError&) {
  }
  return std::nullopt;
}

}  // namespace

std::unique_ptr<TileStore> TileStore::openRepaired(const Options& options, RepairReport& report) {
  namespace fs = std::filesystem;
  if (options.readOnly) throw std::logic_error("TileStore::openRepaired: the store is written");
  report = RepairReport{};
  if (dataFileBytes(options.path) < 0) return open(options);  // no store yet: nothing to repair
  // lock.mdb holds only the reader table and the writer's lock (the caller holds the output
  // folder's lock, so no other process uses the store): a damaged one must not cost the records.
  {
    std::error_code ec;
    fs::remove(fs::path(options.path) / "lock.mdb", ec);
  }

  // Calls fn(key, stored value, detail) for every record of `d` (detail: empty when the record
  // checks and decodes, else what is wrong); returns what stopped the cursor, empty if nothing.
  auto scanDb = [](TileStore& st, const DbRef& d, const auto& fn) -> std::string {
    Impl& s = *st.impl_;
    try {
      ReadTxn r = st.read();
      s.scanStored(static_cast<MDB_txn*>(r.txn_), s.*d.dbi, d.name, [&](ByteView k, ByteView stored) {
        std::string detail;
        try {
          s.verify(d.name, k, stored, d.name);
          decodeRecord(d.name, k, stored.first(stored.size() - codec::kSealSize));
        } catch (const StoreDamaged& e) {
          detail = e.detail();
        } catch (const StoreError& e) {
          detail = e.what();
        }
        fn(k, stored, detail);
      });
      return {};
    } catch (const StoreDamaged& e) {
      return e.detail();
    } catch (const StoreError& e) {  // any other LMDB error while walking a damaged store
      return e.what();
    }
  };

  // ---- pass 1: check every record; find the nodes whose records are damaged or incomplete ----
  std::set<TileKey> affected, nodes;
  std::map<TileKey, std::size_t> meshTextures;
  std::map<TileKey, std::set<std::size_t>> textures;
  std::string fresh;  // why the store cannot be repaired record by record
  const long page = sysconf(_SC_PAGESIZE);
  if (const long long bytes = dataFileBytes(options.path); bytes < 2LL * (page > 0 ? page : 4096)) {
    report.damaged.push_back("data.mdb (truncated to " + std::to_string(bytes) + " bytes, shorter than its two meta pages)");
    fresh = "data.mdb holds no store";
  } else try {
    // The file's structure (size, B-tree pages) first: damage there that no record shows (a cut
    // free page, a damaged branch page) still needs the store rebuilt from its records.
    if (const auto bad = checkLmdbPages((fs::path(options.path) / "data.mdb").string()))
      report.damaged.push_back(bad->where + " (" + bad->detail + ")");
    Options ro = options;
    ro.readOnly = true;
    auto old = openChecked(ro, /*salvage=*/true);
    for (const DbRef& d : kDbs) {
      const std::string db = d.name;
      const std::string stopped = scanDb(*old, d, [&](ByteView k, ByteView stored, const std::string& detail) {
        const auto node = recordNode(db, k);
        if (!detail.empty()) {
          report.damaged.push_back(db + "/" + Impl::keyText(db, k) + " (" + detail + ")");
          if (node) affected.insert(*node);
          else if (db == "meta" && !metaRewritten(asText(k)) && fresh.empty())
            fresh = "damaged meta record '" + printable(k) + "': the leaf phases' shared records are not rebuilt one by one";
          return;
        }
        if (db == "nodes") nodes.insert(*node);
        else if (db == "meshes") meshTextures[*node] = codec::decodeMeshTextureSizes(stored.first(stored.size() - codec::kSealSize)).size();
        else if (db == "textures") textures[*node].insert(std::size_t((k[9] << 8) | k[10]));
      });
      if (!stopped.empty()) {
        report.damaged.push_back(db + " (" + stopped + "; the records after it are lost)");
        if (db == "meta" && fresh.empty()) fresh = "the meta database is damaged: " + stopped;
      }
    }
  } catch (const StoreDamaged& e) {
    if (fresh.empty()) fresh = e.where() + ": " + e.detail();
    if (report.damaged.empty()) report.damaged.push_back(e.where() + " (" + e.detail() + ")");
  }
  if (report.damaged.empty()) return open(options);  // every record checks: nothing to do

  // A node is whole when its NodeInfo, its Mesh record and every texture the mesh lists are there.
  for (const TileKey& k : nodes) {
    auto m = meshTextures.find(k);
    if (m == meshTextures.end()) {
      affected.insert(k);
      continue;
    }
    const auto& have = textures[k];
    for (std::size_t i = 0; i < m->second; ++i)
      if (!have.count(i)) {
        affected.insert(k);
        break;
      }
  }
  for (const auto& [k, n] : meshTextures)
    if (!nodes.count(k)) affected.insert(k);
  for (const auto& [k, t] : textures)
    if (!meshTextures.count(k)) affected.insert(k);

  const fs::path dir(options.path);
  if (!fresh.empty()) {  // start the store fresh: every node is built again
    report.startedFresh = true;
    report.freshReason = fresh;
    std::error_code ec;
    for (const char* f : {"data.mdb", "lock.mdb"}) {
      fs::remove(dir / f, ec);
      if (ec) throw StoreError("tile store '" + options.path + "': --repair cannot remove " + f + ": " + ec.message(), ec.value());
    }
    return open(options);
  }

  // ---- pass 2: copy every checked record into a new store, without the affected nodes --------
  // The damaged environment is only read (its free-page list may be damaged too); the repaired
  // store is a new one, swapped in when complete.
  std::set<TileKey> above;  // the nodes above an affected one: their lod is redone
  for (TileKey k : affected)
    while (k.level > 0) {
      k = k.parent();
      above.insert(k);
    }
  const fs::path fresh2 = dir.string() + ".repair", aside = dir.string() + ".damaged";
  std::error_code ec;
  fs::remove_all(fresh2, ec);
  fs::remove_all(aside, ec);
  {
    Options ro = options;
    ro.readOnly = true;
    auto old = openChecked(ro, /*salvage=*/true);
    Options no = options;
    no.path = fresh2.string();
    no.initialMapBytes = std::max(options.initialMapBytes, std::size_t(std::max(0LL, dataFileBytes(options.path))));
    auto dst = open(no);
    // One transaction per 64 MiB (one commit, one fsync, for a small store).
    struct Rec {
      const DbRef* d;
      codec::Bytes key, value;
    };
    std::vector<Rec> batch;
    std::size_t batchBytes = 0;
    auto flush = [&] {
      dst->write([&](WriteTxn& t) {
        Impl& s = *dst->impl_;
        for (const Rec& r : batch)
          s.putStored(static_cast<MDB_txn*>(t.txn_), s.*(r.d->dbi), val(ByteView(r.key)), r.value, r.d->name,
                      Impl::keyText(r.d->name, r.key));
      });
      batch.clear();
      batchBytes = 0;
    };
    for (const DbRef& d : kDbs) {
      const std::string db = d.name;
      scanDb(*old, d, [&](ByteView k, ByteView stored, const std::string& detail) {
        if (!detail.empty()) return;  // damaged: dropped
        const auto node = recordNode(db, k);
        if (db == "meta" && asText(k) == codec::kStoreFormatKey) return;  // the new store has its own
        if (node && affected.count(*node) && db != "failed" && db != "sources") return;
        if (db == "done" && codec::decodeStageKey(k).first == "lod" && (above.count(*node) || !nodes.count(*node))) return;
        batch.push_back({&d, codec::Bytes(k.begin(), k.end()), codec::Bytes(stored.begin(), stored.end())});
        batchBytes += k.size() + stored.size();
        ++report.keptRecords;
        if (batchBytes >= (std::size_t(64) << 20)) flush();
      });
    }
    if (!batch.empty()) flush();
  }
  for (const TileKey& k : affected)
    if (nodes.count(k) || meshTextures.count(k) || textures.count(k)) ++report.droppedNodes;
  fs::rename(dir, aside, ec);
  if (ec) throw StoreError("tile store '" + options.path + "': --repair cannot move the damaged store aside: " + ec.message(), ec.value());
  fs::rename(fresh2, dir, ec);
  if (ec) throw StoreError("tile store '" + options.path + "': --repair cannot move the repaired store in: " + ec.message(), ec.value());
  fs::remove_all(aside, ec);
  return open(options);
}

}  // namespace citylod

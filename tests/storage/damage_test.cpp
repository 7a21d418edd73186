// Records that check themselves (issue 22 item 4): every value read is checked against its
// checksum; a damaged record, a truncated data.mdb or an LMDB structure error is StoreDamaged
// ("store damaged at <database>/<key> (<what>) in '<store>': rerun with --repair"), never a crash;
// an older store format is refused by name; openRepaired drops exactly the damaged nodes and the
// completion records above them.
#include <gtest/gtest.h>

#include <lmdb.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "storage/codec.h"
#include "storage/tile_store.h"
#include "test_util.h"

namespace citylod {
namespace {

using namespace citylod::test;
namespace fs = std::filesystem;

std::unique_ptr<TileStore> openStore(const std::string& path, bool readOnly = false) {
  TileStore::Options o;
  o.path = path;
  o.initialMapBytes = 1u << 20;
  o.readOnly = readOnly;
  return TileStore::open(o);
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

/// Flips one byte of data.mdb in the middle of the first occurrence of `marker`.
void flipInFile(const std::string& dir, const std::string& marker) {
  const fs::path p = fs::path(dir) / "data.mdb";
  std::string bytes = slurp(p);
  const auto at = bytes.find(marker);
  ASSERT_NE(at, std::string::npos) << "marker not in data.mdb";
  std::fstream f(p, std::ios::in | std::ios::out | std::ios::binary);
  f.seekp(std::streamoff(at + marker.size() / 2));
  f.put(char(bytes[at + marker.size() / 2] ^ 0x5a));
}

/// A texture whose bytes hold `marker` (so the test finds it in the file).
Mesh markedMesh(std::mt19937_64& rng, const std::string& marker) {
  Mesh m = makeMesh(rng, 40, 1, 3000);
  std::copy(marker.begin(), marker.end(), m.textures[0].bytes.begin() + 100);
  return m;
}

// A small tree: leaves A, B under P, P under the root R; completion records for each.
struct Tree {
  TileKey a{2, 0, 0}, b{2, 1, 0}, p{1, 0, 0}, r{0, 0, 0};
};

void writeTree(TileStore& store, const Tree& t, std::mt19937_64& rng) {
  const Mesh ma = markedMesh(rng, "MARKER-A-0123456789"), mb = markedMesh(rng, "MARKER-B-0123456789");
  const Mesh mp = makeMesh(rng, 30, 1, 2000), mr = makeMesh(rng, 20, 1, 1000);
  store.write([&](WriteTxn& w) {
    w.putNode(makeNode(t.a, ma), ma);
    w.putNode(makeNode(t.b, mb), mb);
    w.putNode(makeNode(t.p, mp), mp);
    w.putNode(makeNode(t.r, mr), mr);
    w.putDone("ingest", t.a, {"h", 1, 2, 3, "stamp"});
    w.putDone("ingest", t.b, {"h", 1, 2, 3, "stamp"});
    w.putDone("export", t.a, {"h", 1, 2, 3});
    w.putDone("lod", t.p, {"h", 1, 2, 3});
    w.putDone("lod", t.r, {"h", 1, 2, 3});
    w.putFailure("lod", t.r, "kept");
    w.putMeta("manifest", "{}");
  });
}

TEST(StoreDamage, AFlippedByteIsANamedErrorOnEveryRead) {
  const std::string dir = scratchDir();
  std::mt19937_64 rng(31);
  const Tree t;
  writeTree(*openStore(dir), t, rng);
  flipInFile(dir, "MARKER-A-0123456789");
  auto store = openStore(dir);
  auto expectDamage = [&](auto&& read, const char* what) {
    try {
      read();
      ADD_FAILURE() << what << ": the damaged texture was read without an error";
    } catch (const StoreDamaged& e) {
      EXPECT_EQ(e.where(), "textures/L2_0_0#0") << what;
      EXPECT_EQ(e.detail(), "checksum mismatch") << what;
      const std::string w = e.what();
      EXPECT_NE(w.find("store damaged at textures/L2_0_0#0 (checksum mismatch)"), std::string::npos) << w;
      EXPECT_NE(w.find(dir), std::string::npos) << "names the store: " << w;
      EXPECT_NE(w.find("rerun with --repair"), std::string::npos) << w;
    }
  };
  expectDamage([&] { store->read().getMesh(t.a, true); }, "getMesh");
  expectDamage([&] { store->read().getTexture(t.a, 0); }, "getTexture");
  expectDamage([&] { store->read().contentHash(t.a); }, "contentHash");
  // Everything else still reads.
  EXPECT_TRUE(store->read().getMesh(t.b, true));
  EXPECT_TRUE(store->read().getNode(t.a));
  EXPECT_TRUE(store->read().getMesh(t.a, false)) << "the mesh record itself is intact";
}

TEST(StoreDamage, AMissingTextureIsDamageToo) {
  const std::string dir = scratchDir();
  std::mt19937_64 rng(32);
  const Mesh m = makeMesh(rng, 40, 2, 100);
  auto store = openStore(dir);
  store->write([&](WriteTxn& w) { w.putNode(makeNode({1, 1, 1}, m), m); });
  store.reset();
  {  // delete texture #1 behind the store's back
    MDB_env* env = nullptr;
    ASSERT_EQ(mdb_env_create(&env), 0);
    mdb_env_set_maxdbs(env, 16);
    ASSERT_EQ(mdb_env_open(env, dir.c_str(), 0, 0644), 0);
    MDB_txn* txn = nullptr;
    ASSERT_EQ(mdb_txn_begin(env, nullptr, 0, &txn), 0);
    MDB_dbi dbi;
    ASSERT_EQ(mdb_dbi_open(txn, "textures", 0, &dbi), 0);
    auto k = codec::textureKey({1, 1, 1}, 1);
    MDB_val key{k.size(), k.data()};
    ASSERT_EQ(mdb_del(txn, dbi, &key, nullptr), 0);
    ASSERT_EQ(mdb_txn_commit(txn), 0);
    mdb_env_close(env);
  }
  store = openStore(dir);
  try {
    store->read().getMesh({1, 1, 1}, true);
    FAIL() << "a mesh with a missing texture was read";
  } catch (const StoreDamaged& e) {
    EXPECT_EQ(e.where(), "textures/L1_1_1#1");
    EXPECT_NE(e.detail().find("missing"), std::string::npos) << e.what();
  }
}

TEST(StoreDamage, ATruncatedFileIsANamedErrorBeforeAnyRead) {
  const std::string dir = scratchDir();
  std::mt19937_64 rng(33);
  writeTree(*openStore(dir), Tree{}, rng);
  const auto size = fs::file_size(fs::path(dir) / "data.mdb");
  for (const std::uintmax_t cut : {size - 4096, size / 2, std::uintmax_t(5000), std::uintmax_t(0)}) {
    const std::string copy = dir + "-cut";
    fs::remove_all(copy);
    fs::copy(dir, copy);
    fs::resize_file(fs::path(copy) / "data.mdb", cut);
    for (const bool ro : {false, true}) {
      try {
        openStore(copy, ro);
        ADD_FAILURE() << "a data.mdb cut to " << cut << " bytes opened";
      } catch (const StoreDamaged& e) {
        EXPECT_EQ(e.where(), "data.mdb");
        EXPECT_NE(e.detail().find("truncated"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find(copy), std::string::npos) << e.what();
      }
    }
  }
}

TEST(StoreDamage, AnOlderStoreFormatIsRefusedByNameNotAsDamage) {
  const std::string dir = scratchDir();
  fs::create_directories(dir);
  {  // a format-2 store: unsealed records
    MDB_env* env = nullptr;
    ASSERT_EQ(mdb_env_create(&env), 0);
    mdb_env_set_maxdbs(env, 16);
    ASSERT_EQ(mdb_env_open(env, dir.c_str(), 0, 0644), 0);
    MDB_txn* txn = nullptr;
    ASSERT_EQ(mdb_txn_begin(env, nullptr, 0, &txn), 0);
    MDB_dbi dbi = 0;
    for (const char* db : {"meta", "sources", "nodes", "meshes", "textures", "done", "failed"})
      ASSERT_EQ(mdb_dbi_open(txn, db, MDB_CREATE, &dbi), 0);
    ASSERT_EQ(mdb_dbi_open(txn, "meta", 0, &dbi), 0);
    std::string key(codec::kStoreFormatKey);
    std::uint8_t v2[] = {'M', 'E', 'T', 2, 1, 0, 0, 0, '2'};
    MDB_val k{key.size(), key.data()}, v{sizeof v2, v2};
    ASSERT_EQ(mdb_put(txn, dbi, &k, &v, 0), 0);
    ASSERT_EQ(mdb_txn_commit(txn), 0);
    mdb_env_close(env);
  }
  for (const bool ro : {false, true}) {
    try {
      openStore(dir, ro);
      FAIL() << "a format-2 store opened";
    } catch (const StoreDamaged& e) {
      FAIL() << "an older format reported as damage: " << e.what();
    } catch (const StoreError& e) {
      const std::string w = e.what();
      EXPECT_NE(w.find("store format 2, this build reads format " + std::to_string(codec::kStoreFormat)), std::string::npos) << w;
      EXPECT_NE(w.find("--force"), std::string::npos) << w;
    }
  }
  TileStore::RepairReport rep;
  TileStore::Options o;
  o.path = dir;
  EXPECT_THROW(TileStore::openRepaired(o, rep), StoreError) << "--repair does not take an older store for damage";
  EXPECT_FALSE(fs::exists(dir + ".repair"));
}

TEST(StoreDamage, RepairDropsTheDamagedNodeAndTheLodRecordsAboveIt) {
  const std::string dir = scratchDir();
  std::mt19937_64 rng(34);
  const Tree t;
  writeTree(*openStore(dir), t, rng);
  std::optional<std::uint64_t> hashB, hashP;
  std::optional<Mesh> meshB;
  {
    auto before = openStore(dir, true);
    auto r = before->read();
    hashB = r.contentHash(t.b);
    hashP = r.contentHash(t.p);
    meshB = r.getMesh(t.b, true);
  }
  flipInFile(dir, "MARKER-A-0123456789");

  TileStore::Options o;
  o.path = dir;
  o.initialMapBytes = 1u << 20;
  TileStore::RepairReport rep;
  {
    auto store = TileStore::openRepaired(o, rep);
    ASSERT_EQ(rep.damaged.size(), 1u);
    EXPECT_EQ(rep.damaged[0], "textures/L2_0_0#0 (checksum mismatch)");
    EXPECT_EQ(rep.droppedNodes, 1u);
    EXPECT_FALSE(rep.startedFresh);
    EXPECT_FALSE(fs::exists(dir + ".repair"));
    EXPECT_FALSE(fs::exists(dir + ".damaged"));
    auto r = store->read();
    EXPECT_FALSE(r.getNode(t.a)) << "the damaged node goes whole";
    EXPECT_FALSE(r.getMesh(t.a, false));
    EXPECT_FALSE(r.getTexture(t.a, 0));
    EXPECT_FALSE(r.getDone("ingest", t.a)) << "and every completion record of it";
    EXPECT_FALSE(r.getDone("export", t.a));
    EXPECT_FALSE(r.getDone("lod", t.p)) << "the nodes above it are redone";
    EXPECT_FALSE(r.getDone("lod", t.r));
    EXPECT_EQ(r.contentHash(t.b), hashB) << "the others stay as they were";
    EXPECT_EQ(r.contentHash(t.p), hashP) << "a node above keeps its records (its lod is redone)";
    expectSameMesh(*meshB, *r.getMesh(t.b, true));
    EXPECT_TRUE(r.getDone("ingest", t.b));
    EXPECT_EQ(r.getFailure("lod", t.r), "kept");
    EXPECT_EQ(r.getMeta("manifest"), "{}");
    EXPECT_EQ(r.getMeta(codec::kStoreFormatKey), std::to_string(codec::kStoreFormat));
  }
  // Repairing a sound store changes nothing (the file is not even rewritten).
  const std::string bytes = slurp(fs::path(dir) / "data.mdb");
  {
    auto store = TileStore::openRepaired(o, rep);
    EXPECT_TRUE(rep.damaged.empty());
    EXPECT_EQ(rep.droppedNodes, 0u);
    EXPECT_EQ(store->read().contentHash(t.b), hashB);
  }
  EXPECT_EQ(slurp(fs::path(dir) / "data.mdb"), bytes);
}

TEST(StoreDamage, EveryPageOverwrittenIsCaughtOrHarmless) {
  // A store of small records (inline values: many leaf and branch pages). Each page in turn is
  // overwritten with garbage: opening and reading everything either gives the records as written
  // or StoreDamaged; a write after a successful open works. Never a crash (the test would die).
  const std::string dir = scratchDir();
  std::mt19937_64 rng(36);
  std::vector<std::pair<NodeInfo, Mesh>> nodes;
  {
    auto store = openStore(dir);
    for (std::uint32_t i = 0; i < 120; ++i) {
      Mesh m = makeMesh(rng, 4, 1, 40);
      nodes.emplace_back(makeNode({6, i, i % 7}, m), m);
    }
    store->write([&](WriteTxn& w) {
      for (const auto& [n, m] : nodes) {
        w.putNode(n, m);
        w.putDone("ingest", n.key, {"h", 1, 2, 3, "stamp"});
      }
    });
    store->write([&](WriteTxn& w) {  // some free pages too
      for (std::size_t i = 0; i < nodes.size(); i += 3) w.eraseDone("ingest", nodes[i].first.key);
    });
  }
  const auto pages = fs::file_size(fs::path(dir) / "data.mdb") / 4096;
  ASSERT_GT(pages, 8u);
  std::size_t structural = 0, records = 0, harmless = 0;
  for (std::uintmax_t page = 2; page < pages; ++page) {
    const std::string copy = dir + "-page";
    fs::remove_all(copy);
    fs::copy(dir, copy);
    {
      std::string garbage(4096, '\0');
      for (auto& c : garbage) c = char(rng());
      std::fstream f(fs::path(copy) / "data.mdb", std::ios::in | std::ios::out | std::ios::binary);
      f.seekp(std::streamoff(page * 4096));
      f.write(garbage.data(), std::streamsize(garbage.size()));
    }
    try {
      auto store = openStore(copy);
      auto r = store->read();
      const auto listed = r.listNodes();
      ASSERT_EQ(listed.size(), nodes.size()) << "page " << page << ": records vanished without an error";
      for (const auto& [n, m] : nodes) {
        expectSameNode(n, *r.getNode(n.key));
        expectSameMesh(m, *r.getMesh(n.key, true));
      }
      (void)r.listDone();
      (void)r.listFailures();
      (void)r.listSources();
      store->write([&](WriteTxn& w) { w.putDone("lod", nodes[0].first.key, {"h", 1}); });
      ++harmless;
    } catch (const StoreDamaged& e) {
      ++(e.where().find("(structure)") != std::string::npos || e.where() == "data.mdb" ? structural : records);
    }
    // --repair (every fourth page, to keep the test short) then leaves a sound store in which
    // every node is whole or gone with its records.
    if (page % 4) continue;
    TileStore::Options o;
    o.path = copy;
    o.initialMapBytes = 1u << 20;
    TileStore::RepairReport rep;
    auto store = TileStore::openRepaired(o, rep);
    auto r = store->read();
    for (const auto& [n, m] : nodes) {
      if (const auto got = r.getNode(n.key)) {
        expectSameNode(n, *got);
        expectSameMesh(m, *r.getMesh(n.key, true));
      } else {
        EXPECT_FALSE(r.getMesh(n.key, false)) << "page " << page << ": " << n.key.name();
        EXPECT_FALSE(r.getDone("ingest", n.key)) << "page " << page << ": " << n.key.name();
      }
    }
    (void)r.listDone();
  }
  EXPECT_GT(structural, 0u) << "no overwritten page was a tree page";
  EXPECT_GT(structural + records, pages / 4) << "most pages hold something";
  std::printf("%ju pages: %zu caught by the page check, %zu by a record, %zu unused\n", pages - 2, structural, records, harmless);
}

TEST(StoreDamage, RepairOfATruncatedStoreKeepsOnlyWholeNodes) {
  const std::string dir = scratchDir();
  std::mt19937_64 rng(35);
  {
    auto store = openStore(dir);
    for (std::uint32_t i = 0; i < 16; ++i) {
      const Mesh m = makeMesh(rng, 50, 1, 20000);
      store->write([&](WriteTxn& w) {
        w.putNode(makeNode({4, i, 0}, m), m);
        w.putDone("ingest", {4, i, 0}, {"h", 1, 2, 3});
      });
    }
  }
  const auto size = fs::file_size(fs::path(dir) / "data.mdb");
  fs::resize_file(fs::path(dir) / "data.mdb", size * 2 / 3);
  EXPECT_THROW(openStore(dir), StoreDamaged);
  TileStore::Options o;
  o.path = dir;
  TileStore::RepairReport rep;
  auto store = TileStore::openRepaired(o, rep);
  EXPECT_FALSE(rep.damaged.empty());
  auto r = store->read();
  std::size_t whole = 0;
  for (std::uint32_t i = 0; i < 16; ++i) {
    const TileKey k{4, i, 0};
    const bool node = r.getNode(k).has_value();
    EXPECT_EQ(node, r.getMesh(k, false).has_value()) << k.name();
    if (!node) {
      EXPECT_FALSE(r.getDone("ingest", k)) << k.name() << ": a dropped node keeps no completion record";
      continue;
    }
    ++whole;
    EXPECT_TRUE(r.getMesh(k, true)) << k.name() << ": a kept node reads whole";
    EXPECT_TRUE(r.contentHash(k));
  }
  EXPECT_LT(whole, 16u) << "a third of the file was cut: something is lost";
}

}  // namespace
}  // namespace citylod

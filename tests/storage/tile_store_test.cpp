// The LMDB tile store: round trips, depth-first cursor order, transactions (commit, abort,
// retry after map growth), concurrency and reopening.
#include "storage/tile_store.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <future>
#include <mutex>
#include <set>
#include <thread>

#include "storage/codec.h"
#include "storage/hash.h"
#include "test_util.h"

namespace citylod {
namespace {

using namespace citylod::test;

std::unique_ptr<TileStore> openStore(const std::string& path, std::size_t initial = 1u << 20,
                                     std::size_t max = std::size_t(1) << 34, bool readOnly = false) {
  TileStore::Options o;
  o.path = path;
  o.initialMapBytes = initial;
  o.maxMapBytes = max;
  o.readOnly = readOnly;
  return TileStore::open(o);
}

/// Waits for `f`; a deadlock fails the test loudly instead of hanging the suite.
template <class T>
void expectFinishes(std::future<T>& f, const char* what) {
  if (f.wait_for(std::chrono::seconds(120)) != std::future_status::ready) {
    ADD_FAILURE() << what << ": deadlock (no progress in 120 s)";
    std::fprintf(stderr, "%s: deadlock, aborting\n", what);
    std::abort();
  }
  f.get();  // rethrows
}

TEST(TileStore, RoundTripsEveryRecord) {
  const std::string dir = scratchDir();
  auto store = openStore(dir);
  std::mt19937_64 rng(11);
  const TileKey key{14, 9000, 12000};
  const Mesh mesh = makeMesh(rng, 300, 3, 2000);
  const NodeInfo node = makeNode(key, mesh);
  SourceRecord src;
  src.key = key;
  src.name = "Tile_+001_+002";
  src.format = "obj";
  src.files = {"/a/b.obj", "/a/b.mtl"};
  src.inputBytes = 123456789;

  store->write([&](WriteTxn& t) {
    t.putMeta("run/config", "pipeline: demo");
    t.putSource(src);
    t.putNode(node, mesh);
    t.putDone("simplify", key, {"h1", 42});
    t.putFailure("ingest", key, "truncated OSGB");
  });

  ReadTxn r = store->read();
  EXPECT_EQ(r.getMeta("run/config"), "pipeline: demo");
  EXPECT_EQ(r.getMeta(codec::kStoreFormatKey), std::to_string(codec::kStoreFormat)) << "format stamped at open";
  const auto s = r.getSource(key);
  ASSERT_TRUE(s);
  EXPECT_EQ(s->name, src.name);
  EXPECT_EQ(s->files, src.files);
  EXPECT_EQ(s->inputBytes, src.inputBytes);
  const auto n = r.getNode(key);
  ASSERT_TRUE(n);
  expectSameNode(node, *n);
  const auto m = r.getMesh(key);
  ASSERT_TRUE(m);
  expectSameMesh(mesh, *m, /*withBytes=*/true);
  const auto mNoTex = r.getMesh(key, /*withTextures=*/false);
  ASSERT_TRUE(mNoTex);
  expectSameMesh(mesh, *mNoTex, /*withBytes=*/false);
  const auto t2 = r.getTexture(key, 2);
  ASSERT_TRUE(t2);
  EXPECT_EQ(t2->bytes, mesh.textures[2].bytes);
  const auto d = r.getDone("simplify", key);
  ASSERT_TRUE(d);
  EXPECT_EQ(d->configHash, "h1");
  EXPECT_EQ(d->outputBytes, 42u);
  EXPECT_EQ(r.getFailure("ingest", key), "truncated OSGB");

  // Absent records.
  const TileKey other = key.parent();
  EXPECT_FALSE(r.getMeta("nope"));
  EXPECT_FALSE(r.getSource(other));
  EXPECT_FALSE(r.getNode(other));
  EXPECT_FALSE(r.getMesh(other));
  EXPECT_FALSE(r.getTexture(key, 3));
  EXPECT_FALSE(r.getDone("ingest", key)) << "done records are per stage";
  EXPECT_FALSE(r.getFailure("simplify", key));
}

TEST(TileStore, CursorOrderIsDepthFirst) {
  const std::string dir = scratchDir();
  auto store = openStore(dir);
  // Random distinct keys, inserted in random order.
  std::mt19937_64 rng(12);
  std::set<std::array<std::uint8_t, 9>> seen;
  std::vector<TileKey> keys;
  while (keys.size() < 300) {
    const auto level = std::uint8_t(rng() % 13);
    const std::uint32_t side = 1u << level;
    const TileKey k{level, std::uint32_t(rng() % side), std::uint32_t(rng() % side)};
    if (seen.insert(k.encode()).second) keys.push_back(k);
  }
  // And a full small subtree, so parents and children are both present.
  std::vector<TileKey> tree;
  preOrder({3, 5, 2}, 5, tree);
  for (const TileKey& k : tree)
    if (seen.insert(k.encode()).second) keys.push_back(k);
  std::shuffle(keys.begin(), keys.end(), rng);
  store->write([&](WriteTxn& t) {
    for (const TileKey& k : keys) {
      t.putNode(makeNode(k, Mesh{}), Mesh{});
      SourceRecord s;
      s.key = k;
      s.name = k.name();
      t.putSource(s);
    }
  });

  std::vector<TileKey> want = keys;
  std::sort(want.begin(), want.end(), depthFirstLess);
  ReadTxn r = store->read();
  std::vector<TileKey> got, gotSources;
  for (const NodeInfo& n : r.listNodes()) got.push_back(n.key);
  for (const SourceRecord& s : r.listSources()) gotSources.push_back(s.key);
  EXPECT_EQ(got, want);
  EXPECT_EQ(gotSources, want);

  // A subtree is one contiguous run that starts with its root (random keys may fall in it
  // too), and the full tree's nodes come out in pre-order.
  const TileKey root = tree.front();
  auto inSubtree = [&](const TileKey& k) {
    const int d = k.level - root.level;
    return d >= 0 && (k.x >> d) == root.x && (k.y >> d) == root.y;
  };
  const auto at = std::find(got.begin(), got.end(), root);
  ASSERT_NE(at, got.end());
  const auto count = std::count_if(got.begin(), got.end(), inSubtree);
  ASSERT_GE(got.end() - at, count);
  EXPECT_TRUE(std::all_of(at, at + count, inSubtree)) << "a parent sorts right before its subtree";
  std::vector<TileKey> treeOrder;
  for (const TileKey& k : got)
    if (inSubtree(k) && k.level <= 5) treeOrder.push_back(k);
  EXPECT_EQ(treeOrder, tree);

  // listNodes(level) keeps the order and only that level.
  std::vector<TileKey> want4;
  for (const TileKey& k : want)
    if (k.level == 4) want4.push_back(k);
  std::vector<TileKey> got4;
  for (const NodeInfo& n : r.listNodes(4)) got4.push_back(n.key);
  EXPECT_EQ(got4, want4);
  EXPECT_FALSE(want4.empty());
}

TEST(TileStore, PutNodeReplacesMeshAndDeletesStaleTextures) {
  const std::string dir = scratchDir();
  auto store = openStore(dir);
  std::mt19937_64 rng(13);
  const TileKey k{6, 10, 20};
  const TileKey next{6, 11, 20};  // a neighbour whose textures must survive
  const Mesh first = makeMesh(rng, 30, 3);
  const Mesh neighbour = makeMesh(rng, 10, 2);
  store->write([&](WriteTxn& t) {
    t.putNode(makeNode(k, first), first);
    t.putNode(makeNode(next, neighbour), neighbour);
  });
  const Mesh second = makeMesh(rng, 8, 1);
  store->write([&](WriteTxn& t) { t.putNode(makeNode(k, second), second); });

  ReadTxn r = store->read();
  const auto m = r.getMesh(k);
  ASSERT_TRUE(m);
  expectSameMesh(second, *m);
  EXPECT_TRUE(r.getTexture(k, 0));
  EXPECT_FALSE(r.getTexture(k, 1)) << "stale texture 1 left behind";
  EXPECT_FALSE(r.getTexture(k, 2)) << "stale texture 2 left behind";
  const auto mn = r.getMesh(next);
  ASSERT_TRUE(mn);
  expectSameMesh(neighbour, *mn);

  // putNodeInfo changes only the NodeInfo.
  NodeInfo info = makeNode(k, second);
  info.geometricError = 77.5;
  store->write([&](WriteTxn& t) { t.putNodeInfo(info); });
  ReadTxn r2 = store->read();
  EXPECT_EQ(r2.getNode(k)->geometricError, 77.5);
  expectSameMesh(second, *r2.getMesh(k));
}

TEST(TileStore, EraseRemovesOnlyWhatItNames) {
  const std::string dir = scratchDir();
  auto store = openStore(dir);
  std::mt19937_64 rng(14);
  const TileKey a{2, 1, 1}, b = a.child(0);
  const Mesh ma = makeMesh(rng, 5, 2), mb = makeMesh(rng, 5, 2);
  store->write([&](WriteTxn& t) {
    t.putNode(makeNode(a, ma), ma);
    t.putNode(makeNode(b, mb), mb);
    t.putDone("s", a, {"h", 1});
    t.putDone("s", b, {"h", 2});
    t.putFailure("s", a, "x");
    t.putFailure("s", b, "y");
  });
  store->write([&](WriteTxn& t) {
    t.eraseNode(a);
    t.eraseDone("s", a);
    t.eraseFailure("s", a);
    t.eraseNode({9, 0, 0});  // absent: no error
    t.eraseDone("s", {9, 0, 0});
  });
  ReadTxn r = store->read();
  EXPECT_FALSE(r.getNode(a));
  EXPECT_FALSE(r.getMesh(a));
  EXPECT_FALSE(r.getTexture(a, 0));
  EXPECT_FALSE(r.getTexture(a, 1));
  EXPECT_FALSE(r.getDone("s", a));
  EXPECT_FALSE(r.getFailure("s", a));
  EXPECT_TRUE(r.getNode(b));
  expectSameMesh(mb, *r.getMesh(b));
  EXPECT_TRUE(r.getDone("s", b));
  EXPECT_EQ(r.getFailure("s", b), "y");
}

TEST(TileStore, ListFailuresInStageThenDepthFirstOrder) {
  const std::string dir = scratchDir();
  auto store = openStore(dir);
  const TileKey root{0, 0, 0}, c3 = root.child(3), c0 = root.child(0);
  store->write([&](WriteTxn& t) {
    t.putFailure("simplify", c3, "m1");
    t.putFailure("ingest", c3, "m2");
    t.putFailure("ingest", root, "m3");
    t.putFailure("ingest", c0, std::string("m\0four", 6));
  });
  const auto f = store->read().listFailures();
  using F = std::tuple<std::string, TileKey, std::string>;
  const std::vector<F> want = {F{"ingest", root, "m3"}, F{"ingest", c0, std::string("m\0four", 6)},
                               F{"ingest", c3, "m2"}, F{"simplify", c3, "m1"}};
  EXPECT_EQ(f, want);
}

TEST(TileStore, BodyThatThrowsLeavesNothing) {
  const std::string dir = scratchDir();
  auto store = openStore(dir);
  std::mt19937_64 rng(15);
  const TileKey k{4, 3, 3};
  const Mesh m1 = makeMesh(rng, 10, 1);
  store->write([&](WriteTxn& t) {
    t.putNode(makeNode(k, m1), m1);
    t.putMeta("m", "v1");
  });
  struct Boom {};
  const Mesh m2 = makeMesh(rng, 20, 2);
  EXPECT_THROW(store->write([&](WriteTxn& t) {
    t.putNode(makeNode(k, m2), m2);
    t.putNode(makeNode(k.child(1), m2), m2);
    t.putMeta("m", "v2");
    t.putDone("s", k, {"h", 1});
    t.putFailure("s", k, "f");
    t.eraseNode(k.child(1));
    throw Boom{};
  }),
               Boom);
  ReadTxn r = store->read();
  expectSameMesh(m1, *r.getMesh(k));
  EXPECT_FALSE(r.getTexture(k, 1)) << "texture of the aborted write visible";
  EXPECT_FALSE(r.getNode(k.child(1)));
  EXPECT_EQ(r.getMeta("m"), "v1");
  EXPECT_FALSE(r.getDone("s", k));
  EXPECT_TRUE(r.listFailures().empty());
  // The store still works after an aborted write.
  store->write([&](WriteTxn& t) { t.putMeta("m", "v3"); });
  EXPECT_EQ(store->read().getMeta("m"), "v3");
}

TEST(TileStore, MapGrowsFromTinyInitialSize) {
  const std::string dir = scratchDir();
  auto store = openStore(dir, 64u << 10);
  const std::size_t initial = store->mapBytes();
  EXPECT_LE(initial, 128u << 10);
  std::mt19937_64 rng(16);
  std::vector<std::pair<TileKey, Mesh>> written;
  int calls = 0, writes = 0;
  // 6 writes of ~1 MB meshes + textures, then one write holding a 3 MB texture.
  for (int i = 0; i < 6; ++i) {
    const TileKey k{8, std::uint32_t(i), 7};
    written.emplace_back(k, makeMesh(rng, 8000, 4, 100000));
    ++writes;
    store->write([&](WriteTxn& t) {
      ++calls;
      t.putNode(makeNode(k, written.back().second), written.back().second);
    });
  }
  {
    const TileKey k{8, 100, 100};
    Mesh big = makeMesh(rng, 10, 1, 3u << 20);
    written.emplace_back(k, std::move(big));
    ++writes;
    store->write([&](WriteTxn& t) {
      ++calls;
      t.putNode(makeNode(k, written.back().second), written.back().second);
    });
  }
  EXPECT_GT(calls, writes) << "no write needed a retry: the map never filled";
  EXPECT_GT(store->mapBytes(), 8u * initial);
  EXPECT_GE(store->mapBytes(), store->usedBytes());
  EXPECT_GT(store->usedBytes(), 6u << 20);
  ReadTxn r = store->read();
  for (const auto& [k, m] : written) {
    const auto got = r.getMesh(k);
    ASSERT_TRUE(got) << k.name();
    expectSameMesh(m, *got);
  }
}

TEST(TileStore, GrowthStopsAtMaxMapBytes) {
  const std::string dir = scratchDir();
  auto store = openStore(dir, 64u << 10, 1u << 20);
  std::mt19937_64 rng(17);
  store->write([&](WriteTxn& t) { t.putMeta("before", "1"); });
  const Mesh big = makeMesh(rng, 10, 1, 2u << 20);
  try {
    store->write([&](WriteTxn& t) {
      t.putMeta("during", "1");
      t.putNode(makeNode({1, 0, 0}, big), big);
    });
    FAIL() << "a 2 MB write fitted a 1 MB map";
  } catch (const StoreError& e) {
    EXPECT_NE(e.code(), 0);
    EXPECT_NE(std::string(e.what()).find("maxMapBytes"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(dir), std::string::npos) << "message names the store: " << e.what();
  }
  EXPECT_LE(store->mapBytes(), 1u << 20);
  ReadTxn r = store->read();
  EXPECT_FALSE(r.getMeta("during")) << "a failed write left data";
  EXPECT_FALSE(r.getNode({1, 0, 0}));
  EXPECT_EQ(r.getMeta("before"), "1");
  store->write([&](WriteTxn& t) { t.putMeta("after", "1"); });
  EXPECT_EQ(store->read().getMeta("after"), "1");
}

TEST(TileStore, ParkedReadTxnSurvivesGrowthOnTheSameThread) {
  // A thread that holds a ReadTxn and calls write() must not deadlock when the write grows
  // the map, and the held snapshot stays valid and unchanged.
  const std::string dir = scratchDir();
  auto store = openStore(dir, 64u << 10);
  std::mt19937_64 rng(18);
  const TileKey a{5, 1, 1}, b{5, 2, 2};
  const Mesh ma = makeMesh(rng, 200, 1, 4000);
  store->write([&](WriteTxn& t) { t.putNode(makeNode(a, ma), ma); });
  ReadTxn held = store->read();
  const std::size_t before = store->mapBytes();
  const Mesh mb = makeMesh(rng, 20000, 2, 1u << 20);
  auto f = std::async(std::launch::async, [&] {
    store->write([&](WriteTxn& t) { t.putNode(makeNode(b, mb), mb); });
  });
  // (on another thread only to detect a hang; the same-thread case is below)
  expectFinishes(f, "write() while the caller's thread pool holds a ReadTxn");
  const Mesh mc = makeMesh(rng, 20000, 2, 2u << 20);
  store->write([&](WriteTxn& t) { t.putNode(makeNode({5, 3, 3}, mc), mc); });  // this thread holds `held`
  EXPECT_GT(store->mapBytes(), before) << "the map did not grow, so the test proves nothing";
  EXPECT_FALSE(held.getNode(b)) << "the snapshot saw a later commit";
  expectSameMesh(ma, *held.getMesh(a));
  EXPECT_EQ(held.listNodes().size(), 1u);
  ReadTxn fresh = store->read();
  expectSameMesh(mb, *fresh.getMesh(b));
  EXPECT_EQ(fresh.listNodes().size(), 3u);
}

TEST(TileStore, NoDeadlockWhenAReaderWaitsForTheWriterDuringGrowth) {
  // Worker A writes a lot (grows the map) while worker B, holding a ReadTxn, waits in write().
  const std::string dir = scratchDir();
  auto store = openStore(dir, 64u << 10);
  std::mt19937_64 rng(19);
  const Mesh big = makeMesh(rng, 30000, 2, 2u << 20);
  const Mesh small = makeMesh(rng, 10, 1);
  const std::size_t before = store->mapBytes();
  std::promise<void> inBody;
  std::atomic<bool> bWaiting{false};
  bool first = true;
  auto a = std::async(std::launch::async, [&] {
    store->write([&](WriteTxn& t) {
      if (first) {
        first = false;
        inBody.set_value();
        while (!bWaiting) std::this_thread::yield();
        std::this_thread::sleep_for(std::chrono::milliseconds(50));  // let B block in write()
      }
      t.putNode(makeNode({7, 1, 1}, big), big);
    });
  });
  inBody.get_future().wait();
  auto b = std::async(std::launch::async, [&] {
    ReadTxn r = store->read();
    bWaiting = true;
    store->write([&](WriteTxn& t) { t.putNode(makeNode({7, 2, 2}, small), small); });
    EXPECT_FALSE(r.getNode({7, 2, 2})) << "B's old snapshot";
  });
  expectFinishes(a, "growing writer");
  expectFinishes(b, "reader waiting in write()");
  EXPECT_GT(store->mapBytes(), before);
  ReadTxn r = store->read();
  EXPECT_TRUE(r.getNode({7, 1, 1}));
  EXPECT_TRUE(r.getNode({7, 2, 2}));
}

TEST(TileStore, ConcurrentReadersSeeConsistentSnapshots) {
  const std::string dir = scratchDir();
  auto store = openStore(dir, 64u << 10);
  const std::size_t before = store->mapBytes();
  constexpr int kCommits = 120;
  auto meshOf = [](int i) {
    std::mt19937_64 r(std::uint64_t(1000 + i));
    return makeMesh(r, 200 + std::size_t(i) * 10, 1, 2000);
  };
  auto keyOf = [](int i) { return TileKey{10, std::uint32_t(i), std::uint32_t(i * 3)}; };

  std::atomic<bool> stop{false};
  std::atomic<long> reads{0}, bad{0};
  std::mutex msgMutex;
  std::string firstBad;
  auto report = [&](const std::string& m) {
    ++bad;
    std::lock_guard l(msgMutex);
    if (firstBad.empty()) firstBad = m;
  };
  std::vector<std::thread> readers;
  for (int t = 0; t < 4; ++t) {
    readers.emplace_back([&, t] {
      std::mt19937_64 rng{std::uint64_t(t)};
      int lastCount = 0;
      while (!stop) {
        try {
          ReadTxn r = store->read();
          const auto c = r.getMeta("count");
          const int count = c ? std::stoi(*c) : 0;
          if (count < lastCount) report("count went back");
          lastCount = count;
          const auto nodes = r.listNodes();
          if (int(nodes.size()) != count) report("nodes and count disagree within one snapshot");
          if (count > 0) {
            const int j = int(rng() % std::uint64_t(count));
            const auto m = r.getMesh(keyOf(j));
            if (!m || !bitEqual(m->positions, meshOf(j).positions) || m->textures.size() != 1 ||
                m->textures[0].bytes != meshOf(j).textures[0].bytes)
              report("mesh " + std::to_string(j) + " wrong");
          }
          ++reads;
        } catch (const std::exception& e) {
          report(e.what());
        }
      }
    });
  }
  for (int i = 0; i < kCommits; ++i) {
    const Mesh m = meshOf(i);
    store->write([&](WriteTxn& t) {
      t.putNode(makeNode(keyOf(i), m), m);
      t.putMeta("count", std::to_string(i + 1));
    });
  }
  stop = true;
  for (auto& th : readers) th.join();
  EXPECT_EQ(bad.load(), 0) << firstBad;
  EXPECT_GT(reads.load(), 4) << "readers never ran alongside the writer";
  EXPECT_GT(store->mapBytes(), before) << "the map did not grow under the readers";
  EXPECT_EQ(store->read().listNodes().size(), std::size_t(kCommits));
}

TEST(TileStore, ReopenSeesCommittedData) {
  const std::string dir = scratchDir();
  std::mt19937_64 rng(20);
  const Mesh m = makeMesh(rng, 5000, 2, 300000);
  {
    auto store = openStore(dir, 64u << 10);
    store->write([&](WriteTxn& t) {
      t.putNode(makeNode({3, 3, 3}, m), m);
      t.putDone("ingest", {3, 3, 3}, {"h", 7});
    });
    EXPECT_THROW(store->write([&](WriteTxn& t) {
      t.putMeta("uncommitted", "1");
      throw std::runtime_error("x");
    }),
                 std::runtime_error);
  }
  {
    auto store = openStore(dir, 64u << 10);  // smaller than the data: LMDB keeps what is used
    ReadTxn r = store->read();
    expectSameMesh(m, *r.getMesh({3, 3, 3}));
    EXPECT_EQ(r.getDone("ingest", {3, 3, 3})->outputBytes, 7u);
    EXPECT_FALSE(r.getMeta("uncommitted"));
    store->write([&](WriteTxn& t) { t.putMeta("second", "run"); });  // grows again as needed
  }
  {
    auto store = openStore(dir, 64u << 10, std::size_t(1) << 34, /*readOnly=*/true);
    ReadTxn r = store->read();
    EXPECT_EQ(r.getMeta("second"), "run");
    expectSameMesh(m, *r.getMesh({3, 3, 3}));
    EXPECT_THROW(store->write([](WriteTxn&) {}), StoreError);
  }
}

TEST(TileStore, NestedWriteIsRefused) {
  const std::string dir = scratchDir();
  auto store = openStore(dir);
  bool refused = false;
  store->write([&](WriteTxn& t) {
    t.putMeta("outer", "1");
    try {
      store->write([](WriteTxn& inner) { inner.putMeta("inner", "1"); });
    } catch (const std::logic_error&) {
      refused = true;
    }
  });
  EXPECT_TRUE(refused);
  ReadTxn r = store->read();
  EXPECT_EQ(r.getMeta("outer"), "1");
  EXPECT_FALSE(r.getMeta("inner"));
}

TEST(TileStore, ReadInsideWriteSeesCommittedStateOnly) {
  const std::string dir = scratchDir();
  auto store = openStore(dir);
  store->write([&](WriteTxn& t) { t.putMeta("k", "old"); });
  store->write([&](WriteTxn& t) {
    t.putMeta("k", "new");
    EXPECT_EQ(t.getMeta("k"), "new") << "the write txn sees its own writes";
    EXPECT_EQ(store->read().getMeta("k"), "old") << "a read txn sees the last commit";
  });
  EXPECT_EQ(store->read().getMeta("k"), "new");
}

TEST(TileStore, LmdbErrorsNameThePathAndTheLmdbMessage) {
  const std::string dir = scratchDir();
  auto store = openStore(dir);
  try {
    store->write([](WriteTxn& t) { t.putMeta(std::string(600, 'k'), "v"); });  // > 511-byte key
    FAIL() << "a 600-byte key was accepted";
  } catch (const StoreError& e) {
    const std::string w = e.what();
    EXPECT_NE(w.find(dir), std::string::npos) << w;
    EXPECT_NE(w.find("MDB_BAD_VALSIZE"), std::string::npos) << w;
    EXPECT_NE(e.code(), 0);
  }
}

TEST(TileStore, OpenFailuresAreStoreErrors) {
  const std::string dir = scratchDir();
  EXPECT_THROW(openStore(dir + "/missing", 1u << 20, std::size_t(1) << 34, /*readOnly=*/true), StoreError);
  std::filesystem::create_directories(dir);
  { std::ofstream(dir + "/file") << "x"; }
  EXPECT_THROW(openStore(dir + "/file"), StoreError) << "a regular file is not a store directory";
  EXPECT_THROW(openStore(""), StoreError);
}

TEST(TileStore, RejectsAnotherStoreFormat) {
  const std::string dir = scratchDir();
  {
    auto store = openStore(dir);
    store->write([](WriteTxn& t) { t.putMeta(codec::kStoreFormatKey, "999"); });
  }
  try {
    openStore(dir);
    FAIL() << "format 999 opened";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("store format 999"), std::string::npos) << e.what();
  }
}

TEST(TileStore, RejectsMoreTexturesThanAU16Index) {
  const std::string dir = scratchDir();
  auto store = openStore(dir);
  Mesh m;
  m.textures.resize(0x10001);
  EXPECT_THROW(store->write([&](WriteTxn& t) { t.putNode(makeNode({1, 1, 1}, m), m); }), std::invalid_argument);
  EXPECT_FALSE(store->read().getNode({1, 1, 1}));
}

}  // namespace
}  // namespace citylod

namespace citylod {
namespace {

using namespace citylod::test;

TEST(TileStore, ContentHashFollowsTheRecordsAndListDoneAndEraseSource) {
  const std::string dir = scratchDir();
  std::mt19937_64 rng(22);
  const Mesh m = makeMesh(rng, 300, 2, 5000);
  auto store = openStore(dir, 1u << 20);
  const TileKey k{2, 1, 1}, other{2, 1, 2};
  EXPECT_FALSE(store->read().contentHash(k)) << "no node, no identity";
  store->write([&](WriteTxn& t) {
    t.putNode(makeNode(k, m), m);
    t.putNode(makeNode(other, m), m);
    t.putDone("ingest", k, {"h", 1, 2, 3, "stamp"});
    t.putDone("lod", other, {"h", 1});
    SourceRecord s;
    s.key = k;
    s.name = "T";
    t.putSource(s);
  });
  const auto h = store->read().contentHash(k);
  ASSERT_TRUE(h);
  EXPECT_NE(store->read().contentHash(other), h) << "the NodeInfo record holds the key";
  // Another store with the same records: the same identity.
  {
    auto second = openStore(scratchDir(), 1u << 20);
    second->write([&](WriteTxn& t) { t.putNode(makeNode(k, m), m); });
    EXPECT_EQ(second->read().contentHash(k), h);
  }
  // One texel byte changed: another identity.
  Mesh changed = m;
  changed.textures[1].bytes[changed.textures[1].bytes.size() / 2] ^= 1;
  store->write([&](WriteTxn& t) { t.putNode(makeNode(k, changed), changed); });
  EXPECT_NE(store->read().contentHash(k), h);
  // The node info alone changed: another identity.
  store->write([&](WriteTxn& t) {
    NodeInfo n = makeNode(k, m);
    t.putNode(n, m);
    n.geometricError += 1;
    t.putNodeInfo(n);
  });
  EXPECT_NE(store->read().contentHash(k), h);
  const auto done = store->read().listDone();
  ASSERT_EQ(done.size(), 2u);
  EXPECT_EQ(done[0].first, "ingest");
  EXPECT_EQ(done[0].second, k);
  EXPECT_EQ(done[1].first, "lod");
  EXPECT_EQ(store->read().getDone("ingest", k)->inputStamp, "stamp");
  store->write([&](WriteTxn& t) { t.eraseSource(k); });
  EXPECT_TRUE(store->read().listSources().empty());
}

TEST(TileStore, ContentHashInAWriteTxnLeavesItsOwnWritesIntact) {
  // A write txn's uncommitted values live in heap pages: hashing them must not drop those pages.
  std::mt19937_64 rng(23);
  const Mesh m = makeMesh(rng, 5000, 1, 400000);
  auto store = openStore(scratchDir(), 4u << 20);
  std::optional<std::uint64_t> inTxn;
  store->write([&](WriteTxn& t) {
    t.putNode(makeNode({1, 0, 0}, m), m);
    inTxn = t.contentHash({1, 0, 0});
    expectSameMesh(m, *t.getMesh({1, 0, 0}));
  });
  expectSameMesh(m, *store->read().getMesh({1, 0, 0}));
  EXPECT_EQ(store->read().contentHash({1, 0, 0}), inTxn);
}

TEST(Hash64, StreamingEqualsOneShotAndNoticesChanges) {
  std::string s(1000, '\0');
  for (std::size_t i = 0; i < s.size(); ++i) s[i] = char(i * 7);
  const std::uint64_t whole = Hash64::of(s.data(), s.size());
  for (std::size_t cut : {0u, 1u, 3u, 8u, 13u, 999u}) {
    Hash64 h;
    h.bytes(s.data(), cut).bytes(s.data() + cut, s.size() - cut);
    EXPECT_EQ(h.digest(), whole) << cut;
  }
  std::string t = s;
  t[500] ^= 0x40;
  EXPECT_NE(Hash64::of(t.data(), t.size()), whole);
  EXPECT_NE(Hash64::of(s.data(), s.size() - 1), whole);
  EXPECT_NE(Hash64().str("ab").str("c").digest(), Hash64().str("a").str("bc").digest());
}

}  // namespace
}  // namespace citylod

// Faults (issue 8, part 3): the environment gives out mid-run. A capped LMDB map and a small
// filesystem (a tmpfs we mount, when allowed) give a clear error and exit code 3, leave the
// store readable, and the run resumes to the same output once there is room.
#include <gtest/gtest.h>

#include "tests/common/run_command.h"

#include <sys/mount.h>

#include <array>
#include <cerrno>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "storage/tile_store.h"
#include "tools/synth/synth.h"

namespace fs = std::filesystem;
using namespace citylod;

namespace {
const fs::path kBin = fs::path(CITYLOD_BIN_DIR) / "citylod";

fs::path tmpDir(const std::string& name) {
  const fs::path d = fs::path(CITYLOD_TEST_TMP) / "faults" / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}
using citylod::test_support::CmdResult;
using citylod::test_support::q;
using citylod::test_support::run;
std::string readText(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}
Mesh meshWithTexture(std::size_t textureBytes) {
  Mesh m;
  m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  m.uvs = {0, 0, 1, 0, 0, 1};
  m.indices = {0, 1, 2};
  m.faceTexture = {0};
  m.textures.resize(1);
  m.textures[0].format = ImageFormat::Jpeg;
  m.textures[0].width = m.textures[0].height = 16;
  m.textures[0].channels = 3;
  m.textures[0].bytes.assign(textureBytes, 0x5A);
  return m;
}
}  // namespace

TEST(Faults, CappedMapGivesAStoreErrorKeepsCommittedNodesAndResumes) {
  const fs::path dir = tmpDir("capped");
  TileStore::Options o;
  o.path = (dir / "store").string();
  o.initialMapBytes = 1u << 20;
  o.maxMapBytes = 4u << 20;
  std::uint32_t committed = 0;
  std::string error;
  {
    auto store = TileStore::open(o);
    try {
      for (; committed < 1000; ++committed) {
        NodeInfo info;
        info.key = TileKey{10, committed, 0};
        store->write([&](WriteTxn& t) { t.putNode(info, meshWithTexture(200'000)); });
      }
    } catch (const StoreError& e) {
      error = e.what();
    }
  }
  ASSERT_FALSE(error.empty()) << "a 4 MiB map cannot hold 1000 x 200 kB";
  EXPECT_NE(error.find("MDB_MAP_FULL"), std::string::npos) << error;
  EXPECT_NE(error.find(o.path), std::string::npos) << "the error names the store: " << error;
  EXPECT_GT(committed, 5u);
  EXPECT_LT(committed, 25u);

  // Reopened with room: every committed node reads back whole, and writing goes on.
  o.maxMapBytes = std::size_t(1) << 30;
  auto store = TileStore::open(o);
  {
    auto r = store->read();
    for (std::uint32_t i = 0; i < committed; ++i) {
      const auto m = r.getMesh(TileKey{10, i, 0}, true);
      ASSERT_TRUE(m.has_value()) << i;
      ASSERT_EQ(m->textures.size(), 1u);
      EXPECT_EQ(m->textures[0].bytes.size(), 200'000u);
    }
    EXPECT_FALSE(r.getMesh(TileKey{10, committed, 0}, false).has_value()) << "the failed write left nothing";
  }
  NodeInfo info;
  info.key = TileKey{10, committed, 0};
  store->write([&](WriteTxn& t) { t.putNode(info, meshWithTexture(200'000)); });
  EXPECT_TRUE(store->read().getMesh(info.key, false).has_value());
}

TEST(Faults, DiskFullMidRunExits3AndTheRunResumesToTheSameOutput) {
  const fs::path dir = tmpDir("diskfull");
  SynthOptions so;
  so.tilesX = 4;
  so.tilesY = 1;
  so.textureSize = 512;
  so.groundCells = 16;
  so.threads = 1;
  ASSERT_FALSE(synthesizeCity((dir / "city").string(), so).hasErrors());
  // Reference: the same build on the normal disk.
  const CmdResult ref = run(q(kBin) + " build " + q(dir / "city") + " " + q(dir / "ref"));
  ASSERT_EQ(ref.code, 0) << ref.out;

  const fs::path mnt = dir / "mnt";
  fs::create_directories(mnt);
  // 200 kB: the store's own commit fails; 1 MB: a glb write fails. Both must resume.
  for (const char* size : {"size=200k", "size=1m"}) {
    SCOPED_TRACE(size);
    if (::mount("tmpfs", mnt.c_str(), "tmpfs", 0, size) != 0)
      GTEST_SKIP() << "cannot mount a tmpfs here (needs root): " << std::strerror(errno);
    const CmdResult full = run(q(kBin) + " build " + q(dir / "city") + " " + q(mnt / "out"));
    const CmdResult again = [&] {
      EXPECT_EQ(full.code, 3) << "the environment gave out\n" << full.out;
      EXPECT_NE(full.out.find("disk full"), std::string::npos) << full.out;
      ::mount("tmpfs", mnt.c_str(), "tmpfs", MS_REMOUNT, "size=64m");
      return run(q(kBin) + " build " + q(dir / "city") + " " + q(mnt / "out"));
    }();
    EXPECT_EQ(again.code, 0) << again.out;
    for (const auto& e : fs::recursive_directory_iterator(dir / "ref" / "tiles")) {
      if (!e.is_regular_file()) continue;
      const fs::path rel = fs::relative(e.path(), dir / "ref");
      EXPECT_EQ(readText(e.path()), readText(mnt / "out" / rel)) << rel << " differs from the uninterrupted run";
    }
    EXPECT_EQ(readText(dir / "ref/tileset.json"), readText(mnt / "out/tileset.json"));
    ::umount(mnt.c_str());
  }
}

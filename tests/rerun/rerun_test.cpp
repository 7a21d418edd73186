// Reruns on a changed input (issue 22 item 3): a node is done only while its options AND its
// inputs' identities match (the source files of a leaf, the children of a parent, the content
// nodes of an output tile). Every scenario ends in an output equal, file for file and byte for
// byte, to a fresh build of the same input, or in a clear refusal:
//   (a) a tile damaged so that it fails, then repaired, then damaged again;
//   (b) a tile replaced by another city's tile (and the files touched: nothing redone);
//   (b2) the same with stitching and colour balancing on;
//   (c) a tile added and one removed;
//   (d) another production into a finished output folder: exit 2 naming both; --force: fresh;
//   (e) a second build while the output folder is locked: exit 2 naming the holder's PID.
// Small synthetic cities (3 x 2 tiles, 128-pixel atlases): each build takes a fraction of a second.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "storage/tile_store.h"
#include "tests/common/output_hash.h"
#include "tests/common/run_command.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

using Hashed = citylod::test_support::OutputHashes;
using citylod::test_support::diffOutputs;
using citylod::test_support::hashOutput;

// One folder per process: CTest runs this file's tests as separate processes, in parallel.
const fs::path kTmp = fs::path(CITYLOD_TEST_TMP) / ("rerun-" + std::to_string(::getpid()));
const fs::path kBin = fs::path(CITYLOD_BIN_DIR) / "citylod";

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

struct Exit {
  int code = -1;
  std::string log;
};

/// Starts `citylod args...` (fork + execv), stdout and stderr to `logFile`; returns its PID.
pid_t start(const std::vector<std::string>& args, const fs::path& logFile) {
  return citylod::test_support::startProcess(kBin, args, logFile);
}

int finish(pid_t pid) {
  int status = 0;
  if (pid <= 0 || waitpid(pid, &status, 0) != pid) return -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

Exit citylod(const std::vector<std::string>& args, const std::string& name) {
  const fs::path log = kTmp / (name + ".log");
  Exit r;
  r.code = finish(start(args, log));
  r.log = slurp(log);
  return r;
}

Exit build(const fs::path& in, const fs::path& out, const std::string& name, std::vector<std::string> extra = {}) {
  std::vector<std::string> args{"build", in.string(), out.string(), "--threads", "2", "--memory", "512MiB"};
  args.insert(args.end(), extra.begin(), extra.end());
  return citylod(args, name);
}

Exit buildConfig(const fs::path& in, const fs::path& out, const std::string& name, const std::string& extra) {
  const fs::path cfg = kTmp / (name + ".yaml");
  std::ofstream(cfg) << "input: '" << in.string() << "'\noutput: '" << out.string()
                     << "'\nbudget: {memory: 512MiB, threads: 2}\n" << extra;
  return citylod({"build", "-c", cfg.string()}, name);
}

void synth(const fs::path& dir, int seed, int tilesX = 3, int tilesY = 2) {
  const Exit r = citylod({"synth", dir.string(), "--tiles-x", std::to_string(tilesX), "--tiles-y", std::to_string(tilesY),
                         "--seed", std::to_string(seed), "--texture-size", "128"},
                        "synth-" + dir.filename().string());
  ASSERT_EQ(r.code, 0) << r.log;
}

fs::path tile(const fs::path& city, int x, int y) {
  char name[32];
  std::snprintf(name, sizeof name, "Tile_%+04d_%+04d", x, y);
  return city / "Data" / name;
}

/// The store's node keys, source names and failure records ("stage key"), sorted.
struct StoreView {
  std::vector<std::string> nodes, sources, failures;
};
StoreView storeView(const fs::path& out) {
  citylod::TileStore::Options so;
  so.path = (out / ".store").string();
  so.readOnly = true;
  auto store = citylod::TileStore::open(so);
  auto txn = store->read();
  StoreView v;
  for (const auto& n : txn.listNodes()) v.nodes.push_back(n.key.name());
  for (const auto& s : txn.listSources()) v.sources.push_back(s.name);
  for (const auto& [stage, key, msg] : txn.listFailures()) v.failures.push_back(stage + " " + key.name());
  std::sort(v.sources.begin(), v.sources.end());
  return v;
}

/// A rerun's output and store equal a fresh build's of the same input (built here into `fresh`).
void expectEqualsFresh(const fs::path& in, const fs::path& out, const fs::path& fresh, int wantCode = 0,
                       const std::string& config = "") {
  fs::remove_all(fresh);
  const Exit f = config.empty() ? build(in, fresh, fresh.filename().string())
                               : buildConfig(in, fresh, fresh.filename().string(), config);
  ASSERT_EQ(f.code, wantCode) << f.log;
  const Hashed want = hashOutput(fresh), got = hashOutput(out);
  EXPECT_TRUE(want.count("tileset.json"));
  const std::string diff = diffOutputs(want, got);
  EXPECT_TRUE(diff.empty()) << out << " differs from a fresh build of the same input " << fresh << ":\n" << diff;
  const StoreView a = storeView(fresh), b = storeView(out);
  EXPECT_EQ(b.nodes, a.nodes) << "the rerun's store has other nodes than a fresh build's";
  EXPECT_EQ(b.sources, a.sources);
  EXPECT_EQ(b.failures, a.failures);
}

long items(const fs::path& out, const std::string& stage) {
  std::ifstream in(out / "report.json");
  const json r = json::parse(in);
  for (const auto& s : r["stages"])
    if (s["name"] == stage) return s["items"].get<long>();
  return -1;
}

void copyCity(const fs::path& from, const fs::path& to) {
  fs::remove_all(to);
  fs::copy(from, to, fs::copy_options::recursive);
}

/// The tile's .obj with a line no reader accepts: its ingest fails.
void damage(const fs::path& tileDir) {
  const fs::path obj = tileDir / (tileDir.filename().string() + ".obj");
  std::string text = slurp(obj);
  text = text.substr(0, text.size() / 3) + "\nv 1 2 not-a-number\n";
  std::ofstream(obj, std::ios::binary | std::ios::trunc) << text;
}

class Rerun : public ::testing::Test {
 protected:
  void SetUp() override {
    fs::remove_all(kTmp);
    fs::create_directories(kTmp);
    synth(kTmp / "A", 5);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(kTmp);
  }
};

}  // namespace

TEST_F(Rerun, DamagedTileRepairedAndDamagedAgainEqualsFresh) {
  const fs::path in = kTmp / "in", out = kTmp / "out";
  copyCity(kTmp / "A", in);
  const fs::path bad = tile(in, 1, 0);
  const std::string good = slurp(bad / (bad.filename().string() + ".obj"));
  damage(bad);
  Exit r = build(in, out, "a1");
  ASSERT_EQ(r.code, 1) << "a tile that does not read fails the build:\n" << r.log;
  expectEqualsFresh(in, out, kTmp / "fresh-damaged", 1);
  const Hashed damaged = hashOutput(out);

  // Repaired in place: the tile is picked up (it is in the failed db), and every node above it
  // is built again with it, nothing else.
  std::ofstream(bad / (bad.filename().string() + ".obj"), std::ios::binary | std::ios::trunc) << good;
  r = build(in, out, "a2");
  ASSERT_EQ(r.code, 0) << r.log;
  EXPECT_EQ(items(out, "ingest"), 1);
  EXPECT_EQ(items(out, "lod"), 2) << "its parent and the root; the other level-1 parent stays";
  expectEqualsFresh(in, out, kTmp / "fresh");

  // Damaged again after a good build: its node goes, the parents are built without it.
  damage(bad);
  r = build(in, out, "a3");
  ASSERT_EQ(r.code, 1) << r.log;
  EXPECT_EQ(items(out, "lod"), 2);
  const std::string diff = diffOutputs(damaged, hashOutput(out));
  EXPECT_TRUE(diff.empty()) << "damaged again: not the damaged input's fresh output:\n" << diff;
  EXPECT_EQ(storeView(out).nodes, storeView(kTmp / "fresh-damaged").nodes);
}

TEST_F(Rerun, ReplacedTileEqualsFreshAndTouchedFilesRedoNothing) {
  synth(kTmp / "B", 6);
  const fs::path in = kTmp / "in", out = kTmp / "out";
  copyCity(kTmp / "A", in);
  Exit r = build(in, out, "b1");
  ASSERT_EQ(r.code, 0) << r.log;

  // Touched (new mtime and ctime), contents the same: the contents decide, nothing is redone.
  for (const auto& e : fs::recursive_directory_iterator(in / "Data"))
    if (e.is_regular_file()) fs::last_write_time(e.path(), fs::file_time_type::clock::now());
  r = build(in, out, "b2");
  ASSERT_EQ(r.code, 0) << r.log;
  for (const char* st : {"ingest", "lod", "export"}) EXPECT_EQ(items(out, st), 0) << st << "\n" << r.log;

  // Another city's tile in its place (same name, other contents).
  fs::remove_all(tile(in, 0, 1));
  fs::copy(tile(kTmp / "B", 0, 1), tile(in, 0, 1), fs::copy_options::recursive);
  r = build(in, out, "b3");
  ASSERT_EQ(r.code, 0) << r.log;
  EXPECT_EQ(items(out, "ingest"), 1);
  EXPECT_EQ(items(out, "lod"), 2);
  expectEqualsFresh(in, out, kTmp / "fresh");

  r = build(in, out, "b4");  // and a rerun of that redoes nothing
  ASSERT_EQ(r.code, 0) << r.log;
  for (const char* st : {"ingest", "lod", "export"}) EXPECT_EQ(items(out, st), 0) << st;
}

TEST_F(Rerun, ReplacedTileWithStitchAndColourEqualsFresh) {
  synth(kTmp / "B", 6);
  const fs::path in = kTmp / "in", out = kTmp / "out";
  copyCity(kTmp / "A", in);
  const std::string cfg = "pipeline: [ingest, colour, lod, export]\nstitch: {enabled: true}\n";
  Exit r = buildConfig(in, out, "s1", cfg);
  ASSERT_EQ(r.code, 0) << r.log;
  fs::remove_all(tile(in, 2, 0));
  fs::copy(tile(kTmp / "B", 2, 0), tile(in, 2, 0), fs::copy_options::recursive);
  r = buildConfig(in, out, "s2", cfg);
  ASSERT_EQ(r.code, 0) << r.log;
  EXPECT_EQ(items(out, "ingest"), 1);
  expectEqualsFresh(in, out, kTmp / "fresh", 0, cfg);
}

TEST_F(Rerun, AddedAndRemovedTilesEqualFresh) {
  const fs::path in = kTmp / "in", out = kTmp / "out";
  copyCity(kTmp / "A", in);
  fs::remove_all(tile(in, 2, 1));
  Exit r = build(in, out, "c1");
  ASSERT_EQ(r.code, 0) << r.log;
  // One tile comes back, another goes.
  fs::copy(tile(kTmp / "A", 2, 1), tile(in, 2, 1), fs::copy_options::recursive);
  fs::remove_all(tile(in, 0, 0));
  r = build(in, out, "c2");
  ASSERT_EQ(r.code, 0) << r.log;
  EXPECT_NE(r.log.find("1 tile(s) gone: Tile_+000_+000"), std::string::npos) << r.log;
  EXPECT_EQ(items(out, "ingest"), 1);
  expectEqualsFresh(in, out, kTmp / "fresh");
  // Only removed: its nodes and files go.
  fs::remove_all(tile(in, 1, 1));
  r = build(in, out, "c3");
  ASSERT_EQ(r.code, 0) << r.log;
  EXPECT_EQ(items(out, "ingest"), 0);
  expectEqualsFresh(in, out, kTmp / "fresh");
}

TEST_F(Rerun, AnotherInputIsRefusedUnlessForced) {
  synth(kTmp / "B", 6);
  const fs::path out = kTmp / "out";
  Exit r = build(kTmp / "A", out, "d1");
  ASSERT_EQ(r.code, 0) << r.log;
  const Hashed before = hashOutput(out);
  const std::string configBefore = slurp(out / "config.resolved.yaml");
  r = build(kTmp / "B", out, "d2");
  EXPECT_EQ(r.code, 2) << r.log;
  EXPECT_NE(r.log.find("another input"), std::string::npos) << r.log;
  EXPECT_NE(r.log.find((kTmp / "A").string()), std::string::npos) << "names the store's input:\n" << r.log;
  EXPECT_NE(r.log.find((kTmp / "B").string()), std::string::npos) << "names this build's input:\n" << r.log;
  EXPECT_NE(r.log.find("--force"), std::string::npos) << r.log;
  EXPECT_TRUE(diffOutputs(before, hashOutput(out)).empty()) << "a refused build writes nothing";
  EXPECT_EQ(slurp(out / "config.resolved.yaml"), configBefore);

  r = build(kTmp / "B", out, "d3", {"--force"});
  ASSERT_EQ(r.code, 0) << r.log;
  expectEqualsFresh(kTmp / "B", out, kTmp / "fresh");
}

TEST_F(Rerun, SecondBuildIntoALockedFolderIsRefusedNamingThePid) {
  const fs::path out = kTmp / "out";
  fs::create_directories(out);
  // Another process holds the folder's lock (as a running build does) and writes its PID.
  int ready[2];
  ASSERT_EQ(pipe(ready), 0);
  const pid_t holder = fork();
  if (holder == 0) {
    const int fd = ::open((out / ".lock").c_str(), O_RDWR | O_CREAT, 0644);
    if (fd < 0 || flock(fd, LOCK_EX) != 0) _exit(1);
    const std::string pid = std::to_string(::getpid()) + "\n";
    if (ftruncate(fd, 0) != 0 || write(fd, pid.data(), pid.size()) != ssize_t(pid.size())) _exit(1);
    if (write(ready[1], "x", 1) != 1) _exit(1);
    pause();
    _exit(0);
  }
  char c = 0;
  ASSERT_EQ(read(ready[0], &c, 1), 1);
  const auto t0 = std::chrono::steady_clock::now();
  Exit r = build(kTmp / "A", out, "e1");
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  kill(holder, SIGKILL);
  waitpid(holder, nullptr, 0);
  EXPECT_EQ(r.code, 2) << r.log;
  EXPECT_NE(r.log.find("PID " + std::to_string(holder)), std::string::npos) << r.log;
  EXPECT_FALSE(fs::exists(out / "tileset.json"));
  EXPECT_FALSE(fs::exists(out / ".store")) << "refused before the store is opened";
  EXPECT_LT(secs, 5.0) << "refused at once, not after waiting";

  // The holder is gone (its lock with it): the build runs; its lock file is left empty.
  r = build(kTmp / "A", out, "e2");
  ASSERT_EQ(r.code, 0) << r.log;
  EXPECT_EQ(slurp(out / ".lock"), "");

  // Two real builds at once: the one that comes second is refused naming the first's PID.
  synth(kTmp / "big", 7, 4, 4);
  const fs::path out2 = kTmp / "out2";
  const pid_t first = start({"build", (kTmp / "big").string(), out2.string(), "--threads", "1", "--memory", "512MiB"},
                            kTmp / "e3.log");
  const std::string want = std::to_string(first);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (slurp(out2 / ".lock").find(want) == std::string::npos && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  r = build(kTmp / "big", out2, "e4");
  int status = 0;
  const bool firstStillRunning = waitpid(first, &status, WNOHANG) == 0;
  const int firstCode = firstStillRunning ? finish(first) : WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  EXPECT_EQ(firstCode, 0) << slurp(kTmp / "e3.log");
  if (firstStillRunning || r.code != 0) {
    EXPECT_EQ(r.code, 2) << r.log;
    EXPECT_NE(r.log.find("PID " + want), std::string::npos) << r.log;
  } else {
    std::printf("the first build ended before the second took the lock: concurrent case not exercised\n");
  }
}
